#!/usr/bin/env python3
"""Independent exact reference for usdstereo's window-violation detection.

Written from docs/CONTRACT.md only (not from the Rust sources). It is meant to be
slow but obviously correct: every triangle of every visible render/default
gprim is clipped (Sutherland-Hodgman) against every half-space of the negative
retinal-rivalry frusta RF-_L and RF-_R, per frame.

Usage:
    python reference.py STAGE [--camera PATH] [--frames A:B] --json OUT.json
    python reference.py --selftest

Conventions (rig camera space): rig centre at the origin, looking down -Z,
+Y up, +X right; depth d = -z.  A half-space is a pair (n, c) meaning
n . p + c <= 0 (closed).

Output JSON:
    {"camera": path, "mode": ..., "frames": [{"frame": f, "z_mpp": float|null,
     "convergence": C|null, "interaxial": t,
     "left": {"d_min": float|null, "prims": [...]}, "right": {...}}, ...]}
"""

import argparse
import json
import math
import sys

import numpy as np

import reference_drawn

# How round tubes and balls (BasisCurves, Points) are tessellated: "inner"
# (inscribed) or "outer" (circumscribed); the exact d_min lies between.
ROUND_MODE = "inner"

# --------------------------------------------------------------------------
# Pure math (no pxr needed)
# --------------------------------------------------------------------------

FALLBACK_SCREEN_WIDTH = 10.0
FALLBACK_MPP = 0.065


def z_mpp(k, t, C, ws, mpp):
    """Maximum parallax distance, None for +infinity."""
    if C is None or not math.isfinite(C):
        return None
    bracket = 1.0 / C - mpp / (k * t * ws)
    if bracket <= 0.0:
        return None
    return 1.0 / bracket


def frustum_planes_local(f, hap, vap, hoff, voff, near, far):
    """The 6 half-spaces of a pinhole camera frustum in its own space (-Z view).

    At distance s along the axis, x spans [(hoff - hap/2) s/f, (hoff + hap/2) s/f]
    and y likewise.  Returns a dict name -> (n, c)."""
    a = (hoff - hap / 2.0) / f   # left  : x >= a s
    b = (hoff + hap / 2.0) / f   # right : x <= b s
    cb = (voff - vap / 2.0) / f  # bottom: y >= cb s
    ct = (voff + vap / 2.0) / f  # top   : y <= ct s
    # s = -z
    return {
        "near": (np.array([0.0, 0.0, 1.0]), float(near)),     # -z >= near
        "far": (np.array([0.0, 0.0, -1.0]), -float(far)),     # -z <= far
        "left": (np.array([-1.0, 0.0, -a]), 0.0),             # a s - x <= 0
        "right": (np.array([1.0, 0.0, b]), 0.0),              # x - b s <= 0
        "bottom": (np.array([0.0, -1.0, -cb]), 0.0),
        "top": (np.array([0.0, 1.0, ct]), 0.0),
    }


def transform_plane(plane, A, b):
    """Plane given in space E mapped into space R where p_R = A p_E + b."""
    n, c = plane
    nr = np.linalg.inv(A).T @ n
    cr = c - float(nr @ b)
    s = float(np.linalg.norm(nr))
    return (nr / s, cr / s)


def flip(plane):
    n, c = plane
    return (-n, -c)


def rot_y(angle):
    ca, sa = math.cos(angle), math.sin(angle)
    return np.array([[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]])


class EyeCam:
    """Intrinsics of one eye + its pose in rig space (p_rig = A p_eye + b)."""

    def __init__(self, f, hap, vap, hoff, voff, near, far, A, b):
        self.f, self.hap, self.vap = float(f), float(hap), float(vap)
        self.hoff, self.voff = float(hoff), float(voff)
        self.near, self.far = float(near), float(far)
        self.A = np.asarray(A, dtype=float)
        self.b = np.asarray(b, dtype=float)

    def planes(self):
        loc = frustum_planes_local(self.f, self.hap, self.vap, self.hoff,
                                   self.voff, self.near, self.far)
        return {k: transform_plane(v, self.A, self.b) for k, v in loc.items()}


def rig_eyes_from_params(mode, t, C, f, hap, vap, hoff, voff, near, far):
    """Eye cameras in rig space for a single rig camera (input A)."""
    half = t / 2.0
    if mode == "offAxis":
        sh = f * half / C
        L = EyeCam(f, hap, vap, hoff + sh, voff, near, far, np.eye(3), [-half, 0, 0])
        R = EyeCam(f, hap, vap, hoff - sh, voff, near, far, np.eye(3), [half, 0, 0])
    elif mode == "toeIn":
        th = math.atan(t / (2.0 * C))
        # rot_y(-th) turns the view direction (0,0,-1) into (sin th, 0, -cos th),
        # i.e. toward +X: the left eye looks inward.
        L = EyeCam(f, hap, vap, hoff, voff, near, far, rot_y(-th), [-half, 0, 0])
        R = EyeCam(f, hap, vap, hoff, voff, near, far, rot_y(th), [half, 0, 0])
    elif mode == "parallel":
        L = EyeCam(f, hap, vap, hoff, voff, near, far, np.eye(3), [-half, 0, 0])
        R = EyeCam(f, hap, vap, hoff, voff, near, far, np.eye(3), [half, 0, 0])
    else:
        raise ValueError("unknown convergence mode %r" % mode)
    return L, R


def rivalry_planes(L, R, C):
    """Half-space lists of RF-_L and RF-_R (rig space)."""
    pl, pr = L.planes(), R.planes()
    rf_l = list(pl.values()) + [flip(pr["left"])]
    rf_r = list(pr.values()) + [flip(pl["right"])]
    if C is not None and math.isfinite(C):
        front = (np.array([0.0, 0.0, -1.0]), -float(C))  # d = -z <= C
        rf_l.append(front)
        rf_r.append(front)
    return rf_l, rf_r


def clip_polygon(poly, planes):
    """Sutherland-Hodgman: clip polygon (list of 3-vectors) by closed half-spaces."""
    for n, c in planes:
        if not poly:
            break
        out = []
        m = len(poly)
        vals = [float(n @ p) + c for p in poly]
        for i in range(m):
            p, q = poly[i], poly[(i + 1) % m]
            sp, sq = vals[i], vals[(i + 1) % m]
            pin, qin = sp <= 0.0, sq <= 0.0
            if pin:
                out.append(p)
                if not qin:
                    u = sp / (sp - sq)
                    out.append(p + u * (q - p))
            elif qin:
                u = sp / (sp - sq)
                out.append(p + u * (q - p))
        poly = out
    return poly


def polygon_area(poly):
    if len(poly) < 3:
        return 0.0
    acc = np.zeros(3)
    for i in range(1, len(poly) - 1):
        acc += np.cross(poly[i] - poly[0], poly[i + 1] - poly[0])
    return 0.5 * float(np.linalg.norm(acc))


def detect(tris, names, planes, diag=None):
    """tris: (N,3,3) rig-space triangles, names: list (len N) of prim names.

    Returns (d_min or None, sorted prim list).  A triangle counts when its
    clip is a polygon of >= 3 vertices; d_min is the minimum depth (-z) over
    all vertices of all such clipped polygons."""
    if len(tris) == 0:
        return None, []
    N = np.array([p[0] for p in planes])            # (P,3)
    Cc = np.array([p[1] for p in planes])           # (P,)
    vals = np.einsum("nkj,pj->nkp", tris, N) + Cc   # (N,3,P)
    # exact culling: a triangle with all 3 vertices strictly outside one plane
    # has an empty clip; a triangle inside every plane is its own clip.
    outside = np.any(np.all(vals > 0.0, axis=1), axis=1)
    inside = np.all(vals <= 0.0, axis=(1, 2))
    d_min = math.inf
    hit = set()
    for i in np.nonzero(~outside)[0]:
        if inside[i]:
            poly = [tris[i][0], tris[i][1], tris[i][2]]
        else:
            poly = clip_polygon([tris[i][0], tris[i][1], tris[i][2]], planes)
        if len(poly) >= 3:
            hit.add(names[i])
            d = min(-float(p[2]) for p in poly)
            if d < d_min:
                d_min = d
            if diag is not None:
                diag.append((names[i], polygon_area(poly), d))
    if not hit:
        return None, []
    return d_min, sorted(hit)


# --------------------------------------------------------------------------
# Stage reading (pxr)
# --------------------------------------------------------------------------

class RefError(Exception):
    pass


def _m4(gf):
    """Gf.Matrix4d -> numpy (row-vector convention: p' = [p 1] @ M)."""
    return np.array(gf, dtype=float).reshape(4, 4)


def _attr(prim, name, time, fallback=None):
    a = prim.GetAttribute(name)
    if a and a.HasAuthoredValue():
        v = a.Get(time)
        if v is not None:
            return v
    return fallback


def _cam_intrinsics(prim, time):
    from pxr import UsdGeom
    cam = UsdGeom.Camera(prim)
    proj = cam.GetProjectionAttr().Get(time)
    if proj is not None and proj != UsdGeom.Tokens.perspective:
        raise RefError("%s: orthographic camera" % prim.GetPath())
    f = cam.GetFocalLengthAttr().Get(time)
    hap = cam.GetHorizontalApertureAttr().Get(time)
    vap = cam.GetVerticalApertureAttr().Get(time)
    hoff = cam.GetHorizontalApertureOffsetAttr().Get(time)
    voff = cam.GetVerticalApertureOffsetAttr().Get(time)
    cr = cam.GetClippingRangeAttr().Get(time)
    return dict(f=float(f), hap=float(hap), vap=float(vap), hoff=float(hoff),
                voff=float(voff), near=float(cr[0]), far=float(cr[1]))


def _has_stereo_api(prim):
    lo = prim.GetMetadata("apiSchemas")
    items = []
    if lo is not None:
        items = list(lo.GetAddedOrExplicitItems()) if hasattr(lo, "GetAddedOrExplicitItems") else []
        if not items:
            items = list(lo.explicitItems) + list(lo.prependedItems) + list(lo.appendedItems)
    return "StereoCameraAPI" in items or prim.HasAttribute("stereo:interaxial")


def find_rig(stage, camera_path=None):
    """Returns ('A', prim) for a StereoCameraAPI rig camera or ('B', parent,
    left, right) for a left/right pair."""
    from pxr import Usd, UsdGeom
    if camera_path:
        prim = stage.GetPrimAtPath(camera_path)
        if not prim or not prim.IsValid():
            raise RefError("no prim at %s" % camera_path)
        if prim.IsA(UsdGeom.Camera) and _has_stereo_api(prim):
            return ("A", prim)
        pair = _pair_under(prim)
        if pair:
            return ("B", prim) + pair
        raise RefError("%s is neither a stereo rig camera nor the parent of a left/right pair" % camera_path)
    rigs, pairs = [], []
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Camera) and _has_stereo_api(prim):
            rigs.append(prim)
        pair = _pair_under(prim)
        if pair:
            pairs.append((prim,) + pair)
    if len(rigs) == 1:
        return ("A", rigs[0])
    if len(rigs) > 1:
        raise RefError("several stereo cameras: %s" % ", ".join(str(p.GetPath()) for p in rigs))
    if len(pairs) == 1:
        return ("B",) + pairs[0]
    if len(pairs) > 1:
        raise RefError("several left/right camera pairs")
    raise RefError("no stereo camera found")


def _pair_under(prim):
    from pxr import UsdGeom
    left = right = None
    for ch in prim.GetChildren():
        if ch.IsA(UsdGeom.Camera):
            role = UsdGeom.Camera(ch).GetStereoRoleAttr().Get()
            if role == "left":
                left = ch
            elif role == "right":
                right = ch
    if left is not None and right is not None:
        return (left, right)
    return None


class RigFrame:
    """Everything needed at one frame: rig->world matrix, eyes, parameters."""


def rig_at(rig, time):
    from pxr import UsdGeom
    rf = RigFrame()
    if rig[0] == "A":
        prim = rig[1]
        rf.path = str(prim.GetPath())
        intr = _cam_intrinsics(prim, time)
        t = _attr(prim, "stereo:interaxial", time)
        C = _attr(prim, "stereo:convergenceDistance", time)
        if t is None or C is None:
            raise RefError("%s: stereo:interaxial / stereo:convergenceDistance not authored" % rf.path)
        t, C = float(t), float(C)
        if not (t > 0 and math.isfinite(t)) or not (C > 0 and math.isfinite(C)):
            raise RefError("%s: bad interaxial %r or convergence %r" % (rf.path, t, C))
        mode = str(_attr(prim, "stereo:convergenceMode", time, "offAxis"))
        pivot = str(_attr(prim, "stereo:pivot", time, "center"))
        ws = float(_attr(prim, "stereo:screenWidth", time, FALLBACK_SCREEN_WIDTH))
        mpp = float(_attr(prim, "stereo:maxPositiveParallax", time, FALLBACK_MPP))
        M = _m4(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time))
        # rig point p -> camera-prim local point p + (shift,0,0)
        shift = {"center": 0.0, "left": t / 2.0, "right": -t / 2.0}[pivot]
        S = np.eye(4)
        S[3, 0] = shift
        rf.rig_to_world = S @ M
        Ceff = None if mode == "parallel" else C
        rf.L, rf.R = rig_eyes_from_params(mode, t, C, **intr)
        rf.mode, rf.t, rf.C, rf.k, rf.ws, rf.mpp = mode, t, Ceff, intr["f"] / intr["hap"], ws, mpp
        rf.pivot = pivot
        return rf

    _, parent, lprim, rprim = rig
    rf.path = str(parent.GetPath())
    rf.pivot = "pair"
    ML = _m4(UsdGeom.Xformable(lprim).ComputeLocalToWorldTransform(time))
    MR = _m4(UsdGeom.Xformable(rprim).ComputeLocalToWorldTransform(time))
    iL, iR = _cam_intrinsics(lprim, time), _cam_intrinsics(rprim, time)
    pL, pR = ML[3, :3], MR[3, :3]
    vL = -ML[2, :3] / np.linalg.norm(ML[2, :3])   # view = local -Z
    vR = -MR[2, :3] / np.linalg.norm(MR[2, :3])
    t = float(np.linalg.norm(pR - pL))
    if not t > 0:
        raise RefError("%s: left and right eyes coincide" % rf.path)
    centre = 0.5 * (pL + pR)
    cosang = float(np.clip(vL @ vR, -1.0, 1.0))
    ang = math.acos(cosang)
    if ang < 1e-9:
        # orientation of the left eye (orthonormalised)
        x = ML[0, :3] / np.linalg.norm(ML[0, :3])
        z = ML[2, :3]
        z = z - (z @ x) * x
        z /= np.linalg.norm(z)
        y = np.cross(z, x)
        diff = iL["hoff"] - iR["hoff"]
        if abs(diff) > 1e-12:
            mode = "offAxis"
            C = iL["f"] * t / diff
            if not C > 0:
                raise RefError("%s: eye offsets diverge" % rf.path)
        else:
            mode, C = "parallel", None
    else:
        mode = "toeIn"
        z = -(vL + vR)
        z /= np.linalg.norm(z)
        x = pR - pL
        x = x - (x @ z) * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        C = (t / 2.0) / math.tan(ang / 2.0)
    W = np.eye(4)
    W[0, :3], W[1, :3], W[2, :3], W[3, :3] = x, y, z, centre
    rf.rig_to_world = W
    Winv = np.linalg.inv(W)

    def eye(Mw, intr):
        E = Mw @ Winv                      # eye local -> rig (row vectors)
        return EyeCam(A=E[:3, :3].T, b=E[3, :3], **intr)

    rf.L, rf.R = eye(ML, iL), eye(MR, iR)
    ws = float(_attr(parent, "stereo:screenWidth", time, FALLBACK_SCREEN_WIDTH))
    mpp = float(_attr(parent, "stereo:maxPositiveParallax", time, FALLBACK_MPP))
    rf.mode, rf.t, rf.C, rf.k, rf.ws, rf.mpp = mode, t, C, iL["f"] / iL["hap"], ws, mpp
    return rf


# ---------------- geometry ----------------

def _fan(counts, indices, holes=()):
    tris = []
    holes = set(int(h) for h in holes)
    pos = 0
    for fi, n in enumerate(counts):
        n = int(n)
        if n >= 3 and fi not in holes:
            for j in range(1, n - 1):
                tris.append((indices[pos], indices[pos + j], indices[pos + j + 1]))
        pos += n
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _grid_surface(prof_r, prof_h, seg, axis):
    """Surface of revolution: profile (radius, height) rings, `seg` around."""
    ang = np.linspace(0.0, 2 * math.pi, seg, endpoint=False)
    pts = []
    for r, h in zip(prof_r, prof_h):
        for a in ang:
            pts.append((r * math.cos(a), r * math.sin(a), h))
    pts = np.array(pts)
    tris = []
    nr = len(prof_r)
    for i in range(nr - 1):
        for j in range(seg):
            a0, a1 = i * seg + j, i * seg + (j + 1) % seg
            b0, b1 = (i + 1) * seg + j, (i + 1) * seg + (j + 1) % seg
            tris.append((a0, a1, b1))
            tris.append((a0, b1, b0))
    # map local (u, v, along-axis) to the axis
    if axis == "X":
        pts = pts[:, [2, 0, 1]]
    elif axis == "Y":
        pts = pts[:, [1, 2, 0]]
    return pts, np.array(tris, dtype=np.int64)


def _implicit(prim, time):
    """Tessellate an implicit gprim: (points, tri indices) in local space."""
    from pxr import UsdGeom
    SEG = 128
    if prim.IsA(UsdGeom.Cube):
        s = float(UsdGeom.Cube(prim).GetSizeAttr().Get(time)) / 2.0
        p = np.array([[x, y, z] for x in (-s, s) for y in (-s, s) for z in (-s, s)])
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
        tris = []
        for a, b, c, d in quads:
            tris += [(a, b, c), (a, c, d)]
        return p, np.array(tris, dtype=np.int64)
    if prim.IsA(UsdGeom.Sphere):
        r = float(UsdGeom.Sphere(prim).GetRadiusAttr().Get(time))
        th = np.linspace(0, math.pi, 97)
        return _grid_surface(r * np.sin(th), -r * np.cos(th), SEG, "Z")
    if prim.IsA(UsdGeom.Cylinder) or prim.IsA(UsdGeom.Cone) or prim.IsA(UsdGeom.Capsule):
        h = float(prim.GetAttribute("height").Get(time))
        r = float(prim.GetAttribute("radius").Get(time))
        axis = str(prim.GetAttribute("axis").Get(time) or "Z")
        if prim.IsA(UsdGeom.Capsule):
            th = np.linspace(0, math.pi / 2, 49)
            pr = list(r * np.sin(th)) + list(r * np.cos(th))
            ph = list(-h / 2 - r * np.cos(th)) + list(h / 2 + r * np.sin(th))
        elif prim.IsA(UsdGeom.Cone):
            pr = [0.0, r, 0.0]
            ph = [-h / 2, -h / 2, h / 2]
        else:
            pr = [0.0, r, r, 0.0]
            ph = [-h / 2, -h / 2, h / 2, h / 2]
        return _grid_surface(pr, ph, SEG, axis)
    if prim.IsA(UsdGeom.Plane):
        pl = UsdGeom.Plane(prim)
        w = float(pl.GetWidthAttr().Get(time)) / 2
        l = float(pl.GetLengthAttr().Get(time)) / 2
        axis = str(pl.GetAxisAttr().Get(time))
        if axis == "X":
            p = np.array([[0, -w, -l], [0, w, -l], [0, w, l], [0, -w, l]])
        elif axis == "Y":
            p = np.array([[-w, 0, -l], [w, 0, -l], [w, 0, l], [-w, 0, l]])
        else:
            p = np.array([[-w, -l, 0], [w, -l, 0], [w, l, 0], [-w, l, 0]])
        return p.astype(float), np.array([(0, 1, 2), (0, 2, 3)], dtype=np.int64)
    return None


def _local_tris(prim, time):
    from pxr import UsdGeom
    if prim.IsA(UsdGeom.Mesh):
        m = UsdGeom.Mesh(prim)
        pts = m.GetPointsAttr().Get(time)
        counts = m.GetFaceVertexCountsAttr().Get(time)
        idx = m.GetFaceVertexIndicesAttr().Get(time)
        holes = m.GetHoleIndicesAttr().Get(time) or []
        if pts is None or counts is None or idx is None:
            return None
        pts = np.array(pts, dtype=float).reshape(-1, 3)
        idx = np.array(idx, dtype=np.int64)
        if int(np.sum(np.array(counts))) != len(idx) or (len(idx) and (idx.min() < 0 or idx.max() >= len(pts))):
            raise RefError("%s: bad mesh indices" % prim.GetPath())
        tri = _fan(list(counts), idx, holes)
        return pts, tri
    return _implicit(prim, time)


def _skip(prim):
    p = str(prim.GetPath())
    if "/FloatingWindow" in p or "/StereoGuides" in p:
        return True
    q = prim
    while q and not q.IsPseudoRoot():
        # The key holds a ':', which GetCustomDataByKey reads as a key path
        # (a nested dictionary): the tool writes it as one flat key.
        if q.GetCustomData().get("usdstereo:generated") is True or q.GetCustomDataByKey("usdstereo:generated") is True:
            return True
        q = q.GetParent()
    return False


def collect_triangles(stage, time, balls=None):
    """World-space triangles (N,3,3) and names for every counted gprim.
    Curves and points (round tubes, balls) go to `balls` as (world centres,
    radii, spacing, name) instead."""
    from pxr import Usd, UsdGeom
    out_tris, out_names = [], []

    def visible(prim, vis_root):
        """Outside prototypes: ComputeVisibility.  Inside a PointInstancer
        prototype (vis_root = the prototype root; the instancer itself was
        checked): the prototype root and the prims below it, not the
        prototype root's ancestors (which only hold the prototypes)."""
        if vis_root is None:
            return UsdGeom.Imageable(prim).ComputeVisibility(time) != UsdGeom.Tokens.invisible
        q = prim
        while q:
            v = UsdGeom.Imageable(q).GetVisibilityAttr().Get(time)
            if v == UsdGeom.Tokens.invisible:
                return False
            if q.GetPath() == vis_root:
                return True
            q = q.GetParent()
        return True

    def walk(root, prefix_fn, fixed_name=None, vis_root=None):
        """Traverse a subtree (instance proxies included), pruning below
        PointInstancers, which are expanded recursively.

        prefix_fn(prim, world_matrix) -> final world matrix for a prim here."""
        it = iter(Usd.PrimRange(root, Usd.TraverseInstanceProxies()))
        for prim in it:
            if _skip(prim):
                it.PruneChildren()
                continue
            if prim.IsA(UsdGeom.PointInstancer):
                it.PruneChildren()
                if visible(prim, vis_root):
                    expand_instancer(prim, prefix_fn, fixed_name)
                continue
            if not prim.IsA(UsdGeom.Gprim):
                continue
            if not visible(prim, vis_root):
                continue
            if UsdGeom.Imageable(prim).ComputePurpose() not in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render):
                continue
            round_ = reference_drawn.round_balls(prim, time)
            if round_ is not None:
                if balls is not None and len(round_[0]):
                    M = prefix_fn(prim, _m4(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time)))
                    k = abs(np.linalg.det(M[:3, :3])) ** (1.0 / 3.0)  # the tests scale uniformly
                    centres = (np.hstack([round_[0], np.ones((len(round_[0]), 1))]) @ M)[:, :3]
                    balls.append((centres, round_[1] * k, round_[2] * k, fixed_name or str(prim.GetPath())))
                continue
            geo = _local_tris(prim, time)
            if geo is None:
                continue
            pts, tri = geo
            if len(tri) == 0:
                continue
            M = prefix_fn(prim, _m4(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(time)))
            ph = np.hstack([pts, np.ones((len(pts), 1))]) @ M
            w = ph[:, :3]
            out_tris.append(w[tri])
            out_names.extend([fixed_name or str(prim.GetPath())] * len(tri))

    def expand_instancer(inst_prim, prefix_fn, fixed_name):
        pi = UsdGeom.PointInstancer(inst_prim)
        protos = pi.GetPrototypesRel().GetForwardedTargets()
        proto_idx = pi.GetProtoIndicesAttr().Get(time)
        if proto_idx is None:
            return
        xf = pi.ComputeInstanceTransformsAtTime(time, time, UsdGeom.PointInstancer.IncludeProtoXform,
                                                UsdGeom.PointInstancer.IgnoreMask)
        mask = pi.ComputeMaskAtTime(time)
        inst_world = _m4(UsdGeom.Xformable(inst_prim).ComputeLocalToWorldTransform(time))
        base = str(inst_prim.GetPath())
        for i, pidx in enumerate(proto_idx):
            if mask and len(mask) and not mask[i]:
                continue
            proto = stage.GetPrimAtPath(protos[int(pidx)])
            if not proto:
                continue
            proto_world = _m4(UsdGeom.Xformable(proto).ComputeLocalToWorldTransform(time))
            proto_world_inv = np.linalg.inv(proto_world)
            P = _m4(xf[i]) @ inst_world

            def pf(prim, Mw, proto_world_inv=proto_world_inv, P=P):
                # gprim relative to the prototype root's parent frame, then the
                # instance transform (which includes the root's own xform)
                return prefix_fn(prim, Mw @ proto_world_inv @ P)

            # an outer instancer's name wins for nested instancers
            walk(proto, pf, fixed_name or "%s[%d]" % (base, i), proto.GetPath())

    walk(stage.GetPseudoRoot(), lambda prim, M: M)
    if out_tris:
        return np.concatenate(out_tris, axis=0), out_names
    return np.zeros((0, 3, 3)), []


def frame_range(stage, spec):
    s, e = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if spec:
        a, b = spec.split(":")
        a, b = float(a), float(b)
        if a > b or a < s or b > e:
            raise RefError("frame range %s outside the stage's %g:%g" % (spec, s, e))
        s, e = a, b
    frames = []
    f = s
    while f <= e + 1e-9:
        frames.append(f)
        f += 1.0
    return frames


def run(stage_path, camera=None, frames=None, diag=False):
    from pxr import Usd
    stage = Usd.Stage.Open(stage_path)
    if stage is None:
        raise RefError("%s: cannot open stage" % stage_path)
    reference_drawn.bake_skinning(stage)
    rig = find_rig(stage, camera)
    result = {"camera": None, "frames": []}
    for f in frame_range(stage, frames):
        time = Usd.TimeCode(f)
        rf = rig_at(rig, time)
        result["camera"] = rf.path
        result["mode"] = rf.mode
        balls = []
        tris_w, names = collect_triangles(stage, time, balls)
        inv = np.linalg.inv(rf.rig_to_world)
        if len(tris_w):
            flat = tris_w.reshape(-1, 3)
            rig_pts = (np.hstack([flat, np.ones((len(flat), 1))]) @ inv)[:, :3]
            tris = rig_pts.reshape(-1, 3, 3)
        else:
            tris = tris_w
        rf_l, rf_r = rivalry_planes(rf.L, rf.R, rf.C)
        fr = {"frame": int(f) if float(f).is_integer() else f,
              "z_mpp": z_mpp(rf.k, rf.t, rf.C, rf.ws, rf.mpp),
              "convergence": rf.C, "interaxial": rf.t}
        for side, planes in (("left", rf_l), ("right", rf_r)):
            dg = [] if diag else None
            d, prims = detect(tris, names, planes, dg)
            for centres, radii, gaps, name in balls:
                in_rig = (np.hstack([centres, np.ones((len(centres), 1))]) @ inv)[:, :3]
                r = radii if ROUND_MODE == "inner" else reference_drawn.widen(radii, gaps)
                near = float(np.min(reference_drawn.ball_min_depth(in_rig, r, planes)))
                if math.isfinite(near):
                    d = near if d is None else min(d, near)
                    prims = sorted(set(prims) | {name})
            fr[side] = {"d_min": d, "prims": prims}
            if diag:
                fr[side]["min_area"] = min((a for _, a, _ in dg), default=None)
        result["frames"].append(fr)
    return result


# --------------------------------------------------------------------------
# Self test: hand-worked cases
# --------------------------------------------------------------------------

def _cross_section_x(planes, d, y=0.0):
    """x-interval of a half-space set on the line (x, y, -d)."""
    lo, hi = -math.inf, math.inf
    for n, c in planes:
        # n0 x + (n1 y + n2 (-d) + c) <= 0
        rest = n[1] * y - n[2] * d + c
        if abs(n[0]) < 1e-15:
            if rest > 1e-12:
                return None
            continue
        x = -rest / n[0]
        if n[0] > 0:
            hi = min(hi, x)
        else:
            lo = max(lo, x)
    return (lo, hi) if lo <= hi + 1e-12 else None


def selftest():
    fails = []

    def check(name, got, want, tol=1e-9):
        ok = (got is None and want is None) or (
            got is not None and want is not None and abs(got - want) <= tol * max(1.0, abs(want)))
        print("%-58s %s  got=%r want=%r" % (name, "ok  " if ok else "FAIL", got, want))
        if not ok:
            fails.append(name)

    # 1. z_MPP: k = 1, t = 6.5, Ws = 10, MPP = 0.065 -> MPP/(k t Ws) = 0.001.
    check("z_mpp C=500 -> 1/(0.002-0.001) = 1000", z_mpp(1.0, 6.5, 500.0, 10.0, 0.065), 1000.0)
    check("z_mpp C=1000 -> bracket 0 -> infinite", z_mpp(1.0, 6.5, 1000.0, 10.0, 0.065), None)
    check("z_mpp C=2000 -> bracket < 0 -> infinite", z_mpp(1.0, 6.5, 2000.0, 10.0, 0.065), None)
    check("z_mpp parallel -> infinite", z_mpp(1.0, 6.5, None, 10.0, 0.065), None)
    # k = 35/36, t=6.5, Ws=10, MPP=0.065, C=600: 0.065/(35/36*65) = 0.036/35
    check("z_mpp street-like", z_mpp(35 / 36, 6.5, 600.0, 10.0, 0.065), 1.0 / (1 / 600 - 0.036 / 35))

    # 2. Off-axis wedge: left edges at depth d are
    #    x_L(d) = -t/2 + (t/(2C) - hAp/(2f)) d ,  x_R(d) = t/2 - (t/(2C) + hAp/(2f)) d
    #    so the RF-_L cross-section width is x_R - x_L = t (1 - d/C), zero at C.
    f, hap, vap, t, C = 35.0, 36.0, 20.25, 6.5, 600.0
    L, R = rig_eyes_from_params("offAxis", t, C, f, hap, vap, 0.0, 0.0, 1.0, 1e5)
    rfl, rfr = rivalry_planes(L, R, C)
    for d in (10.0, 150.0, 300.0, 599.0):
        iv = _cross_section_x(rfl, d)
        check("offAxis RF-_L width at d=%g = t(1-d/C)" % d, iv[1] - iv[0], t * (1 - d / C))
        check("offAxis RF-_L left bound at d=%g" % d, iv[0], -t / 2 + (t / (2 * C) - hap / (2 * f)) * d)
        iv = _cross_section_x(rfr, d)
        check("offAxis RF-_R width at d=%g = t(1-d/C)" % d, iv[1] - iv[0], t * (1 - d / C))
        check("offAxis RF-_R right bound at d=%g" % d, iv[1], t / 2 - (t / (2 * C) - hap / (2 * f)) * d)
    iv = _cross_section_x(rfl, C)
    check("offAxis RF-_L width at d=C is 0", iv[1] - iv[0], 0.0)
    check("offAxis RF-_L empty beyond C", _cross_section_x(rfl, C * 1.01), None)
    # both eye frusta share the window at depth C: left edges coincide there
    pl, pr = L.planes(), R.planes()
    check("offAxis: left planes meet at d=C", _cross_section_x([pl["left"]], C)[0],
          _cross_section_x([pr["left"]], C)[0])

    # 3. d_min of a wall x = x0 (left of the axis), depths [50, 1000], y in [-1, 1]:
    #    inside RF-_L where x_L(d) <= x0 <= x_R(d), i.e. d >= d1 and d <= d2 with
    #    d1 = (x0 + t/2)/(t/(2C) - hAp/(2f)) and d2 = (x0 - t/2)/(-(t/(2C) + hAp/(2f)))
    x0 = -100.0
    d1 = (x0 + t / 2) / (t / (2 * C) - hap / (2 * f))
    d2 = (x0 - t / 2) / (-(t / (2 * C) + hap / (2 * f)))
    wall = np.array([[[x0, -1, -50], [x0, -1, -1000], [x0, 1, -1000]],
                     [[x0, -1, -50], [x0, 1, -1000], [x0, 1, -50]]], dtype=float)
    dm, pr_ = detect(wall, ["/wall", "/wall"], rfl)
    check("wall x=-100: d_min = d1 (clip vertex, not original)", dm, d1, 1e-9)
    dmr, prr = detect(wall, ["/wall", "/wall"], rfr)
    check("wall x=-100: no right violation", dmr, None)
    # area of the wall's clip = (d2 - d1) * 2 (it spans all of y in [-1,1] there? only
    # if the frame is taller than 2 at depth d1: vAp/2 * d1 / f > 1)
    polys = [clip_polygon(list(tri), rfl) for tri in wall]
    area = sum(polygon_area(p) for p in polys)
    check("wall clip area = 2 (d2 - d1)", area, 2 * (d2 - d1), 1e-9)

    # 4. Toe-in: eye axes cross at (0, 0, -C); the left edges cross at depth
    #    D = t / (tan(a + th) - tan(a - th)), a = atan(hAp/2f), th = atan(t/2C).
    L2, R2 = rig_eyes_from_params("toeIn", t, C, f, hap, vap, 0.0, 0.0, 1.0, 1e5)
    axisL = L2.A @ np.array([0, 0, -1.0])
    pL = L2.b + axisL * (C / -axisL[2])
    check("toeIn: left eye axis hits x=0 at depth C", pL[0], 0.0, 1e-9)
    check("toeIn: left eye looks toward +X", float(axisL[0] > 0), 1.0)
    a, th = math.atan(hap / (2 * f)), math.atan(t / (2 * C))
    D = t / (math.tan(a + th) - math.tan(a - th))
    rfl2, rfr2 = rivalry_planes(L2, R2, C)
    for d in (10.0, 200.0, 0.9 * D):
        iv = _cross_section_x(rfl2, d)
        check("toeIn RF-_L width at d=%g" % d, iv[1] - iv[0],
              t - d * (math.tan(a + th) - math.tan(a - th)))
        iv = _cross_section_x(rfr2, d)
        check("toeIn RF-_R width at d=%g (mirror)" % d, iv[1] - iv[0],
              t - d * (math.tan(a + th) - math.tan(a - th)))
    check("toeIn RF-_L empty beyond D", _cross_section_x(rfl2, D * 1.001), None)
    check("toeIn: D < C", float(D < C), 1.0)

    # 5. Sutherland-Hodgman on a unit square against x <= 0.25 and y <= 0.5
    sq = [np.array(p, dtype=float) for p in ([0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0])]
    cp = clip_polygon(sq, [(np.array([1.0, 0, 0]), -0.25), (np.array([0, 1.0, 0]), -0.5)])
    check("SH clip area 0.25*0.5", polygon_area(cp), 0.125)
    check("SH clip fully outside is empty", float(len(clip_polygon(sq, [(np.array([1.0, 0, 0]), 2.0)]))), 0.0)

    # 6. Stage-level: input A (center / pivot left), input B (pair) give the
    #    same rig and the same answer for the same objects.
    try:
        stage_checks(check)
    except ImportError:
        print("pxr not importable: stage checks skipped")

    if fails:
        print("%d FAILED" % len(fails))
        return 1
    print("all ok")
    return 0


def stage_checks(check):
    from pxr import Usd, UsdGeom, Gf, Vt
    f, hap, vap, t, C = 35.0, 36.0, 20.25, 6.5, 600.0

    def add_boxes(stage):
        # a box straddling the left frame edge at depth ~300, one on the right
        for name, cx in (("BoxL", -0.514 * 300), ("BoxR", 0.514 * 250)):
            m = UsdGeom.Mesh.Define(stage, "/World/" + name)
            s = 10.0
            p = [(x, y, z) for x in (-s, s) for y in (-s, s) for z in (-s, s)]
            m.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*q) for q in p]))
            m.CreateFaceVertexCountsAttr([4] * 6)
            m.CreateFaceVertexIndicesAttr([0, 1, 3, 2, 4, 6, 7, 5, 0, 4, 5, 1, 2, 3, 7, 6, 0, 2, 6, 4, 1, 5, 7, 3])
            UsdGeom.Xformable(m).AddTranslateOp().Set(Gf.Vec3d(cx, 5.0, -300.0 if name == "BoxL" else -250.0))

    def cam(stage, path, hoff=0.0):
        c = UsdGeom.Camera.Define(stage, path)
        c.CreateFocalLengthAttr(f)
        c.CreateHorizontalApertureAttr(hap)
        c.CreateVerticalApertureAttr(vap)
        c.CreateHorizontalApertureOffsetAttr(hoff)
        c.CreateClippingRangeAttr(Gf.Vec2f(1.0, 1e5))
        return c

    def rigA(pivot, extra_x, rot=0.0):
        s = Usd.Stage.CreateInMemory()
        UsdGeom.Xform.Define(s, "/World")
        c = cam(s, "/World/Cam")
        xf = UsdGeom.Xformable(c)
        xf.AddTranslateOp().Set(Gf.Vec3d(extra_x, 0, 0))
        p = c.GetPrim()
        p.AddAppliedSchema("StereoCameraAPI")
        from pxr import Sdf
        p.CreateAttribute("stereo:interaxial", Sdf.ValueTypeNames.Float).Set(t)
        p.CreateAttribute("stereo:convergenceDistance", Sdf.ValueTypeNames.Float).Set(C)
        p.CreateAttribute("stereo:pivot", Sdf.ValueTypeNames.Token).Set(pivot)
        add_boxes(s)
        return s

    def rigB():
        s = Usd.Stage.CreateInMemory()
        UsdGeom.Xform.Define(s, "/World")
        UsdGeom.Xform.Define(s, "/World/Rig")
        sh = f * (t / 2) / C
        l = cam(s, "/World/Rig/L", sh)
        l.CreateStereoRoleAttr("left")
        UsdGeom.Xformable(l).AddTranslateOp().Set(Gf.Vec3d(-t / 2, 0, 0))
        r = cam(s, "/World/Rig/R", -sh)
        r.CreateStereoRoleAttr("right")
        UsdGeom.Xformable(r).AddTranslateOp().Set(Gf.Vec3d(t / 2, 0, 0))
        add_boxes(s)
        return s

    def answer(stage):
        rig = find_rig(stage)
        rf = rig_at(rig, Usd.TimeCode(0))
        tw, names = collect_triangles(stage, Usd.TimeCode(0))
        flat = tw.reshape(-1, 3)
        tr = (np.hstack([flat, np.ones((len(flat), 1))]) @ np.linalg.inv(rf.rig_to_world))[:, :3].reshape(-1, 3, 3)
        a, b = rivalry_planes(rf.L, rf.R, rf.C)
        return rf, detect(tr, names, a), detect(tr, names, b)

    rfA, lA, rA = answer(rigA("center", 0.0))
    check("stage A: BoxL violates left only", float(lA[1] == ["/World/BoxL"] and rA[1] == ["/World/BoxR"]), 1.0)
    rfP, lP, rP = answer(rigA("left", -t / 2))   # left eye at -t/2 -> same rig
    check("pivot left: rig centre at +t/2 of prim", float(rfP.rig_to_world[3, 0]), 0.0, 1e-12)
    check("pivot left: same left d_min", lP[0], lA[0], 1e-9)
    check("pivot left: same right d_min", rP[0], rA[0], 1e-9)
    rfB, lB, rB = answer(rigB())
    check("pair: derived interaxial", rfB.t, t, 1e-9)
    check("pair: derived convergence", rfB.C, C, 1e-6)
    check("pair: mode offAxis", float(rfB.mode == "offAxis"), 1.0)
    check("pair: same left d_min", lB[0], lA[0], 1e-6)
    check("pair: same right d_min", rB[0], rA[0], 1e-6)

    # PointInstancer: 3 instances of a box prototype, instance 1 masked by
    # invisibleIds, the prototype scope invisible (must not matter).
    s = rigA("center", 0.0)
    for n in ("BoxL", "BoxR"):
        s.RemovePrim("/World/" + n)
    pi = UsdGeom.PointInstancer.Define(s, "/World/PI")
    UsdGeom.Scope.Define(s, "/World/PI/Protos").CreateVisibilityAttr("invisible")
    m = UsdGeom.Cube.Define(s, "/World/PI/Protos/Box")
    m.CreateSizeAttr(20.0)
    pi.CreatePrototypesRel().SetTargets(["/World/PI/Protos/Box"])
    pi.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(-0.514 * 300, 5, -300), Gf.Vec3f(-0.514 * 200, 5, -200),
                                          Gf.Vec3f(0.514 * 250, 5, -250)]))
    pi.CreateProtoIndicesAttr(Vt.IntArray([0, 0, 0]))
    pi.CreateInvisibleIdsAttr(Vt.Int64Array([1]))
    rfI, lI, rI = answer(s)
    check("instancer: left = [PI[0]] (PI[1] masked)", float(lI[1] == ["/World/PI[0]"]), 1.0)
    check("instancer: right = [PI[2]]", float(rI[1] == ["/World/PI[2]"]), 1.0)
    check("instancer: same d_min as the meshes", lI[0], lA[0], 1e-9)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", nargs="?")
    ap.add_argument("--camera")
    ap.add_argument("--frames")
    ap.add_argument("--json")
    ap.add_argument("--selftest", action="store_true")
    ap.add_argument("--diag", action="store_true", help="add min clip area per side (for tuning)")
    ap.add_argument("--round", choices=("inner", "outer"), default="inner",
                    help="tubes and balls inscribed (d_min >= exact) or circumscribed (d_min <= exact)")
    a = ap.parse_args(argv)
    global ROUND_MODE
    ROUND_MODE = a.round
    if a.selftest:
        return selftest()
    if not a.stage or not a.json:
        ap.error("STAGE and --json are required")
    try:
        res = run(a.stage, a.camera, a.frames, a.diag)
    except RefError as e:
        print("reference: %s" % e, file=sys.stderr)
        return 2
    with open(a.json, "w") as fh:
        json.dump(res, fh, indent=1)
        fh.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
