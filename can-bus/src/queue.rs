//! A point-to-point in-memory bus between two threads: two bounded
//! lock-free queues (crossbeam's `ArrayQueue`), allocated up front. For
//! tests and benchmarks that run the real-time loop on its own thread.

use crate::{Bus, Received, RecvError, SendError};
use can_proto::Frame;
use crossbeam_queue::ArrayQueue;
use std::sync::Arc;

/// One end of a [`QueueBus::pair`].
pub struct QueueBus {
    rx: Arc<ArrayQueue<Received>>,
    tx: Arc<ArrayQueue<Received>>,
}

impl QueueBus {
    /// Two connected ends, each queue holding up to `capacity` items.
    pub fn pair(capacity: usize) -> (QueueBus, QueueBus) {
        let a = Arc::new(ArrayQueue::new(capacity));
        let b = Arc::new(ArrayQueue::new(capacity));
        (QueueBus { rx: a.clone(), tx: b.clone() }, QueueBus { rx: b, tx: a })
    }

    /// Delivers an item to the other end as if it came from the wire.
    pub fn inject(&self, item: Received) -> bool {
        self.tx.push(item).is_ok()
    }
}

impl Bus for QueueBus {
    fn try_recv(&mut self) -> Result<Option<Received>, RecvError> {
        Ok(self.rx.pop())
    }

    fn try_send(&mut self, frame: &Frame) -> Result<(), SendError> {
        self.tx.push(Received::Frame(*frame)).map_err(|_| SendError::QueueFull)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_delivers_across_threads_and_refuses_when_full() {
        let (mut a, mut b) = QueueBus::pair(2);
        std::thread::spawn(move || {
            a.try_send(&Frame::new(1, &[1]).unwrap()).unwrap();
            a.try_send(&Frame::new(2, &[2]).unwrap()).unwrap();
            assert_eq!(a.try_send(&Frame::new(3, &[3]).unwrap()), Err(SendError::QueueFull));
        })
        .join()
        .unwrap();
        assert!(matches!(b.try_recv().unwrap(), Some(Received::Frame(f)) if f.id == 1));
        assert!(matches!(b.try_recv().unwrap(), Some(Received::Frame(f)) if f.id == 2));
        assert_eq!(b.try_recv().unwrap(), None);
    }
}
