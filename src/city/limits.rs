//! The stereoscopic frustum filling rule (paper eq. 1) as geometry: per
//! frame the depth range `Z_sff = [z_min, sff · z_MPP]`, and in world space
//! the volumes the city must stay out of and the volumes it fills.
//!
//! For frame `f` and eye `e` with frustum `F_fe` (rig camera space, depth
//! `d = -z`, moved to world by the rig transform):
//!
//! * `forbidden`: `F_fe ∩ {d >= limit_f}` and `F_fe ∩ {d <= z_min_f}`. No
//!   point of the city may be inside any of them: then every point that any
//!   frame's `F_L ∪ F_R` sees lies in that frame's `Z_sff`.
//! * `seen`: `F_fe ∩ {z_min_f <= d <= limit_f}`. Geometry that is in no
//!   `seen` volume is never on screen and is left out, so the city takes the
//!   frustum's shape (fig. 2) instead of a rectangle around the camera.
//!
//! Both depths are pulled inward by [`SFF_MARGIN`] so that rounding the
//! city's points to `f32` (as USD stores them) can never carry a point past
//! the limit.

use glam::DVec3;

use crate::clip::{Aabb, HalfSpace};
use crate::frustum::{farther_than, nearer_than, Frustum};
use crate::polytope::ConvexVolume;
use crate::rig::StereoRig;

/// Relative inward margin on both ends of `Z_sff` (f32 has ~6e-8).
pub const SFF_MARGIN: f64 = 1e-5;

/// Forbidden volumes grow outward by this fraction of the world's size:
/// geometry cut along a frustum's side plane (kept outside it, unseen)
/// must not round into it.
pub const FORBIDDEN_INFLATION: f64 = 1e-6;

/// Where `z_min` comes from (paper: "different choices can be made").
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ZMin {
    /// The rig camera's near clipping plane.
    Near,
    /// The convergence (screen) plane: nothing in front of the screen, so no
    /// window violations.
    Convergence,
    /// Where the negative parallax reaches `stereo:maxNegativeParallax`.
    Budget,
    /// A depth in scene units.
    Distance(f64),
}

impl ZMin {
    pub fn name(&self) -> String {
        match self {
            ZMin::Near => "near".into(),
            ZMin::Convergence => "convergence".into(),
            ZMin::Budget => "budget".into(),
            ZMin::Distance(d) => format!("{d}"),
        }
    }
}

/// `near`, `convergence`, `budget` or a distance in scene units (as
/// `--zmin` takes it and the city layer records it).
impl std::str::FromStr for ZMin {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "near" => Ok(ZMin::Near),
            "convergence" => Ok(ZMin::Convergence),
            "budget" => Ok(ZMin::Budget),
            other => other.parse::<f64>().map(ZMin::Distance).map_err(|_| format!("'{other}' is not near, convergence, budget or a distance")),
        }
    }
}

/// Why the far end of a frame's `Z_sff` is where it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitSource {
    /// `sff · z_MPP`.
    Parallax,
    /// z_MPP is infinite (or beyond the far plane): the far clipping plane.
    FarPlane,
    /// z_MPP is infinite: the user's `--max-depth`.
    MaxDepth,
}

/// `Z_sff` on one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameLimit {
    pub time: f64,
    pub z_min: f64,
    pub limit: f64,
    pub z_mpp: f64,
    pub source: LimitSource,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitError {
    #[error("--sff {0} must be a number in [0, 1]")]
    BadSff(f64),
    #[error("--zmin budget needs stereo:maxNegativeParallax on the rig, and {0} has none")]
    NoBudget(String),
    #[error("--zmin {0} must be a finite distance > 0")]
    BadDistance(f64),
    #[error("--max-depth {0} must be a finite distance > 0")]
    BadMaxDepth(f64),
    #[error("at frame {frame} z_min {z_min} is not in front of the limit {limit}: there is no depth range to fill (lower --zmin or raise --sff)")]
    EmptyRange { frame: f64, z_min: f64, limit: f64 },
}

/// `Z_sff` on every frame.
pub fn frame_limits(
    rigs: &[StereoRig],
    sff: f64,
    z_min: ZMin,
    max_depth: Option<f64>,
    rig_path: &str,
) -> Result<Vec<FrameLimit>, LimitError> {
    if !(0.0..=1.0).contains(&sff) {
        return Err(LimitError::BadSff(sff));
    }
    if let ZMin::Distance(d) = z_min {
        if !(d.is_finite() && d > 0.0) {
            return Err(LimitError::BadDistance(d));
        }
    }
    if let Some(m) = max_depth {
        if !(m.is_finite() && m > 0.0) {
            return Err(LimitError::BadMaxDepth(m));
        }
    }
    rigs.iter()
        .map(|rig| {
            let z_mpp = rig.max_parallax_distance();
            let (limit, source) = if z_mpp.is_finite() && sff * z_mpp < rig.far {
                (sff * z_mpp, LimitSource::Parallax)
            } else if let (false, Some(m)) = (z_mpp.is_finite(), max_depth) {
                (m.min(rig.far), if m < rig.far { LimitSource::MaxDepth } else { LimitSource::FarPlane })
            } else {
                (rig.far, LimitSource::FarPlane)
            };
            let z = match z_min {
                ZMin::Near => rig.near,
                ZMin::Convergence => {
                    if rig.convergence.is_finite() {
                        rig.convergence
                    } else {
                        rig.near
                    }
                }
                ZMin::Budget => rig.negative_budget_distance().ok_or_else(|| LimitError::NoBudget(rig_path.into()))?,
                ZMin::Distance(d) => d,
            };
            if z >= limit {
                return Err(LimitError::EmptyRange { frame: rig.time, z_min: z, limit });
            }
            Ok(FrameLimit { time: rig.time, z_min: z, limit, z_mpp, source })
        })
        .collect()
}

/// A convex volume in world space with its bounding box (for quick rejects).
#[derive(Clone, Debug)]
pub struct BoundedVolume {
    pub volume: ConvexVolume,
    pub bounds: Aabb,
}

impl BoundedVolume {
    pub fn new(volume: ConvexVolume, world: &Aabb) -> Option<BoundedVolume> {
        let faces = volume.faces_within(world);
        if faces.len() < 4 {
            return None;
        }
        let bounds = Aabb::from_points(faces.iter().flatten().copied());
        Some(BoundedVolume { volume, bounds })
    }

    /// True when `box_` and the volume share interior.
    pub fn meets_box(&self, box_: &Aabb) -> bool {
        if !self.bounds.overlaps(box_) || box_.culled_by(&self.volume.planes) {
            return false;
        }
        if self.volume.planes.iter().all(|h| box_corners(box_).iter().all(|p| h.signed_distance(*p) <= 0.0)) {
            return true; // the box is inside
        }
        !ConvexVolume::from_aabb(box_).intersection(&self.volume).is_empty_within(box_)
    }
}

pub fn box_corners(b: &Aabb) -> [DVec3; 8] {
    std::array::from_fn(|i| {
        DVec3::new(
            if i & 1 == 0 { b.min.x } else { b.max.x },
            if i & 2 == 0 { b.min.y } else { b.max.y },
            if i & 4 == 0 { b.min.z } else { b.max.z },
        )
    })
}

/// Every frame's volumes in world space.
#[derive(Clone, Debug)]
pub struct WorldVolumes {
    pub seen: Vec<BoundedVolume>,
    pub forbidden: Vec<BoundedVolume>,
    /// A box holding every frustum out to its limit (and a little more).
    pub world: Aabb,
}

/// The eye frustum as a world-space volume.
pub fn eye_volume(eye: &Frustum, rig: &StereoRig) -> ConvexVolume {
    ConvexVolume::new(eye.planes().iter().map(|h| h.pushed_forward(&rig.rig_to_world)).collect())
}

pub fn world_volumes(rigs: &[StereoRig], limits: &[FrameLimit]) -> WorldVolumes {
    // The world box: every eye frustum cut at its far plane.
    let mut world = Aabb::EMPTY;
    for rig in rigs {
        let frusta = rig.frusta();
        for eye in [frusta.left_eye, frusta.right_eye] {
            let v = ConvexVolume::new(eye.planes().to_vec());
            let e = rig.far * 4.0 + rig.interaxial;
            for f in v.boundary_faces(e) {
                for p in f {
                    let w = rig.rig_to_world.transform_point3(p);
                    world.min = world.min.min(w);
                    world.max = world.max.max(w);
                }
            }
        }
    }
    let pad = 0.01 * (world.max - world.min).length().max(1.0);
    world.min -= DVec3::splat(pad);
    world.max += DVec3::splat(pad);
    let mut out = WorldVolumes { world, seen: vec![], forbidden: vec![] };
    // Forbidden volumes are inflated by this much, so what is kept stays
    // clearly outside them even after its points are rounded to f32.
    let inflation = FORBIDDEN_INFLATION * (world.max - world.min).length();
    let inflate = |v: ConvexVolume| ConvexVolume::new(v.planes.iter().map(|h| HalfSpace { normal: h.normal, offset: h.offset + inflation * h.normal.length() }).collect());
    for (rig, lim) in rigs.iter().zip(limits) {
        let far = lim.limit * (1.0 - SFF_MARGIN);
        let near = lim.z_min * (1.0 + SFF_MARGIN);
        let to_world = |h: crate::clip::HalfSpace| h.pushed_forward(&rig.rig_to_world);
        let frusta = rig.frusta();
        for eye in [frusta.left_eye, frusta.right_eye] {
            let v = eye_volume(&eye, rig);
            if let Some(b) = BoundedVolume::new(inflate(v.and(&[to_world(farther_than(far))])), &world) {
                out.forbidden.push(b);
            }
            if let Some(b) = BoundedVolume::new(inflate(v.and(&[to_world(nearer_than(near))])), &world) {
                out.forbidden.push(b);
            }
            if let Some(b) = BoundedVolume::new(v.and(&[to_world(farther_than(near)), to_world(nearer_than(far))]), &world) {
                out.seen.push(b);
            }
        }
    }
    out
}
