//! The simulator's scenario: the model's scenario file with the
//! controller's `[shaping]` and `[clf]` sections checked. The simulator
//! itself (the daemon's scan cycle against the plant emulator) is
//! `epw_tools::sim`; this crate's steps run inside it unchanged.

pub mod scenario;

pub use scenario::{Motor, Scenario, ScenarioError};
