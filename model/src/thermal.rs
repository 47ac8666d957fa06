//! Warm windings: each motor's winding temperature from an I²t model, and
//! the armature resistance at it (copper: +0.393 %/K). One step serves the
//! emulator (the world's temperature, which sets its Ra) and the daemon
//! (its estimate, from the measured currents and its `[params]`), so the
//! two are the same model and differ only in what they are told.
//! docs/model.md, "Warm windings".
//!
//! `C dT/dt = i² Ra(T) − (T − T_amb) / R_th`, integrated forward per
//! period (τ = R_th·C is minutes; a millisecond step is exact to 1e-5).

use crate::Params;

/// Copper's temperature coefficient of resistance, 1/K.
pub const COPPER_PER_K: f64 = 0.00393;

/// The factor on `ra_ohm` of a winding at `temp_c`, °C (copper).
pub fn ra_scale_at(p: &Params, temp_c: f64) -> f64 {
    1.0 + COPPER_PER_K * (temp_c - p.ra_reference_c)
}

/// The two windings' temperatures `[R, L]`, °C.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Windings {
    /// °C.
    pub temp_c: [f64; 2],
}

impl Windings {
    /// At the ambient temperature of `p`.
    pub fn at_ambient(p: &Params) -> Windings {
        Windings { temp_c: [p.ambient_c; 2] }
    }

    /// Whether `p` models the windings at all (a heat capacity above 0).
    pub fn modelled(p: &Params) -> bool {
        p.winding_heat_capacity_j_per_k > 0.0
    }

    /// The factor on `ra_ohm` at each winding's temperature (1 where the
    /// winding is not modelled).
    pub fn ra_scale(&self, p: &Params) -> [f64; 2] {
        if !Self::modelled(p) {
            return [1.0; 2];
        }
        self.temp_c.map(|t| ra_scale_at(p, t))
    }

    /// One period of `dt_s` carrying `current_a` (non-finite: no heating).
    pub fn step(&mut self, p: &Params, current_a: [f64; 2], dt_s: f64) {
        if !(Self::modelled(p) && dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let scale = self.ra_scale(p);
        for w in 0..2 {
            let i = if current_a[w].is_finite() { current_a[w] } else { 0.0 };
            let heat_w = i * i * p.ra_ohm * scale[w];
            let loss_w = (self.temp_c[w] - p.ambient_c) / p.winding_thermal_resistance_k_per_w;
            self.temp_c[w] += dt_s * (heat_w - loss_w) / p.winding_heat_capacity_j_per_k;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn warm() -> Params {
        Params { winding_heat_capacity_j_per_k: 400.0, winding_thermal_resistance_k_per_w: 0.5, ..Params::TABLE_1 }
    }

    #[test]
    fn a_constant_current_warms_to_its_steady_state_with_its_time_constant() {
        let p = warm();
        let mut w = Windings::at_ambient(&p);
        // 5 A: 55 W at 20 °C; the steady state solves ΔT = R_th i² Ra (1 + αΔT).
        let dt_ss = 0.5 * 25.0 * 2.2 / (1.0 - 0.5 * 25.0 * 2.2 * COPPER_PER_K);
        for _ in 0..(3600 * 100) {
            w.step(&p, [5.0, 0.0], 0.01);
        }
        assert!((w.temp_c[0] - 20.0 - dt_ss).abs() < 0.01, "{:?} for {dt_ss}", w.temp_c);
        assert_eq!(w.temp_c[1], 20.0, "no current, no heat");
        assert!((w.ra_scale(&p)[0] - (1.0 + COPPER_PER_K * dt_ss)).abs() < 1e-4);
        // Not modelled: nothing moves, Ra as given.
        let mut off = Windings::at_ambient(&Params::TABLE_1);
        off.step(&Params::TABLE_1, [10.0; 2], 1.0);
        assert_eq!((off.temp_c, off.ra_scale(&Params::TABLE_1)), ([20.0; 2], [1.0; 2]));
    }
}
