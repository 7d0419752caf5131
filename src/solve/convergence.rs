//! Convergence smoothing: the taut string through the feasible band of 1/C.
//!
//! Once the interaxial of every frame is set, each frame leaves a band
//! `[lo, hi]` of `u = 1/C` within which both bracket ends stay in budget
//! ([`super::envelope::convergence_band`]). The convergence follows the
//! **taut string** through these bands: the shortest polyline in the
//! (frame, u) plane that passes every frame inside its band, with free ends.
//! It is straight wherever the bands leave room and bends only where it
//! touches a band's edge; the same path minimises the total variation
//! `Σ|u(f+1) − u(f)|` and `Σ(u(f+1) − u(f))²` (every convex function of the
//! frame-to-frame change), so it is "the smoothest path" in each of those
//! senses at once. Where the bands of the whole shot share a level, the
//! string is that flat level: the value of `hint` clamped into it.
//!
//! The method: flat from the first frame while the bands overlap, then a
//! funnel (visibility cone) walk from bend to bend, then flat to the last
//! frame (the free end mirrors the free start). `O(n²)` in the worst case,
//! `O(n)` for bands that rarely bend it.

/// Where a flat start has to end: the last frame of the flat run and its
/// level. `None`: one level fits every frame.
fn flat_start(lo: &[f64], hi: &[f64]) -> Option<(usize, f64)> {
    let (mut max_lo, mut i_max_lo) = (lo[0], 0);
    let (mut min_hi, mut i_min_hi) = (hi[0], 0);
    for j in 1..lo.len() {
        if lo[j] > min_hi {
            return Some((i_min_hi, min_hi));
        }
        if hi[j] < max_lo {
            return Some((i_max_lo, max_lo));
        }
        if lo[j] >= max_lo {
            (max_lo, i_max_lo) = (lo[j], j);
        }
        if hi[j] <= min_hi {
            (min_hi, i_min_hi) = (hi[j], j);
        }
    }
    None
}

/// The shortest path from `(a, ya)` to `(b, yb)` through the bands between,
/// written into `out[a..=b]`.
fn funnel(lo: &[f64], hi: &[f64], (a, ya): (usize, f64), (b, yb): (usize, f64), out: &mut [f64]) {
    let line = |out: &mut [f64], (i, yi): (usize, f64), (j, yj): (usize, f64)| {
        for (k, v) in out.iter_mut().enumerate().take(j + 1).skip(i) {
            *v = yi + (yj - yi) * (k - i) as f64 / (j - i).max(1) as f64;
        }
    };
    let (mut cur, mut ycur) = (a, ya);
    out[a] = ya;
    while cur < b {
        let (mut s_max, mut i_max) = (f64::INFINITY, cur);
        let (mut s_min, mut i_min) = (f64::NEG_INFINITY, cur);
        let mut bend = None;
        for j in cur + 1..=b {
            let (l, h) = if j == b { (yb, yb) } else { (lo[j], hi[j]) };
            let dx = (j - cur) as f64;
            let (sh, sl) = ((h - ycur) / dx, (l - ycur) / dx);
            if sh < s_min {
                // Gate j is below the cone: the string bends over the band
                // edge that set the cone's floor.
                bend = Some((i_min, lo[i_min]));
                break;
            }
            if sl > s_max {
                bend = Some((i_max, hi[i_max]));
                break;
            }
            if sh <= s_max {
                (s_max, i_max) = (sh, j);
            }
            if sl >= s_min {
                (s_min, i_min) = (sl, j);
            }
        }
        let next = bend.unwrap_or((b, yb));
        line(out, (cur, ycur), next);
        (cur, ycur) = next;
    }
}

/// The taut string through the bands `[lo[i], hi[i]]` (each `lo <= hi`),
/// free at both ends; `hint` chooses the level when one level fits all.
pub fn taut_string(lo: &[f64], hi: &[f64], hint: f64) -> Vec<f64> {
    let n = lo.len();
    assert_eq!(n, hi.len(), "one band per frame");
    if n == 0 {
        return vec![];
    }
    let Some((a, ya)) = flat_start(lo, hi) else {
        let level_lo = lo.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let level_hi = hi.iter().copied().fold(f64::INFINITY, f64::min);
        return vec![hint.clamp(level_lo, level_hi); n];
    };
    let rev = |v: &[f64]| v.iter().rev().copied().collect::<Vec<f64>>();
    let (rb, yb) = flat_start(&rev(lo), &rev(hi)).expect("bands that do not share a level do not share one backwards");
    let b = n - 1 - rb;
    let mut out = vec![0.0; n];
    out[..=a].fill(ya);
    out[b..].fill(yb);
    if a < b {
        funnel(lo, hi, (a, ya), (b, yb), &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_level_fits_all_and_the_hint_chooses_it() {
        let (lo, hi) = (vec![0.0, 0.2, 0.1], vec![1.0, 0.8, 0.9]);
        assert_eq!(taut_string(&lo, &hi, 0.5), vec![0.5; 3]);
        assert_eq!(taut_string(&lo, &hi, 5.0), vec![0.8; 3]);
    }

    #[test]
    fn the_string_bends_over_a_raised_band_by_hand() {
        // Bands [0,1], [0,1], [5,6], [0,1], [0,1]: flat at 1, up to 5 at
        // frame 2 (the raised band's floor), down to 1, flat.
        let lo = [0.0, 0.0, 5.0, 0.0, 0.0];
        let hi = [1.0, 1.0, 6.0, 1.0, 1.0];
        assert_eq!(taut_string(&lo, &hi, 0.0), vec![1.0, 1.0, 5.0, 1.0, 1.0]);
    }

    #[test]
    fn a_ramp_is_straight_between_its_bends() {
        // The band rises from [0, 0.1] to [1, 1.1] over frames 2..6 and is
        // wide elsewhere: the string is flat at 0.1 until frame 2, straight
        // to (6, 1), flat after.
        let lo = [-5.0, -5.0, 0.0, -5.0, -5.0, -5.0, 1.0, -5.0, -5.0];
        let hi = [5.0, 5.0, 0.1, 5.0, 5.0, 5.0, 1.1, 5.0, 5.0];
        let u = taut_string(&lo, &hi, 0.0);
        let want = [0.1, 0.1, 0.1, 0.325, 0.55, 0.775, 1.0, 1.0, 1.0];
        for (a, b) in u.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{u:?}");
        }
    }

    #[test]
    fn the_string_stays_in_random_bands_and_is_never_longer_than_clamping() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let n = rng.random_range(1..40);
            let centre: Vec<f64> = (0..n).map(|i| (i as f64 * 0.3).sin() + rng.random_range(-0.5..0.5)).collect();
            let lo: Vec<f64> = centre.iter().map(|c| c - rng.random_range(0.0..0.6)).collect();
            let hi: Vec<f64> = centre.iter().map(|c| c + rng.random_range(0.0..0.6)).collect();
            let u = taut_string(&lo, &hi, 0.0);
            for i in 0..n {
                assert!(u[i] >= lo[i] - 1e-12 && u[i] <= hi[i] + 1e-12, "frame {i}: {} not in [{}, {}]", u[i], lo[i], hi[i]);
            }
            let variation = |v: &[f64]| v.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>();
            let clamped: Vec<f64> = (0..n).map(|i| 0.0f64.clamp(lo[i], hi[i])).collect();
            assert!(variation(&u) <= variation(&clamped) + 1e-9);
            assert!(variation(&u) <= variation(&centre) + 1e-9);
        }
    }
}
