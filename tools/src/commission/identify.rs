//! `epw identify`: a chair's parameters from its commissioning logs, by
//! least squares (nalgebra), each with a 99 % confidence interval
//! (docs/commissioning.md has the method and its proof on an emulated
//! chair that is not Table 1).
//!
//! - **Electrical** (each motor, from its on-blocks log): the armature
//!   equation `La di/dt = u − Ra i − k ω` discretised exactly for a voltage
//!   held over each period, `i[n] = a i[n−1] + β u[n] + γ ω̄[n] + c` with
//!   `ω̄[n]` the encoder's mean speed over the period; then
//!   `Ra = (1−a)/β`, `k = −γ/β`, `La = −Ra T / ln a`, and the current
//!   sensor's offset `c/(1−a)`. The command-to-bridge delay is found, in
//!   whole periods (0–3), as the one with the least residual.
//! - **Mechanical** (each wheel on blocks, then the chassis on the floor):
//!   the torque balance through one low-pass filter `λ²/(s+λ)²` applied to
//!   every signal (so no signal is differentiated raw):
//!   on blocks `k i = (J+I_w) ω̇ + (B+μv) ω + τ₀ sgn ω`; on the floor the
//!   two wheels' Eq. 17–18 with the chassis' `m` and `I` and the Coulomb
//!   rolling torque `τc = r/2 μc m g`, gravity from the inclinometer.
//!
//! What the data cannot separate is reported as such: `J` and `I_w` (only
//! their sum moves a wheel), `B` and `μv` (only their sum brakes it).

use super::Stage;
use anyhow::{Context, Result, bail};
use can_proto::defs;
use can_proto::{Message, MotorFeedback, VoltageCommand};
use epw_model::Params;
use nalgebra::{DMatrix, DVector};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The confidence level of every interval, and its normal quantile.
pub const CONFIDENCE: f64 = 0.99;
const Z: f64 = 2.5758;

/// One feedback period of a log: both drives' samples and what was
/// commanded over the period that ended with them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// The right drive's frame's log time, s.
    pub t_s: f64,
    /// Unwrapped wheel angles `[R, L]`, rad.
    pub theta_rad: [f64; 2],
    /// Measured currents `[R, L]`, A.
    pub current_a: [f64; 2],
    /// The command in effect over the period `[R, L]`, V (the last
    /// VoltageCommand before the frames).
    pub voltage_v: [f64; 2],
    /// That command had Enable.
    pub enabled: bool,
    /// That command released the brakes.
    pub release_brake: bool,
    /// The last inclinometer pitch, rad.
    pub pitch_rad: f64,
    /// This sample follows the previous one with no frame lost.
    pub continuous: bool,
}

/// A commissioning log, decoded.
#[derive(Debug, Clone)]
pub struct Record {
    /// Which stage it is.
    pub stage: Stage,
    /// Where it came from.
    pub path: PathBuf,
    /// One per feedback period.
    pub samples: Vec<Sample>,
    /// The feedback period, s (the median interval of the right drive's frames).
    pub period_s: f64,
    /// Frames refused (CRC, length, range).
    pub rejected: u64,
}

/// Reads a candump log of a commissioning run.
pub fn read_log(path: &Path, stage: Stage, counts_per_rev: u32) -> Result<Record> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let rad_per_count = std::f64::consts::TAU / counts_per_rev as f64;
    let mut samples = Vec::new();
    let mut cmd: Option<VoltageCommand> = None;
    let mut pitch = 0.0;
    let mut pending_r: Option<(f64, MotorFeedback, bool)> = None;
    let mut last: [Option<(u32, u8)>; 2] = [None, None];
    let mut theta = [0.0f64; 2];
    let mut rejected = 0u64;
    let mut intervals = Vec::new();
    let mut last_t_r: Option<f64> = None;
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let l = can_proto::log::parse_line(line).map_err(|e| anyhow::anyhow!("{}:{}: {e:?}", path.display(), n + 1))?;
        let Some(frame) = l.frame.to_frame() else { continue };
        let t = l.timestamp_s.unwrap_or(n as f64);
        if defs::by_id(frame.id).is_none() {
            continue;
        }
        match Message::decode(&frame) {
            Ok(Message::VoltageCommand(v)) => cmd = Some(v),
            Ok(Message::Inclinometer(i)) => pitch = i.pitch_rad,
            Ok(Message::MotorFeedback(fb)) => {
                let w = fb.side.index();
                let cont;
                if let Some((c, k)) = last[w] {
                    let delta = fb.position_counts.wrapping_sub(c) as i32;
                    theta[w] += delta as f64 * rad_per_count;
                    cont = can_proto::e2e::counter_step(k, fb.counter) == 1;
                } else {
                    theta[w] = fb.position_counts as f64 * rad_per_count;
                    cont = false;
                }
                last[w] = Some((fb.position_counts, fb.counter));
                if w == 0 {
                    if let Some(t0) = last_t_r {
                        intervals.push(t - t0);
                    }
                    last_t_r = Some(t);
                    // An R frame whose L never came is dropped with its pair.
                    pending_r = Some((t, fb, cont));
                } else if let Some((tr, r, cont_r)) = pending_r.take() {
                    let (enabled, release_brake, voltage_v) =
                        cmd.map_or((false, false, [0.0; 2]), |c| (c.enable, c.release_brake, c.voltage_v));
                    samples.push(Sample {
                        t_s: tr,
                        theta_rad: theta,
                        current_a: [r.current_a, fb.current_a],
                        voltage_v: if enabled { voltage_v } else { [0.0; 2] },
                        enabled,
                        release_brake,
                        pitch_rad: pitch,
                        continuous: cont && cont_r && !samples.is_empty(),
                    });
                } else {
                    // L without its R: the next sample starts a new run.
                    last[0] = None;
                }
            }
            Ok(_) => {}
            Err(_) => rejected += 1,
        }
    }
    if samples.len() < 1000 {
        bail!("{}: {} feedback periods; a commissioning log has thousands (is it one?)", path.display(), samples.len());
    }
    intervals.sort_by(f64::total_cmp);
    let period_s = (intervals[intervals.len() / 2] * 1e6).round() * 1e-6;
    if period_s.is_nan() || period_s <= 0.0 {
        bail!("{}: the feedback frames have no usable timestamps", path.display());
    }
    Ok(Record { stage, path: path.to_path_buf(), samples, period_s, rejected })
}

/// One identified quantity.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Half the width of its 99 % interval.
    pub half_width: f64,
}

impl Estimate {
    fn new(value: f64, sigma: f64) -> Estimate {
        Estimate { value, half_width: Z * sigma }
    }

    /// Whether `x` is inside the interval.
    pub fn contains(&self, x: f64) -> bool {
        (x - self.value).abs() <= self.half_width
    }

    fn sigma(&self) -> f64 {
        self.half_width / Z
    }
}

/// A least-squares fit: its parameters, their covariance and residual.
#[derive(Debug, Clone)]
struct Fit {
    theta: DVector<f64>,
    cov: DMatrix<f64>,
    rms: f64,
    /// The fraction of the output's variance the fit explains.
    r2: f64,
    rows: usize,
}

/// Ordinary least squares over rows `(x, y)`.
fn least_squares(p: usize, rows: impl Iterator<Item = (Vec<f64>, f64)>) -> Option<Fit> {
    let mut xtx = DMatrix::<f64>::zeros(p, p);
    let mut xty = DVector::<f64>::zeros(p);
    let (mut n, mut sy, mut syy) = (0usize, 0.0, 0.0);
    let mut kept: Vec<(Vec<f64>, f64)> = Vec::new();
    for (x, y) in rows {
        for i in 0..p {
            xty[i] += x[i] * y;
            for j in 0..p {
                xtx[(i, j)] += x[i] * x[j];
            }
        }
        n += 1;
        sy += y;
        syy += y * y;
        kept.push((x, y));
    }
    if n <= p + 10 {
        return None;
    }
    // Scale the columns before inverting (their units differ by orders of magnitude).
    let scale = DVector::from_iterator(p, (0..p).map(|i| xtx[(i, i)].sqrt().max(1e-300)));
    let scaled = DMatrix::from_fn(p, p, |i, j| xtx[(i, j)] / (scale[i] * scale[j]));
    let inv = scaled.try_inverse()?;
    let inv = DMatrix::from_fn(p, p, |i, j| inv[(i, j)] / (scale[i] * scale[j]));
    let theta = &inv * &xty;
    let e: Vec<f64> = kept.iter().map(|(x, y)| y - (0..p).map(|i| x[i] * theta[i]).sum::<f64>()).collect();
    let rss: f64 = e.iter().map(|v| v * v).sum();
    let s2 = rss / (n - p) as f64;
    let var_y = syy / n as f64 - (sy / n as f64).powi(2);
    let cov = inv * s2;
    Some(Fit { cov, theta, rms: s2.sqrt(), r2: 1.0 - rss / n as f64 / var_y.max(1e-300), rows: n })
}

/// Instrumental variables over rows `(x, z, y)`: `θ = (ZᵀX)⁻¹ Zᵀy`, for
/// regressors measured with noise (the current, the encoder's speed) with
/// instruments uncorrelated with it (earlier voltages and speeds); its
/// covariance `s² (ZᵀX)⁻¹ ZᵀZ (XᵀZ)⁻¹`.
fn instrumental(p: usize, rows: impl Iterator<Item = (Vec<f64>, Vec<f64>, f64)>) -> Option<Fit> {
    let mut zx = DMatrix::<f64>::zeros(p, p);
    let mut zz = DMatrix::<f64>::zeros(p, p);
    let mut zy = DVector::<f64>::zeros(p);
    let mut kept = Vec::new();
    let (mut sy, mut syy) = (0.0, 0.0);
    for (x, z, y) in rows {
        for i in 0..p {
            zy[i] += z[i] * y;
            for j in 0..p {
                zx[(i, j)] += z[i] * x[j];
                zz[(i, j)] += z[i] * z[j];
            }
        }
        sy += y;
        syy += y * y;
        kept.push((x, y));
    }
    let n = kept.len();
    if n <= p + 10 {
        return None;
    }
    let scale = DVector::from_iterator(p, (0..p).map(|i| zz[(i, i)].sqrt().max(1e-300)));
    let zx_s = DMatrix::from_fn(p, p, |i, j| zx[(i, j)] / scale[i]);
    let inv = zx_s.try_inverse()?;
    let inv = DMatrix::from_fn(p, p, |i, j| inv[(i, j)] / scale[j]);
    let theta = &inv * &zy;
    let rss: f64 = kept.iter().map(|(x, y)| (y - (0..p).map(|i| x[i] * theta[i]).sum::<f64>()).powi(2)).sum();
    let s2 = rss / (n - p) as f64;
    let cov = &inv * &zz * inv.transpose() * s2;
    let var_y = syy / n as f64 - (sy / n as f64).powi(2);
    Some(Fit { theta, cov, rms: s2.sqrt(), r2: 1.0 - rss / n as f64 / var_y.max(1e-300), rows: n })
}

/// A function of a fit's parameters with its standard deviation (delta
/// method, central differences).
fn derived(fit: &Fit, f: impl Fn(&DVector<f64>) -> f64) -> (f64, f64) {
    let v = f(&fit.theta);
    let p = fit.theta.len();
    let mut g = DVector::<f64>::zeros(p);
    for i in 0..p {
        let h = 1e-6 * fit.theta[i].abs().max(1e-9);
        let mut a = fit.theta.clone();
        let mut b = fit.theta.clone();
        a[i] += h;
        b[i] -= h;
        g[i] = (f(&a) - f(&b)) / (2.0 * h);
    }
    let var = (g.transpose() * &fit.cov * &g)[(0, 0)];
    (v, var.max(0.0).sqrt())
}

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
fn electrical(rec: &Record, w: usize) -> Result<Electrical> {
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
    let (d, first) = (0..=3)
        .filter_map(|d| fit_with(d, 0.0).map(|f| (d, f)))
        .min_by(|a, b| a.1.rms.total_cmp(&b.1.rms))
        .context("too few periods with the bridges on to fit the armature equation")?;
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

/// A second-order section `b(z⁻¹)/a(z⁻¹)`, direct form I.
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
}

impl Biquad {
    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1] - self.a[0] * self.y[0] - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// `λ²/(s+λ)²` times `1`, `s`, `s²` (order 0, 1, 2), discretised by the
/// bilinear transform at period `t`: the three share their poles, so the
/// filtered torque balance holds as the continuous one does.
fn filter(order: usize, lambda: f64, t: f64) -> Biquad {
    let c = 2.0 / t;
    let (a, b) = (c + lambda, c - lambda);
    let a2 = a * a;
    let num: [f64; 3] = match order {
        0 => [1.0, 2.0, 1.0],
        1 => [c, 0.0, -c],
        _ => [c * c, -2.0 * c * c, c * c],
    };
    let l2 = lambda * lambda;
    Biquad { b: num.map(|n| n * l2 / a2), a: [-2.0 * a * b / a2, b * b / a2], x: [0.0; 2], y: [0.0; 2] }
}

/// The filter's corner, rad/s, and how long its start-up is discarded, s.
const LAMBDA_RAD_S: f64 = 20.0;
const WARMUP_S: f64 = 0.4;

/// The filtered signals of one record: per sample, per wheel,
/// `(G0 i, G1 θ, G2 θ, G0 sgn ω)`, and `G0 sin(pitch)`, with whether the
/// sample may be used (brakes open, continuous, past the warm-up).
struct Filtered {
    wheel: Vec<[[f64; 4]; 2]>,
    sin_pitch: Vec<f64>,
    usable: Vec<bool>,
}

/// Below this speed a wheel may stick (Coulomb friction holds it, and its
/// torque is whatever balances, not `τ sgn ω`): samples whose filter
/// memory saw either wheel this slow are not fitted, rad/s.
const MOVING_RAD_S: f64 = 0.05;
/// Half-width of the centred difference that gives the speed for the
/// friction's sign, samples (offline: the log's future is known).
const SIGN_HALF_WIDTH: usize = 5;

/// The armature equations the mechanical fits take as known, per motor:
/// `(Ra, La, k, current offset)`.
type Armatures = [(f64, f64, f64, f64); 2];

fn armatures(el: &[Electrical]) -> Armatures {
    [0, 1].map(|w| (el[w].ra_ohm.value, el[w].la_h.value, el[w].k_nm_per_a.value, el[w].current_offset_a.value))
}

/// The mean current over period `n` (ending at sample `n`) from the
/// armature equation integrated over it, `(u T − k Δθ − La Δi) / (Ra T)`:
/// exact for the held voltage, where the samples alias the armature's
/// transient (its time constant can be under a period: a torque impulse
/// error of up to 0.4 % of each voltage step's, measured); the measured
/// current where the bridge was off (its voltage unknown).
fn mean_current(s: &[Sample], n: usize, w: usize, arm: (f64, f64, f64, f64), t: f64) -> f64 {
    let (ra, la, k, off) = arm;
    if n == 0 || !s[n].continuous || !s[n].enabled {
        return s[n].current_a[w] - off;
    }
    (s[n].voltage_v[w] * t - k * (s[n].theta_rad[w] - s[n - 1].theta_rad[w]) - la * (s[n].current_a[w] - s[n - 1].current_a[w])) / (ra * t)
}

fn filtered(rec: &Record, arm: Armatures, eps_rad_s: f64) -> Filtered {
    let t = rec.period_s;
    let new = || [[filter(0, LAMBDA_RAD_S, t), filter(1, LAMBDA_RAD_S, t), filter(2, LAMBDA_RAD_S, t), filter(0, LAMBDA_RAD_S, t)]; 2];
    let mut f = new();
    let mut fp = filter(0, LAMBDA_RAD_S, t);
    let mut good_s = 0.0f64;
    let mut out = Filtered { wheel: Vec::with_capacity(rec.samples.len()), sin_pitch: Vec::new(), usable: Vec::new() };
    let s = &rec.samples;
    let h = SIGN_HALF_WIDTH;
    let mut run_start = 0;
    for n in 0..s.len() {
        if !s[n].continuous {
            f = new();
            fp = filter(0, LAMBDA_RAD_S, t);
            good_s = 0.0;
            run_start = n;
        }
        // The centred speed, within this run.
        let run_end = (n..s.len()).take(h + 1).take_while(|&m| m == n || s[m].continuous).last().unwrap_or(n);
        let (a, b) = (n.saturating_sub(h).max(run_start), run_end);
        let omega_c = |w: usize| if b > a { (s[b].theta_rad[w] - s[a].theta_rad[w]) / ((b - a) as f64 * t) } else { 0.0 };
        let omega = [omega_c(0), omega_c(1)];
        let moving = omega.iter().all(|w| w.abs() > MOVING_RAD_S);
        good_s = if s[n].enabled && s[n].release_brake && moving { good_s + t } else { 0.0 };
        let mut row = [[0.0; 4]; 2];
        for w in 0..2 {
            // θ relative to the log's first sample (the filters start at rest).
            row[w] = [
                // The current at sample n: the mean over the two periods about it.
                f[w][0].step(if n + 1 < s.len() && s[n + 1].continuous {
                    0.5 * (mean_current(s, n, w, arm[w], t) + mean_current(s, n + 1, w, arm[w], t))
                } else {
                    s[n].current_a[w] - arm[w].3
                }),
                f[w][1].step(s[n].theta_rad[w] - s[0].theta_rad[w]),
                f[w][2].step(s[n].theta_rad[w] - s[0].theta_rad[w]),
                f[w][3].step(epw_model::friction_sign(omega[w], eps_rad_s)),
            ];
        }
        out.sin_pitch.push(fp.step(s[n].pitch_rad.sin()));
        out.wheel.push(row);
        out.usable.push(good_s > WARMUP_S);
    }
    out
}

/// One wheel on blocks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Wheel {
    /// `J + I_w`, the inertia a motor turns on blocks, kg·m².
    pub inertia_kg_m2: Estimate,
    /// `B + μv`, N·m·s/rad.
    pub viscous_nm_s_per_rad: Estimate,
    /// A Coulomb torque in the gearbox, N·m (the model has none: expect 0).
    pub coulomb_nm: Estimate,
    /// The fit's RMS error, N·m.
    pub residual_rms_nm: f64,
    /// The fraction of the torque's variance explained.
    pub r2: f64,
}

fn blocks_fit(fl: &Filtered, w: usize, k: f64) -> Option<Fit> {
    let rows = (0..fl.wheel.len()).filter(|&n| fl.usable[n]).map(|n| {
        let [gi, g1, g2, gs] = fl.wheel[n][w];
        (vec![g2, g1, gs], k * gi)
    });
    least_squares(3, rows)
}

/// The chassis on the floor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Chassis {
    /// Total mass `m`, kg.
    pub mass_kg: Estimate,
    /// Yaw inertia `I` about P0, kg·m².
    pub yaw_inertia_kg_m2: Estimate,
    /// Coulomb rolling torque per wheel `τc = r/2 μc m g`, N·m.
    pub coulomb_nm: Estimate,
    /// `μc`.
    pub mu_coulomb: Estimate,
    /// The fit's RMS error, N·m.
    pub residual_rms_nm: f64,
    /// The fraction of the torque's variance explained.
    pub r2: f64,
}

/// Known quantities the floor fit takes from the blocks fits.
#[derive(Debug, Clone, Copy)]
struct FloorKnown {
    k: f64,
    inertia: f64,
    viscous: f64,
    arm: Armatures,
}

fn floor_fit(rec: &Record, p: &Params, kn: FloorKnown) -> Option<Fit> {
    let fl = filtered(rec, kn.arm, p.coulomb_eps_rad_s);
    let r = p.wheel_radius_m;
    let r2_4 = r * r / 4.0;
    let d2 = p.half_track_m().powi(2);
    let g = p.gravity_m_s2;
    let rows = (0..fl.wheel.len()).filter(|&n| fl.usable[n]).flat_map(move |n| {
        let [wr, wl] = fl.wheel[n];
        let sp = fl.sin_pitch[n];
        let y = |x: [f64; 4]| kn.k * x[0] - kn.inertia * x[2] - kn.viscous * x[1];
        let lin = r2_4 * (wr[2] + wl[2]) + 0.5 * r * g * sp;
        [(vec![lin, r2_4 * (wr[2] - wl[2]) / d2, wr[3]], y(wr)), (vec![lin, r2_4 * (wl[2] - wr[2]) / d2, wl[3]], y(wl))]
    });
    least_squares(3, rows)
}

/// The measurement noise the fits' regressors carry: the encoder's
/// quantum (rad) and the current's noise (A, from the armature fit's
/// residual: `e[n] − a e[n−1]` has `√(1+a²)` times the noise).
#[derive(Debug, Clone, Copy)]
struct Noise {
    quantum_rad: f64,
    current_a: [f64; 2],
}

/// A copy of `rec` with as much noise again: each angle dithered by a
/// uniform quantum, each current by its noise. Fitting it shows how the
/// noise moves a fit (errors in variables: a filtered regressor carries
/// the encoder's quantisation and the regression shrinks towards zero);
/// SIMEX (Cook and Stefanski 1994) extrapolates from the two back to no
/// noise.
fn with_noise_again(rec: &Record, noise: Noise, seed: u64) -> Record {
    let mut rng = epw_plant::rng::SplitMix64::new(seed);
    let mut r = rec.clone();
    for s in &mut r.samples {
        for w in 0..2 {
            s.theta_rad[w] += noise.quantum_rad * (rng.uniform() - 0.5);
            s.current_a[w] += noise.current_a[w] * rng.gaussian();
        }
    }
    r
}

/// Draws of the noise SIMEX averages over.
const SIMEX_DRAWS: u64 = 4;

/// A fit corrected for its regressors' noise by SIMEX: `2 θ − mean θ*`
/// over copies with the noise doubled; the correction's own spread goes
/// into the covariance, and so does half the correction (how far the
/// extrapolation is trusted).
fn simex(rec: &Record, noise: Noise, fit: impl Fn(&Record) -> Option<Fit>) -> Option<Fit> {
    let base = fit(rec)?;
    let p = base.theta.len();
    let draws: Vec<DVector<f64>> =
        (0..SIMEX_DRAWS).filter_map(|k| fit(&with_noise_again(rec, noise, 0x5EED + k)).map(|f| f.theta)).collect();
    if draws.is_empty() {
        return Some(base);
    }
    let n = draws.len() as f64;
    let mean = draws.iter().fold(DVector::zeros(p), |a, d| a + d) / n;
    let mut out = base.clone();
    out.theta = &base.theta * 2.0 - &mean;
    for i in 0..p {
        let spread = draws.iter().map(|d| (d[i] - mean[i]).powi(2)).sum::<f64>() / (n - 1.0).max(1.0) / n;
        out.cov[(i, i)] += spread + (0.5 * (base.theta[i] - mean[i])).powi(2);
    }
    Some(out)
}

/// Everything identified.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Identified {
    /// Each motor's armature equation `[R, L]`.
    pub electrical: Vec<Electrical>,
    /// The two motors combined.
    pub ra_ohm: Estimate,
    /// The two motors combined.
    pub la_h: Estimate,
    /// The two motors combined.
    pub k_nm_per_a: Estimate,
    /// Each wheel on blocks `[R, L]`.
    pub wheels: Vec<Wheel>,
    /// Combined `J + I_w`.
    pub inertia_kg_m2: Estimate,
    /// Combined `B + μv`.
    pub viscous_nm_s_per_rad: Estimate,
    /// The chassis, when a floor log was given.
    pub chassis: Option<Chassis>,
    /// The parameters to use: the base's, with what was identified.
    #[serde(skip)]
    pub params: Params,
    /// The logs.
    pub logs: Vec<String>,
}

/// Two motors' estimates as one: their mean, its interval wide enough to
/// cover both the statistics and the difference between them.
fn combine(a: Estimate, b: Estimate) -> Estimate {
    let mean = 0.5 * (a.value + b.value);
    let stat = 0.5 * (a.sigma().powi(2) + b.sigma().powi(2)).sqrt();
    Estimate { value: mean, half_width: (Z * stat).max(0.5 * (a.value - b.value).abs() + Z * stat.min(a.sigma().min(b.sigma()))) }
}

/// Identifies from the logs: at least one on blocks; the chassis too when
/// a floor log is given. `base` supplies what is not identified (the
/// wheels' geometry, the CLF's design constant, the battery).
pub fn identify(blocks: &[Record], floor: &[Record], base: &Params, counts_per_rev: u32) -> Result<Identified> {
    let Some(b) = blocks.first() else { bail!("identify needs an on-blocks log (epw commission --stage blocks)") };
    if blocks.len() > 1 || floor.len() > 1 {
        bail!("one log per stage (the first of each is fitted; join repeated runs into one file with cat)");
    }
    let el: Vec<Electrical> = (0..2).map(|w| electrical(b, w)).collect::<Result<_>>()?;
    let ra = combine(el[0].ra_ohm, el[1].ra_ohm);
    let la = combine(el[0].la_h, el[1].la_h);
    let k = combine(el[0].k_nm_per_a, el[1].k_nm_per_a);
    let arm = armatures(&el);
    let fl = filtered(b, arm, base.coulomb_eps_rad_s);
    let noise = Noise {
        quantum_rad: std::f64::consts::TAU / counts_per_rev as f64,
        current_a: [0, 1].map(|w| el[w].residual_rms_a / (1.0 + el[w].a.powi(2)).sqrt()),
    };
    let mut wheels = Vec::new();
    for w in 0..2 {
        let kw = el[w].k_nm_per_a;
        let fit = simex(b, noise, |r| blocks_fit(&filtered(r, arm, base.coulomb_eps_rad_s), w, kw.value))
            .with_context(|| format!("wheel {}: too few periods on blocks with the brakes open", ["R", "L"][w]))?;
        // What the fit takes as known (this motor's Ra, La, k and current
        // offset) moves it: each by its sigma, added in quadrature.
        let mut extra = [0.0f64; 3];
        let e = &el[w];
        for (j, d) in [e.ra_ohm.sigma(), e.la_h.sigma(), e.k_nm_per_a.sigma(), e.current_offset_a.sigma()].into_iter().enumerate() {
            let mut a2 = arm;
            let x = &mut a2[w];
            match j {
                0 => x.0 += d,
                1 => x.1 += d,
                2 => x.2 += d,
                _ => x.3 += d,
            }
            let fl2 = filtered(b, a2, base.coulomb_eps_rad_s);
            if let (Some(g), Some(g0)) = (blocks_fit(&fl2, w, a2[w].2), blocks_fit(&fl, w, kw.value)) {
                for i in 0..3 {
                    extra[i] += (g.theta[i] - g0.theta[i]).powi(2);
                }
            }
        }
        let est = |i: usize| Estimate::new(fit.theta[i], (fit.cov[(i, i)] + extra[i]).sqrt());
        wheels.push(Wheel {
            inertia_kg_m2: est(0),
            viscous_nm_s_per_rad: est(1),
            coulomb_nm: est(2),
            residual_rms_nm: fit.rms,
            r2: fit.r2,
        });
    }
    let inertia = combine(wheels[0].inertia_kg_m2, wheels[1].inertia_kg_m2);
    let viscous = combine(wheels[0].viscous_nm_s_per_rad, wheels[1].viscous_nm_s_per_rad);
    let mut params = *base;
    params.ra_ohm = ra.value;
    params.la_h = la.value;
    params.k_nm_per_a = k.value;
    // Only J + I_w and B + μv are seen: the base's I_w and μv are kept
    // and J and B take the rest (docs/commissioning.md).
    if inertia.value > base.wheel_inertia_kg_m2 {
        params.j_kg_m2 = inertia.value - base.wheel_inertia_kg_m2;
    } else {
        params.j_kg_m2 = inertia.value;
        params.wheel_inertia_kg_m2 = 0.0;
    }
    if viscous.value >= base.mu_viscous_nm_s_per_rad {
        params.b_nm_s_per_rad = viscous.value - base.mu_viscous_nm_s_per_rad;
    } else {
        params.b_nm_s_per_rad = viscous.value.max(0.0);
        params.mu_viscous_nm_s_per_rad = 0.0;
    }
    let chassis = match floor.first() {
        None => None,
        Some(f) => {
            let kn = FloorKnown { k: k.value, inertia: inertia.value, viscous: viscous.value, arm };
            let fit = simex(f, noise, |r| floor_fit(r, base, kn)).context("too few periods on the floor with the brakes open")?;
            let plain = floor_fit(f, base, kn).context("too few periods on the floor with the brakes open")?;
            // What the floor fit takes as known moves it: each by its sigma.
            let mut extra = [0.0f64; 3];
            for (i, kn2) in [
                FloorKnown { k: k.value + k.sigma(), ..kn },
                FloorKnown { inertia: inertia.value + inertia.sigma(), ..kn },
                FloorKnown { viscous: viscous.value + viscous.sigma(), ..kn },
            ]
            .into_iter()
            .enumerate()
            {
                let _ = i;
                if let Some(g) = floor_fit(f, base, kn2) {
                    for j in 0..3 {
                        extra[j] += (g.theta[j] - plain.theta[j]).powi(2);
                    }
                }
            }
            let est = |i: usize| Estimate::new(fit.theta[i], (fit.cov[(i, i)] + extra[i]).sqrt());
            let m = est(0);
            let i_yaw = est(1);
            let tc = est(2);
            let denom = 0.5 * base.wheel_radius_m * m.value * base.gravity_m_s2;
            let mu = Estimate {
                value: tc.value / denom,
                half_width: (tc.value / denom).abs() * ((tc.sigma() / tc.value).powi(2) + (m.sigma() / m.value).powi(2)).sqrt() * Z,
            };
            params.mass_kg = m.value;
            params.yaw_inertia_kg_m2 = i_yaw.value;
            params.mu_coulomb = mu.value.max(0.0);
            Some(Chassis { mass_kg: m, yaw_inertia_kg_m2: i_yaw, coulomb_nm: tc, mu_coulomb: mu, residual_rms_nm: fit.rms, r2: fit.r2 })
        }
    };
    params.validate().map_err(|e| anyhow::anyhow!("the identified parameters are not valid: {e}"))?;
    let logs = blocks.iter().chain(floor).map(|r| r.path.display().to_string()).collect();
    Ok(Identified {
        electrical: el,
        ra_ohm: ra,
        la_h: la,
        k_nm_per_a: k,
        wheels,
        inertia_kg_m2: inertia,
        viscous_nm_s_per_rad: viscous,
        chassis,
        params,
        logs,
    })
}

fn pm(e: &Estimate) -> String {
    format!("{:.6} ± {:.6}", e.value, e.half_width)
}

/// The commented `[params]` file `epwd check-config` accepts.
pub fn params_toml(id: &Identified) -> String {
    let p = &id.params;
    let mut s = String::new();
    let _ = writeln!(s, "# Written by `epw identify` from:");
    for l in &id.logs {
        let _ = writeln!(s, "#   {l}");
    }
    let _ = writeln!(s, "# Each identified value with its {:.0} % confidence interval and its fit's residual.", CONFIDENCE * 100.0);
    let _ = writeln!(s, "# The others are the base configuration's (or Table 1's): measure r and 2d with a tape.");
    let _ = writeln!(s, "[params]");
    let e = &id.electrical;
    let _ = writeln!(
        s,
        "ra_ohm = {}   # {} (R {}, L {}); armature fit, RMS {:.4} / {:.4} A, delay {} period(s)",
        p.ra_ohm,
        pm(&id.ra_ohm),
        pm(&e[0].ra_ohm),
        pm(&e[1].ra_ohm),
        e[0].residual_rms_a,
        e[1].residual_rms_a,
        e[0].delay_periods
    );
    let _ = writeln!(s, "la_h = {}   # {} (R {}, L {})", p.la_h, pm(&id.la_h), pm(&e[0].la_h), pm(&e[1].la_h));
    let _ =
        writeln!(s, "k_nm_per_a = {}   # {} (R {}, L {})", p.k_nm_per_a, pm(&id.k_nm_per_a), pm(&e[0].k_nm_per_a), pm(&e[1].k_nm_per_a));
    let w = &id.wheels;
    let _ = writeln!(
        s,
        "# On blocks only J + I_w turns and only B + μv brakes: J + I_w = {} kg·m², B + μv = {} N·m·s/rad\n\
         # (RMS {:.4} / {:.4} N·m, R² {:.4} / {:.4}); I_w and μv are kept, J and B take the rest.\n\
         # A gearbox Coulomb torque (not in the model): R {} N·m, L {} N·m.",
        pm(&id.inertia_kg_m2),
        pm(&id.viscous_nm_s_per_rad),
        w[0].residual_rms_nm,
        w[1].residual_rms_nm,
        w[0].r2,
        w[1].r2,
        pm(&w[0].coulomb_nm),
        pm(&w[1].coulomb_nm)
    );
    let _ = writeln!(s, "j_kg_m2 = {}", p.j_kg_m2);
    let _ = writeln!(s, "wheel_inertia_kg_m2 = {}", p.wheel_inertia_kg_m2);
    let _ = writeln!(s, "b_nm_s_per_rad = {}", p.b_nm_s_per_rad);
    let _ = writeln!(s, "mu_viscous_nm_s_per_rad = {}", p.mu_viscous_nm_s_per_rad);
    match &id.chassis {
        Some(c) => {
            let _ = writeln!(
                s,
                "# The floor: RMS {:.4} N·m, R² {:.4}; Coulomb rolling torque per wheel {} N·m.",
                c.residual_rms_nm,
                c.r2,
                pm(&c.coulomb_nm)
            );
            let _ = writeln!(s, "mass_kg = {}   # {}", p.mass_kg, pm(&c.mass_kg));
            let _ = writeln!(s, "yaw_inertia_kg_m2 = {}   # {}", p.yaw_inertia_kg_m2, pm(&c.yaw_inertia_kg_m2));
            let _ = writeln!(s, "mu_coulomb = {}   # {}", p.mu_coulomb, pm(&c.mu_coulomb));
        }
        None => {
            let _ = writeln!(s, "# No floor log: the mass, yaw inertia and rolling friction are the base's.");
            let _ = writeln!(s, "mass_kg = {}", p.mass_kg);
            let _ = writeln!(s, "yaw_inertia_kg_m2 = {}", p.yaw_inertia_kg_m2);
            let _ = writeln!(s, "mu_coulomb = {}", p.mu_coulomb);
        }
    }
    let _ = writeln!(s, "# Not identified (the base's):");
    let _ = writeln!(s, "wheel_radius_m = {}", p.wheel_radius_m);
    let _ = writeln!(s, "track_width_m = {}", p.track_width_m);
    let _ = writeln!(s, "c1_per_s = {}", p.c1_per_s);
    let _ = writeln!(s, "battery_v = {}", p.battery_v);
    s
}

/// The fits against the measurements, as SVG: each motor's current (its
/// one-step prediction) over the blocks log's clean steps, and the torque
/// balance of a wheel on blocks and of the chassis.
pub fn plots(id: &Identified, blocks: &Record, floor: Option<&Record>, base: &Params, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut files = Vec::new();
    let t = blocks.period_s;
    let s = &blocks.samples;
    // The current: the last 3 s of steps.
    let end = s.len().saturating_sub((1.2 / t) as usize);
    let start = end.saturating_sub((3.0 / t) as usize).max(1);
    for w in 0..2 {
        let e = &id.electrical[w];
        let (ra, la, k) = (e.ra_ohm.value, e.la_h.value, e.k_nm_per_a.value);
        let a = (-ra * t / la).exp();
        let meas: Vec<(f64, f64)> = (start..end).map(|n| (s[n].t_s - s[start].t_s, s[n].current_a[w])).collect();
        let pred: Vec<(f64, f64)> = (start..end)
            .map(|n| {
                let omega = (s[n].theta_rad[w] - s[n - 1].theta_rad[w]) / t;
                let u = s[n - e.delay_periods].voltage_v[w];
                let i =
                    a * (s[n - 1].current_a[w] - e.current_offset_a.value) + (1.0 - a) / ra * (u - k * omega) + e.current_offset_a.value;
                (s[n].t_s - s[start].t_s, i)
            })
            .collect();
        let p = dir.join(format!("fit_current_{}.svg", ["r", "l"][w]));
        fit_plot(&p, &format!("Motor {}: armature current, measured and one-step predicted", ["R", "L"][w]), "current (A)", meas, pred)?;
        files.push(p);
    }
    let fl = filtered(blocks, armatures(&id.electrical), base.coulomb_eps_rad_s);
    let wh = &id.wheels[0];
    let k = id.electrical[0].k_nm_per_a.value;
    let (meas, pred): (Vec<_>, Vec<_>) = (0..fl.wheel.len())
        .filter(|&n| fl.usable[n])
        .step_by(5)
        .map(|n| {
            let [gi, g1, g2, gs] = fl.wheel[n][0];
            let tt = s[n].t_s - s[0].t_s;
            ((tt, k * gi), (tt, wh.inertia_kg_m2.value * g2 + wh.viscous_nm_s_per_rad.value * g1 + wh.coulomb_nm.value * gs))
        })
        .unzip();
    let p = dir.join("fit_wheel_r_blocks.svg");
    fit_plot(&p, "Wheel R on blocks: motor torque k·i and (J+I_w)ω̇ + (B+μv)ω + τ₀ sgn ω (filtered)", "torque (N·m)", meas, pred)?;
    files.push(p);
    if let (Some(f), Some(c)) = (floor, &id.chassis) {
        let fl = filtered(f, armatures(&id.electrical), base.coulomb_eps_rad_s);
        let r = base.wheel_radius_m;
        let (r2_4, d2, g) = (r * r / 4.0, base.half_track_m().powi(2), base.gravity_m_s2);
        let (meas, pred): (Vec<_>, Vec<_>) = (0..fl.wheel.len())
            .filter(|&n| fl.usable[n])
            .step_by(5)
            .map(|n| {
                let [wr, wl] = fl.wheel[n];
                let tt = f.samples[n].t_s - f.samples[0].t_s;
                let y = id.k_nm_per_a.value * wr[0] - id.inertia_kg_m2.value * wr[2] - id.viscous_nm_s_per_rad.value * wr[1];
                let x = c.mass_kg.value * (r2_4 * (wr[2] + wl[2]) + 0.5 * r * g * fl.sin_pitch[n])
                    + c.yaw_inertia_kg_m2.value / d2 * r2_4 * (wr[2] - wl[2])
                    + c.coulomb_nm.value * wr[3];
                ((tt, y), (tt, x))
            })
            .unzip();
        let p = dir.join("fit_chassis_floor.svg");
        fit_plot(&p, "Floor, wheel R: torque on the chassis, measured and fitted (m, I, τc; filtered)", "torque (N·m)", meas, pred)?;
        files.push(p);
    }
    Ok(files)
}

fn fit_plot(path: &Path, title: &str, ylabel: &str, meas: Vec<(f64, f64)>, fit: Vec<(f64, f64)>) -> Result<()> {
    use plotters::prelude::*;
    let all = meas.iter().chain(&fit);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0.partial_cmp(&x1) != Some(std::cmp::Ordering::Less) {
        (x0, x1) = (0.0, 1.0);
    }
    if y0.partial_cmp(&y1) != Some(std::cmp::Ordering::Less) {
        (y0, y1) = (y0 - 1.0, y0 + 1.0);
    }
    let pad = 0.05 * (y1 - y0);
    let root = SVGBackend::new(path, (1000, 420)).into_drawing_area();
    let draw = || -> std::result::Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        chart.configure_mesh().x_desc("time (s)").y_desc(ylabel).draw()?;
        chart
            .draw_series(LineSeries::new(meas, RGBColor(0, 0, 0).stroke_width(1)))?
            .label("measured")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(0, 0, 0)));
        chart
            .draw_series(LineSeries::new(fit, RGBColor(214, 39, 40).stroke_width(1)))?
            .label("fit")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(214, 39, 40)));
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", path.display()))
}
