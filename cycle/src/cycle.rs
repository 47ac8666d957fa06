//! The scan cycle: drain the bus into an input image, run the supervisor and
//! the controller, write one `VoltageCommand` (and the periodic status and
//! heartbeat). Pure apart from the [`Bus`] it is handed: no clock (the
//! caller passes `now_s`), no allocation, no lock, no formatting.

use crate::battery::{BatteryConfig, BatteryMonitor, BatteryStatus};
pub use crate::estimator::{RATE_WINDOW_SAMPLES, SpeedEstimator};
use crate::profiles::ProfileSet;
use crate::supervisor::{Action, Supervisor, SupervisorConfig, SupervisorInput, Transition};
use can_bus::{Bus, Received};
use can_proto::defs::{self, Node};
use can_proto::e2e::AliveCounter;
use can_proto::{
    AliveChecker, BatteryLevel, CounterCheck, DaemonStatus, DecodeError, DriveInhibit, DriveReference, DriveSupply, EmergencyStop,
    FaultCode, Frame, Heartbeat, Inclinometer, InhibitFlags, Joystick, MotorFeedback, NmtState, SupervisorState, VoltageCommand,
};
use epw_control::{
    ClfConfig, ControlInput, Controller, ControllerKind, JoystickPosition, Measurement, ReferenceShaper, ShaperLimits, WheelReference,
};
use epw_model::Params;
use serde::{Deserialize, Serialize};

/// Everything the cycle needs to know, declared once with validation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CycleConfig {
    /// Scan period, ms (0.5–10).
    pub period_ms: f64,
    /// Which control law drives the motors.
    pub controller: ControllerKind,
    /// Encoder counts per wheel revolution.
    pub counts_per_rev: u32,
    /// Bandwidth of the encoder speed estimator (a tracking loop), rad/s.
    pub speed_filter_bandwidth_rad_s: f64,
    /// How often each drive samples its encoder and sends `MotorFeedback`,
    /// ms: the speed estimator's time base (the bus contract's 1 ms).
    pub feedback_period_ms: f64,
    /// At most this many frames are drained per cycle; the rest wait.
    pub max_frames_per_cycle: u32,
    /// DaemonStatus period, ms.
    pub status_period_ms: f64,
    /// DriveReference (the wheel-speed references, telemetry) period, ms.
    pub reference_period_ms: f64,
    /// Heartbeat period, ms.
    pub heartbeat_period_ms: f64,
    /// The chair's parking brakes' closing time, ms: after a controlled
    /// stop the torque is held this long with `ReleaseBrake` off before
    /// the bridges go off.
    pub brake_engage_ms: f64,
    /// Their opening time, ms: after `ReleaseBrake` the chair is held at
    /// rest this long before it follows the joystick.
    pub brake_release_ms: f64,
    /// At rest in Ready this long, the brakes close (hill hold without the
    /// motors' torque alone), s; 0: never.
    pub park_after_s: f64,
    /// The command's slew limit from the bridges coming on until it has
    /// caught the controller's output (no voltage step on enable or
    /// reset), V/s.
    pub enable_slew_v_per_s: f64,
}

impl Default for CycleConfig {
    fn default() -> Self {
        CycleConfig {
            period_ms: 1.0,
            controller: ControllerKind::ClfObserver,
            counts_per_rev: defs::COUNTS_PER_REV,
            speed_filter_bandwidth_rad_s: epw_control::stability::DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S,
            feedback_period_ms: defs::MOTOR_FEEDBACK_R.cycle_ms as f64,
            max_frames_per_cycle: 512,
            status_period_ms: 50.0,
            reference_period_ms: 10.0,
            heartbeat_period_ms: 100.0,
            brake_engage_ms: 150.0,
            brake_release_ms: 150.0,
            park_after_s: 5.0,
            enable_slew_v_per_s: 300.0,
        }
    }
}

impl CycleConfig {
    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let p = self.period_ms;
        if !(p.is_finite() && (0.5..=10.0).contains(&p)) {
            return Err(("period_ms", format!("must be in [0.5, 10] ms (got {p})")));
        }
        if self.counts_per_rev < 16 {
            return Err(("counts_per_rev", format!("must be at least 16 (got {})", self.counts_per_rev)));
        }
        let f = self.feedback_period_ms;
        if !(f.is_finite() && (0.1..=100.0).contains(&f)) {
            return Err(("feedback_period_ms", format!("must be in [0.1, 100] ms (got {f})")));
        }
        // The tracking loop runs once per drive sample: at most half the
        // bandwidth at which its update goes unstable (docs/model.md,
        // "Discrete-time stability"; 260 rad/s at 1 ms).
        let b = self.speed_filter_bandwidth_rad_s;
        let limit = epw_control::stability::tracking_loop_limit_rad_s(f * 1e-3);
        let max = epw_control::stability::MAX_FRACTION_OF_LIMIT * limit;
        if !(b.is_finite() && b > 0.0 && b <= max) {
            return Err((
                "speed_filter_bandwidth_rad_s",
                format!(
                    "must be in (0, {max:.0}] rad/s at this feedback period: the estimator's loop is unstable from {limit:.0} rad/s (got {b})"
                ),
            ));
        }
        if !(1..=100_000).contains(&self.max_frames_per_cycle) {
            return Err(("max_frames_per_cycle", format!("must be in [1, 100000] (got {})", self.max_frames_per_cycle)));
        }
        for (k, v) in [
            ("status_period_ms", self.status_period_ms),
            ("reference_period_ms", self.reference_period_ms),
            ("heartbeat_period_ms", self.heartbeat_period_ms),
        ] {
            if !(v.is_finite() && (p..=10_000.0).contains(&v)) {
                return Err((k, format!("must be in [{p}, 10000] ms (got {v})")));
            }
        }
        for (k, v, lo, hi) in [
            ("brake_engage_ms", self.brake_engage_ms, 0.0, 2000.0),
            ("brake_release_ms", self.brake_release_ms, 0.0, 2000.0),
            ("park_after_s", self.park_after_s, 0.0, 3600.0),
            ("enable_slew_v_per_s", self.enable_slew_v_per_s, 10.0, 100_000.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err((k, format!("must be in [{lo}, {hi}] (got {v})")));
            }
        }
        Ok(())
    }

    /// The brakes' timing and the enable ramp.
    pub fn brake_timing(&self) -> crate::brake::BrakeTiming {
        crate::brake::BrakeTiming {
            engage_s: self.brake_engage_ms * 1e-3,
            release_s: self.brake_release_ms * 1e-3,
            park_after_s: self.park_after_s,
            enable_slew_v_per_s: self.enable_slew_v_per_s,
            transport_s: 2.0 * self.period_s(),
        }
    }

    /// The period, s.
    pub fn period_s(&self) -> f64 {
        self.period_ms * 1e-3
    }

    /// The drives' sampling period, s.
    pub fn feedback_period_s(&self) -> f64 {
        self.feedback_period_ms * 1e-3
    }
}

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
}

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
}

/// What the real-time loop reports into the cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TimingInput {
    /// Consecutive overruns up to now.
    pub overrun_streak: u32,
    /// Worst wake-up latency since the last status frame, µs.
    pub worst_latency_us: f64,
    /// Overruns since the last status frame.
    pub overruns_since_status: u32,
    /// A reset was requested from outside.
    pub reset_request: bool,
    /// A shutdown was requested.
    pub shutdown: bool,
    /// This cycle's deadline on the wall clock (ns since the epoch, a whole
    /// number of periods: `epw_rt::Grid`), when the loop keeps one: a
    /// frame's age is then the deadline's time less its kernel stamp in
    /// whole microseconds, as a candump log has it (so `epw replay`
    /// computes the same age from the log).
    pub deadline_wall_ns: Option<i64>,
}

/// What one cycle did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleOutput {
    /// The supervisor's action.
    pub action: Action,
    /// Its state after the step.
    pub state: SupervisorState,
    /// Its fault code.
    pub fault: FaultCode,
    /// A transition made this cycle.
    pub transition: Option<Transition>,
    /// The voltage commanded `[R, L]`, V.
    pub voltage_v: [f64; 2],
    /// Enable sent.
    pub enable: bool,
    /// ReleaseBrake sent.
    pub release_brake: bool,
    /// The reference used.
    pub reference: WheelReference,
    /// The measurement used.
    pub measurement: Measurement,
    /// Whether a DaemonStatus went out this cycle (the caller resets its
    /// since-status timing figures).
    pub status_sent: bool,
    /// What the battery monitor said.
    pub battery: BatteryStatus,
    /// What inhibited driving.
    pub inhibit: InhibitFlags,
    /// The active drive profile's position in the list.
    pub profile: usize,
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

/// The scan cycle's state.
pub struct ScanCycle {
    cfg: CycleConfig,
    params: Params,
    supervisor: Supervisor,
    shaper: ReferenceShaper,
    controller: Controller,
    estimators: [SpeedEstimator; 2],
    image: InputImage,
    checkers: [AliveChecker; 8],
    tx_counter: AliveCounter,
    status_counter: AliveCounter,
    reference_counter: AliveCounter,
    counters: Counters,
    last_voltage_v: [f64; 2],
    last_enable: bool,
    enabled_cycles: u32,
    last_current_a: [f64; 2],
    residual_v: f64,
    next_status_s: f64,
    next_reference_s: f64,
    next_heartbeat_s: f64,
    last_controller_invalid: bool,
    booted: bool,
    last_now_s: Option<f64>,
    last_action: Action,
    brake: crate::brake::BrakeSequencer,
    /// A commissioning test's motor voltages `[R, L]` (`epw commission`),
    /// applied in place of the controller's while the supervisor holds the
    /// chair Ready; `None` in service.
    test_voltage_v: Option<[f64; 2]>,
    /// The wheel speeds measured in the last cycle `[R, L]`, rad/s.
    last_omega_rad_s: [f64; 2],
    battery: BatteryMonitor,
    battery_status: BatteryStatus,
    profiles: ProfileSet,
    active_profile: usize,
    profile_request: Option<usize>,
    last_profile_button: bool,
    inhibit_flags: InhibitFlags,
}

const CHK_FB_R: usize = 0;
const CHK_FB_L: usize = 1;
const CHK_JOY: usize = 2;
const CHK_INC: usize = 3;
const CHK_ESTOP: usize = 4;
const CHK_SUP_R: usize = 5;
const CHK_SUP_L: usize = 6;
const CHK_INH: usize = 7;

impl ScanCycle {
    /// A cycle in `Init` (everything allocated here, none later).
    pub fn new(cfg: CycleConfig, params: Params, shaping: ShaperLimits, clf: ClfConfig, supervisor: SupervisorConfig) -> ScanCycle {
        ScanCycle {
            cfg,
            params,
            supervisor: Supervisor::new(supervisor),
            shaper: ReferenceShaper::new(shaping, params.wheel_radius_m, params.track_width_m),
            controller: Controller::new(cfg.controller, &params, clf),
            estimators: [SpeedEstimator::new(cfg.counts_per_rev, cfg.speed_filter_bandwidth_rad_s, cfg.feedback_period_s()); 2],
            image: InputImage::default(),
            checkers: [AliveChecker::default(); 8],
            tx_counter: AliveCounter::default(),
            status_counter: AliveCounter::default(),
            reference_counter: AliveCounter::default(),
            counters: Counters::default(),
            last_voltage_v: [0.0; 2],
            last_enable: false,
            enabled_cycles: 0,
            last_current_a: [0.0; 2],
            residual_v: 0.0,
            next_status_s: 0.0,
            next_reference_s: 0.0,
            next_heartbeat_s: 0.0,
            last_controller_invalid: false,
            booted: false,
            last_now_s: None,
            last_action: Action::Disable,
            brake: crate::brake::BrakeSequencer::new(cfg.brake_timing()),
            test_voltage_v: None,
            last_omega_rad_s: [0.0; 2],
            battery: BatteryMonitor::new(BatteryConfig::default(), params.battery_v),
            battery_status: BatteryStatus {
                limit_v: [params.battery_v; 2],
                level: BatteryLevel::Unknown,
                filtered_v: f64::NAN,
                measured_v: f64::NAN,
                speed_fraction: 1.0,
            },
            profiles: ProfileSet::single(shaping),
            active_profile: 0,
            profile_request: None,
            last_profile_button: false,
            inhibit_flags: InhibitFlags::default(),
        }
    }

    /// The battery's thresholds (at start-up; later through
    /// [`ScanCycle::apply_at_standstill`]).
    pub fn set_battery(&mut self, cfg: BatteryConfig) {
        self.battery.set_config(cfg, self.params.battery_v);
    }

    /// The drive profiles (at start-up; later through
    /// [`ScanCycle::apply_at_standstill`]): the first is made active.
    pub fn set_profiles(&mut self, profiles: ProfileSet) {
        self.profiles = profiles;
        self.active_profile = 0;
        if let Some(l) = profiles.get(0) {
            self.use_shaping(*l);
        }
    }

    /// A fresh shaper (at rest) with these limits for the chair's geometry,
    /// keeping the battery's speed scale.
    fn use_shaping(&mut self, limits: ShaperLimits) {
        let scale = self.shaper.speed_scale();
        self.shaper = ReferenceShaper::new(limits, self.params.wheel_radius_m, self.params.track_width_m);
        self.shaper.set_speed_scale(scale);
    }

    /// Asks for profile `index` (from the status socket): applied in the
    /// next cycle if the chair is at standstill, else refused (counted in
    /// `profile_refused`). An index beyond the list is refused too.
    pub fn request_profile(&mut self, index: usize) {
        self.profile_request = Some(index);
    }

    /// The active profile's position in the list.
    pub fn active_profile(&self) -> usize {
        self.active_profile
    }

    /// What the battery monitor said in the last cycle.
    pub fn battery_status(&self) -> &BatteryStatus {
        &self.battery_status
    }

    /// What inhibited driving in the last cycle.
    pub fn inhibit_flags(&self) -> InhibitFlags {
        self.inhibit_flags
    }

    /// Drives the motors with these voltages `[R, L]` from the next cycle
    /// on (a commissioning test, `epw commission`), or ends the test
    /// (`None`). The voltages apply only while the supervisor holds the
    /// chair `Ready` (stick centred, no fault) with the brakes open; any
    /// fault, stop or deflection takes over as in service. While a test
    /// runs, the checks that compare the chair with the configured model
    /// are suspended (tracking, the armature residual, motion while
    /// holding: the test moves the wheels on purpose, and its parameters
    /// are what it is there to find); every other check stands. When it
    /// ends, the reference starts from the measured speed, so the chair is
    /// brought to rest within the shaper's limits.
    pub fn set_test_voltage(&mut self, voltage_v: Option<[f64; 2]>) {
        let voltage_v =
            voltage_v.map(|v| v.map(|x| if x.is_finite() { x.clamp(-self.params.battery_v, self.params.battery_v) } else { 0.0 }));
        if self.test_voltage_v.is_some() && voltage_v.is_none() {
            let m = self.last_omega_rad_s;
            let r = self.params.wheel_radius_m;
            self.shaper.restart_from_measured(0.5 * r * (m[0] + m[1]), r / self.params.track_width_m * (m[0] - m[1]));
            self.controller.reset();
        }
        self.test_voltage_v = voltage_v;
    }

    /// A commissioning test is running ([`ScanCycle::set_test_voltage`]).
    pub fn testing(&self) -> bool {
        self.test_voltage_v.is_some()
    }

    /// The counters so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// The input image.
    pub fn image(&self) -> &InputImage {
        &self.image
    }

    /// The configuration.
    pub fn config(&self) -> &CycleConfig {
        &self.cfg
    }

    /// Replaces the parameters that are safe to change at standstill
    /// (controller, shaping, supervisor limits). Returns false, changing
    /// nothing, when the chair is not at standstill.
    /// The active profile stays if the new list still has it by number.
    pub fn apply_at_standstill(
        &mut self,
        params: Params,
        profiles: &ProfileSet,
        clf: ClfConfig,
        supervisor: SupervisorConfig,
        controller: ControllerKind,
        battery: BatteryConfig,
    ) -> bool {
        if !self.supervisor.at_standstill() || !self.shaper.at_rest() {
            return false;
        }
        self.params = params;
        self.cfg.controller = controller;
        self.profiles = *profiles;
        if self.profiles.get(self.active_profile).is_none() {
            self.active_profile = 0;
        }
        self.use_shaping(self.profiles.get(self.active_profile).copied().unwrap_or_default());
        self.controller = Controller::new(controller, &params, clf);
        self.supervisor.set_config(supervisor);
        self.battery.set_config(battery, params.battery_v);
        true
    }

    /// A profile asked for by the button (the next) or the socket, applied
    /// only at standstill with the references at rest.
    fn switch_profile(&mut self, button: bool) {
        let edge = button && !self.last_profile_button;
        self.last_profile_button = button;
        let want = self.profile_request.take().or(edge.then(|| (self.active_profile + 1) % self.profiles.len().max(1)));
        let Some(i) = want else { return };
        let standstill = self.supervisor.at_standstill() && self.shaper.at_rest();
        match self.profiles.get(i) {
            Some(l) if standstill => {
                if i != self.active_profile {
                    self.use_shaping(*l);
                    self.active_profile = i;
                    self.counters.profile_changes += 1;
                }
            }
            _ => self.counters.profile_refused += 1,
        }
    }

    fn send(&mut self, bus: &mut impl Bus, frame: &Frame) {
        match bus.try_send(frame) {
            Ok(()) => self.counters.tx_frames += 1,
            Err(can_bus::SendError::QueueFull) => self.counters.tx_queue_full += 1,
            Err(_) => self.counters.tx_errors += 1,
        }
    }

    /// Classifies a counter; returns whether the frame may be used.
    fn counter_ok(&mut self, checker: usize, counter: u8, rejected: &mut u32) -> bool {
        match self.checkers[checker].check(counter) {
            CounterCheck::First | CounterCheck::Ok => true,
            CounterCheck::Lost { missing } => {
                self.counters.counter_lost += missing as u64;
                *rejected += missing as u32;
                true
            }
            CounterCheck::Repeated => {
                self.counters.counter_repeated += 1;
                *rejected += 1;
                false
            }
            CounterCheck::Jump { .. } | CounterCheck::Invalid => {
                self.counters.counter_jumps += 1;
                *rejected += 1;
                false
            }
        }
    }

    fn count_decode_error(&mut self, e: DecodeError, rejected: &mut u32) {
        match e {
            DecodeError::WrongLength { .. } => self.counters.wrong_length += 1,
            DecodeError::CrcMismatch { .. } => self.counters.crc_errors += 1,
            DecodeError::OutOfRange { .. } => self.counters.out_of_range += 1,
            DecodeError::UnknownId(_) => {
                self.counters.ignored += 1;
                return;
            }
        }
        *rejected += 1;
    }

    /// Drains the bus into the input image and every accepted encoder
    /// sample into its speed estimator. Returns the rejected count.
    fn drain(&mut self, bus: &mut impl Bus, now_s: f64, timing_deadline_wall_ns: Option<i64>) -> u32 {
        let mut rejected = 0u32;
        for n in 0..=self.cfg.max_frames_per_cycle {
            if n == self.cfg.max_frames_per_cycle {
                self.counters.drain_limit_hits += 1;
                break;
            }
            let item = match bus.try_recv() {
                Ok(Some(item)) => item,
                Ok(None) => break,
                Err(_) => {
                    self.counters.rx_errors += 1;
                    break;
                }
            };
            self.counters.frames_rx += 1;
            let frame = match item {
                Received::Frame(f) => f,
                Received::Foreign => {
                    self.counters.foreign += 1;
                    continue;
                }
                Received::Error(st) => {
                    self.counters.error_frames += 1;
                    if st.restarted {
                        self.image.bus_off = false;
                        self.image.error_passive = false;
                    }
                    if st.leaves_error_passive() {
                        // Back below error-passive without a bus-off (a
                        // loose connector that recovered): the cause is gone,
                        // so the latched fault can be reset. It used to clear
                        // only on a restart after bus-off.
                        self.image.error_passive = false;
                    }
                    self.image.bus_off |= st.bus_off;
                    self.image.error_passive |= st.error_passive;
                    continue;
                }
            };
            match frame.id {
                id if id == defs::MOTOR_FEEDBACK_R.id || id == defs::MOTOR_FEEDBACK_L.id => match MotorFeedback::decode(&frame) {
                    Ok(fb) => {
                        let w = fb.side.index();
                        if self.counter_ok(if w == 0 { CHK_FB_R } else { CHK_FB_L }, fb.counter, &mut rejected) {
                            let age = frame_age_s(bus, timing_deadline_wall_ns);
                            self.image.feedback[w] = Some((fb, now_s - age.clamp(0.0, 0.05)));
                            self.estimators[w].sample(fb.position_counts, fb.counter, now_s - age.clamp(0.0, 1.0));
                            if w == 0 {
                                self.counters.valid_feedback_r += 1;
                            } else {
                                self.counters.valid_feedback_l += 1;
                            }
                        }
                    }
                    Err(e) => self.count_decode_error(e, &mut rejected),
                },
                id if id == defs::JOYSTICK.id => match Joystick::decode(&frame) {
                    Ok(j) => {
                        if self.counter_ok(CHK_JOY, j.counter, &mut rejected) {
                            self.image.joystick = Some((j, now_s));
                            self.counters.valid_joystick += 1;
                        }
                    }
                    Err(e) => self.count_decode_error(e, &mut rejected),
                },
                id if id == defs::DRIVE_SUPPLY_R.id || id == defs::DRIVE_SUPPLY_L.id => match DriveSupply::decode(&frame) {
                    Ok(m) => {
                        let w = m.side.index();
                        if self.counter_ok(if w == 0 { CHK_SUP_R } else { CHK_SUP_L }, m.counter, &mut rejected) {
                            self.image.supply[w] = Some((m, now_s));
                            self.counters.valid_supply += 1;
                        }
                    }
                    Err(e) => self.count_decode_error(e, &mut rejected),
                },
                id if id == defs::DRIVE_INHIBIT.id => match DriveInhibit::decode(&frame) {
                    Ok(m) => {
                        if self.counter_ok(CHK_INH, m.counter, &mut rejected) {
                            self.image.inhibit = Some((m, now_s));
                            self.counters.valid_inhibit += 1;
                        }
                    }
                    Err(e) => self.count_decode_error(e, &mut rejected),
                },
                id if id == defs::INCLINOMETER.id => match Inclinometer::decode(&frame) {
                    Ok(m) => {
                        if self.counter_ok(CHK_INC, m.counter, &mut rejected) {
                            self.image.inclinometer = Some((m, now_s));
                            self.counters.valid_inclinometer += 1;
                        }
                    }
                    Err(e) => self.count_decode_error(e, &mut rejected),
                },
                id if id == defs::EMERGENCY_STOP.id => match EmergencyStop::decode(&frame) {
                    Ok(m) => {
                        // A stop request is honoured even out of sequence.
                        let _ = self.counter_ok(CHK_ESTOP, m.counter, &mut rejected);
                        self.image.emergency_stop_s = Some(now_s);
                        self.counters.valid_emergency_stop += 1;
                    }
                    Err(e) => {
                        // Its CRC passed (the codec checks length and CRC
                        // first), only a field is out of range: still a stop.
                        if matches!(e, DecodeError::OutOfRange { .. }) {
                            self.image.emergency_stop_s = Some(now_s);
                        }
                        self.count_decode_error(e, &mut rejected)
                    }
                },
                // The daemon's own message from another sender (its own
                // frames never come back to its socket): a second
                // controller on the bus.
                id if id == defs::VOLTAGE_COMMAND.id => match VoltageCommand::decode(&frame) {
                    // One that passes its CRC (whatever its fields) is a
                    // second controller's; a corrupt one is counted as such.
                    Ok(_) | Err(DecodeError::OutOfRange { .. }) => {
                        self.counters.foreign_commands += 1;
                        self.image.foreign_command = true;
                    }
                    Err(e) => self.count_decode_error(e, &mut rejected),
                },
                _ => self.counters.ignored += 1,
            }
        }
        rejected
    }

    /// After the loop has ended: the zero command with Enable off, retried
    /// while the transmit queue is full (up to `tries` times, `wait` between),
    /// so the drive boards hear it even from a congested bus. Returns whether
    /// it went out. Not for the real-time loop (it may sleep).
    pub fn send_final_zero(&mut self, bus: &mut impl Bus, tries: u32, wait: std::time::Duration) -> bool {
        for _ in 0..tries {
            let cmd = VoltageCommand { counter: self.tx_counter.next_value(), enable: false, release_brake: false, voltage_v: [0.0; 2] };
            match bus.try_send(&cmd.encode()) {
                Ok(()) => {
                    self.counters.tx_frames += 1;
                    return true;
                }
                Err(_) => {
                    self.counters.tx_queue_full += 1;
                    std::thread::sleep(wait);
                }
            }
        }
        false
    }

    /// One scan cycle at time `now_s` (monotonic, s), stage by stage: drain
    /// the bus into the input image, measure, supervise, control, send the
    /// command, send what is due. Each stage is one function below.
    pub fn step(&mut self, bus: &mut impl Bus, now_s: f64, timing: TimingInput) -> CycleOutput {
        let dt = self.elapsed(now_s);
        self.counters.cycles += 1;
        let rejected = self.drain(bus, now_s, timing.deadline_wall_ns);
        let hold_s = self.supervisor.config().emergency_stop_hold_ms * 1e-3;
        self.image.emergency_stop = self.image.emergency_stop_s.is_some_and(|t| now_s - t <= hold_s);
        let measured = self.measure(now_s);
        self.last_omega_rad_s = measured.m.omega_rad_s;
        self.update_residual(&measured.m, dt);
        self.update_standstill_travel(&measured.m, dt);
        self.update_battery_and_inhibit(now_s, dt);
        let input = self.supervisor_input(&measured, rejected, timing, now_s);
        let (action, transition) = self.supervisor.step(&input, dt);
        self.image.foreign_command = false;
        self.switch_profile(self.image.joystick.is_some_and(|(j, _)| j.profile_button));
        let (jx, jy) = input.joystick_xy;
        let stick = JoystickPosition { x: jx, y: jy };
        // The brakes: a controlled stop's end waits (as Hold) until they
        // have closed; the shaper waits until they have opened.
        let rest = self.supervisor.config().rest_speed_rad_s;
        let at_rest = self.shaper.at_rest() && measured.m.omega_rad_s.iter().all(|w| w.abs() < rest) && self.test_voltage_v.is_none();
        let wants_to_move = self.shaper.demand(stick) != (0.0, 0.0) || self.test_voltage_v.is_some();
        // Creeping while the motors alone hold it (a heavier user than
        // configured on a ramp): park on the brakes at half the travel the
        // supervisor allows, before it has to fault.
        let travel_m = input.standstill_travel_m;
        if action == Action::Hold && travel_m > 0.5 * self.supervisor.config().standstill_motion_m {
            self.brake.park_now(now_s);
        }
        // A commissioning test moves the wheels from Ready: to the brakes it is a drive.
        let brake_action = if self.test_voltage_v.is_some() && action == Action::Hold { Action::Drive } else { action };
        let mut b = self.brake.step(now_s, brake_action, transition, self.last_enable, at_rest, wants_to_move);
        if brake_action != action && b.action == brake_action {
            b.action = action;
        }
        let action = b.action;
        let (reference, voltage_v, enable) = match self.test_voltage_v {
            Some(v)
                if matches!(action, Action::Hold | Action::Drive) && self.supervisor.state() == SupervisorState::Ready && b.may_move =>
            {
                self.last_action = action;
                self.last_controller_invalid = false;
                let lim = self.battery_status.limit_v;
                (WheelReference::default(), [v[0].clamp(-lim[0], lim[0]), v[1].clamp(-lim[1], lim[1])], true)
            }
            _ => self.control(action, &measured.m, stick, b.may_move, dt),
        };
        // No voltage step when the bridges come on: the ramp.
        let voltage_v = self.brake.slew(enable, self.last_enable, voltage_v, dt);
        let release_brake = enable && b.release_brake;
        self.send_command(bus, voltage_v, enable, release_brake);
        let (state, fault) = (self.supervisor.state(), self.supervisor.fault());
        let status_sent = self.send_periodic(bus, now_s, timing, &reference, state, fault);
        CycleOutput {
            action,
            state,
            fault,
            transition,
            voltage_v,
            enable,
            release_brake,
            reference,
            measurement: measured.m,
            status_sent,
            battery: self.battery_status,
            inhibit: self.inhibit_flags,
            profile: self.active_profile,
        }
    }

    /// The time since the last cycle, s. After an overrun (skipped
    /// deadlines) the estimator, the shaper and the observer must integrate
    /// the time that really passed, or a 5 ms stall reads as a fivefold
    /// speed jump. Bounded to [0.2, 20] periods; one period at the first.
    fn elapsed(&mut self, now_s: f64) -> f64 {
        let period = self.cfg.period_s();
        let dt = match self.last_now_s {
            Some(prev) => (now_s - prev).clamp(0.2 * period, 20.0 * period),
            None => period,
        };
        self.last_now_s = Some(now_s);
        dt
    }

    /// The measurement from the input image: each drive's estimated speed
    /// (reset when its feedback is stale), current and flags, the tilt.
    fn measure(&mut self, now_s: f64) -> Measured {
        let age = |t: Option<f64>| t.map(|t| (now_s - t).max(0.0));
        let mut x = Measured::default();
        let mut resyncs = 0;
        for w in 0..2 {
            x.feedback_age_s[w] = age(self.image.feedback[w].map(|(_, t)| t));
            let fresh = x.feedback_age_s[w].is_some_and(|a| a * 1e3 <= self.supervisor.config().feedback_timeout_ms);
            if !fresh {
                self.estimators[w].reset();
            }
            x.m.omega_rad_s[w] = self.estimators[w].speed_at(now_s);
            resyncs += self.estimators[w].resyncs();
            x.rate_error = self.estimators[w].rate_ratio().map_or(x.rate_error, |r| x.rate_error.max((r - 1.0).abs()));
            if let Some((fb, _)) = self.image.feedback[w] {
                x.m.current_a[w] = fb.current_a;
                x.drive_fault = self.drive_fault(fb.flags).or(x.drive_fault);
            }
        }
        self.counters.feedback_resyncs = resyncs;
        if let Some((inc, _)) = self.image.inclinometer {
            x.m.pitch_rad = inc.pitch_rad;
            x.m.roll_rad = inc.roll_rad;
        }
        x
    }

    /// What a drive's flags say, the most specific first. A tripped
    /// watchdog counts only once Enable has been on for five cycles (it is
    /// set from before the first command).
    fn drive_fault(&self, f: can_proto::DriveFlags) -> Option<FaultCode> {
        if f.over_current {
            Some(FaultCode::OverCurrent)
        } else if f.under_voltage {
            Some(FaultCode::UnderVoltage)
        } else if f.over_temperature || (f.watchdog_tripped && self.enabled_cycles > 5) {
            Some(FaultCode::DriveFault)
        } else {
            None
        }
    }

    /// The armature-equation residual at low frequency, only while the
    /// bridges were on: u − Ra i − k ω, low-pass filtered. (La di/dt is left
    /// out: it averages to nothing over the filter, and the transport delay
    /// between command and feedback makes it noise cycle by cycle.)
    fn update_residual(&mut self, m: &Measurement, dt: f64) {
        let p = &self.params;
        if self.last_enable && self.test_voltage_v.is_none() {
            let alpha = (dt / (self.supervisor.config().implausible_filter_ms * 1e-3)).min(1.0);
            let mut worst = 0.0f64;
            for w in 0..2 {
                let r = self.last_voltage_v[w] - p.ra_ohm * m.current_a[w] - p.k_nm_per_a * m.omega_rad_s[w];
                // A NaN residual is the worst, not ignored.
                worst = if r.is_nan() || r.abs() > worst.abs() { r } else { worst };
            }
            self.residual_v += alpha * (worst - self.residual_v);
        } else {
            self.residual_v = 0.0;
        }
        self.last_current_a = m.current_a;
    }

    /// How far each wheel has turned since the chair was last asked to
    /// hold still on the motors' torque alone (Ready, the references at
    /// rest, the bridges on and the brakes open). Parked or with the
    /// bridges off the brakes hold it: what they let through is theirs.
    fn update_standstill_travel(&mut self, m: &Measurement, dt: f64) {
        let holding = self.supervisor.state() == SupervisorState::Ready
            && self.shaper.at_rest()
            && self.last_enable
            && self.brake.state() == crate::brake::BrakeState::Released
            && self.test_voltage_v.is_none();
        for w in 0..2 {
            self.image.standstill_travel_rad[w] = if holding { self.image.standstill_travel_rad[w] + m.omega_rad_s[w] * dt } else { 0.0 };
        }
    }

    /// The battery monitor's step and the inhibit inputs' state, from the
    /// input image: a DriveInhibit older than `inhibit_timeout_ms` (once one
    /// was heard, or from the start where required) is `silent`.
    fn update_battery_and_inhibit(&mut self, now_s: f64, dt: f64) {
        let age = |t: f64| (now_s - t).max(0.0);
        let supply = self.image.supply.map(|s| s.map(|(m, t)| (m.battery_v, age(t))));
        let at_rest = self.supervisor.at_standstill() && self.shaper.at_rest();
        self.battery_status = self.battery.step(supply, at_rest, dt);
        self.shaper.set_speed_scale(self.battery_status.speed_fraction);
        let c = self.supervisor.config();
        self.inhibit_flags = match self.image.inhibit {
            Some((m, t)) if age(t) * 1e3 <= c.inhibit_timeout_ms => {
                InhibitFlags { charger: m.charger, seat_raised: m.seat_raised, external: m.external, silent: false }
            }
            Some(_) => InhibitFlags { silent: true, ..InhibitFlags::default() },
            None => InhibitFlags { silent: c.inhibit_required, ..InhibitFlags::default() },
        };
    }

    /// Everything the supervisor decides on, this cycle.
    fn supervisor_input(&self, x: &Measured, rejected: u32, timing: TimingInput, now_s: f64) -> SupervisorInput {
        let age = |t: Option<f64>| t.map(|t| (now_s - t).max(0.0));
        let (jx, jy, reset_button) = self.image.joystick.map(|(j, _)| (j.x, j.y, j.reset_button)).unwrap_or((0.0, 0.0, false));
        let m = &x.m;
        SupervisorInput {
            feedback_age_s: x.feedback_age_s,
            joystick_age_s: age(self.image.joystick.map(|(_, t)| t)),
            joystick_xy: (jx, jy),
            reset_button,
            inclinometer_age_s: age(self.image.inclinometer.map(|(_, t)| t)),
            drive_fault: x.drive_fault,
            max_abs_current_a: m.current_a[0].abs().max(m.current_a[1].abs()),
            max_abs_speed_rad_s: m.omega_rad_s[0].abs().max(m.omega_rad_s[1].abs()),
            rejected_frames: rejected,
            emergency_stop: self.image.emergency_stop,
            bus_off: self.image.bus_off,
            error_passive: self.image.error_passive,
            overrun_streak: timing.overrun_streak,
            residual_v: self.residual_v,
            feedback_rate_error: x.rate_error,
            reset_request: timing.reset_request,
            shutdown: timing.shutdown,
            references_at_rest: self.shaper.at_rest(),
            controller_invalid: self.last_controller_invalid,
            standstill_travel_m: self.params.wheel_radius_m
                * self.image.standstill_travel_rad[0].abs().max(self.image.standstill_travel_rad[1].abs()),
            max_abs_error_rad_s: {
                let r = self.shaper.reference().omega_rad_s;
                (r[0] - m.omega_rad_s[0]).abs().max((r[1] - m.omega_rad_s[1]).abs())
            },
            saturated: self.last_voltage_v.iter().zip(self.battery_status.limit_v).any(|(v, lim)| v.abs() >= lim - 0.5),
            foreign_command: self.image.foreign_command,
            tracking_judged: self.cfg.controller != ControllerKind::OpenLoop && self.test_voltage_v.is_none(),
            inhibit: self.inhibit_flags.any(),
            battery_critical: self.battery_status.level == BatteryLevel::Critical,
        }
    }

    /// The supervisor's action made into a reference and a command: the
    /// shaper, the controller, and the last guard before the bridges.
    fn control(
        &mut self,
        action: Action,
        m: &Measurement,
        stick: JoystickPosition,
        may_move: bool,
        dt: f64,
    ) -> (WheelReference, [f64; 2], bool) {
        // A stop begins from the speed the chair has, not from a reference
        // that saturation left ahead of it (found by the fault sweep: the
        // chair accelerated for 0.6 s after an EmergencyStop uphill).
        if matches!(action, Action::Hold | Action::Stop) && self.last_action == Action::Drive {
            let r = self.params.wheel_radius_m;
            let v = 0.5 * r * (m.omega_rad_s[0] + m.omega_rad_s[1]);
            let w = r / self.params.track_width_m * (m.omega_rad_s[0] - m.omega_rad_s[1]);
            self.shaper.restart_from_measured(v, w);
        }
        self.last_action = action;
        let reference = match action {
            Action::Drive if may_move => self.shaper.step(stick, dt),
            // The brakes are not open yet: hold at rest.
            Action::Drive => self.shaper.step_toward(0.0, 0.0, dt),
            Action::Hold | Action::Stop => self.shaper.step_toward(0.0, 0.0, dt),
            Action::Disable | Action::Exit => {
                self.shaper.halt();
                self.controller.reset();
                WheelReference::default()
            }
        };
        let (voltage_v, enable) = match action {
            Action::Drive | Action::Hold | Action::Stop => {
                let limit_v = self.battery_status.limit_v;
                let out = self.controller.step(&ControlInput { reference, measurement: *m, supply_v: Some(limit_v) }, dt);
                // The last guard before the bridges: only a finite command
                // within each bridge's measured supply goes out with Enable.
                let sendable = out.valid && out.voltage_v.iter().zip(limit_v).all(|(v, lim)| v.is_finite() && v.abs() <= lim);
                self.last_controller_invalid = !sendable;
                if sendable {
                    (out.voltage_v, true)
                } else {
                    self.counters.controller_invalid += 1;
                    ([0.0; 2], false)
                }
            }
            Action::Disable | Action::Exit => {
                self.last_controller_invalid = false;
                ([0.0; 2], false)
            }
        };
        (reference, voltage_v, enable)
    }

    /// The VoltageCommand of this cycle.
    fn send_command(&mut self, bus: &mut impl Bus, voltage_v: [f64; 2], enable: bool, release_brake: bool) {
        let cmd = VoltageCommand { counter: self.tx_counter.next_value(), enable, release_brake, voltage_v };
        self.send(bus, &cmd.encode());
        self.last_voltage_v = voltage_v;
        self.last_enable = enable;
        self.enabled_cycles = if enable { self.enabled_cycles.saturating_add(1) } else { 0 };
    }

    /// DaemonStatus, DriveReference and Heartbeat when each is due; whether
    /// a DaemonStatus went out.
    fn send_periodic(
        &mut self,
        bus: &mut impl Bus,
        now_s: f64,
        timing: TimingInput,
        reference: &WheelReference,
        state: SupervisorState,
        fault: FaultCode,
    ) -> bool {
        let mut status_sent = false;
        if due(&mut self.next_status_s, now_s, self.cfg.status_period_ms * 1e-3, self.cfg.period_s()) {
            let st = DaemonStatus {
                counter: self.status_counter.next_value(),
                state,
                fault,
                worst_latency_us: timing.worst_latency_us.clamp(0.0, 65535.0) as u16,
                overruns: timing.overruns_since_status.min(255) as u8,
                profile: self.active_profile.min(15) as u8,
                battery: self.battery_status.level,
                inhibit: self.inhibit_flags,
            };
            self.send(bus, &st.encode());
            status_sent = true;
        }
        if due(&mut self.next_reference_s, now_s, self.cfg.reference_period_ms * 1e-3, self.cfg.period_s()) {
            let r = DriveReference { counter: self.reference_counter.next_value(), omega_rad_s: reference.omega_rad_s };
            self.send(bus, &r.encode());
        }
        if due(&mut self.next_heartbeat_s, now_s, self.cfg.heartbeat_period_ms * 1e-3, self.cfg.period_s()) {
            let nmt = if !self.booted {
                self.booted = true;
                NmtState::BootUp
            } else {
                match state {
                    SupervisorState::Fault => NmtState::Stopped,
                    // Inhibited: up, but not driving (as while waiting for neutral).
                    SupervisorState::Init | SupervisorState::WaitNeutral | SupervisorState::Inhibited => NmtState::PreOperational,
                    _ => NmtState::Operational,
                }
            };
            self.send(bus, &Heartbeat { node: Node::Epwd, state: nmt }.encode());
        }
        status_sent
    }
}

/// One cycle's measurement and what came with it.
#[derive(Debug, Clone, Copy, Default)]
struct Measured {
    m: Measurement,
    feedback_age_s: [Option<f64>; 2],
    drive_fault: Option<FaultCode>,
    rate_error: f64,
}

/// Whether a periodic frame is due in the cycle at `now_s`, and if so moves
/// `next_s` on. The frame keeps its own grid: the next time is the last due
/// time plus the period, not now plus the period (which slipped a whole
/// cycle whenever a wake-up came a little earlier than the one before:
/// DaemonStatus went out at 19.8 Hz instead of 20 over vcan). A cycle is due
/// when the grid time falls within half a control period of it; after a gap
/// longer than the period (a stall, or the first cycle) the grid restarts
/// from now.
fn due(next_s: &mut f64, now_s: f64, period_s: f64, cycle_period_s: f64) -> bool {
    if now_s + 0.5 * cycle_period_s < *next_s {
        return false;
    }
    *next_s += period_s;
    if *next_s <= now_s + 0.5 * cycle_period_s {
        *next_s = now_s + period_s;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_frames_keep_their_rate_under_wake_up_jitter() {
        // Wake-ups 0-20 µs late, in a pattern where a wake-up is often a
        // little earlier than the one before (what slipped a cycle when the
        // next time was now plus the period).
        let mut next = 0.0;
        let mut sent = 0;
        for k in 1..=10_000u32 {
            let late_s = f64::from((k * 7919) % 21) * 1e-6;
            if due(&mut next, f64::from(k) * 1e-3 + late_s, 0.050, 1e-3) {
                sent += 1;
            }
        }
        // The first cycle, then every 50 ms from 50 ms to 10 s: none slipped.
        assert_eq!(sent, 201, "10 s at 50 ms");
        // After a stall the grid restarts from the cycle that resumes.
        let mut next = 0.0;
        assert!(due(&mut next, 1.0, 0.050, 1e-3));
        assert!(!due(&mut next, 1.049, 0.050, 1e-3));
        assert!(due(&mut next, 1.050, 0.050, 1e-3));
        assert!(due(&mut next, 5.0, 0.050, 1e-3));
        assert!((next - 5.05).abs() < 1e-12, "{next}");
    }

    /// A wheel at `w_rad_s` sampled by a drive every millisecond, counts
    /// from near the 32-bit wrap: (counts, counter) of sample `k`.
    fn drive_sample(k: u64, w_rad_s: f64) -> (u32, u8) {
        let cpr = defs::COUNTS_PER_REV as f64;
        let theta0 = 4_294_000_000.0f64;
        let counts = theta0 + w_rad_s * k as f64 * 1e-3 / core::f64::consts::TAU * cpr;
        ((counts as u64 % (1u64 << 32)) as u32, (k % 15) as u8)
    }

    fn estimator() -> SpeedEstimator {
        SpeedEstimator::new(defs::COUNTS_PER_REV, 150.0, 1e-3)
    }

    #[test]
    fn speed_estimator_tracks_through_the_wrap_whatever_the_arrival_jitter() {
        // Arrivals up to 0.6 ms late (a fixed pseudo-random pattern): the
        // estimate is the same as with punctual arrivals, as the loop runs
        // on the drive's clock.
        let (mut punctual, mut late) = (estimator(), estimator());
        let mut worst = 0.0f64;
        for k in 0..3000u64 {
            let (c, n) = drive_sample(k, 3.0);
            let t = k as f64 * 1e-3;
            punctual.sample(c, n, t);
            late.sample(c, n, t + ((k * 7919) % 600) as f64 * 1e-6);
            if k > 200 {
                worst = worst.max((late.speed_at(t + 1e-3) - 3.0).abs());
                assert!((punctual.speed_at(t) - 3.0).abs() < 0.02, "sample {k}: {}", punctual.speed_at(t));
            }
        }
        assert!(worst < 0.02, "late arrivals moved the estimate by {worst} rad/s");
        assert_eq!((punctual.resyncs(), late.resyncs()), (0, 0));
        // The rate check sees the configured period.
        let r = late.rate_ratio().unwrap();
        assert!((r - 1.0).abs() < 0.01, "{r}");
    }

    #[test]
    fn lost_frames_bunched_frames_and_a_silent_sender_read_as_no_speed_change() {
        let mut e = estimator();
        let mut k = 0u64;
        let feed = |e: &mut SpeedEstimator, k: u64, arrival_s: f64| {
            let (c, n) = drive_sample(k, 2.0);
            e.sample(c, n, arrival_s);
        };
        while k < 500 {
            feed(&mut e, k, k as f64 * 1e-3);
            k += 1;
        }
        let steady = e.speed_at(k as f64 * 1e-3);
        assert!((steady - 2.0).abs() < 0.01, "{steady}");
        // Two frames lost on the bus: the counter steps by 3.
        k += 2;
        feed(&mut e, k, k as f64 * 1e-3);
        assert!((e.speed_at(k as f64 * 1e-3) - 2.0).abs() < 0.01, "after lost frames: {}", e.speed_at(k as f64 * 1e-3));
        // A sender 5 periods late, then 5 frames back to back.
        let t_late = (k + 6) as f64 * 1e-3;
        for _ in 0..5 {
            k += 1;
            feed(&mut e, k, t_late);
            assert!((e.speed_at(t_late) - 2.0).abs() < 0.01, "bunched frame {k}: {}", e.speed_at(t_late));
        }
        assert_eq!(e.resyncs(), 1, "only the late first frame of the bunch has no timing");
        k += 1;
        feed(&mut e, k, t_late + 1e-3);
        // A sender that stopped for 8 periods without stepping its counter:
        // the arrival gap says so, the position re-anchors, the speed holds.
        // (Timed by the counter alone, it would read 9 × 2 rad/s.)
        let before = e.resyncs();
        let mut silent = e;
        let (c, _) = drive_sample(k + 9, 2.0);
        let (_, n) = drive_sample(k + 1, 2.0);
        silent.sample(c, n, t_late + 10e-3);
        assert_eq!(silent.resyncs(), before + 1);
        assert!((silent.speed_at(t_late + 10e-3) - 2.0).abs() < 0.01, "{}", silent.speed_at(t_late + 10e-3));
        for j in 1..100u64 {
            let (c, _) = drive_sample(k + 9 + j, 2.0);
            let (_, n) = drive_sample(k + 1 + j, 2.0);
            silent.sample(c, n, t_late + (10 + j) as f64 * 1e-3);
            assert!((silent.speed_at(t_late + (10 + j) as f64 * 1e-3) - 2.0).abs() < 0.01, "after the silence, sample {j}");
        }
    }

    #[test]
    fn a_drive_at_another_rate_shows_in_the_rate_ratio_and_a_reset_forgets() {
        // The drive samples every 2 ms; epwd is configured for 1 ms.
        let mut e = estimator();
        assert_eq!(e.rate_ratio(), None);
        for k in 0..1001u64 {
            let (c, _) = drive_sample(2 * k, 1.0);
            e.sample(c, (k % 15) as u8, k as f64 * 2e-3);
        }
        let r = e.rate_ratio().unwrap();
        assert!((r - 2.0).abs() < 0.01, "{r}");
        e.reset();
        assert_eq!((e.rate_ratio(), e.speed_at(10.0)), (None, 0.0));
    }
}
