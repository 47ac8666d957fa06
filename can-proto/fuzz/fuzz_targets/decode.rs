//! Any identifier, length and payload: `Message::decode` returns, never
//! panics, and whatever decodes re-encodes to a frame that decodes again.
#![no_main]
use can_proto::{Frame, Message};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    if input.len() < 3 {
        return;
    }
    let id = u16::from_le_bytes([input[0], input[1]]) & 0x7FF;
    let len = (input[2] % 9) as usize;
    let payload = &input[3..];
    let n = len.min(payload.len());
    let mut data = [0u8; 8];
    data[..n].copy_from_slice(&payload[..n]);
    let frame = Frame { id, len: len as u8, data };
    if let Ok(m) = Message::decode(&frame) {
        let again = m.encode();
        assert!(Message::decode(&again).is_ok(), "re-encoded {m:?} does not decode");
    }
});
