//! Combining the two eyes: red-cyan anaglyphs (as the paper's figures),
//! side-by-side pairs, thumbnails and contact sheets.

use super::Image;

/// A red-cyan colour anaglyph: red from the left eye, green and blue from the
/// right eye (red filter over the left eye, cyan over the right), channel
/// for channel, unchanged.
pub fn anaglyph(left: &Image, right: &Image) -> Image {
    assert_eq!((left.width, left.height), (right.width, right.height), "eyes of one size");
    let mut out = left.clone();
    for (o, r) in out.rgb.chunks_exact_mut(3).zip(right.rgb.chunks_exact(3)) {
        o[1] = r[1];
        o[2] = r[2];
    }
    out
}

/// The left eye on the left, the right eye on the right (parallel viewing).
pub fn side_by_side(left: &Image, right: &Image) -> Image {
    let mut out = Image::new(left.width + right.width, left.height.max(right.height), [0; 3]);
    out.blit(left, 0, 0);
    out.blit(right, left.width as i64, 0);
    out
}

/// One tile of a contact sheet.
pub struct Tile {
    pub image: Image,
    pub label: String,
    /// Drawn with a red frame (a frame that violates).
    pub flagged: bool,
}

/// Tiles in a grid, `columns` wide, each with its label under it.
pub fn contact_sheet(tiles: &[Tile], columns: usize) -> Image {
    const GAP: u32 = 8;
    const LABEL: u32 = 14;
    // Capitals 8 px high (0.73 em), the baseline 8.4 px below the top:
    // descenders stay inside the label's 14 px.
    const LABEL_EM: f64 = 11.0;
    let columns = columns.max(1).min(tiles.len().max(1));
    let rows = tiles.len().div_ceil(columns).max(1);
    let tw = tiles.iter().map(|t| t.image.width).max().unwrap_or(1);
    let th = tiles.iter().map(|t| t.image.height).max().unwrap_or(1);
    let width = GAP + columns as u32 * (tw + GAP);
    let height = GAP + rows as u32 * (th + LABEL + GAP);
    let mut out = Image::new(width, height, [32, 32, 36]);
    for (i, t) in tiles.iter().enumerate() {
        let (c, r) = ((i % columns) as u32, (i / columns) as u32);
        let x = (GAP + c * (tw + GAP)) as i64;
        let y = (GAP + r * (th + LABEL + GAP)) as i64;
        if t.flagged {
            out.fill_rect(x - 3, y - 3, t.image.width + 6, t.image.height + 6, [220, 40, 40]);
        }
        out.blit(&t.image, x, y);
        out.text(x, y + th as i64 + 2, &t.label, LABEL_EM, if t.flagged { [255, 120, 120] } else { [230, 230, 230] });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channels_come_from_the_right_eyes() {
        let mut l = Image::new(2, 1, [10, 20, 30]);
        l.set(1, 0, [200, 201, 202]);
        let r = Image::new(2, 1, [40, 50, 60]);
        let a = anaglyph(&l, &r);
        assert_eq!(a.get(0, 0), [10, 50, 60]);
        assert_eq!(a.get(1, 0), [200, 50, 60]);
        let s = side_by_side(&l, &r);
        assert_eq!((s.width, s.get(1, 0), s.get(2, 0)), (4, [200, 201, 202], [40, 50, 60]));
    }
}
