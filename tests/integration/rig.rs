//! `usdstereo rig` end to end: the solved layer composed over each sample
//! shot and read back through pxr by the independent reference
//! (`tests/support/reference_rig.py`), whose own exact bracket of the solved
//! rig must be within budget on every frame; the interaxial eases at the
//! rate and stays within 90 % of the rate-limited envelope; the other
//! commands run on the composed shot.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::*;

/// Relative slack of the checks: the layer stores `float`s.
const TOL: f64 = 1e-5;

/// A stage composing `rig` over `shot`, with the shot's frame range.
fn composed(dir: &Path, rig: &Path, shot: &Path, range: (f64, f64)) -> PathBuf {
    let path = dir.join("composed.usda");
    let text = format!(
        "#usda 1.0\n(\n    startTimeCode = {}\n    endTimeCode = {}\n    subLayers = [@{}@, @{}@]\n)\n",
        range.0,
        range.1,
        rig.display(),
        std::fs::canonicalize(shot).unwrap().display()
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::INFINITY)
}

/// Runs the solve on `shot` with `args`, then checks the reference's
/// bracket of the solved rig frame by frame. Returns (report, reference).
fn solve_and_check(shot: &Path, args: &[&str], budgets: impl Fn(&Value) -> (f64, f64), rate: f64) -> (Value, Value, tempfile::TempDir) {
    let dir = tempdir();
    let out = dir.path().join("shot.rig.usda");
    let report = dir.path().join("rig.json");
    let mut cmd: Vec<String> = vec!["rig".into(), shot.to_string_lossy().into(), "-o".into(), out.to_string_lossy().into(), "--report".into(), report.to_string_lossy().into()];
    cmd.extend(args.iter().map(|s| s.to_string()));
    usdstereo(&cmd).ok();
    let rep = read_json(&report);
    let frames = rep["frames"].as_array().unwrap();
    let range = (f(&frames[0]["frame"]), f(&frames[frames.len() - 1]["frame"]));
    let stage = composed(dir.path(), &out, shot, range);
    let reference = py_json("tests/support/reference_rig.py", [stage.to_string_lossy().to_string()]);
    let rf = reference["frames"].as_array().unwrap();
    assert_eq!(rf.len(), frames.len());
    let cap = f(&rep["max_interaxial"]);
    let mut t_max = vec![];
    for (r, mine) in rf.iter().zip(frames) {
        let (pos, neg) = budgets(r);
        let (t, k, ws) = (f(&r["interaxial"]), f(&r["k"]), f(&r["screen_width"]));
        // The layer's values are what the report says were solved.
        assert!((t - f(&mine["interaxial_after"])).abs() <= TOL * t, "frame {}: t {t} vs {}", r["frame"], mine["interaxial_after"]);
        let u = r["convergence"].as_f64().map_or(0.0, |c| 1.0 / c);
        let p = |z: f64| k * t * ws * (u - if z.is_finite() { 1.0 / z } else { 0.0 });
        match (r["near"].as_f64(), r["far"].as_f64()) {
            (Some(n), Some(fa)) => {
                assert!(p(fa) <= pos * (1.0 + TOL), "frame {}: far parallax {} over the budget {pos}", r["frame"], p(fa));
                assert!(p(n) >= -neg * (1.0 + TOL), "frame {}: near parallax {} over the budget -{neg}", r["frame"], p(n));
                // The tool's bracket of its solved rig is the reference's.
                let b = &mine["bracket_after"];
                assert!((f(&b["near"]) - n).abs() <= 1e-6 * n && (f(&b["far"]) - fa).abs() <= 1e-6 * fa, "frame {}: bracket {b} vs [{n}, {fa}]", r["frame"]);
                let spread = 1.0 / n - 1.0 / fa;
                t_max.push(if spread > 0.0 { ((pos + neg) / (k * ws * spread)).min(cap) } else { cap });
            }
            _ => {
                assert!(p(f64::INFINITY) <= pos * (1.0 + TOL));
                t_max.push(cap);
            }
        }
    }
    // The ease: at most `rate` of itself per frame, and at least 90 % of the
    // rate-limited envelope of the per-frame maxima.
    let t: Vec<f64> = rf.iter().map(|r| f(&r["interaxial"])).collect();
    for w in t.windows(2) {
        assert!((w[1] - w[0]).abs() <= rate * w[0].min(w[1]) * (1.0 + TOL), "the interaxial jumps {} -> {}", w[0], w[1]);
    }
    if !args.contains(&"--keep") && !args.contains(&"--converge-on") {
        for (i, ti) in t.iter().enumerate() {
            let env = t_max.iter().enumerate().map(|(g, m)| m * (1.0 + rate).powi((i as i32 - g as i32).abs())).fold(f64::INFINITY, f64::min);
            assert!(*ti >= 0.9 * env * (1.0 - TOL), "frame {i}: t {ti} below 90% of the envelope {env}");
        }
    }
    (rep, reference, dir)
}

/// The budgets of a reference frame by the shot's attributes: positive
/// stereo:maxPositiveParallax, negative stereo:maxNegativeParallax else 2 %.
fn authored(r: &Value) -> (f64, f64) {
    (f(&r["max_positive_parallax"]), r["max_negative_parallax"].as_f64().unwrap_or(0.02 * f(&r["screen_width"])))
}

#[test]
fn rig_solves_a_stereo_camera_api_shot() {
    let (rep, _, _dir) = solve_and_check(&sample("street_offaxis.usda"), &[], authored, 0.02);
    assert!(rep["iterations"].as_u64().unwrap() >= 1);
}

#[test]
fn rig_solves_a_pivot_left_rig_with_budgets_in_metres_and_percent() {
    let budgets = |r: &Value| (0.01 * f(&r["screen_width"]), 0.05);
    solve_and_check(&sample("instancing.usda"), &["--positive-budget", "1%", "--negative-budget", "0.05", "--ease-rate", "0.05"], budgets, 0.05);
}

#[test]
fn rig_solves_a_stereo_role_pair() {
    let (_, reference, _dir) = solve_and_check(&sample("pair_zup.usda"), &[], authored, 0.02);
    // Still an off-axis pair.
    assert!(reference["frames"].as_array().unwrap().iter().all(|r| r["convergence"].as_f64().is_some()));
}

#[test]
fn rig_solves_a_toe_in_rig_in_off_axis_terms() {
    solve_and_check(&sample("toein_rig.usda"), &[], authored, 0.02);
}

#[test]
fn rig_keeps_the_interaxial_or_converges_on_a_prim() {
    let shot = sample("street_offaxis.usda");
    let (rep, _, _dir) = solve_and_check(&shot, &["--keep", "convergence"], authored, 0.02);
    for fr in rep["frames"].as_array().unwrap() {
        assert!((f(&fr["convergence_after"]) - f(&fr["convergence_before"])).abs() <= TOL * f(&fr["convergence_before"]));
    }
    // Converging on the buildings' centre: the budget still holds.
    let (rep, _, _dir) = solve_and_check(&shot, &["--converge-on", "/World/Buildings", "--converge-at", "centre"], authored, 0.02);
    let c: Vec<f64> = rep["frames"].as_array().unwrap().iter().map(|fr| f(&fr["convergence_after"])).collect();
    assert!(c.windows(2).any(|w| w[0] != w[1]), "the centre moves over the shot, so does the convergence: {c:?}");
    let r = usdstereo(["rig", shot.to_str().unwrap(), "--converge-on", "/World/NoSuchPrim", "-o", "/tmp/never.rig.usda"]);
    assert_eq!(r.code, 2, "{}", r.stderr);
    assert!(r.stderr.contains("/World/NoSuchPrim") && r.stderr.lines().count() == 1, "{}", r.stderr);
}

#[test]
fn annotate_city_and_check_run_on_the_solved_shot() {
    let shot = sample("street_offaxis.usda");
    let (_, _, dir) = solve_and_check(&shot, &[], authored, 0.02);
    let stage = dir.path().join("composed.usda");
    let stereo = dir.path().join("composed.stereo.usda");
    usdstereo(["annotate", stage.to_str().unwrap(), "-o", stereo.to_str().unwrap()]).ok();
    let city = dir.path().join("composed.city.usda");
    usdstereo(["city", stage.to_str().unwrap(), "-o", city.to_str().unwrap(), "--max-buildings", "20000"]).ok();
    let check = usdstereo(["check", stage.to_str().unwrap(), "--city", city.to_str().unwrap()]);
    assert_eq!(check.code, 0, "{}\n{}", check.stdout, check.stderr);
    // `report` with the rig layer draws the solve, before and after.
    let folder = dir.path().join("report");
    let rig = dir.path().join("shot.rig.usda");
    let r = usdstereo(["report", shot.to_str().unwrap(), "--layer", rig.to_str().unwrap(), "--frames", "1028:1031", "-o", folder.to_str().unwrap()]);
    r.ok();
    for name in ["rig_solve.png", "rig_solve.svg", "index.html"] {
        assert!(folder.join(name).is_file(), "{name} missing: {}", r.stdout);
    }
    let page = std::fs::read_to_string(folder.join("index.html")).unwrap();
    assert!(page.contains("<h2>Rig solve</h2>") && page.contains("src=\"rig_solve.svg\"") && page.contains("href=\"rig_solve.png\""), "the page does not show the rig solve");
}

#[test]
fn the_visible_bracket_lies_within_the_exact_one_and_holds_its_budget() {
    let shot = sample("street_offaxis.usda");
    let dir = tempdir();
    let (out, report) = (dir.path().join("v.rig.usda"), dir.path().join("v.json"));
    usdstereo(["rig", shot.to_str().unwrap(), "--bracket", "visible", "--width", "320", "-o", out.to_str().unwrap(), "--report", report.to_str().unwrap()]).ok();
    let rep = read_json(&report);
    let frames = rep["frames"].as_array().unwrap();
    let range = (f(&frames[0]["frame"]), f(&frames[frames.len() - 1]["frame"]));
    let stage = composed(dir.path(), &out, &shot, range);
    let reference = py_json("tests/support/reference_rig.py", [stage.to_string_lossy().to_string()]);
    for (r, mine) in reference["frames"].as_array().unwrap().iter().zip(frames) {
        let (b, p) = (&mine["bracket_after"], &mine["parallax_after"]);
        // What an eye sees is part of what is in its frustum (the z-buffer
        // stores depths as f32).
        assert!(f(&b["near"]) >= f(&r["near"]) * (1.0 - 1e-5) && f(&b["far"]) <= f(&r["far"]) * (1.0 + 1e-5), "frame {}: {b} vs [{}, {}]", r["frame"], r["near"], r["far"]);
        assert!(f(&p[1]) <= f(&mine["positive_budget"]) * (1.0 + TOL) && f(&p[0]) >= -f(&mine["negative_budget"]) * (1.0 + TOL), "frame {}: {p}", r["frame"]);
    }
    // A budget that is not one is one line, exit 2.
    let r = usdstereo(["rig", shot.to_str().unwrap(), "--positive-budget", "0%"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("0%") && r.stderr.lines().count() == 1, "{}", r.stderr);
}
