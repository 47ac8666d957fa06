//! No `step` allocates: a counting global allocator watches 10,000 steps of
//! every controller, the shaper and the plant. (This file is its own test
//! binary, so the allocator counts nothing else; counts are per thread so
//! the harness's own threads do not interfere.)

use epw_model::{Ground, Params, Plant, PlantInput};
use epwd::control::{ClfConfig, ControlInput, Controller, ControllerKind, JoystickPosition, Measurement, ReferenceShaper, ShaperLimits};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(|c| c.get())
}

#[test]
fn steps_allocate_nothing() {
    let p = Params::TABLE_1;
    let mut plant = Plant::new(p, Ground::from_degrees(4.0, 0.0), 4);
    let mut shaper = ReferenceShaper::new(ShaperLimits::default(), p.wheel_radius_m, p.track_width_m);
    let mut controllers = ControllerKind::ALL.map(|k| Controller::new(k, &p, ClfConfig::default()));
    let positions = JoystickPosition::NAMES.map(|n| JoystickPosition::named(n).unwrap());
    // A first step of each, then count.
    let before = allocations();
    let mut sink = 0.0;
    for n in 0..10_000 {
        let reference = shaper.step(positions[(n / 1000) % positions.len()], 1e-3);
        let out = plant.output();
        let input = ControlInput {
            reference,
            measurement: Measurement {
                omega_rad_s: out.state.omega_rad_s,
                current_a: out.state.current_a,
                pitch_rad: out.pitch_rad,
                roll_rad: out.roll_rad,
            },
        };
        let mut u = [0.0; 2];
        for (k, c) in controllers.iter_mut().enumerate() {
            let cmd = c.step(&input, 1e-3);
            if k == 1 {
                u = cmd.voltage_v;
            }
            sink += cmd.voltage_v[0];
        }
        // A NaN input takes the rejection path, which must not allocate either.
        if n % 100 == 0 {
            let mut bad = input;
            bad.measurement.omega_rad_s[0] = f64::NAN;
            sink += controllers[2].step(&bad, 1e-3).voltage_v[0];
        }
        sink += plant.step(PlantInput { voltage_v: u, disturbance_nm: [0.5, 0.0] }, 1e-3).v_m_s;
    }
    let after = allocations();
    assert!(sink.is_finite());
    assert_eq!(after - before, 0, "steps allocated {} times", after - before);
    // The counter does count: a Vec allocates.
    let v: Vec<u8> = Vec::with_capacity(16);
    assert!(allocations() > after);
    drop(v);
}
