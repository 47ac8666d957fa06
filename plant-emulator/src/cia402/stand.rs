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

/// A frame in candump's compact form, `ID#HEX` (`123#0102`, `080#`).
pub fn parse_frame(s: &str) -> Result<Frame, String> {
    let (id, hex) = s.split_once('#').ok_or_else(|| format!("`{s}`: not ID#HEX"))?;
    let id = u16::from_str_radix(id, 16).map_err(|e| format!("`{s}`: identifier `{id}`: {e}"))?;
    if hex.len() % 2 != 0 || hex.len() > 16 {
        return Err(format!("`{s}`: data `{hex}` is not 0–8 whole bytes"));
    }
    let mut bytes = [0u8; 8];
    for (k, b) in bytes.iter_mut().take(hex.len() / 2).enumerate() {
        let pair = hex.get(2 * k..2 * k + 2).ok_or_else(|| format!("`{s}`: data `{hex}` is not hex"))?;
        *b = u8::from_str_radix(pair, 16).map_err(|e| format!("`{s}`: data byte `{pair}`: {e}"))?;
    }
    Frame::new(id, &bytes[..hex.len() / 2]).ok_or_else(|| format!("`{s}`: identifier {id:#x} is past 0x7FF"))
}

/// `ID#HEX` of a frame.
pub fn format_frame(f: &Frame) -> String {
    let mut s = format!("{:03X}#", f.id);
    for b in f.bytes() {
        s.push_str(&format!("{b:02X}"));
    }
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
            ("12", "not ID#HEX"),
            ("800#", "past 0x7FF"),
            ("1G#", "identifier"),
            ("1#0", "whole bytes"),
            ("1#zz", "data byte"),
            ("1#aé0", "not hex"),
        ] {
            let e = parse_frame(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
        assert!(parse_frame("1#000000000000000000").is_err(), "nine bytes");
    }
}
