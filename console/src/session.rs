//! The console's simulation mode, and the pieces both modes use: a run (a
//! [`SimEngine`] paced at a multiple of real time: `epw console` gives the
//! daemon's scan cycle against this emulator) with its pump, which
//! takes every row, writes them all to the run's CSV and sends a decimated
//! copy to the pages; the [`Decimator`] and the [`CsvSink`] (live mode's
//! pump in [`super::live`] uses them too).
//!
//! The paced thread and the console meet only in lock-free queues: rows
//! out, and `(PlantCommand, reply)` requests in.

use super::form::{Checked, TimelineEvent};
use crossbeam_queue::ArrayQueue;
use epw_control::ControllerKind;
use epw_model::scenario::Disturbance;
use epw_model::trace::{CSV_HEADER, Row, write_row};
use epw_model::{Ground, JoystickPosition, L, R};
use epw_plant::scenario::Scenario;
use epw_plant::{PlantCommand, disturbance_start};
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::broadcast;

/// What the console's simulation steps: one control period at a time, the
/// joystick and the load torques given from outside. The emulator crate
/// never sees the daemon; `epw console` passes an engine that runs the
/// daemon's scan cycle against [`epw_plant::Emulator`] over an in-memory bus.
pub trait SimEngine {
    /// The time of the next step, s.
    fn time_s(&self) -> f64;
    /// The control period, s.
    fn dt_s(&self) -> f64;
    /// The ground now.
    fn ground(&self) -> Ground;
    /// Changes the ground from the next step on.
    fn set_ground(&mut self, ground: Ground);
    /// Steps whose command was refused (not finite, implausible).
    fn rejected_steps(&self) -> u64;
    /// One period with the stick at `stick` and the load torques `[R, L]`
    /// (N·m); the row of the period (the world's state, the daemon's reference).
    fn step(&mut self, stick: JoystickPosition, disturbance_nm: [f64; 2]) -> Row;
    /// A command for the emulated devices (a fault, the reset button).
    fn apply(&mut self, cmd: PlantCommand) -> Result<(), String> {
        Err(format!("{cmd:?} needs the live bus (epw-plant run --ui)"))
    }
    /// The daemon's supervisor state and fault, by name, if there is one.
    fn daemon_state(&self) -> Option<(&'static str, &'static str)> {
        None
    }
    /// The drive panel: the profile, the battery, the inhibit inputs and
    /// the fault history (the page's `drive` object), if there is a daemon.
    fn drive(&self) -> Option<Value> {
        None
    }
    /// The response figures per joystick move so far (the page's
    /// `responses` table), if the engine measures them.
    fn responses(&self) -> Option<Value> {
        None
    }
}

/// Makes an engine for a checked scenario and controller (in the paced
/// thread: the engine need not be `Send`).
pub type EngineFactory = Arc<dyn Fn(&Scenario, ControllerKind) -> Result<Box<dyn SimEngine>, String> + Send + Sync>;

/// A request to the paced thread and where its answer goes: `Ok` or why not.
pub type Request = (PlantCommand, SyncSender<Result<(), String>>);

/// The plot rate the pages get, samples per second of simulated time.
pub const PLOT_RATE_HZ: f64 = 100.0;
/// How often the pump sends to the pages, s.
pub const PUMP_PERIOD_S: f64 = 0.05;

/// An `f64` in an atomic, for figures the paced thread publishes.
#[derive(Debug, Default)]
pub struct AtomicF64(AtomicU64);

impl AtomicF64 {
    /// Stores `v`.
    pub fn set(&self, v: f64) {
        self.0.store(v.to_bits(), Ordering::Relaxed);
    }
    /// The value.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// Takes rows, keeps every one in the CSV, keeps one in `stride` for the
/// plots.
pub struct Decimator {
    stride: u64,
    seen: u64,
    cols: Vec<Vec<f64>>,
}

/// The plot columns, in the order the page reads them.
pub const PLOT_COLUMNS: [&str; 21] =
    ["t", "vR", "vL", "iR", "iL", "tqR", "tqL", "yrefR", "yrefL", "wR", "wL", "eR", "eL", "v", "phidot", "x", "y", "z", "hd", "dR", "dL"];

impl Decimator {
    /// One sample in `stride` control periods.
    pub fn new(stride: u64) -> Decimator {
        Decimator { stride: stride.max(1), seen: 0, cols: vec![Vec::with_capacity(64); PLOT_COLUMNS.len()] }
    }

    /// The stride for a control period and the plot rate.
    pub fn stride_for(dt_s: f64) -> u64 {
        ((1.0 / (dt_s * PLOT_RATE_HZ)).round() as u64).max(1)
    }

    /// Offers a row.
    pub fn push(&mut self, r: &Row) {
        let keep = self.seen.is_multiple_of(self.stride);
        self.seen += 1;
        if !keep {
            return;
        }
        let e = r.error_rad_s();
        let vals = [
            r.t_s,
            r.voltage_v[R],
            r.voltage_v[L],
            r.current_a[R],
            r.current_a[L],
            r.torque_nm[R],
            r.torque_nm[L],
            r.yref_rad_s[R],
            r.yref_rad_s[L],
            r.omega_rad_s[R],
            r.omega_rad_s[L],
            e[R],
            e[L],
            r.v_m_s,
            r.phidot_rad_s,
            r.pos_m[0],
            r.pos_m[1],
            r.pos_m[2],
            r.heading_rad,
            r.disturbance_nm[R],
            r.disturbance_nm[L],
        ];
        for (c, v) in self.cols.iter_mut().zip(vals) {
            c.push(v);
        }
    }

    /// Rows offered so far.
    pub fn seen(&self) -> u64 {
        self.seen
    }

    /// The samples kept since the last call, as a `data` message (NaN as
    /// null), or `None` when there are none.
    pub fn take_message(&mut self, run_id: u64) -> Option<String> {
        if self.cols[0].is_empty() {
            return None;
        }
        let mut s = String::with_capacity(64 + self.cols.len() * self.cols[0].len() * 10);
        let _ = write!(s, "{{\"type\":\"data\",\"run\":{run_id},\"cols\":{{");
        for (i, (name, c)) in PLOT_COLUMNS.iter().zip(&mut self.cols).enumerate() {
            let _ = write!(s, "{}\"{name}\":[", if i > 0 { "," } else { "" });
            for (j, v) in c.iter().enumerate() {
                if j > 0 {
                    s.push(',');
                }
                if v.is_finite() {
                    // Six significant figures: what a plot can show.
                    let _ = write!(s, "{}", format_sig(*v));
                } else {
                    s.push_str("null");
                }
            }
            s.push(']');
            c.clear();
        }
        s.push_str("}}");
        Some(s)
    }
}

fn format_sig(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let digits = (5 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

/// The most rows one CSV takes: a live recording left running stops
/// growing here (10 minutes at 1 kHz, about 110 MB), and says so.
pub const MAX_CSV_ROWS: u64 = 600_000;

/// A CSV of every row, written as they come, up to [`MAX_CSV_ROWS`].
pub struct CsvSink {
    out: BufWriter<std::fs::File>,
    /// Rows written.
    pub rows: u64,
    /// The first write error, if any (the run goes on; the page is told).
    pub error: Option<String>,
    cap_rows: u64,
}

impl CsvSink {
    /// Creates the file ([`super::create_private_file`]) and writes the
    /// header.
    pub fn create(path: &std::path::Path) -> std::io::Result<CsvSink> {
        CsvSink::with_cap(path, MAX_CSV_ROWS)
    }

    /// As [`CsvSink::create`], stopping at `cap_rows` rows.
    pub fn with_cap(path: &std::path::Path, cap_rows: u64) -> std::io::Result<CsvSink> {
        let mut out = BufWriter::new(super::create_private_file(path)?);
        writeln!(out, "{CSV_HEADER}")?;
        Ok(CsvSink { out, rows: 0, error: None, cap_rows })
    }

    /// Whether the file reached its cap.
    pub fn capped(&self) -> bool {
        self.rows >= self.cap_rows
    }

    /// Appends a row (none beyond the cap).
    pub fn write(&mut self, r: &Row) {
        if self.capped() {
            return;
        }
        if self.error.is_none() {
            match write_row(&mut self.out, r) {
                Ok(()) => self.rows += 1,
                Err(e) => self.error = Some(e.to_string()),
            }
        }
    }

    /// Flushes to the file.
    pub fn flush(&mut self) {
        if let Err(e) = self.out.flush()
            && self.error.is_none()
        {
            self.error = Some(e.to_string());
        }
    }
}

/// What a simulation thread shows of itself.
#[derive(Debug, Default)]
pub struct SimLive {
    /// The joystick now, x.
    pub stick_x: AtomicF64,
    /// The joystick now, y.
    pub stick_y: AtomicF64,
    /// The slope now, degrees.
    pub slope_deg: AtomicF64,
    /// Simulated time, s.
    pub t_s: AtomicF64,
    /// Commands accepted.
    pub accepted: AtomicU64,
    /// Commands refused.
    pub refused: AtomicU64,
    /// Steps the controller or plant refused as not finite.
    pub rejected_steps: AtomicU64,
    /// Times the thread waited for the pump (the pages' copy fell behind).
    pub waits: AtomicU64,
    /// The thread has ended.
    pub done: AtomicBool,
    /// It ended by Stop, not at the end of the time.
    pub stopped: AtomicBool,
    /// The daemon's state and fault names, if the engine has a daemon.
    pub daemon: Mutex<Option<(&'static str, &'static str)>>,
    /// The drive panel ([`SimEngine::drive`]).
    pub drive: Mutex<Option<Value>>,
    /// The response figures ([`SimEngine::responses`]).
    pub responses: Mutex<Option<Value>>,
}

impl SimLive {
    fn set_daemon(&self, state: &'static str, fault: &'static str) {
        if let Ok(mut d) = self.daemon.lock() {
            *d = Some((state, fault));
        }
    }

    fn daemon(&self) -> Option<(&'static str, &'static str)> {
        self.daemon.lock().ok().and_then(|d| *d)
    }
}

/// A simulation run in progress or finished.
pub struct SimRun {
    /// Increases with each run.
    pub id: u64,
    /// The checked form it was started from.
    pub checked: Checked,
    /// Ask it to stop.
    pub stop: Arc<AtomicBool>,
    /// Commands in.
    pub requests: Arc<ArrayQueue<Request>>,
    /// What it shows.
    pub live: Arc<SimLive>,
    /// The moves made, for the saved scenario.
    pub events: Arc<Mutex<Vec<TimelineEvent>>>,
    /// Every row.
    pub csv_path: PathBuf,
    /// The pump has written the last row.
    pub csv_complete: Arc<AtomicBool>,
}

const MAX_DISTURBANCES: usize = 16;

/// Applies a page command to the simulation, with the emulator's checks
/// ([`PlantCommand::check`], [`disturbance_start`]).
fn apply(
    cmd: PlantCommand,
    t_s: f64,
    stick: &mut JoystickPosition,
    stepper: &mut dyn SimEngine,
    dist: &mut [Option<Disturbance>; MAX_DISTURBANCES],
) -> Result<Option<TimelineEvent>, String> {
    cmd.check()?;
    match cmd {
        PlantCommand::Joystick { x, y } => {
            *stick = JoystickPosition { x, y };
            Ok(Some(TimelineEvent::Joystick { t_s, x, y }))
        }
        PlantCommand::Slope { deg, uphill_direction_deg } => {
            stepper.set_ground(Ground::from_degrees(deg, uphill_direction_deg));
            Ok(Some(TimelineEvent::Slope { t_s, deg }))
        }
        PlantCommand::Disturb { motor, torque_nm, duration_s, start_s } => {
            let m = motor;
            let start = disturbance_start(start_s, t_s)?;
            let slot = dist.iter_mut().find(|d| d.is_none_or(|d| d.end_s() <= t_s));
            let Some(slot) = slot else { return Err(format!("at most {MAX_DISTURBANCES} disturbances at once")) };
            *slot = Some(Disturbance { motor: m, torque_nm, start_s: start, duration_s });
            Ok(Some(TimelineEvent::Disturb { motor: m.index(), torque_nm, start_s: start, duration_s }))
        }
        PlantCommand::Clear => {
            *dist = [None; MAX_DISTURBANCES];
            Ok(None)
        }
        PlantCommand::Status => Err("status is sent to the page; nothing to do".into()),
        PlantCommand::JoystickScenario => Err("the simulation's joystick is the page's".into()),
        PlantCommand::ResetButton { .. }
        | PlantCommand::Fault { .. }
        | PlantCommand::Inhibit(_)
        | PlantCommand::ProfileButton { .. }
        | PlantCommand::AutonomyButton { .. }
        | PlantCommand::AttendantJoystick { .. }
        | PlantCommand::AttendantButton { .. }
        | PlantCommand::AttendantUnplug
        | PlantCommand::Switches { .. }
        | PlantCommand::SipPuff { .. }
        | PlantCommand::HeadArray { .. }
        | PlantCommand::StopSwitch { .. }
        | PlantCommand::InputUnplug
        | PlantCommand::SeatFit { .. }
        | PlantCommand::SeatControl { .. }
        | PlantCommand::Battery { .. } => stepper.apply(cmd).map(|()| None),
    }
}

/// Starts a simulation run: the paced stepping thread and its pump.
pub fn start_sim(
    id: u64,
    checked: Checked,
    csv_path: PathBuf,
    tx: broadcast::Sender<Arc<str>>,
    engine: EngineFactory,
) -> std::io::Result<SimRun> {
    let csv = CsvSink::create(&csv_path)?;
    let run = SimRun {
        id,
        checked,
        stop: Arc::new(AtomicBool::new(false)),
        requests: Arc::new(ArrayQueue::new(64)),
        live: Arc::new(SimLive::default()),
        events: Arc::new(Mutex::new(Vec::with_capacity(256))),
        csv_path,
        csv_complete: Arc::new(AtomicBool::new(false)),
    };
    run.live.slope_deg.set(run.checked.scenario.ground.slope_rad.to_degrees());
    let rows: Arc<ArrayQueue<Row>> = Arc::new(ArrayQueue::new(1 << 15));
    let sim = SimThread {
        scenario: run.checked.scenario.clone(),
        kind: run.checked.kind,
        speed: run.checked.speed,
        stop: run.stop.clone(),
        requests: run.requests.clone(),
        live: run.live.clone(),
        events: run.events.clone(),
        rows: rows.clone(),
    };
    std::thread::Builder::new().name("console-sim".into()).spawn(move || sim.run(engine))?;
    let pump = Pump {
        id,
        csv,
        tx,
        live: run.live.clone(),
        rows,
        complete: run.csv_complete.clone(),
        stride: Decimator::stride_for(run.checked.scenario.dt_s()),
        meta: json!({"controller": run.checked.kind.name(), "speed": run.checked.speed, "end_s": run.checked.scenario.duration_s}),
    };
    std::thread::Builder::new().name("console-pump".into()).spawn(move || pump.run())?;
    Ok(run)
}

/// The stepping thread: the page's commands, then 5 ms of simulated time
/// per wake, paced at `speed` times real time; what it shows into `live`.
struct SimThread {
    scenario: Scenario,
    kind: ControllerKind,
    speed: f64,
    stop: Arc<AtomicBool>,
    requests: Arc<ArrayQueue<Request>>,
    live: Arc<SimLive>,
    events: Arc<Mutex<Vec<TimelineEvent>>>,
    rows: Arc<ArrayQueue<Row>>,
}

impl SimThread {
    fn run(self, engine: EngineFactory) {
        let sc = &self.scenario;
        let mut stepper = match engine(sc, self.kind) {
            Ok(e) => e,
            Err(e) => {
                tracing::warn!(error = %e, "cannot start the simulation");
                self.live.stopped.store(true, Ordering::Release);
                self.live.done.store(true, Ordering::Release);
                return;
            }
        };
        let dt = stepper.dt_s();
        let total = (sc.duration_s / dt).round() as u64;
        let mut stick = JoystickPosition::CENTRE;
        let mut dist = [None; MAX_DISTURBANCES];
        let start = Instant::now();
        let batch = ((0.005 / dt).round() as u64).max(1); // 5 ms of simulated time per wake
        let mut n = 0u64;
        let mut next_responses_s = 0.5;
        while n < total && !self.stop.load(Ordering::Acquire) {
            self.take_requests(&mut *stepper, &mut stick, &mut dist);
            self.live.stick_x.set(stick.x);
            self.live.stick_y.set(stick.y);
            self.live.slope_deg.set(stepper.ground().slope_rad.to_degrees());
            for _ in 0..batch.min(total - n) {
                self.step_once(&mut *stepper, stick, &dist);
                n += 1;
            }
            // The response figures every half second of simulated time
            // and at the end (a pass over the rows so far).
            let with_responses = stepper.time_s() >= next_responses_s || n >= total;
            if with_responses {
                next_responses_s = stepper.time_s() + 0.5;
            }
            self.show(&*stepper, with_responses);
            let due = Duration::from_secs_f64(stepper.time_s() / self.speed);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        self.live.stopped.store(n < total, Ordering::Release);
        self.live.done.store(true, Ordering::Release);
    }

    /// The page's commands, each answered; the moves kept for the saved
    /// scenario.
    fn take_requests(&self, stepper: &mut dyn SimEngine, stick: &mut JoystickPosition, dist: &mut [Option<Disturbance>; MAX_DISTURBANCES]) {
        while let Some((cmd, reply)) = self.requests.pop() {
            let r = apply(cmd, stepper.time_s(), stick, stepper, dist);
            let r = r.map(|ev| {
                if let (Some(ev), Ok(mut e)) = (ev, self.events.lock()) {
                    e.push(ev);
                }
            });
            if r.is_ok() { &self.live.accepted } else { &self.live.refused }.fetch_add(1, Ordering::Relaxed);
            let _ = reply.try_send(r);
        }
    }

    /// One step; its row to the pump. Nothing is lost: a simulation can
    /// wait for the pump.
    fn step_once(&self, stepper: &mut dyn SimEngine, stick: JoystickPosition, dist: &[Option<Disturbance>; MAX_DISTURBANCES]) {
        let t = stepper.time_s();
        let d = epw_model::scenario::disturbance_sum(dist.iter().flatten(), t);
        let mut row = stepper.step(stick, d);
        while let Err(r) = self.rows.push(row) {
            row = r;
            self.live.waits.fetch_add(1, Ordering::Relaxed);
            if self.stop.load(Ordering::Acquire) {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// What the page shows of the engine now.
    fn show(&self, stepper: &dyn SimEngine, with_responses: bool) {
        let live = &self.live;
        live.t_s.set(stepper.time_s());
        live.rejected_steps.store(stepper.rejected_steps(), Ordering::Relaxed);
        if let Ok(mut d) = live.drive.lock() {
            *d = stepper.drive();
        }
        if with_responses && let Ok(mut r) = live.responses.lock() {
            *r = stepper.responses();
        }
        if let Some((st, f)) = stepper.daemon_state() {
            live.set_daemon(st, f);
        }
    }
}

/// The pump: every row to the CSV, one row in `stride` to the pages, and
/// the status frame, every `PUMP_PERIOD_S` until the run has ended and
/// its last row is written.
struct Pump {
    id: u64,
    csv: CsvSink,
    tx: broadcast::Sender<Arc<str>>,
    live: Arc<SimLive>,
    rows: Arc<ArrayQueue<Row>>,
    complete: Arc<AtomicBool>,
    stride: u64,
    meta: Value,
}

impl Pump {
    fn run(mut self) {
        let mut dec = Decimator::new(self.stride);
        let mut last: Option<Row> = None;
        loop {
            let done = self.live.done.load(Ordering::Acquire);
            while let Some(r) = self.rows.pop() {
                self.csv.write(&r);
                dec.push(&r);
                last = Some(r);
            }
            if let Some(m) = dec.take_message(self.id) {
                let _ = self.tx.send(m.into());
            }
            let finished = done && self.rows.is_empty();
            if finished {
                self.csv.flush();
                self.complete.store(true, Ordering::Release);
            }
            let _ = self.tx.send(self.status(finished, last).to_string().into());
            if finished {
                break;
            }
            std::thread::sleep(Duration::from_secs_f64(PUMP_PERIOD_S));
        }
    }

    /// The status frame the pages read.
    fn status(&self, finished: bool, last: Option<Row>) -> Value {
        let live = &self.live;
        let state = if !finished {
            "running"
        } else if live.stopped.load(Ordering::Acquire) {
            "stopped"
        } else {
            "finished"
        };
        let csv = &self.csv;
        json!({
            "type": "status",
            "mode": "sim",
            "run": {"id": self.id, "state": state, "t_s": live.t_s.get(), "rows": csv.rows, "csv_error": csv.error, "meta": self.meta},
            "joystick": [live.stick_x.get(), live.stick_y.get()],
            "slope_deg": live.slope_deg.get(),
            "daemon": live.daemon().map(|(st, f)| json!({"state": st, "fault": f})),
            "drive": live.drive.lock().ok().and_then(|d| d.clone()),
            "responses": live.responses.lock().ok().and_then(|d| d.clone()),
            "voltage_v": last.map(|r| r.voltage_v),
            "disturbance_nm": last.map(|r| r.disturbance_nm),
            "counters": {
                "commands_accepted": live.accepted.load(Ordering::Relaxed),
                "commands_refused": live.refused.load(Ordering::Relaxed),
                "rejected_steps": live.rejected_steps.load(Ordering::Relaxed),
                "sim_waits_for_pump": live.waits.load(Ordering::Relaxed),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_stops_growing_at_its_cap() {
        let dir = std::env::temp_dir().join(format!("epw-csv-cap-{}", std::process::id()));
        super::super::private_dir(&dir).unwrap();
        let path = dir.join("run.csv");
        let mut c = CsvSink::with_cap(&path, 100).unwrap();
        for k in 0..250 {
            c.write(&Row { t_s: k as f64 * 1e-3, ..Row::default() });
        }
        c.flush();
        assert!(c.capped() && c.rows == 100);
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 101, "the header and 100 rows");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_decimator_keeps_one_row_in_stride_and_writes_nan_as_null() {
        let mut d = Decimator::new(Decimator::stride_for(1e-3));
        for n in 0..25 {
            d.push(&Row { t_s: n as f64 * 1e-3, yref_rad_s: [f64::NAN, 1.0], ..Row::default() });
        }
        let m = d.take_message(7).unwrap();
        let v: serde_json::Value = serde_json::from_str(&m).unwrap();
        assert_eq!(v["run"], 7);
        assert_eq!(v["cols"]["t"], json!([0, 0.01, 0.02]));
        assert_eq!(v["cols"]["yrefR"], json!([null, null, null]));
        assert_eq!(v["cols"]["eL"], json!([1, 1, 1]));
        assert!(d.take_message(7).is_none());
        assert_eq!(format_sig(2.50001234), "2.50001");
        assert_eq!(format_sig(-0.000123456789), "-0.000123457");
        assert_eq!(format_sig(12345.678), "12345.7");
    }
}
