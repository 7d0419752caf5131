//! Eye frusta, retinal-rivalry frusta and their cross-sections, as convex
//! half-space sets in rig camera space (see the crate docs for conventions).
//!
//! # Rivalry frusta, exactly, for any rig
//!
//! `F_L`, `F_R` are the eye frusta. The lateral rivalry regions are where one
//! eye sees past the other eye's frame edge:
//!
//! * `RF−_L = F_L ∩ outside(F_R.left) ∩ {d <= C}`: what the left eye sees to
//!   the left of the right eye's left frame edge, in front of the screen.
//! * `RF−_R = F_R ∩ outside(F_L.right) ∩ {d <= C}`, the mirror.
//! * `RF+_L = F_L ∩ outside(F_R.right) ∩ {d >= C}` and `RF+_R` its mirror:
//!   the natural, behind-the-screen rivalry, drawn as guides only.
//!
//! Each is one convex volume. For an off-axis rig the two side planes cross
//! exactly at depth `C`, so `RF−` is a wedge that closes there; for a toe-in
//! rig they cross slightly in front of `C` (the `{d <= C}` plane is then
//! inactive) and nothing of the off-axis shape is assumed. For a parallel rig
//! (`C = ∞`) `RF−` is a strip as wide as the interaxial, out to the far plane.
//! Toe-in rigs also have keystone slivers (above and below the frame, seen by
//! one eye only); those are vertical disparity, which a lateral floating
//! window cannot mask, and are not part of `RF−`.

use glam::{DAffine3, DVec3};

use crate::clip::HalfSpace;
pub use crate::polytope::ConvexVolume;

/// A pinhole camera as USD describes it. Lens quantities share one unit; the
/// clipping range is in scene units.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PinholeCamera {
    pub focal_length: f64,
    pub horizontal_aperture: f64,
    pub vertical_aperture: f64,
    pub horizontal_aperture_offset: f64,
    pub vertical_aperture_offset: f64,
    pub near: f64,
    pub far: f64,
}

impl PinholeCamera {
    /// A camera with its film centred (no aperture offsets).
    pub fn centred(focal_length: f64, horizontal_aperture: f64, vertical_aperture: f64, near: f64, far: f64) -> PinholeCamera {
        PinholeCamera { focal_length, horizontal_aperture, vertical_aperture, horizontal_aperture_offset: 0.0, vertical_aperture_offset: 0.0, near, far }
    }

    /// `k = focalLength / horizontalAperture` (docs/CONTRACT.md §Math): image width per unit
    /// of `x/d`.
    pub fn k(&self) -> f64 {
        self.focal_length / self.horizontal_aperture
    }

    /// The image window edges as slopes `x/d` (left, right) and `y/d`
    /// (bottom, top) in the camera's own space.
    pub fn slopes(&self) -> [f64; 4] {
        let f = self.focal_length;
        [
            (self.horizontal_aperture_offset - 0.5 * self.horizontal_aperture) / f,
            (self.horizontal_aperture_offset + 0.5 * self.horizontal_aperture) / f,
            (self.vertical_aperture_offset - 0.5 * self.vertical_aperture) / f,
            (self.vertical_aperture_offset + 0.5 * self.vertical_aperture) / f,
        ]
    }
}

/// The six planes of a camera's view volume, named.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frustum {
    pub near: HalfSpace,
    pub far: HalfSpace,
    pub left: HalfSpace,
    pub right: HalfSpace,
    pub bottom: HalfSpace,
    pub top: HalfSpace,
}

impl Frustum {
    /// The frustum of `camera` in its own space (looking down -Z), moved into
    /// the target space by `camera_to_target`.
    pub fn new(camera: &PinholeCamera, camera_to_target: &DAffine3) -> Frustum {
        let [l, r, b, t] = camera.slopes();
        // At depth s = -z the window spans x in [l·s, r·s], y in [b·s, t·s];
        // each side plane goes through the eye, its normal pointing out.
        let own = Frustum {
            near: HalfSpace { normal: DVec3::Z, offset: -camera.near },
            far: HalfSpace { normal: -DVec3::Z, offset: camera.far },
            left: HalfSpace { normal: DVec3::new(-1.0, 0.0, -l), offset: 0.0 },
            right: HalfSpace { normal: DVec3::new(1.0, 0.0, r), offset: 0.0 },
            bottom: HalfSpace { normal: DVec3::new(0.0, -1.0, -b), offset: 0.0 },
            top: HalfSpace { normal: DVec3::new(0.0, 1.0, t), offset: 0.0 },
        };
        own.map(|h| h.pushed_forward(camera_to_target))
    }

    fn map(&self, f: impl Fn(&HalfSpace) -> HalfSpace) -> Frustum {
        Frustum {
            near: f(&self.near),
            far: f(&self.far),
            left: f(&self.left),
            right: f(&self.right),
            bottom: f(&self.bottom),
            top: f(&self.top),
        }
    }

    pub fn planes(&self) -> [HalfSpace; 6] {
        [self.near, self.far, self.left, self.right, self.bottom, self.top]
    }
}

/// The half-space `{d <= depth}` (in front of a depth), in rig space.
pub fn nearer_than(depth: f64) -> HalfSpace {
    // d = -z <= depth  <=>  -z <= depth
    HalfSpace { normal: -DVec3::Z, offset: depth }
}

/// The half-space `{d >= depth}` (behind a depth), in rig space.
pub fn farther_than(depth: f64) -> HalfSpace {
    HalfSpace { normal: DVec3::Z, offset: -depth }
}

/// The four rivalry volumes of one frame, plus the eye frusta they come from.
#[derive(Clone, Debug)]
pub struct RivalryFrusta {
    pub left_eye: Frustum,
    pub right_eye: Frustum,
    pub negative_left: ConvexVolume,
    pub negative_right: ConvexVolume,
    pub positive_left: ConvexVolume,
    pub positive_right: ConvexVolume,
}

impl RivalryFrusta {
    /// Builds the rivalry volumes (module docs) from the eye frusta and the
    /// convergence distance (`f64::INFINITY` for a parallel rig).
    pub fn new(left_eye: Frustum, right_eye: Frustum, convergence: f64) -> RivalryFrusta {
        let with = |eye: &Frustum, extra: &[HalfSpace]| {
            let mut planes = eye.planes().to_vec();
            planes.extend_from_slice(extra);
            ConvexVolume { planes }
        };
        let (front, behind): (Vec<HalfSpace>, Vec<HalfSpace>) = if convergence.is_finite() {
            (vec![nearer_than(convergence)], vec![farther_than(convergence)])
        } else {
            (vec![], vec![farther_than(f64::MAX)])
        };
        let cat = |a: HalfSpace, b: &[HalfSpace]| {
            let mut v = vec![a];
            v.extend_from_slice(b);
            v
        };
        RivalryFrusta {
            negative_left: with(&left_eye, &cat(right_eye.left.flipped(), &front)),
            negative_right: with(&right_eye, &cat(left_eye.right.flipped(), &front)),
            positive_left: with(&left_eye, &cat(right_eye.right.flipped(), &behind)),
            positive_right: with(&right_eye, &cat(left_eye.left.flipped(), &behind)),
            left_eye,
            right_eye,
        }
    }

    pub fn negative(&self, side: Side) -> &ConvexVolume {
        match side {
            Side::Left => &self.negative_left,
            Side::Right => &self.negative_right,
        }
    }
}

/// Which eye (and which frame edge) a rivalry region or a mask belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];

    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 36 x 24 aperture, 36 focal: slopes ±0.5 horizontally, ±1/3 vertically.
    fn camera(offset: f64) -> PinholeCamera {
        PinholeCamera {
            focal_length: 36.0,
            horizontal_aperture: 36.0,
            vertical_aperture: 24.0,
            horizontal_aperture_offset: offset,
            vertical_aperture_offset: 0.0,
            near: 0.1,
            far: 1000.0,
        }
    }

    /// An off-axis rig with t = 0.2, C = 10, eyes at x = ∓0.1.
    fn off_axis() -> RivalryFrusta {
        let (t, c, f) = (0.2, 10.0, 36.0);
        let shift = f * (t / 2.0) / c;
        let l = Frustum::new(&camera(shift), &DAffine3::from_translation(DVec3::new(-t / 2.0, 0.0, 0.0)));
        let r = Frustum::new(&camera(-shift), &DAffine3::from_translation(DVec3::new(t / 2.0, 0.0, 0.0)));
        RivalryFrusta::new(l, r, c)
    }

    fn width(poly: &[DVec3]) -> f64 {
        let xs: Vec<f64> = poly.iter().map(|p| p.x).collect();
        xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - xs.iter().cloned().fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn frustum_planes_bound_the_image_window() {
        let f = Frustum::new(&camera(0.0), &DAffine3::IDENTITY);
        // At depth 2 the window spans x in [-1, 1], y in [-2/3, 2/3].
        let v = ConvexVolume { planes: f.planes().to_vec() };
        assert!(v.contains(DVec3::new(0.999, 0.666, -2.0), 0.0));
        assert!(!v.contains(DVec3::new(1.001, 0.0, -2.0), 0.0));
        assert!(!v.contains(DVec3::new(0.0, 0.67, -2.0), 0.0));
        assert!(!v.contains(DVec3::new(0.0, 0.0, -0.05), 0.0)); // before near
        let s = v.cross_section(2.0, 1e3);
        assert_eq!(s.len(), 4);
        assert!((width(&s) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn off_axis_wedge_closes_exactly_at_convergence() {
        let rf = off_axis();
        // Hand-worked: at depth d the left eye's left edge is x = -0.1 - 0.5 d
        // ... shifted by the offset 0.1/10 per unit depth: -0.1 + d(0.01 - 0.5),
        // the right eye's left edge is 0.1 + d(-0.01 - 0.5); the wedge width is
        // their difference, 0.2 (1 - d/10) = t (1 - d/C).
        for d in [1.0, 2.5, 5.0, 9.0] {
            let s = rf.negative_left.cross_section(d, 1e3);
            assert!((width(&s) - 0.2 * (1.0 - d / 10.0)).abs() < 1e-12, "d = {d}");
            assert!((s.iter().map(|p| p.x).fold(f64::INFINITY, f64::min) - (-0.1 + d * (0.01 - 0.5))).abs() < 1e-12);
            let s = rf.negative_right.cross_section(d, 1e3);
            assert!((width(&s) - 0.2 * (1.0 - d / 10.0)).abs() < 1e-12);
        }
        assert!(rf.negative_left.cross_section(10.0, 1e3).len() < 3 || width(&rf.negative_left.cross_section(10.0, 1e3)) < 1e-12);
        assert!(rf.negative_left.cross_section(10.5, 1e3).is_empty());
        // Behind the screen the positive wedge opens as t (d/C - 1).
        let s = rf.positive_left.cross_section(20.0, 1e3);
        assert!((width(&s) - 0.2).abs() < 1e-12);
        assert!(s.iter().all(|p| p.x > 0.0)); // at the right frame edge
    }

    #[test]
    fn negative_rivalry_is_invisible_to_the_other_eye() {
        let rf = off_axis();
        let right = ConvexVolume { planes: rf.right_eye.planes().to_vec() };
        for d in [0.5, 3.0, 7.0] {
            for p in rf.negative_left.cross_section(d, 1e3) {
                // On the boundary at most: never strictly inside F_R.
                assert!(rf.right_eye.left.signed_distance(p) >= -1e-12);
                let _ = right.contains(p, 0.0);
            }
        }
    }

    #[test]
    fn toe_in_wedge_closes_before_convergence() {
        let (t, c) = (0.2_f64, 10.0_f64);
        let a = (t / (2.0 * c)).atan();
        let lm = DAffine3::from_translation(DVec3::new(-t / 2.0, 0.0, 0.0)) * DAffine3::from_rotation_y(-a);
        let rm = DAffine3::from_translation(DVec3::new(t / 2.0, 0.0, 0.0)) * DAffine3::from_rotation_y(a);
        let rf = RivalryFrusta::new(Frustum::new(&camera(0.0), &lm), Frustum::new(&camera(0.0), &rm), c);
        // The optical axes cross at depth C exactly ...
        let axis_l = lm.transform_vector3(-DVec3::Z);
        assert!(((t / 2.0) / axis_l.x * -axis_l.z - c).abs() < 1e-9);
        // ... but the frame edges cross in front of it:
        // d* = t / (tan(a - h) + tan(a + h))... with h the half field of view
        // atan(0.5): tan(a-h) is negative, so d* = t / (tan(a+h) - tan(h-a)).
        let h = 0.5_f64.atan();
        let d_star = t / ((a + h).tan() - (h - a).tan());
        assert!(d_star < c);
        assert!(width(&rf.negative_left.cross_section(0.99 * d_star, 1e3)) > 0.0);
        assert!(rf.negative_left.cross_section(1.01 * d_star, 1e3).is_empty());
    }

    #[test]
    fn boundary_faces_of_a_wedge() {
        let rf = off_axis();
        let faces = rf.negative_left.boundary_faces(2000.0);
        // near, top, bottom, the left eye's left plane, the right eye's left
        // plane, and the left eye's own right plane: closer than
        // t / (2 · 0.51) = 0.196 the eyes' views do not overlap at all, so the
        // wedge reaches the left eye's right edge there. The convergence
        // plane only touches the wedge along an edge.
        assert_eq!(faces.len(), 6);
        let own_right = rf.left_eye.right;
        assert!(faces.iter().any(|f| f.iter().all(|p| own_right.signed_distance(*p).abs() < 1e-9)));
    }
}
