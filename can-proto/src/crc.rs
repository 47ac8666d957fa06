//! CRC-8 SAE J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF,
//! no reflection (check value 0x4B over "123456789"), from the `crc`
//! crate's catalogue (`CRC_8_SAE_J1850`, table-driven, no allocation,
//! `no_std`). It replaced a table written here by hand: the same
//! 256-entry table, the same speed (`cargo bench -p can-proto --bench
//! e2e`), one less thing of ours to get wrong.

use crc::{CRC_8_SAE_J1850, Crc, Digest};

/// The algorithm.
pub const J1850: Crc<u8> = Crc::<u8>::new(&CRC_8_SAE_J1850);

/// A CRC in progress: feed it with `update`, end with `finalize`.
#[inline]
pub fn digest() -> Digest<'static, u8> {
    J1850.digest()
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

    #[test]
    fn incremental_equals_whole_and_the_definition() {
        let data: [u8; 64] = core::array::from_fn(|i| (i as u8).wrapping_mul(37).wrapping_add(11));
        for cut in [0, 1, 2, 7, 8, 33, 64] {
            let mut d = digest();
            d.update(&data[..cut]);
            d.update(&data[cut..]);
            assert_eq!(d.finalize(), crc8_sae_j1850(&data));
        }
        for n in 0..=64 {
            assert_eq!(crc8_sae_j1850(&data[..n]), bitwise(&data[..n]), "{n}");
        }
    }
}
