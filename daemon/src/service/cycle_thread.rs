//! The scan cycle's thread, started by the service: real-time set-up
//! (SCHED_FIFO, mlockall, pinning) reported back before the first cycle,
//! then the paced loop until it exits; and the trace writer that empties
//! the cycle's trace ring into `epwd run --trace`'s CSV.

use super::DaemonConfig;
use crate::runner::{self, CycleSnapshot, RtShared};
use anyhow::{Context, Result};
use can_bus::Bus;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::thread::JoinHandle;

/// The running cycle and its trace writer.
pub struct CycleThread {
    thread: JoinHandle<Option<String>>,
    trace_writer: Option<JoinHandle<std::io::Result<u64>>>,
}

impl CycleThread {
    /// Starts the thread on `bus`; the receiver gets the real-time set-up's
    /// report before the first cycle. With `require_realtime` and a refusal
    /// the thread ends without a cycle.
    pub fn start<B: Bus + Send + 'static>(
        cfg: &DaemonConfig,
        bus: B,
        shared: &Arc<RtShared>,
        snap_in: triple_buffer::Input<CycleSnapshot>,
        trace: Option<&Path>,
    ) -> Result<(CycleThread, std::sync::mpsc::Receiver<runner::RtReport>)> {
        let trace_writer = trace.map(|path| spawn_trace_writer(path, shared)).transpose()?;
        runner::install_panic_hook();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<runner::RtReport>();
        let period_ns = (cfg.cycle.period_ms * 1e6).round() as i64;
        let rt_cfg = cfg.realtime;
        let c = cfg.clone();
        let shared_rt = shared.clone();
        let thread = std::thread::Builder::new()
            .name(runner::CYCLE_THREAD_NAME.into())
            .stack_size(1 << 20)
            .spawn(move || {
                let report = runner::setup_realtime(&rt_cfg);
                let refuse = rt_cfg.require_realtime && !report.refused.is_empty();
                let _ = ready_tx.send(report);
                if refuse {
                    shared_rt.exited.store(true, Ordering::Release);
                    return None;
                }
                let (mut bus, mut snap_in) = (bus, snap_in);
                let mut cycle = c.scan_cycle();
                runner::run_loop_guarded(&mut cycle, &mut bus, &shared_rt, &mut snap_in, period_ns)
            })
            .context("cannot start the scan-cycle thread")?;
        Ok((CycleThread { thread, trace_writer }, ready_rx))
    }

    /// Waits for the thread (it has exited or is about to) and the trace
    /// writer; returns the cycle's panic, if it had one.
    pub fn join(self, shared: &RtShared) -> Option<String> {
        let panic = match self.thread.join() {
            Ok(p) => p,
            Err(_) => Some("the scan-cycle thread died outside its guard".into()),
        };
        if let Some(w) = self.trace_writer {
            match w.join() {
                Ok(Ok(_)) => {}
                Ok(Err(e)) => tracing::error!("writing the trace: {e}"),
                Err(_) => tracing::error!("the trace writer panicked"),
            }
            let dropped = shared.trace_dropped.load(Ordering::Relaxed);
            if dropped > 0 {
                tracing::warn!("{dropped} trace rows dropped (the writer fell behind)");
            }
        }
        panic
    }
}

/// The writer thread of `epwd run --trace`: the cycle's trace ring to CSV,
/// until the cycle has exited and the ring is empty.
fn spawn_trace_writer(path: &Path, shared: &Arc<RtShared>) -> Result<JoinHandle<std::io::Result<u64>>> {
    let file = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let (pop, done) = (shared.clone(), shared.clone());
    Ok(epw_rt::spawn_writer(
        "epwd-trace",
        file,
        runner::CYCLE_TRACE_HEADER,
        move || pop.trace.as_ref().and_then(|q| q.pop()),
        move || done.exited.load(Ordering::Acquire) && done.trace.as_ref().is_none_or(|q| q.is_empty()),
        |w, r: &runner::CycleTrace| r.write_csv(w),
    )?)
}
