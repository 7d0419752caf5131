//! The embedded Python interpreter and manifold3d, the independent referee
//! of the tool's booleans (pyo3).
//!
//! CPython is initialised here, before pyo3 touches it, with
//! `PyConfig.executable` set to the project virtualenv's python: its
//! `pyvenv.cfg` then gives the right prefix and site-packages whatever shell
//! the tool runs from (docs/PLATFORM.md §pyo3, trap 3). Isolated mode keeps `PYTHON*`
//! variables and user site-packages out.

use std::ffi::CString;
use std::path::Path;
use std::sync::OnceLock;

use pyo3::ffi;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyModule};

use glam::{DAffine3, DVec3};
use serde::Serialize;

use crate::clip::Aabb;
use crate::frustum::{PinholeCamera, Side};
use crate::scene::{CameraSamples, RigInput};

#[derive(Debug, thiserror::Error)]
pub enum RefereeError {
    #[error("cannot start the embedded Python ({python}): {reason}")]
    Init { python: String, reason: String },
    #[error("manifold3d is not importable from {python} ({reason}); run `make setup`")]
    Import { python: String, reason: String },
    #[error("the manifold3d referee failed: {0}")]
    Call(String),
}

static INIT: OnceLock<Result<(), String>> = OnceLock::new();

/// Initialises CPython once, from the virtualenv interpreter `python`.
fn init(python: &Path) -> Result<(), RefereeError> {
    let result = INIT.get_or_init(|| unsafe {
        if ffi::Py_IsInitialized() != 0 {
            return Ok(());
        }
        let mut config = std::mem::MaybeUninit::<ffi::PyConfig>::uninit();
        ffi::PyConfig_InitIsolatedConfig(config.as_mut_ptr());
        let mut config = config.assume_init();
        let exe = CString::new(python.as_os_str().as_encoded_bytes()).map_err(|e| e.to_string())?;
        let status = ffi::PyConfig_SetBytesString(&mut config, &mut config.executable, exe.as_ptr());
        if ffi::PyStatus_Exception(status) != 0 {
            ffi::PyConfig_Clear(&mut config);
            return Err("cannot set the interpreter path".into());
        }
        config.install_signal_handlers = 0;
        let status = ffi::Py_InitializeFromConfig(&config);
        ffi::PyConfig_Clear(&mut config);
        if ffi::PyStatus_Exception(status) != 0 {
            return Err("Py_InitializeFromConfig failed".into());
        }
        // Release the GIL; pyo3 takes it whenever the referee is called.
        ffi::PyEval_SaveThread();
        Ok(())
    });
    result.clone().map_err(|reason| RefereeError::Init { python: python.display().to_string(), reason })
}

const REFEREE_PY: &str = include_str!("referee.py");

/// A handle on the Python `Referee` object.
pub struct Referee {
    object: Py<PyAny>,
}

fn bytes_f64(values: impl IntoIterator<Item = f64>) -> Vec<u8> {
    values.into_iter().flat_map(|v| v.to_le_bytes()).collect()
}

impl Referee {
    /// Starts the interpreter (from `python`, the virtualenv's) and imports
    /// manifold3d.
    pub fn start(python: &Path) -> Result<Referee, RefereeError> {
        if !python.exists() {
            return Err(RefereeError::Init {
                python: python.display().to_string(),
                reason: "no such interpreter; run `make setup`".into(),
            });
        }
        init(python)?;
        Python::attach(|py| {
            let code = CString::new(REFEREE_PY).unwrap();
            let module = PyModule::from_code(py, &code, c"usdstereo_referee.py", c"usdstereo_referee")
                .map_err(|e| RefereeError::Import { python: python.display().to_string(), reason: e.to_string() })?;
            let object = module.getattr("Referee").and_then(|c| c.call0()).map_err(|e| RefereeError::Call(e.to_string()))?;
            Ok(Referee { object: object.unbind() })
        })
    }

    /// Gives the referee frame `index`'s cameras, as the shot authors them
    /// ([`CameraDescription`]); it builds that frame's volumes itself.
    pub fn set_frame(&self, index: usize, description: &CameraDescription) -> Result<(), RefereeError> {
        let json = serde_json::to_string(description).map_err(|e| RefereeError::Call(e.to_string()))?;
        Python::attach(|py| {
            self.object.bind(py).call_method1("set_frame", (index, json)).map(|_| ()).map_err(|e| RefereeError::Call(e.to_string()))
        })
    }

    /// The bounds in rig space of the referee's own `volume` on frame
    /// `index`, `None` when it is empty.
    pub fn volume_box(&self, index: usize, volume: Volume) -> Result<Option<Aabb>, RefereeError> {
        Python::attach(|py| {
            let b = self
                .object
                .bind(py)
                .call_method1("volume_box", (index, volume.name()))
                .and_then(|r| r.extract::<Option<([f64; 3], [f64; 3])>>())
                .map_err(|e| RefereeError::Call(e.to_string()))?;
            Ok(b.map(|(lo, hi)| Aabb { min: DVec3::from(lo), max: DVec3::from(hi) }))
        })
    }

    /// Registers a mesh (points in its own space, triangles); returns
    /// "closed" (a solid), "open" (a surface, refereed triangle by triangle
    /// in its own plane) or "degenerate" (no area).
    pub fn add_mesh(&self, key: u64, points: &[DVec3], triangles: &[[u32; 3]]) -> Result<String, RefereeError> {
        Python::attach(|py| {
            let pts = PyBytes::new(py, &bytes_f64(points.iter().flat_map(|p| [p.x, p.y, p.z])));
            let tris: Vec<u8> = triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
            let tris = PyBytes::new(py, &tris);
            self.object
                .bind(py)
                .call_method1("add_mesh", (key, pts, tris))
                .and_then(|r| r.extract::<String>())
                .map_err(|e| RefereeError::Call(e.to_string()))
        })
    }

    /// The nearest depth (`Extreme::Nearest`) or the deepest, negated
    /// (`Extreme::Deepest`: `-max d`), over `mesh ∩ volume` on frame
    /// `index`, the mesh placed by `local_to_world`; `None` when empty.
    /// `bounds` bound the mesh in its own space.
    pub fn d_min(&self, key: u64, index: usize, volume: Volume, local_to_world: &DAffine3, bounds: &Aabb, extreme: Extreme) -> Result<Option<f64>, RefereeError> {
        let sign = match extreme {
            Extreme::Nearest => 1.0,
            Extreme::Deepest => -1.0,
        };
        Python::attach(|py| {
            let (lo, hi) = (bounds.min.to_array(), bounds.max.to_array());
            self.object
                .bind(py)
                .call_method1("d_min", (key, index, volume.name(), affine_rows(local_to_world), lo, hi, sign))
                .and_then(|r| r.extract::<Option<f64>>())
                .map_err(|e| RefereeError::Call(e.to_string()))
        })
    }

    /// The referee's section of its own `volume` on frame `index` at rig
    /// depth `depth`, within `±half`: (area, xmin, xmax, ymin, ymax).
    pub fn section(&self, index: usize, volume: Volume, depth: f64, half: f64, delta: f64) -> Result<(f64, f64, f64, f64, f64), RefereeError> {
        Python::attach(|py| {
            self.object
                .bind(py)
                .call_method1("section", (index, volume.name(), depth, half, delta))
                .and_then(|r| r.extract::<(f64, f64, f64, f64, f64)>())
                .map_err(|e| RefereeError::Call(e.to_string()))
        })
    }
}

/// Which end of the depth range [`Referee::d_min`] reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Extreme {
    Nearest,
    Deepest,
}

/// The volumes the referee builds for each frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Volume {
    /// An eye's view volume, clipping range included.
    Eye(Side),
    /// The retinal-rivalry volume in front of the screen on that side.
    RivalryNegative(Side),
}

impl Volume {
    fn name(self) -> &'static str {
        match self {
            Volume::Eye(Side::Left) => "eye_left",
            Volume::Eye(Side::Right) => "eye_right",
            Volume::RivalryNegative(Side::Left) => "rf_left",
            Volume::RivalryNegative(Side::Right) => "rf_right",
        }
    }
}

/// An affine map as the three rows of `[M | b]` (`p -> M p + b`).
fn affine_rows(a: &DAffine3) -> [f64; 12] {
    let m = a.matrix3;
    let t = a.translation;
    [m.x_axis.x, m.y_axis.x, m.z_axis.x, t.x, m.x_axis.y, m.y_axis.y, m.z_axis.y, t.y, m.x_axis.z, m.y_axis.z, m.z_axis.z, t.z]
}

/// One camera as the stage authors it on one frame: its lens and clipping
/// range (the fields of [`PinholeCamera`], flattened) and its transform.
#[derive(Clone, Debug, Serialize)]
pub struct AuthoredCamera {
    #[serde(flatten)]
    pub lens: PinholeCamera,
    /// The camera prim's local-to-world transform, rows of `[M | b]`.
    pub to_world: [f64; 12],
}

/// What the referee is told of one frame's stereo camera: the authored
/// values only (never the tool's eyes or planes), plus the depth measure.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum CameraDescription {
    /// A StereoCameraAPI camera: the referee places the eyes itself.
    Api {
        camera: AuthoredCamera,
        interaxial: f64,
        /// `None` for a parallel rig.
        convergence: Option<f64>,
        mode: String,
        pivot: String,
        world_to_rig: [f64; 12],
    },
    /// A `stereoRole` left/right pair, as authored.
    Pair { left: AuthoredCamera, right: AuthoredCamera, world_to_rig: [f64; 12] },
}

fn authored(cam: &CameraSamples, i: usize) -> AuthoredCamera {
    AuthoredCamera {
        lens: PinholeCamera {
            focal_length: cam.focal_length[i],
            horizontal_aperture: cam.horizontal_aperture[i],
            vertical_aperture: cam.vertical_aperture[i],
            horizontal_aperture_offset: cam.horizontal_aperture_offset[i],
            vertical_aperture_offset: cam.vertical_aperture_offset[i],
            near: cam.near[i],
            far: cam.far[i],
        },
        to_world: affine_rows(&cam.local_to_world[i]),
    }
}

impl CameraDescription {
    /// Frame `i` of the shot's rig input; `world_to_rig` is the contract's
    /// depth measure for that frame. `None` when an attribute the rig needs
    /// is not authored (the tool refuses such a shot before this point).
    pub fn of(input: &RigInput, i: usize, world_to_rig: &DAffine3) -> Option<CameraDescription> {
        let w = affine_rows(world_to_rig);
        Some(match input {
            RigInput::Api { camera, attributes } => {
                let mode = attributes.convergence_mode.clone().unwrap_or_else(|| "offAxis".into());
                let convergence = if mode == "parallel" { None } else { Some(*attributes.convergence_distance.as_ref()?.get(i)?) };
                CameraDescription::Api {
                    camera: authored(camera, i),
                    interaxial: *attributes.interaxial.as_ref()?.get(i)?,
                    convergence,
                    mode,
                    pivot: attributes.pivot.clone().unwrap_or_else(|| "center".into()),
                    world_to_rig: w,
                }
            }
            RigInput::Pair { left, right, .. } => {
                CameraDescription::Pair { left: authored(left, i), right: authored(right, i), world_to_rig: w }
            }
        })
    }
}
