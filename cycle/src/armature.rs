//! The armature equation fitted online, per wheel: `u = s_r·Ra·i + s_k·k·ω`
//! (Eq. 2 at low frequency: `La di/dt` averages out), by recursive least
//! squares ([`crate::rls`]) from the voltage commanded and the current and
//! speed measured, while the bridge is on.
//!
//! Why: the plausibility check (`Implausible`) compares the armature
//! equation with what the sensors say, so that a dead or stuck current
//! sensor or encoder stops the chair. Judged on `[params]` alone it also
//! stops a chair whose windings are only warmer or colder than `ra_ohm`'s
//! 20 °C (copper: 0.393 %/K, so a winding at 150 °C has 1.5× the
//! resistance) or whose motors are a little unlike the configured ones: the
//! envelope sweep counted 657 such false stops in 4000 cases (issue 24).
//! The check now judges the residual against this fit, and only the part
//! beyond the fit's own uncertainty (three standard deviations of its
//! prediction): a slow change (a warming winding, a motor unlike its
//! datasheet) is learnt, a sudden one (a sensor gone dead or stuck) is not
//! learnt in time and faults.
//!
//! **The rates, and why.** The resistance's factor walks at 0.5 %/√s (a
//! winding warming at 1.3 K/s, a stalled motor's rate, moves it 0.5 %/s),
//! the back-EMF constant's at 0.05 %/√s (magnets change with temperature
//! ten times more slowly). The samples are not independent: the command's
//! transport delay and `La di/dt` make the residual's cycle-by-cycle error
//! correlated over about the check's own 50 ms filter, so one sample counts
//! as `0.5 V · √(50 ms / dt)`. At 5 A the fit then follows a change of
//! resistance with a time constant of about 2 s (`√(R/q)/|Ra i|`), slower
//! than the check's 50 ms filter by 40 times: a dead sensor's missing
//! term is still there when the filter has crossed the limit.
//!
//! **Bounds.** The factors stay within what copper and magnets can do (the
//! resistance 0.7–1.8× from −55 °C to 225 °C; the constant ±20 %), so no
//! fault can be learnt away beyond them. A NaN in a sample is not learnt:
//! the residual is NaN, and the check faults.
//!
//! The CLF keeps `[params]`' Ra (or the thermal model's, where `[params]`
//! models the windings): feeding it a resistance learnt from the same
//! residual that checks the sensors would let a sensor's fault steer the
//! law before the check could see it.

use crate::rls::Rls2;

/// The prior standard deviations of the two factors: the resistance within
/// ±30 % (±75 K of copper), the constant within ±5 % (a datasheet's
/// tolerance; the fit goes beyond it where the samples say so, slowly: a
/// prior of ±10 % let a dead current sensor's missing term be learnt as
/// back-EMF within 70 ms).
const SIGMA0: [f64; 2] = [0.3, 0.05];
/// The factors' random walks, per √s.
const DRIFT_PER_SQRT_S: [f64; 2] = [0.005, 0.0005];
/// One second's worth of residual noise, as a standard deviation per
/// correlated stretch: 0.5 V over 50 ms.
const SIGMA_E_V: f64 = 0.5;
const CORRELATION_S: f64 = 0.05;
/// The band the check allows beyond the fit's prediction, in its standard
/// deviations.
const BAND_SIGMAS: f64 = 3.0;
/// Beyond the band by more than this, a sample's weight falls as the
/// square of the distance, V.
const GATE_V: f64 = 2.0;
/// The factors' physical ranges.
const RA_RANGE: [f64; 2] = [0.7, 1.8];
const K_RANGE: [f64; 2] = [0.8, 1.2];

/// One wheel's fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmatureFit {
    fit: Rls2,
}

impl Default for ArmatureFit {
    fn default() -> Self {
        ArmatureFit { fit: Rls2::new([1.0, 1.0], SIGMA0) }
    }
}

impl ArmatureFit {
    /// One cycle with the bridge on: the voltage `u_v` that was commanded,
    /// the current `i_a` and speed `omega_rad_s` measured, the model's
    /// `ra_ohm` and `k_nm_per_a`, `dt_s` since the last. Returns the
    /// residual beyond the fit's band, V (0 inside it; NaN for a NaN
    /// sample, which is not learnt).
    pub fn step(&mut self, u_v: f64, i_a: f64, omega_rad_s: f64, ra_ohm: f64, k_nm_per_a: f64, dt_s: f64) -> f64 {
        let phi = [ra_ohm * i_a, k_nm_per_a * omega_rad_s];
        if !(u_v.is_finite() && phi[0].is_finite() && phi[1].is_finite()) {
            return f64::NAN;
        }
        let band = BAND_SIGMAS * self.fit.variance_at(phi).sqrt();
        self.fit.forget(dt_s, DRIFT_PER_SQRT_S);
        let dt = if dt_s.is_finite() && dt_s > 0.0 { dt_s } else { CORRELATION_S };
        // A sample far beyond the band weighs less (its error's deviation
        // scaled by how many `GATE_V` it lies beyond): a sensor gone dead or
        // stuck moves the residual by volts at once and is learnt from
        // slowly, while warmth moves it by millivolts a cycle and a motor
        // unlike `[params]` is still learnt, only more slowly. Without it
        // a direction the samples had not yet excited (a steady climb sees
        // `i` and `ω` in one ratio; a dead current sensor then asks for `k`
        // alone) was learnt within 70 ms, and the dead sensor took 112 ms
        // to catch. (A hard gate, no learning at all beyond it, left a
        // motor 1.43× Ra with a fit it could never reach: Implausible.)
        let e = u_v - self.fit.predict(phi);
        let weight = ((e.abs() - band) / GATE_V).max(1.0);
        self.fit.update(phi, u_v, weight * SIGMA_E_V * (CORRELATION_S / dt).sqrt());
        let t = &mut self.fit.theta;
        t[0] = t[0].clamp(RA_RANGE[0], RA_RANGE[1]);
        t[1] = t[1].clamp(K_RANGE[0], K_RANGE[1]);
        (e.abs() - band).max(0.0).copysign(e)
    }

    /// The fitted factor on the model's armature resistance.
    pub fn ra_factor(&self) -> f64 {
        self.fit.theta[0]
    }

    /// The fitted factor on the model's torque (back-EMF) constant.
    pub fn k_factor(&self) -> f64 {
        self.fit.theta[1]
    }

    /// The resistance factor's standard deviation.
    pub fn ra_factor_sigma(&self) -> f64 {
        self.fit.p[0][0].max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RA: f64 = 2.2;
    const K: f64 = 2.89;
    const DT: f64 = 1e-3;

    /// A motor of `ra`, `k` driven through climbs, cruises and stops; the
    /// residuals beyond the band, V.
    fn drive(fit: &mut ArmatureFit, ra: impl Fn(f64) -> f64, k: f64, seconds: f64, t0: f64) -> Vec<f64> {
        let n = (seconds / DT) as usize;
        (0..n)
            .map(|s| {
                let t = t0 + s as f64 * DT;
                let (i, w) = match (t % 8.0) as u32 {
                    0 | 1 => (8.0, 1.0),
                    2..=4 => (3.0, 2.5),
                    5 => (-2.0, 1.5),
                    _ => (0.5, 0.2),
                };
                let u = ra(t) * i + k * w;
                fit.step(u, i, w, RA, K, DT)
            })
            .collect()
    }

    #[test]
    fn a_motor_unlike_its_parameters_is_learnt_without_a_residual() {
        for (ra_f, k_f) in [(1.6, 1.0), (0.8, 1.0), (1.3, 0.87), (1.0, 1.15)] {
            let mut fit = ArmatureFit::default();
            let r = drive(&mut fit, |_| ra_f * RA, k_f * K, 30.0, 0.0);
            let worst = r.iter().fold(0.0f64, |a, x| a.max(x.abs()));
            assert!(worst < 2.0, "Ra x{ra_f}, k x{k_f}: a residual of {worst} V beyond the band");
            assert!((fit.ra_factor() - ra_f).abs() < 0.01, "{ra_f}: {}", fit.ra_factor());
            assert!((fit.k_factor() - k_f).abs() < 0.01, "{k_f}: {}", fit.k_factor());
        }
    }

    #[test]
    fn a_warming_winding_is_followed() {
        // 20 → 150 °C in 100 s (a kerb stall's rate).
        let mut fit = ArmatureFit::default();
        let ra = |t: f64| RA * (1.0 + 0.00393 * (1.3 * t.min(100.0)));
        let r = drive(&mut fit, ra, K, 120.0, 0.0);
        let worst = r.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        assert!(worst < 1.0, "{worst} V beyond the band");
        assert!((fit.ra_factor() - ra(120.0) / RA).abs() < 0.01, "{}", fit.ra_factor());
    }

    #[test]
    fn a_dead_current_sensor_is_not_learnt_away() {
        let mut fit = ArmatureFit::default();
        drive(&mut fit, |_| RA, K, 20.0, 0.0);
        // Then a climb at 6 A, 1.5 rad/s with the sensor reading 0: the
        // missing 13.2 V stays in the residual for far longer than the
        // check's filter needs.
        let mut r = 0.0;
        for s in 0..200 {
            r = fit.step(RA * 6.0 + K * 1.5, 0.0, 1.5, RA, K, DT);
            assert!(r > 12.0, "after {s} ms: {r} V");
        }
        assert!(r > 12.0);
        assert!(fit.k_factor() <= K_RANGE[1]);
    }

    #[test]
    fn a_nan_sample_is_a_nan_residual_and_is_not_learnt() {
        let mut fit = ArmatureFit::default();
        drive(&mut fit, |_| RA, K, 10.0, 0.0);
        let before = fit;
        assert!(fit.step(f64::NAN, 1.0, 1.0, RA, K, DT).is_nan());
        assert!(fit.step(1.0, f64::NAN, 1.0, RA, K, DT).is_nan());
        assert!(fit.step(1.0, 1.0, f64::INFINITY, RA, K, DT).is_nan());
        assert_eq!(fit, before);
    }

    #[test]
    fn the_factors_stay_physical() {
        let mut fit = ArmatureFit::default();
        // A current sensor reading a third of the truth for a minute.
        for s in 0..60_000 {
            let i = if s % 4000 < 2000 { 6.0 } else { 2.0 };
            fit.step(3.0 * RA * i + K, i, 1.0, RA, K, DT);
        }
        assert!(fit.ra_factor() <= RA_RANGE[1] && fit.k_factor() <= K_RANGE[1], "{fit:?}");
    }
}
