//! The simulator's scenario: the model's scenario file plus the controller's
//! `[shaping]` and `[clf]` sections, checked here with the same rules.

use crate::{ClfConfig, ShaperLimits};
pub use epw_model::scenario::{Disturbance, JoystickEvent, Motor, ScenarioError, from_value, parse_toml};
use std::ops::{Deref, DerefMut};
use std::path::Path;

/// A checked scenario with the controller's sections.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The chair, ground, timeline and disturbances.
    pub base: epw_model::scenario::Scenario,
    /// Reference shaping limits.
    pub shaping: ShaperLimits,
    /// CLF tuning.
    pub clf: ClfConfig,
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
    pub fn parse_in(text: &str, dir: Option<&Path>) -> Result<Scenario, ScenarioError> {
        let base = epw_model::scenario::Scenario::parse_in(text, dir)?;
        let shaping: ShaperLimits = from_value(toml::Value::Table(base.shaping.clone()), "shaping")?;
        shaping.validate().map_err(|(k, r)| ScenarioError { file: None, key: format!("shaping.{k}"), reason: r })?;
        let clf: ClfConfig = from_value(toml::Value::Table(base.clf.clone()), "clf")?;
        clf.validate().map_err(|(k, r)| ScenarioError { file: None, key: format!("clf.{k}"), reason: r })?;
        crate::stability::check(
            &base.params,
            &clf,
            base.dt_s(),
            crate::stability::FEEDBACK_PERIOD_S,
            crate::stability::DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S,
        )
        .map_err(|(k, r)| ScenarioError { file: None, key: k.into(), reason: r })?;
        Ok(Scenario { base, shaping, clf })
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
}
