"""Forked worker processes for the bridge's per-frame work: skinning a
character's frames (`skinning.SkinnedFrames.blocks`) and reading an FX
cache's frames (`SceneReader.add_mesh`), spread over the cores.

pxr's Python bindings hold the GIL and the work they do per frame (UsdSkel's
SkinPoints, a crate file's decompression) runs on one core
(docs/PLATFORM.md), so threads do not pay: processes do. A worker is a
fork of the bridge taken when the work starts, so it has the composed stage
and every query already made; it computes its share of the items and
pickles each, in order, into a pipe that this process reads. It never
writes to the protocol stream and ends with `os._exit` (nothing of the
bridge's runs in it after its work). The pipe's capacity keeps a worker at
most about one item ahead, so memory stays a few items per worker.

Determinism: every item is computed by the same code on the same stage,
whichever process computes it, so the result does not depend on how many
processes there are.
"""
import os
import pickle

# Processes at most (this one and its workers): the pipe to the tool is one
# stream, so more than a few do not pay.
MAX_PROCESSES = 4


def processes():
    """How many processes share per-frame work: one per core this process
    may run on, at most MAX_PROCESSES."""
    return max(1, min(MAX_PROCESSES, len(os.sched_getaffinity(0))))


class WorkerFailed(Exception):
    """A worker died or failed before sending all its items."""


def in_order(compute, count):
    """Yields `compute(i)` for i in 0 .. count-1, in order; item i is
    computed by process `i % P` of P (`processes()`, fewer when there are
    fewer items), this one doing items 0, P, 2P, ... Items must pickle. An
    exception in a worker is reported here as `WorkerFailed` (the worker's
    traceback goes to stderr)."""
    p = min(processes(), count)
    workers = []
    for k in range(1, p):
        workers.append(_Worker(compute, range(k, count, p), [w.pipe for w in workers]))
    try:
        for i in range(count):
            yield compute(i) if i % p == 0 else workers[i % p - 1].next()
    finally:
        # Every pipe first, then the waits: a worker blocked on a full pipe
        # ends (broken pipe) once its reader is gone.
        for w in workers:
            w.pipe.close()
        for w in workers:
            w.wait()


class _Worker:
    def __init__(self, compute, items, earlier_pipes):
        read_end, write_end = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:
            os.close(read_end)
            # The earlier workers' pipes are the bridge's to read, not this
            # one's: held open here, they would not break when it stops.
            for pipe in earlier_pipes:
                pipe.close()
            code = 0
            try:
                with os.fdopen(write_end, "wb", buffering=1 << 16) as out:
                    for i in items:
                        pickle.dump(compute(i), out, protocol=pickle.HIGHEST_PROTOCOL)
            except BrokenPipeError:
                code = 1  # the bridge stopped reading (it failed or ended early)
            except BaseException:  # noqa: B036 - a worker never returns into the bridge
                import traceback
                traceback.print_exc()
                code = 1
            os._exit(code)
        os.close(write_end)
        self.pipe = os.fdopen(read_end, "rb", buffering=1 << 16)

    def next(self):
        try:
            return pickle.load(self.pipe)
        except EOFError:
            raise WorkerFailed("a per-frame worker of the bridge stopped short (see the lines above)") from None

    def wait(self):
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass
