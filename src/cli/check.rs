//! `usdstereo check`: the tool's detection and masks refereed by manifold3d;
//! exit 1 on any disagreement. Also used by `annotate --verify`.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use super::progress::{self, Progress, Timings};
use super::{load_shot, mask_series, write_json, CliError, LoadedShot, ShotArgs, EXIT_DISAGREEMENT, EXIT_OK};
use crate::bridge::Environment;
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
