//! The control Lyapunov function law (Eq. 26) on the coupled chassis, with
//! or without a load-torque observer.
//!
//! With `z = ω_ref − ω` and `V = ½ zᵀz`, choosing the wheel accelerations
//! `a = ω̇_ref + C1 z` gives `V̇ = −C1 zᵀz`. The motors and chassis obey
//! `M_e ω̇ = k i − (B + μv) ω − T_L` with `M_e = M̄ + J·1`, and the armature
//! `La di/dt = u − Ra i − k ω`. Solving for `u`:
//!
//! ```text
//! u = Ra/k · (M_e a + (B + μv) ω + T_L) + k ω + La di/dt
//! ```
//!
//! which is Eq. 26 exactly when `M_e` is replaced by the single motor's `J`,
//! `μv` by 0 and `T_L` by the motor's own load. The coupling is the
//! off-diagonal of `M_e` (docs/model.md, "Eq. 26 on the coupled chassis").

use epw_model::check::{Interval, KeyError};

use super::{ControlInput, ControlOutput, ModelLoad, input_is_finite};
use epw_model::{Derived, Params};
use serde::{Deserialize, Serialize};

/// Tuning of the CLF beyond Table 1's `C1`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClfConfig {
    /// Use the load-torque observer (the `clf-observer` controller).
    #[serde(skip)]
    pub observer: bool,
    /// Bandwidth of the load-torque observer, rad/s.
    pub observer_bandwidth_rad_s: f64,
    /// Account for the chassis inertia reflected to each motor (`M_e`); with
    /// `false` the law uses Table 1's `J` alone, as Eq. 26 is printed.
    pub coupled_inertia: bool,
    /// Time constant of the low-pass filter on the measured current's
    /// derivative (the law's La·di/dt term), ms; 0: the raw backward
    /// difference. One current sample 15 A off gave +24 V then −24 V
    /// unfiltered (docs/model.md, "di/dt").
    pub current_derivative_filter_ms: f64,
}

impl Default for ClfConfig {
    fn default() -> Self {
        ClfConfig { observer: false, observer_bandwidth_rad_s: 25.0, coupled_inertia: true, current_derivative_filter_ms: 5.0 }
    }
}

impl ClfConfig {
    /// Checks the tuning; returns the offending key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_within(&[
            ("observer_bandwidth_rad_s", self.observer_bandwidth_rad_s, Interval::above(0.0, 1000.0).unit("rad/s")),
            ("current_derivative_filter_ms", self.current_derivative_filter_ms, Interval::closed(0.0, 100.0).unit("ms")),
        ])
    }
}

/// The CLF controller.
#[derive(Debug, Clone, Copy)]
pub struct ClfController {
    params: Params,
    derived: Derived,
    /// The inertia matrix the law uses.
    me: [[f64; 2]; 2],
    config: ClfConfig,
    load: ModelLoad,
    last_current_a: Option<[f64; 2]>,
    /// The filtered di/dt, A/s.
    didt_a_s: [f64; 2],
    /// Observer internal state `z` and its estimate `d̂` of the load the
    /// model misses, N·m.
    observer_z: [f64; 2],
    disturbance_nm: [f64; 2],
    observer_started: bool,
    /// The estimate held (the brakes hold the wheels).
    observer_frozen: bool,
    /// The factor on `ra_ohm` per wheel (a warm winding), 1 as configured.
    ra_scale: [f64; 2],
}

impl ClfController {
    /// A CLF controller for these parameters.
    pub fn new(params: &Params, config: ClfConfig) -> ClfController {
        let derived = params.derived();
        let me = if config.coupled_inertia { derived.me } else { [[params.j_kg_m2, 0.0], [0.0, params.j_kg_m2]] };
        ClfController {
            params: *params,
            derived,
            me,
            config,
            load: ModelLoad::new(params, &derived),
            last_current_a: None,
            didt_a_s: [0.0; 2],
            observer_z: [0.0; 2],
            disturbance_nm: [0.0; 2],
            observer_started: false,
            observer_frozen: false,
            ra_scale: [1.0; 2],
        }
    }

    /// Each armature's resistance as `ra_ohm` times `scale` `[R, L]`; a
    /// non-finite or non-positive factor is ignored.
    pub fn set_ra_scale(&mut self, scale: [f64; 2]) {
        for (a, s) in self.ra_scale.iter_mut().zip(scale) {
            if s.is_finite() && s > 0.0 {
                *a = s;
            }
        }
    }

    /// Holds the observer's estimate where it is (`true`) or lets it learn
    /// again. While the parking brakes hold the wheels the torque they give
    /// is a "load" the observer would learn and the law push against: with
    /// the bridges on, parked, it wound the command up to the supply and
    /// drove the motors against the brakes at 11 A until they slipped
    /// (issue 24's envelope sweep). Frozen, the law keeps the load it had
    /// learnt when the brakes closed, which is what holds the chair when
    /// they open again.
    pub fn set_observer_frozen(&mut self, frozen: bool) {
        self.observer_frozen = frozen;
    }

    /// Forgets the current derivative and the observer's estimate.
    pub fn reset(&mut self) {
        self.last_current_a = None;
        self.didt_a_s = [0.0; 2];
        self.observer_z = [0.0; 2];
        self.disturbance_nm = [0.0; 2];
        self.observer_started = false;
    }

    /// The observer's current estimate of the load the model misses, N·m.
    pub fn disturbance_estimate_nm(&self) -> [f64; 2] {
        self.disturbance_nm
    }

    #[inline]
    fn me_mul(&self, a: [f64; 2]) -> [f64; 2] {
        [self.me[0][0] * a[0] + self.me[0][1] * a[1], self.me[1][0] * a[0] + self.me[1][1] * a[1]]
    }

    /// The filtered di/dt of the last [`ClfController::step`] `[R, L]`, A/s.
    pub fn current_derivative_a_s(&self) -> [f64; 2] {
        self.didt_a_s
    }

    /// The resistance factor each wheel's law uses `[R, L]`.
    pub fn ra_scale(&self) -> [f64; 2] {
        self.ra_scale
    }

    /// One step of Eq. 26: the voltage for each motor's armature.
    #[inline]
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> ControlOutput {
        if !input_is_finite(input, dt_s) {
            return ControlOutput::REJECTED;
        }
        let m = &input.measurement;
        let w = m.omega_rad_s;
        let i = m.current_a;

        // di/dt from the measured current: the backward difference through a
        // first-order low-pass (one glitched sample moves the term by
        // La·Δi/(τ + dt) instead of La·Δi/dt, and then cancels).
        let raw = match self.last_current_a {
            Some(prev) => [(i[0] - prev[0]) / dt_s, (i[1] - prev[1]) / dt_s],
            None => [0.0; 2],
        };
        self.last_current_a = Some(i);
        let tau_s = self.config.current_derivative_filter_ms * 1e-3;
        let alpha = dt_s / (tau_s + dt_s);
        for k in 0..2 {
            self.didt_a_s[k] += alpha * (raw[k] - self.didt_a_s[k]);
        }
        let didt = self.didt_a_s;

        let (torque, load) = self.torque_law(input, dt_s);
        let p = &self.params;
        let mut u = [0.0; 2];
        for k in 0..2 {
            let ra_over_k = p.ra_ohm * self.ra_scale[k] / p.k_nm_per_a;
            u[k] = ra_over_k * torque[k] + p.k_nm_per_a * w[k] + p.la_h * didt[k];
        }
        ControlOutput::saturate(u, input.supply_v.unwrap_or([p.battery_v; 2]), load)
    }

    /// One step of the law for a torque-controlled drive (CiA 402 cyclic
    /// synchronous torque, docs/model.md "Eq. 26 for a torque-controlled
    /// drive"): the torque each wheel's drive is to make, Eq. 26 with the
    /// armature removed. The drive closes the current loop; `current_a` of
    /// the measurement is the drive's actual torque over k (it feeds the
    /// observer as in [`ClfController::step`]). Within ±`max_torque_nm`
    /// (the drive's own limit, 0x6072 × 0x6076).
    #[inline]
    pub fn step_torque(&mut self, input: &ControlInput, dt_s: f64, max_torque_nm: [f64; 2]) -> TorqueOutput {
        if !input_is_finite(input, dt_s) {
            return TorqueOutput::REJECTED;
        }
        self.last_current_a = Some(input.measurement.current_a);
        let (torque, load) = self.torque_law(input, dt_s);
        TorqueOutput::saturate(torque, max_torque_nm, load)
    }

    /// The torque the law asks of each wheel, and the load it compensated:
    /// `τ = M_e a + (B + μv) ω + T̂_L (+ d̂)`, `a = ẏ_ref + C1 (y_ref − ω)`,
    /// the observer stepped once.
    fn torque_law(&mut self, input: &ControlInput, dt_s: f64) -> ([f64; 2], [f64; 2]) {
        let p = &self.params;
        let m = &input.measurement;
        let r = &input.reference;
        let w = m.omega_rad_s;
        let i = m.current_a;
        let viscous = self.derived.viscous_total_nm_s_per_rad;
        let model_load = self.load.torque_nm(w, m.pitch_rad, m.roll_rad);

        // The load-torque observer (docs/model.md): d̂ = z − L·M_e·ω,
        // ż = L (k i − (B+μv) ω − T_model − d̂), so d̂̇ = L (d − d̂).
        let mut load = model_load;
        if self.config.observer {
            let l = self.config.observer_bandwidth_rad_s;
            let me_w = self.derived.me_mul(w);
            if !self.observer_started {
                // Start from d̂ = 0 without a jump.
                self.observer_z = [l * me_w[0], l * me_w[1]];
                self.observer_started = true;
            } else if self.observer_frozen {
                // Held where it is (the brakes hold the wheels): z follows
                // ω so that d̂ neither moves now nor jumps when let go.
                for k in 0..2 {
                    self.observer_z[k] = self.disturbance_nm[k] + l * me_w[k];
                }
            } else {
                for k in 0..2 {
                    let residual = p.k_nm_per_a * i[k] - viscous * w[k] - model_load[k] - self.disturbance_nm[k];
                    self.observer_z[k] += dt_s * l * residual;
                }
            }
            for k in 0..2 {
                self.disturbance_nm[k] = self.observer_z[k] - l * me_w[k];
                load[k] += self.disturbance_nm[k];
            }
        }

        let c1 = p.c1_per_s;
        let a = [r.domega_rad_s2[0] + c1 * (r.omega_rad_s[0] - w[0]), r.domega_rad_s2[1] + c1 * (r.omega_rad_s[1] - w[1])];
        let inertial = self.me_mul(a);
        let mut torque = [0.0; 2];
        for k in 0..2 {
            torque[k] = inertial[k] + viscous * w[k] + load[k];
        }
        (torque, load)
    }
}

/// One output of the torque-drive law.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TorqueOutput {
    /// The torque each wheel's drive is to make `[R, L]`, N·m, within its limit.
    pub torque_nm: [f64; 2],
    /// The law's torque before the limit `[R, L]`, N·m.
    pub unlimited_nm: [f64; 2],
    /// Whether each was clipped at its drive's limit.
    pub saturated: [bool; 2],
    /// The load torque the law compensated `[R, L]`, N·m.
    pub load_nm: [f64; 2],
    /// False when an input (or the law's state) was not finite: the torque
    /// is then zero, flagged, as [`ControlOutput::REJECTED`] is for volts.
    pub valid: bool,
}

impl TorqueOutput {
    /// The safe output for an invalid input: zero torque, flagged.
    pub const REJECTED: TorqueOutput =
        TorqueOutput { torque_nm: [0.0; 2], unlimited_nm: [0.0; 2], saturated: [false; 2], load_nm: [0.0; 2], valid: false };

    fn saturate(unlimited_nm: [f64; 2], limit_nm: [f64; 2], load_nm: [f64; 2]) -> TorqueOutput {
        match crate::clip(unlimited_nm, limit_nm, load_nm) {
            Some((torque_nm, saturated)) => TorqueOutput { torque_nm, unlimited_nm, saturated, load_nm, valid: true },
            None => TorqueOutput { unlimited_nm, ..TorqueOutput::REJECTED },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ControlInput, Measurement, WheelReference};

    /// Issue 13, item 7: one current sample 15 A off, at a steady 2.5 rad/s.
    fn glitch_response(filter_ms: f64) -> (f64, f64) {
        let p = Params::TABLE_1;
        let mut c = ClfController::new(&p, ClfConfig { current_derivative_filter_ms: filter_ms, ..ClfConfig::default() });
        let reference = WheelReference { omega_rad_s: [2.5; 2], domega_rad_s2: [0.0; 2] };
        let steady = Measurement { omega_rad_s: [2.5; 2], current_a: [3.0; 2], ..Measurement::default() };
        let mut base = 0.0;
        for _ in 0..200 {
            base = c.step(&ControlInput { reference, measurement: steady, supply_v: None }, 1e-3).voltage_v[0];
        }
        let mut glitch = steady;
        glitch.current_a[0] += 15.0;
        let (mut up, mut down) = (0.0f64, 0.0f64);
        for k in 0..50 {
            let m = if k == 0 { glitch } else { steady };
            let v = c.step(&ControlInput { reference, measurement: m, supply_v: None }, 1e-3).voltage_v[0] - base;
            up = up.max(v);
            down = down.min(v);
        }
        (up, down)
    }

    #[test]
    fn a_current_glitch_does_not_swing_the_voltage_rail_to_rail() {
        // Unfiltered, as reported: to the 24 V rail (from about 10.4 V), then
        // 25 V down.
        let (up, down) = glitch_response(0.0);
        assert!(up > 13.0 && down < -20.0, "unfiltered: +{up} / {down} V");
        let (up, down) = glitch_response(ClfConfig::default().current_derivative_filter_ms);
        eprintln!("filtered: +{up:.2} / {down:.2} V");
        assert!(up < 5.0 && down > -5.0, "filtered: +{up} / {down} V");
    }
}
