//! Equation-level checks of the control laws against the model plant.

use epw_control::{ClfConfig, ControlInput, Controller, ControllerKind, Measurement, WheelReference};
use epw_model::{Ground, L, Params, Plant, PlantInput, PlantState, R, plant::steady_speed_rad_s};

const DT: f64 = 1e-3;

fn measure(plant: &Plant) -> Measurement {
    let out = plant.output();
    Measurement { omega_rad_s: out.state.omega_rad_s, current_a: out.state.current_a, pitch_rad: out.pitch_rad, roll_rad: out.roll_rad }
}

/// Runs `controller` on `plant` against a constant reference for `steps`,
/// returning the error `ω_ref − ω` per step.
fn hold(plant: &mut Plant, controller: &mut Controller, reference: [f64; 2], disturbance: [f64; 2], steps: usize) -> Vec<[f64; 2]> {
    let mut errors = Vec::with_capacity(steps);
    for _ in 0..steps {
        let m = measure(plant);
        errors.push([reference[R] - m.omega_rad_s[R], reference[L] - m.omega_rad_s[L]]);
        let input =
            ControlInput { reference: WheelReference { omega_rad_s: reference, domega_rad_s2: [0.0; 2] }, measurement: m, supply_v: None };
        let cmd = controller.step(&input, DT);
        assert!(cmd.valid && !cmd.saturated[R] && !cmd.saturated[L]);
        plant.step(PlantInput { voltage_v: cmd.voltage_v, disturbance_nm: disturbance }, DT);
    }
    errors
}

/// Brings a plant to a steady cruise at `omega` under open-loop.
fn cruising(p: Params, ground: Ground, omega: [f64; 2]) -> Plant {
    let mut plant = Plant::new(p, ground, 4);
    let mut ol = Controller::new(ControllerKind::OpenLoop, &p, ClfConfig::default());
    hold(&mut plant, &mut ol, omega, [0.0; 2], 15_000);
    plant
}

#[test]
fn open_loop_steady_speed_is_the_static_solution() {
    let p = Params::TABLE_1;
    for (ground, w) in [(Ground::FLAT, [3.0, 3.0]), (Ground::from_degrees(4.0, 0.0), [2.0, 2.0]), (Ground::FLAT, [2.5, -1.0])] {
        let plant = cruising(p, ground, w);
        let s = plant.state();
        for k in [R, L] {
            assert!((s.omega_rad_s[k] - w[k]).abs() < 1e-4, "{:?} vs {:?}", s.omega_rad_s, w);
        }
        // and it is the analytic static solution of motor plus chassis: the
        // constant voltage open-loop applies gives exactly ω_ref.
        let mut ol = Controller::new(ControllerKind::OpenLoop, &p, ClfConfig::default());
        let input = ControlInput {
            reference: WheelReference { omega_rad_s: w, domega_rad_s2: [0.0; 2] },
            measurement: measure(&plant),
            supply_v: None,
        };
        let u = ol.step(&input, DT).voltage_v;
        let d = p.derived();
        let out = plant.output();
        let load = d.gravity_per_sin_pitch_nm * out.pitch_rad.sin() + d.coulomb_flat_nm * ground.slope_rad.cos() * w[R].signum();
        assert!((steady_speed_rad_s(&p, u[R], load) - w[R]).abs() < 1e-6);
    }
}

/// With the load known and no saturation, V = ½z² decays with V̇ = −C1 z²
/// for each wheel, coupled chassis included.
#[test]
fn clf_lyapunov_function_decays_at_c1() {
    let p = Params::TABLE_1;
    let ground = Ground::from_degrees(4.0, 0.0);
    let mut plant = cruising(p, ground, [2.0, 1.6]);
    let mut clf = Controller::new(ControllerKind::Clf, &p, ClfConfig::default());
    let target = [2.1, 1.55];
    let errors = hold(&mut plant, &mut clf, target, [0.0; 2], 200);
    for w in [R, L] {
        let v: Vec<f64> = errors.iter().map(|e| 0.5 * e[w] * e[w]).collect();
        // Skip the first 25 ms: the backward-difference di/dt and the
        // armature's 0.76 ms time constant ring for ~20 ms (a discrete root
        // of modulus ≈ 0.75, docs/model.md); then compare V̇ with −C1 z²
        // over 150 ms. What remains (≈1.3 %) is the one-period sampling.
        for n in 25..175 {
            let vdot = (v[n + 1] - v[n - 1]) / (2.0 * DT);
            let expected = -p.c1_per_s * errors[n][w] * errors[n][w];
            assert!((vdot - expected).abs() <= 0.03 * expected.abs(), "wheel {w} step {n}: V̇ {vdot} vs {expected}");
        }
        // And the overall decay is exp(−2 C1 t): the rate within 3 %.
        let rate = -(v[125] / v[25]).ln() / (2.0 * 0.1);
        assert!((rate / p.c1_per_s - 1.0).abs() < 0.03, "decay rate {rate} vs C1 {}", p.c1_per_s);
    }
}

/// Eq. 26 as printed (the motor's J alone) decays about ten times slower on
/// the coupled chassis than its C1 promises.
#[test]
fn ignoring_the_reflected_inertia_settles_ten_times_slower() {
    let p = Params::TABLE_1;
    let rate = |coupled: bool| {
        let mut plant = cruising(p, Ground::FLAT, [2.0, 2.0]);
        let mut clf = Controller::new(ControllerKind::Clf, &p, ClfConfig { coupled_inertia: coupled, ..ClfConfig::default() });
        let e = hold(&mut plant, &mut clf, [2.1, 2.1], [0.0; 2], 400);
        -((e[305][R] / e[5][R]).ln()) / 0.3
    };
    let (fast, slow) = (rate(true), rate(false));
    assert!((fast / p.c1_per_s - 1.0).abs() < 0.03, "coupled rate {fast}");
    let ratio = fast / slow;
    assert!((8.0..14.0).contains(&ratio), "ratio {ratio}");
}

#[test]
fn observer_removes_a_constant_disturbance_and_estimates_it() {
    let p = Params::TABLE_1;
    let plant0 = cruising(p, Ground::from_degrees(4.0, 0.0), [2.0, 2.0]);
    let mut plant = plant0;
    let mut clf = Controller::new(ControllerKind::Clf, &p, ClfConfig::default());
    let e = hold(&mut plant, &mut clf, [2.0, 2.0], [3.0, 0.0], 2000);
    // Plain CLF: a steady error ≈ τ_d / (C1 · M_e) remains.
    let steady = e.last().unwrap()[R];
    assert!(steady > 0.01, "{steady}");
    let mut plant = plant0;
    let mut obs = Controller::new(ControllerKind::ClfObserver, &p, ClfConfig::default());
    let e = hold(&mut plant, &mut obs, [2.0, 2.0], [3.0, 0.0], 2000);
    assert!(e.last().unwrap()[R].abs() < 1e-4);
    let Controller::Clf(c) = obs else { panic!() };
    assert!((c.disturbance_estimate_nm()[R] - 3.0).abs() < 1e-3, "{:?}", c.disturbance_estimate_nm());
    assert!(c.disturbance_estimate_nm()[L].abs() < 1e-3);
}

#[test]
fn non_finite_inputs_give_zero_volts_flagged() {
    let p = Params::TABLE_1;
    for kind in ControllerKind::ALL {
        let mut c = Controller::new(kind, &p, ClfConfig::default());
        let good = ControlInput { reference: WheelReference { omega_rad_s: [1.0, 1.0], domega_rad_s2: [0.0; 2] }, ..Default::default() };
        assert!(c.step(&good, DT).valid);
        for bad in [
            ControlInput { measurement: Measurement { omega_rad_s: [f64::NAN, 0.0], ..good.measurement }, ..good },
            ControlInput { measurement: Measurement { current_a: [0.0, f64::INFINITY], ..good.measurement }, ..good },
            ControlInput { measurement: Measurement { pitch_rad: f64::NAN, ..good.measurement }, ..good },
            ControlInput { reference: WheelReference { omega_rad_s: [f64::NAN, 1.0], domega_rad_s2: [0.0; 2] }, ..good },
        ] {
            let out = c.step(&bad, DT);
            assert!(!out.valid, "{}", kind.name());
            assert_eq!(out.voltage_v, [0.0, 0.0]);
        }
        assert!(!c.step(&good, f64::NAN).valid);
        assert!(!c.step(&good, 0.0).valid);
        // And it recovers with finite input, the output finite.
        let out = c.step(&good, DT);
        assert!(out.valid && out.voltage_v.iter().all(|v| v.is_finite()));
    }
    let _ = PlantState::default();
}

/// The law for a torque-controlled drive (CiA 402 cyclic synchronous
/// torque, docs/model.md): Eq. 26 with the armature removed, the current
/// loop the drive's. With a deadbeat current loop (the emulated drive's:
/// each period the voltage that brings the current to its demand), V = ½z²
/// decays with V̇ = −C1 z² on the coupled chassis, as the voltage law does.
#[test]
fn torque_law_lyapunov_function_decays_at_c1() {
    use epw_control::ClfController;
    let p = Params::TABLE_1;
    let ground = Ground::from_degrees(4.0, 0.0);
    let mut plant = cruising(p, ground, [2.0, 1.6]);
    let mut clf = ClfController::new(&p, ClfConfig::default());
    let reference = [2.3, 1.9];
    let a = (-p.ra_ohm * DT / p.la_h).exp();
    let mut errors = Vec::new();
    let mut torques = Vec::new();
    for _ in 0..200 {
        let m = measure(&plant);
        errors.push([reference[R] - m.omega_rad_s[R], reference[L] - m.omega_rad_s[L]]);
        let input =
            ControlInput { reference: WheelReference { omega_rad_s: reference, domega_rad_s2: [0.0; 2] }, measurement: m, supply_v: None };
        let out = clf.step_torque(&input, DT, [57.8; 2]);
        assert!(out.valid && !out.saturated[R] && !out.saturated[L], "{out:?}");
        torques.push(out.torque_nm);
        // The drive's current loop: the voltage that brings the current to
        // τ/k at the period's end (back-EMF at the period's start).
        let mut u = [0.0; 2];
        for w in [R, L] {
            let demand_a = out.torque_nm[w] / p.k_nm_per_a;
            u[w] = p.k_nm_per_a * m.omega_rad_s[w] + p.ra_ohm * (demand_a - a * m.current_a[w]) / (1.0 - a);
        }
        plant.step(PlantInput { voltage_v: u, disturbance_nm: [0.0; 2] }, DT);
    }
    for w in [R, L] {
        let v: Vec<f64> = errors.iter().map(|e| 0.5 * e[w] * e[w]).collect();
        for n in 5..150 {
            let vdot = (v[n + 1] - v[n - 1]) / (2.0 * DT);
            let expected = -p.c1_per_s * errors[n][w] * errors[n][w];
            assert!((vdot - expected).abs() <= 0.03 * expected.abs(), "wheel {w} step {n}: V̇ {vdot} vs {expected}");
        }
        let rate = -(v[105] / v[5]).ln() / (2.0 * 0.1);
        assert!((rate / p.c1_per_s - 1.0).abs() < 0.03, "decay rate {rate} vs C1 {}", p.c1_per_s);
        eprintln!("torque law, wheel {w}: decay rate {rate:.3} /s against C1 {} /s", p.c1_per_s);
    }
    // Settled, the drive makes what was asked: the current is τ/k.
    let last = torques.last().unwrap();
    let m = measure(&plant);
    for w in [R, L] {
        assert!(
            (last[w] - p.k_nm_per_a * m.current_a[w]).abs() < 1e-3,
            "wheel {w}: asked {} N·m, made {}",
            last[w],
            p.k_nm_per_a * m.current_a[w]
        );
    }
    // A limit clips and says so; a non-finite input is no command.
    let input =
        ControlInput { reference: WheelReference { omega_rad_s: [5.0, 5.0], domega_rad_s2: [0.0; 2] }, measurement: m, supply_v: None };
    let out = clf.step_torque(&input, DT, [10.0, 10.0]);
    assert!(out.valid && out.saturated == [true, true] && out.torque_nm == [10.0, 10.0], "{out:?}");
    let mut bad = input;
    bad.measurement.omega_rad_s[L] = f64::NAN;
    let out = clf.step_torque(&bad, DT, [10.0, 10.0]);
    assert!(!out.valid && out.torque_nm == [0.0; 2]);
}
