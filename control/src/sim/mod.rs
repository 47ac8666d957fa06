//! The lockstep simulator's core: a scenario and one control period of
//! shaper + controller + model plant as a pure step ([`Stepper`]), with no
//! clock and no I/O. `epwd simulate` runs it over a whole timeline
//! ([`run`]); the simulator console in `epw-plant` runs it paced, with the
//! joystick, slope and disturbances coming from the page.

pub mod runner;
pub mod scenario;

pub use runner::{SimRun, Stepper, disturbance_at, run};
pub use scenario::{Motor, Scenario, ScenarioError};
