//! The pacer: a periodic loop's time. The wall clock's grid of whole
//! periods ([`Grid`]), an absolute sleep to each deadline, the wake-up
//! latency and the work's duration in fixed histograms, overruns counted
//! and the missed deadlines skipped (never two cycles back to back). What
//! runs each period is the caller's; the pacer allocates nothing after
//! [`Pacer::new`].

use crate::{Grid, monotonic_ns, sleep_until_ns};
use serde::{Deserialize, Serialize};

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

/// One wake-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wake {
    /// When the loop woke, monotonic ns.
    pub wake_ns: i64,
    /// How late after its deadline, µs.
    pub late_us: f64,
    /// The cycle's time, s: its deadline's, `k × period` from the first
    /// (skipped deadlines counted), as the lockstep simulator counts it.
    pub now_s: f64,
    /// The deadline on the wall clock, ns since the epoch (a whole number
    /// of periods).
    pub deadline_wall_ns: i64,
}

/// A periodic loop's clock and timing figures.
#[derive(Debug, Clone)]
pub struct Pacer {
    grid: Grid,
    period_ns: i64,
    start_ns: i64,
    /// Deadlines since the first, skipped ones included.
    k: u64,
    /// Wake-up latency, µs.
    pub latency: Histogram,
    /// The work's duration, µs.
    pub exec: Histogram,
    /// Overruns since start.
    pub overruns: u64,
    /// Overruns in a row up to now.
    pub streak: u32,
    /// The worst latency since the last status report, µs.
    pub worst_since_status_us: f64,
    /// Overruns since the last status report.
    pub overruns_since_status: u32,
}

impl Pacer {
    /// On the wall clock's grid of whole periods (phase 0); the first
    /// deadline is the grid's next.
    pub fn new(period_ns: i64) -> Pacer {
        let grid = Grid::new(period_ns, 0);
        let start_ns = grid.deadline_ns();
        Pacer {
            grid,
            period_ns,
            start_ns,
            k: 0,
            latency: Histogram::default(),
            exec: Histogram::default(),
            overruns: 0,
            streak: 0,
            worst_since_status_us: 0.0,
            overruns_since_status: 0,
        }
    }

    /// Sleeps until the deadline and records how late the wake-up was.
    pub fn wait(&mut self) -> Wake {
        sleep_until_ns(self.grid.deadline_ns());
        self.woke_at(monotonic_ns())
    }

    /// The next deadline, monotonic ns.
    pub fn deadline_ns(&self) -> i64 {
        self.grid.deadline_ns()
    }

    /// The next deadline on the wall clock, ns since the epoch.
    pub fn deadline_wall_ns(&self) -> i64 {
        self.grid.deadline_wall_ns()
    }

    /// The wake-up at `wake_ns` (monotonic): its latency recorded.
    pub fn woke_at(&mut self, wake_ns: i64) -> Wake {
        let late_us = (wake_ns - self.grid.deadline_ns()) as f64 * 1e-3;
        self.latency.record(late_us);
        self.worst_since_status_us = self.worst_since_status_us.max(late_us);
        // k × the period in ms × 1e-3, in this order: the lockstep
        // simulator's time to the bit, so `epw replay` runs the cycle again
        // exactly.
        let period_ms = self.period_ns as f64 * 1e-6;
        Wake { wake_ns, late_us, now_s: self.k as f64 * period_ms * 1e-3, deadline_wall_ns: self.grid.deadline_wall_ns() }
    }

    /// Seconds from the first deadline to `ns` (monotonic).
    pub fn since_start_s(&self, ns: i64) -> f64 {
        (ns - self.start_ns) as f64 * 1e-9
    }

    /// A status report went out: its since-status figures start again.
    pub fn status_reported(&mut self) {
        self.worst_since_status_us = 0.0;
        self.overruns_since_status = 0;
    }

    /// The work of the period that began at `wake` is done: records its
    /// duration and moves to the next deadline, skipping those already
    /// missed. Returns the work's duration in µs if it overran.
    pub fn finish(&mut self, wake: &Wake) -> Option<f64> {
        self.finished_at(wake, monotonic_ns())
    }

    /// As [`Pacer::finish`], the work having ended at `end` (monotonic ns).
    pub fn finished_at(&mut self, wake: &Wake, end: i64) -> Option<f64> {
        let exec_us = (end - wake.wake_ns) as f64 * 1e-3;
        self.exec.record(exec_us);
        let next = self.grid.deadline_ns() + self.period_ns;
        let (steps, overran) = if end > next {
            self.overruns += 1;
            self.overruns_since_status = self.overruns_since_status.saturating_add(1);
            self.streak = self.streak.saturating_add(1);
            // Skip the deadlines already missed; never run cycles back to back.
            ((end - next) / self.period_ns + 2, true)
        } else {
            self.streak = 0;
            (1, false)
        };
        self.grid.advance(steps);
        self.k += steps as u64;
        overran.then_some(exec_us)
    }

    /// After the loop: sleeps to the next deadline on the grid (for what is
    /// sent after the last cycle, as a cycle would send it).
    pub fn sleep_to_next(&mut self) {
        self.grid.advance(1);
        sleep_until_ns(self.grid.deadline_ns());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pacer_counts_an_overrun_and_skips_the_missed_deadlines() {
        // On given times, not the clock's: the figures are the pacer's
        // arithmetic, whatever the machine's load. (The monotonic deadline
        // follows the wall clock's offset by a few ns at each advance; the
        // wall-clock deadlines are whole periods.)
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        let mut p = Pacer::new(1_000_000);
        let (d0, w0) = (p.deadline_ns(), p.deadline_wall_ns());
        let w = p.woke_at(d0 + 20_000);
        assert_eq!((w.now_s, w.late_us, w.deadline_wall_ns), (0.0, 20.0, w0));
        assert!(p.finished_at(&w, d0 + 300_000).is_none(), "300 µs of work in a 1 ms period");
        assert_eq!((p.streak, p.deadline_wall_ns()), (0, w0 + 1_000_000));
        let w = p.woke_at(d0 + 1_000_000);
        assert!(close(w.now_s, 1e-3), "{}", w.now_s);
        let exec = p.finished_at(&w, d0 + 4_500_000).expect("3.5 ms of work in a 1 ms period overran");
        assert_eq!(exec, 3500.0);
        assert_eq!((p.overruns, p.streak, p.overruns_since_status), (1, 1, 1));
        // Deadlines 2, 3 and 4 ms were missed: the next is 5 ms.
        assert_eq!(p.deadline_wall_ns(), w0 + 5_000_000);
        let w = p.woke_at(d0 + 5_000_000);
        assert!(close(w.now_s, 5e-3), "{}", w.now_s);
        assert_eq!(p.worst_since_status_us, 20.0);
        p.status_reported();
        assert_eq!((p.overruns_since_status, p.worst_since_status_us), (0, 0.0));
        assert!(p.finished_at(&w, d0 + 5_100_000).is_none());
        assert_eq!(p.streak, 0, "an on-time period ends the streak");
        assert_eq!((p.latency.total, p.exec.total, p.latency.max_us), (3, 3, 20.0));
    }
}
