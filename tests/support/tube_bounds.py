#!/usr/bin/env python3
"""The world box of what a BasisCurves or Points prim draws, by the
reference's own tube model (reference_drawn.py: balls along the evaluated
curve, widened to cover the tube between samples), and pxr's BBoxCache box
of the same prim, as JSON (`tests/integration/city_keepout.rs`).

    tube_bounds.py STAGE PRIM TIME
"""
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference_drawn  # noqa: E402

from pxr import Usd, UsdGeom  # noqa: E402


def main():
    stage_path, prim_path, time = sys.argv[1], sys.argv[2], float(sys.argv[3])
    stage = Usd.Stage.Open(stage_path)
    prim = stage.GetPrimAtPath(prim_path)
    t = Usd.TimeCode(time)
    centres, radii, gaps = reference_drawn.round_balls(prim, t)
    r = reference_drawn.widen(radii, gaps)[:, None]
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t), dtype=np.float64)
    # Each ball's world box: its centre moved, its radius scaled by the
    # largest axis scale (a rotation keeps a ball a ball).
    scale = np.linalg.norm(m[:3, :3], axis=1).max()
    world = centres @ m[:3, :3] + m[3, :3]
    pxr = UsdGeom.BBoxCache(t, [UsdGeom.Tokens.default_, UsdGeom.Tokens.render], useExtentsHint=False).ComputeWorldBound(prim).ComputeAlignedRange()
    json.dump({"tube": [(world - r * scale).min(axis=0).tolist(), (world + r * scale).max(axis=0).tolist()],
               "pxr": [list(pxr.GetMin()), list(pxr.GetMax())]}, sys.stdout)


if __name__ == "__main__":
    main()
