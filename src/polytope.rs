//! Convex polyhedra given as half-space sets ([`ConvexVolume`]): their
//! boundary as faces, cross-sections, emptiness, and exact subtraction of one
//! convex volume from another as a set of disjoint convex pieces.
//!
//! A point is *inside* a volume when it is inside every half-space
//! (`n·p <= h`, see [`crate::clip::HalfSpace`]). Volumes may be unbounded; the
//! functions that build boundaries take bounds that contain what matters.
//!
//! Every boundary face is a convex polygon wound counter-clockwise seen from
//! outside, so a volume's faces form a closed, consistently oriented mesh.

use glam::DVec3;

use crate::clip::{polygon_area, Aabb, Clipper, HalfSpace};

/// Faces whose area is below this fraction of the bounds' squared size are
/// numerical slivers (a plane that only touches the volume along an edge).
pub const FACE_AREA_FRACTION: f64 = 1e-14;

/// A convex volume: the intersection of its half-spaces.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvexVolume {
    pub planes: Vec<HalfSpace>,
}

impl ConvexVolume {
    pub fn new(planes: Vec<HalfSpace>) -> ConvexVolume {
        ConvexVolume { planes }
    }

    /// The axis-aligned box `b` as a volume.
    pub fn from_aabb(b: &Aabb) -> ConvexVolume {
        let mut planes = Vec::with_capacity(6);
        for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
            planes.push(HalfSpace { normal: axis, offset: axis.dot(b.max) });
            planes.push(HalfSpace { normal: -axis, offset: -axis.dot(b.min) });
        }
        ConvexVolume { planes }
    }

    pub fn contains(&self, p: DVec3, slack: f64) -> bool {
        self.planes.iter().all(|h| h.signed_distance(p) <= slack)
    }

    /// This volume with more half-spaces.
    pub fn and(&self, extra: &[HalfSpace]) -> ConvexVolume {
        let mut planes = self.planes.clone();
        planes.extend_from_slice(extra);
        ConvexVolume { planes }
    }

    /// The intersection of two volumes.
    pub fn intersection(&self, other: &ConvexVolume) -> ConvexVolume {
        self.and(&other.planes)
    }

    /// The cross-section with the plane of depth `d` (a plane parallel to the
    /// convergence plane, `z = -d`), as a convex polygon wound
    /// counter-clockwise seen from the camera; empty when the volume does not
    /// reach that depth.
    pub fn cross_section(&self, depth: f64, extent: f64) -> Vec<DVec3> {
        let z = -depth;
        let e = extent;
        let square = [DVec3::new(-e, -e, z), DVec3::new(e, -e, z), DVec3::new(e, e, z), DVec3::new(-e, e, z)];
        let mut clipper = Clipper::default();
        let kept = clipper.clip(&square, &self.planes);
        dedup_polygon(kept, 1e-12 * e.max(1.0))
    }

    /// The section with an arbitrary plane (`plane`'s boundary), as a convex
    /// polygon wound counter-clockwise seen from the side `plane.normal`
    /// points to; `bounds` must contain the part that matters.
    pub fn section_with(&self, plane: &HalfSpace, bounds: &Aabb) -> Vec<DVec3> {
        let plane = plane.normalized();
        let Some(square) = square_on_plane(&plane, bounds) else { return vec![] };
        let mut clipper = Clipper::default();
        let size = bounds.half_extent().length().max(1e-300);
        dedup_polygon(clipper.clip(&square, &self.planes), 1e-12 * size)
    }

    /// The boundary of the volume as convex faces (outward-wound), cut to the
    /// box `|x|,|y|,|z| <= extent` so unbounded volumes still draw.
    pub fn boundary_faces(&self, extent: f64) -> Vec<Vec<DVec3>> {
        let b = Aabb { min: DVec3::splat(-extent), max: DVec3::splat(extent) };
        self.faces_within(&b)
    }

    /// The boundary faces of `self ∩ bounds` (outward-wound). The box's own
    /// planes only contribute where they cut the volume.
    pub fn faces_within(&self, bounds: &Aabb) -> Vec<Vec<DVec3>> {
        self.faces_with_planes(bounds, usize::MAX).into_iter().map(|(_, f)| f).collect()
    }

    /// Like [`faces_within`](Self::faces_within), with the index (into
    /// `self.planes`, then the 6 box planes) of the plane each face lies on;
    /// the first `limit` faces only (in plane order).
    fn faces_with_planes(&self, bounds: &Aabb, limit: usize) -> Vec<(usize, Vec<DVec3>)> {
        // Duplicate half-spaces (a volume's own plane again as a bound) would
        // give every face twice: keep the first of each.
        let size = bounds.half_extent().length();
        let mut planes: Vec<HalfSpace> = Vec::with_capacity(self.planes.len() + 6);
        // Each kept plane's index in `self.planes` then the box's planes: the
        // indices returned are these, not positions in the deduplicated list.
        let mut original: Vec<usize> = Vec::with_capacity(self.planes.len() + 6);
        for (k, h) in self.planes.iter().chain(ConvexVolume::from_aabb(bounds).planes.iter()).enumerate() {
            let u = h.normalized();
            if !planes.iter().any(|q| {
                let q = q.normalized();
                q.normal.dot(u.normal) > 1.0 - 1e-12 && (q.offset - u.offset).abs() <= 1e-12 * size.max(1.0)
            }) {
                planes.push(*h);
                original.push(k);
            }
        }
        let min_area = FACE_AREA_FRACTION * size * size;
        let mut faces = Vec::new();
        let mut clipper = Clipper::default();
        let mut others = Vec::with_capacity(planes.len());
        for (i, plane) in planes.iter().enumerate() {
            let plane = plane.normalized();
            let Some(square) = square_on_plane(&plane, bounds) else { continue };
            others.clear();
            others.extend(planes.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, h)| *h));
            let face = dedup_polygon(clipper.clip(&square, &others), 1e-9 * size.max(1e-300));
            if face.len() >= 3 && polygon_area(&face) > min_area {
                faces.push((original[i], face));
                if faces.len() == limit {
                    break;
                }
            }
        }
        faces
    }

    /// True when the volume has no interior within `bounds` (it may still
    /// touch them along a face, edge or point).
    pub fn is_empty_within(&self, bounds: &Aabb) -> bool {
        // A plane with the whole box on its outer side (or on it) leaves
        // nothing: the usual answer, at 8 dot products a plane.
        let (lo, hi) = (bounds.min, bounds.max);
        if self.planes.iter().any(|h| {
            // The box's corner deepest inside the half-space.
            let deepest = DVec3::new(
                if h.normal.x > 0.0 { lo.x } else { hi.x },
                if h.normal.y > 0.0 { lo.y } else { hi.y },
                if h.normal.z > 0.0 { lo.z } else { hi.z },
            );
            h.signed_distance(deepest) >= 0.0
        }) {
            return true;
        }
        // A volume with interior has at least 4 faces; a flat or degenerate
        // one has at most the two sides of one polygon. So the search stops
        // at the fourth face (the keep-out asks this of every candidate lot).
        self.faces_with_planes(bounds, 4).len() < 4
    }

    /// The same volume without half-spaces that bound nothing (none of its
    /// faces lies on them), so subtraction does not grow plane lists.
    pub fn simplified(&self, bounds: &Aabb) -> ConvexVolume {
        let n = self.planes.len();
        let mut used = vec![false; n];
        for (i, _) in self.faces_with_planes(bounds, usize::MAX) {
            if i < n {
                used[i] = true;
            }
        }
        ConvexVolume { planes: self.planes.iter().zip(used).filter(|(_, u)| *u).map(|(h, _)| *h).collect() }
    }

    /// `self \ other` as disjoint convex pieces (within `bounds`): piece `i`
    /// is inside `other`'s first `i` planes and outside plane `i`. Exact: the
    /// union of the pieces is exactly the set difference.
    pub fn subtract(&self, other: &ConvexVolume, bounds: &Aabb) -> Vec<ConvexVolume> {
        if self.intersection(other).is_empty_within(bounds) {
            return vec![self.clone()];
        }
        let mut pieces = Vec::new();
        let mut inside: Vec<HalfSpace> = self.planes.clone();
        for plane in &other.planes {
            let piece = ConvexVolume { planes: [inside.as_slice(), &[plane.flipped()]].concat() };
            if !piece.is_empty_within(bounds) {
                pieces.push(piece.simplified(bounds));
            }
            inside.push(*plane);
        }
        pieces
    }
}

/// A square lying in the plane of `h` (unit normal) covering `bounds`, wound
/// so that its normal is the half-space's outward normal.
fn square_on_plane(h: &HalfSpace, bounds: &Aabb) -> Option<[DVec3; 4]> {
    let n = h.normal;
    if n.length_squared() == 0.0 || bounds.is_empty() {
        return None;
    }
    // The point of the plane nearest the box centre.
    let c = bounds.center();
    let origin = c - n * h.signed_distance(c);
    let size = 2.0 * bounds.half_extent().length() + (origin - c).length();
    let u = n.any_orthonormal_vector();
    let v = n.cross(u);
    Some([origin + (-u - v) * size, origin + (u - v) * size, origin + (u + v) * size, origin + (-u + v) * size])
}

/// Removes duplicate vertices (closer than `tol`) and vertices on a
/// straight line between their neighbours, which clipping leaves where a
/// plane runs exactly through an edge.
pub fn dedup_polygon(poly: &[DVec3], tol: f64) -> Vec<DVec3> {
    let mut out: Vec<DVec3> = Vec::with_capacity(poly.len());
    for &p in poly {
        if out.last().is_none_or(|q| q.distance(p) > tol) {
            out.push(p);
        }
    }
    while out.len() > 1 && out[0].distance(*out.last().unwrap()) <= tol {
        out.pop();
    }
    // Collinear vertices: the turn at p is below `tol` in distance terms.
    let mut i = 0;
    while out.len() > 3 && i < out.len() {
        let n = out.len();
        let (a, p, b) = (out[(i + n - 1) % n], out[i], out[(i + 1) % n]);
        let ab = b - a;
        let len = ab.length();
        if len > 0.0 && (p - a).cross(ab).length() / len <= tol {
            out.remove(i);
            i = i.saturating_sub(1);
        } else {
            i += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(lo: f64, hi: f64) -> Aabb {
        Aabb { min: DVec3::splat(lo), max: DVec3::splat(hi) }
    }

    fn volume(faces: &[Vec<DVec3>]) -> f64 {
        // Divergence theorem over a closed, outward-wound surface.
        faces
            .iter()
            .map(|f| (1..f.len() - 1).map(|j| f[0].dot(f[j].cross(f[j + 1]))).sum::<f64>())
            .sum::<f64>()
            / 6.0
    }

    #[test]
    fn a_box_has_six_outward_faces() {
        let b = ConvexVolume::from_aabb(&cube(0.0, 2.0));
        let faces = b.faces_within(&cube(-10.0, 10.0));
        assert_eq!(faces.len(), 6);
        assert!((volume(&faces) - 8.0).abs() < 1e-9, "outward winding gives +8");
    }

    #[test]
    fn emptiness_and_touching() {
        let bounds = cube(-10.0, 10.0);
        let a = ConvexVolume::from_aabb(&cube(0.0, 1.0));
        let b = ConvexVolume::from_aabb(&Aabb { min: DVec3::new(1.0, 0.0, 0.0), max: DVec3::new(2.0, 1.0, 1.0) });
        let c = ConvexVolume::from_aabb(&cube(0.5, 1.5));
        assert!(a.intersection(&b).is_empty_within(&bounds), "face contact has no interior");
        assert!(!a.intersection(&c).is_empty_within(&bounds));
        // The bounds decide too: the unit cube seen only within [2, 3]³ (a
        // plane x <= 1 has the whole box outside), within [1, 2]³ (touching
        // at a corner) and within [0.5, 2]³ (overlapping).
        assert!(a.is_empty_within(&cube(2.0, 3.0)));
        assert!(a.is_empty_within(&cube(1.0, 2.0)));
        assert!(!a.is_empty_within(&cube(0.5, 2.0)));
        // A tilted plane x + y <= 1 against the box [0.4, 1]³: every corner
        // but the two at (0.4, 0.4) is outside, so the face search must still
        // run, and finds the piece near that edge; against [1, 1.5]² × [0, 1]
        // every corner is outside.
        let tilted = ConvexVolume::new(vec![HalfSpace { normal: DVec3::new(1.0, 1.0, 0.0), offset: 1.0 }]);
        assert!(!tilted.is_empty_within(&cube(0.4, 1.0)));
        assert!(tilted.is_empty_within(&Aabb { min: DVec3::new(1.0, 1.0, 0.0), max: DVec3::new(1.5, 1.5, 1.0) }));
    }

    #[test]
    fn simplifying_a_volume_with_a_repeated_plane_keeps_its_planes() {
        // The unit cube's x <= 1 twice, then x >= 0.5: simplification must
        // keep x >= 0.5 (the repeated plane once shifted the indices and
        // dropped it, giving back the whole cube).
        let bounds = cube(-1.0, 2.0);
        let mut planes = ConvexVolume::from_aabb(&cube(0.0, 1.0)).planes;
        planes.insert(0, planes[0]);
        planes.push(HalfSpace { normal: -DVec3::X, offset: -0.5 });
        let v = ConvexVolume::new(planes).simplified(&bounds);
        let pts: Vec<DVec3> = v.faces_within(&bounds).into_iter().flatten().collect();
        let min_x = pts.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
        assert!((min_x - 0.5).abs() < 1e-12, "min x {min_x}");
    }

    #[test]
    fn subtraction_is_exact() {
        // [0,2]^3 minus [1,3]^3 leaves 8 - 1 = 7, in disjoint convex pieces.
        let bounds = cube(-10.0, 10.0);
        let a = ConvexVolume::from_aabb(&cube(0.0, 2.0));
        let b = ConvexVolume::from_aabb(&cube(1.0, 3.0));
        let pieces = a.subtract(&b, &bounds);
        let total: f64 = pieces.iter().map(|p| volume(&p.faces_within(&bounds))).sum();
        assert!((total - 7.0).abs() < 1e-9, "{total}");
        for (i, p) in pieces.iter().enumerate() {
            for q in &pieces[i + 1..] {
                assert!(p.intersection(q).is_empty_within(&bounds));
            }
        }
        // Disjoint: unchanged; contained: nothing left.
        let far = ConvexVolume::from_aabb(&cube(5.0, 6.0));
        assert_eq!(a.subtract(&far, &bounds), vec![a.clone()]);
        assert!(ConvexVolume::from_aabb(&cube(1.2, 1.8)).subtract(&b, &bounds).is_empty());
    }

    #[test]
    fn section_with_a_tilted_plane() {
        let a = ConvexVolume::from_aabb(&cube(0.0, 1.0));
        let diag = HalfSpace { normal: DVec3::new(1.0, 1.0, 0.0), offset: 1.0 };
        let s = a.section_with(&diag, &cube(-5.0, 5.0));
        // The plane x + y = 1 cuts the unit cube in a √2 × 1 rectangle.
        assert_eq!(s.len(), 4);
        assert!((polygon_area(&s) - 2f64.sqrt()).abs() < 1e-9);
    }
}
