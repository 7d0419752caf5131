#!/usr/bin/env python3
"""`make bench` case for issue 15: `usdstereo city` on an off-axis shot whose
z_MPP turns infinite on its last frames under a far clipping plane of 10^6
(tests/support/make_city_shots.py). With the defaults the tool must stop
within 5 s with one line naming --max-buildings and --max-depth; bounded by
--max-depth it must finish within 60 s and 2 GB. Prints one row per run
(wall time, peak memory of the tool and its USD bridge) and exits 1 when a
target is missed.
"""

import os
import resource
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "usdstereo")
OUT = os.path.join(HERE, "out", "city_infinite")

RUNS = [
    ("defaults (must stop)", [], 2, 5.0),
    ("--max-depth 2000", ["--max-depth", "2000"], 0, 60.0),
    ("--max-depth 20000", ["--max-depth", "20000"], 0, 60.0),
]
MAX_MB = 2048


def main():
    os.makedirs(OUT, exist_ok=True)
    subprocess.run([sys.executable, os.path.join(ROOT, "tests", "support", "make_city_shots.py"), OUT], check=True)
    shot = os.path.join(OUT, "offaxis_infinite.usda")
    failed = False
    print(f"{'run':24s} {'exit':>4s} {'wall s':>7s} {'peak MB':>8s}  output")
    for name, extra, want, limit in RUNS:
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        t = time.perf_counter()
        r = subprocess.run([BIN, "city", shot, "-o", os.path.join(OUT, "city.usdc")] + extra, capture_output=True, text=True)
        wall = time.perf_counter() - t
        # ru_maxrss of the children is the largest single child (tool or bridge).
        peak = max(before, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
        line = (r.stderr.strip() or r.stdout.strip()).splitlines()[0] if (r.stderr.strip() or r.stdout.strip()) else ""
        ok = r.returncode == want and wall <= limit and peak <= MAX_MB
        if want == 2:
            ok = ok and "--max-buildings" in r.stderr and "--max-depth" in r.stderr
        failed |= not ok
        print(f"{name:24s} {r.returncode:4d} {wall:7.2f} {peak:8.0f}  {'ok' if ok else 'MISSED'}: {line[:160]}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
