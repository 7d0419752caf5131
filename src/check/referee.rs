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

use crate::clip::{Aabb, HalfSpace};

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

fn planes_bytes(planes: &[HalfSpace]) -> Vec<u8> {
    bytes_f64(planes.iter().flat_map(|h| [h.normal.x, h.normal.y, h.normal.z, h.offset]))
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

    /// Registers a mesh (points in its own space, triangles); returns
    /// "closed", "shell" (an open surface made a thin solid) or "degenerate".
    pub fn add_mesh(&self, key: u64, points: &[glam::DVec3], triangles: &[[u32; 3]], shell: f64) -> Result<String, RefereeError> {
        Python::attach(|py| {
            let pts = PyBytes::new(py, &bytes_f64(points.iter().flat_map(|p| [p.x, p.y, p.z])));
            let tris: Vec<u8> = triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
            let tris = PyBytes::new(py, &tris);
            self.object
                .bind(py)
                .call_method1("add_mesh", (key, pts, tris, shell))
                .and_then(|r| r.extract::<String>())
                .map_err(|e| RefereeError::Call(e.to_string()))
        })
    }

    /// `min(g·p + g0)` over `mesh ∩ volume`, `None` when empty. `bounds`
    /// bound the mesh (in the same space as the planes).
    pub fn d_min(&self, key: u64, planes: &[HalfSpace], g: glam::DVec3, g0: f64, bounds: &Aabb) -> Result<Option<f64>, RefereeError> {
        Python::attach(|py| {
            let planes = PyBytes::new(py, &planes_bytes(planes));
            let (lo, hi) = (bounds.min.to_array(), bounds.max.to_array());
            self.object
                .bind(py)
                .call_method1("d_min", (key, planes, g.to_array(), g0, lo, hi))
                .and_then(|r| r.extract::<Option<f64>>())
                .map_err(|e| RefereeError::Call(e.to_string()))
        })
    }

    /// The cross-section of a volume at a depth: (area, xmin, xmax, ymin, ymax).
    pub fn section(&self, planes: &[HalfSpace], depth: f64, half: f64, delta: f64) -> Result<(f64, f64, f64, f64, f64), RefereeError> {
        Python::attach(|py| {
            let planes = PyBytes::new(py, &planes_bytes(planes));
            self.object
                .bind(py)
                .call_method1("section", (planes, depth, half, delta))
                .and_then(|r| r.extract::<(f64, f64, f64, f64, f64)>())
                .map_err(|e| RefereeError::Call(e.to_string()))
        })
    }
}
