//! The two gearmotors and the chassis as one coupled system (docs/model.md):
//!
//! ```text
//! La di/dt = u − Ra i − k ω                                  (each motor)
//! (M̄ + J·1) ω̇ = k i − (B + μv) ω − τ_g − τ_c(ω) − τ_d       (Eq. 17–18 + motor shaft)
//! v = r/2 (ω_R + ω_L),  ψ̇ = r/(2d) (ω_R − ω_L)               (Eq. 21)
//! ẋ_p = v cos ψ,  ẏ_p = v sin ψ                              (Eq. 1', in the ramp plane)
//! ```
//! integrated with classical Runge–Kutta 4 at a fixed sub-step.

use crate::geometry::{Ground, Pose};
use crate::params::{Derived, Params};
use crate::{L, R, friction_sign};

/// Number of state variables: i_R, i_L, ω_R, ω_L, θ_R, θ_L, x_p, y_p, ψ.
const N: usize = 9;

/// The plant's full state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    /// Armature currents `[R, L]`, A.
    pub current_a: [f64; 2],
    /// Wheel angular velocities `[R, L]`, rad/s.
    pub omega_rad_s: [f64; 2],
    /// Wheel angles `[R, L]`, rad (not wrapped).
    pub theta_rad: [f64; 2],
    /// The chair's pose in the ramp plane.
    pub pose: Pose,
}

impl PlantState {
    fn to_array(self) -> [f64; N] {
        [
            self.current_a[R],
            self.current_a[L],
            self.omega_rad_s[R],
            self.omega_rad_s[L],
            self.theta_rad[R],
            self.theta_rad[L],
            self.pose.x_plane_m,
            self.pose.y_plane_m,
            self.pose.heading_rad,
        ]
    }

    fn from_array(s: [f64; N]) -> Self {
        PlantState {
            current_a: [s[0], s[1]],
            omega_rad_s: [s[2], s[3]],
            theta_rad: [s[4], s[5]],
            pose: Pose { x_plane_m: s[6], y_plane_m: s[7], heading_rad: s[8] },
        }
    }

    fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

/// What drives the plant over one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantInput {
    /// Terminal voltage of each motor `[R, L]`, V. Clamped to the battery;
    /// a non-finite value is applied as 0 V and flagged.
    pub voltage_v: [f64; 2],
    /// External load torque on each wheel `[R, L]`, N·m, positive opposing
    /// forward rotation (the paper's per-motor disturbance).
    pub disturbance_nm: [f64; 2],
}

/// What the plant looks like after a step: the state plus derived signals.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantOutput {
    /// The state at the end of the step.
    pub state: PlantState,
    /// Voltage actually applied over the step `[R, L]`, V.
    pub voltage_v: [f64; 2],
    /// Electromagnetic torque `k·i` of each motor `[R, L]`, N·m.
    pub torque_nm: [f64; 2],
    /// Linear (propulsion) velocity ν of P0, m/s (Eq. 21).
    pub v_m_s: f64,
    /// Rotation velocity ψ̇, rad/s (Eq. 21).
    pub phidot_rad_s: f64,
    /// P0 in world coordinates, m.
    pub world_m: [f64; 3],
    /// Chassis pitch, rad, positive nose up.
    pub pitch_rad: f64,
    /// Chassis roll, rad, positive right side down.
    pub roll_rad: f64,
    /// Battery power drawn by both motors over the step, W (negative when
    /// regenerating).
    pub battery_power_w: f64,
    /// True when an input was not finite and was replaced by zero.
    pub input_rejected: bool,
}

/// The wheelchair plant. `step` is pure arithmetic: no allocation, no I/O.
#[derive(Debug, Clone, Copy)]
pub struct Plant {
    params: Params,
    derived: Derived,
    ground: Ground,
    sin_slope: f64,
    cos_slope: f64,
    /// `(sin, cos)` of the uphill direction, cached for `deriv`.
    sin_uphill: f64,
    cos_uphill: f64,
    state: PlantState,
    substeps: u32,
    /// The drive wheels are off the ground (the chair on blocks, for
    /// commissioning): each wheel turns free, the chassis stays put.
    on_blocks: bool,
    /// `1 / (J + I_w)`: what each wheel's net torque accelerates on blocks.
    blocks_inertia_inv: f64,
    /// Each armature's resistance now `[R, L]` (`ra_ohm` times the
    /// windings' warmth: [`Plant::set_ra_scale`]), Ω.
    ra_ohm: [f64; 2],
}

impl Plant {
    /// A plant at rest at the origin, heading along the plane's x axis.
    /// `substeps` is the number of RK4 steps per call of [`Plant::step`].
    pub fn new(params: Params, ground: Ground, substeps: u32) -> Plant {
        let (sin_slope, cos_slope) = ground.sin_cos();
        let (sin_uphill, cos_uphill) = ground.uphill_direction_rad.sin_cos();
        Plant {
            params,
            derived: params.derived(),
            ground,
            sin_slope,
            cos_slope,
            sin_uphill,
            cos_uphill,
            state: PlantState::default(),
            substeps: substeps.max(1),
            on_blocks: false,
            blocks_inertia_inv: 1.0 / (params.j_kg_m2 + params.wheel_inertia_kg_m2),
            ra_ohm: [params.ra_ohm; 2],
        }
    }

    /// Each armature's resistance as `ra_ohm` times `scale` `[R, L]` (a
    /// warm winding, `thermal::Windings::ra_scale`); a non-finite or
    /// non-positive factor is ignored.
    pub fn set_ra_scale(&mut self, scale: [f64; 2]) {
        for (ra, s) in self.ra_ohm.iter_mut().zip(scale) {
            if s.is_finite() && s > 0.0 {
                *ra = self.params.ra_ohm * s;
            }
        }
    }

    /// Each armature's resistance now `[R, L]`, Ω.
    pub fn ra_now_ohm(&self) -> [f64; 2] {
        self.ra_ohm
    }

    /// Lifts the drive wheels off the ground (`true`) or sets them down:
    /// on blocks each wheel is its gearmotor's inertia `J` and its own
    /// `I_w`, with the viscous friction `B + μv` and no rolling load
    /// (no Coulomb rolling friction, no gravity); the chassis does not move.
    pub fn set_on_blocks(&mut self, on_blocks: bool) {
        self.on_blocks = on_blocks;
    }

    /// The drive wheels are off the ground.
    pub fn on_blocks(&self) -> bool {
        self.on_blocks
    }

    /// The parameters in use.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The ground in use.
    pub fn ground(&self) -> Ground {
        self.ground
    }

    /// Changes the ground (slope) from now on; the pose stays in the plane.
    pub fn set_ground(&mut self, ground: Ground) {
        self.ground = ground;
        (self.sin_slope, self.cos_slope) = ground.sin_cos();
        (self.sin_uphill, self.cos_uphill) = ground.uphill_direction_rad.sin_cos();
    }

    /// The current state.
    pub fn state(&self) -> PlantState {
        self.state
    }

    /// Replaces the state (for initial conditions and tests).
    pub fn set_state(&mut self, state: PlantState) {
        self.state = state;
    }

    /// The output of the current state with zero input, without stepping.
    pub fn output(&self) -> PlantOutput {
        self.output_for(self.state, [0.0; 2], false)
    }

    /// Advances the plant by `dt_s` under `input`, in `substeps` RK4 steps.
    /// A non-finite input is replaced by zero and reported; a non-finite
    /// `dt_s` or one ≤ 0 leaves the state unchanged.
    pub fn step(&mut self, input: PlantInput, dt_s: f64) -> PlantOutput {
        let vb = self.params.battery_v;
        let mut rejected = false;
        let mut u = [0.0; 2];
        let mut td = [0.0; 2];
        for w in 0..2 {
            if input.voltage_v[w].is_finite() {
                u[w] = input.voltage_v[w].clamp(-vb, vb);
            } else {
                rejected = true;
            }
            if input.disturbance_nm[w].is_finite() {
                td[w] = input.disturbance_nm[w];
            } else {
                rejected = true;
            }
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return self.output_for(self.state, u, true);
        }
        let h = dt_s / self.substeps as f64;
        let mut x = self.state.to_array();
        let mut power_integral = 0.0;
        for _ in 0..self.substeps {
            let i0 = [x[0], x[1]];
            // The heading's sine and cosine once per sub-step; the stages
            // rotate them by their small heading offset (see `trig_near`).
            let base = (x[8], x[8].sin_cos());
            let k1 = self.deriv_near(&x, u, td, base);
            let k2 = self.deriv_near(&axpy(&x, 0.5 * h, &k1), u, td, base);
            let k3 = self.deriv_near(&axpy(&x, 0.5 * h, &k2), u, td, base);
            let k4 = self.deriv_near(&axpy(&x, h, &k3), u, td, base);
            for k in 0..N {
                x[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
            }
            // Trapezoidal battery energy over the sub-step.
            power_integral += 0.5 * h * (u[R] * (i0[0] + x[0]) + u[L] * (i0[1] + x[1]));
        }
        let next = PlantState::from_array(x);
        if next.is_finite() {
            self.state = next;
        } else {
            rejected = true;
        }
        let mut out = self.output_for(self.state, u, rejected);
        out.battery_power_w = power_integral / dt_s;
        out
    }

    fn output_for(&self, s: PlantState, u: [f64; 2], rejected: bool) -> PlantOutput {
        let p = &self.params;
        let (pitch_rad, roll_rad) = self.ground.pitch_roll(s.pose.heading_rad);
        PlantOutput {
            state: s,
            voltage_v: u,
            torque_nm: [p.k_nm_per_a * s.current_a[R], p.k_nm_per_a * s.current_a[L]],
            v_m_s: 0.5 * p.wheel_radius_m * (s.omega_rad_s[R] + s.omega_rad_s[L]),
            phidot_rad_s: p.wheel_radius_m / p.track_width_m * (s.omega_rad_s[R] - s.omega_rad_s[L]),
            world_m: s.pose.world(&self.ground),
            pitch_rad,
            roll_rad,
            battery_power_w: u[R] * s.current_a[R] + u[L] * s.current_a[L],
            input_rejected: rejected,
        }
    }

    /// The load torque on each wheel from gravity and Coulomb friction at
    /// this state, N·m (positive opposing forward rotation).
    #[inline]
    fn load_nm(&self, omega: [f64; 2], sin_heading: f64, cos_heading: f64) -> [f64; 2] {
        let d = &self.derived;
        // cos(ψ − α) by the angle-difference identity, with α's trig cached.
        let sin_pitch = self.sin_slope * (cos_heading * self.cos_uphill + sin_heading * self.sin_uphill);
        let grav = d.gravity_per_sin_pitch_nm * sin_pitch;
        let coul = d.coulomb_flat_nm * self.cos_slope;
        let eps = self.params.coulomb_eps_rad_s;
        [grav + coul * friction_sign(omega[R], eps), grav + coul * friction_sign(omega[L], eps)]
    }

    /// `deriv` with the heading's sine and cosine from those at a nearby
    /// heading `base` (the sub-step's start).
    #[inline]
    fn deriv_near(&self, x: &[f64; N], u: [f64; 2], td: [f64; 2], base: (f64, (f64, f64))) -> [f64; N] {
        self.deriv_with(x, u, td, trig_near(x[8], base))
    }

    fn deriv_with(&self, x: &[f64; N], u: [f64; 2], td: [f64; 2], (sp, cp): (f64, f64)) -> [f64; N] {
        let p = &self.params;
        let d = &self.derived;
        let i = [x[0], x[1]];
        let w = [x[2], x[3]];
        if self.on_blocks {
            let a = |s: usize| (p.k_nm_per_a * i[s] - d.viscous_total_nm_s_per_rad * w[s] - td[s]) * self.blocks_inertia_inv;
            return [
                (u[R] - self.ra_ohm[R] * i[R] - p.k_nm_per_a * w[R]) / p.la_h,
                (u[L] - self.ra_ohm[L] * i[L] - p.k_nm_per_a * w[L]) / p.la_h,
                a(R),
                a(L),
                w[R],
                w[L],
                0.0,
                0.0,
                0.0,
            ];
        }
        let load = self.load_nm(w, sp, cp);
        let net = [
            p.k_nm_per_a * i[R] - d.viscous_total_nm_s_per_rad * w[R] - load[R] - td[R],
            p.k_nm_per_a * i[L] - d.viscous_total_nm_s_per_rad * w[L] - load[L] - td[L],
        ];
        let wdot = d.me_inv_mul(net);
        let v = 0.5 * p.wheel_radius_m * (w[R] + w[L]);
        [
            (u[R] - self.ra_ohm[R] * i[R] - p.k_nm_per_a * w[R]) / p.la_h,
            (u[L] - self.ra_ohm[L] * i[L] - p.k_nm_per_a * w[L]) / p.la_h,
            wdot[R],
            wdot[L],
            w[R],
            w[L],
            v * cp,
            v * sp,
            p.wheel_radius_m / p.track_width_m * (w[R] - w[L]),
        ]
    }
}

/// `(sin ψ, cos ψ)` from those at a nearby `ψ0`: rotated by δ = ψ − ψ0
/// with sin δ and cos δ from their series, exact to rounding for |δ| below
/// 0.01 rad (the terms left out are under δ⁷/5040 ≈ 2·10⁻¹⁸; a sub-step turns
/// the chair by under 0.001 rad); otherwise computed directly. It saves
/// three of the four sine-cosine pairs of each RK4 sub-step (a third of
/// the lockstep simulator's time went to them).
#[inline]
fn trig_near(psi: f64, (psi0, (s0, c0)): (f64, (f64, f64))) -> (f64, f64) {
    let d = psi - psi0;
    if d == 0.0 {
        return (s0, c0);
    }
    if d.abs() >= 0.01 {
        return psi.sin_cos();
    }
    let d2 = d * d;
    let sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0));
    let cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0));
    (s0 * cd + c0 * sd, c0 * cd - s0 * sd)
}

#[inline]
fn axpy(x: &[f64; N], a: f64, k: &[f64; N]) -> [f64; N] {
    let mut out = *x;
    for j in 0..N {
        out[j] += a * k[j];
    }
    out
}

/// The analytic steady state of one motor driving its wheel at constant
/// speed under a constant load (no acceleration, so no inertia and no
/// coupling): `k i = (B + μv) ω + τ_load`, `u = Ra i + k ω`. Returns the
/// speed for a voltage and load torque.
pub fn steady_speed_rad_s(params: &Params, voltage_v: f64, load_nm: f64) -> f64 {
    let d = params.derived();
    let k = params.k_nm_per_a;
    // u = Ra (bv ω + τ)/k + k ω  →  ω = (u − Ra τ / k) / (Ra bv / k + k)
    (voltage_v - params.ra_ohm * load_nm / k) / (params.ra_ohm * d.viscous_total_nm_s_per_rad / k + k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_blocks_each_wheel_is_a_free_first_order_motor_and_the_chassis_stays() {
        let p = Params::TABLE_1;
        let mut plant = Plant::new(p, Ground::from_degrees(4.0, 0.0), 8);
        plant.set_on_blocks(true);
        for _ in 0..20_000 {
            plant.step(PlantInput { voltage_v: [12.0, -6.0], disturbance_nm: [0.0; 2] }, 1e-3);
        }
        let s = plant.state();
        // Steady state: k i = bv ω, u = Ra i + k ω (no load, no coupling, no slope).
        let bv = p.b_nm_s_per_rad + p.mu_viscous_nm_s_per_rad;
        let w = |u: f64| u / (p.ra_ohm * bv / p.k_nm_per_a + p.k_nm_per_a);
        assert!((s.omega_rad_s[R] - w(12.0)).abs() < 1e-6 && (s.omega_rad_s[L] - w(-6.0)).abs() < 1e-6, "{s:?}");
        assert_eq!(s.pose, Pose::default());
    }

    #[test]
    fn trig_near_agrees_with_sin_cos_to_rounding() {
        for psi0 in [0.0, 0.3, -1.2, 2.9, 100.0] {
            let base = (psi0, f64::sin_cos(psi0));
            for d in [0.0, 1e-9, 1.5e-4, -7e-4, 0.0099, 0.02] {
                let (s, c) = trig_near(psi0 + d, base);
                let (s1, c1) = (psi0 + d).sin_cos();
                assert!((s - s1).abs() < 4e-16 && (c - c1).abs() < 4e-16, "{psi0} {d}: {s} {s1} {c} {c1}");
            }
        }
    }

    fn run(plant: &mut Plant, u: [f64; 2], seconds: f64, dt: f64) -> PlantOutput {
        let mut out = plant.output();
        for _ in 0..(seconds / dt).round() as usize {
            out = plant.step(PlantInput { voltage_v: u, disturbance_nm: [0.0; 2] }, dt);
        }
        out
    }

    #[test]
    fn constant_voltage_reaches_the_analytic_steady_speed() {
        let p = Params::TABLE_1;
        let mut plant = Plant::new(p, Ground::FLAT, 4);
        let out = run(&mut plant, [12.0, 12.0], 12.0, 1e-3);
        let load = p.derived().coulomb_flat_nm; // full Coulomb at speed
        let w = steady_speed_rad_s(&p, 12.0, load);
        for wheel in [R, L] {
            assert!((out.state.omega_rad_s[wheel] - w).abs() < 1e-6, "{} vs {w}", out.state.omega_rad_s[wheel]);
        }
        assert!(out.phidot_rad_s.abs() < 1e-12);
        assert!((out.v_m_s - w * p.wheel_radius_m).abs() < 1e-6);
    }

    #[test]
    fn straight_up_a_ramp_climbs_at_the_slope() {
        let p = Params::TABLE_1;
        let g = Ground::from_degrees(4.0, 0.0);
        let mut plant = Plant::new(p, g, 4);
        let out = run(&mut plant, [20.0, 20.0], 15.0, 1e-3);
        let [x, y, z] = out.world_m;
        assert!(y.abs() < 1e-9);
        assert!(x > 1.0);
        assert!(((z / x).atan().to_degrees() - 4.0).abs() < 1e-9);
        // The gravity load shows in the steady speed.
        let load = p.derived().coulomb_flat_nm * g.slope_rad.cos() + p.derived().gravity_per_sin_pitch_nm * g.slope_rad.sin();
        let w = steady_speed_rad_s(&p, 20.0, load);
        assert!((out.state.omega_rad_s[R] - w).abs() < 1e-6);
        assert!((out.pitch_rad.to_degrees() - 4.0).abs() < 1e-9);
    }

    #[test]
    fn pure_rotation_leaves_x_and_y_fixed() {
        let mut plant = Plant::new(Params::TABLE_1, Ground::FLAT, 4);
        let out = run(&mut plant, [6.0, -6.0], 5.0, 1e-3);
        assert!(out.world_m[0].abs() < 1e-12 && out.world_m[1].abs() < 1e-12, "{:?}", out.world_m);
        assert!(out.state.pose.heading_rad > 1.0);
        assert!(out.v_m_s.abs() < 1e-12);
    }

    #[test]
    fn off_diagonal_coupling_moves_the_other_wheel() {
        // Torque on the right wheel only accelerates the left one too,
        // through M̄₁₂ (negative here, so the left wheel turns backwards).
        let mut plant = Plant::new(Params { mu_coulomb: 0.0, ..Params::TABLE_1 }, Ground::FLAT, 4);
        let out = plant.step(PlantInput { voltage_v: [24.0, 0.0], disturbance_nm: [0.0; 2] }, 5e-3);
        assert!(out.state.omega_rad_s[R] > 0.0);
        assert!(out.state.omega_rad_s[L] > 0.0, "M̄12 < 0 means M_e⁻¹ off-diagonal > 0");
    }

    #[test]
    fn voltage_is_clamped_and_nan_rejected() {
        let mut plant = Plant::new(Params::TABLE_1, Ground::FLAT, 4);
        let out = plant.step(PlantInput { voltage_v: [100.0, f64::NAN], disturbance_nm: [0.0; 2] }, 1e-3);
        assert_eq!(out.voltage_v, [24.0, 0.0]);
        assert!(out.input_rejected);
        assert!(out.state.is_finite());
        let before = plant.state();
        let out = plant.step(PlantInput::default(), f64::NAN);
        assert!(out.input_rejected);
        assert_eq!(plant.state(), before);
    }

    #[test]
    fn energy_balance_holds() {
        // Battery energy = dissipation + stored kinetic and magnetic energy.
        let p = Params { mu_coulomb: 0.0, ..Params::TABLE_1 };
        let mut plant = Plant::new(p, Ground::FLAT, 8);
        let dt = 1e-3;
        let mut e_batt = 0.0;
        let mut e_diss = 0.0;
        for _ in 0..3000 {
            let s0 = plant.state();
            let out = plant.step(PlantInput { voltage_v: [15.0, 9.0], disturbance_nm: [0.0; 2] }, dt);
            e_batt += out.battery_power_w * dt;
            let s1 = out.state;
            for w in 0..2 {
                let i = 0.5 * (s0.current_a[w] + s1.current_a[w]);
                let om = 0.5 * (s0.omega_rad_s[w] + s1.omega_rad_s[w]);
                e_diss += (p.ra_ohm * i * i + (p.b_nm_s_per_rad + p.mu_viscous_nm_s_per_rad) * om * om) * dt;
            }
        }
        let s = plant.state();
        let d = p.derived();
        let w = s.omega_rad_s;
        let me_w = d.me_mul(w);
        let kinetic = 0.5 * (w[0] * me_w[0] + w[1] * me_w[1]);
        let magnetic = 0.5 * p.la_h * (s.current_a[0].powi(2) + s.current_a[1].powi(2));
        let rel = (e_batt - e_diss - kinetic - magnetic).abs() / e_batt;
        assert!(rel < 1e-3, "energy mismatch {rel}");
    }
}
