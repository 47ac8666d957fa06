//! CANopen on the wire (CiA 301 and the CiA 402 drive profile): what epwd
//! needs to drive motor controllers people can buy, with no state of its
//! own. Codecs for NMT, SYNC, EMCY, heartbeat and expedited SDO frames; the
//! COB-ID plan of the predefined connection set; the PDO mapping entries;
//! the 402 statusword, controlword and state machine's transitions. The
//! master (in the cycle) and the emulated drive (in `epw-plant`) are both
//! built on these, and python-canopen checks both (issue 25).
//!
//! One module per concern: [`cob`] (identifiers), [`nmt`], [`sdo`],
//! [`emcy`], [`pdo`], [`ds402`]. No allocation, `no_std`.

pub mod cob;
pub mod ds402;
pub mod emcy;
pub mod epw402;
pub mod nmt;
pub mod pdo;
pub mod sdo;

pub use cob::{CobKind, classify};
pub use ds402::{Controlword, OperationMode, State402, Statusword};
pub use emcy::Emcy;
pub use nmt::NmtCommand;
pub use pdo::{MapEntry, PdoMapping};
pub use sdo::{SdoAbort, SdoRequest, SdoResponse};

#[cfg(feature = "std")]
pub mod describe;

/// Which protocol the chair's drives speak: one enum for the daemon's
/// `[drives] protocol` and the emulator's `[plant] drives`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "snake_case"))]
pub enum DriveProtocol {
    /// epw's own contract (docs/can-protocol.md): VoltageCommand out,
    /// MotorFeedback and DriveSupply in.
    #[default]
    Epw,
    /// CANopen CiA 402 drives in cyclic synchronous torque
    /// (docs/can-protocol.md, "CANopen drives").
    Cia402,
}
