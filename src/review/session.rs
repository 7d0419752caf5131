//! Review's pipeline: a loaded [`Shot`] → its detection → the pictures.
//!
//! The shot is read **once**, with the layers the reviewer composes over it
//! (`--layer`: a city, an earlier annotate layer), and detection runs on that
//! same composed stage, so the masks answer for everything the pictures
//! show. The floating windows are then drawn as the very quads the annotate
//! layer authors ([`crate::annotate::layer::mask_quads`]), added to the
//! scene in-process rather than read back through pxr; an annotate layer
//! composed with `--layer` is drawn from what pxr read of it.
//!
//! "Before" pictures hide every floating-window mesh; "after" pictures draw
//! them all.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{DAffine3, Vec3};
use rayon::prelude::*;

use super::anaglyph::{anaglyph, contact_sheet, side_by_side, Tile};
use super::chart::{self, ChartData, ChartFrame};
use super::render::{render_pair, render_pair_stages, RenderInput};
use super::report::{self, Page, Row, Thumbs};
use super::{export, write_atomic, write_png, Resolution};
use crate::annotate::{self, layer::mask_quads, AnnotateOptions, Annotation, DetectionReport};
use crate::bridge::BridgeError;
use crate::detect::{self, FrameResult};
use crate::frustum::Side;
use crate::rig::{Num, StereoRig};
use crate::scene::{fmt_frame, Mesh, Placement, Track};
use crate::shot::Shot;
use crate::window::MaskMode;

/// Why review pictures could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    /// A file could not be written, or the resolution is impossible (the
    /// message names the file or the stage).
    #[error("{0}")]
    Output(String),
}

/// How the floating windows are placed and what resolution to render at.
#[derive(Clone, Debug)]
pub struct ReviewOptions {
    pub mask_mode: MaskMode,
    pub ease_rate: f64,
    /// `--width`; `None`: the stage's RenderSettings, else 1920.
    pub width: Option<u32>,
    /// Draw this run's floating windows (and write their annotate layer
    /// into `folder`).
    pub masks: bool,
    /// The output folder (exists).
    pub folder: PathBuf,
}

/// A shot detected and ready to be drawn.
pub struct Review {
    pub shot: Shot,
    pub annotation: Annotation,
    pub res: Resolution,
    /// Per placement of `shot.scene` after [`Review::prepare`]: a
    /// floating-window mesh (hidden in "before" pictures).
    pub is_mask: Vec<bool>,
    /// The annotate layer written into the folder, with `masks`.
    pub annotate_layer: Option<PathBuf>,
    pub detect_seconds: f64,
    /// The render's own review options.
    pub options: ReviewOptions,
}

fn output_error(path: &Path, e: impl std::fmt::Display) -> ReviewError {
    ReviewError::Output(format!("{}: {e}", path.display()))
}

impl Review {
    /// Detects on `shot`, places the masks, and adds the floating windows to
    /// the scene for drawing (after detection, so they never count).
    pub fn prepare(mut shot: Shot, options: ReviewOptions) -> Result<Review, ReviewError> {
        let t_detect = Instant::now();
        let annotate_options = AnnotateOptions { mask_mode: options.mask_mode, ease_rate: options.ease_rate, guides: false };
        let annotation = Annotation::of(&shot, &annotate_options, &|| {});
        let detect_seconds = t_detect.elapsed().as_secs_f64();
        let settings = shot.bridge.render_settings(&shot.options.stage)?;
        let res = Resolution::choose(&settings, options.width, &shot.rigs[0].left.camera).map_err(|e| output_error(shot.stage(), e))?;
        let counted = shot.scene.placements.len();
        let mut annotate_layer = None;
        if options.masks {
            let path = options.folder.join(format!("{}.stereo.usda", shot.stem()));
            let path = std::path::absolute(&path).unwrap_or(path);
            let layer = annotate::build_layer(&shot.options, &shot.scene, &shot.rigs, &annotation, &annotate_options);
            shot.bridge.write_layer(&path, &layer)?;
            annotate_layer = Some(path);
            for side in [Side::Left, Side::Right] {
                add_mask(&mut shot, side, annotation.masks.side(side));
            }
        } else {
            // The floating windows of an annotate layer composed with --layer.
            let generated = std::mem::take(&mut shot.generated);
            shot.scene.placements.extend(generated);
        }
        let is_mask = (0..shot.scene.placements.len()).map(|i| i >= counted).collect();
        Ok(Review { shot, annotation, res, is_mask, annotate_layer, detect_seconds, options })
    }

    pub fn rigs(&self) -> &[StereoRig] {
        &self.shot.rigs
    }

    /// What a render draws: `masks` false hides the floating windows.
    pub fn input<'a>(&'a self, masks: bool, no_hidden: &'a [bool]) -> RenderInput<'a> {
        RenderInput { scene: &self.shot.scene, colors: &self.shot.colors, hidden: if masks { no_hidden } else { &self.is_mask } }
    }

    /// A resolution of `width` pixels with the render's aspect.
    pub fn scaled_to(&self, width: u32) -> Resolution {
        let aspect = self.res.height as f64 / self.res.width as f64;
        Resolution { width, height: ((width as f64 * aspect).round() as u32).max(1), pixel_aspect: self.res.pixel_aspect }
    }

    /// The placements detection counts: the floating windows come after
    /// them.
    pub fn counted(&self) -> usize {
        self.is_mask.iter().position(|m| *m).unwrap_or(self.is_mask.len())
    }

    pub fn mask_count(&self) -> usize {
        self.is_mask.iter().filter(|m| **m).count()
    }
}

/// Adds one side's floating window as the quads the layer authors: points
/// in the anchor's space per frame, placed by the anchor's world transform.
fn add_mask(shot: &mut Shot, side: Side, depths: &[Option<f64>]) {
    let quads = mask_quads(side, depths, &shot.rigs);
    let points: Vec<Vec<Vec3>> = quads.iter().map(|(q, _)| q.iter().map(|p| p.as_vec3()).collect()).collect();
    let anchor_to_world: Vec<DAffine3> = shot.rigs.iter().map(|r| r.rig_to_world * r.rig_to_anchor().inverse()).collect();
    let name = match side {
        Side::Left => "Left",
        Side::Right => "Right",
    };
    let label = format!("{}{name}", crate::shot::floating_window_prefix(shot.camera()));
    let mesh = Mesh::from_triangles(label.clone(), Track::per_frame(points), vec![[0, 1, 2], [0, 2, 3]]).expect("mask quads are finite and of 4 points on every frame");
    shot.scene.meshes.push(mesh);
    shot.colors.push([0.0; 3]);
    shot.scene.placements.push(Placement {
        label,
        mesh: (shot.scene.meshes.len() - 1) as u32,
        local_to_world: Track::per_frame(anchor_to_world),
        visibility: Some(quads.iter().map(|(_, shows)| *shows).collect()),
    });
}

/// `L`, `R`, `L+R` or empty: the sides that violate on a frame.
pub fn violation_sides(r: &FrameResult) -> String {
    match (r.left.d_min.is_some(), r.right.d_min.is_some()) {
        (true, true) => "L+R".into(),
        (true, false) => "L".into(),
        (false, true) => "R".into(),
        _ => String::new(),
    }
}

/// The unit names of the chart and page for a stage's `metersPerUnit`.
pub fn units(meters_per_unit: f64) -> String {
    if (meters_per_unit - 0.01).abs() < 1e-12 {
        "scene units (cm)".into()
    } else if (meters_per_unit - 1.0).abs() < 1e-12 {
        "scene units (m)".into()
    } else {
        format!("scene units (1 = {meters_per_unit} m)")
    }
}

/// What `usdstereo preview` draws.
#[derive(Clone, Copy, Debug)]
pub struct PreviewOptions {
    pub supersample: u32,
    /// For a frame range: one contact sheet of this thumbnail width instead
    /// of a PNG sequence.
    pub contact_sheet: Option<u32>,
}

/// Renders each frame's eyes, anaglyph and side-by-side (or one contact
/// sheet) into the folder; returns the files written.
pub fn preview(rv: &Review, options: &PreviewOptions) -> Result<Vec<PathBuf>, ReviewError> {
    let out = &rv.options.folder;
    let no_hidden: Vec<bool> = vec![false; rv.is_mask.len()];
    let input = rv.input(true, &no_hidden);
    let rigs = rv.rigs();
    // Locals, not `rv`, cross into the parallel closures (the bridge in the
    // shot is not Sync).
    let (results, full) = (&rv.annotation.results, rv.res);
    let placements = rv.shot.scene.placements.len();
    let n = rigs.len();
    let single = n == 1;
    let err = ReviewError::Output;
    match options.contact_sheet {
        Some(thumb) if !single => {
            let res = rv.scaled_to(thumb);
            let tiles: Vec<Tile> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let (l, r) = render_pair(&input, i, &rigs[i], &res, 2);
                    let sides = violation_sides(&results[i]);
                    let label = if sides.is_empty() { fmt_frame(rigs[i].time) } else { format!("{} {}", fmt_frame(rigs[i].time), sides) };
                    Tile { image: anaglyph(&l.image, &r.image), label, flagged: !sides.is_empty() }
                })
                .collect();
            let columns = (n as f64).sqrt().ceil().max(4.0) as usize;
            let path = out.join("contact_sheet.png");
            write_png(&path, &contact_sheet(&tiles, columns.min(8))).map_err(err)?;
            Ok(vec![path])
        }
        _ => {
            let names = |i: usize, kind: &str| {
                if single { out.join(format!("{kind}.png")) } else { out.join(format!("{kind}.{}.png", fmt_frame(rigs[i].time))) }
            };
            let files: Vec<Vec<PathBuf>> = (0..n)
                .into_par_iter()
                .map(|i| -> Result<Vec<PathBuf>, String> {
                    let (l, r) = render_pair_stages(&input, i, &rigs[i], &full, options.supersample, &[placements]).remove(0);
                    let (anaglyph, side_by_side) = (anaglyph(&l, &r), side_by_side(&l, &r));
                    let pictures = [("left", &l), ("right", &r), ("anaglyph", &anaglyph), ("side_by_side", &side_by_side)];
                    pictures
                        .par_iter()
                        .map(|(kind, img)| -> Result<PathBuf, String> {
                            let p = names(i, kind);
                            write_png(&p, img)?;
                            Ok(p)
                        })
                        .collect()
                })
                .collect::<Result<_, _>>()
                .map_err(err)?;
            Ok(files.into_iter().flatten().collect())
        }
    }
}

/// What `usdstereo report` draws.
#[derive(Clone, Copy, Debug)]
pub struct ReportOptions {
    pub supersample: u32,
    /// Stereoscopic frustum filling factor drawn as sff·z_MPP.
    pub sff: f64,
    /// Width of the before/after thumbnails.
    pub thumb_width: u32,
    /// Width of the renders the farthest visible depth is read from.
    pub depth_width: u32,
}

/// What a report folder holds, for the command's summary line.
#[derive(Clone, Debug)]
pub struct ReportWritten {
    pub index: PathBuf,
    pub violating_frames: usize,
}

/// The depth chart's frames: per frame, the nearest (exact clip) and
/// farthest (z-buffer) visible depth before the masks, with the masks.
fn chart_frames(rv: &Review, depth_width: u32) -> Vec<ChartFrame> {
    let no_hidden: Vec<bool> = vec![false; rv.is_mask.len()];
    let before = rv.input(false, &no_hidden);
    let depth_res = rv.scaled_to(depth_width);
    // The index covers the counted placements only: the floating windows
    // come after them and are never part of what is "visible" here.
    let index = detect::DetectIndex::new(&rv.shot.scene);
    let rigs = rv.rigs();
    let counted = rv.counted();
    let (scene, annotation) = (&rv.shot.scene, &rv.annotation);
    (0..rigs.len())
        .into_par_iter()
        .map(|i| {
            let rig = &rigs[i];
            let nearest = detect::nearest_in_view(scene, &index, counted, i, rig);
            let (l, r) = render_pair(&before, i, rig, &depth_res, 1);
            let far = [l.depth_range(), r.depth_range()].into_iter().flatten().map(|x| x.1).reduce(f64::max);
            let farthest = match (far, nearest) {
                (Some(f), Some(n)) => Some(f.max(n)),
                (f, n) => f.or(n),
            };
            let v = &annotation.results[i];
            ChartFrame::new(rig, nearest, farthest, (annotation.masks.left[i], annotation.masks.right[i]), (v.left.d_min.is_some(), v.right.d_min.is_some()))
        })
        .collect()
}

/// Writes the report folder: chart, thumbnails, preview, detection, 2D
/// export and `index.html`.
pub fn report(rv: &Review, options: &ReportOptions, extra_layers: &[PathBuf], figure: &Option<report::Figure>) -> Result<ReportWritten, ReviewError> {
    let out = &rv.options.folder;
    let err = ReviewError::Output;
    let rigs = rv.rigs();
    let scene = &rv.shot.scene;
    let n = rigs.len();
    let no_hidden: Vec<bool> = vec![false; rv.is_mask.len()];
    let after_input = rv.input(true, &no_hidden);
    let (counted, placements) = (rv.counted(), scene.placements.len());

    let frames = chart_frames(rv, options.depth_width);
    let stem = rv.shot.stem();
    let data = ChartData {
        title: format!("{stem}: depth and parallax per frame ({})", rv.shot.camera()),
        frames: frames.clone(),
        sff: options.sff,
        render_width: rv.res.width,
        units: units(scene.stage.meters_per_unit),
    };
    write_atomic(&out.join("depth_chart.svg"), chart::svg(&data).as_bytes()).map_err(err)?;
    write_png(&out.join("depth_chart.png"), &chart::png(&data)).map_err(err)?;

    // Before/after thumbnails of the violating frames.
    let thumbs_dir = out.join("thumbs");
    std::fs::create_dir_all(&thumbs_dir).map_err(|e| output_error(&thumbs_dir, e))?;
    let thumb_res = rv.scaled_to(options.thumb_width);
    let results = &rv.annotation.results;
    let violating: Vec<usize> = (0..n).filter(|&i| !violation_sides(&results[i]).is_empty()).collect();
    let thumbs: Vec<Thumbs> = violating
        .par_iter()
        .map(|&i| -> Result<Thumbs, String> {
            let f = fmt_frame(rigs[i].time);
            let mut paths = vec![];
            // "Before" is the z-buffer before the floating windows (the last
            // placements) are drawn, "after" the same one with them.
            let pictures = render_pair_stages(&after_input, i, &rigs[i], &thumb_res, 2, &[counted, placements]);
            for (label, (l, r)) in ["before", "after"].into_iter().zip(pictures) {
                let rel = format!("thumbs/{f}_{label}.png");
                write_png(&out.join(&rel), &anaglyph(&l, &r))?;
                paths.push(rel);
            }
            let v = &results[i];
            let sides = match (v.left.d_min.is_some(), v.right.d_min.is_some()) {
                (true, true) => "left and right windows",
                (true, false) => "left window",
                _ => "right window",
            };
            Ok(Thumbs { frame: rigs[i].time, before: paths[0].clone(), after: paths[1].clone(), width: thumb_res.width, height: thumb_res.height, sides: sides.into() })
        })
        .collect::<Result<_, _>>()
        .map_err(err)?;

    // A full-size preview of the first violating frame (or the first frame).
    let key = violating.first().copied().unwrap_or(0);
    let (l, r) = render_pair_stages(&after_input, key, &rigs[key], &rv.res, options.supersample, &[placements]).remove(0);
    let previews = [("preview_left.png", &l), ("preview_right.png", &r), ("preview_anaglyph.png", &anaglyph(&l, &r))];
    previews.par_iter().try_for_each(|(name, image)| write_png(&out.join(name), image)).map_err(err)?;

    // Numbers: the detection report and the 2D export.
    let detection = serde_json::to_value(DetectionReport::new(scene, rigs, &rv.annotation)).expect("the detection report serialises");
    crate::output::write_json(&out.join("detection.json"), &detection).map_err(|e| ReviewError::Output(e.to_string()))?;
    let edges = export::edges(rigs, &rv.annotation.masks.left, &rv.annotation.masks.right, &rv.res);
    export::write(&out.join("masks_2d"), &edges, &rv.res, &rv.shot.stage().to_string_lossy(), rv.shot.camera()).map_err(err)?;

    let rows: Vec<Row> = frames
        .iter()
        .zip(results)
        .map(|(c, r)| Row {
            chart: c.clone(),
            left_prims: annotate::violating_prims(scene, &r.left),
            right_prims: annotate::violating_prims(scene, &r.right),
            left_d_min: r.left.d_min,
            right_d_min: r.right.d_min,
        })
        .collect();
    let layer_name = rv.annotate_layer.as_ref().and_then(|p| p.file_name()).map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let rig0 = &rigs[0];
    let first = scene.frames[0];
    let last = scene.frames[scene.frames.len() - 1];
    let page = Page {
        title: format!("Stereo review: {stem}"),
        stage: rv.shot.stage().display().to_string(),
        camera: rv.shot.camera().to_string(),
        facts: vec![
            ("frames".into(), format!("{}..{} ({} frames)", fmt_frame(first), fmt_frame(last), n)),
            ("render resolution".into(), format!("{} x {} px", rv.res.width, rv.res.height)),
            ("convergence mode".into(), rig0.mode.token().into()),
            ("screen".into(), format!("{} m wide, positive parallax budget {} m", Num(rig0.screen_width), Num(rig0.max_positive_parallax))),
            ("mask mode".into(), rv.options.mask_mode.name().into()),
            ("sff".into(), format!("{}", options.sff)),
            ("left window".into(), format!("{} violating frames", rv.annotation.violating_frames(Side::Left))),
            ("right window".into(), format!("{} violating frames", rv.annotation.violating_frames(Side::Right))),
            ("composition".into(), scene.stage.composition.summary().map(|s| s.trim_start_matches("composition: ").to_string()).unwrap_or_else(|| "clean".into())),
            ("layers composed".into(), std::iter::once(layer_name.clone()).chain(extra_layers.iter().map(|p| p.display().to_string())).collect::<Vec<_>>().join(", ")),
        ],
        chart_svg: "depth_chart.svg".into(),
        chart_png: "depth_chart.png".into(),
        figures: figure.iter().cloned().collect(),
        rows,
        thumbs,
        files: vec![
            (layer_name, "the floating windows (annotate layer) the after pictures compose".into()),
            ("detection.json".into(), "per frame and side: d_min, mask depth, violating prims".into()),
            ("masks_2d.csv".into(), "the masks as 2D edges in pixels, for post".into()),
            ("masks_2d.json".into(), "the same, as JSON".into()),
            ("depth_chart.png".into(), "the depth chart as PNG".into()),
            ("preview_anaglyph.png".into(), format!("frame {} at full resolution, with the masks", fmt_frame(rigs[key].time))),
            ("preview_left.png".into(), "its left eye".into()),
            ("preview_right.png".into(), "its right eye".into()),
        ],
        render_width: rv.res.width,
        units: units(scene.stage.meters_per_unit),
    };
    let index = out.join("index.html");
    write_atomic(&index, report::html(&page).as_bytes()).map_err(err)?;
    Ok(ReportWritten { index, violating_frames: violating.len() })
}

/// `annotate --export-2d`: the masks as 2D edges at the stage's render
/// resolution (or `width`); returns the files written.
pub fn export_2d(shot: &mut Shot, path: &Path, width: Option<u32>, annotation: &Annotation) -> Result<Vec<PathBuf>, ReviewError> {
    export::export_paths(path).map_err(ReviewError::Output)?;
    let settings = shot.bridge.render_settings(&shot.options.stage)?;
    let res = Resolution::choose(&settings, width, &shot.rigs[0].left.camera).map_err(|e| output_error(shot.stage(), e))?;
    let edges = export::edges(&shot.rigs, &annotation.masks.left, &annotation.masks.right, &res);
    export::write(path, &edges, &res, &shot.stage().to_string_lossy(), shot.camera()).map_err(ReviewError::Output)
}
