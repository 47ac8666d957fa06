//! The scan cycle allocates nothing after start-up: a counting global
//! allocator watches 10,000 cycles of the daemon driving the emulated chair
//! through joystick moves, garbage frames and a fault. Only allocations made
//! inside `ScanCycle::step` are counted (this binary's own thread, around
//! each call), so the emulator and the harness do not blur the figure.

use can_bus::Received;
use epw_tests::Lockstep;
use epwd::cycle::CycleConfig;
use epwd::sim::Scenario;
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
fn ten_thousand_cycles_allocate_nothing() {
    let s = Scenario::parse(
        "duration_s = 12.0\n[ground]\nslope_deg = 3.0\n[[joystick]]\nt_s = 0.5\nposition = \"N\"\n[[joystick]]\nt_s = 4.0\nposition = \"NE\"\n\
         [[joystick]]\nt_s = 6.0\nposition = \"C\"\n[[joystick]]\nt_s = 8.0\nposition = \"S\"\n",
    )
    .unwrap();
    for kind in epwd::control::ControllerKind::ALL {
        let mut ls = Lockstep::new(&s, CycleConfig { controller: kind, ..CycleConfig::default() }, epw_plant::PlantConfig::default());
        let mut in_cycle = 0u64;
        let mut driving = 0;
        for n in 0..10_000u64 {
            ls.plant.step(&mut ls.plant_bus);
            if n % 70 == 0 {
                ls.hub.broadcast(usize::MAX, Received::Frame(can_proto::Frame { id: 0x200, len: 8, data: n.to_le_bytes() }));
                ls.hub.broadcast(usize::MAX, Received::Foreign);
            }
            if n == 9000 {
                ls.timing.shutdown = true;
            }
            let before = allocations();
            let out = ls.cycle.step(&mut ls.daemon_bus, n as f64 * 1e-3, ls.timing);
            in_cycle += allocations() - before;
            assert!(out.voltage_v.iter().all(|v| v.is_finite()));
            driving += (out.state == can_proto::SupervisorState::Driving) as u32;
        }
        assert!(ls.cycle.counters().valid_feedback_r > 9000 && ls.cycle.counters().crc_errors > 100);
        assert!(driving > 5000, "{}: drove for only {driving} cycles", kind.name());
        assert_eq!(in_cycle, 0, "{}: the scan cycle allocated {in_cycle} times", kind.name());
    }
    // The counter does count.
    let before = allocations();
    let v = vec![1u8; 64];
    assert!(allocations() > before);
    drop(v);
}
