//! `usdstereo check`: the tool's detection and masks refereed by manifold3d;
//! exit 1 on any disagreement. Also used by `annotate --verify`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;

use super::progress::{self, Progress, Timings};
use super::{write_json, CliError, ShotArgs, EXIT_DISAGREEMENT, EXIT_OK};
use crate::annotate::{AnnotateOptions, Annotation};
use crate::bridge::{Bridge, Environment};
use crate::check::{self, referee::Referee, CheckReport, CheckTolerances, Fault};
use crate::city::limits;
use crate::city::record::CityRecord;
use crate::shot::{Read, Shot, ShotOptions};

#[derive(Args, Debug)]
pub struct CheckArgs {
    #[command(flatten)]
    shot: ShotArgs,
    /// Also write the verdict as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Also referee a layer written by `usdstereo city`: composed over the
    /// shot, its cuts against each frame's Z_sff (sff, z_min and the frames
    /// as the layer records them).
    #[arg(long)]
    city: Option<PathBuf>,
    /// Testing only: corrupt the tool's answer to prove the check fails.
    #[arg(long, hide = true, value_parser = fault_parser())]
    inject: Option<Fault>,
}

fn fault_parser() -> impl clap::builder::TypedValueParser<Value = Fault> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(["dmin", "cull", "frustum"]).map(|s| s.parse::<Fault>().expect("a listed fault"))
}

impl From<check::referee::RefereeError> for CliError {
    fn from(e: check::referee::RefereeError) -> Self {
        CliError::Usage(e.to_string())
    }
}

/// Referees `annotation` of `shot` (detection and mask depths) and prints
/// the verdict; returns the exit code.
pub fn referee_and_report(shot: &Shot, annotation: &Annotation, report: Option<&PathBuf>, quiet: bool) -> Result<u8, CliError> {
    let env = Environment::locate()?;
    let referee = Referee::start(&env.python)?;
    let masks = (annotation.masks.left.as_slice(), annotation.masks.right.as_slice());
    let verdict: CheckReport = check::check(&shot.scene, &shot.rigs, &annotation.results, Some(masks), &referee, &CheckTolerances::default())?;
    if let Some(path) = report {
        let mut v = serde_json::to_value(&verdict).expect("report serialises");
        v["composition"] = shot.scene.stage.composition.report();
        write_json(path, &v)?;
    }
    if !quiet || verdict.disagreements > 0 {
        print!("{}", verdict.summary());
    }
    Ok(if verdict.disagreements == 0 { EXIT_OK } else { EXIT_DISAGREEMENT })
}

pub fn run(a: CheckArgs) -> Result<u8, CliError> {
    if let Some(report) = &a.report {
        super::check_writable(report, "--report")?;
    }
    if let Some(city) = &a.city {
        return run_city(&a, city);
    }
    let t0 = Instant::now();
    let mut shot = super::load_shot(&a.shot, a.shot.options()?, Read::Geometry)?;
    if let Some(fault) = a.inject {
        check::inject_rigs(&mut shot.rigs, fault);
    }
    let t_detect = Instant::now();
    let mut results = shot.detect(&|| {});
    let detect_s = t_detect.elapsed().as_secs_f64();
    if let Some(fault) = a.inject {
        check::inject(&mut results, fault);
    }
    // The referee checks the exact masks: the contract's literal answer.
    let annotation = Annotation::from_results(results, &shot.rigs, &AnnotateOptions::default());
    let t_referee = Instant::now();
    let refereeing = Progress::start(&a.shot, "refereeing with manifold3d", None);
    let code = referee_and_report(&shot, &annotation, a.report.as_ref(), a.shot.quiet)?;
    refereeing.finish();
    super::print_composition_summary(&a.shot, &shot.scene.stage.composition);
    let timings = Timings { read_s: shot.read_seconds, detect_s, write_s: 0.0, extra: vec![("referee_s", t_referee.elapsed().as_secs_f64())] };
    progress::report(&a.shot, Some(&shot.bridge), t0, &timings)?;
    Ok(code)
}

fn run_city(a: &CheckArgs, city_layer: &Path) -> Result<u8, CliError> {
    let t0 = Instant::now();
    let shot_options = a.shot.options()?;
    let env = Environment::locate()?;
    let record = {
        let mut bridge = Bridge::start_with_timeout(&env, shot_options.bridge_timeout)?;
        bridge.set_stage_options(&shot_options.resolve)?;
        let (data, _) = bridge.layer_info(city_layer)?;
        CityRecord::from_layer_data(&city_layer.display().to_string(), &data).map_err(|e| CliError::Usage(e.to_string()))?
    };
    let zmin = record.z_min().map_err(CliError::Usage)?;
    let options = ShotOptions { frames: a.shot.frames.or(record.frame_range()), layers: vec![city_layer.to_path_buf()], ..shot_options };
    let shot = Shot::load_in(&env, options, Read::Geometry)?;
    super::report_composition(&a.shot, &shot.scene.stage.composition);
    let frame_limits = limits::frame_limits(&shot.rigs, record.sff, zmin, record.max_depth, shot.camera()).map_err(|e| CliError::Usage(e.to_string()))?;
    let is_city: Vec<bool> = shot.scene.placements.iter().map(|p| crate::city::layer::is_city_prim(&p.label)).collect();
    if !is_city.iter().any(|c| *c) {
        return Err(CliError::Usage(format!("{}: no geometry under {}", city_layer.display(), crate::city::layer::CITY_ROOT)));
    }
    let referee = Referee::start(&env.python)?;
    let t_referee = Instant::now();
    let verdict = check::city::check_city(&shot.scene, &shot.rigs, &frame_limits, &is_city, &referee, &CheckTolerances::default())?;
    if let Some(path) = &a.report {
        write_json(path, &serde_json::to_value(&verdict).expect("report serialises"))?;
    }
    let deepest = verdict.frames.iter().filter_map(|f| f.tool_deepest.map(|d| d / f.limit)).fold(0.0, f64::max);
    if !a.shot.quiet || !verdict.disagreements.is_empty() {
        for d in verdict.disagreements.iter().take(20) {
            println!("DISAGREE: {d}");
        }
        println!(
            "city {}: {} mesh-frustum intersections near a limit refereed by manifold3d over {} frames; deepest seen point {:.5} of the limit: {}",
            city_layer.display(),
            verdict.refereed,
            shot.rigs.len(),
            deepest,
            if verdict.disagreements.is_empty() { "all cuts agree".to_string() } else { format!("{} disagreements", verdict.disagreements.len()) }
        );
    }
    super::print_composition_summary(&a.shot, &shot.scene.stage.composition);
    let timings = Timings { read_s: shot.read_seconds, detect_s: 0.0, write_s: 0.0, extra: vec![("referee_s", t_referee.elapsed().as_secs_f64())] };
    progress::report(&a.shot, Some(&shot.bridge), t0, &timings)?;
    Ok(if verdict.disagreements.is_empty() { EXIT_OK } else { EXIT_DISAGREEMENT })
}
