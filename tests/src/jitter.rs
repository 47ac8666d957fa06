//! The daemon's end of the in-memory bus with late delivery: each frame
//! reaches the daemon's socket some time after it was sent, as over a loaded
//! bus (arbitration) or from a sender whose task ran late, in order, and the
//! bus reports how long ago each frame arrived (as the kernel's receive
//! timestamp does). Deterministic: the delays come from a seeded generator.

use can_bus::{Bus, MemBus, Received, RecvError, SendError};
use can_proto::Frame;
use std::collections::VecDeque;

/// A [`MemBus`] whose received frames arrive `0..max_delay_s` late.
pub struct JitterBus {
    inner: MemBus,
    pending: VecDeque<(f64, Received)>,
    now_s: f64,
    last_age_s: Option<f64>,
    last_arrival_s: f64,
    rng: u64,
    max_delay_s: f64,
}

impl JitterBus {
    /// Wraps `inner`; delays uniform in `[0, max_delay_s)`, from `seed`.
    pub fn new(inner: MemBus, max_delay_s: f64, seed: u64) -> JitterBus {
        JitterBus {
            inner,
            pending: VecDeque::with_capacity(4096),
            now_s: 0.0,
            last_age_s: None,
            last_arrival_s: f64::NEG_INFINITY,
            rng: seed.max(1),
            max_delay_s,
        }
    }

    /// The time now, s (the daemon's clock): frames sent before are taken
    /// from the hub and given their arrival time.
    pub fn set_now(&mut self, now_s: f64) {
        self.now_s = now_s;
        while let Ok(Some(item)) = self.inner.try_recv() {
            // xorshift64*: a uniform delay, and FIFO order kept.
            self.rng ^= self.rng >> 12;
            self.rng ^= self.rng << 25;
            self.rng ^= self.rng >> 27;
            let u = (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
            let arrival = (now_s + u * self.max_delay_s).max(self.last_arrival_s);
            self.last_arrival_s = arrival;
            self.pending.push_back((arrival, item));
        }
    }
}

impl Bus for JitterBus {
    fn try_recv(&mut self) -> Result<Option<Received>, RecvError> {
        match self.pending.front() {
            Some(&(arrival, item)) if arrival <= self.now_s => {
                self.pending.pop_front();
                self.last_age_s = Some(self.now_s - arrival);
                Ok(Some(item))
            }
            _ => Ok(None),
        }
    }

    fn try_send(&mut self, frame: &Frame) -> Result<(), SendError> {
        self.inner.try_send(frame)
    }

    fn rx_age_s(&self) -> Option<f64> {
        self.last_age_s
    }
}
