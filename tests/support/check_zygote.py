#!/usr/bin/env python3
"""Checks that the workers of a read in parts can compose, read after read,
while the bridge composes beside them (python_bridge/workers.py, `Zygote`;
docs/PLATFORM.md, "A forked child must not compose").

    check_zygote.py STAGE [--reads N] [--direct]

STAGE: a set of payloads (tests/support/make_layout_set.py). Each of the N
reads (default 30) opens STAGE with no payload loaded here, starts two
`workers.InSequence` workers that each open it themselves and load their
third of its payloads, loads the last third here while they work, and
takes their prim counts. A worker that has not answered within
HANG_SECONDS is counted as hung (and killed). Meanwhile a thread here
composes STAGE again and again, so that pxr's thread pool (TBB) is busy
in this process whenever a worker is asked for: a worker forked from here
then would copy its locks mid-use.

With --direct the workers are forked from this process instead (what the
bridge did before the zygote): the measurement of what the zygote
prevents, not a check. Forked so, while this process composes in its
thread, 5 of 100 reads hung and 2 failed (MemoryError in a worker's
first composition) on the 2-core machine; forked by the zygote, none of
100.

Prints {"reads": N, "hung": H, "wrong": W, "failures": F, "failed": [the
first three], "parents": [...], "zygote": PID, "this": PID}: `wrong`
counts reads whose parts' prim counts do not add up to the whole stage's;
`failures`, workers that raised; `parents`, the distinct parent pids of
the workers (the zygote's alone, unless --direct).
"""
import json
import os
import select
import signal
import sys
import threading

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python_bridge"))

import workers  # noqa: E402

# A worker that takes longer than this for a third of a small set is hung
# (it takes about 0.1 s).
HANG_SECONDS = 30


class LoadPart:
    """A worker's work: open the stage with no payload loaded, load
    `payloads`, and count the prims it then has (item 0), with its parent's
    pid."""

    def __init__(self, path, payloads):
        self.path, self.payloads = path, payloads

    def __call__(self, _):
        from pxr import Sdf, Usd
        stage = Usd.Stage.Open(self.path, Usd.Stage.LoadNone)
        stage.LoadAndUnload([Sdf.Path(p) for p in self.payloads], [])
        return os.getppid(), sum(1 for _ in stage.Traverse())


def main():
    path = sys.argv[1]
    reads = int(sys.argv[sys.argv.index("--reads") + 1]) if "--reads" in sys.argv else 30
    direct = "--direct" in sys.argv
    os.environ[workers.PROCESSES_VARIABLE] = "3"
    workers.Zygote.start()
    zygote = workers.Zygote.running()
    from pxr import Sdf, Usd
    whole_stage = Usd.Stage.Open(path)
    whole = sum(1 for _ in whole_stage.Traverse())
    skeleton_stage = Usd.Stage.Open(path, Usd.Stage.LoadNone)
    skeleton = sum(1 for _ in skeleton_stage.Traverse())
    del whole_stage, skeleton_stage

    stop = threading.Event()

    def compose_beside():
        while not stop.is_set():
            Usd.Stage.Open(path)
    beside = threading.Thread(target=compose_beside, daemon=True)
    beside.start()

    hung = wrong = 0
    parents, failed = set(), []
    for _ in range(reads):
        stage = Usd.Stage.Open(path, Usd.Stage.LoadNone)
        loadable = sorted(p.pathString for p in stage.FindLoadable())
        thirds = [loadable[k::3] for k in range(3)]
        if direct:
            started = [workers._Worker(LoadPart(path, part), range(1), [], False) for part in thirds[1:]]
        else:
            # As a read in parts starts its workers (read_in_parts).
            started = [workers.InSequence(LoadPart(path, part), 1).worker for part in thirds[1:]]
        stage.LoadAndUnload([Sdf.Path(p) for p in thirds[0]], [])
        counts = [sum(1 for _ in stage.Traverse())]
        for worker in started:
            if not select.select([worker.pipe], [], [], HANG_SECONDS)[0]:
                hung += 1
                os.kill(worker.pid or worker.zygote_child, signal.SIGKILL)
                worker.close()
                continue
            _, ok, value = worker.next()
            worker.close()
            worker.wait()
            if not ok:
                failed.append(f"{type(value).__name__}: {value}")
                continue
            parent, count = value
            parents.add(parent)
            counts.append(count)
        # Each part holds the skeleton (everything outside the payloads).
        if len(counts) == 3 and sum(counts) - 2 * skeleton != whole:
            wrong += 1
    stop.set()
    beside.join()
    print(json.dumps({"reads": reads, "hung": hung, "wrong": wrong, "failed": failed[:3], "failures": len(failed),
                      "parents": sorted(parents),
                      "zygote": zygote.pid if zygote else None, "this": os.getpid()}))


if __name__ == "__main__":
    # Ended with os._exit: an interpreter's teardown with the composing
    # thread inside pxr can hang.
    try:
        main()
        code = 0
    except BaseException:  # noqa: B036 - reported, and the exit code says so
        import traceback
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
