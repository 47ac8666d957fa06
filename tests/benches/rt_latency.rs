//! epwd's real-time figures on this host's kernel: the daemon's own RT loop
//! (`epwd::runner::setup_realtime` + `epwd::runner::run_loop`: SCHED_FIFO, mlockall,
//! the scan cycle every 1 ms) over the lock-free in-memory bus, with the
//! plant emulator on its own SCHED_FIFO thread (priority 70, as `epw-plant`)
//! driving the paper scenario, and `cyclictest` at the same period and
//! priority in the same run. It prints wake-up latency p50 / p99 / p99.9 /
//! max for both and their ratio.
//!
//! `cargo bench -p epw-tests --bench rt_latency` (as root, or with
//! CAP_SYS_NICE and CAP_IPC_LOCK; needs `cyclictest` from Debian's
//! `rt-tests`). `EPW_RT_BENCH_S` sets the length (default 30 s). A figure,
//! not a gate: these machines are noisy, run it several times and quote
//! medians. The guest bench's timing is virtual and never quoted as this.

use can_bus::QueueBus;
use epw_model::Ground;
use epw_tools::sim::Scenario;
use epwd::runner::{self, BUCKETS, CycleSnapshot, Histogram, RtConfig, RtShared};
use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

const PERIOD_NS: i64 = 1_000_000;
const PRIORITY: u8 = 80;

/// Percentiles of a per-µs histogram (cyclictest's `-h`).
fn quantiles(counts: &[u64], max_us: f64) -> [f64; 4] {
    let total: u64 = counts.iter().sum();
    let q = |f: f64| {
        let rank = ((f * total as f64).ceil() as u64).clamp(1, total.max(1));
        let mut seen = 0;
        for (us, &c) in counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return (us as f64).min(max_us);
            }
        }
        max_us
    };
    [q(0.5), q(0.99), q(0.999), max_us]
}

fn main() {
    let secs: u64 = std::env::var("EPW_RT_BENCH_S").ok().and_then(|s| s.parse().ok()).unwrap_or(30);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let s = Scenario::load(&root.join("config/scenarios/paper-4deg.toml")).expect("the paper scenario");
    let cfg = epwd::service::config::DaemonConfig::default();

    // cyclictest first, for the same span.
    let cyclictest = Command::new("cyclictest")
        .args(["-q", "-m", "-p", &PRIORITY.to_string(), "-i", "1000", "-t", "1", "-h", "2000", "-l"])
        .arg((secs * 1000).to_string())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn();
    let cyclictest = match cyclictest {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rt_latency: cannot run cyclictest ({e}): apt-get install rt-tests");
            std::process::exit(2);
        }
    };

    // The emulator on its own FIFO thread, paced at the period.
    let (daemon_bus, plant_bus) = QueueBus::pair(8192);
    let stop = Arc::new(AtomicBool::new(false));
    let plant_stop = stop.clone();
    let (params, base) = (s.params, s.base.clone());
    let plant = std::thread::Builder::new()
        .name("rt-bench-plant".into())
        .spawn(move || {
            let report = runner::setup_realtime(&RtConfig { priority: 70, cpu: -1, lock_memory: false, require_realtime: false });
            let mut emu = epw_plant::Emulator::new(epw_plant::PlantConfig::default(), params, Ground::FLAT, Some(base), Vec::new());
            let mut bus = plant_bus;
            let mut deadline = runner::monotonic_ns() + PERIOD_NS;
            while !plant_stop.load(Ordering::Acquire) {
                runner::sleep_until_ns(deadline);
                emu.step(&mut bus);
                deadline += PERIOD_NS;
            }
            report
        })
        .expect("the emulator thread");

    // epwd's RT loop, exactly as the daemon runs it.
    let shared = RtShared::new(1024);
    let (snap_in, mut snap_out) = triple_buffer::triple_buffer(&CycleSnapshot::default());
    let shared_rt = shared.clone();
    let c = cfg.clone();
    let cycle_thread = std::thread::Builder::new()
        .name("epwd-cycle".into())
        .stack_size(1 << 20)
        .spawn(move || {
            let report = runner::setup_realtime(&RtConfig { priority: PRIORITY, cpu: -1, lock_memory: true, require_realtime: false });
            let mut cycle = c.scan_cycle();
            let mut bus = daemon_bus;
            let mut snap_in = snap_in;
            runner::run_loop(&mut cycle, &mut bus, &shared_rt, &mut snap_in, PERIOD_NS);
            report
        })
        .expect("the cycle thread");

    std::thread::sleep(Duration::from_secs(secs));
    let snap: CycleSnapshot = *snap_out.read();
    shared.shutdown.store(true, Ordering::Release);
    let cycle_report = cycle_thread.join().expect("the cycle thread ended");
    stop.store(true, Ordering::Release);
    let plant_report = plant.join().expect("the emulator thread ended");
    let out = cyclictest.wait_with_output().expect("cyclictest ended");

    for (who, r) in [("epwd cycle", &cycle_report), ("emulator", &plant_report)] {
        for refused in &r.refused {
            eprintln!("rt_latency: {who}: {refused}");
        }
    }
    if !cycle_report.fifo {
        eprintln!("rt_latency: SCHED_FIFO was refused: run as root (or with CAP_SYS_NICE); the figures would not be real-time ones");
        std::process::exit(2);
    }

    // cyclictest's histogram: lines "NNNNNN CCCCCC", then "# Max Latencies: M".
    let text = String::from_utf8_lossy(&out.stdout);
    let mut counts = vec![0u64; 2001];
    let mut ct_max = f64::NAN;
    let mut overflows = 0u64;
    for l in text.lines() {
        if let Some(v) = l.strip_prefix("# Max Latencies:") {
            ct_max = v.split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
        } else if let Some(v) = l.strip_prefix("# Histogram Overflows:") {
            overflows = v.split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(0);
        } else if !l.starts_with('#') {
            let f: Vec<u64> = l.split_whitespace().filter_map(|x| x.parse().ok()).collect();
            if f.len() == 2 && (f[0] as usize) < counts.len() {
                counts[f[0] as usize] += f[1];
            }
        }
    }
    if ct_max.is_nan() || counts.iter().sum::<u64>() == 0 {
        eprintln!("rt_latency: cyclictest gave no histogram ({}):\n{text}", String::from_utf8_lossy(&out.stderr));
        std::process::exit(2);
    }
    let ct = quantiles(&counts, ct_max);
    let l: &Histogram = &snap.latency;
    let ep = [l.quantile_us(0.5), l.quantile_us(0.99), l.quantile_us(0.999), l.max_us];
    debug_assert_eq!(l.counts.len(), BUCKETS);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    let preempt = std::fs::read_to_string("/sys/kernel/debug/sched/preempt").unwrap_or_default();
    println!(
        "wake-up latency at 1 kHz, SCHED_FIFO {PRIORITY}, memory locked, {secs} s, kernel {} {}(this host; not the guest):",
        kernel.trim(),
        if preempt.trim().is_empty() { String::new() } else { format!("preempt {} ", preempt.trim()) }
    );
    println!("                        p50      p99    p99.9      max   (µs)");
    println!(
        "  epwd RT loop     {:>8.0} {:>8.0} {:>8.0} {:>8.1}   {} cycles, {} overruns, state {} (fault {}), emulator and paper timeline on its own FIFO 70 thread",
        ep[0],
        ep[1],
        ep[2],
        ep[3],
        l.total,
        snap.overruns,
        snap.state.name(),
        snap.fault.name()
    );
    println!(
        "  cyclictest       {:>8.0} {:>8.0} {:>8.0} {:>8.1}   {} loops, {overflows} beyond 2 ms",
        ct[0],
        ct[1],
        ct[2],
        ct[3],
        counts.iter().sum::<u64>()
    );
    let ratio = |a: f64, b: f64| if b > 0.0 { format!("{:.2}", a / b) } else { "-".into() };
    println!(
        "  ratio epwd/cyclictest: p50 {}, p99 {}, p99.9 {}, max {}",
        ratio(ep[0], ct[0]),
        ratio(ep[1], ct[1]),
        ratio(ep[2], ct[2]),
        ratio(ep[3], ct[3])
    );
    println!(
        "  scan-cycle work: p50 {:.0} µs, p99 {:.0} µs, max {:.1} µs",
        snap.exec.quantile_us(0.5),
        snap.exec.quantile_us(0.99),
        snap.exec.max_us
    );
}
