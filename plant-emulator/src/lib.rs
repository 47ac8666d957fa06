//! epw-plant: the wheelchair's devices on a CAN bus, so the whole loop runs
//! without hardware. Two drive boards (each with its own watchdog), the
//! chassis through the `epw-model` plant, the joystick module and the tilt
//! sensor following a scenario, test telemetry, and fault injection.
//!
//! [`Emulator::step`] is one period of pure code over a [`Bus`]; the binary
//! paces it on absolute deadlines, the tests call it in lockstep. It uses the
//! model and the bus contract, never the daemon's code.

pub mod config;
pub mod rng;
pub mod scenario;

pub use config::{Fault, FaultKind, InhibitInputs, PlantConfig, PlantOverrides, Target};
pub use scenario::Scenario;

use can_bus::{Bus, Received};
use can_proto::defs::{self, Node};
use can_proto::e2e::AliveCounter;
use can_proto::{
    AliveChecker, CounterCheck, DaemonStatus, DriveFlags, DriveInhibit, DriveReference, DriveSupply, EmergencyStop, Frame, Heartbeat,
    Inclinometer, Joystick, MotorFeedback, NmtState, PlantTruth, Side, StopReason, VoltageCommand,
};
use epw_model::scenario::Scenario as Timeline;
use epw_model::trace::Row;
use epw_model::{Ground, JoystickPosition, L, Params, Plant, PlantInput, R};
use serde::{Deserialize, Serialize};

/// One drive board's state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct DriveBoard {
    /// When the last valid command arrived, s (emulator time).
    pub last_valid_s: Option<f64>,
    /// The voltage it applies, V.
    pub voltage_v: f64,
    /// Its bridge is enabled.
    pub enabled: bool,
    /// Its watchdog has tripped.
    pub watchdog_tripped: bool,
    /// The last valid command asked to let the brake go (with Enable).
    pub release_brake: bool,
    /// Its parking brake holds: it engages `brake_engage_ms` after the
    /// bridge switches off or `ReleaseBrake` goes, and lets go
    /// `brake_release_ms` after both are on.
    pub brake_applied: bool,
    /// When the brake began to change towards the bridge's state, s.
    pub brake_change_since_s: Option<f64>,
}

/// What the emulator has counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct PlantCounters {
    /// Periods run.
    pub steps: u64,
    /// Frames received.
    pub frames_rx: u64,
    /// Valid VoltageCommands applied (per drive: both see each frame).
    pub commands_applied: u64,
    /// VoltageCommands rejected: CRC, length, range.
    pub commands_rejected: u64,
    /// VoltageCommands with a repeated or jumping counter (not applied).
    pub commands_out_of_sequence: u64,
    /// Other frames ignored.
    pub ignored: u64,
    /// Frames sent.
    pub frames_tx: u64,
    /// Sends refused (queue full or error).
    pub tx_errors: u64,
    /// Watchdog trips (both drives).
    pub watchdog_trips: u64,
    /// DriveReference frames refused (CRC, length, range).
    pub references_rejected: u64,
}

/// A command from outside (the control socket, the console, tests).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum PlantCommand {
    /// Reply with the state only.
    Status,
    /// Hold the joystick here (overrides the scenario).
    Joystick {
        /// Right deflection in [-1, 1].
        x: f64,
        /// Forward deflection in [-1, 1].
        y: f64,
    },
    /// Give the joystick back to the scenario timeline.
    JoystickScenario,
    /// Press the joystick's reset button for a while.
    ResetButton {
        /// How long, ms.
        #[serde(default = "default_press_ms")]
        duration_ms: f64,
    },
    /// Change the ground from now on.
    Slope {
        /// Slope, degrees, in (-90, 90).
        deg: f64,
        /// Uphill direction in the plane, degrees.
        #[serde(default)]
        uphill_direction_deg: f64,
    },
    /// A load torque on one motor from now.
    Disturb {
        /// `R` or `L`.
        motor: epw_model::scenario::Motor,
        /// Torque, N·m, positive opposing forward rotation.
        torque_nm: f64,
        /// How long, s.
        duration_s: f64,
        /// When it starts, emulator time in s; now when absent.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        start_s: Option<f64>,
    },
    /// Inject a fault from now.
    Fault {
        /// What.
        fault: FaultKind,
        /// How long, s.
        duration_s: f64,
    },
    /// Set the drive inhibit inputs (they stay until set again).
    Inhibit(InhibitInputs),
    /// Press the joystick's profile button for a while (the daemon moves
    /// to the next drive profile if the chair is at rest).
    ProfileButton {
        /// How long, ms.
        #[serde(default = "default_press_ms")]
        duration_ms: f64,
    },
    /// Set the battery's state of charge now, 0-1.
    Battery {
        /// The state of charge.
        state_of_charge: f64,
    },
    /// End every runtime fault and disturbance.
    Clear,
}

fn default_press_ms() -> f64 {
    200.0
}

impl PlantCommand {
    /// The command's own values, checked with the rules every receiver
    /// applies (the emulator, the console's simulation, the console before
    /// it sends anything). What depends on the time is checked where the
    /// time is known ([`disturbance_start`]).
    pub fn check(&self) -> Result<(), CommandError> {
        match *self {
            PlantCommand::Joystick { x, y }
                if !(x.is_finite() && y.is_finite() && (-1.0..=1.0).contains(&x) && (-1.0..=1.0).contains(&y)) =>
            {
                Err(format!("joystick x and y must be in [-1, 1] (got {x}, {y})"))
            }
            PlantCommand::ResetButton { duration_ms } | PlantCommand::ProfileButton { duration_ms }
                if !(duration_ms.is_finite() && duration_ms > 0.0 && duration_ms <= 10_000.0) =>
            {
                Err(format!("duration_ms must be in (0, 10000] (got {duration_ms})"))
            }
            PlantCommand::Battery { state_of_charge } if !(state_of_charge.is_finite() && (0.0..=1.0).contains(&state_of_charge)) => {
                Err(format!("state_of_charge must be in [0, 1] (got {state_of_charge})"))
            }
            PlantCommand::Slope { deg, uphill_direction_deg }
                if !(deg.is_finite() && deg.abs() < 90.0 && uphill_direction_deg.is_finite()) =>
            {
                Err(format!("slope must be strictly between -90 and 90 degrees (got {deg})"))
            }
            PlantCommand::Disturb { torque_nm, duration_s, .. } => {
                if !(torque_nm.is_finite() && torque_nm.abs() <= 200.0) {
                    Err(format!("the torque must be within ±200 N·m (got {torque_nm})"))
                } else if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= 3600.0) {
                    Err(format!("the duration must be in (0, 3600] s (got {duration_s})"))
                } else {
                    Ok(())
                }
            }
            PlantCommand::Fault { duration_s, .. } if !(duration_s.is_finite() && duration_s > 0.0) => {
                Err(format!("duration_s must be positive (got {duration_s})"))
            }
            PlantCommand::Fault { fault: FaultKind::Flood { rate_hz }, .. }
                if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 20_000.0) =>
            {
                Err(format!("rate_hz must be in (0, 20000] (got {rate_hz})"))
            }
            _ => Ok(()),
        }
    }
}

/// When a disturbance asked to start at `start_s` (now when `None`) starts,
/// the time being `now_s`: now or later, never in the past.
pub fn disturbance_start(start_s: Option<f64>, now_s: f64) -> Result<f64, CommandError> {
    let start = start_s.unwrap_or(now_s);
    if !(start.is_finite() && start >= now_s - 1e-9) {
        return Err(format!("start_s must be now or later (got {start} s, the time is {now_s:.3} s)"));
    }
    Ok(start.max(now_s))
}

/// Why a command was refused.
pub type CommandError = String;

/// What the emulator looks like now (for replies and the console).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlantStatus {
    /// Emulator time, s.
    pub t_s: f64,
    /// The trace row of the last period.
    pub speed_rad_s: [f64; 2],
    /// Applied voltage `[R, L]`, V.
    pub voltage_v: [f64; 2],
    /// Armature current `[R, L]`, A.
    pub current_a: [f64; 2],
    /// World position, m.
    pub pos_m: [f64; 3],
    /// Heading, rad.
    pub heading_rad: f64,
    /// The joystick as sent.
    pub joystick_xy: [f64; 2],
    /// Slope, degrees.
    pub slope_deg: f64,
    /// Drive boards `[R, L]`.
    pub drives: [DriveBoard; 2],
    /// The daemon's last status: state and fault codes.
    pub daemon_state: Option<(u8, u8)>,
    /// The daemon's last status: the active profile's number.
    pub daemon_profile: Option<u8>,
    /// The battery voltage at the bridges, V.
    pub battery_v: f64,
    /// The battery's state of charge, 0-1.
    pub state_of_charge: f64,
    /// The inhibit inputs sent.
    pub inhibit: InhibitInputs,
    /// Counters.
    pub counters: PlantCounters,
    /// Runtime faults active.
    pub faults_active: usize,
}

const MAX_RUNTIME: usize = 16;
/// A DriveReference older than this is not shown as the reference, s.
pub const REFERENCE_STALE_S: f64 = 0.1;
const FLOOD_ID: u16 = 0x555;

/// The emulator.
pub struct Emulator {
    cfg: PlantConfig,
    plant: Plant,
    scenario: Option<Timeline>,
    scenario_faults: Vec<Fault>,
    runtime_faults: [Option<Fault>; MAX_RUNTIME],
    runtime_disturbances: [Option<epw_model::scenario::Disturbance>; MAX_RUNTIME],
    drives: [DriveBoard; 2],
    checkers: [AliveChecker; 2],
    counters: PlantCounters,
    step_index: u64,
    next_joystick_s: f64,
    next_inclinometer_s: f64,
    next_truth_s: f64,
    next_heartbeat_s: f64,
    /// Heartbeats still to send in this round (one per period).
    heartbeats_left: usize,
    next_estop_s: f64,
    flood_credit: f64,
    tx: [AliveCounter; 8],
    last_tx: [u8; 8],
    next_supply_s: f64,
    next_inhibit_s: f64,
    /// The inhibit inputs the control socket set.
    inhibit: InhibitInputs,
    /// The inhibit inputs last sent.
    last_inhibit: InhibitInputs,
    profile_until_s: f64,
    /// The battery's state of charge, 0-1.
    soc: f64,
    joystick_override: Option<JoystickPosition>,
    joystick_cursor: usize,
    reset_until_s: f64,
    last_joystick: JoystickPosition,
    last_daemon_status: Option<DaemonStatus>,
    last_reference: Option<(f64, [f64; 2])>,
    rng: rng::SplitMix64,
    last_row: Row,
    /// MotorFeedback frames waiting for their delay: (due, frame).
    delayed: [Option<(f64, Frame)>; MAX_DELAYED],
    last_due_s: [f64; 2],
    external_disturbance_nm: [f64; 2],
}

/// Feedback frames in flight at once (100 ms of delay at 1 kHz, two drives).
const MAX_DELAYED: usize = 256;

const TX_FB_R: usize = 0;
const TX_FB_L: usize = 1;
const TX_JOY: usize = 2;
const TX_INC: usize = 3;
/// The nodes the emulator sends heartbeats for, in turn.
const HEARTBEAT_NODES: [Node; 5] = [Node::DriveR, Node::DriveL, Node::Joystick, Node::Inclinometer, Node::Plant];
const TX_ESTOP: usize = 4;
const TX_SUP_R: usize = 5;
const TX_SUP_L: usize = 6;
const TX_INH: usize = 7;

impl Emulator {
    /// An emulator with `params` on `ground`, with no scenario (joystick
    /// centred) unless one is given. Faults in the scenario must have been
    /// checked with [`config::faults_from_scenario`].
    pub fn new(cfg: PlantConfig, params: Params, ground: Ground, scenario: Option<Timeline>, scenario_faults: Vec<Fault>) -> Emulator {
        let ground = scenario.as_ref().map(|s| s.ground).unwrap_or(ground);
        // The world: the scenario's chair as it is, not as configured.
        let params = scenario.as_ref().map(|s| s.world).unwrap_or(params);
        let mut plant = Plant::new(params, ground, cfg.substeps);
        plant.set_on_blocks(cfg.on_blocks);
        Emulator {
            cfg,
            plant,
            scenario,
            scenario_faults,
            runtime_faults: [None; MAX_RUNTIME],
            runtime_disturbances: [None; MAX_RUNTIME],
            drives: [DriveBoard { brake_applied: true, ..DriveBoard::default() }; 2],
            checkers: [AliveChecker::default(); 2],
            counters: PlantCounters::default(),
            step_index: 0,
            next_joystick_s: 0.0,
            next_inclinometer_s: 0.0,
            next_truth_s: 0.0,
            next_heartbeat_s: 0.0,
            heartbeats_left: 0,
            next_estop_s: 0.0,
            flood_credit: 0.0,
            tx: [AliveCounter::default(); 8],
            last_tx: [0; 8],
            next_supply_s: 0.0,
            next_inhibit_s: 0.0,
            inhibit: InhibitInputs::default(),
            last_inhibit: InhibitInputs::default(),
            profile_until_s: f64::NEG_INFINITY,
            soc: cfg.battery_state_of_charge,
            joystick_override: None,
            joystick_cursor: 0,
            reset_until_s: f64::NEG_INFINITY,
            last_joystick: JoystickPosition::CENTRE,
            last_daemon_status: None,
            last_reference: None,
            rng: rng::SplitMix64::new(cfg.seed),
            last_row: Row::default(),
            delayed: [None; MAX_DELAYED],
            last_due_s: [f64::NEG_INFINITY; 2],
            external_disturbance_nm: [0.0; 2],
        }
    }

    /// A load torque `[R, L]` (N·m) from outside that acts until changed, on
    /// top of the scenario's and the commands' (the console's simulation).
    pub fn set_external_disturbance(&mut self, disturbance_nm: [f64; 2]) {
        self.external_disturbance_nm = disturbance_nm;
    }

    /// Emulator time, s.
    pub fn time_s(&self) -> f64 {
        self.step_index as f64 * self.cfg.period_ms * 1e-3
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The drive boards `[R, L]`.
    pub fn drives(&self) -> &[DriveBoard; 2] {
        &self.drives
    }

    /// The counters.
    pub fn counters(&self) -> &PlantCounters {
        &self.counters
    }

    /// The last DaemonStatus heard.
    pub fn daemon_status(&self) -> Option<DaemonStatus> {
        self.last_daemon_status
    }

    /// The configuration.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// Whether the scenario (if any) has run its course.
    pub fn finished(&self) -> bool {
        self.scenario.as_ref().is_some_and(|s| self.time_s() >= s.duration_s - 1e-9)
    }

    /// The state now.
    pub fn status(&self) -> PlantStatus {
        let r = &self.last_row;
        PlantStatus {
            t_s: self.time_s(),
            speed_rad_s: r.omega_rad_s,
            voltage_v: r.voltage_v,
            current_a: r.current_a,
            pos_m: r.pos_m,
            heading_rad: r.heading_rad,
            joystick_xy: [self.last_joystick.x, self.last_joystick.y],
            slope_deg: self.plant.ground().slope_rad.to_degrees(),
            drives: self.drives,
            daemon_state: self.last_daemon_status.map(|s| (s.state.code(), s.fault.code())),
            daemon_profile: self.last_daemon_status.map(|s| s.profile),
            battery_v: self.supply_v(),
            state_of_charge: self.soc,
            inhibit: self.last_inhibit,
            counters: self.counters,
            faults_active: self.runtime_faults.iter().flatten().filter(|f| f.active(self.time_s())).count(),
        }
    }

    /// Applies a command from outside.
    pub fn apply(&mut self, cmd: PlantCommand) -> Result<(), CommandError> {
        let t = self.time_s();
        let slot = |slots: &mut [Option<Fault>; MAX_RUNTIME], f: Fault| -> Result<(), CommandError> {
            let free = slots.iter_mut().find(|s| s.is_none_or(|x| !x.active(t) && x.start_s + x.duration_s <= t));
            match free {
                Some(s) => {
                    *s = Some(f);
                    Ok(())
                }
                None => Err(format!("at most {MAX_RUNTIME} runtime faults at once")),
            }
        };
        cmd.check()?;
        match cmd {
            PlantCommand::Status => Ok(()),
            PlantCommand::Joystick { x, y } => {
                self.joystick_override = Some(JoystickPosition { x, y });
                Ok(())
            }
            PlantCommand::JoystickScenario => {
                self.joystick_override = None;
                Ok(())
            }
            PlantCommand::ResetButton { duration_ms } => {
                self.reset_until_s = t + duration_ms * 1e-3;
                Ok(())
            }
            PlantCommand::ProfileButton { duration_ms } => {
                self.profile_until_s = t + duration_ms * 1e-3;
                Ok(())
            }
            PlantCommand::Inhibit(i) => {
                self.inhibit = i;
                Ok(())
            }
            PlantCommand::Battery { state_of_charge } => {
                self.soc = state_of_charge;
                Ok(())
            }
            PlantCommand::Slope { deg, uphill_direction_deg } => {
                self.plant.set_ground(Ground::from_degrees(deg, uphill_direction_deg));
                Ok(())
            }
            PlantCommand::Disturb { motor, torque_nm, duration_s, start_s } => {
                let start = disturbance_start(start_s, t)?;
                let free = self.runtime_disturbances.iter_mut().find(|s| s.is_none_or(|d| d.end_s() <= t));
                match free {
                    Some(s) => {
                        *s = Some(epw_model::scenario::Disturbance { motor, torque_nm, start_s: start, duration_s });
                        Ok(())
                    }
                    None => Err(format!("at most {MAX_RUNTIME} runtime disturbances at once")),
                }
            }
            PlantCommand::Fault { fault, duration_s } => slot(&mut self.runtime_faults, Fault { kind: fault, start_s: t, duration_s }),
            PlantCommand::Clear => {
                self.runtime_faults = [None; MAX_RUNTIME];
                self.runtime_disturbances = [None; MAX_RUNTIME];
                self.joystick_override = None;
                Ok(())
            }
        }
    }

    fn faults_now(&self, t: f64) -> impl Iterator<Item = FaultKind> + '_ {
        self.scenario_faults.iter().chain(self.runtime_faults.iter().flatten()).filter(move |f| f.active(t)).map(|f| f.kind)
    }

    fn fault_on(&self, t: f64, pred: impl Fn(&FaultKind) -> bool) -> bool {
        // Most periods of most runs have no fault at all: skip the search.
        if self.scenario_faults.is_empty() && self.runtime_faults.iter().all(Option::is_none) {
            return false;
        }
        self.faults_now(t).any(|k| pred(&k))
    }

    fn targets(target: Target, stream: usize) -> bool {
        matches!(
            (target, stream),
            (Target::FeedbackR, TX_FB_R)
                | (Target::FeedbackL, TX_FB_L)
                | (Target::Feedback, TX_FB_R | TX_FB_L)
                | (Target::Joystick, TX_JOY)
                | (Target::Inclinometer, TX_INC)
        )
    }

    /// The counter for a protected stream, with counter faults applied.
    fn next_counter(&mut self, stream: usize, t: f64) -> u8 {
        let repeat = self.fault_on(t, |k| matches!(k, FaultKind::RepeatCounter { target } if Self::targets(*target, stream)));
        let skip = self
            .faults_now(t)
            .filter_map(|k| match k {
                FaultKind::SkipCounter { target, skip } if Self::targets(target, stream) => Some(skip),
                _ => None,
            })
            .max();
        let c = if repeat {
            self.last_tx[stream]
        } else {
            for _ in 0..skip.unwrap_or(0) {
                self.tx[stream].next_value();
            }
            self.tx[stream].next_value()
        };
        self.last_tx[stream] = c;
        c
    }

    /// Sends a protected frame with the frame faults of its stream applied.
    fn send_stream(&mut self, bus: &mut impl Bus, stream: usize, mut frame: Frame, t: f64) {
        if self.fault_on(t, |k| matches!(k, FaultKind::CorruptCrc { target } if Self::targets(*target, stream))) {
            frame.data[0] ^= 0xA5;
        }
        if self.fault_on(t, |k| matches!(k, FaultKind::WrongLength { target } if Self::targets(*target, stream))) && frame.len > 0 {
            frame.len -= 1;
            frame.data[frame.len as usize] = 0;
        }
        self.send(bus, &frame);
    }

    fn send(&mut self, bus: &mut impl Bus, frame: &Frame) {
        match bus.try_send(frame) {
            Ok(()) => self.counters.frames_tx += 1,
            Err(_) => self.counters.tx_errors += 1,
        }
    }

    fn drain(&mut self, bus: &mut impl Bus, t: f64) {
        while let Ok(Some(item)) = bus.try_recv() {
            self.counters.frames_rx += 1;
            let Received::Frame(frame) = item else {
                self.counters.ignored += 1;
                continue;
            };
            if frame.id == defs::VOLTAGE_COMMAND.id {
                match VoltageCommand::decode(&frame) {
                    Ok(cmd) => {
                        for w in [R, L] {
                            match self.checkers[w].check(cmd.counter) {
                                CounterCheck::Repeated | CounterCheck::Jump { .. } | CounterCheck::Invalid => {
                                    self.counters.commands_out_of_sequence += 1;
                                    continue;
                                }
                                _ => {}
                            }
                            let d = &mut self.drives[w];
                            d.last_valid_s = Some(t);
                            if cmd.enable {
                                d.watchdog_tripped = false;
                            }
                            d.enabled = cmd.enable && !d.watchdog_tripped;
                            d.release_brake = d.enabled && cmd.release_brake;
                            d.voltage_v = if d.enabled { cmd.voltage_v[w] } else { 0.0 };
                            self.counters.commands_applied += 1;
                        }
                    }
                    Err(_) => self.counters.commands_rejected += 1,
                }
            } else if frame.id == defs::DAEMON_STATUS.id {
                if let Ok(s) = DaemonStatus::decode(&frame) {
                    self.last_daemon_status = Some(s);
                }
            } else if frame.id == defs::DRIVE_REFERENCE.id {
                match DriveReference::decode(&frame) {
                    Ok(r) => self.last_reference = Some((t, r.omega_rad_s)),
                    Err(_) => self.counters.references_rejected += 1,
                }
            } else {
                self.counters.ignored += 1;
            }
        }
    }

    fn joystick_at(&mut self, t: f64) -> JoystickPosition {
        if let Some(p) = self.joystick_override {
            return p;
        }
        match &self.scenario {
            Some(s) => s.joystick_at(&mut self.joystick_cursor, t),
            None => JoystickPosition::CENTRE,
        }
    }

    fn disturbance_at(&self, t: f64) -> [f64; 2] {
        let scenario = self.scenario.as_ref().map(|s| s.disturbance_at(t)).unwrap_or_default();
        let runtime = epw_model::scenario::disturbance_sum(self.runtime_disturbances.iter().flatten(), t);
        let e = self.external_disturbance_nm;
        [e[R] + scenario[R] + runtime[R], e[L] + scenario[L] + runtime[L]]
    }

    /// The bridges' supply now: the open-circuit voltage at the state of
    /// charge less the internal resistance's drop at the last period's
    /// battery current (regenerated power raises it, to the open circuit).
    pub fn supply_v(&self) -> f64 {
        let c = &self.cfg;
        let v_oc = self.open_circuit_v();
        if c.battery_internal_resistance_ohm <= 0.0 {
            return v_oc;
        }
        let i_batt = (self.last_row.battery_power_w / v_oc).max(0.0);
        (v_oc - c.battery_internal_resistance_ohm * i_batt).max(0.0)
    }

    /// The battery's open-circuit voltage at its state of charge:
    /// `battery_v × (0.9 + 0.1 × soc)`.
    pub fn open_circuit_v(&self) -> f64 {
        self.plant.params().battery_v * (0.9 + 0.1 * self.soc)
    }

    /// The battery's state of charge, 0-1.
    pub fn state_of_charge(&self) -> f64 {
        self.soc
    }

    /// The charge drawn over a period of `dt_s` at `battery_power_w` comes
    /// off the state of charge (regeneration puts it back, up to full).
    fn drain_battery(&mut self, battery_power_w: f64, dt_s: f64) {
        let cap = self.cfg.battery_capacity_ah;
        if cap > 0.0 && battery_power_w.is_finite() {
            let i_a = battery_power_w / self.supply_v().max(1.0);
            self.soc = (self.soc - i_a * dt_s / (cap * 3600.0)).clamp(0.0, 1.0);
        }
    }

    /// Each parking brake moves towards what its drive asks (holds while the
    /// bridge is off or `ReleaseBrake` is not set, lets go while both are
    /// on) once the change has lasted its delay.
    fn update_brakes(&mut self, t: f64) {
        let (engage_s, release_s) = (self.cfg.brake_engage_ms * 1e-3, self.cfg.brake_release_ms * 1e-3);
        for d in &mut self.drives {
            let want = !d.enabled || !d.release_brake;
            if want == d.brake_applied {
                d.brake_change_since_s = None;
                continue;
            }
            let since = *d.brake_change_since_s.get_or_insert(t);
            let delay = if want { engage_s } else { release_s };
            if t - since >= delay - 1e-9 {
                d.brake_applied = want;
                d.brake_change_since_s = None;
            }
        }
    }

    fn quantise_current(&mut self, i: f64) -> f64 {
        let i = i + self.cfg.current_offset_a;
        let noisy = if self.cfg.current_noise_a > 0.0 { i + self.cfg.current_noise_a * self.rng.gaussian() } else { i };
        let q = self.cfg.current_quantum_a;
        if q > 0.0 { (noisy / q).round() * q } else { noisy }
    }

    /// One period: hear the bus, run the drives and the chassis, speak.
    pub fn step(&mut self, bus: &mut impl Bus) -> Row {
        let mut last = Row::default();
        self.step_periods(bus, 1, &mut |r| last = r);
        last
    }

    /// The watchdogs and the chassis over one period from emulator time `t`.
    fn advance_period(&mut self, t: f64) -> (Row, epw_model::PlantOutput) {
        let period = self.cfg.period_ms * 1e-3;
        let timeout = self.cfg.command_timeout_ms * 1e-3;
        for d in &mut self.drives {
            // Stale once a whole timeout has passed since the period that
            // received the last valid command (≥, to a nanosecond: the
            // periods' times are sums of floats), so the watchdog trips
            // within the timeout plus one period of the command's arrival.
            let stale = d.last_valid_s.is_none_or(|s| t - s >= timeout - 1e-9);
            if stale && t > timeout {
                if !d.watchdog_tripped {
                    self.counters.watchdog_trips += 1;
                }
                d.watchdog_tripped = true;
                d.enabled = false;
                d.release_brake = false;
                d.voltage_v = 0.0;
            }
        }
        // The chassis over this period, under the voltages applied now, which
        // the bridges cannot make above the battery's terminal voltage.
        let vb = self.supply_v();
        let u = [self.drives[R].voltage_v.clamp(-vb, vb), self.drives[L].voltage_v.clamp(-vb, vb)];
        self.update_brakes(t);
        let disturbance_nm = self.disturbance_at(t);
        // A drive whose bridge is off holds its wheel with the parking brake:
        // a friction torque up to brake_torque_nm, smoothed within 0.01 rad/s
        // of standstill like Coulomb friction (docs/model.md), so on a 4° ramp
        // it holds with a creep of about 3 mrad/s (0.5 mm/s at the rim).
        let mut load_nm = disturbance_nm;
        let before = self.plant.output();
        for w in [R, L] {
            if self.drives[w].brake_applied && self.cfg.brake_torque_nm > 0.0 {
                let omega = before.state.omega_rad_s[w];
                load_nm[w] += self.cfg.brake_torque_nm * epw_model::friction_sign(omega, 0.01);
            }
        }
        let out = self.plant.step(PlantInput { voltage_v: u, disturbance_nm: load_nm }, period);
        self.drain_battery(out.battery_power_w, period);
        self.step_index += 1;
        // The daemon's reference as last heard (held); unknown when none
        // came for REFERENCE_STALE_S.
        let yref_rad_s = match self.last_reference {
            Some((t0, r)) if t - t0 <= REFERENCE_STALE_S => r,
            _ => [f64::NAN; 2],
        };
        let row = Row {
            t_s: t,
            yref_rad_s,
            omega_rad_s: before.state.omega_rad_s,
            voltage_v: u,
            current_a: before.state.current_a,
            torque_nm: before.torque_nm,
            disturbance_nm,
            v_m_s: before.v_m_s,
            phidot_rad_s: before.phidot_rad_s,
            pos_m: before.world_m,
            heading_rad: before.state.pose.heading_rad,
            ref_pos_m: [f64::NAN; 3],
            ref_heading_rad: f64::NAN,
            battery_power_w: out.battery_power_w,
            saturated: false,
        };
        (row, out)
    }

    /// The drives' feedback frames for the state `out` at the end of the
    /// period that began at `t`.
    fn send_feedback(&mut self, bus: &mut impl Bus, t: f64, out: &epw_model::PlantOutput) {
        let st = out.state;
        for (w, side, stream) in [(R, Side::R, TX_FB_R), (L, Side::L, TX_FB_L)] {
            let dropped = self.fault_on(t, |k| matches!(k, FaultKind::DropFeedback { target } if Self::targets(*target, stream)));
            if dropped {
                continue;
            }
            let over = self.fault_on(t, |k| matches!(k, FaultKind::OverCurrent { target } if Self::targets(*target, stream)));
            let turns = st.theta_rad[w] / core::f64::consts::TAU * self.cfg.counts_per_rev as f64;
            let counts = (turns.floor() as i64).rem_euclid(1i64 << 32) as u32;
            let current_a = if over { 1.2 * self.cfg.drive_over_current_a } else { self.quantise_current(st.current_a[w]) };
            let flags = DriveFlags {
                watchdog_tripped: self.drives[w].watchdog_tripped,
                over_current: over || current_a.abs() > self.cfg.drive_over_current_a,
                under_voltage: false,
                over_temperature: false,
            };
            let counter = self.next_counter(stream, t);
            let fb = MotorFeedback { side, counter, position_counts: counts, current_a, flags };
            if self.cfg.feedback_delay_ms > 0.0 || self.cfg.feedback_jitter_ms > 0.0 {
                self.delay_feedback(bus, w, stream, fb.encode(), t);
            } else {
                self.send_stream(bus, stream, fb.encode(), t);
            }
        }
    }

    /// Holds a drive's feedback frame for its delay (in order per drive); a
    /// full queue sends it at once (counted as a send error).
    fn delay_feedback(&mut self, bus: &mut impl Bus, w: usize, stream: usize, mut frame: Frame, t: f64) {
        let period = self.cfg.period_ms * 1e-3;
        let jitter = if self.cfg.feedback_jitter_ms > 0.0 { self.cfg.feedback_jitter_ms * 1e-3 * self.rng.uniform() } else { 0.0 };
        let due = (t + period + self.cfg.feedback_delay_ms * 1e-3 + jitter).max(self.last_due_s[w]);
        self.last_due_s[w] = due;
        // The frame faults apply as it is made (its stream's, at its time).
        if self.fault_on(t, |k| matches!(k, FaultKind::CorruptCrc { target } if Self::targets(*target, stream))) {
            frame.data[0] ^= 0xA5;
        }
        if self.fault_on(t, |k| matches!(k, FaultKind::WrongLength { target } if Self::targets(*target, stream))) && frame.len > 0 {
            frame.len -= 1;
            frame.data[frame.len as usize] = 0;
        }
        match self.delayed.iter_mut().find(|s| s.is_none()) {
            Some(slot) => *slot = Some((due, frame)),
            None => {
                self.counters.tx_errors += 1;
                self.send(bus, &frame);
            }
        }
    }

    /// Sends the delayed frames that are due by `now`, oldest first.
    fn send_due_feedback(&mut self, bus: &mut impl Bus, now: f64) {
        loop {
            let mut best: Option<(usize, f64)> = None;
            for (i, s) in self.delayed.iter().enumerate() {
                if let Some((due, _)) = s
                    && *due <= now + 1e-9
                    && best.is_none_or(|(_, b)| *due < b)
                {
                    best = Some((i, *due));
                }
            }
            let Some((i, _)) = best else { break };
            if let Some((_, f)) = self.delayed[i].take() {
                self.send(bus, &f);
            }
        }
    }

    /// `n` periods at once, for a paced loop that woke late: the bus is
    /// heard once, the chassis moves through all `n` periods (so emulated
    /// time keeps up with the wall clock), each period's feedback is sent,
    /// and the slower devices speak once.
    /// Each period's trace row goes to `on_row`.
    pub fn step_periods(&mut self, bus: &mut impl Bus, n: u32, on_row: &mut impl FnMut(Row)) {
        let period = self.cfg.period_ms * 1e-3;
        let t0 = self.time_s();
        self.counters.steps += 1;
        self.drain(bus, t0);
        let mut out = self.plant.output();
        for k in 0..n.max(1) {
            let tk = t0 + k as f64 * period;
            let (row, o) = self.advance_period(tk);
            // Every period's feedback goes out (late ones back to back), so
            // the frame rate holds; the newest carries the state now.
            self.send_feedback(bus, tk, &o);
            out = o;
            self.last_row = row;
            on_row(row);
        }
        self.send_due_feedback(bus, self.time_s());
        let t = self.time_s() - period;
        // Joystick and inclinometer.
        let stick = self.joystick_at(t);
        if t + 1e-9 >= self.next_joystick_s {
            self.next_joystick_s = t + self.cfg.joystick_period_ms * 1e-3;
            self.last_joystick = stick;
            if !self.fault_on(t, |k| matches!(k, FaultKind::StopJoystick)) {
                let counter = self.next_counter(TX_JOY, t);
                let j = Joystick {
                    counter,
                    x: stick.x,
                    y: stick.y,
                    reset_button: t < self.reset_until_s,
                    profile_button: t < self.profile_until_s,
                };
                self.send_stream(bus, TX_JOY, j.encode(), t);
            }
        }
        // The drives' measured battery voltage, and the inhibit inputs.
        if t + 1e-9 >= self.next_supply_s {
            self.next_supply_s = t + self.cfg.supply_period_ms * 1e-3;
            if !self.fault_on(t, |k| matches!(k, FaultKind::StopSupply)) {
                let v = self.supply_v();
                for (side, stream) in [(Side::R, TX_SUP_R), (Side::L, TX_SUP_L)] {
                    let counter = self.next_counter(stream, t);
                    self.send(bus, &DriveSupply { side, counter, battery_v: v }.encode());
                }
            }
        }
        if t + 1e-9 >= self.next_inhibit_s {
            self.next_inhibit_s = t + self.cfg.inhibit_period_ms * 1e-3;
            let mut set = self.inhibit;
            for k in self.faults_now(t) {
                if let FaultKind::Inhibit(i) = k {
                    set = set.or(i);
                }
            }
            self.last_inhibit = set;
            if !self.fault_on(t, |k| matches!(k, FaultKind::StopInhibit)) {
                let counter = self.next_counter(TX_INH, t);
                let m = DriveInhibit { counter, charger: set.charger, seat_raised: set.seat_raised, external: set.external };
                self.send(bus, &m.encode());
            }
        }
        if t + 1e-9 >= self.next_inclinometer_s {
            self.next_inclinometer_s = t + self.cfg.inclinometer_period_ms * 1e-3;
            let counter = self.next_counter(TX_INC, t);
            let m = Inclinometer { counter, pitch_rad: out.pitch_rad, roll_rad: out.roll_rad };
            self.send_stream(bus, TX_INC, m.encode(), t);
        }
        if self.fault_on(t, |k| matches!(k, FaultKind::EmergencyStop)) && t + 1e-9 >= self.next_estop_s {
            self.next_estop_s = t + 0.020;
            let counter = self.next_counter(TX_ESTOP, t);
            let e = EmergencyStop { counter, source: Node::Joystick.id(), reason: StopReason::Test };
            self.send(bus, &e.encode());
        }
        if t + 1e-9 >= self.next_truth_s {
            self.next_truth_s = t + self.cfg.truth_period_ms * 1e-3;
            let [x, y, z] = out.world_m;
            self.send(bus, &PlantTruth { x_m: x, y_m: y, z_m: z, heading_rad: out.state.pose.heading_rad }.encode());
        }
        // The nodes' heartbeats, one node per period (each node keeps its own
        // timer, as CANopen nodes do): never five frames at once in one
        // period, which on a paced wire would push the next period's
        // feedback late.
        if t + 1e-9 >= self.next_heartbeat_s {
            self.next_heartbeat_s = t + self.cfg.heartbeat_period_ms * 1e-3;
            self.heartbeats_left = HEARTBEAT_NODES.len();
        }
        if self.heartbeats_left > 0 {
            let node = HEARTBEAT_NODES[HEARTBEAT_NODES.len() - self.heartbeats_left];
            self.heartbeats_left -= 1;
            if !self.fault_on(t, |k| matches!(k, FaultKind::StopHeartbeats)) {
                let state = if self.step_index <= HEARTBEAT_NODES.len() as u64 { NmtState::BootUp } else { NmtState::Operational };
                self.send(bus, &Heartbeat { node, state }.encode());
            }
        }
        let flood_rate =
            self.faults_now(t).filter_map(|k| if let FaultKind::Flood { rate_hz } = k { Some(rate_hz) } else { None }).fold(0.0, f64::max);
        if flood_rate > 0.0 {
            self.flood_credit += flood_rate * period * n.max(1) as f64;
            while self.flood_credit >= 1.0 {
                self.flood_credit -= 1.0;
                let n = self.counters.frames_tx.to_le_bytes();
                self.send(bus, &Frame { id: FLOOD_ID, len: 8, data: n });
            }
        } else {
            self.flood_credit = 0.0;
        }
    }
}
