//! epw-tools: what runs beside the chair's service, never inside it.
//!
//! - [`sim`]: the lockstep simulator (the scan cycle of `epw-cycle` against
//!   the `epw-plant` emulator over an in-memory bus, in simulated time), the
//!   sweep engine and the simulator console's engine (`epw simulate`,
//!   `epw sweep`, `epw console`);
//! - [`commission`]: the commissioning test program and the identification
//!   of a chair's parameters (`epw commission`, `epw identify`);
//! - [`replay`]: a recorded candump log through the real scan cycle
//!   (`epw replay`);
//! - [`decode`], [`encode`]: candump logs for people, frames for `cansend`;
//! - [`args`]: the command lines of `epw` and `epw-plant` (clap); [`docs_gen`]:
//!   their man pages and shell completions (and `epwd`'s).

#![allow(clippy::needless_range_loop)] // index loops read as the equations do

pub mod args;
pub mod commission;
pub mod decode;
pub mod docs_gen;
pub mod encode;
pub mod replay;
pub mod sim;
