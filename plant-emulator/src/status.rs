//! What the emulator reports of itself: its counters and its state now
//! (the control socket's replies, the console).

use crate::{DriveBoard, Emulator, InhibitInputs};
use serde::Serialize;

/// What the emulator has counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct PlantCounters {
    /// Periods run.
    pub steps: u64,
    /// Frames received.
    pub frames_rx: u64,
    /// Valid VoltageCommands applied (per drive: both see each frame).
    pub commands_applied: u64,
    /// VoltageCommands rejected: CRC, length, range.
    pub commands_rejected: u64,
    /// VoltageCommands with a repeated or jumping counter (not applied).
    pub commands_out_of_sequence: u64,
    /// Other frames ignored.
    pub ignored: u64,
    /// Frames sent.
    pub frames_tx: u64,
    /// Sends refused (queue full or error).
    pub tx_errors: u64,
    /// Watchdog trips (both drives).
    pub watchdog_trips: u64,
    /// DriveReference frames refused (CRC, length, range).
    pub references_rejected: u64,
    /// Periods with a wheel more than 1 cm off the ground (an axle's
    /// normal force below zero long enough to lift it: the chair tipping,
    /// backwards off its castors or forwards off its drive wheels;
    /// docs/model.md, "Dynamic stability").
    pub tips: u64,
}

/// What the emulator looks like now (for replies and the console).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlantStatus {
    /// Emulator time, s.
    pub t_s: f64,
    /// The trace row of the last period.
    pub speed_rad_s: [f64; 2],
    /// Applied voltage `[R, L]`, V.
    pub voltage_v: [f64; 2],
    /// Armature current `[R, L]`, A.
    pub current_a: [f64; 2],
    /// World position, m.
    pub pos_m: [f64; 3],
    /// Heading, rad.
    pub heading_rad: f64,
    /// The joystick as sent.
    pub joystick_xy: [f64; 2],
    /// Slope, degrees.
    pub slope_deg: f64,
    /// Drive boards `[R, L]`.
    pub drives: [DriveBoard; 2],
    /// The daemon's last status: state and fault codes.
    pub daemon_state: Option<(u8, u8)>,
    /// The daemon's last status: the active profile's number.
    pub daemon_profile: Option<u8>,
    /// The battery voltage at the bridges, V.
    pub battery_v: f64,
    /// The battery's state of charge, 0-1.
    pub state_of_charge: f64,
    /// The inhibit inputs sent.
    pub inhibit: InhibitInputs,
    /// Counters.
    pub counters: PlantCounters,
    /// Runtime faults active.
    pub faults_active: usize,
}

impl Emulator {
    /// The state now.
    pub fn status(&self) -> PlantStatus {
        let r = &self.last_row;
        PlantStatus {
            t_s: self.time_s(),
            speed_rad_s: r.omega_rad_s,
            voltage_v: r.voltage_v,
            current_a: r.current_a,
            pos_m: r.pos_m,
            heading_rad: r.heading_rad,
            joystick_xy: [self.last_joystick.x, self.last_joystick.y],
            slope_deg: self.plant.ground().slope_rad.to_degrees(),
            drives: self.drives,
            daemon_state: self.last_daemon_status.map(|s| (s.state.code(), s.fault.code())),
            daemon_profile: self.last_daemon_status.map(|s| s.profile),
            battery_v: self.supply_v(),
            state_of_charge: self.soc,
            inhibit: self.last_inhibit,
            counters: self.counters,
            faults_active: self.runtime_faults.iter().flatten().filter(|f| f.active(self.time_s())).count(),
        }
    }
}
