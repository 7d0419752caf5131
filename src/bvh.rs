//! A bounding volume hierarchy over a mesh's triangles, for finding the
//! triangles that may meet a convex volume without testing every one.
//!
//! Built once per mesh, in the mesh's own space (so every instance of a
//! prototype shares it). A mesh whose points move (a skinned character)
//! keeps the tree built on its first frame and refits the boxes to each
//! frame's points ([`TriangleBvh::refit`]): a looser tree on a frame that
//! deformed far, never a wrong one, since every refitted box holds its
//! triangles on that frame (a refit reads each leaf's points once, listed
//! on the first refit). A query visits the nodes whose box is not culled
//! by the volume's half-spaces ([`Aabb::culled_by`], conservative) and whose
//! smallest value of a linear function (the depth) may still beat a bound;
//! it never skips a triangle that could change the answer.

use glam::{DVec3, Vec3, Vec3A};

use crate::clip::{Aabb, HalfSpace};

/// Triangles per leaf of a static mesh's tree: small leaves, so a query
/// clips few triangles beyond those that matter.
pub const LEAF_SIZE: usize = 8;
/// Triangles per leaf of a tree that is refitted on every frame (a mesh
/// whose points move): a refit reads each leaf's points, and a point is
/// shared by the leaves its triangles fall in, so bigger leaves read fewer
/// points (on a 100k-point, 200k-triangle tube, measured: 0.6 to 1.1 ms
/// a frame against 1.8 to 2.2 ms at [`LEAF_SIZE`]) while a query clips a
/// few more triangles on the frames it reaches the mesh. The answers do not
/// depend on it (a tree only skips what cannot matter).
pub const REFIT_LEAF_SIZE: usize = 64;
/// Meshes with fewer triangles are scanned directly.
pub const MIN_TRIANGLES: usize = 256;

#[derive(Clone, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: `first..first + count` in `order`; inner: children at `first`
    /// and `first + 1`, `count == 0`.
    first: u32,
    count: u32,
}

/// A node's box refitted to a frame's points, in the points' own `f32`
/// (exact: min and max of f32 values), half the bytes of an [`Aabb`]; a
/// query widens the boxes it reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefitBox {
    min: Vec3,
    max: Vec3,
}

impl RefitBox {
    const EMPTY: RefitBox = RefitBox { min: Vec3::INFINITY, max: Vec3::NEG_INFINITY };

    /// The box from `min` to `max`.
    pub fn new(min: Vec3, max: Vec3) -> RefitBox {
        RefitBox { min, max }
    }

    /// The box in f64.
    #[inline]
    pub fn widened(&self) -> Aabb {
        Aabb { min: self.min.as_dvec3(), max: self.max.as_dvec3() }
    }
}

#[derive(Clone, Debug)]
pub struct TriangleBvh {
    nodes: Vec<Node>,
    /// Triangle indices, grouped by leaf.
    order: Vec<u32>,
    /// The points each leaf's triangles use, each once, made on the first
    /// refit (a static mesh never needs them).
    leaf_points: std::sync::OnceLock<LeafPoints>,
}

/// Per node, the range of `points` its triangles use (empty for an inner
/// node): a refit reads each point of a leaf once, not once per corner
/// (a point is shared by about six triangles of a closed mesh).
#[derive(Clone, Debug)]
struct LeafPoints {
    ranges: Vec<(u32, u32)>,
    points: Vec<u32>,
}

impl TriangleBvh {
    /// The tree over `triangles` on `points`, leaves of at most
    /// `leaf_size` triangles ([`LEAF_SIZE`], or [`REFIT_LEAF_SIZE`] for a
    /// tree that will be refitted).
    pub fn build(points: &[Vec3], triangles: &[[u32; 3]], leaf_size: usize) -> TriangleBvh {
        let leaf_size = leaf_size.max(1);
        let boxes: Vec<Aabb> = triangles.iter().map(|t| Aabb::from_points(t.iter().map(|&i| points[i as usize].as_dvec3()))).collect();
        let centers: Vec<DVec3> = boxes.iter().map(|b| b.center()).collect();
        let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
        let mut nodes = vec![Node { bounds: Aabb::EMPTY, first: 0, count: 0 }];
        // (node, start, end) ranges still to split.
        let mut stack = vec![(0usize, 0usize, order.len())];
        while let Some((node, start, end)) = stack.pop() {
            let bounds = order[start..end].iter().fold(Aabb::EMPTY, |b, &t| b.union(&boxes[t as usize]));
            nodes[node].bounds = bounds;
            if end - start <= leaf_size {
                nodes[node].first = start as u32;
                nodes[node].count = (end - start) as u32;
                continue;
            }
            // Median split along the longest axis of the centres.
            let cb = Aabb::from_points(order[start..end].iter().map(|&t| centers[t as usize]));
            let e = cb.max - cb.min;
            let axis = if e.x >= e.y && e.x >= e.z { 0 } else if e.y >= e.z { 1 } else { 2 };
            let mid = (start + end) / 2;
            order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
                centers[a as usize][axis].partial_cmp(&centers[b as usize][axis]).unwrap_or(std::cmp::Ordering::Equal)
            });
            let left = nodes.len();
            nodes.push(Node { bounds: Aabb::EMPTY, first: 0, count: 0 });
            nodes.push(Node { bounds: Aabb::EMPTY, first: 0, count: 0 });
            nodes[node].first = left as u32;
            nodes[node].count = 0;
            stack.push((left, start, mid));
            stack.push((left + 1, mid, end));
        }
        TriangleBvh { nodes, order, leaf_points: std::sync::OnceLock::new() }
    }

    fn leaf_points(&self, triangles: &[[u32; 3]]) -> &LeafPoints {
        self.leaf_points.get_or_init(|| {
            let mut points = Vec::new();
            let ranges = self
                .nodes
                .iter()
                .map(|node| {
                    let start = points.len() as u32;
                    let mut used: Vec<u32> = self.order[node.first as usize..(node.first + node.count) as usize].iter().flat_map(|&t| triangles[t as usize]).collect();
                    used.sort_unstable();
                    used.dedup();
                    points.extend(used);
                    (start, points.len() as u32)
                })
                .collect();
            LeafPoints { ranges, points }
        })
    }

    /// Calls `visit` with every triangle index that may meet the volume and
    /// whose depth `g·p + g0` may be below `*bound` (which `visit` lowers as
    /// it finds answers).
    pub fn query(&self, planes: &[HalfSpace], g: DVec3, g0: f64, bound: &mut f64, visit: impl FnMut(u32, &mut f64)) {
        self.query_boxes(|n| self.nodes[n].bounds, planes, g, g0, bound, visit)
    }

    /// The node boxes of this tree for other positions of the same
    /// triangles (a moved frame of the mesh it was built on), for
    /// [`TriangleBvh::query_refitted`].
    pub fn refit(&self, points: &[Vec3], triangles: &[[u32; 3]]) -> Vec<RefitBox> {
        let leaves = self.leaf_points(triangles);
        // In f32 (the points' own precision; min and max are exact), each
        // leaf's points read once; a query widens the boxes it reads.
        let mut boxes = vec![RefitBox::EMPTY; self.nodes.len()];
        // Children always come after their parent, so a reverse sweep sees
        // both children of a node before the node.
        for n in (0..self.nodes.len()).rev() {
            let node = &self.nodes[n];
            boxes[n] = if node.count > 0 {
                let (start, end) = leaves.ranges[n];
                // Vec3A: one SIMD min and max per point (points are finite,
                // the mesh's contract).
                let (mut lo, mut hi) = (Vec3A::INFINITY, Vec3A::NEG_INFINITY);
                for &i in &leaves.points[start as usize..end as usize] {
                    let p = Vec3A::from(points[i as usize]);
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
                RefitBox { min: lo.into(), max: hi.into() }
            } else {
                let (a, b) = (boxes[node.first as usize], boxes[node.first as usize + 1]);
                RefitBox { min: Vec3A::from(a.min).min(b.min.into()).into(), max: Vec3A::from(a.max).max(b.max.into()).into() }
            };
        }
        boxes
    }

    /// [`TriangleBvh::query`] with the boxes of [`TriangleBvh::refit`].
    pub fn query_refitted(&self, boxes: &[RefitBox], planes: &[HalfSpace], g: DVec3, g0: f64, bound: &mut f64, visit: impl FnMut(u32, &mut f64)) {
        self.query_boxes(|n| boxes[n].widened(), planes, g, g0, bound, visit)
    }

    fn query_boxes(&self, node_box: impl Fn(usize) -> Aabb, planes: &[HalfSpace], g: DVec3, g0: f64, bound: &mut f64, mut visit: impl FnMut(u32, &mut f64)) {
        let mut stack = vec![0u32];
        while let Some(n) = stack.pop() {
            let node = &self.nodes[n as usize];
            let b = node_box(n as usize);
            if b.culled_by(planes) || b.min_of_linear(g, g0) >= *bound {
                continue;
            }
            if node.count > 0 {
                for &t in &self.order[node.first as usize..(node.first + node.count) as usize] {
                    visit(t, bound);
                }
            } else {
                // Nearer child first (popped first): the bound drops sooner
                // and prunes more; the set of triangles that can matter is
                // the same in any order.
                let (a, b) = (node.first, node.first + 1);
                let near_a = self.nodes[a as usize].bounds.min_of_linear(g, g0) <= self.nodes[b as usize].bounds.min_of_linear(g, g0);
                let (first, second) = if near_a { (a, b) } else { (b, a) };
                stack.push(second);
                stack.push(first);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_query_never_skips_what_a_scan_finds() {
        // A grid of triangles; a slab volume x in [2.5, 4.2].
        let mut points = Vec::new();
        let mut tris = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let base = points.len() as u32;
                points.extend([Vec3::new(i as f32 * 0.5, j as f32 * 0.5, 0.0), Vec3::new(i as f32 * 0.5 + 0.4, j as f32 * 0.5, 0.0), Vec3::new(i as f32 * 0.5, j as f32 * 0.5 + 0.4, 1.0)]);
                tris.push([base, base + 1, base + 2]);
            }
        }
        let bvh = TriangleBvh::build(&points, &tris, LEAF_SIZE);
        let planes = [HalfSpace { normal: DVec3::X, offset: 4.2 }, HalfSpace { normal: -DVec3::X, offset: -2.5 }];
        let mut found = Vec::new();
        let mut bound = f64::INFINITY;
        bvh.query(&planes, DVec3::Z, 0.0, &mut bound, |t, _| found.push(t));
        let scan: Vec<u32> = (0..tris.len() as u32)
            .filter(|&t| !Aabb::from_points(tris[t as usize].iter().map(|&i| points[i as usize].as_dvec3())).culled_by(&planes))
            .collect();
        // Leaves hand over all their triangles, so the query may return a
        // few more than the per-triangle scan, never fewer.
        found.sort();
        assert!(scan.iter().all(|t| found.binary_search(t).is_ok()), "the query skipped a candidate");
        assert!(found.len() < tris.len() / 2, "the query pruned nothing: {} of {}", found.len(), tris.len());
        // Refitted to the grid moved 3 to the left, the tree finds the
        // triangles now in the slab (columns 11-14).
        let moved: Vec<Vec3> = points.iter().map(|p| *p - Vec3::new(3.0, 0.0, 0.0)).collect();
        let boxes = bvh.refit(&moved, &tris);
        let mut found_moved = Vec::new();
        let mut bound = f64::INFINITY;
        bvh.query_refitted(&boxes, &planes, DVec3::Z, 0.0, &mut bound, |t, _| found_moved.push(t));
        found_moved.sort();
        let scan_moved: Vec<u32> = (0..tris.len() as u32)
            .filter(|&t| !Aabb::from_points(tris[t as usize].iter().map(|&i| moved[i as usize].as_dvec3())).culled_by(&planes))
            .collect();
        assert_eq!(scan_moved.len(), 4 * 20, "columns 11..=14 meet the slab");
        assert!(scan_moved.iter().all(|t| found_moved.binary_search(t).is_ok()), "the refitted query skipped a candidate");
        assert!(found_moved.len() < tris.len() / 2);
        // The refitted root is the moved grid's box.
        assert_eq!(boxes[0].widened(), Aabb::from_points(moved.iter().map(|p| p.as_dvec3())));
        // Refitted to the points it was built on, every node's box is the
        // one the build gave it (the union of its triangles' boxes).
        assert_eq!(bvh.refit(&points, &tris).iter().map(RefitBox::widened).collect::<Vec<_>>(), bvh.nodes.iter().map(|n| n.bounds).collect::<Vec<_>>());
    }
}
