//! Shots as studios deliver them: a look that does not compose must not stop
//! a stereo check, geometry that may be missing is a warning recorded in the
//! layer, `--strict` refuses as before, and `--asset-path`, `--variant` and
//! `.usdz` packages resolve as a pipeline expects. Every stage is made with
//! pxr by `tests/support/make_studio_shot.py`; detection is compared frame
//! by frame with the exact reference (`tests/support/reference.py`).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use crate::util::*;

/// Relative agreement of the tool's d_min with the reference's.
const D_MIN_TOLERANCE: f64 = 1e-5;

struct Shots {
    dir: tempfile::TempDir,
    shot: PathBuf,
    side_right: PathBuf,
    usdz_shot: PathBuf,
    search: PathBuf,
}

fn shots() -> Shots {
    let dir = tempdir();
    let v = py_json("tests/support/make_studio_shot.py", [dir.path()]);
    let p = |k: &str| PathBuf::from(v[k].as_str().unwrap());
    Shots { shot: p("shot"), side_right: p("side_right"), usdz_shot: p("usdz_shot"), search: p("search"), dir }
}

/// Writes the chair payload the shot references (it was missing).
fn write_chair(s: &Shots) {
    let r = py("tests/support/make_studio_shot.py", [s.dir.path().as_os_str(), "--chair".as_ref()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// `annotate STAGE -o OUT --report REPORT EXTRA...`: the run, the report.
fn annotate(stage: &Path, out: &Path, extra: &[&str]) -> (Run, Value) {
    let report = out.with_extension("report.json");
    let mut args = vec!["annotate".to_string(), s(stage), "-o".into(), s(out), "--report".into(), s(&report)];
    args.extend(extra.iter().map(|a| a.to_string()));
    let r = usdstereo(&args);
    r.ok();
    let v = read_json(&report);
    (r, v)
}

/// The reference's answer, with `search` as the default resolver's search
/// path when given (as `--asset-path` gives it to the tool).
fn reference_with(stage: &Path, search: Option<&Path>) -> Value {
    let dir = tempdir();
    let out = dir.path().join("ref.json");
    let mut cmd = Command::new(python());
    cmd.arg(root().join("tests/support/reference.py")).arg(stage).arg("--json").arg(&out).current_dir(root());
    if let Some(p) = search {
        cmd.env("PXR_AR_DEFAULT_SEARCH_PATH", p);
    }
    let o = cmd.output().unwrap();
    assert!(o.status.success(), "reference failed: {}", String::from_utf8_lossy(&o.stderr));
    read_json(&out)
}

/// Every frame and side: the same d_min (within the tolerance) and the same
/// violating prims as the reference.
#[track_caller]
fn assert_matches(report: &Value, reference: &Value, what: &str) {
    let (ours, theirs) = (report["frames"].as_array().unwrap(), reference["frames"].as_array().unwrap());
    assert_eq!(ours.len(), theirs.len(), "{what}: frame count");
    for (o, r) in ours.iter().zip(theirs) {
        for side in ["left", "right"] {
            let frame = &r["frame"];
            match (o[side]["d_min"].as_f64(), r[side]["d_min"].as_f64()) {
                (Some(a), Some(b)) => assert!((a - b).abs() / b < D_MIN_TOLERANCE, "{what} frame {frame} {side}: d_min {a} vs the reference's {b}"),
                (None, None) => {}
                (a, b) => panic!("{what} frame {frame} {side}: d_min {a:?} vs the reference's {b:?}"),
            }
            assert_eq!(o[side]["prims"], r[side]["prims"], "{what} frame {frame} {side}: violating prims");
        }
    }
}

/// The violating prims of `side` on every frame (the shots are static).
fn prims(report: &Value, side: &str) -> Vec<String> {
    let frames = report["frames"].as_array().unwrap();
    let first = &frames[0][side]["prims"];
    assert!(frames.iter().all(|f| &f[side]["prims"] == first), "the shot is static: {side} prims should not change");
    first.as_array().unwrap().iter().map(|p| p.as_str().unwrap().to_string()).collect()
}

/// The `usdstereo` dictionary of a layer's customLayerData, read with pxr.
fn recorded(layer: &Path) -> Value {
    let code = "import json, sys\nfrom pxr import Sdf\nd = Sdf.Layer.FindOrOpen(sys.argv[1]).customLayerData.get('usdstereo', {})\n\
                def plain(v):\n    if isinstance(v, dict): return {k: plain(x) for k, x in v.items()}\n    if isinstance(v, (str, int, float, bool)): return v\n    return [plain(x) for x in v]\nprint(json.dumps(plain(dict(d))))";
    let o = Command::new(python()).args(["-c", code]).arg(layer).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The `side` variant selection of /World/Switch on a stage of `layer` over `shot`.
fn selection_over_shot(layer: &Path, shot: &Path) -> String {
    let code = "import sys\nfrom pxr import Sdf, Usd\nroot = Sdf.Layer.CreateAnonymous('.usda')\nroot.subLayerPaths = sys.argv[1:3]\n\
                stage = Usd.Stage.Open(root)\nprint(stage.GetPrimAtPath('/World/Switch').GetVariantSet('side').GetVariantSelection())";
    let o = Command::new(python()).args(["-c", code]).arg(layer).arg(shot).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).trim().to_string()
}

fn warning_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.starts_with("usdstereo: warning: ")).collect()
}

fn issue_prims(report: &Value, key: &str) -> Vec<String> {
    report["composition"][key].as_array().unwrap().iter().map(|i| i["prim"].as_str().unwrap().to_string()).collect()
}

#[test]
fn missing_looks_are_notes_missing_models_are_warnings_and_the_check_goes_on() {
    let shots = shots();
    let out = shots.dir.path().join("shot.stereo.usda");
    let (r, report) = annotate(&shots.shot, &out, &[]);
    // Warnings on stderr, each naming the prim and the asset; notes only counted.
    let warnings = warning_lines(&r.stderr);
    assert_eq!(warnings.len(), 3, "{}", r.stderr);
    for (prim, asset) in [("/World/Chair", "chair_payload.usda"), ("/World/Mystery", "mystery.usda"), ("/World/Table", "@props/table.usda@")] {
        assert!(warnings.iter().any(|w| w.contains(&format!("{prim}: ")) && w.contains(asset)), "no warning naming {prim} and {asset}: {}", r.stderr);
    }
    assert!(!r.stderr.contains("note:") && !r.stderr.contains("mtlx"), "notes are listed with -v only: {}", r.stderr);
    assert!(r.stdout.contains("composition: 3 warnings") && r.stdout.contains("4 notes"), "{}", r.stdout);
    // The report lists both; the MaterialX file exists but usd-core cannot open it.
    // The OpenChessSet's pattern: an empty Scope referencing a MaterialX file.
    assert_eq!(issue_prims(&report, "notes"), ["/World/Key", "/World/King/Materials", "/World/Looks/Mat", "/World/Looks/MatX"]);
    assert_eq!(issue_prims(&report, "warnings"), ["/World/Chair", "/World/Mystery", "/World/Table"]);
    let notes = report["composition"]["notes"].as_array().unwrap();
    assert!(notes[3]["asset"].as_str().unwrap().ends_with("looks/King_mat.mtlx") && shots.dir.path().join("looks/King_mat.mtlx").is_file());
    assert!(notes[2]["asset"].as_str().unwrap().ends_with("looks/missing_look.usda"));
    // The layer records what the check could not see.
    let rec = recorded(&out);
    let w: Vec<&str> = rec["composition"]["warnings"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(w.len(), 3);
    assert!(w[0].starts_with("/World/Chair: @") && w[0].ends_with("chair_payload.usda@ (payload)"), "{w:?}");
    assert_eq!(rec["composition"]["notes"].as_array().unwrap().len(), 4);
    // -v lists the notes, naming prim and asset.
    let verbose = usdstereo(["annotate", &s(&shots.shot), "-o", &s(&out), "-v"]);
    verbose.ok();
    let note_lines: Vec<&str> = verbose.stderr.lines().filter(|l| l.starts_with("usdstereo: note: ")).collect();
    assert_eq!(note_lines.len(), 4, "{}", verbose.stderr);
    assert!(note_lines.iter().any(|l| l.contains("/World/Looks/MatX: reference @") && l.contains("King_mat.mtlx")), "{note_lines:?}");
    // What composed is checked exactly: the referenced .usdz prop and the
    // authored variant (left) violate on the left.
    assert_matches(&report, &reference_with(&shots.shot, None), "shot.usda");
    assert_eq!(prims(&report, "left"), ["/World/Packaged/Body", "/World/Switch/Box"]);
    assert!(prims(&report, "right").is_empty());
}

#[test]
fn strict_refuses_any_composition_error_with_one_line() {
    let shots = shots();
    let out = shots.dir.path().join("strict.stereo.usda");
    let (shot, o) = (s(&shots.shot), s(&out));
    for args in [vec!["annotate", &shot, "--strict", "-o", &o], vec!["city", &shot, "--strict", "-o", &o], vec!["check", &shot, "--strict"]] {
        let command = args[0];
        let r = usdstereo(&args);
        assert_eq!(r.code, 2, "{command} --strict: {} {}", r.stdout, r.stderr);
        let lines: Vec<&str> = r.stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{command}: one line, got {}", r.stderr);
        assert!(lines[0].starts_with("usdstereo: error: ") && lines[0].contains("Could not open asset @") && lines[0].ends_with("(and 6 more composition errors)"), "{}", lines[0]);
        assert!(!out.exists());
    }
    // A shot that composes cleanly passes --strict.
    let (r, report) = annotate(&bad_stage("good_rig.usda"), &out, &["--strict"]);
    assert!(warning_lines(&r.stderr).is_empty() && report["composition"]["notes"].as_array().unwrap().is_empty());
}

#[test]
fn search_paths_resolve_as_the_default_resolver_does() {
    let shots = shots();
    let out = shots.dir.path().join("search.stereo.usda");
    let (r, report) = annotate(&shots.shot, &out, &["--asset-path", &s(&shots.search)]);
    assert!(!r.stderr.contains("/World/Table"), "the table resolves through the search path: {}", r.stderr);
    assert_eq!(warning_lines(&r.stderr).len(), 2, "{}", r.stderr);
    assert_eq!(prims(&report, "right"), ["/World/Table/Top"]);
    assert_matches(&report, &reference_with(&shots.shot, Some(&shots.search)), "shot.usda with the search path");
    assert_eq!(recorded(&out)["assetPaths"], serde_json::json!([s(&shots.search)]));
    // A search path that is not a folder is an error naming it.
    let r = usdstereo(["annotate", &s(&shots.shot), "-o", &s(&out), "--asset-path", "/no/such/folder"]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.trim() == "usdstereo: error: --asset-path /no/such/folder: no such folder", "{}", r.stderr);
}

#[test]
fn a_variant_selection_changes_which_geometry_violates() {
    let shots = shots();
    let out = shots.dir.path().join("variant.stereo.usda");
    let (_, authored) = annotate(&shots.shot, &out, &[]);
    assert!(prims(&authored, "left").contains(&"/World/Switch/Box".to_string()));
    assert!(recorded(&out)["variants"].is_null(), "no --variant, nothing recorded");
    let (_, right) = annotate(&shots.shot, &out, &["--variant", "/World/Switch:side=right"]);
    assert_eq!(prims(&right, "left"), ["/World/Packaged/Body"]);
    assert_eq!(prims(&right, "right"), ["/World/Switch/Box"]);
    // The reference on a stage that authors the same selection.
    assert_matches(&right, &reference_with(&shots.side_right, None), "shot.usda with side=right");
    assert_eq!(recorded(&out)["variants"], serde_json::json!(["/World/Switch:side=right"]));
    // The layer authors the selection: over the shot it composes what was checked.
    assert_eq!(selection_over_shot(&out, &shots.shot), "right");
    annotate(&shots.shot, &out, &[]);
    assert_eq!(selection_over_shot(&out, &shots.shot), "left");
    for (bad, expect) in [
        ("/World/Switch:side=up", "variant set side of /World/Switch has no variant up (its variants: left, right)"),
        ("/World/Switch:colour=red", "/World/Switch has no variant set colour (its variant sets: side)"),
        ("/World/Nope:side=left", "no prim at /World/Nope"),
    ] {
        let r = usdstereo(["annotate", &s(&shots.shot), "-o", &s(&out), "--variant", bad]);
        assert_eq!(r.code, 2, "{bad}");
        let last = r.stderr.lines().last().unwrap();
        assert_eq!(last, format!("usdstereo: error: --variant {bad}: {expect}"));
    }
}

#[test]
fn usdz_packages_work_as_the_shot_and_as_referenced_assets() {
    let shots = shots();
    let default_out = shots.usdz_shot.with_file_name("shot_pkg.stereo.usda");
    let r = usdstereo(["annotate", &s(&shots.usdz_shot), "--report", &s(&shots.dir.path().join("pkg.json"))]);
    r.ok();
    assert!(default_out.is_file(), "the layer goes next to the package");
    let report = read_json(&shots.dir.path().join("pkg.json"));
    assert_eq!(prims(&report, "left"), ["/World/Near"]);
    assert_eq!(prims(&report, "right"), ["/World/Part/Box"], "a reference inside the package resolves");
    assert_eq!(issue_prims(&report, "notes"), ["/World/Looks/Mat"], "a MaterialX file the package lacks is a note");
    assert!(warning_lines(&r.stderr).is_empty(), "{}", r.stderr);
    assert_matches(&report, &reference_with(&shots.usdz_shot, None), "shot_pkg.usdz");
}

#[test]
fn every_command_goes_on_and_warns_the_same() {
    let shots = shots();
    let d = shots.dir.path();
    let shot = s(&shots.shot);
    let chair = |r: &Run, command: &str| {
        r.ok();
        assert!(warning_lines(&r.stderr).iter().any(|w| w.starts_with("usdstereo: warning: /World/Chair: payload @")), "{command}: {}", r.stderr);
    };
    let city = d.join("shot.city.usda");
    let r = usdstereo(["city", &shot, "-o", &s(&city)]);
    chair(&r, "city");
    assert!(r.stdout.contains("composition: 3 warnings"), "{}", r.stdout);
    assert_eq!(recorded(&city)["composition"]["warnings"].as_array().unwrap().len(), 3);
    chair(&usdstereo(["check", &shot]), "check");
    chair(&usdstereo(["check", &shot, "--city", &s(&city)]), "check --city");
    chair(&usdstereo(["preview", &shot, "--frame", "1", "-o", &s(&d.join("preview")), "--width", "64"]), "preview");
    let r = usdstereo(["report", &shot, "-o", &s(&d.join("report")), "--width", "64", "--thumb-width", "32", "--depth-width", "32"]);
    chair(&r, "report");
    assert_eq!(issue_prims(&read_json(&d.join("report/detection.json")), "warnings"), ["/World/Chair", "/World/Mystery", "/World/Table"]);
    // The farm passes the options on to every chunk (search paths absolute).
    let r = usdstereo(["farm", &shot, "--chunk", "2", "--print-tasks", "--asset-path", &s(&shots.search), "--variant", "/World/Switch:side=right", "-o", &s(&d.join("farm.usda"))]);
    r.ok();
    let tasks: Vec<&str> = r.stdout.lines().collect();
    assert_eq!(tasks.len(), 2);
    for t in &tasks {
        assert!(t.contains(&format!("--asset-path={}", s(&shots.search))) && t.contains("--variant=/World/Switch:side=right"), "{t}");
    }
}

#[test]
fn a_partial_made_while_a_payload_was_missing_is_not_merged_with_one_made_after() {
    let shots = shots();
    let d = shots.dir.path();
    let shot = s(&shots.shot);
    let opts = ["--asset-path", &s(&shots.search), "--variant", "/World/Switch:side=right"];
    let partial = |name: &str, frames: &str| {
        let mut args = vec!["annotate".to_string(), shot.clone(), format!("--frames={frames}"), "--partial".into(), s(&d.join("parts").join(name))];
        args.extend(opts.iter().map(|a| a.to_string()));
        usdstereo(&args).ok();
    };
    let finalize = |out: &Path| {
        let mut args = vec!["finalize".to_string(), shot.clone(), s(&d.join("parts")), "-o".into(), s(out)];
        args.extend(opts.iter().map(|a| a.to_string()));
        usdstereo(&args)
    };
    partial("1_1.usdstereo", "1:1");
    // The payload appears between the chunks: its geometry now counts.
    write_chair(&shots);
    partial("2_3.usdstereo", "2:3");
    let r = finalize(&d.join("farm.stereo.usda"));
    assert_eq!(r.code, 2, "{}", r.stdout);
    let last = r.stderr.lines().last().unwrap();
    assert!(last.contains("1_1.usdstereo: made from another shot: its set of unresolved assets is [/World/Chair: @") && last.contains("this shot's is [/World/Key"), "{last}");
    // The chunk made again: the merge is the layer a single run writes.
    partial("1_1.usdstereo", "1:1");
    finalize(&d.join("farm.stereo.usda")).ok();
    let single = d.join("single.stereo.usda");
    let (r, report) = annotate(&shots.shot, &single, &opts);
    assert!(!r.stderr.contains("/World/Chair"), "{}", r.stderr);
    assert!(prims(&report, "left").contains(&"/World/Chair/Seat".to_string()), "the payload's geometry violates");
    assert_eq!(std::fs::read(d.join("farm.stereo.usda")).unwrap(), std::fs::read(&single).unwrap(), "finalize and a single run write the same layer");
    let rec = recorded(&single);
    assert_eq!(rec["composition"]["warnings"], serde_json::json!([format!("/World/Mystery: @{}@ (reference)", s(&d.join("mystery.usda")))]));
}

/// A set as a layout department ships it (bench h's writer, at a small
/// size: `tests/support/make_layout_set.py`): payloads of component assets
/// with a `lod` variant set, materials, primvars and bound GeomSubsets,
/// placed by three ops in district groups, every third placement moving,
/// under a group that scales and moves them. Read by two bridge processes,
/// and with every placement instanceable (the moving instances' meshes
/// then share one transform), the tool agrees with the reference on every
/// frame; both sides violate, moving placements among them.
#[test]
fn a_layout_set_of_payloads_matches_the_reference_as_placed_and_as_instances() {
    let dir = tempdir();
    let v = py_json("tests/support/make_layout_set.py", [dir.path()]);
    let (set, instanced) = (PathBuf::from(v["set"].as_str().unwrap()), PathBuf::from(v["instanced"].as_str().unwrap()));
    let reference = reference(&set, &["--frames", "1001:1024"]);
    for (stage, name) in [(&set, "set"), (&instanced, "instanced")] {
        let out = dir.path().join(format!("{name}.stereo.usda"));
        let report = dir.path().join(format!("{name}.json"));
        let r = usdstereo_env(
            ["annotate", &s(stage), "--frames", "1001:1024", "-o", &s(&out), "--report", &s(&report), "-q"],
            &[("USDSTEREO_BRIDGE_PROCESSES", "2")],
        );
        r.ok();
        assert_matches(&read_json(&report), &reference, name);
    }
    // Placements k = 0, 3, 6, ... move; the names are /World/Set/districtD/Akkkkk/...
    let moving = |side: &str| {
        reference["frames"].as_array().unwrap().iter().flat_map(|f| f[side]["prims"].as_array().unwrap().clone()).any(|p| {
            let k: u32 = p.as_str().unwrap().split('/').nth(4).unwrap()[1..].parse().unwrap();
            k % 3 == 0
        })
    };
    let violating = |side: &str| reference["frames"].as_array().unwrap().iter().filter(|f| f[side]["d_min"].is_f64()).count();
    assert!(violating("left") >= 5 && violating("right") >= 5, "few violations: {reference}");
    assert!(moving("left"), "no moving placement violates: {reference}");
}

#[test]
fn transform_ops_of_production_exports_match_the_reference() {
    // Maya's pivot stack, `!resetXformStack!` below a moving parent, an
    // inverse matrix op, an animated orient, an inactive prim and a
    // reference retimed by its layer offset, all below a matrix op sampled
    // on every frame (tests/support/make_transform_ops_shot.py); and the
    // same shot far from the origin.
    let dir = tempdir();
    let v = py_json("tests/support/make_transform_ops_shot.py", [dir.path()]);
    let shot = PathBuf::from(v["shot"].as_str().unwrap());
    let reference = reference(&shot, &["--frames", "1001:1024"]);
    for processes in ["1", "2"] {
        let out = dir.path().join(format!("p{processes}.stereo.usda"));
        let report = dir.path().join(format!("p{processes}.json"));
        let r = usdstereo_env(
            ["annotate", &s(&shot), "--frames", "1001:1024", "-o", &s(&out), "--report", &s(&report), "-q"],
            &[("USDSTEREO_BRIDGE_PROCESSES", processes)],
        );
        r.ok();
        assert_matches(&read_json(&report), &reference, &format!("{processes} processes"));
    }
    // 36 km from the origin, d_min still agrees to D_MIN_TOLERANCE: world
    // transforms stay in doubles until the rig's space.
    let far = PathBuf::from(v["far"].as_str().unwrap());
    let (out, report) = (dir.path().join("far.stereo.usda"), dir.path().join("far.json"));
    usdstereo(["annotate", &s(&far), "--frames", "1001:1024", "-o", &s(&out), "--report", &s(&report), "-q"]).ok();
    assert_matches(&read_json(&report), &crate::util::reference(&far, &["--frames", "1001:1024"]), "36 km from the origin");
    // Every box counts on some frame, the inactive one on none; the reset
    // stack keeps `Fixed` where the camera started (it leaves the frame),
    // and the layer offset brings `Offset` in only after frame 1008.
    let frames = reference["frames"].as_array().unwrap();
    let counts_at = |name: &str| -> Vec<i64> {
        frames
            .iter()
            .filter(|f| ["left", "right"].iter().any(|side| f[*side]["prims"].as_array().unwrap().iter().any(|p| p.as_str().unwrap().ends_with(&format!("/{name}")))))
            .map(|f| f["frame"].as_i64().unwrap())
            .collect()
    };
    for name in v["boxes"].as_array().unwrap() {
        assert!(!counts_at(name.as_str().unwrap()).is_empty(), "{name} never counts: {reference}");
    }
    assert!(counts_at("Inactive").is_empty(), "an inactive prim counts: {reference}");
    let fixed = counts_at("Fixed");
    assert!(fixed.contains(&1001) && !fixed.contains(&1024), "the reset stack did not hold Fixed in place: {fixed:?}");
    let offset = counts_at("Offset");
    assert!(offset.iter().all(|f| *f > 1008) && offset.contains(&1024), "the layer offset's timing: {offset:?}");
}

/// The bridge's stats line of an `annotate -v` run (`read N meshes, ...:
/// {stats}`).
fn read_stats(stderr: &str) -> Value {
    let line = stderr.lines().find(|l| l.contains(" triangles placed): ")).unwrap_or_else(|| panic!("no stats line: {stderr}"));
    serde_json::from_str(&line[line.find('{').unwrap()..]).unwrap()
}

/// A set of 200 payloads is composed in parts (python_bridge/parts.py):
/// blocks of 32 payloads, dealt in turn to the bridge and its workers,
/// each loaded, planned, read and let go of by its own process, one block
/// at a time. Read so, the set agrees with the reference. Every shot that
/// takes the read down another
/// path (tests/support/make_layout_set.py lists them) gives, with two and
/// three processes, the same layer and report bytes and the same warnings
/// as one process reading the whole stage: the set's own prims among the
/// payloads, a hidden district and a point instancer beside the set; a
/// point instancer in a worker's block (handed back to the bridge); a mesh
/// whose points move in one (left to the bridge, which composes its
/// block); payloads that do not compose on both sides; a hundred sibling
/// placements of a mesh asset; the stereo camera inside a worker's payload
/// and none outside the set (read whole); and a second stereo camera
/// inside a worker's payload (the same error). The meshes come in one
/// process's order (their ids are that order).
#[test]
fn a_payload_set_read_in_parts_gives_what_one_process_reads() {
    read_in_parts_gives_what_one_process_reads(false);
}

/// The same set with references instead of payloads (a studio's set, bench
/// case f) is cut by population masks: each process masks its stage to
/// the prims outside the set and one of its blocks' placements at a time. The
/// hundred sibling placements of a mesh asset are then roots that are
/// gprims, in runs across blocks, and are read in their order too.
#[test]
fn a_set_of_references_read_in_parts_gives_what_one_process_reads() {
    read_in_parts_gives_what_one_process_reads(true);
}

fn read_in_parts_gives_what_one_process_reads(references: bool) {
    let dir = tempdir();
    let mut args = vec![s(dir.path()), "--placements".into(), "200".into()];
    if references {
        args.push("--references".into());
    }
    let v = py_json("tests/support/make_layout_set.py", args);
    let set = PathBuf::from(v["set"].as_str().unwrap());
    let frames = ["--frames", "1001:1012"];
    let reference = reference(&set, &frames);
    // The set's 200 placements share 4 assets: read so, it is read whole,
    // each asset once (python_bridge/shared_assets.py). Each placement is
    // read on its own here, so that the set is read in parts.
    let run = |stage: &Path, processes: &str| -> (Run, Vec<u8>, Vec<u8>) {
        let name = stage.file_stem().unwrap().to_string_lossy().into_owned();
        let out = dir.path().join(format!("{name}.p{processes}.stereo.usda"));
        let report = dir.path().join(format!("{name}.p{processes}.json"));
        let r = usdstereo_env(
            ["annotate", &s(stage), frames[0], frames[1], "-o", &s(&out), "--report", &s(&report), "-v"],
            &[("USDSTEREO_BRIDGE_PROCESSES", processes), ("USDSTEREO_SHARED_ASSETS", "0")],
        );
        r.ok();
        (r, std::fs::read(&out).unwrap(), std::fs::read(&report).unwrap())
    };
    let (parts, _, report) = run(&set, "2");
    assert_eq!(read_stats(&parts.stderr)["parts"], 7, "the set was not read in parts: {}", parts.stderr);
    assert_matches(&serde_json::from_slice(&report).unwrap(), &reference, "read in parts");
    let warnings = |r: &Run| -> Vec<String> { r.stderr.lines().filter(|l| l.starts_with("usdstereo: warning")).map(String::from).collect() };
    let mut cases = vec![("set".to_string(), set.clone())];
    cases.extend(v["parts"].as_object().unwrap().iter().map(|(k, p)| (k.clone(), PathBuf::from(p.as_str().unwrap()))));
    for (name, path) in &cases {
        let (name, path) = (name.as_str(), path.as_path());
        if name == "two_rigs" {
            // Two stereo cameras, one inside a worker's block: the read
            // fails as one process reading the whole stage fails.
            let fails = |processes: &str| {
                let r = usdstereo_env(["annotate", &s(path), frames[0], frames[1], "-o", &s(&dir.path().join("two.usda"))],
                                      &[("USDSTEREO_BRIDGE_PROCESSES", processes), ("USDSTEREO_SHARED_ASSETS", "0")]);
                assert_eq!(r.code, 2, "{name}, {processes} processes: {}", r.stderr);
                r.stderr
            };
            let one = fails("1");
            assert!(one.contains("several stereo cameras"), "{one}");
            assert_eq!(fails("2"), one);
            assert_eq!(fails("3"), one);
            continue;
        }
        let (one, layer, report) = run(path, "1");
        assert!(read_stats(&one.stderr).get("parts").is_none(), "{name}: one process read in parts");
        for processes in ["2", "3"] {
            let (many, many_layer, many_report) = run(path, processes);
            let stats = read_stats(&many.stderr);
            if name == "rig" {
                // The stereo camera inside the set: the rig cannot be found
                // outside it, and the stage is read whole.
                assert!(stats.get("parts").is_none(), "{name}, {processes} processes: read in parts: {stats}");
            } else {
                // 200 placements in blocks of 32 (the set's own prims among them break some).
                assert!(stats["parts"].as_u64().is_some_and(|n| n >= 7), "{name}, {processes} processes: not read in parts: {stats}");
            }
            assert!(many_layer == layer, "{name}, {processes} processes: the layer differs from one process's");
            assert!(many_report == report, "{name}, {processes} processes: the report differs from one process's");
            assert_eq!(warnings(&many), warnings(&one), "{name}, {processes} processes: the warnings differ");
            let count = |key: &str| stats.get(key).and_then(Value::as_u64).unwrap_or(0);
            match name {
                "instancer" => assert!(count("parts_handed_back") > 0, "{name}: nothing was handed back: {stats}"),
                "alone" => assert_eq!(count("parts_units_left"), 1, "{name}: {stats}"),
                _ => assert_eq!(count("parts_handed_back") + count("parts_units_left"), 0, "{name}: {stats}"),
            }
        }
        // The meshes in one process's order (their ids), the same
        // placements (tests/support/check_read_paths.py).
        if name != "missing" && name != "rig" {
            let paths = py_json("tests/support/check_read_paths.py", [s(path), "--parts".into(), "2".into()]);
            assert!(paths["parts"].as_u64().is_some_and(|n| n >= 7), "{name}: {paths}");
            assert_eq!(paths["equal"], true, "{name}: read in parts, the meshes or placements differ from one pass's: {paths}");
        }
        match name {
            "missing" => assert_eq!(warnings(&one).iter().filter(|w| w.contains("missing.usdc")).count(), 2, "{:?}", warnings(&one)),
            "skeleton" => assert!(read_stats(&one.stderr)["meshes"].as_u64().unwrap() < 600, "the hidden district still counts"),
            _ => {}
        }
    }
}

/// Placements that share an asset (python_bridge/shared_assets.py: the
/// same references or payload, variant selections and nothing else of
/// their own but their place and state) are read once per asset and each
/// placed by its own transform and visibility. The layout set's 200
/// placements of 4 assets, as payloads and as references, and every shot
/// over it that makes some placements differ (a child of their own, a
/// point instancer or a moving mesh inside, a missing asset, another `lod`
/// variant, a stereo camera inside, a hidden district, overrides below
/// placements of one asset that differ in one layer) give, read so with
/// one process and with two, the layer and report bytes and the warnings
/// of a read of every placement on its own (`USDSTEREO_SHARED_ASSETS=0`).
/// A set of few repeats is read in parts and shares nothing.
#[test]
fn placements_that_share_an_asset_give_what_each_read_alone_gives() {
    for references in [false, true] {
        let dir = tempdir();
        let mut args = vec![s(dir.path()), "--placements".into(), "200".into()];
        if references {
            args.push("--references".into());
        }
        let v = py_json("tests/support/make_layout_set.py", args);
        let frames = ["--frames", "1001:1012"];
        let run = |stage: &Path, processes: &str, shared: &str| -> (Run, Vec<u8>, Vec<u8>) {
            let name = stage.file_stem().unwrap().to_string_lossy().into_owned();
            let out = dir.path().join(format!("{name}.p{processes}.s{shared}.stereo.usda"));
            let report = dir.path().join(format!("{name}.p{processes}.s{shared}.json"));
            let r = usdstereo_env(
                ["annotate", &s(stage), frames[0], frames[1], "-o", &s(&out), "--report", &s(&report), "-v"],
                &[("USDSTEREO_BRIDGE_PROCESSES", processes), ("USDSTEREO_SHARED_ASSETS", shared)],
            );
            r.ok();
            (r, std::fs::read(&out).unwrap(), std::fs::read(&report).unwrap())
        };
        let warnings = |r: &Run| -> Vec<String> { r.stderr.lines().filter(|l| l.starts_with("usdstereo: warning")).map(String::from).collect() };
        let mut cases = vec![("set".to_string(), PathBuf::from(v["set"].as_str().unwrap()))];
        cases.extend(v["parts"].as_object().unwrap().iter().map(|(k, p)| (k.clone(), PathBuf::from(p.as_str().unwrap()))));
        for (name, path) in cases.iter().filter(|(name, _)| name != "two_rigs") {
            let what = format!("{name} ({})", if references { "references" } else { "payloads" });
            let (alone, layer, report) = run(path, "1", "0");
            let alone_stats = read_stats(&alone.stderr);
            assert!(alone_stats.get("shared_placements").is_none(), "{what}: shared with USDSTEREO_SHARED_ASSETS=0");
            for processes in ["1", "2"] {
                let (shared, shared_layer, shared_report) = run(path, processes, "1");
                let stats = read_stats(&shared.stderr);
                assert!(stats.get("parts").is_none(), "{what}, {processes} processes: a set that shares its assets was read in parts: {stats}");
                let count = |key: &str| stats.get(key).and_then(Value::as_u64).unwrap_or(0);
                // 200 placements of 4 assets (in 8 ways, with another lod),
                // a few made to differ, a hidden district's 20 not placed.
                assert!(count("shared_placements") >= 150, "{what}, {processes} processes: {stats}");
                assert!(count("shared_assets") == if name == "variants" { 8 } else { 4 }, "{what}, {processes} processes: {stats}");
                // Each asset is sent once more, to be shared; every
                // placement of a mesh is sent as before.
                assert_eq!(stats["placements"], alone_stats["placements"], "{what}, {processes} processes: the placements differ");
                assert!(shared_layer == layer, "{what}, {processes} processes: the layer differs from every placement's read on its own");
                assert!(shared_report == report, "{what}, {processes} processes: the report differs from every placement's read on its own");
                assert_eq!(warnings(&shared), warnings(&alone), "{what}, {processes} processes: the warnings differ");
            }
        }
    }
    // 200 placements of 150 assets: a quarter repeat. Read whole, the set
    // would hold the whole stage while reading most of it: it is read in
    // parts by two processes, and by one as a whole stage, each placement
    // on its own both ways, the same bytes.
    let dir = tempdir();
    let v = py_json("tests/support/make_layout_set.py", [s(dir.path()), "--placements".into(), "200".into(), "--assets".into(), "150".into()]);
    let set = PathBuf::from(v["set"].as_str().unwrap());
    let read = |processes: &str| -> (Value, Vec<u8>) {
        let out = dir.path().join(format!("few.p{processes}.stereo.usda"));
        let r = usdstereo_env(["annotate", &s(&set), "--frames", "1001:1012", "-o", &s(&out), "-v"], &[("USDSTEREO_BRIDGE_PROCESSES", processes)]);
        r.ok();
        (read_stats(&r.stderr), std::fs::read(&out).unwrap())
    };
    let ((one, one_layer), (two, two_layer)) = (read("1"), read("2"));
    assert!(one.get("shared_placements").is_none() && two.get("shared_placements").is_none(), "few repeats shared: {one} {two}");
    assert!(two["parts"].as_u64().is_some_and(|n| n >= 7), "few repeats, 2 processes: not read in parts: {two}");
    assert!(one_layer == two_layer, "few repeats: the layers of one and two processes differ");
}

/// A chunk's reader asks pxr whether an attribute varies only on the prims
/// whose composition takes in a layer's time samples
/// (python_bridge/time_samples.py). On a shot whose samples reach its
/// prims through a sublayer (offset), references (one relocated), a
/// payload, a variant, inherits, specializes, an internal reference, a
/// value clip and a spline (tests/support/check_time_samples.py), every
/// attribute pxr says may vary is one the reader still asks about, and
/// the chunked read sends what one pass that asks about every prim sends:
/// the same meshes, moving the same way, and the same placements.
#[test]
fn time_samples_reach_a_chunk_through_every_arc() {
    let dir = tempdir();
    let v = py_json("tests/support/check_time_samples.py", [dir.path()]);
    assert_eq!(v["violations"], serde_json::json!([]), "{v}");
    for (case, covered) in v["covered"].as_object().unwrap() {
        assert_eq!(covered, true, "{case}: its attribute does not vary, so the case checks nothing: {v}");
    }
    // Not a vacuous answer: nine attributes in ten are never asked about.
    let (attributes, answered) = (v["attributes"].as_u64().unwrap(), v["answered"].as_u64().unwrap());
    assert!(answered * 10 > attributes * 9, "{v}");
    assert!(v["sampled"].as_u64().unwrap() >= 12, "{v}");
    for (what, ok) in v["budget"].as_object().unwrap() {
        assert_eq!(ok, true, "the answer's budget: {what}: {v}");
    }
    // A stage this small spares less than the answer costs: the read is
    // told to seek it anyway.
    let paths = py_json_env("tests/support/check_read_paths.py", [v["shot"].as_str().unwrap()], &[("USDSTEREO_TIME_SAMPLE_SITES", "1")]);
    assert_eq!(paths["equal"], true, "the chunked read and one pass sent different things: {paths}");
    assert!(paths["meshes"].as_u64().unwrap() > 300 && paths["animated_placements"].as_u64().unwrap() >= 3, "{paths}");
}

/// The workers of a read in parts compose, and a fork of a process that
/// has composed can hang in its own first composition, on a lock of TBB's
/// copied mid-use (docs/PLATFORM.md, "A forked child must not compose").
/// So they are forked by the bridge's zygote, forked before anything of
/// pxr ran. Thirty reads of a set of payloads, each by three processes
/// while the reading process also composes the set in a thread of its
/// own (tests/support/check_zygote.py): none hangs or fails, every part
/// holds what it should, and every worker's parent is the zygote. (Forked
/// from the reading process instead, 7 of 100 such reads hung or failed.)
#[test]
fn workers_that_compose_are_forked_by_the_zygote_and_do_not_hang() {
    let dir = tempdir();
    let v = py_json("tests/support/make_layout_set.py", [s(dir.path()), "--placements".into(), "200".into()]);
    let set = v["set"].as_str().unwrap().to_string();
    let r = py_json("tests/support/check_zygote.py", [set, "--reads".into(), "30".into()]);
    assert_eq!(r["hung"], 0, "{r}");
    assert_eq!(r["failures"], 0, "{r}");
    assert_eq!(r["wrong"], 0, "{r}");
    assert!(r["zygote"].is_u64() && r["zygote"] != r["this"], "{r}");
    assert_eq!(r["parents"], serde_json::json!([r["zygote"]]), "a worker was not the zygote's: {r}");
}
