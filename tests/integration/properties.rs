//! Property tests (proptest) of the geometry core through the library's
//! public API: the clip (`clip::Clipper`), the rivalry frusta
//! (`rig::synthesize_eyes`, `frustum::RivalryFrusta`) and detection
//! (`detect::detect_side`). Case counts are kept small so the file runs in
//! a few seconds.

use glam::{DAffine3, DVec3, Vec3};
use proptest::prelude::*;

use usdstereo::clip::{polygon_area, Clipper, HalfSpace, Tolerances};
use usdstereo::detect::{detect_side, Culling, DetectIndex};
use usdstereo::frustum::{ConvexVolume, Frustum, PinholeCamera, RivalryFrusta};
use usdstereo::rig::{synthesize_eyes, ConvergenceMode, StereoRig};
use usdstereo::scene::{CameraSamples, Mesh, Placement, RigInput, Scene, StageInfo, StereoAttributes, Track, UpAxis};

// ------------------------------------------------------------ strategies

fn vec3(lo: f64, hi: f64) -> impl Strategy<Value = DVec3> {
    (lo..hi, lo..hi, lo..hi).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

fn unit() -> impl Strategy<Value = DVec3> {
    vec3(-1.0, 1.0).prop_filter("a direction", |v| v.length() > 0.1).prop_map(|v| v.normalize())
}

/// A convex volume: 1 to 8 planes through points near the origin, so the
/// volume and the triangles below overlap often.
fn volume() -> impl Strategy<Value = Vec<HalfSpace>> {
    prop::collection::vec((vec3(-2.0, 2.0), unit()), 1..8)
        .prop_map(|v| v.into_iter().map(|(p, n)| HalfSpace::through(p, n)).collect())
}

fn triangle() -> impl Strategy<Value = [DVec3; 3]> {
    (vec3(-6.0, 6.0), vec3(-6.0, 6.0), vec3(-6.0, 6.0))
        .prop_map(|(a, b, c)| [a, b, c])
        .prop_filter("not a sliver", |t| polygon_area(t) > 1e-2)
}

// ------------------------------------------------------------ the clip

/// The distance from `p` to the closed segment `a`–`b`.
fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let t = if ab.length_squared() > 0.0 { ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
    p.distance(a + ab * t)
}

fn boundary_distance(p: DVec3, poly: &[DVec3]) -> f64 {
    (0..poly.len()).map(|i| segment_distance(p, poly[i], poly[(i + 1) % poly.len()])).fold(f64::INFINITY, f64::min)
}

/// Every invariant of a kept piece of `tri` clipped by `planes`.
fn check_piece(tri: &[DVec3; 3], planes: &[HalfSpace], piece: &[DVec3]) -> Result<(), TestCaseError> {
    let scale = tri.iter().map(|p| p.abs().max_element()).fold(1.0, f64::max);
    prop_assert!(piece.len() >= 3);
    // Inside every half-space.
    for h in planes {
        let len = h.normal.length();
        let slack = 1e-9 * (scale + h.offset.abs() / len);
        for p in piece {
            prop_assert!(h.signed_distance(*p) / len <= slack, "{p} outside {h:?}");
        }
    }
    // Inside the triangle: on its plane, and inside its three edges.
    let [a, b, c] = *tri;
    let n = (b - a).cross(c - a);
    let nl = n.length();
    let plane_slack = 1e-9 * scale + 1e-12 * scale * scale * scale / nl;
    for p in piece {
        prop_assert!((n.dot(*p - a) / nl).abs() <= plane_slack, "{p} off the triangle's plane");
        for (u, v) in [(a, b), (b, c), (c, a)] {
            // The edge's inward side: (v - u) × (p - u) along n is >= 0.
            let side = (v - u).cross(*p - u).dot(n / nl) / (v - u).length();
            prop_assert!(side >= -plane_slack, "{p} outside the triangle's edge {u}-{v} by {side}");
        }
    }
    // Area never larger.
    let (area, tri_area) = (polygon_area(piece), polygon_area(tri));
    prop_assert!(area <= tri_area * (1.0 + 1e-9), "area {area} > {tri_area}");
    // Convex: every turn has the triangle's orientation.
    let m = piece.len();
    for i in 0..m {
        let (p, q, s) = (piece[i], piece[(i + 1) % m], piece[(i + 2) % m]);
        let turn = (q - p).cross(s - q).dot(n / nl);
        prop_assert!(turn >= -1e-9 * (q - p).length() * (s - q).length() - 1e-12 * scale * scale, "reflex vertex in {piece:?}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// The clipped polygon is inside both inputs, no larger, convex, and
    /// clipping it again changes nothing beyond rounding.
    #[test]
    fn clipping_is_inside_both_inputs_convex_and_idempotent(tri in triangle(), planes in volume()) {
        let tol = Tolerances::default();
        let mut clipper = Clipper::default();
        let Some(piece) = clipper.clip_triangle(tri, &planes, &tol).map(|p| p.to_vec()) else {
            // Empty: then the volume cannot hold the whole triangle.
            let v = ConvexVolume::new(planes.clone());
            let scale = tri.iter().map(|p| p.abs().max_element()).fold(1.0, f64::max);
            prop_assert!(!tri.iter().all(|p| v.contains(*p, -1e-9 * scale)), "the triangle is inside, yet the clip is empty");
            return Ok(());
        };
        check_piece(&tri, &planes, &piece)?;
        // Idempotent.
        let again = clipper.clip(&piece, &planes).to_vec();
        let scale = tri.iter().map(|p| p.abs().max_element()).fold(1.0, f64::max);
        prop_assert!((polygon_area(&again) - polygon_area(&piece)).abs() <= 1e-9 * polygon_area(&tri) + 1e-12 * scale * scale);
        for p in &again {
            prop_assert!(boundary_distance(*p, &piece) <= 1e-9 * scale, "{p} is new after clipping again");
        }
        for p in &piece {
            prop_assert!(boundary_distance(*p, &again) <= 1e-9 * scale, "{p} was lost clipping again");
        }
    }
}

/// The first crash of the `clip_triangle` fuzz target (fuzz/seeds/
/// clip_triangle/sliver-plane-regression): a 9e4-long, 1e-4-wide sliver.
/// The clip was right; the fuzz target's own on-plane tolerance ignored
/// that a sliver's plane is ill-conditioned. Kept as a regression case.
#[test]
fn sliver_triangle_from_the_fuzzer() {
    let tri = [DVec3::new(80530.1168, -25218.2532, -38587.6008), DVec3::new(1e-4, 0.0, 0.0), DVec3::ZERO];
    let planes = [HalfSpace { normal: DVec3::new(-11744.0512, 0.0, 0.0), offset: 255.5904 }];
    let mut clipper = Clipper::default();
    if let Some(piece) = clipper.clip_triangle(tri, &planes, &Tolerances::default()).map(|p| p.to_vec()) {
        check_piece(&tri, &planes, &piece).unwrap();
    }
}

// ------------------------------------------------------------ rivalry frusta

fn camera() -> impl Strategy<Value = PinholeCamera> {
    (15.0..100.0f64, 10.0..40.0f64, 5.0..30.0f64, -2.0..2.0f64, -2.0..2.0f64, 0.01..0.5f64, 50.0..1000.0f64).prop_map(
        |(f, ha, va, ho, vo, near, far)| PinholeCamera {
            focal_length: f,
            horizontal_aperture: ha,
            vertical_aperture: va,
            horizontal_aperture_offset: ho,
            vertical_aperture_offset: vo,
            near,
            far,
        },
    )
}

fn mode() -> impl Strategy<Value = ConvergenceMode> {
    prop_oneof![Just(ConvergenceMode::OffAxis), Just(ConvergenceMode::ToeIn)]
}

fn rig(center: PinholeCamera, mode: ConvergenceMode, t: f64, c: f64) -> StereoRig {
    let (left, right) = synthesize_eyes(&center, mode, t, c);
    StereoRig {
        time: 1.0,
        rig_to_world: DAffine3::IDENTITY,
        anchor_to_world: DAffine3::IDENTITY,
        mode,
        interaxial: t,
        convergence: c,
        k: center.k(),
        screen_width: 10.0,
        max_positive_parallax: 0.065,
        max_negative_parallax: None,
        near: center.near,
        far: center.far,
        left,
        right,
        eyes_from_shot: false,
    }
}

/// True when `p` is strictly inside every plane of `f` by more than `tol`.
fn strictly_inside(f: &Frustum, p: DVec3, tol: f64) -> bool {
    f.planes().iter().all(|h| h.signed_distance(p) / h.normal.length() < -tol)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// RF−_L's cross-sections are never strictly inside F_R (and are in
    /// F_L), and the mirror, for random off-axis and toe-in rigs.
    #[test]
    fn negative_rivalry_is_hidden_from_the_other_eye(
        center in camera(), mode in mode(), t in 0.01..1.0f64, c in 1.0..100.0f64, fractions in prop::collection::vec(0.0..1.0f64, 4)
    ) {
        let r = rig(center, mode, t, c);
        let frusta: RivalryFrusta = r.frusta();
        let extent = 10.0 * (c + 1.0) * (1.0 + center.horizontal_aperture / center.focal_length);
        for frac in fractions {
            let depth = center.near + frac * (c - center.near).max(0.0);
            let tol = 1e-9 * (depth + t + 1.0);
            for (rf, own, other) in [
                (&frusta.negative_left, &frusta.left_eye, &frusta.right_eye),
                (&frusta.negative_right, &frusta.right_eye, &frusta.left_eye),
            ] {
                let s = rf.cross_section(depth, extent);
                if s.len() < 3 {
                    continue;
                }
                let centroid = s.iter().copied().sum::<DVec3>() / s.len() as f64;
                for p in s.iter().copied().chain([centroid]).chain(s.iter().map(|q| 0.5 * (*q + centroid))) {
                    prop_assert!(!strictly_inside(other, p, tol), "{p} (depth {depth}) of {mode:?} RF− is inside the other eye's frustum");
                    let own_v = ConvexVolume::new(own.planes().to_vec());
                    prop_assert!(own_v.contains(p, tol * 10.0), "{p} of RF− is outside its own eye's frustum");
                    prop_assert!(-p.z <= c * (1.0 + 1e-9), "RF− reaches behind the screen");
                }
            }
        }
    }
}

// ------------------------------------------------------------ detection

fn scene(triangles: &[[Vec3; 3]]) -> Scene {
    let points: Vec<Vec3> = triangles.iter().flatten().copied().collect();
    let tris = (0..triangles.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect();
    Scene {
        stage: StageInfo {
            path: "properties.usda".into(),
            up_axis: UpAxis::Y,
            meters_per_unit: 1.0,
            start_time_code: 1.0,
            end_time_code: 1.0,
            time_codes_per_second: 24.0,
            frames_per_second: 24.0,
            default_prim: None,
            composition: Default::default(),
        },
        frames: vec![1.0],
        rig: RigInput::Api { camera: CameraSamples::default(), attributes: StereoAttributes::default() },
        meshes: vec![Mesh::from_triangles("/m".into(), Track::Static(points), tris).unwrap()],
        placements: vec![Placement { label: "/m".into(), mesh: 0, local_to_world: Track::Static(DAffine3::IDENTITY), visibility: None }],
    }
}

fn near_the_frame_edges() -> impl Strategy<Value = [Vec3; 3]> {
    // Points around both frame edges of a rig with slopes about ±1, in
    // front of and behind the screen.
    let p = (prop_oneof![-4.0..-0.5f32, 0.5..4.0f32], -1.0..1.0f32, -12.0..-0.3f32).prop_map(|(x, y, z)| Vec3::new(x * -z / 3.0, y, z));
    (p.clone(), p.clone(), p).prop_map(|(a, b, c)| [a, b, c])
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 120, ..ProptestConfig::default() })]

    /// Adding triangles to a scene never increases d_min (and never removes
    /// a violation), on either side, whether culling is on or off.
    #[test]
    fn d_min_is_monotone_when_geometry_is_added(
        tris in prop::collection::vec(near_the_frame_edges(), 1..12), split in 0usize..12, mode in mode(),
        t in 0.05..0.5f64, c in 2.0..20.0f64
    ) {
        let center = PinholeCamera {
            focal_length: 18.0,
            horizontal_aperture: 36.0,
            vertical_aperture: 24.0,
            horizontal_aperture_offset: 0.0,
            vertical_aperture_offset: 0.0,
            near: 0.2,
            far: 1000.0,
        };
        let r = rig(center, mode, t, c);
        let frusta = r.frusta();
        let tol = Tolerances::default();
        let k = split.min(tris.len());
        let (small, big) = (scene(&tris[..k.max(1)]), scene(&tris));
        let (small_index, big_index, big_plain) = (DetectIndex::new(&small), DetectIndex::new(&big), DetectIndex::none(&big));
        for vol in [&frusta.negative_left, &frusta.negative_right] {
            for culling in [Culling::On, Culling::Off] {
                let a = detect_side(&small, &small_index, 0, &r, vol, culling, &tol).d_min;
                let b = detect_side(&big, &big_index, 0, &r, vol, culling, &tol).d_min;
                match (a, b) {
                    (Some(a), Some(b)) => prop_assert!(b <= a, "d_min grew from {a} to {b}"),
                    (Some(a), None) => prop_assert!(false, "a violation at {a} vanished when triangles were added"),
                    _ => {}
                }
            }
            // Culling and acceleration never change the answer.
            let fast = detect_side(&big, &big_index, 0, &r, vol, Culling::On, &tol);
            prop_assert_eq!(&fast, &detect_side(&big, &big_plain, 0, &r, vol, Culling::Off, &tol));
        }
    }
}

// ------------------------------------------------------------ the rig solve

/// A shot of `frames` frames: boxes (two quads each, facing the camera) at
/// the given rig-space centres and sizes, one of them entering on frame
/// `enter`, and an off-axis StereoCameraAPI rig dollying toward -Z.
fn rig_shot(boxes: &[(DVec3, f64)], frames: usize, enter: usize, dolly: f64, t: f64, c: f64) -> Scene {
    let mut tris: Vec<[Vec3; 3]> = vec![];
    for (centre, half) in boxes {
        for dz in [-*half, *half] {
            let z = (centre.z + dz) as f32;
            let (x0, x1, y0, y1) = ((centre.x - half) as f32, (centre.x + half) as f32, (centre.y - half) as f32, (centre.y + half) as f32);
            tris.push([Vec3::new(x0, y0, z), Vec3::new(x1, y0, z), Vec3::new(x1, y1, z)]);
            tris.push([Vec3::new(x0, y0, z), Vec3::new(x1, y1, z), Vec3::new(x0, y1, z)]);
        }
    }
    let (first, rest) = tris.split_at(4.min(tris.len()));
    let mesh = |t: &[[Vec3; 3]], name: &str| {
        let points: Vec<Vec3> = t.iter().flatten().copied().collect();
        Mesh::from_triangles(name.into(), Track::Static(points), (0..t.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect()).unwrap()
    };
    let n = frames;
    let camera = CameraSamples {
        path: "/Cam".into(),
        projection: vec!["perspective".into(); n],
        local_to_world: (0..n).map(|i| DAffine3::from_translation(DVec3::new(0.0, 0.0, -dolly * i as f64))).collect(),
        focal_length: vec![35.0; n],
        horizontal_aperture: vec![36.0; n],
        vertical_aperture: vec![24.0; n],
        horizontal_aperture_offset: vec![0.0; n],
        vertical_aperture_offset: vec![0.0; n],
        near: vec![0.1; n],
        far: vec![500.0; n],
    };
    let attributes = StereoAttributes { path: "/Cam".into(), interaxial: Some(vec![t; n]), convergence_distance: Some(vec![c; n]), ..Default::default() };
    let mut meshes = vec![mesh(first, "/Entering")];
    let mut placements = vec![Placement { label: "/Entering".into(), mesh: 0, local_to_world: Track::Static(DAffine3::IDENTITY), visibility: Some((0..n).map(|i| i >= enter).collect()) }];
    if !rest.is_empty() {
        meshes.push(mesh(rest, "/Set"));
        placements.push(Placement { label: "/Set".into(), mesh: 1, local_to_world: Track::Static(DAffine3::IDENTITY), visibility: None });
    }
    let mut s = scene(&[]);
    s.frames = (0..n).map(|i| 1.0 + i as f64).collect();
    s.rig = RigInput::Api { camera, attributes };
    s.meshes = meshes;
    s.placements = placements;
    s
}

/// The step of [`reachable_interaxial`]'s scan of the interaxial.
const SCAN: f64 = 1.05;
/// Convergences tried per interaxial: `u = 1/C` from the far clipping plane
/// to the near one, geometrically.
const CONVERGENCES: usize = 24;

/// Per frame, the largest interaxial `t` of a scan upward by [`SCAN`] from
/// a hundredth of the cap before the first one for which no convergence of
/// a grid of [`CONVERGENCES`] gives a rig whose own bracket is within
/// budget: what the frame can reach, found without the solver.
fn reachable_interaxial(s: &Scene, meter: &usdstereo::solve::bracket::BracketMeter<'_>, solution: &usdstereo::solve::Solution, budgets: &[usdstereo::solve::envelope::FrameBudget]) -> Vec<f64> {
    use usdstereo::solve::{solved_input, within_budget};
    let n = solution.rigs.len();
    let authored = usdstereo::rig::build_rigs(&s.rig, &s.frames, &Default::default()).unwrap();
    let (u_far, u_near) = (1.0 / authored[0].far, 1.0 / authored[0].near);
    let grid: Vec<f64> = (0..CONVERGENCES).map(|j| u_far * (u_near / u_far).powf(j as f64 / (CONVERGENCES - 1) as f64)).collect();
    let mut reach = vec![f64::NAN; n];
    let mut t = solution.max_interaxial / 100.0;
    let mut last = 0.0;
    while reach.iter().any(|r| r.is_nan()) && t <= solution.max_interaxial * SCAN {
        let mut holds = vec![false; n];
        for &u in &grid {
            let input = solved_input(&s.rig, &authored, &vec![t; n], &vec![u; n]).unwrap();
            let rigs = usdstereo::rig::build_rigs(&input, &s.frames, &Default::default()).unwrap();
            let brackets = meter.measure(&rigs);
            for i in 0..n {
                holds[i] |= within_budget(&rigs[i], brackets[i], &budgets[i]);
            }
        }
        for i in 0..n {
            if reach[i].is_nan() && !holds[i] {
                reach[i] = last;
            }
        }
        last = t;
        t *= SCAN;
    }
    reach.iter().map(|r| if r.is_nan() { f64::INFINITY } else { *r }).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// For random shots and rigs, the solved rig's own bracket is within
    /// budget on every frame, the interaxial changes by at most the ease
    /// rate, and it is at least 90 % of what the frames can reach.
    #[test]
    fn the_solved_rig_holds_the_budget_and_the_ease(
        boxes in prop::collection::vec(((-3.0..3.0f64, -2.0..2.0f64, -60.0..-2.0f64), 0.2..2.0f64), 1..5),
        frames in 2usize..14, enter in 0usize..14, dolly in 0.0..1.5f64,
        t in 0.01..0.5f64, c in 2.0..40.0f64, rate in 0.005..0.2f64,
        pos in 0.005..0.2f64, neg in 0.005..0.3f64,
    ) {
        use usdstereo::solve::{self, bracket::{BracketMeter, BracketMode}, budget::BudgetSpec, ConvergenceTarget, SolveOptions};
        let boxes: Vec<(DVec3, f64)> = boxes.into_iter().map(|((x, y, z), h)| (DVec3::new(x, y, z), h)).collect();
        let s = rig_shot(&boxes, frames, enter, dolly, t, c);
        let rigs = usdstereo::rig::build_rigs(&s.rig, &s.frames, &Default::default()).unwrap();
        let options = SolveOptions {
            positive: Some(BudgetSpec::Metres(pos)),
            negative: Some(BudgetSpec::Metres(neg)),
            ease_rate: rate,
            max_interaxial: None,
            convergence: ConvergenceTarget::Touch,
            keep_interaxial: false,
            bracket: BracketMode::Exact,
            render_width: 1920,
            render_height: 1280,
        };
        let solution = solve::solve(&s, &rigs, &Default::default(), &[], &options).unwrap();
        let index = DetectIndex::none(&s);
        let meter = BracketMeter { scene: &s, counted: s.placements.len(), index: &index, colors: &[], mode: BracketMode::Exact, width: 64, height: 48 };
        let brackets = meter.measure(&solution.rigs);
        let budgets = solve::frame_budgets(&rigs, options.positive, options.negative, options.render_width);
        for (i, r) in solution.rigs.iter().enumerate() {
            prop_assert!(solve::within_budget(r, brackets[i], &budgets[i]), "frame {i}: {:?} with t {} C {}", brackets[i], r.interaxial, r.convergence);
        }
        let ts: Vec<f64> = solution.rigs.iter().map(|r| r.interaxial).collect();
        for w in ts.windows(2) {
            prop_assert!((w[1] - w[0]).abs() <= rate * w[0].min(w[1]) * (1.0 + 1e-6), "{} -> {}", w[0], w[1]);
        }
        // As much depth as the frames allow: per frame, the largest
        // interaxial (in steps of SCAN) below which some convergence holds
        // the budget with the rig's own bracket; the solve is within 90 %
        // of the rate-limited envelope of those, less one step.
        let reach = reachable_interaxial(&s, &meter, &solution, &budgets);
        let cap = solution.max_interaxial;
        let reach: Vec<f64> = reach.iter().map(|r| r.min(cap)).collect();
        let env = solve::envelope::rate_limited_envelope(&reach, rate);
        for (i, t) in ts.iter().enumerate() {
            prop_assert!(*t >= 0.9 * env[i] / SCAN, "frame {i}: t {t} below 90 % of the reachable envelope {} (reach {:?}, solved {:?})", env[i], reach, ts);
        }
    }
}
