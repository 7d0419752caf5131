#!/usr/bin/env python3
"""`make bench`, issue 13 item 6: what a skinned character and an FX cache
add to `usdstereo annotate`.

    .venv/bin/python bench/drawn.py [--frames 480] [--out bench/out] [--repeat N]
    .venv/bin/python bench/drawn.py --build-only --frames 6 --points 20000 --triangles 100000 --out DIR

(--build-only writes the three shots and stops: the integration test of
streamed detection, tests/integration/drawn.rs, uses small ones.)

Three shots of the same 480-frame off-axis camera (tests/support/
make_drawn_shot.py's rig) over the same static set, measured in one run:

  base  the shot alone
  char  + a character of 100k points skinned to a 12-joint chain (4
        influences per point, classicLinear) animated on every frame
  fx    + an FX cache of about 200k triangles per frame whose topology
        changes every frame (a rippling sheet re-meshed at another
        resolution each frame)

Each is annotated with `--timings` (`--repeat N`: N rounds of the three,
each shot keeping its fastest); the table gives the wall time, the CPU
seconds (tool, bridge and the bridge's workers), the concurrent peak memory
(tool + bridge + workers, bench/run.py's tree sampler: the tool's and the
bridge's resident sets and each worker's private pages, so a page a forked
worker shares with the bridge, such as pxr itself or a shared slot, counts
once; the plain sum of resident sets, which counts those twice, is printed
beside it), what char and fx add to base and the 1-minute load average
before the run. The targets: each adds at most 3 s and 1 GB.
"""
import argparse
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "support"))

from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402

import make_drawn_shot  # noqa: E402
from run import BIN, measured  # noqa: E402

ADD_S, ADD_MB = 3.0, 1024.0


def base_stage(path, frames):
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(frames[0])
    stage.SetEndTimeCode(frames[-1])
    stage.SetTimeCodesPerSecond(24)
    stage.SetFramesPerSecond(24)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    make_drawn_shot.camera(stage, frames)
    ground = UsdGeom.Mesh.Define(stage, "/World/Ground")
    ground.GetPointsAttr().Set(Vt.Vec3fArray([(-20, -1.5, 0), (20, -1.5, 0), (20, -1.5, -60), (-20, -1.5, -60)]))
    ground.GetFaceVertexCountsAttr().Set([4])
    ground.GetFaceVertexIndicesAttr().Set([0, 1, 2, 3])
    return stage


def character(stage, frames, points=100_000, joints=12):
    around = 200
    rings = max(2, points // around)
    make_drawn_shot.xform(stage, "/World/Char", make_drawn_shot.at_edge(3.0, 0.1) + Gf.Vec3d(0, -1.0, 0))
    UsdSkel.Root.Define(stage, "/World/Char/Root")
    skel = UsdSkel.Skeleton.Define(stage, "/World/Char/Root/Skel")
    names = ["/".join(f"j{k}" for k in range(i + 1)) for i in range(joints)]
    seg = 2.0 / joints
    skel.GetJointsAttr().Set(names)
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray([Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, seg * i, 0)) for i in range(joints)]))
    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray([Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, seg if i else 0, 0)) for i in range(joints)]))
    anim = UsdSkel.Animation.Define(stage, "/World/Char/Root/Skel/Anim")
    anim.GetJointsAttr().Set(names)
    for f in frames:
        k = f - frames[0]
        q = [Gf.Quatf(Gf.Rotation(Gf.Vec3d(0, 0, 1), 6.0 * math.sin(0.05 * k + i)).GetQuat()) for i in range(joints)]
        anim.GetTranslationsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(0, seg if i else 0, 0) for i in range(joints)]), f)
        anim.GetRotationsAttr().Set(Vt.QuatfArray(q), f)
        anim.GetScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1)] * joints), f)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    y = np.repeat(np.linspace(0, 2.0, rings), around)
    a = np.tile(np.linspace(0, 2 * np.pi, around, endpoint=False), rings)
    pts = np.stack([0.2 * np.cos(a), y, 0.2 * np.sin(a)], axis=1).astype(np.float32)
    mesh = UsdGeom.Mesh.Define(stage, "/World/Char/Root/Body")
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts))
    r, s = np.meshgrid(np.arange(rings - 1), np.arange(around), indexing="ij")
    r, s = r.ravel(), s.ravel()
    quads = np.stack([r * around + s, r * around + (s + 1) % around, (r + 1) * around + (s + 1) % around, (r + 1) * around + s], axis=1)
    mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(quads), 4, dtype=np.int32)))
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(quads.ravel().astype(np.int32)))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    j = np.clip((y / seg).astype(np.int64), 0, joints - 1)
    idx = np.stack([j, np.clip(j - 1, 0, joints - 1), np.clip(j + 1, 0, joints - 1), np.clip(j + 2, 0, joints - 1)], axis=1)
    w = np.tile(np.array([0.55, 0.2, 0.15, 0.1], dtype=np.float32), (len(y), 1))
    binding.CreateJointIndicesPrimvar(False, 4).Set(Vt.IntArray.FromNumpy(idx.ravel().astype(np.int32)))
    binding.CreateJointWeightsPrimvar(False, 4).Set(Vt.FloatArray.FromNumpy(w.ravel()))
    binding.CreateGeomBindTransformAttr().Set(Gf.Matrix4d(1))


def fx_cache(stage, frames, triangles=200_000):
    make_drawn_shot.xform(stage, "/World/Fx", make_drawn_shot.at_edge(2.5, -0.3))
    mesh = UsdGeom.Mesh.Define(stage, "/World/Fx/Sheet")
    for f in frames:
        k = int(f - frames[0])
        n = int(math.sqrt(triangles / 2)) + (k % 5) - 2  # another resolution every frame
        u, v = np.meshgrid(np.linspace(0, 1.5, n + 1), np.linspace(0, 1.0, n + 1), indexing="ij")
        z = 0.1 * np.sin(8 * u + 0.2 * k) * np.cos(6 * v)
        pts = np.stack([u.ravel(), v.ravel(), z.ravel()], axis=1).astype(np.float32)
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        a = (i * (n + 1) + j).ravel()
        tris = np.stack([a, a + n + 1, a + 1, a + 1, a + n + 1, a + n + 2], axis=1).reshape(-1, 3)
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(pts), f)
        mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(tris), 3, dtype=np.int32)), f)
        mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(tris.ravel().astype(np.int32)), f)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=480)
    ap.add_argument("--out", default=os.path.join(HERE, "out"))
    ap.add_argument("--points", type=int, default=100_000, help="the character's points")
    ap.add_argument("--triangles", type=int, default=200_000, help="the FX cache's triangles per frame")
    ap.add_argument("--build-only", action="store_true", help="write the shots, annotate nothing")
    ap.add_argument("--repeat", type=int, default=1, help="rounds of the three runs; each shot keeps its fastest")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    frames = [float(f) for f in range(1, a.frames + 1)]
    shots = {}
    parts = (("base", None), ("char", lambda st, fr: character(st, fr, a.points)), ("fx", lambda st, fr: fx_cache(st, fr, a.triangles)))
    for name, extra in parts:
        sized = "" if (a.points, a.triangles) == (100_000, 200_000) else f"_{a.points}_{a.triangles}"
        path = os.path.join(a.out, f"drawn_{name}_{a.frames}{sized}.usdc")
        if not os.path.exists(path):
            stage = base_stage(path, frames)
            if extra:
                extra(stage, frames)
            stage.GetRootLayer().Save()
        shots[name] = path
    if a.build_only:
        return 0
    rows = {}
    # Rounds of base, char, fx one after the other; each shot keeps its
    # fastest round (on a shared machine the others' load comes and goes).
    for _ in range(a.repeat):
        for name, path in shots.items():
            timings = os.path.join(a.out, f"drawn_{name}.timings.json")
            m = measured([BIN, "annotate", path, "-o", os.path.join(a.out, f"drawn_{name}.stereo.usdc"), "--timings", timings, "-q"])
            if m["rc"] != 0:
                sys.exit(f"annotate {path} failed: {m['stderr']}")
            with open(timings) as fh:
                t = json.load(fh)
            row = {"wall_s": m["wall_s"], "cpu_s": m["cpu_s"], "peak_mb": max(m["footprint_peak_mb"], m["time_maxrss_mb"] or 0),
                   "rss_sum_mb": m["tree_peak_mb"], "timings": t,
                   "load_avg_1min": m["load_avg_1min"]}
            if name not in rows or row["wall_s"] < rows[name]["wall_s"]:
                rows[name] = row
    print(f"{'shot':6s} {'wall s':>8s} {'cpu s':>7s} {'read s':>8s} {'detect s':>9s} {'peak MB':>9s} {'adds s':>8s} {'adds cpu':>8s} {'adds MB':>8s} {'rss sum':>8s} {'load':>5s}"
          f"  target (+{ADD_S:g} s, +{ADD_MB:g} MB)")
    ok = True
    for name, r in rows.items():
        add_s = r["wall_s"] - rows["base"]["wall_s"]
        add_cpu = (r["cpu_s"] or 0) - (rows["base"]["cpu_s"] or 0)
        add_mb = r["peak_mb"] - rows["base"]["peak_mb"]
        verdict = "" if name == "base" else ("met" if add_s <= ADD_S and add_mb <= ADD_MB else "NOT MET")
        ok &= verdict != "NOT MET"
        r.update(add_s=add_s, add_cpu_s=add_cpu, add_mb=add_mb, verdict=verdict)
        base = name == "base"
        print(f"{name:6s} {r['wall_s']:8.2f} {r['cpu_s'] or float('nan'):7.2f} {r['timings'].get('read_s', float('nan')):8.2f} "
              f"{r['timings'].get('detect_s', float('nan')):9.3f} {r['peak_mb']:9.0f} {0 if base else add_s:8.2f} {0 if base else add_cpu:8.2f} "
              f"{0 if base else add_mb:8.0f} {r['rss_sum_mb']:8.0f} {r['load_avg_1min']:5.1f}  {verdict}")
    with open(os.path.join(a.out, "drawn_results.json"), "w") as fh:
        json.dump(rows, fh, indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
