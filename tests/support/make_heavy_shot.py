"""Writes a heavy shot for timing `usdstereo annotate` and `usdstereo farm`:
a long street (Y-up, metres) lined with densely tessellated buildings, lamp
posts and a PointInstancer of bollards, with an off-axis StereoCameraAPI
rig dollying down it. The output is the same every run.

    make_heavy_shot.py OUT.usdc [--frames 240] [--buildings 40] [--grid 48] [--block 8] [--hedge 0.05]

`--buildings` per side of the street, each a box whose street facade is a
grid of `--grid` x `--grid` quads (its other faces are coarse), merged by
`--block` into one mesh per city block as sets are often exported (so the
bounding-box culling cannot skip them and every triangle is tested), and
dense wavy hedges along both curbs, where the rivalry zones sweep.
"""
import argparse
import math

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt


def grid_box(size, street_side, n):
    """A closed box of `size` (x, y, z) with its corner at the origin, as
    numpy arrays (points, counts, indices): the face at x = 0 (street_side
    < 0) or x = size.x is an n x n quad grid, the other five faces single
    quads (a set of faces is all detection needs)."""
    sx, sy, sz = size
    fx = 0.0 if street_side < 0 else sx
    ys, zs = np.meshgrid(np.linspace(0, sy, n + 1), np.linspace(0, sz, n + 1), indexing="ij")
    lattice = np.stack([np.full(ys.size, fx), ys.ravel(), zs.ravel()], axis=1)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    quads = np.stack([a, a + 1, a + n + 2, a + n + 1], axis=1) if street_side > 0 else np.stack([a, a + n + 1, a + n + 2, a + 1], axis=1)
    ox = sx if street_side < 0 else 0.0
    faces = [
        [(ox, 0, 0), (ox, sy, 0), (ox, sy, sz), (ox, 0, sz)],
        [(0, 0, 0), (sx, 0, 0), (sx, 0, sz), (0, 0, sz)],
        [(0, sy, 0), (0, sy, sz), (sx, sy, sz), (sx, sy, 0)],
        [(0, 0, 0), (0, sy, 0), (sx, sy, 0), (sx, 0, 0)],
        [(0, 0, sz), (sx, 0, sz), (sx, sy, sz), (0, sy, sz)],
    ]
    base = len(lattice)
    extra = np.array([q for f in faces for q in f], dtype=np.float64)
    extra_idx = base + np.arange(len(extra)).reshape(-1, 4)
    pts = np.concatenate([lattice, extra])
    idx = np.concatenate([quads, extra_idx]).ravel()
    counts = np.full(len(idx) // 4, 4)
    return pts, counts, idx


def cylinder(radius, height, segments, rings):
    pts, counts, idx = [], [], []
    for r in range(rings + 1):
        y = height * r / rings
        for s in range(segments):
            a = 2 * math.pi * s / segments
            pts.append((radius * math.cos(a), y, radius * math.sin(a)))
    for r in range(rings):
        for s in range(segments):
            a = r * segments + s
            b = r * segments + (s + 1) % segments
            counts.append(4)
            idx.extend([a, b, b + segments, a + segments])
    return pts, counts, idx


def mesh(stage, path, data, translate=None):
    pts, counts, idx = data
    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(np.asarray(pts, dtype=np.float32).reshape(-1, 3))))
    m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(np.asarray(counts, dtype=np.int32))))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(np.asarray(idx, dtype=np.int32))))
    m.CreateSubdivisionSchemeAttr("none")
    if translate is not None:
        UsdGeom.Xformable(m).AddTranslateOp().Set(Gf.Vec3d(*translate))
    return m


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--buildings", type=int, default=40)
    ap.add_argument("--grid", type=int, default=48)
    ap.add_argument("--block", type=int, default=8, help="buildings merged into one mesh, as a set exports a city block")
    ap.add_argument("--hedge", type=float, default=0.05, help="hedge lattice spacing in metres (0: no hedges)")
    a = ap.parse_args()
    rng = np.random.default_rng(7)
    stage = Usd.Stage.CreateNew(a.out)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    start, end = 1001, 1000 + a.frames
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(end)
    stage.SetTimeCodesPerSecond(24)
    stage.SetFramesPerSecond(24)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())

    spacing = 9.0
    length = a.buildings * spacing
    half_street = 4.5
    for side, sign in (("L", -1), ("R", 1)):
        for b0 in range(0, a.buildings, a.block):
            pts, counts, idx, base = [], [], [], 0
            for i in range(b0, min(a.buildings, b0 + a.block)):
                depth = 6.0 + 4.0 * rng.random()
                height = 8.0 + 14.0 * rng.random()
                width = spacing - 0.6
                x = -half_street - depth if sign < 0 else half_street
                z = -i * spacing - width
                p, c, ix = grid_box((depth, height, width), sign, a.grid)
                pts.append(p + np.array([x, 0.0, z]))
                counts.append(c)
                idx.append(ix + base)
                base += len(p)
            mesh(stage, f"/World/Buildings/{side}_Block{b0 // a.block:02d}", (np.concatenate(pts), np.concatenate(counts), np.concatenate(idx)))
    # Hedges along both curbs, right where the rivalry zones sweep: a wavy
    # dense sheet per block, so detection clips many triangles every frame.
    if a.hedge > 0:
        block_len = a.block * spacing
        nz, ny = int(block_len / a.hedge), int(1.2 / a.hedge)
        for side, sign in (("L", -1), ("R", 1)):
            for b in range(int(math.ceil(length / block_len))):
                z = -b * block_len - np.linspace(0.0, block_len, nz + 1)
                y = np.linspace(0.0, 1.2, ny + 1)
                Y, Z = np.meshgrid(y, z, indexing="ij")
                X = sign * (2.9 + 0.25 * np.sin(Z * 1.7) * np.cos(Y * 3.1))
                pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
                i, j = np.meshgrid(np.arange(ny), np.arange(nz), indexing="ij")
                q = (i * (nz + 1) + j).ravel()
                idx = np.stack([q, q + 1, q + nz + 2, q + nz + 1], axis=1).ravel()
                mesh(stage, f"/World/Hedges/{side}_Block{b:02d}", (pts, np.full(len(idx) // 4, 4), idx))
    post = cylinder(0.09, 4.5, 48, 24)
    for side, sign in (("L", -1), ("R", 1)):
        for i in range(int(length / 12)):
            mesh(stage, f"/World/Lamps/{side}_{i:03d}", post, (sign * 2.6, 0.0, -6.0 - 12.0 * i))
    # Bollards along both curbs: one prototype, many instances.
    proto_root = "/World/Bollards/Prototypes/Bollard"
    UsdGeom.Xform.Define(stage, proto_root)
    mesh(stage, f"{proto_root}/Body", cylinder(0.12, 0.9, 24, 6))
    n = int(length / 3)
    positions = []
    for sign in (-1, 1):
        for i in range(n):
            positions.append((sign * (half_street - 0.4), 0.0, -2.0 - 3.0 * i))
    pi = UsdGeom.PointInstancer.Define(stage, "/World/Bollards")
    pi.CreatePrototypesRel().SetTargets([Sdf.Path(proto_root)])
    pi.CreateProtoIndicesAttr(Vt.IntArray([0] * len(positions)))
    pi.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(*p) for p in positions]))

    cam = UsdGeom.Camera.Define(stage, "/World/StereoCam")
    prim = cam.GetPrim()
    prim.SetMetadata("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["StereoCameraAPI"]))
    cam.CreateFocalLengthAttr(30.0)
    cam.CreateHorizontalApertureAttr(36.0)
    cam.CreateVerticalApertureAttr(20.25)
    cam.CreateClippingRangeAttr(Gf.Vec2f(0.1, 2000.0))
    prim.CreateAttribute("stereo:interaxial", Sdf.ValueTypeNames.Float).Set(0.065)
    conv = prim.CreateAttribute("stereo:convergenceDistance", Sdf.ValueTypeNames.Float)
    prim.CreateAttribute("stereo:convergenceMode", Sdf.ValueTypeNames.Token, variability=Sdf.VariabilityUniform).Set("offAxis")
    xf = UsdGeom.Xformable(cam)
    translate = xf.AddTranslateOp()
    rotate = xf.AddRotateYOp()
    travel = length - 20.0
    for k in range(a.frames):
        t = start + k
        u = k / max(1, a.frames - 1)
        # A gentle weave across the street, so masks come and go.
        translate.Set(Gf.Vec3d(1.4 * math.sin(6.0 * math.pi * u), 1.7, 4.0 - travel * u), t)
        rotate.Set(6.0 * math.sin(4.0 * math.pi * u), t)
        conv.Set(5.0 + 2.0 * math.sin(2.0 * math.pi * u), t)
    stage.GetRootLayer().Save()
    tris = sum(len(UsdGeom.Mesh(p).GetFaceVertexCountsAttr().Get()) * 2 for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    print(f"wrote {a.out}: {a.frames} frames, about {tris} triangles in meshes, {len(positions)} bollards")


if __name__ == "__main__":
    main()
