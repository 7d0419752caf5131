//! The layer `usdstereo city` writes: `/City` (kind assembly) with one
//! `Block_NNNN` (group) per street-grid cell holding `Buildings`, `Streets`
//! and `Sidewalks` meshes (components), materials under `/City/Looks`.
//!
//! Every mesh is closed: each of its solids (a building box, a convex street
//! piece) shares its corner points between faces, welded by position, so
//! every edge has exactly two faces. Facades carry UVs in storeys and window
//! bays, roofs and ground in metres; `GeomSubset`s bind each facade style.

use glam::{DVec2, DVec3};
use serde_json::{json, Value as Json};

use crate::layer::{Attribute, Data, Layer, LayerMetadata, Prim};
use crate::city::{City, Solid, Surface};

/// The root prim of every city layer.
pub const CITY_ROOT: &str = "/City";

/// Whether a prim path lies under [`CITY_ROOT`].
pub fn is_city_prim(path: &str) -> bool {
    path.strip_prefix(CITY_ROOT).is_some_and(|rest| rest.starts_with('/'))
}

/// Points closer than this fraction of a solid's size are the same point.
pub const WELD_FRACTION: f64 = 1e-9;

/// Materials: name, surface, diffuse colour, roughness.
const MATERIALS: [(&str, Surface, [f64; 3], f64); 6] = [
    ("Facade_Stone", Surface::Facade(0), [0.72, 0.66, 0.58], 0.8),
    ("Facade_Brick", Surface::Facade(1), [0.62, 0.34, 0.27], 0.85),
    ("Facade_Glass", Surface::Facade(2), [0.35, 0.45, 0.55], 0.25),
    ("Roof", Surface::Roof, [0.32, 0.32, 0.34], 0.9),
    ("Street", Surface::Street, [0.18, 0.18, 0.2], 0.95),
    ("Sidewalk", Surface::Sidewalk, [0.6, 0.6, 0.58], 0.9),
];

fn material_path(s: Surface) -> String {
    let name = MATERIALS.iter().find(|m| m.1 == s).map(|m| m.0).unwrap_or("Roof");
    format!("/City/Looks/{name}")
}

/// A mesh being assembled from solids.
#[derive(Default)]
struct MeshBuilder {
    points: Vec<DVec3>,
    counts: Vec<i32>,
    indices: Vec<i32>,
    uvs: Vec<DVec2>,
    surfaces: Vec<Surface>,
}

impl MeshBuilder {
    fn add(&mut self, solid: &Solid) {
        // Weld within the solid only: separate solids stay separate shells.
        // Solids are small (a box has 24 face corners), so a linear search
        // over this solid's points is cheaper than hashing.
        let all: Vec<DVec3> = solid.faces.iter().flat_map(|f| f.points.iter().copied()).collect();
        let size = crate::clip::Aabb::from_points(all.iter().copied()).half_extent().length().max(1e-300);
        let tol = WELD_FRACTION * size;
        let first = self.points.len();
        for f in &solid.faces {
            self.counts.push(f.points.len() as i32);
            self.surfaces.push(f.surface);
            for (p, uv) in f.points.iter().zip(&f.uvs) {
                let i = match self.points[first..].iter().position(|q| q.distance(*p) <= tol) {
                    Some(k) => (first + k) as i32,
                    None => {
                        self.points.push(*p);
                        (self.points.len() - 1) as i32
                    }
                };
                self.indices.push(i);
                self.uvs.push(*uv);
            }
        }
    }

    fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }

    /// The Mesh prim (and its material subsets).
    fn prims(&self, path: &str, kind: &str) -> Vec<Prim> {
        let bounds = crate::clip::Aabb::from_points(self.points.iter().copied());
        let mut mesh = Prim::def(path, "Mesh")
            .kind(kind)
            .attr(Attribute::new("points", "point3f[]").default(Data::points(&self.points)))
            .attr(Attribute::new("faceVertexCounts", "int[]").default(Data::ints(self.counts.clone())))
            .attr(Attribute::new("faceVertexIndices", "int[]").default(Data::ints(self.indices.clone())))
            .attr(Attribute::new("extent", "float3[]").default(Data::points(&[bounds.min, bounds.max])))
            .attr(Attribute::new("subdivisionScheme", "token").uniform().default(Data::token("none")))
            .attr(
                Attribute::new("primvars:st", "texCoord2f[]")
                    .default(Data::F32 { values: self.uvs.iter().flat_map(|u| [u.x as f32, u.y as f32]).collect(), shape: vec![self.uvs.len(), 2] })
                    .meta("interpolation", json!("faceVarying")),
            );
        let mut kinds: Vec<Surface> = self.surfaces.clone();
        kinds.sort();
        kinds.dedup();
        let mut out = Vec::new();
        if kinds.len() == 1 {
            mesh = mesh.api("MaterialBindingAPI").rel("material:binding", &[&material_path(kinds[0])]);
            out.push(mesh);
            return out;
        }
        mesh = mesh.attr(Attribute::new("subsetFamily:materialBind:familyType", "token").uniform().default(Data::token("nonOverlapping")));
        out.push(mesh);
        for s in kinds {
            let faces: Vec<i32> = self.surfaces.iter().enumerate().filter(|(_, x)| **x == s).map(|(i, _)| i as i32).collect();
            let name = material_path(s).rsplit('/').next().unwrap().to_string();
            out.push(
                Prim::def(&format!("{path}/{name}"), "GeomSubset")
                    .api("MaterialBindingAPI")
                    .attr(Attribute::new("elementType", "token").uniform().default(Data::token("face")))
                    .attr(Attribute::new("familyName", "token").uniform().default(Data::token("materialBind")))
                    .attr(Attribute::new("indices", "int[]").default(Data::ints(faces)))
                    .rel("material:binding", &[&material_path(s)]),
            );
        }
        out
    }
}

fn materials() -> Vec<Prim> {
    let mut out = vec![Prim::def("/City/Looks", "Scope")];
    for (name, _, color, roughness) in MATERIALS {
        let path = format!("/City/Looks/{name}");
        out.push(Prim::def(&path, "Material").attr(Attribute::new("outputs:surface", "token").connect(&format!("{path}/Surface.outputs:surface"))));
        out.push(
            Prim::def(&format!("{path}/Surface"), "Shader")
                .attr(Attribute::new("info:id", "token").uniform().default(Data::token("UsdPreviewSurface")))
                .attr(Attribute::new("inputs:diffuseColor", "color3f").default(Data::Json(json!(color))))
                .attr(Attribute::new("inputs:roughness", "float").default(Data::Json(json!(roughness))))
                .attr(Attribute::new("outputs:surface", "token")),
        );
    }
    out
}

/// Builds the city layer; `metadata` carries the shot's units and axes,
/// `parameters` goes to `customLayerData`.
pub fn build(city: &City, mut metadata: LayerMetadata, parameters: Json) -> Layer {
    metadata.default_prim = Some("City".into());
    metadata.custom_layer_data = json!({ "usdstereo": parameters });
    let mut prims = vec![Prim::def("/City", "Xform").kind("assembly")];
    prims.extend(materials());
    let mut blocks: Vec<_> = city.blocks.iter().collect();
    blocks.sort_by_key(|b| (b.cell.1, b.cell.0));
    for (n, b) in blocks.iter().enumerate() {
        let path = format!("/City/Block_{n:04}");
        prims.push(Prim::def(&path, "Xform").kind("group").custom("usdstereo:cell", json!([b.cell.0, b.cell.1])));
        let mut buildings = MeshBuilder::default();
        for bd in &b.buildings {
            for s in bd.solids(&city.ground) {
                buildings.add(&s);
            }
        }
        let mut streets = MeshBuilder::default();
        for s in &b.streets {
            streets.add(s);
        }
        let mut walks = MeshBuilder::default();
        for s in &b.sidewalks {
            walks.add(s);
        }
        for (m, name) in [(buildings, "Buildings"), (streets, "Streets"), (walks, "Sidewalks")] {
            if !m.is_empty() {
                prims.extend(m.prims(&format!("{path}/{name}"), "component"));
            }
        }
    }
    Layer { metadata, prims }
}

impl City {
    /// About how many points and triangles the layer holds (boxes of 8
    /// points and 12 triangles, fanned street and sidewalk faces), for the
    /// summary line.
    pub fn approximate_size(&self) -> (usize, usize) {
        let (mut points, mut triangles) = (0usize, 0usize);
        for b in &self.blocks {
            for building in &b.buildings {
                points += 8 * building.boxes.len();
                triangles += 12 * building.boxes.len();
            }
            for s in b.streets.iter().chain(&b.sidewalks) {
                for f in &s.faces {
                    points += f.points.len();
                    triangles += f.points.len().saturating_sub(2);
                }
            }
        }
        (points, triangles)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::city::{Building, Ground};
    use crate::scene::UpAxis;
    use std::collections::HashMap;

    #[test]
    fn welded_boxes_are_closed() {
        let g = Ground { up_axis: UpAxis::Y, height: 0.0, scale: 1.0 };
        let b = Building { boxes: vec![g.aabb((0.0, 2.0), (0.0, 3.0), (0.0, 4.0)), g.aabb((0.5, 1.5), (0.5, 2.5), (4.0, 6.0))], facade: 1, height: 6.0 };
        let mut m = MeshBuilder::default();
        for s in b.solids(&g) {
            m.add(&s);
        }
        assert_eq!(m.points.len(), 16, "8 corners per box");
        let mut edges: HashMap<(i32, i32), i32> = HashMap::new();
        let mut at = 0;
        for &c in &m.counts {
            let f = &m.indices[at..at + c as usize];
            for k in 0..f.len() {
                *edges.entry((f[k], f[(k + 1) % f.len()])).or_default() += 1;
            }
            at += c as usize;
        }
        assert!(edges.iter().all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1)), "every edge twice, opposite ways");
    }
}
