//! Shots as studios deliver them: what did not compose, sorted by what it
//! can hide, and the options of a run that decide how a shot resolves.
//!
//! A studio shot opened away from the studio rarely composes cleanly: a look
//! file not synced to a farm node, a MaterialX file the pip build of
//! usd-core cannot open, a resolver URI that only resolves in the facility.
//! The bridge (`python_bridge/composition.py`) sorts every composition error
//! into a [`Severity::Note`] (the prim's subtree holds nothing that counts
//! for detection: materials, looks, shaders, lights, render settings) or a
//! [`Severity::Warning`] (a missing sublayer, or an arc on a prim that is or
//! may be a model), so the run goes on and says what it could not see. With
//! `--strict` the bridge refuses any composition error instead.
//!
//! This module holds the result ([`Composition`]) and the run's resolution
//! options ([`StageOptions`]: `--asset-path`, `--variant`, `--strict`); it
//! knows no stereo and no process.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde_json::{json, Value as Json};

/// What a composition error can hide.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    /// Geometry may be missing: the check could not see all of the shot.
    Warning,
    /// Nothing drawn is missing (a look, a light, render settings).
    Note,
}

impl Severity {
    pub fn name(self) -> &'static str {
        match self {
            Severity::Warning => "warning",
            Severity::Note => "note",
        }
    }
}

/// One composition error of the shot as composed for the run.
#[derive(Clone, Debug, PartialEq)]
pub struct Issue {
    pub severity: Severity,
    /// The prim it happened on, in the stage's namespace (`/` for a sublayer).
    pub prim: String,
    /// The asset that did not resolve or open, as pxr names it.
    pub asset: String,
    /// `reference`, `payload`, `sublayer`, or pxr's error kind for others.
    pub arc: String,
    /// pxr's own one-line message.
    pub message: String,
}

impl Issue {
    /// The issue as one line for stderr, naming the asset and the prim.
    pub fn line(&self) -> String {
        let what = match self.severity {
            Severity::Warning => "geometry under it may be missing from the check",
            Severity::Note => "a look, light or render setting: nothing drawn is missing",
        };
        if self.prim == "/" {
            format!("{} @{}@ did not compose ({}); {what}", self.arc, self.asset, self.message)
        } else {
            format!("{}: {} @{}@ did not compose; {what}", self.prim, self.arc, self.asset)
        }
    }

    /// `prim: @asset@ (arc)`: how layers and farm fingerprints record it.
    pub fn record(&self) -> String {
        format!("{}: @{}@ ({})", self.prim, self.asset, self.arc)
    }

    fn to_json(&self) -> Json {
        json!({"severity": self.severity.name(), "prim": self.prim, "asset": self.asset, "arc": self.arc, "message": self.message})
    }
}

/// Every composition error of a shot, sorted (warnings first, then by prim
/// and asset, as the bridge sends them).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Composition {
    pub issues: Vec<Issue>,
}

impl Composition {
    /// The `composition` list of a `stage_info` message (PROTOCOL.md); an
    /// absent list is a clean composition.
    pub fn from_json(v: &Json) -> Composition {
        let issues = v
            .as_array()
            .into_iter()
            .flatten()
            .map(|i| {
                let s = |k: &str| i[k].as_str().unwrap_or("").to_string();
                Issue {
                    // Unknown severities are warnings: the safe side.
                    severity: if i["severity"].as_str() == Some("note") { Severity::Note } else { Severity::Warning },
                    prim: s("prim"),
                    asset: s("asset"),
                    arc: s("arc"),
                    message: s("message"),
                }
            })
            .collect();
        Composition { issues }
    }

    pub fn warnings(&self) -> impl Iterator<Item = &Issue> {
        self.issues.iter().filter(|i| i.severity == Severity::Warning)
    }

    pub fn notes(&self) -> impl Iterator<Item = &Issue> {
        self.issues.iter().filter(|i| i.severity == Severity::Note)
    }

    /// The counts for a command's summary, or `None` when the shot composed
    /// cleanly.
    pub fn summary(&self) -> Option<String> {
        if self.issues.is_empty() {
            return None;
        }
        let (w, n) = (self.warnings().count(), self.notes().count());
        let plural = |k: usize, word: &str| format!("{k} {word}{}", if k == 1 { "" } else { "s" });
        let mut parts = vec![];
        if w > 0 {
            parts.push(format!("{} (geometry may be missing, recorded in the layer)", plural(w, "warning")));
        }
        if n > 0 {
            parts.push(format!("{} (looks, lights or render settings that did not compose; -v lists them)", plural(n, "note")));
        }
        Some(format!("composition: {}", parts.join(", ")))
    }

    /// What a written layer records in `customLayerData` (`None` when the
    /// shot composed cleanly, so such layers are unchanged): the warnings
    /// and notes as [`Issue::record`] lines.
    pub fn layer_record(&self) -> Option<Json> {
        if self.issues.is_empty() {
            return None;
        }
        let lines = |it: Vec<&Issue>| -> Option<Vec<String>> {
            let v: Vec<String> = it.into_iter().map(Issue::record).collect();
            (!v.is_empty()).then_some(v)
        };
        Some(json!({
            "warnings": lines(self.warnings().collect()),
            "notes": lines(self.notes().collect()),
        }))
    }

    /// The issues as JSON for `--report` files.
    pub fn report(&self) -> Json {
        json!({
            "warnings": self.warnings().map(Issue::to_json).collect::<Vec<_>>(),
            "notes": self.notes().map(Issue::to_json).collect::<Vec<_>>(),
        })
    }

    /// Every asset that did not compose, as [`Issue::record`] lines, sorted:
    /// what a farm partial's fingerprint holds, so partials made before and
    /// after an asset appeared are never merged.
    pub fn unresolved_assets(&self) -> Vec<String> {
        let mut v: Vec<String> = self.issues.iter().map(Issue::record).collect();
        v.sort();
        v.dedup();
        v
    }
}

/// `--variant PRIM:SET=NAME`: a variant selection for the run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VariantSelection {
    pub prim: String,
    pub set: String,
    pub name: String,
}

impl FromStr for VariantSelection {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}' is not PRIM:SET=NAME (for example /World/Chess:shadingVariant=Marble)");
        let (left, name) = s.split_once('=').ok_or_else(bad)?;
        let (prim, set) = left.rsplit_once(':').ok_or_else(bad)?;
        if !prim.starts_with('/') || prim.len() < 2 || set.is_empty() || name.is_empty() || name.contains('=') {
            return Err(bad());
        }
        Ok(VariantSelection { prim: prim.into(), set: set.into(), name: name.into() })
    }
}

impl fmt::Display for VariantSelection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}={}", self.prim, self.set, self.name)
    }
}

/// How the run resolves and composes the shot (every command the same).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StageOptions {
    /// Search paths for the default resolver, searched first, in order.
    pub asset_paths: Vec<PathBuf>,
    /// Variant selections, authored on the stage's session layer.
    pub variants: Vec<VariantSelection>,
    /// Any composition error stops the run (exit 2, one line).
    pub strict: bool,
}

impl StageOptions {
    /// The options as the bridge's `stage_options` request (PROTOCOL.md).
    pub fn request(&self) -> Json {
        json!({
            "type": "stage_options",
            "asset_paths": self.asset_paths.iter().map(|p| p.to_string_lossy().into_owned()).collect::<Vec<_>>(),
            "variants": self.variants.iter().map(|v| json!({"prim": v.prim, "set": v.set, "name": v.name})).collect::<Vec<_>>(),
            "strict": self.strict,
        })
    }

    /// The variant selections as given, or `None` without any (for layers).
    pub fn variant_record(&self) -> Option<Vec<String>> {
        (!self.variants.is_empty()).then(|| self.variants.iter().map(ToString::to_string).collect())
    }

    /// The `--variant` selections as `over`s for an override layer, so the
    /// layer over the shot composes what the run checked.
    pub fn selection_prims(&self) -> Vec<crate::layer::Prim> {
        self.variants
            .iter()
            .map(|v| {
                let mut p = crate::layer::Prim::over(&v.prim);
                p.variant_selections.push((v.set.clone(), v.name.clone()));
                p
            })
            .collect()
    }

    /// The search paths as given, or `None` without any (for layers).
    pub fn asset_path_record(&self) -> Option<Vec<String>> {
        (!self.asset_paths.is_empty()).then(|| self.asset_paths.iter().map(|p| p.to_string_lossy().into_owned()).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn issue(severity: Severity, prim: &str, asset: &str, arc: &str) -> Issue {
        Issue { severity, prim: prim.into(), asset: asset.into(), arc: arc.into(), message: String::new() }
    }

    #[test]
    fn variant_selections_parse() {
        let v: VariantSelection = "/World/Chess:shadingVariant=Marble".parse().unwrap();
        assert_eq!(v, VariantSelection { prim: "/World/Chess".into(), set: "shadingVariant".into(), name: "Marble".into() });
        assert_eq!(v.to_string(), "/World/Chess:shadingVariant=Marble");
        for bad in ["World:a=b", "/World:a", "/World=b", "/World:=b", "/World:a=", ":a=b", "/:a=b", "/W:a=b=c"] {
            assert!(bad.parse::<VariantSelection>().is_err(), "{bad} parsed");
        }
    }

    #[test]
    fn composition_reads_the_bridge_list_and_counts() {
        let c = Composition::from_json(&json!([
            {"severity": "warning", "prim": "/World/Chair", "asset": "/s/chair.usda", "arc": "payload", "message": "m"},
            {"severity": "note", "prim": "/World/Looks/Mat", "asset": "/s/look.mtlx", "arc": "reference", "message": "m"},
            {"severity": "note", "prim": "/World/Looks/Wood", "asset": "/s/wood.usda", "arc": "reference", "message": "m"},
            {"severity": "something new", "prim": "/", "asset": "/s/sub.usda", "arc": "sublayer", "message": "m"},
        ]));
        assert_eq!(c.warnings().count(), 2);
        assert_eq!(c.notes().count(), 2);
        assert_eq!(
            c.summary().unwrap(),
            "composition: 2 warnings (geometry may be missing, recorded in the layer), 2 notes (looks, lights or render settings that did not compose; -v lists them)"
        );
        assert_eq!(c.issues[0].line(), "/World/Chair: payload @/s/chair.usda@ did not compose; geometry under it may be missing from the check");
        assert_eq!(c.issues[3].line(), "sublayer @/s/sub.usda@ did not compose (m); geometry under it may be missing from the check");
        let rec = c.layer_record().unwrap();
        assert_eq!(rec["warnings"], json!(["/World/Chair: @/s/chair.usda@ (payload)", "/: @/s/sub.usda@ (sublayer)"]));
        assert_eq!(rec["notes"][1], "/World/Looks/Wood: @/s/wood.usda@ (reference)");
        assert_eq!(c.report()["warnings"][0]["prim"], "/World/Chair");
    }

    #[test]
    fn a_clean_shot_records_nothing() {
        let c = Composition::from_json(&Json::Null);
        assert!(c.issues.is_empty() && c.summary().is_none() && c.layer_record().is_none() && c.unresolved_assets().is_empty());
    }

    #[test]
    fn the_summary_names_only_what_there_is() {
        let notes = Composition { issues: vec![issue(Severity::Note, "/A", "a.mtlx", "reference")] };
        assert_eq!(notes.summary().unwrap(), "composition: 1 note (looks, lights or render settings that did not compose; -v lists them)");
        let warnings = Composition { issues: vec![issue(Severity::Warning, "/B", "b.usda", "payload")] };
        assert_eq!(warnings.summary().unwrap(), "composition: 1 warning (geometry may be missing, recorded in the layer)");
    }

    #[test]
    fn unresolved_assets_are_sorted_and_unique() {
        let c = Composition {
            issues: vec![
                issue(Severity::Warning, "/B", "b.usda", "payload"),
                issue(Severity::Note, "/A", "a.mtlx", "reference"),
                issue(Severity::Warning, "/B", "b.usda", "payload"),
            ],
        };
        assert_eq!(c.unresolved_assets(), vec!["/A: @a.mtlx@ (reference)".to_string(), "/B: @b.usda@ (payload)".to_string()]);
        // Only notes: the layer records no warnings key (null is dropped).
        let notes = Composition { issues: vec![issue(Severity::Note, "/A", "a.mtlx", "reference")] };
        assert!(notes.layer_record().unwrap()["warnings"].is_null());
    }

    #[test]
    fn stage_options_request() {
        let o = StageOptions {
            asset_paths: vec!["/assets".into()],
            variants: vec!["/World/Set:look=red".parse().unwrap()],
            strict: true,
        };
        assert_eq!(
            o.request(),
            json!({"type": "stage_options", "asset_paths": ["/assets"], "variants": [{"prim": "/World/Set", "set": "look", "name": "red"}], "strict": true})
        );
        assert_eq!(o.variant_record(), Some(vec!["/World/Set:look=red".to_string()]));
        assert_eq!(StageOptions::default().asset_path_record(), None);
    }
}
