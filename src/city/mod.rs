//! Procedural city generation that fills the stereo frustum to `sff` (the
//! paper's first application, eq. 1 and fig. 2).
//!
//! The city follows the paper's structure: a street grid of square blocks on
//! the ground (the plane `up = ground_height` of the stage's up axis, so Y-up
//! and Z-up stages both work); each block a quadrangular patch subdivided
//! into streets, a raised sidewalk and building lots in rows; a building per
//! lot whose height varies locally (neighbours differ) and globally (a
//! downtown of tall buildings, heights falling off with distance). All sizes
//! are parameters in **metres**, converted with the stage's `metersPerUnit`.
//!
//! Everything is then made to obey the frustum-filling rule exactly, over the
//! whole shot ([`limits`]): buildings are boxes (tiers and a rooftop
//! structure) that are kept whole, shortened by dropping upper tiers, or left
//! out; street and sidewalk slabs are cut by the forbidden volumes into
//! convex pieces (new vertices on the cut). What no frame sees is left out.
//!
//! Generation is deterministic: each block draws from its own ChaCha stream
//! seeded by `(seed, block)`, so the result does not depend on threads.

pub mod keepout;
pub mod layer;
pub mod limits;
pub mod record;
pub mod survey;
pub mod topview;

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::clip::{Aabb, HalfSpace};
use crate::polytope::ConvexVolume;
use crate::rig::StereoRig;
use crate::scene::UpAxis;
use keepout::{KeepOut, KeepOutParams, PrimBounds};
use limits::{BoundedVolume, FrameLimit, WorldVolumes};

/// The generator's parameters (lengths in metres).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CityParams {
    pub seed: u64,
    /// Street grid pitch: one block plus one street.
    pub block_size_m: f64,
    pub street_width_m: f64,
    pub sidewalk_width_m: f64,
    pub sidewalk_height_m: f64,
    /// Lot frontage range along a block's rows.
    pub lot_width_min_m: f64,
    pub lot_width_max_m: f64,
    /// Building heights at the city's edge and downtown.
    pub height_min_m: f64,
    pub height_max_m: f64,
    /// Downtown radius as a fraction of the first frame's limit depth.
    pub downtown_radius: f64,
    /// Lots per area multiplier: lot sizes shrink by `√density`.
    pub density: f64,
    /// Nothing of the city within this distance of either eye on any
    /// frame (metres, not scaled by `scale`).
    pub clearance_m: f64,
    /// Margin around the set's prims (metres, not scaled by `scale`).
    pub set_margin_m: f64,
    /// The most buildings the survey lets the city have (estimated before
    /// anything is generated).
    pub max_buildings: usize,
    /// Stop (before generating) when the survey finds more candidate
    /// blocks (grid cells) than this.
    pub max_blocks: usize,
    /// Height of the ground plane along the up axis, in scene units.
    pub ground_height: f64,
    /// Multiplies every length above (not the ground height): a city for a
    /// shot whose depth range is a few metres is a model of one.
    pub scale: f64,
}

impl Default for CityParams {
    fn default() -> Self {
        CityParams {
            seed: 1,
            block_size_m: 44.0,
            street_width_m: 8.0,
            sidewalk_width_m: 2.0,
            sidewalk_height_m: 0.15,
            lot_width_min_m: 5.0,
            lot_width_max_m: 9.0,
            height_min_m: 6.0,
            height_max_m: 140.0,
            downtown_radius: 0.3,
            density: 1.0,
            clearance_m: 2.0,
            set_margin_m: 1.0,
            max_buildings: DEFAULT_MAX_BUILDINGS,
            max_blocks: DEFAULT_MAX_BLOCKS,
            ground_height: 0.0,
            scale: 1.0,
        }
    }
}

/// `--max-buildings` by default: 400,000 buildings (some 10 M triangles).
/// Memory grows about 4.3 KB a building (the tool and the bridge together)
/// and time about 85 µs a building on 2 cores under load: the paper-size
/// city at density 100 (565,791 buildings) took 48 s and 2.4 GB, so this
/// bound keeps what passes within a minute and 2 GB (bench/city_infinite.py,
/// bench/run.py's scene b, which passes --max-buildings for its 565k).
pub const DEFAULT_MAX_BUILDINGS: usize = 400_000;

/// `--max-blocks` by default: street blocks (grid cells) the survey may lay
/// out. The layer's prims, and so pxr's authoring time (about 5 ms a kept
/// block on 2 cores, more under load), grow with the blocks, not the
/// buildings: 4000 blocks, all kept, write in about 20-40 s; shots keep
/// 15-45 % of the cells laid out (the paper-size shot lays out 1613).
pub const DEFAULT_MAX_BLOCKS: usize = 4000;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CityError {
    #[error(transparent)]
    Limit(#[from] limits::LimitError),
    #[error("--{0} {1} must be a finite number > 0")]
    BadParameter(&'static str, f64),
    #[error("--lot-width-min must not exceed --lot-width-max, and --street-width + 2·--sidewalk-width must be smaller than --block-size")]
    Inconsistent,
    #[error("the stereo frustum never sees the ground plane (up = {0}); nothing to build on (check --ground-height)")]
    NoGround(f64),
    #[error("a city needs at least one frame, with one limit each ({rigs} rigs, {limits} limits)")]
    NoFrames { rigs: usize, limits: usize },
    #[error("--{0} {1} must be a finite number >= 0")]
    BadDistance(&'static str, f64),
    #[error("the city would have {} buildings, more than --max-buildings {max}{cause}: raise --max-buildings, or bound the depth with --max-depth (or a lower --sff)", if *.at_least >= *.max as f64 { format!("at least {:.0}", .at_least) } else { format!("up to {:.0}", .lots) })]
    TooBig { at_least: f64, lots: f64, max: usize, cause: String },
    #[error("the city would lay out at least {cells} street blocks, more than --max-blocks {max}{cause}: bound the depth with --max-depth (or a lower --sff), or raise --max-blocks (or --block-size)")]
    TooManyBlocks { cells: usize, max: usize, cause: String },
}

/// What a face of the city is made of (selects its material).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Surface {
    Facade(u8),
    Roof,
    Street,
    Sidewalk,
}

/// A convex face in world space with its UVs.
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    pub points: Vec<DVec3>,
    pub uvs: Vec<DVec2>,
    pub surface: Surface,
}

/// A closed mesh: faces sharing points by position.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Solid {
    pub faces: Vec<Face>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Building {
    /// Tiers bottom-up, then the rooftop structure if it was kept.
    pub boxes: Vec<Aabb>,
    pub facade: u8,
    pub height: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Block {
    /// Grid cell (i along the ground's first axis, j along the second).
    pub cell: (i64, i64),
    pub buildings: Vec<Building>,
    /// Street and sidewalk pieces: closed convex solids.
    pub streets: Vec<Solid>,
    pub sidewalks: Vec<Solid>,
}

#[derive(Clone, Debug)]
pub struct City {
    pub blocks: Vec<Block>,
    pub limits: Vec<FrameLimit>,
    pub ground: Ground,
    pub volumes: WorldVolumes,
    pub params: CityParams,
    /// The set and camera volumes the city keeps out of.
    pub keep_out: KeepOut,
    /// Grid cells laid out, and quadtree nodes tested, by the survey.
    pub cells: usize,
    pub survey_nodes: usize,
    /// Buildings considered, and how many were left out or shortened by the rule.
    pub lots: usize,
    pub left_out: usize,
    pub shortened: usize,
}

/// The ground plane's frame: world = `u·e1 + v·e2 + (height + h)·up`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ground {
    pub up_axis: UpAxis,
    pub height: f64,
    /// Scene units per metre.
    pub scale: f64,
}

impl Ground {
    /// The two ground axes and up, in world space (a right-handed triple).
    pub fn axes(&self) -> (DVec3, DVec3, DVec3) {
        match self.up_axis {
            UpAxis::Y => (DVec3::Z, DVec3::X, DVec3::Y),
            UpAxis::Z => (DVec3::X, DVec3::Y, DVec3::Z),
        }
    }

    pub fn world(&self, u: f64, v: f64, h: f64) -> DVec3 {
        let (e1, e2, up) = self.axes();
        e1 * u + e2 * v + up * (self.height + h)
    }

    pub fn to_uv(&self, p: DVec3) -> DVec2 {
        let (e1, e2, _) = self.axes();
        DVec2::new(p.dot(e1), p.dot(e2))
    }

    pub fn up_of(&self, p: DVec3) -> f64 {
        p.dot(self.axes().2) - self.height
    }

    /// The world box spanning `[u0,u1] × [v0,v1] × [h0,h1]`.
    pub fn aabb(&self, u: (f64, f64), v: (f64, f64), h: (f64, f64)) -> Aabb {
        Aabb::from_points([self.world(u.0, v.0, h.0), self.world(u.1, v.1, h.1)])
    }

    /// The ground plane as a half-space (inside = below).
    pub fn plane(&self) -> HalfSpace {
        let up = self.axes().2;
        HalfSpace { normal: up, offset: self.height }
    }
}

fn check(name: &'static str, v: f64) -> Result<(), CityError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(CityError::BadParameter(name, v))
    }
}

/// Generates the city for `rigs` with `limits` (one per rig frame), keeping
/// out of the `set` prims' bounds (empty: the city is the whole environment).
pub fn generate(rigs: &[StereoRig], limits: Vec<FrameLimit>, up_axis: UpAxis, meters_per_unit: f64, params: &CityParams, set: &[PrimBounds]) -> Result<City, CityError> {
    if rigs.is_empty() || limits.len() != rigs.len() {
        return Err(CityError::NoFrames { rigs: rigs.len(), limits: limits.len() });
    }
    for (n, v) in [
        ("block-size", params.block_size_m),
        ("street-width", params.street_width_m),
        ("sidewalk-width", params.sidewalk_width_m),
        ("lot-width-min", params.lot_width_min_m),
        ("lot-width-max", params.lot_width_max_m),
        ("height-min", params.height_min_m),
        ("height-max", params.height_max_m),
        ("density", params.density),
        ("scale", params.scale),
    ] {
        check(n, v)?;
    }
    for (n, v) in [("clearance", params.clearance_m), ("set-margin", params.set_margin_m)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(CityError::BadDistance(n, v));
        }
    }
    if params.lot_width_min_m > params.lot_width_max_m || params.street_width_m + 2.0 * params.sidewalk_width_m >= params.block_size_m {
        return Err(CityError::Inconsistent);
    }
    let ground = Ground { up_axis, height: params.ground_height, scale: params.scale / meters_per_unit };
    let volumes = limits::world_volumes(rigs, &limits);

    // The ground region the frusta see: the grid covers its bounding box.
    let mut region = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    // The ground region under what the frusta see: the seen volumes'
    // bounds on the ground (buildings can be seen where the ground is not).
    for s in &volumes.seen {
        for p in limits::box_corners(&s.bounds) {
            let q = ground.to_uv(p);
            region.0 = region.0.min(q);
            region.1 = region.1.max(q);
        }
    }
    if region.0.x > region.1.x {
        return Err(CityError::NoGround(params.ground_height));
    }
    let pitch = params.block_size_m * ground.scale;
    let (i0, i1) = ((region.0.x / pitch).floor() as i64, (region.1.x / pitch).ceil() as i64);
    let (j0, j1) = ((region.0.y / pitch).floor() as i64, (region.1.y / pitch).ceil() as i64);
    // Only the cells where something can survive the rule (survey).
    let grid = survey::Grid {
        i: (i0, i1),
        j: (j0, j1),
        pitch,
        heights: (SLAB_BOTTOM_M * ground.scale, params.height_max_m * ground.scale * TALLEST_FACTOR),
        base: params.sidewalk_height_m * ground.scale,
    };
    let budget = survey::Budget { buildings: params.max_buildings, cells: params.max_blocks };
    let surveyed = survey::survey(&grid, &ground, &volumes, lots_per_cell(params), budget).map_err(|t| {
        if t.cells > params.max_blocks {
            CityError::TooManyBlocks { cells: t.cells, max: params.max_blocks, cause: far_cause(&limits) }
        } else {
            CityError::TooBig { at_least: t.at_least, lots: t.lots, max: params.max_buildings, cause: far_cause(&limits) }
        }
    })?;
    let cells = surveyed.cells;
    let keep = keepout::keep_out(
        set,
        rigs,
        &limits,
        &ground,
        meters_per_unit,
        &KeepOutParams { set_margin_m: params.set_margin_m, clearance_m: params.clearance_m },
        &volumes.world,
    );

    // Downtown: on the first frame's view axis, at 60 % of its limit.
    let first = &rigs[0];
    let axis = first.rig_to_world.transform_vector3(-DVec3::Z);
    let downtown = ground.to_uv(first.rig_to_world.translation + axis * (0.6 * limits[0].limit));
    let radius = (params.downtown_radius * limits[0].limit).max(pitch);
    let context = Context { ground, params, volumes: &volumes, downtown, radius, keep: &keep };

    let results: Vec<(Block, usize, usize, usize)> = cells.par_iter().filter_map(|&c| context.block(c)).collect();
    let (mut lots, mut left_out, mut shortened) = (0, 0, 0);
    let mut blocks = Vec::new();
    for (b, l, o, s) in results {
        lots += l;
        left_out += o;
        shortened += s;
        if !(b.buildings.is_empty() && b.streets.is_empty() && b.sidewalks.is_empty()) {
            blocks.push(b);
        }
    }
    let (cells, survey_nodes) = (cells.len(), surveyed.nodes);
    Ok(City { blocks, limits, ground, params: params.clone(), volumes, keep_out: keep, cells, survey_nodes, lots, left_out, shortened })
}

/// Street and sidewalk slabs reach this far below the ground (metres, scaled).
const SLAB_BOTTOM_M: f64 = -0.2;
/// The tallest building is this many times `--height-max` (tiers, rooftop).
const TALLEST_FACTOR: f64 = 1.3;

/// About how many lots a block holds (the layout of `Context::block`).
pub fn lots_per_cell(p: &CityParams) -> f64 {
    let root = p.density.sqrt();
    let rows = ((2.0 * root).round()).max(2.0);
    let inner = (p.block_size_m - p.street_width_m - 2.0 * p.sidewalk_width_m).max(0.0);
    let frontage = 0.5 * (p.lot_width_min_m + p.lot_width_max_m) / root;
    rows * (inner / frontage).max(1.0)
}

/// Why a city can grow without bound: the frames whose limit is the far
/// plane or --max-depth because z_MPP is infinite (empty when none).
fn far_cause(limits: &[FrameLimit]) -> String {
    let far: Vec<&FrameLimit> = limits.iter().filter(|l| l.source != limits::LimitSource::Parallax).collect();
    match (far.first(), far.last()) {
        (Some(a), Some(b)) => format!(
            " (z_MPP is infinite or past the far plane on {} of {} frames, {}..{}, where the limit is {} scene units)",
            far.len(),
            limits.len(),
            a.time,
            b.time,
            far.iter().map(|l| l.limit).fold(0.0, f64::max)
        ),
        _ => String::new(),
    }
}

/// Bisection steps when narrowing a footprint to fit (1/2^8 of the lot).
const NARROWING_STEPS: usize = 8;
/// A narrowed footprint thinner than this fraction of its lot is left out.
const MIN_NARROWED_FRACTION: f64 = 0.15;

struct Context<'a> {
    ground: Ground,
    params: &'a CityParams,
    volumes: &'a WorldVolumes,
    downtown: DVec2,
    radius: f64,
    keep: &'a KeepOut,
}

/// One grid cell's view of the volumes: only those whose bounds reach the
/// cell, found once, so a lot tests a handful instead of every frame's.
/// `forbidden` holds the rule's volumes and the solid keep-out volumes;
/// `flat` the set's flat ground, which only streets and sidewalks avoid.
struct Cell<'c, 'a> {
    context: &'c Context<'a>,
    forbidden: Vec<&'a BoundedVolume>,
    flat: Vec<&'a BoundedVolume>,
    seen: Vec<&'a BoundedVolume>,
}

impl<'a> std::ops::Deref for Cell<'_, 'a> {
    type Target = Context<'a>;
    fn deref(&self) -> &Context<'a> {
        self.context
    }
}

impl<'a> Context<'a> {
    /// One grid cell: its streets, sidewalk and buildings. Returns the block
    /// and (lots, left out, shortened).
    fn block(&self, (i, j): (i64, i64)) -> Option<(Block, usize, usize, usize)> {
        let g = &self.ground;
        let s = g.scale;
        let p = self.params;
        let pitch = p.block_size_m * s;
        let (u0, v0) = (i as f64 * pitch, j as f64 * pitch);
        let w = p.street_width_m * s;
        let slab_bottom = SLAB_BOTTOM_M * s;
        let walk_top = p.sidewalk_height_m * s;
        let tallest = p.height_max_m * s * TALLEST_FACTOR;
        let cell = g.aabb((u0, u0 + pitch), (v0, v0 + pitch), (slab_bottom, tallest));
        let near = |v: &&'a BoundedVolume| v.bounds.overlaps(&cell);
        let here = Cell {
            context: self,
            forbidden: self.volumes.forbidden.iter().chain(&self.keep.solid).filter(near).collect(),
            flat: self.keep.flat.iter().filter(near).collect(),
            seen: self.volumes.seen.iter().filter(near).collect(),
        };
        if !here.seen(&cell) {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(p.seed ^ ((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)) ^ ((j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)));
        let mut block = Block { cell: (i, j), buildings: vec![], streets: vec![], sidewalks: vec![] };

        // Streets on the cell's low-u and low-v sides (an L), the sidewalk
        // pad on the rest.
        for (us, vs) in [((u0, u0 + pitch), (v0, v0 + w)), ((u0, u0 + w), (v0 + w, v0 + pitch))] {
            block.streets.extend(here.cut_slab(&g.aabb(us, vs, (slab_bottom, 0.0)), Surface::Street));
        }
        let pad = ((u0 + w, u0 + pitch), (v0 + w, v0 + pitch));
        block.sidewalks.extend(here.cut_slab(&g.aabb(pad.0, pad.1, (slab_bottom, walk_top)), Surface::Sidewalk));

        // Lots: rows across the pad inside the sidewalk ring.
        let sw = p.sidewalk_width_m * s;
        let (lu0, lu1, lv0, lv1) = (pad.0 .0 + sw, pad.0 .1 - sw, pad.1 .0 + sw, pad.1 .1 - sw);
        let root = p.density.sqrt();
        let rows = ((2.0 * root).round() as usize).max(2);
        let row_depth = (lv1 - lv0) / rows as f64;
        let (mut lots, mut left_out, mut shortened) = (0, 0, 0);
        for r in 0..rows {
            let (rv0, rv1) = (lv0 + r as f64 * row_depth, lv0 + (r + 1) as f64 * row_depth);
            let mut u = lu0;
            let mut prev_height = 0.0;
            while u < lu1 - 1e-9 {
                let frontage = rng.random_range(p.lot_width_min_m..=p.lot_width_max_m) * s / root;
                let end = if lu1 - (u + frontage) < 0.5 * p.lot_width_min_m * s / root { lu1 } else { (u + frontage).min(lu1) };
                let gap = 0.08 * (end - u).min(rv1 - rv0);
                let foot = ((u + gap, end - gap), (rv0 + gap, rv1 - gap));
                let height = self.height(&mut rng, foot, prev_height);
                prev_height = height;
                lots += 1;
                match here.building(&mut rng, foot, walk_top, height) {
                    Placed::Whole(b) => block.buildings.push(b),
                    Placed::Shortened(b) => {
                        shortened += 1;
                        block.buildings.push(b)
                    }
                    Placed::LeftOut => left_out += 1,
                    Placed::Unseen => {}
                }
                u = end;
            }
        }
        Some((block, lots, left_out, shortened))
    }

    /// Height in scene units: downtown falloff, jitter, and a difference from
    /// the neighbour of at least 20 %.
    fn height(&self, rng: &mut ChaCha8Rng, foot: ((f64, f64), (f64, f64)), prev: f64) -> f64 {
        let p = self.params;
        let c = DVec2::new(0.5 * (foot.0 .0 + foot.0 .1), 0.5 * (foot.1 .0 + foot.1 .1));
        let falloff = (-(c.distance(self.downtown) / self.radius).powi(2)).exp();
        let base = p.height_min_m + (p.height_max_m - p.height_min_m) * falloff;
        let mut h = base * rng.random_range(0.55..1.15);
        if prev > 0.0 && (h * self.ground.scale - prev).abs() < 0.2 * prev {
            h *= if rng.random_bool(0.5) { 1.3 } else { 0.7 };
        }
        h.max(p.height_min_m * 0.5) * self.ground.scale
    }

}

impl Cell<'_, '_> {
    fn forbidden_near<'s>(&'s self, b: &'s Aabb) -> impl Iterator<Item = &'s BoundedVolume> + 's {
        self.forbidden.iter().copied().filter(move |v| v.bounds.overlaps(b))
    }

    fn seen(&self, b: &Aabb) -> bool {
        self.seen.iter().any(|v| v.meets_box(b))
    }

    /// A building on `foot`, made to obey the rule: kept whole, shortened
    /// (upper tiers dropped), narrowed (its footprint shrunk from one side
    /// until its lowest tier fits, for lots the limit crosses), or left out.
    fn building(&self, rng: &mut ChaCha8Rng, foot: ((f64, f64), (f64, f64)), base: f64, height: f64) -> Placed {
        let g = &self.ground;
        let ((a0, a1), (b0, b1)) = foot;
        let s = g.scale;
        let tiers = if height > 70.0 * s { 3 } else if height > 30.0 * s { 2 } else { 1 };
        let rooftop = rng.random_bool(0.6).then(|| rng.random_range(1.5..4.0) * s);
        let facade = rng.random_range(0..3u8);
        let total = tiers + rooftop.is_some() as usize;
        let mut kept = self.fitting_boxes(foot, base, height, tiers, rooftop);
        let mut narrowed = false;
        if kept.is_empty() {
            // The lowest tier crosses a limit: try the footprint cut back from
            // each side, as far as it must be (bisection), and keep the
            // largest that fits.
            let mut best: Option<(f64, Vec<Aabb>)> = None;
            for side in 0..4 {
                let shrunk = |f: f64| match side {
                    0 => ((a0, a0 + f * (a1 - a0)), (b0, b1)),
                    1 => ((a1 - f * (a1 - a0), a1), (b0, b1)),
                    2 => ((a0, a1), (b0, b0 + f * (b1 - b0))),
                    _ => ((a0, a1), (b1 - f * (b1 - b0), b1)),
                };
                let (mut lo_f, mut hi_f) = (0.0, 1.0);
                let mut found = None;
                for _ in 0..NARROWING_STEPS {
                    let f = 0.5 * (lo_f + hi_f);
                    let boxes = self.fitting_boxes(shrunk(f), base, height, tiers, rooftop);
                    if boxes.is_empty() {
                        hi_f = f;
                    } else {
                        lo_f = f;
                        found = Some(boxes);
                    }
                }
                if let Some(boxes) = found.filter(|_| lo_f >= MIN_NARROWED_FRACTION) {
                    if best.as_ref().is_none_or(|(f, _)| lo_f > *f) {
                        best = Some((lo_f, boxes));
                    }
                }
            }
            if let Some((_, boxes)) = best {
                kept = boxes;
                narrowed = true;
            }
        }
        if kept.is_empty() {
            return if self.seen(&g.aabb((a0, a1), (b0, b1), (base, base + height))) { Placed::LeftOut } else { Placed::Unseen };
        }
        if !kept.iter().any(|b| self.seen(b)) {
            return Placed::Unseen;
        }
        let top = kept.iter().map(|b| g.up_of(b.max).max(g.up_of(b.min))).fold(0.0, f64::max);
        let shortened = narrowed || kept.len() < total;
        let building = Building { height: top - base, boxes: kept, facade };
        if shortened { Placed::Shortened(building) } else { Placed::Whole(building) }
    }

    /// The building's boxes on `foot` (tiers stepping back, then the rooftop
    /// structure), kept bottom-up until one would be seen outside Z_sff.
    fn fitting_boxes(&self, foot: ((f64, f64), (f64, f64)), base: f64, height: f64, tiers: usize, rooftop: Option<f64>) -> Vec<Aabb> {
        let g = &self.ground;
        let ((a0, a1), (b0, b1)) = foot;
        let splits = [[1.0, 0.0, 0.0], [0.6, 1.0, 0.0], [0.5, 0.8, 1.0]][tiers - 1];
        let mut boxes = Vec::new();
        let (mut z0, mut inset) = (base, 0.0);
        for (k, frac) in splits.iter().take(tiers).enumerate() {
            let z1 = base + height * frac;
            if k > 0 {
                inset += 0.12 * (a1 - a0).min(b1 - b0);
            }
            boxes.push(g.aabb((a0 + inset, a1 - inset), (b0 + inset, b1 - inset), (z0, z1)));
            z0 = z1;
        }
        if let Some(h) = rooftop {
            // A rooftop structure (machine room, water tank).
            let (w, d) = ((a1 - a0 - 2.0 * inset) * 0.3, (b1 - b0 - 2.0 * inset) * 0.3);
            let (ca, cb) = (0.5 * (a0 + a1), 0.5 * (b0 + b1));
            boxes.push(g.aabb((ca - w / 2.0, ca + w / 2.0), (cb - d / 2.0, cb + d / 2.0), (z0, z0 + h)));
        }
        let mut kept = Vec::new();
        for b in boxes {
            if self.forbidden_near(&b).any(|v| v.meets_box(&b)) {
                break;
            }
            kept.push(b);
        }
        kept
    }

    /// A slab minus every forbidden volume, as closed convex pieces that some
    /// frame sees.
    fn cut_slab(&self, slab: &Aabb, surface: Surface) -> Vec<Solid> {
        let mut pieces = vec![ConvexVolume::from_aabb(slab)];
        let flat = self.flat.iter().copied().filter(|v| v.bounds.overlaps(slab));
        for v in self.forbidden_near(slab).chain(flat) {
            if !v.meets_box(slab) {
                continue;
            }
            pieces = pieces.into_iter().flat_map(|p| p.subtract(&v.volume, slab)).collect();
        }
        pieces
            .into_iter()
            .filter_map(|p| {
                let faces = p.faces_within(slab);
                let bounds = Aabb::from_points(faces.iter().flatten().copied());
                (faces.len() >= 4 && self.seen.iter().any(|s| s.bounds.overlaps(&bounds) && !p.intersection(&s.volume).is_empty_within(&bounds)))
                    .then(|| self.solid_of(faces, surface))
            })
            .collect()
    }

    fn solid_of(&self, faces: Vec<Vec<DVec3>>, surface: Surface) -> Solid {
        let g = &self.ground;
        let tile = 4.0 * g.scale;
        Solid {
            faces: faces
                .into_iter()
                .map(|points| {
                    let uvs = points.iter().map(|p| g.to_uv(*p) / tile).collect();
                    Face { points, uvs, surface }
                })
                .collect(),
        }
    }
}

enum Placed {
    Whole(Building),
    Shortened(Building),
    LeftOut,
    Unseen,
}

impl Building {
    /// The building's closed boxes as faces with UVs: facades tile a 4 m
    /// window bay by a 3.5 m storey, roofs a 10 m square.
    pub fn solids(&self, ground: &Ground) -> Vec<Solid> {
        let s = ground.scale;
        let (e1, e2, up) = ground.axes();
        self.boxes
            .iter()
            .map(|b| {
                let mut faces = Vec::with_capacity(6);
                for (n, t1, t2) in [(e1, e2, up), (-e1, up, e2), (e2, up, e1), (-e2, e1, up), (up, e1, e2), (-up, e2, e1)] {
                    // Corners c + (±t1 ±t2)·half, counter-clockwise about n.
                    let c = b.center();
                    let h = b.half_extent();
                    let center = c + n * n.abs().dot(h);
                    let (a, d) = (t1 * t1.abs().dot(h), t2 * t2.abs().dot(h));
                    let points = vec![center - a - d, center + a - d, center + a + d, center - a + d];
                    let roof = n.dot(up).abs() > 0.5;
                    let uvs = points
                        .iter()
                        .map(|p| {
                            if roof {
                                ground.to_uv(*p) / (10.0 * s)
                            } else {
                                let horizontal = if t1.dot(up).abs() < 0.5 { t1 } else { t2 };
                                let along = p.dot(horizontal);
                                let height = ground.up_of(*p);
                                DVec2::new(along / (4.0 * s), height / (3.5 * s))
                            }
                        })
                        .collect();
                    let surface = if roof { Surface::Roof } else { Surface::Facade(self.facade) };
                    faces.push(Face { points, uvs, surface });
                }
                Solid { faces }
            })
            .collect()
    }
}

/// The scale at which the default blocks fit the depth range: full size
/// (1) from a 900 m deep range, down to 1/20 for a range of 45 m or less.
/// The range is the whole shot's: the median of the frames' limits (so
/// neither a few shallow frames nor a few infinite ones decide). Returns
/// the scale and that depth in metres.
pub fn auto_scale(limits: &[FrameLimit], meters_per_unit: f64) -> (f64, f64) {
    let mut depths: Vec<f64> = limits.iter().map(|l| l.limit).collect();
    depths.sort_by(f64::total_cmp);
    let depth_m = depths.get(depths.len() / 2).copied().unwrap_or(0.0) * meters_per_unit;
    ((depth_m / AUTO_SCALE_DEPTH_M).clamp(0.05, 1.0), depth_m)
}

/// Depth range (metres) at which `auto_scale` reaches full size: about 20 blocks.
pub const AUTO_SCALE_DEPTH_M: f64 = 900.0;

impl City {
    pub fn building_count(&self) -> usize {
        self.blocks.iter().map(|b| b.buildings.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_frames_is_an_error_not_a_panic() {
        let e = generate(&[], vec![], UpAxis::Y, 0.01, &CityParams::default(), &[]).unwrap_err();
        assert!(matches!(e, CityError::NoFrames { rigs: 0, limits: 0 }), "{e}");
    }

    #[test]
    fn box_faces_are_closed_and_outward() {
        for up_axis in [UpAxis::Y, UpAxis::Z] {
            let g = Ground { up_axis, height: 0.0, scale: 1.0 };
            let b = Building { boxes: vec![g.aabb((0.0, 2.0), (0.0, 3.0), (0.0, 4.0))], facade: 0, height: 4.0 };
            let solid = &b.solids(&g)[0];
            let vol: f64 = solid
                .faces
                .iter()
                .map(|f| (1..f.points.len() - 1).map(|j| f.points[0].dot(f.points[j].cross(f.points[j + 1]))).sum::<f64>())
                .sum::<f64>()
                / 6.0;
            assert!((vol - 24.0).abs() < 1e-9, "{up_axis:?}: signed volume {vol}");
        }
    }
}
