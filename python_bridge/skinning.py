"""UsdSkel deformation for the bridge: skinned prims as pxr's UsdSkel draws them.

The bridge does not skin anything itself: every number here comes from pxr's
UsdSkel (`UsdSkel.Cache`, `SkeletonQuery.ComputeSkinningTransforms`,
`BlendShapeQuery`, `SkinningQuery.ComputeSkinnedPoints` /
`ComputeSkinnedTransform`), which applies the geomBindTransform, the joint
influences (constant or per point, with joint-order subsets), and the
skinning method (`classicLinear` or `dualQuaternion`), exactly as
`UsdSkel.BakeSkinning` does.

Data contract (what `SkinnedPrims.deform` returns for a skinned prim):

* The result lives in the **skeleton's space**: the placement that draws it
  uses the Skeleton prim's local-to-world on each frame, not the gprim's own
  transform (UsdSkel ignores the gprim's transform for skinned prims).
* `("rigid", matrices [F,4,4] or [4,4])`: the prim is rigidly bound (one
  joint, constant influence, no blend shapes); its own local geometry
  travels by this transform (row-vector layout), so nothing is sent per
  frame beyond one matrix.
* `("points", SkinnedFrames)`: the deformed points of a PointBased prim,
  one [n,3] array per frame as it is iterated (blend shapes and inbetweens
  first, then skinning). Frames are computed one at a time, so a caller
  that streams them holds one frame, not the whole range.

UsdSkel skins on the stage only: an instance prototype is not a SkelRoot
and its prims bind to nothing. So an instance with a SkelRoot at or below
it is read through instance proxies (`SceneReader.expand_instance`), each
instance skinned on its own; a SkelRoot that is an instance or an instance
proxy is populated with `Usd.TraverseInstanceProxies`. A point instancer's
prototypes are stage prims: what UsdSkel skins there is skinned, relative
to the prototype's root (`SceneReader.add_gprim`).
"""
import numpy as np

from pxr import Usd, UsdGeom, UsdSkel, Vt

import workers


class SkinnedPrims:
    """The skinning targets under every SkelRoot the traversal meets."""

    def __init__(self, times):
        self.times = times
        self.cache = UsdSkel.Cache()
        # prim path -> (SkeletonQuery, SkinningQuery, Skeleton prim)
        self.targets = {}

    def add_root(self, root_prim):
        """Registers the skinned prims of one SkelRoot (called as the
        traversal enters it, before its descendants)."""
        root = UsdSkel.Root(root_prim)
        predicate = Usd.PrimDefaultPredicate
        if root_prim.IsInstance() or root_prim.IsInstanceProxy():
            predicate = Usd.TraverseInstanceProxies(predicate)
        self.cache.Populate(root, predicate)
        for binding in self.cache.ComputeSkelBindings(root, predicate):
            skel_query = self.cache.GetSkelQuery(binding.GetSkeleton())
            if not skel_query:
                continue
            # The binding's Skeleton, not the query's prim: for an instance
            # proxy the query is shared and names the prototype's Skeleton,
            # whose transform is not the instance's.
            skeleton = binding.GetSkeleton().GetPrim()
            for query in binding.GetSkinningTargets():
                self.targets[query.GetPrim().GetPath()] = (skel_query, query, skeleton)

    def is_skinned(self, prim):
        return prim.GetPath() in self.targets

    def skeleton_prim(self, prim):
        return self.targets[prim.GetPath()][2]

    def _skinning_transforms(self, skel_query):
        """Per frame, the skeleton's skinning transforms (or None when the
        skeleton cannot compute them on that frame)."""
        return [skel_query.ComputeSkinningTransforms(Usd.TimeCode(t)) for t in self.times]

    def deform(self, prim):
        """See the module docs. `None` when UsdSkel cannot skin the prim (no
        valid influences): it is then read as authored."""
        skel_query, query, _ = self.targets[prim.GetPath()]
        if not query.HasJointInfluences() and not query.HasBlendShapes():
            return None
        xforms = self._skinning_transforms(skel_query)
        if query.IsRigidlyDeformed() and not query.HasBlendShapes():
            mats = []
            for i, t in enumerate(self.times):
                m = query.ComputeSkinnedTransform(xforms[i], Usd.TimeCode(t)) if xforms[i] is not None else None
                if m is None:
                    m = query.GetGeomBindTransform(Usd.TimeCode(t))
                mats.append(np.asarray(m, dtype=np.float64))
            mats = np.array(mats)
            return ("rigid", mats[0] if np.all(mats == mats[0]) else mats)
        if not prim.IsA(UsdGeom.PointBased):
            return None
        return ("points", self._skinned_points(prim, skel_query, query, xforms))

    def _skinned_points(self, prim, skel_query, query, xforms):
        """A `SkinnedFrames`: the deformed points, produced one frame at a
        time as they are read (never all frames at once)."""
        return SkinnedFrames(self, prim, skel_query, query, xforms)


class SkinnedFrames:
    """The skinned points of one prim over the frames, computed lazily:
    iterating yields one f32 [n,3] array per frame (each a fresh array, a
    view of the Vt array UsdSkel wrote, not a copy). `shape` is the rest
    point count's [n, 3] when the rest points do not move (the count is
    then the same on every frame), else None."""

    def __init__(self, owner, prim, skel_query, query, xforms):
        self.times = owner.times
        self.query, self.xforms = query, xforms
        self.points_attr = UsdGeom.PointBased(prim).GetPointsAttr()
        self.blend = _BlendShapes(prim, skel_query, query) if query.HasBlendShapes() else None
        # Rest points that do not move are read on the first frame only (a
        # character's usually).
        self.rest_moves = self.points_attr.ValueMightBeTimeVarying()
        rest = None if self.rest_moves else self.points_attr.Get(Usd.TimeCode(self.times[0]))
        self.shape = (len(rest), 3) if rest is not None else None
        # Constant influences in the skeleton's own joint order are read
        # once and handed to UsdSkel.SkinPoints (the function
        # ComputeSkinnedPoints calls), which would otherwise re-read and
        # check them on every frame (10x the time on a 100k-point mesh).
        self.influences, self.method = None, query.GetSkinningMethod()
        mapper = query.GetJointMapper()
        if query.HasJointInfluences() and (mapper is None or mapper.IsNull() or mapper.IsIdentity()) \
                and not query.GetJointIndicesPrimvar().ValueMightBeTimeVarying() \
                and not query.GetJointWeightsPrimvar().ValueMightBeTimeVarying():
            self.influences = query.ComputeJointInfluences(Usd.TimeCode(self.times[0]))

    def __len__(self):
        return len(self.times)

    def __iter__(self):
        return (self.frame(i) for i in range(len(self.times)))

    def frame(self, i):
        """The deformed points on frame index `i`, f32 [n,3] (a view of the
        Vt array UsdSkel wrote)."""
        query = self.query
        tc = Usd.TimeCode(self.times[i])
        # A fresh Get is a new array sharing pxr's stored value (copy on
        # write): skinning it in place copies it in C++ once, where copying
        # it from Python (Vt.Vec3fArray(pts)) costs about as much as the
        # skinning itself.
        pts = self.points_attr.Get(tc if self.rest_moves else Usd.TimeCode(self.times[0]))
        pts = pts if pts is not None else Vt.Vec3fArray()
        if self.blend is not None:
            self.blend.apply(pts, tc)
        if query.HasJointInfluences() and self.xforms[i] is not None:
            if self.influences is not None:
                UsdSkel.SkinPoints(self.method, query.GetGeomBindTransform(tc), self.xforms[i], self.influences[0],
                                   self.influences[1], query.GetNumInfluencesPerComponent(), pts)
            else:
                query.ComputeSkinnedPoints(self.xforms[i], pts, tc)
        elif query.HasJointInfluences():
            # No skinning transforms on this frame: UsdSkel leaves the
            # points in their geomBind pose.
            pts = Vt.Vec3fArray.FromNumpy(_transform(np.asarray(pts), query.GetGeomBindTransform(tc)))
        return np.asarray(pts, dtype=np.float32).reshape(-1, 3)

    def blocks(self, start, per_block):
        """Frames `start ..` as consecutive f32 [c, n, 3] blocks of
        `per_block` frames (the last may be shorter), in order; needs
        `shape` (a fixed point count). The blocks are skinned by this
        process and forked workers, whichever is free (`workers.in_order`), each by
        pxr's UsdSkel as `frame` does: the binding holds the GIL and runs
        on one core, so processes are what spread it. A block is valid
        until the next is asked for (a worker's is a view of its shared
        slot): the caller sends each on before the next."""
        n = self.shape[0]
        firsts = range(start, len(self.times), per_block)

        def block(j):
            frames = range(firsts[j], min(firsts[j] + per_block, len(self.times)))
            out = np.empty((len(frames), n, 3), dtype=np.float32)
            for k, i in enumerate(frames):
                out[k] = self.frame(i)
            return out
        return workers.in_order(block, len(firsts), borrowed=True)


class _BlendShapes:
    """A mesh's blend shapes and inbetweens, driven by the skeleton's
    animation (weights remapped from the animation's order to the mesh's)."""

    def __init__(self, prim, skel_query, query):
        self.query = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(prim))
        self.anim = skel_query.GetAnimQuery()
        self.mapper = query.GetBlendShapeMapper()
        self.count = len(query.GetBlendShapeOrder() or [])
        self.point_indices = self.query.ComputeBlendShapePointIndices()
        self.offsets = self.query.ComputeSubShapePointOffsets()

    def apply(self, points, tc):
        if not self.anim:
            return
        weights = self.anim.ComputeBlendShapeWeights(tc)
        if weights is None:
            return
        if self.mapper is not None and not self.mapper.IsNull():
            weights = self.mapper.Remap(weights, Vt.FloatArray(self.count))
        sub_weights, shape_indices, sub_indices = self.query.ComputeSubShapeWeights(weights)
        self.query.ComputeDeformedPoints(sub_weights, shape_indices, sub_indices,
                                         self.point_indices, self.offsets, points)


def _transform(points, matrix):
    """Row-vector points times a 4x4 row-vector matrix."""
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return (p @ m[:3, :3] + m[3, :3]).astype(np.float32)
