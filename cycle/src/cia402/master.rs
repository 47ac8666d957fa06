//! The master: NMT, SYNC, the start-up by SDO, the RPDOs, the heartbeat
//! and EMCY consumers, and what the cycle's command means for each drive.
//!
//! Per period, in this order: the faults (heartbeat age, statusword), then
//! per drive its bring-up step (NMT reset, one SDO transfer at a time, NMT
//! start) or, running, its controlword and target torque, then the SYNC
//! that makes the drives take their targets and send their actual values.
//! An E-stop (`quick_stop`) puts the quick stop controlword on the bus in
//! the very period it is commanded; a fault of either drive stops both
//! (the faulted one's voltage off, the other by quick stop).

use super::link::{DriveFault, DriveLink, Phase};
use super::startup::{self, StartupValues, Transfer};
use can_proto::canopen::ds402::*;
use can_proto::canopen::epw402;
use can_proto::canopen::pdo::sign_extend;
use can_proto::canopen::sdo::{SdoRequest, SdoResponse};
use can_proto::canopen::{CobKind, Controlword, Emcy, NmtCommand, State402, classify, nmt};
use can_proto::{Frame, NmtState};

/// The master's configuration (`[drives]` with `protocol = "cia402"`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterConfig {
    /// The drives' node ids `[R, L]`.
    pub nodes: [u8; 2],
    /// The master's node id (its heartbeat is the cycle's Heartbeat_EPWD).
    pub master_node: u8,
    /// The drives' heartbeat producer time, ms (written to 0x1017).
    pub drive_heartbeat_ms: u16,
    /// The master's consumer time for the drives' heartbeats, ms.
    pub heartbeat_consumer_ms: u16,
    /// How long a drive waits for the master's heartbeat, ms (0x1016:1;
    /// Heartbeat_EPWD comes every 100 ms).
    pub master_heartbeat_timeout_ms: u16,
    /// The drives' torque limit, ‰ of rated torque (0x6072).
    pub max_torque_per_mille: u16,
    /// Quick stop option code (0x605A).
    pub quick_stop_option: i16,
    /// How long a start-up transfer may wait for its answer, ms.
    pub sdo_timeout_ms: u16,
    /// Wheel turns per motor turn's inverse: wheel torque = gear_ratio ×
    /// motor torque (1 where the drive's rated torque is at the wheel, as
    /// the emulated drive's is).
    pub gear_ratio: f64,
    /// Position counts per wheel revolution (0x6064).
    pub counts_per_rev: f64,
    /// Wheel speed per unit of 0x606C, rad/s (1e-3: mrad/s).
    pub velocity_rad_s_per_unit: f64,
    /// The controlword is sent on change and every this many periods.
    pub controlword_refresh_periods: u32,
    /// The cycle's (and the SYNC's) period, s: the drives sample their
    /// actual values at each SYNC, this far apart.
    pub period_s: f64,
}

impl Default for MasterConfig {
    fn default() -> MasterConfig {
        MasterConfig {
            nodes: [epw402::NODE_R, epw402::NODE_L],
            master_node: 1,
            drive_heartbeat_ms: 20,
            heartbeat_consumer_ms: 60,
            master_heartbeat_timeout_ms: 250,
            max_torque_per_mille: 1000,
            quick_stop_option: 2,
            sdo_timeout_ms: 100,
            gear_ratio: 1.0,
            counts_per_rev: 4096.0,
            velocity_rad_s_per_unit: 1e-3,
            controlword_refresh_periods: 10,
            period_s: 1e-3,
        }
    }
}

impl MasterConfig {
    /// The start-up values it implies.
    pub fn startup_values(&self) -> StartupValues {
        StartupValues {
            drive_heartbeat_ms: self.drive_heartbeat_ms,
            master_node: self.master_node,
            master_heartbeat_timeout_ms: self.master_heartbeat_timeout_ms,
            max_torque_per_mille: self.max_torque_per_mille,
            quick_stop_option: self.quick_stop_option,
        }
    }
}

/// What the cycle asks of the drives this period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MasterCommand {
    /// Drive: walk to Operation enabled and make `torque_nm`.
    pub enable: bool,
    /// E-stop: quick stop now (wins over `enable`).
    pub quick_stop: bool,
    /// Clear latched faults and reset drives in Fault.
    pub fault_reset: bool,
    /// The law's torque per wheel `[R, L]`, N·m at the wheel.
    pub torque_nm: [f64; 2],
}

/// The frames of one period, at most [`Outbox::CAPACITY`].
#[derive(Debug, Clone, Copy)]
pub struct Outbox {
    frames: [Frame; Outbox::CAPACITY],
    len: usize,
    /// Frames that did not fit (counted; none by construction: a period
    /// sends at most 2 × 4 + 1).
    pub dropped: u32,
}

impl Default for Outbox {
    fn default() -> Outbox {
        Outbox { frames: [Frame { id: 0, len: 0, data: [0; 8] }; Outbox::CAPACITY], len: 0, dropped: 0 }
    }
}

impl Outbox {
    /// Room for one period's frames.
    pub const CAPACITY: usize = 16;

    fn push(&mut self, f: Frame) {
        if self.len < Self::CAPACITY {
            self.frames[self.len] = f;
            self.len += 1;
        } else {
            self.dropped += 1;
        }
    }

    /// Empties it for the next period.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// This period's frames, in the order they go on the bus.
    pub fn frames(&self) -> &[Frame] {
        &self.frames[..self.len]
    }
}

/// How long a fault reset may take before the drive's Fault counts again, s.
pub const FAULT_RESET_S: f64 = 0.5;

/// The master for the chair's two drives.
#[derive(Debug, Clone)]
pub struct Cia402Master {
    config: MasterConfig,
    /// The drives `[R, L]`.
    pub links: [DriveLink; 2],
    startup: [([Transfer; startup::MAX_TRANSFERS], usize); 2],
    periods: u64,
    reset_sent: bool,
    last_fault: Option<(usize, DriveFault)>,
}

impl Cia402Master {
    /// A master that has not spoken yet.
    pub fn new(config: MasterConfig) -> Cia402Master {
        let v = config.startup_values();
        Cia402Master {
            config,
            links: config.nodes.map(DriveLink::new),
            startup: config.nodes.map(|n| startup::transfers(n, &v)),
            periods: 0,
            reset_sent: false,
            last_fault: None,
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &MasterConfig {
        &self.config
    }

    /// The start-up transfers for drive `k` (0 right, 1 left).
    pub fn startup(&self, k: usize) -> &[Transfer] {
        &self.startup[k].0[..self.startup[k].1]
    }

    /// Whether both drives make torque as commanded.
    pub fn operation_enabled(&self) -> bool {
        self.links.iter().all(DriveLink::operation_enabled)
    }

    /// The first latched fault, with the drive's index.
    pub fn fault(&self) -> Option<(usize, DriveFault)> {
        self.links.iter().enumerate().find_map(|(k, l)| l.fault.map(|f| (k, f)))
    }

    /// The fault latched last, with the drive's index, kept after a reset
    /// has cleared it (the black box and the status name it).
    pub fn last_fault(&self) -> Option<(usize, DriveFault)> {
        self.last_fault
    }

    fn link_of(&mut self, node: u8) -> Option<&mut DriveLink> {
        self.links.iter_mut().find(|l| l.node == node)
    }

    /// Whether a frame is one of the drives' (a TPDO, an EMCY, an SDO
    /// answer, a heartbeat from one of its nodes): the input stage hands
    /// these to [`Cia402Master::hear`].
    pub fn takes(&self, f: &Frame) -> bool {
        let ours = |n: u8| self.config.nodes.contains(&n);
        matches!(classify(f.id), Some(CobKind::Tpdo(_, n) | CobKind::Emcy(n) | CobKind::SdoTx(n) | CobKind::Heartbeat(n)) if ours(n))
    }

    /// The frames that switch both drives' bridges off at once (the
    /// service's last word at shutdown): Disable voltage on each RPDO2.
    pub fn disable_frames(&self) -> [Frame; 2] {
        self.config.nodes.map(|n| Frame { id: can_proto::canopen::cob::rpdo(2, n), len: 2, data: [0; 8] })
    }

    /// Hears one frame at `now_s` (the frame arrived then).
    pub fn hear(&mut self, f: &Frame, now_s: f64) {
        self.hear_at(f, now_s, now_s);
    }

    /// Hears one frame at `now_s` that arrived at `arrival_s` (the
    /// socket's receive stamp, on the cycle's clock): a TPDO1's speed is
    /// carried forward from then ([`DriveLink::speed_at`]).
    pub fn hear_at(&mut self, f: &Frame, now_s: f64, arrival_s: f64) {
        let period_s = self.config.period_s;
        let Some(kind) = classify(f.id) else { return };
        let counts_per_rev = self.config.counts_per_rev;
        let velocity_unit = self.config.velocity_rad_s_per_unit;
        let gear = self.config.gear_ratio;
        match kind {
            CobKind::Heartbeat(n) => {
                let Some(l) = self.link_of(n) else { return };
                let state = match (f.len, NmtState::from_code(f.data[0])) {
                    (1, Some(s)) => s,
                    _ => {
                        l.rejected += 1;
                        return;
                    }
                };
                l.heartbeat_s = Some(now_s);
                if state == NmtState::BootUp {
                    if l.phase == Phase::WaitBoot {
                        l.phase = Phase::Configuring(0);
                        l.sdo_pending = None;
                    } else if l.phase == Phase::Running {
                        l.latch(DriveFault::NmtLeftOperational(NmtState::BootUp));
                    }
                } else if l.nmt == Some(NmtState::Operational) && state != NmtState::Operational {
                    l.latch(DriveFault::NmtLeftOperational(state));
                }
                l.nmt = Some(state);
            }
            CobKind::Emcy(n) => {
                let Some(l) = self.link_of(n) else { return };
                match Emcy::decode(f) {
                    Some(e) if e.is_reset() => {}
                    Some(e) => l.latch(DriveFault::Emcy(e.error_code)),
                    None => l.rejected += 1,
                }
            }
            CobKind::SdoTx(n) => {
                let Some(k) = self.links.iter().position(|l| l.node == n) else { return };
                let (count, l) = (self.startup[k].1, &mut self.links[k]);
                let (Phase::Configuring(step), Some((index, sub, _))) = (l.phase, l.sdo_pending) else {
                    l.rejected += 1;
                    return;
                };
                let Ok(answer) = SdoResponse::decode(f) else {
                    l.rejected += 1;
                    return;
                };
                if answer.object() != (index, sub) {
                    l.rejected += 1;
                    return;
                }
                match answer {
                    SdoResponse::Abort { code, .. } => {
                        l.latch(DriveFault::SdoAbort { index, sub, code });
                        l.sdo_pending = None;
                        return;
                    }
                    SdoResponse::Uploaded { data, len, .. } => {
                        let v = can_proto::canopen::sdo::value_of(data, len);
                        match index {
                            MOTOR_RATED_CURRENT => l.rated_current_a = v as f64 / 1000.0,
                            MOTOR_RATED_TORQUE => l.rated_torque_nm = v as f64 / 1000.0,
                            _ => {}
                        }
                    }
                    SdoResponse::Downloaded { .. } => {}
                }
                l.sdo_pending = None;
                l.phase = Phase::Configuring((step + 1).min(count));
            }
            CobKind::Tpdo(_, n) => {
                let Some(l) = self.link_of(n) else { return };
                let Some(def) = epw402::pdo_by_cob(f.id, n) else { return };
                let mut raw = [0u32; 8];
                if def.mapping().unpack(f, &mut raw).is_err() {
                    l.rejected += 1;
                    l.latch(DriveFault::BadPdo { id: f.id, len: f.len });
                    return;
                }
                for (k, (e, _, _)) in def.entries.iter().enumerate() {
                    let signed = sign_extend(raw[k], e.bits) as f64;
                    match e.index {
                        STATUSWORD => {
                            l.statusword = Some(raw[k] as u16);
                            l.tpdo1_s = Some(now_s);
                        }
                        VELOCITY_ACTUAL => l.sample_speed(signed * velocity_unit, arrival_s, period_s),
                        POSITION_ACTUAL => l.position_rad = signed / counts_per_rev * core::f64::consts::TAU,
                        TORQUE_ACTUAL => l.torque_nm = signed * 1e-3 * l.rated_torque_nm * gear,
                        CURRENT_ACTUAL => l.current_a = signed * 1e-3 * l.rated_current_a,
                        DC_LINK_VOLTAGE => {
                            l.supply_v = raw[k] as f64 * 1e-3;
                            l.supply_s = Some(now_s);
                        }
                        ERROR_CODE => l.error_code = raw[k] as u16,
                        _ => {}
                    }
                }
            }
            _ => {}
        }
    }

    /// A fault reset at `now_s`: clears each latched fault whose cause has
    /// gone, so that the supervisor, which asks in the same cycle, sees it
    /// gone. An EMCY, a statusword in Fault, a drive that left Operation
    /// enabled or sent a bad TPDO: cleared, and a drive in Fault gets the
    /// fault reset (it must leave Fault within [`FAULT_RESET_S`] or the
    /// fault latches again). A lost heartbeat: cleared once heartbeats
    /// come again. A drive out of NMT Operational (it left it, or booted
    /// again): restarted, its start-up again. A start-up transfer refused or
    /// unanswered stays: its cause is the configuration, and only a
    /// restart of epwd clears it.
    pub fn clear_faults(&mut self, now_s: f64) {
        if let Some(f) = self.fault() {
            self.last_fault = Some(f);
        }
        let consumer_s = self.config.heartbeat_consumer_ms as f64 * 1e-3;
        for l in &mut self.links {
            let clear = match l.fault {
                None | Some(DriveFault::SdoAbort { .. } | DriveFault::SdoTimeout { .. }) => false,
                Some(DriveFault::HeartbeatLost) => l.heartbeat_s.is_some_and(|t| now_s - t <= consumer_s),
                Some(_) => true,
            };
            if clear {
                // Out of NMT Operational by its heartbeat (whichever fault
                // latched first), it needs its start-up again.
                let left_operational = matches!(l.fault, Some(DriveFault::NmtLeftOperational(_)))
                    || (l.phase == Phase::Running && l.nmt.is_some_and(|s| s != NmtState::Operational));
                l.restart |= left_operational;
                l.fault = None;
                l.resetting_since_s = Some(now_s);
            }
        }
    }

    /// One period at `now_s`: `out` gets its frames, in bus order.
    pub fn step(&mut self, now_s: f64, cmd: &MasterCommand, out: &mut Outbox) {
        out.clear();
        self.periods += 1;
        let cfg = self.config;
        if !self.reset_sent {
            // Drives powered before epwd started have booted already: a
            // communication reset makes each send its boot-up again.
            for n in cfg.nodes {
                out.push(NmtCommand::ResetCommunication.encode(n));
            }
            self.reset_sent = true;
            return;
        }
        if cmd.fault_reset {
            self.clear_faults(now_s);
        }
        // A drive the reset restarts: communication reset, boot-up, its
        // start-up again.
        for l in &mut self.links {
            if l.restart {
                out.push(NmtCommand::ResetCommunication.encode(l.node));
                l.restart_now();
            }
        }
        // The consumers: heartbeat age, the statusword against the command.
        let consumer_s = cfg.heartbeat_consumer_ms as f64 * 1e-3;
        for l in &mut self.links {
            if l.phase != Phase::WaitBoot && l.heartbeat_s.is_some_and(|t| now_s - t > consumer_s) {
                l.latch(DriveFault::HeartbeatLost);
            }
            if l.phase != Phase::Running {
                continue;
            }
            let state = l.state();
            let in_fault = matches!(state, Some(State402::Fault | State402::FaultReactionActive));
            match l.resetting_since_s {
                Some(_) if !in_fault => l.resetting_since_s = None,
                Some(t) if now_s - t > FAULT_RESET_S => {
                    l.resetting_since_s = None;
                    l.latch(DriveFault::DriveFault(l.error_code));
                }
                Some(_) => {}
                None if in_fault => l.latch(DriveFault::DriveFault(l.error_code)),
                None => {
                    if let Some(s) = state
                        && cmd.enable
                        && !cmd.quick_stop
                        && l.was_enabled()
                        && l.controlword == Controlword::ENABLE_OPERATION.0
                        && s != State402::OperationEnabled
                    {
                        l.latch(DriveFault::LeftOperationEnabled(s));
                    }
                }
            }
        }
        if let Some(f) = self.fault() {
            self.last_fault = Some(f);
        }
        let any_fault = self.links.iter().any(|l| l.fault.is_some());
        let refresh = self.periods.is_multiple_of(cfg.controlword_refresh_periods.max(1) as u64);
        let sdo_timeout_s = cfg.sdo_timeout_ms as f64 * 1e-3;
        let mut running = false;
        for k in 0..2 {
            let count = self.startup[k].1;
            let l = &mut self.links[k];
            match l.phase {
                Phase::WaitBoot => {}
                Phase::Configuring(step) if step >= count => {
                    out.push(NmtCommand::Start.encode(l.node));
                    l.phase = Phase::Running;
                }
                Phase::Configuring(step) => match l.sdo_pending {
                    None if l.fault.is_none() => {
                        let t = self.startup[k].0[step];
                        let req = match t {
                            Transfer::Write { index, sub, value, len } => SdoRequest::write(index, sub, value, len),
                            Transfer::Read { index, sub } => SdoRequest::Upload { index, sub },
                        };
                        let (index, sub) = t.object();
                        out.push(req.encode(l.node));
                        l.sdo_pending = Some((index, sub, now_s));
                    }
                    Some((index, sub, sent)) if now_s - sent > sdo_timeout_s => {
                        l.latch(DriveFault::SdoTimeout { index, sub });
                        l.sdo_pending = None;
                    }
                    _ => {}
                },
                Phase::Running => {
                    running = true;
                    let state = l.state();
                    let cw = if l.fault.is_some() {
                        Controlword::DISABLE_VOLTAGE.0
                    } else if cmd.quick_stop || any_fault {
                        Controlword::QUICK_STOP.0
                    } else if matches!(state, Some(State402::Fault | State402::FaultReactionActive)) {
                        // Being reset: bit 7's rising edge, 0 first when it was set.
                        if l.controlword & 0x80 != 0 { Controlword::DISABLE_VOLTAGE.0 } else { Controlword::FAULT_RESET.0 }
                    } else if !cmd.enable {
                        Controlword::SHUTDOWN.0
                    } else {
                        state.map(|s| Controlword::toward_enabled(s).0).unwrap_or(Controlword::DISABLE_VOLTAGE.0)
                    };
                    if cw != l.controlword || refresh {
                        out.push(Frame { id: can_proto::canopen::cob::rpdo(2, l.node), len: 2, data: pad2(cw.to_le_bytes()) });
                    }
                    if cw != Controlword::ENABLE_OPERATION.0 {
                        l.clear_enabled();
                    } else if state == Some(State402::OperationEnabled) {
                        l.mark_enabled();
                    }
                    l.controlword = cw;
                    let drive = cw == Controlword::ENABLE_OPERATION.0 && l.fault.is_none() && !any_fault && !cmd.quick_stop;
                    let torque = if drive && cmd.torque_nm[k].is_finite() { cmd.torque_nm[k] } else { 0.0 };
                    let per_mille = per_mille(torque, l.rated_torque_nm * cfg.gear_ratio, cfg.max_torque_per_mille);
                    out.push(Frame { id: can_proto::canopen::cob::rpdo(1, l.node), len: 2, data: pad2(per_mille.to_le_bytes()) });
                }
            }
        }
        if running {
            out.push(nmt::sync());
        }
    }
}

fn pad2(b: [u8; 2]) -> [u8; 8] {
    [b[0], b[1], 0, 0, 0, 0, 0, 0]
}

/// Torque as ‰ of the rated wheel torque, within ±`max` (0 where the
/// rated torque is not known).
fn per_mille(torque_nm: f64, rated_nm: f64, max: u16) -> i16 {
    if rated_nm.is_nan() || rated_nm <= 0.0 {
        return 0;
    }
    let m = max.min(i16::MAX as u16) as f64;
    (1000.0 * torque_nm / rated_nm).round().clamp(-m, m) as i16
}
