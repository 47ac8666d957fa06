//! An in-memory bus for single-threaded lockstep tests: every endpoint sees
//! every frame the others send (a broadcast bus), in order, through
//! fixed-capacity queues allocated up front. No lock: the endpoints share a
//! `RefCell` on one thread.

use crate::{Bus, Received, RecvError, SendError};
use can_proto::Frame;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

struct Hub {
    inboxes: Vec<VecDeque<Received>>,
    capacity: usize,
    dropped: Vec<u64>,
    sent: u64,
}

/// The shared medium; make endpoints with [`MemHub::endpoint`].
#[derive(Clone)]
pub struct MemHub(Rc<RefCell<Hub>>);

impl MemHub {
    /// A hub whose endpoints each queue up to `capacity` items.
    pub fn new(capacity: usize) -> MemHub {
        MemHub(Rc::new(RefCell::new(Hub { inboxes: Vec::new(), capacity, dropped: Vec::new(), sent: 0 })))
    }

    /// A new endpoint on this hub.
    pub fn endpoint(&self) -> MemBus {
        let mut h = self.0.borrow_mut();
        let cap = h.capacity;
        h.inboxes.push(VecDeque::with_capacity(cap));
        h.dropped.push(0);
        MemBus { hub: self.clone(), index: h.inboxes.len() - 1, refuse_sends: false }
    }

    /// Delivers an item to every endpoint but `from` (for injecting error
    /// frames or foreign traffic in tests, pass `usize::MAX`).
    pub fn broadcast(&self, from: usize, item: Received) {
        let mut h = self.0.borrow_mut();
        let cap = h.capacity;
        h.sent += 1;
        let Hub { inboxes, dropped, .. } = &mut *h;
        for (i, q) in inboxes.iter_mut().enumerate() {
            if i == from {
                continue;
            }
            if q.len() < cap {
                q.push_back(item);
            } else {
                dropped[i] += 1;
            }
        }
    }

    /// Frames dropped because endpoint `index`'s queue was full.
    pub fn dropped(&self, index: usize) -> u64 {
        self.0.borrow().dropped[index]
    }

    /// Items broadcast so far.
    pub fn sent(&self) -> u64 {
        self.0.borrow().sent
    }
}

/// One endpoint of a [`MemHub`].
pub struct MemBus {
    hub: MemHub,
    index: usize,
    /// When set, every send is refused as a full queue (to test ENOBUFS).
    pub refuse_sends: bool,
}

impl MemBus {
    /// This endpoint's index on the hub.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Items waiting for this endpoint.
    pub fn pending(&self) -> usize {
        self.hub.0.borrow().inboxes[self.index].len()
    }
}

impl Bus for MemBus {
    fn try_recv(&mut self) -> Result<Option<Received>, RecvError> {
        Ok(self.hub.0.borrow_mut().inboxes[self.index].pop_front())
    }

    fn try_send(&mut self, frame: &Frame) -> Result<(), SendError> {
        if self.refuse_sends {
            return Err(SendError::QueueFull);
        }
        self.hub.broadcast(self.index, Received::Frame(*frame));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcast_reaches_the_others_in_order_and_bounded() {
        let hub = MemHub::new(2);
        let mut a = hub.endpoint();
        let mut b = hub.endpoint();
        let mut c = hub.endpoint();
        for id in [1u16, 2, 3] {
            a.try_send(&Frame::new(id, &[id as u8]).unwrap()).unwrap();
        }
        assert_eq!(a.try_recv().unwrap(), None, "a sender does not hear itself");
        for bus in [&mut b, &mut c] {
            assert!(matches!(bus.try_recv().unwrap(), Some(Received::Frame(f)) if f.id == 1));
            assert!(matches!(bus.try_recv().unwrap(), Some(Received::Frame(f)) if f.id == 2));
            assert_eq!(bus.try_recv().unwrap(), None);
        }
        assert_eq!(hub.dropped(1), 1);
        a.refuse_sends = true;
        assert_eq!(a.try_send(&Frame::default()), Err(SendError::QueueFull));
    }
}
