//! The main job behind `cargo xtask demo`: the paper scenario closed loop
//! over vcan, two processes and candump.
//!
//! - `vcan-demo run OUT`: where vcan0 exists (natively or in the guest),
//!   runs `epw-plant` with `config/scenarios/paper-4deg.toml` and `epwd`
//!   (the CLF with observer, the scenario's chair and shaping), candump
//!   recording, and copies the bus log and both traces into OUT;
//! - `vcan-demo report OUT`: reads them, compares with the lockstep
//!   simulation of the same scenario, prints the summary table and writes
//!   `summary.json` and the figures into OUT;
//! - `vcan-demo compare A B`: how far two recorded runs differ (the guest
//!   bench's determinism figure): the emulator's rows period by period on
//!   the scenario's clock, and epwd's trace aligned to it. A and B are run
//!   folders (`out/demo`, or `target/vcan-runs/epw-run-paper` after the vcan
//!   tests).

use epw_control::ControllerKind;
use epw_tests::procs::{RunOptions, VcanRun, root};
use epw_tests::wire;
use epw_tools::sim::{self, Scenario, SimRun};
use std::path::{Path, PathBuf};
use std::time::Duration;

fn scenario() -> (PathBuf, Scenario) {
    let p = root().join("config/scenarios/paper-4deg.toml");
    let s = Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
    (p, s)
}

fn run(out: &Path) {
    let (path, s) = scenario();
    std::fs::create_dir_all(out).unwrap();
    eprintln!("vcan-demo: epw-plant + epwd on vcan0, {} for {} s", path.display(), s.duration_s);
    let extra = wire::daemon_toml_for(&s, ControllerKind::ClfObserver);
    let mut r = VcanRun::start("demo", RunOptions { scenario: Some(path), daemon_extra_toml: extra, ..RunOptions::default() });
    let code = r.wait_plant(Duration::from_secs(s.duration_s as u64 + 120));
    let log = r.stop();
    for (from, to) in [
        (log, "candump.log"),
        (r.dir.join("plant.csv"), "plant.csv"),
        (r.dir.join("epwd.csv"), "epwd.csv"),
        (r.dir.join("epwd.err"), "epwd.log"),
        (r.dir.join("plant.json"), "plant.json"),
    ] {
        std::fs::copy(&from, out.join(to)).unwrap_or_else(|e| panic!("{}: {e}", from.display()));
    }
    assert_eq!(code, Some(0), "epw-plant did not finish the scenario; see {}", out.join("epwd.log").display());
    eprintln!("vcan-demo: run recorded in {}", out.display());
}

fn report(out: &Path) {
    let (_, s) = scenario();
    let log = wire::read_log(&out.join("candump.log"));
    let plant = wire::read_plant_trace(&out.join("plant.csv"));
    let daemon = wire::read_daemon_trace(&out.join("epwd.csv"));
    let (t_daemon, t_plant) = wire::origins(&log);
    let vcan_rows = wire::merged_rows(&plant, &daemon, t_daemon - t_plant);
    let kind = ControllerKind::ClfObserver;
    let sims: Vec<SimRun> = ControllerKind::ALL.iter().map(|&k| sim::run(&s, k)).collect();
    // The reference path (ideal kinematics of the reference) is the
    // scenario's; the emulator does not know it, the lockstep run does.
    let vcan_rows: Vec<_> = vcan_rows
        .into_iter()
        .zip(&sims[2].rows)
        .map(|(r, l)| epw_model::trace::Row { ref_pos_m: l.ref_pos_m, ref_heading_rad: l.ref_heading_rad, ..r })
        .collect();
    let over_vcan = SimRun { kind, dt_s: 1e-3, rows: vcan_rows, status: Vec::new(), rejected_steps: 0 };
    let mut summary_vcan = sim::summarize(&s, &over_vcan);
    summary_vcan.controller = "vcan:clf-observer";
    let mut summaries: Vec<_> = sims.iter().map(|r| sim::summarize(&s, r)).collect();
    summaries.push(summary_vcan.clone());
    let mut decoder = can_proto::pretty::Decoder::new();
    for (n, l) in std::fs::read_to_string(out.join("candump.log")).unwrap().lines().enumerate() {
        let _ = decoder.feed(n as u64 + 1, l);
    }
    let st = decoder.stats;
    let ramp = epw_model::geometry::recovered_slope_rad(wire::truth_points(&log).into_iter()).map(f64::to_degrees);
    let gap =
        over_vcan.rows.iter().zip(&sims[2].rows).map(|(a, b)| (a.pos_m[0] - b.pos_m[0]).hypot(a.pos_m[1] - b.pos_m[1])).fold(0.0, f64::max);
    let lat: Vec<f64> = daemon.iter().map(|d| d.latency_us).collect();
    let mut sorted = lat.clone();
    sorted.sort_by(f64::total_cmp);
    let q = |f: f64| sorted.get(((sorted.len().max(1) - 1) as f64 * f) as usize).copied().unwrap_or(f64::NAN);
    println!("paper-4deg closed loop over vcan ({} s; epw-plant and epwd as two processes, candump recording)", s.duration_s);
    println!("lockstep simulation of the same scenario for the three controllers, then the run over the bus:");
    print!("{}", sim::output::table(&summaries));
    println!("ramp angle from PlantTruth frames: {}", ramp.map(|r| format!("{r:.3}°")).unwrap_or("-".into()));
    println!("max xy distance between the vcan run and the lockstep clf-observer run: {gap:.3} m");
    println!(
        "bus: {} frames, {} valid; CRC errors {}, counter repeats {}, lost {}, jumps {}, out of range {}",
        st.frames,
        st.valid,
        st.protection.crc_errors,
        st.protection.counter_repeated,
        st.protection.counter_lost,
        st.protection.counter_jumps,
        st.protection.out_of_range
    );
    println!(
        "epwd wake-up latency over the run: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs (timing inside a TCG guest is emulated)",
        q(0.5),
        q(0.99),
        q(1.0)
    );
    let json = serde_json::json!({
        "scenario": s.name,
        "duration_s": s.duration_s,
        "ramp_angle_from_plant_truth_deg": ramp,
        "max_xy_gap_to_lockstep_m": gap,
        "bus": {"frames": st.frames, "valid": st.valid, "crc_errors": st.protection.crc_errors, "counter_repeated": st.protection.counter_repeated,
                "counter_lost": st.protection.counter_lost, "counter_jumps": st.protection.counter_jumps, "out_of_range": st.protection.out_of_range},
        "epwd_wakeup_latency_us": {"p50": q(0.5), "p99": q(0.99), "max": q(1.0)},
        "controllers": summaries,
        "provenance": epwd::provenance::block(&[("scenario", &epwd::provenance::sha256_file(&scenario().0).unwrap())]),
    });
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&json).unwrap()).unwrap();
    // Figures: the lockstep open-loop and CLF beside the run over vcan
    // (drawn as "clf-observer").
    let over_vcan_rows_for_csv = over_vcan.rows.clone();
    let figs = sim::plots::write_all(&s, &[sims[0].clone(), sims[1].clone(), over_vcan], out).unwrap();
    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("vcan-clf-observer.csv")).unwrap());
    sim::output::write_csv(&mut csv, &over_vcan_rows_for_csv).unwrap();
    println!(
        "files in {}: candump.log, plant.csv, epwd.csv, vcan-clf-observer.csv, summary.json, {}",
        out.display(),
        figs.iter().map(|f| f.file_name().unwrap().to_string_lossy().to_string()).collect::<Vec<_>>().join(", ")
    );
    println!("(in the figures, \"clf-observer\" is the run over vcan; open-loop and clf are the lockstep simulation)");
}

/// A run folder's candump log (`candump.log` from `run`, `bus.log` from the
/// vcan tests).
fn bus_log(dir: &Path) -> PathBuf {
    let demo = dir.join("candump.log");
    if demo.exists() { demo } else { dir.join("bus.log") }
}

fn compare(a: &Path, b: &Path) {
    let load = |d: &Path| {
        let log = wire::read_log(&bus_log(d));
        let (t_daemon, t_plant) = wire::origins(&log);
        let plant = wire::read_plant_trace(&d.join("plant.csv"));
        let daemon = wire::daemon_rows(&wire::read_daemon_trace(&d.join("epwd.csv")), t_daemon - t_plant);
        (plant, daemon, t_plant - t_daemon)
    };
    let (pa, da, lead_a) = load(a);
    let (pb, db, lead_b) = load(b);
    let max = |it: &mut dyn Iterator<Item = f64>| it.fold(0.0f64, f64::max);
    let n = pa.len().min(pb.len());
    let identical = pa[..n].iter().zip(&pb[..n]).all(|(x, y)| x == y) && pa.len() == pb.len();
    println!(
        "emulator rows: {} and {} rows, {n} compared period by period{}",
        pa.len(),
        pb.len(),
        if identical { ", identical" } else { "" }
    );
    let pairs = || pa[..n].iter().zip(&pb[..n]);
    println!(
        "  true wheel speed |Δω| max {:.3e} rad/s; applied voltage |ΔV| max {:.3e} V; current |Δi| max {:.3e} A; position |Δxy| max {:.3e} m",
        max(&mut pairs().map(|(x, y)| (x.omega_rad_s[0] - y.omega_rad_s[0]).abs().max((x.omega_rad_s[1] - y.omega_rad_s[1]).abs()))),
        max(&mut pairs().map(|(x, y)| (x.voltage_v[0] - y.voltage_v[0]).abs().max((x.voltage_v[1] - y.voltage_v[1]).abs()))),
        max(&mut pairs().map(|(x, y)| (x.current_a[0] - y.current_a[0]).abs().max((x.current_a[1] - y.current_a[1]).abs()))),
        max(&mut pairs().map(|(x, y)| (x.pos_m[0] - y.pos_m[0]).hypot(x.pos_m[1] - y.pos_m[1]))),
    );
    // epwd's cycles, on the scenario's clock: each of A's cycles against B's
    // nearest one in time (their phases against the emulator's periods may
    // differ by less than a period).
    let mut j = 0;
    let (mut dw, mut dv, mut dt) = (0.0f64, 0.0f64, 0.0f64);
    let mut count = 0;
    for x in da.iter().filter(|r| (0.0..=40.0).contains(&r.t_s)) {
        while j + 1 < db.len() && (db[j + 1].t_s - x.t_s).abs() <= (db[j].t_s - x.t_s).abs() {
            j += 1;
        }
        let y = &db[j];
        dt = dt.max((x.t_s - y.t_s).abs());
        dw = dw.max((x.omega_rad_s[0] - y.omega_rad_s[0]).abs()).max((x.omega_rad_s[1] - y.omega_rad_s[1]).abs());
        dv = dv.max((x.voltage_v[0] - y.voltage_v[0]).abs()).max((x.voltage_v[1] - y.voltage_v[1]).abs());
        count += 1;
    }
    println!(
        "epwd traces: {count} cycles compared; epwd started {:.6} s and {:.6} s before the emulator; cycle times differ by up to {:.1} µs",
        lead_a,
        lead_b,
        dt * 1e6
    );
    println!("  speed estimate |Δω| max {dw:.3e} rad/s; commanded voltage |ΔV| max {dv:.3e} V");
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    match (args.get(1).map(String::as_str), args.get(2)) {
        (Some("run"), Some(out)) => run(Path::new(out)),
        (Some("report"), Some(out)) => report(Path::new(out)),
        (Some("compare"), Some(a)) if args.len() == 4 => compare(Path::new(a), Path::new(&args[3])),
        _ => {
            eprintln!("usage: vcan-demo run OUT | report OUT | compare RUN_A RUN_B");
            std::process::exit(2);
        }
    }
}
