"""Reads what `usdstereo annotate` wrote back through pxr, composed over the
shot as a reviewer would (subLayers = [annotation, shot]), and prints it as
JSON for the integration tests: per frame the depth attributes and, per
mask, its visibility, its world-space points and the mask's depth measured
from the rig camera's world transform.

    readback.py SHOT LAYER ANCHOR [--rig-camera PATH]
"""
import json
import math
import sys

from pxr import Sdf, Usd, UsdGeom


def main():
    shot, layer, anchor = sys.argv[1:4]
    root = Sdf.Layer.CreateAnonymous(".usda")
    root.subLayerPaths = [layer, shot]
    stage = Usd.Stage.Open(root)
    p = stage.GetPrimAtPath(anchor)
    if not p:
        print(json.dumps({"error": f"no prim {anchor}"}))
        return 1
    lay = Sdf.Layer.FindOrOpen(layer)
    start, end = lay.startTimeCode, lay.endTimeCode
    frames = []
    t = start
    fw = {s: stage.GetPrimAtPath(f"{anchor}/FloatingWindow/{s}") for s in ("Left", "Right")}

    def num(v):
        return None if v is None or math.isinf(v) else float(v)

    while t <= end + 1e-9:
        tc = Usd.TimeCode(t)
        entry = {"frame": t,
                 "z_mpp": num(p.GetAttribute("stereo:maxParallaxDistance").Get(tc)),
                 "left_depth": num(p.GetAttribute("stereo:window:leftDepth").Get(tc)),
                 "right_depth": num(p.GetAttribute("stereo:window:rightDepth").Get(tc))}
        for side, prim in fw.items():
            mesh = UsdGeom.Mesh(prim)
            world = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(tc)
            pts = [list(world.Transform(q)) for q in mesh.GetPointsAttr().Get(tc)]
            entry[side.lower()] = {
                "visible": UsdGeom.Imageable(prim).ComputeVisibility(tc) != UsdGeom.Tokens.invisible,
                "points_world": pts,
                "points_local": [list(q) for q in mesh.GetPointsAttr().Get(tc)],
            }
        frames.append(entry)
        t += 1.0
    info = {
        "frames": frames,
        "layer_up_axis": str(lay.pseudoRoot.GetInfo("upAxis")),
        "layer_meters_per_unit": lay.pseudoRoot.GetInfo("metersPerUnit"),
        "custom": dict(lay.customLayerData),
        "guides_purpose": str(UsdGeom.Imageable(stage.GetPrimAtPath(f"{anchor}/StereoGuides")).ComputePurpose())
        if stage.GetPrimAtPath(f"{anchor}/StereoGuides") else None,
        "root_prims": [str(x.path) for x in lay.rootPrims],
        "specifiers": {str(s.path): str(s.specifier) for s in _walk(lay.pseudoRoot)},
    }
    print(json.dumps(info, default=str))
    return 0


def _walk(spec):
    for c in spec.nameChildren:
        yield c
        yield from _walk(c)


if __name__ == "__main__":
    sys.exit(main())
