//! The status socket: a Unix socket, one line in (a command), one JSON
//! document out. The command is parsed into [`StatusCommand`] first; each
//! has its own handler. The client side (`epwd status`, `reset`, `reload`,
//! `profile`) is [`query`].

use super::access::{self, Need, Policy};
use super::{blackbox, journal, metrics};
use crate::runner::{self, CycleSnapshot, RtShared};
use anyhow::{Context, Result};
use can_proto::FaultCode;
use serde_json::json;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::sync::{mpsc, oneshot, watch};

/// A line the status socket understands.
#[derive(Debug, Clone, PartialEq)]
pub enum StatusCommand {
    /// `status` (or an empty line): the status document.
    Status,
    /// `metrics`: the OpenMetrics exposition.
    Metrics,
    /// `faults`: the black box's records (the rotated file's first).
    Faults,
    /// `reset`: ask the supervisor to clear a latched fault.
    Reset,
    /// `profile NAME`: change the drive profile at standstill.
    Profile(String),
    /// `control attendant|user`: pass driving to the attendant's joystick
    /// or back to the user's, at standstill.
    Control {
        /// To the attendant (else to the user).
        attendant: bool,
    },
    /// `reload [SECONDS]`: reload the file and wait up to SECONDS (0 to
    /// 3600, default [`RELOAD_WAIT_S`]) for the cycle to apply it.
    Reload {
        /// How long to wait for standstill, s.
        wait_s: f64,
    },
}

/// How long the socket's `reload` waits for standstill unless told.
pub const RELOAD_WAIT_S: f64 = 60.0;

impl StatusCommand {
    /// Parses one line; the error is the reply's `error`.
    pub fn parse(line: &str) -> Result<StatusCommand, String> {
        let line = line.trim();
        let (word, rest) = line.split_once(char::is_whitespace).map_or((line, ""), |(w, r)| (w, r.trim()));
        match word {
            "status" | "" if rest.is_empty() => Ok(StatusCommand::Status),
            "metrics" if rest.is_empty() => Ok(StatusCommand::Metrics),
            "faults" if rest.is_empty() => Ok(StatusCommand::Faults),
            "reset" if rest.is_empty() => Ok(StatusCommand::Reset),
            "profile" => Ok(StatusCommand::Profile(rest.to_string())),
            "control" => match rest {
                "attendant" => Ok(StatusCommand::Control { attendant: true }),
                "user" => Ok(StatusCommand::Control { attendant: false }),
                _ => Err(format!("bad control command {line:?}: control attendant|user")),
            },
            "reload" => match if rest.is_empty() { Some(RELOAD_WAIT_S) } else { rest.parse::<f64>().ok() } {
                Some(wait_s) if wait_s.is_finite() && wait_s >= 0.0 => Ok(StatusCommand::Reload { wait_s: wait_s.min(3600.0) }),
                _ => Err(format!("bad reload command {line:?}: reload [seconds to wait, 0 to 3600]")),
            },
            _ => Err(format!(
                "unknown command {line:?}; use status, metrics, faults, reset, profile NAME, control attendant|user or reload [seconds]"
            )),
        }
    }

    /// Its word, as a refusal names it.
    pub fn word(&self) -> &'static str {
        match self {
            StatusCommand::Status => "status",
            StatusCommand::Metrics => "metrics",
            StatusCommand::Faults => "faults",
            StatusCommand::Reset => "reset",
            StatusCommand::Profile(_) => "profile",
            StatusCommand::Control { .. } => "control",
            StatusCommand::Reload { .. } => "reload",
        }
    }

    /// What it needs of its caller (`access`).
    pub fn need(&self) -> Need {
        match self {
            StatusCommand::Status | StatusCommand::Metrics | StatusCommand::Faults => Need::Read,
            StatusCommand::Reset | StatusCommand::Profile(_) | StatusCommand::Control { .. } | StatusCommand::Reload { .. } => {
                Need::Control
            }
        }
    }
}

/// A reload asked for by the socket: the service answers with its
/// generation or why it was refused.
pub type ReloadAsk = oneshot::Sender<Result<u64, String>>;

/// What a connection's handlers read: taken when it is accepted.
pub struct Connection {
    /// The cycle's snapshot then.
    pub snapshot: CycleSnapshot,
    /// What the cycle shares.
    pub shared: Arc<RtShared>,
    /// What the real-time set-up achieved.
    pub realtime: runner::RtReport,
    /// The cycle's period, ms.
    pub period_ms: f64,
    /// The profiles' names, in order.
    pub profile_names: Arc<Vec<String>>,
    /// The configuration file's SHA-256 as last loaded.
    pub config_sha256: String,
    /// Reloads requested and applied, by the service's own count.
    pub reloads: (u64, u64),
    /// Who may ask what.
    pub policy: Arc<Policy>,
    /// Commands refused for their caller's credentials, since start.
    pub access_refused: Arc<std::sync::atomic::AtomicU64>,
    /// The black-box fault log, if any.
    pub fault_log: Option<std::path::PathBuf>,
    /// Where a reload is asked for.
    pub reload_tx: mpsc::Sender<ReloadAsk>,
    /// The generation the cycle has applied.
    pub applied_rx: watch::Receiver<u64>,
}

/// Serves one connection: one command line in (within 2 s), one reply out.
pub async fn serve(stream: tokio::net::UnixStream, mut ctx: Connection) {
    let peer = access::peer_of(&stream);
    let (r, mut w) = stream.into_split();
    let mut line = String::new();
    let mut reader = BufReader::new(r);
    let reply = match tokio::time::timeout(Duration::from_secs(2), reader.read_line(&mut line)).await {
        Ok(Ok(_)) => match StatusCommand::parse(&line) {
            Ok(cmd) => match admit(&ctx, &peer, &cmd) {
                Ok(()) => answer(cmd, &mut ctx).await,
                Err(e) => json!({ "error": e, "refused": "access" }),
            },
            Err(e) => json!({ "error": e }),
        },
        _ => json!({"error": "no command received"}),
    };
    let _ = w.write_all(format!("{reply}\n").as_bytes()).await;
}

/// The access check: a refusal is counted and journalled (ACCESS_REFUSED).
fn admit(ctx: &Connection, peer: &std::io::Result<access::Peer>, cmd: &StatusCommand) -> Result<(), String> {
    let verdict = match peer {
        Ok(p) => ctx.policy.allows(p, cmd.need(), cmd.word()),
        Err(e) => Err(format!("permission denied: the caller's credentials cannot be read ({e})")),
    };
    if let Err(e) = &verdict {
        ctx.access_refused.fetch_add(1, Ordering::Relaxed);
        let (epw_uid, epw_pid) = peer.as_ref().map_or((u32::MAX, 0), |p| (p.uid, p.pid));
        let epw_command = cmd.word();
        let epw_need = cmd.need().name();
        tracing::warn!(message_id = journal::ACCESS_REFUSED, epw_uid, epw_pid, epw_command, epw_need, "{e}");
    }
    verdict
}

/// The reply to one command.
async fn answer(cmd: StatusCommand, ctx: &mut Connection) -> serde_json::Value {
    match cmd {
        StatusCommand::Status => status(ctx),
        StatusCommand::Metrics => {
            let refused = ctx.access_refused.load(Ordering::Relaxed);
            json!({"openmetrics": metrics::openmetrics(&ctx.snapshot, ctx.period_ms, &ctx.profile_names, refused),
                   "prometheus": metrics::prometheus(&ctx.snapshot, ctx.period_ms, &ctx.profile_names, refused)})
        }
        StatusCommand::Faults => faults(ctx.fault_log.clone()).await,
        StatusCommand::Reset => reset(ctx),
        StatusCommand::Profile(name) => select_profile(&ctx.shared, &ctx.snapshot, &ctx.profile_names, &name).await,
        StatusCommand::Control { attendant } => pass_control(&ctx.shared, attendant).await,
        StatusCommand::Reload { wait_s } => reload_and_wait(&ctx.reload_tx, &mut ctx.applied_rx, wait_s).await,
    }
}

/// `status`: the document, with the profile from the cycle's own atomic
/// (the snapshot may be up to 10 ms old: a `profile` that just answered is
/// what `status` says next) and the reloads by the service's count.
fn status(ctx: &Connection) -> serde_json::Value {
    let names = &ctx.profile_names;
    let mut v = status_json(&ctx.snapshot, &ctx.realtime, ctx.period_ms, names);
    let p = ctx.shared.profile_active.load(Ordering::Acquire) as usize;
    v["profile"] = json!(names.get(p).cloned().unwrap_or_else(|| format!("#{p}")));
    let (requested, applied) = ctx.reloads;
    v["reloads"] = json!({"requested": requested, "applied": applied});
    // Pending from the service's own count, not the cycle's snapshot
    // (published every 10 ms, so it may lag).
    v["reload_pending"] = json!(requested > applied);
    v["access_refused"] = json!(ctx.access_refused.load(Ordering::Relaxed));
    v["control"] = json!(if ctx.shared.attendant_control.load(Ordering::Acquire) { "attendant" } else { "user" });
    v["provenance"] =
        json!({"version": crate::provenance::VERSION, "commit": crate::provenance::COMMIT, "config_sha256": ctx.config_sha256});
    v
}

/// `faults`: the black box's records, oldest first, read off the runtime's
/// threads (`epwd faults` for a user who may not read the file itself).
async fn faults(path: Option<std::path::PathBuf>) -> serde_json::Value {
    let Some(path) = path else { return json!({"error": "this epwd keeps no fault log ([service] fault_log is \"\")"}) };
    let read =
        tokio::task::spawn_blocking(move || blackbox::read_all(&path).map(|(records, torn)| (records, torn, path.display().to_string())))
            .await;
    match read {
        Ok(Ok((records, torn, file))) => json!({"file": file, "records": records, "warnings": torn}),
        Ok(Err(e)) => json!({"error": format!("{e:#}")}),
        Err(e) => json!({"error": format!("reading the fault log failed: {e}")}),
    }
}

/// `reset`: asks the supervisor; it clears a fault only at neutral and with
/// the cause gone.
fn reset(ctx: &Connection) -> serde_json::Value {
    ctx.shared.reset.store(true, Ordering::Release);
    let s = &ctx.snapshot;
    json!({"reset": "requested", "state": s.state.name(), "fault": s.fault.name(),
           "note": "accepted only with the joystick at neutral and the cause gone"})
}

fn fault_names(counts: &[u32; epw_cycle::supervisor::FAULT_CODES]) -> serde_json::Map<String, serde_json::Value> {
    counts
        .iter()
        .enumerate()
        .filter(|(_, c)| **c > 0)
        .filter_map(|(i, c)| FaultCode::from_code(i as u8).map(|f| (f.name().to_string(), json!(c))))
        .collect()
}

/// The inhibit inputs set, comma separated (empty: none).
pub fn inhibit_names(i: &can_proto::InhibitFlags) -> String {
    i.names().collect::<Vec<_>>().join(",")
}

/// The status document `epwd status` prints; `profile_names` are the
/// configured profiles', in order.
pub fn status_json(s: &CycleSnapshot, realtime: &runner::RtReport, period_ms: f64, profile_names: &[String]) -> serde_json::Value {
    let num = |v: f64| if v.is_finite() { json!(v) } else { serde_json::Value::Null };
    json!({
        "state": s.state.name(),
        "fault": s.fault.name(),
        "profile": profile_names.get(s.profile).cloned().unwrap_or_else(|| format!("#{}", s.profile)),
        "profiles": profile_names,
        "inhibit": s.inhibit.names().collect::<Vec<_>>(),
        "battery": {
            "level": s.battery_level.name(),
            "voltage_v": num(s.battery_v),
            "filtered_voltage_v": num(s.battery_filtered_v),
            "open_circuit_v": num(s.battery_ocv_v),
            "resistance_ohm": num(s.battery_resistance_ohm),
            "speed_ratio": s.speed_fraction,
        },
        "envelope": {
            "beyond": s.envelope.beyond,
            "speed_cap_forward_m_s": num(s.envelope.speed_cap_m_s[0]),
            "speed_cap_reverse_m_s": num(s.envelope.speed_cap_m_s[1]),
            "accel_cap_m_s2": num(s.envelope.accel_cap_m_s2),
        },
        "windings": {
            "temp_c": s.winding_temp_c.map(num),
            "current_limit_a": s.current_limit_a.map(num),
        },
        "uptime_s": s.t_s,
        "faults_raised": fault_names(&s.fault_counts),
        "counters": s.counters,
        "rejected_frames": s.counters.rejected(),
        "e2e_error_bucket": s.e2e_bucket,
        "cycle": {
            "period_ms": period_ms,
            "cycles": s.counters.cycles,
            "overruns": s.overruns,
            "overrun_streak": s.overrun_streak,
            "wakeup_latency_us": s.latency.summary(),
            "execution_time_us": s.exec.summary(),
        },
        "realtime": realtime,
        "command": { "voltage_v": s.voltage_v, "enable": s.enable },
        "wheel_speed_rad_s": s.omega_rad_s,
        "reference_rad_s": s.reference_rad_s,
        "events_dropped": s.events_dropped,
        "reload_pending": s.reload_pending,
        "drives": s.drives.map(|d| {
            let fault = |f: Option<(usize, epw_cycle::cia402::DriveFault)>| {
                f.map(|(k, f)| serde_json::to_value(super::blackbox::DriveFaultRecord::of(k, d.nodes[k], &f)).unwrap_or_default())
            };
            json!({
                "protocol": "cia402",
                "nodes": d.nodes,
                "state402": d.state402.map(|s| s.map(|s| format!("{s:?}"))),
                "nmt": d.nmt.map(|s| s.map(|s| format!("{s:?}"))),
                "fault": fault(d.fault),
                "last_fault": fault(d.last_fault),
                "rejected_frames": d.rejected,
            })
        }),
        "seat": s.seat.map(|r| {
            let x = &r.sense;
            json!({
                "angle_deg": x.angle_deg.map(|a| json!({"tilt": a[0], "recline": a[1], "legs": a[2], "lift": a[3]})),
                "speed_cap_m_s": num(x.cap_m_s),
                "locked": x.locked,
                "silent": x.silent,
                "implausible": x.implausible.map(|f| f.name()),
                "moving": r.moves.iter().any(|m| *m != can_proto::SeatMove::Stop),
            })
        }),
    })
}

/// The socket's `profile NAME`: refused at once unless the chair is at
/// standstill; else asks the loop and waits (up to 1 s) until the cycle has
/// applied it or refused it.
async fn select_profile(shared: &RtShared, s: &CycleSnapshot, names: &[String], name: &str) -> serde_json::Value {
    let Some(i) = names.iter().position(|n| n == name) else {
        return json!({"error": format!("no profile {name:?}; the profiles are {}", names.join(", "))});
    };
    let standstill = epw_cycle::supervisor::holds_still(s.state) && s.reference_rad_s == [0.0; 2];
    if !standstill {
        return json!({"error": format!("the profile changes only at standstill (the chair is {})", s.state.name()), "profile": names.get(s.profile)});
    }
    let refused_before = shared.profile_refused.load(Ordering::Acquire);
    shared.profile_request.store(i as u64 + 1, Ordering::Release);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(1);
    while tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
        if shared.profile_refused.load(Ordering::Acquire) > refused_before {
            return json!({"error": "the chair moved before the profile could change: only at standstill"});
        }
        if shared.profile_active.load(Ordering::Acquire) == i as u64 && shared.profile_request.load(Ordering::Acquire) == 0 {
            return json!({"profile": name, "number": i});
        }
    }
    json!({"error": "the scan cycle did not answer within 1 s"})
}

/// The socket's `control attendant|user`: asks the cycle, which passes
/// control only at standstill with the receiving joystick heard and
/// centred; waits up to 1 s for its answer.
async fn pass_control(shared: &RtShared, attendant: bool) -> serde_json::Value {
    let who = if attendant { "attendant" } else { "user" };
    if shared.attendant_control.load(Ordering::Acquire) == attendant {
        return json!({"control": who});
    }
    let refused_before = shared.control_refused.load(Ordering::Acquire);
    shared.control_request.store(if attendant { 2 } else { 1 }, Ordering::Release);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(1);
    while tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(5)).await;
        if shared.control_refused.load(Ordering::Acquire) > refused_before {
            return json!({"error": format!("control passes only at standstill, with the {who}'s joystick heard and centred (and no autonomy driving)")});
        }
        if shared.attendant_control.load(Ordering::Acquire) == attendant && shared.control_request.load(Ordering::Acquire) == 0 {
            return json!({"control": who});
        }
    }
    json!({"error": "the scan cycle did not answer within 1 s"})
}

/// The socket's `reload`: asks the loop for a reload, then waits up to
/// `wait_s` for the cycle to apply it at standstill.
async fn reload_and_wait(reload_tx: &mpsc::Sender<ReloadAsk>, applied: &mut watch::Receiver<u64>, wait_s: f64) -> serde_json::Value {
    let (tx, rx) = oneshot::channel();
    if reload_tx.send(tx).await.is_err() {
        return json!({"reload": "refused", "error": "epwd is stopping"});
    }
    let generation = match rx.await {
        Ok(Ok(g)) => g,
        Ok(Err(e)) => return json!({"reload": "refused", "error": e}),
        Err(_) => return json!({"reload": "refused", "error": "epwd is stopping"}),
    };
    match tokio::time::timeout(Duration::from_secs_f64(wait_s), applied.wait_for(|a| *a >= generation)).await {
        Ok(Ok(_)) => json!({"reload": "applied", "generation": generation}),
        _ => json!({"reload": "pending", "generation": generation,
                    "note": "not yet applied: it applies at the next standstill"}),
    }
}

/// Binds the status socket, open to every local user (`0666`): who may do
/// what is judged per command from the caller's credentials (`access`).
pub fn bind_status_socket(path: &Path) -> Result<tokio::net::UnixListener> {
    use std::os::unix::fs::PermissionsExt;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    if path.exists() {
        std::fs::remove_file(path).with_context(|| format!("cannot remove stale {}", path.display()))?;
    }
    let l = tokio::net::UnixListener::bind(path).with_context(|| format!("cannot bind status socket {}", path.display()))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o666))?;
    Ok(l)
}

/// Asks a running daemon over its status socket (`status`, `metrics`,
/// `reset`).
pub fn query(socket: &Path, command: &str) -> Result<serde_json::Value> {
    query_timeout(socket, command, Duration::from_secs(5))
}

/// As [`query`], waiting up to `timeout` for the reply (`reload` waits for
/// standstill).
pub fn query_timeout(socket: &Path, command: &str, timeout: Duration) -> Result<serde_json::Value> {
    use std::io::{BufRead, Write};
    let mut s = std::os::unix::net::UnixStream::connect(socket)
        .with_context(|| format!("cannot connect to {} (is epwd running?)", socket.display()))?;
    s.set_read_timeout(Some(timeout))?;
    s.write_all(command.as_bytes())?;
    s.write_all(b"\n")?;
    let mut line = String::new();
    std::io::BufReader::new(s).read_line(&mut line)?;
    serde_json::from_str(&line).with_context(|| format!("bad reply from epwd: {line:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CiA 402 drives in the status: each one's states and the fault,
    /// which drive and why, in the JSON and in the table made from it.
    #[test]
    fn the_status_names_the_cia402_drives_and_the_fault_that_stopped_one() {
        use epw_cycle::cia402::DriveFault;
        let mut snap = CycleSnapshot::default();
        assert!(status_json(&snap, &Default::default(), 1.0, &[]).get("drives").is_some_and(|d| d.is_null()), "native: none");
        snap.drives = Some(runner::DrivesReport {
            nodes: [2, 3],
            state402: [Some(can_proto::canopen::State402::Fault), Some(can_proto::canopen::State402::SwitchOnDisabled)],
            nmt: [Some(can_proto::NmtState::Operational); 2],
            fault: Some((0, DriveFault::Emcy(0x8611))),
            last_fault: Some((0, DriveFault::Emcy(0x8611))),
            rejected: [0, 1],
        });
        let v = status_json(&snap, &Default::default(), 1.0, &[]);
        let d = &v["drives"];
        assert_eq!(d["fault"]["wheel"], "R");
        assert_eq!(d["fault"]["error_code"], 0x8611);
        assert_eq!(d["fault"]["meaning"], "following error");
        assert_eq!(d["rejected_frames"], serde_json::json!([0, 1]));
        let t = crate::show::status_table(&v);
        assert!(
            t.contains("drives          CiA 402: R Fault (Operational) L SwitchOnDisabled (Operational); fault R (node 2): EMCY 0x8611 (following error)"),
            "{t}"
        );
    }

    #[test]
    fn every_line_is_a_command_or_a_reason() {
        assert_eq!(StatusCommand::parse("status\n"), Ok(StatusCommand::Status));
        assert_eq!(StatusCommand::parse(""), Ok(StatusCommand::Status));
        assert_eq!(StatusCommand::parse("metrics"), Ok(StatusCommand::Metrics));
        assert_eq!(StatusCommand::parse("faults"), Ok(StatusCommand::Faults));
        for (c, need) in [
            ("status", Need::Read),
            ("metrics", Need::Read),
            ("faults", Need::Read),
            ("reset", Need::Control),
            ("profile x", Need::Control),
            ("reload", Need::Control),
        ] {
            let cmd = StatusCommand::parse(c).unwrap();
            assert_eq!(cmd.need(), need, "{c}");
            assert!(c.starts_with(cmd.word()));
        }
        assert_eq!(StatusCommand::parse(" reset "), Ok(StatusCommand::Reset));
        assert_eq!(StatusCommand::parse("profile indoor"), Ok(StatusCommand::Profile("indoor".into())));
        assert_eq!(StatusCommand::parse("control attendant"), Ok(StatusCommand::Control { attendant: true }));
        assert_eq!(StatusCommand::parse(" control user "), Ok(StatusCommand::Control { attendant: false }));
        assert!(StatusCommand::parse("control me").unwrap_err().contains("control attendant|user"));
        assert_eq!(StatusCommand::parse("reload"), Ok(StatusCommand::Reload { wait_s: RELOAD_WAIT_S }));
        assert_eq!(StatusCommand::parse("reload  2.5"), Ok(StatusCommand::Reload { wait_s: 2.5 }));
        assert_eq!(StatusCommand::parse("reload 99999"), Ok(StatusCommand::Reload { wait_s: 3600.0 }));
        for bad in ["reload -1", "reload NaN", "reload soon"] {
            assert!(StatusCommand::parse(bad).unwrap_err().starts_with("bad reload command"), "{bad}");
        }
        for bad in ["status now", "reset all", "reloadx", "shutdown", "\u{0}"] {
            assert!(StatusCommand::parse(bad).unwrap_err().starts_with("unknown command"), "{bad}");
        }
    }
}
