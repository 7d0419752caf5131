//! The override layer `usdstereo annotate` writes (docs/CONTRACT.md §Output contract):
//! for the rig anchor `P` (the rig camera, or a camera pair's parent),
//!
//! * `P/FloatingWindow/Left|Right`: one-quad Meshes, points, extent and
//!   visibility time-sampled on every frame, black unlit material bound;
//! * on `P`: `stereo:maxParallaxDistance`, `stereo:window:leftDepth`,
//!   `stereo:window:rightDepth` on every frame (`inf` when none);
//! * `P/StereoGuides` (purpose guide): eye frusta, the four rivalry frusta,
//!   the convergence plane and the max-parallax plane;
//! * `P/LeftEye`, `P/RightEye`: eye cameras, when the shot has none.
//!
//! Every point is authored in `P`'s local space, so nothing under `P` needs a
//! transform of its own. Everything the tool creates carries
//! `customData = {"usdstereo:generated": true}`, which is how the tool skips
//! its own prims when it reads a shot that already has this layer.

use glam::{DAffine3, DVec3};
use serde_json::{json, Value as Json};

use crate::layer::{ancestors, Attribute, Data, Layer, Prim};
use crate::shot::{shot_default_prim, shot_metadata};
use crate::frustum::{farther_than, nearer_than, ConvexVolume, Side};
use crate::rig::StereoRig;
use crate::scene::Scene;
use crate::window::{collapsed_quad, mask_quad, section_extent};

/// Guides are drawn out to this multiple of the deepest interesting depth
/// (z_MPP, or the convergence distance) and never past the far plane, so an
/// enormous far clipping plane does not make them unreadable.
pub const GUIDE_DEPTH_FACTOR: f64 = 1.5;

/// The customData key marking prims this tool generated.
pub const GENERATED_KEY: &str = "usdstereo:generated";

/// What the layer is made from.
pub struct AnnotateInput<'a> {
    pub scene: &'a Scene,
    pub rigs: &'a [StereoRig],
    /// Mask depth per frame, per side (`None`: no mask that frame).
    pub left_depths: &'a [Option<f64>],
    pub right_depths: &'a [Option<f64>],
    pub guides: bool,
    /// Recorded in `customLayerData` as the run's parameters.
    pub parameters: Json,
}

fn generated(p: Prim) -> Prim {
    p.custom(GENERATED_KEY, json!(true))
}

/// Per-frame float samples, `inf` allowed.
pub fn float_samples(name: &str, times: &[f64], values: impl Iterator<Item = f64>) -> Attribute {
    Attribute::new(name, "float").samples(times, values.map(Data::float).collect())
}

fn extent_of(points: &[DVec3]) -> Data {
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in points {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    if points.is_empty() {
        lo = DVec3::ZERO;
        hi = DVec3::ZERO;
    }
    Data::points(&[lo, hi])
}

/// A mesh given per frame as polygons (its topology may change per frame).
struct AnimatedPolygons {
    points: Vec<Data>,
    counts: Vec<Data>,
    indices: Vec<Data>,
    extents: Vec<Data>,
    visible: Vec<Data>,
}

impl AnimatedPolygons {
    fn new() -> Self {
        AnimatedPolygons { points: vec![], counts: vec![], indices: vec![], extents: vec![], visible: vec![] }
    }

    fn push(&mut self, faces: &[Vec<DVec3>]) {
        let mut pts = Vec::new();
        let mut counts = Vec::new();
        let mut indices = Vec::new();
        for f in faces {
            counts.push(f.len() as i32);
            for p in f {
                indices.push(pts.len() as i32);
                pts.push(*p);
            }
        }
        self.visible.push(Data::token(if faces.is_empty() { "invisible" } else { "inherited" }));
        self.extents.push(extent_of(&pts));
        self.points.push(Data::points(&pts));
        self.counts.push(Data::ints(counts));
        self.indices.push(Data::ints(indices));
    }

    fn into_prim(self, path: &str, times: &[f64], color: [f64; 3], opacity: f64) -> Prim {
        generated(Prim::def(path, "Mesh"))
            .attr(Attribute::new("points", "point3f[]").varying(times, self.points))
            .attr(Attribute::new("faceVertexCounts", "int[]").varying(times, self.counts))
            .attr(Attribute::new("faceVertexIndices", "int[]").varying(times, self.indices))
            .attr(Attribute::new("extent", "float3[]").varying(times, self.extents))
            .attr(Attribute::new("visibility", "token").varying(times, self.visible))
            .attr(Attribute::new("doubleSided", "bool").uniform().default(Data::Json(json!(true))))
            .attr(Attribute::new("primvars:displayColor", "color3f[]").default(Data::Json(json!([color]))).meta("interpolation", json!("constant")))
            .attr(Attribute::new("primvars:displayOpacity", "float[]").default(Data::Json(json!([opacity]))).meta("interpolation", json!("constant")))
    }
}

/// The deepest depth the guides draw on this frame.
fn guide_depth(rig: &StereoRig) -> f64 {
    let zmpp = rig.max_parallax_distance();
    let base = if zmpp.is_finite() {
        zmpp.max(if rig.convergence.is_finite() { rig.convergence } else { 0.0 })
    } else if rig.convergence.is_finite() {
        2.0 * rig.convergence
    } else {
        1000.0 * rig.near
    };
    (GUIDE_DEPTH_FACTOR * base).min(rig.far)
}

fn clipped(volume: &ConvexVolume, depth: f64) -> ConvexVolume {
    let mut v = volume.clone();
    v.planes.push(nearer_than(depth));
    v
}

/// A rectangle covering both eyes' sections at `depth`, in rig space.
fn plane_at(rig: &StereoRig, depth: f64) -> Vec<DVec3> {
    let extent = section_extent(rig, depth);
    let frusta = rig.frusta();
    let mut pts = Vec::new();
    for eye in [frusta.left_eye, frusta.right_eye] {
        pts.extend(ConvexVolume { planes: eye.planes().to_vec() }.cross_section(depth, extent));
    }
    if pts.is_empty() {
        return pts;
    }
    let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.x), b.max(p.x)));
    let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
    let z = -depth;
    vec![DVec3::new(x0, y0, z), DVec3::new(x1, y0, z), DVec3::new(x1, y1, z), DVec3::new(x0, y1, z)]
}

fn map_faces(faces: Vec<Vec<DVec3>>, m: &DAffine3) -> Vec<Vec<DVec3>> {
    faces.into_iter().map(|f| f.into_iter().map(|p| m.transform_point3(p)).collect()).collect()
}

/// Empty `over`s for the ancestors of `path`, and for the shot's default
/// prim when `path` lives elsewhere: the layer names the shot's default
/// prim, so opened on its own it must hold that prim. Every override layer
/// of the tool (annotate, rig) starts from these.
pub fn overs_above(scene: &Scene, path: &str) -> Vec<Prim> {
    let mut prims: Vec<Prim> = ancestors(path).iter().map(|a| Prim::over(a)).collect();
    let default_prim = format!("/{}", shot_default_prim(scene));
    if !path.starts_with(&format!("{default_prim}/")) && path != default_prim {
        prims.insert(0, Prim::over(&default_prim));
    }
    prims
}

/// Builds the annotate layer.
pub fn build(input: &AnnotateInput) -> Layer {
    let scene = input.scene;
    let times = &scene.frames;
    let anchor = scene.rig.anchor_path().to_string();
    let mut prims = overs_above(scene, &anchor);

    // Attributes on P.
    let zmpp: Vec<f64> = input.rigs.iter().map(|r| r.max_parallax_distance()).collect();
    prims.push(
        Prim::over(&anchor)
            .attr(float_samples("stereo:maxParallaxDistance", times, zmpp.iter().copied()))
            .attr(float_samples("stereo:window:leftDepth", times, input.left_depths.iter().map(|d| d.unwrap_or(f64::INFINITY))))
            .attr(float_samples("stereo:window:rightDepth", times, input.right_depths.iter().map(|d| d.unwrap_or(f64::INFINITY)))),
    );

    // The floating window.
    let fw = format!("{anchor}/FloatingWindow");
    let material = format!("{fw}/Looks/MaskBlack");
    prims.push(generated(Prim::def(&fw, "Xform")));
    prims.push(generated(Prim::def(&format!("{fw}/Looks"), "Scope")));
    prims.push(
        generated(Prim::def(&material, "Material"))
            .attr(Attribute::new("outputs:surface", "token").connect(&format!("{material}/Surface.outputs:surface"))),
    );
    prims.push(
        generated(Prim::def(&format!("{material}/Surface"), "Shader"))
            .attr(Attribute::new("info:id", "token").uniform().default(Data::token("UsdPreviewSurface")))
            // Black and unlit: no diffuse, no specular, no emission; whatever
            // the lights, the mask renders black.
            .attr(Attribute::new("inputs:diffuseColor", "color3f").default(Data::Json(json!([0.0, 0.0, 0.0]))))
            .attr(Attribute::new("inputs:emissiveColor", "color3f").default(Data::Json(json!([0.0, 0.0, 0.0]))))
            .attr(Attribute::new("inputs:useSpecularWorkflow", "int").default(Data::Json(json!(1))))
            .attr(Attribute::new("inputs:specularColor", "color3f").default(Data::Json(json!([0.0, 0.0, 0.0]))))
            .attr(Attribute::new("inputs:roughness", "float").default(Data::Json(json!(1.0))))
            .attr(Attribute::new("inputs:opacity", "float").default(Data::Json(json!(1.0))))
            .attr(Attribute::new("outputs:surface", "token")),
    );
    for (side, depths) in [(Side::Left, input.left_depths), (Side::Right, input.right_depths)] {
        prims.push(mask_prim(&fw, side, depths, input.rigs, times, &material));
    }

    if input.guides {
        prims.extend(guide_prims(&anchor, input.rigs, times));
    }
    if !input.rigs.iter().any(|r| r.eyes_from_shot) {
        prims.extend(eye_camera_prims(&anchor, input.rigs, times));
    }

    let custom = json!({ "usdstereo": input.parameters });
    Layer {
        metadata: shot_metadata(scene, "Floating windows and stereo guides by usdstereo annotate. Use as the strongest sublayer over the shot.", custom),
        prims,
    }
}

/// The mask quad of `side` on every frame in the anchor `P`'s space, as the
/// layer authors it, and whether it shows that frame. Review renders these
/// same quads.
pub fn mask_quads(side: Side, depths: &[Option<f64>], rigs: &[StereoRig]) -> Vec<([DVec3; 4], bool)> {
    // On frames without a mask the quad is collapsed to zero width on that
    // frame's own eye edge (and invisible), at the depth of the nearest mask
    // in time, so it covers no pixel even where `visibility` is ignored, and
    // motion-blur interpolation slides the mask in from (and out to) the
    // frame edge instead of sweeping it across the frame.
    let quads: Vec<Option<[DVec3; 4]>> = depths
        .iter()
        .zip(rigs)
        .map(|(d, rig)| d.and_then(|d| mask_quad(rig, side, d)).map(|q| q.map(|p| rig.rig_to_anchor().transform_point3(p))))
        .collect();
    let masked: Vec<Option<f64>> = depths.iter().zip(&quads).map(|(d, q)| q.and(*d)).collect();
    let fallback = |i: usize| -> [DVec3; 4] {
        let before = masked[..i].iter().rev().flatten().next();
        let after = masked[i..].iter().flatten().next();
        let rig = &rigs[i];
        let depth = before.or(after).copied().unwrap_or(if rig.convergence.is_finite() { rig.convergence } else { 2.0 * rig.near });
        collapsed_quad(rig, side, depth).map(|p| rig.rig_to_anchor().transform_point3(p))
    };
    quads.iter().enumerate().map(|(i, q)| (q.unwrap_or_else(|| fallback(i)), q.is_some())).collect()
}

fn mask_prim(fw: &str, side: Side, depths: &[Option<f64>], rigs: &[StereoRig], times: &[f64], material: &str) -> Prim {
    let mut points = Vec::new();
    let mut extents = Vec::new();
    let mut visible = Vec::new();
    for (quad, shows) in mask_quads(side, depths, rigs) {
        points.push(Data::points(&quad));
        extents.push(extent_of(&quad));
        visible.push(Data::token(if shows { "inherited" } else { "invisible" }));
    }
    let name = match side {
        Side::Left => "Left",
        Side::Right => "Right",
    };
    generated(Prim::def(&format!("{fw}/{name}"), "Mesh"))
        .api("MaterialBindingAPI")
        .attr(Attribute::new("points", "point3f[]").samples(times, points))
        .attr(Attribute::new("extent", "float3[]").samples(times, extents))
        .attr(Attribute::new("visibility", "token").samples(times, visible))
        .attr(Attribute::new("faceVertexCounts", "int[]").default(Data::ints(vec![4])))
        .attr(Attribute::new("faceVertexIndices", "int[]").default(Data::ints(vec![0, 1, 2, 3])))
        .attr(Attribute::new("doubleSided", "bool").uniform().default(Data::Json(json!(true))))
        .attr(Attribute::new("subdivisionScheme", "token").uniform().default(Data::token("none")))
        .attr(Attribute::new("primvars:displayColor", "color3f[]").default(Data::Json(json!([[0.0, 0.0, 0.0]]))).meta("interpolation", json!("constant")))
        .rel("material:binding", &[material])
}

fn guide_prims(anchor: &str, rigs: &[StereoRig], times: &[f64]) -> Vec<Prim> {
    let root = format!("{anchor}/StereoGuides");
    let names = [
        ("LeftFrustum", [0.9, 0.3, 0.3], 0.08),
        ("RightFrustum", [0.3, 0.8, 0.9], 0.08),
        ("LeftNegativeRivalry", [1.0, 0.85, 0.4], 0.35),
        ("RightNegativeRivalry", [1.0, 0.85, 0.4], 0.35),
        ("LeftPositiveRivalry", [0.55, 0.45, 0.2], 0.25),
        ("RightPositiveRivalry", [0.55, 0.45, 0.2], 0.25),
        ("ConvergencePlane", [0.3, 0.9, 0.3], 0.2),
        ("MaxParallaxPlane", [0.9, 0.2, 0.9], 0.2),
    ];
    let mut meshes: Vec<AnimatedPolygons> = names.iter().map(|_| AnimatedPolygons::new()).collect();
    for rig in rigs {
        let depth = guide_depth(rig);
        let frusta = rig.frusta();
        let to_anchor = rig.rig_to_anchor();
        let extent = 4.0 * section_extent(rig, depth);
        let eye = |f: &crate::frustum::Frustum| clipped(&ConvexVolume { planes: f.planes().to_vec() }, depth);
        let mut positive_l = clipped(&frusta.positive_left, depth);
        let mut positive_r = clipped(&frusta.positive_right, depth);
        if rig.convergence.is_finite() {
            positive_l.planes.push(farther_than(rig.convergence));
            positive_r.planes.push(farther_than(rig.convergence));
        }
        let volumes = [
            eye(&frusta.left_eye),
            eye(&frusta.right_eye),
            clipped(&frusta.negative_left, depth),
            clipped(&frusta.negative_right, depth),
            positive_l,
            positive_r,
        ];
        for (m, v) in meshes.iter_mut().zip(volumes.iter()) {
            m.push(&map_faces(v.boundary_faces(extent), &to_anchor));
        }
        let convergence = if rig.convergence.is_finite() && rig.convergence < rig.far { plane_at(rig, rig.convergence) } else { vec![] };
        let zmpp = rig.max_parallax_distance();
        let max_plane = if zmpp.is_finite() && zmpp < rig.far { plane_at(rig, zmpp) } else { vec![] };
        for (k, poly) in [(6, convergence), (7, max_plane)] {
            let faces = if poly.is_empty() { vec![] } else { vec![poly] };
            meshes[k].push(&map_faces(faces, &to_anchor));
        }
    }
    let mut prims = vec![generated(Prim::def(&root, "Xform")).attr(Attribute::new("purpose", "token").uniform().default(Data::token("guide")))];
    for ((name, color, opacity), m) in names.iter().zip(meshes) {
        prims.push(m.into_prim(&format!("{root}/{name}"), times, *color, *opacity));
    }
    prims
}

fn eye_camera_prims(anchor: &str, rigs: &[StereoRig], times: &[f64]) -> Vec<Prim> {
    let mut out = Vec::new();
    for (name, role, pick) in [("LeftEye", "left", 0usize), ("RightEye", "right", 1usize)] {
        let eyes: Vec<_> = rigs.iter().map(|r| if pick == 0 { r.left } else { r.right }).collect();
        let xf: Vec<Data> = eyes.iter().zip(rigs).map(|(e, r)| Data::matrix(&(r.rig_to_anchor() * e.eye_to_rig))).collect();
        let per = |f: fn(&crate::frustum::PinholeCamera) -> f64| -> Vec<Data> { eyes.iter().map(|e| Data::float(f(&e.camera))).collect() };
        let clip: Vec<Data> = eyes.iter().map(|e| Data::Json(json!([e.camera.near, e.camera.far]))).collect();
        out.push(
            generated(Prim::def(&format!("{anchor}/{name}"), "Camera"))
                .attr(Attribute::new("xformOp:transform", "matrix4d").varying(times, xf))
                .attr(Attribute::new("xformOpOrder", "token[]").uniform().default(Data::Json(json!(["xformOp:transform"]))))
                .attr(Attribute::new("stereoRole", "token").uniform().default(Data::token(role)))
                .attr(Attribute::new("projection", "token").default(Data::token("perspective")))
                .attr(Attribute::new("focalLength", "float").varying(times, per(|c| c.focal_length)))
                .attr(Attribute::new("horizontalAperture", "float").varying(times, per(|c| c.horizontal_aperture)))
                .attr(Attribute::new("verticalAperture", "float").varying(times, per(|c| c.vertical_aperture)))
                .attr(Attribute::new("horizontalApertureOffset", "float").varying(times, per(|c| c.horizontal_aperture_offset)))
                .attr(Attribute::new("verticalApertureOffset", "float").varying(times, per(|c| c.vertical_aperture_offset)))
                .attr(Attribute::new("clippingRange", "float2").varying(times, clip)),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frustum::PinholeCamera;

    fn points_on(prim: &Prim, frame: usize) -> Vec<DVec3> {
        let attr = prim.attributes.iter().find(|a| a.name == "points").unwrap();
        match &attr.samples.as_ref().unwrap().values[frame] {
            Data::F32 { values, .. } => values.chunks(3).map(|c| DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64)).collect(),
            other => panic!("points are {other:?}"),
        }
    }

    #[test]
    fn mask_free_frames_collapse_onto_their_own_frame_edge() {
        // Convergence animates 10, 10, 12, 14 (interaxial 0.2, 18 mm lens on
        // a 36 mm film); masks on frames 1 and 2 only.
        let camera = PinholeCamera::centred(18.0, 36.0, 24.0, 0.5, 1000.0);
        let rigs: Vec<StereoRig> = [10.0, 10.0, 12.0, 14.0].iter().map(|c| crate::rig::test_rig(camera, 0.2, *c)).collect();
        let depths = [None, Some(4.0), Some(5.0), None];
        let times = [1.0, 2.0, 3.0, 4.0];
        let prim = mask_prim("/Cam/FloatingWindow", Side::Left, &depths, &rigs, &times, "/M");
        let vis = prim.attributes.iter().find(|a| a.name == "visibility").unwrap();
        let tokens: Vec<&Data> = vis.samples.as_ref().unwrap().values.iter().collect();
        assert_eq!(tokens, [&Data::token("invisible"), &Data::token("inherited"), &Data::token("inherited"), &Data::token("invisible")]);
        // Frame 4: collapsed at the last mask's depth 5 on frame 4's own left
        // edge. Film offset 18·0.1/14, so the edge's slope is
        // (18·0.1/14 - 18)/18 and x = -0.1 + 5·slope = -5.0642857...; the
        // mask of frame 3 (C = 12) had its edge at -5.0583333, which a held
        // copy would have left 0.006 inside the frame.
        let slope = (18.0 * 0.1 / 14.0 - 18.0) / 18.0;
        let p = points_on(&prim, 3);
        assert!(p.iter().all(|q| (q.x - (-0.1 + 5.0 * slope)).abs() < 1e-5 && (q.z + 5.0).abs() < 1e-6), "{p:?}");
        assert!((p[0].y + 10.0 / 3.0).abs() < 1e-5 && (p[3].y - 10.0 / 3.0).abs() < 1e-5);
        // Frame 1: collapsed at the next mask's depth, on the same rig, so
        // it is that mask with its inner edge moved onto its outer one: the
        // mask slides in from the frame edge.
        let (before, mask) = (points_on(&prim, 0), points_on(&prim, 1));
        assert!(before.iter().all(|q| (q.x - before[0].x).abs() < 1e-6), "zero width: {before:?}");
        assert!(before[0].distance(mask[0]) < 1e-6 && before[3].distance(mask[3]) < 1e-6);
        assert!((mask[1].x - mask[0].x - 0.12).abs() < 1e-5, "the mask itself is 0.12 wide at depth 4");
    }
}
