//! The paper's results on `config/scenarios/paper-4deg.toml`, and the
//! simulator's own checks (convergence in the integration step, the other
//! shipped scenarios). In-process, deterministic: these run in plain
//! `cargo test`.

use epw_control::ControllerKind;
use epw_tools::sim::{ControllerSummary, Scenario, run, summarize};
use std::path::PathBuf;

fn scenario(name: &str) -> Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios").join(name);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn summaries(s: &Scenario) -> Vec<ControllerSummary> {
    ControllerKind::ALL.iter().map(|&k| summarize(s, &run(s, k))).collect()
}

#[test]
fn paper_4deg_reproduces_the_papers_results() {
    let s = scenario("paper-4deg.toml");
    let all = summaries(&s);
    let (ol, clf, obs) = (&all[0], &all[1], &all[2]);
    assert_eq!(ol.controller, "open-loop");

    // The CLF settles below 0.2 % within 0.8 s of every transition.
    assert!(clf.transitions.len() >= 8, "the scenario has turns and stops");
    for t in &clf.transitions {
        let st = t.settling_time_s.unwrap_or_else(|| panic!("CLF never settled after {} at {} s", t.to, t.t_s));
        assert!(st <= 0.8, "CLF took {st} s after {} at {} s", t.to, t.t_s);
    }
    // Under every disturbance the CLF's error is smaller than open-loop's.
    assert_eq!(clf.disturbances.len(), 3);
    for (o, c) in ol.disturbances.iter().zip(&clf.disturbances) {
        assert!(c.rms_error_rad_s < o.rms_error_rad_s, "CLF {} vs open-loop {}", c.rms_error_rad_s, o.rms_error_rad_s);
        assert!(c.peak_error_rad_s < o.peak_error_rad_s);
    }
    // Open-loop drifts from the reference path; the CLF much less.
    assert!(ol.path_deviation_max_m > 1.0, "open-loop drift {}", ol.path_deviation_max_m);
    assert!(ol.path_deviation_max_m > 10.0 * clf.path_deviation_max_m);
    // The ramp angle recovered from the 3-D trajectory.
    for c in &all {
        let a = c.ramp_angle_deg.unwrap();
        assert!((a - 4.0).abs() <= 0.02, "{}: {a}°", c.controller);
        assert_eq!(c.rejected_steps, 0);
        // The ideal loop peaks at 23.92 V (the NW -> N turn at 20 s); the
        // real cycle's command ripple (one period of delay, the encoder's
        // quantum through the speed estimator, the wire's 1 mV) touches
        // 24 V there for a cycle or two.
        assert!(c.saturated_fraction <= 1e-4, "{}: the paper's scenario stays below 24 V ({})", c.controller, c.saturated_fraction);
    }
    // Beyond the paper: the observer brings the error under a constant
    // disturbance back inside 0.2 % within 1 s, and settles transitions
    // within 0.3 s.
    for d in &obs.disturbances {
        let r = d.recovery_time_s.unwrap_or_else(|| panic!("observer never recovered from {:?}", d.motor));
        assert!(r <= 1.0, "observer recovery {r} s");
    }
    for t in &obs.transitions {
        assert!(t.settling_time_s.is_some_and(|v| v <= 0.3), "observer after {} at {}: {:?}", t.to, t.t_s, t.settling_time_s);
    }
    // And the plain CLF keeps a steady error under a disturbance while
    // driving (Eq. 26 with the model's T_L cannot see it), which the
    // observer removes. The third push comes while the chair holds at rest:
    // the position hold (issue 24) bends the CLF's reference against it, so
    // the chair keeps its place (before, the CLF yielded, crept 4 mm and the
    // hill hold parked it); its speed error is then the hold's reference.
    for (c, o) in clf.disturbances.iter().zip(&obs.disturbances).take(2) {
        assert!(c.recovery_time_s.is_none());
        assert!(o.final_error_rad_s.abs() < 0.1 * c.final_error_rad_s.abs());
    }
    let rows = run(&s, ControllerKind::Clf).rows;
    let at = |t: f64| rows[(t * 1000.0) as usize].pos_m;
    let (p0, p1) = (at(35.9), at(38.5));
    let moved = ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2)).sqrt();
    assert!(moved < 0.002, "the CLF held its place under the push within {moved} m");
}

/// Halving the integration step changes no reported metric by more than 1 %
/// (settling times by more than one control step; errors also by the
/// speed estimator's resolution, 5e-4 rad/s, a tenth of the 0.2 % settling band: the encoder's 12 µrad counts
/// fall differently when the plant's path moves by a rounding).
#[test]
fn halving_the_integration_step_changes_no_metric_by_more_than_one_percent() {
    let base = scenario("paper-4deg.toml");
    let mut fine = base.clone();
    fine.substeps *= 2;
    let dt = base.dt_s();
    for (a, b) in summaries(&base).iter().zip(&summaries(&fine)) {
        let close = |what: &str, x: f64, y: f64, floor: f64| {
            assert!((x - y).abs() <= 0.01 * x.abs().max(y.abs()) + floor, "{}: {what}: {x} vs {y}", a.controller);
        };
        close("rms", a.rms_error_rad_s, b.rms_error_rad_s, 1e-5);
        close("ramp", a.ramp_angle_deg.unwrap(), b.ramp_angle_deg.unwrap(), 1e-9);
        close("energy", a.energy_net_j, b.energy_net_j, 1e-9);
        close("drift", a.path_deviation_max_m, b.path_deviation_max_m, 1e-9);
        for (x, y) in a.transitions.iter().zip(&b.transitions) {
            close("peak", x.peak_error_rad_s, y.peak_error_rad_s, 5e-4);
            close("transition rms", x.rms_error_rad_s, y.rms_error_rad_s, 5e-4);
            assert_eq!(x.settling_time_s.is_some(), y.settling_time_s.is_some());
            if let (Some(p), Some(q)) = (x.settling_time_s, y.settling_time_s) {
                close("settling", p, q, dt + 1e-9);
            }
        }
        for (x, y) in a.disturbances.iter().zip(&b.disturbances) {
            close("dist peak", x.peak_error_rad_s, y.peak_error_rad_s, 5e-4);
            close("dist rms", x.rms_error_rad_s, y.rms_error_rad_s, 5e-4);
        }
    }
}

#[test]
fn flat_ground_with_turns_tracks_and_stays_flat() {
    let s = scenario("flat-turns.toml");
    let all = summaries(&s);
    for c in &all {
        assert!(c.ramp_angle_deg.is_none_or(|a| a.abs() < 1e-6), "{}: {:?}", c.controller, c.ramp_angle_deg);
    }
    for t in &all[1].transitions {
        assert!(t.settling_time_s.is_some_and(|v| v <= 0.8));
    }
    // Without disturbances and without a slope open-loop still reaches every
    // commanded speed, only more slowly.
    let rows = run(&s, ControllerKind::OpenLoop).rows;
    let last = rows.last().unwrap();
    assert!(last.error_rad_s().iter().all(|e| e.abs() < 1e-3), "{:?}", last.error_rad_s());
}

/// On a steep ramp the motors saturate at the battery voltage; when the
/// demand drops back within reach the CLF error decays without overshoot
/// (no wind-up: the law has no integrator and the observer reads measured
/// current and speed, not the command). Since issue 24 the capability
/// envelope keeps the configured chair off saturation (below), so the
/// saturation here is a user heavier than configured (170 kg for 150): the
/// envelope, computed from `[params]`, asks for a speed the world cannot
/// make.
#[test]
fn steep_ramp_saturates_and_recovers_without_windup() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/steep-ramp-saturation.toml");
    // (A low centre of mass, configured and true, so that the stability
    // cap, 0.23 m/s² up 10° for the default 0.5 m, does not slow the stop:
    // this test is about the law, not the reference.)
    let text = std::fs::read_to_string(path).unwrap() + "\n[params]\ncom_height_m = 0.3\n[plant]\nmass_kg = 170.0\ncom_height_m = 0.3\n";
    let s = Scenario::parse(&text).unwrap();
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        // The position hold off: at rest it bends the reference to hold the
        // heavier chair (docs/driving.md), and this test is about the law.
        let mut setup = epw_tools::sim::DaemonSetup::for_scenario(&s, kind);
        setup.supervisor.position_hold_per_s = 0.0;
        let r = epw_tools::sim::run_with(&s, setup, epw_plant::PlantConfig::default(), false, |_, _| {}).unwrap();
        let sat: Vec<usize> = r.rows.iter().enumerate().filter(|(_, row)| row.saturated).map(|(i, _)| i).collect();
        assert!(sat.len() > 500, "{}: the steep ramp must drive the motors into saturation ({} steps)", kind.name(), sat.len());
        assert!(r.rows.iter().all(|row| row.voltage_v.iter().all(|v| v.abs() <= s.params.battery_v + 1e-12)));
        let end_of_sat = *sat.last().unwrap();
        let after = &r.rows[end_of_sat + 1..];
        assert!(after.len() > 2000, "saturation must end well before the run does");
        // The error changes sign at most once per wheel as it decays from a
        // lag, and never overshoots by more than 0.5 % of the reference.
        for w in 0..2 {
            let band = 0.005 * after.iter().map(|x| x.yref_rad_s[w].abs()).fold(0.0, f64::max);
            let start_sign = after[0].error_rad_s()[w].signum();
            for row in after {
                let e = row.error_rad_s()[w];
                assert!(e * start_sign >= -band, "{}: wheel {w} overshoot {e} at {} s", kind.name(), row.t_s);
            }
            let last = after.last().unwrap().error_rad_s()[w];
            assert!(last.abs() < band, "{}: not recovered ({last})", kind.name());
        }
    }
}

/// The capability envelope on the same ramp, the chair as configured: the
/// full demand (1.2 m/s, six times what 24 V makes up 10°) is capped at
/// 90 % of the envelope's top speed there (0.185 m/s), so the closed loop
/// climbs at 0.167 m/s off saturation, tracking its reference; open loop,
/// the paper's baseline, is not capped and saturates as before.
#[test]
fn the_envelope_keeps_a_steep_climb_off_saturation() {
    let s = scenario("steep-ramp-saturation.toml");
    let top = epw_model::Envelope::of(&s.params, s.params.battery_v).top_speed_m_s(10f64.to_radians());
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        let r = run(&s, kind);
        let climbing = &r.rows[3000..8000];
        let sat = climbing.iter().filter(|row| row.saturated).count();
        let v = climbing.last().unwrap().v_m_s;
        let e = climbing.iter().map(|row| row.error_rad_s()[0].abs()).fold(0.0, f64::max);
        eprintln!("{}: {v:.3} m/s up 10° (envelope {top:.3}), {sat} of 5000 cycles saturated, largest error {e:.3} rad/s", kind.name());
        assert_eq!(sat, 0, "{}: saturated while capped", kind.name());
        assert!((v - 0.9 * top).abs() < 0.005, "{}: {v} m/s, cap {}", kind.name(), 0.9 * top);
        assert!(e < 0.05, "{}: tracking error {e}", kind.name());
    }
    let open = run(&s, ControllerKind::OpenLoop);
    assert!(open.rows[3000..8000].iter().filter(|row| row.saturated).count() > 4000, "open loop is not capped");
}

#[test]
fn straight_up_a_4_degree_ramp_recovers_4_degrees() {
    let s = Scenario::parse(
        "duration_s = 10.0\n[ground]\nslope_deg = 4.0\nuphill_direction_deg = 0.0\n[[joystick]]\nt_s = 0.5\nposition = \"N\"\n",
    )
    .unwrap();
    for kind in ControllerKind::ALL {
        let c = summarize(&s, &run(&s, kind));
        let a = c.ramp_angle_deg.unwrap();
        assert!((a - 4.0).abs() <= 0.02, "{}: {a}", kind.name());
    }
}

#[test]
fn turning_on_the_spot_leaves_x_and_y_fixed() {
    let s = Scenario::parse("duration_s = 6.0\n[[joystick]]\nt_s = 0.5\nposition = \"E\"\n[[joystick]]\nt_s = 3.0\nposition = \"W\"\n")
        .unwrap();
    for kind in ControllerKind::ALL {
        let r = run(&s, kind);
        let max_xy = r.rows.iter().map(|row| row.pos_m[0].hypot(row.pos_m[1])).fold(0.0, f64::max);
        // Fixed to the encoder's resolution: each wheel's speed is estimated
        // from its own counts, so the two are mirror images only to within
        // a count (12 µrad, 2.4 µm at the rim).
        assert!(max_xy < 1e-5, "{}: moved {max_xy} m", kind.name());
        let turned = r.rows.iter().map(|row| row.heading_rad.abs()).fold(0.0, f64::max);
        assert!(turned > 0.5, "{}: turned only {turned} rad", kind.name());
    }
}

/// The world is not the belief: the user is 40 % heavier than configured
/// (`[plant] mass_kg` 210 kg against `[params]`' 150 kg). Both CLF laws stay
/// stable and drive the whole study without a fault, and the observer
/// still brings the error under each constant disturbance back below 0.2 %
/// within 1 s.
#[test]
fn a_user_40_percent_heavier_than_configured_keeps_both_clf_laws_stable() {
    let text = std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/paper-4deg.toml")).unwrap();
    let s = Scenario::parse(&format!("{text}\n[plant]\nmass_kg = 210.0\n")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((s.params.mass_kg, s.world.mass_kg), (150.0, 210.0));
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        let r = run(&s, kind);
        assert!(r.rows.iter().all(|x| x.omega_rad_s.iter().chain(&x.voltage_v).all(|v| v.is_finite())), "{}: not finite", kind.name());
        assert!(r.status.iter().all(|x| x.fault == can_proto::FaultCode::None), "{}: a fault", kind.name());
        let c = summarize(&s, &r);
        assert!(c.rms_error_rad_s < 0.1, "{}: RMS error {}", kind.name(), c.rms_error_rad_s);
        if kind == ControllerKind::ClfObserver {
            for d in &c.disturbances {
                let t = d.recovery_time_s.unwrap_or_else(|| panic!("observer never recovered from {:?} at 210 kg", d.motor));
                assert!(t <= 1.0, "observer recovery {t} s at 210 kg");
            }
        }
        eprintln!("{} at 210 kg (configured 150 kg): RMS error {:.5} rad/s", kind.name(), c.rms_error_rad_s);
    }
}
