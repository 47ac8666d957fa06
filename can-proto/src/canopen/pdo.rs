//! PDO mapping (CiA 301 §7.4.7.4): each mapped object is a 32-bit entry
//! `index << 16 | sub << 8 | bits`, packed in order, little-endian, into at
//! most 64 bits. The same packing serves the drive (which fills its TPDOs
//! and reads its RPDOs from its dictionary) and the master (which knows the
//! mapping it configured by SDO).

use crate::Frame;

/// One mapped object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MapEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Length in bits (8, 16 or 32 here).
    pub bits: u8,
}

impl MapEntry {
    /// An entry.
    pub const fn new(index: u16, sub: u8, bits: u8) -> MapEntry {
        MapEntry { index, sub, bits }
    }

    /// Its value in a mapping object (`0x1600`/`0x1A00` sub 1–8).
    pub const fn raw(self) -> u32 {
        (self.index as u32) << 16 | (self.sub as u32) << 8 | self.bits as u32
    }

    /// The entry a mapping object's value names.
    pub const fn from_raw(v: u32) -> MapEntry {
        MapEntry { index: (v >> 16) as u16, sub: (v >> 8) as u8, bits: v as u8 }
    }
}

/// A PDO's mapping: up to eight entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PdoMapping {
    entries: [Option<MapEntry>; 8],
    count: u8,
}

/// Why a mapping cannot be built or a frame not unpacked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PdoError {
    /// More than eight entries or more than 64 bits.
    TooLong,
    /// An entry whose length is not a whole number of bytes up to 32 bits.
    BadLength(MapEntry),
    /// The frame is shorter than the mapping.
    ShortFrame { expected: u8, got: u8 },
}

impl PdoMapping {
    /// A mapping of these entries, in order.
    pub fn new(entries: &[MapEntry]) -> Result<PdoMapping, PdoError> {
        let mut m = PdoMapping::default();
        for e in entries {
            m.push(*e)?;
        }
        Ok(m)
    }

    /// Appends an entry.
    pub fn push(&mut self, e: MapEntry) -> Result<(), PdoError> {
        if !matches!(e.bits, 8 | 16 | 32) {
            return Err(PdoError::BadLength(e));
        }
        if self.count as usize >= 8 || self.len_bytes() as u32 + e.bits as u32 / 8 > 8 {
            return Err(PdoError::TooLong);
        }
        self.entries[self.count as usize] = Some(e);
        self.count += 1;
        Ok(())
    }

    /// The entries.
    pub fn entries(&self) -> impl Iterator<Item = MapEntry> + '_ {
        self.entries.iter().take(self.count as usize).flatten().copied()
    }

    /// How many entries.
    pub fn count(&self) -> u8 {
        self.count
    }

    /// Its length in bytes.
    pub fn len_bytes(&self) -> u8 {
        self.entries().map(|e| e.bits / 8).sum()
    }

    /// The frame with COB-ID `id` carrying `values` (one raw value per
    /// entry, truncated to the entry's length).
    pub fn pack(&self, id: u16, values: &[u32]) -> Frame {
        let mut data = [0u8; 8];
        let mut at = 0usize;
        for (e, v) in self.entries().zip(values.iter().chain(core::iter::repeat(&0))) {
            let n = (e.bits / 8) as usize;
            data[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
            at += n;
        }
        Frame { id, len: at as u8, data }
    }

    /// Each entry's raw value from a frame, into `out` (in entry order;
    /// sign-extend with [`sign_extend`] where the object is signed).
    pub fn unpack(&self, frame: &Frame, out: &mut [u32; 8]) -> Result<(), PdoError> {
        if frame.len < self.len_bytes() {
            return Err(PdoError::ShortFrame { expected: self.len_bytes(), got: frame.len });
        }
        let mut at = 0usize;
        for (k, e) in self.entries().enumerate() {
            let n = (e.bits / 8) as usize;
            let mut b = [0u8; 4];
            b[..n].copy_from_slice(&frame.data[at..at + n]);
            out[k] = u32::from_le_bytes(b);
            at += n;
        }
        Ok(())
    }
}

/// A raw value of `bits` bits read as signed.
pub fn sign_extend(raw: u32, bits: u8) -> i32 {
    let shift = 32 - bits.clamp(1, 32) as u32;
    ((raw << shift) as i32) >> shift
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mapping_packs_and_unpacks_in_order() {
        let m = PdoMapping::new(&[MapEntry::new(0x6041, 0, 16), MapEntry::new(0x606C, 0, 32), MapEntry::new(0x6077, 0, 16)]).unwrap();
        assert_eq!(m.len_bytes(), 8);
        assert_eq!(MapEntry::new(0x6041, 0, 16).raw(), 0x6041_0010);
        assert_eq!(MapEntry::from_raw(0x606C_0020), MapEntry::new(0x606C, 0, 32));
        let f = m.pack(0x182, &[0x0237, (-1234i32) as u32, (-50i16) as u16 as u32]);
        assert_eq!(f.len, 8);
        let mut out = [0u32; 8];
        m.unpack(&f, &mut out).unwrap();
        assert_eq!(out[0], 0x0237);
        assert_eq!(sign_extend(out[1], 32), -1234);
        assert_eq!(sign_extend(out[2], 16), -50);
        let short = Frame::new(0x182, &[0, 0]).unwrap();
        assert_eq!(m.unpack(&short, &mut out), Err(PdoError::ShortFrame { expected: 8, got: 2 }));
        let mut full = m;
        assert_eq!(full.push(MapEntry::new(0x6078, 0, 16)), Err(PdoError::TooLong));
        assert_eq!(PdoMapping::new(&[MapEntry::new(0x6041, 0, 12)]), Err(PdoError::BadLength(MapEntry::new(0x6041, 0, 12))));
    }
}
