//! What systemd is told: READY once the cycle runs, a STATUS line on every
//! change of state, fault or inhibit, WATCHDOG only while the cycle is
//! alive and on time, STOPPING at a shutdown, RELOADING and READY around a
//! reload. Each call is one `sd_notify`; without systemd they do nothing.

use super::status::inhibit_names;
use crate::runner::{CycleSnapshot, RtShared};
use can_proto::{FaultCode, InhibitFlags, SupervisorState};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// The notifications' state.
pub struct Notifier {
    ready_sent: bool,
    last_status: Option<(SupervisorState, FaultCode, InhibitFlags)>,
    last_cycles: u64,
    overrun_limit: u64,
    watchdog: Option<Duration>,
}

impl Notifier {
    /// Reads the watchdog's interval from the environment (`WATCHDOG_USEC`);
    /// the cycle is late once it has overrun `overrun_limit` periods in a row.
    pub fn new(overrun_limit: u64) -> Notifier {
        let mut usec = 0u64;
        let watchdog = sd_notify::watchdog_enabled(false, &mut usec).then(|| Duration::from_micros((usec / 2).max(10_000)));
        Notifier { ready_sent: false, last_status: None, last_cycles: 0, overrun_limit, watchdog }
    }

    /// How often to pet the watchdog, if systemd watches.
    pub fn watchdog_every(&self) -> Option<Duration> {
        self.watchdog
    }

    /// READY=1 once the cycle has run 10 cycles; the STATUS line when the
    /// state, fault or inhibit changed.
    pub fn poll(&mut self, shared: &RtShared, s: &CycleSnapshot) {
        if !self.ready_sent && shared.cycles.load(Ordering::Acquire) >= 10 {
            ready();
            self.ready_sent = true;
        }
        if self.last_status != Some((s.state, s.fault, s.inhibit)) {
            self.last_status = Some((s.state, s.fault, s.inhibit));
            let mut status = format!("{} ({})", s.state.name(), s.fault.name());
            if s.inhibit.any() {
                status.push_str(&format!(", inhibited by {}", inhibit_names(&s.inhibit)));
            }
            let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Status(&status)]);
        }
    }

    /// WATCHDOG=1 only if the cycle ran since the last tick and is on time.
    pub fn watchdog(&mut self, shared: &RtShared) {
        let cycles = shared.cycles.load(Ordering::Acquire);
        let on_time = shared.overrun_streak.load(Ordering::Acquire) < self.overrun_limit;
        if cycles > self.last_cycles && on_time {
            let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
        }
        self.last_cycles = cycles;
    }
}

/// READY=1 (at start, and when a reload is over: RELOADING=1 … READY=1).
pub fn ready() {
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
}

/// STOPPING=1: a controlled stop has begun.
pub fn stopping() {
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
}

/// RELOADING=1 with the monotonic time, as `Type=notify-reload` wants.
pub fn reloading() {
    let _ = sd_notify::notify(
        false,
        &[
            sd_notify::NotifyState::Reloading,
            sd_notify::NotifyState::monotonic_usec_now().unwrap_or(sd_notify::NotifyState::MonotonicUsec(0)),
        ],
    );
}
