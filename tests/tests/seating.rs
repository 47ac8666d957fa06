//! Issue 26, seating, in process: the daemon's scan cycle against the plant
//! emulator's seat module in lockstep over the in-memory bus
//! (docs/driving.md, "Seating"). Each actuator moves only at standstill (a
//! request while driving refused and counted, the seat still), the drive's
//! top speed follows the seat angle's band (locked above the top band),
//! memory positions land within ±1°, and a silent seat, an implausible
//! angle or an actuator moving by itself is a drive inhibit.

use can_proto::{SeatMove, SupervisorState};
use epw_control::ControllerKind;
use epw_cycle::cycle::CycleConfig;
use epw_cycle::profiles::{DriveProfile, ProfileSet};
use epw_cycle::seating::SeatingConfig;
use epw_plant::{FaultKind, PlantCommand, PlantConfig, SeatControl};
use epw_tests::{Lockstep, Sample};
use epw_tools::sim::{DaemonSetup, Scenario};

/// A chair with the outdoor profile (0.8 m/s) and the shipped seat at
/// these angles, with `[seating]` as given (enabled).
fn chair_with(angles: [f64; 4], seating: SeatingConfig) -> Lockstep {
    let [t, r, l, h] = angles;
    let s = Scenario::parse(&format!("duration_s = 600.0\n[seat]\ntilt_deg = {t}\nrecline_deg = {r}\nlegs_deg = {l}\nlift_deg = {h}\n"))
        .unwrap();
    let (set, _) = ProfileSet::resolve(&s.shaping, &DriveProfile::shipped()[..1], &Default::default()).unwrap();
    let cycle = CycleConfig { controller: ControllerKind::ClfObserver, ..CycleConfig::default() };
    let setup = DaemonSetup::from_cycle(cycle).with_profiles(set).with_seating(SeatingConfig { enabled: true, ..seating });
    let mut ls = Lockstep::with_setup(&s, setup, PlantConfig::default()).unwrap();
    ls.run(1000);
    ls
}

fn chair(angles: [f64; 4]) -> Lockstep {
    chair_with(angles, SeatingConfig::default())
}

fn apply(ls: &mut Lockstep, c: PlantCommand) {
    ls.plant.apply(c).unwrap();
}

fn stick(ls: &mut Lockstep, y: f64) {
    apply(ls, PlantCommand::Joystick { x: 0.0, y });
}

fn hold(ls: &mut Lockstep, control: SeatControl) {
    apply(ls, PlantCommand::SeatControl { control });
}

fn angles(ls: &Lockstep) -> [f64; 4] {
    ls.plant.seat().unwrap().angle_deg
}

fn top_speed(v: &[Sample]) -> f64 {
    v.iter().map(|x| x.plant.v_m_s.abs()).fold(0.0, f64::max)
}

#[test]
fn the_emulated_seat_is_the_shipped_one() {
    let c = SeatingConfig::default();
    for (a, (lo, hi, rate)) in c.actuators.iter().zip(epw_plant::SHIPPED_ACTUATORS) {
        assert_eq!((a.min_deg, a.max_deg, a.rate_deg_s), (lo, hi, rate));
    }
    let shipped: toml::Table =
        toml::from_str(&std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/epwd.toml")).unwrap()).unwrap();
    let s: SeatingConfig = shipped["seating"].clone().try_into().unwrap();
    assert_eq!(s, c, "config/epwd.toml's [seating] is the default");
}

/// At standstill the seat moves while its control is held and stops when
/// it is let go; a request while driving is refused (counted once) and the
/// seat does not move; a deflection while the seat moves stops the seat
/// before the wheels turn.
#[test]
fn a_seat_moves_only_at_standstill() {
    let mut ls = chair([0.0; 4]);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Ready);
    hold(&mut ls, SeatControl::TiltUp);
    ls.run(2000);
    let a = angles(&ls)[0];
    // 4°/s for 2 s, less the request's first frame and the command's.
    assert!((7.3..=8.0).contains(&a), "tilt {a}");
    assert_eq!(ls.cycle.counters().seat_moves, 1);
    hold(&mut ls, SeatControl::None);
    ls.run(300);
    let stopped = angles(&ls)[0];
    ls.run(1000);
    assert_eq!(angles(&ls)[0], stopped, "let go: it stays");
    assert!(stopped - a < 0.7, "stopped within the request's timeout: {a} → {stopped}");
    // Driving: refused, once, and nothing moves.
    stick(&mut ls, 1.0);
    ls.run(1500);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Driving);
    let before = angles(&ls);
    hold(&mut ls, SeatControl::TiltUp);
    let v = ls.run(1500);
    assert_eq!(angles(&ls), before, "the seat moved while driving");
    assert!(v.iter().all(|x| x.daemon.seat.moves == [SeatMove::Stop; 4] && !x.seat.unwrap().1));
    assert_eq!((ls.cycle.counters().seat_refused, ls.cycle.counters().seat_moves), (1, 1));
    // Let go of the stick: at rest the standing request is granted.
    stick(&mut ls, 0.0);
    let v = ls.run(4000);
    let first_move = v.iter().position(|x| x.seat.unwrap().1).expect("granted at rest");
    assert!(v[..first_move].iter().rev().take(50).all(|x| x.plant.v_m_s.abs() < 0.01));
    assert_eq!(ls.cycle.counters().seat_moves, 2);
    // A deflection while it moves: the seat stops in that cycle's command,
    // long before the brakes open.
    let v = {
        stick(&mut ls, 1.0);
        ls.run(1000)
    };
    let seat_stop = v.iter().position(|x| !x.seat.unwrap().1).unwrap();
    let wheels = v.iter().position(|x| x.plant.v_m_s.abs() > 0.005).unwrap();
    println!("a deflection while the seat moves: the seat stopped after {seat_stop} ms, the wheels turned after {wheels} ms");
    assert!(seat_stop <= 3 && wheels > seat_stop + 20, "seat stopped after {seat_stop} ms, wheels turned after {wheels} ms");
    assert!(v[seat_stop..].iter().all(|x| !x.seat.unwrap().1));
    assert_eq!(ls.cycle.counters().seat_refused, 2);
}

/// Full forward at each band's angle: the top speed within the band's cap
/// (the profile's 0.8 m/s below the first); above the tilt's top band (30°)
/// and the lift's (15°) driving is locked: Inhibited, InhibitSeat, no
/// motion. Lowered at standstill (allowed while locked), it drives again.
#[test]
fn the_top_speed_follows_the_seat_angle_band() {
    for (seat, cap) in [
        ([0.0; 4], 0.8),
        ([12.0, 0.0, 0.0, 0.0], 0.6),
        ([25.0, 0.0, 0.0, 0.0], 0.25),
        ([0.0, 40.0, 0.0, 0.0], 0.4),
        ([0.0, 0.0, 60.0, 0.0], 0.6),
        ([0.0, 0.0, 0.0, 10.0], 0.4),
        ([12.0, 0.0, 0.0, 10.0], 0.4),
    ] {
        let mut ls = chair(seat);
        stick(&mut ls, 1.0);
        let v = ls.run(6000);
        let top = top_speed(&v);
        println!("seat {seat:?}: top speed {top:.3} m/s against {cap}");
        assert!(top <= cap + 0.01 && top >= cap - 0.03, "seat {seat:?}: {top}");
    }
    for seat in [[33.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 20.0]] {
        let mut ls = chair(seat);
        assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Inhibited, "{seat:?}");
        assert!(ls.cycle.inhibit_flags().seat_raised && ls.cycle.seat().sense.locked);
        stick(&mut ls, 1.0);
        let v = ls.run(2000);
        assert!(top_speed(&v) < 0.002, "locked, yet {}", top_speed(&v));
        stick(&mut ls, 0.0);
        hold(&mut ls, if seat[0] > 0.0 { SeatControl::TiltDown } else { SeatControl::LiftDown });
        ls.run(if seat[0] > 0.0 { 2000 } else { 2200 });
        hold(&mut ls, SeatControl::None);
        ls.run(1000);
        assert!(!ls.cycle.seat().sense.locked, "{:?}", angles(&ls));
        stick(&mut ls, 1.0);
        let v = ls.run(6000);
        let cap = if seat[0] > 0.0 { 0.25 } else { 0.4 };
        assert!((cap - 0.03..=cap + 0.01).contains(&top_speed(&v)), "{seat:?} lowered: {}", top_speed(&v));
    }
}

/// Held, a memory position moves each actuator it names to its angle and
/// stops it within `landing_deg` (0.5°): it lands within ±1° from every
/// start, each actuator at once.
#[test]
fn memory_positions_land_within_one_degree() {
    let mut cfg = SeatingConfig::default();
    cfg.memories[1] = epw_cycle::seating::config::MemoryPosition {
        tilt_deg: Some(20.0),
        recline_deg: Some(10.0),
        legs_deg: Some(30.0),
        lift_deg: Some(5.0),
    };
    cfg.n_memories = 2;
    let mut worst = 0.0f64;
    for start in [[0.0; 4], [29.0, 44.0, 70.0, 12.0], [20.3, 9.6, 30.0, 5.0], [3.3, 27.7, 11.1, 1.9]] {
        for (control, target) in [(SeatControl::Memory2, [20.0, 10.0, 30.0, 5.0]), (SeatControl::Memory1, [0.0; 4])] {
            let mut ls = chair_with(start, cfg);
            let landed = ls.cycle.counters().seat_memory_landed;
            hold(&mut ls, control);
            ls.run(20_000);
            hold(&mut ls, SeatControl::None);
            ls.run(500);
            let a = angles(&ls);
            for k in 0..4 {
                worst = worst.max((a[k] - target[k]).abs());
                assert!((a[k] - target[k]).abs() <= 1.0, "{start:?} → {target:?}: {a:?}");
            }
            assert_eq!(ls.cycle.counters().seat_memory_landed, landed + 1);
        }
    }
    println!("memory positions: worst landing error {worst:.2}°");
    assert!(worst > 0.0, "a landing measured");
}

/// While driving at 0.8 m/s: the seat module falling silent for 3 s stops the chair
/// (Inhibited, no fault), and it drives again once heard (after neutral);
/// a tilt sensor reading 90° stops it and stays latched until a reset with
/// the seat plausible; at standstill a tilt actuator moving by itself is
/// implausible after 1°, and the chair does not drive.
#[test]
fn a_silent_or_implausible_seat_is_a_drive_inhibit() {
    for (fault, latched) in [(FaultKind::SeatSilent, false), (FaultKind::SeatImplausible, true)] {
        let mut ls = chair([0.0; 4]);
        stick(&mut ls, 1.0);
        ls.run(4000);
        apply(&mut ls, PlantCommand::Fault { fault, duration_s: 3.0 });
        let v = ls.run(5000);
        let stop = v.iter().position(|x| x.daemon.state != SupervisorState::Driving).unwrap();
        println!("{fault:?}: the stop began after {stop} ms");
        assert!(stop <= if latched { 60 } else { 260 }, "{fault:?}: {stop} ms");
        assert!(v.iter().any(|x| x.daemon.state == SupervisorState::Inhibited && x.daemon.inhibit.seat_raised));
        // The fault over, with the stick still deflected: a latched seat
        // still inhibits; a silent one heard again waits for neutral.
        let want = if latched { SupervisorState::Inhibited } else { SupervisorState::WaitNeutral };
        assert_eq!(ls.cycle.supervisor().state(), want, "{fault:?}");
        assert!(v.last().unwrap().plant.v_m_s.abs() < 0.002);
        stick(&mut ls, 0.0);
        ls.run(500);
        if latched {
            assert!(ls.cycle.seat().sense.implausible.is_some(), "latched");
            assert_eq!(ls.cycle.counters().seat_implausible, 1);
            apply(&mut ls, PlantCommand::ResetButton { duration_ms: 200.0 });
            ls.run(500);
        }
        assert_ne!(ls.cycle.supervisor().state(), SupervisorState::Inhibited, "{fault:?}");
        stick(&mut ls, 1.0);
        let v = ls.run(3000);
        assert!(top_speed(&v) > 0.5, "{fault:?}: drives again");
    }
    let mut ls = chair([0.0; 4]);
    apply(&mut ls, PlantCommand::Fault { fault: FaultKind::SeatRunaway, duration_s: 2.0 });
    let v = ls.run(1000);
    let caught = v.iter().position(|x| x.daemon.seat.sense.implausible.is_some()).expect("caught");
    let tilt = v[caught].seat.unwrap().0[0];
    println!("runaway: caught after {caught} ms at {tilt:.2}°");
    assert!(tilt <= 1.0 + 0.3 + 4.0 * 0.05, "{tilt}");
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Inhibited);
}
