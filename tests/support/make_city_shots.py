#!/usr/bin/env python3
"""Shots for the city's keep-out and cost tests (issue 15), built with pxr.

Usage: python make_city_shots.py OUT_DIR

* `zup_pair.usda`: Z-up, metres, frames 1-24. A left/right Camera pair
  (stereoRole) under /World/Rig, 1.2 m above the ground, dollying 30 m
  along +Y past a row of set boxes; the city's clearance must hold on
  every frame.
* `offaxis_infinite.usda`: Y-up, metres, frames 1-24. A StereoCameraAPI
  off-axis rig whose convergence pulls back from 8 m to 400 m while the
  interaxial stays 0.3 m, on a 10 m screen with 0.065 m budget: z_MPP is
  finite on the first frames and infinite on the last ones; the far
  clipping plane is 10^6 (USD's default) and the camera pans 10 degrees.
"""

import os
import sys

from pxr import Gf, Sdf, Usd, UsdGeom


def zup_pair(path):
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(24)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    ground = UsdGeom.Mesh.Define(stage, "/World/Set/Ground")
    ground.CreatePointsAttr([(-40, -40, 0), (40, -40, 0), (40, 80, 0), (-40, 80, 0)])
    ground.CreateFaceVertexCountsAttr([4])
    ground.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    for k in range(6):
        for side in (-1, 1):
            c = UsdGeom.Cube.Define(stage, f"/World/Set/House_{k}_{'L' if side < 0 else 'R'}")
            c.CreateSizeAttr(1.0)
            xf = UsdGeom.Xformable(c)
            xf.AddTranslateOp().Set(Gf.Vec3d(side * 9.0, 8.0 + 10.0 * k, 3.0))
            xf.AddScaleOp().Set(Gf.Vec3f(6.0, 7.0, 6.0))
    rig = UsdGeom.Xform.Define(stage, "/World/Rig")
    rig.GetPrim().CreateAttribute("stereo:screenWidth", Sdf.ValueTypeNames.Float).Set(10.0)
    rig.GetPrim().CreateAttribute("stereo:maxPositiveParallax", Sdf.ValueTypeNames.Float).Set(0.065)
    t_op = rig.AddTranslateOp()
    for f in range(1, 25):
        t_op.Set(Gf.Vec3d(0.0, -10.0 + 30.0 * (f - 1) / 23.0, 1.2), f)
    rig.AddRotateXOp().Set(90.0)  # look along +Y, Z up
    t, conv, focal, hap = 0.065, 6.0, 35.0, 36.0
    for name, sign, role in (("Left", -1, "left"), ("Right", 1, "right")):
        cam = UsdGeom.Camera.Define(stage, f"/World/Rig/{name}")
        cam.CreateFocalLengthAttr(focal)
        cam.CreateHorizontalApertureAttr(hap)
        cam.CreateVerticalApertureAttr(hap * 9 / 16)
        cam.CreateHorizontalApertureOffsetAttr(-sign * focal * (t / 2) / conv)
        cam.CreateClippingRangeAttr(Gf.Vec2f(0.1, 5000.0))
        cam.CreateStereoRoleAttr(role)
        UsdGeom.Xformable(cam).AddTranslateOp().Set(Gf.Vec3d(sign * t / 2, 0, 0))
    stage.GetRootLayer().Save()


def offaxis_infinite(path):
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(24)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    post = UsdGeom.Cube.Define(stage, "/World/Set/Post")
    UsdGeom.Xformable(post).AddTranslateOp().Set(Gf.Vec3d(3.0, 1.0, -20.0))
    cam = UsdGeom.Camera.Define(stage, "/World/StereoCam")
    xf = UsdGeom.Xformable(cam)
    xf.AddTranslateOp().Set(Gf.Vec3d(0, 1.7, 0))
    rot = xf.AddRotateYOp()
    cam.CreateFocalLengthAttr(35.0)
    cam.CreateHorizontalApertureAttr(36.0)
    cam.CreateVerticalApertureAttr(20.25)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.1, 1.0e6))
    prim = cam.GetPrim()
    prim.AddAppliedSchema("StereoCameraAPI")
    ia = prim.CreateAttribute("stereo:interaxial", Sdf.ValueTypeNames.Float)
    cd = prim.CreateAttribute("stereo:convergenceDistance", Sdf.ValueTypeNames.Float)
    prim.CreateAttribute("stereo:convergenceMode", Sdf.ValueTypeNames.Token, variability=Sdf.VariabilityUniform).Set("offAxis")
    prim.CreateAttribute("stereo:screenWidth", Sdf.ValueTypeNames.Float).Set(10.0)
    prim.CreateAttribute("stereo:maxPositiveParallax", Sdf.ValueTypeNames.Float).Set(0.065)
    for f in range(1, 25):
        s = (f - 1) / 23.0
        ia.Set(0.3, f)
        cd.Set(8.0 * (400.0 / 8.0) ** s, f)  # 8 m -> 400 m, geometric
        rot.Set(10.0 * s, f)
    stage.GetRootLayer().Save()


def main(out):
    os.makedirs(out, exist_ok=True)
    zup_pair(os.path.join(out, "zup_pair.usda"))
    offaxis_infinite(os.path.join(out, "offaxis_infinite.usda"))


if __name__ == "__main__":
    main(sys.argv[1])
