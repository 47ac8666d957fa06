//! Driving as users need it (issue 15), in process: the daemon's scan cycle
//! against the plant emulator in lockstep over the in-memory bus. The
//! battery on the bus (saturation at the measured supply, derating, the
//! controlled stop of a long climb), the drive inhibit and the switch-off
//! (a sweep over when they come, the slope, the input and the control
//! law), and the drive profiles (switched only at standstill).
//!
//! New tests of what the person in the chair feels while driving go here;
//! faults and their reactions go in `inprocess.rs`, the sweeps' own tests
//! in `sweep.rs`.

use can_proto::{BatteryLevel, FaultCode, SupervisorState};
use epw_control::ControllerKind;
use epw_cycle::battery::BatteryConfig;
use epw_cycle::cycle::CycleConfig;
use epw_cycle::profiles::{DriveProfile, ProfileSet};
use epw_plant::{FaultKind, PlantCommand, PlantConfig};
use epw_tests::{Lockstep, Sample};
use epw_tools::sim::{DaemonSetup, Scenario};
use std::path::PathBuf;

fn scenario(name: &str) -> Scenario {
    Scenario::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios").join(name)).unwrap()
}

fn cfg(kind: ControllerKind) -> CycleConfig {
    CycleConfig { controller: kind, ..CycleConfig::default() }
}

fn max_abs_speed(s: &Sample) -> f64 {
    s.plant.omega_rad_s[0].abs().max(s.plant.omega_rad_s[1].abs())
}

/// The long climb of `config/scenarios/long-climb.toml` (the figure in
/// docs/driving.md): the level only falls while climbing, through every
/// threshold in order, judged on the open circuit the daemon estimates
/// (within 0.1 V of the emulator's, the resistance within 20 %); every
/// command is within the supply its bridge measured and within 50 mV of
/// the true supply it meets; the speeds are derated, then the limp home
/// crawls; at Critical the chair comes to a controlled stop (the bridges on
/// until it is at rest, no roll-back) and the BatteryLow fault latches, with
/// under 4 % of the charge left.
#[test]
fn a_long_climb_derates_warns_and_stops_in_a_controlled_way() {
    let s = scenario("long-climb.toml");
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    let n = (s.duration_s * 1000.0) as usize;
    let samples = ls.run(n);
    let rank = |l: BatteryLevel| match l {
        BatteryLevel::Unknown => 9,
        BatteryLevel::Normal => 0,
        BatteryLevel::Derated => 1,
        BatteryLevel::Low => 2,
        BatteryLevel::Limp => 3,
        BatteryLevel::Critical => 4,
    };
    let mut first_at = [f64::NAN; 5];
    let mut worst_over_limit = 0.0f64;
    let mut worst_over_truth = 0.0f64;
    let mut worst_ocv = 0.0f64;
    let mut worst_r = 0.0f64;
    let mut last_rank = 0;
    let stop_at = samples.iter().position(|x| x.daemon.state == SupervisorState::Stopping).expect("never stopped");
    for x in &samples[..stop_at] {
        let b = x.daemon.battery;
        let r = rank(b.level);
        assert!(r >= last_rank && r != 9, "t {}: level {:?} after rank {last_rank}", x.plant.t_s, b.level);
        last_rank = r;
        if first_at[r].is_nan() {
            first_at[r] = x.plant.t_s;
        }
        for w in 0..2 {
            worst_over_limit = worst_over_limit.max(x.daemon.voltage_v[w].abs() - b.limit_v[w]);
            worst_over_truth = worst_over_truth.max(x.daemon.voltage_v[w].abs() - x.supply_v);
        }
        if x.plant.t_s > 3.0 {
            worst_ocv = worst_ocv.max((b.ocv_v - x.open_circuit_v).abs());
            worst_r = worst_r.max((b.resistance_ohm / 0.05 - 1.0).abs());
        }
    }
    first_at[4] = samples[stop_at].plant.t_s;
    assert!(worst_over_limit <= 0.0, "a command beyond the monitor's limit by {worst_over_limit} V");
    assert!(worst_over_truth <= 0.05, "a command beyond the true supply by {worst_over_truth} V");
    assert!(worst_ocv < 0.1, "the open circuit estimated {worst_ocv} V off the truth");
    assert!(worst_r < 0.2, "the resistance estimated {:.0} % off the truth", 100.0 * worst_r);
    assert!(first_at.iter().all(|t| t.is_finite()), "levels reached at {first_at:?}");
    assert!(samples[stop_at].state_of_charge < 0.04, "stopped at {} of the charge", samples[stop_at].state_of_charge);
    // The limp home: a crawl at a quarter of the speeds.
    let limp = &samples[((first_at[3] + 2.0) * 1000.0) as usize];
    assert!((limp.plant.v_m_s - 0.25 * 0.6).abs() < 0.01, "limping at {} m/s", limp.plant.v_m_s);
    let stop = &samples[stop_at];
    assert_eq!(stop.daemon.fault, FaultCode::BatteryLow);
    assert_eq!(stop.daemon.battery.level, BatteryLevel::Critical);
    // Derated: at the stop the chair climbed at under half its full speed.
    let v_full = samples[(first_at[0] as usize + 8) * 1000].plant.v_m_s;
    assert!(stop.plant.v_m_s < 0.5 * v_full, "{} m/s at the stop, {v_full} m/s before derating", stop.plant.v_m_s);
    // The controlled stop: bridges on until at rest, then Fault, the chair
    // held by the brakes (no roll-back down the ramp).
    let fault_at = samples.iter().position(|x| x.daemon.state == SupervisorState::Fault).expect("never faulted");
    for x in &samples[stop_at..fault_at] {
        assert!(x.daemon.enable, "t {}: the bridges cut while stopping", x.plant.t_s);
    }
    assert!(max_abs_speed(&samples[fault_at]) < 0.05, "faulted at {} rad/s", max_abs_speed(&samples[fault_at]));
    assert_eq!(samples.last().unwrap().daemon.fault, FaultCode::BatteryLow);
    let x_stop = samples[fault_at].plant.pos_m[0];
    // (The emulated brakes creep about 0.6 mm/s at the rim on 5°.)
    let x_end = samples[(fault_at + 2000).min(samples.len() - 1)].plant.pos_m[0];
    assert!(x_end > x_stop - 0.003, "rolled back {} m in the 2 s after the stop", x_stop - x_end);
    let peak_decel = samples[stop_at..fault_at].windows(21).map(|w| (w[20].plant.v_m_s - w[0].plant.v_m_s) / 0.02).fold(0.0f64, f64::min);
    assert!(peak_decel > -0.6, "the stop braked at {peak_decel} m/s² (limit 0.5)");
    println!(
        "long climb: Derated at {:.1} s, Low at {:.1} s, Limp at {:.1} s, Critical (stop) at {:.1} s from {:.3} m/s (full {:.3} m/s), at rest {:.2} s later, peak deceleration {:.2} m/s²; worst |open circuit − truth| {:.3} V, resistance {:.1} % off, command over the true supply {:.3} V",
        first_at[1],
        first_at[2],
        first_at[3],
        stop.plant.t_s,
        stop.plant.v_m_s,
        v_full,
        samples[fault_at].plant.t_s - stop.plant.t_s,
        -peak_decel,
        worst_ocv,
        100.0 * worst_r,
        worst_over_truth
    );
}

/// Issue 24's false stop: a battery at 80 % with 0.25 Ω sags by volts on a
/// 6° climb (its loaded voltage well below every threshold), and the chair
/// climbs on, slower (its supply is the motors' limit): the level is judged
/// on the open circuit, which is Normal; every command is within 50 mV of
/// the true supply it meets.
#[test]
fn a_charged_but_sagging_battery_does_not_stop_the_chair() {
    let s = Scenario::parse(
        "duration_s = 30.0\n[ground]\nslope_deg = 6.0\n[plant]\nbattery_state_of_charge = 0.8\nbattery_internal_resistance_ohm = 0.25\n[[joystick]]\nt_s = 1.0\nposition = \"N\"\n",
    )
    .unwrap();
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        let mut ls = Lockstep::new(&s, cfg(kind), PlantConfig::default());
        let v = ls.run(30_000);
        let lowest_supply = v.iter().map(|x| x.supply_v).fold(f64::INFINITY, f64::min);
        let over_truth = v.iter().flat_map(|x| x.daemon.voltage_v.map(|u| u.abs() - x.supply_v)).fold(f64::NEG_INFINITY, f64::max);
        let last = v.last().unwrap();
        assert!(lowest_supply < 21.0, "{kind:?}: the supply sagged only to {lowest_supply} V");
        assert!(v.iter().all(|x| x.daemon.fault == FaultCode::None), "{kind:?}: faulted {:?}", last.daemon.fault);
        assert_eq!((last.daemon.state, last.daemon.battery.level), (SupervisorState::Driving, BatteryLevel::Normal), "{kind:?}");
        assert!(over_truth <= 0.05, "{kind:?}: a command {over_truth} V beyond the true supply");
        assert!((last.daemon.battery.resistance_ohm - 0.25).abs() < 0.025, "{kind:?}: {:?}", last.daemon.battery);
        // Slower than on a stiff battery (0.8 m/s): the sagged supply is the
        // motors' limit, which is physics, not a stop.
        assert!(last.plant.v_m_s > 0.3, "{kind:?}: climbing at {} m/s", last.plant.v_m_s);
        println!(
            "{kind:?}: lowest supply {lowest_supply:.2} V, open circuit {:.3} V (true {:.3}), resistance {:.3} Ω, worst command over the supply {over_truth:.3} V, {:.2} m/s",
            last.daemon.battery.ocv_v, last.open_circuit_v, last.daemon.battery.resistance_ohm, last.plant.v_m_s
        );
    }
}

/// With no DriveSupply on the bus the level is Unknown, the command
/// saturates at the nominal `battery_v` and nothing is derated.
#[test]
fn without_supply_frames_the_nominal_applies() {
    let s = Scenario::parse("duration_s = 6.0\n[[joystick]]\nt_s = 0.5\nposition = \"N\"\n").unwrap();
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::Clf), PlantConfig::default());
    ls.plant.apply(PlantCommand::Fault { fault: FaultKind::StopSupply, duration_s: 100.0 }).unwrap();
    let v = ls.run(6000);
    let last = v.last().unwrap();
    assert_eq!((last.daemon.battery.level, last.daemon.battery.limit_v), (BatteryLevel::Unknown, [24.0; 2]));
    assert_eq!(last.daemon.battery.speed_fraction, 1.0);
    assert!(last.plant.v_m_s > 0.79, "{}", last.plant.v_m_s);
    assert_eq!(ls.cycle.counters().valid_supply, 0);
}

/// What interrupts the drive in the sweep below.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Interrupt {
    Charger,
    Seat,
    External,
    /// The DriveInhibit frames stop.
    Silent,
    /// The daemon is switched off (SIGTERM: `systemctl stop`, the power
    /// button).
    SwitchOff,
}

/// Runs one case: the chair drives `stick` on `slope_deg` from 0.5 s; at
/// `onset_s` the interrupt comes; 5 s later it goes (the stick still held),
/// 1 s after that the stick is centred, then pushed again. Returns the
/// violated invariants' names.
fn inhibit_case(kind: ControllerKind, slope_deg: f64, stick: &str, onset_s: f64, what: Interrupt) -> Vec<String> {
    let text = format!("duration_s = 20.0\n[ground]\nslope_deg = {slope_deg}\n[[joystick]]\nt_s = 0.5\nposition = \"{stick}\"\n");
    let s = Scenario::parse(&text).unwrap();
    let mut ls = Lockstep::new(&s, cfg(kind), PlantConfig::default());
    let sup = *ls.cycle.supervisor().config();
    let mut bad = Vec::new();
    let mut v = Vec::new();
    let k_onset = (onset_s * 1000.0) as usize;
    for _ in 0..k_onset {
        v.push(ls.step());
    }
    let was_driving = v.last().unwrap().daemon.state == SupervisorState::Driving;
    let speed_before = max_abs_speed(v.last().unwrap());
    match what {
        Interrupt::Charger => {
            ls.plant.apply(PlantCommand::Inhibit(epw_plant::InhibitInputs { charger: true, seat_raised: false, external: false })).unwrap()
        }
        Interrupt::Seat => {
            ls.plant.apply(PlantCommand::Inhibit(epw_plant::InhibitInputs { charger: false, seat_raised: true, external: false })).unwrap()
        }
        Interrupt::External => {
            ls.plant.apply(PlantCommand::Inhibit(epw_plant::InhibitInputs { charger: false, seat_raised: false, external: true })).unwrap()
        }
        Interrupt::Silent => ls.plant.apply(PlantCommand::Fault { fault: FaultKind::StopInhibit, duration_s: 5.0 }).unwrap(),
        Interrupt::SwitchOff => ls.timing.shutdown = true,
    }
    // The interrupt's reaction bound: the inputs' period (or the silence's
    // timeout), three cycles of slack.
    let bound_s = match what {
        Interrupt::Silent => (sup.inhibit_timeout_ms + 20.0) * 1e-3 + 0.004,
        Interrupt::SwitchOff => 0.004,
        _ => 0.020 + 0.004,
    };
    let mut reacted: Option<f64> = None;
    let mut at_rest_s: Option<f64> = None;
    let mut exited = false;
    for k in 0..5000 {
        let x = ls.step();
        let t = k as f64 * 1e-3;
        let st = x.daemon.state;
        if reacted.is_none() && matches!(st, SupervisorState::Stopping | SupervisorState::Inhibited) {
            reacted = Some(t);
        }
        if x.daemon.action == epw_cycle::supervisor::Action::Exit {
            exited = true;
        }
        let moving = max_abs_speed(&x) > sup.rest_speed_rad_s;
        if reacted.is_some() && at_rest_s.is_none() && !moving && matches!(st, SupervisorState::Inhibited) {
            at_rest_s = Some(t);
        }
        if moving && !x.daemon.enable && !exited && at_rest_s.is_none() && reacted.is_some() {
            bad.push(format!("bridges cut while moving at {:.3} rad/s, t+{t:.3} s", max_abs_speed(&x)));
            break;
        }
        if st == SupervisorState::Fault {
            bad.push(format!("Fault {:?} at t+{t:.3} s", x.daemon.fault));
            break;
        }
        // Inhibited, the torque is held only while the brakes close, at a
        // zero reference; it never drives.
        if at_rest_s.is_some() && (st == SupervisorState::Driving || x.daemon.reference.omega_rad_s != [0.0; 2] || moving) {
            bad.push(format!("drove while inhibited at t+{t:.3} s ({st:?})"));
            break;
        }
        v.push(x);
        if exited {
            break;
        }
    }
    let after = &v[k_onset..];
    if what != Interrupt::SwitchOff {
        match reacted {
            Some(r) if r <= bound_s => {}
            r => bad.push(format!("reacted after {r:?} s (bound {bound_s} s)")),
        }
        match at_rest_s {
            Some(t) if t <= sup.stop_timeout_s => {}
            t => bad.push(format!("not Inhibited at rest within the stop timeout ({t:?})")),
        }
        let want = match what {
            Interrupt::Charger => "charger",
            Interrupt::Seat => "seat-raised",
            Interrupt::External => "external",
            _ => "inhibit-input-silent",
        };
        let last = v.last().unwrap();
        if !last.daemon.inhibit.names().any(|n| n == want) || last.daemon.fault != FaultCode::Inhibited {
            bad.push(format!("the state does not say why: {:?} {:?}", last.daemon.fault, last.daemon.inhibit));
        }
    } else if !exited {
        bad.push("the switch-off did not end in Exit".into());
    }
    // The stop's deceleration: within the shaper's limit and a margin for
    // the slope's pull (measured over 20 ms windows of the true speed).
    let peak = after.windows(21).map(|w| ((w[20].plant.v_m_s - w[0].plant.v_m_s) / 0.02).abs()).fold(0.0f64, f64::max);
    if was_driving && peak > 0.5 + 0.35 {
        bad.push(format!("peak acceleration {peak:.2} m/s² during the stop"));
    }
    if !bad.is_empty() || what == Interrupt::SwitchOff {
        return bad;
    }
    // The inhibit goes with the stick still held: WaitNeutral, no motion.
    match what {
        Interrupt::Silent => {
            let left = 5000 - v.len().saturating_sub(k_onset);
            for _ in 0..left {
                v.push(ls.step());
            }
        }
        _ => {
            ls.plant.apply(PlantCommand::Inhibit(epw_plant::InhibitInputs { charger: false, seat_raised: false, external: false })).unwrap()
        }
    }
    let x0 = ls.plant.status().pos_m;
    for _ in 0..1000 {
        let x = ls.step();
        if x.daemon.enable || x.daemon.state == SupervisorState::Driving {
            bad.push(format!("drove when the inhibit went with the stick held ({:?})", x.daemon.state));
            break;
        }
    }
    let x1 = ls.plant.status().pos_m;
    if (x1[0] - x0[0]).hypot(x1[1] - x0[1]) > 0.01 {
        bad.push("moved while waiting for neutral".into());
    }
    if ls.cycle.supervisor().state() != SupervisorState::WaitNeutral {
        bad.push(format!("{:?} after the inhibit went, the stick held", ls.cycle.supervisor().state()));
    }
    // Centre, then drive again.
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    for _ in 0..100 {
        ls.step();
    }
    ls.plant.apply(PlantCommand::JoystickScenario).unwrap();
    for _ in 0..2000 {
        ls.step();
    }
    if ls.cycle.supervisor().state() != SupervisorState::Driving {
        bad.push(format!("did not drive again ({:?})", ls.cycle.supervisor().state()));
    }
    let _ = speed_before;
    bad
}

/// Issue 15, drive inhibit: over when it comes (at rest, accelerating,
/// cruising, turning), the slope (flat, up and down 4°), the input (each of
/// the three, the frames' silence) and the switch-off, and the control law:
/// the chair reacts within the inputs' period, comes to a controlled stop
/// (the bridges on until at rest, the deceleration within the shaper's
/// limit and the slope's pull), the state says why, it does not drive while
/// inhibited, and when the inhibit goes with the stick held it waits for
/// neutral before it drives again. Violations counted: none.
#[test]
fn an_inhibit_or_a_switch_off_is_a_controlled_stop_over_the_space() {
    let mut cases = 0;
    let mut violations = Vec::new();
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        for slope in [0.0, 4.0, -4.0] {
            for (stick, onset) in [("N", 0.3), ("N", 1.2), ("N", 4.0), ("NE", 4.0)] {
                for what in [Interrupt::Charger, Interrupt::Seat, Interrupt::External, Interrupt::Silent, Interrupt::SwitchOff] {
                    // One input for the moments already covered by another.
                    if what == Interrupt::External && onset != 4.0 {
                        continue;
                    }
                    cases += 1;
                    for v in inhibit_case(kind, slope, stick, onset, what) {
                        violations.push(format!("{} slope {slope} {stick} at {onset} s, {what:?}: {v}", kind.name()));
                    }
                }
            }
        }
    }
    println!("inhibit and switch-off sweep: {cases} cases, {} violations", violations.len());
    assert!(violations.is_empty(), "{} of {cases} cases:\n{}", violations.len(), violations.join("\n"));
}

/// Issue 15, drive profiles: the button at standstill moves to the next
/// (indoor: 0.5 m/s at full forward); pressed while driving it is refused
/// and the profile kept; DaemonStatus tells the bus which is active.
#[test]
fn profiles_switch_only_at_standstill() {
    let s = Scenario::parse("duration_s = 30.0\n[[joystick]]\nt_s = 2.0\nposition = \"N\"\n").unwrap();
    let (set, names) = ProfileSet::resolve(&Default::default(), &DriveProfile::shipped(), &Default::default()).unwrap();
    let setup = DaemonSetup { battery: BatteryConfig::default(), ..DaemonSetup::from_cycle(cfg(ControllerKind::ClfObserver)) };
    let mut ls = Lockstep::with_setup(&s, setup.with_profiles(set), PlantConfig::default()).unwrap();
    ls.run(500);
    ls.plant.apply(PlantCommand::ProfileButton { duration_ms: 100.0 }).unwrap();
    ls.run(500);
    assert_eq!((ls.cycle.active_profile(), names[1].as_str()), (1, "indoor"));
    assert_eq!(ls.plant.status().daemon_profile, Some(1), "DaemonStatus carries the profile");
    // Full forward in indoor: 0.5 m/s.
    let v = ls.run(6000);
    let top = v.iter().map(|x| x.plant.v_m_s).fold(0.0f64, f64::max);
    assert!((top - 0.5).abs() < 0.01, "indoor top speed {top} m/s");
    // Pressed while driving: refused, the profile kept, the speed too.
    ls.plant.apply(PlantCommand::ProfileButton { duration_ms: 100.0 }).unwrap();
    let v = ls.run(3000);
    assert_eq!((ls.cycle.active_profile(), ls.cycle.counters().profile_refused), (1, 1));
    assert!(v.iter().all(|x| x.plant.v_m_s < 0.51), "sped up after a refused switch");
    // The socket's request while driving: refused too.
    ls.cycle.request_profile(0);
    ls.run(10);
    assert_eq!((ls.cycle.active_profile(), ls.cycle.counters().profile_refused), (1, 2));
    // Stopped: the request applies, and so does a number out of range not.
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    ls.run(4000);
    ls.cycle.request_profile(7);
    ls.run(10);
    assert_eq!(ls.cycle.active_profile(), 1, "no profile 7");
    ls.cycle.request_profile(2);
    ls.run(10);
    assert_eq!(ls.cycle.active_profile(), 2);
    assert_eq!(ls.cycle.counters().profile_changes, 2);
}

/// Issue 24, roll-back protection: a chair heavier and weaker than its
/// configuration (1.6× the mass, k 15 % low) on slopes it cannot climb,
/// the stick full forward, under both closed-loop laws: the motors
/// saturate, the chair starts to roll back, and the daemon faults RollBack
/// after `roll_back_m` against the reference; the brakes hold within their
/// engage time and five periods of the fault; the chair comes to rest on
/// them, the whole roll-back (measured on the emulator's true position)
/// within the bound the sweep's invariant uses. On the paper's 4° with the
/// configured chair nothing of the kind happens. On 12° even the configured
/// chair cannot climb (its envelope holds 12.4° at rest, a crawl is out of
/// reach): the daemon says `beyond` the envelope and refuses the uphill
/// direction, so the chair stays on its brakes with the motors' torque
/// held, where before it drove into the slope and rolled back (and that
/// chair is beyond its brakes too: 40 N·m each cannot hold 240 kg there).
#[test]
fn a_chair_that_cannot_climb_brakes_instead_of_rolling_back() {
    let engage_s = 0.15;
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        // (slope, heavy, holds): the configured chair on 4° climbs, the
        // heavy one on 7° holds its place at the battery's limit (a stall,
        // not a roll-back); on 8° it cannot; 12° is beyond the envelope.
        for (slope_deg, heavy, holds) in [(4.0f64, false, true), (7.0, true, true), (8.0, true, false), (12.0, true, false)] {
            let plant = if heavy { "mass_kg = 240.0\nk_nm_per_a = 2.4565\n" } else { "" };
            let text = format!(
                "duration_s = 12.0\n[ground]\nslope_deg = {slope_deg}\n[plant]\n{plant}brake_engage_ms = 150.0\n\
                 [[joystick]]\nt_s = 1.0\nposition = \"N\"\n"
            );
            let s = Scenario::parse(&text).unwrap();
            let mut ls = Lockstep::new(&s, cfg(kind), PlantConfig::default());
            let z = |x: &Sample| x.plant.pos_m[2];
            let first = ls.step();
            let (mut top, mut fault_at, mut braked_at, mut last) = (z(&first), None, None, first);
            for _ in 1..12_000 {
                let x = ls.step();
                if x.daemon.fault == FaultCode::RollBack && fault_at.is_none() {
                    fault_at = Some(x.plant.t_s);
                }
                if fault_at.is_some() && braked_at.is_none() && x.brake_applied == [true, true] {
                    braked_at = Some(x.plant.t_s);
                }
                if fault_at.is_none() {
                    top = top.max(z(&x));
                }
                last = x;
            }
            let what = format!("{kind:?} on {slope_deg}°, heavy {heavy}");
            assert_eq!(last.daemon.envelope.beyond, slope_deg >= 12.0, "{what}: {:?}", last.daemon.envelope);
            if slope_deg >= 12.0 {
                assert_eq!((fault_at, last.daemon.fault), (None, FaultCode::None), "{what}: refused, not faulted");
                let moved = (top - z(&last)).abs() / slope_deg.to_radians().sin();
                // (A creep of about 1 mm/s: this world is beyond its brakes,
                // the motors' held torque makes up the rest.)
                assert!(moved < 0.02 && last.brake_applied == [true, true], "{what}: moved {moved:.3} m, brakes {:?}", last.brake_applied);
                eprintln!("{what}: beyond the envelope, uphill refused: the chair moved {:.1} mm on its brakes", moved * 1e3);
                continue;
            }
            if holds {
                assert_eq!(fault_at, None, "{what}: within the envelope, no roll-back fault");
                let rolled = (top - z(&last)) / slope_deg.to_radians().sin();
                assert!(rolled < 0.05, "{what}: rolled back {rolled:.3} m");
                assert!(heavy || z(&last) > 0.1, "{what}: it climbed ({} m)", z(&last));
                continue;
            }
            let t_f = fault_at.unwrap_or_else(|| panic!("{what}: no RollBack"));
            let t_b = braked_at.unwrap_or_else(|| panic!("{what}: the brakes never held"));
            assert!(t_b - t_f <= engage_s + 5e-3 + 1e-9, "{what}: brakes {:.3} s after the fault", t_b - t_f);
            // The bound of the sweep's invariant, for this world.
            let sin = slope_deg.to_radians().sin();
            let rolled = (top - z(&last)) / sin;
            assert!(!last.daemon.enable, "{what}: the bridges off once the brakes hold");
            let bound = epw_tools::sim::sweep::roll_back_bound_m(epw_tools::sim::sweep::RollBackWorld {
                slope_rad: slope_deg.to_radians(),
                mass_kg: s.world.mass_kg,
                wheel_radius_m: s.world.wheel_radius_m,
                gravity_m_s2: s.world.gravity_m_s2,
                brake_torque_nm: PlantConfig::default().brake_torque_nm,
                brake_engage_s: engage_s,
                roll_back_m: 0.05,
                period_s: 1e-3,
            })
            .unwrap_or_else(|| panic!("{what}: beyond the brakes"));
            assert!(rolled <= bound, "{what}: rolled back {rolled:.3} m, bound {bound:.3} m");
            assert!(last.plant.v_m_s.abs() < 0.01, "{what}: at rest on the brakes ({} m/s)", last.plant.v_m_s);
            eprintln!("{what}: RollBack at {t_f:.3} s, brakes at +{:.3} s, rolled back {rolled:.3} m (bound {bound:.3} m)", t_b - t_f);
        }
    }
}

/// Issue 24, dynamic stability: a chair whose centre of mass is high (1.0 m,
/// configured and true: a raised seat) pulling away hard up 6° (a profile
/// of 1.5 m/s²).
/// With the shipped margin the shaper's acceleration is capped at the
/// slope so that the castors keep a tenth of the weight: the emulator's
/// axle loads never go below zero (no tip), the castors' least share is
/// near the margin, and the chair still gets going. With the margin off
/// (`axle_load_margin = 0`) the same start takes the castors' load below
/// zero for long enough to lift them over 1 cm: the emulator counts the
/// tip, so the check can fail.
#[test]
fn a_high_chair_pulling_away_uphill_keeps_its_castors_down() {
    let text = "duration_s = 14.0\n[params]\ncom_height_m = 1.0\n[plant]\ncom_height_m = 1.0\n[ground]\nslope_deg = 6.0\n\
                [shaping]\nmax_forward_m_s = 0.5\nmax_accel_m_s2 = 1.5\nmax_jerk_m_s3 = 10.0\n[[joystick]]\nt_s = 1.0\nposition = \"N\"\n";
    let s = Scenario::parse(text).unwrap();
    let margin_for = |m: f64| {
        let mut setup = DaemonSetup::from_cycle(cfg(ControllerKind::ClfObserver));
        setup.supervisor.axle_load_margin = m;
        let mut ls = Lockstep::with_setup(&s, setup, PlantConfig::default()).unwrap();
        let v = ls.run(14_000);
        let least_castors = v.iter().map(|x| x.axle_loads[1]).fold(f64::INFINITY, f64::min);
        let top = v.iter().map(|x| x.plant.v_m_s).fold(0.0f64, f64::max);
        let lift = v.iter().map(|x| x.wheel_lift_m[0]).fold(0.0f64, f64::max);
        (ls.plant.status().counters.tips, least_castors, top, v.last().unwrap().daemon.envelope.accel_cap_m_s2, lift)
    };
    let (tips, least, top, cap, lift) = margin_for(0.1);
    eprintln!(
        "margin 10 %: {tips} tipping periods, castors' least share {least:.3}, lifted {lift:.4} m, top speed {top:.3} m/s, acceleration capped at {cap:.3} m/s²"
    );
    // (At rest this chair keeps only 8.9 % on its castors up 6°: below the
    // margin, so the cap is the floor that lets a stop end.)
    let want_cap = epw_model::stability::accel_limits_m_s2(&s.params, 6f64.to_radians(), 0.1).1.max(epw_cycle::cycle::MIN_ACCEL_M_S2);
    assert!((cap - want_cap).abs() < 0.01, "cap {cap} for {want_cap}");
    assert_eq!((tips, lift), (0, 0.0), "tipped with the margin");
    assert!(least > 0.06, "the castors kept only {least:.3} of the weight");
    assert!(top > 0.45, "the chair must still get going ({top} m/s)");
    let (tips, least, _, _, lift) = margin_for(0.0);
    eprintln!("margin off: {tips} tipping periods, castors' least share {least:.3}, lifted {lift:.3} m");
    assert!(tips > 0 && least < 0.0 && lift > 0.01, "the unlimited start must lift the castors ({tips}, {least}, {lift})");
}

/// Issue 24, warm windings: the chair driven into a kerb that holds both
/// wheels, the stick full forward for two minutes. The motors stall at the
/// battery's limit and their windings warm by I²R (the emulator's, which
/// set its Ra; the daemon's estimate from the measured currents, noisy and
/// offset, with the same `[params]`). With the estimate the plausibility
/// residual and the CLF use the warm Ra: no fault; past 110 °C the current
/// is derated, so the winding stays below its 140 °C limit; the estimate
/// is within 5 K of the truth throughout. Without it (the windings not in
/// `[params]`, the world as warm) the residual of a winding 40 % warmer than
/// configured trips `Implausible`: the hazard the estimate removes.
#[test]
fn a_wheel_stalled_against_a_kerb_derates_instead_of_tripping() {
    let thermal = "winding_heat_capacity_j_per_k = 150.0\nwinding_thermal_resistance_k_per_w = 0.8\n";
    let world = format!("[plant]\n{thermal}current_noise_a = 0.05\ncurrent_offset_a = 0.05\n");
    let timeline = "[[joystick]]\nt_s = 1.0\nposition = \"N\"\n[[fault]]\nkind = \"kerb\"\nstart_s = 0.5\nduration_s = 200.0\n";
    let run = |params: &str| {
        let s = Scenario::parse(&format!("duration_s = 122.0\n[params]\n{params}{world}{timeline}")).unwrap();
        let mut ls = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
        ls.run(122_000)
    };
    let v = run(thermal);
    let mut worst_err = 0.0f64;
    let mut hottest = 0.0f64;
    let mut derated_at = None;
    for x in &v {
        for (estimate, truth) in x.daemon.winding_temp_c.iter().zip(x.winding_temp_c) {
            worst_err = worst_err.max((estimate - truth).abs());
            hottest = hottest.max(truth);
        }
        if derated_at.is_none() && x.daemon.current_limit_a[0].is_finite() {
            derated_at = Some(x.plant.t_s);
        }
    }
    let last = v.last().unwrap();
    let moved = last.plant.pos_m[0].abs();
    eprintln!(
        "kerb, estimate on: derated from {derated_at:?} s, hottest winding {hottest:.1} °C, estimate within {worst_err:.2} K, final current {:.2} A (limit {:.2} A), state {:?} {:?}, moved {moved:.3} m",
        last.plant.current_a[0], last.daemon.current_limit_a[0], last.daemon.state, last.daemon.fault
    );
    assert!(
        v.iter().all(|x| x.daemon.fault == FaultCode::None),
        "faulted {:?}",
        v.iter().find(|x| x.daemon.fault != FaultCode::None).map(|x| (x.plant.t_s, x.daemon.fault))
    );
    assert_eq!(last.daemon.state, SupervisorState::Driving);
    assert!(derated_at.is_some_and(|t| t > 20.0), "never derated ({derated_at:?})");
    assert!(worst_err < 5.0, "the estimate {worst_err} K off");
    assert!(hottest < 140.0 && hottest > 110.0, "the winding reached {hottest} °C");
    // (The kerb holds as the brakes do: a creep of about 1 mm/s.)
    assert!(moved < 0.2, "the kerb held: {moved} m");
    // Without the thermal keys: the armature fit's temperature (its
    // resistance's rise since it was first credible) derates instead; the
    // configured-Ra residual used to trip Implausible at 83 s here.
    let v = run("");
    let trip = v.iter().find(|x| x.daemon.fault != FaultCode::None).map(|x| (x.plant.t_s, x.daemon.fault, x.winding_temp_c[0]));
    let derated_at = v.iter().find(|x| x.daemon.current_limit_a[0].is_finite()).map(|x| x.plant.t_s);
    let hottest = v.iter().map(|x| x.winding_temp_c[0].max(x.winding_temp_c[1])).fold(0.0, f64::max);
    let worst_err =
        v.iter().filter(|x| x.plant.t_s > 5.0).map(|x| (x.daemon.winding_temp_c[0] - x.winding_temp_c[0]).abs()).fold(0.0, f64::max);
    eprintln!(
        "kerb, fitted: fault {trip:?}, derated from {derated_at:?} s, hottest {hottest:.1} °C, fit within {worst_err:.1} K after 5 s"
    );
    assert_eq!(trip, None, "the fitted armature must not trip");
    assert!(derated_at.is_some_and(|t| t > 20.0), "never derated ({derated_at:?})");
    assert!(hottest < 145.0, "the winding reached {hottest} °C");
    assert!(worst_err < 10.0, "the fitted temperature {worst_err} K off");
}

/// Issue 24: dead and stuck sensors on the right drive. The plausibility
/// residual `u − Ra i − k ω` misses the dead sensor's term (`Ra·i` for the
/// current, `k·ω` for the encoder) and crosses 6 V through its 50 ms filter
/// (`50 ms · ln(R / (R − 6 V))` for a step of `R`, slower because the law
/// reacts to the false reading: the observer's load estimate falls with the
/// current). The bound stated and asserted: **within 100 ms of the onset
/// wherever the missing term is at least 9 V** (a dead current sensor
/// above 4.1 A, a stuck encoder above 3.1 rad/s, 0.62 m/s), over climbs of
/// 3°, 4° and 6° at full speed. Below 6 V the check cannot see it (a dead
/// current sensor cruising on the flat at 1.4 A: asserted unseen, the
/// check's honest limit). A current sensor stuck at a steady climb's value
/// is right until the current changes: the stop at 5 s makes it wrong, and
/// it is caught within 0.5 s of that.
#[test]
fn dead_and_stuck_sensors_are_implausible_within_the_bound() {
    let p = epw_model::Params::TABLE_1;
    let run = |slope: f64, kind: &str| {
        let s = Scenario::parse(&format!(
            "duration_s = 7.0\n[ground]\nslope_deg = {slope}\n[[joystick]]\nt_s = 0.5\nposition = \"N\"\n[[joystick]]\nt_s = 5.0\nposition = \"C\"\n\
             [[fault]]\nkind = \"{kind}\"\ntarget = \"feedback_r\"\nstart_s = 4.0\nduration_s = 10.0\n"
        ))
        .unwrap();
        let mut ls = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
        let v = ls.run(7000);
        let onset = *v.iter().find(|x| x.plant.t_s >= 4.0).unwrap();
        let fault = v.iter().find(|x| x.daemon.fault != FaultCode::None).map(|x| (x.plant.t_s, x.daemon.fault));
        (onset, fault)
    };
    let mut seen = 0;
    for slope in [3.0, 4.0, 6.0] {
        for kind in ["dead_current_sensor", "stuck_encoder"] {
            let (onset, fault) = run(slope, kind);
            let term =
                if kind == "stuck_encoder" { p.k_nm_per_a * onset.plant.omega_rad_s[0] } else { p.ra_ohm * onset.plant.current_a[0] };
            let caught = fault.map(|(t, f)| (t - 4.0, f));
            eprintln!("{kind} up {slope}°: missing term {term:.1} V, caught {caught:?}");
            if term >= 9.0 {
                let (dt, f) = caught.unwrap_or_else(|| panic!("{kind} up {slope}°: never caught"));
                assert!(f == FaultCode::Implausible && (0.0..=0.1).contains(&dt), "{kind} up {slope}°: {f:?} after {dt} s");
                seen += 1;
            }
        }
    }
    assert!(seen >= 4, "the space must exercise the bound ({seen} cases)");
    // The honest limit: a dead current sensor on the flat (1.4 A, 3 V) goes unseen.
    let (onset, fault) = run(0.0, "dead_current_sensor");
    assert!(p.ra_ohm * onset.plant.current_a[0] < 6.0);
    assert_eq!(fault, None, "a missing term below the threshold is not seen by this check");
    // Stuck at the climb's current: caught once the stop changes it.
    let (_, fault) = run(4.0, "stuck_current_sensor");
    let (t, f) = fault.expect("a stuck current sensor never caught");
    eprintln!("stuck_current_sensor up 4°: {f:?} at {t:.3} s (the stop at 5 s)");
    assert!(f == FaultCode::Implausible && (5.0..=5.5).contains(&t), "{f:?} at {t}");
}

/// Issue 24, position hold: a user half again as heavy as configured stops
/// on 6° (within the envelope: that chair holds up to 8.2°) and lets go of
/// the stick. The plain CLF feeds forward the configured mass's gravity
/// only: without the hold the chair creeps downhill at 15 mm/s, faster than
/// the rest speed, so it never even reaches Ready and creeps on with the
/// stick released (found writing this test). With the hold the wheels'
/// travel is bent back: the chair comes to rest, Ready, within a few
/// millimetres of where it stopped, and the brakes park on time (5 s).
/// Both laws (the observer already holds; the hold must not disturb it).
#[test]
fn position_hold_keeps_a_heavier_user_where_the_chair_stopped() {
    let text = "duration_s = 12.0\n[plant]\nmass_kg = 225.0\n[ground]\nslope_deg = 6.0\n\
                [[joystick]]\nt_s = 0.5\nposition = \"N\"\n[[joystick]]\nt_s = 2.5\nposition = \"C\"\n";
    let s = Scenario::parse(text).unwrap();
    let sin = 6f64.to_radians().sin();
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        let run = |kp: f64| {
            let mut setup = DaemonSetup::from_cycle(cfg(kind));
            setup.supervisor.position_hold_per_s = kp;
            let mut ls = Lockstep::with_setup(&s, setup, PlantConfig::default()).unwrap();
            ls.run(12_000)
        };
        let off = run(0.0);
        let on = run(4.0);
        // Stopped by 4 s (the stop from 0.8 m/s takes about 1.6 s).
        let z = |v: &[Sample], t: f64| v.iter().find(|x| x.plant.t_s >= t).unwrap().plant.pos_m[2];
        let creep_off = (z(&off, 4.0) - off.last().unwrap().plant.pos_m[2]) / sin;
        let ready =
            on.iter().position(|x| x.plant.t_s > 2.5 && x.daemon.state == SupervisorState::Ready).expect("never Ready with the hold");
        let parked = ready + on[ready..].iter().position(|x| x.brake_applied == [true, true]).expect("never parked");
        let creep_on = (z(&on, 4.0) - on[parked].plant.pos_m[2]) / sin;
        let held = on[parked].plant.t_s - on[ready].plant.t_s;
        eprintln!(
            "{kind:?}, 1.5x mass on 6°: without the hold it crept {:.1} mm in 8 s (state {:?}); with it {:.2} mm until the brakes parked {held:.2} s after Ready",
            creep_off * 1e3,
            off.last().unwrap().daemon.state,
            creep_on * 1e3
        );
        assert!(on.iter().all(|x| x.daemon.fault == FaultCode::None), "{kind:?}: faulted with the hold");
        assert!(creep_on.abs() < 0.003, "{kind:?}: crept {creep_on} m with the hold");
        assert!(held > 4.9, "{kind:?}: the brakes closed early ({held} s)");
        if kind == ControllerKind::Clf {
            assert!(creep_off > 0.05, "{kind:?}: without the hold the plain CLF must creep ({creep_off} m)");
        }
    }
}

/// Issue 26, the clinician's settings: a profile with its own forward and
/// reverse decelerations and an emergency deceleration. Released from
/// +0.8 m/s and from −0.4 m/s the chair (the emulator's true speed, not the
/// reference) slows at a peak within 5 % of the configured deceleration
/// each way, and a joystick-loss stop from full speed at the emergency one.
#[test]
fn the_clinicians_decelerations_hold_on_the_chair_each_way_and_in_a_controlled_stop() {
    let shaping = epw_control::ShaperLimits {
        forward_decel_m_s2: 0.4,
        reverse_decel_m_s2: 0.25,
        emergency_decel_m_s2: 0.8,
        ..epw_control::ShaperLimits::default()
    };
    let s = Scenario::parse("duration_s = 120.0\n").unwrap();
    let setup = DaemonSetup::from_cycle(cfg(ControllerKind::ClfObserver)).with_profiles(ProfileSet::single(shaping));
    let mut ls = Lockstep::with_setup(&s, setup, PlantConfig::default()).unwrap();
    // The true speed's rate over 20 ms, its extremes.
    let extremes = |v: &[Sample]| {
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for k in 10..v.len() - 10 {
            let a = (v[k + 10].plant.v_m_s - v[k - 10].plant.v_m_s) / 0.020;
            lo = lo.min(a);
            hi = hi.max(a);
        }
        (lo, hi)
    };
    let within = |got: f64, want: f64| (got / want - 1.0).abs() <= 0.05;
    ls.run(1000);
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 1.0 }).unwrap();
    let v = ls.run(5000);
    assert!((v.last().unwrap().plant.v_m_s - 0.8).abs() < 0.01);
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    let (lo, _) = extremes(&ls.run(4000));
    eprintln!("released from +0.8 m/s: peak deceleration {:.3} m/s² (configured 0.4)", -lo);
    assert!(within(-lo, 0.4), "{lo}");
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: -1.0 }).unwrap();
    let v = ls.run(5000);
    assert!((v.last().unwrap().plant.v_m_s + 0.4).abs() < 0.01);
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    let (_, hi) = extremes(&ls.run(4000));
    eprintln!("released from -0.4 m/s: peak deceleration {hi:.3} m/s² (configured 0.25)");
    assert!(within(hi, 0.25), "{hi}");
    // The joystick lost at full speed: the supervisor's controlled stop.
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 1.0 }).unwrap();
    ls.run(5000);
    ls.plant.apply(PlantCommand::Fault { fault: FaultKind::StopJoystick, duration_s: 10.0 }).unwrap();
    let v = ls.run(4000);
    assert!(v.iter().any(|x| x.daemon.state == SupervisorState::Stopping), "no controlled stop");
    let (lo, _) = extremes(&v);
    eprintln!("joystick lost at +0.8 m/s: peak deceleration {:.3} m/s² (emergency, configured 0.8)", -lo);
    assert!(within(-lo, 0.8), "{lo}");
    assert!(v.last().unwrap().plant.v_m_s.abs() < 0.005);
}

/// Issue 26, attendant control: a second joystick module at the back.
/// Control passes to it only at standstill, by its take-control button or
/// the socket's request (`ScanCycle::request_control`), with its stick
/// heard and centred; while it has control the user's stick moves nothing
/// and the attendant's drives, DaemonStatus says so, its silence is the
/// joystick's (a controlled stop); a press while driving is refused and
/// counted; the next press at standstill gives control back.
#[test]
fn attendant_control_passes_only_at_standstill_and_its_stick_then_drives() {
    let s = Scenario::parse("duration_s = 120.0\n").unwrap();
    let setup = DaemonSetup::from_cycle(cfg(ControllerKind::ClfObserver));
    let mut ls = Lockstep::with_setup(&s, setup, PlantConfig::default()).unwrap();
    let apply = |ls: &mut Lockstep, c: PlantCommand| ls.plant.apply(c).unwrap();
    let top = |v: &[Sample]| v[v.len() - 200..].iter().map(|x| x.plant.v_m_s).sum::<f64>() / 200.0;
    ls.run(1000);
    // Not fitted: a request is refused.
    ls.cycle.request_control(true);
    ls.run(10);
    assert_eq!((ls.cycle.attendant_control(), ls.cycle.counters().control_refused), (false, 1));
    // Fitted but off centre: refused too.
    apply(&mut ls, PlantCommand::AttendantJoystick { x: 0.0, y: 0.5 });
    ls.run(100);
    apply(&mut ls, PlantCommand::AttendantButton { duration_ms: 100.0 });
    ls.run(300);
    assert_eq!((ls.cycle.attendant_control(), ls.cycle.counters().control_refused), (false, 2));
    assert!(ls.run(500).iter().all(|x| x.plant.v_m_s.abs() < 0.005), "the attendant's stick moved the chair before it had control");
    // Centred: the button passes control.
    apply(&mut ls, PlantCommand::AttendantJoystick { x: 0.0, y: 0.0 });
    ls.run(100);
    apply(&mut ls, PlantCommand::AttendantButton { duration_ms: 100.0 });
    ls.run(300);
    assert!(ls.cycle.attendant_control(), "{:?}", ls.cycle.counters());
    ls.run(100);
    assert_eq!(ls.plant.status().daemon_state.map(|(s, _)| s), Some(SupervisorState::Ready.code()));
    // The user's stick moves nothing now; the attendant's drives.
    apply(&mut ls, PlantCommand::Joystick { x: 0.0, y: 1.0 });
    let v = ls.run(3000);
    assert!(v.iter().all(|x| x.plant.v_m_s.abs() < 0.005 && x.daemon.attendant_control), "the user's stick drove");
    apply(&mut ls, PlantCommand::Joystick { x: 0.0, y: 0.0 });
    apply(&mut ls, PlantCommand::AttendantJoystick { x: 0.0, y: 1.0 });
    let v = ls.run(5000);
    assert!((top(&v) - 0.8).abs() < 0.01, "the attendant's full forward: {} m/s", top(&v));
    // Pressed while driving: refused and counted, the attendant keeps it.
    apply(&mut ls, PlantCommand::AttendantButton { duration_ms: 100.0 });
    ls.run(300);
    assert_eq!((ls.cycle.attendant_control(), ls.cycle.counters().control_refused), (true, 3));
    // Unplugged while driving: the joystick's controlled stop.
    apply(&mut ls, PlantCommand::AttendantUnplug);
    let v = ls.run(4000);
    assert!(v.iter().any(|x| x.daemon.state == SupervisorState::Stopping), "no controlled stop");
    assert!(v.last().unwrap().plant.v_m_s.abs() < 0.005);
    // Back, centred: WaitNeutral clears, then the button gives control
    // back to the user, whose stick drives again.
    apply(&mut ls, PlantCommand::AttendantJoystick { x: 0.0, y: 0.0 });
    ls.run(1000);
    apply(&mut ls, PlantCommand::AttendantButton { duration_ms: 100.0 });
    ls.run(300);
    assert!(!ls.cycle.attendant_control());
    assert_eq!(ls.cycle.counters().control_changes, 2);
    apply(&mut ls, PlantCommand::Joystick { x: 0.0, y: 1.0 });
    let v = ls.run(5000);
    assert!((top(&v) - 0.8).abs() < 0.01, "the user's full forward: {} m/s", top(&v));
}
