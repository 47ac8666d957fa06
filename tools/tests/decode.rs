//! `epw decode` on candump logs: both formats, errors flagged, malformed
//! lines reported by number and skipped, CSVs per message.

use can_proto::{DriveFlags, Joystick, MotorFeedback, Side, VoltageCommand};
use std::process::Command;

fn hex(f: &can_proto::Frame) -> String {
    f.bytes().iter().map(|b| format!("{b:02X}")).collect()
}

#[test]
fn decodes_a_log_and_survives_garbage() {
    let dir = std::env::temp_dir().join(format!("epwd-decode-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut log = Vec::<u8>::new();
    for c in 0..4u8 {
        let v = VoltageCommand { counter: c, enable: true, release_brake: false, voltage_v: [6.5, -6.5] }.encode();
        log.extend(format!("(1700000000.{:06}) vcan0 020#{}\n", c as u32 * 1000, hex(&v)).as_bytes());
        let fb =
            MotorFeedback { side: Side::L, counter: c, position_counts: 1000 * c as u32, current_a: 1.25, flags: DriveFlags::default() }
                .encode();
        log.extend(format!("(1700000000.{:06}) vcan0 041#{}\n", c as u32 * 1000 + 500, hex(&fb)).as_bytes());
    }
    // The default candump format too.
    let j = Joystick { counter: 0, x: 0.0, y: 1.0, reset_button: false, profile_button: false, autonomy_button: false }.encode();
    let spaced: Vec<String> = j.bytes().iter().map(|b| format!("{b:02X}")).collect();
    log.extend(format!("  vcan0  030   [6]  {}\n", spaced.join(" ")).as_bytes());
    // A corrupted CRC, a repeated counter, garbage, invalid UTF-8, an unknown id, an extended frame, a blank line.
    let mut bad = VoltageCommand { counter: 4, enable: true, release_brake: false, voltage_v: [6.5, -6.5] }.encode();
    bad.data[3] ^= 0x01;
    log.extend(format!("(1700000000.004000) vcan0 020#{}\n", hex(&bad)).as_bytes());
    let rep = VoltageCommand { counter: 3, enable: true, release_brake: false, voltage_v: [6.5, -6.5] }.encode();
    log.extend(format!("(1700000000.005000) vcan0 020#{}\n", hex(&rep)).as_bytes());
    log.extend(b"complete nonsense here\n");
    log.extend(b"(1700000000.006000) vcan0 020#\xff\xfe\n");
    log.extend(b"(1700000000.007000) vcan0 555#0102\n");
    log.extend(b"(1700000000.008000) vcan0 12345678#01\n\n");
    let file = dir.join("bus.log");
    std::fs::write(&file, &log).unwrap();
    let csv = dir.join("csv");
    let out = Command::new(env!("CARGO_BIN_EXE_epw")).arg("decode").arg(&file).arg("--csv").arg(&csv).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "protection errors give status 1: {stderr}");
    assert!(!stderr.contains("panicked"));
    let lines: Vec<&str> = stdout.lines().collect();
    assert!(lines[0].starts_with("(1700000000.000000) vcan0 020 VoltageCommand") && lines[0].contains("VoltageR=6.500 V"), "{}", lines[0]);
    assert!(
        lines[1].contains("MotorFeedbackL") && lines[1].contains("Current=1.250 A") && lines[1].contains("Position=0.00000 rad"),
        "{}",
        lines[1]
    );
    assert!(lines[8].contains("Joystick") && lines[8].contains("Y=1.0000"), "{}", lines[8]);
    assert!(lines[9].contains("!0x020: CRC"), "{}", lines[9]);
    assert!(lines[10].contains("!counter repeated"), "{}", lines[10]);
    assert!(lines[11].contains("unknown [2] 01 02"), "{}", lines[11]);
    assert!(lines[12].contains("extended (not in contract)"), "{}", lines[12]);
    assert!(stderr.contains("line 13: bad data") || stderr.contains("line 14: bad data"), "{stderr}");
    assert!(stderr.contains("line 13:"), "garbage reported by line number: {stderr}");
    assert!(stderr.contains("1 CRC errors") && stderr.contains("1 repeated"), "{stderr}");
    let vc = std::fs::read_to_string(csv.join("VoltageCommand.csv")).unwrap();
    let rows: Vec<&str> = vc.lines().collect();
    assert_eq!(rows[0], "t_s,interface,CRC,AliveCounter,Enable,ReleaseBrake,VoltageR_V,VoltageL_V,e2e");
    assert_eq!(rows.len(), 1 + 6);
    assert!(rows[5].ends_with(",crc") && rows[6].ends_with(",repeated"), "{vc}");
    assert!(csv.join("MotorFeedbackL.csv").exists() && csv.join("Joystick.csv").exists());

    // A clean log exits 0; a missing file exits 2.
    let clean = dir.join("clean.log");
    std::fs::write(&clean, &log[..log.iter().position(|&b| b == b'\n').unwrap() + 1]).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_epw")).args(["decode", "--quiet"]).arg(&clean).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.stdout.is_empty());
    let out = Command::new(env!("CARGO_BIN_EXE_epw")).args(["decode", "/nonexistent.log"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// Issue 16: `candump -e` error frames and `candump -x` directions are read
/// (they were refused as bad lines), and error frames are shown decoded.
#[test]
fn error_frames_and_directions_from_candump_e_and_x_are_shown() {
    let j = Joystick { counter: 0, x: 0.0, y: 0.5, reset_button: false, profile_button: false, autonomy_button: false }.encode();
    let log = format!(
        "(1700000000.000000) vcan0 030#{} R\n(1700000000.001000) vcan0 20000004#0010000000000000\n  vcan0  20000040   [8]  00 00 00 00 00 00 00 00   ERRORFRAME\n\tbus-off\n  vcan0  TX - -  030   [6]  {}\n",
        hex(&j),
        j.bytes().iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(" ")
    );
    let dir = std::env::temp_dir().join(format!("epwd-decode-e-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bus.log");
    std::fs::write(&file, log).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_epw")).arg("decode").arg(&file).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stdout.contains("vcan0 RX 030 Joystick"), "{stdout}");
    assert!(stdout.contains("vcan0 TX 030 Joystick"), "{stdout}");
    assert!(stdout.contains("ERROR FRAME  controller-problem{rx-error-passive}"), "{stdout}");
    assert!(stdout.contains("ERROR FRAME  bus-off"), "{stdout}");
    assert!(stderr.contains("0 malformed lines") && stderr.contains("2 error frames (1 bus-off)"), "{stderr}");
}
