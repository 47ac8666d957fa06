//! The sensors: the inclinometer, and the emulator's PlantTruth (test
//! telemetry).

use super::*;

/// The tilt sensor's reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inclinometer {
    /// Alive counter.
    pub counter: u8,
    /// Pitch, rad, nose up positive (0.01° on the wire).
    pub pitch_rad: f64,
    /// Roll, rad, right side down positive (0.01° on the wire).
    pub roll_rad: f64,
}

impl Inclinometer {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::INCLINOMETER)
            .put(at::INC_PITCH, self.pitch_rad.to_degrees())
            .put(at::INC_ROLL, self.roll_rad.to_degrees())
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::INCLINOMETER, frame)?;
        Ok(Inclinometer { counter: d.counter, pitch_rad: d.get(at::INC_PITCH)?.to_radians(), roll_rad: d.get(at::INC_ROLL)?.to_radians() })
    }
}

/// The emulated chassis' true pose (test telemetry; not protected).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantTruth {
    /// World x, m (1 mm, ±131 m).
    pub x_m: f64,
    /// World y, m (1 mm, ±131 m).
    pub y_m: f64,
    /// Height, m (1 mm, ±8.19 m).
    pub z_m: f64,
    /// Heading, rad, wrapped to (−π, π] on encoding.
    pub heading_rad: f64,
}

impl PlantTruth {
    /// The frame (values saturate at their ranges).
    pub fn encode(&self) -> Frame {
        let h = wrap_pi(self.heading_rad);
        Enc::new(&defs::PLANT_TRUTH)
            .put(at::PT_X, self.x_m)
            .put(at::PT_Y, self.y_m)
            .put(at::PT_Z, self.z_m)
            .put(at::PT_HEADING, h)
            .finish(0)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::PLANT_TRUTH, frame)?;
        Ok(PlantTruth { x_m: d.get(at::PT_X)?, y_m: d.get(at::PT_Y)?, z_m: d.get(at::PT_Z)?, heading_rad: d.get(at::PT_HEADING)? })
    }
}

/// An angle wrapped to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let tau = core::f64::consts::TAU;
    let mut w = a % tau;
    if w > core::f64::consts::PI {
        w -= tau;
    } else if w <= -core::f64::consts::PI {
        w += tau;
    }
    w
}
