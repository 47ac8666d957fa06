//! The simulator console end to end in real headless Chromium (Debian's
//! `/usr/bin/chromium`, driven by playwright-core from npm): the browser
//! steps are in `tests/browser/console.e2e.mjs`; this test starts
//! `epw console` (release build), runs the script against it, checks
//! what the page downloaded, and states the server's CPU cost.
//!
//! `cargo xtask test` installs Chromium (apt) and playwright-core (npm ci in
//! `console/ui`), builds the release binaries and turns on the
//! `browser` feature. New browser checks go into the script; checks of its
//! downloads go here.
#![cfg(feature = "browser")]

use epw_model::trace::CSV_HEADER;
use epw_tests::procs::{bin, root};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Instant;

/// utime + stime of a process, s (Linux /proc).
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are 14 and 15.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // SAFETY: sysconf(_SC_CLK_TCK) reads a constant.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64;
    (ticks(11) + ticks(12)) / hz
}

#[test]
fn the_console_runs_the_paper_study_in_headless_chromium() {
    let root = root();
    let pw = root.join("console/ui/node_modules/playwright-core");
    assert!(pw.exists(), "{} is missing: run `cargo xtask test` (it runs `npm ci` in console/ui)", pw.display());
    let out = root.join("target/console-e2e");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();

    let mut server = Command::new(bin("epw"))
        .args(["console", "--ui", "127.0.0.1:0", "--data-dir"])
        .arg(out.join("data"))
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start epw console");
    let mut line = String::new();
    BufReader::new(server.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let url = line.trim().strip_prefix("console: ").unwrap_or_else(|| panic!("no address from the console: {line:?}")).to_string();
    let cpu0 = cpu_s(server.id());
    let t0 = Instant::now();
    let e2e = Command::new("node")
        .arg(root.join("tests/browser/console.e2e.mjs"))
        .arg(&url)
        .arg(&out)
        .env("E2E_RUN_S", "60")
        .stderr(Stdio::inherit())
        .output()
        .expect("run node");
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_s(server.id()) - cpu0;
    let _ = server.kill();
    let _ = server.wait();
    assert!(e2e.status.success(), "the browser test failed ({}); see its output above", e2e.status);
    let stdout = String::from_utf8_lossy(&e2e.stdout);
    let findings: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or("{}")).expect("the script's findings");
    eprintln!("console e2e findings: {findings}");
    eprintln!(
        "console server CPU: {cpu:.2} s over {wall:.1} s of browser session = {:.1} % of one core (simulation at 2× real time, 1 kHz, page at 100 samples/s)",
        100.0 * cpu / wall
    );

    // The CSV the page downloaded: the simulator's columns, every row.
    let csv = std::fs::read_to_string(out.join("console-run.csv")).expect("the downloaded CSV");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(CSV_HEADER), "the simulator's columns");
    let header: Vec<&str> = CSV_HEADER.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap_or(f64::NAN)).collect()).collect();
    assert!(rows.len() > 5000, "several seconds at 1 kHz (got {} rows)", rows.len());
    let dt: Vec<f64> = rows.windows(2).map(|w| w[1][0] - w[0][0]).collect();
    assert!(dt.iter().all(|d| (d - 1e-3).abs() < 1e-6), "every control period is in the CSV");
    let (dr, dl) = (col("disturbance_r_nm"), col("disturbance_l_nm"));
    let disturbed: Vec<&Vec<f64>> = rows.iter().filter(|r| r[dr] != 0.0).collect();
    assert!((disturbed.len() as f64 - 2000.0).abs() <= 1.0, "3 N·m on R for 2 s (got {} rows)", disturbed.len());
    assert!(disturbed.iter().all(|r| r[dr] == 3.0 && r[dl] == 0.0));
    let last = rows.last().unwrap();
    assert!(last[col("z_m")] > 0.05, "the chair climbed the ramp");
    assert!(last[col("omega_r_rad_s")] > 1.0, "still driving when stopped");

    // The saved scenario holds the run's joystick move and disturbance.
    let toml = std::fs::read_to_string(out.join("console-run.toml")).expect("the saved scenario");
    let s = epw_plant::scenario::Scenario::parse(&toml).unwrap_or_else(|e| panic!("{e}\n{toml}"));
    // The arrow keys (NE, then C), the drag pad (left, then C), then N.
    assert!(s.joystick.iter().any(|j| j.label == Some("NE")), "the arrow keys' move is in the timeline");
    assert!(s.joystick.iter().any(|j| j.position.x < -0.3 && j.position.y.abs() < 0.05), "the drag pad's move is in the timeline");
    assert_eq!(s.joystick.last().map(|j| j.label), Some(Some("N")));
    assert_eq!(s.disturbances.len(), 1);
    assert_eq!(s.disturbances[0].torque_nm, 3.0);

    // The screenshot mid-run.
    let png = std::fs::read(out.join("console-mid-run.png")).expect("the screenshot");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(png.len() > 50_000, "a page with plots, not a blank one ({} bytes)", png.len());
    assert!(findings["plot_updates_per_s"].as_f64().unwrap_or(0.0) >= 10.0);
}
