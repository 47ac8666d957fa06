//! The simulator console's engine: the page's runs step the daemon's scan
//! cycle against the emulator ([`Lockstep`]), so the console shows what the
//! chair would do, supervisor and all (`epw console`).

use super::lockstep::{DaemonSetup, Lockstep, SimRun};
use epw_console::session::{EngineFactory, SimEngine};
use epw_control::ControllerKind;
use epw_cycle::profiles::{DriveProfile, ProfileSet};
use epw_model::trace::Row;
use epw_model::{Ground, JoystickPosition};
use epw_plant::scenario::Scenario;
use epw_plant::{PlantCommand, PlantConfig};
use serde_json::json;
use std::sync::Arc;

/// Faults and stops kept for the page's history.
const HISTORY: usize = 20;

/// A lockstep run driven from the page.
pub struct ConsoleEngine {
    ls: Lockstep,
    last_stick: Option<JoystickPosition>,
    /// The scenario with the page's joystick moves as its timeline, for the
    /// response figures.
    scenario: Scenario,
    /// The rows so far (the response figures are measured on them).
    run: SimRun,
    profile_names: Vec<String>,
    /// The last sample's daemon output.
    last: Option<epw_cycle::cycle::CycleOutput>,
    /// Transitions with a cause (stops, faults, inhibits), newest last.
    history: std::collections::VecDeque<serde_json::Value>,
}

impl ConsoleEngine {
    /// The scenario's chair and tuning with `kind`, the shipped daemon
    /// settings, the joystick and loads from the page.
    pub fn new(s: &Scenario, kind: ControllerKind) -> Result<ConsoleEngine, String> {
        // The page's joystick and disturbances replace the scenario's.
        let mut s = s.clone();
        s.joystick.clear();
        s.disturbances.clear();
        // The shipped profiles over the scenario's shaping (the first is
        // the scenario's own), so the page's profile button has somewhere
        // to go; then one for each alternative input (issue 26: the page's
        // switch pad, latched; its pressure slider, momentary; a head
        // array), their modules fitted and the stop switch wired. And the
        // shipped seat, down (the page's seat view).
        let (set, profile_names) =
            ProfileSet::resolve(&s.shaping, &console_profiles(), &CONSOLE_INPUTS).map_err(|e| format!("{}: {}", e.key, e.reason))?;
        if s.seat.is_none() {
            s.seat = Some(epw_plant::scenario::SeatPlay {
                tilt_deg: 0.0,
                recline_deg: 0.0,
                legs_deg: 0.0,
                lift_deg: 0.0,
                request: epw_plant::SeatControl::None,
                request_start_s: 0.0,
                request_duration_s: 0.0,
            });
        }
        let setup = DaemonSetup::for_scenario(&s, kind).with_profiles(set).with_inputs(CONSOLE_INPUTS);
        let mut ls = Lockstep::with_setup(&s, setup, PlantConfig::default()).map_err(|e| e.to_string())?;
        for c in [
            PlantCommand::Switches { forward: false, reverse: false, left: false, right: false, select: false },
            PlantCommand::SipPuff { pressure_pa: 0.0 },
            PlantCommand::HeadArray { back: 0.0, left: 0.0, right: 0.0, mode: false },
        ] {
            ls.plant.apply(c)?;
        }
        let dt_s = ls.period_s();
        let n = (s.duration_s / dt_s).round() as usize;
        Ok(ConsoleEngine {
            ls,
            last_stick: None,
            scenario: s,
            run: SimRun { kind, dt_s, rows: Vec::with_capacity(n.min(4_000_000)), status: Vec::new(), rejected_steps: 0 },
            profile_names,
            last: None,
            history: std::collections::VecDeque::with_capacity(HISTORY + 1),
        })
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
        let _ = self.ls.plant.apply(PlantCommand::Slope { deg, uphill_direction_deg: dir });
    }

    fn rejected_steps(&self) -> u64 {
        self.ls.cycle.counters().controller_invalid
    }

    fn step(&mut self, stick: JoystickPosition, disturbance_nm: [f64; 2]) -> Row {
        if self.last_stick != Some(stick) {
            let _ = self.ls.plant.apply(PlantCommand::Joystick { x: stick.x, y: stick.y });
            self.last_stick = Some(stick);
            // The page's move, as a scenario's timeline would have it.
            let label = JoystickPosition::NAMES.into_iter().find(|n| JoystickPosition::named(n) == Some(stick));
            self.scenario.joystick.push(epw_model::scenario::JoystickEvent { t_s: self.ls.t_s, position: stick, label });
        }
        self.ls.plant.set_external_disturbance(disturbance_nm);
        let x = self.ls.step();
        if let Some(t) = x.daemon.transition
            && t.cause != can_proto::FaultCode::None
        {
            self.history.push_back(json!({"t_s": x.plant.t_s, "from": t.from.name(), "to": t.to.name(), "cause": t.cause.name()}));
            if self.history.len() > HISTORY {
                self.history.pop_front();
            }
        }
        self.last = Some(x.daemon);
        if self.run.rows.len() < self.run.rows.capacity() {
            self.run.rows.push(x.plant);
        }
        x.plant
    }

    fn apply(&mut self, cmd: PlantCommand) -> Result<(), String> {
        self.ls.plant.apply(cmd)
    }

    fn daemon_state(&self) -> Option<(&'static str, &'static str)> {
        let s = self.ls.cycle.supervisor();
        Some((s.state().name(), s.fault().name()))
    }

    fn drive(&self) -> Option<serde_json::Value> {
        let d = self.last?;
        let p = self.ls.plant.status();
        let b = d.battery;
        let num = |v: f64| if v.is_finite() { json!(v) } else { serde_json::Value::Null };
        Some(json!({
            "profile": self.profile_names.get(d.profile).cloned().unwrap_or_else(|| format!("#{}", d.profile)),
            "profiles": self.profile_names,
            "battery": {
                "level": b.level.name(),
                "voltage_v": num(b.measured_v),
                "filtered_v": num(b.filtered_v),
                "speed_ratio": b.speed_fraction,
                "supply_v": p.battery_v,
                "state_of_charge": p.state_of_charge,
            },
            "inhibit": d.inhibit.names().collect::<Vec<_>>(),
            "inputs": p.inhibit,
            "faults": self.history,
            "input": {
                "kind": d.user_input.input.kind.name(),
                "mode": d.user_input.input.mode.name(),
                "latched": d.user_input.latched.name(),
                "scan_offer": d.user_input.scan_offer.name(),
                "stop_switch_open": d.user_input.stop_switch_open,
            },
            "seat": seat_json(&d.seat, self.ls.plant.seat().map(|s| s.angle_deg)),
        }))
    }

    fn responses(&self) -> Option<serde_json::Value> {
        if self.run.rows.is_empty() {
            return None;
        }
        let mut s = self.scenario.clone();
        s.duration_s = self.run.rows.len() as f64 * self.ls.period_s();
        let summary = super::score::summarize(&s, &self.run);
        let t: Vec<serde_json::Value> = summary
            .transitions
            .iter()
            .filter(|t| t.to != "C" || t.t_s > 0.0)
            .map(|t| {
                json!({"t_s": t.t_s, "to": t.to, "response_s": t.response_time_s, "settle_s": t.settling_time_s,
                       "peak_accel_m_s2": t.peak_accel_m_s2, "peak_jerk_m_s3": t.peak_jerk_m_s3})
            })
            .collect();
        Some(json!(t))
    }
}

/// The console's `[inputs]`: the shipped ones with the stop switch wired.
const CONSOLE_INPUTS: epw_cycle::inputs::InputsConfig =
    epw_cycle::inputs::InputsConfig { stop_switch: true, ..epw_cycle::inputs::InputsConfig::DEFAULT };

/// The shipped profiles and one per alternative input.
fn console_profiles() -> Vec<DriveProfile> {
    let mut p = DriveProfile::shipped();
    for (name, input, drive) in
        [("switches", "switches", "latched"), ("sip-and-puff", "sip_puff", "momentary"), ("head-array", "head_array", "proportional")]
    {
        p.push(DriveProfile { input: Some(input.into()), drive: Some(drive.into()), ..DriveProfile::new(name, &[]) });
    }
    p
}

/// The factory `epw console` gives the console.
pub fn engine_factory() -> EngineFactory {
    Arc::new(|s: &Scenario, kind: ControllerKind| ConsoleEngine::new(s, kind).map(|e| Box::new(e) as Box<dyn SimEngine>))
}

/// The page's seat view: the angles as epwd heard them (the world's when
/// none yet), the band's top speed (null: none; 0: locked), what inhibits,
/// each actuator's move.
fn seat_json(r: &epw_cycle::cycle::SeatReport, world: Option<[f64; 4]>) -> serde_json::Value {
    let s = &r.sense;
    let angles = s.angle_deg.or(world);
    json!({
        "angle_deg": angles,
        "cap_m_s": if s.cap_m_s.is_finite() { json!(s.cap_m_s) } else { serde_json::Value::Null },
        "locked": s.locked,
        "silent": s.silent,
        "implausible": s.implausible.map(|f| f.name()),
        "moves": r.moves.map(|m| m.name()),
    })
}
