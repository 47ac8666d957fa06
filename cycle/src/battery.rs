//! The battery monitor: a pure step from the drive boards' measured bridge
//! voltages (`DriveSupplyR/L`) to what the cycle needs — each wheel's
//! saturation limit, the battery's level against the configured thresholds,
//! and the speed fraction that derates the shaped speeds.
//!
//! - **Saturation** is against each drive's own measured voltage (what its
//!   bridge can apply), not a constant: with a sagging or half-empty battery
//!   the controller knows where its command clips. While no DriveSupply is
//!   fresh, it is the configured nominal (`[params] battery_v`), and the
//!   level is `Unknown`.
//! - **The level** follows the lower drive's voltage through a first-order
//!   filter (`filter_s`), so a moment's sag under a kerb's load does not
//!   stop the chair; it falls at once when the filtered voltage crosses a
//!   threshold and rises only `hysteresis_v` above it.
//! - **Derating** scales the shaped speeds from 1 at `derate_below_v` down
//!   to `derate_min_fraction` at `stop_below_v`, linearly in the filtered
//!   voltage. While the chair moves the fraction only falls: the load's sag
//!   recovering as the chair slows must not speed it up again (a slow
//!   oscillation); at standstill it follows the voltage back up.
//! - **Critical** (below `stop_below_v`) asks the supervisor for a
//!   controlled stop, latched as the `BatteryLow` fault until the level is
//!   back above the threshold plus the hysteresis.
//!
//! No clock and no I/O: `step` is handed the age of each drive's newest
//! frame and the period.

use epw_model::check::KeyError;

use can_proto::BatteryLevel;
use serde::{Deserialize, Serialize};

/// The thresholds, declared once with their validation. The defaults suit
/// Table 1's 24 V chair (the emulator's battery: 24.0 V full, 21.6 V empty
/// at rest).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BatteryConfig {
    /// A DriveSupply older than this is not believed, ms (then the
    /// saturation is the nominal `[params] battery_v` and the level
    /// `Unknown`).
    pub timeout_ms: f64,
    /// The level's filter time constant, s.
    pub filter_s: f64,
    /// Below this the speeds are derated, V.
    pub derate_below_v: f64,
    /// The speed fraction left at `stop_below_v`.
    pub derate_min_fraction: f64,
    /// Below this a warning (level `Low`), V.
    pub warn_below_v: f64,
    /// Below this a controlled stop, latched until above it again plus
    /// `hysteresis_v` (level `Critical`), V.
    pub stop_below_v: f64,
    /// How far above a threshold the level must rise to leave it, V.
    pub hysteresis_v: f64,
}

impl Default for BatteryConfig {
    fn default() -> Self {
        BatteryConfig {
            timeout_ms: 100.0,
            filter_s: 2.0,
            derate_below_v: 22.8,
            derate_min_fraction: 0.4,
            warn_below_v: 22.2,
            stop_below_v: 21.7,
            hysteresis_v: 0.3,
        }
    }
}

impl BatteryConfig {
    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_in_range(&[
            ("timeout_ms", self.timeout_ms, 10.0, 10_000.0),
            ("filter_s", self.filter_s, 0.0, 600.0),
            ("derate_below_v", self.derate_below_v, 1.0, 1000.0),
            ("derate_min_fraction", self.derate_min_fraction, 0.05, 1.0),
            ("warn_below_v", self.warn_below_v, 1.0, 1000.0),
            ("stop_below_v", self.stop_below_v, 1.0, 1000.0),
            ("hysteresis_v", self.hysteresis_v, 0.0, 10.0),
        ])?;
        if !(self.stop_below_v < self.warn_below_v && self.warn_below_v <= self.derate_below_v) {
            return Err(KeyError::new(
                "stop_below_v",
                format!(
                    "the thresholds must rise: stop_below_v < warn_below_v <= derate_below_v (got {} < {} <= {})",
                    self.stop_below_v, self.warn_below_v, self.derate_below_v
                ),
            ));
        }
        Ok(())
    }
}

/// What the monitor says this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryStatus {
    /// Each wheel's saturation limit `[R, L]`, V.
    pub limit_v: [f64; 2],
    /// The level.
    pub level: BatteryLevel,
    /// The filtered voltage the level is judged on, V (NaN while unknown).
    pub filtered_v: f64,
    /// The lower drive's voltage now, V (NaN while unknown).
    pub measured_v: f64,
    /// The fraction of the profile's speeds allowed.
    pub speed_fraction: f64,
}

/// The monitor's state.
#[derive(Debug, Clone, Copy)]
pub struct BatteryMonitor {
    cfg: BatteryConfig,
    nominal_v: f64,
    filtered_v: Option<f64>,
    level: BatteryLevel,
    speed_fraction: f64,
}

impl BatteryMonitor {
    /// A monitor with no measurement yet, saturating at `nominal_v`.
    pub fn new(cfg: BatteryConfig, nominal_v: f64) -> BatteryMonitor {
        BatteryMonitor { cfg, nominal_v, filtered_v: None, level: BatteryLevel::Unknown, speed_fraction: 1.0 }
    }

    /// The configuration.
    pub fn config(&self) -> &BatteryConfig {
        &self.cfg
    }

    /// Replaces the thresholds and the nominal (at standstill); the
    /// filtered voltage is kept.
    pub fn set_config(&mut self, cfg: BatteryConfig, nominal_v: f64) {
        self.cfg = cfg;
        self.nominal_v = nominal_v;
    }

    /// The derate fraction at the filtered voltage `v`.
    fn fraction_at(&self, v: f64) -> f64 {
        let c = &self.cfg;
        if v >= c.derate_below_v {
            1.0
        } else if v <= c.stop_below_v {
            c.derate_min_fraction
        } else {
            let s = (v - c.stop_below_v) / (c.derate_below_v - c.stop_below_v);
            c.derate_min_fraction + (1.0 - c.derate_min_fraction) * s
        }
    }

    /// The level at the filtered voltage `v`, leaving the present one only
    /// past the hysteresis upwards.
    fn level_at(&self, v: f64) -> BatteryLevel {
        use BatteryLevel as B;
        let c = &self.cfg;
        let raw = |v: f64| {
            if v < c.stop_below_v {
                B::Critical
            } else if v < c.warn_below_v {
                B::Low
            } else if v < c.derate_below_v {
                B::Derated
            } else {
                B::Normal
            }
        };
        let now = raw(v);
        let rank = |l: B| match l {
            B::Unknown | B::Normal => 0,
            B::Derated => 1,
            B::Low => 2,
            B::Critical => 3,
        };
        if self.level == B::Unknown || rank(now) >= rank(self.level) {
            now
        } else {
            // Rising: only as far as the voltage less the hysteresis says.
            let up = raw(v - c.hysteresis_v);
            if rank(up) < rank(self.level) { up } else { self.level }
        }
    }

    /// One cycle: each drive's newest measured voltage with its age in s
    /// (`None`: never heard), whether the chair is at rest, the period.
    pub fn step(&mut self, supply: [Option<(f64, f64)>; 2], at_rest: bool, dt_s: f64) -> BatteryStatus {
        let timeout_s = self.cfg.timeout_ms * 1e-3;
        let fresh = supply.map(|s| s.and_then(|(v, age)| (v.is_finite() && v >= 0.0 && age <= timeout_s).then_some(v)));
        let limit_v = [fresh[0].unwrap_or(self.nominal_v), fresh[1].unwrap_or(self.nominal_v)];
        let lower = match fresh {
            [Some(a), Some(b)] => Some(a.min(b)),
            [Some(a), None] | [None, Some(a)] => Some(a),
            [None, None] => None,
        };
        let Some(v) = lower else {
            self.filtered_v = None;
            self.level = BatteryLevel::Unknown;
            self.speed_fraction = 1.0;
            return BatteryStatus { limit_v, level: self.level, filtered_v: f64::NAN, measured_v: f64::NAN, speed_fraction: 1.0 };
        };
        let f = match self.filtered_v {
            None => v,
            Some(f) if self.cfg.filter_s > 0.0 && dt_s.is_finite() && dt_s > 0.0 => f + (dt_s / self.cfg.filter_s).min(1.0) * (v - f),
            Some(_) => v,
        };
        self.filtered_v = Some(f);
        self.level = self.level_at(f);
        let target = self.fraction_at(f);
        self.speed_fraction = if at_rest { target } else { target.min(self.speed_fraction) };
        BatteryStatus { limit_v, level: self.level, filtered_v: f, measured_v: v, speed_fraction: self.speed_fraction }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn run(m: &mut BatteryMonitor, v: f64, seconds: f64, at_rest: bool) -> BatteryStatus {
        let mut s = m.step([Some((v, 0.0)); 2], at_rest, DT);
        for _ in 1..(seconds / DT) as usize {
            s = m.step([Some((v, 0.0)); 2], at_rest, DT);
        }
        s
    }

    #[test]
    fn unknown_until_heard_saturating_at_the_nominal() {
        let mut m = BatteryMonitor::new(BatteryConfig::default(), 24.0);
        let s = m.step([None, None], true, DT);
        assert_eq!((s.level, s.limit_v, s.speed_fraction), (BatteryLevel::Unknown, [24.0, 24.0], 1.0));
        // One drive heard: its own limit, the other's nominal.
        let s = m.step([Some((23.1, 0.0)), None], true, DT);
        assert_eq!((s.level, s.limit_v), (BatteryLevel::Normal, [23.1, 24.0]));
        // Stale or nonsense: not believed.
        let s = m.step([Some((23.1, 0.2)), Some((f64::NAN, 0.0))], true, DT);
        assert_eq!((s.level, s.limit_v), (BatteryLevel::Unknown, [24.0, 24.0]));
    }

    #[test]
    fn levels_fall_through_the_thresholds_and_rise_past_the_hysteresis() {
        let mut m = BatteryMonitor::new(BatteryConfig::default(), 24.0);
        assert_eq!(run(&mut m, 23.5, 1.0, true).level, BatteryLevel::Normal);
        // The filter: a 1 s dip to 21 V under load does not reach Critical.
        let s = run(&mut m, 21.0, 1.0, false);
        assert!(s.filtered_v > 21.7, "{s:?}");
        assert_ne!(s.level, BatteryLevel::Critical);
        let s = run(&mut m, 21.0, 10.0, false);
        assert_eq!(s.level, BatteryLevel::Critical);
        assert!((s.speed_fraction - 0.4).abs() < 1e-12);
        // Back to 21.9 V: above the threshold but within the hysteresis.
        assert_eq!(run(&mut m, 21.9, 20.0, true).level, BatteryLevel::Critical);
        assert_eq!(run(&mut m, 22.05, 20.0, true).level, BatteryLevel::Low);
        assert_eq!(run(&mut m, 23.2, 30.0, true).level, BatteryLevel::Normal);
    }

    #[test]
    fn the_derate_only_falls_while_moving() {
        let mut m = BatteryMonitor::new(BatteryConfig { filter_s: 0.0, ..BatteryConfig::default() }, 24.0);
        let s = run(&mut m, 22.25, 0.1, false);
        let want = 0.4 + 0.6 * (22.25 - 21.7) / (22.8 - 21.7);
        assert!((s.speed_fraction - want).abs() < 1e-9, "{s:?}");
        // The sag recovers as the chair slows: the fraction stays.
        assert!((run(&mut m, 22.6, 1.0, false).speed_fraction - want).abs() < 1e-9);
        // At rest it follows the voltage back.
        assert_eq!(run(&mut m, 23.0, 0.1, true).speed_fraction, 1.0);
    }

    #[test]
    fn the_thresholds_must_rise() {
        assert!(BatteryConfig::default().validate().is_ok());
        let c = BatteryConfig { warn_below_v: 21.0, ..BatteryConfig::default() };
        assert_eq!(c.validate().unwrap_err().key, "stop_below_v");
        let c = BatteryConfig { filter_s: f64::NAN, ..BatteryConfig::default() };
        assert_eq!(c.validate().unwrap_err().key, "filter_s");
    }
}
