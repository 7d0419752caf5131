//! The `world_bounds` request (PROTOCOL.md): the world bounds of the shot's
//! own set per prim over the frame range, measured by pxr, for the city to
//! keep out of.

use glam::DVec3;
use serde_json::json;

use super::protocol::Message;
use super::{perr, Bridge, BridgeError, SceneRequest};
use crate::scene::{BoundsKind, PrimBounds};
use crate::clip::Aabb;

/// What to measure beside the request's stage and frames.
#[derive(Clone, Debug, Default)]
pub struct BoundsRequest {
    /// Measure every visible gprim of the set (false: `--no-keep-out`).
    pub set: bool,
    /// Prims (subtrees) left out of the set: the rig.
    pub exclude: Vec<String>,
    /// Prims whose whole subtree is kept out of (`--keep-out`).
    pub keep_out: Vec<String>,
}

impl Bridge {
    /// The world bounds of the set's prims (and the `--keep-out` prims).
    pub fn world_bounds(&mut self, req: &SceneRequest, what: &BoundsRequest) -> Result<Vec<PrimBounds>, BridgeError> {
        let r = self.world_bounds_unsupervised(req, what);
        self.supervised(r)
    }

    fn world_bounds_unsupervised(&mut self, req: &SceneRequest, what: &BoundsRequest) -> Result<Vec<PrimBounds>, BridgeError> {
        self.send(Message::new(json!({
            "type": "world_bounds",
            "stage": req.stage.to_string_lossy(),
            "frames": req.frames.map(|(a, b)| vec![a, b]),
            "set": what.set,
            "exclude": what.exclude,
            "keep_out": what.keep_out,
        })))?;
        let m = self.receive()?;
        if m.kind() != "world_bounds" {
            return Err(perr(format!("expected world_bounds, got {}", m.kind())));
        }
        let out = decode(&m)?;
        self.expect_done()?;
        Ok(out)
    }
}

fn decode(m: &Message) -> Result<Vec<PrimBounds>, BridgeError> {
    let strings = |k: &str| -> Vec<String> { m.get(k).as_array().map(|a| a.iter().map(|v| v.as_str().unwrap_or("").to_string()).collect()).unwrap_or_default() };
    let (paths, kinds) = (strings("paths"), strings("kinds"));
    if paths.len() != kinds.len() {
        return Err(perr("world_bounds: paths and kinds disagree in length"));
    }
    let (rows, _) = m.u32s(m.get("prim"))?;
    let (boxes, shape) = m.f64s(m.get("boxes"))?;
    if shape != [rows.len(), 6] {
        return Err(perr(format!("world_bounds: boxes of shape {shape:?}, expected [{}, 6]", rows.len())));
    }
    let mut out: Vec<PrimBounds> = paths
        .into_iter()
        .zip(kinds)
        .map(|(path, kind)| {
            let kind = match kind.as_str() {
                "gprim" => Ok(BoundsKind::Gprim),
                "instance" => Ok(BoundsKind::Instance),
                "skel" => Ok(BoundsKind::Skel),
                "keep_out" => Ok(BoundsKind::KeepOut),
                other => Err(perr(format!("world_bounds: unknown kind {other:?}"))),
            }?;
            Ok(PrimBounds { path, kind, boxes: vec![] })
        })
        .collect::<Result<_, BridgeError>>()?;
    for (r, b) in rows.iter().zip(boxes.chunks_exact(6)) {
        if b.iter().any(|x| !x.is_finite()) {
            continue; // pxr's empty or unbounded box: nothing to keep out of
        }
        let prim = out.get_mut(*r as usize).ok_or_else(|| perr("world_bounds: prim index out of range"))?;
        prim.boxes.push(Aabb { min: DVec3::new(b[0], b[1], b[2]), max: DVec3::new(b[3], b[4], b[5]) });
    }
    Ok(out)
}
