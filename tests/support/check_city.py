#!/usr/bin/env python3
"""Exact, independent verification of a layer written by `usdstereo city`.

Written from docs/CONTRACT.md only (not from the Rust
sources); the rig math (eye cameras, frusta, z_MPP) is reference.py's.

Usage:
    python check_city.py SHOT CITY_LAYER --sff S [--zmin MODE] [--max-depth D]
        [--frames A:B] [--camera P] [--screen-width W] [--max-parallax M]
        [--min-fill R] --json OUT.json

The rule (docs/CONTRACT.md §Output contract): for every frame, every point of the city
that the stereo frustum F_L u F_R sees lies within that frame's
Z_sff = [z_min, limit], depth d = -z in the rig centre camera's space, with
limit = sff * z_MPP, or the far clipping plane (--max-depth when given) when
z_MPP is infinite, and never more than the far plane (nothing beyond it is
seen).

Method, per frame and eye: every city triangle (all Mesh prims under /City,
fan-triangulated, in world space through pxr, then in rig space) is clipped
against that eye's 6 frustum planes and the deepest and nearest depths of the
clipped polygon are taken, exactly. Depth is linear, so its extremes over the
convex polygon triangle n frustum are at the polygon's vertices, and these are
among: the triangle's vertices inside the frustum, the crossings of the
triangle's edges with the frustum planes that lie inside the frustum, and the
crossings of the frustum's 12 edges with the triangle. All three candidate
sets are computed (vectorised) and filtered; triangles wholly inside the
frustum are their own clip, triangles wholly outside one plane have none
(outcodes), and a straddling triangle is clipped only if it can violate or
can hold the frame's deepest/nearest point (an exact shortcut).

Boundary: a point counts as seen when it lies inside the frustum by more than
delta = 1e-6 * max(limit, largest world coordinate) (the contract's relative
tolerance, applied across the frustum planes too). A generator may cut a face
exactly along a frustum side plane and keep what lies outside beyond the
limit; stored as float32, such a face lands a fraction of an ulp on either
side of the plane. The JSON reports, per frame, how many triangles would
violate with the closed frusta (delta = 0): "closed_frustum_violations", and
in total "boundary_only_triangles".

Selftest (--selftest): the clipper against reference.py's Sutherland-Hodgman
on random triangles, off-axis and toe-in eyes, and an edge-on wall.

Also checked: each Mesh is closed (every directed edge once, its reverse once:
every edge used by exactly two faces in opposite directions), has an authored
extent containing its points, kinds (/City assembly, Block_* group, meshes
component, a valid model hierarchy) and customLayerData (camera, frames, sff,
z_min, seed). Exit 0 only if everything holds (and every frame's
deepest/limit >= --min-fill when given); 1 when a check fails; 2 on bad input.
"""

import argparse
import json
import math
import os
import sys
import time as _time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference as ref  # noqa: E402

REL_TOL = 1e-6          # the contract's tolerance on limit and z_min
CHUNK = 20000           # triangles per vectorised block


class CheckError(Exception):
    pass


# --------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------

def fan_triangulate(counts, indices):
    """Vectorised fan triangulation: (T,3) vertex indices and (T,) face ids."""
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    if len(counts) == 0:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = np.maximum(counts - 2, 0)
    face = np.repeat(np.arange(len(counts)), ntri)
    first = np.repeat(starts, ntri)
    # j = 1 .. n-2 within each face
    offs = np.concatenate([[0], np.cumsum(ntri)[:-1]])
    j = np.arange(int(ntri.sum())) - np.repeat(offs, ntri) + 1
    tri = np.stack([indices[first], indices[first + j], indices[first + j + 1]], axis=1)
    return tri, face


def closed_check(counts, indices, npts):
    """Every directed edge exactly once and its reverse exactly once.

    Returns (ok, details)."""
    counts = np.asarray(counts, dtype=np.int64)
    idx = np.asarray(indices, dtype=np.int64)
    if len(counts) == 0:
        return False, "no faces"
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pos = np.arange(len(idx))
    nxt = pos + 1
    last = starts + counts - 1
    nxt[last] = starts                      # wrap around each face
    a, b = idx, idx[nxt]
    if np.any(a == b):
        return False, "%d degenerate edges (repeated vertex in a face)" % int(np.sum(a == b))
    n = np.int64(max(npts, 1))
    code = a * n + b
    rev = b * n + a
    u, cnt = np.unique(code, return_counts=True)
    dup = int(np.sum(cnt > 1))
    missing = int(np.sum(~np.isin(rev, u)))
    if dup or missing:
        return False, "%d directed edges used more than once, %d edges without an opposite twin" % (dup, missing)
    return True, ""


def shells(tri, npts):
    """Connected components of a triangle set (by shared vertices): a label per
    point (-1 for unused points) and the number of components."""
    if len(tri) == 0:
        return np.full(npts, -1), 0
    lab = np.arange(npts)
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    while True:
        m = np.minimum(lab[e[:, 0]], lab[e[:, 1]])
        new = lab.copy()
        np.minimum.at(new, e[:, 0], m)
        np.minimum.at(new, e[:, 1], m)
        new = new[new]                      # pointer jumping
        if np.array_equal(new, lab):
            break
        lab = new
    used = np.zeros(npts, bool)
    used[tri.ravel()] = True
    roots, inv = np.unique(lab[used], return_inverse=True)
    out = np.full(npts, -1)
    out[np.nonzero(used)[0]] = inv
    return out, len(roots)


def frustum_corners(N, C):
    """The 8 corners and 12 edges (E0 -> E1) of a 6-plane frustum given as
    (near, far, left, right, bottom, top) half-spaces N p + C <= 0."""
    P = {}
    for a in (0, 1):
        for b in (2, 3):
            for c in (4, 5):
                k = [a, b, c]
                P[(a, b, c)] = np.linalg.solve(N[k], -C[k])
    keys = list(P)
    E0, E1 = [], []
    for i, u in enumerate(keys):
        for v in keys[i + 1:]:
            if sum(x != y for x, y in zip(u, v)) == 1:
                E0.append(P[u])
                E1.append(P[v])
    assert len(E0) == 12
    return np.array(E0), np.array(E1)


def clip_depth_extremes(tris, N, C, E0, E1, eps):
    """Exact deepest/nearest depth (d = -z) of each triangle clipped by the
    half-spaces N p + C <= 0. tris (M,3,3). Returns (deep, near) with NaN for
    triangles whose clip is empty."""
    M = len(tris)
    deep = np.full(M, np.nan)
    near = np.full(M, np.nan)
    for s in range(0, M, CHUNK):
        T = tris[s:s + CHUNK]
        m = len(T)
        cands, valid = [], []
        # 1. the triangle's vertices
        cands.append(T)
        valid.append(np.ones((m, 3), bool))
        # 2. triangle edges x frustum planes
        A = T
        B = T[:, [1, 2, 0], :]
        sa = np.einsum("mkj,pj->mkp", A, N) + C       # (m,3,P)
        sb = np.einsum("mkj,pj->mkp", B, N) + C
        den = sa - sb
        cross = (sa * sb < 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(cross, sa / np.where(cross, den, 1.0), 0.0)
        X = A[:, :, None, :] + u[..., None] * (B - A)[:, :, None, :]   # (m,3,P,3)
        cands.append(X.reshape(m, -1, 3))
        valid.append(cross.reshape(m, -1))
        # 3. frustum edges x triangle (Moller-Trumbore, inclusive)
        D = E1 - E0                                   # (12,3)
        e1 = T[:, 1] - T[:, 0]
        e2 = T[:, 2] - T[:, 0]
        h = np.cross(D[None, :, :], e2[:, None, :])   # (m,12,3)
        a = np.einsum("mj,mej->me", e1, h)
        ok = np.abs(a) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, a, 1.0), 0.0)
        sv = E0[None, :, :] - T[:, 0][:, None, :]     # (m,12,3)
        bu = inv * np.einsum("mej,mej->me", sv, h)
        q = np.cross(sv, e1[:, None, :])
        bv = inv * np.einsum("ej,mej->me", D, q)
        tt = inv * np.einsum("mj,mej->me", e2, q)
        tol = 1e-9
        hit = ok & (bu >= -tol) & (bv >= -tol) & (bu + bv <= 1 + tol) & (tt >= -tol) & (tt <= 1 + tol)
        Y = E0[None] + tt[..., None] * D[None]
        cands.append(Y)
        valid.append(hit)
        P = np.concatenate(cands, axis=1)             # (m,K,3)
        V = np.concatenate(valid, axis=1)
        inside = np.all(np.einsum("mkj,pj->mkp", P, N) + C <= eps, axis=2)
        V &= inside
        d = -P[:, :, 2]
        any_ = V.any(axis=1)
        dd = np.where(V, d, -np.inf).max(axis=1)
        dn = np.where(V, d, np.inf).min(axis=1)
        deep[s:s + m] = np.where(any_, dd, np.nan)
        near[s:s + m] = np.where(any_, dn, np.nan)
    return deep, near


def eye_planes(eye, delta):
    """The eye's 6 half-spaces N p + C <= 0, moved inward by delta."""
    planes = list(eye.planes().values())
    N = np.array([p[0] for p in planes])
    C = np.array([p[1] for p in planes]) + delta
    return N, C


def outcodes(V, N, C, eps):
    """Cohen-Sutherland outcodes: bit p set where a point is outside plane p."""
    vals = V @ N.T + C
    return np.packbits(vals > eps, axis=1, bitorder="little")[:, 0]


# --------------------------------------------------------------------------
# Reading the city
# --------------------------------------------------------------------------

class CityMesh:
    pass


def read_city(stage, report, time0):
    from pxr import Usd, UsdGeom, Kind
    city = stage.GetPrimAtPath("/City")
    if not city or not city.IsValid():
        raise CheckError("no /City prim in the city layer")
    errors = report["errors"]
    kinds = Usd.ModelAPI(city).GetKind()
    if kinds != Kind.Tokens.assembly:
        errors.append("/City has kind %r, not assembly" % kinds)
    meshes = []
    blocks = 0
    for prim in Usd.PrimRange(city):
        path = str(prim.GetPath())
        if prim.GetParent() == city and prim.GetName().startswith("Block_"):
            blocks += 1
            k = Usd.ModelAPI(prim).GetKind()
            if k != Kind.Tokens.group:
                errors.append("%s has kind %r, not group" % (path, k))
        if not prim.IsA(UsdGeom.Mesh):
            continue
        mesh = UsdGeom.Mesh(prim)
        k = Usd.ModelAPI(prim).GetKind()
        if k != Kind.Tokens.component:
            errors.append("%s (Mesh) has kind %r, not component" % (path, k))
        elif not prim.IsModel():
            errors.append("%s: kind component but not a model (broken model hierarchy above it)" % path)
        pa = mesh.GetPointsAttr()
        pts = pa.Get(time0)
        counts = mesh.GetFaceVertexCountsAttr().Get(time0)
        idx = mesh.GetFaceVertexIndicesAttr().Get(time0)
        if pts is None or counts is None or idx is None:
            errors.append("%s: points, faceVertexCounts or faceVertexIndices missing" % path)
            continue
        pts = np.array(pts, dtype=float).reshape(-1, 3)
        counts = np.array(counts, dtype=np.int64)
        idx = np.array(idx, dtype=np.int64)
        if int(counts.sum()) != len(idx) or (len(idx) and (idx.min() < 0 or idx.max() >= len(pts))) \
                or (len(counts) and counts.min() < 3):
            errors.append("%s: bad face counts or indices" % path)
            continue
        if mesh.GetHoleIndicesAttr().Get(time0):
            errors.append("%s: has holeIndices (a closed mesh has none)" % path)
        ok, why = closed_check(counts, idx, len(pts))
        if not ok:
            report["not_closed"].append({"prim": path, "why": why})
            errors.append("%s: not closed: %s" % (path, why))
        ext = mesh.GetExtentAttr()
        ev = ext.Get(time0) if ext and ext.HasAuthoredValue() else None
        if ev is None:
            errors.append("%s: no authored extent" % path)
        elif len(pts):
            lo = np.array(ev[0], dtype=float)
            hi = np.array(ev[1], dtype=float)
            plo, phi = pts.min(axis=0), pts.max(axis=0)
            slack = 1e-6 * max(1.0, float(np.abs(pts).max()))
            if np.any(plo < lo - slack) or np.any(phi > hi + slack):
                errors.append("%s: extent %s..%s does not contain the points %s..%s" % (
                    path, lo.tolist(), hi.tolist(), plo.tolist(), phi.tolist()))
        tri, _ = fan_triangulate(counts, idx)
        cm = CityMesh()
        cm.path, cm.prim, cm.pts, cm.tri = path, prim, pts, tri
        cm.animated_points = pa.GetNumTimeSamples() > 1
        cm.xf_varying = False
        q = prim
        while q and not q.IsPseudoRoot():
            if q.IsA(UsdGeom.Xformable) and UsdGeom.Xformable(q).TransformMightBeTimeVarying():
                cm.xf_varying = True
            q = q.GetParent()
        meshes.append(cm)
    report["blocks"] = blocks
    return meshes


def world_points(meshes, time, first):
    """World points of all meshes (one array), triangles as (T,3) indices
    into it and (T,) mesh index; None when nothing varies since the last call."""
    from pxr import UsdGeom
    changed = first
    for m in meshes:
        if first or m.animated_points or m.xf_varying:
            pts = m.pts
            if m.animated_points and not first:
                pts = np.array(UsdGeom.Mesh(m.prim).GetPointsAttr().Get(time), dtype=float).reshape(-1, 3)
            M = ref._m4(UsdGeom.Xformable(m.prim).ComputeLocalToWorldTransform(time))
            m.world = pts @ M[:3, :3] + M[3, :3]
            changed = True
    if not changed:
        return None
    if not meshes:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    P = np.concatenate([m.world for m in meshes], axis=0)
    base = np.concatenate([[0], np.cumsum([len(m.world) for m in meshes])[:-1]])
    tri = np.concatenate([m.tri + base[i] for i, m in enumerate(meshes)], axis=0)
    owner = np.concatenate([np.full(len(m.tri), i) for i, m in enumerate(meshes)])
    return P, tri, owner


def frame_extremes(V, tri, eyes, lim, zlo, delta, eps):
    """Exact deepest / nearest seen depth for one frame.

    V: (n,3) rig-space points, tri (T,3) indices. A point is seen when it
    lies in an eye frustum moved inward by delta (the frusta's boundary planes
    themselves, where a cut face may lie, count as unseen within delta).
    Returns (deepest, nearest, idx, deep, near, stats): idx the triangles
    computed exactly (every triangle that can violate or that holds the
    extremes), deep/near their values (NaN: unseen)."""
    T = len(tri)
    dv = -V[:, 2]
    d = dv[tri]
    dmax, dmin = d.max(axis=1), d.min(axis=1)
    hi, lo = lim * (1 + REL_TOL), zlo * (1 - REL_TOL)
    risky = (dmax > hi) | (dmin < lo)
    per_eye = []
    best_deep, best_near = -np.inf, np.inf
    for eye in eyes:
        N, C = eye_planes(eye, delta)
        code = outcodes(V, N, C, eps)
        c = code[tri]
        outside = (c[:, 0] & c[:, 1] & c[:, 2]) != 0
        inside = (c[:, 0] | c[:, 1] | c[:, 2]) == 0
        if inside.any():
            best_deep = max(best_deep, float(dmax[inside].max()))
            best_near = min(best_near, float(dmin[inside].min()))
        per_eye.append((N, C, outside, inside))
    deep = np.full(T, np.nan)
    near = np.full(T, np.nan)
    stats = {"inside": 0, "clipped": 0}
    for N, C, outside, inside in per_eye:
        deep[inside] = np.fmax(deep[inside], dmax[inside])
        near[inside] = np.fmin(near[inside], dmin[inside])
        stats["inside"] += int(inside.sum())
        need = ~outside & ~inside & (risky | (dmax > best_deep) | (dmin < best_near))
        todo = np.nonzero(need)[0]
        stats["clipped"] += len(todo)
        if len(todo):
            E0, E1 = frustum_corners(N, C)
            dd, dn = clip_depth_extremes(V[tri[todo]], N, C, E0, E1, eps)
            deep[todo] = np.fmax(deep[todo], dd)
            near[todo] = np.fmin(near[todo], dn)
    has = ~np.isnan(deep)
    deepest = float(deep[has].max()) if has.any() else None
    nearest = float(near[has].min()) if has.any() else None
    idx = np.nonzero(has)[0]
    return deepest, nearest, idx, deep[idx], near[idx], stats


# --------------------------------------------------------------------------
# The check
# --------------------------------------------------------------------------

def z_min_at(mode, rf, rig, time):
    if mode == "near":
        return min(rf.L.near, rf.R.near)
    if mode == "convergence":
        if rf.C is None:
            raise CheckError("--zmin convergence on a rig without convergence (parallel)")
        return rf.C
    if mode == "budget":
        prim = rig[1]
        mn = ref._attr(prim, "stereo:maxNegativeParallax", time)
        if mn is None:
            raise CheckError("%s: --zmin budget but stereo:maxNegativeParallax is not authored" % prim.GetPath())
        if rf.C is None:
            raise CheckError("--zmin budget on a rig without convergence")
        return 1.0 / (1.0 / rf.C + float(mn) / (rf.k * rf.t * rf.ws))
    try:
        v = float(mode)
    except ValueError:
        raise CheckError("bad --zmin %r" % mode)
    return v


def limit_at(rf, sff, max_depth):
    far = min(rf.L.far, rf.R.far)
    z = ref.z_mpp(rf.k, rf.t, rf.C, rf.ws, rf.mpp)
    if z is None:
        lim = max_depth if max_depth is not None else far
    else:
        lim = sff * z
    return min(lim, far), z, far


def custom_errors(layer_path, args, camera, frames):
    from pxr import Sdf
    errs = []
    layer = Sdf.Layer.FindOrOpen(layer_path)
    cld = dict(layer.customLayerData) if layer else {}
    d = cld.get("usdstereo", cld)
    if not isinstance(d, dict):
        d = cld

    def get(*names):
        for n in names:
            if n in d:
                return d[n]
        return None

    cam = get("camera")
    if cam is None or str(cam) != camera:
        errs.append("customLayerData camera %r, expected %r" % (cam, camera))
    fr = get("frames", "frameRange")
    if fr is None:
        errs.append("customLayerData has no frames")
    else:
        try:
            vals = [float(x) for x in fr] if not isinstance(fr, str) else [float(x) for x in fr.split(":")]
            if vals[0] != frames[0] or vals[-1] != frames[-1]:
                errs.append("customLayerData frames %r, expected %g:%g" % (list(fr), frames[0], frames[-1]))
        except (TypeError, ValueError):
            errs.append("customLayerData frames unreadable: %r" % (fr,))
    sff = get("sff")
    if sff is None or abs(float(sff) - args.sff) > 1e-9:
        errs.append("customLayerData sff %r, expected %r" % (sff, args.sff))
    zm = get("zMin", "z_min", "zmin")
    if zm is None:
        errs.append("customLayerData has no z_min")
    else:
        want = args.zmin
        try:
            same = abs(float(zm) - float(want)) <= 1e-9 * max(1.0, abs(float(want)))
        except (TypeError, ValueError):
            same = str(zm) == want
        if not same:
            errs.append("customLayerData z_min %r, expected %r" % (zm, want))
    seed = get("seed")
    if seed is None:
        errs.append("customLayerData has no seed")
    elif args.seed is not None and int(seed) != args.seed:
        errs.append("customLayerData seed %r, expected %r" % (seed, args.seed))
    return errs, {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in d.items()
                  if k in ("camera", "sff", "zMin", "z_min", "seed")}


def run(args):
    from pxr import Usd, UsdGeom
    t0 = _time.time()
    shot = os.path.abspath(args.shot)
    city_layer = os.path.abspath(args.city)
    for p in (shot, city_layer):
        if not os.path.exists(p):
            raise CheckError("%s: no such file" % p)
    stage = Usd.Stage.Open(shot)
    if stage is None:
        raise CheckError("%s: cannot open" % shot)
    stage.GetSessionLayer().subLayerPaths.append(city_layer)
    up = UsdGeom.GetStageUpAxis(stage)
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    rig = ref.find_rig(stage, args.camera)
    frames = ref.frame_range(stage, args.frames)
    report = {"shot": shot, "city": city_layer, "sff": args.sff, "zmin": args.zmin,
              "up_axis": up, "meters_per_unit": mpu, "errors": [], "not_closed": [], "frames": []}
    t_first = Usd.TimeCode(frames[0])
    meshes = read_city(stage, report, t_first)
    report["meshes"] = len(meshes)
    report["triangles"] = int(sum(len(m.tri) for m in meshes))

    # Buildings: closed shells (connected components) and where they stand:
    # a shell stands on the ground or on the top of another shell of its mesh.
    ax = {"X": 0, "Y": 1, "Z": 2}[str(up)]
    other = [i for i in range(3) if i != ax]
    P_w, tri_all, owner = world_points(meshes, t_first, True)
    nshell, bases, floating, world_pts = 0, [], 0, []
    for m in meshes:
        if m.prim.GetName() != "Buildings":
            continue
        lab, n = shells(m.tri, len(m.pts))
        nshell += n
        if not n:
            continue
        used = lab >= 0
        W, L = m.world[used], lab[used]
        world_pts.append(W)
        lo_ = np.full(n, np.inf)
        hi_ = np.full(n, -np.inf)
        np.minimum.at(lo_, L, W[:, ax])
        np.maximum.at(hi_, L, W[:, ax])
        bmin = np.full((n, 2), np.inf)
        bmax = np.full((n, 2), -np.inf)
        for j, i in enumerate(other):
            np.minimum.at(bmin[:, j], L, W[:, i])
            np.maximum.at(bmax[:, j], L, W[:, i])
        bases.append(lo_)
        m.shell_info = (lo_, hi_, bmin, bmax)
    report["building_shells"] = nshell
    if bases:
        allb = np.concatenate(bases)
        ground = float(allb.min())
        tol = 1e-5 * max(1.0, float(np.abs(P_w).max()))
        nground = int(np.sum(allb <= ground + tol))
        for m in meshes:
            if getattr(m, "shell_info", None) is None:
                continue
            lo_, hi_, bmin, bmax = m.shell_info
            centre = 0.5 * (bmin + bmax)
            for k in np.nonzero(lo_ > ground + tol)[0]:
                rests = (np.abs(hi_ - lo_[k]) <= tol) & np.all(bmin <= centre[k] + tol, axis=1) \
                    & np.all(bmax >= centre[k] - tol, axis=1)
                rests[k] = False
                if not rests.any():
                    floating += 1
                    if floating <= 5:
                        report["errors"].append("%s: a shell floats (base %g along %s rests on nothing)" % (
                            m.path, lo_[k], up))
        W = np.concatenate(world_pts)
        report["buildings"] = nground
        report["building_base"] = ground
        report["building_base_max"] = float(allb.max())
        report["floating_shells"] = floating
        report["building_span"] = {"up": float(W[:, ax].max() - W[:, ax].min()),
                                   "horizontal": [float(W[:, i].max() - W[:, i].min()) for i in other]}
    else:
        report["buildings"] = 0
    report["city_bounds"] = ({"min": P_w.min(axis=0).tolist(), "max": P_w.max(axis=0).tolist()}
                             if len(P_w) else None)

    cerrs, cinfo = custom_errors(city_layer, args, ref.rig_at(rig, t_first).path, frames)
    report["errors"] += cerrs
    report["custom"] = cinfo

    names = [m.path for m in meshes]
    worst = -math.inf
    least_fill = math.inf
    total_viol = 0
    boundary_only = 0
    for fi, f in enumerate(frames):
        time = Usd.TimeCode(f)
        rf = ref.rig_at(rig, time)
        report["camera"] = rf.path
        if args.screen_width is not None:
            rf.ws = args.screen_width
        if args.max_parallax is not None:
            rf.mpp = args.max_parallax
        if fi:
            nw = world_points(meshes, time, False)
            if nw is not None:
                P_w, tri_all, owner = nw
        inv = np.linalg.inv(rf.rig_to_world)
        V = P_w @ inv[:3, :3] + inv[3, :3]
        lim, zm, far = limit_at(rf, args.sff, args.max_depth)
        zlo = z_min_at(args.zmin, rf, rig, time)
        scale = max(far, float(np.abs(V).max()) if len(V) else 1.0)
        eps = 1e-9 * scale
        delta = REL_TOL * max(lim, float(np.abs(P_w).max()) if len(P_w) else 0.0)
        deepest, nearest, idx, deep, near, st = frame_extremes(V, tri_all, (rf.L, rf.R), lim, zlo, delta, eps)
        fr = {"frame": int(f) if float(f).is_integer() else f, "limit": lim, "z_min": zlo,
              "z_mpp": zm, "far": far, "delta": delta, "deepest": deepest, "nearest": nearest,
              "inside_triangles": st["inside"], "clipped_triangles": st["clipped"]}
        if deepest is not None:
            fr["fill"] = deepest / lim
            worst = max(worst, fr["fill"])
            least_fill = min(least_fill, fr["fill"])
        else:
            fr["fill"] = None
            least_fill = 0.0
        bad = (deep > lim * (1 + REL_TOL)) | (near < zlo * (1 - REL_TOL))
        viol = {}
        for i, dv, nv in zip(idx[bad], deep[bad], near[bad]):
            p = names[owner[i]]
            v = viol.setdefault(p, {"prim": p, "triangles": 0, "deepest": -math.inf, "nearest": math.inf})
            v["triangles"] += 1
            v["deepest"] = max(v["deepest"], float(dv))
            v["nearest"] = min(v["nearest"], float(nv))
        fr["violations"] = sorted(viol.values(), key=lambda v: v["prim"])
        total_viol += int(bad.sum())
        # Diagnostic: the same with the closed frusta (boundary planes seen).
        d_ = -V[:, 2][tri_all]
        risky = np.nonzero((d_.max(axis=1) > lim * (1 + REL_TOL)) | (d_.min(axis=1) < zlo * (1 - REL_TOL)))[0]
        if len(risky):
            _, _, _, dz, nz, _ = frame_extremes(V, tri_all[risky], (rf.L, rf.R), lim, zlo, 0.0, eps)
            nb = int(np.sum((dz > lim * (1 + REL_TOL)) | (nz < zlo * (1 - REL_TOL))))
            fr["closed_frustum_violations"] = nb
            boundary_only += nb - int(bad.sum())
        report["frames"].append(fr)

    report["boundary_only_triangles"] = boundary_only
    report["violating_triangles"] = total_viol
    report["max_fill"] = worst if worst > -math.inf else None
    report["min_fill"] = least_fill if least_fill < math.inf else None
    if total_viol:
        vf = [fr["frame"] for fr in report["frames"] if fr["violations"]]
        report["errors"].append("the sff rule is violated on %d triangle-frames (frames %s)" % (total_viol, vf))
    if args.min_fill is not None and (report["min_fill"] is None or report["min_fill"] < args.min_fill):
        report["errors"].append("the limit is not reached: min deepest/limit %r < %r" % (report["min_fill"], args.min_fill))
    report["seconds"] = _time.time() - t0
    report["ok"] = not report["errors"]
    return report


def selftest():
    """The clipper against reference.py's Sutherland-Hodgman on random
    triangles and eyes (off-axis and toe-in), and the edge-on wall case."""
    rng = np.random.default_rng(7)
    fails = 0
    for mode in ("offAxis", "toeIn"):
        L, R = ref.rig_eyes_from_params(mode, 6.5, 600.0, 35.0, 36.0, 20.25, 0.0, 0.0, 10.0, 2000.0)
        for eye in (L, R):
            for delta in (0.0, 0.5):
                N, C = eye_planes(eye, delta)
                planes = list(zip(N, C))
                E0, E1 = frustum_corners(N, C)
                # big triangles around the frustum, many crossing several planes
                T = np.stack([rng.uniform([-1500, -800, -2600], [1500, 800, 100], (1500, 3))
                              for _ in range(3)], axis=1)
                # a few thin slivers and triangles spanning the whole frustum
                T[:200] = T[:200, [0, 0, 1]] + np.array([0, 1e-3, 0])[None, None, :] * np.arange(3)[None, :, None]
                T[200:300] = np.array([[-5000, -3000, -1000], [5000, -3000, -1000], [0, 6000, -1000.0]])
                T[200:300, :, 2] += rng.uniform(-900, 900, (100, 1))
                dd, dn = clip_depth_extremes(T, N, C, E0, E1, 1e-9 * 2600)
                for i in range(len(T)):
                    poly = ref.clip_polygon([T[i, 0], T[i, 1], T[i, 2]], planes)
                    area = ref.polygon_area(poly)
                    if len(poly) >= 3 and area > 1e-6:
                        want_d = max(-p[2] for p in poly)
                        want_n = min(-p[2] for p in poly)
                        if not (abs(dd[i] - want_d) <= 1e-7 * 2600 and abs(dn[i] - want_n) <= 1e-7 * 2600):
                            fails += 1
                            if fails < 5:
                                print("mismatch", mode, i, dd[i], want_d, dn[i], want_n)
                    elif len(poly) == 0 and not np.isnan(dd[i]):
                        fails += 1
                        if fails < 5:
                            print("clip should be empty", mode, i, dd[i])
    # A long wall seen edge-on: its 4 corners are outside the frustum, the
    # part it shows crosses depth 1500 between them.
    L, R = ref.rig_eyes_from_params("offAxis", 6.5, 600.0, 35.0, 36.0, 20.25, 0.0, 0.0, 10.0, 2000.0)
    N, C = eye_planes(L, 0.0)
    wall = np.array([[[-4000, -1, -100], [4000, -1, -3000], [4000, 1, -3000]],
                     [[-4000, -1, -100], [4000, 1, -3000], [-4000, 1, -100]]], float)
    E0, E1 = frustum_corners(N, C)
    dd, dn = clip_depth_extremes(wall, N, C, E0, E1, 1e-6)
    want = max(max(-p[2] for p in ref.clip_polygon(list(w), list(zip(N, C)))) for w in wall)
    corners_out = outcodes(wall.reshape(-1, 3), N, C, 0.0) != 0
    ok = abs(np.nanmax(dd) - want) < 1e-6 and want > 1500 and corners_out.all()
    if not ok:
        fails += 1
        print("edge-on wall", np.nanmax(dd), want)
    print("check_city selftest: %s (%d mismatches)" % ("ok" if not fails else "FAILED", fails))
    return 1 if fails else 0


def main(argv=None):
    if argv is None and sys.argv[1:] == ["--selftest"]:
        return selftest()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shot")
    ap.add_argument("city")
    ap.add_argument("--sff", type=float, required=True)
    ap.add_argument("--zmin", default="near")
    ap.add_argument("--max-depth", type=float)
    ap.add_argument("--frames")
    ap.add_argument("--camera")
    ap.add_argument("--seed", type=int, help="also require this seed in customLayerData")
    ap.add_argument("--screen-width", type=float)
    ap.add_argument("--max-parallax", type=float)
    ap.add_argument("--min-fill", type=float, help="require deepest/limit >= this on every frame")
    ap.add_argument("--json", required=True)
    a = ap.parse_args(argv)
    try:
        rep = run(a)
    except (CheckError, ref.RefError) as e:
        print("check_city: error: %s" % e, file=sys.stderr)
        return 2

    def clean(o):
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list):
            return [clean(v) for v in o]
        return o

    with open(a.json, "w") as fh:
        json.dump(clean(rep), fh, indent=1)
        fh.write("\n")
    fills = [fr["fill"] for fr in rep["frames"] if fr["fill"] is not None]
    print("check_city: %s: %d frames, %d meshes, %d triangles, %d buildings, deepest/limit %s..%s, "
          "%d violating triangle-frames (%d more on the frustum boundary only), %d errors (%.1f s)%s" % (
              "ok" if rep["ok"] else "FAILED", len(rep["frames"]), rep["meshes"], rep["triangles"],
              rep["buildings"], "%.4f" % min(fills) if fills else "-", "%.4f" % max(fills) if fills else "-",
              rep["violating_triangles"], rep["boundary_only_triangles"], len(rep["errors"]), rep["seconds"],
              "" if rep["ok"] else ": " + rep["errors"][0]))
    return 0 if rep["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
