//! `usdstereo preview`, `report` and `annotate --export-2d`: pictures looked
//! at pixel by pixel, camera math checked against pxr's own (Gf.Camera) and
//! the report page loaded in a real headless browser.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

use crate::util::*;

/// A decoded 8-bit RGB picture.
struct Picture {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Picture {
    fn at(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

fn load(path: &Path) -> Picture {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut dec = png::Decoder::new(std::io::BufReader::new(file));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    let rgb = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf.chunks_exact(4).flat_map(|c| [c[0], c[1], c[2]]).collect(),
        other => panic!("{}: unexpected colour type {other:?}", path.display()),
    };
    Picture { width: info.width, height: info.height, rgb }
}

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// `preview --frame F --width W` of a sample, with and without `--masks`.
struct Previewed {
    _dir: tempfile::TempDir,
    before: PathBuf,
    after: PathBuf,
    layer: PathBuf,
}

fn preview_pair(shot: &str, frame: &str, width: u32) -> Previewed {
    let dir = tempdir();
    let (before, after) = (dir.path().join("before"), dir.path().join("after"));
    let stage = sample(shot);
    let w = width.to_string();
    usdstereo(["preview", &s(&stage), "--frame", frame, "--width", &w, "-o", &s(&before), "-q"]).ok();
    usdstereo(["preview", &s(&stage), "--frame", frame, "--width", &w, "-o", &s(&after), "--masks", "-q"]).ok();
    let stem = shot.trim_end_matches(".usda");
    let layer = after.join(format!("{stem}.stereo.usda"));
    assert!(layer.is_file(), "preview --masks wrote no layer");
    Previewed { _dir: dir, before, after, layer }
}

/// The number of pixel columns whose centres lie inside [lo, hi] (x right).
fn columns_inside(lo: f64, hi: f64, width: u32) -> BTreeSet<u32> {
    for edge in [lo, hi] {
        let frac = (edge - 0.5).rem_euclid(1.0);
        assert!(frac.min(1.0 - frac) > 1e-4, "edge {edge} is on a pixel centre; pick another frame");
    }
    (0..width).filter(|&i| (i as f64 + 0.5) > lo && (i as f64 + 0.5) < hi).collect()
}

/// One side's mask, on a frame where only that side violates: in its own
/// eye it blackens exactly the columns pxr's camera math predicts (and
/// nothing else changes); in the other eye nothing changes at all.
fn mask_lands_exactly(shot: &str, frame: &str, side: &str) {
    let width = 480;
    let p = preview_pair(shot, frame, width);
    let other = if side == "left" { "right" } else { "left" };
    let own_after = load(&p.after.join(format!("{side}.png")));
    let own_before = load(&p.before.join(format!("{side}.png")));
    assert_eq!(own_after.width, width);
    let expected = py_json(
        "tests/support/mask_columns.py",
        [s(&sample(shot)), s(&p.layer), frame.to_string(), width.to_string(), own_after.height.to_string()],
    );
    assert!(expected[other].is_null(), "{shot} {frame}: the {other} side should have no mask on this frame");
    let e = &expected[side];
    let (lo, hi) = (e["min_x"].as_f64().unwrap(), e["max_x"].as_f64().unwrap());
    let cols = columns_inside(lo, hi, width);
    assert!(!cols.is_empty() && cols.len() < width as usize / 4, "{shot} {frame}: mask columns {cols:?}");
    // The band is at the eye's outer edge.
    if side == "left" {
        assert_eq!(*cols.first().unwrap(), 0);
    } else {
        assert_eq!(*cols.last().unwrap(), width - 1);
    }
    for y in 0..own_after.height {
        for x in 0..width {
            let (a, b) = (own_after.at(x, y), own_before.at(x, y));
            if cols.contains(&x) {
                assert_eq!(a, [0, 0, 0], "{shot} {frame} {side} eye: pixel ({x}, {y}) should be mask black");
            } else {
                assert_eq!(a, b, "{shot} {frame} {side} eye: pixel ({x}, {y}) is outside the mask but changed");
            }
        }
    }
    // The mask is outside the other eye's view (pxr agrees) ...
    let cross = &expected[format!("{side}_in_{other}")];
    let (clo, chi) = (cross["min_x"].as_f64().unwrap(), cross["max_x"].as_f64().unwrap());
    assert!(chi <= 1e-3 || clo >= width as f64 - 1e-3, "{shot} {frame}: the {side} mask projects to [{clo}, {chi}] in the {other} eye");
    // ... and absent from its picture.
    let a = load(&p.after.join(format!("{other}.png")));
    let b = load(&p.before.join(format!("{other}.png")));
    assert!(a.rgb == b.rgb, "{shot} {frame}: the {side} mask changed the {other} eye's picture");
}

#[test]
fn left_mask_covers_exactly_its_columns_offaxis_instancing() {
    mask_lands_exactly("instancing.usda", "6", "left");
}

#[test]
fn right_mask_covers_exactly_its_columns_stereo_role_pair() {
    mask_lands_exactly("pair_zup.usda", "14", "right");
}

#[test]
fn left_mask_covers_exactly_its_columns_toe_in() {
    mask_lands_exactly("toein_rig.usda", "5", "left");
}

#[test]
fn preview_writes_eyes_anaglyph_and_side_by_side_from_the_right_eyes() {
    let p = preview_pair("street_offaxis.usda", "1010", 320);
    let l = load(&p.after.join("left.png"));
    let r = load(&p.after.join("right.png"));
    let a = load(&p.after.join("anaglyph.png"));
    let sbs = load(&p.after.join("side_by_side.png"));
    // 320 px wide, the height from the aperture (36 x 20.25 in this shot: 16:9).
    assert_eq!((l.width, l.height), (320, 180));
    assert_eq!((a.width, a.height), (320, 180));
    assert_eq!((sbs.width, sbs.height), (640, 180));
    assert_ne!(l.rgb, r.rgb, "the eyes should differ");
    let mut differs = 0;
    for y in 0..l.height {
        for x in 0..l.width {
            let (pl, pr, pa) = (l.at(x, y), r.at(x, y), a.at(x, y));
            assert_eq!(pa, [pl[0], pr[1], pr[2]], "anaglyph pixel ({x}, {y}): red from the left eye, green and blue from the right");
            assert_eq!(sbs.at(x, y), pl);
            assert_eq!(sbs.at(x + l.width, y), pr);
            differs += (pl != pr) as u32;
        }
    }
    assert!(differs > 100);
    // The right mask of frame 1010 shows in the anaglyph as the left eye's
    // red alone at the right edge.
    let edge = a.at(319, 90);
    assert_eq!((edge[1], edge[2]), (0, 0));
}

const KNOWN_OBJECT: &str = r#"#usda 1.0
(
    startTimeCode = 1
    endTimeCode = 1
    upAxis = "Y"
    metersPerUnit = 1
    renderSettingsPrimPath = "/Render/Settings"
)

def Scope "Render"
{
    def RenderSettings "Settings"
    {
        uniform int2 resolution = (360, 240)
    }
}

def Camera "Cam"
{
    float focalLength = 35
    float horizontalAperture = 36
    float verticalAperture = 24
    float2 clippingRange = (0.1, 1000)
    float stereo:interaxial = 0.5
    float stereo:convergenceDistance = 10
    double3 xformOp:translate = (0, 1, 0)
    uniform token[] xformOpOrder = ["xformOp:translate"]
}

def Mesh "RedQuad"
{
    int[] faceVertexCounts = [4]
    int[] faceVertexIndices = [0, 1, 2, 3]
    point3f[] points = [(0.9, 1.42, -8), (1.1, 1.42, -8), (1.1, 1.62, -8), (0.9, 1.62, -8)]
    color3f[] primvars:displayColor = [(1, 0, 0)] (interpolation = "constant")
}

def Mesh "GreenQuad" (prepend apiSchemas = ["MaterialBindingAPI"])
{
    int[] faceVertexCounts = [4]
    int[] faceVertexIndices = [0, 1, 2, 3]
    point3f[] points = [(-2, 0, -12), (-1, 0, -12), (-1, 1, -12), (-2, 1, -12)]
    rel material:binding = </Looks/Green>
}

def Scope "Looks"
{
    def Material "Green"
    {
        token outputs:surface.connect = </Looks/Green/Surface.outputs:surface>
        def Shader "Surface"
        {
            uniform token info:id = "UsdPreviewSurface"
            color3f inputs:diffuseColor = (0, 1, 0)
            token outputs:surface
        }
    }
}
"#;

fn bbox(p: &Picture, f: impl Fn([u8; 3]) -> bool) -> Option<(u32, u32, u32, u32)> {
    let mut b: Option<(u32, u32, u32, u32)> = None;
    for y in 0..p.height {
        for x in 0..p.width {
            if f(p.at(x, y)) {
                b = Some(match b {
                    None => (x, x, y, y),
                    Some((x0, x1, y0, y1)) => (x0.min(x), x1.max(x), y0.min(y), y1.max(y)),
                });
            }
        }
    }
    b
}

#[test]
fn a_known_object_lands_at_the_pixel_the_camera_math_predicts() {
    let dir = tempdir();
    let stage = dir.path().join("known.usda");
    std::fs::write(&stage, KNOWN_OBJECT).unwrap();
    let out = dir.path().join("out");
    usdstereo(["preview", &s(&stage), "-o", &s(&out), "-q"]).ok();
    // Hand-worked off-axis camera math, independent of the tool: f = 35,
    // aperture 36 x 24, t = 0.5, C = 10; the eyes sit at x = ∓0.25 with
    // film offsets ±f·(t/2)/C = ±0.875. The quad (camera space: x 0.9..1.1,
    // y 0.42..0.62, depth 8) lands, in pixels of the 360 x 240 RenderSettings
    // resolution, at u = (f·x_eye/s − (offset − 18)) / 36 · 360 and
    // v = (12 − f·y/s) / 24 · 240.
    let (f, t, c, s_depth) = (35.0, 0.5, 10.0, 8.0);
    for (eye, sign) in [("left", -1.0), ("right", 1.0)] {
        let pic = load(&out.join(format!("{eye}.png")));
        assert_eq!((pic.width, pic.height), (360, 240), "the RenderSettings resolution");
        let offset = -sign * f * (t / 2.0) / c;
        let u = |x: f64| (f * (x - sign * t / 2.0) / s_depth - (offset - 18.0)) / 36.0 * 360.0;
        let v = |y: f64| (12.0 - f * y / s_depth) / 24.0 * 240.0;
        let cols = columns_inside(u(0.9), u(1.1), 360);
        let rows = columns_inside(v(0.62), v(0.42), 240);
        let red = bbox(&pic, |p| p[0] > 100 && p[1] == 0 && p[2] == 0).expect("the red quad is visible");
        assert_eq!(
            red,
            (*cols.first().unwrap(), *cols.last().unwrap(), *rows.first().unwrap(), *rows.last().unwrap()),
            "{eye} eye: the red quad's pixels vs the camera math"
        );
        // The material's diffuse colour is used when there is no displayColor.
        assert!(bbox(&pic, |p| p[1] > 100 && p[0] == 0 && p[2] == 0).is_some(), "{eye} eye: the green (material) quad");
    }
    // --width keeps the RenderSettings aspect.
    let out2 = dir.path().join("out2");
    usdstereo(["preview", &s(&stage), "-o", &s(&out2), "--width", "180", "-q"]).ok();
    let pic = load(&out2.join("left.png"));
    assert_eq!((pic.width, pic.height), (180, 120));
}

#[test]
fn export_2d_gives_the_masked_widths_pxr_predicts() {
    let dir = tempdir();
    let stage = sample("instancing.usda");
    let layer = dir.path().join("i.stereo.usda");
    let masks = dir.path().join("masks");
    usdstereo(["annotate", &s(&stage), "-o", &s(&layer), "--export-2d", &s(&masks), "--width", "480", "-q"]).ok();
    let csv = std::fs::read_to_string(dir.path().join("masks.csv")).unwrap();
    let json = read_json(&dir.path().join("masks.json"));
    assert_eq!(json["width"], 480);
    let frames = json["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 12);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "frame,width,height,left_depth,left_px,left_columns,left_fraction,right_depth,right_px,right_columns,right_fraction");
    assert_eq!(lines.len(), 13);
    let height = json["height"].as_u64().unwrap();
    for (f, line) in frames.iter().zip(&lines[1..]) {
        let frame = f["frame"].as_f64().unwrap();
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells[0].parse::<f64>().unwrap(), frame);
        let expected = py_json("tests/support/mask_columns.py", [s(&stage), s(&layer), frame.to_string(), "480".into(), height.to_string()]);
        for (side, px_cell, col_cell) in [("left", 4, 5), ("right", 8, 9)] {
            let px = f[side]["px"].as_f64().unwrap();
            let want = match &expected[side] {
                Value::Null => 0.0,
                e if side == "left" => e["max_x"].as_f64().unwrap(),
                e => 480.0 - e["min_x"].as_f64().unwrap(),
            };
            assert!((px - want).abs() < 1e-3, "frame {frame} {side}: {px} px, pxr says {want}");
            assert!((f[side]["fraction"].as_f64().unwrap() - want / 480.0).abs() < 1e-5);
            assert!((cells[px_cell].parse::<f64>().unwrap() - px).abs() < 1e-5, "CSV and JSON agree");
            assert_eq!(cells[col_cell].parse::<u64>().unwrap(), f[side]["columns"].as_u64().unwrap());
        }
    }
    // A bad extension is one clear line, before any work.
    let r = usdstereo(["annotate", &s(&stage), "-o", &s(&layer), "--export-2d", &s(&dir.path().join("m.txt"))]);
    assert_eq!(r.code, 2);
    assert!(r.stderr.contains("m.txt") && r.stderr.lines().count() == 1, "{}", r.stderr);
}

#[test]
fn bad_review_input_is_one_line() {
    let dir = tempdir();
    let stage = sample("street_offaxis.usda");
    let out = s(&dir.path().join("o"));
    let st = s(&stage);
    for args in [
        vec!["preview", &st, "-o", &out, "--frame", "1010", "--frames", "1010:1011"],
        vec!["preview", &st, "-o", &out, "--layer", "/nonexistent/city.usda"],
        vec!["preview", &st, "-o", &out, "--frame", "5"],
        vec!["preview", &st, "-o", &out, "--supersample", "9"],
        vec!["report", &st, "-o", &out, "--sff", "1.5"],
        vec!["report", "/nonexistent/shot.usda", "-o", &out],
    ] {
        let r = usdstereo(&args);
        assert_eq!(r.code, 2, "{args:?}: {}", r.stderr);
        assert_eq!(r.stderr.lines().count(), 1, "{args:?}: {}", r.stderr);
        assert!(r.stderr.starts_with("usdstereo: error: "), "{}", r.stderr);
    }
}

#[test]
fn a_frame_range_previews_as_a_sequence_or_a_contact_sheet() {
    let dir = tempdir();
    let stage = sample("toein_rig.usda");
    let seq = dir.path().join("seq");
    usdstereo(["preview", &s(&stage), "--frames", "4:6", "--width", "160", "-o", &s(&seq), "-q"]).ok();
    for f in 4..=6 {
        for kind in ["left", "right", "anaglyph", "side_by_side"] {
            assert!(seq.join(format!("{kind}.{f}.png")).is_file(), "{kind}.{f}.png");
        }
    }
    let sheet = dir.path().join("sheet");
    usdstereo(["preview", &s(&stage), "--frames", "1:8", "--contact-sheet", "--thumb-width", "96", "-o", &s(&sheet), "-q"]).ok();
    let pic = load(&sheet.join("contact_sheet.png"));
    assert!(pic.width > 4 * 96 && pic.height > 2 * 54, "{} x {}", pic.width, pic.height);
    assert!(!sheet.join("left.1.png").exists());
}

/// Headless Chromium, installed by `make test` (Debian's package).
fn chromium() -> PathBuf {
    for c in ["/usr/bin/chromium", "/usr/bin/chromium-browser"] {
        if Path::new(c).is_file() {
            return c.into();
        }
    }
    panic!("chromium is not installed: the report test needs a real browser. Run `make test` (it installs Debian's chromium) or `apt-get install -y chromium`.");
}

/// Loads a page in headless Chromium; returns its console lines and
/// writes a screenshot.
fn browse(page: &Path, screenshot: &Path) -> Vec<String> {
    let profile = tempdir();
    let out = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=10000",
            "--window-size=1280,2400",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(format!("--screenshot={}", screenshot.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("run chromium");
    assert!(out.status.success(), "chromium failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stderr).lines().filter(|l| l.contains(":CONSOLE")).map(String::from).collect()
}

/// Every `src="..."` and `href="..."` of a page that is a local file.
fn references(html: &str) -> Vec<String> {
    let mut out = vec![];
    for key in ["src=\"", "href=\""] {
        for part in html.split(key).skip(1) {
            let r = part.split('"').next().unwrap();
            if !(r.starts_with('#') || r.starts_with("data:") || r.contains("://")) {
                out.push(r.replace("&amp;", "&"));
            }
        }
    }
    out
}

#[test]
fn the_report_page_loads_in_a_browser_with_every_image() {
    let browser = chromium();
    assert!(browser.is_file());
    let dir = tempdir();
    let out = dir.path().join("review");
    let stage = sample("street_offaxis.usda");
    let r = usdstereo(["report", &s(&stage), "-o", &s(&out), "--width", "320", "--thumb-width", "160", "--depth-width", "160"]).ok().stdout.clone();
    assert!(r.contains("index.html"), "{r}");
    let index = out.join("index.html");
    let html = std::fs::read_to_string(&index).unwrap();
    // The table and thumbnails come from the same detection as annotate.
    let detection = read_json(&out.join("detection.json"));
    let violating: Vec<String> = detection["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| !f["left"]["d_min"].is_null() || !f["right"]["d_min"].is_null())
        .map(|f| format!("{}", f["frame"].as_f64().unwrap() as i64))
        .collect();
    assert_eq!(violating.len(), 34, "street_offaxis violates on 34 frames (sample_stages/README.md)");
    for f in &violating {
        assert!(html.contains(&format!("thumbs/{f}_before.png")) && html.contains(&format!("thumbs/{f}_after.png")), "frame {f} thumbnails");
    }
    assert!(html.contains("/World/Props/PopUpSign"), "violating prims by path");
    let refs = references(&html);
    assert!(refs.iter().any(|r| r == "depth_chart.svg") && refs.iter().any(|r| r == "depth_chart.png"));
    for r in &refs {
        assert!(out.join(r).is_file(), "the page references {r}, which is not in the report folder");
    }
    for f in ["masks_2d.csv", "masks_2d.json", "street_offaxis.stereo.usda", "preview_anaglyph.png"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(std::fs::read_to_string(out.join("depth_chart.svg")).unwrap().starts_with("<?xml"));
    let chart = load(&out.join("depth_chart.png"));
    assert_eq!((chart.width, chart.height), (1200, 860));

    // The real page: no console messages at all (it has no script).
    let artifacts = root().join("target/test-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    let shot = artifacts.join("report_screenshot.png");
    let _ = std::fs::remove_file(&shot);
    let console = browse(&index, &shot);
    assert!(console.is_empty(), "console messages on the report page: {console:?}");
    let pic = load(&shot);
    assert_eq!(pic.width, 1280);
    let distinct: BTreeSet<[u8; 3]> = (0..pic.height).step_by(7).flat_map(|y| (0..pic.width).step_by(7).map(move |x| (x, y))).map(|(x, y)| pic.at(x, y)).collect();
    assert!(distinct.len() > 50, "the screenshot looks empty");

    // The same page with a probe: the browser itself reports every image
    // it could not decode.
    let probe = out.join("_probe.html");
    let script = "<script>window.addEventListener('load', () => { const bad = [...document.images].filter(i => !i.complete || i.naturalWidth === 0).map(i => i.getAttribute('src')); console.log('PROBE images=' + document.images.length + ' broken=' + JSON.stringify(bad)); });</script></body>";
    std::fs::write(&probe, html.replace("</body>", script)).unwrap();
    let console = browse(&probe, &dir.path().join("probe.png"));
    let line = console.iter().find(|l| l.contains("PROBE")).unwrap_or_else(|| panic!("no probe output: {console:?}"));
    assert!(line.contains("broken=[]"), "{line}");
    let n: usize = line.split("images=").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert_eq!(n, 1 + 2 * violating.len(), "{line}");
}

/// Review detects on the stage it draws: a layer composed with `--layer`
/// that hides the only violating prim of a frame removes that frame's mask
/// (the detection saw the layer), while the shot alone violates there.
#[test]
fn review_detects_on_the_layers_it_composes() {
    let dir = tempdir();
    let hide = dir.path().join("hide_sign.usda");
    std::fs::write(&hide, "#usda 1.0\n\nover \"World\"\n{\n    over \"Props\"\n    {\n        over \"PopUpSign\"\n        {\n            token visibility = \"invisible\"\n        }\n    }\n}\n").unwrap();
    let stage = sample("street_offaxis.usda");
    let right_d_min = |extra: &[String]| {
        let out = dir.path().join(format!("report{}", extra.len()));
        let mut args: Vec<String> = ["report", &s(&stage), "--frames", "1010:1010", "--width", "320", "--thumb-width", "64", "--depth-width", "64", "-q", "-o", &s(&out)].map(String::from).to_vec();
        args.extend_from_slice(extra);
        usdstereo(&args).ok();
        let report = read_json(&out.join("detection.json"));
        opt_f64(&report["frames"][0]["right"]["d_min"])
    };
    assert!(right_d_min(&[]).is_some(), "frame 1010 of the street violates on the right (the pop-up sign)");
    assert_eq!(right_d_min(&["--layer".into(), s(&hide)]), None, "the mask ignores the layer that hides the sign");
}
