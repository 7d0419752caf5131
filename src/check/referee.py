"""The manifold3d referee, run inside usdstereo's embedded interpreter.

It is independent of the tool's geometry: from the shot's own camera
parameters (what the stage authors, handed over as JSON by `check`), it
builds each frame's eye frusta and retinal-rivalry volumes itself, from the
frusta's corner points, in world space. It then intersects meshes with those
volumes by manifold3d's exact booleans in double precision and reports the
smallest depth over the result. The one thing it takes from the tool is the
depth measure (world to rig-centre camera space, d = -z), which the contract
defines rather than computes.

Conventions (docs/CONTRACT.md §Math, written again here because this file is
its own implementation): a camera looks down its -Z with +Y up; at distance s
the film window spans x in [(o_x - a_x/2) s / f, (o_x + a_x/2) s / f] and y
likewise with the vertical aperture and offset; lens quantities share one
unit; the clipping range is in scene units. A StereoCameraAPI camera's world
transform is made rigid (Gram-Schmidt on x then y); its eyes sit at x = -t/2
(left) and +t/2 (right) of the rig centre, which is the camera itself or,
with `stereo:pivot` left/right, t/2 to the camera's right/left. Off-axis
eyes shift their film toward the centre line so that both windows meet at
depth C; toe-in eyes look at the point (0, 0, -C) of the rig centre; parallel
eyes do neither. A left/right camera pair is taken as authored (its world
transforms, its films).

    RF-_L = F_L ∩ outside(F_R's left side) [∩ {d <= C}]
    RF-_R = F_R ∩ outside(F_L's right side) [∩ {d <= C}]

Mesh data: Rust passes raw little-endian bytes; everything here copies them
into writable, aligned numpy arrays (manifold3d rejects read-only buffers).

A closed 2-manifold is intersected as a solid (m ∩ V, whose extreme depth
is at a vertex of the result). An open surface (a ground plane, a single
wall) is not a solid: each of its triangles is intersected exactly in its
own plane instead, by slicing the volume there (`Manifold.slice`) and
intersecting the section with the triangle as a `CrossSection`, so no
thickness is invented (a thin shell, as before, moved the answer by
thickness / sin(angle) at grazing angles).
"""
import json

import numpy as np
import manifold3d as m3


def _f64(raw, cols):
    return np.frombuffer(raw, dtype="<f8").copy().reshape(-1, cols)


def _u32(raw):
    return np.frombuffer(raw, dtype="<u4").copy().reshape(-1, 3)


def _affine(rows):
    """(M, b) of p -> M p + b from 12 numbers, three rows of [M | b]."""
    a = np.asarray(rows, dtype=np.float64).reshape(3, 4)
    return a[:, :3].copy(), a[:, 3].copy()


def _rigid(M):
    x = M[:, 0] / np.linalg.norm(M[:, 0])
    y = M[:, 1] - x * (x @ M[:, 1])
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


# --- the volumes, from the cameras -------------------------------------------

# Corner order: index = 4*far + 2*top + right (near/far, bottom/top, left/right).
_FACES = {
    "near": (0, 1, 2), "far": (4, 5, 6),
    "left": (0, 2, 4), "right": (1, 3, 5),
    "bottom": (0, 1, 4), "top": (2, 3, 6),
}


def _corners(cam, M, b):
    """The 8 corners of a camera's view volume in world space."""
    f = cam["focal_length"]
    xs = [(cam["horizontal_aperture_offset"] + s * 0.5 * cam["horizontal_aperture"]) / f for s in (-1, 1)]
    ys = [(cam["vertical_aperture_offset"] + s * 0.5 * cam["vertical_aperture"]) / f for s in (-1, 1)]
    out = []
    for depth in (cam["near"], cam["far"]):
        for y in ys:
            for x in xs:
                out.append(M @ np.array([x * depth, y * depth, -depth]) + b)
    return np.array(out)


def _frustum(cam, M, b):
    """{name: (n, h)} with the inside n·p <= h, each plane through three
    corners and turned so the corners' centroid is inside."""
    c = _corners(cam, M, b)
    centre = c.mean(axis=0)
    planes = {}
    for name, (i, j, k) in _FACES.items():
        n = np.cross(c[j] - c[i], c[k] - c[i])
        n = n / np.linalg.norm(n)
        h = n @ c[i]
        if n @ centre > h:
            n, h = -n, -h
        planes[name] = (n, h)
    return planes


def _camera_eyes(desc):
    """The two eyes as (camera, M, b) in world space, from the description."""
    if desc["kind"] == "pair":
        return [(e, *_affine(e["to_world"])) for e in (desc["left"], desc["right"])]
    cam = desc["camera"]
    M, b = _affine(cam["to_world"])
    R = _rigid(M)
    t, C, mode = desc["interaxial"], desc["convergence"], desc["mode"]
    shift = {"center": 0.0, "left": 0.5 * t, "right": -0.5 * t}[desc["pivot"]]
    centre = b + R @ np.array([shift, 0.0, 0.0])
    eyes = []
    for sign in (-1.0, 1.0):
        eye = dict(cam)
        position = centre + R @ np.array([sign * 0.5 * t, 0.0, 0.0])
        basis = R
        if mode == "offAxis":
            # The window centre of this eye sits on the rig's centre line at
            # depth C: x = -sign·t/2 seen from the eye, so its film shifts
            # by f·(-sign·t/2)/C.
            eye["horizontal_aperture_offset"] = cam["horizontal_aperture_offset"] - sign * cam["focal_length"] * 0.5 * t / C
        elif mode == "toeIn":
            target = centre + R @ np.array([0.0, 0.0, -C])
            back = position - target
            z = back / np.linalg.norm(back)
            x = np.cross(R[:, 1], z)
            x = x / np.linalg.norm(x)
            basis = np.column_stack([x, np.cross(z, x), z])
        eyes.append((eye, basis, position))
    return eyes


def _bounded_solid(planes, lo, hi, pad=0.01):
    """The box [lo, hi], grown by `pad` of its diagonal, cut to {n·p <= h}."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    pad = pad * max(np.linalg.norm(hi - lo), 1e-9)
    solid = m3.Manifold.cube(tuple(hi - lo + 2 * pad)).translate(tuple(lo - pad))
    for n, h in planes:
        length = np.linalg.norm(n)
        if length == 0:
            continue
        # manifold3d keeps the side its normal points to and takes the offset
        # along the unit normal.
        solid = solid.trim_by_plane(tuple(-n / length), -h / length)
        if solid.is_empty():
            break
    return solid


class Frame:
    """One frame's volumes, world space, and the depth measure."""

    def __init__(self, desc):
        eyes = _camera_eyes(desc)
        self.world_to_rig = _affine(desc["world_to_rig"])
        W, w = self.world_to_rig
        left, right = (_frustum(*e) for e in eyes)
        flip = lambda p: (-p[0], -p[1])  # noqa: E731
        front = []
        C = desc.get("convergence")
        if C is not None:
            # d <= C, with d = -(W p + w)_z: -W[2]·p <= C + w_z.
            front = [(-W[2], C + w[2])]
        self.volumes = {
            "eye_left": list(left.values()),
            "eye_right": list(right.values()),
            "rf_left": list(left.values()) + [flip(right["left"])] + front,
            "rf_right": list(right.values()) + [flip(left["right"])] + front,
        }
        # Every volume lies inside its eye's view volume: the eye's corners
        # (rig space) bound it.
        self.eye_corners = {
            "left": np.array([W @ p + w for p in _corners(*eyes[0])]),
            "right": np.array([W @ p + w for p in _corners(*eyes[1])]),
        }

    def planes_in(self, name, M, b):
        """The volume's planes pulled back through p = M x + b."""
        return [(M.T @ n, h - n @ b) for n, h in self.volumes[name]]

    def depth_in(self, M, b):
        """(g, g0) with d = g·x + g0 for p = M x + b."""
        W, w = self.world_to_rig
        return -(M.T @ W[2]), -(W[2] @ b + w[2])

    def rig_box(self, name):
        """The volume's bounds in rig space, (lo, hi), or None if empty."""
        W, w = self.world_to_rig
        Wi = np.linalg.inv(W)
        corners = self.eye_corners["left" if name.endswith("left") else "right"]
        solid = _bounded_solid(self.planes_in(name, Wi, -Wi @ w), corners.min(axis=0), corners.max(axis=0))
        if solid.is_empty():
            return None
        box = solid.bounding_box()
        return (tuple(box[:3]), tuple(box[3:]))


class Referee:
    def __init__(self):
        self.solids = {}
        self.open = {}
        self.notes = {}
        self.frames = {}

    def set_frame(self, index, description):
        """Builds frame `index`'s volumes from its camera description (JSON)."""
        self.frames[index] = Frame(json.loads(description))

    def volume_box(self, index, name):
        return self.frames[index].rig_box(name)

    def add_mesh(self, key, points_raw, tris_raw):
        """Caches a mesh: "closed" (a solid), "open" (a surface, refereed
        per triangle) or "degenerate" (no area). Returns the note."""
        points, tris = _f64(points_raw, 3), _u32(tris_raw)
        mesh = m3.Mesh64(vert_properties=np.ascontiguousarray(points), tri_verts=np.ascontiguousarray(tris, dtype=np.uint64))
        solid = m3.Manifold(mesh)
        if solid.status() == m3.Error.NoError and not solid.is_empty():
            self.solids[key] = solid
            self.notes[key] = "closed"
            return "closed"
        a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
        normals = np.cross(b - a, c - a)
        lengths = np.linalg.norm(normals, axis=1)
        keep = lengths > 0
        if not keep.any():
            self.notes[key] = "degenerate"
            return "degenerate"
        self.open[key] = (np.stack([a[keep], b[keep], c[keep]], axis=1), normals[keep] / lengths[keep][:, None])
        self.notes[key] = "open"
        return "open"

    def d_min(self, key, index, name, local_to_world, lo, hi, sign):
        """min of sign·d over mesh ∩ volume `name` of frame `index`, the mesh
        placed by `local_to_world` (12 numbers, rows of [M | b]), or None
        when the intersection is empty. `lo`/`hi` bound the mesh."""
        frame = self.frames[index]
        M, b = _affine(local_to_world)
        planes = frame.planes_in(name, M, b)
        g, g0 = frame.depth_in(M, b)
        g, g0 = sign * g, sign * g0
        box = _bounded_solid(planes, lo, hi)
        if box.is_empty():
            return None
        if key in self.solids:
            hit = self.solids[key] ^ box
            if hit.is_empty():
                return None
            verts = hit.to_mesh64().vert_properties[:, :3]
            return float(np.min(verts @ g + g0))
        return self._open_d_min(key, planes, box, g, g0)

    def _open_d_min(self, key, planes, box, g, g0):
        tris, normals = self.open[key]
        # A triangle wholly outside one plane cannot meet the volume.
        inside = np.ones(len(tris), dtype=bool)
        for n, h in planes:
            inside &= ~np.all(tris @ n > h, axis=1)
        best = None
        for tri, normal in zip(tris[inside], normals[inside]):
            # A rotation taking the triangle's normal to +z, its first vertex
            # to the origin: the triangle's plane becomes z = 0.
            u = tri[1] - tri[0]
            u = u / np.linalg.norm(u)
            v = np.cross(normal, u)
            R = np.array([u, v, normal])
            moved = box.transform(np.column_stack([R, -R @ tri[0]]))
            section = moved.slice(0.0)
            if section.is_empty():
                continue
            flat = (tri - tri[0]) @ R.T
            hit = section ^ m3.CrossSection([np.ascontiguousarray(flat[:, :2])])
            for poly in hit.to_polygons():
                if len(poly) == 0:
                    continue
                world = tri[0] + np.asarray(poly) @ R[:2]
                d = float(np.min(world @ g + g0))
                best = d if best is None else min(best, d)
        return best

    def section(self, index, name, depth, half, delta):
        """The section of volume `name` at rig depth `depth` (the plane
        z = -depth), as (area, xmin, xmax, ymin, ymax), by manifold3d's own
        slicing: a block around that plane cut by the planes, then
        `Manifold.slice`, whose CrossSection area and bounds are exact to
        rounding. The block reaches `reach` to either side, far more than
        `delta`, so the trim never works on a sliver solid."""
        frame = self.frames[index]
        W, w = frame.world_to_rig
        Wi = np.linalg.inv(W)
        planes = frame.planes_in(name, Wi, -Wi @ w)
        reach = max(0.25 * depth, 1000 * delta)
        block = _bounded_solid(planes, (-half, -half, -depth - reach), (half, half, -depth + reach), pad=0.0)
        if block.is_empty():
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        cut = block.slice(-depth)
        if cut.is_empty():
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        lo_x, lo_y, hi_x, hi_y = cut.bounds()
        return (cut.area(), lo_x, hi_x, lo_y, hi_y)
