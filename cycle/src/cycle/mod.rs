//! The scan cycle, stage by stage, once per period:
//!
//! 1. the input stage ([`input`]): drain the bus into the input image,
//!    each stream's alive counter checked by its named checker, the
//!    encoders into the speed estimators;
//! 2. the drive logic ([`drive`]): the measurement, the armature residual,
//!    the battery and the inhibit inputs, the supervisor, the profile
//!    switch, the brakes, and the command from this cycle's
//!    [`ControlSource`] (the joystick through the shaper and the law, or a
//!    commissioning test's voltages);
//! 3. the output stage ([`output`]): the VoltageCommand, then the periodic
//!    frames when due.
//!
//! Pure apart from the [`Bus`] it is handed: no clock (the caller passes
//! `now_s`), no allocation, no lock, no formatting. A second drive protocol
//! belongs behind the input and output stages; nothing in the drive logic
//! knows the wire.

mod config;
mod counters;
mod drive;
mod input;
mod output;

pub use crate::estimator::{RATE_WINDOW_SAMPLES, SpeedEstimator};
pub use config::CycleConfig;
pub use counters::Counters;
pub use input::InputImage;

use crate::autonomy::{Arbiter, Arbitration, AutonomyConfig};
use crate::battery::{BatteryConfig, BatteryMonitor, BatteryStatus};
use crate::inputs::InputsConfig;
use crate::profiles::ProfileSet;
use crate::seating::{Seat, SeatSense, SeatingConfig};
use crate::supervisor::{Action, Supervisor, SupervisorConfig, Transition};
use can_bus::Bus;
use can_proto::{FaultCode, InhibitFlags, SupervisorState};
use epw_control::{ClfConfig, Controller, Measurement, ReferenceShaper, ShaperLimits, WheelReference};
use epw_model::Params;
use input::InputStage;
use output::{OutputStage, Periods, Report};

/// Everything a scan cycle is set up from, at start ([`ScanCycle::new`])
/// and at a reload ([`ScanCycle::apply_at_standstill`]): one value, so the
/// service, the simulator, replay and commissioning make the same cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleSetup {
    /// `[cycle]` (its `controller` is the law; at a reload only the law
    /// changes: the period and the frames' grid stay).
    pub cycle: CycleConfig,
    /// What the cycle believes of the chair.
    pub params: Params,
    /// The drive profiles; the first is active at start.
    pub profiles: ProfileSet,
    /// The CLF's tuning.
    pub clf: ClfConfig,
    /// The supervisor's limits.
    pub supervisor: SupervisorConfig,
    /// The battery's thresholds.
    pub battery: BatteryConfig,
    /// Shared control with an autonomy (`[autonomy]`).
    pub autonomy: AutonomyConfig,
    /// The alternative inputs (`[inputs]`).
    pub inputs: InputsConfig,
    /// The seat (`[seating]`).
    pub seating: SeatingConfig,
    /// The drives' protocol (`[drives]`).
    pub drives: crate::cia402::DrivesConfig,
}

impl CycleSetup {
    /// `shaping` as the one profile and the default battery thresholds.
    pub fn new(cycle: CycleConfig, params: Params, shaping: ShaperLimits, clf: ClfConfig, supervisor: SupervisorConfig) -> CycleSetup {
        CycleSetup {
            cycle,
            params,
            profiles: ProfileSet::single(shaping),
            clf,
            supervisor,
            battery: BatteryConfig::default(),
            autonomy: AutonomyConfig::default(),
            inputs: InputsConfig::default(),
            seating: SeatingConfig::default(),
            drives: crate::cia402::DrivesConfig::default(),
        }
    }

    /// The same with these profiles.
    pub fn with_profiles(self, profiles: ProfileSet) -> CycleSetup {
        CycleSetup { profiles, ..self }
    }

    /// The same with these battery thresholds.
    pub fn with_battery(self, battery: BatteryConfig) -> CycleSetup {
        CycleSetup { battery, ..self }
    }

    /// The same with this `[autonomy]`.
    pub fn with_autonomy(self, autonomy: AutonomyConfig) -> CycleSetup {
        CycleSetup { autonomy, ..self }
    }

    /// The same with this `[inputs]`.
    pub fn with_inputs(self, inputs: InputsConfig) -> CycleSetup {
        CycleSetup { inputs, ..self }
    }

    /// The same with this `[seating]`.
    pub fn with_seating(self, seating: SeatingConfig) -> CycleSetup {
        CycleSetup { seating, ..self }
    }

    /// The same with this `[drives]`.
    pub fn with_drives(self, drives: crate::cia402::DrivesConfig) -> CycleSetup {
        CycleSetup { drives, ..self }
    }
}

/// Where this cycle's command comes from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ControlSource {
    /// The joystick through the shaper and the control law: in service.
    #[default]
    Joystick,
    /// A commissioning test's motor voltages `[R, L]` (`epw commission`),
    /// applied only while the supervisor holds the chair `Ready` (stick
    /// centred, no fault) with the brakes open; any fault, stop or
    /// deflection takes over as in service. The checks that compare the
    /// chair with the configured model are suspended (tracking, the
    /// armature residual, motion while holding: the test moves the wheels
    /// on purpose, and its parameters are what it is there to find); every
    /// other check stands.
    Test {
        /// The voltages, V (clamped to the battery, a non-finite one 0).
        voltage_v: [f64; 2],
    },
}

impl ControlSource {
    /// A test's voltages, or the joystick once the test has ended (`None`).
    pub fn from_test(voltage_v: Option<[f64; 2]>) -> ControlSource {
        voltage_v.map_or(ControlSource::Joystick, |voltage_v| ControlSource::Test { voltage_v })
    }

    /// The test's voltages, if this is a test.
    pub fn test_voltage_v(&self) -> Option<[f64; 2]> {
        match self {
            ControlSource::Test { voltage_v } => Some(*voltage_v),
            ControlSource::Joystick => None,
        }
    }

    /// Whether the chair is judged against its configured model this cycle
    /// (tracking, the armature residual, motion while holding).
    pub fn judged_against_model(&self) -> bool {
        *self == ControlSource::Joystick
    }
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
    /// The capability envelope at the measured slope.
    pub envelope: EnvelopeStatus,
    /// The windings' estimated temperatures `[R, L]`, °C (ambient where not
    /// modelled).
    pub winding_temp_c: [f64; 2],
    /// Each wheel's current limit for its winding's warmth, A (infinite:
    /// none).
    pub current_limit_a: [f64; 2],
    /// Who drives, and the collision monitor's scale.
    pub autonomy: Arbitration,
    /// The wheel odometry, in the odom frame.
    pub odometry: Odometry,
    /// The attendant's joystick drives.
    pub attendant_control: bool,
    /// What the active input asked this cycle.
    pub user_input: UserInput,
    /// The seat: what it allowed the drive, what it was let do.
    pub seat: SeatReport,
}

/// The seat this cycle (`crate::seating`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SeatReport {
    /// What the seat allowed the drive.
    pub sense: SeatSense,
    /// Each actuator's move `[tilt, recline, legs, lift]`.
    pub moves: [can_proto::SeatMove; 4],
}

/// What the user's active input asks this cycle (`crate::inputs`), as a
/// joystick's deflection, with what InputStatus reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UserInput {
    /// The input and its mode in the active profile.
    pub input: crate::inputs::ProfileInput,
    /// The deflection it is worth, `(x right, y forward)` in [-1, 1].
    pub xy: (f64, f64),
    /// When its newest frame came (`None`: never).
    pub heard_s: Option<f64>,
    /// Its silence bound, s.
    pub timeout_s: f64,
    /// The stop switch reads open (where configured).
    pub stop_switch_open: bool,
    /// The latched direction.
    pub latched: can_proto::Direction,
    /// Scanning's offer.
    pub scan_offer: can_proto::Direction,
    /// The head array drives in reverse.
    pub head_reverse: bool,
}

impl Default for UserInput {
    fn default() -> Self {
        UserInput {
            input: crate::inputs::ProfileInput::default(),
            xy: (0.0, 0.0),
            heard_s: None,
            timeout_s: 0.1,
            stop_switch_open: false,
            latched: can_proto::Direction::None,
            scan_offer: can_proto::Direction::None,
            head_reverse: false,
        }
    }
}

/// The alternative inputs' state between cycles.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct InputState {
    debounced: crate::inputs::Debounced,
    drive: crate::inputs::DirectionDrive,
    head: crate::inputs::HeadArray,
    /// The newest frame's time (the debounce steps once per frame).
    last_frame_s: Option<f64>,
    /// The kind the state belongs to (a profile change starts afresh).
    kind: Option<can_proto::InputKind>,
}

/// The wheel odometry: the pose in the odom frame (where the cycle
/// started, x forward) and the body velocity, integrated every cycle from
/// the estimated wheel speeds (Eq. 21's forward kinematics, midpoint
/// heading).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Odometry {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Heading, rad (not wrapped).
    pub heading_rad: f64,
    /// Forward speed, m/s.
    pub linear_m_s: f64,
    /// Yaw rate, counter-clockwise positive, rad/s.
    pub yaw_rate_rad_s: f64,
}

impl Odometry {
    /// One step of `dt` s at the wheel speeds `[R, L]`.
    pub fn advance(&mut self, omega_rad_s: [f64; 2], wheel_radius_m: f64, track_width_m: f64, dt: f64) {
        let v = 0.5 * wheel_radius_m * (omega_rad_s[0] + omega_rad_s[1]);
        let w = wheel_radius_m / track_width_m * (omega_rad_s[0] - omega_rad_s[1]);
        if !(v.is_finite() && w.is_finite() && dt.is_finite()) {
            return;
        }
        let mid = self.heading_rad + 0.5 * w * dt;
        self.x_m += v * mid.cos() * dt;
        self.y_m += v * mid.sin() * dt;
        self.heading_rad += w * dt;
        self.linear_m_s = v;
        self.yaw_rate_rad_s = w;
    }
}

/// The capability envelope at the measured slope, as the cycle applies it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvelopeStatus {
    /// The shaper's caps on the linear speed `[forward, reverse]`, m/s
    /// (infinite: none).
    pub speed_cap_m_s: [f64; 2],
    /// The shaper's cap on the linear acceleration (dynamic stability),
    /// m/s² (infinite: none).
    pub accel_cap_m_s2: f64,
    /// The slope is beyond what the chair can climb at a crawl.
    pub beyond: bool,
}

impl Default for EnvelopeStatus {
    fn default() -> Self {
        EnvelopeStatus { speed_cap_m_s: [f64::INFINITY; 2], accel_cap_m_s2: f64::INFINITY, beyond: false }
    }
}

/// Below this top speed uphill the slope is beyond the envelope, m/s.
pub const CRAWL_M_S: f64 = 0.05;

/// The least linear acceleration the stability cap leaves, m/s².
pub const MIN_ACCEL_M_S2: f64 = 0.05;

/// The position hold's deadband on a wheel's travel, rad (0.4 mm at Table
/// 1's rim): a chair that holds by itself is left alone.
pub const HOLD_DEADBAND_RAD: f64 = 0.002;

/// The scan cycle's state: the three stages and the drive logic between
/// them.
pub struct ScanCycle {
    cfg: CycleConfig,
    params: Params,
    counters: Counters,
    /// Stage 1.
    input: InputStage,
    /// Stage 2, the drive logic.
    supervisor: Supervisor,
    shaper: ReferenceShaper,
    controller: Controller,
    brake: crate::brake::BrakeSequencer,
    battery: BatteryMonitor,
    battery_status: BatteryStatus,
    profiles: ProfileSet,
    active_profile: usize,
    profile_request: Option<usize>,
    last_profile_button: bool,
    inhibit_flags: InhibitFlags,
    envelope: EnvelopeStatus,
    /// The windings' estimated temperatures, the factor on Ra they make and
    /// each wheel's current limit (infinite: none).
    windings: epw_model::thermal::Windings,
    ra_scale: [f64; 2],
    /// Each wheel's online fit of the armature equation, the plausibility
    /// check's reference.
    armature: [crate::armature::ArmatureFit; 2],
    /// The last command was held within the supply it meets.
    supply_limited: bool,
    /// Each armature fit's first credible resistance factor, taken as the
    /// winding at ambient (where `[params]` does not model the windings).
    armature_cold: [Option<f64>; 2],
    current_limit_a: [f64; 2],
    source: ControlSource,
    residual_v: f64,
    last_current_a: [f64; 2],
    /// The wheel speeds measured in the last cycle `[R, L]`, rad/s.
    last_omega_rad_s: [f64; 2],
    last_controller_invalid: bool,
    /// The last command was held at a warm winding's current limit.
    current_limited: bool,
    /// The motors alone hold the chair at rest (the standstill travel's
    /// condition), and the position hold's integral `[R, L]`, rad·s.
    holding_at_rest: bool,
    hold_travel_rad: [f64; 2],
    hold_integral_rad_s: [f64; 2],
    last_now_s: Option<f64>,
    last_action: Action,
    /// Shared control: `[autonomy]`, the arbiter and its last decision.
    autonomy_cfg: AutonomyConfig,
    arbiter: Arbiter,
    arbitration: Arbitration,
    odometry: Odometry,
    /// Attendant control: the attendant's joystick drives; its button's
    /// last state; a request from the socket.
    attendant_control: bool,
    last_control_button: bool,
    control_request: Option<bool>,
    /// The alternative inputs: `[inputs]`, their state, this cycle's
    /// demand.
    inputs_cfg: InputsConfig,
    input_state: InputState,
    user_input: UserInput,
    /// The seat: `[seating]` and its state.
    seating_cfg: SeatingConfig,
    seat: Seat,
    /// Since when the chair has been still and parked on its brakes.
    parked_since_s: Option<f64>,
    /// Stage 3.
    output: OutputStage,
    /// The CiA 402 drives' master, where `[drives] protocol = "cia402"`
    /// (else the native contract: the input and output stages' own).
    cia402: Option<Box<Cia402Drives>>,
}

/// The CiA 402 side of the drive interface: the master and its outbox.
struct Cia402Drives {
    master: crate::cia402::Cia402Master,
    out: crate::cia402::Outbox,
}

impl ScanCycle {
    /// A cycle in `Init` (everything allocated here, none later), its first
    /// profile active.
    pub fn new(setup: &CycleSetup) -> ScanCycle {
        let CycleSetup { cycle: cfg, params, profiles, clf, supervisor, battery, autonomy, inputs, seating, drives } = *setup;
        let shaping = profiles.get(0).copied().unwrap_or_default();
        ScanCycle {
            cfg,
            params,
            counters: Counters::default(),
            input: InputStage::new(SpeedEstimator::new(cfg.counts_per_rev, cfg.speed_filter_bandwidth_rad_s, cfg.feedback_period_s())),
            supervisor: Supervisor::new(supervisor),
            shaper: ReferenceShaper::new(shaping, params.wheel_radius_m, params.track_width_m),
            controller: Controller::new(cfg.controller, &params, clf),
            brake: crate::brake::BrakeSequencer::new(cfg.brake_timing()),
            battery: BatteryMonitor::new(battery, params.battery_v),
            battery_status: BatteryStatus::unknown(params.battery_v),
            profiles,
            active_profile: 0,
            profile_request: None,
            last_profile_button: false,
            inhibit_flags: InhibitFlags::default(),
            envelope: EnvelopeStatus::default(),
            windings: epw_model::thermal::Windings::at_ambient(&params),
            ra_scale: [1.0; 2],
            armature: Default::default(),
            supply_limited: false,
            armature_cold: [None; 2],
            current_limit_a: [f64::INFINITY; 2],
            source: ControlSource::Joystick,
            residual_v: 0.0,
            last_current_a: [0.0; 2],
            last_omega_rad_s: [0.0; 2],
            last_controller_invalid: false,
            current_limited: false,
            holding_at_rest: false,
            hold_travel_rad: [0.0; 2],
            hold_integral_rad_s: [0.0; 2],
            last_now_s: None,
            last_action: Action::Disable,
            autonomy_cfg: autonomy,
            arbiter: Arbiter::default(),
            arbitration: Arbitration::default(),
            odometry: Odometry::default(),
            attendant_control: false,
            last_control_button: false,
            control_request: None,
            inputs_cfg: inputs,
            input_state: InputState::default(),
            user_input: UserInput::default(),
            seating_cfg: seating,
            seat: Seat::default(),
            parked_since_s: None,
            output: OutputStage::default(),
            cia402: (drives.protocol == crate::cia402::DriveProtocol::Cia402).then(|| {
                Box::new(Cia402Drives {
                    master: crate::cia402::Cia402Master::new(drives.master_config_at(cfg.period_s())),
                    out: Default::default(),
                })
            }),
        }
    }

    /// The CiA 402 drives' master, where `[drives] protocol = "cia402"`.
    pub fn cia402_master(&self) -> Option<&crate::cia402::Cia402Master> {
        self.cia402.as_deref().map(|c| &c.master)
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

    /// Switches the command's source from the next cycle on: a
    /// commissioning test's voltages, or back to the joystick. When a test
    /// ends, the reference starts from the measured speed, so the chair is
    /// brought to rest within the shaper's limits.
    pub fn set_source(&mut self, source: ControlSource) {
        let source = match source {
            ControlSource::Test { voltage_v } => ControlSource::Test {
                voltage_v: voltage_v.map(|x| if x.is_finite() { x.clamp(-self.params.battery_v, self.params.battery_v) } else { 0.0 }),
            },
            ControlSource::Joystick => ControlSource::Joystick,
        };
        if !self.source.judged_against_model() && source.judged_against_model() {
            let m = self.last_omega_rad_s;
            let r = self.params.wheel_radius_m;
            self.shaper.restart_from_measured(0.5 * r * (m[0] + m[1]), r / self.params.track_width_m * (m[0] - m[1]));
            self.controller.reset();
        }
        self.source = source;
    }

    /// This cycle's command source ([`ScanCycle::set_source`]).
    pub fn source(&self) -> ControlSource {
        self.source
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
        &self.input.image
    }

    /// The configuration.
    pub fn config(&self) -> &CycleConfig {
        &self.cfg
    }

    /// Replaces what is safe to change at standstill (the chair's
    /// parameters, the law, its tuning, the profiles, the supervisor's
    /// limits, the battery's thresholds) from `setup`. Returns false,
    /// changing nothing, when the chair is not at standstill. The active
    /// profile stays if the new list still has it by number.
    pub fn apply_at_standstill(&mut self, setup: &CycleSetup) -> bool {
        if !self.supervisor.at_standstill() || !self.shaper.at_rest() {
            return false;
        }
        // The armature fits are factors on Ra and k: new ones, new fits
        // (and the fitted temperature starts again from ambient).
        if (setup.params.ra_ohm, setup.params.k_nm_per_a) != (self.params.ra_ohm, self.params.k_nm_per_a) {
            self.armature = Default::default();
            self.armature_cold = [None; 2];
        }
        self.params = setup.params;
        self.cfg.controller = setup.cycle.controller;
        self.profiles = setup.profiles;
        if self.profiles.get(self.active_profile).is_none() {
            self.active_profile = 0;
        }
        self.use_shaping(self.profiles.get(self.active_profile).copied().unwrap_or_default());
        self.controller = Controller::new(setup.cycle.controller, &setup.params, setup.clf);
        self.supervisor.set_config(setup.supervisor);
        self.battery.set_config(setup.battery, setup.params.battery_v);
        self.autonomy_cfg = setup.autonomy;
        self.inputs_cfg = setup.inputs;
        self.input_state = InputState::default();
        if setup.seating != self.seating_cfg {
            self.seating_cfg = setup.seating;
            self.seat = Seat::default();
        }
        true
    }

    /// Asks to pass control to the attendant (`true`) or back to the user
    /// (from the status socket): applied in the next cycle at standstill
    /// with the receiving joystick heard and centred, else refused
    /// (`control_refused`).
    pub fn request_control(&mut self, attendant: bool) {
        self.control_request = Some(attendant);
    }

    /// The active profile's shaping limits.
    pub fn shaper_limits(&self) -> &ShaperLimits {
        self.shaper.limits()
    }

    /// What the user's active input asked in the last cycle.
    pub fn user_input(&self) -> &UserInput {
        &self.user_input
    }

    /// The seat in the last cycle (from the seat's own state).
    pub fn seat(&self) -> SeatReport {
        SeatReport { sense: self.seat.last_sense(), moves: self.seat.moves() }
    }

    /// Whether a seat module is fitted (`[seating] enabled`).
    pub fn seating_enabled(&self) -> bool {
        self.seating_cfg.enabled
    }

    /// Whether the attendant's joystick drives.
    pub fn attendant_control(&self) -> bool {
        self.attendant_control
    }

    /// The wheel odometry so far.
    pub fn odometry(&self) -> &Odometry {
        &self.odometry
    }

    /// Who drives, as the last cycle decided.
    pub fn arbitration(&self) -> &Arbitration {
        &self.arbitration
    }

    /// After the loop has ended: the zero command with Enable off, retried
    /// while the transmit queue is full (up to `tries` times, `wait` between),
    /// so the drive boards hear it even from a congested bus. Returns whether
    /// it went out. Not for the real-time loop (it may sleep).
    pub fn send_final_zero(&mut self, bus: &mut impl Bus, tries: u32, wait: std::time::Duration) -> bool {
        if let Some(c) = &self.cia402 {
            let frames = c.master.disable_frames();
            return frames.iter().all(|f| output::send_with_retries(bus, f, tries, wait, &mut self.counters));
        }
        self.output.final_zero(bus, tries, wait, &mut self.counters)
    }

    /// The output stage with CiA 402 drives: the drive logic's command is a
    /// voltage (its guards are in volts: the supply, a warm winding's
    /// current, the slew, the brakes' hand-over); each drive gets the
    /// torque that voltage makes in its armature, `τ = k/Ra (u − k ω −
    /// La di/dt)`, which for the CLF is Eq. 26's torque form exactly
    /// (docs/model.md). Enable with the brakes released walks a drive to
    /// Operation enabled; an E-stop is a quick stop in this cycle.
    fn command_cia402(&mut self, bus: &mut impl Bus, now_s: f64, d: &Decision) {
        let p = &self.params;
        let didt = self.controller.current_derivative_a_s();
        let mut torque_nm = [0.0; 2];
        for w in 0..2 {
            let ra = p.ra_ohm * self.ra_scale[w];
            let emf = p.k_nm_per_a * d.measurement.omega_rad_s[w];
            torque_nm[w] = p.k_nm_per_a / ra * (d.voltage_v[w] - emf - p.la_h * didt[w]);
        }
        let cmd = crate::cia402::MasterCommand {
            enable: d.enable && d.release_brake,
            quick_stop: self.input.image.emergency_stop,
            // The reset cleared the master's faults before the supervisor
            // looked (`reset_cia402_faults`).
            fault_reset: false,
            torque_nm: if d.enable { torque_nm } else { [0.0; 2] },
        };
        let Some(c) = self.cia402.as_deref_mut() else { return };
        c.master.step(now_s, &cmd, &mut c.out);
        for f in c.out.frames() {
            output::send_frame(bus, f, &mut self.counters);
        }
        self.output.record_command(d.voltage_v, d.enable);
    }

    /// One scan cycle at time `now_s` (monotonic, s): the input stage, the
    /// drive logic, the output stage.
    pub fn step(&mut self, bus: &mut impl Bus, now_s: f64, timing: TimingInput) -> CycleOutput {
        let dt = self.elapsed(now_s);
        self.counters.cycles += 1;
        let master = self.cia402.as_deref_mut().map(|c| &mut c.master);
        let rejected = self.input.drain(bus, now_s, timing.deadline_wall_ns, self.cfg.max_frames_per_cycle, &mut self.counters, master);
        let d = self.drive(now_s, dt, rejected, timing);
        if self.cia402.is_some() {
            self.command_cia402(bus, now_s, &d);
        } else {
            self.output.command(bus, d.voltage_v, d.enable, d.release_brake, &mut self.counters);
        }
        let (state, fault) = (self.supervisor.state(), self.supervisor.fault());
        let periods = Periods {
            status_ms: self.cfg.status_period_ms,
            reference_ms: self.cfg.reference_period_ms,
            odometry_ms: self.cfg.odometry_period_ms,
            heartbeat_ms: self.cfg.heartbeat_period_ms,
            cycle_s: self.cfg.period_s(),
        };
        let report = Report {
            reference: &d.reference,
            state,
            fault,
            worst_latency_us: timing.worst_latency_us,
            overruns_since_status: timing.overruns_since_status,
            profile: self.active_profile,
            battery: &self.battery_status,
            inhibit: self.inhibit_flags,
            beyond_envelope: self.envelope.beyond,
            autonomy_engaged: self.arbitration.engaged,
            attendant_control: self.attendant_control,
            odometry: &self.odometry,
            user_input: self.profiles.any_alternative_input().then_some(&self.user_input),
        };
        let status_sent = self.output.periodic(bus, now_s, periods, report, &mut self.counters);
        if self.seating_cfg.enabled {
            self.output.seat(bus, now_s, d.seat_moves, periods.cycle_s, &mut self.counters);
        }
        CycleOutput {
            action: d.action,
            state,
            fault,
            transition: d.transition,
            voltage_v: d.voltage_v,
            enable: d.enable,
            release_brake: d.release_brake,
            reference: d.reference,
            measurement: d.measurement,
            status_sent,
            battery: self.battery_status,
            inhibit: self.inhibit_flags,
            profile: self.active_profile,
            envelope: self.envelope,
            winding_temp_c: self.windings.temp_c,
            current_limit_a: self.current_limit_a,
            autonomy: self.arbitration,
            odometry: self.odometry,
            attendant_control: self.attendant_control,
            user_input: self.user_input,
            seat: self.seat(),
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

    /// A fresh shaper (at rest) with these limits for the chair's geometry,
    /// keeping the battery's speed scale.
    fn use_shaping(&mut self, limits: ShaperLimits) {
        let scale = self.shaper.speed_scale();
        self.shaper = ReferenceShaper::new(limits, self.params.wheel_radius_m, self.params.track_width_m);
        self.shaper.set_speed_scale(scale);
    }
}

/// What the drive logic decided this cycle, for the output stage.
struct Decision {
    action: Action,
    transition: Option<Transition>,
    reference: WheelReference,
    measurement: Measurement,
    voltage_v: [f64; 2],
    enable: bool,
    release_brake: bool,
    seat_moves: [can_proto::SeatMove; 4],
}
