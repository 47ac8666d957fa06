//! CANopen frames in words, for `epw decode`: NMT commands, SYNC, EMCY
//! with its error code's meaning, SDO requests and answers (index,
//! sub-index, value, abort meaning), and the drives' PDOs by their
//! mapping: the profile's ([`super::epw402`]) until the log shows a
//! drive remapped (an SDO write to a mapping object its drive confirmed:
//! [`Mappings`]). Heartbeats are the contract's own message and decode
//! there.

use super::cob::{CobKind, classify};
use super::ds402::Statusword;
use super::epw402;
use super::pdo::sign_extend;
use super::pdo::{MapEntry, PdoMapping};
use super::sdo::{SdoAbort, SdoRequest, SdoResponse, value_of};
use super::{Emcy, NmtCommand};
use crate::Frame;
use std::collections::HashMap;
use std::fmt::Write;

/// The PDO mappings a log has configured so far: the profile's at first
/// ([`epw402::PDOS`]); an expedited SDO write to a mapping object
/// (0x1600–0x1603, 0x1A00–0x1A03) that its drive answered "written"
/// changes that PDO's mapping from then on (CiA 301's remap: the count to
/// 0, the entries, the count), as the drive's own dictionary does. A write
/// the drive refused changes nothing.
#[derive(Debug, Clone, Default)]
pub struct Mappings {
    /// `(node, mapping object)` → the entries' raw values and the count.
    configured: HashMap<(u8, u16), ([u32; 8], u8)>,
    /// Each node's write in flight: (index, sub, value).
    pending: HashMap<u8, (u16, u8, u32)>,
}

impl Mappings {
    /// The profile's mappings, nothing remapped yet.
    pub fn new() -> Mappings {
        Mappings::default()
    }

    fn is_mapping_object(index: u16) -> bool {
        (0x1600..0x1604).contains(&index) || (0x1A00..0x1A04).contains(&index)
    }

    /// Follows an SDO request or answer.
    fn follow(&mut self, f: &Frame, kind: CobKind) {
        match kind {
            CobKind::SdoRx(node) => match SdoRequest::decode(f) {
                Ok(SdoRequest::Download { index, sub, data, len }) if Self::is_mapping_object(index) && sub <= 8 => {
                    self.pending.insert(node, (index, sub, value_of(data, len)));
                }
                _ => {
                    self.pending.remove(&node);
                }
            },
            CobKind::SdoTx(node) => {
                let done = match SdoResponse::decode(f) {
                    Ok(SdoResponse::Downloaded { index, sub }) => Some((index, sub)),
                    _ => None,
                };
                if let (Some(object), Some((index, sub, value))) = (done, self.pending.remove(&node))
                    && object == (index, sub)
                {
                    let m = self.configured.entry((node, index)).or_insert_with(|| Self::profile(node, index));
                    if sub == 0 {
                        m.1 = value.min(8) as u8;
                    } else {
                        m.0[sub as usize - 1] = value;
                    }
                }
            }
            _ => {}
        }
    }

    /// The profile's mapping object `index` of `node` as raw entries.
    fn profile(node: u8, index: u16) -> ([u32; 8], u8) {
        let mut raw = [0u32; 8];
        let def = epw402::PDOS.iter().find(|p| (if p.receive { 0x1600 } else { 0x1A00 }) + p.number as u16 - 1 == index);
        let Some(def) = def.filter(|_| node == epw402::NODE_R || node == epw402::NODE_L) else { return (raw, 0) };
        for (k, (e, _, _)) in def.entries.iter().enumerate() {
            raw[k] = e.raw();
        }
        (raw, def.entries.len() as u8)
    }

    /// The mapping of PDO `def` on `node` now, when the log remapped it
    /// away from the profile's.
    fn remapped(&self, node: u8, def: &epw402::PdoDef) -> Option<PdoMapping> {
        let index = (if def.receive { 0x1600 } else { 0x1A00 }) + def.number as u16 - 1;
        let (raw, count) = self.configured.get(&(node, index))?;
        // Configured as the profile has it (epwd's own start-up): not remapped.
        let (p_raw, p_count) = Self::profile(node, index);
        if *count == p_count && raw[..*count as usize] == p_raw[..p_count as usize] {
            return None;
        }
        let mut m = PdoMapping::default();
        for r in &raw[..*count as usize] {
            if m.push(MapEntry::from_raw(*r)).is_err() {
                break;
            }
        }
        Some(m)
    }
}

/// An object's name and signedness in the profile's PDOs, when it is one
/// of theirs.
fn object_name(e: MapEntry) -> Option<(&'static str, bool)> {
    epw402::PDOS.iter().flat_map(|p| p.entries.iter()).find(|(m, _, _)| m.index == e.index && m.sub == e.sub).map(|(_, n, s)| (*n, *s))
}

/// A CANopen frame in words, or `None` when its COB-ID is not CANopen's
/// (or is the contract's heartbeat), and for a PDO outside epw's mapping
/// ([`epw402::PDOS`] on the drives' node ids). A frame its kind cannot carry (a
/// wrong length, an unknown command) says so after `  !`: see
/// [`is_malformed`].
pub fn describe(f: &Frame) -> Option<String> {
    describe_with(f, &mut Mappings::new())
}

/// [`describe`] with the mappings the log has configured so far, which
/// the frame's SDO traffic may change.
pub fn describe_with(f: &Frame, maps: &mut Mappings) -> Option<String> {
    let kind = classify(f.id)?;
    maps.follow(f, kind);
    let mut s = String::new();
    match kind {
        CobKind::Heartbeat(_) => return None,
        CobKind::Nmt => match NmtCommand::decode(f) {
            Some((c, 0)) => {
                let _ = write!(s, "NMT {} all nodes", c.name());
            }
            Some((c, n)) => {
                let _ = write!(s, "NMT {} node {n}", c.name());
            }
            None => s.push_str("NMT  !not an NMT command"),
        },
        CobKind::Sync => {
            s.push_str("SYNC");
            if f.len == 1 {
                let _ = write!(s, " counter={}", f.data[0]);
            }
        }
        CobKind::Emcy(node) => match Emcy::decode(f) {
            Some(e) => {
                let _ = write!(
                    s,
                    "EMCY node {node} ErrorCode=0x{:04X} ({}) ErrorRegister=0x{:02X}",
                    e.error_code,
                    Emcy::meaning(e.error_code),
                    e.error_register
                );
            }
            None => {
                let _ = write!(s, "EMCY node {node}  !length {} (not 8)", f.len);
            }
        },
        CobKind::SdoRx(node) => match SdoRequest::decode(f) {
            Ok(SdoRequest::Download { index, sub, data, len }) => {
                let v = value_of(data, len);
                let _ =
                    write!(s, "SDO write node {node} 0x{index:04X}:{sub} = {v} (0x{v:X}, {len} byte{})", if len == 1 { "" } else { "s" });
            }
            Ok(SdoRequest::Upload { index, sub }) => {
                let _ = write!(s, "SDO read node {node} 0x{index:04X}:{sub}");
            }
            Ok(SdoRequest::Abort { index, sub, code }) => {
                let _ = write!(
                    s,
                    "SDO client abort node {node} 0x{index:04X}:{sub} 0x{code:08X} ({})",
                    SdoAbort::meaning(code).unwrap_or("unknown")
                );
            }
            Err(e) => {
                let _ = write!(s, "SDO request node {node}  !{e:?}");
            }
        },
        CobKind::SdoTx(node) => match SdoResponse::decode(f) {
            Ok(SdoResponse::Downloaded { index, sub }) => {
                let _ = write!(s, "SDO written node {node} 0x{index:04X}:{sub}");
            }
            Ok(SdoResponse::Uploaded { index, sub, data, len }) => {
                let v = value_of(data, len);
                let _ = write!(s, "SDO value node {node} 0x{index:04X}:{sub} = {v} (0x{v:X})");
            }
            Ok(SdoResponse::Abort { index, sub, code }) => {
                let _ =
                    write!(s, "SDO abort node {node} 0x{index:04X}:{sub} 0x{code:08X} ({})", SdoAbort::meaning(code).unwrap_or("unknown"));
            }
            Err(e) => {
                let _ = write!(s, "SDO answer node {node}  !{e:?}");
            }
        },
        CobKind::Tpdo(_, node) | CobKind::Rpdo(_, node) => {
            // A PDO outside epw's mapping is some other device's: unknown.
            let def = epw402::pdo_by_cob(f.id, node).filter(|_| node == epw402::NODE_R || node == epw402::NODE_L)?;
            let remapped = maps.remapped(node, def);
            let mapping = remapped.unwrap_or_else(|| def.mapping());
            let _ = write!(s, "{} node {node}{}", def.name, if remapped.is_some() { " (remapped)" } else { "" });
            let mut raw = [0u32; 8];
            if mapping.unpack(f, &mut raw).is_err() {
                let _ = write!(s, "  !length {} (mapping needs {})", f.len, mapping.len_bytes());
                return Some(s);
            }
            for (k, e) in mapping.entries().enumerate() {
                let (name, signed) = match object_name(e) {
                    Some((n, signed)) => (n.to_string(), signed),
                    None => (format!("0x{:04X}:{}", e.index, e.sub), false),
                };
                if signed {
                    let _ = write!(s, " {name}={}", sign_extend(raw[k], e.bits));
                } else if e.index == super::ds402::STATUSWORD {
                    let sw = Statusword(raw[k] as u16);
                    let _ = write!(s, " {name}=0x{:04X} ({})", sw.0, sw.state().map(|st| st.name()).unwrap_or("no state"));
                } else {
                    let _ = write!(s, " {name}=0x{:X}", raw[k]);
                }
            }
        }
    }
    Some(s)
}

/// Whether a description flags the frame as malformed.
pub fn is_malformed(text: &str) -> bool {
    text.contains("  !")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canopen::ds402::State402;
    use crate::canopen::nmt;

    #[test]
    fn each_kind_is_named() {
        assert_eq!(describe(&NmtCommand::Start.encode(0)).unwrap(), "NMT Start all nodes");
        assert_eq!(describe(&nmt::sync()).unwrap(), "SYNC");
        let e = Emcy { error_code: 0x2310, error_register: 3, vendor: [0; 5] }.encode(2);
        assert_eq!(describe(&e).unwrap(), "EMCY node 2 ErrorCode=0x2310 (continuous over-current) ErrorRegister=0x03");
        assert_eq!(describe(&SdoRequest::write(0x6060, 0, 10, 1).encode(3)).unwrap(), "SDO write node 3 0x6060:0 = 10 (0xA, 1 byte)");
        let abort = SdoResponse::Abort { index: 0x6041, sub: 0, code: SdoAbort::READ_ONLY }.encode(2);
        assert!(describe(&abort).unwrap().contains("attempt to write a read-only object"));
        let tpdo = epw402::PDOS[2]
            .mapping()
            .pack(0x182, &[crate::canopen::Statusword::of(State402::OperationEnabled, 0).0 as u32, (-250i32) as u32]);
        assert_eq!(describe(&tpdo).unwrap(), "TPDO1 node 2 Statusword=0x0027 (OPERATION ENABLED) VelocityActual=-250");
        let short = Frame::new(0x182, &[1]).unwrap();
        assert!(describe(&short).unwrap().contains("!length 1"));
        assert!(is_malformed(&describe(&short).unwrap()));
        assert!(!is_malformed(&describe(&tpdo).unwrap()));
        assert_eq!(describe(&nmt::heartbeat(2, crate::NmtState::Operational)), None);
        assert_eq!(describe(&Frame::new(0x020, &[0; 6]).unwrap()), None);
        assert_eq!(describe(&Frame::new(0x555, &[1, 2]).unwrap()), None, "another device's PDO");
    }

    /// A drive remapped in the log (CiA 301's way, as python-canopen's
    /// `pdo.save()` does it) decodes by its new mapping from the write its
    /// drive confirmed; a refused write changes nothing; the other drive
    /// keeps the profile's.
    #[test]
    fn a_remapped_pdo_decodes_by_the_mapping_the_log_configured() {
        use crate::canopen::ds402::{POSITION_ACTUAL, VELOCITY_ACTUAL};
        let mut maps = Mappings::new();
        let mut feed = |f: Frame| describe_with(&f, &mut maps);
        let ok = |index: u16, sub: u8| SdoResponse::Downloaded { index, sub }.encode(2);
        // TPDO2 of node 2 to VelocityActual (32) and PositionActual (32).
        for (sub, v, len) in
            [(0u8, 0u32, 1u8), (1, MapEntry::new(VELOCITY_ACTUAL, 0, 32).raw(), 4), (2, MapEntry::new(POSITION_ACTUAL, 0, 32).raw(), 4)]
        {
            feed(SdoRequest::write(0x1A01, sub, v, len).encode(2));
            feed(ok(0x1A01, sub));
        }
        // The count written, but refused: still 0 entries.
        feed(SdoRequest::write(0x1A01, 0, 3, 1).encode(2));
        feed(SdoResponse::Abort { index: 0x1A01, sub: 0, code: SdoAbort::READ_ONLY }.encode(2));
        assert_eq!(feed(Frame::new(0x282, &[0; 8]).unwrap()).unwrap(), "TPDO2 node 2 (remapped)", "no entries mapped yet");
        feed(SdoRequest::write(0x1A01, 0, 2, 1).encode(2));
        feed(ok(0x1A01, 0));
        let mut data = [0u8; 8];
        data[..4].copy_from_slice(&(-1500i32).to_le_bytes());
        data[4..].copy_from_slice(&4096i32.to_le_bytes());
        assert_eq!(feed(Frame::new(0x282, &data).unwrap()).unwrap(), "TPDO2 node 2 (remapped) VelocityActual=-1500 PositionActual=4096");
        assert!(feed(Frame::new(0x282, &data[..6]).unwrap()).unwrap().contains("!length 6 (mapping needs 8)"));
        // Node 3 keeps the profile's TPDO2.
        let p = epw402::PDOS[3].mapping().pack(0x283, &[4096, 100, 50]);
        assert_eq!(feed(p).unwrap(), "TPDO2 node 3 PositionActual=4096 TorqueActual=100 CurrentActual=50");
    }
}
