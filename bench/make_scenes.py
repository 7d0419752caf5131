#!/usr/bin/env python3
"""Writes the scenes of `make bench` (issue 6) into bench/out/, deterministically.

    .venv/bin/python bench/make_scenes.py [--out bench/out] [--only shot,a,b,c] [--force]

Files (Y-up, metres, frames 1001-1240 at 24 fps):

shot_camera.usda
    The 240-frame shot: an off-axis StereoCameraAPI rig /World/StereoCam on
    a crane that sweeps over a city area: it starts low at street level
    (foreground geometry in front of the screen at the frame edges, so the
    window is violated), rises and pans across the area, and ends high
    above the roofs looking down the avenue (no violation there).
city_a.usdc, city_b.usdc
    Written by `usdstereo city shot_camera.usda` itself at --density 1 (the
    paper's city: ~2750 buildings) and --density 100 (the same city scaled
    100x). This script runs the tool; `bench/run.py` times the same command.
scene_a.usda, scene_b.usda
    The shots to annotate: subLayers = [city layer, shot_camera.usda].
proto_rock.usdc, scene_c.usdc
    Heavy instancing: a 10k-triangle rock asset (a displaced, subdivided
    icosahedron; closed), a PointInstancer of 5000 instances whose
    prototype references it (50 M instanced triangles) and 500 native
    instances (instanceable references) of it, over the same camera
    (scene_c sublayers shot_camera.usda). Some instances sit near the frame
    edges in front of the screen plane, so detection has real work.

scene_d.usdc, scene_e.usdc (issue 16)
    Many separate prims over the same camera: (d) 25,000 meshes of 192
    triangles (a box with each face cut 4 x 4, its own height and
    translate), 4.8 M triangles; (e) 250,000 boxes of 12 triangles in
    groups of 1000 Xforms, 3 M triangles. Every mesh has its own points
    (nothing is shared or instanced), so a reader must read them all.
    Written with Sdf directly (the Usd API would take minutes). `--count`
    scales them for bench/scaling.py.

scene_f.usdc, f_assets/asset00.usdc .. asset49.usdc (issue 16)
    A set made as a studio's is: 2,500 Xforms, each placed by its own
    translate, referencing one of 50 asset files (not instanced); an asset
    is an Xform holding a `geo` Scope of 10 meshes (boxes of 192 triangles,
    their own heights, side by side) with no transform ops of their own and
    two GeomSubsets each (alternate faces). 25,000 meshes, 4.8 M triangles,
    80,000 prims.
scene_g.usdc, g_assets/asset00.usdc .. asset49.usdc (issue 16)
    The same set as a Maya export writes it: each mesh below an Xform of
    its own that carries the mesh's translate (Maya's transform and shape
    nodes). 25,000 meshes, 105,000 prims.
scene_h.usdc, h_assets/asset00.usdc .. asset49.usdc (session 12)
    A set as a layout department ships it: 2,500 placements in 10 district
    Xforms, each a payload of one of 50 component assets, placed by
    translate, rotateY and scale ops; every tenth placement moves over the
    shot (its translate sampled on each of the 240 frames). An asset holds
    a variant set `lod` (high: 10 meshes, selected; low: 2), a Looks Scope
    of 4 Materials of 3 Shaders (10 inputs each), and meshes with normals,
    faceVarying `primvars:st`, an extent, a material binding and two bound
    GeomSubsets. 25,000 meshes, 4.8 M triangles, 122,500 prims.

The numbers that matter (buildings, triangles) are printed by the tool.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np
from pxr import Gf, Kind, Sdf, Usd, UsdGeom, Vt

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "usdstereo")

F0, F1 = 1001, 1240
FPS = 24

# The rig. z_MPP = 1 / (1/C - mpp / (k t ws)), k = f / hAp. With t/C held
# constant (as on a push-in), z_MPP follows C.
FOCAL, HAP, VAP = 35.0, 36.0, 20.25
NEAR, FAR = 0.5, 5000.0
SCREEN_W, MPP = 10.0, 0.065
T_OVER_C = 0.00677  # interaxial / convergence: z_MPP ~ 80 C
CITY_SEED = 7


def crane(u):
    """Camera pose at shot fraction u in [0, 1]: (position, yaw deg, pitch deg)
    and convergence (m). A low dolly along the street (u < 0.35), then a
    rising, panning crane move over the blocks, ending high."""
    s = 0.5 - 0.5 * math.cos(math.pi * u)               # ease in/out
    x = 60.0 * math.sin(math.pi * s) - 20.0 * s
    z = -260.0 * s
    rise = max(0.0, (u - 0.3) / 0.7)
    y = 1.8 + 58.0 * rise * rise
    yaw = 25.0 * math.sin(1.5 * math.pi * s)
    pitch = -14.0 * rise
    conv = 14.0 + 10.0 * rise
    return (x, y, z), yaw, pitch, conv


def write_shot(path):
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(F0)
    stage.SetEndTimeCode(F1)
    stage.SetTimeCodesPerSecond(FPS)
    stage.SetFramesPerSecond(FPS)
    world = UsdGeom.Xform.Define(stage, "/World")
    Usd.ModelAPI(world).SetKind(Kind.Tokens.assembly)
    stage.SetDefaultPrim(world.GetPrim())
    stage.GetRootLayer().documentation = "usdstereo bench: a 240-frame crane move over a city area (bench/make_scenes.py)."
    cam = UsdGeom.Camera.Define(stage, "/World/StereoCam")
    cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    cam.CreateFocalLengthAttr(FOCAL)
    cam.CreateHorizontalApertureAttr(HAP)
    cam.CreateVerticalApertureAttr(VAP)
    cam.CreateClippingRangeAttr(Gf.Vec2f(NEAR, FAR))
    prim = cam.GetPrim()
    prim.AddAppliedSchema("StereoCameraAPI")
    fl = Sdf.ValueTypeNames.Float
    a_t = prim.CreateAttribute("stereo:interaxial", fl, custom=False)
    a_c = prim.CreateAttribute("stereo:convergenceDistance", fl, custom=False)
    prim.CreateAttribute("stereo:convergenceMode", Sdf.ValueTypeNames.Token, custom=False,
                         variability=Sdf.VariabilityUniform).Set("offAxis")
    prim.CreateAttribute("stereo:screenWidth", fl, custom=False).Set(SCREEN_W)
    prim.CreateAttribute("stereo:maxPositiveParallax", fl, custom=False).Set(MPP)
    xf = UsdGeom.Xformable(cam)
    tr = xf.AddTranslateOp()
    ry = xf.AddRotateYOp()
    rx = xf.AddRotateXOp()
    for k in range(F1 - F0 + 1):
        t = Usd.TimeCode(F0 + k)
        (x, y, z), yaw, pitch, conv = crane(k / (F1 - F0))
        tr.Set(Gf.Vec3d(x, y, z), t)
        ry.Set(yaw, t)
        rx.Set(pitch, t)
        a_c.Set(conv, t)
        a_t.Set(T_OVER_C * conv, t)
    stage.GetRootLayer().Save()


def write_composed(path, sublayers, doc):
    layer = Sdf.Layer.CreateNew(path)
    layer.subLayerPaths[:] = sublayers
    layer.documentation = doc
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(F0)
    stage.SetEndTimeCode(F1)
    stage.SetTimeCodesPerSecond(FPS)
    stage.SetFramesPerSecond(FPS)
    layer.defaultPrim = "World"
    layer.Save()


def run_city(shot, out, density):
    """Runs `usdstereo city` (the tool writes the city); returns its stdout."""
    argv = [BIN, "city", shot, "-o", out, "--density", str(density), "--seed", str(CITY_SEED), "-v"]
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({p.returncode}):\n{p.stderr}")
    sys.stdout.write(p.stdout)
    sys.stdout.write(f"  (wall {time.perf_counter() - t0:.2f} s)\n")
    return p.stdout


# --------------------------------------------------------------------------
# scene c: a rock, instanced
# --------------------------------------------------------------------------

def rock_mesh(target_tris=10240, seed=3):
    """A closed rock about 1 m across: an octahedron whose faces are split
    into m² triangles each (8·36² = 10368 triangles), pushed onto the unit
    sphere, displaced by seeded low-frequency noise and squashed."""
    m = 36
    # octahedron faces, each split into m² triangles
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
    faces = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    key = {}
    pts = []
    tris = []

    def vid(p):
        k = tuple(np.round(p, 9))
        i = key.get(k)
        if i is None:
            i = key[k] = len(pts)
            pts.append(p)
        return i

    for a, b, c in faces:
        A, B, C = V[a], V[b], V[c]
        grid = {}
        for i in range(m + 1):
            for j in range(m + 1 - i):
                p = A + (B - A) * (i / m) + (C - A) * (j / m)
                grid[i, j] = vid(p)
        for i in range(m):
            for j in range(m - i):
                tris.append((grid[i, j], grid[i + 1, j], grid[i, j + 1]))
                if j < m - i - 1:
                    tris.append((grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]))
    P = np.array(pts)
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    # low-frequency displacement: a sum of a few random cosines
    disp = np.zeros(len(P))
    for _ in range(8):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        disp += rng.uniform(0.03, 0.08) * np.cos(rng.uniform(2, 6) * P @ d + rng.uniform(0, 2 * math.pi))
    P *= (1.0 + disp)[:, None]
    P *= np.array([1.2, 0.8, 1.0])
    return P, np.array(tris, dtype=np.int32)


def write_rock_asset(path):
    P, T = rock_mesh()
    stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Rock")
    Usd.ModelAPI(root).SetKind(Kind.Tokens.component)
    stage.SetDefaultPrim(root.GetPrim())
    m = UsdGeom.Mesh.Define(stage, "/Rock/Geom")
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(P, dtype=np.float32)))
    m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(T), 3, dtype=np.int32)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(T.ravel(), dtype=np.int32)))
    m.CreateSubdivisionSchemeAttr("none")
    m.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*P.min(0)), Gf.Vec3f(*P.max(0))]))
    m.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.45, 0.42, 0.38)]))
    stage.GetRootLayer().Save()
    return len(T)


def scatter(rng, n, frames_u):
    """n positions on the ground around the camera path (x, z), scales and
    yaw: most in a wide field, some placed near the frame edges of sampled
    frames in front of the screen plane."""
    pos, scl, yaw = [], [], []
    for i in range(n):
        if i % 10 == 0:
            # near a frame edge, in front of the convergence plane
            u = frames_u[(i // 10) % len(frames_u)]
            (cx, cy, cz), yw, pitch, conv = crane(u)
            d = rng.uniform(2.0, 0.9 * conv)
            side = -1.0 if (i // 10) % 2 == 0 else 1.0
            half = HAP / (2 * FOCAL) * d     # half the frame's width at depth d
            lx = side * half * rng.uniform(0.9, 1.1)
            a = math.radians(yw)
            # camera looks along -Z rotated by yaw about Y
            wx = cx + math.cos(a) * lx - math.sin(a) * d
            wz = cz - math.sin(a) * lx - math.cos(a) * d
            pos.append((wx, 0.0, wz))
        else:
            s = rng.uniform(0, 1)
            (cx, cy, cz), *_ = crane(s)
            pos.append((cx + rng.uniform(-150, 150), 0.0, cz + rng.uniform(-400, 40)))
        scl.append(rng.uniform(0.4, 2.0))
        yaw.append(rng.uniform(0, 360))
    return np.array(pos), np.array(scl), np.array(yaw)


def write_scene_c(path, asset_name, shot_name, n_pi=5000, n_native=500):
    rng = np.random.default_rng(11)
    stage = Usd.Stage.CreateNew(path)
    stage.GetRootLayer().subLayerPaths.append("./" + shot_name)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetStartTimeCode(F0)
    stage.SetEndTimeCode(F1)
    stage.SetTimeCodesPerSecond(FPS)
    stage.SetFramesPerSecond(FPS)
    stage.GetRootLayer().defaultPrim = "World"
    us = np.linspace(0.0, 0.4, 40)
    # point instancer
    pi = UsdGeom.PointInstancer.Define(stage, "/World/Rocks")
    UsdGeom.Scope.Define(stage, "/World/Rocks/Prototypes")
    proto = UsdGeom.Xform.Define(stage, "/World/Rocks/Prototypes/Rock")
    proto.GetPrim().GetReferences().AddReference("./" + asset_name)
    pi.CreatePrototypesRel().SetTargets([proto.GetPath()])
    pos, scl, yaw = scatter(rng, n_pi, us)
    pos[:, 1] = 0.5 * scl
    pi.CreatePositionsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(pos, dtype=np.float32)))
    pi.CreateScalesAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(np.repeat(scl[:, None], 3, 1), dtype=np.float32)))
    h = np.radians(yaw) / 2
    quats = [Gf.Quath(float(np.cos(a)), Gf.Vec3h(0.0, float(np.sin(a)), 0.0)) for a in h]
    pi.CreateOrientationsAttr(Vt.QuathArray(quats))
    pi.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(np.zeros(n_pi, dtype=np.int32)))
    # native instances
    UsdGeom.Xform.Define(stage, "/World/Boulders")
    pos, scl, yaw = scatter(rng, n_native, np.linspace(0.05, 0.35, 25))
    for i in range(n_native):
        x = UsdGeom.Xform.Define(stage, f"/World/Boulders/Boulder_{i:04d}")
        x.AddTranslateOp().Set(Gf.Vec3d(pos[i, 0], 0.5 * scl[i], pos[i, 2]))
        x.AddRotateYOp().Set(float(yaw[i]))
        x.AddScaleOp().Set(Gf.Vec3f(float(scl[i])))
        x.GetPrim().GetReferences().AddReference("./" + asset_name)
        x.GetPrim().SetInstanceable(True)
    stage.GetRootLayer().Save()


def box_mesh(cuts):
    """A unit box (x, z in [-0.5, 0.5], y in [0, 1]) with each face cut
    `cuts` x `cuts`: points [n,3], faceVertexCounts, faceVertexIndices
    (quads, outward)."""
    g = np.linspace(-0.5, 0.5, cuts + 1)
    u, v = np.meshgrid(g, g, indexing="ij")
    u, v = u.ravel(), v.ravel()
    h = np.full_like(u, 0.5)
    # (axis of the normal, sign): each face's points as (a, b, c) permuted
    faces = [np.stack([u, h, v], 1), np.stack([u, -h, -v], 1), np.stack([h, -u, v], 1), np.stack([-h, u, v], 1),
             np.stack([v, u, h], 1), np.stack([-v, u, -h], 1)]
    i, j = np.meshgrid(np.arange(cuts), np.arange(cuts), indexing="ij")
    a = (i * (cuts + 1) + j).ravel()
    quad = np.stack([a, a + 1, a + cuts + 2, a + cuts + 1], 1)
    n = (cuts + 1) ** 2
    pts = np.concatenate(faces) + [0.0, 0.5, 0.0]
    idx = np.concatenate([quad + k * n for k in range(6)])
    return pts.astype(np.float32), np.full(len(idx), 4, np.int32), idx.ravel().astype(np.int32)


def write_many_prims(path, shot_name, count, cuts, group):
    """`count` separate box meshes (see the module docs) on a grid over the
    shot's area, each with its own height and translate; in Xform groups of
    `group` when `group` is set."""
    rng = np.random.default_rng(16)
    base, counts, indices = box_mesh(cuts)
    layer = Sdf.Layer.CreateNew(path)
    layer.subLayerPaths.append("./" + shot_name)
    # A stage's frame range is its root layer's (a sublayer's is not used):
    # the shot's 240 frames, as write_composed and write_scene_c author them.
    layer.startTimeCode, layer.endTimeCode, layer.timeCodesPerSecond = F0, F1, FPS
    side = int(math.ceil(math.sqrt(count)))
    pitch = 240.0 / side  # over x in [-120, 120], z in [-300, -60]
    xs = -120.0 + pitch * (np.arange(count) % side + 0.5)
    zs = -300.0 + pitch * (np.arange(count) // side + 0.5)
    heights = rng.uniform(0.3, 3.0, count) * pitch
    widths = 0.6 * pitch
    with Sdf.ChangeBlock():
        world = Sdf.CreatePrimInLayer(layer, "/World")
        world.specifier = Sdf.SpecifierOver
        Sdf.CreatePrimInLayer(layer, "/World/Set").specifier = Sdf.SpecifierDef
        layer.GetPrimAtPath("/World/Set").typeName = "Xform"
        v3f, i_arr = Sdf.ValueTypeNames.Point3fArray, Sdf.ValueTypeNames.IntArray
        for k in range(count):
            parent = "/World/Set"
            if group:
                parent = f"/World/Set/G{k // group:04d}"
                if k % group == 0:
                    g = Sdf.CreatePrimInLayer(layer, parent)
                    g.specifier, g.typeName = Sdf.SpecifierDef, "Xform"
            prim = Sdf.CreatePrimInLayer(layer, f"{parent}/M{k:06d}")
            prim.specifier, prim.typeName = Sdf.SpecifierDef, "Mesh"
            pts = base * np.array([widths, heights[k], widths], np.float32)
            Sdf.AttributeSpec(prim, "points", v3f).default = Vt.Vec3fArray.FromNumpy(pts)
            Sdf.AttributeSpec(prim, "faceVertexCounts", i_arr).default = Vt.IntArray.FromNumpy(counts)
            Sdf.AttributeSpec(prim, "faceVertexIndices", i_arr).default = Vt.IntArray.FromNumpy(indices)
            Sdf.AttributeSpec(prim, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = Gf.Vec3d(float(xs[k]), 0.0, float(zs[k]))
            Sdf.AttributeSpec(prim, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform).default = \
                Vt.TokenArray(["xformOp:translate"])
    layer.Save()
    return count, count * len(counts) * 2


MANY_PRIMS = {"d": (25_000, 4, None), "e": (250_000, 1, 1000)}
# Scenes f and g: asset files, placements, meshes per asset, GeomSubsets per mesh.
PRODUCTION_SET = (50, 2_500, 10, 2)


def new_set_layer(path, shot_name, placements):
    """The root layer of scenes f to h: the shot sublayered, its frame range
    (a stage's is its root layer's), an over /World and an Xform
    /World/Set to hold the placements; and the grid they go on over the
    shot's area (placements a side, metres between them)."""
    layer = Sdf.Layer.CreateNew(path)
    layer.subLayerPaths.append("./" + shot_name)
    layer.startTimeCode, layer.endTimeCode, layer.timeCodesPerSecond = F0, F1, FPS
    Sdf.CreatePrimInLayer(layer, "/World").specifier = Sdf.SpecifierOver
    spec = Sdf.CreatePrimInLayer(layer, "/World/Set")
    spec.specifier, spec.typeName = Sdf.SpecifierDef, "Xform"
    side = int(math.ceil(math.sqrt(placements)))
    return layer, side, 240.0 / side


def write_production_set(path, shot_name, assets, placements, meshes, subsets, transform_per_mesh=False):
    """Scene f (see the module docs): `placements` Xforms over the shot's
    area referencing `assets` asset files (written into f_assets/ beside
    `path`, g_assets/ with `transform_per_mesh`) of `meshes` meshes, each
    with `subsets` GeomSubsets; with `transform_per_mesh` (scene g) each
    mesh is the child of an Xform that carries its place."""
    rng = np.random.default_rng(6)
    base, counts, indices = box_mesh(4)
    folder = os.path.join(os.path.dirname(path), "g_assets" if transform_per_mesh else "f_assets")
    os.makedirs(folder, exist_ok=True)
    faces = np.arange(len(counts), dtype=np.int32)
    for a in range(assets):
        layer = Sdf.Layer.CreateNew(os.path.join(folder, f"asset{a:02d}.usdc"))
        with Sdf.ChangeBlock():
            for prim_path, type_name in (("/Asset", "Xform"), ("/Asset/geo", "Scope")):
                spec = Sdf.CreatePrimInLayer(layer, prim_path)
                spec.specifier, spec.typeName = Sdf.SpecifierDef, type_name
            for m in range(meshes):
                offset = np.array([m - meshes / 2, 0, 0], np.float32)
                mesh_path = f"/Asset/geo/part{m}"
                if transform_per_mesh:
                    xform = Sdf.CreatePrimInLayer(layer, mesh_path)
                    xform.specifier, xform.typeName = Sdf.SpecifierDef, "Xform"
                    Sdf.AttributeSpec(xform, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = Gf.Vec3d(*map(float, offset))
                    Sdf.AttributeSpec(xform, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform).default = \
                        Vt.TokenArray(["xformOp:translate"])
                    mesh_path, offset = f"{mesh_path}/part{m}Shape", np.zeros(3, np.float32)
                mesh = Sdf.CreatePrimInLayer(layer, mesh_path)
                mesh.specifier, mesh.typeName = Sdf.SpecifierDef, "Mesh"
                pts = base * np.array([0.8, rng.uniform(0.5, 4.0), 0.8], np.float32) + offset
                Sdf.AttributeSpec(mesh, "points", Sdf.ValueTypeNames.Point3fArray).default = Vt.Vec3fArray.FromNumpy(pts)
                Sdf.AttributeSpec(mesh, "faceVertexCounts", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray.FromNumpy(counts)
                Sdf.AttributeSpec(mesh, "faceVertexIndices", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray.FromNumpy(indices)
                for k in range(subsets):
                    sub = Sdf.CreatePrimInLayer(layer, f"{mesh_path}/subset{k}")
                    sub.specifier, sub.typeName = Sdf.SpecifierDef, "GeomSubset"
                    Sdf.AttributeSpec(sub, "indices", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray.FromNumpy(faces[k::subsets])
                    Sdf.AttributeSpec(sub, "elementType", Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform).default = "face"
        layer.defaultPrim = "Asset"
        layer.Save()
    layer, side, pitch = new_set_layer(path, shot_name, placements)
    with Sdf.ChangeBlock():
        for k in range(placements):
            spec = Sdf.CreatePrimInLayer(layer, f"/World/Set/A{k:05d}")
            spec.specifier, spec.typeName = Sdf.SpecifierDef, "Xform"
            spec.referenceList.Prepend(Sdf.Reference(f"./{os.path.basename(folder)}/asset{k % assets:02d}.usdc"))
            Sdf.AttributeSpec(spec, "xformOp:translate", Sdf.ValueTypeNames.Double3).default = \
                Gf.Vec3d(-120.0 + pitch * (k % side + 0.5), 0.0, -300.0 + pitch * (k // side + 0.5))
            Sdf.AttributeSpec(spec, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform).default = \
                Vt.TokenArray(["xformOp:translate"])
    layer.Save()
    return placements * meshes, placements * meshes * 2 * len(counts)


# Scene h: assets, placements, meshes per asset (lod high), every how many
# placements one moves.
LAYOUT_SET = (50, 2_500, 10, 10)


def write_layout_set(path, shot_name, assets, placements, meshes, moving_every):
    """Scene h (see the module docs): `placements` payloads of `assets`
    component assets (written into h_assets/ beside `path`), each of
    `meshes` meshes in its selected `lod` variant; every `moving_every`-th
    placement's translate is sampled on every frame."""
    rng = np.random.default_rng(12)
    base, counts, indices = box_mesh(4)
    folder = os.path.join(os.path.dirname(path), "h_assets")
    os.makedirs(folder, exist_ok=True)
    faces = np.arange(len(counts), dtype=np.int32)
    T = Sdf.ValueTypeNames
    normals = Vt.Vec3fArray.FromNumpy(np.tile(np.float32([0, 1, 0]), (len(indices), 1)))
    st = Vt.Vec2fArray.FromNumpy(np.zeros((len(indices), 2), np.float32))

    def define(parent, name, type_name):
        return Sdf.PrimSpec(parent, name, Sdf.SpecifierDef, type_name)
    for a in range(assets):
        layer = Sdf.Layer.CreateNew(os.path.join(folder, f"asset{a:02d}.usdc"))
        with Sdf.ChangeBlock():
            root = define(layer.pseudoRoot, "Asset", "Xform")
            root.SetInfo("kind", "component")
            looks = define(root, "Looks", "Scope")
            for m in range(4):
                material = define(looks, f"mat{m}", "Material")
                for k in range(3):
                    shader = define(material, f"shader{k}", "Shader")
                    Sdf.AttributeSpec(shader, "info:id", T.Token, Sdf.VariabilityUniform).default = "UsdPreviewSurface"
                    for i in range(10):
                        Sdf.AttributeSpec(shader, f"inputs:value{i}", T.Float).default = float(i)
                    Sdf.AttributeSpec(shader, "outputs:surface", T.Token)
                out = Sdf.AttributeSpec(material, "outputs:surface", T.Token)
                out.connectionPathList.Prepend(Sdf.Path(f"/Asset/Looks/mat{m}/shader0.outputs:surface"))
            lod = Sdf.VariantSetSpec(root, "lod")
            root.variantSetNameList.Prepend("lod")
            root.variantSelections["lod"] = "high"
            for variant, n in (("high", meshes), ("low", 2)):
                geo = define(Sdf.VariantSpec(lod, variant).primSpec, "geo", "Scope")
                for m in range(n):
                    mesh = define(geo, f"part{m}", "Mesh")
                    mesh.SetInfo("apiSchemas", Sdf.TokenListOp.CreateExplicit(["MaterialBindingAPI"]))
                    pts = base * np.array([0.8, rng.uniform(0.5, 4.0), 0.8], np.float32) + np.float32([m - n / 2, 0, 0])
                    Sdf.AttributeSpec(mesh, "points", T.Point3fArray).default = Vt.Vec3fArray.FromNumpy(pts)
                    Sdf.AttributeSpec(mesh, "faceVertexCounts", T.IntArray).default = Vt.IntArray.FromNumpy(counts)
                    Sdf.AttributeSpec(mesh, "faceVertexIndices", T.IntArray).default = Vt.IntArray.FromNumpy(indices)
                    Sdf.AttributeSpec(mesh, "normals", T.Normal3fArray).default = normals
                    uv = Sdf.AttributeSpec(mesh, "primvars:st", T.TexCoord2fArray)
                    uv.default = st
                    uv.SetInfo("interpolation", "faceVarying")
                    Sdf.AttributeSpec(mesh, "subdivisionScheme", T.Token, Sdf.VariabilityUniform).default = "none"
                    Sdf.AttributeSpec(mesh, "extent", T.Float3Array).default = Vt.Vec3fArray.FromNumpy(np.stack([pts.min(0), pts.max(0)]))
                    Sdf.RelationshipSpec(mesh, "material:binding").targetPathList.Prepend(Sdf.Path(f"/Asset/Looks/mat{m % 4}"))
                    for k in range(2):
                        sub = define(mesh, f"subset{k}", "GeomSubset")
                        sub.SetInfo("apiSchemas", Sdf.TokenListOp.CreateExplicit(["MaterialBindingAPI"]))
                        Sdf.AttributeSpec(sub, "indices", T.IntArray).default = Vt.IntArray.FromNumpy(faces[k::2])
                        Sdf.AttributeSpec(sub, "elementType", T.Token, Sdf.VariabilityUniform).default = "face"
                        Sdf.AttributeSpec(sub, "familyName", T.Token, Sdf.VariabilityUniform).default = "materialBind"
                        Sdf.RelationshipSpec(sub, "material:binding").targetPathList.Prepend(Sdf.Path(f"/Asset/Looks/mat{(m + k + 1) % 4}"))
        layer.defaultPrim = "Asset"
        layer.Save()
    layer, side, pitch = new_set_layer(path, shot_name, placements)
    with Sdf.ChangeBlock():
        for k in range(placements):
            district = f"/World/Set/district{k * 10 // placements}"
            if k * 10 % placements < 10:
                spec = Sdf.CreatePrimInLayer(layer, district)
                spec.specifier, spec.typeName = Sdf.SpecifierDef, "Xform"
            spec = Sdf.CreatePrimInLayer(layer, f"{district}/A{k:05d}")
            spec.specifier, spec.typeName = Sdf.SpecifierDef, "Xform"
            spec.payloadList.Prepend(Sdf.Payload(f"./h_assets/asset{k % assets:02d}.usdc"))
            x, z = -120.0 + pitch * (k % side + 0.5), -300.0 + pitch * (k // side + 0.5)
            translate = Sdf.AttributeSpec(spec, "xformOp:translate", T.Double3)
            if k % moving_every == 0:
                for f in range(F0, F1 + 1):
                    layer.SetTimeSample(translate.path, f, Gf.Vec3d(x + 0.02 * (f - F0), 0.0, z))
            else:
                translate.default = Gf.Vec3d(x, 0.0, z)
            Sdf.AttributeSpec(spec, "xformOp:rotateY", T.Float).default = float(k * 37 % 360)
            Sdf.AttributeSpec(spec, "xformOp:scale", T.Float3).default = Gf.Vec3f(1.0, 1.0, 1.0)
            Sdf.AttributeSpec(spec, "xformOpOrder", T.TokenArray, Sdf.VariabilityUniform).default = \
                Vt.TokenArray(["xformOp:translate", "xformOp:rotateY", "xformOp:scale"])
    layer.Save()
    return placements * meshes, placements * meshes * 2 * len(counts)


MANY_PRIM_SCENES = ("d", "e", "f", "g", "h")


def write_many_prim_scene(out, scene):
    """Writes scene d, e, f, g or h (the module docs) into `out`, beside
    shot_camera.usda; returns its meshes and triangles."""
    path = os.path.join(out, f"scene_{scene}.usdc")
    if scene in MANY_PRIMS:
        return write_many_prims(path, "shot_camera.usda", *MANY_PRIMS[scene])
    if scene == "h":
        return write_layout_set(path, "shot_camera.usda", *LAYOUT_SET)
    return write_production_set(path, "shot_camera.usda", *PRODUCTION_SET, transform_per_mesh=scene == "g")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "out"))
    ap.add_argument("--only", default="shot,a,b,c,d,e,f,g,h", help="comma list of shot, a, b, c, d, e, f, g, h")
    ap.add_argument("--force", action="store_true", help="rewrite existing files")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    want = set(a.only.split(","))
    p = lambda name: os.path.join(a.out, name)
    need = lambda name: a.force or not os.path.exists(p(name))
    if not os.path.exists(p("shot_camera.usda")) or (a.force and "shot" in want):
        write_shot(p("shot_camera.usda"))
        print(f"wrote {p('shot_camera.usda')}: frames {F0}-{F1}")
    for scene, density in (("a", 1), ("b", 100)):
        if scene in want:
            if need(f"city_{scene}.usdc"):
                run_city(p("shot_camera.usda"), p(f"city_{scene}.usdc"), density)
            if need(f"scene_{scene}.usda"):
                write_composed(p(f"scene_{scene}.usda"), [f"./city_{scene}.usdc", "./shot_camera.usda"],
                               f"usdstereo bench scene {scene}: the city (density {density}) over the 240-frame shot.")
    if "c" in want:
        if need("proto_rock.usdc"):
            n = write_rock_asset(p("proto_rock.usdc"))
            print(f"wrote {p('proto_rock.usdc')}: {n} triangles")
        if need("scene_c.usdc"):
            write_scene_c(p("scene_c.usdc"), "proto_rock.usdc", "shot_camera.usda")
            print(f"wrote {p('scene_c.usdc')}: 5000 PointInstancer + 500 native instances")
    for scene in MANY_PRIM_SCENES:
        if scene in want and need(f"scene_{scene}.usdc"):
            n, t = write_many_prim_scene(a.out, scene)
            print(f"wrote {p(f'scene_{scene}.usdc')}: {n} meshes, {t} triangles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
