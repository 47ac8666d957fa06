//! The CANopen master against two emulated CiA 402 drives (epw-plant's, on
//! wheels on stands), in lockstep at 1 kHz: a frame the master sends is
//! heard by the drives in the same period, what they send reaches the
//! master at the start of the next (one period of bus and scheduling).

use can_proto::Frame;
use can_proto::canopen::ds402::State402;
use can_proto::canopen::emcy::code;
use can_proto::canopen::{cob, nmt};
use epw_cycle::cia402::startup::Transfer;
use epw_cycle::cia402::{Cia402Master, DriveFault, MasterCommand, MasterConfig, Outbox, Phase};
use epw_plant::cia402::stand::Stand;

const DT: f64 = 1e-3;

struct Rig {
    master: Cia402Master,
    stands: [Stand; 2],
    t: f64,
    periods: u64,
    to_master: Vec<Frame>,
    out: Outbox,
    /// Drop the drives' heartbeats (a cut wire's stand-in for one service).
    mute_heartbeats: [bool; 2],
    /// Drop everything from the drive (it never answers).
    mute: [bool; 2],
    sent: Vec<(f64, Frame)>,
}

impl Rig {
    fn new(config: MasterConfig) -> Rig {
        let stands = config.nodes.map(Stand::new);
        Rig {
            master: Cia402Master::new(config),
            stands,
            t: 0.0,
            periods: 0,
            to_master: Vec::new(),
            out: Outbox::default(),
            mute_heartbeats: [false; 2],
            mute: [false; 2],
            sent: Vec::new(),
        }
    }

    fn period(&mut self, cmd: &MasterCommand) {
        for f in std::mem::take(&mut self.to_master) {
            self.master.hear(&f, self.t);
        }
        self.master.step(self.t, cmd, &mut self.out);
        let mut frames: Vec<Frame> = self.out.frames().to_vec();
        // The cycle's own Heartbeat_EPWD, every 100 ms: the drives consume it.
        if self.periods.is_multiple_of(100) {
            frames.push(nmt::heartbeat(1, can_proto::NmtState::Operational));
        }
        for f in &frames {
            self.sent.push((self.t, *f));
            for s in &mut self.stands {
                s.hear(f, self.t);
            }
        }
        for (k, s) in self.stands.iter_mut().enumerate() {
            s.period(self.t, DT);
            for f in s.drive.outbox.drain(..) {
                let heartbeat = f.id & 0x780 == 0x700;
                let dropped = self.mute[k] || (heartbeat && self.mute_heartbeats[k]);
                if !dropped {
                    self.to_master.push(f);
                }
            }
        }
        self.t += DT;
        self.periods += 1;
    }

    fn run_until(&mut self, cmd: &MasterCommand, limit_s: f64, mut done: impl FnMut(&Rig) -> bool) -> Option<f64> {
        let start = self.t;
        while self.t - start < limit_s {
            self.period(cmd);
            if done(self) {
                return Some(self.t - start);
            }
        }
        None
    }
}

const DRIVE: MasterCommand = MasterCommand { enable: true, quick_stop: false, fault_reset: false, torque_nm: [0.0; 2] };

fn enabled_rig() -> (Rig, f64) {
    let mut rig = Rig::new(MasterConfig::default());
    let t = rig.run_until(&DRIVE, 2.0, |r| r.master.operation_enabled()).expect("Operation enabled");
    (rig, t)
}

#[test]
fn both_drives_reach_operation_enabled_within_half_a_second_configured_as_the_table_says() {
    let (rig, t) = enabled_rig();
    eprintln!("Operation enabled {:.0} ms after start", t * 1e3);
    assert!(t < 0.5, "{t} s");
    for (k, s) in rig.stands.iter().enumerate() {
        assert_eq!(s.drive.state, State402::OperationEnabled);
        assert_eq!(s.drive.nmt, can_proto::NmtState::Operational);
        // Every start-up write's last value is in the drive's dictionary.
        let mut last = std::collections::BTreeMap::new();
        for t in rig.master.startup(k) {
            if let Transfer::Write { index, sub, value, .. } = *t {
                last.insert((index, sub), value);
            }
        }
        assert!(last.len() > 20);
        for ((index, sub), value) in last {
            assert_eq!(s.drive.dict.get(index, sub), value, "node {} {index:#06x}:{sub}", s.drive.node);
        }
        let l = &rig.master.links[k];
        assert_eq!(l.phase, Phase::Running);
        assert_eq!((l.rated_current_a, l.rated_torque_nm), (20.0, 57.8), "read at start-up");
        assert_eq!(l.fault, None);
        assert_eq!(l.rejected, 0);
    }
    assert_eq!(rig.out.dropped, 0);
}

#[test]
fn the_drives_make_the_torque_asked_and_the_master_reads_back_what_they_sensed() {
    let (mut rig, _) = enabled_rig();
    // 100 ms: the wheels spin up, back-EMF still inside the 24 V bridge.
    let cmd = MasterCommand { torque_nm: [11.56, -5.78], ..DRIVE };
    for _ in 0..100 {
        rig.period(&cmd);
    }
    for k in 0..2 {
        let s = &rig.stands[k];
        let want_a = cmd.torque_nm[k] / 2.89;
        assert!((s.current_a - want_a).abs() < 0.02, "node {}: {} A for {want_a} A", s.drive.node, s.current_a);
        let l = &rig.master.links[k];
        // TPDO1 every period: the speed the drive sensed one period ago
        // (the wheels accelerate at up to 35 rad/s²: 0.035 rad/s a period).
        assert!((l.omega_rad_s - s.sensed.omega_rad_s).abs() < 0.05, "ω {} vs {}", l.omega_rad_s, s.sensed.omega_rad_s);
        assert!((l.current_a - want_a).abs() < 0.05, "current {} A", l.current_a);
        assert!((l.torque_nm - cmd.torque_nm[k]).abs() < 0.1, "torque {} N·m", l.torque_nm);
        assert!((l.supply_v - 24.0).abs() < 1e-9);
        assert!((l.position_rad - s.sensed.position_rad).abs() < 0.1, "position {} vs {}", l.position_rad, s.sensed.position_rad);
        assert_eq!(l.state(), Some(State402::OperationEnabled));
    }
    assert!(rig.stands[0].omega_rad_s > 1.0 && rig.stands[1].omega_rad_s < -0.5);
    // The limit: 1000 ‰ of rated torque, whatever the law asks.
    rig.period(&MasterCommand { torque_nm: [1e6, f64::NAN], ..DRIVE });
    let rpdo1 = |node| rig.out.frames().iter().find(|f| f.id == cob::rpdo(1, node)).map(|f| i16::from_le_bytes([f.data[0], f.data[1]]));
    assert_eq!(rpdo1(2), Some(1000));
    assert_eq!(rpdo1(3), Some(0), "a non-finite torque is no torque");
}

#[test]
fn an_e_stop_puts_quick_stop_on_the_bus_in_the_same_period_and_the_wheels_stop() {
    let (mut rig, _) = enabled_rig();
    let cmd = MasterCommand { torque_nm: [8.0, 8.0], ..DRIVE };
    for _ in 0..300 {
        rig.period(&cmd);
    }
    let estop = MasterCommand { quick_stop: true, ..cmd };
    rig.period(&estop);
    for node in [2u8, 3] {
        let cw = rig.out.frames().iter().find(|f| f.id == cob::rpdo(2, node)).map(|f| u16::from_le_bytes([f.data[0], f.data[1]]));
        assert_eq!(cw, Some(0x0002), "node {node}: quick stop in the period of the E-stop");
        let tq = rig.out.frames().iter().find(|f| f.id == cob::rpdo(1, node)).map(|f| i16::from_le_bytes([f.data[0], f.data[1]]));
        assert_eq!(tq, Some(0), "and no torque target");
    }
    assert!(rig.stands.iter().all(|s| s.drive.state == State402::QuickStopActive));
    let t = rig.run_until(&estop, 2.0, |r| r.stands.iter().all(|s| s.drive.state == State402::SwitchOnDisabled)).expect("stopped");
    eprintln!("quick stop: both wheels at rest after {:.0} ms", t * 1e3);
    assert!(rig.stands.iter().all(|s| s.omega_rad_s.abs() < 0.05));
    assert_eq!(rig.master.fault(), None, "an E-stop is not a drive fault");
    // Released, the master walks them back.
    assert!(rig.run_until(&DRIVE, 0.5, |r| r.master.operation_enabled()).is_some());
}

#[test]
fn a_lost_heartbeat_disables_both_drives_within_the_consumer_time_and_three_periods() {
    let (mut rig, _) = enabled_rig();
    let cmd = MasterCommand { torque_nm: [5.0, 5.0], ..DRIVE };
    for _ in 0..100 {
        rig.period(&cmd);
    }
    let last_heartbeat = rig.master.links[1].heartbeat_s.unwrap();
    rig.mute_heartbeats[1] = true;
    let consumer_s = rig.master.config().heartbeat_consumer_ms as f64 * 1e-3;
    rig.run_until(&cmd, 1.0, |r| r.master.fault().is_some()).expect("a fault");
    assert_eq!(rig.master.fault(), Some((1, DriveFault::HeartbeatLost)));
    // The disabling frames: the left drive's voltage off, the right's quick stop.
    let t_fault = rig.t - DT;
    let cw_at = |r: &Rig, node: u8, want: u16| {
        r.sent
            .iter()
            .find(|(t, f)| *t >= t_fault && f.id == cob::rpdo(2, node) && u16::from_le_bytes([f.data[0], f.data[1]]) == want)
            .map(|(t, _)| *t)
    };
    let off = cw_at(&rig, 3, 0x0000).expect("disable voltage to the silent drive");
    let qs = cw_at(&rig, 2, 0x0002).expect("quick stop to the other");
    let after = off.max(qs) - last_heartbeat;
    eprintln!(
        "heartbeat lost: both drives commanded off {:.0} ms after the last heartbeat (consumer {:.0} ms)",
        after * 1e3,
        consumer_s * 1e3
    );
    assert!(after <= consumer_s + 3.0 * DT + 1e-9, "{after} s");
    rig.period(&cmd);
    assert!(!rig.stands[1].drive.torque_on() && rig.stands[0].drive.state == State402::QuickStopActive);
}

#[test]
fn an_emcy_or_a_drive_fault_is_a_fault_and_a_fault_reset_brings_the_drives_back() {
    let (mut rig, _) = enabled_rig();
    let cmd = MasterCommand { torque_nm: [5.0, 5.0], ..DRIVE };
    for _ in 0..100 {
        rig.period(&cmd);
    }
    rig.stands[0].drive.inject_fault(code::OVER_CURRENT);
    rig.run_until(&cmd, 0.1, |r| r.master.fault().is_some()).expect("a fault");
    assert_eq!(rig.master.fault(), Some((0, DriveFault::Emcy(code::OVER_CURRENT))), "the EMCY names the cause");
    for _ in 0..5 {
        rig.period(&cmd);
    }
    assert!(!rig.stands[0].drive.torque_on());
    assert_eq!(rig.stands[1].drive.state, State402::QuickStopActive, "the other wheel stops too");
    let reset = MasterCommand { fault_reset: true, ..DRIVE };
    let t = rig.run_until(&reset, 1.0, |r| r.master.operation_enabled()).expect("back to Operation enabled");
    eprintln!("fault reset: Operation enabled again after {:.0} ms", t * 1e3);
    assert_eq!(rig.master.fault(), None);
    assert_eq!(rig.stands[0].drive.dict.get(0x603F, 0), 0, "the drive's error code cleared");
    // A drive that leaves NMT Operational (here by an NMT stop from
    // elsewhere on the bus) is a fault too.
    for s in &mut rig.stands {
        s.hear(&can_proto::canopen::NmtCommand::Stop.encode(3), rig.t);
    }
    rig.run_until(&DRIVE, 0.2, |r| r.master.fault().is_some()).expect("a fault");
    let (k, f) = rig.master.fault().unwrap();
    assert_eq!(k, 1);
    assert!(
        matches!(f, DriveFault::NmtLeftOperational(_) | DriveFault::Emcy(code::COMMUNICATION) | DriveFault::LeftOperationEnabled(_)),
        "{f:?}"
    );
    // One period of fault reset restarts it: its communication reset, its
    // boot-up, its start-up again, and both drives drive.
    for _ in 0..100 {
        rig.period(&DRIVE);
    }
    let sent_before = rig.sent.len();
    rig.period(&reset);
    assert_eq!(rig.master.fault(), None);
    let t = rig.run_until(&DRIVE, 1.0, |r| r.master.operation_enabled()).expect("restarted to Operation enabled");
    let again: Vec<&Frame> = rig.sent[sent_before..].iter().map(|(_, f)| f).collect();
    assert!(again.contains(&&can_proto::canopen::NmtCommand::ResetCommunication.encode(3)), "node 3's communication reset");
    assert!(again.contains(&&can_proto::canopen::NmtCommand::Start.encode(3)), "node 3 started again");
    assert!(!again.contains(&&can_proto::canopen::NmtCommand::ResetCommunication.encode(2)), "node 2 left alone");
    eprintln!("NMT stop from elsewhere: {f:?}; a reset restarted the drive, Operation enabled {:.0} ms later", t * 1e3);
}

#[test]
fn a_refused_or_unanswered_start_up_names_the_object() {
    // A drive that refuses a write: max torque past its HighLimit.
    let mut rig = Rig::new(MasterConfig { max_torque_per_mille: 5000, ..MasterConfig::default() });
    rig.run_until(&DRIVE, 1.0, |r| r.master.fault().is_some()).expect("a fault");
    assert_eq!(rig.master.fault(), Some((0, DriveFault::SdoAbort { index: 0x6072, sub: 0, code: 0x0609_0031 })));
    for _ in 0..100 {
        rig.period(&MasterCommand { fault_reset: true, ..DRIVE });
    }
    assert!(!rig.stands.iter().any(|s| s.drive.torque_on()), "never enabled");
    // A drive that boots and then never answers.
    let mut rig = Rig::new(MasterConfig::default());
    rig.period(&DRIVE);
    rig.period(&DRIVE);
    rig.period(&DRIVE);
    rig.mute[1] = true;
    rig.run_until(&DRIVE, 1.0, |r| r.master.fault().is_some()).expect("a fault");
    assert!(
        matches!(rig.master.fault(), Some((1, DriveFault::SdoTimeout { .. }) | (1, DriveFault::HeartbeatLost))),
        "{:?}",
        rig.master.fault()
    );
}

#[test]
fn random_frames_are_counted_never_a_panic() {
    let (mut rig, _) = enabled_rig();
    let mut x: u64 = 0x2545_F491_4F6C_DD1D;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    for k in 0..20_000 {
        let r = next();
        let node = [2u16, 3][(r >> 20) as usize & 1];
        let base = [0x080u16, 0x180, 0x280, 0x380, 0x580, 0x700][(r >> 24) as usize % 6];
        let len = (r >> 32) as usize % 9;
        let f = Frame::new(base + node, &next().to_le_bytes()[..len]).unwrap();
        rig.master.hear(&f, rig.t);
        if k % 50 == 0 {
            rig.period(&DRIVE);
        }
    }
    let rejected: u32 = rig.master.links.iter().map(|l| l.rejected).sum();
    assert!(rejected > 1000, "{rejected}");
    assert!(rig.master.fault().is_some(), "garbage from a drive's identifiers stops it");
}
