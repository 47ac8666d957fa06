//! The user's input, whatever it is (issue 26; docs/driving.md, "Inputs"):
//! a proportional joystick, a switch array, sip-and-puff or a head array,
//! one active per profile, made into what the rest of the cycle already
//! understands: a deflection `(x, y)` in [-1, 1]², when it was heard, and
//! whether the user's stop switch reads open. Pure steps; the drive logic
//! runs them every cycle with the supervisor's state as the last cycle
//! left it.
//!
//! - [`config`]: `[inputs]` and each profile's `input` and `drive`;
//! - [`debounce`]: a switch counts once it has held for `debounce_ms`,
//!   and lets go at once (what starts motion waits; what stops it never);
//! - [`sip_puff`]: a pressure into soft and hard sips and puffs against
//!   the user's calibration, each settled before it starts motion;
//! - [`modes`]: momentary, latched and single-switch scanning over the
//!   four directions;
//! - [`head_array`]: three proportional pads and the reverse toggle.

pub mod config;
mod debounce;
mod head_array;
mod modes;
mod sip_puff;

pub use config::{InputsConfig, ProfileInput};
pub use debounce::{Debounced, Held};
pub use head_array::{HeadArray, HeadEvent};
pub use modes::{DirectionDrive, DriveStep, LatchEvent};
pub use sip_puff::classify as classify_sip_puff;
