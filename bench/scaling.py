#!/usr/bin/env python3
"""`make bench`, issue 16 item 4: how `usdstereo annotate`'s cost grows with
prims, triangles, frames and instances, each at 1x, 10x and 100x with the
others held at the base case.

    .venv/bin/python bench/scaling.py [--out bench/out]

Base case: 250 separate box meshes of 192 triangles (bench/make_scenes.py
`write_many_prims`) over 20 frames of the bench shot. Each row multiplies
one thing:

  prims      250, 2,500, 25,000 meshes (192 triangles each)
  triangles  250 meshes of 192, 1,944 and 19,200 triangles (faces cut 4,
             13 and 40 times a side: 1x, 10.1x, 100x)
  frames     --frames 1001:1002, 1001:1020, 1001:1200 (2, 20, 200 frames)
  instances  a 10k-triangle rock placed 55, 550 and 5,500 times (point
             instancer plus native instances, make_scenes.write_scene_c)

Each scene is annotated once (`--timings`); the table gives wall time, read
and detect seconds and the concurrent peak memory (tool + bridge), and each
figure's ratio to its 1x row, all from the same run. Printed and written to
bench/out/scaling.json.
"""
import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import make_scenes  # noqa: E402
from run import BIN, measured  # noqa: E402

STEPS = (1, 10, 100)
FRAMES = {1: "1001:1002", 10: "1001:1020", 100: "1001:1200"}
BASE_FRAMES = FRAMES[10]


def scenes(out):
    """(dimension, step, stage path, --frames) for every row, writing the
    stages that are missing."""
    p = lambda name: os.path.join(out, name)  # noqa: E731
    if not os.path.exists(p("shot_camera.usda")):
        make_scenes.write_shot(p("shot_camera.usda"))
    if not os.path.exists(p("proto_rock.usdc")):
        make_scenes.write_rock_asset(p("proto_rock.usdc"))
    rows = []
    for step, count in zip(STEPS, (250, 2_500, 25_000)):
        path = p(f"scaling_prims_{step}.usdc")
        if not os.path.exists(path):
            make_scenes.write_many_prims(path, "shot_camera.usda", count, 4, None)
        rows.append(("prims", step, path, BASE_FRAMES))
    for step, cuts in zip(STEPS, (4, 13, 40)):
        path = p(f"scaling_triangles_{step}.usdc") if step != 1 else p("scaling_prims_1.usdc")
        if not os.path.exists(path):
            make_scenes.write_many_prims(path, "shot_camera.usda", 250, cuts, None)
        rows.append(("triangles", step, path, BASE_FRAMES))
    for step in STEPS:
        rows.append(("frames", step, p("scaling_prims_1.usdc"), FRAMES[step]))
    for step in STEPS:
        path = p(f"scaling_instances_{step}.usdc")
        if not os.path.exists(path):
            make_scenes.write_scene_c(path, "proto_rock.usdc", "shot_camera.usda", n_pi=50 * step, n_native=5 * step)
        rows.append(("instances", step, path, BASE_FRAMES))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "out"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    results = []
    for dim, step, path, frames in scenes(a.out):
        timings = os.path.join(a.out, "scaling.timings.json")
        print(f"[scaling] {dim} x{step} ...", file=sys.stderr, flush=True)
        m = measured([BIN, "annotate", path, "--frames", frames, "-o", os.path.join(a.out, "scaling.stereo.usdc"),
                      "--timings", timings, "-q"])
        if m["rc"] != 0:
            sys.exit(f"annotate {path} failed: {m['stderr']}")
        with open(timings) as fh:
            t = json.load(fh)
        results.append({"dimension": dim, "step": step, "stage": path, "frames": frames, "wall_s": m["wall_s"],
                        "read_s": t.get("read_s"), "detect_s": t.get("detect_s"),
                        "peak_mb": max(m["tree_peak_mb"], m["time_maxrss_mb"] or 0), "load_avg_1min": m["load_avg_1min"]})
    print(f"{'grows':10s} {'step':>5s} {'wall s':>8s} {'read s':>8s} {'detect s':>9s} {'peak MB':>8s}   ratios to 1x: wall, detect, memory")
    for r in results:
        base = next(b for b in results if b["dimension"] == r["dimension"] and b["step"] == 1)
        ratio = lambda k: r[k] / base[k] if base[k] else float("nan")  # noqa: E731
        r["ratios"] = {k: ratio(k) for k in ("wall_s", "detect_s", "peak_mb")}
        print(f"{r['dimension']:10s} {r['step']:>4d}x {r['wall_s']:8.2f} {r['read_s']:8.2f} {r['detect_s']:9.4f} {r['peak_mb']:8.0f}   "
              f"{r['ratios']['wall_s']:.2f}x, {r['ratios']['detect_s']:.2f}x, {r['ratios']['peak_mb']:.2f}x")
    with open(os.path.join(a.out, "scaling.json"), "w") as fh:
        json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
