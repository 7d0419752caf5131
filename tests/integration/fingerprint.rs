//! The farm's fingerprint covers every layer the composed shot uses
//! (issue 12): a shot whose root sublayers the street, which references its
//! props; partials are made, then a referenced prop is moved or the
//! sublayer edited. `finalize` must refuse, naming the layer that changed,
//! and accept again once the file is back as it was (the check is on
//! content, not on time stamps).

use std::path::Path;

use crate::util::*;

fn s(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// shot.usda (time codes and axes of the street) sublayering a copy of
/// street_offaxis.usda and its assets/.
fn layered_shot(dir: &Path) -> std::path::PathBuf {
    std::fs::copy(sample("street_offaxis.usda"), dir.join("street.usda")).unwrap();
    std::fs::create_dir(dir.join("assets")).unwrap();
    for e in std::fs::read_dir(sample("assets")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.join("assets").join(e.file_name())).unwrap();
    }
    let shot = dir.join("shot.usda");
    let code = format!(
        "from pxr import Sdf\nstreet = Sdf.Layer.FindOrOpen({street:?})\nroot = Sdf.Layer.CreateNew({shot:?})\n\
         root.subLayerPaths.append('street.usda')\n\
         for k in ('startTimeCode', 'endTimeCode', 'timeCodesPerSecond', 'framesPerSecond'):\n    setattr(root, k, getattr(street, k))\n\
         root.pseudoRoot.SetInfo('upAxis', street.pseudoRoot.GetInfo('upAxis'))\n\
         root.pseudoRoot.SetInfo('metersPerUnit', street.pseudoRoot.GetInfo('metersPerUnit'))\nroot.Save()\n",
        street = s(&dir.join("street.usda")),
        shot = s(&shot)
    );
    let r = std::process::Command::new(python()).args(["-c", &code]).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    shot
}

/// Moves the first mesh of a layer by (dx, 0, 0), through pxr.
fn move_first_mesh(layer: &Path, dx: f64) {
    let code = format!(
        "from pxr import Usd, UsdGeom, Gf\nst = Usd.Stage.Open({:?})\n\
         m = next(UsdGeom.Mesh(p) for p in st.Traverse() if p.IsA(UsdGeom.Mesh))\n\
         a = m.GetPointsAttr()\na.Set([p + Gf.Vec3f({dx}, 0, 0) for p in a.Get()])\nst.GetRootLayer().Save()\n",
        s(layer)
    );
    let r = std::process::Command::new(python()).args(["-c", &code]).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

#[track_caller]
fn refused_naming(r: &Run, layer: &str) {
    assert_eq!(r.code, 2, "{} {}", r.stdout, r.stderr);
    let lines: Vec<&str> = r.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{}", r.stderr);
    assert!(lines[0].starts_with("usdstereo: error: "), "{}", lines[0]);
    assert!(lines[0].contains(&format!("{layer} changed")), "'{}' does not name {layer}", lines[0]);
    assert!(lines[0].contains("re-run its chunk"), "{}", lines[0]);
}

#[test]
fn finalize_refuses_partials_made_before_any_used_layer_changed() {
    let dir = tempdir();
    let shot = layered_shot(dir.path());
    let parts = dir.path().join("parts");
    std::fs::create_dir(&parts).unwrap();
    for (a, b) in [(1001, 1012), (1013, 1024)] {
        let file = parts.join(format!("{a}_{b}.usdstereo"));
        usdstereo(["annotate", &s(&shot), "--frames", &format!("{a}:{b}"), "--partial", &s(&file), "-q"]).ok();
        // The partial names every layer, the referenced props included.
        let p = read_json(&file);
        let layers: Vec<&str> = p["shot"]["layers"].as_array().unwrap().iter().map(|l| l["path"].as_str().unwrap()).collect();
        for name in ["shot.usda", "street.usda", "assets/bench.usda"] {
            assert!(layers.iter().any(|l| l.ends_with(name)), "{name} is not in the fingerprint: {layers:?}");
        }
    }
    let out = dir.path().join("out.usda");
    let finalize = || usdstereo(["finalize", &s(&shot), &s(&parts), "--frames", "1001:1024", "-o", &s(&out), "-q"]);
    finalize().ok();

    // A prop moved in a referenced file (not the root, not a sublayer).
    let bench = dir.path().join("assets/bench.usda");
    let original = std::fs::read(&bench).unwrap();
    move_first_mesh(&bench, 0.5);
    refused_naming(&finalize(), "assets/bench.usda");
    std::fs::write(&bench, &original).unwrap();
    finalize().ok();

    // The sublayer edited.
    let street = dir.path().join("street.usda");
    let mut text = std::fs::read_to_string(&street).unwrap();
    text.push_str("\n# an edit that changes no value still makes the partials stale\n");
    std::fs::write(&street, text).unwrap();
    refused_naming(&finalize(), "street.usda");
}
