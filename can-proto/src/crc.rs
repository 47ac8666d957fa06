//! CRC-8 with the SAE J1850 polynomial 0x1D, not reflected, in two
//! parametrisations, both from the `crc` crate's catalogue (table-driven,
//! no allocation, `no_std`; it replaced a table written here by hand):
//!
//! - [`J1850`]: AUTOSAR's `Crc_CalculateCRC8` called once with
//!   `IsFirstCall = TRUE`: initial value 0xFF, final XOR 0xFF (check value
//!   0x4B over "123456789"; the AUTOSAR CRC library's vectors are the tests);
//! - [`P01`]: what E2E Profile 1 computes with it ([`crate::e2e`]): its
//!   `E2E_P01Protect` calls `Crc_CalculateCRC8` with start value 0xFF and
//!   `IsFirstCall = FALSE`, which the library XORs with 0xFF, so the
//!   register starts at 0x00, and XORs the result with 0xFF again, undoing
//!   the library's final XOR: initial value 0x00, no final XOR, the
//!   catalogue's CRC-8/GSM-A (check value 0x37).

use crc::{CRC_8_GSM_A, CRC_8_SAE_J1850, Crc, Digest};

/// CRC-8 SAE J1850 as the AUTOSAR CRC library computes it in one call.
pub const J1850: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// The CRC E2E Profile 1 writes: the J1850 polynomial from 0x00, no final
/// XOR.
pub const P01: Crc<u8> = Crc::<u8>::new(&CRC_8_GSM_A);

/// A Profile 1 CRC in progress: feed it with `update`, end with `finalize`.
#[inline]
pub fn digest() -> Digest<'static, u8> {
    P01.digest()
}

/// CRC-8 SAE J1850 of `bytes`.
#[inline]
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    J1850.checksum(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition, bit by bit: the reference the crate is held to.
    fn bitwise(bytes: &[u8]) -> u8 {
        let mut c = 0xFFu8;
        for &b in bytes {
            c ^= b;
            for _ in 0..8 {
                c = if c & 0x80 != 0 { (c << 1) ^ 0x1D } else { c << 1 };
            }
        }
        c ^ 0xFF
    }

    #[test]
    fn check_value() {
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
    }

    #[test]
    fn autosar_vectors() {
        // AUTOSAR SWS CRC Library, CRC8 (SAE J1850) examples.
        for (data, crc) in [
            (&[0x00, 0x00, 0x00, 0x00][..], 0x59),
            (&[0xF2, 0x01, 0x83], 0x37),
            (&[0x0F, 0xAA, 0x00, 0x55], 0x79),
            (&[0x00, 0xFF, 0x55, 0x11], 0xB8),
            (&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF], 0xCB),
            (&[0x92, 0x6B, 0x55], 0x8C),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x74),
        ] {
            assert_eq!(crc8_sae_j1850(data), crc, "{data:02X?}");
            assert_eq!(bitwise(data), crc, "{data:02X?}");
        }
    }

    /// Profile 1's chaining of the library call, as AUTOSAR writes it:
    /// start value 0xFF with IsFirstCall = FALSE (the library XORs it with
    /// 0xFF), the library's final XOR, then Profile 1's XOR with 0xFF.
    fn p01_as_autosar_writes_it(bytes: &[u8]) -> u8 {
        let library = |data: &[u8], start: u8| {
            let mut c = start ^ 0xFF;
            for &b in data {
                c ^= b;
                for _ in 0..8 {
                    c = if c & 0x80 != 0 { (c << 1) ^ 0x1D } else { c << 1 };
                }
            }
            c ^ 0xFF
        };
        let mut crc = 0xFF;
        for b in bytes {
            crc = library(core::slice::from_ref(b), crc);
        }
        crc ^ 0xFF
    }

    #[test]
    fn incremental_equals_whole_and_the_definition() {
        let data: [u8; 64] = core::array::from_fn(|i| (i as u8).wrapping_mul(37).wrapping_add(11));
        for cut in [0, 1, 2, 7, 8, 33, 64] {
            let mut d = digest();
            d.update(&data[..cut]);
            d.update(&data[cut..]);
            assert_eq!(d.finalize(), P01.checksum(&data));
        }
        assert_eq!(P01.checksum(b"123456789"), 0x37);
        for n in 0..=64 {
            assert_eq!(P01.checksum(&data[..n]), p01_as_autosar_writes_it(&data[..n]), "{n}");
        }
        for n in 0..=64 {
            assert_eq!(crc8_sae_j1850(&data[..n]), bitwise(&data[..n]), "{n}");
        }
    }
}
