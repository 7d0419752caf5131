//! `usdstereo check`: every boolean of the tool refereed by manifold3d.
//!
//! The referee is independent of the tool's geometry. It is told each
//! frame's cameras as the stage authors them ([`referee::CameraDescription`]:
//! focal length, apertures, offsets, clipping range and world transform of
//! the StereoCameraAPI camera with its interaxial, convergence, mode and
//! pivot, or of each camera of a `stereoRole` pair) and builds the eye frusta
//! and `RF−` itself, from the frusta's corners (`referee.py`). The tool's eyes
//! and planes never cross. The one shared definition is the depth measure
//! (world to rig-centre camera space, `d = −z`), which the contract defines.
//!
//! For every frame and side, `m ∩ RF−` is recomputed by manifold3d (exact
//! double-precision booleans) for every placement the tool found in
//! violation and for every placement whose rig-space box overlaps the
//! referee's own `RF−` box, so a wrong cull or a wrong frustum is caught.
//! Both answers are compared: the same set of violating placements, and
//! `d_min` equal within [`CheckTolerances`]. The floating-window masks are
//! refereed too: the section of the referee's `RF−` at the mask's depth
//! (paper eq. 3, `patch ∩ RF−`) by `Manifold.slice` against the tool's
//! section (area and bounds).
//!
//! **Open meshes** (planes, single walls, anything not a closed 2-manifold)
//! cannot be intersected as solids. The referee intersects each of their
//! triangles in its own plane: the volume is sliced there and the section
//! intersected with the triangle as a `CrossSection`. That is exact (no
//! invented thickness), so the same tolerance holds for open and closed
//! meshes; the report counts the open ones. Meshes with no area at all are
//! reported as not refereed, with the reason.

pub mod city;
pub mod referee;

use std::collections::{BTreeMap, HashMap};

use glam::DVec3;
use serde::Serialize;

use crate::detect::FrameResult;
use crate::frustum::Side;
use crate::polytope::ConvexVolume;
use crate::rig::StereoRig;
use crate::scene::{Scene, Track};
use crate::window::{mask_quad, section_extent};
use referee::{CameraDescription, Extreme, Referee, RefereeError, Volume};

/// How close the tool and the referee must agree. One place for all of them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CheckTolerances {
    /// Relative tolerance on depths (both are exact; this covers float noise).
    pub relative: f64,
    /// Absolute tolerance on depths, as a fraction of the depth's magnitude
    /// floor of one scene unit.
    pub absolute: f64,
    /// Relative tolerance on mask section areas and bounds (manifold3d
    /// slices the volume exactly, so the contract's 1e-6 holds).
    pub mask_relative: f64,
}

impl Default for CheckTolerances {
    fn default() -> Self {
        CheckTolerances { relative: 1e-6, absolute: 1e-9, mask_relative: 1e-6 }
    }
}

/// Something the referee and the tool disagree about.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Disagreement {
    /// manifold3d finds an intersection the tool does not report.
    MissedByTool { prim: String, referee_d_min: f64 },
    /// The tool reports an intersection manifold3d does not find.
    NotFoundByReferee { prim: String, tool_d_min: f64 },
    /// Both find it, at different depths.
    DMin { prim: String, tool: f64, referee: f64, difference: f64, allowed: f64 },
    /// The mask's section differs from manifold3d's `patch ∩ RF−`.
    Mask { depth: f64, tool_area: f64, referee_area: f64, detail: String },
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct SideCheck {
    pub tool_d_min: Option<f64>,
    pub referee_d_min: Option<f64>,
    pub difference: Option<f64>,
    pub refereed: usize,
    /// Placements refereed as open surfaces (triangle by triangle).
    pub open_surfaces: usize,
    pub not_refereed: Vec<(String, String)>,
    pub disagreements: Vec<Disagreement>,
}

#[derive(Clone, Debug, Serialize)]
pub struct FrameCheck {
    pub frame: f64,
    pub left: SideCheck,
    pub right: SideCheck,
}

#[derive(Clone, Debug, Serialize)]
pub struct CheckReport {
    pub frames: Vec<FrameCheck>,
    pub tolerances: CheckTolerances,
    pub refereed: usize,
    pub not_refereed: usize,
    pub open_surfaces: usize,
    pub masks_checked: usize,
    pub disagreements: usize,
}

/// A fault to inject into the tool's answer, to prove the check can fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// The first violating side's d_min made 1 % deeper.
    Dmin,
    /// The first violating placement dropped, as a wrong cull would.
    Cull,
    /// Every eye's film moved by 1 % of its aperture away from the centre
    /// line before detection, as a wrong frustum would (see [`inject_rigs`]).
    Frustum,
}

impl std::str::FromStr for Fault {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "dmin" => Ok(Fault::Dmin),
            "cull" => Ok(Fault::Cull),
            "frustum" => Ok(Fault::Frustum),
            _ => Err(format!("'{s}' is not a fault (dmin, cull or frustum)")),
        }
    }
}

/// Applies a frustum `fault` to the tool's rigs, before detection (tests
/// only): the tool then detects and masks with eyes the shot does not have,
/// which only a referee that builds its own frusta can see.
pub fn inject_rigs(rigs: &mut [StereoRig], fault: Fault) {
    if fault != Fault::Frustum {
        return;
    }
    for rig in rigs {
        for (eye, outward) in [(&mut rig.left, -1.0), (&mut rig.right, 1.0)] {
            eye.camera.horizontal_aperture_offset += outward * 0.01 * eye.camera.horizontal_aperture;
        }
    }
}

/// Applies a `fault` to the tool's results (tests only).
pub fn inject(results: &mut [FrameResult], fault: Fault) {
    for r in results.iter_mut() {
        for s in [&mut r.left, &mut r.right] {
            if s.violations.is_empty() {
                continue;
            }
            match fault {
                Fault::Dmin => {
                    for v in &mut s.violations {
                        v.d_min *= 1.01;
                    }
                    s.d_min = s.d_min.map(|d| d * 1.01);
                }
                Fault::Cull => {
                    s.violations.remove(0);
                    s.d_min = s.violations.iter().map(|v| v.d_min).reduce(f64::min);
                }
                Fault::Frustum => return,
            }
            return;
        }
    }
}

fn allowed(tol: &CheckTolerances, depth: f64) -> f64 {
    tol.relative * depth.abs() + tol.absolute * depth.abs().max(1.0)
}

/// Frame `fi`'s cameras as the shot authors them, for the referee.
pub(crate) fn describe_frame(scene: &Scene, fi: usize, rig: &StereoRig) -> Result<CameraDescription, RefereeError> {
    CameraDescription::of(&scene.rig, fi, &rig.world_to_rig())
        .ok_or_else(|| RefereeError::Call(format!("the stereo attributes of frame {} are not authored", crate::scene::fmt_frame(rig.time))))
}

/// Referees detection (and, if given, the masks at `masks[side][frame]`).
pub fn check(
    scene: &Scene,
    rigs: &[StereoRig],
    results: &[FrameResult],
    masks: Option<(&[Option<f64>], &[Option<f64>])>,
    referee: &Referee,
    tol: &CheckTolerances,
) -> Result<CheckReport, RefereeError> {
    // Register each mesh once (per frame when its points move).
    let mut registered: HashMap<u64, String> = HashMap::new();
    let mut frames = Vec::with_capacity(results.len());
    let (mut masks_checked, mut open_total) = (0, 0);
    for (fi, (result, rig)) in results.iter().zip(rigs).enumerate() {
        let world_to_rig = rig.world_to_rig();
        referee.set_frame(fi, &describe_frame(scene, fi, rig)?)?;
        let frusta = rig.frusta();
        let mut sides = Vec::new();
        for side in Side::BOTH {
            let tool = result.side(side);
            let tool_by_placement: BTreeMap<u32, f64> = tool.violations.iter().map(|v| (v.placement, v.d_min)).collect();
            // The referee's own RF−, bounded in rig space: a placement whose
            // box overlaps it is refereed whatever the tool's culling said.
            let rf_box = referee.volume_box(fi, Volume::RivalryNegative(side))?;
            let mut sc = SideCheck { tool_d_min: tool.d_min, ..Default::default() };
            let mut referee_min: Option<f64> = None;
            for (pi, p) in scene.placements.iter().enumerate() {
                if !p.visible(fi) {
                    continue;
                }
                let mesh = &scene.meshes[p.mesh as usize];
                let local_to_world = *p.local_to_world.at(fi);
                let bounds = *mesh.bounds.at(fi);
                let touches = rf_box.is_some_and(|b| bounds.transformed(&(world_to_rig * local_to_world)).overlaps(&b));
                let tool_d = tool_by_placement.get(&(pi as u32)).copied();
                if !touches && tool_d.is_none() {
                    continue;
                }
                let key = referee_key(p.mesh, mesh, fi);
                let note = match registered.get(&key) {
                    Some(n) => n.clone(),
                    None => {
                        let pts: Vec<DVec3> = mesh.points.at(fi).iter().map(|v| v.as_dvec3()).collect();
                        let n = referee.add_mesh(key, &pts, &mesh.triangles)?;
                        registered.insert(key, n.clone());
                        n
                    }
                };
                if note == "degenerate" {
                    sc.not_refereed.push((p.label.clone(), "the mesh has no area".into()));
                    continue;
                }
                if note == "open" {
                    sc.open_surfaces += 1;
                }
                let referee_d = referee.d_min(key, fi, Volume::RivalryNegative(side), &local_to_world, &bounds, Extreme::Nearest)?;
                sc.refereed += 1;
                if let Some(d) = referee_d {
                    referee_min = Some(referee_min.map_or(d, |m: f64| m.min(d)));
                }
                match (tool_d, referee_d) {
                    (None, None) => {}
                    (None, Some(r)) => sc.disagreements.push(Disagreement::MissedByTool { prim: p.label.clone(), referee_d_min: r }),
                    (Some(t), None) => sc.disagreements.push(Disagreement::NotFoundByReferee { prim: p.label.clone(), tool_d_min: t }),
                    (Some(t), Some(r)) => {
                        let a = allowed(tol, r);
                        if (t - r).abs() > a {
                            sc.disagreements.push(Disagreement::DMin { prim: p.label.clone(), tool: t, referee: r, difference: t - r, allowed: a });
                        }
                    }
                }
            }
            sc.referee_d_min = referee_min;
            sc.difference = match (sc.tool_d_min, referee_min) {
                (Some(t), Some(r)) => Some(t - r),
                _ => None,
            };
            if let Some((l, r)) = masks {
                let depth = match side {
                    Side::Left => l[fi],
                    Side::Right => r[fi],
                };
                if let Some(depth) = depth {
                    masks_checked += 1;
                    if let Some(d) = check_mask(fi, rig, side, frusta.negative(side), depth, referee, tol)? {
                        sc.disagreements.push(d);
                    }
                }
            }
            open_total += sc.open_surfaces;
            sides.push(sc);
        }
        let right = sides.pop().unwrap();
        let left = sides.pop().unwrap();
        frames.push(FrameCheck { frame: result.time, left, right });
    }
    let count = |f: &dyn Fn(&SideCheck) -> usize| frames.iter().map(|c| f(&c.left) + f(&c.right)).sum::<usize>();
    Ok(CheckReport {
        refereed: count(&|s| s.refereed),
        not_refereed: count(&|s| s.not_refereed.len()),
        disagreements: count(&|s| s.disagreements.len()),
        open_surfaces: open_total,
        masks_checked,
        tolerances: *tol,
        frames,
    })
}

/// The mask at `depth` against manifold3d's section of `RF−` there.
fn check_mask(fi: usize, rig: &StereoRig, side: Side, volume: &ConvexVolume, depth: f64, referee: &Referee, tol: &CheckTolerances) -> Result<Option<Disagreement>, RefereeError> {
    let extent = section_extent(rig, depth);
    let section = volume.cross_section(depth, extent);
    let tool_area = crate::clip::polygon_area(&section);
    let delta = 1e-6 * depth;
    let (area, x0, x1, y0, y1) = referee.section(fi, Volume::RivalryNegative(side), depth, extent, delta)?;
    let scale = extent.max(depth);
    let mut problems = Vec::new();
    if (area - tool_area).abs() > tol.mask_relative * area.max(tool_area) + 1e-12 * scale * scale {
        problems.push(format!("area {tool_area} vs {area}"));
    }
    if let Some(q) = mask_quad(rig, side, depth) {
        let (qx0, qx1) = q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
        let (qy0, qy1) = q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
        let eps = tol.mask_relative * scale;
        for (name, t, r) in [("xmin", qx0, x0), ("xmax", qx1, x1), ("ymin", qy0, y0), ("ymax", qy1, y1)] {
            if (t - r).abs() > eps {
                problems.push(format!("{name} {t} vs {r}"));
            }
        }
    } else if area > 0.0 {
        problems.push("the tool has no mask quad where manifold3d has a section".into());
    }
    Ok((!problems.is_empty()).then(|| Disagreement::Mask { depth, tool_area, referee_area: area, detail: problems.join("; ") }))
}

impl CheckReport {
    /// The summary a person reads: one line per frame that violates or
    /// disagrees, then the totals.
    pub fn summary(&self) -> String {
        let mut out = String::new();
        let fmt = |d: Option<f64>| d.map_or("-".to_string(), |d| format!("{d:.6}"));
        out.push_str(&format!("{:>8}  {:<5}  {:>14}  {:>14}  {:>10}  {:>8}  {}\n", "frame", "side", "tool d_min", "manifold d_min", "difference", "refereed", "verdict"));
        for f in &self.frames {
            for (name, s) in [("left", &f.left), ("right", &f.right)] {
                if s.tool_d_min.is_none() && s.referee_d_min.is_none() && s.disagreements.is_empty() {
                    continue;
                }
                let verdict = if s.disagreements.is_empty() { "agree".to_string() } else { format!("DISAGREE: {}", describe(&s.disagreements[0])) };
                out.push_str(&format!(
                    "{:>8}  {:<5}  {:>14}  {:>14}  {:>10}  {:>8}  {}\n",
                    crate::scene::fmt_frame(f.frame),
                    name,
                    fmt(s.tool_d_min),
                    fmt(s.referee_d_min),
                    s.difference.map_or("-".into(), |d| format!("{d:.2e}")),
                    s.refereed,
                    verdict
                ));
            }
        }
        out.push_str(&format!(
            "{} placement intersections refereed by manifold3d ({} of open surfaces, triangle by triangle), {} not refereed, {} masks checked: {}\n",
            self.refereed,
            self.open_surfaces,
            self.not_refereed,
            self.masks_checked,
            if self.disagreements == 0 { "all booleans agree".to_string() } else { format!("{} disagreements", self.disagreements) }
        ));
        out
    }
}

fn describe(d: &Disagreement) -> String {
    match d {
        Disagreement::MissedByTool { prim, referee_d_min } => format!("{prim} intersects RF− at {referee_d_min} but the tool missed it"),
        Disagreement::NotFoundByReferee { prim, tool_d_min } => format!("the tool reports {prim} at {tool_d_min}; manifold3d finds no intersection"),
        Disagreement::DMin { prim, tool, referee, .. } => format!("{prim}: d_min {tool} (tool) vs {referee} (manifold3d)"),
        Disagreement::Mask { depth, detail, .. } => format!("mask at {depth}: {detail}"),
    }
}

/// The referee's key for `mesh` (id `id`) on frame `fi`: a static mesh is
/// registered once, a mesh with per-frame points once per frame. Static keys
/// carry bit 63 so that mesh 0 on frame 3 is never mistaken for mesh 3.
pub(crate) fn referee_key(id: u32, mesh: &crate::scene::Mesh, fi: usize) -> u64 {
    match mesh.points {
        Track::Static(_) => (1u64 << 63) | id as u64,
        Track::PerFrame(_) => ((id as u64) << 32) | fi as u64,
    }
}

#[cfg(test)]
mod key_tests {
    use super::*;
    use crate::scene::Mesh;
    use glam::Vec3;

    #[test]
    fn static_and_per_frame_keys_never_collide() {
        let tri = vec![[0, 1, 2]];
        let pts = vec![Vec3::ZERO, Vec3::X, Vec3::Y];
        let moving = Mesh::from_triangles("/m".into(), Track::per_frame(vec![pts.clone(); 4]), tri.clone()).unwrap();
        let still = Mesh::from_triangles("/s".into(), Track::Static(pts), tri).unwrap();
        assert_ne!(referee_key(0, &moving, 3), referee_key(3, &still, 0));
        assert_eq!(referee_key(3, &still, 0), referee_key(3, &still, 2));
        assert_ne!(referee_key(0, &moving, 1), referee_key(0, &moving, 2));
    }
}
