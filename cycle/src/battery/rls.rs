//! The battery's open-circuit voltage and internal resistance, estimated
//! online by recursive least squares from the drives' measured supply and
//! the battery current the bridges draw: `v = v_oc − r·i`.
//!
//! Why an estimate: the loaded voltage of a battery with 0.1–0.3 Ω of
//! internal resistance sags by volts on a climb, so a level judged on it
//! stops a chair that has most of its charge left (issue 24). The
//! open-circuit voltage is what the charge sets; the resistance is what the
//! next cycle's current will cost.
//!
//! **Forgetting, one rate per parameter**, in the additive form: each
//! parameter is a random walk of its own rate, so between samples its
//! variance grows by `rate² · dt` (`[battery] ocv_drift_v_per_sqrt_s`,
//! `resistance_drift_ohm_per_sqrt_s`). The two drift at different rates and
//! a steady load sees only one direction, `v_oc − r·i`: the open circuit
//! follows the charge drawn, the resistance the battery's temperature. With
//! one exponential factor λ for both (tried first), a steady climb's
//! falling voltage was split between the two, and 30 % of a drain landed on
//! the resistance (`a_steady_drain_lands_on_the_open_circuit_not_the_resistance`);
//! multiplicative forgetting also grows a variance only in proportion to
//! itself, so a well-learnt parameter takes long to "unlearn". With the
//! resistance's walk far slower than the open circuit's (per √s, 1.5e-4 Ω
//! at 15 A is 2.3 mV against 10 mV), a drain lands where it belongs.
//! docs/driving.md derives the figures.
//!
//! **No wind-up**: at rest (no current) the resistance is not seen and its
//! variance would grow without bound under forgetting; each variance is
//! capped at its prior, so the first load after a long rest is believed no
//! more than the first load of all.
//!
//! The prior resistance is 0 (a stiff battery, which is what the paper's
//! chair has: every simulation without a sagging battery is unchanged); the
//! monitor never saturates above the measured supply, so until the first
//! load has taught it the resistance it is as cautious as before.

use crate::rls::Rls2;

/// The fit's state: `[v_oc, r]` and its covariance.
#[derive(Debug, Clone, Copy)]
pub struct BatteryFit {
    fit: Rls2,
    /// The samples taken since the start.
    samples: u64,
}

/// The prior standard deviations: the open circuit within 1 V of the first
/// sample, the resistance within 0.2 Ω of 0. Also the caps on the variances.
const SIGMA_V0: f64 = 1.0;
const SIGMA_R0: f64 = 0.2;
/// The measurement's noise (the supply's 1 mV resolution is nothing beside
/// the pairing of a 10 ms supply sample with the newest current), V.
const SIGMA_E: f64 = 0.05;
/// The resistance is kept within 0–1 Ω (a bigger one is a broken cable, and
/// the measured supply says so by itself).
const R_MAX_OHM: f64 = 1.0;

impl BatteryFit {
    /// The fit from its first sample `v`, the resistance taken as 0 until
    /// a load shows it.
    pub fn new(v: f64) -> BatteryFit {
        BatteryFit { fit: Rls2::new([v, 0.0], [SIGMA_V0, SIGMA_R0]), samples: 1 }
    }

    /// The open-circuit voltage, V.
    pub fn ocv_v(&self) -> f64 {
        self.fit.theta[0]
    }

    /// The internal resistance, Ω.
    pub fn resistance_ohm(&self) -> f64 {
        self.fit.theta[1]
    }

    /// The terminal voltage at the battery current `i_a`, V.
    pub fn predict_v(&self, i_a: f64) -> f64 {
        self.fit.theta[0] - self.fit.theta[1] * i_a.max(0.0)
    }

    /// One sample: the terminal voltage `v` at the battery current `i_a`,
    /// `dt_s` after the last, with each parameter's drift `[V, Ω]` per √s.
    pub fn update(&mut self, v: f64, i_a: f64, dt_s: f64, drift_per_sqrt_s: [f64; 2]) {
        if !(v.is_finite() && i_a.is_finite()) {
            return;
        }
        self.fit.forget(dt_s, drift_per_sqrt_s);
        self.fit.update([1.0, -i_a.max(0.0)], v, SIGMA_E);
        // Physical: the resistance within its range (the open circuit is
        // then refitted along the same sample, so the prediction at this
        // current is kept).
        let theta = &mut self.fit.theta;
        let r = theta[1].clamp(0.0, R_MAX_OHM);
        theta[0] += (r - theta[1]) * i_a.max(0.0);
        theta[1] = r;
        self.samples += 1;
    }

    /// The samples taken.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The open circuit's standard deviation, V: small once the battery
    /// was seen at rest or at two currents; under one steady load from the
    /// start it stays near the prior resistance's times the current.
    pub fn ocv_sigma_v(&self) -> f64 {
        self.fit.p[0][0].max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DRIFT: [f64; 2] = [0.01, 1.5e-4];

    /// A battery of `v_oc`, `r` under a load stepping between 2 and 30 A
    /// (a chair accelerating, cruising, stopping), sampled at 100 Hz.
    fn drive(fit: &mut BatteryFit, v_oc: impl Fn(f64) -> f64, r: f64, seconds: f64, t0: f64) {
        let n = (seconds * 100.0) as usize;
        for k in 0..n {
            let t = t0 + k as f64 * 0.01;
            let i = if (t % 6.0) < 1.0 {
                30.0
            } else if (t % 6.0) < 4.0 {
                12.0
            } else {
                2.0
            };
            fit.update(v_oc(t) - r * i, i, 0.01, DRIFT);
        }
    }

    #[test]
    fn the_fit_finds_the_open_circuit_and_the_resistance_under_a_varying_load() {
        let mut fit = BatteryFit::new(23.0);
        drive(&mut fit, |_| 23.0, 0.25, 20.0, 0.0);
        assert!((fit.ocv_v() - 23.0).abs() < 1e-3, "{fit:?}");
        assert!((fit.resistance_ohm() - 0.25).abs() < 1e-3, "{fit:?}");
        assert!((fit.predict_v(40.0) - 13.0).abs() < 0.05);
    }

    #[test]
    fn a_steady_drain_lands_on_the_open_circuit_not_the_resistance() {
        // Learnt first, then a steady 15 A climb draining 0.02 V/s for 60 s.
        let mut fit = BatteryFit::new(23.0);
        drive(&mut fit, |_| 23.0, 0.2, 20.0, 0.0);
        for k in 0..6000 {
            let t = k as f64 * 0.01;
            fit.update(23.0 - 0.02 * t - 0.2 * 15.0, 15.0, 0.01, DRIFT);
        }
        let want = 23.0 - 0.02 * 60.0;
        assert!((fit.ocv_v() - want).abs() < 0.25, "open circuit {} for {want}", fit.ocv_v());
        assert!((fit.resistance_ohm() - 0.2).abs() < 0.02, "resistance {}", fit.resistance_ohm());
    }

    #[test]
    fn a_long_rest_does_not_wind_the_fit_up() {
        let mut fit = BatteryFit::new(23.0);
        drive(&mut fit, |_| 23.0, 0.1, 20.0, 0.0);
        // An hour at rest: nothing about the resistance is seen.
        for _ in 0..360_000 {
            fit.update(23.0, 0.0, 0.01, DRIFT);
        }
        assert!(fit.fit.p[1][1] <= SIGMA_R0 * SIGMA_R0 * (1.0 + 1e-9), "{fit:?}");
        assert!((fit.resistance_ohm() - 0.1).abs() < 1e-3, "{fit:?}");
        // A noisy sample at the first load moves it no more than the prior allows.
        fit.update(23.0 - 0.1 * 20.0 - 0.05, 20.0, 0.01, DRIFT);
        assert!((fit.resistance_ohm() - 0.1).abs() < 0.01, "{fit:?}");
    }

    #[test]
    fn a_stiff_battery_stays_stiff_and_nonsense_is_ignored() {
        let mut fit = BatteryFit::new(24.0);
        drive(&mut fit, |_| 24.0, 0.0, 10.0, 0.0);
        assert_eq!((fit.ocv_v(), fit.resistance_ohm()), (24.0, 0.0));
        let before = fit.samples();
        fit.update(f64::NAN, 3.0, 0.01, DRIFT);
        fit.update(24.0, f64::INFINITY, 0.01, DRIFT);
        assert_eq!((fit.samples(), fit.ocv_v()), (before, 24.0));
        // A rising voltage under load (a charger, a bad sample): the
        // resistance is not negative.
        fit.update(25.0, 20.0, 0.01, DRIFT);
        assert!(fit.resistance_ohm() >= 0.0);
    }
}
