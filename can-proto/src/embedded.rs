//! The `embedded-can` `Frame` trait for [`crate::Frame`] (feature
//! `embedded-can`, `no_std`): drive-board firmware in Rust hands the
//! contract's frames, made and read by these codecs, to any embedded-hal
//! CAN driver (`embedded_can::nb::Can` / `blocking::Can`) as they are.
//! The contract has only classic data frames with 11-bit identifiers: an
//! extended or remote frame cannot be made (`new` returns `None`), as the
//! trait allows.

use crate::Frame;
use embedded_can::{Id, StandardId};

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        match id.into() {
            Id::Standard(s) => Frame::new(s.as_raw(), data),
            Id::Extended(_) => None,
        }
    }

    fn new_remote(_id: impl Into<Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        false
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> Id {
        // Every Frame holds an 11-bit identifier (Frame::new refuses others;
        // a hand-built one beyond 0x7FF is cut to 11 bits).
        Id::Standard(StandardId::new(self.id & 0x7FF).unwrap_or(StandardId::ZERO))
    }

    fn dlc(&self) -> usize {
        self.len.min(8) as usize
    }

    fn data(&self) -> &[u8] {
        self.bytes()
    }
}

#[cfg(test)]
mod tests {
    use crate::{Joystick, Message};
    use embedded_can::{ExtendedId, Frame as _, Id, StandardId};

    /// A frame through the trait, as a HAL would see it, decodes unchanged.
    #[test]
    fn the_trait_carries_the_contracts_frames_both_ways() {
        let j = Joystick { counter: 3, x: 0.25, y: -0.5, reset_button: false, profile_button: true, autonomy_button: false }.encode();
        let id = match embedded_can::Frame::id(&j) {
            Id::Standard(s) => s,
            Id::Extended(_) => panic!("extended"),
        };
        assert_eq!((id.as_raw(), j.dlc(), j.is_extended(), j.is_remote_frame()), (0x030, 6, false, false));
        let back = <crate::Frame as embedded_can::Frame>::new(id, embedded_can::Frame::data(&j)).unwrap();
        assert_eq!(back, j);
        assert!(matches!(Message::decode(&back), Ok(Message::Joystick(x)) if x.counter == 3 && x.profile_button));
        assert!(<crate::Frame as embedded_can::Frame>::new(ExtendedId::new(0x030).unwrap(), &[1]).is_none());
        assert!(<crate::Frame as embedded_can::Frame>::new_remote(StandardId::new(0x030).unwrap(), 2).is_none());
        assert!(<crate::Frame as embedded_can::Frame>::new(StandardId::new(0x030).unwrap(), &[0; 9]).is_none());
    }
}
