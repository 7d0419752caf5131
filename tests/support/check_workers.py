#!/usr/bin/env python3
"""Checks `python_bridge/workers.in_order` against computing the items in
this process: every item, in order, byte for byte, copied and borrowed,
with arrays that fit a shared slot, one that does not (it travels
pickled), nested tuples and lists, and items without arrays.

    check_workers.py

Prints {"processes": P, "items": N, "equal": bool, "borrowed_equal": bool,
"borrowed_views": K, "copied_views": K, "too_big_borrowed": bool}:
borrowed_views counts the worker items handed out as views of a slot
(`workers.is_borrowed`), copied_views those among the copies (none)."""
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python_bridge"))

import workers  # noqa: E402

COUNT = 9
BIG = 3  # a worker's item (on 2+ cores) whose array is bigger than a slot


def item(i):
    rng = np.random.default_rng(i)
    if i == BIG:
        return (np.frombuffer(rng.bytes(workers.SLOT_BYTES + 8), dtype=np.uint8), i)
    if i == 6:
        return None
    points = rng.random((1000 + 37 * i, 3), dtype=np.float32)
    counts = np.full(i + 1, 3, dtype=np.int32)
    return (points, [counts, np.arange(3 * (i + 1), dtype=np.int64)], "label %d" % i)


def same(a, b):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b


def arrays(v):
    if isinstance(v, np.ndarray):
        return [v]
    if isinstance(v, (tuple, list)):
        return [a for x in v for a in arrays(x)]
    return []


def main():
    expected = [item(i) for i in range(COUNT)]
    copied = list(workers.in_order(item, COUNT))
    equal = all(same(a, b) for a, b in zip(copied, expected)) and len(copied) == COUNT
    borrowed_equal, borrowed_views, too_big_borrowed = True, 0, False
    n = 0
    # Borrowed items are compared as they come (valid until the next).
    for i, got in enumerate(workers.in_order(item, COUNT, borrowed=True)):
        n += 1
        borrowed_equal &= same(got, expected[i])
        views = [a for a in arrays(got) if workers.is_borrowed(a)]
        borrowed_views += len(views) > 0
        too_big_borrowed |= i == BIG and bool(views)
    print(json.dumps({
        "processes": workers.processes(),
        "items": n,
        "equal": equal,
        "borrowed_equal": borrowed_equal and n == COUNT,
        "borrowed_views": borrowed_views,
        "copied_views": sum(any(workers.is_borrowed(a) for a in arrays(v)) for v in copied),
        "too_big_borrowed": too_big_borrowed,
    }))


if __name__ == "__main__":
    main()
