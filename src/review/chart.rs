//! The depth chart of a shot, as SVG and PNG (drawn once, through a small
//! canvas abstraction with two back ends).
//!
//! Top panel, per frame, on a logarithmic depth axis (scene units): the
//! nearest and farthest visible scene depth, the convergence distance,
//! z_MPP and sff·z_MPP, and the left and right mask depths. Bottom panel: the
//! same frames in screen parallax, `P(Z)/Ws` in % of the screen width (left
//! axis) and in pixels at the render width (right axis), with the positive
//! budget (and the negative one, when authored). Frames that violate are
//! shaded in both panels.

use tiny_skia::{FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, StrokeDash, Transform};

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

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Anchor {
    Start,
    Middle,
    End,
}

type Rgb = [u8; 3];

/// What the chart is drawn with.
pub trait Canvas {
    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: Rgb, opacity: f64);
    fn line(&mut self, pts: &[(f64, f64)], stroke: Rgb, width: f64, dashed: bool);
    fn dot(&mut self, x: f64, y: f64, r: f64, fill: Rgb, triangle: Option<bool>);
    fn text(&mut self, x: f64, y: f64, s: &str, size: f64, color: Rgb, anchor: Anchor);
}

// ---------------------------------------------------------------- SVG

pub struct Svg {
    pub width: f64,
    pub height: f64,
    body: String,
}

fn hex(c: Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

fn triangle_points(x: f64, y: f64, r: f64, pointing_right: bool) -> [(f64, f64); 3] {
    let s = if pointing_right { 1.0 } else { -1.0 };
    [(x + s * r, y), (x - s * r, y - r), (x - s * r, y + r)]
}

impl Svg {
    pub fn new(width: f64, height: f64) -> Svg {
        Svg { width, height, body: String::new() }
    }

    pub fn finish(self) -> String {
        format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\">\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height
        )
    }
}

impl Canvas for Svg {
    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: Rgb, opacity: f64) {
        self.body.push_str(&format!("<rect x=\"{x:.2}\" y=\"{y:.2}\" width=\"{w:.2}\" height=\"{h:.2}\" fill=\"{}\" fill-opacity=\"{opacity}\"/>\n", hex(fill)));
    }
    fn line(&mut self, pts: &[(f64, f64)], stroke: Rgb, width: f64, dashed: bool) {
        if pts.len() < 2 {
            return;
        }
        let p: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
        let dash = if dashed { " stroke-dasharray=\"6 4\"" } else { "" };
        self.body.push_str(&format!("<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"{width}\"{dash} stroke-linejoin=\"round\"/>\n", p.join(" "), hex(stroke)));
    }
    fn dot(&mut self, x: f64, y: f64, r: f64, fill: Rgb, triangle: Option<bool>) {
        match triangle {
            None => self.body.push_str(&format!("<circle cx=\"{x:.2}\" cy=\"{y:.2}\" r=\"{r}\" fill=\"{}\"/>\n", hex(fill))),
            Some(right) => {
                let p: Vec<String> = triangle_points(x, y, r, right).iter().map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
                self.body.push_str(&format!("<polygon points=\"{}\" fill=\"{}\"/>\n", p.join(" "), hex(fill)));
            }
        }
    }
    fn text(&mut self, x: f64, y: f64, s: &str, size: f64, color: Rgb, anchor: Anchor) {
        let a = match anchor {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
            Anchor::End => "end",
        };
        self.body.push_str(&format!("<text x=\"{x:.2}\" y=\"{y:.2}\" font-size=\"{size}\" fill=\"{}\" text-anchor=\"{a}\">{}</text>\n", hex(color), esc(s)));
    }
}

// ---------------------------------------------------------------- PNG

pub struct Png {
    pub pixmap: Pixmap,
}

fn paint(c: Rgb, alpha: f64) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(c[0], c[1], c[2], (alpha.clamp(0.0, 1.0) * 255.0).round() as u8);
    p.anti_alias = true;
    p
}

impl Png {
    pub fn new(width: u32, height: u32) -> Png {
        let mut pixmap = Pixmap::new(width, height).expect("chart size");
        pixmap.fill(tiny_skia::Color::WHITE);
        Png { pixmap }
    }

    /// The chart as an opaque RGB image.
    pub fn into_image(self) -> super::Image {
        let (w, h) = (self.pixmap.width(), self.pixmap.height());
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for px in self.pixmap.pixels() {
            let c = px.demultiply();
            rgb.extend_from_slice(&[c.red(), c.green(), c.blue()]);
        }
        super::Image { width: w, height: h, rgb }
    }
}

impl Canvas for Png {
    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: Rgb, opacity: f64) {
        if let Some(r) = Rect::from_xywh(x as f32, y as f32, w.max(0.5) as f32, h.max(0.5) as f32) {
            self.pixmap.fill_rect(r, &paint(fill, opacity), Transform::identity(), None);
        }
    }
    fn line(&mut self, pts: &[(f64, f64)], stroke: Rgb, width: f64, dashed: bool) {
        if pts.len() < 2 {
            return;
        }
        let mut pb = PathBuilder::new();
        pb.move_to(pts[0].0 as f32, pts[0].1 as f32);
        for p in &pts[1..] {
            pb.line_to(p.0 as f32, p.1 as f32);
        }
        let Some(path) = pb.finish() else { return };
        let mut s = Stroke { width: width as f32, ..Default::default() };
        s.line_join = tiny_skia::LineJoin::Round;
        if dashed {
            s.dash = StrokeDash::new(vec![6.0, 4.0], 0.0);
        }
        self.pixmap.stroke_path(&path, &paint(stroke, 1.0), &s, Transform::identity(), None);
    }
    fn dot(&mut self, x: f64, y: f64, r: f64, fill: Rgb, triangle: Option<bool>) {
        let path = match triangle {
            None => PathBuilder::from_circle(x as f32, y as f32, r as f32),
            Some(right) => {
                let t = triangle_points(x, y, r, right);
                let mut pb = PathBuilder::new();
                pb.move_to(t[0].0 as f32, t[0].1 as f32);
                pb.line_to(t[1].0 as f32, t[1].1 as f32);
                pb.line_to(t[2].0 as f32, t[2].1 as f32);
                pb.close();
                pb.finish()
            }
        };
        if let Some(path) = path {
            self.pixmap.fill_path(&path, &paint(fill, 1.0), FillRule::Winding, Transform::identity(), None);
        }
    }
    fn text(&mut self, x: f64, y: f64, s: &str, size: f64, color: Rgb, anchor: Anchor) {
        // The 8x8 bitmap font, scaled by whole pixels; y is the baseline.
        let scale = (size / 10.0).round().max(1.0) as u32;
        let w = (s.chars().count() as u32 * 8 * scale) as f64;
        let x0 = match anchor {
            Anchor::Start => x,
            Anchor::Middle => x - w / 2.0,
            Anchor::End => x - w,
        };
        let y0 = y - (7 * scale) as f64;
        let (pw, ph) = (self.pixmap.width() as i64, self.pixmap.height() as i64);
        let data = self.pixmap.data_mut();
        let mut cx = x0.round() as i64;
        for ch in s.chars() {
            let g = super::glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) == 0 {
                        continue;
                    }
                    for dy in 0..scale as i64 {
                        for dx in 0..scale as i64 {
                            let px = cx + col as i64 * scale as i64 + dx;
                            let py = y0.round() as i64 + row as i64 * scale as i64 + dy;
                            if px >= 0 && py >= 0 && px < pw && py < ph {
                                let i = 4 * (py * pw + px) as usize;
                                data[i..i + 4].copy_from_slice(&[color[0], color[1], color[2], 255]);
                            }
                        }
                    }
                }
            }
            cx += 8 * scale as i64;
        }
    }
}

// ---------------------------------------------------------------- layout

pub const WIDTH: f64 = 1200.0;
pub const HEIGHT: f64 = 860.0;

const INK: Rgb = [40, 40, 48];
const GRID: Rgb = [225, 225, 230];
const BAND: Rgb = [244, 166, 166];
pub const C_NEAR: Rgb = [230, 85, 13];
pub const C_FAR: Rgb = [49, 130, 189];
pub const C_CONV: Rgb = [49, 163, 84];
pub const C_ZMPP: Rgb = [117, 107, 177];
pub const C_SFF: Rgb = [188, 128, 189];
pub const C_LEFT: Rgb = [217, 95, 2];
pub const C_RIGHT: Rgb = [27, 158, 119];
const C_BUDGET: Rgb = [200, 30, 30];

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

/// Draws the chart on any canvas of size [`WIDTH`] x [`HEIGHT`].
pub fn draw(data: &ChartData, c: &mut dyn Canvas) {
    let frames = &data.frames;
    let (left, right) = (96.0, WIDTH - 96.0);
    let (d_top, d_bottom) = (118.0, 520.0);
    let (p_top, p_bottom) = (580.0, 800.0);
    c.rect(0.0, 0.0, WIDTH, HEIGHT, [255, 255, 255], 1.0);
    c.text(left, 34.0, &data.title, 20.0, INK, Anchor::Start);

    // Legend.
    let legend: [(&str, Rgb, u8); 8] = [
        ("nearest visible", C_NEAR, 0),
        ("farthest visible", C_FAR, 0),
        ("convergence", C_CONV, 0),
        ("z_MPP", C_ZMPP, 0),
        ("sff*z_MPP", C_SFF, 1),
        ("left mask", C_LEFT, 2),
        ("right mask", C_RIGHT, 3),
        ("violating frame", BAND, 4),
    ];
    let mut lx = left;
    for (i, (name, color, kind)) in legend.iter().enumerate() {
        let ly = if i < 5 { 62.0 } else { 84.0 };
        if i == 5 {
            lx = left;
        }
        match kind {
            0 | 1 => c.line(&[(lx, ly - 4.0), (lx + 26.0, ly - 4.0)], *color, 2.5, *kind == 1),
            2 => c.dot(lx + 13.0, ly - 4.0, 5.0, *color, Some(true)),
            3 => c.dot(lx + 13.0, ly - 4.0, 5.0, *color, Some(false)),
            _ => c.rect(lx, ly - 10.0, 26.0, 12.0, *color, 0.55),
        }
        c.text(lx + 32.0, ly, name, 12.0, INK, Anchor::Start);
        lx += 44.0 + 8.0 * name.len() as f64 + 18.0;
    }

    let (f0, f1) = match (frames.first(), frames.last()) {
        (Some(a), Some(b)) => (a.frame, b.frame),
        _ => (0.0, 1.0),
    };
    let (x_lo, x_hi) = (f0 - 0.5, f1 + 0.5);
    let x_of = |f: f64| left + (f - x_lo) / (x_hi - x_lo) * (right - left);
    let col_w = (right - left) / (x_hi - x_lo);

    // Depth range (log).
    let mut vals: Vec<f64> = vec![];
    for f in frames {
        vals.extend([f.nearest, f.farthest, f.left_mask, f.right_mask].into_iter().flatten());
        for v in [f.convergence, f.z_mpp, data.sff * f.z_mpp] {
            if v.is_finite() {
                vals.push(v);
            }
        }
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
    let y_depth = |d: f64| d_bottom - (d.log10() - d_lo.log10()) / (d_hi.log10() - d_lo.log10()) * (d_bottom - d_top);

    // Parallax range (%).
    let mut pv: Vec<f64> = vec![0.0];
    for f in frames {
        for z in [f.nearest, f.farthest, f.left_mask, f.right_mask].into_iter().flatten() {
            pv.push(f.parallax_pct(z));
        }
        pv.push(f.budget_positive_pct);
        if let Some(n) = f.budget_negative_pct {
            pv.push(n);
        }
    }
    pv.retain(|v| v.is_finite());
    let (mut p_lo, mut p_hi) = pv.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let pad = 0.08 * (p_hi - p_lo).max(0.1);
    p_lo -= pad;
    p_hi += pad;
    let y_par = |p: f64| p_bottom - (p - p_lo) / (p_hi - p_lo) * (p_bottom - p_top);

    // Violation bands.
    for f in frames.iter().filter(|f| f.violates()) {
        let x = x_of(f.frame) - col_w / 2.0;
        c.rect(x, d_top, col_w, d_bottom - d_top, BAND, 0.45);
        c.rect(x, p_top, col_w, p_bottom - p_top, BAND, 0.45);
    }

    // Depth grid and axis.
    for v in log_ticks(d_lo, d_hi) {
        let y = y_depth(v);
        c.line(&[(left, y), (right, y)], GRID, 1.0, false);
        c.text(left - 8.0, y + 4.0, &short(v), 11.0, INK, Anchor::End);
    }
    c.text(left, d_top - 12.0, &format!("depth, {} (log scale)", data.units), 13.0, INK, Anchor::Start);

    // Parallax grid and axes.
    let step = nice_step(p_hi - p_lo, 6.0);
    let mut v = (p_lo / step).ceil() * step;
    while v <= p_hi + 1e-12 {
        let y = y_par(v);
        c.line(&[(left, y), (right, y)], if v.abs() < 1e-12 { [150, 150, 155] } else { GRID }, 1.0, false);
        c.text(left - 8.0, y + 4.0, &format!("{}%", short(v)), 11.0, INK, Anchor::End);
        c.text(right + 8.0, y + 4.0, &format!("{} px", short(v / 100.0 * data.render_width as f64)), 11.0, INK, Anchor::Start);
        v += step;
    }
    c.text(left, p_top - 12.0, "screen parallax, % of screen width", 13.0, INK, Anchor::Start);
    c.text(right, p_top - 12.0, &format!("px at {} px wide", data.render_width), 13.0, INK, Anchor::End);

    // Frame axis.
    let fstep = nice_step((f1 - f0).max(1.0), 12.0).max(1.0).round();
    let mut f = (f0 / fstep).ceil() * fstep;
    while f <= f1 + 1e-9 {
        let x = x_of(f);
        c.line(&[(x, p_bottom), (x, p_bottom + 5.0)], INK, 1.0, false);
        c.text(x, p_bottom + 20.0, &crate::scene::fmt_frame(f), 11.0, INK, Anchor::Middle);
        f += fstep;
    }
    c.text((left + right) / 2.0, p_bottom + 44.0, "frame", 13.0, INK, Anchor::Middle);
    for (t, b) in [(d_top, d_bottom), (p_top, p_bottom)] {
        c.line(&[(left, t), (left, b), (right, b), (right, t), (left, t)], INK, 1.0, false);
    }

    // Series: broken where a value is missing; single frames get dots.
    let series = |c: &mut dyn Canvas, get: &dyn Fn(&ChartFrame) -> Option<f64>, y: &dyn Fn(f64) -> f64, color: Rgb, dashed: bool| {
        let mut run: Vec<(f64, f64)> = vec![];
        let flush = |c: &mut dyn Canvas, run: &mut Vec<(f64, f64)>| {
            if run.len() == 1 {
                c.dot(run[0].0, run[0].1, 3.0, color, None);
            } else {
                c.line(run, color, 2.2, dashed);
            }
            run.clear();
        };
        for f in frames {
            match get(f) {
                Some(v) if v.is_finite() => run.push((x_of(f.frame), y(v))),
                _ => flush(c, &mut run),
            }
        }
        flush(c, &mut run);
    };
    let finite_pos = |v: f64| (v.is_finite() && v > 0.0).then_some(v);
    series(c, &|f| f.farthest, &y_depth, C_FAR, false);
    series(c, &|f| f.nearest, &y_depth, C_NEAR, false);
    series(c, &|f| finite_pos(f.convergence), &y_depth, C_CONV, false);
    series(c, &|f| finite_pos(f.z_mpp), &y_depth, C_ZMPP, false);
    series(c, &|f| finite_pos(data.sff * f.z_mpp), &y_depth, C_SFF, true);
    let infinite: Vec<&ChartFrame> = frames.iter().filter(|f| !f.z_mpp.is_finite()).collect();
    if !infinite.is_empty() {
        for f in &infinite {
            c.dot(x_of(f.frame), d_top + 8.0, 3.0, C_ZMPP, None);
        }
        c.text(right - 6.0, d_top + 22.0, "z_MPP = ∞ on dotted frames", 11.0, C_ZMPP, Anchor::End);
    }
    for f in frames {
        let x = x_of(f.frame);
        if let Some(d) = f.left_mask {
            c.dot(x, y_depth(d), 5.0, C_LEFT, Some(true));
        }
        if let Some(d) = f.right_mask {
            c.dot(x, y_depth(d), 5.0, C_RIGHT, Some(false));
        }
    }

    // Parallax panel.
    series(c, &|f| Some(f.budget_positive_pct), &y_par, C_BUDGET, true);
    series(c, &|f| f.budget_negative_pct, &y_par, C_BUDGET, true);
    series(c, &|f| f.farthest.map(|z| f.parallax_pct(z)), &y_par, C_FAR, false);
    series(c, &|f| f.nearest.map(|z| f.parallax_pct(z)), &y_par, C_NEAR, false);
    for f in frames {
        let x = x_of(f.frame);
        if let Some(d) = f.left_mask {
            c.dot(x, y_par(f.parallax_pct(d)), 5.0, C_LEFT, Some(true));
        }
        if let Some(d) = f.right_mask {
            c.dot(x, y_par(f.parallax_pct(d)), 5.0, C_RIGHT, Some(false));
        }
    }
    c.text(right - 6.0, p_bottom - 8.0, "dashed red: parallax budget", 11.0, C_BUDGET, Anchor::End);
}

/// The chart as SVG text.
pub fn svg(data: &ChartData) -> String {
    let mut s = Svg::new(WIDTH, HEIGHT);
    draw(data, &mut s);
    s.finish()
}

/// The chart as an image.
pub fn png(data: &ChartData) -> super::Image {
    let mut p = Png::new(WIDTH as u32, HEIGHT as u32);
    draw(data, &mut p);
    p.into_image()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_labels() {
        assert_eq!(log_ticks(150.0, 2100.0), vec![200.0, 500.0, 1000.0, 2000.0]);
        assert_eq!(short(1234.6), "1235");
        assert_eq!(short(2.5), "2.5");
        assert_eq!(short(f64::INFINITY), "∞");
    }
}
