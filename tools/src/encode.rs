//! `epw encode`: one frame of the message table in `cansend` syntax, with
//! a valid alive counter and CRC, for a person at a test bench; and
//! `--list`, the messages and their signals from the same table.

use can_proto::defs::{self, MessageDef};
use can_proto::encode::{self, is_protection};
use std::fmt::Write;

/// Why `epw encode` refused its arguments.
#[derive(Debug, thiserror::Error)]
pub enum EncodeArgError {
    /// No message of this name.
    #[error("no message `{0}` in the table (epw encode --list shows them)")]
    UnknownMessage(String),
    /// An argument is not `Signal=value`.
    #[error("`{0}`: expected Signal=value")]
    Syntax(String),
    /// A value is neither a number, `true`/`false`, nor a name of the signal's value table.
    #[error("`{signal}={value}`: not a number, true/false, or one of the signal's values{names}")]
    Value {
        /// The signal.
        signal: String,
        /// The value given.
        value: String,
        /// The names the signal's value table has, if any.
        names: String,
    },
    /// The frame could not be made.
    #[error("{message}: {reason}")]
    Encode {
        /// The message.
        message: &'static str,
        /// Why.
        reason: String,
    },
}

/// The frame for `message` with `assignments` (`Signal=value`), in
/// `cansend` syntax.
pub fn encode_line(message: &str, assignments: &[String], counter: u8) -> Result<String, EncodeArgError> {
    let def = find(message)?;
    let mut pairs: Vec<(&str, f64)> = Vec::with_capacity(assignments.len());
    for a in assignments {
        let (name, text) =
            a.split_once('=').filter(|(n, v)| !n.is_empty() && !v.is_empty()).ok_or_else(|| EncodeArgError::Syntax(a.clone()))?;
        pairs.push((name, value_of(def, name, text)?));
    }
    let frame = encode::encode(def, &pairs, counter).map_err(|e| EncodeArgError::Encode { message: def.name, reason: e.to_string() })?;
    let mut s = String::new();
    let _ = encode::write_cansend(&mut s, &frame);
    Ok(s)
}

/// The message called `name` (exact, else the one whose name matches
/// ignoring case).
fn find(name: &str) -> Result<&'static MessageDef, EncodeArgError> {
    defs::by_name(name)
        .or_else(|| defs::ALL.iter().find(|m| m.name.eq_ignore_ascii_case(name)))
        .ok_or_else(|| EncodeArgError::UnknownMessage(name.to_string()))
}

/// A value: a number, `true`/`false` for a one-bit signal, or a name from
/// the signal's value table.
fn value_of(def: &MessageDef, signal: &str, text: &str) -> Result<f64, EncodeArgError> {
    if let Ok(v) = text.parse::<f64>() {
        return Ok(v);
    }
    match text {
        "true" => return Ok(1.0),
        "false" => return Ok(0.0),
        _ => {}
    }
    let table = defs::VALUE_TABLES.iter().find(|(m, s, _)| *m == def.name && *s == signal).map(|t| t.2);
    if let Some(&(code, _)) = table.and_then(|t| t.iter().find(|(_, n)| n.eq_ignore_ascii_case(text))) {
        return Ok(code as f64);
    }
    let names =
        table.map(|t| format!(" ({})", t.iter().map(|(c, n)| format!("{n}={c}")).collect::<Vec<_>>().join(", "))).unwrap_or_default();
    Err(EncodeArgError::Value { signal: signal.to_string(), value: text.to_string(), names })
}

/// The messages and their signals, one block per message.
pub fn list() -> String {
    let mut s = String::new();
    for m in defs::ALL.iter() {
        let prot = if m.data_id.is_some() { ", E2E: CRC and alive counter written for you" } else { "" };
        let _ = writeln!(s, "{} (0x{:03X}, {} bytes, from {}{prot})", m.name, m.id, m.dlc, m.sender.dbc_name());
        for sig in m.signals.iter().filter(|sig| !is_protection(m, sig)) {
            let unit = if sig.unit.is_empty() { String::new() } else { format!(" {}", sig.unit) };
            let _ = write!(s, "  {:<16} [{}, {}]{unit}, step {}", sig.name, sig.min, sig.max, sig.scale);
            if let Some((_, _, t)) = defs::VALUE_TABLES.iter().find(|(mm, ss, _)| *mm == m.name && *ss == sig.name) {
                let _ = write!(s, "; {}", t.iter().map(|(c, n)| format!("{n}={c}")).collect::<Vec<_>>().join(", "));
            }
            let _ = writeln!(s);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_proto::{EmergencyStop, Joystick, StopReason};

    fn frame_of(line: &str) -> can_proto::Frame {
        let (id, hex) = line.split_once('#').unwrap();
        let bytes: Vec<u8> = (0..hex.len()).step_by(2).map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap()).collect();
        can_proto::Frame::new(u16::from_str_radix(id, 16).unwrap(), &bytes).unwrap()
    }

    #[test]
    fn lines_decode_to_what_was_asked() {
        let l = encode_line("Joystick", &["Y=0.5".into(), "X=-0.1".into()], 9).unwrap();
        let j = Joystick::decode(&frame_of(&l)).unwrap();
        assert_eq!((j.counter, j.x, j.y, j.reset_button), (9, -0.1, 0.5, false));
        let l = encode_line("emergencystop", &["Source=4".into(), "Reason=Button".into()], 2).unwrap();
        let e = EmergencyStop::decode(&frame_of(&l)).unwrap();
        assert_eq!((e.counter, e.source, e.reason), (2, 4, StopReason::Button));
        let l = encode_line("Joystick", &["ButtonReset=true".into()], 0).unwrap();
        assert!(Joystick::decode(&frame_of(&l)).unwrap().reset_button);
    }

    #[test]
    fn bad_arguments_are_named() {
        assert!(matches!(encode_line("Nope", &[], 0), Err(EncodeArgError::UnknownMessage(_))));
        assert!(matches!(encode_line("Joystick", &["Y".into()], 0), Err(EncodeArgError::Syntax(_))));
        let e = encode_line("EmergencyStop", &["Reason=Bored".into()], 0).unwrap_err().to_string();
        assert!(e.contains("Button=1"), "{e}");
        let e = encode_line("Joystick", &["Y=2".into()], 0).unwrap_err().to_string();
        assert!(e.contains("outside"), "{e}");
        assert!(encode_line("Joystick", &[], 15).unwrap_err().to_string().contains("0..=14"));
    }

    #[test]
    fn the_list_has_every_message_and_no_protection_signal() {
        let l = list();
        for m in defs::ALL.iter() {
            assert!(l.contains(m.name), "{}", m.name);
        }
        assert!(l.contains("Reason") && l.contains("Button=1") && !l.contains("AliveCounter"));
    }
}
