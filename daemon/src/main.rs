//! `epwd`: a thin main that parses flags and calls the library.

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};
use epwd::control::ControllerKind;
use epwd::service::{self, DaemonConfig, Request};
use epwd::sim::{self, Scenario};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "epwd", version, about = "epw drive controller: scan-cycle daemon, simulator and bus tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Which {
    OpenLoop,
    Clf,
    ClfObserver,
    All,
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
    /// Run a scenario in simulated time (the scan cycle against the plant
    /// emulator over an in-memory bus) and write CSV traces, summary.json
    /// and the paper's figures.
    Simulate {
        /// The scenario file (config/scenarios/*.toml).
        #[arg(long)]
        scenario: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Which controller to run.
        #[arg(long, value_enum, default_value = "all")]
        controller: Which,
        /// Also write the simulated bus traffic as a candump log (simulated
        /// timestamps): this file for one controller, `<stem>-<controller>`
        /// beside it for several.
        #[arg(long)]
        candump: Option<PathBuf>,
        /// Unshaped references: each joystick move reaches the controllers
        /// as a raw step, as in the paper's runs (the scenario's `[shaping]
        /// enabled = false` does the same).
        #[arg(long)]
        no_shaping: bool,
    },
    /// Run a sweep: many simulated cases over a spec's space (plant, slope,
    /// controller, timeline, faults), each checked against the safety
    /// invariants; writes cases.csv, summary.json and the maps. Exit status
    /// 1 if any invariant was broken, 2 for a bad spec or flag.
    #[command(args_conflicts_with_subcommands = true)]
    Sweep {
        #[command(subcommand)]
        action: Option<SweepAction>,
        /// The spec (config/sweeps/*.toml).
        #[arg(long)]
        spec: Option<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run only the cases i with i mod N = K (for a batch system's array job).
        #[arg(long)]
        shard: Option<sim::sweep::Shard>,
        /// Run one case alone: print its row; with --out, write its scenario there.
        #[arg(long)]
        case: Option<u64>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Serve the simulator console (the paper's GUI, in a browser): the
    /// page's runs are the scan cycle against the plant emulator in
    /// simulated time, no CAN needed.
    Console {
        /// The address to serve on; loopback unless you mean otherwise.
        #[arg(long, default_value = "127.0.0.1:8080")]
        ui: std::net::SocketAddr,
        /// Where the console keeps its runs (default: a new private folder in the temp dir).
        #[arg(long)]
        data_dir: Option<PathBuf>,
    },
    /// Decode a candump log (`candump -l`/`-L` log format, or candump's
    /// default format) into one line per frame with names and units; CRC
    /// and alive-counter errors are flagged. Exit status 1 if any frame had
    /// a protection error, 2 if the file cannot be read.
    Decode {
        /// The log file, or `-` for standard input.
        #[arg(default_value = "-")]
        file: PathBuf,
        /// Also write one CSV per message into this directory.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Print only the summary counts, not every frame.
        #[arg(long)]
        quiet: bool,
    },
    /// Run the commissioning test program on the chair (docs/commissioning.md):
    /// on blocks (drive wheels off the ground) or on the floor, within
    /// voltage, speed and distance limits, the supervisor active: any fault,
    /// emergency stop or joystick deflection ends it at once. Asks for
    /// confirmation before anything moves; records the bus as a candump log
    /// for `epwd identify`. With `--simulate SCENARIO` it runs against the
    /// emulated chair of that scenario in the lockstep simulator instead.
    Commission {
        /// Where the chair is.
        #[arg(long, value_enum)]
        stage: epwd::commission::Stage,
        /// The configuration (the cycle, the supervisor, and what epwd believes of the chair).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override `can.interface`.
        #[arg(long)]
        interface: Option<String>,
        /// Run against this scenario's emulated chair (its `[plant]`) in simulated time, no CAN.
        #[arg(long, conflicts_with = "interface")]
        simulate: Option<PathBuf>,
        /// Output directory: commission-<stage>.log (candump) and commission-<stage>.json.
        #[arg(long)]
        out: PathBuf,
        /// Do not ask for confirmation (the chair is ready as the stage requires).
        #[arg(long)]
        yes: bool,
        /// The largest motor voltage applied, V (default: 12 on blocks, 8 on the floor).
        #[arg(long)]
        max_voltage_v: Option<f64>,
        /// A wheel faster than this ends the test, rad/s (default: 6 on blocks, 3.5 on the floor).
        #[arg(long)]
        max_speed_rad_s: Option<f64>,
        /// Travel further than this from the start ends the test, m (floor; default 2.5).
        #[arg(long)]
        max_distance_m: Option<f64>,
    },
    /// Identify a chair's parameters from `epwd commission` logs: writes a
    /// commented `[params]` file with a 99 % interval for each value that
    /// `epwd check-config` accepts, and SVG plots of each fit.
    Identify {
        /// Logs, each on blocks or on the floor as its name says (`blocks`/`floor`).
        logs: Vec<PathBuf>,
        /// An on-blocks log, whatever its name.
        #[arg(long)]
        blocks: Vec<PathBuf>,
        /// An on-floor log, whatever its name.
        #[arg(long)]
        floor: Vec<PathBuf>,
        /// The configuration the logs were made with (the encoder's counts, the wheels' geometry).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The parameters file to write.
        #[arg(long)]
        out: PathBuf,
        /// Also draw each fit against its measurement into this directory.
        #[arg(long)]
        plots: Option<PathBuf>,
    },
    /// Feed a recorded candump log's inbound frames (joystick, feedback,
    /// inclinometer, stop) through the real scan cycle on the log's own
    /// periods and compare its VoltageCommands with the recorded ones: with
    /// the recording's configuration they agree exactly; with another, it
    /// reports where and by how much they differ. Exit status 0 when every
    /// command is identical, 1 when some differ, 2 for a bad file or flag.
    Replay {
        /// The candump log (`candump -l` or `-L`), from before epwd started.
        log: PathBuf,
        /// The configuration to replay with (default: the built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Write every differing cycle to this CSV (t_s, cycle, recorded and replayed volts and Enable).
        #[arg(long)]
        csv: Option<PathBuf>,
    },
    /// Print one frame in `cansend` syntax (`010#...`) with a valid alive
    /// counter and CRC, from signal values: `epwd encode Joystick Y=0.3`,
    /// `epwd encode EmergencyStop Source=4 Reason=Button`. Signals not given
    /// are zero. `--list` shows every message and its signals.
    Encode {
        /// The message (its DBC name, any case).
        #[arg(required_unless_present = "list")]
        message: Option<String>,
        /// `Signal=value`: a number in the signal's unit, true/false, or a name of its value table.
        assignments: Vec<String>,
        /// The alive counter, 0..=14 (a receiver accepts a stream whose counter steps by 1 per frame, 14 to 0).
        #[arg(long, default_value_t = 0)]
        counter: u8,
        /// List the messages and their signals instead.
        #[arg(long, conflicts_with = "message")]
        list: bool,
    },
}

#[derive(Subcommand)]
enum SweepAction {
    /// Join shard outputs into one, equal to the unsharded sweep's.
    Merge {
        /// The spec the shards ran.
        #[arg(long)]
        spec: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// The shards' output directories.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
    },
}

/// Exit status for a refused input file or flag.
const EXIT_BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The one-shot commands print to stdout, which may be a pipe that
    // closes early (`epwd check-config … | head`): they end quietly by the
    // signal, as cat does, instead of panicking in println!. The service
    // and the console keep SIGPIPE ignored (a status client that hangs up
    // must never stop the daemon).
    if !matches!(cli.command, Command::Run { .. } | Command::Console { .. }) {
        // SAFETY: restoring the default disposition of one signal at start-up, before any thread.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    match cli.command {
        Command::Run { config, interface, status_socket, trace } => run_daemon(&config, interface, status_socket, trace),
        Command::CheckConfig { file } => match DaemonConfig::load(Some(&file)) {
            Ok(c) => {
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
                match toml::to_string_pretty(&c) {
                    Ok(t) => print!("{t}"),
                    Err(e) => eprintln!("error: cannot print the configuration: {e}"),
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::from(EXIT_BAD_INPUT)
            }
        },
        Command::Status { socket, format: StatusFormat::Json } => ask(&socket, "status"),
        Command::Status { socket, format: StatusFormat::Openmetrics } => match service::query(&socket, "metrics") {
            Ok(v) => match v.get("openmetrics").and_then(|t| t.as_str()) {
                Some(t) => {
                    print!("{t}");
                    ExitCode::SUCCESS
                }
                None => {
                    eprintln!("error: this epwd does not serve metrics: {v}");
                    ExitCode::FAILURE
                }
            },
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Sweep { action, spec, out, shard, case, quiet } => sweep(action, spec, out, shard, case, quiet),
        Command::Console { ui, data_dir } => {
            init_console_log();
            match epw_plant::console::run_sim(ui, data_dir, sim::console::engine_factory()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Reset { socket } => ask(&socket, "reset"),
        Command::Profile { name, socket } => {
            if name.is_empty() || name.chars().any(|c| c.is_whitespace() || c.is_control()) {
                eprintln!("error: a profile name has no spaces (got {name:?})");
                ExitCode::from(EXIT_BAD_INPUT)
            } else {
                ask(&socket, &format!("profile {name}"))
            }
        }
        Command::Faults { file, config, json } => match list_faults(file, &config, json) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        },
        Command::Reload { socket, wait_s } => {
            if !(0.0..=3600.0).contains(&wait_s) {
                eprintln!("error: --wait-s must be between 0 and 3600 s, not {wait_s}");
                return ExitCode::from(2);
            }
            match service::query_timeout(&socket, &format!("reload {wait_s}"), std::time::Duration::from_secs_f64(wait_s + 5.0)) {
                Ok(v) => {
                    println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
                    if v["reload"] == "applied" { ExitCode::SUCCESS } else { ExitCode::FAILURE }
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Commission { stage, config, interface, simulate, out, yes, max_voltage_v, max_speed_rad_s, max_distance_m } => {
            let mut limits = epwd::commission::Limits::for_stage(stage);
            if let Some(v) = max_voltage_v {
                limits.max_voltage_v = v;
            }
            if let Some(v) = max_speed_rad_s {
                limits.max_speed_rad_s = v;
            }
            if let Some(v) = max_distance_m {
                limits.max_distance_m = v;
            }
            commission(stage, config.as_deref(), interface, simulate.as_deref(), &out, yes, limits)
        }
        Command::Identify { logs, blocks, floor, config, out, plots } => {
            identify(logs, blocks, floor, config.as_deref(), &out, plots.as_deref())
        }
        Command::Replay { log, config, csv } => replay(&log, config.as_deref(), csv.as_deref()),
        Command::Encode { list: true, .. } => {
            print!("{}", epwd::encode::list());
            ExitCode::SUCCESS
        }
        Command::Encode { message, assignments, counter, .. } => {
            match epwd::encode::encode_line(message.as_deref().unwrap_or_default(), &assignments, counter) {
                Ok(line) => {
                    println!("{line}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(EXIT_BAD_INPUT)
                }
            }
        }
        Command::Decode { file, csv, quiet } => match epwd::decode::run(&file, csv.as_deref(), quiet) {
            Ok(stats) => {
                if stats.has_errors() {
                    ExitCode::FAILURE
                } else {
                    ExitCode::SUCCESS
                }
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::from(EXIT_BAD_INPUT)
            }
        },
        Command::Simulate { scenario, out, controller, candump, no_shaping } => {
            let path = scenario;
            let scenario = match Scenario::load(&path).and_then(|mut s| {
                if no_shaping {
                    s.shaping.enabled = false;
                }
                sim::lockstep::check_scenario(&s).map_err(|e| sim::ScenarioError { file: Some(path.clone()), ..e })?;
                Ok(s)
            }) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(EXIT_BAD_INPUT);
                }
            };
            match simulate(&scenario, controller, &out, candump.as_deref()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

fn simulate(scenario: &Scenario, which: Which, out: &std::path::Path, candump: Option<&std::path::Path>) -> Result<()> {
    let kinds: Vec<ControllerKind> = match which {
        Which::All => ControllerKind::ALL.to_vec(),
        Which::OpenLoop => vec![ControllerKind::OpenLoop],
        Which::Clf => vec![ControllerKind::Clf],
        Which::ClfObserver => vec![ControllerKind::ClfObserver],
    };
    let report = sim::simulate_to_dir(scenario, &kinds, out, candump, |line| eprintln!("epwd: {line}"))?;
    println!(
        "scenario {} ({} s, slope {:.2}°{})",
        scenario.name,
        scenario.duration_s,
        scenario.ground.slope_rad.to_degrees(),
        if scenario.shaping.enabled { "" } else { ", unshaped steps" }
    );
    print!("{}", sim::output::table(&report.summaries));
    println!(
        "\nPer joystick move: response (stick to within 0.2 % of where the move ends) / settle (against the reference), peak fore-aft acceleration and jerk:"
    );
    print!("{}", sim::output::transition_table(&report.summaries));
    let d = sim::output::disturbance_table(&report.summaries);
    if !d.is_empty() {
        println!("\nRMS error of the disturbed wheel during each disturbance:");
        print!("{d}");
    }
    eprintln!(
        "epwd: simulated in {:.1} ms, wrote {} files in {:.1} ms into {}",
        report.simulate_wall_s * 1e3,
        report.files.len(),
        report.output_wall_s * 1e3,
        out.display()
    );
    Ok(())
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

fn ask(socket: &std::path::Path, command: &str) -> ExitCode {
    match service::query(socket, command) {
        Ok(v) => {
            println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            if v.get("error").is_some() { ExitCode::FAILURE } else { ExitCode::SUCCESS }
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run_daemon(config: &std::path::Path, interface: Option<String>, status_socket: Option<PathBuf>, trace: Option<PathBuf>) -> ExitCode {
    let mut cfg = match DaemonConfig::load(Some(config)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    if let Some(i) = interface {
        cfg.can.interface = i;
    }
    if let Some(s) = status_socket {
        cfg.service.status_socket = s;
    }
    if let Err((k, why)) = cfg.validate() {
        eprintln!("error: `{k}`: {why}");
        return ExitCode::from(EXIT_BAD_INPUT);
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

/// Log lines of the console to stderr (a line that cannot be written is
/// dropped, not a panic).
fn init_console_log() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("EPWD_LOG").unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .log_internal_errors(false)
        .try_init();
}

fn sweep(
    action: Option<SweepAction>,
    spec: Option<PathBuf>,
    out: Option<PathBuf>,
    shard: Option<sim::sweep::Shard>,
    case: Option<u64>,
    quiet: bool,
) -> ExitCode {
    let bad = |msg: String| {
        eprintln!("error: {msg}");
        ExitCode::from(EXIT_BAD_INPUT)
    };
    let load = |p: &std::path::Path| sim::sweep::Spec::load(p).map_err(|e| format!("{e:#}"));
    let report = |s: &sim::sweep::Summary, out: &std::path::Path| {
        println!("sweep {}: {} cases ({} of the spec's {}), {} errors", s.name, s.cases, s.shard, s.cases_in_spec, s.errors);
        for (k, n) in &s.violations {
            println!("  {k:<26} {n}");
        }
        for (c, x) in &s.by_controller {
            println!(
                "  {c:<13} {} cases, RMS error median {:.5} p95 {:.5} max {:.5} rad/s, roll-back max {:.4} m, {} violations",
                x.cases, x.rms_error_median_rad_s, x.rms_error_p95_rad_s, x.rms_error_max_rad_s, x.roll_back_max_m, x.violations
            );
        }
        println!("  cases with violations: {} (first: {:?}); files in {}", s.cases_with_violations, s.violating_cases, out.display());
        if s.cases_with_violations > 0 || s.errors > 0 { ExitCode::FAILURE } else { ExitCode::SUCCESS }
    };
    match action {
        Some(SweepAction::Merge { spec, out, shards }) => {
            let spec = match load(&spec) {
                Ok(s) => s,
                Err(e) => return bad(e),
            };
            match sim::sweep::merge(&spec, &shards, &out) {
                Ok(s) => report(&s, &out),
                Err(e) => bad(format!("{e:#}")),
            }
        }
        None => {
            let Some(spec_path) = spec else { return bad("--spec is required".into()) };
            let spec = match load(&spec_path) {
                Ok(s) => s,
                Err(e) => return bad(e),
            };
            if let Some(i) = case {
                if i >= spec.cases {
                    return bad(format!("--case {i}: the spec has {} cases", spec.cases));
                }
                println!("{}", sim::sweep::header(&spec));
                let line = sim::sweep::row(&spec, i);
                println!("{line}");
                if let Some(out) = out {
                    match spec.case(i) {
                        Ok(c) => {
                            let p = out.join(format!("case-{i}.toml"));
                            if let Err(e) = std::fs::create_dir_all(&out).and_then(|_| std::fs::write(&p, &c.text)) {
                                return bad(format!("cannot write {}: {e}", p.display()));
                            }
                            eprintln!(
                                "epwd: again with traces: epwd simulate --scenario {} --controller {} --out <dir>",
                                p.display(),
                                c.kind.name()
                            );
                        }
                        Err(e) => return bad(format!("{e:#}")),
                    }
                }
                let violated = line.rsplit(',').next().is_some_and(|v| v != "0");
                return if violated { ExitCode::FAILURE } else { ExitCode::SUCCESS };
            }
            let Some(out) = out else { return bad("--out is required".into()) };
            let t0 = std::time::Instant::now();
            match sim::sweep::run(&spec, &out, shard, !quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())) {
                Ok(s) => {
                    eprintln!("epwd: {} cases in {:.1} s on {} threads", s.cases, t0.elapsed().as_secs_f64(), rayon::current_num_threads());
                    report(&s, &out)
                }
                Err(e) => bad(format!("{e:#}")),
            }
        }
    }
}

/// `epwd commission`.
fn commission(
    stage: epwd::commission::Stage,
    config: Option<&std::path::Path>,
    interface: Option<String>,
    simulate: Option<&std::path::Path>,
    out: &std::path::Path,
    yes: bool,
    limits: epwd::commission::Limits,
) -> ExitCode {
    use epwd::commission::{Phase, Stage};
    let bad = |msg: String| {
        eprintln!("error: {msg}");
        ExitCode::from(EXIT_BAD_INPUT)
    };
    if let Err((k, why)) = limits.validate() {
        return bad(format!("`{k}`: {why}"));
    }
    let mut cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return bad(e.to_string()),
    };
    if let Some(i) = interface {
        cfg.can.interface = i;
    }
    if let Err(e) = std::fs::create_dir_all(out) {
        return bad(format!("cannot create {}: {e}", out.display()));
    }
    let how = match stage {
        Stage::Blocks => "the drive wheels OFF THE GROUND (the chair on blocks), nobody in it, nothing touching the wheels",
        Stage::Floor => {
            "the chair ON LEVEL FLOOR with 3 m clear all round, nobody in it (or its user, if the mass is to include them), the attendant beside it"
        }
    };
    eprintln!(
        "epwd commission, stage {}: {} s of motor tests within {} V, {} rad/s{}.",
        stage.name(),
        epwd::commission::program(stage).iter().map(|s| s.duration_s).sum::<f64>(),
        limits.max_voltage_v,
        limits.max_speed_rad_s,
        if stage == Stage::Floor { format!(" and {} m from the start", limits.max_distance_m) } else { String::new() }
    );
    eprintln!("It needs {how}. Any joystick deflection, fault or emergency stop ends it at once.");
    if simulate.is_none() && !yes {
        if !std::io::IsTerminal::is_terminal(&std::io::stdin()) {
            return bad("no terminal to confirm on: pass --yes once the chair is ready".into());
        }
        eprint!("Type yes to start: ");
        let mut line = String::new();
        if std::io::stdin().read_line(&mut line).is_err() || line.trim() != "yes" {
            eprintln!("epwd: not started");
            return ExitCode::FAILURE;
        }
    }
    let (log, phase, dropped) = if let Some(path) = simulate {
        let mut s = match Scenario::load(path) {
            Ok(s) => s,
            Err(e) => return bad(e.to_string()),
        };
        s.params = cfg.params;
        s.plant.insert("on_blocks".into(), toml::Value::Boolean(stage == Stage::Blocks));
        let setup = sim::lockstep::DaemonSetup { cycle: cfg.cycle, supervisor: cfg.supervisor, battery: cfg.battery };
        match epwd::commission::run_lockstep(&s, setup, epw_plant::PlantConfig::default(), stage, limits) {
            Ok((log, phase)) => (log, phase, 0),
            Err(e) => return bad(e.to_string()),
        }
    } else {
        let bus = match can_bus::SocketCanBus::open(&cfg.can.interface, &can_bus::SocketOptions { receive_ids: vec![], error_frames: true })
        {
            Ok(b) => b,
            Err(e) => {
                eprintln!("error: cannot open CAN interface {}: {e}", cfg.can.interface);
                return ExitCode::FAILURE;
            }
        };
        let (tx, rx) = std::sync::mpsc::sync_channel(64);
        let segments = epwd::commission::program(stage);
        let printer = std::thread::spawn(move || {
            for p in rx {
                match p {
                    epwd::commission::Progress::Segment { n, t_s } => {
                        eprintln!("epwd: {t_s:6.1} s  {}/{}: {}", n + 1, segments.len(), segments[n].name)
                    }
                    epwd::commission::Progress::Finished(phase) => eprintln!("epwd: ended: {phase:?}"),
                }
            }
        });
        let _ = epw_rt::set_fifo(cfg.realtime.priority);
        let (rec, phase) = epwd::commission::run_on_bus(&cfg, bus, stage, limits, tx);
        let _ = printer.join();
        let (log, dropped) = rec.log(&cfg.can.interface);
        (log, phase, dropped)
    };
    let log_path = out.join(format!("commission-{}.log", stage.name()));
    let json_path = out.join(format!("commission-{}.json", stage.name()));
    let (result, reason) = match phase {
        Phase::Done => ("done", serde_json::Value::Null),
        Phase::Aborted(a) => ("aborted", serde_json::json!({ "why": a.to_string(), "detail": a })),
        _ => ("unfinished", serde_json::Value::Null),
    };
    let summary = serde_json::json!({
        "stage": stage.name(), "result": result, "abort": reason, "limits": limits,
        "frames": log.lines().count(), "frames_not_recorded": dropped, "log": log_path.display().to_string(),
        "simulated": simulate.map(|p| p.display().to_string()),
    });
    if let Err(e) =
        std::fs::write(&log_path, &log).and_then(|_| std::fs::write(&json_path, serde_json::to_string_pretty(&summary).unwrap_or_default()))
    {
        eprintln!("error: cannot write into {}: {e}", out.display());
        return ExitCode::FAILURE;
    }
    println!("{}: {result}; {} frames in {}", stage.name(), log.lines().count(), log_path.display());
    match phase {
        Phase::Done => ExitCode::SUCCESS,
        Phase::Aborted(a) => {
            eprintln!("epwd: the test ended early: {a}");
            ExitCode::FAILURE
        }
        _ => ExitCode::FAILURE,
    }
}

/// `epwd identify`.
fn identify(
    logs: Vec<PathBuf>,
    blocks: Vec<PathBuf>,
    floor: Vec<PathBuf>,
    config: Option<&std::path::Path>,
    out: &std::path::Path,
    plots: Option<&std::path::Path>,
) -> ExitCode {
    use epwd::commission::{Stage, identify as id};
    let bad = |msg: String| {
        eprintln!("error: {msg}");
        ExitCode::from(EXIT_BAD_INPUT)
    };
    let cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return bad(e.to_string()),
    };
    let mut b = blocks;
    let mut f = floor;
    for l in logs {
        let name = l.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
        if name.contains("blocks") {
            b.push(l);
        } else if name.contains("floor") {
            f.push(l);
        } else {
            return bad(format!("{}: its name says neither blocks nor floor: pass it as --blocks or --floor", l.display()));
        }
    }
    let cpr = cfg.cycle.counts_per_rev;
    let read = |v: &[PathBuf], stage: Stage| v.iter().map(|p| id::read_log(p, stage, cpr)).collect::<anyhow::Result<Vec<_>>>();
    let (rb, rf) = match (read(&b, Stage::Blocks), read(&f, Stage::Floor)) {
        (Ok(rb), Ok(rf)) => (rb, rf),
        (Err(e), _) | (_, Err(e)) => return bad(format!("{e:#}")),
    };
    let ident = match id::identify(&rb, &rf, &cfg.params, cpr) {
        Ok(i) => i,
        Err(e) => return bad(format!("{e:#}")),
    };
    let text = id::params_toml(&ident);
    if let Err(e) = std::fs::write(out, &text) {
        eprintln!("error: cannot write {}: {e}", out.display());
        return ExitCode::FAILURE;
    }
    let json = out.with_extension("json");
    let _ = std::fs::write(&json, serde_json::to_string_pretty(&ident).unwrap_or_default());
    print!("{text}");
    if let Some(dir) = plots {
        match id::plots(&ident, &rb[0], rf.first(), &cfg.params, dir) {
            Ok(files) => eprintln!("epwd: {} plots in {}", files.len(), dir.display()),
            Err(e) => {
                eprintln!("error: {e:#}");
                return ExitCode::FAILURE;
            }
        }
    }
    eprintln!("epwd: wrote {} and {}; check it with: epwd check-config {}", out.display(), json.display(), out.display());
    ExitCode::SUCCESS
}

/// `epwd replay`.
fn replay(log: &std::path::Path, config: Option<&std::path::Path>, csv: Option<&std::path::Path>) -> ExitCode {
    use std::io::Write;
    let bad = |msg: String| {
        eprintln!("error: {msg}");
        ExitCode::from(EXIT_BAD_INPUT)
    };
    let cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return bad(e.to_string()),
    };
    let text = match std::fs::read_to_string(log) {
        Ok(t) => t,
        Err(e) => return bad(format!("cannot read {}: {e}", log.display())),
    };
    let mut out = match csv.map(std::fs::File::create).transpose() {
        Ok(f) => f.map(std::io::BufWriter::new),
        Err(e) => return bad(format!("cannot write the CSV: {e}")),
    };
    if let Some(o) = out.as_mut() {
        let _ = writeln!(o, "t_s,cycle,recorded_r_v,recorded_l_v,replayed_r_v,replayed_l_v,recorded_enable,replayed_enable");
    }
    let r = epwd::replay::replay(&text, &cfg, |d| {
        if let Some(o) = out.as_mut() {
            let _ = writeln!(
                o,
                "{:.6},{},{},{},{},{},{},{}",
                d.t_s, d.cycle, d.recorded_v[0], d.recorded_v[1], d.replayed_v[0], d.replayed_v[1], d.enable[0] as u8, d.enable[1] as u8
            );
        }
    });
    let r = match r {
        Ok(r) => r,
        Err(e) => return bad(format!("{}: {e:#}", log.display())),
    };
    if let Some(mut o) = out
        && o.flush().is_err()
    {
        eprintln!("error: cannot write the CSV");
    }
    println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
    if !r.from_start {
        eprintln!("epwd: the log begins after epwd started: the replay starts cold, so the first cycles may differ");
    }
    if r.close_to_reading > 0 {
        eprintln!(
            "epwd: {} inbound frames were logged within 50 µs before a command: which cycle read them is uncertain",
            r.close_to_reading
        );
    }
    if r.differing == 0 {
        eprintln!("epwd: all {} commands identical", r.cycles);
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "epwd: {} of {} commands differ, from {:.3} s; largest difference R {:.3} V, L {:.3} V",
            r.differing,
            r.cycles,
            r.first_difference_s.unwrap_or(0.0),
            r.max_abs_difference_v[0],
            r.max_abs_difference_v[1]
        );
        ExitCode::FAILURE
    }
}
