//! Integration tests live in `tests/tests/`:
//!
//! - `inprocess.rs`: the daemon's scan cycle and the plant emulator in one
//!   process, in lockstep over an in-memory bus (deterministic, fast). Put
//!   new closed-loop and fault tests that need no kernel here.
//!
//! - `vcan.rs` (feature `vcan`): `epwd`, `epw-plant` and `candump` as
//!   processes on a real kernel CAN interface, `vcan0`. `cargo xtask test`
//!   turns the feature on where it has made the interface (natively, or in
//!   the PREEMPT_RT guest). Put new tests that need the kernel's CAN stack,
//!   separate processes or candump there.
//!
//! This library holds the shared harness.

pub mod jitter;
pub mod procs;
pub mod wire;

/// The daemon's cycle and the emulator on one in-memory bus: the simulator
/// itself (`epw_tools::sim::lockstep`), which the tests drive period by period.
pub use epw_tools::sim::lockstep::{Lockstep, Sample};
