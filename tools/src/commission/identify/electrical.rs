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

/// The electrical fit of motor `w` (0 = R, 1 = L).
pub(crate) fn electrical(rec: &Record, w: usize) -> Result<Electrical> {
    let t = rec.period_s;
    let s = &rec.samples;
    // The speed the armature sees over a period is weighted towards its
    // end by the current's own decay: its centroid is `shift` after the
    // period's middle (0.175 ms for a 0.43 ms time constant), where the
    // encoder's mean speed is. A wheel accelerating at 5 rad/s² makes that
    // a 0.1 % error in Ra: the regressor is the mean speed moved by `shift`
    // along the speed's slope, with the shift from a first pass.
    // Instruments: the voltage that made i[n−1] (for the noisy i[n−1]) and
    // the speed over periods n−8..n−3 (for the speed, whose encoder samples
    // it shares none of).
    const BACK: usize = 8;
    let fit_with = |d: usize, shift_s: f64| {
        let rows = (BACK + d..s.len() - 1).filter_map(move |n| {
            let ok = (n - BACK - d..=n + 1).all(|m| s[m].enabled && (m == n - BACK - d || s[m].continuous));
            ok.then(|| {
                let mean = |m: usize| (s[m].theta_rad[w] - s[m - 1].theta_rad[w]) / t;
                let slope = (mean(n + 1) - mean(n - 1)) / (2.0 * t);
                let omega = mean(n) + shift_s * slope;
                let omega_z = (s[n - 3].theta_rad[w] - s[n - BACK].theta_rad[w]) / ((BACK - 3) as f64 * t);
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
    // The delay: the one whose voltage best explains each period's
    // current, by ordinary least squares with a smooth speed (the mean
    // over nine periods about this one). Not by the fits' own residuals:
    // on a coarse encoder the mean speed over one period carries a count's
    // noise (1.5 rad/s on 12 bits), so a fit with the wrong voltage, that
    // leans less on that speed, can leave a smaller residual.
    let d = (0..=3usize)
        .filter_map(|d| delay_fit(rec, w, d).map(|f| (d, f.rms)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(d, _)| d)
        .context("too few periods with the bridges on to fit the armature equation")?;
    let first = fit_with(d, 0.0).context("too few periods with the bridges on to fit the armature equation")?;
    let a0 = first.theta[0];
    let fit = if a0 > 0.0 && a0 < 1.0 { fit_with(d, shift_of(a0)).unwrap_or(first) } else { first };
    let th = &fit.theta;
    if !(th[0] > 0.0 && th[0] < 1.0 && th[1] > 0.0) {
        bail!("motor {}: the armature fit is not physical (a = {:.4}, β = {:.4}): was the motor driven?", ["R", "L"][w], th[0], th[1]);
    }
    let (ra, ra_s) = derived(&fit, |p| (1.0 - p[0]) / p[1]);
    let (k, k_s) = derived(&fit, |p| -p[2] / p[1]);
    let (la, la_s) = derived(&fit, |p| -(1.0 - p[0]) / p[1] * t / p[0].ln());
    let (off, off_s) = derived(&fit, |p| p[3] / (1.0 - p[0]));
    Ok(Electrical {
        ra_ohm: Estimate::new(ra, ra_s),
        la_h: Estimate::new(la, la_s),
        k_nm_per_a: Estimate::new(k, k_s),
        current_offset_a: Estimate::new(off, off_s),
        delay_periods: d,
        residual_rms_a: fit.rms,
        rows: fit.rows,
        a: fit.theta[0],
    })
}

/// The command-to-bridge delay of a log, periods (0–3): the one whose
/// voltages best explain both motors' currents (`delay_fit`). Each log has
/// its own: a log whose drives' frames all came a period late has one
/// more than a log where some came on time (`Record::with_command_delay`).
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
        let ok = (n - back..=n + h).all(|m| s[m].enabled && (m == n - back || s[m].continuous));
        ok.then(|| {
            let omega = (s[n + h].theta_rad[w] - s[n - h - 1].theta_rad[w]) / ((2 * h + 1) as f64 * t);
            (vec![s[n - 1].current_a[w], s[n - d].voltage_v[w], omega, 1.0], s[n].current_a[w])
        })
    });
    least_squares(4, rows)
}
