//! What the joystick module sends: the stick and its buttons, the drive
//! inhibit inputs, and (from any node) the emergency stop.

use super::*;

/// A latched stop request from any node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EmergencyStop {
    /// Alive counter.
    pub counter: u8,
    /// The requesting node's id.
    pub source: u8,
    /// Why.
    pub reason: StopReason,
}

impl EmergencyStop {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::EMERGENCY_STOP)
            .put_raw(at::ES_SOURCE, self.source as i64)
            .put_raw(at::ES_REASON, self.reason.code() as i64)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::EMERGENCY_STOP, frame)?;
        Ok(EmergencyStop { counter: d.counter, source: d.get(at::ES_SOURCE)? as u8, reason: d.code(at::ES_REASON, StopReason::from_code)? })
    }
}

/// The joystick module's deflection and buttons.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joystick {
    /// Alive counter.
    pub counter: u8,
    /// Right deflection in [-1, 1].
    pub x: f64,
    /// Forward deflection in [-1, 1].
    pub y: f64,
    /// The fault-reset button is held.
    pub reset_button: bool,
    /// The speed-profile button is held.
    pub profile_button: bool,
    /// The autonomy button is held (docs/ros2.md: a press hands driving to
    /// the autonomy command, the next takes it back).
    pub autonomy_button: bool,
}

impl Joystick {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::JOYSTICK)
            .flag(at::JOY_RESET, self.reset_button)
            .flag(at::JOY_PROFILE, self.profile_button)
            .flag(at::JOY_AUTONOMY, self.autonomy_button)
            .put(at::JOY_X, self.x)
            .put(at::JOY_Y, self.y)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::JOYSTICK, frame)?;
        Ok(Joystick {
            counter: d.counter,
            reset_button: d.flag(at::JOY_RESET),
            profile_button: d.flag(at::JOY_PROFILE),
            autonomy_button: d.flag(at::JOY_AUTONOMY),
            x: d.get(at::JOY_X)?,
            y: d.get(at::JOY_Y)?,
        })
    }
}

/// The attendant's joystick module: its stick and take-control button.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttendantJoystick {
    /// Alive counter.
    pub counter: u8,
    /// Right deflection in [-1, 1].
    pub x: f64,
    /// Forward deflection in [-1, 1].
    pub y: f64,
    /// The take-control button is held.
    pub control_button: bool,
}

impl AttendantJoystick {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::ATTENDANT_JOYSTICK)
            .flag(at::ATT_CONTROL, self.control_button)
            .put(at::ATT_X, self.x)
            .put(at::ATT_Y, self.y)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::ATTENDANT_JOYSTICK, frame)?;
        Ok(AttendantJoystick { counter: d.counter, control_button: d.flag(at::ATT_CONTROL), x: d.get(at::ATT_X)?, y: d.get(at::ATT_Y)? })
    }
}

/// The drive inhibit inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriveInhibit {
    /// Alive counter.
    pub counter: u8,
    /// The charger is connected.
    pub charger: bool,
    /// The seat is raised.
    pub seat_raised: bool,
    /// Another inhibit input.
    pub external: bool,
}

impl DriveInhibit {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::DRIVE_INHIBIT)
            .flag(at::INH_CHARGER, self.charger)
            .flag(at::INH_SEAT, self.seat_raised)
            .flag(at::INH_EXTERNAL, self.external)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::DRIVE_INHIBIT, frame)?;
        Ok(DriveInhibit {
            counter: d.counter,
            charger: d.flag(at::INH_CHARGER),
            seat_raised: d.flag(at::INH_SEAT),
            external: d.flag(at::INH_EXTERNAL),
        })
    }
}
