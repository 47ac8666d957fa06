//! The emulated CiA 402 drive on a wheel: its current loop, state machine,
//! PDO cadence, faults with their EMCY, remapping, and bad frames. The
//! wheel is Table 1's gearmotor on a stand (J, B, no load), its armature
//! integrated exactly over each period at the voltage the drive sets.

use super::dictionary::{RATED_CURRENT_MA, RATED_TORQUE_MNM};
use super::drive::*;
use can_proto::Frame;
use can_proto::canopen::ds402::*;
use can_proto::canopen::emcy::{Emcy, code};
use can_proto::canopen::nmt::{self, NmtState};
use can_proto::canopen::sdo::{SdoAbort, SdoRequest, SdoResponse};
use can_proto::canopen::{NmtCommand, cob};

const DT: f64 = 1e-3;
const NODE: u8 = 2;
const J: f64 = 0.31;
const B: f64 = 0.48;
const MOTOR: Motor = Motor { ra_ohm: 2.2, la_h: 1.67e-3, k_nm_per_a: 2.89 };

/// One drive on a wheel on a stand, and everything it sent.
struct Bench {
    d: Cia402Drive,
    t: f64,
    i_a: f64,
    omega_rad_s: f64,
    pos_rad: f64,
    supply_v: f64,
    /// Forced current reading (a stand-in for a shorted winding).
    sensed_current_a: Option<f64>,
    sent: Vec<Frame>,
}

impl Bench {
    fn new() -> Bench {
        let mut b = Bench {
            d: Cia402Drive::new(NODE, MOTOR),
            t: 0.0,
            i_a: 0.0,
            omega_rad_s: 0.0,
            pos_rad: 0.0,
            supply_v: 24.0,
            sensed_current_a: None,
            sent: Vec::new(),
        };
        b.period(false);
        b
    }

    fn hear(&mut self, f: Frame) {
        self.d.hear(&f, self.t);
        self.sent.append(&mut self.d.outbox);
    }

    /// One period: an optional SYNC first, then the drive's step and the
    /// wheel over the period at the voltage it set.
    fn period(&mut self, sync: bool) -> f64 {
        if sync {
            self.hear(nmt::sync());
        }
        let sensed = Sensed {
            omega_rad_s: self.omega_rad_s,
            current_a: self.sensed_current_a.unwrap_or(self.i_a),
            position_rad: self.pos_rad,
            supply_v: self.supply_v,
        };
        let u = self.d.step(self.t, DT, sensed);
        self.sent.append(&mut self.d.outbox);
        let a = (-MOTOR.ra_ohm * DT / MOTOR.la_h).exp();
        let i_end = a * self.i_a + (1.0 - a) * (u - MOTOR.k_nm_per_a * self.omega_rad_s) / MOTOR.ra_ohm;
        let i_mean = 0.5 * (self.i_a + i_end);
        self.i_a = i_end;
        self.omega_rad_s += DT * (MOTOR.k_nm_per_a * i_mean - B * self.omega_rad_s) / J;
        self.pos_rad += DT * self.omega_rad_s;
        self.t += DT;
        u
    }

    fn sdo(&mut self, req: SdoRequest) -> SdoResponse {
        self.sent.clear();
        self.hear(req.encode(NODE));
        let answers: Vec<_> = self.sent.iter().filter(|f| f.id == cob::SDO_TX + NODE as u16).collect();
        assert_eq!(answers.len(), 1, "one answer to {req:?}: {:?}", self.sent);
        SdoResponse::decode(answers[0]).expect("an SDO answer")
    }

    fn write(&mut self, index: u16, sub: u8, value: u32, len: u8) -> SdoResponse {
        self.sdo(SdoRequest::write(index, sub, value, len))
    }

    fn controlword(&mut self, cw: u16) {
        self.hear(Frame::new(cob::rpdo(2, NODE), &cw.to_le_bytes()).unwrap());
    }

    fn torque_per_mille(&mut self, tq: i16) {
        self.hear(Frame::new(cob::rpdo(1, NODE), &tq.to_le_bytes()).unwrap());
    }

    /// NMT start, mode 10, and the controlword walk to Operation enabled.
    fn enable(&mut self) {
        self.hear(NmtCommand::Start.encode(NODE));
        assert_eq!(self.write(MODES_OF_OPERATION, 0, 10, 1), SdoResponse::Downloaded { index: MODES_OF_OPERATION, sub: 0 });
        for cw in [0x06, 0x07, 0x0F] {
            self.controlword(cw);
            self.period(true);
        }
        assert_eq!(self.d.state, State402::OperationEnabled);
    }

    fn emcys(&self) -> Vec<u16> {
        self.sent.iter().filter(|f| f.id == cob::EMCY + NODE as u16).map(|f| Emcy::decode(f).expect("an EMCY").error_code).collect()
    }

    fn count(&self, id: u16) -> usize {
        self.sent.iter().filter(|f| f.id == id).count()
    }
}

fn statusword(b: &Bench) -> Statusword {
    Statusword(b.d.dict.get(STATUSWORD, 0) as u16)
}

#[test]
fn it_boots_into_pre_operational_and_walks_to_operation_enabled_one_step_per_command() {
    let mut b = Bench::new();
    assert_eq!(b.sent, vec![nmt::heartbeat(NODE, NmtState::BootUp)], "the boot-up message first");
    assert_eq!(b.d.nmt, NmtState::PreOperational);
    assert_eq!(statusword(&b).state(), Some(State402::SwitchOnDisabled));
    // Enable before Shutdown is not a transition from Switch on disabled.
    b.write(CONTROLWORD, 0, 0x0F, 2);
    assert_eq!(b.d.state, State402::SwitchOnDisabled);
    b.hear(NmtCommand::Start.encode(0));
    assert_eq!(b.d.nmt, NmtState::Operational);
    b.write(MODES_OF_OPERATION, 0, 10, 1);
    assert_eq!(b.d.dict.get_i32(MODES_DISPLAY, 0), 10);
    for (cw, want) in [(0x06, State402::ReadyToSwitchOn), (0x07, State402::SwitchedOn), (0x0F, State402::OperationEnabled)] {
        b.controlword(cw);
        b.period(true);
        assert_eq!(statusword(&b).state(), Some(want), "after {cw:#06x}");
    }
    assert!(b.d.torque_on());
    assert_ne!(statusword(&b).0 & Statusword::VOLTAGE_ENABLED, 0);
    // Velocity mode (9) and every other mode are refused: this drive is
    // the torque drive the law is written for.
    assert_eq!(b.write(MODES_OF_OPERATION, 0, 9, 1), SdoResponse::Abort { index: MODES_OF_OPERATION, sub: 0, code: SdoAbort::BAD_VALUE });
    assert_eq!(b.d.dict.get_i32(MODES_DISPLAY, 0), 10);
}

#[test]
fn the_current_loop_reaches_its_demand_within_a_period_unless_the_bridge_saturates() {
    let mut b = Bench::new();
    b.enable();
    // 200 ‰ of 57.8 N·m at 2.89 N·m/A: 4 A, inside the bridge's 24 V.
    b.torque_per_mille(200);
    let before = b.d.dict.get_i32(TARGET_TORQUE, 0);
    assert_eq!(before, 0, "a synchronous RPDO waits for the SYNC");
    b.period(true);
    let want_a = 0.2 * RATED_TORQUE_MNM as f64 * 1e-3 / MOTOR.k_nm_per_a;
    assert!((b.i_a - want_a).abs() < 1e-9, "current {} A, demand {want_a} A", b.i_a);
    // It holds the demand as the wheel speeds up (back-EMF compensated),
    // until back-EMF and R·i together pass the supply (near 5 rad/s).
    for _ in 0..50 {
        b.period(true);
    }
    assert!(b.omega_rad_s > 1.0);
    assert!((b.i_a - want_a).abs() < 1e-9, "current {} A after 50 ms", b.i_a);
    // Full torque (20 A) needs 44 V across the armature alone: the bridge
    // saturates at the 24 V supply and the current stays below the stall
    // current, 24 V / 2.2 Ω.
    let mut b = Bench::new();
    b.enable();
    b.torque_per_mille(1000);
    for _ in 0..20 {
        assert_eq!(b.period(true), 24.0);
    }
    assert!(b.i_a < 24.0 / MOTOR.ra_ohm && b.i_a > 8.0, "current {} A", b.i_a);
    // Max torque (0x6072) limits the demand.
    b.write(MAX_TORQUE, 0, 100, 2);
    for _ in 0..5 {
        b.period(true);
    }
    assert!((b.i_a - 2.0).abs() < 1e-6, "limited to 100 ‰: {} A", b.i_a);
}

#[test]
fn tpdos_follow_the_sync_by_their_transmission_types_and_only_when_operational() {
    let mut b = Bench::new();
    for _ in 0..20 {
        b.period(true);
    }
    assert_eq!(b.count(cob::tpdo(1, NODE)), 0, "no TPDO in pre-operational");
    b.hear(NmtCommand::Start.encode(NODE));
    b.omega_rad_s = 1.234;
    b.sent.clear();
    let mut sensed_rad_s = 0.0;
    for _ in 0..20 {
        sensed_rad_s = b.omega_rad_s;
        b.period(true);
    }
    for _ in 0..5 {
        b.period(false);
    }
    assert_eq!(b.count(cob::tpdo(1, NODE)), 20, "TPDO1 every SYNC");
    assert_eq!(b.count(cob::tpdo(2, NODE)), 2, "TPDO2 every 10th");
    assert_eq!(b.count(cob::tpdo(3, NODE)), 2, "TPDO3 every 10th");
    let t1 = b.sent.iter().rev().find(|f| f.id == cob::tpdo(1, NODE)).unwrap();
    assert_eq!(t1.len, 6);
    assert_eq!(u16::from_le_bytes([t1.data[0], t1.data[1]]) & 0x4F, 0x40, "Switch on disabled");
    let v = i32::from_le_bytes([t1.data[2], t1.data[3], t1.data[4], t1.data[5]]);
    assert_eq!(v, (sensed_rad_s * 1000.0).round() as i32, "velocity in mrad/s");
    let t3 = b.sent.iter().rev().find(|f| f.id == cob::tpdo(3, NODE)).unwrap();
    assert_eq!(u32::from_le_bytes([t3.data[0], t3.data[1], t3.data[2], t3.data[3]]), 24_000, "DC link in mV");
}

#[test]
fn quick_stop_brakes_the_wheel_to_rest_and_ends_in_switch_on_disabled() {
    use super::dictionary::TORQUE_FOLLOWING_WINDOW;
    let mut b = Bench::new();
    // On a stand 300 ‰ spins the wheel toward 36 rad/s, past what 24 V can
    // make: the following error's watch off, as on a bench.
    b.write(TORQUE_FOLLOWING_WINDOW, 0, 0, 2);
    b.enable();
    b.torque_per_mille(300);
    for _ in 0..500 {
        b.period(true);
    }
    let spinning = b.omega_rad_s;
    assert!(spinning > 3.0, "{spinning} rad/s");
    b.controlword(0x0002);
    assert_eq!(b.d.state, State402::QuickStopActive);
    let u = b.period(true);
    assert!(b.i_a < 0.0 && u < 24.0, "braking: {} A at {u} V", b.i_a);
    let mut steps = 0;
    while b.d.state == State402::QuickStopActive && steps < 5000 {
        b.period(true);
        steps += 1;
    }
    assert_eq!(b.d.state, State402::SwitchOnDisabled, "after {steps} periods at {} rad/s", b.omega_rad_s);
    assert!(b.omega_rad_s.abs() < QUICK_STOP_STOPPED_RAD_S);
    assert!(steps < 1000, "{steps} ms to stop from {spinning} rad/s");
    assert_eq!(b.period(true), 0.0, "no voltage once disabled");
}

/// Each of the drive's own faults: the state, the EMCY, the error code,
/// the bridge off, and a fault reset that clears it.
fn assert_faulted_and_reset(b: &mut Bench, want: u16) {
    assert_eq!(b.d.state, State402::Fault, "fault {want:#06x}");
    assert_eq!(statusword(b).state(), Some(State402::Fault));
    assert!(b.emcys().contains(&want), "EMCY {want:#06x} in {:04x?}", b.emcys());
    assert_eq!(b.d.dict.get(ERROR_CODE, 0), want as u32);
    assert_ne!(b.d.dict.get(0x1001, 0), 0, "error register set");
    assert_eq!(b.period(true), 0.0, "bridge off in Fault");
    b.sent.clear();
    // By SDO: an RPDO is not heard outside Operational.
    b.write(CONTROLWORD, 0, 0x0000, 2);
    b.write(CONTROLWORD, 0, 0x0080, 2);
    assert_eq!(b.d.state, State402::SwitchOnDisabled, "fault reset from {want:#06x}");
    assert_eq!(b.emcys(), vec![code::NO_ERROR], "the reset's EMCY");
    b.hear(NmtCommand::Start.encode(NODE));
    assert_eq!(b.d.dict.get(ERROR_CODE, 0), 0);
}

#[test]
fn under_voltage_trips_while_torque_is_on_and_not_before() {
    let mut b = Bench::new();
    b.supply_v = 12.0;
    for _ in 0..10 {
        b.period(true);
    }
    assert_eq!(b.d.state, State402::SwitchOnDisabled, "no trip with the bridge off");
    b.supply_v = 24.0;
    b.enable();
    b.supply_v = 15.0;
    b.period(true);
    assert_faulted_and_reset(&mut b, code::UNDER_VOLTAGE);
}

#[test]
fn a_torque_following_error_trips_after_its_time_out_and_not_with_the_window_off() {
    use super::dictionary::{TORQUE_FOLLOWING_TIMEOUT, TORQUE_FOLLOWING_TIMEOUT_MS, TORQUE_FOLLOWING_WINDOW};
    // Its current sensor dead (reads 0 A): the torque it measures is 0
    // against a demand of 300 ‰ (17.3 N·m), past the 200 ‰ window.
    let periods = (TORQUE_FOLLOWING_TIMEOUT_MS as f64 * 1e-3 / DT).round() as usize;
    let mut b = Bench::new();
    b.enable();
    b.torque_per_mille(300);
    b.period(true);
    b.sensed_current_a = Some(0.0);
    for k in 0..periods - 2 {
        b.period(true);
        assert_eq!(b.d.state, State402::OperationEnabled, "period {k}: within the time out");
    }
    for _ in 0..3 {
        b.period(true);
    }
    b.sensed_current_a = None;
    assert_faulted_and_reset(&mut b, code::FOLLOWING_ERROR);
    // The window 0 turns the watch off (an integrator's choice, by SDO).
    let mut b = Bench::new();
    assert_eq!(b.write(TORQUE_FOLLOWING_WINDOW, 0, 0, 2), SdoResponse::Downloaded { index: TORQUE_FOLLOWING_WINDOW, sub: 0 });
    assert_eq!(b.write(TORQUE_FOLLOWING_TIMEOUT, 0, 10, 2), SdoResponse::Downloaded { index: TORQUE_FOLLOWING_TIMEOUT, sub: 0 });
    b.enable();
    b.torque_per_mille(300);
    b.sensed_current_a = Some(0.0);
    for _ in 0..3 * periods {
        b.period(true);
    }
    assert_eq!(b.d.state, State402::OperationEnabled, "no watch with the window 0");
}

#[test]
fn over_current_trips_after_its_time_and_not_on_a_short_peak() {
    let mut b = Bench::new();
    b.enable();
    let rated_a = RATED_CURRENT_MA as f64 * 1e-3;
    b.sensed_current_a = Some(OVER_CURRENT_RATIO * rated_a + 1.0);
    for _ in 0..((OVER_CURRENT_S / DT) as usize - 10) {
        b.period(true);
    }
    b.sensed_current_a = None;
    b.period(true);
    assert_eq!(b.d.state, State402::OperationEnabled, "a peak shorter than {OVER_CURRENT_S} s");
    b.sensed_current_a = Some(OVER_CURRENT_RATIO * rated_a + 1.0);
    for _ in 0..((OVER_CURRENT_S / DT) as usize + 1) {
        b.period(true);
    }
    b.sensed_current_a = None;
    assert_faulted_and_reset(&mut b, code::OVER_CURRENT);
}

#[test]
fn the_masters_lost_heartbeat_and_lost_sync_are_faults() {
    // Heartbeat consumer: the master (node 1) every 10 ms, 50 ms allowed.
    let mut b = Bench::new();
    assert!(matches!(b.write(0x1016, 1, (1 << 16) | 50, 4), SdoResponse::Downloaded { .. }));
    b.enable();
    let master_hb = nmt::heartbeat(1, NmtState::Operational);
    for k in 0..200 {
        if k % 10 == 0 {
            b.hear(master_hb);
        }
        b.period(true);
    }
    assert_eq!(b.d.state, State402::OperationEnabled, "heartbeats on time");
    let mut waited = 0;
    while b.d.state == State402::OperationEnabled && waited < 500 {
        b.period(true);
        waited += 1;
    }
    assert!((41..=52).contains(&waited), "disabled {waited} ms after the last wait of 10 ms (50 ms consumer)");
    assert_faulted_and_reset(&mut b, code::HEARTBEAT);

    // SYNC lost while Operational and enabled.
    let mut b = Bench::new();
    b.enable();
    let mut waited = 0;
    while b.d.state == State402::OperationEnabled && waited < 500 {
        b.period(false);
        waited += 1;
    }
    assert!((49..=52).contains(&waited), "SYNC loss seen after {waited} ms");
    assert_faulted_and_reset(&mut b, code::SYNC_LOST);

    // NMT leaving Operational with torque on.
    let mut b = Bench::new();
    b.enable();
    b.hear(NmtCommand::PreOperational.encode(NODE));
    b.period(true);
    assert_faulted_and_reset(&mut b, code::COMMUNICATION);
}

#[test]
fn an_injected_fault_is_reported_with_its_own_code() {
    for c in [code::FOLLOWING_ERROR, code::MOTOR_TEMPERATURE, code::SHORT_CIRCUIT] {
        let mut b = Bench::new();
        b.enable();
        b.d.inject_fault(c);
        b.period(true);
        assert_faulted_and_reset(&mut b, c);
        // The reset cleared it: the drive enables again.
        b.enable();
    }
}

#[test]
fn a_pdo_is_remapped_only_while_it_is_off_and_only_with_what_fits() {
    let mut b = Bench::new();
    let abort = |index, sub, code| SdoResponse::Abort { index, sub, code };
    let done = |index, sub| SdoResponse::Downloaded { index, sub };
    assert_eq!(b.write(0x1A00, 1, 0x6078_0010, 4), abort(0x1A00, 1, SdoAbort::DEVICE_STATE), "PDO still valid");
    let cob1 = b.d.dict.get(0x1800, 1);
    assert_eq!(b.write(0x1800, 1, cob1 | 0x8000_0000, 4), done(0x1800, 1));
    assert_eq!(b.write(0x1A00, 0, 0, 1), done(0x1A00, 0));
    assert_eq!(b.write(0x1A00, 1, 0x6078_0010, 4), done(0x1A00, 1));
    assert_eq!(b.write(0x1A00, 2, 0x1000_0020, 4), done(0x1A00, 2));
    assert_eq!(b.write(0x1A00, 0, 2, 1), abort(0x1A00, 0, SdoAbort::NOT_MAPPABLE), "the device type is not mappable");
    assert_eq!(b.write(0x1A00, 2, 0x6078_0020, 4), done(0x1A00, 2));
    assert_eq!(b.write(0x1A00, 0, 2, 1), abort(0x1A00, 0, SdoAbort::NOT_MAPPABLE), "a 16-bit object as 32 bits");
    assert_eq!(b.write(0x1A00, 0, 1, 1), done(0x1A00, 0));
    assert_eq!(b.write(0x1800, 1, cob1, 4), done(0x1800, 1));
    b.hear(NmtCommand::Start.encode(NODE));
    b.enable();
    b.torque_per_mille(250);
    b.sent.clear();
    b.period(true);
    b.period(true);
    let t1 = b.sent.iter().rev().find(|f| f.id == cob::tpdo(1, NODE)).unwrap();
    assert_eq!(t1.len, 2, "only the current is mapped now");
    let i_pm = i16::from_le_bytes([t1.data[0], t1.data[1]]);
    assert!((i_pm as f64 * 1e-3 * RATED_CURRENT_MA as f64 * 1e-3 - b.i_a).abs() < 0.05, "current {i_pm} ‰ vs {} A", b.i_a);
}

#[test]
fn bad_frames_are_refused_and_counted_and_the_drive_still_answers() {
    let mut b = Bench::new();
    b.enable();
    // A short RPDO: refused, counted, an EMCY, and the target unchanged.
    b.torque_per_mille(100);
    b.period(true);
    b.hear(Frame::new(cob::rpdo(1, NODE), &[0x01]).unwrap());
    assert_eq!(b.d.refused, 1);
    assert!(b.emcys().contains(&code::PDO_LENGTH));
    assert_eq!(b.d.dict.get_i32(TARGET_TORQUE, 0), 100);
    // A segmented SDO request: aborted with the command-specifier code.
    b.sent.clear();
    b.hear(Frame::new(cob::SDO_RX + NODE as u16, &[0x21, 0x00, 0x10, 0x00, 4, 0, 0, 0]).unwrap());
    let answer = b.sent.iter().find(|f| f.id == cob::SDO_TX + NODE as u16).map(SdoResponse::decode);
    assert_eq!(answer, Some(Ok(SdoResponse::Abort { index: 0x1000, sub: 0, code: SdoAbort::BAD_COMMAND })));
    // Random frames at random times: no panic, refusals counted, and the
    // drive afterwards still serves its dictionary.
    let mut rng = crate::rng::SplitMix64::new(25);
    let before = b.d.refused;
    for k in 0..20_000 {
        let r = rng.next_u64();
        let id = (r & 0x7FF) as u16;
        let len = ((r >> 11) % 9) as usize;
        let bytes = rng.next_u64().to_le_bytes();
        // Node 2's NMT resets would keep it from ever running; let some by.
        if id == 0 && len == 2 && k % 100 != 0 {
            continue;
        }
        b.hear(Frame::new(id, &bytes[..len]).unwrap());
        if k % 7 == 0 {
            b.period(r & 1 << 40 != 0);
        }
        b.sent.clear();
    }
    assert!(b.d.refused > before, "some of 20 000 random frames were refused");
    assert_eq!(
        b.sdo(SdoRequest::Upload { index: 0x1000, sub: 0 }),
        SdoResponse::Uploaded { index: 0x1000, sub: 0, data: 0x0002_0192u32.to_le_bytes(), len: 4 }
    );
}
