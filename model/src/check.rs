//! One range check for every configuration section: a key, its value and
//! its closed range, and the same sentence when it is outside
//! ("must be in [lo, hi] (got v)"). The sections' `validate` functions
//! (supervisor, battery, emulator, commissioning limits) list their keys
//! and call this, so a new key cannot be checked differently by mistake.

/// A refused key and why: what every `validate` returns.
pub type KeyError = (&'static str, String);

/// `v` finite and within `[lo, hi]`, or the key and why.
pub fn in_range(key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), KeyError> {
    if v.is_finite() && v >= lo && v <= hi { Ok(()) } else { Err((key, format!("must be in [{lo}, {hi}] (got {v})"))) }
}

/// Every `(key, value, lo, hi)` in order; the first outside its range.
pub fn all_in_range(checks: &[(&'static str, f64, f64, f64)]) -> Result<(), KeyError> {
    checks.iter().try_for_each(|&(k, v, lo, hi)| in_range(k, v, lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_the_key_and_the_range() {
        assert_eq!(in_range("x_m", 2.0, 0.0, 1.0), Err(("x_m", "must be in [0, 1] (got 2)".to_string())));
        assert_eq!(in_range("x_m", f64::NAN, 0.0, 1.0).unwrap_err().1, "must be in [0, 1] (got NaN)");
        assert_eq!(in_range("x_m", 1.0, 0.0, 1.0), Ok(()));
        assert_eq!(all_in_range(&[("a", 0.5, 0.0, 1.0), ("b", -1.0, 0.0, 1.0), ("c", 9.0, 0.0, 1.0)]).unwrap_err().0, "b");
    }
}
