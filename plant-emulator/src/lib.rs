//! epw-plant: the wheelchair's devices on a CAN bus, so the whole loop runs
//! without hardware. Two drive boards (each with its own watchdog), the
//! chassis through the `epw-model` plant, the joystick module and the tilt
//! sensor following a scenario, test telemetry, and fault injection.
//!
//! [`Emulator::step`] is one period of pure code over a [`Bus`]; the binary
//! paces it on absolute deadlines, the tests call it in lockstep. It uses the
//! model and the bus contract, never the daemon's code.
//!
//! One module per device, each an `impl Emulator` over the one state:
//! `drive` (the boards: commands, watchdogs, brakes, supply), `feedback`
//! (their MotorFeedback), `battery`, `joystick` (the module: stick,
//! buttons, inhibit inputs, emergency stop), `nodes` (tilt sensor,
//! telemetry, heartbeats, flood), `faults` (what acts on a frame or a
//! counter now); `command` and `status` face outwards. This file holds the
//! state, the chassis's period and the order in which the devices speak.

mod battery;
pub mod cia402;
mod cia402_drives;
pub mod command;
pub mod config;
mod drive;
mod faults;
mod feedback;
mod inputs;
mod joystick;
mod nodes;
pub mod rng;
pub mod scenario;
mod seat;
pub mod status;
mod world;

pub use command::{CommandError, PlantCommand, disturbance_start};
pub use config::{DriveProtocol, Fault, FaultKind, InhibitInputs, PlantConfig, PlantOverrides, Target};
pub use drive::DriveBoard;
pub use scenario::Scenario;
pub use seat::{COMMAND_TIMEOUT_S as SEAT_COMMAND_TIMEOUT_S, SHIPPED_ACTUATORS, SeatControl, SeatModule};
pub use status::{PlantCounters, PlantStatus};

use can_bus::Bus;
use can_proto::defs::Node;
use can_proto::e2e::AliveCounter;
use can_proto::{AliveChecker, DaemonStatus, Frame};
use epw_model::scenario::Scenario as Timeline;
use epw_model::trace::Row;
use epw_model::{Ground, JoystickPosition, L, Params, Plant, PlantInput, R};

/// Runtime faults and disturbances held at once.
const MAX_RUNTIME: usize = 16;
/// A DriveReference older than this is not shown as the reference, s.
pub const REFERENCE_STALE_S: f64 = 0.1;
/// The flood fault's identifier (no message of the contract).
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
    tx: [AliveCounter; 14],
    last_tx: [u8; 14],
    next_supply_s: f64,
    next_inhibit_s: f64,
    /// The inhibit inputs the control socket set.
    inhibit: InhibitInputs,
    /// The inhibit inputs last sent.
    last_inhibit: InhibitInputs,
    profile_until_s: f64,
    autonomy_until_s: f64,
    /// The attendant's joystick module: where its stick is held (`None`:
    /// not fitted, or unplugged), its take-control button, its next frame.
    attendant: Option<JoystickPosition>,
    attendant_until_s: f64,
    next_attendant_s: f64,
    /// The alternative input modules fitted, what they read.
    inputs: inputs::InputModules,
    /// The seat module, if fitted, and the user's seat controls.
    seat: Option<seat::SeatModule>,
    seat_controls: seat::SeatControls,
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
    /// The share of the weight on each axle `[drive wheels, castors]` over
    /// the last period (from its slope and acceleration).
    axle_loads: [f64; 2],
    /// The chassis's rotation off an axle, and each lift `[castors, drive
    /// wheels]`, m.
    wheelie: epw_model::stability::Wheelie,
    wheel_lift_m: [f64; 2],
    /// The windings' temperatures (the world's: they set its Ra).
    windings: epw_model::thermal::Windings,
    /// Each drive's stuck current reading and encoder count (a sensor
    /// fault), from its onset.
    stuck_sensors: [(Option<f64>, Option<u32>); 2],
    /// The CiA 402 drives' stuck sensors: current, A, and angle, rad.
    stuck_cia402: [(Option<f64>, Option<f64>); 2],
    /// MotorFeedback frames waiting for their delay: (due, frame).
    delayed: [Option<(f64, Frame)>; MAX_DELAYED],
    last_due_s: [f64; 2],
    external_disturbance_nm: [f64; 2],
    /// The CiA 402 drives `[R, L]`, where `drives = "cia402"`.
    cia402: Option<Box<[cia402::Cia402Drive; 2]>>,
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
const TX_ATT: usize = 8;
const TX_SWITCH: usize = 9;
const TX_SIP: usize = 10;
const TX_HEAD: usize = 11;
const TX_SEAT: usize = 12;
const TX_SEAT_REQ: usize = 13;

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
        // The drives know their motor as the world has it (a drive's own
        // commissioning measures it).
        let motor = cia402::Motor { ra_ohm: params.ra_ohm, la_h: params.la_h, k_nm_per_a: params.k_nm_per_a };
        let cia402 = (cfg.drives == DriveProtocol::Cia402)
            .then(|| Box::new([cia402::Cia402Drive::new(Node::DriveR as u8, motor), cia402::Cia402Drive::new(Node::DriveL as u8, motor)]));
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
            tx: [AliveCounter::default(); 14],
            last_tx: [0; 14],
            next_supply_s: 0.0,
            next_inhibit_s: 0.0,
            inhibit: InhibitInputs::default(),
            last_inhibit: InhibitInputs::default(),
            profile_until_s: f64::NEG_INFINITY,
            autonomy_until_s: f64::NEG_INFINITY,
            attendant: None,
            attendant_until_s: f64::NEG_INFINITY,
            next_attendant_s: 0.0,
            inputs: inputs::InputModules::default(),
            seat: None,
            seat_controls: seat::SeatControls::default(),
            soc: cfg.battery_state_of_charge,
            axle_loads: [f64::NAN; 2],
            wheelie: Default::default(),
            wheel_lift_m: [0.0; 2],
            windings: epw_model::thermal::Windings { temp_c: [f64::NAN; 2] },
            stuck_sensors: [(None, None); 2],
            stuck_cia402: [(None, None); 2],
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
            cia402,
        }
    }

    /// The CiA 402 drives `[R, L]`, where `drives = "cia402"` (a test may
    /// inject a fault into one: [`cia402::Cia402Drive::inject_fault`]).
    pub fn cia402_drives_mut(&mut self) -> Option<&mut [cia402::Cia402Drive; 2]> {
        self.cia402.as_deref_mut()
    }

    /// The CiA 402 drives `[R, L]`, where `drives = "cia402"`.
    pub fn cia402_drives(&self) -> Option<&[cia402::Cia402Drive; 2]> {
        self.cia402.as_deref()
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

    /// One period: hear the bus, run the drives and the chassis, speak.
    pub fn step(&mut self, bus: &mut impl Bus) -> Row {
        let mut last = Row::default();
        self.step_periods(bus, 1, &mut |r| last = r);
        last
    }

    fn disturbance_at(&self, t: f64) -> [f64; 2] {
        let scenario = self.scenario.as_ref().map(|s| s.disturbance_at(t)).unwrap_or_default();
        let runtime = epw_model::scenario::disturbance_sum(self.runtime_disturbances.iter().flatten(), t);
        let e = self.external_disturbance_nm;
        [e[R] + scenario[R] + runtime[R], e[L] + scenario[L] + runtime[L]]
    }

    /// The watchdogs and the chassis over one period from emulator time `t`.
    fn advance_period(&mut self, t: f64) -> (Row, epw_model::PlantOutput) {
        let period = self.cfg.period_ms * 1e-3;
        if self.cia402.is_some() {
            // CiA 402 drives watch the master's heartbeat and the SYNC
            // themselves, and set their bridge's voltage by their current loop.
            self.step_cia402(t, period);
        } else {
            self.run_watchdogs(t);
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
        // A kerb (a scenario fault) holds the wheels the same way.
        let mut kerb_nm = 0.0f64;
        if !self.scenario_faults.is_empty() || self.runtime_faults.iter().any(Option::is_some) {
            for k in self.faults_now(t) {
                if let FaultKind::Kerb { torque_nm } = k {
                    kerb_nm = kerb_nm.max(torque_nm);
                }
            }
        }
        if kerb_nm > 0.0 {
            for w in [R, L] {
                load_nm[w] += kerb_nm * epw_model::friction_sign(before.state.omega_rad_s[w], 0.01);
            }
        }
        // Warm windings (where the world models them): the period's current
        // heats each, and its resistance follows.
        let world = *self.plant.params();
        if epw_model::thermal::Windings::modelled(&world) {
            if !self.windings.temp_c[0].is_finite() {
                self.windings = epw_model::thermal::Windings::at_ambient(&world);
            }
            self.windings.step(&world, before.state.current_a, period);
            self.plant.set_ra_scale(self.windings.ra_scale(&world));
        }
        let out = self.plant.step(PlantInput { voltage_v: u, disturbance_nm: load_nm }, period);
        self.advance_seat(t, period);
        self.drain_battery(out.battery_power_w, period);
        let accel_m_s2 = (out.v_m_s - before.v_m_s) / period;
        self.axle_loads = epw_model::stability::axle_loads(self.plant.params(), out.pitch_rad, accel_m_s2);
        self.wheel_lift_m = self.wheelie.step(self.plant.params(), self.axle_loads, period);
        if self.wheel_lift_m.iter().any(|h| *h > epw_model::stability::TIP_LIFT_M) {
            self.counters.tips += 1;
        }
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
            if self.cia402.is_some() {
                self.send_cia402(bus, tk);
            } else {
                self.send_feedback(bus, tk, &o);
            }
            out = o;
            self.last_row = row;
            on_row(row);
        }
        self.send_due_feedback(bus, self.time_s());
        // The slower devices speak once, at the newest period's time.
        let t = self.time_s() - period;
        self.send_joystick(bus, t);
        self.send_attendant(bus, t);
        self.send_inputs(bus, t);
        self.send_seat(bus, t);
        if self.cia402.is_none() {
            self.send_supply(bus, t);
        }
        self.send_inhibit(bus, t);
        self.send_inclinometer(bus, t, &out);
        self.send_emergency_stop(bus, t);
        self.send_truth(bus, t, &out);
        self.send_heartbeat(bus, t);
        self.send_flood(bus, t, n);
    }
}
