//! The simulator console's engine: the page's runs step the daemon's scan
//! cycle against the emulator ([`Lockstep`]), so the console shows what the
//! chair would do, supervisor and all (`epwd console`).

use super::lockstep::{DaemonSetup, Lockstep};
use crate::control::ControllerKind;
use epw_control::sim::Scenario;
use epw_model::trace::Row;
use epw_model::{Ground, JoystickPosition};
use epw_plant::console::session::{EngineFactory, SimEngine};
use epw_plant::{Command, PlantConfig};
use std::sync::Arc;

/// A lockstep run driven from the page.
pub struct ConsoleEngine {
    ls: Lockstep,
    last_stick: Option<JoystickPosition>,
}

impl ConsoleEngine {
    /// The scenario's chair and tuning with `kind`, the shipped daemon
    /// settings, the joystick and loads from the page.
    pub fn new(s: &Scenario, kind: ControllerKind) -> Result<ConsoleEngine, String> {
        // The page's joystick and disturbances replace the scenario's.
        let mut s = s.clone();
        s.joystick.clear();
        s.disturbances.clear();
        let ls = Lockstep::with_setup(&s, DaemonSetup::for_scenario(&s, kind), PlantConfig::default()).map_err(|e| e.to_string())?;
        Ok(ConsoleEngine { ls, last_stick: None })
    }
}

impl SimEngine for ConsoleEngine {
    fn time_s(&self) -> f64 {
        self.ls.t_s
    }

    fn dt_s(&self) -> f64 {
        self.ls.period_s()
    }

    fn ground(&self) -> Ground {
        self.ls.plant.plant().ground()
    }

    fn set_ground(&mut self, ground: Ground) {
        let deg = ground.slope_rad.to_degrees();
        let dir = ground.uphill_direction_rad.to_degrees();
        let _ = self.ls.plant.apply(Command::Slope { deg, uphill_direction_deg: dir });
    }

    fn rejected_steps(&self) -> u64 {
        self.ls.cycle.counters().controller_invalid
    }

    fn step(&mut self, stick: JoystickPosition, disturbance_nm: [f64; 2]) -> Row {
        if self.last_stick != Some(stick) {
            let _ = self.ls.plant.apply(Command::Joystick { x: stick.x, y: stick.y });
            self.last_stick = Some(stick);
        }
        self.ls.plant.set_external_disturbance(disturbance_nm);
        self.ls.step().plant
    }

    fn apply(&mut self, cmd: Command) -> Result<(), String> {
        self.ls.plant.apply(cmd)
    }

    fn daemon_state(&self) -> Option<(&'static str, &'static str)> {
        let s = self.ls.cycle.supervisor();
        Some((s.state().name(), s.fault().name()))
    }
}

/// The factory `epwd console` gives the console.
pub fn engine_factory() -> EngineFactory {
    Arc::new(|s: &Scenario, kind: ControllerKind| ConsoleEngine::new(s, kind).map(|e| Box::new(e) as Box<dyn SimEngine>))
}
