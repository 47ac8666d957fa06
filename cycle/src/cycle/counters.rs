//! What the cycle counts since start: frames in and out, each protection
//! error, drops and refusals. Every stage adds to the one `Counters`.

use can_proto::DecodeError;
use serde::Serialize;

/// What the cycle has counted since start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Counters {
    /// Cycles run.
    pub cycles: u64,
    /// Frames read from the bus.
    pub frames_rx: u64,
    /// Valid frames used, per kind: feedback R, feedback L, joystick, inclinometer, emergency stop.
    pub valid_feedback_r: u64,
    /// See `valid_feedback_r`.
    pub valid_feedback_l: u64,
    /// See `valid_feedback_r`.
    pub valid_joystick: u64,
    /// See `valid_feedback_r`.
    pub valid_inclinometer: u64,
    /// See `valid_feedback_r`.
    pub valid_emergency_stop: u64,
    /// Frames whose identifier we do not consume (other nodes' traffic).
    pub ignored: u64,
    /// Extended, remote or FD frames.
    pub foreign: u64,
    /// Frames of the wrong length.
    pub wrong_length: u64,
    /// Frames with a CRC mismatch.
    pub crc_errors: u64,
    /// Frames with a value out of range.
    pub out_of_range: u64,
    /// Repeated alive counters.
    pub counter_repeated: u64,
    /// Frames lost (from counter gaps).
    pub counter_lost: u64,
    /// Counter jumps.
    pub counter_jumps: u64,
    /// Controller error frames.
    pub error_frames: u64,
    /// Receive errors from the socket.
    pub rx_errors: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Sends refused because the transmit queue was full.
    pub tx_queue_full: u64,
    /// Other send errors.
    pub tx_errors: u64,
    /// Cycles that stopped draining at `max_frames_per_cycle`.
    pub drain_limit_hits: u64,
    /// Controller outputs rejected as not finite.
    pub controller_invalid: u64,
    /// Feedback samples the speed estimator could not time by their alive
    /// counter (a sender that stopped, a broken chain; see
    /// `SpeedEstimator::sample`): re-anchored, speed kept.
    pub feedback_resyncs: u64,
    /// VoltageCommand frames from another sender.
    pub foreign_commands: u64,
    /// Valid DriveSupply frames (both drives).
    pub valid_supply: u64,
    /// Valid DriveInhibit frames.
    pub valid_inhibit: u64,
    /// Drive profile changes made (at standstill).
    pub profile_changes: u64,
    /// Profile requests refused because the chair was not at standstill.
    pub profile_refused: u64,
}

impl Counters {
    /// Frames rejected for protection or range.
    pub fn rejected(&self) -> u64 {
        self.wrong_length + self.crc_errors + self.out_of_range + self.counter_repeated + self.counter_jumps
    }

    /// Counts a frame the codec refused; adds it to `rejected` unless it is
    /// only another node's traffic (an identifier we do not consume).
    pub fn count_decode_error(&mut self, e: DecodeError, rejected: &mut u32) {
        match e {
            DecodeError::WrongLength { .. } => self.wrong_length += 1,
            DecodeError::CrcMismatch { .. } => self.crc_errors += 1,
            DecodeError::OutOfRange { .. } => self.out_of_range += 1,
            DecodeError::UnknownId(_) => {
                self.ignored += 1;
                return;
            }
        }
        *rejected += 1;
    }
}
