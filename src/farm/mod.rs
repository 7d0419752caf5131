//! Splitting a shot across machines: the *partial result* of one frame range,
//! and merging partials back into the detection of the whole shot.
//!
//! Detection (the expensive part) is independent per frame, so it can run on
//! any frame range on any machine. What is not independent is the temporal
//! (smooth) mask mode, which needs the whole d_min series, and the layer
//! itself, whose time samples cannot be merged across sublayers. So a farm
//! run is two passes:
//!
//! 1. per chunk: `usdstereo annotate --frames A:B --partial FILE` detects
//!    and writes a [`Partial`]: per frame, d_min per side, the violating
//!    prims and each one's d_min, and the rig values the frame was computed
//!    with;
//! 2. once: `usdstereo finalize` reads the shot's stage info and rig only
//!    (no geometry), checks every partial against it with [`merge`], rebuilds
//!    the [`FrameResult`]s and authors the same layer a single run writes.
//!
//! # The partial format (version 2)
//!
//! A JSON object: `format` (`"usdstereo-partial"`), `format_version`,
//! `tool_version`, `shot` (the absolute stage path, the rig anchor path,
//! every layer the composed stage uses, as pxr's `GetUsedLayers` reports
//! them: root layer, sublayers, references, payloads, clips, each by its
//! resolved file and the SHA-256 of its bytes (version 1 hashed the root
//! layer only), and the `unresolved_assets`), `parameters` (the options that
//! change detection: `screen_width`, `max_parallax`, `variants`,
//! `asset_paths`), and `frames`, one
//! entry per frame in time order. Every floating-point number is written as
//! a decimal *string* that parses back to the identical `f64` (`"inf"` for
//! an infinite z_MPP): the layer finalize writes must be bit-for-bit the one
//! a single run writes, and a JSON number does not promise that.
//!
//! This module has no processes or Python; its only I/O is
//! [`Fingerprint::of`] hashing the shot's layer files. [`run`] does the
//! passes on real files and the Dask driver.

pub mod run;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::detect::{FrameResult, SideResult, Violation};
use crate::rig::StereoRig;
use crate::scene::fmt_frame;

/// The `format` field of every partial.
pub const FORMAT: &str = "usdstereo-partial";
/// The partial format this tool writes and reads.
pub const FORMAT_VERSION: u32 = 2;
/// Partials are only merged by the version of the tool that made them.
pub const TOOL_VERSION: &str = env!("CARGO_PKG_VERSION");
/// The file extension `finalize` looks for in a folder.
pub const EXTENSION: &str = "usdstereo";

/// `f64` as an exactly round-tripping decimal string.
mod exact {
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    pub fn to_string(v: f64) -> String {
        // Rust's Display prints the shortest decimal that parses back to the
        // same bits; "inf", "-inf" and "NaN" parse back too.
        format!("{v}")
    }

    pub fn parse(s: &str) -> Option<f64> {
        s.trim().parse::<f64>().ok()
    }

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&to_string(*v))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        let s = String::deserialize(d)?;
        parse(&s).ok_or_else(|| D::Error::custom(format!("'{s}' is not a number")))
    }

    pub mod opt {
        use super::*;

        pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
            match v {
                Some(v) => s.serialize_some(&to_string(*v)),
                None => s.serialize_none(),
            }
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
            match Option::<String>::deserialize(d)? {
                Some(s) => parse(&s).map(Some).ok_or_else(|| D::Error::custom(format!("'{s}' is not a number"))),
                None => Ok(None),
            }
        }
    }
}

/// What identifies the shot a partial was made from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// The stage file, absolute.
    pub stage: String,
    /// The rig anchor: the rig camera, or a camera pair's parent.
    pub camera: String,
    /// Every layer the composed stage uses, sorted by path.
    pub layers: Vec<UsedLayer>,
    /// Every asset that did not compose when the partial was made
    /// ([`crate::composition::Composition::unresolved_assets`]): a partial
    /// made while an asset was missing is not merged with one made after it
    /// appeared.
    #[serde(default)]
    pub unresolved_assets: Vec<String>,
}

/// One layer of the composed stage: its resolved file (or, for a layer
/// without one, its name) and the SHA-256 (hex) of its content.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UsedLayer {
    pub path: String,
    pub sha256: String,
}

impl Fingerprint {
    /// The fingerprint of a shot read through the bridge: `used` is what
    /// the bridge reported (`Bridge::used_layers`); each layer file is
    /// hashed here.
    pub fn of(stage: &std::path::Path, camera: &str, used: &[crate::bridge::LayerUse]) -> Result<Fingerprint, FarmError> {
        let abs = stage.canonicalize().or_else(|_| std::path::absolute(stage)).unwrap_or_else(|_| stage.to_path_buf());
        let mut layers = used
            .iter()
            .map(|l| {
                let sha256 = match &l.sha256 {
                    Some(h) => h.clone(),
                    None => sha256_file(std::path::Path::new(&l.path))
                        .map_err(|e| FarmError::LayerUnreadable { layer: l.path.clone(), reason: e.to_string() })?,
                };
                Ok(UsedLayer { path: l.path.clone(), sha256 })
            })
            .collect::<Result<Vec<_>, FarmError>>()?;
        layers.sort_by(|a, b| a.path.cmp(&b.path));
        layers.dedup();
        Ok(Fingerprint { stage: abs.to_string_lossy().into_owned(), camera: camera.into(), layers, unresolved_assets: vec![] })
    }
}

/// SHA-256 (hex) of a file, read in pieces (a set can be gigabytes).
fn sha256_file(path: &std::path::Path) -> std::io::Result<String> {
    use sha2::{Digest, Sha256};
    use std::io::Read;
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hasher.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// The options that change detection's answer. (Mask mode, ease rate and
/// guides only change the layer, so they are finalize's options.)
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Parameters {
    #[serde(with = "exact::opt")]
    pub screen_width: Option<f64>,
    #[serde(with = "exact::opt")]
    pub max_parallax: Option<f64>,
    /// `--variant` selections, as given (they change what is drawn).
    #[serde(default)]
    pub variants: Vec<String>,
    /// `--asset-path` folders, absolute (they change what resolves).
    #[serde(default)]
    pub asset_paths: Vec<String>,
}

/// The rig values of one frame, to check that the shot is still the one the
/// partial was made from (a changed sublayer or reference is not in the
/// root layer's hash).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigValues {
    #[serde(with = "exact")]
    pub interaxial: f64,
    #[serde(with = "exact")]
    pub convergence: f64,
    #[serde(with = "exact")]
    pub z_mpp: f64,
}

impl RigValues {
    pub fn of(rig: &StereoRig) -> RigValues {
        RigValues { interaxial: rig.interaxial, convergence: rig.convergence, z_mpp: rig.max_parallax_distance() }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartialViolation {
    /// Index of the placement in the scene as read (stable for one stage).
    pub placement: u32,
    /// The prim a person recognises (`/World/Trees[17]` for an instance).
    pub prim: String,
    #[serde(with = "exact")]
    pub d_min: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PartialSide {
    #[serde(with = "exact::opt")]
    pub d_min: Option<f64>,
    pub violations: Vec<PartialViolation>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PartialFrame {
    #[serde(with = "exact")]
    pub frame: f64,
    pub rig: RigValues,
    pub left: PartialSide,
    pub right: PartialSide,
}

/// The detection of one frame range of one shot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Partial {
    pub format: String,
    pub format_version: u32,
    pub tool_version: String,
    pub shot: Fingerprint,
    pub parameters: Parameters,
    pub frames: Vec<PartialFrame>,
}

impl Partial {
    /// A partial from detection results; `label` names a placement.
    pub fn new(
        shot: Fingerprint,
        parameters: Parameters,
        results: &[FrameResult],
        rigs: &[StereoRig],
        label: impl Fn(u32) -> String,
    ) -> Partial {
        let side = |s: &SideResult| PartialSide {
            d_min: s.d_min,
            violations: s.violations.iter().map(|v| PartialViolation { placement: v.placement, prim: label(v.placement), d_min: v.d_min }).collect(),
        };
        let frames = results
            .iter()
            .zip(rigs)
            .map(|(r, rig)| PartialFrame { frame: r.time, rig: RigValues::of(rig), left: side(&r.left), right: side(&r.right) })
            .collect();
        Partial { format: FORMAT.into(), format_version: FORMAT_VERSION, tool_version: TOOL_VERSION.into(), shot, parameters, frames }
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a partial serialises")
    }

    /// Parses a partial, refusing other formats, format versions and tool
    /// versions before looking at anything else. `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Partial, FarmError> {
        let not = |reason: String| FarmError::NotAPartial { file: file.into(), reason };
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| not(format!("not JSON: {e}")))?;
        if v.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
            return Err(not(format!("no \"format\": \"{FORMAT}\"")));
        }
        match v.get("format_version").and_then(|f| f.as_u64()) {
            Some(n) if n == FORMAT_VERSION as u64 => {}
            other => {
                return Err(FarmError::FormatVersion {
                    file: file.into(),
                    found: other.map(|n| n.to_string()).unwrap_or_else(|| "missing".into()),
                })
            }
        }
        let tool = v.get("tool_version").and_then(|t| t.as_str()).unwrap_or("unknown");
        if tool != TOOL_VERSION {
            return Err(FarmError::ToolVersion { file: file.into(), found: tool.into() });
        }
        serde_json::from_value(v).map_err(|e| not(format!("malformed: {e}")))
    }
}

/// What the shot being finalized is: every partial must agree with it.
#[derive(Clone, Debug)]
pub struct Expected<'a> {
    pub shot: Fingerprint,
    pub parameters: Parameters,
    /// The frames being finalized, in order.
    pub frames: &'a [f64],
    /// The rig values on each of those frames.
    pub rigs: Vec<RigValues>,
}

/// Why partials cannot be merged; each a one-line message naming the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FarmError {
    #[error("no partial results to finalize (no *.{EXTENSION} files in {0})")]
    Empty(String),
    #[error("{file}: not a usdstereo partial result ({reason})")]
    NotAPartial { file: String, reason: String },
    #[error("{file}: partial format version {found}; this usdstereo reads version {FORMAT_VERSION}")]
    FormatVersion { file: String, found: String },
    #[error("{file}: made by usdstereo {found}, this is usdstereo {TOOL_VERSION}; re-run its chunk with this version")]
    ToolVersion { file: String, found: String },
    #[error("{file}: made from another shot: its {what} is {found}, this shot's is {expected}")]
    OtherShot { file: String, what: &'static str, found: String, expected: String },
    #[error("{file}: made with other parameters: {what} {found}, this run has {expected}")]
    OtherParameters { file: String, what: &'static str, found: String, expected: String },
    #[error("{file}: frame {frame} is outside the frames being finalized ({first}:{last})")]
    OutsideRange { file: String, frame: String, first: String, last: String },
    #[error("frame {frame} is in both {first} and {second} (overlapping partials)")]
    Overlap { frame: String, first: String, second: String },
    #[error("no partial covers frame{plural} {missing} of {first}:{last}")]
    Missing { plural: &'static str, missing: String, first: String, last: String },
    #[error("{file}: frame {frame}: {what} is {found} but the shot's is now {expected} (the shot changed since the partial was made; re-run its chunk)")]
    RigChanged { file: String, frame: String, what: &'static str, found: String, expected: String },
    #[error("{file}: {reason}")]
    Malformed { file: String, reason: String },
    /// A layer of the shot differs from when the partial was made.
    #[error("{file}: made before the shot's layer {layer} {change}; re-run its chunk")]
    LayerChanged { file: String, layer: String, change: String },
    #[error("{layer}: a layer of the shot cannot be read to fingerprint it: {reason}")]
    LayerUnreadable { layer: String, reason: String },
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(exact::to_string).unwrap_or_else(|| "unset".into())
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// The frame runs `indices` (sorted) cover, as `A:B, C` (at most 5 runs).
fn describe_runs(frames: &[f64], indices: &[usize]) -> String {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for &i in indices {
        match runs.last_mut() {
            Some((_, end)) if *end + 1 == i => *end = i,
            _ => runs.push((i, i)),
        }
    }
    let mut parts: Vec<String> = runs
        .iter()
        .take(5)
        .map(|&(a, b)| if a == b { fmt_frame(frames[a]) } else { format!("{}:{}", fmt_frame(frames[a]), fmt_frame(frames[b])) })
        .collect();
    if runs.len() > 5 {
        parts.push(format!("and {} more ranges", runs.len() - 5));
    }
    parts.join(", ")
}

/// Checks every partial against the shot and each other and rebuilds the
/// detection of every expected frame, in order.
///
/// Refused: a partial of another shot (stage path, root layer hash, rig
/// anchor), of other parameters, a frame outside the expected frames, a frame
/// in two partials, an expected frame in none, a frame whose rig values
/// differ from the shot's now, and a partial inconsistent in itself.
pub fn merge(partials: &[(String, Partial)], expected: &Expected) -> Result<Vec<FrameResult>, FarmError> {
    let frames = expected.frames;
    let (first, last) = match (frames.first(), frames.last()) {
        (Some(a), Some(b)) => (fmt_frame(*a), fmt_frame(*b)),
        _ => return Err(FarmError::Malformed { file: "the shot".into(), reason: "has no frames".into() }),
    };
    // Frame value -> index (frames are exact time codes: a + i).
    let index: BTreeMap<u64, usize> = frames.iter().enumerate().map(|(i, f)| (f.to_bits(), i)).collect();
    let mut slots: Vec<Option<(usize, FrameResult)>> = vec![None; frames.len()];
    for (k, (file, p)) in partials.iter().enumerate() {
        check_shot(file, p, expected)?;
        let mut prev: Option<f64> = None;
        for pf in &p.frames {
            if prev.is_some_and(|q| pf.frame <= q) {
                return Err(FarmError::Malformed { file: file.clone(), reason: format!("frame {} is out of order or repeated", fmt_frame(pf.frame)) });
            }
            prev = Some(pf.frame);
            let i = *index.get(&pf.frame.to_bits()).ok_or_else(|| FarmError::OutsideRange {
                file: file.clone(),
                frame: fmt_frame(pf.frame),
                first: first.clone(),
                last: last.clone(),
            })?;
            if let Some((other, _)) = &slots[i] {
                return Err(FarmError::Overlap { frame: fmt_frame(pf.frame), first: partials[*other].0.clone(), second: file.clone() });
            }
            check_rig(file, pf, &expected.rigs[i])?;
            slots[i] = Some((k, FrameResult { time: pf.frame, left: side_result(file, pf, &pf.left)?, right: side_result(file, pf, &pf.right)? }));
        }
    }
    let missing: Vec<usize> = slots.iter().enumerate().filter(|(_, s)| s.is_none()).map(|(i, _)| i).collect();
    if !missing.is_empty() {
        return Err(FarmError::Missing { plural: if missing.len() > 1 { "s" } else { "" }, missing: describe_runs(frames, &missing), first, last });
    }
    Ok(slots.into_iter().map(|s| s.unwrap().1).collect())
}

fn check_shot(file: &str, p: &Partial, e: &Expected) -> Result<(), FarmError> {
    let other = |what: &'static str, found: &str, expected: &str| {
        Err(FarmError::OtherShot { file: file.into(), what, found: found.into(), expected: expected.into() })
    };
    if p.shot.stage != e.shot.stage {
        return other("stage", &p.shot.stage, &e.shot.stage);
    }
    if p.shot.camera != e.shot.camera {
        return other("rig camera", &p.shot.camera, &e.shot.camera);
    }
    // An asset that appeared (or went missing) also changes the layers
    // used; naming the asset says why.
    if p.shot.unresolved_assets != e.shot.unresolved_assets {
        return other("set of unresolved assets", &list_or_none(&p.shot.unresolved_assets), &list_or_none(&e.shot.unresolved_assets));
    }
    check_layers(file, &p.shot, &e.shot)?;
    for (what, found, expected) in [("--variant", &p.parameters.variants, &e.parameters.variants), ("--asset-path", &p.parameters.asset_paths, &e.parameters.asset_paths)] {
        if found != expected {
            return Err(FarmError::OtherParameters { file: file.into(), what, found: list_or_unset(found), expected: list_or_unset(expected) });
        }
    }
    let params = |what: &'static str, found: Option<f64>, expected: Option<f64>| -> Result<(), FarmError> {
        let equal = match (found, expected) {
            (Some(a), Some(b)) => same(a, b),
            (None, None) => true,
            _ => false,
        };
        if equal {
            Ok(())
        } else {
            Err(FarmError::OtherParameters { file: file.into(), what, found: fmt_opt(found), expected: fmt_opt(expected) })
        }
    };
    params("--screen-width", p.parameters.screen_width, e.parameters.screen_width)?;
    params("--max-parallax", p.parameters.max_parallax, e.parameters.max_parallax)?;
    Ok(())
}

fn list_or_none(v: &[String]) -> String {
    if v.is_empty() { "none".into() } else { format!("[{}]", v.join(", ")) }
}

fn list_or_unset(v: &[String]) -> String {
    if v.is_empty() { "unset".into() } else { v.join(" ") }
}

/// Every layer the shot uses now must be one the partial was made from,
/// with the same content; the first difference is named.
fn check_layers(file: &str, made: &Fingerprint, now: &Fingerprint) -> Result<(), FarmError> {
    let changed = |layer: &str, change: String| Err(FarmError::LayerChanged { file: file.into(), layer: layer.into(), change });
    let then: BTreeMap<&str, &str> = made.layers.iter().map(|l| (l.path.as_str(), l.sha256.as_str())).collect();
    let current: BTreeMap<&str, &str> = now.layers.iter().map(|l| (l.path.as_str(), l.sha256.as_str())).collect();
    for (path, hash) in &current {
        match then.get(path) {
            Some(old) if old == hash => {}
            Some(old) => return changed(path, format!("changed (SHA-256 {}… then, {}… now)", short(old), short(hash))),
            None => return changed(path, "was part of it (the shot uses this layer now, it did not then)".into()),
        }
    }
    if let Some(path) = then.keys().find(|p| !current.contains_key(*p)) {
        return changed(path, "stopped being part of it (the shot used this layer then, it does not now)".into());
    }
    Ok(())
}

fn short(hash: &str) -> &str {
    &hash[..hash.len().min(12)]
}

fn check_rig(file: &str, pf: &PartialFrame, now: &RigValues) -> Result<(), FarmError> {
    for (what, found, expected) in [
        ("interaxial", pf.rig.interaxial, now.interaxial),
        ("convergence distance", pf.rig.convergence, now.convergence),
        ("max parallax distance", pf.rig.z_mpp, now.z_mpp),
    ] {
        if !same(found, expected) {
            return Err(FarmError::RigChanged {
                file: file.into(),
                frame: fmt_frame(pf.frame),
                what,
                found: exact::to_string(found),
                expected: exact::to_string(expected),
            });
        }
    }
    Ok(())
}

fn side_result(file: &str, pf: &PartialFrame, s: &PartialSide) -> Result<SideResult, FarmError> {
    let bad = |reason: String| FarmError::Malformed { file: file.into(), reason: format!("frame {}: {reason}", fmt_frame(pf.frame)) };
    let nearest = s.violations.iter().map(|v| v.d_min).reduce(f64::min);
    let agrees = match (s.d_min, nearest) {
        (Some(a), Some(b)) => same(a, b),
        (None, None) => true,
        _ => false,
    };
    if !agrees {
        return Err(bad(format!("d_min {} disagrees with its violations ({})", fmt_opt(s.d_min), fmt_opt(nearest))));
    }
    if s.violations.windows(2).any(|w| w[0].placement >= w[1].placement) {
        return Err(bad("violations are not sorted by placement".into()));
    }
    if let Some(v) = s.violations.iter().find(|v| !(v.d_min.is_finite() && v.d_min > 0.0)) {
        return Err(bad(format!("{}: d_min {} is not a positive depth", v.prim, exact::to_string(v.d_min))));
    }
    Ok(SideResult { d_min: s.d_min, violations: s.violations.iter().map(|v| Violation { placement: v.placement, d_min: v.d_min }).collect() })
}

/// The file name of a chunk's partial: `<first>_<last>.usdstereo`.
pub fn chunk_file_name(first: f64, last: f64) -> String {
    format!("{}_{}.{EXTENSION}", fmt_frame(first), fmt_frame(last))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shot() -> Fingerprint {
        Fingerprint {
            stage: "/shots/a/shot.usda".into(),
            camera: "/World/Cam".into(),
            layers: vec![
                UsedLayer { path: "/shots/a/shot.usda".into(), sha256: "ab".repeat(32) },
                UsedLayer { path: "/shots/set.usda".into(), sha256: "12".repeat(32) },
            ],
            unresolved_assets: vec![],
        }
    }

    fn rig_at(f: f64) -> RigValues {
        RigValues { interaxial: 0.065 + f * 1e-3, convergence: 6.0 + f * 0.1, z_mpp: if f > 1010.0 { f64::INFINITY } else { 40.0 + f } }
    }

    /// A partial of frames `a..=b`: frame f violates on the left at depth f/1000.
    fn part(a: i32, b: i32) -> Partial {
        let frames = (a..=b)
            .map(|f| {
                let f = f as f64;
                let d = 1.0 / 3.0 + f / 1000.0; // not a short decimal
                PartialFrame {
                    frame: f,
                    rig: rig_at(f),
                    left: PartialSide {
                        d_min: Some(d),
                        violations: vec![
                            PartialViolation { placement: 2, prim: "/World/A".into(), d_min: d },
                            PartialViolation { placement: 5, prim: "/World/B[3]".into(), d_min: d + 0.5 },
                        ],
                    },
                    right: PartialSide::default(),
                }
            })
            .collect();
        Partial { format: FORMAT.into(), format_version: FORMAT_VERSION, tool_version: TOOL_VERSION.into(), shot: shot(), parameters: Parameters::default(), frames }
    }

    fn expected(frames: &[f64]) -> Expected<'_> {
        Expected { shot: shot(), parameters: Parameters::default(), frames, rigs: frames.iter().map(|&f| rig_at(f)).collect() }
    }

    fn frames(a: i32, b: i32) -> Vec<f64> {
        (a..=b).map(f64::from).collect()
    }

    fn named(parts: Vec<Partial>) -> Vec<(String, Partial)> {
        parts.into_iter().enumerate().map(|(i, p)| (format!("p{i}.usdstereo"), p)).collect()
    }

    #[test]
    fn round_trips_exactly_through_text() {
        let mut p = part(1001, 1012);
        p.parameters.screen_width = Some(0.1 + 0.2);
        let text = serde_json::to_string_pretty(&p.to_json()).unwrap();
        let back = Partial::parse("x", &text).unwrap();
        assert_eq!(back, p);
        for (a, b) in back.frames.iter().zip(&p.frames) {
            assert_eq!(a.left.d_min.unwrap().to_bits(), b.left.d_min.unwrap().to_bits());
            assert_eq!(a.rig.z_mpp.to_bits(), b.rig.z_mpp.to_bits());
        }
        assert!(text.contains("\"inf\""));
    }

    #[test]
    fn merges_chunks_in_any_order() {
        let f = frames(1001, 1030);
        let merged = merge(&named(vec![part(1021, 1030), part(1001, 1010), part(1011, 1020)]), &expected(&f)).unwrap();
        assert_eq!(merged.len(), 30);
        for (r, t) in merged.iter().zip(&f) {
            assert_eq!(r.time, *t);
            assert_eq!(r.left.violations.len(), 2);
            assert_eq!(r.left.d_min, Some(r.left.violations[0].d_min));
            assert_eq!(r.right, SideResult::default());
        }
    }

    #[test]
    fn refuses_missing_frames_naming_them() {
        let f = frames(1001, 1030);
        let e = merge(&named(vec![part(1001, 1010), part(1013, 1020), part(1022, 1022)]), &expected(&f)).unwrap_err();
        assert_eq!(e.to_string(), "no partial covers frames 1011:1012, 1021, 1023:1030 of 1001:1030");
        let e = merge(&named(vec![part(1001, 1029)]), &expected(&f)).unwrap_err();
        assert_eq!(e.to_string(), "no partial covers frame 1030 of 1001:1030");
    }

    #[test]
    fn refuses_overlaps() {
        let f = frames(1001, 1030);
        let e = merge(&named(vec![part(1001, 1015), part(1015, 1030)]), &expected(&f)).unwrap_err();
        assert_eq!(e, FarmError::Overlap { frame: "1015".into(), first: "p0.usdstereo".into(), second: "p1.usdstereo".into() });
        // The same file given twice is an overlap too.
        let e = merge(&named(vec![part(1001, 1030), part(1001, 1030)]), &expected(&f)).unwrap_err();
        assert!(matches!(e, FarmError::Overlap { .. }));
    }

    #[test]
    fn refuses_frames_outside_the_range() {
        let f = frames(1001, 1020);
        let e = merge(&named(vec![part(1001, 1021)]), &expected(&f)).unwrap_err();
        assert_eq!(e.to_string(), "p0.usdstereo: frame 1021 is outside the frames being finalized (1001:1020)");
    }

    #[test]
    fn refuses_other_shots_and_parameters() {
        let f = frames(1001, 1010);
        let mut p = part(1001, 1010);
        p.shot.layers[1].sha256 = "cd".repeat(32);
        let e = merge(&named(vec![p]), &expected(&f)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "p0.usdstereo: made before the shot's layer /shots/set.usda changed (SHA-256 cdcdcdcdcdcd… then, 121212121212… now); re-run its chunk"
        );
        let mut p = part(1001, 1010);
        p.shot.layers.pop();
        let e = merge(&named(vec![p]), &expected(&f)).unwrap_err();
        assert!(matches!(&e, FarmError::LayerChanged { layer, .. } if layer == "/shots/set.usda"), "{e}");
        assert!(e.to_string().contains("uses this layer now"), "{e}");
        let mut p = part(1001, 1010);
        p.shot.layers.push(UsedLayer { path: "/shots/old_set.usda".into(), sha256: "00".repeat(32) });
        let e = merge(&named(vec![p]), &expected(&f)).unwrap_err();
        assert!(matches!(&e, FarmError::LayerChanged { layer, .. } if layer == "/shots/old_set.usda"), "{e}");
        let mut p = part(1001, 1010);
        p.shot.stage = "/shots/b/shot.usda".into();
        assert!(matches!(merge(&named(vec![p]), &expected(&f)).unwrap_err(), FarmError::OtherShot { what: "stage", .. }));
        let mut p = part(1001, 1010);
        p.shot.camera = "/World/Other".into();
        assert!(matches!(merge(&named(vec![p]), &expected(&f)).unwrap_err(), FarmError::OtherShot { what: "rig camera", .. }));
        let mut p = part(1001, 1010);
        p.parameters.max_parallax = Some(0.05);
        let e = merge(&named(vec![p]), &expected(&f)).unwrap_err();
        assert_eq!(e.to_string(), "p0.usdstereo: made with other parameters: --max-parallax 0.05, this run has unset");
    }

    #[test]
    fn refuses_partials_made_while_other_assets_were_unresolved() {
        let f = frames(1001, 1010);
        let mut p = part(1001, 1010);
        p.shot.unresolved_assets = vec!["/World/Chair: @/s/chair.usda@ (payload)".into()];
        let e = merge(&named(vec![p]), &expected(&f)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "p0.usdstereo: made from another shot: its set of unresolved assets is [/World/Chair: @/s/chair.usda@ (payload)], this shot's is none"
        );
        let mut p = part(1001, 1010);
        p.parameters.variants = vec!["/World/Set:look=red".into()];
        let e = merge(&named(vec![p]), &expected(&f)).unwrap_err();
        assert_eq!(e.to_string(), "p0.usdstereo: made with other parameters: --variant /World/Set:look=red, this run has unset");
        // A partial written before the field existed reads as "none".
        let mut v = part(1001, 1010).to_json();
        v["shot"].as_object_mut().unwrap().remove("unresolved_assets");
        let back = Partial::parse("old", &v.to_string()).unwrap();
        assert!(back.shot.unresolved_assets.is_empty());
        assert_eq!(merge(&[("old".into(), back)], &expected(&f)).unwrap().len(), 10);
    }

    #[test]
    fn refuses_a_changed_rig() {
        let f = frames(1001, 1010);
        let mut e = expected(&f);
        e.rigs[4].convergence += 1e-9;
        let err = merge(&named(vec![part(1001, 1010)]), &e).unwrap_err();
        assert!(matches!(&err, FarmError::RigChanged { frame, what: "convergence distance", .. } if frame == "1005"), "{err}");
    }

    #[test]
    fn refuses_inconsistent_partials() {
        let f = frames(1001, 1010);
        let mut p = part(1001, 1010);
        p.frames[3].left.d_min = Some(9.0);
        assert!(matches!(merge(&named(vec![p]), &expected(&f)).unwrap_err(), FarmError::Malformed { .. }));
        let mut p = part(1001, 1010);
        p.frames.swap(2, 3);
        assert!(matches!(merge(&named(vec![p]), &expected(&f)).unwrap_err(), FarmError::Malformed { .. }));
        let mut p = part(1001, 1010);
        p.frames[0].right.d_min = Some(1.0);
        assert!(matches!(merge(&named(vec![p]), &expected(&f)).unwrap_err(), FarmError::Malformed { .. }));
    }

    #[test]
    fn parse_refuses_other_formats_and_versions() {
        assert!(matches!(Partial::parse("a", "not json").unwrap_err(), FarmError::NotAPartial { .. }));
        assert!(matches!(Partial::parse("a", r#"{"format": "other"}"#).unwrap_err(), FarmError::NotAPartial { .. }));
        let mut v = part(1, 2).to_json();
        // Version 1 partials hashed the root layer only: they are refused.
        v["format_version"] = 1.into();
        let e = Partial::parse("a", &v.to_string()).unwrap_err();
        assert_eq!(e.to_string(), format!("a: partial format version 1; this usdstereo reads version {FORMAT_VERSION}"));
        let mut v = part(1, 2).to_json();
        v["tool_version"] = "0.0.1".into();
        assert!(matches!(Partial::parse("a", &v.to_string()).unwrap_err(), FarmError::ToolVersion { .. }));
        let mut v = part(1, 2).to_json();
        v["frames"][0]["left"]["d_min"] = "abc".into();
        assert!(matches!(Partial::parse("a", &v.to_string()).unwrap_err(), FarmError::NotAPartial { .. }));
    }

    #[test]
    fn fingerprints_hash_every_layer_file_and_sort_them() {
        use crate::bridge::LayerUse;
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.usda"), dir.path().join("b.usda"));
        std::fs::write(&a, b"abc").unwrap();
        std::fs::write(&b, b"").unwrap();
        let used = vec![
            LayerUse { path: b.to_string_lossy().into(), sha256: None },
            LayerUse { path: "anonymous shot-session.usda".into(), sha256: Some("ff".repeat(32)) },
            LayerUse { path: a.to_string_lossy().into(), sha256: None },
        ];
        let f = Fingerprint::of(&a, "/Cam", &used).unwrap();
        let paths: Vec<&str> = f.layers.iter().map(|l| l.path.as_str()).collect();
        assert_eq!(paths, vec![a.to_str().unwrap(), b.to_str().unwrap(), "anonymous shot-session.usda"]);
        // SHA-256 of "abc" and of nothing (FIPS 180-2 test vectors).
        assert_eq!(f.layers[0].sha256, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!(f.layers[1].sha256, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
        let gone = vec![LayerUse { path: dir.path().join("gone.usda").to_string_lossy().into(), sha256: None }];
        assert!(matches!(Fingerprint::of(&a, "/Cam", &gone), Err(FarmError::LayerUnreadable { .. })));
    }

    #[test]
    fn chunk_names() {
        assert_eq!(chunk_file_name(1001.0, 1024.0), "1001_1024.usdstereo");
        assert_eq!(chunk_file_name(1.5, 2.5), "1.5_2.5.usdstereo");
    }
}
