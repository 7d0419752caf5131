"""Framing of the usdstereo bridge protocol, version 1 (see PROTOCOL.md).

One message is a JSON header plus binary blobs; numpy arrays become blobs
without a copy through JSON numbers.
"""
import json
import os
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


class Writer:
    """Builds one message: `ref = w.blob(array, "f32")` puts an array in a
    blob and returns the header reference to it."""

    def __init__(self):
        self.blobs = []

    def blob(self, array, dtype):
        a = np.ascontiguousarray(array, dtype=_DTYPES[dtype])
        self.blobs.append(a)
        return {"blob": len(self.blobs) - 1, "dtype": dtype, "shape": list(a.shape)}

    def send(self, stream, header):
        data = json.dumps(header, separators=(",", ":"), allow_nan=False).encode("utf-8")
        head = MAGIC + struct.pack("<III", VERSION, len(data), len(self.blobs)) + data
        stream.write(head + b"\0" * _pad(len(head)))
        for a in self.blobs:
            # The array's own buffer, not a copy (skinned points are large).
            raw = memoryview(a.reshape(-1).view(np.uint8))
            stream.write(struct.pack("<Q", raw.nbytes))
            stream.write(raw)
            stream.write(b"\0" * _pad(raw.nbytes))
        stream.flush()
        self.blobs = []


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


def array(ref, blobs):
    """The numpy array a blob reference points at (writable, aligned)."""
    dtype = _DTYPES[ref["dtype"]]
    a = np.frombuffer(blobs[ref["blob"]], dtype=dtype).copy()
    return a.reshape(ref["shape"])
