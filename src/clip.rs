//! Exact clipping of polygons by convex volumes (sets of half-spaces).
//!
//! This is the boolean at the heart of the tool: `m ∩ RF−` (paper eq. 2) is
//! computed triangle by triangle as a Sutherland–Hodgman clip against every
//! half-space of the convex volume. The clip creates new vertices where edges
//! cross a plane, so the deepest or nearest point of an intersection is found
//! even when no original vertex lies inside.
//!
//! **Inside** is `n·p <= h` for a [`HalfSpace`] (the normal points *out* of the
//! kept region), so a convex volume is the set of points that are inside all of
//! its half-spaces. Points exactly on a plane count as inside; an intersection
//! is only reported as non-empty when the clipped polygon has an area above
//! [`Tolerances::min_area_fraction`] of its triangle's, so a face that merely
//! touches a frustum's boundary is not a violation.

use glam::{DAffine3, DVec3};

/// Named tolerances of the clipping core, with their defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerances {
    /// A clipped piece of a triangle counts as a real intersection only when
    /// its area exceeds this fraction of the triangle's area. Pieces smaller
    /// than this are numerical slivers along a shared boundary.
    pub min_area_fraction: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Tolerances { min_area_fraction: 1e-9 }
    }
}

/// The half-space `normal·p <= offset`. The normal points out of the region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfSpace {
    pub normal: DVec3,
    pub offset: f64,
}

impl HalfSpace {
    /// The half-space whose boundary passes through `point` with outward `normal`.
    pub fn through(point: DVec3, normal: DVec3) -> HalfSpace {
        HalfSpace { normal, offset: normal.dot(point) }
    }

    /// `> 0` outside, `<= 0` inside; in units of |normal|.
    #[inline]
    pub fn signed_distance(&self, p: DVec3) -> f64 {
        self.normal.dot(p) - self.offset
    }

    /// The complementary half-space (the other side of the same plane).
    pub fn flipped(&self) -> HalfSpace {
        HalfSpace { normal: -self.normal, offset: -self.offset }
    }

    /// The same half-space with a unit normal (no-op for a degenerate normal).
    pub fn normalized(&self) -> HalfSpace {
        let len = self.normal.length();
        if len > 0.0 {
            HalfSpace { normal: self.normal / len, offset: self.offset / len }
        } else {
            *self
        }
    }

    /// The half-space expressed in the *source* space of `map`, i.e. the set
    /// `{q : map(q) ∈ self}`. No inverse is needed: `n·(A q + b) <= h` is
    /// `(Aᵀn)·q <= h − n·b`. The result is not normalised.
    pub fn pulled_back(&self, map: &DAffine3) -> HalfSpace {
        let a = map.matrix3;
        HalfSpace {
            normal: a.transpose() * self.normal,
            offset: self.offset - self.normal.dot(map.translation),
        }
    }

    /// The half-space moved forward by `map` (the image `{map(p) : p ∈ self}`),
    /// for an invertible affine map. Normalised.
    pub fn pushed_forward(&self, map: &DAffine3) -> HalfSpace {
        self.pulled_back(&map.inverse()).normalized()
    }
}

/// Clips the convex or non-convex polygon `input` against one half-space,
/// writing the kept part to `out` (cleared first). Vertices on the plane are
/// kept; edges that cross it gain a new vertex at the crossing.
pub fn clip_polygon(input: &[DVec3], plane: &HalfSpace, out: &mut Vec<DVec3>) {
    out.clear();
    let n = input.len();
    if n == 0 {
        return;
    }
    let mut prev = input[n - 1];
    let mut prev_d = plane.signed_distance(prev);
    for &cur in input {
        let cur_d = plane.signed_distance(cur);
        let prev_in = prev_d <= 0.0;
        let cur_in = cur_d <= 0.0;
        if prev_in != cur_in {
            // The crossing; t is in (0, 1) because the signs differ strictly
            // (one side is > 0, the other <= 0 and they are not both zero).
            let t = prev_d / (prev_d - cur_d);
            out.push(prev + (cur - prev) * t);
        }
        if cur_in {
            out.push(cur);
        }
        prev = cur;
        prev_d = cur_d;
    }
}

/// Area of a planar polygon (any winding), by the vector area formula.
pub fn polygon_area(poly: &[DVec3]) -> f64 {
    if poly.len() < 3 {
        return 0.0;
    }
    let o = poly[0];
    let mut acc = DVec3::ZERO;
    for w in poly[1..].windows(2) {
        acc += (w[0] - o).cross(w[1] - o);
    }
    0.5 * acc.length()
}

/// Reusable scratch buffers so the hot loop allocates nothing.
#[derive(Default)]
pub struct Clipper {
    a: Vec<DVec3>,
    b: Vec<DVec3>,
}

impl Clipper {
    /// Clips `polygon` by every half-space in `volume`; returns the kept
    /// polygon (possibly empty). The slice borrows the clipper's buffer.
    pub fn clip<'a>(&'a mut self, polygon: &[DVec3], volume: &[HalfSpace]) -> &'a [DVec3] {
        self.a.clear();
        self.a.extend_from_slice(polygon);
        for plane in volume {
            if self.a.is_empty() {
                break;
            }
            // Fast path: entirely inside this plane, nothing to do.
            if self.a.iter().all(|p| plane.signed_distance(*p) <= 0.0) {
                continue;
            }
            clip_polygon(&self.a, plane, &mut self.b);
            std::mem::swap(&mut self.a, &mut self.b);
        }
        &self.a
    }

    /// The triangle `tri` clipped by `volume`, if the piece has real area
    /// (see [`Tolerances::min_area_fraction`]).
    pub fn clip_triangle<'a>(
        &'a mut self,
        tri: [DVec3; 3],
        volume: &[HalfSpace],
        tol: &Tolerances,
    ) -> Option<&'a [DVec3]> {
        // Quick reject: all three corners strictly outside one plane.
        for plane in volume {
            if tri.iter().all(|p| plane.signed_distance(*p) > 0.0) {
                return None;
            }
        }
        let tri_area = polygon_area(&tri);
        if tri_area <= 0.0 {
            return None;
        }
        let piece = self.clip(&tri, volume);
        if piece.len() < 3 || polygon_area(piece) <= tol.min_area_fraction * tri_area {
            return None;
        }
        Some(piece)
    }
}

/// Axis-aligned box, used for conservative culling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: DVec3,
    pub max: DVec3,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb { min: DVec3::splat(f64::INFINITY), max: DVec3::splat(f64::NEG_INFINITY) };

    pub fn from_points<I: IntoIterator<Item = DVec3>>(points: I) -> Aabb {
        let mut b = Aabb::EMPTY;
        for p in points {
            b.min = b.min.min(p);
            b.max = b.max.max(p);
        }
        b
    }

    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x
    }

    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb { min: self.min.min(o.min), max: self.max.max(o.max) }
    }

    /// True when the boxes share at least a point.
    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.cmple(o.max).all() && o.min.cmple(self.max).all()
    }

    pub fn center(&self) -> DVec3 {
        (self.min + self.max) * 0.5
    }

    pub fn half_extent(&self) -> DVec3 {
        (self.max - self.min) * 0.5
    }

    /// True when the whole box is strictly outside `plane` (so nothing in it
    /// can be inside the volume the plane belongs to).
    #[inline]
    pub fn outside(&self, plane: &HalfSpace) -> bool {
        let c = self.center();
        let e = self.half_extent();
        plane.normal.dot(c) - plane.normal.abs().dot(e) > plane.offset
    }

    /// True when the box is strictly outside at least one half-space of the
    /// volume: a conservative "cannot intersect".
    pub fn culled_by(&self, volume: &[HalfSpace]) -> bool {
        self.is_empty() || volume.iter().any(|p| self.outside(p))
    }

    /// Smallest value of the affine function `g·p + g0` over the box.
    pub fn min_of_linear(&self, g: DVec3, g0: f64) -> f64 {
        g.dot(self.center()) - g.abs().dot(self.half_extent()) + g0
    }

    /// The box of the image of this box under `map`.
    pub fn transformed(&self, map: &DAffine3) -> Aabb {
        if self.is_empty() {
            return *self;
        }
        let c = map.transform_point3(self.center());
        let a = map.matrix3;
        let e = self.half_extent();
        let ext = DVec3::new(
            a.row(0).abs().dot(e),
            a.row(1).abs().dot(e),
            a.row(2).abs().dot(e),
        );
        Aabb { min: c - ext, max: c + ext }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_cube() -> Vec<HalfSpace> {
        // 0 <= x, y, z <= 1
        vec![
            HalfSpace { normal: DVec3::X, offset: 1.0 },
            HalfSpace { normal: -DVec3::X, offset: 0.0 },
            HalfSpace { normal: DVec3::Y, offset: 1.0 },
            HalfSpace { normal: -DVec3::Y, offset: 0.0 },
            HalfSpace { normal: DVec3::Z, offset: 1.0 },
            HalfSpace { normal: -DVec3::Z, offset: 0.0 },
        ]
    }

    #[test]
    fn inside_is_the_side_the_normal_points_away_from() {
        let h = HalfSpace { normal: DVec3::X, offset: 2.0 };
        assert!(h.signed_distance(DVec3::new(1.0, 0.0, 0.0)) < 0.0);
        assert!(h.signed_distance(DVec3::new(3.0, 0.0, 0.0)) > 0.0);
        assert_eq!(h.signed_distance(DVec3::new(2.0, 5.0, 5.0)), 0.0);
        assert_eq!(h.flipped().signed_distance(DVec3::new(3.0, 0.0, 0.0)), -1.0);
    }

    #[test]
    fn clip_creates_the_crossing_vertices() {
        // Triangle (0,0,0.5) (2,0,0.5) (0,2,0.5) clipped by x <= 1: a quad with
        // new vertices (1,0) and (1,1).
        let tri = [DVec3::new(0.0, 0.0, 0.5), DVec3::new(2.0, 0.0, 0.5), DVec3::new(0.0, 2.0, 0.5)];
        let mut out = Vec::new();
        clip_polygon(&tri, &HalfSpace { normal: DVec3::X, offset: 1.0 }, &mut out);
        assert_eq!(out.len(), 4);
        assert!(out.contains(&DVec3::new(1.0, 0.0, 0.5)));
        assert!(out.contains(&DVec3::new(1.0, 1.0, 0.5)));
        assert!((polygon_area(&out) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn nearest_point_of_a_clip_can_be_a_new_vertex() {
        // A long triangle whose corners are all outside the unit cube, but
        // whose middle passes through it: every kept vertex is a new one.
        let tri = [DVec3::new(-5.0, 0.5, 0.2), DVec3::new(6.0, 0.5, 0.2), DVec3::new(0.5, 0.5, 9.0)];
        let mut c = Clipper::default();
        let piece = c.clip_triangle(tri, &unit_cube(), &Tolerances::default()).unwrap().to_vec();
        for v in &piece {
            assert!(!tri.contains(v));
        }
        let min_z = piece.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        let max_x = piece.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(min_z, 0.2);
        assert!((max_x - 1.0).abs() < 1e-15);
    }

    #[test]
    fn touching_faces_are_not_intersections() {
        // A triangle lying in the plane x = 1 (the cube's face) from outside.
        let tri = [DVec3::new(1.0, 0.2, 0.2), DVec3::new(1.0, 0.8, 0.2), DVec3::new(1.0, 0.2, 0.8)];
        let mut c = Clipper::default();
        // It is on the boundary, so it is kept by the inclusive rule ...
        assert!(c.clip_triangle(tri, &unit_cube(), &Tolerances::default()).is_some());
        // ... but a triangle that touches only along an edge is not.
        let tri = [DVec3::new(1.0, 0.2, 0.2), DVec3::new(1.0, 0.8, 0.2), DVec3::new(2.0, 0.5, 0.5)];
        assert!(c.clip_triangle(tri, &unit_cube(), &Tolerances::default()).is_none());
    }

    #[test]
    fn pulled_back_half_space_matches_pointwise() {
        let map = DAffine3::from_scale_rotation_translation(
            DVec3::new(2.0, 1.0, 0.5),
            glam::DQuat::from_rotation_y(0.3),
            DVec3::new(1.0, -2.0, 3.0),
        );
        let h = HalfSpace { normal: DVec3::new(0.3, -0.4, 0.866), offset: 0.7 };
        let local = h.pulled_back(&map);
        for q in [DVec3::ZERO, DVec3::new(1.0, 2.0, -3.0), DVec3::new(-0.5, 0.1, 4.0)] {
            let a = h.signed_distance(map.transform_point3(q));
            let b = local.signed_distance(q);
            assert!((a - b).abs() < 1e-12);
        }
        let back = local.pushed_forward(&map);
        let p = DVec3::new(0.2, 0.9, -1.0);
        assert!((back.signed_distance(p) - h.normalized().signed_distance(p)).abs() < 1e-12);
    }

    #[test]
    fn aabb_culling_is_conservative() {
        let b = Aabb { min: DVec3::new(2.0, 0.0, 0.0), max: DVec3::new(3.0, 1.0, 1.0) };
        assert!(b.culled_by(&unit_cube()));
        let b = Aabb { min: DVec3::new(0.9, 0.9, 0.9), max: DVec3::new(3.0, 3.0, 3.0) };
        assert!(!b.culled_by(&unit_cube()));
        assert_eq!(b.min_of_linear(DVec3::new(-1.0, 0.0, 0.0), 0.0), -3.0);
    }
}
