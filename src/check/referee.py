"""The manifold3d referee, run inside usdstereo's embedded interpreter.

It knows nothing of stereo: it intersects meshes with convex volumes given
as half-spaces `n·p <= h`, with manifold3d's exact booleans in double
precision, and reports the smallest value of a linear function (the depth)
over the result. Rust passes raw little-endian bytes; everything here copies
them into writable, aligned numpy arrays (manifold3d rejects read-only
buffers).
"""
import numpy as np
import manifold3d as m3


def _f64(raw, cols):
    return np.frombuffer(raw, dtype="<f8").copy().reshape(-1, cols)


def _trim(solid, planes_raw):
    """solid ∩ {n·p <= h}. manifold3d keeps the side its normal points to
    and takes the offset as a distance along the *unit* normal."""
    for n0, n1, n2, h in _f64(planes_raw, 4):
        length = (n0 * n0 + n1 * n1 + n2 * n2) ** 0.5
        if length == 0:
            continue
        solid = solid.trim_by_plane((-n0 / length, -n1 / length, -n2 / length), -h / length)
        if solid.is_empty():
            break
    return solid


def _u32(raw):
    return np.frombuffer(raw, dtype="<u4").copy().reshape(-1, 3)


def _manifold(points, tris):
    mesh = m3.Mesh64(vert_properties=np.ascontiguousarray(points, dtype=np.float64),
                     tri_verts=np.ascontiguousarray(tris, dtype=np.uint64))
    return m3.Manifold(mesh)


class Referee:
    def __init__(self):
        self.solids = {}
        self.notes = {}

    def add_mesh(self, key, points_raw, tris_raw, shell):
        """Caches the solid for a mesh. A closed 2-manifold is used as is; an
        open surface becomes the union of thin prisms of total thickness
        `shell` around each triangle (its intersection then differs from the
        surface's by at most `shell` along any direction). Returns a note."""
        points, tris = _f64(points_raw, 3), _u32(tris_raw)
        solid = _manifold(points, tris)
        if solid.status() == m3.Error.NoError and not solid.is_empty():
            self.solids[key] = solid
            self.notes[key] = "closed"
            return "closed"
        prisms = []
        for t in tris:
            a, b, c = points[t]
            n = np.cross(b - a, c - a)
            ln = np.linalg.norm(n)
            if ln == 0:
                continue
            off = n / ln * (shell / 2)
            verts = np.array([a - off, b - off, c - off, a + off, b + off, c + off])
            prisms.append(m3.Manifold.hull_points(verts))
        if not prisms:
            self.notes[key] = "degenerate"
            return "degenerate"
        self.solids[key] = m3.Manifold.batch_boolean(prisms, m3.OpType.Add) if len(prisms) > 1 else prisms[0]
        self.notes[key] = "shell"
        return "shell"

    def d_min(self, key, planes_raw, g, g0, lo, hi):
        """min of g·p + g0 over solid ∩ {n·p <= h for each plane}, or None
        when the intersection is empty. `lo`/`hi` bound the solid."""
        solid = self.solids.get(key)
        if solid is None:
            return None
        lo, hi = np.array(lo), np.array(hi)
        pad = 0.01 * max(np.linalg.norm(hi - lo), 1e-9)
        box = _trim(m3.Manifold.cube(tuple(hi - lo + 2 * pad)).translate(tuple(lo - pad)), planes_raw)
        if box.is_empty():
            return None
        hit = solid ^ box
        if hit.is_empty():
            return None
        verts = hit.to_mesh64().vert_properties[:, :3]
        return float(np.min(verts @ np.asarray(g) + g0))

    def section(self, planes_raw, depth, half, delta):
        """The section of the volume at depth `depth` (the plane z = -depth),
        as (area, xmin, xmax, ymin, ymax), by manifold3d's own slicing: a
        block around that plane cut by the planes, then `Manifold.slice`,
        whose CrossSection area and bounds are exact to rounding. (A thin
        slab's volume over its thickness, as before, was off by up to 3e-4
        on sliver sections.) The block reaches `reach` to either side, far
        more than `delta`, so the trim never works on a sliver solid."""
        reach = max(0.25 * depth, 1000 * delta)
        block = m3.Manifold.cube((2 * half, 2 * half, 2 * reach)).translate((-half, -half, -depth - reach))
        block = _trim(block, planes_raw)
        if block.is_empty():
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        cut = block.slice(-depth)
        if cut.is_empty():
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        lo_x, lo_y, hi_x, hi_y = cut.bounds()
        return (cut.area(), lo_x, hi_x, lo_y, hi_y)
