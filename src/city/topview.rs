//! The city seen from above (the left of the paper's fig. 2): building
//! footprints shaded by height, streets, every frame's seen region of the
//! ground, the eye frusta of the first and last frames, the limit lines
//! (`sff · z_MPP`), the footprints the city keeps out of (the set's prims in
//! orange, its flat ground in green) and the camera path.

use glam::{DVec2, DVec3};
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

use super::{City, Ground};
use crate::frustum::{farther_than, nearer_than, ConvexVolume};
use crate::rig::StereoRig;

/// Image width in pixels.
pub const WIDTH: u32 = 1400;

#[derive(Debug, thiserror::Error)]
#[error("cannot write the top view {path}: {reason}")]
pub struct TopViewError {
    pub path: String,
    pub reason: String,
}

struct View {
    min: DVec2,
    scale: f64,
    height: u32,
}

impl View {
    fn px(&self, q: DVec2) -> (f32, f32) {
        // Image y grows downward; flip the ground's second axis.
        (((q.x - self.min.x) * self.scale) as f32, (self.height as f64 - (q.y - self.min.y) * self.scale) as f32)
    }
}

fn polygon(view: &View, pts: &[DVec2]) -> Option<tiny_skia::Path> {
    let mut pb = PathBuilder::new();
    let (x, y) = view.px(*pts.first()?);
    pb.move_to(x, y);
    for p in &pts[1..] {
        let (x, y) = view.px(*p);
        pb.line_to(x, y);
    }
    pb.close();
    pb.finish()
}

fn paint(r: u8, g: u8, b: u8, a: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(Color::from_rgba8(r, g, b, a));
    p.anti_alias = true;
    p
}

/// A frame's eye frustum (or part of it) cut by the ground plane, on the ground.
fn on_ground(rig: &StereoRig, eye: &crate::frustum::Frustum, extra: &[crate::clip::HalfSpace], ground: &Ground, world: &crate::clip::Aabb) -> Vec<DVec2> {
    let v = ConvexVolume::new(eye.planes().iter().chain(extra).map(|h| h.pushed_forward(&rig.rig_to_world)).collect());
    v.section_with(&ground.plane(), world).into_iter().map(|p| ground.to_uv(p)).collect()
}

/// Draws the top view and writes it as PNG (atomically).
pub fn write(city: &City, rigs: &[StereoRig], path: &std::path::Path) -> Result<(), TopViewError> {
    let g = &city.ground;
    let world = &city.volumes.world;
    let err = |reason: String| TopViewError { path: path.display().to_string(), reason };
    // Extent: every seen region plus the camera path.
    let mut seen_polys = Vec::new();
    for s in &city.volumes.seen {
        let poly: Vec<DVec2> = s.volume.section_with(&g.plane(), world).into_iter().map(|p| g.to_uv(p)).collect();
        if poly.len() >= 3 {
            seen_polys.push(poly);
        }
    }
    let path_pts: Vec<DVec2> = rigs.iter().map(|r| g.to_uv(r.rig_to_world.translation)).collect();
    let all = seen_polys.iter().flatten().chain(path_pts.iter());
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for p in all {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let pad = 0.04 * (hi - lo).max_element().max(1e-9);
    lo -= DVec2::splat(pad);
    hi += DVec2::splat(pad);
    let scale = WIDTH as f64 / (hi.x - lo.x);
    let height = (((hi.y - lo.y) * scale).ceil() as u32).clamp(200, 4 * WIDTH);
    let view = View { min: lo, scale, height };
    let mut pm = Pixmap::new(WIDTH, height).ok_or_else(|| err("image too large".into()))?;
    pm.fill(Color::from_rgba8(250, 250, 247, 255));
    let id = Transform::identity();

    for poly in &seen_polys {
        if let Some(p) = polygon(&view, poly) {
            pm.fill_path(&p, &paint(120, 170, 230, 10), FillRule::Winding, id, None);
        }
    }
    // Streets and sidewalks: their faces that look up.
    let up = g.axes().2;
    for b in &city.blocks {
        for (solids, color) in [(&b.streets, (70, 70, 75)), (&b.sidewalks, (185, 185, 180))] {
            for s in solids.iter() {
                for f in &s.faces {
                    if face_normal(&f.points).dot(up) > 0.5 {
                        let poly: Vec<DVec2> = f.points.iter().map(|p| g.to_uv(*p)).collect();
                        if let Some(p) = polygon(&view, &poly) {
                            pm.fill_path(&p, &paint(color.0, color.1, color.2, 255), FillRule::Winding, id, None);
                        }
                    }
                }
            }
        }
    }
    // Buildings: footprint of the lowest tier, darker when taller.
    let tallest = city.blocks.iter().flat_map(|b| &b.buildings).map(|b| b.height).fold(1e-9, f64::max);
    for b in city.blocks.iter().flat_map(|b| &b.buildings) {
        let base = b.boxes[0];
        let (p, q) = (g.to_uv(base.min), g.to_uv(base.max));
        let poly = [DVec2::new(p.x, p.y), DVec2::new(q.x, p.y), DVec2::new(q.x, q.y), DVec2::new(p.x, q.y)];
        let t = (b.height / tallest).sqrt();
        let shade = (200.0 - 150.0 * t) as u8;
        if let Some(path) = polygon(&view, &poly) {
            pm.fill_path(&path, &paint(shade, shade, (shade as f64 * 1.05).min(255.0) as u8, 255), FillRule::Winding, id, None);
        }
    }
    // What the city keeps out of: the set's boxes (with the margin) on the
    // ground; flat ground first, so solid prims stand out on it.
    for flat in [true, false] {
        for f in city.keep_out.footprints.iter().filter(|f| f.flat == flat) {
            let (p, q) = (g.to_uv(f.bounds.min), g.to_uv(f.bounds.max));
            let (lo, hi) = (p.min(q), p.max(q));
            let poly = [DVec2::new(lo.x, lo.y), DVec2::new(hi.x, lo.y), DVec2::new(hi.x, hi.y), DVec2::new(lo.x, hi.y)];
            let (fill, line) = if flat { ((90, 170, 90, 60), (60, 140, 60, 200)) } else { ((240, 140, 30, 110), (200, 100, 10, 255)) };
            if let Some(path) = polygon(&view, &poly) {
                pm.fill_path(&path, &paint(fill.0, fill.1, fill.2, fill.3), FillRule::Winding, id, None);
                pm.stroke_path(&path, &paint(line.0, line.1, line.2, line.3), &Stroke { width: 1.0, ..Stroke::default() }, id, None);
            }
        }
    }
    // First and last frames: eye frusta and the limit line.
    let stroke = |w: f32| Stroke { width: w, ..Stroke::default() };
    for (k, (rig, lim)) in [(rigs.first(), city.limits.first()), (rigs.last(), city.limits.last())].into_iter().enumerate() {
        let (Some(rig), Some(lim)) = (rig, lim) else { continue };
        let frusta = rig.frusta();
        for (eye, col) in [(frusta.left_eye, (200, 40, 40)), (frusta.right_eye, (20, 150, 170))] {
            let wedge = on_ground(rig, &eye, &[nearer_than(lim.limit)], g, world);
            if let Some(p) = polygon(&view, &wedge) {
                pm.stroke_path(&p, &paint(col.0, col.1, col.2, if k == 0 { 230 } else { 120 }), &stroke(1.5), id, None);
            }
            // The limit: the part of the wedge on the plane d = limit.
            let band = on_ground(rig, &eye, &[nearer_than(lim.limit), farther_than(lim.limit * 0.999)], g, world);
            if let Some(p) = polygon(&view, &band) {
                pm.fill_path(&p, &paint(230, 30, 30, 255), FillRule::Winding, id, None);
                pm.stroke_path(&p, &paint(230, 30, 30, 255), &stroke(3.0), id, None);
            }
        }
    }
    // The camera path.
    if path_pts.len() >= 2 {
        let mut pb = PathBuilder::new();
        let (x, y) = view.px(path_pts[0]);
        pb.move_to(x, y);
        for p in &path_pts[1..] {
            let (x, y) = view.px(*p);
            pb.line_to(x, y);
        }
        if let Some(p) = pb.finish() {
            pm.stroke_path(&p, &paint(20, 20, 20, 255), &stroke(3.0), id, None);
        }
    }
    let (x, y) = view.px(path_pts[0]);
    if let Some(c) = PathBuilder::from_circle(x, y, 6.0) {
        pm.fill_path(&c, &paint(20, 20, 20, 255), FillRule::Winding, id, None);
    }
    let png = pm.encode_png().map_err(|e| err(e.to_string()))?;
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| err(e.to_string()))?;
    std::io::Write::write_all(&mut tmp, &png).map_err(|e| err(e.to_string()))?;
    tmp.persist(path).map_err(|e| err(e.error.to_string()))?;
    Ok(())
}

fn face_normal(points: &[DVec3]) -> DVec3 {
    let mut n = DVec3::ZERO;
    for j in 1..points.len().saturating_sub(1) {
        n += (points[j] - points[0]).cross(points[j + 1] - points[0]);
    }
    n.normalize_or_zero()
}
