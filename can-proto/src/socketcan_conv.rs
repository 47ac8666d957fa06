//! Conversions between the contract's [`Frame`] and the `socketcan` crate's
//! frames, so the daemon and the emulator send and receive these types
//! directly.

use crate::frame::Frame;
use socketcan::{CanDataFrame, CanFrame, EmbeddedFrame, Id, StandardId};

/// Why a socketcan frame is not one of the contract's frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotAContractFrame {
    /// A 29-bit identifier.
    Extended,
    /// A remote (RTR) frame.
    Remote,
    /// An error frame from the controller.
    Error,
}

impl core::fmt::Display for NotAContractFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            NotAContractFrame::Extended => "extended (29-bit) identifier",
            NotAContractFrame::Remote => "remote frame",
            NotAContractFrame::Error => "error frame",
        })
    }
}

impl std::error::Error for NotAContractFrame {}

impl From<Frame> for CanDataFrame {
    fn from(f: Frame) -> CanDataFrame {
        let id = StandardId::new(f.id & 0x7FF).unwrap_or(StandardId::ZERO);
        // A Frame never holds more than 8 bytes, so this cannot fail.
        CanDataFrame::new(id, f.bytes()).unwrap_or_else(|| CanDataFrame::new(StandardId::ZERO, &[]).expect("empty frame"))
    }
}

impl From<Frame> for CanFrame {
    fn from(f: Frame) -> CanFrame {
        CanFrame::Data(f.into())
    }
}

impl TryFrom<&CanDataFrame> for Frame {
    type Error = NotAContractFrame;
    fn try_from(f: &CanDataFrame) -> Result<Frame, NotAContractFrame> {
        match f.id() {
            Id::Standard(id) => Frame::new(id.as_raw(), f.data()).ok_or(NotAContractFrame::Extended),
            Id::Extended(_) => Err(NotAContractFrame::Extended),
        }
    }
}

impl TryFrom<&CanFrame> for Frame {
    type Error = NotAContractFrame;
    fn try_from(f: &CanFrame) -> Result<Frame, NotAContractFrame> {
        match f {
            CanFrame::Data(d) => Frame::try_from(d),
            CanFrame::Remote(_) => Err(NotAContractFrame::Remote),
            CanFrame::Error(_) => Err(NotAContractFrame::Error),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::VoltageCommand;
    use socketcan::{CanRemoteFrame, ExtendedId};

    #[test]
    fn round_trip_through_socketcan() {
        let f = VoltageCommand { counter: 7, enable: true, release_brake: false, voltage_v: [12.5, -3.25] }.encode();
        let sc: CanFrame = f.into();
        assert_eq!(sc.id(), Id::Standard(StandardId::new(0x020).unwrap()));
        assert_eq!(sc.data(), f.bytes());
        let back = Frame::try_from(&sc).unwrap();
        assert_eq!(back, f);
        assert_eq!(VoltageCommand::decode(&back).unwrap().voltage_v, [12.5, -3.25]);
    }

    #[test]
    fn refuses_what_is_not_in_the_contract() {
        let ext = CanFrame::Data(CanDataFrame::new(ExtendedId::new(0x020).unwrap(), &[1]).unwrap());
        assert_eq!(Frame::try_from(&ext), Err(NotAContractFrame::Extended));
        let rtr = CanFrame::Remote(CanRemoteFrame::new_remote(StandardId::new(0x020).unwrap(), 2).unwrap());
        assert_eq!(Frame::try_from(&rtr), Err(NotAContractFrame::Remote));
    }
}
