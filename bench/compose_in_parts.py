#!/usr/bin/env python3
"""Measures the design of a read in parts before it was built
(ARCHITECTURE.md, "Composing a set in parts"): two processes that each
compose and read only their half of a set, against the pxr floor
(bench/pxr_floor.py),
timed and sampled alternately in one run, as bench/run.py does. Its child
is forked right after this process opened the stage, which can hang about
once in 300 reads (docs/PLATFORM.md, "A forked child must not compose");
the bridge's workers are forked by its zygote instead (workers.Zygote).

    .venv/bin/python bench/compose_in_parts.py STAGE [STAGE ...] [--repeat N]

Why: a worker forked after the bridge composed the whole stage copies
every page either process writes after the fork (docs/PLATFORM.md,
"Forked workers and the heap"), so on sets of many small prims (bench f
to h) the bridge and its worker stay at 1.45x to 1.64x the floor's
footprint. Memory a process allocates after the fork is its own and is
counted once; so each process here composes its part after it.

How a stage is split (this probe's rule, not a product's):
- With payloads: the stage is opened with none loaded (Usd.Stage.LoadNone);
  its loadable prims, in path order, are cut in two contiguous halves, and
  each process loads its half (`LoadAndUnload`) after the fork.
- Without: the root layer's prim specs are walked down from the pseudo-root
  to the first one with at least SPLIT_CHILDREN children (the set's
  placements); each process opens the stage masked to its half of them
  (`Usd.Stage.OpenMasked`). Specs that other layers or arcs bring are not
  seen. A stage whose parts do not hold every mesh the floor reads is
  reported and not measured.
Each process then reads every mesh of its half's points and topology into
numpy once (the floor's read). Prints, per stage, the medians of the
wall time and of the Python processes' footprint (bench/run.py
`TreeSampler`: a forked child's private pages only), and their ratios to
the floor's.
"""
import argparse
import json
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

# A spec with this many children or more is where the set is cut.
SPLIT_CHILDREN = 16


def read_meshes(stage, roots):
    """The floor's read (`pxr_floor.read_meshes`) of the prims at and below
    `roots`; how many meshes."""
    from pxr import Usd
    import pxr_floor
    return sum(pxr_floor.read_meshes(Usd.PrimRange(stage.GetPrimAtPath(root), Usd.PrimDefaultPredicate))[0]
               for root in roots)


def split_point(layer):
    """The path of the first prim spec, walking the root layer down through
    each spec's largest child, with SPLIT_CHILDREN children or more."""
    spec = layer.pseudoRoot
    while len(spec.nameChildren) < SPLIT_CHILDREN:
        children = list(spec.nameChildren)
        if not children:
            return None
        spec = max(children, key=lambda c: len(c.nameChildren))
    return spec.path


def has_payloads(stage_path):
    """Whether the stage has loadable prims, asked in a process of its own
    (`--payloads`). Opening a set without payloads composes all of it,
    even with `LoadNone`. Done in the measured process before the fork,
    it would put the whole set in both processes."""
    import subprocess
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--payloads", stage_path],
                         check=True, capture_output=True, text=True).stdout
    return out.strip() == "yes"


def part(stage_path, how):
    """One run of the two-process read (`how`: "payloads" or "masks");
    prints one JSON line. Nothing below the cut is composed before the
    fork."""
    from pxr import Sdf, Usd
    t0 = time.perf_counter()
    if how == "payloads":
        stage = Usd.Stage.Open(stage_path, Usd.Stage.LoadNone)
        parts = sorted(stage.FindLoadable())
    else:
        stage = None
        layer = Sdf.Layer.FindOrOpen(stage_path)  # held: a spec is valid while its layer lives
        at = split_point(layer)
        if at is None:
            print(json.dumps({"error": "no payloads, and no prim spec of the root layer has enough children"}))
            return 1
        parts = [c.path for c in layer.GetPrimAtPath(at).nameChildren]
    half = len(parts) // 2
    halves = (parts[:half], parts[half:])

    def compose_and_read(share):
        if stage is not None:
            stage.LoadAndUnload(set(share), set())
            return read_meshes(stage, share)
        mask = Usd.StagePopulationMask()
        for p in share:
            mask.Add(p)
        return read_meshes(Usd.Stage.OpenMasked(stage_path, mask), share)
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read_end)
        code = 0
        try:
            os.write(write_end, str(compose_and_read(halves[1])).encode())
        except BaseException:  # noqa: B036 - a forked child never returns into the caller
            import traceback
            traceback.print_exc()
            code = 1
        os._exit(code)
    os.close(write_end)
    meshes = compose_and_read(halves[0])
    theirs = os.read(read_end, 64)
    _, status = os.waitpid(pid, 0)
    if status != 0 or not theirs:
        print(json.dumps({"error": "the second process failed"}))
        return 1
    meshes += int(theirs)
    print(json.dumps({"how": how, "parts": len(parts), "meshes": meshes, "total_s": time.perf_counter() - t0}))
    return 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("stages", nargs="+")
    ap.add_argument("--repeat", type=int, default=3)
    # The measured run, and the question before it (`has_payloads`).
    ap.add_argument("--part", choices=("payloads", "masks"), help=argparse.SUPPRESS)
    ap.add_argument("--payloads", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.part:
        return part(args.stages[0], args.part)
    if args.payloads:
        from pxr import Usd
        print("yes" if Usd.Stage.Open(args.stages[0], Usd.Stage.LoadNone).FindLoadable() else "no")
        return 0
    import run as bench
    python = sys.executable
    floor_layer = os.path.join(tempfile.gettempdir(), f"usdstereo_parts_floor_{os.getpid()}.usda")
    for stage in args.stages:
        floors, parts, info = [], [], None
        how = "payloads" if has_payloads(stage) else "masks"
        for _ in range(args.repeat):
            # Alternating, so both see the same machine.
            f = bench.measured([python, os.path.join(HERE, "pxr_floor.py"), stage, floor_layer])
            p = bench.measured([python, os.path.abspath(__file__), "--part", how, stage])
            if f["rc"] or p["rc"]:
                print(f"{stage}: a run failed:\n{f['stderr'][-400:]}{p['stdout'][-400:]}{p['stderr'][-400:]}")
                return 1
            info = json.loads(p["stdout"].strip().splitlines()[-1])
            floor_meshes = json.loads(f["stdout"].strip().splitlines()[-1])["meshes"]
            if info["meshes"] != floor_meshes:
                print(f"{stage}: not measured: its two parts hold {info['meshes']} of the floor's {floor_meshes} meshes")
                return 1
            floors.append(f)
            parts.append(p)

        def median(runs, key):
            return statistics.median(r[key] for r in runs)
        fw, pw = median(floors, "wall_s"), median(parts, "wall_s")
        fm, pm = median(floors, "python_peak_mb"), median(parts, "python_peak_mb")
        print(f"{stage}: {info['meshes']} meshes in two parts ({info['how']}, {info['parts']} prims cut in two): "
              f"{pw:.2f} s vs the floor's {fw:.2f} s ({pw / fw:.2f}x); footprint {pm:.0f} MB vs {fm:.0f} MB ({pm / fm:.2f}x); "
              f"medians of {args.repeat} alternating runs")
    if os.path.exists(floor_layer):
        os.unlink(floor_layer)
    return 0


if __name__ == "__main__":
    sys.exit(main())
