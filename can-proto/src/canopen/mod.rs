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
