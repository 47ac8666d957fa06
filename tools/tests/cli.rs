//! The `epw` tools binary's handling of its inputs: bad scenario files are
//! refused with the file, the key and the reason, and exit status 2; a
//! good one writes every promised file.

use std::path::PathBuf;
use std::process::Command;

fn epw() -> Command {
    Command::new(env!("CARGO_BIN_EXE_epw"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("epwd-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

const GOOD: &str = "duration_s = 2.0\n[ground]\nslope_deg = 4.0\n[[joystick]]\nt_s = 0.2\nposition = \"N\"\n[[disturbance]]\nmotor = \"L\"\ntorque_nm = 1.0\nstart_s = 1.0\nduration_s = 0.5\n";

#[test]
fn bad_scenarios_are_refused_with_file_key_reason_and_status_2() {
    let dir = tmp("bad");
    let cases: [(&str, String, &str, &str); 7] = [
        ("unknown-key", GOOD.replace("[ground]", "[ground]\nslope_degrees = 3.0"), "ground.slope_degrees", "unknown field"),
        ("negative-mass", format!("{GOOD}[params]\nmass_kg = -150.0\n"), "params.mass_kg", "greater than 0"),
        ("slope-90", GOOD.replace("slope_deg = 4.0", "slope_deg = 90.0"), "ground.slope_deg", "between -90 and 90"),
        ("joystick", GOOD.replace("\"N\"", "\"up\""), "joystick[0].position", "unknown joystick position"),
        ("disturbance-outside", GOOD.replace("start_s = 1.0", "start_s = 1.8"), "disturbance[0].duration_s", "end within the run"),
        ("non-numeric", GOOD.replace("duration_s = 2.0", "duration_s = \"two\""), "duration_s", "invalid type"),
        ("syntax", GOOD.replace("slope_deg = 4.0", "slope_deg = = 4"), "", "not valid TOML"),
    ];
    for (name, text, key, reason) in cases {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = epw().args(["simulate", "--scenario"]).arg(&file).arg("--out").arg(dir.join("out")).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(stderr.contains(&file.display().to_string()), "{name}: no file in {stderr}");
        assert!(stderr.contains(&format!("`{key}`")) || key.is_empty(), "{name}: no key in {stderr}");
        assert!(stderr.contains(reason), "{name}: no reason in {stderr}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    }
    let out = epw().args(["simulate", "--scenario", "/nonexistent/x.toml", "--out"]).arg(dir.join("out")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
}

#[test]
fn simulate_writes_every_promised_file() {
    let dir = tmp("good");
    let file = dir.join("s.toml");
    std::fs::write(&file, GOOD).unwrap();
    let out_dir = dir.join("out");
    let out = epw().args(["simulate", "--scenario"]).arg(&file).arg("--out").arg(&out_dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for c in ["open-loop", "clf", "clf-observer"] {
        assert!(stdout.contains(c), "table lacks {c}: {stdout}");
        let csv = std::fs::read_to_string(out_dir.join(format!("{c}.csv"))).unwrap();
        let header = csv.lines().next().unwrap();
        for col in [
            "t_s",
            "yref_r_rad_s",
            "omega_r_rad_s",
            "error_r_rad_s",
            "voltage_r_v",
            "current_r_a",
            "torque_r_nm",
            "yref_l_rad_s",
            "omega_l_rad_s",
            "error_l_rad_s",
            "voltage_l_v",
            "current_l_a",
            "torque_l_nm",
            "v_m_s",
            "phidot_rad_s",
            "x_m",
            "y_m",
            "z_m",
            "heading_rad",
        ] {
            assert!(header.split(',').any(|h| h == col), "{c}.csv lacks {col}");
        }
        assert_eq!(csv.lines().count(), 1 + 2000, "one row per control step");
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["controllers"].as_array().unwrap().len(), 3);
    // Issue 22: what made it, and from what (the scenario's bytes, as sha256sum hashes them).
    assert_eq!(summary["provenance"]["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(summary["provenance"]["commit"], epwd::provenance::COMMIT);
    let theirs = std::process::Command::new("sha256sum").arg(&file).output().unwrap();
    let theirs = String::from_utf8_lossy(&theirs.stdout).split_whitespace().next().unwrap().to_string();
    assert_eq!(summary["provenance"]["inputs"]["scenario_sha256"], theirs.as_str());
    assert!(summary["controllers"][1]["transitions"][0]["settling_time_s"].is_number());
    for f in ["fig4_left_wheel.svg", "fig5_right_wheel.svg", "fig6_path.svg", "voltage_current_torque.svg"] {
        let svg = std::fs::read_to_string(out_dir.join(f)).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("polyline"), "{f} has no plot");
    }
    // One controller only.
    let out = epw().args(["simulate", "--controller", "clf", "--scenario"]).arg(&file).arg("--out").arg(dir.join("one")).output().unwrap();
    assert!(out.status.success());
    assert!(dir.join("one/clf.csv").exists() && !dir.join("one/open-loop.csv").exists());
}

/// A reader that closes the pipe early ends the one-shot commands quietly
/// (SIGPIPE, as cat), never with a panic's backtrace.
#[test]
fn a_closed_stdout_pipe_is_not_a_panic() {
    use std::io::Read;
    use std::process::{Command, Stdio};
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_epw")).args(["encode", "--list"]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let _ = child.wait().unwrap();
    assert!(!err.contains("panicked"), "{err}");
}

/// `epw simulate --candump` writes the simulated bus as a candump log on
/// simulated time, which `epw decode` reads with no protection error: the
/// traffic of the real cycle and the emulator, frame for frame.
#[test]
fn simulate_writes_a_candump_log_that_decode_reads() {
    use std::process::Command;
    let dir = std::env::temp_dir().join(format!("epwd-candump-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let sc = dir.join("s.toml");
    std::fs::write(&sc, "duration_s = 1.0\n[[joystick]]\nt_s = 0.2\nposition = \"N\"\n").unwrap();
    let log = dir.join("bus.log");
    let o = Command::new(env!("CARGO_BIN_EXE_epw"))
        .args(["simulate", "--controller", "clf", "--scenario"])
        .arg(&sc)
        .arg("--out")
        .arg(dir.join("out"))
        .arg("--candump")
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    // 1 s: a VoltageCommand and two MotorFeedback every 1 ms, and the rest.
    assert!(lines.len() > 3000, "{} frames", lines.len());
    assert!(lines[0].starts_with("(0.000000) vcan0 "), "{}", lines[0]);
    let d = Command::new(env!("CARGO_BIN_EXE_epw")).args(["decode", "--quiet"]).arg(&log).output().unwrap();
    let summary = String::from_utf8_lossy(&d.stdout).to_string() + &String::from_utf8_lossy(&d.stderr);
    assert!(d.status.success(), "protection errors in the simulated bus: {summary}");
    assert!(summary.contains(&format!("{} frames: {} valid", lines.len(), lines.len())), "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_gives_each_command_one_line_and_version_the_commit() {
    for (bin, exe) in [("epw", env!("CARGO_BIN_EXE_epw")), ("epw-plant", env!("CARGO_BIN_EXE_epw-plant"))] {
        let out = std::process::Command::new(exe).arg("--help").output().unwrap_or_else(|e| panic!("{exe}: {e}"));
        let help = String::from_utf8_lossy(&out.stdout).to_string();
        let commands: Vec<&str> = help.lines().skip_while(|l| !l.starts_with("Commands:")).skip(1).take_while(|l| !l.is_empty()).collect();
        assert!(commands.len() >= 3, "{help}");
        for l in &commands {
            assert!(l.len() <= 90 && !l.contains(". ") && !l.ends_with('.'), "{bin}: {l:?}");
        }
        let v = std::process::Command::new(exe).arg("--version").output().unwrap();
        let v = String::from_utf8_lossy(&v.stdout).to_string();
        assert_eq!(v.trim(), format!("{bin} {}", epwd::provenance::LONG_VERSION), "{bin}");
    }
}
