"""World bounds of a shot's own set, per prim over the frame range (the
`world_bounds` request of PROTOCOL.md), for `usdstereo city` to keep out of.

pxr's `UsdGeom.BBoxCache` does the work (purposes default and render, through
references, payloads, native instancing and animation); point instancers
give one box per instance (`ComputePointInstanceWorldBounds`) and a UsdSkel
`SkelRoot` one box per frame that also holds its skinned extent (the
extent plugins skin the points; the meshes' own extents are the rest pose).
Curves, points and NURBS are measured by the closed meshes detection counts
them as (`drawn.triangles`: round tubes of their widths along the evaluated
curve, spheres, control hulls), joined with pxr's own bound: a catmullRom
curve can leave its control points' box, which is all pxr's extent covers.
Boxes are world-axis-aligned; identical boxes of a prim on several frames
are sent once. This module knows nothing of stereo or of cities: it measures
what is on the stage.

Called from the bridge's main loop with the bridge module itself (`bridge`),
whose stage opening, frame list and error type it shares.
"""

import time

import numpy as np

import drawn
import protocol

from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel

PURPOSES = [UsdGeom.Tokens.default_, UsdGeom.Tokens.render]


class _Frames:
    """One BBoxCache per frame, made when first needed."""

    def __init__(self, times):
        self.times = times
        self.caches = [None] * len(times)

    def cache(self, i):
        if self.caches[i] is None:
            self.caches[i] = UsdGeom.BBoxCache(Usd.TimeCode(self.times[i]), PURPOSES, useExtentsHint=False)
        return self.caches[i]


def _aligned(bbox):
    """A BBox3d's world-aligned range as (min, max), or None when empty."""
    r = bbox.ComputeAlignedRange()
    if r.IsEmpty():
        return None
    return tuple(r.GetMin()) + tuple(r.GetMax())


def _might_vary(prim, memo):
    """True when the prim's world bound can change over time: an animated
    transform or visibility on it or an ancestor, or any animated attribute
    of its own (points, extent, size, ...)."""
    path = prim.GetPath()
    if path in memo:
        return memo[path]
    if prim.IsPseudoRoot():
        return False
    own = False
    if prim.IsA(UsdGeom.Xformable) and UsdGeom.Xformable(prim).TransformMightBeTimeVarying():
        own = True
    elif prim.IsA(UsdGeom.Imageable) and UsdGeom.Imageable(prim).GetVisibilityAttr().ValueMightBeTimeVarying():
        own = True
    v = own or _might_vary(prim.GetParent(), memo)
    memo[path] = v
    return v


def _attributes_vary(prim):
    return any(a.ValueMightBeTimeVarying() for a in prim.GetAttributes())


def _visible(prim, t):
    return UsdGeom.Imageable(prim).ComputeVisibility(Usd.TimeCode(t)) != UsdGeom.Tokens.invisible


def _skel_box(frames, prim, i):
    """A SkelRoot on frame i: its descendants' bounds and its skinned extent."""
    t = Usd.TimeCode(frames.times[i])
    box = frames.cache(i).ComputeWorldBound(prim)
    extent = UsdGeom.Boundable.ComputeExtentFromPlugins(UsdGeom.Boundable(prim), t)
    if extent is not None and len(extent) == 2:
        xf = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t)
        skinned = Gf.BBox3d(Gf.Range3d(Gf.Vec3d(*extent[0]), Gf.Vec3d(*extent[1])), xf)
        box = Gf.BBox3d.Combine(box, skinned)
    return _aligned(box)


def _drawn_box(frames, prim, i):
    """A curve, points or NURBS prim on frame i: pxr's bound joined with the
    box of the mesh detection counts it as."""
    t = Usd.TimeCode(frames.times[i])
    box = _aligned(frames.cache(i).ComputeWorldBound(prim))
    got = drawn.triangles(prim, t)
    if got is None or len(got[1]) == 0:
        return box
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t), dtype=np.float64)
    world = got[0].astype(np.float64) @ m[:3, :3] + m[3, :3]
    lo, hi = world.min(axis=0), world.max(axis=0)
    if box is not None:
        lo, hi = np.minimum(lo, box[:3]), np.maximum(hi, box[3:])
    return tuple(float(v) for v in lo) + tuple(float(v) for v in hi)


class _Collector:
    def __init__(self, bridge, stage, times, exclude):
        self.bridge, self.stage = bridge, stage
        self.frames = _Frames(times)
        self.exclude = [Sdf.Path(e) for e in exclude]
        self.memo = {}
        self.paths, self.kinds, self.rows, self.boxes = [], [], [], []

    def add(self, path, kind, boxes):
        seen = set()
        for b in boxes:
            if b is None or b in seen:
                continue
            seen.add(b)
            self.rows.append(len(self.paths))
            self.boxes.append(b)
        if seen:
            self.paths.append(path)
            self.kinds.append(kind)

    def per_frame(self, prim, varies, box_at):
        """box_at(i) on the frames the prim is visible (once when it is static)."""
        frames = range(len(self.frames.times)) if varies else [0]
        return [box_at(i) for i in frames if _visible(prim, self.frames.times[i])]

    def gprims(self):
        it = iter(Usd.PrimRange(self.stage.GetPseudoRoot(), Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
        for prim in it:
            path = prim.GetPath()
            if self.bridge.is_generated(prim) or any(path.HasPrefix(e) for e in self.exclude):
                it.PruneChildren()
                continue
            if not prim.IsA(UsdGeom.Imageable):
                continue
            if UsdGeom.Imageable(prim).ComputePurpose() not in PURPOSES:
                it.PruneChildren()
                continue
            if prim.IsA(UsdSkel.Root):
                it.PruneChildren()
                self.add(str(path), "skel", self.per_frame(prim, True, lambda i: _skel_box(self.frames, prim, i)))
            elif prim.IsA(UsdGeom.PointInstancer):
                it.PruneChildren()
                self.instancer(prim)
            elif drawn.draws_as_triangles(prim):
                varies = _might_vary(prim, self.memo) or _attributes_vary(prim)
                self.add(str(path), "gprim", self.per_frame(prim, varies, lambda i: _drawn_box(self.frames, prim, i)))
            elif prim.IsA(UsdGeom.Gprim):
                varies = _might_vary(prim, self.memo) or _attributes_vary(prim)
                self.add(str(path), "gprim", self.per_frame(prim, varies, lambda i: _aligned(self.frames.cache(i).ComputeWorldBound(prim))))

    def instancer(self, prim):
        pi = UsdGeom.PointInstancer(prim)
        varies = _might_vary(prim, self.memo) or _attributes_vary(prim)
        per_instance = {}
        for i in (range(len(self.frames.times)) if varies else [0]):
            t = self.frames.times[i]
            if not _visible(prim, t):
                continue
            # Instances by index (what ComputePointInstanceWorldBounds takes).
            ids = list(range(len(pi.GetProtoIndicesAttr().Get(Usd.TimeCode(t)) or [])))
            boxes = self.frames.cache(i).ComputePointInstanceWorldBounds(pi, ids) if ids else []
            for j, b in zip(ids, boxes):
                per_instance.setdefault(j, []).append(_aligned(b))
        for j in sorted(per_instance):
            self.add(f"{prim.GetPath()}[{j}]", "instance", per_instance[j])

    def keep_out(self, paths, stage_path):
        for p in paths:
            prim = self.stage.GetPrimAtPath(p) if Sdf.Path.IsValidPathString(p) else None
            if not prim:
                raise self.bridge.BridgeError("geometry", f"--keep-out {p}: no such prim in {stage_path}")
            boxes = [_aligned(self.frames.cache(i).ComputeWorldBound(prim)) for i in range(len(self.frames.times))]
            if all(b is None for b in boxes):
                raise self.bridge.BridgeError("geometry", f"--keep-out {p}: the prim has no geometry to keep out of (no bounds of purpose default or render) in {stage_path}")
            self.add(p, "keep_out", boxes)


def world_bounds(out, request, bridge):
    t0 = time.perf_counter()
    path = request["stage"]
    stage = bridge.open_stage(path)
    times = bridge.frame_list(stage, path, request.get("frames"))
    c = _Collector(bridge, stage, times, request.get("exclude") or [])
    if request.get("set", True):
        c.gprims()
    c.keep_out(request.get("keep_out") or [], path)
    w = protocol.Writer()
    boxes = np.asarray(c.boxes, dtype=np.float64).reshape(-1, 6)
    w.send(out, {"type": "world_bounds", "paths": c.paths, "kinds": c.kinds,
                 "prim": w.blob(np.asarray(c.rows, dtype=np.uint32), "u32"), "boxes": w.blob(boxes, "f64")})
    protocol.send(out, {"type": "done", "stats": {"prims": len(c.paths), "boxes": len(c.boxes), "frames": len(times),
                                                  "seconds": time.perf_counter() - t0}})
