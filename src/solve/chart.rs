//! The rig chart: the budget band and the parallax of both bracket ends
//! over the shot, before and after the solve (top), and the interaxial
//! before, after and its per-frame maximum (bottom). One plotters drawing
//! function draws the PNG and the SVG, with the shipped font
//! ([`crate::picture`]).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::SolvedFrame;
use crate::picture::{self, Raster};
use crate::bridge::BridgeError;
use crate::review::report::Figure;
use crate::review::session::Review;
use crate::review::{write_atomic, write_png, Image};
use crate::rig::RigError;

const WIDTH: u32 = 1200;
const HEIGHT: u32 = 800;
const INK: RGBColor = RGBColor(40, 40, 48);
const BAND: RGBColor = RGBColor(198, 226, 200);
const NEAR: RGBColor = RGBColor(230, 85, 13);
const FAR: RGBColor = RGBColor(49, 130, 189);
const T_MAX: RGBColor = RGBColor(160, 160, 168);

/// One series: per frame an optional value.
fn line<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::cartesian::Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>, points: Vec<Option<(f64, f64)>>, c: RGBColor, dashed: bool) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    // Runs of consecutive frames with a value are drawn as one path.
    for run in points.split(|p| p.is_none()) {
        let pts: Vec<(f64, f64)> = run.iter().flatten().copied().collect();
        if pts.len() == 1 {
            area.draw(&Circle::new(pts[0], 2, c.filled()))?;
        } else if dashed {
            area.draw(&plotters::element::DashedPathElement::new(pts, 6, 4, c.stroke_width(2)))?;
        } else {
            area.draw(&PathElement::new(pts, c.stroke_width(2)))?;
        }
    }
    Ok(())
}

/// Draws the chart on a [`WIDTH`] x [`HEIGHT`] area.
pub fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, f: &[SolvedFrame], max_interaxial: f64, render_width: u32) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (x0, x1) = (f[0].frame, f[f.len() - 1].frame.max(f[0].frame + 1.0));
    let pct = |fr: &SolvedFrame, p: f64| 100.0 * p / fr.screen_width;
    let before: Vec<Option<(f64, f64)>> = f.iter().map(|fr| fr.parallax_at(fr.bracket_before, fr.interaxial_before, fr.convergence_before)).collect();
    let after: Vec<Option<(f64, f64)>> = f.iter().map(|fr| fr.parallax_at(fr.bracket_after, fr.interaxial_after, fr.convergence_after)).collect();
    let mut lo = f.iter().map(|fr| -pct(fr, fr.budget.negative)).fold(0.0, f64::min);
    let mut hi = f.iter().map(|fr| pct(fr, fr.budget.positive)).fold(0.0, f64::max);
    for (fr, v) in f.iter().cycle().zip(before.iter().chain(after.iter())) {
        if let Some((n, far)) = v {
            lo = lo.min(pct(fr, *n));
            hi = hi.max(pct(fr, *far));
        }
    }
    let pad = 0.08 * (hi - lo).max(1e-6);
    let (lo, hi) = ((lo - pad).max(-50.0), (hi + pad).min(50.0));
    let (top, bottom) = root.split_vertically(520);
    top.draw(&Text::new(title, (96, 12), picture::text_style(16.0, INK)))?;
    let mut chart = ChartBuilder::on(&top)
        .margin(16)
        .margin_top(64)
        .x_label_area_size(28)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, lo..hi)?;
    let px = render_width;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(TRANSPARENT)
        .y_desc(format!("parallax, % of screen width ({px} px = 100%)"))
        .label_style(picture::text_style(11.0, INK))
        .axis_desc_style(picture::text_style(12.0, INK))
        .draw()?;
    let band: Vec<(f64, f64)> = f.iter().map(|fr| (fr.frame, pct(fr, fr.budget.positive))).chain(f.iter().rev().map(|fr| (fr.frame, -pct(fr, fr.budget.negative)))).collect();
    chart.draw_series(std::iter::once(Polygon::new(band, BAND.filled())))?;
    chart.draw_series(std::iter::once(PathElement::new(vec![(x0, 0.0), (x1, 0.0)], INK.stroke_width(1))))?;
    let area = chart.plotting_area();
    let pick = |v: &[Option<(f64, f64)>], far: bool| -> Vec<Option<(f64, f64)>> { f.iter().zip(v).map(|(fr, p)| p.map(|(n, fa)| (fr.frame, pct(fr, if far { fa } else { n })))).collect() };
    line(area, pick(&before, true), FAR, true)?;
    line(area, pick(&before, false), NEAR, true)?;
    line(area, pick(&after, true), FAR, false)?;
    line(area, pick(&after, false), NEAR, false)?;
    let legend = [("budget band", BAND, false), ("far end, before (dashed) / after", FAR, false), ("near end, before (dashed) / after", NEAR, false)];
    let mut x = 96;
    for (name, c, _) in legend.iter() {
        let y = 48;
        top.draw(&Rectangle::new([(x, y - 6), (x + 20, y + 4)], c.filled()))?;
        top.draw(&Text::new(*name, (x + 26, y - 7), picture::text_style(11.0, INK)))?;
        x += 26 + 8 * name.len() as i32 + 24;
    }

    let t_hi = f.iter().flat_map(|fr| [fr.interaxial_before, fr.interaxial_after, fr.t_max.min(max_interaxial)]).fold(0.0, f64::max) * 1.1;
    let mut lower = ChartBuilder::on(&bottom)
        .margin(16)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, 0.0..t_hi.max(1e-9))?;
    lower
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(TRANSPARENT)
        .x_desc("frame")
        .y_desc("interaxial, scene units")
        .label_style(picture::text_style(11.0, INK))
        .axis_desc_style(picture::text_style(12.0, INK))
        .draw()?;
    let area = lower.plotting_area();
    line(area, f.iter().map(|fr| Some((fr.frame, fr.t_max.min(max_interaxial)))).collect(), T_MAX, true)?;
    line(area, f.iter().map(|fr| Some((fr.frame, fr.interaxial_before))).collect(), INK, true)?;
    line(area, f.iter().map(|fr| Some((fr.frame, fr.interaxial_after))).collect(), INK, false)?;
    bottom.draw(&Text::new("interaxial before (dashed), after (solid); grey: per-frame maximum", (100, 8), picture::text_style(11.0, INK)))?;
    root.present()
}

/// Writes the chart as PNG or SVG by `path`'s extension.
pub fn write(path: &Path, title: &str, frames: &[SolvedFrame], max_interaxial: f64, render_width: u32) -> Result<(), String> {
    const IN_MEMORY: &str = "drawing the rig chart in memory with the shipped font";
    if path.extension().and_then(|e| e.to_str()) == Some("svg") {
        let mut body = String::new();
        {
            let root = SVGBackend::with_string(&mut body, (WIDTH, HEIGHT)).into_drawing_area();
            draw(&root, title, frames, max_interaxial, render_width).expect(IN_MEMORY);
        }
        write_atomic(path, picture::standalone_svg(&body).as_bytes())
    } else {
        let mut image = Image::new(WIDTH, HEIGHT, [255; 3]);
        {
            let root = Raster::new(&mut image.rgb, WIDTH, HEIGHT).into_drawing_area();
            draw(&root, title, frames, max_interaxial, render_width).expect(IN_MEMORY);
        }
        write_png(path, &image)
    }
}

/// Why the report's rig chart cannot be drawn.
#[derive(Debug, thiserror::Error)]
pub enum RigChartError {
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    #[error("{stage}: {source}")]
    Rig { stage: String, source: RigError },
    #[error("{layer}: the rig layer covers other frames than the shot's")]
    Frames { layer: String },
    #[error("{0}")]
    Write(String),
}

/// With a `usdstereo rig` layer among `layers` (composed in `rv`): the rig
/// chart (budget band, parallax of both bracket ends before and after the
/// solve, the interaxial) written as `rig_solve.png` and `.svg` into
/// `folder`, for the report page. The "before" rig is the shot's own, read
/// again without the layers (the rig only, no geometry); the brackets are
/// measured on the one composed scene. `None` without a rig layer.
pub fn report_charts(rv: &mut Review, layers: &[PathBuf], folder: &Path) -> Result<Option<Figure>, RigChartError> {
    for layer in layers {
        let (data, _) = rv.shot.bridge.layer_info(layer)?;
        let record = &data["usdstereo"];
        if record["command"].as_str() != Some("rig") {
            continue;
        }
        let base = rv.shot.bridge.read_rig_only(&rv.shot.options.request())?;
        let stage = rv.shot.stage().display().to_string();
        let before = crate::rig::build_rigs(&base.rig, &base.frames, &rv.shot.options.screen).map_err(|source| RigChartError::Rig { stage, source })?;
        let after = rv.rigs();
        if before.len() != after.len() {
            return Err(RigChartError::Frames { layer: layer.display().to_string() });
        }
        let spec = |key: &str| record[key].as_str().and_then(|s| s.parse::<super::budget::BudgetSpec>().ok());
        let budgets = super::frame_budgets(after, spec("positiveBudget"), spec("negativeBudget"), rv.res.width);
        let cap = record["maxInteraxial"].as_f64().unwrap_or(f64::INFINITY);
        let rate = record["easeRate"].as_f64().unwrap_or(super::DEFAULT_EASE_RATE);
        let frames = super::compare(&rv.shot.scene, rv.counted(), &before, after, &budgets, cap, rate);
        let title = format!("{}: the rig solve, before and after ({})", rv.shot.stem(), rv.shot.camera());
        for ext in ["png", "svg"] {
            write(&folder.join(format!("rig_solve.{ext}")), &title, &frames, cap, rv.res.width).map_err(RigChartError::Write)?;
        }
        return Ok(Some(Figure {
            heading: "Rig solve".into(),
            svg: "rig_solve.svg".into(),
            png: "rig_solve.png".into(),
            caption: format!("The budget band and the parallax of the nearest and farthest depth in view, before ({}) and after ({}) the solve, and the interaxial.", base.rig.anchor_path(), layer.display()),
        }));
    }
    Ok(None)
}
