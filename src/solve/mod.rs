//! The rig solve (`usdstereo rig`): per frame, the interaxial and the
//! convergence that keep the bracket of depths in view within the shot's
//! parallax budget, eased so the depth does not breathe.
//!
//! The pipeline, on a loaded [`crate::shot::Shot`]:
//!
//! 1. **Bracket** ([`bracket`]): per frame, the nearest and farthest depth
//!    in either eye's view, exact (the clip of detection) or visible (the
//!    z-buffer at the render resolution).
//! 2. **Solve** ([`envelope`], [`convergence`]): per-frame maxima of the
//!    interaxial, the rate-limited envelope of the whole shot, then the
//!    convergence along the taut string of the feasible band of `1/C` (or at
//!    `--converge-on`'s depth, or as authored).
//! 3. **Re-measure.** A new `t` and `C` move the eye frusta (off-axis
//!    offsets and eye positions depend on both), so the bracket of the
//!    solved rig is measured again, and what a frame allows is not a
//!    function of one bracket: a wider rig can see a box at a frame edge
//!    that a narrower one does not. So each frame keeps a search
//!    (`FrameSearch`): the largest interaxial measured within budget, with
//!    the bracket its own rig saw, and the smallest measured over it. The
//!    next pass solves each frame on that bracket, capped at the geometric
//!    middle of the two (bisection, to [`BISECTION_TOLERANCE`]); a bracket
//!    that only crept (its ends moved a little with the eyes) is widened
//!    instead, and a frame with no interaxial known to hold is solved on
//!    the union of every bracket measured on it, below the smallest
//!    interaxial that failed. It stops
//!    when the solved rig's own bracket is within budget on every frame and
//!    the interaxial is within [`ENVELOPE_SHARE`] of the rate-limited
//!    envelope of what each frame can reach (its own bracket's maximum,
//!    below the smallest interaxial found over budget there), and, with
//!    `--converge-on`, the prim's depth has settled to
//!    [`FIXED_POINT_TOLERANCE`]. After [`MAX_ITERATIONS`] the best solution
//!    that held the budget on every frame is returned.
//!
//! The solved rig is rebuilt with [`crate::rig::build_rigs`] from the shot's
//! own rig input with the solved values written in, rounded to the `float`
//! precision the layer stores them at: what is verified is what a reader of
//! the layer sees.
//!
//! **Toe-in** rigs with the StereoCameraAPI are solved in off-axis terms:
//! the parallax model `P(z) = k t Ws (1/C − 1/z)` is exact on the rig's view
//! axis and ignores the keystone toward the frame edges (the approximation);
//! the brackets are measured with the real toe-in frusta. A toe-in
//! `stereoRole` pair is refused ([`SolveError::ToeInPair`]): overriding it
//! would need new eye rotations the shot did not author.

pub mod bracket;
pub mod budget;
pub mod chart;
pub mod convergence;
pub mod envelope;
pub mod layer;
pub mod report;

use glam::DAffine3;

use crate::detect::{self, DepthEnd, DetectIndex};
use crate::frustum::farther_than;
use crate::polytope::ConvexVolume;
use crate::rig::{self, ConvergenceMode, RigError, ScreenOverrides, StereoRig};
use crate::scene::{RigInput, Scene};
use bracket::{BracketMode, BracketMeter};
use budget::{BudgetSpec, DEFAULT_NEGATIVE_FRACTION};
use envelope::{Bracket, FrameBudget};

/// Passes of solve and re-measure before the solve stops (with the best
/// solution that held the budget on every frame).
pub const MAX_ITERATIONS: usize = 16;
/// A frame's search for its largest interaxial stops when the smallest
/// interaxial measured over budget is within this fraction above the
/// largest measured within it.
pub const BISECTION_TOLERANCE: f64 = 0.02;
/// A `--converge-on` depth has settled when it moves less than this
/// fraction between passes.
pub const FIXED_POINT_TOLERANCE: f64 = 1e-6;
/// The solve aims this fraction inside each budget, so the values rounded
/// to `float` for the layer (about 6e-8 relative) still hold it.
pub const BUDGET_MARGIN: f64 = 1e-6;
/// The interaxial eases at this fraction below `--ease-rate`, for the same
/// reason.
pub const RATE_MARGIN: f64 = 1e-4;
/// A solution that holds the budget is taken when its interaxial is at
/// least this share, on every frame, of the rate-limited envelope of what
/// each frame can reach; below, the search goes on.
pub const ENVELOPE_SHARE: f64 = 0.95;
/// The solved `1/C` is kept this fraction of itself inside each frame's
/// band: four times the relative rounding of a `float` (2^-24), which is
/// what the layer stores the convergence as.
pub const FLOAT_ROUNDING: f64 = 4.0 / 16_777_216.0;
/// `--ease-rate`'s default: 2 % per frame.
pub const DEFAULT_EASE_RATE: f64 = 0.02;

/// Where the convergence goes.
#[derive(Clone, Debug, PartialEq)]
pub enum ConvergenceTarget {
    /// Where both bracket ends touch their budgets (on the taut string of
    /// the feasible band when the interaxial leaves room).
    Touch,
    /// On a prim: its nearest depth in view, or its centre.
    Prim { path: String, at: PrimPoint },
    /// As authored (`--keep convergence`).
    Keep,
}

/// Which depth of a `--converge-on` prim.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrimPoint {
    Nearest,
    Centre,
}

/// The solve's options.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveOptions {
    /// `None`: `stereo:maxPositiveParallax` (or `--max-parallax`).
    pub positive: Option<BudgetSpec>,
    /// `None`: `stereo:maxNegativeParallax`, else 2 % of the screen width.
    pub negative: Option<BudgetSpec>,
    pub ease_rate: f64,
    /// `None`: twice the shot's largest authored interaxial.
    pub max_interaxial: Option<f64>,
    pub convergence: ConvergenceTarget,
    /// `--keep interaxial`: solve the convergence alone.
    pub keep_interaxial: bool,
    pub bracket: BracketMode,
    /// The render width (pixels): for `px` budgets and `--bracket visible`.
    pub render_width: u32,
    pub render_height: u32,
}

/// Why the rig cannot be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("--ease-rate {0} must be a finite number > 0")]
    BadRate(f64),
    #[error("--max-interaxial {0} must be a finite number > 0 (scene units)")]
    BadMaxInteraxial(f64),
    #[error("--keep interaxial and --keep convergence together leave nothing to solve")]
    NothingToSolve,
    #[error("{prim}: a parallel rig converges at infinity; --converge-on and a solved convergence need an offAxis or toeIn rig")]
    ParallelConvergence { prim: String },
    #[error("--converge-on {0}: no geometry that counts for detection at or below that prim")]
    NoSuchPrim(String),
    #[error("--converge-on {prim}: the prim is behind the camera on frame {frame}")]
    PrimBehind { prim: String, frame: f64 },
    #[error("{prim}: a toe-in stereoRole pair cannot be solved (its eyes would need new rotations); convert it to an off-axis pair or a StereoCameraAPI rig")]
    ToeInPair { prim: String },
    #[error("{prim}: the eye camera's parent transform on frame {frame} is singular, so its position cannot be overridden exactly")]
    EyeNotOverridable { prim: String, frame: f64 },
    #[error("--keep interaxial: the authored interaxial {interaxial} on frame {frame} is more than the budget allows with any convergence ({t_max}); drop --keep interaxial or widen the budget")]
    InteraxialOverBudget { frame: f64, interaxial: f64, t_max: f64 },
    #[error("the solve did not settle in {MAX_ITERATIONS} passes (the bracket of the solved rig keeps moving); frame {frame} is still over budget")]
    NotSettled { frame: f64 },
    #[error("the solved rig is not valid: {0}")]
    Rig(#[from] RigError),
}

/// One frame of the solve, before and after.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SolvedFrame {
    pub frame: f64,
    /// Metres (the budgets are metres on this screen).
    pub screen_width: f64,
    pub budget: FrameBudget,
    pub bracket_before: Option<Bracket>,
    pub bracket_after: Option<Bracket>,
    pub interaxial_before: f64,
    pub interaxial_after: f64,
    /// `f64::INFINITY` for a parallel rig.
    pub convergence_before: f64,
    pub convergence_after: f64,
    /// The largest interaxial the budget and the cap allow on this frame
    /// (convergence free, on the solve's bracket, below the search's cap
    /// where a wider rig was found over budget).
    pub t_max: f64,
    /// The rate-limited envelope of `t_max` on this frame.
    pub envelope: f64,
}

impl SolvedFrame {
    /// Parallax (metres) at the near and far end of a bracket for `t`, `C`.
    pub fn parallax_at(&self, bracket: Option<Bracket>, t: f64, c: f64) -> Option<(f64, f64)> {
        let b = bracket?;
        let p = |z: f64| self.budget.k_ws * t * (1.0 / c - if z.is_finite() { 1.0 / z } else { 0.0 });
        Some((p(b.near), p(b.far)))
    }
}

/// The solved shot: per-frame values and the rebuilt rigs.
#[derive(Clone, Debug)]
pub struct Solution {
    pub frames: Vec<SolvedFrame>,
    /// The rig input with the solved values (what the layer authors).
    pub input: RigInput,
    pub rigs: Vec<StereoRig>,
    pub max_interaxial: f64,
    pub iterations: usize,
}

/// The budgets of every frame, in metres on screen, with the rig's `k Ws`.
pub fn frame_budgets(rigs: &[StereoRig], positive: Option<BudgetSpec>, negative: Option<BudgetSpec>, render_width: u32) -> Vec<FrameBudget> {
    rigs.iter()
        .map(|r| {
            let positive = positive.map_or(r.max_positive_parallax, |b| b.metres(r.screen_width, render_width));
            let negative = negative
                .map(|b| b.metres(r.screen_width, render_width))
                .or(r.max_negative_parallax)
                .unwrap_or(DEFAULT_NEGATIVE_FRACTION * r.screen_width);
            FrameBudget { k_ws: r.k * r.screen_width, positive, negative }
        })
        .collect()
}

/// The before/after comparison of a solve read back from a shot (the
/// `report` of a shot composed with a rig layer): the exact brackets of the
/// first `counted` placements under the `before` (authored) and `after`
/// (composed) rigs, each frame's `t_max` and the envelope at `rate` on the
/// after brackets.
pub fn compare(scene: &Scene, counted: usize, before: &[StereoRig], after: &[StereoRig], budgets: &[FrameBudget], cap: f64, rate: f64) -> Vec<SolvedFrame> {
    let index = DetectIndex::new(scene);
    let meter = BracketMeter { scene, counted, index: &index, colors: &[], mode: BracketMode::Exact, width: 1, height: 1 };
    let (b0, b1) = (meter.measure(before), meter.measure(after));
    let t_max: Vec<f64> = (0..after.len()).map(|i| envelope::t_max_free(b1[i], &budgets[i]).min(cap)).collect();
    let env = envelope::rate_limited_envelope(&t_max, rate);
    solved_frames(before, after, budgets, (&b0, &b1), &t_max, &env)
}

/// The per-frame record of a solve: `before`/`after` rigs with their
/// brackets, the budget, each frame's maximum and the envelope.
fn solved_frames(before: &[StereoRig], after: &[StereoRig], budgets: &[FrameBudget], brackets: (&[Option<Bracket>], &[Option<Bracket>]), t_max: &[f64], envelope: &[f64]) -> Vec<SolvedFrame> {
    (0..after.len())
        .map(|i| SolvedFrame {
            frame: after[i].time,
            screen_width: after[i].screen_width,
            budget: budgets[i],
            bracket_before: brackets.0[i],
            bracket_after: brackets.1[i],
            interaxial_before: before[i].interaxial,
            interaxial_after: after[i].interaxial,
            convergence_before: before[i].convergence,
            convergence_after: after[i].convergence,
            t_max: t_max[i],
            envelope: envelope[i],
        })
        .collect()
}

/// A budget this fraction tighter (the solve's aim, [`BUDGET_MARGIN`]).
fn tightened(b: &FrameBudget) -> FrameBudget {
    FrameBudget { positive: b.positive * (1.0 - BUDGET_MARGIN), negative: b.negative * (1.0 - BUDGET_MARGIN), ..*b }
}

/// Whether the parallax of `bracket`'s ends under `rig` is within `budget`.
pub fn within_budget(rig: &StereoRig, bracket: Option<Bracket>, budget: &FrameBudget) -> bool {
    let p = |z: f64| budget.k_ws * rig.interaxial * (1.0 / rig.convergence - if z.is_finite() { 1.0 / z } else { 0.0 });
    match bracket {
        None => p(f64::INFINITY) <= budget.positive,
        Some(b) => p(b.far) <= budget.positive && p(b.near) >= -budget.negative,
    }
}

/// Solves the rig of `scene` (whose authored rigs are `rigs`).
pub fn solve(scene: &Scene, rigs: &[StereoRig], screen: &ScreenOverrides, colors: &[[f32; 3]], options: &SolveOptions) -> Result<Solution, SolveError> {
    if !(options.ease_rate.is_finite() && options.ease_rate > 0.0) {
        return Err(SolveError::BadRate(options.ease_rate));
    }
    if let Some(m) = options.max_interaxial {
        if !(m.is_finite() && m > 0.0) {
            return Err(SolveError::BadMaxInteraxial(m));
        }
    }
    if options.keep_interaxial && options.convergence == ConvergenceTarget::Keep {
        return Err(SolveError::NothingToSolve);
    }
    let parallel = rigs[0].mode == ConvergenceMode::Parallel;
    if parallel && (options.keep_interaxial || matches!(options.convergence, ConvergenceTarget::Prim { .. })) {
        return Err(SolveError::ParallelConvergence { prim: scene.rig.anchor_path().into() });
    }
    if let RigInput::Pair { parent, .. } = &scene.rig {
        if rigs[0].mode == ConvergenceMode::ToeIn {
            return Err(SolveError::ToeInPair { prim: parent.clone() });
        }
    }
    let prim_placements = match &options.convergence {
        ConvergenceTarget::Prim { path, .. } => {
            let under = format!("{}/", path.trim_end_matches('/'));
            let list: Vec<usize> = (0..scene.placements.len()).filter(|&i| scene.placements[i].label == *path || scene.placements[i].label.starts_with(&under)).collect();
            if list.is_empty() {
                return Err(SolveError::NoSuchPrim(path.clone()));
            }
            list
        }
        _ => vec![],
    };
    let max_interaxial = options.max_interaxial.unwrap_or_else(|| 2.0 * rigs.iter().map(|r| r.interaxial).fold(0.0, f64::max));
    let budgets = frame_budgets(rigs, options.positive, options.negative, options.render_width);
    let aims: Vec<FrameBudget> = budgets.iter().map(tightened).collect();
    let index = DetectIndex::new(scene);
    let meter = BracketMeter { scene, counted: scene.placements.len(), index: &index, colors, mode: options.bracket, width: options.render_width, height: options.render_height };
    let before = meter.measure(rigs);
    let mut search: Vec<FrameSearch> = before.iter().map(|&b| FrameSearch::new(b)).collect();
    let mut current: Vec<StereoRig> = rigs.to_vec();
    // The best solution that held the budget on every frame so far.
    let mut best: Option<Solution> = None;
    let mut last_over = 0;
    for pass in 1..=MAX_ITERATIONS {
        // The convergence each frame must have, if one is imposed.
        let (fixed_u, depths) = imposed_convergence(scene, &index, &prim_placements, &current, rigs, parallel, &options.convergence)?;
        let bracket: Vec<Option<Bracket>> = search.iter().map(FrameSearch::bracket).collect();
        let caps: Vec<f64> = search.iter().map(|s| s.cap(max_interaxial)).collect();
        let (t_max, t, u) = solve_values(rigs, &bracket, &aims, fixed_u.as_deref(), options, &caps)?;
        let envelope = if options.keep_interaxial { t.clone() } else { envelope::rate_limited_envelope(&t_max, options.ease_rate * (1.0 - RATE_MARGIN)) };
        let input = solved_input(&scene.rig, rigs, &t, &u)?;
        let solved = rig::build_rigs(&input, &scene.frames, screen)?;
        let measured = meter.measure(&solved);
        let within: Vec<bool> = (0..solved.len()).map(|i| within_budget(&solved[i], measured[i], &budgets[i])).collect();
        for i in 0..solved.len() {
            // Over budget on a bracket that grew only a little (the ends
            // moved with the eyes), or that something entered.
            let merged = widened(bracket[i], measured[i]);
            let crept = !within[i] && merged != bracket[i] && frame_t_max(fixed_u.as_deref(), i, merged, &aims[i]) >= ENVELOPE_SHARE * t[i];
            search[i].record(t[i], measured[i], within[i], crept);
        }
        let settled = match (&options.convergence, &depths) {
            (ConvergenceTarget::Prim { at, path }, Some(used)) => {
                let now = prim_depths(scene, &index, &prim_placements, &solved, *at, path)?;
                now.iter().zip(used).all(|(a, b)| (a - b).abs() <= FIXED_POINT_TOLERANCE * b.abs())
            }
            _ => true,
        };
        current = solved;
        if let Some(i) = within.iter().position(|w| !w) {
            last_over = i;
            continue;
        }
        let frames = solved_frames(rigs, &current, &budgets, (&before, &measured), &t_max, &envelope);
        let solution = Solution { frames, input, rigs: current.clone(), max_interaxial, iterations: pass };
        // Close enough to what the frames allow: every frame within
        // ENVELOPE_SHARE of the rate-limited envelope of what each frame
        // can reach (its own bracket's maximum, below the smallest
        // interaxial that was over budget there).
        let close = options.keep_interaxial || {
            let reach: Vec<f64> = (0..t.len()).map(|i| frame_t_max(fixed_u.as_deref(), i, measured[i], &aims[i]).min(search[i].reachable(max_interaxial))).collect();
            let reach = envelope::rate_limited_envelope(&reach, options.ease_rate * (1.0 - RATE_MARGIN));
            (0..t.len()).all(|i| t[i] >= ENVELOPE_SHARE * reach[i])
        };
        if close && settled {
            return Ok(solution);
        }
        let total = |s: &Solution| s.rigs.iter().map(|r| r.interaxial).sum::<f64>();
        if settled && best.as_ref().is_none_or(|b| total(&solution) > total(b)) {
            best = Some(solution);
        }
    }
    best.ok_or(SolveError::NotSettled { frame: rigs[last_over].time })
}

/// What the solve has learnt of one frame's interaxial over its passes.
///
/// A wider rig can see geometry a narrower one does not (a box at a frame
/// edge), so the largest interaxial a frame allows is not a function of
/// one bracket: it is found by bisection between the largest interaxial
/// measured within budget (with the bracket its own rig saw) and the
/// smallest measured over it.
#[derive(Clone, Copy, Debug)]
struct FrameSearch {
    /// The largest interaxial whose rig held the budget, and its bracket.
    feasible: Option<(f64, Option<Bracket>)>,
    /// The smallest interaxial whose rig was over budget (∞: none yet).
    infeasible: f64,
    /// Every bracket measured (with the authored rig's), solved on while no
    /// interaxial is known to hold: its maximum holds the budget for every
    /// rig measured so far.
    wide: Option<Bracket>,
}

impl FrameSearch {
    fn new(authored: Option<Bracket>) -> FrameSearch {
        FrameSearch { feasible: None, infeasible: f64::INFINITY, wide: authored }
    }

    /// The bracket to solve this frame on.
    fn bracket(&self) -> Option<Bracket> {
        self.feasible.map_or(self.wide, |(_, b)| b)
    }

    /// The interaxial this frame may be given on the next pass: the
    /// geometric middle of the known-good and known-bad ones, until they
    /// are within [`BISECTION_TOLERANCE`].
    fn cap(&self, max_interaxial: f64) -> f64 {
        match self.feasible {
            Some((good, _)) if self.infeasible.is_finite() => {
                if self.infeasible <= good * (1.0 + BISECTION_TOLERANCE) {
                    good
                } else {
                    (good * self.infeasible).sqrt()
                }
            }
            // Nothing held yet: below what did not.
            None if self.infeasible.is_finite() => self.infeasible * (1.0 - BISECTION_TOLERANCE),
            _ => max_interaxial,
        }
        .min(max_interaxial)
    }

    /// The most this frame is known to allow, at best: below the smallest
    /// interaxial that was over budget.
    fn reachable(&self, max_interaxial: f64) -> f64 {
        match self.feasible {
            Some((good, _)) if self.infeasible <= good * (1.0 + BISECTION_TOLERANCE) => good,
            _ => self.infeasible,
        }
        .min(max_interaxial)
    }

    /// Learns from the rig of interaxial `t` on this frame, whose own
    /// bracket was `measured`. Over budget on a bracket that `crept` (it
    /// grew, and what the widened one allows is at least
    /// [`ENVELOPE_SHARE`] of `t`), the frame is solved on the widened
    /// bracket; otherwise (something came into view, or the solve's own
    /// values missed on the bracket it used) `t` bounds the bisection.
    fn record(&mut self, t: f64, measured: Option<Bracket>, within: bool, crept: bool) {
        if within {
            if self.feasible.is_none_or(|(good, _)| t >= good) {
                self.feasible = Some((t, measured));
            }
            return;
        }
        self.wide = widened(self.wide, measured);
        if crept {
            if let Some((_, bracket)) = &mut self.feasible {
                *bracket = widened(*bracket, measured);
            }
            return;
        }
        self.infeasible = self.infeasible.min(t);
        // Over budget below an interaxial that held it (the convergence
        // moved): what was learnt there no longer holds.
        if self.feasible.is_some_and(|(good, _)| good >= t) {
            self.feasible = None;
        }
    }
}

/// Frame `i`'s largest interaxial on `bracket`: at its imposed convergence,
/// or with the convergence free.
fn frame_t_max(fixed_u: Option<&[f64]>, i: usize, bracket: Option<Bracket>, aim: &FrameBudget) -> f64 {
    match fixed_u {
        Some(u) => envelope::t_max_at(u[i], bracket, aim),
        None => envelope::t_max_free(bracket, aim),
    }
}

/// The smallest bracket whose budget holds both: nothing in view (`None`)
/// bounds only the parallax at infinity, so with geometry on the other side
/// it widens the far end to infinity.
fn widened(a: Option<Bracket>, b: Option<Bracket>) -> Option<Bracket> {
    match (a, b) {
        (Some(x), None) | (None, Some(x)) => Some(Bracket { near: x.near, far: f64::INFINITY }),
        (a, b) => Bracket::union(a, b),
    }
}

/// The convergence (`u = 1/C`) every frame must have, if one is imposed,
/// and with `--converge-on` the prim's depths under `current`.
#[allow(clippy::type_complexity)]
fn imposed_convergence(scene: &Scene, index: &DetectIndex<'_>, prim_placements: &[usize], current: &[StereoRig], rigs: &[StereoRig], parallel: bool, target: &ConvergenceTarget) -> Result<(Option<Vec<f64>>, Option<Vec<f64>>), SolveError> {
    Ok(match target {
        _ if parallel => (Some(vec![0.0; rigs.len()]), None),
        ConvergenceTarget::Keep => (Some(rigs.iter().map(|r| 1.0 / r.convergence).collect()), None),
        ConvergenceTarget::Prim { path, at } => {
            let depths = prim_depths(scene, index, prim_placements, current, *at, path)?;
            // The convergence the layer will hold (a float), so the
            // interaxial is solved for the value a reader sees.
            (Some(depths.iter().map(|&d| 1.0 / as_float(d)).collect()), Some(depths))
        }
        ConvergenceTarget::Touch => (None, None),
    })
}

/// Per frame: the maximum interaxial, the solved interaxial and `u = 1/C`.
type Values = (Vec<f64>, Vec<f64>, Vec<f64>);

fn solve_values(rigs: &[StereoRig], bracket: &[Option<Bracket>], aims: &[FrameBudget], fixed_u: Option<&[f64]>, options: &SolveOptions, caps: &[f64]) -> Result<Values, SolveError> {
    let n = rigs.len();
    let t_max: Vec<f64> = (0..n)
        .map(|i| frame_t_max(fixed_u, i, bracket[i], &aims[i]))
        .zip(caps)
        .map(|(t, cap)| t.min(*cap))
        .collect();
    let t: Vec<f64> = if options.keep_interaxial {
        for i in 0..n {
            let free = envelope::t_max_free(bracket[i], &aims[i]);
            if rigs[i].interaxial > free * (1.0 + BUDGET_MARGIN) {
                return Err(SolveError::InteraxialOverBudget { frame: rigs[i].time, interaxial: rigs[i].interaxial, t_max: free });
            }
        }
        rigs.iter().map(|r| r.interaxial).collect()
    } else {
        envelope::rate_limited_envelope(&t_max, options.ease_rate * (1.0 - RATE_MARGIN))
    };
    let u = match fixed_u {
        Some(u) => u.to_vec(),
        None => {
            let bands: Vec<(f64, f64)> = (0..n)
                .map(|i| {
                    let (lo, hi) = envelope::convergence_band(t[i], bracket[i], &aims[i], 1.0 / rigs[i].far);
                    let (lo, hi) = (lo.min(hi), hi);
                    // Inside by the rounding of C to the layer's float:
                    // where the ends are close to the screen, 1/C − 1/z is
                    // a small difference and the rounding of C is large in
                    // it, beyond BUDGET_MARGIN.
                    let d = FLOAT_ROUNDING * lo.abs().max(hi.abs());
                    if hi - lo > 2.0 * d {
                        (lo + d, hi - d)
                    } else {
                        (0.5 * (lo + hi), 0.5 * (lo + hi))
                    }
                })
                .collect();
            let (lo, hi): (Vec<f64>, Vec<f64>) = bands.into_iter().unzip();
            let balanced: Vec<f64> = (0..n).filter_map(|i| envelope::balanced_convergence(bracket[i], &aims[i])).collect();
            let hint = if balanced.is_empty() { rigs.iter().map(|r| 1.0 / r.convergence).sum::<f64>() / n as f64 } else { balanced.iter().sum::<f64>() / balanced.len() as f64 };
            convergence::taut_string(&lo, &hi, hint)
        }
    };
    Ok((t_max, t, u))
}

/// The depth of the `--converge-on` prim on every frame under `rigs`.
fn prim_depths(scene: &Scene, index: &DetectIndex<'_>, placements: &[usize], rigs: &[StereoRig], at: PrimPoint, path: &str) -> Result<Vec<f64>, SolveError> {
    rigs.iter()
        .enumerate()
        .map(|(i, r)| {
            let d = match at {
                PrimPoint::Nearest => detect::depth_end_in_view(scene, index, placements.iter().copied(), i, r, DepthEnd::Nearest).or_else(|| {
                    // Out of view: its nearest depth in front of the near plane.
                    let front = ConvexVolume { planes: vec![farther_than(r.near)] };
                    let mut clipper = crate::clip::Clipper::default();
                    let w2r = r.world_to_rig();
                    placements
                        .iter()
                        .filter_map(|&p| detect::placement_depth_end(scene, index, p, i, &w2r, &front, DepthEnd::Nearest, f64::INFINITY, detect::Culling::On, &Default::default(), &mut clipper))
                        .reduce(f64::min)
                }),
                PrimPoint::Centre => {
                    let boxes = placements.iter().filter(|&&p| scene.placements[p].visible(i)).map(|&p| {
                        let pl = &scene.placements[p];
                        scene.meshes[pl.mesh as usize].bounds.at(i).transformed(pl.local_to_world.at(i))
                    });
                    boxes.reduce(|a, b| a.union(&b)).map(|b| -r.world_to_rig().transform_point3(b.center()).z).filter(|d| *d > 0.0)
                }
            };
            d.ok_or_else(|| SolveError::PrimBehind { prim: path.into(), frame: r.time })
        })
        .collect()
}

/// `v` as the `float` the layer stores.
fn as_float(v: f64) -> f64 {
    v as f32 as f64
}

/// The shot's rig input with interaxial `t` and convergence `1/u` on every
/// frame (`u = 0`: parallel, the convergence stays at infinity).
pub fn solved_input(input: &RigInput, rigs: &[StereoRig], t: &[f64], u: &[f64]) -> Result<RigInput, SolveError> {
    let mut out = input.clone();
    match &mut out {
        RigInput::Api { attributes, .. } => {
            attributes.interaxial = Some(t.iter().map(|&v| as_float(v)).collect());
            if u.iter().all(|&v| v > 0.0) {
                attributes.convergence_distance = Some(u.iter().map(|&v| as_float(1.0 / v)).collect());
            }
        }
        RigInput::Pair { parent_to_world, left, right, .. } => {
            for i in 0..t.len() {
                let det = parent_to_world[i].matrix3.determinant();
                if det == 0.0 || !det.is_finite() {
                    return Err(SolveError::EyeNotOverridable { prim: left.path.clone(), frame: rigs[i].time });
                }
                let (pl, pr) = (left.local_to_world[i].translation, right.local_to_world[i].translation);
                let (mid, dir) = (0.5 * (pl + pr), (pr - pl).normalize());
                left.local_to_world[i].translation = mid - 0.5 * t[i] * dir;
                right.local_to_world[i].translation = mid + 0.5 * t[i] * dir;
                // The eyes as pxr will compose them from the layer's locals.
                let (l, r) = eye_locals(&parent_to_world[i], &left.local_to_world[i], &right.local_to_world[i]);
                left.local_to_world[i] = parent_to_world[i] * l;
                right.local_to_world[i] = parent_to_world[i] * r;
                let base = 0.5 * (left.horizontal_aperture_offset[i] + right.horizontal_aperture_offset[i]);
                left.horizontal_aperture_offset[i] = as_float(base + left.focal_length[i] * 0.5 * t[i] * u[i]);
                right.horizontal_aperture_offset[i] = as_float(base - right.focal_length[i] * 0.5 * t[i] * u[i]);
            }
        }
    }
    Ok(out)
}

/// Two eyes whose orientations differ less than this (matrix entries) are
/// given one shared local orientation, and a local orientation this close
/// to the identity is the identity: an off-axis pair must compose to eyes
/// that are parallel to the last bit, or a reader measuring the angle
/// between them (`acos` near 1 magnifies 1e-16 to 1e-8) sees a toe-in.
pub const SHARED_ORIENTATION_TOLERANCE: f64 = 1e-9;

/// The eye cameras' local transforms (in the pair's parent) for their world
/// ones: the same orientation for both when they are parallel
/// ([`SHARED_ORIENTATION_TOLERANCE`]), positions from the world ones.
pub fn eye_locals(parent_to_world: &DAffine3, left: &DAffine3, right: &DAffine3) -> (DAffine3, DAffine3) {
    let inv = parent_to_world.inverse();
    let (l, r) = (inv * *left, inv * *right);
    let close = |a: &glam::DMat3, b: &glam::DMat3| a.to_cols_array().iter().zip(b.to_cols_array()).all(|(x, y)| (x - y).abs() <= SHARED_ORIENTATION_TOLERANCE);
    if !close(&l.matrix3, &r.matrix3) {
        return (l, r);
    }
    let shared = if close(&l.matrix3, &glam::DMat3::IDENTITY) { glam::DMat3::IDENTITY } else { l.matrix3 };
    (DAffine3 { matrix3: shared, translation: l.translation }, DAffine3 { matrix3: shared, translation: r.translation })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{test_scene, CameraSamples, Mesh, StereoAttributes, Track};
    use glam::{DAffine3, DVec3, Vec3};

    fn options() -> SolveOptions {
        SolveOptions {
            positive: Some(BudgetSpec::Metres(0.1)),
            negative: Some(BudgetSpec::Metres(0.2)),
            ease_rate: 0.02,
            max_interaxial: Some(1.0),
            convergence: ConvergenceTarget::Touch,
            keep_interaxial: false,
            bracket: BracketMode::Exact,
            render_width: 1920,
            render_height: 1080,
        }
    }

    /// A camera at the origin: 36 mm aperture, 36 mm focal (k = 1), clip 0.1..1000.
    fn camera(path: &str, world: DAffine3, offset: f64) -> CameraSamples {
        CameraSamples {
            path: path.into(),
            projection: vec!["perspective".into()],
            local_to_world: vec![world],
            focal_length: vec![36.0],
            horizontal_aperture: vec![36.0],
            vertical_aperture: vec![24.0],
            horizontal_aperture_offset: vec![offset],
            vertical_aperture_offset: vec![0.0],
            near: vec![0.1],
            far: vec![1000.0],
        }
    }

    /// A quad facing the camera at `depth`, half-size `half`.
    fn quad_scene(quads: &[(f32, f32)]) -> Scene {
        let mut tris = vec![];
        for &(depth, half) in quads {
            let (a, b, c, d) = (Vec3::new(-half, -half, -depth), Vec3::new(half, -half, -depth), Vec3::new(half, half, -depth), Vec3::new(-half, half, -depth));
            tris.extend([[a, b, c], [a, c, d]]);
        }
        let points: Vec<Vec3> = tris.iter().flatten().copied().collect();
        let idx = (0..tris.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect();
        let mut s = test_scene(Mesh::from_triangles("/m".into(), Track::Static(points), idx).unwrap(), vec![DAffine3::IDENTITY]);
        s.rig = RigInput::Api {
            camera: camera("/Cam", DAffine3::IDENTITY, 0.0),
            attributes: StereoAttributes { path: "/Cam".into(), interaxial: Some(vec![0.1]), convergence_distance: Some(vec![5.0]), ..Default::default() },
        };
        s
    }

    fn run(s: &Scene, o: &SolveOptions) -> Result<Solution, SolveError> {
        let rigs = rig::build_rigs(&s.rig, &s.frames, &ScreenOverrides::default()).unwrap();
        solve(s, &rigs, &ScreenOverrides::default(), &[], o)
    }

    #[test]
    fn a_near_and_a_far_wall_by_hand() {
        // Walls at 2 (small, in view) and 10 (filling the view): k Ws = 10,
        // B+ = 0.1, B− = 0.2: t = 0.3/(10·0.4) = 0.075, 1/C = 7/30 (both
        // ends on their budgets), whatever the eyes' offsets do to the view.
        let s = quad_scene(&[(2.0, 0.3), (10.0, 100.0)]);
        let sol = run(&s, &options()).unwrap();
        let f = &sol.frames[0];
        assert_eq!(f.bracket_after, Some(Bracket { near: 2.0, far: 10.0 }));
        assert!((f.interaxial_after - 0.075).abs() < 1e-7, "{f:?}");
        assert!((f.convergence_after - 30.0 / 7.0).abs() < 1e-5, "{f:?}");
        let (near, far) = f.parallax_at(f.bracket_after, f.interaxial_after, f.convergence_after).unwrap();
        assert!((far - 0.1).abs() < 1e-6 && (near + 0.2).abs() < 1e-6, "{near} {far}");
    }

    #[test]
    fn a_frame_search_bisects_between_what_held_and_what_did_not() {
        let b = |near, far| Some(Bracket { near, far });
        let mut f = FrameSearch::new(b(2.0, 10.0));
        assert_eq!((f.bracket(), f.cap(1.0), f.reachable(1.0)), (b(2.0, 10.0), 1.0, 1.0));
        // Over at 0.8 (a box at 1.5 came into view): solved on both, below
        // 0.8 by the tolerance.
        f.record(0.8, b(1.5, 10.0), false, false);
        assert_eq!((f.bracket(), f.cap(1.0), f.reachable(1.0)), (b(1.5, 10.0), 0.8 * 0.98, 0.8));
        // Within at 0.2 without the box: solved on that, capped at
        // sqrt(0.2 · 0.8) = 0.4.
        f.record(0.2, b(2.0, 10.0), true, false);
        assert_eq!(f.bracket(), b(2.0, 10.0));
        assert!((f.cap(1.0) - 0.4).abs() < 1e-15);
        f.record(0.4, b(2.0, 10.0), true, false);
        // Over at 0.45 by a near end that crept to 1.99: solved on the
        // widened bracket, the bisection untouched.
        f.record(0.45, b(1.99, 10.0), false, true);
        assert_eq!((f.bracket(), f.infeasible), (b(1.99, 10.0), 0.8));
        f.record(0.405, b(1.5, 10.0), false, false);
        // Within 2 %: the search of this frame is over at 0.4.
        assert_eq!((f.cap(1.0), f.reachable(1.0)), (0.4, 0.4));
        // Over below what held (the convergence moved): forgotten.
        f.record(0.3, b(1.5, 10.0), false, false);
        assert_eq!((f.feasible, f.infeasible, f.bracket()), (None, 0.3, b(1.5, 10.0)));
    }

    #[test]
    fn nothing_in_view_widens_the_far_end_to_infinity() {
        let b = Some(Bracket { near: 2.0, far: 10.0 });
        assert_eq!(widened(b, None), Some(Bracket { near: 2.0, far: f64::INFINITY }));
        assert_eq!(widened(None, b), Some(Bracket { near: 2.0, far: f64::INFINITY }));
        assert_eq!(widened(None, None), None);
        assert_eq!(widened(b, Some(Bracket { near: 3.0, far: 20.0 })), Some(Bracket { near: 2.0, far: 20.0 }));
    }

    #[test]
    fn a_single_wall_takes_the_cap_and_converges_on_it() {
        let s = quad_scene(&[(5.0, 100.0)]);
        let sol = run(&s, &options()).unwrap();
        let f = &sol.frames[0];
        assert_eq!(f.interaxial_after, 1.0);
        assert!((f.convergence_after - 5.0).abs() < 1e-5, "{f:?}");
    }

    #[test]
    fn a_toe_in_pair_is_refused_and_bad_options_are_typed() {
        let (t, c) = (0.4_f64, 8.0_f64);
        let a = (t / 2.0 / c).atan();
        let mut s = quad_scene(&[(5.0, 100.0)]);
        s.rig = RigInput::Pair {
            parent: "/R".into(),
            parent_to_world: vec![DAffine3::IDENTITY],
            left: camera("/R/L", DAffine3::from_translation(DVec3::new(-0.2, 0.0, 0.0)) * DAffine3::from_rotation_y(-a), 0.0),
            right: camera("/R/R", DAffine3::from_translation(DVec3::new(0.2, 0.0, 0.0)) * DAffine3::from_rotation_y(a), 0.0),
            attributes: StereoAttributes { path: "/R".into(), ..Default::default() },
        };
        assert!(matches!(run(&s, &options()), Err(SolveError::ToeInPair { .. })));
        let s = quad_scene(&[(5.0, 100.0)]);
        assert_eq!(run(&s, &SolveOptions { ease_rate: 0.0, ..options() }).unwrap_err(), SolveError::BadRate(0.0));
        let both = SolveOptions { keep_interaxial: true, convergence: ConvergenceTarget::Keep, ..options() };
        assert_eq!(run(&s, &both).unwrap_err(), SolveError::NothingToSolve);
        // --keep interaxial: an authored 0.5 is more than t_max = 0.075.
        let mut s = quad_scene(&[(2.0, 0.3), (10.0, 100.0)]);
        if let RigInput::Api { attributes, .. } = &mut s.rig {
            attributes.interaxial = Some(vec![0.5]);
        }
        assert!(matches!(run(&s, &SolveOptions { keep_interaxial: true, ..options() }), Err(SolveError::InteraxialOverBudget { .. })));
    }

    #[test]
    fn a_pair_is_moved_along_its_baseline_and_stays_off_axis() {
        let mut s = quad_scene(&[(2.0, 0.3), (10.0, 100.0)]);
        // An off-axis pair t = 0.4, C = 8 (offsets ±f t/(2C) = ±0.9).
        s.rig = RigInput::Pair {
            parent: "/R".into(),
            parent_to_world: vec![DAffine3::IDENTITY],
            left: camera("/R/L", DAffine3::from_translation(DVec3::new(-0.2, 0.0, 0.0)), 0.9),
            right: camera("/R/R", DAffine3::from_translation(DVec3::new(0.2, 0.0, 0.0)), -0.9),
            attributes: StereoAttributes { path: "/R".into(), ..Default::default() },
        };
        let sol = run(&s, &options()).unwrap();
        let r = &sol.rigs[0];
        assert_eq!(r.mode, ConvergenceMode::OffAxis);
        assert!((r.interaxial - 0.075).abs() < 1e-7 && (r.convergence - 30.0 / 7.0).abs() < 1e-5, "{} {}", r.interaxial, r.convergence);
        assert!(r.rig_to_world.translation.length() < 1e-12, "the midpoint stays");
    }
}
