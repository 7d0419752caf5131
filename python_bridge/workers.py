"""Forked worker processes for the bridge's heavy reading: skinning a
character's frames (`skinning.SkinnedFrames.blocks`), reading an FX
cache's frames (`SceneReader.add_mesh`) and the chunks of a stage of many
gprims (`SceneReader.read_stage`), spread over the cores; one piece of
work beside this process's own (`InBackground`: the rig search while the
read is planned, `SearchAside`); and a worker's own share of a stage read
in parts, in its order (`InSequence`, parts.py), which the worker composes
itself and so is forked not by this process but by its `Zygote`.

pxr's Python bindings hold the GIL and the work they do per frame (UsdSkel's
SkinPoints, a crate file's decompression) runs on one core
(docs/PLATFORM.md), so threads do not pay: processes do. A worker is a
fork of the bridge taken when the work starts, so it has the composed stage
and every query already made (a worker that composes is the zygote's, and
opens its stage itself); whenever it is free it claims the next item
no process has claimed (`_Claims`), computes it and hands it to this
process, which yields the items in order. It never writes to the protocol
stream and ends with `os._exit` (nothing of the bridge's runs in it after
its work).

How an item travels: its numpy arrays are copied into one of the worker's
two shared memory slots (`SLOT_BYTES` each, mapped before the fork, or
memfds whose descriptors the zygote passes on to its worker) and
the rest (the item with each array replaced by its place in the slot) is
pickled after them in the slot; the pipe carries only the pickle's size
and place, flushed at once (a pickle that does not fit travels in the
pipe itself). This process copies the arrays out (or lends them,
`borrowed`) and frees the slot. A pickle in the pipe made the worker wait:
a chunk of small meshes pickles to some 60 KB (its paths and labels), and
the pipe holds 64 KB. Pickling the arrays themselves through the pipe
cost about 10 ms per 4 MB item (both processes scheduled in turn on every
page), more than decoding the frame. Arrays that do not fit a slot travel
pickled. A worker holds at most two items (its two slots), so memory
stays a few items per worker.

A worker computes in a thread of its own, and the bridge reads a stage in
another (`in_own_arena`): glibc then serves their allocations from arenas
other than the main one, whose scattered free chunks would have each
allocation copy a page the two processes share.

Determinism: every item is computed by the same code on the same stage,
whichever process computes it, and arrays arrive byte for byte, so the
result does not depend on how many processes there are.
"""
import fcntl
import gc
import itertools
import mmap
import os
import pickle
import select
import signal
import socket
import struct
import threading

import numpy as np

# Processes at most (this one and its workers): the pipe to the tool is one
# stream, so more than a few do not pay.
MAX_PROCESSES = 4
# Bytes of one shared slot: a block of a character's frames (the bridge's
# 16 MiB messages) or an FX cache's frame fits.
SLOT_BYTES = 24 << 20
# Slots a worker may have at most (`InSequence`'s, which hand over many
# small items).
MAX_SLOTS = 32
# Each array's offset in a slot is a multiple of this.
_ALIGN = 64
# A frame's size with this bit: its pickle is in the item's slot, at the
# offset that follows (`_Worker._frame`).
_PICKLE_IN_SLOT = 1 << 63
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
    """Yields `compute(i)` for i in 0 .. count-1, in order, computed by
    this process and up to P - 1 forked workers (P: `processes()`, fewer
    when there are fewer items). Items must pickle; the numpy arrays in
    them (as they are, or inside tuples and lists) arrive as arrays of this
    process. With `borrowed`, a worker's arrays are read-only views of its
    shared slot instead of copies, valid only until the next item is asked
    for (a caller that sends each item on before the next saves a copy).
    An exception `compute` raises is raised here when its item is asked
    for (as a `WorkerFailed` naming it if it does not pickle, in a
    worker); a worker that dies is a `WorkerFailed`.

    Who computes what (`_Claims`): each process claims the lowest item not
    yet claimed, when it is free to compute one, so a process that also
    does other work between items (this one sends each item on) computes
    fewer of them, and none waits for another while items are left. When
    the item this process needs next is being computed by a worker, it
    computes a later one meanwhile, and between items it takes what the
    workers have sent, so their slots are free again (`HELD` items at
    most; when `borrowed`, one computed here and none taken early: those
    are large frames, each sent on before the next is asked for)."""
    p = min(processes(), count)
    if p <= 1:
        for i in range(count):
            yield compute(i)
        return
    claims = _Claims(count)
    workers = {}  # claimer number -> _Worker, while it has items to hand over
    finished = []  # the others, waited for at the end
    # The collector would write to every object the workers inherit (and
    # so copy each page of them into each worker): what exists now is left
    # out of its passes, here and in the workers. Unfrozen at the end only
    # if nothing was frozen before (a nested call, or the imports' objects
    # the zygote froze when the bridge started).
    froze = gc.get_freeze_count() == 0
    gc.freeze()

    # Items computed here early, or received early from a worker: item ->
    # (computed, value or exception); at most HELD (borrowed: one computed
    # here, none received early, since each borrowed item is sent on
    # before the next is asked for).
    got = {}

    def receive(worker):
        """The worker's next frame (its lowest item not received) into `got`;
        a worker that has handed over every item it will claim is done."""
        frame = worker.next(at_end=None)
        if frame is None:
            # It ended: it found no item left to claim after its last one.
            if worker.received < claims.claimed_by(worker.who):
                raise WorkerFailed("a worker of the bridge stopped short (see the lines above)")
        else:
            j, ok, value = frame
            got[j] = (ok, value)
        if frame is None or (not claims.left() and worker.received == claims.claimed_by(worker.who)):
            workers.pop(worker.who).close()
            finished.append(worker)

    def drain():
        # What the workers have sent is taken as soon as this process is
        # between items, freeing their slots: a worker then never waits
        # for this one to finish an item of its own.
        if borrowed:
            return
        for w in list(workers.values()):
            while len(got) < HELD and w.who in workers and w.ready():
                receive(w)

    for who in range(1, p):
        open_pipes = [f for w in workers.values() for f in (w.pipe, w.freed)]
        workers[who] = _Worker(compute, claims.for_worker(who), open_pipes, borrowed)
        workers[who].who = who
    try:
        for i in range(count):
            while i not in got:
                owner = claims.claim(i)
                if owner == _Claims.HERE:
                    got[i] = (True, compute(i))
                    break
                worker = workers[owner]
                if len(got) < (1 if borrowed else HELD) and not worker.ready():
                    # Item i is being computed: a later one is, here, meanwhile.
                    j = claims.claim()
                    if j is not None:
                        try:
                            got[j] = (True, compute(j))
                        except Exception as e:
                            got[j] = (False, e)
                        drain()
                        continue
                receive(worker)
            ok, value = got.pop(i)
            if not ok:
                raise value
            yield value
            drain()
    finally:
        # Every pipe first, then the waits: a worker blocked on a full pipe
        # ends (broken pipe) once its reader is gone.
        for w in workers.values():
            w.close()
        for w in list(workers.values()) + finished:
            w.wait()
        claims.close()
        if froze:
            gc.unfreeze()


# Items `in_order` holds before they are due: computed here while a
# worker computes the one due, or received from a worker early.
HELD = 4


class _Claims:
    """Which process computes each item of `in_order`: the lowest item not
    yet claimed and each item's claimer, in a mapping the bridge and its
    workers share; a claim holds a POSIX record lock on its file, which the
    kernel gives up if its holder dies. This process is claimer HERE."""

    HERE = 0

    def __init__(self, count):
        self.count = count
        self.file = os.memfd_create("usdstereo-claims") if hasattr(os, "memfd_create") else _temporary_fd()
        size = 8 + 4 * count
        os.ftruncate(self.file, size)
        self.memory = mmap.mmap(self.file, size)
        self.next_item = np.frombuffer(self.memory, np.int64, 1, 0)
        self.owners = np.frombuffer(self.memory, np.int32, count, 8)

    def claim(self, i=None, who=HERE):
        """With `i` (the next item this process needs): claims it for `who`
        if it is not claimed yet and returns `who`, else returns its
        claimer. Without: claims the lowest item not claimed for `who`
        and returns it (None when none is left)."""
        fcntl.lockf(self.file, fcntl.LOCK_EX)
        try:
            n = int(self.next_item[0])
            if i is not None and i < n:
                return int(self.owners[i])
            if n >= self.count:
                return None
            self.owners[n], self.next_item[0] = who, n + 1
            return who if i is not None else n
        finally:
            fcntl.lockf(self.file, fcntl.LOCK_UN)

    def left(self):
        return int(self.next_item[0]) < self.count

    def close(self):
        self.next_item = self.owners = None  # the views first: a mapping with views cannot close
        self.memory.close()
        os.close(self.file)

    def claimed_by(self, who):
        """How many items `who` has claimed."""
        return int(np.count_nonzero(self.owners[:int(self.next_item[0])] == who))

    def for_worker(self, who):
        """The items worker `who` claims, one each time it is free."""
        while True:
            i = self.claim(who=who)
            if i is None:
                return
            yield i


def _temporary_fd():
    import tempfile
    f = tempfile.TemporaryFile()
    fd = os.dup(f.fileno())
    f.close()
    return fd


class InBackground:
    """`compute()` in a forked worker, started now, while this process goes
    on (`result` waits for it, raising what it raised); with one process
    (`processes()`), computed here when `result` asks. The result must
    pickle. The worker is this process's fork (`InSequence(...,
    fresh=False)`), so it has everything this process has composed.
    `close` ends it (waited for), whether or not its result was asked
    for."""

    def __init__(self, compute):
        self.compute = compute
        self.sequence = InSequence(lambda _: compute(), 1, fresh=False) if processes() > 1 else None

    def result(self):
        if self.sequence is None:
            return self.compute()
        try:
            return self.sequence.next()
        finally:
            self.close()

    def close(self):
        if self.sequence is not None:
            self.sequence.close()
            self.sequence = None
        self.compute = None


class InSequence:
    """`compute(0)`, `compute(1)`, ... `compute(count - 1)` in a worker
    started now, each handed over in turn by `next()` (raising what it
    raised); the worker computes at most `slots` ahead of what was taken
    (one item a slot; a slot's pages are resident once written, so many
    slots suit small items). `close` ends it, whether or not every item
    was taken.

    `fresh` (a read in parts, parts.py, whose worker composes and reads
    its own share of the stage): forked by the `Zygote`, not by this
    process, so `compute` must pickle, and the worker has nothing of this
    process's but what the zygote had (the bridge as it started); only
    when `Zygote.running()`. Otherwise forked here, with everything this
    process has; while it runs, what exists now is left out of the
    collector's passes, as in `in_order`."""

    def __init__(self, compute, count, slots=2, fresh=True):
        self.froze = False
        zygote = Zygote.running() if fresh else None
        if fresh and zygote is None:
            # Never forked from here instead: see `Zygote`.
            raise WorkerFailed("the bridge has no zygote to fork a worker that composes")
        if not fresh:
            # As in `in_order`.
            self.froze = gc.get_freeze_count() == 0
            gc.freeze()
        self.worker = _Worker(compute, range(count), [], False, zygote=zygote, slots=min(slots, MAX_SLOTS))

    def next(self):
        _, ok, value = self.worker.next()
        if not ok:
            raise value
        return value

    def close(self):
        if self.worker is not None:
            self.worker.close()
            self.worker.wait()  # nothing for the zygote's: it reaps its own
            self.worker = None
            if self.froze:
                gc.unfreeze()


class Zygote:
    """A process forked when the bridge starts, before pxr has composed
    anything, that forks the workers of a read in parts (`InSequence`).

    Why: a worker forked after this process composed in parallel can hang
    in its own first composition, on a lock of TBB's (the library under
    pxr's parallel work) that one of this process's threads held at the
    fork (docs/PLATFORM.md, "A forked child must not compose"). The
    zygote's TBB has never run, so neither has its children's: they
    compose as a process just started does, and share with the zygote (and
    the bridge) the pages of the imports, so that each costs only what it
    composes and reads.

    How: a Unix socket of sequenced packets; each packet asks for one
    worker, with its descriptors (`_Worker`: the pipe it writes, the pipe
    that frees its slots, its slots, memfds) and the size of its work's
    pickle, which is in its first slot. The zygote forks, the child
    unpickles its work and serves it, and the zygote, which reaps its
    children as they end (SIGCHLD ignored), waits for the next packet. It
    ends when the bridge's end of the socket closes (the bridge ended), and
    never imports, opens or composes anything itself."""

    _running = None

    def __init__(self, sock, pid):
        self.sock, self.pid = sock, pid

    @classmethod
    def start(cls, keep_out=()):
        """Forks the zygote (once; not where `processes()` is 1, or where the
        platform has no memfd or descriptor passing). `keep_out`: streams
        of this process the zygote must not hold open (the protocol's: the
        tool sees the bridge end when they close). Must run before this
        process composes anything, in parallel or not."""
        if cls._running is not None or not (hasattr(os, "memfd_create") and hasattr(socket, "send_fds")):
            return
        try:
            if processes() <= 1:
                return
        except SettingError:
            pass  # said where a request asks for processes
        # The imports' objects are left out of the collector's passes from
        # now on, here, in the zygote and in its workers: a pass writes to
        # every object it looks at, and each page it writes then stops
        # being shared.
        gc.freeze()
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        pid = os.fork()
        if pid == 0:
            ours.close()
            for stream in keep_out:
                try:
                    os.close(stream.fileno())
                except OSError:
                    pass
            _zygote_serve(theirs)  # never returns
        theirs.close()
        cls._running = cls(ours, pid)
        # Nothing else this process forks holds the zygote's socket: the
        # zygote must see it close when the bridge ends.
        os.register_at_fork(after_in_child=cls._forget)

    @classmethod
    def _forget(cls):
        if cls._running is not None:
            cls._running.sock.close()
            cls._running = None

    @classmethod
    def running(cls):
        """The zygote, or None when there is none (never started, or it
        ended: a read is then composed whole)."""
        zygote = cls._running
        if zygote is not None:
            try:
                ended = os.waitpid(zygote.pid, os.WNOHANG)[0] == zygote.pid
            except ChildProcessError:
                ended = True
            if ended:
                zygote.sock.close()
                cls._running = None
        return cls._running

    def spawn(self, work_size, count, fds):
        """Asks for a worker: its work's pickle (`work_size` bytes at the
        start of its first slot), its `count` items and its descriptors;
        the worker's pid (the zygote's child, not this process's)."""
        try:
            socket.send_fds(self.sock, [struct.pack("<QQ", work_size, count)], fds)
            answer = self.sock.recv(8)
        except OSError as e:
            raise WorkerFailed(f"the bridge's zygote is gone ({e})") from None
        if len(answer) != 8:
            raise WorkerFailed("the bridge's zygote is gone")
        return struct.unpack("<q", answer)[0]


def _zygote_serve(sock):
    """The zygote's loop (`Zygote`); ends the process."""
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the bridge decides; its end ends this
    try:
        while True:
            message, fds, _, _ = socket.recv_fds(sock, 64, 2 + MAX_SLOTS)
            if not message:
                break
            work_size, count = struct.unpack("<QQ", message)
            pid = os.fork()
            if pid == 0:
                sock.close()
                signal.signal(signal.SIGCHLD, signal.SIG_DFL)
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                os._exit(_fresh_worker(work_size, count, fds))
            for fd in fds:
                os.close(fd)
            sock.send(struct.pack("<q", pid))
    except BaseException:  # noqa: B036 - the zygote never returns into the bridge
        pass
    os._exit(0)


def _fresh_worker(work_size, count, fds):
    """A worker the zygote forked: maps its slots, unpickles its work from
    the first and serves it (`_serve`); its exit code."""
    global _IN_WORKER
    _IN_WORKER = True
    write_end, freed_read, *slot_fds = fds
    slots = [mmap.mmap(fd, SLOT_BYTES) for fd in slot_fds]
    for fd in slot_fds:
        os.close(fd)
    try:
        compute = pickle.loads(slots[0][:work_size])
    except BaseException:  # noqa: B036 - reported, and the bridge sees the worker end
        import traceback
        traceback.print_exc()
        return 1
    return in_own_arena(lambda: _serve(slots, compute, range(count), write_end, freed_read))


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


def _send_raised(i, error, out):
    """Sends `error`, raised computing item `i`, to the bridge: itself if it
    pickles, else a WorkerFailed naming it (its traceback on stderr)."""
    try:
        data = pickle.dumps((i, _Raised(error)), protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(data)  # an exception with its own arguments may not come back
    except Exception:
        import traceback
        traceback.print_exception(error)
        data = pickle.dumps((i, _Raised(WorkerFailed(f"{type(error).__name__}: {error}"))), protocol=pickle.HIGHEST_PROTOCOL)
    _send_frame(data, out)


def _send_frame(data, out):
    """One frame to the bridge (`_Worker`), flushed at once: the bridge is
    waiting for its last bytes."""
    out.write(struct.pack("<Q", len(data)))
    out.write(data)
    out.flush()


class _InSlot:
    """An array's place in a slot (what is pickled instead of it)."""

    def __init__(self, offset, dtype, shape):
        self.offset, self.dtype, self.shape = offset, dtype, shape


def _pack(value, slot):
    """`value` with its arrays copied into `slot` from its start (those that
    fit) and replaced by `_InSlot`s, and the bytes of the slot used."""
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
    packed = walk(value)
    return packed, used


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


def _serve(slots, compute, items, write_end, freed_read):
    """A worker's loop (`_Worker`): waits for a free slot of `slots`, takes
    its next item, computes it into the slot and sends it; its exit code."""
    code = 0
    items = iter(items)
    try:
        with os.fdopen(write_end, "wb", buffering=1 << 16) as out:
            for n in itertools.count():
                if not os.read(freed_read, 1):
                    raise BrokenPipeError
                i = next(items, None)
                if i is None:
                    break
                slot = slots[n % len(slots)]
                try:
                    item = compute(i)
                except Exception as e:
                    # Raised again where the bridge asks for the item,
                    # so the user reads what one process would report.
                    _send_raised(i, e, out)
                    code = 1
                    break
                packed, used = _pack(item, slot)
                data = pickle.dumps((i, packed), protocol=pickle.HIGHEST_PROTOCOL)
                if used + len(data) <= len(slot):
                    # The pickle too goes in the slot, after the arrays:
                    # a chunk of small meshes pickles to some 60 KB (its
                    # paths and labels), and through the pipe the
                    # worker would wait for the bridge to read each.
                    slot[used:used + len(data)] = data
                    out.write(struct.pack("<QQ", len(data) | _PICKLE_IN_SLOT, used))
                    out.flush()
                else:
                    _send_frame(data, out)
    except BrokenPipeError:
        code = 1  # the bridge stopped reading (it failed or ended early)
    except BaseException:  # noqa: B036 - a worker never returns into the bridge
        import traceback
        traceback.print_exc()
        code = 1
    return code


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
    """One worker: computes the items `items` yields (claimed as it is free
    to compute each, `_Claims.for_worker`), in that order, each into the
    next of its slots (two, or `slots`), and sends each as a frame of
    (item number, the item packed): its pickle's size (8 bytes,
    little-endian) and then the pickle, or, with `_PICKLE_IN_SLOT` in the
    size, the pickle's offset in the slot (8 bytes) (`_serve`). Forked
    here, or, given the `zygote`, by it (`compute` then pickles, and
    travels in the first slot)."""

    def __init__(self, compute, items, earlier_pipes, borrowed, zygote=None, slots=2):
        # Two slots (or `slots`): the worker fills one while this process
        # empties another. A token on `freed` gives a slot back, in turn.
        read_end, write_end = os.pipe()
        freed_read, freed_write = os.pipe()
        os.write(freed_write, b"\x01" * slots)
        self.pid = self.zygote_child = None
        if zygote is not None:
            # The slots are memfds: the zygote's worker maps them from the
            # descriptors it is sent.
            slot_fds = []
            try:
                for _ in range(slots):
                    slot_fds.append(os.memfd_create("usdstereo-slot"))
                    os.ftruncate(slot_fds[-1], SLOT_BYTES)
                self.slots = [mmap.mmap(fd, SLOT_BYTES) for fd in slot_fds]
                work = pickle.dumps(compute, protocol=pickle.HIGHEST_PROTOCOL)
                if len(work) > SLOT_BYTES:
                    raise WorkerFailed(f"a worker's work pickles to {len(work)} bytes, more than a slot")
                self.slots[0][:len(work)] = work
                self.zygote_child = zygote.spawn(len(work), len(items), [write_end, freed_read] + slot_fds)
            except BaseException:
                os.close(read_end)
                os.close(freed_write)
                raise
            finally:
                for fd in slot_fds + [write_end, freed_read]:
                    os.close(fd)
        else:
            self.slots = [mmap.mmap(-1, SLOT_BYTES) for _ in range(slots)]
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
                os._exit(in_own_arena(lambda: _serve(self.slots, compute, items, write_end, freed_read)))
            os.close(write_end)
            os.close(freed_read)
        self.pipe = os.fdopen(read_end, "rb", buffering=0)
        self.freed = os.fdopen(freed_write, "wb", buffering=0)
        self.received = 0
        # Borrowed: the slot of the item last handed out, freed when the
        # next one is asked for.
        self.borrowed, self.lent = borrowed, False

    def ready(self):
        """Whether the next item has begun to arrive (`next` would not wait
        for the worker to compute it)."""
        return bool(select.select([self.pipe], [], [], 0)[0])

    def next(self, at_end=WorkerFailed):
        """(item number, computed, its value or the exception it raised)
        of the next frame, waited for. When the worker has ended instead:
        raises `at_end` (a worker that stopped short), or returns it if it
        is not an exception class."""
        if self.lent:
            self._free()
        frame = self._frame()
        if frame is None:
            if isinstance(at_end, type) and issubclass(at_end, BaseException):
                raise at_end("a worker of the bridge stopped short (see the lines above)")
            return at_end
        i, packed = pickle.loads(frame)
        if isinstance(frame, memoryview):
            frame.release()  # a view of the slot (the mapping closes only without one)
        if isinstance(packed, _Raised):
            self.received += 1  # its last frame: it used no slot
            return i, False, packed.error
        slot = self.slots[self.received % len(self.slots)]
        self.received += 1
        item = _unpack(packed, slot, self.borrowed)
        if self.borrowed:
            self.lent = True
        else:
            self._free()
        return i, True, item

    def _frame(self):
        """The next frame's pickle (in the pipe, or in the slot of the next
        item); None when the worker ended before it."""
        head = self._exactly(8, may_end=True)
        if head is None:
            return None
        size = struct.unpack("<Q", head)[0]
        if size & _PICKLE_IN_SLOT:
            size &= ~_PICKLE_IN_SLOT
            offset = struct.unpack("<Q", self._exactly(8))[0]
            return memoryview(self.slots[self.received % len(self.slots)])[offset:offset + size]
        return self._exactly(size)

    def _exactly(self, n, may_end=False):
        data = bytearray(n)
        view, got = memoryview(data), 0
        while got < n:
            k = self.pipe.readinto(view[got:])
            if not k:
                if may_end and got == 0:
                    return None
                raise WorkerFailed("a worker of the bridge stopped short (see the lines above)")
            got += k
        return data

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
        # borrowed item may outlive the workers). The zygote reaps its own.
        if self.pid is None:
            return
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:
            pass
