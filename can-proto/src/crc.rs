//! CRC-8 SAE J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF,
//! no reflection (check value 0x4B over "123456789"), table-driven.

const POLY: u8 = 0x1D;

const fn make_table() -> [u8; 256] {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut b = 0;
        while b < 8 {
            c = if c & 0x80 != 0 { (c << 1) ^ POLY } else { c << 1 };
            b += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

static TABLE: [u8; 256] = make_table();

/// Continues a CRC-8 SAE J1850 over `bytes` from an un-finalised `state`
/// (start from [`INIT`]); finish with [`finish`].
#[inline]
pub fn update(mut state: u8, bytes: &[u8]) -> u8 {
    for &b in bytes {
        state = TABLE[(state ^ b) as usize];
    }
    state
}

/// The initial value.
pub const INIT: u8 = 0xFF;

/// The final XOR.
#[inline]
pub fn finish(state: u8) -> u8 {
    state ^ 0xFF
}

/// CRC-8 SAE J1850 of `bytes`.
#[inline]
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    finish(update(INIT, bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
    }

    #[test]
    fn autosar_vectors() {
        // AUTOSAR SWS CRC Library, CRC8 (SAE J1850) examples.
        assert_eq!(crc8_sae_j1850(&[0x00, 0x00, 0x00, 0x00]), 0x59);
        assert_eq!(crc8_sae_j1850(&[0xF2, 0x01, 0x83]), 0x37);
        assert_eq!(crc8_sae_j1850(&[0x0F, 0xAA, 0x00, 0x55]), 0x79);
        assert_eq!(crc8_sae_j1850(&[0x00, 0xFF, 0x55, 0x11]), 0xB8);
        assert_eq!(crc8_sae_j1850(&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]), 0xCB);
        assert_eq!(crc8_sae_j1850(&[0x92, 0x6B, 0x55]), 0x8C);
        assert_eq!(crc8_sae_j1850(&[0xFF, 0xFF, 0xFF, 0xFF]), 0x74);
    }

    #[test]
    fn incremental_equals_whole() {
        let data = [1u8, 2, 3, 4, 5, 6, 7, 8, 9];
        let s = update(update(INIT, &data[..4]), &data[4..]);
        assert_eq!(finish(s), crc8_sae_j1850(&data));
    }
}
