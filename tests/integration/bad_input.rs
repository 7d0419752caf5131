//! Bad input: one clear line on stderr naming what is wrong, exit code 2,
//! and an existing output layer left exactly as it was.

use std::path::Path;

use crate::util::*;

/// Runs annotate on `stage` over an existing output and checks the refusal.
#[track_caller]
fn refused(stage: &Path, extra: &[&str], expect: &[&str]) {
    let dir = tempdir();
    let out = dir.path().join("existing.stereo.usda");
    std::fs::write(&out, b"#usda 1.0\n# an earlier, good layer\n").unwrap();
    let mut args: Vec<String> = vec!["annotate".into(), stage.to_string_lossy().into(), "-o".into(), out.to_string_lossy().into()];
    args.extend(extra.iter().map(|s| s.to_string()));
    let r = usdstereo(&args);
    assert_eq!(r.code, 2, "expected exit 2 for {}: stdout {} stderr {}", stage.display(), r.stdout, r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line on stderr, got: {}", r.stderr);
    assert!(lines[0].starts_with("usdstereo: error: "), "{}", lines[0]);
    for e in expect {
        assert!(lines[0].contains(e), "'{}' does not mention '{e}'", lines[0]);
    }
    assert!(!r.stderr.contains("Traceback") && !r.stderr.contains("panicked"));
    assert_eq!(std::fs::read(&out).unwrap(), b"#usda 1.0\n# an earlier, good layer\n", "the existing output was touched");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name() != "existing.stereo.usda").collect();
    assert!(leftovers.is_empty(), "temporary files left behind: {leftovers:?}");
}

#[test]
fn missing_and_unreadable_stages() {
    refused(Path::new("/nonexistent/shot.usda"), &[], &["/nonexistent/shot.usda", "no such file"]);
    refused(&bad_stage("malformed.usda"), &[], &["malformed.usda", "not a readable USD stage"]);
    refused(&bad_stage("not_usd.usda"), &[], &["not_usd.usda", "not a readable USD stage"]);
    // A shot that does not compose is refused as such with --strict (without
    // it the run goes on: tests/integration/composition.rs).
    refused(&bad_stage("missing_sublayer.usda"), &["--strict"], &["does_not_exist.usda"]);
    refused(&bad_stage("missing_reference.usda"), &["--strict"], &["no_such_asset.usda"]);
}

#[test]
fn camera_problems() {
    refused(&bad_stage("no_camera.usda"), &[], &["no_camera.usda", "no stereo camera"]);
    refused(&bad_stage("two_cameras.usda"), &[], &["several stereo cameras", "/World/Cam", "/World/Cam2", "--camera"]);
    // The API on a prim that is no camera is refused, found by the search
    // or named by --camera, even beside a good camera.
    refused(&bad_stage("api_on_xform.usda"), &[], &["/World/Rig", "StereoCameraAPI is on a Xform prim", "Camera prims only"]);
    refused(&bad_stage("api_on_xform.usda"), &["--camera", "/World/Rig"], &["/World/Rig", "StereoCameraAPI is on a Xform prim"]);
    refused(&bad_stage("good_rig.usda"), &["--camera", "/World/Nope"], &["no prim at /World/Nope"]);
    refused(&bad_stage("orthographic.usda"), &[], &["/World/Cam", "orthographic"]);
    refused(&bad_stage("bad_mode_token.usda"), &[], &["stereo:convergenceMode", "sideways"]);
    refused(&bad_stage("missing_interaxial.usda"), &[], &["/World/Cam", "stereo:interaxial", "not authored"]);
}

#[test]
fn bad_rig_values() {
    refused(&bad_stage("zero_interaxial.usda"), &[], &["/World/Cam", "stereo:interaxial is 0", "> 0"]);
    refused(&bad_stage("negative_interaxial.usda"), &[], &["stereo:interaxial is -0.065"]);
    refused(&bad_stage("zero_convergence.usda"), &[], &["stereo:convergenceDistance is 0"]);
    refused(&bad_stage("negative_convergence.usda"), &[], &["stereo:convergenceDistance is -5"]);
    refused(&bad_stage("nan_interaxial.usda"), &[], &["stereo:interaxial is NaN"]);
    refused(&bad_stage("inf_convergence_frame2.usda"), &[], &["stereo:convergenceDistance is inf at frame 2"]);
    refused(&bad_stage("good_rig.usda"), &["--screen-width", "-3"], &["--screen-width"]);
    refused(&bad_stage("good_rig.usda"), &["--max-parallax", "nan"], &["--max-parallax"]);
}

#[test]
fn bad_meshes_name_the_prim() {
    refused(&bad_stage("mesh_index_out_of_range.usda"), &[], &["/World/Bad", "faceVertexIndices[2] = 7"]);
    refused(&bad_stage("mesh_negative_index.usda"), &[], &["/World/Bad", "= -1"]);
    refused(&bad_stage("mesh_count_mismatch.usda"), &[], &["/World/Bad", "faceVertexCounts"]);
}

#[test]
fn bad_frame_ranges() {
    refused(&bad_stage("good_rig.usda"), &["--frames", "5:9"], &["--frames 5:9", "outside", "1:3"]);
    refused(&bad_stage("good_rig.usda"), &["--frames", "3:1"], &["reversed"]);
}

#[test]
fn bad_outputs() {
    let stage = bad_stage("good_rig.usda");
    // The output may never replace the input.
    let r = usdstereo(["annotate", stage.to_str().unwrap(), "-o", stage.to_str().unwrap()]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("overwrite the input"), "{}", r.stderr);
    let r = usdstereo(["annotate", stage.to_str().unwrap(), "-o", "/nonexistent/dir/x.usda"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("/nonexistent/dir"), "{}", r.stderr);
    let r = usdstereo(["annotate", stage.to_str().unwrap(), "-o", "/tmp/x.txt"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains(".usda, .usdc or .usd"), "{}", r.stderr);
}

#[test]
fn the_control_stage_is_accepted() {
    // good_rig.usda is every bad stage without its defect: if it failed, the
    // refusals above would prove nothing.
    let dir = tempdir();
    let out = dir.path().join("ok.usda");
    usdstereo(["annotate", bad_stage("good_rig.usda").to_str().unwrap(), "-q", "-o", out.to_str().unwrap()]).ok();
    assert!(out.is_file());
}
