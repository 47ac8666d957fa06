//! A raw SocketCAN socket as a [`Bus`]: non-blocking, kernel receive filters
//! for the identifiers the node consumes, controller error frames enabled
//! (bus-off, error-passive, restart), and a transmit that never blocks: a
//! full queue (ENOBUFS, EAGAIN) is reported as [`SendError::QueueFull`].
//!
//! Reads go through `read_frame_with_timestamp` (`recvmsg` into stack buffers),
//! so each frame carries the kernel's arrival time.

use crate::{Bus, ControllerState, Received, RecvError, SendError};
use can_proto::Frame;
use socketcan::{CanFilter, CanFrame, CanSocket, Socket, SocketOptions as _};
use std::io;

/// How to open the socket.
#[derive(Debug, Clone, Default)]
pub struct SocketOptions {
    /// Identifiers to receive; empty receives everything.
    pub receive_ids: Vec<u16>,
    /// Receive controller error frames.
    pub error_frames: bool,
}

/// A SocketCAN raw socket.
pub struct SocketCanBus {
    socket: CanSocket,
    last_age_s: Option<f64>,
    last_stamp_ns: Option<i64>,
    timestamps: bool,
}

// Linux <linux/can/error.h>.
const CAN_ERR_CRTL: u32 = 0x0000_0004;
const CAN_ERR_BUSOFF: u32 = 0x0000_0040;
const CAN_ERR_RESTARTED: u32 = 0x0000_0100;
const CAN_ERR_CRTL_RX_WARNING: u8 = 0x04;
const CAN_ERR_CRTL_TX_WARNING: u8 = 0x08;
const CAN_ERR_CRTL_RX_PASSIVE: u8 = 0x10;
const CAN_ERR_CRTL_TX_PASSIVE: u8 = 0x20;
const CAN_ERR_CRTL_ACTIVE: u8 = 0x40;

impl SocketCanBus {
    /// Opens `interface` (e.g. `can0`, `vcan0`).
    pub fn open(interface: &str, options: &SocketOptions) -> io::Result<SocketCanBus> {
        let socket = CanSocket::open(interface)?;
        socket.set_nonblocking(true)?;
        if !options.receive_ids.is_empty() {
            let filters: Vec<CanFilter> = options
                .receive_ids
                .iter()
                .map(|&id| CanFilter::new(id as u32, libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG))
                .collect();
            socket.set_filters(&filters)?;
        }
        if options.error_frames {
            socket.set_error_filter(CAN_ERR_CRTL | CAN_ERR_BUSOFF | CAN_ERR_RESTARTED)?;
        }
        // The kernel stamps each frame as it reaches the socket, so a late
        // cycle still knows when the sample arrived.
        let timestamps = socket.set_recv_timestamp(true).is_ok();
        Ok(SocketCanBus { socket, last_age_s: None, last_stamp_ns: None, timestamps })
    }
}

fn recv_error(e: &io::Error) -> RecvError {
    match e.raw_os_error() {
        Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO) => RecvError::Down,
        Some(n) => RecvError::Os(n),
        None => RecvError::Os(0),
    }
}

/// A socketcan frame as the contract sees it.
fn classify(frame: CanFrame) -> Received {
    use socketcan::EmbeddedFrame;
    match frame {
        CanFrame::Data(d) => match Frame::try_from(&d) {
            Ok(f) => Received::Frame(f),
            Err(_) => Received::Foreign,
        },
        CanFrame::Remote(_) => Received::Foreign,
        CanFrame::Error(e) => {
            let class = e.error_bits();
            let ctrl = e.data().get(1).copied().unwrap_or(0);
            Received::Error(controller_state(class, ctrl))
        }
    }
}

/// The longest a frame can plausibly have waited in the socket, s. The
/// kernel stamps frames on CLOCK_REALTIME (SO_TIMESTAMPNS), which jumps when
/// the time is set (a first time sync on a board without a real-time clock,
/// `date -s`): a frame received before a jump forward would read as hours
/// old and fault FeedbackTimeout at speed. An age beyond this, or negative
/// (a jump back), is not believed: the frame counts as just arrived. The
/// cycle drains the socket every period, and a stall this long faults as
/// overruns anyway.
pub const MAX_PLAUSIBLE_AGE_S: f64 = 0.5;

/// A frame's age from its kernel stamp, or `None` (just arrived) when the
/// wall clock moved under it.
pub fn age_from_stamp(now: std::time::SystemTime, stamp: std::time::SystemTime) -> Option<f64> {
    now.duration_since(stamp).ok().map(|d| d.as_secs_f64()).filter(|&a| a <= MAX_PLAUSIBLE_AGE_S)
}

/// The controller's state from an error frame's class bits and its
/// controller byte (`data[1]`, meaningful with CAN_ERR_CRTL).
pub fn controller_state(class: u32, ctrl: u8) -> ControllerState {
    let crtl = class & CAN_ERR_CRTL != 0;
    ControllerState {
        bus_off: class & CAN_ERR_BUSOFF != 0,
        error_passive: crtl && ctrl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE) != 0,
        warning: crtl && ctrl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING) != 0,
        restarted: class & CAN_ERR_RESTARTED != 0,
        error_active: crtl && ctrl & CAN_ERR_CRTL_ACTIVE != 0,
    }
}

impl Bus for SocketCanBus {
    fn try_recv(&mut self) -> Result<Option<Received>, RecvError> {
        if !self.timestamps {
            // The kernel refused SO_TIMESTAMPNS: read without ages.
            self.last_age_s = None;
            self.last_stamp_ns = None;
            return match self.socket.read_frame() {
                Ok(f) => Ok(Some(classify(f))),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => Ok(None),
                Err(e) => Err(recv_error(&e)),
            };
        }
        // All the stamps the kernel gave: a frame without SO_TIMESTAMPNS is
        // kept, as just arrived (`read_frame_with_timestamp` refused it as
        // InvalidData after reading it, so that frame was lost).
        let (frame, stamps) = match self.socket.read_frame_with_timestamps() {
            Ok(x) => x,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => return Ok(None),
            Err(e) if e.kind() == io::ErrorKind::InvalidData => {
                // A read of another size than a classic frame: not the
                // contract's, and counted as such.
                self.last_age_s = None;
                self.last_stamp_ns = None;
                return Ok(Some(Received::Foreign));
            }
            Err(e) => return Err(recv_error(&e)),
        };
        self.last_age_s = stamps.socket.and_then(|stamp| age_from_stamp(std::time::SystemTime::now(), stamp));
        self.last_stamp_ns =
            stamps.socket.and_then(|s| s.duration_since(std::time::UNIX_EPOCH).ok()).and_then(|d| i64::try_from(d.as_nanos()).ok());
        Ok(Some(classify(frame)))
    }

    fn rx_age_s(&self) -> Option<f64> {
        self.last_age_s
    }

    fn rx_stamp_ns(&self) -> Option<i64> {
        self.last_stamp_ns
    }

    fn try_send(&mut self, frame: &Frame) -> Result<(), SendError> {
        let f: CanFrame = (*frame).into();
        match self.socket.write_frame(&f) {
            Ok(()) => Ok(()),
            Err(e) => Err(match e.raw_os_error() {
                Some(libc::ENOBUFS) | Some(libc::EAGAIN) => SendError::QueueFull,
                Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO) => SendError::Down,
                Some(n) => SendError::Os(n),
                None => SendError::Os(0),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_clock_jump_does_not_age_a_frame() {
        use std::time::{Duration, SystemTime};
        let t = SystemTime::UNIX_EPOCH + Duration::from_secs(1_000_000);
        assert_eq!(age_from_stamp(t + Duration::from_micros(300), t), Some(0.0003));
        // `date -s` one hour ahead between the stamp and the read.
        assert_eq!(age_from_stamp(t + Duration::from_secs(3600), t), None);
        // The clock set back.
        assert_eq!(age_from_stamp(t, t + Duration::from_secs(60)), None);
        assert_eq!(age_from_stamp(t + Duration::from_millis(400), t), Some(0.4));
    }

    #[test]
    fn error_frames_decode_to_controller_states() {
        let passive = controller_state(CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE);
        assert!(passive.error_passive && !passive.leaves_error_passive());
        let active = controller_state(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE);
        assert!(active.error_active && active.leaves_error_passive());
        let warning = controller_state(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_WARNING);
        assert!(warning.warning && warning.leaves_error_passive(), "passive → warning is a recovery");
        // An overflow report (controller byte 0x01) says nothing of the state.
        assert!(!controller_state(CAN_ERR_CRTL, 0x01).leaves_error_passive());
        let off = controller_state(CAN_ERR_BUSOFF, 0);
        assert!(off.bus_off && !off.error_passive);
        assert!(controller_state(CAN_ERR_RESTARTED, 0).restarted);
        // The controller byte means nothing without CAN_ERR_CRTL.
        assert_eq!(controller_state(0, 0xFF), ControllerState::default());
    }
}
