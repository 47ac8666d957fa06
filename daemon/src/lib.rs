//! epwd: the service that drives the chair.
//!
//! - [`runner`]: the scan cycle's real-time thread (the [`epw_cycle`] crate's
//!   `ScanCycle` paced on the wall clock's grid), what it shares with the
//!   service, its events and histograms;
//! - [`cli`]: the command lines' one error type and exit statuses;
//! - [`service`]: the process around it: configuration, the status socket,
//!   systemd's notifications and watchdog, the journal, metrics, the black
//!   box, reload.
//!
//! The simulator, sweeps, console, commissioning and bus tools are the
//! `epw-tools` crate's (`epw`), beside the service, never inside it.

pub mod cli;
pub mod runner;
pub mod service;
