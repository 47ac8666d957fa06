//! The whole daemon (`service::run`: the real-time thread, the status socket,
//! shutdown) against the emulator on another thread, over a lock-free
//! in-memory bus, in real time. No kernel CAN needed; the vcan bench runs the
//! same daemon over SocketCAN.

use can_bus::QueueBus;
use epw_plant::{Emulator, PlantCommand, PlantConfig};
use epw_tools::sim::Scenario;
use epwd::service::{self, DaemonConfig, Request};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The right drive in one period: Enable, voltage (V), watchdog tripped.
type DriveSample = (bool, f64, bool);

/// Runs the emulator on its own thread, paced at 1 ms, until `stop`.
/// Returns, per period, the right drive's Enable, voltage and watchdog flag.
fn emulator_thread(
    mut bus: QueueBus,
    stop: Arc<AtomicBool>,
    commands: Arc<crossbeam_like::Mailbox>,
) -> std::thread::JoinHandle<(Vec<DriveSample>, Emulator)> {
    std::thread::spawn(move || {
        let s = Scenario::parse("duration_s = 600.0\n[[joystick]]\nt_s = 0.3\nposition = \"N\"\n").unwrap();
        let plant = PlantConfig { command_timeout_ms: 500.0, ..PlantConfig::default() };
        let mut emu = Emulator::new(plant, s.params, epw_model::Ground::FLAT, Some(s.base.clone()), vec![]);
        let mut trace = Vec::new();
        let start = Instant::now();
        let mut n = 0u32;
        while !stop.load(Ordering::Acquire) {
            if let Some(c) = commands.take() {
                emu.apply(c).unwrap();
            }
            emu.step(&mut bus);
            let d = emu.drives()[0];
            trace.push((d.enabled, d.voltage_v, d.watchdog_tripped));
            n += 1;
            let next = start + Duration::from_millis(n as u64);
            if let Some(w) = next.checked_duration_since(Instant::now()) {
                std::thread::sleep(w);
            }
        }
        (trace, emu)
    })
}

mod crossbeam_like {
    use std::sync::Mutex;
    /// A one-slot mailbox for the test harness (not the daemon).
    #[derive(Default)]
    pub struct Mailbox(Mutex<Option<epw_plant::PlantCommand>>);
    impl Mailbox {
        pub fn put(&self, c: epw_plant::PlantCommand) {
            *self.0.lock().unwrap() = Some(c);
        }
        pub fn take(&self) -> Option<epw_plant::PlantCommand> {
            self.0.lock().unwrap().take()
        }
    }
}

/// The daemon's configuration for these tests, and its status socket.
fn test_config(name: &str) -> (DaemonConfig, std::path::PathBuf) {
    let sock = std::env::temp_dir().join(format!("epwd-{name}-{}.sock", std::process::id()));
    let mut cfg = DaemonConfig::default();
    cfg.service.status_socket = sock.clone();
    cfg.service.log = "stderr".into();
    cfg.service.fault_log = None; // the tests that want one set their own
    cfg.service.metrics_textfile = None;
    cfg.realtime.priority = 0; // an ordinary test process
    cfg.realtime.lock_memory = false;
    // Ordinary threads on a machine that may be loaded (a debug build in
    // CI): what these tests prove is not timing (the vcan bench proves the
    // shipped timeouts on virtual time), so stalls of up to half a second
    // must not fault. The emulator's drive watchdog is widened to match.
    cfg.supervisor.feedback_timeout_ms = 500.0;
    cfg.supervisor.joystick_timeout_ms = 2000.0;
    cfg.supervisor.inclinometer_timeout_ms = 2000.0;
    cfg.supervisor.overrun_streak = 100_000;
    cfg.supervisor.tracking_error_ms = 5000.0;
    (cfg, sock)
}

/// The tests here run the daemon and the emulator in real time on ordinary
/// threads: one at a time, so that they do not load each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn daemon_runs_answers_status_resets_and_stops_on_shutdown() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (daemon_bus, plant_bus) = QueueBus::pair(8192);
    let (mut cfg, sock) = test_config("svc");
    let textfile = sock.with_extension("prom");
    let _ = std::fs::remove_file(&textfile);
    cfg.service.metrics_textfile = Some(textfile.clone());
    cfg.service.metrics_interval_s = 0.2;
    let fault_log = sock.with_extension("faults");
    let _ = std::fs::remove_file(&fault_log);
    cfg.service.fault_log = Some(fault_log.clone());
    let stop = Arc::new(AtomicBool::new(false));
    let mailbox = Arc::new(crossbeam_like::Mailbox::default());
    let emu = emulator_thread(plant_bus, stop.clone(), mailbox.clone());
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    // The configuration as a file, whose SHA-256 the status and the black
    // box carry (issue 22).
    let cfg_file = sock.with_extension("toml");
    std::fs::write(&cfg_file, toml::to_string(&cfg).unwrap()).unwrap();
    let cfg_sha = epwd::provenance::sha256_file(&cfg_file).unwrap();
    let daemon = rt.spawn(service::run(cfg, Some(cfg_file.clone()), daemon_bus, rx));

    // It drives.
    let t0 = Instant::now();
    let status = loop {
        std::thread::sleep(Duration::from_millis(100));
        if let Ok(v) = service::query(&sock, "status")
            && v["state"] == "Driving"
        {
            break v;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "never reached Driving");
    };
    assert!(status["cycle"]["wakeup_latency_us"]["p50_us"].is_number());
    // Issue 15: the profile, the battery as the drives measure it, no inhibit.
    assert_eq!(status["profile"], "outdoor", "{status}");
    assert_eq!(status["profiles"], serde_json::json!(["outdoor", "indoor", "attendant"]));
    assert_eq!(status["battery"]["level"], "Normal", "{status}");
    assert!((status["battery"]["voltage_v"].as_f64().unwrap() - 24.0).abs() < 0.5, "{status}");
    assert_eq!(status["inhibit"], serde_json::json!([]));
    let moving = service::query(&sock, "profile indoor").unwrap();
    assert!(moving["error"].as_str().unwrap().contains("only at standstill"), "{moving}");
    let unknown = service::query(&sock, "profile sport").unwrap();
    assert!(unknown["error"].as_str().unwrap().contains("outdoor, indoor, attendant"), "{unknown}");
    assert!(status["counters"]["valid_feedback_r"].as_u64().unwrap() > 100);
    let mode = std::fs::metadata(&sock).map(|m| std::os::unix::fs::PermissionsExt::mode(&m.permissions()) & 0o777).unwrap();
    assert_eq!(mode, 0o666, "the socket is every user's; each command is judged by the caller's credentials");
    assert_eq!(status["provenance"]["commit"], epwd::provenance::COMMIT, "{status}");
    assert_eq!(status["provenance"]["config_sha256"], cfg_sha.as_str(), "{status}");
    assert_eq!(status["access_refused"], 0, "{status}");
    // The text form is made from the same document.
    let table = epwd::show::status_table(&status);
    assert!(table.contains("state           Driving") && table.contains(&cfg_sha), "{table}");
    let bad = service::query(&sock, "explode").unwrap();
    assert!(bad["error"].as_str().unwrap().contains("unknown command"));
    // Issue 16: the same as OpenMetrics, from the socket and in the textfile.
    let m = service::query(&sock, "metrics").unwrap();
    let text = m["openmetrics"].as_str().expect("metrics");
    let exp = openmetrics_parser::openmetrics::parse_openmetrics(text).unwrap_or_else(|e| panic!("{e:?}\n{text}"));
    assert!(exp.families.contains_key("epwd_wakeup_latency_seconds") && exp.families.contains_key("epwd_protection_errors"));
    assert!(text.contains("epwd_state{state=\"Driving\"} 1"), "{text}");
    let t = Instant::now();
    while !textfile.exists() {
        assert!(t.elapsed() < Duration::from_secs(5), "no textfile");
        std::thread::sleep(Duration::from_millis(50));
    }
    let file = std::fs::read_to_string(&textfile).unwrap();
    // The textfile is the Prometheus text format node_exporter reads
    // (the guest's test has node_exporter itself read it), world-readable
    // whatever the umask.
    assert!(file.contains("# TYPE epwd_cycles_total counter") && !file.contains("# EOF"), "{file}");
    let fmode = std::fs::metadata(&textfile).map(|m| std::os::unix::fs::PermissionsExt::mode(&m.permissions()) & 0o777).unwrap();
    assert_eq!(fmode, 0o644);
    assert_eq!(
        epwd::service::metrics::to_prometheus(text).lines().filter(|l| !l.starts_with('#')).count(),
        file.lines().filter(|l| !l.starts_with('#')).count()
    );

    // An emergency stop latches; reset at neutral clears it.
    mailbox.put(PlantCommand::Fault { fault: epw_plant::FaultKind::EmergencyStop, duration_s: 0.1 });
    let t1 = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(50));
        if service::query(&sock, "status").unwrap()["state"] == "Fault" {
            break;
        }
        assert!(t1.elapsed() < Duration::from_secs(10), "never latched");
    }
    // Issue 15: the black box has it, with the 200 cycles before it.
    let t = Instant::now();
    let log = loop {
        let c = epwd::service::blackbox::read(&fault_log).unwrap();
        if !c.records.is_empty() {
            break c;
        }
        assert!(t.elapsed() < Duration::from_secs(5), "no fault record");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(log.torn_tail_bytes, 0);
    let r = &log.records[0];
    assert_eq!((r.cause.as_str(), r.to.as_str()), ("EmergencyStop", "Fault"), "{} -> {} ({})", r.from, r.to, r.cause);
    assert_eq!(r.cycles.len(), epwd::service::blackbox::CYCLES_KEPT);
    assert_eq!((r.battery_level.as_str(), r.profile.as_str()), ("Normal", "outdoor"), "{r:?}");
    assert!(r.battery_v.is_some_and(|v| (v - 24.0).abs() < 0.5), "{:?}", r.battery_v);
    let (first, last) = (&r.cycles[0], r.cycles.last().unwrap());
    // The fault's own cycle last; 200 cycles back (more than 199 ms when a
    // debug build on a loaded machine skipped periods).
    assert!((r.t_s - last.t_s).abs() < 1e-9 && last.state == "Fault", "{last:?} at {}", r.t_s);
    assert!(first.t_s <= r.t_s - 0.199 + 1e-9, "{} {}", first.t_s, r.t_s);
    assert!(r.cycles.iter().any(|c| c.state == "Driving"), "it was driving before");
    // Issue 22: which epwd wrote it, with which configuration.
    assert_eq!((r.version.as_str(), r.commit.as_str()), (epwd::provenance::VERSION, epwd::provenance::COMMIT));
    assert_eq!(r.config_sha256, cfg_sha);
    // The same records over the socket (`epwd faults` for an operator who may not read the file).
    let over = service::query(&sock, "faults").unwrap();
    assert_eq!(over["records"][0]["cause"], "EmergencyStop", "{over}");
    assert_eq!(over["records"].as_array().unwrap().len(), log.records.len());
    let _ = std::fs::remove_file(&fault_log);
    let _ = std::fs::remove_file(&cfg_file);
    mailbox.put(PlantCommand::Joystick { x: 0.0, y: 0.0 });
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(service::query(&sock, "reset").unwrap()["reset"], "requested");
    let t2 = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(50));
        let st = service::query(&sock, "status").unwrap();
        if st["state"] == "Ready" {
            break;
        }
        assert!(t2.elapsed() < Duration::from_secs(5), "reset did not clear: {st}");
    }
    // At rest the profile changes, and the status says so.
    let p = service::query(&sock, "profile indoor").unwrap();
    assert_eq!(p["profile"], "indoor", "{p}");
    assert_eq!(service::query(&sock, "status").unwrap()["profile"], "indoor");
    // Attendant control over the socket (issue 26): refused while no
    // attendant's joystick is heard; fitted and centred, passed; back.
    let refused = service::query(&sock, "control attendant").unwrap();
    assert!(refused["error"].as_str().is_some_and(|e| e.contains("standstill")), "{refused}");
    mailbox.put(PlantCommand::AttendantJoystick { x: 0.0, y: 0.0 });
    std::thread::sleep(Duration::from_millis(200));
    let ok = service::query(&sock, "control attendant").unwrap();
    assert_eq!(ok["control"], "attendant", "{ok}");
    assert_eq!(service::query(&sock, "status").unwrap()["control"], "attendant");
    assert_eq!(service::query(&sock, "control user").unwrap()["control"], "user");
    mailbox.put(PlantCommand::AttendantUnplug);
    // An inhibit input: Inhibited, and the state says why; cleared, Ready again.
    mailbox.put(PlantCommand::Inhibit(epw_plant::InhibitInputs { charger: true, seat_raised: false, external: false }));
    let t3 = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(50));
        let st = service::query(&sock, "status").unwrap();
        if st["state"] == "Inhibited" {
            assert_eq!((st["fault"].as_str(), st["inhibit"].clone()), (Some("Inhibited"), serde_json::json!(["charger"])), "{st}");
            let m = service::query(&sock, "metrics").unwrap();
            assert!(m["openmetrics"].as_str().unwrap().contains("epwd_inhibit{input=\"charger\"} 1"));
            break;
        }
        assert!(t3.elapsed() < Duration::from_secs(5), "never Inhibited: {st}");
    }
    mailbox.put(PlantCommand::Inhibit(epw_plant::InhibitInputs { charger: false, seat_raised: false, external: false }));
    let t4 = Instant::now();
    while service::query(&sock, "status").unwrap()["state"] != "Ready" {
        assert!(t4.elapsed() < Duration::from_secs(5), "not Ready after the inhibit went");
        std::thread::sleep(Duration::from_millis(50));
    }
    mailbox.put(PlantCommand::JoystickScenario);
    std::thread::sleep(Duration::from_millis(1500));

    // Shutdown: a controlled stop, the zero command, Ok.
    rt.block_on(tx.send(Request::Shutdown)).unwrap();
    let result = rt.block_on(async { tokio::time::timeout(Duration::from_secs(10), daemon).await });
    let result = result.expect("daemon exited within 10 s").expect("task");
    assert!(result.is_ok(), "{result:?}");
    std::thread::sleep(Duration::from_millis(50));
    stop.store(true, Ordering::Release);
    let (trace, emu) = emu.join().unwrap();
    let (enabled, v, _) = *trace.last().unwrap();
    assert!(!enabled && v == 0.0, "the drives hold the zero command");
    assert!(emu.status().speed_rad_s[0].abs() < 0.1, "the chair stopped: {:?}", emu.status().speed_rad_s);
    assert!(!sock.exists(), "socket removed on exit");
}

/// A bus that panics in the scan cycle's drain once the daemon has been
/// driving for `after` commands (enabled, over 1 V): a bug on the
/// real-time thread, injected mid-drive whatever the machine's speed. It
/// keeps every VoltageCommand the daemon sent, and whether the panic had
/// fired.
struct PanicsWhileDriving {
    bus: QueueBus,
    driving: u32,
    after: u32,
    fired: bool,
    sent: Arc<std::sync::Mutex<Vec<(bool, can_proto::VoltageCommand)>>>,
}

impl can_bus::Bus for PanicsWhileDriving {
    fn try_recv(&mut self) -> Result<Option<can_bus::Received>, can_bus::RecvError> {
        if !self.fired && self.driving >= self.after {
            self.fired = true;
            panic!("injected: a bug in the scan cycle");
        }
        self.bus.try_recv()
    }
    fn try_send(&mut self, frame: &can_proto::Frame) -> Result<(), can_bus::SendError> {
        if let Ok(v) = can_proto::VoltageCommand::decode(frame) {
            self.driving = if v.enable && v.voltage_v[0] > 1.0 { self.driving + 1 } else { 0 };
            if let Ok(mut s) = self.sent.lock() {
                s.push((self.fired, v));
            }
        }
        self.bus.try_send(frame)
    }
}

/// Issue 13, item 9: a panic on the real-time thread while driving. The
/// thread used to die without the final zero command, the status socket
/// serving its last snapshot. Chosen behaviour: catch it on the thread,
/// send the zero command with Enable off at once (before the drives'
/// 20 ms watchdog), and end the daemon with an error, so that systemd
/// restarts it.
#[test]
fn a_panic_on_the_real_time_thread_sends_the_zero_command_and_fails_the_daemon() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (daemon_bus, plant_bus) = QueueBus::pair(8192);
    let (cfg, sock) = test_config("svc-panic");
    let stop = Arc::new(AtomicBool::new(false));
    let mailbox = Arc::new(crossbeam_like::Mailbox::default());
    let emu = emulator_thread(plant_bus, stop.clone(), mailbox.clone());
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let (_tx, rx) = tokio::sync::mpsc::channel(4);
    let sent = Arc::new(std::sync::Mutex::new(Vec::new()));
    // Half a second of driving, then the panic.
    let bus = PanicsWhileDriving { bus: daemon_bus, driving: 0, after: 500, fired: false, sent: sent.clone() };
    let daemon = rt.spawn(service::run(cfg, None, bus, rx));
    let result = rt.block_on(async { tokio::time::timeout(Duration::from_secs(60), daemon).await });
    let result = result.expect("the daemon ended within 60 s").expect("task");
    let err = format!("{:#}", result.expect_err("a panicked cycle fails the daemon"));
    assert!(err.contains("injected"), "{err}");
    std::thread::sleep(Duration::from_millis(5));
    stop.store(true, Ordering::Release);
    let (trace, emu) = emu.join().unwrap();
    let (enabled, v, _) = *trace.last().unwrap();
    assert!(!enabled && v == 0.0, "the drives hold the zero command");
    let _ = emu;
    // What epwd put on the bus: driving until the panic, then only the zero
    // command with Enable off, in counter sequence (the drives take it).
    // Whether it reaches the drives before their 20 ms watchdog depends on
    // this machine's scheduling (ordinary threads here): measured in
    // release on an idle host it did, under load and in debug it need not;
    // the bus record is what this test asserts.
    let sent = sent.lock().unwrap().clone();
    let before: Vec<_> = sent.iter().filter(|(after, _)| !after).map(|(_, v)| *v).collect();
    let after: Vec<_> = sent.iter().filter(|(after, _)| *after).map(|(_, v)| *v).collect();
    assert!(before.iter().rev().take(500).all(|v| v.enable && v.voltage_v[0] > 1.0), "it was driving");
    assert!(
        !after.is_empty() && after.iter().all(|v| !v.enable && v.voltage_v == [0.0, 0.0]),
        "after the panic, only the zero command: {after:?}"
    );
    let mut last = before.last().unwrap().counter;
    for v in &after {
        assert_eq!(can_proto::e2e::counter_step(last, v.counter), 1, "in counter sequence");
        last = v.counter;
    }
    assert!(!sock.exists(), "socket removed on exit");
}

/// Issue 13 item 8: a second epwd on the same status socket is refused
/// before its scan cycle sends anything (it used to remove the first one's
/// live socket and drive beside it, their commands interleaving).
#[test]
fn a_second_instance_is_refused_before_it_touches_the_bus() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (cfg, sock) = test_config("twice");
    let first = service::acquire_instance_lock(&sock).expect("the first instance's lock");
    let (daemon_bus, mut other_end) = QueueBus::pair(64);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let (_tx, rx) = tokio::sync::mpsc::channel(4);
    let e = rt.block_on(service::run(cfg.clone(), None, daemon_bus, rx)).unwrap_err();
    assert!(format!("{e:#}").contains("another epwd is running"), "{e:#}");
    use can_bus::Bus;
    assert!(matches!(other_end.try_recv(), Ok(None)), "the refused instance sent a frame");
    // Once the first is gone, the lock is free.
    drop(first);
    drop(service::acquire_instance_lock(&sock).expect("free again"));
}

/// Issue 22 part 4: `require_realtime`, on by default and in the shipped
/// file, stops the start when the real-time set-up is refused, before the
/// scan cycle sends anything, and says what was refused.
#[test]
fn a_refused_real_time_set_up_stops_the_start_before_the_bus_is_touched() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    assert!(DaemonConfig::default().realtime.require_realtime, "required by default");
    let (mut cfg, _sock) = test_config("rt-required");
    cfg.realtime.require_realtime = true;
    // No such CPU: the kernel refuses the pinning, whoever runs the test.
    cfg.realtime.cpu = 1023;
    let (daemon_bus, mut other_end) = QueueBus::pair(64);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let (_tx, rx) = tokio::sync::mpsc::channel(4);
    let e = rt.block_on(service::run(cfg, None, daemon_bus, rx)).unwrap_err();
    let text = format!("{e:#}");
    assert!(text.contains("require_realtime = true") && text.contains("CPU affinity 1023 refused"), "{text}");
    use can_bus::Bus;
    assert!(matches!(other_end.try_recv(), Ok(None)), "the refused start sent a frame");
}

/// Issue 16: the socket's `reload` (the unit's ExecReload, `epwd reload`)
/// answers only once the cycle has applied the file, which it does at
/// standstill: while driving it is still pending; at rest it is applied;
/// a file that does not load is refused and the running one kept.
#[test]
fn reload_over_the_socket_returns_once_applied_at_standstill() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (daemon_bus, plant_bus) = QueueBus::pair(8192);
    let (cfg, sock) = test_config("reload");
    let file = sock.with_extension("toml");
    let write = |c: &DaemonConfig| std::fs::write(&file, toml::to_string(c).unwrap()).unwrap();
    write(&cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let mailbox = Arc::new(crossbeam_like::Mailbox::default());
    let emu = emulator_thread(plant_bus, stop.clone(), mailbox.clone());
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    let daemon = rt.spawn(service::run(cfg.clone(), Some(file.clone()), daemon_bus, rx));
    let wait_for = |what: &str, limit_s: u64, ok: &dyn Fn(&serde_json::Value) -> bool| {
        let t0 = Instant::now();
        loop {
            std::thread::sleep(Duration::from_millis(50));
            if let Ok(v) = service::query(&sock, "status")
                && ok(&v)
            {
                return v;
            }
            assert!(t0.elapsed() < Duration::from_secs(limit_s), "never {what}");
        }
    };
    wait_for("Driving", 20, &|v| v["state"] == "Driving");

    // While driving: accepted, not applied within the wait.
    let mut changed = cfg.clone();
    changed.shaping.max_accel_m_s2 *= 0.5;
    write(&changed);
    let r = service::query_timeout(&sock, "reload 0.3", Duration::from_secs(5)).unwrap();
    assert_eq!((r["reload"].as_str(), r["generation"].as_u64()), (Some("pending"), Some(1)), "{r}");
    let st = service::query(&sock, "status").unwrap();
    assert_eq!((st["reloads"]["requested"].as_u64(), st["reloads"]["applied"].as_u64()), (Some(1), Some(0)), "{st}");

    // At rest: the next reload (which replaces the pending one) is applied
    // before the answer comes.
    mailbox.put(PlantCommand::Joystick { x: 0.0, y: 0.0 });
    let r = service::query_timeout(&sock, "reload 20", Duration::from_secs(30)).unwrap();
    assert_eq!((r["reload"].as_str(), r["generation"].as_u64()), (Some("applied"), Some(2)), "{r}");
    let st = service::query(&sock, "status").unwrap();
    assert_eq!((st["reloads"]["applied"].as_u64(), st["reload_pending"].as_bool()), (Some(2), Some(false)), "{st}");
    let w = st["wheel_speed_rad_s"][0].as_f64().unwrap();
    assert!(w.abs() < 0.1, "applied only at standstill: {st}");

    // A file that does not load: refused, nothing queued.
    std::fs::write(&file, "[cycle]\nperiod_ms = \"fast\"\n").unwrap();
    let r = service::query_timeout(&sock, "reload 1", Duration::from_secs(5)).unwrap();
    assert_eq!(r["reload"], "refused", "{r}");
    assert!(r["error"].as_str().unwrap().contains("period_ms"), "{r}");
    let bad = service::query(&sock, "reload soon").unwrap();
    assert!(bad["error"].as_str().unwrap().contains("bad reload command"), "{bad}");
    let st = service::query(&sock, "status").unwrap();
    assert_eq!(st["reloads"]["requested"].as_u64(), Some(2), "{st}");

    rt.block_on(tx.send(Request::Shutdown)).unwrap();
    let result = rt.block_on(async { tokio::time::timeout(Duration::from_secs(10), daemon).await });
    assert!(result.expect("daemon exited within 10 s").expect("task").is_ok());
    stop.store(true, Ordering::Release);
    emu.join().unwrap();
    let _ = std::fs::remove_file(&file);
}

/// The seat's metrics (issue 26) parse as OpenMetrics with the parser no
/// one here wrote: the events always, each actuator's angle where a seat
/// module is fitted and heard.
#[test]
fn the_seats_metrics_are_openmetrics() {
    let mut s = epwd::runner::CycleSnapshot::default();
    s.counters.seat_refused = 2;
    s.seat = Some(epw_cycle::cycle::SeatReport {
        sense: epw_cycle::seating::SeatSense { angle_deg: Some([12.5, 0.0, 30.0, 1.5]), cap_m_s: 0.6, ..Default::default() },
        moves: [can_proto::SeatMove::Stop; 4],
    });
    let text = epwd::service::metrics::openmetrics(&s, 1.0, &["outdoor".to_string()], 0);
    openmetrics_parser::openmetrics::parse_openmetrics(&text).unwrap_or_else(|e| panic!("{e:?}\n{text}"));
    for want in [
        "epwd_seat_events_total{event=\"refused\"} 2",
        "epwd_seat_angle_degrees{actuator=\"tilt\"} 12.5",
        "# UNIT epwd_seat_angle_degrees degrees",
    ] {
        assert!(text.contains(want), "{want} not in\n{text}");
    }
    s.seat = None;
    let text = epwd::service::metrics::openmetrics(&s, 1.0, &["outdoor".to_string()], 0);
    assert!(!text.contains("epwd_seat_angle_degrees") && text.contains("epwd_seat_events_total"));
}
