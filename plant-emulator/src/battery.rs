//! The battery: its open-circuit voltage at the state of charge, the sag
//! across its internal resistance, and the charge drawn or regenerated.

use crate::Emulator;

impl Emulator {
    /// The bridges' supply now: the open-circuit voltage at the state of
    /// charge less the internal resistance's drop at the battery current
    /// that delivers the last period's power (regenerated power does not
    /// raise it above the open circuit).
    pub fn supply_v(&self) -> f64 {
        let c = &self.cfg;
        let v_oc = self.open_circuit_v();
        v_oc - c.battery_internal_resistance_ohm * battery_current_a(v_oc, c.battery_internal_resistance_ohm, self.last_row.battery_power_w)
    }

    /// The battery's current now, A (0 while the bridges regenerate).
    pub fn battery_current_a(&self) -> f64 {
        battery_current_a(self.open_circuit_v(), self.cfg.battery_internal_resistance_ohm, self.last_row.battery_power_w)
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
            let i_a = if battery_power_w >= 0.0 {
                battery_current_a(self.open_circuit_v(), self.cfg.battery_internal_resistance_ohm, battery_power_w)
            } else {
                battery_power_w / self.open_circuit_v().max(1.0)
            };
            self.soc = (self.soc - i_a * dt_s / (cap * 3600.0)).clamp(0.0, 1.0);
        }
    }
}

/// The current a battery of open-circuit `v_oc` and internal resistance
/// `r_ohm` gives to deliver `power_w` at its terminals: the smaller root of
/// `r·i² − v_oc·i + p = 0` (the terminal voltage is `p / i`, not `v_oc`:
/// docs/model.md, "Battery"); beyond the battery's largest power
/// (`v_oc² / 4r`, at half the open circuit) the current of that point.
/// 0 for regenerated power (it charges the battery; the supply is held at
/// the open circuit).
pub fn battery_current_a(v_oc: f64, r_ohm: f64, power_w: f64) -> f64 {
    if power_w.is_nan() || power_w <= 0.0 || v_oc.is_nan() || v_oc <= 0.0 {
        return 0.0;
    }
    if r_ohm.is_nan() || r_ohm <= 0.0 {
        return power_w / v_oc;
    }
    let disc = v_oc * v_oc - 4.0 * r_ohm * power_w;
    if disc <= 0.0 {
        return v_oc / (2.0 * r_ohm);
    }
    // The smaller root, in the form that does not cancel for small r·p.
    2.0 * power_w / (v_oc + disc.sqrt())
}

#[cfg(test)]
mod tests {
    use super::battery_current_a;

    #[test]
    fn the_current_delivers_the_power_at_the_sagged_terminal() {
        let (v_oc, r) = (24.0, 0.25);
        for p in [1.0, 100.0, 400.0, 570.0] {
            let i = battery_current_a(v_oc, r, p);
            let v = v_oc - r * i;
            assert!((v * i - p).abs() < 1e-9 * p.max(1.0), "p {p}: {v} V × {i} A");
            assert!(v > v_oc / 2.0);
        }
        // Beyond the largest power (576 W): the current of that point.
        assert_eq!(battery_current_a(v_oc, r, 1000.0), 48.0);
        // No resistance: p / v; regeneration and nonsense: none.
        assert_eq!(battery_current_a(v_oc, 0.0, 240.0), 10.0);
        assert_eq!(battery_current_a(v_oc, r, -50.0), 0.0);
        assert_eq!(battery_current_a(v_oc, r, f64::NAN), 0.0);
    }
}
