//! The CANopen master for CiA 402 drives (issue 25): what epwd needs to
//! drive motor controllers people can buy. Pure and allocation-free, like
//! the rest of the cycle: [`Cia402Master::hear`] takes a frame,
//! [`Cia402Master::step`] one period and fills a fixed outbox.
//!
//! One module per concern: [`startup`] (the SDO configuration each drive
//! gets, one table), [`link`] (one drive as the master sees it: its NMT and
//! 402 states, its PDO values, its faults), [`master`] (NMT, SYNC, the
//! SDO client's sequencing, the RPDOs, the heartbeat and EMCY consumers,
//! what the cycle's command means for each drive).
//!
//! Not yet behind the cycle's drive interface (`[drives] protocol`): the
//! scan cycle still speaks the native contract; this is the master that
//! seam is to hold, checked against the emulated drives and python-canopen.

pub mod config;
pub mod link;
pub mod master;
pub mod startup;

pub use config::{DriveProtocol, DrivesConfig};
pub use link::{DriveFault, DriveLink, Phase};
pub use master::{Cia402Master, MasterCommand, MasterConfig, Outbox};
