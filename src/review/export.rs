//! The floating windows as 2D edges, for post tools that apply masks in the
//! image (`usdstereo annotate --export-2d`).
//!
//! A mask is the cross-section of its rivalry frustum at its depth; in its
//! own eye's image it is a full-height band at that image's outer edge (the
//! left mask at the left image's left edge, the right mask at the right
//! image's right edge), and it is outside the other eye's view. Its width in
//! pixels is the projection of the quad through the eye camera
//! ([`super::render::EyeView`]), the same projection the previews use, so a
//! 2D mask of that width reproduces the rendered one. `*_columns` counts the
//! pixel columns whose centres the mask covers (what the renderer blacks out).

use std::path::{Path, PathBuf};

use serde_json::{json, Value as Json};

use super::render::EyeView;
use super::{write_atomic, Resolution};
use crate::frustum::Side;
use crate::rig::StereoRig;
use crate::window::mask_quad;

/// One side of one frame, in the image of its own eye.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Edge2d {
    /// The mask depth (scene units), `None` without a mask.
    pub depth: Option<f64>,
    /// Width of the masked band in pixels (0 without a mask).
    pub pixels: f64,
    /// Pixel columns whose centre the band covers.
    pub columns: u32,
}

impl Edge2d {
    pub fn fraction(&self, width: u32) -> f64 {
        self.pixels / width as f64
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Frame2d {
    pub frame: f64,
    pub left: Edge2d,
    pub right: Edge2d,
}

/// The band one side's mask covers in its own eye.
pub fn edge(rig: &StereoRig, side: Side, depth: Option<f64>, res: &Resolution) -> Edge2d {
    let Some(d) = depth else { return Edge2d::default() };
    let Some(quad) = mask_quad(rig, side, d) else { return Edge2d { depth, ..Default::default() } };
    let view = EyeView::new(rig, side, res);
    let w = res.width as f64;
    let xs = quad.map(|p| view.project_rig(p).0);
    let (pixels, columns) = match side {
        Side::Left => {
            let e = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max).clamp(0.0, w);
            (e, if e > 0.5 { (e - 0.5).ceil() as u32 } else { 0 })
        }
        Side::Right => {
            let e = xs.iter().cloned().fold(f64::INFINITY, f64::min).clamp(0.0, w);
            let first = (e - 0.5).floor() as i64 + 1;
            (w - e, (res.width as i64 - first.max(0)).max(0) as u32)
        }
    };
    Edge2d { depth, pixels, columns }
}

/// Every frame's bands.
pub fn edges(rigs: &[StereoRig], left: &[Option<f64>], right: &[Option<f64>], res: &Resolution) -> Vec<Frame2d> {
    rigs.iter()
        .enumerate()
        .map(|(i, rig)| Frame2d { frame: rig.time, left: edge(rig, Side::Left, left[i], res), right: edge(rig, Side::Right, right[i], res) })
        .collect()
}

fn num(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.to_string() }
}

pub fn to_csv(frames: &[Frame2d], res: &Resolution) -> String {
    let mut out = String::from("frame,width,height,left_depth,left_px,left_columns,left_fraction,right_depth,right_px,right_columns,right_fraction\n");
    for f in frames {
        let d = |e: &Edge2d| e.depth.map(num).unwrap_or_default();
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            crate::scene::fmt_frame(f.frame),
            res.width,
            res.height,
            d(&f.left),
            num(f.left.pixels),
            f.left.columns,
            num(f.left.fraction(res.width)),
            d(&f.right),
            num(f.right.pixels),
            f.right.columns,
            num(f.right.fraction(res.width)),
        ));
    }
    out
}

pub fn to_json(frames: &[Frame2d], res: &Resolution, stage: &str, camera: &str) -> Json {
    let side = |e: &Edge2d| json!({"depth": e.depth, "px": e.pixels, "columns": e.columns, "fraction": e.fraction(res.width)});
    json!({
        "stage": stage,
        "camera": camera,
        "width": res.width,
        "height": res.height,
        "pixel_aspect_ratio": res.pixel_aspect,
        "edges": "left: masked band [0, px) of the left image; right: [width - px, width) of the right image",
        "frames": frames.iter().map(|f| json!({"frame": f.frame, "left": side(&f.left), "right": side(&f.right)})).collect::<Vec<_>>(),
    })
}

/// The files `--export-2d PATH` writes: by extension (`.csv`, `.json`), or
/// both (`PATH.csv` and `PATH.json`) when PATH has no extension.
pub fn export_paths(path: &Path) -> Result<(Option<PathBuf>, Option<PathBuf>), String> {
    match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()) {
        Some(e) if e == "csv" => Ok((Some(path.to_path_buf()), None)),
        Some(e) if e == "json" => Ok((None, Some(path.to_path_buf()))),
        None => {
            let mut c = path.as_os_str().to_owned();
            c.push(".csv");
            let mut j = path.as_os_str().to_owned();
            j.push(".json");
            Ok((Some(c.into()), Some(j.into())))
        }
        Some(e) => Err(format!("{}: --export-2d writes .csv or .json (or both, for a path without an extension), not .{e}", path.display())),
    }
}

/// Writes the export; returns the files written.
pub fn write(path: &Path, frames: &[Frame2d], res: &Resolution, stage: &str, camera: &str) -> Result<Vec<PathBuf>, String> {
    let (csv, js) = export_paths(path)?;
    let mut written = vec![];
    if let Some(c) = csv {
        write_atomic(&c, to_csv(frames, res).as_bytes())?;
        written.push(c);
    }
    if let Some(j) = js {
        let mut text = serde_json::to_string_pretty(&to_json(frames, res, stage, camera)).unwrap();
        text.push('\n');
        write_atomic(&j, text.as_bytes())?;
        written.push(j);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn export_paths_by_extension() {
        assert_eq!(export_paths(Path::new("a/m.csv")).unwrap(), (Some("a/m.csv".into()), None));
        assert_eq!(export_paths(Path::new("m.JSON")).unwrap(), (None, Some("m.JSON".into())));
        assert_eq!(export_paths(Path::new("out/masks")).unwrap(), (Some("out/masks.csv".into()), Some("out/masks.json".into())));
        assert!(export_paths(Path::new("m.txt")).is_err());
    }
}
