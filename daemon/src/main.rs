//! `epwd`: the service that drives the chair, and the one-shot commands
//! that talk to it (status, profile, reset, reload, faults) or check its
//! configuration. Nothing here simulates, plots, serves a web page or
//! commissions: those are `epw`'s (the tools crate), beside the service.

use anyhow::Result;
use clap::Parser;
use epwd::args::{Cli, Command};
use epwd::cli::CliError;
use epwd::service::{self, DaemonConfig, Request};
use epwd::show::Format;
use std::path::PathBuf;
use std::process::ExitCode;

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
        Command::Status { socket, format } => {
            let metrics = matches!(format, Format::Openmetrics | Format::Prometheus);
            let v = service::query(&socket, if metrics { "metrics" } else { "status" }).map_err(failed)?;
            if let Some(e) = v.get("error") {
                return Err(CliError::failed(e.as_str().unwrap_or_default().to_string()));
            }
            match format {
                Format::Text => print!("{}", epwd::show::status_table(&v)),
                Format::Json => println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default()),
                Format::Openmetrics | Format::Prometheus => {
                    let key = if format == Format::Openmetrics { "openmetrics" } else { "prometheus" };
                    let t = v
                        .get(key)
                        .and_then(|t| t.as_str())
                        .ok_or_else(|| CliError::failed(format!("this epwd does not serve {key}: {v}")))?;
                    print!("{t}");
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Reset { socket, format } => ask(&socket, "reset", "reset", format.text_or_json("reset")?),
        Command::Profile { name, socket, format } => {
            let format = format.text_or_json("profile")?;
            if name.is_empty() || name.chars().any(|c| c.is_whitespace() || c.is_control()) {
                return Err(CliError::input(format!("a profile name has no spaces (got {name:?})")));
            }
            ask(&socket, &format!("profile {name}"), "profile", format)
        }
        Command::Control { who, socket, format } => {
            let word = match who {
                epwd::args::ControlWho::Attendant => "attendant",
                epwd::args::ControlWho::User => "user",
            };
            ask(&socket, &format!("control {word}"), "control", format.text_or_json("control")?)
        }
        Command::Faults { file, config, socket, format, json } => {
            let format = if json { Format::Json } else { format.text_or_json("faults")? };
            list_faults(file, &config, &socket, format)
        }
        Command::Reload { socket, wait_s, format } => {
            let format = format.text_or_json("reload")?;
            if !(0.0..=3600.0).contains(&wait_s) {
                return Err(CliError::input(format!("--wait-s must be between 0 and 3600 s, not {wait_s}")));
            }
            let v = service::query_timeout(&socket, &format!("reload {wait_s}"), std::time::Duration::from_secs_f64(wait_s + 5.0))
                .map_err(failed)?;
            print_reply("reload", &v, format);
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
                println!(
                    "#     forward {:.2}/{:.2} m/s² up/down, reverse {:.2}/{:.2} m/s²; controlled stops {:.2} m/s²; turns {:.2} rad/s at rest, {:.2} rad/s at full speed, {:.2} rad/s²{}",
                    l.linear_limit_m_s2(true, false),
                    l.linear_limit_m_s2(true, true),
                    l.linear_limit_m_s2(false, false),
                    l.linear_limit_m_s2(false, true),
                    l.stop_decel_m_s2(true),
                    l.max_yaw_rate_rad_s,
                    l.yaw_rate_at(1.0),
                    l.max_yaw_accel_rad_s2,
                    if set.allows_autonomy(i) { "; autonomy allowed" } else { "" }
                );
                let input = set.input(i);
                if input.kind != can_proto::InputKind::Joystick {
                    let mode = input.mode.name().to_lowercase();
                    let stop = if c.inputs.stop_switch { "with the stop switch" } else { "no stop switch" };
                    println!("#     driven by {} ({mode}, {stop})", input.kind.name());
                }
            }
        }
        print_seating(&c.seating);
        print_drives(&c.drives);
    }
}

/// `check-config`'s drives line: the protocol and, for CiA 402, the
/// master's timings.
fn print_drives(d: &epw_cycle::cia402::DrivesConfig) {
    match d.protocol {
        epw_cycle::cia402::DriveProtocol::Epw => println!("# drives: the native contract (VoltageCommand, MotorFeedback, DriveSupply)"),
        epw_cycle::cia402::DriveProtocol::Cia402 => println!(
            "# drives: CANopen CiA 402, nodes 2 (right) and 3 (left), cyclic synchronous torque; their heartbeat every {} ms, lost after {} ms; they stop {} ms after epwd's; torque limit {} ‰ of rated",
            d.drive_heartbeat_ms, d.heartbeat_consumer_ms, d.master_heartbeat_timeout_ms, d.max_torque_per_mille
        ),
    }
}

/// `check-config`'s seating lines: each actuator's travel and bands, the
/// memory positions.
fn print_seating(s: &epw_cycle::seating::SeatingConfig) {
    if !s.enabled {
        println!("# seating: no seat module ([seating] enabled = false)");
        return;
    }
    println!("# seating: a seat module, silent after {:.0} ms; memory positions land within {:.1}°", s.timeout_ms, s.landing_deg);
    for (a, c) in can_proto::Actuator::MOVABLE.iter().zip(&s.actuators) {
        let mut bands = String::new();
        for b in c.bands() {
            let speed = if b.max_speed_m_s.is_finite() { format!("{:.2} m/s", b.max_speed_m_s) } else { "the profile's".into() };
            bands.push_str(&format!(" to {:.1}°: {speed};", b.up_to_deg));
        }
        let above = if c.bands().is_empty() { " no bands".to_string() } else { " above: driving locked".to_string() };
        println!("#   {} {:.0}-{:.0}° at {:.1}°/s;{bands}{above}", a.key(), c.min_deg, c.max_deg, c.rate_deg_s);
    }
    for (i, m) in s.memories().iter().enumerate() {
        let t: Vec<String> =
            can_proto::Actuator::MOVABLE.iter().zip(m.targets()).filter_map(|(a, t)| t.map(|t| format!("{} {t:.1}°", a.key()))).collect();
        println!("#   memory {}: {}", i + 1, t.join(", "));
    }
}

/// `epwd faults`: the records from --file, else from the running epwd,
/// else (none runs) from the config's log.
fn list_faults(file: Option<PathBuf>, config: &std::path::Path, socket: &std::path::Path, format: Format) -> Result<ExitCode, CliError> {
    use epwd::service::blackbox;
    let failed = |e: anyhow::Error| CliError::failed(format!("{e:#}"));
    let (records, torn, path) = match file {
        Some(f) => read_fault_files(&f).map_err(failed)?,
        None => match service::query(socket, "faults") {
            Ok(v) => {
                if let Some(e) = v.get("error") {
                    return Err(CliError::failed(e.as_str().unwrap_or_default().to_string()));
                }
                let records: Vec<blackbox::FaultRecord> = serde_json::from_value(v["records"].clone())
                    .map_err(|e| CliError::failed(format!("bad fault records from epwd: {e}")))?;
                let torn =
                    v["warnings"].as_array().map(|a| a.iter().filter_map(|w| w.as_str().map(str::to_string)).collect()).unwrap_or_default();
                (records, torn, PathBuf::from(v["file"].as_str().unwrap_or("?")))
            }
            Err(_) => {
                let path = DaemonConfig::load(Some(config))
                    .map_err(|e| CliError::input(e.to_string()))?
                    .service
                    .fault_log
                    .filter(|p| !p.as_os_str().is_empty())
                    .ok_or_else(|| CliError::input(format!("{} sets no [service] fault_log; give --file", config.display())))?;
                read_fault_files(&path).map_err(failed)?
            }
        },
    };
    if format == Format::Json {
        for r in &records {
            println!("{}", serde_json::to_string(r).map_err(|e| CliError::failed(e.to_string()))?);
        }
    } else {
        println!("{} fault(s) in {}", records.len(), path.display());
        for r in &records {
            println!("{}", epwd::show::fault_line(r));
        }
    }
    for t in torn {
        eprintln!("warning: {t}");
    }
    Ok(ExitCode::SUCCESS)
}

/// A log and its rotated `.1`: the records, the torn tails, the path.
fn read_fault_files(path: &std::path::Path) -> Result<(Vec<epwd::service::blackbox::FaultRecord>, Vec<String>, PathBuf)> {
    epwd::service::blackbox::read_all(path).map(|(records, torn)| (records, torn, path.to_path_buf()))
}

fn print_reply(what: &str, v: &serde_json::Value, format: Format) {
    if format == Format::Json {
        println!("{}", serde_json::to_string_pretty(v).unwrap_or_default());
    } else {
        println!("{}", epwd::show::reply_text(what, v));
    }
}

/// One command to a running epwd; its reply printed (exit 1 when it
/// refused).
fn ask(socket: &std::path::Path, command: &str, what: &str, format: Format) -> Result<ExitCode, CliError> {
    let v = service::query(socket, command).map_err(|e| CliError::failed(format!("{e:#}")))?;
    print_reply(what, &v, format);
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
    // CiA 402 drives: their TPDOs, EMCYs, SDO answers and heartbeats.
    if cfg.drives.protocol == epw_cycle::cia402::DriveProtocol::Cia402 {
        consumed.extend(can_proto::canopen::epw402::master_receives());
    }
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
