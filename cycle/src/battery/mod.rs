//! The battery monitor: a pure step from the drive boards' measured bridge
//! voltages (`DriveSupplyR/L`) and the load the bridges draw to what the
//! cycle needs: each wheel's saturation limit, the battery's level against
//! the configured thresholds, and the speed fraction that derates the
//! shaped speeds.
//!
//! - **Battery state, not battery voltage** ([`rls`]): the open-circuit
//!   voltage and the internal resistance are fitted online from the
//!   measured supply and the battery current (`Σ u·i / v`, the bridges'
//!   power at the terminal). The level is judged on the open circuit, which
//!   the charge sets, not on the loaded voltage, which a climb sags by volts.
//! - **Saturation** is at the supply predicted for this cycle's current
//!   (`v_oc − r·i`), never above the drive's own measured voltage (which is
//!   up to 10 ms old: under a rising current it is above the truth). While
//!   no DriveSupply is fresh, it is the configured nominal
//!   (`[params] battery_v`), and the level is `Unknown`.
//! - **The level** follows the open circuit through a first-order filter
//!   (`filter_s`); it falls at once when the filtered voltage crosses a
//!   threshold and rises only `hysteresis_v` above it.
//! - **Derating** scales the shaped speeds from 1 at `derate_below_v` down
//!   to `derate_min_fraction` at `limp_below_v`, linearly in the filtered
//!   voltage; below `limp_below_v` the chair crawls at `limp_fraction`
//!   (level `Limp`, a warning) so that its user gets home or off the road.
//!   While the chair moves the fraction only falls (a slow oscillation
//!   otherwise); at standstill it follows the voltage back up.
//! - **Critical** (below `stop_below_v`, a few per cent of charge: where the
//!   cells' voltage collapses and the battery's own protection may cut the
//!   supply at any moment, mid-manoeuvre) asks the supervisor for a
//!   controlled stop, latched as the `BatteryLow` fault until the level is
//!   back above the threshold plus the hysteresis.
//!
//! No clock and no I/O: `step` is handed the age of each drive's newest
//! frame and the period.

pub mod rls;

use epw_model::check::KeyError;

use can_proto::BatteryLevel;
use rls::BatteryFit;
use serde::{Deserialize, Serialize};

/// The thresholds, declared once with their validation. The defaults suit
/// Table 1's 24 V chair (the emulator's battery: open circuit 24.0 V full,
/// 21.6 V empty, linear in the charge): on the open circuit, 22.8 V is half
/// charge, 22.2 V a quarter, 21.84 V a tenth, 21.7 V 4 %.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BatteryConfig {
    /// A DriveSupply older than this is not believed, ms (then the
    /// saturation is the nominal `[params] battery_v` and the level
    /// `Unknown`).
    pub timeout_ms: f64,
    /// The level's filter time constant, s.
    pub filter_s: f64,
    /// Below this (open circuit) the speeds are derated, V.
    pub derate_below_v: f64,
    /// The speed fraction left at `limp_below_v`.
    pub derate_min_fraction: f64,
    /// Below this a warning (level `Low`), V.
    pub warn_below_v: f64,
    /// Below this the chair crawls at `limp_fraction` (level `Limp`), V.
    pub limp_below_v: f64,
    /// The speed fraction of the limp home.
    pub limp_fraction: f64,
    /// Below this a controlled stop, latched until above it again plus
    /// `hysteresis_v` (level `Critical`), V.
    pub stop_below_v: f64,
    /// How far above a threshold the level must rise to leave it, V.
    pub hysteresis_v: f64,
    /// How fast the open circuit may drift (the fit's forgetting: a random
    /// walk), V/√s.
    pub ocv_drift_v_per_sqrt_s: f64,
    /// How fast the internal resistance may drift, Ω/√s.
    pub resistance_drift_ohm_per_sqrt_s: f64,
}

impl Default for BatteryConfig {
    fn default() -> Self {
        BatteryConfig {
            timeout_ms: 100.0,
            filter_s: 2.0,
            derate_below_v: 22.8,
            derate_min_fraction: 0.4,
            warn_below_v: 22.2,
            limp_below_v: 21.84,
            limp_fraction: 0.25,
            stop_below_v: 21.7,
            hysteresis_v: 0.3,
            ocv_drift_v_per_sqrt_s: 0.01,
            resistance_drift_ohm_per_sqrt_s: 1.5e-4,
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
            ("limp_below_v", self.limp_below_v, 1.0, 1000.0),
            ("limp_fraction", self.limp_fraction, 0.05, 1.0),
            ("stop_below_v", self.stop_below_v, 1.0, 1000.0),
            ("hysteresis_v", self.hysteresis_v, 0.0, 10.0),
            ("ocv_drift_v_per_sqrt_s", self.ocv_drift_v_per_sqrt_s, 1e-6, 1.0),
            ("resistance_drift_ohm_per_sqrt_s", self.resistance_drift_ohm_per_sqrt_s, 1e-8, 0.1),
        ])?;
        if !(self.stop_below_v < self.limp_below_v && self.limp_below_v <= self.warn_below_v && self.warn_below_v <= self.derate_below_v) {
            return Err(KeyError::new(
                "stop_below_v",
                format!(
                    "the thresholds must rise: stop_below_v < limp_below_v <= warn_below_v <= derate_below_v (got {} < {} <= {} <= {})",
                    self.stop_below_v, self.limp_below_v, self.warn_below_v, self.derate_below_v
                ),
            ));
        }
        if self.limp_fraction > self.derate_min_fraction {
            return Err(KeyError::new(
                "limp_fraction",
                format!(
                    "the limp home must not be faster than the derating's end: limp_fraction <= derate_min_fraction (got {} > {})",
                    self.limp_fraction, self.derate_min_fraction
                ),
            ));
        }
        Ok(())
    }
}

/// The open circuit's standard deviation below which the level is judged
/// on it, V.
pub const CREDIBLE_SIGMA_V: f64 = 0.1;

/// What the bridges draw this cycle: the voltage each was last commanded
/// and each armature's measured current; and, where the cycle knows them,
/// each armature's resistance and back-EMF, for the current it would draw
/// at the limit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BatteryLoad {
    /// The last command `[R, L]`, V (0 while the bridges are off).
    pub voltage_v: [f64; 2],
    /// The measured armature currents `[R, L]`, A.
    pub current_a: [f64; 2],
    /// Each armature's resistance, Ω (0: not known, no model).
    pub armature_ohm: [f64; 2],
    /// Each armature's back-EMF `k ω`, V.
    pub back_emf_v: [f64; 2],
}

/// A wheel whose last command was within this fraction of its limit may
/// be at the limit this cycle: its current is predicted from the armature
/// equation, not from the measurement.
pub const NEAR_LIMIT: f64 = 0.85;

impl BatteryLoad {
    /// The battery current at the terminal voltage `v`: the bridges' power
    /// over it, A (0 while they regenerate or for nonsense).
    pub fn battery_current_a(&self, v: f64) -> f64 {
        let p = self.voltage_v[0] * self.current_a[0] + self.voltage_v[1] * self.current_a[1];
        if p.is_finite() && v > 1.0 { (p / v).max(0.0) } else { 0.0 }
    }

    /// The terminal voltage this cycle if each wheel near its limit
    /// (`NEAR_LIMIT` of `limit_v`) is commanded at it: such a wheel draws
    /// `(v − s·e)/r` from the battery at the terminal voltage `v` (the
    /// armature's `La/Ra` is 0.8 ms: its current settles within the cycle,
    /// while the measured one is up to a feedback period old and lags a
    /// climb's rising current by amperes), the others what they were
    /// measured to draw at `measured_v`. Solved for `v = ocv − r_batt·I(v)`;
    /// never above the open circuit. None where no wheel is near its limit
    /// or the armatures are not known.
    pub fn supply_at_limit_v(&self, ocv_v: f64, r_batt_ohm: f64, limit_v: [f64; 2], measured_v: f64) -> Option<f64> {
        let (mut others_a, mut g, mut e, mut near) = (0.0, 0.0, 0.0, false);
        for w in 0..2 {
            let (u, r) = (self.voltage_v[w], self.armature_ohm[w]);
            if r > 0.0 && u.abs() >= NEAR_LIMIT * limit_v[w] && u != 0.0 {
                near = true;
                g += 1.0 / r;
                e += u.signum() * self.back_emf_v[w] / r;
            } else if measured_v > 1.0 {
                // The larger of what it was measured and what its command
                // draws at the armature's steady state.
                let model = if r > 0.0 { u * (u - self.back_emf_v[w]) / r } else { f64::NEG_INFINITY };
                others_a += (u * self.current_a[w]).max(model) / measured_v;
            }
        }
        let v = (ocv_v - r_batt_ohm * others_a + r_batt_ohm * e) / (1.0 + r_batt_ohm * g);
        (near && v.is_finite()).then(|| v.clamp(0.0, ocv_v.max(0.0)))
    }
}

/// What [`clamp_to_supply`] keeps below the supply it predicts: a fixed
/// `SUPPLY_MARGIN_V` and `SAG_UNCERTAINTY` of the predicted sag. The fits
/// are a cycle behind and, on a start under load, not yet learnt (the
/// envelope sweep's largest excess with neither, 75 mV, came in the first
/// 0.2 s after the brakes opened on a slope); an armature fit a few percent
/// off predicts the current a few percent off, and the sag with it (with
/// the fixed margin alone, up to 0.2 V beyond the true supply on a 0.28 Ω
/// battery sagging 5.5 V, the observer's command jumping between cycles;
/// with 5 % of the sag, still 52 mV on a motor 13 % above its configured
/// `k`, which the fit learns only slowly beyond its 5 % prior: 10 %).
/// On Table 1's stiff battery both are nothing; at 0.3 Ω and 20 A, 0.75 V.
pub const SUPPLY_MARGIN_V: f64 = 0.15;
/// The share of the predicted sag held back (see [`SUPPLY_MARGIN_V`]).
pub const SAG_UNCERTAINTY: f64 = 0.1;

/// This cycle's command held within the supply it will meet: each wheel
/// draws `u (u − e)/(r v)` from a battery at the terminal voltage `v`
/// (its armature's current settles within the cycle: `La/Ra` is 0.8 ms),
/// the battery gives `v = v_oc − r_batt · I`, and a wheel whose command is
/// beyond that `v` is held at it (and then draws `(v − s e)/r`). Solved
/// exactly for those wheels (at most two rounds: a wheel held lowers `v`
/// for the other). Returns the commands and the supply they are held to
/// (below the predicted by [`SUPPLY_MARGIN_V`] and [`SAG_UNCERTAINTY`] of
/// the sag), V; the
/// commands unchanged where an armature is not known or the battery is
/// not (`r_batt` 0 or not finite).
///
/// Why after the law and not only as its limit: the limit is set before
/// the law runs, from the last command; a wheel whose command jumps this
/// cycle (a turn, a correction) changes the current, and so the supply,
/// the other wheel meets. The envelope sweep counted 62 000 cycles of
/// commands up to 1.2 V beyond the true supply with the limit alone.
pub fn clamp_to_supply(u_v: [f64; 2], ocv_v: f64, r_batt_ohm: f64, armature_ohm: [f64; 2], back_emf_v: [f64; 2]) -> ([f64; 2], f64) {
    let usable = ocv_v.is_finite()
        && ocv_v > 0.0
        && r_batt_ohm.is_finite()
        && r_batt_ohm > 0.0
        && armature_ohm.iter().all(|r| r.is_finite() && *r > 0.0)
        && back_emf_v.iter().all(|e| e.is_finite())
        && u_v.iter().all(|u| u.is_finite());
    if !usable {
        return (u_v, ocv_v);
    }
    let mut held = [false; 2];
    let mut v = ocv_v;
    for _ in 0..3 {
        let (mut g, mut e_held, mut p_other) = (0.0, 0.0, 0.0);
        for w in 0..2 {
            let (u, r, e) = (u_v[w], armature_ohm[w], back_emf_v[w]);
            if held[w] {
                g += 1.0 / r;
                e_held += u.signum() * e / r;
            } else {
                p_other += u * (u - e) / r;
            }
        }
        // (1 + R g) v² − (v_oc + R e_held) v + R p_other = 0, the high root
        // (past the battery's greatest power, its vertex).
        let (a, b, c) = (1.0 + r_batt_ohm * g, ocv_v + r_batt_ohm * e_held, r_batt_ohm * p_other);
        let disc = b * b - 4.0 * a * c;
        v = ((b + disc.max(0.0).sqrt()) / (2.0 * a)).clamp(0.0, ocv_v);
        let next = [held[0] || u_v[0].abs() > v, held[1] || u_v[1].abs() > v];
        if next == held {
            break;
        }
        held = next;
    }
    let v = (v - SUPPLY_MARGIN_V - SAG_UNCERTAINTY * (ocv_v - v)).max(0.0);
    let mut out = u_v;
    for w in 0..2 {
        if out[w].abs() > v {
            out[w] = v.copysign(out[w]);
        }
    }
    (out, v)
}

/// What the monitor says this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryStatus {
    /// Each wheel's saturation limit `[R, L]`, V.
    pub limit_v: [f64; 2],
    /// The level.
    pub level: BatteryLevel,
    /// The filtered open-circuit estimate the level is judged on, V (NaN
    /// while unknown).
    pub filtered_v: f64,
    /// The lower drive's voltage now, V (NaN while unknown).
    pub measured_v: f64,
    /// The open-circuit voltage estimated, V (NaN while unknown).
    pub ocv_v: f64,
    /// The internal resistance estimated, Ω (NaN while unknown).
    pub resistance_ohm: f64,
    /// The fraction of the profile's speeds allowed.
    pub speed_fraction: f64,
}

impl BatteryStatus {
    /// Nothing known: saturation at `nominal_v`.
    pub fn unknown(nominal_v: f64) -> BatteryStatus {
        BatteryStatus {
            limit_v: [nominal_v; 2],
            level: BatteryLevel::Unknown,
            filtered_v: f64::NAN,
            measured_v: f64::NAN,
            ocv_v: f64::NAN,
            resistance_ohm: f64::NAN,
            speed_fraction: 1.0,
        }
    }
}

/// The monitor's state.
#[derive(Debug, Clone, Copy)]
pub struct BatteryMonitor {
    cfg: BatteryConfig,
    nominal_v: f64,
    fit: Option<BatteryFit>,
    /// Each drive's last DriveSupply age, s (a smaller one is a new frame).
    last_age_s: [f64; 2],
    /// Since the fit's last sample, s.
    since_sample_s: f64,
    filtered_v: Option<f64>,
    level: BatteryLevel,
    speed_fraction: f64,
    /// The last cycle's limits, V (which wheels are near theirs).
    last_limit_v: [f64; 2],
}

/// A level's severity, for the hysteresis.
fn rank(l: BatteryLevel) -> u8 {
    match l {
        BatteryLevel::Unknown | BatteryLevel::Normal => 0,
        BatteryLevel::Derated => 1,
        BatteryLevel::Low => 2,
        BatteryLevel::Limp => 3,
        BatteryLevel::Critical => 4,
    }
}

impl BatteryMonitor {
    /// A monitor with no measurement yet, saturating at `nominal_v`.
    pub fn new(cfg: BatteryConfig, nominal_v: f64) -> BatteryMonitor {
        BatteryMonitor {
            cfg,
            nominal_v,
            last_limit_v: [nominal_v; 2],
            fit: None,
            last_age_s: [f64::INFINITY; 2],
            since_sample_s: 0.0,
            filtered_v: None,
            level: BatteryLevel::Unknown,
            speed_fraction: 1.0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &BatteryConfig {
        &self.cfg
    }

    /// Replaces the thresholds and the nominal (at standstill); the fit and
    /// the filtered voltage are kept.
    pub fn set_config(&mut self, cfg: BatteryConfig, nominal_v: f64) {
        self.cfg = cfg;
        self.nominal_v = nominal_v;
    }

    /// The derate fraction at the filtered voltage `v`.
    fn fraction_at(&self, v: f64) -> f64 {
        let c = &self.cfg;
        if v >= c.derate_below_v {
            1.0
        } else if v < c.limp_below_v {
            c.limp_fraction
        } else {
            let span = c.derate_below_v - c.limp_below_v;
            let s = if span > 0.0 { (v - c.limp_below_v) / span } else { 0.0 };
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
            } else if v < c.limp_below_v {
                B::Limp
            } else if v < c.warn_below_v {
                B::Low
            } else if v < c.derate_below_v {
                B::Derated
            } else {
                B::Normal
            }
        };
        let now = raw(v);
        if self.level == B::Unknown || rank(now) >= rank(self.level) {
            now
        } else {
            // Rising: only as far as the voltage less the hysteresis says.
            let up = raw(v - c.hysteresis_v);
            if rank(up) < rank(self.level) { up } else { self.level }
        }
    }

    /// One cycle: each drive's newest measured voltage with its age in s
    /// (`None`: never heard), the load the bridges draw, whether the chair
    /// is at rest, the period.
    pub fn step(&mut self, supply: [Option<(f64, f64)>; 2], load: &BatteryLoad, at_rest: bool, dt_s: f64) -> BatteryStatus {
        let timeout_s = self.cfg.timeout_ms * 1e-3;
        let fresh = supply.map(|s| s.and_then(|(v, age)| (v.is_finite() && v >= 0.0 && age <= timeout_s).then_some((v, age))));
        // A new frame: younger than the last one seen.
        let mut new_frame = false;
        for (w, f) in fresh.iter().enumerate() {
            let age = f.map_or(f64::INFINITY, |(_, a)| a);
            new_frame |= f.is_some() && age < self.last_age_s[w];
            self.last_age_s[w] = age;
        }
        let lower = match fresh {
            [Some((a, _)), Some((b, _))] => Some(a.min(b)),
            [Some((a, _)), None] | [None, Some((a, _))] => Some(a),
            [None, None] => None,
        };
        if dt_s.is_finite() && dt_s > 0.0 {
            self.since_sample_s += dt_s;
        }
        // A silence keeps the fit (the battery is the same one when the
        // frames come back; its variance grows over the silence): a fit
        // begun again under load would take the sagged voltage for the open
        // circuit.
        let Some(v) = lower else {
            self.filtered_v = None;
            self.level = BatteryLevel::Unknown;
            self.speed_fraction = 1.0;
            self.last_limit_v = [self.nominal_v; 2];
            return BatteryStatus::unknown(self.nominal_v);
        };
        let forgetting = [self.cfg.ocv_drift_v_per_sqrt_s, self.cfg.resistance_drift_ohm_per_sqrt_s];
        let fit = match &mut self.fit {
            Some(fit) => {
                if new_frame {
                    fit.update(v, load.battery_current_a(v), self.since_sample_s, forgetting);
                    self.since_sample_s = 0.0;
                }
                *fit
            }
            None => {
                self.since_sample_s = 0.0;
                let mut fit = BatteryFit::new(v);
                // The first sample's current: the fit's prior sees it.
                fit.update(v, load.battery_current_a(v), 0.0, forgetting);
                *self.fit.insert(fit)
            }
        };
        // This cycle's current, at the terminal voltage it makes.
        let mut predicted_v = fit.predict_v(load.battery_current_a(fit.predict_v(load.battery_current_a(v)))).max(0.0);
        if let Some(at_limit) = load.supply_at_limit_v(fit.ocv_v(), fit.resistance_ohm(), self.last_limit_v, v) {
            predicted_v = predicted_v.min(at_limit);
        }
        let limit_v = fresh.map(|f| f.map_or(predicted_v, |(m, _)| m.min(predicted_v)));
        self.last_limit_v = limit_v;
        // The level is judged on the open circuit once the fit knows it
        // (within `CREDIBLE_SIGMA_V`); before that (a start under one
        // steady load) on the loaded voltage, the cautious side.
        let ocv = if fit.ocv_sigma_v() <= CREDIBLE_SIGMA_V { fit.ocv_v() } else { v };
        let f = match self.filtered_v {
            None => ocv,
            Some(f) if self.cfg.filter_s > 0.0 && dt_s.is_finite() && dt_s > 0.0 => f + (dt_s / self.cfg.filter_s).min(1.0) * (ocv - f),
            Some(_) => ocv,
        };
        self.filtered_v = Some(f);
        self.level = self.level_at(f);
        let target = self.fraction_at(f);
        self.speed_fraction = if at_rest { target } else { target.min(self.speed_fraction) };
        BatteryStatus {
            limit_v,
            level: self.level,
            filtered_v: f,
            measured_v: v,
            ocv_v: fit.ocv_v(),
            resistance_ohm: fit.resistance_ohm(),
            speed_fraction: self.speed_fraction,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `clamp_to_supply`: a command the battery can give is left alone; one
    /// beyond it is held at the supply it meets (with the margin), which is
    /// what the battery then gives at that command's current.
    #[test]
    fn a_command_is_held_within_the_supply_it_meets() {
        let (r, emf) = ([2.2; 2], [5.0; 2]);
        // A stiff or unknown battery: unchanged.
        assert_eq!(clamp_to_supply([23.0, -23.0], 24.0, 0.0, r, emf).0, [23.0, -23.0]);
        assert_eq!(clamp_to_supply([23.0, 23.0], f64::NAN, 0.3, r, emf).0, [23.0, 23.0]);
        // Within: 8 V on each wheel at 0.3 Ω draws (8 - 5)/2.2 A each.
        let (u, v) = clamp_to_supply([8.0, 8.0], 24.0, 0.3, r, emf);
        assert_eq!(u, [8.0, 8.0]);
        assert!(v > 23.0 && v < 24.0, "{v}");
        // Beyond: both held at one supply; at it, the battery gives it
        // back (v = v_oc − R·Σ(v − e)/r) plus the margin.
        let (u, v) = clamp_to_supply([24.0, 24.0], 24.0, 0.3, r, emf);
        assert_eq!(u, [v, v]);
        let sagged = |x: f64| 24.0 - 0.3 * 2.0 * (x - 5.0) / 2.2;
        let true_v = (24.0 + 0.3 * 2.0 * 5.0 / 2.2) / (1.0 + 0.3 * 2.0 / 2.2);
        assert!((sagged(true_v) - true_v).abs() < 1e-9);
        let margin = SUPPLY_MARGIN_V + SAG_UNCERTAINTY * (24.0 - true_v);
        assert!((v - (true_v - margin)).abs() < 1e-9, "{v} vs {true_v} less {margin}");
        // One wheel held lowers the supply the other meets: the other,
        // within before, is held too if it is then beyond.
        let (u, v) = clamp_to_supply([24.0, 19.5], 24.0, 0.3, r, emf);
        assert!(u[0] == v && u[1] <= v + 1e-12, "{u:?} at {v}");
        // A reversing wheel is held by magnitude, its sign kept.
        let (u, v) = clamp_to_supply([-24.0, 3.0], 24.0, 0.3, r, [-5.0, 1.0]);
        assert_eq!(u, [-v, 3.0]);
    }

    const DT: f64 = 1e-3;

    /// `seconds` of DriveSupply frames every 10 ms reading `v(load)`, under
    /// a constant load.
    fn run_loaded(m: &mut BatteryMonitor, v: impl Fn(f64) -> f64, load: BatteryLoad, seconds: f64, at_rest: bool) -> BatteryStatus {
        let n = (seconds / DT).round() as usize;
        let mut s = BatteryStatus::unknown(0.0);
        for k in 0..n.max(1) {
            let age = (k % 10) as f64 * DT;
            // The frame carries the supply at the battery current of its
            // time (constant here): the terminal voltage at which the
            // bridges' power is drawn.
            let mut meas = v(0.0);
            for _ in 0..100 {
                meas = v(load.battery_current_a(meas));
            }
            s = m.step([Some((meas, age)); 2], &load, at_rest, DT);
        }
        s
    }

    fn run(m: &mut BatteryMonitor, v: f64, seconds: f64, at_rest: bool) -> BatteryStatus {
        run_loaded(m, |_| v, BatteryLoad::default(), seconds, at_rest)
    }

    #[test]
    fn unknown_until_heard_saturating_at_the_nominal() {
        let mut m = BatteryMonitor::new(BatteryConfig::default(), 24.0);
        let s = m.step([None, None], &BatteryLoad::default(), true, DT);
        assert_eq!((s.level, s.limit_v, s.speed_fraction), (BatteryLevel::Unknown, [24.0, 24.0], 1.0));
        // One drive heard: the battery is known, both bridges saturate at it.
        let s = m.step([Some((23.1, 0.0)), None], &BatteryLoad::default(), true, DT);
        assert_eq!((s.level, s.limit_v, s.ocv_v, s.resistance_ohm), (BatteryLevel::Normal, [23.1, 23.1], 23.1, 0.0));
        // Stale or nonsense: not believed.
        let s = m.step([Some((23.1, 0.2)), Some((f64::NAN, 0.0))], &BatteryLoad::default(), true, DT);
        assert_eq!((s.level, s.limit_v), (BatteryLevel::Unknown, [24.0, 24.0]));
        assert!(s.ocv_v.is_nan() && s.filtered_v.is_nan());
    }

    #[test]
    fn levels_fall_through_the_thresholds_and_rise_past_the_hysteresis() {
        let mut m = BatteryMonitor::new(BatteryConfig::default(), 24.0);
        assert_eq!(run(&mut m, 23.5, 1.0, true).level, BatteryLevel::Normal);
        // The open circuit falls to 21 V: not at once (the fit's and the
        // filter's time constants), then through every level to Critical.
        let s = run(&mut m, 21.0, 1.0, false);
        assert!(s.filtered_v > 21.7, "{s:?}");
        assert_ne!(s.level, BatteryLevel::Critical);
        let s = run(&mut m, 21.0, 60.0, false);
        assert_eq!(s.level, BatteryLevel::Critical);
        assert!((s.speed_fraction - 0.25).abs() < 1e-12);
        // Back to 21.9 V: above the threshold but within the hysteresis.
        assert_eq!(run(&mut m, 21.9, 60.0, true).level, BatteryLevel::Critical);
        assert_eq!(run(&mut m, 22.05, 60.0, true).level, BatteryLevel::Limp);
        assert_eq!(run(&mut m, 22.2, 60.0, true).level, BatteryLevel::Low);
        assert_eq!(run(&mut m, 23.2, 60.0, true).level, BatteryLevel::Normal);
    }

    #[test]
    fn the_derate_only_falls_while_moving_and_crawls_at_limp() {
        let mut m = BatteryMonitor::new(BatteryConfig { filter_s: 0.0, ..BatteryConfig::default() }, 24.0);
        let s = run(&mut m, 22.25, 0.1, false);
        let want = 0.4 + 0.6 * (22.25 - 21.84) / (22.8 - 21.84);
        assert!((s.speed_fraction - want).abs() < 1e-9, "{s:?}");
        // The voltage recovers as the chair slows: the fraction stays.
        assert!((run(&mut m, 22.6, 60.0, false).speed_fraction - want).abs() < 1e-9);
        // At rest it follows the voltage back.
        assert_eq!(run(&mut m, 23.0, 60.0, true).speed_fraction, 1.0);
        // Below limp_below_v: the limp home's crawl, a warning level.
        let s = run(&mut m, 21.8, 60.0, false);
        assert_eq!((s.level, s.speed_fraction), (BatteryLevel::Limp, 0.25));
    }

    /// A battery at 55 % (22.92 V open circuit) with 0.25 Ω under a 300 W
    /// climb: the loaded voltage is 19.3 V, far below every threshold, but
    /// the level follows the open circuit; the limit is the supply at this
    /// cycle's current.
    #[test]
    fn a_sagging_battery_is_judged_on_its_open_circuit() {
        let (v_oc, r) = (22.92, 0.25);
        let mut m = BatteryMonitor::new(BatteryConfig::default(), 24.0);
        let terminal = |i: f64| v_oc - r * i;
        // Rest, then a varying load (the fit needs the current to move).
        run(&mut m, v_oc, 1.0, true);
        for (u, i) in [(8.0, 20.0), (18.0, 9.0), (15.0, 14.0), (12.0, 4.0)] {
            let load = BatteryLoad { voltage_v: [u; 2], current_a: [i; 2], ..Default::default() };
            run_loaded(&mut m, terminal, load, 3.0, false);
        }
        let load = BatteryLoad { voltage_v: [16.0; 2], current_a: [9.4; 2], ..Default::default() };
        let s = run_loaded(&mut m, terminal, load, 5.0, false);
        assert!((s.resistance_ohm - r).abs() < 0.01, "{s:?}");
        assert!((s.ocv_v - v_oc).abs() < 0.02, "{s:?}");
        assert_eq!(s.level, BatteryLevel::Normal, "{s:?}");
        assert!(s.measured_v < 20.0, "{s:?}");
        let i_now = load.battery_current_a(s.measured_v);
        assert!((s.limit_v[0] - terminal(i_now)).abs() < 0.1, "{s:?} at {i_now} A");
        // A current that has risen since the last frame: the limit is the
        // supply it makes, below the (older) measured one.
        let more = BatteryLoad { voltage_v: [s.limit_v[0]; 2], current_a: [15.0; 2], ..Default::default() };
        let t = m.step([Some((s.measured_v, 0.005)); 2], &more, false, DT);
        assert!(t.limit_v[0] < s.measured_v - 1.0, "{t:?}");
    }

    /// A silence of the supply frames under load keeps what the fit knows;
    /// a start under one steady load judges the loaded voltage until the
    /// load changes.
    #[test]
    fn a_silence_under_load_keeps_the_fit_and_a_loaded_start_is_cautious() {
        let (v_oc, r) = (23.0, 0.2);
        let terminal = |i: f64| v_oc - r * i;
        let load = BatteryLoad { voltage_v: [16.0; 2], current_a: [12.0; 2], ..Default::default() };
        let mut m = BatteryMonitor::new(BatteryConfig::default(), 24.0);
        run(&mut m, v_oc, 1.0, true);
        run_loaded(&mut m, terminal, BatteryLoad { voltage_v: [8.0; 2], current_a: [20.0; 2], ..Default::default() }, 2.0, false);
        let before = run_loaded(&mut m, terminal, load, 3.0, false);
        for _ in 0..600 {
            assert_eq!(m.step([None, None], &load, false, DT).level, BatteryLevel::Unknown);
        }
        let after = run_loaded(&mut m, terminal, load, 0.5, false);
        assert!((after.ocv_v - v_oc).abs() < 0.02 && (after.resistance_ohm - before.resistance_ohm).abs() < 0.01, "{before:?} {after:?}");
        assert_eq!(after.level, BatteryLevel::Normal);
        // Started under the steady load: the open circuit is not known yet.
        let mut m = BatteryMonitor::new(BatteryConfig::default(), 24.0);
        let s = run_loaded(&mut m, terminal, load, 3.0, false);
        assert!((s.filtered_v - s.measured_v).abs() < 0.05, "{s:?}");
        // The load changes: now it is.
        run_loaded(&mut m, terminal, BatteryLoad { voltage_v: [8.0; 2], current_a: [3.0; 2], ..Default::default() }, 2.0, false);
        let s = run_loaded(&mut m, terminal, load, 10.0, false);
        assert!((s.filtered_v - v_oc).abs() < 0.05, "{s:?}");
    }

    #[test]
    fn the_thresholds_must_rise() {
        assert!(BatteryConfig::default().validate().is_ok());
        let c = BatteryConfig { warn_below_v: 21.0, ..BatteryConfig::default() };
        assert_eq!(c.validate().unwrap_err().key, "stop_below_v");
        let c = BatteryConfig { limp_below_v: 21.7, ..BatteryConfig::default() };
        assert_eq!(c.validate().unwrap_err().key, "stop_below_v");
        let c = BatteryConfig { limp_fraction: 0.5, ..BatteryConfig::default() };
        assert_eq!(c.validate().unwrap_err().key, "limp_fraction");
        let c = BatteryConfig { filter_s: f64::NAN, ..BatteryConfig::default() };
        assert_eq!(c.validate().unwrap_err().key, "filter_s");
    }
}
