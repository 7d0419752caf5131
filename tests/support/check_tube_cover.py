#!/usr/bin/env python3
"""Checks that the bridge's curve polytopes hold the round tube they stand
for, where consecutive pieces of a curve share one cap
(`python_bridge/drawn.py`: `basis_curve_tubes`, `curve_caps`, `capsules`).

Random curves of every type, basis and wrap USD names, with constant,
tapering (vertex) and varying widths, are sampled by the reference's own
balls (`reference_drawn.curve_samples`: every ball lies inside the drawn
tube); points on and inside those balls must each lie in one of the
bridge's closed convex polytopes, at every rung of the ladder (`outside`
from 0, the finest, to one that picks the coarsest). Prints JSON: the
points tested, how many fell outside, and the triangles with the shared
caps against those with every cap kept.

    check_tube_cover.py [--seed N] [--curves N] [--points N]
"""
import argparse
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "..", "python_bridge"))
import drawn  # noqa: E402
import reference_drawn  # noqa: E402

# A point counts as inside a face's half-space this far beyond it (the
# polytopes are in float64 near unit scale).
SLACK = 1e-9


def components(tris, n_points):
    """The label of each triangle's polytope (its smallest vertex index,
    spread over shared vertices until nothing changes)."""
    label = np.arange(n_points)
    while True:
        low = label[tris].min(axis=1)
        new = label.copy()
        np.minimum.at(new, tris.reshape(-1), np.repeat(low, 3))
        if np.array_equal(new, label):
            return label[tris[:, 0]]
        label = new


def outside_count(points, tris, queries):
    """How many of `queries` lie in none of the closed convex polytopes
    whose triangles (outward, counter-clockwise) are `tris`."""
    owner = components(tris, len(points))
    order = np.argsort(owner, kind="stable")
    tris = tris[order]
    p0, p1, p2 = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    n = np.cross(p1 - p0, p2 - p0)
    length = np.linalg.norm(n, axis=1)
    n = n / np.where(length > 0, length, 1.0)[:, None]
    off = np.where(length > 0, np.einsum("ij,ij->i", n, p0), np.inf)  # a degenerate face bounds nothing
    _, first = np.unique(owner[order], return_index=True)
    corners = np.stack([p0, p1, p2], axis=1)
    lo = np.minimum.reduceat(corners.min(axis=1), first) - SLACK
    hi = np.maximum.reduceat(corners.max(axis=1), first) + SLACK
    # Queries sorted by x: each polytope looks only at those in its x range.
    by_x = np.argsort(queries[:, 0])
    q = queries[by_x]
    inside = np.zeros(len(q), bool)
    bounds = np.append(first, len(tris))
    for c in range(len(first)):
        i, j = np.searchsorted(q[:, 0], [lo[c, 0], hi[c, 0]])
        near = i + np.flatnonzero(np.all((q[i:j, 1:] >= lo[c, 1:]) & (q[i:j, 1:] <= hi[c, 1:]), axis=1))
        near = near[~inside[near]]
        if len(near):
            f = slice(bounds[c], bounds[c + 1])
            inside[near] |= np.all(q[near] @ n[f].T <= off[f] + SLACK, axis=1)
    return int(np.sum(~inside))


def random_curves(rng, kind, basis, wrap, interp, n_curves):
    """(points, counts, widths) of `n_curves` wandering curves."""
    counts, pts = [], []
    for _ in range(n_curves):
        if kind == "linear":
            n = int(rng.integers(3, 7))
        elif basis == "bezier":
            n = 3 * int(rng.integers(1, 4)) + (0 if wrap == "periodic" else 1)
        else:
            n = int(rng.integers(4, 8))
        steps = rng.normal(size=(n, 3)) * rng.choice([0.02, 0.3, 1.0])
        pts.append(np.cumsum(steps, axis=0))
        counts.append(n)
    points = np.concatenate(pts)
    if interp == "constant":
        widths = np.array([rng.uniform(0.01, 0.4)])
    elif interp == "vertex":
        widths = rng.uniform(0.005, 0.5, size=len(points))
    else:  # varying: one a segment end
        n_varying = sum(len(drawn._segments(kind, basis, wrap, n)) + (0 if wrap == "periodic" else 1) for n in counts)
        widths = rng.uniform(0.005, 0.5, size=n_varying)
    return points, counts, widths


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--curves", type=int, default=3)
    ap.add_argument("--points", type=int, default=20000, help="points tested on each set of curves")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    tested = outside = shared = every = cases = 0
    for kind, basis in (("linear", "bezier"), ("cubic", "bezier"), ("cubic", "bspline"), ("cubic", "catmullRom")):
        for wrap in ("nonperiodic", "periodic", "pinned"):
            if kind == "linear" and wrap == "pinned" or basis == "bezier" and kind == "cubic" and wrap == "pinned":
                continue
            for interp in ("constant", "vertex", "varying"):
                points, counts, widths = random_curves(rng, kind, basis, wrap, interp, args.curves)
                tubes = drawn.basis_curve_tubes(points, counts, kind, basis, wrap, widths, interp)
                balls = reference_drawn.curve_samples(points, counts, kind, basis, wrap, widths, interp)
                if tubes is None or balls is None:
                    continue
                a, b, radius, caps = tubes
                centres, radii, _ = balls
                # Points on the balls' surfaces (the tube's boundary where a
                # ball touches it) and some inside, about the same number on
                # every curve.
                pick = rng.integers(0, len(centres), size=args.points)
                d = rng.normal(size=(args.points, 3))
                d /= np.linalg.norm(d, axis=1)[:, None]
                depth = np.where(rng.random(len(d)) < 0.75, 1.0 - 1e-9, rng.random(len(d)))
                queries = centres[pick] + d * (radii[pick] * depth)[:, None]
                # Every rung: 0 gives the finest, a reach of 0.5 r the coarsest.
                for reach in (0.0, 0.02, 0.1, 0.5):
                    pts, tris = drawn.capsules(a, b, radius, reach * float(radius.min()), caps)
                    _, full = drawn.capsules(a, b, radius, reach * float(radius.min()))
                    outside += outside_count(pts, tris, queries)
                    tested += len(queries)
                    shared += len(tris)
                    every += len(full)
                    cases += 1
    json.dump({"cases": cases, "points": tested, "outside": outside,
               "triangles_shared_caps": shared, "triangles_every_cap": every}, sys.stdout)


if __name__ == "__main__":
    main()
