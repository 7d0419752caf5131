//! `usdstereo preview` and `usdstereo report`: the shot in pictures.
//!
//! Both run the detection themselves on the composed stage they draw (the
//! shot and every `--layer`), through [`crate::review::session`], so every
//! number and picture agrees with what `annotate` writes.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use super::progress::{self, Timings};
use super::{mask_mode_parser, CliError, ShotArgs, EXIT_OK};
use crate::review::session::{self, PreviewOptions, ReportOptions, Review, ReviewOptions};
use crate::scene::fmt_frame;
use crate::shot::Read;
use crate::window::{MaskMode, SmoothParams};

/// Options both commands share.
#[derive(Args, Debug, Clone)]
pub struct RenderArgs {
    /// Output folder (created if missing).
    #[arg(long, short)]
    pub output: PathBuf,
    /// Render width in pixels (default: the stage's RenderSettings
    /// resolution, else 1920; the height follows the aperture, or the
    /// RenderSettings aspect).
    #[arg(long)]
    pub width: Option<u32>,
    /// A layer to compose over the shot (strongest first; repeatable), e.g.
    /// a city layer or an existing annotate layer.
    #[arg(long = "layer")]
    pub layers: Vec<PathBuf>,
    /// Samples per pixel along each axis (1: one sample at each pixel
    /// centre, the exact mask columns; 2-4: smoother edges).
    #[arg(long, default_value_t = 1)]
    pub supersample: u32,
    /// Mask placement, as `annotate --mask-mode`.
    #[arg(long, value_parser = mask_mode_parser(), default_value = "exact")]
    pub mask_mode: MaskMode,
    /// Smooth mode's ease rate, as `annotate --ease-rate`.
    #[arg(long, default_value_t = SmoothParams::default().ease_rate, allow_negative_numbers = true)]
    pub ease_rate: f64,
}

#[derive(Args, Debug)]
pub struct PreviewArgs {
    #[command(flatten)]
    pub shot: ShotArgs,
    #[command(flatten)]
    pub render: RenderArgs,
    /// One frame (the same as --frames F:F); writes left.png, right.png,
    /// anaglyph.png and side_by_side.png.
    #[arg(long, allow_negative_numbers = true)]
    pub frame: Option<f64>,
    /// Compute the floating windows in-process (as `annotate` would), write
    /// the layer into the output folder and render with it.
    #[arg(long)]
    pub masks: bool,
    /// For a frame range: one contact sheet of anaglyph thumbnails
    /// (contact_sheet.png) instead of a PNG sequence per frame.
    #[arg(long)]
    pub contact_sheet: bool,
    /// Thumbnail width of a contact sheet, pixels.
    #[arg(long, default_value_t = 320)]
    pub thumb_width: u32,
}

#[derive(Args, Debug)]
pub struct ReportArgs {
    #[command(flatten)]
    pub shot: ShotArgs,
    #[command(flatten)]
    pub render: RenderArgs,
    /// Stereoscopic frustum filling factor drawn as sff·z_MPP (paper eq. 1).
    #[arg(long, default_value_t = 0.95, allow_negative_numbers = true)]
    pub sff: f64,
    /// Width of the before/after anaglyph thumbnails, pixels.
    #[arg(long, default_value_t = 480)]
    pub thumb_width: u32,
    /// Width of the renders the chart's farthest visible depth is read
    /// from, pixels.
    #[arg(long, default_value_t = 320)]
    pub depth_width: u32,
}

fn usage(s: impl Into<String>) -> CliError {
    CliError::Usage(s.into())
}

fn check_render_args(r: &RenderArgs) -> Result<(), CliError> {
    if !(1..=4).contains(&r.supersample) {
        return Err(usage(format!("--supersample {} must be 1, 2, 3 or 4", r.supersample)));
    }
    if let Some(w) = r.width {
        if w == 0 || w > crate::review::MAX_SIDE {
            return Err(usage(format!("--width {w} must be between 1 and {}", crate::review::MAX_SIDE)));
        }
    }
    if !(r.ease_rate.is_finite() && r.ease_rate > 0.0) {
        return Err(usage(format!("--ease-rate {} must be a finite number > 0", r.ease_rate)));
    }
    for l in &r.layers {
        if !l.is_file() {
            return Err(usage(format!("{}: no such layer file (--layer)", l.display())));
        }
    }
    if r.output.exists() && !r.output.is_dir() {
        return Err(usage(format!("{}: exists and is not a folder (-o is the output folder)", r.output.display())));
    }
    std::fs::create_dir_all(&r.output).map_err(|e| usage(format!("{}: cannot create the output folder: {e}", r.output.display())))?;
    Ok(())
}

fn thumb_check(w: u32, flag: &str) -> Result<(), CliError> {
    if !(16..=4096).contains(&w) {
        return Err(usage(format!("--{flag} {w} must be between 16 and 4096")));
    }
    Ok(())
}

/// Reads the shot once, composed with `--layer`s (and their floating
/// windows), and detects on it.
fn prepare(args: &ShotArgs, r: &RenderArgs, masks: bool) -> Result<Review, CliError> {
    let mut options = args.options()?;
    options.layers = r.layers.clone();
    options.include_generated = true;
    let shot = super::load_shot(args, options, Read::Geometry)?;
    let review = Review::prepare(shot, ReviewOptions { mask_mode: r.mask_mode, ease_rate: r.ease_rate, width: r.width, masks, folder: r.output.clone() })?;
    if args.verbose {
        let scene = &review.shot.scene;
        eprintln!("usdstereo: rendering {} placements ({} floating-window meshes), {} x {} px", scene.placements.len(), review.mask_count(), review.res.width, review.res.height);
    }
    Ok(review)
}

/// `--timings`/`--verbose`: reading and detection as measured, the rest
/// of the run (rendering, the chart, the page) as `render_s`.
fn report_timings(args: &ShotArgs, review: &Review, t0: Instant) -> Result<(), CliError> {
    let (read_s, detect_s) = (review.shot.read_seconds, review.detect_seconds);
    let timings = Timings { read_s, detect_s, write_s: 0.0, extra: vec![("render_s", t0.elapsed().as_secs_f64() - read_s - detect_s)] };
    progress::report(args, Some(&review.shot.bridge), t0, &timings)
}

pub fn run_preview(a: PreviewArgs) -> Result<u8, CliError> {
    let t0 = Instant::now();
    let mut shot = a.shot.clone();
    if let Some(f) = a.frame {
        if shot.frames.is_some() {
            return Err(usage("--frame and --frames cannot both be given"));
        }
        if !f.is_finite() {
            return Err(usage(format!("--frame {f} is not a finite frame number")));
        }
        shot.frames = Some((f, f));
    }
    check_render_args(&a.render)?;
    thumb_check(a.thumb_width, "thumb-width")?;
    let rv = prepare(&shot, &a.render, a.masks)?;
    let written = session::preview(&rv, &PreviewOptions { supersample: a.render.supersample, contact_sheet: a.contact_sheet.then_some(a.thumb_width) })?;
    if !a.shot.quiet {
        let frames = &rv.shot.scene.frames;
        let n = frames.len();
        println!(
            "usdstereo: wrote {} pictures to {} ({} frame{} {}..{}, {} x {} px{}, camera {}) in {:.1} s",
            written.len(),
            a.render.output.display(),
            n,
            if n == 1 { "" } else { "s" },
            fmt_frame(frames[0]),
            fmt_frame(frames[n - 1]),
            rv.res.width,
            rv.res.height,
            rv.annotate_layer.as_ref().map(|p| format!(", masks from {}", p.display())).unwrap_or_default(),
            rv.shot.camera(),
            t0.elapsed().as_secs_f64()
        );
    }
    super::print_composition_summary(&a.shot, &rv.shot.scene.stage.composition);
    report_timings(&a.shot, &rv, t0)?;
    Ok(EXIT_OK)
}

pub fn run_report(a: ReportArgs) -> Result<u8, CliError> {
    let t0 = Instant::now();
    check_render_args(&a.render)?;
    thumb_check(a.thumb_width, "thumb-width")?;
    thumb_check(a.depth_width, "depth-width")?;
    if !(a.sff.is_finite() && (0.0..=1.0).contains(&a.sff)) {
        return Err(usage(format!("--sff {} must be a number in [0, 1]", a.sff)));
    }
    let mut rv = prepare(&a.shot, &a.render, true)?;
    let options = ReportOptions { supersample: a.render.supersample, sff: a.sff, thumb_width: a.thumb_width, depth_width: a.depth_width };
    let rig_charts = crate::solve::chart::report_charts(&mut rv, &a.render.layers, &a.render.output).map_err(|e| usage(e.to_string()))?;
    let written = session::report(&rv, &options, &a.render.layers, &rig_charts)?;
    if !a.shot.quiet {
        let frames = &rv.shot.scene.frames;
        let n = frames.len();
        println!(
            "usdstereo: wrote {} ({} frames {}..{}, {} violating, camera {}) in {:.1} s",
            written.index.display(),
            n,
            fmt_frame(frames[0]),
            fmt_frame(frames[n - 1]),
            written.violating_frames,
            rv.shot.camera(),
            t0.elapsed().as_secs_f64()
        );
    }
    if !a.shot.quiet {
        if let Some(chart) = &rig_charts {
            println!("  the rig solve before and after: {}", a.render.output.join(&chart.png).display());
        }
    }
    super::print_composition_summary(&a.shot, &rv.shot.scene.stage.composition);
    report_timings(&a.shot, &rv, t0)?;
    Ok(EXIT_OK)
}

