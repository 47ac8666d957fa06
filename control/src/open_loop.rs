//! Open-loop control ("MA" in the paper): the voltage that the static model
//! says gives the demanded wheel speed, with the model's known load, and no
//! feedback of speed or current.

use super::{ControlInput, ControlOutput, ModelLoad, input_is_finite};
use epw_model::Params;

/// `u = Ra/k · (τ_load(ω_ref) + (B + μv) ω_ref) + k ω_ref` for each wheel.
#[derive(Debug, Clone, Copy)]
pub struct OpenLoopController {
    ra_over_k: f64,
    k: f64,
    viscous: f64,
    battery_v: f64,
    load: ModelLoad,
}

impl OpenLoopController {
    /// An open-loop controller for these parameters.
    pub fn new(params: &Params) -> OpenLoopController {
        let d = params.derived();
        OpenLoopController {
            ra_over_k: params.ra_ohm / params.k_nm_per_a,
            k: params.k_nm_per_a,
            viscous: d.viscous_total_nm_s_per_rad,
            battery_v: params.battery_v,
            load: ModelLoad::new(params, &d),
        }
    }

    /// One step. Only the reference and the inclinometer are used.
    #[inline]
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> ControlOutput {
        if !input_is_finite(input, dt_s) {
            return ControlOutput::REJECTED;
        }
        let w = input.reference.omega_rad_s;
        let m = &input.measurement;
        let load = self.load.torque_nm(w, m.pitch_rad, m.roll_rad);
        let mut u = [0.0; 2];
        for i in 0..2 {
            u[i] = self.ra_over_k * (load[i] + self.viscous * w[i]) + self.k * w[i];
        }
        ControlOutput::saturate(u, input.supply_v.unwrap_or([self.battery_v; 2]), load)
    }
}
