//! A parser for `candump` output, one line at a time, that never panics:
//!
//! - log format, as `candump -l` writes to a file and `candump -L` prints:
//!   `(1436509052.249713) vcan0 123#11223344`, `12345678#...` (extended),
//!   `123#R` / `123#R4` (remote), `123##1...` (CAN FD, refused);
//! - the default format, optionally with an absolute timestamp (`-t a`):
//!   `  vcan0  123   [4]  01 02 03 04` or
//!   `(1436509052.249713)  vcan0  123   [4]  01 02 03 04`, and
//!   `vcan0  123   [4]  remote request`.

use core::fmt;

/// A frame as it appears in a log: standard or extended, data or remote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogFrame {
    /// The identifier (11 or 29 bits).
    pub id: u32,
    /// A 29-bit identifier.
    pub extended: bool,
    /// A remote (RTR) frame.
    pub remote: bool,
    /// Data length (for remote frames, the requested length).
    pub len: u8,
    /// The data; bytes past `len` are zero.
    pub data: [u8; 8],
}

impl LogFrame {
    /// The contract's frame, when this is a standard data frame.
    pub fn to_frame(&self) -> Option<crate::Frame> {
        (!self.extended && !self.remote && self.id <= 0x7FF).then_some(crate::Frame { id: self.id as u16, len: self.len, data: self.data })
    }
}

/// One parsed line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogLine<'a> {
    /// Seconds since the epoch, when the line has a timestamp.
    pub timestamp_s: Option<f64>,
    /// The interface name.
    pub interface: &'a str,
    /// The frame.
    pub frame: LogFrame,
}

/// Why a line is not a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogError {
    /// Nothing but white space.
    Empty,
    /// A timestamp that is not `(seconds.fraction)`.
    BadTimestamp,
    /// No interface name.
    NoInterface,
    /// An identifier that is not 3 or 8 hex digits in range.
    BadId,
    /// Data that is not whole hex bytes.
    BadData,
    /// More than 8 data bytes, or a length that does not match the bytes.
    BadLength,
    /// A CAN FD frame (`##`), which the contract does not use.
    CanFd,
    /// Text after the frame.
    TrailingText,
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            LogError::Empty => "empty line",
            LogError::BadTimestamp => "bad timestamp (expected \"(seconds.micros)\")",
            LogError::NoInterface => "no interface name",
            LogError::BadId => "bad identifier (expected 3 or 8 hex digits)",
            LogError::BadData => "bad data (expected hex bytes)",
            LogError::BadLength => "bad length (more than 8 bytes, or [n] does not match the bytes)",
            LogError::CanFd => "CAN FD frame (##), not part of the contract",
            LogError::TrailingText => "unexpected text after the frame",
        })
    }
}

#[cfg(feature = "std")]
impl std::error::Error for LogError {}

fn hex_digit(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

fn parse_id(s: &str) -> Result<(u32, bool), LogError> {
    let extended = match s.len() {
        3 => false,
        8 => true,
        _ => return Err(LogError::BadId),
    };
    let mut v: u32 = 0;
    for b in s.bytes() {
        v = (v << 4) | hex_digit(b).ok_or(LogError::BadId)? as u32;
    }
    if (!extended && v > 0x7FF) || (extended && v > 0x1FFF_FFFF) {
        return Err(LogError::BadId);
    }
    Ok((v, extended))
}

fn parse_timestamp(tok: &str) -> Result<f64, LogError> {
    let inner = tok.strip_prefix('(').and_then(|t| t.strip_suffix(')')).ok_or(LogError::BadTimestamp)?;
    let (int, frac) = inner.split_once('.').ok_or(LogError::BadTimestamp)?;
    if int.is_empty()
        || frac.is_empty()
        || frac.len() > 9
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return Err(LogError::BadTimestamp);
    }
    inner.parse::<f64>().map_err(|_| LogError::BadTimestamp)
}

/// Parses one line of `candump` output.
pub fn parse_line(line: &str) -> Result<LogLine<'_>, LogError> {
    let mut toks = line.split_ascii_whitespace();
    let mut first = toks.next().ok_or(LogError::Empty)?;
    let mut timestamp_s = None;
    if first.starts_with('(') {
        timestamp_s = Some(parse_timestamp(first)?);
        first = toks.next().ok_or(LogError::NoInterface)?;
    }
    let interface = first;
    if interface.contains('#') || interface.starts_with('[') {
        return Err(LogError::NoInterface);
    }
    let body = toks.next().ok_or(LogError::BadId)?;
    let frame = if let Some((id, data)) = body.split_once('#') {
        // Log format: ID#DATA.
        if toks.next().is_some() {
            return Err(LogError::TrailingText);
        }
        let (id, extended) = parse_id(id)?;
        if data.starts_with('#') {
            return Err(LogError::CanFd);
        }
        if let Some(rest) = data.strip_prefix('R').or_else(|| data.strip_prefix('r')) {
            let len = match rest.as_bytes() {
                [] => 0,
                [d] if d.is_ascii_digit() && *d <= b'8' => d - b'0',
                _ => return Err(LogError::BadLength),
            };
            LogFrame { id, extended, remote: true, len, data: [0; 8] }
        } else {
            let mut bytes = [0u8; 8];
            let mut n = 0usize;
            let mut nibbles = data.bytes().filter(|&b| b != b'.');
            while let Some(hi) = nibbles.next() {
                let lo = nibbles.next().ok_or(LogError::BadData)?;
                if n == 8 {
                    return Err(LogError::BadLength);
                }
                bytes[n] = (hex_digit(hi).ok_or(LogError::BadData)? << 4) | hex_digit(lo).ok_or(LogError::BadData)?;
                n += 1;
            }
            LogFrame { id, extended, remote: false, len: n as u8, data: bytes }
        }
    } else {
        // Default format: ID [n] bytes… or ID [n] remote request.
        let (id, extended) = parse_id(body)?;
        let len_tok = toks.next().ok_or(LogError::BadLength)?;
        let len_str = len_tok.strip_prefix('[').and_then(|t| t.strip_suffix(']')).ok_or(LogError::BadLength)?;
        if len_str.starts_with('0') && len_str.len() > 1 {
            return Err(LogError::BadLength);
        }
        let len: u8 = match len_str.as_bytes() {
            [d] if d.is_ascii_digit() => d - b'0',
            [b'1', d] if d.is_ascii_digit() => return Err(if *d <= b'6' { LogError::CanFd } else { LogError::BadLength }),
            _ => return Err(LogError::BadLength),
        };
        if len > 8 {
            return Err(LogError::BadLength);
        }
        let mut rest = toks.clone();
        if rest.next() == Some("remote") {
            if rest.next() != Some("request") || rest.next().is_some() {
                return Err(LogError::TrailingText);
            }
            LogFrame { id, extended, remote: true, len, data: [0; 8] }
        } else {
            let mut bytes = [0u8; 8];
            let mut n = 0usize;
            for t in toks.by_ref() {
                let b = t.as_bytes();
                if b.len() != 2 {
                    return Err(if n == len as usize { LogError::TrailingText } else { LogError::BadData });
                }
                if n == len as usize {
                    return Err(LogError::BadLength);
                }
                bytes[n] = (hex_digit(b[0]).ok_or(LogError::BadData)? << 4) | hex_digit(b[1]).ok_or(LogError::BadData)?;
                n += 1;
            }
            if n != len as usize {
                return Err(LogError::BadLength);
            }
            LogFrame { id, extended, remote: false, len, data: bytes }
        }
    };
    Ok(LogLine { timestamp_s, interface, frame })
}

/// Writes `frame` as one `candump -l` line, without the newline:
/// `(1436509052.249713) vcan0 123#11223344` — what [`parse_line`] reads.
pub fn write_line(out: &mut impl fmt::Write, timestamp_s: f64, interface: &str, frame: &crate::Frame) -> fmt::Result {
    write!(out, "({timestamp_s:.6}) {interface} {:03X}#", frame.id)?;
    for b in frame.bytes() {
        write!(out, "{b:02X}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(feature = "std")]
    #[test]
    fn written_lines_read_back() {
        for f in [crate::Frame::new(0x310, &[0x4A, 0x07, 0xC4, 0x09, 0x2E, 0xFB]).unwrap(), crate::Frame::new(0x010, &[]).unwrap()] {
            let mut s = String::new();
            write_line(&mut s, 1436509052.249713, "vcan0", &f).unwrap();
            let l = parse_line(&s).unwrap();
            assert_eq!((l.timestamp_s, l.interface, l.frame.to_frame()), (Some(1436509052.249713), "vcan0", Some(f)), "{s}");
        }
        let mut s = String::new();
        write_line(&mut s, 0.5, "can0", &crate::Frame::new(0x100, &[0xCF, 0x13]).unwrap()).unwrap();
        assert_eq!(s, "(0.500000) can0 100#CF13");
    }

    #[test]
    fn log_format() {
        let l = parse_line("(1436509052.249713) vcan0 123#11223344").unwrap();
        assert_eq!(l.timestamp_s, Some(1436509052.249713));
        assert_eq!(l.interface, "vcan0");
        assert_eq!(l.frame.id, 0x123);
        assert_eq!(l.frame.len, 4);
        assert_eq!(&l.frame.data[..4], &[0x11, 0x22, 0x33, 0x44]);
        let l = parse_line("(0.000001) can0 1ABCDEF0#").unwrap();
        assert!(l.frame.extended && l.frame.len == 0 && l.frame.id == 0x1ABCDEF0);
        let l = parse_line("(1.5) can0 7FF#R3").unwrap();
        assert!(l.frame.remote && l.frame.len == 3);
        assert_eq!(parse_line("(1.5) can0 123##1AABB"), Err(LogError::CanFd));
        let l = parse_line("(1.000000) vcan0 100#01.02.03").unwrap();
        assert_eq!(l.frame.len, 3);
    }

    #[test]
    fn default_format() {
        let l = parse_line("  vcan0  123   [4]  01 02 03 04").unwrap();
        assert_eq!(l.timestamp_s, None);
        assert_eq!((l.frame.id, l.frame.len), (0x123, 4));
        let l = parse_line(" (1702569600.123456)  can0  12345678   [2]  AA BB").unwrap();
        assert!(l.frame.extended && l.timestamp_s.is_some());
        let l = parse_line("  vcan0  123   [8]  remote request").unwrap();
        assert!(l.frame.remote);
        let l = parse_line("  vcan0  123   [0]").unwrap();
        assert_eq!(l.frame.len, 0);
    }

    #[test]
    fn malformed_lines_are_errors() {
        for (line, e) in [
            ("", LogError::Empty),
            ("   ", LogError::Empty),
            ("(12) vcan0 123#00", LogError::BadTimestamp),
            ("(abc.def) vcan0 123#00", LogError::BadTimestamp),
            ("(1.0)", LogError::NoInterface),
            ("(1.0) vcan0 800#00", LogError::BadId),
            ("(1.0) vcan0 12#00", LogError::BadId),
            ("(1.0) vcan0 123#0", LogError::BadData),
            ("(1.0) vcan0 123#zz", LogError::BadData),
            ("(1.0) vcan0 123#000000000000000000", LogError::BadLength),
            ("(1.0) vcan0 123#00 extra", LogError::TrailingText),
            ("vcan0 123 [3] 01 02", LogError::BadLength),
            ("vcan0 123 [1] 01 02", LogError::BadLength),
            ("vcan0 123 [9] 01", LogError::BadLength),
            ("vcan0 123 [12] 01", LogError::CanFd),
            ("vcan0 123 4 01", LogError::BadLength),
            ("vcan0 123 [1] 0x", LogError::BadData),
            ("123#00", LogError::NoInterface),
        ] {
            assert_eq!(parse_line(line), Err(e), "{line:?}");
        }
    }

    #[test]
    fn to_frame_only_for_standard_data() {
        assert!(parse_line("(1.0) c 123#00").unwrap().frame.to_frame().is_some());
        assert!(parse_line("(1.0) c 00000123#00").unwrap().frame.to_frame().is_none());
        assert!(parse_line("(1.0) c 123#R").unwrap().frame.to_frame().is_none());
    }
}
