//! The stereo rig on one frame: eye cameras, screen parallax, z_MPP.
//!
//! A rig is given either by a camera with the `stereo:*` attributes
//! (StereoCameraAPI) or by a `stereoRole` left/right camera pair; both become
//! the same [`StereoRig`] per frame, measured in the rig centre's camera space
//! (crate docs). The formulas are docs/CONTRACT.md §Math's; `k = focalLength /
//! horizontalAperture`, `t` the interaxial, `C` the convergence distance and
//! `Ws` the screen width:
//!
//! * screen parallax `P(Z) = k t (1/C − 1/Z) Ws` (metres, positive behind the
//!   screen);
//! * maximum parallax distance `z_MPP = 1 / (1/C − MPP/(k t Ws))`, infinite
//!   when the bracket is `<= 0`.
//!
//! Eye placement: the left eye sits at `x = −t/2`, the right at `+t/2`.
//! Off-axis eyes are parallel with horizontal aperture offsets
//! `±focalLength·(t/2)/C` added to the rig camera's own offset; toe-in eyes
//! are turned inward about the rig's +Y by `atan(t/(2C))`; parallel eyes have
//! neither (`C = ∞`). With `stereo:pivot` `left` or `right` the camera prim is
//! that eye (its position; its orientation is the rig's) and the rig centre is
//! `t/2` to its side.

use glam::{DAffine3, DMat3, DVec3};

use crate::frustum::{Frustum, PinholeCamera, RivalryFrusta};
use crate::scene::{CameraSamples, RigInput, StereoAttributes};

/// Screen defaults (docs/CONTRACT.md §Stereo camera input).
pub const DEFAULT_SCREEN_WIDTH_M: f64 = 10.0;
pub const DEFAULT_MAX_POSITIVE_PARALLAX_M: f64 = 0.065;

/// Tolerances used to recognise a camera pair's convergence mode.
pub mod pair_tolerance {
    /// Two view directions closer than this angle (radians) are parallel.
    pub const PARALLEL_ANGLE: f64 = 1e-6;
    /// Two aperture offsets closer than this fraction of the aperture are equal.
    pub const EQUAL_OFFSET_FRACTION: f64 = 1e-7;
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "camelCase")]
pub enum ConvergenceMode {
    OffAxis,
    ToeIn,
    Parallel,
}

impl ConvergenceMode {
    pub fn token(self) -> &'static str {
        match self {
            ConvergenceMode::OffAxis => "offAxis",
            ConvergenceMode::ToeIn => "toeIn",
            ConvergenceMode::Parallel => "parallel",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pivot {
    Center,
    Left,
    Right,
}

/// A bad rig. Every variant names the prim (and attribute) at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    #[error("{prim}: {attribute} is not authored (the stereo rig needs it; scene units)")]
    NotAuthored { prim: String, attribute: &'static str },
    #[error("{prim}: {attribute} is {} at frame {}; it must be > 0", Num(*.value), Num(*.frame))]
    NotPositive { prim: String, attribute: &'static str, frame: f64, value: f64 },
    #[error("{prim}: {attribute} is {} at frame {}; it must be a finite number", Num(*.value), Num(*.frame))]
    NotFinite { prim: String, attribute: &'static str, frame: f64, value: f64 },
    #[error("{prim}: {attribute} is \"{value}\"; allowed: {allowed}")]
    BadToken { prim: String, attribute: &'static str, value: String, allowed: &'static str },
    #[error("{prim}: the camera is orthographic at frame {}; stereo needs a perspective camera", Num(*.frame))]
    Orthographic { prim: String, frame: f64 },
    #[error("{prim}: clippingRange ({near}, {far}) at frame {frame} is not a range 0 < near < far")]
    BadClipping { prim: String, frame: f64, near: f64, far: f64 },
    #[error("{prim}: the left and right cameras coincide at frame {frame} (interaxial 0)")]
    PairCoincident { prim: String, frame: f64 },
    #[error("{prim}: the left and right cameras diverge at frame {frame} (they never converge in front of the rig)")]
    PairDiverges { prim: String, frame: f64 },
    #[error("{prim}: the stereoRole left camera is to the right of the right camera at frame {frame} (swapped eyes)")]
    PairSwapped { prim: String, frame: f64 },
    #[error("--{flag} {value} must be a finite number > 0")]
    BadOverride { flag: &'static str, value: f64 },
    /// Every command needs at least one frame (review and city start from
    /// the first).
    #[error("the shot has no frames to work on (its frame list is empty)")]
    NoFrames,
    #[error("{prim}: stereo:interaxial {} and stereo:convergenceDistance {} at frame {} give the eye cameras a film offset of {} (beyond what a float attribute holds)", Num(*.interaxial), Num(*.convergence), Num(*.frame), .offset)]
    EyeOffsetOverflow { prim: String, frame: f64, interaxial: f64, convergence: f64, offset: f64 },
}

/// A number as a person wrote it: float attributes print as the float they
/// are (`0.065`, not `0.06499999761581421`).
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if v.is_finite() && (v as f32) as f64 == v {
            write!(f, "{}", v as f32)
        } else {
            write!(f, "{v}")
        }
    }
}

/// Command-line overrides of the screen attributes (docs/CONTRACT.md: flags win).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ScreenOverrides {
    pub screen_width: Option<f64>,
    pub max_positive_parallax: Option<f64>,
}

/// One eye: its pinhole camera and where it sits in rig space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EyeCamera {
    pub camera: PinholeCamera,
    pub eye_to_rig: DAffine3,
}

impl EyeCamera {
    pub fn frustum(&self) -> Frustum {
        Frustum::new(&self.camera, &self.eye_to_rig)
    }
}

/// The stereo rig on one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoRig {
    pub time: f64,
    /// Rig centre camera space → world (rigid).
    pub rig_to_world: DAffine3,
    /// The output anchor prim's local space → world (the rig camera prim, or a
    /// pair's parent). Output points are authored in this space.
    pub anchor_to_world: DAffine3,
    pub mode: ConvergenceMode,
    pub interaxial: f64,
    /// `f64::INFINITY` for a parallel rig.
    pub convergence: f64,
    /// focalLength / horizontalAperture of the rig (centre) camera.
    pub k: f64,
    pub screen_width: f64,
    pub max_positive_parallax: f64,
    pub max_negative_parallax: Option<f64>,
    /// The rig camera's (or the pair's common) clipping range.
    pub near: f64,
    pub far: f64,
    pub left: EyeCamera,
    pub right: EyeCamera,
    /// True when the eyes came from the shot (a stereoRole pair), false when
    /// the tool made them from StereoCameraAPI attributes.
    pub eyes_from_shot: bool,
}

impl StereoRig {
    /// Screen parallax in metres of a point at depth `z` (docs/CONTRACT.md §Math).
    pub fn parallax(&self, z: f64) -> f64 {
        self.k * self.interaxial * (1.0 / self.convergence - 1.0 / z) * self.screen_width
    }

    /// z_MPP: where the parallax reaches the positive budget; infinite when it
    /// never does.
    pub fn max_parallax_distance(&self) -> f64 {
        let bracket = 1.0 / self.convergence
            - self.max_positive_parallax / (self.k * self.interaxial * self.screen_width);
        if bracket <= 0.0 {
            f64::INFINITY
        } else {
            1.0 / bracket
        }
    }

    /// The depth in front of the screen where `|P|` reaches
    /// `stereo:maxNegativeParallax`, if that budget is authored.
    pub fn negative_budget_distance(&self) -> Option<f64> {
        let budget = self.max_negative_parallax?;
        Some(1.0 / (1.0 / self.convergence + budget / (self.k * self.interaxial * self.screen_width)))
    }

    pub fn frusta(&self) -> RivalryFrusta {
        RivalryFrusta::new(self.left.frustum(), self.right.frustum(), self.convergence)
    }

    /// World → rig centre camera space.
    pub fn world_to_rig(&self) -> DAffine3 {
        self.rig_to_world.inverse()
    }

    /// Rig space → the anchor prim's local space (where output points go).
    pub fn rig_to_anchor(&self) -> DAffine3 {
        self.anchor_to_world.inverse() * self.rig_to_world
    }
}

/// Builds the rig on every frame, validating the input.
pub fn build_rigs(input: &RigInput, frames: &[f64], overrides: &ScreenOverrides) -> Result<Vec<StereoRig>, RigError> {
    for (flag, v) in [("screen-width", overrides.screen_width), ("max-parallax", overrides.max_positive_parallax)] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err(RigError::BadOverride { flag, value: v });
            }
        }
    }
    if frames.is_empty() {
        return Err(RigError::NoFrames);
    }
    match input {
        RigInput::Api { camera, attributes } => build_api(camera, attributes, frames, overrides),
        RigInput::Pair { parent, parent_to_world, left, right, attributes } => {
            build_pair(parent, parent_to_world, left, right, attributes, frames, overrides)
        }
    }
}

/// Per-frame value of an attribute that must be authored, finite and > 0.
fn required_positive(
    prim: &str,
    attribute: &'static str,
    values: &Option<Vec<f64>>,
    frames: &[f64],
) -> Result<Vec<f64>, RigError> {
    let values = values.as_ref().ok_or(RigError::NotAuthored { prim: prim.into(), attribute })?;
    for (v, &frame) in values.iter().zip(frames) {
        check_positive(prim, attribute, frame, *v)?;
    }
    Ok(values.clone())
}

fn check_positive(prim: &str, attribute: &'static str, frame: f64, value: f64) -> Result<(), RigError> {
    if !value.is_finite() {
        return Err(RigError::NotFinite { prim: prim.into(), attribute, frame, value });
    }
    if value <= 0.0 {
        return Err(RigError::NotPositive { prim: prim.into(), attribute, frame, value });
    }
    Ok(())
}

fn check_finite(prim: &str, attribute: &'static str, frame: f64, value: f64) -> Result<(), RigError> {
    if !value.is_finite() {
        return Err(RigError::NotFinite { prim: prim.into(), attribute, frame, value });
    }
    Ok(())
}

/// The screen attributes on frame `i`: flag, else authored, else fallback.
fn screen_values(
    attrs: &StereoAttributes,
    frames: &[f64],
    i: usize,
    overrides: &ScreenOverrides,
) -> Result<(f64, f64, Option<f64>), RigError> {
    let prim = attrs.path.as_str();
    let frame = frames[i];
    let pick = |flag: Option<f64>, authored: &Option<Vec<f64>>, fallback: f64, name: &'static str| {
        let v = flag.or_else(|| authored.as_ref().map(|v| v[i])).unwrap_or(fallback);
        check_positive(prim, name, frame, v).map(|_| v)
    };
    let width = pick(overrides.screen_width, &attrs.screen_width, DEFAULT_SCREEN_WIDTH_M, "stereo:screenWidth")?;
    let mpp = pick(
        overrides.max_positive_parallax,
        &attrs.max_positive_parallax,
        DEFAULT_MAX_POSITIVE_PARALLAX_M,
        "stereo:maxPositiveParallax",
    )?;
    let neg = match &attrs.max_negative_parallax {
        Some(v) => {
            check_positive(prim, "stereo:maxNegativeParallax", frame, v[i])?;
            Some(v[i])
        }
        None => None,
    };
    Ok((width, mpp, neg))
}

/// The pinhole camera on frame `i`, validated.
fn pinhole(cam: &CameraSamples, frames: &[f64], i: usize) -> Result<PinholeCamera, RigError> {
    let prim = cam.path.as_str();
    let frame = frames[i];
    if cam.projection[i] == "orthographic" {
        return Err(RigError::Orthographic { prim: prim.into(), frame });
    }
    check_positive(prim, "focalLength", frame, cam.focal_length[i])?;
    check_positive(prim, "horizontalAperture", frame, cam.horizontal_aperture[i])?;
    check_positive(prim, "verticalAperture", frame, cam.vertical_aperture[i])?;
    check_finite(prim, "horizontalApertureOffset", frame, cam.horizontal_aperture_offset[i])?;
    check_finite(prim, "verticalApertureOffset", frame, cam.vertical_aperture_offset[i])?;
    let (near, far) = (cam.near[i], cam.far[i]);
    if !(near.is_finite() && near > 0.0 && far.is_finite() && far > near) {
        return Err(RigError::BadClipping { prim: prim.into(), frame, near, far });
    }
    let m = cam.local_to_world[i];
    if !(m.matrix3.is_finite() && m.translation.is_finite()) || m.matrix3.determinant() == 0.0 {
        return Err(RigError::NotFinite { prim: prim.into(), attribute: "xformOp (world transform)", frame, value: f64::NAN });
    }
    Ok(PinholeCamera {
        focal_length: cam.focal_length[i],
        horizontal_aperture: cam.horizontal_aperture[i],
        vertical_aperture: cam.vertical_aperture[i],
        horizontal_aperture_offset: cam.horizontal_aperture_offset[i],
        vertical_aperture_offset: cam.vertical_aperture_offset[i],
        near,
        far,
    })
}

/// The rigid part of a transform: orthonormalised rotation and translation
/// (a camera's scale, if any, is not part of where it looks).
fn rigid(m: &DAffine3) -> DAffine3 {
    let x = m.matrix3.x_axis.normalize();
    let y = (m.matrix3.y_axis - x * x.dot(m.matrix3.y_axis)).normalize();
    let z = x.cross(y);
    DAffine3 { matrix3: DMat3::from_cols(x, y, z), translation: m.translation }
}

/// A uniform token attribute read into one of `choices` (`None`: not
/// authored, the first choice is the fallback).
fn parse_token<T: Copy>(attrs: &StereoAttributes, attribute: &'static str, value: Option<&str>, choices: &[(&'static str, T)], allowed: &'static str) -> Result<T, RigError> {
    match value {
        None => Ok(choices[0].1),
        Some(v) => choices.iter().find(|(name, _)| *name == v).map(|(_, t)| *t).ok_or_else(|| RigError::BadToken {
            prim: attrs.path.clone(),
            attribute,
            value: v.into(),
            allowed,
        }),
    }
}

fn parse_mode(attrs: &StereoAttributes) -> Result<ConvergenceMode, RigError> {
    let choices = [("offAxis", ConvergenceMode::OffAxis), ("toeIn", ConvergenceMode::ToeIn), ("parallel", ConvergenceMode::Parallel)];
    parse_token(attrs, "stereo:convergenceMode", attrs.convergence_mode.as_deref(), &choices, "offAxis, toeIn, parallel")
}

fn parse_pivot(attrs: &StereoAttributes) -> Result<Pivot, RigError> {
    let choices = [("center", Pivot::Center), ("left", Pivot::Left), ("right", Pivot::Right)];
    parse_token(attrs, "stereo:pivot", attrs.pivot.as_deref(), &choices, "center, left, right")
}

/// The two eyes of a rig made from attributes, in rig space.
pub fn synthesize_eyes(
    center: &PinholeCamera,
    mode: ConvergenceMode,
    interaxial: f64,
    convergence: f64,
) -> (EyeCamera, EyeCamera) {
    let half = 0.5 * interaxial;
    let make = |sign: f64| {
        // sign = -1 for the left eye (at -t/2), +1 for the right.
        let mut cam = *center;
        let mut eye_to_rig = DAffine3::from_translation(DVec3::new(sign * half, 0.0, 0.0));
        match mode {
            ConvergenceMode::OffAxis => {
                cam.horizontal_aperture_offset -= sign * center.focal_length * half / convergence;
            }
            ConvergenceMode::ToeIn => {
                // Rotating about +Y by θ turns -Z toward -X·sinθ; the left eye
                // must turn toward +X, so θ = sign·atan(t/2C).
                eye_to_rig = eye_to_rig * DAffine3::from_rotation_y(sign * (half / convergence).atan());
            }
            ConvergenceMode::Parallel => {}
        }
        EyeCamera { camera: cam, eye_to_rig }
    };
    (make(-1.0), make(1.0))
}

fn build_api(
    camera: &CameraSamples,
    attrs: &StereoAttributes,
    frames: &[f64],
    overrides: &ScreenOverrides,
) -> Result<Vec<StereoRig>, RigError> {
    let prim = camera.path.as_str();
    let mode = parse_mode(attrs)?;
    let pivot = parse_pivot(attrs)?;
    let interaxial = required_positive(prim, "stereo:interaxial", &attrs.interaxial, frames)?;
    let convergence = if mode == ConvergenceMode::Parallel {
        // A parallel rig converges at infinity; an authored distance is
        // still validated so a typo does not pass silently.
        if attrs.convergence_distance.is_some() {
            required_positive(prim, "stereo:convergenceDistance", &attrs.convergence_distance, frames)?;
        }
        vec![f64::INFINITY; frames.len()]
    } else {
        required_positive(prim, "stereo:convergenceDistance", &attrs.convergence_distance, frames)?
    };
    (0..frames.len())
        .map(|i| {
            let center = pinhole(camera, frames, i)?;
            let (screen_width, max_pos, max_neg) = screen_values(attrs, frames, i, overrides)?;
            let (t, c) = (interaxial[i], convergence[i]);
            let (left, right) = synthesize_eyes(&center, mode, t, c);
            // The eye cameras are written as float attributes: their film
            // offsets must be finite floats.
            for eye in [&left, &right] {
                let offset = eye.camera.horizontal_aperture_offset;
                if !(offset.abs() <= f32::MAX as f64) {
                    return Err(RigError::EyeOffsetOverflow { prim: prim.into(), frame: frames[i], interaxial: t, convergence: c, offset });
                }
            }
            let cam_to_world = rigid(&camera.local_to_world[i]);
            let shift = match pivot {
                Pivot::Center => 0.0,
                Pivot::Left => 0.5 * t,
                Pivot::Right => -0.5 * t,
            };
            let rig_to_world = cam_to_world * DAffine3::from_translation(DVec3::new(shift, 0.0, 0.0));
            Ok(StereoRig {
                time: frames[i],
                rig_to_world,
                anchor_to_world: camera.local_to_world[i],
                mode,
                interaxial: t,
                convergence: c,
                k: center.k(),
                screen_width,
                max_positive_parallax: max_pos,
                max_negative_parallax: max_neg,
                near: center.near,
                far: center.far,
                left,
                right,
                eyes_from_shot: false,
            })
        })
        .collect()
}

fn build_pair(
    parent: &str,
    parent_to_world: &[DAffine3],
    left: &CameraSamples,
    right: &CameraSamples,
    attrs: &StereoAttributes,
    frames: &[f64],
    overrides: &ScreenOverrides,
) -> Result<Vec<StereoRig>, RigError> {
    (0..frames.len())
        .map(|i| {
            let frame = frames[i];
            let lcam = pinhole(left, frames, i)?;
            let rcam = pinhole(right, frames, i)?;
            let lw = left.local_to_world[i];
            let rw = right.local_to_world[i];
            let (pl, pr) = (lw.translation, rw.translation);
            let t = pl.distance(pr);
            if !(t > 0.0) {
                return Err(RigError::PairCoincident { prim: parent.into(), frame });
            }
            let lr = rigid(&lw);
            let rr = rigid(&rw);
            let (fl, fr) = (-lr.matrix3.z_axis, -rr.matrix3.z_axis);
            let angle = fl.angle_between(fr);
            let (mode, convergence, orientation) = if angle < pair_tolerance::PARALLEL_ANGLE {
                // Parallel eyes: convergence comes from the film offsets,
                // measured along the baseline (left to right).
                let baseline = (pr - pl) / t;
                if baseline.dot(lr.matrix3.x_axis) < 0.0 {
                    return Err(RigError::PairSwapped { prim: parent.into(), frame });
                }
                let k_l = lcam.horizontal_aperture_offset / lcam.focal_length;
                let k_r = rcam.horizontal_aperture_offset / rcam.focal_length;
                let diff = k_l - k_r;
                if diff.abs() <= pair_tolerance::EQUAL_OFFSET_FRACTION * lcam.horizontal_aperture / lcam.focal_length {
                    (ConvergenceMode::Parallel, f64::INFINITY, lr.matrix3)
                } else if diff < 0.0 {
                    return Err(RigError::PairDiverges { prim: parent.into(), frame });
                } else {
                    (ConvergenceMode::OffAxis, t / diff, lr.matrix3)
                }
            } else {
                // Toe-in: the rig looks along the bisector; the eyes must turn
                // toward each other.
                let forward = (fl + fr).normalize();
                let baseline = (pr - pl) / t;
                let up0 = lr.matrix3.y_axis + rr.matrix3.y_axis;
                let x = forward.cross(up0).normalize();
                if baseline.dot(x) < 0.0 {
                    return Err(RigError::PairSwapped { prim: parent.into(), frame });
                }
                if fl.dot(baseline) <= fr.dot(baseline) {
                    return Err(RigError::PairDiverges { prim: parent.into(), frame });
                }
                let y = x.cross(forward);
                let half = 0.5 * angle;
                (ConvergenceMode::ToeIn, 0.5 * t / half.tan(), DMat3::from_cols(x, y, -forward))
            };
            let rig_to_world = DAffine3 { matrix3: orientation, translation: 0.5 * (pl + pr) };
            let world_to_rig = rig_to_world.inverse();
            let (screen_width, max_pos, max_neg) = screen_values(attrs, frames, i, overrides)?;
            Ok(StereoRig {
                time: frame,
                rig_to_world,
                anchor_to_world: parent_to_world[i],
                mode,
                interaxial: t,
                convergence,
                k: lcam.k(),
                screen_width,
                max_positive_parallax: max_pos,
                max_negative_parallax: max_neg,
                near: lcam.near.min(rcam.near),
                far: lcam.far.max(rcam.far),
                left: EyeCamera { camera: lcam, eye_to_rig: world_to_rig * lw },
                right: EyeCamera { camera: rcam, eye_to_rig: world_to_rig * rw },
                eyes_from_shot: true,
            })
        })
        .collect()
}

/// An off-axis rig at the world origin made from `center`, with the
/// default screen: the fixture every math test starts from.
#[cfg(test)]
pub(crate) fn test_rig(center: PinholeCamera, interaxial: f64, convergence: f64) -> StereoRig {
    let (left, right) = synthesize_eyes(&center, ConvergenceMode::OffAxis, interaxial, convergence);
    StereoRig {
        time: 1.0,
        rig_to_world: DAffine3::IDENTITY,
        anchor_to_world: DAffine3::IDENTITY,
        mode: ConvergenceMode::OffAxis,
        interaxial,
        convergence,
        k: center.k(),
        screen_width: DEFAULT_SCREEN_WIDTH_M,
        max_positive_parallax: DEFAULT_MAX_POSITIVE_PARALLAX_M,
        max_negative_parallax: None,
        near: center.near,
        far: center.far,
        left,
        right,
        eyes_from_shot: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn center() -> PinholeCamera {
        PinholeCamera::centred(35.0, 35.0, 20.0, 0.1, 1e4)
    }

    fn rig(t: f64, c: f64, width: f64, mpp: f64) -> StereoRig {
        // center() has k = 35/35 = 1.
        StereoRig { screen_width: width, max_positive_parallax: mpp, max_negative_parallax: Some(0.13), ..test_rig(center(), t, c) }
    }

    #[test]
    fn max_parallax_distance_finite_by_hand() {
        // k = 1, t = 0.065 m, C = 5, Ws = 10: k t Ws = 0.65, MPP/0.65 = 0.1,
        // 1/C - 0.1 = 0.1, so z_MPP = 10 exactly; there P = 0.065.
        let r = rig(0.065, 5.0, 10.0, 0.065);
        assert!((r.max_parallax_distance() - 10.0).abs() < 1e-12);
        assert!((r.parallax(10.0) - 0.065).abs() < 1e-12);
        assert_eq!(r.parallax(5.0), 0.0);
        // The negative budget 0.13: 1/Z = 0.2 + 0.2, Z = 2.5, P(2.5) = -0.13.
        assert!((r.negative_budget_distance().unwrap() - 2.5).abs() < 1e-12);
        assert!((r.parallax(2.5) + 0.13).abs() < 1e-12);
    }

    #[test]
    fn max_parallax_distance_infinite_by_hand() {
        // C = 10: 1/C = 0.1 = MPP/(k t Ws), the bracket is 0: infinite; and a
        // smaller screen only makes it more so.
        assert_eq!(rig(0.065, 10.0, 10.0, 0.065).max_parallax_distance(), f64::INFINITY);
        assert_eq!(rig(0.065, 10.0, 5.0, 0.065).max_parallax_distance(), f64::INFINITY);
        // A parallel rig never reaches positive parallax.
        assert_eq!(rig(0.065, f64::INFINITY, 10.0, 0.065).max_parallax_distance(), f64::INFINITY);
    }

    #[test]
    fn off_axis_eyes_share_the_window_at_convergence() {
        let (l, r) = synthesize_eyes(&center(), ConvergenceMode::OffAxis, 0.4, 8.0);
        // Offsets ±f t/(2C) = ±35·0.2/8 = ±0.875.
        assert!((l.camera.horizontal_aperture_offset - 0.875).abs() < 1e-12);
        assert!((r.camera.horizontal_aperture_offset + 0.875).abs() < 1e-12);
        let (sl, sr) = (l.frustum(), r.frustum());
        // At depth 8 the left edges are at the same x: -4 (half width 0.5·8).
        let edge = |h: &crate::clip::HalfSpace| (h.offset - h.normal.z * -8.0) / h.normal.x;
        assert!((edge(&sl.left) - -4.0).abs() < 1e-12);
        assert!((edge(&sr.left) - -4.0).abs() < 1e-12);
    }

    fn samples(path: &str, world: DAffine3, offset: f64) -> CameraSamples {
        CameraSamples {
            path: path.into(),
            projection: vec!["perspective".into()],
            local_to_world: vec![world],
            focal_length: vec![35.0],
            horizontal_aperture: vec![35.0],
            vertical_aperture: vec![20.0],
            horizontal_aperture_offset: vec![offset],
            vertical_aperture_offset: vec![0.0],
            near: vec![0.1],
            far: vec![1e4],
        }
    }

    #[test]
    fn pair_derivation_recovers_interaxial_and_convergence() {
        // An off-axis pair t = 0.4, C = 8 placed at (1, 2, 3), turned 90° about Z.
        let base = DAffine3::from_translation(DVec3::new(1.0, 2.0, 3.0)) * DAffine3::from_rotation_z(1.0);
        let l = samples("/R/L", base * DAffine3::from_translation(DVec3::new(-0.2, 0.0, 0.0)), 0.875);
        let r = samples("/R/R", base * DAffine3::from_translation(DVec3::new(0.2, 0.0, 0.0)), -0.875);
        let input = RigInput::Pair {
            parent: "/R".into(),
            parent_to_world: vec![base],
            left: l,
            right: r,
            attributes: StereoAttributes { path: "/R".into(), ..Default::default() },
        };
        let rigs = build_rigs(&input, &[1.0], &ScreenOverrides::default()).unwrap();
        let g = &rigs[0];
        assert_eq!(g.mode, ConvergenceMode::OffAxis);
        assert!((g.interaxial - 0.4).abs() < 1e-12);
        assert!((g.convergence - 8.0).abs() < 1e-9);
        assert!(g.rig_to_world.translation.distance(DVec3::new(1.0, 2.0, 3.0)) < 1e-12);
        assert!(g.left.eye_to_rig.translation.distance(DVec3::new(-0.2, 0.0, 0.0)) < 1e-12);
    }

    #[test]
    fn toe_in_pair_is_recognised() {
        let (t, c) = (0.4_f64, 8.0_f64);
        let a = (t / 2.0 / c).atan();
        let l = samples("/R/L", DAffine3::from_translation(DVec3::new(-0.2, 0.0, 0.0)) * DAffine3::from_rotation_y(-a), 0.0);
        let r = samples("/R/R", DAffine3::from_translation(DVec3::new(0.2, 0.0, 0.0)) * DAffine3::from_rotation_y(a), 0.0);
        let input = RigInput::Pair {
            parent: "/R".into(),
            parent_to_world: vec![DAffine3::IDENTITY],
            left: l.clone(),
            right: r.clone(),
            attributes: StereoAttributes { path: "/R".into(), ..Default::default() },
        };
        let g = &build_rigs(&input, &[1.0], &ScreenOverrides::default()).unwrap()[0];
        assert_eq!(g.mode, ConvergenceMode::ToeIn);
        assert!((g.convergence - c).abs() < 1e-9);
        // Swapped eyes are refused ...
        let pair = |left: CameraSamples, right: CameraSamples| RigInput::Pair {
            parent: "/R".into(),
            parent_to_world: vec![DAffine3::IDENTITY],
            left,
            right,
            attributes: StereoAttributes { path: "/R".into(), ..Default::default() },
        };
        assert!(matches!(build_rigs(&pair(r, l), &[1.0], &ScreenOverrides::default()), Err(RigError::PairSwapped { .. })));
        // ... and so are eyes that turn away from each other.
        let l = samples("/R/L", DAffine3::from_translation(DVec3::new(-0.2, 0.0, 0.0)) * DAffine3::from_rotation_y(a), 0.0);
        let r = samples("/R/R", DAffine3::from_translation(DVec3::new(0.2, 0.0, 0.0)) * DAffine3::from_rotation_y(-a), 0.0);
        assert!(matches!(build_rigs(&pair(l, r), &[1.0], &ScreenOverrides::default()), Err(RigError::PairDiverges { .. })));
    }

    #[test]
    fn bad_values_name_the_prim_and_attribute() {
        let cam = samples("/Cam", DAffine3::IDENTITY, 0.0);
        let attrs = StereoAttributes {
            path: "/Cam".into(),
            interaxial: Some(vec![0.0]),
            convergence_distance: Some(vec![5.0]),
            ..Default::default()
        };
        let e = build_rigs(&RigInput::Api { camera: cam.clone(), attributes: attrs.clone() }, &[1001.0], &Default::default())
            .unwrap_err();
        assert_eq!(e.to_string(), "/Cam: stereo:interaxial is 0 at frame 1001; it must be > 0");
        let attrs = StereoAttributes { interaxial: None, ..attrs };
        let e = build_rigs(&RigInput::Api { camera: cam, attributes: attrs }, &[1.0], &Default::default()).unwrap_err();
        assert!(matches!(e, RigError::NotAuthored { attribute: "stereo:interaxial", .. }));
    }

    /// An empty frame list (a stage or bridge that reads no frames) is an
    /// error, never an empty rig list that review and city index into.
    #[test]
    fn no_frames_is_an_error() {
        let cam = samples("/Cam", DAffine3::IDENTITY, 0.0);
        let attrs = StereoAttributes { path: "/Cam".into(), interaxial: Some(vec![]), convergence_distance: Some(vec![]), ..Default::default() };
        let e = build_rigs(&RigInput::Api { camera: cam, attributes: attrs }, &[], &Default::default()).unwrap_err();
        assert!(matches!(e, RigError::NoFrames), "{e}");
    }
}
