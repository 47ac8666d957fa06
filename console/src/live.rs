//! Live mode: the console beside the emulator's real-time loop.
//!
//! The loop gives the console three lock-free things ([`LiveTaps`]): the
//! request queue it already serves for the Unix control socket, a bounded
//! queue it pushes every row into (a full queue counts a drop; the loop
//! never waits), and a one-slot mailbox it overwrites with a snapshot every
//! 50 ms. A pump thread turns those into the pages' messages and the
//! recording's CSV; a recorder thread with its own CAN socket writes the
//! candump log.

use super::session::{CsvSink, Decimator, PUMP_PERIOD_S};
use can_bus::{Bus, Received, SocketCanBus, SocketOptions};
use can_proto::{DaemonStatus, busload};
use crossbeam_queue::ArrayQueue;
use epw_model::trace::Row;
use epw_plant::{PlantCommand, PlantStatus};
use serde_json::{Value, json};
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::broadcast;

/// A control-socket request: the command and where its JSON reply goes.
pub type LiveRequest = (PlantCommand, SyncSender<String>);

/// What the real-time loop publishes every 50 ms.
#[derive(Debug, Clone, Copy)]
pub struct LiveSnapshot {
    /// The emulator's status.
    pub status: PlantStatus,
    /// The daemon's last status frame.
    pub daemon: Option<DaemonStatus>,
    /// Bits sent and heard since start (worst-case stuffed).
    pub bus_bits: u64,
    /// Wall time since start, s.
    pub wall_s: f64,
}

/// The real-time loop's side of the console.
#[derive(Clone)]
pub struct LiveTaps {
    /// Commands in (shared with the control socket).
    pub requests: Arc<ArrayQueue<LiveRequest>>,
    /// Every row out.
    pub rows: Arc<ArrayQueue<Row>>,
    /// Rows the console was too slow to take.
    pub rows_dropped: Arc<AtomicU64>,
    /// The newest snapshot.
    pub snapshot: Arc<ArrayQueue<LiveSnapshot>>,
}

impl LiveTaps {
    /// Taps on an existing request queue.
    pub fn new(requests: Arc<ArrayQueue<LiveRequest>>) -> LiveTaps {
        LiveTaps {
            requests,
            rows: Arc::new(ArrayQueue::new(1 << 16)),
            rows_dropped: Arc::new(AtomicU64::new(0)),
            snapshot: Arc::new(ArrayQueue::new(1)),
        }
    }

    /// From the real-time loop: offer a row (never blocks).
    #[inline]
    pub fn push_row(&self, row: Row) {
        if self.rows.push(row).is_err() {
            self.rows_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// From the real-time loop: replace the snapshot (never blocks).
    #[inline]
    pub fn publish(&self, s: LiveSnapshot) {
        let _ = self.snapshot.force_push(s);
    }
}

struct Recording {
    id: u64,
    csv_path: PathBuf,
    candump_path: PathBuf,
    csv: Option<CsvSink>,
    candump: Option<BufWriter<std::fs::File>>,
    candump_lines: u64,
    /// The wall clock (s since the epoch) less the emulator's time, the
    /// least seen over the rows as the pump took them (the closest to the
    /// moment each was made): what maps candump's stamps onto the rows'.
    wall_minus_emulator_s: Option<f64>,
}

impl Recording {
    /// A row of emulator time `t_s` taken at the wall clock's `wall_s`.
    fn note_row(&mut self, t_s: f64, wall_s: f64) {
        let d = wall_s - t_s;
        if d.is_finite() && self.wall_minus_emulator_s.is_none_or(|m| d < m) {
            self.wall_minus_emulator_s = Some(d);
        }
    }
}

/// The console's side.
pub struct LiveLink {
    taps: LiveTaps,
    interface: String,
    data_dir: PathBuf,
    rec: Arc<Mutex<Option<Recording>>>,
    next_id: AtomicU64,
    stop: Arc<AtomicBool>,
}

impl LiveLink {
    /// Starts the pump and the candump recorder, and a first recording;
    /// `period_s` is the emulator's period (one row each).
    pub fn start(
        taps: LiveTaps,
        interface: &str,
        period_s: f64,
        data_dir: PathBuf,
        tx: broadcast::Sender<Arc<str>>,
    ) -> std::io::Result<LiveLink> {
        super::private_dir(&data_dir)?;
        let link = LiveLink {
            taps,
            interface: interface.to_string(),
            data_dir,
            rec: Arc::new(Mutex::new(None)),
            next_id: AtomicU64::new(1),
            stop: Arc::new(AtomicBool::new(false)),
        };
        link.start_recording()?;
        let bus = SocketCanBus::open(interface, &SocketOptions { receive_ids: Vec::new(), error_frames: false })?;
        {
            let (rec, stop, iface) = (link.rec.clone(), link.stop.clone(), link.interface.clone());
            std::thread::Builder::new().name("console-candump".into()).spawn(move || candump_loop(bus, &iface, &rec, &stop))?;
        }
        {
            let (taps, rec, stop) = (link.taps.clone(), link.rec.clone(), link.stop.clone());
            std::thread::Builder::new().name("console-pump".into()).spawn(move || pump_loop(&taps, period_s, &rec, &stop, &tx))?;
        }
        Ok(link)
    }

    /// For `/api/info`.
    pub fn info(&self) -> Value {
        json!({"interface": self.interface})
    }

    /// Sends a command through the control mailbox and waits for the reply.
    pub async fn request(&self, cmd: PlantCommand) -> Result<(), String> {
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        if self.taps.requests.push((cmd, tx)).is_err() {
            return Err("busy: too many commands pending".into());
        }
        let reply = tokio::task::spawn_blocking(move || rx.recv_timeout(Duration::from_secs(2)))
            .await
            .map_err(|e| e.to_string())?
            .map_err(|_| "no answer from the emulator".to_string())?;
        let v: Value = serde_json::from_str(&reply).map_err(|e| format!("bad reply {reply:?}: {e}"))?;
        if v["ok"] == json!(true) { Ok(()) } else { Err(v["error"].as_str().unwrap_or("refused").to_string()) }
    }

    /// Starts a fresh recording (the previous one is closed).
    pub fn start_recording(&self) -> std::io::Result<u64> {
        self.stop_recording();
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let csv_path = self.data_dir.join(format!("live-{id}.csv"));
        let candump_path = self.data_dir.join(format!("live-{id}.candump.log"));
        let csv = CsvSink::create(&csv_path)?;
        let candump = BufWriter::new(super::create_private_file(&candump_path)?);
        if let Ok(mut r) = self.rec.lock() {
            *r = Some(Recording {
                id,
                csv_path,
                candump_path,
                csv: Some(csv),
                candump: Some(candump),
                candump_lines: 0,
                wall_minus_emulator_s: None,
            });
        }
        Ok(id)
    }

    /// Closes the recording's files (they stay for download).
    pub fn stop_recording(&self) {
        if let Ok(mut r) = self.rec.lock()
            && let Some(r) = r.as_mut()
        {
            if let Some(mut c) = r.csv.take() {
                c.flush();
            }
            if let Some(mut d) = r.candump.take() {
                let _ = d.flush();
            }
        }
    }

    /// The recording's CSV: id, path, closed.
    pub fn recording_csv(&self) -> Option<(u64, PathBuf, bool)> {
        self.rec.lock().ok()?.as_ref().map(|r| (r.id, r.csv_path.clone(), r.csv.is_none()))
    }

    /// The recording's candump log: id, path, closed.
    pub fn recording_candump(&self) -> Option<(u64, PathBuf, bool)> {
        self.rec.lock().ok()?.as_ref().map(|r| (r.id, r.candump_path.clone(), r.candump.is_none()))
    }

    /// The wall clock less the emulator's time for this recording, s (None
    /// before its first row): candump's stamps less this are the rows'.
    pub fn recording_clock_offset_s(&self) -> Option<f64> {
        self.rec.lock().ok()?.as_ref().and_then(|r| r.wall_minus_emulator_s)
    }
}

impl Drop for LiveLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        self.stop_recording();
    }
}

/// The most frames one live candump log takes (about 10 minutes of the
/// bus, ~90 MB); the recording stops growing there.
pub const MAX_CANDUMP_LINES: u64 = 2_000_000;

fn candump_loop(mut bus: SocketCanBus, iface: &str, rec: &Mutex<Option<Recording>>, stop: &AtomicBool) {
    let mut line = String::with_capacity(64);
    let mut batch: Vec<(f64, can_proto::Frame)> = Vec::with_capacity(4096);
    while !stop.load(Ordering::Acquire) {
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
        while let Ok(Some(r)) = bus.try_recv() {
            if let Received::Frame(f) = r {
                batch.push((now - bus.rx_age_s().unwrap_or(0.0), f));
            }
            if batch.len() == batch.capacity() {
                break;
            }
        }
        if !batch.is_empty()
            && let Ok(mut g) = rec.lock()
            && let Some(r) = g.as_mut()
            && let Some(out) = r.candump.as_mut()
        {
            for (t, f) in &batch {
                if r.candump_lines >= MAX_CANDUMP_LINES {
                    break;
                }
                line.clear();
                let _ = can_proto::log::write_line(&mut line, *t, iface, f);
                if writeln!(out, "{line}").is_ok() {
                    r.candump_lines += 1;
                }
            }
        }
        batch.clear();
        // 10 ms: ~30 frames a wake at the default schedule, well within the
        // socket's buffer; fewer wakes disturb the real-time loop less.
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn pump_loop(taps: &LiveTaps, period_s: f64, rec: &Mutex<Option<Recording>>, stop: &AtomicBool, tx: &broadcast::Sender<Arc<str>>) {
    let mut dec = Decimator::new(Decimator::stride_for(period_s));
    let mut last_bits = (0u64, 0.0f64);
    let mut bus_load = None;
    // The daemon's stops and faults as DaemonStatus showed them, newest last.
    let mut history: std::collections::VecDeque<Value> = std::collections::VecDeque::with_capacity(21);
    let mut last_daemon: Option<(can_proto::SupervisorState, can_proto::FaultCode)> = None;
    while !stop.load(Ordering::Acquire) {
        let mut rid = 0;
        if let Ok(mut g) = rec.lock() {
            rid = g.as_ref().map_or(0, |r| r.id);
            let wall = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(f64::NAN, |d| d.as_secs_f64());
            while let Some(r) = taps.rows.pop() {
                if let Some(rec) = g.as_mut()
                    && let Some(c) = rec.csv.as_mut()
                {
                    c.write(&r);
                    rec.note_row(r.t_s, wall);
                }
                dec.push(&r);
            }
        }
        if let Some(m) = dec.take_message(rid) {
            let _ = tx.send(m.into());
        }
        if let Some(s) = taps.snapshot.pop() {
            if s.wall_s > last_bits.1 + 0.2 {
                bus_load = Some((s.bus_bits - last_bits.0) as f64 / (s.wall_s - last_bits.1) / busload::BITRATE_BPS);
                last_bits = (s.bus_bits, s.wall_s);
            }
            let (rec_state, rows, lines) = rec
                .lock()
                .ok()
                .and_then(|g| {
                    g.as_ref().map(|r| {
                        let capped = r.csv.as_ref().is_some_and(|c| c.capped()) || r.candump_lines >= MAX_CANDUMP_LINES;
                        let state = match (r.csv.is_some(), capped) {
                            (true, false) => "recording",
                            (true, true) => "capped",
                            (false, _) => "stopped",
                        };
                        (state, r.csv.as_ref().map_or(0, |c| c.rows), r.candump_lines)
                    })
                })
                .unwrap_or(("none", 0, 0));
            let daemon = s.daemon.map(|d| {
                json!({"state": d.state.name(), "fault": d.fault.name(), "worst_latency_us": d.worst_latency_us, "overruns": d.overruns})
            });
            let st = &s.status;
            if let Some(d) = s.daemon {
                let now = (d.state, d.fault);
                if last_daemon.is_some_and(|l| l != now) && d.fault != can_proto::FaultCode::None {
                    history.push_back(json!({"t_s": st.t_s, "to": d.state.name(), "cause": d.fault.name()}));
                    if history.len() > 20 {
                        history.pop_front();
                    }
                }
                last_daemon = Some(now);
            }
            let drive = s.daemon.map(|d| {
                json!({
                    "profile": format!("#{}", d.profile),
                    "profiles": Value::Null,
                    "battery": {"level": d.battery.name(), "supply_v": st.battery_v, "state_of_charge": st.state_of_charge},
                    "inhibit": d.inhibit.names().collect::<Vec<_>>(),
                    "inputs": st.inhibit,
                    "faults": history,
                })
            });
            let status = json!({
                "type": "status",
                "mode": "live",
                "run": {"id": rid, "state": rec_state, "t_s": st.t_s, "rows": rows, "candump_lines": lines},
                "joystick": st.joystick_xy,
                "slope_deg": st.slope_deg,
                "voltage_v": st.voltage_v,
                "daemon": daemon,
                "drive": drive,
                "bus_load": bus_load,
                "drives": st.drives,
                "counters": {
                    "frames_rx": st.counters.frames_rx,
                    "frames_tx": st.counters.frames_tx,
                    "commands_rejected": st.counters.commands_rejected,
                    "commands_out_of_sequence": st.counters.commands_out_of_sequence,
                    "tx_errors": st.counters.tx_errors,
                    "watchdog_trips": st.counters.watchdog_trips,
                    "references_rejected": st.counters.references_rejected,
                    "rows_dropped": taps.rows_dropped.load(Ordering::Relaxed),
                },
            });
            let _ = tx.send(status.to_string().into());
        }
        std::thread::sleep(Duration::from_secs_f64(PUMP_PERIOD_S));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_offset_is_the_least_seen_over_the_rows() {
        let mut r = Recording {
            id: 1,
            csv_path: PathBuf::new(),
            candump_path: PathBuf::new(),
            csv: None,
            candump: None,
            candump_lines: 0,
            wall_minus_emulator_s: None,
        };
        // Rows made at wall = t + 1000, taken 30 ms, 1 ms and 12 ms late.
        for (t, late) in [(1.0, 0.030), (1.001, 0.001), (1.002, 0.012)] {
            r.note_row(t, 1000.0 + t + late);
        }
        assert!((r.wall_minus_emulator_s.unwrap() - 1000.001).abs() < 1e-9);
        r.note_row(f64::NAN, 5.0);
        assert!((r.wall_minus_emulator_s.unwrap() - 1000.001).abs() < 1e-9, "a NaN leaves it");
    }
}
