//! What the bus protection turned away, by cause: the codec's refusals
//! (length, CRC, range) and the alive counter's verdicts. The scan cycle's
//! counters and the log decoder's statistics each hold one, so a frame is
//! classified in one place and counted the same way by both.

use crate::{CounterCheck, DecodeError};

/// Frames refused or lost, by cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct ProtectionCounters {
    /// Frames of the wrong length.
    pub wrong_length: u64,
    /// Frames with a CRC mismatch.
    pub crc_errors: u64,
    /// Frames with a value out of range.
    pub out_of_range: u64,
    /// Repeated alive counters.
    pub counter_repeated: u64,
    /// Frames lost (the sum of the counter gaps within tolerance).
    pub counter_lost: u64,
    /// Counter jumps beyond tolerance (and 15, not a counter value).
    pub counter_jumps: u64,
}

impl ProtectionCounters {
    /// Counts a frame the codec refused. Returns false, counting nothing,
    /// for an unknown identifier: that is another node's traffic, not a
    /// protection error (each holder counts it as it names it).
    pub fn count(&mut self, e: &DecodeError) -> bool {
        match e {
            DecodeError::WrongLength { .. } => self.wrong_length += 1,
            DecodeError::CrcMismatch { .. } => self.crc_errors += 1,
            DecodeError::OutOfRange { .. } => self.out_of_range += 1,
            DecodeError::UnknownId(_) => return false,
        }
        true
    }

    /// Counts an alive counter's verdict; returns the frames it refused or
    /// found lost (0 for the first or the next counter).
    pub fn count_alive(&mut self, c: CounterCheck) -> u32 {
        match c {
            CounterCheck::First | CounterCheck::Ok => 0,
            CounterCheck::Lost { missing } => {
                self.counter_lost += missing as u64;
                missing as u32
            }
            CounterCheck::Repeated => {
                self.counter_repeated += 1;
                1
            }
            CounterCheck::Jump { .. } | CounterCheck::Invalid => {
                self.counter_jumps += 1;
                1
            }
        }
    }

    /// Frames refused for protection or range (lost frames are not
    /// refusals: nothing arrived to refuse).
    pub fn rejected(&self) -> u64 {
        self.wrong_length + self.crc_errors + self.out_of_range + self.counter_repeated + self.counter_jumps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_cause_is_counted_once_and_unknown_identifiers_are_not_protection_errors() {
        let mut p = ProtectionCounters::default();
        assert!(p.count(&DecodeError::WrongLength { id: 0x100, expected: 8, got: 7 }));
        assert!(p.count(&DecodeError::CrcMismatch { id: 0x100, expected: 1, got: 2 }));
        assert!(p.count(&DecodeError::OutOfRange { id: 0x100, signal: "x" }));
        assert!(!p.count(&DecodeError::UnknownId(0x123)));
        assert_eq!(p.count_alive(CounterCheck::First) + p.count_alive(CounterCheck::Ok), 0);
        assert_eq!(p.count_alive(CounterCheck::Lost { missing: 2 }), 2);
        assert_eq!(p.count_alive(CounterCheck::Repeated), 1);
        assert_eq!(p.count_alive(CounterCheck::Jump { delta: 5 }), 1);
        assert_eq!(p.count_alive(CounterCheck::Invalid), 1);
        let want =
            ProtectionCounters { wrong_length: 1, crc_errors: 1, out_of_range: 1, counter_repeated: 1, counter_lost: 2, counter_jumps: 2 };
        assert_eq!(p, want);
        assert_eq!(p.rejected(), 6, "lost frames are not refusals");
    }
}
