//! The city's cuts refereed by manifold3d: on every frame and for each eye,
//! the deepest and nearest points of `city mesh ∩ F_eye`, by the tool's own
//! clipping and by manifold3d's booleans (on the referee's own frusta, built
//! from the authored cameras: see [`super`]), must agree, and must lie within
//! that frame's `Z_sff` (the frustum-filling rule the city was made for).
//!
//! For a closed mesh the extremes of `solid ∩ F` and of `surface ∩ F` are
//! the same points unless three frustum planes meet inside the solid (a
//! frustum corner inside a building), which the rule forbids anyway. Only
//! meshes whose bounds reach within [`NEAR_LIMIT_FRACTION`] of either end of
//! the range are refereed: the others cannot be near a cut.

use serde::Serialize;

use super::referee::{Extreme, Referee, RefereeError, Volume};
use super::CheckTolerances;
use crate::city::limits::FrameLimit;
use crate::clip::{Clipper, HalfSpace, Tolerances};
use crate::frustum::{ConvexVolume, Side};
use crate::rig::StereoRig;
use crate::scene::Scene;

/// Meshes whose depth range comes within this fraction of `z_min` or of
/// the limit are refereed.
pub const NEAR_LIMIT_FRACTION: f64 = 0.02;

#[derive(Clone, Debug, Serialize)]
pub struct CityFrameCheck {
    pub frame: f64,
    pub eye: Side,
    pub z_min: f64,
    pub limit: f64,
    /// Over all city meshes, by the tool's clipping.
    pub tool_deepest: Option<f64>,
    pub tool_nearest: Option<f64>,
    /// Over the refereed meshes, by manifold3d.
    pub referee_deepest: Option<f64>,
    pub referee_nearest: Option<f64>,
    pub refereed: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct CityCheck {
    pub frames: Vec<CityFrameCheck>,
    pub refereed: usize,
    pub disagreements: Vec<String>,
}

fn min_opt(a: Option<f64>, b: f64) -> Option<f64> {
    Some(a.map_or(b, |a| a.min(b)))
}

fn max_opt(a: Option<f64>, b: f64) -> Option<f64> {
    Some(a.map_or(b, |a| a.max(b)))
}

/// Referees the city placements (`is_city`) of `scene` against `limits`.
pub fn check_city(
    scene: &Scene,
    rigs: &[StereoRig],
    limits: &[FrameLimit],
    is_city: &[bool],
    referee: &Referee,
    tol: &CheckTolerances,
) -> Result<CityCheck, RefereeError> {
    let mut registered = std::collections::HashSet::new();
    let mut frames = Vec::new();
    let mut disagreements = Vec::new();
    let mut clipper = Clipper::default();
    let clip_tol = Tolerances::default();
    for (fi, (rig, lim)) in rigs.iter().zip(limits).enumerate() {
        let world_to_rig = rig.world_to_rig();
        referee.set_frame(fi, &super::describe_frame(scene, fi, rig)?)?;
        let frusta = rig.frusta();
        for (eye, frustum) in [(Side::Left, frusta.left_eye), (Side::Right, frusta.right_eye)] {
            let volume = ConvexVolume::new(frustum.planes().to_vec());
            let mut row = CityFrameCheck { frame: rig.time, eye, z_min: lim.z_min, limit: lim.limit, tool_deepest: None, tool_nearest: None, referee_deepest: None, referee_nearest: None, refereed: 0 };
            for (pi, p) in scene.placements.iter().enumerate() {
                if !is_city[pi] || !p.visible(fi) {
                    continue;
                }
                let mesh = &scene.meshes[p.mesh as usize];
                let local_to_world = *p.local_to_world.at(fi);
                let local_to_rig = world_to_rig * local_to_world;
                let planes: Vec<HalfSpace> = volume.planes.iter().map(|h| h.pulled_back(&local_to_rig)).collect();
                let bounds = *mesh.bounds.at(fi);
                if bounds.culled_by(&planes) {
                    continue;
                }
                let r2 = local_to_rig.matrix3.row(2);
                let (g, g0) = (-r2, -local_to_rig.translation.z);
                // The tool: exact clipping of every triangle.
                let (mut near, mut deep) = (None, None);
                for t in 0..mesh.triangles.len() {
                    if let Some(piece) = clipper.clip_triangle(mesh.triangle(fi, t, None), &planes, &clip_tol) {
                        for q in piece {
                            let d = g.dot(*q) + g0;
                            near = min_opt(near, d);
                            deep = max_opt(deep, d);
                        }
                    }
                }
                let (Some(near), Some(deep)) = (near, deep) else { continue };
                row.tool_nearest = min_opt(row.tool_nearest, near);
                row.tool_deepest = max_opt(row.tool_deepest, deep);
                let box_lo = bounds.min_of_linear(g, g0);
                let box_hi = -bounds.min_of_linear(-g, -g0);
                let close = box_hi >= lim.limit * (1.0 - NEAR_LIMIT_FRACTION) || box_lo <= lim.z_min * (1.0 + NEAR_LIMIT_FRACTION);
                if !close {
                    continue;
                }
                let key = super::referee_key(p.mesh, mesh, fi);
                if registered.insert(key) {
                    let pts: Vec<glam::DVec3> = mesh.points.at(fi).iter().map(|v| v.as_dvec3()).collect();
                    referee.add_mesh(key, &pts, &mesh.triangles)?;
                }
                let volume = Volume::Eye(eye);
                let r_near = referee.d_min(key, fi, volume, &local_to_world, &bounds, Extreme::Nearest)?;
                let r_deep = referee.d_min(key, fi, volume, &local_to_world, &bounds, Extreme::Deepest)?.map(|d| -d);
                row.refereed += 1;
                let allowed = |d: f64| super::allowed(tol, d);
                match (r_near, r_deep) {
                    (Some(rn), Some(rd)) => {
                        row.referee_nearest = min_opt(row.referee_nearest, rn);
                        row.referee_deepest = max_opt(row.referee_deepest, rd);
                        if (rn - near).abs() > allowed(rn) || (rd - deep).abs() > allowed(rd) {
                            disagreements.push(format!(
                                "frame {} {} eye, {}: depth range {near}..{deep} (tool) vs {rn}..{rd} (manifold3d)",
                                crate::scene::fmt_frame(rig.time),
                                eye.name(),
                                p.label
                            ));
                        }
                        if rd > lim.limit + allowed(lim.limit) || rn < lim.z_min - allowed(lim.z_min) {
                            disagreements.push(format!(
                                "frame {} {} eye, {}: seen at {rn}..{rd}, outside Z_sff [{}, {}]",
                                crate::scene::fmt_frame(rig.time),
                                eye.name(),
                                p.label,
                                lim.z_min,
                                lim.limit
                            ));
                        }
                    }
                    _ => disagreements.push(format!(
                        "frame {} {} eye, {}: the tool sees it at {near}..{deep}, manifold3d not at all",
                        crate::scene::fmt_frame(rig.time),
                        eye.name(),
                        p.label
                    )),
                }
            }
            frames.push(row);
        }
    }
    let refereed = frames.iter().map(|f| f.refereed).sum();
    Ok(CityCheck { frames, refereed, disagreements })
}
