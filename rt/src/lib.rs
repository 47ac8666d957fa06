//! epw-rt: the real-time plumbing of `epwd` and `epw-plant`, written once.
//!
//! - the clock: [`monotonic_ns`] and [`sleep_until_ns`] (CLOCK_MONOTONIC,
//!   absolute deadlines);
//! - the thread: [`setup_realtime`] (mlockall and a pre-faulted stack, CPU
//!   affinity, SCHED_FIFO) with what it achieved in an [`RtReport`], and
//!   [`set_fifo`] and [`pin_to_cpu`] alone;
//! - the trace writer: [`spawn_writer`], a thread that drains a lock-free
//!   queue the real-time loop fills (never waiting) into a buffered file.
//!
//! - the pacer: [`pacer::Pacer`], a periodic loop's grid, sleep, latency
//!   and execution-time histograms and overruns;
//! - the host: [`HostReport`], what the kernel offers a real-time cycle
//!   (PREEMPT_RT, isolated and tickless CPUs, the CAN interface's queue and
//!   IRQ threads), read once at start.
//!
//! The only code here that touches the kernel is these calls; the loops that
//! use them stay in their crates.

use epw_model::check::KeyError;

pub mod host;
pub mod pacer;
pub use host::HostReport;
pub use pacer::Pacer;

use crossbeam_queue::ArrayQueue;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A monotonic clock reading, ns.
#[inline]
pub fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// A wall-clock reading (CLOCK_REALTIME, the kernel's frame stamps'), ns
/// since the epoch.
#[inline]
pub fn realtime_ns() -> i64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// A loop's deadlines on the wall clock's grid: each deadline is a whole
/// number of periods of CLOCK_REALTIME plus `phase_ns`, slept to on the
/// monotonic clock. Two loops with the same period keep a fixed phase to
/// each other whenever each started (epwd's cycle at phase 0, the
/// emulator's drives a fifth of a period later: each one's frames reach the
/// other at the same point of its period in every run), and the deadline's
/// wall-clock time is known to a frame's kernel stamp and to a candump log
/// of it (what lets `epw replay` rerun a recorded cycle exactly).
///
/// The grid follows the wall clock's slew (NTP): the monotonic deadline is
/// recomputed from both clocks at each advance. A step of the wall clock
/// (`date -s`, a first time sync) re-bases the grid on the new time
/// instead of sleeping to the old one.
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    period_ns: i64,
    phase_ns: i64,
    /// The deadline's wall-clock time, ns.
    wall_ns: i64,
    /// The deadline on the monotonic clock, ns.
    mono_ns: i64,
    offset_ns: i64,
}

/// A change of the wall clock against the monotonic one beyond this between
/// two deadlines is a step, not a slew, ns.
const WALL_STEP_NS: i64 = 1_000_000;

impl Grid {
    /// A grid whose first deadline is at least one period ahead.
    pub fn new(period_ns: i64, phase_ns: i64) -> Grid {
        let period_ns = period_ns.max(1);
        let offset_ns = realtime_ns() - monotonic_ns();
        let mut g = Grid { period_ns, phase_ns: phase_ns.rem_euclid(period_ns), wall_ns: 0, mono_ns: 0, offset_ns };
        g.rebase();
        g
    }

    /// The next grid instant at least a period after now.
    fn rebase(&mut self) {
        let now_wall = monotonic_ns() + self.offset_ns + self.period_ns;
        let base = now_wall - now_wall.rem_euclid(self.period_ns) + self.phase_ns;
        self.wall_ns = if base < now_wall { base + self.period_ns } else { base };
        self.mono_ns = self.wall_ns - self.offset_ns;
    }

    /// The deadline, on the monotonic clock (for [`sleep_until_ns`]), ns.
    pub fn deadline_ns(&self) -> i64 {
        self.mono_ns
    }

    /// The deadline's wall-clock time, a whole number of periods plus the
    /// phase, ns since the epoch.
    pub fn deadline_wall_ns(&self) -> i64 {
        self.wall_ns
    }

    /// Moves on by `periods` (1 for the next; more to skip missed ones).
    /// Returns `false` when the wall clock stepped and the grid was re-based
    /// (the deadlines' count no longer follows the wall clock's).
    pub fn advance(&mut self, periods: i64) -> bool {
        let offset = realtime_ns() - monotonic_ns();
        let stepped = (offset - self.offset_ns).abs() > WALL_STEP_NS;
        self.offset_ns = offset;
        if stepped {
            self.rebase();
            return false;
        }
        self.wall_ns += periods.max(1) * self.period_ns;
        self.mono_ns = self.wall_ns - self.offset_ns;
        true
    }
}

/// Sleeps until the absolute monotonic time `deadline_ns`.
#[inline]
pub fn sleep_until_ns(deadline_ns: i64) {
    let ts = libc::timespec { tv_sec: deadline_ns / 1_000_000_000, tv_nsec: deadline_ns % 1_000_000_000 };
    loop {
        // SAFETY: a plain absolute sleep on a timespec we own.
        let r = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if r != libc::EINTR {
            return;
        }
    }
}

#[cfg(test)]
mod grid_tests {
    #[test]
    fn grid_deadlines_are_on_the_wall_clocks_phase_and_ahead() {
        for (period, phase) in [(1_000_000i64, 0i64), (1_000_000, 200_000), (2_500_000, 2_400_000)] {
            let now = super::monotonic_ns();
            let mut g = super::Grid::new(period, phase);
            assert_eq!(g.deadline_wall_ns().rem_euclid(period), phase);
            assert!(g.deadline_ns() >= now + period - 1000 && g.deadline_ns() < now + 3 * period, "{} {now}", g.deadline_ns());
            let w = g.deadline_wall_ns();
            assert!(g.advance(3));
            assert_eq!(g.deadline_wall_ns(), w + 3 * period);
            // The monotonic deadline stands for the wall-clock one.
            let off = super::realtime_ns() - super::monotonic_ns();
            assert!((g.deadline_ns() + off - g.deadline_wall_ns()).abs() < 100_000);
        }
    }
}

/// Real-time set-up requested.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// SCHED_FIFO priority (1–99); 0 keeps the normal scheduler.
    pub priority: u8,
    /// Pin the cycle thread to this CPU (`-1`: no pinning).
    pub cpu: i32,
    /// Lock all memory (mlockall) and pre-fault the stack.
    pub lock_memory: bool,
    /// Refuse to start when any of the above is refused (the default: a
    /// service that silently runs without FIFO is a hazard).
    pub require_realtime: bool,
}

impl Default for RtConfig {
    fn default() -> Self {
        RtConfig { priority: 80, cpu: -1, lock_memory: true, require_realtime: true }
    }
}

impl RtConfig {
    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::in_range("priority", self.priority as f64, 0.0, 99.0)?;
        if self.cpu < -1 || self.cpu > 1023 {
            return Err(KeyError::new("cpu", format!("must be -1 or a CPU number (got {})", self.cpu)));
        }
        Ok(())
    }
}

/// What the set-up achieved: one line each for what was refused.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RtReport {
    /// SCHED_FIFO is in force.
    pub fifo: bool,
    /// Memory is locked.
    pub memory_locked: bool,
    /// The thread is pinned.
    pub pinned: bool,
    /// What was refused and why.
    pub refused: Vec<String>,
}

#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; 256 * 1024];
    for i in (0..buf.len()).step_by(4096) {
        // SAFETY: a volatile write into our own stack buffer, to fault it in.
        unsafe { std::ptr::write_volatile(&mut buf[i], 1) };
    }
    std::hint::black_box(&buf);
}

/// Applies the real-time set-up to the calling thread.
pub fn setup_realtime(cfg: &RtConfig) -> RtReport {
    let mut rep = RtReport::default();
    if cfg.lock_memory {
        // SAFETY: mlockall has no memory-safety preconditions.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r == 0 {
            rep.memory_locked = true;
        } else {
            rep.refused
                .push(format!("mlockall refused: {} (raise LimitMEMLOCK or run with CAP_IPC_LOCK)", std::io::Error::last_os_error()));
        }
        prefault_stack();
    }
    if cfg.cpu >= 0 {
        match pin_to_cpu(cfg.cpu as usize) {
            Ok(()) => rep.pinned = true,
            Err(e) => rep.refused.push(e),
        }
    }
    if cfg.priority > 0 {
        match set_fifo(cfg.priority) {
            Ok(()) => rep.fifo = true,
            Err(e) => rep.refused.push(format!(
                "SCHED_FIFO priority {} refused ({e}): no privilege or an RT group limit (LimitRTPRIO, CAP_SYS_NICE, /proc/sys/kernel/sched_rt_runtime_us)",
                cfg.priority
            )),
        }
    }
    rep
}

/// Pins the calling thread (and the threads it starts later) to `cpu`.
pub fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    // SAFETY: a zeroed cpu_set_t with one bit set, passed by pointer with its size.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 { Ok(()) } else { Err(format!("CPU affinity {cpu} refused: {}", std::io::Error::last_os_error())) }
}

/// Puts the calling thread under SCHED_FIFO at `priority` (1-99).
pub fn set_fifo(priority: u8) -> Result<(), String> {
    use thread_priority::{RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy};
    let p = ThreadPriorityValue::try_from(priority).map(ThreadPriority::Crossplatform).map_err(|e| e.to_string())?;
    thread_priority::set_thread_priority_and_policy(
        thread_priority::thread_native_id(),
        p,
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("{e:?}"))
}

/// Starts a thread named `name` that writes `header` and then every item
/// `pop` gives (the real-time loop's lock-free queue, which it fills
/// without ever waiting) with `write` to `file`, buffered, polling every
/// 5 ms; once `finished` says so (the loop has ended and the queue is
/// empty) it flushes and returns the number of items written.
pub fn spawn_writer<T>(
    name: &str,
    file: std::fs::File,
    header: &'static str,
    mut pop: impl FnMut() -> Option<T> + Send + 'static,
    finished: impl Fn() -> bool + Send + 'static,
    mut write: impl FnMut(&mut std::io::BufWriter<std::fs::File>, &T) -> std::io::Result<()> + Send + 'static,
) -> std::io::Result<std::thread::JoinHandle<std::io::Result<u64>>> {
    std::thread::Builder::new().name(name.into()).spawn(move || {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(file);
        writeln!(w, "{header}")?;
        let mut n = 0u64;
        loop {
            while let Some(r) = pop() {
                write(&mut w, &r)?;
                n += 1;
            }
            if finished() {
                // One last drain: items pushed between the pop and the check.
                while let Some(r) = pop() {
                    write(&mut w, &r)?;
                    n += 1;
                }
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        w.flush()?;
        Ok(n)
    })
}

/// [`spawn_writer`] for an `Arc<ArrayQueue>` and a done flag.
pub fn spawn_queue_writer<T: Send + 'static>(
    name: &str,
    file: std::fs::File,
    header: &'static str,
    queue: Arc<ArrayQueue<T>>,
    done: Arc<AtomicBool>,
    write: impl FnMut(&mut std::io::BufWriter<std::fs::File>, &T) -> std::io::Result<()> + Send + 'static,
) -> std::io::Result<std::thread::JoinHandle<std::io::Result<u64>>> {
    let q = queue.clone();
    spawn_writer(name, file, header, move || q.pop(), move || done.load(Ordering::Acquire) && queue.is_empty(), write)
}
