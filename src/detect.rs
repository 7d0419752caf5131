//! Window-violation detection (paper eq. 2): for every frame and side,
//! `m_wv = m ∩ RF−` for every placed mesh, and `d_min`, the smallest depth of
//! any point of any non-empty `m_wv`.
//!
//! The intersection is exact: each triangle is clipped against every plane of
//! the convex `RF−` ([`crate::clip`]), and since depth is linear, the nearest
//! point of the clipped polygon is one of its vertices (new or original).
//!
//! Work is done in each placement's *local* space: the planes of `RF−` and
//! the depth function are pulled back through the placement's transform, so
//! a mesh shared by thousands of instances is never transformed or copied.
//! Culling (a placement whose bounds are outside `RF−`, a triangle whose
//! corners are all outside one plane) only skips work whose answer is known
//! to be empty; it never changes the result. [`Culling::Off`] disables it for
//! tests that prove exactly that. Big static meshes get a triangle BVH
//! ([`crate::bvh`]) queried with the same half-spaces and the placement's
//! best depth so far, which again only skips triangles that cannot matter.
//! A moving mesh's tree is refitted once per frame (shared by both sides);
//! a big mesh drawn on a frame or two (an FX cache's frame) is scanned
//! in blocks of consecutive triangles ([`scan_in_blocks`]) rather than
//! indexed.

use std::sync::Arc;

use glam::{DAffine3, DVec3};
use rayon::prelude::*;

use crate::clip::{Aabb, Clipper, HalfSpace, Tolerances};
use crate::frustum::{ConvexVolume, RivalryFrusta, Side};
use crate::rig::StereoRig;
use crate::bvh::{self, RefitBox, TriangleBvh};
use crate::scene::{Scene, Track};

/// Whether bounding-volume culling is used (it never changes the answer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Culling {
    On,
    Off,
}

/// A placement that intersects a rivalry frustum on one frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Violation {
    /// Index into [`Scene::placements`].
    pub placement: u32,
    /// The smallest depth of the placement's part inside `RF−`.
    pub d_min: f64,
}

/// One side of one frame.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SideResult {
    /// `None` when nothing is inside `RF−`.
    pub d_min: Option<f64>,
    /// Sorted by placement index.
    pub violations: Vec<Violation>,
}

/// Both sides of one frame.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameResult {
    pub time: f64,
    pub left: SideResult,
    pub right: SideResult,
}

impl FrameResult {
    pub fn side(&self, side: Side) -> &SideResult {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

/// The depth `d = -z` in rig space as an affine function of local points:
/// `d(q) = g·q + g0`.
#[derive(Clone, Copy, Debug)]
struct LinearDepth {
    g: DVec3,
    g0: f64,
}

impl LinearDepth {
    fn through(local_to_rig: &DAffine3) -> LinearDepth {
        // z_rig = row2(A)·q + b.z
        let row = local_to_rig.matrix3.row(2);
        LinearDepth { g: -row, g0: -local_to_rig.translation.z }
    }

    #[inline]
    fn at(&self, q: DVec3) -> f64 {
        self.g.dot(q) + self.g0
    }
}

/// Which end of a clipped placement's depth range to find.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthEnd {
    Nearest,
    Farthest,
}

/// The smallest depth of `mesh ∩ volume` for one placement on one frame, or
/// `None` when the intersection is empty.
pub fn placement_d_min(
    scene: &Scene,
    index: &DetectIndex<'_>,
    placement: usize,
    frame: usize,
    world_to_rig: &DAffine3,
    volume: &ConvexVolume,
    culling: Culling,
    tol: &Tolerances,
    clipper: &mut Clipper,
) -> Option<f64> {
    placement_depth_end(scene, index, placement, frame, world_to_rig, volume, DepthEnd::Nearest, f64::INFINITY, culling, tol, clipper)
}

/// The smallest ([`DepthEnd::Nearest`]) or largest ([`DepthEnd::Farthest`])
/// depth of `mesh ∩ volume` for one placement on one frame, by the same exact
/// clip; `None` when the intersection is empty or cannot beat `beat` (a
/// depth already found elsewhere: with culling, work that cannot improve on
/// it is skipped). The farthest end is the nearest of the negated depth, so
/// the BVH prunes the same way for both.
#[allow(clippy::too_many_arguments)]
pub fn placement_depth_end(
    scene: &Scene,
    index: &DetectIndex<'_>,
    placement: usize,
    frame: usize,
    world_to_rig: &DAffine3,
    volume: &ConvexVolume,
    end: DepthEnd,
    beat: f64,
    culling: Culling,
    tol: &Tolerances,
    clipper: &mut Clipper,
) -> Option<f64> {
    let p = &scene.placements[placement];
    if !p.visible(frame) {
        return None;
    }
    let mesh = &scene.meshes[p.mesh as usize];
    let local_to_rig = *world_to_rig * *p.local_to_world.at(frame);
    let planes: Vec<HalfSpace> = volume.planes.iter().map(|h| h.pulled_back(&local_to_rig)).collect();
    if culling == Culling::On && mesh.bounds.at(frame).culled_by(&planes) {
        return None;
    }
    let depth = LinearDepth::through(&local_to_rig);
    // Farthest: minimise the negated depth.
    let sign = match end {
        DepthEnd::Nearest => 1.0,
        DepthEnd::Farthest => -1.0,
    };
    let depth = LinearDepth { g: sign * depth.g, g0: sign * depth.g0 };
    // `beat` in the signed depth: only answers below it matter.
    let bound = if beat.is_finite() { sign * beat } else { f64::INFINITY };
    if culling == Culling::On && bound.is_finite() && mesh.bounds.at(frame).min_of_linear(depth.g, depth.g0) >= bound {
        return None;
    }
    let mut best = bound;
    let mut visit = |t: u32, best: &mut f64| {
        let tri = mesh.triangle(frame, t as usize, None);
        if let Some(piece) = clipper.clip_triangle(tri, &planes, tol) {
            for &q in piece {
                *best = best.min(depth.at(q));
            }
        }
    };
    match (culling, index.bvh(p.mesh), &mesh.points) {
        (Culling::On, Some(bvh), Track::Static(_)) => bvh.query(&planes, depth.g, depth.g0, &mut best, visit),
        (Culling::On, Some(bvh), Track::PerFrame(frames)) => {
            let boxes = index.boxes_on(p.mesh, frame, || bvh.refit(&frames[frame], &mesh.triangles));
            bvh.query_refitted(&boxes, &planes, depth.g, depth.g0, &mut best, visit)
        }
        (Culling::On, None, _) if mesh.triangles.len() >= bvh::MIN_TRIANGLES => {
            let blocks = index.boxes_on(p.mesh, frame, || block_boxes(mesh.points.at(frame), &mesh.triangles));
            scan_in_blocks(&blocks, mesh.triangles.len(), &planes, &depth, &mut best, visit)
        }
        _ => {
            for t in 0..mesh.triangles.len() as u32 {
                visit(t, &mut best);
            }
        }
    }
    (best < bound).then_some(sign * best)
}

/// Consecutive triangles [`scan_in_blocks`] bounds by one box.
const SCAN_BLOCK: usize = 32;

/// The boxes of consecutive blocks of [`SCAN_BLOCK`] triangles on `points`
/// (in f32, the points' own precision, so exact), for [`scan_in_blocks`].
fn block_boxes(points: &[glam::Vec3], triangles: &[[u32; 3]]) -> Vec<RefitBox> {
    let block = |tris: &[[u32; 3]]| {
        // Vec3A: one SIMD min and max per point (the points are finite,
        // Mesh's contract, so NaN handling does not matter).
        let (mut lo, mut hi) = (glam::Vec3A::INFINITY, glam::Vec3A::NEG_INFINITY);
        for t in tris {
            for &i in t {
                let p = glam::Vec3A::from(points[i as usize]);
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
        RefitBox::new(lo.into(), hi.into())
    };
    // A big mesh's boxes (an FX cache's frame, drawn once: its read and its
    // detection follow one another, frame by frame) on every thread.
    if triangles.len() >= crate::scene::PARALLEL_MIN_ITEMS {
        return triangles.par_chunks(SCAN_BLOCK).map(block).collect();
    }
    triangles.chunks(SCAN_BLOCK).map(block).collect()
}

/// Calls `visit` with every triangle of a block of [`SCAN_BLOCK`]
/// consecutive triangles whose box (`blocks`, [`block_boxes`]) is not
/// culled by `planes` and may still beat `*best`: the scan of a mesh
/// without a BVH (a frame of an FX cache, drawn once), where building a
/// tree costs more than it saves. Meshes are stored in an order where
/// consecutive triangles are near each other (a grid, a strip, a
/// simulation's output), so most blocks are culled whole; in any order the
/// result is the scan's, since a box holds its triangles (the tests of
/// [`TriangleBvh::query`], on a one-level tree). Both sides of a frame share
/// the boxes.
fn scan_in_blocks(blocks: &[RefitBox], triangles: usize, planes: &[HalfSpace], depth: &LinearDepth, best: &mut f64, mut visit: impl FnMut(u32, &mut f64)) {
    for (block, b) in blocks.iter().enumerate() {
        let bounds = b.widened();
        if bounds.culled_by(planes) || bounds.min_of_linear(depth.g, depth.g0) >= *best {
            continue;
        }
        let first = block * SCAN_BLOCK;
        for t in first..(first + SCAN_BLOCK).min(triangles) {
            visit(t as u32, best);
        }
    }
}

/// What detection keeps for a run to go faster: a triangle BVH for every
/// mesh big enough for one to pay ([`bvh::MIN_TRIANGLES`]), built the first
/// time one of its placements touches a rivalry frustum (on the first
/// frame's points of a mesh that moves, refitted per frame).
pub struct DetectIndex<'a> {
    scene: &'a Scene,
    accelerate: bool,
    bvhs: Vec<std::sync::OnceLock<Option<Arc<TriangleBvh>>>>,
    /// World boxes of placements whose mesh and transform never move, for a
    /// box-against-box test before any plane is pulled back.
    world_bounds: Vec<Option<Aabb>>,
    /// Per mesh, the frames its placements are visible on (summed): a mesh
    /// drawn on a frame or two (one frame of an FX cache) is cheaper to scan
    /// than to index.
    drawn_frames: Vec<usize>,
    /// The latest refits of moving meshes' trees and block boxes of scanned
    /// meshes, by (mesh, frame): both sides of a frame (and every call of
    /// the rig solve's brackets on it) share one instead of each making its
    /// own.
    refits: RefitCache,
}

/// (mesh, frame) and the refitted node boxes of the mesh's tree on it.
type RefitCache = std::sync::Mutex<std::collections::VecDeque<((u32, usize), std::sync::Arc<Vec<RefitBox>>)>>;

/// Refits kept per worker thread: enough for a thread's frame to find its
/// moving meshes' refits while it works on both sides.
const REFITS_PER_THREAD: usize = 4;

/// A mesh drawn on fewer placement-frames than this is scanned, not given a
/// BVH: building one costs about as much as this many scans.
const BVH_MIN_DRAWN_FRAMES: usize = 4;

impl<'a> DetectIndex<'a> {
    pub fn new(scene: &'a Scene) -> DetectIndex<'a> {
        let world_bounds = scene
            .placements
            .par_iter()
            .map(|p| match (&p.local_to_world, &scene.meshes[p.mesh as usize].bounds) {
                (Track::Static(m), Track::Static(b)) => Some(b.transformed(m)),
                _ => None,
            })
            .collect();
        let mut drawn_frames = vec![0usize; scene.meshes.len()];
        for p in &scene.placements {
            drawn_frames[p.mesh as usize] += visible_frames(scene, p);
        }
        DetectIndex { scene, accelerate: true, bvhs: (0..scene.meshes.len()).map(|_| std::sync::OnceLock::new()).collect(), world_bounds, drawn_frames, refits: RefitCache::default() }
    }

    /// The index for one placement alone (its mesh drawn by it only), for
    /// [`detect_placement`]; `tree`, when given, is its mesh's
    /// ([`tree_for_placement`], kept by a caller that detects it in blocks).
    fn of_placement(scene: &'a Scene, placement: usize, tree: Option<Option<Arc<TriangleBvh>>>) -> DetectIndex<'a> {
        let p = &scene.placements[placement];
        let mut drawn_frames = vec![0usize; scene.meshes.len()];
        drawn_frames[p.mesh as usize] = visible_frames(scene, p);
        let bvhs: Vec<_> = (0..scene.meshes.len()).map(|_| std::sync::OnceLock::new()).collect();
        if let Some(tree) = tree {
            let _ = bvhs[p.mesh as usize].set(tree);
        }
        DetectIndex { scene, accelerate: true, bvhs, world_bounds: vec![], drawn_frames, refits: RefitCache::default() }
    }

    /// No acceleration: every triangle of every candidate is clipped.
    pub fn none(scene: &'a Scene) -> DetectIndex<'a> {
        DetectIndex { accelerate: false, ..DetectIndex::new(scene) }
    }

    /// Boxes of mesh `mesh` on frame `frame` (its tree refitted to the
    /// frame's points, or the boxes of its blocks of triangles for a scan),
    /// made by `make` once while recent and shared by every query on that
    /// frame (both sides, the rig solve's brackets). A mesh has one kind of
    /// boxes in one index (it has a tree or it does not).
    fn boxes_on(&self, mesh: u32, frame: usize, make: impl FnOnce() -> Vec<RefitBox>) -> std::sync::Arc<Vec<RefitBox>> {
        let key = (mesh, frame);
        if let Some((_, boxes)) = self.refits.lock().expect("refit cache").iter().find(|(k, _)| *k == key) {
            return boxes.clone();
        }
        let boxes = std::sync::Arc::new(make());
        let mut cache = self.refits.lock().expect("refit cache");
        if !cache.iter().any(|(k, _)| *k == key) {
            cache.push_back((key, boxes.clone()));
            while cache.len() > REFITS_PER_THREAD * rayon::current_num_threads() {
                cache.pop_front();
            }
        }
        boxes
    }

    fn bvh(&self, mesh: u32) -> Option<&TriangleBvh> {
        if !self.accelerate {
            return None;
        }
        let m = &self.scene.meshes[mesh as usize];
        self.bvhs[mesh as usize].get_or_init(|| tree_for(m, self.drawn_frames[mesh as usize], !m.points.is_static())).as_deref()
    }
}

/// The frames placement `p` is visible on.
fn visible_frames(scene: &Scene, p: &crate::scene::Placement) -> usize {
    p.visibility.as_ref().map_or(scene.frames.len(), |v| v.iter().filter(|&&b| b).count())
}

/// The tree detection gives `mesh`, drawn on `drawn_frames` placement-frames
/// (none for a mesh too small or drawn too seldom for one to pay), built on
/// its first frame's points, with leaves for refits when it is `moving`.
fn tree_for(mesh: &crate::scene::Mesh, drawn_frames: usize, moving: bool) -> Option<Arc<TriangleBvh>> {
    let leaf = if moving { bvh::REFIT_LEAF_SIZE } else { bvh::LEAF_SIZE };
    (mesh.triangles.len() >= bvh::MIN_TRIANGLES && drawn_frames >= BVH_MIN_DRAWN_FRAMES).then(|| Arc::new(TriangleBvh::build(mesh.points.at(0), &mesh.triangles, leaf)))
}

/// The tree [`detect_placement_frames`] uses for placement `placement`,
/// whose mesh moves (it is refitted on every frame) and is drawn by it
/// alone: built on the mesh's points as they are now (its first frame),
/// before any block of frames is held.
pub fn tree_for_placement(scene: &Scene, placement: usize) -> Option<Arc<TriangleBvh>> {
    let p = &scene.placements[placement];
    tree_for(&scene.meshes[p.mesh as usize], visible_frames(scene, p), true)
}

/// Detection on one frame and side.
pub fn detect_side(
    scene: &Scene,
    index: &DetectIndex<'_>,
    frame: usize,
    rig: &StereoRig,
    volume: &ConvexVolume,
    culling: Culling,
    tol: &Tolerances,
) -> SideResult {
    let rf_world = (culling == Culling::On && index.accelerate).then(|| rf_world_box(rig, volume));
    SideResult::of(violations_in(scene, index, frame, &rig.world_to_rig(), volume, rf_world.as_ref(), culling, tol))
}

impl SideResult {
    /// The side whose violations are `violations` (in placement order).
    fn of(violations: Vec<Violation>) -> SideResult {
        SideResult { d_min: violations.iter().map(|v| v.d_min).reduce(f64::min), violations }
    }
}

/// RF−'s world box: a static placement whose world box misses it cannot
/// meet RF− (the box contains RF−, so the test is conservative).
fn rf_world_box(rig: &StereoRig, volume: &ConvexVolume) -> Aabb {
    let reach = 4.0 * rig.far.max(1.0);
    let faces = volume.faces_within(&Aabb { min: DVec3::splat(-reach), max: DVec3::splat(reach) });
    Aabb::from_points(faces.iter().flatten().map(|p| rig.rig_to_world.transform_point3(*p)))
}

/// Every placement's violation of `volume` on frame `frame`, in placement
/// order; placements whose static world box misses `rf_world` are skipped.
#[allow(clippy::too_many_arguments)]
fn violations_in(
    scene: &Scene,
    index: &DetectIndex<'_>,
    frame: usize,
    world_to_rig: &DAffine3,
    volume: &ConvexVolume,
    rf_world: Option<&Aabb>,
    culling: Culling,
    tol: &Tolerances,
) -> Vec<Violation> {
    let mut clipper = Clipper::default();
    let mut violations = Vec::new();
    for i in 0..scene.placements.len() {
        if let (Some(rf), Some(Some(b))) = (rf_world, index.world_bounds.get(i)) {
            if !b.overlaps(rf) {
                continue;
            }
        }
        if let Some(d) = placement_d_min(scene, index, i, frame, world_to_rig, volume, culling, tol, &mut clipper) {
            violations.push(Violation { placement: i as u32, d_min: d });
        }
    }
    violations
}

/// What detection on one frame needs of its rig whatever the placements:
/// the world → rig map and, per side, RF− and its world box. [`detect`]
/// makes them per frame; a run that detects its placements in batches as
/// they arrive makes them once ([`detect_batch`]), not for every batch.
pub struct FrameVolumes {
    world_to_rig: DAffine3,
    frusta: RivalryFrusta,
    rf_world: [Aabb; 2],
}

impl FrameVolumes {
    pub fn of(rig: &StereoRig) -> FrameVolumes {
        let frusta = rig.frusta();
        let rf_world = [rf_world_box(rig, &frusta.negative_left), rf_world_box(rig, &frusta.negative_right)];
        FrameVolumes { world_to_rig: rig.world_to_rig(), frusta, rf_world }
    }
}

/// Frame `frame`'s `[left, right]` violations (RF−'s world box culls only
/// with culling on and an accelerated index).
fn frame_violations(scene: &Scene, index: &DetectIndex<'_>, frame: usize, v: &FrameVolumes, culling: Culling, tol: &Tolerances) -> [Vec<Violation>; 2] {
    let cull = culling == Culling::On && index.accelerate;
    let side = |volume, rf_world| violations_in(scene, index, frame, &v.world_to_rig, volume, cull.then_some(rf_world), culling, tol);
    [side(&v.frusta.negative_left, &v.rf_world[0]), side(&v.frusta.negative_right, &v.rf_world[1])]
}

/// [`detect`] (culling on) with each frame's volumes made beforehand: per
/// frame, `[left, right]` violations, exactly those [`detect`] finds.
pub fn detect_batch(scene: &Scene, volumes: &[FrameVolumes], tol: &Tolerances) -> Vec<[Vec<Violation>; 2]> {
    let index = DetectIndex::new(scene);
    volumes.par_iter().enumerate().map(|(frame, v)| frame_violations(scene, &index, frame, v, Culling::On, tol)).collect()
}

/// The nearest depth of what either eye sees on frame `frame`: the smallest
/// depth of any of the first `placements` placements' parts inside either
/// eye frustum (clipping range included; the same exact clip as detection,
/// so the nearest point may be a vertex the clip creates). `None`: nothing
/// in view.
pub fn nearest_in_view(scene: &Scene, index: &DetectIndex<'_>, placements: usize, frame: usize, rig: &StereoRig) -> Option<f64> {
    depth_end_in_view(scene, index, 0..placements.min(scene.placements.len()), frame, rig, DepthEnd::Nearest)
}

/// The nearest or farthest depth of the `placements`' parts inside either
/// eye frustum on frame `frame` (clipping range included, the exact clip of
/// detection: the end may be a vertex the clip creates). `None`: none of
/// them is in view.
pub fn depth_end_in_view(scene: &Scene, index: &DetectIndex<'_>, placements: impl Iterator<Item = usize> + Clone, frame: usize, rig: &StereoRig, end: DepthEnd) -> Option<f64> {
    let world_to_rig = rig.world_to_rig();
    let frusta = rig.frusta();
    let tol = Tolerances::default();
    let mut clipper = Clipper::default();
    let mut best: Option<f64> = None;
    for eye in [frusta.left_eye, frusta.right_eye] {
        let volume = ConvexVolume { planes: eye.planes().to_vec() };
        for p in placements.clone() {
            let beat = best.unwrap_or(match end {
                DepthEnd::Nearest => f64::INFINITY,
                DepthEnd::Farthest => f64::NEG_INFINITY,
            });
            if let Some(d) = placement_depth_end(scene, index, p, frame, &world_to_rig, &volume, end, beat, Culling::On, &tol, &mut clipper) {
                best = Some(best.map_or(d, |b: f64| match end {
                    DepthEnd::Nearest => b.min(d),
                    DepthEnd::Farthest => b.max(d),
                }));
            }
        }
    }
    best
}

/// One placement's smallest depth inside RF− on every frame, `[left,
/// right]` (`None`: outside it or hidden): the `d_min` its [`Violation`]
/// has in [`detect`]'s results, found the same way. A reader that streams
/// detects a big mesh drawn once as soon as it arrives and drops its
/// geometry (`crate::shot`).
pub fn detect_placement(scene: &Scene, placement: usize, rigs: &[StereoRig], tol: &Tolerances) -> Vec<[Option<f64>; 2]> {
    placement_on_frames(&DetectIndex::of_placement(scene, placement, None), placement, 0, rigs, tol)
}

/// [`detect_placement`] on frames `frames` only, for a placement whose
/// moving mesh holds their points alone ([`crate::scene::Mesh::hold_frames`]:
/// a streamed read detects a skinned character a block of frames at a time
/// as they arrive), with `tree` from [`tree_for_placement`], kept by the
/// caller from block to block. The answers are [`detect_placement`]'s on
/// those frames.
pub fn detect_placement_frames(
    scene: &Scene,
    placement: usize,
    frames: std::ops::Range<usize>,
    tree: Option<Arc<TriangleBvh>>,
    rigs: &[StereoRig],
    tol: &Tolerances,
) -> Vec<[Option<f64>; 2]> {
    placement_on_frames(&DetectIndex::of_placement(scene, placement, Some(tree)), placement, frames.start, &rigs[frames], tol)
}

/// One placement's smallest depths on the frames of `rigs`, the first of
/// them frame index `first`.
fn placement_on_frames(index: &DetectIndex<'_>, placement: usize, first: usize, rigs: &[StereoRig], tol: &Tolerances) -> Vec<[Option<f64>; 2]> {
    let scene = index.scene;
    let p = &scene.placements[placement];
    rigs.par_iter()
        .enumerate()
        .map(|(k, rig)| {
            let frame = first + k;
            if !p.visible(frame) {
                return [None, None];
            }
            let frusta = rig.frusta();
            let world_to_rig = rig.world_to_rig();
            let mut clipper = Clipper::default();
            [&frusta.negative_left, &frusta.negative_right]
                .map(|volume| placement_d_min(scene, index, placement, frame, &world_to_rig, volume, Culling::On, tol, &mut clipper))
        })
        .collect()
}

/// Detection on every frame (in parallel over frames).
pub fn detect(scene: &Scene, rigs: &[StereoRig], culling: Culling, tol: &Tolerances) -> Vec<FrameResult> {
    detect_with_progress(scene, rigs, culling, tol, &|| {})
}

/// [`detect`], calling `frame_done` as each frame finishes (from any thread).
pub fn detect_with_progress(scene: &Scene, rigs: &[StereoRig], culling: Culling, tol: &Tolerances, frame_done: &(dyn Fn() + Sync)) -> Vec<FrameResult> {
    let index = match culling {
        Culling::On => DetectIndex::new(scene),
        Culling::Off => DetectIndex::none(scene),
    };
    rigs.par_iter()
        .enumerate()
        .map(|(frame, rig)| {
            let [left, right] = frame_violations(scene, &index, frame, &FrameVolumes::of(rig), culling, tol);
            frame_done();
            FrameResult { time: rig.time, left: SideResult::of(left), right: SideResult::of(right) }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frustum::PinholeCamera;
    use crate::scene::*;
    use glam::Vec3;

    fn rig() -> StereoRig {
        // 36 mm aperture, 18 mm focal: half-width slope 1. t = 0.2, C = 10.
        crate::rig::test_rig(
            PinholeCamera::centred(18.0, 36.0, 24.0, 0.5, 1000.0),
            0.2,
            10.0,
        )
    }

    fn scene_with(triangles: Vec<[Vec3; 3]>, placements: Vec<DAffine3>) -> Scene {
        let points: Vec<Vec3> = triangles.iter().flatten().copied().collect();
        let tris = (0..triangles.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect();
        test_scene(Mesh::from_triangles("/m".into(), Track::Static(points), tris).unwrap(), placements)
    }

    #[test]
    fn a_big_meshs_block_boxes_are_those_of_its_blocks() {
        // Past PARALLEL_MIN_ITEMS triangles the boxes are made on every
        // thread: each is still its block's, in order (a partial block last).
        let n = crate::scene::PARALLEL_MIN_ITEMS + 7;
        let points: Vec<Vec3> = (0..n + 2).map(|i| Vec3::new(i as f32, (i % 5) as f32, -(i as f32))).collect();
        let tris: Vec<[u32; 3]> = (0..n as u32).map(|i| [i, i + 2, i + 1]).collect();
        let boxes = block_boxes(&points, &tris);
        assert_eq!(boxes.len(), n.div_ceil(SCAN_BLOCK));
        for (k, b) in boxes.iter().enumerate() {
            let (first, last) = (k * SCAN_BLOCK, ((k + 1) * SCAN_BLOCK).min(n) - 1);
            // Block k's triangles use points first ..= last + 2.
            let ys = (first..=last + 2).map(|i| (i % 5) as f32);
            let expected = RefitBox::new(
                Vec3::new(first as f32, ys.clone().fold(f32::INFINITY, f32::min), -((last + 2) as f32)),
                Vec3::new((last + 2) as f32, ys.fold(f32::NEG_INFINITY, f32::max), -(first as f32)),
            );
            assert_eq!(*b, expected, "block {k}");
        }
    }

    #[test]
    fn d_min_from_a_new_vertex_on_the_wedge_boundary() {
        // The left wedge at depth d spans x in [-0.1 - 0.99 d, 0.1 - 1.01 d]
        // (eyes at ∓0.1, slopes -1 ± 0.01). A horizontal triangle at y = 0
        // from depth 2 to 8 whose near corner is far to the left (outside the
        // left eye's view) and whose other corners are inside F_R: the
        // nearest point in the wedge is where its near edge crosses the left
        // eye's left plane, a new vertex.
        let a = Vec3::new(-10.0, 0.0, -2.0); // outside F_L (x < -0.1 - 1.98)
        let b = Vec3::new(0.0, 0.0, -2.0); // inside both eyes
        let c = Vec3::new(0.0, 0.0, -8.0);
        let scene = scene_with(vec![[a, b, c]], vec![DAffine3::IDENTITY]);
        let r = rig();
        let frusta = r.frusta();
        let left = detect_side(&scene, &DetectIndex::none(&scene), 0, &r, &frusta.negative_left, Culling::On, &Tolerances::default());
        // The near edge y=0, z=-2 from x=-10 to 0 lies entirely at depth 2 and
        // crosses the wedge (x in [-2.08, -1.92]): d_min = 2 exactly, and no
        // original vertex is inside.
        assert_eq!(left.violations.len(), 1);
        assert!((left.d_min.unwrap() - 2.0).abs() < 1e-12);
        let right = detect_side(&scene, &DetectIndex::none(&scene), 0, &r, &frusta.negative_right, Culling::On, &Tolerances::default());
        assert_eq!(right.d_min, None);
    }

    #[test]
    fn d_min_on_a_slanted_edge_is_interpolated() {
        // A triangle whose edge a-c runs from depth 1 (x = -5, outside) to
        // depth 9 (x = -5, inside the wedge at d = 9? the wedge at 9 spans
        // [-9.01, -8.99]: no). Build it so the edge crosses the wedge's outer
        // plane x = -0.1 - 0.99 d at a depth we can compute: the edge
        // x = -3 (constant), z from -1 to -9: it enters F_L where
        // -3 >= -0.1 - 0.99 d, i.e. d >= 2.9/0.99, and leaves the wedge where
        // -3 > 0.1 - 1.01 d, i.e. d > 3.1/1.01.
        let a = Vec3::new(-3.0, -0.01, -1.0);
        let b = Vec3::new(-3.0, 0.01, -1.0);
        let c = Vec3::new(-3.0, 0.0, -9.0);
        let scene = scene_with(vec![[a, b, c]], vec![DAffine3::IDENTITY]);
        let r = rig();
        let frusta = r.frusta();
        let left = detect_side(&scene, &DetectIndex::none(&scene), 0, &r, &frusta.negative_left, Culling::On, &Tolerances::default());
        assert!((left.d_min.unwrap() - 2.9 / 0.99).abs() < 1e-9, "{:?}", left.d_min);
    }

    /// One triangle drawn by 40 instances, scaled, turned and spread from
    /// the left of the frame into it.
    fn forty_instances_scene() -> Scene {
        let tri = [Vec3::new(-0.5, -0.5, 0.0), Vec3::new(0.5, -0.5, 0.0), Vec3::new(0.0, 0.5, 0.0)];
        let placements: Vec<DAffine3> = (0..40)
            .map(|i| DAffine3::from_scale_rotation_translation(DVec3::splat(0.3), glam::DQuat::from_rotation_y(i as f64), DVec3::new(-4.0 + 0.2 * i as f64, 0.0, -1.0 - 0.25 * i as f64)))
            .collect();
        scene_with(vec![tri], placements)
    }

    #[test]
    fn instances_are_tested_in_their_own_space_and_culling_changes_nothing() {
        let scene = forty_instances_scene();
        let r = rig();
        let tol = Tolerances::default();
        let on = detect(&scene, std::slice::from_ref(&r), Culling::On, &tol);
        let off = detect(&scene, std::slice::from_ref(&r), Culling::Off, &tol);
        assert_eq!(on, off);
        assert!(!on[0].left.violations.is_empty());
    }

    /// A moving mesh of 2 x 20 x 20 triangles (above bvh::MIN_TRIANGLES, so
    /// its tree is refitted per frame) sweeping through the left wedge.
    fn moving_grid_scene() -> Scene {
        let grid = |shift: f32| -> Vec<Vec3> {
            (0..=20).flat_map(|i| (0..=20).map(move |j| Vec3::new(-6.0 + 0.3 * i as f32 + shift, -1.0 + 0.1 * j as f32, -2.0 - 0.25 * i as f32))).collect()
        };
        let mut tris = Vec::new();
        for i in 0..20u32 {
            for j in 0..20u32 {
                let a = i * 21 + j;
                tris.push([a, a + 21, a + 1]);
                tris.push([a + 1, a + 21, a + 22]);
            }
        }
        let frames = vec![grid(0.0), grid(1.5), grid(3.0)];
        let mut scene = test_scene(Mesh::from_triangles("/m".into(), Track::per_frame(frames), tris).unwrap(), vec![DAffine3::IDENTITY]);
        scene.frames = vec![1.0, 2.0, 3.0];
        scene
    }

    #[test]
    fn a_moving_mesh_refits_its_tree_and_finds_what_a_scan_finds() {
        let scene = moving_grid_scene();
        let rigs = vec![rig(); 3];
        let tol = Tolerances::default();
        let on = detect(&scene, &rigs, Culling::On, &tol);
        let off = detect(&scene, &rigs, Culling::Off, &tol);
        assert_eq!(on, off);
        let left: Vec<Option<f64>> = on.iter().map(|r| r.left.d_min).collect();
        assert!(left.iter().all(Option::is_some), "the grid crosses the left wedge on every frame: {left:?}");
        assert_ne!(left[0], left[2], "the grid moved");
    }

    #[test]
    fn a_batch_detected_with_each_frames_volumes_made_once_finds_what_detect_finds() {
        // The 40 instances, on three frames whose rigs differ (the volumes
        // of a frame are made once and shared by its batches).
        let mut scene = forty_instances_scene();
        scene.frames = vec![1.0, 2.0, 3.0];
        let rigs: Vec<StereoRig> = [0.1, 0.2, 0.4]
            .iter()
            .map(|&t| crate::rig::test_rig(PinholeCamera::centred(18.0, 36.0, 24.0, 0.5, 1000.0), t, 10.0))
            .collect();
        let tol = Tolerances::default();
        let whole = detect(&scene, &rigs, Culling::On, &tol);
        let volumes: Vec<FrameVolumes> = rigs.iter().map(FrameVolumes::of).collect();
        let batch = detect_batch(&scene, &volumes, &tol);
        for (r, b) in whole.iter().zip(&batch) {
            assert_eq!([r.left.violations.clone(), r.right.violations.clone()], *b);
        }
        assert!(whole.iter().all(|r| !r.left.violations.is_empty()), "{whole:?}");
        assert_ne!(whole[0].left.violations, whole[2].left.violations, "the interaxial changes what violates");
    }

    #[test]
    fn one_placement_detected_alone_gives_its_violations() {
        let scene = moving_grid_scene();
        let rigs = vec![rig(); 3];
        let tol = Tolerances::default();
        let whole = detect(&scene, &rigs, Culling::Off, &tol);
        let alone = detect_placement(&scene, 0, &rigs, &tol);
        for (r, d) in whole.iter().zip(&alone) {
            assert_eq!([r.left.d_min, r.right.d_min], *d);
        }
    }
}
