//! Any message of the table from its signals' physical values, by name: the
//! bench tools' encoder (`epw encode`). The typed codecs in
//! [`crate::messages`] stay the real-time path; this one reads the same
//! table, so the two cannot disagree (tested against every typed codec).

use crate::defs::MessageDef;
use crate::e2e;
use crate::frame::Frame;
use crate::signal::{SignalDef, round};

/// Why a frame could not be made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EncodeError<'a> {
    /// The message has no signal of this name.
    UnknownSignal(&'a str),
    /// The CRC and alive counter are written by the E2E protection, not by hand.
    ProtectionSignal(&'static str),
    /// The value is not a finite number.
    NotFinite(&'static str),
    /// The value is outside the signal's range.
    OutOfRange {
        /// The signal.
        signal: &'static str,
        /// The value given.
        value: f64,
        /// Its smallest valid value.
        min: f64,
        /// Its largest valid value.
        max: f64,
    },
    /// The same signal was given twice.
    Repeated(&'static str),
    /// The alive counter runs 0..=14.
    CounterRange(u8),
}

impl core::fmt::Display for EncodeError<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EncodeError::UnknownSignal(s) => write!(f, "no signal `{s}` in this message"),
            EncodeError::ProtectionSignal(s) => write!(f, "`{s}` is written by the E2E protection (use --counter for the alive counter)"),
            EncodeError::NotFinite(s) => write!(f, "`{s}`: not a finite number"),
            EncodeError::OutOfRange { signal, value, min, max } => write!(f, "`{signal}` = {value} is outside [{min}, {max}]"),
            EncodeError::Repeated(s) => write!(f, "`{s}` given twice"),
            EncodeError::CounterRange(c) => write!(f, "alive counter {c} is outside 0..=14 (E2E Profile 1)"),
        }
    }
}

/// Whether a signal is the E2E protection's own (CRC, alive counter).
pub fn is_protection(def: &MessageDef, s: &SignalDef) -> bool {
    def.data_id.is_some() && (s.name == crate::defs::CRC.name || s.name == crate::defs::COUNTER.name)
}

/// The frame of `def` with the given signals (physical values, each within
/// its range and written at the signal's resolution; the others zero), the
/// alive counter `counter` and a valid CRC for protected messages.
pub fn encode<'a>(def: &MessageDef, values: &[(&'a str, f64)], counter: u8) -> Result<Frame, EncodeError<'a>> {
    if counter >= crate::e2e::COUNTER_VALUES {
        return Err(EncodeError::CounterRange(counter));
    }
    let mut word = 0u64;
    let mut given = 0u64;
    for &(name, value) in values {
        let (i, s) = def.signals.iter().enumerate().find(|(_, s)| s.name == name).ok_or(EncodeError::UnknownSignal(name))?;
        if is_protection(def, s) {
            return Err(EncodeError::ProtectionSignal(s.name));
        }
        if given & (1 << i) != 0 {
            return Err(EncodeError::Repeated(s.name));
        }
        given |= 1 << i;
        if !value.is_finite() {
            return Err(EncodeError::NotFinite(s.name));
        }
        // In raw units, as the receiver checks it, so a limit is accepted exactly.
        let raw = round((value - s.offset) / s.scale);
        let lo = round((s.min - s.offset) / s.scale);
        let hi = round((s.max - s.offset) / s.scale);
        if raw < lo.min(hi) || raw > hi.max(lo) {
            return Err(EncodeError::OutOfRange { signal: s.name, value, min: s.min, max: s.max });
        }
        s.put_raw(&mut word, raw as i64);
    }
    let mut data = word.to_le_bytes();
    e2e::protect(def, &mut data, counter);
    let mut frame = Frame { id: def.id, len: def.dlc, data: [0; 8] };
    frame.data[..def.dlc as usize].copy_from_slice(&data[..def.dlc as usize]);
    Ok(frame)
}

/// Writes `frame` in `cansend` syntax: `123#0A0B0C`.
pub fn write_cansend(out: &mut impl core::fmt::Write, frame: &Frame) -> core::fmt::Result {
    write!(out, "{:03X}#", frame.id)?;
    for b in frame.bytes() {
        write!(out, "{b:02X}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::defs;
    use crate::messages::*;

    #[test]
    fn agrees_with_every_typed_codec() {
        let j = Joystick { counter: 7, x: -0.25, y: 0.5, reset_button: true, profile_button: false, autonomy_button: false };
        let f = encode(&defs::JOYSTICK, &[("X", -0.25), ("Y", 0.5), ("ButtonReset", 1.0)], 7).unwrap();
        assert_eq!(f, j.encode());
        let e = EmergencyStop { counter: 3, source: 4, reason: StopReason::Button };
        let f = encode(&defs::EMERGENCY_STOP, &[("Source", 4.0), ("Reason", StopReason::Button.code() as f64)], 3).unwrap();
        assert_eq!(f, e.encode());
        let v = VoltageCommand { counter: 14, enable: true, release_brake: true, voltage_v: [12.5, -3.25] };
        let f =
            encode(&defs::VOLTAGE_COMMAND, &[("Enable", 1.0), ("ReleaseBrake", 1.0), ("VoltageR", 12.5), ("VoltageL", -3.25)], 14).unwrap();
        assert_eq!(f, v.encode());
        let m = MotorFeedback {
            side: Side::L,
            counter: 0,
            position_counts: 123_456,
            current_a: -4.5,
            flags: DriveFlags { over_current: true, ..DriveFlags::default() },
        };
        let pos = 123_456.0 * core::f64::consts::TAU / defs::COUNTS_PER_REV as f64;
        let f = encode(&defs::MOTOR_FEEDBACK_L, &[("Position", pos), ("Current", -4.5), ("OverCurrent", 1.0)], 0).unwrap();
        assert_eq!(f, m.encode());
        let h = Heartbeat { node: defs::Node::DriveR, state: NmtState::Operational };
        let f = encode(defs::by_id(defs::Node::DriveR.heartbeat_id()).unwrap(), &[("State", h.state as u8 as f64)], 0).unwrap();
        assert_eq!(f, h.encode());
    }

    #[test]
    fn refuses_what_the_receiver_would() {
        let d = &defs::JOYSTICK;
        assert_eq!(encode(d, &[("Z", 0.0)], 0), Err(EncodeError::UnknownSignal("Z")));
        assert_eq!(encode(d, &[("CRC", 1.0)], 0), Err(EncodeError::ProtectionSignal("CRC")));
        assert_eq!(encode(d, &[("AliveCounter", 1.0)], 0), Err(EncodeError::ProtectionSignal("AliveCounter")));
        assert!(matches!(encode(d, &[("X", 1.5)], 0), Err(EncodeError::OutOfRange { signal: "X", .. })));
        assert_eq!(encode(d, &[("X", f64::NAN)], 0), Err(EncodeError::NotFinite("X")));
        assert_eq!(encode(d, &[("X", 0.1), ("X", 0.2)], 0), Err(EncodeError::Repeated("X")));
        assert_eq!(encode(d, &[], 15), Err(EncodeError::CounterRange(15)));
        // The limits themselves are valid.
        assert!(encode(d, &[("X", 1.0), ("Y", -1.0)], 0).is_ok());
    }

    #[test]
    fn cansend_syntax() {
        let f = Frame::new(0x10, &[0x0A, 0xB1, 0x04, 0x01]).unwrap();
        let mut s = heapless_string();
        write_cansend(&mut s, &f).unwrap();
        assert_eq!(s.as_str(), "010#0AB10401");
    }

    /// A small fixed buffer implementing `fmt::Write` (the crate may be `no_std`).
    fn heapless_string() -> Buf {
        Buf { b: [0; 32], n: 0 }
    }
    struct Buf {
        b: [u8; 32],
        n: usize,
    }
    impl Buf {
        fn as_str(&self) -> &str {
            core::str::from_utf8(&self.b[..self.n]).unwrap()
        }
    }
    impl core::fmt::Write for Buf {
        fn write_str(&mut self, s: &str) -> core::fmt::Result {
            let e = self.n + s.len();
            self.b.get_mut(self.n..e).ok_or(core::fmt::Error)?.copy_from_slice(s.as_bytes());
            self.n = e;
            Ok(())
        }
    }
}
