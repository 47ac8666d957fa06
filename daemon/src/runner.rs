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
use epw_cycle::cycle::{Counters, CycleSetup, ScanCycle, TimingInput};
use epw_cycle::supervisor::{Action, Transition};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// Buckets of the timing histograms: 1 µs wide up to 512 µs, then 64 µs wide
/// up to about 33 ms; the last bucket holds everything beyond.
pub const BUCKETS: usize = 1024;

/// A fixed-size histogram of durations in µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Histogram {
    /// Counts per bucket.
    pub counts: [u64; BUCKETS],
    /// Samples.
    pub total: u64,
    /// The largest sample, µs.
    pub max_us: f64,
    /// The sum of the samples, µs.
    pub sum_us: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram { counts: [0; BUCKETS], total: 0, max_us: 0.0, sum_us: 0.0 }
    }
}

impl Histogram {
    fn bucket(us: f64) -> usize {
        let us = us.max(0.0);
        if us < 512.0 { us as usize } else { (512 + ((us - 512.0) / 64.0) as usize).min(BUCKETS - 1) }
    }

    fn bucket_upper_us(i: usize) -> f64 {
        if i < 512 { (i + 1) as f64 } else { 512.0 + 64.0 * (i - 511) as f64 }
    }

    /// Records a sample.
    #[inline]
    pub fn record(&mut self, us: f64) {
        self.counts[Self::bucket(us)] += 1;
        self.total += 1;
        self.sum_us += us.max(0.0);
        if us > self.max_us {
            self.max_us = us;
        }
    }

    /// The cumulative count at each of `edges_us` (upper bounds, rising;
    /// a sample counts at the first edge at or above its bucket's upper
    /// edge), for an OpenMetrics histogram.
    pub fn cumulative_at(&self, edges_us: &[f64]) -> Vec<u64> {
        let mut out = vec![0u64; edges_us.len()];
        for (i, &c) in self.counts.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let upper = Self::bucket_upper_us(i);
            for (k, e) in edges_us.iter().enumerate() {
                if upper <= *e {
                    out[k] += c;
                }
            }
        }
        out
    }

    /// The `q` quantile (0–1), µs, as its bucket's upper edge (never more
    /// than the maximum seen).
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.total == 0 {
            return 0.0;
        }
        let rank = ((q * self.total as f64).ceil() as u64).clamp(1, self.total);
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Self::bucket_upper_us(i).min(self.max_us.max(0.0));
            }
        }
        self.max_us
    }

    /// p50, p99, p99.9 and max, µs.
    pub fn summary(&self) -> HistogramSummary {
        HistogramSummary {
            samples: self.total,
            p50_us: self.quantile_us(0.5),
            p99_us: self.quantile_us(0.99),
            p999_us: self.quantile_us(0.999),
            max_us: self.max_us,
        }
    }
}

/// A histogram's figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct HistogramSummary {
    /// Samples.
    pub samples: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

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
    /// Its filtered value, which the level is judged on, V.
    pub battery_filtered_v: f64,
    /// The speed fraction the battery allows.
    pub speed_fraction: f64,
    /// What inhibits driving.
    pub inhibit: InhibitFlags,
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
            speed_fraction: 1.0,
            inhibit: InhibitFlags::default(),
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
/// Publishes a snapshot every 10 ms into `snapshot`.
pub fn run_loop<B: Bus>(
    cycle: &mut ScanCycle,
    bus: &mut B,
    shared: &RtShared,
    snapshot: &mut triple_buffer::Input<CycleSnapshot>,
    period_ns: i64,
) {
    // On the wall clock's grid of whole periods (phase 0): see
    // `epw_rt::Grid`. The first cycle at time 0, as the lockstep simulator's.
    let mut grid = epw_rt::Grid::new(period_ns, 0);
    let start = grid.deadline_ns();
    let mut deadline = start;
    // The cycles counted since the first, skipped ones included.
    let mut k: u64 = 0;
    let period_ms = period_ns as f64 * 1e-6;
    let mut latency = Histogram::default();
    let mut exec = Histogram::default();
    let mut overruns = 0u64;
    let mut streak = 0u32;
    let mut worst_since_status = 0.0f64;
    let mut overruns_since_status = 0u32;
    let mut events_dropped = 0u64;
    let mut pending: Option<Reload> = None;
    let publish_every = (10_000_000 / period_ns).max(1) as u64;
    let mut n = 0u64;
    loop {
        sleep_until_ns(deadline);
        let wake = monotonic_ns();
        let late_us = (wake - deadline) as f64 * 1e-3;
        latency.record(late_us);
        worst_since_status = worst_since_status.max(late_us);
        if let Some(r) = shared.reloads.pop() {
            pending = Some(r);
        }
        if let Some(r) = pending
            && cycle.apply_at_standstill(&r.setup)
        {
            pending = None;
            shared.reload_applied.store(r.generation, Ordering::Release);
            if shared.events.push(Event::ReloadApplied { t_s: (wake - start) as f64 * 1e-9, generation: r.generation }).is_err() {
                events_dropped += 1;
            }
        }
        let asked = shared.profile_request.swap(0, Ordering::AcqRel);
        if asked > 0 {
            cycle.request_profile((asked - 1) as usize);
        }
        let timing = TimingInput {
            overrun_streak: streak,
            worst_latency_us: worst_since_status,
            overruns_since_status,
            reset_request: shared.reset.swap(false, Ordering::AcqRel),
            shutdown: shared.shutdown.load(Ordering::Acquire),
            deadline_wall_ns: Some(grid.deadline_wall_ns()),
        };
        // The cycle's time is its deadline's, `k × period` as the lockstep
        // simulator counts it: the wake-up's latency is the loop's, not the
        // control's (the command goes out microseconds later either way),
        // and a cycle is then a function of what it read and which period
        // it is, so `epw replay` can run it again exactly.
        let now_s = k as f64 * period_ms * 1e-3;
        let out = cycle.step(bus, now_s, timing);
        if out.status_sent {
            worst_since_status = 0.0;
            overruns_since_status = 0;
        }
        if let Some(t) = out.transition
            && shared.events.push(Event::Transition { t_s: now_s, transition: t }).is_err()
        {
            events_dropped += 1;
        }
        let row = CycleTrace {
            t_s: now_s,
            state: out.state.code(),
            enable: out.enable,
            voltage_v: out.voltage_v,
            yref_rad_s: out.reference.omega_rad_s,
            omega_rad_s: out.measurement.omega_rad_s,
            current_a: out.measurement.current_a,
            latency_us: late_us,
        };
        // Lock-free and allocation-free: the oldest row goes when full.
        let _ = shared.recent.force_push(row);
        if let Some(q) = &shared.trace
            && q.push(row).is_err()
        {
            shared.trace_dropped.fetch_add(1, Ordering::Relaxed);
        }
        let end = monotonic_ns();
        let exec_us = (end - wake) as f64 * 1e-3;
        exec.record(exec_us);
        let next = grid.deadline_ns() + period_ns;
        let steps = if end > next {
            overruns += 1;
            overruns_since_status = overruns_since_status.saturating_add(1);
            streak = streak.saturating_add(1);
            if shared.events.push(Event::Overrun { t_s: now_s, exec_us }).is_err() {
                events_dropped += 1;
            }
            // Skip the deadlines already missed; never run cycles back to back.
            (end - next) / period_ns + 2
        } else {
            streak = 0;
            1
        };
        grid.advance(steps);
        k += steps as u64;
        deadline = grid.deadline_ns();
        shared.overrun_streak.store(streak as u64, Ordering::Release);
        shared.profile_active.store(cycle.active_profile() as u64, Ordering::Release);
        shared.profile_refused.store(cycle.counters().profile_refused, Ordering::Release);
        shared.cycles.fetch_add(1, Ordering::AcqRel);
        n += 1;
        let exiting = out.action == Action::Exit;
        if n.is_multiple_of(publish_every) || exiting {
            let s = snapshot.input_buffer_mut();
            s.t_s = now_s;
            s.state = out.state;
            s.fault = out.fault;
            s.fault_counts = cycle.supervisor().fault_counts;
            s.counters = *cycle.counters();
            s.e2e_bucket = cycle.supervisor().e2e_bucket();
            s.latency = latency;
            s.exec = exec;
            s.overruns = overruns;
            s.overrun_streak = streak;
            s.voltage_v = out.voltage_v;
            s.enable = out.enable;
            s.omega_rad_s = out.measurement.omega_rad_s;
            s.reference_rad_s = out.reference.omega_rad_s;
            s.events_dropped = events_dropped;
            s.reload_pending = pending.is_some();
            s.profile = cycle.active_profile();
            let b = cycle.battery_status();
            s.battery_level = b.level;
            s.battery_v = b.measured_v;
            s.battery_filtered_v = b.filtered_v;
            s.speed_fraction = b.speed_fraction;
            s.inhibit = cycle.inhibit_flags();
            snapshot.publish();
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
        grid.advance(1);
        sleep_until_ns(grid.deadline_ns());
        cycle.send_final_zero(bus, 20, std::time::Duration::from_millis(1));
    }
    shared.exited.store(true, Ordering::Release);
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
