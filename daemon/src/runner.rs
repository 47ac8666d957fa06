//! The real-time side: the scan cycle paced on absolute deadlines
//! (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, so lateness never
//! accumulates into drift), its timing histograms, the real-time set-up
//! (SCHED_FIFO, mlockall, pre-faulted stack, CPU affinity), and the
//! lock-free structures it shares with the service threads: a triple buffer
//! for snapshots out, a bounded queue for events out, atomics and a bounded
//! queue for requests in. Nothing here allocates, locks or formats once the
//! loop runs.

use can_bus::Bus;
use can_proto::{BatteryLevel, FaultCode, InhibitFlags, SupervisorState};
use crossbeam_queue::ArrayQueue;
use epw_cycle::cycle::{Counters, CycleOutput, CycleSetup, ScanCycle, TimingInput};
use epw_cycle::supervisor::{Action, Transition};
use epw_rt::Pacer;
use epw_rt::pacer::Wake;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

pub use epw_rt::pacer::{BUCKETS, Histogram, HistogramSummary};

/// What the loop publishes for the rest of the daemon (every 10 ms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleSnapshot {
    /// Seconds since the loop started.
    pub t_s: f64,
    /// Supervisor state.
    pub state: SupervisorState,
    /// Active or latched fault.
    pub fault: FaultCode,
    /// How often each fault code was raised.
    pub fault_counts: [u32; epw_cycle::supervisor::FAULT_CODES],
    /// Frame and error counters.
    pub counters: Counters,
    /// The E2E error bucket's level.
    pub e2e_bucket: f64,
    /// Wake-up latency against the deadline.
    pub latency: Histogram,
    /// Execution time of the cycle's work.
    pub exec: Histogram,
    /// Overruns since start.
    pub overruns: u64,
    /// Consecutive overruns now.
    pub overrun_streak: u32,
    /// The last voltage command `[R, L]`, V, and Enable.
    pub voltage_v: [f64; 2],
    /// Enable sent.
    pub enable: bool,
    /// Measured wheel speeds, rad/s.
    pub omega_rad_s: [f64; 2],
    /// References, rad/s.
    pub reference_rad_s: [f64; 2],
    /// Events dropped because the event queue was full.
    pub events_dropped: u64,
    /// Parameters waiting for standstill to be applied.
    pub reload_pending: bool,
    /// The active drive profile's position in the list.
    pub profile: usize,
    /// The battery's level.
    pub battery_level: BatteryLevel,
    /// The lower drive's measured battery voltage, V (NaN: none fresh).
    pub battery_v: f64,
    /// The filtered open-circuit estimate, which the level is judged on, V.
    pub battery_filtered_v: f64,
    /// The open-circuit voltage estimated, V (NaN: unknown).
    pub battery_ocv_v: f64,
    /// The internal resistance estimated, Ω (NaN: unknown).
    pub battery_resistance_ohm: f64,
    /// The speed fraction the battery allows.
    pub speed_fraction: f64,
    /// What inhibits driving.
    pub inhibit: InhibitFlags,
    /// The capability envelope at the measured slope.
    pub envelope: epw_cycle::cycle::EnvelopeStatus,
    /// The windings' estimated temperatures `[R, L]`, °C.
    pub winding_temp_c: [f64; 2],
    /// Each wheel's current limit for its winding's warmth, A (infinite:
    /// none).
    pub current_limit_a: [f64; 2],
    /// The seat, where `[seating] enabled`.
    pub seat: Option<epw_cycle::cycle::SeatReport>,
    /// The CiA 402 drives, where `[drives] protocol = "cia402"`.
    pub drives: Option<DrivesReport>,
}

/// The CiA 402 drives as the master sees them (the status socket, and the
/// black box's record of a DriveFault).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrivesReport {
    /// Node ids `[R, L]`.
    pub nodes: [u8; 2],
    /// Each drive's 402 state, from its last statusword.
    pub state402: [Option<can_proto::canopen::State402>; 2],
    /// Each drive's NMT state, from its last heartbeat.
    pub nmt: [Option<can_proto::NmtState>; 2],
    /// The fault latched now, with the drive's index `[R, L]`.
    pub fault: Option<(usize, epw_cycle::cia402::DriveFault)>,
    /// The fault latched last, kept after its reset.
    pub last_fault: Option<(usize, epw_cycle::cia402::DriveFault)>,
    /// Frames from each drive the master could not take.
    pub rejected: [u32; 2],
}

impl DrivesReport {
    /// The master's view now.
    pub fn of(m: &epw_cycle::cia402::Cia402Master) -> DrivesReport {
        DrivesReport {
            nodes: m.config().nodes,
            state402: [m.links[0].state(), m.links[1].state()],
            nmt: [m.links[0].nmt, m.links[1].nmt],
            fault: m.fault(),
            last_fault: m.last_fault(),
            rejected: [m.links[0].rejected, m.links[1].rejected],
        }
    }
}

impl Default for CycleSnapshot {
    fn default() -> Self {
        CycleSnapshot {
            t_s: 0.0,
            state: SupervisorState::Init,
            fault: FaultCode::None,
            fault_counts: [0; epw_cycle::supervisor::FAULT_CODES],
            counters: Counters::default(),
            e2e_bucket: 0.0,
            latency: Histogram::default(),
            exec: Histogram::default(),
            overruns: 0,
            overrun_streak: 0,
            voltage_v: [0.0; 2],
            enable: false,
            omega_rad_s: [0.0; 2],
            reference_rad_s: [0.0; 2],
            events_dropped: 0,
            reload_pending: false,
            profile: 0,
            battery_level: BatteryLevel::Unknown,
            battery_v: f64::NAN,
            battery_filtered_v: f64::NAN,
            battery_ocv_v: f64::NAN,
            battery_resistance_ohm: f64::NAN,
            speed_fraction: 1.0,
            inhibit: InhibitFlags::default(),
            envelope: epw_cycle::cycle::EnvelopeStatus::default(),
            winding_temp_c: [f64::NAN; 2],
            current_limit_a: [f64::INFINITY; 2],
            seat: None,
            drives: None,
        }
    }
}

/// An event from the loop, for the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// The supervisor changed state.
    Transition {
        /// When, s since start.
        t_s: f64,
        /// What.
        transition: Transition,
    },
    /// A cycle overran its period.
    Overrun {
        /// When, s since start.
        t_s: f64,
        /// How long the cycle's work took, µs.
        exec_us: f64,
    },
    /// Reloaded parameters were applied at standstill.
    ReloadApplied {
        /// When, s since start.
        t_s: f64,
        /// The reload's [`Reload::generation`] (any older one pending was
        /// replaced by it).
        generation: u64,
    },
}

/// Parameters that may change at standstill (SIGHUP).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reload {
    /// What the cycle is to be set up from (what is safe to change at
    /// standstill: [`ScanCycle::apply_at_standstill`]).
    pub setup: CycleSetup,
    /// The reload's number, counted by the service from 1.
    pub generation: u64,
}

/// One cycle as the daemon saw it (for `epwd run --trace`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleTrace {
    /// Seconds since the loop started.
    pub t_s: f64,
    /// Supervisor state code.
    pub state: u8,
    /// Enable sent.
    pub enable: bool,
    /// Voltage commanded `[R, L]`, V.
    pub voltage_v: [f64; 2],
    /// Wheel-speed reference `[R, L]`, rad/s.
    pub yref_rad_s: [f64; 2],
    /// Estimated wheel speed `[R, L]`, rad/s.
    pub omega_rad_s: [f64; 2],
    /// Measured current `[R, L]`, A.
    pub current_a: [f64; 2],
    /// Wake-up latency of this cycle, µs.
    pub latency_us: f64,
}

/// The trace's CSV header.
pub const CYCLE_TRACE_HEADER: &str =
    "t_s,state,enable,voltage_r_v,voltage_l_v,yref_r_rad_s,yref_l_rad_s,omega_r_rad_s,omega_l_rad_s,current_r_a,current_l_a,latency_us";

impl CycleTrace {
    /// Writes one CSV line (columns of [`CYCLE_TRACE_HEADER`]).
    pub fn write_csv(&self, w: &mut impl std::io::Write) -> std::io::Result<()> {
        writeln!(
            w,
            "{:.6},{},{},{:.4},{:.4},{:.6},{:.6},{:.6},{:.6},{:.4},{:.4},{:.1}",
            self.t_s,
            self.state,
            self.enable as u8,
            self.voltage_v[0],
            self.voltage_v[1],
            self.yref_rad_s[0],
            self.yref_rad_s[1],
            self.omega_rad_s[0],
            self.omega_rad_s[1],
            self.current_a[0],
            self.current_a[1],
            self.latency_us
        )
    }

    /// Reads one CSV line written by [`CycleTrace::write_csv`].
    pub fn parse_csv(line: &str) -> Option<CycleTrace> {
        let mut v = [0.0f64; 12];
        let mut n = 0;
        for (slot, field) in v.iter_mut().zip(line.split(',')) {
            *slot = field.trim().parse().ok()?;
            n += 1;
        }
        (n == 12 && line.split(',').count() == 12).then(|| CycleTrace {
            t_s: v[0],
            state: v[1] as u8,
            enable: v[2] != 0.0,
            voltage_v: [v[3], v[4]],
            yref_rad_s: [v[5], v[6]],
            omega_rad_s: [v[7], v[8]],
            current_a: [v[9], v[10]],
            latency_us: v[11],
        })
    }
}

/// What the loop and the service threads share. Lock-free throughout.
pub struct RtShared {
    /// Set by the service: bring the chair to a controlled stop and exit.
    pub shutdown: AtomicBool,
    /// Set by the service: a reset request (cleared by the loop).
    pub reset: AtomicBool,
    /// Cycles completed (the watchdog's proof of life).
    pub cycles: AtomicU64,
    /// Current consecutive overruns.
    pub overrun_streak: AtomicU64,
    /// Set by the loop when it has ended.
    pub exited: AtomicBool,
    /// Set when the cycle thread panicked (before `exited`).
    pub panicked: AtomicBool,
    /// Events out.
    pub events: ArrayQueue<Event>,
    /// Reloads in.
    pub reloads: ArrayQueue<Reload>,
    /// The generation of the last reload applied (0: none), so the service
    /// knows it even when the event queue was full.
    pub reload_applied: AtomicU64,
    /// Per-cycle trace out, when asked for.
    pub trace: Option<ArrayQueue<CycleTrace>>,
    /// The last cycles, always (the oldest replaced when full): what the
    /// black-box fault log keeps before a fault.
    pub recent: ArrayQueue<CycleTrace>,
    /// Trace rows dropped because the writer fell behind.
    pub trace_dropped: AtomicU64,
    /// A drive profile asked for by the status socket: its number + 1 (0:
    /// none); taken by the loop, which applies it at standstill or refuses.
    pub profile_request: AtomicU64,
    /// The active profile's number, published every cycle.
    pub profile_active: AtomicU64,
    /// Profile requests refused (not at standstill), published every cycle.
    pub profile_refused: AtomicU64,
    /// Control asked for by the status socket: 1 the user, 2 the
    /// attendant (0: none); taken by the loop.
    pub control_request: AtomicU64,
    /// The attendant's joystick drives, published every cycle.
    pub attendant_control: AtomicBool,
    /// Control requests refused, published every cycle.
    pub control_refused: AtomicU64,
}

impl RtShared {
    /// Shared state with room for `events` events.
    pub fn new(events: usize) -> Arc<RtShared> {
        RtShared::with_trace(events, 0)
    }

    /// Shared state with a per-cycle trace queue of `trace` rows (0: none).
    pub fn with_trace(events: usize, trace: usize) -> Arc<RtShared> {
        Arc::new(RtShared {
            shutdown: AtomicBool::new(false),
            reset: AtomicBool::new(false),
            cycles: AtomicU64::new(0),
            overrun_streak: AtomicU64::new(0),
            exited: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
            events: ArrayQueue::new(events),
            reloads: ArrayQueue::new(4),
            reload_applied: AtomicU64::new(0),
            trace: (trace > 0).then(|| ArrayQueue::new(trace)),
            recent: ArrayQueue::new(256),
            trace_dropped: AtomicU64::new(0),
            profile_request: AtomicU64::new(0),
            profile_active: AtomicU64::new(0),
            profile_refused: AtomicU64::new(0),
            control_request: AtomicU64::new(0),
            attendant_control: AtomicBool::new(false),
            control_refused: AtomicU64::new(0),
        })
    }
}

pub use epw_rt::{RtConfig, RtReport, monotonic_ns, setup_realtime, sleep_until_ns};

/// The name of the scan-cycle thread (the panic hook knows it by it).
pub const CYCLE_THREAD_NAME: &str = "epwd-cycle";

static CYCLE_PANIC_BACKTRACE: std::sync::Mutex<Option<std::backtrace::Backtrace>> = std::sync::Mutex::new(None);

/// Installs (once per process) a panic hook that, on the scan-cycle thread,
/// only captures the backtrace and prints nothing: the default hook prints
/// and resolves the backtrace (with `RUST_BACKTRACE` set, hundreds of ms
/// with debug info) before the unwinding reaches [`run_loop_guarded`], and
/// the drives' 20 ms watchdog would zero the motors first. The service
/// logs the message and the backtrace after the zero command is out
/// ([`take_cycle_panic_backtrace`]). Other threads keep the previous hook.
pub fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if std::thread::current().name() == Some(CYCLE_THREAD_NAME) {
                let bt = std::backtrace::Backtrace::force_capture();
                if let Ok(mut slot) = CYCLE_PANIC_BACKTRACE.lock() {
                    *slot = Some(bt);
                }
            } else {
                previous(info);
            }
        }));
    });
}

/// The backtrace of the scan cycle's panic, captured by the hook.
pub fn take_cycle_panic_backtrace() -> Option<std::backtrace::Backtrace> {
    CYCLE_PANIC_BACKTRACE.lock().ok().and_then(|mut s| s.take())
}

/// [`run_loop`], and if the cycle panics (a bug: its state is then
/// unknown), the safe state at once instead of a dead thread: the zero
/// command with Enable off, repeated, without the controller or the
/// supervisor; then `panicked` and `exited` are set, and the service ends
/// the process with an error so that systemd restarts it (the drives'
/// watchdogs are the backstop if even the bus is gone). Returns the panic's
/// message.
pub fn run_loop_guarded<B: Bus>(
    cycle: &mut ScanCycle,
    bus: &mut B,
    shared: &RtShared,
    snapshot: &mut triple_buffer::Input<CycleSnapshot>,
    period_ns: i64,
) -> Option<String> {
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_loop(cycle, bus, shared, snapshot, period_ns)));
    let payload = result.err()?;
    for _ in 0..3 {
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            cycle.send_final_zero(bus, 20, std::time::Duration::from_millis(1));
        }));
        sleep_until_ns(monotonic_ns() + period_ns);
    }
    shared.panicked.store(true, Ordering::Release);
    shared.exited.store(true, Ordering::Release);
    let msg = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    Some(msg)
}

/// Runs the scan cycle every `period_ns` until the supervisor says Exit.
/// Publishes a snapshot every 10 ms into `snapshot`. Each period: wait for
/// the deadline, take what the service asked for, step the cycle, record
/// its events and row, finish the period, publish.
pub fn run_loop<B: Bus>(
    cycle: &mut ScanCycle,
    bus: &mut B,
    shared: &RtShared,
    snapshot: &mut triple_buffer::Input<CycleSnapshot>,
    period_ns: i64,
) {
    // On the wall clock's grid of whole periods (phase 0): see
    // `epw_rt::Grid`. The first cycle at time 0, as the lockstep simulator's.
    let mut pacer = Pacer::new(period_ns);
    let mut state = LoopState { pending: None, events_dropped: 0 };
    let publish_every = (10_000_000 / period_ns).max(1) as u64;
    let mut n = 0u64;
    loop {
        let wake = pacer.wait();
        state.take_requests(cycle, shared, pacer.since_start_s(wake.wake_ns));
        // The cycle's time is its deadline's, `k × period` as the lockstep
        // simulator counts it: the wake-up's latency is the loop's, not the
        // control's (the command goes out microseconds later either way),
        // and a cycle is then a function of what it read and which period
        // it is, so `epw replay` can run it again exactly.
        let out = cycle.step(bus, wake.now_s, timing_input(&pacer, shared, &wake));
        if out.status_sent {
            pacer.status_reported();
        }
        state.record(shared, &out, &wake);
        if let Some(exec_us) = pacer.finish(&wake) {
            state.push(shared, Event::Overrun { t_s: wake.now_s, exec_us });
        }
        shared.overrun_streak.store(pacer.streak as u64, Ordering::Release);
        shared.profile_active.store(cycle.active_profile() as u64, Ordering::Release);
        shared.profile_refused.store(cycle.counters().profile_refused, Ordering::Release);
        shared.attendant_control.store(cycle.attendant_control(), Ordering::Release);
        shared.control_refused.store(cycle.counters().control_refused, Ordering::Release);
        shared.cycles.fetch_add(1, Ordering::AcqRel);
        n += 1;
        let exiting = out.action == Action::Exit;
        if n.is_multiple_of(publish_every) || exiting {
            publish(snapshot, cycle, &out, &pacer, &state, wake.now_s);
        }
        if exiting {
            break;
        }
    }
    // The loop is over: repeat the zero command (the exit cycle sent one
    // already) at the next three deadlines, retrying past a full transmit
    // queue, before saying so. On the grid, as cycles would send them (a
    // replay of the log reads them as the cycles of a daemon at rest).
    for _ in 0..3 {
        pacer.sleep_to_next();
        cycle.send_final_zero(bus, 20, std::time::Duration::from_millis(1));
    }
    shared.exited.store(true, Ordering::Release);
}

/// What the loop keeps between periods besides the pacer.
struct LoopState {
    /// A reload waiting for standstill.
    pending: Option<Reload>,
    /// Events the service's queue had no room for.
    events_dropped: u64,
}

impl LoopState {
    /// An event for the service; counted when its queue is full.
    fn push(&mut self, shared: &RtShared, e: Event) {
        if shared.events.push(e).is_err() {
            self.events_dropped += 1;
        }
    }

    /// A reload (applied at standstill, else kept until then) and a
    /// profile the service asked for.
    fn take_requests(&mut self, cycle: &mut ScanCycle, shared: &RtShared, t_s: f64) {
        if let Some(r) = shared.reloads.pop() {
            self.pending = Some(r);
        }
        if let Some(r) = self.pending
            && cycle.apply_at_standstill(&r.setup)
        {
            self.pending = None;
            shared.reload_applied.store(r.generation, Ordering::Release);
            self.push(shared, Event::ReloadApplied { t_s, generation: r.generation });
        }
        let asked = shared.profile_request.swap(0, Ordering::AcqRel);
        if asked > 0 {
            cycle.request_profile((asked - 1) as usize);
        }
        match shared.control_request.swap(0, Ordering::AcqRel) {
            1 => cycle.request_control(false),
            2 => cycle.request_control(true),
            _ => {}
        }
    }

    /// The cycle's transition as an event, its row into the black box's
    /// ring and the trace (lock-free and allocation-free: the oldest row
    /// goes when the ring is full; a full trace queue counts a drop).
    fn record(&mut self, shared: &RtShared, out: &CycleOutput, wake: &Wake) {
        if let Some(t) = out.transition {
            self.push(shared, Event::Transition { t_s: wake.now_s, transition: t });
        }
        let row = CycleTrace {
            t_s: wake.now_s,
            state: out.state.code(),
            enable: out.enable,
            voltage_v: out.voltage_v,
            yref_rad_s: out.reference.omega_rad_s,
            omega_rad_s: out.measurement.omega_rad_s,
            current_a: out.measurement.current_a,
            latency_us: wake.late_us,
        };
        let _ = shared.recent.force_push(row);
        if let Some(q) = &shared.trace
            && q.push(row).is_err()
        {
            shared.trace_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// What the loop reports into the cycle this period.
fn timing_input(pacer: &Pacer, shared: &RtShared, wake: &Wake) -> TimingInput {
    TimingInput {
        overrun_streak: pacer.streak,
        worst_latency_us: pacer.worst_since_status_us,
        overruns_since_status: pacer.overruns_since_status,
        reset_request: shared.reset.swap(false, Ordering::AcqRel),
        shutdown: shared.shutdown.load(Ordering::Acquire),
        deadline_wall_ns: Some(wake.deadline_wall_ns),
    }
}

/// The snapshot for the service (in place, no allocation).
fn publish(
    snapshot: &mut triple_buffer::Input<CycleSnapshot>,
    cycle: &ScanCycle,
    out: &CycleOutput,
    pacer: &Pacer,
    state: &LoopState,
    t_s: f64,
) {
    let s = snapshot.input_buffer_mut();
    s.t_s = t_s;
    s.state = out.state;
    s.fault = out.fault;
    s.fault_counts = cycle.supervisor().fault_counts;
    s.counters = *cycle.counters();
    s.e2e_bucket = cycle.supervisor().e2e_bucket();
    s.latency = pacer.latency;
    s.exec = pacer.exec;
    s.overruns = pacer.overruns;
    s.overrun_streak = pacer.streak;
    s.voltage_v = out.voltage_v;
    s.enable = out.enable;
    s.omega_rad_s = out.measurement.omega_rad_s;
    s.reference_rad_s = out.reference.omega_rad_s;
    s.events_dropped = state.events_dropped;
    s.reload_pending = state.pending.is_some();
    s.profile = cycle.active_profile();
    s.seat = cycle.seating_enabled().then(|| cycle.seat());
    s.drives = cycle.cia402_master().map(DrivesReport::of);
    let b = cycle.battery_status();
    s.battery_level = b.level;
    s.battery_v = b.measured_v;
    s.battery_filtered_v = b.filtered_v;
    s.battery_ocv_v = b.ocv_v;
    s.battery_resistance_ohm = b.resistance_ohm;
    s.speed_fraction = b.speed_fraction;
    s.inhibit = cycle.inhibit_flags();
    s.envelope = out.envelope;
    s.winding_temp_c = out.winding_temp_c;
    s.current_limit_a = out.current_limit_a;
    snapshot.publish();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trace_lines_round_trip() {
        let t = CycleTrace {
            t_s: 1.5,
            state: 3,
            enable: true,
            voltage_v: [12.25, -3.5],
            yref_rad_s: [2.5, 2.0],
            omega_rad_s: [2.49, 2.01],
            current_a: [4.5, 4.25],
            latency_us: 81.5,
        };
        let mut buf = Vec::new();
        t.write_csv(&mut buf).unwrap();
        let line = String::from_utf8(buf).unwrap();
        assert_eq!(CycleTrace::parse_csv(line.trim_end()), Some(t));
        assert_eq!(CYCLE_TRACE_HEADER.split(',').count(), 12);
        assert_eq!(CycleTrace::parse_csv("1,2,3"), None);
        assert_eq!(CycleTrace::parse_csv(CYCLE_TRACE_HEADER), None);
    }

    #[test]
    fn histogram_quantiles() {
        let mut h = Histogram::default();
        for us in 1..=1000 {
            h.record(us as f64 - 0.5);
        }
        let s = h.summary();
        assert_eq!(s.samples, 1000);
        assert!((s.p50_us - 500.0).abs() <= 1.0, "{s:?}");
        assert!((s.p99_us - 990.0).abs() <= 64.0, "{s:?}");
        assert_eq!(s.max_us, 999.5);
        h.record(1e9);
        assert_eq!(h.counts[BUCKETS - 1], 1);
        assert_eq!(Histogram::default().quantile_us(0.5), 0.0);
    }
}
