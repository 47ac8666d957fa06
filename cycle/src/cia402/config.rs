//! `[drives]`: which protocol the chair's drives speak, and for CiA 402
//! drives what the master needs to know of them. Checked here, naming the
//! key.

use super::master::MasterConfig;
use epw_model::check::KeyError;
use serde::{Deserialize, Serialize};

pub use can_proto::canopen::DriveProtocol;

/// `[drives]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DrivesConfig {
    /// `epw` or `cia402`.
    pub protocol: DriveProtocol,
    /// CiA 402: the drives' heartbeat producer time, ms (written to 0x1017).
    pub drive_heartbeat_ms: u16,
    /// CiA 402: how long epwd waits for a drive's heartbeat, ms.
    pub heartbeat_consumer_ms: u16,
    /// CiA 402: how long a drive waits for epwd's heartbeat, ms (0x1016:1).
    pub master_heartbeat_timeout_ms: u16,
    /// CiA 402: the drives' torque limit, ‰ of their rated torque (0x6072).
    pub max_torque_per_mille: u16,
    /// CiA 402: wheel torque per motor torque (1 where the drive's rated
    /// torque is at the wheel).
    pub gear_ratio: f64,
    /// CiA 402: position counts per wheel revolution (0x6064).
    pub counts_per_rev: f64,
    /// CiA 402: wheel speed per unit of 0x606C, rad/s (1e-3: mrad/s).
    pub velocity_rad_s_per_unit: f64,
}

impl Default for DrivesConfig {
    fn default() -> DrivesConfig {
        let m = MasterConfig::default();
        DrivesConfig {
            protocol: DriveProtocol::Epw,
            drive_heartbeat_ms: m.drive_heartbeat_ms,
            heartbeat_consumer_ms: m.heartbeat_consumer_ms,
            master_heartbeat_timeout_ms: m.master_heartbeat_timeout_ms,
            max_torque_per_mille: m.max_torque_per_mille,
            gear_ratio: m.gear_ratio,
            counts_per_rev: m.counts_per_rev,
            velocity_rad_s_per_unit: m.velocity_rad_s_per_unit,
        }
    }
}

impl DrivesConfig {
    /// Checks every key.
    pub fn validate(&self) -> Result<(), KeyError> {
        if !(1..=1000).contains(&self.drive_heartbeat_ms) {
            return Err(KeyError::new("drive_heartbeat_ms", format!("must be in [1, 1000] ms (got {})", self.drive_heartbeat_ms)));
        }
        if self.heartbeat_consumer_ms < 2 * self.drive_heartbeat_ms || self.heartbeat_consumer_ms > 5000 {
            return Err(KeyError::new(
                "heartbeat_consumer_ms",
                format!(
                    "must be at least twice drive_heartbeat_ms ({} ms) and at most 5000 ms (got {}): one late heartbeat is not a lost drive",
                    2 * self.drive_heartbeat_ms,
                    self.heartbeat_consumer_ms
                ),
            ));
        }
        if !(250..=5000).contains(&self.master_heartbeat_timeout_ms) {
            return Err(KeyError::new(
                "master_heartbeat_timeout_ms",
                format!("must be in [250, 5000] ms: epwd's heartbeat comes every 100 ms (got {})", self.master_heartbeat_timeout_ms),
            ));
        }
        if !(1..=3000).contains(&self.max_torque_per_mille) {
            return Err(KeyError::new("max_torque_per_mille", format!("must be in [1, 3000] ‰ (got {})", self.max_torque_per_mille)));
        }
        for (key, v) in [
            ("gear_ratio", self.gear_ratio),
            ("counts_per_rev", self.counts_per_rev),
            ("velocity_rad_s_per_unit", self.velocity_rad_s_per_unit),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(KeyError::new(key, format!("must be finite and positive (got {v})")));
            }
        }
        Ok(())
    }

    /// The master's configuration for a cycle of `period_s` (the SYNC's).
    pub fn master_config_at(&self, period_s: f64) -> MasterConfig {
        MasterConfig { period_s, ..self.master_config() }
    }

    /// The master's configuration it implies (at the default 1 ms period).
    pub fn master_config(&self) -> MasterConfig {
        MasterConfig {
            drive_heartbeat_ms: self.drive_heartbeat_ms,
            heartbeat_consumer_ms: self.heartbeat_consumer_ms,
            master_heartbeat_timeout_ms: self.master_heartbeat_timeout_ms,
            max_torque_per_mille: self.max_torque_per_mille,
            gear_ratio: self.gear_ratio,
            counts_per_rev: self.counts_per_rev,
            velocity_rad_s_per_unit: self.velocity_rad_s_per_unit,
            ..MasterConfig::default()
        }
    }
}
