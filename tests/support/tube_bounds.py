#!/usr/bin/env python3
"""The world box of what a BasisCurves or Points prim draws, by the
reference's own tube model (check_keepout.tube_box: reference_drawn.py's
balls along the evaluated curve, widened to cover the tube between
samples), and pxr's BBoxCache box of the same prim, as JSON
(`tests/integration/city_keepout.rs`).

    tube_bounds.py STAGE PRIM TIME
"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import check_keepout  # noqa: E402

from pxr import Usd, UsdGeom  # noqa: E402


def main():
    stage_path, prim_path, time = sys.argv[1], sys.argv[2], float(sys.argv[3])
    stage = Usd.Stage.Open(stage_path)
    prim = stage.GetPrimAtPath(prim_path)
    tube = check_keepout.tube_box(prim, time).ComputeAlignedRange()
    pxr = UsdGeom.BBoxCache(Usd.TimeCode(time), check_keepout.PURPOSES, useExtentsHint=False).ComputeWorldBound(prim).ComputeAlignedRange()
    json.dump({"tube": [list(tube.GetMin()), list(tube.GetMax())], "pxr": [list(pxr.GetMin()), list(pxr.GetMax())]}, sys.stdout)


if __name__ == "__main__":
    main()
