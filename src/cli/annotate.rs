//! `usdstereo annotate`: floating windows and stereo guides as an override
//! layer, plus the optional review stage and detection report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use serde_json::json;

use super::progress::{self, Progress, Timings};
use super::{check_output, check_writable, load_shot, LayerArgs, mask_series, write_json, CliError, LoadedShot, ShotArgs, EXIT_OK, fmt_frame};
use crate::clip::Tolerances;
use crate::detect::{self, Culling, FrameResult};
use crate::frustum::Side;
use crate::layer::{annotate, Layer};
use crate::rig::StereoRig;
use crate::scene::Scene;
use crate::window::{MaskMode, MaskTolerances};

#[derive(Args, Debug)]
pub struct AnnotateArgs {
    #[command(flatten)]
    shot: ShotArgs,
    #[command(flatten)]
    layer: LayerArgs,
    /// Also write a review stage whose subLayers are [output, stage], for usdview.
    #[arg(long)]
    review: Option<PathBuf>,
    /// Also write the detection as JSON: per frame and side, d_min, the mask
    /// depth and the violating prims.
    #[arg(long)]
    report: Option<PathBuf>,
    /// After writing, referee the detection and the masks with manifold3d
    /// (as `usdstereo check` does); exit 1 on a disagreement.
    #[arg(long)]
    verify: bool,
    /// Also write the masks as 2D edges for post: per frame, the left image's
    /// masked width at its left edge and the right image's at its right
    /// edge, in pixels and as a fraction of the width (.csv or .json by
    /// extension; both without an extension).
    #[arg(long = "export-2d")]
    export_2d: Option<PathBuf>,
    /// Image width in pixels for --export-2d (default: the stage's
    /// RenderSettings resolution, else 1920).
    #[arg(long)]
    width: Option<u32>,
    /// Farm pass 1: detect on --frames only and write this partial result
    /// instead of a layer; `usdstereo finalize` merges the partials.
    #[arg(long, conflicts_with_all = ["output", "review", "report", "verify"])]
    partial: Option<PathBuf>,
}

pub fn run(a: AnnotateArgs) -> Result<u8, CliError> {
    if let Some(partial) = &a.partial {
        return super::farm::annotate_partial(&a.shot, partial);
    }
    let output = a.layer.output(&a.shot.stage)?;
    if let Some(p) = &a.export_2d {
        let (csv, json) = crate::review::export::export_paths(p).map_err(CliError::Usage)?;
        for path in csv.iter().chain(json.iter()) {
            check_writable(path, "--export-2d")?;
        }
    }
    // Every output is checked before the shot is read (nothing is written
    // when the last argument is wrong).
    if let Some(review) = &a.review {
        check_output(&a.shot.stage, review)?;
    }
    if let Some(report) = &a.report {
        check_writable(report, "--report")?;
    }
    let t0 = Instant::now();
    let LoadedShot { mut bridge, scene, rigs, read_seconds } = load_shot(&a.shot)?;
    let t_detect = Instant::now();
    let detecting = Progress::start(&a.shot, "detecting window violations", Some(rigs.len() as u64));
    let results = detect::detect_with_progress(&scene, &rigs, Culling::On, &Tolerances::default(), &|| detecting.inc());
    detecting.finish();
    let detect_seconds = t_detect.elapsed().as_secs_f64();
    let (left, right) = mask_series(&results, &rigs, a.layer.mask_mode, a.layer.ease_rate);
    let parameters = layer_parameters(&a.shot, &scene, a.layer.mask_mode, a.layer.ease_rate, !a.layer.no_guides);
    let layer = annotate::build(&annotate::AnnotateInput {
        scene: &scene,
        rigs: &rigs,
        left_depths: &left,
        right_depths: &right,
        guides: !a.layer.no_guides,
        parameters,
    });
    let t_write = Instant::now();
    let writing = Progress::start(&a.shot, &format!("writing {}", output.display()), None);
    bridge.write_layer(&output, &layer)?;
    if let Some(path) = &a.report {
        write_json(path, &detection_report(&scene, &rigs, &results, &left, &right))?;
    }
    if let Some(path) = &a.export_2d {
        super::review::export_2d(&mut bridge, path, &a.shot.stage, a.width, &scene, &rigs, &left, &right)?;
    }
    if let Some(review) = &a.review {
        bridge.write_layer(review, &review_layer(&scene, review, &[&output, &a.shot.stage]))?;
    }
    writing.finish();
    let timings = Timings { read_s: read_seconds, detect_s: detect_seconds, write_s: t_write.elapsed().as_secs_f64(), extra: vec![] };
    progress::report(&a.shot, Some(&bridge), t0, &timings)?;
    if !a.shot.quiet {
        print_summary(&output, &scene, &results, &left, &right);
    }
    if a.verify {
        return super::check::referee_and_report(&scene, &rigs, &results, (&left, &right), None, a.shot.quiet);
    }
    Ok(EXIT_OK)
}

/// The run's parameters as the layer records them in `customLayerData`
/// (shared with `usdstereo finalize`, whose layer must be the same).
pub fn layer_parameters(shot: &ShotArgs, scene: &Scene, mask_mode: MaskMode, ease_rate: f64, guides: bool) -> serde_json::Value {
    json!({
        "version": env!("CARGO_PKG_VERSION"),
        "command": "annotate",
        "stage": shot.stage.to_string_lossy(),
        "camera": scene.rig.anchor_path(),
        "frames": [scene.frames.first(), scene.frames.last()],
        "maskMode": mask_mode.name(),
        "easeRate": ease_rate,
        "maskDepthGap": MaskTolerances::default().depth_gap_fraction,
        "screenWidth": shot.screen_width,
        "maxParallax": shot.max_parallax,
        "guides": guides,
    })
}

/// The detection of a run as JSON (see `--report`).
pub fn detection_report(scene: &Scene, rigs: &[StereoRig], results: &[FrameResult], left: &[Option<f64>], right: &[Option<f64>]) -> serde_json::Value {
    let side = |r: &detect::SideResult, mask: Option<f64>| {
        let mut prims: Vec<&str> = r.violations.iter().map(|v| scene.placements[v.placement as usize].label.as_str()).collect();
        prims.sort_unstable();
        prims.dedup();
        json!({"d_min": r.d_min, "mask_depth": mask, "prims": prims})
    };
    let frames: Vec<_> = results
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let rig = &rigs[i];
            let zmpp = rig.max_parallax_distance();
            json!({
                "frame": r.time,
                "z_mpp": zmpp.is_finite().then_some(zmpp),
                "convergence": rig.convergence.is_finite().then_some(rig.convergence),
                "interaxial": rig.interaxial,
                "left": side(&r.left, left[i]),
                "right": side(&r.right, right[i]),
            })
        })
        .collect();
    json!({"stage": scene.stage.path.to_string_lossy(), "camera": scene.rig.anchor_path(), "frames": frames})
}

/// A review stage: nothing but subLayers (strongest first), paths relative to it.
fn review_layer(scene: &Scene, review: &Path, layers: &[&Path]) -> Layer {
    let base = review.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let subs = layers.iter().map(|l| relative_to(l, &base)).collect();
    let mut metadata = annotate::shot_metadata(scene, "Review stage written by usdstereo annotate --review.", json!({}));
    metadata.sub_layers = subs;
    // The shot's root prim (the rig's top ancestor) is the review's default.
    metadata.default_prim = scene.rig.anchor_path().trim_start_matches('/').split('/').next().map(String::from);
    Layer { metadata, prims: vec![] }
}

/// `path` as seen from folder `base` (absolute when they share nothing).
fn relative_to(path: &Path, base: &Path) -> String {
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

pub fn print_summary(output: &Path, scene: &Scene, results: &[FrameResult], left: &[Option<f64>], right: &[Option<f64>]) {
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
    let violating = |s: Side| results.iter().filter(|r| r.side(s).d_min.is_some()).count();
    println!(
        "usdstereo: wrote {} ({} frames {}..{}, camera {})",
        output.display(),
        frames.len(),
        fmt_frame(frames.first().copied().unwrap_or(0.0)),
        fmt_frame(frames.last().copied().unwrap_or(0.0)),
        scene.rig.anchor_path()
    );
    println!("  left:  {} violating frames, {}", violating(Side::Left), span(left));
    println!("  right: {} violating frames, {}", violating(Side::Right), span(right));
}


#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_sublayer_paths() {
        assert_eq!(relative_to(Path::new("/a/b/shot.usda"), Path::new("/a/b")), "./shot.usda");
        assert_eq!(relative_to(Path::new("/a/b/shot.usda"), Path::new("/a/c")), "../b/shot.usda");
    }
}
