//! Hardening cases that FAIL today (issue 8): each is a defect outside the
//! test files, reported to the lead. This file is deliberately not in
//! `main.rs`, so the suite stays green; to run it, add `mod hardening_failing;`
//! to `tests/integration/main.rs` (it uses the helpers of `hardening.rs`).
//! Once a defect is fixed, move its test into `hardening.rs`.

use crate::hardening::*;
use crate::util::*;

/// Rust panic (exit 101, a backtrace on stderr) in `Mesh::from_polygons`
/// (src/scene.rs): faceVertexCounts [10, -4] sum to the 6 indices, every
/// index is in range, so face 0 slices `indices[0..10]` of 6.
#[test]
fn negative_face_count_is_refused_not_a_panic() {
    refused(&bad_stage("mesh_negative_face_count.usda"), &[], &["mesh_negative_face_count.usda", "/World/Bad", "faceVertexCounts"]);
}

/// "internal bridge error: ArgumentError: Python argument types in
/// Vec2f.__init__(Vec2f, float, NoneType) ..." (python_bridge,
/// camera_samples: GfCamera's clippingRange with an infinite far plane).
#[test]
fn infinite_far_clipping_plane_names_the_attribute() {
    refused(&bad_stage("inf_far_clip.usda"), &[], &["inf_far_clip.usda", "/World/Cam", "clippingRange"]);
}

/// "internal bridge error: IndexError: list index out of range"
/// (python_bridge, frame_list: startTimeCode 10 > endTimeCode 1 gives an
/// empty frame list, then times[0]).
#[test]
fn reversed_stage_time_range_is_refused_clearly() {
    refused(&bad_stage("reversed_stage_range.usda"), &[], &["reversed_stage_range.usda"]);
}

/// stereo:interaxial 1e38 (finite) is accepted and the layer's LeftEye /
/// RightEye cameras get `horizontalApertureOffset = inf` / `-inf` (f·t/2C
/// overflows f32). Either refuse such a rig or write only finite lens values.
#[test]
fn absurd_interaxial_never_writes_infinite_camera_values() {
    let dir = tempdir();
    let out = dir.path().join("huge.usda");
    let b = bounded(&["annotate", bad_stage("huge_interaxial.usda").to_str().unwrap(), "-q", "-o", out.to_str().unwrap()], REFUSE_SECONDS);
    if b.run.code == 2 {
        assert_eq!(b.run.stderr.lines().count(), 1, "{}", b.run.stderr);
        return;
    }
    assert_eq!(b.run.code, 0, "{}", b.run.stderr);
    let text = std::fs::read_to_string(&out).unwrap();
    let bad: Vec<&str> = text.lines().filter(|l| l.contains("Aperture") || l.contains("focalLength") || l.contains("clippingRange")).filter(|l| l.contains("inf") || l.contains("nan")).collect();
    assert!(bad.is_empty(), "non-finite camera values in the layer: {bad:?}");
}

/// SIGKILL to the whole process group (what a farm scheduler does to a job)
/// while the bridge saves leaves its `.NAME.tmp-PID.ext` file behind in the
/// output folder (the old layer itself survives: see hardening.rs).
#[test]
fn sigkill_of_the_process_group_leaves_no_temporary_file() {
    let dir = tempdir();
    let out = dir.path().join("city.usdc");
    usdstereo(["city", sample("street_offaxis.usda").to_str().unwrap(), "-q", "-o", out.to_str().unwrap()]).ok();
    let old = std::fs::read(&out).unwrap();
    let mut leaked = Vec::new();
    for delay in [1.0, 2.0, 3.0, 4.0, 5.0] {
        std::fs::write(&out, &old).unwrap();
        let r = interrupt_city(dir.path(), &out, delay, Interrupt::SigkillGroup);
        assert!(r.output == old || complete_city_layer(&out), "SIGKILL after {delay} s: damaged output");
        for f in &r.temp_files {
            leaked.push(format!("after {delay} s: {f}"));
            let _ = std::fs::remove_file(dir.path().join(f));
        }
    }
    assert!(leaked.is_empty(), "temporary files left behind: {leaked:?}");
}

/// A negative frame range cannot be given as two arguments: clap reads
/// `--frames -10:-5` as an unknown flag "-1" (`--frames` lacks
/// `allow_negative_numbers`, src/cli/mod.rs); only `--frames=-10:-5` works.
/// Shots with negative time codes are common (pre-roll).
#[test]
fn negative_frame_ranges_parse_as_two_arguments() {
    refused(&bad_stage("good_rig.usda"), &["--frames", "-10:-5"], &["--frames -10:-5", "outside"]);
}
