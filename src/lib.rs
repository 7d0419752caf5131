//! usdstereo: stereoscopic 3D that is comfortable by construction, for OpenUSD
//! shots.
//!
//! # Conventions (every module follows them)
//!
//! * **Rig camera space** is the space of the rig's centre camera, as USD
//!   cameras define it: right-handed, looking down **-Z**, **+Y** up, **+X**
//!   to the right of the image. The depth of a point is `d = -z`; every depth
//!   in this crate (convergence distance, z_MPP, d_min, mask depth) is measured
//!   this way, in **scene units**.
//! * **World space** is the composed stage's world space. Its up axis (`Y` or
//!   `Z`) and `metersPerUnit` are carried in [`scene::StageInfo`]; only the
//!   city's ground plane and reports in metres depend on them.
//! * **Lens units**: focal length, apertures and aperture offsets are in the
//!   same unit (USD's "tenths of a scene unit", conventionally millimetres);
//!   only their ratios are used, so the unit never matters.
//! * **Screen units**: screen width and parallax budgets are metres on the
//!   target screen, as in the paper (6.5 cm = the human interocular).
//! * **Planes** are half-spaces `n·p <= h`: the side the normal points away
//!   from is *inside* (kept by clipping). See [`clip::HalfSpace`].
//! * Geometry math is done in `f64`; meshes are stored as `f32` as USD stores
//!   them and widened when they are clipped.
//!
//! Data flows one way: [`shot::Shot::load`] has `bridge` read a stage into a
//! [`scene::Scene`] and `rig` turn the camera samples into per-frame
//! [`rig::StereoRig`]s; `frustum` builds eye and rivalry frusta; `detect`
//! finds window violations; `window` places the masks; the pipelines
//! ([`annotate`], [`farm`], [`review`], [`city`], [`check`]) build on the
//! loaded shot; `layer` describes the USD layer that `bridge` authors.
//! `ARCHITECTURE.md` draws the flow and says who may import whom; the
//! product contract is `docs/CONTRACT.md`.

pub mod annotate;
pub mod bridge;
pub mod bvh;
pub mod check;
pub mod city;
pub mod clip;
pub mod cli;
pub mod composition;
pub mod detect;
pub mod farm;
pub mod frustum;
pub mod layer;
pub mod picture;
pub mod output;
pub mod polytope;
pub mod review;
pub mod rig;
pub mod scene;
pub mod shapes;
pub mod shot;
pub mod solve;
pub mod window;
