//! The vcan bench: `epw-plant` and `epwd` as two processes on a real kernel
//! CAN stack (`vcan0`), `candump` recording the bus, faults injected, times
//! to the safe state measured from candump's timestamps.
//!
//! Compiled only with `--features vcan`; `cargo xtask test` builds the
//! release binaries, makes vcan0 (natively when it can, otherwise in the
//! PREEMPT_RT guest of `cargo xtask vm`) and runs these with
//! `--test-threads=1`. New tests that need the kernel CAN stack go here.
//!
//! The bounds are the native ones, natively and in the guest alike, with the
//! shipped configurations: the guest runs on virtual time (`-icount`, one
//! vCPU; `xtask/src/vm.rs`), where a host stall is invisible, so nothing
//! here widens a bound for it. The guest's timing is that of its virtual
//! CPU, not epwd's real-time performance (`cargo bench -p epw-tests --bench
//! rt_latency` measures that on the host's kernel).
#![cfg(feature = "vcan")]

use can_proto::{Message, MotorFeedback, VoltageCommand, defs};
use epw_control::ControllerKind;
use epw_tests::procs::{RunOptions, VcanRun, in_guest, root};
use epw_tests::wire::{self, Logged};
use epw_tools::sim::{self, Scenario};
use std::time::Duration;

/// The shipped timeouts (`config/epwd.toml`, the emulator's defaults):
/// (feedback timeout, drive command timeout), s.
const FEEDBACK_TIMEOUT_S: f64 = 0.005;
const DRIVE_COMMAND_TIMEOUT_S: f64 = 0.020;
/// One control period, s: a timeout is noticed at the first period after it.
const PERIOD_S: f64 = 0.001;
/// What the noticing node takes, in that period, to put its answer on the
/// wire, s: its own work before it sends (epwd's cycle, ≤ 108 µs in the
/// guest) or the frames it sends first in the period (the emulator paces
/// them 135 µs apart). Where in its period the timeout falls is the phase
/// between the two processes, set by their start: without this the bound
/// would hold only for most phases (the figures came within 0.3 ms of it).
const WORK_AND_WIRE_S: f64 = 0.0003;

fn voltage_commands(log: &[Logged]) -> Vec<(f64, VoltageCommand)> {
    log.iter().filter_map(|l| VoltageCommand::decode(&l.frame).ok().map(|v| (l.t_s, v))).collect()
}

fn feedback(log: &[Logged], id: u16) -> Vec<(f64, MotorFeedback)> {
    log.iter().filter(|l| l.frame.id == id).filter_map(|l| MotorFeedback::decode(&l.frame).ok().map(|v| (l.t_s, v))).collect()
}

fn driving(run: &VcanRun) {
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    run.wait_state("Ready", Duration::from_secs(10));
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":1.0}"#);
    run.wait_state("Driving", Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(1500));
}

#[test]
fn paper_scenario_closed_loop_over_vcan_and_the_wire() {
    let scenario_path = root().join("config/scenarios/paper-4deg.toml");
    let s = Scenario::load(&scenario_path).unwrap();
    let kind = ControllerKind::ClfObserver;
    let extra = wire::daemon_toml_for(&s, kind);
    let mut run = VcanRun::start("paper", RunOptions { scenario: Some(scenario_path), daemon_extra_toml: extra, ..RunOptions::default() });
    assert_eq!(run.wait_plant(Duration::from_secs(s.duration_s as u64 + 120)), Some(0), "epw-plant ran the scenario");
    let daemon_counters = run.status()["counters"].clone();
    let log_path = run.stop();
    eprintln!("epwd events:\n{}", run.daemon_events());
    // epwd said at start what the host offers the cycle (docs/realtime.md).
    let err = std::fs::read_to_string(run.dir.join("epwd.err")).unwrap();
    let host = err.lines().find(|l| l.contains("real-time host:")).expect("epwd logs what the host offers");
    eprintln!("{host}");
    let rt = if epw_tests::procs::kernel_is_preempt_rt() { "yes" } else { "no" };
    let txq = std::fs::read_to_string("/sys/class/net/vcan0/tx_queue_len").unwrap();
    assert!(host.contains(&format!("PREEMPT_RT: {rt};")) && host.contains(&format!("txqueuelen: {};", txq.trim())), "{host}");
    eprintln!("epw-plant: {}", std::fs::read_to_string(run.dir.join("plant.json")).unwrap_or_default());
    // Issue 14, item 4: the recorded run through the real scan cycle again,
    // with the recording's configuration: every command identical.
    let replay = std::process::Command::new(epw_tests::procs::bin("epw"))
        .arg("replay")
        .arg(&log_path)
        .arg("--config")
        .arg(run.dir.join("epwd.toml"))
        .args(["--format", "json"])
        .output()
        .expect("epw replay");
    let report: serde_json::Value = serde_json::from_slice(&replay.stdout).expect("the replay report");
    eprintln!("replay of the recorded run: {report}");
    assert!(replay.status.success(), "replay differs: {}", String::from_utf8_lossy(&replay.stderr));
    assert!(report["cycles"].as_u64().unwrap() as f64 >= s.duration_s * 1000.0, "{report}");
    assert_eq!(report["differing"], 0);
    assert_eq!(report["from_start"], true);
    // Issue 22: its provenance, the inputs' SHA-256 as sha256sum gives them.
    assert_eq!(report["provenance"]["commit"], epwd::provenance::COMMIT, "{report}");
    assert_eq!(report["provenance"]["inputs"]["config_sha256"], epwd::provenance::sha256_file(&run.dir.join("epwd.toml")).unwrap());
    assert_eq!(report["provenance"]["inputs"]["log_sha256"], epwd::provenance::sha256_file(&log_path).unwrap());
    let log = wire::read_log(&log_path);
    let daemon = wire::read_daemon_trace(&run.dir.join("epwd.csv"));
    let plant = wire::read_plant_trace(&run.dir.join("plant.csv"));
    assert!(plant.len() as f64 >= s.duration_s * 1000.0 - 1.0);

    // 1. The ramp angle from PlantTruth.
    let pts = wire::truth_points(&log);
    let ramp = epw_model::geometry::recovered_slope_rad(pts.iter().copied()).unwrap().to_degrees();
    eprintln!("ramp angle from PlantTruth: {ramp:.3}°");
    assert!((ramp - 4.0).abs() <= 0.1, "{ramp}");

    // 2. Settling after every transition, as the daemon saw it: its
    //    reference against its speed estimate, on the scenario's clock.
    let (t_daemon, t_plant) = wire::origins(&log);
    let rows = wire::daemon_rows(&daemon, t_daemon - t_plant);
    let seen = sim::summarize(
        &s,
        &sim::SimRun {
            kind,
            dt_s: 1e-3,
            rows: rows.iter().filter(|r| r.t_s >= 0.0).copied().collect(),
            status: Vec::new(),
            rejected_steps: 0,
        },
    );
    for t in &seen.transitions {
        eprintln!(
            "transition {:>3} at {:5.1} s: settled in {:?} s, peak error {:.4} rad/s",
            t.to, t.t_s, t.settling_time_s, t.peak_error_rad_s
        );
    }
    // 3. The trajectory against the lockstep simulation of the same scenario,
    //    both on the scenario's (emulated) clock.
    let sim_rows = sim::run(&s, kind).rows;
    let gap = plant.iter().zip(&sim_rows).map(|(a, b)| (a.pos_m[0] - b.pos_m[0]).hypot(a.pos_m[1] - b.pos_m[1])).fold(0.0, f64::max);
    eprintln!("max xy gap to the lockstep simulation: {gap:.3} m (daemon started {:.3} s before the emulator)", t_plant - t_daemon);
    // The bound: the in-process loop (same code, no kernel) stays within
    // 2 cm. Over vcan the daemon and emulator run on their own clocks and the
    // command reaches the drive 0-3 periods later: 0.25 m over the 40 s,
    // ~15 m path, natively and in the TCG guest alike (measured in the guest:
    // 0.006-0.020 m; it was 0.22-1.27 m there while the speed estimator timed
    // samples by their arrival and read every stall as speed).
    let gap_bound = 0.25;
    let band_violations: Vec<_> = seen.transitions.iter().filter(|t| t.settling_time_s.is_none_or(|v| v > 0.8)).collect();
    let stalls = daemon.iter().filter(|d| d.latency_us > 1000.0).count();
    eprintln!(
        "tracking as the daemon saw it: RMS error {:.4} rad/s; {} of {} transitions settled within 0.8 s in the 0.2 % band; {stalls} cycles woke over 1 ms late",
        seen.rms_error_rad_s,
        seen.transitions.len() - band_violations.len(),
        seen.transitions.len()
    );
    assert!(gap < gap_bound, "trajectory gap {gap} m (bound {gap_bound} m)");
    assert!(band_violations.is_empty(), "transitions not settled within 0.8 s (0.2 % band): {band_violations:?}");
    assert!(seen.rms_error_rad_s < 0.02, "RMS tracking error {} rad/s", seen.rms_error_rad_s);

    // 3b. The voltage command is smooth: the drives' samples are timed by
    //     their own clock, so late frames do not read as speed
    //     (docs/daemon.md, "The speed estimator"). Timed by arrival, this run
    //     in the guest had V_R jump by over 10 V between consecutive periods
    //     688-931 times, mean |ΔV_R| 2.3-2.4 V.
    let steps: Vec<f64> =
        plant.windows(2).filter(|w| (5.0..35.0).contains(&w[0].t_s)).map(|w| (w[1].voltage_v[0] - w[0].voltage_v[0]).abs()).collect();
    let mean_step = steps.iter().sum::<f64>() / steps.len() as f64;
    let big_steps = steps.iter().filter(|&&d| d > 10.0).count();
    eprintln!(
        "V_R steps per period, 5-35 s: mean {mean_step:.3} V, largest {:.2} V, {big_steps} over 10 V; estimator resyncs {}",
        steps.iter().copied().fold(0.0, f64::max),
        daemon_counters["feedback_resyncs"]
    );
    // Measured in the guest: mean 0.052-0.065 V, largest 0.78-2.51 V (in process,
    // ideal timing: 0.06 V). The bounds leave room for emulated stalls and
    // sit far below what arrival timing gave.
    assert!(mean_step < 0.3, "mean voltage step {mean_step} V");
    assert!(big_steps == 0, "{big_steps} voltage steps over 10 V");

    // 4. The wire: rates, protection, ranges.
    let t0 = log.first().unwrap().t_s + 2.0;
    let t1 = t0 + (s.duration_s - 6.0);
    for (id, hz) in [
        (defs::VOLTAGE_COMMAND.id, 1000.0),
        (defs::MOTOR_FEEDBACK_R.id, 1000.0),
        (defs::MOTOR_FEEDBACK_L.id, 1000.0),
        (defs::JOYSTICK.id, 100.0),
        (defs::DRIVE_INHIBIT.id, 50.0),
        (defs::DRIVE_SUPPLY_R.id, 100.0),
        (defs::DRIVE_SUPPLY_L.id, 100.0),
        (defs::INCLINOMETER.id, 100.0),
        (defs::DAEMON_STATUS.id, 20.0),
        (defs::PLANT_TRUTH.id, 50.0),
        (0x701, 10.0),
        (0x702, 10.0),
    ] {
        let r = wire::rate_hz(&log, id, t0, t1);
        eprintln!("0x{id:03X}: {r:.1} Hz (expected {hz})");
        let tol = 0.02;
        assert!((r / hz - 1.0).abs() <= tol, "0x{id:03X} at {r} Hz, expected {hz} ± {} %", tol * 100.0);
    }
    let mut d = can_proto::pretty::Decoder::new();
    let text = std::fs::read_to_string(&log_path).unwrap();
    for (n, l) in text.lines().enumerate() {
        let _ = d.feed(n as u64 + 1, l);
    }
    let st = d.stats;
    eprintln!("decoded: {st:?}");
    assert_eq!(
        (st.protection.crc_errors, st.protection.wrong_length, st.protection.out_of_range, st.unknown_id, st.malformed_lines),
        (0, 0, 0, 0, 0),
        "{st:?}"
    );
    assert_eq!(
        (st.protection.counter_repeated, st.protection.counter_jumps, st.protection.counter_lost),
        (0, 0, 0),
        "alive counters in sequence: {st:?}"
    );
    let out = std::process::Command::new(epw_tests::procs::bin("epw")).args(["decode", "--quiet"]).arg(&log_path).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "epw decode finds no errors: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn kill_9_of_epwd_trips_the_drive_watchdogs() {
    let mut run = VcanRun::start("kill-epwd", RunOptions::default());
    driving(&run);
    VcanRun::kill9(&mut run.daemon);
    std::thread::sleep(Duration::from_millis(300));
    let log = wire::read_log(&run.stop());
    let last_cmd = voltage_commands(&log).last().unwrap().0;
    let tripped = feedback(&log, 0x040)
        .into_iter()
        .find(|(t, f)| *t > last_cmd && f.flags.watchdog_tripped)
        .expect("the watchdog flag on the wire")
        .0;
    let dt = tripped - last_cmd;
    eprintln!("kill -9 epwd: last command to watchdog tripped {:.1} ms", dt * 1e3);
    assert!(dt <= DRIVE_COMMAND_TIMEOUT_S + PERIOD_S + WORK_AND_WIRE_S, "{dt} s");
}

#[test]
fn kill_9_of_the_emulator_faults_epwd_with_enable_off() {
    let mut run = VcanRun::start("kill-plant", RunOptions::default());
    driving(&run);
    VcanRun::kill9(&mut run.plant);
    std::thread::sleep(Duration::from_millis(300));
    let st = run.status();
    assert_eq!((st["state"].as_str(), st["fault"].as_str()), (Some("Fault"), Some("FeedbackTimeout")), "{st}");
    let log = wire::read_log(&run.stop());
    let last_fb = feedback(&log, 0x040).last().unwrap().0.max(feedback(&log, 0x041).last().unwrap().0);
    let off = voltage_commands(&log).into_iter().find(|(t, v)| *t > last_fb && !v.enable).expect("Enable off on the wire").0;
    let dt = off - last_fb;
    eprintln!("kill -9 epw-plant: last feedback to Enable off {:.1} ms", dt * 1e3);
    assert!(dt <= FEEDBACK_TIMEOUT_S + PERIOD_S + WORK_AND_WIRE_S, "{dt} s");
}

#[test]
fn joystick_loss_is_a_controlled_stop() {
    let mut run = VcanRun::start("joystick", RunOptions::default());
    driving(&run);
    run.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"stop_joystick"},"duration_s":30.0}"#);
    let t0 = std::time::Instant::now();
    let st = run.wait_state("WaitNeutral", Duration::from_secs(10));
    let stop_s = t0.elapsed().as_secs_f64();
    let speed = run.plant_ctl(r#"{"cmd":"status"}"#)["status"]["speed_rad_s"][0].as_f64().unwrap();
    eprintln!("joystick lost: standstill and WaitNeutral after {stop_s:.2} s (status {})", st["fault"]);
    // Default shaping: 0.8 m/s at 0.5 m/s² with a 2 m/s³ jerk limit: 1.85 s,
    // after the 0.1 s joystick timeout; polling adds up to 50 ms.
    let bound = 2.6;
    assert!(stop_s < bound, "{stop_s}");
    assert!(speed.abs() < 0.1, "{speed}");
    let log = wire::read_log(&run.stop());
    let enabled_after_loss = voltage_commands(&log).iter().filter(|(_, v)| v.enable).count();
    assert!(enabled_after_loss > 0, "powered until standstill");
}

#[test]
fn corrupt_frames_are_counted_within_the_budget_and_fault_beyond_it() {
    let mut run = VcanRun::start("corrupt", RunOptions::default());
    driving(&run);
    for f in [
        r#"{"kind":"corrupt_crc","target":"joystick"}"#,
        r#"{"kind":"repeat_counter","target":"inclinometer"}"#,
        r#"{"kind":"wrong_length","target":"joystick"}"#,
    ] {
        run.plant_ctl(&format!(r#"{{"cmd":"fault","fault":{f},"duration_s":0.03}}"#));
        std::thread::sleep(Duration::from_millis(500));
    }
    let st = run.status();
    assert_eq!(st["state"], "Driving", "within the error budget: {st}");
    let c = &st["counters"];
    assert!(
        c["crc_errors"].as_u64().unwrap() >= 2 && c["counter_repeated"].as_u64().unwrap() >= 1 && c["wrong_length"].as_u64().unwrap() >= 2,
        "{c}"
    );
    // Beyond the budget: the inclinometer's counter jumping by 5 on every
    // frame (100 Hz) fills the error bucket (10, leaking 20/s) in about
    // 125 ms, before its 200 ms timeout. (On a drive's 1 kHz feedback the
    // shipped 5 ms feedback timeout trips first, before ten errors: that
    // fault is FeedbackTimeout, as the kill -9 test shows.)
    run.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"skip_counter","target":"inclinometer","skip":5},"duration_s":1.0}"#);
    let st = run.wait_state("Fault", Duration::from_secs(5));
    assert_eq!(st["fault"], "E2eErrors", "{st}");
    run.stop();
}

#[test]
fn a_flood_of_unrelated_frames_leaves_the_period_alone() {
    let mut run = VcanRun::start("flood", RunOptions::default());
    driving(&run);
    let before = run.status();
    // Another node floods: what the bus has left is 1 Mbit/s less the
    // schedule's 42 %, about 4300 frames/s of 135 bits; cangen sends 8-byte
    // frames with identifier 0x555 every 0.25 ms (4000/s).
    let mut cmd = std::process::Command::new("cangen");
    let mut flood =
        cmd.args(["vcan0", "-g", "0.25", "-I", "555", "-L", "8", "-D", "i", "-n", "12000"]).spawn().expect("cangen (can-utils)");
    let _ = flood.wait();
    let after = run.status();
    assert_eq!(after["state"], "Driving", "{}\n{}", after, run.daemon_events());
    let log = wire::read_log(&run.stop());
    let floods: Vec<&Logged> = log.iter().filter(|l| l.frame.id == 0x555).collect();
    let (f0, f1) = (floods.first().unwrap().t_s, floods.last().unwrap().t_s);
    let flood_rate = floods.len() as f64 / (f1 - f0);
    let cmd_rate = wire::rate_hz(&log, 0x020, f0, f1);
    let overruns = after["cycle"]["overruns"].as_u64().unwrap() - before["cycle"]["overruns"].as_u64().unwrap();
    eprintln!(
        "flood of {} frames at {flood_rate:.0} frames/s: VoltageCommand at {cmd_rate:.1} Hz, {overruns} overruns during it",
        floods.len()
    );
    assert!(floods.len() >= 3000, "the flood reached the bus: {} frames", floods.len());
    assert!((cmd_rate / 1000.0 - 1.0).abs() <= 0.02, "{cmd_rate}");
    // The kernel's receive filters keep the flood out of the daemon.
    assert_eq!(after["counters"]["ignored"].as_u64().unwrap(), before["counters"]["ignored"].as_u64().unwrap());
}

#[test]
fn off_centre_joystick_at_start_up_never_moves_the_chair() {
    let mut run = VcanRun::start("off-centre", RunOptions { initial_joystick: Some((0.0, 1.0)), ..RunOptions::default() });
    std::thread::sleep(Duration::from_secs(3));
    let st = run.status();
    assert_eq!(st["state"], "WaitNeutral", "{st}");
    let speed = run.plant_ctl(r#"{"cmd":"status"}"#)["status"]["speed_rad_s"][0].as_f64().unwrap();
    assert!(speed.abs() < 0.01, "{speed}");
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    run.wait_state("Ready", Duration::from_secs(5));
    let log = wire::read_log(&run.stop());
    let first_enable = voltage_commands(&log).into_iter().find(|(_, v)| v.enable).map(|x| x.0);
    let centred = log
        .iter()
        .filter_map(|l| match Message::decode(&l.frame) {
            Ok(Message::Joystick(j)) if j.y.abs() < 0.05 => Some(l.t_s),
            _ => None,
        })
        .next();
    assert!(first_enable.is_some() && centred.is_some());
    assert!(first_enable.unwrap() >= centred.unwrap(), "no Enable before the stick was seen centred");
}

#[test]
fn sigterm_while_driving_stops_sends_the_zero_command_and_exits_0() {
    let mut run = VcanRun::start("sigterm", RunOptions::default());
    driving(&run);
    run.signal_daemon("TERM");
    let code = run.wait_daemon(Duration::from_secs(15));
    assert_eq!(code, Some(0));
    let speed = run.plant_ctl(r#"{"cmd":"status"}"#)["status"]["speed_rad_s"][0].as_f64().unwrap();
    let log = wire::read_log(&run.stop());
    let cmds = voltage_commands(&log);
    let (_, last) = cmds.last().unwrap();
    assert!(!last.enable && last.voltage_v == [0.0, 0.0], "{last:?}");
    assert!(speed.abs() < 0.1, "stopped before exiting: {speed}");
}

/// Issue 15 over SocketCAN: the drives' DriveSupply and the joystick
/// module's DriveInhibit on the wire at their rates; epwd's status shows the
/// battery as measured and the profile; a seat raised while driving is a
/// controlled stop into Inhibited (DaemonStatus on the wire says why,
/// Enable on until the chair is at rest); the profile changes only at rest.
#[test]
fn a_drive_inhibit_over_vcan_is_a_controlled_stop_and_the_state_says_why() {
    let mut run = VcanRun::start("inhibit", RunOptions::default());
    driving(&run);
    let st = run.status();
    assert_eq!((st["battery"]["level"].as_str(), st["profile"].as_str()), (Some("Normal"), Some("outdoor")), "{st}");
    assert!((st["battery"]["voltage_v"].as_f64().unwrap() - 24.0).abs() < 0.01, "{st}");
    let refused = epwd::service::query(&run.daemon_socket, "profile indoor").unwrap();
    assert!(refused["error"].as_str().unwrap_or("").contains("only at standstill"), "{refused}");
    run.plant_ctl(r#"{"cmd":"inhibit","seat_raised":true}"#);
    let st = run.wait_state("Inhibited", Duration::from_secs(10));
    assert_eq!((st["fault"].as_str(), st["inhibit"].clone()), (Some("Inhibited"), serde_json::json!(["seat-raised"])), "{st}");
    // Held a while (DaemonStatus goes out every 50 ms), the stick still forward.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(run.status()["state"], "Inhibited");
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    run.plant_ctl(r#"{"cmd":"inhibit"}"#);
    run.wait_state("Ready", Duration::from_secs(10));
    let ok = epwd::service::query(&run.daemon_socket, "profile indoor").unwrap();
    assert_eq!(ok["profile"], "indoor", "{ok}");
    let log = wire::read_log(&run.stop());
    // The rates on the wire: 100/s from each drive, 50/s of inhibit inputs.
    let (t0, t1) = (log[0].t_s + 1.0, log.last().unwrap().t_s - 0.5);
    for (id, hz) in [(defs::DRIVE_SUPPLY_R.id, 100.0), (defs::DRIVE_SUPPLY_L.id, 100.0), (defs::DRIVE_INHIBIT.id, 50.0)] {
        let r = wire::rate_hz(&log, id, t0, t1);
        assert!((r / hz - 1.0).abs() <= 0.02, "0x{id:03X} at {r} Hz, expected {hz}");
    }
    // From the first DriveInhibit with the seat raised: Stopping, then
    // Inhibited, never Fault; Enable on until DaemonStatus says Inhibited.
    let t_set = log
        .iter()
        .find_map(|l| matches!(can_proto::DriveInhibit::decode(&l.frame), Ok(i) if i.seat_raised).then_some(l.t_s))
        .expect("the seat's frame");
    let states: Vec<(f64, can_proto::DaemonStatus)> = log
        .iter()
        .filter(|l| l.t_s >= t_set)
        .filter_map(|l| match Message::decode(&l.frame) {
            Ok(Message::DaemonStatus(d)) => Some((l.t_s, d)),
            _ => None,
        })
        .collect();
    let t_inhibited = states.iter().find(|(_, d)| d.state == can_proto::SupervisorState::Inhibited).expect("Inhibited on the wire").0;
    let first = states.iter().find(|(_, d)| d.state != can_proto::SupervisorState::Driving).unwrap().1;
    assert_eq!((first.state, first.fault), (can_proto::SupervisorState::Stopping, can_proto::FaultCode::Inhibited));
    assert!(states.iter().all(|(_, d)| d.state != can_proto::SupervisorState::Fault));
    let inhibited = states.iter().find(|(_, d)| d.state == can_proto::SupervisorState::Inhibited).unwrap().1;
    assert!(inhibited.inhibit.seat_raised && !inhibited.inhibit.charger, "{inhibited:?}");
    let cut_while_stopping = voltage_commands(&log).iter().filter(|(t, v)| *t > t_set && *t < t_inhibited - 0.2 && !v.enable).count();
    eprintln!(
        "inhibit over vcan: seat raised at {t_set:.3} s, Inhibited on the wire {:.2} s later, {cut_while_stopping} commands without Enable before",
        t_inhibited - t_set
    );
    assert_eq!(cut_while_stopping, 0, "a cut, not a controlled stop");
}

#[test]
fn emergency_stop_from_another_node_latches_until_reset_at_neutral() {
    let mut run = VcanRun::start("estop", RunOptions::default());
    driving(&run);
    run.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"emergency_stop"},"duration_s":0.1}"#);
    let st = run.wait_state("Fault", Duration::from_secs(10));
    assert_eq!(st["fault"], "EmergencyStop");
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(run.status()["state"], "Fault", "latched");
    // Reset off neutral is refused; at neutral it clears.
    run.plant_ctl(r#"{"cmd":"reset_button","duration_ms":100}"#);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(run.status()["state"], "Fault");
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    std::thread::sleep(Duration::from_millis(200));
    run.plant_ctl(r#"{"cmd":"reset_button","duration_ms":100}"#);
    run.wait_state("Ready", Duration::from_secs(5));
    run.stop();
}

/// Issue 13, item 3, the procedure that reproduced it: an EmergencyStop
/// held for 8 s while epwd is Ready at standstill, `epwd reset` every
/// 150 ms with the stick centred. While the stop stands (its frames every
/// 20 ms), not one VoltageCommand with Enable and not one DaemonStatus out
/// of Fault may appear on the wire.
#[test]
fn a_held_emergency_stop_survives_repeated_resets() {
    let mut run = VcanRun::start("estop-held", RunOptions::default());
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    run.wait_state("Ready", Duration::from_secs(10));
    run.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"emergency_stop"},"duration_s":8.0}"#);
    run.wait_state("Fault", Duration::from_secs(5));
    let t0 = std::time::Instant::now();
    let mut resets = 0;
    while t0.elapsed() < Duration::from_secs(6) {
        epwd::service::query(&run.daemon_socket, "reset").expect("epwd reset");
        resets += 1;
        std::thread::sleep(Duration::from_millis(150));
    }
    let log = wire::read_log(&run.stop());
    let stops: Vec<f64> = log.iter().filter(|l| l.frame.id == 0x010).map(|l| l.t_s).collect();
    let first_fault = log
        .iter()
        .find_map(|l| match Message::decode(&l.frame) {
            Ok(Message::DaemonStatus(d)) if d.state == can_proto::SupervisorState::Fault => Some(l.t_s),
            _ => None,
        })
        .expect("DaemonStatus in Fault");
    let last_stop = *stops.last().expect("EmergencyStop frames");
    let held = |t: f64| t > first_fault && t <= last_stop;
    let enabled = voltage_commands(&log).iter().filter(|(t, v)| held(*t) && v.enable).count();
    let not_fault = log
        .iter()
        .filter(|l| held(l.t_s))
        .filter(|l| matches!(Message::decode(&l.frame), Ok(Message::DaemonStatus(d)) if d.state != can_proto::SupervisorState::Fault))
        .count();
    eprintln!(
        "held stop: {} EmergencyStop frames over {:.2} s, {resets} resets: {enabled} VoltageCommand with Enable, {not_fault} DaemonStatus out of Fault",
        stops.len(),
        last_stop - stops[0]
    );
    assert!(resets >= 30 && stops.len() >= 200, "{resets} resets, {} stop frames", stops.len());
    assert_eq!((enabled, not_fault), (0, 0));
}

#[test]
fn timing_report_beside_cyclictest() {
    let secs: u64 = std::env::var("EPW_TIMING_S").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let mut run = VcanRun::start("timing", RunOptions::default());
    driving(&run);
    std::thread::sleep(Duration::from_secs(secs));
    let st = run.status();
    run.stop();
    let lat = &st["cycle"]["wakeup_latency_us"];
    let exec = &st["cycle"]["execution_time_us"];
    let cyc = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "cyclictest -q -m -p 80 -i 1000 -l {} -h 20000 2>&1 | grep -E '^# (Min|Avg|Max) Latencies|^# Histogram Overflows'",
            secs * 1000
        ))
        .output()
        .expect("cyclictest (rt-tests)");
    let text = String::from_utf8_lossy(&cyc.stdout);
    let max_cyclictest: f64 = text
        .lines()
        .find(|l| l.starts_with("# Max"))
        .and_then(|l| l.split_whitespace().nth(3))
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN);
    let avg_cyclictest: f64 = text
        .lines()
        .find(|l| l.starts_with("# Avg"))
        .and_then(|l| l.split_whitespace().nth(3))
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN);
    println!(
        "TIMING REPORT ({secs} s at 1 kHz{}; a report, not a gate):",
        if in_guest() {
            ", in the TCG guest on virtual time (-icount): the figures of a virtual CPU, not the daemon's real-time performance"
        } else {
            ""
        }
    );
    println!("  epwd wake-up latency: {lat}");
    println!("  epwd execution time:  {exec}");
    println!("  epwd overruns: {}", st["cycle"]["overruns"]);
    println!("  cyclictest (same period, SCHED_FIFO 80): avg {avg_cyclictest} µs, max {max_cyclictest} µs");
    println!("  ratio epwd/cyclictest: max {:.2}", lat["max_us"].as_f64().unwrap_or(f64::NAN) / max_cyclictest);
    assert!(lat["samples"].as_u64().unwrap() > secs * 900, "the loop ran: {lat}");
}

/// Issue 13 items 11-12 over vcan: with the emulated chair's brakes taking
/// 150 ms to open and to close, a start, a stop, parking, a start from
/// parked and a joystick-loss stop roll the chair back by at most 5 mm on
/// the paper's 4° ramp and on 6°, measured from the emulator's own trace
/// (downhill travel while the daemon's reference, as heard on the bus, is at
/// rest or points the other way); and every Enable rising edge on the wire
/// starts from a command within one period's slew of zero.
#[test]
fn hill_hold_over_vcan_rolls_back_at_most_5_mm() {
    for slope in [4.0, 6.0] {
        let path = std::env::temp_dir().join(format!("epw-hill-hold-{slope}.toml"));
        std::fs::write(
            &path,
            format!(
                "duration_s = 19.0\n[ground]\nslope_deg = {slope}\n[plant]\nbrake_engage_ms = 150.0\nbrake_release_ms = 150.0\n\
                 [[joystick]]\nt_s = 0.5\nposition = \"N\"\n[[joystick]]\nt_s = 3.0\nposition = \"C\"\n\
                 [[joystick]]\nt_s = 10.0\nposition = \"N\"\n[[joystick]]\nt_s = 12.0\nposition = \"C\"\n\
                 [[joystick]]\nt_s = 13.5\nposition = \"N\"\n\
                 [[fault]]\nkind = \"stop_joystick\"\nstart_s = 15.0\nduration_s = 3.9\n"
            ),
        )
        .unwrap();
        let extra = "[shaping]\nmax_forward_m_s = 0.5\n".to_string();
        let mut run = VcanRun::start(
            &format!("hill-{slope}"),
            RunOptions { scenario: Some(path), daemon_extra_toml: extra, ..RunOptions::default() },
        );
        assert_eq!(run.wait_plant(Duration::from_secs(19 + 120)), Some(0), "epw-plant ran the scenario");
        let log_path = run.stop();
        let plant = wire::read_plant_trace(&run.dir.join("plant.csv"));
        let log = wire::read_log(&log_path);
        let sin = f64::to_radians(slope).sin();
        let r = epw_model::Params::TABLE_1.wheel_radius_m;
        let mut roll_back = 0.0;
        for w in plant.windows(2) {
            let dz = w[1].pos_m[2] - w[0].pos_m[2];
            let ref_v = 0.5 * r * (w[1].yref_rad_s[0] + w[1].yref_rad_s[1]);
            let unasked = !ref_v.is_finite() || ref_v.abs() < 1e-6 || ref_v * w[1].v_m_s < 0.0;
            if dz < 0.0 && unasked {
                roll_back += -dz / sin;
            }
        }
        let cmds = voltage_commands(&log);
        let rising: Vec<_> = cmds.windows(2).filter(|w| !w[0].1.enable && w[1].1.enable).map(|w| w[1].1.voltage_v).collect();
        let drove = plant.iter().map(|x| x.v_m_s).fold(0.0, f64::max);
        let parked = cmds.iter().any(|(t, c)| c.enable && !c.release_brake && *t > cmds[0].0 + 8.0);
        eprintln!(
            "hill hold over vcan at {slope}°: roll-back {:.2} mm; {} Enable rising edges, first commands {:?}; top speed {drove:.3} m/s; parked {parked}",
            roll_back * 1e3,
            rising.len(),
            rising
        );
        assert!(drove > 0.4 && parked, "the run must drive and park");
        assert!(
            !rising.is_empty() && rising.iter().all(|v| v.iter().all(|u| u.abs() <= 0.3 + 1e-3)),
            "a voltage step when the bridges came on: {rising:?}"
        );
        assert!(roll_back <= 0.005, "rolled back {:.2} mm at {slope}°", roll_back * 1e3);
    }
}

/// Issue 24's roll-back protection over vcan: the emulated chair 1.6× as
/// heavy as configured with k 15 % low, on an 8° slope it cannot climb, the
/// stick full forward. The motors saturate and the chair starts to roll
/// back; epwd faults RollBack (DaemonStatus on the wire), takes
/// `ReleaseBrake` off in that cycle with the torque held, and drops Enable
/// after the brakes' engage time; the chair comes to rest on its brakes.
/// The whole roll-back, measured on the emulator's PlantTruth frames, is
/// within the bound of the sweeps' `roll_back_while_driving` invariant.
#[test]
fn a_chair_that_cannot_climb_brakes_over_vcan_within_the_bound() {
    let slope_deg: f64 = 8.0;
    let path = std::env::temp_dir().join("epw-roll-back.toml");
    std::fs::write(
        &path,
        format!(
            "duration_s = 8.0\n[ground]\nslope_deg = {slope_deg}\n[plant]\nmass_kg = 240.0\nk_nm_per_a = 2.4565\nbrake_engage_ms = 150.0\n\
             [[joystick]]\nt_s = 1.0\nposition = \"N\"\n"
        ),
    )
    .unwrap();
    let mut run = VcanRun::start("roll-back", RunOptions { scenario: Some(path), ..RunOptions::default() });
    assert_eq!(run.wait_plant(Duration::from_secs(8 + 120)), Some(0), "epw-plant ran the scenario");
    let log = wire::read_log(&run.stop());
    let statuses: Vec<(f64, can_proto::DaemonStatus)> = log
        .iter()
        .filter_map(|l| match Message::decode(&l.frame) {
            Ok(Message::DaemonStatus(d)) => Some((l.t_s, d)),
            _ => None,
        })
        .collect();
    let t_fault = statuses
        .iter()
        .find(|(_, d)| d.fault == can_proto::FaultCode::RollBack)
        .map(|(t, _)| *t)
        .unwrap_or_else(|| panic!("no RollBack on the wire; last status {:?}", statuses.last()));
    assert_eq!(statuses.last().map(|(_, d)| (d.state, d.fault)), Some((can_proto::SupervisorState::Fault, can_proto::FaultCode::RollBack)));
    // The commands around the fault: ReleaseBrake off by the status that
    // says so (it goes out every 50 ms), the torque held with Enable for the
    // brakes' engage time and on until the wheels slow (the brakes biting
    // the rolling chair: cycle/src/brake.rs), then the bridges off.
    let cmds = voltage_commands(&log);
    let brake_off = cmds.iter().find(|(t, c)| *t > t_fault - 0.06 && !c.release_brake).map(|(t, _)| *t).expect("ReleaseBrake off");
    let bridges_off = cmds.iter().find(|(t, c)| *t > brake_off && !c.enable).map(|(t, _)| *t).expect("Enable off");
    let held = bridges_off - brake_off;
    // The roll-back on PlantTruth: from the highest point before the fault
    // to where the chair rests.
    let truth: Vec<(f64, f64)> = log
        .iter()
        .filter_map(|l| match Message::decode(&l.frame) {
            Ok(Message::PlantTruth(t)) => Some((l.t_s, t.z_m)),
            _ => None,
        })
        .collect();
    let top = truth.iter().filter(|(t, _)| *t <= t_fault).map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
    let end = truth.last().expect("PlantTruth on the wire").1;
    // The creep on the brakes over the last 4 s: PlantTruth's height is in
    // millimetres, 7.2 mm along an 8° slope, so one second could read 0 or
    // 7.2 mm of the same 1.5 mm/s (the emulated brake's friction is smoothed
    // within 0.01 rad/s of standstill); over 4 s the quantum is 1.8 mm/s.
    const CREEP_S: f64 = 4.0;
    let before = truth.iter().rev().find(|(t, _)| *t <= truth.last().unwrap().0 - CREEP_S).expect("4 s of truth").1;
    let sin = slope_deg.to_radians().sin();
    let rolled = (top - end) / sin;
    // The sweeps' bound for this world (tools/src/sim/sweep/invariants.rs):
    // detection at roll_back_m, the brakes' engage time + 5 periods with no
    // help from the motors, then the brakes alone.
    let t1 = epw_model::Params::TABLE_1;
    let bound = epw_tools::sim::sweep::roll_back_bound_m(epw_tools::sim::sweep::RollBackWorld {
        slope_rad: slope_deg.to_radians(),
        mass_kg: 240.0,
        wheel_radius_m: t1.wheel_radius_m,
        gravity_m_s2: t1.gravity_m_s2,
        brake_torque_nm: 40.0,
        brake_engage_s: 0.150,
        roll_back_m: 0.05,
        period_s: 1e-3,
    })
    .expect("within its brakes");
    eprintln!(
        "roll-back over vcan on {slope_deg}°: RollBack on the wire at {t_fault:.3} s, ReleaseBrake off at {brake_off:.3} s, Enable off {:.0} ms later; rolled back {rolled:.3} m on PlantTruth (bound {bound:.3} m); creeping {:.1} mm/s over the last 4 s",
        held * 1e3,
        (before - end).abs() / sin / CREEP_S * 1e3
    );
    // Closing 150 ms and two periods' transport, then the wheels slowing by
    // 0.1 rad/s under the brakes (the emulated brakes close in 150 ms too).
    assert!((0.140..=0.200).contains(&held), "the torque held {:.0} ms with the brakes closing (engage 150 ms)", held * 1e3);
    assert!(rolled > 0.05 && rolled <= bound, "rolled back {rolled:.3} m, bound {bound:.3} m");
    assert!((before - end).abs() / sin / CREEP_S < 0.005, "still rolling on the brakes");
}

/// Issue 14, item 5: a person at the bench sends an EmergencyStop by hand,
/// `epw encode … | cansend`: epwd accepts it (valid CRC and counter) and
/// latches the stop; the same frame with one bit of its CRC flipped is
/// refused and counted.
#[test]
fn frames_from_epwd_encode_are_accepted_by_epwd() {
    let mut run = VcanRun::start("encode", RunOptions::default());
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    run.wait_state("Ready", Duration::from_secs(10));
    let encode = |args: &[&str]| {
        let out = std::process::Command::new(epw_tests::procs::bin("epw")).arg("encode").args(args).output().expect("epw encode");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap().trim().to_string()
    };
    let cansend = |line: &str| {
        let st = std::process::Command::new("cansend").args(["vcan0", line]).status().expect("cansend");
        assert!(st.success(), "cansend {line}");
    };
    // A corrupt one first: refused, and the state stays Ready.
    let good = encode(&["EmergencyStop", "Source=4", "Reason=Button", "--counter", "0"]);
    let (id, hex) = good.split_once('#').unwrap();
    let crc = u8::from_str_radix(&hex[..2], 16).unwrap() ^ 0x01;
    let before = run.status()["counters"]["crc_errors"].as_u64().unwrap_or(0);
    cansend(&format!("{id}#{crc:02X}{}", &hex[2..]));
    std::thread::sleep(Duration::from_millis(200));
    let st = run.status();
    assert_eq!(st["state"], "Ready", "a corrupt stop is not acted on: {st}");
    assert_eq!(st["counters"]["crc_errors"].as_u64().unwrap_or(0), before + 1, "{st}");
    for c in 1..4u8 {
        cansend(&encode(&["EmergencyStop", "Source=4", "Reason=Button", "--counter", &c.to_string()]));
    }
    let st = run.wait_state("Fault", Duration::from_secs(5));
    assert_eq!(st["fault"], "EmergencyStop", "{st}");
    run.stop();
}

/// Issue 14, item 3, over the kernel's CAN stack: `epw commission` on
/// vcan0 against `epw-plant` playing chair-b (config/commission/chair-b.toml:
/// eight parameters 20-40 % off Table 1, 16-bit encoders, noisy offset
/// currents), on blocks and then on the floor; `epw identify` on the two
/// logs epwd recorded. Every identified value within the issue's bounds
/// (electrical 3 %, mechanical 5 %) and its 99 % interval holding the truth.
#[test]
fn commissioning_chair_b_over_vcan_identifies_it() {
    epw_tests::procs::require_vcan();
    let dir = std::env::temp_dir().join("epw-run-commission");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let chair = std::fs::read_to_string(root().join("config/commission/chair-b.toml")).unwrap();
    let cfg = dir.join("epwd.toml");
    let base = std::fs::read_to_string(root().join("config/epwd.toml")).unwrap().replace("interface = \"can0\"", "interface = \"vcan0\"");
    std::fs::write(&cfg, epw_tests::procs::merge_toml(&base, "[cycle]\ncounts_per_rev = 65536\n")).unwrap();
    for stage in ["blocks", "floor"] {
        let scenario = dir.join(format!("chair-b-{stage}.toml"));
        std::fs::write(&scenario, chair.replace("[plant]\n", &format!("[plant]\non_blocks = {}\n", stage == "blocks"))).unwrap();
        let mut plant = std::process::Command::new(epw_tests::procs::bin("epw-plant"))
            .args(["run", "--interface", "vcan0", "--scenario"])
            .arg(&scenario)
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(dir.join(format!("plant-{stage}.err"))).unwrap())
            .spawn()
            .expect("epw-plant starts");
        let out = std::process::Command::new(epw_tests::procs::bin("epw"))
            .args(["commission", "--stage", stage, "--yes", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(&dir)
            .output()
            .expect("epw commission");
        let _ = plant.kill();
        let _ = plant.wait();
        eprintln!("{}", String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "commission {stage}: {}", String::from_utf8_lossy(&out.stdout));
    }
    let params = dir.join("params.toml");
    let out = std::process::Command::new(epw_tests::procs::bin("epw"))
        .arg("identify")
        .arg(dir.join("commission-blocks.log"))
        .arg(dir.join("commission-floor.log"))
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&params)
        .output()
        .expect("epw identify");
    assert!(out.status.success(), "identify: {}", String::from_utf8_lossy(&out.stderr));
    let keep = root().join("target/vcan-runs/commission");
    let _ = std::fs::create_dir_all(&keep);
    for f in
        ["commission-blocks.log", "commission-floor.log", "params.toml", "params.json", "commission-blocks.json", "commission-floor.json"]
    {
        let _ = std::fs::copy(dir.join(f), keep.join(f));
    }
    let id: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("params.json")).unwrap()).unwrap();
    let truth = epw_tools::sim::Scenario::load(&root().join("config/commission/chair-b.toml")).unwrap().world;
    let rows = [
        ("ra_ohm", &id["ra_ohm"], truth.ra_ohm, 3.0),
        ("la_h", &id["la_h"], truth.la_h, 3.0),
        ("k_nm_per_a", &id["k_nm_per_a"], truth.k_nm_per_a, 3.0),
        ("J + I_w", &id["inertia_kg_m2"], truth.j_kg_m2 + truth.wheel_inertia_kg_m2, 5.0),
        ("B + μv", &id["viscous_nm_s_per_rad"], truth.b_nm_s_per_rad + truth.mu_viscous_nm_s_per_rad, 5.0),
        ("mass_kg", &id["chassis"]["mass_kg"], truth.mass_kg, 5.0),
        ("yaw_inertia_kg_m2", &id["chassis"]["yaw_inertia_kg_m2"], truth.yaw_inertia_kg_m2, 5.0),
        ("mu_coulomb", &id["chassis"]["mu_coulomb"], truth.mu_coulomb, 5.0),
    ];
    let mut failed = Vec::new();
    for (name, e, t, bound) in rows {
        let (v, h) = (e["value"].as_f64().unwrap(), e["half_width"].as_f64().unwrap());
        let err = (v / t - 1.0) * 100.0;
        eprintln!("over vcan: {name:<18} true {t:<10.6} identified {v:.6} ± {h:.6} ({err:+.3} %)");
        if err.abs() > bound || (v - t).abs() > h {
            failed.push(name);
        }
    }
    assert!(failed.is_empty(), "outside the bound or the interval: {failed:?}");
}

/// Issue 14, item 4: a recorded log played back onto vcan0 with canplayer
/// is heard unchanged, frame for frame, and decodes with no protection
/// error (the bus's own tools and epwd's agree on the format both ways).
#[test]
fn a_log_played_back_with_canplayer_is_heard_unchanged() {
    epw_tests::procs::require_vcan();
    let dir = std::env::temp_dir().join("epw-run-canplayer");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Two seconds of the paper's study from the lockstep simulator.
    let s = Scenario::load(&root().join("config/scenarios/paper-4deg.toml")).unwrap();
    let mut ls = epw_tools::sim::lockstep::Lockstep::with_setup(
        &s,
        epw_tools::sim::lockstep::DaemonSetup::for_scenario(&s, ControllerKind::ClfObserver),
        epw_plant::PlantConfig::default(),
    )
    .unwrap();
    ls.tap();
    let mut text = String::new();
    let mut sent = Vec::new();
    for _ in 0..2000 {
        let t = ls.t_s;
        ls.step();
        ls.drain_tap(|f| {
            can_proto::log::write_line(&mut text, 1.0e9 + t, "vcan0", f).unwrap();
            text.push('\n');
            sent.push(*f);
        });
    }
    let input = dir.join("recorded.log");
    std::fs::write(&input, &text).unwrap();
    let heard_path = dir.join("heard.log");
    let mut candump = std::process::Command::new("candump")
        .args(["-L", "vcan0"])
        .stdout(std::fs::File::create(&heard_path).unwrap())
        .spawn()
        .expect("candump");
    std::thread::sleep(Duration::from_millis(300));
    let st = std::process::Command::new("canplayer").arg("-I").arg(&input).status().expect("canplayer");
    assert!(st.success(), "canplayer");
    std::thread::sleep(Duration::from_millis(500));
    let _ = candump.kill();
    let _ = candump.wait();
    let heard: Vec<can_proto::Frame> = wire::read_log(&heard_path).iter().map(|l| l.frame).collect();
    eprintln!("canplayer: {} frames recorded, {} heard", sent.len(), heard.len());
    assert_eq!(heard.len(), sent.len());
    assert!(heard == sent, "the frames differ");
    let dec = std::process::Command::new(epw_tests::procs::bin("epw")).args(["decode", "--quiet"]).arg(&heard_path).status().unwrap();
    assert!(dec.success(), "epw decode found protection errors in what canplayer sent");
}

/// Issue 27, the bridge's CAN side on the kernel's bus: `epw-ros2` on
/// vcan0 beside epwd and the emulator, a scripted ROS 2 peer (`ros2_peer`,
/// a second DDS participant on loopback) publishing `/cmd_vel` 0.5 m/s at
/// 20 Hz for 10 s and listening to `/odom`. The user hands over with the
/// autonomy button; the chair follows; when the peer stops publishing the
/// stop begins within 0.5 s of its last command on the wire (candump's
/// stamps) and ends within the shaper's stop; every frame of the run
/// decodes, none refused; `/odom` reached the peer at 50 Hz.
#[test]
fn the_ros2_bridge_over_vcan_with_a_scripted_peer() {
    use epw_tests::procs::bin;
    use std::process::{Command, Stdio};
    // Discovery's multicast on loopback (the guest's only other link is
    // the emulator's user network, which DDS must not need).
    let _ = Command::new("ip").args(["link", "set", "lo", "multicast", "on"]).status();
    let _ = Command::new("ip").args(["route", "add", "224.0.0.0/4", "dev", "lo"]).stderr(Stdio::null()).status();
    let extra = "[[profiles]]\nname = \"outdoor\"\nautonomy = true\n".to_string();
    let mut run = VcanRun::start("ros2", RunOptions { daemon_extra_toml: extra, ..RunOptions::default() });
    run.wait_state("Ready", Duration::from_secs(10));
    let dir = run.dir.clone();
    let mut bridge = Command::new(bin("epw-ros2"))
        .args(["--can", "vcan0", "--domain", "11"])
        .stderr(std::fs::File::create(dir.join("bridge.err")).unwrap())
        .spawn()
        .expect("epw-ros2");
    let mut peer = Command::new(bin("ros2_peer"))
        .args(["--domain", "11", "--publish-s", "10", "--listen-s", "4", "--out"])
        .arg(dir.join("peer.json"))
        .stderr(std::fs::File::create(dir.join("peer.err")).unwrap())
        .spawn()
        .expect("ros2_peer");
    // The first commands reach epwd (discovery done), then the user presses.
    let t0 = std::time::Instant::now();
    while run.status()["counters"]["valid_autonomy"].as_u64().unwrap_or(0) == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(8),
            "no AutonomyCommand reached epwd: {}",
            std::fs::read_to_string(dir.join("bridge.err")).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    run.plant_ctl(r#"{"cmd":"autonomy_button","duration_ms":100}"#);
    run.wait_state("Driving", Duration::from_secs(3));
    std::thread::sleep(Duration::from_secs(3));
    let w = run.plant_ctl(r#"{"cmd":"status"}"#)["status"]["speed_rad_s"].clone();
    let v = 0.5 * epw_model::Params::default().wheel_radius_m * (w[0].as_f64().unwrap() + w[1].as_f64().unwrap());
    assert!((v - 0.5).abs() < 0.01, "the autonomy's 0.5 m/s: {v} m/s");
    assert_eq!(peer.wait().unwrap().code(), Some(0), "{}", std::fs::read_to_string(dir.join("peer.err")).unwrap_or_default());
    let st = run.wait_state("Ready", Duration::from_secs(5));
    let c = &st["counters"];
    let _ = Command::new("kill").arg("-TERM").arg(bridge.id().to_string()).status();
    assert_eq!(bridge.wait().unwrap().code(), Some(0), "epw-ros2's exit");
    let bridge_err = std::fs::read_to_string(dir.join("bridge.err")).unwrap_or_default();
    let peer_json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("peer.json")).unwrap()).unwrap();
    let log = wire::read_log(&run.stop());
    eprintln!("epw-ros2: {}", bridge_err.trim());
    eprintln!("ros2_peer: {peer_json}");
    assert_eq!((c["autonomy_engaged"].as_u64(), c["autonomy_stale"].as_u64()), (Some(1), Some(1)), "{c}");
    assert_eq!((c["crc_errors"].as_u64(), c["counter_lost"].as_u64(), c["counter_repeated"].as_u64()), (Some(0), Some(0), Some(0)), "{c}");
    // Every frame of the run decodes.
    let bad: Vec<_> = log.iter().filter(|l| Message::decode(&l.frame).is_err()).map(|l| l.frame).collect();
    assert!(bad.is_empty(), "{} frames did not decode: {:?}", bad.len(), &bad[..bad.len().min(5)]);
    let cmds = wire::of(&log, defs::AUTONOMY_COMMAND.id);
    assert!(cmds.len() >= 150 && cmds.len() as u64 == c["valid_autonomy"].as_u64().unwrap(), "{} commands on the wire, {c}", cmds.len());
    // The stop after the last command: the references fall within 0.5 s,
    // and reach zero within the shaper's stop from 0.5 m/s.
    let last = cmds.last().unwrap().t_s;
    let refs: Vec<(f64, f64)> = wire::of(&log, defs::DRIVE_REFERENCE.id)
        .iter()
        .filter_map(|l| match Message::decode(&l.frame) {
            Ok(Message::DriveReference(r)) => Some((l.t_s, r.omega_rad_s[0] + r.omega_rad_s[1])),
            _ => None,
        })
        .collect();
    let cruise = refs.iter().rev().find(|(t, _)| *t <= last).unwrap().1;
    let begin = refs.iter().find(|(t, w)| *t > last && *w < cruise - 1e-3).expect("the references never fell").0;
    let rest = refs.iter().find(|(t, w)| *t > begin && w.abs() < 1e-3).expect("never at rest").0;
    eprintln!(
        "ros2 over vcan: the stop began {:.3} s after the last command on the wire, at rest {:.3} s later",
        begin - last,
        rest - begin
    );
    assert!(begin - last <= 0.5, "{} s", begin - last);
    assert!(rest - begin <= 1.25 + 0.1, "{} s", rest - begin);
    // /odom at 50 Hz at the peer, which heard the cruise.
    assert!(peer_json["odom_rate_hz"].as_f64().unwrap() >= 49.0 && peer_json["odom"].as_u64().unwrap() > 400, "{peer_json}");
    assert!((peer_json["top_v_m_s"].as_f64().unwrap() - 0.5).abs() < 0.01, "{peer_json}");
    assert_eq!(peer_json["last_v_m_s"].as_f64(), Some(0.0), "{peer_json}");
}

/// Issue 26 over vcan: each alternative input module (the emulator's switch
/// array, sip-and-puff sensor and head array) drives the chair through
/// epwd in a profile of its own, its frames at 50 Hz and epwd's
/// InputStatus at 10 Hz on the wire; a latched drive (switches,
/// sip-and-puff) ends when the stop switch's wire breaks (FaultCode
/// StopSwitch on the wire) within the stopping distance + 5 cm, from the
/// first frame that reads it open; the head array stops when its pad is
/// let go.
#[test]
fn each_alternative_input_drives_over_vcan_and_a_broken_stop_switch_ends_a_latched_drive() {
    use can_proto::{FaultCode, InputStatus, PlantTruth};
    let runs = [
        (
            "switches",
            "latched",
            r#"{"cmd":"switches"}"#,
            r#"{"cmd":"switches","forward":true}"#,
            r#"{"cmd":"switches"}"#,
            defs::SWITCH_INPUT.id,
        ),
        (
            "sip_puff",
            "latched",
            r#"{"cmd":"sip_puff","pressure_pa":0.0}"#,
            r#"{"cmd":"sip_puff","pressure_pa":3000.0}"#,
            r#"{"cmd":"sip_puff","pressure_pa":0.0}"#,
            defs::SIP_PUFF_INPUT.id,
        ),
        (
            "head_array",
            "proportional",
            r#"{"cmd":"head_array","back":0.0}"#,
            r#"{"cmd":"head_array","back":1.0}"#,
            r#"{"cmd":"head_array","back":1.0}"#,
            defs::HEAD_ARRAY_INPUT.id,
        ),
    ];
    let limits = epw_control::ShaperLimits::default();
    for (input, drive, rest, go, after, id) in runs {
        let extra = format!(
            "[inputs]\nstop_switch = true\n[[profiles]]\nname = \"{input}\"\ninput = \"{input}\"\ndrive = \"{drive}\"\nshaping = {{}}\n"
        );
        let mut run = VcanRun::start(&format!("input-{input}"), RunOptions { daemon_extra_toml: extra, ..RunOptions::default() });
        run.plant_ctl(rest);
        run.wait_state("Ready", Duration::from_secs(10));
        run.plant_ctl(go);
        std::thread::sleep(Duration::from_millis(300));
        run.plant_ctl(after);
        run.wait_state("Driving", Duration::from_secs(5));
        std::thread::sleep(Duration::from_millis(4000));
        assert_eq!(run.status()["state"], "Driving", "{input}: the drive held");
        if drive == "latched" {
            run.plant_ctl(r#"{"cmd":"stop_switch","closed":false}"#);
            run.wait_state("WaitNeutral", Duration::from_secs(10));
        } else {
            run.plant_ctl(rest);
            run.wait_state("Ready", Duration::from_secs(10));
        }
        std::thread::sleep(Duration::from_millis(1000));
        let log = wire::read_log(&run.stop());
        let (t0, t1) = (log[0].t_s + 1.0, log.last().unwrap().t_s - 0.5);
        let fitted = log.iter().find(|l| l.frame.id == id).expect("the module's frames").t_s + 0.5;
        let module_hz = wire::rate_hz(&log, id, fitted, t1);
        let status_hz = wire::rate_hz(&log, defs::INPUT_STATUS.id, t0, t1);
        assert!(
            (module_hz / 50.0 - 1.0).abs() <= 0.02 && (status_hz / 10.0 - 1.0).abs() <= 0.05,
            "{input}: {module_hz} Hz, InputStatus {status_hz} Hz"
        );
        let status: Vec<InputStatus> =
            log.iter().filter(|l| l.frame.id == defs::INPUT_STATUS.id).filter_map(|l| InputStatus::decode(&l.frame).ok()).collect();
        assert!(
            status.iter().all(|s| s.input.name().to_lowercase().replace("sippuff", "sip_puff").replace("headarray", "head_array") == input),
            "{input}: {:?}",
            status.last()
        );
        if drive == "latched" {
            assert!(status.iter().any(|s| s.latched == can_proto::Direction::Forward), "{input}: never latched on the wire");
        }
        // The drive's end on the wire: the stop switch's first open frame,
        // or the pad let go; the travel from there by PlantTruth.
        let mut pressed = false;
        let t_end = log
            .iter()
            .find_map(|l| {
                let end = match Message::decode(&l.frame) {
                    Ok(Message::SwitchInput(m)) => !m.stop_switch_closed,
                    Ok(Message::SipPuffInput(m)) => !m.stop_switch_closed,
                    Ok(Message::HeadArrayInput(m)) => {
                        let let_go = pressed && m.back == 0.0;
                        pressed |= m.back > 0.5;
                        let_go
                    }
                    _ => false,
                };
                end.then_some(l.t_s)
            })
            .expect("the end on the wire");
        let truth: Vec<(f64, PlantTruth)> = log
            .iter()
            .filter(|l| l.frame.id == defs::PLANT_TRUTH.id)
            .filter_map(|l| PlantTruth::decode(&l.frame).ok().map(|p| (l.t_s, p)))
            .collect();
        let at = truth.iter().position(|(t, _)| *t >= t_end).unwrap();
        let step = |k: usize| (truth[k].1.x_m - truth[k - 1].1.x_m).hypot(truth[k].1.y_m - truth[k - 1].1.y_m);
        let v0 = step(at) / (truth[at].0 - truth[at - 1].0);
        let travel: f64 = (at + 1..truth.len()).map(step).sum();
        let bound = limits.stopping_distance_m(v0) + 0.05;
        eprintln!(
            "{input} over vcan: {module_hz:.1} Hz, InputStatus {status_hz:.1} Hz; the end at {v0:.3} m/s, {travel:.3} m to rest (bound {bound:.3})"
        );
        assert!(v0 > 0.5 && travel <= bound, "{input}: {travel} m from {v0} m/s");
        if drive == "latched" {
            let faults: Vec<FaultCode> = log
                .iter()
                .filter(|l| l.t_s >= t_end && l.frame.id == defs::DAEMON_STATUS.id)
                .filter_map(|l| can_proto::DaemonStatus::decode(&l.frame).ok().map(|d| d.fault))
                .collect();
            assert!(faults.contains(&FaultCode::StopSwitch), "{input}: no StopSwitch on the wire");
        }
    }
}

/// Issue 26, seating over vcan: epwd with `[seating] enabled`, epw-plant's
/// seat module fitted. At standstill the tilt moves while its control is
/// held (once the chair is parked) and the drive's top speed follows its
/// band; held again while driving, the request is refused (counted) and
/// nothing moves; the lift raised above its top band locks driving
/// (InhibitSeat on the wire, no motion when the stick asks). On the wire:
/// SeatStatus and SeatRequest at 20 Hz, SeatCommand at 20 Hz and more (at
/// once on a change), every SeatCommand while the chair moves a stop.
#[test]
fn the_seat_over_vcan_moves_only_at_standstill_and_its_band_caps_the_drive() {
    use can_proto::{DaemonStatus, PlantTruth, SeatCommand, SeatMove, SeatStatus};
    let extra = "[seating]\nenabled = true\n".to_string();
    let mut run = VcanRun::start("seat", RunOptions { daemon_extra_toml: extra, ..RunOptions::default() });
    run.plant_ctl(r#"{"cmd":"seat_fit"}"#);
    run.wait_state("Ready", Duration::from_secs(10));
    let sleep = |ms| std::thread::sleep(Duration::from_millis(ms));
    run.plant_ctl(r#"{"cmd":"seat_control","control":"tilt_up"}"#);
    sleep(3000);
    run.plant_ctl(r#"{"cmd":"seat_control","control":"none"}"#);
    sleep(500);
    let st = run.status();
    let tilt = st["seat"]["angle_deg"]["tilt"].as_f64().unwrap();
    assert!((8.5..=12.0).contains(&tilt) && st["seat"]["speed_cap_m_s"] == 0.6, "{}", st["seat"]);
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":1.0}"#);
    sleep(2000);
    run.plant_ctl(r#"{"cmd":"seat_control","control":"tilt_up"}"#);
    sleep(3000);
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    run.plant_ctl(r#"{"cmd":"seat_control","control":"none"}"#);
    run.wait_state("Ready", Duration::from_secs(10));
    let counters = run.status()["counters"].clone();
    run.plant_ctl(r#"{"cmd":"seat_control","control":"lift_up"}"#);
    sleep(6500);
    run.plant_ctl(r#"{"cmd":"seat_control","control":"none"}"#);
    run.wait_state("Inhibited", Duration::from_secs(10));
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":1.0}"#);
    sleep(1500);
    assert_eq!(run.status()["state"], "Inhibited", "locked: the stick moves nothing");
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    let log = wire::read_log(&run.stop());
    assert!(counters["seat_refused"].as_u64() >= Some(1) && counters["seat_moves"].as_u64() >= Some(1), "{counters}");
    let (t0, t1) = (log[0].t_s + 1.0, log.last().unwrap().t_s - 0.5);
    let status_hz = wire::rate_hz(&log, defs::SEAT_STATUS.id, t0, t1);
    let request_hz = wire::rate_hz(&log, defs::SEAT_REQUEST.id, t0, t1);
    let command_hz = wire::rate_hz(&log, defs::SEAT_COMMAND.id, t0, t1);
    assert!(
        (status_hz / 20.0 - 1.0).abs() <= 0.03 && (request_hz / 20.0 - 1.0).abs() <= 0.03 && command_hz >= 19.8,
        "SeatStatus {status_hz} Hz, SeatRequest {request_hz} Hz, SeatCommand {command_hz} Hz"
    );
    // The chair's speed by PlantTruth, each frame's step; the seat's
    // angles and epwd's moves as they were on the wire then.
    let truth: Vec<(f64, PlantTruth)> = log
        .iter()
        .filter(|l| l.frame.id == defs::PLANT_TRUTH.id)
        .filter_map(|l| PlantTruth::decode(&l.frame).ok().map(|p| (l.t_s, p)))
        .collect();
    let speed: Vec<(f64, f64)> = truth
        .windows(2)
        .map(|w| (w[1].0, (w[1].1.x_m - w[0].1.x_m).hypot(w[1].1.y_m - w[0].1.y_m) / (w[1].0 - w[0].0).max(1e-6)))
        .collect();
    let moving = |t: f64| speed.iter().any(|&(ts, v)| (ts - t).abs() <= 0.03 && v > 0.01);
    let top = speed.iter().map(|s| s.1).fold(0.0, f64::max);
    let seat: Vec<(f64, SeatStatus)> = log
        .iter()
        .filter(|l| l.frame.id == defs::SEAT_STATUS.id)
        .filter_map(|l| SeatStatus::decode(&l.frame).ok().map(|s| (l.t_s, s)))
        .collect();
    let commands: Vec<(f64, SeatCommand)> = log
        .iter()
        .filter(|l| l.frame.id == defs::SEAT_COMMAND.id)
        .filter_map(|l| SeatCommand::decode(&l.frame).ok().map(|c| (l.t_s, c)))
        .collect();
    let moved_while_driving = commands.iter().filter(|(t, c)| moving(*t) && c.moves != [SeatMove::Stop; 4]).count();
    let driving_tilts: Vec<f64> = seat.iter().filter(|(t, _)| moving(*t)).map(|(_, s)| s.angle_deg[0]).collect();
    let tilt_spread =
        driving_tilts.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b)) - driving_tilts.iter().fold(f64::INFINITY, |a, b| a.min(*b));
    let inhibit_seat = log
        .iter()
        .filter(|l| l.frame.id == defs::DAEMON_STATUS.id)
        .filter_map(|l| DaemonStatus::decode(&l.frame).ok())
        .any(|d| d.inhibit.seat_raised && d.state == can_proto::SupervisorState::Inhibited);
    let lift_max = seat.iter().map(|(_, s)| s.angle_deg[3]).fold(0.0, f64::max);
    eprintln!(
        "seat over vcan: SeatStatus {status_hz:.1} Hz, SeatRequest {request_hz:.1} Hz, SeatCommand {command_hz:.1} Hz; tilt {tilt:.1}°, \
         top speed {top:.3} m/s (band 0.60), tilt spread while driving {tilt_spread:.2}°, lift to {lift_max:.1}° (locked above 15°)"
    );
    assert!((0.55..=0.62).contains(&top), "the band's 0.60 m/s: {top}");
    assert_eq!(moved_while_driving, 0, "a SeatCommand moved an actuator while the chair moved");
    assert!(!driving_tilts.is_empty() && tilt_spread <= 0.1, "the tilt moved while driving: {tilt_spread}°");
    assert!(inhibit_seat && lift_max > 15.0, "locked above the lift's top band");
}

/// The paper scenario's file with the emulated chair's drives CiA 402
/// (`[plant] drives = "cia402"`), in the run's directory.
fn paper_with_cia402_drives() -> std::path::PathBuf {
    let text = std::fs::read_to_string(root().join("config/scenarios/paper-4deg.toml")).unwrap();
    let path = std::env::temp_dir().join("paper-4deg-cia402.toml");
    std::fs::write(&path, format!("{text}\n[plant]\ndrives = \"cia402\"\n")).unwrap();
    path
}

const CIA402_DAEMON: &str = "\n[drives]\nprotocol = \"cia402\"\n";

/// The tracking RMS of a run as the daemon saw it (its reference against
/// its measured speed), on the scenario's clock.
fn daemon_rms(s: &Scenario, kind: ControllerKind, run: &VcanRun, log: &[Logged]) -> f64 {
    let daemon = wire::read_daemon_trace(&run.dir.join("epwd.csv"));
    let (t_daemon, t_plant) = wire::origins(log);
    let rows = wire::daemon_rows(&daemon, t_daemon - t_plant);
    let run = sim::SimRun {
        kind,
        dt_s: 1e-3,
        rows: rows.iter().filter(|r| r.t_s >= 0.0).copied().collect(),
        status: Vec::new(),
        rejected_steps: 0,
    };
    sim::summarize(s, &run).rms_error_rad_s
}

/// The tracking RMS of a run at the wheels: the daemon's reference against
/// the emulator's own wheel speeds (its trace), on the scenario's clock.
fn truth_rms(s: &Scenario, kind: ControllerKind, run: &VcanRun, log: &[Logged]) -> f64 {
    let daemon = wire::read_daemon_trace(&run.dir.join("epwd.csv"));
    let plant = wire::read_plant_trace(&run.dir.join("plant.csv"));
    let (t_daemon, t_plant) = wire::origins(log);
    let rows = wire::merged_rows(&plant, &daemon, t_daemon - t_plant);
    let run = sim::SimRun { kind, dt_s: 1e-3, rows, status: Vec::new(), rejected_steps: 0 };
    sim::summarize(s, &run).rms_error_rad_s
}

/// Issue 25: `paper-4deg` with CiA 402 drives over vcan, against the native
/// contract's run of the same scenario on the same bench.
#[test]
fn paper_scenario_with_cia402_drives_over_vcan_tracks_as_the_native_contract() {
    let scenario_path = root().join("config/scenarios/paper-4deg.toml");
    let s = Scenario::load(&scenario_path).unwrap();
    let kind = ControllerKind::ClfObserver;
    let extra = wire::daemon_toml_for(&s, kind);
    let limit = Duration::from_secs(s.duration_s as u64 + 120);
    let mut native = VcanRun::start(
        "paper-native",
        RunOptions { scenario: Some(scenario_path), daemon_extra_toml: extra.clone(), ..RunOptions::default() },
    );
    assert_eq!(native.wait_plant(limit), Some(0));
    let native_log = wire::read_log(&native.stop());
    let rms_native = daemon_rms(&s, kind, &native, &native_log);
    let truth_native = truth_rms(&s, kind, &native, &native_log);

    let mut run = VcanRun::start(
        "paper-cia402",
        RunOptions {
            scenario: Some(paper_with_cia402_drives()),
            daemon_extra_toml: format!("{extra}{CIA402_DAEMON}"),
            ..RunOptions::default()
        },
    );
    assert_eq!(run.wait_plant(limit), Some(0), "epw-plant ran the scenario");
    let log_path = run.stop();
    eprintln!("epwd events:\n{}", run.daemon_events());
    let log = wire::read_log(&log_path);
    // No fault while the scenario ran (after it, the emulator has gone and
    // the feedback with it).
    let t_end = log.iter().filter(|l| l.frame.id == defs::PLANT_TRUTH.id).map(|l| l.t_s).next_back().unwrap();
    let faulted = log.iter().find(|l| {
        l.t_s < t_end - 0.05
            && matches!(can_proto::Message::decode(&l.frame), Ok(can_proto::Message::DaemonStatus(d)) if d.state == can_proto::SupervisorState::Fault)
    });
    assert!(faulted.is_none(), "epwd in Fault at {:?} s", faulted.map(|l| l.t_s));
    let rms = daemon_rms(&s, kind, &run, &log);
    let truth = truth_rms(&s, kind, &run, &log);
    eprintln!(
        "paper-4deg over vcan, the daemon's view (its reference against its measured speed): RMS {rms:.5} rad/s with CiA 402 drives, {rms_native:.5} rad/s native: ratio {:.3}",
        rms / rms_native
    );
    eprintln!(
        "paper-4deg over vcan, the wheels (the daemon's reference against PlantTruth's speed): RMS {truth:.5} rad/s with CiA 402 drives, {truth_native:.5} rad/s native: ratio {:.3}",
        truth / truth_native
    );
    assert!(truth <= 1.1 * truth_native, "{truth} vs {truth_native}");

    // The bring-up: from epwd's first frame (its NMT reset) to both drives
    // started, and from the first Enable operation to the statusword's
    // Operation enabled.
    let t_first = log.iter().find(|l| l.frame.id == 0x000).map(|l| l.t_s).expect("an NMT command");
    let started = |node: u8| log.iter().find(|l| l.frame.id == 0x000 && l.frame.bytes() == [0x01, node]).map(|l| l.t_s).expect("NMT start");
    let t_started = started(2).max(started(3));
    let t_enable = log.iter().find(|l| l.frame.id == 0x302 && l.frame.bytes() == [0x0F, 0x00]).map(|l| l.t_s).expect("Enable operation");
    let t_enabled = log
        .iter()
        .find(|l| {
            l.t_s >= t_enable
                && l.frame.id == 0x182
                && l.frame.len == 6
                && (u16::from_le_bytes([l.frame.data[0], l.frame.data[1]]) & 0x6F) == 0x27
        })
        .map(|l| l.t_s)
        .expect("Operation enabled");
    eprintln!(
        "bring-up over vcan: both drives started {:.0} ms after epwd's first frame; Operation enabled {:.1} ms after the first Enable operation",
        (t_started - t_first) * 1e3,
        (t_enabled - t_enable) * 1e3
    );
    assert!(t_started - t_first < 0.5, "{} s", t_started - t_first);
    assert!(t_enabled - t_enable < 0.01, "{} s", t_enabled - t_enable);

    // The candump of the run decodes clean, CANopen named.
    let mut d = can_proto::pretty::Decoder::new();
    let text = std::fs::read_to_string(&log_path).unwrap();
    for (n, l) in text.lines().enumerate() {
        let rec = d.feed(n as u64 + 1, l).unwrap_or_else(|e| panic!("line {}: {e:?}", n + 1));
        if let Some(r) = rec {
            assert!(r.is_clean(), "line {}: {l}: {}", n + 1, can_proto::pretty::format_record(&r));
        }
    }
    let st = d.stats;
    eprintln!("decoded: {} frames, {} CANopen, valid {}", st.frames, st.canopen, st.valid);
    assert!(!st.has_errors() && st.valid == st.frames && st.canopen > 100_000, "{st:?}");
}

/// Issue 25, over vcan with CiA 402 drives: an E-stop is a quick stop in
/// the cycle that hears it; a drive's EMCY a DriveFault with its record in
/// the black box; a drive's heartbeat lost both drives disabled within the
/// consumer time and three cycles.
#[test]
fn cia402_drives_over_vcan_quick_stop_emcy_and_lost_heartbeat() {
    let mut run = VcanRun::start(
        "cia402-faults",
        RunOptions { daemon_extra_toml: CIA402_DAEMON.into(), scenario: Some(cia402_flat()), ..RunOptions::default() },
    );
    driving(&run);
    run.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"emergency_stop"},"duration_s":0.1}"#);
    assert_eq!(run.wait_state("Fault", Duration::from_secs(10))["fault"], "EmergencyStop");
    std::thread::sleep(Duration::from_millis(800));
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    std::thread::sleep(Duration::from_millis(200));
    run.plant_ctl(r#"{"cmd":"reset_button","duration_ms":100}"#);
    driving(&run);
    run.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"drive_fault","target":"feedback_r","error_code":17168},"duration_s":0.1}"#);
    assert_eq!(run.wait_state("Fault", Duration::from_secs(10))["fault"], "DriveFault");
    std::thread::sleep(Duration::from_millis(800));
    run.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    std::thread::sleep(Duration::from_millis(200));
    run.plant_ctl(r#"{"cmd":"reset_button","duration_ms":100}"#);
    driving(&run);
    run.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"stop_heartbeats"},"duration_s":30.0}"#);
    assert_eq!(run.wait_state("Fault", Duration::from_secs(10))["fault"], "DriveFault");
    std::thread::sleep(Duration::from_millis(300));
    let log_path = run.stop();
    eprintln!("epwd events:\n{}", run.daemon_events());
    let log = wire::read_log(&log_path);
    let rpdo2 = |l: &Logged, node: u16, cw: u16| l.frame.id == 0x300 + node && l.frame.bytes() == cw.to_le_bytes();
    // The E-stop: its first frame, and the quick stop to each drive.
    let t_stop = log.iter().find(|l| l.frame.id == defs::EMERGENCY_STOP.id).map(|l| l.t_s).unwrap();
    for node in [2u16, 3] {
        let t_qs = log.iter().find(|l| l.t_s >= t_stop && rpdo2(l, node, 0x0002)).map(|l| l.t_s).expect("quick stop");
        eprintln!("E-stop over vcan: quick stop to node {node} {:.2} ms after the E-stop frame", (t_qs - t_stop) * 1e3);
        assert!(t_qs - t_stop <= PERIOD_S + WORK_AND_WIRE_S, "{} s: not in the cycle that heard it", t_qs - t_stop);
    }
    // The EMCY, and its record in the black box.
    let t_emcy =
        log.iter().find(|l| l.frame.id == 0x082 && l.frame.len == 8 && l.frame.data[..2] == [0x10, 0x43]).map(|l| l.t_s).expect("the EMCY");
    let c = epwd::service::blackbox::read(&run.dir.join("faults.log")).unwrap();
    let causes: Vec<&str> = c.records.iter().map(|r| r.cause.as_str()).collect();
    eprintln!("black box: {causes:?}; EMCY at {t_emcy:.3} s");
    assert!(causes.contains(&"EmergencyStop") && causes.iter().filter(|c| **c == "DriveFault").count() >= 2, "{causes:?}");
    // The DriveFaults' records name the drive and why: the EMCY's code and
    // its meaning, then the lost heartbeat.
    let drives: Vec<_> = c.records.iter().filter_map(|r| r.drive.as_ref()).collect();
    eprintln!("black box, the drives: {drives:?}");
    assert!(
        drives.iter().any(|d| d.wheel == "R" && d.node == 2 && d.error_code == Some(0x4310) && d.meaning == "motor over-temperature"),
        "{drives:?}"
    );
    assert!(drives.iter().any(|d| d.fault == "heartbeat lost"), "{drives:?}");
    // The heartbeat: its last frame from node 3 before the end, then both disabled.
    let t_hb = log.iter().filter(|l| l.frame.id == 0x703).map(|l| l.t_s).next_back().unwrap();
    let t_off = log.iter().find(|l| l.t_s > t_hb && rpdo2(l, 3, 0x0000)).map(|l| l.t_s).expect("disabled");
    let consumer_s = epw_cycle::cia402::DrivesConfig::default().heartbeat_consumer_ms as f64 * 1e-3;
    eprintln!(
        "heartbeat lost over vcan: node 3 disabled {:.1} ms after its last heartbeat (consumer {:.0} ms)",
        (t_off - t_hb) * 1e3,
        consumer_s * 1e3
    );
    assert!(t_off - t_hb <= consumer_s + 3.0 * PERIOD_S + WORK_AND_WIRE_S, "{} s", t_off - t_hb);
}

/// A flat, empty scenario with CiA 402 drives (the stick from the control socket).
fn cia402_flat() -> std::path::PathBuf {
    let path = std::env::temp_dir().join("flat-cia402.toml");
    std::fs::write(&path, "name = \"flat-cia402\"\nduration_s = 600.0\n[plant]\ndrives = \"cia402\"\n").unwrap();
    path
}
