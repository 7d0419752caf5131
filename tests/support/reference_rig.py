#!/usr/bin/env python3
"""Independent reference for `usdstereo rig`: the exact bracket of a rig.

Written from docs/CONTRACT.md (§Math, and the rig layer of §Output
contract) and the issue, not from the Rust sources. For every frame of a
stage (the shot with the rig layer composed over it, say), the rig as pxr
composes it (reference.rig_at) and the nearest and farthest depth d = -z (rig
camera space) of every counted gprim's triangles clipped (Sutherland-Hodgman,
reference.clip_polygon) to each eye's frustum, clipping range included.

Usage:
    python reference_rig.py STAGE [--camera PATH] [--frames A:B]

Prints JSON: {"camera": path, "frames": [{"frame", "interaxial",
"convergence" (null: parallel), "k", "screen_width", "max_positive_parallax",
"max_negative_parallax" (null: not authored), "near", "far" (null: nothing
in view)}, ...]}
"""

import argparse
import json
import math
import sys

import numpy as np

import reference


def depth_ends(tris, planes):
    """(nearest, farthest) depth of the triangles clipped by planes, or None."""
    if len(tris) == 0:
        return None
    N = np.array([p[0] for p in planes])
    Cc = np.array([p[1] for p in planes])
    vals = np.einsum("nkj,pj->nkp", tris, N) + Cc
    outside = np.any(np.all(vals > 0.0, axis=1), axis=1)
    inside = np.all(vals <= 0.0, axis=(1, 2))
    lo, hi = math.inf, -math.inf
    whole = tris[inside]
    if len(whole):
        d = -whole[:, :, 2]
        lo, hi = float(d.min()), float(d.max())
    for i in np.nonzero(~outside & ~inside)[0]:
        poly = reference.clip_polygon([tris[i][0], tris[i][1], tris[i][2]], planes)
        # a piece of no area (a triangle touching a plane) is not in view
        if len(poly) >= 3 and reference.polygon_area(poly) > 1e-9 * reference.polygon_area(list(tris[i])):
            d = [-float(p[2]) for p in poly]
            lo, hi = min(lo, min(d)), max(hi, max(d))
    return (lo, hi) if math.isfinite(lo) else None


def run(stage_path, camera=None, frames=None):
    from pxr import Usd
    stage = Usd.Stage.Open(stage_path)
    if stage is None:
        raise reference.RefError("%s: cannot open stage" % stage_path)
    rig = reference.find_rig(stage, camera)
    out = {"camera": None, "frames": []}
    for f in reference.frame_range(stage, frames):
        time = Usd.TimeCode(f)
        rf = reference.rig_at(rig, time)
        out["camera"] = rf.path
        balls = []
        tris_w, _ = reference.collect_triangles(stage, time, balls)
        if balls:
            raise reference.RefError("drawn curves and points are not part of this reference")
        inv = np.linalg.inv(rf.rig_to_world)
        if len(tris_w):
            flat = tris_w.reshape(-1, 3)
            tris = (np.hstack([flat, np.ones((len(flat), 1))]) @ inv)[:, :3].reshape(-1, 3, 3)
        else:
            tris = tris_w
        ends = [depth_ends(tris, list(eye.planes().values())) for eye in (rf.L, rf.R)]
        ends = [e for e in ends if e is not None]
        prim = rig[1] if rig[0] == "A" else rig[1]
        neg = reference._attr(prim, "stereo:maxNegativeParallax", time)
        out["frames"].append({
            "frame": f,
            "interaxial": rf.t,
            "convergence": rf.C,
            "k": rf.k,
            "screen_width": rf.ws,
            "max_positive_parallax": rf.mpp,
            "max_negative_parallax": None if neg is None else float(neg),
            "near": min(e[0] for e in ends) if ends else None,
            "far": max(e[1] for e in ends) if ends else None,
        })
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage")
    ap.add_argument("--camera")
    ap.add_argument("--frames")
    a = ap.parse_args(argv)
    try:
        json.dump(run(a.stage, a.camera, a.frames), sys.stdout)
    except reference.RefError as e:
        print("reference_rig: %s" % e, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
