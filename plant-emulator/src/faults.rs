//! Fault injection on what the devices send: which faults act now (the
//! scenario's and those commanded at runtime), which stream each targets,
//! and what they do to a frame or its alive counter. Every frame leaves
//! through [`Emulator::send`], which counts it.

use crate::{Emulator, FaultKind, TX_FB_L, TX_FB_R, TX_INC, TX_JOY, Target};
use can_bus::Bus;
use can_proto::Frame;

impl Emulator {
    pub(crate) fn faults_now(&self, t: f64) -> impl Iterator<Item = FaultKind> + '_ {
        self.scenario_faults.iter().chain(self.runtime_faults.iter().flatten()).filter(move |f| f.active(t)).map(|f| f.kind)
    }

    pub(crate) fn fault_on(&self, t: f64, pred: impl Fn(&FaultKind) -> bool) -> bool {
        // Most periods of most runs have no fault at all: skip the search.
        if self.scenario_faults.is_empty() && self.runtime_faults.iter().all(Option::is_none) {
            return false;
        }
        self.faults_now(t).any(|k| pred(&k))
    }

    pub(crate) fn targets(target: Target, stream: usize) -> bool {
        matches!(
            (target, stream),
            (Target::FeedbackR, TX_FB_R)
                | (Target::FeedbackL, TX_FB_L)
                | (Target::Feedback, TX_FB_R | TX_FB_L)
                | (Target::Joystick, TX_JOY)
                | (Target::Inclinometer, TX_INC)
        )
    }

    /// The counter for a protected stream, with counter faults applied.
    pub(crate) fn next_counter(&mut self, stream: usize, t: f64) -> u8 {
        let repeat = self.fault_on(t, |k| matches!(k, FaultKind::RepeatCounter { target } if Self::targets(*target, stream)));
        let skip = self
            .faults_now(t)
            .filter_map(|k| match k {
                FaultKind::SkipCounter { target, skip } if Self::targets(target, stream) => Some(skip),
                _ => None,
            })
            .max();
        let c = if repeat {
            self.last_tx[stream]
        } else {
            for _ in 0..skip.unwrap_or(0) {
                self.tx[stream].next_value();
            }
            self.tx[stream].next_value()
        };
        self.last_tx[stream] = c;
        c
    }

    /// The frame faults of `stream` at `t` on a frame as it is made: a
    /// corrupted CRC byte, a byte short.
    pub(crate) fn apply_frame_faults(&self, frame: &mut Frame, stream: usize, t: f64) {
        if self.fault_on(t, |k| matches!(k, FaultKind::CorruptCrc { target } if Self::targets(*target, stream))) {
            frame.data[0] ^= 0xA5;
        }
        if self.fault_on(t, |k| matches!(k, FaultKind::WrongLength { target } if Self::targets(*target, stream))) && frame.len > 0 {
            frame.len -= 1;
            frame.data[frame.len as usize] = 0;
        }
    }

    /// Sends a protected frame with the frame faults of its stream applied.
    pub(crate) fn send_stream(&mut self, bus: &mut impl Bus, stream: usize, mut frame: Frame, t: f64) {
        self.apply_frame_faults(&mut frame, stream, t);
        self.send(bus, &frame);
    }

    pub(crate) fn send(&mut self, bus: &mut impl Bus, frame: &Frame) {
        match bus.try_send(frame) {
            Ok(()) => self.counters.frames_tx += 1,
            Err(_) => self.counters.tx_errors += 1,
        }
    }
}
