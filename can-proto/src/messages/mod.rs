//! The typed messages, in SI units, with `encode` and `decode`. Layouts come
//! from [`crate::defs`]; nothing here repeats a bit position or a scale.

use crate::defs::{self, MessageDef, Node};
use crate::e2e;
use crate::frame::Frame;
use crate::signal::{SignalDef, word_of};
use core::fmt;

mod autonomy;
mod codec;
mod codes;
mod daemon;
mod drive;
mod heartbeat;
mod inputs;
mod joystick;
mod seat;
mod sensors;

pub use autonomy::{AutonomyCommand, ODOMETRY_WRAP_M, OdometryPose, OdometryTwist, SpeedScale};
use codec::{Dec, Enc, at};
pub use codes::*;
pub use daemon::{DaemonStatus, InhibitFlags};
pub use drive::{DriveFlags, DriveReference, DriveSupply, MotorFeedback, Side, VoltageCommand};
pub use heartbeat::Heartbeat;
pub use inputs::{HeadArrayInput, InputStatus, SipPuffInput, SwitchInput};
pub use joystick::{AttendantJoystick, DriveInhibit, EmergencyStop, Joystick};
pub use seat::{SeatCommand, SeatRequest, SeatStatus};
pub use sensors::{Inclinometer, PlantTruth, wrap_pi};

/// Why a frame is not a valid message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecodeError {
    /// No message of the contract has this identifier.
    UnknownId(u16),
    /// The data length is not the message's.
    WrongLength {
        /// The identifier.
        id: u16,
        /// The contract's length.
        expected: u8,
        /// The frame's.
        got: u8,
    },
    /// The E2E CRC does not match.
    CrcMismatch {
        /// The identifier.
        id: u16,
        /// The CRC computed over the frame.
        expected: u8,
        /// The CRC the frame carries.
        got: u8,
    },
    /// A signal's value is outside its range (or not a known code).
    OutOfRange {
        /// The identifier.
        id: u16,
        /// The signal.
        signal: &'static str,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::UnknownId(id) => write!(f, "unknown identifier 0x{id:03X}"),
            DecodeError::WrongLength { id, expected, got } => write!(f, "0x{id:03X}: length {got}, expected {expected}"),
            DecodeError::CrcMismatch { id, expected, got } => write!(f, "0x{id:03X}: CRC 0x{got:02X}, expected 0x{expected:02X}"),
            DecodeError::OutOfRange { id, signal } => write!(f, "0x{id:03X}: {signal} out of range"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for DecodeError {}

/// Any message of the contract.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    /// `EmergencyStop`.
    EmergencyStop(EmergencyStop),
    /// `VoltageCommand`.
    VoltageCommand(VoltageCommand),
    /// `Joystick`.
    Joystick(Joystick),
    /// `DriveInhibit`.
    DriveInhibit(DriveInhibit),
    /// `MotorFeedbackR` or `MotorFeedbackL`.
    MotorFeedback(MotorFeedback),
    /// `DriveSupplyR` or `DriveSupplyL`.
    DriveSupply(DriveSupply),
    /// `Inclinometer`.
    Inclinometer(Inclinometer),
    /// `DaemonStatus`.
    DaemonStatus(DaemonStatus),
    /// `DriveReference`.
    DriveReference(DriveReference),
    /// `PlantTruth`.
    PlantTruth(PlantTruth),
    /// `Heartbeat_*`.
    Heartbeat(Heartbeat),
    /// `AutonomyCommand`.
    AutonomyCommand(AutonomyCommand),
    /// `SpeedScale`.
    SpeedScale(SpeedScale),
    /// `OdometryPose`.
    OdometryPose(OdometryPose),
    /// `OdometryTwist`.
    OdometryTwist(OdometryTwist),
    /// `AttendantJoystick`.
    AttendantJoystick(AttendantJoystick),
    /// `SwitchInput`.
    SwitchInput(SwitchInput),
    /// `SipPuffInput`.
    SipPuffInput(SipPuffInput),
    /// `HeadArrayInput`.
    HeadArrayInput(HeadArrayInput),
    /// `InputStatus`.
    InputStatus(InputStatus),
    /// `SeatRequest`.
    SeatRequest(SeatRequest),
    /// `SeatCommand`.
    SeatCommand(SeatCommand),
    /// `SeatStatus`.
    SeatStatus(SeatStatus),
}

impl Message {
    /// Decodes any frame of the contract.
    pub fn decode(frame: &Frame) -> Result<Message, DecodeError> {
        // By the table's identifiers (one source: defs.rs).
        const ESTOP: u16 = defs::EMERGENCY_STOP.id;
        const VOLTAGE: u16 = defs::VOLTAGE_COMMAND.id;
        const JOY: u16 = defs::JOYSTICK.id;
        const FB_R: u16 = defs::MOTOR_FEEDBACK_R.id;
        const FB_L: u16 = defs::MOTOR_FEEDBACK_L.id;
        const INHIBIT: u16 = defs::DRIVE_INHIBIT.id;
        const SUP_R: u16 = defs::DRIVE_SUPPLY_R.id;
        const SUP_L: u16 = defs::DRIVE_SUPPLY_L.id;
        const INC: u16 = defs::INCLINOMETER.id;
        const STATUS: u16 = defs::DAEMON_STATUS.id;
        const REFERENCE: u16 = defs::DRIVE_REFERENCE.id;
        const TRUTH: u16 = defs::PLANT_TRUTH.id;
        const AUTONOMY: u16 = defs::AUTONOMY_COMMAND.id;
        const SCALE: u16 = defs::SPEED_SCALE.id;
        const POSE: u16 = defs::ODOMETRY_POSE.id;
        const TWIST: u16 = defs::ODOMETRY_TWIST.id;
        const ATTENDANT: u16 = defs::ATTENDANT_JOYSTICK.id;
        const SWITCHES: u16 = defs::SWITCH_INPUT.id;
        const SIP_PUFF: u16 = defs::SIP_PUFF_INPUT.id;
        const HEAD: u16 = defs::HEAD_ARRAY_INPUT.id;
        const INPUT_STATUS: u16 = defs::INPUT_STATUS.id;
        const SEAT_REQUEST: u16 = defs::SEAT_REQUEST.id;
        const SEAT_COMMAND: u16 = defs::SEAT_COMMAND.id;
        const SEAT_STATUS: u16 = defs::SEAT_STATUS.id;
        Ok(match frame.id {
            ESTOP => Message::EmergencyStop(EmergencyStop::decode(frame)?),
            VOLTAGE => Message::VoltageCommand(VoltageCommand::decode(frame)?),
            JOY => Message::Joystick(Joystick::decode(frame)?),
            FB_R | FB_L => Message::MotorFeedback(MotorFeedback::decode(frame)?),
            INHIBIT => Message::DriveInhibit(DriveInhibit::decode(frame)?),
            SUP_R | SUP_L => Message::DriveSupply(DriveSupply::decode(frame)?),
            INC => Message::Inclinometer(Inclinometer::decode(frame)?),
            STATUS => Message::DaemonStatus(DaemonStatus::decode(frame)?),
            REFERENCE => Message::DriveReference(DriveReference::decode(frame)?),
            TRUTH => Message::PlantTruth(PlantTruth::decode(frame)?),
            AUTONOMY => Message::AutonomyCommand(AutonomyCommand::decode(frame)?),
            SCALE => Message::SpeedScale(SpeedScale::decode(frame)?),
            POSE => Message::OdometryPose(OdometryPose::decode(frame)?),
            TWIST => Message::OdometryTwist(OdometryTwist::decode(frame)?),
            ATTENDANT => Message::AttendantJoystick(AttendantJoystick::decode(frame)?),
            SWITCHES => Message::SwitchInput(SwitchInput::decode(frame)?),
            SIP_PUFF => Message::SipPuffInput(SipPuffInput::decode(frame)?),
            HEAD => Message::HeadArrayInput(HeadArrayInput::decode(frame)?),
            INPUT_STATUS => Message::InputStatus(InputStatus::decode(frame)?),
            SEAT_REQUEST => Message::SeatRequest(SeatRequest::decode(frame)?),
            SEAT_COMMAND => Message::SeatCommand(SeatCommand::decode(frame)?),
            SEAT_STATUS => Message::SeatStatus(SeatStatus::decode(frame)?),
            0x701..=0x77F => Message::Heartbeat(Heartbeat::decode(frame)?),
            id => return Err(DecodeError::UnknownId(id)),
        })
    }

    /// Encodes it.
    pub fn encode(&self) -> Frame {
        match self {
            Message::EmergencyStop(m) => m.encode(),
            Message::VoltageCommand(m) => m.encode(),
            Message::Joystick(m) => m.encode(),
            Message::MotorFeedback(m) => m.encode(),
            Message::DriveInhibit(m) => m.encode(),
            Message::DriveSupply(m) => m.encode(),
            Message::Inclinometer(m) => m.encode(),
            Message::DaemonStatus(m) => m.encode(),
            Message::DriveReference(m) => m.encode(),
            Message::PlantTruth(m) => m.encode(),
            Message::Heartbeat(m) => m.encode(),
            Message::AutonomyCommand(m) => m.encode(),
            Message::SpeedScale(m) => m.encode(),
            Message::OdometryPose(m) => m.encode(),
            Message::OdometryTwist(m) => m.encode(),
            Message::AttendantJoystick(m) => m.encode(),
            Message::SwitchInput(m) => m.encode(),
            Message::SipPuffInput(m) => m.encode(),
            Message::HeadArrayInput(m) => m.encode(),
            Message::InputStatus(m) => m.encode(),
            Message::SeatRequest(m) => m.encode(),
            Message::SeatCommand(m) => m.encode(),
            Message::SeatStatus(m) => m.encode(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_table_identifier_decodes_to_its_message() {
        // Each identifier in the table reaches a decoder (a wrong length is
        // that decoder's answer, not UnknownId).
        for def in defs::ALL {
            let f = Frame { id: def.id, len: 0, data: [0; 8] };
            assert!(matches!(Message::decode(&f), Err(DecodeError::WrongLength { .. })), "{}", def.name);
        }
        assert_eq!(Message::decode(&Frame { id: 0x123, len: 8, data: [0; 8] }), Err(DecodeError::UnknownId(0x123)));
        assert_eq!(Message::decode(&Frame { id: 0x77F, len: 1, data: [0; 8] }), Err(DecodeError::UnknownId(0x77F)));
    }

    #[test]
    fn wrap_pi_wraps() {
        use core::f64::consts::PI;
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.5) - 0.5).abs() < 1e-12);
        assert_eq!(wrap_pi(f64::NAN), 0.0);
    }
}
