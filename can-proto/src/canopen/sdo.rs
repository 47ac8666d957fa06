//! Expedited SDO (CiA 301 §7.2.4.3): the client's upload and download
//! requests and the server's answers, up to four data bytes each: every
//! object epwd configures or reads is at most 32 bits, so segmented and
//! block transfer are not needed. A server answers a segmented request it
//! does not serve with an abort (`0x0504_0001`), as the standard allows.
//! Multi-byte fields are little-endian.

use crate::Frame;

/// Command specifiers (the top three bits of byte 0).
const CCS_DOWNLOAD_INIT: u8 = 1;
const CCS_UPLOAD_INIT: u8 = 2;
const SCS_UPLOAD_INIT: u8 = 2;
const SCS_DOWNLOAD_INIT: u8 = 3;
const CS_ABORT: u8 = 4;

/// An SDO request from the client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoRequest {
    /// Write `len` (1–4) bytes of `data` to `index:sub`.
    Download { index: u16, sub: u8, data: [u8; 4], len: u8 },
    /// Read `index:sub`.
    Upload { index: u16, sub: u8 },
    /// The client aborts the transfer.
    Abort { index: u16, sub: u8, code: u32 },
}

/// An SDO answer from the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoResponse {
    /// The write was done.
    Downloaded { index: u16, sub: u8 },
    /// The value read: `len` (1–4) bytes of `data`.
    Uploaded { index: u16, sub: u8, data: [u8; 4], len: u8 },
    /// The server refused, with its abort code.
    Abort { index: u16, sub: u8, code: u32 },
}

/// Why a frame is not an SDO message this codec takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoError {
    /// Not 8 bytes.
    WrongLength(u8),
    /// A command specifier that is not expedited upload/download/abort
    /// (segmented or block transfer): the byte 0 seen.
    Unsupported(u8),
}

/// An expedited transfer's data length from its byte 0: 4 − n where the
/// size bit is set, else the whole four bytes.
fn expedited_len(b0: u8) -> u8 {
    if b0 & 0b01 != 0 { 4 - ((b0 >> 2) & 0b11) } else { 4 }
}

/// Byte 0 of an expedited transfer of `len` (1–4) bytes: the command
/// specifier, the count of unused bytes, the expedited and size bits.
fn expedited_b0(cs: u8, len: u8) -> u8 {
    (cs << 5) | ((4 - len.clamp(1, 4)) << 2) | 0b11
}

/// An SDO frame's data, index, sub-index and payload.
type Parts<'a> = (&'a [u8; 8], u16, u8, [u8; 4]);

/// An SDO frame's parts, or why it is not one (its length).
fn parts(f: &Frame) -> Result<Parts<'_>, SdoError> {
    if f.len != 8 {
        return Err(SdoError::WrongLength(f.len));
    }
    let d = &f.data;
    let (index, sub) = mux(d);
    Ok((d, index, sub, [d[4], d[5], d[6], d[7]]))
}

fn mux(d: &[u8; 8]) -> (u16, u8) {
    (u16::from_le_bytes([d[1], d[2]]), d[3])
}

fn frame(id: u16, b0: u8, index: u16, sub: u8, payload: [u8; 4]) -> Frame {
    let i = index.to_le_bytes();
    Frame { id, len: 8, data: [b0, i[0], i[1], sub, payload[0], payload[1], payload[2], payload[3]] }
}

/// The value of up to four little-endian bytes.
pub fn value_of(data: [u8; 4], len: u8) -> u32 {
    let mut v = 0u32;
    for (k, b) in data.iter().enumerate().take(len.min(4) as usize) {
        v |= (*b as u32) << (8 * k);
    }
    v
}

/// `value`'s `len` little-endian bytes.
pub fn bytes_of(value: u32, len: u8) -> [u8; 4] {
    let b = value.to_le_bytes();
    let mut d = [0u8; 4];
    d[..len.min(4) as usize].copy_from_slice(&b[..len.min(4) as usize]);
    d
}

impl SdoRequest {
    /// A write of `value` as `len` bytes (1, 2 or 4).
    pub fn write(index: u16, sub: u8, value: u32, len: u8) -> SdoRequest {
        SdoRequest::Download { index, sub, data: bytes_of(value, len), len: len.clamp(1, 4) }
    }

    /// Its frame to node `node`.
    pub fn encode(&self, node: u8) -> Frame {
        let id = super::cob::SDO_RX + node as u16;
        match *self {
            SdoRequest::Download { index, sub, data, len } => frame(id, expedited_b0(CCS_DOWNLOAD_INIT, len), index, sub, data),
            SdoRequest::Upload { index, sub } => frame(id, CCS_UPLOAD_INIT << 5, index, sub, [0; 4]),
            SdoRequest::Abort { index, sub, code } => frame(id, CS_ABORT << 5, index, sub, code.to_le_bytes()),
        }
    }

    /// The request a frame carries (its node is the COB-ID's).
    pub fn decode(f: &Frame) -> Result<SdoRequest, SdoError> {
        let (d, index, sub, payload) = parts(f)?;
        match d[0] >> 5 {
            CCS_DOWNLOAD_INIT if d[0] & 0b10 != 0 => Ok(SdoRequest::Download { index, sub, data: payload, len: expedited_len(d[0]) }),
            CCS_UPLOAD_INIT => Ok(SdoRequest::Upload { index, sub }),
            CS_ABORT => Ok(SdoRequest::Abort { index, sub, code: u32::from_le_bytes(payload) }),
            _ => Err(SdoError::Unsupported(d[0])),
        }
    }

    /// Its object's index and sub-index.
    pub fn object(&self) -> (u16, u8) {
        match *self {
            SdoRequest::Download { index, sub, .. } | SdoRequest::Upload { index, sub } | SdoRequest::Abort { index, sub, .. } => {
                (index, sub)
            }
        }
    }
}

impl SdoResponse {
    /// Its frame from node `node`.
    pub fn encode(&self, node: u8) -> Frame {
        let id = super::cob::SDO_TX + node as u16;
        match *self {
            SdoResponse::Downloaded { index, sub } => frame(id, SCS_DOWNLOAD_INIT << 5, index, sub, [0; 4]),
            SdoResponse::Uploaded { index, sub, data, len } => frame(id, expedited_b0(SCS_UPLOAD_INIT, len), index, sub, data),
            SdoResponse::Abort { index, sub, code } => frame(id, CS_ABORT << 5, index, sub, code.to_le_bytes()),
        }
    }

    /// The answer a frame carries.
    pub fn decode(f: &Frame) -> Result<SdoResponse, SdoError> {
        let (d, index, sub, payload) = parts(f)?;
        match d[0] >> 5 {
            SCS_DOWNLOAD_INIT => Ok(SdoResponse::Downloaded { index, sub }),
            SCS_UPLOAD_INIT if d[0] & 0b10 != 0 => Ok(SdoResponse::Uploaded { index, sub, data: payload, len: expedited_len(d[0]) }),
            CS_ABORT => Ok(SdoResponse::Abort { index, sub, code: u32::from_le_bytes(payload) }),
            _ => Err(SdoError::Unsupported(d[0])),
        }
    }

    /// Its object's index and sub-index.
    pub fn object(&self) -> (u16, u8) {
        match *self {
            SdoResponse::Downloaded { index, sub } | SdoResponse::Uploaded { index, sub, .. } | SdoResponse::Abort { index, sub, .. } => {
                (index, sub)
            }
        }
    }
}

/// The SDO abort codes this project sends or names (CiA 301 Table 22).
pub struct SdoAbort;

impl SdoAbort {
    /// SDO protocol timed out.
    pub const TIMEOUT: u32 = 0x0504_0000;
    /// Client/server command specifier not valid or unknown.
    pub const BAD_COMMAND: u32 = 0x0504_0001;
    /// Attempt to read a write-only object.
    pub const WRITE_ONLY: u32 = 0x0601_0001;
    /// Attempt to write a read-only object.
    pub const READ_ONLY: u32 = 0x0601_0002;
    /// Object does not exist in the object dictionary.
    pub const NO_OBJECT: u32 = 0x0602_0000;
    /// Object cannot be mapped to the PDO.
    pub const NOT_MAPPABLE: u32 = 0x0604_0041;
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_TOO_LONG: u32 = 0x0604_0042;
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH_MISMATCH: u32 = 0x0607_0010;
    /// Sub-index does not exist.
    pub const NO_SUB: u32 = 0x0609_0011;
    /// Invalid value for parameter (download only).
    pub const BAD_VALUE: u32 = 0x0609_0030;
    /// Value of parameter written too high.
    pub const TOO_HIGH: u32 = 0x0609_0031;
    /// Value of parameter written too low.
    pub const TOO_LOW: u32 = 0x0609_0032;
    /// General error.
    pub const GENERAL: u32 = 0x0800_0000;
    /// Data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: u32 = 0x0800_0022;

    /// What an abort code means, as CiA 301 words it (`None`: not one of these).
    pub fn meaning(code: u32) -> Option<&'static str> {
        Some(match code {
            Self::TIMEOUT => "SDO protocol timed out",
            Self::BAD_COMMAND => "command specifier not valid or unknown",
            Self::WRITE_ONLY => "attempt to read a write-only object",
            Self::READ_ONLY => "attempt to write a read-only object",
            Self::NO_OBJECT => "object does not exist in the object dictionary",
            Self::NOT_MAPPABLE => "object cannot be mapped to the PDO",
            Self::PDO_TOO_LONG => "mapped objects would exceed the PDO length",
            Self::LENGTH_MISMATCH => "data type or length does not match",
            Self::NO_SUB => "sub-index does not exist",
            Self::BAD_VALUE => "invalid value for parameter",
            Self::TOO_HIGH => "value of parameter written too high",
            Self::TOO_LOW => "value of parameter written too low",
            Self::GENERAL => "general error",
            Self::DEVICE_STATE => "not possible in the present device state",
            _ => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expedited_requests_and_answers_round_trip() {
        for len in [1u8, 2, 4] {
            let r = SdoRequest::write(0x6060, 0, 0x0A, len);
            assert_eq!(SdoRequest::decode(&r.encode(2)), Ok(r));
            let a = SdoResponse::Uploaded { index: 0x6041, sub: 0, data: bytes_of(0x0237, len), len };
            assert_eq!(SdoResponse::decode(&a.encode(2)), Ok(a));
        }
        let up = SdoRequest::Upload { index: 0x1017, sub: 0 };
        assert_eq!(up.encode(3).id, 0x603);
        assert_eq!(up.encode(3).bytes(), &[0x40, 0x17, 0x10, 0, 0, 0, 0, 0]);
        // A 16-bit write: 0x2B; a 32-bit write: 0x23; an 8-bit write: 0x2F (CiA 301's figures).
        assert_eq!(SdoRequest::write(0x1017, 0, 100, 2).encode(2).data[0], 0x2B);
        assert_eq!(SdoRequest::write(0x1400, 1, 0x202, 4).encode(2).data[0], 0x23);
        assert_eq!(SdoRequest::write(0x6060, 0, 10, 1).encode(2).data[0], 0x2F);
        let abort = SdoResponse::Abort { index: 0x6041, sub: 0, code: SdoAbort::READ_ONLY };
        assert_eq!(SdoResponse::decode(&abort.encode(2)), Ok(abort));
        assert_eq!(abort.encode(2).bytes(), &[0x80, 0x41, 0x60, 0, 0x02, 0x00, 0x01, 0x06]);
    }

    #[test]
    fn segmented_and_short_frames_are_refused_not_guessed() {
        // Segmented download initiate (e = 0), a segment, a block request.
        for b0 in [0x21u8, 0x00, 0xC0, 0x60] {
            let f = Frame::new(0x602, &[b0, 0, 0x10, 0, 0, 0, 0, 0]).unwrap();
            assert_eq!(SdoRequest::decode(&f), Err(SdoError::Unsupported(b0)));
        }
        let short = Frame::new(0x602, &[0x40, 0x41, 0x60]).unwrap();
        assert_eq!(SdoRequest::decode(&short), Err(SdoError::WrongLength(3)));
        assert_eq!(SdoResponse::decode(&short), Err(SdoError::WrongLength(3)));
        assert_eq!(SdoAbort::meaning(0x0602_0000), Some("object does not exist in the object dictionary"));
        assert_eq!(SdoAbort::meaning(0x1234), None);
    }
}
