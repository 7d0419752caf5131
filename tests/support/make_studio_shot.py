#!/usr/bin/env python3
"""Writes shots as studios deliver them, for the composition tests
(tests/integration/composition.rs), with pxr.

Usage: python make_studio_shot.py OUTDIR    (prints a JSON object of paths)

OUTDIR/shot.usda: a StereoCameraAPI camera /World/Cam (frames 1-3, the
camera of tests/bad_stages/good_rig.usda) over
- /World/Looks (Scope): Mat references a look file that is missing, MatX a
  MaterialX file that exists but usd-core cannot open (notes);
- /World/Key: a DistantLight whose light rig reference is missing (a note);
- /World/King: a component as the OpenChessSet authors its pieces: Geom, and
  an empty Scope Materials referencing </MaterialX/Materials> of the .mtlx
  file, bound per shadingVariant (a note: a MaterialX file holds looks only);
- /World/Chair (Xform): a payload that is missing (a warning); write it with
  `python make_studio_shot.py OUTDIR --chair` and the chair (a box at the
  left frame edge) appears;
- /World/Table (Xform): a search-path reference @props/table.usda@, found
  in OUTDIR/search (a box at the right frame edge; a warning without it);
- /World/Mystery (typeless): a reference that is missing on a prim with no
  composed children (a warning: anything may have been there);
- /World/Packaged: a reference to OUTDIR/prop.usdz (a box at the left edge);
- /World/Switch: variant set `side` (authored selection `left`): a box at
  the left or the right frame edge.
OUTDIR/shot_side_right.usda: the shot with `side = "right"` selected (what
`--variant /World/Switch:side=right` must compose to, for the reference).
OUTDIR/shot_pkg.usdz: a whole shot as a package: camera, a box at the left
edge, a packaged reference to parts/box.usda (a box at the right edge) and
a Material referencing a MaterialX file the package does not hold.
"""
import json
import os
import sys

from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade

# good_rig.usda's camera: the frame's half width at depth d is d * 18/35.
HALF_WIDTH_PER_DEPTH = 18.0 / 35.0
BOX = 0.4


def camera(stage):
    cam = UsdGeom.Camera.Define(stage, "/World/Cam")
    cam.CreateFocalLengthAttr(35.0)
    cam.CreateHorizontalApertureAttr(36.0)
    cam.CreateVerticalApertureAttr(20.25)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.1, 1000.0))
    p = cam.GetPrim()
    p.SetMetadata("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["StereoCameraAPI"]))
    p.CreateAttribute("stereo:interaxial", Sdf.ValueTypeNames.Float).Set(0.065)
    p.CreateAttribute("stereo:convergenceDistance", Sdf.ValueTypeNames.Float).Set(5.0)


def metadata(stage):
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(3)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)


def edge_box(stage, path, side, depth):
    """A box straddling the left (-1) or right (+1) frame edge at `depth`:
    it reaches into that side's negative rivalry frustum."""
    cube = UsdGeom.Cube.Define(stage, path)
    cube.CreateSizeAttr(BOX)
    UsdGeom.XformCommonAPI(cube).SetTranslate(Gf.Vec3d(side * HALF_WIDTH_PER_DEPTH * depth, 0.0, -depth))
    return cube


def asset(path, root, build):
    """A layer with one root Xform (its defaultPrim) built by `build`."""
    s = Usd.Stage.CreateNew(path)
    metadata(s)
    s.SetDefaultPrim(UsdGeom.Xform.Define(s, root).GetPrim())
    build(s)
    s.GetRootLayer().Save()


MTLX = """<?xml version="1.0"?>
<materialx version="1.38">
  <standard_surface name="King_surface" type="surfaceshader"/>
  <surfacematerial name="King_mat" type="material">
    <input name="surfaceshader" type="surfaceshader" nodename="King_surface"/>
  </surfacematerial>
</materialx>
"""


def package(usdz, files):
    """A .usdz of `files` [(path on disk, path in the package)]; the first is
    the package's root layer."""
    with Sdf.ZipFileWriter.CreateNew(usdz) as z:
        for src, inside in files:
            z.AddFile(src, inside)


def main(out, chair):
    out = os.path.abspath(out)
    os.makedirs(os.path.join(out, "looks"), exist_ok=True)
    os.makedirs(os.path.join(out, "search", "props"), exist_ok=True)
    os.makedirs(os.path.join(out, "build", "parts"), exist_ok=True)
    chair_path = os.path.join(out, "chair_payload.usda")
    if chair:
        asset(chair_path, "/Chair", lambda s: edge_box(s, "/Chair/Seat", -1, 2.0))
        print(json.dumps({"chair": chair_path}))
        return
    with open(os.path.join(out, "looks", "King_mat.mtlx"), "w") as f:
        f.write(MTLX)
    asset(os.path.join(out, "search", "props", "table.usda"), "/Table", lambda s: edge_box(s, "/Table/Top", 1, 2.5))
    prop = os.path.join(out, "build", "prop.usda")
    asset(prop, "/Prop", lambda s: edge_box(s, "/Prop/Body", -1, 3.0))
    package(os.path.join(out, "prop.usdz"), [(prop, "prop.usda")])

    shot = os.path.join(out, "shot.usda")
    s = Usd.Stage.CreateNew(shot)
    metadata(s)
    s.SetDefaultPrim(UsdGeom.Xform.Define(s, "/World").GetPrim())
    camera(s)
    UsdGeom.Scope.Define(s, "/World/Looks")
    UsdShade.Material.Define(s, "/World/Looks/Mat").GetPrim().GetReferences().AddReference("./looks/missing_look.usda")
    UsdShade.Material.Define(s, "/World/Looks/MatX").GetPrim().GetReferences().AddReference(
        "./looks/King_mat.mtlx", "/MaterialX/Materials/King_mat")
    UsdLux.DistantLight.Define(s, "/World/Key").GetPrim().GetReferences().AddReference("./lights/key_rig.usda")
    king = UsdGeom.Xform.Define(s, "/World/King").GetPrim()
    Usd.ModelAPI(king).SetKind("component")
    render = UsdGeom.Cube.Define(s, "/World/King/Geom/Render")
    UsdGeom.XformCommonAPI(render).SetTranslate(Gf.Vec3d(0.0, 0.0, -10.0))
    UsdGeom.Scope.Define(s, "/World/King/Materials").GetPrim().GetReferences().AddReference(
        "./looks/King_mat.mtlx", "/MaterialX/Materials")
    shading = king.GetVariantSets().AddVariantSet("shadingVariant")
    for name in ("Black", "White"):
        shading.AddVariant(name)
        shading.SetVariantSelection(name)
        with shading.GetVariantEditContext():
            UsdShade.MaterialBindingAPI.Apply(render.GetPrim()).GetDirectBindingRel().SetTargets([f"/World/King/Materials/M_King_{name[0]}"])
    shading.SetVariantSelection("Black")
    UsdGeom.Xform.Define(s, "/World/Chair").GetPrim().GetPayloads().AddPayload("./chair_payload.usda")
    UsdGeom.Xform.Define(s, "/World/Table").GetPrim().GetReferences().AddReference("props/table.usda")
    s.DefinePrim("/World/Mystery").GetReferences().AddReference("./mystery.usda")
    s.DefinePrim("/World/Packaged").GetReferences().AddReference("./prop.usdz")
    switch = UsdGeom.Xform.Define(s, "/World/Switch").GetPrim()
    vset = switch.GetVariantSets().AddVariantSet("side")
    for name, side in (("left", -1), ("right", 1)):
        vset.AddVariant(name)
        vset.SetVariantSelection(name)
        with vset.GetVariantEditContext():
            edge_box(s, "/World/Switch/Box", side, 1.5)
    vset.SetVariantSelection("left")
    s.GetRootLayer().Save()

    right = os.path.join(out, "shot_side_right.usda")
    r = Sdf.Layer.CreateNew(right)
    r.subLayerPaths = ["./shot.usda"]
    for key in ("upAxis", "metersPerUnit"):
        r.pseudoRoot.SetInfo(key, s.GetRootLayer().pseudoRoot.GetInfo(key))
    r.startTimeCode, r.endTimeCode = 1, 3
    spec = Sdf.CreatePrimInLayer(r, "/World/Switch")
    spec.specifier = Sdf.SpecifierOver
    spec.variantSelections["side"] = "right"
    r.Save()

    root = os.path.join(out, "build", "shot_pkg.usda")
    p = Usd.Stage.CreateNew(root)
    metadata(p)
    p.SetDefaultPrim(UsdGeom.Xform.Define(p, "/World").GetPrim())
    camera(p)
    edge_box(p, "/World/Near", -1, 1.5)
    p.DefinePrim("/World/Part").GetReferences().AddReference("./parts/box.usda")
    UsdShade.Material.Define(p, "/World/Looks/Mat").GetPrim().GetReferences().AddReference("./looks/pkg_mat.mtlx")
    p.GetRootLayer().Save()
    part = os.path.join(out, "build", "parts", "box.usda")
    asset(part, "/Part", lambda s: edge_box(s, "/Part/Box", 1, 2.0))
    usdz = os.path.join(out, "shot_pkg.usdz")
    package(usdz, [(root, "shot_pkg.usda"), (part, "parts/box.usda")])

    print(json.dumps({"shot": shot, "side_right": right, "usdz_shot": usdz, "search": os.path.join(out, "search"),
                      "chair": chair_path}))


if __name__ == "__main__":
    main(sys.argv[1], "--chair" in sys.argv[2:])
