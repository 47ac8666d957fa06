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
    eprintln!("xtask: all tests passed");
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("test") => test(),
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
            eprintln!("usage: cargo xtask test | vm -- CMD");
            if let Some(o) = other {
                bail!("unknown task {o:?}");
            }
            bail!("no task given")
        }
    }
}
