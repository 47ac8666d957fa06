//! The epw CAN bus contract, defined once.
//!
//! Classic CAN 2.0A (11-bit identifiers, up to 8 data bytes) at 1 Mbit/s.
//! Every message, its identifier, length, sender, receivers, cycle time and
//! every signal's position, scale, offset, range and unit live in the
//! [`defs`] tables; the typed codecs in [`messages`] and the DBC generator
//! in [`dbc`] both read those tables, and a test proves the committed
//! `epw.dbc` parses back to them. Messages other than `Heartbeat` and
//! `PlantTruth` carry end-to-end protection in the style of AUTOSAR E2E
//! Profile 1 ([`e2e`]).
//!
//! No allocation anywhere in encode or decode; without the `std` feature
//! the crate is `no_std`.

#![cfg_attr(not(feature = "std"), no_std)]

pub mod busload;
pub mod canopen;
pub mod crc;
#[cfg(feature = "std")]
pub mod dbc;
pub mod defs;
pub mod e2e;
#[cfg(feature = "embedded-can")]
pub mod embedded;
pub mod encode;
pub mod frame;
pub mod log;
pub mod messages;
#[cfg(feature = "std")]
pub mod pretty;
pub mod protection;
pub mod signal;
#[cfg(feature = "socketcan")]
pub mod socketcan_conv;

pub use defs::{MessageDef, Node};
pub use e2e::{AliveChecker, CounterCheck};
pub use frame::Frame;
pub use messages::{
    Actuator, AttendantJoystick, AutonomyCommand, BatteryLevel, DaemonStatus, DecodeError, Direction, DriveFlags, DriveInhibit, DriveMode,
    DriveReference, DriveSupply, EmergencyStop, FaultCode, HeadArrayInput, Heartbeat, Inclinometer, InhibitFlags, InputKind, InputStatus,
    Joystick, Message, MotorFeedback, NmtState, ODOMETRY_WRAP_M, OdometryPose, OdometryTwist, PlantTruth, SeatCommand, SeatMove,
    SeatRequest, SeatStatus, Side, SipPuffInput, SpeedScale, StopReason, SupervisorState, SwitchInput, VoltageCommand,
};
pub use protection::ProtectionCounters;
