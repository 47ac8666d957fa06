//! `epw simulate`: a scenario in simulated time, its table and files.

use anyhow::Result;
use epw_control::ControllerKind;
use epw_tools::args::Which;
use epw_tools::sim::{self, Scenario};

/// `epw simulate`; `scenario_path` is the file the scenario was read
/// from (its SHA-256 goes into summary.json).
pub fn simulate(
    scenario: &Scenario,
    scenario_path: &std::path::Path,
    which: Which,
    out: &std::path::Path,
    candump: Option<&std::path::Path>,
    mcap: bool,
) -> Result<()> {
    let kinds: Vec<ControllerKind> = match which {
        Which::All => ControllerKind::ALL.to_vec(),
        Which::OpenLoop => vec![ControllerKind::OpenLoop],
        Which::Clf => vec![ControllerKind::Clf],
        Which::ClfObserver => vec![ControllerKind::ClfObserver],
    };
    let sha = epwd::provenance::sha256_file(scenario_path)?;
    let provenance = epwd::provenance::block(&[("scenario", &sha)]);
    let report = sim::simulate_to_dir(scenario, &kinds, out, candump, &provenance, mcap, |line| eprintln!("epw: {line}"))?;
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
