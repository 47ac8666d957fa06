//! A CiA 402 drive on a wheel on a stand: Table 1's gearmotor (J, B, no
//! load) under the drive's bridge, its armature integrated exactly over
//! each period at the voltage the drive sets. The bench binary and the
//! python-canopen check drive two of these; what the drive sensed is kept
//! as the truth its PDOs are checked against.

use super::drive::{Cia402Drive, Motor, Sensed};
use can_proto::Frame;

/// Table 1's gearmotor at the wheel.
pub const TABLE_1_MOTOR: Motor = Motor { ra_ohm: 2.2, la_h: 1.67e-3, k_nm_per_a: 2.89 };
/// Table 1's wheel inertia at the motor, kg·m².
pub const TABLE_1_J_KG_M2: f64 = 0.31;
/// Table 1's viscous friction, N·m·s/rad.
pub const TABLE_1_B_NM_S: f64 = 0.48;

/// One drive and its wheel.
#[derive(Debug, Clone)]
pub struct Stand {
    /// The drive.
    pub drive: Cia402Drive,
    /// Armature current, A.
    pub current_a: f64,
    /// Wheel speed, rad/s.
    pub omega_rad_s: f64,
    /// Wheel angle, rad.
    pub position_rad: f64,
    /// The supply, V.
    pub supply_v: f64,
    /// What the drive sensed at the start of the last period.
    pub sensed: Sensed,
}

impl Stand {
    /// Node `node`'s drive at power-on, its wheel at rest, a 24 V supply.
    pub fn new(node: u8) -> Stand {
        Stand {
            drive: Cia402Drive::new(node, TABLE_1_MOTOR),
            current_a: 0.0,
            omega_rad_s: 0.0,
            position_rad: 0.0,
            supply_v: 24.0,
            sensed: Sensed::default(),
        }
    }

    /// One period of `dt_s` from `t_s`: the drive's step, then the wheel
    /// at the voltage it set. Returns the bridge voltage.
    pub fn period(&mut self, t_s: f64, dt_s: f64) -> f64 {
        self.sensed =
            Sensed { omega_rad_s: self.omega_rad_s, current_a: self.current_a, position_rad: self.position_rad, supply_v: self.supply_v };
        let u = self.drive.step(t_s, dt_s, self.sensed);
        let m = TABLE_1_MOTOR;
        let a = (-m.ra_ohm * dt_s / m.la_h).exp();
        let i_end = a * self.current_a + (1.0 - a) * (u - m.k_nm_per_a * self.omega_rad_s) / m.ra_ohm;
        let i_mean = 0.5 * (self.current_a + i_end);
        self.current_a = i_end;
        self.omega_rad_s += dt_s * (m.k_nm_per_a * i_mean - TABLE_1_B_NM_S * self.omega_rad_s) / TABLE_1_J_KG_M2;
        self.position_rad += dt_s * self.omega_rad_s;
        u
    }

    /// Hears a frame at `t_s`.
    pub fn hear(&mut self, f: &Frame, t_s: f64) {
        self.drive.hear(f, t_s);
    }
}

/// A frame in cansend's form, `ID#HEX` (`123#0102`, `080#`): the
/// contract's log parser reads it ([`can_proto::log::parse_cansend`]); only
/// 11-bit data frames are the bench's.
pub fn parse_frame(s: &str) -> Result<Frame, String> {
    let f = can_proto::log::parse_cansend(s).map_err(|e| format!("`{s}`: {e}"))?;
    f.to_frame().ok_or_else(|| format!("`{s}`: not an 11-bit data frame"))
}

/// `ID#HEX` of a frame ([`can_proto::encode::write_cansend`]).
pub fn format_frame(f: &Frame) -> String {
    let mut s = String::new();
    let _ = can_proto::encode::write_cansend(&mut s, f);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_parse_and_print_and_bad_ones_say_why() {
        for s in ["080#", "202#F401", "602#2F60600A00000000"] {
            assert_eq!(format_frame(&parse_frame(s).unwrap()), s);
        }
        for (bad, why) in [
            ("12", "bad identifier"),
            ("800#", "bad identifier"),
            ("1G0#", "bad identifier"),
            ("100#0", "bad data"),
            ("100#zz", "bad data"),
            ("100#aé0", "bad data"),
            ("100#R", "not an 11-bit data frame"),
            ("12345678#00", "not an 11-bit data frame"),
            ("100##100", "CAN FD"),
            ("100#000000000000000000", "more than 8 bytes"),
        ] {
            let e = parse_frame(bad).unwrap_err();
            assert!(e.starts_with(&format!("`{bad}`: ")) && e.contains(why), "{bad}: {e}");
        }
    }
}
