//! The input stage: drain the bus, non-blocking, into the input image (the
//! newest valid frame of each consumed message and when it came), each
//! stream's alive counter checked by its own named checker, every accepted
//! encoder sample into its wheel's speed estimator, and every frame
//! counted. What the drive logic reads comes only from here.

use super::Counters;
use crate::estimator::SpeedEstimator;
use can_bus::{Bus, ControllerState, Received};
use can_proto::defs;
use can_proto::{
    AliveChecker, AttendantJoystick, AutonomyCommand, DecodeError, DriveInhibit, DriveSupply, EmergencyStop, Frame, HeadArrayInput,
    Inclinometer, Joystick, MotorFeedback, SeatRequest, SeatStatus, SipPuffInput, SpeedScale, SwitchInput, VoltageCommand,
};

/// The newest valid frame of each consumed message, with its receive time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InputImage {
    /// Drive feedback `[R, L]` and when it arrived.
    pub feedback: [Option<(MotorFeedback, f64)>; 2],
    /// The joystick and when it arrived.
    pub joystick: Option<(Joystick, f64)>,
    /// The inclinometer and when it arrived.
    pub inclinometer: Option<(Inclinometer, f64)>,
    /// Each drive's measured battery voltage `[R, L]` and when it arrived.
    pub supply: [Option<(DriveSupply, f64)>; 2],
    /// The inhibit inputs and when they arrived.
    pub inhibit: Option<(DriveInhibit, f64)>,
    /// The attendant's joystick and when it arrived.
    pub attendant: Option<(AttendantJoystick, f64)>,
    /// The switch array and when it arrived.
    pub switches: Option<(SwitchInput, f64)>,
    /// The sip-and-puff sensor and when it arrived.
    pub sip_puff: Option<(SipPuffInput, f64)>,
    /// The head array and when it arrived.
    pub head_array: Option<(HeadArrayInput, f64)>,
    /// The user's seat request and when it arrived.
    pub seat_request: Option<(SeatRequest, f64)>,
    /// The seat module's angles and when they arrived.
    pub seat_status: Option<(SeatStatus, f64)>,
    /// The autonomy's newest command and when it arrived.
    pub autonomy: Option<(AutonomyCommand, f64)>,
    /// The collision monitor's newest speed scale and when it arrived.
    pub speed_scale: Option<(SpeedScale, f64)>,
    /// When the newest EmergencyStop that passed its CRC arrived (its
    /// fields, in range or not, do not matter: every such frame is a stop).
    pub emergency_stop_s: Option<f64>,
    /// An EmergencyStop stands: one arrived within
    /// `[supervisor] emergency_stop_hold_ms` (set each cycle).
    pub emergency_stop: bool,
    /// The bus controller is bus-off (from error frames; cleared on restart).
    pub bus_off: bool,
    /// The bus controller is error-passive.
    pub error_passive: bool,
    /// A VoltageCommand from another sender arrived this cycle.
    pub foreign_command: bool,
    /// Wheel travel `[R, L]` since this stretch of Ready or WaitNeutral
    /// began, rad (signed: the estimator's noise averages out).
    pub standstill_travel_rad: [f64; 2],
    /// The chassis' travel against its reference since the command reached
    /// the battery's limit while Driving or Stopping, m.
    pub roll_back_m: f64,
}

/// One alive-counter checker per protected stream the cycle consumes (E2E
/// Profile 1's receiver side), by name.
#[derive(Debug, Clone, Copy, Default)]
struct E2eCheckers {
    /// MotorFeedback `[R, L]`.
    feedback: [AliveChecker; 2],
    /// DriveSupply `[R, L]`.
    supply: [AliveChecker; 2],
    joystick: AliveChecker,
    inclinometer: AliveChecker,
    emergency_stop: AliveChecker,
    inhibit: AliveChecker,
    autonomy: AliveChecker,
    speed_scale: AliveChecker,
    attendant: AliveChecker,
    switches: AliveChecker,
    sip_puff: AliveChecker,
    head_array: AliveChecker,
    seat_request: AliveChecker,
    seat_status: AliveChecker,
}

/// The input stage's state.
pub(super) struct InputStage {
    /// The input image.
    pub image: InputImage,
    /// Each wheel's speed estimator `[R, L]`.
    pub estimators: [SpeedEstimator; 2],
    checkers: E2eCheckers,
}

/// What one drain hands over besides the image: frames refused this cycle.
struct Drain<'a> {
    now_s: f64,
    deadline_wall_ns: Option<i64>,
    counters: &'a mut Counters,
    rejected: u32,
}

impl Drain<'_> {
    /// Classifies a counter; returns whether the frame may be used.
    fn accept(&mut self, checker: &mut AliveChecker, counter: u8) -> bool {
        let c = checker.check(counter);
        self.rejected += self.counters.protection.count_alive(c);
        c.usable()
    }

    fn refused(&mut self, e: DecodeError) {
        self.counters.count_decode_error(e, &mut self.rejected);
    }
}

impl InputStage {
    pub fn new(estimator: SpeedEstimator) -> InputStage {
        InputStage { image: InputImage::default(), estimators: [estimator; 2], checkers: E2eCheckers::default() }
    }

    /// Drains the bus (at most `max_frames`) into the input image and
    /// every accepted encoder sample into its speed estimator. Returns the
    /// frames rejected this cycle.
    pub fn drain(
        &mut self,
        bus: &mut impl Bus,
        now_s: f64,
        deadline_wall_ns: Option<i64>,
        max_frames: u32,
        counters: &mut Counters,
        mut cia402: Option<&mut crate::cia402::Cia402Master>,
    ) -> u32 {
        let mut d = Drain { now_s, deadline_wall_ns, counters, rejected: 0 };
        for n in 0..=max_frames {
            if n == max_frames {
                d.counters.drain_limit_hits += 1;
                break;
            }
            let item = match bus.try_recv() {
                Ok(Some(item)) => item,
                Ok(None) => break,
                Err(_) => {
                    d.counters.rx_errors += 1;
                    break;
                }
            };
            d.counters.frames_rx += 1;
            match item {
                // The CiA 402 drives' frames go to their master.
                Received::Frame(f) if cia402.as_deref().is_some_and(|m| m.takes(&f)) => {
                    let age = frame_age_s(bus, d.deadline_wall_ns);
                    if let Some(m) = cia402.as_deref_mut() {
                        m.hear_at(&f, now_s, now_s - age.clamp(0.0, 0.05));
                    }
                }
                Received::Frame(f) => self.frame(bus, &f, &mut d),
                Received::Foreign => d.counters.foreign += 1,
                Received::Error(st) => {
                    d.counters.error_frames += 1;
                    self.error_frame(st);
                }
            }
        }
        d.rejected
    }

    /// The bus controller's state from an error frame.
    fn error_frame(&mut self, st: ControllerState) {
        if st.restarted {
            self.image.bus_off = false;
            self.image.error_passive = false;
        }
        if st.leaves_error_passive() {
            // Back below error-passive without a bus-off (a loose connector
            // that recovered): the cause is gone, so the latched fault can
            // be reset. It used to clear only on a restart after bus-off.
            self.image.error_passive = false;
        }
        self.image.bus_off |= st.bus_off;
        self.image.error_passive |= st.error_passive;
    }

    /// One data frame, by its identifier.
    fn frame(&mut self, bus: &impl Bus, frame: &Frame, d: &mut Drain) {
        match frame.id {
            id if id == defs::MOTOR_FEEDBACK_R.id || id == defs::MOTOR_FEEDBACK_L.id => self.feedback(bus, frame, d),
            id if id == defs::JOYSTICK.id => {
                keep(d, Joystick::decode(frame), &mut self.checkers.joystick, &mut self.image.joystick, |c| &mut c.valid_joystick)
            }
            id if id == defs::DRIVE_SUPPLY_R.id || id == defs::DRIVE_SUPPLY_L.id => self.supply(frame, d),
            id if id == defs::DRIVE_INHIBIT.id => {
                keep(d, DriveInhibit::decode(frame), &mut self.checkers.inhibit, &mut self.image.inhibit, |c| &mut c.valid_inhibit)
            }
            id if id == defs::INCLINOMETER.id => {
                keep(d, Inclinometer::decode(frame), &mut self.checkers.inclinometer, &mut self.image.inclinometer, |c| {
                    &mut c.valid_inclinometer
                })
            }
            id if id == defs::ATTENDANT_JOYSTICK.id => {
                keep(d, AttendantJoystick::decode(frame), &mut self.checkers.attendant, &mut self.image.attendant, |c| {
                    &mut c.valid_attendant
                })
            }
            id if id == defs::SWITCH_INPUT.id => {
                keep(d, SwitchInput::decode(frame), &mut self.checkers.switches, &mut self.image.switches, |c| &mut c.valid_switches)
            }
            id if id == defs::SIP_PUFF_INPUT.id => {
                keep(d, SipPuffInput::decode(frame), &mut self.checkers.sip_puff, &mut self.image.sip_puff, |c| &mut c.valid_sip_puff)
            }
            id if id == defs::HEAD_ARRAY_INPUT.id => {
                keep(d, HeadArrayInput::decode(frame), &mut self.checkers.head_array, &mut self.image.head_array, |c| {
                    &mut c.valid_head_array
                })
            }
            id if id == defs::SEAT_REQUEST.id => {
                keep(d, SeatRequest::decode(frame), &mut self.checkers.seat_request, &mut self.image.seat_request, |c| {
                    &mut c.valid_seat_request
                })
            }
            id if id == defs::SEAT_STATUS.id => {
                keep(d, SeatStatus::decode(frame), &mut self.checkers.seat_status, &mut self.image.seat_status, |c| {
                    &mut c.valid_seat_status
                })
            }
            id if id == defs::AUTONOMY_COMMAND.id => {
                keep(d, AutonomyCommand::decode(frame), &mut self.checkers.autonomy, &mut self.image.autonomy, |c| &mut c.valid_autonomy)
            }
            id if id == defs::SPEED_SCALE.id => {
                keep(d, SpeedScale::decode(frame), &mut self.checkers.speed_scale, &mut self.image.speed_scale, |c| {
                    &mut c.valid_speed_scale
                })
            }
            id if id == defs::EMERGENCY_STOP.id => self.emergency_stop(frame, d),
            id if id == defs::VOLTAGE_COMMAND.id => self.voltage_command(frame, d),
            _ => d.counters.ignored += 1,
        }
    }

    fn feedback(&mut self, bus: &impl Bus, frame: &Frame, d: &mut Drain) {
        match MotorFeedback::decode(frame) {
            Ok(fb) => {
                let w = fb.side.index();
                if d.accept(&mut self.checkers.feedback[w], fb.counter) {
                    let age = frame_age_s(bus, d.deadline_wall_ns);
                    self.image.feedback[w] = Some((fb, d.now_s - age.clamp(0.0, 0.05)));
                    self.estimators[w].sample(fb.position_counts, fb.counter, d.now_s - age.clamp(0.0, 1.0));
                    if w == 0 {
                        d.counters.valid_feedback_r += 1;
                    } else {
                        d.counters.valid_feedback_l += 1;
                    }
                }
            }
            Err(e) => d.refused(e),
        }
    }

    fn supply(&mut self, frame: &Frame, d: &mut Drain) {
        match DriveSupply::decode(frame) {
            Ok(m) => {
                let w = m.side.index();
                keep(d, Ok(m), &mut self.checkers.supply[w], &mut self.image.supply[w], |c| &mut c.valid_supply);
            }
            Err(e) => d.refused(e),
        }
    }

    fn emergency_stop(&mut self, frame: &Frame, d: &mut Drain) {
        match EmergencyStop::decode(frame) {
            Ok(m) => {
                // A stop request is honoured even out of sequence.
                let _ = d.accept(&mut self.checkers.emergency_stop, m.counter);
                self.image.emergency_stop_s = Some(d.now_s);
                d.counters.valid_emergency_stop += 1;
            }
            Err(e) => {
                // Its CRC passed (the codec checks length and CRC first),
                // only a field is out of range: still a stop.
                if matches!(e, DecodeError::OutOfRange { .. }) {
                    self.image.emergency_stop_s = Some(d.now_s);
                }
                d.refused(e)
            }
        }
    }

    /// The daemon's own message from another sender (its own frames never
    /// come back to its socket): a second controller on the bus.
    fn voltage_command(&mut self, frame: &Frame, d: &mut Drain) {
        match VoltageCommand::decode(frame) {
            // One that passes its CRC (whatever its fields) is a second
            // controller's; a corrupt one is counted as such.
            Ok(_) | Err(DecodeError::OutOfRange { .. }) => {
                d.counters.foreign_commands += 1;
                self.image.foreign_command = true;
            }
            Err(e) => d.refused(e),
        }
    }
}

/// A protected message the image keeps as it came: its alive counter.
trait Counted: Copy {
    fn counter(&self) -> u8;
}

macro_rules! counted {
    ($($t:ty),*) => {$(
        impl Counted for $t {
            fn counter(&self) -> u8 {
                self.counter
            }
        }
    )*};
}
counted!(
    Joystick,
    DriveSupply,
    DriveInhibit,
    Inclinometer,
    AutonomyCommand,
    SpeedScale,
    AttendantJoystick,
    SwitchInput,
    SipPuffInput,
    HeadArrayInput,
    SeatRequest,
    SeatStatus
);

/// The one handler of a protected message the image keeps: decoded, its
/// counter checked by its stream's checker, stored with the cycle's time
/// in its slot and counted valid (`valid` names the counter); a refusal
/// counted by cause. (Feedback, the emergency stop and a foreign command
/// do more, and have their own.)
fn keep<M: Counted>(
    d: &mut Drain,
    decoded: Result<M, DecodeError>,
    checker: &mut AliveChecker,
    slot: &mut Option<(M, f64)>,
    valid: fn(&mut Counters) -> &mut u64,
) {
    match decoded {
        Ok(m) => {
            if d.accept(checker, m.counter()) {
                *slot = Some((m, d.now_s));
                *valid(d.counters) += 1;
            }
        }
        Err(e) => d.refused(e),
    }
}

/// How long ago the frame the bus just gave reached the socket, s: from
/// the cycle's wall-clock deadline and the frame's kernel stamp in whole
/// microseconds when both are known (what a candump log records, so a
/// replay reproduces it), else as the bus says, else 0. A frame stamped
/// after the deadline (read in the wake-up's latency) is 0 old; one older
/// than [`MAX_BELIEVED_AGE_S`] is not believed (a wall-clock step).
fn frame_age_s(bus: &impl Bus, deadline_wall_ns: Option<i64>) -> f64 {
    match (deadline_wall_ns, bus.rx_stamp_ns()) {
        (Some(d), Some(stamp)) => {
            let age = (d - stamp.div_euclid(1000) * 1000) as f64 * 1e-9;
            if age > MAX_BELIEVED_AGE_S { 0.0 } else { age.max(0.0) }
        }
        _ => bus.rx_age_s().unwrap_or(0.0),
    }
}

/// The oldest a frame is believed to be, s (older: the wall clock stepped).
const MAX_BELIEVED_AGE_S: f64 = 0.5;
