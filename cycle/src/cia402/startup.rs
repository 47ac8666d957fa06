//! The start-up configuration the master writes to each drive by SDO, in
//! order: one table (it is what python-canopen's `LocalNode` check applies
//! to the EDS's dictionary, plant-emulator/tests and cycle/tests).
//!
//! Mode 10 (cyclic synchronous torque, the law of docs/model.md), the
//! drive's heartbeat producer, its consumer of the master's heartbeat, its
//! torque limit and quick stop option, then every PDO of
//! [`can_proto::canopen::epw402::PDOS`] as CiA 301 §7.4.8 asks a mapping to
//! be changed: the PDO made invalid, its count 0, its entries, its count,
//! its transmission type, the PDO valid again. Then the two reads the
//! master converts by: rated current and rated torque.

use can_proto::canopen::ds402::*;
use can_proto::canopen::epw402::PDOS;

/// One SDO transfer of the start-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transfer {
    /// Write `len` bytes of `value` to `index:sub`.
    Write { index: u16, sub: u8, value: u32, len: u8 },
    /// Read `index:sub` (its value is kept by the link).
    Read { index: u16, sub: u8 },
}

impl Transfer {
    /// The object it addresses.
    pub fn object(&self) -> (u16, u8) {
        match *self {
            Transfer::Write { index, sub, .. } | Transfer::Read { index, sub } => (index, sub),
        }
    }
}

/// The most transfers a start-up holds.
pub const MAX_TRANSFERS: usize = 64;

/// The values the start-up sets (from the master's configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StartupValues {
    /// The drive's heartbeat producer time, ms (0x1017).
    pub drive_heartbeat_ms: u16,
    /// The master's node id and the time the drive waits for its heartbeat, ms (0x1016:1).
    pub master_node: u8,
    pub master_heartbeat_timeout_ms: u16,
    /// The drive's torque limit, ‰ of rated torque (0x6072).
    pub max_torque_per_mille: u16,
    /// Quick stop option code (0x605A): 2, stop on the quick stop ramp, then Switch on disabled.
    pub quick_stop_option: i16,
}

/// The start-up transfers for one drive, node `node`, and their count.
pub fn transfers(node: u8, v: &StartupValues) -> ([Transfer; MAX_TRANSFERS], usize) {
    let mut t = [Transfer::Read { index: 0, sub: 0 }; MAX_TRANSFERS];
    let mut n = 0;
    let mut push = |x: Transfer| {
        t[n] = x;
        n += 1;
    };
    let w = |index, sub, value, len| Transfer::Write { index, sub, value, len };
    push(w(MODES_OF_OPERATION, 0, OperationMode::CyclicSyncTorque as u8 as u32, 1));
    push(w(0x1017, 0, v.drive_heartbeat_ms as u32, 2));
    push(w(0x1016, 1, ((v.master_node as u32) << 16) | v.master_heartbeat_timeout_ms as u32, 4));
    push(w(MAX_TORQUE, 0, v.max_torque_per_mille as u32, 2));
    push(w(QUICK_STOP_OPTION, 0, v.quick_stop_option as u16 as u32, 2));
    for p in &PDOS {
        let comm = if p.receive { 0x1400 } else { 0x1800 } + (p.number as u16 - 1);
        let map = comm + 0x200;
        let cob = p.cob_id(node) as u32;
        push(w(comm, 1, cob | 0x8000_0000, 4));
        push(w(map, 0, 0, 1));
        for (k, (e, _, _)) in p.entries.iter().enumerate() {
            push(w(map, k as u8 + 1, e.raw(), 4));
        }
        push(w(map, 0, p.entries.len() as u32, 1));
        push(w(comm, 2, p.transmission_type as u32, 1));
        push(w(comm, 1, cob, 4));
    }
    push(Transfer::Read { index: MOTOR_RATED_CURRENT, sub: 0 });
    push(Transfer::Read { index: MOTOR_RATED_TORQUE, sub: 0 });
    (t, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_fits_and_leaves_every_pdo_valid_with_its_mapping() {
        let v = StartupValues {
            drive_heartbeat_ms: 10,
            master_node: 1,
            master_heartbeat_timeout_ms: 50,
            max_torque_per_mille: 1000,
            quick_stop_option: 2,
        };
        let (t, n) = transfers(2, &v);
        assert!(n < MAX_TRANSFERS);
        let t = &t[..n];
        // The last write to each PDO's COB-ID makes it valid, on node 2's id.
        for p in &PDOS {
            let comm = if p.receive { 0x1400 } else { 0x1800 } + (p.number as u16 - 1);
            let last = t.iter().rev().find_map(|x| match *x {
                Transfer::Write { index, sub: 1, value, .. } if index == comm => Some(value),
                _ => None,
            });
            assert_eq!(last, Some(p.cob_id(2) as u32), "{}", p.name);
            let count = t.iter().rev().find_map(|x| match *x {
                Transfer::Write { index, sub: 0, value, .. } if index == comm + 0x200 => Some(value),
                _ => None,
            });
            assert_eq!(count, Some(p.entries.len() as u32), "{}", p.name);
        }
        assert_eq!(t[0], Transfer::Write { index: 0x6060, sub: 0, value: 10, len: 1 });
        assert_eq!(t[2], Transfer::Write { index: 0x1016, sub: 1, value: 0x0001_0032, len: 4 });
    }
}
