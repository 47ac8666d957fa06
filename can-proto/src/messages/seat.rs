//! Seating (docs/driving.md, "Seating"): what the user asks of the seat
//! (SeatRequest, hold to run, from the joystick module in seat mode), what
//! epwd lets the actuators do (SeatCommand: each moves only at standstill),
//! and what the seat module's angle sensors read (SeatStatus), from which
//! epwd takes the drive's speed band.

use super::*;

/// What the user asks of the seat while a seat control is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeatRequest {
    /// Alive counter.
    pub counter: u8,
    /// The actuator to move (`None`: no move).
    pub actuator: Actuator,
    /// Which way.
    pub movement: SeatMove,
    /// A memory position to go to, 1–4 (0: none); it wins over a move.
    pub memory: u8,
}

impl Default for SeatRequest {
    fn default() -> Self {
        SeatRequest { counter: 0, actuator: Actuator::None, movement: SeatMove::Stop, memory: 0 }
    }
}

impl SeatRequest {
    /// Whether it asks for anything.
    pub fn any(&self) -> bool {
        self.memory != 0 || (self.actuator != Actuator::None && self.movement != SeatMove::Stop)
    }
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::SEAT_REQUEST)
            .put_raw(at::SR_ACTUATOR, self.actuator.code() as i64)
            .put_raw(at::SR_MOVE, self.movement.code() as i64)
            .put_raw(at::SR_MEMORY, self.memory as i64)
            .finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::SEAT_REQUEST, frame)?;
        Ok(SeatRequest {
            counter: d.counter,
            actuator: d.code(at::SR_ACTUATOR, Actuator::from_code)?,
            movement: d.code(at::SR_MOVE, SeatMove::from_code)?,
            memory: d.get(at::SR_MEMORY)? as u8,
        })
    }
}

/// Each actuator's move, as epwd allows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeatCommand {
    /// Alive counter.
    pub counter: u8,
    /// `[tilt, recline, legs, lift]` ([`Actuator::MOVABLE`]'s order).
    pub moves: [SeatMove; 4],
}

impl Default for SeatCommand {
    fn default() -> Self {
        SeatCommand { counter: 0, moves: [SeatMove::Stop; 4] }
    }
}

impl SeatCommand {
    /// The frame.
    pub fn encode(&self) -> Frame {
        let mut e = Enc::new(&defs::SEAT_COMMAND);
        for (k, m) in self.moves.iter().enumerate() {
            e = e.put_raw(at::SC_TILT + k, m.code() as i64);
        }
        e.finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::SEAT_COMMAND, frame)?;
        let mut moves = [SeatMove::Stop; 4];
        for (k, m) in moves.iter_mut().enumerate() {
            *m = d.code(at::SC_TILT + k, SeatMove::from_code)?;
        }
        Ok(SeatCommand { counter: d.counter, moves })
    }
}

/// The seat module's angle sensors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SeatStatus {
    /// Alive counter.
    pub counter: u8,
    /// `[tilt, recline, legs, lift]`, degrees (0.1° on the wire).
    pub angle_deg: [f64; 4],
    /// The module reports a fault of its own.
    pub module_fault: bool,
}

impl SeatStatus {
    /// The frame.
    pub fn encode(&self) -> Frame {
        let mut e = Enc::new(&defs::SEAT_STATUS);
        for (k, a) in self.angle_deg.iter().enumerate() {
            e = e.put(at::SS_TILT + k, *a);
        }
        e.flag(at::SS_FAULT, self.module_fault).finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::SEAT_STATUS, frame)?;
        let mut angle_deg = [0.0; 4];
        for (k, a) in angle_deg.iter_mut().enumerate() {
            *a = d.get(at::SS_TILT + k)?;
        }
        Ok(SeatStatus { counter: d.counter, angle_deg, module_fault: d.flag(at::SS_FAULT) })
    }
}
