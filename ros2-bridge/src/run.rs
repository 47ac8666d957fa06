//! The bridge's loop over a bus: every millisecond, the frames the bus
//! holds into the core, the node's samples into the core, the core's
//! frames onto the bus and its messages to the node. One function for the
//! real bus and the in-memory one.

use crate::core::{BridgeCore, RosIn, RosOut};
use can_bus::{Bus, Received};
use std::sync::mpsc::{Receiver, Sender};

/// What one pass did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pass {
    /// Frames read.
    pub frames_in: u32,
    /// Frames sent.
    pub frames_out: u32,
    /// Sends the bus refused.
    pub send_errors: u32,
}

/// One pass at `now_s`: drain `bus` (at most `max_frames`), take the node's
/// samples, tick, send.
pub fn pass(core: &mut BridgeCore, bus: &mut impl Bus, input: &Receiver<RosIn>, out: &Sender<RosOut>, now_s: f64, max_frames: u32) -> Pass {
    let mut p = Pass::default();
    let mut publish = |m: RosOut| {
        let _ = out.send(m);
    };
    for _ in 0..max_frames {
        match bus.try_recv() {
            Ok(Some(Received::Frame(f))) => {
                p.frames_in += 1;
                core.on_frame(&f, now_s, &mut publish);
            }
            Ok(Some(_)) => p.frames_in += 1,
            Ok(None) | Err(_) => break,
        }
    }
    while let Ok(m) = input.try_recv() {
        core.on_ros(m);
    }
    let mut frames = Vec::new();
    core.tick(now_s, &mut |f| frames.push(f), &mut publish);
    for f in &frames {
        match bus.try_send(f) {
            Ok(()) => p.frames_out += 1,
            Err(_) => p.send_errors += 1,
        }
    }
    p
}
