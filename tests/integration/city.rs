//! `usdstereo city` against an exact, independent check of its contract
//! (`tests/support/check_city.py`, written from the spec, not from `src/city`):
//! for every frame, every point of the city that F_L ∪ F_R sees lies in
//! Z_sff = [z_min, sff·z_MPP] (exact triangle-by-frustum clipping), the limit
//! is reached, meshes are closed with extents, kinds and customLayerData are
//! right; plus z_min modes, determinism, the ground plane of either up axis,
//! the paper's scale, bad parameters and the top view.
//!
//! Tests that can find several problems collect them all and fail once, so a
//! failure lists every shot, sff and frame that is wrong.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde_json::Value;

use crate::util::*;

/// deepest seen depth / limit must reach this on every frame where it can.
const FILL: f64 = 0.97;
/// The fill where the ground is out of view near the limit (the toe-in and
/// pair shots at sff 0.5 and 0.8): only buildings reach toward the limit
/// there, and they are kept, shortened or narrowed (footprints bisected to
/// 1/256 of a lot), never cut, so the deepest seen point is the far face of
/// the last footprint that fits: measured 0.961 at worst on the toe-in rig
/// (sff 0.5). Where the limit falls in a street whose ground is out of view,
/// the deepest seen point is the last building row before the street: 0.929
/// on the pair shot's frame 24 alone at sff 0.5.
const SHALLOW_FILL: f64 = 0.90;

/// The paper's city, the whole environment: these shallow shots (a few
/// metres deep) lie within the default 2 m clearance of the eyes and the
/// set's keep-out, which tests/integration/city_keepout.rs covers.
const PAPER: &[&str] = &["--no-keep-out", "--clearance", "0"];

/// One run of `usdstereo city` and of the checker on its output.
struct City {
    _dir: Option<tempfile::TempDir>,
    layer: PathBuf,
    run: Run,
    /// The checker's exit code (0: everything holds, 1: a check failed).
    check_code: i32,
    check_line: String,
    check: Value,
}

/// `shared` are the parameters both the tool and the checker take (--frames,
/// --zmin, --camera, --max-depth); `tool_only` go to the tool alone.
fn city_in(dir: &Path, stage: &Path, sff: &str, shared: &[&str], tool_only: &[&str]) -> (PathBuf, Run) {
    let layer = dir.join("city.usda");
    let mut args: Vec<String> = vec!["city".into(), stage.to_string_lossy().into(), "--sff".into(), sff.into(), "-o".into(), layer.to_string_lossy().into()];
    args.extend(shared.iter().chain(tool_only).map(|s| s.to_string()));
    let run = usdstereo(&args);
    (layer, run)
}

fn check(stage: &Path, layer: &Path, sff: &str, shared: &[&str], check_only: &[&str]) -> (i32, String, Value) {
    let json = layer.with_extension("check.json");
    let mut args: Vec<String> = vec![stage.to_string_lossy().into(), layer.to_string_lossy().into(), "--sff".into(), sff.into(), "--json".into(), json.to_string_lossy().into()];
    args.extend(shared.iter().chain(check_only).map(|s| s.to_string()));
    let r = py("tests/support/check_city.py", &args);
    assert!(r.code == 0 || r.code == 1, "check_city.py could not check {}: {}{}", layer.display(), r.stdout, r.stderr);
    (r.code, r.stdout.trim().to_string(), read_json(&json))
}

/// Generates and checks; `Err` with the tool's stderr when the tool refuses.
fn city(stage: &Path, sff: &str, shared: &[&str], tool_only: &[&str]) -> Result<City, String> {
    let dir = tempdir();
    let (layer, run) = city_in(dir.path(), stage, sff, shared, tool_only);
    if run.code != 0 {
        return Err(format!("usdstereo city {} --sff {sff} {shared:?} {tool_only:?} failed (exit {}): {}", stage.display(), run.code, run.stderr.trim()));
    }
    let (check_code, check_line, check) = check(stage, &layer, sff, shared, &[]);
    Ok(City { _dir: Some(dir), layer, run, check_code, check_line, check })
}

/// The street shot at sff 0.95 on 1001:1012, shared by several tests (kept
/// under the target folder's test scratch space).
fn street_095() -> &'static City {
    static CITY: OnceLock<City> = OnceLock::new();
    CITY.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("city-street-095");
        std::fs::create_dir_all(&dir).unwrap();
        let stage = sample("street_offaxis.usda");
        let shared = ["--frames", "1001:1012"];
        let (layer, run) = city_in(&dir, &stage, "0.95", &shared, &[]);
        run.ok();
        let (check_code, check_line, check) = check(&stage, &layer, "0.95", &shared, &[]);
        City { _dir: None, layer, run, check_code, check_line, check }
    })
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Every frame's violations, as readable lines (frame, prim, numbers).
fn rule_failures(label: &str, c: &Value) -> Vec<String> {
    let mut out = vec![];
    for fr in c["frames"].as_array().unwrap() {
        for v in fr["violations"].as_array().unwrap() {
            out.push(format!(
                "{label}: frame {}: {} ({} triangles) seen at depths {:.6}..{:.6}, outside Z_sff [{:.6}, {:.6}] (deepest/limit {:.5})",
                fr["frame"], v["prim"].as_str().unwrap(), v["triangles"], f(&v["nearest"]), f(&v["deepest"]), f(&fr["z_min"]), f(&fr["limit"]), f(&v["deepest"]) / f(&fr["limit"])
            ));
        }
    }
    out
}

/// Frames whose deepest seen point is short of FILL · limit.
fn fill_failures(label: &str, c: &Value) -> Vec<String> {
    fill_failures_at(label, c, FILL)
}

fn fill_failures_at(label: &str, c: &Value, fill: f64) -> Vec<String> {
    c["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|fr| !(f(&fr["fill"]) >= fill))
        .map(|fr| format!("{label}: frame {}: deepest seen {:?} of limit {:.6} (deepest/limit {:?} < {fill})", fr["frame"], fr["deepest"].as_f64(), f(&fr["limit"]), fr["fill"].as_f64()))
        .collect()
}

fn fills(c: &Value) -> String {
    let v: Vec<f64> = c["frames"].as_array().unwrap().iter().filter_map(|fr| fr["fill"].as_f64()).collect();
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    format!("deepest/limit {lo:.5}..{hi:.5} on {} of {} frames", v.len(), c["frames"].as_array().unwrap().len())
}

#[track_caller]
fn no_failures(what: &str, failures: Vec<String>) {
    if !failures.is_empty() {
        let n = failures.len();
        let shown: Vec<String> = failures.into_iter().take(40).collect();
        panic!("{what}: {n} failures:\n  {}", shown.join("\n  "));
    }
}

// ---------------------------------------------------------------------------
// The sff rule and the limit reached
// ---------------------------------------------------------------------------

/// The street shot (Y-up, cm, off-axis, a dolly with a 3° pan): the rule on
/// every frame, the limit reached on every frame, for two frame subsets.
fn street_sff(sff: &str) {
    let stage = sample("street_offaxis.usda");
    let mut failures = vec![];
    for frames in ["1001:1012", "1037:1048"] {
        let label = format!("street_offaxis sff {sff} frames {frames}");
        let owned;
        let c: &City = if sff == "0.95" && frames == "1001:1012" {
            street_095()
        } else {
            match city(&stage, sff, &["--frames", frames], &[]) {
                Err(e) => {
                    failures.push(e);
                    continue;
                }
                Ok(c) => {
                    owned = c;
                    &owned
                }
            }
        };
        eprintln!("{label}: {} ({})", fills(&c.check), c.check_line);
        failures.extend(rule_failures(&label, &c.check));
        failures.extend(fill_failures(&label, &c.check));
    }
    no_failures(&format!("street_offaxis sff {sff}"), failures);
}

#[test]
fn street_sff_050_rule_holds_and_limit_is_reached() {
    street_sff("0.5");
}

#[test]
fn street_sff_080_rule_holds_and_limit_is_reached() {
    street_sff("0.8");
}

#[test]
fn street_sff_095_rule_holds_and_limit_is_reached() {
    street_sff("0.95");
}

/// The stereoRole pair (Z-up, metres). Over the whole range the rule must
/// hold on every frame. The rig dollies 11.5 m forward against a limit of
/// about 8 m, so a point that a late frame sees near its limit is seen by
/// frame 1 beyond frame 1's limit: the limit can be reached on every frame
/// only for a single frame's city. So: the rule over 1:24 with the limit
/// reached on frame 1 (the binding frame), and the limit reached on
/// single-frame runs at the start and the end.
#[test]
fn pair_zup_rule_holds_and_limit_is_reached() {
    let stage = sample("pair_zup.usda");
    let mut failures = vec![];
    for sff in ["0.5", "0.8", "0.95"] {
        let label = format!("pair_zup sff {sff} frames 1:24");
        match city(&stage, sff, &["--frames", "1:24"], PAPER) {
            Err(e) => failures.push(e),
            Ok(c) => {
                eprintln!("{label}: {} ({})", fills(&c.check), c.check_line);
                failures.extend(rule_failures(&label, &c.check));
                let first = &c.check["frames"][0];
                let fill = if sff == "0.95" { FILL } else { SHALLOW_FILL };
                if !(f(&first["fill"]) >= fill) {
                    failures.push(format!("{label}: frame 1: deepest/limit {:?} < {fill}", first["fill"].as_f64()));
                }
            }
        }
        for frame in ["1:1", "24:24"] {
            let label = format!("pair_zup sff {sff} frames {frame}");
            match city(&stage, sff, &["--frames", frame], PAPER) {
                Err(e) => failures.push(e),
                Ok(c) => {
                    failures.extend(rule_failures(&label, &c.check));
                    let fill = if sff == "0.95" { FILL } else { SHALLOW_FILL };
                    failures.extend(fill_failures_at(&label, &c.check, fill));
                }
            }
        }
    }
    no_failures("pair_zup", failures);
}

/// The toe-in rig (Y-up, metres, a pan inside a ring of columns): the rule
/// and the limit reached on every frame of the range.
#[test]
fn toein_rig_rule_holds_and_limit_is_reached() {
    let stage = sample("toein_rig.usda");
    let mut failures = vec![];
    for sff in ["0.5", "0.8", "0.95"] {
        let label = format!("toein_rig sff {sff}");
        match city(&stage, sff, &[], PAPER) {
            Err(e) => failures.push(e),
            Ok(c) => {
                eprintln!("{label}: {} ({})", fills(&c.check), c.check_line);
                failures.extend(rule_failures(&label, &c.check));
                let fill = if sff == "0.95" { FILL } else { SHALLOW_FILL };
                failures.extend(fill_failures_at(&label, &c.check, fill));
            }
        }
    }
    no_failures("toein_rig", failures);
}

// ---------------------------------------------------------------------------
// Meshes, kinds, customLayerData
// ---------------------------------------------------------------------------

/// Everything the checker verifies beyond the rule: every Mesh closed (each
/// edge used by exactly two faces, in opposite directions), authored extents
/// containing the points, /City assembly, Block_* group, meshes component,
/// customLayerData with camera, frames, sff, z_min and seed.
#[test]
fn meshes_are_closed_with_extents_kinds_and_layer_data() {
    let mut failures = vec![];
    let street = street_095();
    let mut runs: Vec<(String, &City)> = vec![("street_offaxis sff 0.95 1001:1012".into(), street)];
    let pair = city(&sample("pair_zup.usda"), "0.95", &[], &[]).unwrap();
    runs.push(("pair_zup sff 0.95".into(), &pair));
    for (label, c) in runs {
        let k = &c.check;
        let not_closed = k["not_closed"].as_array().unwrap();
        if !not_closed.is_empty() {
            let ex: Vec<String> = not_closed.iter().take(4).map(|m| format!("{} ({})", m["prim"].as_str().unwrap(), m["why"].as_str().unwrap())).collect();
            failures.push(format!("{label}: {} of {} meshes are not closed, e.g. {}", not_closed.len(), k["meshes"], ex.join("; ")));
        }
        for e in k["errors"].as_array().unwrap() {
            let e = e.as_str().unwrap();
            if !e.contains("not closed") {
                failures.push(format!("{label}: {e}"));
            }
        }
        if c.check_code != 0 && failures.is_empty() {
            failures.push(format!("{label}: {}", c.check_line));
        }
    }
    // The recorded parameters, read directly.
    let text = std::fs::read_to_string(&street.layer).unwrap();
    for key in ["string camera = \"/World/StereoCam\"", "double sff = 0.95", "int seed = 1"] {
        if !text.contains(key) {
            failures.push(format!("customLayerData lacks `{key}`"));
        }
    }
    no_failures("city meshes and metadata", failures);
}

// ---------------------------------------------------------------------------
// z_min modes
// ---------------------------------------------------------------------------

/// On the pair (C 4.5 → 3.8 m, near 0.05 m) a near-mode city is seen well in
/// front of the convergence plane, so each mode is observable: nothing seen
/// nearer than the near plane, the convergence distance (per frame), or 2.5 m.
#[test]
fn zmin_near_convergence_and_distance() {
    let stage = sample("pair_zup.usda");
    let mut failures = vec![];
    let mut nearest_near_mode = f64::INFINITY;
    for zmin in ["near", "convergence", "2.5"] {
        let label = format!("pair_zup --zmin {zmin}");
        match city(&stage, "0.95", &["--frames", "1:12", "--zmin", zmin], &[]) {
            Err(e) => failures.push(e),
            Ok(c) => {
                eprintln!("{label}: {} ({})", fills(&c.check), c.check_line);
                failures.extend(rule_failures(&label, &c.check));
                let frames = c.check["frames"].as_array().unwrap();
                for fr in frames {
                    let z = f(&fr["z_min"]);
                    let want = match zmin {
                        "near" => 0.05,
                        "2.5" => 2.5,
                        _ => f64::NAN,
                    };
                    if zmin != "convergence" && (z - want).abs() > 1e-6 {
                        failures.push(format!("{label}: frame {}: checker z_min {z} vs {want}", fr["frame"]));
                    }
                    if zmin == "convergence" && !(z > 3.7 && z < 4.6) {
                        failures.push(format!("{label}: frame {}: convergence {z} outside 3.8..4.5", fr["frame"]));
                    }
                    if let Some(n) = fr["nearest"].as_f64() {
                        if zmin == "near" {
                            nearest_near_mode = nearest_near_mode.min(n);
                        }
                    }
                }
                if c.check["custom"]["zMin"].as_str() != Some(zmin) && c.check["custom"]["zMin"].as_f64() != zmin.parse().ok() {
                    failures.push(format!("{label}: customLayerData zMin {:?}", c.check["custom"]["zMin"]));
                }
            }
        }
    }
    if nearest_near_mode >= 2.5 {
        failures.push(format!("near mode: nearest seen {nearest_near_mode} m: the other modes would be vacuous"));
    }
    no_failures("z_min modes", failures);
}

/// The budget mode: refused with one clear line on a rig without
/// stereo:maxNegativeParallax; on a rig with 0.03 m it puts z_min at
/// 1/(1/C + maxNeg/(k·t·Ws)) and nothing is seen in front of it.
#[test]
fn zmin_budget() {
    // Refused.
    let dir = tempdir();
    let out = dir.path().join("refused.usda");
    let r = usdstereo(["city", sample("street_offaxis.usda").to_str().unwrap(), "--zmin", "budget", "-o", out.to_str().unwrap()]);
    assert_eq!(r.code, 2, "budget on a rig without stereo:maxNegativeParallax: {} {}", r.stdout, r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line: {}", r.stderr);
    assert!(lines[0].starts_with("usdstereo: error: ") && lines[0].contains("stereo:maxNegativeParallax") && lines[0].contains("/World/StereoCam"), "{}", lines[0]);
    assert!(!out.exists());

    // Accepted: good_rig.usda raised to 1.7 m, dollying 2 m over 3 frames.
    let rig = std::fs::read_to_string(bad_stage("good_rig.usda")).unwrap();
    let extra = "float stereo:convergenceDistance = 5\n        float stereo:maxNegativeParallax = 0.03\n        double3 xformOp:translate.timeSamples = {\n            1: (0, 1.7, 0),\n            3: (0, 1.7, -2),\n        }\n        uniform token[] xformOpOrder = [\"xformOp:translate\"]";
    let text = rig.replace("float stereo:convergenceDistance = 5", extra);
    assert_ne!(text, rig);
    let stage = dir.path().join("budget_rig.usda");
    std::fs::write(&stage, text).unwrap();
    let c = city(&stage, "0.95", &["--zmin", "budget"], &[]).unwrap();
    let (k, t, ws, conv, neg) = (35.0 / 36.0, 0.065, 10.0, 5.0, 0.03);
    let want = 1.0 / (1.0 / conv + neg / (k * t * ws));
    let mut failures = rule_failures("budget rig", &c.check);
    for fr in c.check["frames"].as_array().unwrap() {
        let z = f(&fr["z_min"]);
        if (z - want).abs() > 1e-6 * want {
            failures.push(format!("frame {}: z_min {z} vs {want}", fr["frame"]));
        }
    }
    if !(f(&c.check["frames"][0]["fill"]) >= FILL) {
        failures.push(format!("frame 1: deepest/limit {:?}", c.check["frames"][0]["fill"]));
    }
    eprintln!("budget rig: z_min {want:.4}, {} ({})", fills(&c.check), c.check_line);
    no_failures("z_min budget", failures);
}

// ---------------------------------------------------------------------------
// Determinism, ground, scale
// ---------------------------------------------------------------------------

#[test]
fn same_seed_same_bytes_other_seed_other_city() {
    let stage = sample("street_offaxis.usda");
    let dir = tempdir();
    let run = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        usdstereo(["city", stage.to_str().unwrap(), "--sff", "0.95", "--frames", "1001:1012", "--seed", seed, "-q", "-o", out.to_str().unwrap()]).ok();
        std::fs::read(&out).unwrap()
    };
    // The shared run has the same parameters with the default seed, 1.
    let a = std::fs::read(&street_095().layer).unwrap();
    let b = run("b.usda", "1");
    assert!(a == b, "two runs with seed 1 differ");
    let c = run("c.usda", "7");
    let city_part = |bytes: &[u8]| {
        let t = String::from_utf8_lossy(bytes).into_owned();
        t[t.find("def Xform \"City\"").expect("no /City")..].to_string()
    };
    assert_ne!(city_part(&a), city_part(&c), "seed 7 gives the same city as seed 1");
    assert!(String::from_utf8_lossy(&c).contains("int seed = 7"), "seed 7 not recorded");
}

/// The checker is not vacuous: its clipper agrees with reference.py's
/// Sutherland-Hodgman (--selftest), and on a hand-written city it finds a
/// thin wall seen edge-on whose 8 corners are all outside the frustum but
/// whose visible part reaches beyond the limit between them.
#[test]
fn checker_catches_an_edge_on_wall() {
    let r = py("tests/support/check_city.py", ["--selftest"]);
    assert_eq!(r.code, 0, "check_city selftest: {}{}", r.stdout, r.stderr);
    let dir = tempdir();
    let layer = dir.path().join("wall.usda");
    // good_rig.usda: camera at the origin looking down -Z, limit 0.95 z_MPP ~ 9.8 m.
    let (x0, z0, x1, z1, t) = (-30.0f64, -2.0f64, 30.0f64, -40.0f64, 0.1f64);
    let mut pts = vec![];
    for (x, z) in [(x0, z0), (x1, z1), (x1 + t, z1), (x0 + t, z0)] {
        for y in [-1.0, 1.0] {
            pts.push(format!("({x}, {y}, {z})"));
        }
    }
    // points: 0,1 = A(-1,1) 2,3 = B 4,5 = B' 6,7 = A'; a closed box, outward.
    let faces = "[0, 2, 4, 6, 1, 7, 5, 3, 0, 1, 3, 2, 2, 3, 5, 4, 4, 5, 7, 6, 6, 7, 1, 0]";
    let text = format!(
        "#usda 1.0\n(\n    customLayerData = {{\n        dictionary usdstereo = {{\n            string camera = \"/World/Cam\"\n            double[] frames = [1, 3]\n            int seed = 1\n            double sff = 0.95\n            string zMin = \"near\"\n        }}\n    }}\n)\n\ndef Xform \"City\" (\n    kind = \"assembly\"\n)\n{{\n    def Xform \"Block_0000\" (\n        kind = \"group\"\n    )\n    {{\n        def Mesh \"Buildings\" (\n            kind = \"component\"\n        )\n        {{\n            float3[] extent = [({}, -1, {}), ({}, 1, {})]\n            int[] faceVertexCounts = [4, 4, 4, 4, 4, 4]\n            int[] faceVertexIndices = {faces}\n            point3f[] points = [{}]\n        }}\n    }}\n}}\n",
        x0, z1, x1 + t, z0, pts.join(", ")
    );
    std::fs::write(&layer, text).unwrap();
    let stage = bad_stage("good_rig.usda");
    let (code, line, c) = check(&stage, &layer, "0.95", &[], &[]);
    assert_eq!(code, 1, "the checker passed a violating wall: {line}");
    assert!(c["not_closed"].as_array().unwrap().is_empty(), "the hand-made box is closed: {:?}", c["not_closed"]);
    let others: Vec<&Value> = c["errors"].as_array().unwrap().iter().filter(|e| !e.as_str().unwrap().contains("sff rule")).collect();
    assert!(others.is_empty(), "{others:?}");
    for fr in c["frames"].as_array().unwrap() {
        let v = fr["violations"].as_array().unwrap();
        assert_eq!(v.len(), 1, "frame {}: {v:?}", fr["frame"]);
        assert_eq!(v[0]["prim"], "/City/Block_0000/Buildings");
        assert!(f(&fr["fill"]) > 1.5, "the wall is seen well beyond the limit: {}", fr["fill"]);
    }
}

/// Buildings stand on the ground plane of the stage's up axis: every
/// building shell's lowest point is at ground level (on the sidewalk, within
/// 0.5 m of 0) along Y for the street shot and along Z for the pair, no shell
/// floats, and the city spreads across the two other axes.
#[test]
fn buildings_stand_on_the_ground_of_the_up_axis() {
    let pair = city(&sample("pair_zup.usda"), "0.95", &["--frames", "1:12"], &[]).unwrap();
    for (label, c, up, mpu) in [("street_offaxis", street_095(), "Y", 0.01), ("pair_zup", &pair, "Z", 1.0)] {
        let k = &c.check;
        assert_eq!(k["up_axis"], up, "{label}");
        assert!((f(&k["meters_per_unit"]) - mpu).abs() < 1e-12, "{label}");
        let base = f(&k["building_base"]);
        assert!(base >= -1e-6 && base * mpu <= 0.5, "{label}: buildings' lowest point at {base} along {up}, not on the ground");
        assert_eq!(k["floating_shells"].as_u64(), Some(0), "{label}: building shells float above the ground");
        let span = &k["building_span"];
        let h: Vec<f64> = span["horizontal"].as_array().unwrap().iter().map(f).collect();
        let city_up = f(&span["up"]);
        assert!(h.iter().all(|&x| x > 0.25 * city_up.min(h[0].max(h[1]))), "{label}: the city is not spread over the ground plane: {span}");
        // The /City lowest point: streets' slabs just below the ground.
        let lo = f(&k["city_bounds"]["min"][match up { "Y" => 1, _ => 2 }]);
        assert!(lo * mpu > -1.0 && lo <= base, "{label}: city bottom {lo} along {up}");
        eprintln!("{label}: building base {base} along {up}, {} buildings, span {span}", k["buildings"]);
    }
}

fn summary_count(stdout: &str, word: &str) -> u64 {
    // "... (290 blocks, 2408 buildings, ..." and "(4593 lots: ..."
    let i = stdout.find(&format!(" {word}")).unwrap_or_else(|| panic!("no '{word}' in the summary: {stdout}"));
    let head = &stdout[..i];
    let start = head.rfind(|c: char| !c.is_ascii_digit()).map_or(0, |j| j + 1);
    head[start..].parse().unwrap_or_else(|_| panic!("no count before '{word}': {stdout}"))
}

/// The paper's test city has about 2750 buildings. Default parameters at sff
/// 0.95 over the whole street shot: the rule on all 48 frames, the limit
/// reached, and 1500..5000 buildings (counted by the checker as building
/// shells standing on the ground, and as the tool reports). `--density 4`
/// makes about 4x more lots.
#[test]
fn paper_scale_and_density() {
    let stage = sample("street_offaxis.usda");
    let c = city(&stage, "0.95", &[], &[]).unwrap();
    let mut failures = rule_failures("street whole range", &c.check);
    failures.extend(fill_failures("street whole range", &c.check));
    let counted = c.check["buildings"].as_u64().unwrap();
    let reported = summary_count(&c.run.stdout, "buildings");
    let lots = summary_count(&c.run.stdout, "lots");
    eprintln!("street whole range: {counted} buildings counted, {reported} reported, {lots} lots, {} ({})", fills(&c.check), c.check_line);
    if !(1500..=5000).contains(&counted) {
        failures.push(format!("{counted} buildings (standing shells), expected 1500..5000"));
    }
    if counted != reported {
        failures.push(format!("the tool reports {reported} buildings, the layer holds {counted}"));
    }
    let dir = tempdir();
    let out = dir.path().join("dense.usda");
    let r = usdstereo(["city", stage.to_str().unwrap(), "--density", "4", "-o", out.to_str().unwrap()]);
    r.ok();
    let lots4 = summary_count(&r.stdout, "lots");
    let b4 = summary_count(&r.stdout, "buildings");
    let ratio = lots4 as f64 / lots as f64;
    eprintln!("--density 4: {lots4} lots ({ratio:.2}x), {b4} buildings ({:.2}x)", b4 as f64 / reported as f64);
    if !(3.0..=5.0).contains(&ratio) {
        failures.push(format!("--density 4 gives {lots4} lots, {ratio:.2}x the default {lots}"));
    }
    no_failures("paper scale", failures);
}

// ---------------------------------------------------------------------------
// Bad parameters, top view
// ---------------------------------------------------------------------------

#[test]
fn bad_parameters_are_one_line_errors() {
    let street = sample("street_offaxis.usda");
    let cases: Vec<(PathBuf, Vec<&str>, &str)> = vec![
        (street.clone(), vec!["--sff", "1.5"], "--sff"),
        (street.clone(), vec!["--sff", "-0.1"], "--sff"),
        (street.clone(), vec!["--density", "0"], "--density"),
        (street.clone(), vec!["--zmin", "nonsense"], "nonsense"),
        (bad_stage("no_camera.usda"), vec![], "no stereo camera"),
    ];
    let mut failures = vec![];
    for (stage, extra, expect) in cases {
        let dir = tempdir();
        let out = dir.path().join("existing.city.usda");
        std::fs::write(&out, b"#usda 1.0\n").unwrap();
        let mut args: Vec<String> = vec!["city".into(), stage.to_string_lossy().into(), "-o".into(), out.to_string_lossy().into()];
        args.extend(extra.iter().map(|s| s.to_string()));
        let r = usdstereo(&args);
        let lines: Vec<&str> = r.stderr.lines().collect();
        let what = format!("{} {extra:?}", stage.file_name().unwrap().to_string_lossy());
        if r.code != 2 {
            failures.push(format!("{what}: exit {} (expected 2)", r.code));
        }
        if lines.len() != 1 || !lines[0].starts_with("usdstereo: error: ") || !lines[0].contains(expect) {
            failures.push(format!("{what}: stderr is not one 'usdstereo: error: ' line mentioning '{expect}': {:?}", r.stderr));
        }
        if r.stderr.contains("Traceback") || r.stderr.contains("panicked") {
            failures.push(format!("{what}: traceback or panic"));
        }
        if std::fs::read(&out).unwrap() != b"#usda 1.0\n" {
            failures.push(format!("{what}: the existing output was touched"));
        }
    }
    no_failures("bad parameters", failures);
}

#[test]
fn top_view_writes_a_png() {
    let dir = tempdir();
    let (out, png) = (dir.path().join("t.usda"), dir.path().join("top.png"));
    usdstereo(["city", sample("toein_rig.usda").to_str().unwrap(), "-q", "-o", out.to_str().unwrap(), "--top-view", png.to_str().unwrap()]).ok();
    let bytes = std::fs::read(&png).expect("no PNG written");
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    assert!(bytes.len() > 20_000, "a {}-byte PNG is too small to show a city", bytes.len());
    assert_eq!(&bytes[12..16], b"IHDR");
    let (w, h) = (u32::from_be_bytes(bytes[16..20].try_into().unwrap()), u32::from_be_bytes(bytes[20..24].try_into().unwrap()));
    assert!(w >= 400 && h >= 400, "{w}x{h} px");
}
