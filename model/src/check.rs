//! One range check for every configuration section: a key, its value and
//! its closed range, and the same sentence when it is outside
//! ("must be in [lo, hi] (got v)"), and one error type for a refused key.
//! The sections' `validate` functions list their keys and call this, so a
//! new key cannot be checked differently by mistake.

use std::fmt;

/// A refused key and why: what every configuration section's `validate`
/// returns (the model's parameters, the controller's, the cycle's, the
/// supervisor's, the battery's, the profiles', the emulator's, the
/// real-time settings, commissioning's limits, the daemon's file). The key
/// is as the file writes it; [`KeyError::within`] puts the section before
/// it, so an error reaches the user naming the whole path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyError {
    /// The key, as a TOML file writes it (`max_forward_m_s`, or with its
    /// section: `shaping.max_forward_m_s`).
    pub key: String,
    /// Why it was refused, with the value.
    pub reason: String,
}

impl KeyError {
    /// `key` refused for `reason`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> KeyError {
        KeyError { key: key.into(), reason: reason.into() }
    }

    /// The same error with `section` before its key (`shaping` and
    /// `max_forward_m_s` give `shaping.max_forward_m_s`).
    pub fn within(self, section: &str) -> KeyError {
        let key = if self.key.is_empty() { section.to_string() } else { format!("{section}.{}", self.key) };
        KeyError { key, ..self }
    }
}

impl fmt::Display for KeyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}`: {}", self.key, self.reason)
    }
}

impl std::error::Error for KeyError {}

/// A key's accepted values: `[lo, hi]`, or `(lo, hi]` for a quantity that
/// must be positive, with the unit the sentence names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    /// The lower end.
    pub lo: f64,
    /// Whether `lo` itself is refused.
    pub lo_open: bool,
    /// The upper end (accepted).
    pub hi: f64,
    /// The unit after the interval in the sentence (`ms`, `rad/s`), or empty.
    pub unit: &'static str,
}

impl Interval {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Interval {
        Interval { lo, lo_open: false, hi, unit: "" }
    }

    /// `(lo, hi]`.
    pub const fn above(lo: f64, hi: f64) -> Interval {
        Interval { lo, lo_open: true, hi, unit: "" }
    }

    /// The same, its sentence naming `unit`.
    pub const fn unit(self, unit: &'static str) -> Interval {
        Interval { unit, ..self }
    }

    /// Whether `v` is finite and inside.
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && (if self.lo_open { v > self.lo } else { v >= self.lo }) && v <= self.hi
    }

    /// `key` with value `v`: Ok inside, else the key and the one sentence
    /// ("must be in (0, 1000] rad/s (got 1200)").
    pub fn check(&self, key: &str, v: f64) -> Result<(), KeyError> {
        if self.contains(v) {
            return Ok(());
        }
        let open = if self.lo_open { '(' } else { '[' };
        let unit = if self.unit.is_empty() { String::new() } else { format!(" {}", self.unit) };
        Err(KeyError::new(key, format!("must be in {open}{}, {}]{unit} (got {v})", self.lo, self.hi)))
    }
}

/// `v` finite and within `[lo, hi]`, or the key and why.
pub fn in_range(key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), KeyError> {
    Interval::closed(lo, hi).check(key, v)
}

/// Every `(key, value, lo, hi)` in order; the first outside its range.
pub fn all_in_range(checks: &[(&'static str, f64, f64, f64)]) -> Result<(), KeyError> {
    checks.iter().try_for_each(|&(k, v, lo, hi)| in_range(k, v, lo, hi))
}

/// Every `(key, value, interval)` in order; the first outside its own.
pub fn all_within(checks: &[(&'static str, f64, Interval)]) -> Result<(), KeyError> {
    checks.iter().try_for_each(|&(k, v, i)| i.check(k, v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_the_key_and_the_range() {
        assert_eq!(in_range("x_m", 2.0, 0.0, 1.0), Err(KeyError::new("x_m", "must be in [0, 1] (got 2)")));
        assert_eq!(in_range("x_m", f64::NAN, 0.0, 1.0).unwrap_err().reason, "must be in [0, 1] (got NaN)");
        assert_eq!(in_range("x_m", 1.0, 0.0, 1.0), Ok(()));
        assert_eq!(all_in_range(&[("a", 0.5, 0.0, 1.0), ("b", -1.0, 0.0, 1.0), ("c", 9.0, 0.0, 1.0)]).unwrap_err().key, "b");
        let e = in_range("max_forward_m_s", 9.0, 0.0, 3.0).unwrap_err().within("shaping").within("profile[1]");
        assert_eq!(e.to_string(), "`profile[1].shaping.max_forward_m_s`: must be in [0, 3] (got 9)");
        let i = Interval::above(0.0, 1000.0).unit("rad/s");
        assert_eq!(i.check("b", 0.0).unwrap_err().reason, "must be in (0, 1000] rad/s (got 0)");
        assert!(i.check("b", 1000.0).is_ok() && i.check("b", 1e-9).is_ok() && i.check("b", f64::INFINITY).is_err());
        let e = all_within(&[("a", 1.0, Interval::closed(1.0, 2.0)), ("b", 0.0, Interval::above(0.0, 1.0)), ("c", 9.0, i)]);
        assert_eq!(e.unwrap_err().key, "b", "the first outside its own interval");
    }
}
