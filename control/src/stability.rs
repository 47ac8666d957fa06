//! Discrete-time stability of the loops, checked when a configuration or a
//! scenario is loaded (issue 13, item 1). Each loop's gain per period is
//! compared with the limit at which it goes unstable, and the configuration
//! is refused unless it stays within half of it (a gain margin of 2):
//!
//! - **the CLF's error loop**: the law makes `z_{k+1} = z_k − C1·T·z_{k−1}`
//!   (the command acts one period after the sample it was computed from),
//!   `z² − z + g = 0` with `g = C1·T`, stable for `g < 1`;
//! - **the load observer**: `d̂_{k+1} = d̂_k + L·T (d − d̂_k)`, whose
//!   estimate feeds the same delayed loop: `L·T < 1` for the same reason;
//! - **the armature feed-forward** `La·di/dt` (backward difference through
//!   the first-order filter of `current_derivative_filter_ms`, gain
//!   `c = La/(τ + T)` on the current step): with the winding's exact
//!   response `i_{k+1} = a·i_k + b·u_k`, `a = e^{−Ra T/La}`, `b = (1 − a)/Ra`,
//!   the loop is `z² − (a + b c) z + b c = 0`, stable for `b·c < 1`;
//! - **the speed estimator's lag** is in both the CLF's and the observer's
//!   loops: their bandwidths (`C1`, `L`) stay below half the estimator's;
//!   and a loop cannot act faster than its measurement, so `T` is the
//!   slower of the control period and the drives' 1 ms sample period;
//! - **twice the sample period rings**: a control period between 1.5 and
//!   2.5 times the drives' sample period is refused (measured: at 500 Hz
//!   the loop rings, at 400 and 667 Hz it does not);
//! - **the speed estimator** (the daemon's; [`tracking_loop_radius`]): its
//!   three-pole tracking loop per drive sample, stable while the update
//!   matrix's spectral radius is below 1; the limit is found by bisection.
//!
//! `docs/model.md` ("Discrete-time stability") gives the derivations and
//! the figures; a property test over accepted configurations runs the real
//! loop and finds every one of them stable.

use epw_model::check::KeyError;

use crate::ClfConfig;
use epw_model::Params;

/// The margin required: a loop's gain may be at most this fraction of its
/// stability limit.
pub const MAX_FRACTION_OF_LIMIT: f64 = 0.5;

/// Each loop's gain as a fraction of its stability limit (1 = unstable).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Margins {
    /// `C1·T` over its limit 1.
    pub clf: f64,
    /// `L·T` over its limit 1.
    pub observer: f64,
    /// `b·c` of the armature feed-forward over its limit 1.
    pub armature_feed_forward: f64,
}

/// Where the CLF and the observer together were measured to ring, as
/// `(C1 + L)·T`: 0.33 rang (3 ms, C1 67 /s, L 43 rad/s); the limit is set
/// at 0.3 and half of it is accepted.
pub const PAIR_LIMIT: f64 = 0.3;

/// The speed estimator's bandwidth when nothing configures it (the
/// daemon's `[cycle] speed_filter_bandwidth_rad_s` default), rad/s.
pub const DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S: f64 = 150.0;

/// The drives' sample period of the bus contract (MotorFeedback), s.
pub const FEEDBACK_PERIOD_S: f64 = 1e-3;

/// Checks the control loops at the control period `period_s`, with the
/// measurements refreshed every `sample_period_s` (a loop cannot act
/// faster than its measurement: the slower of the two is its period) and
/// the speed coming through an estimator of bandwidth `estimator_bw_rad_s`
/// (the CLF's and the observer's bandwidths must stay below half of it: the
/// estimator's lag is in both loops); the key refused and why, or the
/// margins.
pub fn check(params: &Params, clf: &ClfConfig, period_s: f64, sample_period_s: f64, estimator_bw_rad_s: f64) -> Result<Margins, KeyError> {
    let t = period_s.max(sample_period_s);
    let lim = MAX_FRACTION_OF_LIMIT;
    let ratio = period_s / sample_period_s;
    if (1.5..=2.5).contains(&ratio) {
        return Err(KeyError::new(
            "cycle.period_ms",
            format!(
                "{:.2} ms is about twice the drives' {:.2} ms sample period, where the loop was measured to ring (found by the stability property test: \
                 at 500 Hz with the observer the voltage swung by 2-8 V, at 400 and 667 Hz by under 0.4 V); use the sample period or at least 2.5 times it",
                period_s * 1e3,
                sample_period_s * 1e3
            ),
        ));
    }
    let half_bw = lim * estimator_bw_rad_s;
    if params.c1_per_s > half_bw {
        return Err(KeyError::new(
            "params.c1_per_s",
            format!(
                "C1 = {} /s: at most half the speed estimator's bandwidth ({estimator_bw_rad_s} rad/s), whose lag is in the loop",
                params.c1_per_s
            ),
        ));
    }
    if clf.observer_bandwidth_rad_s > half_bw {
        return Err(KeyError::new(
            "clf.observer_bandwidth_rad_s",
            format!(
                "L = {} rad/s: at most half the speed estimator's bandwidth ({estimator_bw_rad_s} rad/s), whose lag is in the loop (L·T = {:.3} at {:.2} ms)",
                clf.observer_bandwidth_rad_s,
                clf.observer_bandwidth_rad_s * t,
                t * 1e3
            ),
        ));
    }
    let g = params.c1_per_s * t;
    if !(g.is_finite() && g > 0.0 && g <= lim) {
        return Err(KeyError::new(
            "params.c1_per_s",
            format!(
                "C1·T = {g:.3} at {:.2} ms: the CLF's error loop (one period of delay) is unstable from 1, and at most {lim} is accepted (C1 ≤ {:.0} /s at this period)",
                t * 1e3,
                lim / t
            ),
        ));
    }
    let l = clf.observer_bandwidth_rad_s * t;
    if !(l.is_finite() && l <= lim) {
        return Err(KeyError::new(
            "clf.observer_bandwidth_rad_s",
            format!(
                "L·T = {l:.3} at {:.2} ms: the load observer's estimate feeds the delayed loop, unstable from 1, and at most {lim} is accepted (≤ {:.0} rad/s at this period)",
                t * 1e3,
                lim / t
            ),
        ));
    }
    // Together: the observer's estimate is integral action on the CLF's
    // loop, and with both near their own limits the pair rings (found by the
    // property test: 4 V swings at 3 ms with C1 67 /s and L 43 rad/s, (C1 + L)·T
    // = 0.33); their sum is held to half of what was measured to ring.
    // (The configuration may serve either law, so the observer counts.)
    let sum_any = (params.c1_per_s + clf.observer_bandwidth_rad_s) * t;
    if !(sum_any.is_finite() && sum_any <= lim * PAIR_LIMIT) {
        return Err(KeyError::new(
            "clf.observer_bandwidth_rad_s",
            format!(
                "(C1 + L)·T = {sum_any:.3} at {:.2} ms: the CLF and the observer together ring from about {PAIR_LIMIT}, and at most {:.2} is accepted (C1 + L ≤ {:.0} /s at this period)",
                t * 1e3,
                lim * PAIR_LIMIT,
                lim * PAIR_LIMIT / t
            ),
        ));
    }
    let a = (-params.ra_ohm * t / params.la_h).exp();
    let b = (1.0 - a) / params.ra_ohm;
    let c = params.la_h / (clf.current_derivative_filter_ms * 1e-3 + t);
    let bc = b * c;
    if !(bc.is_finite() && bc <= lim) {
        return Err(KeyError::new(
            "clf.current_derivative_filter_ms",
            format!(
                "the La·di/dt feed-forward's loop gain b·c = {bc:.3} (La {:.2} mH, Ra {:.2} Ω, {:.2} ms): unstable from 1, at most {lim} accepted; a longer filter lowers it",
                params.la_h * 1e3,
                params.ra_ohm,
                t * 1e3
            ),
        ));
    }
    Ok(Margins { clf: g, observer: l, armature_feed_forward: bc })
}

/// The spectral radius of the speed estimator's update over one drive
/// sample `t` at bandwidth `bw` (gains 3bw, 3bw², bw³, the semi-implicit
/// update of `SpeedEstimator::sample`); below 1 is stable.
pub fn tracking_loop_radius(bw: f64, t: f64) -> f64 {
    let (k1, k2, k3) = (3.0 * bw, 3.0 * bw * bw, bw * bw * bw);
    // State (p̂, v̂, â) with the measured position held at 0 (e = −p̂).
    let a_row = [-t * k3, 0.0, 1.0];
    let v_row = [-(t * t * k3 + t * k2), 1.0, t];
    let p_row = [1.0 + t * v_row[0] - t * k1, t * v_row[1], t * v_row[2]];
    let mut m = [p_row, v_row, a_row];
    // ‖A^(2^n)‖^(1/2^n) → ρ(A): square 24 times (A^(2^24), renormalising;
    // the triple pole's polynomial factor then costs under 1e-5).
    let mut log_scale = 0.0f64;
    let mut power = 1.0f64;
    for _ in 0..24 {
        m = mul(&m, &m);
        power *= 2.0;
        log_scale *= 2.0;
        let n = m.iter().flatten().fold(0.0f64, |x, v| x.max(v.abs()));
        if !(n.is_finite() && n > 0.0) {
            return if n == 0.0 { 0.0 } else { f64::INFINITY };
        }
        for r in &mut m {
            for v in r {
                *v /= n;
            }
        }
        log_scale += n.ln();
    }
    (log_scale / power).exp()
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// The largest estimator bandwidth that is stable at sample period `t`.
pub fn tracking_loop_limit_rad_s(t: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 10.0 / t);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if tracking_loop_radius(mid, t) < 1.0 { lo = mid } else { hi = mid }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_tuning_passes_with_its_margins() {
        let m = check(&Params::TABLE_1, &ClfConfig::default(), 1e-3, FEEDBACK_PERIOD_S, DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S).unwrap();
        assert!((m.clf - 0.025).abs() < 1e-12 && (m.observer - 0.025).abs() < 1e-12, "{m:?}");
        assert!(m.armature_feed_forward < 0.1, "{m:?}");
    }

    fn c600() -> ClfConfig {
        ClfConfig { observer_bandwidth_rad_s: 600.0, ..ClfConfig::default() }
    }

    /// Issue 13 item 1: these pairs were accepted and oscillated or went
    /// non-finite in simulation.
    #[test]
    fn the_reproduced_unstable_pairs_are_refused_with_the_key() {
        let c = ClfConfig { observer_bandwidth_rad_s: 600.0, ..ClfConfig::default() };
        let e = check(&Params::TABLE_1, &c, 5e-3, FEEDBACK_PERIOD_S, 1000.0).unwrap_err();
        assert_eq!(e.key, "clf.observer_bandwidth_rad_s");
        assert!(e.reason.contains("L·T = 3.000"), "{}", e.reason);
        // And with the shipped estimator, by its bandwidth first.
        let e = check(&Params::TABLE_1, &c600(), 5e-3, FEEDBACK_PERIOD_S, DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S).unwrap_err();
        assert!(e.reason.contains("half the speed estimator's bandwidth") && e.reason.contains("L·T = 3.000"), "{}", e.reason);
        let c = ClfConfig { observer_bandwidth_rad_s: 1000.0, ..ClfConfig::default() };
        assert_eq!(check(&Params::TABLE_1, &c, 10e-3, FEEDBACK_PERIOD_S, 2000.0).unwrap_err().key, "clf.observer_bandwidth_rad_s");
        let p = Params { c1_per_s: 200.0, ..Params::TABLE_1 };
        assert_eq!(check(&p, &ClfConfig::default(), 5e-3, FEEDBACK_PERIOD_S, 1000.0).unwrap_err().key, "params.c1_per_s");
        assert_eq!(check(&Params::TABLE_1, &ClfConfig::default(), 2e-3, FEEDBACK_PERIOD_S, 150.0).unwrap_err().key, "cycle.period_ms");
        let c = ClfConfig { current_derivative_filter_ms: 0.0, ..ClfConfig::default() };
        let p = Params { la_h: 20e-3, ..Params::TABLE_1 };
        assert_eq!(
            check(&p, &c, 1e-3, FEEDBACK_PERIOD_S, DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S).unwrap_err().key,
            "clf.current_derivative_filter_ms"
        );
    }

    #[test]
    fn the_tracking_loop_limit_is_where_the_radius_reaches_one() {
        let t = 1e-3;
        let lim = tracking_loop_limit_rad_s(t);
        assert!(tracking_loop_radius(0.99 * lim, t) < 1.0 && tracking_loop_radius(1.01 * lim, t) > 1.0);
        // The shipped 150 rad/s at 1 ms is well inside it.
        assert!(150.0 < 0.5 * lim, "limit {lim}");
        // A slow loop: the radius is about 1 − bw·T (the semi-implicit
        // update moves the triple pole a little).
        assert!((tracking_loop_radius(10.0, t) - (1.0 - 10.0 * t)).abs() < 2e-3);
        // Past the limit (520 rad/s at 1 ms) it diverges.
        assert!(tracking_loop_radius(1000.0, t) > 1.0);
    }
}
