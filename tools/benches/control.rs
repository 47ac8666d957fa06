//! Speed of the pure steps and of the whole lockstep simulation.
//!
//! `cargo bench -p epw-tools --bench control`. Targets: one controller step
//! under 200 ns; the 40 s paper scenario through the whole lockstep (scan
//! cycle + emulator + codecs) at 1000x real time or better: 40 ms per
//! controller on one core; output writing measured apart.

use criterion::{Criterion, criterion_group, criterion_main};
use epw_control::{
    ClfConfig, ControlInput, Controller, ControllerKind, JoystickPosition, Measurement, ReferenceShaper, ShaperLimits, WheelReference,
};
use epw_model::{Ground, Params, Plant, PlantInput};
use epw_tools::sim::{self, Scenario};
use std::hint::black_box;
use std::path::PathBuf;

fn scenario() -> Scenario {
    Scenario::load(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/paper-4deg.toml")).unwrap()
}

fn steps(c: &mut Criterion) {
    let p = Params::TABLE_1;
    let input = ControlInput {
        reference: WheelReference { omega_rad_s: [2.5, 2.1], domega_rad_s2: [0.3, -0.2] },
        measurement: Measurement { omega_rad_s: [2.45, 2.12], current_a: [4.1, 3.9], pitch_rad: 0.06, roll_rad: 0.01 },
        supply_v: None,
    };
    for kind in ControllerKind::ALL {
        let mut ctl = Controller::new(kind, &p, ClfConfig::default());
        c.bench_function(&format!("controller_step/{}", kind.name()), |b| b.iter(|| ctl.step(black_box(&input), black_box(1e-3))));
    }
    let mut shaper = ReferenceShaper::new(ShaperLimits::default(), 0.2, 0.4);
    let mut n = 0u32;
    c.bench_function("shaper_step", |b| {
        b.iter(|| {
            n = n.wrapping_add(1);
            let stick = if n & 1024 == 0 { JoystickPosition { x: 0.3, y: 1.0 } } else { JoystickPosition::CENTRE };
            shaper.step(black_box(stick), 1e-3)
        })
    });
    let mut plant = Plant::new(p, Ground::from_degrees(4.0, 0.0), 4);
    c.bench_function("plant_step/1ms_4_substeps", |b| {
        b.iter(|| plant.step(black_box(PlantInput { voltage_v: [12.0, 11.0], disturbance_nm: [0.0; 2] }), 1e-3))
    });
}

fn whole_runs(c: &mut Criterion) {
    let s = scenario();
    let mut g = c.benchmark_group("paper_4deg_40s");
    g.sample_size(20);
    // The whole lockstep: the scan cycle (supervisor, estimator, E2E,
    // codecs) against the emulator over the in-memory bus, rows kept.
    g.bench_function("simulate_all_three_controllers", |b| b.iter(|| ControllerKind::ALL.map(|k| sim::run(black_box(&s), k).rows.len())));
    // One controller streamed (what a sweep case costs: no rows kept).
    for kind in ControllerKind::ALL {
        g.bench_function(format!("lockstep_streamed/{}", kind.name()), |b| {
            b.iter(|| {
                let mut ls =
                    sim::Lockstep::with_setup(&s, sim::DaemonSetup::for_scenario(&s, kind), epw_plant::PlantConfig::default()).unwrap();
                let mut x = 0.0;
                for _ in 0..40_000 {
                    x += ls.step().plant.v_m_s;
                }
                x
            })
        });
    }
    let runs: Vec<_> = ControllerKind::ALL.iter().map(|&k| sim::run(&s, k)).collect();
    g.bench_function("summaries", |b| b.iter(|| runs.iter().map(|r| sim::summarize(&s, r).rms_error_rad_s).sum::<f64>()));
    g.sample_size(10);
    g.bench_function("write_csv_three_traces", |b| {
        b.iter(|| {
            let mut total = 0;
            for r in &runs {
                let mut buf = Vec::with_capacity(8 << 20);
                sim::output::write_csv(&mut buf, &r.rows).unwrap();
                total += buf.len();
            }
            total
        })
    });
    g.finish();
}

criterion_group!(benches, steps, whole_runs);
criterion_main!(benches);
