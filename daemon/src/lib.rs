//! epwd: the epw drive controller.
//!
//! - [`control`]: the control laws and the reference shaping, pure `step`s
//!   (the `epw-control` crate, shared with the simulator console);
//! - [`decode`]: `epwd decode`, candump logs for people;
//! - [`sim`]: the lockstep simulator that runs those same steps against the
//!   `epw-model` plant in simulated time (`epwd simulate`).

#![allow(clippy::needless_range_loop)] // index loops read as the equations do

pub use epw_control as control;
pub mod battery;
pub mod brake;
pub mod commission;
pub mod cycle;
pub mod decode;
pub mod encode;
pub mod estimator;
pub mod profiles;
pub mod replay;
pub mod rt;
pub mod service;
pub mod sim;
pub mod supervisor;
