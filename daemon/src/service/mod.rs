//! The non-real-time side of epwd, on tokio: it starts the scan-cycle
//! thread, then logs its events, answers the status socket, talks to
//! systemd (READY, STATUS, WATCHDOG only while the cycle is alive and on
//! time), turns SIGTERM/SIGINT into a controlled stop and SIGHUP into a
//! reload. It shares nothing with the cycle but the lock-free structures of
//! [`crate::runner`]. One module per concern:
//!
//! - [`cycle_thread`]: the scan cycle's thread and the trace writer;
//! - [`status`]: the status socket (a parsed command, one handler each) and
//!   its client; [`access`]: who may ask it what (the caller's credentials);
//! - [`notify`]: what systemd is told;
//! - [`events`]: the cycle's events into the journal and the black box;
//! - [`reload`]: the reload handshake;
//! - [`config`], [`journal`], [`metrics`], [`blackbox`], [`instance`].

pub mod access;
pub mod blackbox;
pub mod config;
pub mod cycle_thread;
pub mod events;
pub mod instance;
pub mod journal;
pub mod metrics;
pub mod notify;
pub mod reload;
pub mod status;

use crate::runner::{CycleSnapshot, RtShared};
use anyhow::{Context, Result};
use can_bus::Bus;
pub use config::DaemonConfig;
use cycle_thread::CycleThread;
use events::FaultSink;
pub use instance::acquire_instance_lock;
use reload::Reloads;
pub use status::{RELOAD_WAIT_S, StatusCommand, query, query_timeout, status_json};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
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

/// As [`run`], also writing every cycle to `trace` as CSV: start the cycle,
/// say so, serve until it has exited, then write what is left and say how
/// it ended.
pub async fn run_with_trace<B: Bus + Send + 'static>(
    cfg: DaemonConfig,
    config_path: Option<PathBuf>,
    bus: B,
    requests: mpsc::Receiver<Request>,
    trace: Option<PathBuf>,
) -> Result<()> {
    let _instance = acquire_instance_lock(&cfg.service.status_socket)?;
    let shared = RtShared::with_trace(1024, if trace.is_some() { 1 << 16 } else { 0 });
    let (_, names) = cfg.profile_set().map_err(|e| anyhow::anyhow!("{e}"))?;
    let (snap_in, snap_out) = triple_buffer::triple_buffer(&CycleSnapshot::default());
    let (cycle, ready_rx) = CycleThread::start(&cfg, bus, &shared, snap_in, trace.as_deref())?;
    let realtime = tokio::task::spawn_blocking(move || ready_rx.recv()).await?.context("the scan-cycle thread died during set-up")?;
    for epw_refused in &realtime.refused {
        tracing::warn!(message_id = journal::REALTIME_REFUSED, epw_refused = %epw_refused, "real-time set-up: {epw_refused}");
    }
    if cfg.realtime.require_realtime && !realtime.refused.is_empty() {
        let _ = cycle.join(&shared);
        anyhow::bail!("require_realtime = true and the real-time set-up was refused: {}", realtime.refused.join("; "));
    }
    log_host(&cfg);
    log_started(&cfg, &realtime);
    let listener = status::bind_status_socket(&cfg.service.status_socket)?;
    let mut service = Service::new(cfg, config_path, shared, snap_out, realtime, Arc::new(names));
    // A shutdown that timed out returns at once: the cycle has not
    // stopped, so nothing may wait for it (the drives' watchdogs zero the
    // motors once the process is gone).
    service.serve(listener, requests).await?;
    service.sink.drain(&service.shared, service.snap_out.read(), &service.profile_names, true);
    let panic = cycle.join(&service.shared);
    let _ = std::fs::remove_file(&service.cfg.service.status_socket);
    log_stopped(*service.snap_out.read(), panic)
}

/// The journal's REALTIME_HOST entry: what the host offers the cycle
/// (docs/realtime.md), a warning when something is wanting.
fn log_host(cfg: &DaemonConfig) {
    let host = epw_rt::HostReport::read(&cfg.can.interface);
    let wanting = host.wanting(cfg.realtime.cpu, cfg.realtime.priority).join("; ");
    let rt = if host.preempt_rt { "yes" } else { "no" };
    let list = |v: &[u32]| epw_rt::host::format_cpu_list(v);
    let txq = host.tx_queue_len.map_or(String::new(), |q| q.to_string());
    let irq = host.irq_threads.iter().map(|t| format!("{}:{}:{}", t.name, t.policy, t.priority)).collect::<Vec<_>>().join(",");
    macro_rules! entry {
        ($level:ident, $text:expr) => {
            tracing::$level!(
                message_id = journal::REALTIME_HOST,
                epw_preempt_rt = rt,
                epw_isolated_cpus = %list(&host.isolated_cpus),
                epw_nohz_full = %list(&host.nohz_full_cpus),
                epw_tx_queue_len = %txq,
                epw_irq = %irq,
                epw_wanting = %wanting,
                "{}",
                $text
            )
        };
    }
    if wanting.is_empty() {
        entry!(info, format!("real-time host: {}", host.summary()));
    } else {
        entry!(warn, format!("real-time host: {}; wanting: {wanting}", host.summary()));
    }
}

/// The journal's STARTED entry.
fn log_started(cfg: &DaemonConfig, report: &crate::runner::RtReport) {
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
}

/// The journal's STOPPED entry, or CYCLE_PANIC and the error.
fn log_stopped(s: CycleSnapshot, panic: Option<String>) -> Result<()> {
    if let Some(msg) = panic {
        let bt = crate::runner::take_cycle_panic_backtrace().map(|b| b.to_string()).unwrap_or_default();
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

/// The configuration file's SHA-256 (empty without a file, or one that
/// cannot be read now).
fn config_sha256(path: Option<&std::path::Path>) -> String {
    path.and_then(|p| crate::provenance::sha256_file(p).ok()).unwrap_or_default()
}

/// The service's state while the cycle runs.
struct Service {
    cfg: DaemonConfig,
    config_path: Option<PathBuf>,
    shared: Arc<RtShared>,
    snap_out: triple_buffer::Output<CycleSnapshot>,
    realtime: crate::runner::RtReport,
    profile_names: Arc<Vec<String>>,
    notifier: notify::Notifier,
    sink: FaultSink,
    last_drive: Option<(usize, can_proto::BatteryLevel, can_proto::InhibitFlags)>,
    /// The configuration as the reloads have left it.
    reload_cfg: DaemonConfig,
    reloads: Reloads,
    applied_rx: tokio::sync::watch::Receiver<u64>,
    shutdown_deadline: Option<tokio::time::Instant>,
    /// Who may ask what of the status socket.
    policy: Arc<access::Policy>,
    /// Commands it refused for their caller's credentials.
    access_refused: Arc<std::sync::atomic::AtomicU64>,
    /// The last textfile write failed (and was said).
    textfile_failing: Arc<std::sync::atomic::AtomicBool>,
}

impl Service {
    fn new(
        cfg: DaemonConfig,
        config_path: Option<PathBuf>,
        shared: Arc<RtShared>,
        snap_out: triple_buffer::Output<CycleSnapshot>,
        realtime: crate::runner::RtReport,
        profile_names: Arc<Vec<String>>,
    ) -> Service {
        let fault_log = cfg.service.fault_log.clone().filter(|p| !p.as_os_str().is_empty()).map(|p| (p, cfg.service.fault_log_max_bytes));
        let (reloads, applied_rx) = Reloads::new();
        let (policy, warnings) = access::Policy::new(&cfg.service.status_group, &cfg.service.control_group);
        for w in warnings {
            tracing::warn!("status socket: {w}");
        }
        Service {
            policy: Arc::new(policy),
            access_refused: Arc::default(),
            textfile_failing: Arc::default(),
            notifier: notify::Notifier::new(cfg.supervisor.overrun_streak as u64),
            sink: FaultSink::new(fault_log, config_sha256(config_path.as_deref())),
            reload_cfg: cfg.clone(),
            cfg,
            config_path,
            shared,
            snap_out,
            realtime,
            profile_names,
            last_drive: None,
            reloads,
            applied_rx,
            shutdown_deadline: None,
        }
    }

    /// Serves until the cycle has exited: every 10 ms its events, reloads
    /// and notifications; the watchdog; the metrics textfile; signals;
    /// reloads asked by the socket; the socket's connections.
    async fn serve(&mut self, listener: tokio::net::UnixListener, mut requests: mpsc::Receiver<Request>) -> Result<()> {
        let watchdog = self.notifier.watchdog_every();
        let mut watchdog_tick = tokio::time::interval(watchdog.unwrap_or(Duration::from_secs(3600)));
        let mut poll = tokio::time::interval(Duration::from_millis(10));
        let textfile = self.cfg.service.metrics_textfile.clone().filter(|p| !p.as_os_str().is_empty());
        let mut metrics_tick = tokio::time::interval(Duration::from_secs_f64(self.cfg.service.metrics_interval_s.max(0.1)));
        let (reload_tx, mut reload_rx) = mpsc::channel::<status::ReloadAsk>(4);
        loop {
            tokio::select! {
                _ = metrics_tick.tick(), if textfile.is_some() => self.write_metrics(textfile.as_ref()),
                _ = poll.tick() => {
                    if self.poll()? {
                        return Ok(());
                    }
                }
                _ = watchdog_tick.tick(), if watchdog.is_some() => self.notifier.watchdog(&self.shared),
                req = requests.recv() => self.request(req),
                Some(reply) = reload_rx.recv() => {
                    let _ = reply.send(self.reload());
                }
                conn = listener.accept() => {
                    if let Ok((stream, _)) = conn {
                        tokio::spawn(status::serve(stream, self.status_context(&reload_tx)));
                    }
                }
            }
        }
    }

    /// The metrics textfile, written off the runtime's threads (a slow disk
    /// must not hold the loop).
    fn write_metrics(&mut self, textfile: Option<&PathBuf>) {
        let Some(p) = textfile else { return };
        let refused = self.access_refused.load(Ordering::Relaxed);
        let (s, period_ms) = (self.snap_out.read(), self.cfg.cycle.period_ms);
        let text = if self.cfg.service.metrics_format == "openmetrics" {
            metrics::openmetrics(s, period_ms, &self.profile_names, refused)
        } else {
            metrics::prometheus(s, period_ms, &self.profile_names, refused)
        };
        let p = p.clone();
        let failing = self.textfile_failing.clone();
        tokio::task::spawn_blocking(move || match metrics::write_textfile(&p, &text) {
            // Said once until it works again, not every interval.
            Err(e) if !failing.swap(true, Ordering::Relaxed) => tracing::warn!("cannot write the metrics textfile {}: {e}", p.display()),
            Err(_) => {}
            Ok(()) => failing.store(false, Ordering::Relaxed),
        });
    }

    /// Every 10 ms: the cycle's events, a reload it applied, READY and
    /// STATUS, the drive changes' journal entries. Returns whether the
    /// cycle has exited; an error when a shutdown took too long.
    fn poll(&mut self) -> Result<bool> {
        let s = *self.snap_out.read();
        self.sink.drain(&self.shared, &s, &self.profile_names, false);
        if self.reloads.cycle_applied(self.shared.reload_applied.load(Ordering::Acquire)) {
            notify::ready();
        }
        self.notifier.poll(&self.shared, &s);
        if self.shared.cycles.load(Ordering::Acquire) >= 10 {
            events::log_drive_changes(&s, &mut self.last_drive, &self.profile_names);
        }
        if self.shared.exited.load(Ordering::Acquire) {
            return Ok(true);
        }
        if let Some(d) = self.shutdown_deadline
            && tokio::time::Instant::now() > d
        {
            tracing::error!("the scan cycle did not stop in time; exiting (the drives' watchdogs zero the motors)");
            anyhow::bail!("shutdown timed out");
        }
        Ok(false)
    }

    /// A signal's request (or the end of the requests: a shutdown).
    fn request(&mut self, req: Option<Request>) {
        match req {
            Some(Request::Shutdown) | None => {
                if self.shutdown_deadline.is_none() {
                    tracing::info!(message_id = journal::SHUTDOWN_REQUESTED, "shutdown requested: controlled stop");
                    notify::stopping();
                    self.shared.shutdown.store(true, Ordering::Release);
                    let grace = self.cfg.supervisor.stop_timeout_s + self.cfg.service.shutdown_grace_s;
                    self.shutdown_deadline = Some(tokio::time::Instant::now() + Duration::from_secs_f64(grace));
                }
            }
            Some(Request::Reload) => {
                let _ = self.reload();
            }
        }
    }

    /// A reload (SIGHUP or the socket); the profiles' names follow the file.
    fn reload(&mut self) -> Result<u64, String> {
        let r = reload::reload(&self.config_path, &mut self.reload_cfg, &self.shared, &mut self.reloads.requested);
        if r.is_ok() {
            self.sink.config_sha256 = config_sha256(self.config_path.as_deref());
        }
        if let Ok((_, names)) = self.reload_cfg.profile_set() {
            self.profile_names = Arc::new(names);
        }
        r
    }

    /// What a new connection's handlers read.
    fn status_context(&mut self, reload_tx: &mpsc::Sender<status::ReloadAsk>) -> status::Connection {
        status::Connection {
            snapshot: *self.snap_out.read(),
            shared: self.shared.clone(),
            realtime: self.realtime.clone(),
            period_ms: self.cfg.cycle.period_ms,
            profile_names: self.profile_names.clone(),
            config_sha256: self.sink.config_sha256.clone(),
            policy: self.policy.clone(),
            access_refused: self.access_refused.clone(),
            fault_log: self.cfg.service.fault_log.clone().filter(|p| !p.as_os_str().is_empty()),
            reloads: (self.reloads.requested, self.reloads.applied),
            reload_tx: reload_tx.clone(),
            applied_rx: self.applied_rx.clone(),
        }
    }
}
