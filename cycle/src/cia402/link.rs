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
    /// Wheel speed, rad/s (0x606C, mrad/s in this profile).
    pub omega_rad_s: f64,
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

    /// Latches `fault` unless one is latched already (the first is the cause).
    pub fn latch(&mut self, fault: DriveFault) {
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
    }
}
