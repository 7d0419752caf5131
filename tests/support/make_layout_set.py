#!/usr/bin/env python3
"""Writes a small layout set as a layout department ships it, for the
composition tests (tests/integration/composition.rs): the writer of bench
case h (`bench/make_scenes.py`, `write_layout_set`) at a size the exact
reference reads in seconds, over the bench's 240-frame crane shot.

    .venv/bin/python tests/support/make_layout_set.py OUT_DIR

OUT_DIR/shot_camera.usda: the crane shot (a StereoCameraAPI rig that
starts at street level, so the set's near boxes violate the window).
OUT_DIR/scene_h.usdc, OUT_DIR/h_assets/: 60 payloads of 4 component
assets in 10 district Xforms (a `lod` variant set selecting 3 meshes of
2, materials, primvars, bound GeomSubsets), placed by translate, rotateY
and scale; every third one's translate sampled on every frame.
OUT_DIR/set.usda: the set in a group that scales it to a fifth across
(its heights kept) and moves it 12 m towards the camera's start, so that
its near boxes cut the frame's edges on the first frames, moving ones
among them.
OUT_DIR/instanced.usda: the same with every placement instanceable (its
assets' meshes are then read once, as prototypes).

With `--placements N` (N >= 128) the set has N payloads, enough for a read
in parts (python_bridge/parts.py: blocks of 32 payloads dealt in turn to
the bridge and its worker), and beside set.usda come the shots that take
the read in parts down each of its paths (placement k lies in block
k // 32, the worker's when that is odd):
- skeleton.usda: a mesh and a group holding a mesh of the set's own
  layer among the payloads (they break a block), a point instancer
  beside the set (a cut by masks must not open it up) and a hidden
  district;
- instancer.usda: a PointInstancer inside placement 40 (a worker's block
  hands it back to the bridge);
- alone.usda: a mesh whose points move, inside placement 41 (its chunk
  leaves it to the bridge, which loads its payload);
- missing.usda: placements 3 and 45 load a payload (or reference) that
  does not exist (a composition error on each side);
- pebbles.usda: 100 sibling placements of a mesh asset in district 5
  (with masks, a run of gprims that are roots, across blocks);
- rig.usda: the stereo camera inside placement 40 and none outside the
  set (the rig is not found outside it: the stage is read whole);
- two_rigs.usda: the shot's stereo camera and a second one inside
  placement 41 (several cameras, which the whole stage's search reports,
  found by a worker's walk of its block);
- variants.usda: every third placement from the second on selects its
  asset's low `lod` (placements of one asset that share it two ways,
  python_bridge/shared_assets.py);
- overrides.usda: placements 40 to 43 hold a box of their own and 44 to
  47 hide their asset's geometry (placements of one asset that differ
  below them, in one layer: none of them shares it).

    .venv/bin/python tests/support/make_layout_set.py OUT_DIR --placements 200 [--references]

With `--references` every placement references its asset instead (a set
as a studio's is, bench case f): it is then cut by population masks.
With `--assets N` the placements are of N assets (placement k of asset
k % N), not 4.

Prints {"set": path, "instanced": path, "moving": N} and, with
--placements, "parts": {name: path}."""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "bench"))

import make_scenes  # noqa: E402
from pxr import Gf, Sdf, Vt  # noqa: E402

ASSETS, PLACEMENTS, MESHES, MOVING_EVERY = 4, 60, 3, 3
SET_SCALE = (0.2, 1.0, 0.2)
SET_OFFSET = (2.0, 0.0, 12.0)


def shot_layer(path, under):
    """A new layer at `path` over the layer `under`, with the bench shot's
    frame range and rate."""
    layer = Sdf.Layer.CreateNew(path)
    layer.subLayerPaths.append(under)
    layer.startTimeCode, layer.endTimeCode = make_scenes.F0, make_scenes.F1
    layer.timeCodesPerSecond = make_scenes.FPS
    return layer


def as_references(scene):
    """Makes every payload of the set's layer at `scene` a reference."""
    layer = Sdf.Layer.FindOrOpen(scene)
    with Sdf.ChangeBlock():
        for district in layer.GetPrimAtPath("/World/Set").nameChildren:
            for spec in district.nameChildren:
                for payload in spec.payloadList.prependedItems:
                    spec.referenceList.Prepend(Sdf.Reference(payload.assetPath, payload.primPath))
                spec.payloadList.ClearEdits()
    layer.Save()


def parts_cases(out, placements, references):
    """The shots over set.usda that take a read in parts down each path
    (the module's doc); {name: path}."""
    T = Sdf.ValueTypeNames

    def placement(k):
        return f"/World/Set/district{k * 10 // placements}/A{k:05d}"

    def box(layer, path, frames=None):
        mesh = Sdf.CreatePrimInLayer(layer, path)
        mesh.specifier, mesh.typeName = Sdf.SpecifierDef, "Mesh"
        pts = [(-1, 0, -1), (1, 0, -1), (1, 0, 1), (-1, 0, 1), (-1, 2, -1), (1, 2, -1), (1, 2, 1), (-1, 2, 1)]
        points = Sdf.AttributeSpec(mesh, "points", T.Point3fArray)
        if frames:
            for f in frames:
                layer.SetTimeSample(points.path, f, Vt.Vec3fArray([Gf.Vec3f(x + 0.05 * (f - frames[0]), y, z) for x, y, z in pts]))
        else:
            points.default = Vt.Vec3fArray([Gf.Vec3f(*p) for p in pts])
        Sdf.AttributeSpec(mesh, "faceVertexCounts", T.IntArray).default = Vt.IntArray([4] * 6)
        Sdf.AttributeSpec(mesh, "faceVertexIndices", T.IntArray).default = Vt.IntArray([
            0, 3, 2, 1, 4, 5, 6, 7, 0, 1, 5, 4, 1, 2, 6, 5, 2, 3, 7, 6, 3, 0, 4, 7])

    cases = {}

    def case(name, write):
        cases[name] = path = os.path.join(out, f"{name}.usda")
        layer = shot_layer(path, "./set.usda")
        with Sdf.ChangeBlock():
            write(layer)
        layer.Save()

    def skeleton(layer):
        box(layer, "/World/Set/district3/Kerb")
        group = Sdf.CreatePrimInLayer(layer, "/World/Set/district3/Lamps")
        group.specifier, group.typeName = Sdf.SpecifierDef, "Xform"
        box(layer, "/World/Set/district3/Lamps/Lamp")
        scatter(layer, "/World/Rocks")
        hidden = Sdf.CreatePrimInLayer(layer, "/World/Set/district6")
        Sdf.AttributeSpec(hidden, "visibility", T.Token).default = "invisible"

    def scatter(layer, at):
        pi = Sdf.CreatePrimInLayer(layer, at)
        pi.specifier, pi.typeName = Sdf.SpecifierDef, "PointInstancer"
        protos = Sdf.CreatePrimInLayer(layer, at + "/Protos")
        protos.specifier, protos.typeName = Sdf.SpecifierDef, "Scope"
        box(layer, at + "/Protos/Stone")
        Sdf.RelationshipSpec(pi, "prototypes").targetPathList.Prepend(Sdf.Path(at + "/Protos/Stone"))
        Sdf.AttributeSpec(pi, "protoIndices", T.IntArray).default = Vt.IntArray([0, 0, 0])
        Sdf.AttributeSpec(pi, "positions", T.Point3fArray).default = Vt.Vec3fArray([Gf.Vec3f(3 * i, 0, 0) for i in range(3)])

    def instancer(layer):
        scatter(layer, placement(40) + "/Scatter")

    def alone(layer):
        box(layer, placement(41) + "/Debris", frames=range(make_scenes.F0, make_scenes.F0 + 24))

    def missing(layer):
        for k in (3, 45):
            spec = Sdf.CreatePrimInLayer(layer, placement(k))
            if references:
                spec.referenceList.Prepend(Sdf.Reference("./h_assets/missing.usdc"))
            else:
                spec.payloadList.Prepend(Sdf.Payload("./h_assets/missing.usdc"))

    def pebbles(layer):
        # 100 sibling placements of a mesh asset: a run of gprims, each a
        # root of its own when the set is cut by masks, across blocks of both processes.
        asset = os.path.join(out, "pebble.usda")
        pebble = Sdf.Layer.CreateNew(asset)
        box(pebble, "/Pebble")
        pebble.defaultPrim = "Pebble"
        pebble.Save()
        group = Sdf.CreatePrimInLayer(layer, "/World/Set/district5")
        for i in range(100):
            spec = Sdf.CreatePrimInLayer(layer, f"{group.path}/Pebble{i:02d}")
            spec.specifier = Sdf.SpecifierDef
            spec.referenceList.Prepend(Sdf.Reference("./pebble.usda"))
            Sdf.AttributeSpec(spec, "xformOp:translate", T.Double3).default = Gf.Vec3d(1.5 * i - 75.0, 0.0, -250.0)
            Sdf.AttributeSpec(spec, "xformOpOrder", T.TokenArray, Sdf.VariabilityUniform).default = Vt.TokenArray(["xformOp:translate"])

    def rig(layer):
        Sdf.CreatePrimInLayer(layer, "/World/StereoCam").active = False
        cam = Sdf.CreatePrimInLayer(layer, placement(40) + "/Rig")
        cam.specifier = Sdf.SpecifierDef
        cam.referenceList.Prepend(Sdf.Reference("./shot_camera.usda", "/World/StereoCam"))

    def variants(layer):
        # Every third placement from the second on selects its asset's
        # low `lod`: the same asset in two ways.
        for k in range(1, placements, 3):
            Sdf.CreatePrimInLayer(layer, placement(k)).variantSelections["lod"] = "low"

    def overrides(layer):
        # Placements 40 to 43 hold a box of their own, 44 to 47 hide their
        # asset's geometry: placements of one asset (k % 4) that differ
        # below them, in one layer.
        for k in range(40, 48):
            if k < 44:
                box(layer, placement(k) + "/Extra")
            else:
                Sdf.AttributeSpec(Sdf.CreatePrimInLayer(layer, placement(k) + "/geo"), "visibility", T.Token).default = "invisible"

    def two_rigs(layer):
        cam = Sdf.CreatePrimInLayer(layer, placement(41) + "/Rig")
        cam.specifier = Sdf.SpecifierDef
        cam.referenceList.Prepend(Sdf.Reference("./shot_camera.usda", "/World/StereoCam"))

    for name, write in (("skeleton", skeleton), ("instancer", instancer), ("alone", alone), ("missing", missing),
                        ("pebbles", pebbles), ("rig", rig), ("two_rigs", two_rigs), ("variants", variants),
                        ("overrides", overrides)):
        case(name, write)
    return cases


def main():
    out = sys.argv[1]
    count = int(sys.argv[sys.argv.index("--placements") + 1]) if "--placements" in sys.argv else PLACEMENTS
    os.makedirs(out, exist_ok=True)
    shot = os.path.join(out, "shot_camera.usda")
    make_scenes.write_shot(shot)
    scene = os.path.join(out, "scene_h.usdc")
    assets = int(sys.argv[sys.argv.index("--assets") + 1]) if "--assets" in sys.argv else ASSETS
    make_scenes.write_layout_set(scene, "shot_camera.usda", assets, count, MESHES, MOVING_EVERY)
    references = "--references" in sys.argv
    if references:
        as_references(scene)
    source = Sdf.Layer.FindOrOpen(scene)
    placements = [p.path for d in source.GetPrimAtPath("/World/Set").nameChildren for p in d.nameChildren]
    paths = {}
    for name, instanceable in (("set", False), ("instanced", True)):
        # The set gathered in front of the camera's start (it is laid
        # out over 240 m from 60 m away).
        paths[name] = path = os.path.join(out, f"{name}.usda")
        layer = shot_layer(path, "./scene_h.usdc")
        with Sdf.ChangeBlock():
            group = Sdf.CreatePrimInLayer(layer, "/World/Set")
            Sdf.AttributeSpec(group, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = SET_OFFSET
            Sdf.AttributeSpec(group, "xformOp:scale", Sdf.ValueTypeNames.Double3).default = SET_SCALE
            Sdf.AttributeSpec(group, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform).default = \
                ["xformOp:translate", "xformOp:scale"]
            if instanceable:
                for placement in placements:
                    Sdf.CreatePrimInLayer(layer, placement).instanceable = True
        layer.Save()
    result = {"set": paths["set"], "instanced": paths["instanced"], "moving": len(range(0, count, MOVING_EVERY))}
    if count != PLACEMENTS:
        result["parts"] = parts_cases(out, count, references)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
