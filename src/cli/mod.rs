//! The command line: argument parsing, and turning every error into one line
//! on stderr. The flow of each command is the library's (`crate::shot`,
//! `crate::annotate`, `crate::farm`, `crate::review`, `crate::city`,
//! `crate::check`); a command file parses its arguments, calls it, prints.
//!
//! Each command lives in its own file below; this one holds what they share
//! (the shot options, the layer options, output paths, error reporting).
//!
//! Exit codes: 0 success; 1 a check found a disagreement; 2 anything went
//! wrong (bad input, bad arguments, unwritable output).

pub mod annotate;
pub mod progress;
pub mod check;
pub mod city;
pub mod farm;
pub mod review;
pub mod rig;

use std::path::{Path, PathBuf};

use clap::{Args, Parser, Subcommand};

use crate::annotate::AnnotateOptions;
use crate::bridge::BridgeError;
use crate::composition::{Composition, StageOptions, VariantSelection};
use crate::farm::run::FarmRunError;
use crate::review::session::ReviewError;
use crate::rig::ScreenOverrides;
use crate::shot::{ShotError, ShotOptions};
use crate::window::{MaskMode, SmoothParams};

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
    /// Solve interaxial and convergence per frame to the depth budget, eased
    /// so the depth does not breathe; writes them as an override layer.
    Rig(rig::RigArgs),
}

/// The shot and rig options every command shares.
#[derive(Args, Debug, Clone)]
pub struct ShotArgs {
    /// The shot: a USD stage (.usda, .usdc, .usd, or a .usdz package).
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
    #[command(flatten)]
    pub resolve: ResolveArgs,
}

/// How the shot resolves and composes; every command takes the same.
#[derive(Args, Debug, Clone, Default)]
pub struct ResolveArgs {
    /// Refuse a shot with any composition error (exit 2, one line). Without
    /// it a reference, payload or sublayer that does not compose is a note
    /// (a look, light or render setting: counted, listed with -v) or a
    /// warning (geometry may be missing: on stderr and in the layer).
    #[arg(long)]
    pub strict: bool,
    /// A folder searched for search-path asset paths (@props/chair.usd@),
    /// before PXR_AR_DEFAULT_SEARCH_PATH's (repeatable, in order).
    #[arg(long = "asset-path", value_name = "DIR")]
    pub asset_paths: Vec<PathBuf>,
    /// Select another variant for the run (repeatable), e.g.
    /// /World/Chess:shadingVariant=Marble; recorded in the layer.
    #[arg(long = "variant", value_name = "PRIM:SET=NAME")]
    pub variants: Vec<VariantSelection>,
}

impl ResolveArgs {
    pub fn options(&self) -> StageOptions {
        StageOptions { asset_paths: self.asset_paths.clone(), variants: self.variants.clone(), strict: self.strict }
    }
}

impl ShotArgs {
    /// The library's view of these options (no layers composed), checked:
    /// `--bridge-timeout` is a usable number and `--timings` can be written.
    pub fn options(&self) -> Result<ShotOptions, CliError> {
        let t = self.bridge_timeout;
        if !(t.is_finite() && t > 0.0 && t <= 1e9) {
            return Err(CliError::Usage(format!("--bridge-timeout {t} must be a number of seconds > 0")));
        }
        if let Some(path) = &self.timings {
            check_writable(path, "--timings")?;
        }
        Ok(ShotOptions {
            stage: self.stage.clone(),
            camera: self.camera.clone(),
            frames: self.frames,
            screen: ScreenOverrides { screen_width: self.screen_width, max_positive_parallax: self.max_parallax },
            layers: vec![],
            include_generated: false,
            resolve: self.resolve.options(),
            bridge_timeout: std::time::Duration::from_secs_f64(t),
        })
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
    #[error(transparent)]
    Shot(#[from] ShotError),
    #[error(transparent)]
    Review(#[from] ReviewError),
    #[error(transparent)]
    Farm(#[from] FarmRunError),
    #[error("{0}")]
    Usage(String),
}

/// The mask mode values `--mask-mode` takes (the library type knows no clap).
pub fn mask_mode_parser() -> impl clap::builder::TypedValueParser<Value = MaskMode> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(MaskMode::ALL.map(MaskMode::name)).map(|s| s.parse::<MaskMode>().expect("a listed mask mode"))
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
        Command::Rig(a) => rig::run(a),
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
    #[arg(long, value_parser = mask_mode_parser(), default_value = "exact")]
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
        let output = self.output.clone().unwrap_or_else(|| crate::shot::default_output(stage, "stereo"));
        check_output(stage, &output)?;
        Ok(output)
    }

    /// The library's view of these options.
    pub fn annotate_options(&self) -> AnnotateOptions {
        AnnotateOptions { mask_mode: self.mask_mode, ease_rate: self.ease_rate, guides: !self.no_guides }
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

/// How many warnings (and, with --verbose, notes) are listed on stderr; the
/// rest are counted there and all are in the layer and in --report. A shot
/// whose every asset is unreachable (a facility's resolver URIs) must not
/// bury the run's output under thousands of lines.
pub const COMPOSITION_LINES: usize = 20;

/// Tells what did not compose: the warnings on stderr (unless --quiet), the
/// notes with --verbose.
pub fn report_composition(args: &ShotArgs, composition: &Composition) {
    if args.quiet {
        return;
    }
    let list = |label: &str, issues: Vec<&crate::composition::Issue>| {
        for i in issues.iter().take(COMPOSITION_LINES) {
            eprintln!("usdstereo: {label}: {}", i.line());
        }
        if issues.len() > COMPOSITION_LINES {
            eprintln!("usdstereo: {label}: ... and {} more (all are in the layer's customLayerData and in --report)", issues.len() - COMPOSITION_LINES);
        }
    };
    list("warning", composition.warnings().collect());
    if args.verbose {
        list("note", composition.notes().collect());
    }
}

/// The composition counts for a command's summary (nothing for a clean shot).
pub fn print_composition_summary(args: &ShotArgs, composition: &Composition) {
    if let Some(line) = composition.summary().filter(|_| !args.quiet) {
        println!("  {line}");
    }
}

/// Loads the shot with a progress bar, then says what the read brought
/// (`--verbose`) and what did not compose.
pub fn load_shot(args: &ShotArgs, options: crate::shot::ShotOptions, read: crate::shot::Read) -> Result<crate::shot::Shot, CliError> {
    let reading = progress::Progress::start(args, &format!("reading {}", args.stage.display()), None);
    let shot = crate::shot::Shot::load(options, read)?;
    reading.finish();
    print_read(args, &shot);
    report_composition(args, &shot.scene.stage.composition);
    Ok(shot)
}

/// `--verbose`: what the read brought.
pub fn print_read(args: &ShotArgs, shot: &crate::shot::Shot) {
    if args.verbose && !shot.read_stats.bridge.is_null() {
        let (meshes, placements) = shot.read_counts();
        eprintln!("usdstereo: read {meshes} meshes, {placements} placements ({} triangles placed): {}", shot.placed_triangle_count(), shot.read_stats.bridge);
        if !shot.detected.is_empty() {
            let in_blocks: Vec<_> = shot.detected.iter().filter(|d| d.blocks > 0).collect();
            let moving = if in_blocks.is_empty() {
                String::new()
            } else {
                format!("; {} moving ones a block of frames at a time, in {} blocks", in_blocks.len(), in_blocks.iter().map(|d| d.blocks).sum::<usize>())
            };
            eprintln!("usdstereo: {} big meshes drawn once were detected as they arrived (their geometry not kept{moving})", shot.detected.len());
        }
        let batched = &shot.batched;
        if batched.batches > 0 {
            eprintln!(
                "usdstereo: {} small meshes drawn once ({} triangles) were detected as they arrived, in {} batches (their geometry not kept; {} of them left the scene)",
                batched.placements, batched.triangles, batched.batches, batched.removed_placements
            );
        }
    }
}

/// Writes JSON with the one output writer ([`crate::output`]).
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), CliError> {
    crate::output::write_json(path, value).map_err(|e| CliError::Usage(e.to_string()))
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
}
