//! Hardening against bad and hostile stages (issue 8).
//!
//! Every case of the table below runs the real binary under a wall-clock
//! timeout and measures its peak memory (the largest process of the tree,
//! the pxr bridge included, as `/usr/bin/time` reports it). A refused input
//! must give exactly one line `usdstereo: error: ...` naming what is wrong,
//! exit code 2, no traceback or panic, an existing output layer byte for
//! byte as it was, no temporary file left behind, and the input unchanged
//! (SHA-256 before and after). The corpus is `tests/bad_stages/` (each file
//! is described in its README); a few inputs are made at test time (a
//! truncated `.usdc`, 10^7 time samples).
//!
//! Accepted-but-odd geometry (zero-area and non-manifold faces) must be
//! answered, not refused. Layers the tool writes must pass pxr's
//! UsdValidation over their shot and be byte-identical for the same input.
//! An interrupted write leaves either the old layer or a complete new one.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};

use crate::util::*;

/// Wall-clock limit for one refused input (they take well under a second).
pub const REFUSE_SECONDS: f64 = 30.0;
/// Peak memory of the process tree for one refused input (about 120 MB).
pub const REFUSE_RSS_KB: u64 = 1_500_000;

/// One run of the tool under a timeout, with its peak memory.
pub struct Bounded {
    pub run: Run,
    pub seconds: f64,
    pub max_rss_kb: u64,
}

/// Runs the tool like [`usdstereo`] (neutral folder, minimal environment),
/// under `/usr/bin/time` and a timeout: past `timeout` the process group is
/// killed and the test fails.
pub fn bounded<S: AsRef<std::ffi::OsStr>>(args: &[S], timeout: f64) -> Bounded {
    use std::os::unix::process::CommandExt;
    let dir = tempdir();
    let rss = dir.path().join("rss");
    let mut cmd = Command::new("/usr/bin/time");
    cmd.arg("-f").arg("%M").arg("-o").arg(&rss).arg(bin()).args(args);
    cmd.current_dir(std::env::temp_dir())
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .env("HOME", std::env::temp_dir())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0);
    let t0 = Instant::now();
    let mut child = cmd.spawn().expect("run /usr/bin/time usdstereo");
    let pid = child.id();
    // Read the pipes on threads so a chatty child never blocks.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = Vec::new();
        std::io::Read::read_to_end(&mut out, &mut s).ok();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = Vec::new();
        std::io::Read::read_to_end(&mut err, &mut s).ok();
        s
    });
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed().as_secs_f64() > timeout {
            let _ = Command::new("kill").args(["-KILL", "--", &format!("-{pid}")]).status();
            let _ = child.wait();
            panic!("usdstereo {:?} did not finish within {timeout} s", args.iter().map(|a| a.as_ref().to_owned()).collect::<Vec<_>>());
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let seconds = t0.elapsed().as_secs_f64();
    let stdout = String::from_utf8_lossy(&t_out.join().unwrap()).into_owned();
    let mut stderr = String::from_utf8_lossy(&t_err.join().unwrap()).into_owned();
    // /usr/bin/time adds "Command exited with non-zero status N" to stderr.
    stderr = stderr.lines().filter(|l| !l.starts_with("Command exited with non-zero status")).map(|l| format!("{l}\n")).collect();
    let max_rss_kb = std::fs::read_to_string(&rss)
        .ok()
        .and_then(|s| s.lines().filter_map(|l| l.trim().parse::<u64>().ok()).last())
        .expect("/usr/bin/time reported no peak memory");
    Bounded { run: Run { code: status.code().unwrap_or(-1), stdout, stderr }, seconds, max_rss_kb }
}

pub fn sha256(path: &Path) -> Option<Vec<u8>> {
    std::fs::read(path).ok().map(|b| Sha256::digest(&b).to_vec())
}

pub const OLD_LAYER: &[u8] = b"#usda 1.0\n# an earlier, good layer\n";

/// Runs `command` on `stage` over an existing output layer and checks the
/// refusal (see the module docs); returns the error line.
#[track_caller]
pub fn refused_by(command: &str, stage: &Path, extra: &[&str], expect: &[&str]) -> String {
    let dir = tempdir();
    let out = dir.path().join("existing.usda");
    std::fs::write(&out, OLD_LAYER).unwrap();
    let before = sha256(stage);
    let mut args: Vec<String> = vec![command.into(), stage.to_string_lossy().into(), "-o".into(), out.to_string_lossy().into()];
    args.extend(extra.iter().map(|s| s.to_string()));
    let b = bounded(&args, REFUSE_SECONDS);
    let r = &b.run;
    let what = format!("usdstereo {}", args.join(" "));
    assert_eq!(r.code, 2, "{what}: expected exit 2, got {}: stdout {} stderr {}", r.code, r.stdout, r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{what}: one line on stderr, got: {}", r.stderr);
    let line = lines[0];
    assert!(line.starts_with("usdstereo: error: "), "{what}: {line}");
    for bad in ["Traceback", "panicked", "internal bridge error", "RUST_BACKTRACE"] {
        assert!(!line.contains(bad), "{what}: {line}");
    }
    for e in expect {
        assert!(line.contains(e), "{what}: '{line}' does not mention '{e}'");
    }
    assert!(b.max_rss_kb < REFUSE_RSS_KB, "{what}: peak memory {} KB", b.max_rss_kb);
    assert_eq!(std::fs::read(&out).unwrap(), OLD_LAYER, "{what}: the existing output was touched");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().filter_map(|e| e.ok()).filter(|e| e.path() != out).collect();
    assert!(leftovers.is_empty(), "{what}: files left behind: {leftovers:?}");
    assert_eq!(sha256(stage), before, "{what}: the input changed");
    line.to_string()
}

#[track_caller]
pub fn refused(stage: &Path, extra: &[&str], expect: &[&str]) -> String {
    refused_by("annotate", stage, extra, expect)
}

/// The same stage without its file name: `name` must appear in the message.
#[track_caller]
fn refused_named(name: &str, expect: &[&str]) {
    let mut e = vec![name];
    e.extend_from_slice(expect);
    refused(&bad_stage(name), &[], &e);
}

/// Writes `good_rig.usda` as a binary `.usdc` with pxr.
pub fn good_usdc(dir: &Path) -> PathBuf {
    let out = dir.join("good_rig.usdc");
    let code = format!(
        "from pxr import Sdf; Sdf.Layer.FindOrOpen({:?}).Export({:?})",
        bad_stage("good_rig.usda").to_string_lossy(),
        out.to_string_lossy()
    );
    let r = Command::new(python()).args(["-c", &code]).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    out
}

#[test]
fn unreadable_files() {
    refused(Path::new("/nonexistent/shot.usda"), &[], &["/nonexistent/shot.usda", "no such file"]);
    refused(&bad_stage(""), &[], &["is a folder"]);
    for name in ["malformed.usda", "not_usd.usda", "empty.usda", "truncated.usdc", "truncated_header.usdc", "usdc_magic_garbage.usdc", "random_bytes.usdc"] {
        refused_named(name, &["not a readable USD stage"]);
    }
    // A valid .usdc written by pxr, truncated at test time at every kind of
    // place: inside the bootstrap, the sections and the table of contents.
    let dir = tempdir();
    let good = good_usdc(dir.path());
    let bytes = std::fs::read(&good).unwrap();
    usdstereo(["annotate", good.to_str().unwrap(), "-q", "-o", dir.path().join("ok.usda").to_str().unwrap()]).ok();
    for n in [0, 1, 8, 16, 88, bytes.len() / 4, bytes.len() / 2, bytes.len() * 3 / 4, bytes.len() - 64, bytes.len() - 1] {
        let cut = dir.path().join(format!("cut_{n}.usdc"));
        std::fs::write(&cut, &bytes[..n]).unwrap();
        refused(&cut, &[], &[&format!("cut_{n}.usdc"), "not a readable USD stage"]);
    }
}

#[test]
fn broken_composition() {
    // --strict refuses any composition error; without it these are warnings
    // and the run goes on (tests/integration/composition.rs).
    for (name, expect) in [
        ("missing_sublayer.usda", "does_not_exist.usda"),
        ("missing_reference.usda", "no_such_asset.usda"),
        ("missing_payload.usda", "no_such_payload.usdc"),
        ("sublayer_cycle.usda", "cycle"),
    ] {
        refused(&bad_stage(name), &["--strict"], &[name, expect]);
    }
}

#[test]
fn cameras_with_bad_values() {
    let cases: &[(&str, &[&str])] = &[
        ("nan_focal_length.usda", &["/World/Cam", "focalLength is NaN"]),
        ("inf_aperture_offset.usda", &["/World/Cam", "horizontalApertureOffset is inf"]),
        ("reversed_clipping_range.usda", &["/World/Cam", "clippingRange (100, 1)"]),
        ("zero_near_clip.usda", &["/World/Cam", "clippingRange (0, 1000)"]),
        ("negative_near_clip.usda", &["/World/Cam", "clippingRange (-1, 1000)"]),
        ("nan_interaxial.usda", &["stereo:interaxial is NaN"]),
        ("inf_interaxial.usda", &["/World/Cam", "stereo:interaxial is inf"]),
        ("zero_interaxial.usda", &["stereo:interaxial is 0"]),
        ("negative_interaxial.usda", &["stereo:interaxial is -0.065"]),
        ("zero_convergence.usda", &["stereo:convergenceDistance is 0"]),
        ("negative_convergence.usda", &["stereo:convergenceDistance is -5"]),
        ("inf_convergence_frame2.usda", &["stereo:convergenceDistance is inf at frame 2"]),
        ("nan_screen_width.usda", &["/World/Cam", "stereo:screenWidth is NaN"]),
        ("negative_max_parallax.usda", &["/World/Cam", "stereo:maxPositiveParallax is -0.065"]),
        ("nan_camera_translate.usda", &["/World/Cam", "NaN"]),
        ("zero_camera_scale.usda", &["/World/Cam"]),
        ("missing_interaxial.usda", &["/World/Cam", "stereo:interaxial", "not authored"]),
        ("bad_mode_token.usda", &["stereo:convergenceMode", "sideways"]),
    ];
    for (name, expect) in cases {
        refused_named(name, expect);
    }
    // The message names the prim and the attribute (pxr gives no file here).
    refused(&bad_stage("string_interaxial.usda"), &[], &["/World/Cam", "stereo:interaxial", "not a number"]);
    refused(&bad_stage("good_rig.usda"), &["--screen-width", "0"], &["--screen-width"]);
    refused(&bad_stage("good_rig.usda"), &["--max-parallax", "inf"], &["--max-parallax"]);
}

#[test]
fn orthographic_and_degenerate_apertures() {
    refused_named("orthographic.usda", &["/World/Cam", "orthographic"]);
    refused_named("orthographic_frame2.usda", &["/World/Cam", "orthographic at frame 2"]);
    refused_named("zero_horizontal_aperture.usda", &["/World/Cam", "horizontalAperture is 0"]);
    refused_named("zero_vertical_aperture.usda", &["/World/Cam", "verticalAperture is 0"]);
    refused_named("zero_focal_length.usda", &["/World/Cam", "focalLength is 0"]);
    refused_named("negative_focal_length.usda", &["/World/Cam", "focalLength is -35"]);
}

#[test]
fn camera_candidates() {
    refused_named("no_camera.usda", &["no stereo camera"]);
    refused_named("pair_left_only.usda", &["no stereo camera"]);
    refused(&bad_stage("pair_two_lefts.usda"), &[], &["/Rig", "2 left and 1 right"]);
    refused_named("pair_same_position.usda", &["/Rig", "coincide"]);
    refused(&bad_stage("two_cameras.usda"), &[], &["several stereo cameras", "--camera"]);
    refused(&bad_stage("good_rig.usda"), &["--camera", "/World/Nope"], &["no prim at /World/Nope"]);
    refused(&bad_stage("good_rig.usda"), &["--camera", "not a path"], &["--camera", "not an absolute prim path"]);
}

#[test]
fn meshes_with_bad_topology_or_points() {
    let cases: &[(&str, &[&str])] = &[
        ("mesh_index_out_of_range.usda", &["/World/Bad", "faceVertexIndices[2] = 7"]),
        ("mesh_negative_index.usda", &["/World/Bad", "= -1"]),
        ("mesh_huge_index.usda", &["/World/Bad", "2147483647"]),
        ("mesh_count_mismatch.usda", &["/World/Bad", "faceVertexCounts"]),
        ("mesh_huge_face_count.usda", &["/World/Bad", "faceVertexCounts sum to 1000000000"]),
        ("mesh_short_face.usda", &["/World/Bad", "2 vertices"]),
        ("mesh_nan_points.usda", &["/World/Bad", "NaN or infinite"]),
        ("mesh_inf_points.usda", &["/World/Bad", "NaN or infinite"]),
        ("mesh_animated_nan_points.usda", &["/World/Bad", "NaN or infinite"]),
        ("curves_count_mismatch.usda", &["/World/Bad", "curveVertexCounts [3, 4] sum to 7", "4 points"]),
    ];
    for (name, expect) in cases {
        refused_named(name, expect);
    }
}

/// Zero-area and non-manifold faces are geometry like any other: accepted,
/// and a zero-area face cannot violate.
#[test]
fn degenerate_and_non_manifold_meshes_are_accepted() {
    let dir = tempdir();
    for (name, expect_left) in [("mesh_zero_area_faces.usda", None), ("mesh_non_manifold.usda", Some(("/World/NonManifold", 0.98)))] {
        let out = dir.path().join(name);
        let report = dir.path().join(format!("{name}.json"));
        let stage = bad_stage(name);
        let args = ["annotate", stage.to_str().unwrap(), "-q", "-o", out.to_str().unwrap(), "--report", report.to_str().unwrap()];
        let b = bounded(&args, REFUSE_SECONDS);
        assert_eq!(b.run.code, 0, "{name}: {}", b.run.stderr);
        assert!(b.run.stderr.is_empty(), "{name}: {}", b.run.stderr);
        assert!(b.max_rss_kb < REFUSE_RSS_KB);
        let rep = read_json(&report);
        for f in rep["frames"].as_array().unwrap() {
            assert!(f["right"]["d_min"].is_null(), "{name}: {f}");
            match expect_left {
                None => assert!(f["left"]["d_min"].is_null() && f["left"]["prims"].as_array().unwrap().is_empty(), "{name}: {f}"),
                Some((prim, d)) => {
                    assert_eq!(f["left"]["prims"][0], prim, "{name}");
                    assert!((f["left"]["d_min"].as_f64().unwrap() - d).abs() < 1e-6, "{name}: {f}");
                }
            }
        }
        assert!(std::fs::metadata(&out).unwrap().len() > 0);
    }
}

#[test]
fn bad_frame_ranges() {
    let good = bad_stage("good_rig.usda");
    refused(&good, &["--frames", "5:9"], &["--frames 5:9", "outside", "1:3"]);
    refused(&good, &["--frames", "0:2"], &["--frames 0:2", "outside"]);
    refused(&good, &["--frames", "2:4"], &["--frames 2:4", "outside"]);
    refused(&good, &["--frames", "3:1"], &["reversed"]);
    refused(&good, &["--frames=-1e300:1e300"], &["outside"]);
    refused(&good, &["--frames", "nan:3"], &["--frames"]);
    refused(&good, &["--frames", "1:inf"], &["--frames"]);
    refused(&good, &["--frames", "a:b"], &["--frames"]);
    // A stage whose own range is a billion frames: refused before anything
    // is allocated per frame.
    refused(&bad_stage("huge_frame_range.usda"), &[], &["1000000000 frames", "at most"]);
}

/// 10^7 time samples on the rig's interaxial, in a .usdc made at test time:
/// the shot's 3 frames are read in bounded time and memory, and a frame
/// range over all the samples is refused at once.
#[test]
fn ten_million_time_samples() {
    let dir = tempdir();
    let stage = dir.path().join("samples_1e7.usdc");
    let t0 = Instant::now();
    let r = py("tests/support/make_hostile.py", ["time-samples", stage.to_str().unwrap(), "10000000"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    eprintln!("hardening: wrote 10^7 time samples in {:.1} s", t0.elapsed().as_secs_f64());
    let out = dir.path().join("out.usda");
    let before = sha256(&stage);
    let b = bounded(&["annotate", stage.to_str().unwrap(), "-q", "-o", out.to_str().unwrap()], 60.0);
    assert_eq!(b.run.code, 0, "{}", b.run.stderr);
    assert!(b.max_rss_kb < 1_500_000, "peak memory {} KB", b.max_rss_kb);
    assert!(b.seconds < 30.0, "{} s", b.seconds);
    eprintln!("hardening: annotate over 10^7 samples: {:.2} s, {} KB", b.seconds, b.max_rss_kb);
    refused(&stage, &["--frames", "0:9999999"], &["--frames 0:9999999", "outside"]);
    assert_eq!(sha256(&stage), before);
}

#[test]
fn unwritable_and_dangerous_outputs() {
    let stage = bad_stage("good_rig.usda");
    let dir = tempdir();
    let file = dir.path().join("file.txt");
    std::fs::write(&file, b"keep").unwrap();
    std::fs::create_dir(dir.path().join("folder.usda")).unwrap();
    let link = dir.path().join("link.usda");
    std::os::unix::fs::symlink(&stage, &link).unwrap();
    let dotted = stage.parent().unwrap().join("../bad_stages/good_rig.usda");
    let before = sha256(&stage);
    let cases: Vec<(PathBuf, &[&str])> = vec![
        // Tests run as root, so a read-only folder would still be writable:
        // use places no one can create a file in.
        (PathBuf::from("/proc/1/x.usda"), &["/proc/1"]),
        (PathBuf::from("/proc/version/x.usda"), &["/proc/version"]),
        (file.join("x.usda"), &["file.txt"]),
        (dir.path().join("folder.usda"), &["folder.usda", "is a folder"]),
        (PathBuf::from("/nonexistent/dir/x.usda"), &["/nonexistent/dir"]),
        (dir.path().join("x.txt"), &[".usda, .usdc or .usd"]),
        (stage.clone(), &["overwrite the input"]),
        (link.clone(), &["overwrite the input"]),
        (dotted.clone(), &["overwrite the input"]),
    ];
    for command in ["annotate", "city"] {
        for (out, expect) in &cases {
            let args = [command, stage.to_str().unwrap(), "-o", out.to_str().unwrap()];
            let b = bounded(&args, REFUSE_SECONDS);
            let r = &b.run;
            assert_eq!(r.code, 2, "{command} -o {}: {} {}", out.display(), r.stdout, r.stderr);
            let lines: Vec<&str> = r.stderr.lines().collect();
            assert_eq!(lines.len(), 1, "{command} -o {}: {}", out.display(), r.stderr);
            assert!(lines[0].starts_with("usdstereo: error: "), "{}", lines[0]);
            for e in *expect {
                assert!(lines[0].contains(e), "{command} -o {}: '{}' lacks '{e}'", out.display(), lines[0]);
            }
            assert_eq!(sha256(&stage), before, "{command} -o {}: the input changed", out.display());
        }
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
    assert!(std::fs::read_link(&link).is_ok());
    // A hard link to the input is another name of the same file: whatever
    // the tool does, the input's bytes never change.
    let hard = dir.path().join("hard.usda");
    std::fs::hard_link(&stage, &hard).unwrap();
    let _ = bounded(&["annotate", stage.to_str().unwrap(), "-q", "-o", hard.to_str().unwrap()], REFUSE_SECONDS);
    assert_eq!(sha256(&stage), before, "writing over a hard link of the input changed the input");
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn city_refuses_bad_stages_too() {
    refused_by("city", &bad_stage("truncated.usdc"), &[], &["truncated.usdc", "not a readable USD stage"]);
    refused_by("city", &bad_stage("nan_focal_length.usda"), &[], &["focalLength is NaN"]);
    refused_by("city", &bad_stage("orthographic.usda"), &[], &["orthographic"]);
    refused_by("city", &bad_stage("good_rig.usda"), &["--sff", "nan"], &["--sff"]);
    refused_by("city", &bad_stage("good_rig.usda"), &["--density", "-1"], &["--density"]);
    refused_by("city", &bad_stage("good_rig.usda"), &["--frames", "3:1"], &["reversed"]);
}

// ------------------------------------------------------------ valid output

/// pxr's UsdValidation over `[layer, shot]` composed through a root layer
/// with the shot's metadata, and over a stage file as it is.
fn validation(args: &[&str]) -> (Vec<String>, Vec<String>) {
    let v = py_json("tests/support/validate_layers.py", args);
    let list = |k: &str| v[k].as_array().unwrap().iter().map(|e| e.as_str().unwrap().to_string()).collect::<Vec<_>>();
    (list("errors"), list("warnings"))
}

fn annotate_and_city_are_valid_and_reproducible(name: &str) {
    let shot = sample(name);
    let dir = tempdir();
    let p = |f: &str| dir.path().join(f);
    let s = shot.to_str().unwrap();
    // annotate, twice (different output names: the layer must not depend on them)
    usdstereo(["annotate", s, "-q", "-o", p("a1.usda").to_str().unwrap(), "--review", p("review.usda").to_str().unwrap()]).ok();
    usdstereo(["annotate", s, "-q", "-o", p("a2.usda").to_str().unwrap()]).ok();
    assert_eq!(std::fs::read(p("a1.usda")).unwrap(), std::fs::read(p("a2.usda")).unwrap(), "{name}: annotate is not reproducible");
    usdstereo(["city", s, "-q", "-o", p("c1.usdc").to_str().unwrap()]).ok();
    usdstereo(["city", s, "-q", "-o", p("c2.usdc").to_str().unwrap()]).ok();
    assert_eq!(std::fs::read(p("c1.usdc")).unwrap(), std::fs::read(p("c2.usdc")).unwrap(), "{name}: city is not reproducible");
    usdstereo(["city", s, "-q", "-o", p("c1.usda").to_str().unwrap()]).ok();
    usdstereo(["city", s, "-q", "-o", p("c2.usda").to_str().unwrap()]).ok();
    assert_eq!(std::fs::read(p("c1.usda")).unwrap(), std::fs::read(p("c2.usda")).unwrap(), "{name}: city (usda) is not reproducible");
    // A layer finalized from a partial (the farm's path) is valid too.
    let parts = p("parts");
    usdstereo(["annotate", s, "-q", "--partial", parts.join("all.usdstereo").to_str().unwrap()]).ok();
    usdstereo(["finalize", s, parts.to_str().unwrap(), "-q", "-o", p("f.usda").to_str().unwrap()]).ok();
    let (errors, warnings) = validation(&[
        "--stage", p("review.usda").to_str().unwrap(),
        "--over", s, p("a1.usda").to_str().unwrap(), p("f.usda").to_str().unwrap(), p("c1.usdc").to_str().unwrap(), p("c1.usda").to_str().unwrap(),
    ]);
    assert!(errors.is_empty(), "{name}: UsdValidation errors: {errors:#?}\n(warnings: {warnings:#?})");
}

#[test]
fn written_layers_validate_street_offaxis() {
    annotate_and_city_are_valid_and_reproducible("street_offaxis.usda");
}

#[test]
fn written_layers_validate_pair_zup() {
    annotate_and_city_are_valid_and_reproducible("pair_zup.usda");
}

#[test]
fn written_layers_validate_toein_rig() {
    annotate_and_city_are_valid_and_reproducible("toein_rig.usda");
}

#[test]
fn written_layers_validate_instancing() {
    annotate_and_city_are_valid_and_reproducible("instancing.usda");
}

// ------------------------------------------------------------ interruption

/// The pids of `pid`'s children.
pub fn children(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.filter_map(|t| t.ok()) {
            if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
                out.extend(s.split_whitespace().filter_map(|x| x.parse::<u32>().ok()));
            }
        }
    }
    out
}

pub fn alive(pid: u32) -> bool {
    // A zombie has exited; its state letter is after the ")" of the name.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !matches!(s.rsplit_once(')').map(|(_, r)| r.trim_start().chars().next()), Some(Some('Z')) | Some(Some('X'))),
        Err(_) => false,
    }
}

/// How an interruption is delivered.
#[allow(dead_code)] // SigkillGroup: hardening_failing.rs
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Interrupt {
    /// Ctrl-C at a terminal: SIGINT to the whole process group.
    SigintGroup,
    /// SIGKILL to the tool only (its bridge lives on as an orphan).
    SigkillTool,
    /// SIGKILL to the whole process group (a farm killing a job).
    SigkillGroup,
}

/// What an interrupted city run left in its output folder.
pub struct Interrupted {
    pub output: Vec<u8>,
    pub temp_files: Vec<String>,
    pub finished_before_kill: bool,
}

/// Runs `usdstereo city street_offaxis --density 20 -o <out>` over an
/// existing `out`, interrupts it after `delay` seconds, waits for every
/// process of the run to end, and reports what is left.
pub fn interrupt_city(dir: &Path, out: &Path, delay: f64, how: Interrupt) -> Interrupted {
    use std::os::unix::process::CommandExt;
    let shot = sample("street_offaxis.usda");
    let mut cmd = Command::new(bin());
    cmd.args(["city", shot.to_str().unwrap(), "--density", "20", "-q", "-o", out.to_str().unwrap()])
        .current_dir(dir)
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .env("HOME", std::env::temp_dir())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0);
    let mut child = cmd.spawn().unwrap();
    let pid = child.id();
    let t0 = Instant::now();
    let mut family: Vec<u32> = Vec::new();
    let mut finished = false;
    while t0.elapsed().as_secs_f64() < delay {
        for c in children(pid) {
            if !family.contains(&c) {
                family.push(c);
            }
        }
        if child.try_wait().unwrap().is_some() {
            finished = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    if !finished {
        let (sig, target) = match how {
            Interrupt::SigintGroup => ("-INT", format!("-{pid}")),
            Interrupt::SigkillTool => ("-KILL", format!("{pid}")),
            Interrupt::SigkillGroup => ("-KILL", format!("-{pid}")),
        };
        let _ = Command::new("kill").args([sig, "--", &target]).status();
    }
    let _ = child.wait();
    // The bridge may outlive the tool (SIGKILL to the tool only): wait for it.
    let deadline = Instant::now() + Duration::from_secs(120);
    while family.iter().any(|&p| alive(p)) {
        assert!(Instant::now() < deadline, "the bridge of an interrupted run never ended");
        std::thread::sleep(Duration::from_millis(20));
    }
    let name = out.file_name().unwrap().to_string_lossy().into_owned();
    let temp_files = std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|f| f != &name && f.contains(&name))
        .collect();
    Interrupted { output: std::fs::read(out).unwrap(), temp_files, finished_before_kill: finished }
}

/// True when pxr opens `path` as a complete layer with a /City prim.
pub fn complete_city_layer(path: &Path) -> bool {
    let code = format!(
        "import sys\nfrom pxr import Sdf\nl = Sdf.Layer.FindOrOpen({:?})\nsys.exit(0 if l and l.GetPrimAtPath('/City') else 1)",
        path.to_string_lossy()
    );
    Command::new(python()).args(["-c", &code]).stderr(Stdio::null()).status().unwrap().success()
}

/// Kills a heavy `city` write at several delays: the output is always the
/// old layer byte for byte, or a complete new one; Ctrl-C leaves no
/// temporary file. (SIGKILL's temporary files: `hardening_failing.rs`.)
#[test]
fn interrupted_writes_leave_the_old_or_the_new_layer() {
    let dir = tempdir();
    let out = dir.path().join("city.usdc");
    // The old layer: a complete city of another density.
    usdstereo(["city", sample("street_offaxis.usda").to_str().unwrap(), "-q", "-o", out.to_str().unwrap()]).ok();
    let old = std::fs::read(&out).unwrap();
    let mut saw_old = false;
    let mut saw_new = false;
    for (delay, how) in [
        (0.3, Interrupt::SigintGroup),
        (1.5, Interrupt::SigintGroup),
        (3.0, Interrupt::SigintGroup),
        (0.3, Interrupt::SigkillTool),
        (2.0, Interrupt::SigkillTool),
        (4.0, Interrupt::SigkillTool),
    ] {
        std::fs::write(&out, &old).unwrap();
        let r = interrupt_city(dir.path(), &out, delay, how);
        if r.output == old {
            saw_old = true;
        } else {
            assert!(complete_city_layer(&out), "{how:?} after {delay} s: the output is neither the old layer nor a complete new one");
            saw_new = true;
        }
        if how == Interrupt::SigintGroup {
            assert!(r.temp_files.is_empty(), "{how:?} after {delay} s left {:?}", r.temp_files);
        }
        for f in &r.temp_files {
            let _ = std::fs::remove_file(dir.path().join(f));
        }
        eprintln!("hardening: {how:?} after {delay} s: {} (finished first: {})", if r.output == old { "old layer" } else { "new layer" }, r.finished_before_kill);
    }
    assert!(saw_old, "no interruption hit before the rename");
    let _ = saw_new;
}

// ---------------------------------------------------------------------------
// Defects found by this suite, fixed

/// faceVertexCounts [10, -4] sum to the 6 indices and every index is in
/// range, but face 0 would slice past them (once a panic in Mesh::from_polygons).
#[test]
fn negative_face_count_is_refused_not_a_panic() {
    refused(&bad_stage("mesh_negative_face_count.usda"), &[], &["mesh_negative_face_count.usda", "/World/Bad", "faceVertexCounts"]);
}

/// An infinite far clipping plane is named (once an internal bridge error
/// from GfCamera's clipping range).
#[test]
fn infinite_far_clipping_plane_names_the_attribute() {
    refused(&bad_stage("inf_far_clip.usda"), &[], &["inf_far_clip.usda", "/World/Cam", "clippingRange"]);
}

/// startTimeCode 10 after endTimeCode 1 (once an IndexError in the bridge).
#[test]
fn reversed_stage_time_range_is_refused_clearly() {
    refused(&bad_stage("reversed_stage_range.usda"), &[], &["reversed_stage_range.usda"]);
}

/// stereo:interaxial 1e38 is finite, but f·t/2C overflows the eye cameras'
/// float film offsets: the rig is refused, or only finite values are written.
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
/// while the bridge saves can leave its `.NAME.tmp-PID.ext` file: a killed
/// process cannot clean up. The layer itself is always the old or the new
/// one, and the next write to the same output removes the stale file.
#[test]
fn sigkill_of_the_process_group_leaves_no_temporary_file_after_the_next_run() {
    let dir = tempdir();
    let out = dir.path().join("city.usdc");
    usdstereo(["city", sample("street_offaxis.usda").to_str().unwrap(), "-q", "-o", out.to_str().unwrap()]).ok();
    let old = std::fs::read(&out).unwrap();
    for delay in [1.0, 2.0, 3.0, 4.0, 5.0] {
        std::fs::write(&out, &old).unwrap();
        let r = interrupt_city(dir.path(), &out, delay, Interrupt::SigkillGroup);
        assert!(r.output == old || complete_city_layer(&out), "SIGKILL after {delay} s: damaged output");
        usdstereo(["city", sample("street_offaxis.usda").to_str().unwrap(), "-q", "-o", out.to_str().unwrap()]).ok();
        let left: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .filter(|n| n.contains(".tmp-"))
            .collect();
        assert!(left.is_empty(), "after a SIGKILL at {delay} s and another run: {left:?}");
    }
}

/// A negative frame range given as two arguments (shots with pre-roll have
/// negative time codes): `--frames -10:-5` is a value, not a flag.
#[test]
fn negative_frame_ranges_parse_as_two_arguments() {
    refused(&bad_stage("good_rig.usda"), &["--frames", "-10:-5"], &["--frames -10:-5", "outside"]);
}

/// Runs a snippet of Python with the project's virtualenv (pxr).
fn python_snippet(code: &str, args: &[&str]) -> String {
    let out = std::process::Command::new(python()).arg("-c").arg(code).args(args).output().expect("run python");
    assert!(out.status.success(), "python failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

/// A shot whose defaultPrim is not the rig's ancestor (`/Set`, the rig at
/// `/Cameras/Cam`): every layer names `Set`, the annotate layer holds an
/// empty `over "Set"` for it, and all are valid alone and composed.
#[test]
fn layers_name_the_shots_default_prim_wherever_the_rig_lives() {
    let dir = tempdir();
    let p = |f: &str| dir.path().join(f).to_string_lossy().into_owned();
    python_snippet(
        r#"
import sys
from pxr import Usd, UsdGeom, Sdf, Gf
stage = Usd.Stage.CreateNew(sys.argv[1])
UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
UsdGeom.SetStageMetersPerUnit(stage, 1.0)
stage.SetStartTimeCode(1); stage.SetEndTimeCode(3)
s = UsdGeom.Xform.Define(stage, "/Set")
stage.SetDefaultPrim(s.GetPrim())
box = UsdGeom.Cube.Define(stage, "/Set/Box")
box.AddTranslateOp().Set(Gf.Vec3d(-1.2, 0, -3))
UsdGeom.Xform.Define(stage, "/Cameras")
cam = UsdGeom.Camera.Define(stage, "/Cameras/Cam")
cam.CreateFocalLengthAttr(35); cam.CreateHorizontalApertureAttr(36); cam.CreateVerticalApertureAttr(20.25)
cam.CreateClippingRangeAttr(Gf.Vec2f(0.1, 1000))
prim = cam.GetPrim()
prim.AddAppliedSchema("StereoCameraAPI")
prim.CreateAttribute("stereo:interaxial", Sdf.ValueTypeNames.Float).Set(0.065)
prim.CreateAttribute("stereo:convergenceDistance", Sdf.ValueTypeNames.Float).Set(5.0)
stage.Save()
"#,
        &[&p("shot.usda")],
    );
    usdstereo(["annotate", &p("shot.usda"), "-q", "-o", &p("a.usda"), "--review", &p("review.usda")]).ok();
    usdstereo(["city", &p("shot.usda"), "-q", "-o", &p("c.usda")]).ok();
    let default_prim = |f: &str| python_snippet("import sys; from pxr import Sdf; print(Sdf.Layer.FindOrOpen(sys.argv[1]).defaultPrim)", &[f]);
    assert_eq!(default_prim(&p("a.usda")), "Set");
    assert_eq!(default_prim(&p("review.usda")), "Set");
    assert_eq!(default_prim(&p("c.usda")), "City", "the city layer's own root");
    let (errors, warnings) = validation(&["--stage", &p("review.usda"), "--over", &p("shot.usda"), &p("a.usda"), &p("c.usda")]);
    assert!(errors.is_empty(), "UsdValidation errors: {errors:#?}\n(warnings: {warnings:#?})");
}
