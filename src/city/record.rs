//! What a city layer records about the run that made it
//! (`customLayerData["usdstereo"]`), written by `usdstereo city` and read
//! back by `usdstereo check --city`, which referees the city against the sff
//! rule the layer says it was built for.

use serde::{Deserialize, Serialize};

use super::limits::ZMin;
use crate::composition::{Composition, StageOptions};
use super::{City, CityParams};

/// The `usdstereo` entry of a city layer's `customLayerData`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct CityRecord {
    pub version: String,
    /// Always `city`.
    pub command: String,
    /// The stage path as it was given on the command line.
    pub stage: String,
    pub camera: String,
    pub frames: [Option<f64>; 2],
    pub sff: f64,
    /// `near`, `convergence`, `budget` or a distance ([`ZMin`]'s name).
    pub z_min: String,
    /// The smallest and largest z_min over the frames.
    pub z_min_range: [f64; 2],
    /// The smallest and largest far limit over the frames.
    pub limit_range: [f64; 2],
    pub max_depth: Option<f64>,
    /// What the city kept out of (absent in layers made before keep-out).
    #[serde(default)]
    pub keep_out: Option<KeepOutRecord>,
    pub seed: u64,
    /// Every generator parameter (metres, and the scale actually used).
    pub parameters: serde_json::Value,
    pub screen_width: Option<f64>,
    pub max_parallax: Option<f64>,
    /// What did not compose, and how the run resolved the shot (`None` when
    /// the shot composed cleanly and no option was given).
    #[serde(default)]
    pub composition: Option<serde_json::Value>,
    #[serde(default)]
    pub variants: Option<Vec<String>>,
    #[serde(default)]
    pub asset_paths: Option<Vec<String>>,
}

/// What the city kept out of: the shot's set, `--keep-out` prims (space
/// separated), the margin around them and the clearance around the eyes
/// (metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct KeepOutRecord {
    pub set: bool,
    pub prims: String,
    pub set_margin: f64,
    pub clearance: f64,
}

/// Why a layer's record cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{layer}: not a layer written by usdstereo city ({reason})")]
pub struct RecordError {
    pub layer: String,
    pub reason: String,
}

/// The run's inputs a record is made from, beside the city itself.
pub struct RunInputs<'a> {
    pub stage: &'a str,
    pub camera: &'a str,
    pub frames: [Option<f64>; 2],
    pub sff: f64,
    pub z_min: ZMin,
    pub max_depth: Option<f64>,
    pub screen_width: Option<f64>,
    pub max_parallax: Option<f64>,
    pub composition: &'a Composition,
    pub resolve: &'a StageOptions,
    pub keep_out: KeepOutRecord,
}

fn range(values: impl Iterator<Item = f64> + Clone) -> [f64; 2] {
    [values.clone().fold(f64::INFINITY, f64::min), values.fold(f64::NEG_INFINITY, f64::max)]
}

impl CityRecord {
    pub fn new(city: &City, params: &CityParams, run: &RunInputs) -> CityRecord {
        CityRecord {
            version: env!("CARGO_PKG_VERSION").into(),
            command: "city".into(),
            stage: run.stage.into(),
            camera: run.camera.into(),
            frames: run.frames,
            sff: run.sff,
            z_min: run.z_min.name(),
            z_min_range: range(city.limits.iter().map(|l| l.z_min)),
            limit_range: range(city.limits.iter().map(|l| l.limit)),
            max_depth: run.max_depth,
            keep_out: Some(run.keep_out.clone()),
            seed: params.seed,
            parameters: serde_json::to_value(params).expect("city parameters serialise"),
            screen_width: run.screen_width,
            max_parallax: run.max_parallax,
            composition: run.composition.layer_record(),
            variants: run.resolve.variant_record(),
            asset_paths: run.resolve.asset_path_record(),
        }
    }

    /// The record in a layer's `customLayerData` (as the bridge's
    /// `layer_info` returns it), checked.
    pub fn from_layer_data(layer: &str, data: &serde_json::Value) -> Result<CityRecord, RecordError> {
        let bad = |reason: String| RecordError { layer: layer.into(), reason };
        let entry = data.get("usdstereo").ok_or_else(|| bad("no usdstereo entry in customLayerData".into()))?;
        if entry.get("command").and_then(|c| c.as_str()) != Some("city") {
            return Err(bad("its usdstereo entry is not from the city command".into()));
        }
        let record: CityRecord = serde_json::from_value(entry.clone()).map_err(|e| bad(e.to_string()))?;
        record.z_min().map_err(bad)?;
        Ok(record)
    }

    pub fn z_min(&self) -> Result<ZMin, String> {
        self.z_min.parse()
    }

    /// The recorded frame range, when both ends are known.
    pub fn frame_range(&self) -> Option<(f64, f64)> {
        Some((self.frames[0]?, self.frames[1]?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_parses_back_and_a_foreign_one_is_refused() {
        let data = serde_json::json!({"usdstereo": {
            "version": "0.1.0", "command": "city", "stage": "s.usda", "camera": "/C", "frames": [1001.0, 1010.0],
            "sff": 0.5, "zMin": "12.5", "zMinRange": [1.0, 2.0], "limitRange": [3.0, 4.0], "maxDepth": null,
            "seed": 7, "parameters": {}, "screenWidth": null, "maxParallax": 0.05
        }});
        let r = CityRecord::from_layer_data("c.usda", &data).unwrap();
        assert_eq!(r.z_min().unwrap(), ZMin::Distance(12.5));
        assert_eq!(r.frame_range(), Some((1001.0, 1010.0)));
        let annotate = serde_json::json!({"usdstereo": {"command": "annotate"}});
        assert!(CityRecord::from_layer_data("a.usda", &annotate).unwrap_err().to_string().contains("not a layer written by usdstereo city"));
        assert!(CityRecord::from_layer_data("x.usda", &serde_json::json!({})).is_err());
    }
}
