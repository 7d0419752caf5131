"""The exact reference's own model of curves, points and skinning (issue 13),
written from the USD documentation, not from the bridge.

* Skinning: pxr's `UsdSkel.BakeSkinning` (UsdSkel's reference
  implementation) bakes every skinned prim of the stage in memory before the
  reference reads it; the baked stage is then read like any other. It bakes
  the animation's own sample times (docs/PLATFORM.md §UsdSkel), so a test stage samples its
  animation on every frame.
* BasisCurves: the curve is evaluated with the cubic basis matrices of the
  USD documentation in power form (P(t) = [t^3 t^2 t 1] M G), and the
  width with the same basis (vertex), linearly (varying) or constant; the
  round tube is the union of balls of half the width centred on the curve,
  sampled at most `SPACING` radii apart. Points are balls.
* Balls are exact: `ball_min_depth` solves the smallest depth of a ball
  inside the rivalry frustum's half-spaces in closed form (no
  tessellation). A tube is sampled by balls `SPACING` radii apart at most:
  `--round inner` uses the sampled balls (their union lies inside the tube,
  so its d_min is never smaller than the exact tube's), `--round outer`
  widens each to cover the tube between samples (never larger). The exact
  d_min lies between the two, which differ by about 1e-4 of the radius.
"""
import math

import numpy as np

# Balls along a curve at most this many radii apart.
SPACING = 0.05

# USD's cubic basis matrices (power form, rows t^3, t^2, t, 1).
BASIS = {
    "bezier": np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 3, 0, 0], [1, 0, 0, 0]], float),
    "bspline": np.array([[-1, 3, -3, 1], [3, -6, 3, 0], [-3, 0, 3, 0], [1, 4, 1, 0]], float) / 6.0,
    "catmullRom": np.array([[-1, 3, -3, 1], [2, -5, 4, -1], [-1, 0, 1, 0], [0, 2, 0, 0]], float) / 2.0,
}


def bake_skinning(stage):
    """Bakes every SkelRoot of the stage in memory (UsdSkel.BakeSkinning).
    Instances holding a SkelRoot are made not instanceable first (an
    instance draws what its own copy of the subtree would, and
    BakeSkinning cannot write into a prototype)."""
    from pxr import Gf, Usd, UsdSkel
    while True:  # outer instances first: nested ones are met once those are not
        deforming = [p for p in stage.Traverse() if p.IsInstance()
                     and any(q.IsA(UsdSkel.Root) for q in Usd.PrimRange(p, Usd.TraverseInstanceProxies()))]
        if not deforming:
            break
        for p in deforming:
            p.SetInstanceable(False)
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    if not roots:
        return
    lo, hi = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    for r in roots:
        UsdSkel.BakeSkinning(Usd.PrimRange(r), Gf.Interval(lo - 1, hi + 1))


def _widths(prim, time):
    """The widths and their interpolation: `primvars:widths` if authored,
    else the `widths` attribute (1 when neither is)."""
    from pxr import UsdGeom
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("widths")
    if pv and pv.HasValue():
        v, interp = pv.ComputeFlattened(time), pv.GetInterpolation()
    else:
        g = UsdGeom.Points(prim) if prim.IsA(UsdGeom.Points) else UsdGeom.Curves(prim)
        v, interp = g.GetWidthsAttr().Get(time), g.GetWidthsInterpolation()
    if v is None or len(v) == 0:
        return np.array([1.0]), "constant"
    return np.abs(np.array(v, float)), interp


def curve_samples(points, counts, kind, basis, wrap, widths, interp):
    """Dense (centre, radius, spacing) samples along every curve."""
    out_c, out_r, out_h = [], [], []
    start, vary = 0, 0
    for ci, n in enumerate(counts):
        n = int(n)
        p = points[start:start + n]
        wv = widths[start:start + n] if interp == "vertex" else None
        if kind == "linear":
            segs = [(i, i + 1) for i in range(n - 1)] + ([(n - 1, 0)] if wrap == "periodic" else [])
            geo = [(p[list(s)], None) for s in segs]
        else:
            step = 3 if basis == "bezier" else 1
            if wrap == "pinned" and basis != "bezier":
                p = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
                if wv is not None:
                    wv = np.concatenate([[wv[0]], wv, [wv[-1]]])
            m = len(p)
            if wrap == "periodic":
                nseg = m // step
                segs = [[(step * s + j) % m for j in range(4)] for s in range(nseg)]
            else:
                nseg = (m - 4) // step + 1 if m >= 4 else 0
                segs = [[step * s + j for j in range(4)] for s in range(nseg)]
            geo = [(p[s], s) for s in segs]
        nvary = len(geo) + (0 if wrap == "periodic" else 1)
        for k, (g, sidx) in enumerate(geo):
            # width at parameter t of this segment
            if interp in ("constant",):
                wfun = lambda t: np.full(len(t), widths[0])  # noqa: E731
            elif interp == "uniform":
                wfun = lambda t, w=widths[min(ci, len(widths) - 1)]: np.full(len(t), w)  # noqa: E731
            elif interp == "vertex":
                if kind == "linear":
                    i0, i1 = (k, (k + 1) % n)
                    wfun = lambda t, a=wv[i0], b=wv[i1]: a + (b - a) * t  # noqa: E731
                else:
                    wfun = lambda t, ws=wv[sidx]: np.abs(_power(t) @ BASIS[basis] @ ws)  # noqa: E731
            else:
                a = widths[vary + k]
                b = widths[vary + (k + 1) % nvary if wrap == "periodic" else vary + k + 1]
                wfun = lambda t, a=a, b=b: a + (b - a) * t  # noqa: E731
            if kind == "linear":
                f = lambda t, g=g: g[0] + (g[1] - g[0]) * t[:, None]  # noqa: E731
            else:
                f = lambda t, g=g: _power(t) @ BASIS[basis] @ g  # noqa: E731
            coarse = np.linspace(0, 1, 65)
            length = float(np.sum(np.linalg.norm(np.diff(f(coarse), axis=0), axis=1)))
            rmin = max(float(np.min(wfun(coarse))) / 2, 1e-6)
            m = max(8, int(math.ceil(length / (SPACING * rmin))) * 2)
            t = np.linspace(0, 1, m + 1)
            c = f(t)
            out_c.append(c)
            out_r.append(wfun(t) / 2)
            gaps = np.linalg.norm(np.diff(c, axis=0), axis=1)
            out_h.append(np.concatenate([gaps, [gaps[-1] if len(gaps) else 0.0]]))
        start += n
        vary += nvary
    if not out_c:
        return None
    return np.concatenate(out_c), np.concatenate(out_r), np.concatenate(out_h)


def _power(t):
    t = np.asarray(t, float)
    return np.stack([t ** 3, t ** 2, t, np.ones_like(t)], axis=1)


def round_balls(prim, time):
    """(centres [n,3], radii [n], spacing [n]) of a BasisCurves or Points
    prim in its local space (balls along the curve), or None."""
    from pxr import UsdGeom
    if not (prim.IsA(UsdGeom.BasisCurves) or prim.IsA(UsdGeom.Points)):
        return None
    pts = UsdGeom.PointBased(prim).GetPointsAttr().Get(time)
    if pts is None or len(pts) == 0:
        return (np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    pts = np.array(pts, float).reshape(-1, 3)
    widths, interp = _widths(prim, time)
    if prim.IsA(UsdGeom.Points):
        r = (widths if len(widths) == len(pts) else np.full(len(pts), widths[0])) / 2
        return pts, r, np.zeros(len(pts))
    c = UsdGeom.BasisCurves(prim)
    got = curve_samples(pts, c.GetCurveVertexCountsAttr().Get(time), c.GetTypeAttr().Get(time),
                        c.GetBasisAttr().Get(time), c.GetWrapAttr().Get(time), widths, interp)
    if got is None:
        return (np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    return got


def widen(radii, gaps):
    """Radii of sampled balls that cover the tube between samples: a tube
    point lies within sqrt(r^2 + (h/2)^2) of a sample centre, r the largest
    neighbouring radius."""
    widest = np.maximum(radii, np.maximum(np.roll(radii, 1), np.roll(radii, -1)))
    return np.sqrt(widest ** 2 + (gaps / 2) ** 2) * (1 + 1e-9)


FEASIBLE = 1e-10


def ball_min_depth(centres, radii, planes):
    """Exact smallest depth (-z) of each ball intersected with the convex
    set {n.x + c <= 0}, inf where empty. A linear objective over ball ∩
    polyhedron is optimal where its active constraints alone are optimal:
    the ball's front point (no plane active), the front point of a plane's
    disc (one), an end of an edge line's chord (two), a vertex inside the
    ball (three); the smallest feasible candidate is the answer."""
    centres, radii = np.asarray(centres, float), np.asarray(radii, float)
    n = np.array([p[0] for p in planes], float)
    c = np.array([p[1] for p in planes], float)
    scale = 1.0 + np.abs(centres).max(axis=1) + radii
    best = np.full(len(centres), np.inf)
    up = np.array([0.0, 0.0, 1.0])

    def consider(x, ok):
        inside = np.all(np.einsum("bj,pj->bp", x, n) + c <= FEASIBLE * scale[:, None], axis=1)
        inside &= np.linalg.norm(x - centres, axis=1) <= radii * (1 + 1e-12) + FEASIBLE * scale
        take = ok & inside
        best[take] = np.minimum(best[take], -x[take, 2])

    consider(centres + radii[:, None] * up, np.ones(len(centres), bool))
    for i in range(len(n)):
        s = centres @ n[i] + c[i]
        q = centres - s[:, None] * n[i]
        rho2 = radii ** 2 - s ** 2
        g = up - (up @ n[i]) * n[i]
        gl = np.linalg.norm(g)
        x = q + (np.sqrt(np.maximum(rho2, 0))[:, None] * (g / gl) if gl > 1e-15 else 0.0)
        consider(x, rho2 >= 0)
    for i in range(len(n)):
        for j in range(i + 1, len(n)):
            u = np.cross(n[i], n[j])
            ul = np.linalg.norm(u)
            if ul < 1e-12:
                continue
            u /= ul
            # a point of the line: n_i.p = -c_i, n_j.p = -c_j, u.p = 0
            p0 = np.linalg.solve(np.array([n[i], n[j], u]), np.array([-c[i], -c[j], 0.0]))
            w = p0[None, :] - centres
            b = w @ u
            disc = b ** 2 - (np.einsum("bj,bj->b", w, w) - radii ** 2)
            root = np.sqrt(np.maximum(disc, 0))
            for sign in (-1.0, 1.0):
                consider(p0[None, :] + (-b + sign * root)[:, None] * u[None, :], disc >= 0)
    for i in range(len(n)):
        for j in range(i + 1, len(n)):
            for k in range(j + 1, len(n)):
                m = np.array([n[i], n[j], n[k]])
                if abs(np.linalg.det(m)) < 1e-12:
                    continue
                v = np.linalg.solve(m, -np.array([c[i], c[j], c[k]]))
                consider(np.tile(v, (len(centres), 1)), np.ones(len(centres), bool))
    return best
