//! The layer `usdstereo rig` writes: the solved rig as overrides, valid on
//! its own and composed over the shot (docs/CONTRACT.md §Output contract).
//!
//! * A StereoCameraAPI rig: `over` the camera with `stereo:interaxial` and
//!   `stereo:convergenceDistance` time-sampled on every frame (a parallel
//!   rig: the interaxial only; its convergence stays at infinity).
//! * A `stereoRole` pair: `over` each eye camera with `xformOp:transform`
//!   (its local transform under the pair's parent, the eye moved along the
//!   baseline about the authored midpoint, its orientation kept) and
//!   `xformOpOrder = [xformOp:transform]`, and `horizontalApertureOffset`
//!   (the authored mean offset ± `focalLength·(t/2)/C`, so the pair stays
//!   off-axis), time-sampled on every frame.
//!
//! The metadata is the shot's ([`crate::shot::shot_metadata`]), the run's
//! parameters are in `customLayerData["usdstereo"]`, and the shot's default
//! prim has an `over` ([`crate::annotate::layer::overs_above`]).

use serde_json::{json, Value as Json};

use super::{ConvergenceTarget, PrimPoint, SolveOptions, Solution};
use crate::annotate::layer::{float_samples, overs_above};
use crate::layer::{Attribute, Data, Layer, Prim};
use crate::scene::{RigInput, Scene};
use crate::shot::{shot_metadata, ShotOptions};

/// The run's parameters as the layer records them: the command and every
/// option that changed the solve.
pub fn parameters(shot: &ShotOptions, scene: &Scene, options: &SolveOptions, solution: &Solution) -> Json {
    let convergence = match &options.convergence {
        ConvergenceTarget::Touch => "touch".to_string(),
        ConvergenceTarget::Keep => "keep".to_string(),
        ConvergenceTarget::Prim { path, at } => format!("{path} ({})", if *at == PrimPoint::Centre { "centre" } else { "nearest" }),
    };
    json!({
        "version": env!("CARGO_PKG_VERSION"),
        "command": "rig",
        "stage": shot.stage.to_string_lossy(),
        "camera": scene.rig.anchor_path(),
        "frames": [scene.frames.first(), scene.frames.last()],
        "positiveBudget": options.positive.map_or("stereo:maxPositiveParallax".to_string(), |b| b.text()),
        "negativeBudget": options.negative.map_or("stereo:maxNegativeParallax, else 2%".to_string(), |b| b.text()),
        "easeRate": options.ease_rate,
        "maxInteraxial": solution.max_interaxial,
        "convergence": convergence,
        "keepInteraxial": options.keep_interaxial,
        "bracket": options.bracket.name(),
        "renderWidth": options.render_width,
        "passes": solution.iterations,
        "screenWidth": shot.screen.screen_width,
        "maxParallax": shot.screen.max_positive_parallax,
        "composition": scene.stage.composition.layer_record(),
        "variants": shot.resolve.variant_record(),
        "assetPaths": shot.resolve.asset_path_record(),
    })
}

/// Builds the rig layer of `solution` for `scene`; `parameters` goes to
/// `customLayerData["usdstereo"]`.
pub fn build(scene: &Scene, solution: &Solution, parameters: Json) -> Layer {
    let times = &scene.frames;
    let anchor = scene.rig.anchor_path();
    let mut prims = overs_above(scene, anchor);
    match &solution.input {
        RigInput::Api { camera, attributes } => {
            let mut over = Prim::over(&camera.path);
            if let Some(t) = &attributes.interaxial {
                over = over.attr(float_samples("stereo:interaxial", times, t.iter().copied()));
            }
            if solution.rigs.iter().all(|r| r.convergence.is_finite()) {
                if let Some(c) = &attributes.convergence_distance {
                    over = over.attr(float_samples("stereo:convergenceDistance", times, c.iter().copied()));
                }
            }
            prims.push(over);
        }
        RigInput::Pair { parent, parent_to_world, left, right, .. } => {
            prims.push(Prim::over(parent));
            let locals: Vec<_> = (0..times.len()).map(|i| super::eye_locals(&parent_to_world[i], &left.local_to_world[i], &right.local_to_world[i])).collect();
            for (k, eye) in [left, right].into_iter().enumerate() {
                let xf: Vec<Data> = locals.iter().map(|(l, r)| Data::matrix(if k == 0 { l } else { r })).collect();
                prims.push(
                    Prim::over(&eye.path)
                        .attr(Attribute::new("xformOp:transform", "matrix4d").samples(times, xf))
                        .attr(Attribute::new("xformOpOrder", "token[]").uniform().default(Data::Json(json!(["xformOp:transform"]))))
                        .attr(float_samples("horizontalApertureOffset", times, eye.horizontal_aperture_offset.iter().copied())),
                );
            }
        }
    }
    let custom = json!({ "usdstereo": parameters });
    Layer {
        metadata: shot_metadata(scene, "The stereo rig solved to the depth budget by usdstereo rig. Compose it over the shot, under an annotate layer.", custom),
        prims,
    }
}
