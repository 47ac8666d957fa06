//! The simulator's scenario, typed once: the model's part (the chair, the
//! world, the ground, the timeline, the disturbances), the controller's
//! `[shaping]` and `[clf]`, the emulator's `[plant]` keys and the
//! `[[fault]]` entries, each parsed into its type and checked as its crate
//! checks it, naming the key. Loading ends here: no raw TOML is kept, and
//! nothing downstream parses a section again.
//!
//! It lives in the emulator's crate because this is the lowest crate that
//! knows every section (the controller's types come from `epw-control`,
//! which the service links and which knows nothing of the simulator).

use crate::config::{Fault, PlantOverrides, faults_from_scenario};
use epw_control::{ClfConfig, ShaperLimits};
pub use epw_model::scenario::{Disturbance, JoystickEvent, Motor, ScenarioError, from_value, parse_toml};
use std::ops::{Deref, DerefMut};
use std::path::Path;

/// A checked scenario, every section typed.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The chair, ground, timeline and disturbances.
    pub base: epw_model::scenario::Scenario,
    /// Reference shaping limits (`[shaping]`).
    pub shaping: ShaperLimits,
    /// CLF tuning (`[clf]`).
    pub clf: ClfConfig,
    /// The emulator's settings the scenario sets (`[plant]` less its
    /// Table 1 keys, which are [`epw_model::scenario::Scenario::world`]'s).
    pub plant: PlantOverrides,
    /// The faults to inject (`[[fault]]`), checked against the run's length.
    pub faults: Vec<Fault>,
    /// The alternative input that drives (`[input]`): the emulator plays
    /// the joystick timeline through it, the daemon's one profile is
    /// driven by it. `None`: the joystick.
    pub input: Option<InputPlay>,
    /// The seat module (`[seat]`): fitted at its angles, the user's seat
    /// control held over a window; the daemon's `[seating]` enabled.
    /// `None`: no seat module.
    pub seat: Option<SeatPlay>,
}

/// `[seat]`: the seat module at these angles (degrees, within the shipped
/// actuators' travel), and a seat control the user holds from
/// `request_start_s` for `request_duration_s`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeatPlay {
    /// Tilt.
    #[serde(default)]
    pub tilt_deg: f64,
    /// Recline.
    #[serde(default)]
    pub recline_deg: f64,
    /// Leg rests.
    #[serde(default)]
    pub legs_deg: f64,
    /// Lift.
    #[serde(default)]
    pub lift_deg: f64,
    /// The control held (`none` unless set).
    #[serde(default)]
    pub request: crate::SeatControl,
    /// When it is pressed, s.
    #[serde(default)]
    pub request_start_s: f64,
    /// How long it is held, s.
    #[serde(default)]
    pub request_duration_s: f64,
}

impl SeatPlay {
    /// `[tilt, recline, legs, lift]`.
    pub fn angles(&self) -> [f64; 4] {
        [self.tilt_deg, self.recline_deg, self.legs_deg, self.lift_deg]
    }
}

/// `[input]`: an alternative input module plays the joystick timeline
/// (docs/driving.md, "Inputs"), and the joystick module holds full
/// right whenever the timeline deflects (a decoy: the chair must never follow it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputPlay {
    /// The module.
    pub kind: InputModule,
    /// Latched drive (a press latches, the timeline's centre is a cancel:
    /// select, or a hard sip); momentary otherwise (held while the
    /// timeline deflects). The head array is always proportional.
    #[serde(default)]
    pub latched: bool,
    /// The user's stop switch is wired (`[inputs] stop_switch`).
    #[serde(default)]
    pub stop_switch: bool,
}

/// An alternative input module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputModule {
    /// A switch array.
    Switches,
    /// A sip-and-puff sensor.
    SipPuff,
    /// A head array.
    HeadArray,
}

impl InputModule {
    /// Its name in a profile's `input`.
    pub fn profile_name(self) -> &'static str {
        match self {
            InputModule::Switches => "switches",
            InputModule::SipPuff => "sip_puff",
            InputModule::HeadArray => "head_array",
        }
    }
}

impl Deref for Scenario {
    type Target = epw_model::scenario::Scenario;
    fn deref(&self) -> &Self::Target {
        &self.base
    }
}

impl DerefMut for Scenario {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.base
    }
}

/// Reads a file, naming it in any error.
pub fn read_file(path: &Path) -> Result<String, ScenarioError> {
    std::fs::read_to_string(path).map_err(|e| ScenarioError {
        file: Some(path.to_path_buf()),
        key: String::new(),
        reason: format!("cannot read: {e}"),
    })
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        Scenario::parse_in(&read_file(path)?, path.parent()).map_err(|e| ScenarioError { file: Some(path.to_path_buf()), ..e })
    }

    /// Parses and checks scenario text.
    pub fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse_in(text, None)
    }

    /// Parses and checks scenario text, a `joystick_trace` relative to `dir`.
    /// The sections are checked in the order a reader meets the errors:
    /// the model's keys, `[shaping]`, `[clf]` (and the CLF's stability at
    /// the control rate), `[[fault]]`, then the emulator's `[plant]` keys.
    pub fn parse_in(text: &str, dir: Option<&Path>) -> Result<Scenario, ScenarioError> {
        let (base, sections) = epw_model::scenario::Scenario::parse_parts(text, dir)?;
        let shaping: ShaperLimits = from_value(toml::Value::Table(sections.shaping), "shaping")?;
        shaping.validate().map_err(|e| e.within("shaping"))?;
        let clf: ClfConfig = from_value(toml::Value::Table(sections.clf), "clf")?;
        clf.validate().map_err(|e| e.within("clf"))?;
        epw_control::stability::check(
            &base.params,
            &clf,
            base.dt_s(),
            epw_control::stability::FEEDBACK_PERIOD_S,
            epw_control::stability::DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S,
        )?;
        let faults = faults_from_scenario(sections.faults, base.duration_s)?;
        let input = if sections.input.is_empty() {
            None
        } else {
            let i: InputPlay = from_value(toml::Value::Table(sections.input), "input")?;
            if i.latched && (i.kind == InputModule::HeadArray || !i.stop_switch) {
                return Err(ScenarioError {
                    file: None,
                    key: "input.latched".into(),
                    reason: "latched drive is for switches and sip-and-puff, with the stop switch wired (stop_switch = true)".into(),
                });
            }
            Some(i)
        };
        let seat = if sections.seat.is_empty() {
            None
        } else {
            let p: SeatPlay = from_value(toml::Value::Table(sections.seat), "seat")?;
            crate::seat::check_angles(p.angles()).map_err(|(key, reason)| ScenarioError {
                file: None,
                key: format!("seat.{key}"),
                reason,
            })?;
            for (key, v) in [("request_start_s", p.request_start_s), ("request_duration_s", p.request_duration_s)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(ScenarioError { file: None, key: format!("seat.{key}"), reason: format!("must be 0 or more (got {v})") });
                }
            }
            Some(p)
        };
        let plant = PlantOverrides::from_table(sections.plant)?;
        // What the emulator will run with, checked now (over its defaults;
        // a run over another configuration checks its own again).
        crate::PlantConfig::default().with_overrides(&plant)?;
        Ok(Scenario { base, shaping, clf, plant, faults, input, seat })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_sections_are_checked() {
        let e = Scenario::parse("duration_s = 1.0\n[shaping]\nmax_forward_m_s = -1.0\n").unwrap_err();
        assert_eq!(e.key, "shaping.max_forward_m_s");
        let e = Scenario::parse("duration_s = 1.0\n[clf]\nbogus = 1\n").unwrap_err();
        assert_eq!(e.key, "clf.bogus", "{e}");
        let s = Scenario::parse("duration_s = 1.0\n[shaping]\nmax_forward_m_s = 0.3\n").unwrap();
        assert_eq!(s.shaping.max_forward_m_s, 0.3);
        // Issue 13 item 1: the pair that oscillated at 200 Hz is refused.
        let e = Scenario::parse("duration_s = 1.0\ncontrol_rate_hz = 200.0\n[clf]\nobserver_bandwidth_rad_s = 600.0\n").unwrap_err();
        assert_eq!(e.key, "clf.observer_bandwidth_rad_s", "{e}");
    }

    #[test]
    fn every_section_is_typed_once_at_loading() {
        let s = Scenario::parse(
            "duration_s = 10.0\n[plant]\nmass_kg = 120.0\nbrake_torque_nm = 12.0\n\
             [[fault]]\nkind = \"emergency_stop\"\nstart_s = 1.0\nduration_s = 0.5\n",
        )
        .unwrap();
        assert_eq!(s.world.mass_kg, 120.0, "a Table 1 key of [plant] is the world's");
        assert_eq!(s.plant.brake_torque_nm, Some(12.0));
        assert_eq!(s.faults, vec![Fault { kind: crate::FaultKind::EmergencyStop, start_s: 1.0, duration_s: 0.5 }]);
        // Each section's errors, by key, when the file is loaded.
        let e = Scenario::parse("duration_s = 10.0\n[plant]\nbrake_torque_nm = -1.0\n").unwrap_err();
        assert_eq!(e.key, "plant.brake_torque_nm", "{e}");
        let e = Scenario::parse("duration_s = 10.0\n[plant]\nkettle = 1\n").unwrap_err();
        assert_eq!(e.key, "plant.kettle", "{e}");
        let e = Scenario::parse("duration_s = 10.0\n[[fault]]\nkind = \"stop_joystick\"\nstart_s = 11.0\nduration_s = 1.0\n").unwrap_err();
        assert_eq!(e.key, "fault[0].start_s", "{e}");
        // The model alone refuses what it cannot check, naming the section.
        let e = epw_model::scenario::Scenario::parse("duration_s = 1.0\n[clf]\nk = 1.0\n").unwrap_err();
        assert_eq!(e.key, "clf", "{e}");
        let e = epw_model::scenario::Scenario::parse("duration_s = 1.0\n[plant]\nmass_kg = 100.0\n[[fault]]\nkind = \"x\"\n").unwrap_err();
        assert_eq!(e.key, "fault", "Table 1 keys are the model's; the faults are not: {e}");
        assert!(epw_model::scenario::Scenario::parse("duration_s = 1.0\n[plant]\nmass_kg = 100.0\n").is_ok());
    }
}
