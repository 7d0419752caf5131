//! `usdstereo rig`: solve interaxial and convergence to the shot's depth
//! budget and write them as an override layer (plus a per-frame report and
//! a chart).

use std::path::PathBuf;
use std::time::Instant;

use clap::{Args, ValueEnum};

use super::progress::{self, Progress, Timings};
use super::{check_output, check_writable, write_json, CliError, ShotArgs, EXIT_OK};
use crate::review::Resolution;
use crate::shot::{default_output, Read};
use crate::solve::bracket::BracketMode;
use crate::solve::budget::BudgetSpec;
use crate::solve::report::RigReport;
use crate::solve::{self, ConvergenceTarget, PrimPoint, SolveOptions, DEFAULT_EASE_RATE};

#[derive(Args, Debug)]
pub struct RigArgs {
    #[command(flatten)]
    shot: ShotArgs,
    /// Output layer (default: <stage stem>.rig.usda next to the stage).
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// Largest parallax behind the screen: metres on screen (0.065), % of
    /// the screen width (1%) or pixels at the render width (20px).
    /// Default: stereo:maxPositiveParallax.
    #[arg(long, value_parser = |s: &str| s.parse::<BudgetSpec>().map_err(|e| e.to_string()))]
    positive_budget: Option<BudgetSpec>,
    /// Largest parallax in front of the screen, same units. Default:
    /// stereo:maxNegativeParallax, else 2% of the screen width.
    #[arg(long, value_parser = |s: &str| s.parse::<BudgetSpec>().map_err(|e| e.to_string()))]
    negative_budget: Option<BudgetSpec>,
    /// The most the interaxial changes from one frame to the next, as a
    /// fraction of itself.
    #[arg(long, default_value_t = DEFAULT_EASE_RATE, allow_negative_numbers = true)]
    ease_rate: f64,
    /// The largest interaxial, scene units (default: twice the shot's
    /// largest authored interaxial).
    #[arg(long, allow_negative_numbers = true)]
    max_interaxial: Option<f64>,
    /// Converge on this prim (its nearest depth in view; see --converge-at).
    #[arg(long, value_name = "PRIM")]
    converge_on: Option<String>,
    /// Which depth of the --converge-on prim: its nearest point, or the
    /// centre of its bounds.
    #[arg(long, value_enum, default_value = "nearest", requires = "converge_on")]
    converge_at: ConvergeAt,
    /// Keep the authored interaxial or convergence; solve the other.
    #[arg(long, value_enum)]
    keep: Option<Keep>,
    /// exact: the nearest and farthest geometry in either eye's frustum;
    /// visible: the nearest and farthest surface seen in either eye's image
    /// at the render resolution.
    #[arg(long, value_enum, default_value = "exact")]
    bracket: BracketArg,
    /// Render width in pixels for `px` budgets and --bracket visible
    /// (default: the stage's RenderSettings resolution, else 1920).
    #[arg(long)]
    width: Option<u32>,
    /// Also write per frame the bracket, the parallax at both ends and t
    /// and C, before and after, as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Also draw the budget band and the parallax of both bracket ends over
    /// the shot, before and after (.png or .svg).
    #[arg(long)]
    chart: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ConvergeAt {
    Nearest,
    Centre,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Keep {
    Interaxial,
    Convergence,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum BracketArg {
    Exact,
    Visible,
}

pub fn run(a: RigArgs) -> Result<u8, CliError> {
    let output = a.output.clone().unwrap_or_else(|| default_output(&a.shot.stage, "rig"));
    check_output(&a.shot.stage, &output)?;
    for (path, flag) in [(&a.report, "--report"), (&a.chart, "--chart")] {
        if let Some(p) = path {
            check_writable(p, flag)?;
        }
    }
    if let Some(p) = &a.chart {
        if !matches!(p.extension().and_then(|e| e.to_str()), Some("png") | Some("svg")) {
            return Err(CliError::Usage(format!("{}: --chart must end in .png or .svg", p.display())));
        }
    }
    if a.converge_on.is_some() && a.keep == Some(Keep::Convergence) {
        return Err(CliError::Usage("--converge-on and --keep convergence contradict each other".into()));
    }
    let t0 = Instant::now();
    let mut shot = super::load_shot(&a.shot, a.shot.options()?, Read::Geometry)?;
    let settings = shot.bridge.render_settings(&shot.options.stage)?;
    let res = Resolution::choose(&settings, a.width, &shot.rigs[0].left.camera).map_err(|e| CliError::Usage(format!("{}: {e}", a.shot.stage.display())))?;
    let convergence = match (&a.converge_on, a.keep) {
        (Some(path), _) => ConvergenceTarget::Prim { path: path.clone(), at: if a.converge_at == ConvergeAt::Centre { PrimPoint::Centre } else { PrimPoint::Nearest } },
        (None, Some(Keep::Convergence)) => ConvergenceTarget::Keep,
        _ => ConvergenceTarget::Touch,
    };
    let options = SolveOptions {
        positive: a.positive_budget,
        negative: a.negative_budget,
        ease_rate: a.ease_rate,
        max_interaxial: a.max_interaxial,
        convergence,
        keep_interaxial: a.keep == Some(Keep::Interaxial),
        bracket: if a.bracket == BracketArg::Visible { BracketMode::Visible } else { BracketMode::Exact },
        render_width: res.width,
        render_height: res.height,
    };
    let t_solve = Instant::now();
    let solving = Progress::start(&a.shot, "solving the rig", None);
    let solution = solve::solve(&shot.scene, &shot.rigs, &shot.options.screen, &shot.colors, &options).map_err(|e| CliError::Usage(format!("{}: {e}", a.shot.stage.display())))?;
    solving.finish();
    let solve_seconds = t_solve.elapsed().as_secs_f64();
    let parameters = solve::layer::parameters(&shot.options, &shot.scene, &options, &solution);
    let layer = solve::layer::build(&shot.scene, &solution, parameters);
    let t_write = Instant::now();
    let writing = Progress::start(&a.shot, &format!("writing {}", output.display()), None);
    shot.bridge.write_layer(&output, &layer)?;
    let camera = shot.camera().to_string();
    let report = RigReport::new(&a.shot.stage.to_string_lossy(), &camera, &solution);
    if let Some(path) = &a.report {
        write_json(path, &serde_json::to_value(&report).expect("the rig report serialises"))?;
    }
    if let Some(path) = &a.chart {
        let title = format!("{}: parallax of the bracket ends, before and after the rig solve ({camera})", shot.stem());
        solve::chart::write(path, &title, &solution.frames, solution.max_interaxial, res.width).map_err(CliError::Usage)?;
    }
    writing.finish();
    let timings = Timings { read_s: shot.read_seconds, detect_s: 0.0, write_s: t_write.elapsed().as_secs_f64(), extra: vec![("solve_s", solve_seconds)] };
    if !a.shot.quiet {
        let f = &solution.frames;
        let (t_lo, t_hi) = f.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x.interaxial_after), hi.max(x.interaxial_after)));
        let (c_lo, c_hi) = f.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x.convergence_after), hi.max(x.convergence_after)));
        println!("usdstereo: wrote {} ({} frames; camera {camera})", output.display(), f.len());
        println!("  interaxial {t_lo:.4}..{t_hi:.4}, convergence {c_lo:.3}..{c_hi:.3} scene units (cap {:.4}; {} passes of solve and re-measure)", solution.max_interaxial, solution.iterations);
    }
    super::print_composition_summary(&a.shot, &shot.scene.stage.composition);
    progress::report(&a.shot, Some(&shot.bridge), t0, &timings)?;
    Ok(EXIT_OK)
}
