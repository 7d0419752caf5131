//! Detection with every acceleration (bounds culling, triangle BVHs) gives
//! exactly the answer of the unoptimised path, on every sample stage and on
//! a shot with a generated city (big meshes, so the BVH path runs).

use usdstereo::cli::{load_shot, ShotArgs};
use usdstereo::clip::Tolerances;
use usdstereo::detect::{detect, Culling};

use crate::util::*;

fn shot(stage: std::path::PathBuf) -> ShotArgs {
    ShotArgs { stage, camera: None, frames: None, screen_width: None, max_parallax: None, quiet: true, verbose: false, timings: None, bridge_timeout: usdstereo::bridge::process::DEFAULT_REPLY_TIMEOUT.as_secs_f64() }
}

fn same_answer(stage: std::path::PathBuf) {
    let loaded = load_shot(&shot(stage.clone())).unwrap_or_else(|e| panic!("{}: {e}", stage.display()));
    let tol = Tolerances::default();
    let fast = detect(&loaded.scene, &loaded.rigs, Culling::On, &tol);
    let slow = detect(&loaded.scene, &loaded.rigs, Culling::Off, &tol);
    assert_eq!(fast, slow, "{}: the optimised detection differs", stage.display());
    assert!(fast.iter().any(|f| f.left.d_min.is_some() || f.right.d_min.is_some()), "{}: nothing detected", stage.display());
}

#[test]
fn optimised_detection_equals_the_unoptimised_path() {
    for s in ["street_offaxis.usda", "pair_zup.usda", "toein_rig.usda", "instancing.usda"] {
        same_answer(sample(s));
    }
}

#[test]
fn optimised_detection_equals_the_unoptimised_path_with_big_meshes() {
    let dir = tempdir();
    let city = dir.path().join("city.usdc");
    usdstereo(["city", sample("street_offaxis.usda").to_str().unwrap(), "--zmin", "convergence", "--sff", "0.5", "-q", "-o", city.to_str().unwrap()]).ok();
    let composed = dir.path().join("shot.usda");
    std::fs::write(
        &composed,
        format!(
            "#usda 1.0\n(\n    subLayers = [@{}@, @{}@]\n    upAxis = \"Y\"\n    metersPerUnit = 0.01\n    startTimeCode = 1001\n    endTimeCode = 1048\n)\n",
            city.display(),
            sample("street_offaxis.usda").display()
        ),
    )
    .unwrap();
    same_answer(composed);
}
