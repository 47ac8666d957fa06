//! The mathematics of the paper "Modelling and controlling of an electric
//! powered wheelchair using the control Lyapunov function": Table 1 as
//! [`Params`], the two DC gearmotors coupled to the chassis (Eq. 16–23), the
//! kinematics on flat or inclined ground (Eq. 1, in its physically consistent
//! form) and a fixed-step integrator.
//!
//! Everything here is pure: no I/O, no clock, no allocation in
//! [`Plant::step`]. The equations and every deviation from the paper are in
//! `docs/model.md`.
//!
//! Wheel-indexed arrays are `[right, left]`; use [`R`] and [`L`].

#![allow(clippy::needless_range_loop)] // index loops read as the equations do

pub mod check;
pub mod envelope;
pub mod geometry;
pub mod joystick;
pub mod params;
pub mod plant;
pub mod scenario;
pub mod stability;
pub mod thermal;
pub mod trace;

pub use check::KeyError;
pub use envelope::Envelope;
pub use geometry::{Ground, Pose};
pub use joystick::JoystickPosition;
pub use params::{Derived, Params};
pub use plant::{Plant, PlantInput, PlantOutput, PlantState};

/// Index of the right wheel in `[f64; 2]` arrays.
pub const R: usize = 0;
/// Index of the left wheel in `[f64; 2]` arrays.
pub const L: usize = 1;

/// A smooth, bounded stand-in for `sign(omega)` used for Coulomb rolling
/// friction: linear inside `|omega| < eps`, saturated outside. Shared by the
/// plant and by every controller that models the load, so both treat zero
/// speed the same way (see `docs/model.md`, "Coulomb friction at zero speed").
#[inline]
pub fn friction_sign(omega_rad_s: f64, eps_rad_s: f64) -> f64 {
    (omega_rad_s / eps_rad_s).clamp(-1.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn friction_sign_is_bounded_and_odd() {
        assert_eq!(friction_sign(10.0, 0.01), 1.0);
        assert_eq!(friction_sign(-10.0, 0.01), -1.0);
        assert_eq!(friction_sign(0.0, 0.01), 0.0);
        assert!((friction_sign(0.005, 0.01) - 0.5).abs() < 1e-12);
        assert!((friction_sign(-0.005, 0.01) + 0.5).abs() < 1e-12);
    }
}
