//! `usdstereo check`: manifold3d referees the tool's booleans through pyo3.

use crate::util::*;

#[test]
fn check_passes_on_every_sample_stage() {
    for shot in ["street_offaxis.usda", "pair_zup.usda", "toein_rig.usda", "instancing.usda"] {
        let dir = tempdir();
        let report = dir.path().join("check.json");
        let r = usdstereo(["check", sample(shot).to_str().unwrap(), "--report", report.to_str().unwrap()]);
        assert_eq!(r.code, 0, "{shot}: {}\n{}", r.stdout, r.stderr);
        assert!(r.stdout.contains("all booleans agree"), "{shot}: {}", r.stdout);
        let v = read_json(&report);
        assert_eq!(v["disagreements"], 0);
        assert!(v["refereed"].as_u64().unwrap() > 0, "{shot}: nothing was refereed");
        assert!(v["masks_checked"].as_u64().unwrap() > 0, "{shot}: no mask was refereed");
        // Per frame and side: both numbers and their difference.
        let frame = v["frames"].as_array().unwrap().iter().find(|f| f["left"]["tool_d_min"].is_number()).unwrap();
        assert!(frame["left"]["referee_d_min"].is_number() && frame["left"]["difference"].is_number());
    }
}

#[test]
fn the_check_fails_when_the_tool_is_wrong() {
    let stage = sample("street_offaxis.usda");
    // A d_min 1 % too deep: the frame, side, prim and both numbers are named.
    let r = usdstereo(["check", stage.to_str().unwrap(), "--inject", "dmin"]);
    assert_eq!(r.code, 1, "{}\n{}", r.stdout, r.stderr);
    let line = r.stdout.lines().find(|l| l.contains("DISAGREE")).expect("a disagreement line");
    assert!(line.contains("1009") && line.contains("right") && line.contains("/World/Props/PopUpSign") && line.contains("(tool) vs"), "{line}");
    // A violating prim dropped, as a wrong cull would.
    let r = usdstereo(["check", stage.to_str().unwrap(), "--inject", "cull"]);
    assert_eq!(r.code, 1);
    assert!(r.stdout.contains("but the tool missed it"), "{}", r.stdout);
}

#[test]
fn annotate_verify_referees_what_it_wrote() {
    let dir = tempdir();
    let out = dir.path().join("t.stereo.usda");
    let r = usdstereo(["annotate", sample("toein_rig.usda").to_str().unwrap(), "-o", out.to_str().unwrap(), "--verify"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("all booleans agree"));
    assert!(out.is_file());
}

#[test]
fn check_refuses_bad_input_in_one_line() {
    let r = usdstereo(["check", "/nonexistent/shot.usda"]);
    assert_eq!(r.code, 2);
    assert_eq!(r.stderr.lines().count(), 1, "{}", r.stderr);
    // No virtualenv: a clear message, not a crash.
    let mut cmd = std::process::Command::new(bin());
    let o = cmd
        .args(["check", sample("toein_rig.usda").to_str().unwrap()])
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .env("USDSTEREO_PYTHON", "/nonexistent/venv/bin/python")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.starts_with("usdstereo: error: ") && err.contains("make setup"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn check_city_referees_the_cuts_against_z_sff() {
    let dir = tempdir();
    for (shot, sff) in [("street_offaxis.usda", "0.8"), ("toein_rig.usda", "0.5")] {
        let city = dir.path().join(format!("{shot}.city.usda"));
        // The paper's city (the toe-in shot is a few metres deep: within the
        // default clearance and keep-out nothing would be left to referee).
        usdstereo(["city", sample(shot).to_str().unwrap(), "--sff", sff, "-q", "-o", city.to_str().unwrap(), "--no-keep-out", "--clearance", "0"]).ok();
        let report = dir.path().join("city_check.json");
        let frames: &[&str] = if shot.starts_with("street") { &["--frames", "1001:1004"] } else { &[] };
        let mut args = vec!["check".to_string(), sample(shot).to_string_lossy().into(), "--city".into(), city.to_string_lossy().into(), "--report".into(), report.to_string_lossy().into()];
        args.extend(frames.iter().map(|s| s.to_string()));
        let r = usdstereo(&args);
        assert_eq!(r.code, 0, "{shot}: {}\n{}", r.stdout, r.stderr);
        assert!(r.stdout.contains("all cuts agree"), "{}", r.stdout);
        let v = read_json(&report);
        assert!(v["refereed"].as_u64().unwrap() > 0, "{shot}: no cut was refereed");
        for f in v["frames"].as_array().unwrap() {
            if let (Some(t), Some(m)) = (f["tool_deepest"].as_f64(), f["referee_deepest"].as_f64()) {
                assert!(t <= f["limit"].as_f64().unwrap() * (1.0 + 1e-6) && m <= f["limit"].as_f64().unwrap() * (1.0 + 1e-6), "{f}");
            }
        }
    }
}

#[test]
fn check_city_finds_a_city_made_for_another_limit() {
    // A city made at sff 0.95 claims (in its layer) sff 0.95; the same
    // geometry recorded as sff 0.5 must be caught: rewrite the record.
    let dir = tempdir();
    let city = dir.path().join("c.usda");
    usdstereo(["city", sample("toein_rig.usda").to_str().unwrap(), "--sff", "0.95", "-q", "-o", city.to_str().unwrap()]).ok();
    let text = std::fs::read_to_string(&city).unwrap().replace("double sff = 0.95", "double sff = 0.5");
    assert!(text.contains("double sff = 0.5"), "the layer records sff as expected");
    std::fs::write(&city, text).unwrap();
    let r = usdstereo(["check", sample("toein_rig.usda").to_str().unwrap(), "--city", city.to_str().unwrap()]);
    assert_eq!(r.code, 1, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("outside Z_sff"), "{}", r.stdout);
}

/// Issue 12's case: a valid off-axis Y-up shot built with pxr whose
/// convergence pulls out and back in, with an open ground and an open wall
/// met at grazing angles and a box riding just in front of the screen (mask
/// sections that are slivers). A correct tool and the referee agree to the
/// contract's 1e-6 on every frame; the referee's own frusta catch a tool
/// whose frusta are wrong.
#[test]
fn check_agrees_to_1e6_on_animated_convergence_and_catches_a_wrong_frustum() {
    let dir = tempdir();
    let shot = dir.path().join("convergence.usda");
    let made = py("tests/support/make_convergence_shot.py", [shot.to_str().unwrap()]);
    assert_eq!(made.code, 0, "{}", made.stderr);
    let shot = shot.to_str().unwrap();

    // The shot has what the case needs: masks within 5 % of the screen.
    let annotated = dir.path().join("a.json");
    let out = dir.path().join("a.stereo.usda");
    let r = usdstereo(["annotate", shot, "-q", "-o", out.to_str().unwrap(), "--report", annotated.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let a = read_json(&annotated);
    let slivers = a["frames"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|f| ["left", "right"].map(|s| (f["convergence"].as_f64().unwrap(), f[s]["mask_depth"].as_f64())))
        .filter(|(c, d)| d.is_some_and(|d| (c - d) / c < 0.05))
        .count();
    assert!(slivers >= 3, "only {slivers} masks stand within 5 % of the screen");

    let report = dir.path().join("check.json");
    let r = usdstereo(["check", shot, "--report", report.to_str().unwrap()]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let v = read_json(&report);
    assert_eq!(v["disagreements"], 0);
    assert_eq!(v["tolerances"]["relative"], 1e-6);
    assert_eq!(v["tolerances"]["mask_relative"], 1e-6);
    assert!(v["masks_checked"].as_u64().unwrap() >= 40, "{}", v["masks_checked"]);
    assert!(v["open_surfaces"].as_u64().unwrap() > 0, "the open ground and wall were not refereed");

    // The referee places the eyes itself for every mode and pivot.
    for (mode, pivot) in [("offAxis", "left"), ("toeIn", "right"), ("parallel", "center")] {
        let variant = dir.path().join(format!("{mode}_{pivot}.usda"));
        let made = py("tests/support/make_convergence_shot.py", [variant.to_str().unwrap(), "--mode", mode, "--pivot", pivot]);
        assert_eq!(made.code, 0, "{}", made.stderr);
        let r = usdstereo(["check", variant.to_str().unwrap(), "-q"]);
        assert_eq!(r.code, 0, "{mode} {pivot}: {}\n{}", r.stdout, r.stderr);
    }

    // Eyes 1 % of the aperture off: detection and masks move, the referee's
    // own frusta do not.
    for stage in [shot, sample("pair_zup.usda").to_str().unwrap()] {
        let r = usdstereo(["check", stage, "--inject", "frustum"]);
        assert_eq!(r.code, 1, "{stage}: {}\n{}", r.stdout, r.stderr);
        assert!(r.stdout.contains("DISAGREE"), "{stage}: {}", r.stdout);
    }
}
