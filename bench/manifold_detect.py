#!/usr/bin/env python3
"""The manifold3d-alone baseline of issue 4 item 6: window-violation detection
done the way a DCC user with a boolean tool would, with no help from usdstereo.

    .venv/bin/python bench/manifold_detect.py STAGE --json OUT.json [--frames A:B] [--mode both|all|culled]

For every frame and both sides, RF− (the eye's negative retinal-rivalry
frustum) is built from the rig math of tests/support/reference.py (an
independent implementation, not the tool's) as a manifold3d solid in world
space (the convex hull of its vertices, as a user would build a frustum
solid from its corners), and then

  all:    every model (each mesh prim: for a usdstereo city, each block's
          Buildings, Streets and Sidewalks) is intersected with it, as a DCC
          user intersecting each model with the frustum would;
  culled: only the models whose world bounding box overlaps RF−'s bounding
          box are intersected, as a careful user would.

d_min (the nearest depth of any point of any model inside RF−) is the
minimum rig depth over the vertices of the intersections (a linear function
over a polytope takes its minimum at a vertex). The timed part is the
per-frame work only: building RF− and the booleans. Converting the meshes
to manifolds once (before the loop) is timed separately and not counted, so
the baseline is not charged for reading.

The JSON holds both times, the model and boolean counts, and per frame and
side the d_min of both variants (they must agree; bench/run.py also checks
them against the tool's own detection).
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np
import manifold3d as m3
from pxr import Usd, UsdGeom

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "tests", "support"))
import reference as ref  # noqa: E402  (rig, eye frusta and rivalry planes)


def fan(counts, indices):
    """Fan triangulation of polygons (numpy, vectorised by polygon size)."""
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out = []
    for k in range(1, int(counts.max()) - 1 if len(counts) else 0):
        s = starts[counts > k + 1]
        out.append(np.stack([indices[s], indices[s + k], indices[s + k + 1]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)


def read_models(stage, time_code):
    """Every visible default/render Mesh as (path, world points, triangles).
    The bench scenes (a city layer) have static, non-instanced meshes."""
    cache = UsdGeom.XformCache(time_code)
    models = []
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        img = UsdGeom.Imageable(prim)
        if img.ComputeVisibility(time_code) == UsdGeom.Tokens.invisible:
            continue
        if img.ComputePurpose() not in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render):
            continue
        m = UsdGeom.Mesh(prim)
        pts = np.asarray(m.GetPointsAttr().Get(time_code), dtype=np.float64)
        tris = fan(m.GetFaceVertexCountsAttr().Get(time_code), m.GetFaceVertexIndicesAttr().Get(time_code))
        if len(tris) == 0:
            continue
        M = np.array(cache.GetLocalToWorldTransform(prim), dtype=np.float64).reshape(4, 4)
        world = pts @ M[:3, :3] + M[3, :3]
        models.append((str(prim.GetPath()), world, tris))
    return models


_TRIPLES = {}


def polytope_vertices(planes, eps=1e-9):
    """Vertices of {p: n·p + c <= 0 for each plane} (bounded): every triple
    of planes solved at once, the feasible points kept."""
    N = np.array([n for n, _ in planes], dtype=np.float64)
    c = np.array([c for _, c in planes], dtype=np.float64)
    scale = np.linalg.norm(N, axis=1)
    N, c = N / scale[:, None], c / scale
    k = len(planes)
    if k not in _TRIPLES:
        _TRIPLES[k] = np.array([(i, j, l) for i in range(k) for j in range(i + 1, k) for l in range(j + 1, k)])
    T = _TRIPLES[k]
    A, b = N[T], -c[T]
    ok = np.abs(np.linalg.det(A)) > 1e-12
    p = np.linalg.solve(A[ok], b[ok][..., None])[..., 0]
    feasible = np.all(p @ N.T + c <= eps * np.maximum(1.0, np.abs(p).max(axis=1))[:, None], axis=1)
    return p[feasible]


def rf_solid(planes, rf):
    """RF− (rig-space half-spaces n·p + c <= 0; bounded by the near plane
    and the convergence or far plane) as a manifold in world space: the
    convex hull of its vertices, placed by the rig's matrix. Returns the
    solid and the world-space depth function (g, g0): depth = g·p + g0."""
    verts = polytope_vertices(planes)
    M = rf.rig_to_world           # row vectors: world = [p 1] @ M
    inv = np.linalg.inv(M)
    g, g0 = -inv[:3, 2], -inv[3, 2]
    if len(verts) < 4:
        return m3.Manifold(), g, g0
    world = np.ascontiguousarray(verts @ M[:3, :3] + M[3, :3])
    return m3.Manifold.hull_points(world), g, g0


def run_variant(variant, frames, rigs, models, solids, lo_all, hi_all):
    """One timed pass over all frames and sides: (seconds, seconds spent
    building RF−, booleans done, per-frame answers)."""
    per_frame = []
    booleans = 0
    rf_seconds = 0.0
    t0 = time.perf_counter()
    for f, rf in zip(frames, rigs):
        rf_l, rf_r = ref.rivalry_planes(rf.L, rf.R, rf.C)
        entry = {"frame": f}
        for side, planes in (("left", rf_l), ("right", rf_r)):
            t_rf = time.perf_counter()
            volume, g, g0 = rf_solid(planes, rf)
            empty = volume.is_empty()        # forces the hull (manifold3d is lazy)
            rf_seconds += time.perf_counter() - t_rf
            d_min = math.inf
            prims = []
            if not empty:
                if variant == "all":
                    candidates = range(len(solids))
                else:
                    bx = volume.bounding_box()
                    vlo, vhi = np.array(bx[:3]), np.array(bx[3:])
                    candidates = np.nonzero(np.all(lo_all <= vhi, axis=1) & np.all(hi_all >= vlo, axis=1))[0]
                for i in candidates:
                    booleans += 1
                    hit = solids[i] ^ volume
                    if hit.is_empty():
                        continue
                    v = hit.to_mesh64().vert_properties[:, :3]
                    d = float(np.min(v @ g + g0))
                    prims.append(models[i][0])
                    if d < d_min:
                        d_min = d
            entry[side] = {"d_min": d_min if math.isfinite(d_min) else None, "prims": sorted(prims)}
        per_frame.append(entry)
    return time.perf_counter() - t0, rf_seconds, booleans, per_frame


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage")
    ap.add_argument("--json", required=True)
    ap.add_argument("--frames")
    ap.add_argument("--camera")
    ap.add_argument("--mode", choices=["both", "all", "culled"], default="both")
    ap.add_argument("--repeat", type=int, default=1, help="runs per variant; the fastest is reported (all are kept)")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    stage = Usd.Stage.Open(a.stage)
    frames = ref.frame_range(stage, a.frames)
    rig = ref.find_rig(stage, a.camera)
    models = read_models(stage, Usd.TimeCode(frames[0]))
    t_read = time.perf_counter() - t0

    t0 = time.perf_counter()
    solids, boxes = [], []
    for path, pts, tris in models:
        s = m3.Manifold(m3.Mesh64(vert_properties=np.ascontiguousarray(pts), tri_verts=np.ascontiguousarray(tris, dtype=np.uint64)))
        if s.status() != m3.Error.NoError:
            raise SystemExit(f"{path}: not a closed 2-manifold ({s.status()}); the baseline needs solids")
        solids.append(s)
        boxes.append((pts.min(axis=0), pts.max(axis=0)))
    lo_all = np.array([b[0] for b in boxes])
    hi_all = np.array([b[1] for b in boxes])
    t_convert = time.perf_counter() - t0

    rigs = [ref.rig_at(rig, Usd.TimeCode(f)) for f in frames]
    variants = ["all", "culled"] if a.mode == "both" else [a.mode]
    result = {"stage": os.path.abspath(a.stage), "frames": frames, "models": len(models),
              "triangles": int(sum(len(m[2]) for m in models)), "read_s": t_read,
              "convert_s": t_convert, "manifold3d": getattr(m3, "__version__", None)}
    for variant in variants:
        runs = []
        for _ in range(max(1, a.repeat)):
            elapsed, rf_seconds, booleans, per_frame = run_variant(variant, frames, rigs, models, solids, lo_all, hi_all)
            runs.append(elapsed)
            print(f"manifold3d {variant:6s}: {elapsed:8.2f} s (building RF− {rf_seconds:.2f} s), {booleans} booleans over "
                  f"{len(frames)} frames x 2 sides, {len(models)} models", file=sys.stderr)
        result[variant] = {"seconds": min(runs), "runs_s": runs, "rf_build_s": rf_seconds, "booleans": booleans, "per_frame": per_frame}
    if len(variants) == 2:
        worst = 0.0
        for x, y in zip(result["all"]["per_frame"], result["culled"]["per_frame"]):
            for side in ("left", "right"):
                p, q = x[side]["d_min"], y[side]["d_min"]
                if (p is None) != (q is None):
                    worst = math.inf
                elif p is not None:
                    worst = max(worst, abs(p - q) / max(abs(p), 1e-300))
        result["all_vs_culled_max_rel_diff"] = worst
    with open(a.json, "w") as fh:
        json.dump(result, fh, indent=1)
        fh.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
