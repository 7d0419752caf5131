//! `usdstereo city` around the shot's own set (issue 15): the city keeps out
//! of the set's world bounds and clear of both eyes, checked by an
//! independent manifold3d computation (`tests/support/check_keepout.py`),
//! and its cost is bounded by what it keeps: an off-axis shot whose z_MPP
//! turns infinite under a 10^6 far plane stops at once with one line, or
//! finishes with --max-depth within the sff rule (`check_city.py`).
//!
//! The shots are the sample street (a set with buildings along a street)
//! and two built here with pxr (`tests/support/make_city_shots.py`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::util::*;

/// The shots of make_city_shots.py, in a fresh folder.
fn shots() -> (tempfile::TempDir, PathBuf) {
    let dir = tempdir();
    let r = py("tests/support/make_city_shots.py", [dir.path()]);
    assert_eq!(r.code, 0, "make_city_shots.py failed: {}", r.stderr);
    let p = dir.path().to_path_buf();
    (dir, p)
}

fn city(stage: &Path, out: &Path, args: &[&str]) -> (Run, Duration) {
    let mut all: Vec<String> = vec!["city".into(), stage.to_string_lossy().into(), "-o".into(), out.to_string_lossy().into()];
    all.extend(args.iter().map(|s| s.to_string()));
    let t = Instant::now();
    let run = usdstereo(&all);
    (run, t.elapsed())
}

/// The keep-out checker's exit code and report.
fn keepout(stage: &Path, layer: &Path, args: &[&str]) -> (i32, String, Value) {
    let json = layer.with_extension("keepout.json");
    let mut all: Vec<String> = vec![stage.to_string_lossy().into(), layer.to_string_lossy().into(), "--json".into(), json.to_string_lossy().into()];
    all.extend(args.iter().map(|s| s.to_string()));
    let r = py("tests/support/check_keepout.py", &all);
    assert!(r.code == 0 || r.code == 1, "check_keepout.py could not check {}: {}{}", layer.display(), r.stdout, r.stderr);
    (r.code, r.stdout.trim().to_string(), read_json(&json))
}

fn count(v: &Value, key: &str) -> usize {
    v[key].as_array().map(|a| a.len()).unwrap_or(0)
}

#[test]
fn street_city_keeps_out_of_the_set_and_still_obeys_sff() {
    let stage = sample("street_offaxis.usda");
    let dir = tempdir();
    let frames = ["--frames", "1001:1012"];
    let kept = dir.path().join("kept.usda");
    city(&stage, &kept, &frames).0.ok();
    let (code, line, report) = keepout(&stage, &kept, &frames);
    assert_eq!(code, 0, "the city overlaps the set: {line}\n{report}");
    assert!(report["set_prims"].as_u64().unwrap() >= 50, "{line}");
    assert!(report["flat_prims"].as_u64().unwrap() >= 1, "the street's ground is flat: {line}");
    // The rule still holds and the limit is still reached.
    let json = dir.path().join("sff.json");
    let r = py("tests/support/check_city.py", [stage.to_str().unwrap(), kept.to_str().unwrap(), "--sff", "0.95", "--frames", "1001:1012", "--min-fill", "0.95", "--json", json.to_str().unwrap()]);
    assert_eq!(r.code, 0, "check_city.py: {}{}", r.stdout, r.stderr);
    // The paper's behaviour builds through the set: the checker sees it.
    let through = dir.path().join("through.usda");
    city(&stage, &through, &["--frames", "1001:1012", "--no-keep-out"]).0.ok();
    let (code, line, report) = keepout(&stage, &through, &frames);
    assert_eq!(code, 1, "--no-keep-out should overlap the set: {line}");
    assert!(count(&report, "overlaps") > 10, "{line}");
}

#[test]
fn a_moving_pair_keeps_its_clearance_on_every_frame() {
    let (_d, dir) = shots();
    let stage = dir.join("zup_pair.usda");
    let layer = dir.join("zup.city.usda");
    city(&stage, &layer, &[]).0.ok();
    let (code, line, report) = keepout(&stage, &layer, &[]);
    assert_eq!(code, 0, "{line}\n{report}");
    // A wider clearance is honoured too (checked at that radius).
    let wide = dir.join("wide.city.usda");
    city(&stage, &wide, &["--clearance", "5", "--set-margin", "2"]).0.ok();
    let (code, line, _) = keepout(&stage, &wide, &["--clearance", "5", "--set-margin", "2"]);
    assert_eq!(code, 0, "{line}");
    // Without clearance or keep-out the camera passes through the city.
    let bare = dir.join("bare.city.usda");
    city(&stage, &bare, &["--clearance", "0", "--no-keep-out"]).0.ok();
    let (code, line, report) = keepout(&stage, &bare, &[]);
    assert_eq!(code, 1, "{line}");
    assert!(count(&report, "clearance") > 0, "{line}");
}

#[test]
fn keep_out_prims_are_kept_out_of_even_without_the_set() {
    let (_d, dir) = shots();
    let stage = dir.join("zup_pair.usda");
    let layer = dir.join("ko.city.usda");
    city(&stage, &layer, &["--no-keep-out", "--keep-out", "/World/Set/House_2_L", "--keep-out", "/World/Set/House_3_R"]).0.ok();
    let (code, line, report) = keepout(&stage, &layer, &["--no-set", "--keep-out", "/World/Set/House_2_L", "--keep-out", "/World/Set/House_3_R"]);
    assert_eq!(code, 0, "{line}\n{report}");
    assert_eq!(report["set_prims"].as_u64(), Some(2), "{line}");
    // A prim that is not there is one line naming it.
    let (run, _) = city(&stage, &layer, &["--keep-out", "/World/Nowhere"]);
    assert_eq!(run.code, 2);
    assert_eq!(run.stderr.trim().lines().count(), 1, "{}", run.stderr);
    assert!(run.stderr.contains("/World/Nowhere"), "{}", run.stderr);
    for bad in [["--set-margin", "-1"], ["--clearance", "nan"]] {
        let (run, _) = city(&stage, &layer, &bad);
        assert_eq!(run.code, 2, "{bad:?}");
        assert!(run.stderr.contains(bad[0]), "{bad:?}: {}", run.stderr);
    }
}

#[test]
fn infinite_zmpp_under_a_far_plane_of_a_million_stops_at_once_or_is_bounded() {
    let (_d, dir) = shots();
    let stage = dir.join("offaxis_infinite.usda");
    let layer = dir.join("inf.city.usda");
    // The stop comes from the survey, before any lot is laid out; how fast
    // (within 5 s) is measured by bench/city_infinite.py, not asserted here.
    let (run, _) = city(&stage, &layer, &[]);
    assert_eq!(run.code, 2, "{}{}", run.stdout, run.stderr);
    let line = run.stderr.trim();
    assert_eq!(line.lines().count(), 1, "{line}");
    // Under a far plane of 10^6 the blocks are what runs out first.
    for word in ["--max-blocks 4000", "--max-depth", "infinite", "street blocks"] {
        assert!(line.contains(word), "{word} not named: {line}");
    }
    assert!(!layer.exists(), "no layer is written when the city stops");
    // With room for the blocks, the buildings' budget stops it, named.
    let (run, _) = city(&stage, &layer, &["--max-blocks", "100000000", "--max-buildings", "1000"]);
    assert_eq!(run.code, 2, "{}{}", run.stdout, run.stderr);
    let line = run.stderr.trim();
    assert_eq!(line.lines().count(), 1, "{line}");
    for word in ["--max-buildings 1000", "--max-depth", "infinite"] {
        assert!(line.contains(word), "{word} not named: {line}");
    }
    assert!(!layer.exists(), "no layer is written when the city stops");
    // Bounded by --max-depth: finishes, said once, within the rule.
    let (run, _) = city(&stage, &layer, &["--max-depth", "2000"]);
    run.ok();
    assert_eq!(run.stdout.matches("z_MPP is infinite").count(), 1, "{}", run.stdout);
    assert_eq!(run.stdout.matches("auto, from the whole shot").count(), 1, "{}", run.stdout);
    let json = dir.join("sff.json");
    let r = py("tests/support/check_city.py", [stage.to_str().unwrap(), layer.to_str().unwrap(), "--sff", "0.95", "--max-depth", "2000", "--json", json.to_str().unwrap()]);
    assert_eq!(r.code, 0, "check_city.py: {}{}", r.stdout, r.stderr);
}

/// Curves and points are occupied space (issue 13 item 5): a thick
/// catmullRom cable and a cloud of wide points stand where the city builds
/// (a city made with --no-keep-out overlaps both), and by default the city
/// keeps out of the tubes and spheres they draw, as the independent checker
/// measures them with its own tube model.
#[test]
fn the_city_keeps_out_of_curves_and_points_as_drawn() {
    let dir = tempdir();
    let stage = dir.path().join("cables.usda");
    let r = py("tests/support/make_cable_set.py", [&stage]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let frames = ["--frames", "1001:1012"];
    let bare = dir.path().join("bare.usda");
    let mut args = frames.to_vec();
    args.push("--no-keep-out");
    city(&stage, &bare, &args).0.ok();
    let (code, line, report) = keepout(&stage, &bare, &frames);
    assert_eq!(code, 1, "{line}");
    let overlapped: std::collections::BTreeSet<&str> = report["overlaps"].as_array().unwrap().iter().filter_map(|o| o["prim"].as_str()).collect();
    for prim in ["/World/Cables/Cable", "/World/Particles/Cloud"] {
        assert!(overlapped.contains(prim), "{prim} does not stand where the city builds: {line}");
    }
    let kept = dir.path().join("kept.usda");
    city(&stage, &kept, &frames).0.ok();
    let (code, line, report) = keepout(&stage, &kept, &frames);
    assert_eq!(code, 0, "the city overlaps the set: {line}\n{report}");

    // What the city keeps out of is the drawn tube, not pxr's extent of the
    // control points, which the catmullRom span leaves by 2.5 m.
    let env = usdstereo::bridge::Environment::locate().unwrap();
    let mut bridge = usdstereo::bridge::Bridge::start(&env).unwrap();
    let req = usdstereo::bridge::SceneRequest { stage: stage.clone(), camera: None, frames: Some((1001.0, 1001.0)) };
    let what = usdstereo::bridge::bounds::BoundsRequest { set: true, exclude: vec!["/World/StereoCam".into()], keep_out: vec![] };
    let bounds = bridge.world_bounds(&req, &what).unwrap();
    for prim in ["/World/Cables/Cable", "/World/Particles/Cloud"] {
        let measured = bounds.iter().find(|b| b.path == prim).unwrap_or_else(|| panic!("{prim} is not measured"));
        let box_ = measured.boxes[0];
        let v = py_json("tests/support/tube_bounds.py", [stage.to_str().unwrap(), prim, "1001"]);
        let corner = |k: &str, i: usize| glam::DVec3::from_slice(&v[k][i].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>());
        let (lo, hi) = (corner("tube", 0), corner("tube", 1));
        // The reference's widened balls are 1e-9 of a radius outside the tube.
        let slack = 1e-6 * (hi - lo).length();
        assert!(box_.min.cmple(lo + slack).all() && box_.max.cmpge(hi - slack).all(), "{prim}: kept out of {box_:?}, draws {lo}..{hi}");
        if prim.ends_with("Cable") {
            assert!(hi.z > corner("pxr", 1).z + 200.0, "the cable no longer leaves pxr's box: {v}");
        }
    }
}
