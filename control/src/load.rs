//! The load torque the model knows about: gravity on the ramp from the
//! inclinometer and Coulomb rolling friction (Eq. 16), per wheel.

use epw_model::{Derived, Params, friction_sign};

/// The model's known load, evaluated from measured pitch and roll.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelLoad {
    gravity_per_sin_pitch_nm: f64,
    coulomb_flat_nm: f64,
    eps_rad_s: f64,
}

impl ModelLoad {
    /// The load model for these parameters.
    pub fn new(params: &Params, derived: &Derived) -> ModelLoad {
        ModelLoad {
            gravity_per_sin_pitch_nm: derived.gravity_per_sin_pitch_nm,
            coulomb_flat_nm: derived.coulomb_flat_nm,
            eps_rad_s: params.coulomb_eps_rad_s,
        }
    }

    /// The load on each wheel `[R, L]`, N·m, positive opposing forward
    /// rotation, when the wheels turn at `omega_rad_s` and the chassis is at
    /// `pitch_rad`, `roll_rad`. The ground's normal force is
    /// `m g cos φ` with `cos φ = √(1 − sin²pitch − sin²roll)`.
    #[inline]
    pub fn torque_nm(&self, omega_rad_s: [f64; 2], pitch_rad: f64, roll_rad: f64) -> [f64; 2] {
        let sp = pitch_rad.sin();
        let sr = roll_rad.sin();
        let cos_slope = (1.0 - sp * sp - sr * sr).max(0.0).sqrt();
        let grav = self.gravity_per_sin_pitch_nm * sp;
        let coul = self.coulomb_flat_nm * cos_slope;
        [grav + coul * friction_sign(omega_rad_s[0], self.eps_rad_s), grav + coul * friction_sign(omega_rad_s[1], self.eps_rad_s)]
    }
}
