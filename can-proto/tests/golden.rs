//! Golden byte vectors for every message (the layouts computed
//! independently from the DBC and checked by hand for `VoltageCommand` and
//! `PlantTruth`; each CRC byte written by PyPI's `autosar-e2e`,
//! `e2e_p01_protect`, since issue 25), round-trip property tests over every
//! signal's full range, and the decoder's errors.

use can_proto::defs;
use can_proto::*;
use proptest::prelude::*;

fn frame(id: u16, bytes: &[u8]) -> Frame {
    Frame::new(id, bytes).unwrap()
}

#[test]
fn golden_vectors() {
    let cases: [(Message, Frame); 13] = [
        (
            Message::EmergencyStop(EmergencyStop { counter: 5, source: 4, reason: StopReason::Button }),
            frame(0x010, &[0xA2, 0x05, 0x04, 0x01]),
        ),
        (
            // byte 1 = counter 3 | Enable (bit 12) = 0x13; 12.345 V = 12345 = 0x3039; -1 V = -1000 = 0xFC18.
            Message::VoltageCommand(VoltageCommand { counter: 3, enable: true, release_brake: false, voltage_v: [12.345, -1.0] }),
            frame(0x020, &[0xC5, 0x13, 0x39, 0x30, 0x18, 0xFC]),
        ),
        (
            // The highest counter value, 14 (E2E Profile 1).
            Message::Joystick(Joystick { counter: 14, x: -0.5, y: 1.0, reset_button: true, profile_button: false, autonomy_button: false }),
            frame(0x030, &[0x5C, 0x1E, 0x78, 0xEC, 0x10, 0x27]),
        ),
        (
            Message::MotorFeedback(MotorFeedback {
                side: Side::R,
                counter: 9,
                position_counts: 0xDEAD_BEEF,
                current_a: -4.321,
                flags: DriveFlags { over_current: true, ..DriveFlags::default() },
            }),
            frame(0x040, &[0xCA, 0x29, 0xEF, 0xBE, 0xAD, 0xDE, 0x1F, 0xEF]),
        ),
        (
            Message::MotorFeedback(MotorFeedback {
                side: Side::L,
                counter: 0,
                position_counts: 1000,
                current_a: 10.5,
                flags: DriveFlags { watchdog_tripped: true, ..DriveFlags::default() },
            }),
            frame(0x041, &[0x1E, 0x10, 0xE8, 0x03, 0x00, 0x00, 0x04, 0x29]),
        ),
        (
            Message::Inclinometer(Inclinometer { counter: 2, pitch_rad: 4f64.to_radians(), roll_rad: (-1.25f64).to_radians() }),
            frame(0x050, &[0x25, 0x02, 0x90, 0x01, 0x83, 0xFF]),
        ),
        (
            Message::DaemonStatus(DaemonStatus {
                counter: 1,
                state: SupervisorState::Driving,
                fault: FaultCode::None,
                worst_latency_us: 250,
                overruns: 2,
                profile: 1,
                battery: BatteryLevel::Derated,
                inhibit: InhibitFlags { charger: true, silent: true, ..InhibitFlags::default() },
                beyond_envelope: false,
                autonomy_engaged: false,
                attendant_control: false,
            }),
            // byte 6 = profile 1 | Derated (2) << 4; byte 7 = charger (bit 56) | silent (bit 59).
            frame(0x060, &[0x2A, 0x31, 0x00, 0xFA, 0x00, 0x02, 0x21, 0x09]),
        ),
        (
            // 24.123 V = 24123 = 0x5E3B.
            Message::DriveSupply(DriveSupply { side: Side::R, counter: 4, battery_v: 24.123 }),
            frame(0x042, &[0xD9, 0x04, 0x3B, 0x5E]),
        ),
        (Message::DriveSupply(DriveSupply { side: Side::L, counter: 14, battery_v: 21.6 }), frame(0x043, &[0x6A, 0x0E, 0x60, 0x54])),
        (
            // SeatRaised is bit 13: byte 1 = counter 7 | 0x20.
            Message::DriveInhibit(DriveInhibit { counter: 7, charger: false, seat_raised: true, external: false }),
            frame(0x031, &[0x37, 0x27]),
        ),
        (
            // 2.5 rad/s = 2500 = 0x09C4; -1.234 rad/s = -1234 = 0xFB2E; CRC over 07 0E | 07 C4 09 2E FB.
            Message::DriveReference(DriveReference { counter: 7, omega_rad_s: [2.5, -1.234] }),
            frame(0x070, &[0x40, 0x07, 0xC4, 0x09, 0x2E, 0xFB]),
        ),
        (
            // X = 5521 mm in bits 0-17 (0x01591), Y = -250 mm in bits 18-35, Z = 385 mm, heading 1000 × 0.5 mrad.
            Message::PlantTruth(PlantTruth { x_m: 5.521, y_m: -0.25, z_m: 0.385, heading_rad: 0.5 }),
            frame(0x120, &[0x91, 0x15, 0x18, 0xFC, 0x1F, 0x18, 0xA0, 0x0F]),
        ),
        (Message::Heartbeat(Heartbeat { node: Node::DriveR, state: NmtState::Operational }), frame(0x702, &[0x05])),
    ];
    for (msg, expected) in cases {
        let got = msg.encode();
        assert_eq!(got, expected, "{msg:?}: {:02X?} vs {:02X?}", got.bytes(), expected.bytes());
        let back = Message::decode(&expected).unwrap();
        match (back, msg) {
            (Message::Inclinometer(a), Message::Inclinometer(b)) => {
                assert!((a.pitch_rad - b.pitch_rad).abs() < 1e-9 && (a.roll_rad - b.roll_rad).abs() < 1e-9);
            }
            (Message::PlantTruth(a), Message::PlantTruth(b)) => {
                assert!((a.x_m - b.x_m).abs() < 1e-9 && (a.y_m - b.y_m).abs() < 1e-9 && (a.heading_rad - b.heading_rad).abs() < 1e-9);
            }
            (Message::VoltageCommand(a), Message::VoltageCommand(b)) => {
                assert!(a.voltage_v.iter().zip(b.voltage_v).all(|(x, y)| (x - y).abs() < 1e-9) && a.enable == b.enable);
            }
            (Message::MotorFeedback(a), Message::MotorFeedback(b)) => {
                assert_eq!((a.side, a.position_counts, a.flags, a.counter), (b.side, b.position_counts, b.flags, b.counter));
                assert!((a.current_a - b.current_a).abs() < 1e-9);
            }
            (Message::DriveReference(a), Message::DriveReference(b)) => {
                assert!(a.omega_rad_s.iter().zip(b.omega_rad_s).all(|(x, y)| (x - y).abs() < 1e-9) && a.counter == b.counter);
            }
            (Message::DriveSupply(a), Message::DriveSupply(b)) => {
                assert!((a.battery_v - b.battery_v).abs() < 1e-9 && (a.side, a.counter) == (b.side, b.counter));
            }
            (Message::Joystick(a), Message::Joystick(b)) => {
                assert!((a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9 && a.reset_button == b.reset_button);
            }
            (a, b) => assert_eq!(a, b),
        }
    }
}

#[test]
fn decode_errors_say_what_is_wrong() {
    let good = VoltageCommand { counter: 1, enable: true, release_brake: false, voltage_v: [1.0, 2.0] }.encode();
    let mut short = good;
    short.len = 5;
    assert_eq!(Message::decode(&short), Err(DecodeError::WrongLength { id: 0x020, expected: 6, got: 5 }));
    for byte in 0..6 {
        for bit in 0..8 {
            let mut f = good;
            f.data[byte] ^= 1 << bit;
            assert!(
                matches!(Message::decode(&f), Err(DecodeError::CrcMismatch { id: 0x020, .. })),
                "a single bit flip at {byte}.{bit} is caught"
            );
        }
    }
    // A frame with a valid CRC but a voltage beyond ±30 V.
    let mut f = good;
    f.data[2] = 0x40;
    f.data[3] = 0x75; // 30016 mV
    f.data[0] = e2e::crc_of(defs::VOLTAGE_COMMAND.data_id.unwrap(), f.bytes());
    assert_eq!(Message::decode(&f), Err(DecodeError::OutOfRange { id: 0x020, signal: "VoltageR" }));
    // An unknown supervisor state code.
    let mut st = DaemonStatus { counter: 0, state: SupervisorState::Init, fault: FaultCode::None, ..DaemonStatus::default() }.encode();
    st.data[1] |= 0xF0;
    st.data[0] = e2e::crc_of(defs::DAEMON_STATUS.data_id.unwrap(), st.bytes());
    assert_eq!(Message::decode(&st), Err(DecodeError::OutOfRange { id: 0x060, signal: "State" }));
    // Feedback frames swapped between sides fail their CRC (distinct data IDs).
    let mut r = MotorFeedback { side: Side::R, counter: 0, position_counts: 5, current_a: 1.0, flags: DriveFlags::default() }.encode();
    r.id = 0x041;
    assert!(matches!(Message::decode(&r), Err(DecodeError::CrcMismatch { .. })));
}

#[test]
fn encode_saturates_and_never_sends_nan() {
    let f = VoltageCommand { counter: 0, enable: true, release_brake: false, voltage_v: [f64::NAN, 100.0] }.encode();
    let v = VoltageCommand::decode(&f).unwrap();
    assert_eq!(v.voltage_v, [0.0, 30.0]);
    let f = PlantTruth { x_m: 1e6, y_m: -1e6, z_m: f64::INFINITY, heading_rad: 7.0 }.encode();
    let p = PlantTruth::decode(&f).unwrap();
    assert_eq!((p.x_m, p.y_m, p.z_m), (131.071, -131.072, 8.191));
    assert!((p.heading_rad - (7.0 - std::f64::consts::TAU)).abs() < 1e-3);
}

fn round(v: f64, scale: f64) -> f64 {
    (v / scale).round() * scale
}

proptest! {
    #[test]
    fn voltage_command_round_trips(c in 0u8..16, en: bool, r in -30.0f64..=30.0, l in -30.0f64..=30.0) {
        let m = VoltageCommand { counter: c, enable: en, release_brake: false, voltage_v: [r, l] };
        let d = VoltageCommand::decode(&m.encode()).unwrap();
        prop_assert_eq!(d.counter, c);
        prop_assert_eq!(d.enable, en);
        prop_assert!((d.voltage_v[0] - round(r, 0.001)).abs() < 1e-9 && (d.voltage_v[1] - round(l, 0.001)).abs() < 1e-9);
    }

    #[test]
    fn joystick_round_trips(c in 0u8..16, x in -1.0f64..=1.0, y in -1.0f64..=1.0, a: bool, b: bool) {
        let d = Joystick::decode(&Joystick { counter: c, x, y, reset_button: a, profile_button: b, autonomy_button: false }.encode()).unwrap();
        prop_assert!((d.x - round(x, 1e-4)).abs() < 1e-9 && (d.y - round(y, 1e-4)).abs() < 1e-9);
        prop_assert_eq!((d.counter, d.reset_button, d.profile_button), (c, a, b));
    }

    #[test]
    fn feedback_round_trips(c in 0u8..16, pos: u32, i in -32.768f64..=32.767, f in 0u8..16, right: bool) {
        let flags = DriveFlags { watchdog_tripped: f & 1 != 0, over_current: f & 2 != 0, under_voltage: f & 4 != 0, over_temperature: f & 8 != 0 };
        let side = if right { Side::R } else { Side::L };
        let m = MotorFeedback { side, counter: c, position_counts: pos, current_a: i, flags };
        let d = MotorFeedback::decode(&m.encode()).unwrap();
        prop_assert_eq!((d.side, d.counter, d.position_counts, d.flags), (side, c, pos, flags));
        prop_assert!((d.current_a - round(i, 0.001)).abs() < 1e-9);
    }

    #[test]
    fn inclinometer_round_trips(c in 0u8..16, p in -90.0f64..=90.0, r in -90.0f64..=90.0) {
        let m = Inclinometer { counter: c, pitch_rad: p.to_radians(), roll_rad: r.to_radians() };
        let d = Inclinometer::decode(&m.encode()).unwrap();
        prop_assert!((d.pitch_rad.to_degrees() - round(p, 0.01)).abs() < 1e-9 && (d.roll_rad.to_degrees() - round(r, 0.01)).abs() < 1e-9);
    }

    #[test]
    fn status_round_trips(c in 0u8..15, s in 0u8..7, f in 0u8..22, lat: u16, ovr: u8, prof in 0u8..16, bat in 0u8..6, inh in 0u8..32) {
        let inhibit = InhibitFlags { charger: inh & 1 != 0, seat_raised: inh & 2 != 0, external: inh & 4 != 0, silent: inh & 8 != 0 };
        let m = DaemonStatus {
            counter: c,
            state: SupervisorState::from_code(s).unwrap(),
            fault: FaultCode::from_code(f).unwrap(),
            worst_latency_us: lat,
            overruns: ovr,
            profile: prof,
            battery: BatteryLevel::from_code(bat).unwrap(),
            inhibit,
            beyond_envelope: inh & 16 != 0,
            autonomy_engaged: inh & 8 != 0,
            attendant_control: inh & 4 != 0,
        };
        prop_assert_eq!(DaemonStatus::decode(&m.encode()).unwrap(), m);
    }

    #[test]
    fn supply_and_inhibit_round_trip(c in 0u8..15, v in 0.0f64..=65.535, right: bool, inh in 0u8..8) {
        let side = if right { Side::R } else { Side::L };
        let d = DriveSupply::decode(&DriveSupply { side, counter: c, battery_v: v }.encode()).unwrap();
        prop_assert_eq!((d.side, d.counter), (side, c));
        prop_assert!((d.battery_v - round(v, 0.001)).abs() < 1e-9);
        let m = DriveInhibit { counter: c, charger: inh & 1 != 0, seat_raised: inh & 2 != 0, external: inh & 4 != 0 };
        prop_assert_eq!(DriveInhibit::decode(&m.encode()).unwrap(), m);
    }

    #[test]
    fn reference_round_trips(c in 0u8..16, r in -32.768f64..=32.767, l in -32.768f64..=32.767) {
        let d = DriveReference::decode(&DriveReference { counter: c, omega_rad_s: [r, l] }.encode()).unwrap();
        prop_assert_eq!(d.counter, c);
        prop_assert!((d.omega_rad_s[0] - round(r, 0.001)).abs() < 1e-9 && (d.omega_rad_s[1] - round(l, 0.001)).abs() < 1e-9);
    }

    #[test]
    fn estop_and_heartbeat_round_trip(c in 0u8..16, src in 0u8..128, r in 0u8..6, n in 0usize..6, st in 0usize..4) {
        let m = EmergencyStop { counter: c, source: src, reason: StopReason::from_code(r).unwrap() };
        prop_assert_eq!(EmergencyStop::decode(&m.encode()).unwrap(), m);
        let h = Heartbeat { node: Node::ALL[n], state: NmtState::ALL[st] };
        prop_assert_eq!(Heartbeat::decode(&h.encode()).unwrap(), h);
    }

    #[test]
    fn truth_round_trips(x in -131.072f64..=131.071, y in -131.072f64..=131.071, z in -8.192f64..=8.191, h in -std::f64::consts::PI..=std::f64::consts::PI) {
        let d = PlantTruth::decode(&PlantTruth { x_m: x, y_m: y, z_m: z, heading_rad: h }.encode()).unwrap();
        prop_assert!((d.x_m - round(x, 0.001)).abs() < 1e-9 && (d.y_m - round(y, 0.001)).abs() < 1e-9);
        prop_assert!((d.z_m - round(z, 0.001)).abs() < 1e-9 && (d.heading_rad - round(h, 0.0005)).abs() < 1e-9);
    }

    #[test]
    fn decode_never_panics(id in 0u16..0x800, len in 0u8..=8, data: [u8; 8]) {
        let mut f = Frame { id, len, data };
        for b in &mut f.data[len as usize..] { *b = 0; }
        let _ = Message::decode(&f);
    }
}
