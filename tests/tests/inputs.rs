//! Issue 26, inputs for users who cannot use a joystick, in process: the
//! daemon's scan cycle against the plant emulator in lockstep over the
//! in-memory bus, with the emulator playing a switch array, a sip-and-puff
//! sensor or a head array (docs/driving.md, "Inputs"). Momentary drive and
//! its debounce, a latched drive's every end within the stopping distance
//! plus 5 cm (the stop switch's wire break among them), sip-and-puff's
//! calibration, the head array's pads and reverse, single-switch scanning,
//! and inputs that are not the active one moving nothing.

use can_proto::{Direction, FaultCode, SupervisorState};
use epw_control::{ControllerKind, ReferenceShaper};
use epw_cycle::cycle::CycleConfig;
use epw_cycle::inputs::InputsConfig;
use epw_cycle::profiles::{DriveProfile, ProfileSet};
use epw_model::JoystickPosition;
use epw_plant::{FaultKind, PlantCommand, PlantConfig};
use epw_tests::{Lockstep, Sample};
use epw_tools::sim::{DaemonSetup, Scenario};

const DT_S: f64 = 1e-3;

/// A chair whose one profile (outdoor's limits) is driven by `input` in
/// `drive` mode, with `[inputs]` as given.
fn chair(input: &str, drive: &str, inputs: InputsConfig) -> Lockstep {
    let s = Scenario::parse("duration_s = 600.0\n").unwrap();
    let p = DriveProfile { input: Some(input.into()), drive: Some(drive.into()), ..DriveProfile::shipped()[0].clone() };
    let (set, _) = ProfileSet::resolve(&s.shaping, &[p], &inputs).unwrap();
    let cycle = CycleConfig { controller: ControllerKind::ClfObserver, ..CycleConfig::default() };
    let setup = DaemonSetup::from_cycle(cycle).with_profiles(set).with_inputs(inputs);
    Lockstep::with_setup(&s, setup, PlantConfig::default()).unwrap()
}

fn wired() -> InputsConfig {
    InputsConfig { stop_switch: true, ..InputsConfig::default() }
}

fn apply(ls: &mut Lockstep, c: PlantCommand) {
    ls.plant.apply(c).unwrap();
}

fn switches(forward: bool, reverse: bool, left: bool, right: bool, select: bool) -> PlantCommand {
    PlantCommand::Switches { forward, reverse, left, right, select }
}

const NONE: PlantCommand = PlantCommand::Switches { forward: false, reverse: false, left: false, right: false, select: false };

fn still(v: &[Sample]) -> bool {
    v.iter().all(|x| x.plant.v_m_s.abs() < 0.005 && x.plant.phidot_rad_s.abs() < 0.01)
}

fn mean_speed(v: &[Sample]) -> f64 {
    v[v.len() - 200..].iter().map(|x| x.plant.v_m_s).sum::<f64>() / 200.0
}

/// From `v[0]` on: the travel until the chair is at rest, m, and the
/// speed it had at `v[0]`.
fn travel_to_rest(v: &[Sample]) -> (f64, f64) {
    let rest =
        v.iter().position(|x| x.plant.v_m_s.abs() < 0.002).unwrap_or_else(|| panic!("not at rest after {} s", v.len() as f64 * DT_S));
    (v[..rest].iter().map(|x| x.plant.v_m_s.abs() * DT_S).sum(), v[0].plant.v_m_s)
}

/// Momentary switches: forward drives while held, from the second frame
/// that shows it (the debounce: 20 ms, two frames at 50 Hz in agreement),
/// and the release stops at once; a press of one frame (a bounce) moves
/// nothing.
#[test]
fn momentary_switches_drive_while_held_after_the_debounce() {
    let mut ls = chair("switches", "momentary", InputsConfig::default());
    apply(&mut ls, NONE);
    ls.run(1000);
    assert_eq!(ls.plant.status().daemon_state.map(|(s, _)| s), Some(SupervisorState::Ready.code()));
    // A bounce: pressed for one frame.
    apply(&mut ls, switches(true, false, false, false, false));
    ls.run(20);
    apply(&mut ls, NONE);
    let v = ls.run(1000);
    assert!(still(&v) && v.iter().all(|x| x.daemon.reference.omega_rad_s == [0.0; 2]), "a bounce of one frame moved the chair");
    // Held: Driving within two frames and a cycle (the reference follows
    // once the brakes have opened).
    apply(&mut ls, switches(true, false, false, false, false));
    let v = ls.run(4000);
    let onset = v.iter().position(|x| x.daemon.state == SupervisorState::Driving).expect("never drove") as f64 * DT_S;
    let moved = v.iter().position(|x| x.daemon.reference.omega_rad_s[0] > 0.0).unwrap() as f64 * DT_S;
    eprintln!(
        "momentary forward: Driving {:.0} ms after the press (debounce 20 ms, frames every 20 ms), the reference moving {:.0} ms after it (the brakes' opening)",
        onset * 1e3,
        moved * 1e3
    );
    assert!((0.019..=0.042).contains(&onset), "onset {onset} s");
    assert!((mean_speed(&v) - 0.8).abs() < 0.01, "full forward: {}", mean_speed(&v));
    // Released: the deceleration begins within a frame and a cycle.
    apply(&mut ls, NONE);
    let v = ls.run(4000);
    let r0 = v[0].daemon.reference.omega_rad_s[0];
    let off = v.iter().position(|x| x.daemon.reference.omega_rad_s[0] < r0 - 1e-6).unwrap() as f64 * DT_S;
    eprintln!("momentary release: the reference fell {:.0} ms after the release", off * 1e3);
    assert!(off <= 0.022, "release {off} s");
    assert!(v.last().unwrap().plant.v_m_s.abs() < 0.005);
    // Left: turns on the spot, while held.
    apply(&mut ls, switches(false, false, true, false, false));
    let v = ls.run(2000);
    assert!(v.last().unwrap().plant.phidot_rad_s > 0.3, "left is counter-clockwise: {}", v.last().unwrap().plant.phidot_rad_s);
    apply(&mut ls, NONE);
    assert!(ls.run(3000).last().unwrap().plant.phidot_rad_s.abs() < 0.01);
}

/// Latched drive: a forward press latches full forward; it ends within the
/// stopping distance + 5 cm on each of its ends: the stop switch (here its
/// wire breaks), a cancel (select, or reverse), the timeout, a fault (an
/// EmergencyStop). The module falling silent ends it too, after its
/// timeout. After each end nothing drives until the user lets go and
/// presses again; the stop switch must read closed first.
#[test]
fn a_latched_drive_ends_within_the_stopping_distance_on_every_end() {
    let inputs = InputsConfig { latch_timeout_s: 8.0, ..wired() };
    let mut ls = chair("switches", "latched", inputs);
    let limits = *ls.cycle.shaper_limits();
    apply(&mut ls, NONE);
    ls.run(1000);
    let latch = |ls: &mut Lockstep| {
        apply(ls, switches(true, false, false, false, false));
        ls.run(100);
        apply(ls, NONE);
        let v = ls.run(5000);
        assert!((mean_speed(&v) - 0.8).abs() < 0.01, "latched forward: {} m/s", mean_speed(&v));
    };
    let judge = |name: &str, v: &[Sample], extra_m: f64| {
        let (d, v0) = travel_to_rest(v);
        let bound = limits.stopping_distance_m(v0) + 0.05 + extra_m;
        eprintln!("latched, {name}: from {v0:.3} m/s stopped in {d:.3} m (bound {bound:.3} m)");
        assert!(d <= bound, "{name}: {d} m > {bound} m");
    };
    // The stop switch's wire breaks.
    latch(&mut ls);
    apply(&mut ls, PlantCommand::StopSwitch { closed: false });
    let v = ls.run(4000);
    judge("stop switch wire broken", &v, 0.0);
    assert!(v.iter().any(|x| x.daemon.fault == FaultCode::StopSwitch && x.daemon.state == SupervisorState::Stopping));
    assert_eq!(v.last().unwrap().daemon.state, SupervisorState::WaitNeutral);
    // Nothing drives while it reads open, a press neither.
    apply(&mut ls, switches(true, false, false, false, false));
    assert!(still(&ls.run(2000)), "drove with the stop switch open");
    apply(&mut ls, NONE);
    apply(&mut ls, PlantCommand::StopSwitch { closed: true });
    ls.run(500);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Ready);
    // Cancelled by select, and by reverse (which does not then reverse).
    for (name, cancel) in [("select", switches(false, false, false, false, true)), ("reverse", switches(false, true, false, false, false))]
    {
        latch(&mut ls);
        apply(&mut ls, cancel);
        let v = ls.run(4000);
        judge(&format!("cancelled by {name}"), &v, 0.0);
        assert!(v.iter().all(|x| x.plant.v_m_s > -0.005), "{name}: reversed after the cancel");
        apply(&mut ls, NONE);
        ls.run(200);
    }
    // The timeout.
    latch(&mut ls);
    let v = ls.run(6000);
    let end =
        v.iter().position(|x| x.daemon.reference.omega_rad_s[0] < v[0].daemon.reference.omega_rad_s[0] - 1e-6).expect("never timed out");
    eprintln!("latched: the timeout ended it {:.3} s after the latch", 5.1 + end as f64 * DT_S);
    assert!((5.1 + end as f64 * DT_S - 8.0).abs() < 0.03);
    judge("timeout", &v[end..], 0.0);
    // A fault: an EmergencyStop.
    latch(&mut ls);
    apply(&mut ls, PlantCommand::Fault { fault: FaultKind::EmergencyStop, duration_s: 0.5 });
    let v = ls.run(4000);
    judge("EmergencyStop", &v, 0.0);
    assert_eq!(v.last().unwrap().daemon.state, SupervisorState::Fault);
    apply(&mut ls, PlantCommand::ResetButton { duration_ms: 100.0 });
    ls.run(500);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Ready, "reset by the joystick module's button");
    assert!(still(&ls.run(1000)), "the latch came back after the fault");
    // The module falls silent: after its timeout.
    latch(&mut ls);
    apply(&mut ls, PlantCommand::InputUnplug);
    let v = ls.run(4000);
    let timeout_s = inputs.switch_timeout_ms * 1e-3;
    judge("the module silent", &v, v[0].plant.v_m_s * (timeout_s + 0.02));
    assert!(v.iter().any(|x| x.daemon.fault == FaultCode::JoystickTimeout));
    let c = ls.cycle.counters();
    assert_eq!((c.latches, c.latch_cancels, c.latch_timeouts, c.latch_aborts), (6, 2, 1, 3), "{c:?}");
}

/// Sip-and-puff, latched: a hard puff latches forward, a soft puff turns
/// right while held, a hard sip cancels; a hard puff that rises through
/// soft (slowly, 100 ms) turns nothing on its way (the 150 ms settle).
#[test]
fn sip_and_puff_drives_by_the_users_calibration() {
    let c = wired();
    let mut ls = chair("sip_puff", "latched", c);
    apply(&mut ls, PlantCommand::SipPuff { pressure_pa: 0.0 });
    ls.run(1000);
    let puff = |ls: &mut Lockstep, pa: f64, ms: usize| {
        apply(ls, PlantCommand::SipPuff { pressure_pa: pa });
        ls.run(ms)
    };
    let mut v = puff(&mut ls, 0.5 * (c.puff_soft_pa + c.puff_hard_pa), 100);
    v.extend(puff(&mut ls, c.puff_hard_pa + 500.0, 300));
    v.extend(puff(&mut ls, 0.5 * (c.puff_soft_pa + c.puff_hard_pa), 100));
    v.extend(puff(&mut ls, 0.0, 5000));
    assert!(v.iter().all(|x| x.plant.phidot_rad_s.abs() < 0.01), "the hard puff turned on its way through soft");
    assert!((mean_speed(&v) - 0.8).abs() < 0.01, "latched by the hard puff: {}", mean_speed(&v));
    // A soft puff held: right (clockwise) while latched forward.
    let v = puff(&mut ls, c.puff_soft_pa + 200.0, 1500);
    assert!(v.last().unwrap().plant.phidot_rad_s < -0.1 && v.last().unwrap().plant.v_m_s > 0.3, "{:?}", v.last().unwrap().plant);
    let v = puff(&mut ls, 0.0, 3000);
    assert!(v.last().unwrap().plant.phidot_rad_s.abs() < 0.01);
    // A hard sip cancels (and is not a reverse).
    let mut v = puff(&mut ls, -(c.sip_hard_pa + 500.0), 300);
    v.extend(puff(&mut ls, 0.0, 4000));
    let (d, v0) = travel_to_rest(&v);
    let bound = ls.cycle.shaper_limits().stopping_distance_m(v0) + 0.05;
    eprintln!("sip-and-puff: a hard sip stopped the latched chair from {v0:.3} m/s in {d:.3} m (bound {bound:.3})");
    assert!(d <= bound && v.iter().all(|x| x.plant.v_m_s > -0.005));
    assert_eq!(ls.cycle.counters().latch_cancels, 1);
    // Momentary reverse by a hard sip held, from rest.
    let v = puff(&mut ls, -(c.sip_hard_pa + 500.0), 4000);
    assert!(v.last().unwrap().plant.v_m_s < -0.2, "hard sip from rest reverses: {}", v.last().unwrap().plant.v_m_s);
    assert!(puff(&mut ls, 0.0, 4000).last().unwrap().plant.v_m_s.abs() < 0.005);
}

/// A head array: the back pad drives in proportion (beyond its deadband),
/// the side pads turn; the mode switch toggles reverse only at standstill.
#[test]
fn a_head_array_drives_in_proportion_and_reverses_only_at_standstill() {
    let mut ls = chair("head_array", "proportional", InputsConfig::default());
    let pads = |back: f64, mode: bool| PlantCommand::HeadArray { back, left: 0.0, right: 0.0, mode };
    apply(&mut ls, pads(0.0, false));
    ls.run(1000);
    // Half way past the pad's deadband: what half the stick is worth (the
    // profile's conditioning applies to the pads as to a joystick).
    let db = InputsConfig::default().head_deadband;
    apply(&mut ls, pads(db + 0.5 * (1.0 - db), false));
    let v = ls.run(5000);
    let p = epw_model::Params::default();
    let half =
        ReferenceShaper::new(*ls.cycle.shaper_limits(), p.wheel_radius_m, p.track_width_m).demand(JoystickPosition { x: 0.0, y: 0.5 }).0;
    assert!((mean_speed(&v) - half).abs() < 0.01, "half the back pad: {} m/s, half the stick {half}", mean_speed(&v));
    // The mode switch while moving: refused.
    apply(&mut ls, pads(1.0, true));
    ls.run(100);
    apply(&mut ls, pads(1.0, false));
    assert!(ls.run(3000).last().unwrap().plant.v_m_s > 0.7);
    assert_eq!((ls.cycle.counters().head_reverse_refused, ls.cycle.user_input().head_reverse), (1, false));
    apply(&mut ls, pads(0.0, false));
    ls.run(4000);
    apply(&mut ls, pads(0.0, true));
    ls.run(100);
    apply(&mut ls, pads(0.0, false));
    ls.run(100);
    assert!(ls.cycle.user_input().head_reverse);
    apply(&mut ls, pads(1.0, false));
    let v = ls.run(5000);
    let reverse = ls.cycle.shaper_limits().max_reverse_m_s;
    assert!((mean_speed(&v) + reverse).abs() < 0.01, "reverse: {} (top {reverse})", mean_speed(&v));
    apply(&mut ls, PlantCommand::HeadArray { back: 0.0, left: 1.0, right: 0.0, mode: false });
    let v = ls.run(3000);
    assert!(v.last().unwrap().plant.phidot_rad_s > 0.3, "the left pad turns left");
}

/// Single-switch scanning: the directions come in turn; a press takes the
/// one offered (latched), the next press stops; InputStatus says what is
/// offered and latched.
#[test]
fn scanning_offers_each_direction_and_the_switch_takes_it() {
    let c = wired();
    let mut ls = chair("switches", "scanning", c);
    apply(&mut ls, NONE);
    ls.run(200);
    let mut offers = vec![];
    for _ in 0..7000 {
        ls.step();
        let o = ls.cycle.user_input().scan_offer;
        if offers.last() != Some(&o) {
            offers.push(o);
        }
    }
    assert_eq!(
        &offers[..5],
        &[Direction::Forward, Direction::Right, Direction::Reverse, Direction::Left, Direction::Forward],
        "{offers:?}"
    );
    while ls.cycle.user_input().scan_offer != Direction::Right {
        ls.step();
    }
    let select = switches(false, false, false, false, true);
    apply(&mut ls, select);
    ls.run(60);
    apply(&mut ls, NONE);
    let v = ls.run(3000);
    assert_eq!(ls.cycle.user_input().latched, Direction::Right);
    assert!(v.last().unwrap().plant.phidot_rad_s < -0.3, "turns right: {}", v.last().unwrap().plant.phidot_rad_s);
    apply(&mut ls, select);
    ls.run(60);
    apply(&mut ls, NONE);
    let v = ls.run(3000);
    assert!(v.last().unwrap().plant.phidot_rad_s.abs() < 0.01 && ls.cycle.user_input().latched == Direction::None);
    assert_eq!((ls.cycle.counters().latches, ls.cycle.counters().latch_cancels), (1, 1));
}

/// Only the active input drives: with the joystick's profile a switch
/// array's forward moves nothing, and with the switches' profile the
/// joystick moves nothing.
#[test]
fn an_input_that_is_not_the_active_one_moves_nothing() {
    let mut ls = chair("joystick", "proportional", InputsConfig::default());
    apply(&mut ls, switches(true, false, false, false, false));
    apply(&mut ls, PlantCommand::HeadArray { back: 1.0, left: 0.0, right: 0.0, mode: false });
    apply(&mut ls, PlantCommand::SipPuff { pressure_pa: 5000.0 });
    assert!(still(&ls.run(3000)), "an alternative input drove the joystick's profile");
    assert!(ls.cycle.counters().valid_switches > 100);
    let mut ls = chair("switches", "momentary", InputsConfig::default());
    apply(&mut ls, NONE);
    ls.run(500);
    apply(&mut ls, PlantCommand::Joystick { x: 0.0, y: 1.0 });
    assert!(still(&ls.run(3000)), "the joystick drove the switches' profile");
    // Without the switch array's frames the switches' profile waits.
    let mut ls = chair("switches", "momentary", InputsConfig::default());
    let v = ls.run(2000);
    assert!(v.iter().all(|x| x.daemon.state != SupervisorState::Ready), "Ready with the active input never heard");
}
