#!/usr/bin/env python3
"""`make bench` (issue 6; issue 4 item 6): builds the bench scenes, times the
tool on them, runs the manifold3d-alone baseline, checks the answers agree,
and prints one table (also bench/out/results.json).

    .venv/bin/python bench/run.py [--repeat 3] [--only a,b,c] [--skip-manifold] [--skip-answer] [--out bench/out]

Scenes (bench/make_scenes.py writes them; the cities are written by
`usdstereo city` itself, timed here):

  a  the paper-size city (density 1) on a 240-frame moving stereo shot
  b  the same city at density 100
  c  5000 PointInstancer instances + 500 native instances of a 10k-triangle
     referenced rock, on the same shot
  d  25,000 separate meshes (4.8 M triangles), on the same shot (issue 16)
  e  250,000 small separate meshes (3 M triangles) in 250 Xform groups
  f  a set made as a studio's: 25,000 meshes (4.8 M triangles) in 2,500
     referenced assets, meshes without transform ops, each with two
     GeomSubsets (80,000 prims)
  g  the same set as a Maya export writes it: each mesh below an Xform of
     its own that places it (105,000 prims)
  h  a set as a layout department ships it: 2,500 payloads of component
     assets (a `lod` variant set, materials, primvars, bound GeomSubsets)
     placed by three ops, one in ten moving over the shot (122,500 prims)

For d to h the pxr floor (bench/pxr_floor.py: open, compose, read every
mesh's points and topology once into numpy, write a one-prim layer) is run
alternately with annotate, --repeat times each, in the same run; the
ratios annotate / floor (wall time, medians; and CPU time, user + system
of the whole process tree, which a loaded machine disturbs less) and bridge
peak / floor peak (memory, largest of each: the bridge and its forked
workers together against the floor, pages a worker shares with the bridge
counted once, TreeSampler; the bridge's largest single resident set
beside it) are printed, and the tool's own peak per placed triangle.

For each, `usdstereo annotate` is run --repeat times (median reported): the
end-to-end wall time, its split (read: bridge start and scene read;
detect; write: authoring), and the peak resident memory of the tool and its
bridge child together. Memory is measured two ways: GNU time's "maximum
resident set size" (which on Linux is the largest single process among the
tool and the children it waited for, not their sum) and a sampler that sums
VmRSS over the whole process tree every 50 ms (the concurrent peak), plus
each process's own VmHWM. The targets use the larger of the two.

For (a) the city's pxr floor (bench/city_floor.py: start Python, import
pxr, open and compose the shot, author the prims and mesh data the city
layer holds with Sdf in one change block, save) is run alternately with
`usdstereo city`, --repeat times each, in the same run; the ratio
city end to end / (its generation + the floor) is printed (per round, and
its median). The floor does not count the loading of its input
description (what the layer holds, prepared untimed from the city layer).

For (a) the manifold3d baseline (bench/manifold_detect.py) intersects, for
all 240 frames and both sides, (i) every model with RF− and (ii) only the
models whose bounding box overlaps RF−'s; both d_min series are checked
against the tool's (1e-6 relative), and the ratios to the tool's detection
time are reported.
"""
import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "usdstereo")
PY = sys.executable
sys.path.insert(0, HERE)
import make_scenes  # noqa: E402

TARGETS = {
    # (scene, key): (limit, kind, label); kind "max": measured <= limit; "min": measured >= limit
    ("a", "annotate_s"): (2.0, "max", "annotate ≤ 2 s"),
    ("a", "detect_s"): (0.050, "max", "detection (240 frames) ≤ 50 ms"),
    ("a", "ratio_all"): (100.0, "min", "≥100x manifold3d, every model ∩ RF−"),
    ("a", "ratio_culled"): (20.0, "min", "≥20x manifold3d after bbox culling"),
    ("a", "city_s"): (1.0, "max", "city generation ≤ 1 s"),
    ("a", "city_floor_ratio"): (1.5, "max", "city ≤ 1.5x generation + pxr floor (same run)"),
    ("b", "annotate_s"): (60.0, "max", "annotate ≤ 60 s"),
    ("b", "rss_mb"): (4096.0, "max", "peak memory ≤ 4 GB"),
    ("b", "city_s"): (60.0, "max", "city generation ≤ 60 s"),
    ("c", "annotate_s"): (20.0, "max", "annotate ≤ 20 s"),
    ("c", "rss_mb"): (2048.0, "max", "peak memory ≤ 2 GB"),
    ("c", "not_expanded"): (1.0, "min", "instances never expanded"),
    ("d", "floor_ratio"): (1.5, "max", "annotate ≤ 1.5x the pxr floor (same run)"),
    ("d", "floor_memory_ratio"): (1.3, "max", "bridge (+ workers) peak ≤ 1.3x the pxr floor's"),
    ("d", "tool_bytes_per_triangle"): (35.0, "max", "tool ≤ 35 bytes per placed triangle"),
    ("e", "floor_ratio"): (1.5, "max", "annotate ≤ 1.5x the pxr floor (same run)"),
    ("e", "floor_memory_ratio"): (1.3, "max", "bridge (+ workers) peak ≤ 1.3x the pxr floor's"),
    ("e", "tool_bytes_per_triangle"): (35.0, "max", "tool ≤ 35 bytes per placed triangle"),
    ("f", "floor_ratio"): (1.5, "max", "annotate ≤ 1.5x the pxr floor (same run)"),
    ("f", "floor_memory_ratio"): (1.3, "max", "bridge (+ workers) peak ≤ 1.3x the pxr floor's"),
    ("f", "tool_bytes_per_triangle"): (35.0, "max", "tool ≤ 35 bytes per placed triangle"),
    ("g", "floor_ratio"): (1.5, "max", "annotate ≤ 1.5x the pxr floor (same run)"),
    ("g", "floor_memory_ratio"): (1.3, "max", "bridge (+ workers) peak ≤ 1.3x the pxr floor's"),
    ("g", "tool_bytes_per_triangle"): (35.0, "max", "tool ≤ 35 bytes per placed triangle"),
    ("h", "floor_ratio"): (1.5, "max", "annotate ≤ 1.5x the pxr floor (same run)"),
    ("h", "floor_memory_ratio"): (1.3, "max", "bridge (+ workers) peak ≤ 1.3x the pxr floor's"),
    ("h", "tool_bytes_per_triangle"): (35.0, "max", "tool ≤ 35 bytes per placed triangle"),
}
MANY_PRIM_SCENES = make_scenes.MANY_PRIM_SCENES


# --------------------------------------------------------------------------
# running a command with its memory measured
# --------------------------------------------------------------------------

def _children(pid):
    out = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out += [int(c) for c in fh.read().split()]
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    return out


def _status_kb(pid, keys=("VmRSS", "VmHWM")):
    vals = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                k = line.split(":", 1)[0]
                if k in keys:
                    vals[k] = int(line.split()[1])
                elif k == "Name":
                    vals["Name"] = line.split()[1]
    except (FileNotFoundError, ProcessLookupError):
        return None
    return vals


def _cpu_s(pid):
    """The user + system seconds process `pid` has run (its own threads,
    not its children), or None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS
    except (FileNotFoundError, ProcessLookupError, IndexError, ValueError):
        return None


_CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def _private_and_pss_kb(pid):
    """The pages only this process maps (a forked worker shares most of
    its parent's: those are the parent's), and its proportional set size
    (each page it maps divided by the number of processes that map it)."""
    private = pss = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith(("Private_Clean:", "Private_Dirty:")):
                    private += int(line.split()[1])
                elif line.startswith("Pss:"):
                    pss = int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    return private, pss


class TreeSampler(threading.Thread):
    """Samples the process tree below `root` (excluded: /usr/bin/time):
    the sum of the resident sets, each process's high-water mark, and the
    Python processes' footprint: the resident set of each Python process
    that is not a Python process's child (the bridge, or the pxr floor)
    plus the private pages of those that are (the bridge's forked workers),
    so that a page a worker shares with the bridge counts once; and beside
    it the sum of the Python processes' proportional set sizes, all read
    at one moment every `pss_period` (0.25 s), which counts once a page
    any of them share: workers may share pages the bridge no longer maps
    (a worker and the bridge's zygote, both forked from it), which the
    first sum does not count. The footprint is the larger of the two. (A
    sum of each process's largest proportional set, read at different
    moments, counts a page twice when a process that shared it ends: it
    gave bench e 850 MB where both sums of one moment give about 740.)

    The sampler must not slow what it measures. A worker's private pages
    come from /proc/PID/smaps_rollup, which walks its whole address space
    (7 to 9 ms a read on an FX cache's worker): read with the rest every
    10 ms, as it was, it took most of a core from the run it measured (on
    2 cores, annotate on bench d took 4.9 to 5.8 s sampled against 4.2 to
    4.4 s alone; the FX cache of bench/drawn.py 0.6 to 1 s more). So the
    tree is sampled every `period` (50 ms: the peaks are plateaus of
    seconds) and a worker's private pages (`_private`) when first seen
    and then after
    25 times what its last read took (at least `period`: 2 ms a read of a
    stage reader's worker, every 50 ms; 8 ms on an FX cache's, every
    0.2 s), the largest value seen so far standing for them between reads
    (a peak is never under-counted for that); sampled runs take the time
    of unsampled ones, within the noise."""

    def __init__(self, root, period=0.05, pss_period=0.25):
        super().__init__(daemon=True)
        self.root, self.period = root, period
        self.private = {}  # worker pid -> (time of the last read, largest private kB seen, period)
        # The proportional sets are read together, every `pss_period`.
        self.pss_at, self.pss_period = float("-inf"), pss_period
        self.peak_sum_kb = 0
        self.peak_python_kb = 0
        self.peak_python_pss_kb = 0
        self.peak_rss_private_kb = 0  # the first sum's alone
        self.peak_footprint_kb = 0  # the tool's resident set + the Python processes' footprint
        self.hwm = {}          # pid -> (name, max VmHWM kB)
        # pid -> its CPU seconds when last seen: GNU time counts only the
        # children the tool waited for, and the bridge's zygote reaps the
        # workers it forks (workers.Zygote), so their CPU is summed here
        # (each last seen at most `period` before it ended).
        self.cpu = {}
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            todo, total, python, python_pss, others = [(c, False) for c in _children(self.root)], 0, 0, 0, 0
            pythons = []
            while todo:
                pid, under_python = todo.pop()
                st = _status_kb(pid)
                if not st or "VmRSS" not in st:
                    continue
                cpu = _cpu_s(pid)
                if cpu is not None:
                    self.cpu[pid] = cpu
                is_python = st.get("Name", "").startswith("python")
                todo += [(c, is_python) for c in _children(pid)]
                total += st["VmRSS"]
                # the latest name: a child of /usr/bin/time is still "time" until it execs
                h = self.hwm.get(pid, ("?", 0))[1]
                self.hwm[pid] = (st.get("Name", "?"), max(h, st.get("VmHWM", 0)))
                if is_python:
                    python += self._private(pid) if under_python else st["VmRSS"]
                    pythons.append(pid)
                else:
                    others += st["VmRSS"]
            now = time.perf_counter()
            if now - self.pss_at >= self.pss_period:
                # Every Python process's proportional set read now, so that
                # the sum is of one moment: a process's set grows when
                # another that shared its pages ends.
                self.pss_at = now
                python_pss = sum(_private_and_pss_kb(pid)[1] for pid in pythons)
                self.peak_python_pss_kb = max(self.peak_python_pss_kb, python_pss)
            self.peak_sum_kb = max(self.peak_sum_kb, total)
            self.peak_python_kb = max(self.peak_python_kb, python, python_pss)
            self.peak_rss_private_kb = max(self.peak_rss_private_kb, python)
            self.peak_footprint_kb = max(self.peak_footprint_kb, others + max(python, python_pss))
            self.stop.wait(self.period)

    def _private(self, pid):
        """The private kB of worker `pid`: the largest seen, read again when
        its period is past."""
        now = time.perf_counter()
        read_at, kb, period = self.private.get(pid, (None, 0, None))
        if read_at is None or now - read_at >= period:
            kb = max(kb, _private_and_pss_kb(pid)[0])
            # Read again after 25 reads' time (at least `period` of the
            # tree): a read then costs at most 4 % of a core, and a
            # short-lived worker (2 ms a read: every 50 ms) is seen growing.
            period = max(self.period, 25 * (time.perf_counter() - now))
            self.private[pid] = (now, kb, period)
        return kb


def measured(argv, log=None):
    """Runs argv under /usr/bin/time -v with the tree sampler. Returns a dict:
    wall_s, cpu_s (user + system, the whole tree, the zygote's workers
    too (TreeSampler.cpu): steadier than wall time
    on a loaded machine), rc, stdout, stderr, time_maxrss_mb, tree_peak_mb,
    python_peak_mb (the Python processes' footprint, TreeSampler),
    python_pss_peak_mb (their proportional sets' sum alone),
    footprint_peak_mb (the tree's concurrent peak with a page the Python
    processes share counted once), procs."""
    tfile = os.path.join(os.environ.get("TMPDIR", "/tmp"), f"usdstereo_bench_time_{os.getpid()}.txt")
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    p = subprocess.Popen(["/usr/bin/time", "-v", "-o", tfile] + argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sampler = TreeSampler(p.pid)
    sampler.start()
    out, err = p.communicate()
    wall = time.perf_counter() - t0
    sampler.stop.set()
    sampler.join()
    maxrss, cpu = None, 0.0
    try:
        with open(tfile) as fh:
            for line in fh:
                if "Maximum resident set size" in line:
                    maxrss = int(line.split()[-1]) / 1024.0
                elif "User time (seconds)" in line or "System time (seconds)" in line:
                    cpu += float(line.split()[-1])
        os.unlink(tfile)
    except FileNotFoundError:
        pass
    if log is not None:
        log.write(f"$ {' '.join(argv)}\n{out}{err}\n")
    procs = sorted(((n, h / 1024.0) for n, h in sampler.hwm.values()), key=lambda x: -x[1])
    # The larger: GNU time's is exact for what it counts.
    cpu = max(cpu, sum(sampler.cpu.values()))
    return {"wall_s": wall, "cpu_s": cpu, "rc": p.returncode, "load_avg_1min": load, "stdout": out, "stderr": err, "time_maxrss_mb": maxrss,
            "tree_peak_mb": sampler.peak_sum_kb / 1024.0, "python_peak_mb": sampler.peak_python_kb / 1024.0,
            "python_pss_peak_mb": sampler.peak_python_pss_kb / 1024.0,
            "python_rss_private_peak_mb": sampler.peak_rss_private_kb / 1024.0,
            "footprint_peak_mb": sampler.peak_footprint_kb / 1024.0,
            "procs": procs}


# --------------------------------------------------------------------------
# the tool's own timings
# --------------------------------------------------------------------------

def supports_timings(command):
    h = subprocess.run([BIN, command, "--help"], capture_output=True, text=True).stdout
    return "--timings" in h


VERBOSE_RE = re.compile(r"usdstereo: read ([\d.]+) s, detect ([\d.]+) s, write ([\d.]+) s, total ([\d.]+) s")
READ_RE = re.compile(r"usdstereo: read (\d+) meshes, (\d+) placements \((\d+) triangles placed\): (\{.*\})")
CITY_RE = re.compile(r"usdstereo: city generated in ([\d.]+) s, total ([\d.]+) s")
CITY_SUMMARY_RE = re.compile(r"\((\d+) blocks, (\d+) buildings, ~(\d+) points, ~(\d+) triangles")


def annotate_once(scene_path, out_layer, timings_path, report=None):
    argv = [BIN, "annotate", scene_path, "-o", out_layer, "-v"]
    if timings_path:
        argv += ["--timings", timings_path]
    if report:
        argv += ["--report", report]
    r = measured(argv)
    if r["rc"] != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {r['rc']}:\n{r['stderr']}")
    row = {"wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "time_maxrss_mb": r["time_maxrss_mb"], "tree_peak_mb": r["tree_peak_mb"], "procs": r["procs"],
           "bridge_footprint_mb": r["python_peak_mb"], "load_avg_1min": r["load_avg_1min"]}
    m = VERBOSE_RE.search(r["stderr"])
    if m:
        row.update(read_s=float(m.group(1)), detect_s=float(m.group(2)), write_s=float(m.group(3)), total_s=float(m.group(4)))
    m = READ_RE.search(r["stderr"])
    if m:
        row.update(meshes=int(m.group(1)), placements=int(m.group(2)), placed_triangles=int(m.group(3)))
        try:
            row["bridge_read_s"] = json.loads(m.group(4)).get("seconds")
        except ValueError:
            pass
    if timings_path and os.path.exists(timings_path):
        with open(timings_path) as fh:
            t = json.load(fh)
        row["timings_json"] = t
        for k in ("read_s", "detect_s", "write_s", "total_s", "peak_rss_mb"):
            if k in t:
                row[k] = t[k]
    row["summary"] = r["stdout"].strip()
    return row


def floor_once(scene_path, out_layer):
    """bench/pxr_floor.py on the scene: its wall time and peak memory."""
    r = measured([PY, os.path.join(HERE, "pxr_floor.py"), scene_path, out_layer])
    if r["rc"] != 0:
        raise RuntimeError(f"pxr_floor.py {scene_path} exited {r['rc']}:\n{r['stderr']}")
    row = json.loads(r["stdout"].strip().splitlines()[-1])
    row.update(wall_s=r["wall_s"], cpu_s=r["cpu_s"], peak_mb=max(r["time_maxrss_mb"] or 0, r["tree_peak_mb"]),
               footprint_mb=r["python_peak_mb"], load_avg_1min=r["load_avg_1min"])
    return row


def city_once(shot, out, density, timings_path):
    # Scene b (565k buildings) is past the default --max-buildings (the
    # bound for 60 s and 2 GB): it is a size test, so it raises it.
    argv = [BIN, "city", shot, "-o", out, "--density", str(density), "--seed", str(make_scenes.CITY_SEED), "--max-buildings", "1000000", "-v"]
    if timings_path:
        argv += ["--timings", timings_path]
    r = measured(argv)
    if r["rc"] != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {r['rc']}:\n{r['stderr']}")
    row = {"wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "time_maxrss_mb": r["time_maxrss_mb"], "tree_peak_mb": r["tree_peak_mb"], "procs": r["procs"],
           "load_avg_1min": r["load_avg_1min"]}
    m = CITY_RE.search(r["stderr"])
    if m:
        row.update(gen_s=float(m.group(1)), total_s=float(m.group(2)))
    m = CITY_SUMMARY_RE.search(r["stdout"])
    if m:
        row.update(blocks=int(m.group(1)), buildings=int(m.group(2)), points_approx=int(m.group(3)), triangles_approx=int(m.group(4)))
    if timings_path and os.path.exists(timings_path):
        with open(timings_path) as fh:
            t = json.load(fh)
        row["timings_json"] = t
        for k, key in (("generate_s", "gen_s"), ("read_s", "read_s"), ("write_s", "write_s"), ("total_s", "total_s"), ("peak_rss_mb", "peak_rss_mb")):
            if k in t:
                row[key] = t[k]
    row["summary"] = r["stdout"].strip()
    return row


def city_floor_once(shot, description, out):
    """bench/city_floor.py authoring the city layer's prims: its wall time
    less the loading of its input description (the floor)."""
    r = measured([PY, os.path.join(HERE, "city_floor.py"), shot, description, out])
    if r["rc"] != 0:
        raise RuntimeError(f"city_floor.py {shot} exited {r['rc']}:\n{r['stderr']}")
    row = json.loads(r["stdout"].strip().splitlines()[-1])
    row.update(wall_s=r["wall_s"], floor_s=r["wall_s"] - row["load_s"], load_avg_1min=r["load_avg_1min"])
    return row


def city_against_floor(shot, city, density, first, repeat, p):
    """`usdstereo city` (its first run, `first`, and repeat − 1 more) and
    the city pxr floor alternately: per round city wall / (generation +
    floor), and the medians."""
    description = p("city_a.floor.pickle")
    subprocess.run([PY, os.path.join(HERE, "city_floor.py"), "prepare", city, description], check=True)
    cities, floors = [first], []
    for k in range(repeat):
        print(f"[a] city pxr floor, run {k + 1}/{repeat} ...", file=sys.stderr, flush=True)
        floors.append(city_floor_once(shot, description, p("city_a.floor.usdc")))
        if k:
            print(f"[a] usdstereo city, run {k + 1}/{repeat} ...", file=sys.stderr, flush=True)
            cities.append(city_once(shot, city, density, p("city_a.timings.json")))
    ratios = [c["wall_s"] / (c["gen_s"] + f["floor_s"]) for c, f in zip(cities, floors)]
    return {"ratio": statistics.median(ratios), "ratios": ratios, "city_wall_s": med(cities, "wall_s"), "gen_s": med(cities, "gen_s"),
            "write_s": med(cities, "write_s"), "floor_s": med(floors, "floor_s"), "floor_runs": floors,
            "loads": [r["load_avg_1min"] for r in cities + floors]}


def unique_triangles(path):
    """Triangles of the distinct meshes of a stage (prototypes counted once),
    and the instanced (placed) total, counted with pxr in a child process."""
    code = r"""
import sys, json, numpy as np
from pxr import Usd, UsdGeom
st = Usd.Stage.Open(sys.argv[1])
def tris(p):
    c = np.asarray(UsdGeom.Mesh(p).GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
    return int((c - 2).clip(min=0).sum())
uniq, pts = 0, 0
roots = [st.GetPseudoRoot()] + list(st.GetPrototypes())
for r in roots:
    for p in Usd.PrimRange(r):
        if p.IsA(UsdGeom.Mesh):
            uniq += tris(p)
            pts += len(UsdGeom.Mesh(p).GetPointsAttr().Get() or [])
print(json.dumps({"unique_triangles": uniq, "unique_points": pts}))
"""
    p = subprocess.run([PY, "-c", code, path], capture_output=True, text=True)
    if p.returncode != 0:
        return {}
    return json.loads(p.stdout)


# --------------------------------------------------------------------------
# comparing answers
# --------------------------------------------------------------------------

def compare(tool_report, manifold, variant, rel=1e-6):
    """Worst relative d_min difference, frames that disagree on whether a
    side violates, and frames whose violating prim sets differ."""
    tool = {float(f["frame"]): f for f in tool_report["frames"]}
    worst, presence, prim_sets, n = 0.0, [], [], 0
    for f in manifold[variant]["per_frame"]:
        t = tool[float(f["frame"])]
        for side in ("left", "right"):
            a, b = f[side]["d_min"], t[side]["d_min"]
            if (a is None) != (b is None):
                presence.append((f["frame"], side, a, b))
                continue
            if a is not None:
                n += 1
                worst = max(worst, abs(a - b) / max(abs(b), 1e-300))
            if sorted(f[side]["prims"]) != sorted(t[side]["prims"]):
                prim_sets.append((f["frame"], side))
    return {"max_rel_diff": worst, "violating_sides": n, "presence_mismatch": presence,
            "prim_set_mismatch": prim_sets[:20], "prim_set_mismatches": len(prim_sets),
            "agree": not presence and worst <= rel}


def verdict(value, target):
    limit, kind, label = target
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return label, "n/a", None
    if kind == "max":
        ok = value <= limit
        factor = value / limit
        text = "PASS" if ok else f"MISS ({factor:.2f}x the limit)"
    else:
        ok = value >= limit
        factor = limit / value if value > 0 else math.inf
        text = "PASS" if ok else f"MISS ({factor:.2f}x short)"
    return label, text, ok


def med(rows, key):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "out"))
    ap.add_argument("--repeat", type=int, default=3, help="annotate runs per scene (median reported)")
    ap.add_argument("--only", default="a,b,c,d,e,f,g,h")
    ap.add_argument("--skip-manifold", action="store_true")
    ap.add_argument("--skip-answer", action="store_true",
                    help="d to h: no extra untimed run for the answer (--report); halves a run on a loaded machine")
    ap.add_argument("--reuse-cities", action="store_true", help="do not regenerate (and time) existing city layers")
    a = ap.parse_args()
    if not os.path.exists(BIN):
        raise SystemExit(f"{BIN} is missing: run `make setup` (or `make bench`)")
    os.makedirs(a.out, exist_ok=True)
    scenes = a.only.split(",")
    p = lambda name: os.path.join(a.out, name)
    t_timings = {"annotate": supports_timings("annotate"), "city": supports_timings("city")}
    log = open(p("bench.log"), "w")
    results = {"machine": {"cores": os.cpu_count(), "load_avg_start": os.getloadavg()},
               "tool": subprocess.run([BIN, "--version"], capture_output=True, text=True).stdout.strip(),
               "timings_flag": t_timings, "scenes": {}}

    # ---- scenes
    shot = p("shot_camera.usda")
    if not os.path.exists(shot):
        make_scenes.write_shot(shot)
    for s, density in (("a", 1), ("b", 100)):
        if s not in scenes:
            continue
        city = p(f"city_{s}.usdc")
        res = results["scenes"].setdefault(s, {})
        if a.reuse_cities and os.path.exists(city):
            res["city"] = None
        else:
            print(f"[{s}] usdstereo city --density {density} ...", file=sys.stderr, flush=True)
            row = city_once(shot, city, density, p(f"city_{s}.timings.json") if t_timings["city"] else None)
            res["city"] = row
            log.write(f"city {s}: {json.dumps({k: v for k, v in row.items() if k != 'procs'})}\n")
            if s == "a":
                res["city_floor"] = against = city_against_floor(shot, city, density, row, a.repeat, p)
                res["city_floor_ratio"] = against["ratio"]
                log.write(f"city a against its pxr floor: {json.dumps(against)}\n")
        scene = p(f"scene_{s}.usda")
        if not os.path.exists(scene):
            make_scenes.write_composed(scene, [f"./city_{s}.usdc", "./shot_camera.usda"], f"usdstereo bench scene {s}")
    if "c" in scenes:
        if not os.path.exists(p("proto_rock.usdc")):
            make_scenes.write_rock_asset(p("proto_rock.usdc"))
        if not os.path.exists(p("scene_c.usdc")):
            make_scenes.write_scene_c(p("scene_c.usdc"), "proto_rock.usdc", "shot_camera.usda")
        results["scenes"].setdefault("c", {})["city"] = None
    for s in MANY_PRIM_SCENES:
        if s in scenes:
            if not os.path.exists(p(f"scene_{s}.usdc")):
                make_scenes.write_many_prim_scene(a.out, s)
            results["scenes"].setdefault(s, {})["city"] = None

    # ---- annotate
    scene_file = {"a": "scene_a.usda", "b": "scene_b.usda", "c": "scene_c.usdc", "d": "scene_d.usdc", "e": "scene_e.usdc",
                  "f": "scene_f.usdc", "g": "scene_g.usdc", "h": "scene_h.usdc"}
    for s in scenes:
        res = results["scenes"][s]
        path = p(scene_file[s])
        res["file"] = path
        res.update(unique_triangles(path))
        runs, floors = [], []
        for k in range(a.repeat):
            if s in MANY_PRIM_SCENES:
                print(f"[{s}] pxr floor, run {k + 1}/{a.repeat} ...", file=sys.stderr, flush=True)
                floors.append(floor_once(path, p(f"{s}.floor.usda")))
            print(f"[{s}] usdstereo annotate, run {k + 1}/{a.repeat} ...", file=sys.stderr, flush=True)
            runs.append(annotate_once(path, p(f"{s}.stereo.usdc"), p(f"{s}.timings.json") if t_timings["annotate"] else None))
        # one more run for the answer (its --report is not timed)
        if not (a.skip_answer and s in MANY_PRIM_SCENES):
            check = annotate_once(path, p(f"{s}.stereo.usdc"), None, report=p(f"{s}.report.json"))
            res["answer_summary"] = check["summary"]
        res["annotate_runs"] = runs
        for key in ("wall_s", "cpu_s", "read_s", "detect_s", "write_s", "total_s", "bridge_read_s"):
            res[key] = med(runs, key)
        res["time_maxrss_mb"] = max(r["time_maxrss_mb"] or 0 for r in runs)
        res["tree_peak_mb"] = max(r["tree_peak_mb"] for r in runs)
        res["tool_peak_rss_mb"] = max((r.get("peak_rss_mb") or 0 for r in runs), default=0) or None
        res["rss_mb"] = max(res["time_maxrss_mb"], res["tree_peak_mb"], res["tool_peak_rss_mb"] or 0)
        res["procs"] = max(runs, key=lambda r: r["tree_peak_mb"])["procs"]
        for key in ("meshes", "placements", "placed_triangles"):
            res[key] = runs[0].get(key)
        log.write(f"annotate {s}: {json.dumps(runs)}\n")
        if floors:
            res["floor"] = {"wall_s": med(floors, "wall_s"), "cpu_s": med(floors, "cpu_s"), "peak_mb": max(f["peak_mb"] for f in floors),
                            "footprint_mb": max(f["footprint_mb"] for f in floors), "runs": floors}
            res["floor_ratio"] = res["wall_s"] / res["floor"]["wall_s"]
            res["floor_cpu_ratio"] = res["cpu_s"] / res["floor"]["cpu_s"] if res["floor"]["cpu_s"] else None
            # The bridge and its forked workers against the floor's one
            # process (TreeSampler's footprint: a page a worker shares with
            # the bridge counts once); the largest single process's
            # resident peak against the floor's is kept beside it.
            bridge = max((r.get("timings_json") or {}).get("bridge_peak_rss_mb") or 0 for r in runs)
            res["bridge_peak_mb"] = bridge or None
            res["bridge_rss_ratio"] = bridge / res["floor"]["peak_mb"] if bridge else None
            res["bridge_footprint_mb"] = max(r["bridge_footprint_mb"] for r in runs)
            res["floor_memory_ratio"] = res["bridge_footprint_mb"] / res["floor"]["footprint_mb"] if res["floor"]["footprint_mb"] else None
            tool = max((r.get("timings_json") or {}).get("tool_peak_rss_mb") or 0 for r in runs)
            res["tool_bytes_per_triangle"] = tool * 2 ** 20 / res["placed_triangles"] if tool and res.get("placed_triangles") else None
    if "c" in results["scenes"]:
        c = results["scenes"]["c"]
        # never expanded: the tool reads each prototype's mesh once and places it
        c["not_expanded"] = 1.0 if (c.get("meshes") or 0) <= 4 and (c.get("placements") or 0) >= 5500 else 0.0

    # ---- manifold3d baseline (a)
    if "a" in scenes and not a.skip_manifold:
        print("[a] manifold3d baseline (every model, then bbox-culled), 240 frames ...", file=sys.stderr, flush=True)
        mj = p("manifold_a.json")
        r = measured([PY, os.path.join(HERE, "manifold_detect.py"), p("scene_a.usda"), "--json", mj, "--repeat", str(a.repeat)], log)
        if r["rc"] != 0:
            raise SystemExit(f"manifold_detect.py failed:\n{r['stderr']}")
        with open(mj) as fh:
            man = json.load(fh)
        with open(p("a.report.json")) as fh:
            tool_report = json.load(fh)
        res = results["scenes"]["a"]
        res["manifold"] = {k: man[k] for k in ("models", "triangles", "read_s", "convert_s", "all_vs_culled_max_rel_diff")}
        res["manifold"]["load_avg_1min"] = r["load_avg_1min"]
        res["manifold"]["peak_mb"] = max(r["time_maxrss_mb"] or 0, r["tree_peak_mb"])
        for v in ("all", "culled"):
            res["manifold"][v] = {"seconds": man[v]["seconds"], "rf_build_s": man[v].get("rf_build_s"), "booleans": man[v]["booleans"],
                                  "vs_tool": compare(tool_report, man, v)}
        # ratios: the fastest run of each side (the machine is shared; the
        # fastest run is the least disturbed one)
        det = min(r["detect_s"] for r in res["annotate_runs"] if r.get("detect_s") is not None)
        res["detect_s_min"] = det
        res["ratio_all"] = man["all"]["seconds"] / det if det else None
        res["ratio_culled"] = man["culled"]["seconds"] / det if det else None

    # ---- scenes not run this time keep their last results (--only)
    for s in scenes:
        results["scenes"][s]["measured_at"] = time.strftime("%Y-%m-%d %H:%M:%S")
    try:
        with open(p("results.json")) as fh:
            previous = json.load(fh)
        for s, res in previous.get("scenes", {}).items():
            if s not in results["scenes"]:
                res["from_an_earlier_run"] = True
                results["scenes"][s] = res
    except (FileNotFoundError, ValueError):
        pass

    # ---- verdicts
    verdicts = []
    for (s, key), target in TARGETS.items():
        if s not in results["scenes"]:
            continue
        res = results["scenes"][s]
        if key == "annotate_s":
            value = res.get("wall_s")
        elif key == "city_s":
            value = (res.get("city") or {}).get("wall_s")
        else:
            value = res.get(key)
        label, text, ok = verdict(value, target)
        verdicts.append({"scene": s, "target": label, "value": value, "verdict": text, "ok": ok})
        if key == "city_s" and res.get("city"):
            # the generation alone, for the record (the command also starts
            # the bridge, reads the rig and writes the layer)
            g = res["city"].get("gen_s")
            label2, text2, ok2 = verdict(g, (target[0], "max", target[2] + " (generation step alone)"))
            verdicts.append({"scene": s, "target": label2, "value": g, "verdict": text2, "ok": ok2})
    results["verdicts"] = verdicts
    results["machine"]["load_avg_end"] = os.getloadavg()
    with open(p("results.json"), "w") as fh:
        json.dump(results, fh, indent=1)
        fh.write("\n")
    log.close()
    print_table(results)
    return 0


def fmt(v, spec=".3f", none="-"):
    return none if v is None else format(v, spec)


def print_table(results):
    sc = results["scenes"]
    names = {"a": "(a) paper-size city", "b": "(b) city x100", "c": "(c) heavy instancing", "d": "(d) 25k meshes",
             "e": "(e) 250k small prims", "f": "(f) studio-style set",
             "g": "(g) Maya-style set", "h": "(h) layout set"}
    print()
    print(f"usdstereo bench: {results['tool']}, {results['machine']['cores']} cores, "
          f"load average {results['machine']['load_avg_start'][0]:.2f} -> {results['machine']['load_avg_end'][0]:.2f}"
          f"; split from {'--timings' if results['timings_flag']['annotate'] else 'the --verbose line'}")
    hdr = (f"{'scene':22s} {'unique tris':>12s} {'instanced':>12s} {'annotate s':>10s} {'read s':>7s} {'detect s':>8s} "
           f"{'write s':>7s} {'peak MB':>8s} {'city s (gen)':>14s} {'vs m3d all':>10s} {'vs m3d bbox':>11s}")
    print(hdr)
    print("-" * len(hdr))
    for s in ("a", "b", "c", "d", "e", "f", "g", "h"):
        if s not in sc:
            continue
        r = sc[s]
        if r.get("from_an_earlier_run"):
            names[s] += "*"
        city = r.get("city") or {}
        cs = f"{fmt(city.get('wall_s'), '.2f')} ({fmt(city.get('gen_s'), '.2f')})" if city else "-"
        ra = f"{r['ratio_all']:.1f}x" if r.get("ratio_all") else "-"
        rc = f"{r['ratio_culled']:.1f}x" if r.get("ratio_culled") else "-"
        print(f"{names[s]:22s} {r.get('unique_triangles', 0):>12,d} {r.get('placed_triangles') or 0:>12,d} "
              f"{fmt(r.get('wall_s'), '.2f'):>10s} {fmt(r.get('read_s'), '.2f'):>7s} {fmt(r.get('detect_s')):>8s} "
              f"{fmt(r.get('write_s'), '.2f'):>7s} {fmt(r.get('rss_mb'), '.0f'):>8s} {cs:>14s} {ra:>10s} {rc:>11s}")
    if any(r.get("from_an_earlier_run") for r in sc.values()):
        print("* not run this time (--only): from the earlier run of " + ", ".join(
            f"{k} at {r.get('measured_at', '?')}" for k, r in sc.items() if r.get("from_an_earlier_run")))
    print()
    if "a" in sc and sc["a"].get("manifold"):
        m = sc["a"]["manifold"]
        print(f"(a) detection, 240 frames x 2 sides (fastest of the runs; ratios from these): usdstereo {sc['a'].get('detect_s_min', sc['a']['detect_s']) * 1e3:.1f} ms "
              f"(median {sc['a']['detect_s'] * 1e3:.1f} ms); "
              f"manifold3d every model ∩ RF− {m['all']['seconds']:.2f} s ({m['all']['booleans']:,d} booleans); "
              f"after bbox culling {m['culled']['seconds']:.3f} s ({m['culled']['booleans']:,d} booleans); "
              f"of which building the 480 RF− solids {m['culled']['rf_build_s']:.3f} s; "
              f"{m['models']} models, {m['triangles']:,d} triangles (mesh-to-manifold conversion {m['convert_s']:.2f} s, not counted)")
        for v in ("all", "culled"):
            c = m[v]["vs_tool"]
            print(f"    d_min vs the tool ({v}): {'agree' if c['agree'] else 'DISAGREE'}, max relative difference "
                  f"{c['max_rel_diff']:.1e} over {c['violating_sides']} violating frame-sides, "
                  f"{len(c['presence_mismatch'])} presence mismatches, {c['prim_set_mismatches']} prim-set mismatches")
    for s in MANY_PRIM_SCENES:
        if s in sc and sc[s].get("floor"):
            r, f = sc[s], sc[s]["floor"]
            print(f"{names[s]}: annotate {r['wall_s']:.2f} s vs the pxr floor {f['wall_s']:.2f} s: {r['floor_ratio']:.2f}x "
                  f"(CPU {fmt(r.get('cpu_s'), '.2f')} vs {fmt(f.get('cpu_s'), '.2f')} s: {fmt(r.get('floor_cpu_ratio'), '.2f')}x); "
                  f"bridge peak (with its workers) {fmt(r.get('bridge_footprint_mb'), '.0f')} MB vs the floor's {fmt(f.get('footprint_mb'), '.0f')} MB: "
                  f"{fmt(r.get('floor_memory_ratio'), '.2f')}x (largest resident set {fmt(r.get('bridge_peak_mb'), '.0f')} MB vs "
                  f"{f['peak_mb']:.0f} MB: {fmt(r.get('bridge_rss_ratio'), '.2f')}x); tool {fmt(r.get('tool_bytes_per_triangle'), '.1f')} bytes per placed triangle "
                  f"(medians of {len(f['runs'])} alternating runs, load average {f['runs'][0]['load_avg_1min']:.1f})")
    if "a" in sc and sc["a"].get("city_floor"):
        c = sc["a"]["city_floor"]
        print(f"{names['a']}: city end to end {c['city_wall_s']:.2f} s vs generation {c['gen_s']:.2f} s + the pxr floor "
              f"{c['floor_s']:.2f} s: {c['ratio']:.2f}x (target ≤ 1.5x); per round {' '.join(f'{x:.2f}' for x in c['ratios'])}; "
              f"city write {fmt(c.get('write_s'), '.2f')} s (medians of {len(c['ratios'])} alternating runs, "
              f"load average {min(c['loads']):.1f}..{max(c['loads']):.1f})")
    for s in ("a", "b", "c", "d", "e", "f", "g", "h"):
        if s in sc:
            r = sc[s]
            procs = ", ".join(f"{n} {h:.0f}" for n, h in r.get("procs", [])[:3])
            city = r.get("city") or {}
            extra = f"; city: {city.get('buildings')} buildings, ~{city.get('points_approx')} points, ~{city.get('triangles_approx')} triangles, city peak {max(city.get('time_maxrss_mb') or 0, city.get('tree_peak_mb') or 0, city.get('peak_rss_mb') or 0):.0f} MB, city read/write {fmt(city.get('read_s'), '.2f')}/{fmt(city.get('write_s'), '.2f')} s" if city else ""
            print(f"{names[s]}: {r.get('meshes')} meshes, {r.get('placements')} placements; peak memory: tree sum {r['tree_peak_mb']:.0f} MB, "
                  f"GNU time max {r['time_maxrss_mb']:.0f} MB, per process VmHWM MB: {procs}"
                  f"{'; tool peak_rss_mb ' + format(r['tool_peak_rss_mb'], '.0f') if r.get('tool_peak_rss_mb') else ''}; "
                  f"bridge read {fmt(r.get('bridge_read_s'), '.2f')} s{extra}")
    print()
    print(f"{'scene':6s} {'target':52s} {'measured':>10s}  verdict")
    for v in results["verdicts"]:
        val = v["value"]
        vs = "-" if val is None else (f"{val:.3f}" if val < 10 else f"{val:.1f}")
        print(f"({v['scene']})    {v['target']:52s} {vs:>10s}  {v['verdict']}")
    print(f"\nresults: {os.path.join(HERE, 'out', 'results.json')}")


if __name__ == "__main__":
    sys.exit(main())
