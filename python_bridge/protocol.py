"""Framing of the usdstereo bridge protocol, version 1 (see PROTOCOL.md).

One message is a JSON header plus binary blobs; numpy arrays become blobs
without a copy through JSON numbers. A large blob may travel through shared
memory instead of the pipe (`SharedBlobs`).
"""
import json
import mmap
import os
import select
import struct
import sys

import numpy as np

MAGIC = b"USTB"
VERSION = 1
MAX_HEADER_BYTES = 64 << 20
MAX_BLOBS = 1_000_000

_DTYPES = {"f32": "<f4", "f64": "<f8", "i32": "<i4", "u32": "<u4", "u8": "u1"}


class ProtocolError(Exception):
    pass


def claim_stdio():
    """Moves the protocol to private file descriptors; returns the binary
    (requests, replies) streams.

    Must run before pxr (or anything with C code that may print) is
    imported: rebinding `sys.stdout` only redirects Python's writes, while a
    C or C++ library writing to file descriptor 1 would corrupt the stream.
    So the pipe to the tool is duplicated to a new descriptor, fd 1 becomes
    a copy of stderr (whatever is printed there is a diagnostic) and fd 0
    reads /dev/null. The new descriptors are not inherited by subprocesses.
    """
    requests = os.fdopen(os.dup(0), "rb", buffering=1 << 16)
    replies = os.fdopen(os.dup(1), "wb", buffering=1 << 20)
    sys.stdout.flush()
    os.dup2(2, 1)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    sys.stdout = sys.stderr
    return requests, replies


def _pad(n):
    return (8 - n % 8) % 8


# Set in a blob's length when its bytes are in a shared slot (`SharedBlobs`):
# the slot's index follows as a u64 and nothing else of it is in the frame.
SHARED_BIT = 1 << 63
# Disables SharedBlobs when "0" (every blob through the pipe, as on a
# platform without memfd_create).
SHARED_BLOBS_VARIABLE = "USDSTEREO_SHARED_BLOBS"


class SharedBlobs:
    """Slots of shared memory (a memfd) through which the bridge sends large
    blobs: an FX cache's frames are about 1.7 GB over 480 frames, and a
    pipe costs both sides a system call per 64 KiB and a copy in the
    kernel (about 1.4 CPU s for those frames against 0.7 s through a slot,
    measured on the 2-core machine).

    Offered in `hello` (`offer`), used once the tool has opened it and said
    so (`shared_blobs` request: `accept`). A blob of MIN_BYTES to
    SLOT_BYTES is copied into a free slot and the frame carries the slot's
    index; the tool copies it out as it reads the frame and gives the slot
    back by writing its index (one byte) to the `freed` pipe. Before
    waiting for a slot the reply stream is flushed, so every slot in use
    belongs to a frame the tool can read: no wait can deadlock. The slots
    are mapped here, so their pages count in the bridge's memory."""

    SLOTS = 4
    SLOT_BYTES = 4 << 20  # an FX frame's points or indices; larger blobs use the pipe
    MIN_BYTES = 256 << 10  # below this a pipe's cost is small

    @classmethod
    def offer(cls):
        """A new set of slots, or None where memfd_create is missing or the
        variable says not to."""
        if not hasattr(os, "memfd_create") or os.environ.get(SHARED_BLOBS_VARIABLE) == "0":
            return None
        try:
            fd = os.memfd_create("usdstereo-blobs", os.MFD_CLOEXEC)
            os.ftruncate(fd, cls.SLOTS * cls.SLOT_BYTES)
            memory = mmap.mmap(fd, cls.SLOTS * cls.SLOT_BYTES)
            freed_read, freed_write = os.pipe()
        except OSError:
            return None
        return cls(fd, memory, freed_read, freed_write)

    def __init__(self, fd, memory, freed_read, freed_write):
        self.fd, self.memory, self.freed_read, self.freed_write = fd, memory, freed_read, freed_write
        self.free = list(range(self.SLOTS))
        self.accepted = False
        self.sent = 0  # blobs sent through the slots (`stats` of a read)

    def hello(self):
        """The `shared_blobs` field of `hello`: where the tool opens them."""
        pid = os.getpid()
        return {"memory": f"/proc/{pid}/fd/{self.fd}", "freed": f"/proc/{pid}/fd/{self.freed_write}",
                "slots": self.SLOTS, "slot_bytes": self.SLOT_BYTES}

    def accept(self):
        """The tool has opened the memory and the write end of `freed`: blobs
        may go through the slots. This process's write end is closed, so a
        tool that dies ends a wait for a slot (the read sees the end)."""
        if not self.accepted:
            self.accepted = True
            os.close(self.freed_write)

    def place(self, raw, stream):
        """Copies `raw` (a byte memoryview) into a free slot and returns its
        index, or None when it is to go through the pipe."""
        if not self.accepted or not self.MIN_BYTES <= raw.nbytes <= self.SLOT_BYTES:
            return None
        # The slots the tool has given back are taken back first, and the
        # lowest free one used: a tool that keeps up then has the bridge
        # write into the first slots only, and the pages of the others are
        # never touched (they would count in the bridge's memory).
        self._take_back(wait=False)
        if not self.free:
            stream.flush()  # the frames naming the slots in use reach the tool first
            self._take_back(wait=True)
        slot = min(self.free)
        self.free.remove(slot)
        self.sent += 1
        np.frombuffer(self.memory, np.uint8, raw.nbytes, slot * self.SLOT_BYTES)[...] = np.frombuffer(raw, np.uint8)
        return slot

    def _take_back(self, wait):
        """Adds the slots the tool has given back to `free`; with `wait`,
        waits until there is one."""
        while True:
            if not wait and not select.select([self.freed_read], [], [], 0)[0]:
                return
            freed = os.read(self.freed_read, self.SLOTS)
            if not freed:
                raise BrokenPipeError("the tool closed the freed-slot pipe")
            if any(k >= self.SLOTS or k in self.free for k in freed):
                raise ProtocolError(f"the tool gave back slots {list(freed)} it does not hold")
            self.free.extend(freed)
            if self.free:
                wait = False


# The bridge's SharedBlobs, set by `share_blobs` (its replies only; requests
# and a worker's pipes never use them).
_shared = None


def share_blobs(shared):
    global _shared
    _shared = shared


def shared_blobs_sent():
    """How many blobs went through the shared slots so far."""
    return _shared.sent if _shared is not None else 0


class Writer:
    """Builds one message: `ref = w.blob(array, "f32")` puts an array in a
    blob and returns the header reference to it."""

    def __init__(self):
        self.blobs = []
        # (id of the array, dtype) -> (the array, its reference): an array
        # referred to more than once (the transform the meshes of an
        # animated asset share) is one blob, which each reference names.
        # The array is held so that its id is not reused before the send.
        self.sent_as = {}

    def blob(self, array, dtype):
        known = self.sent_as.get((id(array), dtype))
        if known is not None:
            return dict(known[1])
        a = np.ascontiguousarray(array, dtype=_DTYPES[dtype])
        self.blobs.append(a)
        ref = {"blob": len(self.blobs) - 1, "dtype": dtype, "shape": list(a.shape)}
        self.sent_as[(id(array), dtype)] = (array, ref)
        return dict(ref)

    def send(self, stream, header):
        data = json.dumps(header, separators=(",", ":"), allow_nan=False).encode("utf-8")
        head = MAGIC + struct.pack("<III", VERSION, len(data), len(self.blobs)) + data
        stream.write(head + b"\0" * _pad(len(head)))
        for a in self.blobs:
            # The array's own buffer, not a copy (skinned points are large).
            raw = memoryview(a.reshape(-1).view(np.uint8))
            slot = _shared.place(raw, stream) if _shared is not None else None
            if slot is not None:
                stream.write(struct.pack("<QQ", raw.nbytes | SHARED_BIT, slot))
                continue
            stream.write(struct.pack("<Q", raw.nbytes))
            stream.write(raw)
            stream.write(b"\0" * _pad(raw.nbytes))
        stream.flush()
        self.blobs, self.sent_as = [], {}


def send(stream, header):
    Writer().send(stream, header)


def _read_exact(stream, n):
    out = bytearray()
    while len(out) < n:
        chunk = stream.read(min(n - len(out), 1 << 24))
        if not chunk:
            raise ProtocolError("truncated frame")
        out += chunk
    return bytes(out)


def receive(stream):
    """Reads one message; returns (header, blobs) or None at end of stream."""
    magic = stream.read(4)
    if not magic:
        return None
    if len(magic) < 4 or magic != MAGIC:
        raise ProtocolError("bad magic")
    version, header_len, blob_count = struct.unpack("<III", _read_exact(stream, 12))
    if version != VERSION:
        raise ProtocolError(f"protocol {version}, the bridge speaks {VERSION}")
    if header_len > MAX_HEADER_BYTES or blob_count > MAX_BLOBS:
        raise ProtocolError("frame too large")
    header = json.loads(_read_exact(stream, header_len).decode("utf-8"))
    _read_exact(stream, _pad(16 + header_len))
    blobs = []
    for _ in range(blob_count):
        (n,) = struct.unpack("<Q", _read_exact(stream, 8))
        blobs.append(_read_exact(stream, n))
        _read_exact(stream, _pad(n))
    return header, blobs


def array(ref, blobs, copy=True):
    """The numpy array a blob reference points at: a copy (writable,
    aligned), or with `copy` False a read-only view of the blob, for a
    reader that copies it anyway."""
    dtype = _DTYPES[ref["dtype"]]
    a = np.frombuffer(blobs[ref["blob"]], dtype=dtype)
    return (a.copy() if copy else a).reshape(ref["shape"])
