//! The annotate pipeline: a loaded [`Shot`] → detection → mask series → the
//! override layer (floating windows, guides, eye cameras), the detection
//! report and the review stage.
//!
//! `usdstereo annotate` and `usdstereo finalize` (the farm's pass 2) both end
//! here, and so does review's "after" layer: the layer's bytes depend only on
//! the scene, the rigs, the mask series and [`AnnotateOptions`], which is
//! what makes a farm run byte-identical to a single run.

pub mod layer;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::detect::{FrameResult, SideResult};
use crate::frustum::Side;
use crate::layer::Layer;
use crate::rig::StereoRig;
use crate::scene::{fmt_frame, Scene};
use crate::shot::{shot_metadata, Shot, ShotOptions};
use crate::window::{MaskMode, MaskSeries, MaskTolerances, SmoothParams};

/// The options that change the layer but not the detection (so they are
/// `finalize`'s options on a farm, not pass 1's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnnotateOptions {
    pub mask_mode: MaskMode,
    /// Smooth mode: the most a mask's parallax changes per frame while it
    /// eases back, as a fraction of the screen width.
    pub ease_rate: f64,
    /// Write the `StereoGuides` prims.
    pub guides: bool,
}

impl Default for AnnotateOptions {
    fn default() -> Self {
        AnnotateOptions { mask_mode: MaskMode::Exact, ease_rate: SmoothParams::default().ease_rate, guides: true }
    }
}

/// A shot's detection and where its masks go.
#[derive(Clone, Debug)]
pub struct Annotation {
    pub results: Vec<FrameResult>,
    pub masks: MaskSeries,
}

impl Annotation {
    /// Detects on every frame of `shot` and places the masks.
    pub fn of(shot: &Shot, options: &AnnotateOptions, on_frame: &(dyn Fn() + Sync)) -> Annotation {
        let results = shot.detect(on_frame);
        Annotation::from_results(results, &shot.rigs, options)
    }

    /// Places the masks for a detection made elsewhere (a farm's partials).
    pub fn from_results(results: Vec<FrameResult>, rigs: &[StereoRig], options: &AnnotateOptions) -> Annotation {
        let masks = MaskSeries::place(&results, rigs, options.mask_mode, options.ease_rate);
        Annotation { results, masks }
    }

    /// How many frames violate on `side`.
    pub fn violating_frames(&self, side: Side) -> usize {
        self.results.iter().filter(|r| r.side(side).d_min.is_some()).count()
    }
}

/// The run's parameters as the layer records them in `customLayerData`
/// (`usdstereo` key). The same for `annotate` and `finalize`, whose layers
/// must be identical.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct LayerParameters {
    pub version: &'static str,
    pub command: &'static str,
    /// The stage path as it was given on the command line.
    pub stage: String,
    pub camera: String,
    pub frames: [Option<f64>; 2],
    pub mask_mode: &'static str,
    pub ease_rate: f64,
    pub mask_depth_gap: f64,
    pub screen_width: Option<f64>,
    pub max_parallax: Option<f64>,
    pub guides: bool,
    /// What did not compose, and how the run resolved the shot (`None` when
    /// the shot composed cleanly and no option was given).
    pub composition: Option<serde_json::Value>,
    pub variants: Option<Vec<String>>,
    pub asset_paths: Option<Vec<String>>,
}

impl LayerParameters {
    pub fn new(options: &ShotOptions, scene: &Scene, annotate: &AnnotateOptions) -> LayerParameters {
        LayerParameters {
            version: env!("CARGO_PKG_VERSION"),
            command: "annotate",
            stage: options.stage.to_string_lossy().into_owned(),
            camera: scene.rig.anchor_path().to_string(),
            frames: [scene.frames.first().copied(), scene.frames.last().copied()],
            mask_mode: annotate.mask_mode.name(),
            ease_rate: annotate.ease_rate,
            mask_depth_gap: MaskTolerances::default().depth_gap_fraction,
            screen_width: options.screen.screen_width,
            max_parallax: options.screen.max_positive_parallax,
            guides: annotate.guides,
            composition: scene.stage.composition.layer_record(),
            variants: options.resolve.variant_record(),
            asset_paths: options.resolve.asset_path_record(),
        }
    }
}

/// The annotate layer of `scene` with `annotation`'s masks.
pub fn build_layer(options: &ShotOptions, scene: &Scene, rigs: &[StereoRig], annotation: &Annotation, annotate: &AnnotateOptions) -> Layer {
    let parameters = serde_json::to_value(LayerParameters::new(options, scene, annotate)).expect("layer parameters serialise");
    let mut built = layer::build(&layer::AnnotateInput {
        scene,
        rigs,
        left_depths: &annotation.masks.left,
        right_depths: &annotation.masks.right,
        guides: annotate.guides,
        parameters,
    });
    // `--variant` selections as overs, so the layer over the shot shows what
    // was checked.
    built.prims.extend(options.resolve.selection_prims());
    built
}

/// One side of one frame in the detection report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SideReport {
    pub d_min: Option<f64>,
    pub mask_depth: Option<f64>,
    /// The violating prims by path, sorted, each once.
    pub prims: Vec<String>,
}

/// One frame in the detection report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameReport {
    pub frame: f64,
    /// `None` where z_MPP is infinite.
    pub z_mpp: Option<f64>,
    /// `None` for a parallel rig.
    pub convergence: Option<f64>,
    pub interaxial: f64,
    pub left: SideReport,
    pub right: SideReport,
}

/// The detection of a run (`annotate --report`, review's `detection.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DetectionReport {
    pub stage: String,
    pub camera: String,
    /// Every composition error of the shot, sorted (`crate::composition`).
    pub composition: serde_json::Value,
    pub frames: Vec<FrameReport>,
}

/// The violating prims of one side, by path, sorted, each once.
pub fn violating_prims(scene: &Scene, side: &SideResult) -> Vec<String> {
    let mut prims: Vec<String> = side.violations.iter().map(|v| scene.placements[v.placement as usize].label.clone()).collect();
    prims.sort_unstable();
    prims.dedup();
    prims
}

impl DetectionReport {
    pub fn new(scene: &Scene, rigs: &[StereoRig], annotation: &Annotation) -> DetectionReport {
        let side = |r: &SideResult, mask: Option<f64>| SideReport { d_min: r.d_min, mask_depth: mask, prims: violating_prims(scene, r) };
        let frames = annotation
            .results
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let rig = &rigs[i];
                let zmpp = rig.max_parallax_distance();
                FrameReport {
                    frame: r.time,
                    z_mpp: zmpp.is_finite().then_some(zmpp),
                    convergence: rig.convergence.is_finite().then_some(rig.convergence),
                    interaxial: rig.interaxial,
                    left: side(&r.left, annotation.masks.left[i]),
                    right: side(&r.right, annotation.masks.right[i]),
                }
            })
            .collect();
        DetectionReport {
            stage: scene.stage.path.to_string_lossy().into_owned(),
            camera: scene.rig.anchor_path().to_string(),
            composition: scene.stage.composition.report(),
            frames,
        }
    }
}

/// A review stage: nothing but subLayers (strongest first), paths relative
/// to it, and the shot's metadata (its default prim included).
pub fn review_stage(scene: &Scene, review: &Path, layers: &[&Path]) -> Layer {
    let base = review.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let subs = layers.iter().map(|l| relative_to(l, &base)).collect();
    let mut metadata = shot_metadata(scene, "Review stage written by usdstereo annotate --review.", serde_json::json!({}));
    metadata.sub_layers = subs;
    Layer { metadata, prims: vec![] }
}

/// `path` as seen from folder `base` (absolute when they share nothing).
pub fn relative_to(path: &Path, base: &Path) -> String {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (p, b) = (abs(path), abs(base));
    let pc: Vec<_> = p.components().collect();
    let bc: Vec<_> = b.components().collect();
    let common = pc.iter().zip(&bc).take_while(|(a, b)| a == b).count();
    if common <= 1 {
        return p.to_string_lossy().into_owned();
    }
    let mut out = PathBuf::new();
    for _ in common..bc.len() {
        out.push("..");
    }
    for c in &pc[common..] {
        out.push(c);
    }
    let s = out.to_string_lossy().into_owned();
    if s.starts_with("..") { s } else { format!("./{s}") }
}

/// The lines `annotate` and `finalize` print when they are done.
pub fn summary(output: &Path, scene: &Scene, annotation: &Annotation) -> String {
    let frames = &scene.frames;
    let span = |d: &[Option<f64>]| {
        let v: Vec<f64> = d.iter().flatten().copied().collect();
        if v.is_empty() {
            "no masks".to_string()
        } else {
            let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            format!("mask on {} frames at depth {lo:.4}..{hi:.4}", v.len())
        }
    };
    let composition = scene.stage.composition.summary().map(|line| format!("  {line}\n")).unwrap_or_default();
    format!(
        "usdstereo: wrote {} ({} frames {}..{}, camera {})\n  left:  {} violating frames, {}\n  right: {} violating frames, {}\n{composition}",
        output.display(),
        frames.len(),
        fmt_frame(frames.first().copied().unwrap_or(0.0)),
        fmt_frame(frames.last().copied().unwrap_or(0.0)),
        scene.rig.anchor_path(),
        annotation.violating_frames(Side::Left),
        span(&annotation.masks.left),
        annotation.violating_frames(Side::Right),
        span(&annotation.masks.right),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_sublayer_paths() {
        assert_eq!(relative_to(Path::new("/a/b/shot.usda"), Path::new("/a/b")), "./shot.usda");
        assert_eq!(relative_to(Path::new("/a/b/shot.usda"), Path::new("/a/c")), "../b/shot.usda");
        assert_eq!(relative_to(Path::new("/a/shot.usda"), Path::new("/b")), "/a/shot.usda");
    }
}
