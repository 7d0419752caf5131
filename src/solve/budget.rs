//! Parallax budgets as the user gives them, and in metres on screen.
//!
//! `--positive-budget` and `--negative-budget` take one of: metres on the
//! target screen (`0.065`), a per cent of the screen width (`1%`), or
//! pixels at the render width (`20px`). Every budget the solve uses is in
//! metres on screen (docs/CONTRACT.md §Math: parallax is metres on screen),
//! so a spec is resolved per frame against that frame's screen width.

use std::str::FromStr;

/// A budget as given on the command line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BudgetSpec {
    /// Metres on screen.
    Metres(f64),
    /// Per cent of the screen width.
    Percent(f64),
    /// Pixels at the render width.
    Pixels(f64),
}

/// A budget that cannot be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BudgetError {
    #[error("'{0}' is not a budget: give metres on screen (0.065), a per cent of the screen width (1%) or pixels at the render width (20px)")]
    Unreadable(String),
    #[error("'{0}': a budget must be a finite number > 0")]
    NotPositive(String),
}

impl FromStr for BudgetSpec {
    type Err = BudgetError;

    fn from_str(s: &str) -> Result<BudgetSpec, BudgetError> {
        let text = s.trim();
        let (number, make): (&str, fn(f64) -> BudgetSpec) = if let Some(n) = text.strip_suffix('%') {
            (n, BudgetSpec::Percent)
        } else if let Some(n) = text.strip_suffix("px") {
            (n, BudgetSpec::Pixels)
        } else {
            (text.strip_suffix('m').unwrap_or(text), BudgetSpec::Metres)
        };
        let v: f64 = number.trim().parse().map_err(|_| BudgetError::Unreadable(s.into()))?;
        if !(v.is_finite() && v > 0.0) {
            return Err(BudgetError::NotPositive(s.into()));
        }
        Ok(make(v))
    }
}

impl BudgetSpec {
    /// The budget in metres on a screen `screen_width` metres wide rendered
    /// `render_width` pixels wide.
    pub fn metres(&self, screen_width: f64, render_width: u32) -> f64 {
        match *self {
            BudgetSpec::Metres(m) => m,
            BudgetSpec::Percent(p) => p / 100.0 * screen_width,
            BudgetSpec::Pixels(px) => px / render_width as f64 * screen_width,
        }
    }

    /// As the user would write it (recorded in the layer).
    pub fn text(&self) -> String {
        match *self {
            BudgetSpec::Metres(m) => format!("{m}"),
            BudgetSpec::Percent(p) => format!("{p}%"),
            BudgetSpec::Pixels(px) => format!("{px}px"),
        }
    }
}

/// The default negative budget when `stereo:maxNegativeParallax` is not
/// authored: this fraction of the screen width (the 2 %).
pub const DEFAULT_NEGATIVE_FRACTION: f64 = 0.02;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_units_resolve_to_metres_by_hand() {
        // A 10 m screen rendered 2000 px wide: 1 % is 0.1 m, 20 px is 0.1 m.
        assert_eq!("0.065".parse::<BudgetSpec>().unwrap().metres(10.0, 2000), 0.065);
        assert_eq!("0.065m".parse::<BudgetSpec>().unwrap(), BudgetSpec::Metres(0.065));
        assert!(("1%".parse::<BudgetSpec>().unwrap().metres(10.0, 2000) - 0.1).abs() < 1e-15);
        assert!(("20px".parse::<BudgetSpec>().unwrap().metres(10.0, 2000) - 0.1).abs() < 1e-15);
        assert_eq!(" 2.5 % ".parse::<BudgetSpec>().unwrap(), BudgetSpec::Percent(2.5));
    }

    #[test]
    fn bad_budgets_are_typed_errors() {
        assert_eq!("abc".parse::<BudgetSpec>(), Err(BudgetError::Unreadable("abc".into())));
        assert_eq!("-1%".parse::<BudgetSpec>(), Err(BudgetError::NotPositive("-1%".into())));
        assert_eq!("0px".parse::<BudgetSpec>(), Err(BudgetError::NotPositive("0px".into())));
        assert_eq!("infpx".parse::<BudgetSpec>(), Err(BudgetError::NotPositive("infpx".into())));
    }
}
