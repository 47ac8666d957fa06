//! End-to-end protection that is AUTOSAR E2E Profile 1 (checked against
//! an implementation no one here wrote, PyPI's `autosar-e2e`:
//! `can-proto/tests/e2e_p01.rs`): a 4-bit alive counter in the low nibble
//! of byte 1 and Profile 1's CRC in byte 0 (the J1850 polynomial from 0x00,
//! no final XOR: [`crate::crc::P01`]), computed over the message's 16-bit
//! data ID (low byte, then high byte: Profile 1's `E2E_P01_DATAID_BOTH`)
//! followed by data bytes `1..DLC`.
//!
//! The counter runs 0..=14 and wraps, as Profile 1's does: 15 is not a
//! counter value, and a receiver refuses it (off-the-shelf E2E checkers
//! and drive firmware built on AUTOSAR's E2E library accept nothing else;
//! docs/can-protocol.md). The receiver's [`AliveChecker`] tells a repeated
//! frame, a few lost frames, a jump and an invalid value apart.

use crate::crc;
use crate::defs::MessageDef;

/// The CRC of a frame's data for a data ID (byte 0 is not covered).
#[inline]
pub fn crc_of(data_id: u16, data: &[u8]) -> u8 {
    let mut d = crc::digest();
    d.update(&data_id.to_le_bytes());
    d.update(data.get(1..).unwrap_or(&[]));
    d.finalize()
}

/// Writes the counter and then the CRC into `data[..def.dlc]`.
#[inline]
pub fn protect(def: &MessageDef, data: &mut [u8; 8], counter: u8) {
    if let Some(id) = def.data_id {
        data[1] = (data[1] & 0xF0) | (counter & 0x0F);
        data[0] = crc_of(id, &data[..def.dlc as usize]);
    }
}

/// Checks a protected frame's CRC: `Ok(counter)` or `Err((expected, got))`.
#[inline]
pub fn check(def: &MessageDef, data: &[u8]) -> Result<u8, (u8, u8)> {
    let Some(id) = def.data_id else { return Ok(0) };
    let expected = crc_of(id, data);
    let got = data.first().copied().unwrap_or(0);
    if expected == got { Ok(data.get(1).map_or(0, |b| b & 0x0F)) } else { Err((expected, got)) }
}

/// What a received alive counter says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CounterCheck {
    /// The first frame seen (or the first after a reset): nothing to compare.
    First,
    /// The next counter: nothing lost.
    Ok,
    /// The same counter as the last frame: a repeated (stale) frame.
    Repeated,
    /// Some frames were lost, within what the receiver tolerates.
    Lost {
        /// How many frames are missing.
        missing: u8,
    },
    /// The counter jumped further than the tolerance: the stream is out of
    /// sequence. The checker resynchronises on this frame.
    Jump {
        /// The counter difference, 2..=14.
        delta: u8,
    },
    /// 15, which is not a counter value (Profile 1): refused, not
    /// remembered.
    Invalid,
}

impl CounterCheck {
    /// Whether the frame may be used: the first, the next, or one after a
    /// tolerated loss; a repeated, jumped or invalid counter refuses it.
    pub fn usable(self) -> bool {
        matches!(self, CounterCheck::First | CounterCheck::Ok | CounterCheck::Lost { .. })
    }
}

impl CounterCheck {
    /// Whether the frame's data may be used (new data, in sequence or with a
    /// tolerated loss).
    pub fn is_usable(self) -> bool {
        matches!(self, CounterCheck::First | CounterCheck::Ok | CounterCheck::Lost { .. })
    }
}

/// The receiver-side alive-counter check for one message stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AliveChecker {
    last: Option<u8>,
    max_delta: u8,
}

/// The counter step a receiver tolerates by default: up to two lost frames.
pub const DEFAULT_MAX_DELTA: u8 = 3;

/// The number of alive-counter values: 0..=14 (Profile 1).
pub const COUNTER_VALUES: u8 = 15;

/// How far the alive counter moved from `from` to `to` (0..=14), or
/// `u8::MAX` when either is not a counter value.
#[inline]
pub const fn counter_step(from: u8, to: u8) -> u8 {
    if from >= COUNTER_VALUES || to >= COUNTER_VALUES {
        return u8::MAX;
    }
    (to + COUNTER_VALUES - from) % COUNTER_VALUES
}

impl Default for AliveChecker {
    fn default() -> Self {
        AliveChecker::new(DEFAULT_MAX_DELTA)
    }
}

impl AliveChecker {
    /// A checker that tolerates a counter step of up to `max_delta`
    /// (`max_delta − 1` lost frames); `max_delta` is clamped to 1..=13.
    pub const fn new(max_delta: u8) -> AliveChecker {
        let max_delta = if max_delta < 1 {
            1
        } else if max_delta > COUNTER_VALUES - 2 {
            COUNTER_VALUES - 2
        } else {
            max_delta
        };
        AliveChecker { last: None, max_delta }
    }

    /// Forgets the stream (after a timeout, the next frame is `First`).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Classifies a received counter and remembers it (a repeat is not
    /// remembered again; a jump resynchronises).
    pub fn check(&mut self, counter: u8) -> CounterCheck {
        let c = counter & 0x0F;
        if c >= COUNTER_VALUES {
            return CounterCheck::Invalid;
        }
        let Some(last) = self.last else {
            self.last = Some(c);
            return CounterCheck::First;
        };
        let delta = counter_step(last, c);
        let verdict = match delta {
            0 => return CounterCheck::Repeated,
            1 => CounterCheck::Ok,
            d if d <= self.max_delta => CounterCheck::Lost { missing: d - 1 },
            d => CounterCheck::Jump { delta: d },
        };
        self.last = Some(c);
        verdict
    }
}

/// The sender's side: the next counter value, 0..=14, wrapping to 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AliveCounter(u8);

impl AliveCounter {
    /// Returns the counter for the frame about to be sent, then advances.
    #[inline]
    pub fn next_value(&mut self) -> u8 {
        let c = self.0;
        self.0 = (self.0 + 1) % COUNTER_VALUES;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_step_wraps_at_fifteen() {
        assert_eq!((counter_step(14, 0), counter_step(3, 3), counter_step(5, 4), counter_step(13, 1)), (1, 0, 14, 3));
        assert_eq!((counter_step(15, 0), counter_step(2, 15)), (u8::MAX, u8::MAX));
    }

    #[test]
    fn the_sender_never_sends_15_and_the_receiver_refuses_it() {
        let mut tx = AliveCounter::default();
        let seq: Vec<u8> = (0..31).map(|_| tx.next_value()).collect();
        assert_eq!(&seq[..16], &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 0]);
        assert!(!seq.contains(&15));
        let mut rx = AliveChecker::default();
        assert_eq!(rx.check(13), CounterCheck::First);
        assert_eq!(rx.check(15), CounterCheck::Invalid);
        assert_eq!(rx.check(14), CounterCheck::Ok, "15 was not remembered");
        assert!(!CounterCheck::Invalid.is_usable());
    }

    #[test]
    fn counter_sequence_wraps_and_checks_ok() {
        let mut tx = AliveCounter::default();
        let mut rx = AliveChecker::default();
        assert_eq!(rx.check(tx.next_value()), CounterCheck::First);
        for _ in 0..40 {
            assert_eq!(rx.check(tx.next_value()), CounterCheck::Ok);
        }
    }

    #[test]
    fn repeat_loss_and_jump_are_told_apart() {
        let mut rx = AliveChecker::new(3);
        assert_eq!(rx.check(13), CounterCheck::First);
        assert_eq!(rx.check(14), CounterCheck::Ok);
        assert_eq!(rx.check(14), CounterCheck::Repeated);
        assert_eq!(rx.check(14), CounterCheck::Repeated);
        assert_eq!(rx.check(0), CounterCheck::Ok, "wrap 14 -> 0");
        assert_eq!(rx.check(2), CounterCheck::Lost { missing: 1 });
        assert_eq!(rx.check(5), CounterCheck::Lost { missing: 2 });
        assert_eq!(rx.check(10), CounterCheck::Jump { delta: 5 });
        assert_eq!(rx.check(11), CounterCheck::Ok, "resynchronised on the jump");
        assert_eq!(rx.check(1), CounterCheck::Jump { delta: 5 }, "11 -> 1 wraps: a step of 5 is beyond 3");
        rx.reset();
        assert_eq!(rx.check(7), CounterCheck::First);
        assert_eq!(rx.check(6), CounterCheck::Jump { delta: 14 }, "going backwards is a jump");
    }

    #[test]
    fn usable() {
        assert!(CounterCheck::Ok.is_usable() && CounterCheck::Lost { missing: 1 }.is_usable() && CounterCheck::First.is_usable());
        assert!(!CounterCheck::Repeated.is_usable() && !CounterCheck::Jump { delta: 9 }.is_usable());
    }
}
