#!/usr/bin/env python3
"""Builds the shot of issue 12's referee case: a valid off-axis, Y-up shot
(centimetres) whose convergence pulls in and out over the range, so the
mask sections are thin slivers on some frames and the geometry meets the
rivalry volumes at grazing angles (`tests/integration/check.rs`).

    make_convergence_shot.py OUT.usda [--frames 48] [--mode offAxis|toeIn|parallel] [--pivot center|left|right]

- A StereoCameraAPI camera 260 cm above an open ground quad (one polygon,
  not a solid), dollying down -Z and panning, with convergence animated
  150 -> 2970 -> 1123 cm and the interaxial with it. The ground is met by the
  frustum's bottom planes at a shallow angle on every frame.
- An open wall (a single quad) along the left side of the street, seen at a
  grazing angle through the left frame edge.
- Closed boxes straddling both frame edges at depths that sweep through the
  convergence distance, so some masks stand just in front of the screen,
  where the section of RF- is a sliver.
- A box riding 1.5 % in front of the convergence distance on the right edge:
  the section of RF- at its mask is a sliver on every frame.
- A box inside a pivot-free transform with a non-uniform scale, so the
  referee's placements are not only translations.
"""
import argparse
import math

from pxr import Gf, Sdf, Usd, UsdGeom, Vt

FOCAL, APERTURE = 35.0, 36.0
EDGE = 0.5 * APERTURE / FOCAL  # |x| / depth of the frame edges


def quad(stage, path, corners):
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.GetPointsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*c) for c in corners]))
    mesh.GetFaceVertexCountsAttr().Set([4])
    mesh.GetFaceVertexIndicesAttr().Set([0, 1, 2, 3])
    return mesh


def box(stage, path, size):
    cube = UsdGeom.Cube.Define(stage, path)
    cube.GetSizeAttr().Set(size)
    return cube


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--mode", default="offAxis", choices=["offAxis", "toeIn", "parallel"])
    ap.add_argument("--pivot", default="center", choices=["center", "left", "right"])
    a = ap.parse_args()
    first, last = 1001, 1001 + a.frames - 1
    frames = range(first, last + 1)
    stage = Usd.Stage.CreateNew(a.out)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetStartTimeCode(first)
    stage.SetEndTimeCode(last)
    stage.SetTimeCodesPerSecond(24)
    stage.SetFramesPerSecond(24)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())

    cam = UsdGeom.Camera.Define(stage, "/World/StereoCam")
    prim = cam.GetPrim()
    prim.SetMetadata("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["StereoCameraAPI"]))
    cam.GetFocalLengthAttr().Set(FOCAL)
    cam.GetHorizontalApertureAttr().Set(APERTURE)
    cam.GetVerticalApertureAttr().Set(20.25)
    cam.GetClippingRangeAttr().Set(Gf.Vec2f(10.0, 100000.0))
    interaxial = prim.CreateAttribute("stereo:interaxial", Sdf.ValueTypeNames.Float)
    convergence = prim.CreateAttribute("stereo:convergenceDistance", Sdf.ValueTypeNames.Float)
    prim.CreateAttribute("stereo:convergenceMode", Sdf.ValueTypeNames.Token, variability=Sdf.VariabilityUniform).Set(a.mode)
    prim.CreateAttribute("stereo:pivot", Sdf.ValueTypeNames.Token, variability=Sdf.VariabilityUniform).Set(a.pivot)
    prim.CreateAttribute("stereo:screenWidth", Sdf.ValueTypeNames.Float).Set(6.21)
    prim.CreateAttribute("stereo:maxPositiveParallax", Sdf.ValueTypeNames.Float).Set(0.065)
    translate = cam.AddTranslateOp()
    rotate = cam.AddRotateYOp()
    for f in frames:
        s = (f - first) / max(1, last - first)
        # Out and back in: 150 cm, 2970 cm at s = 0.625, 1123 cm at the end.
        convergence.Set(150.0 + 2820.0 * math.sin(0.8 * math.pi * s) ** 2, f)
        interaxial.Set(6.5 * (0.8 + 0.6 * s), f)
        translate.Set(Gf.Vec3d(0.0, 260.0, -1400.0 * s), f)
        rotate.Set(4.0 * math.sin(2.0 * math.pi * s), f)

    quad(stage, "/World/Street/Ground", [(-3000, 0, 1500), (3000, 0, 1500), (3000, 0, -8000), (-3000, 0, -8000)])
    quad(stage, "/World/Street/LeftWall", [(-420, 0, 0), (-420, 0, -8000), (-420, 900, -8000), (-420, 900, 0)])

    # Boxes on both frame edges (of the camera's path), sweeping in depth
    # through the convergence distance.
    props = UsdGeom.Xform.Define(stage, "/World/Props")
    for i, (side, depth0, depth1) in enumerate([(-1, 120, 900), (1, 300, 2600), (-1, 1500, 400), (1, 700, 160)]):
        xf = UsdGeom.Xform.Define(stage, "/World/Props/Box%d" % i)
        op = xf.AddTranslateOp()
        for f in frames:
            s = (f - first) / max(1, last - first)
            depth = depth0 + (depth1 - depth0) * s
            z_cam = -1400.0 * s
            op.Set(Gf.Vec3d(side * depth * EDGE, 260.0 + 40.0 * math.sin(3 * s + i), z_cam - depth), f)
        box(stage, "/World/Props/Box%d/Geom" % i, 60.0 + 20.0 * i)
    # A box whose nearest face rides 1.5 % in front of the convergence
    # distance on the right edge: its masks' sections are slivers.
    rider = UsdGeom.Xform.Define(stage, "/World/Props/Rider")
    op = rider.AddTranslateOp()
    for f in frames:
        s = (f - first) / max(1, last - first)
        depth = 0.985 * (150.0 + 2820.0 * math.sin(0.8 * math.pi * s) ** 2) + 20.0
        op.Set(Gf.Vec3d(depth * EDGE, 250.0, -1400.0 * s - depth), f)
    box(stage, "/World/Props/Rider/Geom", 40.0)
    scaled = UsdGeom.Xform.Define(stage, "/World/Props/Scaled")
    scaled.AddTranslateOp().Set(Gf.Vec3d(-260.0, 200.0, -600.0))
    scaled.AddRotateXYZOp().Set(Gf.Vec3f(10.0, 35.0, 0.0))
    scaled.AddScaleOp().Set(Gf.Vec3f(3.0, 0.5, 1.5))
    box(stage, "/World/Props/Scaled/Geom", 50.0)
    stage.GetRootLayer().Save()


if __name__ == "__main__":
    main()
