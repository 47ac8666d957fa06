//! Writing a run: CSV traces, `summary.json`, and the terminal table.

use super::metrics::ControllerSummary;

pub use epw_model::trace::{CSV_HEADER, write_csv};

fn opt(v: Option<f64>, unit: &str) -> String {
    match v {
        Some(v) => format!("{v:.3}{unit}"),
        None => "never".into(),
    }
}

/// The comparison table printed to the terminal.
pub fn table(summaries: &[ControllerSummary]) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:<13} {:>11} {:>9} {:>12} {:>13} {:>9} {:>11} {:>10} {:>6}\n",
        "controller", "max settle", "settled", "RMS err", "dist RMS err", "ramp", "path drift", "energy", "sat"
    ));
    for c in summaries {
        let settled = c.transitions.iter().filter(|t| t.settling_time_s.is_some()).count();
        let dist_rms = if c.disturbances.is_empty() {
            0.0
        } else {
            (c.disturbances.iter().map(|d| d.rms_error_rad_s.powi(2)).sum::<f64>() / c.disturbances.len() as f64).sqrt()
        };
        s.push_str(&format!(
            "{:<13} {:>11} {:>9} {:>12} {:>13} {:>9} {:>11} {:>10} {:>6}\n",
            c.controller,
            opt(c.max_settling_time_s, " s"),
            format!("{settled}/{}", c.transitions.len()),
            format!("{:.5} r/s", c.rms_error_rad_s),
            format!("{:.5} r/s", dist_rms),
            opt(c.ramp_angle_deg, "°"),
            format!("{:.3} m", c.path_deviation_max_m),
            format!("{:.2} kJ", c.energy_net_j / 1000.0),
            format!("{:.1}%", 100.0 * c.saturated_fraction),
        ));
    }
    s
}

/// The disturbance comparison: each controller's RMS error per disturbance
/// and its ratio to open-loop's.
pub fn disturbance_table(summaries: &[ControllerSummary]) -> String {
    let mut s = String::new();
    let Some(base) = summaries.iter().find(|c| c.controller == "open-loop") else {
        return s;
    };
    s.push_str(&format!("{:<28}", "disturbance"));
    for c in summaries {
        s.push_str(&format!(" {:>22}", c.controller));
    }
    s.push('\n');
    for (k, d) in base.disturbances.iter().enumerate() {
        s.push_str(&format!("{:<28}", format!("{:?} {:+.1} N·m {:.1}–{:.1} s", d.motor, d.torque_nm, d.start_s, d.start_s + d.duration_s)));
        for c in summaries {
            let e = c.disturbances[k].rms_error_rad_s;
            let ratio = d.rms_error_rad_s / e.max(1e-12);
            s.push_str(&format!(" {:>22}", format!("{e:.5} r/s (OL/x {ratio:.1})")));
        }
        s.push('\n');
    }
    s
}
