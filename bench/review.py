#!/usr/bin/env python3
"""`make bench` case for issue 16 item 2: review at the speed of annotate.

On sample_stages/street_offaxis.usda, runs `usdstereo annotate`, `report`
and `preview --frame F` (one 1920-px frame) in turn, --repeat rounds, all in
this one run, and prints each command's median wall time and the ratios
report/annotate (target ≤ 3) and preview/annotate (target ≤ 2): per round
(the three commands back to back see about the same machine load), and
their median. Exits 1 when a median ratio misses its target.

    .venv/bin/python bench/review.py [--repeat 5] [--frame 1030] [--out bench/out/review]
"""
import argparse
import os
import shutil
import statistics
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from run import BIN, measured  # noqa: E402

SHOT = os.path.join(ROOT, "sample_stages", "street_offaxis.usda")
TARGETS = {"report": 3.0, "preview": 2.0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--frame", default="1030")
    ap.add_argument("--out", default=os.path.join(HERE, "out", "review"))
    a = ap.parse_args()
    if not os.path.exists(BIN):
        raise SystemExit(f"{BIN} is missing: run `make setup` (or `make bench`)")
    os.makedirs(a.out, exist_ok=True)
    commands = {
        "annotate": [BIN, "annotate", SHOT, "-o", os.path.join(a.out, "street.stereo.usda"), "-q"],
        "report": [BIN, "report", SHOT, "-o", os.path.join(a.out, "report"), "-q"],
        "preview": [BIN, "preview", SHOT, "--frame", a.frame, "-o", os.path.join(a.out, "preview"), "-q"],
    }
    walls = {k: [] for k in commands}
    loads = []
    for _ in range(a.repeat):
        for name, argv in commands.items():
            if name != "annotate":
                shutil.rmtree(argv[argv.index("-o") + 1], ignore_errors=True)
            r = measured(argv)
            if r["rc"] != 0:
                raise SystemExit(f"{' '.join(argv)} exited {r['rc']}:\n{r['stderr']}")
            walls[name].append(r["wall_s"])
            loads.append(r["load_avg_1min"])
    print(f"review bench: {os.path.relpath(SHOT, ROOT)}, {a.repeat} rounds, 1-min load average {min(loads):.1f}..{max(loads):.1f}")
    print(f"{'command':10s} {'median s':>9s}  per round")
    for name, w in walls.items():
        print(f"{name:10s} {statistics.median(w):9.3f}  {' '.join(f'{x:.3f}' for x in w)}")
    failed = False
    for name, limit in TARGETS.items():
        ratios = [x / y for x, y in zip(walls[name], walls["annotate"])]
        med = statistics.median(ratios)
        ok = med <= limit
        failed |= not ok
        print(f"{name}/annotate {med:6.2f}x (target ≤ {limit:g}x: {'ok' if ok else 'MISSED'}); per round {' '.join(f'{r:.2f}' for r in ratios)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
