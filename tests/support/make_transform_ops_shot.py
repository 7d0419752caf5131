#!/usr/bin/env python3
"""Writes a shot whose geometry is placed the ways production exports place
it, for `composition::transform_ops_of_production_exports_match_the_reference`
(tests/integration/composition.rs). Each box sits at a side edge of the frame
in front of the screen, over the bench's crane shot (bench/make_scenes.py),
and each is placed by one of these:

- `Pivot`: Maya's pivot stack `translate, translate:pivot, rotateXYZ,
  scale, !invert!translate:pivot`. Its translate and rotateXYZ are
  sampled on every frame.
- `Moving/Fixed`: `!resetXformStack!` and a matrix op, below an Xform
  that moves 40 m away over the frames. The box must stay where it is.
- `Inverted`: a matrix op followed by `!invert!` of another one.
- `Oriented`: translate and a quaternion `orient` sampled on every frame.
- `Inactive`: a box that would violate, made inactive (`active = false`).
  It must not count.
- `Offset`: a reference to an asset whose translate is sampled on asset
  times 0 to 48. The reference's layer offset (offset 1001, scale 0.5)
  plays them over frames 1001 to 1025. The box slides in from beyond the
  right edge and reaches it at asset time 24 (frame 1013).

/World/Ops is placed by a matrix op sampled on every frame: the camera's
world transform. So the boxes are authored in camera space (metres, -Z
forward, +Y up), and all but `Fixed` stay at the frame's edges. `Fixed`
resets the stack: it stays where the camera was on the first frame.

    .venv/bin/python tests/support/make_transform_ops_shot.py OUT_DIR

Writes OUT_DIR/shot_camera.usda, OUT_DIR/asset_anim.usda, OUT_DIR/shot.usda
and OUT_DIR/far.usda (the same shot 36 km from the origin). Prints
{"shot": path, "far": path, "boxes": [names of the boxes that may count]}.
"""
import json
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "bench"))

import make_scenes  # noqa: E402
from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: E402

FIRST = make_scenes.F0
# The boxes' depth in front of the camera, metres (the screen plane is at
# the convergence distance, farther away).
DEPTH = 3.0
# A box's edge, metres.
SIZE = 0.8
# Where far.usda moves the whole shot, metres.
FAR_OFFSET = (20000.0, 5.0, -30000.0)


def edge(camera, side, height=0.0):
    """A point at DEPTH on the frame's `side` edge ("left" or "right": only
    the side edges make window violations), `height` metres above the
    frame's middle, in camera space."""
    cam = UsdGeom.Camera(camera)
    t = Usd.TimeCode(FIRST)
    half_w = 0.5 * cam.GetHorizontalApertureAttr().Get(t) / cam.GetFocalLengthAttr().Get(t) * DEPTH
    return Gf.Vec3d(-half_w if side == "left" else half_w, height, -DEPTH)


def box(stage, path):
    """A closed box mesh of edge SIZE centred on its origin."""
    pts, counts, indices = make_scenes.box_mesh(1)
    mesh = UsdGeom.Mesh.Define(stage, path)
    centred = (pts - [0.0, 0.5, 0.0]) * SIZE
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(centred))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices))
    return mesh


def frames():
    return [Usd.TimeCode(FIRST + k) for k in range(25)]


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    shot_camera = os.path.join(out, "shot_camera.usda")
    make_scenes.write_shot(shot_camera)
    camera_stage = Usd.Stage.Open(shot_camera)
    camera = camera_stage.GetPrimAtPath("/World/StereoCam")
    camera_world = UsdGeom.XformCache(Usd.TimeCode(FIRST)).GetLocalToWorldTransform(camera)

    # The asset the `Offset` box references: its own time codes 0 to 48.
    asset_path = os.path.join(out, "asset_anim.usda")
    asset = Usd.Stage.CreateNew(asset_path)
    asset_box = box(asset, "/Asset")
    asset.SetDefaultPrim(asset_box.GetPrim())
    slide = asset_box.AddTranslateOp()
    # From beyond the right edge to it by asset time 24 (frame 1013).
    start, end = edge(camera, "right", -1.2) + Gf.Vec3d(2.0, 0.0, 0.0), edge(camera, "right", -1.2)
    for k in range(49):
        slide.Set(start + (end - start) * min(1.0, k / 24.0), Usd.TimeCode(k))
    asset.GetRootLayer().Save()

    shot_path = os.path.join(out, "shot.usda")
    stage = Usd.Stage.CreateNew(shot_path)
    stage.GetRootLayer().subLayerPaths.append("./shot_camera.usda")
    stage.SetStartTimeCode(FIRST)
    stage.SetEndTimeCode(make_scenes.F1)
    stage.SetTimeCodesPerSecond(make_scenes.FPS)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    # /World/Ops follows the camera: its matrix op is sampled on every frame.
    ops = UsdGeom.Xform.Define(stage, "/World/Ops")
    follow = ops.AddTransformOp()
    for t in frames():
        follow.Set(UsdGeom.XformCache(t).GetLocalToWorldTransform(camera), t)

    # Maya's pivot stack; the translate is solved so that the pivot's
    # rotation leaves the box's centre on the left edge at the first frame.
    pivot = box(stage, "/World/Ops/Pivot")
    translate = pivot.AddTranslateOp()
    pivot_op = pivot.AddTranslateOp(opSuffix="pivot")
    rotate = pivot.AddRotateXYZOp()
    pivot.AddScaleOp().Set(Gf.Vec3f(1.0, 1.5, 1.0))
    pivot.AddTranslateOp(opSuffix="pivot", isInverseOp=True)
    pivot_at = Gf.Vec3d(0.4, 0.0, 0.0)
    pivot_op.Set(pivot_at)
    for k, t in enumerate(frames()):
        angles = Gf.Vec3f(3.0 * k, 7.0 * k, 2.0 * k)
        rotate.Set(angles, t)
        turned = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d.XAxis(), angles[0]) * Gf.Rotation(Gf.Vec3d.YAxis(), angles[1])
                                         * Gf.Rotation(Gf.Vec3d.ZAxis(), angles[2])).Transform(-pivot_at)
        translate.Set(edge(camera, "left") - pivot_at - turned + Gf.Vec3d(0.0, 0.01 * k, 0.0), t)

    # A reset transform stack below a moving parent: the box stays put.
    moving = UsdGeom.Xform.Define(stage, "/World/Ops/Moving")
    away = moving.AddTranslateOp()
    for k, t in enumerate(frames()):
        away.Set(Gf.Vec3d(40.0 * k / 24.0, 0.0, 0.0), t)
    fixed = box(stage, "/World/Ops/Moving/Fixed")
    fixed.SetResetXformStack(True)
    fixed.AddTransformOp().Set(Gf.Matrix4d().SetTranslate(edge(camera, "right", 1.2)) * camera_world)

    # A matrix op, then the inverse of another.
    inverted = box(stage, "/World/Ops/Inverted")
    lift = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d.ZAxis(), 30.0)) * Gf.Matrix4d().SetTranslate(Gf.Vec3d(0.0, 2.0, 0.0))
    # Applied to points in order: first inverse(lift), then placed: the
    # net is lift^-1 * placed (row vectors), so `placed` carries lift.
    placed = lift * Gf.Matrix4d().SetTranslate(edge(camera, "left", 1.2))
    inverted.AddTransformOp(opSuffix="placed").Set(placed)
    # An inverse op takes no value of its own: it inverts its attribute's.
    inverted.GetPrim().CreateAttribute("xformOp:transform:lift", Sdf.ValueTypeNames.Matrix4d, custom=False).Set(lift)
    inverted.AddTransformOp(opSuffix="lift", isInverseOp=True)

    # A quaternion orient sampled on every frame.
    oriented = box(stage, "/World/Ops/Oriented")
    oriented.AddTranslateOp().Set(edge(camera, "right"))
    orient = oriented.AddOrientOp()
    for k, t in enumerate(frames()):
        a = math.radians(5.0 * k)
        orient.Set(Gf.Quatf(math.cos(a / 2), 0.0, math.sin(a / 2), 0.0), t)

    # Inactive: never counts, though it stands across the left edge, nearer.
    inactive = box(stage, "/World/Ops/Inactive")
    inactive.AddTranslateOp().Set(edge(camera, "left", -1.2) * (2.0 / 3.0))
    inactive.GetPrim().SetActive(False)

    # A reference whose layer offset retimes the asset's animation.
    offset = stage.DefinePrim("/World/Ops/Offset")
    offset.GetReferences().AddReference(Sdf.Reference("./asset_anim.usda", layerOffset=Sdf.LayerOffset(FIRST, 0.5)))

    stage.GetRootLayer().Save()

    # The same shot 36 km from the origin (a set laid out at survey
    # coordinates): the camera and the boxes move together.
    far_path = os.path.join(out, "far.usda")
    far = Sdf.Layer.CreateNew(far_path)
    far.subLayerPaths.append("./shot.usda")
    far.startTimeCode, far.endTimeCode, far.timeCodesPerSecond = FIRST, make_scenes.F1, make_scenes.FPS
    world = Sdf.CreatePrimInLayer(far, "/World")
    Sdf.AttributeSpec(world, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = FAR_OFFSET
    Sdf.AttributeSpec(world, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform).default = ["xformOp:translate"]
    far.Save()
    print(json.dumps({"shot": shot_path, "far": far_path, "boxes": ["Pivot", "Fixed", "Inverted", "Oriented", "Offset"]}))


if __name__ == "__main__":
    main()
