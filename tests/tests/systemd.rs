//! epwd under a real systemd: the bench's second guest, whose PID 1 is
//! Debian's systemd (`xtask/src/systemd_guest.rs`, `cargo xtask systemd`).
//! epwd is installed by running the README's "Installing on a wheelchair
//! computer" block itself, with vcan0 (made by a `.netdev`,
//! `tests/systemd/`) in place of can0; then: READY and the STATUS line, the
//! user, SCHED_FIFO and locked memory read from `/proc`, `systemctl reload`
//! returning only once applied, systemd's watchdog against a stopped epwd
//! while the drive boards' watchdogs zero the voltage, `systemctl stop`
//! while driving, and the journal's MESSAGE_IDs.
//!
//! Compiled only with `--features systemd`, run only in that guest, as root,
//! one test at a time (they share the one service). New tests of the
//! service under systemd go here; tests of the bus go in `vcan.rs`.
#![cfg(feature = "systemd")]

use can_proto::{MotorFeedback, VoltageCommand, defs};
use epw_tests::procs::{bin, candump_to, plant_ctl_at, root};
use epw_tests::wire::{self, Logged};
use epwd::service::journal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const UNIT: &str = "epwd@vcan0.service";
const SOCKET: &str = "/run/epwd/epwd.sock";
/// The unit's WatchdogSec and RestartSec, s (`systemd/epwd@.service`).
const WATCHDOG_S: f64 = 1.0;
const RESTART_S: f64 = 1.0;
/// The emulator's drive command timeout, one period, and the noticing
/// node's work and wire time, s (as in `vcan.rs`).
const DRIVE_COMMAND_TIMEOUT_S: f64 = 0.020;
const PERIOD_S: f64 = 0.001;
const WORK_AND_WIRE_S: f64 = 0.0003;

/// Runs `cmd` with sh; returns (exit code, stdout + stderr).
fn sh(cmd: &str) -> (i32, String) {
    let out = Command::new("sh").arg("-c").arg(cmd).output().unwrap_or_else(|e| panic!("sh -c {cmd}: {e}"));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.code().unwrap_or(-1), text)
}

fn sh_ok(cmd: &str) -> String {
    let (code, text) = sh(cmd);
    assert_eq!(code, 0, "`{cmd}` failed:\n{text}");
    text
}

/// `systemctl show -p NAME --value` of the unit.
fn show(prop: &str) -> String {
    sh_ok(&format!("systemctl show -p {prop} --value {UNIT}")).trim().to_string()
}

fn main_pid() -> u32 {
    show("MainPID").parse().unwrap()
}

/// The unit's journal entries of one kind, as JSON objects.
fn journal_entries(message_id: &str) -> Vec<serde_json::Value> {
    let (_, text) = sh(&format!("journalctl --no-pager -o json -u {UNIT} MESSAGE_ID={message_id}"));
    text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
}

/// Waits (up to 10 s: journald is asynchronous) for an entry of that kind
/// that `ok` accepts.
fn wait_journal(what: &str, message_id: &str, ok: impl Fn(&serde_json::Value) -> bool) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        if let Some(e) = journal_entries(message_id).into_iter().find(|e| ok(e)) {
            return e;
        }
        if t0.elapsed() > Duration::from_secs(10) {
            let (_, all) = sh(&format!("journalctl --no-pager -o verbose -u {UNIT} | tail -60"));
            panic!("no journal entry {what} (MESSAGE_ID={message_id}); the unit's journal ends:\n{all}");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The README's "Installing on a wheelchair computer" block, as this guest
/// runs it: without sudo and the build (`cargo xtask systemd` built and
/// linted the package on the host), `dpkg -i` of that package in place of
/// `apt install` (this guest has dpkg, not apt), vcan0's `.netdev` and
/// `.network` in place of can0's `.network`, epwd@vcan0 in place of
/// epwd@can0, without the `usermod` (the access test makes its own users).
/// Each substitution must find its line, so the README cannot drift from
/// what is tested.
fn readme_install_commands() -> Vec<String> {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let start = readme.find("## Installing on a wheelchair computer").expect("README: Installing on a wheelchair computer");
    let block = &readme[start..];
    let block = &block[block.find("```sh\n").expect("a sh block") + 6..];
    let block = &block[..block.find("```").unwrap()];
    let (mut built, mut package, mut network, mut instance, mut operator) = (false, false, false, false, false);
    let mut cmds = Vec::new();
    for line in block.lines() {
        let line = line.split(" #").next().unwrap().trim();
        if line.is_empty() {
            continue;
        }
        if line == "cargo xtask deb" {
            built = true;
            continue;
        }
        let mut c = line.replace("sudo ", "");
        if let Some(deb) = c.strip_prefix("apt install ./") {
            let deb = root().join(deb.trim());
            assert!(deb.exists(), "the README's package {} was not built", deb.display());
            package = true;
            // The full path: busybox's sh prefers its own applets, and
            // busybox has a dpkg that runs no maintainer script.
            c = format!("/usr/bin/dpkg -i {}", deb.display());
        }
        if c.contains("80-can0.network") {
            network = true;
            for f in ["80-vcan0.netdev", "80-vcan0.network"] {
                cmds.push(format!("install -D -m 0644 tests/systemd/{f} /etc/systemd/network/{f}"));
            }
            continue;
        }
        if c.starts_with("usermod ") {
            operator = true;
            continue;
        }
        if c.contains("epwd@can0") {
            instance = true;
            c = c.replace("epwd@can0", "epwd@vcan0");
        }
        cmds.push(c);
    }
    assert!(built && package && network && instance && operator, "the README's install block changed shape: {block}");
    cmds
}

static INSTALLED: OnceLock<()> = OnceLock::new();

/// Installs epwd once, as the README says, and checks that each step worked.
fn install() {
    INSTALLED.get_or_init(|| {
        assert!(std::env::var_os("EPW_SYSTEMD_GUEST").is_some(), "these tests run in the systemd guest (cargo xtask systemd)");
        assert_eq!(sh_ok("cat /proc/1/comm").trim(), "systemd", "PID 1 is systemd");
        for c in readme_install_commands() {
            eprintln!("# {c}");
            let (code, text) = sh(&c);
            if code != 0 {
                let (_, journal) = sh(&format!("journalctl --no-pager -u {UNIT} | tail -40"));
                panic!("`{c}` failed ({code}):\n{text}\nthe unit's journal ends:\n{journal}");
            }
            eprint!("{text}");
        }
        let t0 = Instant::now();
        while !Path::new("/sys/class/net/vcan0").exists() {
            assert!(t0.elapsed() < Duration::from_secs(10), "systemd-networkd made no vcan0 from the .netdev");
            std::thread::sleep(Duration::from_millis(50));
        }
    });
}

/// candump and the emulator around the service.
struct Bench {
    dir: PathBuf,
    candump: Option<Child>,
    plant: Option<Child>,
    plant_socket: PathBuf,
}

impl Bench {
    /// A fresh start of the service with candump and the emulator around it.
    fn start(name: &str) -> Bench {
        install();
        let _ = sh(&format!("systemctl stop {UNIT}; systemctl reset-failed {UNIT}"));
        let dir = std::env::temp_dir().join(format!("epw-systemd-{name}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let candump = candump_to(&dir.join("bus.log"));
        // `systemctl start` of a Type=notify unit returns at READY=1.
        sh_ok(&format!("systemctl start {UNIT}"));
        assert_eq!(show("ActiveState"), "active");
        let plant_socket = dir.join("plant.sock");
        let plant = Command::new(bin("epw-plant"))
            .args(["run", "--interface", "vcan0", "--control-socket"])
            .arg(&plant_socket)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join("plant.err")).unwrap())
            .spawn()
            .expect("epw-plant");
        let t0 = Instant::now();
        while !plant_socket.exists() {
            assert!(t0.elapsed() < Duration::from_secs(10), "the emulator's socket did not appear");
            std::thread::sleep(Duration::from_millis(20));
        }
        Bench { dir, candump: Some(candump), plant: Some(plant), plant_socket }
    }

    fn plant_ctl(&self, json: &str) -> serde_json::Value {
        plant_ctl_at(&self.plant_socket, json)
    }

    fn speed_rad_s(&self) -> f64 {
        self.plant_ctl(r#"{"cmd":"status"}"#)["status"]["speed_rad_s"][0].as_f64().unwrap()
    }

    fn status(&self) -> serde_json::Value {
        epwd::service::query(Path::new(SOCKET), "status").unwrap_or_else(|e| panic!("epwd status: {e:#}"))
    }

    fn wait_state(&self, state: &str, limit: Duration) -> serde_json::Value {
        let t0 = Instant::now();
        loop {
            if let Ok(s) = epwd::service::query(Path::new(SOCKET), "status")
                && s["state"] == state
            {
                return s;
            }
            if t0.elapsed() > limit {
                let (_, log) = sh(&format!("journalctl --no-pager -u {UNIT} | tail -30"));
                panic!("epwd never reached {state}; its journal ends:\n{log}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Ready at neutral, then full forward for 1.5 s.
    fn drive(&self) {
        self.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
        self.wait_state("Ready", Duration::from_secs(10));
        self.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":1.0}"#);
        self.wait_state("Driving", Duration::from_secs(5));
        std::thread::sleep(Duration::from_millis(1500));
    }

    /// Stops the service (if running), the emulator and candump; returns
    /// the bus as candump recorded it.
    fn finish(&mut self) -> Vec<Logged> {
        let _ = sh(&format!("systemctl stop {UNIT}"));
        for c in [self.plant.take(), self.candump.take()].into_iter().flatten() {
            let mut c = c;
            let _ = Command::new("kill").arg("-TERM").arg(c.id().to_string()).status();
            std::thread::sleep(Duration::from_millis(200));
            let _ = c.kill();
            let _ = c.wait();
        }
        let keep = root().join("target/systemd-runs").join(self.dir.file_name().unwrap());
        let _ = std::fs::create_dir_all(&keep);
        let _ = std::fs::copy(self.dir.join("bus.log"), keep.join("bus.log"));
        wire::read_log(&self.dir.join("bus.log"))
    }
}

/// A test that fails mid-way leaves no emulator behind to disturb the
/// next one (two emulators on one bus are two drives per side).
impl Drop for Bench {
    fn drop(&mut self) {
        for c in [self.plant.take(), self.candump.take()].into_iter().flatten() {
            let mut c = c;
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn voltage_commands(log: &[Logged]) -> Vec<(f64, VoltageCommand)> {
    log.iter().filter_map(|l| VoltageCommand::decode(&l.frame).ok().map(|v| (l.t_s, v))).collect()
}

fn feedback(log: &[Logged], id: u16) -> Vec<(f64, MotorFeedback)> {
    log.iter().filter(|l| l.frame.id == id).filter_map(|l| MotorFeedback::decode(&l.frame).ok().map(|v| (l.t_s, v))).collect()
}

/// A field of /proc/PID/status, in kB or as text.
fn proc_status(pid: u32, key: &str) -> String {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(&format!("{key}:")))
        .unwrap_or_else(|| panic!("{key} in /proc/{pid}/status"))
        .trim()
        .to_string()
}

fn kb(s: &str) -> u64 {
    s.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn a_installed_as_the_readme_says_it_is_ready_as_user_epwd_in_sched_fifo_with_memory_locked() {
    let mut b = Bench::start("install");
    assert_eq!(show("SubState"), "running");
    sh_ok(&format!("systemd-analyze verify {UNIT}"));
    // The STATUS= line in `systemctl status`.
    let status = sh(&format!("systemctl status --no-pager {UNIT}")).1;
    let text = show("StatusText");
    assert!(text.contains('(') && status.contains(&format!("Status: \"{text}\"")), "{status}");
    // The user.
    let pid = main_pid();
    let passwd = std::fs::read_to_string("/etc/passwd").unwrap();
    let uid =
        passwd.lines().find(|l| l.starts_with("epwd:")).expect("systemd-sysusers made user epwd").split(':').nth(2).unwrap().to_string();
    assert_ne!(uid, "0");
    let uids: Vec<String> = proc_status(pid, "Uid").split_whitespace().map(str::to_string).collect();
    assert_eq!(uids, vec![uid.clone(); 4], "real, effective, saved and file-system uid are epwd's");
    // The scan cycle's thread: SCHED_FIFO at its priority.
    let mut cycle = None;
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap().flatten() {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap();
        if comm.trim() == "epwd-cycle" {
            cycle = Some(t.path());
        }
    }
    let cycle = cycle.expect("a thread named epwd-cycle");
    let stat = std::fs::read_to_string(cycle.join("stat")).unwrap();
    let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split_whitespace().collect();
    // proc(5): field 40 rt_priority, 41 policy; `fields` starts at field 3.
    let (rt_priority, policy): (u32, u32) = (fields[37].parse().unwrap(), fields[38].parse().unwrap());
    assert_eq!((policy, rt_priority), (1, 80), "SCHED_FIFO (1) at priority 80: {stat}");
    // mlockall: the whole resident set locked.
    let (locked, rss) = (kb(&proc_status(pid, "VmLck")), kb(&proc_status(pid, "VmRSS")));
    eprintln!("epwd pid {pid} uid {uid}: cycle thread SCHED_FIFO {rt_priority}, VmLck {locked} kB of VmRSS {rss} kB");
    assert!(locked > 1000 && locked * 10 >= rss * 9, "VmLck {locked} kB, VmRSS {rss} kB");
    let st = b.status();
    assert_eq!((st["realtime"]["fifo"].as_bool(), st["realtime"]["memory_locked"].as_bool()), (Some(true), Some(true)), "{st}");
    // The journal's start entry says so too.
    let e = wait_journal("started", journal::STARTED, |e| e["EPW_INTERFACE"] == "vcan0");
    assert_eq!(
        (e["EPW_FIFO"].as_str(), e["EPW_MEMORY_LOCKED"].as_str(), e["PRIORITY"].as_str()),
        (Some("true"), Some("true"), Some("5")),
        "{e}"
    );
    // And what the host offers the cycle, read inside the unit's sandbox
    // (docs/realtime.md), against the guest's own files.
    let h = wait_journal("realtime-host", journal::REALTIME_HOST, |_| true);
    let rt = if epw_tests::procs::kernel_is_preempt_rt() { "yes" } else { "no" };
    let txq = std::fs::read_to_string("/sys/class/net/vcan0/tx_queue_len").unwrap();
    assert_eq!((h["EPW_PREEMPT_RT"].as_str(), h["EPW_TX_QUEUE_LEN"].as_str()), (Some(rt), Some(txq.trim())), "{h}");
    b.finish();
}

#[test]
fn b_systemctl_reload_returns_only_once_the_reload_is_applied_at_standstill() {
    let mut b = Bench::start("reload");
    b.drive();
    let file = "/etc/epwd/epwd.toml";
    let original = std::fs::read_to_string(file).unwrap();
    assert!(original.contains("max_accel_m_s2 = 0.5"), "config/epwd.toml's acceleration limit moved");
    std::fs::write(file, original.replace("max_accel_m_s2 = 0.5", "max_accel_m_s2 = 0.4")).unwrap();
    let before = b.status()["reloads"]["applied"].as_u64().unwrap();
    let t0 = Instant::now();
    let mut reload = Command::new("systemctl").args(["reload", UNIT]).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    assert!(reload.try_wait().unwrap().is_none(), "systemctl reload returned while the chair was driving");
    assert_eq!(show("ActiveState"), "reloading");
    assert_eq!(b.status()["reload_pending"], true);
    let neutral = Instant::now();
    b.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    let st = reload.wait_with_output().unwrap();
    let (returned_s, after_neutral_s) = (t0.elapsed().as_secs_f64(), neutral.elapsed().as_secs_f64());
    assert!(st.status.success(), "systemctl reload: {}", String::from_utf8_lossy(&st.stderr));
    let s = b.status();
    eprintln!(
        "systemctl reload returned {returned_s:.2} s after it was called, {after_neutral_s:.2} s after the stick went to neutral: {}",
        s["reloads"]
    );
    assert_eq!(s["reloads"]["applied"].as_u64(), Some(before + 1), "{s}");
    assert_eq!(s["reload_pending"], false);
    assert!(b.speed_rad_s().abs() < 0.1, "applied at standstill");
    assert_eq!(show("ActiveState"), "active", "READY=1 after RELOADING=1");
    wait_journal("reload applied", journal::RELOAD_APPLIED, |e| e["EPW_GENERATION"].as_str() == Some(&(before + 1).to_string()));
    std::fs::write(file, original).unwrap();
    b.finish();
}

#[test]
fn c_systemctl_stop_while_driving_is_a_controlled_stop_ending_in_the_zero_command() {
    let mut b = Bench::start("stop");
    b.drive();
    let moving = b.speed_rad_s();
    assert!(moving > 1.0, "driving at {moving} rad/s");
    let stop_at = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    sh_ok(&format!("systemctl stop {UNIT}"));
    assert_eq!((show("Result").as_str(), show("ExecMainStatus").as_str()), ("success", "0"), "exit 0 after the controlled stop");
    let speed = b.speed_rad_s();
    let log = b.finish();
    let cmds = voltage_commands(&log);
    let (t_last, last) = cmds.last().unwrap();
    assert!(!last.enable && last.voltage_v == [0.0, 0.0], "the last command is the zero command with Enable off: {last:?}");
    assert!(speed.abs() < 0.1, "at rest before epwd exited: {speed} rad/s");
    // Controlled: epwd kept commanding, braking, for the stop's length.
    assert!(cmds[0].0 < stop_at && *t_last > stop_at, "candump's clock and the guest's agree");
    let enabled_after = cmds.iter().filter(|(t, v)| *t > stop_at && v.enable).count();
    eprintln!(
        "systemctl stop at {moving:.2} rad/s: {enabled_after} enabled commands while braking, last command at {t_last:.3} s, speed {speed:.3} rad/s"
    );
    assert!(enabled_after > 500, "braked under control for over 0.5 s, not cut: {enabled_after} commands");
    wait_journal("shutdown requested", journal::SHUTDOWN_REQUESTED, |_| true);
    wait_journal("stopped", journal::STOPPED, |_| true);
}

#[test]
fn d_a_stopped_epwd_is_killed_and_restarted_by_the_watchdog_and_the_drive_boards_zero_the_voltage() {
    let mut b = Bench::start("watchdog");
    b.drive();
    let (pid, restarts) = (main_pid(), show("NRestarts").parse::<u32>().unwrap());
    let t0 = Instant::now();
    sh_ok(&format!("kill -STOP {pid}"));
    let limit = Duration::from_secs_f64(WATCHDOG_S + RESTART_S + 3.0);
    loop {
        let now_pid = main_pid();
        if now_pid != pid && now_pid != 0 && show("ActiveState") == "active" {
            break;
        }
        assert!(t0.elapsed() < limit, "not restarted within {limit:?}: {}", sh(&format!("systemctl status --no-pager {UNIT}")).1);
        std::thread::sleep(Duration::from_millis(50));
    }
    let restarted_s = t0.elapsed().as_secs_f64();
    assert_eq!(show("NRestarts").parse::<u32>().unwrap(), restarts + 1);
    let (_, log) = sh(&format!("journalctl --no-pager -u {UNIT}"));
    assert!(log.contains("Watchdog timeout"), "systemd's watchdog fired:\n{log}");
    b.wait_state("WaitNeutral", Duration::from_secs(5));
    let log = b.finish();
    // On the wire: the stopped process's last command, the drive boards'
    // watchdogs tripping after it, then the new process's first command.
    let cmds = voltage_commands(&log);
    let gap = cmds.windows(2).max_by(|a, b| (a[1].0 - a[0].0).total_cmp(&(b[1].0 - b[0].0))).unwrap();
    let (last_old, first_new) = (gap[0].0, gap[1].0);
    assert!(gap[0].1.enable, "the stopped epwd was driving");
    assert!(!gap[1].1.enable && gap[1].1.voltage_v == [0.0, 0.0], "the new epwd starts with the zero command: {:?}", gap[1].1);
    for id in [defs::MOTOR_FEEDBACK_R.id, defs::MOTOR_FEEDBACK_L.id] {
        let tripped = feedback(&log, id)
            .into_iter()
            .find(|(t, f)| *t > last_old && f.flags.watchdog_tripped)
            .unwrap_or_else(|| panic!("drive {id:#x}'s watchdog flag on the wire"))
            .0;
        let dt = tripped - last_old;
        assert!(dt <= DRIVE_COMMAND_TIMEOUT_S + PERIOD_S + WORK_AND_WIRE_S, "drive {id:#x}: tripped {dt} s after the last command");
        let held = feedback(&log, id).into_iter().filter(|(t, _)| *t > tripped && *t < first_new).all(|(_, f)| f.flags.watchdog_tripped);
        assert!(held, "drive {id:#x} stays tripped (zero volts) until the new epwd commands it");
        eprintln!("drive {id:#x}: watchdog tripped {:.1} ms after the last command", dt * 1e3);
    }
    let silent_s = first_new - last_old;
    eprintln!("kill -STOP epwd: restarted (active again) after {restarted_s:.2} s; the bus had no command for {silent_s:.2} s");
    assert!((WATCHDOG_S * 0.5..=WATCHDOG_S + RESTART_S + 3.0).contains(&silent_s), "{silent_s} s");
}

#[test]
fn e_faults_and_transitions_are_journal_entries_with_a_message_id_per_kind() {
    let mut b = Bench::start("journal");
    b.drive();
    b.plant_ctl(r#"{"cmd":"fault","fault":{"kind":"emergency_stop"},"duration_s":0.1}"#);
    b.wait_state("Fault", Duration::from_secs(10));
    let pid = main_pid().to_string();
    let e = wait_journal("fault", journal::FAULT, |e| e["_PID"].as_str() == Some(&pid));
    assert_eq!(
        (e["EPW_CAUSE"].as_str(), e["EPW_TO"].as_str(), e["PRIORITY"].as_str()),
        (Some("EmergencyStop"), Some("Fault"), Some("3")),
        "{e}"
    );
    assert_eq!(e["EPW_FAULT_CODE"].as_str().map(|c| c.parse::<u8>().is_ok()), Some(true), "{e}");
    assert!(e["EPW_T_S"].as_str().unwrap().parse::<f64>().unwrap() > 0.0);
    let drove =
        wait_journal("transition to Driving", journal::TRANSITION, |e| e["_PID"].as_str() == Some(&pid) && e["EPW_TO"] == "Driving");
    assert_eq!((drove["EPW_FROM"].as_str(), drove["EPW_CAUSE"].as_str()), (Some("Ready"), Some("None")), "{drove}");
    // The black box under the unit's StateDirectory, read by `epwd faults`.
    let t0 = Instant::now();
    let record = loop {
        let (code, out) = sh("epwd faults --config /etc/epwd/epwd.toml --format json");
        if let Some(r) =
            out.lines().filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok()).find(|r| r["cause"] == "EmergencyStop")
        {
            assert_eq!(code, 0);
            break r;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no EmergencyStop in the fault log: {out}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(record["cycles"].as_array().map(|c| c.len()), Some(200), "the last 200 ms of cycles");
    let st = std::fs::metadata("/var/lib/epwd/faults.log").unwrap();
    assert_eq!(std::os::unix::fs::MetadataExt::uid(&st).to_string(), sh_ok("id -u epwd").trim(), "written by the service's user");
    // No field under the journald layer's default F_ prefix.
    let (_, all) = sh(&format!("journalctl --no-pager -o json -u {UNIT} _PID={pid}"));
    for l in all.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert!(v.as_object().unwrap().keys().all(|k| !k.starts_with("F_")), "{l}");
    }
    b.finish();
}

#[test]
fn f_the_package_is_installed_with_its_conffile_man_pages_completions_and_catalog() {
    let mut b = Bench::start("package");
    let s = sh_ok("/usr/bin/dpkg-query -W -f '${Status} ${Version} ${Conffiles}' epwd");
    assert!(s.starts_with("install ok installed 0.1.0") && s.contains("/etc/epwd/epwd.toml"), "{s}");
    // What the unit runs is the package's: the unit file, the binary.
    // (/lib is /usr/lib here, as on Debian's merged /usr.)
    let fragment = std::fs::canonicalize(show("FragmentPath")).unwrap();
    assert_eq!(fragment, std::fs::canonicalize("/usr/lib/systemd/system/epwd@.service").unwrap());
    let files = sh_ok("/usr/bin/dpkg-query -L epwd");
    for f in [
        "/usr/bin/epwd",
        "/usr/bin/epw",
        "/usr/bin/epw-plant",
        "/usr/lib/sysusers.d/epwd.conf",
        "/usr/lib/tmpfiles.d/epwd.conf",
        "/usr/lib/systemd/catalog/epwd.catalog",
        "/usr/share/man/man1/epwd-status.1.gz",
        "/usr/share/bash-completion/completions/epwd",
        "/usr/share/doc/epwd/README.md",
        "/usr/share/doc/epwd/docs/daemon.md",
    ] {
        assert!(files.lines().any(|l| l == f) && Path::new(f).exists(), "{f} not installed by the package");
    }
    let exe = std::fs::read_link(format!("/proc/{}/exe", main_pid())).unwrap();
    assert_eq!(exe, Path::new("/usr/bin/epwd"));
    // The version names the commit it was built from.
    let v = sh_ok("epwd --version");
    assert_eq!(v.trim(), format!("epwd {}", epwd::provenance::LONG_VERSION));
    // journalctl --update-catalog (the postinst) put every kind in the catalog.
    let cat = sh_ok("journalctl --list-catalog");
    for (name, id) in journal::KINDS {
        assert!(cat.lines().any(|l| l.starts_with(id) && l.contains("epwd")), "{name} ({id}) not in the journal's catalog:\n{cat}");
    }
    // The groups sysusers made, and the socket every user may reach.
    let group = std::fs::read_to_string("/etc/group").unwrap();
    assert!(group.lines().any(|l| l.starts_with("epwd-status:")) && group.lines().any(|l| l.starts_with("epwd-control:")), "{group}");
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(std::fs::metadata(SOCKET).unwrap().permissions().mode() & 0o777, 0o666);
    assert_eq!(std::fs::metadata("/run/epwd").unwrap().permissions().mode() & 0o777, 0o755);
    b.finish();
}

/// Runs `cmd` with sh as user `name` (its uid, primary group and
/// supplementary groups from the guest's files, as login would set them).
fn sh_as(name: &str, cmd: &str) -> (i32, String) {
    use std::os::unix::process::CommandExt;
    let uid: u32 = sh_ok(&format!("id -u {name}")).trim().parse().unwrap();
    let gid: u32 = sh_ok(&format!("id -g {name}")).trim().parse().unwrap();
    let groups: Vec<libc::gid_t> = sh_ok(&format!("id -G {name}")).split_whitespace().map(|g| g.parse().unwrap()).collect();
    let mut c = Command::new("sh");
    c.arg("-c").arg(cmd).env("HOME", "/tmp");
    // SAFETY: between fork and exec only async-signal-safe calls: setgroups, setgid, setuid.
    unsafe {
        c.pre_exec(move || {
            if libc::setgroups(groups.len(), groups.as_ptr()) != 0 || libc::setgid(gid) != 0 || libc::setuid(uid) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = c.output().unwrap_or_else(|e| panic!("{cmd} as {name}: {e}"));
    (out.status.code().unwrap_or(-1), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

#[test]
fn g_three_users_an_operator_reads_a_controller_resets_and_the_rest_are_refused_counted_and_journalled() {
    let mut b = Bench::start("access");
    // Three users as an administrator would make them: an operator in
    // epwd-status, an attendant in epwd-control, and someone in neither.
    std::fs::create_dir_all("/etc/sysusers.d").unwrap();
    std::fs::write(
        "/etc/sysusers.d/epw-test-users.conf",
        "u alice - \"operator\" /tmp /bin/sh\nm alice epwd-status\nu bob - \"attendant\" /tmp /bin/sh\nm bob epwd-control\nu carol - \"guest\" /tmp /bin/sh\n",
    )
    .unwrap();
    sh_ok("systemd-sysusers");
    let before = b.status()["access_refused"].as_u64().unwrap();
    b.plant_ctl(r#"{"cmd":"joystick","x":0.0,"y":0.0}"#);
    b.wait_state("Ready", Duration::from_secs(10));

    // alice reads: status (the table and JSON), the metrics, the faults.
    let (code, out) = sh_as("alice", "epwd status");
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("state           Ready") && out.contains("access refused"), "{out}");
    let (code, out) = sh_as("alice", "epwd status --format json");
    assert_eq!(code, 0, "{out}");
    assert_eq!(serde_json::from_str::<serde_json::Value>(&out).unwrap()["state"], "Ready");
    let (code, out) = sh_as("alice", "epwd status --format prometheus");
    assert!(code == 0 && out.contains("# TYPE epwd_cycles_total counter"), "{out}");
    let (code, out) = sh_as("alice", "epwd faults");
    assert!(code == 0 && out.contains("fault(s) in /var/lib/epwd/faults.log"), "alice reads the black box through epwd: {out}");
    // ... but may not control the chair.
    let (code, out) = sh_as("alice", "epwd reset");
    assert!(code == 1 && out.contains("permission denied") && out.contains("epwd-control"), "{out}");
    let (code, out) = sh_as("alice", "epwd profile indoor");
    assert!(code == 1 && out.contains("permission denied"), "{out}");

    // bob controls: reset, profile, reload (at standstill).
    let (code, out) = sh_as("bob", "epwd status --format json");
    assert_eq!(code, 0, "{out}");
    let (code, out) = sh_as("bob", "epwd reset");
    assert!(code == 0 && out.starts_with("reset requested"), "{out}");
    let (code, out) = sh_as("bob", "epwd profile indoor");
    assert!(code == 0 && out.contains("profile indoor"), "{out}");
    assert_eq!(b.status()["profile"], "indoor");
    let (code, out) = sh_as("bob", "epwd profile outdoor --format json");
    assert_eq!(code, 0, "{out}");
    let (code, out) = sh_as("bob", "epwd reload --wait-s 10");
    assert!(code == 0 && out.starts_with("reload applied"), "{out}");

    // carol may do nothing; each refusal says what was needed.
    for cmd in ["epwd status", "epwd faults", "epwd status --format openmetrics", "epwd reset", "epwd reload --wait-s 1"] {
        let (code, out) = sh_as("carol", cmd);
        assert!(
            code == 1 && out.contains("permission denied") && out.contains("epwd-status") | out.contains("epwd-control"),
            "{cmd}: {out}"
        );
    }
    // Nor can she read the black box's file itself.
    let (code, out) = sh_as("carol", "epwd faults --file /var/lib/epwd/faults.log");
    assert_ne!(code, 0, "{out}");

    // 2 of alice's, 5 of carol's refusals: counted, and journalled with the uid.
    let refused = b.status()["access_refused"].as_u64().unwrap() - before;
    assert_eq!(refused, 7, "{}", b.status());
    let carol = sh_ok("id -u carol").trim().to_string();
    let e =
        wait_journal("access refused", journal::ACCESS_REFUSED, |e| e["EPW_UID"].as_str() == Some(&carol) && e["EPW_COMMAND"] == "reload");
    assert_eq!((e["EPW_NEED"].as_str(), e["PRIORITY"].as_str()), (Some("control"), Some("4")), "{e}");
    let alice = sh_ok("id -u alice").trim().to_string();
    wait_journal("alice's refusal", journal::ACCESS_REFUSED, |e| e["EPW_UID"].as_str() == Some(&alice) && e["EPW_COMMAND"] == "reset");
    eprintln!(
        "access: alice (epwd-status) read, bob (epwd-control) reset, changed the profile and reloaded, carol refused 5 times; {refused} refusals counted and journalled"
    );
    std::fs::remove_file("/etc/sysusers.d/epw-test-users.conf").unwrap();
    b.finish();
}

#[test]
fn h_node_exporter_from_debian_reads_epwds_textfile() {
    let mut b = Bench::start("node-exporter");
    b.drive();
    // The link the package's tmpfiles made, to the file epwd writes.
    let link = "/var/lib/prometheus/node-exporter/epwd.prom";
    assert_eq!(std::fs::read_link(link).unwrap(), Path::new("/run/epwd/epwd.prom"));
    let t0 = Instant::now();
    while !Path::new(link).exists() {
        assert!(t0.elapsed() < Duration::from_secs(15), "epwd wrote no /run/epwd/epwd.prom");
        std::thread::sleep(Duration::from_millis(100));
    }
    // Debian's node exporter, its textfile collector at its default
    // directory, as an unprivileged user (the file must be readable by it,
    // whatever the unit's UMask), on loopback.
    let mut ne = {
        use std::os::unix::process::CommandExt;
        let mut c = Command::new("/usr/bin/prometheus-node-exporter");
        c.args(["--web.listen-address=127.0.0.1:9100", "--collector.disable-defaults", "--collector.textfile"])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(b.dir.join("node-exporter.err")).unwrap())
            .uid(65534)
            .gid(65534);
        c.spawn().expect("prometheus-node-exporter")
    };
    let t0 = Instant::now();
    let metrics = loop {
        use std::io::{Read, Write};
        if let Ok(mut s) = std::net::TcpStream::connect("127.0.0.1:9100") {
            s.write_all(b"GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").unwrap();
            let mut text = String::new();
            s.read_to_string(&mut text).unwrap();
            // The file is rewritten every 10 s: until it says Driving.
            if text.contains("epwd_state{state=\"Driving\"} 1") {
                break text;
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(25),
            "node_exporter served no epwd metrics saying Driving: {}",
            std::fs::read_to_string(b.dir.join("node-exporter.err")).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let _ = ne.kill();
    let _ = ne.wait();
    // Typed as epwd wrote them (an OpenMetrics file would read as untyped),
    // with their help, and no scrape error.
    for want in [
        "# TYPE epwd_cycles_total counter",
        "# TYPE epwd_state gauge",
        "# TYPE epwd_wakeup_latency_seconds histogram",
        "# HELP epwd_cycles_total Scan cycles run.",
        "epwd_state{state=\"Driving\"} 1",
        "node_textfile_scrape_error 0",
    ] {
        assert!(metrics.contains(want), "{want:?} not in node_exporter's /metrics:\n{metrics}");
    }
    let families = metrics.lines().filter(|l| l.starts_with("# TYPE epwd_")).count();
    eprintln!("node_exporter (Debian's prometheus-node-exporter) serves {families} epwd families from the textfile");
    assert!(families >= 23, "{families}");
    b.finish();
}
