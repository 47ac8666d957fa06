//! Signal layouts and the bit packer. All signals are Intel (little-endian)
//! byte order; a signal's start bit is the position of its least significant
//! bit, with bit `8·b + k` being bit `k` of byte `b` (the DBC's `@1`).

/// One signal of a message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalDef {
    /// The DBC name.
    pub name: &'static str,
    /// Least significant bit position (Intel numbering).
    pub start_bit: u8,
    /// Length in bits, 1–64.
    pub len: u8,
    /// Two's complement signed.
    pub signed: bool,
    /// Physical = raw · scale + offset.
    pub scale: f64,
    /// Physical = raw · scale + offset.
    pub offset: f64,
    /// Smallest valid physical value.
    pub min: f64,
    /// Largest valid physical value.
    pub max: f64,
    /// Unit of the physical value.
    pub unit: &'static str,
    /// What it means.
    pub comment: &'static str,
}

impl SignalDef {
    /// A signal with every field given positionally (for the tables).
    #[allow(clippy::too_many_arguments)]
    pub const fn new(
        name: &'static str,
        start_bit: u8,
        len: u8,
        signed: bool,
        scale: f64,
        offset: f64,
        min: f64,
        max: f64,
        unit: &'static str,
        comment: &'static str,
    ) -> SignalDef {
        SignalDef { name, start_bit, len, signed, scale, offset, min, max, unit, comment }
    }

    #[inline]
    fn mask(&self) -> u64 {
        if self.len >= 64 { u64::MAX } else { (1u64 << self.len) - 1 }
    }

    /// The raw integer of this signal in a frame's 64-bit little-endian word.
    #[inline]
    pub fn raw(&self, word: u64) -> i64 {
        let v = (word >> self.start_bit) & self.mask();
        if self.signed && self.len < 64 && (v >> (self.len - 1)) & 1 == 1 { (v | !self.mask()) as i64 } else { v as i64 }
    }

    /// The physical value in a frame's word.
    #[inline]
    pub fn physical(&self, word: u64) -> f64 {
        self.raw(word) as f64 * self.scale + self.offset
    }

    /// The physical value, or `None` when it is outside `[min, max]`.
    #[inline]
    pub fn checked(&self, word: u64) -> Option<f64> {
        let v = self.physical(word);
        // Compare in raw units to be exact at the limits.
        let lo = round((self.min - self.offset) / self.scale);
        let hi = round((self.max - self.offset) / self.scale);
        let raw = self.raw(word) as f64;
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        (raw >= lo && raw <= hi).then_some(v)
    }

    /// Writes a raw integer (truncated to the signal's width) into `word`.
    #[inline]
    pub fn put_raw(&self, word: &mut u64, raw: i64) {
        let m = self.mask();
        *word = (*word & !(m << self.start_bit)) | (((raw as u64) & m) << self.start_bit);
    }

    /// Writes a physical value, rounded to the resolution and saturated at
    /// `[min, max]`; a NaN is written as the value nearest zero in range.
    #[inline]
    pub fn put(&self, word: &mut u64, physical: f64) {
        let v = if physical.is_nan() { 0.0f64.clamp(self.min, self.max) } else { physical.clamp(self.min, self.max) };
        let raw = round((v - self.offset) / self.scale) as i64;
        self.put_raw(word, raw);
    }
}

/// `f64::round` (half away from zero) without `std`, so the codecs build
/// for firmware (`--no-default-features`): exact for |x| < 2⁵², and x
/// itself beyond (already an integer) or when not finite.
#[inline]
pub fn round(x: f64) -> f64 {
    if !x.is_finite() || x.abs() >= 4_503_599_627_370_496.0 {
        return x;
    }
    let t = x as i64 as f64;
    let f = x - t;
    if f >= 0.5 {
        t + 1.0
    } else if f <= -0.5 {
        t - 1.0
    } else {
        t
    }
}

/// The 64-bit little-endian word of a frame's data.
#[inline]
pub fn word_of(data: &[u8; 8]) -> u64 {
    u64::from_le_bytes(*data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(feature = "std")]
    #[test]
    fn the_no_std_round_is_std_round() {
        let mut x = -3.0e6;
        while x < 3.0e6 {
            for v in [x, x + 0.5, x - 0.5, x + 0.4999999999, x + 0.5000000001, -x] {
                assert_eq!(round(v), v.round(), "{v}");
            }
            x += 1234.567;
        }
        for v in [0.49999999999999994, -0.49999999999999994, 2.5, -2.5, 1e17, f64::INFINITY] {
            assert_eq!(round(v), v.round(), "{v}");
        }
        assert!(round(f64::NAN).is_nan());
    }

    const S: SignalDef = SignalDef::new("s", 18, 14, true, 0.001, 0.0, -8.0, 8.0, "m", "");
    const U: SignalDef = SignalDef::new("u", 16, 32, false, 1.0, 0.0, 0.0, 4294967295.0, "", "");

    #[test]
    fn signed_round_trip_across_bytes() {
        for v in [-8.0, -0.001, 0.0, 0.001, 1.234, 7.999, 8.0] {
            let mut w = 0u64;
            S.put(&mut w, v);
            assert!((S.physical(w) - v).abs() < 1e-9, "{v}");
            assert!(S.checked(w).is_some());
        }
        let mut w = u64::MAX;
        S.put(&mut w, -1.0);
        let field = ((1u64 << 14) - 1) << 18;
        assert_eq!(w & !field, !field, "neighbours untouched");
    }

    #[test]
    fn saturates_and_checks_range() {
        let mut w = 0;
        S.put(&mut w, 100.0);
        assert_eq!(S.physical(w), 8.0);
        S.put_raw(&mut w, 8191);
        assert!(S.checked(w).is_none(), "8.191 m is outside [-8, 8]");
        U.put(&mut w, 4294967295.0);
        assert_eq!(U.raw(w), 4294967295);
    }
}
