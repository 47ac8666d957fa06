//! Issue 14: commissioning a chair whose parameters nobody knows. The test
//! program runs against the emulated chair-b (config/commission/chair-b.toml:
//! eight parameters 20-40 % off Table 1, 16-bit encoders, noisy offset
//! currents) in the lockstep simulator, on blocks and on the floor; its
//! candump logs are identified; and the CLF with the identified parameters
//! is compared with the CLF that knows the truth on the paper's scenario.
//! New commissioning tests go here; those over vcan are in tests/tests/vcan.rs.

use epw_control::ControllerKind;
use epw_tools::commission::identify::{self, Identified, Record};
use epw_tools::commission::{self, Limits, Phase, Stage};
use epw_tools::sim::Scenario;
use epw_tools::sim::lockstep::{self, DaemonSetup};
use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap()
}

fn chair_b() -> Scenario {
    Scenario::load(&root().join("config/commission/chair-b.toml")).unwrap()
}

fn counts_per_rev(s: &Scenario) -> u32 {
    s.plant.counts_per_rev.expect("chair-b gives its encoder")
}

fn setup(s: &Scenario, kind: ControllerKind) -> DaemonSetup {
    let mut d = DaemonSetup::for_scenario(s, kind);
    d.cycle.counts_per_rev = counts_per_rev(s);
    d
}

fn out_dir() -> PathBuf {
    let d = root().join("target/commission-test");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One stage of the test program against chair-b; its log read back.
fn record(stage: Stage) -> Record {
    let mut s = chair_b();
    s.plant.on_blocks = Some(stage == Stage::Blocks);
    let (log, phase) = commission::run_lockstep(
        &s,
        setup(&s, ControllerKind::ClfObserver),
        epw_plant::PlantConfig::default(),
        stage,
        Limits::for_stage(stage),
    )
    .unwrap();
    assert_eq!(phase, Phase::Done, "{stage:?}");
    let p = out_dir().join(format!("{}.log", stage.name()));
    std::fs::write(&p, log).unwrap();
    identify::read_log(&p, stage, counts_per_rev(&s)).unwrap()
}

fn identified() -> Identified {
    let s = chair_b();
    identify::identify(&[record(Stage::Blocks)], &[record(Stage::Floor)], &epw_model::Params::TABLE_1, counts_per_rev(&s)).unwrap()
}

/// The RMS tracking error of the CLF believing `params` on the paper's
/// 4° study, driving chair-b.
fn paper_rms_on_chair_b(params: epw_model::Params) -> f64 {
    let mut s = Scenario::load(&root().join("config/scenarios/paper-4deg.toml")).unwrap();
    let b = chair_b();
    s.world = b.world;
    s.plant = b.plant;
    s.substeps = b.substeps;
    s.params = params;
    let run = lockstep::run_with(&s, setup(&s, ControllerKind::Clf), epw_plant::PlantConfig::default(), false, |_, _| {}).unwrap();
    epw_tools::sim::score::summarize(&s, &run).rms_error_rad_s
}

#[test]
fn chair_b_is_identified_within_its_intervals_and_the_bounds_and_the_clf_tracks_as_with_the_truth() {
    let id = identified();
    let truth = chair_b().world;
    let text = identify::params_toml(&id);
    std::fs::write(out_dir().join("params.toml"), &text).unwrap();
    let c = id.chassis.expect("the floor log gives the chassis");
    // (name, identified, true, bound in %)
    let rows = [
        ("ra_ohm", id.ra_ohm, truth.ra_ohm, 3.0),
        ("la_h", id.la_h, truth.la_h, 3.0),
        ("k_nm_per_a", id.k_nm_per_a, truth.k_nm_per_a, 3.0),
        ("J + I_w", id.inertia_kg_m2, truth.j_kg_m2 + truth.wheel_inertia_kg_m2, 5.0),
        ("B + μv", id.viscous_nm_s_per_rad, truth.b_nm_s_per_rad + truth.mu_viscous_nm_s_per_rad, 5.0),
        ("mass_kg", c.mass_kg, truth.mass_kg, 5.0),
        ("yaw_inertia_kg_m2", c.yaw_inertia_kg_m2, truth.yaw_inertia_kg_m2, 5.0),
        ("mu_coulomb", c.mu_coulomb, truth.mu_coulomb, 5.0),
    ];
    for (name, e, t, bound) in rows {
        let err = (e.value / t - 1.0) * 100.0;
        println!("{name:<18} true {t:<10.6} identified {:.6} ± {:.6} ({err:+.3} %)", e.value, e.half_width);
        assert!(err.abs() <= bound, "{name}: {err:+.3} % off, bound {bound} %");
        assert!(e.contains(t), "{name}: the true {t} is outside {} ± {}", e.value, e.half_width);
    }
    // The file is a configuration epwd accepts.
    let cfg = epwd::service::DaemonConfig::load(Some(&out_dir().join("params.toml"))).unwrap();
    assert_eq!(cfg.params, id.params);
    // The CLF with what was identified tracks as it does with the truth.
    let with_truth = paper_rms_on_chair_b(truth);
    let with_identified = paper_rms_on_chair_b(id.params);
    let with_table_1 = paper_rms_on_chair_b(epw_model::Params::TABLE_1);
    println!(
        "paper scenario on chair-b, CLF RMS error: truth {with_truth:.5}, identified {with_identified:.5}, Table 1 {with_table_1:.5} rad/s"
    );
    assert!(with_identified <= 1.10 * with_truth, "{with_identified} vs {with_truth}");
}

#[test]
fn any_fault_or_deflection_ends_the_test_at_once_and_the_chair_comes_to_rest() {
    // An emergency stop 5 s into the floor stage.
    let mut s = chair_b();
    s.plant.on_blocks = Some(false);
    s.faults.push(epw_plant::Fault { kind: epw_plant::FaultKind::EmergencyStop, start_s: 5.0, duration_s: 0.2 });
    let (log, phase) = commission::run_lockstep(
        &s,
        setup(&s, ControllerKind::ClfObserver),
        epw_plant::PlantConfig::default(),
        Stage::Floor,
        Limits::for_stage(Stage::Floor),
    )
    .unwrap();
    assert!(matches!(phase, Phase::Aborted(commission::Abort::Supervisor { .. })), "{phase:?}");
    // The last commands: Enable off (the stop latched, the brakes hold).
    let last = log.lines().rev().find_map(|l| {
        let f = can_proto::log::parse_line(l).ok()?.frame.to_frame()?;
        can_proto::VoltageCommand::decode(&f).ok()
    });
    assert!(last.is_some_and(|v| !v.enable), "{last:?}");
    // A voltage limit too low for the wheels to turn far still completes;
    // a speed limit below what the program reaches ends it by the limit.
    let tight = Limits { max_speed_rad_s: 0.5, ..Limits::for_stage(Stage::Floor) };
    let (_, phase) =
        commission::run_lockstep(&s, setup(&s, ControllerKind::ClfObserver), epw_plant::PlantConfig::default(), Stage::Floor, tight)
            .unwrap();
    assert!(matches!(phase, Phase::Aborted(commission::Abort::Speed { .. })), "{phase:?}");
}

/// Issue 24, commissioning as a sweep (`epw commission-sweep`): random
/// chairs, every identified key within ±40 % of Table 1, through both
/// stages and `identify`. Here the first 6 chairs of the shipped seed and
/// three it found hardest: each is commissioned, its `[params]` file is
/// one epwd accepts with what was identified, every key is within 1 % of
/// the truth and every interval holds it (the sweep's 200 chairs: worst
/// 0.96 %, La; docs/commissioning.md has the whole table).
#[test]
fn a_commissioning_sweep_identifies_random_chairs_into_files_epwd_accepts() {
    use epw_tools::commission::sweep;
    let out = out_dir().join("sweep");
    // The default space: feedback jitter to 1 ms (frames arrive a period
    // late and out of order), batteries with internal resistance.
    let space = sweep::Space::default();
    let all = sweep::run(24, 6, space, &out).unwrap();
    let check = |r: &sweep::ChairResult| {
        let bits = r.chair.counts_per_rev.trailing_zeros();
        for (k, (e, t)) in sweep::KEYS.iter().zip(&r.keys) {
            let err = (e.value / t - 1.0) * 100.0;
            println!("chair {} ({bits} bits) {k:<18} {err:+.3} %", r.chair.index);
            assert!(err.abs() < 1.0, "chair {} ({bits} bits): {k} {err:+.3} % off", r.chair.index);
            assert!(e.contains(*t), "chair {} ({bits} bits): {k} {} ± {} misses {t}", r.chair.index, e.value, e.half_width);
        }
        bits
    };
    for r in all {
        let r = r.unwrap_or_else(|e| panic!("{e}"));
        let cfg = epwd::service::DaemonConfig::load(Some(&r.params_path)).unwrap();
        assert!((cfg.params.ra_ohm / r.keys[0].0.value - 1.0).abs() < 1e-6, "the file holds what was identified");
        check(&r);
    }
    // Two 12-bit chairs whose floor fit was 19 % and 7 % off before its
    // filter was slowed for the encoder's quantisation (λ 20 -> 5 rad/s),
    // chair 123's La −7.6 % with one period's speed and −1.2 % with 10 ms
    // steps; a 14-bit chair with the noisiest currents (0.096 A), La +1.6 %
    // with one period's speed and +1.3 % with 10 ms steps.
    for (i, bits) in [(82, 12), (123, 12), (40, 14)] {
        let r = sweep::run_chair(sweep::draw(24, i, space), &out.join(format!("chair-{i}"))).unwrap();
        assert_eq!(check(&r), bits, "chair {i}'s encoder");
    }
    // Bad spaces are refused by name.
    assert!(sweep::run(24, 0, space, &out).is_err());
    assert!(sweep::run(24, 1, sweep::Space { spread: 1.5, ..space }, &out).is_err());
}

/// Each feedback frame of `log` moved to the next period, after that
/// period's command, R and L in an order drawn from `seed`: what a drive's
/// jitter of up to a period does to a log.
fn late_and_shuffled(log: &str, seed: u64) -> String {
    let mut rng = epw_plant::rng::SplitMix64::new(seed);
    let mut ticks: Vec<(String, Vec<String>)> = Vec::new();
    for line in log.lines().filter(|l| !l.trim().is_empty()) {
        let t = line.split(')').next().unwrap().to_string();
        if ticks.last().is_none_or(|(t0, _)| *t0 != t) {
            ticks.push((t, Vec::new()));
        }
        ticks.last_mut().unwrap().1.push(line.to_string());
    }
    let is_fb = |l: &str| l.contains(" 040#") || l.contains(" 041#");
    let mut out = String::new();
    let mut carried: Vec<String> = Vec::new();
    for (t, lines) in &ticks {
        if rng.uniform() < 0.5 {
            carried.reverse();
        }
        for l in carried.drain(..) {
            out.push_str(&format!("{t}){}\n", l.split_once(')').unwrap().1));
        }
        for l in lines {
            if is_fb(l) {
                carried.push(l.clone());
            } else {
                out.push_str(l);
                out.push('\n');
            }
        }
    }
    out
}

#[test]
fn frames_a_period_late_and_out_of_order_are_put_back_in_their_period_and_identify_the_same() {
    use epw_tools::commission::sweep;
    let out = out_dir().join("late");
    let chair = sweep::draw(24, 1, sweep::Space { max_jitter_ms: 0.0, ..sweep::Space::default() });
    let on_time = sweep::run_chair(chair.clone(), &out.join("on-time")).unwrap();
    let mut late = Vec::new();
    for stage in [Stage::Blocks, Stage::Floor] {
        let src = std::fs::read_to_string(out.join("on-time").join(format!("{}.log", stage.name()))).unwrap();
        let p = out.join(format!("late-{}.log", stage.name()));
        std::fs::write(&p, late_and_shuffled(&src, 7)).unwrap();
        late.push(identify::read_log(&p, stage, chair.counts_per_rev).unwrap());
        let a = identify::read_log(&out.join("on-time").join(format!("{}.log", stage.name())), stage, chair.counts_per_rev).unwrap();
        // The same periods, one later on the log's clock, each with the
        // command of the period after its own until the delay is found.
        let b = late.last().unwrap().with_command_delay(1);
        let n = a.samples.len().min(b.samples.len()) - 2;
        let off = b.samples.iter().position(|s| (s.t_s - a.samples[1].t_s - 1e-3).abs() < 1e-9).expect("the first periods are there");
        for k in 2..n - off {
            let (x, y) = (a.samples[k], b.samples[k + off - 1]);
            assert_eq!((x.theta_rad, x.current_a), (y.theta_rad, y.current_a), "period {k}");
            assert_eq!((x.voltage_v, x.enabled, x.continuous), (y.voltage_v, y.enabled, y.continuous), "period {k}");
        }
    }
    let id = identify::identify(&late[..1], &late[1..], &epw_model::Params::TABLE_1, chair.counts_per_rev).unwrap();
    assert_eq!(id.electrical[0].delay_periods, 1, "the late command is found as a delay");
    let base = on_time.keys.iter().map(|(e, _)| e.value);
    let late_keys = [id.ra_ohm.value, id.la_h.value, id.k_nm_per_a.value, id.inertia_kg_m2.value, id.viscous_nm_s_per_rad.value];
    for ((k, a), b) in sweep::KEYS.iter().zip(base).zip(late_keys) {
        assert!((b / a - 1.0).abs() < 1e-3, "{k}: {a} on time, {b} late");
    }
    let c = id.chassis.unwrap();
    for (k, a, b) in [("mass", on_time.keys[5].0.value, c.mass_kg.value), ("yaw", on_time.keys[6].0.value, c.yaw_inertia_kg_m2.value)] {
        assert!((b / a - 1.0).abs() < 1e-3, "{k}: {a} on time, {b} late");
    }
}
