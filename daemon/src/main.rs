//! `epwd`: the service that drives the chair, and the one-shot commands
//! that talk to it (status, profile, reset, reload, faults) or check its
//! configuration. Nothing here simulates, plots, serves a web page or
//! commissions: those are `epw`'s (the tools crate), beside the service.

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};
use epwd::cli::CliError;
use epwd::service::{self, DaemonConfig, Request};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "epwd", version, about = "epw drive controller: the scan-cycle service and its status commands")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum StatusFormat {
    Json,
    Openmetrics,
}

#[derive(Subcommand)]
enum Command {
    /// Run the drive controller on a CAN interface (the systemd service).
    Run {
        /// The configuration file.
        #[arg(long, default_value = "/etc/epwd/epwd.toml")]
        config: PathBuf,
        /// Override `can.interface`.
        #[arg(long)]
        interface: Option<String>,
        /// Override `service.status_socket`.
        #[arg(long)]
        status_socket: Option<PathBuf>,
        /// Write every cycle (reference, estimate, command) to this CSV.
        #[arg(long)]
        trace: Option<PathBuf>,
    },
    /// Validate a configuration file and print the effective configuration.
    CheckConfig {
        /// The configuration file.
        file: PathBuf,
    },
    /// Ask a running epwd for its state, faults, counters and timing.
    Status {
        /// The status socket.
        #[arg(long, default_value = "/run/epwd/epwd.sock")]
        socket: PathBuf,
        /// `json`, or `openmetrics` (the OpenMetrics text format, for a fleet's monitoring).
        #[arg(long, value_enum, default_value = "json")]
        format: StatusFormat,
    },
    /// Ask a running epwd to change its drive profile (only at standstill;
    /// the names are `epwd status`'s `profiles`). Exit 0: changed; 1:
    /// refused (moving, or no such profile).
    Profile {
        /// The profile's name.
        name: String,
        /// The status socket.
        #[arg(long, default_value = "/run/epwd/epwd.sock")]
        socket: PathBuf,
    },
    /// Ask a running epwd to clear a latched fault (joystick at neutral).
    Reset {
        /// The status socket.
        #[arg(long, default_value = "/run/epwd/epwd.sock")]
        socket: PathBuf,
    },
    /// List the black-box fault log: every fault with its time, cause, the
    /// state it left and the last cycles before it (the rotated `.1` file
    /// first). A torn tail (power lost mid-write) is reported and skipped.
    Faults {
        /// The log (default: the config's `[service] fault_log`).
        #[arg(long)]
        file: Option<PathBuf>,
        /// The configuration naming the log.
        #[arg(long, default_value = "/etc/epwd/epwd.toml")]
        config: PathBuf,
        /// Every record as JSON, one per line, with its cycles.
        #[arg(long)]
        json: bool,
    },
    /// Ask a running epwd to reload its configuration file, and wait until
    /// the cycle has applied it (at standstill): the unit's ExecReload, so
    /// `systemctl reload` returns only once the change is in effect. Exit 0:
    /// applied; 1: refused (the file does not load) or not applied within
    /// --wait-s (it still applies at the next standstill).
    Reload {
        /// The status socket.
        #[arg(long, default_value = "/run/epwd/epwd.sock")]
        socket: PathBuf,
        /// How long to wait for standstill, s (0 to 3600).
        #[arg(long, default_value_t = epwd::service::RELOAD_WAIT_S)]
        wait_s: f64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The one-shot commands print to stdout, which may be a pipe that
    // closes early (`epwd check-config … | head`): they end quietly by the
    // signal, as cat does, instead of panicking in println!. The service
    // keeps SIGPIPE ignored (a status client that hangs up must never stop
    // the daemon).
    if !matches!(cli.command, Command::Run { .. }) {
        // SAFETY: restoring the default disposition of one signal at start-up, before any thread.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    epwd::cli::finish(dispatch(cli.command))
}

/// Each command to its function.
fn dispatch(command: Command) -> Result<ExitCode, CliError> {
    let failed = |e: anyhow::Error| CliError::failed(format!("{e:#}"));
    match command {
        Command::Run { config, interface, status_socket, trace } => Ok(run_daemon(&config, interface, status_socket, trace)),
        Command::CheckConfig { file } => check_config(&file),
        Command::Status { socket, format: StatusFormat::Json } => ask(&socket, "status"),
        Command::Status { socket, format: StatusFormat::Openmetrics } => {
            let v = service::query(&socket, "metrics").map_err(failed)?;
            let t = v
                .get("openmetrics")
                .and_then(|t| t.as_str())
                .ok_or_else(|| CliError::failed(format!("this epwd does not serve metrics: {v}")))?;
            print!("{t}");
            Ok(ExitCode::SUCCESS)
        }
        Command::Reset { socket } => ask(&socket, "reset"),
        Command::Profile { name, socket } => {
            if name.is_empty() || name.chars().any(|c| c.is_whitespace() || c.is_control()) {
                return Err(CliError::input(format!("a profile name has no spaces (got {name:?})")));
            }
            ask(&socket, &format!("profile {name}"))
        }
        Command::Faults { file, config, json } => {
            list_faults(file, &config, json).map_err(failed)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Reload { socket, wait_s } => {
            if !(0.0..=3600.0).contains(&wait_s) {
                return Err(CliError::input(format!("--wait-s must be between 0 and 3600 s, not {wait_s}")));
            }
            let v = service::query_timeout(&socket, &format!("reload {wait_s}"), std::time::Duration::from_secs_f64(wait_s + 5.0))
                .map_err(failed)?;
            println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            Ok(if v["reload"] == "applied" { ExitCode::SUCCESS } else { ExitCode::FAILURE })
        }
    }
}

/// `epwd check-config`: valid (the effective configuration printed, with
/// the loops' stability margins), or the key and why (exit 2).
fn check_config(file: &std::path::Path) -> Result<ExitCode, CliError> {
    let c = DaemonConfig::load(Some(file)).map_err(|e| CliError::input(e.to_string()))?;
    println!("# {}: valid. Effective configuration (file, then EPWD_ environment):", file.display());
    if let Ok(m) = epw_control::stability::check(
        &c.params,
        &c.clf,
        c.cycle.period_s(),
        c.cycle.feedback_period_s(),
        c.cycle.speed_filter_bandwidth_rad_s,
    ) {
        println!(
            "# stability, each loop's gain as a fraction of where it goes unstable (at most {} accepted): CLF {:.3}, observer {:.3}, La·di/dt {:.3}",
            epw_control::stability::MAX_FRACTION_OF_LIMIT,
            m.clf,
            m.observer,
            m.armature_feed_forward
        );
    }
    print_envelope(&c);
    match toml::to_string_pretty(&c) {
        Ok(t) => print!("{t}"),
        Err(e) => eprintln!("error: cannot print the configuration: {e}"),
    }
    Ok(ExitCode::SUCCESS)
}

/// The capability envelope of the configured chair on its nominal supply,
/// and each profile's full speed against it (docs/model.md, "The capability
/// envelope").
fn print_envelope(c: &DaemonConfig) {
    let e = epw_model::Envelope::of(&c.params, c.params.battery_v);
    let deg = f64::to_degrees;
    println!(
        "# envelope on {:.1} V ([params] as configured; a heavier user and the battery's sag not counted): holds {:.1}° at rest; top speed {:.2} m/s on the flat, {:.2} m/s up 6°",
        c.params.battery_v,
        deg(e.hold_slope_rad()),
        e.top_speed_m_s(0.0),
        e.top_speed_m_s(6f64.to_radians())
    );
    if let Ok((set, names)) = c.profile_set() {
        for (i, name) in names.iter().enumerate() {
            if let Some(l) = set.get(i) {
                println!(
                    "#   profile {name}: full speed {:.2} m/s up to {:.1}°, {:.2} m/s reverse up to {:.1}°; stops within {:.2} m from full speed",
                    l.max_forward_m_s,
                    deg(e.climb_slope_rad(l.max_forward_m_s)),
                    l.max_reverse_m_s,
                    deg(e.climb_slope_rad(l.max_reverse_m_s)),
                    l.stopping_distance_m(l.max_forward_m_s)
                );
            }
        }
    }
}

fn list_faults(file: Option<PathBuf>, config: &std::path::Path, json: bool) -> Result<()> {
    use epwd::service::blackbox;
    let path = match file {
        Some(f) => f,
        None => DaemonConfig::load(Some(config))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .service
            .fault_log
            .filter(|p| !p.as_os_str().is_empty())
            .ok_or_else(|| anyhow::anyhow!("{} sets no [service] fault_log; give --file", config.display()))?,
    };
    let mut torn = Vec::new();
    let mut records = Vec::new();
    for p in [blackbox::rotated(&path), path.clone()] {
        let c = blackbox::read(&p)?;
        if c.torn_tail_bytes > 0 {
            torn.push(format!("{}: a torn tail of {} bytes skipped", p.display(), c.torn_tail_bytes));
        }
        records.extend(c.records);
    }
    if json {
        for r in &records {
            println!("{}", serde_json::to_string(r)?);
        }
    } else {
        println!("{} fault(s) in {}", records.len(), path.display());
        for r in &records {
            let last = r.cycles.last();
            println!(
                "{:.3} (t = {:.3} s): {} -> {} ({}, code {}); last cycle: speeds {:?} rad/s, voltages {:?} V, Enable {}; battery {} {}, profile {}{}; {} cycles kept",
                r.time_unix_s,
                r.t_s,
                r.from,
                r.to,
                r.cause,
                r.fault_code,
                last.map(|c| c.omega_rad_s).unwrap_or_default(),
                last.map(|c| c.voltage_v).unwrap_or_default(),
                last.map(|c| c.enable).unwrap_or(false),
                r.battery_v.map(|v| format!("{v:.2} V")).unwrap_or_else(|| "unknown".into()),
                r.battery_level,
                if r.profile.is_empty() { "?" } else { &r.profile },
                if r.inhibit.is_empty() { String::new() } else { format!(", inhibited by {}", r.inhibit.join(",")) },
                r.cycles.len()
            );
        }
    }
    for t in torn {
        eprintln!("warning: {t}");
    }
    Ok(())
}

/// One command to a running epwd; its reply printed (exit 1 when it
/// refused).
fn ask(socket: &std::path::Path, command: &str) -> Result<ExitCode, CliError> {
    let v = service::query(socket, command).map_err(|e| CliError::failed(format!("{e:#}")))?;
    println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    Ok(if v.get("error").is_some() { ExitCode::FAILURE } else { ExitCode::SUCCESS })
}

fn run_daemon(config: &std::path::Path, interface: Option<String>, status_socket: Option<PathBuf>, trace: Option<PathBuf>) -> ExitCode {
    let mut cfg = match DaemonConfig::load(Some(config)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(epwd::cli::EXIT_BAD_INPUT);
        }
    };
    if let Some(i) = interface {
        cfg.can.interface = i;
    }
    if let Some(s) = status_socket {
        cfg.service.status_socket = s;
    }
    if let Err(e) = cfg.validate() {
        eprintln!("error: {e}");
        return ExitCode::from(epwd::cli::EXIT_BAD_INPUT);
    }
    service::init_logging(&cfg.service.log);
    // The receive filter: what the message table says epwd consumes.
    // And its own VoltageCommand: heard, it is another controller's.
    let mut consumed: Vec<u16> = can_proto::defs::consumed_by(&[can_proto::defs::Node::Epwd]).map(|m| m.id).collect();
    consumed.push(can_proto::defs::VOLTAGE_COMMAND.id);
    let bus = match can_bus::SocketCanBus::open(&cfg.can.interface, &can_bus::SocketOptions { receive_ids: consumed, error_frames: true }) {
        Ok(b) => b,
        Err(e) => {
            tracing::error!("cannot open CAN interface {}: {e}", cfg.can.interface);
            eprintln!("error: cannot open CAN interface {}: {e}", cfg.can.interface);
            return ExitCode::FAILURE;
        }
    };
    let rt = match tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let path = config.to_path_buf();
    let result = rt.block_on(async move {
        let (tx, rx) = tokio::sync::mpsc::channel(8);
        spawn_signals(tx)?;
        service::run_with_trace(cfg, Some(path), bus, rx, trace).await
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(message_id = epwd::service::journal::FAILED, epw_error = %format!("{e:#}"), "{e:#}");
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn spawn_signals(tx: tokio::sync::mpsc::Sender<Request>) -> Result<()> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    let mut hup = signal(SignalKind::hangup())?;
    tokio::spawn(async move {
        loop {
            let req = tokio::select! {
                _ = term.recv() => Request::Shutdown,
                _ = int.recv() => Request::Shutdown,
                _ = hup.recv() => Request::Reload,
            };
            if tx.send(req).await.is_err() {
                break;
            }
        }
    });
    Ok(())
}
