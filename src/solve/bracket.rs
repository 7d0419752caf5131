//! The bracket: per frame, the nearest and farthest depth (rig camera
//! space, `d = −z`, scene units) of what either eye sees.
//!
//! * [`BracketMode::Exact`]: every gprim that counts for detection, clipped
//!   exactly to each eye's frustum, clipping range included
//!   ([`crate::detect::depth_end_in_view`], the clip of detection: the
//!   nearest or farthest point may be a vertex the clip creates). Geometry
//!   reaching past the far clipping plane is cut there, so its far end is
//!   the far plane's depth; a frame with nothing in view has no bracket.
//! * [`BracketMode::Visible`]: the nearest and farthest depth of the
//!   surfaces actually seen in each eye's image at the render resolution
//!   (the review renderer's z-buffer, one sample at each pixel centre), so
//!   what hides behind a wall does not count.

use rayon::prelude::*;

use super::envelope::Bracket;
use crate::detect::{self, DepthEnd, DetectIndex};
use crate::review::render::{render_pair, RenderInput};
use crate::review::Resolution;
use crate::rig::StereoRig;
use crate::scene::Scene;

/// How the bracket is measured (`--bracket`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BracketMode {
    Exact,
    Visible,
}

impl BracketMode {
    pub fn name(self) -> &'static str {
        match self {
            BracketMode::Exact => "exact",
            BracketMode::Visible => "visible",
        }
    }
}

/// Measures brackets of one scene under any rig.
pub struct BracketMeter<'a> {
    pub scene: &'a Scene,
    /// How many of the scene's placements count (the first ones; review
    /// appends floating windows after them).
    pub counted: usize,
    pub index: &'a DetectIndex<'a>,
    /// Review colours per mesh (the renderer draws them; depth ignores them).
    pub colors: &'a [[f32; 3]],
    pub mode: BracketMode,
    /// The render resolution, for [`BracketMode::Visible`].
    pub width: u32,
    pub height: u32,
}

impl BracketMeter<'_> {
    /// The bracket on every frame under `rigs` (in parallel over frames).
    pub fn measure(&self, rigs: &[StereoRig]) -> Vec<Option<Bracket>> {
        rigs.par_iter().enumerate().map(|(i, r)| self.frame(i, r)).collect()
    }

    /// The bracket on frame `frame` under `rig`.
    pub fn frame(&self, frame: usize, rig: &StereoRig) -> Option<Bracket> {
        match self.mode {
            BracketMode::Exact => {
                let all = 0..self.counted.min(self.scene.placements.len());
                let near = detect::depth_end_in_view(self.scene, self.index, all.clone(), frame, rig, DepthEnd::Nearest)?;
                let far = detect::depth_end_in_view(self.scene, self.index, all, frame, rig, DepthEnd::Farthest)?;
                Some(Bracket { near, far })
            }
            BracketMode::Visible => {
                let hidden: Vec<bool> = (0..self.scene.placements.len()).map(|i| i >= self.counted).collect();
                let input = RenderInput { scene: self.scene, colors: self.colors, hidden: &hidden };
                let res = Resolution { width: self.width, height: self.height, pixel_aspect: 1.0 };
                let (l, r) = render_pair(&input, frame, rig, &res, 1);
                let range = |x: Option<(f64, f64)>| x.map(|(near, far)| Bracket { near, far });
                Bracket::union(range(l.depth_range()), range(r.depth_range()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frustum::PinholeCamera;
    use crate::scene::{test_scene, Mesh, Track};
    use glam::{DAffine3, Vec3};

    /// 36 mm aperture, 18 mm focal (half-width slope 1), t = 0.2, C = 10.
    fn rig() -> StereoRig {
        crate::rig::test_rig(PinholeCamera::centred(18.0, 36.0, 24.0, 0.5, 100.0), 0.2, 10.0)
    }

    fn quad(depth: f32, half: f32) -> [[Vec3; 3]; 2] {
        let (a, b, c, d) = (Vec3::new(-half, -half, -depth), Vec3::new(half, -half, -depth), Vec3::new(half, half, -depth), Vec3::new(-half, half, -depth));
        [[a, b, c], [a, c, d]]
    }

    fn scene(tris: Vec<[Vec3; 3]>) -> Scene {
        let points: Vec<Vec3> = tris.iter().flatten().copied().collect();
        let idx = (0..tris.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect();
        test_scene(Mesh::from_triangles("/m".into(), Track::Static(points), idx).unwrap(), vec![DAffine3::IDENTITY])
    }

    fn exact(s: &Scene) -> Option<Bracket> {
        let index = DetectIndex::new(s);
        BracketMeter { scene: s, counted: s.placements.len(), index: &index, colors: &[], mode: BracketMode::Exact, width: 64, height: 48 }.frame(0, &rig())
    }

    #[test]
    fn a_near_and_a_far_quad_by_hand() {
        let mut t = quad(2.0, 0.5).to_vec();
        t.extend(quad(30.0, 1.0));
        assert_eq!(exact(&scene(t)), Some(Bracket { near: 2.0, far: 30.0 }));
    }

    #[test]
    fn the_far_end_is_cut_at_the_far_plane_and_may_be_a_clip_vertex() {
        // A floor y = -1 from depth 1 to 500: the far plane (100) cuts it.
        let (a, b, c, d) = (Vec3::new(-5.0, -1.0, -1.0), Vec3::new(5.0, -1.0, -1.0), Vec3::new(5.0, -1.0, -500.0), Vec3::new(-5.0, -1.0, -500.0));
        let br = exact(&scene(vec![[a, b, c], [a, c, d]])).unwrap();
        assert!((br.far - 100.0).abs() < 1e-9, "{br:?}");
        // Its near end: the bottom planes y >= -12/18 s of the eyes (vertical
        // slope 12/18) meet y = -1 at s = 1.5.
        assert!((br.near - 1.5).abs() < 1e-9, "{br:?}");
    }

    #[test]
    fn nothing_in_view_has_no_bracket() {
        let behind: Vec<[Vec3; 3]> = quad(-5.0, 1.0).to_vec();
        assert_eq!(exact(&scene(behind)), None);
    }

    #[test]
    fn the_visible_bracket_ignores_what_hides_behind_a_wall() {
        // A wall at 5 covering the whole view, a box at 20 behind it.
        let mut t = quad(5.0, 50.0).to_vec();
        t.extend(quad(20.0, 1.0));
        let s = scene(t);
        let index = DetectIndex::new(&s);
        let meter = BracketMeter { scene: &s, counted: s.placements.len(), index: &index, colors: &[], mode: BracketMode::Visible, width: 64, height: 48 };
        let br = meter.frame(0, &rig()).unwrap();
        assert!((br.near - 5.0).abs() < 1e-5 && (br.far - 5.0).abs() < 1e-5, "{br:?}");
        assert_eq!(exact(&s), Some(Bracket { near: 5.0, far: 20.0 }));
    }
}
