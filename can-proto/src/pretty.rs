//! Decoding bus traffic for people: `candump` lines to one line per frame
//! with the message name and its signals in units, CRC and alive-counter
//! errors flagged, and counts of everything refused. `epw decode` is a thin
//! shell around [`Decoder`].

use crate::ProtectionCounters;
use crate::defs::{self, MessageDef};
use crate::e2e::{self, AliveChecker, CounterCheck};
use crate::log::{self, LogFrame};
use crate::messages::{DecodeError, Message};
use crate::signal::{SignalDef, word_of};
use std::collections::HashMap;
use std::fmt::Write;

/// Counts over a decoded log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stats {
    /// Lines read.
    pub lines: u64,
    /// Lines that were not frames (reported with their line number).
    pub malformed_lines: u64,
    /// Frames read.
    pub frames: u64,
    /// Frames that decoded as contract messages with no error.
    pub valid: u64,
    /// Extended, remote or FD frames (not part of the contract).
    pub not_contract: u64,
    /// Unknown identifiers.
    pub unknown_id: u64,
    /// CANopen frames (NMT, SYNC, EMCY, SDO, PDO) named by [`crate::canopen::describe`].
    pub canopen: u64,
    /// Of those, frames their kind cannot carry (wrong length, unknown command).
    pub canopen_malformed: u64,
    /// Refused or lost frames, by cause (the scan cycle counts the same).
    pub protection: ProtectionCounters,
    /// Error frames (`candump -e`): the controller's view of the bus.
    pub error_frames: u64,
    /// Of those, bus-off.
    pub bus_off: u64,
}

impl Stats {
    /// Whether any protection error was seen.
    pub fn has_errors(&self) -> bool {
        self.protection.crc_errors
            + self.protection.counter_repeated
            + self.protection.counter_lost
            + self.protection.counter_jumps
            + self.protection.wrong_length
            + self.protection.out_of_range
            + self.canopen_malformed
            > 0
    }
}

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// The line number (1-based).
    pub line: u64,
    /// The timestamp, s since the epoch.
    pub timestamp_s: Option<f64>,
    /// The interface.
    pub interface: String,
    /// The frame as logged.
    pub frame: LogFrame,
    /// The message, when the identifier is in the contract.
    pub def: Option<&'static MessageDef>,
    /// Each signal's physical value, in the definition's order.
    pub values: Vec<f64>,
    /// What was wrong, if anything: CRC, length, range.
    pub error: Option<DecodeError>,
    /// The alive-counter verdict, for protected frames whose CRC was good.
    pub counter: Option<CounterCheck>,
    /// The direction, when the log has it (`candump -x`).
    pub direction: Option<log::Direction>,
    /// A CANopen frame outside the contract, in words.
    pub canopen: Option<String>,
}

impl Record {
    /// Whether the frame is a valid, in-sequence message.
    pub fn is_clean(&self) -> bool {
        (self.def.is_some() || self.canopen.as_deref().is_some_and(|t| !crate::canopen::describe::is_malformed(t)))
            && self.error.is_none()
            && self.counter.is_none_or(|c| matches!(c, CounterCheck::First | CounterCheck::Ok))
    }

    /// The E2E verdict as a short word (`ok`, `crc`, `repeated`, `lost2`, `jump5`, `-`).
    pub fn e2e_word(&self) -> String {
        match (self.error, self.counter) {
            (Some(DecodeError::CrcMismatch { .. }), _) => "crc".into(),
            (_, Some(CounterCheck::Repeated)) => "repeated".into(),
            (_, Some(CounterCheck::Lost { missing })) => format!("lost{missing}"),
            (_, Some(CounterCheck::Jump { delta })) => format!("jump{delta}"),
            (_, Some(_)) => "ok".into(),
            _ => "-".into(),
        }
    }
}

/// Decimal places that show a signal's resolution.
fn decimals(sig: &SignalDef) -> usize {
    if sig.scale >= 1.0 { 0 } else { (-sig.scale.log10()).ceil().clamp(0.0, 9.0) as usize }
}

/// A stateful decoder of candump lines.
#[derive(Debug, Default)]
pub struct Decoder {
    checkers: HashMap<u16, AliveChecker>,
    /// The PDO mappings the log has configured so far.
    pdo_maps: crate::canopen::describe::Mappings,
    /// The counts so far.
    pub stats: Stats,
}

impl Decoder {
    /// A fresh decoder.
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// Reads one line: `Ok(Some(record))` for a frame, `Ok(None)` for a blank
    /// line, `Err` for a malformed one (counted; keep going).
    pub fn feed(&mut self, line_no: u64, line: &str) -> Result<Option<Record>, log::LogError> {
        self.stats.lines += 1;
        let parsed = match log::parse_line(line) {
            Ok(p) => p,
            Err(log::LogError::Empty | log::LogError::Continuation) => return Ok(None),
            Err(e) => {
                self.stats.malformed_lines += 1;
                return Err(e);
            }
        };
        self.stats.frames += 1;
        let mut rec = Record {
            line: line_no,
            timestamp_s: parsed.timestamp_s,
            interface: parsed.interface.to_string(),
            frame: parsed.frame,
            def: None,
            values: Vec::new(),
            error: None,
            counter: None,
            direction: parsed.direction,
            canopen: None,
        };
        if let Some(e) = parsed.frame.error_frame() {
            self.stats.error_frames += 1;
            if e.class & 0x040 != 0 {
                self.stats.bus_off += 1;
            }
            return Ok(Some(rec));
        }
        let Some(frame) = parsed.frame.to_frame() else {
            self.stats.not_contract += 1;
            return Ok(Some(rec));
        };
        let Some(def) = defs::by_id(frame.id) else {
            if let Some(text) = crate::canopen::describe::describe_with(&frame, &mut self.pdo_maps) {
                self.stats.canopen += 1;
                if crate::canopen::describe::is_malformed(&text) {
                    self.stats.canopen_malformed += 1;
                } else {
                    self.stats.valid += 1;
                }
                rec.canopen = Some(text);
                return Ok(Some(rec));
            }
            self.stats.unknown_id += 1;
            rec.error = Some(DecodeError::UnknownId(frame.id));
            return Ok(Some(rec));
        };
        rec.def = Some(def);
        let word = word_of(&frame.data);
        rec.values = def.signals.iter().map(|s| s.physical(word)).collect();
        match Message::decode(&frame) {
            Ok(_) => {}
            Err(e) => {
                if !self.stats.protection.count(&e) {
                    self.stats.unknown_id += 1;
                }
                rec.error = Some(e);
            }
        }
        let crc_ok = !matches!(rec.error, Some(DecodeError::CrcMismatch { .. } | DecodeError::WrongLength { .. }));
        if def.data_id.is_some()
            && crc_ok
            && let Ok(counter) = e2e::check(def, frame.bytes())
        {
            let c = self.checkers.entry(def.id).or_default().check(counter);
            self.stats.protection.count_alive(c);
            rec.counter = Some(c);
        }
        if rec.is_clean() {
            self.stats.valid += 1;
        }
        Ok(Some(rec))
    }
}

/// One line for people: `(t) iface ID Name  Sig=value unit … [!problems]`.
pub fn format_record(rec: &Record) -> String {
    let mut s = String::new();
    if let Some(t) = rec.timestamp_s {
        let _ = write!(s, "({t:.6}) ");
    }
    let f = &rec.frame;
    let dir = match rec.direction {
        Some(log::Direction::Rx) => " RX",
        Some(log::Direction::Tx) => " TX",
        None => "",
    };
    if let Some(e) = f.error_frame() {
        let _ = write!(s, "{}{dir} ERROR FRAME  {e}", rec.interface);
        return s;
    }
    let id = if f.extended { format!("{:08X}", f.id) } else { format!("{:03X}", f.id) };
    let _ = write!(s, "{}{dir} {} ", rec.interface, id);
    if let Some(text) = &rec.canopen {
        s.push_str(text);
        return s;
    }
    let Some(def) = rec.def else {
        let kind = if f.extended {
            "extended (not in contract)"
        } else if f.remote {
            "remote (not in contract)"
        } else {
            "unknown"
        };
        let _ = write!(s, "{kind} [{}]", f.len);
        for b in &f.data[..(f.len as usize).min(8)] {
            let _ = write!(s, " {b:02X}");
        }
        return s;
    };
    let _ = write!(s, "{:<18}", def.name);
    for (sig, v) in def.signals.iter().zip(&rec.values) {
        if sig.name == "CRC" {
            continue;
        }
        let _ = write!(s, " {}={:.*}", sig.name, decimals(sig), v);
        if !sig.unit.is_empty() {
            let _ = write!(s, " {}", sig.unit);
        }
        // A coded signal's name from its value table (the DBC's VAL_).
        if let Some((_, _, table)) = crate::defs::VALUE_TABLES.iter().find(|(m, n, _)| *m == def.name && *n == sig.name)
            && let Some((_, label)) = table.iter().find(|(raw, _)| f64::from(*raw) == *v)
        {
            let _ = write!(s, " ({label})");
        }
    }
    if let Some(e) = rec.error {
        let _ = write!(s, "  !{e}");
    }
    match rec.counter {
        Some(CounterCheck::Repeated) => s.push_str("  !counter repeated"),
        Some(CounterCheck::Lost { missing }) => {
            let _ = write!(s, "  !counter: {missing} frame(s) lost");
        }
        Some(CounterCheck::Jump { delta }) => {
            let _ = write!(s, "  !counter jumped by {delta}");
        }
        Some(CounterCheck::Invalid) => s.push_str("  !counter 15 (not a counter value)"),
        _ => {}
    }
    s
}

/// The CSV header for a message: `t_s,interface,<signal>_<unit>…,e2e`.
pub fn csv_header(def: &MessageDef) -> String {
    let mut s = String::from("t_s,interface");
    for sig in def.signals {
        let _ = write!(s, ",{}", sig.name);
        if !sig.unit.is_empty() {
            let _ = write!(s, "_{}", sig.unit);
        }
    }
    s.push_str(",e2e");
    s
}

/// One CSV row for a record of `def`.
pub fn csv_row(rec: &Record, def: &MessageDef) -> String {
    let mut s = match rec.timestamp_s {
        Some(t) => format!("{t:.6}"),
        None => String::new(),
    };
    let _ = write!(s, ",{}", rec.interface);
    for (sig, v) in def.signals.iter().zip(&rec.values) {
        let _ = write!(s, ",{:.*}", decimals(sig), v);
    }
    let _ = write!(s, ",{}", rec.e2e_word());
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::VoltageCommand;

    fn log_line(t: f64, f: crate::Frame) -> String {
        let mut s = String::new();
        crate::log::write_line(&mut s, t, "vcan0", &f).unwrap();
        s
    }

    #[test]
    fn decodes_flags_and_counts() {
        let mut d = Decoder::new();
        let mut lines = Vec::new();
        for c in 0..5u8 {
            lines.push(log_line(
                c as f64 * 0.001,
                VoltageCommand { counter: c, enable: true, release_brake: false, voltage_v: [1.5, -2.25] }.encode(),
            ));
        }
        // A repeat, a loss of one, a corrupted CRC, garbage, an unknown ID.
        lines.push(log_line(0.005, VoltageCommand { counter: 4, enable: true, release_brake: false, voltage_v: [1.5, -2.25] }.encode()));
        lines.push(log_line(0.006, VoltageCommand { counter: 6, enable: true, release_brake: false, voltage_v: [1.5, -2.25] }.encode()));
        let mut bad = VoltageCommand { counter: 7, enable: true, release_brake: false, voltage_v: [1.5, -2.25] }.encode();
        bad.data[0] ^= 0x55;
        lines.push(log_line(0.007, bad));
        lines.push("this is not candump".into());
        lines.push("(0.008000) vcan0 123#0102".into());
        let mut out = Vec::new();
        let mut errors = Vec::new();
        for (n, l) in lines.iter().enumerate() {
            match d.feed(n as u64 + 1, l) {
                Ok(Some(r)) => out.push(format_record(&r)),
                Ok(None) => {}
                Err(e) => errors.push((n + 1, e)),
            }
        }
        assert!(
            out[0].contains("VoltageCommand") && out[0].contains("VoltageR=1.500 V") && out[0].contains("VoltageL=-2.250 V"),
            "{}",
            out[0]
        );
        assert!(out[5].contains("!counter repeated"), "{}", out[5]);
        assert!(out[6].contains("1 frame(s) lost"), "{}", out[6]);
        assert!(out[7].contains("!0x020: CRC"), "{}", out[7]);
        assert!(out[8].contains("unknown [2] 01 02"), "{}", out[8]);
        assert_eq!(errors.len(), 1);
        assert_eq!(errors[0].0, 9);
        let s = d.stats;
        assert_eq!(
            (
                s.frames,
                s.valid,
                s.protection.crc_errors,
                s.protection.counter_repeated,
                s.protection.counter_lost,
                s.unknown_id,
                s.malformed_lines
            ),
            (9, 5, 1, 1, 1, 1, 1)
        );
        assert!(s.has_errors());
    }

    #[test]
    fn coded_signals_are_named() {
        let f = crate::SeatRequest { counter: 3, actuator: crate::Actuator::Lift, movement: crate::SeatMove::Lower, memory: 0 }.encode();
        let mut d = Decoder::new();
        let r = d.feed(1, &log_line(0.0, f)).unwrap().unwrap();
        let line = format_record(&r);
        assert!(
            line.contains("Actuator=4 (Lift)")
                && line.contains("Move=2 (Lower)")
                && line.contains("Memory=0")
                && !line.contains("Memory=0 ("),
            "{line}"
        );
    }

    #[test]
    fn csv_columns() {
        let def = &crate::defs::VOLTAGE_COMMAND;
        assert_eq!(csv_header(def), "t_s,interface,CRC,AliveCounter,Enable,ReleaseBrake,VoltageR_V,VoltageL_V,e2e");
        let mut d = Decoder::new();
        let r = d
            .feed(1, &log_line(1.0, VoltageCommand { counter: 0, enable: false, release_brake: false, voltage_v: [0.001, 0.0] }.encode()))
            .unwrap()
            .unwrap();
        let row = csv_row(&r, def);
        assert!(row.starts_with("1.000000,vcan0,") && row.ends_with(",0,0,0.001,0.000,ok"), "{row}");
    }
}
