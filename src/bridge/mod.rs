//! The pxr bridge: one Python subprocess per run that reads composed stages
//! and authors layers, spoken to in the protocol of [`protocol`].
//!
//! The bridge lives in the project's `python_bridge/` and runs on the
//! project's virtualenv with the `StereoCameraAPI` schema plugin registered.
//! [`Environment::locate`] finds all three from anywhere: environment
//! variables first (`USDSTEREO_HOME`, `USDSTEREO_PYTHON`), then the project
//! the executable was built in, so `target/release/usdstereo` works from any
//! directory and any shell.

pub mod process;
pub mod bounds;
pub mod protocol;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use glam::{DAffine3, DMat4, Vec3};
use rayon::prelude::*;
use serde_json::{json, Value as Json};

use crate::clip::Aabb;
use crate::composition::{Composition, StageOptions};
use crate::layer::Layer;
use crate::scene::*;
use crate::shapes::{self, Shape};
use process::{Failure, Supervised};
use protocol::{Message, ProtocolError};

/// Where the tool finds its Python side.
#[derive(Clone, Debug)]
pub struct Environment {
    pub home: PathBuf,
    pub python: PathBuf,
    pub bridge_script: PathBuf,
    pub schema_plugin: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("{0}")]
    Setup(String),
    #[error("cannot start the USD bridge ({python}): {source}")]
    Spawn { python: PathBuf, source: std::io::Error },
    /// Every reply has a deadline (`--bridge-timeout`); the bridge was killed.
    #[error("the USD bridge did not answer within {seconds} s and was stopped (a stage that takes longer to read needs a larger --bridge-timeout){}", tail(.stderr))]
    Timeout { seconds: f64, stderr: String },
    #[error("the USD bridge stopped unexpectedly ({status}){}", tail(.stderr))]
    Died { status: String, stderr: String },
    #[error("the USD bridge stopped in the middle of a message ({status}){}", tail(.stderr))]
    DiedMidMessage { status: String, stderr: String },
    /// Something wrote text on the protocol stream; the bridge was killed.
    #[error("the USD bridge wrote \"{text}\" where a protocol message belongs, and was stopped{}", tail(.stderr))]
    Garbage { text: String, stderr: String },
    /// A malformed or unexpected message; the bridge was killed.
    #[error("the USD bridge sent something unexpected ({what}) and was stopped{}", tail(.stderr))]
    Broken { what: String, stderr: String },
    /// A decoding error before supervision turns it into [`BridgeError::Broken`].
    #[error("the USD bridge sent something unexpected: {0}")]
    Protocol(String),
    /// A failure the bridge reported, already one line naming what is wrong.
    #[error("{message}")]
    Reported { kind: String, message: String },
    #[error("{stage}: {prim}: {source}")]
    Topology { stage: String, prim: String, source: TopologyError },
    #[error("{stage}: {prim}: {source}")]
    Shape { stage: String, prim: String, source: shapes::ShapeError },
}

fn tail(stderr: &str) -> String {
    let last: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    match last.last() {
        Some(l) => format!("; the bridge's last message: {}", l.trim()),
        None => String::new(),
    }
}

impl From<ProtocolError> for BridgeError {
    fn from(e: ProtocolError) -> Self {
        BridgeError::Protocol(e.to_string())
    }
}

/// glibc's `M_MMAP_THRESHOLD` for the tool and the bridge: allocations
/// below it come from the heap instead of their own mappings (its largest
/// allowed value on 64-bit).
pub const MALLOC_MMAP_THRESHOLD: i32 = 32 << 20;
/// glibc's `M_TRIM_THRESHOLD`: free memory at the top of a heap is given
/// back to the kernel only beyond this.
pub const MALLOC_TRIM_THRESHOLD: i32 = 1 << 30;

/// Keeps freed memory in this process for the next allocation instead of
/// giving it back to the kernel (glibc; elsewhere nothing). A streamed read
/// allocates and frees megabytes per frame on both sides (blobs, points,
/// triangles, decoded crate values); with glibc's defaults each of those
/// is a fresh mapping or a trimmed heap, faulted in page by page again on
/// every frame: a third of the CPU of reading an FX cache
/// (`bench/drawn.py`). The peak is what it was (freed memory is reused,
/// not added to). The bridge gets the same settings through glibc's
/// environment variables ([`Bridge::start_with_timeout`]).
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes the allocator's parameters.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MALLOC_MMAP_THRESHOLD);
        libc::mallopt(libc::M_TRIM_THRESHOLD, MALLOC_TRIM_THRESHOLD);
    }
}

/// A mesh id whose mesh an [`Arrivals::settle`] removed.
const REMOVED: u32 = u32::MAX;

/// The most gprims an `expect` message makes the reader reserve room for
/// (a larger count is still read, the lists growing as they go).
const MAX_EXPECTED_GPRIMS: u64 = 1 << 24;

const BRIDGE_SCRIPT: &str = "python_bridge/start_bridge.py";
const SCHEMA_PLUGIN: &str = "schemas/StereoCameraAPI";

impl Environment {
    /// Finds the project, its virtualenv and the schema plugin.
    pub fn locate() -> Result<Environment, BridgeError> {
        let home = Self::home()?;
        let python = match std::env::var_os("USDSTEREO_PYTHON") {
            Some(p) => PathBuf::from(p),
            None => home.join(".venv/bin/python"),
        };
        if !python.exists() {
            return Err(BridgeError::Setup(format!(
                "the project's Python environment is missing ({}); run `make setup` in {} (or set USDSTEREO_PYTHON)",
                python.display(),
                home.display()
            )));
        }
        Ok(Environment {
            bridge_script: home.join(BRIDGE_SCRIPT),
            schema_plugin: home.join(SCHEMA_PLUGIN),
            python,
            home,
        })
    }

    fn home() -> Result<PathBuf, BridgeError> {
        let is_home = |p: &Path| p.join(BRIDGE_SCRIPT).is_file();
        if let Some(h) = std::env::var_os("USDSTEREO_HOME") {
            let h = PathBuf::from(h);
            return if is_home(&h) {
                Ok(h)
            } else {
                Err(BridgeError::Setup(format!("USDSTEREO_HOME={} has no {BRIDGE_SCRIPT}", h.display())))
            };
        }
        // <home>/target/<profile>/usdstereo (and deps/ for test binaries).
        if let Ok(exe) = std::env::current_exe().and_then(|e| e.canonicalize()) {
            for up in exe.ancestors().skip(1).take(4) {
                if is_home(up) {
                    return Ok(up.to_path_buf());
                }
            }
        }
        let built = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        if is_home(&built) {
            return Ok(built);
        }
        Err(BridgeError::Setup(format!(
            "cannot find the usdstereo project (its {BRIDGE_SCRIPT}); set USDSTEREO_HOME to the project folder"
        )))
    }

    /// The project's Python running `script`: the one way this tool starts
    /// Python (the bridge, the farm driver). `-E` ignores the PYTHON*
    /// variables of whatever shell we run in and `-s` the user's
    /// site-packages, so the virtualenv alone decides what imports.
    pub fn python_command(&self, script: &Path) -> Command {
        let mut c = Command::new(&self.python);
        c.arg("-E").arg("-s").arg(script).env("PYTHONUNBUFFERED", "1").env("PYTHONDONTWRITEBYTECODE", "1");
        c
    }

    /// `PXR_PLUGINPATH_NAME` with the schema plugin first (absolute: pxr
    /// resolves relative entries against its own library folder).
    pub fn plugin_path(&self) -> std::ffi::OsString {
        let mut v = std::ffi::OsString::from(self.schema_plugin.canonicalize().unwrap_or(self.schema_plugin.clone()));
        if let Some(old) = std::env::var_os("PXR_PLUGINPATH_NAME") {
            if !old.is_empty() {
                v.push(":");
                v.push(old);
            }
        }
        v
    }
}

/// A running bridge process.
pub struct Bridge {
    process: Supervised,
    pub usd_version: Vec<u64>,
    pub schema_registered: bool,
    /// The layers the last stage read uses (its `stage_info`), for the
    /// farm's fingerprint.
    pub used_layers: Vec<LayerUse>,
}

/// A layer a composed stage uses (`GetUsedLayers`): its resolved file, or
/// for a layer without one its name and the SHA-256 the bridge computed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LayerUse {
    pub path: String,
    pub sha256: Option<String>,
}

fn decode_used_layers(info: &Message) -> Vec<LayerUse> {
    let list = info.get("used_layers").as_array().cloned().unwrap_or_default();
    list.iter()
        .filter_map(|l| Some(LayerUse { path: l["path"].as_str()?.to_string(), sha256: l["sha256"].as_str().map(String::from) }))
        .collect()
}

/// What `read_scene` asks for.
#[derive(Clone, Debug, Default)]
pub struct SceneRequest {
    pub stage: PathBuf,
    pub camera: Option<String>,
    pub frames: Option<(f64, f64)>,
}

impl SceneRequest {
    /// The `read_scene` message (PROTOCOL.md): with `options`, the geometry
    /// too; without, the stage info and rig only (`"geometry": false`).
    fn to_json(&self, options: Option<&SceneOptions>) -> Json {
        let mut m = json!({
            "type": "read_scene",
            "stage": self.stage.to_string_lossy(),
            "camera": self.camera,
            "frames": self.frames.map(|(a, b)| vec![a, b]),
        });
        match options {
            Some(o) => {
                let layers: Vec<String> = o.layers.iter().map(|p| p.to_string_lossy().into_owned()).collect();
                m["layers"] = json!(layers);
                m["include_generated"] = json!(o.include_generated);
                if o.without_colors {
                    m["display_colors"] = json!(false);
                }
            }
            None => m["geometry"] = json!(false),
        }
        m
    }
}

/// Optional parts of a `read_scene` request (review renders; PROTOCOL.md).
#[derive(Clone, Debug, Default)]
pub struct SceneOptions {
    /// Layers composed over the stage, strongest first.
    pub layers: Vec<PathBuf>,
    /// Also read the tool's own prims (the floating-window meshes).
    pub include_generated: bool,
    /// No review colours: every mesh is grey (a run that draws nothing
    /// saves the bridge a primvar and material lookup per gprim).
    pub without_colors: bool,
}

/// What a read brings beside the [`Scene`]: one review colour per mesh.
#[derive(Clone, Debug, Default)]
pub struct SceneExtras {
    /// Linear RGB in [0, 1], indexed like [`Scene::meshes`].
    pub mesh_colors: Vec<[f32; 3]>,
}

/// The stage's RenderSettings, if it has one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RenderSettings {
    pub path: Option<String>,
    pub resolution: Option<(u32, u32)>,
    pub pixel_aspect_ratio: f64,
}

/// Statistics the bridge reports with a scene (for `--verbose`).
#[derive(Clone, Debug, Default)]
pub struct ReadStats {
    pub bridge: Json,
}

impl Bridge {
    /// Starts the bridge with the default reply deadline
    /// ([`process::DEFAULT_REPLY_TIMEOUT`]).
    pub fn start(env: &Environment) -> Result<Bridge, BridgeError> {
        Self::start_with_timeout(env, process::DEFAULT_REPLY_TIMEOUT)
    }

    /// Starts the bridge; every reply must arrive within `reply_timeout`.
    pub fn start_with_timeout(env: &Environment, reply_timeout: Duration) -> Result<Bridge, BridgeError> {
        let mut command = env.python_command(&env.bridge_script);
        command.env("PXR_PLUGINPATH_NAME", env.plugin_path());
        // The bridge's glibc keeps freed memory too ([`keep_freed_memory`]),
        // and numpy's OpenBLAS runs no threads of its own: they spin after
        // every matrix product, and the bridge's are 4x4s on one core.
        command
            .env("MALLOC_MMAP_THRESHOLD_", MALLOC_MMAP_THRESHOLD.to_string())
            .env("MALLOC_TRIM_THRESHOLD_", MALLOC_TRIM_THRESHOLD.to_string())
            .env("OPENBLAS_NUM_THREADS", "1");
        let process = Supervised::spawn(command, reply_timeout).map_err(|source| BridgeError::Spawn { python: env.python.clone(), source })?;
        let mut bridge = Bridge { process, usd_version: vec![], schema_registered: false, used_layers: vec![] };
        let hello = bridge.receive()?;
        if hello.kind() != "hello" {
            return Err(bridge.broken(format!("expected hello, got {}", hello.kind())));
        }
        if hello.get("protocol").as_u64() != Some(protocol::VERSION as u64) {
            return Err(bridge.broken(format!("the bridge speaks protocol {}", hello.get("protocol"))));
        }
        bridge.usd_version = hello.get("usd_version").as_array().map(|a| a.iter().filter_map(Json::as_u64).collect()).unwrap_or_default();
        bridge.schema_registered = hello.get("schema_registered").as_bool().unwrap_or(false);
        // Large blobs through shared memory when the bridge offers it (not
        // null) and its slots open here (Linux); else every blob comes
        // through the pipe.
        if let Ok(blobs) = protocol::SharedBlobs::open(hello.get("shared_blobs")) {
            bridge.process.share_blobs(blobs);
            bridge.send(Message::new(json!({"type": "shared_blobs"})))?;
            bridge.expect_done()?;
        }
        Ok(bridge)
    }

    /// The bridge process id (for its memory use in `--timings`).
    pub fn pid(&self) -> u32 {
        self.process.pid()
    }

    /// The bridge's diagnostics so far (pxr warnings, for `--verbose`).
    pub fn diagnostics(&self) -> String {
        self.process.diagnostics()
    }

    /// A supervision failure as the error the user sees, with stderr's tail.
    fn failed(&self, f: Failure) -> BridgeError {
        let stderr = self.diagnostics();
        match f {
            Failure::Timeout { seconds } => BridgeError::Timeout { seconds, stderr },
            Failure::Closed { status } => BridgeError::Died { status, stderr },
            Failure::MidMessage { status } => BridgeError::DiedMidMessage { status, stderr },
            Failure::Garbage { text } => BridgeError::Garbage { text, stderr },
            Failure::Frame { what } => BridgeError::Broken { what, stderr },
        }
    }

    /// Stops a bridge that sent something unusable; the error names it.
    fn broken(&mut self, what: String) -> BridgeError {
        self.process.stop(&what);
        BridgeError::Broken { what, stderr: self.diagnostics() }
    }

    /// Turns a decoding error of a reply into a stopped bridge.
    fn supervised<T>(&mut self, r: Result<T, BridgeError>) -> Result<T, BridgeError> {
        match r {
            Err(BridgeError::Protocol(what)) => Err(self.broken(what)),
            other => other,
        }
    }

    fn send(&mut self, msg: Message) -> Result<(), BridgeError> {
        self.process.send(msg).map_err(|f| self.failed(f))
    }

    fn receive(&mut self) -> Result<Message, BridgeError> {
        match self.process.receive() {
            Ok(m) if m.kind() == "error" => Err(BridgeError::Reported {
                kind: m.get("kind").as_str().unwrap_or("internal").into(),
                message: m.get("message").as_str().unwrap_or("unknown error").into(),
            }),
            Ok(m) => Ok(m),
            Err(f) => Err(self.failed(f)),
        }
    }

    /// Sets how every stage this bridge opens resolves and composes
    /// (`stage_options`: search paths, variant selections, strict mode).
    /// A bridge starts with pxr's own resolution, so the defaults are not
    /// sent (one request fewer; fault-injection bridges need not speak it).
    pub fn set_stage_options(&mut self, options: &StageOptions) -> Result<(), BridgeError> {
        if *options == StageOptions::default() {
            return Ok(());
        }
        self.send(Message::new(options.request()))?;
        self.expect_done()
    }

    /// Reads the composed stage: stage info, rig samples, geometry.
    pub fn read_scene(&mut self, req: &SceneRequest) -> Result<(Scene, ReadStats), BridgeError> {
        self.read_scene_with(req, &SceneOptions::default()).map(|(scene, _, stats)| (scene, stats))
    }

    /// [`Bridge::read_scene`] with the optional review fields, returning the
    /// per-mesh colours too.
    pub fn read_scene_with(&mut self, req: &SceneRequest, opts: &SceneOptions) -> Result<(Scene, SceneExtras, ReadStats), BridgeError> {
        self.read_scene_streamed(req, opts, &mut KeepEverything)
    }

    /// [`Bridge::read_scene_with`], handing `arrivals` each mesh drawn by
    /// one placement as it arrives ([`Arrivals`]); every later message is
    /// decoded as usual.
    pub fn read_scene_streamed(
        &mut self,
        req: &SceneRequest,
        opts: &SceneOptions,
        arrivals: &mut dyn Arrivals,
    ) -> Result<(Scene, SceneExtras, ReadStats), BridgeError> {
        let r = self.read_scene_unsupervised(req, opts, arrivals);
        self.supervised(r)
    }

    fn read_scene_unsupervised(
        &mut self,
        req: &SceneRequest,
        opts: &SceneOptions,
        arrivals: &mut dyn Arrivals,
    ) -> Result<(Scene, SceneExtras, ReadStats), BridgeError> {
        self.send(Message::new(req.to_json(Some(opts))))?;
        let mut colors: Vec<[f32; 3]> = Vec::new();
        let stage_name = req.stage.display().to_string();
        let info = self.receive()?;
        self.used_layers = decode_used_layers(&info);
        let (stage, frames) = decode_stage_info(&info, &req.stage);
        let nf = frames.len();
        let rig_msg = self.receive()?;
        let rig = decode_rig(&rig_msg, nf)?;
        let mut scene = Scene { stage, frames, rig, meshes: vec![], placements: vec![] };
        // Per mesh: drawn by one placement only; its per-frame points still
        // arriving in `mesh_points`.
        let mut once: Vec<bool> = Vec::new();
        // Per mesh id of the bridge, its index in `scene.meshes` (an
        // [`Arrivals::settle`] may remove the last meshes; `REMOVED` then).
        let mut mesh_index: Vec<u32> = Vec::new();
        let mut pending: std::collections::HashMap<usize, PendingPoints> = Default::default();
        let stats;
        loop {
            let m = self.receive()?;
            match m.kind() {
                "expect" => {
                    // Sized once: grown by doubling, the lists' old copies
                    // stay in the heap (a third of the peak on 10^5 props).
                    let n = m.get("gprims").as_u64().map_or(0, |n| n.min(MAX_EXPECTED_GPRIMS) as usize);
                    scene.meshes.reserve(n.saturating_sub(scene.meshes.len()));
                    scene.placements.reserve(n.saturating_sub(scene.placements.len()));
                    once.reserve(n);
                    colors.reserve(n);
                }
                "meshes" => {
                    let first = scene.meshes.len();
                    let (meshes, placed_once_flags, streamed) = decode_meshes(&m, nf, &stage_name)?;
                    scene.meshes.extend(meshes);
                    mesh_index.extend(first as u32..scene.meshes.len() as u32);
                    once.extend(placed_once_flags);
                    for i in streamed {
                        let n_points = scene.meshes[first + i].points.at(0).len();
                        pending.insert(first + i, PendingPoints { n_points, ..PendingPoints::default() });
                    }
                    colors.extend(decode_colors(&m, scene.meshes.len() - colors.len())?);
                }
                "mesh_points" => {
                    let mesh = m
                        .get("mesh")
                        .as_u64()
                        .and_then(|i| mesh_index.get(i as usize))
                        .map(|&i| i as usize)
                        .filter(|i| pending.contains_key(i))
                        .ok_or_else(|| perr("mesh_points for a mesh that expects none"))?;
                    let state = pending.get_mut(&mesh).expect("checked above");
                    let (v, shape) = m.f32_slice(m.get("points"))?;
                    let (n, first) = (state.n_points, state.received);
                    if m.get("first_frame").as_u64() != Some(first as u64) || shape.len() != 3 || shape[1] != n || shape[2] != 3 || first + shape[0] > nf {
                        return Err(perr(format!("mesh_points of shape {shape:?} from frame {}", m.get("first_frame"))));
                    }
                    let frames: Vec<Vec<Vec3>> = v.chunks_exact((3 * n).max(1)).take(shape[0]).map(to_vec3).collect();
                    state.received += frames.len();
                    let prim = scene.meshes[mesh].source.clone();
                    let topology = |source| BridgeError::Topology { stage: stage_name.clone(), prim: prim.clone(), source };
                    if first == 0 {
                        state.taken_by = state.placement.filter(|&j| arrivals.wants_frames(&scene, j));
                    }
                    if let Some(j) = state.taken_by {
                        let bounds = crate::scene::frames_bounds(&frames, first, n).map_err(topology)?;
                        arrivals.frames(&mut scene, j, first, frames, bounds);
                    } else {
                        state.frames.extend(frames);
                    }
                    if state.received == nf {
                        let state = pending.remove(&mesh).expect("checked above");
                        if state.taken_by.is_none() {
                            scene.meshes[mesh].move_points(state.frames).map_err(topology)?;
                            if let Some(j) = state.placement {
                                arrivals.placed_once(&mut scene, j);
                            }
                        }
                    }
                }
                "shapes" => {
                    let first = scene.meshes.len();
                    scene.meshes.extend(decode_shapes(&m, &stage_name)?);
                    mesh_index.extend(first as u32..scene.meshes.len() as u32);
                    once.resize(scene.meshes.len(), false);
                    let list = m.get("shapes").as_array().cloned().unwrap_or_default();
                    colors.extend(list.iter().map(|s| color_json(&s["display_color"])));
                }
                "placements" => {
                    let first = scene.placements.len();
                    let mut placements = decode_placements(&m, nf, mesh_index.len())?;
                    for p in &mut placements {
                        p.mesh = mesh_index[p.mesh as usize];
                        if p.mesh == REMOVED {
                            return Err(perr("a placement of a mesh already drawn once"));
                        }
                    }
                    scene.placements.extend(placements);
                    for j in first..scene.placements.len() {
                        let mesh = scene.placements[j].mesh as usize;
                        if once[mesh] {
                            match pending.get_mut(&mesh) {
                                // Its frames follow (a streamed mesh placed first).
                                Some(state) => state.placement = Some(j),
                                None => arrivals.placed_once(&mut scene, j),
                            }
                        }
                    }
                    if let Some(from) = arrivals.settle(&mut scene) {
                        // The ids of the meshes removed (the last ones) name
                        // nothing now.
                        for i in mesh_index.iter_mut().rev().take_while(|i| **i != REMOVED && **i as usize >= from) {
                            *i = REMOVED;
                        }
                        once.truncate(from);
                        once.resize(scene.meshes.len(), false);
                        colors.truncate(from);
                        colors.resize(scene.meshes.len(), GREY);
                    }
                }
                "composition" => {
                    // A set read in parts composes a block at a time, and
                    // knows what the whole stage composes only at the end:
                    // this replaces what `stage_info` said (PROTOCOL.md).
                    scene.stage.composition = Composition::from_json(m.get("composition"));
                    self.used_layers = decode_used_layers(&m);
                }
                "done" => {
                    stats = ReadStats { bridge: m.get("stats").clone() };
                    break;
                }
                other => return Err(perr(format!("unexpected message {other}"))),
            }
        }
        if let Some(mesh) = pending.keys().min() {
            return Err(perr(format!("the per-frame points of mesh {mesh} stopped short")));
        }
        colors.resize(scene.meshes.len(), GREY);
        Ok((scene, SceneExtras { mesh_colors: colors }, stats))
    }

    /// The stage's render resolution (its RenderSettings prim), if any.
    pub fn render_settings(&mut self, stage: &Path) -> Result<RenderSettings, BridgeError> {
        self.send(Message::new(json!({"type": "render_settings", "stage": stage.to_string_lossy()})))?;
        let m = self.receive()?;
        if m.kind() != "render_settings" {
            return Err(self.broken(format!("expected render_settings, got {}", m.kind())));
        }
        let resolution = m.get("resolution").as_array().and_then(|a| match a.as_slice() {
            [w, h] => Some((w.as_u64()? as u32, h.as_u64()? as u32)),
            _ => None,
        });
        let out = RenderSettings {
            path: m.get("path").as_str().map(String::from),
            resolution,
            pixel_aspect_ratio: m.get("pixel_aspect_ratio").as_f64().filter(|v| v.is_finite() && *v > 0.0).unwrap_or(1.0),
        };
        self.expect_done()?;
        Ok(out)
    }

    /// Reads the stage info and the rig only, no geometry (`"geometry":
    /// false`): what `usdstereo finalize` needs. The scene has no meshes.
    pub fn read_rig_only(&mut self, req: &SceneRequest) -> Result<Scene, BridgeError> {
        let r = self.read_rig_only_unsupervised(req);
        self.supervised(r)
    }

    fn read_rig_only_unsupervised(&mut self, req: &SceneRequest) -> Result<Scene, BridgeError> {
        self.send(Message::new(req.to_json(None)))?;
        let info = self.receive()?;
        self.used_layers = decode_used_layers(&info);
        let (stage, frames) = decode_stage_info(&info, &req.stage);
        let rig = decode_rig(&self.receive()?, frames.len())?;
        self.expect_done()?;
        Ok(Scene { stage, frames, rig, meshes: vec![], placements: vec![] })
    }

    /// Authors `layer` at `path` (atomically: written aside, then renamed).
    pub fn write_layer(&mut self, path: &Path, layer: &Layer) -> Result<(), BridgeError> {
        let (body, blobs) = crate::layer::encode(layer);
        let header = json!({"type": "write_layer", "path": path.to_string_lossy(), "layer": body});
        self.send(Message { header, blobs })?;
        self.expect_done()
    }

    /// A layer's `customLayerData` (as JSON) and root prim paths.
    pub fn layer_info(&mut self, path: &Path) -> Result<(Json, Vec<String>), BridgeError> {
        self.send(Message::new(json!({"type": "layer_info", "path": path.to_string_lossy()})))?;
        let m = self.receive()?;
        if m.kind() != "layer_info" {
            return Err(self.broken(format!("expected layer_info, got {}", m.kind())));
        }
        let roots = m.get("root_prims").as_array().map(|a| a.iter().filter_map(|v| v.as_str().map(String::from)).collect()).unwrap_or_default();
        let data = m.get("custom_layer_data").clone();
        self.expect_done()?;
        Ok((data, roots))
    }

    /// Runs pxr's UsdValidation on the stage the layers compose (strongest
    /// first); returns (errors, warnings).
    pub fn validate(&mut self, layers: &[PathBuf]) -> Result<(Vec<String>, Vec<String>), BridgeError> {
        let paths: Vec<String> = layers.iter().map(|p| p.to_string_lossy().into_owned()).collect();
        self.send(Message::new(json!({"type": "validate", "layers": paths})))?;
        let m = self.receive()?;
        let list = |k: &str| m.get(k).as_array().map(|a| a.iter().filter_map(|v| v.as_str().map(String::from)).collect()).unwrap_or_default();
        let out = (list("errors"), list("warnings"));
        self.expect_done()?;
        Ok(out)
    }

    fn expect_done(&mut self) -> Result<(), BridgeError> {
        let m = self.receive()?;
        if m.kind() == "done" {
            Ok(())
        } else {
            Err(self.broken(format!("expected done, got {}", m.kind())))
        }
    }
}

// Dropping a Bridge drops its `Supervised` process: stdin is closed, the
// bridge gets `process::EXIT_GRACE` to exit, then it is killed.

/// The review colour of a gprim with none (PROTOCOL.md).
const GREY: [f32; 3] = [0.6, 0.6, 0.6];

fn color_json(v: &Json) -> [f32; 3] {
    match v.as_array().map(|a| a.iter().filter_map(Json::as_f64).collect::<Vec<_>>()) {
        Some(c) if c.len() == 3 && c.iter().all(|x| x.is_finite()) => [c[0] as f32, c[1] as f32, c[2] as f32].map(|x| x.clamp(0.0, 1.0)),
        _ => GREY,
    }
}

/// The `display_colors` of a `meshes` batch of `n` meshes (grey if absent).
fn decode_colors(m: &Message, n: usize) -> Result<Vec<[f32; 3]>, BridgeError> {
    if m.get("display_colors").is_null() {
        return Ok(vec![GREY; n]);
    }
    let (v, shape) = m.f32s(m.get("display_colors"))?;
    if shape != [n, 3] {
        return Err(perr(format!("display_colors of shape {shape:?}, expected [{n}, 3]")));
    }
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]].map(|x| if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.6 })).collect())
}

/// The `stage_info` message: the stage's metadata and the frames read.
fn decode_stage_info(info: &Message, path: &Path) -> (StageInfo, Vec<f64>) {
    let frames: Vec<f64> = info.get("frames").as_array().map(|a| a.iter().filter_map(Json::as_f64).collect()).unwrap_or_default();
    let stage = StageInfo {
        path: path.to_path_buf(),
        up_axis: if info.get("up_axis").as_str() == Some("Z") { UpAxis::Z } else { UpAxis::Y },
        meters_per_unit: info.get("meters_per_unit").as_f64().unwrap_or(0.01),
        start_time_code: info.get("start_time_code").as_f64().unwrap_or(0.0),
        end_time_code: info.get("end_time_code").as_f64().unwrap_or(0.0),
        time_codes_per_second: info.get("time_codes_per_second").as_f64().unwrap_or(24.0),
        frames_per_second: info.get("frames_per_second").as_f64().unwrap_or(24.0),
        default_prim: info.get("default_prim").as_str().map(String::from),
        composition: Composition::from_json(info.get("composition")),
    };
    (stage, frames)
}

fn perr(m: impl Into<String>) -> BridgeError {
    BridgeError::Protocol(m.into())
}

fn matrices(m: &Message, r: &Json, n: usize) -> Result<Vec<DAffine3>, BridgeError> {
    let (v, shape) = m.f64s(r)?;
    if shape != [n, 16] {
        return Err(perr(format!("matrices of shape {shape:?}, expected [{n}, 16]")));
    }
    Ok(v.chunks_exact(16).map(|c| DAffine3::from_mat4(DMat4::from_cols_slice(c))).collect())
}

fn floats(m: &Message, r: &Json, n: usize) -> Result<Vec<f64>, BridgeError> {
    let (v, shape) = m.f64s(r)?;
    if shape != [n] {
        return Err(perr(format!("values of shape {shape:?}, expected [{n}]")));
    }
    Ok(v)
}

fn decode_camera(m: &Message, c: &Json, n: usize) -> Result<CameraSamples, BridgeError> {
    let f = |k: &str| floats(m, &c[k], n);
    Ok(CameraSamples {
        path: c["path"].as_str().unwrap_or("").into(),
        projection: c["projection"].as_array().map(|a| a.iter().map(|v| v.as_str().unwrap_or("").to_string()).collect()).unwrap_or_default(),
        local_to_world: matrices(m, &c["local_to_world"], n)?,
        focal_length: f("focal_length")?,
        horizontal_aperture: f("horizontal_aperture")?,
        vertical_aperture: f("vertical_aperture")?,
        horizontal_aperture_offset: f("horizontal_aperture_offset")?,
        vertical_aperture_offset: f("vertical_aperture_offset")?,
        near: f("near")?,
        far: f("far")?,
    })
}

fn decode_attributes(m: &Message, a: &Json, n: usize) -> Result<StereoAttributes, BridgeError> {
    let opt = |k: &str| -> Result<Option<Vec<f64>>, BridgeError> {
        if a[k].is_null() {
            Ok(None)
        } else {
            floats(m, &a[k], n).map(Some)
        }
    };
    Ok(StereoAttributes {
        path: a["path"].as_str().unwrap_or("").into(),
        interaxial: opt("interaxial")?,
        convergence_distance: opt("convergence_distance")?,
        screen_width: opt("screen_width")?,
        max_positive_parallax: opt("max_positive_parallax")?,
        max_negative_parallax: opt("max_negative_parallax")?,
        convergence_mode: a["convergence_mode"].as_str().map(String::from),
        pivot: a["pivot"].as_str().map(String::from),
    })
}

fn decode_rig(m: &Message, n: usize) -> Result<RigInput, BridgeError> {
    if m.kind() != "rig" {
        return Err(perr(format!("expected rig, got {}", m.kind())));
    }
    match m.get("kind").as_str() {
        Some("api") => Ok(RigInput::Api {
            camera: decode_camera(m, m.get("camera"), n)?,
            attributes: decode_attributes(m, m.get("attributes"), n)?,
        }),
        Some("pair") => Ok(RigInput::Pair {
            parent: m.get("parent").as_str().unwrap_or("").into(),
            parent_to_world: matrices(m, m.get("parent_to_world"), n)?,
            left: decode_camera(m, m.get("left"), n)?,
            right: decode_camera(m, m.get("right"), n)?,
            attributes: decode_attributes(m, m.get("attributes"), n)?,
        }),
        other => Err(perr(format!("unknown rig kind {other:?}"))),
    }
}

/// Splits a flat array into consecutive runs of the given lengths.
fn runs<'a, T>(flat: &'a [T], lens: &[u32], what: &str) -> Result<Vec<&'a [T]>, BridgeError> {
    let mut out = Vec::with_capacity(lens.len());
    let mut at = 0usize;
    for &l in lens {
        let end = at.checked_add(l as usize).filter(|&e| e <= flat.len()).ok_or_else(|| perr(format!("{what} runs overflow")))?;
        out.push(&flat[at..end]);
        at = end;
    }
    Ok(out)
}

/// Points from their flat coordinates (whole points; a remainder is
/// ignored), moved three floats at a time.
fn to_vec3(v: &[f32]) -> Vec<Vec3> {
    let points = bytemuck::cast_slice::<f32, [f32; 3]>(&v[..v.len() / 3 * 3]);
    if points.len() >= PARALLEL_MIN_ITEMS {
        return points.par_iter().map(|&a| Vec3::from_array(a)).collect();
    }
    points.iter().map(|&a| Vec3::from_array(a)).collect()
}

/// What [`Bridge::read_scene_streamed`] hands on as the scene arrives: the
/// meshes drawn by one placement each (a gprim outside any prototype), so
/// its caller can detect on them and drop their geometry. Each call sees
/// the scene read so far (stage, frames, rig, the meshes and placements up
/// to the one named).
pub trait Arrivals {
    /// Placement `placement` and every point of the mesh it alone draws
    /// have arrived.
    fn placed_once(&mut self, scene: &mut Scene, placement: usize);

    /// Whether to be handed the per-frame points of the mesh placement
    /// `placement` alone draws as they arrive ([`Arrivals::frames`]),
    /// instead of the mesh keeping them (asked once, before its first
    /// frames, when its placement came before them: a streamed skinned
    /// character, PROTOCOL.md). The mesh holds its first frame's points.
    fn wants_frames(&mut self, scene: &Scene, placement: usize) -> bool;

    /// Frames `first .. first + frames.len()` of those points, checked
    /// (their point count, finite: `bounds` are theirs), in order until the
    /// last frame; the mesh is the receiver's to keep or drop.
    fn frames(&mut self, scene: &mut Scene, placement: usize, first: usize, frames: Vec<Vec<Vec3>>, bounds: Vec<Aabb>);

    /// Called once each placement of a message is handed on: the receiver
    /// may remove the scene's last meshes and placements when none of them
    /// can be named again (meshes drawn once whose placement has come, and
    /// those placements: the bridge names a placement only in its own
    /// message), and append others in their place. Returns the index of
    /// the first mesh removed (`None`: nothing was).
    fn settle(&mut self, _scene: &mut Scene) -> Option<usize> {
        None
    }
}

/// [`Arrivals`] that keeps every mesh whole (a read for `check` or review).
struct KeepEverything;

impl Arrivals for KeepEverything {
    fn placed_once(&mut self, _: &mut Scene, _: usize) {}

    fn wants_frames(&mut self, _: &Scene, _: usize) -> bool {
        false
    }

    fn frames(&mut self, _: &mut Scene, _: usize, _: usize, _: Vec<Vec<Vec3>>, _: Vec<Aabb>) {
        unreachable!("KeepEverything wants no frames")
    }
}

/// A streamed mesh whose per-frame points are still arriving.
#[derive(Default)]
struct PendingPoints {
    /// Its point count (every frame's).
    n_points: usize,
    /// The frames received so far.
    received: usize,
    /// Those frames, kept unless `taken_by`.
    frames: Vec<Vec<Vec3>>,
    /// Its placement, once arrived (drawn by it alone).
    placement: Option<usize>,
    /// The placement whose [`Arrivals`] takes its frames as they come.
    taken_by: Option<usize>,
}

/// A `meshes` batch: its meshes, whether each is drawn by one placement
/// only (`placed_once`), and the batch indices of those whose per-frame
/// points follow in `mesh_points` (`streamed`; static until they arrive).
fn decode_meshes(m: &Message, nf: usize, stage: &str) -> Result<(Vec<Mesh>, Vec<bool>, Vec<usize>), BridgeError> {
    let paths: Vec<String> = m.get("paths").as_array().ok_or_else(|| perr("meshes without paths"))?.iter().map(|p| p.as_str().unwrap_or("").to_string()).collect();
    let left: Vec<bool> = m.get("left_handed").as_array().map(|a| a.iter().map(|v| v.as_bool().unwrap_or(false)).collect()).unwrap_or_default();
    let (point_counts, _) = m.u32s(m.get("point_counts"))?;
    let (points, _) = m.f32_slice(m.get("points"))?;
    let (fc_len, _) = m.u32s(m.get("face_counts_len"))?;
    let (fc, _) = m.i32_slice(m.get("face_counts"))?;
    let (ix_len, _) = m.u32s(m.get("indices_len"))?;
    let (ix, _) = m.i32_slice(m.get("indices"))?;
    let (h_len, _) = m.u32s(m.get("holes_len"))?;
    let (h, _) = m.i32s(m.get("holes"))?;
    let n = paths.len();
    if [point_counts.len(), fc_len.len(), ix_len.len(), h_len.len(), left.len()].iter().any(|&l| l != n) {
        return Err(perr("mesh batch arrays disagree in length"));
    }
    let pts3: Vec<u32> = point_counts.iter().map(|c| c * 3).collect();
    let pts = runs(&points, &pts3, "points")?;
    let fcs = runs(&fc, &fc_len, "faceVertexCounts")?;
    let ixs = runs(&ix, &ix_len, "faceVertexIndices")?;
    let hs = runs(&h, &h_len, "holeIndices")?;
    let mut animated: Vec<Option<Vec<Vec<Vec3>>>> = vec![None; n];
    for a in m.get("animated").as_array().into_iter().flatten() {
        let i = a["mesh"].as_u64().filter(|&i| (i as usize) < n).ok_or_else(|| perr("animated mesh index"))? as usize;
        let (v, shape) = m.f32_slice(&a["points"])?;
        if shape.len() != 3 || shape[0] != nf || shape[2] != 3 {
            return Err(perr(format!("animated points of shape {shape:?}")));
        }
        let per = shape[1] * 3;
        animated[i] = Some(v.chunks_exact(per.max(1)).map(to_vec3).collect());
    }
    let flag_list = |key: &str| m.get(key).as_array().map(|a| a.iter().map(|v| v.as_bool().unwrap_or(false)).collect::<Vec<bool>>());
    let once = flag_list("placed_once").unwrap_or_else(|| vec![false; n]);
    let streamed: Vec<usize> = m.get("streamed").as_array().into_iter().flatten().map(|v| v.as_u64().map(|i| i as usize).filter(|&i| i < n)).collect::<Option<_>>().ok_or_else(|| perr("streamed mesh index"))?;
    if once.len() != n {
        return Err(perr("mesh batch arrays disagree in length"));
    }
    // The per-frame points are moved into their tracks, not copied (a
    // skinned character's are hundreds of MB).
    let animated: Vec<std::sync::Mutex<Option<Vec<Vec<Vec3>>>>> = animated.into_iter().map(std::sync::Mutex::new).collect();
    let meshes = (0..n)
        .into_par_iter()
        .map(|i| {
            let track = match animated[i].lock().unwrap().take() {
                Some(frames) => Track::per_frame(frames),
                None => Track::Static(to_vec3(pts[i])),
            };
            // No counts: every face a triangle (PROTOCOL.md).
            let mesh = if fcs[i].is_empty() && !ixs[i].is_empty() {
                if ixs[i].len() % 3 != 0 || !hs[i].is_empty() {
                    return Err(perr(format!("mesh {} has no face counts, {} indices and {} holes", paths[i], ixs[i].len(), hs[i].len())));
                }
                Mesh::from_triangle_indices(paths[i].clone(), track, ixs[i], left[i])
            } else {
                Mesh::from_polygons(paths[i].clone(), track, fcs[i], ixs[i], hs[i], left[i])
            };
            mesh.map_err(|source| BridgeError::Topology { stage: stage.into(), prim: paths[i].clone(), source })
        })
        .collect::<Result<Vec<Mesh>, BridgeError>>()?;
    Ok((meshes, once, streamed))
}

fn decode_shapes(m: &Message, stage: &str) -> Result<Vec<Mesh>, BridgeError> {
    let list = m.get("shapes").as_array().ok_or_else(|| perr("shapes without a list"))?;
    list.iter()
        .map(|s| {
            let prim = s["path"].as_str().unwrap_or("").to_string();
            // A missing parameter means the schema's fallback was unreadable;
            // use USD's documented fallbacks.
            let mut s = s.clone();
            let defaults = match s["type"].as_str() {
                Some("Cube") => json!({"size": 2.0}),
                Some("Sphere") => json!({"radius": 1.0}),
                Some("Cone") => json!({"radius": 1.0, "height": 2.0}),
                Some("Cylinder") => json!({"radius_bottom": 1.0, "radius_top": 1.0, "height": 2.0}),
                Some("Capsule") => json!({"radius_bottom": 0.5, "radius_top": 0.5, "height": 1.0}),
                Some("Plane") => json!({"width": 2.0, "length": 2.0}),
                _ => json!({}),
            };
            for (k, v) in defaults.as_object().unwrap() {
                if s[k].is_null() {
                    s[k] = v.clone();
                }
            }
            let shape: Shape = serde_json::from_value(s).map_err(|e| perr(format!("shape {prim}: {e}")))?;
            shapes::tessellate(prim.clone(), &shape).map_err(|source| BridgeError::Shape { stage: stage.into(), prim, source })
        })
        .collect()
}

fn decode_placements(m: &Message, nf: usize, mesh_count: usize) -> Result<Vec<Placement>, BridgeError> {
    let labels: Vec<String> = m.get("labels").as_array().ok_or_else(|| perr("placements without labels"))?.iter().map(|v| v.as_str().unwrap_or("").to_string()).collect();
    let n = labels.len();
    let (mesh, _) = m.u32s(m.get("mesh"))?;
    let statics = matrices(m, m.get("static_to_world"), n)?;
    if mesh.len() != n || mesh.iter().any(|&i| i as usize >= mesh_count) {
        return Err(perr("placement mesh ids out of range"));
    }
    let mut out: Vec<Placement> = (0..n)
        .map(|j| Placement { label: labels[j].clone(), mesh: mesh[j], local_to_world: Track::Static(statics[j]), visibility: None })
        .collect();
    // A transform the placements of an animated asset share comes as one
    // blob that each of them names: decoded once, held once (a `Track`
    // shares its frames). Blob index -> (its reference, the track).
    let mut decoded: std::collections::HashMap<u64, (&Json, Track<DAffine3>)> = std::collections::HashMap::new();
    for a in m.get("animated").as_array().into_iter().flatten() {
        let j = a["placement"].as_u64().filter(|&j| (j as usize) < n).ok_or_else(|| perr("animated placement index"))? as usize;
        let to_world = &a["to_world"];
        let blob = to_world["blob"].as_u64();
        out[j].local_to_world = match blob.and_then(|b| decoded.get(&b)).filter(|(r, _)| *r == to_world) {
            Some((_, track)) => track.clone(),
            None => {
                let track = Track::per_frame(matrices(m, to_world, nf)?);
                if let Some(b) = blob {
                    decoded.insert(b, (to_world, track.clone()));
                }
                track
            }
        };
    }
    for a in m.get("visibility").as_array().into_iter().flatten() {
        let j = a["placement"].as_u64().filter(|&j| (j as usize) < n).ok_or_else(|| perr("visibility placement index"))? as usize;
        let (v, shape) = m.u8s(&a["visible"])?;
        if shape != [nf] {
            return Err(perr("visibility of the wrong length"));
        }
        out[j].visibility = Some(v.iter().map(|&b| b != 0).collect());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f64_blob(values: &[f64]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    /// Two placements naming one animated blob (the meshes of a moving
    /// asset) hold one track; a third with its own blob holds its own.
    #[test]
    fn placements_that_name_one_transform_blob_share_its_track() {
        let identity: Vec<f64> = DMat4::IDENTITY.to_cols_array().to_vec();
        let moved = |x: f64| DMat4::from_translation(glam::DVec3::new(x, 0.0, 0.0)).to_cols_array().to_vec();
        let statics: Vec<f64> = [identity.clone(), identity.clone(), identity.clone()].concat();
        let frames = |a: f64, b: f64| [moved(a), moved(b)].concat();
        let m = Message {
            header: json!({"type": "placements", "labels": ["/a", "/b", "/c"],
                "mesh": {"blob": 0, "dtype": "u32", "shape": [3]},
                "static_to_world": {"blob": 1, "dtype": "f64", "shape": [3, 16]},
                "animated": [
                    {"placement": 0, "to_world": {"blob": 2, "dtype": "f64", "shape": [2, 16]}},
                    {"placement": 2, "to_world": {"blob": 2, "dtype": "f64", "shape": [2, 16]}},
                    {"placement": 1, "to_world": {"blob": 3, "dtype": "f64", "shape": [2, 16]}}],
                "visibility": []}),
            blobs: vec![
                [0u32, 0, 0].iter().flat_map(|v| v.to_le_bytes()).collect(),
                f64_blob(&statics),
                f64_blob(&frames(1.0, 2.0)),
                f64_blob(&frames(5.0, 6.0)),
            ],
        };
        let placements = decode_placements(&m, 2, 1).unwrap();
        let frames_of = |p: &Placement| match &p.local_to_world {
            Track::PerFrame(f) => f.clone(),
            Track::Static(_) => panic!("{} is animated", p.label),
        };
        let (a, b, c) = (frames_of(&placements[0]), frames_of(&placements[1]), frames_of(&placements[2]));
        assert!(std::sync::Arc::ptr_eq(&a, &c), "one blob, one track");
        assert!(!std::sync::Arc::ptr_eq(&a, &b));
        assert_eq!((a[1].translation.x, b[0].translation.x), (2.0, 5.0));
    }
}
