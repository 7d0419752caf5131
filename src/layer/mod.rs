//! A USD layer described as data: prims, attributes (defaults and time
//! samples), relationships and layer metadata. The bridge authors it with
//! pxr's Sdf API; nothing here knows about stereo, and the bridge knows
//! nothing but this description (see `python_bridge/PROTOCOL.md`).
//!
//! The modules that own a concept build its prims: `annotate::layer`
//! (floating windows, guides, eye cameras), `city::layer` (the generated
//! city); this module depends on nothing of the crate.
//!
//! Values are small JSON values (tokens, scalars, short tuples) or typed
//! binary arrays ([`Data`]); big arrays never become JSON numbers.

use glam::{DAffine3, DMat4, DVec3};
use serde_json::{json, Value as Json};

/// Typed value data. Arrays carry their shape; the bridge turns them into the
/// attribute's Sdf type (`point3f[]` from an `[n, 3]` f32 array, say).
#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    Json(Json),
    F32 { values: Vec<f32>, shape: Vec<usize> },
    F64 { values: Vec<f64>, shape: Vec<usize> },
    I32 { values: Vec<i32>, shape: Vec<usize> },
}

impl Data {
    pub fn token(s: &str) -> Data {
        Data::Json(Json::String(s.into()))
    }

    /// A scalar float; non-finite values are sent as the strings `inf`,
    /// `-inf`, `nan` (JSON has no such numbers).
    pub fn float(v: f64) -> Data {
        Data::Json(float_json(v))
    }

    pub fn points(points: &[DVec3]) -> Data {
        Data::F32 {
            values: points.iter().flat_map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
            shape: vec![points.len(), 3],
        }
    }

    pub fn ints(values: Vec<i32>) -> Data {
        let n = values.len();
        Data::I32 { values, shape: vec![n] }
    }

    /// A `matrix4d` in USD's row-vector layout (translation in the last row).
    pub fn matrix(m: &DAffine3) -> Data {
        Data::F64 { values: DMat4::from(*m).to_cols_array().to_vec(), shape: vec![4, 4] }
    }
}

/// A JSON number, or a string for non-finite values.
pub fn float_json(v: f64) -> Json {
    if v.is_finite() {
        json!(v)
    } else if v.is_nan() {
        json!("nan")
    } else if v > 0.0 {
        json!("inf")
    } else {
        json!("-inf")
    }
}

/// An attribute's time samples.
#[derive(Clone, Debug, PartialEq)]
pub struct Samples {
    pub times: Vec<f64>,
    pub values: Vec<Data>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Attribute {
    pub name: String,
    /// Sdf value type name, e.g. `point3f[]`, `token`, `matrix4d`.
    pub type_name: String,
    pub uniform: bool,
    pub default: Option<Data>,
    pub samples: Option<Samples>,
    /// Target of an attribute connection (`/Mat/Shader.outputs:surface`).
    pub connection: Option<String>,
    /// Attribute metadata (e.g. `interpolation` of a primvar).
    pub metadata: Vec<(String, Json)>,
}

impl Attribute {
    pub fn new(name: &str, type_name: &str) -> Attribute {
        Attribute {
            name: name.into(),
            type_name: type_name.into(),
            uniform: false,
            default: None,
            samples: None,
            connection: None,
            metadata: vec![],
        }
    }

    pub fn uniform(mut self) -> Self {
        self.uniform = true;
        self
    }

    pub fn default(mut self, d: Data) -> Self {
        self.default = Some(d);
        self
    }

    pub fn samples(mut self, times: &[f64], values: Vec<Data>) -> Self {
        assert_eq!(times.len(), values.len(), "one value per time sample");
        self.samples = Some(Samples { times: times.to_vec(), values });
        self
    }

    /// Time samples when the values change over `times`, a default otherwise.
    pub fn varying(self, times: &[f64], values: Vec<Data>) -> Self {
        if values.windows(2).all(|w| w[0] == w[1]) && !values.is_empty() {
            let v = values.into_iter().next().unwrap();
            self.default(v)
        } else {
            self.samples(times, values)
        }
    }

    pub fn connect(mut self, target: &str) -> Self {
        self.connection = Some(target.into());
        self
    }

    pub fn meta(mut self, key: &str, value: Json) -> Self {
        self.metadata.push((key.into(), value));
        self
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Specifier {
    Def,
    Over,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Prim {
    pub path: String,
    pub specifier: Specifier,
    pub type_name: Option<String>,
    pub kind: Option<String>,
    pub api_schemas: Vec<String>,
    pub custom_data: Json,
    pub attributes: Vec<Attribute>,
    pub relationships: Vec<(String, Vec<String>)>,
    /// Variant selections (set, variant) authored on the prim.
    pub variant_selections: Vec<(String, String)>,
}

impl Prim {
    pub fn def(path: &str, type_name: &str) -> Prim {
        Prim {
            path: path.into(),
            specifier: Specifier::Def,
            type_name: (!type_name.is_empty()).then(|| type_name.into()),
            kind: None,
            api_schemas: vec![],
            custom_data: json!({}),
            attributes: vec![],
            relationships: vec![],
            variant_selections: vec![],
        }
    }

    pub fn over(path: &str) -> Prim {
        Prim { specifier: Specifier::Over, type_name: None, ..Prim::def(path, "") }
    }

    pub fn attr(mut self, a: Attribute) -> Self {
        self.attributes.push(a);
        self
    }

    pub fn rel(mut self, name: &str, targets: &[&str]) -> Self {
        self.relationships.push((name.into(), targets.iter().map(|s| s.to_string()).collect()));
        self
    }

    pub fn kind(mut self, kind: &str) -> Self {
        self.kind = Some(kind.into());
        self
    }

    pub fn api(mut self, schema: &str) -> Self {
        self.api_schemas.push(schema.into());
        self
    }

    pub fn custom(mut self, key: &str, value: Json) -> Self {
        self.custom_data[key] = value;
        self
    }
}

/// Layer-level metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerMetadata {
    pub up_axis: String,
    pub meters_per_unit: f64,
    pub start_time_code: f64,
    pub end_time_code: f64,
    pub time_codes_per_second: f64,
    pub frames_per_second: f64,
    pub default_prim: Option<String>,
    /// Sublayer asset paths, strongest first (review stages only).
    pub sub_layers: Vec<String>,
    pub comment: String,
    pub custom_layer_data: Json,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    pub metadata: LayerMetadata,
    pub prims: Vec<Prim>,
}

/// The JSON header and binary blobs of a layer, as the protocol sends it.
pub fn encode(layer: &Layer) -> (Json, Vec<Vec<u8>>) {
    let mut blobs = Vec::new();
    let prims: Vec<Json> = layer.prims.iter().map(|p| encode_prim(p, &mut blobs)).collect();
    let m = &layer.metadata;
    let header = json!({
        "metadata": {
            "upAxis": m.up_axis,
            "metersPerUnit": m.meters_per_unit,
            "startTimeCode": m.start_time_code,
            "endTimeCode": m.end_time_code,
            "timeCodesPerSecond": m.time_codes_per_second,
            "framesPerSecond": m.frames_per_second,
            "defaultPrim": m.default_prim,
            "subLayers": m.sub_layers,
            "comment": m.comment,
            "customLayerData": m.custom_layer_data,
        },
        "prims": prims,
    });
    (header, blobs)
}

fn encode_data(d: &Data, blobs: &mut Vec<Vec<u8>>) -> Json {
    let mut blob = |bytes: Vec<u8>, dtype: &str, shape: &[usize]| {
        blobs.push(bytes);
        json!({"blob": blobs.len() - 1, "dtype": dtype, "shape": shape})
    };
    match d {
        Data::Json(v) => json!({"json": v}),
        Data::F32 { values, shape } => blob(values.iter().flat_map(|v| v.to_le_bytes()).collect(), "f32", shape),
        Data::F64 { values, shape } => blob(values.iter().flat_map(|v| v.to_le_bytes()).collect(), "f64", shape),
        Data::I32 { values, shape } => blob(values.iter().flat_map(|v| v.to_le_bytes()).collect(), "i32", shape),
    }
}

fn encode_prim(p: &Prim, blobs: &mut Vec<Vec<u8>>) -> Json {
    let attributes: Vec<Json> = p
        .attributes
        .iter()
        .map(|a| {
            let samples = a.samples.as_ref().map(|s| {
                json!({
                    "times": s.times,
                    "values": s.values.iter().map(|v| encode_data(v, blobs)).collect::<Vec<_>>(),
                })
            });
            json!({
                "name": a.name,
                "type": a.type_name,
                "uniform": a.uniform,
                "default": a.default.as_ref().map(|d| encode_data(d, blobs)),
                "samples": samples,
                "connection": a.connection,
                "metadata": a.metadata.iter().cloned().collect::<serde_json::Map<_, _>>(),
            })
        })
        .collect();
    json!({
        "path": p.path,
        "specifier": match p.specifier { Specifier::Def => "def", Specifier::Over => "over" },
        "type": p.type_name,
        "kind": p.kind,
        "apiSchemas": p.api_schemas,
        "customData": p.custom_data,
        "attributes": attributes,
        "relationships": p.relationships.iter().map(|(n, t)| json!({"name": n, "targets": t})).collect::<Vec<_>>(),
        "variantSelections": p.variant_selections.iter().map(|(s, v)| (s.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
    })
}

/// The ancestors of an absolute prim path, outermost first, excluding `/`
/// and the path itself: `/A/B/C` gives `/A`, `/A/B`.
pub fn ancestors(path: &str) -> Vec<String> {
    let parts: Vec<&str> = path.trim_start_matches('/').split('/').collect();
    (1..parts.len()).map(|n| format!("/{}", parts[..n].join("/"))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ancestors_of_a_path() {
        assert_eq!(ancestors("/World/Rig/Cam"), vec!["/World".to_string(), "/World/Rig".to_string()]);
        assert!(ancestors("/Cam").is_empty());
    }

    #[test]
    fn non_finite_floats_become_strings() {
        assert_eq!(float_json(f64::INFINITY), json!("inf"));
        assert_eq!(float_json(1.5), json!(1.5));
    }

    #[test]
    fn arrays_go_to_blobs() {
        let layer = Layer {
            metadata: LayerMetadata {
                up_axis: "Y".into(),
                meters_per_unit: 0.01,
                start_time_code: 1.0,
                end_time_code: 2.0,
                time_codes_per_second: 24.0,
                frames_per_second: 24.0,
                default_prim: None,
                sub_layers: vec![],
                comment: String::new(),
                custom_layer_data: json!({}),
            },
            prims: vec![Prim::def("/A", "Mesh").attr(
                Attribute::new("points", "point3f[]").samples(&[1.0, 2.0], vec![Data::points(&[DVec3::ONE]), Data::points(&[DVec3::ZERO])]),
            )],
        };
        let (header, blobs) = encode(&layer);
        assert_eq!(blobs.len(), 2);
        assert_eq!(blobs[0].len(), 12);
        assert_eq!(header["prims"][0]["attributes"][0]["samples"]["values"][1]["blob"], json!(1));
    }
}
