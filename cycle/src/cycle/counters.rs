//! What the cycle counts since start: frames in and out, each protection
//! error, drops and refusals. Every stage adds to the one `Counters`.

use can_proto::{DecodeError, ProtectionCounters};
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
    /// What the bus protection refused or found lost, by cause (its keys
    /// sit here in the status and the black box, as they always did).
    #[serde(flatten)]
    pub protection: ProtectionCounters,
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
    /// Valid AutonomyCommand frames.
    pub valid_autonomy: u64,
    /// Valid SpeedScale frames.
    pub valid_speed_scale: u64,
    /// Hand-overs to the autonomy.
    pub autonomy_engaged: u64,
    /// Autonomy-button presses that could not hand over (the profile, the
    /// state, the stick or a silent collision monitor).
    pub autonomy_refused: u64,
    /// Hand-overs the user's stick ended.
    pub autonomy_preempted: u64,
    /// Times an engaged autonomy's command went stale (a controlled stop).
    pub autonomy_stale: u64,
    /// Valid AttendantJoystick frames.
    pub valid_attendant: u64,
    /// Control passed between the user and the attendant (at standstill).
    pub control_changes: u64,
    /// Requests to pass control refused (not at standstill, the receiving
    /// joystick silent or deflected, an autonomy driving).
    pub control_refused: u64,
    /// Valid SwitchInput frames.
    pub valid_switches: u64,
    /// Valid SipPuffInput frames.
    pub valid_sip_puff: u64,
    /// Valid HeadArrayInput frames.
    pub valid_head_array: u64,
    /// Latched drives begun (latched, or scanning's selection).
    pub latches: u64,
    /// Latched drives the user cancelled.
    pub latch_cancels: u64,
    /// Latched drives ended by `[inputs] latch_timeout_s`.
    pub latch_timeouts: u64,
    /// Latched drives ended by a stop (the stop switch, the input's
    /// silence, a fault, an inhibit).
    pub latch_aborts: u64,
    /// Head-array reverse toggles made (at standstill).
    pub head_reverse_toggles: u64,
    /// Head-array reverse toggles refused (while moving).
    pub head_reverse_refused: u64,
    /// Valid SeatRequest frames.
    pub valid_seat_request: u64,
    /// Valid SeatStatus frames.
    pub valid_seat_status: u64,
    /// Seat requests granted (an actuator moved, or a memory position
    /// began), each once.
    pub seat_moves: u64,
    /// Seat requests refused (not at standstill, something asking to
    /// drive, the seat silent or implausible, a memory position not set),
    /// each once.
    pub seat_refused: u64,
    /// Memory positions landed.
    pub seat_memory_landed: u64,
    /// Times the seat became implausible (a drive inhibit until reset).
    pub seat_implausible: u64,
}

impl Counters {
    /// Frames rejected for protection or range.
    pub fn rejected(&self) -> u64 {
        self.protection.rejected()
    }

    /// Counts a frame the codec refused; adds it to `rejected` unless it is
    /// only another node's traffic (an identifier we do not consume).
    pub fn count_decode_error(&mut self, e: DecodeError, rejected: &mut u32) {
        if self.protection.count(&e) {
            *rejected += 1;
        } else {
            self.ignored += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_protection_keys_stay_where_the_status_and_black_box_had_them() {
        let mut c = Counters { foreign: 1, error_frames: 2, ..Counters::default() };
        c.protection.crc_errors = 3;
        // The text as written (a serde_json Value would sort the keys).
        let text = serde_json::to_string(&c).unwrap();
        let at = |k: &str| text.find(&format!("\"{k}\":")).unwrap_or_else(|| panic!("{k} missing: {text}"));
        let order =
            ["foreign", "wrong_length", "crc_errors", "out_of_range", "counter_repeated", "counter_lost", "counter_jumps", "error_frames"];
        assert!(order.windows(2).all(|w| at(w[0]) < at(w[1])), "{text}");
        assert!(!text.contains("protection"), "flattened: {text}");
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v.as_object().unwrap().len(), 52, "every counter once: {text}");
        assert_eq!(v["crc_errors"], 3);
    }
}
