"""Forked worker processes for the bridge's heavy reading: skinning a
character's frames (`skinning.SkinnedFrames.blocks`), reading an FX
cache's frames (`SceneReader.add_mesh`) and the chunks of a stage of many
gprims (`SceneReader.read_stage`), spread over the cores.

pxr's Python bindings hold the GIL and the work they do per frame (UsdSkel's
SkinPoints, a crate file's decompression) runs on one core
(docs/PLATFORM.md), so threads do not pay: processes do. A worker is a
fork of the bridge taken when the work starts, so it has the composed stage
and every query already made; it computes its share of the items and
pickles each, in order, into a pipe that this process reads. It never
writes to the protocol stream and ends with `os._exit` (nothing of the
bridge's runs in it after its work). The pipe's capacity keeps a worker at
most about one item ahead, so memory stays a few items per worker; each
item is flushed as soon as it is pickled (the bridge waits for it whole).

Determinism: every item is computed by the same code on the same stage,
whichever process computes it, so the result does not depend on how many
processes there are.
"""
import gc
import os
import pickle

# Processes at most (this one and its workers): the pipe to the tool is one
# stream, so more than a few do not pay.
MAX_PROCESSES = 4
# True in a worker: its share of the work runs in it alone (a worker that
# forked workers of its own would only oversubscribe the cores).
_IN_WORKER = False


# Sets how many processes share the work (1: this one alone), for a farm
# task given fewer cores than the machine has; at most MAX_PROCESSES.
PROCESSES_VARIABLE = "USDSTEREO_BRIDGE_PROCESSES"


def processes():
    """How many processes share the work: PROCESSES_VARIABLE if set, else
    one per core this process may run on; at most MAX_PROCESSES; one in a
    worker."""
    if _IN_WORKER:
        return 1
    wanted = os.environ.get(PROCESSES_VARIABLE)
    if wanted:
        if not wanted.isdigit() or int(wanted) < 1:
            raise SettingError(f"{PROCESSES_VARIABLE}={wanted!r}: expected a whole number of processes, 1 or more")
        return min(MAX_PROCESSES, int(wanted))
    return max(1, min(MAX_PROCESSES, len(os.sched_getaffinity(0))))


class SettingError(ValueError):
    """PROCESSES_VARIABLE holds no number of processes."""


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
    # The collector would write to every object the workers inherit (and
    # so copy each page of them into each worker): what exists now is left
    # out of its passes, here and in the workers (once, for nested calls).
    froze = p > 1 and gc.get_freeze_count() == 0
    if froze:
        gc.freeze()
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
        if froze:
            gc.unfreeze()


class _Worker:
    def __init__(self, compute, items, earlier_pipes):
        read_end, write_end = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:
            global _IN_WORKER
            _IN_WORKER = True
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
                        # Now, not when the next item fills the buffer: the bridge is
                        # waiting for this one's last bytes.
                        out.flush()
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
