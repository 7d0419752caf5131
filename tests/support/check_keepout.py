#!/usr/bin/env python3
"""Independent check that a `usdstereo city` layer keeps out of the shot's
set and clear of the camera (issue 15), with manifold3d volumes.

Usage:
    python check_keepout.py SHOT CITY_LAYER [--frames A:B] [--camera P]
        [--set-margin M] [--clearance C] [--keep-out PRIM ...] [--no-set]
        --json OUT.json

Written from the issue text, not from the Rust sources. The set is measured
here with pxr's BBoxCache on every frame (purposes default and render,
instance proxies, point instancer instances, visible prims only, the rig
camera's subtree left out); BasisCurves and Points also by the balls of
reference_drawn.py's own tube model (the evaluated curve, half its width
around it), so a curve counts as the tube it draws; the eyes come from
reference.py's rig math.

* Overlap: for every set prim that is not flat ground (thin along the up
  axis, at most 0.5 m thick with its top at most 0.5 m above the ground),
  and every frame's box grown by the margin, the volume of
  (city mesh ∩ box) is computed by manifold3d; above VOLUME_TOL it is an
  overlap. `--keep-out` prims count as solid prims whatever their shape.
* Flat ground: the city's Streets and Sidewalks meshes must not overlap the
  flat prim's box grown by FLAT_PAD along up (no face in its plane).
* Clearance: on every frame, for each eye, the volume of (city mesh ∩ a
  sphere of radius `--clearance` around the eye) must be zero.

Exit 0 when everything holds, 1 when something overlaps, 2 on bad input.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference as ref  # noqa: E402
import reference_drawn  # noqa: E402

from pxr import Usd, UsdGeom  # noqa: E402
import manifold3d as mf  # noqa: E402

# Intersections smaller than this fraction of the box's volume are rounding.
VOLUME_TOL = 1e-9
FLAT_THICKNESS_M = 0.5
FLAT_TOP_M = 0.5
FLAT_PAD_M = 0.005
PURPOSES = [UsdGeom.Tokens.default_, UsdGeom.Tokens.render]


def city_meshes(path):
    """(name, Manifold, (min, max)) for every Mesh under /City."""
    stage = Usd.Stage.Open(path)
    out = []
    cache = UsdGeom.XformCache()
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        m = UsdGeom.Mesh(prim)
        pts = np.asarray(m.GetPointsAttr().Get(), dtype=np.float64).reshape(-1, 3)
        M = np.asarray(cache.GetLocalToWorldTransform(prim), dtype=np.float64)
        pts = pts @ M[:3, :3] + M[3, :3]
        counts = np.asarray(m.GetFaceVertexCountsAttr().Get())
        idx = np.asarray(m.GetFaceVertexIndicesAttr().Get())
        tris, at = [], 0
        for c in counts:
            for k in range(1, c - 1):
                tris.append((idx[at], idx[at + k], idx[at + k + 1]))
            at += c
        mesh = mf.Mesh(vert_properties=np.ascontiguousarray(pts, dtype=np.float32), tri_verts=np.asarray(tris, dtype=np.uint32))
        solid = mf.Manifold(mesh)
        if solid.status() != mf.Error.NoError:
            raise SystemExit(f"check_keepout: {prim.GetPath()} is not a closed manifold ({solid.status()})")
        out.append((str(prim.GetPath()), solid, (pts.min(axis=0), pts.max(axis=0))))
    return out


def box_solid(lo, hi):
    return mf.Manifold.cube(tuple(float(x) for x in (hi - lo))).translate(tuple(float(x) for x in lo))


def overlaps(a, b):
    return bool(np.all(a[0] <= b[1]) and np.all(b[0] <= a[1]))


def tube_box(prim, t):
    """The world box (a Gf.BBox3d) of the balls, widened to cover the tube
    between samples, that a curve or points prim draws, or None."""
    from pxr import Gf
    got = reference_drawn.round_balls(prim, Usd.TimeCode(t))
    if got is None or len(got[0]) == 0:
        return None
    centres, radii, gaps = got
    r = reference_drawn.widen(radii, gaps)[:, None]
    local = Gf.Range3d(Gf.Vec3d(*(centres - r).min(axis=0)), Gf.Vec3d(*(centres + r).max(axis=0)))
    return Gf.BBox3d(local, UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(t)))


def with_tube(prim, t, bbox):
    """pxr's bound of a curve or points prim joined with its tube_box."""
    tube = tube_box(prim, t)
    from pxr import Gf
    return bbox if tube is None else Gf.BBox3d.Combine(bbox, tube)


def set_boxes(stage, times, exclude, keep_out, with_set):
    """{path: [(lo, hi, solid?)]}: every distinct box over the frames."""
    out = {}
    for t in times:
        cache = UsdGeom.BBoxCache(Usd.TimeCode(t), PURPOSES, useExtentsHint=False)

        def add(path, box, solid):
            r = box.ComputeAlignedRange()
            if r.IsEmpty():
                return
            entry = (np.array(r.GetMin()), np.array(r.GetMax()), solid)
            lst = out.setdefault(path, [])
            if not any(np.array_equal(entry[0], e[0]) and np.array_equal(entry[1], e[1]) for e in lst):
                lst.append(entry)

        if with_set:
            it = iter(Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
            for prim in it:
                if any(prim.GetPath().HasPrefix(e) for e in exclude):
                    it.PruneChildren()
                    continue
                if not prim.IsA(UsdGeom.Imageable):
                    continue
                img = UsdGeom.Imageable(prim)
                if img.ComputePurpose() not in PURPOSES or img.ComputeVisibility(Usd.TimeCode(t)) == UsdGeom.Tokens.invisible:
                    it.PruneChildren()
                    continue
                if prim.IsA(UsdGeom.PointInstancer):
                    it.PruneChildren()
                    pi = UsdGeom.PointInstancer(prim)
                    n = len(pi.GetProtoIndicesAttr().Get(Usd.TimeCode(t)) or [])
                    for j, b in enumerate(cache.ComputePointInstanceWorldBounds(pi, list(range(n)))):
                        add(f"{prim.GetPath()}[{j}]", b, None)
                elif prim.IsA(UsdGeom.Gprim):
                    add(str(prim.GetPath()), with_tube(prim, t, cache.ComputeWorldBound(prim)), None)
        for p in keep_out:
            add(p, cache.ComputeWorldBound(stage.GetPrimAtPath(p)), True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage")
    ap.add_argument("city")
    ap.add_argument("--frames")
    ap.add_argument("--camera")
    ap.add_argument("--set-margin", type=float, default=1.0)
    ap.add_argument("--clearance", type=float, default=2.0)
    ap.add_argument("--keep-out", action="append", default=[])
    ap.add_argument("--no-set", action="store_true", help="the city was made with --no-keep-out: check only --keep-out and the clearance")
    ap.add_argument("--json", required=True)
    a = ap.parse_args(argv)

    stage = Usd.Stage.Open(a.stage)
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    up = 1 if UsdGeom.GetStageUpAxis(stage) == "Y" else 2
    times = ref.frame_range(stage, a.frames)
    rig = ref.find_rig(stage, a.camera)
    rig_root = rig[1].GetPath() if rig[0] == "A" else rig[1].GetPath()
    city = city_meshes(a.city)

    report = {"overlaps": [], "flat_overlaps": [], "clearance": [], "set_prims": 0, "flat_prims": 0, "frames": len(times)}
    margin = a.set_margin / mpu
    pad = FLAT_PAD_M / mpu
    boxes = set_boxes(stage, times, [rig_root], a.keep_out, not a.no_set)
    for path, lst in sorted(boxes.items()):
        forced = any(e[2] for e in lst)
        flat = not forced and all((e[1][up] - e[0][up]) * mpu <= FLAT_THICKNESS_M and e[1][up] * mpu <= FLAT_TOP_M for e in lst)
        report["set_prims"] += 1
        report["flat_prims"] += flat
        for lo, hi, _ in lst:
            if flat:
                lo, hi = lo.copy(), hi.copy()
                lo[up] -= pad
                hi[up] += pad
                targets = [c for c in city if c[0].rsplit("/", 1)[-1] in ("Streets", "Sidewalks")]
            else:
                lo, hi = lo - margin, hi + margin
                targets = city
            box = None
            for name, solid, bb in targets:
                if not overlaps(bb, (lo, hi)):
                    continue
                box = box or box_solid(lo, hi)
                v = (solid ^ box).volume()
                if v > VOLUME_TOL * max(float(np.prod(np.maximum(hi - lo, 1e-9))), 1e-30):
                    (report["flat_overlaps"] if flat else report["overlaps"]).append({"prim": path, "mesh": name, "volume": v})
    r = a.clearance / mpu
    if r > 0:
        sphere = mf.Manifold.sphere(r, 48)
        for t in times:
            rf = ref.rig_at(rig, Usd.TimeCode(t))
            for side, eye in (("left", rf.L), ("right", rf.R)):
                p = (np.append(eye.b, 1.0) @ rf.rig_to_world)[:3]
                near = [(n, s) for n, s, bb in city if overlaps(bb, (p - r, p + r))]
                if not near:
                    continue
                ball = sphere.translate(tuple(float(x) for x in p))
                for name, solid in near:
                    v = (solid ^ ball).volume()
                    if v > VOLUME_TOL * r ** 3:
                        report["clearance"].append({"frame": t, "eye": side, "mesh": name, "volume": v})
    bad = len(report["overlaps"]) + len(report["flat_overlaps"]) + len(report["clearance"])
    with open(a.json, "w") as f:
        json.dump(report, f, indent=1)
    print(f"check_keepout: {report['set_prims']} set prims ({report['flat_prims']} flat), {len(city)} city meshes, "
          f"{len(times)} frames: {len({o['prim'] for o in report['overlaps']})} prims overlapped, "
          f"{len(report['flat_overlaps'])} street/flat overlaps, "
          f"{len({o['frame'] for o in report['clearance']})} frames within the clearance")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
