//! A parser for `candump` output, one line at a time, that never panics:
//!
//! - log format, as `candump -l` writes to a file and `candump -L` prints:
//!   `(1436509052.249713) vcan0 123#11223344`, `12345678#...` (extended),
//!   `123#R` / `123#R4` (remote), `123##1...` (CAN FD, refused);
//! - the default format, optionally with an absolute timestamp (`-t a`):
//!   `  vcan0  123   [4]  01 02 03 04` or
//!   `(1436509052.249713)  vcan0  123   [4]  01 02 03 04`, and
//!   `vcan0  123   [4]  remote request`;
//! - error frames (`candump -e`): the identifier with CAN_ERR_FLAG
//!   (`20000004#0004000000000000`, or `20000004   [8]  00 04 … ERRORFRAME`
//!   followed by tab-indented explanation lines, which are
//!   [`LogError::Continuation`]);
//! - the direction (`candump -x`): ` R`/` T` after a log-format frame, or
//!   `RX - -`/`TX - -` after the interface in the default format.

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
    /// An error frame (CAN_ERR_FLAG): `id` is its error class bits
    /// (CAN_ERR_*), `data` the details ([`ErrorFrame`]).
    pub error: bool,
}

impl LogFrame {
    /// The contract's frame, when this is a standard data frame.
    pub fn to_frame(&self) -> Option<crate::Frame> {
        (!self.extended && !self.remote && !self.error && self.id <= 0x7FF).then_some(crate::Frame {
            id: self.id as u16,
            len: self.len,
            data: self.data,
        })
    }

    /// The error frame's meaning, when this is one.
    pub fn error_frame(&self) -> Option<ErrorFrame> {
        self.error.then_some(ErrorFrame { class: self.id, data: self.data })
    }
}

/// An error frame's class bits (`linux/can/error.h`) and details.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorFrame {
    /// CAN_ERR_* class bits.
    pub class: u32,
    /// The details: `data[1]` the controller's state, `data[6..8]` the
    /// error counters (with CAN_ERR_CNT).
    pub data: [u8; 8],
}

/// The error classes, with their names (`linux/can/error.h`).
pub const ERROR_CLASSES: [(u32, &str); 10] = [
    (0x001, "tx-timeout"),
    (0x002, "lost-arbitration"),
    (0x004, "controller-problem"),
    (0x008, "protocol-violation"),
    (0x010, "transceiver-status"),
    (0x020, "no-ack"),
    (0x040, "bus-off"),
    (0x080, "bus-error"),
    (0x100, "restarted"),
    (0x200, "error-counters"),
];

/// The controller-problem details in `data[1]`, with their names.
pub const CONTROLLER_PROBLEMS: [(u8, &str); 7] = [
    (0x01, "rx-overflow"),
    (0x02, "tx-overflow"),
    (0x04, "rx-error-warning"),
    (0x08, "tx-error-warning"),
    (0x10, "rx-error-passive"),
    (0x20, "tx-error-passive"),
    (0x40, "back-to-error-active"),
];

impl fmt::Display for ErrorFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for (bit, name) in ERROR_CLASSES {
            if self.class & bit == 0 {
                continue;
            }
            if !first {
                f.write_str(", ")?;
            }
            first = false;
            f.write_str(name)?;
            if bit == 0x004 && self.data[1] != 0 {
                f.write_str("{")?;
                let mut one = true;
                for (b, n) in CONTROLLER_PROBLEMS {
                    if self.data[1] & b != 0 {
                        if !one {
                            f.write_str(",")?;
                        }
                        one = false;
                        f.write_str(n)?;
                    }
                }
                f.write_str("}")?;
            }
            if bit == 0x200 {
                write!(f, "{{tx={},rx={}}}", self.data[6], self.data[7])?;
            }
        }
        if first {
            f.write_str("no class bits")?;
        }
        Ok(())
    }
}

/// Which way a frame went, as `candump -x` says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Received by the logging interface.
    Rx,
    /// Sent by it.
    Tx,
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
    /// The direction, when the log has it (`candump -x`).
    pub direction: Option<Direction>,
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
    /// A tab-indented line: candump's explanation of the error frame above.
    Continuation,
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
            LogError::Continuation => "an explanation line of the error frame above",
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

/// CAN_ERR_FLAG, as candump prints it in an error frame's identifier.
const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// An identifier: `(id, extended, error)`; for an error frame, `id` is its
/// class bits.
fn parse_id(s: &str) -> Result<(u32, bool, bool), LogError> {
    let extended = match s.len() {
        3 => false,
        8 => true,
        _ => return Err(LogError::BadId),
    };
    let mut v: u32 = 0;
    for b in s.bytes() {
        v = (v << 4) | hex_digit(b).ok_or(LogError::BadId)? as u32;
    }
    if extended && v & 0xE000_0000 == CAN_ERR_FLAG {
        return Ok((v & 0x1FFF_FFFF, false, true));
    }
    if (!extended && v > 0x7FF) || (extended && v > 0x1FFF_FFFF) {
        return Err(LogError::BadId);
    }
    Ok((v, extended, false))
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

/// Parses a frame as `cansend` takes it and `candump -l` writes it:
/// `123#11223344`, `12345678#…` (extended), `123#R` / `123#R4` (remote),
/// `.` between bytes allowed; `123##1…` (CAN FD) refused. What
/// [`crate::encode::write_cansend`] writes, and the CiA 402 bench's lines.
pub fn parse_cansend(body: &str) -> Result<LogFrame, LogError> {
    let (id, data) = body.split_once('#').ok_or(LogError::BadId)?;
    parse_id_data(id, data)
}

/// The identifier and data of a `ID#DATA` body.
fn parse_id_data(id: &str, data: &str) -> Result<LogFrame, LogError> {
    let (id, extended, error) = parse_id(id)?;
    if data.starts_with('#') {
        return Err(LogError::CanFd);
    }
    if let Some(rest) = data.strip_prefix('R').or_else(|| data.strip_prefix('r')) {
        let len = match rest.as_bytes() {
            [] => 0,
            [d] if d.is_ascii_digit() && *d <= b'8' => d - b'0',
            _ => return Err(LogError::BadLength),
        };
        return Ok(LogFrame { id, extended, remote: true, len, data: [0; 8], error });
    }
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
    Ok(LogFrame { id, extended, remote: false, len: n as u8, data: bytes, error })
}

/// Parses one line of `candump` output.
pub fn parse_line(line: &str) -> Result<LogLine<'_>, LogError> {
    if line.starts_with('\t') && !line.trim().is_empty() {
        return Err(LogError::Continuation);
    }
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
    let mut body = toks.next().ok_or(LogError::BadId)?;
    let mut direction = None;
    // `candump -x` in the default format: `RX - -` / `TX B E` after the interface.
    if let d @ ("RX" | "TX") = body {
        direction = Some(if d == "RX" { Direction::Rx } else { Direction::Tx });
        for _ in 0..2 {
            let flag = toks.next().ok_or(LogError::BadId)?;
            if !matches!(flag, "-" | "B" | "E") {
                return Err(LogError::BadId);
            }
        }
        body = toks.next().ok_or(LogError::BadId)?;
    }
    let frame = if let Some((id, data)) = body.split_once('#') {
        // Log format: ID#DATA, and with `candump -x` a direction after it.
        match toks.next() {
            None => {}
            Some("R") if direction.is_none() => direction = Some(Direction::Rx),
            Some("T") if direction.is_none() => direction = Some(Direction::Tx),
            Some(_) => return Err(LogError::TrailingText),
        }
        if toks.next().is_some() {
            return Err(LogError::TrailingText);
        }
        parse_id_data(id, data)?
    } else {
        // Default format: ID [n] bytes… or ID [n] remote request.
        let (id, extended, error) = parse_id(body)?;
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
            LogFrame { id, extended, remote: true, len, data: [0; 8], error }
        } else {
            let mut bytes = [0u8; 8];
            let mut n = 0usize;
            for t in toks.by_ref() {
                // candump -e ends an error frame's data with this word.
                if error && t == "ERRORFRAME" && n == len as usize {
                    break;
                }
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
            if toks.next().is_some() {
                return Err(LogError::TrailingText);
            }
            LogFrame { id, extended, remote: false, len, data: bytes, error }
        }
    };
    Ok(LogLine { timestamp_s, interface, frame, direction })
}

/// Writes `frame` as one `candump -l` line, without the newline:
/// `(1436509052.249713) vcan0 123#11223344` — what [`parse_line`] reads.
pub fn write_line(out: &mut impl fmt::Write, timestamp_s: f64, interface: &str, frame: &crate::Frame) -> fmt::Result {
    write!(out, "({timestamp_s:.6}) {interface} ")?;
    crate::encode::write_cansend(out, frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_frames_and_directions_are_read() {
        // candump -L -e: an error frame, controller problem rx-warning.
        let l = parse_line("(1700000000.000001) vcan0 20000004#0004000000000000").unwrap();
        assert!(l.frame.error && l.frame.to_frame().is_none() && l.direction.is_none());
        let e = l.frame.error_frame().unwrap();
        assert_eq!(e.class, 0x004);
        let mut t = std::string::String::new();
        core::fmt::write(&mut t, format_args!("{e}")).unwrap();
        assert_eq!(t, "controller-problem{rx-error-warning}");
        let l = parse_line("(1700000000.000001) vcan0 20000240#0000000000000A80").unwrap();
        let mut t = std::string::String::new();
        core::fmt::write(&mut t, format_args!("{}", l.frame.error_frame().unwrap())).unwrap();
        assert_eq!(t, "bus-off, error-counters{tx=10,rx=128}");
        // The default format with -e, and its explanation line.
        let l = parse_line("  vcan0  20000040   [8]  00 00 00 00 00 00 00 00   ERRORFRAME").unwrap();
        assert!(l.frame.error && l.frame.id == 0x40 && l.frame.len == 8);
        assert_eq!(parse_line("\tbus-off").unwrap_err(), LogError::Continuation);
        // candump -x: the direction, in both formats.
        let l = parse_line("(1700000000.000001) vcan0 123#11223344 T").unwrap();
        assert_eq!((l.direction, l.frame.id, l.frame.len), (Some(Direction::Tx), 0x123, 4));
        let l = parse_line("(1700000000.000001) vcan0 123#11 R").unwrap();
        assert_eq!(l.direction, Some(Direction::Rx));
        let l = parse_line("  vcan0  RX - -  123   [2]  11 22").unwrap();
        assert_eq!((l.direction, l.frame.data[1]), (Some(Direction::Rx), 0x22));
        let l = parse_line("  vcan0  TX B E  123   [1]  11").unwrap();
        assert_eq!(l.direction, Some(Direction::Tx));
        // Still refused: other text after a frame, a bad flag, an error flag in a short id.
        assert_eq!(parse_line("(1.0) vcan0 123#11 X").unwrap_err(), LogError::TrailingText);
        assert_eq!(parse_line("(1.0) vcan0 123#11 R R").unwrap_err(), LogError::TrailingText);
        assert_eq!(parse_line("  vcan0  RX x -  123   [1]  11").unwrap_err(), LogError::BadId);
        assert_eq!(parse_line("  vcan0  123   [1]  11 ERRORFRAME").unwrap_err(), LogError::TrailingText);
    }

    #[cfg(feature = "std")]
    #[test]
    fn written_lines_read_back() {
        for f in [crate::Frame::new(0x070, &[0x4A, 0x07, 0xC4, 0x09, 0x2E, 0xFB]).unwrap(), crate::Frame::new(0x010, &[]).unwrap()] {
            let mut s = String::new();
            write_line(&mut s, 1436509052.249713, "vcan0", &f).unwrap();
            let l = parse_line(&s).unwrap();
            assert_eq!((l.timestamp_s, l.interface, l.frame.to_frame()), (Some(1436509052.249713), "vcan0", Some(f)), "{s}");
        }
        let mut s = String::new();
        write_line(&mut s, 0.5, "can0", &crate::Frame::new(0x020, &[0xCF, 0x13]).unwrap()).unwrap();
        assert_eq!(s, "(0.500000) can0 020#CF13");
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
        let l = parse_line("(1.000000) vcan0 020#01.02.03").unwrap();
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
