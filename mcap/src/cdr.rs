//! CDR, as ROS 2 serialises its messages (XCDR1, little endian, the
//! 4-byte encapsulation header `00 01 00 00`): each primitive aligned to
//! its size from the start of the body, strings as a u32 length counting
//! the NUL, then the bytes and the NUL; sequences as a u32 count then the
//! elements. Only what the run's messages need.

/// A message being serialised.
pub struct Cdr {
    b: Vec<u8>,
}

impl Default for Cdr {
    fn default() -> Self {
        Cdr::new()
    }
}

impl Cdr {
    /// A body after the little-endian CDR encapsulation header.
    pub fn new() -> Cdr {
        let mut b = Vec::with_capacity(512);
        b.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Cdr { b }
    }

    fn align(&mut self, n: usize) {
        while !(self.b.len() - 4).is_multiple_of(n) {
            self.b.push(0);
        }
    }

    /// A `uint8` or `bool`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.b.push(v);
        self
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.b.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.b.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `uint64`.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8);
        self.b.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.b.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `string`.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.b.extend_from_slice(s.as_bytes());
        self.b.push(0);
        self
    }

    /// A `float64[]`.
    pub fn f64_seq(&mut self, v: &[f64]) -> &mut Self {
        self.u32(v.len() as u32);
        for x in v {
            self.f64(*x);
        }
        self
    }

    /// A `string[]`.
    pub fn string_seq(&mut self, v: &[&str]) -> &mut Self {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
        self
    }

    /// A `uint8[N]` (a fixed array: no count).
    pub fn u8_array(&mut self, v: &[u8]) -> &mut Self {
        self.b.extend_from_slice(v);
        self
    }

    /// The serialised message.
    pub fn bytes(&self) -> &[u8] {
        &self.b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_the_body() {
        let mut c = Cdr::new();
        c.u8(1).f64(2.0).string("ab").u32(7);
        let b = c.bytes();
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        // u8 at 0, pad to 8, f64 at 8..16, string length at 16, "ab\0" at 20..23, pad, u32 at 24.
        assert_eq!(b.len(), 4 + 28);
        assert_eq!(&b[4 + 8..4 + 16], &2.0f64.to_le_bytes());
        assert_eq!(&b[4 + 16..4 + 20], &3u32.to_le_bytes());
        assert_eq!(&b[4 + 20..4 + 23], b"ab\0");
        assert_eq!(&b[4 + 24..4 + 28], &7u32.to_le_bytes());
    }
}
