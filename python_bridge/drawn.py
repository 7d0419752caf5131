"""Closed triangle meshes for the gprims a renderer draws that are not
polygon meshes: BasisCurves as round tubes, Points as spheres, NurbsCurves
and NurbsPatch by their control hulls.

This is geometry, not stereo: every mesh here **contains** the shape a
renderer draws (never cuts into it), so a depth found on the mesh is never
deeper than the nearest drawn point, and it is close to it:

* A tube of radius r around a segment A-B (a capsule: every point within r
  of the segment) is covered by a convex "capsule polytope": two
  hemispherical caps of `RINGS` latitude rings and `SEGMENTS` longitudes
  around A and B joined by a prism. Its vertices lie on a capsule of radius
  r / INRADIUS, where INRADIUS is the smallest distance from the core
  segment of any of its face planes, computed from the template (0.9831):
  every face is at least r from the segment, so the polytope holds the
  capsule, and none of it is farther than r / INRADIUS from the segment
  (1.7 % of r outside the exact tube). A thin tube or a small ball is made
  of the coarsest of the polytopes `COARSER` lists whose own r / inradius
  - r stays within TUBE_OUTSIDE_M (1 mm, in the stage's metersPerUnit):
  a blade of grass 6 mm wide is then 48 triangles a piece, not 576, and
  still holds its tube (bench: one BasisCurves of 50,000 blades went from
  201.6 M triangles, 192 s and 40 GB to 22.4 M, 15.5 s and 4.4 GB).
* A curve is the union of its segments' capsules (round joints and round
  ends: the union of balls of the curve's half-width along it). Every
  segment, linear or cubic (bezier, bspline, catmullRom; nonperiodic,
  periodic, pinned), is put in cubic Bezier form, positions and widths
  alike (widths constant, uniform, varying or vertex, as the widths
  primvar's interpolation says; vertex widths of a cubic curve follow its
  basis), and sampled. Between two samples the curve is within
  h^2/8 max|B''| of the chord and the half-width at most h^2/8 max|w''|
  above the larger sampled one; both are added to the capsule's radius, so
  the sampled tube still holds the evaluated one.
* Consecutive pieces of a curve share one cap where they meet
  (`curve_caps`): the thicker keeps its cap, the other is cut flat by its
  end plane, and the union still holds the tube (the proof is in
  `curve_caps`; `tests/support/check_tube_cover.py` tests it on random
  curves of every kind). A blade of grass of many pieces is then about a
  fifth fewer triangles (the grass test's lawn: 9,600 to 7,680 a frame).
  Which piece is the thicker is decided by the half-widths alone, so a
  curve that moves keeps its topology from frame to frame: every piece of
  a curve takes the largest chord bound of the curve, which is at most
  CHORD_FRACTION (0.5 %) of the radius of the segment that sets it unless
  that segment reached MAX_SAMPLES (a kink far sharper than the width).
  A straight piece's bound is rounding only.
* Points are spheres: the capsule polytope of a zero-length segment.
* NurbsCurves and NurbsPatch lie in the convex hull of each span's control
  points (positive weights); each span counts as that hull (a curve's hull
  widened by its largest half-width). The hull is manifold3d's.
* Widths that are not authored count as 1 (Hydra's fallback).

`triangles(prim, time, points)` returns (points f32 [n,3], triangles i32
[m,3]) in the prim's local space, counter-clockwise from outside, or None
when the prim draws nothing on that frame.
"""
import math

import numpy as np

from pxr import UsdGeom

# Longitudes around a tube, and latitude rings per hemispherical cap, of
# the finest capsule polytope (what a tube as thick as a cable is made of).
SEGMENTS = 24
RINGS = 6
# Coarser polytopes, (longitudes, rings), coarsest first: a tube or ball
# whose radius r times what one of them adds (r / inradius - r) stays
# within TUBE_OUTSIDE_M is made of the coarsest such (a blade of grass,
# a hair, a grain of sand), else of the finest.
COARSER = ((4, 1), (6, 1), (6, 2), (8, 2), (12, 3))
# How far outside the exact tube or ball a coarser polytope may reach, in
# metres (the stage's metersPerUnit converts it): the floating window's
# own precision (1e-4 of its depth) at 10 m.
TUBE_OUTSIDE_M = 0.001
# The width of a curve or point that authors none (Hydra draws 1).
FALLBACK_WIDTH = 1.0


class BadGeometry(ValueError):
    """A prim whose authored geometry is inconsistent (one line naming it)."""
# Samples per cubic segment at most; the chord error is added to the radius.
MAX_SAMPLES = 16
# Samples are chosen so the chord error is at most this fraction of the radius.
CHORD_FRACTION = 0.005
# Relative outward push of each vertex before it is rounded to f32.
F32_MARGIN = 2.0 ** -22


def draws_as_triangles(prim):
    return (prim.IsA(UsdGeom.BasisCurves) or prim.IsA(UsdGeom.Points) or prim.IsA(UsdGeom.NurbsCurves)
            or prim.IsA(UsdGeom.NurbsPatch))


def varying_attributes(prim):
    """The attributes whose animation changes what the prim draws."""
    names = ("points", "widths", "curveVertexCounts", "type", "basis", "wrap", "order", "knots", "pointWeights",
             "uVertexCount", "vVertexCount", "uOrder", "vOrder", "uKnots", "vKnots", "primvars:widths")
    return [prim.GetAttribute(n) for n in names]


# ---------------------------------------------------------------- capsules


def _capsule_template(with_band, segments=SEGMENTS, rings_per_cap=RINGS, open_a=False, open_b=False):
    """Unit directions and centre flags (0: A, 1: B) of the capsule
    polytope's vertices (`segments` longitudes, `rings_per_cap` latitude
    rings a cap), its triangles, and its inradius factor.

    `open_a` / `open_b` (with_band only): that end has no cap. It is closed
    by a flat fan in its end plane, from a vertex at the end's centre to
    its equator. The polytope is then the capped one cut by that plane: it
    holds the capsule's part on the segment's side of the plane. Its
    inradius is taken over the faces that are not flat ends (those are
    the capped polytope's faces, so it is no smaller)."""
    rings = []  # (centre, latitude)
    if with_band:
        if open_a:
            rings.append((0, 0.0))
        else:
            rings += [(0, -math.pi / 2 + j * math.pi / (2 * rings_per_cap)) for j in range(1, rings_per_cap + 1)]
        if open_b:
            rings.append((1, 0.0))
        else:
            rings += [(1, j * math.pi / (2 * rings_per_cap)) for j in range(0, rings_per_cap)]
    else:
        rings += [(0, -math.pi / 2 + j * math.pi / (2 * rings_per_cap)) for j in range(1, 2 * rings_per_cap)]
    phi = 2 * math.pi * np.arange(segments) / segments
    # An open end's first or last vertex is the end's centre (direction 0).
    dirs, centre = [(0.0, 0.0, 0.0 if open_a else -1.0)], [0]
    for c, th in rings:
        for p in phi:
            dirs.append((math.cos(th) * math.cos(p), math.cos(th) * math.sin(p), math.sin(th)))
            centre.append(c)
    dirs.append((0.0, 0.0, 0.0 if open_b else 1.0))
    centre.append(1 if with_band else 0)
    tris = []
    ring = lambda r, s: 1 + r * segments + s % segments  # noqa: E731
    for s in range(segments):
        tris.append((0, ring(0, s + 1), ring(0, s)))
    for r in range(len(rings) - 1):
        for s in range(segments):
            a, b, c, d = ring(r, s), ring(r, s + 1), ring(r + 1, s + 1), ring(r + 1, s)
            tris += [(a, b, c), (a, c, d)]
    top = len(dirs) - 1
    last = len(rings) - 1
    for s in range(segments):
        tris.append((top, ring(last, s), ring(last, s + 1)))
    dirs, centre, tris = np.array(dirs), np.array(centre), np.array(tris, dtype=np.int64)
    # Inradius: each face plane's distance from the core segment (A at the
    # origin, B at z = 1; the result does not depend on the length).
    v = dirs + np.outer(centre, [0.0, 0.0, 1.0])
    a, b, c = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1)[:, None]
    off = np.einsum("ij,ij->i", n, a)
    core = np.maximum(0.0, n[:, 2]) if with_band else np.zeros(len(n))
    flat = np.zeros(len(tris), bool)
    if open_a:
        flat |= np.any(tris == 0, axis=1)
    if open_b:
        flat |= np.any(tris == top, axis=1)
    inradius = float(np.min((off - core)[~flat]))
    return dirs, centre, tris, inradius


class _Rung:
    """One polytope of the ladder: the capped capsule, the sphere, the
    capsule open at B (cap at A only) and open at both ends, and the
    inradius that scales them all (the capped capsule's and sphere's)."""

    __slots__ = ("capsule", "sphere", "open_b", "open_both", "inradius")

    def __init__(self, segments, rings):
        self.capsule = _capsule_template(True, segments, rings)
        self.sphere = _capsule_template(False, segments, rings)
        self.open_b = _capsule_template(True, segments, rings, open_b=True)
        self.open_both = _capsule_template(True, segments, rings, open_a=True, open_b=True)
        self.inradius = min(self.capsule[3], self.sphere[3])
        # Scaled by the capped inradius, an open polytope's faces other than
        # its flat ends are at least r from the segment too.
        assert min(self.open_b[3], self.open_both[3]) >= self.inradius - 1e-12


def _ladder():
    """The `_Rung` of each polytope, coarsest first, the finest last."""
    return [_Rung(segments, rings) for segments, rings in COARSER] + [_Rung(SEGMENTS, RINGS)]


_LADDER = _ladder()
# The finest polytope's inradius factor (the module's doc).
INRADIUS = _LADDER[-1].inradius


def _frames(axis):
    """Orthonormal (u, v, w) per row of `axis` (w along it; z when zero)."""
    length = np.linalg.norm(axis, axis=1)
    w = np.where(length[:, None] > 0, axis / np.where(length > 0, length, 1.0)[:, None], [0.0, 0.0, 1.0])
    helper = np.where(np.abs(w[:, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(w, helper)
    u /= np.linalg.norm(u, axis=1)[:, None]
    return u, np.cross(w, u), w


def capsules(a, b, radius, outside=0.0, caps=None):
    """Closed meshes holding the capsules of segments a[i]-b[i] with radius
    radius[i] (spheres where a == b): (points [n,3] f64, triangles [m,3]).
    Each is the coarsest polytope of `_LADDER` that lies within `outside`
    (stage units) of its capsule, the finest where none does.

    `caps` ([n, 2] bool, default all True) says which ends have a cap: an
    end without one is cut flat by its end plane, and so holds only the
    capsule's part on the segment's side of that plane. The caller sees
    that the rest is held by a neighbour (`curve_caps`). A sphere always
    has its whole polytope."""
    a, b, radius = np.asarray(a, float), np.asarray(b, float), np.asarray(radius, float)
    if len(a) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    if caps is None:
        caps = np.ones((len(a), 2), bool)
    point_like = np.all(a == b, axis=1)
    # The rung of each: the first whose outward reach r / inradius - r fits.
    rung = np.full(len(a), len(_LADDER) - 1)
    for k in range(len(_LADDER) - 2, -1, -1):
        rung = np.where(radius * (1.0 / _LADDER[k].inradius - 1.0) <= outside, k, rung)
    cap_a, cap_b = caps[:, 0] | point_like, caps[:, 1] | point_like
    # A segment capped at B only is the template capped at A, placed B to A.
    flip = ~cap_a & cap_b
    start, end = np.where(flip[:, None], b, a), np.where(flip[:, None], a, b)
    one_cap = cap_a != cap_b
    out_p, out_t, base = [], [], 0
    for k, r in enumerate(_LADDER):
        here = rung == k
        for template, select in ((r.capsule, ~point_like & cap_a & cap_b), (r.sphere, point_like),
                                 (r.open_b, one_cap), (r.open_both, ~cap_a & ~cap_b)):
            select = select & here
            if not np.any(select):
                continue
            base = _place(template, start[select], end[select], radius[select] / r.inradius, base, out_p, out_t)
    return np.concatenate(out_p), np.concatenate(out_t)


def curve_caps(a, b, thickness, chain):
    """Which ends of consecutive segments keep their caps ([n, 2] bool):
    `chain[i]` says segment i + 1 continues segment i (same curve, next in
    it). Where two do and meet at the same point V (b[i] == a[i + 1]), only
    the thicker keeps its cap at V (the later one on a tie). `thickness`
    orders them: the radii, or the radii less a term common to a curve.

    Why the union still holds every capsule: the dropped end of the thinner
    capsule, radius r, lies in the ball of radius r about V (a point beyond
    a segment's end plane is no farther from V than from any point of the
    segment). That ball lies in the thicker capsule, radius R >= r, whose
    polytope holds it where that polytope has its cap at V, and where it
    does not reach (a segment shorter than R) the rest is beyond its far
    end plane, within R of its far end, and so held by the same argument
    at the next joint; a curve's own ends keep their caps."""
    caps = np.ones((len(a), 2), bool)
    if len(a) < 2:
        return caps
    joined = np.asarray(chain[:-1], bool) & np.all(b[:-1] == a[1:], axis=1)
    later_kept = joined & (thickness[1:] >= thickness[:-1])
    caps[:-1, 1] &= ~later_kept
    caps[1:, 0] &= ~(joined & ~later_kept)
    return caps


def _place(template, sa, sb, sr, base, out_p, out_t):
    """Appends to out_p, out_t one copy of `template` per segment sa-sb
    scaled by sr (vertices numbered from `base`); returns the next base."""
    dirs, centre, tris, _ = template
    u, v, w = _frames(sb - sa)
    local = (dirs[None, :, 0:1] * u[:, None, :] + dirs[None, :, 1:2] * v[:, None, :] + dirs[None, :, 2:3] * w[:, None, :])
    centres = np.where(centre[None, :, None] == 0, sa[:, None, :], sb[:, None, :])
    pts = centres + sr[:, None, None] * local
    k = len(sa)
    out_p.append(pts.reshape(-1, 3))
    out_t.append((tris[None, :, :] + (base + len(dirs) * np.arange(k))[:, None, None]).reshape(-1, 3))
    return base + k * len(dirs)


# ---------------------------------------------------------------- curves


def _brief(values, shown=4):
    """The first few of `values`, as a user reads them."""
    head = ", ".join(str(int(v)) for v in list(values)[:shown])
    return f"[{head}{', ...' if len(values) > shown else ''}]"


def _widths(prim, t):
    """(values, interpolation) of the widths: a `primvars:widths` primvar
    when authored (indexed ones flattened), else the `widths` attribute with
    its interpolation metadata; FALLBACK_WIDTH when neither has a value."""
    pv = UsdGeom.PrimvarsAPI(prim).GetPrimvar("widths")
    if pv and pv.HasValue():
        values, interp = pv.ComputeFlattened(t), pv.GetInterpolation()
    else:
        gprim = UsdGeom.Points(prim) if prim.IsA(UsdGeom.Points) else UsdGeom.Curves(prim)
        values, interp = gprim.GetWidthsAttr().Get(t), gprim.GetWidthsInterpolation()
    if values is None or len(values) == 0:
        return np.array([FALLBACK_WIDTH]), "constant"
    return np.abs(np.asarray(values, dtype=np.float64)), interp


def _bezier_controls(basis, p):
    """Bezier control points [s,4,3] of cubic segments given by their four
    control points p [s,4,3] in `basis`."""
    if basis == "bezier":
        return p
    if basis == "bspline":
        m = np.array([[1, 4, 1, 0], [0, 4, 2, 0], [0, 2, 4, 0], [0, 1, 4, 1]]) / 6.0
    else:  # catmullRom
        m = np.array([[0, 6, 0, 0], [-1, 6, 1, 0], [0, 1, 6, -1], [0, 0, 6, 0]]) / 6.0
    return np.einsum("ij,sjk->sik", m, p)


def _segments(kind, basis, wrap, n):
    """Per segment of one curve of n vertices, its control-vertex indices
    (2 for linear, 4 for cubic; -1 / n mark the pinned phantom points)."""
    if kind == "linear":
        segs = [(i, i + 1) for i in range(n - 1)]
        if wrap == "periodic" and n > 2:
            segs.append((n - 1, 0))
        return np.array(segs, dtype=np.int64).reshape(-1, 2)
    if basis == "bezier":
        if wrap == "periodic":
            return np.array([[(3 * s + j) % n for j in range(4)] for s in range(n // 3)], dtype=np.int64).reshape(-1, 4)
        return np.array([[3 * s + j for j in range(4)] for s in range((n - 4) // 3 + 1 if n >= 4 else 0)], dtype=np.int64).reshape(-1, 4)
    if wrap == "periodic":
        return np.array([[(s + j) % n for j in range(4)] for s in range(n)], dtype=np.int64).reshape(-1, 4)
    if wrap == "pinned":
        return np.array([[s + j - 1 for j in range(4)] for s in range(n - 1)], dtype=np.int64).reshape(-1, 4)
    return np.array([[s + j for j in range(4)] for s in range(n - 3)], dtype=np.int64).reshape(-1, 4)


def _segment_controls(points, counts, kind, basis, wrap, widths, interp):
    """Every segment of every curve in cubic Bezier form: positions [S,4,3]
    and widths [S,4] (a linear segment is a cubic with collinear controls;
    a width interpolated linearly along a segment likewise), and the
    index of each segment's curve [S]."""
    to_bezier_linear = np.array([[1, 0], [2 / 3, 1 / 3], [1 / 3, 2 / 3], [0, 1]])
    pos, wid, owner = [], [], []
    start = varying_at = 0
    for curve, n in enumerate(counts):
        n = int(n)
        p = points[start:start + n]
        wv = widths[start:start + n] if interp == "vertex" else None
        segs = _segments(kind, basis, wrap, n)
        if kind != "linear" and wrap == "pinned" and n >= 2:
            # Phantom points (reflections of the second and the last but
            # one) make the curve start at P[0] and end at P[n-1].
            p = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
            if wv is not None:
                wv = np.concatenate([[wv[0]], wv, [wv[-1]]])
            segs = segs + 1
        n_varying = len(segs) + (0 if wrap == "periodic" else 1)
        start += n
        if len(segs) == 0:
            varying_at += max(n_varying, 0)
            continue
        k = np.arange(len(segs))
        if interp == "constant":
            ends = np.full((len(segs), 2), widths[0])
        elif interp == "uniform":
            ends = np.full((len(segs), 2), widths[min(curve, len(widths) - 1)])
        elif interp == "vertex" and kind == "linear":
            ends = wv[segs]
        elif interp == "vertex":
            ends = None
        else:  # varying, faceVarying: one value per segment end
            wvar = widths[varying_at:varying_at + n_varying]
            nxt = (k + 1) % n_varying if wrap == "periodic" else k + 1
            ends = np.stack([wvar[np.clip(k, 0, len(wvar) - 1)], wvar[np.clip(nxt, 0, len(wvar) - 1)]], axis=1)
        varying_at += n_varying
        if kind == "linear":
            pos.append(np.einsum("ij,sjk->sik", to_bezier_linear, p[segs]))
        else:
            pos.append(_bezier_controls(basis, p[segs]))
        if ends is None:
            wid.append(_bezier_controls(basis, wv[segs][:, :, None])[:, :, 0])
        else:
            wid.append(ends @ to_bezier_linear.T)
        owner.append(np.full(len(segs), curve))
    if not pos:
        return None
    return np.concatenate(pos), np.concatenate(wid), np.concatenate(owner)


def _second_difference(c):
    """max |B''| / 6 of cubic Bezier segments (controls on axis 1)."""
    d1 = c[:, 0] - 2 * c[:, 1] + c[:, 2]
    d2 = c[:, 1] - 2 * c[:, 2] + c[:, 3]
    if c.ndim == 3:
        return np.maximum(np.linalg.norm(d1, axis=1), np.linalg.norm(d2, axis=1))
    return np.maximum(np.abs(d1), np.abs(d2))


def basis_curve_tubes(points, counts, kind, basis, wrap, widths, interp):
    """The capsules that hold the round tube of every curve: (a, b, radius,
    caps), in the curves' order; `caps` (`curve_caps`) drops one of the two
    caps where consecutive pieces of a curve meet.

    Each segment is sampled at m + 1 parameters; between two samples the
    curve is within h^2/8 max|B''| of the chord (h = 1/m) and the half-width
    at most h^2/8 max|w''| above the larger sampled one, so a capsule of
    that radius on the chord holds that piece of the tube. m is the smallest
    that keeps both and the change of width along the piece within
    CHORD_FRACTION of the radius (at most MAX_SAMPLES)."""
    got = _segment_controls(points, counts, kind, basis, wrap, widths, interp)
    if got is None:
        return None
    pos, wid, owner = got
    half = np.abs(wid) / 2
    r_ref = np.maximum(half.min(axis=1), 1e-300)
    pos_bound = 0.75 * _second_difference(pos)
    wid_bound = 0.75 * _second_difference(half)
    # |w'| <= 3 max |difference of controls|: the larger end over-covers by at most that times h.
    slope = 3 * np.abs(half[:, 1:] - half[:, :-1]).max(axis=1)
    want = np.maximum(np.sqrt((pos_bound + wid_bound) / (CHORD_FRACTION * r_ref)), slope / (CHORD_FRACTION * r_ref))
    samples = np.clip(np.ceil(want), 1, MAX_SAMPLES).astype(np.int64)
    # The chord's bound is taken as the largest over each curve, so that a
    # piece's radius is its sampled half-width plus a term common to its
    # curve: which of two neighbours is the thicker (`curve_caps`) is then
    # decided by the half-widths alone, and does not flip from frame to
    # frame with rounding in the bound of a straight piece (the mesh's
    # topology stays the same while the curve moves).
    extra = (pos_bound + wid_bound) / (samples * samples)
    curve_extra = np.zeros(int(owner.max()) + 1)
    np.maximum.at(curve_extra, owner, extra)
    all_a, all_b, all_w, all_key = [], [], [], []
    for m in np.unique(samples):
        sel = samples == m
        t = np.linspace(0.0, 1.0, m + 1)
        bern = np.stack([(1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t ** 2, t ** 3], axis=1)  # [m+1, 4]
        c = np.einsum("tj,sjk->stk", bern, pos[sel])  # [s, m+1, 3]
        w = np.abs(np.einsum("tj,sj->st", bern, half[sel]))  # [s, m+1]
        all_a.append(c[:, :-1].reshape(-1, 3))
        all_b.append(c[:, 1:].reshape(-1, 3))
        all_w.append(np.maximum(w[:, :-1], w[:, 1:]).reshape(-1))
        # Each piece's place along its curve: (segment, piece).
        all_key.append(np.stack([np.repeat(np.flatnonzero(sel), m), np.tile(np.arange(m), int(sel.sum()))], axis=1))
    a, b, w, key = (np.concatenate(x) for x in (all_a, all_b, all_w, all_key))
    # In the curves' order, so that a piece's neighbours along its curve
    # are next to it; a piece is continued by the next one where both are
    # of the same curve (a periodic curve's closing joint is not counted).
    order = np.lexsort((key[:, 1], key[:, 0]))
    a, b, w, seg = a[order], b[order], w[order], key[order, 0]
    curve = owner[seg]
    chain = np.zeros(len(a), bool)
    chain[:-1] = curve[1:] == curve[:-1]
    return a, b, w + curve_extra[curve], curve_caps(a, b, w, chain)


# ---------------------------------------------------------------- hulls


def _hull(points):
    import manifold3d
    m = manifold3d.Manifold.hull_points(np.ascontiguousarray(points, dtype=np.float32)).to_mesh()
    return np.asarray(m.vert_properties, dtype=np.float64)[:, :3], np.asarray(m.tri_verts, dtype=np.int64)


def _hulls(groups):
    pts, tris, base = [], [], 0
    for g in groups:
        p, t = _hull(g)
        if len(t) == 0:
            continue
        pts.append(p)
        tris.append(t + base)
        base += len(p)
    if not pts:
        return None
    return np.concatenate(pts), np.concatenate(tris)


def nurbs_curve_hulls(points, counts, orders, widths, interp):
    """Per span, the hull of its control points widened by its largest
    half-width (the hull of circumscribed spheres at each control point)."""
    dirs = _LADDER[-1].sphere[0] / INRADIUS
    groups, start = [], 0
    for curve, n in enumerate(counts):
        n = int(n)
        order = int(orders[min(curve, len(orders) - 1)]) if len(orders) else 4
        p = points[start:start + n]
        if interp == "vertex":
            w = widths[start:start + n]
        elif interp == "uniform":
            w = np.full(n, widths[min(curve, len(widths) - 1)])
        else:
            w = np.full(n, widths.max())
        for s in range(max(n - order + 1, 0)):
            r = w[s:s + order].max() / 2
            groups.append((p[s:s + order, None, :] + r * dirs[None]).reshape(-1, 3))
        start += n
    return _hulls(groups)


def nurbs_patch_hulls(points, nu, nv, uorder, vorder):
    grid = points.reshape(nv, nu, 3)
    groups = []
    for j in range(max(nv - vorder + 1, 0)):
        for i in range(max(nu - uorder + 1, 0)):
            groups.append(grid[j:j + vorder, i:i + uorder].reshape(-1, 3))
    return _hulls(groups)


# ---------------------------------------------------------------- entry


def triangles(prim, t, points=None):
    """See the module docs. `points` replaces the prim's own (skinned)."""
    pb = UsdGeom.PointBased(prim)
    pts = points if points is not None else pb.GetPointsAttr().Get(t)
    if pts is None or len(pts) == 0:
        return None
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(pts)):
        return (pts.astype(np.float32), np.zeros((0, 3), np.int32))  # the tool names the bad points
    # How far a coarser polytope may reach, in stage units; a stage whose
    # metersPerUnit gives no scale (0, negative, not finite) gets the finest.
    meters_per_unit = UsdGeom.GetStageMetersPerUnit(prim.GetStage())
    outside = TUBE_OUTSIDE_M / meters_per_unit if math.isfinite(meters_per_unit) and meters_per_unit > 0 else 0.0
    if prim.IsA(UsdGeom.Points):
        widths, interp = _widths(prim, t)
        half = (widths if interp in ("vertex", "varying") and len(widths) == len(pts) else np.full(len(pts), widths.max())) / 2
        got = capsules(pts, pts, half, outside)
    elif prim.IsA(UsdGeom.Curves):
        counts = UsdGeom.Curves(prim).GetCurveVertexCountsAttr().Get(t)
        if counts is None or len(counts) == 0:
            return None
        if min(counts) < 1 or sum(counts) != len(pts):
            raise BadGeometry(f"{prim.GetPath()}: curveVertexCounts {_brief(counts)} sum to {sum(counts)} "
                              f"but the curves have {len(pts)} points")
        widths, interp = _widths(prim, t)
        if prim.IsA(UsdGeom.BasisCurves):
            c = UsdGeom.BasisCurves(prim)
            tubes = basis_curve_tubes(pts, counts, str(c.GetTypeAttr().Get(t)), str(c.GetBasisAttr().Get(t)),
                                      str(c.GetWrapAttr().Get(t)), widths, interp)
            got = None
            if tubes is not None:
                a, b, radius, caps = tubes
                got = capsules(a, b, radius, outside, caps)
        else:
            orders = np.asarray(UsdGeom.NurbsCurves(prim).GetOrderAttr().Get(t) or [], dtype=np.int64)
            got = nurbs_curve_hulls(pts, counts, orders, widths, interp)
    else:
        patch = UsdGeom.NurbsPatch(prim)
        nu, nv = int(patch.GetUVertexCountAttr().Get(t) or 0), int(patch.GetVVertexCountAttr().Get(t) or 0)
        if nu * nv != len(pts) or nu == 0:
            return None
        got = nurbs_patch_hulls(pts, nu, nv, int(patch.GetUOrderAttr().Get(t) or 4), int(patch.GetVOrderAttr().Get(t) or 4))
    if got is None or len(got[1]) == 0:
        return None
    p, tri = got
    # The points travel as f32: push each vertex outwards from the shape by
    # its own rounding (2^-23 relative), so rounding never cuts into it.
    p = p + np.sign(p - pts.mean(axis=0)) * np.abs(p) * F32_MARGIN
    return p.astype(np.float32), tri.astype(np.int32)

