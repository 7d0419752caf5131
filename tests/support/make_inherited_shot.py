#!/usr/bin/env python3
"""Writes a shot whose drawn prims depend on what ancestors hand down:
purpose, visibility and transform, through typeless prims, blocked and
ignored opinions, animated visibility and unused animated ops, meshes
with no transform ops of their own beside one with its own, and meshes
with GeomSubsets and meshes below them, a point instancer, an instance
and meshes below a mesh (one of them animated), and a mesh below a prim
the tool marks as its own.

    .venv/bin/python tests/support/make_inherited_shot.py OUT_DIR [--crowd N [--bad-curve]]

The shot sublayers sample_stages/street_offaxis.usda and adds, under
/World/Pass, copies (internal references) of two prims that violate the
window there: /World/Props/ParkedVan (static) and /World/Props/Truck (its
own animated translate). Each copy sits below one case of inheritance; the
exact reference (tests/support/reference.py, which asks pxr's
ComputePurpose, ComputeVisibility and ComputeLocalToWorldTransform per
prim) says which are drawn. Prints {"shot", "drawn", "hidden"}: the copies
that must be drawn on some frame and those never drawn.

--crowd N adds N small static meshes far behind the street, half before
the cases and half after: a stage of that many gprims is read by several
processes (the bridge's SceneReader.read_stage), with the cases in
different chunks. --bad-curve ends the crowd with a BasisCurves whose
curveVertexCounts do not add up to its points (a bad input met in a
worker's chunk).
"""
import json
import os
import sys

from pxr import Sdf, Usd, UsdGeom

HERE = os.path.dirname(os.path.abspath(__file__))
STREET = os.path.join(HERE, "..", "..", "sample_stages", "street_offaxis.usda")
VAN, TRUCK = "/World/Props/ParkedVan", "/World/Props/Truck"


def copy(stage, path, source):
    prim = stage.DefinePrim(path, "Mesh")
    prim.GetReferences().AddInternalReference(source)
    return path


def morphing_copy(stage, path, first):
    """A copy of the van whose points slide 40 units left over 24 frames
    and which loses its second half of faces from frame 30 on."""
    copy(stage, path, VAN)
    van = UsdGeom.Mesh(stage.GetPrimAtPath(VAN))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(path))
    points = van.GetPointsAttr().Get()
    counts, indices = list(van.GetFaceVertexCountsAttr().Get()), list(van.GetFaceVertexIndicesAttr().Get())
    mesh.GetPointsAttr().Set(points, first)
    mesh.GetPointsAttr().Set([(x - 40.0, y, z) for x, y, z in points], first + 24)
    kept = len(counts) - len(counts) // 2
    mesh.GetFaceVertexCountsAttr().Set(counts, first)
    mesh.GetFaceVertexCountsAttr().Set(counts[:kept], first + 30)
    mesh.GetFaceVertexIndicesAttr().Set(indices, first)
    mesh.GetFaceVertexIndicesAttr().Set(indices[:sum(counts[:kept])], first + 30)
    return path


def crowd(stage, root, n):
    """n one-triangle meshes 5 km behind the street (never violating)."""
    UsdGeom.Scope.Define(stage, root)
    for k in range(n):
        m = UsdGeom.Mesh.Define(stage, f"{root}/M{k:05d}")
        x, y = (k % 50) * 4.0, (k // 50) * 4.0
        m.CreatePointsAttr([(x, y, -5000.0), (x + 1, y, -5000.0), (x, y + 1, -5000.0)])
        m.CreateFaceVertexCountsAttr([3])
        m.CreateFaceVertexIndicesAttr([0, 1, 2])


def main():
    out = sys.argv[1]
    n_crowd = int(sys.argv[sys.argv.index("--crowd") + 1]) if "--crowd" in sys.argv else 0
    path = os.path.join(out, "inherited.usda")
    stage = Usd.Stage.CreateNew(path)
    layer = stage.GetRootLayer()
    layer.subLayerPaths.append(os.path.relpath(STREET, out))
    street = Sdf.Layer.FindOrOpen(STREET)
    layer.startTimeCode, layer.endTimeCode = street.startTimeCode, street.endTimeCode
    layer.timeCodesPerSecond = street.timeCodesPerSecond
    stage.SetMetadata("upAxis", street.pseudoRoot.GetInfo("upAxis"))
    stage.SetMetadata("metersPerUnit", street.pseudoRoot.GetInfo("metersPerUnit"))
    first = street.startTimeCode
    drawn, hidden = [], []

    if n_crowd:
        crowd(stage, "/World/CrowdBefore", n_crowd // 2)
    UsdGeom.Scope.Define(stage, "/World/Pass")
    # A typeless prim is not Imageable: its purpose and visibility
    # attributes are not opinions (pxr ignores them; so must the pass).
    t = stage.DefinePrim("/World/Pass/TypelessPurpose")
    t.CreateAttribute("purpose", Sdf.ValueTypeNames.Token).Set("guide")
    drawn.append(copy(stage, "/World/Pass/TypelessPurpose/Van", VAN))
    t = stage.DefinePrim("/World/Pass/TypelessInvisible")
    t.CreateAttribute("visibility", Sdf.ValueTypeNames.Token).Set("invisible")
    drawn.append(copy(stage, "/World/Pass/TypelessInvisible/Van", VAN))
    # A blocked purpose is no opinion: the fallback, nothing inherited.
    x = UsdGeom.Xform.Define(stage, "/World/Pass/BlockedGuide")
    x.CreatePurposeAttr("guide")
    x.GetPurposeAttr().Block()
    drawn.append(copy(stage, "/World/Pass/BlockedGuide/Van", VAN))
    # Guide and proxy reach down through a typeless prim.
    UsdGeom.Xform.Define(stage, "/World/Pass/GuideAbove").CreatePurposeAttr("guide")
    stage.DefinePrim("/World/Pass/GuideAbove/Typeless")
    hidden.append(copy(stage, "/World/Pass/GuideAbove/Typeless/Van", VAN))
    UsdGeom.Scope.Define(stage, "/World/Pass/ProxyAbove").CreatePurposeAttr("proxy")
    hidden.append(copy(stage, "/World/Pass/ProxyAbove/Van", VAN))
    # Invisible on an Imageable grandparent, through a typeless prim.
    UsdGeom.Xform.Define(stage, "/World/Pass/Hidden").CreateVisibilityAttr("invisible")
    stage.DefinePrim("/World/Pass/Hidden/Typeless")
    hidden.append(copy(stage, "/World/Pass/Hidden/Typeless/Truck", TRUCK))
    # Visibility animated two levels up: the truck blinks off mid-shot.
    blink = UsdGeom.Xform.Define(stage, "/World/Pass/Blink").CreateVisibilityAttr()
    for k, v in ((0, "inherited"), (20, "invisible"), (30, "inherited")):
        blink.Set(v, first + k)
    stage.DefinePrim("/World/Pass/Blink/Typeless")
    drawn.append(copy(stage, "/World/Pass/Blink/Typeless/Truck", TRUCK))
    # An animated op that xformOpOrder does not use moves nothing.
    x = UsdGeom.Xform.Define(stage, "/World/Pass/UnusedOp")
    x.AddTranslateOp().Set((-40.0, 0.0, 0.0))
    spin = x.GetPrim().CreateAttribute("xformOp:rotateY", Sdf.ValueTypeNames.Double)
    spin.Set(0.0, first)
    spin.Set(90.0, first + 40)
    drawn.append(copy(stage, "/World/Pass/UnusedOp/Van", VAN))
    # An animated ancestor moves a static mesh through a typeless prim.
    x = UsdGeom.Xform.Define(stage, "/World/Pass/Slide")
    op = x.AddTranslateOp()
    op.Set((0.0, 0.0, 0.0), first)
    op.Set((60.0, 0.0, -300.0), first + 47)
    stage.DefinePrim("/World/Pass/Slide/Typeless")
    drawn.append(copy(stage, "/World/Pass/Slide/Typeless/Van", VAN))
    # A gprim under a gprim: its parent's transform, then its own.
    drawn.append(copy(stage, "/World/Pass/Slide/Typeless/Van/Van", VAN))
    # A run of siblings under a moving parent: a mesh with no transform ops
    # of its own lies where its parent does, the one between them with its
    # own animated translate does not.
    x = UsdGeom.Xform.Define(stage, "/World/Pass/Row")
    op = x.AddTranslateOp()
    op.Set((0.0, 0.0, 0.0), first)
    op.Set((-50.0, 0.0, 200.0), first + 40)
    for name, source in (("Van", VAN), ("Truck", TRUCK), ("VanAfter", VAN)):
        drawn.append(copy(stage, f"/World/Pass/Row/{name}", source))
    # A mesh's GeomSubsets draw nothing. A mesh below a typeless prim below
    # a mesh has both meshes' states (the typeless prim's purpose is no
    # opinion): drawn below a drawn mesh, hidden below a hidden one.
    UsdGeom.Scope.Define(stage, "/World/Pass/Subsets")
    for name, visible in (("Van", True), ("HiddenVan", False)):
        van = copy(stage, f"/World/Pass/Subsets/{name}", VAN)
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(van))
        if not visible:
            mesh.CreateVisibilityAttr("invisible")
        for k in range(2):
            UsdGeom.Subset.Define(stage, f"{van}/Part{k}").CreateIndicesAttr(list(range(k, 12, 2)))
        loose = stage.DefinePrim(f"{van}/Loose")
        loose.CreateAttribute("purpose", Sdf.ValueTypeNames.Token).Set("guide")
        (drawn if visible else hidden).extend([van, copy(stage, f"{van}/Loose/Van", VAN)])
    # Below a mesh the plan looks no further: what may draw there is found
    # by the bridge, in the walk's order (a point instancer, an instance,
    # a mesh below a point instancer's sibling).
    host = copy(stage, "/World/Pass/Below/Host", VAN)
    scatter = UsdGeom.PointInstancer.Define(stage, f"{host}/Scatter")
    scatter.CreatePrototypesRel().SetTargets([copy(stage, f"{host}/Scatter/Protos/Van", VAN)])
    scatter.CreateProtoIndicesAttr([0, 0])
    scatter.CreatePositionsAttr([(0.0, 0.0, 0.0), (0.0, 0.0, 6.0)])
    stage.CreateClassPrim("/_KeptVan")
    copy(stage, "/_KeptVan/Van", VAN)
    kept = stage.DefinePrim(f"{host}/Kept", "Xform")
    kept.GetReferences().AddInternalReference("/_KeptVan")
    kept.SetInstanceable(True)
    drawn.extend([host, copy(stage, f"{host}/Kept2", VAN)])
    # Meshes only below a mesh are read with its chunk; one of them read on
    # every frame sends the whole mesh back to the bridge.
    outer = copy(stage, "/World/Pass/Below/Outer", VAN)
    drawn.extend([outer, copy(stage, f"{outer}/Inner", VAN)])
    outer = copy(stage, "/World/Pass/Below/OuterOfMorph", VAN)
    drawn.extend([outer, morphing_copy(stage, f"{outer}/Morph", first)])
    # What the tool generated (its customData mark) is never drawn, nor
    # anything below it.
    x = UsdGeom.Xform.Define(stage, "/World/Pass/Generated")
    x.GetPrim().SetCustomData({"usdstereo:generated": True})
    hidden.append(copy(stage, "/World/Pass/Generated/Van", VAN))
    # Points and topology animated, as an FX cache's: read on every frame
    # (and, in a crowd, left out of its chunk and streamed).
    drawn.append(morphing_copy(stage, "/World/Pass/Morph", first))
    if n_crowd:
        crowd(stage, "/World/CrowdAfter", n_crowd - n_crowd // 2)
        if "--bad-curve" in sys.argv:
            tangle = UsdGeom.BasisCurves.Define(stage, "/World/CrowdAfter/Tangle")
            tangle.CreateTypeAttr("linear")
            tangle.CreatePointsAttr([(0.0, 0.0, -5000.0), (1.0, 0.0, -5000.0), (2.0, 0.0, -5000.0)])
            tangle.CreateCurveVertexCountsAttr([2, 2])
    layer.Save()
    print(json.dumps({"shot": path, "drawn": drawn, "hidden": hidden}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
