//! epw's CiA 402 profile use: which node ids the two drives have, what
//! each PDO carries and how often. One table, read by the master's start-up
//! configuration, the emulated drive's default dictionary, its EDS and
//! `epw decode` (issue 25).
//!
//! The drives keep the native contract's node ids (right 2, left 3), so
//! their heartbeats are the contract's `Heartbeat_DRIVE_R/L`. Cyclic
//! synchronous torque (mode 10): every SYNC the master writes each drive's
//! target torque and reads its velocity and statusword; the rest at a
//! tenth of the rate. The controlword travels on its own RPDO, sent on
//! change and every tenth cycle, so the 1 kHz frames stay short.

use super::ds402::*;
use super::pdo::MapEntry;

/// The right drive's node id.
pub const NODE_R: u8 = 2;
/// The left drive's node id.
pub const NODE_L: u8 = 3;

/// One PDO of the profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoDef {
    /// Its name (`RPDO1` …) for people.
    pub name: &'static str,
    /// Receive (master → drive) or transmit (drive → master).
    pub receive: bool,
    /// Its number, 1–4.
    pub number: u8,
    /// CiA 301 transmission type: 1–240 every n-th SYNC, 254/255 on event.
    pub transmission_type: u8,
    /// The mapped objects, in order, with their names and whether signed.
    pub entries: &'static [(MapEntry, &'static str, bool)],
}

/// The profile's PDOs.
pub static PDOS: [PdoDef; 5] = [
    PdoDef {
        name: "RPDO1",
        receive: true,
        number: 1,
        transmission_type: 1,
        entries: &[(MapEntry::new(TARGET_TORQUE, 0, 16), "TargetTorque", true)],
    },
    PdoDef {
        name: "RPDO2",
        receive: true,
        number: 2,
        transmission_type: 255,
        entries: &[(MapEntry::new(CONTROLWORD, 0, 16), "Controlword", false)],
    },
    PdoDef {
        name: "TPDO1",
        receive: false,
        number: 1,
        transmission_type: 1,
        entries: &[
            (MapEntry::new(STATUSWORD, 0, 16), "Statusword", false),
            (MapEntry::new(VELOCITY_ACTUAL, 0, 32), "VelocityActual", true),
        ],
    },
    PdoDef {
        name: "TPDO2",
        receive: false,
        number: 2,
        transmission_type: 10,
        entries: &[
            (MapEntry::new(POSITION_ACTUAL, 0, 32), "PositionActual", true),
            (MapEntry::new(TORQUE_ACTUAL, 0, 16), "TorqueActual", true),
            (MapEntry::new(CURRENT_ACTUAL, 0, 16), "CurrentActual", true),
        ],
    },
    PdoDef {
        name: "TPDO3",
        receive: false,
        number: 3,
        transmission_type: 10,
        entries: &[(MapEntry::new(DC_LINK_VOLTAGE, 0, 32), "DcLinkVoltage", false), (MapEntry::new(ERROR_CODE, 0, 16), "ErrorCode", false)],
    },
];

impl PdoDef {
    /// Its COB-ID for `node` (the predefined connection set).
    pub fn cob_id(&self, node: u8) -> u16 {
        if self.receive { super::cob::rpdo(self.number, node) } else { super::cob::tpdo(self.number, node) }
    }

    /// Its mapping.
    pub fn mapping(&self) -> super::pdo::PdoMapping {
        let mut m = super::pdo::PdoMapping::default();
        for (e, _, _) in self.entries {
            // The table's entries fit by construction (a test holds it).
            let _ = m.push(*e);
        }
        m
    }
}

/// What the master must receive from the two drives: their TPDOs, EMCYs,
/// SDO answers and heartbeats (a socket's receive filter).
pub fn master_receives() -> [u16; 14] {
    let mut ids = [0u16; 14];
    let mut n = 0;
    for node in [NODE_R, NODE_L] {
        for p in PDOS.iter().filter(|p| !p.receive) {
            ids[n] = p.cob_id(node);
            n += 1;
        }
        for base in [super::cob::EMCY, super::cob::SDO_TX, super::cob::HEARTBEAT] {
            ids[n] = base + node as u16;
            n += 1;
        }
    }
    // Two spare entries repeat the last: a filter list may hold duplicates.
    while n < ids.len() {
        ids[n] = ids[n - 1];
        n += 1;
    }
    ids
}

/// What the two drives must receive from the master: NMT, SYNC, their
/// RPDOs and SDO requests, and the master's heartbeat (node 1).
pub fn drives_receive() -> [u16; 9] {
    let mut ids = [super::cob::NMT, super::cob::SYNC, super::cob::HEARTBEAT + 1, 0, 0, 0, 0, 0, 0];
    let mut n = 3;
    for node in [NODE_R, NODE_L] {
        for p in PDOS.iter().filter(|p| p.receive) {
            ids[n] = p.cob_id(node);
            n += 1;
        }
        ids[n] = super::cob::SDO_RX + node as u16;
        n += 1;
    }
    ids
}

/// The profile's PDO with this COB-ID for `node`, if any.
pub fn pdo_by_cob(id: u16, node: u8) -> Option<&'static PdoDef> {
    PDOS.iter().find(|p| p.cob_id(node) == id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pdo_fits_its_frame_and_the_ids_are_distinct() {
        for p in &PDOS {
            assert_eq!(p.mapping().count() as usize, p.entries.len(), "{}", p.name);
            assert!(p.mapping().len_bytes() <= 8);
            for node in [NODE_R, NODE_L] {
                assert_eq!(pdo_by_cob(p.cob_id(node), node).map(|d| d.name), Some(p.name));
            }
        }
    }

    #[test]
    fn the_receive_lists_hold_every_frame_each_side_hears() {
        use super::super::{CobKind, classify};
        let master = master_receives();
        let drives = drives_receive();
        for node in [NODE_R, NODE_L] {
            for p in &PDOS {
                let list: &[u16] = if p.receive { &drives } else { &master };
                assert!(list.contains(&p.cob_id(node)), "{} of node {node}", p.name);
            }
        }
        for id in master {
            assert!(
                matches!(classify(id), Some(CobKind::Tpdo(..) | CobKind::Emcy(_) | CobKind::SdoTx(_) | CobKind::Heartbeat(_))),
                "{id:#x}"
            );
        }
        for id in drives {
            assert!(
                matches!(classify(id), Some(CobKind::Nmt | CobKind::Sync | CobKind::Rpdo(..) | CobKind::SdoRx(_) | CobKind::Heartbeat(1))),
                "{id:#x}"
            );
        }
        assert!(drives.contains(&0x000) && drives.contains(&0x080) && drives.contains(&0x701));
    }

    #[test]
    fn the_native_contract_and_canopen_share_only_the_heartbeats() {
        // Both protocols may share one bus while a chair is converted, and
        // `epw decode` must name every frame once: no identifier of the
        // message table is a CANopen object, except a node's own heartbeat
        // (the same frame in both: one byte, the NMT state).
        for m in crate::defs::ALL.iter() {
            match super::super::classify(m.id) {
                None => {}
                Some(super::super::CobKind::Heartbeat(n)) => {
                    assert_eq!(n, m.sender as u8, "{} at {:#05x}", m.name, m.id);
                    assert_eq!(m.dlc, 1, "{}", m.name);
                }
                Some(k) => panic!("{} at {:#05x} is CANopen's {k:?}", m.name, m.id),
            }
        }
    }
}
