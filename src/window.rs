//! The floating window: where each side's mask goes on every frame, and its
//! shape (paper eq. 3: `fw = patch ∩ RF−`).
//!
//! * [`MaskMode::Exact`]: a mask on exactly the frames where its side
//!   violates, at `d_min − ε` ([`MaskTolerances`]), the cross-section of `RF−`
//!   there. This is the raw, per-frame answer.
//! * [`MaskMode::Smooth`]: the mask may move toward the camera at once (it
//!   must cover a new violation on the frame it appears) but moves back by at
//!   most [`SmoothParams::ease_rate`] of the screen width in parallax per
//!   frame, until it reaches the screen plane, where `RF−` (and so the mask)
//!   has no width left. It never stands behind that frame's exact depth, so it
//!   never uncovers a violation; it shows on every frame where it has width.
//!
//! A mask at depth `D` covers everything of `RF−` behind it from its own eye:
//! `RF−` narrows with depth in that eye's image (`u ∈ [a, a' + t/D]`), so the
//! section at `D` hides every deeper point of `RF−`, and it lies outside the
//! other eye's frustum, which never sees it.

use glam::DVec3;

use crate::detect::FrameResult;
use crate::frustum::Side;
use crate::rig::StereoRig;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaskMode {
    Exact,
    Smooth,
}

impl MaskMode {
    /// Every mode, in the order `--help` lists them.
    pub const ALL: [MaskMode; 2] = [MaskMode::Exact, MaskMode::Smooth];

    pub fn name(self) -> &'static str {
        match self {
            MaskMode::Exact => "exact",
            MaskMode::Smooth => "smooth",
        }
    }
}

impl std::str::FromStr for MaskMode {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MaskMode::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| format!("'{s}' is not a mask mode (exact or smooth)"))
    }
}

/// How far in front of the nearest violating point a mask stands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaskTolerances {
    /// ε as a fraction of `d_min` (0.01 % by default: far below what anyone
    /// sees, far above float noise at production depths).
    pub depth_gap_fraction: f64,
}

impl Default for MaskTolerances {
    fn default() -> Self {
        MaskTolerances { depth_gap_fraction: 1e-4 }
    }
}

/// Parameters of [`MaskMode::Smooth`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmoothParams {
    /// The largest change of the mask's screen parallax from one frame to the
    /// next while it eases back, as a fraction of the screen width.
    pub ease_rate: f64,
}

impl Default for SmoothParams {
    fn default() -> Self {
        // 0.1 % of the screen width per frame: 2.4 %/s at 24 fps, a slow drift
        // that a viewer reads as the window moving, not a jump.
        SmoothParams { ease_rate: 0.001 }
    }
}

/// The mask depth of one side on every frame (`None`: no mask that frame).
pub fn mask_depths(
    results: &[FrameResult],
    rigs: &[StereoRig],
    side: Side,
    mode: MaskMode,
    tol: &MaskTolerances,
    smooth: &SmoothParams,
) -> Vec<Option<f64>> {
    let exact: Vec<Option<f64>> = results
        .iter()
        .zip(rigs)
        .map(|(r, rig)| r.side(side).d_min.map(|d| exact_mask_depth(d, rig.near, tol)))
        .collect();
    match mode {
        MaskMode::Exact => exact,
        MaskMode::Smooth => smooth_depths(&exact, rigs, smooth),
    }
}

/// The mask depth of both sides on every frame: what the annotate layer,
/// the review pictures, the 2D export and the referee all use.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct MaskSeries {
    pub left: Vec<Option<f64>>,
    pub right: Vec<Option<f64>>,
}

impl MaskSeries {
    /// Both sides placed by `mode` with the default tolerances.
    pub fn place(results: &[FrameResult], rigs: &[StereoRig], mode: MaskMode, ease_rate: f64) -> MaskSeries {
        let tol = MaskTolerances::default();
        let smooth = SmoothParams { ease_rate };
        MaskSeries {
            left: mask_depths(results, rigs, Side::Left, mode, &tol, &smooth),
            right: mask_depths(results, rigs, Side::Right, mode, &tol, &smooth),
        }
    }

    /// One side's series.
    pub fn side(&self, side: Side) -> &[Option<f64>] {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

/// `d_min − ε`, kept in front of the near plane is impossible (the violation
/// itself is inside the frustum), so it is only kept *behind* it.
pub fn exact_mask_depth(d_min: f64, near: f64, tol: &MaskTolerances) -> f64 {
    let d = d_min * (1.0 - tol.depth_gap_fraction);
    if d > near {
        d
    } else {
        // The violation starts right at the near plane: halfway is the best
        // that is both in front of it and visible.
        near + 0.5 * (d_min - near)
    }
}

/// The smooth series in inverse depth `w = 1/D`, where parallax is linear:
/// `P/Ws = k t (1/C − w)`.
fn smooth_depths(exact: &[Option<f64>], rigs: &[StereoRig], params: &SmoothParams) -> Vec<Option<f64>> {
    let mut out = Vec::with_capacity(exact.len());
    let mut w_prev: Option<f64> = None;
    for (e, rig) in exact.iter().zip(rigs) {
        let rest = 1.0 / rig.convergence; // the screen plane; 0 for parallel rigs
        let eased = w_prev.map(|w| w - params.ease_rate / (rig.k * rig.interaxial));
        // The exact depth itself wins whenever it is nearer than the eased
        // one, so a covering mask is bit-for-bit the exact mask.
        let depth = match (*e, eased) {
            (Some(d), Some(w)) if w > 1.0 / d => Some(1.0 / w),
            (Some(d), _) => Some(d),
            (None, Some(w)) if w > rest => Some(1.0 / w),
            _ => None,
        };
        w_prev = depth.map(|d| 1.0 / d);
        out.push(depth);
    }
    out
}

/// The mask quad of `side` at `depth`: the cross-section of `RF−` there, in
/// rig space, wound counter-clockwise seen from the camera, starting at the
/// bottom corner on the frame edge. `None` when `RF−` has no width there.
pub fn mask_quad(rig: &StereoRig, side: Side, depth: f64) -> Option<[DVec3; 4]> {
    let frusta = rig.frusta();
    let section = frusta.negative(side).cross_section(depth, section_extent(rig, depth));
    quad_of(&section)
}

/// The quad of `side` on a frame where that side has no mask: the mask
/// collapsed to zero width on its own eye's outer frame edge at `depth` (the
/// left eye's left edge, the right eye's right edge), in rig space, wound and
/// ordered like [`mask_quad`]. It covers no pixel of either eye by its
/// geometry alone, for clients that ignore animated `visibility` (Blender's
/// USD importer, baked farm renders); interpolated towards a neighbouring
/// frame's mask it slides in from the frame edge. `depth` is clamped into
/// the eye's clipping range, so the edge always exists, and to the screen
/// plane, where `RF−` closes, so the edge stays outside the other eye's view.
pub fn collapsed_quad(rig: &StereoRig, side: Side, depth: f64) -> [DVec3; 4] {
    let eye = match side {
        Side::Left => rig.left,
        Side::Right => rig.right,
    };
    let depth = depth.min(rig.convergence).clamp(rig.near.max(eye.camera.near), rig.far.min(eye.camera.far));
    let frustum = crate::frustum::ConvexVolume { planes: eye.frustum().planes().to_vec() };
    let section = frustum.cross_section(depth, section_extent(rig, depth));
    let z = -depth;
    if section.len() < 3 {
        return [DVec3::new(0.0, 0.0, z); 4];
    }
    // The outer edge: the section's vertices on the eye's outer side plane.
    let plane = match side {
        Side::Left => eye.frustum().left,
        Side::Right => eye.frustum().right,
    }
    .normalized();
    let scale = depth + section.iter().map(|p| p.length()).fold(0.0, f64::max);
    let edge: Vec<DVec3> = section.iter().copied().filter(|p| plane.signed_distance(*p).abs() <= EDGE_TOLERANCE * scale).collect();
    let by_height = |a: &&DVec3, b: &&DVec3| a.y.partial_cmp(&b.y).unwrap();
    let (Some(bottom), Some(top)) = (edge.iter().min_by(by_height), edge.iter().max_by(by_height)) else {
        return [DVec3::new(0.0, 0.0, z); 4];
    };
    let (bottom, top) = (*bottom, *top);
    [bottom, bottom, top, top]
}

/// Distance from the eye's outer side plane, relative to the section's size,
/// within which a section vertex counts as on that frame edge (the clipper's
/// rounding; far below a pixel).
const EDGE_TOLERANCE: f64 = 1e-9;

/// Half-size of the square the cross-section is cut from: far larger than
/// the frame at that depth.
pub fn section_extent(rig: &StereoRig, depth: f64) -> f64 {
    let slopes = rig.left.camera.slopes().iter().chain(rig.right.camera.slopes().iter()).fold(1.0_f64, |m, s| m.max(s.abs()));
    4.0 * (depth * slopes + rig.interaxial).max(1.0)
}

/// Reduces a convex cross-section to the 4 points of the contract. An
/// off-axis or parallel section is exactly a rectangle; a toe-in one a
/// trapezoid. Should the near plane cut a corner (more than 4 points), the
/// quad is the bounding rectangle in the section's plane, which covers it.
fn quad_of(section: &[DVec3]) -> Option<[DVec3; 4]> {
    // A NaN or infinite corner (a NaN depth, an overflowing rig) is no
    // mask; `!(area > 0)` also refuses a NaN area.
    if section.len() < 3 || !section.iter().all(|p| p.is_finite()) || !(crate::clip::polygon_area(section) > 0.0) {
        return None;
    }
    let bounds = |f: fn(&DVec3) -> f64| {
        section.iter().map(f).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
    };
    let z = section[0].z;
    if section.len() == 4 {
        // Rotate so the quad starts at its bottom-left corner.
        let start = (0..4)
            .min_by(|&a, &b| {
                let ka = section[a].x + section[a].y;
                let kb = section[b].x + section[b].y;
                ka.total_cmp(&kb)
            })
            .unwrap();
        return Some(std::array::from_fn(|i| section[(start + i) % 4]));
    }
    let (x0, x1) = bounds(|p| p.x);
    let (y0, y1) = bounds(|p| p.y);
    Some([DVec3::new(x0, y0, z), DVec3::new(x1, y0, z), DVec3::new(x1, y1, z), DVec3::new(x0, y1, z)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::SideResult;
    use crate::frustum::PinholeCamera;
    use proptest::prelude::*;

    /// Any float, NaN and the infinities often (issue 12: a NaN once
    /// panicked in `partial_cmp().unwrap()`).
    fn any_coordinate() -> impl Strategy<Value = f64> {
        prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), -1e3..1e3f64, any::<f64>()]
    }

    proptest! {
        #[test]
        fn quads_of_any_points_never_panic(xs in prop::collection::vec(any_coordinate(), 9..=24)) {
            let pts: Vec<DVec3> = xs.chunks_exact(3).map(|c| DVec3::new(c[0], c[1], c[2])).collect();
            if let Some(q) = quad_of(&pts) {
                prop_assert!(q.iter().all(|p| p.is_finite()));
            }
        }

        #[test]
        fn mask_quads_at_any_depth_never_panic(depth in any_coordinate()) {
            if let Some(q) = mask_quad(&rig(), Side::Left, depth) {
                prop_assert!(q.iter().all(|p| p.is_finite()));
            }
        }
    }

    #[test]
    fn a_quad_with_a_nan_corner_is_no_mask() {
        let mut q = vec![DVec3::new(0.0, 0.0, -1.0), DVec3::new(1.0, 0.0, -1.0), DVec3::new(1.0, 1.0, -1.0), DVec3::new(0.0, 1.0, -1.0)];
        assert!(quad_of(&q).is_some());
        q[2].x = f64::NAN;
        assert_eq!(quad_of(&q), None);
        assert_eq!(mask_quad(&rig(), Side::Left, f64::NAN), None);
    }

    fn rig() -> StereoRig {
        crate::rig::test_rig(
            PinholeCamera::centred(18.0, 36.0, 24.0, 0.5, 1000.0),
            0.2,
            10.0,
        )
    }

    fn results(left: &[Option<f64>]) -> Vec<FrameResult> {
        left.iter()
            .enumerate()
            .map(|(i, d)| FrameResult {
                time: i as f64,
                left: SideResult { d_min: *d, violations: vec![] },
                right: SideResult::default(),
            })
            .collect()
    }

    #[test]
    fn exact_mask_is_the_wedge_section_just_in_front() {
        let r = rig();
        let d = exact_mask_depth(4.0, r.near, &MaskTolerances::default());
        assert!((d - 4.0 * (1.0 - 1e-4)).abs() < 1e-15);
        let q = mask_quad(&r, Side::Left, 4.0).unwrap();
        // Section of the left wedge at depth 4: x in [-0.1 - 3.96, 0.1 - 4.04]
        // (width t(1 - d/C) = 0.12), y in ±(2/3)·4 (slope 12/18).
        let xs: Vec<f64> = q.iter().map(|p| p.x).collect();
        let min = xs.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!((min + 4.06).abs() < 1e-12 && (max + 3.94).abs() < 1e-12);
        assert!(q.iter().all(|p| (p.z + 4.0).abs() < 1e-12));
        assert!(q.iter().any(|p| (p.y - 8.0 / 3.0).abs() < 1e-12));
        assert!(q[0].distance(DVec3::new(-4.06, -8.0 / 3.0, -4.0)) < 1e-12);
        // At convergence the wedge has no width: no mask.
        assert!(mask_quad(&r, Side::Left, 10.0).is_none());
        // The mask near the near plane stays behind it.
        assert!(exact_mask_depth(0.50001, 0.5, &MaskTolerances::default()) > 0.5);
    }

    #[test]
    fn collapsed_quad_is_the_mask_outer_edge_with_no_width() {
        let r = rig();
        // The left eye sits at x = -0.1 with film offset 18·0.1/10 = 0.18, so
        // its left edge has slope (0.18 - 18)/18 = -0.99: x = -0.1 - 0.99·4
        // = -4.06 at depth 4, y in ±(12/18)·4.
        let q = collapsed_quad(&r, Side::Left, 4.0);
        let (b, t) = (DVec3::new(-4.06, -8.0 / 3.0, -4.0), DVec3::new(-4.06, 8.0 / 3.0, -4.0));
        for (p, want) in q.iter().zip([b, b, t, t]) {
            assert!(p.distance(want) < 1e-12, "{p} != {want}");
        }
        // Corners 0 and 3 of the mask are its outer edge: the collapsed quad
        // is the mask with its inner edge moved onto them.
        let m = mask_quad(&r, Side::Left, 4.0).unwrap();
        assert!(m[0].distance(q[0]) < 1e-12 && m[3].distance(q[3]) < 1e-12);
        // The right one mirrors it. Asked for behind the screen, it stays on
        // the screen plane (x = -0.1 - 0.99·10 = -10, where both eyes' left
        // edges meet); asked for in front of the near plane, on the near plane.
        let q = collapsed_quad(&r, Side::Right, 4.0);
        assert!(q.iter().all(|p| (p.x - 4.06).abs() < 1e-12));
        let q = collapsed_quad(&r, Side::Left, 20.0);
        assert!(q.iter().all(|p| (p.x + 10.0).abs() < 1e-9 && (p.z + 10.0).abs() < 1e-12));
        let q = collapsed_quad(&r, Side::Left, 0.1);
        assert!(q.iter().all(|p| (p.z + 0.5).abs() < 1e-12));
    }

    #[test]
    fn smooth_mask_jumps_forward_and_eases_back_without_uncovering() {
        let r = rig();
        let rigs = vec![r.clone(); 8];
        let input = [None, Some(5.0), Some(4.0), Some(8.0), None, None, None, Some(9.0)];
        let tol = MaskTolerances::default();
        let exact = mask_depths(&results(&input), &rigs, Side::Left, MaskMode::Exact, &tol, &SmoothParams::default());
        let smooth = mask_depths(&results(&input), &rigs, Side::Left, MaskMode::Smooth, &tol, &SmoothParams { ease_rate: 0.005 });
        assert_eq!(smooth[0], None);
        for (e, s) in exact.iter().zip(&smooth) {
            if let Some(e) = e {
                assert!(s.unwrap() <= *e + 1e-12, "uncovers: {s:?} behind {e}");
            }
        }
        // It jumps forward at once ...
        assert_eq!(smooth[1], exact[1]);
        assert_eq!(smooth[2], exact[2]);
        // ... and eases back by exactly the rate in inverse depth (k t = 0.1,
        // so Δw = 0.005 / 0.1 = 0.05).
        let w = |d: Option<f64>| 1.0 / d.unwrap();
        assert!((w(smooth[2]) - w(smooth[3]) - 0.05).abs() < 1e-12);
        assert!((w(smooth[3]) - w(smooth[4]) - 0.05).abs() < 1e-12);
        // Until it reaches the screen (w = 1/C = 0.1), where it is gone.
        assert!(smooth.iter().flatten().all(|d| *d < 10.0));
        assert_eq!(smooth[6], None);
    }
}
