//! Integration tests live in `tests/tests/`:
//!
//! - `inprocess.rs`: the daemon's scan cycle and the plant emulator in one
//!   process, in lockstep over an in-memory bus (deterministic, fast). Put
//!   new closed-loop and fault tests that need no kernel here.
//!
//! - `vcan.rs` (feature `vcan`): `epwd`, `epw-plant` and `candump` as
//!   processes on a real kernel CAN interface, `vcan0`. `cargo xtask test`
//!   turns the feature on where it has made the interface (natively, or in
//!   the PREEMPT_RT guest). Put new tests that need the kernel's CAN stack,
//!   separate processes or candump there.
//!
//! This library holds the shared harness.

pub mod jitter;
pub mod procs;
pub mod wire;

use can_bus::{MemBus, MemHub};
use epw_model::Ground;
use epw_model::trace::Row;
use epw_plant::{Emulator, PlantConfig};
use epwd::cycle::{CycleConfig, CycleOutput, ScanCycle, TimingInput};
use epwd::sim::Scenario;

/// The daemon's cycle and the emulator on one in-memory bus.
pub struct Lockstep {
    /// The daemon's scan cycle.
    pub cycle: ScanCycle,
    /// The emulator.
    pub plant: Emulator,
    /// The daemon's bus endpoint.
    pub daemon_bus: MemBus,
    /// The emulator's bus endpoint.
    pub plant_bus: MemBus,
    /// The hub (for injecting traffic).
    pub hub: MemHub,
    /// Time, s.
    pub t_s: f64,
    /// What the daemon is told about timing and requests each cycle.
    pub timing: TimingInput,
}

/// One lockstep period: the emulator's row and the daemon's output.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// The plant's state (true speeds, positions).
    pub plant: Row,
    /// What the daemon did.
    pub daemon: CycleOutput,
}

impl Lockstep {
    /// A run of `scenario` with the daemon configured by `cycle_cfg`.
    pub fn new(scenario: &Scenario, cycle_cfg: CycleConfig, plant_cfg: PlantConfig) -> Lockstep {
        let hub = MemHub::new(4096);
        let daemon_bus = hub.endpoint();
        let plant_bus = hub.endpoint();
        let faults = epw_plant::config::faults_from_scenario(&scenario.faults, scenario.duration_s).expect("scenario faults");
        let plant = Emulator::new(plant_cfg, scenario.params, Ground::FLAT, Some(scenario.base.clone()), faults);
        let cycle = ScanCycle::new(cycle_cfg, scenario.params, scenario.shaping, scenario.clf, Default::default());
        Lockstep { cycle, plant, daemon_bus, plant_bus, hub, t_s: 0.0, timing: TimingInput::default() }
    }

    /// One period: the emulator, then the daemon.
    pub fn step(&mut self) -> Sample {
        let plant = self.plant.step(&mut self.plant_bus);
        let daemon = self.cycle.step(&mut self.daemon_bus, self.t_s, self.timing);
        self.t_s += self.cycle.config().period_s();
        Sample { plant, daemon }
    }

    /// Runs `n` periods.
    pub fn run(&mut self, n: usize) -> Vec<Sample> {
        (0..n).map(|_| self.step()).collect()
    }
}
