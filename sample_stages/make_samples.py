#!/usr/bin/env python3
"""Write usdstereo's sample shots (deterministic, re-runnable).

    .venv/bin/python sample_stages/make_samples.py [OUTDIR]

OUTDIR defaults to this file's folder.  Shots:

street_offaxis.usda
    Y-up, centimetres (metersPerUnit 0.01), frames 1001-1048 @ 24 fps.  An
    off-axis StereoCameraAPI rig /World/StereoCam dollies down a narrow street
    with animated interaxial (6.5 -> 5 cm) and convergence (600 -> 800 cm).
    Buildings (box and gable-ended meshes: pentagons, triangles), lamp posts,
    a parked van, a passing truck (animated transform), native instances of
    assets/bench.usda, a PointInstancer of assets/bollard.usda, and trap prims
    that sit in the rivalry zone but must be ignored: guide purpose, proxy
    purpose, invisible (own and inherited), and one with animated visibility.

pair_zup.usda
    Z-up, metres, frames 1-24.  The stereo camera is a left/right Camera pair
    under /World/Rig (screen attributes on the rig Xform), off-axis by
    horizontalApertureOffset, animated interaxial and convergence.  The rig
    looks along world +Y (cameras rotated 90 degrees about X).  A cyclist
    with animated points and posts along a country road.

toein_rig.usda
    Y-up, metres, frames 1-24.  A StereoCameraAPI rig with convergenceMode
    toeIn, pans across a courtyard: columns violate on the left on some
    frames and on the right on others.

instancing.usda
    Y-up, metres, frames 1-12.  Nested native instancing (an instanceable
    shelf asset whose prototype holds instanceable crates), a PointInstancer
    of 64 crates, a payload, and a variant set whose selection swaps the
    geometry in the rivalry zone.  The rig camera has stereo:pivot "left":
    the camera prim is the left eye.

Assets are written to OUTDIR/assets/.
"""

import math
import os
import sys

from pxr import Gf, Kind, Sdf, Usd, UsdGeom, Vt

HERE = os.path.dirname(os.path.abspath(__file__))

# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------


def new_stage(path, up, mpu, start, end, fps=24.0):
    if os.path.exists(path):
        os.remove(path)
    layer = Sdf.Layer.CreateNew(path)
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, up)
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    if start is not None:
        stage.SetStartTimeCode(start)
        stage.SetEndTimeCode(end)
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
    return stage


def xform(stage, path, translate=None, rotate=None, kind=None):
    x = UsdGeom.Xform.Define(stage, path)
    if translate is not None:
        x.AddTranslateOp().Set(Gf.Vec3d(*translate))
    if rotate is not None:
        x.AddRotateXYZOp().Set(Gf.Vec3f(*rotate))
    if kind:
        Usd.ModelAPI(x.GetPrim()).SetKind(kind)
    return x


def _extent(points):
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    zs = [p[2] for p in points]
    return Vt.Vec3fArray([Gf.Vec3f(min(xs), min(ys), min(zs)), Gf.Vec3f(max(xs), max(ys), max(zs))])


def mesh(stage, path, points, counts, indices, color, translate=None, rotate=None,
         subdiv="none"):
    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(*p) for p in points]))
    m.CreateFaceVertexCountsAttr(Vt.IntArray(list(counts)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray(list(indices)))
    m.CreateExtentAttr(_extent(points))
    m.CreateSubdivisionSchemeAttr(subdiv)
    m.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*color)]))
    if translate is not None:
        m.AddTranslateOp().Set(Gf.Vec3d(*translate))
    if rotate is not None:
        m.AddRotateXYZOp().Set(Gf.Vec3f(*rotate))
    return m


def box_geo(lo, hi):
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    pts = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
           (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    # outward-facing quads (right-handed)
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (3, 7, 6, 2), (0, 4, 7, 3), (1, 2, 6, 5)]
    return pts, [4] * 6, [i for f in faces for i in f]


def box(stage, path, lo, hi, color, **kw):
    p, c, i = box_geo(lo, hi)
    return mesh(stage, path, p, c, i, color, **kw)


def gable_geo(x0, x1, z0, z1, h, ridge):
    """A house: box footprint [x0,x1]x[z0,z1], walls h high, ridge along Z at
    height h + ridge.  Gable ends are pentagons; roof slopes are quads."""
    xm = 0.5 * (x0 + x1)
    pts = [(x0, 0, z0), (x1, 0, z0), (x1, h, z0), (xm, h + ridge, z0), (x0, h, z0),
           (x0, 0, z1), (x1, 0, z1), (x1, h, z1), (xm, h + ridge, z1), (x0, h, z1)]
    faces = [
        (0, 4, 3, 2, 1),          # gable end z0 (pentagon)
        (5, 6, 7, 8, 9),          # gable end z1 (pentagon)
        (0, 1, 6, 5),             # floor
        (1, 2, 7, 6),             # wall x1
        (0, 5, 9, 4),             # wall x0
        (2, 3, 8, 7),             # roof slope x1
        (4, 9, 8, 3),             # roof slope x0
    ]
    return pts, [len(f) for f in faces], [i for f in faces for i in f]


def prism_geo(radius, y0, y1, sides=8, x=0.0, z=0.0):
    """Vertical prism with n-gon caps (non-quad polygons)."""
    pts = []
    for y in (y0, y1):
        for k in range(sides):
            a = 2 * math.pi * k / sides
            pts.append((x + radius * math.cos(a), y, z + radius * math.sin(a)))
    faces = [tuple(range(sides - 1, -1, -1)), tuple(range(sides, 2 * sides))]
    for k in range(sides):
        k1 = (k + 1) % sides
        faces.append((k, k1, sides + k1, sides + k))
    return pts, [len(f) for f in faces], [i for f in faces for i in f]


def merge(*geos):
    P, C, I = [], [], []
    for p, c, i in geos:
        off = len(P)
        P += list(p)
        C += list(c)
        I += [j + off for j in i]
    return P, C, I


def stereo_rig_camera(stage, path, f, hap, vap, clip, t, C, mode=None, pivot=None,
                      ws=None, mpp=None):
    cam = UsdGeom.Camera.Define(stage, path)
    cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    cam.CreateFocalLengthAttr(f)
    cam.CreateHorizontalApertureAttr(hap)
    cam.CreateVerticalApertureAttr(vap)
    cam.CreateClippingRangeAttr(Gf.Vec2f(*clip))
    prim = cam.GetPrim()
    prim.AddAppliedSchema("StereoCameraAPI")
    fl = Sdf.ValueTypeNames.Float
    tok = Sdf.ValueTypeNames.Token
    a_t = prim.CreateAttribute("stereo:interaxial", fl, custom=False)
    a_c = prim.CreateAttribute("stereo:convergenceDistance", fl, custom=False)
    for attr, val in ((a_t, t), (a_c, C)):
        if isinstance(val, dict):
            for k, v in sorted(val.items()):
                attr.Set(float(v), Usd.TimeCode(k))
        else:
            attr.Set(float(val))
    if mode:
        prim.CreateAttribute("stereo:convergenceMode", tok, custom=False, variability=Sdf.VariabilityUniform).Set(mode)
    if pivot:
        prim.CreateAttribute("stereo:pivot", tok, custom=False, variability=Sdf.VariabilityUniform).Set(pivot)
    if ws is not None:
        prim.CreateAttribute("stereo:screenWidth", fl, custom=False).Set(float(ws))
    if mpp is not None:
        prim.CreateAttribute("stereo:maxPositiveParallax", fl, custom=False).Set(float(mpp))
    return cam


def set_keys(attr_or_op, keys, cls=None):
    for k, v in sorted(keys.items()):
        attr_or_op.Set(cls(*v) if cls else v, Usd.TimeCode(k))


def write_asset_bench(path):
    """A park bench (cm), its long axis along Z, seat facing +X."""
    st = new_stage(path, UsdGeom.Tokens.y, 0.01, None, None)
    root = xform(st, "/Bench", kind=Kind.Tokens.component)
    st.SetDefaultPrim(root.GetPrim())
    wood, iron = (0.55, 0.36, 0.2), (0.15, 0.15, 0.17)
    box(st, "/Bench/Seat", (-22, 42, -80), (22, 48, 80), wood)
    box(st, "/Bench/Back", (-24, 52, -80), (-18, 95, 80), wood)
    for n, z in (("LegFront", -72), ("LegBack", 72)):
        box(st, "/Bench/" + n, (-22, 0, z - 4), (22, 42, z + 4), iron)
    st.GetRootLayer().Save()


def write_asset_bollard(path):
    """A steel street bollard (cm): octagonal post with a pyramid-ish cap."""
    st = new_stage(path, UsdGeom.Tokens.y, 0.01, None, None)
    root = xform(st, "/Bollard", kind=Kind.Tokens.component)
    st.SetDefaultPrim(root.GetPrim())
    p, c, i = prism_geo(9.0, 0.0, 110.0, sides=8)
    mesh(st, "/Bollard/Post", p, c, i, (0.2, 0.22, 0.25))
    # cap: octagon base + apex (8 triangles + an octagon)
    pts = [(10 * math.cos(2 * math.pi * k / 8), 110.0, 10 * math.sin(2 * math.pi * k / 8)) for k in range(8)]
    pts.append((0.0, 122.0, 0.0))
    faces = [tuple(range(7, -1, -1))] + [(k, (k + 1) % 8, 8) for k in range(8)]
    faces = [faces[0]] + [(f[1], f[0], f[2]) for f in faces[1:]]
    mesh(st, "/Bollard/Cap", pts, [len(f) for f in faces], [j for f in faces for j in f], (0.8, 0.65, 0.1))
    st.GetRootLayer().Save()


# --------------------------------------------------------------------------
# shot 1: street, off-axis, centimetres
# --------------------------------------------------------------------------

def shot_street(out):
    adir = os.path.join(out, "assets")
    os.makedirs(adir, exist_ok=True)
    write_asset_bench(os.path.join(adir, "bench.usda"))
    write_asset_bollard(os.path.join(adir, "bollard.usda"))

    F0, F1 = 1001, 1048
    st = new_stage(os.path.join(out, "street_offaxis.usda"), UsdGeom.Tokens.y, 0.01, F0, F1)
    world = xform(st, "/World", kind=Kind.Tokens.assembly)
    st.SetDefaultPrim(world.GetPrim())
    st.GetRootLayer().documentation = (
        "usdstereo sample: off-axis stereo dolly down a street (cm). See sample_stages/README.md.")

    # ---- camera: dolly down -Z, slight pan left
    # Interaxial follows convergence (t/C constant, as on a push-in), so the
    # depth budget stays steady: on a 6.21 m screen z_MPP grows smoothly from
    # 965 m to 1287 m, room for a frustum-filling city (usdstereo city).
    cam = stereo_rig_camera(st, "/World/StereoCam", 35.0, 36.0, 20.25, (10.0, 200000.0),
                            {F0: 6.5, F1: 6.5 * 800.0 / 600.0}, {F0: 600.0, F1: 800.0}, mode="offAxis",
                            ws=6.21, mpp=0.065)
    tr = cam.AddTranslateOp()
    set_keys(tr, {F0: (0.0, 260.0, 0.0), F1: (0.0, 260.0, -1410.0)}, Gf.Vec3d)
    ry = cam.AddRotateYOp()
    set_keys(ry, {F0: 0.0, F1: 3.0})

    # ---- ground, road, sidewalks
    xform(st, "/World/Street")
    mesh(st, "/World/Street/Ground", [(-3000, 0, 1500), (3000, 0, 1500), (3000, 0, -6000), (-3000, 0, -6000)],
         [4], [0, 1, 2, 3], (0.25, 0.25, 0.27))
    box(st, "/World/Street/SidewalkLeft", (-600, 0, -6000), (-300, 12, 1500), (0.55, 0.55, 0.52))
    box(st, "/World/Street/SidewalkRight", (300, 0, -6000), (600, 12, 1500), (0.55, 0.55, 0.52))

    # ---- buildings: both sides, facades at |x| = 600
    xform(st, "/World/Buildings")
    z = 1500.0
    k = 0
    heights = [900, 1400, 1100, 1700, 1000, 1300, 1900, 1150, 1600, 950, 1250, 1800]
    while z > -6000:
        depth = 700.0 + 150.0 * (k % 3)
        for side in (-1, 1):
            h = heights[(k + (3 if side > 0 else 0)) % len(heights)]
            x0, x1 = (600.0, 1400.0) if side > 0 else (-1400.0, -600.0)
            name = "/World/Buildings/%s_%02d" % ("Right" if side > 0 else "Left", k)
            color = (0.6 + 0.1 * (k % 3), 0.45 + 0.05 * (k % 4), 0.35 + 0.08 * ((k + side) % 3))
            if (k + (side > 0)) % 2:
                # gable end facing the street: rotate the gable geometry so the
                # ridge runs along X (pentagon faces the street)
                p, c, i = gable_geo(z - depth + 20, z - 20, x0, x1, h * 0.7, 350.0)
                p = [(q[2], q[1], q[0]) for q in p]         # swap x/z
                i2 = []
                pos = 0
                for n in c:                                  # keep faces outward
                    face = i[pos:pos + n]
                    i2 += list(reversed(face))
                    pos += n
                mesh(st, name, p, c, i2, color)
            else:
                box(st, name, (x0, 0, z - depth + 20), (x1, h, z - 20), color)
        z -= depth
        k += 1

    # ---- street furniture
    xform(st, "/World/Props")
    # lamp posts (left curb), a mesh post + arm
    for n, zz in (("LampPost_01", -1150.0), ("LampPost_02", -3600.0)):
        post = merge(prism_geo(8.0, 12.0, 520.0, sides=6, x=-335.0, z=zz),
                     box_geo((-335.0, 505.0, zz - 5), (-230.0, 515.0, zz + 5)))
        mesh(st, "/World/Props/" + n, *post, (0.12, 0.12, 0.12))
    # parked van at the left curb (near the end of the shot)
    van = merge(box_geo((-290, 30, -2050), (-120, 250, -1600)),
                box_geo((-285, 30, -1600), (-125, 170, -1500)))
    mesh(st, "/World/Props/ParkedVan", *van, (0.85, 0.85, 0.8))
    # passing truck in the oncoming lane: animated transform (drives toward +Z)
    cab = [(-85, 40, 0), (85, 40, 0), (85, 200, 0), (-85, 200, 0),
           (-85, 40, -160), (85, 40, -160), (85, 300, -160), (-85, 300, -160),
           (-85, 260, -20), (85, 260, -20)]
    cab_faces = [(0, 1, 2, 3),                                     # lower front
                 (3, 2, 9, 8),                                   # windscreen
                 (8, 9, 6, 7),                                   # cab roof slope
                 (4, 7, 6, 5),                                   # cab back
                 (0, 4, 5, 1),                                   # cab floor
                 (1, 5, 6, 9, 2),                                # side (pentagon)
                 (0, 3, 8, 7, 4)]                                # side (pentagon)
    cab_geo = (cab, [len(f) for f in cab_faces], [j for f in cab_faces for j in f])
    truck = merge(cab_geo, box_geo((-90, 40, -600), (90, 320, -170)),
                  box_geo((-90, 0, -560), (90, 40, -20)))
    tm = mesh(st, "/World/Props/Truck", *truck, (0.7, 0.15, 0.12))
    tt = tm.AddTranslateOp()
    set_keys(tt, {F0: (170.0, 0.0, -2240.0), F1: (170.0, 0.0, -2240.0 + 40.0 * 47)}, Gf.Vec3d)

    # ---- native instances of the bench asset
    xform(st, "/World/Benches")
    for n, (x, zz, rot) in enumerate([(-322.0, -1100.0, 0.0), (-345.0, -2550.0, 0.0),
                                       (330.0, -1965.0, 180.0), (-560.0, -800.0, 0.0),
                                       (560.0, -1700.0, 180.0)]):
        b = xform(st, "/World/Benches/Bench_%02d" % (n + 1), translate=(x, 12.0, zz), rotate=(0, rot, 0))
        b.GetPrim().GetReferences().AddReference("./assets/bench.usda")
        b.GetPrim().SetInstanceable(True)

    # ---- point instancer of bollards (prototype references the asset)
    pi = UsdGeom.PointInstancer.Define(st, "/World/Bollards")
    xform(st, "/World/Bollards/Prototypes")
    proto = xform(st, "/World/Bollards/Prototypes/Bollard")
    proto.GetPrim().GetReferences().AddReference("./assets/bollard.usda")
    pi.CreatePrototypesRel().SetTargets([proto.GetPath()])
    pos = []
    for zz in (-700.0, -1300.0, -1900.0, -2500.0, -3100.0, -3700.0):
        pos.append((325.0, 12.0, zz))
    for zz in (-1000.0, -2200.0, -3400.0):
        pos.append((-325.0, 12.0, zz))
    pi.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(*p) for p in pos]))
    pi.CreateProtoIndicesAttr(Vt.IntArray([0] * len(pos)))
    pi.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-335, 12, -3710), Gf.Vec3f(335, 134, -690)]))

    # ---- traps: in the rivalry zone, must be ignored
    xform(st, "/World/Traps")
    g = box(st, "/World/Traps/GuideMarker", (-170, 12, -1000), (-130, 400, -300), (0.1, 0.9, 0.1))
    g.CreatePurposeAttr(UsdGeom.Tokens.guide)
    p = box(st, "/World/Traps/ProxyVan", (-170, 12, -900), (-130, 350, -350), (0.9, 0.1, 0.9))
    p.CreatePurposeAttr(UsdGeom.Tokens.proxy)
    inv = box(st, "/World/Traps/HiddenCrate", (130, 12, -1000), (170, 300, -400), (0.1, 0.1, 0.9))
    inv.CreateVisibilityAttr(UsdGeom.Tokens.invisible)
    grp = xform(st, "/World/Traps/HiddenGroup")
    grp.CreateVisibilityAttr(UsdGeom.Tokens.invisible)
    box(st, "/World/Traps/HiddenGroup/Crate", (-170, 12, -2200), (-130, 300, -1700), (0.1, 0.9, 0.9))
    gg = xform(st, "/World/Traps/GuideGroup")
    gg.CreatePurposeAttr(UsdGeom.Tokens.guide)
    box(st, "/World/Traps/GuideGroup/Crate", (130, 12, -2000), (170, 300, -1400), (0.9, 0.9, 0.1))
    # animated visibility: a delivery sign on the right, in the zone on frames
    # ~1001-1016, visible only on 1009-1012
    sign = box(st, "/World/Props/PopUpSign", (120, 12, -900), (160, 280, -420), (1.0, 0.5, 0.0))
    va = sign.CreateVisibilityAttr()
    for f in range(F0, F1 + 1):
        va.Set(UsdGeom.Tokens.inherited if 1009 <= f <= 1012 else UsdGeom.Tokens.invisible, Usd.TimeCode(f))
    st.GetRootLayer().Save()


# --------------------------------------------------------------------------
# shot 2: left/right camera pair, Z-up, metres
# --------------------------------------------------------------------------

def lerp(a, b, u):
    return a + (b - a) * u


def zbox_geo(lo, hi):
    """box_geo is axis-agnostic; alias for readability in Z-up shots."""
    return box_geo(lo, hi)


def cyclist_points(base_pts, y, phase):
    """Rider + bike points moved to y, legs pedalling with `phase`."""
    out = []
    for (x, yy, z, leg) in base_pts:
        dz = 0.0
        dy = 0.0
        if leg:
            dz = 0.12 * math.sin(phase + (0 if leg > 0 else math.pi)) * (1.0 - (z - 0.3) / 0.6)
            dy = 0.10 * math.cos(phase + (0 if leg > 0 else math.pi)) * (1.0 - (z - 0.3) / 0.6)
        out.append((x, yy + y + dy, z + dz))
    return out


def shot_pair(out):
    F0, F1 = 1, 24
    st = new_stage(os.path.join(out, "pair_zup.usda"), UsdGeom.Tokens.z, 1.0, F0, F1)
    world = xform(st, "/World", kind=Kind.Tokens.assembly)
    st.SetDefaultPrim(world.GetPrim())
    st.GetRootLayer().documentation = (
        "usdstereo sample: a left/right camera pair (Z-up, metres). See sample_stages/README.md.")

    f, hap, vap = 30.0, 36.0, 20.25
    rig = UsdGeom.Xform.Define(st, "/World/Rig")
    rp = rig.GetPrim()
    rp.CreateAttribute("stereo:screenWidth", Sdf.ValueTypeNames.Float, custom=False).Set(12.0)
    rp.CreateAttribute("stereo:maxPositiveParallax", Sdf.ValueTypeNames.Float, custom=False).Set(0.065)
    set_keys(rig.AddTranslateOp(), {F0: (0.0, 0.0, 1.8), F1: (0.0, 11.5, 1.8)}, Gf.Vec3d)
    # rotateX 90: the cameras' -Z looks along world +Y, their +Y is world +Z
    set_keys(rig.AddRotateXYZOp(), {F0: (90.0, 0.0, 0.0), F1: (90.0, 0.0, -4.0)}, Gf.Vec3f)
    eyes = {}
    for role, name in (("left", "Left"), ("right", "Right")):
        c = UsdGeom.Camera.Define(st, "/World/Rig/" + name)
        c.CreateProjectionAttr(UsdGeom.Tokens.perspective)
        c.CreateStereoRoleAttr(role)
        c.CreateFocalLengthAttr(f)
        c.CreateHorizontalApertureAttr(hap)
        c.CreateVerticalApertureAttr(vap)
        c.CreateClippingRangeAttr(Gf.Vec2f(0.05, 2000.0))
        eyes[role] = (c, c.AddTranslateOp(), c.CreateHorizontalApertureOffsetAttr())
    for fr in range(F0, F1 + 1):
        u = (fr - F0) / float(F1 - F0)
        t = lerp(0.06, 0.045, u)
        C = lerp(4.5, 3.8, u)
        sh = f * (t / 2.0) / C
        for role, sign in (("left", -1.0), ("right", 1.0)):
            _, op, off = eyes[role]
            op.Set(Gf.Vec3d(sign * t / 2.0, 0.0, 0.0), Usd.TimeCode(fr))
            off.Set(float(-sign * sh), Usd.TimeCode(fr))

    # ground, road, verges
    xform(st, "/World/Env")
    mesh(st, "/World/Env/Ground", [(-60, -20, 0), (60, -20, 0), (60, 120, 0), (-60, 120, 0)],
         [4], [0, 1, 2, 3], (0.3, 0.45, 0.2))
    box(st, "/World/Env/Road", (-3.0, -20.0, 0.0), (3.0, 120.0, 0.02), (0.3, 0.3, 0.3))
    # farm house and barn far away (gables, Z-up: swap y/z of the Y-up helper)
    for n, (x0, x1, y0, y1, h) in enumerate([(-18, -10, 30, 38, 5.0), (9, 21, 45, 60, 7.0)]):
        p, c, i = gable_geo(x0, x1, y0, y1, h, 3.0)
        p = [(q[0], q[2], q[1]) for q in p]
        pos, i2 = 0, []
        for k in c:
            i2 += list(reversed(i[pos:pos + k]))
            pos += k
        mesh(st, "/World/Env/Building_%d" % n, p, c, i2, (0.65, 0.3, 0.2) if n else (0.8, 0.78, 0.7))

    # fence posts on the left verge
    xform(st, "/World/Fence")
    for k, y in enumerate([4.1, 7.3, 10.6, 13.8, 17.2, 20.3]):
        box(st, "/World/Fence/Post_%02d" % k, (-2.06, y - 0.06, 0.0), (-1.94, y + 0.06, 1.25), (0.45, 0.33, 0.2))
    # a hay wagon parked on the left verge
    wagon = merge(box_geo((-2.3, 15.0, 0.6), (-1.45, 19.0, 1.0)),
                  box_geo((-2.25, 15.1, 1.0), (-1.5, 18.9, 2.4)),
                  box_geo((-2.2, 14.2, 0.0), (-1.55, 15.0, 0.9)))
    mesh(st, "/World/Fence/HayWagon", *wagon, (0.85, 0.75, 0.35))

    # a cyclist riding along +Y on the right: points animated per frame
    base = []
    counts, idx = [], []

    def add(geo, leg=0):
        p, c, i = geo
        off = len(base)
        for q in p:
            base.append((q[0], q[1], q[2], leg))
        counts.extend(c)
        idx.extend(j + off for j in i)

    add(box_geo((1.05, -0.85, 0.0), (1.15, 0.85, 0.75)))      # wheels+frame (flat slab)
    add(box_geo((0.9, -0.25, 1.0), (1.3, 0.15, 1.65)))         # torso
    add(box_geo((0.98, -0.12, 1.65), (1.22, 0.12, 1.9)))       # head
    add(box_geo((0.9, -0.1, 0.3), (1.0, 0.05, 0.95)), leg=1)   # left leg
    add(box_geo((1.2, -0.1, 0.3), (1.3, 0.05, 0.95)), leg=-1)  # right leg
    cy = UsdGeom.Mesh.Define(st, "/World/Traffic/Cyclist")
    UsdGeom.Xform.Define(st, "/World/Traffic")
    cy.CreateFaceVertexCountsAttr(Vt.IntArray(counts))
    cy.CreateFaceVertexIndicesAttr(Vt.IntArray(idx))
    cy.CreateSubdivisionSchemeAttr("none")
    cy.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.1, 0.35, 0.8)]))
    pa, ea = cy.CreatePointsAttr(), cy.CreateExtentAttr()
    for fr in range(F0, F1 + 1):
        y = 4.4 + 0.3 * (fr - F0)
        pts = cyclist_points(base, y, 0.9 * fr)
        pa.Set(Vt.Vec3fArray([Gf.Vec3f(*q) for q in pts]), Usd.TimeCode(fr))
        ea.Set(_extent(pts), Usd.TimeCode(fr))
    st.GetRootLayer().Save()


# --------------------------------------------------------------------------
# shot 3: toe-in rig panning across a courtyard (metres)
# --------------------------------------------------------------------------

def shot_toein(out):
    F0, F1 = 1, 24
    st = new_stage(os.path.join(out, "toein_rig.usda"), UsdGeom.Tokens.y, 1.0, F0, F1)
    world = xform(st, "/World", kind=Kind.Tokens.assembly)
    st.SetDefaultPrim(world.GetPrim())
    st.GetRootLayer().documentation = (
        "usdstereo sample: toe-in rig panning in a courtyard (metres). See sample_stages/README.md.")
    cam = stereo_rig_camera(st, "/World/StereoCam", 35.0, 36.0, 20.25, (0.1, 500.0),
                            0.065, 4.0, mode="toeIn")
    cam.AddTranslateOp().Set(Gf.Vec3d(0.0, 1.7, 0.0))
    set_keys(cam.AddRotateYOp(), {F0: 20.0, F1: -20.0})   # pans from left to right

    xform(st, "/World/Court")
    mesh(st, "/World/Court/Ground", [(-30, 0, 30), (30, 0, 30), (30, 0, -30), (-30, 0, -30)],
         [4], [0, 1, 2, 3], (0.6, 0.58, 0.5))
    # surrounding buildings (gable houses) far outside the rivalry zone
    for n, a in enumerate(range(0, 360, 45)):
        r = 14.0
        cx, cz = r * math.sin(math.radians(a)), -r * math.cos(math.radians(a))
        p, c, i = gable_geo(-3, 3, -2.5, 2.5, 6.0 + (n % 3), 2.5)
        g = mesh(st, "/World/Court/House_%d" % n, p, c, i, (0.75, 0.6 - 0.05 * (n % 3), 0.45),
                 translate=(cx, 0.0, cz), rotate=(0.0, -a, 0.0))

    # columns of the cloister: azimuth measured from the initial-centre view
    # (0 = -Z, positive to the right), 2.6 m from the camera
    xform(st, "/World/Cloister")
    cols = [("Column_W2", -52.0, "mesh"), ("Column_W1", -39.0, "mesh"), ("Column_C", -14.0, "cube"),
            ("Column_E1", 21.0, "mesh"), ("Column_E2", 46.0, "cube"), ("Column_S", 180.0, "mesh")]
    for name, az, kind in cols:
        r = 2.6
        x, z = r * math.sin(math.radians(az)), -r * math.cos(math.radians(az))
        path = "/World/Cloister/" + name
        if kind == "cube":
            cb = UsdGeom.Cube.Define(st, path)
            cb.CreateSizeAttr(1.0)
            cb.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-0.5), Gf.Vec3f(0.5)]))
            cb.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.85, 0.82, 0.75)]))
            cb.AddTranslateOp().Set(Gf.Vec3d(x, 1.75, z))
            cb.AddRotateYOp().Set(-az)
            cb.AddScaleOp().Set(Gf.Vec3f(0.35, 3.5, 0.35))
        else:
            p, c, i = prism_geo(0.2, 0.0, 3.5, sides=8)
            mesh(st, path, p, c, i, (0.85, 0.82, 0.75), translate=(x, 0.0, z))
    # a lintel over the columns is far above the frame top; a fountain in the
    # centre of the court (behind the convergence plane)
    p, c, i = prism_geo(1.2, 0.0, 0.6, sides=12, z=-7.0)
    mesh(st, "/World/Court/Fountain", p, c, i, (0.5, 0.55, 0.6))
    st.GetRootLayer().Save()


# --------------------------------------------------------------------------
# shot 4: instancing, payload, variants, pivot left (metres)
# --------------------------------------------------------------------------

def write_asset_crate(path):
    st = new_stage(path, UsdGeom.Tokens.y, 1.0, None, None)
    root = xform(st, "/Crate", kind=Kind.Tokens.component)
    st.SetDefaultPrim(root.GetPrim())
    box(st, "/Crate/Body", (-0.25, 0.0, -0.25), (0.25, 0.5, 0.25), (0.7, 0.5, 0.25))
    st.GetRootLayer().Save()


def write_asset_shelf(path):
    """A shelving unit (2 m long along Z, 0.8 deep along X) whose shelves hold
    instanceable crates: nested native instancing when the shelf itself is
    instanced."""
    st = new_stage(path, UsdGeom.Tokens.y, 1.0, None, None)
    root = xform(st, "/Shelf", kind=Kind.Tokens.component)
    st.SetDefaultPrim(root.GetPrim())
    steel = (0.25, 0.35, 0.6)
    frame = merge(*[box_geo((x - 0.04, 0.0, z - 0.04), (x + 0.04, 2.4, z + 0.04))
                    for x in (-0.4, 0.4) for z in (-1.0, 1.0)])
    mesh(st, "/Shelf/Uprights", *frame, steel)
    boards = merge(*[box_geo((-0.4, y, -1.0), (0.4, y + 0.04, 1.0)) for y in (0.1, 0.9, 1.7)])
    mesh(st, "/Shelf/Boards", *boards, (0.6, 0.45, 0.3))
    xform(st, "/Shelf/Crates")
    k = 0
    for y in (0.14, 0.94, 1.74):
        for z in (-0.6, 0.05, 0.65):
            c = xform(st, "/Shelf/Crates/Crate_%d" % k, translate=(0.05 * ((k % 3) - 1), y, z))
            c.GetPrim().GetReferences().AddReference("./crate.usda")
            c.GetPrim().SetInstanceable(True)
            k += 1
    st.GetRootLayer().Save()


def write_asset_forklift(path):
    st = new_stage(path, UsdGeom.Tokens.y, 1.0, None, None)
    root = xform(st, "/Forklift", kind=Kind.Tokens.component)
    st.SetDefaultPrim(root.GetPrim())
    body = merge(box_geo((-0.55, 0.2, -0.2), (0.55, 1.2, 1.6)),     # chassis
                 box_geo((-0.5, 1.2, 0.6), (0.5, 2.2, 1.5)),      # cab
                 box_geo((-0.5, 0.0, -0.5), (-0.4, 2.6, -0.2)),   # mast
                 box_geo((0.4, 0.0, -0.5), (0.5, 2.6, -0.2)),
                 box_geo((-0.45, 0.05, -1.6), (0.45, 0.12, -0.5)))  # forks
    mesh(st, "/Forklift/Body", *body, (0.95, 0.7, 0.05))
    st.GetRootLayer().Save()


def shot_instancing(out):
    adir = os.path.join(out, "assets")
    os.makedirs(adir, exist_ok=True)
    write_asset_crate(os.path.join(adir, "crate.usda"))
    write_asset_shelf(os.path.join(adir, "shelf.usda"))
    write_asset_forklift(os.path.join(adir, "forklift.usda"))

    F0, F1 = 1, 12
    st = new_stage(os.path.join(out, "instancing.usda"), UsdGeom.Tokens.y, 1.0, F0, F1)
    world = xform(st, "/World", kind=Kind.Tokens.assembly)
    st.SetDefaultPrim(world.GetPrim())
    st.GetRootLayer().documentation = (
        "usdstereo sample: warehouse aisle with nested instancing, a point instancer, a payload "
        "and a variant set; rig pivot left (metres). See sample_stages/README.md.")
    t = 0.065
    cam = stereo_rig_camera(st, "/World/StereoCam", 24.0, 36.0, 24.0, (0.05, 300.0),
                            t, 3.0, pivot="left", ws=10.0, mpp=0.065)
    # the prim is the left eye: it sits t/2 to the left of the aisle centre
    set_keys(cam.AddTranslateOp(), {F0: (-t / 2, 1.7, 0.0), F1: (-t / 2, 1.7, -4.4)}, Gf.Vec3d)

    xform(st, "/World/Warehouse")
    mesh(st, "/World/Warehouse/Floor", [(-12, 0, 6), (12, 0, 6), (12, 0, -30), (-12, 0, -30)],
         [4], [0, 1, 2, 3], (0.45, 0.45, 0.47))
    # racks along both sides of the aisle (nested instancing), outside the zone
    xform(st, "/World/Racks")
    k = 0
    for side in (-1, 1):
        for z in (-1.0, -3.2, -5.4, -7.6, -9.8, -12.0, -14.2):
            x = side * 3.2
            s = xform(st, "/World/Racks/Shelf_%02d" % k, translate=(x, 0.0, z))
            s.GetPrim().GetReferences().AddReference("./assets/shelf.usda")
            s.GetPrim().SetInstanceable(True)
            k += 1
    # one rack pulled into the aisle on the right (violates on early frames)
    s = xform(st, "/World/Racks/Shelf_Aisle", translate=(1.85, 0.0, -2.2))
    s.GetPrim().GetReferences().AddReference("./assets/shelf.usda")
    s.GetPrim().SetInstanceable(True)

    # a point instancer: 64 crates stacked 4 x 4 x 4 at the left of the aisle
    pi = UsdGeom.PointInstancer.Define(st, "/World/CrateStack")
    xform(st, "/World/CrateStack/Prototypes")
    proto = xform(st, "/World/CrateStack/Prototypes/Crate")
    proto.GetPrim().GetReferences().AddReference("./assets/crate.usda")
    pi.CreatePrototypesRel().SetTargets([proto.GetPath()])
    pos, ori = [], []
    for ix in range(4):
        for iy in range(4):
            for iz in range(4):
                pos.append(Gf.Vec3f(-1.3 - 0.65 * ix, 0.5 * iy, -6.25 - 0.52 * iz))
                a = math.radians(4.0 * ((ix + iy + iz) % 3 - 1))
                ori.append(Gf.Quath(math.cos(a / 2), 0.0, math.sin(a / 2), 0.0))
    pi.CreatePositionsAttr(Vt.Vec3fArray(pos))
    pi.CreateOrientationsAttr(Vt.QuathArray(ori))
    pi.CreateProtoIndicesAttr(Vt.IntArray([0] * len(pos)))
    pi.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-3.6, 0.0, -8.1), Gf.Vec3f(-1.0, 2.0, -5.95)]))

    # a payload: the forklift, parked on the left on the middle frames
    fk = xform(st, "/World/Forklift", translate=(-1.9, 0.0, -3.3), rotate=(0.0, 90.0, 0.0))
    fk.GetPrim().GetPayloads().AddPayload("./assets/forklift.usda")

    # an overhead crossbeam spanning the aisle: one prim that violates on
    # both sides on the same frames
    box(st, "/World/Warehouse/CrossBeam", (-3.6, 2.3, -5.3), (3.6, 2.45, -5.15), (0.8, 0.3, 0.1))

    # a variant set: "barrels" puts a barrel cluster in the right-hand zone,
    # "pallets" (not selected) puts low pallets out of it
    dz = xform(st, "/World/Dressing")
    vs = dz.GetPrim().GetVariantSets().AddVariantSet("dressing")
    for v in ("pallets", "barrels"):
        vs.AddVariant(v)
        vs.SetVariantSelection(v)
        with vs.GetVariantEditContext():
            if v == "barrels":
                for n, (x, z) in enumerate([(1.3, -6.4), (1.55, -6.9), (1.25, -7.2), (1.6, -6.0)]):
                    p, c, i = prism_geo(0.29, 0.0, 0.9, sides=10, x=x, z=z)
                    mesh(st, "/World/Dressing/Barrel_%d" % n, p, c, i, (0.1, 0.3, 0.55))
            else:
                for n, z in enumerate((-16.0, -17.5)):
                    box(st, "/World/Dressing/Pallet_%d" % n, (-0.6, 0.0, z - 0.6), (0.6, 0.15, z + 0.6),
                        (0.6, 0.5, 0.35))
    vs.SetVariantSelection("barrels")
    st.GetRootLayer().Save()


SHOTS = {"street_offaxis": shot_street, "pair_zup": shot_pair, "toein_rig": shot_toein,
         "instancing": shot_instancing}


def main(argv):
    out = argv[1] if len(argv) > 1 else HERE
    os.makedirs(out, exist_ok=True)
    only = argv[2:]
    for name, fn in SHOTS.items():
        if only and name not in only:
            continue
        fn(out)
        print("wrote", os.path.join(out, name + ".usda"))


if __name__ == "__main__":
    main(sys.argv)
