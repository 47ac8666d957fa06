//! The predefined connection set of CiA 301 (§7.3.5): an 11-bit COB-ID is a
//! 4-bit function code and a 7-bit node id. epw's own contract keeps to
//! `0x010`–`0x07F`, `0x120` and the heartbeats `0x700 + node`, so a CANopen
//! drive's objects (EMCY `0x080 + node`, PDOs `0x180`–`0x57F`, SDO
//! `0x580`/`0x600 + node`) share the bus with it and collide with nothing
//! (a test in `canopen.rs` holds this against the message table).

/// NMT commands from the master.
pub const NMT: u16 = 0x000;
/// The SYNC object.
pub const SYNC: u16 = 0x080;
/// EMCY base (`+ node`).
pub const EMCY: u16 = 0x080;
/// TPDO1 base (`+ node`); TPDO n is `0x180 + 0x100·(n−1)`.
pub const TPDO1: u16 = 0x180;
/// RPDO1 base (`+ node`); RPDO n is `0x200 + 0x100·(n−1)`.
pub const RPDO1: u16 = 0x200;
/// SDO server → client (the drive's answers) base.
pub const SDO_TX: u16 = 0x580;
/// SDO client → server (the master's requests) base.
pub const SDO_RX: u16 = 0x600;
/// Heartbeat / boot-up base.
pub const HEARTBEAT: u16 = 0x700;

/// What a COB-ID is in the predefined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CobKind {
    /// NMT command.
    Nmt,
    /// SYNC.
    Sync,
    /// Emergency from a node.
    Emcy(u8),
    /// Transmit PDO `n` (1–4) from a node.
    Tpdo(u8, u8),
    /// Receive PDO `n` (1–4) for a node.
    Rpdo(u8, u8),
    /// SDO answer from a node (server → client).
    SdoTx(u8),
    /// SDO request to a node (client → server).
    SdoRx(u8),
    /// Heartbeat or boot-up of a node.
    Heartbeat(u8),
}

/// The kind of a COB-ID, or `None` outside the predefined set (e.g. TIME,
/// LSS, or node id 0 where one is needed).
pub fn classify(id: u16) -> Option<CobKind> {
    if id == NMT {
        return Some(CobKind::Nmt);
    }
    if id == SYNC {
        return Some(CobKind::Sync);
    }
    let node = (id & 0x7F) as u8;
    if node == 0 {
        return None;
    }
    Some(match id & 0x780 {
        0x080 => CobKind::Emcy(node),
        0x180 => CobKind::Tpdo(1, node),
        0x200 => CobKind::Rpdo(1, node),
        0x280 => CobKind::Tpdo(2, node),
        0x300 => CobKind::Rpdo(2, node),
        0x380 => CobKind::Tpdo(3, node),
        0x400 => CobKind::Rpdo(3, node),
        0x480 => CobKind::Tpdo(4, node),
        0x500 => CobKind::Rpdo(4, node),
        0x580 => CobKind::SdoTx(node),
        0x600 => CobKind::SdoRx(node),
        0x700 => CobKind::Heartbeat(node),
        _ => return None,
    })
}

/// The default COB-ID of TPDO `n` (1–4) of `node`.
pub const fn tpdo(n: u8, node: u8) -> u16 {
    TPDO1 + 0x100 * (n as u16 - 1) + node as u16
}

/// The default COB-ID of RPDO `n` (1–4) of `node`.
pub const fn rpdo(n: u8, node: u8) -> u16 {
    RPDO1 + 0x100 * (n as u16 - 1) + node as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_maps_back_to_its_identifier() {
        for node in 1..=127u8 {
            for n in 1..=4u8 {
                assert_eq!(classify(tpdo(n, node)), Some(CobKind::Tpdo(n, node)));
                assert_eq!(classify(rpdo(n, node)), Some(CobKind::Rpdo(n, node)));
            }
            assert_eq!(classify(SDO_TX + node as u16), Some(CobKind::SdoTx(node)));
            assert_eq!(classify(SDO_RX + node as u16), Some(CobKind::SdoRx(node)));
            assert_eq!(classify(EMCY + node as u16), Some(CobKind::Emcy(node)));
            assert_eq!(classify(HEARTBEAT + node as u16), Some(CobKind::Heartbeat(node)));
        }
        assert_eq!(classify(0), Some(CobKind::Nmt));
        assert_eq!(classify(0x80), Some(CobKind::Sync));
        // TIME, LSS and node 0 are not in the set.
        assert_eq!(classify(0x100), None);
        assert_eq!(classify(0x7E5), None);
        assert_eq!(classify(0x180), None);
        // epw's own contract sits below the EMCY range.
        assert_eq!(classify(0x020), None);
    }
}
