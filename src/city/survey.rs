//! Where on the ground a building can survive the sff rule over the whole
//! shot: the grid cells the generator lays out, found by a quadtree so the
//! cost follows the city that is kept, not the area the frusta span.
//!
//! A far clipping plane of 10^6 units and a frame whose z_MPP is infinite
//! make the frusta span 10^12 square units, nearly all of it forbidden on
//! other frames. The survey starts from one node covering the grid and
//! splits only the nodes it cannot decide:
//!
//! * **dead**: every part of the node's column (ground to the tallest
//!   building) that some frame sees lies inside one forbidden volume (of any
//!   frame). Nothing there can be seen within its frame's `Z_sff`, so no
//!   building or street there is kept. Exact and safe: the test is convex
//!   containment of `column ∩ seen` in a single forbidden volume.
//! * **sure**: the column meets no forbidden volume and its base lies inside
//!   one frame's seen volume: every lot there keeps a whole building.
//! * otherwise the node splits, down to one cell, which is laid out.
//!
//! Before anything is generated, the count of buildings is estimated (lots
//! per cell times cells); the survey stops as soon as the sure cells alone,
//! or the sure and undecided ones together by a wide margin, pass the
//! `--max-buildings` budget, so an unbounded shot stops in seconds.

use glam::DVec3;
use rayon::prelude::*;

use super::limits::{BoundedVolume, WorldVolumes};
use super::Ground;
use crate::clip::Aabb;
use crate::polytope::ConvexVolume;

/// Candidate (undecided) cells may hold up to this many times the budget's
/// lots before the survey stops: most of them are on the limit and keep few.
/// (Generation costs per candidate lot: the paper-size city at density 100,
/// about 1.5 M candidate lots, generates in 20-25 s on 2 cores.)
pub const CANDIDATE_LOTS_FACTOR: f64 = 3.0;

/// Containment slack, as a fraction of the column's size: a vertex of
/// `column ∩ seen` on a forbidden volume's face counts as inside.
const CONTAINMENT_SLACK: f64 = 1e-9;

/// What the survey found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Survey {
    /// Cells to lay out, in (j, i) order (rows of the grid).
    pub cells: Vec<(i64, i64)>,
    /// Cells where every lot surely keeps a building.
    pub sure_cells: usize,
    /// Quadtree nodes tested.
    pub nodes: usize,
}

/// The survey stopped: the city would pass the budget.
#[derive(Clone, Debug, PartialEq)]
pub struct TooBig {
    /// At least this many buildings (from the sure cells).
    pub at_least: f64,
    /// Lots in the cells found so far (sure and undecided).
    pub lots: f64,
    /// Cells found so far (sure and undecided): each is up to one block of
    /// the layer.
    pub cells: usize,
}

/// What the survey may lay out: buildings (their triangles) and cells (the
/// layer's blocks: its prims, and so the time pxr takes to author it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Budget {
    pub buildings: usize,
    pub cells: usize,
}

/// The grid: cell (i, j) spans `[i·pitch, (i+1)·pitch] × [j·pitch, (j+1)·pitch]`
/// on the ground, and a building column spans `heights` along up.
#[derive(Clone, Copy, Debug)]
pub struct Grid {
    pub i: (i64, i64),
    pub j: (i64, i64),
    pub pitch: f64,
    /// (slab bottom, top of the tallest building) along up.
    pub heights: (f64, f64),
    /// The top of the sidewalk: where buildings stand.
    pub base: f64,
}

#[derive(Clone, Copy)]
struct Node {
    i: i64,
    j: i64,
    size: i64,
}

enum Verdict {
    Dead,
    Sure,
    Split,
}

fn vertices(v: &ConvexVolume, bounds: &Aabb) -> Vec<DVec3> {
    v.faces_within(bounds).into_iter().flatten().collect()
}

/// Is `box_ ∩ seen` inside one forbidden volume (for every seen volume)?
fn all_seen_forbidden(box_: &Aabb, seen: &[&BoundedVolume], forbidden: &[&BoundedVolume]) -> bool {
    let slack = CONTAINMENT_SLACK * (box_.max - box_.min).length();
    let column = ConvexVolume::from_aabb(box_);
    let mut last = 0usize;
    for s in seen {
        let part = column.intersection(&s.volume);
        let pts = vertices(&part, box_);
        if pts.len() < 4 {
            continue; // no interior: this frame sees nothing of the column
        }
        let bounds = Aabb::from_points(pts.iter().copied());
        let inside = |f: &BoundedVolume| {
            f.bounds.min.cmple(bounds.min + DVec3::splat(slack)).all()
                && f.bounds.max.cmpge(bounds.max - DVec3::splat(slack)).all()
                && pts.iter().all(|p| f.volume.contains(*p, slack))
        };
        // The volume that held the previous part is the likeliest.
        if forbidden.get(last).is_some_and(|f| inside(f)) {
            continue;
        }
        match forbidden.iter().position(|f| inside(f)) {
            Some(k) => last = k,
            None => return false,
        }
    }
    true
}

fn verdict(node: &Node, grid: &Grid, ground: &Ground, volumes: &WorldVolumes) -> Verdict {
    let p = grid.pitch;
    let u = (node.i as f64 * p, (node.i + node.size) as f64 * p);
    let v = (node.j as f64 * p, (node.j + node.size) as f64 * p);
    let column = ground.aabb(u, v, grid.heights);
    let seen: Vec<&BoundedVolume> = volumes.seen.iter().filter(|s| s.bounds.overlaps(&column)).collect();
    if seen.is_empty() {
        return Verdict::Dead;
    }
    let forbidden: Vec<&BoundedVolume> = volumes.forbidden.iter().filter(|f| f.bounds.overlaps(&column)).collect();
    if forbidden.iter().all(|f| !f.meets_box(&column)) {
        let base = ground.aabb(u, v, (grid.heights.0, grid.base));
        let corners = super::limits::box_corners(&base);
        if seen.iter().any(|s| corners.iter().all(|c| s.volume.contains(*c, 0.0))) {
            return Verdict::Sure;
        }
        return Verdict::Split;
    }
    if all_seen_forbidden(&column, &seen, &forbidden) {
        Verdict::Dead
    } else {
        Verdict::Split
    }
}

/// Surveys `grid`; `lots_per_cell` estimates the lots of a cell. Stops
/// (before any lot is laid out) as soon as the sure cells hold more
/// buildings than the budget, the candidate cells more than
/// [`CANDIDATE_LOTS_FACTOR`] times its lots, or more cells than its cells.
pub fn survey(grid: &Grid, ground: &Ground, volumes: &WorldVolumes, lots_per_cell: f64, budget: Budget) -> Result<Survey, TooBig> {
    let (ni, nj) = (grid.i.1 - grid.i.0, grid.j.1 - grid.j.0);
    let mut out = Survey::default();
    if ni <= 0 || nj <= 0 {
        return Ok(out);
    }
    let mut size = 1i64;
    while size < ni.max(nj) {
        size *= 2;
    }
    let mut level = vec![Node { i: grid.i.0, j: grid.j.0, size }];
    let max_lots = budget.buildings as f64;
    while !level.is_empty() {
        out.nodes += level.len();
        let verdicts: Vec<Verdict> = level.par_iter().map(|n| verdict(n, grid, ground, volumes)).collect();
        let mut next = Vec::new();
        for (n, v) in level.iter().zip(verdicts) {
            // The node's cells inside the grid.
            let (i0, i1) = (n.i.max(grid.i.0), (n.i + n.size).min(grid.i.1));
            let (j0, j1) = (n.j.max(grid.j.0), (n.j + n.size).min(grid.j.1));
            if i0 >= i1 || j0 >= j1 {
                continue;
            }
            match v {
                Verdict::Dead => {}
                Verdict::Sure => {
                    out.sure_cells += ((i1 - i0) * (j1 - j0)) as usize;
                    out.cells.extend((j0..j1).flat_map(|j| (i0..i1).map(move |i| (i, j))));
                }
                Verdict::Split if n.size == 1 => out.cells.push((n.i, n.j)),
                Verdict::Split => {
                    let h = n.size / 2;
                    for (di, dj) in [(0, 0), (h, 0), (0, h), (h, h)] {
                        next.push(Node { i: n.i + di, j: n.j + dj, size: h });
                    }
                }
            }
            let at_least = out.sure_cells as f64 * lots_per_cell;
            let lots = out.cells.len() as f64 * lots_per_cell;
            if at_least > max_lots || lots > CANDIDATE_LOTS_FACTOR * max_lots || out.cells.len() > budget.cells {
                return Err(TooBig { at_least, lots, cells: out.cells.len() });
            }
        }
        level = next;
    }
    out.cells.sort_by_key(|&(i, j)| (j, i));
    Ok(out)
}
