//! The emulator over an in-memory bus, driven by a scripted test node
//! instead of the daemon: drive watchdogs, Enable, encoder, every fault
//! injection as seen on the wire, and agreement with the model's lockstep
//! result.

use can_bus::{Bus, MemBus, MemHub, Received};
use can_proto::{Frame, Message, MotorFeedback, Side, VoltageCommand};
use epw_model::scenario::Motor;
use epw_model::{Ground, Params, Plant, PlantInput};
use epw_plant::{Emulator, FaultKind, PlantCommand, PlantConfig, Target};

struct Rig {
    emu: Emulator,
    plant_bus: MemBus,
    tester: MemBus,
    counter: u8,
}

impl Rig {
    fn new(cfg: PlantConfig) -> Rig {
        let hub = MemHub::new(1 << 14);
        let plant_bus = hub.endpoint();
        let tester = hub.endpoint();
        Rig { emu: Emulator::new(cfg, Params::TABLE_1, Ground::FLAT, None, vec![]), plant_bus, tester, counter: 0 }
    }

    fn command(&mut self, enable: bool, v: [f64; 2]) {
        let f = VoltageCommand { counter: self.counter, enable, release_brake: enable, voltage_v: v }.encode();
        self.counter = (self.counter + 1) % can_proto::e2e::COUNTER_VALUES;
        self.tester.try_send(&f).unwrap();
    }

    /// One period; returns the frames the emulator sent.
    fn step(&mut self) -> Vec<Frame> {
        self.emu.step(&mut self.plant_bus);
        let mut v = Vec::new();
        while let Some(Received::Frame(f)) = self.tester.try_recv().unwrap() {
            v.push(f);
        }
        v
    }

    fn feedback(frames: &[Frame], side: Side) -> Option<MotorFeedback> {
        frames.iter().filter(|f| f.id == side.feedback_def().id).find_map(|f| MotorFeedback::decode(f).ok())
    }
}

#[test]
fn drive_watchdog_trips_at_its_timeout_and_recovers_only_on_valid_enabled_commands() {
    let mut r = Rig::new(PlantConfig::default());
    for _ in 0..50 {
        r.command(true, [6.0, 6.0]);
        r.step();
    }
    assert!(r.emu.drives().iter().all(|d| d.enabled && d.voltage_v == 6.0));
    // Commands stop: 20 ms later (plus the period in which it is noticed) zero volts.
    let mut tripped_at = None;
    for n in 0..40 {
        let frames = r.step();
        if tripped_at.is_none() && r.emu.drives()[0].watchdog_tripped {
            tripped_at = Some(n);
            assert_eq!(r.emu.drives()[0].voltage_v, 0.0);
            assert!(Rig::feedback(&frames, Side::R).unwrap().flags.watchdog_tripped, "flag on the wire");
        }
    }
    let n = tripped_at.expect("tripped");
    // The last command was received in the period before the loop; the
    // watchdog trips in the period a whole timeout (20 periods) after it.
    assert_eq!(n, 19, "tripped {} ms after the period that received the last command", n + 1);
    // A corrupted command does not recover it.
    let mut bad = VoltageCommand { counter: r.counter, enable: true, release_brake: true, voltage_v: [6.0, 6.0] }.encode();
    bad.data[0] ^= 1;
    r.tester.try_send(&bad).unwrap();
    r.step();
    assert!(r.emu.drives()[0].watchdog_tripped);
    assert!(r.emu.counters().commands_rejected >= 1);
    // A valid command with Enable off does not clear the flag either.
    r.command(false, [6.0, 6.0]);
    r.step();
    assert!(r.emu.drives()[0].watchdog_tripped && r.emu.drives()[0].voltage_v == 0.0);
    // Valid commands with Enable do.
    r.command(true, [6.0, 6.0]);
    let frames = r.step();
    assert!(!r.emu.drives()[0].watchdog_tripped && r.emu.drives()[0].voltage_v == 6.0);
    r.command(true, [6.0, 6.0]);
    let _ = frames;
    assert!(!Rig::feedback(&r.step(), Side::R).unwrap().flags.watchdog_tripped);
}

#[test]
fn enable_off_gives_zero_volts_within_one_period() {
    let mut r = Rig::new(PlantConfig::default());
    for _ in 0..200 {
        r.command(true, [12.0, -12.0]);
        r.step();
    }
    r.command(false, [12.0, -12.0]);
    r.step();
    assert!(r.emu.drives().iter().all(|d| !d.enabled && d.voltage_v == 0.0));
    // Repeated counters are not applied.
    let stale = VoltageCommand {
        counter: (r.counter + can_proto::e2e::COUNTER_VALUES - 1) % can_proto::e2e::COUNTER_VALUES,
        enable: true,
        release_brake: true,
        voltage_v: [5.0, 5.0],
    }
    .encode();
    r.tester.try_send(&stale).unwrap();
    r.step();
    assert!(r.emu.drives().iter().all(|d| !d.enabled));
    assert!(r.emu.counters().commands_out_of_sequence >= 1);
}

#[test]
fn encoder_counts_quantise_the_wheel_angle_and_wrap() {
    let cfg = PlantConfig { counts_per_rev: 4096, ..PlantConfig::default() };
    let mut r = Rig::new(cfg);
    let mut last: Option<u32> = None;
    let mut unwrapped: i64 = 0;
    for _ in 0..3000 {
        r.command(true, [-20.0, 20.0]);
        let frames = r.step();
        let fb = Rig::feedback(&frames, Side::R).unwrap();
        if let Some(l) = last {
            unwrapped += fb.position_counts.wrapping_sub(l) as i32 as i64;
        }
        last = Some(fb.position_counts);
    }
    let theta = r.emu.plant().state().theta_rad[0];
    assert!(theta < -10.0, "the right wheel turned backwards: {theta}");
    // Counts = floor(θ / 2π · 4096), starting at 0, so going backwards wraps below zero.
    let expected = (theta / std::f64::consts::TAU * 4096.0).floor() as i64;
    assert_eq!(last.unwrap() as i64, expected.rem_euclid(1i64 << 32), "wrapped count");
    assert!(last.unwrap() > u32::MAX - 1_000_000, "negative angles wrap to the top of the range");
    assert!((unwrapped - expected).abs() <= 1, "{unwrapped} vs {expected}");
}

#[test]
fn scripted_voltages_give_the_models_lockstep_result() {
    let mut r = Rig::new(PlantConfig::default());
    let mut plant = Plant::new(Params::TABLE_1, Ground::FLAT, 4);
    let script = |n: usize| -> [f64; 2] {
        let t = n as f64 * 1e-3;
        [10.0 * (t * 0.7).sin() + 8.0, 12.0 * (t * 1.1).cos()]
    };
    let mut worst = 0.0f64;
    // The command sent before step n is applied during step n.
    for n in 0..5000 {
        let u = script(n);
        r.command(true, u);
        let row = r.emu.step(&mut r.plant_bus);
        while r.tester.try_recv().unwrap().is_some() {}
        let before = plant.state();
        plant.step(
            PlantInput { voltage_v: [(u[0] * 1000.0).round() / 1000.0, (u[1] * 1000.0).round() / 1000.0], disturbance_nm: [0.0; 2] },
            1e-3,
        );
        for w in 0..2 {
            worst = worst.max((row.omega_rad_s[w] - before.omega_rad_s[w]).abs());
        }
    }
    assert!(worst < 1e-9, "emulator and model differ by {worst} rad/s");
}

#[test]
fn every_fault_injection_does_what_it_says_on_the_wire() {
    let run = |fault: FaultKind| -> (Vec<Vec<Frame>>, Rig) {
        let mut r = Rig::new(PlantConfig::default());
        for _ in 0..20 {
            r.command(true, [1.0, 1.0]);
            r.step();
        }
        r.emu.apply(PlantCommand::Fault { fault, duration_s: 0.1 }).unwrap();
        let v: Vec<Vec<Frame>> = (0..100)
            .map(|_| {
                r.command(true, [1.0, 1.0]);
                r.step()
            })
            .collect();
        (v, r)
    };
    let all = |v: &[Vec<Frame>]| v.iter().flatten().copied().collect::<Vec<Frame>>();
    // Drop feedback (one side).
    let (v, _) = run(FaultKind::DropFeedback { target: Target::FeedbackL });
    let f = all(&v);
    assert!(f.iter().all(|x| x.id != 0x041) && f.iter().filter(|x| x.id == 0x040).count() == 100);
    // Stop joystick.
    let (v, _) = run(FaultKind::StopJoystick);
    assert!(all(&v).iter().all(|x| x.id != 0x030));
    // Corrupt CRCs.
    let (v, _) = run(FaultKind::CorruptCrc { target: Target::Feedback });
    assert!(
        all(&v)
            .iter()
            .filter(|x| x.id == 0x040 || x.id == 0x041)
            .all(|x| matches!(Message::decode(x), Err(can_proto::DecodeError::CrcMismatch { .. })))
    );
    // Repeat counters.
    let (v, _) = run(FaultKind::RepeatCounter { target: Target::FeedbackR });
    let c: Vec<u8> = all(&v).iter().filter(|x| x.id == 0x040).map(|x| MotorFeedback::decode(x).unwrap().counter).collect();
    assert!(c.windows(2).all(|w| w[0] == w[1]));
    // Skip counters.
    let (v, _) = run(FaultKind::SkipCounter { target: Target::FeedbackR, skip: 3 });
    let c: Vec<u8> = all(&v).iter().filter(|x| x.id == 0x040).map(|x| MotorFeedback::decode(x).unwrap().counter).collect();
    assert!(c.windows(2).all(|w| w[1] == (w[0] + 4) % can_proto::e2e::COUNTER_VALUES));
    // Wrong lengths.
    let (v, _) = run(FaultKind::WrongLength { target: Target::Inclinometer });
    assert!(all(&v).iter().filter(|x| x.id == 0x050).all(|x| x.len == 5));
    // Stop heartbeats.
    let (v, _) = run(FaultKind::StopHeartbeats);
    assert!(all(&v).iter().all(|x| x.id < 0x700));
    // Flood at 5 kHz: 500 frames in 100 ms.
    let (v, _) = run(FaultKind::Flood { rate_hz: 5000.0 });
    let n = all(&v).iter().filter(|x| x.id == 0x555).count();
    assert!((499..=501).contains(&n), "{n}");
    // Hold a drive in over-current.
    let (v, _) = run(FaultKind::OverCurrent { target: Target::FeedbackL });
    assert!(all(&v).iter().filter(|x| x.id == 0x041).all(|x| {
        let m = MotorFeedback::decode(x).unwrap();
        m.flags.over_current && m.current_a > 30.0
    }));
    // Emergency stop: every 20 ms.
    let (v, _) = run(FaultKind::EmergencyStop);
    assert_eq!(all(&v).iter().filter(|x| x.id == 0x010).count(), 5);
    // And a fault ends when its time is up.
    let (_, mut r) = run(FaultKind::StopJoystick);
    let later: Vec<Frame> = (0..20).flat_map(|_| r.step()).collect();
    assert!(later.iter().any(|x| x.id == 0x030));
}

#[test]
fn bad_commands_and_configs_are_refused() {
    let mut r = Rig::new(PlantConfig::default());
    assert!(r.emu.apply(PlantCommand::Joystick { x: 2.0, y: 0.0 }).is_err());
    assert!(r.emu.apply(PlantCommand::Slope { deg: 95.0, uphill_direction_deg: 0.0 }).is_err());
    // A motor other than R or L is refused where the command is read.
    let e = serde_json::from_str::<PlantCommand>("{\"cmd\":\"disturb\",\"motor\":\"X\",\"torque_nm\":1.0,\"duration_s\":1.0}").unwrap_err();
    assert!(e.to_string().contains("unknown variant"), "{e}");
    let ok: PlantCommand = serde_json::from_str("{\"cmd\":\"disturb\",\"motor\":\"l\",\"torque_nm\":1.0,\"duration_s\":1.0}").unwrap();
    assert!(matches!(ok, PlantCommand::Disturb { motor: Motor::L, .. }));
    let e = r.emu.apply(PlantCommand::Disturb { motor: Motor::R, torque_nm: 1.0, duration_s: 1.0, start_s: Some(-1.0) }).unwrap_err();
    assert!(e.contains("now or later"), "{e}");
    r.emu.apply(PlantCommand::Disturb { motor: Motor::R, torque_nm: 1.0, duration_s: 1.0, start_s: Some(5.0) }).unwrap();
    assert!(r.emu.apply(PlantCommand::Fault { fault: FaultKind::Flood { rate_hz: f64::NAN }, duration_s: 1.0 }).is_err());
    assert!(serde_json::from_str::<PlantCommand>("{\"cmd\":\"joystick\",\"x\":\"up\",\"y\":0}").is_err());
    r.emu.apply(PlantCommand::Slope { deg: 4.0, uphill_direction_deg: 0.0 }).unwrap();
    assert!((r.emu.status().slope_deg - 4.0).abs() < 1e-9);
    let shipped = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/plant.toml")).unwrap();
    assert_eq!(PlantConfig::parse(&shipped).unwrap(), PlantConfig::default(), "config/plant.toml shows the defaults");
}

/// `drives = "cia402"`: the drive boards are CiA 402 drives. They boot
/// (their boot-ups first), take no VoltageCommand, send no MotorFeedback,
/// DriveSupply or emulator-made heartbeat, answer SDO, move the wheel by
/// their current loop once enabled, and the feedback faults silence them.
#[test]
fn cia402_drives_speak_canopen_and_nothing_of_the_native_contract() {
    use can_proto::canopen::{NmtCommand, SdoRequest, SdoResponse, cob, nmt};
    let mut rig = Rig::new(PlantConfig { drives: epw_plant::DriveProtocol::Cia402, ..PlantConfig::default() });
    let first = rig.step();
    assert!(
        first.contains(&nmt::heartbeat(2, can_proto::NmtState::BootUp)) && first.contains(&nmt::heartbeat(3, can_proto::NmtState::BootUp))
    );
    // A native command moves nothing and is counted as ignored.
    let ignored = rig.emu.counters().ignored;
    for _ in 0..50 {
        rig.command(true, [12.0, 12.0]);
        let sent = rig.step();
        for f in &sent {
            assert!(f.id != can_proto::defs::MOTOR_FEEDBACK_R.id && f.id != can_proto::defs::DRIVE_SUPPLY_R.id, "native frame {f:?}");
            assert!(f.id != 0x702 || f.len == 1, "heartbeats are the drives' own");
        }
    }
    assert!(rig.emu.counters().ignored >= ignored + 50);
    assert_eq!(rig.emu.plant().output().state.omega_rad_s, [0.0; 2]);
    assert_eq!(rig.emu.counters().watchdog_trips, 0, "no native watchdog");
    // SDO, NMT, the 402 walk and a torque target: the right wheel turns.
    rig.tester.try_send(&SdoRequest::write(0x6060, 0, 10, 1).encode(2)).unwrap();
    let answer = rig.step().into_iter().find(|f| f.id == cob::SDO_TX + 2).map(|f| SdoResponse::decode(&f));
    assert_eq!(answer, Some(Ok(SdoResponse::Downloaded { index: 0x6060, sub: 0 })));
    rig.tester.try_send(&NmtCommand::Start.encode(2)).unwrap();
    for cw in [0x06u16, 0x07, 0x0F] {
        rig.tester.try_send(&Frame::new(cob::rpdo(2, 2), &cw.to_le_bytes()).unwrap()).unwrap();
        rig.tester.try_send(&nmt::sync()).unwrap();
        rig.step();
    }
    assert!(rig.emu.cia402_drives().unwrap()[0].torque_on());
    let mut tpdo1 = 0;
    for _ in 0..200 {
        rig.tester.try_send(&Frame::new(cob::rpdo(1, 2), &100i16.to_le_bytes()).unwrap()).unwrap();
        rig.tester.try_send(&nmt::sync()).unwrap();
        tpdo1 += rig.step().iter().filter(|f| f.id == cob::tpdo(1, 2)).count();
    }
    assert_eq!(tpdo1, 200, "TPDO1 every SYNC");
    let w = rig.emu.plant().output().state.omega_rad_s;
    assert!(w[0] > 0.1 && w[1].abs() < 1e-3, "the right wheel driven by its drive, the left held: {w:?}");
    assert!(!rig.emu.drives()[0].brake_applied && rig.emu.drives()[1].brake_applied, "brakes follow the bridges");
    // Dropped feedback silences the right drive.
    rig.emu.apply(PlantCommand::Fault { fault: FaultKind::DropFeedback { target: Target::FeedbackR }, duration_s: 1.0 }).unwrap();
    for _ in 0..50 {
        rig.tester.try_send(&nmt::sync()).unwrap();
        assert!(rig.step().iter().all(|f| f.id & 0x7F != 2), "the right drive is silent");
    }
}
