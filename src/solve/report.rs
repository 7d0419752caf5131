//! What `usdstereo rig --report` writes: per frame, the bracket before and
//! after, the parallax at both ends before and after (metres on screen),
//! the budgets, and the interaxial and convergence before and after.

use serde::Serialize;

use super::envelope::Bracket;
use super::Solution;
use crate::layer::float_json;

/// One frame of the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReportFrame {
    pub frame: f64,
    pub positive_budget: f64,
    pub negative_budget: f64,
    pub bracket_before: Option<Bracket>,
    pub bracket_after: Option<Bracket>,
    /// `[near, far]` parallax in metres; `None` with nothing in view.
    pub parallax_before: Option<[f64; 2]>,
    pub parallax_after: Option<[f64; 2]>,
    pub interaxial_before: f64,
    pub interaxial_after: f64,
    /// `inf` for a parallel rig.
    pub convergence_before: serde_json::Value,
    pub convergence_after: serde_json::Value,
    /// The largest interaxial this frame allows and the rate-limited envelope.
    pub t_max: f64,
    pub envelope: f64,
}

/// The whole report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RigReport {
    pub stage: String,
    pub camera: String,
    pub max_interaxial: f64,
    pub iterations: usize,
    pub frames: Vec<ReportFrame>,
}

fn finite_bracket(b: Option<Bracket>) -> Option<Bracket> {
    // JSON has no infinity: a far end at infinity is reported as f64::MAX.
    b.map(|b| Bracket { near: b.near, far: if b.far.is_finite() { b.far } else { f64::MAX } })
}

impl RigReport {
    pub fn new(stage: &str, camera: &str, solution: &Solution) -> RigReport {
        let frames = solution
            .frames
            .iter()
            .map(|f| {
                let p = |b, t, c| f.parallax_at(b, t, c).map(|(n, far)| [n, far]);
                ReportFrame {
                    frame: f.frame,
                    positive_budget: f.budget.positive,
                    negative_budget: f.budget.negative,
                    bracket_before: finite_bracket(f.bracket_before),
                    bracket_after: finite_bracket(f.bracket_after),
                    parallax_before: p(f.bracket_before, f.interaxial_before, f.convergence_before),
                    parallax_after: p(f.bracket_after, f.interaxial_after, f.convergence_after),
                    interaxial_before: f.interaxial_before,
                    interaxial_after: f.interaxial_after,
                    convergence_before: float_json(f.convergence_before),
                    convergence_after: float_json(f.convergence_after),
                    t_max: if f.t_max.is_finite() { f.t_max } else { f64::MAX },
                    envelope: if f.envelope.is_finite() { f.envelope } else { f64::MAX },
                }
            })
            .collect();
        RigReport { stage: stage.into(), camera: camera.into(), max_interaxial: solution.max_interaxial, iterations: solution.iterations, frames }
    }
}
