//! The daemon's scan cycle against the plant emulator, in lockstep over an
//! in-memory bus: the whole loop (frames, E2E, watchdogs, supervisor,
//! controller, chassis) without a kernel. Deterministic.

use can_proto::{FaultCode, SupervisorState};
use epw_control::ControllerKind;
use epw_cycle::cycle::{CycleConfig, CycleSetup, TimingInput};
use epw_plant::PlantConfig;
use epw_tests::{Lockstep, Sample};
use epw_tools::sim::{self, Scenario, SimRun};
use std::path::PathBuf;

fn scenario(name: &str) -> Scenario {
    Scenario::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios").join(name)).unwrap()
}

fn cfg(kind: ControllerKind) -> CycleConfig {
    CycleConfig { controller: kind, ..CycleConfig::default() }
}

/// The run as the simulator's rows: the daemon's reference, the plant's truth.
fn as_run(kind: ControllerKind, samples: &[Sample]) -> SimRun {
    let rows = samples.iter().map(|s| epw_model::trace::Row { yref_rad_s: s.daemon.reference.omega_rad_s, ..s.plant }).collect();
    SimRun { kind, dt_s: 1e-3, rows, status: Vec::new(), rejected_steps: 0 }
}

#[test]
fn paper_scenario_closed_loop_over_the_bus_matches_the_lockstep_simulation() {
    let s = scenario("paper-4deg.toml");
    let n = (s.duration_s * 1000.0) as usize;
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::Clf), PlantConfig::default());
    let samples = ls.run(n);
    // The daemon drove the whole run without a fault.
    assert!(samples.iter().all(|x| x.daemon.fault == FaultCode::None || x.daemon.state == SupervisorState::Init), "a fault occurred");
    assert!(samples.iter().any(|x| x.daemon.state == SupervisorState::Driving));
    let c = ls.cycle.counters();
    assert_eq!(c.rejected(), 0, "{c:?}");
    assert_eq!(ls.plant.counters().watchdog_trips, 0);
    let over_bus = sim::summarize(&s, &as_run(ControllerKind::Clf, &samples));
    let ramp = over_bus.ramp_angle_deg.unwrap();
    assert!((ramp - 4.0).abs() < 0.02, "{ramp}");
    // `epw simulate` is this loop: its rows are these samples' rows.
    let simulated = sim::run(&s, ControllerKind::Clf);
    assert_eq!(simulated.rows.len(), samples.len());
    assert!(simulated.rows.iter().zip(&samples).all(|(a, b)| a == &b.plant), "epw simulate is not the lockstep loop");
    for t in &over_bus.transitions {
        let st = t.settling_time_s.unwrap_or_else(|| panic!("never settled after {} at {}", t.to, t.t_s));
        assert!(st <= 0.8, "settling {st} s after {} at {} s", t.to, t.t_s);
    }
}

/// A scenario text with the paper's chair on flat ground and `extra` TOML.
fn flat(duration_s: f64, extra: &str) -> Scenario {
    Scenario::parse(&format!("duration_s = {duration_s}\n{extra}")).unwrap()
}

fn drive_forward() -> Scenario {
    flat(30.0, "[[joystick]]\nt_s = 0.1\nposition = \"N\"\n")
}

/// Runs until `pred` holds or `max` periods pass; returns the samples.
fn until(ls: &mut Lockstep, max: usize, pred: impl Fn(&Sample) -> bool) -> Vec<Sample> {
    let mut v = Vec::new();
    for _ in 0..max {
        let s = ls.step();
        let done = pred(&s);
        v.push(s);
        if done {
            break;
        }
    }
    v
}

fn driving(ls: &mut Lockstep) {
    let v = until(ls, 3000, |s| s.daemon.state == SupervisorState::Driving && s.plant.omega_rad_s[0] > 2.0);
    assert!(v.last().unwrap().plant.omega_rad_s[0] > 2.0, "never got going");
}

#[test]
fn feedback_loss_disables_within_one_cycle_of_its_timeout() {
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    let t0 = ls.plant.time_s();
    ls.plant
        .apply(epw_plant::PlantCommand::Fault {
            fault: epw_plant::FaultKind::DropFeedback { target: epw_plant::Target::FeedbackL },
            duration_s: 1.0,
        })
        .unwrap();
    let v = until(&mut ls, 100, |s| s.daemon.state == SupervisorState::Fault);
    let last = v.last().unwrap();
    assert_eq!((last.daemon.state, last.daemon.fault), (SupervisorState::Fault, FaultCode::FeedbackTimeout));
    assert!(!last.daemon.enable && last.daemon.voltage_v == [0.0, 0.0]);
    // Last feedback was sent in the period before t0; timeout 5 ms; one cycle of margin.
    let dt_ms = (ls.plant.time_s() - t0) * 1e3;
    assert!(dt_ms <= 5.0 + 1.0 + 1.0 + 1e-6, "took {dt_ms} ms");
}

#[test]
fn joystick_loss_ramps_to_standstill_and_waits_for_neutral() {
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    ls.plant.apply(epw_plant::PlantCommand::Fault { fault: epw_plant::FaultKind::StopJoystick, duration_s: 20.0 }).unwrap();
    let v = until(&mut ls, 200, |s| s.daemon.state == SupervisorState::Stopping);
    assert_eq!(v.last().unwrap().daemon.fault, FaultCode::JoystickTimeout);
    assert!(v.len() as f64 <= 100.0 + 10.0 + 1.0, "stop began {} ms after the last frame", v.len());
    let v = until(&mut ls, 10_000, |s| s.daemon.state != SupervisorState::Stopping);
    // The references ramp down (not just the output): the voltage stays on
    // while the speed falls smoothly, then the chair waits for neutral.
    assert!(v[..v.len() - 1].iter().all(|s| s.daemon.enable));
    let refs: Vec<f64> = v.iter().map(|s| s.daemon.reference.omega_rad_s[0]).collect();
    // Jerk-limited: a reference still rising when the stop began turns over
    // smoothly, then falls monotonically to zero.
    let peak = refs.iter().enumerate().fold((0, f64::MIN), |(i, m), (j, &r)| if r > m { (j, r) } else { (i, m) }).0;
    assert!(peak < 300, "the reference turns over within 0.3 s");
    assert!(refs[peak..].windows(2).all(|w| w[1] <= w[0] + 1e-12), "then falls monotonically");
    let decel_s = v.len() as f64 * 1e-3;
    assert!(decel_s < 3.0, "standstill within the configured deceleration: {decel_s} s");
    assert_eq!(v.last().unwrap().daemon.state, SupervisorState::WaitNeutral);
    assert!(ls.plant.status().speed_rad_s[0].abs() < 0.05);
}

#[test]
fn off_centre_joystick_at_power_up_never_drives() {
    let s = flat(
        10.0,
        "[[joystick]]\nt_s = 0.0\nposition = \"N\"\n[[joystick]]\nt_s = 5.0\nposition = \"C\"\n[[joystick]]\nt_s = 6.0\nposition = \"N\"\n",
    );
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    let v = ls.run(5000);
    assert!(v.iter().all(|x| !x.daemon.enable && x.daemon.voltage_v == [0.0, 0.0]), "no voltage before neutral");
    assert!(v.iter().all(|x| x.plant.omega_rad_s[0].abs() < 1e-9));
    assert_eq!(v.last().unwrap().daemon.state, SupervisorState::WaitNeutral);
    let v = ls.run(3000);
    assert!(v.iter().any(|x| x.daemon.state == SupervisorState::Ready));
    assert!(v.last().unwrap().plant.omega_rad_s[0] > 1.0, "drives once centred then pushed");
}

#[test]
fn emergency_stop_stops_and_latches_until_reset_at_neutral() {
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    ls.plant.apply(epw_plant::PlantCommand::Fault { fault: epw_plant::FaultKind::EmergencyStop, duration_s: 0.05 }).unwrap();
    let v = until(&mut ls, 5, |s| s.daemon.state == SupervisorState::Stopping);
    assert_eq!(v.last().unwrap().daemon.fault, FaultCode::EmergencyStop);
    let v = until(&mut ls, 10_000, |s| s.daemon.state == SupervisorState::Fault);
    assert_eq!(v.last().unwrap().daemon.fault, FaultCode::EmergencyStop);
    // Latched: a reset off neutral is refused.
    ls.timing.reset_request = true;
    ls.run(50);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Fault);
    // At neutral it is accepted.
    ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    ls.run(30);
    ls.timing.reset_request = false;
    assert!(matches!(ls.cycle.supervisor().state(), SupervisorState::Ready | SupervisorState::WaitNeutral));
    // And the joystick's own reset button works the same way.
    let mut ls2 = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls2);
    ls2.plant.apply(epw_plant::PlantCommand::Fault { fault: epw_plant::FaultKind::EmergencyStop, duration_s: 0.05 }).unwrap();
    until(&mut ls2, 10_000, |s| s.daemon.state == SupervisorState::Fault);
    ls2.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    ls2.run(20);
    ls2.plant.apply(epw_plant::PlantCommand::ResetButton { duration_ms: 50.0 }).unwrap();
    ls2.run(30);
    assert_eq!(ls2.cycle.supervisor().state(), SupervisorState::Ready);
}

/// `epwd reset` for one cycle.
fn press_reset(ls: &mut Lockstep) {
    ls.timing.reset_request = true;
    ls.run(1);
    ls.timing.reset_request = false;
}

/// The chair at rest, Ready, stick centred, on flat ground.
fn ready_at_rest() -> Lockstep {
    let mut ls = Lockstep::new(&flat(30.0, ""), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    let v = until(&mut ls, 3000, |s| s.daemon.state == SupervisorState::Ready);
    assert_eq!(v.last().unwrap().daemon.state, SupervisorState::Ready);
    ls
}

/// Issue 13, item 3 (reproduced over vcan: 183 VoltageCommand frames with
/// Enable in 18 windows during a held stop): an EmergencyStop held for 8 s
/// while `epwd reset` is pressed every 150 ms with the stick centred. The
/// stop stands while its frames keep coming (every 20 ms); no reset may
/// clear it, in any state.
#[test]
fn a_held_emergency_stop_cannot_be_reset() {
    let mut ls = ready_at_rest();
    ls.plant.apply(epw_plant::PlantCommand::Fault { fault: epw_plant::FaultKind::EmergencyStop, duration_s: 8.0 }).unwrap();
    let (mut enabled, mut left_fault, mut resets, mut stopping_cycles) = (0, 0, 0, 0);
    let mut seen_fault = false;
    for k in 0..8000 {
        ls.timing.reset_request = k % 150 == 149;
        resets += ls.timing.reset_request as u32;
        let s = ls.step();
        seen_fault |= s.daemon.state == SupervisorState::Fault;
        if !seen_fault {
            // The controlled stop from rest: holding torque until at rest.
            stopping_cycles += 1;
            continue;
        }
        enabled += s.daemon.enable as u32;
        if s.daemon.state != SupervisorState::Fault {
            left_fault += 1;
        }
    }
    ls.timing.reset_request = false;
    assert!(seen_fault && resets >= 50);
    assert!(stopping_cycles <= 3, "at rest, the stop latches within a few cycles ({stopping_cycles})");
    assert_eq!(ls.cycle.supervisor().fault(), FaultCode::EmergencyStop);
    assert_eq!((left_fault, enabled), (0, 0), "cycles out of Fault, cycles with Enable, during the held stop ({resets} resets)");
    // Released (no frame for the hold time), a reset at neutral clears it.
    ls.run(200);
    press_reset(&mut ls);
    let v = until(&mut ls, 500, |s| s.daemon.state == SupervisorState::Ready);
    assert_eq!(v.last().unwrap().daemon.state, SupervisorState::Ready, "reset after release");
}

/// A stop pressed while epwd waits (Init or WaitNeutral) latches too: it
/// used to be forgotten there.
#[test]
fn an_emergency_stop_while_waiting_for_neutral_latches() {
    let s = flat(30.0, "");
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 1.0 }).unwrap();
    let v = until(&mut ls, 3000, |s| s.daemon.state == SupervisorState::WaitNeutral);
    assert_eq!(v.last().unwrap().daemon.state, SupervisorState::WaitNeutral);
    ls.plant.apply(epw_plant::PlantCommand::Fault { fault: epw_plant::FaultKind::EmergencyStop, duration_s: 0.05 }).unwrap();
    ls.run(30);
    assert_eq!((ls.cycle.supervisor().state(), ls.cycle.supervisor().fault()), (SupervisorState::Fault, FaultCode::EmergencyStop));
    // Centring the stick alone does not drive off.
    ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    let v = ls.run(500);
    assert!(v.iter().all(|s| !s.daemon.enable && s.daemon.state == SupervisorState::Fault));
}

/// Every EmergencyStop that passes its CRC is a stop, whatever its fields:
/// an unknown reason code or source used to be refused as out of range.
#[test]
fn an_emergency_stop_with_fields_out_of_range_is_honoured() {
    use can_bus::Received;
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    let def = &can_proto::defs::EMERGENCY_STOP;
    let mut f = can_proto::EmergencyStop { counter: 0, source: 4, reason: can_proto::StopReason::Tilt }.encode();
    f.data[3] = 0xEE; // no such reason
    f.data[2] = 0xFF; // no such node
    can_proto::e2e::protect(def, &mut f.data, 1);
    assert!(matches!(can_proto::EmergencyStop::decode(&f), Err(can_proto::DecodeError::OutOfRange { .. })));
    ls.hub.broadcast(usize::MAX, Received::Frame(f));
    let v = until(&mut ls, 5, |s| s.daemon.state == SupervisorState::Stopping);
    assert_eq!((v.last().unwrap().daemon.state, v.last().unwrap().daemon.fault), (SupervisorState::Stopping, FaultCode::EmergencyStop));
    assert_eq!(ls.cycle.counters().protection.out_of_range, 1, "counted as out of range all the same");
    // A frame whose CRC fails is not a stop.
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    let mut bad = can_proto::EmergencyStop { counter: 0, source: 4, reason: can_proto::StopReason::Tilt }.encode();
    bad.data[0] ^= 0x5A;
    ls.hub.broadcast(usize::MAX, Received::Frame(bad));
    let v = ls.run(50);
    assert!(v.iter().all(|s| s.daemon.state == SupervisorState::Driving));
}

#[test]
fn shutdown_is_a_controlled_stop_ending_in_the_zero_command() {
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    ls.timing.shutdown = true;
    let v = until(&mut ls, 10_000, |s| s.daemon.action == epw_cycle::supervisor::Action::Exit);
    let last = v.last().unwrap();
    assert_eq!(last.daemon.action, epw_cycle::supervisor::Action::Exit);
    assert!(!last.daemon.enable && last.daemon.voltage_v == [0.0, 0.0], "the last command is zero with Enable off");
    assert!(v[..v.len() - 1].iter().all(|s| s.daemon.enable), "a controlled stop, powered until standstill");
    assert!(ls.plant.status().speed_rad_s[0].abs() < 0.05);
    // The drives applied the zero command.
    ls.plant.step(&mut ls.plant_bus);
    assert!(ls.plant.drives().iter().all(|d| !d.enabled && d.voltage_v == 0.0));
}

#[test]
fn corrupt_frames_within_the_error_rate_keep_driving_and_beyond_it_fault() {
    use epw_plant::{FaultKind, Target};
    // One corrupted feedback frame in twenty (50/s) exceeds the 20/s leak;
    // a short burst within the bucket is tolerated.
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    ls.plant.apply(epw_plant::PlantCommand::Fault { fault: FaultKind::CorruptCrc { target: Target::Joystick }, duration_s: 0.05 }).unwrap();
    ls.run(500);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Driving, "5 bad joystick frames are within the budget");
    assert_eq!(ls.cycle.counters().protection.crc_errors, 5);
    for (fault, counter) in [
        (FaultKind::CorruptCrc { target: Target::FeedbackR }, "crc"),
        (FaultKind::RepeatCounter { target: Target::FeedbackL }, "repeat"),
        (FaultKind::SkipCounter { target: Target::FeedbackR, skip: 4 }, "jump"),
        (FaultKind::WrongLength { target: Target::FeedbackL }, "length"),
    ] {
        let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
        driving(&mut ls);
        ls.plant.apply(epw_plant::PlantCommand::Fault { fault, duration_s: 1.0 }).unwrap();
        let v = until(&mut ls, 2000, |s| s.daemon.state == SupervisorState::Fault);
        let last = v.last().unwrap();
        assert!(matches!(last.daemon.fault, FaultCode::E2eErrors | FaultCode::FeedbackTimeout), "{counter}: {:?}", last.daemon.fault);
        let c = ls.cycle.counters();
        let counted = match counter {
            "crc" => c.protection.crc_errors,
            "repeat" => c.protection.counter_repeated,
            "jump" => c.protection.counter_jumps,
            _ => c.protection.wrong_length,
        };
        assert!(counted > 0, "{counter} counted: {c:?}");
    }
}

#[test]
fn garbage_frames_are_counted_and_change_nothing() {
    use can_bus::Received;
    let s = drive_forward();
    let mut clean = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    let mut dirty = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    let mut seed = 0x1234_5678_9abc_def0u64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    // (0x020: a VoltageCommand that passes its CRC is a second
    // controller's, which faults by design.)
    // Every identifier epwd consumes, from the table (a list written here
    // once lagged it: a random SpeedScale that passed its CRC slowed the
    // chair).
    let consumed: Vec<u16> = can_proto::defs::consumed_by(&[can_proto::defs::Node::Epwd]).map(|d| d.id).chain([0x020]).collect();
    let mut injected = 0;
    for n in 0..3000 {
        for k in 0..3 {
            let r = rnd();
            // Random identifiers (never a valid frame: consumed IDs get a bad
            // CRC), a consumed one at most every 100th cycle: 10 refusals a
            // second, within the E2E bucket's leak (20/s); more is the
            // E2eErrors fault by design (`e2e_errors_fault_beyond_the_rate`).
            let mut id = (r & 0x7FF) as u16;
            if consumed.contains(&id) {
                id |= 0x400;
            }
            if n % 100 == 0 && k == 0 {
                id = consumed[(r >> 40) as usize % consumed.len()];
            }
            let len = ((r >> 11) % 9) as u8;
            let mut data = (r >> 16).to_le_bytes();
            for b in &mut data[len as usize..] {
                *b = 0;
            }
            let mut f = can_proto::Frame { id, len, data };
            // Whatever passes its CRC on a consumed identifier is corrupted:
            // an EmergencyStop that passes its CRC is a stop even with its
            // fields out of range.
            let crc_passes =
                can_proto::defs::by_id(id).is_some_and(|d| d.dlc == len && can_proto::e2e::check(d, &f.data[..len as usize]).is_ok());
            if consumed.contains(&id) && (crc_passes || can_proto::Message::decode(&f).is_ok()) {
                f.data[0] ^= 0xFF;
            }
            dirty.hub.broadcast(usize::MAX, Received::Frame(f));
            injected += 1;
        }
        if rnd() % 50 == 0 {
            dirty.hub.broadcast(usize::MAX, Received::Foreign);
        }
        let a = clean.step();
        let b = dirty.step();
        assert_eq!(
            a.daemon.voltage_v,
            b.daemon.voltage_v,
            "garbage changed the command at {} s: {:?}",
            a.plant.t_s,
            dirty.cycle.counters()
        );
        assert_eq!(a.daemon.state, b.daemon.state);
    }
    let c = dirty.cycle.counters();
    assert!(c.ignored + c.protection.wrong_length + c.protection.crc_errors + c.foreign >= injected, "{c:?}");
    assert_eq!(dirty.cycle.supervisor().state(), SupervisorState::Driving);
}

/// SIGHUP's reload: parameters change only at standstill.
#[test]
fn reloaded_parameters_apply_only_at_standstill() {
    let s = drive_forward();
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    let slower = epw_cycle::profiles::ProfileSet::single(epw_control::ShaperLimits { max_forward_m_s: 0.2, ..s.shaping });
    let apply = |ls: &mut Lockstep| {
        let cycle = CycleConfig { controller: ControllerKind::Clf, ..*ls.cycle.config() };
        let setup = CycleSetup::new(cycle, s.params, s.shaping, s.clf, Default::default()).with_profiles(slower);
        ls.cycle.apply_at_standstill(&setup)
    };
    assert!(!apply(&mut ls), "refused while driving");
    ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    until(&mut ls, 10_000, |x| x.daemon.state == SupervisorState::Ready);
    ls.run(50);
    assert!(apply(&mut ls), "applied at rest");
    ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 1.0 }).unwrap();
    let v = ls.run(5000);
    let top = v.iter().map(|x| x.daemon.reference.omega_rad_s[0]).fold(0.0, f64::max);
    assert!((top - 0.2 / 0.2).abs() < 1e-6, "the new top speed is in force: {top} rad/s");
}

#[test]
fn drive_flags_bus_errors_and_overruns_fault_within_one_cycle() {
    use can_bus::{ControllerState, Received};
    // A drive held in over-current.
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    ls.plant
        .apply(epw_plant::PlantCommand::Fault {
            fault: epw_plant::FaultKind::OverCurrent { target: epw_plant::Target::FeedbackR },
            duration_s: 1.0,
        })
        .unwrap();
    let v = until(&mut ls, 3, |s| s.daemon.state == SupervisorState::Fault);
    assert_eq!(v.last().unwrap().daemon.fault, FaultCode::OverCurrent, "the flag faults in the cycle that reads it");
    assert!(v.len() <= 2);
    // Bus-off and error-passive from the controller's error frames.
    for (st, code) in [
        (ControllerState { bus_off: true, ..Default::default() }, FaultCode::BusOff),
        (ControllerState { error_passive: true, ..Default::default() }, FaultCode::ErrorPassive),
    ] {
        let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
        driving(&mut ls);
        ls.hub.broadcast(usize::MAX, Received::Error(st));
        let s = ls.step();
        assert_eq!((s.daemon.state, s.daemon.fault), (SupervisorState::Fault, code));
        assert!(!s.daemon.enable && s.daemon.voltage_v == [0.0, 0.0]);
    }
    // A streak of overruns reported by the real-time loop.
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    ls.timing.overrun_streak = 9;
    assert_eq!(ls.step().daemon.state, SupervisorState::Driving);
    ls.timing.overrun_streak = 10;
    let s = ls.step();
    assert_eq!((s.daemon.state, s.daemon.fault), (SupervisorState::Fault, FaultCode::Overruns));
}

/// Issue 13, item 6: a controller that went error-passive and recovered
/// (back to error-warning or error-active, no bus-off) can be reset; while
/// it stays passive it cannot.
#[test]
fn error_passive_clears_when_the_controller_recovers() {
    use can_bus::{ControllerState, Received};
    for recovery in [ControllerState { error_active: true, ..Default::default() }, ControllerState { warning: true, ..Default::default() }]
    {
        let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
        driving(&mut ls);
        ls.hub.broadcast(usize::MAX, Received::Error(ControllerState { error_passive: true, ..Default::default() }));
        assert_eq!(ls.step().daemon.fault, FaultCode::ErrorPassive);
        ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
        ls.run(100);
        // Still passive: a reset at neutral is refused.
        press_reset(&mut ls);
        ls.run(50);
        assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Fault, "refused while passive");
        // Recovered: the same reset clears it.
        ls.hub.broadcast(usize::MAX, Received::Error(recovery));
        ls.run(1);
        press_reset(&mut ls);
        let v = until(&mut ls, 500, |s| s.daemon.state == SupervisorState::Ready);
        assert_eq!(v.last().unwrap().daemon.state, SupervisorState::Ready, "after {recovery:?}");
    }
}

#[test]
fn the_emulator_hears_the_daemons_references_within_one_reference_period() {
    // DriveReference (0x070, every 10 ms) carries the shaped references to
    // the emulator, which puts them in its rows (the console's desired speeds).
    let s = scenario("paper-4deg.toml");
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::Clf), PlantConfig::default());
    let samples = ls.run(6000);
    let known: Vec<&Sample> = samples.iter().filter(|x| x.plant.yref_rad_s[0].is_finite()).collect();
    assert!(known.len() > 5900, "references heard from the first frames on ({} of 6000 rows)", known.len());
    // The reference moves at most max_accel/r · 10 ms between frames, plus 1 mrad/s of scaling.
    let worst = samples
        .iter()
        .filter(|x| x.plant.yref_rad_s[0].is_finite())
        .flat_map(|x| (0..2).map(move |w| (x.plant.yref_rad_s[w] - x.daemon.reference.omega_rad_s[w]).abs()))
        .fold(0.0, f64::max);
    let bound = s.shaping.max_accel_m_s2 / s.params.wheel_radius_m * 0.011 + 1e-3;
    assert!(worst <= bound, "held reference within one period of the daemon's: {worst} > {bound} rad/s");
    assert!(samples.iter().any(|x| x.plant.yref_rad_s[0] > 2.0), "the N move shows");
    assert_eq!(ls.plant.counters().references_rejected, 0);
}

/// The right motor's voltage steps between consecutive periods from
/// `from_s` on: (mean |ΔV|, largest |ΔV|, steps over 5 V), V.
fn voltage_steps(v: &[(f64, f64)], from_s: f64) -> (f64, f64, usize) {
    let d: Vec<f64> = v.windows(2).filter(|w| w[0].0 >= from_s).map(|w| (w[1].1 - w[0].1).abs()).collect();
    (d.iter().sum::<f64>() / d.len() as f64, d.iter().copied().fold(0.0, f64::max), d.iter().filter(|&&x| x > 5.0).count())
}

/// Drives forward for `duration_s` with the feedback arriving up to
/// `max_delay_s` late and the emulator stalling `stall` periods (then
/// catching up, frames back to back) every `stall_every` periods; returns
/// (t, V_R) per daemon cycle, whether the daemon drove without a fault, the
/// largest speed-estimate error after 3 s and the estimator's resyncs.
fn drive_with_late_feedback(duration_s: f64, max_delay_s: f64, stall_every: usize, stall: u32) -> (Vec<(f64, f64)>, bool, f64, u64) {
    let s = flat(duration_s, "[[joystick]]\nt_s = 0.1\nposition = \"N\"\n");
    let Lockstep { mut cycle, mut plant, daemon_bus, mut plant_bus, .. } =
        Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    let mut bus = epw_tests::jitter::JitterBus::new(daemon_bus, max_delay_s, 7);
    let n = (duration_s * 1000.0) as usize;
    let mut v = Vec::with_capacity(n);
    let mut ok = true;
    let mut worst_speed_err = 0.0f64;
    for k in 0..n {
        let t = k as f64 * 1e-3;
        let phase = k % stall_every.max(1);
        if stall == 0 || phase >= stall as usize {
            let periods = if stall > 0 && phase == stall as usize { stall + 1 } else { 1 };
            plant.step_periods(&mut plant_bus, periods, &mut |_| {});
        }
        bus.set_now(t);
        let out = cycle.step(&mut bus, t, TimingInput::default());
        ok &= out.fault == FaultCode::None;
        if t > 3.0 {
            worst_speed_err = worst_speed_err.max((out.measurement.omega_rad_s[0] - plant.status().speed_rad_s[0]).abs());
        }
        v.push((t, out.voltage_v[0]));
    }
    (v, ok, worst_speed_err, cycle.counters().feedback_resyncs)
}

#[test]
fn late_and_bunched_feedback_does_not_make_the_voltages_chatter() {
    // The drive samples its encoder every millisecond on its own clock; when
    // the frame reaches epwd says nothing about when it was sampled. Here the
    // frames arrive up to 0.6 ms late (a loaded bus, a late sender), and every
    // 97th period the emulator stalls 4 periods and then sends 5 frames back
    // to back. The ideal lockstep run is the baseline.
    let (ideal, ok, _, resyncs) = drive_with_late_feedback(8.0, 0.0, 1, 0);
    assert!(ok, "the ideal run faulted");
    assert_eq!(resyncs, 0, "punctual frames are all timed by their counters");
    let (late, ok, speed_err, resyncs) = drive_with_late_feedback(8.0, 0.6e-3, 97, 4);
    assert!(ok, "the late-feedback run faulted");
    // Each bunch's first frame comes later than its counter allows.
    assert!(resyncs >= 2 * 80, "{resyncs} resyncs");
    let (m0, max0, big0) = voltage_steps(&ideal, 3.0);
    let (m1, max1, big1) = voltage_steps(&late, 3.0);
    eprintln!(
        "V_R steps per period from 3 s: ideal mean {m0:.3} V, max {max0:.2} V, {big0} over 5 V; late feedback mean {m1:.3} V, max {max1:.2} V, {big1} over 5 V; speed estimate error up to {speed_err:.3} rad/s; {resyncs} resyncs"
    );
    assert!(m1 < 0.15, "mean voltage step {m1:.3} V (ideal {m0:.3} V)");
    assert!(max1 < 1.5 && big1 == 0, "largest voltage step {max1:.2} V, {big1} over 5 V");
}

#[test]
fn drives_sampling_at_another_rate_than_configured_fault_as_implausible() {
    // epwd told the drives sample every 0.5 ms; they sample every 1 ms, so
    // every speed would read double. At rest (no residual to see it), the
    // rate check faults within its one-second window.
    let s = flat(5.0, "");
    let c = CycleConfig { feedback_period_ms: 0.5, ..cfg(ControllerKind::ClfObserver) };
    let mut ls = Lockstep::new(&s, c, PlantConfig::default());
    let v = until(&mut ls, 3000, |x| x.daemon.state == SupervisorState::Fault);
    let last = v.last().unwrap();
    assert_eq!((last.daemon.state, last.daemon.fault), (SupervisorState::Fault, FaultCode::Implausible));
    let t = ls.plant.time_s();
    assert!((0.9..=1.2).contains(&t), "faulted at {t} s");
    // Configured right, the same run does not fault.
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::ClfObserver), PlantConfig::default());
    assert!(ls.run(3000).iter().all(|x| x.daemon.state != SupervisorState::Fault));
}

/// Found by the fault sweep (config/sweeps/faults.toml, case 5594): full
/// forward up a 6° ramp saturates the motors at 24 V while the shaped
/// reference runs ahead of the chair; an EmergencyStop then ramped the
/// reference down from where it was, still above the chair's speed, so the
/// chair kept accelerating at full voltage for 0.6 s after the stop began
/// (0.516 to 0.559 m/s) and stopped 5 cm beyond its stopping distance. A
/// controlled stop must begin from the speed the chair has.
#[test]
fn an_emergency_stop_while_saturated_uphill_never_speeds_the_chair_up() {
    let s = flat(
        6.0,
        "[ground]\nslope_deg = 6.0\n[[joystick]]\nt_s = 0.3\nx = 0.0\ny = 1.0\n\
         [[fault]]\nkind = \"emergency_stop\"\nstart_s = 1.9\nduration_s = 0.05\n",
    );
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        let mut ls = Lockstep::new(&s, cfg(kind), PlantConfig::default());
        let v = ls.run(6000);
        let k0 = v.iter().position(|x| x.daemon.state == SupervisorState::Stopping).expect("the stop began");
        assert!(v[k0 - 1].plant.saturated, "{}: the case needs saturation before the stop", kind.name());
        let v0 = v[k0].plant.v_m_s;
        let peak = v[k0..].iter().map(|x| x.plant.v_m_s).fold(f64::MIN, f64::max);
        assert!(peak <= v0 + 0.002, "{}: the chair sped up from {v0:.4} to {peak:.4} m/s after the stop began", kind.name());
        let lim = s.shaping;
        let bound = epw_tools::sim::sweep::stopping_distance_bound_m(v0, lim.max_accel_m_s2, lim.max_jerk_m_s3);
        let p0 = v[k0].plant.pos_m;
        let end = v[k0..].iter().find(|x| x.plant.v_m_s.abs() < 0.005).expect("came to rest").plant.pos_m;
        let d = (end[0] - p0[0]).hypot(end[1] - p0[1]);
        assert!(d <= bound, "{}: stopped in {d:.3} m, bound {bound:.3} m", kind.name());
    }
}

/// Downhill travel the daemon did not ask for (its reference at rest, or
/// the chair moving against it), m: the roll-back.
fn roll_back_m(samples: &[Sample], slope_deg: f64, r_m: f64) -> f64 {
    let sin = slope_deg.to_radians().sin();
    samples
        .windows(2)
        .map(|w| {
            let dz = w[1].plant.pos_m[2] - w[0].plant.pos_m[2];
            let ref_v = 0.5 * r_m * (w[1].daemon.reference.omega_rad_s[0] + w[1].daemon.reference.omega_rad_s[1]);
            let unasked = ref_v.abs() < 1e-6 || ref_v * w[1].plant.v_m_s < 0.0;
            if dz < 0.0 && unasked { -dz / sin } else { 0.0 }
        })
        .sum()
}

/// Issue 13 items 11 and 12: with brakes that take 150 ms to open and to
/// close (the emulated chair's, `[plant]`), the daemon opens them only once
/// the command has ramped to the holding torque, holds the chair at rest
/// until they are open, parks it on them after 5 s at rest, and after a
/// controlled stop that ends without the bridges (the joystick lost) holds
/// the torque until they have closed. Starting, stopping, parking, starting
/// from parked and the joystick-loss stop, on the paper's 4° ramp and on
/// 6°, roll the chair back by at most 5 mm in all; the command never steps
/// by more than the slew limit when the bridges come on, nor when they go
/// off (the torque handed over to the brakes). Issue 24: the same with
/// brakes that take twice the configured time to close (300 ms against
/// 150): the hand-over holds the chair until they have.
#[test]
fn hill_hold_with_slow_brakes_rolls_back_at_most_5_mm() {
    for (slope, world_engage_ms) in [(4.0, 150.0), (6.0, 150.0), (6.0, 300.0)] {
        let s = flat(
            24.0,
            &format!(
                "[ground]\nslope_deg = {slope}\n[plant]\nbrake_engage_ms = {world_engage_ms}\nbrake_release_ms = 150.0\n\
                 [shaping]\nmax_forward_m_s = 0.5\n\
                 [[joystick]]\nt_s = 0.5\nposition = \"N\"\n[[joystick]]\nt_s = 3.0\nposition = \"C\"\n\
                 [[joystick]]\nt_s = 12.0\nposition = \"N\"\n[[joystick]]\nt_s = 15.0\nposition = \"C\"\n\
                 [[joystick]]\nt_s = 17.0\nposition = \"N\"\n\
                 [[fault]]\nkind = \"stop_joystick\"\nstart_s = 19.0\nduration_s = 4.0\n"
            ),
        );
        for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
            let mut ls = Lockstep::new(&s, cfg(kind), PlantConfig::default());
            let v = ls.run(24_000);
            // It drove, parked (brakes on with the bridges on), drove again,
            // and ended the joystick-loss stop with the bridges off.
            assert!(v.iter().any(|x| x.daemon.state == SupervisorState::Driving));
            assert!(
                v.iter().any(|x| x.daemon.enable && x.brake_applied == [true; 2] && x.plant.t_s > 8.0),
                "{}: never parked",
                kind.name()
            );
            let last = v.last().unwrap();
            assert_eq!((last.daemon.state, last.daemon.enable), (SupervisorState::WaitNeutral, false));
            // The bridges went off only once the brakes held, the torque
            // handed over to them (the last command scaled to nothing).
            for w in v.windows(2) {
                if w[0].daemon.enable && !w[1].daemon.enable {
                    assert_eq!(
                        w[1].brake_applied,
                        [true; 2],
                        "{}: bridges off at {} s before the brakes held",
                        kind.name(),
                        w[1].plant.t_s
                    );
                    assert!(
                        w[0].daemon.voltage_v.iter().all(|u| u.abs() < 0.2),
                        "{}: the bridges went off from {:?} V at {} s",
                        kind.name(),
                        w[0].daemon.voltage_v,
                        w[1].plant.t_s
                    );
                }
            }
            // No voltage step when the bridges come on.
            let slew = cfg(kind).enable_slew_v_per_s * 1e-3 + 1e-9;
            for w in v.windows(2) {
                if !w[0].daemon.enable && w[1].daemon.enable {
                    assert!(
                        w[1].daemon.voltage_v.iter().all(|u| u.abs() <= slew),
                        "{}: a step of {:?}",
                        kind.name(),
                        w[1].daemon.voltage_v
                    );
                }
            }
            let rb = roll_back_m(&v, slope, s.params.wheel_radius_m);
            // The same chair without the sequencing (the bridges off the
            // moment the stop ends, the brakes asked to open with the first
            // command, no ramp): what it prevents.
            let bare =
                CycleConfig { brake_engage_ms: 0.0, brake_release_ms: 0.0, park_after_s: 0.0, enable_slew_v_per_s: 100_000.0, ..cfg(kind) };
            let mut ls = Lockstep::new(&s, bare, PlantConfig::default());
            let before = roll_back_m(&ls.run(24_000), slope, s.params.wheel_radius_m);
            eprintln!(
                "{slope}°, brakes {world_engage_ms} ms {}: roll-back {:.2} mm over start, stop, park, start from parked, joystick-loss stop ({:.2} mm without the sequencing)",
                kind.name(),
                rb * 1e3,
                before * 1e3
            );
            assert!(rb <= 0.005, "{slope}°, brakes {world_engage_ms} ms {}: rolled back {:.2} mm", kind.name(), rb * 1e3);
            assert!(before > rb, "the sequencing must help");
        }
    }
}

/// Issue 13 item 8: a VoltageCommand that the daemon did not send (a second
/// controller on the bus) faults ForeignCommand in the cycle that hears it,
/// Enable off; its own commands never count (they never come back).
#[test]
fn a_foreign_voltage_command_faults_at_once() {
    let mut ls = Lockstep::new(&drive_forward(), cfg(ControllerKind::ClfObserver), PlantConfig::default());
    driving(&mut ls);
    assert_eq!(ls.cycle.counters().foreign_commands, 0);
    let f = can_proto::VoltageCommand { counter: 3, enable: true, release_brake: true, voltage_v: [5.0, 5.0] }.encode();
    ls.hub.broadcast(usize::MAX, can_bus::Received::Frame(f));
    let x = ls.step();
    assert_eq!((x.daemon.state, x.daemon.fault, x.daemon.enable), (SupervisorState::Fault, FaultCode::ForeignCommand, false));
    assert_eq!(ls.cycle.counters().foreign_commands, 1);
}

/// Issue 13 item 10: a chair that moves while the daemon holds it (here
/// its brakes have failed, no holding torque, and a 45 N·m push on one wheel
/// at standstill, beyond the motor's 31.5 N·m stall torque: since issue 24
/// the position hold resists a push the motor can hold) faults
/// UnintendedMotion once a wheel has travelled its bound, and the bridges
/// go off.
#[test]
fn motion_while_holding_faults_unintended_motion() {
    let s = flat(
        6.0,
        "[[joystick]]\nt_s = 0.2\nposition = \"N\"\n[[joystick]]\nt_s = 1.0\nposition = \"C\"\n\
         [[disturbance]]\nmotor = \"R\"\ntorque_nm = 45.0\nstart_s = 3.0\nduration_s = 2.0\n",
    );
    let mut ls = Lockstep::new(&s, cfg(ControllerKind::Clf), PlantConfig::default());
    let v = until(&mut ls, 6000, |x| x.daemon.state == SupervisorState::Fault);
    let last = v.last().unwrap();
    assert_eq!((last.daemon.fault, last.daemon.enable), (FaultCode::UnintendedMotion, false), "{:?}", last.daemon.state);
    let start = v.iter().find(|x| x.plant.t_s >= 3.0).unwrap().plant.pos_m;
    let moved = (last.plant.pos_m[0] - start[0]).hypot(last.plant.pos_m[1] - start[1]);
    eprintln!("unintended motion: faulted {:.3} s after the push, the chair having moved {:.1} mm", last.plant.t_s - 3.0, moved * 1e3);
    assert!(last.plant.t_s > 3.0 && moved < 0.015, "faulted at {} s, moved {moved} m", last.plant.t_s);
}
