//! The emulator's own settings (`config/plant.toml`), declared once with
//! their validation; scenario faults (`[[fault]]`) checked here too.

use epw_model::check::KeyError;

use epw_model::scenario::{ScenarioError, from_value};
use serde::{Deserialize, Serialize};

/// How the emulated devices behave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Control period: feedback frames and plant steps, ms.
    pub period_ms: f64,
    /// RK4 sub-steps per period.
    pub substeps: u32,
    /// A drive's watchdog: no valid command for this long gives zero volts, ms.
    pub command_timeout_ms: f64,
    /// Encoder counts per wheel revolution.
    pub counts_per_rev: u32,
    /// Current measurement quantum, A (the wire carries 1 mA).
    pub current_quantum_a: f64,
    /// Standard deviation of the current measurement noise, A.
    pub current_noise_a: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// The drive's own over-current trip level, A.
    pub drive_over_current_a: f64,
    /// Joystick frame period, ms.
    pub joystick_period_ms: f64,
    /// Inclinometer frame period, ms.
    pub inclinometer_period_ms: f64,
    /// PlantTruth frame period, ms.
    pub truth_period_ms: f64,
    /// Heartbeat period, ms.
    pub heartbeat_period_ms: f64,
    /// Pace what it sends as a 1 Mbit/s wire would (vcan has no bit rate).
    pub pace_bus: bool,
    /// Holding torque of each wheel's electromagnetic parking brake, which
    /// engages whenever that drive's bridge is off (Enable off, watchdog), N·m;
    /// 0 for no brake.
    pub brake_torque_nm: f64,
    /// Time from a bridge switching off to its brake holding, ms (real
    /// electromagnetic brakes: 50-200 ms; 0 holds at once).
    pub brake_engage_ms: f64,
    /// Time from a bridge switching on to its brake letting go, ms; the
    /// brake drags until then.
    pub brake_release_ms: f64,
    /// A constant offset on the measured current, A (a sensor's zero error).
    pub current_offset_a: f64,
    /// Time from a drive sampling its encoder and current to its
    /// MotorFeedback reaching the bus, ms (sent at the first emulator period
    /// at or after it: whole periods).
    pub feedback_delay_ms: f64,
    /// A further random delay, uniform in [0, this), ms; a drive's frames
    /// keep their order.
    pub feedback_jitter_ms: f64,
    /// The battery's internal resistance, Ω: the bridges' supply sags by
    /// this times the battery current.
    pub battery_internal_resistance_ohm: f64,
    /// State of charge, 0-1: the open-circuit voltage is
    /// `battery_v × (0.9 + 0.1 × soc)` (24 V full, 21.6 V empty for Table 1).
    pub battery_state_of_charge: f64,
    /// The battery's capacity, Ah: the state of charge falls by the charge
    /// drawn (and rises by what regeneration returns); 0 keeps it where
    /// `battery_state_of_charge` sets it.
    pub battery_capacity_ah: f64,
    /// DriveSupply (each drive's measured battery voltage) period, ms.
    pub supply_period_ms: f64,
    /// DriveInhibit (the joystick module's inhibit inputs) period, ms.
    pub inhibit_period_ms: f64,
    /// The drive wheels are off the ground (the chair on blocks, as for the
    /// first stage of `epw commission`): the wheels turn free, the chassis
    /// stays put.
    pub on_blocks: bool,
    /// What the drive boards speak: `epw`, the native contract (VoltageCommand
    /// in, MotorFeedback and DriveSupply out), or `cia402`, CANopen CiA 402
    /// drives in cyclic synchronous torque (plant-emulator/src/cia402, its EDS
    /// in eds/), which close their own current loop.
    pub drives: DriveProtocol,
}

/// The drive boards' protocol (the daemon's `[drives] protocol` is the same enum).
pub use can_proto::canopen::DriveProtocol;

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            period_ms: 1.0,
            substeps: 4,
            command_timeout_ms: 20.0,
            counts_per_rev: can_proto::defs::COUNTS_PER_REV,
            current_quantum_a: 0.001,
            current_noise_a: 0.0,
            seed: 1,
            drive_over_current_a: 30.0,
            joystick_period_ms: 10.0,
            inclinometer_period_ms: 10.0,
            truth_period_ms: 20.0,
            heartbeat_period_ms: 100.0,
            pace_bus: true,
            brake_torque_nm: 40.0,
            brake_engage_ms: 0.0,
            brake_release_ms: 0.0,
            current_offset_a: 0.0,
            feedback_delay_ms: 0.0,
            feedback_jitter_ms: 0.0,
            battery_internal_resistance_ohm: 0.0,
            battery_state_of_charge: 1.0,
            battery_capacity_ah: 0.0,
            supply_period_ms: 10.0,
            inhibit_period_ms: 20.0,
            on_blocks: false,
            drives: DriveProtocol::Epw,
        }
    }
}

impl PlantConfig {
    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        let checks: [(&'static str, f64, f64, f64); 20] = [
            ("brake_torque_nm", self.brake_torque_nm, 0.0, 1000.0),
            ("brake_engage_ms", self.brake_engage_ms, 0.0, 2000.0),
            ("brake_release_ms", self.brake_release_ms, 0.0, 2000.0),
            ("current_offset_a", self.current_offset_a, -10.0, 10.0),
            ("feedback_delay_ms", self.feedback_delay_ms, 0.0, 100.0),
            ("feedback_jitter_ms", self.feedback_jitter_ms, 0.0, 100.0),
            ("battery_internal_resistance_ohm", self.battery_internal_resistance_ohm, 0.0, 2.0),
            ("battery_state_of_charge", self.battery_state_of_charge, 0.0, 1.0),
            ("period_ms", self.period_ms, 0.1, 10.0),
            ("command_timeout_ms", self.command_timeout_ms, 1.0, 10_000.0),
            ("current_quantum_a", self.current_quantum_a, 0.0, 1.0),
            ("current_noise_a", self.current_noise_a, 0.0, 10.0),
            ("drive_over_current_a", self.drive_over_current_a, 0.1, 1000.0),
            ("joystick_period_ms", self.joystick_period_ms, self.period_ms, 10_000.0),
            ("inclinometer_period_ms", self.inclinometer_period_ms, self.period_ms, 10_000.0),
            ("truth_period_ms", self.truth_period_ms, self.period_ms, 10_000.0),
            ("heartbeat_period_ms", self.heartbeat_period_ms, self.period_ms, 10_000.0),
            ("battery_capacity_ah", self.battery_capacity_ah, 0.0, 10_000.0),
            ("supply_period_ms", self.supply_period_ms, self.period_ms, 10_000.0),
            ("inhibit_period_ms", self.inhibit_period_ms, self.period_ms, 10_000.0),
        ];
        epw_model::check::all_in_range(&checks)?;
        if !(1..=100).contains(&self.substeps) {
            return Err(KeyError::new("substeps", format!("must be in [1, 100] (got {})", self.substeps)));
        }
        if self.counts_per_rev < 16 {
            return Err(KeyError::new("counts_per_rev", format!("must be at least 16 (got {})", self.counts_per_rev)));
        }
        Ok(())
    }

    /// This configuration with a scenario's `[plant]` keys over it (the
    /// Table 1 keys are the model's: see `epw_model::scenario::Scenario::
    /// world`); the result is checked, errors name `plant.<key>`.
    pub fn with_overrides(&self, plant: &PlantOverrides) -> Result<PlantConfig, ScenarioError> {
        if plant.is_empty() {
            return Ok(*self);
        }
        let c = plant.overlay(self);
        c.validate().map_err(|e| e.within("plant"))?;
        Ok(c)
    }

    /// Parses the emulator's config file: its settings, and its `[plant]`
    /// table of Table 1 keys that make the emulated chair differ from the
    /// scenario's (or Table 1's) parameters.
    pub fn parse_file(text: &str) -> Result<(PlantConfig, toml::Table), ScenarioError> {
        let mut table: toml::Table = epw_model::scenario::parse_toml(text)?;
        let world = match table.remove("plant") {
            None => toml::Table::new(),
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(ScenarioError { file: None, key: "plant".into(), reason: "must be a table of Table 1 keys".into() }),
        };
        let (_, rest) = epw_model::scenario::world_params(&epw_model::Params::default(), &world)?;
        if let Some(k) = rest.keys().next() {
            return Err(ScenarioError {
                file: None,
                key: format!("plant.{k}"),
                reason: "not a Table 1 key (the emulator's own settings are top-level keys in this file)".into(),
            });
        }
        let c: PlantConfig = from_value(toml::Value::Table(table), "")?;
        c.validate()?;
        Ok((c, world))
    }

    /// Parses `config/plant.toml` text.
    pub fn parse(text: &str) -> Result<PlantConfig, ScenarioError> {
        let c: PlantConfig = epw_model::scenario::parse_toml(text)?;
        c.validate()?;
        Ok(c)
    }
}

/// A scenario's `[plant]` keys for the emulator, typed: each one given
/// replaces that setting of the configuration a run starts from (the
/// defaults, or `epw-plant --config`'s file). One field per [`PlantConfig`]
/// field, in its order (a test checks the two name the same keys), so an
/// unknown key is refused with the same list of known ones.
macro_rules! plant_overrides {
    ($($field:ident: $ty:ty),* $(,)?) => {
        /// A scenario's `[plant]` keys for the emulator (see [`PlantConfig`]
        /// for each one's meaning and unit); `None` leaves it as it is.
        #[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct PlantOverrides {
            $(
                #[doc = concat!("[`PlantConfig::", stringify!($field), "`], when the scenario sets it.")]
                pub $field: Option<$ty>,
            )*
        }

        impl PlantOverrides {
            /// Whether it sets nothing.
            pub fn is_empty(&self) -> bool {
                true $(&& self.$field.is_none())*
            }

            /// `base` with each setting given here over it (not checked).
            fn overlay(&self, base: &PlantConfig) -> PlantConfig {
                let mut c = *base;
                $(if let Some(v) = self.$field { c.$field = v; })*
                c
            }
        }
    };
}

plant_overrides! {
    period_ms: f64,
    substeps: u32,
    command_timeout_ms: f64,
    counts_per_rev: u32,
    current_quantum_a: f64,
    current_noise_a: f64,
    seed: u64,
    drive_over_current_a: f64,
    joystick_period_ms: f64,
    inclinometer_period_ms: f64,
    truth_period_ms: f64,
    heartbeat_period_ms: f64,
    pace_bus: bool,
    brake_torque_nm: f64,
    brake_engage_ms: f64,
    brake_release_ms: f64,
    current_offset_a: f64,
    feedback_delay_ms: f64,
    feedback_jitter_ms: f64,
    battery_internal_resistance_ohm: f64,
    battery_state_of_charge: f64,
    battery_capacity_ah: f64,
    supply_period_ms: f64,
    inhibit_period_ms: f64,
    on_blocks: bool,
    drives: DriveProtocol,
}

impl PlantOverrides {
    /// Whether it gives the battery a resistance, a charge or a capacity.
    pub fn sets_battery(&self) -> bool {
        self.battery_internal_resistance_ohm.is_some() || self.battery_state_of_charge.is_some() || self.battery_capacity_ah.is_some()
    }

    /// Parses a scenario's `[plant]` keys that are not Table 1's; errors
    /// name `plant.<key>`.
    pub fn from_table(plant: toml::Table) -> Result<PlantOverrides, ScenarioError> {
        from_value(toml::Value::Table(plant), "plant")
    }
}

/// Which frames a fault acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// The right drive's feedback.
    FeedbackR,
    /// The left drive's feedback.
    FeedbackL,
    /// Both drives' feedback.
    Feedback,
    /// The joystick.
    Joystick,
    /// The inclinometer.
    Inclinometer,
}

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FaultKind {
    /// Send no feedback from one or both drives.
    DropFeedback {
        /// Which.
        #[serde(default = "feedback_both")]
        target: Target,
    },
    /// Send no joystick frames.
    StopJoystick,
    /// Send frames with a wrong CRC.
    CorruptCrc {
        /// Which.
        target: Target,
    },
    /// Repeat the last alive counter instead of advancing it.
    RepeatCounter {
        /// Which.
        target: Target,
    },
    /// Skip `skip` counter values on each frame.
    SkipCounter {
        /// Which.
        target: Target,
        /// Values skipped each frame.
        #[serde(default = "one")]
        skip: u8,
    },
    /// Send frames one byte short.
    WrongLength {
        /// Which.
        target: Target,
    },
    /// Send no heartbeats.
    StopHeartbeats,
    /// Flood the bus with unrelated frames (identifier 0x555).
    Flood {
        /// Frames per second.
        rate_hz: f64,
    },
    /// Hold a drive in over-current (flag raised, current reported high).
    OverCurrent {
        /// Which drive (`feedback_r` or `feedback_l`).
        target: Target,
    },
    /// Send an EmergencyStop (from the joystick node) throughout.
    EmergencyStop,
    /// A drive faults by itself (its winding too warm, its encoder lost…):
    /// a CiA 402 drive enters Fault and sends this EMCY error code (it
    /// stays in Fault until reset); a native board raises its fault flag
    /// (`over_temperature`) for as long as the fault lasts.
    DriveFault {
        /// Which drive (`feedback_r` or `feedback_l`).
        target: Target,
        /// The EMCY error code (CiA 301 Table 21: 0x4310 motor temperature).
        #[serde(default = "motor_temperature")]
        error_code: u16,
    },
    /// Set drive inhibit inputs (not a fault: the charger plugged in, the
    /// seat raised), on top of those the control socket set.
    Inhibit(InhibitInputs),
    /// Send no DriveInhibit frames.
    StopInhibit,
    /// The alternative input module chatters (docs/driving.md, "Inputs"):
    /// each switch reads the opposite for single frames, never two in a
    /// row (a contact's bounce, sampled at 50 Hz); sip-and-puff reads
    /// single-frame spikes of ±3 kPa; a head array's pads drop to 0 for
    /// single frames.
    InputBounce,
    /// Send no frames from the alternative input module.
    StopInput,
    /// The user's stop switch reads open (its wire broken).
    StopSwitchOpen,
    /// Send no SeatStatus frames (docs/driving.md, "Seating").
    SeatSilent,
    /// The seat's tilt sensor reads 90° (a broken sensor or wire).
    SeatImplausible,
    /// The tilt actuator moves back by itself at its rate (a stuck relay).
    SeatRunaway,
    /// Send no DriveSupply frames.
    StopSupply,
    /// A drive's current sensor dead: it reports 0 A.
    DeadCurrentSensor {
        /// Which drive (`feedback_r` or `feedback_l`).
        target: Target,
    },
    /// A drive's current sensor stuck at what it read when the fault began.
    StuckCurrentSensor {
        /// Which drive.
        target: Target,
    },
    /// A drive's encoder stuck: its count frozen where the fault began.
    StuckEncoder {
        /// Which drive.
        target: Target,
    },
    /// A kerb in front of the drive wheels: each held by up to `torque_nm`
    /// (a friction against its turning, as the parking brake), so a chair
    /// driving into it stalls.
    Kerb {
        /// The most it holds each wheel with, N·m.
        #[serde(default = "kerb_torque_nm")]
        torque_nm: f64,
    },
}

fn motor_temperature() -> u16 {
    0x4310
}

fn kerb_torque_nm() -> f64 {
    100.0
}

/// The joystick module's drive inhibit inputs (those not named are off).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InhibitInputs {
    /// The charger is connected.
    pub charger: bool,
    /// The seat is raised.
    pub seat_raised: bool,
    /// The external input.
    pub external: bool,
}

impl InhibitInputs {
    /// Each input set in either.
    pub fn or(self, o: InhibitInputs) -> InhibitInputs {
        InhibitInputs {
            charger: self.charger | o.charger,
            seat_raised: self.seat_raised | o.seat_raised,
            external: self.external | o.external,
        }
    }

    /// Whether any is set.
    pub fn any(&self) -> bool {
        self.charger || self.seat_raised || self.external
    }
}

fn feedback_both() -> Target {
    Target::Feedback
}
fn one() -> u8 {
    1
}

/// A fault for a while.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// What.
    #[serde(flatten)]
    pub kind: FaultKind,
    /// From, s since the run started.
    pub start_s: f64,
    /// For how long, s.
    pub duration_s: f64,
}

impl Fault {
    /// Whether it acts at `t_s`.
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.start_s + self.duration_s
    }
}

/// Parses and checks a scenario's `[[fault]]` entries.
pub fn faults_from_scenario(entries: Vec<toml::Table>, duration_s: f64) -> Result<Vec<Fault>, ScenarioError> {
    let mut out = Vec::with_capacity(entries.len());
    for (n, t) in entries.into_iter().enumerate() {
        let prefix = format!("fault[{n}]");
        let f: Fault = from_value(toml::Value::Table(t), &prefix)?;
        let bad = |k: &str, r: String| ScenarioError { file: None, key: format!("{prefix}.{k}"), reason: r };
        if !(f.start_s.is_finite() && f.start_s >= 0.0 && f.start_s < duration_s) {
            return Err(bad("start_s", format!("must be within the run, [0, {duration_s}) s (got {})", f.start_s)));
        }
        if !(f.duration_s.is_finite() && f.duration_s > 0.0) {
            return Err(bad("duration_s", format!("must be positive (got {})", f.duration_s)));
        }
        if let FaultKind::Flood { rate_hz } = f.kind
            && !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 20_000.0)
        {
            return Err(bad("rate_hz", format!("must be in (0, 20000] (got {rate_hz})")));
        }
        out.push(f);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_parse_and_refuse() {
        let t: toml::Table = toml::from_str("kind = \"corrupt_crc\"\ntarget = \"joystick\"\nstart_s = 1.0\nduration_s = 2.0").unwrap();
        let f = faults_from_scenario(vec![t], 10.0).unwrap();
        assert_eq!(f[0].kind, FaultKind::CorruptCrc { target: Target::Joystick });
        let t: toml::Table = toml::from_str("kind = \"melt\"\nstart_s = 1.0\nduration_s = 2.0").unwrap();
        let e = faults_from_scenario(vec![t], 10.0).unwrap_err();
        assert!(e.key.starts_with("fault[0]") && e.reason.contains("melt"), "{e}");
        let t: toml::Table = toml::from_str("kind = \"stop_joystick\"\nstart_s = 11.0\nduration_s = 2.0").unwrap();
        assert_eq!(faults_from_scenario(vec![t], 10.0).unwrap_err().key, "fault[0].start_s");
        // The inhibit inputs, as a scenario's fault and as the page's and
        // the control socket's command: those not named are off, an unknown
        // one is refused.
        let t: toml::Table = toml::from_str("kind = \"inhibit\"\nseat_raised = true\nstart_s = 1.0\nduration_s = 2.0").unwrap();
        let f = faults_from_scenario(vec![t], 10.0).unwrap();
        assert_eq!(f[0].kind, FaultKind::Inhibit(InhibitInputs { seat_raised: true, ..InhibitInputs::default() }));
        let c: crate::PlantCommand = serde_json::from_str(r#"{"cmd":"inhibit","charger":true}"#).unwrap();
        assert_eq!(c, crate::PlantCommand::Inhibit(InhibitInputs { charger: true, ..InhibitInputs::default() }));
        assert!(serde_json::from_str::<crate::PlantCommand>(r#"{"cmd":"inhibit","kettle":true}"#).is_err());
        assert!(PlantConfig::parse("period_ms = 0.0").is_err());
        assert_eq!(PlantConfig::parse("nope = 1").unwrap_err().key, "nope");
    }

    #[test]
    fn the_overrides_name_every_setting_and_only_those() {
        // Every key of the configuration is a key of the overrides (an
        // unknown one would be refused), and each replaces its setting.
        let Ok(toml::Value::Table(all)) = toml::Value::try_from(PlantConfig::default()) else { panic!("serialises") };
        let o = PlantOverrides::from_table(all.clone()).unwrap();
        let base = PlantConfig { period_ms: 2.0, seed: 9, pace_bus: false, on_blocks: true, substeps: 7, ..PlantConfig::default() };
        assert_eq!(PlantConfig::default().with_overrides(&o).unwrap(), PlantConfig::default());
        assert_eq!(base.with_overrides(&o).unwrap(), PlantConfig::default(), "each key replaced its setting");
        // One key: only that one changes; a bad value is refused by key.
        let one = PlantOverrides::from_table(toml::from_str("brake_torque_nm = 12").unwrap()).unwrap();
        assert_eq!(base.with_overrides(&one).unwrap(), PlantConfig { brake_torque_nm: 12.0, ..base });
        let bad = PlantOverrides::from_table(toml::from_str("brake_torque_nm = -1.0").unwrap()).unwrap();
        assert_eq!(base.with_overrides(&bad).unwrap_err().key, "plant.brake_torque_nm");
        let e = PlantOverrides::from_table(toml::from_str("kettle = 1").unwrap()).unwrap_err();
        assert_eq!(e.key, "plant.kettle", "{e}");
        assert!(e.reason.contains("period_ms") && e.reason.contains("on_blocks"), "the known keys listed: {e}");
        assert!(PlantOverrides::default().is_empty() && !one.is_empty());
    }
}
