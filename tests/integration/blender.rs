//! Blender as a USD client: each sample shot's review stage imported with
//! Blender's own USD importer (bpy from PyPI, `make blender`), which ignores
//! animated `visibility`. On every frame each mask quad, projected through
//! the imported eye cameras with Blender's camera model, must be as wide as
//! `--export-2d` says, 0 px on mask-free frames; and in Workbench renders of
//! one violating and one mask-free frame per eye the black strip must be the
//! export's pixel columns (`tests/support/blender_interop.py` measures).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use crate::util::*;

/// Largest difference, in pixels at the export's width, between the mask
/// width Blender's camera model gives and the export's (issue 14: 0.5 px;
/// measured: below 0.002 px, the f32 points' rounding).
const WIDTH_TOLERANCE_PX: f64 = 0.5;

/// Largest difference in black columns between a render and the export's
/// `*_columns`: one column, for a mask edge that falls within float rounding
/// of a pixel centre. A mask-free frame must have none.
const COLUMN_TOLERANCE: i64 = 1;

fn blender_python() -> PathBuf {
    let p = root().join(".venv-blender/bin/python");
    assert!(p.exists(), "{} is missing: run `make blender` (make test does) to install bpy for the Blender interop test", p.display());
    p
}

/// Annotates `shot` (extra annotate flags in `extra`), imports the review
/// stage into Blender and returns what it measured.
fn blender_measures(shot: &str, extra: &[&str], render: bool) -> (tempfile::TempDir, Value) {
    let python = blender_python();
    let dir = tempdir();
    let p = |f: &str| dir.path().join(f).to_string_lossy().into_owned();
    let stage = sample(shot);
    let mut args = vec!["annotate".to_string(), stage.to_string_lossy().into(), "-q".into(), "-o".into(), p("shot.stereo.usda"), "--review".into(), p("review.usda"), "--export-2d".into(), p("masks.csv")];
    args.extend(extra.iter().map(|s| s.to_string()));
    usdstereo(&args).ok();
    let mut cmd = Command::new(python);
    cmd.arg(root().join("tests/support/blender_interop.py")).args([p("review.usda"), p("masks.csv"), p("blender")]);
    if !render {
        cmd.arg("--no-render");
    }
    let out = cmd.current_dir(dir.path()).output().expect("run Blender's Python");
    assert!(out.status.success(), "{shot}: blender_interop.py failed:\n{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    let result = read_json(Path::new(&p("blender/blender.json")));
    (dir, result)
}

/// Every frame and side: Blender's visible width against the export's, the
/// mask outside the other eye; both masked and mask-free frame-sides occur.
fn widths_match(shot: &str, result: &Value) {
    let (mut masked, mut free) = (0, 0);
    for f in result["frames"].as_array().unwrap() {
        let frame = f["frame"].as_f64().unwrap();
        for side in ["left", "right"] {
            let e = &f[side];
            let (export, blender, other) = (e["export_px"].as_f64().unwrap(), e["blender_px"].as_f64().unwrap(), e["in_other_eye_px"].as_f64().unwrap());
            assert!((export - blender).abs() <= WIDTH_TOLERANCE_PX, "{shot} frame {frame} {side}: Blender shows {blender} px, --export-2d says {export} px");
            assert!(other <= WIDTH_TOLERANCE_PX, "{shot} frame {frame} {side}: the mask covers {other} px of the other eye's image");
            if export > 0.0 {
                masked += 1;
            } else {
                free += 1;
            }
        }
    }
    assert!(masked > 0 && free > 0, "{shot}: {masked} masked and {free} mask-free frame-sides; the test needs both");
}

/// The renders: the black strip at the eye's outer edge is the export's
/// columns, none on the mask-free frame; one violating and one mask-free
/// frame per eye, where the shot has such frames for that eye (the left eye
/// of `instancing.usda` violates on every frame).
fn renders_match(shot: &str, result: &Value) {
    let renders = result["renders"].as_array().unwrap();
    let frames = result["frames"].as_array().unwrap();
    for eye in ["left", "right"] {
        let of_eye: Vec<&Value> = renders.iter().filter(|r| r["eye"] == eye).collect();
        let has = |masked: bool| frames.iter().any(|f| (f[eye]["export_px"].as_f64().unwrap() > 0.0) == masked);
        let rendered = |masked: bool| of_eye.iter().any(|r| (r["export_columns"].as_i64().unwrap() > 0) == masked);
        assert_eq!(rendered(true), has(true), "{shot}: a violating {eye} frame rendered iff the shot has one");
        assert_eq!(rendered(false), has(false), "{shot}: a mask-free {eye} frame rendered iff the shot has one");
    }
    let masked = renders.iter().filter(|r| r["export_columns"].as_i64().unwrap() > 0).count();
    assert!(masked > 0 && masked < renders.len(), "{shot}: the renders need both violating and mask-free frames");
    for r in renders {
        let (want, got) = (r["export_columns"].as_i64().unwrap(), r["black_columns"].as_i64().unwrap());
        let (eye, frame, image) = (&r["eye"], &r["frame"], &r["image"]);
        if want == 0 {
            assert_eq!(got, 0, "{shot} {eye} frame {frame}: a {got}-column black strip on a mask-free frame ({image})");
        } else {
            assert!((want - got).abs() <= COLUMN_TOLERANCE, "{shot} {eye} frame {frame}: {got} black columns, the export says {want} ({image})");
        }
    }
}

fn blender_shows_the_exported_masks(shot: &str) {
    let (_dir, result) = blender_measures(shot, &[], true);
    widths_match(shot, &result);
    renders_match(shot, &result);
}

#[test]
fn blender_street_offaxis() {
    blender_shows_the_exported_masks("street_offaxis.usda");
}

#[test]
fn blender_pair_zup() {
    blender_shows_the_exported_masks("pair_zup.usda");
}

#[test]
fn blender_toein_rig() {
    blender_shows_the_exported_masks("toein_rig.usda");
}

#[test]
fn blender_instancing() {
    blender_shows_the_exported_masks("instancing.usda");
}

/// The smooth mode eases masks back to the frame edge; between masks Blender
/// still sees nothing where the export says 0 px.
#[test]
fn blender_street_offaxis_smooth() {
    let (_dir, result) = blender_measures("street_offaxis.usda", &["--mask-mode", "smooth"], false);
    widths_match("street_offaxis.usda (smooth)", &result);
}
