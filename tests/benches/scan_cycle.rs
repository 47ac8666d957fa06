//! The scan cycle's own work per cycle, and wake-up latency at 1 kHz on this
//! machine beside a plain `clock_nanosleep` loop measured in the same run.
//!
//! `cargo bench -p epw-tests --bench scan_cycle`. Part 1 runs the daemon's
//! cycle in lockstep with the plant emulator over the in-memory bus, driving
//! the paper scenario, and times only `ScanCycle::step`. Part 2 paces a loop
//! at 1 kHz for 5 s, first empty, then with the emulator and the cycle.
//! Figures, not gates: run it several times and quote medians.

use epw_cycle::cycle::CycleConfig;
use epw_tests::Lockstep;
use epw_tools::sim::Scenario;
use epwd::runner::{Histogram, monotonic_ns, sleep_until_ns};
use std::path::PathBuf;

fn main() {
    let s = Scenario::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/paper-4deg.toml")).unwrap();
    let mut ls = Lockstep::new(&s, CycleConfig::default(), epw_plant::PlantConfig::default());
    let n = 40_000;
    let mut exec = Vec::with_capacity(n);
    let mut driving = 0;
    for k in 0..n {
        ls.plant.step(&mut ls.plant_bus);
        let t0 = monotonic_ns();
        let out = ls.cycle.step(&mut ls.daemon_bus, k as f64 * 1e-3, ls.timing);
        exec.push((monotonic_ns() - t0) as f64 * 1e-3);
        driving += (out.state == can_proto::SupervisorState::Driving) as usize;
    }
    exec.sort_by(f64::total_cmp);
    let q = |f: f64| exec[((exec.len() - 1) as f64 * f) as usize];
    println!(
        "scan cycle work, paper scenario in lockstep ({n} cycles, {driving} driving, clf-observer): p50 {:.2} µs, p99 {:.2} µs, max {:.1} µs",
        q(0.5),
        q(0.99),
        q(1.0)
    );

    let period = 1_000_000i64;
    let mut paced = |with_cycle: bool| {
        let mut lat = Histogram::default();
        let mut ex = Histogram::default();
        let mut deadline = monotonic_ns() + period;
        for _ in 0..5000 {
            sleep_until_ns(deadline);
            let wake = monotonic_ns();
            lat.record((wake - deadline) as f64 * 1e-3);
            if with_cycle {
                ls.plant.step(&mut ls.plant_bus);
                let t = ls.t_s;
                ls.cycle.step(&mut ls.daemon_bus, t, ls.timing);
                ls.t_s += 1e-3;
            }
            ex.record((monotonic_ns() - wake) as f64 * 1e-3);
            deadline += period;
        }
        (lat.summary(), ex.summary())
    };
    let (l0, _) = paced(false);
    let (l1, e1) = paced(true);
    println!(
        "plain clock_nanosleep loop at 1 kHz: wake-up latency p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        l0.p50_us, l0.p99_us, l0.max_us
    );
    println!(
        "emulator + scan cycle at 1 kHz:      wake-up latency p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; work p50 ≤{:.0} µs, p99 ≤{:.0} µs, max {:.1} µs",
        l1.p50_us, l1.p99_us, l1.max_us, e1.p50_us, e1.p99_us, e1.max_us
    );
    println!("(normal scheduler, no SCHED_FIFO: this machine's figures, not a real-time guarantee; histogram buckets are 1 µs)");
}
