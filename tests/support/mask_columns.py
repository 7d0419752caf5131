"""Where the floating windows of an annotate layer land in each eye's image,
computed with pxr's own camera math (Gf.Camera frustum), independently of the
tool's renderer.

usage: mask_columns.py STAGE LAYER FRAME WIDTH HEIGHT
prints JSON {"left": {"min_x", "max_x"} | null, "right": ...}: the mask quad's
horizontal extent in pixels (x right, 0 at the image's left edge) in the
image of the eye it belongs to, and the same quad in the other eye's image
("left_in_right", "right_in_left"), null where the mask is invisible.
"""
import json
import os
import sys

from pxr import Sdf, Usd, UsdGeom


def main():
    stage_path, layer_path, frame, width, height = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
    root = Sdf.Layer.CreateAnonymous("check.usda")
    root.subLayerPaths = [os.path.abspath(layer_path), os.path.abspath(stage_path)]
    stage = Usd.Stage.Open(root)
    t = Usd.TimeCode(frame)
    eyes = {}
    masks = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Camera):
            role = UsdGeom.Camera(prim).GetStereoRoleAttr().Get()
            if role in ("left", "right"):
                eyes[role] = prim
        if prim.GetPath().name in ("Left", "Right") and prim.GetParent().GetName() == "FloatingWindow":
            masks[prim.GetName().lower()] = prim
    assert set(eyes) == {"left", "right"}, eyes
    out = {}
    for side, prim in masks.items():
        mesh = UsdGeom.Mesh(prim)
        visible = UsdGeom.Imageable(prim).ComputeVisibility(t) != UsdGeom.Tokens.invisible
        xf = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t)
        pts = [xf.Transform(p) for p in mesh.GetPointsAttr().Get(t)]
        for eye in ("left", "right"):
            key = side if eye == side else f"{side}_in_{eye}"
            if not visible:
                out[key] = None
                continue
            cam = UsdGeom.Camera(eyes[eye]).GetCamera(t)
            fr = cam.frustum
            view, proj = fr.ComputeViewMatrix(), fr.ComputeProjectionMatrix()
            xs = [(proj.Transform(view.Transform(p))[0] + 1.0) / 2.0 * width for p in pts]
            out[key] = {"min_x": min(xs), "max_x": max(xs)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
