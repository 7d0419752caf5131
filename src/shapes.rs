//! Tessellation of USD's implicit gprims (Cube, Sphere, Cylinder, Cone,
//! Capsule, Plane) into [`Mesh`]es, with USD's own parameter conventions.
//!
//! Boxes and planes are exact. Curved shapes are approximated by polygons
//! whose vertices lie on the true surface ([`SEGMENTS`] around the axis), so a
//! depth found on the tessellation is at most `r·(1 − cos(π/SEGMENTS))`
//! (0.05 % of the radius) deeper than on the true surface.

use glam::Vec3;

use crate::scene::{Mesh, Track};

/// Segments around the axis of curved shapes.
pub const SEGMENTS: usize = 96;
/// Rings from pole to pole of a sphere (and of each capsule cap, halved).
pub const RINGS: usize = 48;

/// An implicit gprim's type and parameters as authored.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(tag = "type")]
pub enum Shape {
    Cube { size: f64 },
    Sphere { radius: f64 },
    /// `radius_top == radius_bottom` for the classic Cylinder.
    Cylinder { radius_bottom: f64, radius_top: f64, height: f64, axis: String },
    Cone { radius: f64, height: f64, axis: String },
    Capsule { radius_bottom: f64, radius_top: f64, height: f64, axis: String },
    Plane { width: f64, length: f64, axis: String },
}

/// Why a shape cannot be tessellated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    #[error("{attribute} is {value}; it must be a finite number >= 0")]
    BadParameter { attribute: &'static str, value: f64 },
    #[error("axis is \"{0}\"; allowed: X, Y, Z")]
    BadAxis(String),
}

/// Maps (u, v, w) with w along the shape's axis to (x, y, z).
fn axis_map(axis: &str) -> Result<fn(f32, f32, f32) -> Vec3, ShapeError> {
    match axis {
        "X" => Ok(|u, v, w| Vec3::new(w, u, v)),
        "Y" => Ok(|u, v, w| Vec3::new(v, w, u)),
        "Z" => Ok(|u, v, w| Vec3::new(u, v, w)),
        other => Err(ShapeError::BadAxis(other.into())),
    }
}

fn check(attribute: &'static str, value: f64) -> Result<f32, ShapeError> {
    if value.is_finite() && value >= 0.0 {
        Ok(value as f32)
    } else {
        Err(ShapeError::BadParameter { attribute, value })
    }
}

/// A surface of revolution from a profile of (radius, height) pairs, bottom
/// to top; rings of radius 0 collapse to one pole vertex.
fn revolve(profile: &[(f32, f32)], map: fn(f32, f32, f32) -> Vec3) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut points = Vec::new();
    let mut ring_start = Vec::new();
    for &(r, h) in profile {
        ring_start.push(points.len() as u32);
        if r == 0.0 {
            points.push(map(0.0, 0.0, h));
        } else {
            for s in 0..SEGMENTS {
                let a = std::f64::consts::TAU * s as f64 / SEGMENTS as f64;
                points.push(map(r * a.cos() as f32, r * a.sin() as f32, h));
            }
        }
    }
    let idx = |ring: usize, s: usize| -> u32 {
        if profile[ring].0 == 0.0 {
            ring_start[ring]
        } else {
            ring_start[ring] + (s % SEGMENTS) as u32
        }
    };
    let mut tris = Vec::new();
    for ring in 0..profile.len() - 1 {
        for s in 0..SEGMENTS {
            let (a, b, c, d) = (idx(ring, s), idx(ring, s + 1), idx(ring + 1, s + 1), idx(ring + 1, s));
            if a != b {
                tris.push([a, b, c]);
            }
            if c != d {
                tris.push([a, c, d]);
            }
        }
    }
    (points, tris)
}

/// The closed tessellation of `shape` in its local space.
pub fn tessellate(source: String, shape: &Shape) -> Result<Mesh, ShapeError> {
    let (points, triangles) = match shape {
        Shape::Cube { size } => {
            let h = 0.5 * check("size", *size)?;
            let points: Vec<Vec3> = (0..8)
                .map(|i| Vec3::new(if i & 1 == 0 { -h } else { h }, if i & 2 == 0 { -h } else { h }, if i & 4 == 0 { -h } else { h }))
                .collect();
            // Counter-clockwise seen from outside.
            let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
            let tris = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
            (points, tris)
        }
        Shape::Sphere { radius } => {
            let r = check("radius", *radius)?;
            let profile: Vec<(f32, f32)> = (0..=RINGS)
                .map(|i| {
                    let phi = std::f64::consts::PI * i as f64 / RINGS as f64;
                    let (s, c) = phi.sin_cos();
                    if i == 0 || i == RINGS { (0.0, -r * c as f32) } else { (r * s as f32, -r * c as f32) }
                })
                .collect();
            revolve(&profile, axis_map("Z")?)
        }
        Shape::Cylinder { radius_bottom, radius_top, height, axis } => {
            let (rb, rt, h) = (check("radiusBottom", *radius_bottom)?, check("radiusTop", *radius_top)?, check("height", *height)?);
            revolve(&[(0.0, -h / 2.0), (rb, -h / 2.0), (rt, h / 2.0), (0.0, h / 2.0)], axis_map(axis)?)
        }
        Shape::Cone { radius, height, axis } => {
            let (r, h) = (check("radius", *radius)?, check("height", *height)?);
            revolve(&[(0.0, -h / 2.0), (r, -h / 2.0), (0.0, h / 2.0)], axis_map(axis)?)
        }
        Shape::Capsule { radius_bottom, radius_top, height, axis } => {
            let (rb, rt, h) = (check("radiusBottom", *radius_bottom)?, check("radiusTop", *radius_top)?, check("height", *height)?);
            let half_rings = RINGS / 2;
            let mut profile = Vec::new();
            for i in 0..=half_rings {
                let phi = std::f64::consts::FRAC_PI_2 * i as f64 / half_rings as f64;
                let (s, c) = phi.sin_cos();
                profile.push(((rb as f64 * s) as f32, -h / 2.0 - (rb as f64 * c) as f32));
            }
            for i in 0..=half_rings {
                let phi = std::f64::consts::FRAC_PI_2 * i as f64 / half_rings as f64;
                let (s, c) = phi.sin_cos();
                profile.push(((rt as f64 * c) as f32, h / 2.0 + (rt as f64 * s) as f32));
            }
            profile[0].0 = 0.0;
            let last = profile.len() - 1;
            profile[last].0 = 0.0;
            revolve(&profile, axis_map(axis)?)
        }
        Shape::Plane { width, length, axis } => {
            let (w, l) = (check("width", *width)? / 2.0, check("length", *length)? / 2.0);
            let map = axis_map(axis)?;
            let points = vec![map(-w, -l, 0.0), map(w, -l, 0.0), map(w, l, 0.0), map(-w, l, 0.0)];
            (points, vec![[0, 1, 2], [0, 2, 3]])
        }
    };
    Mesh::from_triangles(source, Track::Static(points), triangles)
        .map_err(|_| ShapeError::BadParameter { attribute: "parameters", value: f64::NAN })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed(m: &Mesh) -> bool {
        // Every undirected edge is shared by exactly two triangles, in
        // opposite directions.
        let mut edges = std::collections::HashMap::new();
        for t in &m.triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                *edges.entry((a, b)).or_insert(0) += 1;
            }
        }
        edges.iter().all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1))
    }

    #[test]
    fn cube_is_exact_and_closed() {
        let m = tessellate("/c".into(), &Shape::Cube { size: 2.0 }).unwrap();
        assert_eq!(m.triangles.len(), 12);
        assert!(closed(&m));
        let b = m.bounds.at(0);
        assert_eq!((b.min.x, b.max.z), (-1.0, 1.0));
    }

    #[test]
    fn curved_shapes_are_closed_and_sized() {
        for shape in [
            Shape::Sphere { radius: 3.0 },
            Shape::Cylinder { radius_bottom: 1.0, radius_top: 1.0, height: 4.0, axis: "Y".into() },
            Shape::Cone { radius: 1.0, height: 2.0, axis: "X".into() },
            Shape::Capsule { radius_bottom: 0.5, radius_top: 0.5, height: 1.0, axis: "Z".into() },
        ] {
            let m = tessellate("/s".into(), &shape).unwrap();
            assert!(closed(&m), "{shape:?}");
        }
        let m = tessellate("/s".into(), &Shape::Cylinder { radius_bottom: 1.0, radius_top: 1.0, height: 4.0, axis: "Y".into() }).unwrap();
        let b = m.bounds.at(0);
        assert_eq!((b.min.y, b.max.y), (-2.0, 2.0));
        let m = tessellate("/s".into(), &Shape::Capsule { radius_bottom: 0.5, radius_top: 0.5, height: 1.0, axis: "Z".into() }).unwrap();
        assert!((m.bounds.at(0).max.z - 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_parameters_are_refused() {
        assert!(tessellate("/s".into(), &Shape::Sphere { radius: f64::NAN }).is_err());
        assert_eq!(
            tessellate("/s".into(), &Shape::Cone { radius: 1.0, height: 1.0, axis: "W".into() }).unwrap_err(),
            ShapeError::BadAxis("W".into())
        );
    }
}
