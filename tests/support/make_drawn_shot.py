#!/usr/bin/env python3
"""Builds shots of what a renderer draws beyond static polygon meshes, for
the integration tests of issue 13 (`tests/integration/drawn.rs`).

    make_drawn_shot.py OUT.usda [--parts skel,fx,curves,points,shapes,nurbs,subdiv,crowd,clips,props,herd,grass] [--frames N]

One off-axis stereo camera at the origin looking down -Z (metres,
convergence 6 m, interaxial 0.065 m, 35 mm lens on a 36 mm aperture), so
the left frame edge at depth d is at x = -d * 18/35. Every part straddles
the left edge in front of the screen on some frames (a window violation)
and moves so that its nearest violating point changes frame by frame:

- skel: a SkelRoot with a 3-joint skeleton and an animation, a skinned
  column with classicLinear skinning and one blend shape with an inbetween,
  a second column with dualQuaternion skinning and a joint-order subset,
  a third with dualQuaternion skinning in the skeleton's order, and a cube
  rigidly bound to the last joint.
- fx: a mesh whose point count and topology change every frame (a growing
  fan of triangles).
- curves: BasisCurves of every type and basis (linear, bezier, bspline,
  catmullRom) and wrap, with constant, varying and vertex widths.
- points: Points with vertex widths, and an animated point count.
- shapes: a Sphere whose radius is animated.
- nurbs: a NurbsPatch and a NurbsCurves.
- subdiv: a catmullClark cube cage.
- crowd (only when asked for): the skel character drawn by instances
  only, one that is the SkelRoot and one nested two instances deep.
- clips (only when asked for): the fx fan read from value clips, one
  layer a frame beside OUT, as FX caches are written: a clip set on the
  mesh itself (whose points and topology no layer of the shot holds), and
  one on a group above a second mesh (clipPrimPath), whose clips also
  animate its visibility (hidden on the second frame).
- props (only when asked for): 6,400 boxes of 12 triangles, static, in
  rows from 1.5 m to 3.9 m deep, each row from 0.1 m outside the left
  frame edge to 1.5 m inside it (a set of small props: more triangles
  than the tool detects in one batch as they arrive).
- herd (only when asked for): the skel character drawn by a
  PointInstancer only, through a prototype of plain prims (twice) and
  one that is an instance of it (once).
- grass (only when asked for): a BasisCurves of 40 linear blades 6 mm
  wide and a Points of 200 grains of sand 3 mm wide, at the left edge
  2 m deep, drifting: thin enough that their tubes and balls are made of
  coarser polytopes (`python_bridge/drawn.py`, TUBE_OUTSIDE_M).
"""
import argparse
import math

from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

EDGE = 18.0 / 35.0  # |x| / depth of the frame edges


def camera(stage, frames):
    cam = UsdGeom.Camera.Define(stage, "/World/StereoCam")
    prim = cam.GetPrim()
    prim.SetMetadata("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["StereoCameraAPI"]))
    cam.GetFocalLengthAttr().Set(35.0)
    cam.GetHorizontalApertureAttr().Set(36.0)
    cam.GetVerticalApertureAttr().Set(20.25)
    cam.GetClippingRangeAttr().Set(Gf.Vec2f(0.1, 1000.0))
    prim.CreateAttribute("stereo:interaxial", Sdf.ValueTypeNames.Float).Set(0.065)
    prim.CreateAttribute("stereo:convergenceDistance", Sdf.ValueTypeNames.Float).Set(6.0)
    prim.CreateAttribute("stereo:convergenceMode", Sdf.ValueTypeNames.Token, variability=Sdf.VariabilityUniform).Set("offAxis")
    prim.CreateAttribute("stereo:screenWidth", Sdf.ValueTypeNames.Float).Set(10.0)
    prim.CreateAttribute("stereo:maxPositiveParallax", Sdf.ValueTypeNames.Float).Set(0.065)


def at_edge(depth, inset=0.0):
    """A point on the left frame edge at `depth` (moved right by inset)."""
    return Gf.Vec3d(-depth * EDGE + inset, 0.0, -depth)


def xform(stage, path, translate):
    x = UsdGeom.Xform.Define(stage, path)
    x.AddTranslateOp().Set(translate)
    return x


def skel(stage, frames):
    root_xf = xform(stage, "/World/Char", at_edge(3.0, 0.1) + Gf.Vec3d(0, -0.8, 0))
    root = UsdSkel.Root.Define(stage, "/World/Char/Root")
    skel = UsdSkel.Skeleton.Define(stage, "/World/Char/Root/Skel")
    UsdGeom.Xformable(skel).AddRotateYOp().Set(10.0)
    joints = ["hip", "hip/spine", "hip/spine/head"]
    skel.GetJointsAttr().Set(joints)

    def tr(y):
        return Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, y, 0))
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray([tr(0), tr(0.5), tr(1.0)]))
    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray([tr(0), tr(0.5), tr(0.5)]))
    anim = UsdSkel.Animation.Define(stage, "/World/Char/Root/Skel/Anim")
    anim.GetJointsAttr().Set(joints)
    anim.GetBlendShapesAttr().Set(["bulge"])
    for f in frames:
        k = f - frames[0]
        bend = Gf.Quatf(Gf.Rotation(Gf.Vec3d(0, 0, 1), 25.0 * k).GetQuat())
        twist = Gf.Quatf(Gf.Rotation(Gf.Vec3d(0, 1, 0), 40.0 * k).GetQuat())
        anim.GetTranslationsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(0.05 * k, 0, 0.1 * k), Gf.Vec3f(0, 0.5, 0), Gf.Vec3f(0, 0.5, 0)]), f)
        anim.GetRotationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1), bend, bend * twist]), f)
        anim.GetScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1)] * 3), f)
        anim.GetBlendShapeWeightsAttr().Set(Vt.FloatArray([min(1.0, 0.35 * k)]), f)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    def column(path, x, method, subset):
        mesh = UsdGeom.Mesh.Define(stage, path)
        rings = 7
        pts = []
        for r in range(rings):
            y = 1.5 * r / (rings - 1)
            for k in range(8):
                a = 2 * math.pi * k / 8
                pts.append(Gf.Vec3f(x + 0.15 * math.cos(a), y, 0.15 * math.sin(a)))
        counts, idx = [], []
        for r in range(rings - 1):
            for k in range(8):
                a, b = r * 8 + k, r * 8 + (k + 1) % 8
                counts.append(4)
                idx += [a, b, b + 8, a + 8]
        mesh.GetPointsAttr().Set(Vt.Vec3fArray(pts))
        mesh.GetFaceVertexCountsAttr().Set(counts)
        mesh.GetFaceVertexIndicesAttr().Set(idx)
        b = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
        b.CreateSkeletonRel().SetTargets([skel.GetPath()])
        if subset:
            b.CreateJointsAttr().Set(["hip/spine/head", "hip/spine"])  # a subset, in its own order
        ji, jw = [], []
        for r in range(rings):
            y = 1.5 * r / (rings - 1)
            for _ in range(8):
                if subset:
                    ji += [0, 1]
                    jw += [min(1.0, y / 1.5), 1.0 - min(1.0, y / 1.5)]
                else:
                    j = min(2, int(y / 0.5))
                    ji += [j, max(0, j - 1)]
                    jw += [0.75, 0.25]
        b.CreateJointIndicesPrimvar(False, 2).Set(ji)
        b.CreateJointWeightsPrimvar(False, 2).Set(jw)
        b.CreateGeomBindTransformAttr().Set(Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 0.02, 0)))
        b.CreateSkinningMethodAttr().Set(method)
        return mesh, b

    body, binding = column("/World/Char/Root/Body", 0.0, "classicLinear", False)
    shape = UsdSkel.BlendShape.Define(stage, "/World/Char/Root/Body/bulge")
    shape.GetOffsetsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(-0.4, 0, 0.2)] * 8))
    shape.GetPointIndicesAttr().Set(Vt.IntArray(list(range(24, 32))))
    half = shape.CreateInbetween("half")
    half.SetWeight(0.5)
    half.GetAttr().Set(Vt.Vec3fArray([Gf.Vec3f(-0.1, 0, 0.3)] * 8))
    binding.CreateBlendShapesAttr().Set(["bulge"])
    binding.CreateBlendShapeTargetsRel().SetTargets([shape.GetPath()])
    column("/World/Char/Root/Arm", 0.4, "dualQuaternion", True)
    column("/World/Char/Root/Leg", -0.4, "dualQuaternion", False)
    hat = UsdGeom.Cube.Define(stage, "/World/Char/Root/Hat")
    hat.GetSizeAttr().Set(0.3)
    hb = UsdSkel.BindingAPI.Apply(hat.GetPrim())
    hb.CreateSkeletonRel().SetTargets([skel.GetPath()])
    hb.CreateJointIndicesPrimvar(True, 1).Set([2])
    hb.CreateJointWeightsPrimvar(True, 1).Set([1.0])
    hb.CreateGeomBindTransformAttr().Set(Gf.Matrix4d().SetTranslate(Gf.Vec3d(-0.2, 1.2, 0)))
    del root, root_xf


def crowd(stage, frames):
    """The skel character as instances only (its own prims made a class,
    drawn by nothing): /World/CrowdA, an instance that is the SkelRoot,
    where the character stood; /World/CrowdB, an instance of a group whose
    child is an instance of the whole character, 0.3 m right and 0.5 m
    back (a SkelRoot below a nested instance)."""
    skel(stage, frames)
    char = stage.GetPrimAtPath("/World/Char")
    char.SetSpecifier(Sdf.SpecifierClass)
    a = stage.DefinePrim("/World/CrowdA")  # typeless here: the SkelRoot it references gives its type
    UsdGeom.Xformable(a).AddTranslateOp().Set(at_edge(3.0, 0.1) + Gf.Vec3d(0, -0.8, 0))
    a.GetReferences().AddInternalReference("/World/Char/Root")
    a.SetInstanceable(True)
    stage.CreateClassPrim("/World/Group")
    inner = stage.DefinePrim("/World/Group/Char")
    inner.GetReferences().AddInternalReference("/World/Char")
    inner.SetInstanceable(True)
    b = xform(stage, "/World/CrowdB", Gf.Vec3d(0.3, 0, -0.5)).GetPrim()
    b.GetReferences().AddInternalReference("/World/Group")
    b.SetInstanceable(True)


def herd(stage, frames):
    """The skel character as a PointInstancer's prototypes only (its own
    prims made a class): /World/Herd draws prototype Plain (the character
    referenced as plain prims: a SkelRoot below the prototype root) where
    the character stood and 0.25 m right, 0.3 m up, 0.6 m back; and
    prototype Instanced (an instanceable reference to it: the SkelRoot in
    an instance) 0.2 m left, 0.4 m forward."""
    skel(stage, frames)
    stage.GetPrimAtPath("/World/Char").SetSpecifier(Sdf.SpecifierClass)
    pi = UsdGeom.PointInstancer.Define(stage, "/World/Herd")
    stage.DefinePrim("/World/Herd/Prototypes")
    plain = stage.DefinePrim("/World/Herd/Prototypes/Plain")
    plain.GetReferences().AddInternalReference("/World/Char")
    instanced = stage.DefinePrim("/World/Herd/Prototypes/Instanced")
    instanced.GetReferences().AddInternalReference("/World/Char")
    instanced.SetInstanceable(True)
    pi.CreatePrototypesRel().SetTargets([plain.GetPath(), instanced.GetPath()])
    pi.CreateProtoIndicesAttr().Set([0, 0, 1])
    pi.CreatePositionsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(0.25, 0.3, -0.6), Gf.Vec3f(-0.2, 0, 0.4)]))


def fx(stage, frames):
    xform(stage, "/World/Fx", at_edge(2.5, -0.3))
    mesh = UsdGeom.Mesh.Define(stage, "/World/Fx/Splash")
    for f in frames:
        n = 3 + 2 * int(f - frames[0])  # more triangles every frame
        pts = [Gf.Vec3f(0, 0, 0)]
        for k in range(n + 1):
            a = math.pi * k / n
            pts.append(Gf.Vec3f(0.8 * math.cos(a), 0.8 * math.sin(a), 0.3 * math.sin(3 * a + f)))
        counts = [3] * n
        idx = []
        for k in range(n):
            idx += [0, k + 1, k + 2]
        mesh.GetPointsAttr().Set(Vt.Vec3fArray(pts), f)
        mesh.GetFaceVertexCountsAttr().Set(counts, f)
        mesh.GetFaceVertexIndicesAttr().Set(idx, f)


def fan(mesh, f, k, radius, time):
    """Frame `f`'s fan of the fx part (the k-th frame: 3 + 2k triangles)
    on `mesh`, authored at `time`."""
    n = 3 + 2 * k
    pts = [Gf.Vec3f(0, 0, 0)]
    for j in range(n + 1):
        a = math.pi * j / n
        pts.append(Gf.Vec3f(radius * math.cos(a), radius * math.sin(a), 0.3 * math.sin(3 * a + f)))
    mesh.GetPointsAttr().Set(Vt.Vec3fArray(pts), time)
    mesh.GetFaceVertexCountsAttr().Set([3] * n, time)
    mesh.GetFaceVertexIndicesAttr().Set(sum(([0, j + 1, j + 2] for j in range(n)), []), time)


def clips(stage, frames):
    """The `clips` part: clip layers clip_splash.N.usdc and clip_debris.N.usdc
    beside the stage, one per frame."""
    import os
    here = os.path.dirname(stage.GetRootLayer().realPath)

    def clip_set(prim, name, clip_prim, author):
        paths = []
        for k, f in enumerate(frames):
            rel = f"./clip_{name}.{k + 1}.usdc"
            layer = Usd.Stage.CreateNew(os.path.join(here, rel))
            author(layer, f, k)
            layer.GetRootLayer().Save()
            paths.append(Sdf.AssetPath(rel))
        api = Usd.ClipsAPI(prim)
        api.SetClipAssetPaths(paths)
        api.SetClipPrimPath(clip_prim)
        api.SetClipActive([(f, k) for k, f in enumerate(frames)])
        api.SetClipTimes([(f, f) for f in frames])
    xform(stage, "/World/Clipped", at_edge(2.5, -0.3))
    splash = stage.DefinePrim("/World/Clipped/Splash", "Mesh")  # no attribute of its own
    clip_set(splash, "splash", "/Fx", lambda layer, f, k: fan(UsdGeom.Mesh.Define(layer, "/Fx"), f, k, 0.8, f))
    group = xform(stage, "/World/ClipGroup", at_edge(2.0, -0.2) + Gf.Vec3d(0, -0.6, 0)).GetPrim()
    stage.DefinePrim("/World/ClipGroup/Debris", "Mesh")

    def debris(layer, f, k):
        mesh = UsdGeom.Mesh.Define(layer, "/Group/Debris")
        fan(mesh, f + 1, k, 0.5, f)
        if k == 1:
            mesh.GetVisibilityAttr().Set(UsdGeom.Tokens.invisible, f)
        else:
            mesh.GetVisibilityAttr().Set(UsdGeom.Tokens.inherited, f)
    clip_set(group, "debris", "/Group", debris)


def props(stage, frames):
    """The `props` part (see the module docs)."""
    UsdGeom.Scope.Define(stage, "/World/Props")
    h = 0.008
    corners = [Gf.Vec3f(x, y, z) for z in (-h, h) for y in (-h, h) for x in (-h, h)]
    quads = [0, 2, 3, 1, 4, 5, 7, 6, 0, 1, 5, 4, 2, 6, 7, 3, 0, 4, 6, 2, 1, 3, 7, 5]
    for k in range(6400):
        d = 1.5 + (k // 80) * 0.03
        x = -d * EDGE - 0.1 + (k % 80) * 0.02
        y = ((k * 7) % 11) * 0.03 - 0.15
        m = UsdGeom.Mesh.Define(stage, f"/World/Props/B{k:04d}")
        m.CreatePointsAttr([c + Gf.Vec3f(x, y, -d) for c in corners])
        m.CreateFaceVertexCountsAttr([4] * 6)
        m.CreateFaceVertexIndicesAttr(quads)


def curves(stage, frames):
    xform(stage, "/World/Cables", at_edge(2.0, 0.05))
    specs = [
        ("Linear", "linear", "bezier", "nonperiodic", 4, "constant"),
        ("LinearLoop", "linear", "bezier", "periodic", 5, "vertex"),
        ("Bezier", "cubic", "bezier", "nonperiodic", 7, "vertex"),
        ("BezierLoop", "cubic", "bezier", "periodic", 6, "varying"),
        ("Bspline", "cubic", "bspline", "nonperiodic", 6, "varying"),
        ("BsplinePinned", "cubic", "bspline", "pinned", 5, "vertex"),
        ("CatmullRom", "cubic", "catmullRom", "nonperiodic", 6, "vertex"),
        ("CatmullRomPinned", "cubic", "catmullRom", "pinned", 5, "constant"),
        ("CatmullRomLoop", "cubic", "catmullRom", "periodic", 5, "uniform"),
    ]
    for i, (name, kind, basis, wrap, n, interp) in enumerate(specs):
        c = UsdGeom.BasisCurves.Define(stage, f"/World/Cables/{name}")
        c.GetTypeAttr().Set(kind)
        c.GetBasisAttr().Set(basis)
        c.GetWrapAttr().Set(wrap)
        c.GetCurveVertexCountsAttr().Set([n])
        y = 0.12 * (i - 4)
        for f in frames:
            k = f - frames[0]
            pts = [Gf.Vec3f(-0.4 + 0.2 * j + 0.03 * k, y + 0.15 * math.sin(j + k), -0.25 * math.cos(1.3 * j) - 0.05 * k) for j in range(n)]
            c.GetPointsAttr().Set(Vt.Vec3fArray(pts), f)
        segs = {"linear": {"nonperiodic": n - 1, "periodic": n}}.get(kind, {}).get(wrap)
        if segs is None:
            segs = c.ComputeSegmentCounts(Usd.TimeCode(frames[0]))[0] if hasattr(c, "ComputeSegmentCounts") else n
        count = {"constant": 1, "uniform": 1, "vertex": n,
                 "varying": c.ComputeVaryingDataSize(Usd.TimeCode(frames[0]))}[interp]
        c.GetWidthsAttr().Set(Vt.FloatArray([0.04 + 0.02 * (j % 3) for j in range(count)]))
        c.SetWidthsInterpolation(interp)


def points(stage, frames):
    xform(stage, "/World/Spray", at_edge(2.2, 0.0))
    p = UsdGeom.Points.Define(stage, "/World/Spray/Drops")
    for f in frames:
        k = int(f - frames[0])
        n = 5 + k
        pts = [Gf.Vec3f(-0.2 + 0.1 * j, 0.1 * math.sin(j + k), -0.1 * j - 0.05 * k) for j in range(n)]
        p.GetPointsAttr().Set(Vt.Vec3fArray(pts), f)
        p.GetWidthsAttr().Set(Vt.FloatArray([0.05 + 0.01 * j for j in range(n)]), f)
    p.SetWidthsInterpolation("vertex")


GRAINS = 200


def grass(stage, frames):
    xform(stage, "/World/Lawn", at_edge(2.0, 0.0))
    blades = UsdGeom.BasisCurves.Define(stage, "/World/Lawn/Blades")
    blades.GetTypeAttr().Set("linear")
    n, k = 40, 6
    blades.GetCurveVertexCountsAttr().Set([k] * n)
    blades.GetWidthsAttr().Set([0.006])
    blades.SetWidthsInterpolation("constant")
    sand = UsdGeom.Points.Define(stage, "/World/Lawn/Sand")
    sand.GetWidthsAttr().Set([0.003])
    sand.SetWidthsInterpolation("constant")
    for f in frames:
        drift = 0.02 * (f - frames[0])
        pts = [Gf.Vec3f(-0.3 + 0.015 * b + 0.01 * j + drift, -0.6 + 0.05 * j, -0.4 + 0.8 * ((b * 37) % n) / n) for b in range(n) for j in range(k)]
        blades.GetPointsAttr().Set(Vt.Vec3fArray(pts), f)
        grains = [Gf.Vec3f(-0.3 + 0.6 * ((g * 7) % 97) / 97 + drift, -0.5 + 1.0 * ((g * 13) % 89) / 89, -0.4 + 0.8 * g / GRAINS) for g in range(GRAINS)]
        sand.GetPointsAttr().Set(Vt.Vec3fArray(grains), f)


def shapes(stage, frames):
    xform(stage, "/World/Balloon", at_edge(3.5, 0.2) + Gf.Vec3d(0, -1.0, 0))
    s = UsdGeom.Sphere.Define(stage, "/World/Balloon/Ball")
    for f in frames:
        s.GetRadiusAttr().Set(0.2 + 0.1 * (f - frames[0]), f)


def nurbs(stage, frames):
    xform(stage, "/World/Sheet", at_edge(2.8, 0.05) + Gf.Vec3d(0, 1.0, 0))
    patch = UsdGeom.NurbsPatch.Define(stage, "/World/Sheet/Patch")
    nu = nv = 4
    pts = [Gf.Vec3f(-0.3 + 0.2 * i, -0.3 + 0.2 * j, 0.1 * math.sin(i + j)) for j in range(nv) for i in range(nu)]
    patch.GetPointsAttr().Set(Vt.Vec3fArray(pts))
    patch.GetUVertexCountAttr().Set(nu)
    patch.GetVVertexCountAttr().Set(nv)
    patch.GetUOrderAttr().Set(4)
    patch.GetVOrderAttr().Set(4)
    patch.GetUKnotsAttr().Set([0, 0, 0, 0, 1, 1, 1, 1])
    patch.GetVKnotsAttr().Set([0, 0, 0, 0, 1, 1, 1, 1])
    c = UsdGeom.NurbsCurves.Define(stage, "/World/Sheet/Wire")
    c.GetCurveVertexCountsAttr().Set([5])
    c.GetOrderAttr().Set([4])
    c.GetKnotsAttr().Set([0, 0, 0, 0, 0.5, 1, 1, 1, 1])
    c.GetPointsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(-0.3 + 0.15 * j, -0.5, 0.1 * j) for j in range(5)]))
    c.GetWidthsAttr().Set([0.03])
    c.SetWidthsInterpolation("constant")


def subdiv(stage, frames):
    xform(stage, "/World/Crate", at_edge(3.2, 0.1) + Gf.Vec3d(0, 0.5, 0))
    m = UsdGeom.Mesh.Define(stage, "/World/Crate/Cage")
    m.GetSubdivisionSchemeAttr().Set("catmullClark")
    s = 0.3
    m.GetPointsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(x, y, z) for z in (-s, s) for y in (-s, s) for x in (-s, s)]))
    m.GetFaceVertexCountsAttr().Set([4] * 6)
    m.GetFaceVertexIndicesAttr().Set([0, 2, 3, 1, 4, 5, 7, 6, 0, 1, 5, 4, 2, 6, 7, 3, 0, 4, 6, 2, 1, 3, 7, 5])


PARTS = {"skel": skel, "fx": fx, "curves": curves, "points": points, "shapes": shapes, "nurbs": nurbs, "subdiv": subdiv}
# Not in the default: the skel part again, instanced, the fx part as value
# clips, and a set of small props.
PARTS_ALSO = {"crowd": crowd, "clips": clips, "props": props, "herd": herd, "grass": grass}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--frames", type=int, default=4)
    a = ap.parse_args()
    stage = Usd.Stage.CreateNew(a.out)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    frames = [float(f) for f in range(1, a.frames + 1)]
    stage.SetStartTimeCode(frames[0])
    stage.SetEndTimeCode(frames[-1])
    stage.SetTimeCodesPerSecond(24)
    stage.SetFramesPerSecond(24)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    camera(stage, frames)
    for part in filter(None, a.parts.split(",")):
        {**PARTS, **PARTS_ALSO}[part](stage, frames)
    stage.GetRootLayer().Save()


if __name__ == "__main__":
    main()
