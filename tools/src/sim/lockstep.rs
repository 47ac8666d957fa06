//! The one simulator: the daemon's very [`ScanCycle`] (supervisor, speed
//! estimator, E2E, every frame encoded and decoded) against the plant
//! emulator ([`epw_plant::Emulator`]) over the in-memory bus, in lockstep on
//! simulated time. Only the sources and sinks differ from the chair: the
//! bus is a [`MemHub`] and the clock is this loop's.
//!
//! The world is the scenario's `world` (its `[params]` with the Table 1
//! keys of `[plant]` over them) and the emulator's settings with the other
//! `[plant]` keys; the cycle believes `[params]`.

use can_bus::{Bus, MemBus, MemHub, Received};
use can_proto::{FaultCode, SupervisorState};
use epw_control::ControllerKind;
use epw_cycle::cycle::{CycleConfig, CycleOutput, CycleSetup, ScanCycle, TimingInput};
use epw_cycle::profiles::ProfileSet;
use epw_cycle::supervisor::SupervisorConfig;
use epw_model::scenario::ScenarioError;
use epw_model::trace::Row;
use epw_model::{Ground, L, Pose, R};
use epw_plant::scenario::Scenario;
use epw_plant::{Emulator, PlantConfig};

/// How the daemon is set up for a simulated run (the service's sections).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DaemonSetup {
    /// `[cycle]` (its period is the scenario's control rate).
    pub cycle: CycleConfig,
    /// `[supervisor]`.
    pub supervisor: SupervisorConfig,
    /// `[battery]`.
    pub battery: epw_cycle::battery::BatteryConfig,
    /// The drive profiles, the first active; `None`: the scenario's
    /// `[shaping]` alone.
    pub profiles: Option<ProfileSet>,
    /// `[inputs]`.
    pub inputs: epw_cycle::inputs::InputsConfig,
    /// `[seating]` (enabled where the scenario fits a seat module).
    pub seating: epw_cycle::seating::SeatingConfig,
    /// `[drives]` (the emulator's `[plant] drives` must match it).
    pub drives: epw_cycle::cia402::DrivesConfig,
}

impl DaemonSetup {
    /// `cycle` with the default supervisor and battery, the scenario's
    /// shaping as the one profile.
    pub fn from_cycle(cycle: CycleConfig) -> DaemonSetup {
        DaemonSetup {
            cycle,
            supervisor: SupervisorConfig::default(),
            battery: Default::default(),
            profiles: None,
            inputs: Default::default(),
            seating: Default::default(),
            drives: Default::default(),
        }
    }

    /// The same with this `[drives]`.
    pub fn with_drives(self, drives: epw_cycle::cia402::DrivesConfig) -> DaemonSetup {
        DaemonSetup { drives, ..self }
    }

    /// The same with these drive profiles.
    pub fn with_profiles(self, profiles: ProfileSet) -> DaemonSetup {
        DaemonSetup { profiles: Some(profiles), ..self }
    }

    /// The same with this `[inputs]`.
    pub fn with_inputs(self, inputs: epw_cycle::inputs::InputsConfig) -> DaemonSetup {
        DaemonSetup { inputs, ..self }
    }

    /// The same with this `[seating]`.
    pub fn with_seating(self, seating: epw_cycle::seating::SeatingConfig) -> DaemonSetup {
        DaemonSetup { seating, ..self }
    }

    /// The scan cycle's setup for `scenario`'s chair and tuning.
    /// A scenario's `[input]` (docs/driving.md, "Inputs") drives its one
    /// profile, with `[inputs]` stop switch as it says, where no profiles
    /// are given.
    pub fn cycle_setup(&self, scenario: &Scenario) -> CycleSetup {
        let mut inputs = self.inputs;
        let profiles = match (self.profiles, scenario.input) {
            (Some(p), _) => Some(p),
            (None, Some(i)) => {
                use can_proto::{DriveMode, InputKind};
                inputs.stop_switch |= i.stop_switch;
                let kind = match i.kind {
                    epw_plant::scenario::InputModule::Switches => InputKind::Switches,
                    epw_plant::scenario::InputModule::SipPuff => InputKind::SipPuff,
                    epw_plant::scenario::InputModule::HeadArray => InputKind::HeadArray,
                };
                let mode = match (kind, i.latched) {
                    (InputKind::HeadArray, _) => DriveMode::Proportional,
                    (_, true) => DriveMode::Latched,
                    (_, false) => DriveMode::Momentary,
                };
                let input = epw_cycle::inputs::ProfileInput { kind, mode };
                Some(ProfileSet::single(scenario.shaping).with_input(0, input))
            }
            (None, None) => None,
        };
        let mut seating = self.seating;
        seating.enabled |= scenario.seat.is_some();
        let setup = CycleSetup::new(self.cycle, scenario.params, scenario.shaping, scenario.clf, self.supervisor)
            .with_battery(self.battery)
            .with_inputs(inputs)
            .with_seating(seating)
            .with_drives(self.drives);
        match profiles {
            Some(p) => setup.with_profiles(p),
            None => setup,
        }
    }

    /// The shipped defaults with `kind` at the scenario's control rate; the
    /// drives' protocol the emulated chair's (`[plant] drives`).
    pub fn for_scenario(s: &Scenario, kind: ControllerKind) -> DaemonSetup {
        let protocol = s.plant.drives.unwrap_or_default();
        DaemonSetup {
            cycle: CycleConfig { period_ms: 1e3 / s.control_rate_hz, controller: kind, ..CycleConfig::default() },
            supervisor: SupervisorConfig::default(),
            battery: epw_cycle::battery::BatteryConfig::default(),
            profiles: None,
            inputs: Default::default(),
            seating: Default::default(),
            drives: epw_cycle::cia402::DrivesConfig { protocol, ..Default::default() },
        }
    }
}

/// The daemon's cycle and the emulator on one in-memory bus.
pub struct Lockstep {
    /// The daemon's scan cycle.
    pub cycle: ScanCycle,
    /// The emulator (the world).
    pub plant: Emulator,
    /// The daemon's bus endpoint.
    pub daemon_bus: MemBus,
    /// The emulator's bus endpoint.
    pub plant_bus: MemBus,
    /// The hub (for injecting traffic).
    pub hub: MemHub,
    /// An endpoint that hears every frame, for a candump log.
    tap: Option<MemBus>,
    /// The daemon's time, s (`cycles × period`, computed as the emulator
    /// computes its own, so the two clocks agree to the bit).
    pub t_s: f64,
    cycles: u64,
    /// What the daemon is told about timing and requests each cycle.
    pub timing: TimingInput,
    ref_pose: Pose,
    ground: Ground,
    wheel_radius_m: f64,
    track_width_m: f64,
    last_row: Row,
}

/// One daemon cycle: the world's row and what the daemon did.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// The plant's state (true speeds, positions) as the cycle ran, with the
    /// daemon's reference (`yref_rad_s`), the ideal pose's position
    /// (`ref_pos_m`) and whether the daemon's command saturated.
    pub plant: Row,
    /// What the daemon did (its state, fault, Enable, command, estimate).
    pub daemon: CycleOutput,
    /// Each wheel's parking brake holds.
    pub brake_applied: [bool; 2],
    /// The battery's true voltage at the bridges (the emulator's), V: the
    /// supply this cycle's command will meet.
    pub supply_v: f64,
    /// The battery's true open-circuit voltage, V.
    pub open_circuit_v: f64,
    /// The battery's true state of charge, 0-1.
    pub state_of_charge: f64,
    /// The share of the weight on each axle `[drive wheels, castors]` in
    /// the world (below zero: tipping).
    pub axle_loads: [f64; 2],
    /// How far each wheel set is off the ground `[castors, drive wheels]`,
    /// m.
    pub wheel_lift_m: [f64; 2],
    /// The windings' true temperatures `[R, L]`, °C (NaN: not modelled).
    pub winding_temp_c: [f64; 2],
    /// The seat's true angles `[tilt, recline, legs, lift]`, degrees, and
    /// whether an actuator moved in the last period (`None`: no seat).
    pub seat: Option<([f64; 4], bool)>,
}

impl Sample {
    /// The daemon's estimated wheel speeds `[R, L]`, rad/s.
    pub fn omega_estimated_rad_s(&self) -> [f64; 2] {
        self.daemon.measurement.omega_rad_s
    }
}

impl Lockstep {
    /// A run of `scenario` with the daemon configured by `cycle_cfg` (and
    /// the default supervisor) and the emulator by `plant_cfg` with the
    /// scenario's `[plant]` keys over it.
    pub fn new(scenario: &Scenario, cycle_cfg: CycleConfig, plant_cfg: PlantConfig) -> Lockstep {
        let setup = DaemonSetup::from_cycle(cycle_cfg);
        Self::with_setup(scenario, setup, plant_cfg).unwrap_or_else(|e| panic!("scenario: {e}"))
    }

    /// A run of `scenario` with the daemon as `setup` says; refuses a
    /// scenario whose faults or `[plant]` keys the emulator does not accept.
    pub fn with_setup(scenario: &Scenario, setup: DaemonSetup, plant_cfg: PlantConfig) -> Result<Lockstep, ScenarioError> {
        let hub = MemHub::new(4096);
        let daemon_bus = hub.endpoint();
        let plant_bus = hub.endpoint();
        let plant_cfg = PlantConfig { substeps: scenario.substeps, ..plant_cfg }.with_overrides(&scenario.plant)?;
        let mut plant = Emulator::new(plant_cfg, scenario.world, Ground::FLAT, Some(scenario.base.clone()), scenario.faults.clone());
        if let Some(i) = scenario.input {
            plant.play_input(i);
        }
        if let Some(s) = scenario.seat {
            plant.play_seat(s);
        }
        let cycle = ScanCycle::new(&setup.cycle_setup(scenario));
        Ok(Lockstep {
            cycle,
            plant,
            daemon_bus,
            plant_bus,
            hub,
            tap: None,
            t_s: 0.0,
            cycles: 0,
            timing: TimingInput::default(),
            ref_pose: Pose::default(),
            ground: scenario.ground,
            wheel_radius_m: scenario.params.wheel_radius_m,
            track_width_m: scenario.params.track_width_m,
            last_row: Row::default(),
        })
    }

    /// From now on, keeps every frame on the bus for [`Lockstep::drain_tap`].
    pub fn tap(&mut self) {
        if self.tap.is_none() {
            self.tap = Some(self.hub.endpoint());
        }
    }

    /// The frames on the bus since the last call, to `each` (none unless
    /// [`Lockstep::tap`] was called).
    pub fn drain_tap(&mut self, mut each: impl FnMut(&can_proto::Frame)) {
        if let Some(t) = &mut self.tap {
            while let Ok(Some(item)) = t.try_recv() {
                if let Received::Frame(f) = item {
                    each(&f);
                }
            }
        }
    }

    /// The daemon's control period, s.
    pub fn period_s(&self) -> f64 {
        self.cycle.config().period_s()
    }

    /// One daemon cycle at `t_s`: first the emulator's periods that begin by
    /// then (its feedback of the state at their end goes out), then the
    /// cycle. Periods of the two need not be equal.
    pub fn step(&mut self) -> Sample {
        while self.plant.time_s() <= self.t_s + 1e-9 {
            self.last_row = self.plant.step(&mut self.plant_bus);
        }
        let daemon = self.cycle.step(&mut self.daemon_bus, self.t_s, self.timing);
        let dt = self.period_s();
        let reference = daemon.reference.omega_rad_s;
        let g = self.plant.plant().ground();
        if g != self.ground {
            self.ground = g;
        }
        // At the limit the daemon saturated against (the measured supply,
        // or the nominal while none is fresh).
        let lim = daemon.battery.limit_v;
        let saturated = daemon.enable && (daemon.voltage_v[R].abs() >= lim[R] - 1e-9 || daemon.voltage_v[L].abs() >= lim[L] - 1e-9);
        let plant = Row {
            yref_rad_s: reference,
            ref_pos_m: self.ref_pose.world(&self.ground),
            ref_heading_rad: self.ref_pose.heading_rad,
            saturated,
            ..self.last_row
        };
        advance_reference_pose(&mut self.ref_pose, reference, self.wheel_radius_m, self.track_width_m, dt);
        self.cycles += 1;
        self.t_s = self.cycles as f64 * self.cycle.config().period_ms * 1e-3;
        let d = self.plant.drives();
        Sample {
            plant,
            daemon,
            brake_applied: [d[R].brake_applied, d[L].brake_applied],
            supply_v: self.plant.supply_v(),
            open_circuit_v: self.plant.open_circuit_v(),
            state_of_charge: self.plant.state_of_charge(),
            axle_loads: self.plant.axle_loads(),
            wheel_lift_m: self.plant.wheel_lift_m(),
            winding_temp_c: self.plant.winding_temp_c(),
            seat: self.plant.seat().map(|s| (s.angle_deg, s.any_moving())),
        }
    }

    /// Runs `n` periods.
    pub fn run(&mut self, n: usize) -> Vec<Sample> {
        (0..n).map(|_| self.step()).collect()
    }
}

/// Integrates the ideal (reference) pose over one step (midpoint heading).
fn advance_reference_pose(pose: &mut Pose, omega: [f64; 2], r: f64, track: f64, dt: f64) {
    let v = 0.5 * r * (omega[R] + omega[L]);
    let w = r / track * (omega[R] - omega[L]);
    let mid = pose.heading_rad + 0.5 * w * dt;
    pose.x_plane_m += v * mid.cos() * dt;
    pose.y_plane_m += v * mid.sin() * dt;
    pose.heading_rad += w * dt;
}

/// What the daemon did in one cycle of a run (the CSV's extra columns).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleStatus {
    /// Supervisor state.
    pub state: SupervisorState,
    /// Fault code.
    pub fault: FaultCode,
    /// Enable sent to the drives.
    pub enable: bool,
    /// Each wheel's parking brake holds `[R, L]`.
    pub brake_applied: [bool; 2],
    /// The daemon's estimated wheel speed `[R, L]`, rad/s.
    pub omega_estimated_rad_s: [f64; 2],
    /// The battery's true voltage (the emulator's), V.
    pub supply_v: f64,
    /// The battery's true open-circuit voltage, V.
    pub open_circuit_v: f64,
    /// What the daemon's battery monitor said.
    pub battery: epw_cycle::battery::BatteryStatus,
    /// What inhibited driving.
    pub inhibit: can_proto::InhibitFlags,
    /// The active drive profile.
    pub profile: usize,
}

impl From<&Sample> for CycleStatus {
    fn from(s: &Sample) -> CycleStatus {
        CycleStatus {
            state: s.daemon.state,
            fault: s.daemon.fault,
            enable: s.daemon.enable,
            brake_applied: s.brake_applied,
            omega_estimated_rad_s: s.omega_estimated_rad_s(),
            supply_v: s.supply_v,
            open_circuit_v: s.open_circuit_v,
            battery: s.daemon.battery,
            inhibit: s.daemon.inhibit,
            profile: s.daemon.profile,
        }
    }
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// The controller.
    pub kind: ControllerKind,
    /// The control period, s.
    pub dt_s: f64,
    /// One row per cycle: the world's state with the daemon's reference.
    pub rows: Vec<Row>,
    /// One per row: what the daemon did (empty for runs not simulated here).
    pub status: Vec<CycleStatus>,
    /// Cycles whose controller output was refused (the cycle's
    /// `controller_invalid` counter).
    pub rejected_steps: u64,
}

/// Runs `kind` through the scenario with the shipped daemon settings and
/// the emulator's defaults (no wire pacing: the in-memory bus has none).
pub fn run(s: &Scenario, kind: ControllerKind) -> SimRun {
    run_with(s, DaemonSetup::for_scenario(s, kind), PlantConfig::default(), false, |_, _| {}).unwrap_or_else(|e| panic!("scenario: {e}"))
}

/// Runs the scenario with `setup`, calling `on_cycle` with each sample and
/// the lockstep (with `tap`, the bus is tapped from the first cycle on, for
/// [`Lockstep::drain_tap`]).
pub fn run_with(
    s: &Scenario,
    setup: DaemonSetup,
    plant_cfg: PlantConfig,
    tap: bool,
    mut on_cycle: impl FnMut(&Sample, &mut Lockstep),
) -> Result<SimRun, ScenarioError> {
    let mut ls = Lockstep::with_setup(s, setup, plant_cfg)?;
    if tap {
        ls.tap();
    }
    let dt = ls.period_s();
    let steps = (s.duration_s / dt).round() as usize;
    let mut rows = Vec::with_capacity(steps);
    let mut status = Vec::with_capacity(steps);
    for _ in 0..steps {
        let x = ls.step();
        on_cycle(&x, &mut ls);
        rows.push(x.plant);
        status.push(CycleStatus::from(&x));
    }
    Ok(SimRun { kind: setup.cycle.controller, dt_s: dt, rows, status, rejected_steps: ls.cycle.counters().controller_invalid })
}
