//! Reload: SIGHUP or the socket's `reload` re-reads the file, hands what
//! is safe at standstill to the cycle, and says what needs a restart; the
//! service counts the generations and tells the socket when the cycle has
//! applied one.

use super::DaemonConfig;
use super::journal;
use super::notify;
use crate::runner::{Reload, RtShared};
use std::path::PathBuf;
use std::sync::Arc;
use tokio::sync::watch;

/// The reloads' generations: requested by the service, applied by the cycle.
pub struct Reloads {
    /// The newest generation asked for (from 1).
    pub requested: u64,
    /// The newest the cycle has applied.
    pub applied: u64,
    applied_tx: watch::Sender<u64>,
}

impl Reloads {
    /// None yet; the receiver follows what the cycle applies.
    pub fn new() -> (Reloads, watch::Receiver<u64>) {
        let (applied_tx, rx) = watch::channel(0u64);
        (Reloads { requested: 0, applied: 0, applied_tx }, rx)
    }

    /// The cycle says it applied `applied`; returns whether that ended the
    /// newest reload (READY=1 is then due).
    pub fn cycle_applied(&mut self, applied: u64) -> bool {
        if applied <= self.applied {
            return false;
        }
        self.applied = applied;
        self.applied_tx.send_replace(applied);
        applied == self.requested
    }
}

/// SIGHUP or the socket's `reload`: re-read the file; hand what is safe at
/// standstill to the cycle and report what needs a restart. Tells systemd
/// `RELOADING=1` (the loop sends `READY=1` once the cycle has applied it, or
/// here when it is refused), so `Type=notify-reload` works where systemd
/// has it (253 and later). Returns the reload's generation, or why it was
/// refused.
pub fn reload(path: &Option<PathBuf>, current: &mut DaemonConfig, shared: &Arc<RtShared>, requested: &mut u64) -> Result<u64, String> {
    notify::reloading();
    let refuse = |why: String| {
        tracing::error!(message_id = journal::RELOAD_REFUSED, epw_error = %why, "reload refused, keeping the running configuration: {why}");
        notify::ready();
        Err(why)
    };
    let Some(p) = path else {
        return refuse("no configuration file to re-read".into());
    };
    let new = match DaemonConfig::load(Some(p)) {
        Ok(c) => c,
        Err(e) => return refuse(format!("{e:#}")),
    };
    let mut not_applied = Vec::new();
    if new.can != current.can {
        not_applied.push("can.*");
    }
    let mut cyc_new = new.cycle;
    cyc_new.controller = current.cycle.controller;
    if cyc_new != current.cycle {
        not_applied.push("cycle.* (except controller)");
    }
    if new.realtime != current.realtime {
        not_applied.push("realtime.*");
    }
    if new.service != current.service {
        not_applied.push("service.*");
    }
    let generation = *requested + 1;
    if let Err(e) = new.profile_set() {
        return refuse(e.to_string());
    }
    let r = Reload { setup: new.cycle_setup(), generation };
    if shared.reloads.push(r).is_err() {
        return refuse("too many reloads pending; try again".into());
    }
    *requested = generation;
    let epw_not_applied = not_applied.join(", ");
    tracing::info!(
        message_id = journal::RELOAD_REQUESTED,
        epw_generation = generation,
        epw_not_applied,
        "reload {generation}: params, shaping, clf, supervisor and cycle.controller will apply at the next standstill"
    );
    if !not_applied.is_empty() {
        tracing::warn!("reload {generation}: not applied (restart needed): {epw_not_applied}");
    }
    current.params = new.params;
    current.shaping = new.shaping;
    current.profiles = new.profiles;
    current.battery = new.battery;
    current.clf = new.clf;
    current.supervisor = new.supervisor;
    current.cycle.controller = new.cycle.controller;
    Ok(generation)
}
