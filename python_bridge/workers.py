"""Forked worker processes for the bridge's heavy reading: skinning a
character's frames (`skinning.SkinnedFrames.blocks`), reading an FX
cache's frames (`SceneReader.add_mesh`) and the chunks of a stage of many
gprims (`SceneReader.read_stage`), spread over the cores; and one piece of
work beside this process's own (`InBackground`: the rig search while the
read is planned, `SearchAside`).

pxr's Python bindings hold the GIL and the work they do per frame (UsdSkel's
SkinPoints, a crate file's decompression) runs on one core
(docs/PLATFORM.md), so threads do not pay: processes do. A worker is a
fork of the bridge taken when the work starts, so it has the composed stage
and every query already made; it computes its share of the items, in order,
and hands each to this process. It never writes to the protocol stream and
ends with `os._exit` (nothing of the bridge's runs in it after its work).

How an item travels: its numpy arrays are copied into one of the worker's
two shared memory slots (`SLOT_BYTES` each, mapped before the fork) and only
a small description (the item with each array replaced by its place in the
slot) is pickled through a pipe, flushed at once (the bridge waits for it
whole); this process copies the arrays out (or lends them, `borrowed`) and
frees the slot. Pickling the arrays themselves through the pipe cost about
10 ms per 4 MB item (a 64 KB pipe, both processes scheduled in turn on
every page), more than decoding the frame. Arrays that do not fit a slot,
and everything that is not an array, travel pickled. A worker holds at most
two items (its two slots), so memory stays a few items per worker.

A worker computes in a thread of its own, and the bridge reads a stage in
another (`in_own_arena`): glibc then serves their allocations from arenas
other than the main one, whose scattered free chunks would have each
allocation copy a page the two processes share.

Determinism: every item is computed by the same code on the same stage,
whichever process computes it, and arrays arrive byte for byte, so the
result does not depend on how many processes there are.
"""
import gc
import mmap
import os
import pickle
import threading

import numpy as np

# Processes at most (this one and its workers): the pipe to the tool is one
# stream, so more than a few do not pay.
MAX_PROCESSES = 4
# Bytes of one shared slot: a block of a character's frames (the bridge's
# 16 MiB messages) or an FX cache's frame fits.
SLOT_BYTES = 24 << 20
# Each array's offset in a slot is a multiple of this.
_ALIGN = 64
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


def in_order(compute, count, borrowed=False):
    """Yields `compute(i)` for i in 0 .. count-1, in order; item i is
    computed by process `i % P` of P (`processes()`, fewer when there are
    fewer items), this one doing items 0, P, 2P, ... Items must pickle; the
    numpy arrays in them (as they are, or inside tuples and lists) arrive as
    arrays of this process. With `borrowed`, a worker's arrays are
    read-only views of its shared slot instead of copies, valid only until
    the next item is asked for (a caller that sends each item on before
    the next saves a copy). An exception `compute` raises in a worker is
    raised here when its item is asked for (as a `WorkerFailed` naming it
    if it does not pickle); a worker that dies is a `WorkerFailed`."""
    p = min(processes(), count)
    workers = []
    # The collector would write to every object the workers inherit (and
    # so copy each page of them into each worker): what exists now is left
    # out of its passes, here and in the workers (once, for nested calls).
    froze = p > 1 and gc.get_freeze_count() == 0
    if froze:
        gc.freeze()
    for k in range(1, p):
        workers.append(_Worker(compute, range(k, count, p), [w.pipe for w in workers] + [w.freed for w in workers], borrowed))
    try:
        for i in range(count):
            yield compute(i) if i % p == 0 else workers[i % p - 1].next()
    finally:
        # Every pipe first, then the waits: a worker blocked on a full pipe
        # ends (broken pipe) once its reader is gone.
        for w in workers:
            w.close()
        for w in workers:
            w.wait()
        if froze:
            gc.unfreeze()


class InBackground:
    """`compute()` in a forked worker, started now, while this process goes
    on (`result` waits for it, raising what it raised); with one process
    (`processes()`), computed here when `result` asks. The result must
    pickle. While the worker runs, what exists now is left out of the
    collector's passes, as in `in_order`. `close` ends it (waited for),
    whether or not its result was asked for."""

    def __init__(self, compute):
        self.compute, self.worker, self.froze = compute, None, False
        if processes() > 1:
            self.froze = gc.get_freeze_count() == 0
            if self.froze:
                gc.freeze()
            self.worker = _Worker(lambda _: compute(), range(1), [], False)

    def result(self):
        if self.worker is None:
            return self.compute()
        try:
            return self.worker.next()
        finally:
            self.close()

    def close(self):
        if self.worker is not None:
            self.worker.close()
            self.worker.wait()
            self.worker = None
            if self.froze:
                gc.unfreeze()
        self.compute = None


def is_borrowed(array):
    """Whether `array` is a view of a worker's slot (`in_order(...,
    borrowed=True)`), valid only for a while."""
    base = array
    while isinstance(base, np.ndarray):
        base = base.base
    if isinstance(base, memoryview):
        base = base.obj
    return isinstance(base, mmap.mmap)


class _Raised:
    """An exception a worker's `compute` raised, sent in place of its item."""

    def __init__(self, error):
        self.error = error


def _send_raised(error, out):
    """Sends `error` to the bridge: itself if it pickles, else a
    WorkerFailed naming it (its traceback on stderr)."""
    try:
        data = pickle.dumps(_Raised(error), protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(data)  # an exception with its own arguments may not come back
    except Exception:
        import traceback
        traceback.print_exception(error)
        data = pickle.dumps(_Raised(WorkerFailed(f"{type(error).__name__}: {error}")), protocol=pickle.HIGHEST_PROTOCOL)
    out.write(data)
    out.flush()


class _InSlot:
    """An array's place in a slot (what is pickled instead of it)."""

    def __init__(self, offset, dtype, shape):
        self.offset, self.dtype, self.shape = offset, dtype, shape


def _pack(value, slot):
    """`value` with its arrays copied into `slot` from its start (those that
    fit) and replaced by `_InSlot`s."""
    used = 0

    def walk(v):
        nonlocal used
        if isinstance(v, np.ndarray) and used + v.nbytes <= len(slot):
            a = np.ascontiguousarray(v)
            np.frombuffer(slot, dtype=a.dtype, count=a.size, offset=used).reshape(a.shape)[...] = a
            placed = _InSlot(used, a.dtype.str, a.shape)
            used += -(-a.nbytes // _ALIGN) * _ALIGN
            return placed
        if isinstance(v, tuple):
            return tuple(walk(x) for x in v)
        if isinstance(v, list):
            return [walk(x) for x in v]
        return v
    return walk(value)


def _unpack(value, slot, borrowed):
    """The inverse of `_pack`: every `_InSlot` copied out of `slot` (or,
    `borrowed`, a read-only view of it)."""
    if isinstance(value, _InSlot):
        dtype = np.dtype(value.dtype)
        count = int(np.prod(value.shape, dtype=np.int64))
        view = np.frombuffer(slot, dtype=dtype, count=count, offset=value.offset).reshape(value.shape)
        if borrowed:
            view.flags.writeable = False
            return view
        return view.copy()
    if isinstance(value, tuple):
        return tuple(_unpack(x, slot, borrowed) for x in value)
    if isinstance(value, list):
        return [_unpack(x, slot, borrowed) for x in value]
    return value


def in_own_arena(work):
    """`work()`'s result (or its exception), computed in a new thread,
    which glibc's malloc serves from an arena other than the main one.

    Why: a forked worker shares every page of the bridge until one of the
    two processes writes it, and the main arena (the heap) of a stage just
    composed is full of small free chunks. Served from there, each
    allocation either process makes writes one of those scattered pages
    and so copies it: reading 125,000 small meshes in a worker copied
    150 MB of the bridge's heap this way, and 19 MB when both processes
    read from arenas of their own (docs/PLATFORM.md, "Forked workers and
    the heap"). So the bridge reads a stage in a thread of its own
    (`read_scene`), and a worker computes its items in another."""
    outcome = []

    def run():
        try:
            outcome.append((True, work()))
        except BaseException as e:  # noqa: B036 - raised again in the caller's thread
            outcome.append((False, e))
    thread = threading.Thread(target=run, name="usdstereo-read")
    thread.start()
    thread.join()
    ok, value = outcome[0]
    if not ok:
        raise value
    return value


class _Worker:
    def __init__(self, compute, items, earlier_pipes, borrowed):
        # Two slots: the worker fills one while this process empties the
        # other. A token on `freed` gives a slot back, in turn.
        self.slots = [mmap.mmap(-1, SLOT_BYTES), mmap.mmap(-1, SLOT_BYTES)]
        read_end, write_end = os.pipe()
        freed_read, freed_write = os.pipe()
        os.write(freed_write, b"\x01" * len(self.slots))
        self.pid = os.fork()
        if self.pid == 0:
            global _IN_WORKER
            _IN_WORKER = True
            os.close(read_end)
            os.close(freed_write)
            # The earlier workers' pipes are the bridge's to use, not this
            # one's: held open here, they would not break when it stops.
            for pipe in earlier_pipes:
                pipe.close()
            os._exit(in_own_arena(lambda: self._serve(compute, items, write_end, freed_read)))
        os.close(write_end)
        os.close(freed_read)
        self.pipe = os.fdopen(read_end, "rb", buffering=1 << 16)
        self.freed = os.fdopen(freed_write, "wb", buffering=0)
        self.received = 0
        # Borrowed: the slot of the item last handed out, freed when the
        # next one is asked for.
        self.borrowed, self.lent = borrowed, False

    def _serve(self, compute, items, write_end, freed_read):
        """The worker's loop: computes its items in order, each into the next
        free slot, and sends them; its exit code."""
        code = 0
        try:
            with os.fdopen(write_end, "wb", buffering=1 << 16) as out:
                for n, i in enumerate(items):
                    if not os.read(freed_read, 1):
                        raise BrokenPipeError
                    slot = self.slots[n % len(self.slots)]
                    try:
                        item = compute(i)
                    except Exception as e:
                        # Raised again where the bridge asks for the item,
                        # so the user reads what one process would report.
                        _send_raised(e, out)
                        code = 1
                        break
                    pickle.dump(_pack(item, slot), out, protocol=pickle.HIGHEST_PROTOCOL)
                    # Now, not when the next item fills the buffer: the bridge is
                    # waiting for this one's last bytes.
                    out.flush()
        except BrokenPipeError:
            code = 1  # the bridge stopped reading (it failed or ended early)
        except BaseException:  # noqa: B036 - a worker never returns into the bridge
            import traceback
            traceback.print_exc()
            code = 1
        return code

    def next(self):
        if self.lent:
            self._free()
        try:
            packed = pickle.load(self.pipe)
        except EOFError:
            raise WorkerFailed("a worker of the bridge stopped short (see the lines above)") from None
        if isinstance(packed, _Raised):
            raise packed.error
        slot = self.slots[self.received % len(self.slots)]
        self.received += 1
        item = _unpack(packed, slot, self.borrowed)
        if self.borrowed:
            self.lent = True
        else:
            self._free()
        return item

    def _free(self):
        """Gives the worker back the slot of the item last received."""
        self.lent = False
        try:
            self.freed.write(b"\x01")
        except BrokenPipeError:
            pass  # the worker has sent its last item and ended

    def close(self):
        self.pipe.close()
        try:
            self.freed.close()
        except BrokenPipeError:
            pass

    def wait(self):
        # The slots are unmapped when the last view of them goes (a
        # borrowed item may outlive the workers).
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass
