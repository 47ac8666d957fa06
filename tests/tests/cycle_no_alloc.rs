//! Nothing that runs every cycle allocates: a counting global allocator
//! (one per test binary, so it lives here once) watches 10,000 steps of
//! every controller, the shaper and the plant, and 10,000 cycles of the
//! daemon driving the emulated chair through joystick moves, garbage frames,
//! profile switches, an inhibit, a draining battery
//! and a fault. Counts are per thread and taken around the calls measured,
//! so the harness does not blur the figure.

use can_bus::Received;
use epw_control::{ClfConfig, ControlInput, Controller, ControllerKind, JoystickPosition, Measurement, ReferenceShaper, ShaperLimits};
use epw_cycle::cycle::CycleConfig;
use epw_model::{Ground, Params, Plant, PlantInput};
use epw_tests::Lockstep;
use epw_tools::sim::Scenario;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

#[test]
fn ten_thousand_cycles_allocate_nothing() {
    let s = Scenario::parse(
        "duration_s = 12.0\n[ground]\nslope_deg = 3.0\n[[joystick]]\nt_s = 0.5\nposition = \"N\"\n[[joystick]]\nt_s = 4.0\nposition = \"NE\"\n\
         [[joystick]]\nt_s = 6.0\nposition = \"C\"\n[[joystick]]\nt_s = 8.0\nposition = \"S\"\n",
    )
    .unwrap();
    for kind in epw_control::ControllerKind::ALL {
        // A draining, sagging battery (the derating runs), the shipped
        // profiles with a switch at rest and a refused one while driving,
        // and an inhibit while driving (the controlled stop, Inhibited,
        // WaitNeutral): every path of issue 15 in the cycle.
        let plant_cfg = epw_plant::PlantConfig {
            battery_capacity_ah: 0.02,
            battery_state_of_charge: 0.6,
            battery_internal_resistance_ohm: 0.05,
            ..epw_plant::PlantConfig::default()
        };
        let (profiles, _) =
            epw_cycle::profiles::ProfileSet::resolve(&s.shaping, &epw_cycle::profiles::DriveProfile::shipped(), &Default::default())
                .unwrap();
        let setup =
            epw_tools::sim::DaemonSetup::from_cycle(CycleConfig { controller: kind, ..CycleConfig::default() }).with_profiles(profiles);
        let mut ls = Lockstep::with_setup(&s, setup, plant_cfg).unwrap();
        let mut in_cycle = 0u64;
        let mut driving = 0;
        let mut inhibited = 0;
        for n in 0..10_000u64 {
            match n {
                200 => ls.plant.apply(epw_plant::PlantCommand::ProfileButton { duration_ms: 50.0 }).unwrap(),
                3000 => ls.cycle.request_profile(2),
                8000 => ls
                    .plant
                    .apply(epw_plant::PlantCommand::Inhibit(epw_plant::InhibitInputs {
                        charger: false,
                        seat_raised: true,
                        external: false,
                    }))
                    .unwrap(),
                8800 => ls
                    .plant
                    .apply(epw_plant::PlantCommand::Inhibit(epw_plant::InhibitInputs {
                        charger: false,
                        seat_raised: false,
                        external: false,
                    }))
                    .unwrap(),
                _ => {}
            }
            ls.plant.step(&mut ls.plant_bus);
            if n % 70 == 0 {
                ls.hub.broadcast(usize::MAX, Received::Frame(can_proto::Frame { id: 0x040, len: 8, data: n.to_le_bytes() }));
                ls.hub.broadcast(usize::MAX, Received::Foreign);
            }
            if n == 9000 {
                ls.timing.shutdown = true;
            }
            let before = allocations();
            let out = ls.cycle.step(&mut ls.daemon_bus, n as f64 * 1e-3, ls.timing);
            in_cycle += allocations() - before;
            assert!(out.voltage_v.iter().all(|v| v.is_finite()));
            driving += (out.state == can_proto::SupervisorState::Driving) as u32;
            inhibited += (out.state == can_proto::SupervisorState::Inhibited) as u32;
        }
        let c = ls.cycle.counters();
        assert!(c.valid_supply > 1900 && c.valid_inhibit > 450, "{c:?}");
        assert_eq!((c.profile_changes, c.profile_refused), (1, 1), "{}", kind.name());
        assert!(inhibited > 100, "{}: inhibited for {inhibited} cycles", kind.name());
        assert_ne!(ls.cycle.battery_status().level, can_proto::BatteryLevel::Normal, "the battery drained");
        assert!(ls.cycle.counters().valid_feedback_r > 9000 && ls.cycle.counters().protection.crc_errors > 100);
        assert!(driving > 5000, "{}: drove for only {driving} cycles", kind.name());
        assert_eq!(in_cycle, 0, "{}: the scan cycle allocated {in_cycle} times", kind.name());
    }
    // The counter does count.
    let before = allocations();
    let v = vec![1u8; 64];
    assert!(allocations() > before);
    drop(v);
}

#[test]
fn steps_allocate_nothing() {
    let p = Params::TABLE_1;
    let mut plant = Plant::new(p, Ground::from_degrees(4.0, 0.0), 4);
    let mut shaper = ReferenceShaper::new(ShaperLimits::default(), p.wheel_radius_m, p.track_width_m);
    let mut controllers = ControllerKind::ALL.map(|k| Controller::new(k, &p, ClfConfig::default()));
    let positions = JoystickPosition::NAMES.map(|n| JoystickPosition::named(n).unwrap());
    // A first step of each, then count.
    let before = allocations();
    let mut sink = 0.0;
    for n in 0..10_000 {
        let reference = shaper.step(positions[(n / 1000) % positions.len()], 1e-3);
        let out = plant.output();
        let input = ControlInput {
            reference,
            measurement: Measurement {
                omega_rad_s: out.state.omega_rad_s,
                current_a: out.state.current_a,
                pitch_rad: out.pitch_rad,
                roll_rad: out.roll_rad,
            },
            supply_v: None,
        };
        let mut u = [0.0; 2];
        for (k, c) in controllers.iter_mut().enumerate() {
            let cmd = c.step(&input, 1e-3);
            if k == 1 {
                u = cmd.voltage_v;
            }
            sink += cmd.voltage_v[0];
        }
        // A NaN input takes the rejection path, which must not allocate either.
        if n % 100 == 0 {
            let mut bad = input;
            bad.measurement.omega_rad_s[0] = f64::NAN;
            sink += controllers[2].step(&bad, 1e-3).voltage_v[0];
        }
        sink += plant.step(PlantInput { voltage_v: u, disturbance_nm: [0.5, 0.0] }, 1e-3).v_m_s;
    }
    let after = allocations();
    assert!(sink.is_finite());
    assert_eq!(after - before, 0, "steps allocated {} times", after - before);
    // The counter does count: a Vec allocates.
    let v: Vec<u8> = Vec::with_capacity(16);
    assert!(allocations() > after);
    drop(v);
}

#[test]
fn the_consoles_taps_in_the_emulator_loop_allocate_nothing() {
    // What the emulator's real-time loop does for the live console each
    // period (offer the row, now and then replace the snapshot), and the
    // console's mailbox it drains, with the console not keeping up: the
    // queues are full and the rows are counted as dropped.
    use epw_console::live::{LiveSnapshot, LiveTaps};
    let taps = LiveTaps::new(std::sync::Arc::new(crossbeam_queue::ArrayQueue::new(64)));
    let s = Scenario::parse("duration_s = 1.0\n").unwrap();
    let mut ls = Lockstep::new(&s, CycleConfig::default(), epw_plant::PlantConfig::default());
    let row = ls.plant.step(&mut ls.plant_bus);
    let before = allocations();
    for n in 0..100_000u32 {
        taps.push_row(row);
        if n % 20 == 0 {
            taps.publish(LiveSnapshot {
                status: ls.plant.status(),
                daemon: ls.plant.daemon_status(),
                bus_bits: n as u64,
                wall_s: n as f64 * 1e-3,
            });
        }
        while let Some((cmd, reply)) = taps.requests.pop() {
            let _ = ls.plant.apply(cmd);
            let _ = reply.try_send(String::new());
        }
    }
    assert_eq!(allocations() - before, 0, "the loop's side of the console allocated");
    assert_eq!(taps.rows_dropped.load(std::sync::atomic::Ordering::Relaxed), 100_000 - (1 << 16));
}

/// Shared control too (issue 27): the hand-over, an autonomy driving at
/// 20 Hz with a collision monitor's scale, the stick's preemption, the
/// second hand-over and the stale command's stop, and the odometry sent
/// every 20 ms: no allocation in the cycle.
#[test]
fn shared_control_allocates_nothing() {
    use can_proto::e2e::AliveCounter;
    let s = Scenario::parse("duration_s = 12.0\n").unwrap();
    let profiles = epw_cycle::profiles::ProfileSet::single(s.shaping).with_autonomy(0, true);
    let setup = epw_tools::sim::DaemonSetup::from_cycle(CycleConfig::default()).with_profiles(profiles);
    let mut ls = Lockstep::with_setup(&s, setup, epw_plant::PlantConfig::default()).unwrap();
    let (mut cmd, mut scale) = (AliveCounter::default(), AliveCounter::default());
    let mut in_cycle = 0u64;
    let mut engaged_cycles = 0;
    for n in 0..10_000u64 {
        match n {
            500 | 6000 => ls.plant.apply(epw_plant::PlantCommand::AutonomyButton { duration_ms: 50.0 }).unwrap(),
            4000 => ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.3, y: 0.0 }).unwrap(),
            4500 => ls.plant.apply(epw_plant::PlantCommand::Joystick { x: 0.0, y: 0.0 }).unwrap(),
            _ => {}
        }
        if n % 50 == 0 && n < 8000 {
            let f = can_proto::AutonomyCommand { counter: cmd.next_value(), linear_m_s: 0.4, yaw_rate_rad_s: 0.2 }.encode();
            ls.hub.broadcast(usize::MAX, Received::Frame(f));
            let f = can_proto::SpeedScale { counter: scale.next_value(), scale: 0.8 }.encode();
            ls.hub.broadcast(usize::MAX, Received::Frame(f));
        }
        ls.plant.step(&mut ls.plant_bus);
        let before = allocations();
        let out = ls.cycle.step(&mut ls.daemon_bus, n as f64 * 1e-3, ls.timing);
        in_cycle += allocations() - before;
        engaged_cycles += out.autonomy.engaged as u32;
    }
    let c = ls.cycle.counters();
    assert_eq!((c.autonomy_engaged, c.autonomy_preempted, c.autonomy_stale), (2, 1, 1), "{c:?}");
    assert!(engaged_cycles > 5000 && c.valid_autonomy == 160 && c.valid_speed_scale == 160, "{engaged_cycles} {c:?}");
    assert!(ls.cycle.odometry().x_m > 0.5, "{:?}", ls.cycle.odometry());
    assert_eq!(in_cycle, 0, "the scan cycle allocated {in_cycle} times");
}

/// The alternative inputs too (issue 26): a switch array latching and
/// cancelling, its stop switch breaking, sip-and-puff's classification, a
/// head array's pads and scanning's offers, each in its own profile, with
/// InputStatus sent: no allocation in the cycle.
#[test]
fn alternative_inputs_allocate_nothing() {
    use epw_plant::PlantCommand as P;
    let s = Scenario::parse("duration_s = 30.0\n").unwrap();
    let inputs = epw_cycle::inputs::InputsConfig { stop_switch: true, ..Default::default() };
    let mut in_cycle = 0u64;
    let none = P::Switches { forward: false, reverse: false, left: false, right: false, select: false };
    let forward = P::Switches { forward: true, reverse: false, left: false, right: false, select: false };
    let select = P::Switches { forward: false, reverse: false, left: false, right: false, select: true };
    type Script = Vec<(u64, P)>;
    let runs: [(&str, &str, Script); 4] = [
        (
            "switches",
            "latched",
            vec![
                (0, none),
                (1000, forward),
                (1100, none),
                (3000, select),
                (3100, none),
                (5000, forward),
                (5100, none),
                (6000, P::StopSwitch { closed: false }),
            ],
        ),
        (
            "sip_puff",
            "latched",
            vec![
                (0, P::SipPuff { pressure_pa: 0.0 }),
                (1000, P::SipPuff { pressure_pa: 3000.0 }),
                (1400, P::SipPuff { pressure_pa: 800.0 }),
                (2000, P::SipPuff { pressure_pa: -3000.0 }),
                (2300, P::SipPuff { pressure_pa: 0.0 }),
            ],
        ),
        (
            "head_array",
            "proportional",
            vec![
                (0, P::HeadArray { back: 0.0, left: 0.0, right: 0.0, mode: false }),
                (1000, P::HeadArray { back: 0.7, left: 0.2, right: 0.0, mode: true }),
                (3000, P::HeadArray { back: 0.0, left: 0.0, right: 0.0, mode: false }),
            ],
        ),
        ("switches", "scanning", vec![(0, none), (2000, select), (2100, none), (4000, select), (4100, none)]),
    ];
    for (input, drive, script) in runs {
        let p = epw_cycle::profiles::DriveProfile {
            input: Some(input.into()),
            drive: Some(drive.into()),
            ..epw_cycle::profiles::DriveProfile::shipped()[0].clone()
        };
        let (profiles, _) = epw_cycle::profiles::ProfileSet::resolve(&s.shaping, &[p], &inputs).unwrap();
        let setup = epw_tools::sim::DaemonSetup::from_cycle(CycleConfig::default()).with_profiles(profiles).with_inputs(inputs);
        let mut ls = Lockstep::with_setup(&s, setup, epw_plant::PlantConfig::default()).unwrap();
        let mut moved = false;
        for n in 0..7000u64 {
            for (_, c) in script.iter().filter(|(at, _)| *at == n) {
                ls.plant.apply(*c).unwrap();
            }
            ls.plant.step(&mut ls.plant_bus);
            let before = allocations();
            let out = ls.cycle.step(&mut ls.daemon_bus, n as f64 * 1e-3, ls.timing);
            in_cycle += allocations() - before;
            moved |= out.reference.omega_rad_s != [0.0; 2];
        }
        assert!(moved, "{input} {drive} never drove");
    }
    assert_eq!(in_cycle, 0, "the scan cycle allocated {in_cycle} times");
}

/// Seating (issue 26): the seat sensed and commanded every cycle, a move
/// at standstill, a request refused while driving, a memory position, the
/// seat moved to above its top band at once (locked, and implausible: a
/// jump) and reset, a silent seat and an implausible one with its reset:
/// no allocation.
#[test]
fn seating_allocates_nothing() {
    use epw_plant::{FaultKind, PlantCommand as P, SeatControl as C};
    let s = Scenario::parse("duration_s = 30.0\n[seat]\ntilt_deg = 6.0\n").unwrap();
    let setup = epw_tools::sim::DaemonSetup::from_cycle(CycleConfig::default());
    let mut ls = Lockstep::with_setup(&s, setup, epw_plant::PlantConfig::default()).unwrap();
    let script: Vec<(u64, P)> = vec![
        (500, P::SeatControl { control: C::TiltUp }),
        (1500, P::SeatControl { control: C::None }),
        (2000, P::Joystick { x: 0.0, y: 1.0 }),
        (3000, P::SeatControl { control: C::LiftUp }),
        (4000, P::Joystick { x: 0.0, y: 0.0 }),
        (7000, P::SeatControl { control: C::Memory1 }),
        (10_000, P::SeatControl { control: C::None }),
        (10_500, P::SeatFit { tilt_deg: 35.0, recline_deg: 0.0, legs_deg: 0.0, lift_deg: 0.0 }),
        (11_000, P::ResetButton { duration_ms: 200.0 }),
        (11_500, P::SeatControl { control: C::TiltDown }),
        (13_000, P::SeatControl { control: C::None }),
        (13_500, P::Fault { fault: FaultKind::SeatSilent, duration_s: 0.5 }),
        (14_500, P::Fault { fault: FaultKind::SeatImplausible, duration_s: 0.3 }),
        (15_500, P::ResetButton { duration_ms: 200.0 }),
    ];
    let mut in_cycle = 0u64;
    for n in 0..16_000u64 {
        for (_, c) in script.iter().filter(|(at, _)| *at == n) {
            ls.plant.apply(*c).unwrap();
        }
        ls.plant.step(&mut ls.plant_bus);
        let before = allocations();
        ls.cycle.step(&mut ls.daemon_bus, n as f64 * 1e-3, ls.timing);
        in_cycle += allocations() - before;
    }
    let c = ls.cycle.counters();
    assert!(c.seat_moves >= 3 && c.seat_refused >= 1 && c.seat_memory_landed == 1 && c.seat_implausible >= 2, "{c:?}");
    assert_eq!(in_cycle, 0, "the scan cycle allocated {in_cycle} times");
}

/// The CANopen master (issue 25): its `hear` and `step` over a bring-up,
/// driving with torque targets, an E-stop's quick stop, an EMCY fault and
/// its reset, against two emulated CiA 402 drives and, with them, the
/// torque-drive law: no allocation in either.
#[test]
fn the_canopen_master_and_the_torque_law_allocate_nothing() {
    use can_proto::canopen::emcy::code;
    use epw_cycle::cia402::{Cia402Master, MasterCommand, MasterConfig, Outbox};
    use epw_plant::cia402::stand::Stand;
    let config = MasterConfig::default();
    let mut master = Cia402Master::new(config);
    let mut stands = config.nodes.map(Stand::new);
    let mut out = Outbox::default();
    let mut law = epw_control::ClfController::new(&Params::TABLE_1, ClfConfig { observer: true, ..ClfConfig::default() });
    let mut to_master: Vec<can_proto::Frame> = Vec::with_capacity(64);
    let mut in_master = 0u64;
    let mut faulted = false;
    let mut enabled_periods = 0;
    for n in 0..10_000u64 {
        let t = n as f64 * 1e-3;
        let before = allocations();
        for f in &to_master {
            master.hear(f, t);
        }
        let m = Measurement {
            omega_rad_s: [master.links[0].omega_rad_s, master.links[1].omega_rad_s],
            current_a: [master.links[0].torque_nm / 2.89, master.links[1].torque_nm / 2.89],
            ..Measurement::default()
        };
        let reference = epw_control::WheelReference { omega_rad_s: [2.0, 1.5], domega_rad_s2: [0.0; 2] };
        let torque = law.step_torque(&ControlInput { reference, measurement: m, supply_v: None }, 1e-3, [57.8; 2]);
        let cmd = MasterCommand {
            enable: true,
            quick_stop: (6000..6500).contains(&n),
            fault_reset: (8000..8600).contains(&n),
            torque_nm: torque.torque_nm,
        };
        master.step(t, &cmd, &mut out);
        in_master += allocations() - before;
        faulted |= master.fault().is_some();
        enabled_periods += master.operation_enabled() as u32;
        to_master.clear();
        for f in out.frames() {
            for s in &mut stands {
                s.hear(f, t);
            }
        }
        if n % 100 == 0 {
            for s in &mut stands {
                s.hear(&can_proto::canopen::nmt::heartbeat(1, can_proto::NmtState::Operational), t);
            }
        }
        if n == 7000 {
            stands[1].drive.inject_fault(code::MOTOR_TEMPERATURE);
        }
        for s in &mut stands {
            s.period(t, 1e-3);
            to_master.append(&mut s.drive.outbox);
        }
    }
    assert!(faulted && master.operation_enabled() && enabled_periods > 7000, "{enabled_periods} periods enabled");
    assert_eq!(in_master, 0, "the master and the torque law allocated {in_master} times");
}

/// The scan cycle with CiA 402 drives (`[drives] protocol = "cia402"`):
/// the master's bring-up, driving the paper's ramp, an E-stop, a drive's
/// EMCY and the reset: no allocation in the cycle.
#[test]
fn the_cycle_with_cia402_drives_allocates_nothing() {
    use epw_plant::{FaultKind, PlantCommand};
    let s = Scenario::load(&std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/paper-4deg.toml")).unwrap();
    let drives = epw_cycle::cia402::DrivesConfig { protocol: epw_cycle::cia402::DriveProtocol::Cia402, ..Default::default() };
    let setup = epw_tools::sim::DaemonSetup::for_scenario(&s, ControllerKind::ClfObserver).with_drives(drives);
    let plant_cfg = epw_plant::PlantConfig { drives: epw_plant::DriveProtocol::Cia402, ..epw_plant::PlantConfig::default() };
    let mut ls = Lockstep::with_setup(&s, setup, plant_cfg).unwrap();
    let mut in_cycle = 0u64;
    let mut faulted = false;
    for n in 0..12_000u64 {
        match n {
            4000 => ls.plant.apply(PlantCommand::Fault { fault: FaultKind::EmergencyStop, duration_s: 0.5 }).unwrap(),
            7000 => ls
                .plant
                .apply(PlantCommand::Fault {
                    fault: FaultKind::DriveFault { target: epw_plant::Target::FeedbackL, error_code: 0x4310 },
                    duration_s: 0.1,
                })
                .unwrap(),
            9000 => ls.plant.apply(PlantCommand::ResetButton { duration_ms: 200.0 }).unwrap(),
            _ => {}
        }
        ls.plant.step(&mut ls.plant_bus);
        let before = allocations();
        ls.cycle.step(&mut ls.daemon_bus, n as f64 * 1e-3, ls.timing);
        in_cycle += allocations() - before;
        faulted |= ls.cycle.cia402_master().is_some_and(|m| m.fault().is_some());
    }
    assert!(faulted, "the EMCY reached the master");
    assert_eq!(in_cycle, 0, "the scan cycle with CiA 402 drives allocated {in_cycle} times");
}
