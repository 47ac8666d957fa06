//! `epw-plant`: the emulated wheelchair on a CAN interface. A thin main over
//! the library: parse flags, open the bus, pace [`Emulator::step`] on
//! absolute deadlines, serve the control socket, write the trace.

use anyhow::{Context, Result, bail};
use can_bus::{SocketCanBus, SocketOptions};
use can_proto::busload;
use clap::Parser;
use crossbeam_queue::ArrayQueue;
use epw_console::live::{LiveLink, LiveRequest, LiveSnapshot, LiveTaps};
use epw_model::scenario::{Scenario, ScenarioError};
use epw_model::trace::{CSV_HEADER, Row, write_row};
use epw_model::{Ground, Params};
use epw_plant::{Emulator, PlantCommand, PlantConfig};
use epw_tools::args::plant::{Cli, Cmd};
use std::io::{BufRead, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

/// The nodes the emulator plays (the seat module's SeatCommand is heard
/// once one is fitted: `seat_fit`, or a scenario's `[seat]`).
const EMULATED: [can_proto::defs::Node; 6] = [
    can_proto::defs::Node::DriveR,
    can_proto::defs::Node::DriveL,
    can_proto::defs::Node::Joystick,
    can_proto::defs::Node::Inclinometer,
    can_proto::defs::Node::Plant,
    can_proto::defs::Node::Seat,
];

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // A log line that cannot be written is dropped (the default reports it
    // with eprintln!, which panics when stderr is a closed pipe).
    tracing_subscriber::fmt().with_writer(std::io::stderr).with_target(false).log_internal_errors(false).init();
    match cli.command {
        Cmd::Ctl { socket, json } => match ctl(&socket, &json) {
            Ok(reply) => {
                println!("{reply}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        },
        Cmd::Run { interface, config, scenario, trace, control_socket, exit_at_end, free_run, duration_s, ui, ui_data_dir, ui_cpu } => {
            let setup = match load(config.as_deref(), scenario.as_deref()) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let ui = ui.map(|addr| (addr, ui_data_dir.unwrap_or_else(epw_console::default_data_dir), ui_cpu));
            match run(setup, RunArgs { interface, trace, control: control_socket, exit_at_end, free_run, duration_s, ui }) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

/// Starts the live console on its own threads, all of them on `cpu` when
/// given (keep them off the real-time loop's CPU).
fn start_live_console(
    addr: SocketAddr,
    data_dir: PathBuf,
    interface: &str,
    taps: LiveTaps,
    period_s: f64,
    cpu: Option<usize>,
) -> Result<std::thread::JoinHandle<()>> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<()>>(1);
    let interface = interface.to_string();
    let handle = std::thread::Builder::new().name("console".into()).spawn(move || {
        // Everything the console starts is created from this thread, so it
        // inherits this thread's CPU.
        let setup = (|| -> Result<_> {
            if let Some(c) = cpu {
                epw_rt::pin_to_cpu(c).map_err(|e| anyhow::anyhow!("cannot pin the console: {e}"))?;
            }
            let rt = epw_console::runtime()?;
            let listener = rt.block_on(epw_console::bind_console(addr))?;
            let tx = epw_console::channel();
            let link = LiveLink::start(taps, &interface, period_s, data_dir.clone(), tx.clone())
                .with_context(|| format!("cannot start the live console on {interface}"))?;
            let console = epw_console::Console::new(epw_console::Mode::Live(link), data_dir.clone(), tx)?;
            tracing::info!(data_dir = %data_dir.display(), cpu = ?cpu, "simulator console (live)");
            Ok((rt, listener, console))
        })();
        let (rt, listener, console) = match setup {
            Ok(x) => {
                let _ = ready_tx.send(Ok(()));
                x
            }
            Err(e) => {
                let _ = ready_tx.send(Err(e));
                return;
            }
        };
        let shutdown = async {
            while !STOP.load(Ordering::Acquire) {
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            }
        };
        if let Err(e) = rt.block_on(epw_console::serve(listener, console, shutdown)) {
            tracing::error!("the console server failed: {e}");
        }
    })?;
    ready_rx.recv().map_err(|_| anyhow::anyhow!("the console thread ended while starting"))??;
    Ok(handle)
}

struct Setup {
    cfg: PlantConfig,
    scenario: Option<Scenario>,
    faults: Vec<epw_plant::Fault>,
    /// The emulated chair (the world).
    params: Params,
    /// The scenario's `[input]`: an alternative module plays its timeline.
    input: Option<epw_plant::scenario::InputPlay>,
    /// The scenario's `[seat]`: the seat module fitted, its control played.
    seat: Option<epw_plant::scenario::SeatPlay>,
}

fn read(path: &Path) -> Result<String, ScenarioError> {
    std::fs::read_to_string(path).map_err(|e| ScenarioError {
        file: Some(path.into()),
        key: String::new(),
        reason: format!("cannot read: {e}"),
    })
}

fn load(config: Option<&Path>, scenario: Option<&Path>) -> Result<Setup, ScenarioError> {
    let (mut cfg, world) = match config {
        Some(p) => PlantConfig::parse_file(&read(p)?).map_err(|e| ScenarioError { file: Some(p.into()), ..e })?,
        None => (PlantConfig::default(), toml::Table::new()),
    };
    let in_config = |e: ScenarioError| ScenarioError { file: config.map(Into::into), ..e };
    let (scenario, faults, params, input, seat) = match scenario {
        Some(p) => {
            let in_file = |e: ScenarioError| ScenarioError { file: Some(p.into()), ..e };
            let epw_plant::Scenario { base: mut s, plant, faults, input, seat, .. } =
                epw_plant::Scenario::parse(&read(p)?).map_err(in_file)?;
            // The scenario's world, then the config's [plant] over it.
            cfg = cfg.with_overrides(&plant).map_err(in_file)?;
            s.world = epw_model::scenario::world_params(&s.world, &world).map_err(in_config)?.0;
            let params = s.world;
            (Some(s), faults, params, input, seat)
        }
        None => {
            (None, Vec::new(), epw_model::scenario::world_params(&epw_model::Params::default(), &world).map_err(in_config)?.0, None, None)
        }
    };
    Ok(Setup { cfg, scenario, faults, params, input, seat })
}

fn ctl(socket: &Path, json: &str) -> Result<String> {
    let mut s = std::os::unix::net::UnixStream::connect(socket).with_context(|| format!("cannot connect to {}", socket.display()))?;
    s.write_all(json.trim().as_bytes())?;
    s.write_all(b"\n")?;
    let mut line = String::new();
    std::io::BufReader::new(s).read_line(&mut line)?;
    Ok(line.trim().to_string())
}

fn serve_control(path: PathBuf, requests: Arc<ArrayQueue<LiveRequest>>) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    if path.exists() {
        std::fs::remove_file(&path)?;
    }
    let listener = std::os::unix::net::UnixListener::bind(&path).with_context(|| format!("cannot bind {}", path.display()))?;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))?;
    std::thread::Builder::new().name("plant-control".into()).spawn(move || {
        for conn in listener.incoming().flatten() {
            let requests = requests.clone();
            std::thread::spawn(move || {
                let Ok(read_half) = conn.try_clone() else { return };
                let mut w = conn;
                for line in std::io::BufReader::new(read_half).lines() {
                    let Ok(line) = line else { break };
                    if line.trim().is_empty() {
                        continue;
                    }
                    let reply = match serde_json::from_str::<PlantCommand>(&line) {
                        Ok(cmd) => {
                            let (tx, rx) = std::sync::mpsc::sync_channel(1);
                            if requests.push((cmd, tx)).is_err() {
                                serde_json::json!({"ok": false, "error": "busy: too many commands pending"}).to_string()
                            } else {
                                rx.recv_timeout(std::time::Duration::from_secs(2))
                                    .unwrap_or_else(|_| "{\"ok\":false,\"error\":\"no answer\"}".into())
                            }
                        }
                        Err(e) => serde_json::json!({"ok": false, "error": format!("bad command: {e}")}).to_string(),
                    };
                    if writeln!(w, "{reply}").is_err() {
                        break;
                    }
                }
            });
        }
    })?;
    Ok(())
}

/// How `run` runs, from its flags.
struct RunArgs {
    interface: String,
    trace: Option<PathBuf>,
    control: Option<PathBuf>,
    exit_at_end: bool,
    free_run: bool,
    duration_s: Option<f64>,
    ui: Option<(SocketAddr, PathBuf, Option<usize>)>,
}

/// The emulator's process: the bus, the control socket, the live console
/// and the trace around the paced loop; a report on stdout at the end.
fn run(setup: Setup, a: RunArgs) -> Result<()> {
    let Setup { cfg, scenario, faults, params, input, seat } = setup;
    let end_s = a.duration_s.or(if a.exit_at_end { scenario.as_ref().map(|s| s.duration_s) } else { None });
    let mut bus = open_bus(&a.interface, &cfg, a.free_run)?;
    let mut emu = Emulator::new(cfg, params, Ground::FLAT, scenario, faults);
    if let Some(i) = input {
        emu.play_input(i);
    }
    if let Some(p) = seat {
        emu.play_seat(p);
    }
    install_stop_signals();
    let requests = Arc::new(ArrayQueue::new(64));
    if let Some(p) = &a.control {
        serve_control(p.clone(), requests.clone())?;
    }
    let taps = a.ui.as_ref().map(|_| LiveTaps::new(requests.clone()));
    let console = match (a.ui, &taps) {
        (Some((addr, dir, cpu)), Some(t)) => {
            Some(start_live_console(addr, dir, &a.interface, t.clone(), emu.config().period_ms * 1e-3, cpu)?)
        }
        _ => None,
    };
    let trace = TraceSink::start(a.trace)?;
    if !a.free_run {
        // Real-time priority where permitted.
        if let Err(e) = epw_rt::set_fifo(70) {
            tracing::warn!("SCHED_FIFO refused ({e}); running with the normal scheduler");
        }
    }
    let mut pace = Pace::new(emu.config().period_ms, a.free_run);
    let mut publish_countdown = 0u32;
    tracing::info!(interface = a.interface, period_ms = emu.config().period_ms, pace = bus.paces(), "epw-plant running");
    while !STOP.load(Ordering::Acquire) {
        if end_s.is_some_and(|e| emu.time_s() >= e - 1e-9) {
            break;
        }
        let t0 = pace.wait();
        answer_requests(&mut emu, &requests);
        let n = pace.periods_due(t0);
        emu.step_periods(&mut bus, n, &mut |row| {
            trace.push(row);
            if let Some(t) = &taps {
                t.push_row(row);
            }
        });
        if let Some(t) = &taps {
            publish_countdown = publish_countdown.saturating_sub(n);
            if publish_countdown == 0 {
                publish_countdown = 20;
                let status = emu.status();
                t.publish(LiveSnapshot { status, daemon: emu.daemon_status(), bus_bits: bus.bits(), wall_s: pace.elapsed_s() });
            }
        }
        pace.advance(t0, n);
    }
    let wall_s = pace.elapsed_s();
    STOP.store(true, Ordering::Release);
    if let Some(c) = console {
        let _ = c.join();
    }
    let dropped = trace.dropped();
    let written = trace.finish()?;
    if let Some(p) = &a.control {
        let _ = std::fs::remove_file(p);
    }
    report(&emu, &bus, &mut pace, wall_s, written, dropped);
    if dropped > 0 {
        bail!("{dropped} trace rows were dropped (the writer fell behind)");
    }
    Ok(())
}

/// The CAN interface, receiving what the devices played consume, paced as
/// a 1 Mbit/s wire unless the config or `--free-run` says not.
fn open_bus(interface: &str, cfg: &PlantConfig, free_run: bool) -> Result<can_bus::PacedBus<SocketCanBus>> {
    let socket = SocketCanBus::open(
        interface,
        &SocketOptions {
            // What the table says the devices it plays consume, and, where
            // they are CiA 402 drives, what the CANopen master sends them.
            receive_ids: {
                let mut ids: Vec<u16> = can_proto::defs::consumed_by(&EMULATED).map(|m| m.id).collect();
                if cfg.drives == epw_plant::DriveProtocol::Cia402 {
                    ids.extend(can_proto::canopen::epw402::drives_receive());
                }
                ids
            },
            error_frames: true,
        },
    )
    .with_context(|| format!("cannot open CAN interface {interface}"))?;
    Ok(can_bus::PacedBus::new(socket, cfg.pace_bus && !free_run))
}

/// SIGTERM and SIGINT end the loop at its next period.
fn install_stop_signals() {
    // SAFETY: installing an async-signal-safe handler (an atomic store).
    unsafe {
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
    }
}

/// The commands waiting from the control socket and the console, each
/// answered with the emulator's state after it.
fn answer_requests(emu: &mut Emulator, requests: &ArrayQueue<LiveRequest>) {
    while let Some((cmd, reply)) = requests.pop() {
        let r = emu.apply(cmd);
        let msg = match r {
            Ok(()) => serde_json::json!({"ok": true, "status": emu.status()}),
            Err(e) => serde_json::json!({"ok": false, "error": e, "status": emu.status()}),
        };
        let _ = reply.try_send(msg.to_string());
    }
}

/// The trace: rows through a bounded queue to a writer thread (a full
/// queue drops the row and counts it: the loop never waits on a disk).
struct TraceSink {
    writer: Option<std::thread::JoinHandle<std::io::Result<u64>>>,
    rows: Arc<ArrayQueue<Row>>,
    dropped: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
}

impl TraceSink {
    fn start(path: Option<PathBuf>) -> Result<TraceSink> {
        let rows: Arc<ArrayQueue<Row>> = Arc::new(ArrayQueue::new(1 << 16));
        let done = Arc::new(AtomicBool::new(false));
        let writer = match path {
            Some(path) => {
                let file = std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?;
                Some(epw_rt::spawn_queue_writer("epw-plant-trace", file, CSV_HEADER, rows.clone(), done.clone(), |w, r: &Row| {
                    write_row(w, r)
                })?)
            }
            None => None,
        };
        Ok(TraceSink { writer, rows, dropped: Arc::new(AtomicU64::new(0)), done })
    }

    fn push(&self, row: Row) {
        if self.writer.is_some() && self.rows.push(row).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Lets the writer empty the queue; the rows written.
    fn finish(self) -> Result<Option<u64>> {
        self.done.store(true, Ordering::Release);
        match self.writer {
            Some(w) => Ok(Some(w.join().map_err(|_| anyhow::anyhow!("trace writer panicked"))?.context("writing the trace")?)),
            None => Ok(None),
        }
    }
}

/// The loop's pace: on the wall clock's grid, a fifth of a period after
/// epwd's cycle (phase 0), so the drives' frames reach epwd mid-period,
/// never while its cycle is reading or computing (epw_rt::Grid); or as
/// fast as it goes (`--free-run`). Counts late wakes and each period's work.
struct Pace {
    free_run: bool,
    period_ns: i64,
    grid: epw_rt::Grid,
    start_ns: i64,
    deadline_ns: i64,
    late: u64,
    work_us: Vec<f64>,
}

impl Pace {
    fn new(period_ms: f64, free_run: bool) -> Pace {
        let period_ns = (period_ms * 1e6).round() as i64;
        let grid = epw_rt::Grid::new(period_ns, period_ns / 5);
        let start_ns = grid.deadline_ns();
        Pace { free_run, period_ns, grid, start_ns, deadline_ns: start_ns, late: 0, work_us: Vec::with_capacity(1 << 20) }
    }

    /// Sleeps to the next deadline (not when free-running); the time woken.
    fn wait(&self) -> i64 {
        if !self.free_run {
            epw_rt::sleep_until_ns(self.deadline_ns);
        }
        epw_rt::monotonic_ns()
    }

    /// Woken late? The chassis moves through every period that passed (the
    /// chair does not stop because a computer was late), up to 50.
    fn periods_due(&mut self, t0: i64) -> u32 {
        let n = if self.free_run { 1 } else { 1 + ((t0 - self.deadline_ns).max(0) / self.period_ns).min(50) as u32 };
        if n > 1 {
            self.late += 1;
        }
        n
    }

    /// Records the period's work and moves the deadline on by `n` periods;
    /// a stall beyond 50 periods starts the schedule again from now.
    fn advance(&mut self, t0: i64, n: u32) {
        let t1 = epw_rt::monotonic_ns();
        if self.work_us.len() < self.work_us.capacity() {
            self.work_us.push((t1 - t0) as f64 * 1e-3);
        }
        let p = self.period_ns;
        if self.free_run {
            self.deadline_ns += n as i64 * p;
        } else if t1 - (self.grid.deadline_ns() + n as i64 * p) > 50 * p {
            self.grid = epw_rt::Grid::new(p, p / 5);
            self.deadline_ns = self.grid.deadline_ns();
        } else {
            self.grid.advance(n as i64);
            self.deadline_ns = self.grid.deadline_ns();
        }
    }

    /// Wall time since the loop's first deadline, s.
    fn elapsed_s(&self) -> f64 {
        (epw_rt::monotonic_ns() - self.start_ns) as f64 * 1e-9
    }
}

/// The run's figures, one JSON line on stdout.
fn report(emu: &Emulator, bus: &can_bus::PacedBus<SocketCanBus>, pace: &mut Pace, wall_s: f64, written: Option<u64>, dropped: u64) {
    let work_us = &mut pace.work_us;
    work_us.sort_by(f64::total_cmp);
    let q = |f: f64| work_us.get(((work_us.len() as f64 - 1.0) * f) as usize).copied().unwrap_or(0.0);
    let report = serde_json::json!({
        "emulated_s": emu.time_s(),
        "wall_s": wall_s,
        "times_real_time": emu.time_s() / wall_s.max(1e-9),
        "work_per_period_us": {"p50": q(0.5), "p99": q(0.99), "max": q(1.0)},
        "late_periods": pace.late,
        "bus_load_measured": bus.bits() as f64 / wall_s.max(1e-9) / busload::BITRATE_BPS,
        "counters": emu.counters(),
        "trace_rows": written,
        "trace_rows_dropped": dropped,
    });
    println!("{report}");
}
