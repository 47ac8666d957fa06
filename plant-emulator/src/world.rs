//! What the world is doing that no sensor reports: the axles' loads and a
//! wheel's lift (dynamic stability), the windings' temperatures. For the
//! sweeps' invariants and the tests, never for the daemon.

use crate::Emulator;

impl Emulator {
    /// The share of the chair's weight on each axle `[drive wheels,
    /// castors]` over the last period, from its slope and acceleration (NaN
    /// before the first; below zero: tipping).
    pub fn axle_loads(&self) -> [f64; 2] {
        self.axle_loads
    }

    /// How far each wheel set is off the ground `[castors, drive wheels]`, m
    /// (above `epw_model::stability::TIP_LIFT_M`: a tip).
    pub fn wheel_lift_m(&self) -> [f64; 2] {
        self.wheel_lift_m
    }

    /// Each winding's temperature `[R, L]`, °C (NaN where the world does not
    /// model its windings).
    pub fn winding_temp_c(&self) -> [f64; 2] {
        self.windings.temp_c
    }
}
