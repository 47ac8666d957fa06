//! The non-real-time side of epwd, on tokio: it starts the scan-cycle thread,
//! then logs its events, answers the status socket, talks to systemd
//! (READY, STATUS, WATCHDOG only while the cycle is alive and on time),
//! turns SIGTERM/SIGINT into a controlled stop and SIGHUP into a reload.
//! It shares nothing with the cycle but the lock-free structures of
//! [`crate::runner`].

pub mod blackbox;
pub mod config;
pub mod journal;
pub mod metrics;

use crate::runner::{self, CycleSnapshot, Event, Reload, RtShared};
use anyhow::{Context, Result};
use can_bus::Bus;
use can_proto::{FaultCode, SupervisorState};
pub use config::DaemonConfig;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::sync::mpsc;

/// Requests from outside the daemon (signals, tests).
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// SIGTERM/SIGINT: a controlled stop, the zero command, exit 0.
    Shutdown,
    /// SIGHUP: reload what is safe to change at standstill.
    Reload,
}

/// Sets up logging: journald under systemd (or when asked), stderr otherwise.
pub fn init_logging(mode: &str) {
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_env("EPWD_LOG").unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let journald = mode == "journald" || (mode == "auto" && std::env::var_os("JOURNAL_STREAM").is_some());
    // Fields under their own names (MESSAGE_ID, EPW_*), not F_-prefixed:
    // see [`journal`].
    if journald && let Ok(layer) = tracing_journald::layer().map(|l| l.with_field_prefix(None)) {
        let _ = tracing_subscriber::registry().with(filter).with(layer).try_init();
        return;
    }
    let _ = tracing_subscriber::registry()
        .with(filter)
        // A log line that cannot be written is dropped: tracing-subscriber's
        // default reports it with eprintln!, which panics when stderr itself
        // is the broken pipe (a journal stream that went away).
        .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_target(false).log_internal_errors(false))
        .try_init();
}

fn fault_names(counts: &[u32; epw_cycle::supervisor::FAULT_CODES]) -> serde_json::Map<String, serde_json::Value> {
    counts
        .iter()
        .enumerate()
        .filter(|(_, c)| **c > 0)
        .filter_map(|(i, c)| FaultCode::from_code(i as u8).map(|f| (f.name().to_string(), json!(c))))
        .collect()
}

/// The inhibit inputs set, comma separated (empty: none).
fn inhibit_names(i: &can_proto::InhibitFlags) -> String {
    i.names().collect::<Vec<_>>().join(",")
}

/// The status document `epwd status` prints; `profile_names` are the
/// configured profiles', in order.
pub fn status_json(s: &CycleSnapshot, realtime: &runner::RtReport, period_ms: f64, profile_names: &[String]) -> serde_json::Value {
    let num = |v: f64| if v.is_finite() { json!(v) } else { serde_json::Value::Null };
    json!({
        "state": s.state.name(),
        "fault": s.fault.name(),
        "profile": profile_names.get(s.profile).cloned().unwrap_or_else(|| format!("#{}", s.profile)),
        "profiles": profile_names,
        "inhibit": s.inhibit.names().collect::<Vec<_>>(),
        "battery": {
            "level": s.battery_level.name(),
            "voltage_v": num(s.battery_v),
            "filtered_voltage_v": num(s.battery_filtered_v),
            "speed_ratio": s.speed_fraction,
        },
        "uptime_s": s.t_s,
        "faults_raised": fault_names(&s.fault_counts),
        "counters": s.counters,
        "rejected_frames": s.counters.rejected(),
        "e2e_error_bucket": s.e2e_bucket,
        "cycle": {
            "period_ms": period_ms,
            "cycles": s.counters.cycles,
            "overruns": s.overruns,
            "overrun_streak": s.overrun_streak,
            "wakeup_latency_us": s.latency.summary(),
            "execution_time_us": s.exec.summary(),
        },
        "realtime": realtime,
        "command": { "voltage_v": s.voltage_v, "enable": s.enable },
        "wheel_speed_rad_s": s.omega_rad_s,
        "reference_rad_s": s.reference_rad_s,
        "events_dropped": s.events_dropped,
        "reload_pending": s.reload_pending,
    })
}

fn log_event(e: &Event) {
    match *e {
        Event::Transition { t_s: epw_t_s, transition: t } => {
            let (epw_from, epw_to, epw_cause) = (t.from.name(), t.to.name(), t.cause.name());
            if t.to == SupervisorState::Fault {
                let epw_fault_code = t.cause.code();
                tracing::error!(
                    message_id = journal::FAULT,
                    epw_t_s,
                    epw_from,
                    epw_to,
                    epw_cause,
                    epw_fault_code,
                    "supervisor: {epw_from} -> {epw_to} ({epw_cause})"
                );
            } else if t.cause != FaultCode::None {
                tracing::warn!(
                    message_id = journal::TRANSITION,
                    epw_t_s,
                    epw_from,
                    epw_to,
                    epw_cause,
                    "supervisor: {epw_from} -> {epw_to} ({epw_cause})"
                );
            } else {
                tracing::info!(
                    message_id = journal::TRANSITION,
                    epw_t_s,
                    epw_from,
                    epw_to,
                    epw_cause,
                    "supervisor: {epw_from} -> {epw_to}"
                );
            }
        }
        Event::Overrun { t_s: epw_t_s, exec_us: epw_exec_us } => {
            tracing::warn!(
                message_id = journal::OVERRUN,
                epw_t_s,
                epw_exec_us,
                "scan cycle overran its period ({epw_exec_us:.0} µs of work)"
            )
        }
        Event::ReloadApplied { t_s: epw_t_s, generation: epw_generation } => tracing::info!(
            message_id = journal::RELOAD_APPLIED,
            epw_t_s,
            epw_generation,
            "reload {epw_generation}: parameters applied at standstill"
        ),
    }
}

/// Moves the cycle's newest rows into the service's window.
fn drain_recent(shared: &RtShared, recent: &mut std::collections::VecDeque<runner::CycleTrace>) {
    while let Some(r) = shared.recent.pop() {
        if recent.len() >= blackbox::CYCLES_KEPT + 64 {
            recent.pop_front();
        }
        recent.push_back(r);
    }
}

/// The black-box record of a transition into Fault: the transition and the
/// cycles up to it (at most 200).
fn fault_record(
    e: &Event,
    recent: &std::collections::VecDeque<runner::CycleTrace>,
    s: &CycleSnapshot,
    profile_names: &[String],
) -> Option<blackbox::FaultRecord> {
    let Event::Transition { t_s, transition: t } = *e else { return None };
    if t.to != SupervisorState::Fault {
        return None;
    }
    let upto: Vec<&runner::CycleTrace> = recent.iter().filter(|r| r.t_s <= t_s + 1e-9).collect();
    let from = upto.len().saturating_sub(blackbox::CYCLES_KEPT);
    Some(blackbox::FaultRecord {
        time_unix_s: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0),
        t_s,
        from: t.from.name().into(),
        to: t.to.name().into(),
        cause: t.cause.name().into(),
        fault_code: t.cause.code(),
        cycles: upto[from..].iter().map(|r| blackbox::CycleSample::from(*r)).collect(),
        battery_v: s.battery_v.is_finite().then_some(s.battery_v),
        battery_level: s.battery_level.name().into(),
        profile: profile_names.get(s.profile).cloned().unwrap_or_else(|| format!("#{}", s.profile)),
        inhibit: s.inhibit.names().map(str::to_string).collect(),
    })
}

fn write_fault(path: &Path, record: &blackbox::FaultRecord, max_bytes: u64) {
    match blackbox::append(path, record, max_bytes) {
        Ok(0) => {}
        Ok(torn) => tracing::warn!("fault log {}: cut off a torn tail of {torn} bytes before appending", path.display()),
        Err(e) => tracing::error!("cannot write the fault log {}: {e:#}", path.display()),
    }
}

/// Binds the status socket with owner-only permissions.
/// One epwd per status socket: an exclusive `flock` on `<socket>.lock`,
/// taken before anything touches the bus and held for the process's life
/// (the kernel drops it when the process ends, however it ends). A second
/// instance is refused here, before its scan cycle sends a single command;
/// it used to remove the first one's live socket and drive beside it.
pub fn acquire_instance_lock(socket: &Path) -> Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::AsRawFd;
    if let Some(dir) = socket.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut name = socket.as_os_str().to_os_string();
    name.push(".lock");
    let path = std::path::PathBuf::from(name);
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .mode(0o600)
        .open(&path)
        .with_context(|| format!("cannot open the instance lock {}", path.display()))?;
    // SAFETY: flock on a descriptor we own.
    let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r != 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
            anyhow::bail!("another epwd is running on {} (it holds {}): refusing to drive beside it", socket.display(), path.display());
        }
        return Err(e).with_context(|| format!("cannot lock {}", path.display()));
    }
    Ok(f)
}

fn bind_status_socket(path: &Path) -> Result<tokio::net::UnixListener> {
    use std::os::unix::fs::PermissionsExt;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    if path.exists() {
        std::fs::remove_file(path).with_context(|| format!("cannot remove stale {}", path.display()))?;
    }
    let l = tokio::net::UnixListener::bind(path).with_context(|| format!("cannot bind status socket {}", path.display()))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))?;
    Ok(l)
}

/// Asks a running daemon over its status socket (`status`, `metrics`,
/// `reset`).
pub fn query(socket: &Path, command: &str) -> Result<serde_json::Value> {
    query_timeout(socket, command, Duration::from_secs(5))
}

/// As [`query`], waiting up to `timeout` for the reply (`reload` waits for
/// standstill).
pub fn query_timeout(socket: &Path, command: &str, timeout: Duration) -> Result<serde_json::Value> {
    use std::io::{BufRead, Write};
    let mut s = std::os::unix::net::UnixStream::connect(socket)
        .with_context(|| format!("cannot connect to {} (is epwd running?)", socket.display()))?;
    s.set_read_timeout(Some(timeout))?;
    s.write_all(command.as_bytes())?;
    s.write_all(b"\n")?;
    let mut line = String::new();
    std::io::BufReader::new(s).read_line(&mut line)?;
    serde_json::from_str(&line).with_context(|| format!("bad reply from epwd: {line:?}"))
}

/// Runs the daemon on `bus` until a shutdown request has brought the chair to
/// rest (or the supervisor gave up). `config_path` is re-read on reload.
pub async fn run<B: Bus + Send + 'static>(
    cfg: DaemonConfig,
    config_path: Option<PathBuf>,
    bus: B,
    requests: mpsc::Receiver<Request>,
) -> Result<()> {
    run_with_trace(cfg, config_path, bus, requests, None).await
}

/// As [`run`], also writing every cycle to `trace` as CSV.
pub async fn run_with_trace<B: Bus + Send + 'static>(
    cfg: DaemonConfig,
    config_path: Option<PathBuf>,
    bus: B,
    mut requests: mpsc::Receiver<Request>,
    trace: Option<PathBuf>,
) -> Result<()> {
    let _instance = acquire_instance_lock(&cfg.service.status_socket)?;
    let shared = RtShared::with_trace(1024, if trace.is_some() { 1 << 16 } else { 0 });
    let trace_writer = match &trace {
        Some(path) => {
            let file = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
            let (pop, done) = (shared.clone(), shared.clone());
            Some(epw_rt::spawn_writer(
                "epwd-trace",
                file,
                runner::CYCLE_TRACE_HEADER,
                move || pop.trace.as_ref().and_then(|q| q.pop()),
                move || done.exited.load(Ordering::Acquire) && done.trace.as_ref().is_none_or(|q| q.is_empty()),
                |w, r: &runner::CycleTrace| r.write_csv(w),
            )?)
        }
        None => None,
    };
    runner::install_panic_hook();
    let (snap_in, mut snap_out) = triple_buffer::triple_buffer(&CycleSnapshot::default());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<runner::RtReport>();
    let period_ns = (cfg.cycle.period_ms * 1e6).round() as i64;
    let rt_cfg = cfg.realtime;
    let cycle_cfg = cfg.cycle;
    let c = cfg.clone();
    let (_, names) = cfg.profile_set().map_err(|(k, why)| anyhow::anyhow!("`{k}`: {why}"))?;
    let mut profile_names = Arc::new(names);
    let shared_rt = shared.clone();
    let thread = std::thread::Builder::new()
        .name(runner::CYCLE_THREAD_NAME.into())
        .stack_size(1 << 20)
        .spawn(move || {
            let report = runner::setup_realtime(&rt_cfg);
            let refuse = rt_cfg.require_realtime && !report.refused.is_empty();
            let _ = ready_tx.send(report);
            if refuse {
                shared_rt.exited.store(true, Ordering::Release);
                return None;
            }
            let mut bus = bus;
            let mut snap_in = snap_in;
            let mut cycle = DaemonConfig { cycle: cycle_cfg, ..c }.scan_cycle();
            runner::run_loop_guarded(&mut cycle, &mut bus, &shared_rt, &mut snap_in, period_ns)
        })
        .context("cannot start the scan-cycle thread")?;

    let report = tokio::task::spawn_blocking(move || ready_rx.recv()).await?.context("the scan-cycle thread died during set-up")?;
    for epw_refused in &report.refused {
        tracing::warn!(message_id = journal::REALTIME_REFUSED, epw_refused = %epw_refused, "real-time set-up: {epw_refused}");
    }
    if cfg.realtime.require_realtime && !report.refused.is_empty() {
        let _ = thread.join();
        anyhow::bail!("require_realtime = true and the real-time set-up was refused: {}", report.refused.join("; "));
    }
    tracing::info!(
        message_id = journal::STARTED,
        epw_interface = %cfg.can.interface,
        epw_period_ms = cfg.cycle.period_ms,
        epw_fifo = report.fifo,
        epw_memory_locked = report.memory_locked,
        "epwd running on {} ({} ms cycle, SCHED_FIFO {}, memory locked {})",
        cfg.can.interface,
        cfg.cycle.period_ms,
        report.fifo,
        report.memory_locked
    );

    let listener = bind_status_socket(&cfg.service.status_socket)?;
    let mut watchdog_usec = 0u64;
    let watchdog = sd_notify::watchdog_enabled(false, &mut watchdog_usec);
    let watchdog_every = Duration::from_micros((watchdog_usec / 2).max(10_000));
    let mut watchdog_tick = tokio::time::interval(if watchdog { watchdog_every } else { Duration::from_secs(3600) });
    let mut poll = tokio::time::interval(Duration::from_millis(10));
    let mut ready_sent = false;
    let mut last_state = None;
    let mut last_drive: Option<(usize, can_proto::BatteryLevel, can_proto::InhibitFlags)> = None;
    let mut last_cycles = 0u64;
    let mut shutdown_deadline: Option<tokio::time::Instant> = None;
    let overrun_limit = cfg.supervisor.overrun_streak as u64;
    let period_ms = cfg.cycle.period_ms;
    let mut reload_cfg = cfg.clone();
    let textfile = cfg.service.metrics_textfile.clone();
    let mut metrics_tick = tokio::time::interval(Duration::from_secs_f64(cfg.service.metrics_interval_s.max(0.1)));
    // Reloads: numbered from 1; the socket's `reload` asks the loop for one
    // and waits on `applied` until the cycle has applied it at standstill.
    let mut reloads_requested = 0u64;
    let mut reloads_applied = 0u64;
    let (applied_tx, applied_rx) = tokio::sync::watch::channel(0u64);
    let (reload_tx, mut reload_rx) = mpsc::channel::<tokio::sync::oneshot::Sender<Result<u64, String>>>(4);
    // The black box: the last cycles, kept here off the real-time thread.
    let mut recent = std::collections::VecDeque::with_capacity(blackbox::CYCLES_KEPT + 64);
    let fault_log = cfg.service.fault_log.clone().filter(|p| !p.as_os_str().is_empty()).map(|p| (p, cfg.service.fault_log_max_bytes));
    loop {
        tokio::select! {
            _ = metrics_tick.tick(), if textfile.is_some() => {
                if let Some(p) = &textfile {
                    let s = *snap_out.read();
                    let text = metrics::openmetrics(&s, period_ms, &profile_names);
                    let p = p.clone();
                    // Off the runtime's threads: a slow disk must not hold the loop.
                    tokio::task::spawn_blocking(move || {
                        if let Err(e) = metrics::write_textfile(&p, &text) {
                            tracing::warn!("cannot write the metrics textfile {}: {e}", p.display());
                        }
                    });
                }
            }
            _ = poll.tick() => {
                drain_recent(&shared, &mut recent);
                while let Some(e) = shared.events.pop() {
                    log_event(&e);
                    if let Some((path, max)) = &fault_log
                        && let Some(record) = fault_record(&e, &recent, snap_out.read(), &profile_names)
                    {
                        let (path, max) = (path.clone(), *max);
                        // Off the runtime's threads: the write is fsynced.
                        tokio::task::spawn_blocking(move || write_fault(&path, &record, max));
                    }
                }
                let applied = shared.reload_applied.load(Ordering::Acquire);
                if applied > reloads_applied {
                    reloads_applied = applied;
                    applied_tx.send_replace(applied);
                    if applied == reloads_requested {
                        // The reload is over (RELOADING=1 ... READY=1).
                        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
                    }
                }
                let s = *snap_out.read();
                if !ready_sent && shared.cycles.load(Ordering::Acquire) >= 10 {
                    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
                    ready_sent = true;
                }
                if shared.cycles.load(Ordering::Acquire) >= 10 {
                    log_drive_changes(&s, &mut last_drive, &profile_names);
                }
                if last_state != Some((s.state, s.fault, s.inhibit)) {
                    last_state = Some((s.state, s.fault, s.inhibit));
                    let mut status = format!("{} ({})", s.state.name(), s.fault.name());
                    if s.inhibit.any() {
                        status.push_str(&format!(", inhibited by {}", inhibit_names(&s.inhibit)));
                    }
                    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Status(&status)]);
                }
                if shared.exited.load(Ordering::Acquire) {
                    break;
                }
                if let Some(d) = shutdown_deadline && tokio::time::Instant::now() > d {
                    tracing::error!("the scan cycle did not stop in time; exiting (the drives' watchdogs zero the motors)");
                    anyhow::bail!("shutdown timed out");
                }
            }
            _ = watchdog_tick.tick(), if watchdog => {
                let cycles = shared.cycles.load(Ordering::Acquire);
                let on_time = shared.overrun_streak.load(Ordering::Acquire) < overrun_limit;
                if cycles > last_cycles && on_time {
                    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
                }
                last_cycles = cycles;
            }
            req = requests.recv() => {
                match req {
                    Some(Request::Shutdown) | None => {
                        if shutdown_deadline.is_none() {
                            tracing::info!(message_id = journal::SHUTDOWN_REQUESTED, "shutdown requested: controlled stop");
                            let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
                            shared.shutdown.store(true, Ordering::Release);
                            shutdown_deadline = Some(tokio::time::Instant::now() + Duration::from_secs_f64(cfg.supervisor.stop_timeout_s + cfg.service.shutdown_grace_s));
                        }
                    }
                    Some(Request::Reload) => {
                        let _ = reload(&config_path, &mut reload_cfg, &shared, &mut reloads_requested);
                        if let Ok((_, names)) = reload_cfg.profile_set() {
                            profile_names = Arc::new(names);
                        }
                    }
                }
            }
            Some(reply) = reload_rx.recv() => {
                let _ = reply.send(reload(&config_path, &mut reload_cfg, &shared, &mut reloads_requested));
                if let Ok((_, names)) = reload_cfg.profile_set() {
                    profile_names = Arc::new(names);
                }
            }
            conn = listener.accept() => {
                if let Ok((stream, _)) = conn {
                    let s = *snap_out.read();
                    let shared = shared.clone();
                    let report = report.clone();
                    let reload_tx = reload_tx.clone();
                    let mut applied_rx = applied_rx.clone();
                    let reloads = json!({"requested": reloads_requested, "applied": reloads_applied});
                    // Pending from the service's own count, not the cycle's
                    // snapshot (published every 10 ms, so it may lag).
                    let reload_pending = reloads_requested > reloads_applied;
                    let names = profile_names.clone();
                    tokio::spawn(async move {
                        let (r, mut w) = stream.into_split();
                        let mut line = String::new();
                        let mut reader = BufReader::new(r);
                        let reply = match tokio::time::timeout(Duration::from_secs(2), reader.read_line(&mut line)).await {
                            Ok(Ok(_)) => match line.trim() {
                                "status" | "" => {
                                    let mut v = status_json(&s, &report, period_ms, &names);
                                    // The profile from the cycle's own atomic, not the
                                    // snapshot (up to 10 ms old): a `profile` that just
                                    // answered is what `status` says next.
                                    let p = shared.profile_active.load(Ordering::Acquire) as usize;
                                    v["profile"] = json!(names.get(p).cloned().unwrap_or_else(|| format!("#{p}")));
                                    v["reloads"] = reloads;
                                    v["reload_pending"] = json!(reload_pending);
                                    v
                                }
                                cmd if cmd == "reload" || cmd.starts_with("reload ") => {
                                    match cmd["reload".len()..].trim().parse::<f64>().ok().or(cmd.eq("reload").then_some(RELOAD_WAIT_S)) {
                                        Some(wait_s) if wait_s.is_finite() && wait_s >= 0.0 => {
                                            reload_and_wait(&reload_tx, &mut applied_rx, wait_s.min(3600.0)).await
                                        }
                                        _ => json!({"error": format!("bad reload command {cmd:?}: reload [seconds to wait, 0 to 3600]")}),
                                    }
                                }
                                "reset" => {
                                    shared.reset.store(true, Ordering::Release);
                                    json!({"reset": "requested", "state": s.state.name(), "fault": s.fault.name(),
                                           "note": "accepted only with the joystick at neutral and the cause gone"})
                                }
                                "metrics" => json!({"openmetrics": metrics::openmetrics(&s, period_ms, &names)}),
                                cmd if cmd == "profile" || cmd.starts_with("profile ") => {
                                    select_profile(&shared, &s, &names, cmd["profile".len()..].trim()).await
                                }
                                other => json!({"error": format!("unknown command {other:?}; use status, metrics, reset, profile NAME or reload [seconds]")}),
                            },
                            _ => json!({"error": "no command received"}),
                        };
                        let _ = w.write_all(format!("{reply}\n").as_bytes()).await;
                    });
                }
            }
        }
    }
    drain_recent(&shared, &mut recent);
    while let Some(e) = shared.events.pop() {
        log_event(&e);
        if let Some((path, max)) = &fault_log
            && let Some(record) = fault_record(&e, &recent, snap_out.read(), &profile_names)
        {
            write_fault(path, &record, *max);
        }
    }
    let panic = match thread.join() {
        Ok(p) => p,
        Err(_) => Some("the scan-cycle thread died outside its guard".into()),
    };
    if let Some(w) = trace_writer {
        match w.join() {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => tracing::error!("writing the trace: {e}"),
            Err(_) => tracing::error!("the trace writer panicked"),
        }
        let dropped = shared.trace_dropped.load(Ordering::Relaxed);
        if dropped > 0 {
            tracing::warn!("{dropped} trace rows dropped (the writer fell behind)");
        }
    }
    let _ = std::fs::remove_file(&cfg.service.status_socket);
    let s = *snap_out.read();
    if let Some(msg) = panic {
        let bt = runner::take_cycle_panic_backtrace().map(|b| b.to_string()).unwrap_or_default();
        tracing::error!(
            message_id = journal::CYCLE_PANIC,
            epw_cycles = s.counters.cycles,
            epw_panic = %msg,
            "the scan cycle panicked ({msg}); the zero command with Enable off was sent\n{bt}"
        );
        anyhow::bail!("the scan cycle panicked: {msg}");
    }
    tracing::info!(
        message_id = journal::STOPPED,
        epw_state = s.state.name(),
        epw_cycles = s.counters.cycles,
        epw_overruns = s.overruns,
        "epwd stopped in {} after {} cycles",
        s.state.name(),
        s.counters.cycles
    );
    Ok(())
}

/// Journal entries when the active profile, the battery's level or the
/// inhibit inputs change (the first call only remembers them).
fn log_drive_changes(s: &CycleSnapshot, last: &mut Option<(usize, can_proto::BatteryLevel, can_proto::InhibitFlags)>, names: &[String]) {
    let now = (s.profile, s.battery_level, s.inhibit);
    let Some(before) = last.replace(now) else { return };
    if before.0 != now.0 {
        let epw_profile = names.get(now.0).map(String::as_str).unwrap_or("?");
        let epw_number = now.0 as u64;
        tracing::info!(message_id = journal::PROFILE, epw_profile, epw_number, "drive profile {epw_profile} (#{epw_number})");
    }
    if before.1 != now.1 {
        let (epw_level, epw_battery_v, epw_speed_ratio) = (now.1.name(), s.battery_filtered_v, s.speed_fraction);
        let msg = format!("battery {epw_level}: {epw_battery_v:.2} V, speeds at {:.0} %", 100.0 * epw_speed_ratio);
        match now.1 {
            can_proto::BatteryLevel::Low | can_proto::BatteryLevel::Critical => {
                tracing::warn!(message_id = journal::BATTERY, epw_level, epw_battery_v, epw_speed_ratio, "{msg}")
            }
            _ => tracing::info!(message_id = journal::BATTERY, epw_level, epw_battery_v, epw_speed_ratio, "{msg}"),
        }
    }
    if before.2 != now.2 {
        let epw_inhibit = inhibit_names(&now.2);
        if epw_inhibit.is_empty() {
            tracing::info!(message_id = journal::INHIBIT, epw_inhibit, "drive inhibit cleared");
        } else {
            tracing::warn!(message_id = journal::INHIBIT, epw_inhibit, "drive inhibited: {epw_inhibit}");
        }
    }
}

/// The socket's `profile NAME`: refused at once unless the chair is at
/// standstill; else asks the loop and waits (up to 1 s) until the cycle has
/// applied it or refused it.
async fn select_profile(shared: &RtShared, s: &CycleSnapshot, names: &[String], name: &str) -> serde_json::Value {
    let Some(i) = names.iter().position(|n| n == name) else {
        return json!({"error": format!("no profile {name:?}; the profiles are {}", names.join(", "))});
    };
    let standstill = epw_cycle::supervisor::holds_still(s.state) && s.reference_rad_s == [0.0; 2];
    if !standstill {
        return json!({"error": format!("the profile changes only at standstill (the chair is {})", s.state.name()), "profile": names.get(s.profile)});
    }
    let refused_before = shared.profile_refused.load(Ordering::Acquire);
    shared.profile_request.store(i as u64 + 1, Ordering::Release);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(1);
    while tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
        if shared.profile_refused.load(Ordering::Acquire) > refused_before {
            return json!({"error": "the chair moved before the profile could change: only at standstill"});
        }
        if shared.profile_active.load(Ordering::Acquire) == i as u64 && shared.profile_request.load(Ordering::Acquire) == 0 {
            return json!({"profile": name, "number": i});
        }
    }
    json!({"error": "the scan cycle did not answer within 1 s"})
}

/// How long the socket's `reload` waits for standstill unless told.
pub const RELOAD_WAIT_S: f64 = 60.0;

/// The socket's `reload`: asks the loop for a reload, then waits up to
/// `wait_s` for the cycle to apply it at standstill.
async fn reload_and_wait(
    reload_tx: &mpsc::Sender<tokio::sync::oneshot::Sender<Result<u64, String>>>,
    applied: &mut tokio::sync::watch::Receiver<u64>,
    wait_s: f64,
) -> serde_json::Value {
    let (tx, rx) = tokio::sync::oneshot::channel();
    if reload_tx.send(tx).await.is_err() {
        return json!({"reload": "refused", "error": "epwd is stopping"});
    }
    let generation = match rx.await {
        Ok(Ok(g)) => g,
        Ok(Err(e)) => return json!({"reload": "refused", "error": e}),
        Err(_) => return json!({"reload": "refused", "error": "epwd is stopping"}),
    };
    match tokio::time::timeout(Duration::from_secs_f64(wait_s), applied.wait_for(|a| *a >= generation)).await {
        Ok(Ok(_)) => json!({"reload": "applied", "generation": generation}),
        _ => json!({"reload": "pending", "generation": generation,
                    "note": "not yet applied: it applies at the next standstill"}),
    }
}

/// SIGHUP or the socket's `reload`: re-read the file; hand what is safe at
/// standstill to the cycle and report what needs a restart. Tells systemd
/// `RELOADING=1` (the loop sends `READY=1` once the cycle has applied it, or
/// here when it is refused), so `Type=notify-reload` works where systemd
/// has it (253 and later). Returns the reload's generation, or why it was
/// refused.
fn reload(path: &Option<PathBuf>, current: &mut DaemonConfig, shared: &Arc<RtShared>, requested: &mut u64) -> Result<u64, String> {
    let _ = sd_notify::notify(
        false,
        &[
            sd_notify::NotifyState::Reloading,
            sd_notify::NotifyState::monotonic_usec_now().unwrap_or(sd_notify::NotifyState::MonotonicUsec(0)),
        ],
    );
    let refuse = |why: String| {
        tracing::error!(message_id = journal::RELOAD_REFUSED, epw_error = %why, "reload refused, keeping the running configuration: {why}");
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
        Err(why)
    };
    let Some(p) = path else {
        return refuse("no configuration file to re-read".into());
    };
    let new = match DaemonConfig::load(Some(p)) {
        Ok(c) => c,
        Err(e) => return refuse(format!("{e:#}")),
    };
    let mut not_applied = Vec::new();
    if new.can != current.can {
        not_applied.push("can.*");
    }
    let mut cyc_new = new.cycle;
    cyc_new.controller = current.cycle.controller;
    if cyc_new != current.cycle {
        not_applied.push("cycle.* (except controller)");
    }
    if new.realtime != current.realtime {
        not_applied.push("realtime.*");
    }
    if new.service != current.service {
        not_applied.push("service.*");
    }
    let generation = *requested + 1;
    if let Err((k, why)) = new.profile_set() {
        return refuse(format!("`{k}`: {why}"));
    }
    let r = Reload { setup: new.cycle_setup(), generation };
    if shared.reloads.push(r).is_err() {
        return refuse("too many reloads pending; try again".into());
    }
    *requested = generation;
    let epw_not_applied = not_applied.join(", ");
    tracing::info!(
        message_id = journal::RELOAD_REQUESTED,
        epw_generation = generation,
        epw_not_applied,
        "reload {generation}: params, shaping, clf, supervisor and cycle.controller will apply at the next standstill"
    );
    if !not_applied.is_empty() {
        tracing::warn!("reload {generation}: not applied (restart needed): {epw_not_applied}");
    }
    current.params = new.params;
    current.shaping = new.shaping;
    current.profiles = new.profiles;
    current.battery = new.battery;
    current.clf = new.clf;
    current.supervisor = new.supervisor;
    current.cycle.controller = new.cycle.controller;
    Ok(generation)
}
