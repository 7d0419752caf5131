//! `usdstereo annotate`: floating windows and stereo guides as an override
//! layer, plus the optional review stage, detection report and 2D export.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use super::progress::{self, Progress, Timings};
use super::{check_output, check_writable, write_json, CliError, LayerArgs, ShotArgs, EXIT_OK};
use crate::annotate::{self, Annotation, DetectionReport};
use crate::review::session::export_2d;
use crate::shot::Read;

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
    // Every output is checked before the (slow) shot is read.
    let output = a.layer.output(&a.shot.stage)?;
    if let Some(p) = &a.export_2d {
        let (csv, json) = crate::review::export::export_paths(p).map_err(CliError::Usage)?;
        for path in csv.iter().chain(json.iter()) {
            check_writable(path, "--export-2d")?;
        }
    }
    if let Some(review) = &a.review {
        check_output(&a.shot.stage, review)?;
    }
    if let Some(report) = &a.report {
        check_writable(report, "--report")?;
    }
    let shot_options = a.shot.options()?;
    let options = a.layer.annotate_options();
    let t0 = Instant::now();
    let read = if a.verify { Read::Geometry } else { Read::Detection };
    let mut shot = super::load_shot(&a.shot, shot_options, read)?;
    let t_detect = Instant::now();
    let detecting = Progress::start(&a.shot, "detecting window violations", Some(shot.rigs.len() as u64));
    let annotation = Annotation::of(&shot, &options, &|| detecting.inc());
    detecting.finish();
    let detect_seconds = t_detect.elapsed().as_secs_f64();
    let layer = annotate::build_layer(&shot.options, &shot.scene, &shot.rigs, &annotation, &options);
    let t_write = Instant::now();
    let writing = Progress::start(&a.shot, &format!("writing {}", output.display()), None);
    shot.bridge.write_layer(&output, &layer)?;
    if let Some(path) = &a.report {
        write_json(path, &serde_json::to_value(DetectionReport::new(&shot.scene, &shot.rigs, &annotation)).expect("the report serialises"))?;
    }
    if let Some(path) = &a.export_2d {
        export_2d(&mut shot, path, a.width, &annotation)?;
    }
    if let Some(review) = &a.review {
        shot.bridge.write_layer(review, &annotate::review_stage(&shot.scene, review, &[&output, &a.shot.stage]))?;
    }
    writing.finish();
    let timings = Timings { read_s: shot.read_seconds, detect_s: detect_seconds, write_s: t_write.elapsed().as_secs_f64(), extra: vec![] };
    progress::report(&a.shot, Some(&shot.bridge), t0, &timings)?;
    if !a.shot.quiet {
        print!("{}", annotate::summary(&output, &shot.scene, &annotation));
    }
    if a.verify {
        return super::check::referee_and_report(&shot, &annotation, None, a.shot.quiet);
    }
    Ok(EXIT_OK)
}
