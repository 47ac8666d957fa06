//! Every node's CANopen-style heartbeat.

use super::*;

/// A node's heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Heartbeat {
    /// The node.
    pub node: Node,
    /// Its NMT state.
    pub state: NmtState,
}

impl Heartbeat {
    fn def(node: Node) -> &'static MessageDef {
        defs::by_id(node.heartbeat_id()).expect("every node has a heartbeat in the table")
    }
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(Heartbeat::def(self.node)).put_raw(at::HB_STATE, self.state.code() as i64).finish(0)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let node = frame.id.checked_sub(0x700).and_then(|n| Node::from_id(n as u8)).ok_or(DecodeError::UnknownId(frame.id))?;
        let d = Dec::new(Heartbeat::def(node), frame)?;
        Ok(Heartbeat { node, state: d.code(at::HB_STATE, NmtState::from_code)? })
    }
}
