//! The scan cycle: drain the bus into an input image, run the supervisor and
//! the controller, write one `VoltageCommand` (and the periodic status and
//! heartbeat). Pure apart from the [`Bus`] it is handed: no clock (the
//! caller passes `now_s`), no allocation, no lock, no formatting.

use crate::control::{
    ClfConfig, ControlInput, Controller, ControllerKind, JoystickPosition, Measurement, ReferenceShaper, ShaperLimits, WheelReference,
};
use crate::supervisor::{Action, Supervisor, SupervisorConfig, SupervisorInput, Transition};
use can_bus::{Bus, Received};
use can_proto::defs::{self, Node};
use can_proto::e2e::AliveCounter;
use can_proto::{
    AliveChecker, CounterCheck, DaemonStatus, DecodeError, DriveReference, EmergencyStop, FaultCode, Frame, Heartbeat, Inclinometer,
    Joystick, MotorFeedback, NmtState, SupervisorState, VoltageCommand,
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
    /// At most this many frames are drained per cycle; the rest wait.
    pub max_frames_per_cycle: u32,
    /// DaemonStatus period, ms.
    pub status_period_ms: f64,
    /// DriveReference (the wheel-speed references, telemetry) period, ms.
    pub reference_period_ms: f64,
    /// Heartbeat period, ms.
    pub heartbeat_period_ms: f64,
}

impl Default for CycleConfig {
    fn default() -> Self {
        CycleConfig {
            period_ms: 1.0,
            controller: ControllerKind::ClfObserver,
            counts_per_rev: defs::COUNTS_PER_REV,
            speed_filter_bandwidth_rad_s: 150.0,
            max_frames_per_cycle: 512,
            status_period_ms: 50.0,
            reference_period_ms: 10.0,
            heartbeat_period_ms: 100.0,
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
        let b = self.speed_filter_bandwidth_rad_s;
        let nyquist = 0.5 / (p * 1e-3);
        if !(b.is_finite() && b > 0.0 && b <= nyquist) {
            return Err(("speed_filter_bandwidth_rad_s", format!("must be in (0, {nyquist}] rad/s at this period (got {b})")));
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
        Ok(())
    }

    /// The period, s.
    pub fn period_s(&self) -> f64 {
        self.period_ms * 1e-3
    }
}

/// The wheel speed from a wrapping encoder count: a third-order tracking
/// loop on the position (poles at −bw, triple), which filters the count's
/// quantisation without differentiating it and follows a constant
/// acceleration without lag (a second-order loop lags by 2a/bw: 0.027 rad/s
/// at 2 rad/s² and 150 rad/s, five times the 0.2 % band).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SpeedEstimator {
    rad_per_count: f64,
    k1: f64,
    k2: f64,
    k3: f64,
    last_counts: Option<u32>,
    position_rad: f64,
    est_position_rad: f64,
    est_speed_rad_s: f64,
    est_accel_rad_s2: f64,
    nominal_dt_s: f64,
}

impl SpeedEstimator {
    /// An estimator for `counts_per_rev` with bandwidth `bw_rad_s`, updated
    /// every `period_s` nominally.
    pub fn new(counts_per_rev: u32, bw_rad_s: f64, period_s: f64) -> SpeedEstimator {
        SpeedEstimator {
            nominal_dt_s: period_s,
            rad_per_count: core::f64::consts::TAU / counts_per_rev as f64,
            k1: 3.0 * bw_rad_s,
            k2: 3.0 * bw_rad_s * bw_rad_s,
            k3: bw_rad_s * bw_rad_s * bw_rad_s,
            ..SpeedEstimator::default()
        }
    }

    /// Forgets the stream (after a feedback loss).
    pub fn reset(&mut self) {
        self.last_counts = None;
        self.est_speed_rad_s = 0.0;
        self.est_accel_rad_s2 = 0.0;
    }

    /// Advances `dt_s`, with a new count when one arrived.
    #[inline]
    pub fn update(&mut self, counts: Option<u32>, dt_s: f64) -> f64 {
        self.update_aged(counts, dt_s, 0.0)
    }

    /// As [`SpeedEstimator::update`], for a count that reached the socket
    /// `age_s` ago: the sample is carried forward to now at the estimated
    /// speed, so a late cycle does not read lateness as slowing down.
    #[inline]
    pub fn update_aged(&mut self, counts: Option<u32>, dt_s: f64, age_s: f64) -> f64 {
        if let Some(c) = counts {
            match self.last_counts {
                None => {
                    self.position_rad = 0.0;
                    self.est_position_rad = 0.0;
                    self.est_speed_rad_s = 0.0;
                    self.est_accel_rad_s2 = 0.0;
                }
                Some(prev) => self.position_rad += c.wrapping_sub(prev) as i32 as f64 * self.rad_per_count,
            }
            self.last_counts = Some(c);
        }
        if self.last_counts.is_none() {
            return 0.0;
        }
        if counts.is_none() {
            // No sample this period: predict only.
            self.predict(dt_s);
            return self.est_speed_rad_s;
        }
        // After a long gap, predict across it and correct over one nominal
        // step only: the loop's gains are designed for bw·dt well below 1,
        // and one 6 ms step at 150 rad/s would ring.
        let dt_s = if dt_s > 1.5 * self.nominal_dt_s {
            self.predict(dt_s - self.nominal_dt_s);
            self.nominal_dt_s
        } else {
            dt_s
        };
        // Semi-implicit update of the tracking loop.
        let e = self.position_rad + self.est_speed_rad_s * age_s.clamp(0.0, 0.05) - self.est_position_rad;
        self.est_accel_rad_s2 += dt_s * self.k3 * e;
        self.est_speed_rad_s += dt_s * (self.est_accel_rad_s2 + self.k2 * e);
        self.est_position_rad += dt_s * (self.est_speed_rad_s + self.k1 * e);
        // Keep the numbers small over long runs.
        if self.position_rad.abs() > 1e6 {
            self.est_position_rad -= self.position_rad;
            self.position_rad = 0.0;
        }
        self.est_speed_rad_s
    }

    fn predict(&mut self, dt_s: f64) {
        self.est_speed_rad_s += dt_s * self.est_accel_rad_s2;
        self.est_position_rad += dt_s * self.est_speed_rad_s;
    }

    /// The current estimate, rad/s.
    pub fn speed_rad_s(&self) -> f64 {
        self.est_speed_rad_s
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
    /// An EmergencyStop arrived this cycle.
    pub emergency_stop: bool,
    /// The bus controller is bus-off (from error frames; cleared on restart).
    pub bus_off: bool,
    /// The bus controller is error-passive.
    pub error_passive: bool,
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
    /// The reference used.
    pub reference: WheelReference,
    /// The measurement used.
    pub measurement: Measurement,
    /// Whether a DaemonStatus went out this cycle (the caller resets its
    /// since-status timing figures).
    pub status_sent: bool,
}

/// The scan cycle's state.
pub struct ScanCycle {
    cfg: CycleConfig,
    params: Params,
    supervisor: Supervisor,
    shaper: ReferenceShaper,
    controller: Controller,
    estimators: [SpeedEstimator; 2],
    image: InputImage,
    checkers: [AliveChecker; 5],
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
}

const CHK_FB_R: usize = 0;
const CHK_FB_L: usize = 1;
const CHK_JOY: usize = 2;
const CHK_INC: usize = 3;
const CHK_ESTOP: usize = 4;

impl ScanCycle {
    /// A cycle in `Init` (everything allocated here, none later).
    pub fn new(cfg: CycleConfig, params: Params, shaping: ShaperLimits, clf: ClfConfig, supervisor: SupervisorConfig) -> ScanCycle {
        ScanCycle {
            cfg,
            params,
            supervisor: Supervisor::new(supervisor),
            shaper: ReferenceShaper::new(shaping, params.wheel_radius_m, params.track_width_m),
            controller: Controller::new(cfg.controller, &params, clf),
            estimators: [SpeedEstimator::new(cfg.counts_per_rev, cfg.speed_filter_bandwidth_rad_s, cfg.period_s()); 2],
            image: InputImage::default(),
            checkers: [AliveChecker::default(); 5],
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
        }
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
    pub fn apply_at_standstill(
        &mut self,
        params: Params,
        shaping: ShaperLimits,
        clf: ClfConfig,
        supervisor: SupervisorConfig,
        controller: ControllerKind,
    ) -> bool {
        if !self.supervisor.at_standstill() || !self.shaper.at_rest() {
            return false;
        }
        self.params = params;
        self.cfg.controller = controller;
        self.shaper = ReferenceShaper::new(shaping, params.wheel_radius_m, params.track_width_m);
        self.controller = Controller::new(controller, &params, clf);
        self.supervisor.set_config(supervisor);
        true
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
            CounterCheck::Jump { .. } => {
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

    /// Drains the bus into the input image. Returns the rejected count and
    /// the newest encoder counts per side.
    fn drain(&mut self, bus: &mut impl Bus, now_s: f64) -> (u32, [Option<u32>; 2], [f64; 2]) {
        let mut rejected = 0u32;
        let mut counts = [None; 2];
        let mut ages = [0.0; 2];
        self.image.emergency_stop = false;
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
                            let age = bus.rx_age_s().unwrap_or(0.0);
                            self.image.feedback[w] = Some((fb, now_s - age.clamp(0.0, 0.05)));
                            counts[w] = Some(fb.position_counts);
                            ages[w] = age;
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
                        self.image.emergency_stop = true;
                        self.counters.valid_emergency_stop += 1;
                    }
                    Err(e) => self.count_decode_error(e, &mut rejected),
                },
                _ => self.counters.ignored += 1,
            }
        }
        (rejected, counts, ages)
    }

    /// After the loop has ended: the zero command with Enable off, retried
    /// while the transmit queue is full (up to `tries` times, `wait` between),
    /// so the drive boards hear it even from a congested bus. Returns whether
    /// it went out. Not for the real-time loop (it may sleep).
    pub fn send_final_zero(&mut self, bus: &mut impl Bus, tries: u32, wait: std::time::Duration) -> bool {
        for _ in 0..tries {
            let cmd = VoltageCommand { counter: self.tx_counter.next_value(), enable: false, voltage_v: [0.0; 2] };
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

    /// One scan cycle at time `now_s` (monotonic, s).
    pub fn step(&mut self, bus: &mut impl Bus, now_s: f64, timing: TimingInput) -> CycleOutput {
        // The time since the last cycle, not the nominal period: after an
        // overrun (skipped deadlines) the estimator, the shaper and the
        // observer must integrate the time that really passed, or a 5 ms
        // stall reads as a fivefold speed jump. Bounded to [0.2, 20] periods.
        let period = self.cfg.period_s();
        let dt = match self.last_now_s {
            Some(prev) => (now_s - prev).clamp(0.2 * period, 20.0 * period),
            None => period,
        };
        self.last_now_s = Some(now_s);
        self.counters.cycles += 1;
        let (rejected, counts, ages) = self.drain(bus, now_s);

        // Measurement.
        let age = |t: Option<f64>| t.map(|t| (now_s - t).max(0.0));
        let mut m = Measurement::default();
        let mut feedback_age = [None; 2];
        let mut drive_fault = None;
        for w in 0..2 {
            feedback_age[w] = age(self.image.feedback[w].map(|(_, t)| t));
            let fresh = feedback_age[w].is_some_and(|a| a * 1e3 <= self.supervisor.config().feedback_timeout_ms);
            if !fresh {
                self.estimators[w].reset();
            }
            m.omega_rad_s[w] = self.estimators[w].update_aged(counts[w], dt, ages[w]);
            if let Some((fb, _)) = self.image.feedback[w] {
                m.current_a[w] = fb.current_a;
                let f = fb.flags;
                if f.over_current {
                    drive_fault = Some(FaultCode::OverCurrent);
                } else if f.under_voltage {
                    drive_fault = Some(FaultCode::UnderVoltage);
                } else if f.over_temperature || (f.watchdog_tripped && self.enabled_cycles > 5) {
                    drive_fault = Some(FaultCode::DriveFault);
                }
            }
        }
        if let Some((inc, _)) = self.image.inclinometer {
            m.pitch_rad = inc.pitch_rad;
            m.roll_rad = inc.roll_rad;
        }

        // The armature-equation residual at low frequency, only while the
        // bridges were on: u − Ra i − k ω, low-pass filtered. (La di/dt is left
        // out: it averages to nothing over the filter, and the transport delay
        // between command and feedback makes it noise cycle by cycle.)
        let p = &self.params;
        if self.last_enable {
            let alpha = (dt / (self.supervisor.config().implausible_filter_ms * 1e-3)).min(1.0);
            let mut worst = 0.0f64;
            for w in 0..2 {
                let r = self.last_voltage_v[w] - p.ra_ohm * m.current_a[w] - p.k_nm_per_a * m.omega_rad_s[w];
                worst = if r.abs() > worst.abs() { r } else { worst };
            }
            self.residual_v += alpha * (worst - self.residual_v);
        } else {
            self.residual_v = 0.0;
        }
        self.last_current_a = m.current_a;

        let (jx, jy, reset_button) = self.image.joystick.map(|(j, _)| (j.x, j.y, j.reset_button)).unwrap_or((0.0, 0.0, false));
        let input = SupervisorInput {
            feedback_age_s: feedback_age,
            joystick_age_s: age(self.image.joystick.map(|(_, t)| t)),
            joystick_xy: (jx, jy),
            reset_button,
            inclinometer_age_s: age(self.image.inclinometer.map(|(_, t)| t)),
            drive_fault,
            max_abs_current_a: m.current_a[0].abs().max(m.current_a[1].abs()),
            max_abs_speed_rad_s: m.omega_rad_s[0].abs().max(m.omega_rad_s[1].abs()),
            rejected_frames: rejected,
            emergency_stop: self.image.emergency_stop,
            bus_off: self.image.bus_off,
            error_passive: self.image.error_passive,
            overrun_streak: timing.overrun_streak,
            residual_v: self.residual_v,
            reset_request: timing.reset_request,
            shutdown: timing.shutdown,
            references_at_rest: self.shaper.at_rest(),
            controller_invalid: self.last_controller_invalid,
        };
        let (action, transition) = self.supervisor.step(&input, dt);

        let reference = match action {
            Action::Drive => self.shaper.step(JoystickPosition { x: jx, y: jy }, dt),
            Action::Hold | Action::Stop => self.shaper.step_toward(0.0, 0.0, dt),
            Action::Disable | Action::Exit => {
                self.shaper.halt();
                self.controller.reset();
                WheelReference::default()
            }
        };
        let (voltage_v, enable) = match action {
            Action::Drive | Action::Hold | Action::Stop => {
                let out = self.controller.step(&ControlInput { reference, measurement: m }, dt);
                self.last_controller_invalid = !out.valid;
                if out.valid {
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
        let cmd = VoltageCommand { counter: self.tx_counter.next_value(), enable, voltage_v };
        self.send(bus, &cmd.encode());
        self.last_voltage_v = voltage_v;
        self.last_enable = enable;
        self.enabled_cycles = if enable { self.enabled_cycles.saturating_add(1) } else { 0 };

        let state = self.supervisor.state();
        let fault = self.supervisor.fault();
        let mut status_sent = false;
        if now_s + 1e-9 >= self.next_status_s {
            self.next_status_s = now_s + self.cfg.status_period_ms * 1e-3;
            let st = DaemonStatus {
                counter: self.status_counter.next_value(),
                state,
                fault,
                worst_latency_us: timing.worst_latency_us.clamp(0.0, 65535.0) as u16,
                overruns: timing.overruns_since_status.min(65535) as u16,
            };
            self.send(bus, &st.encode());
            status_sent = true;
        }
        if now_s + 1e-9 >= self.next_reference_s {
            self.next_reference_s = now_s + self.cfg.reference_period_ms * 1e-3;
            let r = DriveReference { counter: self.reference_counter.next_value(), omega_rad_s: reference.omega_rad_s };
            self.send(bus, &r.encode());
        }
        if now_s + 1e-9 >= self.next_heartbeat_s {
            self.next_heartbeat_s = now_s + self.cfg.heartbeat_period_ms * 1e-3;
            let nmt = if !self.booted {
                self.booted = true;
                NmtState::BootUp
            } else {
                match state {
                    SupervisorState::Fault => NmtState::Stopped,
                    SupervisorState::Init | SupervisorState::WaitNeutral => NmtState::PreOperational,
                    _ => NmtState::Operational,
                }
            };
            self.send(bus, &Heartbeat { node: Node::Epwd, state: nmt }.encode());
        }
        CycleOutput { action, state, fault, transition, voltage_v, enable, reference, measurement: m, status_sent }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_estimator_tracks_a_ramp_through_wrap() {
        let cpr = defs::COUNTS_PER_REV;
        let mut e = SpeedEstimator::new(cpr, 150.0, 1e-3);
        let dt = 1e-3;
        let mut theta = 4_294_000_000.0f64; // near the wrap
        let mut last = 0.0;
        for n in 0..2000 {
            let w = 3.0; // rad/s
            theta += w * dt / core::f64::consts::TAU * cpr as f64;
            let counts = (theta as u64 % (1u64 << 32)) as u32;
            last = e.update(Some(counts), dt);
            if n > 200 {
                assert!((last - w).abs() < 0.02, "step {n}: {last}");
            }
        }
        assert!((last - 3.0).abs() < 0.01);
        // A missed sample keeps the estimate, and the next one catches up.
        let s = e.update(None, dt);
        assert!((s - last).abs() < 0.05);
        // A 6 ms gap (a late cycle) then a sample: no ringing.
        theta += 3.0 * 0.007 / core::f64::consts::TAU * cpr as f64;
        let s = e.update(Some((theta as u64 % (1u64 << 32)) as u32), 0.006);
        assert!((s - 3.0).abs() < 0.05, "{s}");
    }
}
