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

Prints {"set": path, "instanced": path, "moving": N}."""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "bench"))

import make_scenes  # noqa: E402
from pxr import Sdf  # noqa: E402

ASSETS, PLACEMENTS, MESHES, MOVING_EVERY = 4, 60, 3, 3
SET_SCALE = (0.2, 1.0, 0.2)
SET_OFFSET = (2.0, 0.0, 12.0)


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    shot = os.path.join(out, "shot_camera.usda")
    make_scenes.write_shot(shot)
    scene = os.path.join(out, "scene_h.usdc")
    make_scenes.write_layout_set(scene, "shot_camera.usda", ASSETS, PLACEMENTS, MESHES, MOVING_EVERY)
    source = Sdf.Layer.FindOrOpen(scene)
    placements = [p.path for d in source.GetPrimAtPath("/World/Set").nameChildren for p in d.nameChildren]
    paths = {}
    for name, instanceable in (("set", False), ("instanced", True)):
        # The set gathered in front of the camera's start (it is laid
        # out over 240 m from 60 m away).
        paths[name] = path = os.path.join(out, f"{name}.usda")
        layer = Sdf.Layer.CreateNew(path)
        layer.subLayerPaths.append("./scene_h.usdc")
        layer.startTimeCode, layer.endTimeCode = source.startTimeCode, source.endTimeCode
        layer.timeCodesPerSecond = source.timeCodesPerSecond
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
    print(json.dumps({"set": paths["set"], "instanced": paths["instanced"], "moving": len(range(0, PLACEMENTS, MOVING_EVERY))}))


if __name__ == "__main__":
    main()
