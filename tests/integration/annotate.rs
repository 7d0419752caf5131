//! `usdstereo annotate` on every sample shot, against the exact reference.

use std::path::Path;

use serde_json::Value;

use crate::util::*;

/// Relative tolerance of mask depths against the reference's d_min: the
/// issue asks for 0.1 %; the tool's own gap ε is 0.01 %.
const DEPTH_TOLERANCE: f64 = 1e-3;

struct Annotated {
    _dir: tempfile::TempDir,
    layer: std::path::PathBuf,
    report: Value,
    readback: Value,
}

fn annotate(stage: &Path, extra: &[&str]) -> Annotated {
    let dir = tempdir();
    let layer = dir.path().join("out.stereo.usda");
    let report = dir.path().join("report.json");
    let mut args: Vec<String> = vec!["annotate".into(), stage.to_string_lossy().into(), "-o".into(), layer.to_string_lossy().into(), "--report".into(), report.to_string_lossy().into()];
    args.extend(extra.iter().map(|s| s.to_string()));
    usdstereo(&args).ok();
    let report = read_json(&report);
    let anchor = report["camera"].as_str().unwrap().to_string();
    let readback = py_json("tests/support/readback.py", [stage.to_str().unwrap(), layer.to_str().unwrap(), anchor.as_str()]);
    Annotated { _dir: dir, layer, report, readback }
}

/// Masks exactly on the frames and sides the reference says violate, at the
/// reference's depth, with the same violating prims.
fn matches_reference(shot: &str) {
    let stage = sample(shot);
    let reference = reference(&stage, &[]);
    matches_golden(shot, &reference);
    annotate_matches(&stage, shot, &reference);
}

/// [`matches_reference`] on any stage, against the reference's answer.
fn annotate_matches(stage: &Path, shot: &str, reference: &Value) {
    let a = annotate(stage, &["--mask-mode", "exact"]);
    assert_eq!(a.report["camera"], reference["camera"]);
    let (ours, theirs, back) = (a.report["frames"].as_array().unwrap(), reference["frames"].as_array().unwrap(), a.readback["frames"].as_array().unwrap());
    assert_eq!(ours.len(), theirs.len());
    let mut violating = 0;
    for ((o, r), b) in ours.iter().zip(theirs).zip(back) {
        let frame = r["frame"].as_f64().unwrap();
        for side in ["left", "right"] {
            let d_ref = opt_f64(&r[side]["d_min"]);
            let mask = opt_f64(&b[format!("{side}_depth")]);
            let visible = b[side]["visible"].as_bool().unwrap();
            assert_eq!(mask.is_some(), d_ref.is_some(), "{shot} frame {frame} {side}: mask {mask:?}, reference d_min {d_ref:?}");
            assert_eq!(visible, d_ref.is_some(), "{shot} frame {frame} {side}: visibility");
            if let (Some(m), Some(d)) = (mask, d_ref) {
                violating += 1;
                assert!(m < d, "{shot} frame {frame} {side}: mask at {m} is not in front of {d}");
                assert!((d - m) / d < DEPTH_TOLERANCE, "{shot} frame {frame} {side}: mask {m} vs reference {d}");
                let tool = o[side]["d_min"].as_f64().unwrap();
                assert!((tool - d).abs() / d < 1e-5, "{shot} frame {frame} {side}: d_min {tool} vs {d}");
            }
            assert_eq!(o[side]["prims"], r[side]["prims"], "{shot} frame {frame} {side}: violating prims");
        }
        let (z, zr) = (opt_f64(&b["z_mpp"]), opt_f64(&r["z_mpp"]));
        match (z, zr) {
            (Some(z), Some(zr)) => assert!((z - zr).abs() / zr < 1e-5, "{shot} frame {frame}: z_MPP {z} vs {zr}"),
            (None, None) => {}
            _ => panic!("{shot} frame {frame}: z_MPP {z:?} vs {zr:?}"),
        }
    }
    assert!(violating > 0, "{shot}: the shot should violate somewhere");
}

/// The reference's answer is also kept as a golden file
/// (`tests/support/expected/<stem>.reference.json`), so a change to a sample
/// stage or to the reference itself shows up as a diff to review, not as a
/// silently moved target.
fn matches_golden(shot: &str, reference: &serde_json::Value) {
    let stem = shot.trim_end_matches(".usda");
    let path = root().join(format!("tests/support/expected/{stem}.reference.json"));
    let golden: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let (now, then) = (reference["frames"].as_array().unwrap(), golden["frames"].as_array().unwrap());
    assert_eq!(now.len(), then.len(), "{}: frame count", path.display());
    for (n, g) in now.iter().zip(then) {
        assert_eq!(n["frame"], g["frame"]);
        for side in ["left", "right"] {
            assert_eq!(n[side]["prims"], g[side]["prims"], "{} frame {}: {side} prims", path.display(), g["frame"]);
            match (opt_f64(&n[side]["d_min"]), opt_f64(&g[side]["d_min"])) {
                (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-9 * b.abs(), "{} frame {}: {side} d_min {a} vs golden {b}", path.display(), g["frame"]),
                (None, None) => {}
                (a, b) => panic!("{} frame {}: {side} d_min {a:?} vs golden {b:?}", path.display(), g["frame"]),
            }
        }
    }
}

#[test]
fn street_offaxis_matches_the_reference() {
    matches_reference("street_offaxis.usda");
}

#[test]
fn stereo_role_pair_matches_the_reference() {
    matches_reference("pair_zup.usda");
}

#[test]
fn toe_in_rig_matches_the_reference() {
    matches_reference("toein_rig.usda");
}

#[test]
fn instancing_matches_the_reference() {
    matches_reference("instancing.usda");
}

/// The bridge's one pass hands each prim its ancestors' purpose, visibility
/// and transform: through typeless prims (whose purpose and visibility
/// attributes are no opinions), a blocked purpose, guide and proxy above,
/// visibility animated two levels up, an animated op xformOpOrder does not
/// use, an animated ancestor, a gprim under a gprim, animated points and
/// topology. Same masks and prims as the reference (pxr's ComputePurpose,
/// ComputeVisibility and ComputeLocalToWorldTransform per prim), and the
/// cases do decide: some copies are drawn, some never.
#[test]
fn inherited_purpose_visibility_and_motion_match_the_reference() {
    let dir = tempdir();
    let made = py_json("tests/support/make_inherited_shot.py", [dir.path()]);
    let stage = std::path::PathBuf::from(made["shot"].as_str().unwrap());
    let reference = reference(&stage, &[]);
    annotate_matches(&stage, "inherited.usda", &reference);
    let violating: std::collections::BTreeSet<&str> = reference["frames"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|f| ["left", "right"].map(|side| f[side]["prims"].as_array().unwrap().iter().filter_map(Value::as_str)))
        .flatten()
        .collect();
    for prim in made["drawn"].as_array().unwrap().iter().filter_map(Value::as_str) {
        assert!(violating.contains(prim), "{prim} should be drawn (and violate) on some frame");
    }
    for prim in made["hidden"].as_array().unwrap().iter().filter_map(Value::as_str) {
        assert!(!violating.contains(prim), "{prim} should never be drawn");
    }
}

/// A stage of many gprims is read in chunks by several bridge processes
/// (`SceneReader.read_stage`). With the inherited cases spread over
/// chunks between 1,300 plain gprims (gprims under a gprim, a morphing
/// mesh read apart from its chunk, and one below a mesh, among them), the
/// bridge's chunked read sends what one pass finds, the layer
/// is byte for byte the one a single process writes, and its masks and
/// violating prims are those of the same cases without the crowd (which
/// never violates; `inherited_purpose_visibility_and_motion_match_the_reference`
/// checks those against the reference). A bad curve in a worker's chunk is
/// refused with the line one process gives.
#[test]
fn many_gprims_read_by_several_processes_give_one_process_answer() {
    let dir = tempdir();
    let plain = py_json("tests/support/make_inherited_shot.py", [dir.path().join("plain").to_str().unwrap()]);
    let crowded = py_json("tests/support/make_inherited_shot.py", [dir.path().join("crowd").to_str().unwrap(), "--crowd", "1300"]);
    let run = |stage: &str, processes: &str, name: &str| {
        let layer = dir.path().join(format!("{name}.stereo.usda"));
        let report = dir.path().join(format!("{name}.json"));
        let out = std::process::Command::new(bin())
            .args(["annotate", stage, "-o", layer.to_str().unwrap(), "--report", report.to_str().unwrap(), "-q"])
            .env_clear()
            .env("PATH", "/usr/bin:/bin")
            .env("HOME", std::env::temp_dir())
            .env("USDSTEREO_BRIDGE_PROCESSES", processes)
            .output()
            .expect("run usdstereo");
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        (std::fs::read(&layer).unwrap(), read_json(&report))
    };
    let (plain, crowded) = (plain["shot"].as_str().unwrap(), crowded["shot"].as_str().unwrap());
    let (_, alone) = run(plain, "1", "plain");
    let (one, one_report) = run(crowded, "1", "one");
    let (three, three_report) = run(crowded, "3", "three");
    assert!(one == three, "three bridge processes wrote another layer than one");
    assert_eq!(one_report["frames"], three_report["frames"]);
    assert_eq!(one_report["frames"], alone["frames"], "the crowd changed the masks or the violating prims");
    // The chunked read sends what one pass of the stage finds, each thing
    // once (a mesh below a mesh that streams its frames is taken back from
    // its chunk's capture and read by the bridge).
    let paths = py_json("tests/support/check_read_paths.py", [crowded]);
    assert_eq!(paths["equal"], true, "the chunked read and one pass sent different things: {paths}");
    assert!(paths["meshes"].as_u64().unwrap() > 1300, "{paths}");
    // Placements that share a moving parent's transform (/World/Pass/Row's
    // two vans) share its blob: 7 animated placements, 6 transforms.
    assert_eq!((paths["animated_placements"].as_u64(), paths["animated_blobs"].as_u64()), (Some(7), Some(6)), "{paths}");
    // A bad input met in a worker's chunk is the line one process gives.
    let bad = py_json("tests/support/make_inherited_shot.py", [dir.path().join("bad").to_str().unwrap(), "--crowd", "1300", "--bad-curve"]);
    let refusals: Vec<String> = ["1", "3"]
        .iter()
        .map(|processes| {
            let out = std::process::Command::new(bin())
                .args(["annotate", bad["shot"].as_str().unwrap(), "-o", dir.path().join("bad.stereo.usda").to_str().unwrap(), "-q"])
                .env("USDSTEREO_BRIDGE_PROCESSES", processes)
                .output()
                .unwrap();
            assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
            String::from_utf8_lossy(&out.stderr).into_owned()
        })
        .collect();
    assert_eq!(refusals[0], refusals[1]);
    assert!(refusals[0].contains("/World/CrowdAfter/Tangle") && refusals[0].contains("curveVertexCounts [2, 2] sum to 4"), "{}", refusals[0]);
    // A bad setting is one clear line, not a traceback.
    let bad = std::process::Command::new(bin())
        .args(["annotate", crowded, "-o", dir.path().join("bad.usda").to_str().unwrap(), "-q"])
        .env("USDSTEREO_BRIDGE_PROCESSES", "many")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("USDSTEREO_BRIDGE_PROCESSES") && stderr.lines().count() == 1, "{stderr}");
}

#[test]
fn layer_follows_the_output_contract() {
    let stage = sample("street_offaxis.usda");
    let a = annotate(&stage, &[]);
    let rb = &a.readback;
    // Shot metadata carried over; parameters recorded.
    assert_eq!(rb["layer_up_axis"], "Y");
    assert_eq!(rb["layer_meters_per_unit"].as_f64(), Some(0.01));
    assert_eq!(rb["custom"]["usdstereo"]["maskMode"], "exact");
    assert_eq!(rb["custom"]["usdstereo"]["camera"], "/World/StereoCam");
    assert_eq!(rb["guides_purpose"], "guide");
    // overs for existing prims only; defs only below the rig camera.
    for (path, spec) in rb["specifiers"].as_object().unwrap() {
        if spec.as_str().unwrap().contains("Def") {
            assert!(path.starts_with("/World/StereoCam/"), "{path} is a def outside the rig camera");
        } else {
            assert!(!path.starts_with("/World/StereoCam/"), "{path} is an over of a prim the shot does not have");
        }
    }
    // Every frame has samples; each mask quad lies at its depth in the rig
    // camera's space (a centre-pivot rig: P's space is the rig's).
    let frames = rb["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 48);
    for f in frames {
        for side in ["left", "right"] {
            let pts = f[side]["points_local"].as_array().unwrap();
            assert_eq!(pts.len(), 4);
            if let Some(d) = f[format!("{side}_depth")].as_f64() {
                for p in pts {
                    let z = p[2].as_f64().unwrap();
                    assert!((z + d).abs() < 1e-3 * d, "mask point z {z} vs depth {d}");
                }
                // The left mask hugs the left frame edge, the right the right.
                let xs: Vec<f64> = pts.iter().map(|p| p[0].as_f64().unwrap()).collect();
                let mid = xs.iter().sum::<f64>() / 4.0;
                assert!(if side == "left" { mid < 0.0 } else { mid > 0.0 }, "{side} mask on the wrong side");
            }
        }
    }
    let text = std::fs::read_to_string(&a.layer).unwrap();
    assert!(!text.contains("subLayers"), "the override layer must not sublayer the shot");
    assert!(text.contains("def Mesh \"Left\"") && text.contains("def Mesh \"Right\""));
    assert!(text.contains("rel material:binding = </World/StereoCam/FloatingWindow/Looks/MaskBlack>"));
    assert!(text.contains("def Camera \"LeftEye\"") && text.contains("uniform token stereoRole = \"left\""));
}

#[test]
fn output_is_deterministic_and_usdc_by_extension() {
    let stage = sample("toein_rig.usda");
    let dir = tempdir();
    let (a, b, c) = (dir.path().join("a.usda"), dir.path().join("b.usda"), dir.path().join("c.usdc"));
    for out in [&a, &b, &c] {
        usdstereo(["annotate", stage.to_str().unwrap(), "-q", "-o", out.to_str().unwrap()]).ok();
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "two runs differ");
    assert!(std::fs::read(&c).unwrap().starts_with(b"PXR-USDC"), "-o x.usdc is not a crate file");
}

#[test]
fn default_output_goes_next_to_the_stage() {
    let dir = tempdir();
    let stage = dir.path().join("shot.usda");
    std::fs::copy(bad_stage("good_rig.usda"), &stage).unwrap();
    let r = usdstereo(["annotate", stage.to_str().unwrap()]);
    r.ok();
    assert!(dir.path().join("shot.stereo.usda").is_file());
    assert!(r.stdout.contains("shot.stereo.usda"), "the tool says where the layer is: {}", r.stdout);
}

#[test]
fn smooth_masks_cover_every_violation_and_ease_back() {
    let stage = sample("street_offaxis.usda");
    let exact = annotate(&stage, &["--mask-mode", "exact"]);
    let smooth = annotate(&stage, &["--mask-mode", "smooth", "--ease-rate", "0.002"]);
    let e = exact.report["frames"].as_array().unwrap();
    let s = smooth.report["frames"].as_array().unwrap();
    let mut eased = 0;
    for side in ["left", "right"] {
        let mut prev: Option<f64> = None;
        for (fe, fs) in e.iter().zip(s) {
            let (de, ds) = (fe[side]["mask_depth"].as_f64(), fs[side]["mask_depth"].as_f64());
            if let Some(de) = de {
                let ds = ds.expect("smooth mode dropped a needed mask");
                assert!(ds <= de, "smooth mask behind the exact one: {ds} > {de}");
            }
            if let (Some(p), Some(d)) = (prev, ds) {
                if d > p {
                    eased += 1;
                    // Eases back: parallax changes by at most the rate.
                    let k_t = 35.0 / 36.0 * fs["interaxial"].as_f64().unwrap();
                    assert!(k_t * (1.0 / p - 1.0 / d) <= 0.002 * (1.0 + 1e-6) || de == ds, "jump back {p} -> {d}");
                }
            }
            prev = ds;
        }
    }
    assert!(eased > 0, "the smooth masks never eased back");
}

#[test]
fn timings_are_written_for_every_command_that_reads_a_stage() {
    let dir = tempdir();
    let stage = sample("toein_rig.usda");
    for (cmd, output) in [("annotate", Some("a.usda")), ("city", Some("c.usda")), ("check", None)] {
        let timings = dir.path().join(format!("{cmd}.json"));
        let mut args: Vec<String> = vec![cmd.into(), stage.to_string_lossy().into(), "-q".into(), "--timings".into(), timings.to_string_lossy().into()];
        if let Some(o) = output {
            args.extend(["-o".to_string(), dir.path().join(o).to_string_lossy().into_owned()]);
        }
        usdstereo(&args).ok();
        let t = read_json(&timings);
        for key in ["read_s", "detect_s", "write_s", "total_s", "peak_rss_mb"] {
            assert!(t[key].as_f64().is_some_and(|v| v >= 0.0), "{cmd}: {key} missing in {t}");
        }
        let total = t["total_s"].as_f64().unwrap();
        assert!(t["read_s"].as_f64().unwrap() <= total && t["peak_rss_mb"].as_f64().unwrap() > 10.0, "{cmd}: {t}");
    }
}

/// With workers the rig is searched for in a forked worker while the read
/// is planned (`SearchAside`, on stages of 2,000 prims or more). Behind a
/// crowd of 2,500 prims, the rig it finds and its refusals (two stereo
/// cameras, a StereoCameraAPI on an Xform) are those of one process.
#[test]
fn the_rig_searched_aside_is_the_one_a_single_process_finds() {
    let dir = tempdir();
    let second = "def Camera \"Other\" (\n        prepend apiSchemas = [\"StereoCameraAPI\"]\n    )\n    {\n        float stereo:interaxial = 0.065\n        float stereo:convergenceDistance = 5\n    }\n";
    let misapplied = "def Xform \"Wrong\" (\n        prepend apiSchemas = [\"StereoCameraAPI\"]\n    )\n    {\n    }\n";
    for (name, extra, refusal) in [
        ("crowded.usda", "", None),
        ("two_rigs.usda", second, Some("several stereo cameras (/World/Rig/Mount/Cam, /World/Other)")),
        ("misapplied.usda", misapplied, Some("/World/Wrong: StereoCameraAPI is on a Xform prim")),
    ] {
        let stage = rig_with(dir.path(), name, "inherited", 2500, extra);
        let runs: Vec<(Run, Vec<u8>)> = ["1", "2"]
            .iter()
            .map(|processes| {
                let layer = dir.path().join(format!("{name}.{processes}.stereo.usda"));
                let mut r = usdstereo_env(["annotate", stage.to_str().unwrap(), "-o", layer.to_str().unwrap()], &[("USDSTEREO_BRIDGE_PROCESSES", processes)]);
                r.stdout = r.stdout.replace(layer.to_str().unwrap(), "LAYER");
                let bytes = std::fs::read(&layer).unwrap_or_default();
                (r, bytes)
            })
            .collect();
        let ((one, one_layer), (two, two_layer)) = (&runs[0], &runs[1]);
        assert_eq!((one.code, &one.stdout, &one.stderr), (two.code, &two.stdout, &two.stderr), "{name}: two processes answered otherwise than one");
        match refusal {
            None => {
                one.ok();
                assert!(!one_layer.is_empty() && one_layer == two_layer, "{name}: two processes wrote another layer than one");
                assert!(one.stdout.contains("camera /World/Rig/Mount/Cam"), "{name}: {}", one.stdout);
            }
            Some(line) => {
                assert_eq!(one.code, 2, "{name}: {}", one.stderr);
                assert!(one.stderr.contains(line), "{name}: {}", one.stderr);
            }
        }
    }
}

/// A stage with a stereo camera two prims below /World/Rig (its
/// `visibility` as given), a quad child of the camera at the left frame
/// edge, and a box at the left frame edge in front of the screen.
fn rig_under(dir: &Path, name: &str, visibility: &str) -> std::path::PathBuf {
    rig_with(dir, name, visibility, 0, "")
}

/// [`rig_under`] with `crowd` empty Xforms under /World/Crowd before the
/// rig, and `extra` prims of /World after the box.
fn rig_with(dir: &Path, name: &str, visibility: &str, crowd: usize, extra: &str) -> std::path::PathBuf {
    let quad = |x0: f64, x1: f64, z: f64| {
        format!("int[] faceVertexCounts = [4]\n        int[] faceVertexIndices = [0, 1, 2, 3]\n        point3f[] points = [({x0}, -0.1, {z}), ({x1}, -0.1, {z}), ({x1}, 0.1, {z}), ({x0}, 0.1, {z})]")
    };
    let crowd: String = (0..crowd).map(|k| format!("        def Xform \"C{k}\" {{}}\n")).collect();
    let text = format!(
        "#usda 1.0\n(\n    startTimeCode = 1\n    endTimeCode = 2\n    upAxis = \"Y\"\n    metersPerUnit = 1\n)\n\ndef Xform \"World\"\n{{\n    def Scope \"Crowd\"\n    {{\n{crowd}    }}\n    def Xform \"Rig\"\n    {{\n        token visibility = \"{visibility}\"\n        def Xform \"Mount\"\n        {{\n        def Camera \"Cam\" (\n            prepend apiSchemas = [\"StereoCameraAPI\"]\n        )\n        {{\n            float focalLength = 35\n            float horizontalAperture = 36\n            float verticalAperture = 20.25\n            float2 clippingRange = (0.1, 1000)\n            float stereo:interaxial = 0.065\n            float stereo:convergenceDistance = 5\n            def Mesh \"Lens\"\n            {{\n        {}\n            }}\n        }}\n        }}\n    }}\n    def Mesh \"Box\"\n    {{\n        {}\n    }}\n    {extra}}}\n",
        quad(-0.3, -0.2, -0.5),
        quad(-1.2, -0.9, -2.0)
    );
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Without `--camera` the rig is found in the walk that plans the read: a
/// camera below a hidden prim is found, what lies below the rig is left out
/// (its own geometry draws nothing), and the layer is the one `--camera`
/// gives (found by a walk of its own there).
#[test]
fn the_rig_found_while_planning_is_the_one_named() {
    let dir = tempdir();
    for (name, visibility) in [("visible.usda", "inherited"), ("hidden.usda", "invisible")] {
        let stage = rig_under(dir.path(), name, visibility);
        let found = annotate(&stage, &[]);
        let named = annotate(&stage, &["--camera", "/World/Rig/Mount/Cam"]);
        assert_eq!(found.report["camera"], "/World/Rig/Mount/Cam", "{name}");
        assert!(std::fs::read(&found.layer).unwrap() == std::fs::read(&named.layer).unwrap(), "{name}: the found rig's layer differs from the named rig's");
        let prims: Vec<&str> = found.report["frames"].as_array().unwrap().iter().flat_map(|f| ["left", "right"].map(|s| f[s]["prims"].as_array().unwrap().iter().filter_map(Value::as_str))).flatten().collect();
        assert!(prims.contains(&"/World/Box"), "{name}: the box at the frame edge violates: {prims:?}");
        assert!(!prims.contains(&"/World/Rig/Mount/Cam/Lens"), "{name}: the rig's own geometry counted: {prims:?}");
    }
}
