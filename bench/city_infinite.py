#!/usr/bin/env python3
"""`make bench` case for issue 15: `usdstereo city` on an off-axis shot whose
z_MPP turns infinite on its last frames under a far clipping plane of 10^6
(tests/support/make_city_shots.py). With the defaults the tool must finish
within 60 s and 2 GB or stop within 5 s with one line naming the option:

  * defaults, and --max-depth 20000: the survey finds more street blocks
    than --max-blocks (default 4000) and stops, naming --max-blocks and
    --max-depth;
  * --max-depth 2000, and --max-depth 4000 (near the deepest the block
    budget lets through: 3118 cells laid out; 5000 needs 5744): finish
    within 60 s and 2 GB;
  * --max-blocks 10^8 --max-buildings 1000: the buildings' budget stops it,
    naming --max-buildings.

Prints one row per run (wall time; peak memory: the tool and its USD bridge
summed, sampled over the process tree as bench/run.py does) and exits 1 when
a target is missed.
"""

import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "usdstereo")
OUT = os.path.join(HERE, "out", "city_infinite")
sys.path.insert(0, HERE)
from run import measured  # noqa: E402

# (name, extra arguments, expected exit code, seconds, words the line names)
RUNS = [
    ("defaults (must stop)", [], 2, 5.0, ["--max-blocks", "--max-depth"]),
    ("--max-depth 20000", ["--max-depth", "20000"], 2, 5.0, ["--max-blocks", "--max-depth"]),
    ("buildings budget", ["--max-blocks", "100000000", "--max-buildings", "1000"], 2, 5.0, ["--max-buildings", "--max-depth"]),
    ("--max-depth 2000", ["--max-depth", "2000"], 0, 60.0, []),
    ("--max-depth 4000", ["--max-depth", "4000"], 0, 60.0, []),
]
MAX_MB = 2048


def main():
    os.makedirs(OUT, exist_ok=True)
    subprocess.run([sys.executable, os.path.join(ROOT, "tests", "support", "make_city_shots.py"), OUT], check=True)
    shot = os.path.join(OUT, "offaxis_infinite.usda")
    failed = False
    print(f"{'run':24s} {'exit':>4s} {'wall s':>7s} {'peak MB':>8s}  output")
    for name, extra, want, limit, words in RUNS:
        r = measured([BIN, "city", shot, "-o", os.path.join(OUT, "city.usdc")] + extra)
        wall, peak = r["wall_s"], max(r["tree_peak_mb"], r["time_maxrss_mb"] or 0)
        line = (r["stderr"].strip() or r["stdout"].strip()).splitlines()[0] if (r["stderr"].strip() or r["stdout"].strip()) else ""
        ok = r["rc"] == want and wall <= limit and peak <= MAX_MB
        if want == 2:
            ok = ok and len(r["stderr"].strip().splitlines()) == 1 and all(w in r["stderr"] for w in words)
        failed |= not ok
        print(f"{name:24s} {r['rc']:4d} {wall:7.2f} {peak:8.0f}  {'ok' if ok else 'MISSED'}: {line[:160]}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
