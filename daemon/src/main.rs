//! `epwd`: a thin main that parses flags and calls the library.

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};
use epwd::control::ControllerKind;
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

#[derive(Subcommand)]
enum Command {
    /// Run a scenario against the model plant in simulated time and write
    /// CSV traces, summary.json and the paper's figures.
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
}

/// Exit status for a refused input file or flag.
const EXIT_BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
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
        Command::Simulate { scenario, out, controller } => {
            let scenario = match Scenario::load(&scenario) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(EXIT_BAD_INPUT);
                }
            };
            match simulate(&scenario, controller, &out) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

fn simulate(scenario: &Scenario, which: Which, out: &std::path::Path) -> Result<()> {
    let kinds: Vec<ControllerKind> = match which {
        Which::All => ControllerKind::ALL.to_vec(),
        Which::OpenLoop => vec![ControllerKind::OpenLoop],
        Which::Clf => vec![ControllerKind::Clf],
        Which::ClfObserver => vec![ControllerKind::ClfObserver],
    };
    let report = sim::simulate_to_dir(scenario, &kinds, out, |line| eprintln!("epwd: {line}"))?;
    println!("scenario {} ({} s, slope {:.2}°)", scenario.name, scenario.duration_s, scenario.ground.slope_rad.to_degrees());
    print!("{}", sim::output::table(&report.summaries));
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
