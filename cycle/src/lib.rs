//! epw-cycle: the scan cycle, the program the chair runs every period.
//!
//! The soft-PLC split: [`cycle::ScanCycle`] reads the bus (drain, E2E
//! checks, counters, the speed estimator), runs the drive logic (shaping,
//! the control law, the [`supervisor`], the [`brake`] sequencer, the
//! [`battery`] monitor, the drive [`profiles`]) and writes the command. Each
//! part is a pure step over a [`can_bus::Bus`]: the service (`epwd`) paces it
//! on the wall clock, the simulator (`epw-tools`) in lockstep on simulated
//! time, and both run this very code.

#![allow(clippy::needless_range_loop)] // index loops read as the equations do

pub mod armature;
pub mod autonomy;
pub mod battery;
pub mod brake;
pub mod cia402;
pub mod cycle;
pub mod estimator;
pub mod inputs;
pub mod profiles;
pub mod rls;
pub mod seating;
pub mod supervisor;

pub use cycle::ScanCycle;
