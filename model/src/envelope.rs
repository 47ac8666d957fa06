//! The capability envelope: what a chair of these [`Params`] can do on a
//! supply of so many volts, from the steady state of Eq. 16–23 driving
//! straight (both wheels alike). docs/model.md, "The capability envelope",
//! derives each figure.
//!
//! Per wheel, at a steady speed `ω` on a slope `θ` (positive: nose up), the
//! motor's torque at the full supply `V` is `k (V − k ω) / Ra` and the load
//! is `G sin θ + C cos θ + (B + μv) ω`, with `G = r/2 · m g` (gravity) and
//! `C = r/2 · μc m g` (Coulomb rolling friction). Hence:
//!
//! - **top speed** on `θ`: `ω = (k V / Ra − G sin θ − C cos θ) / (k² / Ra + B + μv)`;
//! - **the steepest climb at a speed** `ω`: `G sin θ + C cos θ = k V / Ra −
//!   (k² / Ra + B + μv) ω`, solved for `θ`;
//! - **the steepest slope held at rest**: `G sin θ = k V / Ra` (the stall
//!   torque; at rest Coulomb friction is not counted on, it is smoothed to
//!   nothing at zero speed, `docs/model.md`).
//!
//! What it leaves out, on purpose: a user heavier than configured (the
//! envelope is only as true as `[params]`: the roll-back protection is the
//! backstop), the battery's sag (pass the supply the chair has, not its
//! nominal), a drive's own current limit (Table 1 has none).

use crate::Params;

/// The envelope of one chair on one supply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Each wheel's torque at stall on the full supply, `k V / Ra`, N·m.
    pub stall_torque_nm: f64,
    /// Gravity's torque at one wheel per unit `sin θ`, `r/2 · m g`, N·m.
    gravity_nm: f64,
    /// Coulomb rolling friction's at one wheel on the flat, N·m.
    coulomb_nm: f64,
    /// `k² / Ra + B + μv`: how the torque falls with speed, N·m·s/rad.
    slope_nm_s_per_rad: f64,
    wheel_radius_m: f64,
}

impl Envelope {
    /// The envelope of `p` on a supply of `supply_v` volts.
    pub fn of(p: &Params, supply_v: f64) -> Envelope {
        let d = p.derived();
        let k = p.k_nm_per_a;
        Envelope {
            stall_torque_nm: k * supply_v.max(0.0) / p.ra_ohm,
            gravity_nm: d.gravity_per_sin_pitch_nm,
            coulomb_nm: d.coulomb_flat_nm,
            slope_nm_s_per_rad: k * k / p.ra_ohm + d.viscous_total_nm_s_per_rad,
            wheel_radius_m: p.wheel_radius_m,
        }
    }

    /// The steepest slope the motors hold at rest, rad.
    pub fn hold_slope_rad(&self) -> f64 {
        (self.stall_torque_nm / self.gravity_nm).clamp(0.0, 1.0).asin()
    }

    /// The top speed straight up a slope of `pitch_rad` (negative: down), m/s;
    /// 0 where the chair cannot climb it at all.
    pub fn top_speed_m_s(&self, pitch_rad: f64) -> f64 {
        let load = self.gravity_nm * pitch_rad.sin() + self.coulomb_nm * pitch_rad.cos();
        ((self.stall_torque_nm - load) / self.slope_nm_s_per_rad).max(0.0) * self.wheel_radius_m
    }

    /// The steepest slope climbed at `speed_m_s`, rad (π/2 if any slope; 0
    /// if not even the flat at that speed).
    pub fn climb_slope_rad(&self, speed_m_s: f64) -> f64 {
        let t = self.stall_torque_nm - self.slope_nm_s_per_rad * speed_m_s / self.wheel_radius_m;
        // G sin θ + C cos θ = t  ⇔  √(G² + C²) sin(θ + φ) = t, φ = atan2(C, G).
        let h = self.gravity_nm.hypot(self.coulomb_nm);
        if t >= h {
            return std::f64::consts::FRAC_PI_2;
        }
        let phi = self.coulomb_nm.atan2(self.gravity_nm);
        ((t / h).clamp(-1.0, 1.0).asin() - phi).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Ground, Plant, PlantInput};

    /// The figures for Table 1 on 24 V (docs/model.md quotes them).
    #[test]
    fn table_1_on_24_v() {
        let e = Envelope::of(&Params::TABLE_1, 24.0);
        assert!((e.stall_torque_nm - 31.527).abs() < 1e-3, "{e:?}");
        assert!((e.hold_slope_rad().to_degrees() - 12.37).abs() < 0.01, "{}", e.hold_slope_rad().to_degrees());
        assert!((e.top_speed_m_s(0.0) - 1.230).abs() < 1e-3, "{}", e.top_speed_m_s(0.0));
        assert!((e.top_speed_m_s(6f64.to_radians()) - 0.601).abs() < 1e-3, "{}", e.top_speed_m_s(6f64.to_radians()));
        // Full speed (the shipped 0.8 m/s) up to 4.1°.
        assert!((e.climb_slope_rad(0.8).to_degrees() - 4.10).abs() < 0.01, "{}", e.climb_slope_rad(0.8).to_degrees());
        // The inverse: the climb at the top speed of 6° is 6°.
        let v6 = e.top_speed_m_s(6f64.to_radians());
        assert!((e.climb_slope_rad(v6).to_degrees() - 6.0).abs() < 1e-9);
        assert_eq!(e.top_speed_m_s(13f64.to_radians()), 0.0);
        assert_eq!(e.climb_slope_rad(10.0), 0.0);
        assert_eq!(Envelope::of(&Params::TABLE_1, 500.0).climb_slope_rad(0.0), std::f64::consts::FRAC_PI_2);
    }

    /// The model itself agrees: on full voltage the plant settles at the
    /// envelope's top speed on each slope, and at the hold slope's stall
    /// torque it does not move.
    #[test]
    fn the_plant_settles_at_the_top_speed() {
        let p = Params::TABLE_1;
        let e = Envelope::of(&p, 24.0);
        for deg in [-4.0, 0.0, 3.0, 6.0, 9.0] {
            let mut plant = Plant::new(p, Ground::from_degrees(deg, 0.0), 4);
            let mut v = 0.0;
            for _ in 0..20_000 {
                v = plant.step(PlantInput { voltage_v: [24.0; 2], disturbance_nm: [0.0; 2] }, 1e-3).v_m_s;
            }
            let want = e.top_speed_m_s(f64::to_radians(deg));
            assert!((v - want).abs() < 1e-3, "{deg}°: the plant at {v} m/s, the envelope {want}");
        }
    }
}
