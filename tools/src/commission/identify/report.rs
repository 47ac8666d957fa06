//! What identification writes: the commented `[params]` file and the SVG
//! figures of the fits against the measurements.

use super::*;

pub(crate) fn pm(e: &Estimate) -> String {
    format!("{:.6} ± {:.6}", e.value, e.half_width)
}

/// The commented `[params]` file `epwd check-config` accepts.
pub fn params_toml(id: &Identified) -> String {
    let p = &id.params;
    let mut s = String::new();
    let _ = writeln!(s, "# Written by `epw identify` from:");
    for l in &id.logs {
        let _ = writeln!(s, "#   {l}");
    }
    let _ = writeln!(s, "# Each identified value with its {:.0} % confidence interval and its fit's residual.", CONFIDENCE * 100.0);
    let _ = writeln!(s, "# The others are the base configuration's (or Table 1's): measure r and 2d with a tape.");
    let _ = writeln!(s, "[params]");
    let e = &id.electrical;
    let _ = writeln!(
        s,
        "ra_ohm = {}   # {} (R {}, L {}); armature fit, RMS {:.4} / {:.4} A, delay {} period(s)",
        p.ra_ohm,
        pm(&id.ra_ohm),
        pm(&e[0].ra_ohm),
        pm(&e[1].ra_ohm),
        e[0].residual_rms_a,
        e[1].residual_rms_a,
        e[0].delay_periods
    );
    let _ = writeln!(s, "la_h = {}   # {} (R {}, L {})", p.la_h, pm(&id.la_h), pm(&e[0].la_h), pm(&e[1].la_h));
    let _ =
        writeln!(s, "k_nm_per_a = {}   # {} (R {}, L {})", p.k_nm_per_a, pm(&id.k_nm_per_a), pm(&e[0].k_nm_per_a), pm(&e[1].k_nm_per_a));
    let w = &id.wheels;
    let _ = writeln!(
        s,
        "# On blocks only J + I_w turns and only B + μv brakes: J + I_w = {} kg·m², B + μv = {} N·m·s/rad\n\
         # (RMS {:.4} / {:.4} N·m, R² {:.4} / {:.4}); I_w and μv are kept, J and B take the rest.\n\
         # A gearbox Coulomb torque (not in the model): R {} N·m, L {} N·m.",
        pm(&id.inertia_kg_m2),
        pm(&id.viscous_nm_s_per_rad),
        w[0].residual_rms_nm,
        w[1].residual_rms_nm,
        w[0].r2,
        w[1].r2,
        pm(&w[0].coulomb_nm),
        pm(&w[1].coulomb_nm)
    );
    let _ = writeln!(s, "j_kg_m2 = {}", p.j_kg_m2);
    let _ = writeln!(s, "wheel_inertia_kg_m2 = {}", p.wheel_inertia_kg_m2);
    let _ = writeln!(s, "b_nm_s_per_rad = {}", p.b_nm_s_per_rad);
    let _ = writeln!(s, "mu_viscous_nm_s_per_rad = {}", p.mu_viscous_nm_s_per_rad);
    match &id.chassis {
        Some(c) => {
            let _ = writeln!(
                s,
                "# The floor: RMS {:.4} N·m, R² {:.4}; Coulomb rolling torque per wheel {} N·m.",
                c.residual_rms_nm,
                c.r2,
                pm(&c.coulomb_nm)
            );
            let _ = writeln!(s, "mass_kg = {}   # {}", p.mass_kg, pm(&c.mass_kg));
            let _ = writeln!(s, "yaw_inertia_kg_m2 = {}   # {}", p.yaw_inertia_kg_m2, pm(&c.yaw_inertia_kg_m2));
            let _ = writeln!(s, "mu_coulomb = {}   # {}", p.mu_coulomb, pm(&c.mu_coulomb));
        }
        None => {
            let _ = writeln!(s, "# No floor log: the mass, yaw inertia and rolling friction are the base's.");
            let _ = writeln!(s, "mass_kg = {}", p.mass_kg);
            let _ = writeln!(s, "yaw_inertia_kg_m2 = {}", p.yaw_inertia_kg_m2);
            let _ = writeln!(s, "mu_coulomb = {}", p.mu_coulomb);
        }
    }
    let _ = writeln!(s, "# Not identified (the base's):");
    let _ = writeln!(s, "wheel_radius_m = {}", p.wheel_radius_m);
    let _ = writeln!(s, "track_width_m = {}", p.track_width_m);
    let _ = writeln!(s, "c1_per_s = {}", p.c1_per_s);
    let _ = writeln!(s, "battery_v = {}", p.battery_v);
    s
}

/// The fits against the measurements, as SVG: each motor's current (its
/// one-step prediction) over the blocks log's clean steps, and the torque
/// balance of a wheel on blocks and of the chassis.
pub fn plots(id: &Identified, blocks: &Record, floor: Option<&Record>, base: &Params, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut files = Vec::new();
    let t = blocks.period_s;
    let s = &blocks.samples;
    // The current: the last 3 s of steps.
    let end = s.len().saturating_sub((1.2 / t) as usize);
    let start = end.saturating_sub((3.0 / t) as usize).max(1);
    for w in 0..2 {
        let e = &id.electrical[w];
        let (ra, la, k) = (e.ra_ohm.value, e.la_h.value, e.k_nm_per_a.value);
        let a = (-ra * t / la).exp();
        let meas: Vec<(f64, f64)> = (start..end).map(|n| (s[n].t_s - s[start].t_s, s[n].current_a[w])).collect();
        let pred: Vec<(f64, f64)> = (start..end)
            .map(|n| {
                let omega = (s[n].theta_rad[w] - s[n - 1].theta_rad[w]) / t;
                let u = s[n - e.delay_periods].voltage_v[w];
                let i =
                    a * (s[n - 1].current_a[w] - e.current_offset_a.value) + (1.0 - a) / ra * (u - k * omega) + e.current_offset_a.value;
                (s[n].t_s - s[start].t_s, i)
            })
            .collect();
        let p = dir.join(format!("fit_current_{}.svg", ["r", "l"][w]));
        fit_plot(&p, &format!("Motor {}: armature current, measured and one-step predicted", ["R", "L"][w]), "current (A)", meas, pred)?;
        files.push(p);
    }
    let fl = filtered(blocks, armatures(&id.electrical), base.coulomb_eps_rad_s, BLOCKS_LAMBDA_RAD_S);
    let wh = &id.wheels[0];
    let k = id.electrical[0].k_nm_per_a.value;
    let (meas, pred): (Vec<_>, Vec<_>) = (0..fl.wheel.len())
        .filter(|&n| fl.usable[n])
        .step_by(5)
        .map(|n| {
            let [gi, g1, g2, gs] = fl.wheel[n][0];
            let tt = s[n].t_s - s[0].t_s;
            ((tt, k * gi), (tt, wh.inertia_kg_m2.value * g2 + wh.viscous_nm_s_per_rad.value * g1 + wh.coulomb_nm.value * gs))
        })
        .unzip();
    let p = dir.join("fit_wheel_r_blocks.svg");
    fit_plot(&p, "Wheel R on blocks: motor torque k·i and (J+I_w)ω̇ + (B+μv)ω + τ₀ sgn ω (filtered)", "torque (N·m)", meas, pred)?;
    files.push(p);
    if let (Some(f), Some(c)) = (floor, &id.chassis) {
        let fl = filtered(f, armatures(&id.electrical), base.coulomb_eps_rad_s, FLOOR_LAMBDA_RAD_S);
        let r = base.wheel_radius_m;
        let (r2_4, d2, g) = (r * r / 4.0, base.half_track_m().powi(2), base.gravity_m_s2);
        let (meas, pred): (Vec<_>, Vec<_>) = (0..fl.wheel.len())
            .filter(|&n| fl.usable[n])
            .step_by(5)
            .map(|n| {
                let [wr, wl] = fl.wheel[n];
                let tt = f.samples[n].t_s - f.samples[0].t_s;
                let y = id.k_nm_per_a.value * wr[0] - id.inertia_kg_m2.value * wr[2] - id.viscous_nm_s_per_rad.value * wr[1];
                let x = c.mass_kg.value * (r2_4 * (wr[2] + wl[2]) + 0.5 * r * g * fl.sin_pitch[n])
                    + c.yaw_inertia_kg_m2.value / d2 * r2_4 * (wr[2] - wl[2])
                    + c.coulomb_nm.value * wr[3];
                ((tt, y), (tt, x))
            })
            .unzip();
        let p = dir.join("fit_chassis_floor.svg");
        fit_plot(&p, "Floor, wheel R: torque on the chassis, measured and fitted (m, I, τc; filtered)", "torque (N·m)", meas, pred)?;
        files.push(p);
    }
    Ok(files)
}

pub(crate) fn fit_plot(path: &Path, title: &str, ylabel: &str, meas: Vec<(f64, f64)>, fit: Vec<(f64, f64)>) -> Result<()> {
    use plotters::prelude::*;
    let all = meas.iter().chain(&fit);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0.partial_cmp(&x1) != Some(std::cmp::Ordering::Less) {
        (x0, x1) = (0.0, 1.0);
    }
    if y0.partial_cmp(&y1) != Some(std::cmp::Ordering::Less) {
        (y0, y1) = (y0 - 1.0, y0 + 1.0);
    }
    let pad = 0.05 * (y1 - y0);
    let root = SVGBackend::new(path, (1000, 420)).into_drawing_area();
    let draw = || -> std::result::Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        chart.configure_mesh().x_desc("time (s)").y_desc(ylabel).draw()?;
        chart
            .draw_series(LineSeries::new(meas, RGBColor(0, 0, 0).stroke_width(1)))?
            .label("measured")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(0, 0, 0)));
        chart
            .draw_series(LineSeries::new(fit, RGBColor(214, 39, 40).stroke_width(1)))?
            .label("fit")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(214, 39, 40)));
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("cannot draw {}: {e}", path.display()))
}
