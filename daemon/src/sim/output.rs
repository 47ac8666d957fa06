//! Writing a run: CSV traces, `summary.json`, and the terminal table.

use super::metrics::ControllerSummary;
use super::runner::Row;
use epw_model::{L, R};
use std::io::{self, Write};

/// The CSV header, shared with the plant emulator's trace.
pub const CSV_HEADER: &str = "t_s,yref_r_rad_s,omega_r_rad_s,error_r_rad_s,voltage_r_v,current_r_a,torque_r_nm,\
yref_l_rad_s,omega_l_rad_s,error_l_rad_s,voltage_l_v,current_l_a,torque_l_nm,\
v_m_s,phidot_rad_s,x_m,y_m,z_m,heading_rad,x_ref_m,y_ref_m,disturbance_r_nm,disturbance_l_nm,battery_power_w";

/// Writes rows as CSV with [`CSV_HEADER`].
pub fn write_csv(mut w: impl Write, rows: &[Row]) -> io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for r in rows {
        let e = r.error_rad_s();
        writeln!(
            w,
            "{:.4},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{:.6},{:.6},{:.5},{:.5},{:.5},{:.6},{:.5},{:.5},{:.3},{:.3},{:.3}",
            r.t_s,
            r.yref_rad_s[R],
            r.omega_rad_s[R],
            e[R],
            r.voltage_v[R],
            r.current_a[R],
            r.torque_nm[R],
            r.yref_rad_s[L],
            r.omega_rad_s[L],
            e[L],
            r.voltage_v[L],
            r.current_a[L],
            r.torque_nm[L],
            r.v_m_s,
            r.phidot_rad_s,
            r.pos_m[0],
            r.pos_m[1],
            r.pos_m[2],
            r.heading_rad,
            r.ref_pos_m[0],
            r.ref_pos_m[1],
            r.disturbance_nm[R],
            r.disturbance_nm[L],
            r.battery_power_w,
        )?;
    }
    w.flush()
}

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
