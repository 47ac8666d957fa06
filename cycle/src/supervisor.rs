//! The supervisor: a pure state machine that decides, every scan cycle,
//! whether the chair may drive, must come to a controlled stop, or must be
//! de-energised at once, and latches faults until a reset at neutral.
//!
//! ```text
//! Init ──both drives heard──▶ WaitNeutral ──joystick centred──▶ Ready ◀──▶ Driving
//!   any state ── feedback lost, drive flag, over-current, E2E errors, bus-off,
//!                overruns, implausible ──▶ Fault (zero volts, Enable off, latched)
//!   Ready/Driving ── joystick lost, EmergencyStop, shutdown ──▶ Stopping ──at rest──▶
//!                WaitNeutral (joystick lost) │ Fault (EmergencyStop) │ Off (shutdown)
//!   Fault ──joystick centred + reset, cause gone──▶ WaitNeutral
//!   Ready/Driving ── drive inhibit ──▶ Stopping ──at rest──▶ Inhibited
//!   WaitNeutral ── drive inhibit ──▶ Inhibited ──inhibit gone──▶ WaitNeutral
//!   Ready/Driving ── battery critical ──▶ Stopping ──at rest──▶ Fault (BatteryLow)
//! ```

use epw_model::check::KeyError;

use can_proto::{FaultCode, SupervisorState};
use serde::{Deserialize, Serialize};

/// Supervisor limits and timeouts, declared once with their validation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// No valid MotorFeedback from a drive for this long: stop category 0, ms.
    pub feedback_timeout_ms: f64,
    /// No valid Joystick for this long: controlled stop, ms.
    pub joystick_timeout_ms: f64,
    /// No valid Inclinometer for this long: controlled stop, ms.
    pub inclinometer_timeout_ms: f64,
    /// A controlled stop that has not reached standstill by then faults, s.
    pub stop_timeout_s: f64,
    /// Joystick deflection (each axis) that counts as neutral.
    pub neutral_band: f64,
    /// Wheel speed below which the chair counts as at rest, rad/s.
    pub rest_speed_rad_s: f64,
    /// Armature current limit, A.
    pub over_current_a: f64,
    /// How long the current may exceed the limit before a fault, ms.
    pub over_current_ms: f64,
    /// E2E error bucket: each rejected frame adds 1, the bucket leaks at
    /// `e2e_error_leak_per_s`; above `e2e_error_limit` it faults.
    pub e2e_error_limit: f64,
    /// Leak rate of the E2E error bucket, errors per second.
    pub e2e_error_leak_per_s: f64,
    /// Consecutive scan-cycle overruns that fault.
    pub overrun_streak: u32,
    /// Armature-equation residual `|u − Ra i − k ω|` (low-pass filtered)
    /// above which encoder or current is implausible, V.
    pub implausible_v: f64,
    /// Time constant of that residual's filter, ms.
    pub implausible_filter_ms: f64,
    /// A drive whose samples, counted over a second, span a time that
    /// differs from the configured feedback period by more than this
    /// fraction is implausible (a drive configured for another rate makes
    /// every speed wrong by that factor).
    pub feedback_rate_tolerance: f64,
    /// An EmergencyStop stands while one was received within this time, ms:
    /// its sender repeats it every 20 ms while it is held, so resets are
    /// refused until it has been silent for this long.
    pub emergency_stop_hold_ms: f64,
    /// Wheel travel (at the rim, either wheel) allowed while the motors
    /// alone hold the chair at rest (Ready, the brakes open), m: beyond it
    /// the chair moves unasked and it faults UnintendedMotion (the bridges
    /// off: the brakes take it).
    pub standstill_motion_m: f64,
    /// A wheel's speed error beyond this while Driving with the command not
    /// saturated, for longer than `tracking_error_ms`, faults
    /// TrackingError, rad/s (1 rad/s: 0.2 m/s at the rim).
    pub tracking_error_rad_s: f64,
    /// See `tracking_error_rad_s`, ms.
    pub tracking_error_ms: f64,
    /// Travel against the reference (at the rim, the chassis) allowed
    /// while Driving or Stopping with the command at the battery's limit
    /// (closed-loop laws), m: beyond it the chair is rolling back
    /// on a slope it cannot climb and it faults RollBack, the brakes
    /// closing at once with the torque held until they have
    /// (docs/driving.md, "Roll-back").
    pub roll_back_m: f64,
    /// The fraction of the capability envelope's top speed at the measured
    /// slope that the shaper may ask for, uphill and down (closed-loop laws;
    /// 0: no cap): the command stays off the battery's limit, where the law
    /// can no longer regulate (docs/driving.md, "The capability envelope").
    pub envelope_speed_fraction: f64,
    /// The share of the chair's weight (times the slope's cosine) each axle
    /// must keep under the shaped acceleration: the castors accelerating
    /// uphill, the drive wheels braking downhill (docs/model.md, "Dynamic
    /// stability"; 0: no limit).
    pub axle_load_margin: f64,
    /// The position hold's gain at standstill (closed-loop laws), 1/s: a
    /// wheel's travel beyond 2 mrad bends its speed reference back by this
    /// much per radian, with an integral of a quarter of its square (0:
    /// off; docs/driving.md, "Position hold").
    pub position_hold_per_s: f64,
    /// Above this estimated winding temperature each wheel's current is
    /// derated, °C (where `[params]` models the windings).
    pub winding_derate_above_c: f64,
    /// At this one the current is down to what the winding carries for
    /// ever, °C (class F insulation is 155 °C at the hot spot).
    pub winding_limit_c: f64,
    /// A wheel faster than this faults Overspeed, rad/s (6 rad/s: 1.2 m/s,
    /// half again the fastest shaped forward speed of the shipped config).
    pub overspeed_rad_s: f64,
    /// DriveInhibit frames older than this (once one has been heard) mean
    /// the inputs are unknown: inhibited (`InhibitSilent`), ms.
    pub inhibit_timeout_ms: f64,
    /// The chair has inhibit inputs on the bus: until a DriveInhibit has
    /// been heard it does not drive. `false`: a chair without them drives,
    /// and only one heard and then lost inhibits.
    pub inhibit_required: bool,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            feedback_timeout_ms: 5.0,
            joystick_timeout_ms: 100.0,
            inclinometer_timeout_ms: 200.0,
            stop_timeout_s: 4.0,
            neutral_band: 0.05,
            rest_speed_rad_s: 0.05,
            over_current_a: 20.0,
            over_current_ms: 50.0,
            e2e_error_limit: 10.0,
            e2e_error_leak_per_s: 20.0,
            overrun_streak: 10,
            implausible_v: 6.0,
            implausible_filter_ms: 50.0,
            feedback_rate_tolerance: 0.2,
            emergency_stop_hold_ms: 100.0,
            standstill_motion_m: 0.015,
            tracking_error_rad_s: 1.0,
            tracking_error_ms: 500.0,
            roll_back_m: 0.05,
            envelope_speed_fraction: 0.9,
            axle_load_margin: 0.1,
            position_hold_per_s: 4.0,
            winding_derate_above_c: 110.0,
            winding_limit_c: 140.0,
            overspeed_rad_s: 6.0,
            inhibit_timeout_ms: 100.0,
            inhibit_required: false,
        }
    }
}

impl SupervisorConfig {
    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        let checks: [(&'static str, f64, f64, f64); 25] = [
            ("inhibit_timeout_ms", self.inhibit_timeout_ms, 40.0, 10_000.0),
            ("standstill_motion_m", self.standstill_motion_m, 0.001, 10.0),
            ("tracking_error_rad_s", self.tracking_error_rad_s, 0.01, 100.0),
            ("tracking_error_ms", self.tracking_error_ms, 1.0, 60_000.0),
            ("roll_back_m", self.roll_back_m, 0.005, 1.0),
            ("envelope_speed_fraction", self.envelope_speed_fraction, 0.0, 1.0),
            ("axle_load_margin", self.axle_load_margin, 0.0, 0.5),
            ("position_hold_per_s", self.position_hold_per_s, 0.0, 20.0),
            ("winding_derate_above_c", self.winding_derate_above_c, 0.0, 300.0),
            ("winding_limit_c", self.winding_limit_c, 1.0, 300.0),
            ("overspeed_rad_s", self.overspeed_rad_s, 0.1, 100.0),
            ("feedback_timeout_ms", self.feedback_timeout_ms, 0.5, 1000.0),
            ("joystick_timeout_ms", self.joystick_timeout_ms, 10.0, 5000.0),
            ("inclinometer_timeout_ms", self.inclinometer_timeout_ms, 10.0, 5000.0),
            ("stop_timeout_s", self.stop_timeout_s, 0.1, 60.0),
            ("neutral_band", self.neutral_band, 0.0, 0.5),
            ("rest_speed_rad_s", self.rest_speed_rad_s, 0.0, 2.0),
            ("over_current_a", self.over_current_a, 0.1, 1000.0),
            ("over_current_ms", self.over_current_ms, 0.0, 10_000.0),
            ("e2e_error_limit", self.e2e_error_limit, 1.0, 10_000.0),
            ("e2e_error_leak_per_s", self.e2e_error_leak_per_s, 0.0, 100_000.0),
            ("implausible_v", self.implausible_v, 0.1, 100.0),
            ("implausible_filter_ms", self.implausible_filter_ms, 0.1, 10_000.0),
            ("feedback_rate_tolerance", self.feedback_rate_tolerance, 0.01, 1.0),
            // Above the protocol's 20 ms repeat, so a held stop is never
            // seen as released between two of its frames.
            ("emergency_stop_hold_ms", self.emergency_stop_hold_ms, 40.0, 10_000.0),
        ];
        epw_model::check::all_in_range(&checks)?;
        if self.winding_derate_above_c >= self.winding_limit_c {
            return Err(KeyError::new(
                "winding_derate_above_c",
                format!(
                    "the derating must begin below the limit: winding_derate_above_c < winding_limit_c (got {} >= {})",
                    self.winding_derate_above_c, self.winding_limit_c
                ),
            ));
        }
        epw_model::check::in_range("overrun_streak", self.overrun_streak as f64, 1.0, 100_000.0)
    }
}

/// What the supervisor sees each cycle (the input image, digested).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SupervisorInput {
    /// Seconds since each drive's last valid feedback (`None`: never).
    pub feedback_age_s: [Option<f64>; 2],
    /// Seconds since the last valid frame of the input that drives (the
    /// joystick, or the profile's alternative input) (`None`: never).
    pub joystick_age_s: Option<f64>,
    /// That input's silence bound, ms (`None`: `joystick_timeout_ms`).
    pub input_timeout_ms: Option<f64>,
    /// The user's stop switch reads open (where one is configured): a
    /// controlled stop, and no driving until it reads closed.
    pub stop_switch_open: bool,
    /// The newest joystick deflection.
    pub joystick_xy: (f64, f64),
    /// The joystick's reset button is held.
    pub reset_button: bool,
    /// Seconds since the last valid inclinometer frame (`None`: never).
    pub inclinometer_age_s: Option<f64>,
    /// A drive raised over-current, under-voltage, over-temperature, or its
    /// watchdog while we were commanding it.
    pub drive_fault: Option<FaultCode>,
    /// Largest measured |current|, A.
    pub max_abs_current_a: f64,
    /// Largest wheel |speed|, rad/s.
    pub max_abs_speed_rad_s: f64,
    /// Rejected frames this cycle (CRC, counter, length, range).
    pub rejected_frames: u32,
    /// An EmergencyStop stands: one that passed its CRC arrived within
    /// `emergency_stop_hold_ms`.
    pub emergency_stop: bool,
    /// The CAN controller is bus-off.
    pub bus_off: bool,
    /// The CAN controller is error-passive.
    pub error_passive: bool,
    /// Consecutive overruns up to this cycle.
    pub overrun_streak: u32,
    /// The filtered armature-equation residual, V.
    pub residual_v: f64,
    /// The worst drive's |sample rate ratio − 1| over the last second (0
    /// until known): see `SpeedEstimator::rate_ratio`.
    pub feedback_rate_error: f64,
    /// A reset was requested from outside (`epwd reset`).
    pub reset_request: bool,
    /// A shutdown was requested (SIGTERM/SIGINT).
    pub shutdown: bool,
    /// The shaped references are at rest.
    pub references_at_rest: bool,
    /// The controller produced a non-finite output last cycle.
    pub controller_invalid: bool,
    /// Wheel travel at the rim since the motors alone began to hold the
    /// chair at rest, m (the cycle integrates its speed estimate, signed; 0
    /// elsewhere).
    pub standstill_travel_m: f64,
    /// The larger wheel's speed error `|ω_ref − ω|`, rad/s.
    pub max_abs_error_rad_s: f64,
    /// The last command was at the battery's limit (tracking is not
    /// judged then).
    pub saturated: bool,
    /// The chassis' travel against its reference (or with the reference
    /// at rest) since the command reached the battery's limit while
    /// Driving or Stopping under a closed-loop law, m (the cycle integrates
    /// it; 0 elsewhere).
    pub roll_back_m: f64,
    /// A VoltageCommand that this daemon did not send was heard.
    pub foreign_command: bool,
    /// The control law closes the loop on the speed (open loop does not
    /// track by design: the paper's baseline), so tracking is judged.
    pub tracking_judged: bool,
    /// A drive inhibit input is set, or the inputs are unknown.
    pub inhibit: bool,
    /// The battery is below `[battery] stop_below_v` (filtered, with
    /// hysteresis).
    pub battery_critical: bool,
    /// The autonomy the user handed over to asks to move (`crate::autonomy`):
    /// the chair is not idle though the stick is centred.
    pub autonomy_demand: bool,
}

/// What the cycle must do this period.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Zero volts, Enable off, controller reset.
    Disable,
    /// Control to zero speed (hold), Enable on.
    Hold,
    /// Follow the joystick, Enable on.
    Drive,
    /// Ramp the references to zero and control to them, Enable on.
    Stop,
    /// The daemon may exit: zero volts, Enable off.
    Exit,
}

/// What happens after a controlled stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum AfterStop {
    WaitNeutral,
    Inhibited,
    Fault(FaultCode),
    Exit,
}

/// A state change, for the event log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    /// The previous state.
    pub from: SupervisorState,
    /// The new state.
    pub to: SupervisorState,
    /// The cause.
    pub cause: FaultCode,
}

/// Whether the supervisor in `state` keeps the chair at rest, de-energised
/// or holding (not Driving or Stopping): where parameters and profiles may
/// change.
pub fn holds_still(state: SupervisorState) -> bool {
    use SupervisorState as S;
    matches!(state, S::Init | S::WaitNeutral | S::Ready | S::Fault | S::Inhibited)
}

/// How many fault codes the contract has (the counters' length).
pub const FAULT_CODES: usize = FaultCode::ALL.len();

/// The supervisor.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    state: SupervisorState,
    fault: FaultCode,
    after_stop: AfterStop,
    stop_elapsed_s: f64,
    over_current_s: f64,
    /// How long a wheel has been off its reference while Driving unsaturated, s.
    tracking_error_s: f64,
    e2e_bucket: f64,
    last_reset_button: bool,
    exited: bool,
    /// How many times each fault code has been raised.
    pub fault_counts: [u32; crate::supervisor::FAULT_CODES],
    /// Transitions made.
    pub transitions: u64,
}

impl Supervisor {
    /// A supervisor in `Init`.
    pub fn new(cfg: SupervisorConfig) -> Supervisor {
        Supervisor {
            cfg,
            state: SupervisorState::Init,
            fault: FaultCode::None,
            after_stop: AfterStop::WaitNeutral,
            stop_elapsed_s: 0.0,
            over_current_s: 0.0,
            tracking_error_s: 0.0,
            e2e_bucket: 0.0,
            last_reset_button: false,
            exited: false,
            fault_counts: [0; crate::supervisor::FAULT_CODES],
            transitions: 0,
        }
    }

    /// The current state.
    pub fn state(&self) -> SupervisorState {
        self.state
    }

    /// The active or latched fault (or the cause of a stop).
    pub fn fault(&self) -> FaultCode {
        self.fault
    }

    /// The configuration.
    pub fn config(&self) -> &SupervisorConfig {
        &self.cfg
    }

    /// Replaces the configuration (the caller applies it at standstill).
    pub fn set_config(&mut self, cfg: SupervisorConfig) {
        self.cfg = cfg;
    }

    /// The E2E error bucket's level.
    pub fn e2e_bucket(&self) -> f64 {
        self.e2e_bucket
    }

    /// Whether the chair is at rest and de-energised or holding (safe to
    /// change parameters).
    pub fn at_standstill(&self) -> bool {
        holds_still(self.state)
    }

    fn go(&mut self, to: SupervisorState, cause: FaultCode, out: &mut Option<Transition>) {
        if to == self.state && cause == self.fault {
            return;
        }
        if cause != FaultCode::None
            && cause != self.fault
            && let Some(n) = self.fault_counts.get_mut(cause.code() as usize)
        {
            *n += 1;
        }
        *out = Some(Transition { from: self.state, to, cause });
        self.state = to;
        self.fault = cause;
        self.transitions += 1;
        self.stop_elapsed_s = 0.0;
    }

    fn neutral(&self, i: &SupervisorInput) -> bool {
        !i.stop_switch_open
            && i.joystick_age_s.is_some_and(|a| a * 1e3 <= i.input_timeout_ms.unwrap_or(self.cfg.joystick_timeout_ms))
            && i.joystick_xy.0.abs() <= self.cfg.neutral_band
            && i.joystick_xy.1.abs() <= self.cfg.neutral_band
    }

    /// The fault, if any, that needs zero volts at once.
    fn immediate_fault(&self, i: &SupervisorInput) -> Option<FaultCode> {
        let c = &self.cfg;
        if i.feedback_age_s.iter().any(|a| a.is_none_or(|a| a * 1e3 > c.feedback_timeout_ms)) {
            return Some(FaultCode::FeedbackTimeout);
        }
        if let Some(f) = i.drive_fault {
            return Some(f);
        }
        if self.over_current_s * 1e3 >= c.over_current_ms && i.max_abs_current_a > c.over_current_a {
            return Some(FaultCode::OverCurrent);
        }
        if self.e2e_bucket > c.e2e_error_limit {
            return Some(FaultCode::E2eErrors);
        }
        if i.bus_off {
            return Some(FaultCode::BusOff);
        }
        if i.error_passive {
            return Some(FaultCode::ErrorPassive);
        }
        if i.overrun_streak >= c.overrun_streak {
            return Some(FaultCode::Overruns);
        }
        // A NaN residual or rate error faults too (a NaN compares false with
        // everything: `> limit` alone let it through).
        let beyond = |v: f64, limit: f64| v.is_nan() || v > limit;
        if beyond(i.residual_v.abs(), c.implausible_v) || beyond(i.feedback_rate_error, c.feedback_rate_tolerance) {
            return Some(FaultCode::Implausible);
        }
        if i.controller_invalid {
            return Some(FaultCode::Internal);
        }
        if i.foreign_command {
            return Some(FaultCode::ForeignCommand);
        }
        if i.max_abs_speed_rad_s.is_nan() || i.max_abs_speed_rad_s > c.overspeed_rad_s {
            return Some(FaultCode::Overspeed);
        }
        if i.standstill_travel_m > c.standstill_motion_m {
            return Some(FaultCode::UnintendedMotion);
        }
        if self.tracking_error_s * 1e3 >= c.tracking_error_ms {
            return Some(FaultCode::TrackingError);
        }
        None
    }

    /// One cycle of `dt_s`. Returns the action and the transition made, if any.
    pub fn step(&mut self, i: &SupervisorInput, dt_s: f64) -> (Action, Option<Transition>) {
        let mut tr = None;
        let reset_edge = self.integrate(i, dt_s);
        if let Some(exit) = self.exit_now(i) {
            return (exit, None);
        }
        if let Some(a) = self.category_0(i, &mut tr) {
            return (a, tr);
        }
        let action = match self.state {
            SupervisorState::Init | SupervisorState::WaitNeutral | SupervisorState::Inhibited => self.waiting(i, &mut tr),
            SupervisorState::Ready | SupervisorState::Driving => self.moving(i, &mut tr),
            SupervisorState::Stopping => self.stopping(i, dt_s, &mut tr),
            SupervisorState::Fault => self.faulted(i, reset_edge, &mut tr),
        };
        (action, tr)
    }

    /// The integrators, in every state (the E2E error bucket, over-current
    /// and tracking-error times); returns the reset's rising edge.
    fn integrate(&mut self, i: &SupervisorInput, dt_s: f64) -> bool {
        let c = self.cfg;
        self.e2e_bucket = (self.e2e_bucket + i.rejected_frames as f64 - c.e2e_error_leak_per_s * dt_s).max(0.0);
        if i.max_abs_current_a > c.over_current_a {
            self.over_current_s += dt_s;
        } else {
            self.over_current_s = 0.0;
        }
        let off_reference = i.max_abs_error_rad_s.is_nan() || i.max_abs_error_rad_s > c.tracking_error_rad_s;
        if self.state == SupervisorState::Driving && off_reference && !i.saturated && i.tracking_judged {
            self.tracking_error_s += dt_s;
        } else {
            self.tracking_error_s = 0.0;
        }
        let reset_edge = (i.reset_button && !self.last_reset_button) || i.reset_request;
        self.last_reset_button = i.reset_button;
        reset_edge
    }

    /// Exit already, or a shutdown before power-up or while de-energised:
    /// exit at once.
    fn exit_now(&mut self, i: &SupervisorInput) -> Option<Action> {
        use SupervisorState as S;
        if !self.exited && i.shutdown && matches!(self.state, S::Init | S::WaitNeutral | S::Fault | S::Inhibited) {
            self.exited = true;
        }
        self.exited.then_some(Action::Exit)
    }

    /// Category 0: de-energise now (not while still in Init: there is
    /// nothing to stop yet, and Init waits for the drives to appear).
    fn category_0(&mut self, i: &SupervisorInput, tr: &mut Option<Transition>) -> Option<Action> {
        use SupervisorState as S;
        if self.state == S::Init || self.state == S::Fault {
            return None;
        }
        let f = self.immediate_fault(i)?;
        // Before the chair was ever enabled, losing a drive's feedback only
        // means waiting for it again; once driving it latches.
        let to = if self.state == S::WaitNeutral && f == FaultCode::FeedbackTimeout { S::Init } else { S::Fault };
        self.go(to, f, tr);
        Some(Action::Disable)
    }

    /// Init, WaitNeutral and Inhibited: the chair is disabled, waiting for
    /// the drives, for neutral with the tilt sensor heard, or for the
    /// inhibit to clear.
    fn waiting(&mut self, i: &SupervisorInput, tr: &mut Option<Transition>) -> Action {
        use SupervisorState as S;
        let c = self.cfg;
        let tilt_lost = i.inclinometer_age_s.is_none_or(|a| a * 1e3 > c.inclinometer_timeout_ms);
        match self.state {
            // A standing EmergencyStop latches from every state: in Init and
            // WaitNeutral too, where the chair is already disabled (they
            // ignored it, so a stop pressed while waiting was forgotten).
            _ if i.emergency_stop => self.go(S::Fault, FaultCode::EmergencyStop, tr),
            S::WaitNeutral if i.battery_critical => self.go(S::Fault, FaultCode::BatteryLow, tr),
            S::WaitNeutral if i.inhibit => self.go(S::Inhibited, FaultCode::Inhibited, tr),
            S::Inhibited => {
                if !i.inhibit {
                    self.go(S::WaitNeutral, FaultCode::None, tr);
                }
            }
            S::Init => {
                if i.feedback_age_s.iter().all(|a| a.is_some_and(|a| a * 1e3 <= c.feedback_timeout_ms)) {
                    self.fault = FaultCode::None;
                    self.go(S::WaitNeutral, FaultCode::None, tr);
                }
            }
            _ => {
                if self.neutral(i) && !tilt_lost {
                    self.go(S::Ready, FaultCode::None, tr);
                    return Action::Hold;
                }
            }
        }
        Action::Disable
    }

    /// Ready and Driving: a controlled stop for what asks for one (in this
    /// order: shutdown, EmergencyStop, joystick lost, the stop switch open,
    /// tilt sensor lost,
    /// battery critical, inhibit), else hold at neutral and rest, else drive.
    fn moving(&mut self, i: &SupervisorInput, tr: &mut Option<Transition>) -> Action {
        use SupervisorState as S;
        let c = self.cfg;
        let joystick_lost = i.joystick_age_s.is_none_or(|a| a * 1e3 > i.input_timeout_ms.unwrap_or(c.joystick_timeout_ms));
        let tilt_lost = i.inclinometer_age_s.is_none_or(|a| a * 1e3 > c.inclinometer_timeout_ms);
        let stop = if i.shutdown {
            Some((AfterStop::Exit, FaultCode::None))
        } else if i.emergency_stop {
            Some((AfterStop::Fault(FaultCode::EmergencyStop), FaultCode::EmergencyStop))
        } else if joystick_lost {
            Some((AfterStop::WaitNeutral, FaultCode::JoystickTimeout))
        } else if i.stop_switch_open {
            Some((AfterStop::WaitNeutral, FaultCode::StopSwitch))
        } else if tilt_lost {
            Some((AfterStop::WaitNeutral, FaultCode::InclinometerTimeout))
        } else if i.battery_critical {
            Some((AfterStop::Fault(FaultCode::BatteryLow), FaultCode::BatteryLow))
        } else if i.inhibit {
            Some((AfterStop::Inhibited, FaultCode::Inhibited))
        } else {
            None
        };
        if let Some((after, cause)) = stop {
            self.after_stop = after;
            self.go(S::Stopping, cause, tr);
            return Action::Stop;
        }
        if let Some(a) = self.rolling_back(i, tr) {
            return a;
        }
        let idle = self.neutral(i) && !i.autonomy_demand;
        if idle && i.references_at_rest && i.max_abs_speed_rad_s < c.rest_speed_rad_s {
            if self.state == S::Driving {
                self.go(S::Ready, FaultCode::None, tr);
            }
            return Action::Hold;
        }
        if self.state == S::Ready && !idle {
            self.go(S::Driving, FaultCode::None, tr);
        }
        Action::Drive
    }

    /// Stopping: a controlled stop until at rest (then what the stop was
    /// for), or its timeout (then Fault); a shutdown or an EmergencyStop
    /// during it changes what follows.
    fn stopping(&mut self, i: &SupervisorInput, dt_s: f64, tr: &mut Option<Transition>) -> Action {
        use SupervisorState as S;
        let c = self.cfg;
        self.stop_elapsed_s += dt_s;
        if i.shutdown && self.after_stop != AfterStop::Exit {
            self.after_stop = AfterStop::Exit;
        }
        if i.emergency_stop && matches!(self.after_stop, AfterStop::WaitNeutral | AfterStop::Inhibited) {
            self.after_stop = AfterStop::Fault(FaultCode::EmergencyStop);
            self.fault = FaultCode::EmergencyStop;
            if let Some(n) = self.fault_counts.get_mut(FaultCode::EmergencyStop.code() as usize) {
                *n += 1;
            }
        }
        if self.after_stop != AfterStop::Exit
            && let Some(a) = self.rolling_back(i, tr)
        {
            return a;
        }
        let at_rest = i.references_at_rest && i.max_abs_speed_rad_s < c.rest_speed_rad_s;
        if at_rest {
            match self.after_stop {
                AfterStop::WaitNeutral => self.go(S::WaitNeutral, FaultCode::None, tr),
                AfterStop::Inhibited => self.go(S::Inhibited, FaultCode::Inhibited, tr),
                AfterStop::Fault(f) => self.go(S::Fault, f, tr),
                AfterStop::Exit => {
                    self.exited = true;
                    return Action::Exit;
                }
            }
            Action::Disable
        } else if self.stop_elapsed_s > c.stop_timeout_s {
            if self.after_stop == AfterStop::Exit {
                self.exited = true;
                return Action::Exit;
            }
            self.go(S::Fault, self.fault, tr);
            Action::Disable
        } else {
            Action::Stop
        }
    }

    /// Rolling back with the command at its limit (Driving, or a stop that
    /// cannot hold the slope): Fault (RollBack) now, not a controlled stop
    /// (the motors already give all they have; ramping the reference down
    /// would take that away). The brake sequencer holds the torque while
    /// the brakes close, then the bridges go off.
    fn rolling_back(&mut self, i: &SupervisorInput, tr: &mut Option<Transition>) -> Option<Action> {
        if i.roll_back_m > self.cfg.roll_back_m {
            self.go(SupervisorState::Fault, FaultCode::RollBack, tr);
            return Some(Action::Disable);
        }
        None
    }

    /// Fault: disabled until a reset's edge with the stick at neutral and
    /// the cause gone.
    fn faulted(&mut self, i: &SupervisorInput, reset_edge: bool, tr: &mut Option<Transition>) -> Action {
        let cause_gone =
            self.immediate_fault(i).is_none() && !i.emergency_stop && !(self.fault == FaultCode::BatteryLow && i.battery_critical);
        if reset_edge && self.neutral(i) && cause_gone {
            self.e2e_bucket = 0.0;
            self.go(SupervisorState::WaitNeutral, FaultCode::None, tr);
        }
        Action::Disable
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn healthy() -> SupervisorInput {
        SupervisorInput {
            feedback_age_s: [Some(0.0005); 2],
            joystick_age_s: Some(0.005),
            inclinometer_age_s: Some(0.005),
            references_at_rest: true,
            ..SupervisorInput::default()
        }
    }

    #[test]
    fn an_autonomy_demand_drives_with_the_stick_centred_and_only_from_ready() {
        let mut s = ready();
        let mut i = healthy();
        i.autonomy_demand = true;
        assert_eq!(s.step(&i, DT).0, Action::Drive);
        assert_eq!(s.state(), SupervisorState::Driving);
        // Demand gone, the references at rest: back to Ready.
        i.autonomy_demand = false;
        assert_eq!(s.step(&i, DT).0, Action::Hold);
        assert_eq!(s.state(), SupervisorState::Ready);
        // The joystick lost stops it whatever the autonomy asks.
        i.autonomy_demand = true;
        i.joystick_age_s = None;
        assert_eq!(s.step(&i, DT).0, Action::Stop);
    }

    /// A supervisor Driving full forward, and its input.
    fn driving() -> (Supervisor, SupervisorInput) {
        let mut s = ready();
        let mut i = healthy();
        i.joystick_xy = (0.0, 1.0);
        i.references_at_rest = false;
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::Driving);
        (s, i)
    }

    fn ready() -> Supervisor {
        let mut s = Supervisor::new(SupervisorConfig::default());
        s.step(&healthy(), DT);
        s.step(&healthy(), DT);
        assert_eq!(s.state(), SupervisorState::Ready);
        s
    }

    /// Issue 13 item 10: a wheel off its reference for longer than the
    /// time while driving unsaturated faults; saturated it does not (the
    /// battery's limit is not a failure); a wheel beyond the overspeed
    /// bound, travel at standstill beyond its bound and a foreign command
    /// fault at once; each clears with a reset once it has gone.
    #[test]
    fn motion_and_tracking_are_supervised() {
        let mut driving = healthy();
        driving.joystick_xy = (0.0, 1.0);
        let mut s = ready();
        s.step(&driving, DT);
        assert_eq!(s.state(), SupervisorState::Driving);
        let mut off = driving;
        off.max_abs_error_rad_s = 1.5;
        off.tracking_judged = true;
        off.saturated = true;
        for _ in 0..2000 {
            s.step(&off, DT);
        }
        assert_eq!(s.state(), SupervisorState::Driving, "saturated: not judged");
        off.saturated = false;
        for _ in 0..499 {
            s.step(&off, DT);
        }
        assert_eq!(s.state(), SupervisorState::Driving, "not yet 500 ms");
        let (a, _) = s.step(&off, DT);
        assert_eq!((a, s.fault()), (Action::Disable, FaultCode::TrackingError));
        for (set, code) in [
            ((|i: &mut SupervisorInput| i.max_abs_speed_rad_s = 6.1) as fn(&mut SupervisorInput), FaultCode::Overspeed),
            (|i| i.max_abs_speed_rad_s = f64::NAN, FaultCode::Overspeed),
            (|i| i.standstill_travel_m = 0.016, FaultCode::UnintendedMotion),
            (|i| i.foreign_command = true, FaultCode::ForeignCommand),
        ] {
            let mut s = ready();
            let mut i = healthy();
            set(&mut i);
            let (a, _) = s.step(&i, DT);
            assert_eq!((a, s.fault()), (Action::Disable, code));
            // Still there: no reset; gone: a reset at neutral clears it.
            let mut r = i;
            r.reset_request = true;
            s.step(&r, DT);
            assert_eq!(s.state(), SupervisorState::Fault);
            let mut r = healthy();
            r.reset_request = true;
            s.step(&r, DT);
            assert_eq!(s.state(), SupervisorState::WaitNeutral);
        }
    }

    /// Issue 24: travel against the reference beyond `roll_back_m` (the
    /// cycle counts it only with the command at its limit) faults RollBack
    /// at once from Driving and from a stop, not before; the reset clears
    /// it at neutral.
    #[test]
    fn rolling_back_faults_at_the_bound_from_driving_and_from_a_stop() {
        let (mut s, mut i) = driving();
        i.saturated = true;
        i.roll_back_m = 0.05;
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::Driving, "at the bound: not yet");
        i.roll_back_m = 0.0501;
        let (a, tr) = s.step(&i, DT);
        assert_eq!((a, s.fault()), (Action::Disable, FaultCode::RollBack));
        assert_eq!(tr.map(|t| (t.from, t.to)), Some((SupervisorState::Driving, SupervisorState::Fault)));
        let mut r = healthy();
        r.reset_request = true;
        s.step(&r, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral, "the cause is the chair's motion, gone at rest");
        // A controlled stop that cannot hold the slope: RollBack too.
        let (mut s, mut i) = driving();
        i.inhibit = true;
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::Stopping);
        i.roll_back_m = 0.2;
        s.step(&i, DT);
        assert_eq!((s.state(), s.fault()), (SupervisorState::Fault, FaultCode::RollBack));
    }

    #[test]
    fn powers_up_only_through_neutral() {
        let mut s = Supervisor::new(SupervisorConfig::default());
        let mut off_centre = healthy();
        off_centre.joystick_xy = (0.0, 0.8);
        for _ in 0..1000 {
            let (a, _) = s.step(&off_centre, DT);
            assert_eq!(a, Action::Disable, "never drives before the stick is centred");
        }
        assert_eq!(s.state(), SupervisorState::WaitNeutral);
        let (a, t) = s.step(&healthy(), DT);
        assert_eq!((a, s.state()), (Action::Hold, SupervisorState::Ready));
        assert_eq!(t.unwrap().from, SupervisorState::WaitNeutral);
        let (a, _) = s.step(&off_centre, DT);
        assert_eq!((a, s.state()), (Action::Drive, SupervisorState::Driving));
    }

    #[test]
    fn feedback_loss_disables_at_once_and_latches() {
        let mut s = ready();
        let mut i = healthy();
        i.feedback_age_s[1] = Some(0.0051);
        let (a, t) = s.step(&i, DT);
        assert_eq!((a, s.state(), s.fault()), (Action::Disable, SupervisorState::Fault, FaultCode::FeedbackTimeout));
        assert_eq!(t.unwrap().cause, FaultCode::FeedbackTimeout);
        // Latched: feedback back is not enough.
        assert_eq!(s.step(&healthy(), DT).0, Action::Disable);
        assert_eq!(s.state(), SupervisorState::Fault);
        // Reset only at neutral.
        let mut off = healthy();
        off.joystick_xy = (0.5, 0.0);
        off.reset_request = true;
        s.step(&off, DT);
        assert_eq!(s.state(), SupervisorState::Fault, "reset refused off neutral");
        let mut r = healthy();
        r.reset_button = true;
        s.step(&r, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral);
        s.step(&healthy(), DT);
        assert_eq!(s.state(), SupervisorState::Ready);
    }

    #[test]
    fn feedback_lost_before_enabling_waits_for_the_drives_again() {
        let mut s = Supervisor::new(SupervisorConfig::default());
        let mut off = healthy();
        off.joystick_xy = (0.0, 0.5);
        s.step(&off, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral);
        off.feedback_age_s[0] = Some(0.010);
        let (a, t) = s.step(&off, DT);
        assert_eq!((a, s.state()), (Action::Disable, SupervisorState::Init));
        assert_eq!(t.unwrap().cause, FaultCode::FeedbackTimeout);
        s.step(&healthy(), DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral, "not latched");
    }

    #[test]
    fn joystick_loss_is_a_controlled_stop_then_wait_neutral() {
        let (mut s, mut i) = driving();
        i.joystick_age_s = Some(0.1001);
        let (a, _) = s.step(&i, DT);
        assert_eq!((a, s.state(), s.fault()), (Action::Stop, SupervisorState::Stopping, FaultCode::JoystickTimeout));
        i.references_at_rest = true;
        i.max_abs_speed_rad_s = 0.01;
        let (a, _) = s.step(&i, DT);
        assert_eq!((a, s.state()), (Action::Disable, SupervisorState::WaitNeutral));
    }

    #[test]
    fn the_stop_switch_stops_and_holds_until_closed_and_an_input_keeps_its_own_timeout() {
        let (mut s, mut i) = driving();
        i.stop_switch_open = true;
        let (a, _) = s.step(&i, DT);
        assert_eq!((a, s.state(), s.fault()), (Action::Stop, SupervisorState::Stopping, FaultCode::StopSwitch));
        i.references_at_rest = true;
        i.max_abs_speed_rad_s = 0.01;
        i.joystick_xy = (0.0, 0.0);
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral);
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral, "not while it reads open");
        i.stop_switch_open = false;
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::Ready);
        // An alternative input's own silence bound, not the joystick's.
        let (mut s, mut i) = driving();
        i.input_timeout_ms = Some(250.0);
        i.joystick_age_s = Some(0.2);
        assert_eq!(s.step(&i, DT).0, Action::Drive);
        i.joystick_age_s = Some(0.2501);
        let (a, _) = s.step(&i, DT);
        assert_eq!((a, s.fault()), (Action::Stop, FaultCode::JoystickTimeout));
    }

    #[test]
    fn emergency_stop_stops_then_latches() {
        let mut s = ready();
        let mut i = healthy();
        i.emergency_stop = true;
        i.references_at_rest = false;
        assert_eq!(s.step(&i, DT).0, Action::Stop);
        i.emergency_stop = false;
        i.references_at_rest = true;
        s.step(&i, DT);
        assert_eq!((s.state(), s.fault()), (SupervisorState::Fault, FaultCode::EmergencyStop));
        let mut r = healthy();
        r.reset_request = true;
        s.step(&r, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral);
    }

    #[test]
    fn e2e_errors_fault_beyond_the_rate() {
        let mut s = ready();
        let mut i = healthy();
        // 10 errors/s is within the 20/s leak: never faults.
        for n in 0..5000 {
            i.rejected_frames = (n % 100 == 0) as u32;
            s.step(&i, DT);
        }
        assert_eq!(s.state(), SupervisorState::Ready);
        // A burst of 11 faults.
        i.rejected_frames = 11;
        s.step(&i, DT);
        assert_eq!((s.state(), s.fault()), (SupervisorState::Fault, FaultCode::E2eErrors));
    }

    #[test]
    fn other_faults() {
        type Case = (fn(&mut SupervisorInput), FaultCode);
        let cases: [Case; 9] = [
            (|i| i.residual_v = f64::NAN, FaultCode::Implausible),
            (|i| i.feedback_rate_error = f64::NAN, FaultCode::Implausible),
            (|i| i.drive_fault = Some(FaultCode::UnderVoltage), FaultCode::UnderVoltage),
            (|i| i.bus_off = true, FaultCode::BusOff),
            (|i| i.error_passive = true, FaultCode::ErrorPassive),
            (|i| i.overrun_streak = 10, FaultCode::Overruns),
            (|i| i.residual_v = 7.0, FaultCode::Implausible),
            (|i| i.feedback_rate_error = 0.25, FaultCode::Implausible),
            (|i| i.controller_invalid = true, FaultCode::Internal),
        ];
        for (f, code) in cases {
            let mut s = ready();
            let mut i = healthy();
            f(&mut i);
            assert_eq!(s.step(&i, DT).0, Action::Disable);
            assert_eq!(s.fault(), code);
            assert_eq!(s.fault_counts[code.code() as usize], 1);
        }
        // Over-current must persist for over_current_ms.
        let mut s = ready();
        let mut i = healthy();
        i.max_abs_current_a = 25.0;
        for _ in 0..49 {
            s.step(&i, DT);
        }
        assert_eq!(s.state(), SupervisorState::Ready);
        s.step(&i, DT);
        assert_eq!(s.fault(), FaultCode::OverCurrent);
    }

    /// Issue 15, drive inhibit: at rest the chair does not drive and the
    /// state says why; set while driving, a controlled stop, then Inhibited;
    /// cleared, it waits for neutral again. A stop pressed while inhibited
    /// latches; a shutdown while inhibited exits at once.
    #[test]
    fn an_inhibit_stops_in_a_controlled_way_and_holds_off_driving() {
        let (mut s, mut i) = driving();
        i.inhibit = true;
        let (a, t) = s.step(&i, DT);
        assert_eq!((a, s.state(), s.fault()), (Action::Stop, SupervisorState::Stopping, FaultCode::Inhibited));
        assert_eq!(t.unwrap().cause, FaultCode::Inhibited);
        // Still braking while the chair moves, whatever the stick says.
        for _ in 0..100 {
            assert_eq!(s.step(&i, DT).0, Action::Stop);
        }
        i.references_at_rest = true;
        i.max_abs_speed_rad_s = 0.01;
        let (a, _) = s.step(&i, DT);
        assert_eq!((a, s.state(), s.fault()), (Action::Disable, SupervisorState::Inhibited, FaultCode::Inhibited));
        // The stick full forward while inhibited: nothing.
        for _ in 0..1000 {
            assert_eq!(s.step(&i, DT).0, Action::Disable);
        }
        assert!(s.at_standstill());
        // Cleared with the stick still forward: WaitNeutral, not Driving.
        i.inhibit = false;
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral);
        assert_eq!(s.step(&i, DT).0, Action::Disable);
        s.step(&healthy(), DT);
        assert_eq!(s.state(), SupervisorState::Ready);
        // Set at rest in WaitNeutral: straight to Inhibited.
        let mut s = Supervisor::new(SupervisorConfig::default());
        let mut i = healthy();
        i.inhibit = true;
        s.step(&i, DT);
        s.step(&i, DT);
        assert_eq!(s.state(), SupervisorState::Inhibited);
        let mut e = i;
        e.emergency_stop = true;
        s.step(&e, DT);
        assert_eq!((s.state(), s.fault()), (SupervisorState::Fault, FaultCode::EmergencyStop));
        let mut s2 = Supervisor::new(SupervisorConfig::default());
        s2.step(&i, DT);
        s2.step(&i, DT);
        let mut off = i;
        off.shutdown = true;
        assert_eq!(s2.step(&off, DT).0, Action::Exit);
    }

    /// Issue 15, battery: critical while driving is a controlled stop, then
    /// the BatteryLow fault, which a reset clears only once the battery is
    /// back above its threshold; critical at rest refuses Ready.
    #[test]
    fn a_critical_battery_stops_then_latches_until_it_recovers() {
        let (mut s, mut i) = driving();
        i.battery_critical = true;
        let (a, _) = s.step(&i, DT);
        assert_eq!((a, s.state(), s.fault()), (Action::Stop, SupervisorState::Stopping, FaultCode::BatteryLow));
        i.references_at_rest = true;
        s.step(&i, DT);
        assert_eq!((s.state(), s.fault()), (SupervisorState::Fault, FaultCode::BatteryLow));
        let mut r = healthy();
        r.battery_critical = true;
        r.reset_request = true;
        s.step(&r, DT);
        assert_eq!(s.state(), SupervisorState::Fault, "no reset while still critical");
        r.battery_critical = false;
        s.step(&r, DT);
        assert_eq!(s.state(), SupervisorState::WaitNeutral);
        r.reset_request = false;
        r.battery_critical = true;
        s.step(&r, DT);
        assert_eq!((s.state(), s.fault()), (SupervisorState::Fault, FaultCode::BatteryLow), "critical at rest: no Ready");
    }

    #[test]
    fn shutdown_stops_then_exits() {
        let mut s = ready();
        let mut i = healthy();
        i.shutdown = true;
        i.references_at_rest = false;
        assert_eq!(s.step(&i, DT).0, Action::Stop);
        i.references_at_rest = true;
        assert_eq!(s.step(&i, DT).0, Action::Exit);
        assert_eq!(s.step(&i, DT).0, Action::Exit);
    }
}
