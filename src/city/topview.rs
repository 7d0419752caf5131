//! The city seen from above (the left of the paper's fig. 2): building
//! footprints shaded by height, streets, every frame's seen region of the
//! ground, the eye frusta of the first and last frames, the limit lines
//! (`sff · z_MPP`), the footprints the city keeps out of (the set's prims in
//! orange, its flat ground in green) and the camera path. Drawn with plotters
//! on an RGB buffer and encoded by the one PNG encoder ([`crate::picture`]).

use glam::{DVec2, DVec3};
use plotters::prelude::*;

use super::{City, Ground};
use crate::picture::Raster;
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
    fn px(&self, q: DVec2) -> (i32, i32) {
        // Image y grows downward; flip the ground's second axis.
        (((q.x - self.min.x) * self.scale).round() as i32, (self.height as f64 - (q.y - self.min.y) * self.scale).round() as i32)
    }

    fn polygon(&self, pts: &[DVec2]) -> Vec<(i32, i32)> {
        pts.iter().map(|p| self.px(*p)).collect()
    }

    /// The outline of a polygon, closed.
    fn outline(&self, pts: &[DVec2]) -> Vec<(i32, i32)> {
        let mut ring = self.polygon(pts);
        ring.extend(ring.first().copied());
        ring
    }
}

fn rgba(r: u8, g: u8, b: u8, a: u8) -> RGBAColor {
    RGBAColor(r, g, b, a as f64 / 255.0)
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
    let mut rgb = vec![0u8; 3 * WIDTH as usize * height as usize];
    draw(&view, city, rigs, &seen_polys, &path_pts, Raster::new(&mut rgb, WIDTH, height).into_drawing_area()).map_err(|e| err(e.to_string()))?;
    let png = crate::picture::encode_png(WIDTH, height, png::ColorType::Rgb, &rgb).map_err(err)?;
    crate::output::write_atomic(path, &png).map_err(|e| err(e.reason().to_string()))
}

/// Draws the top view: seen regions, streets and sidewalks, buildings, the
/// first and last frames' eye frusta with their limit lines, the camera path.
fn draw(view: &View, city: &City, rigs: &[StereoRig], seen_polys: &[Vec<DVec2>], path_pts: &[DVec2], root: DrawingArea<Raster<'_>, plotters::coord::Shift>) -> Result<(), DrawingAreaErrorKind<<Raster<'static> as DrawingBackend>::ErrorType>> {
    let g = &city.ground;
    let world = &city.volumes.world;
    root.fill(&RGBColor(250, 250, 247))?;
    for poly in seen_polys {
        root.draw(&Polygon::new(view.polygon(poly), rgba(120, 170, 230, 10).filled()))?;
    }
    // Streets and sidewalks: their faces that look up.
    let up = g.axes().2;
    for b in &city.blocks {
        for (solids, color) in [(&b.streets, RGBColor(70, 70, 75)), (&b.sidewalks, RGBColor(185, 185, 180))] {
            for s in solids.iter() {
                for f in &s.faces {
                    if face_normal(&f.points).dot(up) > 0.5 {
                        let poly: Vec<DVec2> = f.points.iter().map(|p| g.to_uv(*p)).collect();
                        root.draw(&Polygon::new(view.polygon(&poly), color.filled()))?;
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
        root.draw(&Polygon::new(view.polygon(&poly), RGBColor(shade, shade, (shade as f64 * 1.05).min(255.0) as u8).filled()))?;
    }
    // What the city keeps out of: the set's boxes (with the margin) on the
    // ground; flat ground first, so solid prims stand out on it.
    for flat in [true, false] {
        for f in city.keep_out.footprints.iter().filter(|f| f.flat == flat) {
            let (p, q) = (g.to_uv(f.bounds.min), g.to_uv(f.bounds.max));
            let (lo, hi) = (p.min(q), p.max(q));
            let poly = [DVec2::new(lo.x, lo.y), DVec2::new(hi.x, lo.y), DVec2::new(hi.x, hi.y), DVec2::new(lo.x, hi.y)];
            let (fill, line) = if flat { ((90, 170, 90, 60), (60, 140, 60, 200)) } else { ((240, 140, 30, 110), (200, 100, 10, 255)) };
            let corners = view.polygon(&poly);
            let mut outline = corners.clone();
            outline.push(corners[0]);
            root.draw(&Polygon::new(corners, rgba(fill.0, fill.1, fill.2, fill.3).filled()))?;
            root.draw(&PathElement::new(outline, rgba(line.0, line.1, line.2, line.3).stroke_width(1)))?;
        }
    }
    // First and last frames: eye frusta and the limit line.
    for (k, (rig, lim)) in [(rigs.first(), city.limits.first()), (rigs.last(), city.limits.last())].into_iter().enumerate() {
        let (Some(rig), Some(lim)) = (rig, lim) else { continue };
        let frusta = rig.frusta();
        for (eye, col) in [(frusta.left_eye, (200, 40, 40)), (frusta.right_eye, (20, 150, 170))] {
            let wedge = on_ground(rig, &eye, &[nearer_than(lim.limit)], g, world);
            if wedge.len() >= 3 {
                root.draw(&PathElement::new(view.outline(&wedge), rgba(col.0, col.1, col.2, if k == 0 { 230 } else { 120 }).stroke_width(2)))?;
            }
            // The limit: the part of the wedge on the plane d = limit.
            let band = on_ground(rig, &eye, &[nearer_than(lim.limit), farther_than(lim.limit * 0.999)], g, world);
            if band.len() >= 3 {
                root.draw(&Polygon::new(view.polygon(&band), RGBColor(230, 30, 30).filled()))?;
                root.draw(&PathElement::new(view.outline(&band), RGBColor(230, 30, 30).stroke_width(3)))?;
            }
        }
    }
    // The camera path, from a dot at its start.
    if path_pts.len() >= 2 {
        root.draw(&PathElement::new(view.polygon(path_pts), RGBColor(20, 20, 20).stroke_width(3)))?;
    }
    if let Some(start) = path_pts.first() {
        root.draw(&Circle::new(view.px(*start), 6, RGBColor(20, 20, 20).filled()))?;
    }
    root.present()
}

fn face_normal(points: &[DVec3]) -> DVec3 {
    let mut n = DVec3::ZERO;
    for j in 1..points.len().saturating_sub(1) {
        n += (points[j] - points[0]).cross(points[j + 1] - points[0]);
    }
    n.normalize_or_zero()
}
