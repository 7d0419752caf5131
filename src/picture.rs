//! One drawing path for every picture the tool writes (the depth chart, the
//! contact sheets' labels, the city's top view): one font, one way to put
//! text and shapes on an RGB buffer, one PNG encoder and one escaper for the
//! text of HTML and SVG.
//!
//! * The font is UsdStereo Sans (`assets/fonts/`, a subset of DejaVu Sans),
//!   compiled in and registered for plotters' ab_glyph text, and embedded in
//!   every SVG as an `@font-face` data URI, so the PNG and the SVG show the
//!   same glyphs on a machine with no fonts installed.
//! * Pictures are drawn with plotters. [`Raster`] is plotters' bitmap back
//!   end on an RGB buffer with its text placed on the baseline a browser
//!   gives the same `<text>` in plotters' SVG (see [`baseline_shift`]).
//! * [`encode_png`] is the only PNG encoder.

use std::sync::Once;

use base64::Engine as _;
use plotters::prelude::*;
use ab_glyph::{Font as _, ScaleFont as _};
use plotters::style::text_anchor::{HPos, VPos};
use plotters::style::FontTransform;
use plotters_backend::{BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind};

/// The font file every picture's text is drawn with.
pub const FONT: &[u8] = include_bytes!("../assets/fonts/UsdStereoSans.ttf");
/// Its family name, in plotters and in the SVG's `@font-face`.
pub const FONT_FAMILY: &str = "UsdStereo Sans";
/// Plotters' text size per em: its SVG back end writes `font-size = size /
/// 1.24`, and the font's ascent − descent is 1.24 em so that ab_glyph draws
/// that same em in a bitmap (assets/fonts/make-subset.sh).
pub const PLOTTERS_SIZE_PER_EM: f64 = 1.24;

/// Registers [`FONT`] for plotters (once per process; drawing text before it
/// is registered fails with "font unavailable").
pub fn register_font() {
    static REGISTERED: Once = Once::new();
    REGISTERED.call_once(|| {
        if plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("assets/fonts/UsdStereoSans.ttf is not a font ab_glyph can read");
        }
    });
}

/// The text style of `em` pixels per em (the CSS `font-size`) in `color`.
pub fn text_style(em: f64, color: RGBColor) -> TextStyle<'static> {
    register_font();
    TextStyle { color: color.to_backend_color(), ..TextStyle::from((FONT_FAMILY, em * PLOTTERS_SIZE_PER_EM).into_font()) }
}

/// Text escaped for HTML and SVG, in element content and in quoted
/// attribute values alike.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A plotters SVG document made standalone: an XML declaration, and the font
/// embedded as a data URI so any viewer draws the text with it.
pub fn standalone_svg(plotters_svg: &str) -> String {
    let face = format!(
        "<defs><style>@font-face {{ font-family: \"{FONT_FAMILY}\"; src: url(data:font/ttf;base64,{}) format(\"truetype\"); }}</style></defs>\n",
        base64::engine::general_purpose::STANDARD.encode(FONT)
    );
    let body_start = plotters_svg.find('>').map_or(0, |i| i + 1);
    let (open, rest) = plotters_svg.split_at(body_start);
    format!("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{open}\n{face}{}\n", rest.trim_start_matches('\n').trim_end())
}

/// PNG bytes of raw 8-bit pixels.
pub fn encode_png(width: u32, height: u32, color: png::ColorType, data: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().map_err(|e| e.to_string())?;
        w.write_image_data(data).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Where a browser puts the baseline of plotters' SVG `<text>` anchored at
/// `y` (plotters writes `dy` = 0.76 em for top, 0.5 ex for centre, −0.5 ex
/// for bottom), as an offset from `y` in pixels, for `em` px per em.
pub fn svg_baseline_offset(em: f64, v_pos: VPos) -> f64 {
    match v_pos {
        VPos::Top => 0.76 * em,
        VPos::Center => 0.5 * em * font_x_height_em(),
        VPos::Bottom => -0.5 * em * font_x_height_em(),
    }
}

/// [`FONT`] for ab_glyph.
fn shipped_font() -> &'static ab_glyph::FontRef<'static> {
    static PARSED: std::sync::OnceLock<ab_glyph::FontRef<'static>> = std::sync::OnceLock::new();
    PARSED.get_or_init(|| ab_glyph::FontRef::try_from_slice(FONT).expect("the shipped font parses"))
}

/// The height of the font's "x" in em (what browsers use for `ex` when the
/// font's OS/2 table gives no x-height, as DejaVu's does not).
fn font_x_height_em() -> f64 {
    static X_HEIGHT: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *X_HEIGHT.get_or_init(|| {
        let face = ttf_parser::Face::parse(FONT, 0).expect("the shipped font parses");
        let x = face.glyph_index('x').and_then(|g| face.glyph_bounding_box(g)).expect("the shipped font has an x");
        x.y_max as f64 / face.units_per_em() as f64
    })
}

/// Plotters' bitmap back end on an 8-bit RGB buffer (row-major, top row
/// first), with its own text: glyphs at their exact (fractional) advances on
/// the baseline a browser gives the same text in plotters' SVG
/// ([`svg_baseline_offset`]), so a picture drawn once looks the same here
/// and in the SVG. (Plotters' bitmap text snaps every glyph to a whole pixel
/// and puts the baseline ~0.14 em higher.)
pub struct Raster<'a> {
    inner: BitMapBackend<'a>,
}

impl<'a> Raster<'a> {
    /// Draws on `rgb`, `width` x `height` pixels. Panics if the buffer is
    /// smaller than that (a programming error).
    pub fn new(rgb: &'a mut [u8], width: u32, height: u32) -> Raster<'a> {
        register_font();
        Raster { inner: BitMapBackend::with_buffer(rgb, (width, height)) }
    }
}

type RasterResult = Result<(), DrawingErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

impl DrawingBackend for Raster<'_> {
    type ErrorType = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }
    fn ensure_prepared(&mut self) -> RasterResult {
        self.inner.ensure_prepared()
    }
    fn present(&mut self) -> RasterResult {
        self.inner.present()
    }
    fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> RasterResult {
        self.inner.draw_pixel(point, color)
    }
    fn draw_line<S: BackendStyle>(&mut self, from: BackendCoord, to: BackendCoord, style: &S) -> RasterResult {
        self.inner.draw_line(from, to, style)
    }
    fn draw_rect<S: BackendStyle>(&mut self, upper_left: BackendCoord, bottom_right: BackendCoord, style: &S, fill: bool) -> RasterResult {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }
    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(&mut self, path: I, style: &S) -> RasterResult {
        self.inner.draw_path(path, style)
    }
    fn draw_circle<S: BackendStyle>(&mut self, center: BackendCoord, radius: u32, style: &S, fill: bool) -> RasterResult {
        self.inner.draw_circle(center, radius, style, fill)
    }
    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(&mut self, vert: I, style: &S) -> RasterResult {
        self.inner.fill_polygon(vert, style)
    }
    fn draw_text<T: BackendTextStyle>(&mut self, text: &str, style: &T, pos: BackendCoord) -> RasterResult {
        if !matches!(style.transform(), FontTransform::None) {
            // Rotated text: the pictures draw none; plotters' own drawing.
            return self.inner.draw_text(text, style, pos);
        }
        let color = style.color();
        let em = style.size() / PLOTTERS_SIZE_PER_EM;
        let font = shipped_font();
        let scale = ab_glyph::PxScale::from((em * font.height_unscaled() as f64 / font.units_per_em().unwrap_or(2048.0) as f64) as f32);
        let scaled = font.as_scaled(scale);
        let width: f64 = text.chars().map(|c| scaled.h_advance(scaled.glyph_id(c)) as f64).sum();
        let x0 = pos.0 as f64
            - match style.anchor().h_pos {
                HPos::Left => 0.0,
                HPos::Center => width / 2.0,
                HPos::Right => width,
            };
        let baseline = pos.1 as f64 + svg_baseline_offset(em, style.anchor().v_pos);
        let (w, h) = self.get_size();
        let mut caret = x0;
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            let glyph = id.with_scale_and_position(scale, ab_glyph::point(caret as f32, baseline as f32));
            caret += scaled.h_advance(id) as f64;
            let Some(outline) = font.outline_glyph(glyph) else { continue };
            let bounds = outline.px_bounds();
            let mut coverage = vec![];
            outline.draw(|x, y, v| coverage.push((bounds.min.x as i32 + x as i32, bounds.min.y as i32 + y as i32, v)));
            for (x, y, v) in coverage {
                if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h && v > 0.0 {
                    self.inner.draw_pixel((x, y), BackendColor { alpha: color.alpha * v.min(1.0) as f64, rgb: color.rgb })?;
                }
            }
        }
        Ok(())
    }
    fn estimate_text_size<T: BackendTextStyle>(&self, text: &str, style: &T) -> Result<(u32, u32), DrawingErrorKind<Self::ErrorType>> {
        self.inner.estimate_text_size(text, style)
    }
    fn blit_bitmap(&mut self, pos: BackendCoord, size: (u32, u32), src: &[u8]) -> RasterResult {
        self.inner.blit_bitmap(pos, size, src)
    }
}

/// Draws `text` with its top-left corner at (x, y) on an RGB buffer, `em`
/// pixels per em (the contact sheets' labels).
pub fn draw_text_on(rgb: &mut [u8], width: u32, height: u32, (x, y): (i32, i32), text: &str, em: f64, color: [u8; 3]) -> Result<(), String> {
    let root = Raster::new(rgb, width, height).into_drawing_area();
    let style = text_style(em, RGBColor(color[0], color[1], color[2]));
    root.draw_text(text, &style, (x, y)).map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_font_scales_to_plotters_em() {
        // ab_glyph's pixel scale is ascent − descent; 1.24 em makes it the
        // em plotters' SVG writes.
        let face = ttf_parser::Face::parse(FONT, 0).unwrap();
        let height_em = (face.ascender() as f64 - face.descender() as f64) / face.units_per_em() as f64;
        assert!((height_em - PLOTTERS_SIZE_PER_EM).abs() < 1e-3, "{height_em}");
        assert_eq!(face.units_per_em(), 2048);
        // DejaVu's x is 1120 units high.
        assert!((font_x_height_em() - 1120.0 / 2048.0).abs() < 1e-12);
    }

    #[test]
    fn baselines_are_where_the_browser_puts_them() {
        // 10 px per em: 7.6 px below a top anchor; ±0.5 ex = 2.734375 px
        // (x is 1120 of 2048 units) about a centre or bottom one.
        assert!((svg_baseline_offset(10.0, VPos::Top) - 7.6).abs() < 1e-12);
        assert!((svg_baseline_offset(10.0, VPos::Center) - 2.734375).abs() < 1e-12);
        assert!((svg_baseline_offset(10.0, VPos::Bottom) + 2.734375).abs() < 1e-12);
    }

    #[test]
    fn escaping_covers_markup_and_quotes() {
        assert_eq!(escape("a<b> & \"c\""), "a&lt;b&gt; &amp; &quot;c&quot;");
    }

    #[test]
    fn text_lands_inside_its_box_with_the_font() {
        // "H" 20 px per em, top-left at (4, 4): baseline 0.76 em = 15.2 px
        // below, at y = 19.2; DejaVu's H is 1493 units (14.58 px) high, so
        // ink covers y 4.62..19.2: rows 5 to 18 more than half. Its left stem
        // starts 201 units (1.96 px) in, at x = 5.96: column 6 first.
        let (w, h) = (40u32, 30u32);
        let mut rgb = vec![255u8; (w * h * 3) as usize];
        draw_text_on(&mut rgb, w, h, (4, 4), "H", 20.0, [0, 0, 0]).unwrap();
        let dark = |x: u32, y: u32| rgb[(3 * (y * w + x)) as usize] < 128;
        let rows: Vec<u32> = (0..h).filter(|&y| (0..w).any(|x| dark(x, y))).collect();
        let cols: Vec<u32> = (0..w).filter(|&x| (0..h).any(|y| dark(x, y))).collect();
        assert!(!rows.is_empty());
        let (top, bottom) = (rows[0], *rows.last().unwrap());
        assert_eq!((top, bottom), (5, 18), "ink rows");
        assert_eq!(cols[0], 6, "first ink column");
        assert!(cols[0] >= 4 && *cols.last().unwrap() < 4 + 16, "ink columns {:?}", (cols[0], cols.last()));
    }

    #[test]
    fn the_svg_embeds_the_font() {
        let s = standalone_svg("<svg width=\"2\" height=\"2\" xmlns=\"http://www.w3.org/2000/svg\">\n<rect/>\n</svg>\n");
        assert!(s.starts_with("<?xml"));
        assert!(s.contains("@font-face { font-family: \"UsdStereo Sans\"; src: url(data:font/ttf;base64,AAEAAA"));
        assert!(s.trim_end().ends_with("<rect/>\n</svg>"), "{}", &s[s.len() - 40..]);
    }
}
