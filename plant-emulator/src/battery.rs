//! The battery: its open-circuit voltage at the state of charge, the sag
//! across its internal resistance, and the charge drawn or regenerated.

use crate::Emulator;

impl Emulator {
    /// The bridges' supply now: the open-circuit voltage at the state of
    /// charge less the internal resistance's drop at the last period's
    /// battery current (regenerated power raises it, to the open circuit).
    pub fn supply_v(&self) -> f64 {
        let c = &self.cfg;
        let v_oc = self.open_circuit_v();
        if c.battery_internal_resistance_ohm <= 0.0 {
            return v_oc;
        }
        let i_batt = (self.last_row.battery_power_w / v_oc).max(0.0);
        (v_oc - c.battery_internal_resistance_ohm * i_batt).max(0.0)
    }

    /// The battery's open-circuit voltage at its state of charge:
    /// `battery_v × (0.9 + 0.1 × soc)`.
    pub fn open_circuit_v(&self) -> f64 {
        self.plant.params().battery_v * (0.9 + 0.1 * self.soc)
    }

    /// The battery's state of charge, 0-1.
    pub fn state_of_charge(&self) -> f64 {
        self.soc
    }

    /// The charge drawn over a period of `dt_s` at `battery_power_w` comes
    /// off the state of charge (regeneration puts it back, up to full).
    pub(crate) fn drain_battery(&mut self, battery_power_w: f64, dt_s: f64) {
        let cap = self.cfg.battery_capacity_ah;
        if cap > 0.0 && battery_power_w.is_finite() {
            let i_a = battery_power_w / self.supply_v().max(1.0);
            self.soc = (self.soc - i_a * dt_s / (cap * 3600.0)).clamp(0.0, 1.0);
        }
    }
}
