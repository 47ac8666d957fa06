//! The paper's figures as SVG (plotters): Figures 4 and 5 (desired,
//! open-loop and CLF wheel speeds and their errors per wheel, with a zoom on
//! a disturbance), Figure 6 (2-D path and 3-D trajectory), and voltage,
//! current and torque over time.

use super::lockstep::SimRun;
use super::scenario::Scenario;
use epw_model::{L, R};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

type Series = (String, RGBColor, Vec<(f64, f64)>);

/// Colours per controller, and for the reference.
const REF_COLOR: RGBColor = RGBColor(0, 0, 0);
const COLORS: [RGBColor; 3] = [RGBColor(214, 39, 40), RGBColor(31, 119, 180), RGBColor(44, 160, 44)];

/// Points kept per series: enough for a 40 s run to look continuous.
const MAX_POINTS: usize = 4000;

fn decimated<'a>(run: &'a SimRun, t0: f64, t1: f64) -> impl Iterator<Item = &'a super::Row> + 'a {
    let n = run.rows.iter().filter(|r| r.t_s >= t0 && r.t_s <= t1).count();
    let step = n.div_ceil(MAX_POINTS).max(1);
    run.rows.iter().filter(move |r| r.t_s >= t0 && r.t_s <= t1).step_by(step)
}

fn bounds(series: &[Series]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (_, _, pts) in series {
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        return (0.0, 1.0, 0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    (x0, x1, y0 - pad, y1 + pad)
}

fn panel(area: &DrawingArea<SVGBackend, Shift>, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> anyhow::Result<()> {
    let (x0, x1, y0, y1) = bounds(series);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart.configure_mesh().x_desc(x_label).y_desc(y_label).light_line_style(WHITE.mix(0.0)).draw()?;
    for (name, color, pts) in series {
        let c = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

fn wheel_series(runs: &[SimRun], wheel: usize, t0: f64, t1: f64, error: bool) -> Vec<Series> {
    let mut v = Vec::new();
    if !error && let Some(first) = runs.first() {
        v.push(("desired".to_string(), REF_COLOR, decimated(first, t0, t1).map(|r| (r.t_s, r.yref_rad_s[wheel])).collect()));
    }
    for (k, run) in runs.iter().enumerate() {
        let pts = decimated(run, t0, t1).map(|r| (r.t_s, if error { r.error_rad_s()[wheel] } else { r.omega_rad_s[wheel] })).collect();
        v.push((run.kind.name().to_string(), COLORS[k % 3], pts));
    }
    v
}

/// Figure 4 (left wheel) or 5 (right wheel): (a) speeds, (b) errors, (c) and
/// (d) the same zoomed on the first disturbance of that wheel.
fn wheel_figure(s: &Scenario, runs: &[SimRun], wheel: usize, path: &Path, title: &str) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1400, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(450);
    let (a, b) = top.split_horizontally(700);
    let (c, d) = bottom.split_horizontally(700);
    let t_end = s.duration_s;
    panel(&a, &format!("{title} (a) wheel speed"), "t (s)", "ω (rad/s)", &wheel_series(runs, wheel, 0.0, t_end, false))?;
    panel(&b, &format!("{title} (b) error ω_ref − ω"), "t (s)", "error (rad/s)", &wheel_series(runs, wheel, 0.0, t_end, true))?;
    let motor = if wheel == R { super::Motor::R } else { super::Motor::L };
    let zoom = s
        .disturbances
        .iter()
        .find(|d| d.motor == motor)
        .map(|d| ((d.start_s - 0.5).max(0.0), (d.end_s() + 1.0).min(t_end)))
        .unwrap_or((0.0, t_end.min(5.0)));
    panel(&c, &format!("{title} (c) zoom on disturbance"), "t (s)", "ω (rad/s)", &wheel_series(runs, wheel, zoom.0, zoom.1, false))?;
    panel(
        &d,
        &format!("{title} (d) zoom on disturbance error"),
        "t (s)",
        "error (rad/s)",
        &wheel_series(runs, wheel, zoom.0, zoom.1, true),
    )?;
    root.present()?;
    Ok(())
}

/// Figure 6: (a) xy path with the reference path, (b) 3-D trajectory.
fn path_figure(runs: &[SimRun], path: &Path) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1400, 650)).into_drawing_area();
    root.fill(&WHITE)?;
    let (a, b) = root.split_horizontally(700);
    let mut series = Vec::new();
    if let Some(first) = runs.first() {
        series.push((
            "reference".to_string(),
            REF_COLOR,
            decimated(first, 0.0, f64::INFINITY).map(|r| (r.ref_pos_m[0], r.ref_pos_m[1])).collect(),
        ));
    }
    for (k, run) in runs.iter().enumerate() {
        series.push((
            run.kind.name().to_string(),
            COLORS[k % 3],
            decimated(run, 0.0, f64::INFINITY).map(|r| (r.pos_m[0], r.pos_m[1])).collect(),
        ));
    }
    // Equal axes for the plan view.
    let (x0, x1, y0, y1) = bounds(&series);
    let span = (x1 - x0).max(y1 - y0) * 0.55;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let mut chart = ChartBuilder::on(&a)
        .caption("Fig. 6 (a) path on the xy plane", ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(56)
        .build_cartesian_2d((cx - span)..(cx + span), (cy - span)..(cy + span))?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").draw()?;
    for (name, color, pts) in &series {
        let c = *color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;

    let pts3: Vec<Vec<(f64, f64, f64)>> =
        runs.iter().map(|run| decimated(run, 0.0, f64::INFINITY).map(|r| (r.pos_m[0], r.pos_m[2], r.pos_m[1])).collect()).collect();
    let zmax = pts3.iter().flatten().fold(0.0f64, |m, p| m.max(p.1.abs())).max(0.01);
    let mut c3 = ChartBuilder::on(&b).caption("Fig. 6 (b) trajectory in xyz (z up)", ("sans-serif", 16)).margin(8).build_cartesian_3d(
        (cx - span)..(cx + span),
        (-zmax * 1.1)..(zmax * 1.1),
        (cy - span)..(cy + span),
    )?;
    c3.with_projection(|mut p| {
        p.pitch = 0.45;
        p.yaw = 0.6;
        p.scale = 0.8;
        p.into_matrix()
    });
    c3.configure_axes().draw()?;
    for (k, pts) in pts3.iter().enumerate() {
        let c = COLORS[k % 3];
        c3.draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))?
            .label(runs[k].kind.name())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
    }
    c3.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}

/// Voltage, current and torque per motor, and the chair's linear and
/// rotation velocity.
fn electrical_figure(runs: &[SimRun], path: &Path) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1400, 1300)).into_drawing_area();
    root.fill(&WHITE)?;
    let rows = root.split_evenly((4, 2));
    type Pick = fn(&super::Row, usize) -> f64;
    let quantities: [(&str, &str, Pick); 3] = [
        ("voltage", "u (V)", |r, w| r.voltage_v[w]),
        ("current", "i (A)", |r, w| r.current_a[w]),
        ("torque k·i", "τ (N·m)", |r, w| r.torque_nm[w]),
    ];
    for (q, (name, unit, pick)) in quantities.iter().enumerate() {
        for (col, (wheel, wname)) in [(R, "right"), (L, "left")].into_iter().enumerate() {
            let series: Vec<Series> = runs
                .iter()
                .enumerate()
                .map(|(k, run)| {
                    (
                        run.kind.name().to_string(),
                        COLORS[k % 3],
                        decimated(run, 0.0, f64::INFINITY).map(|r| (r.t_s, pick(r, wheel))).collect(),
                    )
                })
                .collect();
            panel(&rows[q * 2 + col], &format!("{wname} motor {name}"), "t (s)", unit, &series)?;
        }
    }
    let lin: Vec<Series> = runs
        .iter()
        .enumerate()
        .map(|(k, run)| {
            (run.kind.name().to_string(), COLORS[k % 3], decimated(run, 0.0, f64::INFINITY).map(|r| (r.t_s, r.v_m_s)).collect())
        })
        .collect();
    panel(&rows[6], "linear velocity ν", "t (s)", "ν (m/s)", &lin)?;
    let rot: Vec<Series> = runs
        .iter()
        .enumerate()
        .map(|(k, run)| {
            (run.kind.name().to_string(), COLORS[k % 3], decimated(run, 0.0, f64::INFINITY).map(|r| (r.t_s, r.phidot_rad_s)).collect())
        })
        .collect();
    panel(&rows[7], "rotation velocity ψ̇", "t (s)", "ψ̇ (rad/s)", &rot)?;
    root.present()?;
    Ok(())
}

/// Writes every figure into `dir`; returns the files written.
pub fn write_all(s: &Scenario, runs: &[SimRun], dir: &Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
    let files = [
        dir.join("fig4_left_wheel.svg"),
        dir.join("fig5_right_wheel.svg"),
        dir.join("fig6_path.svg"),
        dir.join("voltage_current_torque.svg"),
    ];
    wheel_figure(s, runs, L, &files[0], "Fig. 4 left wheel")?;
    wheel_figure(s, runs, R, &files[1], "Fig. 5 right wheel")?;
    path_figure(runs, &files[2])?;
    electrical_figure(runs, &files[3])?;
    let mut files = files.to_vec();
    // The battery figure, for a scenario that gives the battery a
    // resistance, a charge or a capacity.
    if s.plant.sets_battery() {
        let f = dir.join("battery.svg");
        battery_figure(runs, &epw_cycle::battery::BatteryConfig::default(), &f)?;
        files.push(f);
    }
    Ok(files)
}

/// The battery over a run (the shipped `[battery]` thresholds): (a) the
/// true supply at the bridges and open circuit, the daemon's measured supply
/// and its filtered open-circuit estimate, and the thresholds; (b) the speed-fraction the daemon allowed and the chair's
/// speed; (c) the command against the limit it saturated at (right wheel).
fn battery_figure(runs: &[SimRun], cfg: &epw_cycle::battery::BatteryConfig, path: &Path) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (1400, 1050)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((3, 1));
    let Some(run) = runs.last() else { return Ok(()) };
    let n = run.rows.len().min(run.status.len());
    let step = n.div_ceil(MAX_POINTS).max(1);
    let pick = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
        (0..n).step_by(step).map(|k| (run.rows[k].t_s, f(k))).filter(|p| p.1.is_finite()).collect()
    };
    let t_end = run.rows.get(n.saturating_sub(1)).map_or(1.0, |r| r.t_s);
    let level = |v: f64| vec![(0.0, v), (t_end, v)];
    let grey = RGBColor(150, 150, 150);
    let volts: Vec<Series> = vec![
        ("supply at the bridges (true)".into(), REF_COLOR, pick(&|k| run.status[k].supply_v)),
        ("measured by epwd".into(), COLORS[1], pick(&|k| run.status[k].battery.measured_v)),
        ("open circuit (true)".into(), RGBColor(90, 90, 90), pick(&|k| run.status[k].open_circuit_v)),
        ("open circuit estimated, filtered (judged)".into(), COLORS[0], pick(&|k| run.status[k].battery.filtered_v)),
        (format!("derate {} V", cfg.derate_below_v), grey, level(cfg.derate_below_v)),
        (format!("warn {} V", cfg.warn_below_v), RGBColor(230, 160, 30), level(cfg.warn_below_v)),
        (format!("limp {} V", cfg.limp_below_v), RGBColor(200, 90, 0), level(cfg.limp_below_v)),
        (format!("stop {} V", cfg.stop_below_v), RGBColor(200, 0, 0), level(cfg.stop_below_v)),
    ];
    panel(&areas[0], &format!("battery ({})", run.kind.name()), "t (s)", "V", &volts)?;
    let speed: Vec<Series> = vec![
        ("speed fraction allowed".into(), COLORS[0], pick(&|k| run.status[k].battery.speed_fraction)),
        ("chair speed ν (m/s)".into(), COLORS[2], pick(&|k| run.rows[k].v_m_s)),
    ];
    panel(&areas[1], "derating", "t (s)", "fraction, m/s", &speed)?;
    let cmd: Vec<Series> = vec![
        ("command, right wheel".into(), COLORS[1], pick(&|k| run.rows[k].voltage_v[R])),
        ("limit it saturates at".into(), REF_COLOR, pick(&|k| run.status[k].battery.limit_v[R])),
    ];
    panel(&areas[2], "command against the supply predicted for its current", "t (s)", "V", &cmd)?;
    root.present()?;
    Ok(())
}

/// A colour from blue (low) through yellow to red (high), `t` in [0, 1].
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let (r, g, b) = if t < 0.5 {
        let u = t * 2.0;
        (40.0 + 215.0 * u, 90.0 + 150.0 * u, 200.0 - 160.0 * u)
    } else {
        let u = (t - 0.5) * 2.0;
        (255.0, 240.0 - 200.0 * u, 40.0 - 20.0 * u)
    };
    RGBColor(r as u8, g as u8, b as u8)
}

/// A sweep's robustness map: each case a dot at (x, y) coloured by its
/// metric on one scale for every panel (one panel per controller).
pub fn sweep_map(path: &Path, (x_label, y_label, metric): (&str, &str, &str), pts: &[(String, f64, f64, f64)]) -> anyhow::Result<()> {
    let mut ctrls: Vec<&str> = pts.iter().map(|p| p.0.as_str()).collect();
    ctrls.sort_unstable();
    ctrls.dedup();
    let n = ctrls.len().max(1);
    let root = SVGBackend::new(path, (420 * n as u32 + 90, 460)).into_drawing_area();
    root.fill(&WHITE)?;
    let (z0, z1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.3), b.max(p.3)));
    let (z0, z1) = if z0.is_finite() { (z0, if z1 > z0 { z1 } else { z0 + 1e-12 }) } else { (0.0, 1.0) };
    let (x0, x1, y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY), |(a, b, c, d), p| {
        (a.min(p.1), b.max(p.1), c.min(p.2), d.max(p.2))
    });
    let pad =
        |lo: f64, hi: f64| if lo.is_finite() && hi > lo { ((hi - lo) * 0.04, lo, hi) } else { (0.5, lo.min(0.0), lo.max(0.0) + 1e-9) };
    let (px, x0, x1) = pad(x0, x1);
    let (py, y0, y1) = pad(y0, y1);
    let (main, legend) = root.split_horizontally(420 * n as u32);
    let panels = main.split_evenly((1, n));
    for (area, c) in panels.iter().zip(&ctrls) {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{c} — {metric}"), ("sans-serif", 15))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))?;
        chart.configure_mesh().x_desc(x_label).y_desc(y_label).light_line_style(WHITE.mix(0.0)).draw()?;
        chart.draw_series(pts.iter().filter(|p| p.0 == *c).map(|p| Circle::new((p.1, p.2), 3, heat((p.3 - z0) / (z1 - z0)).filled())))?;
    }
    // The colour scale.
    let steps = 40;
    let (w, h) = legend.dim_in_pixel();
    let top = 40i32;
    let bar_h = h as i32 - 100;
    for k in 0..steps {
        let t = 1.0 - k as f64 / (steps - 1) as f64;
        let y = top + k * bar_h / steps;
        legend.draw(&Rectangle::new([(10, y), (30, y + bar_h / steps + 1)], heat(t).filled()))?;
    }
    let _ = w;
    legend.draw(&Text::new(format!("{z1:.4}"), (34, top), ("sans-serif", 12)))?;
    legend.draw(&Text::new(format!("{z0:.4}"), (34, top + bar_h - 12), ("sans-serif", 12)))?;
    root.present()?;
    Ok(())
}
