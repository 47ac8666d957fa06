//! `[inputs]`: the alternative input modules' timeouts, the switches'
//! debounce, the sip-and-puff calibration, the head array's deadband, the
//! latched drive's timeout, scanning's step; and each profile's `input`
//! and `drive` (which input drives, and how), checked together: a profile
//! may not latch (or scan, which latches) without a stop switch.

use can_proto::{DriveMode, InputKind};
use epw_model::check::KeyError;
use serde::{Deserialize, Serialize};

/// `[inputs]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputsConfig {
    /// The user's stop switch is wired to the alternative input module (a
    /// normally closed contact: open, pressed or broken, is a stop). Latched
    /// drive and scanning need it.
    pub stop_switch: bool,
    /// A SwitchInput older than this is silent (a stop), ms.
    pub switch_timeout_ms: f64,
    /// A SipPuffInput older than this is silent, ms.
    pub sip_puff_timeout_ms: f64,
    /// A HeadArrayInput older than this is silent, ms.
    pub head_array_timeout_ms: f64,
    /// A switch press counts once read this long, ms (a release at once).
    pub debounce_ms: f64,
    /// A sip or puff's class counts once steady this long, ms.
    pub sip_puff_settle_ms: f64,
    /// The sensor's reading at rest, Pa (the user's calibration).
    pub sip_puff_neutral_pa: f64,
    /// A puff from this is soft (turn right), Pa above neutral.
    pub puff_soft_pa: f64,
    /// A puff from this is hard (forward), Pa above neutral.
    pub puff_hard_pa: f64,
    /// A sip from this is soft (turn left), Pa below neutral.
    pub sip_soft_pa: f64,
    /// A sip from this is hard (reverse; the cancel of a latched drive),
    /// Pa below neutral.
    pub sip_hard_pa: f64,
    /// A head-array pad below this is not pressed, 0-1 (the rest rescaled
    /// to 0-1).
    pub head_deadband: f64,
    /// A latched drive ends this long after it was latched or last renewed
    /// (its direction pressed again), s.
    pub latch_timeout_s: f64,
    /// Scanning offers each direction for this long, ms.
    pub scan_step_ms: f64,
}

impl Default for InputsConfig {
    fn default() -> Self {
        InputsConfig::DEFAULT
    }
}

impl InputsConfig {
    /// The shipped values (config/epwd.toml's `[inputs]`).
    pub const DEFAULT: InputsConfig = InputsConfig {
        stop_switch: false,
        switch_timeout_ms: 100.0,
        sip_puff_timeout_ms: 100.0,
        head_array_timeout_ms: 100.0,
        debounce_ms: 20.0,
        sip_puff_settle_ms: 150.0,
        sip_puff_neutral_pa: 0.0,
        puff_soft_pa: 500.0,
        puff_hard_pa: 2000.0,
        sip_soft_pa: 500.0,
        sip_hard_pa: 2000.0,
        head_deadband: 0.1,
        latch_timeout_s: 60.0,
        scan_step_ms: 1500.0,
    };

    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_in_range(&[
            ("switch_timeout_ms", self.switch_timeout_ms, 40.0, 500.0),
            ("sip_puff_timeout_ms", self.sip_puff_timeout_ms, 40.0, 500.0),
            ("head_array_timeout_ms", self.head_array_timeout_ms, 40.0, 500.0),
            ("debounce_ms", self.debounce_ms, 0.0, 200.0),
            ("sip_puff_settle_ms", self.sip_puff_settle_ms, 0.0, 1000.0),
            ("sip_puff_neutral_pa", self.sip_puff_neutral_pa, -2000.0, 2000.0),
            ("puff_soft_pa", self.puff_soft_pa, 50.0, 15000.0),
            ("puff_hard_pa", self.puff_hard_pa, 100.0, 18000.0),
            ("sip_soft_pa", self.sip_soft_pa, 50.0, 15000.0),
            ("sip_hard_pa", self.sip_hard_pa, 100.0, 18000.0),
            ("head_deadband", self.head_deadband, 0.0, 0.5),
            ("latch_timeout_s", self.latch_timeout_s, 1.0, 600.0),
            ("scan_step_ms", self.scan_step_ms, 300.0, 10000.0),
        ])?;
        for (hard, soft, h, s) in [
            ("puff_hard_pa", "puff_soft_pa", self.puff_hard_pa, self.puff_soft_pa),
            ("sip_hard_pa", "sip_soft_pa", self.sip_hard_pa, self.sip_soft_pa),
        ] {
            if h < 1.5 * s {
                return Err(KeyError::new(hard, format!("must be at least 1.5 × {soft} ({}) to tell hard from soft (got {h})", 1.5 * s)));
            }
        }
        Ok(())
    }

    /// The silence bound of an input kind's frames, s (the joystick's is the
    /// supervisor's `joystick_timeout_ms`, given).
    pub fn timeout_s(&self, kind: InputKind, joystick_timeout_ms: f64) -> f64 {
        1e-3 * match kind {
            InputKind::Joystick => joystick_timeout_ms,
            InputKind::Switches => self.switch_timeout_ms,
            InputKind::SipPuff => self.sip_puff_timeout_ms,
            InputKind::HeadArray => self.head_array_timeout_ms,
        }
    }
}

/// Which input drives in a profile, and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProfileInput {
    /// The input.
    pub kind: InputKind,
    /// How it drives.
    pub mode: DriveMode,
}

impl Default for ProfileInput {
    fn default() -> Self {
        ProfileInput { kind: InputKind::Joystick, mode: DriveMode::Proportional }
    }
}

impl ProfileInput {
    /// From a profile's `input` and `drive` as written (each may be
    /// absent: the joystick, and the input's usual mode), checked against
    /// `[inputs]`; errors name the key under `key` (`profiles[i]`).
    pub fn parse(input: Option<&str>, drive: Option<&str>, inputs: &InputsConfig, key: &str) -> Result<ProfileInput, KeyError> {
        let kind = match input.unwrap_or("joystick") {
            "joystick" => InputKind::Joystick,
            "switches" => InputKind::Switches,
            "sip_puff" => InputKind::SipPuff,
            "head_array" => InputKind::HeadArray,
            other => {
                return Err(KeyError::new(
                    format!("{key}.input"),
                    format!("must be joystick, switches, sip_puff or head_array (got {other:?})"),
                ));
            }
        };
        let usual = match kind {
            InputKind::Joystick | InputKind::HeadArray => "proportional",
            InputKind::Switches | InputKind::SipPuff => "momentary",
        };
        let mode = match drive.unwrap_or(usual) {
            "proportional" => DriveMode::Proportional,
            "momentary" => DriveMode::Momentary,
            "latched" => DriveMode::Latched,
            "scanning" => DriveMode::Scanning,
            other => {
                return Err(KeyError::new(
                    format!("{key}.drive"),
                    format!("must be proportional, momentary, latched or scanning (got {other:?})"),
                ));
            }
        };
        let allowed: &[DriveMode] = match kind {
            InputKind::Joystick | InputKind::HeadArray => &[DriveMode::Proportional],
            InputKind::Switches => &[DriveMode::Momentary, DriveMode::Latched, DriveMode::Scanning],
            InputKind::SipPuff => &[DriveMode::Momentary, DriveMode::Latched],
        };
        if !allowed.contains(&mode) {
            let names: Vec<String> = allowed.iter().map(|m| m.name().to_lowercase()).collect();
            return Err(KeyError::new(
                format!("{key}.drive"),
                format!("{} drives {} (got {:?})", input.unwrap_or("joystick"), names.join(" or "), drive.unwrap_or(usual)),
            ));
        }
        if matches!(mode, DriveMode::Latched | DriveMode::Scanning) && !inputs.stop_switch {
            return Err(KeyError::new(
                format!("{key}.drive"),
                format!(
                    "{} needs the user's stop switch: set [inputs] stop_switch = true once one is wired to the input module",
                    drive.unwrap_or(usual)
                ),
            ));
        }
        Ok(ProfileInput { kind, mode })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_choose_an_input_and_a_mode_it_has() {
        let c = InputsConfig::default();
        let ok = |i, d| ProfileInput::parse(i, d, &c, "profiles[2]");
        assert_eq!(ok(None, None).unwrap(), ProfileInput::default());
        assert_eq!(ok(Some("switches"), None).unwrap(), ProfileInput { kind: InputKind::Switches, mode: DriveMode::Momentary });
        assert_eq!(ok(Some("head_array"), None).unwrap().mode, DriveMode::Proportional);
        assert_eq!(ok(Some("mouse"), None).unwrap_err().key, "profiles[2].input");
        assert_eq!(ok(Some("joystick"), Some("latched")).unwrap_err().key, "profiles[2].drive");
        assert_eq!(ok(Some("sip_puff"), Some("scanning")).unwrap_err().key, "profiles[2].drive");
        assert_eq!(ok(Some("switches"), Some("cruise")).unwrap_err().key, "profiles[2].drive");
        // Latching without a stop switch is refused at load.
        let e = ok(Some("switches"), Some("latched")).unwrap_err();
        assert!(e.key == "profiles[2].drive" && e.reason.contains("stop switch"), "{e:?}");
        assert_eq!(ok(Some("sip_puff"), Some("latched")).unwrap_err().key, "profiles[2].drive");
        let wired = InputsConfig { stop_switch: true, ..c };
        assert_eq!(ProfileInput::parse(Some("switches"), Some("scanning"), &wired, "p").unwrap().mode, DriveMode::Scanning);
    }

    #[test]
    fn bad_inputs_are_refused_by_key() {
        let c = InputsConfig::default();
        assert!(c.validate().is_ok());
        assert_eq!(InputsConfig { debounce_ms: -1.0, ..c }.validate().unwrap_err().key, "debounce_ms");
        assert_eq!(InputsConfig { puff_hard_pa: 600.0, ..c }.validate().unwrap_err().key, "puff_hard_pa");
        assert_eq!(InputsConfig { scan_step_ms: f64::NAN, ..c }.validate().unwrap_err().key, "scan_step_ms");
    }
}
