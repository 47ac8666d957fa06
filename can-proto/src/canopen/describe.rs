//! CANopen frames in words, for `epw decode`: NMT commands, SYNC, EMCY
//! with its error code's meaning, SDO requests and answers (index,
//! sub-index, value, abort meaning), and the profile's PDOs by their
//! mapping ([`super::epw402`]). Heartbeats are the contract's own message
//! and decode there.

use super::cob::{CobKind, classify};
use super::ds402::Statusword;
use super::epw402;
use super::pdo::sign_extend;
use super::sdo::{SdoAbort, SdoRequest, SdoResponse, value_of};
use super::{Emcy, NmtCommand};
use crate::Frame;
use std::fmt::Write;

/// A CANopen frame in words, or `None` when its COB-ID is not CANopen's
/// (or is the contract's heartbeat), and for a PDO outside epw's mapping
/// ([`epw402::PDOS`] on the drives' node ids). A frame its kind cannot carry (a
/// wrong length, an unknown command) says so after `  !`: see
/// [`is_malformed`].
pub fn describe(f: &Frame) -> Option<String> {
    let kind = classify(f.id)?;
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
            let _ = write!(s, "{} node {node}", def.name);
            let mut raw = [0u32; 8];
            if def.mapping().unpack(f, &mut raw).is_err() {
                let _ = write!(s, "  !length {} (mapping needs {})", f.len, def.mapping().len_bytes());
                return Some(s);
            }
            for (k, (e, name, signed)) in def.entries.iter().enumerate() {
                if *signed {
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
}
