//! `epw`: the tools beside the chair's service: the lockstep simulator and
//! the sweeps, the simulator console, commissioning and identification,
//! replay of a recorded bus, and candump decoding and frame encoding. A thin
//! main that parses flags and calls the library; the service itself is
//! `epwd`, whose process holds only the chair.

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};
use epw_control::ControllerKind;
use epw_tools::sim::{self, Scenario};
use epwd::cli::{self, CliError};
use epwd::service::DaemonConfig;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "epw", version, about = "epw tools: simulator, sweeps, console, commissioning, replay and bus tools")]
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

#[derive(Subcommand)]
enum Command {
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
    /// for `epw identify`. With `--simulate SCENARIO` it runs against the
    /// emulated chair of that scenario in the lockstep simulator instead.
    Commission {
        /// Where the chair is.
        #[arg(long, value_enum)]
        stage: epw_tools::commission::Stage,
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
    /// Identify a chair's parameters from `epw commission` logs: writes a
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
    /// counter and CRC, from signal values: `epw encode Joystick Y=0.3`,
    /// `epw encode EmergencyStop Source=4 Reason=Button`. Signals not given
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The one-shot commands print to stdout, which may be a pipe that
    // closes early (`epw decode … | head`): they end quietly by the signal,
    // as cat does, instead of panicking in println!. The console keeps
    // SIGPIPE ignored.
    if !matches!(cli.command, Command::Console { .. }) {
        // SAFETY: restoring the default disposition of one signal at start-up, before any thread.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    cli::finish(dispatch(cli.command))
}

/// Each command to its function.
fn dispatch(command: Command) -> Result<ExitCode, CliError> {
    let failed = |e: anyhow::Error| CliError::failed(format!("{e:#}"));
    match command {
        Command::Sweep { action, spec, out, shard, case, quiet } => sweep(action, spec, out, shard, case, quiet),
        Command::Console { ui, data_dir } => {
            init_console_log();
            epw_console::run_sim(ui, data_dir, sim::console::engine_factory()).map_err(failed)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Commission { stage, config, interface, simulate, out, yes, max_voltage_v, max_speed_rad_s, max_distance_m } => {
            let mut limits = epw_tools::commission::Limits::for_stage(stage);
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
            print!("{}", epw_tools::encode::list());
            Ok(ExitCode::SUCCESS)
        }
        Command::Encode { message, assignments, counter, .. } => {
            let line = epw_tools::encode::encode_line(message.as_deref().unwrap_or_default(), &assignments, counter)
                .map_err(|e| CliError::input(e.to_string()))?;
            println!("{line}");
            Ok(ExitCode::SUCCESS)
        }
        Command::Decode { file, csv, quiet } => {
            let stats = epw_tools::decode::run(&file, csv.as_deref(), quiet).map_err(|e| CliError::input(format!("{e:#}")))?;
            Ok(if stats.has_errors() { ExitCode::FAILURE } else { ExitCode::SUCCESS })
        }
        Command::Simulate { scenario, out, controller, candump, no_shaping } => {
            let path = scenario;
            let scenario = Scenario::load(&path)
                .and_then(|mut s| {
                    if no_shaping {
                        s.shaping.enabled = false;
                    }
                    sim::lockstep::check_scenario(&s).map_err(|e| sim::ScenarioError { file: Some(path.clone()), ..e })?;
                    Ok(s)
                })
                .map_err(|e| CliError::input(e.to_string()))?;
            simulate(&scenario, controller, &out, candump.as_deref()).map_err(failed)?;
            Ok(ExitCode::SUCCESS)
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
    let report = sim::simulate_to_dir(scenario, &kinds, out, candump, |line| eprintln!("epw: {line}"))?;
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
        "epw: simulated in {:.1} ms, wrote {} files in {:.1} ms into {}",
        report.simulate_wall_s * 1e3,
        report.files.len(),
        report.output_wall_s * 1e3,
        out.display()
    );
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
) -> Result<ExitCode, CliError> {
    let bad = CliError::input;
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
        Ok(if s.cases_with_violations > 0 || s.errors > 0 { ExitCode::FAILURE } else { ExitCode::SUCCESS })
    };
    match action {
        Some(SweepAction::Merge { spec, out, shards }) => {
            let spec = match load(&spec) {
                Ok(s) => s,
                Err(e) => return Err(bad(e)),
            };
            match sim::sweep::merge(&spec, &shards, &out) {
                Ok(s) => report(&s, &out),
                Err(e) => Err(bad(format!("{e:#}"))),
            }
        }
        None => {
            let Some(spec_path) = spec else { return Err(bad("--spec is required".into())) };
            let spec = match load(&spec_path) {
                Ok(s) => s,
                Err(e) => return Err(bad(e)),
            };
            if let Some(i) = case {
                if i >= spec.cases {
                    return Err(bad(format!("--case {i}: the spec has {} cases", spec.cases)));
                }
                println!("{}", sim::sweep::header(&spec));
                let line = sim::sweep::row(&spec, i);
                println!("{line}");
                if let Some(out) = out {
                    match spec.case(i) {
                        Ok(c) => {
                            let p = out.join(format!("case-{i}.toml"));
                            if let Err(e) = std::fs::create_dir_all(&out).and_then(|_| std::fs::write(&p, &c.text)) {
                                return Err(bad(format!("cannot write {}: {e}", p.display())));
                            }
                            eprintln!(
                                "epw: again with traces: epw simulate --scenario {} --controller {} --out <dir>",
                                p.display(),
                                c.kind.name()
                            );
                        }
                        Err(e) => return Err(bad(format!("{e:#}"))),
                    }
                }
                let violated = line.rsplit(',').next().is_some_and(|v| v != "0");
                return Ok(if violated { ExitCode::FAILURE } else { ExitCode::SUCCESS });
            }
            let Some(out) = out else { return Err(bad("--out is required".into())) };
            let t0 = std::time::Instant::now();
            match sim::sweep::run(&spec, &out, shard, !quiet && std::io::IsTerminal::is_terminal(&std::io::stderr())) {
                Ok(s) => {
                    eprintln!("epw: {} cases in {:.1} s on {} threads", s.cases, t0.elapsed().as_secs_f64(), rayon::current_num_threads());
                    report(&s, &out)
                }
                Err(e) => Err(bad(format!("{e:#}"))),
            }
        }
    }
}

/// `epw commission`.
fn commission(
    stage: epw_tools::commission::Stage,
    config: Option<&std::path::Path>,
    interface: Option<String>,
    simulate: Option<&std::path::Path>,
    out: &std::path::Path,
    yes: bool,
    limits: epw_tools::commission::Limits,
) -> Result<ExitCode, CliError> {
    use epw_tools::commission::{Phase, Stage};
    let bad = CliError::input;
    if let Err((k, why)) = limits.validate() {
        return Err(bad(format!("`{k}`: {why}")));
    }
    let mut cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return Err(bad(e.to_string())),
    };
    if let Some(i) = interface {
        cfg.can.interface = i;
    }
    if let Err(e) = std::fs::create_dir_all(out) {
        return Err(bad(format!("cannot create {}: {e}", out.display())));
    }
    let how = match stage {
        Stage::Blocks => "the drive wheels OFF THE GROUND (the chair on blocks), nobody in it, nothing touching the wheels",
        Stage::Floor => {
            "the chair ON LEVEL FLOOR with 3 m clear all round, nobody in it (or its user, if the mass is to include them), the attendant beside it"
        }
    };
    eprintln!(
        "epw commission, stage {}: {} s of motor tests within {} V, {} rad/s{}.",
        stage.name(),
        epw_tools::commission::program(stage).iter().map(|s| s.duration_s).sum::<f64>(),
        limits.max_voltage_v,
        limits.max_speed_rad_s,
        if stage == Stage::Floor { format!(" and {} m from the start", limits.max_distance_m) } else { String::new() }
    );
    eprintln!("It needs {how}. Any joystick deflection, fault or emergency stop ends it at once.");
    if simulate.is_none() && !yes {
        if !std::io::IsTerminal::is_terminal(&std::io::stdin()) {
            return Err(bad("no terminal to confirm on: pass --yes once the chair is ready".into()));
        }
        eprint!("Type yes to start: ");
        let mut line = String::new();
        if std::io::stdin().read_line(&mut line).is_err() || line.trim() != "yes" {
            eprintln!("epw: not started");
            return Ok(ExitCode::FAILURE);
        }
    }
    let (log, phase, dropped) = if let Some(path) = simulate {
        let mut s = match Scenario::load(path) {
            Ok(s) => s,
            Err(e) => return Err(bad(e.to_string())),
        };
        s.params = cfg.params;
        s.plant.insert("on_blocks".into(), toml::Value::Boolean(stage == Stage::Blocks));
        let setup = sim::lockstep::DaemonSetup { cycle: cfg.cycle, supervisor: cfg.supervisor, battery: cfg.battery, profiles: None };
        match epw_tools::commission::run_lockstep(&s, setup, epw_plant::PlantConfig::default(), stage, limits) {
            Ok((log, phase)) => (log, phase, 0),
            Err(e) => return Err(bad(e.to_string())),
        }
    } else {
        let bus = match can_bus::SocketCanBus::open(&cfg.can.interface, &can_bus::SocketOptions { receive_ids: vec![], error_frames: true })
        {
            Ok(b) => b,
            Err(e) => {
                return Err(CliError::failed(format!("cannot open CAN interface {}: {e}", cfg.can.interface)));
            }
        };
        let (tx, rx) = std::sync::mpsc::sync_channel(64);
        let segments = epw_tools::commission::program(stage);
        let printer = std::thread::spawn(move || {
            for p in rx {
                match p {
                    epw_tools::commission::Progress::Segment { n, t_s } => {
                        eprintln!("epw: {t_s:6.1} s  {}/{}: {}", n + 1, segments.len(), segments[n].name)
                    }
                    epw_tools::commission::Progress::Finished(phase) => eprintln!("epw: ended: {phase:?}"),
                }
            }
        });
        let _ = epw_rt::set_fifo(cfg.realtime.priority);
        let (rec, phase) = epw_tools::commission::run_on_bus(&cfg, bus, stage, limits, tx);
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
        return Err(CliError::failed(format!("cannot write into {}: {e}", out.display())));
    }
    println!("{}: {result}; {} frames in {}", stage.name(), log.lines().count(), log_path.display());
    Ok(match phase {
        Phase::Done => ExitCode::SUCCESS,
        Phase::Aborted(a) => {
            eprintln!("epw: the test ended early: {a}");
            ExitCode::FAILURE
        }
        _ => ExitCode::FAILURE,
    })
}

/// `epw identify`.
fn identify(
    logs: Vec<PathBuf>,
    blocks: Vec<PathBuf>,
    floor: Vec<PathBuf>,
    config: Option<&std::path::Path>,
    out: &std::path::Path,
    plots: Option<&std::path::Path>,
) -> Result<ExitCode, CliError> {
    use epw_tools::commission::{Stage, identify as id};
    let bad = CliError::input;
    let cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return Err(bad(e.to_string())),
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
            return Err(bad(format!("{}: its name says neither blocks nor floor: pass it as --blocks or --floor", l.display())));
        }
    }
    let cpr = cfg.cycle.counts_per_rev;
    let read = |v: &[PathBuf], stage: Stage| v.iter().map(|p| id::read_log(p, stage, cpr)).collect::<anyhow::Result<Vec<_>>>();
    let (rb, rf) = match (read(&b, Stage::Blocks), read(&f, Stage::Floor)) {
        (Ok(rb), Ok(rf)) => (rb, rf),
        (Err(e), _) | (_, Err(e)) => return Err(bad(format!("{e:#}"))),
    };
    let ident = match id::identify(&rb, &rf, &cfg.params, cpr) {
        Ok(i) => i,
        Err(e) => return Err(bad(format!("{e:#}"))),
    };
    let text = id::params_toml(&ident);
    if let Err(e) = std::fs::write(out, &text) {
        return Err(CliError::failed(format!("cannot write {}: {e}", out.display())));
    }
    let json = out.with_extension("json");
    let _ = std::fs::write(&json, serde_json::to_string_pretty(&ident).unwrap_or_default());
    print!("{text}");
    if let Some(dir) = plots {
        match id::plots(&ident, &rb[0], rf.first(), &cfg.params, dir) {
            Ok(files) => eprintln!("epw: {} plots in {}", files.len(), dir.display()),
            Err(e) => {
                return Err(CliError::failed(format!("{e:#}")));
            }
        }
    }
    eprintln!("epw: wrote {} and {}; check it with: epwd check-config {}", out.display(), json.display(), out.display());
    Ok(ExitCode::SUCCESS)
}

/// `epw replay`.
fn replay(log: &std::path::Path, config: Option<&std::path::Path>, csv: Option<&std::path::Path>) -> Result<ExitCode, CliError> {
    use std::io::Write;
    let bad = CliError::input;
    let cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return Err(bad(e.to_string())),
    };
    let text = match std::fs::read_to_string(log) {
        Ok(t) => t,
        Err(e) => return Err(bad(format!("cannot read {}: {e}", log.display()))),
    };
    let mut out = match csv.map(std::fs::File::create).transpose() {
        Ok(f) => f.map(std::io::BufWriter::new),
        Err(e) => return Err(bad(format!("cannot write the CSV: {e}"))),
    };
    if let Some(o) = out.as_mut() {
        let _ = writeln!(o, "t_s,cycle,recorded_r_v,recorded_l_v,replayed_r_v,replayed_l_v,recorded_enable,replayed_enable");
    }
    let r = epw_tools::replay::replay(&text, &cfg, |d| {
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
        Err(e) => return Err(bad(format!("{}: {e:#}", log.display()))),
    };
    if let Some(mut o) = out
        && o.flush().is_err()
    {
        eprintln!("error: cannot write the CSV");
    }
    println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
    if !r.from_start {
        eprintln!("epw: the log begins after epwd started: the replay starts cold, so the first cycles may differ");
    }
    if r.close_to_reading > 0 {
        eprintln!(
            "epw: {} inbound frames were logged within 50 µs before a command: which cycle read them is uncertain",
            r.close_to_reading
        );
    }
    if r.differing == 0 {
        eprintln!("epw: all {} commands identical", r.cycles);
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!(
            "epw: {} of {} commands differ, from {:.3} s; largest difference R {:.3} V, L {:.3} V",
            r.differing,
            r.cycles,
            r.first_difference_s.unwrap_or(0.0),
            r.max_abs_difference_v[0],
            r.max_abs_difference_v[1]
        );
        Ok(ExitCode::FAILURE)
    }
}
