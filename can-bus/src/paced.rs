//! A bus that spaces what it sends as a 1 Mbit/s wire would (vcan has no
//! bit rate): each frame's worst-case stuffed length at 1 µs a bit, on the
//! monotonic clock; and that counts the bits of everything it sends and
//! hears (the measured bus load). The emulator puts its SocketCAN bus in one.

use crate::{Bus, Received, RecvError, SendError};
use can_proto::{Frame, busload};

/// [`Bus`] `B`, paced like a wire when `pace` is set.
pub struct PacedBus<B> {
    inner: B,
    pace: bool,
    wire_free_ns: i64,
    bits: u64,
}

impl<B> PacedBus<B> {
    /// `inner`, paced when `pace`.
    pub fn new(inner: B, pace: bool) -> PacedBus<B> {
        PacedBus { inner, pace, wire_free_ns: 0, bits: 0 }
    }

    /// Whether it paces.
    pub fn paces(&self) -> bool {
        self.pace
    }

    /// Stuffed bits sent and heard so far.
    pub fn bits(&self) -> u64 {
        self.bits
    }
}

impl<B: Bus> Bus for PacedBus<B> {
    fn try_recv(&mut self) -> Result<Option<Received>, RecvError> {
        let r = self.inner.try_recv();
        if let Ok(Some(Received::Frame(f))) = &r {
            self.bits += busload::stuffed_bits(f.len) as u64;
        }
        r
    }

    fn try_send(&mut self, frame: &Frame) -> Result<(), SendError> {
        let bits = busload::stuffed_bits(frame.len) as i64;
        if self.pace {
            let now = epw_rt::monotonic_ns();
            if self.wire_free_ns > now {
                epw_rt::sleep_until_ns(self.wire_free_ns);
            }
            self.wire_free_ns = self.wire_free_ns.max(now) + bits * 1000;
        }
        self.bits += bits as u64;
        self.inner.try_send(frame)
    }

    fn rx_age_s(&self) -> Option<f64> {
        self.inner.rx_age_s()
    }

    fn rx_stamp_ns(&self) -> Option<i64> {
        self.inner.rx_stamp_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MemHub;

    #[test]
    fn counts_the_stuffed_bits_it_sends_and_hears() {
        let hub = MemHub::new(16);
        let mut a = PacedBus::new(hub.endpoint(), false);
        let mut b = PacedBus::new(hub.endpoint(), false);
        let f = Frame::new(0x200, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        a.try_send(&f).unwrap();
        assert!(matches!(b.try_recv(), Ok(Some(Received::Frame(_)))));
        let n = busload::stuffed_bits(8) as u64;
        assert_eq!((a.bits(), b.bits()), (n, n));
    }

    #[test]
    fn a_paced_bus_spaces_frames_by_their_wire_time() {
        let hub = MemHub::new(64);
        let mut a = PacedBus::new(hub.endpoint(), true);
        let f = Frame::new(0x200, &[0; 8]).unwrap();
        let t0 = epw_rt::monotonic_ns();
        for _ in 0..20 {
            a.try_send(&f).unwrap();
        }
        // 19 waits of one frame's wire time at least (the first goes at once).
        let min_ns = 19 * busload::stuffed_bits(8) as i64 * 1000;
        assert!(epw_rt::monotonic_ns() - t0 >= min_ns);
    }
}
