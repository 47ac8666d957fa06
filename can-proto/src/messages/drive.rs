//! The drives' traffic: the daemon's VoltageCommand and DriveReference
//! to them, their MotorFeedback and DriveSupply back.

use super::*;

/// Motor voltages for both drive boards.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoltageCommand {
    /// Alive counter.
    pub counter: u8,
    /// Drive the motors (false: zero volts, bridges off).
    pub enable: bool,
    /// Let the parking brakes go (only with `enable`; false engages them:
    /// the daemon holds torque while they close and opens them only once
    /// the torque is there).
    pub release_brake: bool,
    /// Voltage `[R, L]`, V, within ±30 V, 1 mV resolution.
    pub voltage_v: [f64; 2],
}

impl VoltageCommand {
    /// The frame (voltages saturate at ±30 V; NaN is sent as 0 V).
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::VOLTAGE_COMMAND)
            .flag(at::VC_ENABLE, self.enable)
            .flag(at::VC_RELEASE_BRAKE, self.release_brake)
            .put(at::VC_VOLTAGE_R, self.voltage_v[0])
            .put(at::VC_VOLTAGE_L, self.voltage_v[1])
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::VOLTAGE_COMMAND, frame)?;
        Ok(VoltageCommand {
            counter: d.counter,
            enable: d.flag(at::VC_ENABLE),
            release_brake: d.flag(at::VC_RELEASE_BRAKE),
            voltage_v: [d.get(at::VC_VOLTAGE_R)?, d.get(at::VC_VOLTAGE_L)?],
        })
    }
}

/// Which drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// Right.
    R,
    /// Left.
    L,
}

impl Side {
    /// Index into `[R, L]` arrays.
    pub fn index(self) -> usize {
        match self {
            Side::R => 0,
            Side::L => 1,
        }
    }
    /// The feedback message definition of this side.
    pub fn feedback_def(self) -> &'static MessageDef {
        match self {
            Side::R => &defs::MOTOR_FEEDBACK_R,
            Side::L => &defs::MOTOR_FEEDBACK_L,
        }
    }
    /// The supply message definition of this side.
    pub fn supply_def(self) -> &'static MessageDef {
        match self {
            Side::R => &defs::DRIVE_SUPPLY_R,
            Side::L => &defs::DRIVE_SUPPLY_L,
        }
    }
    /// The drive board node of this side.
    pub fn node(self) -> Node {
        match self {
            Side::R => Node::DriveR,
            Side::L => Node::DriveL,
        }
    }
}

/// A drive board's status flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveFlags {
    /// No valid command for the drive's timeout: it holds zero volts.
    pub watchdog_tripped: bool,
    /// Current limit exceeded.
    pub over_current: bool,
    /// Battery below the drive's minimum.
    pub under_voltage: bool,
    /// Too hot.
    pub over_temperature: bool,
}

impl DriveFlags {
    /// Whether any flag is raised.
    pub fn any(&self) -> bool {
        self.watchdog_tripped || self.over_current || self.under_voltage || self.over_temperature
    }
}

/// A drive board's feedback: encoder, current, status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorFeedback {
    /// Which drive sent it.
    pub side: Side,
    /// Alive counter.
    pub counter: u8,
    /// Encoder position, counts, wrapping at 2³².
    pub position_counts: u32,
    /// Armature current, A, 1 mA resolution.
    pub current_a: f64,
    /// Status flags.
    pub flags: DriveFlags,
}

impl MotorFeedback {
    /// The frame (current saturates at its range).
    pub fn encode(&self) -> Frame {
        Enc::new(self.side.feedback_def())
            .flag(at::FB_WATCHDOG, self.flags.watchdog_tripped)
            .flag(at::FB_OVER_CURRENT, self.flags.over_current)
            .flag(at::FB_UNDER_VOLTAGE, self.flags.under_voltage)
            .flag(at::FB_OVER_TEMPERATURE, self.flags.over_temperature)
            .put_raw(at::FB_POSITION, self.position_counts as i64)
            .put(at::FB_CURRENT, self.current_a)
            .finish(self.counter)
    }
    /// From a frame of either side.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let side = match frame.id {
            id if id == defs::MOTOR_FEEDBACK_R.id => Side::R,
            id if id == defs::MOTOR_FEEDBACK_L.id => Side::L,
            id => return Err(DecodeError::UnknownId(id)),
        };
        let d = Dec::new(side.feedback_def(), frame)?;
        Ok(MotorFeedback {
            side,
            counter: d.counter,
            flags: DriveFlags {
                watchdog_tripped: d.flag(at::FB_WATCHDOG),
                over_current: d.flag(at::FB_OVER_CURRENT),
                under_voltage: d.flag(at::FB_UNDER_VOLTAGE),
                over_temperature: d.flag(at::FB_OVER_TEMPERATURE),
            },
            position_counts: d.raw(at::FB_POSITION) as u32,
            current_a: d.get(at::FB_CURRENT)?,
        })
    }
}

/// A drive board's measured battery voltage at its bridge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSupply {
    /// Which drive sent it.
    pub side: Side,
    /// Alive counter.
    pub counter: u8,
    /// The voltage, V (1 mV, 0 to 65.535; saturating, NaN as 0).
    pub battery_v: f64,
}

impl DriveSupply {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(self.side.supply_def()).put(at::SUP_BATTERY, self.battery_v).finish(self.counter)
    }
    /// From a frame of either side.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let side = match frame.id {
            id if id == defs::DRIVE_SUPPLY_R.id => Side::R,
            id if id == defs::DRIVE_SUPPLY_L.id => Side::L,
            id => return Err(DecodeError::UnknownId(id)),
        };
        let d = Dec::new(side.supply_def(), frame)?;
        Ok(DriveSupply { side, counter: d.counter, battery_v: d.get(at::SUP_BATTERY)? })
    }
}

/// The daemon's wheel-speed references (telemetry, 100 Hz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveReference {
    /// Alive counter.
    pub counter: u8,
    /// References `[R, L]`, rad/s (1 mrad/s, ±32.767; saturating, NaN as 0).
    pub omega_rad_s: [f64; 2],
}

impl DriveReference {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::DRIVE_REFERENCE).put(at::REF_R, self.omega_rad_s[0]).put(at::REF_L, self.omega_rad_s[1]).finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::DRIVE_REFERENCE, frame)?;
        Ok(DriveReference { counter: d.counter, omega_rad_s: [d.get(at::REF_R)?, d.get(at::REF_L)?] })
    }
}
