//! `cargo xtask <task>`: the project's own tasks.
//!
//! - `test`: formatting and lint gates, the tools the tests need (installed
//!   when missing), every unit, property and in-process test, then the vcan
//!   tests: natively where this host can make vcan0, else in the guest;
//! - `demo`: the paper scenario closed loop over vcan, into `out/demo/`;
//! - `vcan [FILTER]`: only the vcan tests;
//! - `vm -- CMD`: a shell command inside the guest;
//! - `console`: only the browser test of the simulator console (simulation);
//! - `console-live`: the console live over vcan in the guest, the page in
//!   Chromium on this host;
//! - `tools`: only install what the tests need (cantools in `target/py`,
//!   Chromium and the page's npm packages, the guest's host tools);
//! - `ui-vendor`: copy uPlot from npm (`console/ui/node_modules`) into
//!   `console/ui/vendor/`, which the binary embeds.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

mod deb;
mod slurm;
mod systemd_guest;
mod vm;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_path_buf()
}

fn run(what: &str, cmd: &mut Command) -> Result<()> {
    eprintln!("xtask: {what}");
    // The workspace root unless the caller chose a folder (npm ci runs in
    // console/ui: overriding it made npm look for a lock file at the
    // root, which only a fresh clone, with no node_modules yet, showed).
    if cmd.get_current_dir().is_none() {
        cmd.current_dir(root());
    }
    let status = cmd.status().with_context(|| format!("cannot start: {what}"))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    Ok(())
}

/// The gate's seed for every property test (see `test`).
const PROPTEST_SEED: &str = "20261215";

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

/// A Python virtual environment under `target/py` with cantools, for the
/// DBC cross-check (PyPI is one of the reachable registries). A virtual
/// environment, because Debian's own Python refuses `pip install`
/// (EXTERNALLY-MANAGED) and a fresh Debian has no pip; `python3 -m venv`
/// needs Debian's `python3-venv`, installed with apt when missing.
fn ensure_cantools() -> Result<()> {
    let ok = |c: &mut Command| {
        c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).status().map(|s| s.success()).unwrap_or(false)
    };
    let venv = root().join("target/py");
    let py = venv.join("bin/python3");
    // autosar-e2e (module e2e): E2E Profile 1 by someone else, for
    // can-proto/tests/e2e_p01.rs; pinned, as its API changed at 1.0.
    // mcap and mcap-ros2-support: the MCAP readers, for tools/tests/mcap.rs.
    // cyclonedds: Eclipse Cyclone DDS (its Python binding, with the C
    // library in the wheel), the ROS 2 peer of tests/tests/ros2.rs.
    // canopen (python-canopen): a CANopen master and SDO client no one here
    // wrote, for plant-emulator/tests/cia402_python.rs.
    let wanted = [
        "cantools".to_string(),
        format!("autosar-e2e=={AUTOSAR_E2E_VERSION}"),
        format!("mcap=={MCAP_VERSION}"),
        format!("mcap-ros2-support=={MCAP_ROS2_VERSION}"),
        format!("cyclonedds=={CYCLONEDDS_VERSION}"),
        format!("canopen=={CANOPEN_VERSION}"),
    ];
    if py.exists()
        && ok(Command::new(&py)
            .args(["-c", "import cantools, e2e.p01, mcap.reader, mcap_ros2.decoder, cyclonedds.domain, canopen.profiles.p402"]))
    {
        return Ok(());
    }
    if py.exists() && ok(Command::new(&py).args(["-c", "import cantools"])) {
        return run(
            "installing autosar-e2e, mcap, mcap-ros2-support, cyclonedds and canopen into target/py",
            Command::new(&py).args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check"]).args(&wanted[1..]),
        );
    }
    if !ok(Command::new("python3").args(["-c", "import sys"])) {
        apt_install(&["python3", "python3-venv"])?;
    }
    if !ok(Command::new("python3").args(["-c", "import ensurepip, venv"])) {
        apt_install(&["python3-venv"])?;
    }
    let _ = std::fs::remove_dir_all(&venv);
    run("python3 -m venv target/py", Command::new("python3").arg("-m").arg("venv").arg(&venv))?;
    run(
        "installing cantools, autosar-e2e, mcap, mcap-ros2-support, cyclonedds and canopen into target/py (pip install)",
        Command::new(&py).args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check"]).args(&wanted),
    )
}

/// The MCAP readers the gate reads epw's MCAP files with.
const MCAP_VERSION: &str = "1.6.0";
const MCAP_ROS2_VERSION: &str = "0.6.0";

/// The Cyclone DDS the gate's ROS 2 peer runs on.
const CYCLONEDDS_VERSION: &str = "11.0.1";

/// The python-canopen the gate checks the emulated CiA 402 drive against.
const CANOPEN_VERSION: &str = "2.4.1";

/// The autosar-e2e the gate checks E2E Profile 1 against.
const AUTOSAR_E2E_VERSION: &str = "1.0.0";

/// A cargo tool from crates.io, at a pinned version, into `target/tools`
/// when it is not there; returns the directory to put first on PATH.
fn ensure_cargo_tool(name: &str, version: &str) -> Result<PathBuf> {
    let dir = root().join("target/tools");
    let bin = dir.join("bin").join(name);
    let installed = Command::new(&bin)
        .arg("--version")
        .output()
        .map(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains(version))
        .unwrap_or(false);
    if !installed {
        run(
            &format!("installing {name} {version} into target/tools (cargo install --locked)"),
            cargo().args(["install", "--locked", "--quiet", name, "--version", version, "--root"]).arg(&dir),
        )?;
    }
    Ok(dir.join("bin"))
}

/// Where cargo-deny 0.20 looks for the RustSec database of
/// `https://github.com/RustSec/advisory-db` under deny.toml's `db-path`.
const ADVISORY_DB_DIR: &str = "target/advisory-dbs/advisory-db-3157b0e258782691";

/// Clones deny/advisory-db.bundle (a one-commit snapshot of the RustSec
/// database) to where cargo-deny reads it offline.
fn advisory_db_from_bundle() -> Result<()> {
    let dir = root().join(ADVISORY_DB_DIR);
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    std::fs::create_dir_all(dir.parent().unwrap())?;
    run(
        "the RustSec advisory database from deny/advisory-db.bundle",
        Command::new("git").args(["-c", "init.defaultBranch=main", "clone", "-q"]).arg(root().join("deny/advisory-db.bundle")).arg(&dir),
    )
}

/// `cargo xtask advisory-db-update`, on a machine that reaches GitHub: the
/// newest RustSec database as a one-commit bundle (its upstream commit's
/// date, which cargo-deny's staleness check reads) in deny/.
fn advisory_db_update() -> Result<()> {
    let tmp = root().join("target/advisory-db-update");
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp)?;
    }
    run(
        "git clone --depth 1 https://github.com/RustSec/advisory-db",
        Command::new("git").args(["clone", "-q", "--depth", "1", "https://github.com/RustSec/advisory-db"]).arg(tmp.join("upstream")),
    )?;
    let up = tmp.join("upstream");
    let out = Command::new("git").args(["log", "-1", "--format=%H%n%cD"]).current_dir(&up).output()?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let mut lines = text.lines();
    let (commit, date) = (lines.next().unwrap_or_default().to_string(), lines.next().unwrap_or_default().to_string());
    std::fs::remove_dir_all(up.join(".git"))?;
    let git = |args: &[&str]| {
        let mut c = Command::new("git");
        c.args(["-c", "init.defaultBranch=main", "-c", "user.name=epw", "-c", "user.email=epw@localhost"]).args(args).current_dir(&up);
        c.env("GIT_AUTHOR_DATE", &date).env("GIT_COMMITTER_DATE", &date);
        c
    };
    run("git init", &mut git(&["init", "-q"]))?;
    run("git add", &mut git(&["add", "-A"]))?;
    run("git commit", &mut git(&["commit", "-q", "-m", &format!("RustSec advisory-db snapshot of {commit}")]))?;
    run("git bundle", git(&["bundle", "create"]).arg(root().join("deny/advisory-db.bundle")).args(["HEAD", "main"]))?;
    eprintln!("xtask: deny/advisory-db.bundle is now RustSec's {commit} of {date}; commit it");
    Ok(())
}

/// The pinned cargo tools the gate installs.
const CARGO_DENY_VERSION: &str = "0.20.2";
const CARGO_MACHETE_VERSION: &str = "0.9.2";

/// `apt-get install` as root; when not root (or with no apt), the error
/// names the packages and the line to run, and nothing is attempted.
pub(crate) fn apt_install(packages: &[&str]) -> Result<()> {
    // SAFETY: geteuid has no preconditions.
    let root_user = unsafe { vm_geteuid() } == 0;
    if !root_user || !vm::have("apt-get") {
        bail!("these Debian packages are needed: sudo apt-get install -y {}", packages.join(" "));
    }
    run("apt-get update", Command::new("apt-get").args(["update", "-q"]))?;
    run(
        &format!("apt-get install {}", packages.join(" ")),
        Command::new("apt-get").args(["install", "-y", "-q"]).args(packages).env("DEBIAN_FRONTEND", "noninteractive"),
    )
}

unsafe extern "C" {
    #[link_name = "geteuid"]
    fn vm_geteuid() -> u32;
}

fn test() -> Result<()> {
    run("cargo fmt --all --check", cargo().args(["fmt", "--all", "--check"]))?;
    run(
        "cargo clippy --workspace --all-targets -- -D warnings",
        cargo().args(["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"]),
    )?;
    // Advisories, licences, duplicate crates and sources of the shipped tree
    // (deny.toml), offline: the RustSec database is the snapshot in
    // deny/advisory-db.bundle (CI reaches no GitHub); and no dependency
    // that nothing uses.
    let tools = ensure_cargo_tool("cargo-deny", CARGO_DENY_VERSION)?;
    ensure_cargo_tool("cargo-machete", CARGO_MACHETE_VERSION)?;
    advisory_db_from_bundle()?;
    // cargo-deny reads `cargo metadata`, which needs the sources of every
    // package in Cargo.lock, for every platform (windows-sys too), while a
    // build fetches only this platform's: on a machine that never fetched
    // them, `--offline` failed. Fetch them all first (crates.io is
    // reachable); deny.toml's [graph] targets then restricts what it judges
    // to the targets we ship.
    run("cargo fetch --locked (every platform's sources, for cargo deny)", cargo().args(["fetch", "--locked"]))?;
    let path = format!("{}:{}", tools.display(), std::env::var("PATH").unwrap_or_default());
    run("cargo deny --offline check", cargo().env("PATH", &path).args(["deny", "--offline", "check"]))?;
    run("cargo machete (unused dependencies)", Command::new(tools.join("cargo-machete")).current_dir(root()))?;
    service_holds_only_the_chair()?;
    // The codecs without std, as drive-board firmware would build them,
    // with the embedded-can Frame trait.
    run(
        "cargo build -p can-proto --no-default-features --features embedded-can",
        cargo().args(["build", "-p", "can-proto", "--no-default-features", "--features", "embedded-can"]),
    )?;
    run(
        "cargo clippy -p can-proto --features embedded-can --all-targets -- -D warnings",
        cargo().args(["clippy", "-p", "can-proto", "--features", "embedded-can", "--all-targets", "--", "-D", "warnings"]),
    )?;
    run(
        "cargo test -p can-proto --features embedded-can --lib",
        cargo().args(["test", "-p", "can-proto", "--features", "embedded-can", "--lib"]),
    )?;
    ensure_cantools()?;
    // The ROS 2 test (tests/tests/ros2.rs) makes a network namespace with
    // only loopback: util-linux's unshare and iproute2's ip.
    if Command::new("ip").arg("-V").stdout(std::process::Stdio::null()).status().map(|s| !s.success()).unwrap_or(true) {
        apt_install(&["iproute2"])?;
    }
    // The property tests draw from one fixed seed in the gate, so the gate
    // gives the same answer every time (a draw that fails is then a finding
    // to fix, found again by anyone); `PROPTEST_RNG_SEED=<n> cargo test`
    // explores others.
    let mut t = cargo();
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        t.env("PROPTEST_RNG_SEED", PROPTEST_SEED);
    }
    run("cargo test --workspace", t.args(["test", "--workspace"]))?;
    // The Debian package, linted (the systemd guest installs it).
    deb::lint(&deb::build()?)?;
    shipped_sweeps()?;
    // The faults sweep again as a Slurm array, merged: the whole sweep's bytes.
    slurm::test()?;
    console_tests()?;
    vcan_tests(&[])?;
    systemd_tests(&[])?;
    console_live()?;
    eprintln!("xtask: all tests passed");
    Ok(())
}

/// The shipped sweeps (`config/sweeps/*.toml`), each run whole and held to
/// the counts docs/robustness.md quotes (`config/sweeps/expected/`): every
/// invariant's count, the first faults and the final states. A change that
/// moves one fails here, with the differences listed; one meant to move
/// them rewrites the file (`epw sweep --write-expected`) and says why.
fn shipped_sweeps() -> Result<()> {
    // Every spec shipped (a file that varies something) is held to counts.
    let dir = root().join("config/sweeps");
    for e in std::fs::read_dir(&dir).with_context(|| format!("cannot list {}", dir.display()))? {
        let p = e?.path();
        let name = p.file_stem().and_then(|n| n.to_str()).unwrap_or_default().to_string();
        let is_spec = p.extension().is_some_and(|x| x == "toml")
            && std::fs::read_to_string(&p).is_ok_and(|t| t.lines().any(|l| l.trim() == "[[vary]]"));
        if is_spec && !SHIPPED_SWEEPS.contains(&name.as_str()) {
            bail!("{} is a sweep the gate does not run: add it to SHIPPED_SWEEPS with config/sweeps/expected/{name}.toml", p.display());
        }
    }
    for name in SHIPPED_SWEEPS {
        let spec = format!("config/sweeps/{name}.toml");
        let expect = format!("config/sweeps/expected/{name}.toml");
        let out = format!("target/sweeps/{name}");
        run(
            &format!("epw sweep --spec {spec} --expect {expect}"),
            cargo().args([
                "run",
                "--release",
                "-q",
                "-p",
                "epw-tools",
                "--bin",
                "epw",
                "--",
                "sweep",
                "--quiet",
                "--spec",
                &spec,
                "--out",
                &out,
                "--expect",
                &expect,
            ]),
        )?;
    }
    Ok(())
}

/// The sweeps the gate runs whole.
const SHIPPED_SWEEPS: [&str; 6] = ["drive", "robustness", "faults", "faults-cia402", "envelope", "inputs"];

/// What the chair's process must never link: the web console's stack, the
/// plots, the sweep's thread pool and progress bar, identification's
/// linear algebra, the emulator (issue 23: the service holds only the
/// chair, accountable crate by crate), and the ROS 2 bridge's DDS (issue
/// 27: nothing of DDS enters epwd).
const NOT_IN_THE_SERVICE: [&str; 12] = [
    "axum",
    "hyper",
    "plotters",
    "rayon",
    "indicatif",
    "nalgebra",
    "epw-plant",
    "epw-console",
    "epw-tools",
    "epw-ros2",
    "ros2-client",
    "rustdds",
];

/// `cargo tree -p epwd -e normal` has none of [`NOT_IN_THE_SERVICE`].
fn service_holds_only_the_chair() -> Result<()> {
    eprintln!("xtask: cargo tree -p epwd -e normal (what the service links)");
    let out = cargo().args(["tree", "-p", "epwd", "-e", "normal", "--prefix", "none"]).current_dir(root()).output()?;
    if !out.status.success() {
        bail!("cargo tree -p epwd failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let crates: std::collections::BTreeSet<&str> = text.lines().filter_map(|l| l.split_whitespace().next()).collect();
    let found: Vec<&str> = NOT_IN_THE_SERVICE.iter().copied().filter(|c| crates.contains(c)).collect();
    if !found.is_empty() {
        bail!("the service's dependency tree has {found:?}: those belong to the tools (epw-tools), not to epwd");
    }
    eprintln!("xtask: epwd links {} crates, none of {NOT_IN_THE_SERVICE:?}", crates.len());
    Ok(())
}

/// Debian's Chromium (apt) and the npm packages of the console's page
/// (`npm ci` in console/ui: uPlot and playwright-core), installed
/// when missing.
fn ensure_browser_tools() -> Result<()> {
    let ok = |c: &mut Command| c.stdout(std::process::Stdio::null()).status().map(|s| s.success()).unwrap_or(false);
    if !Path::new("/usr/bin/chromium").exists() {
        apt_install(&["chromium"])?;
    }
    if !ok(Command::new("node").arg("--version")) || !ok(Command::new("npm").arg("--version")) {
        apt_install(&["nodejs", "npm"])?;
    }
    let major = Command::new("node")
        .args(["-p", "process.versions.node.split('.')[0]"])
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse::<u32>().ok())
        .unwrap_or(0);
    if major < 20 {
        bail!(
            "the console's browser tests need Node >= 20 (playwright-core 1.66's engines); this node is major version {major} \
             (Debian 12's nodejs is 18, Debian 13's is 20): put a Node 20 or newer first on PATH"
        );
    }
    let ui = root().join("console/ui");
    let stamp = ui.join("node_modules/.package-lock.json");
    let lock = ui.join("package-lock.json");
    let fresh = std::fs::metadata(&stamp).and_then(|s| s.modified()).ok() >= std::fs::metadata(&lock).and_then(|l| l.modified()).ok();
    if !stamp.exists() || !fresh {
        run("npm ci in console/ui", Command::new("npm").args(["ci", "--no-audit", "--no-fund"]).current_dir(&ui))?;
    }
    Ok(())
}

const VENDORED: [(&str, &str); 3] = [
    ("uplot/dist/uPlot.iife.min.js", "uPlot.iife.min.js"),
    ("uplot/dist/uPlot.min.css", "uPlot.min.css"),
    ("uplot/LICENSE", "uPlot.LICENSE"),
];

/// The embedded uPlot files must be npm's, byte for byte.
fn check_vendored() -> Result<()> {
    let ui = root().join("console/ui");
    for (from, to) in VENDORED {
        let npm = std::fs::read(ui.join("node_modules").join(from)).with_context(|| format!("reading node_modules/{from}"))?;
        let ours = std::fs::read(ui.join("vendor").join(to)).with_context(|| format!("reading vendor/{to}"))?;
        if npm != ours {
            bail!("console/ui/vendor/{to} differs from npm's {from}: run `cargo xtask ui-vendor`");
        }
    }
    eprintln!("xtask: the embedded uPlot equals npm's (console/ui/package-lock.json)");
    Ok(())
}

fn ui_vendor() -> Result<()> {
    ensure_browser_tools()?;
    let ui = root().join("console/ui");
    for (from, to) in VENDORED {
        std::fs::copy(ui.join("node_modules").join(from), ui.join("vendor").join(to)).with_context(|| format!("copying {from}"))?;
    }
    check_vendored()
}

/// The simulator console in headless Chromium.
fn console_tests() -> Result<()> {
    ensure_browser_tools()?;
    check_vendored()?;
    run("cargo build --release -p epw-tools", cargo().args(["build", "--release", "-p", "epw-tools"]))?;
    run(
        "console tests in headless Chromium",
        cargo().args(["test", "--release", "-p", "epw-tests", "--features", "browser", "--test", "console_browser", "--", "--nocapture"]),
    )
}

/// The console live: `epwd` and `epw-plant run --ui` on vcan0 in the guest,
/// the page in headless Chromium on this host through a forwarded port,
/// for a 40 s live run. The guest records the CPU time of every emulator
/// thread while the page is open.
fn console_live() -> Result<()> {
    ensure_browser_tools()?;
    run("cargo build --release -p epwd -p epw-tools", cargo().args(["build", "--release", "-p", "epwd", "-p", "epw-tools"]))?;
    let root = root();
    let d = root.join("target/console-e2e-live");
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d)?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let job = format!(
        r#"{pre}
D={d}
mkdir -p /tmp/live
# Logs on tmpfs (9p writes stall the guest), copied to the share at the end.
# The shipped configurations, with one stated difference: full forward is
# the paper's 0.5 m/s, as in the console's simulation (at the default
# 0.8 m/s the Table 1 chair needs 23.8 V of 24 V up 4°, leaving no headroom
# against the test's disturbance).
EPWD_CAN__INTERFACE=vcan0 EPWD_SERVICE__LOG=stderr EPWD_SHAPING__MAX_FORWARD_M_S=0.5 \
  $B/epwd run --config config/epwd.toml --status-socket /tmp/live/d.sock > /tmp/live/epwd.log 2>&1 &
E=$!
$B/epw-plant run --interface vcan0 --ui 0.0.0.0:8080 --ui-data-dir /tmp/live/data > /tmp/live/plant.out 2> /tmp/live/plant.log &
P=$!
for i in $(seq 1 150); do grep -q "console:" /tmp/live/plant.out && break; sleep 0.2; done
cpu() {{ for t in /proc/$P/task/*; do echo "$(cat $t/comm) $(cut -d' ' -f14,15 $t/stat)"; done; }}
cpu > $D/cpu-start.txt; cut -d' ' -f1 /proc/uptime > $D/uptime-start.txt
echo ready > $D/guest-ready
# Guest time: on virtual time an idle guest runs ahead of the host's clock,
# so the wait is long; QEMU's own timeout (wall time) bounds the test.
for i in $(seq 1 20000); do [ -e $D/host-done ] && break; sleep 0.2; done
cpu > $D/cpu-end.txt; cut -d' ' -f1 /proc/uptime > $D/uptime-end.txt
kill -TERM $P; wait $P; P_RC=$?
kill -TERM $E; wait $E
cp /tmp/live/epwd.log /tmp/live/plant.out /tmp/live/plant.log $D/
echo "plant exit $P_RC"
[ -e $D/host-done ]
"#,
        pre = vm::GUEST_PREAMBLE,
        d = d.display()
    );
    let guest = vm::prepare(&root)?;
    eprintln!("xtask: the console live in the guest, page on this host at http://127.0.0.1:{port}/");
    let g = std::thread::spawn(move || guest.run_full(&job, 1200, Some(port)));
    let t0 = std::time::Instant::now();
    while !d.join("guest-ready").exists() {
        if g.is_finished() || t0.elapsed().as_secs() > 600 {
            let r = g.join();
            bail!("the guest did not start the live console ({:?})", r.map(|r| r.map(|x| x.0)));
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    // The guest is on virtual time: the browser competing with QEMU for the
    // host's two cores slows the guest in wall time but stalls nothing
    // inside it, and the page judges the run on the guest's clock (the
    // emulator's time in its rows).
    let e2e = Command::new("node")
        .arg(root.join("tests/browser/console.e2e.mjs"))
        .arg(format!("http://127.0.0.1:{port}/"))
        .arg(&d)
        .arg("live")
        .env("E2E_RUN_S", "40")
        .stderr(std::process::Stdio::inherit())
        .output();
    std::fs::write(d.join("host-done"), "done\n")?;
    let guest_code = g.join().map_err(|_| anyhow::anyhow!("the guest thread panicked"))??.0;
    let e2e = e2e.context("cannot run node")?;
    let findings = String::from_utf8_lossy(&e2e.stdout).lines().last().unwrap_or("{}").to_string();
    std::fs::write(d.join("findings.json"), &findings)?;
    // CPU per emulator thread over the page's session (guest time).
    let read = |f: &str| std::fs::read_to_string(d.join(f)).unwrap_or_default();
    let parse = |t: String| -> std::collections::BTreeMap<String, f64> {
        let mut m = std::collections::BTreeMap::new();
        for l in t.lines() {
            let f: Vec<&str> = l.split_whitespace().collect();
            if f.len() == 3 {
                let ticks = f[1].parse::<f64>().unwrap_or(0.0) + f[2].parse::<f64>().unwrap_or(0.0);
                *m.entry(f[0].to_string()).or_insert(0.0) += ticks / 100.0;
            }
        }
        m
    };
    let (c0, c1) = (parse(read("cpu-start.txt")), parse(read("cpu-end.txt")));
    let wall = read("uptime-end.txt").trim().parse::<f64>().unwrap_or(0.0) - read("uptime-start.txt").trim().parse::<f64>().unwrap_or(0.0);
    let mut report = String::new();
    for (name, end) in &c1 {
        let used = end - c0.get(name).copied().unwrap_or(0.0);
        report.push_str(&format!("  {name:<16} {used:7.2} s CPU  {:5.1} % of one vCPU\n", 100.0 * used / wall.max(1e-9)));
    }
    let summary = format!(
        "console live CPU in the guest over {wall:.1} s of guest time of page session (virtual time: a virtual CPU's figures; thread by thread):\n{report}"
    );
    std::fs::write(d.join("cpu.txt"), &summary)?;
    eprintln!("{summary}console live findings: {findings}");
    if !e2e.status.success() {
        bail!("the live console browser test failed ({}); its output is above, the guest's logs in {}", e2e.status, d.display());
    }
    if guest_code != 0 {
        bail!("the live console's guest job failed (exit {guest_code}); logs in {}", d.display());
    }
    let csv = std::fs::read_to_string(d.join("console-live-run.csv")).context("the downloaded live CSV")?;
    let header = csv.lines().next().unwrap_or("");
    if !header.starts_with("t_s,yref_r_rad_s,omega_r_rad_s") || csv.lines().count() < 20_000 {
        bail!("the live CSV is not the simulator's columns over the run ({} lines, header {header:?})", csv.lines().count());
    }
    let dump = d.join("console-live-run.candump.log");
    let decode = Command::new(root.join("target/release/epw")).arg("decode").arg(&dump).stdout(std::process::Stdio::null()).status()?;
    if decode.code() == Some(2) {
        bail!("the live candump log is not readable by epw decode");
    }
    eprintln!("xtask: the live console passed; files in {}", d.display());
    Ok(())
}

/// The test executable built for `--features vcan`.
fn vcan_test_executable() -> Result<PathBuf> {
    test_executable("vcan", "vcan")
}

/// Builds (release) the integration test `test` of epw-tests with
/// `feature` on, and returns its executable's path from cargo's messages.
fn test_executable(feature: &str, test: &str) -> Result<PathBuf> {
    let out = cargo()
        .args(["test", "--release", "-p", "epw-tests", "--features", feature, "--test", test, "--no-run", "--message-format=json"])
        .current_dir(root())
        .stderr(std::process::Stdio::inherit())
        .output()?;
    if !out.status.success() {
        bail!("building the {test} tests failed");
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let name = format!("\"name\":\"{test}\"");
    for line in text.lines() {
        if line.contains("\"reason\":\"compiler-artifact\"")
            && line.contains(&name)
            && let Some(i) = line.find("\"executable\":\"")
        {
            let rest = &line[i + 14..];
            if let Some(j) = rest.find('"') {
                return Ok(PathBuf::from(&rest[..j]));
            }
        }
    }
    bail!("no {test} test executable in cargo's output")
}

/// What the vcan tests run beside epwd and epw-plant on a host with vcan
/// (`tests/src/procs.rs`, `tests/tests/vcan.rs`): can-utils' candump,
/// cansend, cangen and canplayer, and rt-tests' cyclictest. In the guest
/// they come from the guest's own packages (vm.rs).
fn ensure_native_bench_tools() -> Result<()> {
    let have = vm::have;
    let mut missing: Vec<&str> = Vec::new();
    if ["candump", "cansend", "cangen", "canplayer"].iter().any(|c| !have(c)) {
        missing.push("can-utils");
    }
    if !have("cyclictest") {
        missing.push("rt-tests");
    }
    if missing.is_empty() { Ok(()) } else { apt_install(&missing) }
}

/// Whether this host can make vcan interfaces itself.
fn native_vcan() -> bool {
    let ok = |c: &mut Command| {
        c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).status().map(|s| s.success()).unwrap_or(false)
    };
    if std::path::Path::new("/sys/class/net/vcan0").exists() {
        return true;
    }
    if ok(Command::new("ip").args(["link", "add", "dev", "vcan0", "type", "vcan"])) {
        return ok(Command::new("ip").args(["link", "set", "up", "vcan0"]));
    }
    false
}

fn vcan_tests(filter: &[String]) -> Result<()> {
    run(
        "cargo build --release -p epwd -p epw-tools -p epw-ros2",
        cargo().args(["build", "--release", "-p", "epwd", "-p", "epw-tools", "-p", "epw-ros2"]),
    )?;
    // The scripted ROS 2 peer of the bridge's vcan test.
    run(
        "cargo build --release -p epw-tests --bin ros2_peer",
        cargo().args(["build", "--release", "-p", "epw-tests", "--bin", "ros2_peer"]),
    )?;
    let exe = vcan_test_executable()?;
    let bin_dir = root().join("target/release");
    let filter = filter.join(" ");
    if native_vcan() {
        eprintln!("xtask: vcan tests natively on this host's vcan0");
        ensure_native_bench_tools()?;
        return run(
            "vcan tests (native)",
            Command::new(&exe).args(["--test-threads=1", "--nocapture"]).args(filter.split_whitespace()).env("EPW_BIN_DIR", &bin_dir),
        );
    }
    eprintln!("xtask: this host cannot make vcan0; running the vcan tests in the PREEMPT_RT guest (cargo xtask vm)");
    let guest = vm::prepare(&root())?;
    // The test output goes to a file on the share, not the serial console,
    // which drops characters under load.
    let out_file = root().join("target/vm/vcan-tests.txt");
    let run_in_guest = |filters: &str| -> Result<(i32, String)> {
        let _ = std::fs::remove_file(&out_file);
        // The binaries and the test executable run from the guest's RAM
        // (GUEST_PREAMBLE says why). The output streams to the share: only
        // the test runner waits for those writes, never the two processes.
        let job = format!(
            "{}cp {} $B/vcan-tests\nEPW_BIN_DIR=$B $B/vcan-tests --test-threads=1 --nocapture {} > {} 2>&1\n",
            vm::GUEST_PREAMBLE,
            exe.display(),
            filters,
            out_file.display()
        );
        let code = guest.run(&job, 3600)?;
        let text = std::fs::read_to_string(&out_file).unwrap_or_default();
        eprintln!("---- vcan tests (guest) ----\n{text}---- end of vcan tests ----");
        Ok((code, text))
    };
    // One run, no retry: the guest is on virtual time, so a failure is the
    // code's, not the host's timing, and one failure fails the gate.
    let (code, _) = run_in_guest(&filter)?;
    if code != 0 {
        bail!("the vcan tests failed in the guest (exit {code}); their output is above");
    }
    Ok(())
}

/// The systemd tests (`tests/tests/systemd.rs`) in the guest whose PID 1
/// is systemd (`systemd_guest`), on virtual time like the vcan guest.
fn systemd_tests(filter: &[String]) -> Result<()> {
    // The package the guest installs with dpkg -i (the README's apt install).
    deb::build()?;
    let exe = test_executable("systemd", "systemd")?;
    eprintln!("xtask: the systemd tests in the guest whose PID 1 is systemd");
    let guest = systemd_guest::prepare(&root())?;
    let out_file = root().join("target/vm/systemd-tests.txt");
    let _ = std::fs::remove_file(&out_file);
    let job = format!(
        "{}cp {} $B/systemd-tests\nEPW_BIN_DIR=$B $B/systemd-tests --test-threads=1 --nocapture {} > {} 2>&1\n",
        vm::GUEST_PREAMBLE,
        exe.display(),
        filter.join(" "),
        out_file.display()
    );
    let code = guest.run(&job, 1800)?;
    let text = std::fs::read_to_string(&out_file).unwrap_or_default();
    eprintln!("---- systemd tests (guest) ----\n{text}---- end of systemd tests ----");
    if code != 0 {
        bail!("the systemd tests failed in the guest (exit {code}); their output is above");
    }
    Ok(())
}

/// `cargo xtask demo`: the paper scenario closed loop over vcan.
fn demo() -> Result<()> {
    run(
        "cargo build --release -p epwd -p epw-tools -p epw-tests --bin vcan-demo",
        cargo().args(["build", "--release", "-p", "epwd", "-p", "epw-tools", "-p", "epw-tests", "--bin", "vcan-demo"]),
    )?;
    let out = root().join("out/demo");
    std::fs::create_dir_all(&out)?;
    let demo = root().join("target/release/vcan-demo");
    if native_vcan() {
        run("vcan-demo run (native vcan0)", Command::new(&demo).arg("run").arg(&out))?;
    } else {
        eprintln!("xtask: this host cannot make vcan0; running the demo in the PREEMPT_RT guest (about a minute)");
        let guest = vm::prepare(&root())?;
        let job = format!("{}EPW_BIN_DIR=$B $B/vcan-demo run {}\n", vm::GUEST_PREAMBLE, out.display());
        let code = guest.run(&job, 1800)?;
        if code != 0 {
            bail!("the demo failed in the guest (exit {code}); its output is above");
        }
    }
    run("vcan-demo report", Command::new(&demo).arg("report").arg(&out))
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("test") => test(),
        Some("vcan") => vcan_tests(&args[1..]),
        Some("demo") => demo(),
        Some("console") => console_tests(),
        Some("deb") => deb::lint(&deb::build()?),
        Some("slurm") => slurm::test(),
        Some("console-live") => console_live(),
        Some("ui-vendor") => ui_vendor(),
        Some("tools") => {
            ensure_cantools()?;
            ensure_browser_tools()?;
            vm::ensure_host_tools()
        }
        Some("systemd") => systemd_tests(&args[1..]),
        Some("advisory-db-update") => advisory_db_update(),
        Some("systemd-vm") => {
            let cmd: Vec<String> = args.iter().skip(1).skip_while(|a| *a == "--").cloned().collect();
            let guest = systemd_guest::prepare(&root())?;
            let code = guest.run(&format!("{}{}", vm::GUEST_PREAMBLE, cmd.join(" ")), 1800)?;
            std::process::exit(code);
        }
        Some("vm") => {
            let cmd: Vec<String> = args.iter().skip(1).skip_while(|a| *a == "--").cloned().collect();
            if cmd.is_empty() {
                bail!("usage: cargo xtask vm -- CMD");
            }
            let guest = vm::prepare(&root())?;
            let code = guest.run(&cmd.join(" "), 1800)?;
            std::process::exit(code);
        }
        other => {
            eprintln!(
                "usage: cargo xtask test | demo | vcan [FILTER] | systemd [FILTER] | deb | slurm | vm -- CMD | systemd-vm -- CMD | advisory-db-update | console | console-live | ui-vendor | tools"
            );
            if let Some(o) = other {
                bail!("unknown task {o:?}");
            }
            bail!("no task given")
        }
    }
}
