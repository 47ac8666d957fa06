//! One drive as the master sees it: where its start-up is, its NMT and 402
//! states from its heartbeat and statusword, the values its TPDOs carried
//! (in SI, by the rated values it reported), and the fault that stopped it.

use can_proto::NmtState;
use can_proto::canopen::State402;

/// Where a drive is in the master's bring-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for its boot-up (or, at start, for any sign of life).
    WaitBoot,
    /// Being configured: transfer `n` of the start-up.
    Configuring(usize),
    /// Configured; NMT start sent; the controlword walk follows the command.
    Running,
}

/// Why the master stopped a drive (latched until a fault reset).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveFault {
    /// No heartbeat within the consumer time.
    HeartbeatLost,
    /// The drive sent an EMCY with this error code.
    Emcy(u16),
    /// The statusword says Fault (or Fault reaction active).
    DriveFault(u16),
    /// It left Operation enabled while commanded to drive (the statusword's state).
    LeftOperationEnabled(State402),
    /// Its NMT state left Operational (heartbeat), or it booted again.
    NmtLeftOperational(NmtState),
    /// A start-up transfer was refused: the object and the abort code.
    SdoAbort { index: u16, sub: u8, code: u32 },
    /// A start-up transfer got no answer in time.
    SdoTimeout { index: u16, sub: u8 },
    /// A TPDO of the wrong length.
    BadPdo { id: u16, len: u8 },
}

impl DriveFault {
    /// The drive's own error code, where the fault carries one (its EMCY,
    /// or 0x603F with its statusword in Fault).
    pub fn error_code(&self) -> Option<u16> {
        match *self {
            DriveFault::Emcy(c) | DriveFault::DriveFault(c) => Some(c),
            _ => None,
        }
    }

    /// A short name for the black box and the status.
    pub fn name(&self) -> &'static str {
        match self {
            DriveFault::HeartbeatLost => "heartbeat lost",
            DriveFault::Emcy(_) => "EMCY",
            DriveFault::DriveFault(_) => "drive in Fault",
            DriveFault::LeftOperationEnabled(_) => "left Operation enabled",
            DriveFault::NmtLeftOperational(_) => "left NMT Operational",
            DriveFault::SdoAbort { .. } => "start-up SDO aborted",
            DriveFault::SdoTimeout { .. } => "start-up SDO timed out",
            DriveFault::BadPdo { .. } => "TPDO of the wrong length",
        }
    }
}

/// The acceleration's filter time, s: 1 mrad/s of quantisation over 1 ms
/// is 1 rad/s² raw; over 20 ms, 0.16 rad/s² (0.08 mrad/s over half a period).
pub const ACCEL_FILTER_S: f64 = 0.02;
/// Speeds farther apart than this give no acceleration (the drive was
/// silent), s.
pub const MAX_ACCEL_GAP_S: f64 = 0.01;
/// The most a speed is carried forward, s.
pub const MAX_EXTRAPOLATION_S: f64 = 0.002;

/// One drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLink {
    /// Its node id.
    pub node: u8,
    /// Where its bring-up is.
    pub phase: Phase,
    /// The start-up transfer in flight: its object and when it was sent, s.
    pub sdo_pending: Option<(u16, u8, f64)>,
    /// Its NMT state, from its last heartbeat.
    pub nmt: Option<NmtState>,
    /// When its last heartbeat came, s.
    pub heartbeat_s: Option<f64>,
    /// Its last statusword (TPDO1).
    pub statusword: Option<u16>,
    /// When TPDO1 last came, s.
    pub tpdo1_s: Option<f64>,
    /// When the DC link voltage last came (TPDO3), s.
    pub supply_s: Option<f64>,
    /// Wheel speed, rad/s (0x606C, mrad/s in this profile), as last sent.
    pub omega_rad_s: f64,
    /// When that speed arrived, s.
    pub omega_arrival_s: Option<f64>,
    /// The wheel's acceleration from consecutive speeds, filtered, rad/s².
    pub accel_rad_s2: f64,
    /// Wheel angle, rad (0x6064, counts).
    pub position_rad: f64,
    /// Torque actual, N·m at the wheel (0x6077, ‰ of rated torque).
    pub torque_nm: f64,
    /// Current actual, A (0x6078, ‰ of rated current).
    pub current_a: f64,
    /// DC link voltage, V (0x6079, mV).
    pub supply_v: f64,
    /// Its error code (0x603F).
    pub error_code: u16,
    /// Rated current, A (0x6075, read at start-up).
    pub rated_current_a: f64,
    /// Rated torque, N·m at the motor (0x6076, read at start-up).
    pub rated_torque_nm: f64,
    /// The controlword last sent.
    pub controlword: u16,
    /// The fault that stopped it, latched.
    pub fault: Option<DriveFault>,
    /// Frames from it the master could not take (counted, never a panic).
    pub rejected: u32,
    /// Whether it has been in Operation enabled since its last start.
    enabled_once: bool,
    /// When a fault reset began, while it lasts, s.
    pub resetting_since_s: Option<f64>,
    /// A fault reset restarts it (it left NMT Operational): the master's
    /// next period resets its communication.
    pub restart: bool,
}

impl DriveLink {
    /// A drive not yet heard from.
    pub const fn new(node: u8) -> DriveLink {
        DriveLink {
            node,
            phase: Phase::WaitBoot,
            sdo_pending: None,
            nmt: None,
            heartbeat_s: None,
            statusword: None,
            tpdo1_s: None,
            supply_s: None,
            omega_rad_s: 0.0,
            omega_arrival_s: None,
            accel_rad_s2: 0.0,
            position_rad: 0.0,
            torque_nm: 0.0,
            current_a: 0.0,
            supply_v: 0.0,
            error_code: 0,
            rated_current_a: 0.0,
            rated_torque_nm: 0.0,
            controlword: 0,
            fault: None,
            rejected: 0,
            enabled_once: false,
            resetting_since_s: None,
            restart: false,
        }
    }

    /// Its 402 state, from its last statusword.
    pub fn state(&self) -> Option<State402> {
        self.statusword.and_then(|s| can_proto::canopen::Statusword(s).state())
    }

    /// Whether it makes torque as commanded.
    pub fn operation_enabled(&self) -> bool {
        self.fault.is_none() && self.state() == Some(State402::OperationEnabled)
    }

    /// Whether it has reached Operation enabled since it was last started
    /// or stopped (leaving it then is a fault, not the walk toward it).
    pub fn was_enabled(&self) -> bool {
        self.enabled_once
    }

    pub(super) fn mark_enabled(&mut self) {
        self.enabled_once = true;
    }

    pub(super) fn clear_enabled(&mut self) {
        self.enabled_once = false;
    }

    /// A TPDO1's speed, arrived at `arrival_s`. The drive samples at each
    /// SYNC, `period_s` apart: consecutive speeds are a whole number of
    /// periods apart (by arrival, rounded: arrival jitter is not read as
    /// acceleration), and their difference over it, filtered over
    /// [`ACCEL_FILTER_S`], is the acceleration that carries the speed
    /// forward to the cycle's time.
    pub(super) fn sample_speed(&mut self, omega_rad_s: f64, arrival_s: f64, period_s: f64) {
        if let Some(t) = self.omega_arrival_s {
            let periods = ((arrival_s - t) / period_s).round().max(1.0);
            let dt = periods * period_s;
            if dt <= MAX_ACCEL_GAP_S {
                let raw = (omega_rad_s - self.omega_rad_s) / dt;
                self.accel_rad_s2 += (raw - self.accel_rad_s2) * (dt / ACCEL_FILTER_S).min(1.0);
            } else {
                self.accel_rad_s2 = 0.0;
            }
        }
        self.omega_rad_s = omega_rad_s;
        self.omega_arrival_s = Some(arrival_s);
    }

    /// The wheel speed at `now_s`: the last one carried forward at the
    /// acceleration for the time since it arrived (at most
    /// [`MAX_EXTRAPOLATION_S`]), as the native feedback's estimator does.
    pub fn speed_at(&self, now_s: f64) -> f64 {
        match self.omega_arrival_s {
            Some(t) => self.omega_rad_s + self.accel_rad_s2 * (now_s - t).clamp(0.0, MAX_EXTRAPOLATION_S),
            None => 0.0,
        }
    }

    /// Back to waiting for its boot-up, as at start (its communication
    /// reset is on the bus): what it said before the reset is forgotten.
    pub(super) fn restart_now(&mut self) {
        *self = DriveLink { rejected: self.rejected, ..DriveLink::new(self.node) };
    }

    /// Latches `fault` unless one is latched already (the first is the cause).
    pub fn latch(&mut self, fault: DriveFault) {
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
    }
}
