//! The command line: argument parsing, the commands' flow, and turning every
//! error into one line on stderr.
//!
//! Exit codes: 0 success; 1 a check found a disagreement; 2 anything went
//! wrong (bad input, bad arguments, unwritable output).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, Parser, Subcommand};
use serde_json::json;

use crate::bridge::{Bridge, BridgeError, Environment, SceneRequest};
use crate::clip::Tolerances;
use crate::detect::{self, Culling, FrameResult};
use crate::frustum::Side;
use crate::layer::{annotate, Layer};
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
    Annotate(AnnotateArgs),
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
    #[arg(long, value_parser = parse_frames)]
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
}

#[derive(Args, Debug)]
struct AnnotateArgs {
    #[command(flatten)]
    shot: ShotArgs,
    /// Output layer (default: <stage stem>.stereo.usda next to the stage);
    /// .usda or .usdc by extension.
    #[arg(long, short)]
    output: Option<PathBuf>,
    /// exact: each frame's mask at that frame's d_min − ε; smooth: masks jump
    /// forward at once and ease back, never uncovering a violation.
    #[arg(long, value_enum, default_value_t = MaskMode::Exact)]
    mask_mode: MaskMode,
    /// Smooth mode: the most a mask's parallax changes per frame while it
    /// eases back, as a fraction of the screen width.
    #[arg(long, default_value_t = SmoothParams::default().ease_rate, allow_negative_numbers = true)]
    ease_rate: f64,
    /// Do not write the StereoGuides prims.
    #[arg(long)]
    no_guides: bool,
    /// Also write a review stage whose subLayers are [output, stage], for usdview.
    #[arg(long)]
    review: Option<PathBuf>,
    /// Also write the detection as JSON: per frame and side, d_min, the mask
    /// depth and the violating prims.
    #[arg(long)]
    report: Option<PathBuf>,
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
        Command::Annotate(a) => annotate_command(a),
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
        Some("usda") | Some("usdc") | Some("usd") => Ok(()),
        _ => Err(CliError::Usage(format!("{}: the output must end in .usda, .usdc or .usd", output.display()))),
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
    let t0 = Instant::now();
    let env = Environment::locate()?;
    let mut bridge = Bridge::start(&env)?;
    let request = SceneRequest { stage: shot.stage.clone(), camera: shot.camera.clone(), frames: shot.frames };
    let (scene, stats) = bridge.read_scene(&request)?;
    if shot.verbose {
        eprintln!("usdstereo: read {} meshes, {} placements ({} triangles placed): {}", scene.meshes.len(), scene.placements.len(), scene.placed_triangle_count(), stats.bridge);
    }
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

fn annotate_command(a: AnnotateArgs) -> Result<u8, CliError> {
    if !(a.ease_rate.is_finite() && a.ease_rate > 0.0) {
        return Err(CliError::Usage(format!("--ease-rate {} must be a finite number > 0", a.ease_rate)));
    }
    let output = a.output.clone().unwrap_or_else(|| default_output(&a.shot.stage, "stereo"));
    check_output(&a.shot.stage, &output)?;
    let t0 = Instant::now();
    let LoadedShot { mut bridge, scene, rigs, read_seconds } = load_shot(&a.shot)?;
    let t_detect = Instant::now();
    let results = detect::detect(&scene, &rigs, Culling::On, &Tolerances::default());
    let detect_seconds = t_detect.elapsed().as_secs_f64();
    let (left, right) = mask_series(&results, &rigs, a.mask_mode, a.ease_rate);
    let parameters = json!({
        "version": env!("CARGO_PKG_VERSION"),
        "command": "annotate",
        "stage": a.shot.stage.to_string_lossy(),
        "camera": scene.rig.anchor_path(),
        "frames": [scene.frames.first(), scene.frames.last()],
        "maskMode": a.mask_mode.name(),
        "easeRate": a.ease_rate,
        "maskDepthGap": MaskTolerances::default().depth_gap_fraction,
        "screenWidth": a.shot.screen_width,
        "maxParallax": a.shot.max_parallax,
        "guides": !a.no_guides,
    });
    let layer = annotate::build(&annotate::AnnotateInput {
        scene: &scene,
        rigs: &rigs,
        left_depths: &left,
        right_depths: &right,
        guides: !a.no_guides,
        parameters,
    });
    let t_write = Instant::now();
    bridge.write_layer(&output, &layer)?;
    if let Some(path) = &a.report {
        write_json(path, &detection_report(&scene, &rigs, &results, &left, &right))?;
    }
    if let Some(review) = &a.review {
        check_output(&a.shot.stage, review)?;
        bridge.write_layer(review, &review_layer(&scene, review, &[&output, &a.shot.stage]))?;
    }
    let write_seconds = t_write.elapsed().as_secs_f64();
    if a.shot.verbose {
        eprintln!(
            "usdstereo: read {read_seconds:.3} s, detect {detect_seconds:.3} s, write {write_seconds:.3} s, total {:.3} s",
            t0.elapsed().as_secs_f64()
        );
        eprint!("{}", bridge.diagnostics());
    }
    if !a.shot.quiet {
        print_summary(&output, &scene, &results, &left, &right);
    }
    Ok(EXIT_OK)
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

/// Writes JSON atomically (aside, then renamed), like every output.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), CliError> {
    let err = |e: std::io::Error| CliError::Usage(format!("{}: cannot write: {e}", path.display()));
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(err)?;
    serde_json::to_writer_pretty(&mut tmp, value).map_err(|e| err(e.into()))?;
    std::io::Write::write_all(&mut tmp, b"\n").map_err(err)?;
    tmp.persist(path).map_err(|e| err(e.error))?;
    Ok(())
}

/// A review stage: nothing but subLayers (strongest first), paths relative to it.
fn review_layer(scene: &Scene, review: &Path, layers: &[&Path]) -> Layer {
    let base = review.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let subs = layers.iter().map(|l| relative_to(l, &base)).collect();
    let mut metadata = annotate::shot_metadata(scene, "Review stage written by usdstereo annotate --review.", json!({}));
    metadata.sub_layers = subs;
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

fn print_summary(output: &Path, scene: &Scene, results: &[FrameResult], left: &[Option<f64>], right: &[Option<f64>]) {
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

pub fn fmt_frame(f: f64) -> String {
    if f.fract() == 0.0 { format!("{}", f as i64) } else { format!("{f}") }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn relative_sublayer_paths() {
        assert_eq!(relative_to(Path::new("/a/b/shot.usda"), Path::new("/a/b")), "./shot.usda");
        assert_eq!(relative_to(Path::new("/a/b/shot.usda"), Path::new("/a/c")), "../b/shot.usda");
    }
}
