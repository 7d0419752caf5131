//! The scene as the tool sees it: what the bridge reads from a composed stage.
//!
//! # Mesh data contract
//!
//! * A [`Mesh`] is geometry in its **own local space**: `f32` points as USD
//!   stores them and triangles as `u32` index triples into those points. Every
//!   index is `< points.len()` (checked once, when the mesh is built from USD
//!   topology by [`Mesh::from_polygons`]; nothing downstream checks again).
//!   Polygons are fan-triangulated; `leftHanded` meshes are re-wound so every
//!   triangle is counter-clockwise seen from its front. Hole faces are dropped.
//! * Topology never changes over the frame range; points may
//!   ([`PointsTrack::PerFrame`], one array per frame, all the same length).
//!   A prim whose topology does change (an FX cache) arrives as several
//!   meshes, each drawn by a placement visible only on its own frames.
//!   While a streamed read detects a moving mesh block by block
//!   ([`Mesh::hold_frames`]), it holds the points of those frames only;
//!   the others read as no points and empty bounds.
//! * Meshes are what a renderer draws (python_bridge/PROTOCOL.md): skinned
//!   poses from UsdSkel, curves and points as closed meshes holding their
//!   round tubes and spheres, NURBS as control hulls.
//! * A mesh is drawn by one or more [`Placement`]s: a label (the prim path a
//!   person recognises, `"/World/Trees[17]"` for a point-instancer instance), a
//!   local-to-world transform per frame and a visibility per frame. Instancing
//!   is placements sharing a mesh; geometry is never copied per instance.
//! * Only geometry the tool must consider is here: visible at least on one
//!   frame, purpose `default` or `render`, and not the tool's own output.

use std::sync::Arc;

use glam::{DAffine3, DVec3, Vec3};
use rayon::prelude::*;

use crate::clip::Aabb;

/// The up axis of a stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum UpAxis {
    Y,
    Z,
}

impl UpAxis {
    pub fn token(self) -> &'static str {
        match self {
            UpAxis::Y => "Y",
            UpAxis::Z => "Z",
        }
    }

    /// The world up vector.
    pub fn vector(self) -> DVec3 {
        match self {
            UpAxis::Y => DVec3::Y,
            UpAxis::Z => DVec3::Z,
        }
    }
}

/// Stage-level metadata that the output layers carry over.
#[derive(Clone, Debug, PartialEq)]
pub struct StageInfo {
    /// The stage file as the user named it.
    pub path: std::path::PathBuf,
    pub up_axis: UpAxis,
    pub meters_per_unit: f64,
    pub start_time_code: f64,
    pub end_time_code: f64,
    pub time_codes_per_second: f64,
    pub frames_per_second: f64,
    /// The shot's `defaultPrim` (a root prim's name), when it names one that
    /// exists; every layer the tool writes names it too.
    pub default_prim: Option<String>,
    /// What did not compose (looks, payloads, sublayers), sorted by what it
    /// can hide; empty for a shot that composed cleanly.
    pub composition: crate::composition::Composition,
}

/// A time code as people write it: `1001` for whole frames, `1001.5`
/// otherwise (every message, file name and report names frames this way).
pub fn fmt_frame(f: f64) -> String {
    if f.fract() == 0.0 && f.abs() < 1e15 { format!("{}", f as i64) } else { format!("{f}") }
}

/// Where a set prim's bounds come from (the bridge's `world_bounds` `kinds`;
/// the city keeps out of them, `crate::city::keepout`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoundsKind {
    /// A gprim (through references and native instancing).
    Gprim,
    /// One instance of a point instancer.
    Instance,
    /// A UsdSkel root: its skinned extent on each frame.
    Skel,
    /// A prim named by `--keep-out`: never treated as flat ground.
    KeepOut,
}

/// One prim's world-aligned bounds: each distinct box it has over the
/// frames it is visible on.
#[derive(Clone, Debug, PartialEq)]
pub struct PrimBounds {
    pub path: String,
    pub kind: BoundsKind,
    pub boxes: Vec<Aabb>,
}

/// A value that is either the same on every frame or given per frame.
///
/// The frames are shared, not copied, when a track is cloned: the meshes
/// of an animated asset are placed by one transform track, which the
/// bridge sends once (python_bridge/PROTOCOL.md, `placements`).
#[derive(Clone, Debug, PartialEq)]
pub enum Track<T> {
    Static(T),
    PerFrame(Arc<[T]>),
}

impl<T> Track<T> {
    /// A track of `frames`, one value per frame.
    pub fn per_frame(frames: Vec<T>) -> Track<T> {
        Track::PerFrame(frames.into())
    }

    /// The value on frame index `i`.
    #[inline]
    pub fn at(&self, i: usize) -> &T {
        match self {
            Track::Static(v) => v,
            Track::PerFrame(v) => &v[i],
        }
    }

    pub fn is_static(&self) -> bool {
        matches!(self, Track::Static(_))
    }
}

/// Points of a mesh over the frame range.
pub type PointsTrack = Track<Vec<Vec3>>;

/// Geometry in its own local space (see the module docs for the contract).
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    /// The prim that authored this geometry (inside a prototype for instances).
    pub source: String,
    pub points: PointsTrack,
    pub triangles: Vec<[u32; 3]>,
    /// Local bounds per frame of `points` (static when the points are).
    pub bounds: Track<Aabb>,
}

/// Why USD topology could not be turned into a [`Mesh`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TopologyError {
    #[error("faceVertexCounts sum to {sum} but faceVertexIndices has {len} entries")]
    CountMismatch { sum: i64, len: usize },
    #[error("faceVertexCounts[{face}] = {count}: face {face} has {count} vertices (a face needs at least 3)")]
    ShortFace { face: usize, count: i32 },
    #[error("faceVertexIndices[{at}] = {index} is outside the {points} points")]
    IndexOutOfRange { at: usize, index: i64, points: usize },
    #[error("points has {got} entries on frame {frame} but {expected} on the first frame (animated topology is not supported)")]
    PointCountChanged { frame: f64, got: usize, expected: usize },
    #[error("points contain a NaN or infinite coordinate")]
    NonFinitePoint,
}

impl Mesh {
    /// Builds a mesh from USD polygon topology, validating it.
    ///
    /// `holes` are face indices to drop (`holeIndices`). `left_handed` flips
    /// the winding of every triangle.
    pub fn from_polygons(
        source: String,
        points: PointsTrack,
        counts: &[i32],
        indices: &[i32],
        holes: &[i32],
        left_handed: bool,
    ) -> Result<Mesh, TopologyError> {
        let n_points = points.at(0).len();
        // Every count is checked before any face is sliced: a negative count
        // can make the sum match while a face runs past the indices.
        if let Some((face, &count)) = counts.iter().enumerate().find(|(_, &c)| c < 3) {
            return Err(TopologyError::ShortFace { face, count });
        }
        let sum: i64 = counts.iter().map(|&c| c as i64).sum();
        if sum != indices.len() as i64 {
            return Err(TopologyError::CountMismatch { sum, len: indices.len() });
        }
        if holes.is_empty() && indices.len() == 3 * counts.len() {
            // Every face a triangle (counts are >= 3 and sum to 3 per face),
            // none a hole: an FX cache's frame, a triangulated mesh.
            return Mesh::from_triangle_indices(source, points, indices, left_handed);
        }
        check_indices(indices, n_points)?;
        let mut is_hole = vec![false; counts.len()];
        for &h in holes {
            if h >= 0 && (h as usize) < counts.len() {
                is_hole[h as usize] = true;
            }
        }
        // Exactly the triangles kept: a mesh of many small meshes is mostly
        // these arrays, and `indices.len()` would reserve twice a quad mesh's.
        let kept: usize = counts.iter().zip(&is_hole).filter(|(_, &hole)| !hole).map(|(&c, _)| c as usize - 2).sum();
        let mut triangles = Vec::with_capacity(kept);
        let mut start = 0usize;
        for (face, &count) in counts.iter().enumerate() {
            let c = count as usize;
            if !is_hole[face] {
                let f = &indices[start..start + c];
                for j in 1..c - 1 {
                    let (a, b, d) = (f[0] as u32, f[j] as u32, f[j + 1] as u32);
                    triangles.push(if left_handed { [a, d, b] } else { [a, b, d] });
                }
            }
            start += c;
        }
        Mesh::from_triangles(source, points, triangles)
    }

    /// Builds a mesh whose faces are all triangles from their corners alone
    /// (`faceVertexCounts` all 3, which the bridge leaves out of a big
    /// triangle mesh: PROTOCOL.md), validating the indices. `indices.len()`
    /// is a multiple of 3 (the caller's check); `left_handed` flips the
    /// winding.
    pub fn from_triangle_indices(source: String, points: PointsTrack, indices: &[i32], left_handed: bool) -> Result<Mesh, TopologyError> {
        check_indices(indices, points.at(0).len())?;
        // Indices are checked non-negative, so their bits are the u32
        // indices: one copy of the bytes.
        let faces: &[[u32; 3]] = bytemuck::cast_slice(&indices[..indices.len() / 3 * 3]);
        let wound = |&[a, b, c]: &[u32; 3]| if left_handed { [a, c, b] } else { [a, b, c] };
        let triangles = if faces.len() >= PARALLEL_MIN_ITEMS { faces.par_iter().map(wound).collect() } else { faces.iter().map(wound).collect() };
        Mesh::from_triangles(source, points, triangles)
    }

    /// Builds a mesh from triangles whose indices the caller guarantees.
    pub fn from_triangles(source: String, points: PointsTrack, triangles: Vec<[u32; 3]>) -> Result<Mesh, TopologyError> {
        let bounds = track_bounds(&points)?;
        Ok(Mesh { source, points, triangles, bounds })
    }

    /// Gives the mesh per-frame points (one array per frame, each as long
    /// as the points it has): a moving mesh whose frames arrived after its
    /// topology (the bridge streams a skinned character's).
    pub fn move_points(&mut self, frames: Vec<Vec<Vec3>>) -> Result<(), TopologyError> {
        let expected = self.points.at(0).len();
        if let Some((i, f)) = frames.iter().enumerate().find(|(_, f)| f.len() != expected) {
            return Err(TopologyError::PointCountChanged { frame: i as f64, got: f.len(), expected });
        }
        let points = Track::per_frame(frames);
        self.bounds = track_bounds(&points)?;
        self.points = points;
        Ok(())
    }

    /// Holds frames `first .. first + frames.len()` of a moving mesh's
    /// points out of `n_frames` (checked by [`frames_bounds`], which gave
    /// `bounds`), and no other frame's: a streamed read detects a
    /// character's frames a block at a time as they arrive and keeps none
    /// ([`crate::shot`]). Frames outside the block have no points and empty
    /// bounds, so they meet nothing.
    pub fn hold_frames(&mut self, n_frames: usize, first: usize, frames: Vec<Vec<Vec3>>, bounds: Vec<Aabb>) {
        debug_assert!(first + frames.len() <= n_frames && bounds.len() == frames.len());
        let mut held: Vec<Vec<Vec3>> = (0..n_frames).map(|_| Vec::new()).collect();
        let mut boxes = vec![Aabb::EMPTY; n_frames];
        for (k, (points, b)) in frames.into_iter().zip(bounds).enumerate() {
            held[first + k] = points;
            boxes[first + k] = b;
        }
        self.points = Track::per_frame(held);
        self.bounds = Track::per_frame(boxes);
    }

    /// A mesh with no geometry and no source: it meets nothing (what
    /// [`Mesh::drop_geometry`] leaves, but for the source).
    pub fn empty() -> Mesh {
        Mesh { source: String::new(), points: Track::Static(vec![]), triangles: vec![], bounds: Track::Static(Aabb::EMPTY) }
    }

    /// Drops the geometry of a mesh whose placements are done with it (a
    /// streamed read detected on it): no points, no triangles, empty
    /// bounds, so it meets nothing afterwards.
    pub fn drop_geometry(&mut self) {
        self.take_geometry();
    }

    /// Moves the geometry out into a mesh of its own (with no source),
    /// leaving this one as [`Mesh::drop_geometry`] leaves it.
    pub fn take_geometry(&mut self) -> Mesh {
        let source = std::mem::take(&mut self.source);
        let geometry = std::mem::replace(self, Mesh::empty());
        self.source = source;
        geometry
    }

    /// The triangle `t` on frame `frame`, widened to f64 and mapped by `map`.
    #[inline]
    pub fn triangle(&self, frame: usize, t: usize, map: Option<&DAffine3>) -> [DVec3; 3] {
        let pts = self.points.at(frame);
        let [a, b, c] = self.triangles[t];
        let f = |i: u32| {
            let p = pts[i as usize].as_dvec3();
            match map {
                Some(m) => m.transform_point3(p),
                None => p,
            }
        };
        [f(a), f(b), f(c)]
    }
}

/// Refuses an index outside the `n_points` points (or negative).
fn check_indices(indices: &[i32], n_points: usize) -> Result<(), TopologyError> {
    // The largest index as unsigned (a negative one is huge): one pass the
    // compiler vectorises; the first bad index is looked for only when there
    // is one.
    let largest = |indices: &[i32]| indices.iter().fold(0u32, |m, &i| m.max(i as u32));
    let largest = if indices.len() >= PARALLEL_MIN_ITEMS {
        indices.par_chunks(PARALLEL_MIN_ITEMS / 4).map(largest).max().unwrap_or(0)
    } else {
        largest(indices)
    };
    if !indices.is_empty() && largest as usize >= n_points {
        let (at, &index) = indices.iter().enumerate().find(|(_, &i)| i < 0 || i as usize >= n_points).expect("an index is out of range");
        return Err(TopologyError::IndexOutOfRange { at, index: index as i64, points: n_points });
    }
    Ok(())
}

/// Arrays at least this long (points, corner indices, triangles) are
/// checked and bounded on every thread: a big mesh drawn once (an FX
/// cache's frame) is read, checked and detected frame after frame on the
/// tool's one reading thread, which would otherwise be the run's
/// bottleneck while the other cores wait.
pub const PARALLEL_MIN_ITEMS: usize = 1 << 16;

/// The local bounds of `points`, refusing a NaN or infinite coordinate.
fn points_bounds(points: &[Vec3]) -> Result<Aabb, TopologyError> {
    if points.len() >= PARALLEL_MIN_ITEMS {
        return points.par_chunks(PARALLEL_MIN_ITEMS / 4).map(points_bounds_serial).try_reduce(|| Aabb::EMPTY, |a, b| Ok(a.union(&b)));
    }
    points_bounds_serial(points)
}

/// [`points_bounds`] on one thread.
fn points_bounds_serial(points: &[Vec3]) -> Result<Aabb, TopologyError> {
    // In f32 (min and max of f32 values are exact), one pass of SIMD min,
    // max and a sum of p - p per point, widened once: p - p is 0 for a
    // finite coordinate and NaN for an infinite or NaN one, and a NaN stays
    // in the sum, so the sum is finite exactly when every point is (a NaN
    // would be lost by min and max alone).
    let (mut lo, mut hi, mut finite) = (glam::Vec3A::INFINITY, glam::Vec3A::NEG_INFINITY, glam::Vec3A::ZERO);
    for &p in points {
        let p = glam::Vec3A::from(p);
        lo = lo.min(p);
        hi = hi.max(p);
        finite += p - p;
    }
    if !finite.is_finite() {
        return Err(TopologyError::NonFinitePoint);
    }
    Ok(if points.is_empty() { Aabb::EMPTY } else { Aabb { min: Vec3::from(lo).as_dvec3(), max: Vec3::from(hi).as_dvec3() } })
}

/// The local bounds of consecutive frames of a moving mesh's points, the
/// first of them frame index `first`, refusing a frame whose point count
/// is not `expected` and non-finite points (in parallel over frames).
pub fn frames_bounds(frames: &[Vec<Vec3>], first: usize, expected: usize) -> Result<Vec<Aabb>, TopologyError> {
    if let Some((i, f)) = frames.iter().enumerate().find(|(_, f)| f.len() != expected) {
        return Err(TopologyError::PointCountChanged { frame: (first + i) as f64, got: f.len(), expected });
    }
    frames.par_iter().map(|p| points_bounds(p)).collect()
}

/// Local bounds of every frame of `points`, refusing non-finite points and
/// a point count that changes.
fn track_bounds(points: &PointsTrack) -> Result<Track<Aabb>, TopologyError> {
    match points {
        Track::Static(p) => Ok(Track::Static(points_bounds(p)?)),
        Track::PerFrame(frames) => Ok(Track::per_frame(frames_bounds(frames, 0, frames[0].len())?)),
    }
}

/// One drawn copy of a mesh.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// The prim path a person recognises (instance proxy path, or
    /// `"<pointInstancer>[<index>]"`).
    pub label: String,
    pub mesh: u32,
    pub local_to_world: Track<DAffine3>,
    /// `None`: visible on every frame.
    pub visibility: Option<Vec<bool>>,
}

impl Placement {
    #[inline]
    pub fn visible(&self, frame: usize) -> bool {
        self.visibility.as_ref().is_none_or(|v| v[frame])
    }
}

/// The per-frame samples of one USD camera, as read.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct CameraSamples {
    pub path: String,
    /// `projection` token per frame (`perspective` or `orthographic`).
    pub projection: Vec<String>,
    pub local_to_world: Vec<DAffine3>,
    pub focal_length: Vec<f64>,
    pub horizontal_aperture: Vec<f64>,
    pub vertical_aperture: Vec<f64>,
    pub horizontal_aperture_offset: Vec<f64>,
    pub vertical_aperture_offset: Vec<f64>,
    pub near: Vec<f64>,
    pub far: Vec<f64>,
}

/// The `stereo:*` attributes of a prim, read by name. `None` = not authored
/// (and no schema fallback known to the stage).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct StereoAttributes {
    /// The prim they were read from.
    pub path: String,
    pub interaxial: Option<Vec<f64>>,
    pub convergence_distance: Option<Vec<f64>>,
    pub convergence_mode: Option<String>,
    pub screen_width: Option<Vec<f64>>,
    pub max_positive_parallax: Option<Vec<f64>>,
    pub max_negative_parallax: Option<Vec<f64>>,
    pub pivot: Option<String>,
}

/// How the shot gives its stereo camera.
#[derive(Clone, Debug, PartialEq)]
pub enum RigInput {
    /// A camera with the `stereo:*` attributes (StereoCameraAPI).
    Api { camera: CameraSamples, attributes: StereoAttributes },
    /// Two cameras with `stereoRole` left and right under a common parent,
    /// whose screen attributes (if authored) are in `attributes`.
    Pair {
        parent: String,
        parent_to_world: Vec<DAffine3>,
        left: CameraSamples,
        right: CameraSamples,
        attributes: StereoAttributes,
    },
}

impl RigInput {
    /// The prim the output lives under (the rig camera, or the pair's parent).
    pub fn anchor_path(&self) -> &str {
        match self {
            RigInput::Api { camera, .. } => &camera.path,
            RigInput::Pair { parent, .. } => parent,
        }
    }
}

/// Everything read from a stage for one run.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub stage: StageInfo,
    /// The time codes of the frames, in order.
    pub frames: Vec<f64>,
    pub rig: RigInput,
    pub meshes: Vec<Mesh>,
    pub placements: Vec<Placement>,
}

impl Scene {
    pub fn triangle_count(&self) -> usize {
        self.meshes.iter().map(|m| m.triangles.len()).sum()
    }

    /// Triangles drawn, counting every placement (what an expanded copy of
    /// the instancing would hold).
    pub fn placed_triangle_count(&self) -> usize {
        self.placements.iter().map(|p| self.meshes[p.mesh as usize].triangles.len()).sum()
    }
}

/// A one-frame scene of `mesh` drawn by `placements` (static, always
/// visible), for tests.
#[cfg(test)]
pub(crate) fn test_scene(mesh: Mesh, placements: Vec<DAffine3>) -> Scene {
    Scene {
        stage: StageInfo {
            path: "t.usda".into(),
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
        meshes: vec![mesh],
        placements: placements
            .into_iter()
            .enumerate()
            .map(|(i, m)| Placement { label: format!("/p{i}"), mesh: 0, local_to_world: Track::Static(m), visibility: None })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad_points() -> PointsTrack {
        Track::Static(vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y, Vec3::splat(2.0)])
    }

    #[test]
    fn fan_triangulation_and_holes() {
        let m = Mesh::from_polygons("/m".into(), quad_points(), &[4, 3], &[0, 1, 2, 3, 0, 2, 4], &[1], false).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let m = Mesh::from_polygons("/m".into(), quad_points(), &[4], &[0, 1, 2, 3], &[], true).unwrap();
        assert_eq!(m.triangles, vec![[0, 2, 1], [0, 3, 2]]);
    }

    #[test]
    fn triangle_only_meshes_keep_their_triangles_and_winding() {
        let m = Mesh::from_polygons("/m".into(), quad_points(), &[3, 3], &[0, 1, 2, 0, 2, 3], &[], false).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        let m = Mesh::from_polygons("/m".into(), quad_points(), &[3, 3], &[0, 1, 2, 0, 2, 3], &[], true).unwrap();
        assert_eq!(m.triangles, vec![[0, 2, 1], [0, 3, 2]]);
        let m = Mesh::from_polygons("/m".into(), quad_points(), &[3, 3], &[0, 1, 2, 0, 2, 3], &[0], false).unwrap();
        assert_eq!(m.triangles, vec![[0, 2, 3]]);
        let e = Mesh::from_polygons("/m".into(), quad_points(), &[3, 3], &[0, 1, 2, 0, 5, 9], &[], false).unwrap_err();
        assert_eq!(e, TopologyError::IndexOutOfRange { at: 4, index: 5, points: 5 });
        let m = Mesh::from_polygons("/m".into(), quad_points(), &[], &[], &[], false).unwrap();
        assert!(m.triangles.is_empty());
    }

    #[test]
    fn triangles_take_exactly_their_room() {
        // A quad (2 triangles) and a pentagon (3), the quad a hole: 3 kept.
        let m = Mesh::from_polygons("/m".into(), quad_points(), &[4, 5], &[0, 1, 2, 3, 0, 1, 2, 3, 4], &[0], false).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 3, 4]]);
        assert_eq!(m.triangles.capacity(), 3);
    }

    #[test]
    fn bad_topology_is_refused() {
        let e = Mesh::from_polygons("/m".into(), quad_points(), &[4], &[0, 1, 2, 7], &[], false).unwrap_err();
        assert_eq!(e, TopologyError::IndexOutOfRange { at: 3, index: 7, points: 5 });
        let e = Mesh::from_polygons("/m".into(), quad_points(), &[3], &[0, -1, 2], &[], false).unwrap_err();
        assert!(matches!(e, TopologyError::IndexOutOfRange { index: -1, .. }));
        let e = Mesh::from_polygons("/m".into(), quad_points(), &[4], &[0, 1, 2], &[], false).unwrap_err();
        assert_eq!(e, TopologyError::CountMismatch { sum: 4, len: 3 });
        let e = Mesh::from_polygons("/m".into(), quad_points(), &[2, 2], &[0, 1, 2, 3], &[], false).unwrap_err();
        assert_eq!(e, TopologyError::ShortFace { face: 0, count: 2 });
        // [10, -4] sums to the 6 indices, but face 0 would run past them.
        let e = Mesh::from_polygons("/m".into(), quad_points(), &[10, -4], &[0, 1, 2, 3, 4, 0], &[], false).unwrap_err();
        assert_eq!(e, TopologyError::ShortFace { face: 1, count: -4 });
    }

    #[test]
    fn big_meshes_are_checked_and_bounded_on_every_thread_as_on_one() {
        // Past PARALLEL_MIN_ITEMS, in chunks on every thread: the same
        // bounds and the same refusals, the bad value in the last chunk.
        let n = PARALLEL_MIN_ITEMS + 5;
        let points: Vec<Vec3> = (0..n).map(|i| Vec3::new(i as f32, -0.5 * i as f32, (i % 7) as f32)).collect();
        let b = points_bounds(&points).unwrap();
        assert_eq!(b, points_bounds_serial(&points).unwrap());
        assert_eq!((b.min, b.max), (DVec3::new(0.0, -0.5 * (n - 1) as f64, 0.0), DVec3::new((n - 1) as f64, 0.0, 6.0)));
        let mut bad = points.clone();
        bad[n - 1].y = f32::NAN;
        assert_eq!(points_bounds(&bad).unwrap_err(), TopologyError::NonFinitePoint);
        // Triangles (i, i + 1, i + 2) over the points, three corners each.
        let indices: Vec<i32> = (0..n as i32 - 2).flat_map(|i| [i, i + 1, i + 2]).collect();
        let m = Mesh::from_triangle_indices("/big".into(), Track::Static(points.clone()), &indices, true).unwrap();
        assert_eq!((m.triangles.len(), m.triangles[0], m.triangles[n - 3]), (n - 2, [0, 2, 1], [n as u32 - 3, n as u32 - 1, n as u32 - 2]));
        let mut bad = indices.clone();
        *bad.last_mut().unwrap() = n as i32;
        let e = Mesh::from_triangle_indices("/big".into(), Track::Static(points), &bad, false).unwrap_err();
        assert_eq!(e, TopologyError::IndexOutOfRange { at: indices.len() - 1, index: n as i64, points: n });
    }

    #[test]
    fn points_that_arrive_later_move_the_mesh() {
        let mut m = Mesh::from_polygons("/m".into(), quad_points(), &[4], &[0, 1, 2, 3], &[], false).unwrap();
        let moved: Vec<Vec3> = quad_points().at(0).iter().map(|p| *p + Vec3::X).collect();
        m.move_points(vec![quad_points().at(0).clone(), moved]).unwrap();
        assert_eq!(m.bounds.at(1).min, DVec3::new(1.0, 0.0, 0.0));
        assert_eq!(m.bounds.at(1).max, DVec3::new(3.0, 2.0, 2.0));
        let e = m.move_points(vec![vec![Vec3::ZERO]]).unwrap_err();
        assert_eq!(e, TopologyError::PointCountChanged { frame: 0.0, got: 1, expected: 5 });
        let e = m.move_points(vec![vec![Vec3::NAN; 5]]).unwrap_err();
        assert_eq!(e, TopologyError::NonFinitePoint);
        // One bad coordinate among finite ones, where min and max alone
        // would hide it: a NaN last (a SIMD min keeps the other operand),
        // and infinities of either sign first.
        for bad in [Vec3::new(0.5, f32::NAN, 0.5), Vec3::new(f32::INFINITY, 0.0, 0.0), Vec3::new(0.0, 0.0, f32::NEG_INFINITY)] {
            for at in [0, 4] {
                let mut frame = quad_points().at(0).clone();
                frame[at] = bad;
                assert_eq!(m.move_points(vec![frame]).unwrap_err(), TopologyError::NonFinitePoint, "{bad} at {at}");
            }
        }
        // The largest finite values are finite (their p - p is 0).
        let mut frame = quad_points().at(0).clone();
        frame[2] = Vec3::new(f32::MAX, f32::MIN, f32::MAX);
        m.move_points(vec![frame]).unwrap();
        assert_eq!(m.bounds.at(0).max.x, f32::MAX as f64);
        m.drop_geometry();
        assert!(m.triangles.is_empty() && m.points.at(0).is_empty());
        assert_eq!(*m.bounds.at(0), Aabb::EMPTY);
    }
}
