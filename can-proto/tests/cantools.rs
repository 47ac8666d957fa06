//! The DBC loads in cantools (Python) and decodes frames this crate encodes
//! to the same physical values; cantools re-encoding them gives the same
//! bytes. Needs a Python with `cantools`: `cargo xtask test` installs it in
//! a virtual environment, `target/py`, which this test uses when it exists
//! (`EPW_PYTHON` names another); without it this test fails and says what
//! to run.

use can_proto::defs;
use can_proto::signal::word_of;
use can_proto::*;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

fn frames() -> Vec<Frame> {
    let mut v = vec![
        EmergencyStop { counter: 5, source: 4, reason: StopReason::Tilt }.encode(),
        VoltageCommand { counter: 3, enable: true, release_brake: false, voltage_v: [12.345, -29.999] }.encode(),
        VoltageCommand { counter: 14, enable: false, release_brake: false, voltage_v: [0.0, 30.0] }.encode(),
        Joystick {
            counter: 9,
            x: -1.0,
            y: std::f64::consts::FRAC_1_SQRT_2,
            reset_button: true,
            profile_button: true,
            autonomy_button: true,
        }
        .encode(),
        Inclinometer { counter: 2, pitch_rad: 4f64.to_radians(), roll_rad: (-89.99f64).to_radians() }.encode(),
        DaemonStatus {
            counter: 1,
            state: SupervisorState::Fault,
            fault: FaultCode::EmergencyStop,
            worst_latency_us: 65535,
            overruns: 7,
            ..DaemonStatus::default()
        }
        .encode(),
        // The newest codes: a value table written by hand once lagged the enum.
        DaemonStatus {
            counter: 2,
            state: SupervisorState::Inhibited,
            fault: FaultCode::BatteryLow,
            worst_latency_us: 0,
            overruns: 255,
            profile: 15,
            battery: BatteryLevel::Limp,
            inhibit: InhibitFlags { charger: true, seat_raised: true, external: true, silent: true },
            beyond_envelope: true,
            autonomy_engaged: true,
            attendant_control: true,
        }
        .encode(),
        DriveSupply { side: Side::R, counter: 3, battery_v: 25.601 }.encode(),
        DriveSupply { side: Side::L, counter: 14, battery_v: 65.535 }.encode(),
        DriveInhibit { counter: 6, charger: true, seat_raised: false, external: true }.encode(),
        DriveReference { counter: 11, omega_rad_s: [32.767, -2.5] }.encode(),
        PlantTruth { x_m: -131.072, y_m: 5.521, z_m: 0.3851, heading_rad: -3.0 }.encode(),
        Heartbeat { node: Node::Inclinometer, state: NmtState::PreOperational }.encode(),
        Heartbeat { node: Node::Epwd, state: NmtState::Operational }.encode(),
        Heartbeat { node: Node::Ros2Bridge, state: NmtState::Operational }.encode(),
        AutonomyCommand { counter: 4, linear_m_s: 0.5, yaw_rate_rad_s: -3.999 }.encode(),
        AutonomyCommand { counter: 13, linear_m_s: -3.0, yaw_rate_rad_s: 0.001 }.encode(),
        SpeedScale { counter: 8, scale: 0.375 }.encode(),
        SpeedScale { counter: 0, scale: 1.0 }.encode(),
        OdometryPose { x_m: -8388.608, y_m: 12.345, heading_rad: std::f64::consts::PI }.encode(),
        OdometryPose { x_m: 8388.607, y_m: -0.001, heading_rad: -3.0 }.encode(),
        OdometryTwist { counter: 2, linear_m_s: 1.234, yaw_rate_rad_s: -0.5 }.encode(),
        AttendantJoystick { counter: 7, x: 0.25, y: -1.0, control_button: true }.encode(),
        Heartbeat { node: Node::Attendant, state: NmtState::Operational }.encode(),
        SwitchInput { counter: 5, forward: true, reverse: false, left: true, right: false, select: true, stop_switch_closed: true }
            .encode(),
        SwitchInput { counter: 14, reverse: true, right: true, ..SwitchInput::default() }.encode(),
        SipPuffInput { counter: 1, pressure_pa: -20000.0, stop_switch_closed: true }.encode(),
        SipPuffInput { counter: 2, pressure_pa: 1234.0, stop_switch_closed: false }.encode(),
        HeadArrayInput { counter: 3, back: 1.0, left: 0.252, right: 0.0, mode: true, stop_switch_closed: true }.encode(),
        SeatRequest { counter: 6, actuator: Actuator::Lift, movement: SeatMove::Lower, memory: 0 }.encode(),
        SeatRequest { counter: 9, actuator: Actuator::None, movement: SeatMove::Stop, memory: 4 }.encode(),
        SeatCommand { counter: 11, moves: [SeatMove::Raise, SeatMove::Stop, SeatMove::Lower, SeatMove::Raise] }.encode(),
        SeatStatus { counter: 12, angle_deg: [-102.4, 17.3, 0.0, 102.3], module_fault: true }.encode(),
        SeatStatus { counter: 1, angle_deg: [30.0, 5.5, 88.8, 0.1], module_fault: false }.encode(),
        Heartbeat { node: Node::Seat, state: NmtState::PreOperational }.encode(),
        InputStatus {
            counter: 4,
            input: InputKind::HeadArray,
            mode: DriveMode::Scanning,
            latched: Direction::Right,
            scan_offer: Direction::Left,
            stop_switch_open: true,
            head_reverse: true,
        }
        .encode(),
        DaemonStatus { counter: 3, fault: FaultCode::StopSwitch, ..DaemonStatus::default() }.encode(),
        Heartbeat { node: Node::HeadArray, state: NmtState::Operational }.encode(),
    ];
    for (k, pos) in [0u32, 1, 524_288, 0xFFFF_FFFF].into_iter().enumerate() {
        let side = if k % 2 == 0 { Side::R } else { Side::L };
        let flags = DriveFlags { watchdog_tripped: k == 1, over_current: k == 2, under_voltage: k == 3, over_temperature: k == 0 };
        v.push(MotorFeedback { side, counter: k as u8, position_counts: pos, current_a: -32.768 + 10.0 * k as f64, flags }.encode());
    }
    v
}

#[test]
fn cantools_decodes_what_can_proto_encodes() {
    let mut job = String::from("{\"dbc\": ");
    job.push_str(&serde_json::to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/epw.dbc")).unwrap());
    job.push_str(", \"frames\": [");
    let fs = frames();
    for (i, f) in fs.iter().enumerate() {
        let def = defs::by_id(f.id).unwrap();
        let word = word_of(&f.data);
        let expected: serde_json::Map<String, serde_json::Value> =
            def.signals.iter().map(|s| (s.name.to_string(), serde_json::json!(s.physical(word)))).collect();
        let hex: String = f.bytes().iter().map(|b| format!("{b:02x}")).collect();
        // The value-table names can-proto gives each coded signal.
        let names: serde_json::Map<String, serde_json::Value> = defs::VALUE_TABLES
            .iter()
            .filter(|(m, _, _)| *m == def.name)
            .map(|(_, sig, table)| {
                let raw = def.signal(sig).unwrap().raw(word) as u8;
                let label = table.iter().find(|(c, _)| *c == raw).map(|(_, n)| *n).unwrap_or("?");
                (sig.to_string(), serde_json::json!(label))
            })
            .collect();
        let item = serde_json::json!({"id": f.id, "data": hex, "expected": expected, "names": names});
        if i > 0 {
            job.push(',');
        }
        job.push_str(&item.to_string());
    }
    job.push_str("]}");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/cantools_check.py");
    let venv = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/py/bin/python3");
    let python = std::env::var("EPW_PYTHON").unwrap_or_else(|_| if Path::new(venv).exists() { venv.to_string() } else { "python3".into() });
    let mut child =
        Command::new(&python).arg(script).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap_or_else(|e| {
            panic!("{python} is needed for the cantools check ({e}): `cargo xtask test` makes target/py with cantools")
        });
    child.stdin.take().unwrap().write_all(job.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "cantools check with {python} failed (`cargo xtask test` makes target/py with cantools) ({}):\n{stdout}\n{stderr}",
        out.status
    );
    assert!(stdout.contains(&format!("checked {} frames, 0 mismatches", fs.len())), "{stdout}");
}
