//! Every prim a renderer draws, as it draws it (issue 13): skinned
//! characters (UsdSkel), meshes whose topology changes per frame, animated
//! implicit shapes, BasisCurves as round tubes, Points as spheres, NURBS by
//! their control hulls and subdivision meshes by their cage. The stages are
//! built with pxr (`tests/support/make_drawn_shot.py`) and every answer is
//! compared with the independent reference (`tests/support/reference.py`,
//! which bakes skinning with `UsdSkel.BakeSkinning` and solves balls
//! exactly).

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::util::*;

/// The accuracy the issue asks of tubes and spheres: d_min within 0.5 % of
/// the exact one.
const ROUND_ACCURACY: f64 = 5e-3;
/// Meshes read exactly (skinned, per-frame topology): the points travel as
/// f32, so depths agree to about 1e-7.
const EXACT: f64 = 1e-5;
/// Implicit shapes: both sides tessellate (the tool 96 segments, the
/// reference 128), within 0.05 % of the radius.
const TESSELLATED: f64 = 1e-3;

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// A shot of the given parts (see make_drawn_shot.py) with `frames` frames.
fn shot(dir: &Path, parts: &str, frames: u32) -> PathBuf {
    let out = dir.join(format!("{}.usda", if parts.is_empty() { "empty" } else { parts }.replace(',', "_")));
    let r = py("tests/support/make_drawn_shot.py", [s(&out), "--parts".into(), parts.into(), "--frames".into(), frames.to_string()]);
    assert_eq!(r.code, 0, "make_drawn_shot {parts}: {}", r.stderr);
    out
}

/// `annotate --report` on a stage: the report's frames.
fn detection(stage: &Path) -> Vec<Value> {
    let dir = tempdir();
    let report = dir.path().join("report.json");
    usdstereo(["annotate", &s(stage), "-o", &s(&dir.path().join("out.stereo.usda")), "--report", &s(&report), "-q"]).ok();
    read_json(&report)["frames"].as_array().unwrap().clone()
}

fn frames_of(v: &Value) -> Vec<Value> {
    v["frames"].as_array().unwrap().clone()
}

/// The tool agrees with the reference on every frame and side within `tol`
/// (relative), with the same violating prims; returns the violating d_mins.
fn agrees(stage: &Path, tol: f64) -> Vec<f64> {
    let ours = detection(stage);
    let theirs = frames_of(&reference(stage, &[]));
    assert_eq!(ours.len(), theirs.len());
    let mut depths = Vec::new();
    for (o, r) in ours.iter().zip(&theirs) {
        for side in ["left", "right"] {
            let (a, b) = (o[side]["d_min"].as_f64(), r[side]["d_min"].as_f64());
            assert_eq!(a.is_some(), b.is_some(), "{} frame {} {side}: tool {a:?}, reference {b:?}", stage.display(), r["frame"]);
            if let (Some(a), Some(b)) = (a, b) {
                assert!((a - b).abs() / b < tol, "{} frame {} {side}: d_min {a} vs reference {b}", stage.display(), r["frame"]);
                depths.push(a);
            }
            assert_eq!(o[side]["prims"], r[side]["prims"], "{} frame {} {side}: violating prims", stage.display(), r["frame"]);
        }
    }
    depths
}

fn prims_seen(frames: &[Value]) -> Vec<String> {
    let mut all: Vec<String> = frames
        .iter()
        .flat_map(|f| ["left", "right"].map(|s| f[s]["prims"].as_array().unwrap().clone()))
        .flatten()
        .map(|p| p.as_str().unwrap().to_string())
        .collect();
    all.sort();
    all.dedup();
    all
}

fn varies(depths: &[f64]) -> bool {
    depths.iter().any(|d| (d - depths[0]).abs() > 1e-6 * depths[0])
}

/// A skinned character drawn by instances only (one instance that is the
/// SkelRoot, one nested two instances deep) is skinned instance by
/// instance through instance proxies, as the reference draws the same
/// stage de-instanced. (UsdSkel binds nothing inside a prototype: read as
/// a prototype, the crowd stood in its bind pose.)
#[test]
fn instanced_skinned_characters_are_skinned_per_instance() {
    let prims = skinned_copies_agree("crowd");
    assert!(prims.iter().any(|p| p.starts_with("/World/CrowdA/")) && prims.iter().any(|p| p.starts_with("/World/CrowdB/Char/Root/")), "{prims:?}");
}

/// The skel character drawn twice by the `part`'s copies (instances, a
/// point instancer's prototypes): the reference's depths on every frame
/// and side, moving, with both copies' four prims skinned; the prims seen
/// violating.
fn skinned_copies_agree(part: &str) -> Vec<String> {
    let dir = tempdir();
    let stage = shot(dir.path(), part, 6);
    let depths = agrees(&stage, EXACT);
    assert!(varies(&depths), "the {part}'s nearest point should move: {depths:?}");
    let run = usdstereo(["annotate", &s(&stage), "-o", &s(&dir.path().join("copies.stereo.usda")), "-v"]);
    assert!(run.ok().stderr.contains("\"skinned\":8"), "both copies' four prims are skinned: {}", run.stderr);
    prims_seen(&detection(&stage))
}

/// A point instancer's prototypes are stage prims, which UsdSkel skins: a
/// character used as one (plain, and as an instance) is drawn deformed at
/// every instance, as `BakeSkinning` leaves it, not in its bind pose.
#[test]
fn a_point_instancers_skinned_prototypes_are_drawn_deformed() {
    let prims = skinned_copies_agree("herd");
    assert!(prims.iter().any(|p| p.starts_with("/World/Herd[")), "{prims:?}");
}

/// A set of small props drawn once (6,400 boxes, 76,800 triangles) is
/// detected as it arrives, a batch of 65,536 triangles and the rest with the
/// scene: the reference's violations on every frame, and the layer byte for
/// byte the one written with every mesh kept (`USDSTEREO_DETECT_ON_ARRIVAL=0`).
#[test]
fn small_props_are_detected_in_batches_as_they_arrive() {
    let dir = tempdir();
    let stage = shot(dir.path(), "props", 3);
    let depths = agrees(&stage, EXACT);
    assert_eq!(depths.len(), 3, "the props at the left edge violate on every frame: {depths:?}");
    let layer = |name: &str, vars: &[(&str, &str)]| {
        let out = dir.path().join(name);
        let run = usdstereo_env(["annotate", &s(&stage), "-o", &s(&out), "-v"], vars);
        (std::fs::read(&out).unwrap_or_else(|e| panic!("{name}: {e}: {}", run.stderr)), run.stderr)
    };
    let (batched, said) = layer("batched.usda", &[]);
    // Every prop arrives in one message, then is detected; all but the 240
    // violating ones leave the scene (the count read stays the stage's).
    assert!(said.contains("6400 small meshes drawn once (76800 triangles) were detected as they arrived, in 1 batches (their geometry not kept; 6160 of them left the scene)"), "{said}");
    let (kept, said_kept) = layer("kept.usda", &[("USDSTEREO_DETECT_ON_ARRIVAL", "0")]);
    assert!(!said_kept.contains("detected as they arrived"), "{said_kept}");
    assert!(batched == kept, "detecting the props as they arrive changed the layer");
    let counts = |said: &str| said.lines().find(|l| l.starts_with("usdstereo: read ") && l.contains(" placements (")).map(|l| l.split(':').nth(1).unwrap().to_string());
    assert!(counts(&said).is_some() && counts(&said) == counts(&said_kept), "the meshes and placements read are counted whatever left the scene:\n{said}\n{said_kept}");
    let prims = prims_seen(&detection(&stage));
    assert!(prims.contains(&"/World/Props/B0004".to_string()) && prims.contains(&"/World/Props/B6324".to_string()), "the first and last rows' violating props keep their labels: {prims:?}");
}

#[test]
fn skinned_points_are_those_of_bake_skinning() {
    let dir = tempdir();
    let stage = shot(dir.path(), "skel", 6);
    let v = py_json("tests/support/check_skinning.py", [&stage]);
    assert_eq!(v["prims"], serde_json::json!(["/World/Char/Root/Arm", "/World/Char/Root/Body", "/World/Char/Root/Hat", "/World/Char/Root/Leg"]));
    assert_eq!(v["kinds"]["/World/Char/Root/Hat"], "rigid", "a rigid binding travels as a transform");
    assert_eq!(v["kinds"]["/World/Char/Root/Body"], "points");
    assert!(v["moved"].as_f64().unwrap() > 0.5, "the animation should deform the character: {v}");
    assert!(v["max_error"].as_f64().unwrap() < 1e-5, "the bridge's skinning differs from UsdSkel.BakeSkinning: {v}");
    // The body is read as the bridge streams it: blocks of two frames, the
    // second and third skinned by forked workers on a machine of 2+ cores.
    assert!(v["in_blocks"].as_array().is_some_and(|a| a.iter().any(|p| p == "/World/Char/Root/Body")), "{v}");
}

#[test]
fn a_skinned_character_is_detected_as_deformed_on_every_frame() {
    let dir = tempdir();
    let stage = shot(dir.path(), "skel", 6);
    let depths = agrees(&stage, EXACT);
    assert!(depths.len() >= 6 && varies(&depths), "the masks must follow the deformation: {depths:?}");
    let seen = prims_seen(&detection(&stage));
    for p in ["/World/Char/Root/Arm", "/World/Char/Root/Body", "/World/Char/Root/Hat"] {
        assert!(seen.contains(&p.to_string()), "{p} (linear, dual-quaternion, rigid) never violates: {seen:?}");
    }
}

#[test]
fn a_mesh_whose_topology_changes_every_frame_is_read_per_frame() {
    let dir = tempdir();
    let stage = shot(dir.path(), "fx", 6);
    let depths = agrees(&stage, EXACT);
    assert!(depths.len() >= 6 && varies(&depths), "{depths:?}");
}

/// An FX cache written as value clips (a layer a frame): the clips bring
/// points, topology and visibility that no layer of the shot holds, on the
/// mesh's own clip set and on one authored on a group above it.
#[test]
fn an_fx_cache_in_value_clips_is_read_from_its_clips() {
    let dir = tempdir();
    let stage = shot(dir.path(), "clips", 6);
    let depths = agrees(&stage, EXACT);
    assert!(depths.len() >= 6 && varies(&depths), "{depths:?}");
    let frames = detection(&stage);
    let debris = |f: &Value| f["left"]["prims"].as_array().unwrap().iter().any(|p| p == "/World/ClipGroup/Debris");
    assert!(debris(&frames[0]) && !debris(&frames[1]), "the debris is hidden by its clip on the second frame only: {frames:?}");
}

#[test]
fn an_animated_sphere_radius_is_read_per_frame() {
    let dir = tempdir();
    let stage = shot(dir.path(), "shapes", 4);
    let depths = agrees(&stage, TESSELLATED);
    assert!(depths.len() == 4 && varies(&depths), "{depths:?}");
}

/// Tubes and spheres: the tool's d_min is never deeper than the exact one
/// (the reference's `outer` model, which holds the exact tube, bounds it
/// from below) and within 0.5 % of it (the `inner` model bounds it from
/// above).
/// Thin curves and small points (a lawn's blades 6 mm wide, grains of
/// sand of 3 mm) are made of coarser polytopes, which reach at most
/// `TUBE_OUTSIDE_M` (1 mm) outside the exact tube or ball
/// (`python_bridge/drawn.py`): the tool's d_min is never deeper than the
/// exact one and at most √(2δr + δ²) nearer (under 3 mm here), every prim
/// that violates is named, and the lawn takes an eighteenth of the
/// triangles the finest polytopes give it (182,400 with the caps that
/// consecutive pieces share; 220,800 with a cap on every piece).
#[test]
fn thin_curves_and_small_points_are_coarser_polytopes_within_a_millimetre() {
    let dir = tempdir();
    let stage = shot(dir.path(), "grass", 3);
    let report = dir.path().join("report.json");
    let placed = |stage: &Path, report: &Path| -> u64 {
        let run = usdstereo(["annotate", &s(stage), "-o", &s(&dir.path().join("out.stereo.usda")), "--report", &s(report), "-v"]);
        run.ok();
        // The blades move; their pieces' shared caps must not change the
        // mesh's topology from frame to frame (the read would count it).
        assert!(!run.stderr.contains("topology_changes"), "the moving lawn changed topology: {}", run.stderr);
        let count = run.stderr.split(" triangles placed)").next().and_then(|head| head.rsplit('(').next()).and_then(|n| n.parse().ok());
        count.unwrap_or_else(|| panic!("no triangle count: {}", run.stderr))
    };
    let coarse = placed(&stage, &report);
    assert!(coarse <= 20_000, "{coarse} triangles: the thin tubes were not made coarser");
    // A stage whose metersPerUnit gives no scale gets the finest polytopes
    // (its root layer says 0 over the same shot).
    let unscaled = dir.path().join("unscaled.usda");
    std::fs::write(&unscaled, format!("#usda 1.0\n(\n    subLayers = [@{}@]\n    metersPerUnit = 0\n    startTimeCode = 1\n    endTimeCode = 3\n)\n", s(&stage))).unwrap();
    assert_eq!(placed(&unscaled, &dir.path().join("unscaled.json")), 182_400, "metersPerUnit 0: the finest polytopes");
    let ours = frames_of(&read_json(&report));
    let inner = frames_of(&reference(&stage, &["--round", "inner"]));
    let outer = frames_of(&reference(&stage, &["--round", "outer"]));
    let mut checked = 0;
    for ((o, i), x) in ours.iter().zip(&inner).zip(&outer) {
        for side in ["left", "right"] {
            let (t, lo) = (o[side]["d_min"].as_f64(), x[side]["d_min"].as_f64());
            let Some(lo) = lo else {
                assert!(t.is_none(), "frame {} {side}: the tool violates where no tube does", i["frame"]);
                continue;
            };
            let t = t.unwrap_or_else(|| panic!("frame {} {side}: a tube violates and the tool misses it", i["frame"]));
            assert!(t <= lo, "frame {} {side}: d_min {t} is deeper than the drawn tube's nearest point {lo}", i["frame"]);
            assert!(lo - t < 0.003, "frame {} {side}: d_min {t} more than 3 mm in front of the exact {lo}", i["frame"]);
            let named: Vec<&Value> = o[side]["prims"].as_array().unwrap().iter().collect();
            for p in i[side]["prims"].as_array().unwrap() {
                assert!(named.contains(&p), "frame {} {side}: {p} violates and is not named", i["frame"]);
            }
            checked += 1;
        }
    }
    assert!(checked >= 3, "too little was tested: {ours:?}");
    assert_eq!(prims_seen(&ours), ["/World/Lawn/Blades", "/World/Lawn/Sand"]);
}

/// Where two pieces of a curve meet, only the thicker keeps its cap
/// (`curve_caps` in `python_bridge/drawn.py`): points on and in the
/// reference's balls along random curves of every type, basis, wrap and
/// width interpolation all lie in the polytopes, at every rung, and the
/// shared caps save triangles.
#[test]
fn curve_pieces_that_share_a_cap_still_hold_the_whole_tube() {
    let v = py_json("tests/support/check_tube_cover.py", ["--points", "10000"]);
    assert!(v["cases"].as_u64().unwrap() >= 100 && v["points"].as_u64().unwrap() >= 1_000_000, "too little was tested: {v}");
    assert_eq!(v["outside"], 0, "points of the tube outside every polytope: {v}");
    let (shared, every) = (v["triangles_shared_caps"].as_f64().unwrap(), v["triangles_every_cap"].as_f64().unwrap());
    assert!(shared < 0.8 * every, "the shared caps should save a fifth of the triangles or more: {v}");
}

#[test]
fn curves_and_points_count_as_round_tubes_and_spheres() {
    let dir = tempdir();
    let stage = shot(dir.path(), "curves,points", 4);
    let ours = detection(&stage);
    let inner = frames_of(&reference(&stage, &["--round", "inner"]));
    let outer = frames_of(&reference(&stage, &["--round", "outer"]));
    let mut checked = 0;
    for ((o, i), x) in ours.iter().zip(&inner).zip(&outer) {
        for side in ["left", "right"] {
            let (t, hi, lo) = (o[side]["d_min"].as_f64(), i[side]["d_min"].as_f64(), x[side]["d_min"].as_f64());
            let Some(lo) = lo else {
                assert!(t.is_none(), "frame {} {side}: the tool violates where no tube does", i["frame"]);
                continue;
            };
            let t = t.unwrap_or_else(|| panic!("frame {} {side}: a tube violates and the tool misses it", i["frame"]));
            let hi = hi.unwrap();
            assert!(t <= lo, "frame {} {side}: d_min {t} is deeper than the drawn tube's nearest point {lo}", i["frame"]);
            assert!((hi - t) / hi < ROUND_ACCURACY, "frame {} {side}: d_min {t} vs exact within [{lo}, {hi}]", i["frame"]);
            // Every prim whose drawn tube violates is named; the model, a
            // little wider than the tube, may also name one that grazes RF−.
            let named: Vec<&Value> = o[side]["prims"].as_array().unwrap().iter().collect();
            for p in i[side]["prims"].as_array().unwrap() {
                assert!(named.contains(&p), "frame {} {side}: {p} violates and is not named", i["frame"]);
            }
            checked += 1;
        }
    }
    let seen = prims_seen(&ours);
    assert!(checked >= 4 && seen.len() >= 8, "too little was tested: {seen:?}");
    assert!(seen.contains(&"/World/Spray/Drops".to_string()), "{seen:?}");
}

/// The cage of a convex Catmull-Clark mesh stands in front of its surface:
/// its d_min is never deeper than that of a finely refined mesh.
#[test]
fn a_subdivision_cage_is_on_the_safe_side_of_its_refined_surface() {
    let dir = tempdir();
    let stage = shot(dir.path(), "subdiv", 2);
    let fine = dir.path().join("fine.usda");
    let r = py("tests/support/refine_subdiv.py", [s(&stage), s(&fine), "--levels".into(), "5".into()]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let ours = detection(&stage);
    let refined = frames_of(&reference(&fine, &[]));
    for (o, f) in ours.iter().zip(&refined) {
        let (cage, limit) = (o["left"]["d_min"].as_f64().unwrap(), f["left"]["d_min"].as_f64().unwrap());
        assert!(cage <= limit, "cage {cage} behind the refined surface {limit}");
        assert!((limit - cage) / limit < 0.05, "cage {cage} far in front of {limit}");
    }
}

/// NURBS count by their control hulls: never deeper than the evaluated
/// surface and curve.
#[test]
fn nurbs_count_by_their_control_hulls() {
    let dir = tempdir();
    let stage = shot(dir.path(), "nurbs", 2);
    let evaluated = dir.path().join("evaluated.usda");
    let r = py("tests/support/evaluate_nurbs.py", [s(&stage), s(&evaluated)]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let ours = detection(&stage);
    let exact = frames_of(&reference(&evaluated, &["--round", "outer"]));
    for (o, e) in ours.iter().zip(&exact) {
        let (hull, surface) = (o["left"]["d_min"].as_f64().unwrap(), e["left"]["d_min"].as_f64().unwrap());
        assert!(hull <= surface, "hull {hull} behind the evaluated NURBS {surface}");
        assert_eq!(o["left"]["prims"], e["left"]["prims"]);
    }
}

/// The manifold3d referee, the farm and the review renders see the same
/// geometry.
#[test]
fn check_farm_and_preview_cover_the_new_geometry() {
    let dir = tempdir();
    let stage = shot(dir.path(), "skel,fx,curves,points,shapes,nurbs,subdiv", 6);
    let report = dir.path().join("check.json");
    let r = usdstereo(["check", &s(&stage), "--report", &s(&report)]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let v = read_json(&report);
    assert_eq!(v["disagreements"], 0);
    assert!(v["refereed"].as_u64().unwrap() >= 6, "{v}");

    // Two partials and finalize: the single run's bytes.
    let single = dir.path().join("single.stereo.usda");
    usdstereo(["annotate", &s(&stage), "-o", &s(&single), "-q"]).ok();
    let parts = dir.path().join("parts");
    std::fs::create_dir(&parts).unwrap();
    for (a, b) in [("1", "2"), ("3", "6")] {
        usdstereo(["annotate", &s(&stage), "--frames", &format!("{a}:{b}"), "--partial", &s(&parts.join(format!("{a}.usdstereo"))), "-q"]).ok();
    }
    let merged = dir.path().join("merged.stereo.usda");
    usdstereo(["finalize", &s(&stage), &s(&parts), "-o", &s(&merged), "-q"]).ok();
    assert!(std::fs::read(&single).unwrap() == std::fs::read(&merged).unwrap(), "finalize differs from a single run");

    // preview draws the curves and points: the picture differs from the
    // same camera over an empty stage.
    let empty = shot(dir.path(), "", 6);
    let (with, without) = (dir.path().join("with"), dir.path().join("without"));
    for (st, out) in [(&stage, &with), (&empty, &without)] {
        usdstereo(["preview", &s(st), "--frame", "1", "-o", &s(out), "--width", "320"]).ok();
    }
    let (a, b) = (std::fs::read(with.join("left.png")).unwrap(), std::fs::read(without.join("left.png")).unwrap());
    assert!(a != b, "preview drew nothing of the new geometry");
}

/// Annotate detects a big mesh drawn once (a skinned character, block of
/// frames by block of frames, and each frame of an FX cache) as it arrives
/// and drops it (`shot::Read::Detection`):
/// the answer is still the reference's on every frame, and the output the
/// same as the farm's (whose pass 1 streams the same way). Their frames
/// come through the bridge's shared slots, and the layer is the same bytes
/// with every blob through the pipe (`USDSTEREO_SHARED_BLOBS=0`).
#[test]
fn streamed_detection_agrees_with_the_reference() {
    let dir = tempdir();
    let r = py("bench/drawn.py", ["--build-only", "--frames", "3", "--points", "20000", "--triangles", "70000", "--out", &s(dir.path())]);
    assert_eq!(r.code, 0, "bench/drawn.py --build-only: {}", r.stderr);
    for part in ["char", "fx"] {
        let stage = dir.path().join(format!("drawn_{part}_3_20000_70000.usdc"));
        let run = usdstereo(["annotate", &s(&stage), "-o", &s(&dir.path().join(format!("{part}.stereo.usda"))), "-v"]);
        run.ok();
        assert!(run.stderr.contains("detected as they arrived"), "{part}: nothing was streamed: {}", run.stderr);
        // The character's placement comes before its frames, which are
        // detected as they come (frames 0-1, then 2) and never kept.
        let in_blocks = run.stderr.contains("1 moving ones a block of frames at a time, in 2 blocks");
        assert_eq!(in_blocks, part == "char", "{part}: {}", run.stderr);
        let depths = agrees(&stage, EXACT);
        assert!(!depths.is_empty(), "{part}: the shot should violate the left edge");
        // Its large blobs came through the bridge's shared slots (Linux),
        // and the layer is the one the pipe alone gives.
        assert!(run.stderr.contains("\"shared_blobs\":"), "{part}: no blob came through shared memory: {}", run.stderr);
        let piped = dir.path().join(format!("{part}.piped.stereo.usda"));
        let run = usdstereo_env(["annotate", &s(&stage), "-o", &s(&piped), "-v"], &[("USDSTEREO_SHARED_BLOBS", "0")]);
        assert!(!run.ok().stderr.contains("\"shared_blobs\":"), "{part}: USDSTEREO_SHARED_BLOBS=0 still shared: {}", run.stderr);
        let shared = std::fs::read_to_string(dir.path().join(format!("{part}.stereo.usda"))).unwrap();
        assert!(shared == std::fs::read_to_string(&piped).unwrap(), "{part}: shared memory changed the layer");
    }
}

/// The bridge's forked workers hand back every item as computed, in order,
/// through their shared slots (copied, or borrowed as views), and an array
/// too big for a slot travels pickled. Items go to whichever process is
/// free (`workers::_Claims`): the first error in item order is raised at
/// its item whoever met it, and a worker that dies is reported as one.
#[test]
fn workers_hand_back_every_item_as_computed() {
    let v = py_json("tests/support/check_workers.py", Vec::<String>::new());
    assert_eq!(v["items"], 9, "{v}");
    assert_eq!(v["equal"], true, "copied items differ from the serial ones: {v}");
    assert_eq!(v["borrowed_equal"], true, "borrowed items differ from the serial ones: {v}");
    assert_eq!(v["copied_views"], 0, "a copied item is still a view of a slot: {v}");
    assert_eq!(v["too_big_borrowed"], false, "an array bigger than a slot cannot be in one: {v}");
    for run in v["first_error"].as_array().unwrap() {
        assert_eq!(run, &serde_json::json!([[0, 1, 2, 3], "item 4 failed"]), "not the first error in order: {v}");
    }
    if v["processes"].as_u64().unwrap() >= 2 {
        // Each item takes 20 ms: a worker claims some of them whatever
        // the machine's load; those that fit a slot come borrowed as views.
        assert!(v["by_workers"].as_u64().unwrap() >= 1, "no worker computed an item: {v}");
        let borrowed_by_workers = v["borrowed_by_workers"].as_u64().unwrap();
        assert!(borrowed_by_workers >= 1, "no worker computed a borrowed item: {v}");
        // Item 3 does not fit a slot and 6 has no arrays: at most those two
        // of the workers' items are not views.
        assert!(v["borrowed_views"].as_u64().unwrap() + 2 >= borrowed_by_workers, "the workers' items that fit a slot come as views: {v}");
        assert!(v["worker_death"].as_str().unwrap().starts_with("WorkerFailed"), "a worker's death went unreported: {v}");
    }
}
