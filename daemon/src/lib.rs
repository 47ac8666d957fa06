//! epwd: the service that drives the chair.
//!
//! - [`runner`]: the scan cycle's real-time thread (the [`epw_cycle`] crate's
//!   `ScanCycle` paced on the wall clock's grid), what it shares with the
//!   service, its events and histograms;
//! - [`args`]: `epwd`'s command line (clap); [`cli`]: the command lines'
//!   one error type and exit statuses;
//! - [`show`]: the commands' text forms (the status table, ISO 8601 times)
//!   and the one `--format` flag;
//! - [`provenance`]: the build's version and commit, inputs' SHA-256;
//! - [`service`]: the process around it: configuration, the status socket,
//!   systemd's notifications and watchdog, the journal, metrics, the black
//!   box, reload.
//!
//! The simulator, sweeps, console, commissioning and bus tools are the
//! `epw-tools` crate's (`epw`), beside the service, never inside it.

pub mod args;
pub mod cli;
pub mod provenance;
pub mod runner;
pub mod service;
pub mod show;
