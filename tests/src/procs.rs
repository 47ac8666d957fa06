//! `epwd`, `epw-plant` and `candump` as processes on `vcan0`, for the vcan
//! tests and the demo. Binaries come from `EPW_BIN_DIR` (default
//! `target/release`). Natively and in the test guest (`EPW_GUEST=1`, one
//! vCPU on virtual time, `cargo xtask vm`) alike, both run with the shipped
//! configurations (`config/epwd.toml` on vcan0, the emulator's defaults):
//! the guest's clocks follow its instructions, so it keeps the real
//! timeouts. Both processes share the guest's one vCPU by their SCHED_FIFO
//! priorities (epwd 80, the emulator 70).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// A built binary; panics with what to do when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let dir = std::env::var_os("EPW_BIN_DIR").map(PathBuf::from).unwrap_or_else(|| root().join("target/release"));
    let p = dir.join(name);
    assert!(p.exists(), "{} is missing: build it with `cargo build --release -p epwd -p epw-tools` (cargo xtask test does)", p.display());
    p
}

/// Whether we run inside the TCG test guest.
pub fn in_guest() -> bool {
    std::env::var_os("EPW_GUEST").is_some()
}

/// Panics unless `vcan0` exists: these tests never skip quietly.
pub fn require_vcan() {
    assert!(
        Path::new("/sys/class/net/vcan0").exists(),
        "vcan0 does not exist: run the vcan tests through `cargo xtask test`, which makes it natively or in the guest"
    );
}

/// A control command to the emulator on its control socket; panics unless
/// it answers `ok`. Returns its reply.
pub fn plant_ctl_at(socket: &Path, json: &str) -> serde_json::Value {
    use std::io::{BufRead, Write};
    let mut s = std::os::unix::net::UnixStream::connect(socket).expect("plant control socket");
    writeln!(s, "{json}").unwrap();
    let mut line = String::new();
    std::io::BufReader::new(s).read_line(&mut line).unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap_or_else(|e| panic!("bad reply {line:?}: {e}"));
    assert_eq!(v["ok"], true, "plant refused {json}: {v}");
    v
}

/// candump recording vcan0 into `log` (candump -L, an 8 MiB socket
/// buffer), given 200 ms to open its socket.
pub fn candump_to(log: &Path) -> Child {
    let candump = Command::new("candump")
        .args(["-L", "-r", "8388608", "vcan0"])
        .stdout(std::fs::File::create(log).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run candump (install can-utils): {e}"));
    std::thread::sleep(Duration::from_millis(200));
    candump
}

/// `base` with the keys of `extra` laid over it, section by section (the
/// shipped config already has the sections a test overrides).
pub fn merge_toml(base: &str, extra: &str) -> String {
    fn merge(into: &mut toml::Table, from: toml::Table) {
        for (k, v) in from {
            match (into.get_mut(&k), v) {
                (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
                (_, v) => {
                    into.insert(k, v);
                }
            }
        }
    }
    let mut t: toml::Table = base.parse().expect("the base config parses");
    merge(&mut t, extra.parse().expect("the extra config parses"));
    toml::to_string(&t).expect("the merged config serialises")
}

/// What to start.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// A scenario for the emulator (none: centred joystick, flat ground).
    pub scenario: Option<PathBuf>,
    /// With `initial_joystick`, start the daemon this long after the emulator.
    pub daemon_delay: Duration,
    /// Extra `epwd run` configuration appended to the base file.
    pub daemon_extra_toml: String,
    /// Hold the joystick here before the daemon starts.
    pub initial_joystick: Option<(f64, f64)>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { scenario: None, daemon_delay: Duration::from_millis(300), daemon_extra_toml: String::new(), initial_joystick: None }
    }
}

/// A running bench: candump, the emulator and the daemon.
pub struct VcanRun {
    /// The run's directory (logs, traces, sockets).
    pub dir: PathBuf,
    candump: Option<Child>,
    /// The emulator.
    pub plant: Option<Child>,
    /// The daemon.
    pub daemon: Option<Child>,
    /// The emulator's control socket.
    pub plant_socket: PathBuf,
    /// The daemon's status socket.
    pub daemon_socket: PathBuf,
}

impl VcanRun {
    /// Starts candump, then the emulator, then (after the delay) the daemon.
    pub fn start(name: &str, opts: RunOptions) -> VcanRun {
        require_vcan();
        // On a local file system: writing candump's log through the guest's
        // 9p share is slow enough that candump falls behind the bus. `stop`
        // copies the files under target/vcan-runs/ so they outlive the guest.
        let dir = std::env::temp_dir().join(format!("epw-run-{name}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let candump = candump_to(&dir.join("bus.log"));
        let mut run = VcanRun {
            dir: dir.clone(),
            candump: Some(candump),
            plant: None,
            daemon: None,
            // Sockets on a local file system (a 9p share cannot hold them).
            plant_socket: std::env::temp_dir().join(format!("epw-{name}-plant.sock")),
            daemon_socket: std::env::temp_dir().join(format!("epw-{name}-epwd.sock")),
        };
        if opts.initial_joystick.is_some() {
            // The stick is off-centre before the daemon ever sees it.
            run.start_plant(&opts);
            std::thread::sleep(opts.daemon_delay);
            run.start_daemon(&opts.daemon_extra_toml);
        } else {
            // The daemon waits in Init for the drives, so the scenario's
            // timeline starts with the daemon already listening.
            run.start_daemon(&opts.daemon_extra_toml);
            run.start_plant(&opts);
        }
        run
    }

    fn start_plant(&mut self, opts: &RunOptions) {
        let mut p = Command::new(bin("epw-plant"));
        p.args(["run", "--interface", "vcan0", "--trace"]).arg(self.dir.join("plant.csv")).arg("--control-socket").arg(&self.plant_socket);
        if let Some(s) = &opts.scenario {
            p.arg("--scenario").arg(s).arg("--exit-at-end");
        }
        let plant = p
            .stdout(std::fs::File::create(self.dir.join("plant.json")).unwrap())
            .stderr(std::fs::File::create(self.dir.join("plant.err")).unwrap())
            .spawn()
            .expect("epw-plant starts");
        self.plant = Some(plant);
        self.wait_for(&self.plant_socket.clone(), Duration::from_secs(10));
        if let Some((x, y)) = opts.initial_joystick {
            self.plant_ctl(&format!(r#"{{"cmd":"joystick","x":{x},"y":{y}}}"#));
        }
    }

    /// The daemon's supervisor transitions, warnings and errors, from its log.
    pub fn daemon_events(&self) -> String {
        let log = std::fs::read_to_string(self.dir.join("epwd.err")).unwrap_or_default();
        let lines: Vec<&str> = log
            .lines()
            .filter(|l| (l.contains("supervisor:") || l.contains("ERROR") || l.contains("refused")) && !l.contains("overran"))
            .collect();
        lines.join("\n")
    }

    /// Starts the daemon (again, after a kill).
    pub fn start_daemon(&mut self, extra: &str) {
        let base = root().join("config/epwd.toml");
        let cfg = self.dir.join("epwd.toml");
        let mut text = std::fs::read_to_string(&base).unwrap();
        assert!(text.contains("interface = \"can0\""), "config/epwd.toml names its interface");
        text = text.replace("interface = \"can0\"", "interface = \"vcan0\"");
        // The fault log and the metrics textfile in the run's directory,
        // not /var/lib/epwd and /run/epwd.
        let text = merge_toml(
            &text,
            &format!(
                "[service]\nfault_log = {:?}\nmetrics_textfile = {:?}\n",
                self.dir.join("faults.log").display().to_string(),
                self.dir.join("epwd.prom").display().to_string()
            ),
        );
        std::fs::write(&cfg, merge_toml(&text, extra)).unwrap();
        let d = Command::new(bin("epwd"))
            .args(["run", "--config"])
            .arg(&cfg)
            .arg("--status-socket")
            .arg(&self.daemon_socket)
            .arg("--trace")
            .arg(self.dir.join("epwd.csv"))
            .env("EPWD_SERVICE__LOG", "stderr")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(self.dir.join("epwd.err")).unwrap())
            .spawn()
            .expect("epwd starts");
        self.daemon = Some(d);
        self.wait_for(&self.daemon_socket.clone(), Duration::from_secs(10));
    }

    fn wait_for(&mut self, path: &Path, limit: Duration) {
        let t0 = Instant::now();
        while !path.exists() {
            assert!(t0.elapsed() < limit, "{} did not appear; logs in {}", path.display(), self.dir.display());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A control command to the emulator; returns its reply.
    pub fn plant_ctl(&self, json: &str) -> serde_json::Value {
        plant_ctl_at(&self.plant_socket, json)
    }

    /// The daemon's status document.
    pub fn status(&self) -> serde_json::Value {
        match epwd::service::query(&self.daemon_socket, "status") {
            Ok(v) => v,
            Err(e) => panic!("epwd status: {e:#}"),
        }
    }

    /// Waits until the daemon's state is `state`.
    pub fn wait_state(&self, state: &str, limit: Duration) -> serde_json::Value {
        let t0 = Instant::now();
        loop {
            let s = self.status();
            if s["state"] == state {
                return s;
            }
            if t0.elapsed() >= limit {
                let log = std::fs::read_to_string(self.dir.join("epwd.err")).unwrap_or_default();
                let events: Vec<&str> =
                    log.lines().filter(|l| l.contains("supervisor:") || l.contains("WARN") || l.contains("ERROR")).take(20).collect();
                panic!(
                    "epwd never reached {state}: state {} fault {} raised {}\nepwd log:\n{}",
                    s["state"],
                    s["fault"],
                    s["faults_raised"],
                    events.join("\n")
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Sends a signal to the daemon.
    pub fn signal_daemon(&self, sig: &str) {
        let pid = self.daemon.as_ref().expect("daemon").id();
        let st = Command::new("kill").arg(format!("-{sig}")).arg(pid.to_string()).status().unwrap();
        assert!(st.success());
    }

    /// Waits for the daemon to exit; returns its status code.
    pub fn wait_daemon(&mut self, limit: Duration) -> Option<i32> {
        let t0 = Instant::now();
        let d = self.daemon.as_mut().expect("daemon");
        loop {
            if let Some(st) = d.try_wait().unwrap() {
                return st.code();
            }
            assert!(t0.elapsed() < limit, "epwd did not exit within {limit:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the emulator to end its scenario.
    pub fn wait_plant(&mut self, limit: Duration) -> Option<i32> {
        let t0 = Instant::now();
        let p = self.plant.as_mut().expect("plant");
        loop {
            if let Some(st) = p.try_wait().unwrap() {
                return st.code();
            }
            assert!(t0.elapsed() < limit, "epw-plant did not finish within {limit:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Kills a child with SIGKILL.
    pub fn kill9(child: &mut Option<Child>) {
        if let Some(mut c) = child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Stops everything (daemon by SIGTERM, then the emulator), lets candump
    /// drain what the bus carried, and returns the candump log path. The run's
    /// files are copied under `target/vcan-runs/`.
    pub fn stop(&mut self) -> PathBuf {
        if let Some(d) = self.daemon.as_mut()
            && d.try_wait().ok().flatten().is_none()
        {
            let _ = Command::new("kill").arg("-TERM").arg(d.id().to_string()).status();
            let _ = self.wait_daemon(Duration::from_secs(15));
        }
        let term = |c: &mut Option<Child>| {
            if let Some(c) = c.as_mut()
                && c.try_wait().ok().flatten().is_none()
            {
                let _ = Command::new("kill").arg("-TERM").arg(c.id().to_string()).status();
                let t0 = Instant::now();
                while c.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5) {
                    std::thread::sleep(Duration::from_millis(20));
                }
                let _ = c.kill();
                let _ = c.wait();
            }
        };
        term(&mut self.plant);
        // The bus is quiet now: wait until candump's log stops growing.
        let log = self.dir.join("bus.log");
        let t0 = Instant::now();
        let mut last = u64::MAX;
        loop {
            std::thread::sleep(Duration::from_millis(300));
            let len = std::fs::metadata(&log).map(|m| m.len()).unwrap_or(0);
            if len == last || t0.elapsed() > Duration::from_secs(20) {
                break;
            }
            last = len;
        }
        term(&mut self.candump);
        self.keep_files();
        log
    }

    /// Copies the run's files under `target/vcan-runs/` (they outlive the
    /// guest there), also when a test fails before `stop`.
    fn keep_files(&self) {
        let keep = root().join("target/vcan-runs").join(self.dir.file_name().unwrap());
        let _ = std::fs::create_dir_all(&keep);
        if let Ok(entries) = std::fs::read_dir(&self.dir) {
            for e in entries.flatten() {
                let _ = std::fs::copy(e.path(), keep.join(e.file_name()));
            }
        }
    }
}

impl Drop for VcanRun {
    fn drop(&mut self) {
        let running = [&self.daemon, &self.plant, &self.candump].iter().any(|c| c.is_some());
        for c in [&mut self.daemon, &mut self.plant, &mut self.candump] {
            if let Some(c) = c.as_mut() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
        if running && std::thread::panicking() {
            self.keep_files();
        }
    }
}

/// This kernel is PREEMPT_RT, read as an administrator would (the file the
/// RT kernels have, else `uname -v` as `/proc` has it): what epwd's
/// real-time host report must say.
pub fn kernel_is_preempt_rt() -> bool {
    match std::fs::read_to_string("/sys/kernel/realtime") {
        Ok(t) => t.trim() == "1",
        Err(_) => std::fs::read_to_string("/proc/sys/kernel/version").is_ok_and(|v| v.split_whitespace().any(|w| w == "PREEMPT_RT")),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn merge_toml_overrides_keys_and_keeps_the_rest() {
        let m = super::merge_toml("[a]\nx = 1\ny = 2\n[b]\nz = 3\n", "[a]\ny = 5\n[c]\nw = 6\n");
        let t: toml::Table = m.parse().unwrap();
        assert_eq!(t["a"]["x"].as_integer(), Some(1));
        assert_eq!(t["a"]["y"].as_integer(), Some(5));
        assert_eq!(t["b"]["z"].as_integer(), Some(3));
        assert_eq!(t["c"]["w"].as_integer(), Some(6));
    }
}
