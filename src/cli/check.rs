//! `usdstereo check`: the tool's detection and masks refereed by manifold3d;
//! exit 1 on any disagreement. Also used by `annotate --verify`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;

use super::progress::{self, Progress, Timings};
use super::{load_shot, mask_series, write_json, CliError, LoadedShot, ShotArgs, EXIT_DISAGREEMENT, EXIT_OK};
use crate::bridge::{Bridge, Environment, SceneOptions, SceneRequest};
use crate::city::limits::{self, ZMin};
use crate::rig::{self, ScreenOverrides};
use crate::check::{self, referee::Referee, CheckReport, CheckTolerances, Fault};
use crate::clip::Tolerances;
use crate::detect::{self, Culling, FrameResult};
use crate::rig::StereoRig;
use crate::scene::Scene;
use crate::window::{MaskMode, SmoothParams};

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
    #[arg(long, value_enum, hide = true)]
    inject: Option<Fault>,
}

impl From<check::referee::RefereeError> for CliError {
    fn from(e: check::referee::RefereeError) -> Self {
        CliError::Usage(e.to_string())
    }
}

/// Referees `results` (and the mask depths) and prints the verdict; returns
/// the exit code.
pub fn referee_and_report(
    scene: &Scene,
    rigs: &[StereoRig],
    results: &[FrameResult],
    masks: (&[Option<f64>], &[Option<f64>]),
    report: Option<&PathBuf>,
    quiet: bool,
) -> Result<u8, CliError> {
    let env = Environment::locate()?;
    let referee = Referee::start(&env.python)?;
    let verdict: CheckReport = check::check(scene, rigs, results, Some(masks), &referee, &CheckTolerances::default())?;
    if let Some(path) = report {
        write_json(path, &serde_json::to_value(&verdict).expect("report serialises"))?;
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
    let LoadedShot { bridge, scene, rigs, read_seconds } = load_shot(&a.shot)?;
    let t_detect = Instant::now();
    let mut results = detect::detect(&scene, &rigs, Culling::On, &Tolerances::default());
    let detect_s = t_detect.elapsed().as_secs_f64();
    if let Some(fault) = a.inject {
        check::inject(&mut results, fault);
    }
    let (left, right) = mask_series(&results, &rigs, MaskMode::Exact, SmoothParams::default().ease_rate);
    let t_referee = Instant::now();
    let refereeing = Progress::start(&a.shot, "refereeing with manifold3d", None);
    let code = referee_and_report(&scene, &rigs, &results, (&left, &right), a.report.as_ref(), a.shot.quiet)?;
    refereeing.finish();
    let timings = Timings { read_s: read_seconds, detect_s, write_s: 0.0, extra: vec![("referee_s", t_referee.elapsed().as_secs_f64())] };
    progress::report(&a.shot, Some(&bridge), t0, &timings)?;
    Ok(code)
}

/// The city's parameters as `usdstereo city` recorded them.
fn city_parameters(bridge: &mut Bridge, layer: &Path) -> Result<(f64, ZMin, Option<f64>, Option<(f64, f64)>), CliError> {
    let (data, _) = bridge.layer_info(layer)?;
    let p = &data["usdstereo"];
    let bad = || CliError::Usage(format!("{}: not a layer written by usdstereo city (no usdstereo sff in customLayerData)", layer.display()));
    if p["command"].as_str() != Some("city") {
        return Err(bad());
    }
    let sff = p["sff"].as_f64().ok_or_else(bad)?;
    let zmin = match p["zMin"].as_str() {
        Some("near") => ZMin::Near,
        Some("convergence") => ZMin::Convergence,
        Some("budget") => ZMin::Budget,
        Some(d) => ZMin::Distance(d.parse().map_err(|_| bad())?),
        None => return Err(bad()),
    };
    let frames = p["frames"].as_array().and_then(|f| Some((f.first()?.as_f64()?, f.get(1)?.as_f64()?)));
    Ok((sff, zmin, p["maxDepth"].as_f64(), frames))
}

fn run_city(a: &CheckArgs, city_layer: &Path) -> Result<u8, CliError> {
    let t0 = Instant::now();
    let env = Environment::locate()?;
    let mut bridge = a.shot.start_bridge(&env)?;
    let (sff, zmin, max_depth, frames) = city_parameters(&mut bridge, city_layer)?;
    let shot = ShotArgs { frames: a.shot.frames.or(frames), ..a.shot.clone() };
    let request = SceneRequest { stage: shot.stage.clone(), camera: shot.camera.clone(), frames: shot.frames };
    let layers = vec![std::path::absolute(city_layer).unwrap_or_else(|_| city_layer.to_path_buf())];
    let (scene, _, _) = bridge.read_scene_with(&request, &SceneOptions { layers, include_generated: false })?;
    let read_s = t0.elapsed().as_secs_f64();
    let overrides = ScreenOverrides { screen_width: shot.screen_width, max_positive_parallax: shot.max_parallax };
    let rigs = rig::build_rigs(&scene.rig, &scene.frames, &overrides).map_err(|source| CliError::Rig { stage: shot.stage.display().to_string(), source })?;
    let limits = limits::frame_limits(&rigs, sff, zmin, max_depth, scene.rig.anchor_path()).map_err(|e| CliError::Usage(e.to_string()))?;
    let is_city: Vec<bool> = scene.placements.iter().map(|p| p.label.starts_with("/City/")).collect();
    if !is_city.iter().any(|c| *c) {
        return Err(CliError::Usage(format!("{}: no geometry under /City", city_layer.display())));
    }
    let referee = Referee::start(&env.python)?;
    let t_referee = Instant::now();
    let verdict = check::city::check_city(&scene, &rigs, &limits, &is_city, &referee, &CheckTolerances::default())?;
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
            rigs.len(),
            deepest,
            if verdict.disagreements.is_empty() { "all cuts agree".to_string() } else { format!("{} disagreements", verdict.disagreements.len()) }
        );
    }
    let timings = Timings { read_s, detect_s: 0.0, write_s: 0.0, extra: vec![("referee_s", t_referee.elapsed().as_secs_f64())] };
    progress::report(&shot, Some(&bridge), t0, &timings)?;
    Ok(if verdict.disagreements.is_empty() { EXIT_OK } else { EXIT_DISAGREEMENT })
}
