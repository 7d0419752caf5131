"""Times `usdstereo farm` against a single `usdstereo annotate` on the heavy
shot of make_heavy_shot.py: a real Dask scheduler and 1, then 2, worker
processes on loopback (each `dask worker --nthreads 1`), started and
stopped here. Checks that every farm layer is byte-identical to the single
run's, and prints a table.

    .venv/bin/python tests/support/bench_farm.py [--dir out/bench] [--chunk 48] [--workers 1 2]

Extra arguments after `--` go to make_heavy_shot.py (default: --frames 480
--buildings 96 --grid 128 --hedge 0.02, about 17 M triangles).
"""
import argparse
import os
import signal
import socket
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
BIN = os.path.join(ROOT, "target", "release", "usdstereo")
DASK = os.path.join(os.path.dirname(sys.executable), "dask")
SHOT_ARGS = ["--frames", "480", "--buildings", "96", "--grid", "128", "--hedge", "0.02"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed(argv):
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


class Cluster:
    def __init__(self, workers, folder):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        log = open(os.path.join(folder, "dask.log"), "ab")
        self.procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(self.port), "--no-dashboard"],
                                       stdout=log, stderr=log, cwd=folder, start_new_session=True)]
        deadline = time.time() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=1).close()
                break
            except OSError:
                if time.time() > deadline:
                    raise SystemExit("the dask scheduler did not start")
                time.sleep(0.1)
        for i in range(workers):
            self.procs.append(subprocess.Popen(
                [DASK, "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                 "--name", f"w{i}", "--local-directory", folder],
                stdout=log, stderr=log, cwd=folder, start_new_session=True))
        self.workers = workers

    def close(self):
        for p in reversed(self.procs):
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1:]
    ap = argparse.ArgumentParser()
    ap.add_argument("--dir", default=os.path.join(ROOT, "out", "bench"))
    ap.add_argument("--chunk", type=int, default=48)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    a = ap.parse_args(argv)
    os.makedirs(a.dir, exist_ok=True)
    shot = os.path.join(a.dir, "heavy_street.usdc")
    if not os.path.exists(shot) or extra:
        subprocess.run([sys.executable, os.path.join(HERE, "make_heavy_shot.py"), shot] + (extra or SHOT_ARGS), check=True)
    single = os.path.join(a.dir, "single.stereo.usda")
    rows = [("annotate (one process)", timed([BIN, "annotate", shot, "-o", single, "--quiet"]), "-")]
    want = open(single, "rb").read()
    for n in a.workers:
        cluster = Cluster(n, a.dir)
        try:
            out = os.path.join(a.dir, f"farm{n}.stereo.usda")
            t = timed([BIN, "farm", shot, "--scheduler", cluster.address, "--wait-workers", str(n), "--chunk", str(a.chunk),
                       "--timeout", "1800", "-o", out, "--quiet"])
            same = open(out, "rb").read() == want
            rows.append((f"farm, {n} worker{'s' if n > 1 else ''}, --chunk {a.chunk}", t, "yes" if same else "NO"))
        finally:
            cluster.close()
    print(f"shot: {shot} ({os.path.getsize(shot) / 1e6:.0f} MB), {os.cpu_count()} cores")
    print(f"{'run':40s} {'wall s':>8s}  byte-identical")
    for name, t, same in rows:
        print(f"{name:40s} {t:8.1f}  {same}")
    return 0 if all(r[2] in ("-", "yes") for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
