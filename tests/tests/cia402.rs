//! The paper's scenario (4° ramp, turns, stops, reverse, disturbances) on
//! the emulated chair with CiA 402 drives (`drives = "cia402"`), in
//! lockstep over the in-memory bus (issue 25): first the master, the
//! torque-drive law and the shaper alone (`Cia402Loop`), then the whole
//! scan cycle with `[drives] protocol = "cia402"`, its supervisor, faults
//! and resets included. Tracking is compared with the native contract's
//! run at the wheels (the emulator's own speeds); the daemon's view (its
//! reference against its own measured speed) is printed beside it, and
//! is not comparable across protocols: the native speed is the tracking
//! loop's estimate on encoder counts, the CiA 402 one the drive's velocity
//! actual in mrad/s.

use can_bus::{Bus, MemHub, Received};
use can_proto::canopen::emcy::code;
use can_proto::{Inclinometer, Joystick, defs};
use epw_control::{ClfConfig, ClfController, ControlInput, ControllerKind, JoystickPosition, Measurement, ReferenceShaper};
use epw_cycle::cia402::{Cia402Master, DriveFault, MasterCommand, MasterConfig, Outbox};
use epw_model::Ground;
use epw_plant::{DriveProtocol, Emulator, PlantConfig};
use epw_tests::Lockstep;
use epw_tools::sim::Scenario;
use std::path::PathBuf;

fn scenario(name: &str) -> Scenario {
    Scenario::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios").join(name)).unwrap()
}

/// The master, the law and the shaper on an emulated chair with CiA 402
/// drives.
struct Cia402Loop {
    plant: Emulator,
    plant_bus: can_bus::MemBus,
    daemon_bus: can_bus::MemBus,
    master: Cia402Master,
    out: Outbox,
    law: ClfController,
    shaper: ReferenceShaper,
    stick: JoystickPosition,
    pitch_roll_rad: (f64, f64),
    k_nm_per_a: f64,
    t: f64,
    n: u64,
    tap: Option<can_bus::MemBus>,
    hub: MemHub,
}

impl Cia402Loop {
    fn new(s: &Scenario) -> Cia402Loop {
        let hub = MemHub::new(4096);
        let plant_cfg =
            PlantConfig { substeps: s.substeps, drives: DriveProtocol::Cia402, ..PlantConfig::default() }.with_overrides(&s.plant).unwrap();
        let plant = Emulator::new(plant_cfg, s.world, Ground::FLAT, Some(s.base.clone()), s.faults.clone());
        Cia402Loop {
            plant,
            plant_bus: hub.endpoint(),
            daemon_bus: hub.endpoint(),
            master: Cia402Master::new(MasterConfig::default()),
            out: Outbox::default(),
            law: ClfController::new(&s.params, ClfConfig { observer: true, ..s.clf }),
            shaper: ReferenceShaper::new(s.shaping, s.params.wheel_radius_m, s.params.track_width_m),
            stick: JoystickPosition::CENTRE,
            pitch_roll_rad: (0.0, 0.0),
            k_nm_per_a: s.params.k_nm_per_a,
            t: 0.0,
            n: 0,
            tap: None,
            hub,
        }
    }

    /// Every frame on the bus from now on, for a candump log.
    fn tap(&mut self) {
        self.tap = Some(self.hub.endpoint());
    }

    fn drain_tap(&mut self, mut each: impl FnMut(&can_proto::Frame)) {
        if let Some(t) = &mut self.tap {
            while let Ok(Some(Received::Frame(f))) = t.try_recv() {
                each(&f);
            }
        }
    }

    /// One period; returns the reference and the true wheel speeds.
    fn step(&mut self, quick_stop: bool) -> ([f64; 2], [f64; 2]) {
        while self.plant.time_s() <= self.t + 1e-9 {
            self.plant.step(&mut self.plant_bus);
        }
        while let Ok(Some(Received::Frame(f))) = self.daemon_bus.try_recv() {
            if f.id == defs::JOYSTICK.id {
                if let Ok(j) = Joystick::decode(&f) {
                    self.stick = JoystickPosition { x: j.x, y: j.y };
                }
            } else if f.id == defs::INCLINOMETER.id {
                if let Ok(i) = Inclinometer::decode(&f) {
                    self.pitch_roll_rad = (i.pitch_rad, i.roll_rad);
                }
            } else {
                self.master.hear(&f, self.t);
            }
        }
        let dt = 1e-3;
        let enabled = self.master.operation_enabled();
        let reference = if enabled && !quick_stop { self.shaper.step(self.stick, dt) } else { self.shaper.step_stop(dt) };
        let l = &self.master.links;
        let measurement = Measurement {
            omega_rad_s: [l[0].omega_rad_s, l[1].omega_rad_s],
            current_a: [l[0].torque_nm / self.k_nm_per_a, l[1].torque_nm / self.k_nm_per_a],
            pitch_rad: self.pitch_roll_rad.0,
            roll_rad: self.pitch_roll_rad.1,
        };
        let max_nm = [l[0].rated_torque_nm, l[1].rated_torque_nm];
        let torque = self.law.step_torque(&ControlInput { reference, measurement, supply_v: None }, dt, max_nm);
        self.law.set_observer_frozen(!enabled);
        let cmd = MasterCommand { enable: true, quick_stop, fault_reset: false, torque_nm: torque.torque_nm };
        self.master.step(self.t, &cmd, &mut self.out);
        for f in self.out.frames() {
            self.daemon_bus.try_send(f).unwrap();
        }
        if self.n.is_multiple_of(100) {
            self.daemon_bus
                .try_send(&can_proto::Heartbeat { node: defs::Node::Epwd, state: can_proto::NmtState::Operational }.encode())
                .unwrap();
        }
        self.n += 1;
        self.t = self.n as f64 * 1e-3;
        (reference.omega_rad_s, self.plant.plant().output().state.omega_rad_s)
    }
}

fn rms(errors: &[[f64; 2]]) -> f64 {
    (errors.iter().map(|e| e[0] * e[0] + e[1] * e[1]).sum::<f64>() / (2 * errors.len()) as f64).sqrt()
}

#[test]
fn the_paper_scenario_with_cia402_drives_tracks_within_a_tenth_of_the_native_run() {
    let s = scenario("paper-4deg.toml");
    let n = (s.duration_s * 1000.0) as usize;
    // The native contract, the whole cycle (CLF with the observer).
    let mut ls = Lockstep::new(
        &s,
        epw_cycle::cycle::CycleConfig { controller: ControllerKind::ClfObserver, ..Default::default() },
        PlantConfig::default(),
    );
    let native: Vec<[f64; 2]> = ls
        .run(n)
        .iter()
        .map(|x| {
            let (r, w) = (x.daemon.reference.omega_rad_s, x.plant.omega_rad_s);
            [r[0] - w[0], r[1] - w[1]]
        })
        .collect();
    // CiA 402 drives, the master and the torque law.
    let mut c = Cia402Loop::new(&s);
    let mut enabled_at = None;
    let mut errors = Vec::with_capacity(n);
    for k in 0..n {
        let (r, w) = c.step(false);
        errors.push([r[0] - w[0], r[1] - w[1]]);
        if enabled_at.is_none() && c.master.operation_enabled() {
            enabled_at = Some(k as f64 * 1e-3);
        }
    }
    let enabled_at = enabled_at.expect("Operation enabled");
    let (rms_native, rms_cia402) = (rms(&native), rms(&errors));
    eprintln!(
        "paper-4deg: tracking RMS {rms_cia402:.5} rad/s with CiA 402 drives (master + torque law), {rms_native:.5} rad/s native (the whole cycle): ratio {:.3}; Operation enabled at {:.0} ms",
        rms_cia402 / rms_native,
        enabled_at * 1e3
    );
    assert!(enabled_at < 0.5, "{enabled_at} s");
    assert!(rms_cia402 <= 1.1 * rms_native, "{rms_cia402} vs {rms_native}");
    assert_eq!(c.master.fault(), None);
    let pc = c.plant.counters();
    assert_eq!(pc.watchdog_trips, 0);
    // The chair went up the ramp and came back down as the native one did,
    // within 10 cm after 40 s: this loop has none of the cycle's parking
    // (brakes at rest, the position hold), so on the ramp's stops it holds
    // on the speed loop alone (measured: 7.6 cm apart).
    let x_native = ls.plant.plant().output().world_m[0];
    let x_cia402 = c.plant.plant().output().world_m[0];
    eprintln!("final x: {x_cia402:.3} m with CiA 402 drives, {x_native:.3} m native");
    assert!((x_native - x_cia402).abs() < 0.1, "final x {x_cia402} m vs {x_native} m");
}

#[test]
fn on_the_emulated_chair_an_emcy_stops_both_drives_and_the_chair_holds_on_its_brakes() {
    let s = scenario("paper-4deg.toml");
    let mut c = Cia402Loop::new(&s);
    for _ in 0..5000 {
        c.step(false);
    }
    assert!(c.plant.plant().output().state.omega_rad_s[0] > 2.0, "climbing");
    c.plant.cia402_drives_mut().unwrap()[1].inject_fault(code::MOTOR_TEMPERATURE);
    let mut at = None;
    for k in 0..3000 {
        c.step(false);
        if at.is_none() && c.master.fault().is_some() {
            at = Some(k);
        }
    }
    assert_eq!(c.master.fault(), Some((1, DriveFault::Emcy(code::MOTOR_TEMPERATURE))));
    assert!(at.unwrap() <= 2, "the EMCY seen {} periods after the fault", at.unwrap());
    let d = c.plant.drives();
    assert!(d[0].brake_applied && d[1].brake_applied, "both brakes hold");
    let w = c.plant.plant().output().state.omega_rad_s;
    assert!(w[0].abs() < 0.05 && w[1].abs() < 0.05, "held on the 4° ramp: {w:?}");
}

#[test]
fn on_the_emulated_chair_an_e_stop_quick_stops_both_drives_in_its_period() {
    let s = scenario("paper-4deg.toml");
    let mut c = Cia402Loop::new(&s);
    for _ in 0..5000 {
        c.step(false);
    }
    c.step(true);
    for node in [2u8, 3] {
        let cw = c
            .out
            .frames()
            .iter()
            .find(|f| f.id == can_proto::canopen::cob::rpdo(2, node))
            .map(|f| u16::from_le_bytes([f.data[0], f.data[1]]));
        assert_eq!(cw, Some(0x0002), "node {node}");
    }
    let mut stopped = None;
    for k in 0..3000 {
        c.step(true);
        let w = c.plant.plant().output().state.omega_rad_s;
        if stopped.is_none() && w[0].abs() < 0.05 && w[1].abs() < 0.05 {
            stopped = Some(k);
        }
    }
    eprintln!("E-stop on the ramp at 0.5 m/s: wheels at rest after {} ms", stopped.unwrap());
    let drives = c.plant.cia402_drives().unwrap();
    assert!(drives.iter().all(|d| d.state == can_proto::canopen::State402::SwitchOnDisabled));
    assert!(c.plant.drives().iter().all(|d| d.brake_applied));
    assert_eq!(c.master.fault(), None);
}

#[test]
fn a_candump_of_the_cia402_run_decodes_clean() {
    let s = scenario("paper-4deg.toml");
    let mut c = Cia402Loop::new(&s);
    c.tap();
    let mut log = String::new();
    for k in 0..10_000 {
        c.step(k >= 9000);
        let t = c.t;
        let mut lines = Vec::new();
        c.drain_tap(|f| lines.push(*f));
        for f in lines {
            can_proto::log::write_line(&mut log, t, "vcan0", &f).unwrap();
            log.push('\n');
        }
    }
    let mut d = can_proto::pretty::Decoder::new();
    let mut kinds = std::collections::BTreeSet::new();
    for (k, line) in log.lines().enumerate() {
        let rec = d.feed(k as u64 + 1, line).unwrap().expect("a frame");
        assert!(rec.is_clean(), "line {}: {line}: {}", k + 1, can_proto::pretty::format_record(&rec));
        if let Some(text) = &rec.canopen {
            kinds.insert(text.split_whitespace().next().unwrap().to_string());
        }
    }
    let st = d.stats;
    eprintln!("candump of 10 s with CiA 402 drives: {} frames, {} CANopen, kinds {kinds:?}", st.frames, st.canopen);
    assert!(!st.has_errors(), "{st:?}");
    assert_eq!(st.valid, st.frames);
    for k in ["NMT", "SYNC", "SDO", "RPDO1", "RPDO2", "TPDO1", "TPDO2", "TPDO3"] {
        assert!(kinds.contains(k), "{k} in {kinds:?}");
    }
    assert!(st.canopen > 40_000, "{st:?}");
}

/// The scan cycle itself with CiA 402 drives (`[drives] protocol =
/// "cia402"`): the same paper scenario, the same supervisor, brakes and
/// law, its command sent as each drive's torque.
fn whole_cycle(s: &Scenario, kind: ControllerKind) -> Lockstep {
    let drives = epw_cycle::cia402::DrivesConfig { protocol: epw_cycle::cia402::DriveProtocol::Cia402, ..Default::default() };
    let setup = epw_tools::sim::DaemonSetup::for_scenario(s, kind).with_drives(drives);
    Lockstep::with_setup(s, setup, PlantConfig { drives: DriveProtocol::Cia402, ..PlantConfig::default() }).unwrap()
}

#[test]
fn the_scan_cycle_drives_cia402_drives_through_the_paper_scenario_as_well_as_its_own() {
    use can_proto::{FaultCode, SupervisorState};
    let s = scenario("paper-4deg.toml");
    let n = (s.duration_s * 1000.0) as usize;
    let err = |x: &epw_tests::Sample| {
        let (r, w) = (x.daemon.reference.omega_rad_s, x.plant.omega_rad_s);
        [r[0] - w[0], r[1] - w[1]]
    };
    for kind in [ControllerKind::Clf, ControllerKind::ClfObserver] {
        let mut native =
            Lockstep::new(&s, epw_cycle::cycle::CycleConfig { controller: kind, ..Default::default() }, PlantConfig::default());
        let native_samples = native.run(n);
        let native_errors: Vec<[f64; 2]> = native_samples.iter().map(err).collect();
        let mut ls = whole_cycle(&s, kind);
        let samples = ls.run(n);
        let errors: Vec<[f64; 2]> = samples.iter().map(err).collect();
        // The daemon's view: its reference against its measured speed.
        let seen = |x: &epw_tests::Sample| {
            let (r, w) = (x.daemon.reference.omega_rad_s, x.omega_estimated_rad_s());
            [r[0] - w[0], r[1] - w[1]]
        };
        let (sn, sc) = (rms(&native_samples.iter().map(seen).collect::<Vec<_>>()), rms(&samples.iter().map(seen).collect::<Vec<_>>()));
        eprintln!("{kind:?}, the daemon's view: RMS {sc:.5} rad/s with CiA 402 drives, {sn:.5} rad/s native: ratio {:.3}", sc / sn);
        let faults: Vec<_> =
            samples.iter().filter(|x| x.daemon.fault != FaultCode::None).map(|x| (x.daemon.fault, x.plant.t_s)).take(3).collect();
        assert!(faults.is_empty(), "{kind:?}: faults {faults:?}, master {:?}", ls.cycle.cia402_master().unwrap().fault());
        let driving_at = samples.iter().position(|x| x.daemon.state == SupervisorState::Driving).expect("Driving") as f64 * 1e-3;
        let enabled_at = ls.cycle.cia402_master().map(|m| m.operation_enabled());
        let (rn, rc) = (rms(&native_errors), rms(&errors));
        eprintln!(
            "{kind:?}, the whole cycle: tracking RMS {rc:.5} rad/s with CiA 402 drives, {rn:.5} rad/s native: ratio {:.3}; Driving at {driving_at:.3} s",
            rc / rn
        );
        assert!(rc <= 1.1 * rn, "{kind:?}: {rc} vs {rn}");
        assert_eq!(enabled_at, Some(false), "parked at the end (brakes on, drives not enabled)");
        assert_eq!(ls.cycle.counters().rejected(), 0, "{:?}", ls.cycle.counters());
    }
}

/// Runs `ls` to `until_s`, each cycle's frames (from the tap) kept with
/// the cycle's index.
fn run_tapped(ls: &mut Lockstep, until_s: f64, frames: &mut Vec<(u64, can_proto::Frame)>, k: &mut u64) {
    while ls.t_s < until_s - 1e-9 {
        ls.step();
        ls.drain_tap(|f| frames.push((*k, *f)));
        *k += 1;
    }
}

#[test]
fn the_scan_cycle_with_cia402_drives_quick_stops_in_the_e_stops_cycle_and_faults_on_a_lost_heartbeat_or_an_emcy() {
    use can_proto::{FaultCode, SupervisorState};
    use epw_plant::{FaultKind, PlantCommand};
    let s = scenario("paper-4deg.toml");
    let rpdo2 =
        |node: u8, cw: u16| move |f: &can_proto::Frame| f.id == can_proto::canopen::cob::rpdo(2, node) && f.data[..2] == cw.to_le_bytes();

    // The E-stop: the quick stop goes out in the cycle that hears it.
    let mut ls = whole_cycle(&s, ControllerKind::ClfObserver);
    ls.tap();
    let (mut frames, mut k) = (Vec::new(), 0u64);
    run_tapped(&mut ls, 5.0, &mut frames, &mut k);
    assert!(ls.cycle.cia402_master().unwrap().operation_enabled(), "driving up the ramp");
    ls.plant.apply(PlantCommand::Fault { fault: FaultKind::EmergencyStop, duration_s: 1.0 }).unwrap();
    run_tapped(&mut ls, 8.0, &mut frames, &mut k);
    let heard = frames.iter().find(|(_, f)| f.id == can_proto::defs::EMERGENCY_STOP.id).map(|(k, _)| *k).expect("an EmergencyStop");
    for node in [2u8, 3] {
        let qs = frames.iter().find(|(_, f)| rpdo2(node, 0x0002)(f)).map(|(k, _)| *k).expect("a quick stop");
        assert_eq!(qs, heard, "node {node}: quick stop in the cycle that heard the E-stop");
    }
    let w = ls.plant.plant().output().state.omega_rad_s;
    assert!(w[0].abs() < 0.05 && w[1].abs() < 0.05, "at rest: {w:?}");
    eprintln!("E-stop: quick stop in the cycle that heard it (cycle {heard})");

    // A drive's heartbeat lost: both drives commanded off within the
    // consumer time and three cycles of its last heartbeat.
    let mut ls = whole_cycle(&s, ControllerKind::ClfObserver);
    ls.tap();
    let (mut frames, mut k) = (Vec::new(), 0u64);
    run_tapped(&mut ls, 5.0, &mut frames, &mut k);
    ls.plant.apply(PlantCommand::Fault { fault: FaultKind::StopHeartbeats, duration_s: 10.0 }).unwrap();
    run_tapped(&mut ls, 6.0, &mut frames, &mut k);
    let last_hb = frames.iter().filter(|(_, f)| f.id == 0x703).map(|(k, _)| *k).next_back().unwrap();
    let off = frames.iter().find(|(k, f)| *k > last_hb && rpdo2(3, 0x0000)(f)).map(|(k, _)| *k).expect("the left drive disabled");
    let other = frames
        .iter()
        .find(|(k, f)| *k > last_hb && (rpdo2(2, 0x0000)(f) || rpdo2(2, 0x0002)(f)))
        .map(|(k, _)| *k)
        .expect("the right drive stopped");
    let consumer = epw_cycle::cia402::DrivesConfig::default().heartbeat_consumer_ms as u64;
    eprintln!(
        "heartbeat lost: the drives commanded off {} and {} ms after the last heartbeat (consumer {consumer} ms)",
        off - last_hb,
        other - last_hb
    );
    assert!(off.max(other) - last_hb <= consumer + 3, "{} ms", off.max(other) - last_hb);
    assert_eq!(ls.cycle.supervisor().fault(), FaultCode::DriveFault);
    assert!(matches!(ls.cycle.cia402_master().unwrap().fault(), Some((_, epw_cycle::cia402::DriveFault::HeartbeatLost))));

    // An EMCY: a drive fault within three cycles; the chair stops and holds.
    let mut ls = whole_cycle(&s, ControllerKind::ClfObserver);
    ls.run(5000);
    ls.plant.cia402_drives_mut().unwrap()[0].inject_fault(code::MOTOR_TEMPERATURE);
    let mut at = None;
    for k in 0..3000 {
        let x = ls.step();
        if at.is_none() && x.daemon.fault == FaultCode::DriveFault {
            at = Some(k);
        }
    }
    assert!(at.is_some_and(|k| k <= 3), "the supervisor's drive fault {at:?} cycles after the EMCY");
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Fault);
    assert_eq!(ls.cycle.cia402_master().unwrap().fault(), Some((0, DriveFault::Emcy(code::MOTOR_TEMPERATURE))));
    let w = ls.plant.plant().output().state.omega_rad_s;
    assert!(w[0].abs() < 0.05 && w[1].abs() < 0.05, "held on the ramp: {w:?}");
}

/// Runs `ls` for `s` seconds; the supervisor's states on the way.
fn run_states(ls: &mut Lockstep, s: f64) -> Vec<can_proto::SupervisorState> {
    let mut states: Vec<can_proto::SupervisorState> = Vec::new();
    for _ in 0..(s * 1000.0).round() as usize {
        let st = ls.step().daemon.state;
        if states.last() != Some(&st) {
            states.push(st);
        }
    }
    states
}

/// The whole cycle with CiA 402 drives on a 600 s scenario with `extra`
/// keys: the stick at neutral for 0.5 s, then forward at `y` for `s`
/// seconds; the states it went through then.
fn driving_on(extra: &str, y: f64, s: f64) -> (Lockstep, Vec<can_proto::SupervisorState>) {
    use epw_plant::PlantCommand;
    let scenario = Scenario::parse(&format!("name = \"cia402\"\nduration_s = 600.0\n{extra}")).unwrap();
    let mut ls = whole_cycle(&scenario, ControllerKind::ClfObserver);
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    run_states(&mut ls, 0.5);
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y }).unwrap();
    let states = run_states(&mut ls, s);
    (ls, states)
}

/// Stick released, the reset button pressed for 100 ms (as the vcan test
/// does over the control socket), then the stick forward again; the
/// states the supervisor went through.
fn reset_and_drive(ls: &mut Lockstep) -> Vec<can_proto::SupervisorState> {
    use epw_plant::PlantCommand;
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap();
    let mut states = run_states(ls, 0.2);
    ls.plant.apply(PlantCommand::ResetButton { duration_ms: 100.0 }).unwrap();
    states.extend(run_states(ls, 0.5));
    ls.plant.apply(PlantCommand::Joystick { x: 0.0, y: 0.5 }).unwrap();
    states.extend(run_states(ls, 1.5));
    states.dedup();
    states
}

/// Every fault of a CiA 402 drive clears with one reset at neutral once
/// its cause has gone, and the chair drives again: the E-stop, a drive's
/// EMCY (the drive gets its fault reset and walks back to Operation
/// enabled), a lost heartbeat (refused while it is still lost; one reset
/// once it is back). The gate's vcan run found the EMCY's reset refused:
/// the master cleared its latch after the supervisor had looked.
#[test]
fn with_cia402_drives_each_fault_clears_with_one_reset_once_its_cause_has_gone() {
    use can_proto::{FaultCode, SupervisorState::*};
    use epw_plant::{FaultKind, PlantCommand};
    let (mut ls, states) = driving_on("", 0.5, 2.0);
    assert_eq!(states.last(), Some(&Driving), "{states:?}");
    fn master(ls: &Lockstep) -> &Cia402Master {
        ls.cycle.cia402_master().unwrap()
    }
    let driving_again = |ls: &Lockstep, states: &[can_proto::SupervisorState], what: &str| {
        assert_eq!(states.last(), Some(&Driving), "{what}: {states:?}");
        assert!(master(ls).operation_enabled(), "{what}: both drives in Operation enabled");
        let w = ls.plant.plant().output().state.omega_rad_s;
        assert!(w[0] > 1.0 && w[1] > 1.0, "{what}: the chair drives: {w:?} rad/s");
        eprintln!("{what}: {states:?}");
    };

    // The E-stop.
    ls.plant.apply(PlantCommand::Fault { fault: FaultKind::EmergencyStop, duration_s: 0.1 }).unwrap();
    run_states(&mut ls, 2.5);
    assert_eq!((ls.cycle.supervisor().state(), ls.cycle.supervisor().fault()), (Fault, FaultCode::EmergencyStop));
    let states = reset_and_drive(&mut ls);
    assert!(states.starts_with(&[Fault, WaitNeutral]), "one reset: {states:?}");
    driving_again(&ls, &states, "E-stop");

    // An EMCY from the right drive (its fault lasts 0.1 s, as injected).
    ls.plant
        .apply(PlantCommand::Fault {
            fault: FaultKind::DriveFault { target: epw_plant::Target::FeedbackR, error_code: code::MOTOR_TEMPERATURE },
            duration_s: 0.1,
        })
        .unwrap();
    run_states(&mut ls, 1.0);
    assert_eq!((ls.cycle.supervisor().state(), ls.cycle.supervisor().fault()), (Fault, FaultCode::DriveFault));
    assert_eq!(master(&ls).fault(), Some((0, DriveFault::Emcy(code::MOTOR_TEMPERATURE))));
    let states = reset_and_drive(&mut ls);
    assert!(states.starts_with(&[Fault, WaitNeutral]), "one reset: {states:?}");
    driving_again(&ls, &states, "EMCY");

    // The drives' heartbeats stop for 1.5 s: a reset while they are
    // still lost is refused, one after they are back clears it.
    ls.plant.apply(PlantCommand::Fault { fault: FaultKind::StopHeartbeats, duration_s: 1.5 }).unwrap();
    run_states(&mut ls, 0.5);
    assert_eq!(master(&ls).fault().map(|(_, f)| f), Some(DriveFault::HeartbeatLost));
    let states = reset_and_drive(&mut ls);
    assert_eq!(states, [Fault], "refused while the heartbeat is still lost");
    run_states(&mut ls, 0.5);
    let states = reset_and_drive(&mut ls);
    assert!(states.starts_with(&[Fault, WaitNeutral]), "one reset: {states:?}");
    driving_again(&ls, &states, "heartbeat lost and back");
    assert_eq!(ls.cycle.counters().rejected(), 0, "{:?}", ls.cycle.counters());
}

/// A CiA 402 drive's own current sensor dies while the chair climbs 8°:
/// its current loop runs open (it reads 0 A; its deadbeat loop then
/// drives 1/(1 − e^(−Ra T/La)) = 1.37 times the current asked), and its
/// torque following error (0x2010/0x2011: 200 ‰ for 200 ms) sees the
/// climb's torque missing from what it measures and faults it with EMCY
/// 0x8611; the supervisor's DriveFault follows within three cycles and
/// the chair stops on the ramp. (On the flat the torque asked is under
/// the window: the drive drives on, 37 % strong, and the speed loop
/// above it takes that up.)
#[test]
fn a_cia402_drives_dead_current_sensor_on_a_climb_is_its_following_error_and_the_chair_stops() {
    use can_proto::{FaultCode, SupervisorState};
    use epw_plant::{FaultKind, PlantCommand, Target};
    let (mut ls, _) = driving_on("[ground]\nslope_deg = 8.0\n", 0.8, 3.0);
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Driving);
    ls.plant.apply(PlantCommand::Fault { fault: FaultKind::DeadCurrentSensor { target: Target::FeedbackR }, duration_s: 5.0 }).unwrap();
    let (mut fault_at, mut peak_a, mut v_max) = (None, 0.0f64, 0.0f64);
    for k in 0..2000 {
        let x = ls.step();
        if fault_at.is_none() {
            peak_a = peak_a.max(x.plant.current_a[0].abs());
            v_max = v_max.max(x.plant.v_m_s);
        }
        if fault_at.is_none() && x.daemon.fault == FaultCode::DriveFault {
            fault_at = Some(k);
        }
    }
    let timeout_ms = epw_plant::cia402::dictionary::TORQUE_FOLLOWING_TIMEOUT_MS as usize;
    let at = fault_at.expect("a DriveFault");
    eprintln!(
        "dead current sensor in the right drive: DriveFault {at} ms after (time out {timeout_ms} ms); its armature current peaked at {peak_a:.1} A, the chair at {v_max:.2} m/s before it"
    );
    assert!((timeout_ms - 2..=timeout_ms + 3).contains(&at), "{at} ms: the time out and three cycles");
    assert_eq!(ls.cycle.cia402_master().unwrap().last_fault(), Some((0, DriveFault::Emcy(code::FOLLOWING_ERROR))));
    assert_eq!(ls.cycle.supervisor().state(), SupervisorState::Fault);
    let w = ls.plant.plant().output().state.omega_rad_s;
    assert!(w[0].abs() < 0.05 && w[1].abs() < 0.05, "stopped: {w:?} rad/s");
}
