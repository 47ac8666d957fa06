//! The bus the scan cycle and the plant emulator run over, behind one small
//! trait, so the same code runs against an in-memory bus in `cargo test`
//! and against a kernel SocketCAN interface in the daemon.
//!
//! Both calls are non-blocking: `try_recv` returns `Ok(None)` when nothing
//! waits, `try_send` refuses with [`SendError::QueueFull`] rather than wait.

mod mem;
mod paced;
mod socket;

pub use mem::{MemBus, MemHub};
pub use paced::PacedBus;
pub use socket::{SocketCanBus, SocketOptions};

use can_proto::Frame;

/// What the controller's error frames say about the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ControllerState {
    /// The controller went bus-off.
    pub bus_off: bool,
    /// The controller is error-passive (TX or RX).
    pub error_passive: bool,
    /// The controller reached the error warning level.
    pub warning: bool,
    /// The controller restarted after bus-off.
    pub restarted: bool,
    /// The controller is back to error-active (its error counters fell
    /// below 96; Linux's CAN_ERR_CRTL_ACTIVE).
    pub error_active: bool,
}

impl ControllerState {
    /// Whether this report says the controller is no longer error-passive:
    /// back to error-active, or a state report of error-warning without a
    /// passive bit (the kernel reports each state change as it happens, so
    /// a loose connector that recovers clears the error-passive condition
    /// without a bus-off and restart).
    pub fn leaves_error_passive(&self) -> bool {
        self.error_active || (self.warning && !self.error_passive)
    }
}

/// One thing read from the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// A classic data frame with an 11-bit identifier.
    Frame(Frame),
    /// A frame that is not the contract's (extended, remote, FD).
    Foreign,
    /// An error frame from the CAN controller.
    Error(ControllerState),
}

/// A send that did not happen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SendError {
    /// The transmit queue is full (ENOBUFS/EAGAIN): the frame was dropped.
    #[error("transmit queue full")]
    QueueFull,
    /// The interface is down or gone.
    #[error("interface down")]
    Down,
    /// Another OS error (errno).
    #[error("send failed (errno {0})")]
    Os(i32),
}

/// A receive that failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RecvError {
    /// The interface is down or gone.
    #[error("interface down")]
    Down,
    /// Another OS error (errno).
    #[error("receive failed (errno {0})")]
    Os(i32),
}

/// A CAN bus endpoint: non-blocking receive and send.
pub trait Bus {
    /// The next waiting item, or `None` when there is nothing.
    fn try_recv(&mut self) -> Result<Option<Received>, RecvError>;
    /// Queues a frame for sending without blocking.
    fn try_send(&mut self, frame: &Frame) -> Result<(), SendError>;
    /// How long ago the item last returned by `try_recv` reached the socket,
    /// s, when the bus knows (the kernel's receive timestamp); `None` otherwise.
    fn rx_age_s(&self) -> Option<f64> {
        None
    }
    /// The kernel's receive stamp of the item last returned by `try_recv`
    /// (CLOCK_REALTIME, ns since the epoch, as candump logs it), when the
    /// bus has one.
    fn rx_stamp_ns(&self) -> Option<i64> {
        None
    }
}

mod queue;
pub use queue::QueueBus;
