//! Network management (CiA 301 §7.2.8): the master's two-byte command
//! `[command, node]` on COB-ID 0 (node 0 = every node), and the heartbeat
//! byte a node answers with (the contract's own [`NmtState`]).

use crate::Frame;
pub use crate::messages::NmtState;

/// An NMT command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum NmtCommand {
    /// Start remote node → Operational (PDOs flow).
    Start = 0x01,
    /// Stop remote node → Stopped (only NMT and heartbeat).
    Stop = 0x02,
    /// Enter pre-operational (SDO, no PDO).
    PreOperational = 0x80,
    /// Reset node (application and communication).
    ResetNode = 0x81,
    /// Reset communication.
    ResetCommunication = 0x82,
}

impl NmtCommand {
    /// Every command.
    pub const ALL: [NmtCommand; 5] =
        [NmtCommand::Start, NmtCommand::Stop, NmtCommand::PreOperational, NmtCommand::ResetNode, NmtCommand::ResetCommunication];

    /// The command with this code.
    pub fn from_code(c: u8) -> Option<NmtCommand> {
        NmtCommand::ALL.into_iter().find(|k| *k as u8 == c)
    }

    /// Its name as CiA 301 gives it.
    pub fn name(self) -> &'static str {
        match self {
            NmtCommand::Start => "Start",
            NmtCommand::Stop => "Stop",
            NmtCommand::PreOperational => "EnterPreOperational",
            NmtCommand::ResetNode => "ResetNode",
            NmtCommand::ResetCommunication => "ResetCommunication",
        }
    }

    /// The frame commanding `node` (0: all nodes).
    pub fn encode(self, node: u8) -> Frame {
        Frame { id: super::cob::NMT, len: 2, data: [self as u8, node, 0, 0, 0, 0, 0, 0] }
    }

    /// A command frame's command and node, or `None` when it is not one
    /// (wrong identifier or length, unknown command).
    pub fn decode(frame: &Frame) -> Option<(NmtCommand, u8)> {
        if frame.id != super::cob::NMT || frame.len != 2 {
            return None;
        }
        Some((NmtCommand::from_code(frame.data[0])?, frame.data[1]))
    }

    /// The state a node enters on this command (the resets end in
    /// pre-operational after their boot-up message).
    pub fn target_state(self) -> NmtState {
        match self {
            NmtCommand::Start => NmtState::Operational,
            NmtCommand::Stop => NmtState::Stopped,
            _ => NmtState::PreOperational,
        }
    }
}

/// The heartbeat (or boot-up, state 0) frame of `node`.
pub fn heartbeat(node: u8, state: NmtState) -> Frame {
    Frame { id: super::cob::HEARTBEAT + node as u16, len: 1, data: [state.code(), 0, 0, 0, 0, 0, 0, 0] }
}

/// The SYNC frame (no counter: CiA 301's sync counter overflow 0).
pub fn sync() -> Frame {
    Frame { id: super::cob::SYNC, len: 0, data: [0; 8] }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_round_trip_and_bad_frames_are_none() {
        for c in NmtCommand::ALL {
            assert_eq!(NmtCommand::decode(&c.encode(3)), Some((c, 3)));
        }
        assert_eq!(NmtCommand::decode(&Frame::new(0, &[0x03, 1]).unwrap()), None);
        assert_eq!(NmtCommand::decode(&Frame::new(0, &[0x01]).unwrap()), None);
        assert_eq!(NmtCommand::decode(&Frame::new(1, &[0x01, 1]).unwrap()), None);
        assert_eq!(heartbeat(2, NmtState::Operational).bytes(), &[5]);
    }
}
