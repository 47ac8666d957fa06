//! Table 1 of the paper as SI parameters, declared once with their validation.

use crate::check::KeyError;
use serde::{Deserialize, Serialize};

/// The wheelchair and user (Table 1), plus the few numbers the paper does not
/// give. All SI. The defaults are Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Armature inductance `La` (Table 1: 1.67 mH).
    pub la_h: f64,
    /// Armature resistance `Ra` (Table 1: 2.2 Ω).
    pub ra_ohm: f64,
    /// Motor constant `k`, torque per amp and back-EMF per rad/s, at the
    /// gearmotor's output shaft (Table 1: 2.89 N·m/A).
    pub k_nm_per_a: f64,
    /// Gearmotor inertia `J` at the output shaft (Table 1: 0.31 kg·m²).
    pub j_kg_m2: f64,
    /// Gearmotor viscous friction `B` (Table 1: 0.48 N·m·s/rad).
    pub b_nm_s_per_rad: f64,
    /// Drive wheel radius `r` (Table 1: 0.20 m).
    pub wheel_radius_m: f64,
    /// Distance between the drive wheels `2d` (Table 1: 0.40 m).
    pub track_width_m: f64,
    /// Total mass `m`, chair plus user (Table 1: 150 kg).
    pub mass_kg: f64,
    /// Wheel plus gearmotor mass `m_w` (Table 1: 5 kg). Informative: it is
    /// already inside `yaw_inertia_kg_m2`.
    pub wheel_mass_kg: f64,
    /// Total yaw moment of inertia `I` about the vertical axis through P0
    /// (Table 1: 6.99 kg·m²).
    pub yaw_inertia_kg_m2: f64,
    /// Wheel moment of inertia about its axle `I_w` (Table 1: 0.38 kg·m²).
    pub wheel_inertia_kg_m2: f64,
    /// Wheel moment of inertia about the vertical axis `I_m` (Table 1:
    /// 0.19 kg·m²). Informative: already inside `yaw_inertia_kg_m2`.
    pub wheel_yaw_inertia_kg_m2: f64,
    /// User moment of inertia about the vertical axis `I_p` (Table 1:
    /// 4.31 kg·m²). Informative: already inside `yaw_inertia_kg_m2`.
    pub user_yaw_inertia_kg_m2: f64,
    /// Acceleration of gravity `g` (Table 1: 9.81 m/s²).
    pub gravity_m_s2: f64,
    /// Coefficient of Coulomb rolling friction `mu_c` (Table 1: 0.01).
    pub mu_coulomb: f64,
    /// Coefficient of viscous friction `mu_v` per wheel. Table 1 prints
    /// "0.61 s/m"; in Eq. 17–18 it multiplies a wheel speed to give a torque,
    /// so its unit is N·m·s/rad (see docs/model.md).
    pub mu_viscous_nm_s_per_rad: f64,
    /// The CLF design constant `C1` (Table 1: 25), the error decay rate.
    pub c1_per_s: f64,
    /// Battery voltage, the saturation limit of each motor voltage (24 V).
    pub battery_v: f64,
    /// Half-width of the linear zone of the Coulomb friction sign at zero
    /// speed (not in the paper; see docs/model.md).
    pub coulomb_eps_rad_s: f64,
    /// Height of the centre of mass (chair and user) above the ground, m
    /// (not in Table 1: 0.50 m, a seated adult on a rear-wheel-drive chair;
    /// docs/model.md, "Dynamic stability").
    pub com_height_m: f64,
    /// The wheelbase: from the drive wheels' axle to the castors', m (not
    /// in Table 1: 0.50 m).
    pub wheelbase_m: f64,
    /// How far ahead of the drive wheels' axle the centre of mass lies, m
    /// (not in Table 1: 0.15 m, 70 % of the weight on the drive wheels on
    /// the flat).
    pub com_ahead_of_axle_m: f64,
    /// Each winding's heat capacity, J/K (not in Table 1; 0: the winding is
    /// not modelled and Ra stays as given, the paper's assumption;
    /// docs/model.md, "Warm windings").
    pub winding_heat_capacity_j_per_k: f64,
    /// Each winding's thermal resistance to the ambient air, K/W.
    pub winding_thermal_resistance_k_per_w: f64,
    /// The ambient temperature, °C (the windings start at it).
    pub ambient_c: f64,
    /// The winding temperature at which `ra_ohm` holds, °C (copper's
    /// resistance rises 0.393 %/K above it).
    pub ra_reference_c: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self::TABLE_1
    }
}

impl Params {
    /// Table 1 of the paper, with a 24 V battery.
    pub const TABLE_1: Params = Params {
        la_h: 1.67e-3,
        ra_ohm: 2.2,
        k_nm_per_a: 2.89,
        j_kg_m2: 0.31,
        b_nm_s_per_rad: 0.48,
        wheel_radius_m: 0.20,
        track_width_m: 0.40,
        mass_kg: 150.0,
        wheel_mass_kg: 5.0,
        yaw_inertia_kg_m2: 6.99,
        wheel_inertia_kg_m2: 0.38,
        wheel_yaw_inertia_kg_m2: 0.19,
        user_yaw_inertia_kg_m2: 4.31,
        gravity_m_s2: 9.81,
        mu_coulomb: 0.01,
        mu_viscous_nm_s_per_rad: 0.61,
        c1_per_s: 25.0,
        battery_v: 24.0,
        coulomb_eps_rad_s: 0.01,
        com_height_m: 0.50,
        wheelbase_m: 0.50,
        com_ahead_of_axle_m: 0.15,
        winding_heat_capacity_j_per_k: 0.0,
        winding_thermal_resistance_k_per_w: 0.5,
        ambient_c: 20.0,
        ra_reference_c: 20.0,
    };

    /// Half the distance between the drive wheels, the paper's `d`.
    pub fn half_track_m(&self) -> f64 {
        0.5 * self.track_width_m
    }

    /// Checks every field: finite, and positive or non-negative as its
    /// physics requires, within sane bounds. The first failure is returned.
    pub fn validate(&self) -> Result<(), KeyError> {
        // (key, value, lower bound, lower inclusive, upper bound)
        let checks: [(&'static str, f64, f64, bool, f64); 26] = [
            ("la_h", self.la_h, 0.0, false, 1.0),
            ("ra_ohm", self.ra_ohm, 0.0, false, 1e3),
            ("k_nm_per_a", self.k_nm_per_a, 0.0, false, 1e3),
            ("j_kg_m2", self.j_kg_m2, 0.0, false, 1e3),
            ("b_nm_s_per_rad", self.b_nm_s_per_rad, 0.0, true, 1e3),
            ("wheel_radius_m", self.wheel_radius_m, 0.0, false, 5.0),
            ("track_width_m", self.track_width_m, 0.0, false, 10.0),
            ("mass_kg", self.mass_kg, 0.0, false, 1e4),
            ("wheel_mass_kg", self.wheel_mass_kg, 0.0, true, 1e3),
            ("yaw_inertia_kg_m2", self.yaw_inertia_kg_m2, 0.0, false, 1e4),
            ("wheel_inertia_kg_m2", self.wheel_inertia_kg_m2, 0.0, true, 1e3),
            ("wheel_yaw_inertia_kg_m2", self.wheel_yaw_inertia_kg_m2, 0.0, true, 1e3),
            ("user_yaw_inertia_kg_m2", self.user_yaw_inertia_kg_m2, 0.0, true, 1e4),
            ("gravity_m_s2", self.gravity_m_s2, 0.0, true, 100.0),
            ("mu_coulomb", self.mu_coulomb, 0.0, true, 1.0),
            ("mu_viscous_nm_s_per_rad", self.mu_viscous_nm_s_per_rad, 0.0, true, 1e3),
            ("c1_per_s", self.c1_per_s, 0.0, false, 1e4),
            ("battery_v", self.battery_v, 0.0, false, 1e3),
            ("coulomb_eps_rad_s", self.coulomb_eps_rad_s, 0.0, false, 10.0),
            ("com_height_m", self.com_height_m, 0.0, false, 5.0),
            ("wheelbase_m", self.wheelbase_m, 0.0, false, 5.0),
            ("com_ahead_of_axle_m", self.com_ahead_of_axle_m, 0.0, true, 5.0),
            ("winding_heat_capacity_j_per_k", self.winding_heat_capacity_j_per_k, 0.0, true, 1e6),
            ("winding_thermal_resistance_k_per_w", self.winding_thermal_resistance_k_per_w, 0.0, false, 100.0),
            ("ambient_c", self.ambient_c, -60.0, true, 80.0),
            ("ra_reference_c", self.ra_reference_c, -60.0, true, 200.0),
        ];
        for (key, value, lo, lo_inclusive, hi) in checks {
            if !value.is_finite() {
                return Err(KeyError::new(key, format!("must be a finite number (got {value})")));
            }
            let above = if lo_inclusive { value >= lo } else { value > lo };
            if !above {
                let rel = if lo_inclusive { "at least" } else { "greater than" };
                return Err(KeyError::new(key, format!("must be {rel} {lo} (got {value})")));
            }
            if value > hi {
                return Err(KeyError::new(key, format!("must be at most {hi} (got {value})")));
            }
        }
        if self.com_ahead_of_axle_m >= self.wheelbase_m {
            return Err(KeyError::new(
                "com_ahead_of_axle_m",
                format!(
                    "the centre of mass must lie between the axles: below wheelbase_m (got {} for {})",
                    self.com_ahead_of_axle_m, self.wheelbase_m
                ),
            ));
        }
        Ok(())
    }

    /// The quantities derived once from the parameters (reduced inertia
    /// matrix and its inverse, lumped friction).
    pub fn derived(&self) -> Derived {
        Derived::new(self)
    }
}

/// Quantities derived from [`Params`] once, so `step` does no division by
/// configuration and no matrix inversion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    /// M̄₁₁ = M̄₂₂ = r²/4 (m + I/d²) + I_w (Eq. 17–18), kg·m².
    pub mbar_diag_kg_m2: f64,
    /// M̄₁₂ = M̄₂₁ = r²/4 (m − I/d²) (Eq. 17–18), kg·m².
    pub mbar_off_kg_m2: f64,
    /// The effective inertia matrix seen by the two motors,
    /// `M_e = M̄ + J·1` (row-major 2×2), kg·m².
    pub me: [[f64; 2]; 2],
    /// Its inverse.
    pub me_inv: [[f64; 2]; 2],
    /// Viscous friction at each wheel, motor plus chassis: `B + mu_v`.
    pub viscous_total_nm_s_per_rad: f64,
    /// Coulomb rolling-friction torque at one wheel on flat ground,
    /// `r/2 · mu_c · m · g` (Eq. 16 shared by the two drive wheels), N·m.
    pub coulomb_flat_nm: f64,
    /// Gravity torque at one wheel per unit `sin(pitch)`: `r/2 · m · g`, N·m.
    pub gravity_per_sin_pitch_nm: f64,
}

impl Derived {
    fn new(p: &Params) -> Self {
        let r2_4 = p.wheel_radius_m * p.wheel_radius_m / 4.0;
        let d = p.half_track_m();
        let i_over_d2 = p.yaw_inertia_kg_m2 / (d * d);
        let diag = r2_4 * (p.mass_kg + i_over_d2) + p.wheel_inertia_kg_m2;
        let off = r2_4 * (p.mass_kg - i_over_d2);
        let a = diag + p.j_kg_m2;
        let det = a * a - off * off;
        Derived {
            mbar_diag_kg_m2: diag,
            mbar_off_kg_m2: off,
            me: [[a, off], [off, a]],
            me_inv: [[a / det, -off / det], [-off / det, a / det]],
            viscous_total_nm_s_per_rad: p.b_nm_s_per_rad + p.mu_viscous_nm_s_per_rad,
            coulomb_flat_nm: 0.5 * p.wheel_radius_m * p.mu_coulomb * p.mass_kg * p.gravity_m_s2,
            gravity_per_sin_pitch_nm: 0.5 * p.wheel_radius_m * p.mass_kg * p.gravity_m_s2,
        }
    }

    /// `M_e · a` for a wheel-acceleration pair.
    #[inline]
    pub fn me_mul(&self, a: [f64; 2]) -> [f64; 2] {
        [self.me[0][0] * a[0] + self.me[0][1] * a[1], self.me[1][0] * a[0] + self.me[1][1] * a[1]]
    }

    /// `M_e⁻¹ · t` for a wheel-torque pair.
    #[inline]
    pub fn me_inv_mul(&self, t: [f64; 2]) -> [f64; 2] {
        [self.me_inv[0][0] * t[0] + self.me_inv[0][1] * t[1], self.me_inv[1][0] * t[0] + self.me_inv[1][1] * t[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_1_is_valid() {
        Params::default().validate().unwrap();
    }

    #[test]
    fn mbar_entries_match_eq_17_18_from_table_1() {
        let d = Params::TABLE_1.derived();
        // r²/4 = 0.01, I/d² = 6.99/0.04 = 174.75
        assert!((d.mbar_diag_kg_m2 - (0.01 * (150.0 + 174.75) + 0.38)).abs() < 1e-12);
        assert!((d.mbar_diag_kg_m2 - 3.6275).abs() < 1e-12);
        assert!((d.mbar_off_kg_m2 - (0.01 * (150.0 - 174.75))).abs() < 1e-12);
        assert!((d.mbar_off_kg_m2 - (-0.2475)).abs() < 1e-12);
        // Eq. 19: the sum of a row is r²/2·m + I_w.
        assert!((d.mbar_diag_kg_m2 + d.mbar_off_kg_m2 - (0.02 * 150.0 + 0.38)).abs() < 1e-12);
        // Eq. 20: the difference is r²·I/(2d²) + I_w.
        assert!((d.mbar_diag_kg_m2 - d.mbar_off_kg_m2 - (0.04 * 6.99 / (2.0 * 0.04) + 0.38)).abs() < 1e-12);
        // The reflected chassis inertia is about ten times the motor's own.
        assert!(d.mbar_diag_kg_m2 / Params::TABLE_1.j_kg_m2 > 10.0);
    }

    #[test]
    fn inverse_is_an_inverse() {
        let d = Params::TABLE_1.derived();
        let x = d.me_inv_mul(d.me_mul([1.25, -0.5]));
        assert!((x[0] - 1.25).abs() < 1e-12 && (x[1] + 0.5).abs() < 1e-12);
    }

    #[test]
    fn validation_names_the_key() {
        let p = Params { mass_kg: -5.0, ..Params::TABLE_1 };
        let e = p.validate().unwrap_err();
        assert_eq!(e.key, "mass_kg");
        assert!(e.reason.contains("-5"), "{e}");
        let p = Params { la_h: f64::NAN, ..Params::TABLE_1 };
        assert_eq!(p.validate().unwrap_err().key, "la_h");
        let p = Params { mu_coulomb: 0.0, ..Params::TABLE_1 };
        p.validate().unwrap();
    }
}
