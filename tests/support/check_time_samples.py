#!/usr/bin/env python3
"""Checks `time_samples.sampled_prims` (python_bridge/time_samples.py)
against pxr's own answer, on a shot whose time samples reach its prims
every way composition can bring them.

    .venv/bin/python tests/support/check_time_samples.py OUT_DIR

Writes OUT_DIR/shot.usda (and the layers it uses), then, for every prim
of the stage that is not an instance proxy, and every attribute of it
that pxr says may vary (`ValueMightBeTimeVarying`), checks that the
bridge would ask pxr about it too: the prim is among `sampled_prims`, or
it lies under value clips (the reader always asks there), or the
attribute's type may hold a spline (`Ts.Spline.IsSupportedValueType`;
the reader asks scalar transform ops, and the check asserts that
`_may_hold_spline` agrees with the type of every op of the stage).

The shot (frames 1 to 4), each case a prim whose attribute varies:
- `/World/Set/Moving`: points sampled in the set layer (a sublayer).
- `/World/Set/Lifted` (an Xform over meshes): its translate sampled by
  the shot's animation layer (a stronger sublayer, offset by 10 frames).
- `/World/Set/Blinking`: visibility sampled by the animation layer.
- `/World/Props/Ref_0` .. `Ref_2`: references to an asset whose body's
  points are sampled in the asset's own layer; `Ref_1`'s asset is
  relocated (`Ref_1/geo` to `Ref_1/moved`); `Inst` is instanceable.
- `/World/Props/Pay`: a payload of the same asset.
- `/World/Props/Var_moving`, `Var_still`: an asset whose variant `moving`
  samples the body's points (selected) and `still` does not.
- `/World/Props/Inherits`, `Specializes`: a class's samples under the
  prim's own static opinions.
- `/World/Props/Internal`: an internal reference to a prim of the
  animation layer.
- `/World/Props/Clipped`: points from a value clip.
- `/World/Set/Spin`: a rotateX op animated by a spline.
And prims that do not vary although a layer samples them: `One` (one
sample), `Overridden` (a stronger default over weaker samples), and 300
static meshes (two chunks and more: the reader's chunks use the answer).

Prints {"shot": path, "prims": N, "attributes": N, "varying": N,
"sampled": N, "answered": N (attributes of prims the answer leaves out:
never asked), "violations": [...], "spline_ops": N, "covered": {case:
bool} (each case's varying attribute reached the check), "budget": {...}
(the answer is not sought for a read of no prim, is when
USDSTEREO_TIME_SAMPLE_SITES=1, is not when it is 0)}."""
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python_bridge"))

import time_samples  # noqa: E402
import usdstereo_bridge as bridge  # noqa: E402
from pxr import Gf, Sdf, Ts, Usd, Vt  # noqa: E402

CUBE_POINTS = [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1), (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)]
CUBE_COUNTS = [4] * 6
CUBE_INDICES = [0, 3, 2, 1, 4, 5, 6, 7, 0, 1, 5, 4, 2, 3, 7, 6, 1, 2, 6, 5, 0, 4, 7, 3]


def points_at(offset):
    return Vt.Vec3fArray([Gf.Vec3f(x + offset, y, z) for x, y, z in CUBE_POINTS])


def mesh_spec(layer, path, points=None, samples=None, topology=True):
    """A Mesh spec at `path`: a default for `points`, or time samples
    (time -> offset), and its topology unless told not to."""
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = Sdf.SpecifierDef
    spec.typeName = "Mesh"
    if points is not None or samples:
        attr = Sdf.AttributeSpec(spec, "points", Sdf.ValueTypeNames.Point3fArray)
        if points is not None:
            attr.default = points_at(points)
        for t, offset in (samples or {}).items():
            layer.SetTimeSample(attr.path, t, points_at(offset))
    if topology:
        Sdf.AttributeSpec(spec, "faceVertexCounts", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray(CUBE_COUNTS)
        Sdf.AttributeSpec(spec, "faceVertexIndices", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray(CUBE_INDICES)
    return spec


def xform_spec(layer, path, specifier=Sdf.SpecifierDef, translate=None):
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = specifier
    if specifier == Sdf.SpecifierDef:
        spec.typeName = "Xform"
    if translate is not None:
        Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = Gf.Vec3d(*translate)
        Sdf.AttributeSpec(spec, "xformOpOrder", Sdf.ValueTypeNames.TokenArray).default = Vt.TokenArray(["xformOp:translate"])
    return spec


def write_shot(out):
    """The shot's layers in `out`; the shot's path."""
    def new(name):
        path = os.path.join(out, name)
        if os.path.exists(path):
            os.unlink(path)
        return Sdf.Layer.CreateNew(path)

    asset = new("asset_anim.usda")
    xform_spec(asset, "/Asset")
    xform_spec(asset, "/Asset/geo")
    mesh_spec(asset, "/Asset/geo/body", samples={1: 0, 2: 1, 3: 2})
    mesh_spec(asset, "/Asset/geo/still", points=0)
    asset.defaultPrim = "Asset"
    asset.Save()

    variants = new("asset_variants.usda")
    root = xform_spec(variants, "/Asset")
    vset = Sdf.VariantSetSpec(root, "motion")
    for name in ("moving", "still"):
        variant = Sdf.VariantSpec(vset, name)
        mesh_spec(variants, variant.primSpec.path.AppendChild("body"), points=0,
                  samples={1: 0, 2: 3} if name == "moving" else None)
    root.variantSetNameList.prependedItems = ["motion"]
    variants.defaultPrim = "Asset"
    variants.Save()

    clip = new("clip.usda")
    mesh_spec(clip, "/Clip/body", samples={1: 0, 2: 1, 3: 2, 4: 3}, topology=False)
    clip.Save()

    anim = new("anim.usda")
    lifted = xform_spec(anim, "/World/Set/Lifted", Sdf.SpecifierOver)
    op = Sdf.AttributeSpec(lifted, "xformOp:translate", Sdf.ValueTypeNames.Double3)
    for t in (1, 2, 3):
        anim.SetTimeSample(op.path, t, Gf.Vec3d(0, t, 0))
    blinking = Sdf.CreatePrimInLayer(anim, "/World/Set/Blinking")
    vis = Sdf.AttributeSpec(blinking, "visibility", Sdf.ValueTypeNames.Token)
    anim.SetTimeSample(vis.path, 1, "inherited")
    anim.SetTimeSample(vis.path, 2, "invisible")
    overridden = Sdf.CreatePrimInLayer(anim, "/World/Set/Overridden")
    Sdf.AttributeSpec(overridden, "points", Sdf.ValueTypeNames.Point3fArray).default = points_at(5)
    mesh_spec(anim, "/World/Source/body", samples={1: 0, 2: 2})
    anim.GetPrimAtPath("/World/Source").specifier = Sdf.SpecifierDef
    anim.GetPrimAtPath("/World/Source").typeName = "Xform"
    # An Xform of the animation layer with a single sample: not a site.
    one = Sdf.CreatePrimInLayer(anim, "/World/Set/One")
    one_attr = Sdf.AttributeSpec(one, "points", Sdf.ValueTypeNames.Point3fArray)
    anim.SetTimeSample(one_attr.path, 1, points_at(7))
    anim.Save()

    scene = new("set.usda")
    xform_spec(scene, "/World")
    xform_spec(scene, "/World/Set")
    for k in range(300):
        mesh_spec(scene, f"/World/Set/Static_{k:03d}", points=k)
        if k % 3 == 0:
            spec = scene.GetPrimAtPath(f"/World/Set/Static_{k:03d}")
            Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = Gf.Vec3d(k, 0, 0)
            Sdf.AttributeSpec(spec, "xformOpOrder", Sdf.ValueTypeNames.TokenArray).default = Vt.TokenArray(["xformOp:translate"])
    mesh_spec(scene, "/World/Set/Moving", samples={1: 0, 2: 4})
    xform_spec(scene, "/World/Set/Lifted", translate=(0, 0, 0))
    mesh_spec(scene, "/World/Set/Lifted/a", points=1)
    mesh_spec(scene, "/World/Set/Lifted/b", points=2)
    mesh_spec(scene, "/World/Set/Blinking", points=3)
    mesh_spec(scene, "/World/Set/Overridden", samples={1: 0, 2: 6})
    mesh_spec(scene, "/World/Set/One", topology=True)
    spin = mesh_spec(scene, "/World/Set/Spin", points=0)
    Sdf.AttributeSpec(spin, "xformOp:rotateX", Sdf.ValueTypeNames.Double)  # its spline: below, through Usd
    Sdf.AttributeSpec(spin, "xformOpOrder", Sdf.ValueTypeNames.TokenArray).default = Vt.TokenArray(["xformOp:rotateX"])
    xform_spec(scene, "/World/Props")
    for k in range(3):
        spec = xform_spec(scene, f"/World/Props/Ref_{k}", translate=(10 * k, 0, 0))
        spec.referenceList.prependedItems = [Sdf.Reference("./asset_anim.usda")]
    inst = xform_spec(scene, "/World/Props/Inst", translate=(0, 10, 0))
    inst.referenceList.prependedItems = [Sdf.Reference("./asset_anim.usda")]
    inst.instanceable = True
    pay = xform_spec(scene, "/World/Props/Pay", translate=(0, 20, 0))
    pay.payloadList.prependedItems = [Sdf.Payload("./asset_anim.usda")]
    for name in ("moving", "still"):
        spec = xform_spec(scene, f"/World/Props/Var_{name}")
        spec.referenceList.prependedItems = [Sdf.Reference("./asset_variants.usda")]
        spec.variantSelections["motion"] = name
    for arc, cls in (("Inherits", "/_AnimClass"), ("Specializes", "/_SpecClass")):
        class_spec = Sdf.CreatePrimInLayer(scene, cls)
        class_spec.specifier = Sdf.SpecifierClass
        mesh_spec(scene, cls + "/body", samples={1: 0, 2: 8}, topology=False)
        scene.GetPrimAtPath(cls + "/body").specifier = Sdf.SpecifierOver
        spec = xform_spec(scene, f"/World/Props/{arc}")
        (spec.inheritPathList if arc == "Inherits" else spec.specializesList).prependedItems = [Sdf.Path(cls)]
        mesh_spec(scene, f"/World/Props/{arc}/body")  # its topology; the points come from the class
    internal = xform_spec(scene, "/World/Props/Internal")
    internal.referenceList.prependedItems = [Sdf.Reference("", "/World/Source")]
    clipped = xform_spec(scene, "/World/Props/Clipped")
    mesh_spec(scene, "/World/Props/Clipped/body")  # its topology; the points come from the clip
    clipped.SetInfo("clips", {"default": {"assetPaths": Sdf.AssetPathArray([Sdf.AssetPath("./clip.usda")]),
                                          "primPath": "/Clip", "active": Vt.Vec2dArray([Gf.Vec2d(1, 0)]),
                                          "times": Vt.Vec2dArray([Gf.Vec2d(1, 1), Gf.Vec2d(4, 4)])}})
    scene.relocates = [(Sdf.Path("/World/Props/Ref_1/geo"), Sdf.Path("/World/Props/Ref_1/moved"))]
    scene.defaultPrim = "World"
    scene.Save()

    shot = new("shot.usda")
    shot.subLayerPaths = ["./anim.usda", "./set.usda"]
    shot.subLayerOffsets[0] = Sdf.LayerOffset(10)
    shot.startTimeCode, shot.endTimeCode = 1, 4
    shot.defaultPrim = "World"
    shot.Save()

    # The spline, authored through Usd (Ts builds it).
    stage = Usd.Stage.Open(shot.identifier)
    stage.SetEditTarget(Usd.EditTarget(scene))
    spline = Ts.Spline()
    for t, v in ((1, 0.0), (4, 90.0)):
        spline.SetKnot(Ts.Knot(time=t, value=v))
    stage.GetPrimAtPath("/World/Set/Spin").GetAttribute("xformOp:rotateX").SetSpline(spline)
    scene.Save()
    return shot.identifier


CASES = {
    "sublayer samples": "/World/Set/Moving.points",
    "stronger sublayer, offset": "/World/Set/Lifted.xformOp:translate",
    "visibility": "/World/Set/Blinking.visibility",
    "reference": "/World/Props/Ref_0/geo/body.points",
    "relocated reference": "/World/Props/Ref_1/moved/body.points",
    "payload": "/World/Props/Pay/geo/body.points",
    "variant": "/World/Props/Var_moving/body.points",
    "inherits": "/World/Props/Inherits/body.points",
    "specializes": "/World/Props/Specializes/body.points",
    "internal reference": "/World/Props/Internal/body.points",
    "value clip": "/World/Props/Clipped/body.points",
    "spline": "/World/Set/Spin.xformOp:rotateX",
}


def main():
    out = os.path.abspath(sys.argv[1])
    os.makedirs(out, exist_ok=True)
    shot = write_shot(out)
    stage = Usd.Stage.Open(shot)
    # Priced against a read of more prims than any: always worth it.
    sampled = time_samples.sampled_prims(stage, 10 ** 12, 1)
    assert sampled is not None, "no Pcp cache to ask"
    # Not sought for a read of no prim (it spares nothing), unless told
    # to; never when told not to.
    budget = {"no_prims": time_samples.sampled_prims(stage, 0, 2) is None}
    for value in ("1", "0"):
        os.environ[time_samples.VARIABLE] = value
        budget[value] = time_samples.sampled_prims(stage, 0, 2)
    del os.environ[time_samples.VARIABLE]
    budget = {"none for no prims": budget["no_prims"], "sought when told": budget["1"] == sampled,
              "none when told not to": budget["0"] is None}
    prims = attributes = varying = answered = spline_ops = 0
    violations, covered = [], {case: False for case in CASES}
    clipped_at = {}
    for prim in Usd.PrimRange.Stage(stage, Usd.PrimDefaultPredicate):
        prims += 1
        path = prim.GetPath().pathString
        parent = prim.GetParent()
        clipped = prim.HasAuthoredMetadata("clips") or clipped_at.get(parent.GetPath().pathString, False)
        clipped_at[path] = clipped
        asked = clipped or path in sampled
        for attr in prim.GetAttributes():
            attributes += 1
            name = attr.GetName()
            spline_type = Ts.Spline.IsSupportedValueType(attr.GetTypeName().type)
            if name.startswith("xformOp:"):
                spline_ops += spline_type
                if spline_type and not bridge._may_hold_spline(name):
                    violations.append(f"{attr.GetPath()}: a spline may animate it, and the reader would not ask")
            if not asked:
                answered += 1
            if attr.ValueMightBeTimeVarying():
                varying += 1
                for case, where in CASES.items():
                    if where == attr.GetPath().pathString:
                        covered[case] = True
                if not (asked or spline_type):
                    violations.append(f"{attr.GetPath()}: varies, and the reader would not ask")
    print(json.dumps({"shot": shot, "prims": prims, "attributes": attributes, "varying": varying,
                      "sampled": len(sampled), "answered": answered, "violations": violations,
                      "spline_ops": spline_ops, "covered": covered, "budget": budget}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
