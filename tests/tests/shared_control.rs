//! Shared control (issue 27), in process: the daemon's scan cycle against
//! the plant emulator in lockstep, with AutonomyCommand and SpeedScale
//! frames put on the in-memory bus as the ROS 2 bridge puts them. Each
//! arbitration rule of docs/ros2.md, with the bound it promises: the hand-
//! over only in a profile that allows it and only at the user's press; the
//! stick's preemption in the cycle it is heard; a stale command's
//! controlled stop within 0.5 s; every shaper limit on the autonomy's
//! demand; the collision monitor's scale only lowering, the joystick's
//! speed too, and its silence the stated default.

use can_bus::Received;
use can_proto::e2e::AliveCounter;
use can_proto::{AutonomyCommand, SpeedScale, SupervisorState};
use epw_control::shaping::Axis;
use epw_control::{ControllerKind, ShaperLimits};
use epw_cycle::autonomy::AutonomyConfig;
use epw_cycle::cycle::CycleConfig;
use epw_cycle::profiles::ProfileSet;
use epw_plant::{PlantCommand, PlantConfig};
use epw_tests::{Lockstep, Sample};
use epw_tools::sim::{DaemonSetup, Scenario};

/// A chair whose one profile allows autonomy or not, the stick centred.
fn chair(allowed: bool) -> Lockstep {
    let s = Scenario::parse("duration_s = 600.0\n").unwrap();
    let set = ProfileSet::single(ShaperLimits::default()).with_autonomy(0, allowed);
    let setup = DaemonSetup::from_cycle(CycleConfig { controller: ControllerKind::ClfObserver, ..CycleConfig::default() });
    Lockstep::with_setup(&s, setup.with_profiles(set), PlantConfig::default()).unwrap()
}

/// The bridge's two streams, each with its own alive counter.
#[derive(Default)]
struct Bridge {
    command: AliveCounter,
    scale: AliveCounter,
}

impl Bridge {
    fn command(&mut self, ls: &Lockstep, v: f64, w: f64) {
        let f = AutonomyCommand { counter: self.command.next_value(), linear_m_s: v, yaw_rate_rad_s: w }.encode();
        ls.hub.broadcast(usize::MAX, Received::Frame(f));
    }
    fn scale(&mut self, ls: &Lockstep, s: f64) {
        let f = SpeedScale { counter: self.scale.next_value(), scale: s }.encode();
        ls.hub.broadcast(usize::MAX, Received::Frame(f));
    }
}

/// Runs `ms` cycles, a command `(v, w)` every 50 ms (20 Hz, as a
/// navigation stack sends) when one is given, and a scale when given.
fn run(ls: &mut Lockstep, b: &mut Bridge, ms: usize, cmd: Option<(f64, f64)>, scale: Option<f64>) -> Vec<Sample> {
    (0..ms)
        .map(|_| {
            let k = (ls.t_s * 1000.0).round() as u64;
            if k.is_multiple_of(50) {
                if let Some((v, w)) = cmd {
                    b.command(ls, v, w);
                }
                if let Some(s) = scale {
                    b.scale(ls, s);
                }
            }
            ls.step()
        })
        .collect()
}

fn press(ls: &mut Lockstep) {
    ls.plant.apply(PlantCommand::AutonomyButton { duration_ms: 100.0 }).unwrap();
}

/// The time a linear speed step `0 → v` takes under the default limits, s.
fn ramp_s(v: f64) -> f64 {
    let l = ShaperLimits::default();
    Axis::default().plan(v, l.max_accel_m_s2, l.max_jerk_m_s3).total_s()
}

#[test]
fn autonomy_drives_only_after_the_user_hands_over_in_a_profile_that_allows_it() {
    // A profile without autonomy: the press is refused, nothing moves.
    let (mut ls, mut b) = (chair(false), Bridge::default());
    run(&mut ls, &mut b, 1000, None, None);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Ready);
    press(&mut ls);
    let v = run(&mut ls, &mut b, 3000, Some((0.5, 0.0)), None);
    assert_eq!(ls.cycle.counters().autonomy_refused, 1);
    assert!(v.iter().all(|x| !x.daemon.autonomy.engaged && x.plant.v_m_s.abs() < 0.005), "moved without a hand-over");
    // Commands alone, no press, in a profile that allows it: nothing moves.
    let (mut ls, mut b) = (chair(true), Bridge::default());
    let v = run(&mut ls, &mut b, 2000, Some((0.5, 0.0)), None);
    assert!(v.iter().all(|x| x.plant.v_m_s.abs() < 0.005), "moved before the user handed over");
    assert_eq!(ls.cycle.counters().valid_autonomy, 40, "every command heard");
    // The press hands over: 0.5 m/s within the shaper's time for the step
    // (and the brakes' 150 ms), the status says so.
    press(&mut ls);
    let v = run(&mut ls, &mut b, 4000, Some((0.5, 0.0)), None);
    assert_eq!(ls.cycle.counters().autonomy_engaged, 1);
    let first = v.iter().position(|x| x.daemon.autonomy.engaged).unwrap();
    let reached = v.iter().position(|x| x.plant.v_m_s >= 0.49).expect("never reached 0.5 m/s");
    let bound_s = ramp_s(0.5) + 0.15 + 0.10;
    assert!((reached - first) as f64 * 1e-3 <= bound_s, "0.5 m/s after {} ms (bound {bound_s} s)", reached - first);
    let top = v.iter().map(|x| x.plant.v_m_s).fold(0.0f64, f64::max);
    assert!(top < 0.51, "overshoot to {top}");
    assert_eq!(ls.plant.status().daemon_state.map(|(s, _)| s), Some(SupervisorState::Driving.code()));
    // Beyond the profile's top speed and yaw rate: held to them.
    let v = run(&mut ls, &mut b, 6000, Some((3.0, 4.0)), None);
    let l = ShaperLimits::default();
    assert!(v.iter().all(|x| x.daemon.reference.omega_rad_s.iter().all(|w| w.is_finite())));
    let r = ls.cycle.odometry();
    assert!(r.linear_m_s <= l.max_forward_m_s + 0.01, "{} m/s", r.linear_m_s);
    assert!(r.yaw_rate_rad_s <= l.max_yaw_rate_rad_s + 0.02, "{} rad/s", r.yaw_rate_rad_s);
}

#[test]
fn the_stick_preempts_in_the_cycle_it_is_heard_and_ends_the_hand_over() {
    let (mut ls, mut b) = (chair(true), Bridge::default());
    run(&mut ls, &mut b, 1000, None, None);
    press(&mut ls);
    run(&mut ls, &mut b, 4000, Some((0.5, 0.0)), None);
    assert!(ls.cycle.arbitration().engaged);
    // The user pulls back: in the first cycle whose image holds the
    // deflection the autonomy is out and the reference turns toward the
    // stick's demand (it decelerates from the cruise).
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: -0.5 }).unwrap();
    let mut heard_at = None;
    for k in 0..100 {
        let x = run(&mut ls, &mut b, 1, Some((0.5, 0.0)), None)[0];
        let deflected = ls.cycle.image().joystick.is_some_and(|(j, _)| j.y < -0.05);
        if deflected {
            let accel: f64 = x.daemon.reference.domega_rad_s2.iter().sum();
            assert!(!x.daemon.autonomy.engaged, "still engaged in the cycle the stick was heard");
            assert!(accel < 0.0, "the reference did not turn toward the stick in that cycle ({accel})");
            heard_at = Some(k);
            break;
        }
        assert!(x.daemon.autonomy.engaged, "left before the stick was heard");
    }
    assert!(heard_at.is_some(), "the deflection never arrived");
    assert_eq!(ls.cycle.counters().autonomy_preempted, 1);
    // The stick centred again, the commands still coming: the user keeps
    // control (the chair stops) until the next press.
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    let v = run(&mut ls, &mut b, 5000, Some((0.5, 0.0)), None);
    assert!(v.iter().all(|x| !x.daemon.autonomy.engaged));
    assert!(v.last().unwrap().plant.v_m_s.abs() < 0.005, "not stopped");
}

#[test]
fn a_stale_command_is_a_controlled_stop_within_half_a_second() {
    let (mut ls, mut b) = (chair(true), Bridge::default());
    run(&mut ls, &mut b, 1000, None, None);
    press(&mut ls);
    run(&mut ls, &mut b, 5000, Some((0.5, 0.0)), None);
    // The publisher dies: the last command is 50 ms old at most now.
    let t_last = ls.t_s - 0.050;
    let v = run(&mut ls, &mut b, 6000, None, None);
    let stop_begins = v.iter().find(|x| x.daemon.reference.domega_rad_s2.iter().sum::<f64>() < 0.0).unwrap().plant.t_s;
    let timeout = AutonomyConfig::default().command_timeout_ms * 1e-3;
    assert!(stop_begins - t_last <= timeout + 0.002, "the stop began {:.3} s after the last command", stop_begins - t_last);
    assert!(stop_begins - t_last >= timeout - 0.052, "stopped early: {:.3} s", stop_begins - t_last);
    // At rest within the stop's own time (the shaper's, as from 0.5 m/s),
    // without the supervisor faulting, still handed over.
    let rest = v.iter().find(|x| x.plant.v_m_s.abs() < 0.005).unwrap().plant.t_s;
    assert!(rest - stop_begins <= ramp_s(0.5) + 0.1, "at rest {:.3} s after the stop began", rest - stop_begins);
    assert_eq!(ls.cycle.counters().autonomy_stale, 1);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Ready);
    assert!(ls.cycle.arbitration().engaged && ls.cycle.arbitration().stale);
    // The stream resumes: it drives again.
    let v = run(&mut ls, &mut b, 4000, Some((0.3, 0.0)), None);
    assert!((v.last().unwrap().plant.v_m_s - 0.3).abs() < 0.01);
}

#[test]
fn the_speed_scale_only_lowers_and_its_silence_is_the_stated_default() {
    let (mut ls, mut b) = (chair(true), Bridge::default());
    let top = |v: &[Sample]| v[v.len() - 500..].iter().map(|x| x.plant.v_m_s).sum::<f64>() / 500.0;
    run(&mut ls, &mut b, 1000, None, Some(1.0));
    // The user's stick full forward at scale 0.4: 0.32 m/s of 0.8.
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 1.0 }).unwrap();
    let v = run(&mut ls, &mut b, 5000, None, Some(0.4));
    assert!((top(&v) - 0.32).abs() < 0.01, "{} m/s at scale 0.4", top(&v));
    // The monitor falls silent: the stated default, 0.25 (0.2 m/s).
    let v = run(&mut ls, &mut b, 5000, None, None);
    let d = AutonomyConfig::default().silent_speed_scale;
    assert!((top(&v) - 0.8 * d).abs() < 0.01, "{} m/s silent", top(&v));
    // Back at 1: full speed.
    let v = run(&mut ls, &mut b, 5000, None, Some(1.0));
    assert!((top(&v) - 0.8).abs() < 0.01, "{} m/s at scale 1", top(&v));
    // The autonomy: scaled the same; silent, it stops.
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    run(&mut ls, &mut b, 5000, None, Some(1.0));
    press(&mut ls);
    let v = run(&mut ls, &mut b, 5000, Some((0.6, 0.0)), Some(0.5));
    assert!(ls.cycle.arbitration().engaged);
    assert!((top(&v) - 0.3).abs() < 0.01, "{} m/s: autonomy at 0.6 m/s, scale 0.5", top(&v));
    let v = run(&mut ls, &mut b, 5000, Some((0.6, 0.0)), None);
    assert!(top(&v).abs() < 0.005, "the autonomy drove on with the monitor silent: {} m/s", top(&v));
}
