//! A minimal MCAP writer (the format Foxglove and PlotJuggler open,
//! <https://mcap.dev/spec>): the magic, a Header, Schema and Channel
//! records, Message records in time order, Data End, a Footer without a
//! summary, the magic. Unchunked and unindexed, which the specification
//! allows and every reader reads linearly (the `mcap` Python reader falls
//! back to its non-seeking reader when there is no summary). Written here,
//! not taken from the `mcap` crate, whose dependencies (binrw, enumset,
//! thiserror 1) would be second versions in the tools' tree.

use std::io::{self, Write};

/// The file's first and last bytes.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_DATA_END: u8 = 0x0F;

/// Writes one MCAP stream.
pub struct Writer<W: Write> {
    out: W,
    schemas: u16,
    channels: u16,
    sequence: Vec<u32>,
    record: Vec<u8>,
}

fn string(b: &mut Vec<u8>, s: &str) {
    b.extend_from_slice(&(s.len() as u32).to_le_bytes());
    b.extend_from_slice(s.as_bytes());
}

impl<W: Write> Writer<W> {
    /// Starts a stream: the magic and the Header (profile `ros2`: the
    /// ROS 2 well-known profile, CDR messages with ros2msg schemas).
    pub fn new(mut out: W, profile: &str) -> io::Result<Writer<W>> {
        out.write_all(MAGIC)?;
        let mut w = Writer { out, schemas: 0, channels: 0, sequence: Vec::new(), record: Vec::with_capacity(256) };
        let mut b = Vec::new();
        string(&mut b, profile);
        string(&mut b, concat!("epw ", env!("CARGO_PKG_VERSION")));
        w.record(OP_HEADER, &b)?;
        Ok(w)
    }

    fn record(&mut self, op: u8, content: &[u8]) -> io::Result<()> {
        self.out.write_all(&[op])?;
        self.out.write_all(&(content.len() as u64).to_le_bytes())?;
        self.out.write_all(content)
    }

    /// Adds a schema (`encoding` e.g. `ros2msg`); returns its id (from 1).
    pub fn schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        self.schemas += 1;
        let mut b = Vec::new();
        b.extend_from_slice(&self.schemas.to_le_bytes());
        string(&mut b, name);
        string(&mut b, encoding);
        b.extend_from_slice(&(data.len() as u32).to_le_bytes());
        b.extend_from_slice(data);
        self.record(OP_SCHEMA, &b)?;
        Ok(self.schemas)
    }

    /// Adds a channel on `topic` with a schema (0: none) and a message
    /// encoding (`cdr`, `json`); returns its id (from 0).
    pub fn channel(&mut self, schema: u16, topic: &str, message_encoding: &str) -> io::Result<u16> {
        let id = self.channels;
        self.channels += 1;
        self.sequence.push(0);
        let mut b = Vec::new();
        b.extend_from_slice(&id.to_le_bytes());
        b.extend_from_slice(&schema.to_le_bytes());
        string(&mut b, topic);
        string(&mut b, message_encoding);
        b.extend_from_slice(&0u32.to_le_bytes()); // no metadata
        self.record(OP_CHANNEL, &b)?;
        Ok(id)
    }

    /// One message on `channel` at `time_ns` (log and publish time).
    pub fn message(&mut self, channel: u16, time_ns: u64, data: &[u8]) -> io::Result<()> {
        let seq = self.sequence.get_mut(channel as usize).ok_or_else(|| io::Error::other(format!("no channel {channel}")))?;
        *seq = seq.wrapping_add(1);
        let mut b = std::mem::take(&mut self.record);
        b.clear();
        b.extend_from_slice(&channel.to_le_bytes());
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&time_ns.to_le_bytes());
        b.extend_from_slice(&time_ns.to_le_bytes());
        b.extend_from_slice(data);
        let r = self.record(OP_MESSAGE, &b);
        self.record = b;
        r
    }

    /// Ends the stream: Data End, a Footer with no summary, the magic.
    pub fn finish(mut self) -> io::Result<W> {
        self.record(OP_DATA_END, &0u32.to_le_bytes())?;
        let mut f = Vec::with_capacity(20);
        f.extend_from_slice(&0u64.to_le_bytes());
        f.extend_from_slice(&0u64.to_le_bytes());
        f.extend_from_slice(&0u32.to_le_bytes());
        self.record(OP_FOOTER, &f)?;
        self.out.write_all(MAGIC)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_records_are_laid_out_as_the_specification_says() {
        let mut w = Writer::new(Vec::new(), "ros2").unwrap();
        let s = w.schema("std_msgs/msg/Float64", "ros2msg", b"float64 data").unwrap();
        let c = w.channel(s, "/x", "cdr").unwrap();
        w.message(c, 1_000, &[1, 2, 3]).unwrap();
        let b = w.finish().unwrap();
        assert_eq!(&b[..8], MAGIC);
        assert_eq!(&b[b.len() - 8..], MAGIC);
        assert_eq!(b[8], OP_HEADER);
        // Walk the records: each opcode, its length, to the footer.
        let (mut at, mut ops) = (8, Vec::new());
        while at < b.len() - 8 {
            let len = u64::from_le_bytes(b[at + 1..at + 9].try_into().unwrap()) as usize;
            ops.push(b[at]);
            at += 9 + len;
        }
        assert_eq!(at, b.len() - 8);
        assert_eq!(ops, [OP_HEADER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_DATA_END, OP_FOOTER]);
        assert!(Writer::new(Vec::new(), "").unwrap().message(3, 0, &[]).is_err());
    }
}
