//! The black-box fault log: every fault, with its time, the transition and
//! the last 200 ms of cycles (state, Enable, voltages, references, speeds,
//! currents), appended to a file that survives kill -9 and power loss.
//!
//! A record is `[u32 LE length N][N bytes of JSON][u32 LE CRC-32 of them]`,
//! written with one `write` and `fdatasync`ed before the next. A record cut
//! short (power lost mid-write) or damaged fails its length or CRC check:
//! the reader stops there, counts it as a torn tail and keeps every record
//! before it; the writer, on opening, cuts a torn tail off before it
//! appends, so one bad tail never hides the records after it. When the
//! file would pass its cap it is renamed to `<file>.1` (the previous `.1`
//! dropped) and a new one begun. Written by the service, off the real-time
//! thread (on a blocking task); the cycle only pushes its rows into a
//! lock-free ring.

use crate::runner::CycleTrace;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The cycles kept before a fault: 200 ms at 1 kHz.
pub const CYCLES_KEPT: usize = 200;

/// The largest record a reader accepts (a length beyond it is damage).
pub const MAX_RECORD_BYTES: u32 = 1 << 20;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// One cycle as the record keeps it ([`CycleTrace`] with its state named).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleSample {
    /// s since the daemon started.
    pub t_s: f64,
    /// Supervisor state's name.
    pub state: String,
    /// Enable sent.
    pub enable: bool,
    /// Commanded voltages `[R, L]`, V.
    pub voltage_v: [f64; 2],
    /// References `[R, L]`, rad/s.
    pub yref_rad_s: [f64; 2],
    /// Estimated speeds `[R, L]`, rad/s.
    pub omega_rad_s: [f64; 2],
    /// Currents `[R, L]`, A.
    pub current_a: [f64; 2],
}

impl From<&CycleTrace> for CycleSample {
    fn from(c: &CycleTrace) -> Self {
        CycleSample {
            t_s: c.t_s,
            state: can_proto::SupervisorState::from_code(c.state).map(|s| s.name()).unwrap_or("?").to_string(),
            enable: c.enable,
            voltage_v: c.voltage_v,
            yref_rad_s: c.yref_rad_s,
            omega_rad_s: c.omega_rad_s,
            current_a: c.current_a,
        }
    }
}

/// One fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// Wall-clock time, s since the Unix epoch.
    pub time_unix_s: f64,
    /// s since the daemon started.
    pub t_s: f64,
    /// The state it left.
    pub from: String,
    /// The state it entered (Fault).
    pub to: String,
    /// The fault code's name.
    pub cause: String,
    /// The fault code.
    pub fault_code: u8,
    /// The cycles before it, oldest first (up to [`CYCLES_KEPT`]).
    pub cycles: Vec<CycleSample>,
    /// The battery as the drives measured it when the record was made
    /// (within 10 ms of the fault), V; `None` while unknown (and in
    /// records written before issue 15).
    #[serde(default)]
    pub battery_v: Option<f64>,
    /// The battery's level then.
    #[serde(default)]
    pub battery_level: String,
    /// The drive profile then.
    #[serde(default)]
    pub profile: String,
    /// What inhibited driving then.
    #[serde(default)]
    pub inhibit: Vec<String>,
    /// The epwd that wrote it: its version (empty in records written
    /// before issue 22).
    #[serde(default)]
    pub version: String,
    /// Its commit (`epwd --version`).
    #[serde(default)]
    pub commit: String,
    /// The SHA-256 of the configuration file as last loaded (`sha256sum
    /// /etc/epwd/epwd.toml`); empty when epwd ran without a file.
    #[serde(default)]
    pub config_sha256: String,
    /// With CiA 402 drives and a DriveFault: which drive and why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive: Option<DriveFaultRecord>,
}

/// Which CiA 402 drive faulted and why (a DriveFault's record).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveFaultRecord {
    /// `R` or `L`.
    pub wheel: String,
    /// Its node id.
    pub node: u8,
    /// What the master saw (`EMCY`, `heartbeat lost`, …).
    pub fault: String,
    /// The drive's error code (its EMCY's, or 0x603F), where there is one.
    #[serde(default)]
    pub error_code: Option<u16>,
    /// That code's meaning (CiA 301/402).
    #[serde(default)]
    pub meaning: String,
    /// The fault in full, as the master latched it.
    #[serde(default)]
    pub detail: String,
}

impl DriveFaultRecord {
    /// The record of drive `k` (0 right, 1 left) at node `node`.
    pub fn of(k: usize, node: u8, f: &epw_cycle::cia402::DriveFault) -> DriveFaultRecord {
        let code = f.error_code();
        DriveFaultRecord {
            wheel: if k == 0 { "R" } else { "L" }.into(),
            node,
            fault: f.name().into(),
            error_code: code,
            meaning: code.map(|c| can_proto::canopen::Emcy::meaning(c).to_string()).unwrap_or_default(),
            detail: format!("{f:?}"),
        }
    }
}

/// What a read found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogContents {
    /// The whole records, oldest first.
    pub records: Vec<FaultRecord>,
    /// Bytes after the last whole record (a torn or damaged tail), skipped.
    pub torn_tail_bytes: u64,
}

/// Encodes one record.
pub fn encode(record: &FaultRecord) -> Result<Vec<u8>> {
    let json = serde_json::to_vec(record)?;
    let n = u32::try_from(json.len()).ok().filter(|n| *n <= MAX_RECORD_BYTES).context("a fault record over 1 MiB")?;
    let mut out = Vec::with_capacity(json.len() + 8);
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&CRC32.checksum(&json).to_le_bytes());
    Ok(out)
}

/// Parses a log's bytes: every whole record, and how many bytes after the
/// last one were torn or damaged.
pub fn parse(bytes: &[u8]) -> LogContents {
    let mut records = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let whole = (|| {
            let n = u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?);
            if n > MAX_RECORD_BYTES {
                return None;
            }
            let json = bytes.get(at + 4..at + 4 + n as usize)?;
            let crc = u32::from_le_bytes(bytes.get(at + 4 + n as usize..at + 8 + n as usize)?.try_into().ok()?);
            if crc != CRC32.checksum(json) {
                return None;
            }
            let r: FaultRecord = serde_json::from_slice(json).ok()?;
            Some((r, 8 + n as usize))
        })();
        match whole {
            Some((r, len)) => {
                records.push(r);
                at += len;
            }
            None => break,
        }
    }
    LogContents { records, torn_tail_bytes: (bytes.len() - at) as u64 }
}

/// Reads a log (a missing file is an empty log).
pub fn read(path: &Path) -> Result<LogContents> {
    match std::fs::read(path) {
        Ok(b) => Ok(parse(&b)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(LogContents::default()),
        Err(e) => Err(e).with_context(|| format!("cannot read the fault log {}", path.display())),
    }
}

/// The rotated file beside `path`.
pub fn rotated(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(".1");
    PathBuf::from(s)
}

/// The whole log: the rotated `.1` file's records first, then the file's,
/// and a warning per torn tail skipped.
pub fn read_all(path: &Path) -> Result<(Vec<FaultRecord>, Vec<String>)> {
    let mut records = Vec::new();
    let mut torn = Vec::new();
    for p in [rotated(path), path.to_path_buf()] {
        let c = read(&p)?;
        if c.torn_tail_bytes > 0 {
            torn.push(format!("{}: a torn tail of {} bytes skipped", p.display(), c.torn_tail_bytes));
        }
        records.extend(c.records);
    }
    Ok((records, torn))
}

/// Appends a record durably: cuts a torn tail off first, rotates when the
/// file would pass `max_bytes`, writes the record in one write and
/// `fdatasync`s. Returns the bytes cut off as a torn tail.
pub fn append(path: &Path, record: &FaultRecord, max_bytes: u64) -> Result<u64> {
    let bytes = encode(record)?;
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)
        .with_context(|| format!("cannot open the fault log {}", path.display()))?;
    let mut old = Vec::new();
    f.read_to_end(&mut old)?;
    let contents = parse(&old);
    let whole = old.len() as u64 - contents.torn_tail_bytes;
    if contents.torn_tail_bytes > 0 {
        f.set_len(whole)?;
    }
    let mut f = if whole > 0 && whole + bytes.len() as u64 > max_bytes {
        drop(f);
        std::fs::rename(path, rotated(path)).with_context(|| format!("cannot rotate {}", path.display()))?;
        std::fs::OpenOptions::new().create(true).truncate(true).write(true).open(path)?
    } else {
        f.seek(SeekFrom::Start(whole))?;
        f
    };
    f.write_all(&bytes)?;
    f.sync_data().with_context(|| format!("cannot sync the fault log {}", path.display()))?;
    Ok(contents.torn_tail_bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(n: u32) -> FaultRecord {
        FaultRecord {
            time_unix_s: 1.8e9 + n as f64,
            t_s: n as f64,
            from: "Driving".into(),
            to: "Fault".into(),
            cause: "EmergencyStop".into(),
            fault_code: 3,
            battery_v: Some(23.1),
            battery_level: "Normal".into(),
            profile: "outdoor".into(),
            inhibit: vec![],
            version: "0.1.0".into(),
            commit: "0123456789abcdef0123456789abcdef01234567".into(),
            config_sha256: "ab".repeat(32),
            drive: (n % 2 == 1).then(|| DriveFaultRecord::of(1, 3, &epw_cycle::cia402::DriveFault::HeartbeatLost)),
            cycles: (0..4)
                .map(|k| CycleSample {
                    t_s: n as f64 - 0.2 + k as f64 * 1e-3,
                    state: "Driving".into(),
                    enable: true,
                    voltage_v: [12.0, 11.5],
                    yref_rad_s: [2.5, 2.5],
                    omega_rad_s: [2.49, 2.51],
                    current_a: [3.0, 3.1],
                })
                .collect(),
        }
    }

    fn temp(name: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("epw-blackbox-{name}-{}", std::process::id()));
        let _ = std::fs::remove_file(&p);
        let _ = std::fs::remove_file(rotated(&p));
        p
    }

    #[test]
    fn records_round_trip() {
        let p = temp("round");
        for n in 0..3 {
            assert_eq!(append(&p, &record(n), 1 << 30).unwrap(), 0);
        }
        let c = read(&p).unwrap();
        assert_eq!((c.records.len(), c.torn_tail_bytes), (3, 0));
        assert_eq!(c.records[2], record(2));
        let _ = std::fs::remove_file(&p);
    }

    /// Power lost mid-write: the file cut at every byte offset of its last
    /// record still gives every record before it, and says how many bytes
    /// it skipped; the next append cuts the tail off and is read back.
    #[test]
    fn a_torn_tail_at_every_byte_offset_is_detected_and_skipped() {
        let mut whole = Vec::new();
        for n in 0..3 {
            whole.extend(encode(&record(n)).unwrap());
        }
        let last = encode(&record(3)).unwrap();
        for cut in 0..last.len() {
            let mut b = whole.clone();
            b.extend_from_slice(&last[..cut]);
            let c = parse(&b);
            assert_eq!(c.records.len(), 3, "cut at {cut}");
            assert_eq!(c.torn_tail_bytes, cut as u64, "cut at {cut}");
        }
        // A flipped byte anywhere in the last record: its CRC (or length)
        // fails and it is skipped, never misread.
        for at in (0..last.len()).step_by(97) {
            let mut b = whole.clone();
            let mut bad = last.clone();
            bad[at] ^= 0x20;
            b.extend(bad);
            let c = parse(&b);
            assert_eq!(c.records.len(), 3, "flip at {at}");
        }
        let p = temp("torn");
        let mut b = whole.clone();
        b.extend_from_slice(&last[..last.len() / 2]);
        std::fs::write(&p, &b).unwrap();
        assert_eq!(append(&p, &record(9), 1 << 30).unwrap(), (last.len() / 2) as u64);
        let c = read(&p).unwrap();
        assert_eq!((c.records.len(), c.torn_tail_bytes), (4, 0));
        assert_eq!(c.records[3], record(9));
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn the_cap_rotates_the_file() {
        let p = temp("cap");
        let lens: Vec<u64> = (0..5).map(|n| encode(&record(n)).unwrap().len() as u64).collect();
        let one = *lens.iter().max().unwrap();
        assert!(3 * lens.iter().min().unwrap() > 2 * one + 1, "{lens:?}");
        for n in 0..5 {
            append(&p, &record(n), 2 * one + 1).unwrap();
        }
        // Two per file: 0,1 → .1 then 2,3 → .1, 4 in the file.
        let (now, before) = (read(&p).unwrap(), read(&rotated(&p)).unwrap());
        assert_eq!(now.records.iter().map(|r| r.t_s).collect::<Vec<_>>(), vec![4.0]);
        assert_eq!(before.records.iter().map(|r| r.t_s).collect::<Vec<_>>(), vec![2.0, 3.0]);
        assert!(std::fs::metadata(&p).unwrap().len() <= 2 * one + 1);
        let _ = std::fs::remove_file(&p);
        let _ = std::fs::remove_file(rotated(&p));
    }

    #[test]
    fn a_missing_log_is_empty() {
        assert_eq!(read(Path::new("/nonexistent/epwd-faults.log")).unwrap(), LogContents::default());
    }
}
