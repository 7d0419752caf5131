//! Fuzzes the clipping core (`usdstereo::clip::Clipper::clip_triangle`) with
//! arbitrary triangles and sets of half-spaces.
//!
//! The input bytes are read as little-endian i32 values scaled to
//! coordinates in about ±2e4 with 1e-4 steps (finite, the domain the tool
//! works in), plus one "wild" mode byte that instead feeds raw f64 bit
//! patterns (NaN, inf, subnormals) and only checks that nothing panics.
//!
//! Invariants on finite input: no panic; every point of the kept piece is
//! inside every half-space (within a rounding tolerance relative to the
//! input's magnitude) and on the triangle's plane; the piece's area never
//! exceeds the triangle's; the piece is convex.
#![no_main]

use glam::DVec3;
use libfuzzer_sys::fuzz_target;
use usdstereo::clip::{polygon_area, Clipper, HalfSpace, Tolerances};

struct Reader<'a> {
    data: &'a [u8],
}

impl Reader<'_> {
    fn i32(&mut self) -> Option<i32> {
        let (head, rest) = self.data.split_first_chunk::<4>()?;
        self.data = rest;
        Some(i32::from_le_bytes(*head))
    }
    fn f64(&mut self) -> Option<f64> {
        let (head, rest) = self.data.split_first_chunk::<8>()?;
        self.data = rest;
        Some(f64::from_le_bytes(*head))
    }
    fn coord(&mut self) -> Option<f64> {
        // 1e-4 steps in ±~2.1e5, mostly small values (the high bits of a
        // fuzzer's integers are usually zero).
        self.i32().map(|v| v as f64 * 1e-4)
    }
    fn vec(&mut self, wild: bool) -> Option<DVec3> {
        if wild {
            Some(DVec3::new(self.f64()?, self.f64()?, self.f64()?))
        } else {
            Some(DVec3::new(self.coord()?, self.coord()?, self.coord()?))
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    let wild = mode & 1 == 1;
    let mut r = Reader { data: rest };
    let (Some(a), Some(b), Some(c)) = (r.vec(wild), r.vec(wild), r.vec(wild)) else { return };
    let tri = [a, b, c];
    let mut planes = Vec::new();
    while planes.len() < 12 {
        let (Some(n), Some(h)) = (r.vec(wild), if wild { r.f64() } else { r.coord() }) else { break };
        planes.push(HalfSpace { normal: n, offset: h });
    }
    let tol = Tolerances::default();
    let mut clipper = Clipper::default();
    let piece = clipper.clip_triangle(tri, &planes, &tol).map(|p| p.to_vec());
    if wild {
        return; // only "no panic" for non-finite input
    }
    let Some(piece) = piece else { return };
    assert!(piece.len() >= 3, "a kept piece is a polygon");
    let scale = tri.iter().map(|p| p.abs().max_element()).fold(1.0, f64::max);
    for plane in &planes {
        let len = plane.normal.length();
        if len == 0.0 {
            continue;
        }
        let slack = 1e-9 * (scale + plane.offset.abs() / len);
        for p in &piece {
            let d = plane.signed_distance(*p) / len;
            assert!(d <= slack, "point {p} is {d} outside plane {plane:?} (slack {slack})");
        }
    }
    // On the triangle's plane. The plane of a sliver triangle is itself
    // ill-conditioned: its computed normal is off by about
    // eps·|edge|²/|n| (a first crash of this target, kept as a seed and as a
    // case in tests/integration/properties.rs), so the slack grows with it.
    let n = (b - a).cross(c - a);
    let nl = n.length();
    let plane_slack = 1e-9 * scale + 1e-12 * scale * scale * scale / nl;
    for p in &piece {
        let off = n.dot(*p - a) / nl;
        assert!(off.abs() <= plane_slack, "point {p} is {off} off the triangle's plane (slack {plane_slack})");
    }
    let tri_area = polygon_area(&tri);
    let area = polygon_area(&piece);
    assert!(area <= tri_area * (1.0 + 1e-9) + 1e-12 * scale * scale, "area grew: {area} > {tri_area}");
    // Convex: every turn has the same sign as the triangle's normal (up to
    // rounding for nearly collinear vertices).
    let m = piece.len();
    for i in 0..m {
        let (p, q, s) = (piece[i], piece[(i + 1) % m], piece[(i + 2) % m]);
        let turn = (q - p).cross(s - q).dot(n / nl);
        let size = (q - p).length() * (s - q).length();
        assert!(turn >= -1e-7 * size - 1e-12 * scale * scale, "reflex turn {turn} at vertex {} of {piece:?}", (i + 1) % m);
    }
});
