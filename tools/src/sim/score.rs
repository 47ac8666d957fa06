//! What a run shows: settling after each joystick transition, error under
//! each disturbance, the ramp angle recovered from the 3-D path, drift from
//! the reference path, and battery energy. Definitions in docs/model.md
//! ("Metrics").

use super::lockstep::SimRun;
use super::scenario::{Disturbance, JoystickEvent, Motor, Scenario};
use epw_model::geometry::recovered_slope_rad;
use serde::Serialize;

/// The settling band: 0.2 % of the reference, as the paper reports.
pub const SETTLE_FRACTION: f64 = 0.002;

/// Settling after one joystick transition.
#[derive(Debug, Clone, Serialize)]
pub struct TransitionMetric {
    /// When the joystick moved, s.
    pub t_s: f64,
    /// Where it went (name, or `x,y`).
    pub to: String,
    /// End of the window examined (next event or end of run), s.
    pub window_end_s: f64,
    /// Band the error must stay within, rad/s (per wheel `[R, L]`).
    pub band_rad_s: [f64; 2],
    /// Time from the transition until both wheels' errors stay within
    /// their bands, s; `None` if they never do within the window.
    pub settling_time_s: Option<f64>,
    /// Peak absolute wheel-speed error in the window, rad/s.
    pub peak_error_rad_s: f64,
    /// RMS wheel-speed error in the window (both wheels), rad/s.
    pub rms_error_rad_s: f64,
    /// What the user waits: the time from the joystick move until both
    /// wheels' speeds stay within the band of where the move ends (the
    /// reference at the window's end), s; `None` if they never do. With
    /// shaping this includes the shaper's ramp, which `settling_time_s`
    /// (measured against the shaped reference) does not.
    pub response_time_s: Option<f64>,
    /// Peak fore-aft acceleration of the chassis in the window, m/s²
    /// (central difference of the chassis speed over ±10 ms).
    pub peak_accel_m_s2: f64,
    /// Peak fore-aft jerk of the chassis in the window, m/s³ (the same
    /// difference of that acceleration).
    pub peak_jerk_m_s3: f64,
}

/// The half-width of the central differences of the felt acceleration and
/// jerk, s: long enough that the controllers' per-period voltage ripple
/// does not read as jerk, short against the shaper's 0.25 s jerk phases.
pub const FELT_DIFFERENCE_S: f64 = 0.010;

/// The error while one disturbance acts.
#[derive(Debug, Clone, Serialize)]
pub struct DisturbanceMetric {
    /// Which motor.
    pub motor: Motor,
    /// Torque, N·m.
    pub torque_nm: f64,
    /// Start, s.
    pub start_s: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Peak absolute error of the disturbed wheel, rad/s.
    pub peak_error_rad_s: f64,
    /// RMS error of the disturbed wheel over the disturbance, rad/s.
    pub rms_error_rad_s: f64,
    /// Error of the disturbed wheel at the disturbance's end, rad/s.
    pub final_error_rad_s: f64,
    /// Band (0.2 % of the wheel's reference), rad/s.
    pub band_rad_s: f64,
    /// Time from onset until the error stays within the band for the rest
    /// of the disturbance, s; `None` if it does not.
    pub recovery_time_s: Option<f64>,
}

/// Everything reported for one controller.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerSummary {
    /// The controller's name (or the run's, for runs over the bus).
    pub controller: &'static str,
    /// Per joystick transition.
    pub transitions: Vec<TransitionMetric>,
    /// The worst settling time over all transitions, s (`None` if one never
    /// settled).
    pub max_settling_time_s: Option<f64>,
    /// The worst response time over all transitions, s (`None` if one
    /// never reached where its move ends).
    pub max_response_time_s: Option<f64>,
    /// Per disturbance.
    pub disturbances: Vec<DisturbanceMetric>,
    /// RMS wheel-speed error over the whole run, rad/s.
    pub rms_error_rad_s: f64,
    /// Ramp angle recovered from the 3-D trajectory, degrees.
    pub ramp_angle_deg: Option<f64>,
    /// Largest xy distance from the reference path, m.
    pub path_deviation_max_m: f64,
    /// xy distance from the reference path at the end, m.
    pub path_deviation_final_m: f64,
    /// Net energy drawn from the battery, J (regeneration counted negative).
    pub energy_net_j: f64,
    /// Energy drawn from the battery counting only motoring, J.
    pub energy_drawn_j: f64,
    /// Fraction of steps with a saturated output.
    pub saturated_fraction: f64,
    /// Steps with a rejected (non-finite) input.
    pub rejected_steps: u64,
}

/// The times at which something changes: joystick moves and disturbance
/// starts and ends, ascending.
fn boundaries(s: &Scenario) -> Vec<f64> {
    let mut b: Vec<f64> = s.joystick.iter().map(|j| j.t_s).collect();
    for d in &s.disturbances {
        b.push(d.start_s);
        b.push(d.end_s());
    }
    b.push(s.duration_s);
    b.sort_by(f64::total_cmp);
    b.dedup();
    b
}

/// The summary of one run: each joystick move's response, each
/// disturbance's recovery, then the run's totals.
pub fn summarize(s: &Scenario, run: &SimRun) -> ControllerSummary {
    let rows = &run.rows;
    let dt = run.dt_s;
    let w = Windows::new(rows, dt);
    let bounds = boundaries(s);
    let full_forward_rad_s = s.shaping.max_forward_m_s / s.params.wheel_radius_m;
    let transitions: Vec<TransitionMetric> = s
        .joystick
        .iter()
        .filter_map(|j| {
            let end = bounds.iter().copied().find(|&b| b > j.t_s + 1e-12).unwrap_or(s.duration_s);
            w.transition(j, end, full_forward_rad_s)
        })
        .collect();
    let max_settling_time_s = transitions.iter().try_fold(0.0f64, |acc, t| t.settling_time_s.map(|v| acc.max(v)));
    let max_response_time_s = transitions.iter().try_fold(0.0f64, |acc, t| t.response_time_s.map(|v| acc.max(v)));
    let disturbances: Vec<DisturbanceMetric> = s.disturbances.iter().filter_map(|d| w.disturbance(d)).collect();

    let sq_all: f64 = rows.iter().map(|r| r.error_rad_s().iter().map(|e| e * e).sum::<f64>()).sum();
    let ramp = recovered_slope_rad(rows.iter().step_by(10).map(|r| r.pos_m)).map(f64::to_degrees);
    let dev = |r: &super::Row| (r.pos_m[0] - r.ref_pos_m[0]).hypot(r.pos_m[1] - r.ref_pos_m[1]);
    ControllerSummary {
        controller: run.kind.name(),
        transitions,
        max_settling_time_s,
        max_response_time_s,
        disturbances,
        rms_error_rad_s: (sq_all / (2 * rows.len().max(1)) as f64).sqrt(),
        ramp_angle_deg: ramp,
        path_deviation_max_m: rows.iter().map(dev).fold(0.0, f64::max),
        path_deviation_final_m: rows.last().map(dev).unwrap_or(0.0),
        energy_net_j: rows.iter().map(|r| r.battery_power_w * dt).sum(),
        energy_drawn_j: rows.iter().map(|r| r.battery_power_w.max(0.0) * dt).sum(),
        saturated_fraction: rows.iter().filter(|r| r.saturated).count() as f64 / rows.len().max(1) as f64,
        rejected_steps: run.rejected_steps,
    }
}

/// The run's rows cut into the windows the metrics judge.
struct Windows<'a> {
    rows: &'a [super::Row],
    dt: f64,
    /// The largest reference of the run, the band's basis when a window's
    /// own is zero.
    run_max_ref: f64,
}

impl<'a> Windows<'a> {
    fn new(rows: &'a [super::Row], dt: f64) -> Windows<'a> {
        let run_max_ref = rows.iter().flat_map(|r| r.yref_rad_s).fold(0.0f64, |a, v| a.max(v.abs()));
        Windows { rows, dt, run_max_ref }
    }

    /// The row index of time `t`.
    fn idx(&self, t: f64) -> usize {
        ((t / self.dt).round() as usize).min(self.rows.len())
    }

    /// The settling band around a speed of `basis`, rad/s.
    fn band_for(&self, basis: f64) -> f64 {
        SETTLE_FRACTION * if basis > 1e-6 { basis } else { self.run_max_ref.max(1e-6) }
    }

    /// The time after which a window of `n` rows stayed inside, from the
    /// last row `last_out` outside: 0 when none was, never when the last was.
    fn time_after(&self, last_out: Option<usize>, n: usize) -> Option<f64> {
        match last_out {
            None => Some(0.0),
            Some(k) if k + 1 == n => None,
            Some(k) => Some((k + 1) as f64 * self.dt),
        }
    }

    /// A joystick move `j` judged until `end`, s (the next change).
    fn transition(&self, j: &JoystickEvent, end: f64, full_forward_rad_s: f64) -> Option<TransitionMetric> {
        let rows = self.rows;
        let (i0, i1) = (self.idx(j.t_s), self.idx(end));
        if i1 <= i0 {
            return None;
        }
        let before = if i0 > 0 { rows[i0 - 1].yref_rad_s } else { [0.0; 2] };
        let after = rows[i1 - 1].yref_rad_s;
        // The paper's criterion: 0.2 % of the larger of the speeds before and
        // after the move, over both wheels, and never less than 0.2 % of
        // full forward (docs/model.md, "Metrics"): a spin at 0.6 rad/s
        // stopping would get 1.2 mrad/s, below what the speed estimator
        // resolves at rest (±1.4 mrad/s measured: the encoder's 12 µrad
        // count at 1 kHz through its 150 rad/s filter).
        let basis = before.iter().chain(&after).fold(full_forward_rad_s, |a, v| a.max(v.abs()));
        let band = [self.band_for(basis); 2];
        let mut last_out = None;
        let (mut peak, mut sq) = (0.0f64, 0.0);
        for (k, r) in rows[i0..i1].iter().enumerate() {
            let e = r.error_rad_s();
            peak = peak.max(e[0].abs()).max(e[1].abs());
            sq += e[0] * e[0] + e[1] * e[1];
            if e[0].abs() > band[0] || e[1].abs() > band[1] {
                last_out = Some(k);
            }
        }
        let n = i1 - i0;
        let mut last_away = None;
        for (k, r) in rows[i0..i1].iter().enumerate() {
            if (r.omega_rad_s[0] - after[0]).abs() > band[0] || (r.omega_rad_s[1] - after[1]).abs() > band[1] {
                last_away = Some(k);
            }
        }
        let (peak_accel_m_s2, peak_jerk_m_s3) = self.peak_accel_and_jerk(i0, i1);
        Some(TransitionMetric {
            t_s: j.t_s,
            to: j.label.map(str::to_string).unwrap_or_else(|| format!("{:.2},{:.2}", j.position.x, j.position.y)),
            window_end_s: end,
            band_rad_s: band,
            settling_time_s: self.time_after(last_out, n),
            peak_error_rad_s: peak,
            rms_error_rad_s: (sq / (2 * n) as f64).sqrt(),
            response_time_s: self.time_after(last_away, n),
            peak_accel_m_s2,
            peak_jerk_m_s3,
        })
    }

    /// The largest acceleration and jerk the user feels over rows
    /// `[i0, i1)`, by central differences over `FELT_DIFFERENCE_S`.
    fn peak_accel_and_jerk(&self, i0: usize, i1: usize) -> (f64, f64) {
        let (rows, dt) = (self.rows, self.dt);
        let h = ((FELT_DIFFERENCE_S / dt).round() as usize).max(1);
        let accel = |k: usize| (rows[k + h].v_m_s - rows[k - h].v_m_s) / (2 * h) as f64 / dt;
        let (mut peak_accel, mut peak_jerk) = (0.0f64, 0.0f64);
        let (lo, hi) = (i0.max(2 * h), i1.min(rows.len().saturating_sub(2 * h)));
        for k in lo..hi {
            peak_accel = peak_accel.max(accel(k).abs());
            peak_jerk = peak_jerk.max(((accel(k + h) - accel(k - h)) / (2 * h) as f64 / dt).abs());
        }
        (peak_accel, peak_jerk)
    }

    /// A disturbance's error and recovery over its window.
    fn disturbance(&self, d: &Disturbance) -> Option<DisturbanceMetric> {
        let rows = self.rows;
        let w = d.motor.index();
        let (i0, i1) = (self.idx(d.start_s), self.idx(d.end_s()));
        if i1 <= i0 {
            return None;
        }
        let basis = rows[i0..i1].iter().fold(0.0f64, |a, r| a.max(r.yref_rad_s[w].abs()));
        let band = self.band_for(basis);
        let (mut peak, mut sq, mut last_out) = (0.0f64, 0.0, None);
        for (k, r) in rows[i0..i1].iter().enumerate() {
            let e = r.error_rad_s()[w];
            peak = peak.max(e.abs());
            sq += e * e;
            if e.abs() > band {
                last_out = Some(k);
            }
        }
        let n = i1 - i0;
        Some(DisturbanceMetric {
            motor: d.motor,
            torque_nm: d.torque_nm,
            start_s: d.start_s,
            duration_s: d.duration_s,
            peak_error_rad_s: peak,
            rms_error_rad_s: (sq / n as f64).sqrt(),
            final_error_rad_s: rows[i1 - 1].error_rad_s()[w],
            band_rad_s: band,
            recovery_time_s: self.time_after(last_out, n),
        })
    }
}
