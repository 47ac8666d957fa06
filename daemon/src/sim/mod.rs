//! The lockstep simulator: a scenario (parameters, ground, joystick
//! timeline, disturbances) run against the `epw-model` plant in simulated
//! time, with the very controller and shaper code the daemon runs.

pub mod metrics;
pub mod output;
pub mod plots;
pub use epw_control::sim::{runner, scenario};

pub use epw_model::trace::Row;
pub use metrics::{ControllerSummary, summarize};
pub use runner::{SimRun, run};
pub use scenario::{Motor, Scenario, ScenarioError};

use crate::control::ControllerKind;
use std::path::{Path, PathBuf};

/// What `epwd simulate` produced.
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
/// `summary.json` and the figures into `out_dir`. `progress` receives one
/// line per stage (the binary sends it to stderr).
pub fn simulate_to_dir(
    scenario: &Scenario,
    kinds: &[ControllerKind],
    out_dir: &Path,
    mut progress: impl FnMut(&str),
) -> anyhow::Result<SimulateReport> {
    use anyhow::Context;
    std::fs::create_dir_all(out_dir).with_context(|| format!("cannot create output directory {}", out_dir.display()))?;
    let t0 = std::time::Instant::now();
    let runs: Vec<SimRun> = kinds
        .iter()
        .map(|&k| {
            progress(&format!("simulating {} ({} s at {} Hz)", k.name(), scenario.duration_s, scenario.control_rate_hz));
            run(scenario, k)
        })
        .collect();
    let simulate_wall_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let summaries: Vec<ControllerSummary> = runs.iter().map(|r| summarize(scenario, r)).collect();
    let mut files = Vec::new();
    for r in &runs {
        let path = out_dir.join(format!("{}.csv", r.kind.name()));
        progress(&format!("writing {}", path.display()));
        let f = std::fs::File::create(&path).with_context(|| format!("cannot write {}", path.display()))?;
        output::write_csv(std::io::BufWriter::new(f), &r.rows).with_context(|| format!("cannot write {}", path.display()))?;
        files.push(path);
    }
    let summary_path = out_dir.join("summary.json");
    let json = serde_json::json!({
        "scenario": scenario.name,
        "description": scenario.description,
        "duration_s": scenario.duration_s,
        "control_rate_hz": scenario.control_rate_hz,
        "substeps": scenario.substeps,
        "slope_deg": scenario.ground.slope_rad.to_degrees(),
        "settle_band_fraction": metrics::SETTLE_FRACTION,
        "controllers": summaries,
    });
    std::fs::write(&summary_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("cannot write {}", summary_path.display()))?;
    files.push(summary_path);
    progress("drawing figures");
    files.extend(plots::write_all(scenario, &runs, out_dir)?);
    Ok(SimulateReport { summaries, files, simulate_wall_s, output_wall_s: t1.elapsed().as_secs_f64() })
}
