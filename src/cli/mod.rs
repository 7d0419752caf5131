//! The command line: argument parsing, the commands' flow, and turning every
//! error into one line on stderr.
//!
//! Each command lives in its own file below; this one holds what they share
//! (the shot options, loading a shot, output paths, error reporting).
//!
//! Exit codes: 0 success; 1 a check found a disagreement; 2 anything went
//! wrong (bad input, bad arguments, unwritable output).

pub mod annotate;
pub mod progress;
pub mod check;
pub mod city;
pub mod farm;
pub mod review;

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Parser, Subcommand};

use crate::bridge::{Bridge, BridgeError, Environment, SceneRequest};
use crate::detect::FrameResult;
use crate::frustum::Side;
use crate::rig::{self, RigError, ScreenOverrides, StereoRig};
use crate::scene::Scene;
use crate::window::{self, MaskMode, MaskTolerances, SmoothParams};

pub const EXIT_OK: u8 = 0;
pub const EXIT_DISAGREEMENT: u8 = 1;
pub const EXIT_ERROR: u8 = 2;

#[derive(Parser, Debug)]
#[command(name = "usdstereo", version, about = "Comfortable stereoscopic 3D by construction for OpenUSD shots.")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write floating-window masks and stereo guides as an override layer.
    Annotate(annotate::AnnotateArgs),
    /// Generate a procedural city that fills the stereo frustum to sff.
    City(city::CityArgs),
    /// Referee the tool's booleans with manifold3d (exit 1 on a disagreement).
    Check(check::CheckArgs),
    /// Farm pass 2: merge the partial results of `annotate --partial` into
    /// the layer a single `annotate` run writes.
    Finalize(farm::FinalizeArgs),
    /// Split a shot by frame range across a Dask cluster, then finalize.
    Farm(farm::FarmArgs),
    /// Render each eye, the anaglyph and a side-by-side of frames (a PNG
    /// sequence or a contact sheet for a range).
    Preview(review::PreviewArgs),
    /// Write a review folder: depth chart, per-frame table, before/after
    /// anaglyphs of the violating frames (open its index.html).
    Report(review::ReportArgs),
}

/// The shot and rig options every command shares.
#[derive(Args, Debug, Clone)]
pub struct ShotArgs {
    /// The shot: a USD stage (.usda, .usdc, .usd).
    pub stage: PathBuf,
    /// The stereo camera: a Camera with StereoCameraAPI attributes, or the
    /// parent of a stereoRole left/right pair. Needed when the stage has
    /// several.
    #[arg(long)]
    pub camera: Option<String>,
    /// Frame range A:B (inclusive; default: the stage's start..end time codes).
    #[arg(long, value_parser = parse_frames, allow_hyphen_values = true)]
    pub frames: Option<(f64, f64)>,
    /// Target screen width in metres (overrides stereo:screenWidth).
    #[arg(long, allow_negative_numbers = true)]
    pub screen_width: Option<f64>,
    /// Largest comfortable background parallax in metres on screen
    /// (overrides stereo:maxPositiveParallax).
    #[arg(long, allow_negative_numbers = true)]
    pub max_parallax: Option<f64>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
    /// Print timings and the bridge's diagnostics.
    #[arg(long, short)]
    pub verbose: bool,
    /// Write the run's timings as JSON: read_s, detect_s, write_s, total_s,
    /// peak_rss_mb (this process and the USD bridge).
    #[arg(long)]
    pub timings: Option<PathBuf>,
    /// Seconds the USD bridge may take for any one answer (opening the
    /// stage is the longest) before it is stopped and the run fails; the
    /// default fits a 10 GB stage.
    #[arg(long, value_name = "SECONDS", default_value_t = crate::bridge::process::DEFAULT_REPLY_TIMEOUT.as_secs_f64())]
    pub bridge_timeout: f64,
}

impl ShotArgs {
    /// Starts the USD bridge with `--bridge-timeout` on every answer.
    pub fn start_bridge(&self, env: &Environment) -> Result<Bridge, CliError> {
        let t = self.bridge_timeout;
        if !(t.is_finite() && t > 0.0 && t <= 1e9) {
            return Err(CliError::Usage(format!("--bridge-timeout {t} must be a number of seconds > 0")));
        }
        Ok(Bridge::start_with_timeout(env, std::time::Duration::from_secs_f64(t))?)
    }
}

fn parse_frames(s: &str) -> Result<(f64, f64), String> {
    let parse = |v: &str| -> Result<f64, String> {
        let x: f64 = v.trim().parse().map_err(|_| format!("'{v}' is not a frame number"))?;
        if x.is_finite() {
            Ok(x)
        } else {
            Err(format!("'{v}' is not a finite frame number"))
        }
    };
    match s.split_once(':') {
        Some((a, b)) => Ok((parse(a)?, parse(b)?)),
        None => parse(s).map(|a| (a, a)),
    }
}

/// Everything that can go wrong in a command, each a one-line message.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    #[error("{stage}: {source}")]
    Rig { stage: String, source: RigError },
    #[error("{0}")]
    Usage(String),
}

/// Runs the command line; returns the process exit code.
pub fn run() -> u8 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => {
            // --help, --version
            let _ = e.print();
            return EXIT_OK;
        }
        Err(e) => {
            // clap's first line says what is wrong; the usage lines after it
            // are what `--help` shows.
            let text = e.render().to_string();
            let first: Vec<&str> = text.lines().take_while(|l| !l.trim().is_empty()).map(str::trim).collect();
            let first = first.join(" ");
            eprintln!("usdstereo: error: {} (see usdstereo --help)", first.trim_start_matches("error: "));
            return EXIT_ERROR;
        }
    };
    let result = match cli.command {
        Command::Annotate(a) => annotate::run(a),
        Command::City(a) => city::run(a),
        Command::Check(a) => check::run(a),
        Command::Finalize(a) => farm::run_finalize(a),
        Command::Farm(a) => farm::run_farm(a),
        Command::Preview(a) => review::run_preview(a),
        Command::Report(a) => review::run_report(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("usdstereo: error: {}", one_line(&e.to_string()));
            EXIT_ERROR
        }
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The default output path: `<stem>.<suffix>.usda` next to the stage.
pub fn default_output(stage: &Path, suffix: &str) -> PathBuf {
    let stem = stage.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "shot".into());
    stage.with_file_name(format!("{stem}.{suffix}.usda"))
}

/// Refuses an output that would replace the input, or that cannot be a layer.
pub fn check_output(stage: &Path, output: &Path) -> Result<(), CliError> {
    let same = match (stage.canonicalize(), output.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(CliError::Usage(format!("{}: the output would overwrite the input stage; choose another -o", output.display())));
    }
    match output.extension().and_then(|e| e.to_str()) {
        Some("usda") | Some("usdc") | Some("usd") => {}
        _ => return Err(CliError::Usage(format!("{}: the output must end in .usda, .usdc or .usd", output.display()))),
    }
    check_writable(output, "the output layer")
}

/// Checks before any work that `path` can be written ([`crate::output::check_writable`]).
pub fn check_writable(path: &Path, flag: &str) -> Result<(), CliError> {
    crate::output::check_writable(path, flag).map_err(|e| CliError::Usage(e.to_string()))
}

/// The layer options `annotate`, `finalize` and `farm` share.
#[derive(Args, Debug, Clone)]
pub struct LayerArgs {
    /// Output layer (default: <stage stem>.stereo.usda next to the stage);
    /// .usda or .usdc by extension.
    #[arg(long, short)]
    pub output: Option<PathBuf>,
    /// exact: each frame's mask at that frame's d_min − ε; smooth: masks jump
    /// forward at once and ease back, never uncovering a violation (applied
    /// across the whole range, also when split across a farm).
    #[arg(long, value_enum, default_value_t = MaskMode::Exact)]
    pub mask_mode: MaskMode,
    /// Smooth mode: the most a mask's parallax changes per frame while it
    /// eases back, as a fraction of the screen width.
    #[arg(long, default_value_t = SmoothParams::default().ease_rate, allow_negative_numbers = true)]
    pub ease_rate: f64,
    /// Do not write the StereoGuides prims.
    #[arg(long)]
    pub no_guides: bool,
}

impl LayerArgs {
    /// Checks the options; returns the output path.
    pub fn output(&self, stage: &Path) -> Result<PathBuf, CliError> {
        if !(self.ease_rate.is_finite() && self.ease_rate > 0.0) {
            return Err(CliError::Usage(format!("--ease-rate {} must be a finite number > 0", self.ease_rate)));
        }
        let output = self.output.clone().unwrap_or_else(|| default_output(stage, "stereo"));
        check_output(stage, &output)?;
        Ok(output)
    }

    /// These options as command-line arguments (for the finalize hint).
    pub fn to_args(&self, output: &Path) -> Vec<String> {
        let mut v = vec!["-o".into(), output.to_string_lossy().into_owned(), "--mask-mode".into(), self.mask_mode.name().into()];
        if self.ease_rate != SmoothParams::default().ease_rate {
            v.extend(["--ease-rate".into(), format!("{}", self.ease_rate)]);
        }
        if self.no_guides {
            v.push("--no-guides".into());
        }
        v
    }
}

/// A shot read and its rig built: what every command starts from.
pub struct LoadedShot {
    pub bridge: Bridge,
    pub scene: Scene,
    pub rigs: Vec<StereoRig>,
    pub read_seconds: f64,
}

pub fn load_shot(shot: &ShotArgs) -> Result<LoadedShot, CliError> {
    load(shot, true)
}

/// The shot's stage info and rig only, no geometry: for commands that
/// generate (city) or merge (finalize) rather than detect.
pub fn load_rig(shot: &ShotArgs) -> Result<LoadedShot, CliError> {
    load(shot, false)
}

fn load(shot: &ShotArgs, geometry: bool) -> Result<LoadedShot, CliError> {
    let t0 = Instant::now();
    if let Some(path) = &shot.timings {
        check_writable(path, "--timings")?;
    }
    let env = Environment::locate()?;
    let mut bridge = shot.start_bridge(&env)?;
    let request = SceneRequest { stage: shot.stage.clone(), camera: shot.camera.clone(), frames: shot.frames };
    let reading = progress::Progress::start(shot, &format!("reading {}", shot.stage.display()), None);
    let scene = if geometry {
        let (scene, stats) = bridge.read_scene(&request)?;
        if shot.verbose {
            eprintln!("usdstereo: read {} meshes, {} placements ({} triangles placed): {}", scene.meshes.len(), scene.placements.len(), scene.placed_triangle_count(), stats.bridge);
        }
        scene
    } else {
        bridge.read_rig_only(&request)?
    };
    reading.finish();
    let overrides = ScreenOverrides { screen_width: shot.screen_width, max_positive_parallax: shot.max_parallax };
    let rigs = rig::build_rigs(&scene.rig, &scene.frames, &overrides)
        .map_err(|source| CliError::Rig { stage: shot.stage.display().to_string(), source })?;
    Ok(LoadedShot { bridge, scene, rigs, read_seconds: t0.elapsed().as_secs_f64() })
}

/// The per-frame mask depths of both sides.
pub fn mask_series(results: &[FrameResult], rigs: &[StereoRig], mode: MaskMode, ease_rate: f64) -> (Vec<Option<f64>>, Vec<Option<f64>>) {
    let tol = MaskTolerances::default();
    let smooth = SmoothParams { ease_rate };
    (
        window::mask_depths(results, rigs, Side::Left, mode, &tol, &smooth),
        window::mask_depths(results, rigs, Side::Right, mode, &tol, &smooth),
    )
}

/// Writes JSON with the one output writer ([`crate::output`]).
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), CliError> {
    crate::output::write_json(path, value).map_err(|e| CliError::Usage(e.to_string()))
}

pub fn fmt_frame(f: f64) -> String {
    if f.fract() == 0.0 { format!("{}", f as i64) } else { format!("{f}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_definition_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }

    #[test]
    fn frame_ranges_parse() {
        assert_eq!(parse_frames("1001:1100"), Ok((1001.0, 1100.0)));
        assert_eq!(parse_frames("12"), Ok((12.0, 12.0)));
        assert!(parse_frames("a:b").is_err());
        assert!(parse_frames("1:inf").is_err());
    }

    #[test]
    fn default_output_is_next_to_the_stage() {
        assert_eq!(default_output(Path::new("/shots/a/shot.usdc"), "stereo"), PathBuf::from("/shots/a/shot.stereo.usda"));
    }
}
