//! A classic CAN data frame with an 11-bit identifier.

/// A classic CAN 2.0A data frame: 11-bit identifier, 0–8 data bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Frame {
    /// The 11-bit identifier.
    pub id: u16,
    /// The data length, 0–8.
    pub len: u8,
    /// The data; bytes past `len` are zero.
    pub data: [u8; 8],
}

/// The largest 11-bit identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;

impl Frame {
    /// A frame from an identifier and up to 8 bytes; `None` when the
    /// identifier is not 11-bit or there are more than 8 bytes.
    pub fn new(id: u16, bytes: &[u8]) -> Option<Frame> {
        if id > MAX_STANDARD_ID || bytes.len() > 8 {
            return None;
        }
        let mut data = [0u8; 8];
        data[..bytes.len()].copy_from_slice(bytes);
        Some(Frame { id, len: bytes.len() as u8, data })
    }

    /// The data bytes in use.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..(self.len.min(8)) as usize]
    }
}
