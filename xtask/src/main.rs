//! `cargo xtask <task>`: the project's own tasks.
//!
//! - `test`: formatting and lint gates, the tools the tests need (installed
//!   when missing), then every unit, property and in-process test.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

mod vm;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_path_buf()
}

fn run(what: &str, cmd: &mut Command) -> Result<()> {
    eprintln!("xtask: {what}");
    let status = cmd.current_dir(root()).status().with_context(|| format!("cannot start: {what}"))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    Ok(())
}

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
}

/// python3 with cantools, for the DBC cross-check; installed with pip when
/// missing (PyPI is one of the reachable registries).
fn ensure_cantools() -> Result<()> {
    let ok = |c: &mut Command| c.status().map(|s| s.success()).unwrap_or(false);
    if !ok(Command::new("python3").args(["-c", "import sys"])) {
        bail!("python3 is needed for the cantools check of the DBC: install it (apt-get install python3 python3-pip)");
    }
    if ok(Command::new("python3").args(["-c", "import cantools"])) {
        return Ok(());
    }
    run(
        "installing cantools (python3 -m pip install cantools)",
        Command::new("python3").args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check", "cantools"]),
    )
}

fn test() -> Result<()> {
    run("cargo fmt --all --check", cargo().args(["fmt", "--all", "--check"]))?;
    run(
        "cargo clippy --workspace --all-targets -- -D warnings",
        cargo().args(["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"]),
    )?;
    ensure_cantools()?;
    run("cargo test --workspace", cargo().args(["test", "--workspace"]))?;
    vcan_tests(&[])?;
    eprintln!("xtask: all tests passed");
    Ok(())
}

/// The test executable built for `--features vcan`.
fn vcan_test_executable() -> Result<PathBuf> {
    let out = cargo()
        .args(["test", "--release", "-p", "epw-tests", "--features", "vcan", "--test", "vcan", "--no-run", "--message-format=json"])
        .current_dir(root())
        .stderr(std::process::Stdio::inherit())
        .output()?;
    if !out.status.success() {
        bail!("building the vcan tests failed");
    }
    let text = String::from_utf8_lossy(&out.stdout);
    for line in text.lines() {
        if line.contains("\"reason\":\"compiler-artifact\"")
            && line.contains("\"name\":\"vcan\"")
            && let Some(i) = line.find("\"executable\":\"")
        {
            let rest = &line[i + 14..];
            if let Some(j) = rest.find('"') {
                return Ok(PathBuf::from(&rest[..j]));
            }
        }
    }
    bail!("no vcan test executable in cargo's output")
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
    run("cargo build --release -p epwd -p epw-plant", cargo().args(["build", "--release", "-p", "epwd", "-p", "epw-plant"]))?;
    let exe = vcan_test_executable()?;
    let bin_dir = root().join("target/release");
    let filter = filter.join(" ");
    if native_vcan() {
        eprintln!("xtask: vcan tests natively on this host's vcan0");
        return run(
            "vcan tests (native)",
            Command::new(&exe).args(["--test-threads=1", "--nocapture"]).args(filter.split_whitespace()).env("EPW_BIN_DIR", &bin_dir),
        );
    }
    eprintln!("xtask: this host cannot make vcan0; running the vcan tests in the PREEMPT_RT guest (cargo xtask vm)");
    let guest = vm::prepare(&root())?;
    let job =
        format!("{}EPW_BIN_DIR={} {} --test-threads=1 --nocapture {}\n", vm::GUEST_PREAMBLE, bin_dir.display(), exe.display(), filter);
    let code = guest.run(&job, 2, 3600)?;
    if code != 0 {
        bail!("the vcan tests failed in the guest (exit {code}); their output is above");
    }
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("test") => test(),
        Some("vcan") => vcan_tests(&args[1..]),
        Some("vm") => {
            let cmd: Vec<String> = args.iter().skip(1).skip_while(|a| *a == "--").cloned().collect();
            if cmd.is_empty() {
                bail!("usage: cargo xtask vm -- CMD");
            }
            let guest = vm::prepare(&root())?;
            let code = guest.run(&cmd.join(" "), 1, 1800)?;
            std::process::exit(code);
        }
        other => {
            eprintln!("usage: cargo xtask test | vcan [FILTER] | vm -- CMD");
            if let Some(o) = other {
                bail!("unknown task {o:?}");
            }
            bail!("no task given")
        }
    }
}
