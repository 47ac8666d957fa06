//! Writing a run: CSV traces, `summary.json`, and the terminal table.

use super::lockstep::{DaemonSetup, SimRun, run_with};
use super::score::ControllerSummary;
use epw_plant::scenario::Scenario;
use std::io::{self, Write};
use std::path::Path;

pub use epw_model::trace::{CSV_HEADER, write_csv};

/// The columns a simulated run adds to [`CSV_HEADER`]: what the daemon did.
pub const STATUS_HEADER: &str = "state,fault,enable,brake_r,brake_l,omega_est_r_rad_s,omega_est_l_rad_s,\
supply_v,battery_measured_v,battery_filtered_v,battery_level,speed_ratio,inhibit,profile";

/// A simulated run as CSV: the trace's columns, then [`STATUS_HEADER`]'s
/// (state and fault by name, Enable and brakes as 0/1).
pub fn write_run_csv(mut w: impl Write, run: &SimRun) -> io::Result<()> {
    writeln!(w, "{CSV_HEADER},{STATUS_HEADER}")?;
    let mut line = Vec::with_capacity(512);
    for (k, r) in run.rows.iter().enumerate() {
        line.clear();
        epw_model::trace::write_row(&mut line, r)?;
        if line.last() == Some(&b'\n') {
            line.pop();
        }
        w.write_all(&line)?;
        match run.status.get(k) {
            Some(s) => writeln!(
                w,
                ",{},{},{},{},{},{:.6},{:.6},{:.4},{:.4},{:.4},{},{:.4},{},{}",
                s.state.name(),
                s.fault.name(),
                u8::from(s.enable),
                u8::from(s.brake_applied[0]),
                u8::from(s.brake_applied[1]),
                s.omega_estimated_rad_s[0],
                s.omega_estimated_rad_s[1],
                s.supply_v,
                s.battery.measured_v,
                s.battery.filtered_v,
                s.battery.level.name(),
                s.battery.speed_fraction,
                s.inhibit.names().collect::<Vec<_>>().join("+"),
                s.profile
            )?,
            None => writeln!(w, ",,,,,,,,,,,,,,")?,
        }
    }
    w.flush()
}

/// Runs the scenario writing the bus traffic to `path` as a candump log
/// (`candump -l` format, simulated timestamps, interface `vcan0` so
/// canplayer can put it on the bench's bus). Returns the run and the
/// number of frames.
pub fn run_with_candump(s: &Scenario, setup: DaemonSetup, path: &Path) -> anyhow::Result<(SimRun, u64)> {
    use anyhow::Context;
    let f = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut out = io::BufWriter::new(f);
    let mut frames = 0u64;
    let mut line = String::with_capacity(64);
    let mut err: Option<io::Error> = None;
    let run = run_with(s, setup, epw_plant::PlantConfig::default(), true, |x, ls| {
        let t = x.plant.t_s;
        ls.drain_tap(|f| {
            line.clear();
            if can_proto::log::write_line(&mut line, t, "vcan0", f).is_ok() {
                frames += 1;
                if let Err(e) = out.write_all(line.as_bytes()).and_then(|_| out.write_all(b"\n"))
                    && err.is_none()
                {
                    err = Some(e);
                }
            }
        });
    })?;
    if let Some(e) = err {
        return Err(e).with_context(|| format!("cannot write {}", path.display()));
    }
    out.flush().with_context(|| format!("cannot write {}", path.display()))?;
    Ok((run, frames))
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
        "{:<13} {:>11} {:>13} {:>9} {:>12} {:>13} {:>9} {:>11} {:>10} {:>6}\n",
        "controller", "max settle", "max response", "settled", "RMS err", "dist RMS err", "ramp", "path drift", "energy", "sat"
    ));
    for c in summaries {
        let settled = c.transitions.iter().filter(|t| t.settling_time_s.is_some()).count();
        let dist_rms = if c.disturbances.is_empty() {
            0.0
        } else {
            (c.disturbances.iter().map(|d| d.rms_error_rad_s.powi(2)).sum::<f64>() / c.disturbances.len() as f64).sqrt()
        };
        s.push_str(&format!(
            "{:<13} {:>11} {:>13} {:>9} {:>12} {:>13} {:>9} {:>11} {:>10} {:>6}\n",
            c.controller,
            opt(c.max_settling_time_s, " s"),
            opt(c.max_response_time_s, " s"),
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

/// Per joystick transition and controller: the response time (stick
/// move to within 0.2 % of where the move ends), the tracking settle
/// (against the reference), and the peak fore-aft acceleration and jerk.
pub fn transition_table(summaries: &[ControllerSummary]) -> String {
    let mut s = String::new();
    let Some(first) = summaries.first() else {
        return s;
    };
    s.push_str(&format!("{:<16}", "transition"));
    for c in summaries {
        s.push_str(&format!(" {:>38}", format!("{}: response / settle, a, j", c.controller)));
    }
    s.push('\n');
    for (k, t) in first.transitions.iter().enumerate() {
        s.push_str(&format!("{:<16}", format!("{:>5.1} s → {}", t.t_s, t.to)));
        for c in summaries {
            let Some(m) = c.transitions.get(k) else { continue };
            s.push_str(&format!(
                " {:>38}",
                format!(
                    "{} / {}, {:.2} m/s², {:.1} m/s³",
                    opt(m.response_time_s, " s"),
                    opt(m.settling_time_s, " s"),
                    m.peak_accel_m_s2,
                    m.peak_jerk_m_s3
                )
            ));
        }
        s.push('\n');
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
