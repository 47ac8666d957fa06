//! `epw commission` and `epw identify`: the test program on the chair (or
//! its emulated twin) and the parameters from its logs.

use epw_tools::sim::{self, Scenario};
use epwd::cli::CliError;
use epwd::service::DaemonConfig;
use std::path::PathBuf;
use std::process::ExitCode;

/// Where `epw commission` writes, and in which forms.
pub struct Outputs<'a> {
    /// The directory: commission-<stage>.log and .json.
    pub out: &'a std::path::Path,
    /// Also the log as MCAP (`commission-<stage>.mcap`).
    pub mcap: bool,
}

/// `epw commission`.
pub fn commission(
    stage: epw_tools::commission::Stage,
    config: Option<&std::path::Path>,
    interface: Option<String>,
    simulate: Option<&std::path::Path>,
    outputs: Outputs<'_>,
    yes: bool,
    limits: epw_tools::commission::Limits,
) -> Result<ExitCode, CliError> {
    use epw_tools::commission::{Phase, Stage};
    let bad = CliError::input;
    let out = outputs.out;
    if let Err(e) = limits.validate() {
        return Err(bad(e.to_string()));
    }
    let mut cfg = match DaemonConfig::load(config) {
        Ok(c) => c,
        Err(e) => return Err(bad(e.to_string())),
    };
    if let Some(i) = interface {
        cfg.can.interface = i;
    }
    if cfg.drives.protocol == epw_cycle::cia402::DriveProtocol::Cia402 {
        return Err(bad(
            "`drives.protocol = \"cia402\"`: epw commission identifies the armature by the voltages it applies; a CiA 402 drive closes its own current loop, and its motor is commissioned with its vendor's tool (docs/can-protocol.md, \"What an integrator must set\")".into(),
        ));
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
        s.plant.on_blocks = Some(stage == Stage::Blocks);
        let setup = sim::lockstep::DaemonSetup {
            cycle: cfg.cycle,
            supervisor: cfg.supervisor,
            battery: cfg.battery,
            profiles: None,
            inputs: cfg.inputs,
            seating: cfg.seating,
            drives: cfg.drives,
        };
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
    if outputs.mcap {
        let p = log_path.with_extension("mcap");
        epw_mcap::write_bus(&p, &log, &[]).map_err(|e| CliError::failed(format!("{e:#}")))?;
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
pub fn identify(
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

/// `epw commission-sweep`.
pub fn commission_sweep(chairs: u64, seed: u64, spread: f64, max_jitter_ms: f64, out: &std::path::Path) -> Result<ExitCode, CliError> {
    use epw_tools::commission::sweep;
    let space = sweep::Space { spread, max_jitter_ms };
    if let Err(e) = space.check(chairs) {
        return Err(CliError::input(format!("--chairs, --spread, --max-jitter-ms: {e}")));
    }
    if let Err(e) = std::fs::create_dir_all(out) {
        return Err(CliError::input(format!("cannot create {}: {e}", out.display())));
    }
    let t0 = std::time::Instant::now();
    let all = sweep::run(seed, chairs, space, out).map_err(|e| CliError::input(format!("{e:#}")))?;
    let (results, failed): (Vec<_>, Vec<_>) = all.into_iter().partition(|r| r.is_ok());
    let results: Vec<sweep::ChairResult> = results.into_iter().flatten().collect();
    let failed: Vec<String> = failed.into_iter().filter_map(|r| r.err()).collect();
    let summary = sweep::summarize(&results);
    let csv = out.join("chairs.csv");
    std::fs::write(&csv, sweep::csv(&results)).map_err(|e| CliError::failed(format!("cannot write {}: {e}", csv.display())))?;
    print!("{}", sweep::report(&results, &failed, &summary));
    eprintln!("epw: {chairs} chairs in {:.1} s; rows in {}", t0.elapsed().as_secs_f64(), csv.display());
    Ok(if failed.is_empty() { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}
