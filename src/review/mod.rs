//! Review in pictures: what a stereographer looks at before signing off a
//! shot.
//!
//! * [`render`]: a z-buffered render of each eye (the eye cameras, their film
//!   offsets and clipping) of the composed stage, shaded simply; the floating
//!   windows are rendered as the geometry they are.
//! * [`anaglyph`]: red-cyan anaglyphs, side-by-side pairs, thumbnails and
//!   contact sheets.
//! * [`chart`]: the depth chart of a shot (PNG and SVG).
//! * [`export`]: the masks as 2D edges in pixels for post (`--export-2d`).
//! * [`report`]: the report page a reviewer opens in a browser.
//!
//! Like the math modules, nothing here starts processes; it turns a
//! [`crate::scene::Scene`], its rigs and the detection into pictures and
//! files. Every file is written atomically (aside, then renamed).

pub mod anaglyph;
pub mod chart;
pub mod export;
pub mod render;
pub mod report;
pub mod session;

use std::path::Path;

use crate::bridge::RenderSettings;
use crate::frustum::PinholeCamera;

/// The default render width when neither the stage nor a flag gives one.
pub const DEFAULT_WIDTH: u32 = 1920;
/// Renders larger than this on either side are refused (a typo guard).
pub const MAX_SIDE: u32 = 16384;

/// An 8-bit sRGB image, row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn new(width: u32, height: u32, color: [u8; 3]) -> Image {
        let n = width as usize * height as usize;
        let rgb = if color == [color[0]; 3] { vec![color[0]; 3 * n] } else { color.repeat(n) };
        Image { width, height, rgb }
    }

    #[inline]
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    #[inline]
    pub fn set(&mut self, x: u32, y: u32, c: [u8; 3]) {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        self.rgb[i..i + 3].copy_from_slice(&c);
    }

    /// Copies `src` with its top-left corner at (x, y), cut to this image.
    pub fn blit(&mut self, src: &Image, x: i64, y: i64) {
        for sy in 0..src.height {
            let ty = y + sy as i64;
            if ty < 0 || ty >= self.height as i64 {
                continue;
            }
            for sx in 0..src.width {
                let tx = x + sx as i64;
                if tx >= 0 && tx < self.width as i64 {
                    self.set(tx as u32, ty as u32, src.get(sx, sy));
                }
            }
        }
    }

    pub fn fill_rect(&mut self, x: i64, y: i64, w: u32, h: u32, c: [u8; 3]) {
        for yy in y.max(0)..(y + h as i64).min(self.height as i64) {
            for xx in x.max(0)..(x + w as i64).min(self.width as i64) {
                self.set(xx as u32, yy as u32, c);
            }
        }
    }

    /// Text in the pictures' font ([`crate::picture`]), `em` pixels per em,
    /// the top of its em box at (x, y).
    pub fn text(&mut self, x: i64, y: i64, s: &str, em: f64, c: [u8; 3]) {
        let (w, h) = (self.width, self.height);
        crate::picture::draw_text_on(&mut self.rgb, w, h, (x as i32, y as i32), s, em, c).expect("drawing text in memory with the shipped font");
    }

    /// A box-filtered copy `factor` times smaller on each side.
    pub fn downsample(&self, factor: u32) -> Image {
        if factor <= 1 {
            return self.clone();
        }
        let (w, h) = (self.width / factor, self.height / factor);
        let (f, stride) = (factor as usize, 3 * self.width as usize);
        let n = (factor * factor) as u32;
        let mut out = Image::new(w, h, [0; 3]);
        for y in 0..h as usize {
            let rows: Vec<&[u8]> = (0..f).map(|dy| &self.rgb[(y * f + dy) * stride..(y * f + dy + 1) * stride]).collect();
            let out_row = &mut out.rgb[3 * y * w as usize..3 * (y + 1) * w as usize];
            for (x, px) in out_row.chunks_exact_mut(3).enumerate() {
                let mut acc = [0u32; 3];
                for row in &rows {
                    for sample in row[3 * x * f..3 * (x + 1) * f].chunks_exact(3) {
                        for k in 0..3 {
                            acc[k] += sample[k] as u32;
                        }
                    }
                }
                px.copy_from_slice(&box_mean(acc, n));
            }
        }
        out
    }

    /// A copy of width `width` (height in proportion), box-filtered.
    pub fn resized_to_width(&self, width: u32) -> Image {
        let width = width.max(1).min(self.width);
        let height = ((self.height as u64 * width as u64 + self.width as u64 / 2) / self.width as u64).max(1) as u32;
        let mut out = Image::new(width, height, [0; 3]);
        let (sx, sy) = (self.width as f64 / width as f64, self.height as f64 / height as f64);
        for y in 0..height {
            let (y0, y1) = ((y as f64 * sy) as u32, (((y + 1) as f64 * sy).ceil() as u32).min(self.height).max((y as f64 * sy) as u32 + 1));
            for x in 0..width {
                let (x0, x1) = ((x as f64 * sx) as u32, (((x + 1) as f64 * sx).ceil() as u32).min(self.width).max((x as f64 * sx) as u32 + 1));
                let mut acc = [0u32; 3];
                for yy in y0..y1 {
                    for xx in x0..x1 {
                        let p = self.get(xx, yy);
                        for k in 0..3 {
                            acc[k] += p[k] as u32;
                        }
                    }
                }
                let n = (y1 - y0) * (x1 - x0);
                out.set(x, y, acc.map(|a| ((a + n / 2) / n) as u8));
            }
        }
        out
    }

    /// PNG bytes (8-bit RGB).
    pub fn encode_png(&self) -> Result<Vec<u8>, String> {
        encode_png(self.width, self.height, png::ColorType::Rgb, &self.rgb)
    }
}

pub use crate::picture::encode_png;

/// The rounded mean of `n` samples summed in `acc` (a shift when `n` is a
/// power of two: 2x2, 4x4), as every box filter of the pictures takes it.
#[inline]
pub fn box_mean(acc: [u32; 3], n: u32) -> [u8; 3] {
    acc.map(|a| if n.is_power_of_two() { (a + n / 2) >> n.trailing_zeros() } else { (a + n / 2) / n } as u8)
}

/// Writes bytes with the one output writer ([`crate::output`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    crate::output::write_atomic(path, bytes).map_err(|e| e.to_string())
}

/// Writes an image as PNG, atomically.
pub fn write_png(path: &Path, image: &Image) -> Result<(), String> {
    let bytes = image.encode_png().map_err(|e| format!("{}: cannot encode PNG: {e}", path.display()))?;
    write_atomic(path, &bytes)
}

/// The pixel grid a shot is rendered at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resolution {
    pub width: u32,
    pub height: u32,
    /// Pixel width / pixel height (RenderSettings `pixelAspectRatio`).
    pub pixel_aspect: f64,
}

impl Resolution {
    /// The render resolution (issue 5): the stage's RenderSettings
    /// `resolution`, else `--width` (default 1920) and the height from the
    /// aperture ratio. A `--width` given with RenderSettings keeps the
    /// settings' aspect.
    pub fn choose(settings: &RenderSettings, width: Option<u32>, camera: &PinholeCamera) -> Result<Resolution, String> {
        let par = if settings.pixel_aspect_ratio.is_finite() && settings.pixel_aspect_ratio > 0.0 { settings.pixel_aspect_ratio } else { 1.0 };
        let (w, h) = match (settings.resolution, width) {
            (Some((sw, sh)), None) => (sw, sh),
            (Some((sw, sh)), Some(w)) => (w, ((w as f64 * sh as f64 / sw as f64).round() as u32).max(1)),
            (None, w) => {
                let w = w.unwrap_or(DEFAULT_WIDTH);
                let h = (w as f64 * camera.vertical_aperture / camera.horizontal_aperture).round().max(1.0) as u32;
                (w, h)
            }
        };
        if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
            return Err(format!("render resolution {w} x {h} is not between 1 and {MAX_SIDE} pixels on each side"));
        }
        Ok(Resolution { width: w, height: h, pixel_aspect: if settings.resolution.is_some() { par } else { 1.0 } })
    }

    pub fn scaled(&self, factor: u32) -> Resolution {
        Resolution { width: self.width * factor, height: self.height * factor, pixel_aspect: self.pixel_aspect }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_means_round_half_up() {
        // 2x2: (sum + 2) >> 2; 3x3: (sum + 4) / 9.
        assert_eq!(box_mean([0, 6, 1020], 4), [0, 2, 255]);
        assert_eq!(box_mean([1, 5, 9], 4), [0, 1, 2]);
        assert_eq!(box_mean([13, 14, 2295], 9), [1, 2, 255]);
        let image = Image { width: 2, height: 2, rgb: vec![0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 4] };
        assert_eq!(image.downsample(2).rgb, vec![2, 2, 2]);
    }
}
