//! `epw replay`: a recorded drive run again through the real scan cycle.
//! The inbound frames of a candump log (joystick, feedback, inclinometer,
//! stop: what epwd's receive filter takes) are fed to a [`ScanCycle`] in
//! the order and the cycles in which the recorded epwd read them, each
//! cycle at its recorded period; its VoltageCommands are compared with the
//! recorded ones, frame for frame. With the recording's configuration they
//! agree exactly; with another, the report says where and by how much they
//! differ: the regression test of a controller change against a recorded
//! drive.
//!
//! How the recording is read:
//! - each VoltageCommand in the log is one cycle of the recorded epwd, at
//!   period `k = round((t − t₀) / T)` after the first (epwd's cycle time is
//!   its deadline's, `k T`; `daemon/src/runner.rs`);
//! - a cycle read the inbound frames logged after the previous cycle's
//!   command and before its own. That is exact when no frame reaches the
//!   bus while epwd is between reading and sending: the emulator keeps its
//!   frames a fifth of a period after epwd's (`epw_rt::grid_start_ns`); a
//!   real chair's drives are not phase-locked, and frames logged within
//!   [`CLOSE_S`] before a command are counted as `close_to_reading`;
//! - requests from outside the bus (a socket reset, a reload, SIGTERM)
//!   are not in a candump log: after one, the runs part (reported as the
//!   first difference).

use anyhow::{Context, Result, bail};
use can_bus::{Bus, Received, RecvError, SendError};
use can_proto::defs::{self, Node};
use can_proto::{Frame, VoltageCommand};
use epw_cycle::cycle::TimingInput;
use epwd::service::DaemonConfig;
use std::collections::VecDeque;

/// The replay's bus: the log's frames with their stamps in, the cycle's
/// frames out.
struct ReplayBus {
    inbound: VecDeque<(Frame, i64)>,
    last_stamp_ns: Option<i64>,
    sent: Vec<Frame>,
}

impl Bus for ReplayBus {
    fn try_recv(&mut self) -> Result<Option<Received>, RecvError> {
        Ok(self.inbound.pop_front().map(|(f, s)| {
            self.last_stamp_ns = Some(s);
            Received::Frame(f)
        }))
    }

    fn try_send(&mut self, frame: &Frame) -> Result<(), SendError> {
        self.sent.push(*frame);
        Ok(())
    }

    fn rx_stamp_ns(&self) -> Option<i64> {
        self.last_stamp_ns
    }
}

/// A log time as whole microseconds in ns (a candump log's resolution).
fn stamp_ns(t_s: f64) -> i64 {
    (t_s * 1e6).round() as i64 * 1000
}

/// Frames logged this close before a command may have reached the socket
/// after the cycle had read it, s.
pub const CLOSE_S: f64 = 50e-6;

/// One cycle whose command differs (the type the MCAP writer takes too).
pub use epw_mcap::Difference;

/// What a replay found.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Report {
    /// Cycles replayed (recorded VoltageCommands).
    pub cycles: u64,
    /// Whose command frame was identical, byte for byte.
    pub identical: u64,
    /// Whose frame differed.
    pub differing: u64,
    /// Of those, with a different Enable.
    pub enable_differs: u64,
    /// The largest voltage difference `[R, L]`, V.
    pub max_abs_difference_v: [f64; 2],
    /// The RMS voltage difference `[R, L]`, V.
    pub rms_difference_v: [f64; 2],
    /// The first differing cycle's log time, s.
    pub first_difference_s: Option<f64>,
    /// Inbound frames fed.
    pub inbound_frames: u64,
    /// Inbound frames logged within `CLOSE_S` before a command (not at
    /// its very time: the simulator's logs stamp a whole cycle alike).
    pub close_to_reading: u64,
    /// Periods with no recorded command (overruns, or frames candump lost).
    pub skipped_periods: u64,
    /// The log begins with epwd's first command (alive counter 0 with
    /// Enable off); otherwise the replay starts cold in a running drive.
    pub from_start: bool,
    /// Lines that were not frames.
    pub bad_lines: u64,
    /// Commands in a period that already had one (epwd's last zero at
    /// exit), not compared.
    pub extra_commands: u64,
}

/// Replays the log text with `cfg`, calling `on_difference` for each cycle
/// whose command differs.
pub fn replay(text: &str, cfg: &DaemonConfig, mut on_difference: impl FnMut(&Difference)) -> Result<Report> {
    let mut consumed: Vec<u16> = defs::consumed_by(&[Node::Epwd]).map(|m| m.id).collect();
    consumed.sort_unstable();
    let mut entries: Vec<(f64, Frame)> = Vec::new();
    let mut report = Report::default();
    for line in text.lines() {
        if line.trim().is_empty() {
            continue;
        }
        match can_proto::log::parse_line(line) {
            Ok(l) => match (l.timestamp_s, l.frame.to_frame()) {
                (Some(t), Some(f)) => entries.push((t, f)),
                (None, _) => bail!("a line without a timestamp: replay needs `candump -l` or `-L` logs"),
                _ => {}
            },
            Err(_) => report.bad_lines += 1,
        }
    }
    let cmd_id = defs::VOLTAGE_COMMAND.id;
    let first = entries.iter().find(|(_, f)| f.id == cmd_id).context("the log has no VoltageCommand: was epwd on the bus?")?;
    let t0 = first.0;
    report.from_start = VoltageCommand::decode(&first.1).is_ok_and(|c| c.counter == 0 && !c.enable);
    let period_s = cfg.cycle.period_s();
    let mut bus = ReplayBus { inbound: VecDeque::with_capacity(64), last_stamp_ns: None, sent: Vec::with_capacity(8) };
    let period_ns = (cfg.cycle.period_ms * 1e6).round() as i64;
    let mut cycle = cfg.scan_cycle();
    let mut last_k: Option<u64> = None;
    let mut sq = [0.0f64; 2];
    for (t, f) in &entries {
        if f.id != cmd_id {
            // Frames before epwd's first command are read by its first cycle.
            if consumed.binary_search(&f.id).is_ok() {
                bus.inbound.push_back((*f, stamp_ns(*t)));
                report.inbound_frames += 1;
            }
            continue;
        }
        let k = ((t - t0) / period_s).round().max(0.0) as u64;
        if let Some(p) = last_k {
            if k <= p {
                // A second command in one period: epwd's last zero at exit
                // (sent after its final cycle), or another controller.
                report.extra_commands += 1;
                if report.extra_commands > 3 {
                    bail!(
                        "VoltageCommands more often than one per period at {t:.6} s: another controller on the bus, or the wrong period ({} ms)",
                        cfg.cycle.period_ms
                    );
                }
                continue;
            }
            report.skipped_periods += k - p - 1;
        }
        last_k = Some(k);
        let now_s = k as f64 * cfg.cycle.period_ms * 1e-3;
        // The deadline's wall-clock time: the whole period the command went
        // out in (epwd's deadlines are whole periods of the wall clock, and
        // its command leaves within the period: `epw_rt::Grid`).
        let c = stamp_ns(*t);
        let deadline_wall_ns = (c + period_ns / 10).div_euclid(period_ns) * period_ns;
        cycle.step(&mut bus, now_s, TimingInput { deadline_wall_ns: Some(deadline_wall_ns), ..TimingInput::default() });
        // The cycle's own frames: its command, and what else it sends.
        let replayed = bus.sent.iter().rev().find(|o| o.id == cmd_id).copied();
        bus.sent.clear();
        report.cycles += 1;
        let Some(r) = replayed else { bail!("the cycle sent no VoltageCommand at {t:.6} s") };
        if r == *f {
            report.identical += 1;
            continue;
        }
        report.differing += 1;
        report.first_difference_s.get_or_insert(*t);
        let (a, b) = (VoltageCommand::decode(f).ok(), VoltageCommand::decode(&r).ok());
        let d = Difference {
            t_s: *t,
            cycle: k,
            recorded_v: a.map_or([f64::NAN; 2], |c| if c.enable { c.voltage_v } else { [0.0; 2] }),
            replayed_v: b.map_or([f64::NAN; 2], |c| if c.enable { c.voltage_v } else { [0.0; 2] }),
            enable: [a.is_some_and(|c| c.enable), b.is_some_and(|c| c.enable)],
        };
        if d.enable[0] != d.enable[1] {
            report.enable_differs += 1;
        }
        for w in 0..2 {
            let dv = (d.recorded_v[w] - d.replayed_v[w]).abs();
            report.max_abs_difference_v[w] = report.max_abs_difference_v[w].max(dv);
            sq[w] += dv * dv;
        }
        on_difference(&d);
    }
    // Frames close to a reading: within CLOSE_S before the next command.
    let mut next_cmd = f64::INFINITY;
    for (t, f) in entries.iter().rev() {
        if f.id == cmd_id {
            next_cmd = *t;
        } else if consumed.binary_search(&f.id).is_ok() && next_cmd - t < CLOSE_S && next_cmd > *t {
            // (A frame stamped with the command's own time is the lockstep
            // simulator's log, where the log's order is the reading's.)
            report.close_to_reading += 1;
        }
    }
    if report.cycles > 0 {
        report.rms_difference_v = sq.map(|s| (s / report.cycles as f64).sqrt());
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::lockstep::{DaemonSetup, Lockstep};
    use epw_control::ControllerKind;

    /// A run of the lockstep simulator written as a candump log.
    fn recorded(s: &crate::sim::Scenario, secs: f64) -> String {
        let mut ls =
            Lockstep::with_setup(s, DaemonSetup::for_scenario(s, ControllerKind::ClfObserver), epw_plant::PlantConfig::default()).unwrap();
        ls.tap();
        let mut log = String::new();
        for _ in 0..(secs / ls.period_s()) as usize {
            let t = ls.t_s;
            ls.step();
            ls.drain_tap(|f| {
                can_proto::log::write_line(&mut log, t, "vcan0", f).unwrap();
                log.push('\n');
            });
        }
        log
    }

    fn paper() -> crate::sim::Scenario {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/paper-4deg.toml");
        crate::sim::Scenario::load(&p).unwrap()
    }

    fn config_of(s: &crate::sim::Scenario) -> DaemonConfig {
        let mut c = DaemonConfig::load(None).unwrap();
        let d = DaemonSetup::for_scenario(s, ControllerKind::ClfObserver);
        c.cycle = d.cycle;
        c.supervisor = d.supervisor;
        c.params = s.params;
        c.shaping = s.shaping;
        c.clf = s.clf;
        c
    }

    #[test]
    fn a_recorded_run_replays_exactly_with_its_config_and_differs_with_another() {
        let s = paper();
        let log = recorded(&s, 12.0);
        let cfg = config_of(&s);
        let r = replay(&log, &cfg, |_| {}).unwrap();
        assert!(r.from_start && r.cycles == 12_000 && r.inbound_frames > 20_000, "{r:?}");
        assert_eq!((r.identical, r.differing, r.skipped_periods), (12_000, 0, 0), "{r:?}");
        // Another tuning: C1 halved.
        let mut other = cfg.clone();
        other.params.c1_per_s *= 0.5;
        let mut diffs = Vec::new();
        let r = replay(&log, &other, |d| diffs.push(*d)).unwrap();
        assert!(r.differing > 1000 && r.first_difference_s.is_some(), "{r:?}");
        assert!(r.max_abs_difference_v.iter().all(|v| *v > 0.0 && *v < 24.0), "{r:?}");
        assert_eq!(diffs.len() as u64, r.differing);
    }

    #[test]
    fn bad_logs_are_refused_with_a_reason() {
        let cfg = DaemonConfig::load(None).unwrap();
        assert!(replay("", &cfg, |_| {}).unwrap_err().to_string().contains("no VoltageCommand"));
        assert!(replay("vcan0 020#00\n", &cfg, |_| {}).unwrap_err().to_string().contains("timestamp"));
        let many: String = (0..6).map(|i| format!("({:.6}) vcan0 020#000000000000\n", i as f64 * 1e-4)).collect();
        assert!(replay(&many, &cfg, |_| {}).unwrap_err().to_string().contains("more often than one per period"));
    }
}
