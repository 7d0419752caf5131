//! What the city keeps out of besides the frustum-filling rule: the shot's
//! own set and the camera.
//!
//! A layout pipeline adds the city to a shot that already has a set, a
//! camera move and characters. By default the city leaves alone the world
//! bounds of every visible gprim of the shot on every frame of the range
//! (measured by pxr, [`PrimBounds`]), grown by a margin; it keeps a
//! clearance around both eyes on every frame, and nothing stands between an
//! eye and its near clipping plane (a renderer would cut it open).
//!
//! Flat ground-like prims (a ground plane, a road, a pavement: thin along the
//! up axis and lying at the city's ground) are the exception: the city's
//! buildings may stand on them, and its streets and sidewalks are left out
//! over them, so no street face lies in the plane of the set's ground
//! (z-fighting) and nothing of the city shows through it.
//!
//! Every volume here is convex and in world space, like the rule's
//! forbidden volumes ([`super::limits`]), so the generator treats them the
//! same way: a building box that meets one is not kept, a slab is cut.

use glam::DVec3;

use super::limits::{eye_volume, BoundedVolume, FrameLimit};
use super::Ground;
use crate::clip::{Aabb, HalfSpace};
use crate::frustum::nearer_than;
use crate::polytope::ConvexVolume;
use crate::rig::StereoRig;

/// A prim is flat (ground-like) when it is at most this thick along the up
/// axis, in metres: a ground plane, a road surface, a pavement or a kerb.
pub const FLAT_THICKNESS_M: f64 = 0.5;

/// ... and its top is at most this far above the city's ground, in metres
/// (a bench seat, a thin roof or a sign board higher up is kept out of
/// like any prim).
pub const FLAT_TOP_ABOVE_GROUND_M: f64 = 0.5;

/// A moving prim's boxes on consecutive frames are merged into one while
/// the merged box is at most this many times the largest of them (volume):
/// a truck driving past is a few boxes, not one per frame, and the cut
/// streets stay a few pieces. Merging only ever keeps out more.
pub const MERGE_GROWTH: f64 = 2.0;

/// Flat prims are grown up by this (metres), so a street face lying
/// exactly in their plane is cut away, not left coplanar...
pub const FLAT_PAD_M: f64 = 0.01;

/// ... and down by this (metres), past the bottom of the city's slabs
/// (0.2 m at full scale), so the street under them is left out, not kept a
/// hair below the set's ground.
pub const FLAT_BELOW_M: f64 = 0.5;

pub use crate::scene::{BoundsKind, PrimBounds};

/// A kept-out box on the ground, for the top view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    pub bounds: Aabb,
    pub flat: bool,
}

/// The volumes the city keeps out of (world space).
#[derive(Clone, Debug, Default)]
pub struct KeepOut {
    /// Nothing of the city meets these: the set's boxes grown by the margin,
    /// `--keep-out` prims, the clearance around every eye on every frame and
    /// each eye's frustum in front of its near plane.
    pub solid: Vec<BoundedVolume>,
    /// Streets and sidewalks are left out over these (flat set prims);
    /// buildings may stand on them.
    pub flat: Vec<BoundedVolume>,
    pub footprints: Vec<Footprint>,
    /// Set prims kept out of, and how many of them were flat.
    pub set_prims: usize,
    pub flat_prims: usize,
}

/// The keep-out parameters, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeepOutParams {
    /// Margin around each set prim's bounds.
    pub set_margin_m: f64,
    /// Nothing of the city within this distance of either eye, on any frame.
    pub clearance_m: f64,
}

/// True when `b` is flat ground-like for a city whose ground is `ground`.
pub fn is_flat(b: &Aabb, ground: &Ground, meters_per_unit: f64) -> bool {
    let (_, _, up) = ground.axes();
    let (lo, hi) = (b.min.dot(up), b.max.dot(up));
    (hi - lo) * meters_per_unit <= FLAT_THICKNESS_M && (hi - ground.height) * meters_per_unit <= FLAT_TOP_ABOVE_GROUND_M
}

/// The volume within `radius` of `centre`, bounded from outside by 14
/// planes tangent to the sphere (a cube cut by an octahedron): a safe,
/// convex stand-in for the sphere.
pub fn clearance_volume(centre: DVec3, radius: f64) -> ConvexVolume {
    let mut planes = Vec::with_capacity(14);
    for n in [DVec3::X, DVec3::Y, DVec3::Z] {
        for s in [1.0, -1.0] {
            planes.push(HalfSpace { normal: n * s, offset: (n * s).dot(centre) + radius });
        }
    }
    for sx in [1.0, -1.0] {
        for sy in [1.0, -1.0] {
            for sz in [1.0, -1.0] {
                let n = DVec3::new(sx, sy, sz).normalize();
                planes.push(HalfSpace { normal: n, offset: n.dot(centre) + radius });
            }
        }
    }
    ConvexVolume::new(planes)
}

fn measure(b: &Aabb) -> f64 {
    let e = (b.max - b.min).max(DVec3::ZERO);
    // A flat box (a ground plane) is measured by its area (times the floor).
    const FLOOR: f64 = 1e-12;
    e.x.max(FLOOR) * e.y.max(FLOOR) * e.z.max(FLOOR)
}

/// Consecutive boxes merged while the merged box stays within `growth`
/// times the largest box it holds (see [`MERGE_GROWTH`]).
pub fn merge_track(boxes: &[Aabb], growth: f64) -> Vec<Aabb> {
    let mut out: Vec<(Aabb, f64)> = Vec::new();
    for b in boxes {
        let m = measure(b);
        if let Some((last, largest)) = out.last_mut() {
            let merged = last.union(b);
            let largest_now = largest.max(m);
            if measure(&merged) <= growth * largest_now {
                *last = merged;
                *largest = largest_now;
                continue;
            }
        }
        out.push((*b, m));
    }
    out.into_iter().map(|(b, _)| b).collect()
}

fn boxed(b: Aabb, world: &Aabb) -> Option<BoundedVolume> {
    BoundedVolume::new(ConvexVolume::from_aabb(&b), world)
}

/// The keep-out volumes of a shot. `set` is empty with `--no-keep-out`
/// (then only `--keep-out` prims, the clearance and the near planes count).
pub fn keep_out(set: &[PrimBounds], rigs: &[StereoRig], limits: &[FrameLimit], ground: &Ground, meters_per_unit: f64, params: &KeepOutParams, world: &Aabb) -> KeepOut {
    let mut out = KeepOut::default();
    let unit = 1.0 / meters_per_unit;
    let margin = params.set_margin_m * unit;
    let pad = FLAT_PAD_M * unit;
    let (_, _, up) = ground.axes();
    for prim in set {
        let flat = prim.kind != BoundsKind::KeepOut && prim.boxes.iter().all(|b| is_flat(b, ground, meters_per_unit));
        out.set_prims += 1;
        out.flat_prims += flat as usize;
        let grown: Vec<Aabb> = prim
            .boxes
            .iter()
            .map(|b| {
                if flat {
                    Aabb { min: b.min - up * (FLAT_BELOW_M * unit), max: b.max + up * pad }
                } else {
                    Aabb { min: b.min - DVec3::splat(margin), max: b.max + DVec3::splat(margin) }
                }
            })
            .collect();
        for grown in merge_track(&grown, MERGE_GROWTH) {
            out.footprints.push(Footprint { bounds: grown, flat });
            let v = boxed(grown, world);
            if flat {
                out.flat.extend(v);
            } else {
                out.solid.extend(v);
            }
        }
    }
    let clearance = params.clearance_m * unit;
    for (rig, lim) in rigs.iter().zip(limits) {
        let frusta = rig.frusta();
        for (eye, camera) in [(frusta.left_eye, rig.left), (frusta.right_eye, rig.right)] {
            if clearance > 0.0 {
                let centre = rig.rig_to_world.transform_point3(camera.eye_to_rig.translation);
                out.solid.extend(BoundedVolume::new(clearance_volume(centre, clearance), world));
            }
            // The sff rule already forbids what an eye sees in front of z_min;
            // a z_min nearer than the near plane leaves that part to this.
            if lim.z_min < rig.near {
                let v = eye_volume(&eye, rig).and(&[nearer_than(rig.near).pushed_forward(&rig.rig_to_world)]);
                out.solid.extend(BoundedVolume::new(v, world));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::UpAxis;

    #[test]
    fn flat_means_thin_and_at_the_ground() {
        // Centimetre stage, Y up, ground at 0.
        let g = Ground { up_axis: UpAxis::Y, height: 0.0, scale: 1.0 };
        let cm = 0.01;
        let b = |y0: f64, y1: f64| Aabb { min: DVec3::new(-100.0, y0, -100.0), max: DVec3::new(100.0, y1, 100.0) };
        assert!(is_flat(&b(0.0, 0.0), &g, cm)); // a ground plane
        assert!(is_flat(&b(0.0, 12.0), &g, cm)); // a 12 cm pavement
        assert!(is_flat(&b(-50.0, 0.0), &g, cm)); // exactly 50 cm thick
        assert!(!is_flat(&b(-51.0, 0.0), &g, cm)); // thicker
        assert!(!is_flat(&b(300.0, 310.0), &g, cm)); // thin, but 3.1 m up
        assert!(!is_flat(&b(54.0, 60.0), &g, cm)); // a bench seat
        // Z up: the thin axis is Z.
        let gz = Ground { up_axis: UpAxis::Z, height: 0.0, scale: 1.0 };
        let slab = Aabb { min: DVec3::new(-5.0, -5.0, 0.0), max: DVec3::new(5.0, 5.0, 0.1) };
        assert!(is_flat(&slab, &gz, 1.0));
        let wall = Aabb { min: DVec3::new(-5.0, 0.0, 0.0), max: DVec3::new(5.0, 0.1, 3.0) };
        assert!(!is_flat(&wall, &gz, 1.0));
    }

    #[test]
    fn a_moving_box_is_merged_while_it_stays_within_twice_its_size() {
        let unit = |x: f64| Aabb { min: DVec3::new(x, 0.0, 0.0), max: DVec3::new(x + 1.0, 1.0, 1.0) };
        // Steps of 0.25: up to 5 boxes merge into [0, 2] (twice one box).
        let track: Vec<Aabb> = (0..9).map(|k| unit(0.25 * k as f64)).collect();
        let merged = merge_track(&track, 2.0);
        assert_eq!(merged, vec![
            Aabb { min: DVec3::ZERO, max: DVec3::new(2.0, 1.0, 1.0) },
            Aabb { min: DVec3::new(1.25, 0.0, 0.0), max: DVec3::new(3.0, 1.0, 1.0) },
        ]);
        // Every input box is inside some merged box.
        for b in &track {
            assert!(merged.iter().any(|m| m.min.cmple(b.min).all() && m.max.cmpge(b.max).all()));
        }
        // Far apart boxes stay apart; flat ones are measured by area.
        let flat = |x: f64| Aabb { min: DVec3::new(x, 0.0, 0.0), max: DVec3::new(x + 1.0, 0.0, 1.0) };
        assert_eq!(merge_track(&[flat(0.0), flat(5.0)], 2.0).len(), 2);
        assert_eq!(merge_track(&[flat(0.0), flat(0.5)], 2.0).len(), 1);
    }

    #[test]
    fn clearance_volume_holds_the_sphere_and_stays_near_it() {
        let c = DVec3::new(1.0, 2.0, 3.0);
        let v = clearance_volume(c, 2.0);
        // Every point of the sphere is inside (tangent planes).
        for k in 0..200 {
            let (a, b) = (k as f64 * 0.37, k as f64 * 0.91);
            let d = DVec3::new(a.cos() * b.sin(), a.sin() * b.sin(), b.cos());
            assert!(v.contains(c + d * 2.0, 1e-12));
        }
        // The octahedron's planes cut the cube's corners: along a diagonal
        // the boundary is at r, as along an axis.
        let diag = DVec3::ONE.normalize();
        assert!(v.contains(c + diag * 2.0, 1e-12));
        assert!(!v.contains(c + diag * 2.001, 0.0));
        // Along an axis the cube face is at r.
        assert!(v.contains(c + DVec3::X * 2.0, 1e-12));
        assert!(!v.contains(c + DVec3::X * 2.001, 0.0));
    }
}
