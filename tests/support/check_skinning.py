#!/usr/bin/env python3
"""Compares the bridge's skinning (python_bridge/skinning.py, pxr's UsdSkel
queries) with UsdSkel.BakeSkinning, UsdSkel's reference implementation, on
the same stage: world-space points of every skinned prim on every frame.

    check_skinning.py STAGE

Prints {"prims": [...], "frames": N, "max_error": float, "kinds": {...},
"moved": float, "in_blocks": [...], "skinning_processes": int} (moved: the
largest distance of a skinned point from its bind pose, so a test can tell
that something was deformed; in_blocks: the prims read as the bridge
streams them, in blocks of frames skinned in parallel processes)."""
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python_bridge"))

from pxr import Gf, Usd, UsdGeom, UsdSkel  # noqa: E402

import skinning  # noqa: E402


def world(points, matrix):
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return p @ m[:3, :3] + m[3, :3]


def cube_corners(prim, time):
    h = UsdGeom.Cube(prim).GetSizeAttr().Get(time) / 2
    return np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])


def local_points(prim, time):
    if prim.IsA(UsdGeom.PointBased):
        return np.asarray(UsdGeom.PointBased(prim).GetPointsAttr().Get(time), dtype=np.float64)
    return cube_corners(prim, time)


def main():
    path = sys.argv[1]
    stage = Usd.Stage.Open(path)
    times = [float(t) for t in range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)]
    skinned = skinning.SkinnedPrims(times)
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    for r in roots:
        skinned.add_root(r)
    ours, kinds, in_blocks = {}, {}, []
    for prim in stage.Traverse():
        if not skinned.is_skinned(prim):
            continue
        kind, value = skinned.deform(prim)
        skel = skinned.skeleton_prim(prim)
        if kind == "points":
            if value.shape is not None:
                # As the bridge streams them: blocks of frames skinned in
                # turn by this process and forked workers (two frames a
                # block, so a short shot has several).
                value = [f.copy() for block in value.blocks(0, 2) for f in block]
                in_blocks.append(str(prim.GetPath()))
            else:
                value = [f.copy() for f in value]  # a SkinnedFrames yields one frame at a time
        per_frame = []
        for i, t in enumerate(times):
            tc = Usd.TimeCode(t)
            skel_world = UsdGeom.Xformable(skel).ComputeLocalToWorldTransform(tc)
            if kind == "rigid":
                m = value if value.ndim == 2 else value[i]
                per_frame.append(world(local_points(prim, tc), m @ np.asarray(skel_world)))
            else:
                per_frame.append(world(value[i], skel_world))
        ours[prim.GetPath()] = per_frame
        kinds[str(prim.GetPath())] = kind
    for r in roots:
        UsdSkel.BakeSkinning(Usd.PrimRange(r), Gf.Interval(times[0] - 1, times[-1] + 1))
    err, moved = 0.0, 0.0
    for p, frames in ours.items():
        prim = stage.GetPrimAtPath(p)
        for i, t in enumerate(times):
            tc = Usd.TimeCode(t)
            baked = world(local_points(prim, tc), UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(tc))
            err = max(err, float(np.abs(baked - frames[i]).max()))
            moved = max(moved, float(np.abs(frames[i] - frames[0]).max()))
    print(json.dumps({"prims": sorted(str(p) for p in ours), "frames": len(times), "max_error": err,
                      "kinds": kinds, "moved": moved, "in_blocks": in_blocks,
                      "skinning_processes": skinning.workers.processes()}))


if __name__ == "__main__":
    main()
