//! What the cycle reports, off the real-time thread: its events into the
//! journal, changes of profile, battery level and inhibit into the
//! journal, and every fault with the cycles before it into the black box.

use super::blackbox;
use super::journal;
use super::status::inhibit_names;
use crate::runner::{self, CycleSnapshot, Event, RtShared};
use can_proto::{FaultCode, SupervisorState};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};

/// The black box's sink: the last cycles, kept here, and where faults go.
pub struct FaultSink {
    recent: VecDeque<runner::CycleTrace>,
    fault_log: Option<(PathBuf, u64)>,
    /// The configuration file's SHA-256 as last loaded, for each record.
    pub config_sha256: String,
}

impl FaultSink {
    /// A sink writing to `fault_log` (capped at its size), or only logging.
    pub fn new(fault_log: Option<(PathBuf, u64)>, config_sha256: String) -> FaultSink {
        FaultSink { recent: VecDeque::with_capacity(blackbox::CYCLES_KEPT + 64), fault_log, config_sha256 }
    }

    /// Takes the cycle's newest rows and events: each event to the
    /// journal, each fault with its cycles to the fault log (on a blocking
    /// task while the service runs: the write is fsynced; in place at the
    /// end).
    pub fn drain(&mut self, shared: &RtShared, s: &CycleSnapshot, profile_names: &[String], in_place: bool) {
        drain_recent(shared, &mut self.recent);
        while let Some(e) = shared.events.pop() {
            log_event(&e);
            if let Some((path, max)) = &self.fault_log
                && let Some(record) = fault_record(&e, &self.recent, s, profile_names, &self.config_sha256)
            {
                if in_place {
                    write_fault(path, &record, *max);
                } else {
                    let (path, max) = (path.clone(), *max);
                    tokio::task::spawn_blocking(move || write_fault(&path, &record, max));
                }
            }
        }
    }
}

fn log_event(e: &Event) {
    match *e {
        Event::Transition { t_s: epw_t_s, transition: t } => {
            let (epw_from, epw_to, epw_cause) = (t.from.name(), t.to.name(), t.cause.name());
            if t.to == SupervisorState::Fault {
                let epw_fault_code = t.cause.code();
                tracing::error!(
                    message_id = journal::FAULT,
                    epw_t_s,
                    epw_from,
                    epw_to,
                    epw_cause,
                    epw_fault_code,
                    "supervisor: {epw_from} -> {epw_to} ({epw_cause})"
                );
            } else if t.cause != FaultCode::None {
                tracing::warn!(
                    message_id = journal::TRANSITION,
                    epw_t_s,
                    epw_from,
                    epw_to,
                    epw_cause,
                    "supervisor: {epw_from} -> {epw_to} ({epw_cause})"
                );
            } else {
                tracing::info!(
                    message_id = journal::TRANSITION,
                    epw_t_s,
                    epw_from,
                    epw_to,
                    epw_cause,
                    "supervisor: {epw_from} -> {epw_to}"
                );
            }
        }
        Event::Overrun { t_s: epw_t_s, exec_us: epw_exec_us } => {
            tracing::warn!(
                message_id = journal::OVERRUN,
                epw_t_s,
                epw_exec_us,
                "scan cycle overran its period ({epw_exec_us:.0} µs of work)"
            )
        }
        Event::ReloadApplied { t_s: epw_t_s, generation: epw_generation } => tracing::info!(
            message_id = journal::RELOAD_APPLIED,
            epw_t_s,
            epw_generation,
            "reload {epw_generation}: parameters applied at standstill"
        ),
    }
}

/// Moves the cycle's newest rows into the service's window.
fn drain_recent(shared: &RtShared, recent: &mut std::collections::VecDeque<runner::CycleTrace>) {
    while let Some(r) = shared.recent.pop() {
        if recent.len() >= blackbox::CYCLES_KEPT + 64 {
            recent.pop_front();
        }
        recent.push_back(r);
    }
}

/// The black-box record of a transition into Fault: the transition and the
/// cycles up to it (at most 200).
fn fault_record(
    e: &Event,
    recent: &std::collections::VecDeque<runner::CycleTrace>,
    s: &CycleSnapshot,
    profile_names: &[String],
    config_sha256: &str,
) -> Option<blackbox::FaultRecord> {
    let Event::Transition { t_s, transition: t } = *e else { return None };
    if t.to != SupervisorState::Fault {
        return None;
    }
    let upto: Vec<&runner::CycleTrace> = recent.iter().filter(|r| r.t_s <= t_s + 1e-9).collect();
    let from = upto.len().saturating_sub(blackbox::CYCLES_KEPT);
    Some(blackbox::FaultRecord {
        time_unix_s: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0),
        t_s,
        from: t.from.name().into(),
        to: t.to.name().into(),
        cause: t.cause.name().into(),
        fault_code: t.cause.code(),
        cycles: upto[from..].iter().map(|r| blackbox::CycleSample::from(*r)).collect(),
        battery_v: s.battery_v.is_finite().then_some(s.battery_v),
        battery_level: s.battery_level.name().into(),
        profile: profile_names.get(s.profile).cloned().unwrap_or_else(|| format!("#{}", s.profile)),
        inhibit: s.inhibit.names().map(str::to_string).collect(),
        version: crate::provenance::VERSION.into(),
        commit: crate::provenance::COMMIT.into(),
        config_sha256: config_sha256.into(),
        drive: (t.cause == can_proto::FaultCode::DriveFault)
            .then_some(s.drives.as_ref())
            .flatten()
            .and_then(|d| d.fault.or(d.last_fault).map(|(k, f)| blackbox::DriveFaultRecord::of(k, d.nodes[k], &f))),
    })
}

fn write_fault(path: &Path, record: &blackbox::FaultRecord, max_bytes: u64) {
    match blackbox::append(path, record, max_bytes) {
        Ok(0) => {}
        Ok(torn) => tracing::warn!("fault log {}: cut off a torn tail of {torn} bytes before appending", path.display()),
        Err(e) => tracing::error!("cannot write the fault log {}: {e:#}", path.display()),
    }
}

/// Journal entries when the active profile, the battery's level or the
/// inhibit inputs change (the first call only remembers them).
pub fn log_drive_changes(
    s: &CycleSnapshot,
    last: &mut Option<(usize, can_proto::BatteryLevel, can_proto::InhibitFlags)>,
    names: &[String],
) {
    let now = (s.profile, s.battery_level, s.inhibit);
    let Some(before) = last.replace(now) else { return };
    if before.0 != now.0 {
        let epw_profile = names.get(now.0).map(String::as_str).unwrap_or("?");
        let epw_number = now.0 as u64;
        tracing::info!(message_id = journal::PROFILE, epw_profile, epw_number, "drive profile {epw_profile} (#{epw_number})");
    }
    if before.1 != now.1 {
        let (epw_level, epw_battery_v, epw_speed_ratio) = (now.1.name(), s.battery_filtered_v, s.speed_fraction);
        let msg = format!("battery {epw_level}: {epw_battery_v:.2} V open circuit, speeds at {:.0} %", 100.0 * epw_speed_ratio);
        match now.1 {
            can_proto::BatteryLevel::Low | can_proto::BatteryLevel::Limp | can_proto::BatteryLevel::Critical => {
                tracing::warn!(message_id = journal::BATTERY, epw_level, epw_battery_v, epw_speed_ratio, "{msg}")
            }
            _ => tracing::info!(message_id = journal::BATTERY, epw_level, epw_battery_v, epw_speed_ratio, "{msg}"),
        }
    }
    if before.2 != now.2 {
        let epw_inhibit = inhibit_names(&now.2);
        if epw_inhibit.is_empty() {
            tracing::info!(message_id = journal::INHIBIT, epw_inhibit, "drive inhibit cleared");
        } else {
            tracing::warn!(message_id = journal::INHIBIT, epw_inhibit, "drive inhibited: {epw_inhibit}");
        }
    }
}
