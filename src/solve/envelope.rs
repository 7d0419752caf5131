//! The interaxial over the shot: per-frame maxima and the rate-limited
//! envelope.
//!
//! Per frame, the budget and the bracket `[n, f]` of depths in view
//! (docs/CONTRACT.md §Math: `P(z) = k t Ws (1/C − 1/z)`) bound the
//! interaxial `t` and the convergence `u = 1/C`:
//!
//! * far end:  `k t Ws (u − 1/f) <= B+`
//! * near end: `k t Ws (1/n − u) <= B−`
//!
//! With the convergence free, adding both gives the largest interaxial
//! `t_max = (B+ + B−) / (k Ws (1/n − 1/f))`, reached with both ends on their
//! budget at `u* = (B− /f + B+ /n) / (B+ + B−)` ([`balanced_convergence`]);
//! with `u` fixed, each end bounds `t` alone ([`t_max_at`]). `f = ∞` (far
//! geometry past every bound, or a frame with nothing in view) is `1/f = 0`:
//! the far end then bounds `t` through `P(∞) = k t Ws u`. Both are capped by
//! `--max-interaxial`.
//!
//! No breathing: `t` changes by at most `R` of itself from one frame to the
//! next. The best such series under the per-frame maxima is the envelope
//! `e(f) = min_g t_max(g)·(1+R)^|f−g|` ([`rate_limited_envelope`]), computed
//! exactly by one forward and one backward pass; it is the solved interaxial
//! itself (100 % of the envelope), so a change starts as early as the shot
//! needs it: the interaxial shrinks toward an object entering on frame 1040
//! from as many frames before as the rate requires, and never exceeds any
//! frame's maximum.

/// One frame's bracket: the nearest and farthest depth in view (`far` may be
/// `f64::INFINITY`). `None` on a frame: nothing in view.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Bracket {
    pub near: f64,
    pub far: f64,
}

impl Bracket {
    /// The smallest bracket holding both.
    pub fn union(a: Option<Bracket>, b: Option<Bracket>) -> Option<Bracket> {
        match (a, b) {
            (Some(a), Some(b)) => Some(Bracket { near: a.near.min(b.near), far: a.far.max(b.far) }),
            (x, None) | (None, x) => x,
        }
    }
}

/// One frame's budget, all in metres on screen, and the rig's `k·Ws`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FrameBudget {
    /// `k · Ws`: parallax per unit of `t·(1/C − 1/z)`.
    pub k_ws: f64,
    /// Largest parallax behind the screen (B+).
    pub positive: f64,
    /// Largest parallax in front of the screen, as a positive number (B−).
    pub negative: f64,
}

/// `1/f`, zero for an infinite far end.
fn inv(z: f64) -> f64 {
    if z.is_finite() {
        1.0 / z
    } else {
        0.0
    }
}

/// The largest interaxial with the convergence free (`f64::INFINITY` when the
/// bracket is one depth or empty: the budget then does not bound it).
pub fn t_max_free(bracket: Option<Bracket>, b: &FrameBudget) -> f64 {
    match bracket {
        None => f64::INFINITY,
        Some(br) => {
            let spread = 1.0 / br.near - inv(br.far);
            if spread > 0.0 {
                (b.positive + b.negative) / (b.k_ws * spread)
            } else {
                f64::INFINITY
            }
        }
    }
}

/// The largest interaxial with convergence `u = 1/C` fixed (`u = 0`: a
/// parallel rig). With nothing in view, only `P(∞) = k t Ws u` counts.
pub fn t_max_at(u: f64, bracket: Option<Bracket>, b: &FrameBudget) -> f64 {
    let (near_inv, far_inv) = match bracket {
        Some(br) => (1.0 / br.near, inv(br.far)),
        None => (f64::NEG_INFINITY, 0.0),
    };
    let behind = if u > far_inv { b.positive / (b.k_ws * (u - far_inv)) } else { f64::INFINITY };
    let before = if u < near_inv { b.negative / (b.k_ws * (near_inv - u)) } else { f64::INFINITY };
    behind.min(before)
}

/// The convergence `u = 1/C` at which both ends use the same share of their
/// budgets; at `t_max_free` both ends touch their budgets there. `None` with
/// nothing in view.
pub fn balanced_convergence(bracket: Option<Bracket>, b: &FrameBudget) -> Option<f64> {
    let br = bracket?;
    Some((b.negative * inv(br.far) + b.positive / br.near) / (b.positive + b.negative))
}

/// The band of `u = 1/C` that keeps both ends within budget at interaxial
/// `t`: `[1/n − B−/(k Ws t), 1/f + B+/(k Ws t)]`, the lower end raised to
/// `floor` (convergence no farther than the far clipping plane). Empty
/// (`lo > hi`) when `t` exceeds [`t_max_free`].
pub fn convergence_band(t: f64, bracket: Option<Bracket>, b: &FrameBudget, floor: f64) -> (f64, f64) {
    let (near_inv, far_inv) = match bracket {
        Some(br) => (1.0 / br.near, inv(br.far)),
        None => (f64::NEG_INFINITY, 0.0),
    };
    let hi = far_inv + b.positive / (b.k_ws * t);
    let lo = (near_inv - b.negative / (b.k_ws * t)).max(floor.min(hi));
    (lo, hi)
}

/// `min over g of t_max(g)·(1+rate)^|f−g|` for every frame `f`, exactly: a
/// forward pass `a(f) = min(t_max(f), a(f−1)(1+R))`, then a backward pass
/// `e(f) = min(a(f), e(f+1)(1+R))`.
pub fn rate_limited_envelope(t_max: &[f64], rate: f64) -> Vec<f64> {
    let grow = 1.0 + rate;
    let mut e = t_max.to_vec();
    for i in 1..e.len() {
        e[i] = e[i].min(e[i - 1] * grow);
    }
    for i in (0..e.len().saturating_sub(1)).rev() {
        e[i] = e[i].min(e[i + 1] * grow);
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    /// k Ws = 10 (k = 1, a 10 m screen), B+ = 0.1, B− = 0.2.
    fn budget() -> FrameBudget {
        FrameBudget { k_ws: 10.0, positive: 0.1, negative: 0.2 }
    }

    #[test]
    fn a_near_and_a_far_box_by_hand() {
        // Near box at 2, far box at 10: 1/n − 1/f = 0.5 − 0.1 = 0.4,
        // t_max = 0.3 / (10·0.4) = 0.075; u* = (0.2·0.1 + 0.1·0.5)/0.3 = 7/30.
        let br = Some(Bracket { near: 2.0, far: 10.0 });
        let t = t_max_free(br, &budget());
        assert!((t - 0.075).abs() < 1e-15);
        let u = balanced_convergence(br, &budget()).unwrap();
        assert!((u - 7.0 / 30.0).abs() < 1e-15);
        // Both ends touch: P(10) = 10·0.075·(7/30 − 0.1) = 0.1, P(2) = −0.2.
        assert!((10.0 * t * (u - 0.1) - 0.1).abs() < 1e-15);
        assert!((10.0 * t * (u - 0.5) + 0.2).abs() < 1e-15);
        // The band at t_max is that one point.
        let (lo, hi) = convergence_band(t, br, &budget(), 0.0);
        assert!((lo - u).abs() < 1e-15 && (hi - u).abs() < 1e-15);
        // With u fixed at u*, t_max_at finds the same interaxial.
        assert!((t_max_at(u, br, &budget()) - 0.075).abs() < 1e-15);
    }

    #[test]
    fn a_single_plane_does_not_bound_the_interaxial() {
        // A wall at 5 fills the view: n = f = 5. The cap decides; the
        // balanced convergence is on the wall.
        let br = Some(Bracket { near: 5.0, far: 5.0 });
        assert_eq!(t_max_free(br, &budget()), f64::INFINITY);
        assert!((balanced_convergence(br, &budget()).unwrap() - 0.2).abs() < 1e-15);
        // At t = 0.5: band [0.2 − 0.2/5, 0.2 + 0.1/5] = [0.16, 0.22].
        let (lo, hi) = convergence_band(0.5, br, &budget(), 0.0);
        assert!((lo - 0.16).abs() < 1e-15 && (hi - 0.22).abs() < 1e-15);
    }

    #[test]
    fn infinite_depth_bounds_through_p_of_infinity() {
        // A sky at infinity and a near object at 4: 1/n − 0 = 0.25,
        // t_max = 0.3 / 2.5 = 0.12, u* = 0.1·0.25/0.3 = 1/12; P(∞) = 10·0.12/12 = 0.1.
        let br = Some(Bracket { near: 4.0, far: f64::INFINITY });
        assert!((t_max_free(br, &budget()) - 0.12).abs() < 1e-15);
        let u = balanced_convergence(br, &budget()).unwrap();
        assert!((u - 1.0 / 12.0).abs() < 1e-15);
        // Nothing in view: only P(∞) bounds t at a fixed convergence C = 20.
        assert_eq!(t_max_free(None, &budget()), f64::INFINITY);
        assert!((t_max_at(0.05, None, &budget()) - 0.2).abs() < 1e-15);
        // A parallel rig (u = 0) is bounded by its near end only: t <= B− n/(k Ws).
        assert!((t_max_at(0.0, br, &budget()) - 0.08).abs() < 1e-15);
    }

    #[test]
    fn the_envelope_of_an_object_entering_mid_shot() {
        // t_max 1 everywhere but 0.5 from frame 6 on, rate 0.1: the
        // envelope starts shrinking before frame 6, by (1.1)^k.
        let mut t = vec![1.0; 10];
        for v in &mut t[6..] {
            *v = 0.5;
        }
        let e = rate_limited_envelope(&t, 0.1);
        let want = [6, 5, 4, 3, 2, 1, 0, 0, 0, 0].map(|k| 0.5 * 1.1f64.powi(k));
        for (a, b) in e.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{e:?}");
        }
        assert!(e.iter().zip(&t).all(|(a, b)| a <= b));
        // A one-frame dip pulls its neighbours down on both sides.
        let e = rate_limited_envelope(&[1.0, 1.0, 0.5, 1.0, 1.0], 0.5);
        assert_eq!(e, vec![1.0, 0.75, 0.5, 0.75, 1.0]);
    }
}
