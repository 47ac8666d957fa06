//! Seating (issue 26; docs/driving.md, "Seating"): the seat module's four
//! actuators (tilt, recline, leg rests, lift) with their angle sensors, as
//! commercial controllers handle them. Pure steps; the drive logic runs
//! [`Seat::sense`] before the supervisor (what the seat allows the drive)
//! and [`Seat::command`] after it (what the drive allows the seat).
//!
//! - [`config`]: `[seating]`, each actuator's range, rate and speed bands,
//!   and the memory positions;
//! - [`bands`]: the drive's top speed from the seat's angles (above an
//!   actuator's top band driving is locked);
//! - [`actuators`]: the seat's state: plausibility (a silent module, an
//!   angle out of range, a jump no actuator makes, motion nobody asked
//!   for: each a drive inhibit), and the moves (only at standstill,
//!   memory positions landed within `landing_deg`).

mod actuators;
mod bands;
pub mod config;

pub use actuators::{Seat, SeatEvent, SeatFault, SeatPermit, SeatSense};
pub use bands::speed_cap_m_s;

/// The seat moves once the chair has been parked on its brakes and still
/// this long, s: a chair that has just stopped settles on them first.
pub const SEAT_PARKED_S: f64 = 0.5;
pub use config::{ActuatorConfig, Band, MAX_BANDS, MAX_MEMORIES, SeatingConfig};
