//! The emulator's work per period at 1 kHz and how many times real time it
//! runs free (no pacing). `cargo bench -p epw-plant --bench emulator`.
//! A scripted command node answers each period so the drives stay enabled.

use can_bus::{Bus, MemHub};
use can_proto::VoltageCommand;
use epw_model::{Ground, Params};
use epw_plant::{Emulator, PlantConfig};
use std::time::Instant;

fn main() {
    let hub = MemHub::new(4096);
    let mut plant_bus = hub.endpoint();
    let mut tester = hub.endpoint();
    let mut emu = Emulator::new(PlantConfig::default(), Params::TABLE_1, Ground::from_degrees(4.0, 0.0), None, vec![]);
    let n = 200_000usize;
    let mut work = Vec::with_capacity(n);
    let start = Instant::now();
    for k in 0..n {
        let _ = tester
            .try_send(&VoltageCommand { counter: (k & 0x0F) as u8, enable: true, release_brake: true, voltage_v: [15.0, 14.0] }.encode());
        let t0 = Instant::now();
        emu.step(&mut plant_bus);
        work.push(t0.elapsed().as_secs_f64() * 1e6);
        while tester.try_recv().ok().flatten().is_some() {}
    }
    let wall = start.elapsed().as_secs_f64();
    work.sort_by(f64::total_cmp);
    let q = |f: f64| work[((work.len() - 1) as f64 * f) as usize];
    println!("emulator work per 1 ms period ({n} periods): p50 {:.2} µs, p99 {:.2} µs, max {:.2} µs", q(0.5), q(0.99), q(1.0));
    println!(
        "free-running: {:.0} emulated s in {:.3} s wall = {:.0}× real time (including the scripted node)",
        n as f64 * 1e-3,
        wall,
        n as f64 * 1e-3 / wall
    );
}
