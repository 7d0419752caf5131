"""What Blender shows of a review stage: imports it with Blender's own USD
importer (bpy from PyPI, run with the Blender virtualenv's Python, see the
Makefile's `blender` rule) and measures the floating windows the way a
Blender user sees them, for tests/integration/blender.rs.

    blender_interop.py REVIEW_STAGE EXPORT_CSV OUT_DIR [--no-render]

* On every frame, each mask quad (`.../FloatingWindow/Left|Right`, as the
  importer's Mesh Sequence Cache evaluates it) is projected through the
  imported eye cameras with Blender's camera model
  (`bpy_extras.object_utils.world_to_camera_view`: lens, sensor fit, shift);
  its visible width in pixels is the part of its horizontal extent inside
  the image. Blender ignores animated `visibility`, so a mask-free frame
  must show 0 px by geometry alone.
* For each eye, one violating frame (the widest mask) and one mask-free
  frame (the one nearest to a violating frame, where a held quad would
  show) are rendered with Workbench on the CPU, flat-lit and without
  anti-aliasing, so each pixel is its centre's colour; the black strip is
  the run of all-black columns at that eye's outer edge. `--no-render`
  skips this.

Writes OUT_DIR/blender.json (Blender prints its own progress on stdout):
{"resolution", "cameras", "frames": [{"frame", "left":
{"export_px", "blender_px", "in_other_eye_px"}, "right": ...}], "renders":
[{"eye", "frame", "export_px", "export_columns", "black_columns", "image"}]}.
"""
import csv
import json
import math
import os
import sys

import bpy
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector

# A pixel counts as the mask's black when every channel is below this (flat
# lighting renders the black unlit material as exactly 0; the background and
# every other surface are far brighter).
BLACK_LEVEL = 0.02
# The background colour of the renders: light, so black strips stand out.
BACKGROUND = (0.6, 0.75, 0.9)


def read_export(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    frames = {}
    for r in rows:
        frames[float(r["frame"])] = {
            side: {"px": float(r[f"{side}_px"]), "columns": int(r[f"{side}_columns"])} for side in ("left", "right")
        }
    width, height = int(rows[0]["width"]), int(rows[0]["height"])
    return frames, width, height


def import_stage(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=path, import_cameras=True, set_frame_range=True, import_visible_only=True)


def masks_and_eyes():
    """The two mask objects (children of `FloatingWindow`) and the two eye
    cameras (the cameras under the rig anchor, the FloatingWindow's parent),
    told apart by where one sits in the other's own space."""
    masks, anchor = {}, None
    for o in bpy.data.objects:
        if o.type == "MESH" and o.parent and o.parent.name.startswith("FloatingWindow"):
            masks[o.data.name] = o
            anchor = o.parent.parent
    if set(masks) != {"Left", "Right"}:
        sys.exit(f"blender_interop.py: no FloatingWindow/Left and /Right meshes imported (found {sorted(masks)})")
    cams = [o for o in bpy.data.objects if o.type == "CAMERA" and o.parent == anchor]
    if len(cams) != 2:
        sys.exit(f"blender_interop.py: expected two eye cameras under {anchor and anchor.name}, found {[c.name for c in cams]}")
    a, b = cams
    bpy.context.scene.frame_set(bpy.context.scene.frame_start)
    a_in_b = b.matrix_world.inverted() @ a.matrix_world.translation
    left, right = (a, b) if a_in_b.x < 0 else (b, a)
    return masks, {"left": left, "right": right}


def visible_width(scene, camera, obj, width):
    """Pixels of the image's width that the evaluated mesh covers."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    pts = [world_to_camera_view(scene, camera, ev.matrix_world @ v.co) for v in ev.data.vertices]
    if not pts or max(p.z for p in pts) <= camera.data.clip_start:
        return 0.0
    if max(p.y for p in pts) <= 0.0 or min(p.y for p in pts) >= 1.0:
        return 0.0
    x0 = max(0.0, min(p.x for p in pts) * width)
    x1 = min(float(width), max(p.x for p in pts) * width)
    return max(0.0, x1 - x0)


def setup_render(scene, out_dir, width, height):
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.display.render_aa = "OFF"
    scene.display_settings.display_device = "sRGB"
    scene.view_settings.view_transform = "Standard"
    shading = scene.display.shading
    shading.light = "FLAT"
    shading.color_type = "MATERIAL"
    shading.background_type = "VIEWPORT"
    shading.background_color = BACKGROUND
    shading.show_shadows = False
    shading.show_cavity = False
    shading.show_object_outline = False
    os.makedirs(out_dir, exist_ok=True)


def black_strip(path, eye):
    """All-black columns counted in from the eye's outer edge."""
    img = bpy.data.images.load(path)
    w, h = img.size
    px = list(img.pixels)  # RGBA floats, bottom row first
    channels = img.channels
    bpy.data.images.remove(img)

    def column_black(x):
        for y in range(h):
            i = (y * w + x) * channels
            if px[i] > BLACK_LEVEL or px[i + 1] > BLACK_LEVEL or px[i + 2] > BLACK_LEVEL:
                return False
        return True

    order = range(w) if eye == "left" else range(w - 1, -1, -1)
    n = 0
    for x in order:
        if not column_black(x):
            break
        n += 1
    return n


def pick_render_frames(export, eye):
    """The widest mask's frame, and the mask-free frame nearest to any
    violating frame (or the first, when the eye never violates)."""
    frames = sorted(export)
    masked = [f for f in frames if export[f][eye]["px"] > 0]
    free = [f for f in frames if export[f][eye]["px"] == 0]
    picks = []
    if masked:
        picks.append(max(masked, key=lambda f: (export[f][eye]["px"], -f)))
    if free:
        picks.append(min(free, key=lambda f: (min((abs(f - m) for m in masked), default=0), f)))
    return picks


def main(argv):
    render = "--no-render" not in argv
    review, export_csv, out_dir = [a for a in argv if a != "--no-render"]
    os.makedirs(out_dir, exist_ok=True)
    export, width, height = read_export(export_csv)
    import_stage(review)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = width, height
    masks, eyes = masks_and_eyes()
    other = {"left": "right", "right": "left"}
    frames = []
    for f in sorted(export):
        scene.frame_set(int(math.floor(f)), subframe=f - math.floor(f))
        entry = {"frame": f}
        for side in ("left", "right"):
            mask = masks[side.capitalize()]
            entry[side] = {
                "export_px": export[f][side]["px"],
                "blender_px": visible_width(scene, eyes[side], mask, width),
                "in_other_eye_px": visible_width(scene, eyes[other[side]], mask, width),
            }
        frames.append(entry)
    setup_render(scene, out_dir, width, height)
    renders = []
    for eye in ("left", "right") if render else ():
        scene.camera = eyes[eye]
        for f in pick_render_frames(export, eye):
            scene.frame_set(int(f))
            path = os.path.join(out_dir, f"{eye}.{int(f)}.png")
            scene.render.filepath = path
            bpy.ops.render.render(write_still=True)
            renders.append({
                "eye": eye,
                "frame": f,
                "export_px": export[f][eye]["px"],
                "export_columns": export[f][eye]["columns"],
                "black_columns": black_strip(path, eye),
                "image": path,
            })
    cameras = {side: {"object": cam.name, "shift_x_first": cam.data.shift_x} for side, cam in eyes.items()}
    with open(os.path.join(out_dir, "blender.json"), "w") as f:
        json.dump({"resolution": [width, height], "cameras": cameras, "frames": frames, "renders": renders}, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
