//! The emulated CiA 402 drive's object dictionary: one table, from which
//! the drive serves its SDOs and PDOs and `epw-drive.eds` (CiA 306) is
//! written, so the shipped EDS and what the drive does cannot disagree (a
//! test holds the shipped file equal to [`eds`](super::eds)'s output, and
//! python-canopen reads both: issue 25).
//!
//! Units (a real drive sets them by its factor group; this one is fixed):
//! torque and current in per mille of the rated values `0x6076`/`0x6075`,
//! velocity in mrad/s and position in counts (4096 per revolution), both
//! at the wheel, DC link voltage in mV.

use can_proto::canopen::ds402::*;
use can_proto::canopen::epw402;
use can_proto::canopen::sdo::SdoAbort;

/// CiA 301 data types (Table 44).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DataType {
    /// INTEGER8.
    I8,
    /// INTEGER16.
    I16,
    /// INTEGER32.
    I32,
    /// UNSIGNED8.
    U8,
    /// UNSIGNED16.
    U16,
    /// UNSIGNED32.
    U32,
}

impl DataType {
    /// Its CiA 301 code.
    pub fn code(self) -> u16 {
        match self {
            DataType::I8 => 0x0002,
            DataType::I16 => 0x0003,
            DataType::I32 => 0x0004,
            DataType::U8 => 0x0005,
            DataType::U16 => 0x0006,
            DataType::U32 => 0x0007,
        }
    }

    /// Its size in bytes.
    pub fn bytes(self) -> u8 {
        match self {
            DataType::I8 | DataType::U8 => 1,
            DataType::I16 | DataType::U16 => 2,
            DataType::I32 | DataType::U32 => 4,
        }
    }

    /// Whether it is signed.
    pub fn signed(self) -> bool {
        matches!(self, DataType::I8 | DataType::I16 | DataType::I32)
    }
}

/// Access (CiA 306 `AccessType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only (the drive changes it).
    Ro,
    /// Read and write.
    Rw,
    /// Constant.
    Const,
}

impl Access {
    /// Its EDS word.
    pub fn word(self) -> &'static str {
        match self {
            Access::Ro => "ro",
            Access::Rw => "rw",
            Access::Const => "const",
        }
    }
}

/// A default: a constant, or the node id plus a base (a COB-ID).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Default {
    /// This value.
    Value(u32),
    /// `$NODEID + base`.
    NodeId(u32),
}

/// One object (or one sub-index of a record).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// Index.
    pub index: u16,
    /// Sub-index (0 for a variable).
    pub sub: u8,
    /// Its name (the EDS `ParameterName`).
    pub name: &'static str,
    /// Data type.
    pub data_type: DataType,
    /// Access.
    pub access: Access,
    /// Whether it may be mapped into a PDO.
    pub mappable: bool,
    /// Default value.
    pub default: Default,
    /// Lowest and highest value a write may set (raw, signed where the
    /// type is), or `None` for the type's whole range.
    pub range: Option<(i64, i64)>,
}

const fn var(index: u16, name: &'static str, data_type: DataType, access: Access, mappable: bool, default: u32) -> Entry {
    Entry { index, sub: 0, name, data_type, access, mappable, default: Default::Value(default), range: None }
}

const fn sub(index: u16, sub: u8, name: &'static str, data_type: DataType, access: Access, default: Default) -> Entry {
    Entry { index, sub, name, data_type, access, mappable: false, default, range: None }
}

const fn ranged(e: Entry, lo: i64, hi: i64) -> Entry {
    Entry { range: Some((lo, hi)), ..e }
}

/// A record's name (the EDS section of its index).
pub fn record_name(index: u16) -> Option<&'static str> {
    Some(match index {
        0x1016 => "Consumer heartbeat time",
        0x1018 => "Identity object",
        0x1400 => "RPDO1 communication parameter",
        0x1401 => "RPDO2 communication parameter",
        0x1600 => "RPDO1 mapping parameter",
        0x1601 => "RPDO2 mapping parameter",
        0x1800 => "TPDO1 communication parameter",
        0x1801 => "TPDO2 communication parameter",
        0x1802 => "TPDO3 communication parameter",
        0x1A00 => "TPDO1 mapping parameter",
        0x1A01 => "TPDO2 mapping parameter",
        0x1A02 => "TPDO3 mapping parameter",
        _ => return None,
    })
}

/// CiA 402 device type: the profile (402) and "servo drive" (bits 16–23 = 2).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// The emulator's vendor id (none assigned by CiA: 0 is "not registered").
pub const VENDOR_ID: u32 = 0;
/// Its product code.
pub const PRODUCT_CODE: u32 = 0x0000_0402;
/// Rated current, mA (`0x6075` default).
pub const RATED_CURRENT_MA: u32 = 20_000;
/// Rated torque at the wheel, mN·m (`0x6076` default): Table 1's k of
/// 2.89 N·m/A at the rated current.
pub const RATED_TORQUE_MNM: u32 = 57_800;
/// Position counts per wheel revolution.
pub const COUNTS_PER_REV: f64 = 4096.0;
/// Torque following error window, ‰ of rated torque (manufacturer
/// specific: CiA 402's following error, 0x6065/0x6066, is the position
/// modes'; this drive runs torque mode and watches its torque the same
/// way). 0 turns the watch off.
pub const TORQUE_FOLLOWING_WINDOW: u16 = 0x2010;
/// Torque following error time out, ms.
pub const TORQUE_FOLLOWING_TIMEOUT: u16 = 0x2011;
/// The window's default, ‰ (11.6 N·m at the wheel: 4 A of current the
/// bridge did not make).
pub const TORQUE_FOLLOWING_WINDOW_PER_MILLE: u32 = 200;
/// The time out's default, ms.
pub const TORQUE_FOLLOWING_TIMEOUT_MS: u32 = 200;

/// Every object of the dictionary, in index and sub-index order. Its PDO
/// defaults are epw's profile ([`epw402::PDOS`]: RPDO1–2, TPDO1–3).
pub fn entries() -> Vec<Entry> {
    use Access::*;
    use DataType::*;
    let mut e = vec![
        var(0x1000, "Device type", U32, Const, false, DEVICE_TYPE),
        var(0x1001, "Error register", U8, Ro, false, 0),
        var(0x1005, "COB-ID SYNC", U32, Rw, false, 0x80),
        sub(0x1014, 0, "COB-ID EMCY", U32, Ro, Default::NodeId(0x80)),
        sub(0x1016, 0, "Highest sub-index supported", U8, Const, Default::Value(1)),
        sub(0x1016, 1, "Consumer heartbeat time 1", U32, Rw, Default::Value(0)),
        var(0x1017, "Producer heartbeat time", U16, Rw, false, 0),
        sub(0x1018, 0, "Highest sub-index supported", U8, Const, Default::Value(4)),
        sub(0x1018, 1, "Vendor-ID", U32, Ro, Default::Value(VENDOR_ID)),
        sub(0x1018, 2, "Product code", U32, Ro, Default::Value(PRODUCT_CODE)),
        sub(0x1018, 3, "Revision number", U32, Ro, Default::Value(1)),
        sub(0x1018, 4, "Serial number", U32, Ro, Default::Value(0)),
    ];
    for (receive, comm, map) in [(true, 0x1400u16, 0x1600u16), (false, 0x1800, 0x1A00)] {
        let pdos: Vec<_> = epw402::PDOS.iter().filter(|p| p.receive == receive).collect();
        for p in &pdos {
            let i = comm + (p.number as u16 - 1);
            let base = if receive { 0x200 } else { 0x180 } + 0x100 * (p.number as u32 - 1);
            e.push(sub(i, 0, "Highest sub-index supported", U8, Const, Default::Value(2)));
            e.push(sub(i, 1, "COB-ID", U32, Rw, Default::NodeId(base)));
            e.push(sub(i, 2, "Transmission type", U8, Rw, Default::Value(p.transmission_type as u32)));
        }
        for p in &pdos {
            let i = map + (p.number as u16 - 1);
            e.push(ranged(sub(i, 0, "Number of mapped objects", U8, Rw, Default::Value(p.entries.len() as u32)), 0, MAX_MAPPED as i64));
            for k in 0..MAX_MAPPED {
                let v = p.entries.get(k as usize).map(|(m, _, _)| m.raw()).unwrap_or(0);
                e.push(sub(i, k + 1, MAPPED_NAMES[k as usize], U32, Rw, Default::Value(v)));
            }
        }
    }
    e.extend([
        ranged(var(TORQUE_FOLLOWING_WINDOW, "Torque following error window", U16, Rw, false, TORQUE_FOLLOWING_WINDOW_PER_MILLE), 0, 1000),
        ranged(var(TORQUE_FOLLOWING_TIMEOUT, "Torque following error time out", U16, Rw, false, TORQUE_FOLLOWING_TIMEOUT_MS), 0, 10_000),
        var(ERROR_CODE, "Error code", U16, Ro, true, 0),
        var(CONTROLWORD, "Controlword", U16, Rw, true, 0),
        var(STATUSWORD, "Statusword", U16, Ro, true, 0),
        ranged(var(QUICK_STOP_OPTION, "Quick stop option code", I16, Rw, false, 2), 0, 8),
        ranged(var(MODES_OF_OPERATION, "Modes of operation", I8, Rw, true, 0), 0, 10),
        var(MODES_DISPLAY, "Modes of operation display", I8, Ro, true, 0),
        var(POSITION_ACTUAL, "Position actual value", I32, Ro, true, 0),
        var(VELOCITY_ACTUAL, "Velocity actual value", I32, Ro, true, 0),
        ranged(var(TARGET_TORQUE, "Target torque", I16, Rw, true, 0), -1000, 1000),
        ranged(var(MAX_TORQUE, "Max torque", U16, Rw, false, 1000), 0, 1000),
        ranged(var(MAX_CURRENT, "Max current", U16, Rw, false, 1000), 0, 1000),
        ranged(var(MOTOR_RATED_CURRENT, "Motor rated current", U32, Rw, false, RATED_CURRENT_MA), 1, 200_000),
        ranged(var(MOTOR_RATED_TORQUE, "Motor rated torque", U32, Rw, false, RATED_TORQUE_MNM), 1, 1_000_000),
        var(TORQUE_ACTUAL, "Torque actual value", I16, Ro, true, 0),
        var(CURRENT_ACTUAL, "Current actual value", I16, Ro, true, 0),
        var(DC_LINK_VOLTAGE, "DC link circuit voltage", U32, Ro, true, 0),
        var(SUPPORTED_MODES, "Supported drive modes", U32, Const, false, OperationMode::CyclicSyncTorque.supported_bit()),
    ]);
    e.sort_by_key(|x| (x.index, x.sub));
    e
}

/// Mapped objects per PDO this drive takes.
pub const MAX_MAPPED: u8 = 4;
const MAPPED_NAMES: [&str; 4] = ["Mapped object 1", "Mapped object 2", "Mapped object 3", "Mapped object 4"];

/// The dictionary's values for one node.
#[derive(Debug, Clone)]
pub struct Dictionary {
    entries: Vec<Entry>,
    values: Vec<u32>,
}

impl Dictionary {
    /// The defaults for `node`.
    pub fn new(node: u8) -> Dictionary {
        let entries = entries();
        let values = entries
            .iter()
            .map(|e| match e.default {
                Default::Value(v) => v,
                Default::NodeId(base) => base + node as u32,
            })
            .collect();
        Dictionary { entries, values }
    }

    fn find(&self, index: u16, sub: u8) -> Result<usize, u32> {
        match self.entries.binary_search_by_key(&(index, sub), |e| (e.index, e.sub)) {
            Ok(k) => Ok(k),
            Err(_) if self.entries.iter().any(|e| e.index == index) => Err(SdoAbort::NO_SUB),
            Err(_) => Err(SdoAbort::NO_OBJECT),
        }
    }

    /// The entry at `index:sub`.
    pub fn entry(&self, index: u16, sub: u8) -> Option<&Entry> {
        self.find(index, sub).ok().map(|k| &self.entries[k])
    }

    /// An SDO upload: the value and its length, or the abort code.
    pub fn read(&self, index: u16, sub: u8) -> Result<(u32, u8), u32> {
        let k = self.find(index, sub)?;
        Ok((self.values[k], self.entries[k].data_type.bytes()))
    }

    /// The raw value (the drive's own reads; 0 where there is none).
    pub fn get(&self, index: u16, sub: u8) -> u32 {
        self.read(index, sub).map(|(v, _)| v).unwrap_or(0)
    }

    /// The value read as signed by its type.
    pub fn get_i32(&self, index: u16, sub: u8) -> i32 {
        match self.find(index, sub) {
            Ok(k) => can_proto::canopen::pdo::sign_extend(self.values[k], self.entries[k].data_type.bytes() * 8),
            Err(_) => 0,
        }
    }

    /// The drive's own write (read-only objects too), truncated to the type.
    pub fn set(&mut self, index: u16, sub: u8, value: u32) {
        if let Ok(k) = self.find(index, sub) {
            let bits = self.entries[k].data_type.bytes() as u32 * 8;
            self.values[k] = if bits == 32 { value } else { value & ((1u32 << bits) - 1) };
        }
    }

    /// An SDO download of `len` bytes: checked for access, length and range.
    pub fn write(&mut self, index: u16, sub: u8, value: u32, len: u8) -> Result<(), u32> {
        let k = self.find(index, sub)?;
        let e = self.entries[k];
        if e.access != Access::Rw {
            return Err(SdoAbort::READ_ONLY);
        }
        if len != e.data_type.bytes() {
            return Err(SdoAbort::LENGTH_MISMATCH);
        }
        if let Some((lo, hi)) = e.range {
            let v = if e.data_type.signed() { can_proto::canopen::pdo::sign_extend(value, len * 8) as i64 } else { value as i64 };
            if v < lo {
                return Err(SdoAbort::TOO_LOW);
            }
            if v > hi {
                return Err(SdoAbort::TOO_HIGH);
            }
        }
        self.values[k] = value;
        Ok(())
    }

    /// Every entry with its value.
    pub fn iter(&self) -> impl Iterator<Item = (&Entry, u32)> {
        self.entries.iter().zip(self.values.iter().copied())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sdo_access_is_checked_by_the_table() {
        let mut d = Dictionary::new(2);
        assert_eq!(d.read(0x1800, 1), Ok((0x182, 4)));
        assert_eq!(d.read(0x1014, 0), Ok((0x82, 4)));
        assert_eq!(d.read(0x1A00, 1), Ok((0x6041_0010, 4)));
        assert_eq!(d.write(STATUSWORD, 0, 0, 2), Err(SdoAbort::READ_ONLY));
        assert_eq!(d.write(0x1000, 0, 0, 4), Err(SdoAbort::READ_ONLY));
        assert_eq!(d.write(MODES_OF_OPERATION, 0, 10, 2), Err(SdoAbort::LENGTH_MISMATCH));
        assert_eq!(d.write(MODES_OF_OPERATION, 0, 11, 1), Err(SdoAbort::TOO_HIGH));
        assert_eq!(d.write(TARGET_TORQUE, 0, (-1001i16) as u16 as u32, 2), Err(SdoAbort::TOO_LOW));
        assert_eq!(d.write(MODES_OF_OPERATION, 0, 10, 1), Ok(()));
        assert_eq!(d.read(0x2000, 0), Err(SdoAbort::NO_OBJECT));
        assert_eq!(d.read(0x1018, 9), Err(SdoAbort::NO_SUB));
        assert_eq!(d.get_i32(MODES_OF_OPERATION, 0), 10);
        let mut keys: Vec<_> = d.iter().map(|(e, _)| (e.index, e.sub)).collect();
        keys.dedup();
        assert_eq!(keys.len(), d.iter().count(), "no object twice");
    }
}
