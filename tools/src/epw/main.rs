//! `epw`: the tools beside the chair's service: the lockstep simulator and
//! the sweeps, the simulator console, commissioning and identification,
//! replay of a recorded bus, and candump decoding and frame encoding. A thin
//! main that parses flags and calls the library; the service itself is
//! `epwd`, whose process holds only the chair.

use anyhow::Result;
use clap::Parser;
use epw_tools::args::{Cli, Command};
use epw_tools::sim::{self, Scenario};
use epwd::cli::{self, CliError};
use std::process::ExitCode;

mod commission;
mod replay;
mod simulate;
mod sweep;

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
        Command::Sweep { action, spec, out, shard, case, mcap, quiet, expect, write_expected } => {
            sweep::sweep(action, spec, out, shard, case, quiet, sweep::Expectation { expect, write: write_expected, mcap })
        }
        Command::Console { ui, data_dir } => {
            init_console_log();
            epw_console::run_sim(ui, data_dir, sim::console::engine_factory()).map_err(failed)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Commission { stage, config, interface, simulate, out, yes, mcap, max_voltage_v, max_speed_rad_s, max_distance_m } => {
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
            commission::commission(
                stage,
                config.as_deref(),
                interface,
                simulate.as_deref(),
                commission::Outputs { out: &out, mcap },
                yes,
                limits,
            )
        }
        Command::Identify { logs, blocks, floor, config, out, plots } => {
            commission::identify(logs, blocks, floor, config.as_deref(), &out, plots.as_deref())
        }
        Command::CommissionSweep { chairs, seed, spread, max_jitter_ms, out } => {
            commission::commission_sweep(chairs, seed, spread, max_jitter_ms, &out)
        }
        Command::Replay { log, config, csv, mcap, format } => {
            replay::replay(&log, config.as_deref(), csv.as_deref(), mcap.as_deref(), format)
        }
        Command::Manpages { out } => {
            let files = epw_tools::docs_gen::write_manpages(&out).map_err(failed)?;
            eprintln!("epw: {} man pages in {}", files.len(), out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Completions { shell, bin } => {
            let script = epw_tools::docs_gen::completions(shell, &bin).map_err(|e| CliError::input(format!("{e:#}")))?;
            std::io::Write::write_all(&mut std::io::stdout(), &script).map_err(|e| CliError::failed(e.to_string()))?;
            Ok(ExitCode::SUCCESS)
        }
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
        Command::Simulate { scenario, out, controller, candump, no_shaping, mcap } => {
            let path = scenario;
            let mut scenario = Scenario::load(&path).map_err(|e| CliError::input(e.to_string()))?;
            if no_shaping {
                scenario.shaping.enabled = false;
            }
            simulate::simulate(&scenario, &path, controller, &out, candump.as_deref(), mcap).map_err(failed)?;
            Ok(ExitCode::SUCCESS)
        }
    }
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
