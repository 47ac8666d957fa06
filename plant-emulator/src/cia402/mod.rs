//! The emulated CiA 402 drive (issue 25): its object dictionary (one
//! table, from which the drive serves SDO and PDO and its EDS is written),
//! the drive itself, and the EDS. It speaks CANopen through
//! `can_proto::canopen`'s codecs; python-canopen's master and SDO client
//! are the independent check (plant-emulator/tests/cia402_python.rs).

pub mod dictionary;
pub mod drive;
pub mod eds;
pub mod stand;

pub use dictionary::Dictionary;
pub use drive::{Cia402Drive, Motor, Sensed};

#[cfg(test)]
mod tests;
