//! Emergency objects (CiA 301 §7.2.7): eight bytes, the 16-bit error code
//! (CiA 301 Table 21 and CiA 402's drive codes), the error register
//! (object `0x1001`) and five manufacturer bytes. Error code `0x0000`
//! ("error reset or no error") clears a drive's emergency.

use crate::Frame;

/// An emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emcy {
    /// The error code.
    pub error_code: u16,
    /// The error register (`0x1001`): bit 0 generic, 1 current, 2 voltage,
    /// 3 temperature, 4 communication, 5 device profile, 7 manufacturer.
    pub error_register: u8,
    /// Manufacturer-specific bytes.
    pub vendor: [u8; 5],
}

/// The error codes this project sends or names.
pub mod code {
    /// Error reset or no error.
    pub const NO_ERROR: u16 = 0x0000;
    /// Generic error.
    pub const GENERIC: u16 = 0x1000;
    /// Continuous over-current (device output side, CiA 402).
    pub const OVER_CURRENT: u16 = 0x2310;
    /// Short circuit / earth leakage (device output side).
    pub const SHORT_CIRCUIT: u16 = 0x2320;
    /// DC link over-voltage.
    pub const OVER_VOLTAGE: u16 = 0x3210;
    /// DC link under-voltage.
    pub const UNDER_VOLTAGE: u16 = 0x3220;
    /// Excess temperature of the device.
    pub const DEVICE_TEMPERATURE: u16 = 0x4210;
    /// Excess temperature of the drive (motor).
    pub const MOTOR_TEMPERATURE: u16 = 0x4310;
    /// Communication, generic (here: the NMT state left Operational while
    /// the drive made torque).
    pub const COMMUNICATION: u16 = 0x8100;
    /// Communication: CAN overrun (objects lost).
    pub const CAN_OVERRUN: u16 = 0x8110;
    /// Communication: CAN in error passive mode.
    pub const CAN_PASSIVE: u16 = 0x8120;
    /// Communication: life guard or heartbeat error.
    pub const HEARTBEAT: u16 = 0x8130;
    /// Communication: recovered from bus off.
    pub const BUS_OFF_RECOVERED: u16 = 0x8140;
    /// Protocol error: PDO not processed due to length error.
    pub const PDO_LENGTH: u16 = 0x8210;
    /// Following error (CiA 402: velocity or position far from the demand).
    pub const FOLLOWING_ERROR: u16 = 0x8611;
    /// The SYNC stopped (CiA 402 drives' "sync error", here as manufacturer
    /// range of the communication class: the standard has none of its own
    /// below `0x8F00`; drives differ, this emulated one uses `0x8700`).
    pub const SYNC_LOST: u16 = 0x8700;
}

impl Emcy {
    /// The frame from `node`.
    pub fn encode(&self, node: u8) -> Frame {
        let c = self.error_code.to_le_bytes();
        let v = self.vendor;
        Frame { id: super::cob::EMCY + node as u16, len: 8, data: [c[0], c[1], self.error_register, v[0], v[1], v[2], v[3], v[4]] }
    }

    /// The EMCY a frame carries, or `None` when it is not eight bytes.
    pub fn decode(f: &Frame) -> Option<Emcy> {
        if f.len != 8 {
            return None;
        }
        let d = f.data;
        Some(Emcy { error_code: u16::from_le_bytes([d[0], d[1]]), error_register: d[2], vendor: [d[3], d[4], d[5], d[6], d[7]] })
    }

    /// Whether this is the all-clear (`0x0000`).
    pub fn is_reset(&self) -> bool {
        self.error_code == code::NO_ERROR
    }

    /// What the error code means: the exact code where this project names
    /// it, else its class (the code's top byte, CiA 301 Table 21).
    pub fn meaning(error_code: u16) -> &'static str {
        match error_code {
            code::NO_ERROR => "error reset or no error",
            code::OVER_CURRENT => "continuous over-current",
            code::SHORT_CIRCUIT => "short circuit",
            code::OVER_VOLTAGE => "DC link over-voltage",
            code::UNDER_VOLTAGE => "DC link under-voltage",
            code::DEVICE_TEMPERATURE => "device over-temperature",
            code::MOTOR_TEMPERATURE => "motor over-temperature",
            code::COMMUNICATION => "communication error",
            code::CAN_OVERRUN => "CAN overrun",
            code::CAN_PASSIVE => "CAN error passive",
            code::HEARTBEAT => "heartbeat or life guard error",
            code::BUS_OFF_RECOVERED => "recovered from bus off",
            code::PDO_LENGTH => "PDO not processed: length error",
            code::FOLLOWING_ERROR => "following error",
            code::SYNC_LOST => "SYNC lost",
            c => match c >> 8 {
                0x10 => "generic error",
                0x20..=0x23 => "current",
                0x30..=0x33 => "voltage",
                0x40..=0x43 => "temperature",
                0x50 => "device hardware",
                0x60..=0x63 => "device software",
                0x70 => "additional modules",
                0x80..=0x8F => "communication",
                0x90 => "external error",
                0xF0 => "additional functions",
                0xFF => "device specific",
                _ => "unknown error class",
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn emcy_round_trips_and_names_its_code() {
        let e = Emcy { error_code: code::UNDER_VOLTAGE, error_register: 0x05, vendor: [1, 2, 3, 4, 5] };
        let f = e.encode(2);
        assert_eq!(f.id, 0x082);
        assert_eq!(f.bytes(), &[0x20, 0x32, 0x05, 1, 2, 3, 4, 5]);
        assert_eq!(Emcy::decode(&f), Some(e));
        assert_eq!(Emcy::meaning(0x3220), "DC link under-voltage");
        assert_eq!(Emcy::meaning(0x2311), "current");
        assert_eq!(Emcy::meaning(0x0001), "unknown error class");
        assert_eq!(Emcy::decode(&Frame::new(0x82, &[0, 0]).unwrap()), None);
    }
}
