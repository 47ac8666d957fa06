//! The daemon's configuration: a TOML file, then `EPWD_` environment
//! overrides (`EPWD_CAN__INTERFACE=can1`, `EPWD_CYCLE__PERIOD_MS=2`), through
//! the `config` crate. Every field has its unit in its name, a default (Table
//! 1 and the simulator's), a range, and unknown keys are refused.

use epw_model::check::KeyError;

use crate::runner::RtConfig;
use epw_control::{ClfConfig, ShaperLimits};
use epw_cycle::battery::BatteryConfig;
use epw_cycle::cycle::CycleConfig;
use epw_cycle::profiles::{DriveProfile, ProfileSet};
use epw_cycle::supervisor::SupervisorConfig;
use epw_model::Params;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The CAN interface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanConfig {
    /// Interface name, e.g. `can0` or `vcan0`.
    pub interface: String,
}

impl Default for CanConfig {
    fn default() -> Self {
        CanConfig { interface: "can0".into() }
    }
}

/// The non-real-time side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServiceConfig {
    /// The status socket, for `epwd status`, `faults`, `reset`, `profile`,
    /// `reload`: open to every local user, each command judged by the
    /// caller's credentials (docs/daemon.md, "Operators and access").
    pub status_socket: PathBuf,
    /// The group whose members may read status, metrics and the fault log
    /// (`""`: root and epwd's user only).
    pub status_group: String,
    /// The group whose members may also `reset`, `profile` and `reload`
    /// (`""`: root and epwd's user only).
    pub control_group: String,
    /// Where logs go: `auto` (journald under systemd, else stderr), `journald`, `stderr`.
    pub log: String,
    /// How long SIGTERM may take before the daemon gives up waiting, s (on
    /// top of the supervisor's stop timeout).
    pub shutdown_grace_s: f64,
    /// Write the metrics to this file every `metrics_interval_s` (mode
    /// 0644, whatever the umask), for a node exporter's textfile collector:
    /// metrics with no network socket, as the unit's `IPAddressDeny=any`
    /// wants. The package's tmpfiles links
    /// `/var/lib/prometheus/node-exporter/epwd.prom` to
    /// `/run/epwd/epwd.prom` (the default). `""` for none.
    pub metrics_textfile: Option<PathBuf>,
    /// The textfile's format: `prometheus` (the text format node_exporter's
    /// textfile collector reads) or `openmetrics`.
    pub metrics_format: String,
    /// How often the textfile is written, s.
    pub metrics_interval_s: f64,
    /// The black-box fault log (`epwd faults` reads it): every fault with
    /// the last 200 ms of cycles, durable across kill -9 and power loss.
    /// Default `/var/lib/epwd/faults.log` (the unit's StateDirectory); `""`
    /// for none.
    pub fault_log: Option<PathBuf>,
    /// The fault log's size cap, bytes: past it the file becomes `<file>.1`.
    pub fault_log_max_bytes: u64,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            status_socket: "/run/epwd/epwd.sock".into(),
            status_group: "epwd-status".into(),
            control_group: "epwd-control".into(),
            log: "auto".into(),
            shutdown_grace_s: 2.0,
            metrics_textfile: Some("/run/epwd/epwd.prom".into()),
            metrics_format: "prometheus".into(),
            metrics_interval_s: 10.0,
            fault_log: Some("/var/lib/epwd/faults.log".into()),
            fault_log_max_bytes: 4 << 20,
        }
    }
}

/// Everything `epwd run` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// The bus.
    pub can: CanConfig,
    /// The scan cycle.
    pub cycle: CycleConfig,
    /// Real-time set-up.
    pub realtime: RtConfig,
    /// Supervisor limits and timeouts.
    pub supervisor: SupervisorConfig,
    /// The wheelchair (Table 1 unless overridden).
    pub params: Params,
    /// Reference shaping: the base of every drive profile.
    pub shaping: ShaperLimits,
    /// CLF tuning.
    pub clf: ClfConfig,
    /// The battery's thresholds.
    pub battery: BatteryConfig,
    /// The service.
    pub service: ServiceConfig,
    /// The drive profiles, each `[shaping]` with the keys it changes; the
    /// first is active at start.
    pub profiles: Vec<DriveProfile>,
    /// Shared control with an autonomy (the ROS 2 bridge: docs/ros2.md).
    pub autonomy: epw_cycle::autonomy::AutonomyConfig,
    /// The alternative inputs: switches, sip-and-puff, a head array, the
    /// stop switch (docs/driving.md, "Inputs").
    pub inputs: epw_cycle::inputs::InputsConfig,
    /// The seat module: its actuators, their speed bands, the memory
    /// positions (docs/driving.md, "Seating").
    pub seating: epw_cycle::seating::SeatingConfig,
    /// The drives' protocol: the native contract or CANopen CiA 402
    /// (docs/can-protocol.md, "CANopen drives").
    pub drives: epw_cycle::cia402::DrivesConfig,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            can: CanConfig::default(),
            cycle: CycleConfig::default(),
            realtime: RtConfig::default(),
            supervisor: SupervisorConfig::default(),
            params: Params::default(),
            shaping: ShaperLimits::default(),
            clf: ClfConfig::default(),
            battery: BatteryConfig::default(),
            service: ServiceConfig::default(),
            profiles: DriveProfile::shipped(),
            autonomy: epw_cycle::autonomy::AutonomyConfig::default(),
            inputs: epw_cycle::inputs::InputsConfig::default(),
            seating: epw_cycle::seating::SeatingConfig::default(),
            drives: epw_cycle::cia402::DrivesConfig::default(),
        }
    }
}

/// A configuration that was refused: where, which key, why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name}: {}{reason}", if key.is_empty() { String::new() } else { format!("`{key}`: ") })]
pub struct ConfigError {
    /// The file, or `environment`.
    pub source_name: String,
    /// The key.
    pub key: String,
    /// Why.
    pub reason: String,
}

impl DaemonConfig {
    /// Checks every section.
    pub fn validate(&self) -> Result<(), KeyError> {
        let pre = |s: &str, r: Result<(), KeyError>| r.map_err(|e| e.within(s));
        if self.can.interface.is_empty() || self.can.interface.len() > 15 {
            return Err(KeyError::new("can.interface", format!("must be 1 to 15 characters (got {:?})", self.can.interface)));
        }
        pre("cycle", self.cycle.validate())?;
        pre("realtime", self.realtime.validate())?;
        pre("supervisor", self.supervisor.validate())?;
        pre("params", self.params.validate())?;
        pre("shaping", self.shaping.validate())?;
        if !self.shaping.enabled {
            return Err(KeyError::new(
                "shaping.enabled",
                "must be true: unshaped steps are for the simulator's comparison with the paper (epw simulate --no-shaping), never for a chair",
            ));
        }
        pre("clf", self.clf.validate())?;
        pre("battery", self.battery.validate())?;
        pre("autonomy", self.autonomy.validate())?;
        pre("inputs", self.inputs.validate())?;
        pre("seating", self.seating.validate())?;
        pre("drives", self.drives.validate())?;
        if self.drives.protocol == epw_cycle::cia402::DriveProtocol::Cia402
            && self.cycle.controller == epw_control::ControllerKind::OpenLoop
        {
            return Err(KeyError::new(
                "drives.protocol",
                "cia402 drives take a torque: the CLF (cycle.controller = \"clf\" or \"clf-observer\") makes one, open loop makes a voltage",
            ));
        }
        let (set, _) = self.profile_set()?;
        // A top speed at the overspeed bound trips it downhill, where the
        // motors run past the flat's top speed (the inputs sweep drew 1.2
        // and 1.6 m/s against the 1.2 m/s bound: 288 Overspeed stops on 6°
        // and 12° down): each profile's top speeds within 90 % of it.
        let overspeed_m_s = self.supervisor.overspeed_rad_s * self.params.wheel_radius_m;
        for i in 0..set.len() {
            let Some(l) = set.get(i) else { continue };
            for (key, v) in [("max_forward_m_s", l.max_forward_m_s), ("max_reverse_m_s", l.max_reverse_m_s)] {
                if v > 0.9 * overspeed_m_s {
                    let at = if self.profiles.is_empty() { String::new() } else { format!("profiles[{i}].") };
                    return Err(KeyError::new(
                        format!("{at}shaping.{key}"),
                        format!(
                            "{v} m/s is beyond 90 % of the overspeed bound ({:.3} m/s: [supervisor] overspeed_rad_s × the wheel radius), which a slope down would trip",
                            overspeed_m_s
                        ),
                    ));
                }
            }
        }
        if !["auto", "journald", "stderr"].contains(&self.service.log.as_str()) {
            return Err(KeyError::new("service.log", format!("must be auto, journald or stderr (got {:?})", self.service.log)));
        }
        let g = self.service.shutdown_grace_s;
        if !(g.is_finite() && (0.0..=60.0).contains(&g)) {
            return Err(KeyError::new("service.shutdown_grace_s", format!("must be in [0, 60] s (got {g})")));
        }
        if !(65_536..=1 << 30).contains(&self.service.fault_log_max_bytes) {
            return Err(KeyError::new(
                "service.fault_log_max_bytes",
                format!("must be in [65536, 1073741824] bytes (got {})", self.service.fault_log_max_bytes),
            ));
        }
        let m = self.service.metrics_interval_s;
        if !(m.is_finite() && (0.1..=3600.0).contains(&m)) {
            return Err(KeyError::new("service.metrics_interval_s", format!("must be in [0.1, 3600] s (got {m})")));
        }
        if !matches!(self.service.metrics_format.as_str(), "prometheus" | "openmetrics") {
            return Err(KeyError::new(
                "service.metrics_format",
                format!("must be \"prometheus\" or \"openmetrics\" (got {:?})", self.service.metrics_format),
            ));
        }
        for (key, g) in [("service.status_group", &self.service.status_group), ("service.control_group", &self.service.control_group)] {
            if g.len() > 32 || g.chars().any(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))) {
                return Err(KeyError::new(key, format!("a group name: letters, digits, - _ . and at most 32 (got {g:?})")));
            }
        }
        epw_control::stability::check(
            &self.params,
            &self.clf,
            self.cycle.period_s(),
            self.cycle.feedback_period_s(),
            self.cycle.speed_filter_bandwidth_rad_s,
        )?;
        if self.supervisor.feedback_timeout_ms < self.cycle.period_ms {
            return Err(KeyError::new(
                "supervisor.feedback_timeout_ms",
                format!("must be at least one period ({} ms)", self.cycle.period_ms),
            ));
        }
        Ok(())
    }

    /// The drive profiles resolved over `[shaping]`, with their names.
    pub fn profile_set(&self) -> Result<(ProfileSet, Vec<String>), KeyError> {
        ProfileSet::resolve(&self.shaping, &self.profiles, &self.inputs)
    }

    /// The scan cycle this configuration makes, as the service runs it (the
    /// profiles, the first active, and the battery's thresholds set): one
    /// constructor for the service, `epw replay`, commissioning and the
    /// benches, so a replay runs the very cycle the chair ran. A
    /// configuration that did not validate gets `[shaping]` as its one
    /// profile.
    pub fn scan_cycle(&self) -> epw_cycle::cycle::ScanCycle {
        epw_cycle::cycle::ScanCycle::new(&self.cycle_setup())
    }

    /// What the scan cycle is set up from (at start and at a reload).
    pub fn cycle_setup(&self) -> epw_cycle::cycle::CycleSetup {
        let setup = epw_cycle::cycle::CycleSetup::new(self.cycle, self.params, self.shaping, self.clf, self.supervisor)
            .with_battery(self.battery)
            .with_autonomy(self.autonomy)
            .with_inputs(self.inputs)
            .with_seating(self.seating)
            .with_drives(self.drives);
        match self.profile_set() {
            Ok((profiles, _)) => setup.with_profiles(profiles),
            Err(_) => setup,
        }
    }

    /// Loads `file` (if any), then the `EPWD_` environment, and checks it.
    pub fn load(file: Option<&Path>) -> Result<DaemonConfig, ConfigError> {
        Self::load_with_env(file, None)
    }

    /// As [`DaemonConfig::load`], with the environment given (for tests).
    pub fn load_with_env(file: Option<&Path>, env: Option<std::collections::HashMap<String, String>>) -> Result<DaemonConfig, ConfigError> {
        let name = file.map(|f| f.display().to_string()).unwrap_or_else(|| "defaults".into());
        let mut b = config::Config::builder();
        if let Some(f) = file {
            if !f.exists() {
                return Err(ConfigError { source_name: name, key: String::new(), reason: "no such file".into() });
            }
            b = b.add_source(config::File::from(f).format(config::FileFormat::Toml));
        }
        let env: std::collections::HashMap<String, String> = env.unwrap_or_else(|| std::env::vars().collect());
        let overrides =
            config_overrides(env).map_err(|KeyError { key, reason }| ConfigError { source_name: "environment".into(), key, reason })?;
        let env_src = config::Environment::with_prefix("EPWD")
            .prefix_separator("_")
            .separator("__")
            .try_parsing(true)
            .source(Some(overrides.into_iter().collect()));
        b = b.add_source(env_src);
        let built = b.build().map_err(|e| ConfigError { source_name: name.clone(), key: String::new(), reason: e.to_string() })?;
        let cfg: DaemonConfig = built.try_deserialize().map_err(|e| {
            let msg = e.to_string();
            // config reports `unknown field `x`` with the path in the message.
            ConfigError { source_name: name.clone(), key: String::new(), reason: msg }
        })?;
        cfg.validate().map_err(|KeyError { key, reason }| ConfigError { source_name: name, key, reason })?;
        Ok(cfg)
    }
}

/// `EPWD_` variables that are not configuration keys: the log filter.
pub const NON_CONFIG_ENV: [&str; 1] = ["EPWD_LOG"];

/// The configuration overrides among the environment's `EPWD_` variables:
/// `EPWD_<SECTION>__<KEY>`. `EPWD_LOG` (the log filter) is not one; any
/// other `EPWD_` variable without the `__` is refused with its name, so a
/// misspelt override (`EPWD_CAN_INTERFACE`) is not ignored silently.
pub fn config_overrides(env: impl IntoIterator<Item = (String, String)>) -> Result<std::collections::HashMap<String, String>, KeyError> {
    let mut out = std::collections::HashMap::new();
    for (k, v) in env {
        let Some(rest) = k.strip_prefix("EPWD_") else { continue };
        if NON_CONFIG_ENV.contains(&k.as_str()) {
            continue;
        }
        if !rest.contains("__") {
            return Err(KeyError::new(
                k.clone(),
                format!(
                    "not a configuration key: overrides are EPWD_<SECTION>__<KEY> (for example EPWD_CAN__INTERFACE), and {} is the only other EPWD_ variable",
                    NON_CONFIG_ENV.join(", ")
                ),
            ));
        }
        out.insert(k, v);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn write(text: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("epwd-cfg-{}-{}.toml", std::process::id(), text.len()));
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn defaults_are_table_1_and_valid() {
        let c = DaemonConfig::load_with_env(None, Some(HashMap::new())).unwrap();
        assert_eq!(c.params, Params::TABLE_1);
        assert_eq!(c.cycle.period_ms, 1.0);
        assert_eq!(c.supervisor.feedback_timeout_ms, 5.0);
    }

    #[test]
    fn a_top_speed_at_the_overspeed_bound_and_latching_without_a_stop_switch_are_refused() {
        let mut c = DaemonConfig::default();
        c.profiles[1].shaping.insert("max_forward_m_s".into(), toml::Value::Float(1.2));
        assert_eq!(c.validate().unwrap_err().key, "profiles[1].shaping.max_forward_m_s");
        let mut c = DaemonConfig::default();
        c.profiles[2].input = Some("switches".into());
        c.profiles[2].drive = Some("latched".into());
        assert_eq!(c.validate().unwrap_err().key, "profiles[2].drive");
        c.inputs.stop_switch = true;
        assert!(c.validate().is_ok());
    }

    #[test]
    fn file_then_environment() {
        let p = write("[can]\ninterface = \"vcan0\"\n[cycle]\nperiod_ms = 0.5\n");
        let env = HashMap::from([("EPWD_CYCLE__PERIOD_MS".to_string(), "1".to_string())]);
        let c = DaemonConfig::load_with_env(Some(&p), Some(env)).unwrap();
        assert_eq!(c.can.interface, "vcan0");
        assert_eq!(c.cycle.period_ms, 1.0);
    }

    #[test]
    fn refusals_name_the_key() {
        let p = write("[cycle]\nperiod_ms = 20.0\n");
        let e = DaemonConfig::load_with_env(Some(&p), Some(HashMap::new())).unwrap_err();
        assert_eq!(e.key, "cycle.period_ms", "{e}");
        let p = write("[cycle]\nperiod_mss = 2.0\n");
        let e = DaemonConfig::load_with_env(Some(&p), Some(HashMap::new())).unwrap_err();
        assert!(e.to_string().contains("period_mss"), "{e}");
        let p = write("[params]\nmass_kg = -1.0\n");
        assert_eq!(DaemonConfig::load_with_env(Some(&p), Some(HashMap::new())).unwrap_err().key, "params.mass_kg");
        let e = DaemonConfig::load_with_env(Some(Path::new("/nonexistent.toml")), Some(HashMap::new())).unwrap_err();
        assert!(e.to_string().contains("no such file"));
        let env = HashMap::from([("EPWD_BOGUS__X".to_string(), "1".to_string())]);
        assert!(DaemonConfig::load_with_env(None, Some(env)).unwrap_err().to_string().contains("bogus"));
    }

    #[test]
    fn the_log_filter_variable_is_not_a_config_key() {
        // Issue 13 item 2: EPWD_LOG=debug made `epwd check-config` exit 2
        // (`unknown field log`).
        let env = HashMap::from([("EPWD_LOG".to_string(), "debug".to_string()), ("EPWD_CAN__INTERFACE".to_string(), "vcan1".to_string())]);
        let c = DaemonConfig::load_with_env(None, Some(env)).unwrap();
        assert_eq!(c.can.interface, "vcan1");
        // A misspelt override is refused by name, not ignored.
        let env = HashMap::from([("EPWD_CAN_INTERFACE".to_string(), "vcan1".to_string())]);
        let e = DaemonConfig::load_with_env(None, Some(env)).unwrap_err();
        assert_eq!(e.key, "EPWD_CAN_INTERFACE", "{e}");
        assert!(e.reason.contains("EPWD_<SECTION>__<KEY>"), "{e}");
        // Other programs' variables are none of ours.
        let env = HashMap::from([("PATH".to_string(), "/bin".to_string()), ("EPWDX".to_string(), "1".to_string())]);
        assert!(DaemonConfig::load_with_env(None, Some(env)).is_ok());
    }
}
