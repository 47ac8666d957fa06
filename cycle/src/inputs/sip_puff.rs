//! Sip-and-puff: the mouthpiece's pressure against the user's calibration
//! (`[inputs]`: the neutral offset and a soft and a hard threshold each way)
//! into one of four directions, the usual four-command mapping of
//! commercial controllers: a hard puff forward, a hard sip reverse (and, in
//! latched drive, the cancel), a soft puff right, a soft sip left. Between
//! the soft thresholds: nothing. The classification is debounced by
//! `sip_puff_settle_ms` (a hard puff rises through soft: without it every
//! hard puff would first turn right).

use super::{Held, InputsConfig};

/// The direction this pressure asks for, Pa (puff positive).
pub fn classify(pressure_pa: f64, c: &InputsConfig) -> Held {
    let p = pressure_pa - c.sip_puff_neutral_pa;
    let mut h = Held::default();
    if !p.is_finite() {
        return h;
    }
    if p >= c.puff_hard_pa {
        h.forward = true;
    } else if p >= c.puff_soft_pa {
        h.right = true;
    } else if p <= -c.sip_hard_pa {
        h.reverse = true;
    } else if p <= -c.sip_soft_pa {
        h.left = true;
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pressures_classify_against_the_calibration() {
        let c = InputsConfig::default();
        let at = |p: f64| classify(p, &c);
        assert!(at(0.0).none());
        assert!(at(c.puff_soft_pa - 1.0).none());
        assert!(at(c.puff_soft_pa).right);
        assert!(at(c.puff_hard_pa).forward);
        assert!(at(-c.sip_soft_pa).left);
        assert!(at(-c.sip_hard_pa - 1.0).reverse);
        assert!(at(f64::NAN).none());
        // The neutral offset shifts every threshold.
        let shifted = InputsConfig { sip_puff_neutral_pa: 200.0, ..c };
        assert!(classify(c.puff_soft_pa, &shifted).none());
        assert!(classify(c.puff_soft_pa + 200.0, &shifted).right);
    }
}
