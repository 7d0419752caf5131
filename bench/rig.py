#!/usr/bin/env python3
"""`make bench`, issue 17 item 8: what `usdstereo rig` costs against
`usdstereo annotate` on the same shot, in one run.

    .venv/bin/python bench/rig.py [--frames 120] [--repeat 3] [--out bench/out]

Shots: the sample street (sample_stages/street_offaxis.usda) and a heavy
street (tests/support/make_heavy_shot.py, `--frames` frames). Each shot is
annotated and rigged `--repeat` times, alternating, with `--timings`; the
table gives the median wall times and the ratio rig / annotate. The target:
rig takes at most 2x annotate's time on the same shot (the solve adds at
most what the whole annotate run takes).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from run import BIN, measured  # noqa: E402

TARGET_RATIO = 2.0


def once(command, shot, out_dir, tag):
    suffix = "stereo" if command == "annotate" else "rig"
    layer = os.path.join(out_dir, f"{tag}.{suffix}.usda")
    timings = os.path.join(out_dir, f"{tag}.{command}.timings.json")
    r = measured([BIN, command, shot, "-o", layer, "-q", "--timings", timings])
    if r["rc"] != 0:
        sys.exit(f"{command} {shot} failed: {r['stderr']}")
    with open(timings) as fh:
        t = json.load(fh)
    return r["wall_s"], t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(HERE, "out"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    heavy = os.path.join(a.out, f"rig_heavy_{a.frames}.usdc")
    if not os.path.exists(heavy):
        subprocess.run([sys.executable, os.path.join(ROOT, "tests", "support", "make_heavy_shot.py"), heavy, "--frames", str(a.frames)], check=True)
    shots = [("street", os.path.join(ROOT, "sample_stages", "street_offaxis.usda")), (f"heavy{a.frames}", heavy)]
    print(f"load average {os.getloadavg()[0]:.2f} (times under load are noisy; the ratio is taken in one run)")
    print(f"{'shot':<12} {'annotate s':>11} {'rig s':>8} {'rig solve s':>12} {'ratio':>7}  target <= {TARGET_RATIO}")
    worst = 0.0
    for tag, shot in shots:
        ann, rig, solve = [], [], []
        for _ in range(a.repeat):
            ann.append(once("annotate", shot, a.out, tag)[0])
            w, t = once("rig", shot, a.out, tag)
            rig.append(w)
            solve.append(t.get("solve_s", t.get("detect_s", 0.0)))
        ratio = statistics.median(rig) / statistics.median(ann)
        worst = max(worst, ratio)
        print(f"{tag:<12} {statistics.median(ann):>11.3f} {statistics.median(rig):>8.3f} {statistics.median(solve):>12.3f} {ratio:>7.2f}  {'ok' if ratio <= TARGET_RATIO else 'OVER'}")
    return 0 if worst <= TARGET_RATIO else 1


if __name__ == "__main__":
    sys.exit(main())
