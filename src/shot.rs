//! A loaded shot: what every command starts from.
//!
//! [`Shot::load`] starts the pxr bridge, reads the composed stage (the shot,
//! plus any layers composed over it), and builds the per-frame stereo rigs.
//! Every pipeline step takes a `Shot`: detection ([`Shot::detect`]), the
//! annotate layer ([`crate::annotate`]), the farm partial ([`crate::farm`]),
//! the review pictures ([`crate::review`]), the referee ([`crate::check`])
//! and the city ([`crate::city`]). The command line only turns its arguments
//! into [`ShotOptions`] and prints what comes back.
//!
//! A shot is read **once** per run: a command that needs more than the
//! detection (review renders, the 2D export) asks the same loaded shot.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::Value as Json;

use glam::Vec3;
use rayon::prelude::*;

use crate::bridge::{Arrivals, Bridge, BridgeError, Environment, ReadStats, SceneOptions, SceneRequest};
use crate::bvh::TriangleBvh;
use crate::clip::{Aabb, Tolerances};
use crate::composition::StageOptions;
use crate::layer::LayerMetadata;
use crate::detect::{self, Culling, FrameResult, Violation};
use crate::rig::{self, RigError, ScreenOverrides, StereoRig};
use crate::scene::{Mesh, Placement, Scene};

/// What to read, and the screen overrides that change the rig.
#[derive(Clone, Debug)]
pub struct ShotOptions {
    /// The shot's root layer (.usda, .usdc, .usd).
    pub stage: PathBuf,
    /// The stereo camera (or the parent of a camera pair); `None`: the only one.
    pub camera: Option<String>,
    /// Inclusive frame range; `None`: the stage's start..end time codes.
    pub frames: Option<(f64, f64)>,
    /// `--screen-width`, `--max-parallax`.
    pub screen: ScreenOverrides,
    /// Layers composed over the shot, strongest first (a city layer, an
    /// earlier annotate layer). Detection counts their geometry.
    pub layers: Vec<PathBuf>,
    /// Also read the floating-window meshes of an annotate layer composed
    /// over the shot (review draws them). They never count for detection:
    /// they are kept apart in [`Shot::generated`].
    pub include_generated: bool,
    /// How the stage resolves and composes: search paths, variant
    /// selections, strict mode (`crate::composition`).
    pub resolve: StageOptions,
    /// The longest the bridge may take for any one answer
    /// ([`crate::bridge::process::DEFAULT_REPLY_TIMEOUT`] by default).
    pub bridge_timeout: std::time::Duration,
}

impl Default for ShotOptions {
    fn default() -> Self {
        ShotOptions {
            stage: PathBuf::new(),
            camera: None,
            frames: None,
            screen: ScreenOverrides::default(),
            layers: vec![],
            include_generated: false,
            resolve: StageOptions::default(),
            bridge_timeout: crate::bridge::process::DEFAULT_REPLY_TIMEOUT,
        }
    }
}

/// How much of the stage to read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Read {
    /// The rig and every gprim that counts for detection.
    Geometry,
    /// The rig and stage info only: for commands that generate (city) or
    /// merge (finalize) rather than detect.
    RigOnly,
    /// What [`Read::Geometry`] reads, for commands that need only the
    /// detection (annotate without `--verify`, the farm's pass 1): a mesh
    /// drawn by one placement and holding at least [`STREAM_MIN_BYTES`]
    /// (a skinned character, a frame of an FX cache) is detected as it
    /// arrives and its geometry dropped, so the run never holds all of
    /// them; smaller meshes drawn once are detected together as they
    /// arrive, [`SMALL_BATCH_TRIANGLES`] at a time, and dropped too (a set
    /// of 10^5 small props). [`Shot::detect`] gives the same results
    /// either way.
    Detection,
}

/// The smallest mesh (points of every frame and triangles, in bytes) that
/// [`Read::Detection`] detects on arrival instead of keeping: below it,
/// keeping costs less than the per-mesh work.
pub const STREAM_MIN_BYTES: usize = 1 << 20;

/// The triangles of smaller meshes drawn once that [`Read::Detection`]
/// gathers before it detects them together ([`DetectedInBatches`]): enough
/// that a batch's detection costs little beside its meshes' reading, few
/// enough that the batch waiting is a few MB (a mesh of 12 triangles held
/// costs about 1 KB with its placement; detected, it leaves the scene, or
/// its records stay without their geometry when it was not among the
/// scene's last).
pub const SMALL_BATCH_TRIANGLES: usize = 1 << 16;

/// `USDSTEREO_DETECT_ON_ARRIVAL=0` keeps every mesh [`Read::Detection`]
/// reads and detects them all with the scene, as [`Read::Geometry`] would
/// (to compare, or to measure what holding them costs); the layer is the
/// same bytes either way.
pub const DETECT_ON_ARRIVAL_VARIABLE: &str = "USDSTEREO_DETECT_ON_ARRIVAL";

/// Why a shot could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ShotError {
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    #[error("{stage}: {source}")]
    Rig { stage: String, source: RigError },
}

/// A shot read and its rigs built.
pub struct Shot {
    pub options: ShotOptions,
    pub bridge: Bridge,
    pub scene: Scene,
    /// The rig on every frame of `scene.frames` (never empty).
    pub rigs: Vec<StereoRig>,
    /// The tool's own floating-window meshes read with the shot
    /// ([`ShotOptions::include_generated`]): placements of `scene.meshes`
    /// kept out of `scene.placements`, so detection never sees them.
    pub generated: Vec<Placement>,
    /// One review colour per mesh of `scene` (linear RGB).
    pub colors: Vec<[f32; 3]>,
    /// The bridge's own statistics of the read (for `--verbose`).
    pub read_stats: ReadStats,
    /// Wall time of starting the bridge, reading and building the rigs.
    pub read_seconds: f64,
    /// [`Read::Detection`]: the placements detected as they arrived (their
    /// meshes' geometry dropped), in placement order.
    pub detected: Vec<DetectedOnArrival>,
    /// [`Read::Detection`]: the small meshes drawn once detected together
    /// as they arrived (their geometry dropped).
    pub batched: DetectedInBatches,
}

/// Meshes below [`STREAM_MIN_BYTES`] drawn by one placement each, detected
/// together as they arrived ([`SMALL_BATCH_TRIANGLES`] at a time, in a
/// scene of their own, by [`detect::detect_batch`]: a placement's
/// violations do not depend on what else the scene holds) and their
/// geometry dropped; a batch that was the scene's last left it, but for
/// its violating placements, which came back drawing one empty mesh
/// (`DetectOnArrival::detect_small`).
#[derive(Clone, Debug, Default)]
pub struct DetectedInBatches {
    /// Per frame, `[left, right]`: the violations found (placement indices
    /// of the shot's scene), in placement order.
    pub violations: Vec<[Vec<Violation>; 2]>,
    /// The placements so detected.
    pub placements: usize,
    /// Their meshes' triangles (the scene no longer holds them).
    pub triangles: usize,
    /// The batches they were detected in.
    pub batches: usize,
    /// Meshes and placements of theirs that left the scene (net of the
    /// empty mesh and the violating placements that came back).
    pub removed_meshes: usize,
    pub removed_placements: usize,
}

/// A placement [`Read::Detection`] detected as it arrived.
#[derive(Clone, Debug)]
pub struct DetectedOnArrival {
    /// Index into [`Scene::placements`].
    pub placement: u32,
    /// The triangles its mesh had (the scene no longer holds them).
    pub triangles: usize,
    /// Per frame, `[left, right]`: its smallest depth inside RF−.
    pub d_min: Vec<[Option<f64>; 2]>,
    /// The blocks of frames its moving mesh was detected in as they came
    /// (0: detected whole, once complete).
    pub blocks: usize,
}

/// [`Read::Detection`]'s [`Arrivals`]: detects a big mesh drawn once as it
/// arrives and drops its geometry; a moving one (a skinned character whose
/// placement comes before its frames) a block of frames at a time, so none
/// of its frames is kept.
struct DetectOnArrival<'a> {
    options: &'a ShotOptions,
    /// Built from the rig samples, which arrive before any geometry, on the
    /// first mesh detected; `Some(None)`: the rig fails (reported after the
    /// read, which then detects nothing on arrival).
    rigs: Option<Option<Vec<StereoRig>>>,
    detected: &'a mut Vec<DetectedOnArrival>,
    /// Per placement whose frames are arriving: its mesh's tree (built on
    /// the first frame) and what is detected so far.
    streaming: std::collections::HashMap<usize, (Option<std::sync::Arc<TriangleBvh>>, DetectedOnArrival)>,
    /// The small meshes' placements waiting to be detected together, and
    /// their triangles.
    small: Vec<usize>,
    small_triangles: usize,
    /// When `small_triangles` reach this, they are detected
    /// ([`SMALL_BATCH_TRIANGLES`]).
    batch_triangles: usize,
    batched: &'a mut DetectedInBatches,
    /// Each frame's rivalry volumes, made for the first batch.
    volumes: Vec<detect::FrameVolumes>,
    /// Turned off ([`DETECT_ON_ARRIVAL_VARIABLE`]).
    off: bool,
}

impl DetectOnArrival<'_> {
    /// Whether placement `j`'s mesh is detected on arrival by itself: big
    /// enough that keeping it costs more than the per-mesh work, and a rig
    /// to detect with.
    fn detects(&mut self, scene: &Scene, j: usize, moving: bool) -> bool {
        Self::is_big(scene, j, moving) && self.detects_any(scene)
    }

    /// Whether placement `j`'s mesh holds at least [`STREAM_MIN_BYTES`].
    fn is_big(scene: &Scene, j: usize, moving: bool) -> bool {
        let mesh = &scene.meshes[scene.placements[j].mesh as usize];
        let frames = if moving { scene.frames.len() } else { 1 };
        frames * mesh.points.at(0).len() * 12 + mesh.triangles.len() * 12 >= STREAM_MIN_BYTES
    }

    /// Whether anything is detected on arrival: not turned off
    /// ([`DETECT_ON_ARRIVAL_VARIABLE`]), a rig to detect with, and the
    /// floating windows not read too (placement indices shift when they are
    /// set apart).
    fn detects_any(&mut self, scene: &Scene) -> bool {
        if self.off || self.options.include_generated {
            return false;
        }
        let screen = &self.options.screen;
        self.rigs.get_or_insert_with(|| rig::build_rigs(&scene.rig, &scene.frames, screen).ok()).is_some()
    }

    /// Detects the waiting small meshes in a scene of their own, their
    /// geometry moved there. When they and their placements are the
    /// scene's last (a set of props, nothing else between them), they
    /// leave the scene: the placements that violate on some frame come
    /// back, drawing one empty mesh, so their labels stay; the others are
    /// gone, and so is the memory they held (about 300 bytes a prop).
    /// Otherwise their placements stay, drawing their meshes left empty.
    /// Returns the index of the first mesh removed.
    fn detect_small(&mut self, scene: &mut Scene) -> Option<usize> {
        let placements = std::mem::take(&mut self.small);
        self.small_triangles = 0;
        let first_placement = *placements.first()?;
        let first_mesh = placements.iter().map(|&j| scene.placements[j].mesh as usize).min().expect("one at least");
        // Each draws a mesh of its own, so with as many placements and
        // meshes from the first on, those are all theirs.
        let last = scene.placements.len() - first_placement == placements.len() && scene.meshes.len() - first_mesh == placements.len();
        let mut batch = Scene {
            stage: scene.stage.clone(),
            frames: scene.frames.clone(),
            rig: scene.rig.clone(),
            meshes: Vec::with_capacity(placements.len()),
            placements: Vec::with_capacity(placements.len()),
        };
        if last {
            batch.meshes = scene.meshes.drain(first_mesh..).collect();
            batch.placements = scene.placements.drain(first_placement..).collect();
            for p in &mut batch.placements {
                p.mesh -= first_mesh as u32;
            }
        } else {
            for &j in &placements {
                let p = &scene.placements[j];
                batch.placements.push(Placement { label: String::new(), mesh: batch.meshes.len() as u32, local_to_world: p.local_to_world.clone(), visibility: p.visibility.clone() });
                batch.meshes.push(scene.meshes[p.mesh as usize].take_geometry());
            }
        }
        self.batched.triangles += batch.meshes.iter().map(|m| m.triangles.len()).sum::<usize>();
        if self.volumes.is_empty() {
            self.volumes = self.rigs().par_iter().map(detect::FrameVolumes::of).collect();
        }
        let results = detect::detect_batch(&batch, &self.volumes, &Tolerances::default());
        // Each batch placement's index in the shot's scene.
        let mut index: Vec<u32> = placements.iter().map(|&j| j as u32).collect();
        if last {
            let mut violating = vec![false; placements.len()];
            for v in results.iter().flatten().flatten() {
                violating[v.placement as usize] = true;
            }
            self.batched.removed_meshes += placements.len();
            self.batched.removed_placements += placements.len();
            if violating.contains(&true) {
                let empty = scene.meshes.len() as u32;
                scene.meshes.push(Mesh::empty());
                self.batched.removed_meshes -= 1;
                for (b, p) in batch.placements.drain(..).enumerate().filter(|(b, _)| violating[*b]) {
                    index[b] = scene.placements.len() as u32;
                    scene.placements.push(Placement { mesh: empty, ..p });
                    self.batched.removed_placements -= 1;
                }
            }
        }
        let found = &mut self.batched.violations;
        found.resize_with(results.len(), Default::default);
        for (frame, sides) in results.into_iter().enumerate() {
            for (side, violations) in sides.into_iter().enumerate() {
                found[frame][side].extend(violations.into_iter().map(|v| Violation { placement: index[v.placement as usize], d_min: v.d_min }));
            }
        }
        self.batched.placements += placements.len();
        self.batched.batches += 1;
        last.then_some(first_mesh)
    }

    fn rigs(&self) -> &[StereoRig] {
        self.rigs.as_ref().and_then(Option::as_deref).expect("rigs are built by `detects`")
    }
}

impl Arrivals for DetectOnArrival<'_> {
    fn placed_once(&mut self, scene: &mut Scene, j: usize) {
        let moving = !scene.meshes[scene.placements[j].mesh as usize].points.is_static();
        if !self.detects_any(scene) {
            return;
        }
        if !Self::is_big(scene, j, moving) {
            // Detected when the message's placements are all in
            // (`settle`), so that the batch is more often the scene's last.
            self.small.push(j);
            self.small_triangles += scene.meshes[scene.placements[j].mesh as usize].triangles.len();
            return;
        }
        let d_min = detect::detect_placement(scene, j, self.rigs(), &Tolerances::default());
        let mesh = &mut scene.meshes[scene.placements[j].mesh as usize];
        self.detected.push(DetectedOnArrival { placement: j as u32, triangles: mesh.triangles.len(), d_min, blocks: 0 });
        mesh.drop_geometry();
    }

    fn wants_frames(&mut self, scene: &Scene, j: usize) -> bool {
        if !self.detects(scene, j, true) {
            return false;
        }
        let triangles = scene.meshes[scene.placements[j].mesh as usize].triangles.len();
        let found = DetectedOnArrival { placement: j as u32, triangles, d_min: vec![[None, None]; scene.frames.len()], blocks: 0 };
        self.streaming.insert(j, (detect::tree_for_placement(scene, j), found));
        true
    }

    fn frames(&mut self, scene: &mut Scene, j: usize, first: usize, frames: Vec<Vec<Vec3>>, bounds: Vec<Aabb>) {
        let mesh = scene.placements[j].mesh as usize;
        let count = frames.len();
        let nf = scene.frames.len();
        scene.meshes[mesh].hold_frames(nf, first, frames, bounds);
        let (tree, _) = &self.streaming[&j];
        let d_min = detect::detect_placement_frames(scene, j, first..first + count, tree.clone(), self.rigs(), &Tolerances::default());
        let (_, found) = self.streaming.get_mut(&j).expect("wants_frames said yes");
        found.d_min[first..first + count].copy_from_slice(&d_min);
        found.blocks += 1;
        if first + count == nf {
            let (_, found) = self.streaming.remove(&j).expect("wants_frames said yes");
            self.detected.push(found);
            scene.meshes[mesh].drop_geometry();
        }
    }

    fn settle(&mut self, scene: &mut Scene) -> Option<usize> {
        if self.small_triangles < self.batch_triangles {
            return None;
        }
        self.detect_small(scene)
    }
}

impl ShotOptions {
    /// The bridge request for this shot (the one place it is built).
    pub fn request(&self) -> SceneRequest {
        SceneRequest { stage: self.stage.clone(), camera: self.camera.clone(), frames: self.frames }
    }

    /// The extra layers as absolute paths (the bridge composes them through
    /// an anonymous root layer, so relative paths would not resolve).
    fn absolute_layers(&self) -> Vec<PathBuf> {
        self.layers.iter().map(|l| std::path::absolute(l).unwrap_or_else(|_| l.clone())).collect()
    }
}

impl Shot {
    /// Starts the bridge and reads the shot.
    pub fn load(options: ShotOptions, read: Read) -> Result<Shot, ShotError> {
        let env = Environment::locate()?;
        Self::load_in(&env, options, read)
    }

    /// [`Shot::load`] with a located environment.
    pub fn load_in(env: &Environment, options: ShotOptions, read: Read) -> Result<Shot, ShotError> {
        let t0 = Instant::now();
        crate::bridge::keep_freed_memory();
        let mut bridge = Bridge::start_with_timeout(env, options.bridge_timeout)?;
        bridge.set_stage_options(&options.resolve)?;
        let request = options.request();
        let scene_options =
            SceneOptions { layers: options.absolute_layers(), include_generated: options.include_generated, without_colors: read == Read::Detection };
        let mut detected = Vec::new();
        let mut batched = DetectedInBatches::default();
        let (mut scene, colors, read_stats) = match read {
            Read::Geometry => {
                let (scene, extras, stats) = bridge.read_scene_with(&request, &scene_options)?;
                (scene, extras.mesh_colors, stats)
            }
            Read::Detection => {
                // The last small meshes, fewer than a batch, stay in the
                // scene and are detected with it.
                let mut arrivals = DetectOnArrival {
                    options: &options,
                    rigs: None,
                    detected: &mut detected,
                    streaming: Default::default(),
                    small: vec![],
                    small_triangles: 0,
                    batch_triangles: SMALL_BATCH_TRIANGLES,
                    batched: &mut batched,
                    volumes: vec![],
                    off: std::env::var_os(DETECT_ON_ARRIVAL_VARIABLE).is_some_and(|v| v == "0"),
                };
                let (scene, extras, stats) = bridge.read_scene_streamed(&request, &scene_options, &mut arrivals)?;
                (scene, extras.mesh_colors, stats)
            }
            Read::RigOnly => (bridge.read_rig_only(&request)?, vec![], ReadStats::default()),
        };
        // An empty frame list is the rig's error (`RigError::NoFrames`).
        let stage = options.stage.display().to_string();
        let rigs = rig::build_rigs(&scene.rig, &scene.frames, &options.screen).map_err(|source| ShotError::Rig { stage, source })?;
        let prefix = floating_window_prefix(scene.rig.anchor_path());
        // Set apart only when read (a partition copies every placement: on a
        // set of 10^5 props, the run's peak).
        let generated = if scene.placements.iter().any(|p| p.label.starts_with(&prefix)) {
            let (generated, counted): (Vec<Placement>, Vec<Placement>) = std::mem::take(&mut scene.placements).into_iter().partition(|p| p.label.starts_with(&prefix));
            scene.placements = counted;
            generated
        } else {
            vec![]
        };
        Ok(Shot { options, bridge, scene, rigs, generated, colors, read_stats, read_seconds: t0.elapsed().as_secs_f64(), detected, batched })
    }

    pub fn stage(&self) -> &Path {
        &self.options.stage
    }

    /// The rig anchor's path: the rig camera, or a camera pair's parent.
    pub fn camera(&self) -> &str {
        self.scene.rig.anchor_path()
    }

    /// Window violations on every frame (exact; see [`crate::detect`]).
    /// `on_frame` is called once per frame done, from any thread.
    pub fn detect(&self, on_frame: &(dyn Fn() + Sync)) -> Vec<FrameResult> {
        let mut results = detect::detect_with_progress(&self.scene, &self.rigs, Culling::On, &Tolerances::default(), on_frame);
        if !self.detected.is_empty() || !self.batched.violations.is_empty() {
            for (frame, result) in results.iter_mut().enumerate() {
                for (side, sided) in [&mut result.left, &mut result.right].into_iter().enumerate() {
                    let more = self.detected.iter().filter_map(|d| d.d_min[frame][side].map(|d_min| Violation { placement: d.placement, d_min }));
                    sided.violations.extend(more);
                    sided.violations.extend(self.batched.violations.get(frame).into_iter().flat_map(|f| f[side].iter().cloned()));
                    sided.violations.sort_by_key(|v| v.placement);
                    sided.d_min = sided.violations.iter().map(|v| v.d_min).reduce(f64::min);
                }
            }
        }
        results
    }

    /// Triangles drawn, counting every placement, including the meshes
    /// detected on arrival ([`Scene::placed_triangle_count`] no longer
    /// sees those).
    pub fn placed_triangle_count(&self) -> usize {
        self.scene.placed_triangle_count() + self.detected.iter().map(|d| d.triangles).sum::<usize>() + self.batched.triangles
    }

    /// Meshes and placements read, counting those that left the scene once
    /// detected ([`DetectedInBatches`]).
    pub fn read_counts(&self) -> (usize, usize) {
        (self.scene.meshes.len() + self.batched.removed_meshes, self.scene.placements.len() + self.batched.removed_placements)
    }

    /// The shot's file name without its extension (`shot` for `shot.usda`),
    /// for the names of files written next to it or into a folder.
    pub fn stem(&self) -> String {
        stage_stem(&self.options.stage)
    }
}

/// The shot's default prim: the one the shot names, else the rig's root
/// ancestor (the prim every layer of the tool has an opinion on).
pub fn shot_default_prim(scene: &Scene) -> String {
    scene.stage.default_prim.clone().unwrap_or_else(|| scene.rig.anchor_path().trim_start_matches('/').split('/').next().unwrap_or_default().to_string())
}

/// The layer metadata shared by every layer the tool writes for a shot,
/// `defaultPrim` the shot's, so the layer is valid opened on its own too.
pub fn shot_metadata(scene: &Scene, comment: &str, custom: Json) -> LayerMetadata {
    let frames = &scene.frames;
    LayerMetadata {
        up_axis: scene.stage.up_axis.token().into(),
        meters_per_unit: scene.stage.meters_per_unit,
        start_time_code: frames.first().copied().unwrap_or(scene.stage.start_time_code),
        end_time_code: frames.last().copied().unwrap_or(scene.stage.end_time_code),
        time_codes_per_second: scene.stage.time_codes_per_second,
        frames_per_second: scene.stage.frames_per_second,
        default_prim: Some(shot_default_prim(scene)),
        sub_layers: vec![],
        comment: comment.into(),
        custom_layer_data: custom,
    }
}

/// The path prefix of the floating-window meshes under the rig anchor.
pub fn floating_window_prefix(anchor: &str) -> String {
    format!("{anchor}/FloatingWindow/")
}

/// `shot` for `/a/shot.usda` (and `shot` when the path has no file name).
pub fn stage_stem(stage: &Path) -> String {
    stage.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "shot".into())
}

/// The default output path: `<stem>.<suffix>.usda` next to the stage.
pub fn default_output(stage: &Path, suffix: &str) -> PathBuf {
    stage.with_file_name(format!("{}.{suffix}.usda", stage_stem(stage)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::Arrivals;
    use crate::frustum::PinholeCamera;
    use crate::scene::Track;
    use glam::{DAffine3, DQuat, DVec3, Vec3};

    #[test]
    fn default_output_is_next_to_the_stage() {
        assert_eq!(default_output(Path::new("/shots/a/shot.usdc"), "stereo"), PathBuf::from("/shots/a/shot.stereo.usda"));
        assert_eq!(stage_stem(Path::new("/")), "shot");
    }

    /// Forty one-triangle props, each drawing a mesh of its own, spread
    /// from outside the left frame edge inwards and deeper (some violate),
    /// and the rig of one frame.
    fn props() -> (Scene, Vec<StereoRig>) {
        let tri = vec![Vec3::new(-0.5, -0.5, 0.0), Vec3::new(0.5, -0.5, 0.0), Vec3::new(0.0, 0.5, 0.0)];
        let at = |i: usize| DAffine3::from_scale_rotation_translation(DVec3::splat(0.3), DQuat::from_rotation_y(i as f64), DVec3::new(-4.0 + 0.2 * i as f64, 0.0, -1.0 - 0.25 * i as f64));
        let mesh = Mesh::from_triangles("/m".into(), Track::Static(tri), vec![[0, 1, 2]]).unwrap();
        let mut scene = crate::scene::test_scene(mesh, (0..40).map(at).collect());
        scene.meshes = (0..40).map(|i| Mesh { source: format!("/m{i}"), ..scene.meshes[0].clone() }).collect();
        for (i, p) in scene.placements.iter_mut().enumerate() {
            p.mesh = i as u32;
        }
        (scene, vec![crate::rig::test_rig(PinholeCamera::centred(18.0, 36.0, 24.0, 0.5, 1000.0), 0.2, 10.0)])
    }

    /// Hands every placement to a [`DetectOnArrival`] detecting in batches
    /// of 40 triangles, then settles it: what it returned, and the labels
    /// of the violations it found, per side.
    fn arrive(scene: &mut Scene, rigs: &[StereoRig]) -> (Option<usize>, DetectedInBatches) {
        let options = ShotOptions::default();
        let (mut detected, mut batched) = (vec![], DetectedInBatches::default());
        let mut arrivals = DetectOnArrival {
            options: &options,
            rigs: Some(Some(rigs.to_vec())),
            detected: &mut detected,
            streaming: Default::default(),
            small: vec![],
            small_triangles: 0,
            batch_triangles: 40,
            batched: &mut batched,
            volumes: vec![],
            off: false,
        };
        for j in 0..40 {
            arrivals.placed_once(scene, j);
        }
        let removed = arrivals.settle(scene);
        assert!(detected.is_empty(), "no prop is big enough to be detected alone");
        (removed, batched)
    }

    fn labels(scene: &Scene, violations: &[Violation]) -> Vec<String> {
        let mut l: Vec<String> = violations.iter().map(|v| scene.placements[v.placement as usize].label.clone()).collect();
        l.sort();
        l
    }

    #[test]
    fn props_last_in_the_scene_leave_it_once_detected_but_their_violations_keep_their_labels() {
        let (mut scene, rigs) = props();
        let whole = detect::detect(&scene, &rigs, detect::Culling::On, &Tolerances::default());
        let expected = [labels(&scene, &whole[0].left.violations), labels(&scene, &whole[0].right.violations)];
        assert!(!expected[0].is_empty() && expected[0].len() < 40, "some props violate, not all: {expected:?}");
        let (removed, batched) = arrive(&mut scene, &rigs);
        assert_eq!(removed, Some(0), "every mesh was the props'");
        let violating: std::collections::BTreeSet<&String> = expected.iter().flatten().collect();
        assert_eq!(scene.placements.len(), violating.len(), "only the violating placements came back");
        assert_eq!(scene.meshes.len(), 1, "drawing one empty mesh");
        assert!(scene.meshes[0].triangles.is_empty() && scene.placements.iter().all(|p| p.mesh == 0));
        assert_eq!([labels(&scene, &batched.violations[0][0]), labels(&scene, &batched.violations[0][1])], expected);
        assert_eq!((batched.placements, batched.triangles, batched.batches), (40, 40, 1));
        assert_eq!((batched.removed_placements, batched.removed_meshes), (40 - violating.len(), 39));
    }

    #[test]
    fn props_followed_by_another_placement_stay_in_the_scene_without_their_geometry() {
        let (mut scene, rigs) = props();
        // A placement not drawn once (a second copy of the first mesh) after
        // them: the props are no longer the scene's last.
        let copy = Placement { label: "/copy".into(), ..scene.placements[0].clone() };
        scene.placements.push(copy);
        let whole = detect::detect(&scene, &rigs, detect::Culling::On, &Tolerances::default());
        let (removed, batched) = arrive(&mut scene, &rigs);
        assert_eq!(removed, None);
        assert_eq!((scene.placements.len(), scene.meshes.len()), (41, 40), "nothing left the scene");
        assert!(scene.meshes.iter().all(|m| m.triangles.is_empty()), "the props' geometry is dropped");
        assert_eq!(scene.meshes[7].source, "/m7", "a mesh keeps its source");
        let props_only = |v: &[Violation]| v.iter().filter(|v| v.placement < 40).cloned().collect::<Vec<_>>();
        assert_eq!(batched.violations[0][0], props_only(&whole[0].left.violations));
        assert_eq!(batched.violations[0][1], props_only(&whole[0].right.violations));
        assert_eq!((batched.removed_placements, batched.removed_meshes), (0, 0));
    }
}
