//! The depth chart of a shot, as SVG and PNG: one plotters drawing function,
//! generic over the back end, draws both, with the shipped font
//! ([`crate::picture`]), so the two look the same.
//!
//! Top panel, per frame, on a logarithmic depth axis (scene units): the
//! nearest and farthest visible scene depth, the convergence distance,
//! z_MPP and sff·z_MPP, and the left and right mask depths. Bottom panel: the
//! same frames in screen parallax, `P(Z)/Ws` in % of the screen width (left
//! axis) and in pixels at the render width (right axis), with the positive
//! budget (and the negative one, when authored). Frames that violate are
//! shaded in both panels.

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::coord::Shift;
use plotters::chart::MeshStyle;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::picture::{self, Raster};

use crate::rig::StereoRig;

/// One frame of the chart.
#[derive(Clone, Debug, PartialEq)]
pub struct ChartFrame {
    pub frame: f64,
    /// Nearest and farthest depth of visible scene geometry (either eye).
    pub nearest: Option<f64>,
    pub farthest: Option<f64>,
    pub convergence: f64,
    pub z_mpp: f64,
    pub left_mask: Option<f64>,
    pub right_mask: Option<f64>,
    pub violates_left: bool,
    pub violates_right: bool,
    /// Parallax in % of the screen width of a depth on this frame.
    pub k_t: f64,
    pub budget_positive_pct: f64,
    pub budget_negative_pct: Option<f64>,
}

impl ChartFrame {
    pub fn new(rig: &StereoRig, nearest: Option<f64>, farthest: Option<f64>, masks: (Option<f64>, Option<f64>), violates: (bool, bool)) -> ChartFrame {
        ChartFrame {
            frame: rig.time,
            nearest,
            farthest,
            convergence: rig.convergence,
            z_mpp: rig.max_parallax_distance(),
            left_mask: masks.0,
            right_mask: masks.1,
            violates_left: violates.0,
            violates_right: violates.1,
            k_t: rig.k * rig.interaxial,
            budget_positive_pct: 100.0 * rig.max_positive_parallax / rig.screen_width,
            budget_negative_pct: rig.max_negative_parallax.map(|m| -100.0 * m / rig.screen_width),
        }
    }

    /// `P(z)/Ws` in percent (`P = k t (1/C − 1/z) Ws`).
    pub fn parallax_pct(&self, z: f64) -> f64 {
        100.0 * self.k_t * (1.0 / self.convergence - 1.0 / z)
    }

    pub fn violates(&self) -> bool {
        self.violates_left || self.violates_right
    }
}

/// Everything the chart shows.
#[derive(Clone, Debug)]
pub struct ChartData {
    pub title: String,
    pub frames: Vec<ChartFrame>,
    pub sff: f64,
    pub render_width: u32,
    /// e.g. "scene units (1 = 0.01 m)".
    pub units: String,
}

type Rgb = [u8; 3];

// ---------------------------------------------------------------- layout

pub const WIDTH: f64 = 1200.0;
pub const HEIGHT: f64 = 860.0;

/// The plotting rectangles, in pixels (right and bottom exclusive, as
/// plotters' drawing areas): the depth panel above the parallax panel; the
/// margins left and right hold the axes' labels.
const LEFT: i32 = 96;
const RIGHT: i32 = 1104;
const DEPTH_TOP: i32 = 118;
const DEPTH_BOTTOM: i32 = 520;
const PARALLAX_TOP: i32 = 580;
const PARALLAX_BOTTOM: i32 = 800;

/// How far above a text's baseline its top is, in em, for plotters' top
/// anchor (its SVG back end writes `dy="0.76em"`).
const TOP_ABOVE_BASELINE_EM: f64 = 0.76;

const INK: Rgb = [40, 40, 48];
const GRID: Rgb = [225, 225, 230];
const ZERO_LINE: Rgb = [150, 150, 155];
const BAND: Rgb = [244, 166, 166];
/// The violating frames' shading is [`BAND`] at this opacity over white.
const BAND_OPACITY: f64 = 0.45;
pub const C_NEAR: Rgb = [230, 85, 13];
pub const C_FAR: Rgb = [49, 130, 189];
pub const C_CONV: Rgb = [49, 163, 84];
pub const C_ZMPP: Rgb = [117, 107, 177];
pub const C_SFF: Rgb = [188, 128, 189];
pub const C_LEFT: Rgb = [217, 95, 2];
pub const C_RIGHT: Rgb = [27, 158, 119];
const C_BUDGET: Rgb = [200, 30, 30];
/// Series lines and the mask markers' half-size, pixels.
const LINE_WIDTH: u32 = 2;
const MARKER: i32 = 5;
const DOT: u32 = 3;
/// Dashes of the dashed series (sff·z_MPP, the budgets): length and gap, px.
const DASH: (u32, u32) = (6, 4);

fn color(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Tick values 1-2-5 per decade in [lo, hi].
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let mut out = vec![];
    let mut e = lo.log10().floor() as i32;
    while 10f64.powi(e) <= hi * 1.0001 {
        for m in [1.0, 2.0, 5.0] {
            let v = m * 10f64.powi(e);
            if v >= lo * 0.9999 && v <= hi * 1.0001 {
                out.push(v);
            }
        }
        e += 1;
    }
    out
}

fn nice_step(span: f64, count: f64) -> f64 {
    let raw = span / count;
    let p = 10f64.powf(raw.log10().floor());
    for m in [1.0, 2.0, 2.5, 5.0, 10.0] {
        if m * p >= raw {
            return m * p;
        }
    }
    10.0 * p
}

/// Multiples of `step` in [lo, hi].
fn linear_ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let mut out = vec![];
    let mut v = (lo / step).ceil() * step;
    while v <= hi + 1e-9 * step.abs().max(1.0) {
        out.push(if v.abs() < 1e-12 * step { 0.0 } else { v });
        v += step;
    }
    out
}

/// A number for an axis label.
pub fn short(v: f64) -> String {
    if !v.is_finite() {
        return if v > 0.0 { "∞".into() } else { "-∞".into() };
    }
    let a = v.abs();
    let s = if a >= 1e8 || (a > 0.0 && a < 1e-3) {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    };
    if s.contains('.') && !s.contains('e') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

/// A linear axis with the ticks the chart chooses (plotters' own
/// `WithKeyPoints` over `f64` takes no label formatter).
#[derive(Clone)]
struct LinearAxis {
    range: std::ops::Range<f64>,
    ticks: Vec<f64>,
}

impl Ranged for LinearAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        RangedCoordf64::from(self.range.clone()).map(value, limit)
    }
    fn key_points<H: KeyPointHint>(&self, _hint: H) -> Vec<f64> {
        self.ticks.clone()
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.range.clone()
    }
}

/// The chart's scales: what a frame, a depth and a parallax map to in
/// pixels (the same mapping plotters draws with, to within its rounding to
/// whole pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Frames: each frame owns the column [frame − ½, frame + ½].
    pub frames: (f64, f64),
    /// Depth axis (logarithmic), scene units.
    pub depths: (f64, f64),
    /// Parallax axis, % of the screen width.
    pub parallaxes: (f64, f64),
}

impl Layout {
    pub fn of(data: &ChartData) -> Layout {
        let frames = &data.frames;
        let (f0, f1) = match (frames.first(), frames.last()) {
            (Some(a), Some(b)) => (a.frame, b.frame),
            _ => (0.0, 1.0),
        };
        let mut vals: Vec<f64> = vec![];
        for f in frames {
            vals.extend([f.nearest, f.farthest, f.left_mask, f.right_mask].into_iter().flatten());
            vals.extend([f.convergence, f.z_mpp, data.sff * f.z_mpp]);
        }
        vals.retain(|v| v.is_finite() && *v > 0.0);
        let (mut d_lo, mut d_hi) = vals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        if !d_lo.is_finite() {
            d_lo = 1.0;
            d_hi = 10.0;
        }
        d_lo /= 1.3;
        d_hi *= 1.3;
        if d_hi / d_lo < 10.0 {
            let mid = (d_hi * d_lo).sqrt();
            d_lo = mid / 3.2;
            d_hi = mid * 3.2;
        }
        let mut pv: Vec<f64> = vec![0.0];
        for f in frames {
            for z in [f.nearest, f.farthest, f.left_mask, f.right_mask].into_iter().flatten() {
                pv.push(f.parallax_pct(z));
            }
            pv.push(f.budget_positive_pct);
            pv.extend(f.budget_negative_pct);
        }
        pv.retain(|v| v.is_finite());
        let (mut p_lo, mut p_hi) = pv.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let pad = 0.08 * (p_hi - p_lo).max(0.1);
        p_lo -= pad;
        p_hi += pad;
        Layout { frames: (f0 - 0.5, f1 + 0.5), depths: (d_lo, d_hi), parallaxes: (p_lo, p_hi) }
    }

    /// The pixel column of a frame's centre.
    pub fn x(&self, frame: f64) -> f64 {
        LEFT as f64 + (frame - self.frames.0) / (self.frames.1 - self.frames.0) * (RIGHT - 1 - LEFT) as f64
    }

    /// The pixel row of a depth in the depth panel.
    pub fn depth_y(&self, depth: f64) -> f64 {
        let t = (depth.ln() - self.depths.0.ln()) / (self.depths.1.ln() - self.depths.0.ln());
        (DEPTH_BOTTOM - 1) as f64 - t * (DEPTH_BOTTOM - 1 - DEPTH_TOP) as f64
    }

    /// The pixel row of a parallax (% of the screen width) in the parallax
    /// panel.
    pub fn parallax_y(&self, pct: f64) -> f64 {
        let t = (pct - self.parallaxes.0) / (self.parallaxes.1 - self.parallaxes.0);
        (PARALLAX_BOTTOM - 1) as f64 - t * (PARALLAX_BOTTOM - 1 - PARALLAX_TOP) as f64
    }

    /// The rows of the depth panel and of the parallax panel.
    pub fn panel_rows() -> [(i32, i32); 2] {
        [(DEPTH_TOP, DEPTH_BOTTOM), (PARALLAX_TOP, PARALLAX_BOTTOM)]
    }

    fn frame_ticks(&self) -> Vec<f64> {
        let (f0, f1) = (self.frames.0 + 0.5, self.frames.1 - 0.5);
        linear_ticks(f0, f1, nice_step((f1 - f0).max(1.0), 12.0).max(1.0).round())
    }

    fn parallax_ticks(&self) -> Vec<f64> {
        let (lo, hi) = self.parallaxes;
        linear_ticks(lo, hi, nice_step(hi - lo, 6.0))
    }
}

// ---------------------------------------------------------------- drawing

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Text with its baseline at `(x, baseline)` in pixels, `em` px per em.
fn label<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, text: &str, (x, baseline): (i32, i32), em: f64, c: Rgb, h: HPos) -> DrawResult<DB> {
    let top = baseline - (TOP_ABOVE_BASELINE_EM * em).round() as i32;
    root.draw(&Text::new(text.to_string(), (x, top), picture::text_style(em, color(c)).pos(Pos::new(h, VPos::Top))))
}

/// A mask marker: a triangle pointing right (left mask) or left (right mask).
fn triangle(pointing_right: bool, c: Rgb) -> Polygon<(i32, i32)> {
    let s = if pointing_right { 1 } else { -1 };
    Polygon::new(vec![(s * MARKER, 0), (-s * MARKER, -MARKER), (-s * MARKER, MARKER)], color(c).filled())
}

/// One series: lines through the frames that have a value, broken where a
/// value is missing; a frame alone between gaps is a dot.
fn series<DB: DrawingBackend, CT: CoordTranslate<From = (f64, f64)>>(area: &DrawingArea<DB, CT>, frames: &[ChartFrame], value: impl Fn(&ChartFrame) -> Option<f64>, c: Rgb, dashed: bool) -> DrawResult<DB> {
    let style = color(c).stroke_width(LINE_WIDTH);
    let mut runs: Vec<Vec<(f64, f64)>> = vec![vec![]];
    for f in frames {
        match value(f).filter(|v| v.is_finite()) {
            Some(v) => runs.last_mut().expect("one run at least").push((f.frame, v)),
            None => runs.push(vec![]),
        }
    }
    for run in runs.into_iter().filter(|r| !r.is_empty()) {
        if run.len() == 1 {
            area.draw(&Circle::new(run[0], DOT, color(c).filled()))?;
        } else if dashed {
            area.draw(&DashedPathElement::new(run.into_iter(), DASH.0, DASH.1, style))?;
        } else {
            area.draw(&PathElement::new(run, style))?;
        }
    }
    Ok(())
}

/// The mask depths of every frame as triangles, at `y(frame, depth)`.
fn mask_markers<DB: DrawingBackend, CT: CoordTranslate<From = (f64, f64)>>(area: &DrawingArea<DB, CT>, frames: &[ChartFrame], y: impl Fn(&ChartFrame, f64) -> f64) -> DrawResult<DB> {
    for f in frames {
        for (mask, pointing_right, c) in [(f.left_mask, true, C_LEFT), (f.right_mask, false, C_RIGHT)] {
            if let Some(d) = mask {
                area.draw(&(EmptyElement::at((f.frame, y(f, d))) + triangle(pointing_right, c)))?;
            }
        }
    }
    Ok(())
}

/// The violating frames' columns, [frame − ½, frame + ½] each, joined into
/// one band per run of consecutive violating frames (so that no seam shows
/// where two columns meet).
pub fn violation_bands(frames: &[ChartFrame]) -> Vec<(f64, f64)> {
    let mut bands: Vec<(f64, f64)> = vec![];
    let mut previous_violates = false;
    for f in frames {
        if f.violates() {
            match bands.last_mut() {
                Some(band) if previous_violates => band.1 = f.frame + 0.5,
                _ => bands.push((f.frame - 0.5, f.frame + 0.5)),
            }
        }
        previous_violates = f.violates();
    }
    bands
}

/// The violation bands, shaded over a panel's value range.
fn shade_violations<DB: DrawingBackend, CT: CoordTranslate<From = (f64, f64)>>(area: &DrawingArea<DB, CT>, frames: &[ChartFrame], (lo, hi): (f64, f64)) -> DrawResult<DB> {
    for (from, to) in violation_bands(frames) {
        area.draw(&Rectangle::new([(from, lo), (to, hi)], color(BAND).mix(BAND_OPACITY).filled()))?;
    }
    Ok(())
}

/// The legend above the panels, two rows.
fn legend<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
    enum Key {
        Line,
        Dashed,
        Marker(bool),
        Band,
    }
    let items = [
        ("nearest visible", C_NEAR, Key::Line),
        ("farthest visible", C_FAR, Key::Line),
        ("convergence", C_CONV, Key::Line),
        ("z_MPP", C_ZMPP, Key::Line),
        ("sff·z_MPP", C_SFF, Key::Dashed),
        ("left mask", C_LEFT, Key::Marker(true)),
        ("right mask", C_RIGHT, Key::Marker(false)),
        ("violating frame", BAND, Key::Band),
    ];
    let mut x = LEFT;
    for (i, (name, c, key)) in items.iter().enumerate() {
        if i == 5 {
            x = LEFT;
        }
        let baseline = if i < 5 { 62 } else { 84 };
        let mid = baseline - 4;
        let style = color(*c).stroke_width(3);
        match key {
            Key::Line => root.draw(&PathElement::new(vec![(x, mid), (x + 26, mid)], style))?,
            Key::Dashed => root.draw(&DashedPathElement::new(vec![(x, mid), (x + 26, mid)].into_iter(), DASH.0, DASH.1, style))?,
            Key::Marker(right) => root.draw(&(EmptyElement::at((x + 13, mid)) + triangle(*right, *c)))?,
            Key::Band => root.draw(&Rectangle::new([(x, baseline - 10), (x + 26, baseline + 2)], color(*c).mix(0.55).filled()))?,
        }
        label(root, name, (x + 32, baseline), 12.0, INK, HPos::Left)?;
        let (w, _) = root.estimate_text_size(name, &picture::text_style(12.0, color(INK)))?;
        x += 32 + w as i32 + 30;
    }
    Ok(())
}

/// The grid and axes of both panels: grid lines across at the ticks only,
/// axes in ink, labels 11 px per em.
fn panel_mesh<'m, 'a, 'b, X: Ranged, Y: Ranged, DB: DrawingBackend>(mesh: &'m mut MeshStyle<'a, 'b, X, Y, DB>) -> &'m mut MeshStyle<'a, 'b, X, Y, DB> {
    mesh.disable_x_mesh().bold_line_style(color(GRID)).light_line_style(TRANSPARENT).axis_style(color(INK)).label_style(picture::text_style(11.0, color(INK)))
}

/// Draws the chart on any plotters drawing area of [`WIDTH`] x [`HEIGHT`]
/// pixels.
pub fn draw<DB: DrawingBackend>(data: &ChartData, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
    let frames = &data.frames;
    let layout = Layout::of(data);
    let (x_lo, x_hi) = layout.frames;
    let (d_lo, d_hi) = layout.depths;
    let (p_lo, p_hi) = layout.parallaxes;
    let px_per_pct = data.render_width as f64 / 100.0;
    let text = |em: f64| picture::text_style(em, color(INK));
    root.fill(&WHITE)?;
    label(root, &data.title, (LEFT, 34), 20.0, INK, HPos::Left)?;
    legend(root)?;

    // Depth panel: the label areas left and right make the plotting area
    // exactly [LEFT, RIGHT) x [DEPTH_TOP, DEPTH_BOTTOM).
    let depth_area = root.clone().shrink((0, DEPTH_TOP), (WIDTH as i32, DEPTH_BOTTOM - DEPTH_TOP));
    let mut depth = ChartBuilder::on(&depth_area)
        .y_label_area_size(LEFT)
        .right_y_label_area_size(WIDTH as i32 - RIGHT)
        .build_cartesian_2d(x_lo..x_hi, (d_lo..d_hi).log_scale().with_key_points(log_ticks(d_lo, d_hi)))?;
    shade_violations(depth.plotting_area(), frames, (d_lo, d_hi))?;
    let depth_label = |v: &f64| short(*v);
    panel_mesh(&mut depth.configure_mesh()).disable_x_axis().y_label_formatter(&depth_label).draw()?;
    label(root, &format!("depth, {} (log scale)", data.units), (LEFT, DEPTH_TOP - 12), 13.0, INK, HPos::Left)?;
    let area = depth.plotting_area();
    let positive = |v: f64| (v.is_finite() && v > 0.0).then_some(v);
    series(area, frames, |f| f.farthest, C_FAR, false)?;
    series(area, frames, |f| f.nearest, C_NEAR, false)?;
    series(area, frames, |f| positive(f.convergence), C_CONV, false)?;
    series(area, frames, |f| positive(f.z_mpp), C_ZMPP, false)?;
    series(area, frames, |f| positive(data.sff * f.z_mpp), C_SFF, true)?;
    let infinite: Vec<&ChartFrame> = frames.iter().filter(|f| !f.z_mpp.is_finite()).collect();
    for f in &infinite {
        area.draw(&(EmptyElement::at((f.frame, d_hi)) + Circle::new((0, 8), DOT, color(C_ZMPP).filled())))?;
    }
    if !infinite.is_empty() {
        label(root, "z_MPP = ∞ on dotted frames", (RIGHT - 6, DEPTH_TOP + 22), 11.0, C_ZMPP, HPos::Right)?;
    }
    mask_markers(area, frames, |_, d| d)?;
    area.draw(&Rectangle::new([(x_lo, d_lo), (x_hi, d_hi)], color(INK).stroke_width(1)))?;

    // Parallax panel: % of the screen width on the left, px at the render
    // width on the right, frames below.
    let parallax_area = root.clone().shrink((0, PARALLAX_TOP), (WIDTH as i32, HEIGHT as i32 - PARALLAX_TOP));
    let pct_ticks = layout.parallax_ticks();
    let px_ticks: Vec<f64> = pct_ticks.iter().map(|p| p * px_per_pct).collect();
    let mut parallax = ChartBuilder::on(&parallax_area)
        .y_label_area_size(LEFT)
        .right_y_label_area_size(WIDTH as i32 - RIGHT)
        .x_label_area_size(HEIGHT as i32 - PARALLAX_BOTTOM)
        .build_cartesian_2d(LinearAxis { range: x_lo..x_hi, ticks: layout.frame_ticks() }, LinearAxis { range: p_lo..p_hi, ticks: pct_ticks })?
        .set_secondary_coord(x_lo..x_hi, LinearAxis { range: p_lo * px_per_pct..p_hi * px_per_pct, ticks: px_ticks });
    shade_violations(parallax.plotting_area(), frames, (p_lo, p_hi))?;
    let pct_label = |v: &f64| format!("{}%", short(*v));
    let px_label = |v: &f64| format!("{} px", short(*v));
    let frame_label = |f: &f64| crate::scene::fmt_frame(*f);
    panel_mesh(&mut parallax.configure_mesh()).y_label_formatter(&pct_label).x_label_formatter(&frame_label).draw()?;
    parallax.configure_secondary_axes().axis_style(color(INK)).label_style(text(11.0)).y_label_formatter(&px_label).draw()?;
    label(root, "screen parallax, % of screen width", (LEFT, PARALLAX_TOP - 12), 13.0, INK, HPos::Left)?;
    label(root, &format!("px at {} px wide", data.render_width), (RIGHT, PARALLAX_TOP - 12), 13.0, INK, HPos::Right)?;
    label(root, "frame", ((LEFT + RIGHT) / 2, PARALLAX_BOTTOM + 44), 13.0, INK, HPos::Center)?;
    let area = parallax.plotting_area();
    area.draw(&PathElement::new(vec![(x_lo, 0.0), (x_hi, 0.0)], color(ZERO_LINE).stroke_width(1)))?;
    series(area, frames, |f| Some(f.budget_positive_pct), C_BUDGET, true)?;
    series(area, frames, |f| f.budget_negative_pct, C_BUDGET, true)?;
    series(area, frames, |f| f.farthest.map(|z| f.parallax_pct(z)), C_FAR, false)?;
    series(area, frames, |f| f.nearest.map(|z| f.parallax_pct(z)), C_NEAR, false)?;
    mask_markers(area, frames, |f, d| f.parallax_pct(d))?;
    area.draw(&Rectangle::new([(x_lo, p_lo), (x_hi, p_hi)], color(INK).stroke_width(1)))?;
    label(root, "dashed red: parallax budget", (RIGHT - 6, PARALLAX_BOTTOM - 8), 11.0, C_BUDGET, HPos::Right)?;
    root.present()
}

/// Drawing in memory fails only if the compiled-in font cannot be read,
/// which `picture`'s tests rule out.
const IN_MEMORY: &str = "drawing the chart in memory with the shipped font";

/// The chart as SVG text, the font embedded.
pub fn svg(data: &ChartData) -> String {
    let mut body = String::new();
    {
        let root = SVGBackend::with_string(&mut body, (WIDTH as u32, HEIGHT as u32)).into_drawing_area();
        draw(data, &root).expect(IN_MEMORY);
    }
    picture::standalone_svg(&body)
}

/// The chart as an image.
pub fn png(data: &ChartData) -> super::Image {
    let mut image = super::Image::new(WIDTH as u32, HEIGHT as u32, [255; 3]);
    {
        let root = Raster::new(&mut image.rgb, WIDTH as u32, HEIGHT as u32).into_drawing_area();
        draw(data, &root).expect(IN_MEMORY);
    }
    image
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_labels() {
        assert_eq!(log_ticks(150.0, 2100.0), vec![200.0, 500.0, 1000.0, 2000.0]);
        assert_eq!(linear_ticks(-1.3, 2.6, 1.0), vec![-1.0, 0.0, 1.0, 2.0]);
        assert_eq!(short(1234.6), "1235");
        assert_eq!(short(2.5), "2.5");
        assert_eq!(short(f64::INFINITY), "∞");
    }

    /// Ten frames (1..=10): nearest at 100, farthest at √500000 ≈ 707.1,
    /// convergence 500, z_MPP 5000 (sff 0.9: 4500); masks at 150 on frames 4
    /// and 5 (left) and 8 (right), which violate. k·t = 2.5, so the parallax
    /// 250 (1/500 − 1/z) % is −2 % at z = 100; the budget is 1 %.
    fn sample() -> ChartData {
        let frames = (1..=10)
            .map(|i| {
                let f = i as f64;
                let (left, right) = (matches!(i, 4 | 5), i == 8);
                ChartFrame {
                    frame: f,
                    nearest: Some(100.0),
                    farthest: Some(500000f64.sqrt()),
                    convergence: 500.0,
                    z_mpp: 5000.0,
                    left_mask: left.then_some(150.0),
                    right_mask: right.then_some(150.0),
                    violates_left: left,
                    violates_right: right,
                    k_t: 2.5,
                    budget_positive_pct: 1.0,
                    budget_negative_pct: None,
                }
            })
            .collect();
        ChartData { title: "sample".into(), frames, sff: 0.9, render_width: 1000, units: "cm".into() }
    }

    #[test]
    fn the_scales_map_values_to_hand_worked_pixels() {
        let l = Layout::of(&sample());
        // Depths span 100 / 1.3 .. 5000 · 1.3; √500000 is their geometric
        // mean: the middle of rows 118..=519.
        assert!((l.depths.0 - 100.0 / 1.3).abs() < 1e-9 && (l.depths.1 - 6500.0).abs() < 1e-9);
        assert!((l.depth_y(500000f64.sqrt()) - 318.5).abs() < 1e-9);
        // Frames 0.5..10.5 over columns 96..=1103: frame 1 at 96 + 1007/20.
        assert!((l.x(1.0) - 146.35).abs() < 1e-9);
        // Parallax −2 .. 1 %, padded by 0.24: −2 % at 799 − 219 · 0.24/3.48.
        assert!((l.parallaxes.0 + 2.24).abs() < 1e-12 && (l.parallaxes.1 - 1.24).abs() < 1e-12);
        assert!((l.parallax_y(-2.0) - (799.0 - 219.0 * 0.24 / 3.48)).abs() < 1e-9);
        assert_eq!(violation_bands(&sample().frames), vec![(3.5, 5.5), (7.5, 8.5)]);
    }

    fn near(image: &super::super::Image, x: f64, y: f64, want: Rgb) -> bool {
        let close = |c: [u8; 3]| c.iter().zip(want).all(|(a, b)| (*a as i32 - b as i32).abs() <= 12);
        (-1..=1).any(|dy| (-1..=1).any(|dx| close(image.get((x.round() as i64 + dx) as u32, (y.round() as i64 + dy) as u32))))
    }

    #[test]
    fn the_png_draws_the_series_where_the_scales_say_and_shades_the_violations() {
        let data = sample();
        let (l, image) = (Layout::of(&data), png(&data));
        assert_eq!((image.width, image.height), (WIDTH as u32, HEIGHT as u32));
        let far = 500000f64.sqrt();
        for frame in [2.0, 6.5, 9.0] {
            assert!(near(&image, l.x(frame), l.depth_y(100.0), C_NEAR), "nearest at frame {frame}");
            assert!(near(&image, l.x(frame), l.depth_y(far), C_FAR), "farthest at frame {frame}");
            assert!(near(&image, l.x(frame), l.depth_y(500.0), C_CONV), "convergence at frame {frame}");
            assert!(near(&image, l.x(frame), l.depth_y(5000.0), C_ZMPP), "z_MPP at frame {frame}");
            assert!(near(&image, l.x(frame), l.parallax_y(-2.0), C_NEAR), "nearest's parallax at frame {frame}");
        }
        assert!(near(&image, l.x(4.0), l.depth_y(150.0), C_LEFT) && near(&image, l.x(8.0), l.depth_y(150.0), C_RIGHT), "mask markers");
        assert!(!near(&image, l.x(3.0), l.depth_y(150.0), C_LEFT), "no mask on frame 3");
        // Shading: BAND at 45 % over white, in both panels, exactly on the
        // violating frames' columns (3.5..5.5 and 7.5..8.5), on rows where
        // no series runs.
        let shaded: Rgb = [0, 1, 2].map(|k| (255.0 * (1.0 - BAND_OPACITY) + BAND[k] as f64 * BAND_OPACITY).round() as u8);
        for (frame, violates) in [(1.0, false), (3.4, false), (3.6, true), (5.0, true), (5.4, true), (5.6, false), (7.0, false), (8.0, true), (9.0, false)] {
            let want = if violates { shaded } else { [255; 3] };
            assert!(near(&image, l.x(frame), l.depth_y(1500.0), want), "depth panel at frame {frame}: {:?}", image.get(l.x(frame) as u32, l.depth_y(1500.0) as u32));
            assert!(near(&image, l.x(frame), l.parallax_y(0.6), want), "parallax panel at frame {frame}");
        }
    }

    #[test]
    fn the_svg_has_the_ticks_the_series_and_the_font() {
        let data = sample();
        let (l, svg) = (Layout::of(&data), svg(&data));
        let texts: Vec<&str> = svg.split("<text").skip(1).map(|t| t.split_once('>').unwrap().1.split("</text>").next().unwrap().trim()).collect();
        // Depth ticks 1-2-5 per decade in 76.9..6500, parallax ticks every
        // 1 % with their px at 1000 px wide, frames 1 to 10.
        for tick in ["100", "200", "500", "1000", "2000", "5000", "-2%", "-1%", "0%", "1%", "-20 px", "-10 px", "0 px", "10 px", "1", "10", "frame", "sff·z_MPP"] {
            assert!(texts.contains(&tick), "no {tick:?} in {texts:?}");
        }
        assert!(!texts.contains(&"50") && !texts.contains(&"2%"), "ticks outside the ranges");
        assert!(svg.contains("font-family=\"UsdStereo Sans\"") && svg.contains("@font-face"));
        // The farthest series is one polyline per panel from frame 1 to
        // frame 10: at the row of √500000 in depth, of its parallax
        // 250 (1/500 − 1/√500000) = 0.1464 % below.
        let far = svg.split("<polyline").filter(|p| p.contains("stroke=\"#3182BD\"") && p.contains("stroke-width=\"2\"")).collect::<Vec<_>>();
        assert_eq!(far.len(), 2, "one farthest polyline per panel");
        for (polyline, row) in far.iter().zip([318.5, l.parallax_y(250.0 * (1.0 / 500.0 - 1.0 / 500000f64.sqrt()))]) {
            let points: Vec<(f64, f64)> = polyline.split("points=\"").nth(1).unwrap().split('"').next().unwrap().split_whitespace().map(|p| {
                let (x, y) = p.split_once(',').unwrap();
                (x.parse().unwrap(), y.parse().unwrap())
            }).collect();
            assert_eq!(points.len(), 10);
            for (i, (x, y)) in points.iter().enumerate() {
                assert!((x - l.x(1.0 + i as f64)).abs() <= 1.0 && (y - row).abs() <= 1.0, "point {i}: {x},{y}, want row {row}");
            }
        }
    }
}
