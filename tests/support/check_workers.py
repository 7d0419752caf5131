#!/usr/bin/env python3
"""Checks `python_bridge/workers.in_order` against computing the items in
this process: every item, in order, byte for byte, copied and borrowed,
with arrays that fit a shared slot, one that does not (it travels
pickled), nested tuples and lists, and items without arrays; which
process computed each; the first error in item order raised at its item
whichever process met it; a worker that dies reported as one.

    check_workers.py

Prints {"processes": P, "items": N, "equal": bool, "borrowed_equal": bool,
"borrowed_views": K, "copied_views": K, "too_big_borrowed": bool,
"by_workers": K, "borrowed_by_workers": K, "first_error": [...],
"worker_death": str}: borrowed_views counts the worker items handed out
as views of a slot (`workers.is_borrowed`), copied_views those among the
copies (none); by_workers the items a worker computed; first_error, per
run, the items yielded before the error and its message; worker_death
the exception a worker's death gave."""
import json
import os
import sys
import time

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


def timed(i):
    """`item(i)` and the computing process, a while later: every process
    then gets items to claim."""
    time.sleep(0.02)
    return item(i), os.getpid()


def failing(i):
    """Fails on items 4 and 7, 7 at once and 4 late: the error raised
    must be item 4's, after items 0 to 3."""
    time.sleep(0.05 if i == 4 else 0.005)
    if i in (4, 7):
        raise ValueError(f"item {i} failed")
    return i


def dying(i):
    """A worker dies on the first item it claims (it claims one as soon as
    it starts: each takes this process 25 ms, 300 ms in all)."""
    if os.getpid() != MAIN:
        os._exit(3)
    time.sleep(0.025)
    return i


MAIN = os.getpid()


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
    copied = list(workers.in_order(timed, COUNT))
    equal = all(same(a, b) for (a, _), b in zip(copied, expected)) and len(copied) == COUNT
    borrowed_equal, borrowed_views, too_big_borrowed, borrowed_by_workers = True, 0, False, 0
    n = 0
    # Borrowed items are compared as they come (valid until the next).
    for i, (got, pid) in enumerate(workers.in_order(timed, COUNT, borrowed=True)):
        n += 1
        borrowed_equal &= same(got, expected[i])
        views = [a for a in arrays(got) if workers.is_borrowed(a)]
        borrowed_views += len(views) > 0
        borrowed_by_workers += pid != MAIN
        too_big_borrowed |= i == BIG and bool(views)
    first_error = []
    for _ in range(3):
        yielded = []
        try:
            for v in workers.in_order(failing, 12):
                yielded.append(v)
            first_error.append([yielded, None])
        except ValueError as e:
            first_error.append([yielded, str(e)])
    try:
        list(workers.in_order(dying, 12))
        worker_death = "none"
    except workers.WorkerFailed as e:
        worker_death = f"WorkerFailed: {e}"
    print(json.dumps({
        "processes": workers.processes(),
        "items": n,
        "equal": equal,
        "borrowed_equal": borrowed_equal and n == COUNT,
        "borrowed_views": borrowed_views,
        "copied_views": sum(any(workers.is_borrowed(a) for a in arrays(v)) for v, _ in copied),
        "too_big_borrowed": too_big_borrowed,
        "by_workers": sum(pid != MAIN for _, pid in copied),
        "borrowed_by_workers": borrowed_by_workers,
        "first_error": first_error,
        "worker_death": worker_death,
    }))


if __name__ == "__main__":
    main()
