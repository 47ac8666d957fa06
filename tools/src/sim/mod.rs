//! The simulator: a scenario (the chair as believed and as it is, ground,
//! joystick timeline, disturbances, faults) run by the daemon's very scan
//! cycle against the plant emulator over the in-memory bus, in simulated
//! time ([`lockstep`]), and many such runs ([`sweep`]).

pub mod console;
pub mod lockstep;
pub mod output;
pub mod plots;
pub mod score;
pub mod sweep;
pub use epw_plant::scenario;

pub use epw_model::trace::Row;
pub use lockstep::{CycleStatus, DaemonSetup, Lockstep, Sample, SimRun, run, run_with};
pub use scenario::{Motor, Scenario, ScenarioError};
pub use score::{ControllerSummary, summarize};

use epw_control::ControllerKind;
use std::path::{Path, PathBuf};

/// What `epw simulate` produced.
#[derive(Debug)]
pub struct SimulateReport {
    /// One summary per controller, in the order run.
    pub summaries: Vec<ControllerSummary>,
    /// Every file written.
    pub files: Vec<PathBuf>,
    /// Wall time of the simulation alone (no output), s.
    pub simulate_wall_s: f64,
    /// Wall time of writing the output, s.
    pub output_wall_s: f64,
}

/// Runs the controllers through the scenario and writes CSV traces,
/// `summary.json` and the figures into `out_dir`, and with `candump` the
/// bus traffic of each run as a candump log on simulated time (one file for
/// one controller; `<stem>-<controller>.log` beside it for several).
/// `progress` receives one line per stage (the binary sends it to stderr).
/// `provenance` goes into `summary.json` as it is (`epwd::provenance::block`:
/// the version, commit and the scenario file's SHA-256).
pub fn simulate_to_dir(
    scenario: &Scenario,
    kinds: &[ControllerKind],
    out_dir: &Path,
    candump: Option<&Path>,
    provenance: &serde_json::Value,
    mcap: bool,
    mut progress: impl FnMut(&str),
) -> anyhow::Result<SimulateReport> {
    use anyhow::Context;
    std::fs::create_dir_all(out_dir).with_context(|| format!("cannot create output directory {}", out_dir.display()))?;
    let mut files = Vec::new();
    let t0 = std::time::Instant::now();
    let mut runs: Vec<SimRun> = Vec::with_capacity(kinds.len());
    let mut logs: Vec<Option<PathBuf>> = Vec::with_capacity(kinds.len());
    for &k in kinds {
        progress(&format!(
            "simulating {} ({} s at {} Hz, the scan cycle against the emulator)",
            k.name(),
            scenario.duration_s,
            scenario.control_rate_hz
        ));
        let setup = DaemonSetup::for_scenario(scenario, k);
        let run = match candump {
            None => {
                logs.push(None);
                run_with(scenario, setup, epw_plant::PlantConfig::default(), false, |_, _| {})?
            }
            Some(path) => {
                let path = if kinds.len() == 1 { path.to_path_buf() } else { candump_path_for(path, k) };
                let (run, lines) = output::run_with_candump(scenario, setup, &path)?;
                progress(&format!("wrote {} frames to {}", lines, path.display()));
                files.push(path.clone());
                logs.push(Some(path));
                run
            }
        };
        runs.push(run);
    }
    let simulate_wall_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let summaries: Vec<ControllerSummary> = runs.iter().map(|r| summarize(scenario, r)).collect();
    for r in &runs {
        let path = out_dir.join(format!("{}.csv", r.kind.name()));
        progress(&format!("writing {}", path.display()));
        let f = std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?;
        output::write_run_csv(std::io::BufWriter::new(f), r).with_context(|| format!("cannot write {}", path.display()))?;
        files.push(path);
    }
    if mcap {
        for (r, log) in runs.iter().zip(&logs) {
            let path = out_dir.join(format!("{}.mcap", r.kind.name()));
            progress(&format!("writing {}", path.display()));
            epw_mcap::write_run(&path, &r.rows, log.as_deref())?;
            files.push(path);
        }
    }
    let summary_path = out_dir.join("summary.json");
    let json = serde_json::json!({
        "scenario": scenario.name,
        "description": scenario.description,
        "duration_s": scenario.duration_s,
        "control_rate_hz": scenario.control_rate_hz,
        "substeps": scenario.substeps,
        "slope_deg": scenario.ground.slope_rad.to_degrees(),
        "simulator": "the scan cycle (supervisor, speed estimator, E2E, codecs) against the plant emulator over the in-memory bus",
        "world_differs_from_belief": scenario.world != scenario.params || !scenario.plant.is_empty(),
        "settle_band_fraction": score::SETTLE_FRACTION,
        "controllers": summaries,
        "provenance": provenance,
    });
    std::fs::write(&summary_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("cannot write {}", summary_path.display()))?;
    files.push(summary_path);
    progress("drawing figures");
    files.extend(plots::write_all(scenario, &runs, out_dir)?);
    Ok(SimulateReport { summaries, files, simulate_wall_s, output_wall_s: t1.elapsed().as_secs_f64() })
}

/// `<stem>-<controller>.<ext>` beside `path`.
fn candump_path_for(path: &Path, k: ControllerKind) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "bus".into());
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    path.with_file_name(format!("{stem}-{}{ext}", k.name()))
}
