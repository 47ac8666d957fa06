//! Each motor's armature equation from its on-blocks log.

use super::*;

/// One motor's armature equation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Electrical {
    /// `Ra`, Ω.
    pub ra_ohm: Estimate,
    /// `La`, H.
    pub la_h: Estimate,
    /// `k`, N·m/A (= V·s/rad).
    pub k_nm_per_a: Estimate,
    /// The current sensor's zero offset, A.
    pub current_offset_a: Estimate,
    /// The command-to-bridge delay found, periods.
    pub delay_periods: usize,
    /// The one-step prediction's RMS error, A.
    pub residual_rms_a: f64,
    /// Rows fitted.
    pub rows: usize,
    /// The discrete pole `a = exp(−Ra T / La)`.
    pub a: f64,
}

/// The electrical fit of motor `w` (0 = R, 1 = L), its command `d`
/// periods late (`command_delay`).
pub(crate) fn electrical(rec: &Record, w: usize, d: usize) -> Result<Electrical> {
    let t = rec.period_s;
    let s = &rec.samples;
    // The speed the armature sees over a period is weighted towards its
    // end by the current's own decay: its centroid is `shift` after the
    // period's middle (0.175 ms for a 0.43 ms time constant), where the
    // encoder's mean speed is. A wheel accelerating at 5 rad/s² makes that
    // a 0.1 % error in Ra: the regressor is the mean speed moved by `shift`
    // along the speed's slope, with the shift from a first pass.
    //
    // On a coarse encoder the mean speed is `smooth_speed`'s: over 2h + 1
    // periods, so the count (1.5 rad/s over one period on 12 bits, 4.4 V of
    // back-EMF) is a seventeenth of that, with the bends the current puts
    // in the speed put back (`accel_gain`). Over one period instead, La on
    // 12 bits came out 2.0 % low on average (sd 1.9 %), and the plain mean
    // over a window, its bends left in, −1.2 % at h = 4 on every encoder.
    // On a fine one (`speed_half`) the one-period speed's noise is below
    // what the window's approximations leave (Ra +0.01–0.03 %, against
    // intervals of ±0.02 % on 17–19 bits), and it is kept.
    //
    // Instruments: the voltage that made i[n−1] (for the noisy i[n−1]) and
    // a speed over encoder samples the regressor does not use, so none of
    // its quantisation: over periods n−8..n−3 for the one-period speed, the
    // plain mean over a window two periods wider each side for the smooth
    // one (the same window as instrument left Ra +0.2 % on 12 bits: the
    // speed's part that V and i do not explain is small, and its noise was
    // in both). On the smooth speed, periods where the wheel moved less than
    // half a count a period are left out (`SLOW_COUNTS_PER_PERIOD`).
    const BACK: usize = 8;
    let h = speed_half(rec);
    let g = if h > 0 { accel_gain(rec, w).context("too few periods with the bridges on to find the wheel's acceleration")? } else { 0.0 };
    let fit_with = |h: usize, d: usize, shift_s: f64, a: f64| {
        let speed = smooth_speed(rec, w, h, g, a);
        let (first, last) = if h == 0 { (BACK + d, 1) } else { (h + 3 + d, h + 2) };
        let rows = (first..s.len().saturating_sub(last)).filter_map(move |n| {
            let ok = driven(s, n - first, n + last);
            let moved = (s[n + h].theta_rad[w] - s[n - h - 1].theta_rad[w]).abs();
            let ok = ok && (h == 0 || moved >= SLOW_COUNTS_PER_PERIOD * (2 * h + 1) as f64 * rec.quantum_rad);
            let speed = &speed;
            ok.then(|| {
                let slope = (speed[n + 1] - speed[n - 1]) / (2.0 * t);
                let omega = speed[n] + shift_s * slope;
                let (from, to) = if h == 0 { (n - BACK, n - 3) } else { (n - 3 - h, n + h + 2) };
                let omega_z = (s[to].theta_rad[w] - s[from].theta_rad[w]) / ((to - from) as f64 * t);
                (
                    vec![s[n - 1].current_a[w], s[n - d].voltage_v[w], omega, 1.0],
                    vec![s[n - 1 - d].voltage_v[w], s[n - d].voltage_v[w], omega_z, 1.0],
                    s[n].current_a[w],
                )
            })
        });
        instrumental(4, rows)
    };
    let shift_of = |a: f64| {
        let tau = -t / a.ln();
        0.5 * t - (tau - t * a / (1.0 - a))
    };
    // Two passes: the first's pole gives the centroid's shift and the
    // current's shape within a period (`smooth_speed`).
    let fit_at = |h: usize| -> Option<Fit> {
        let first = fit_with(h, d, 0.0, 0.0)?;
        let a0 = first.theta[0];
        Some(if a0 > 0.0 && a0 < 1.0 { fit_with(h, d, shift_of(a0), a0).unwrap_or(first) } else { first })
    };
    let fit = fit_at(h).context("too few periods with the bridges on to fit the armature equation")?;
    let th = &fit.theta;
    if !(th[0] > 0.0 && th[0] < 1.0 && th[1] > 0.0) {
        bail!("motor {}: the armature fit is not physical (a = {:.4}, β = {:.4}): was the motor driven?", ["R", "L"][w], th[0], th[1]);
    }
    let ra_of = |p: &DVector<f64>| (1.0 - p[0]) / p[1];
    let k_of = |p: &DVector<f64>| -p[2] / p[1];
    let la_of = |p: &DVector<f64>| -(1.0 - p[0]) / p[1] * t / p[0].ln();
    let off_of = |p: &DVector<f64>| p[3] / (1.0 - p[0]);
    // The smooth speed's own error, which no covariance of the fit holds:
    // what the fit moves by when the window is halved (the trade's other
    // side), added in quadrature to each sigma.
    let half = if h > 0 { fit_at(h / 2).filter(|f| f.theta[0] > 0.0 && f.theta[0] < 1.0 && f.theta[1] > 0.0) } else { None };
    let est = |f: &dyn Fn(&DVector<f64>) -> f64| {
        let (v, sigma) = derived(&fit, f);
        let model = half.as_ref().map_or(0.0, |h2| f(&h2.theta) - v);
        Estimate::new(v, sigma.hypot(model))
    };
    let (ra, la, k, off) = (est(&ra_of), est(&la_of), est(&k_of), est(&off_of));
    Ok(Electrical {
        ra_ohm: ra,
        la_h: la,
        k_nm_per_a: k,
        current_offset_a: off,
        delay_periods: d,
        residual_rms_a: fit.rms,
        rows: fit.rows,
        a: fit.theta[0],
    })
}

/// The command-to-bridge delay of a log, periods (0–3): the one whose
/// voltages best explain both motors' currents (one bus carries both
/// motors' commands), by ordinary least squares with a smooth speed
/// (`delay_fit`). Not by the armature fits' own residuals: on a coarse
/// encoder the mean speed over one period carries a count's noise (1.5
/// rad/s on 12 bits), so a fit with the wrong voltage, leaning less on that
/// speed, can leave a smaller residual. Each log has its own: a log whose
/// drives' frames all came a period late has one more than a log where
/// some came on time (`Record::with_command_delay`).
pub(crate) fn command_delay(rec: &Record) -> Option<usize> {
    (0..=3usize)
        .filter_map(|d| Some((d, delay_fit(rec, 0, d)?.rms + delay_fit(rec, 1, d)?.rms)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(d, _)| d)
}

/// Half the window of the smooth speed the delay is chosen with, periods.
const SMOOTH_HALF: usize = 4;

/// The armature equation at delay `d` by ordinary least squares, with the
/// speed over the nine periods about each (its noise a ninth of one
/// period's): only to compare delays.
fn delay_fit(rec: &Record, w: usize, d: usize) -> Option<Fit> {
    let s = &rec.samples;
    let t = rec.period_s;
    let h = SMOOTH_HALF;
    let back = h + 1 + d;
    let rows = (back..s.len().saturating_sub(h)).filter_map(move |n| {
        let ok = driven(s, n - back, n + h);
        ok.then(|| {
            let omega = (s[n + h].theta_rad[w] - s[n - h - 1].theta_rad[w]) / ((2 * h + 1) as f64 * t);
            (vec![s[n - 1].current_a[w], s[n - d].voltage_v[w], omega, 1.0], s[n].current_a[w])
        })
    });
    least_squares(4, rows)
}

/// Periods `from..=to` were all driven (Enable on) and none after `from`
/// follows a lost frame: a window every fit here may read.
fn driven(s: &[Sample], from: usize, to: usize) -> bool {
    (from..=to).all(|m| s[m].enabled && (m == from || s[m].continuous))
}

/// Half the window of the smooth speed regressor, periods
/// (`smooth_speed`). Its quantisation falls as 1/(2h + 1) and what the
/// approximations of the bends leave grows with h: on the 200-chair
/// sweep's 26 twelve-bit chairs, La's sd was 0.5 % at h = 4 and 0.4 % at
/// h = 8 (10 ms steps).
const SPEED_HALF: usize = 8;

/// The smooth speed's rows need the wheel to move at least this many
/// counts a period over the window. Slower, the encoder's rounding stays
/// the same over several periods, so the instrument's window ends share
/// the regressor's: over the 200 chairs of seed 25, Ra came out high
/// (its error +0.39 of its sigma on average, the 99 % interval holding in
/// 96 %); without those rows +0.07 and 99.5 % (at 3 counts, 39 chairs
/// kept too few rows).
const SLOW_COUNTS_PER_PERIOD: f64 = 0.5;

/// One encoder count over one period, rad/s, beyond which the armature fit
/// takes the smooth speed (`SPEED_HALF`): 0.38 rad/s is 14 bits per
/// revolution at 1 kHz, where La over one period's speed was up to 1.9 %
/// off; from 15 bits on (0.19 rad/s) it was within 0.95 %.
const COARSE_COUNT_RAD_S: f64 = 0.3;

/// The half window of a log's speed regressor: `SPEED_HALF` on a coarse
/// encoder, 0 (one period's speed) on a fine one.
fn speed_half(rec: &Record) -> usize {
    if rec.quantum_rad / rec.period_s > COARSE_COUNT_RAD_S { SPEED_HALF } else { 0 }
}

/// Wheel `w`'s mean speed over each period `n`, rad/s (`NaN` where the
/// window leaves the log): the mean over periods n − h ..= n + h, which the
/// encoder's count reaches only at its two ends, with the speed's bends
/// within the window put back from the current. The acceleration in period
/// m is g·ī[m] plus what varies slowly (friction, the current's offset),
/// with ī[m] the current's mean over the period: its exponential approach
/// from i[m−1] to where i[m] shows it heading, for the pole `a` (from the
/// fit's first pass; the ends' mean (i[m−1] + i[m])/2 without one). `p`
/// integrates the first, and the speed is the
/// window's mean plus p's value at n less p's mean over the window, which
/// a slowly varying acceleration leaves unchanged (exact for a constant
/// one). Without it, a voltage step bends the speed inside the window, the
/// window's mean is off by Δα·h·T/4 right where the current steps, and La
/// came out 1.2 % low at h = 4 and 2.2 % at h = 6.
fn smooth_speed(rec: &Record, w: usize, h: usize, g: f64, a: f64) -> Vec<f64> {
    let s = &rec.samples;
    let t = rec.period_s;
    let mut p = vec![0.0; s.len()];
    for m in 1..s.len() {
        let (i0, i1) = (s[m - 1].current_a[w], s[m].current_a[w]);
        let mean_i = if a > 0.0 && a < 1.0 {
            let ss = (i1 - a * i0) / (1.0 - a);
            ss + (i0 - ss) * (-1.0 / a.ln()) * (1.0 - a)
        } else {
            0.5 * (i0 + i1)
        };
        p[m] = p[m - 1] + g * t * mean_i;
    }
    let period_p = |m: usize| 0.5 * (p[m - 1] + p[m]);
    (0..s.len())
        .map(|n| {
            if n < h + 1 || n + h >= s.len() {
                return f64::NAN;
            }
            let mean = (s[n + h].theta_rad[w] - s[n - 1 - h].theta_rad[w]) / ((2 * h + 1) as f64 * t);
            let bends = period_p(n) - (n - h..=n + h).map(period_p).sum::<f64>() / (2 * h + 1) as f64;
            mean + bends
        })
        .collect()
}

/// `g = k / (J + I_w)` of wheel `w`, rad/s² per A: the acceleration the
/// current makes, by least squares with the viscous torque and a constant.
/// Over ±`L` periods about n, the mean speed after n less the mean before
/// is the acceleration weighted by a triangle (`T·(L − |m − ½ − n|)/L` on
/// period m), so both sides are sums the encoder reaches only at three
/// samples. Used only to put the bends back in `smooth_speed`: an error of
/// x % in g leaves x % of them (over the sweep it is within 0.2 %).
fn accel_gain(rec: &Record, w: usize) -> Option<f64> {
    const L: usize = 20;
    let s = &rec.samples;
    let t = rec.period_s;
    let rows = (L + 1..s.len().saturating_sub(L)).filter_map(move |n| {
        let ok = driven(s, n - L - 1, n + L);
        ok.then(|| {
            let y = (s[n + L].theta_rad[w] - 2.0 * s[n].theta_rad[w] + s[n - L].theta_rad[w]) / (L as f64 * t);
            let (mut current, mut speed, mut one) = (0.0, 0.0, 0.0);
            for m in n + 1 - L..=n + L {
                let weight = t * (L as f64 - (m as f64 - 0.5 - n as f64).abs()) / L as f64;
                current += weight * 0.5 * (s[m - 1].current_a[w] + s[m].current_a[w]);
                speed += weight * (s[m].theta_rad[w] - s[m - 1].theta_rad[w]) / t;
                one += weight;
            }
            (vec![current, speed, one], y)
        })
    });
    least_squares(3, rows).map(|f| f.theta[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wheel on blocks driven by current steps every 10 ms (each reached
    /// within a period with the pole `a`), its angle read by a 12-bit
    /// encoder: the record, and the true mean speed over each period.
    fn stepped_wheel(g: f64, b_per_s: f64, a: f64, counts_per_rev: f64) -> (Record, Vec<f64>) {
        const T: f64 = 1e-3;
        const SUB: usize = 200;
        let q = std::f64::consts::TAU / counts_per_rev;
        let tau = -T / a.ln();
        let mut rng = epw_plant::rng::SplitMix64::new(7);
        let (mut i, mut omega, mut theta) = (0.0f64, 2.0f64, 0.0f64);
        let mut target = 3.0;
        let mut samples = Vec::new();
        let mut mean_speed = Vec::new();
        let mut last_theta = 0.0;
        for n in 0..3000 {
            if n % 10 == 0 {
                target = if rng.uniform() < 0.5 { 3.0 } else { -3.0 };
            }
            if n > 0 {
                let dt = T / SUB as f64;
                for _ in 0..SUB {
                    i = target + (i - target) * (-dt / tau).exp();
                    omega += (g * i - b_per_s * omega) * dt;
                    theta += omega * dt;
                }
            }
            mean_speed.push((theta - last_theta) / T);
            last_theta = theta;
            samples.push(Sample {
                t_s: n as f64 * T,
                theta_rad: [(theta / q).floor() * q; 2],
                current_a: [i; 2],
                voltage_v: [0.0; 2],
                enabled: true,
                release_brake: true,
                pitch_rad: 0.0,
                continuous: n > 0,
            });
        }
        let rec = Record { stage: Stage::Blocks, path: PathBuf::new(), samples, period_s: T, rejected: 0, quantum_rad: q };
        (rec, mean_speed)
    }

    /// The smooth speed follows the bends a current step puts in the speed
    /// (where the plain mean over the window is off by up to Δα·h·T/4),
    /// with a seventeenth of the one-period speed's quantisation; the gain
    /// it takes them from is the wheel's `k / (J + I_w)`.
    #[test]
    fn the_smooth_speed_keeps_the_bends_of_current_steps_and_drops_a_coarse_encoders_count() {
        let (g, b, a) = (2.9 / 0.7, 1.8, 0.27);
        let errors = |rec: &Record, truth: &[f64], speed: &[f64]| -> (f64, f64) {
            let e: Vec<f64> = (20..rec.samples.len() - 20).map(|n| speed[n] - truth[n]).collect();
            (e.iter().fold(0.0f64, |m, x| m.max(x.abs())), (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt())
        };
        // The bends, on an encoder of 30 bits.
        let (rec, truth) = stepped_wheel(g, b, a, 2f64.powi(30));
        let found = accel_gain(&rec, 0).unwrap();
        assert!((found / g - 1.0).abs() < 0.002, "g {found} against {g}");
        let (plain, _) = errors(&rec, &truth, &smooth_speed(&rec, 0, SPEED_HALF, 0.0, a));
        let (smooth, _) = errors(&rec, &truth, &smooth_speed(&rec, 0, SPEED_HALF, found, a));
        // Δα = 6 A · g ≈ 25 rad/s²; two steps may fall in one window.
        assert!(plain > 0.03, "the plain mean's bends: {plain} rad/s");
        assert!(smooth < 0.05 * plain, "the smooth speed's bends: {smooth} rad/s, the plain mean's {plain}");
        // The count, on 12 bits (1.53 rad/s over one period).
        let (rec, truth) = stepped_wheel(g, b, a, 4096.0);
        let found = accel_gain(&rec, 0).unwrap();
        assert!((found / g - 1.0).abs() < 0.01, "g {found} against {g} on 12 bits");
        let (_, one_period) = errors(&rec, &truth, &smooth_speed(&rec, 0, 0, found, a));
        let (_, smooth) = errors(&rec, &truth, &smooth_speed(&rec, 0, SPEED_HALF, found, a));
        assert!(one_period > 0.4, "the one-period speed's rounding: {one_period} rad/s RMS");
        assert!(smooth < one_period / 12.0, "the smooth speed: {smooth} rad/s RMS, one period's {one_period}");
    }
}
