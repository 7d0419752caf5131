//! `usdstereo preview` and `usdstereo report`: the shot in pictures.
//!
//! Both run the detection themselves (the same [`load_shot`], detection and
//! [`mask_series`] as `annotate`), so every number and picture agrees with
//! what `annotate` writes. "After" pictures compose the annotate layer built
//! in-process (written into the output folder) over the shot; "before"
//! pictures are the same scene without the floating-window meshes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use rayon::prelude::*;

use super::annotate::detection_report;
use super::progress::{self, Timings};
use super::{fmt_frame, load_shot, mask_series, write_json, CliError, LoadedShot, ShotArgs, EXIT_OK};
use crate::bridge::{Bridge, SceneOptions, SceneRequest};
use crate::clip::{Clipper, Tolerances};
use crate::detect::{self, Culling, FrameResult};
use crate::frustum::{ConvexVolume, Side};
use crate::layer::annotate;
use crate::review::anaglyph::{anaglyph, contact_sheet, side_by_side, Tile};
use crate::review::chart::{self, ChartData, ChartFrame};
use crate::review::render::{render_pair, RenderInput};
use crate::review::report::{self, Page, Row, Thumbs};
use crate::review::{export, write_atomic, write_png, Resolution};
use crate::rig::StereoRig;
use crate::scene::Scene;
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
    #[arg(long, value_enum, default_value_t = MaskMode::Exact)]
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

/// The shot read, detected, masked, and read again for rendering.
struct Reviewed {
    scene: Scene,
    rigs: Vec<StereoRig>,
    results: Vec<FrameResult>,
    left: Vec<Option<f64>>,
    right: Vec<Option<f64>>,
    /// The scene rendered: the shot, the layers, the floating windows.
    view: Scene,
    colors: Vec<[f32; 3]>,
    /// Per placement of `view`: a floating-window mesh.
    is_mask: Vec<bool>,
    res: Resolution,
    annotate_layer: Option<PathBuf>,
    bridge: Bridge,
    /// Reading and detection so far; rendering goes in `extra`.
    timings: Timings,
}

impl Reviewed {
    /// `--timings`/`--verbose`: reading and detection as measured, the rest
    /// of the run (rendering, the chart, the page) as `render_s`.
    fn report_timings(&self, shot: &ShotArgs, t0: std::time::Instant) -> Result<(), CliError> {
        let mut timings = self.timings.clone();
        timings.extra.push(("render_s", t0.elapsed().as_secs_f64() - timings.read_s - timings.detect_s));
        progress::report(shot, Some(&self.bridge), t0, &timings)
    }
}

fn prepare(shot: &ShotArgs, r: &RenderArgs, write_masks: bool) -> Result<Reviewed, CliError> {
    let LoadedShot { mut bridge, scene, rigs, read_seconds } = load_shot(shot)?;
    let t_detect = std::time::Instant::now();
    let results = detect::detect(&scene, &rigs, Culling::On, &Tolerances::default());
    let detect_s = t_detect.elapsed().as_secs_f64();
    let (left, right) = mask_series(&results, &rigs, r.mask_mode, r.ease_rate);
    let settings = bridge.render_settings(&shot.stage)?;
    let res = Resolution::choose(&settings, r.width, &rigs[0].left.camera).map_err(|e| usage(format!("{}: {e}", shot.stage.display())))?;
    let mut layers = vec![];
    let mut annotate_layer = None;
    if write_masks {
        let stem = shot.stage.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "shot".into());
        let path = std::path::absolute(r.output.join(format!("{stem}.stereo.usda"))).unwrap_or_else(|_| r.output.join(format!("{stem}.stereo.usda")));
        let parameters = super::annotate::layer_parameters(shot, &scene, r.mask_mode, r.ease_rate, false);
        let mut layer = annotate::build(&annotate::AnnotateInput { scene: &scene, rigs: &rigs, left_depths: &left, right_depths: &right, guides: false, parameters });
        layer.prims.extend(shot.resolve.options().selection_prims());
        bridge.write_layer(&path, &layer)?;
        layers.push(path.clone());
        annotate_layer = Some(path);
    }
    layers.extend(r.layers.iter().cloned());
    let request = SceneRequest { stage: shot.stage.clone(), camera: shot.camera.clone(), frames: shot.frames };
    let (view, extras, _) = bridge.read_scene_with(&request, &SceneOptions { layers, include_generated: true })?;
    if view.frames != scene.frames {
        return Err(usage(format!("{}: the layers change the shot's frame range", shot.stage.display())));
    }
    let prefix = format!("{}/FloatingWindow/", scene.rig.anchor_path());
    let is_mask: Vec<bool> = view.placements.iter().map(|p| p.label.starts_with(&prefix)).collect();
    if shot.verbose {
        eprintln!("usdstereo: rendering {} placements ({} floating-window meshes), {} x {} px", view.placements.len(), is_mask.iter().filter(|m| **m).count(), res.width, res.height);
    }
    let timings = Timings { read_s: read_seconds, detect_s, write_s: 0.0, extra: vec![] };
    Ok(Reviewed { scene, rigs, results, left, right, view, colors: extras.mesh_colors, is_mask, res, annotate_layer, bridge, timings })
}

fn err(e: String) -> CliError {
    CliError::Usage(e)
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
    let out = &a.render.output;
    let no_hidden: Vec<bool> = vec![false; rv.view.placements.len()];
    let input = RenderInput { scene: &rv.view, colors: &rv.colors, hidden: &no_hidden };
    let n = rv.rigs.len();
    let single = n == 1;
    let mut written: Vec<PathBuf> = vec![];
    if a.contact_sheet && !single {
        let res = Resolution { width: a.thumb_width, height: ((a.thumb_width as f64 * rv.res.height as f64 / rv.res.width as f64).round() as u32).max(1), pixel_aspect: rv.res.pixel_aspect };
        let tiles: Vec<Tile> = (0..n)
            .into_par_iter()
            .map(|i| {
                let (l, r) = render_pair(&input, i, &rv.rigs[i], &res, 2);
                let v = &rv.results[i];
                let sides = violation_sides(v);
                let label = if sides.is_empty() { fmt_frame(rv.rigs[i].time) } else { format!("{} {}", fmt_frame(rv.rigs[i].time), sides) };
                Tile { image: anaglyph(&l.image, &r.image), label, flagged: !sides.is_empty() }
            })
            .collect();
        let columns = (n as f64).sqrt().ceil().max(4.0) as usize;
        let path = out.join("contact_sheet.png");
        write_png(&path, &contact_sheet(&tiles, columns.min(8))).map_err(err)?;
        written.push(path);
    } else {
        let names = |i: usize, kind: &str| {
            if single { out.join(format!("{kind}.png")) } else { out.join(format!("{kind}.{}.png", fmt_frame(rv.rigs[i].time))) }
        };
        let files: Vec<Vec<PathBuf>> = (0..n)
            .into_par_iter()
            .map(|i| -> Result<Vec<PathBuf>, String> {
                let (l, r) = render_pair(&input, i, &rv.rigs[i], &rv.res, a.render.supersample);
                let mut v = vec![];
                for (kind, img) in [("left", l.image.clone()), ("right", r.image.clone()), ("anaglyph", anaglyph(&l.image, &r.image)), ("side_by_side", side_by_side(&l.image, &r.image))] {
                    let p = names(i, kind);
                    write_png(&p, &img)?;
                    v.push(p);
                }
                Ok(v)
            })
            .collect::<Result<_, _>>()
            .map_err(err)?;
        written.extend(files.into_iter().flatten());
    }
    if !a.shot.quiet {
        let frames = &rv.scene.frames;
        println!(
            "usdstereo: wrote {} pictures to {} ({} frame{} {}..{}, {} x {} px{}, camera {}) in {:.1} s",
            written.len(),
            out.display(),
            n,
            if n == 1 { "" } else { "s" },
            fmt_frame(frames[0]),
            fmt_frame(*frames.last().unwrap()),
            rv.res.width,
            rv.res.height,
            rv.annotate_layer.as_ref().map(|p| format!(", masks from {}", p.display())).unwrap_or_default(),
            rv.scene.rig.anchor_path(),
            t0.elapsed().as_secs_f64()
        );
    }
    super::print_composition_summary(&a.shot, &rv.scene.stage.composition);
    rv.report_timings(&a.shot, t0)?;
    Ok(EXIT_OK)
}

fn violation_sides(r: &FrameResult) -> String {
    match (r.left.d_min.is_some(), r.right.d_min.is_some()) {
        (true, true) => "L+R".into(),
        (true, false) => "L".into(),
        (false, true) => "R".into(),
        _ => String::new(),
    }
}

/// The nearest depth of visible geometry on frame `i`: the smallest depth of
/// any placed triangle's part inside either eye frustum (exact clipping).
fn nearest_visible(scene: &Scene, index: &detect::DetectIndex<'_>, hidden: &[bool], i: usize, rig: &StereoRig) -> Option<f64> {
    let world_to_rig = rig.world_to_rig();
    let frusta = rig.frusta();
    let tol = Tolerances::default();
    let mut clipper = Clipper::default();
    let mut best: Option<f64> = None;
    for eye in [frusta.left_eye, frusta.right_eye] {
        let volume = ConvexVolume { planes: eye.planes().to_vec() };
        for p in 0..scene.placements.len() {
            if hidden[p] {
                continue;
            }
            if let Some(d) = detect::placement_d_min(scene, index, p, i, &world_to_rig, &volume, Culling::On, &tol, &mut clipper) {
                best = Some(best.map_or(d, |b: f64| b.min(d)));
            }
        }
    }
    best
}

fn units(meters_per_unit: f64) -> String {
    if (meters_per_unit - 0.01).abs() < 1e-12 {
        "scene units (cm)".into()
    } else if (meters_per_unit - 1.0).abs() < 1e-12 {
        "scene units (m)".into()
    } else {
        format!("scene units (1 = {meters_per_unit} m)")
    }
}

pub fn run_report(a: ReportArgs) -> Result<u8, CliError> {
    let t0 = Instant::now();
    check_render_args(&a.render)?;
    thumb_check(a.thumb_width, "thumb-width")?;
    thumb_check(a.depth_width, "depth-width")?;
    if !(a.sff.is_finite() && (0.0..=1.0).contains(&a.sff)) {
        return Err(usage(format!("--sff {} must be a number in [0, 1]", a.sff)));
    }
    let out = a.render.output.clone();
    let rv = prepare(&a.shot, &a.render, true)?;
    let n = rv.rigs.len();
    let before_input = RenderInput { scene: &rv.view, colors: &rv.colors, hidden: &rv.is_mask };
    let no_hidden = vec![false; rv.view.placements.len()];
    let after_input = RenderInput { scene: &rv.view, colors: &rv.colors, hidden: &no_hidden };
    let aspect = rv.res.height as f64 / rv.res.width as f64;
    let small = |w: u32| Resolution { width: w, height: ((w as f64 * aspect).round() as u32).max(1), pixel_aspect: rv.res.pixel_aspect };

    // Per frame: the depth range of what is visible (before the masks).
    let depth_res = small(a.depth_width);
    let index = detect::DetectIndex::new(&rv.view);
    let chart_frames: Vec<ChartFrame> = (0..n)
        .into_par_iter()
        .map(|i| {
            let rig = &rv.rigs[i];
            let nearest = nearest_visible(&rv.view, &index, &rv.is_mask, i, rig);
            let (l, r) = render_pair(&before_input, i, rig, &depth_res, 1);
            let far = [l.depth_range(), r.depth_range()].into_iter().flatten().map(|x| x.1).reduce(f64::max);
            let farthest = match (far, nearest) {
                (Some(f), Some(n)) => Some(f.max(n)),
                (f, n) => f.or(n),
            };
            let v = &rv.results[i];
            ChartFrame::new(rig, nearest, farthest, (rv.left[i], rv.right[i]), (v.left.d_min.is_some(), v.right.d_min.is_some()))
        })
        .collect();

    let stem = a.shot.stage.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "shot".into());
    let data = ChartData {
        title: format!("{stem}: depth and parallax per frame ({})", rv.scene.rig.anchor_path()),
        frames: chart_frames.clone(),
        sff: a.sff,
        render_width: rv.res.width,
        units: units(rv.scene.stage.meters_per_unit),
    };
    write_atomic(&out.join("depth_chart.svg"), chart::svg(&data).as_bytes()).map_err(err)?;
    write_png(&out.join("depth_chart.png"), &chart::png(&data)).map_err(err)?;

    // Before/after thumbnails of the violating frames.
    std::fs::create_dir_all(out.join("thumbs")).map_err(|e| usage(format!("{}: {e}", out.join("thumbs").display())))?;
    let thumb_res = small(a.thumb_width);
    let violating: Vec<usize> = (0..n).filter(|&i| !violation_sides(&rv.results[i]).is_empty()).collect();
    let thumbs: Vec<Thumbs> = violating
        .par_iter()
        .map(|&i| -> Result<Thumbs, String> {
            let f = fmt_frame(rv.rigs[i].time);
            let mut paths = vec![];
            for (label, input) in [("before", &before_input), ("after", &after_input)] {
                let (l, r) = render_pair(input, i, &rv.rigs[i], &thumb_res, 2);
                let rel = format!("thumbs/{f}_{label}.png");
                write_png(&out.join(&rel), &anaglyph(&l.image, &r.image))?;
                paths.push(rel);
            }
            let v = &rv.results[i];
            let sides = match (v.left.d_min.is_some(), v.right.d_min.is_some()) {
                (true, true) => "left and right windows",
                (true, false) => "left window",
                _ => "right window",
            };
            Ok(Thumbs { frame: rv.rigs[i].time, before: paths[0].clone(), after: paths[1].clone(), width: thumb_res.width, height: thumb_res.height, sides: sides.into() })
        })
        .collect::<Result<_, _>>()
        .map_err(err)?;

    // A full-size preview of the first violating frame (or the first frame).
    let key = violating.first().copied().unwrap_or(0);
    let (l, r) = render_pair(&after_input, key, &rv.rigs[key], &rv.res, a.render.supersample);
    write_png(&out.join("preview_left.png"), &l.image).map_err(err)?;
    write_png(&out.join("preview_right.png"), &r.image).map_err(err)?;
    write_png(&out.join("preview_anaglyph.png"), &anaglyph(&l.image, &r.image)).map_err(err)?;

    // Numbers: the detection report and the 2D export.
    let detection = detection_report(&rv.scene, &rv.rigs, &rv.results, &rv.left, &rv.right);
    write_json(&out.join("detection.json"), &detection)?;
    let edges = export::edges(&rv.rigs, &rv.left, &rv.right, &rv.res);
    export::write(&out.join("masks_2d"), &edges, &rv.res, &a.shot.stage.to_string_lossy(), rv.scene.rig.anchor_path()).map_err(err)?;

    let prims = |r: &detect::SideResult| -> Vec<String> {
        let mut v: Vec<String> = r.violations.iter().map(|x| rv.scene.placements[x.placement as usize].label.clone()).collect();
        v.sort();
        v.dedup();
        v
    };
    let rows: Vec<Row> = chart_frames
        .iter()
        .zip(&rv.results)
        .map(|(c, r)| Row { chart: c.clone(), left_prims: prims(&r.left), right_prims: prims(&r.right), left_d_min: r.left.d_min, right_d_min: r.right.d_min })
        .collect();
    let frames = &rv.scene.frames;
    let count = |s: Side| rv.results.iter().filter(|r| r.side(s).d_min.is_some()).count();
    let layer_name = rv.annotate_layer.as_ref().and_then(|p| p.file_name()).map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let rig0 = &rv.rigs[0];
    let page = Page {
        title: format!("Stereo review: {stem}"),
        stage: a.shot.stage.display().to_string(),
        camera: rv.scene.rig.anchor_path().to_string(),
        facts: vec![
            ("frames".into(), format!("{}..{} ({} frames)", fmt_frame(frames[0]), fmt_frame(*frames.last().unwrap()), n)),
            ("render resolution".into(), format!("{} x {} px", rv.res.width, rv.res.height)),
            ("convergence mode".into(), rig0.mode.token().into()),
            ("screen".into(), format!("{} m wide, positive parallax budget {} m", crate::rig::Num(rig0.screen_width), crate::rig::Num(rig0.max_positive_parallax))),
            ("mask mode".into(), a.render.mask_mode.name().into()),
            ("sff".into(), format!("{}", a.sff)),
            ("left window".into(), format!("{} violating frames", count(Side::Left))),
            ("right window".into(), format!("{} violating frames", count(Side::Right))),
            ("composition".into(), rv.scene.stage.composition.summary().map(|s| s.trim_start_matches("composition: ").to_string()).unwrap_or_else(|| "clean".into())),
            ("layers composed".into(), std::iter::once(layer_name.clone()).chain(a.render.layers.iter().map(|p| p.display().to_string())).collect::<Vec<_>>().join(", ")),
        ],
        chart_svg: "depth_chart.svg".into(),
        chart_png: "depth_chart.png".into(),
        rows,
        thumbs,
        files: vec![
            (layer_name, "the floating windows (annotate layer) the after pictures compose".into()),
            ("detection.json".into(), "per frame and side: d_min, mask depth, violating prims".into()),
            ("masks_2d.csv".into(), "the masks as 2D edges in pixels, for post".into()),
            ("masks_2d.json".into(), "the same, as JSON".into()),
            ("depth_chart.png".into(), "the depth chart as PNG".into()),
            ("preview_anaglyph.png".into(), format!("frame {} at full resolution, with the masks", fmt_frame(rv.rigs[key].time))),
            ("preview_left.png".into(), "its left eye".into()),
            ("preview_right.png".into(), "its right eye".into()),
        ],
        render_width: rv.res.width,
        units: units(rv.scene.stage.meters_per_unit),
    };
    let index = out.join("index.html");
    write_atomic(&index, report::html(&page).as_bytes()).map_err(err)?;
    if !a.shot.quiet {
        println!(
            "usdstereo: wrote {} ({} frames {}..{}, {} violating, camera {}) in {:.1} s",
            index.display(),
            n,
            fmt_frame(frames[0]),
            fmt_frame(*frames.last().unwrap()),
            violating.len(),
            rv.scene.rig.anchor_path(),
            t0.elapsed().as_secs_f64()
        );
    }
    super::print_composition_summary(&a.shot, &rv.scene.stage.composition);
    rv.report_timings(&a.shot, t0)?;
    Ok(EXIT_OK)
}

/// `annotate --export-2d`: the masks as 2D edges (see [`export`]).
pub fn export_2d(bridge: &mut Bridge, path: &Path, stage: &Path, width: Option<u32>, scene: &Scene, rigs: &[StereoRig], left: &[Option<f64>], right: &[Option<f64>]) -> Result<Vec<PathBuf>, CliError> {
    export::export_paths(path).map_err(err)?;
    let settings = bridge.render_settings(stage)?;
    let res = Resolution::choose(&settings, width, &rigs[0].left.camera).map_err(|e| usage(format!("{}: {e}", stage.display())))?;
    let edges = export::edges(rigs, left, right, &res);
    export::write(path, &edges, &res, &stage.to_string_lossy(), scene.rig.anchor_path()).map_err(err)
}
