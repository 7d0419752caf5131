#!/usr/bin/env python3
"""Builds a shot of curves and points standing where the city would build
(issue 13 item 5, issue 15 item 1): the sample street with, sublayered
over it, a thick catmullRom cable strung across the city 200 m down the
street and a cloud of wide points 300 m down, neither with an authored
extent (`tests/integration/city_keepout.rs`).

    make_cable_set.py OUT.usda

The cable's end control points pull its one drawn span so that the
evaluated catmullRom curve leaves the box of its control points (what pxr's
extent covers) by 2.5 m.
"""
import os
import sys

from pxr import Gf, Sdf, Usd, UsdGeom, Vt

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main():
    out = sys.argv[1]
    stage = Usd.Stage.CreateNew(out)
    street = os.path.join(ROOT, "sample_stages", "street_offaxis.usda")
    stage.GetRootLayer().subLayerPaths.append(street)
    # Stage metadata is the root layer's: the street's, said again.
    below = Usd.Stage.Open(street)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.GetStageUpAxis(below))
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.GetStageMetersPerUnit(below))
    stage.SetStartTimeCode(below.GetStartTimeCode())
    stage.SetEndTimeCode(below.GetEndTimeCode())
    stage.SetTimeCodesPerSecond(below.GetTimeCodesPerSecond())
    stage.SetFramesPerSecond(below.GetFramesPerSecond())
    stage.SetDefaultPrim(stage.GetPrimAtPath("/World"))
    # Centimetres, Y up, as the street.
    cable = UsdGeom.BasisCurves.Define(stage, "/World/Cables/Cable")
    cable.GetTypeAttr().Set(UsdGeom.Tokens.cubic)
    cable.GetBasisAttr().Set(UsdGeom.Tokens.catmullRom)
    cable.GetWrapAttr().Set(UsdGeom.Tokens.nonperiodic)
    # One drawn span, from the second point to the third, whose tangents
    # (catmullRom: half the chord of the neighbours) bow it 2.5 m toward the
    # camera past every control point.
    points = [(-6000, 600, -20000), (-3000, 600, -18000), (3000, 600, -18000), (6000, 600, -20000)]
    cable.GetPointsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*p) for p in points]))
    cable.GetCurveVertexCountsAttr().Set([len(points)])
    cable.GetWidthsAttr().Set(Vt.FloatArray([300.0]))
    cable.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    cloud = UsdGeom.Points.Define(stage, "/World/Particles/Cloud")
    pts = [Gf.Vec3f(-6000 + 1500 * i, 400 + 300 * (i % 3), -30000 - 700 * (i % 4)) for i in range(9)]
    cloud.GetPointsAttr().Set(Vt.Vec3fArray(pts))
    cloud.GetWidthsAttr().Set(Vt.FloatArray([900.0] * len(pts)))
    cloud.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    stage.GetRootLayer().Save()


if __name__ == "__main__":
    main()
