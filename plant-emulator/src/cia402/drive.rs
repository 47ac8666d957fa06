//! One emulated CiA 402 drive: the NMT slave, the SDO server (expedited,
//! from the dictionary), the heartbeat producer and consumer, SYNC-driven
//! PDOs by the mapping in its dictionary (so a master may remap them by
//! SDO), the 402 state machine, its own faults with their EMCY, and its
//! current loop in cyclic synchronous torque (mode 10).
//!
//! Its own faults: under-voltage, over-current (1.5× rated for 0.2 s), the
//! master's heartbeat lost (0x1016), SYNC lost, NMT leaving Operational
//! while making torque, and a torque following error: the torque it
//! measures (k × its current) farther than 0x2010 (‰ of rated) from the
//! demand for longer than 0x2011 (ms), which is how a drive notices that
//! its bridge cannot make the torque asked (a sagging battery, a winding
//! open) or that its current sensor lies.
//!
//! The current loop is a deadbeat controller on the armature (Eq. 1's
//! electrical part): a real drive closes it at 10–20 kHz, so within one
//! 1 ms period the current reaches its demand unless the bridge saturates;
//! this drive sets, each period, the voltage that brings the current to the
//! demand at the period's end, clamped to the supply.
//!
//! Pure: [`Cia402Drive::hear`] takes a frame, [`Cia402Drive::step`] a
//! period; frames to send collect in an outbox the caller drains.

use super::dictionary::{COUNTS_PER_REV, Dictionary, TORQUE_FOLLOWING_TIMEOUT, TORQUE_FOLLOWING_WINDOW};
use can_proto::Frame;
use can_proto::canopen::ds402::*;
use can_proto::canopen::emcy::{Emcy, code};
use can_proto::canopen::nmt::{self, NmtState};
use can_proto::canopen::pdo::{MapEntry, PdoMapping};
use can_proto::canopen::sdo::{SdoAbort, SdoRequest, SdoResponse, bytes_of};
use can_proto::canopen::{CobKind, NmtCommand, classify};

/// The motor the drive runs (at the wheel, Table 1's gearmotor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// Armature resistance, Ω.
    pub ra_ohm: f64,
    /// Armature inductance, H.
    pub la_h: f64,
    /// Torque and back-EMF constant, N·m/A (V·s/rad).
    pub k_nm_per_a: f64,
}

/// What the drive measures this period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sensed {
    /// Wheel speed, rad/s.
    pub omega_rad_s: f64,
    /// Armature current, A.
    pub current_a: f64,
    /// Wheel angle, rad.
    pub position_rad: f64,
    /// Supply (DC link) voltage, V.
    pub supply_v: f64,
}

/// Under-voltage trip, V (a 24 V chair's drive).
pub const UNDER_VOLTAGE_V: f64 = 16.0;
/// Over-current: this many times the rated current for [`OVER_CURRENT_S`].
pub const OVER_CURRENT_RATIO: f64 = 1.5;
/// How long over-current may last, s.
pub const OVER_CURRENT_S: f64 = 0.2;
/// SYNC lost: none for this long once SYNCs have come, while Operational.
pub const SYNC_TIMEOUT_S: f64 = 0.05;
/// Quick stop: below this speed the wheel is stopped, rad/s.
pub const QUICK_STOP_STOPPED_RAD_S: f64 = 0.05;
/// Quick stop braking gain, N·m per rad/s.
pub const QUICK_STOP_GAIN_NM_S: f64 = 60.0;

/// One drive.
#[derive(Debug, Clone)]
pub struct Cia402Drive {
    /// Its node id.
    pub node: u8,
    /// Its object dictionary.
    pub dict: Dictionary,
    /// NMT state.
    pub nmt: NmtState,
    /// 402 state.
    pub state: State402,
    motor: Motor,
    booted: bool,
    next_heartbeat_s: f64,
    syncs: u32,
    sync_due: bool,
    last_sync_s: Option<f64>,
    master_seen_s: Option<f64>,
    last_controlword: u16,
    pending_torque: Option<u16>,
    over_current_s: f64,
    following_s: f64,
    last_demand_a: Option<f64>,
    injected: Option<u16>,
    /// The voltage the bridge applies, V.
    pub voltage_v: f64,
    /// Frames to send.
    pub outbox: Vec<Frame>,
    /// Frames refused (bad SDO, short PDO, …), counted.
    pub refused: u64,
}

impl Cia402Drive {
    /// A drive at power-on (it sends its boot-up on its first step).
    pub fn new(node: u8, motor: Motor) -> Cia402Drive {
        Cia402Drive {
            node,
            dict: Dictionary::new(node),
            nmt: NmtState::BootUp,
            state: State402::NotReadyToSwitchOn,
            motor,
            booted: false,
            next_heartbeat_s: 0.0,
            syncs: 0,
            sync_due: false,
            last_sync_s: None,
            master_seen_s: None,
            last_controlword: 0,
            pending_torque: None,
            over_current_s: 0.0,
            following_s: 0.0,
            last_demand_a: None,
            injected: None,
            voltage_v: 0.0,
            outbox: Vec::new(),
            refused: 0,
        }
    }

    /// Whether the bridge makes torque (and the holding brake is open).
    pub fn torque_on(&self) -> bool {
        self.state.torque_on()
    }

    /// Injects a fault with this EMCY error code (the emulator's fault kinds).
    pub fn inject_fault(&mut self, error_code: u16) {
        self.injected = Some(error_code);
    }

    fn enter_fault(&mut self, error_code: u16) {
        if matches!(self.state, State402::Fault | State402::FaultReactionActive) {
            return;
        }
        self.state = State402::Fault;
        self.dict.set(ERROR_CODE, 0, error_code as u32);
        let register: u8 = match error_code >> 12 {
            0x2 => 0x03,
            0x3 => 0x05,
            0x4 => 0x09,
            0x8 => 0x11,
            _ => 0x01,
        };
        self.dict.set(0x1001, 0, register as u32);
        self.outbox.push(Emcy { error_code, error_register: register, vendor: [0; 5] }.encode(self.node));
        self.update_statusword();
    }

    fn update_statusword(&mut self) {
        let extra = Statusword::REMOTE | if self.state.torque_on() { Statusword::VOLTAGE_ENABLED } else { 0 };
        self.dict.set(STATUSWORD, 0, Statusword::of(self.state, extra).0 as u32);
    }

    fn apply_controlword(&mut self, cw: u16) {
        let edge = cw & 0x80 != 0 && self.last_controlword & 0x80 == 0;
        self.last_controlword = cw;
        self.dict.set(CONTROLWORD, 0, cw as u32);
        if let Some(next) = Controlword(cw).transition(self.state, edge) {
            if self.state == State402::Fault && next == State402::SwitchOnDisabled {
                self.injected = None;
                self.over_current_s = 0.0;
                self.following_s = 0.0;
                self.dict.set(ERROR_CODE, 0, 0);
                self.dict.set(0x1001, 0, 0);
                self.outbox.push(Emcy { error_code: code::NO_ERROR, error_register: 0, vendor: [0; 5] }.encode(self.node));
            }
            self.state = next;
        }
        self.update_statusword();
    }

    fn mapping(&self, map_index: u16) -> PdoMapping {
        let n = self.dict.get(map_index, 0) as u8;
        let mut m = PdoMapping::default();
        for k in 1..=n {
            let _ = m.push(MapEntry::from_raw(self.dict.get(map_index, k)));
        }
        m
    }

    fn sdo(&mut self, f: &Frame) {
        let answer = match SdoRequest::decode(f) {
            Ok(SdoRequest::Upload { index, sub }) => match self.dict.read(index, sub) {
                Ok((v, len)) => SdoResponse::Uploaded { index, sub, data: bytes_of(v, len), len },
                Err(code) => SdoResponse::Abort { index, sub, code },
            },
            Ok(SdoRequest::Download { index, sub, data, len }) => {
                let v = can_proto::canopen::sdo::value_of(data, len);
                match self.sdo_write(index, sub, v, len) {
                    Ok(()) => SdoResponse::Downloaded { index, sub },
                    Err(code) => SdoResponse::Abort { index, sub, code },
                }
            }
            Ok(SdoRequest::Abort { .. }) => return,
            Err(_) => {
                self.refused += 1;
                let (index, sub) = (u16::from_le_bytes([f.data[1], f.data[2]]), f.data[3]);
                SdoResponse::Abort { index, sub, code: SdoAbort::BAD_COMMAND }
            }
        };
        self.outbox.push(answer.encode(self.node));
    }

    fn sdo_write(&mut self, index: u16, sub: u8, v: u32, len: u8) -> Result<(), u32> {
        // A mapping may only change while its PDO is off or the count is 0
        // (CiA 301 §7.4.8), and what it names must be mappable and fit.
        if (0x1600..0x1800).contains(&index) || (0x1A00..0x1C00).contains(&index) {
            let comm = index - 0x200;
            if sub == 0 {
                let mut m = PdoMapping::default();
                for k in 1..=(v as u8).min(4) {
                    let e = MapEntry::from_raw(self.dict.get(index, k));
                    let ok = self.dict.entry(e.index, e.sub).is_some_and(|x| x.mappable && x.data_type.bytes() * 8 == e.bits);
                    if !ok {
                        return Err(SdoAbort::NOT_MAPPABLE);
                    }
                    m.push(e).map_err(|_| SdoAbort::PDO_TOO_LONG)?;
                }
            } else if self.dict.get(index, 0) != 0 && self.dict.get(comm, 1) & 0x8000_0000 == 0 {
                return Err(SdoAbort::DEVICE_STATE);
            }
        }
        if index == CONTROLWORD {
            self.dict.write(index, sub, v, len)?;
            self.apply_controlword(v as u16);
            return Ok(());
        }
        if index == MODES_OF_OPERATION && !(v == 0 || v == OperationMode::CyclicSyncTorque as u8 as u32) {
            return Err(SdoAbort::BAD_VALUE);
        }
        self.dict.write(index, sub, v, len)?;
        if index == MODES_OF_OPERATION {
            self.dict.set(MODES_DISPLAY, 0, v);
        }
        Ok(())
    }

    fn rpdo(&mut self, comm_index: u16, f: &Frame) {
        let m = self.mapping(comm_index + 0x200);
        let mut raw = [0u32; 8];
        if m.unpack(f, &mut raw).is_err() {
            self.refused += 1;
            self.outbox.push(Emcy { error_code: code::PDO_LENGTH, error_register: 0x11, vendor: [0; 5] }.encode(self.node));
            return;
        }
        let synchronous = self.dict.get(comm_index, 2) <= 240;
        for (k, e) in m.entries().enumerate() {
            match e.index {
                CONTROLWORD => self.apply_controlword(raw[k] as u16),
                TARGET_TORQUE if synchronous => self.pending_torque = Some(raw[k] as u16),
                _ => self.dict.set(e.index, e.sub, raw[k]),
            }
        }
    }

    /// Hears one frame at time `t`, s.
    pub fn hear(&mut self, f: &Frame, t: f64) {
        let Some(kind) = classify(f.id) else { return };
        let me = self.node;
        match kind {
            CobKind::Nmt => match NmtCommand::decode(f) {
                Some((c, n)) if n == 0 || n == me => match c {
                    NmtCommand::ResetNode | NmtCommand::ResetCommunication => {
                        let keep_motor = self.motor;
                        let reset_app = c == NmtCommand::ResetNode;
                        let dict = if reset_app { Dictionary::new(me) } else { self.dict.clone() };
                        *self = Cia402Drive { dict, ..Cia402Drive::new(me, keep_motor) };
                    }
                    _ if self.booted => self.nmt = c.target_state(),
                    _ => {}
                },
                Some(_) => {}
                None => self.refused += 1,
            },
            CobKind::Sync if self.dict.get(0x1005, 0) & 0x7FF == f.id as u32 => {
                self.last_sync_s = Some(t);
                if self.nmt == NmtState::Operational {
                    self.sync_due = true;
                }
            }
            CobKind::SdoRx(n) if n == me && self.nmt != NmtState::Stopped && self.booted => self.sdo(f),
            CobKind::Rpdo(_, n) if n == me && self.nmt == NmtState::Operational => {
                for comm in [0x1400u16, 0x1401] {
                    let cob = self.dict.get(comm, 1);
                    if cob & 0x8000_0000 == 0 && cob & 0x7FF == f.id as u32 {
                        self.rpdo(comm, f);
                    }
                }
            }
            CobKind::Heartbeat(n) => {
                let consumer = self.dict.get(0x1016, 1);
                if consumer & 0xFFFF != 0 && ((consumer >> 16) & 0x7F) as u8 == n {
                    self.master_seen_s = Some(t);
                }
            }
            _ => {}
        }
    }

    /// One period from time `t` (length `dt`, s): the timers, the faults,
    /// the PDOs a SYNC asked for, and the bridge voltage for the period.
    pub fn step(&mut self, t: f64, dt: f64, sensed: Sensed) -> f64 {
        if !self.booted {
            self.booted = true;
            self.outbox.push(nmt::heartbeat(self.node, NmtState::BootUp));
            self.nmt = NmtState::PreOperational;
            self.state = State402::SwitchOnDisabled;
            self.next_heartbeat_s = t;
        }
        let hb_ms = self.dict.get(0x1017, 0);
        if hb_ms > 0 && t + 1e-9 >= self.next_heartbeat_s {
            self.outbox.push(nmt::heartbeat(self.node, self.nmt));
            self.next_heartbeat_s = t + hb_ms as f64 * 1e-3;
        }
        // Faults: injected, supply, current, the master's heartbeat, SYNC.
        let rated_a = self.dict.get(MOTOR_RATED_CURRENT, 0) as f64 * 1e-3;
        if let Some(c) = self.injected {
            self.enter_fault(c);
        }
        if sensed.supply_v < UNDER_VOLTAGE_V && self.state.torque_on() {
            self.enter_fault(code::UNDER_VOLTAGE);
        }
        self.over_current_s = if sensed.current_a.abs() > OVER_CURRENT_RATIO * rated_a { self.over_current_s + dt } else { 0.0 };
        if self.over_current_s >= OVER_CURRENT_S {
            self.enter_fault(code::OVER_CURRENT);
        }
        let consumer = self.dict.get(0x1016, 1);
        let consumer_s = (consumer & 0xFFFF) as f64 * 1e-3;
        if consumer_s > 0.0
            && self.state.torque_on()
            && let Some(seen) = self.master_seen_s
            && t - seen > consumer_s
        {
            self.enter_fault(code::HEARTBEAT);
            self.master_seen_s = None;
        }
        if self.nmt == NmtState::Operational
            && self.state.torque_on()
            && let Some(s) = self.last_sync_s
            && t - s > SYNC_TIMEOUT_S
        {
            self.enter_fault(code::SYNC_LOST);
        }
        // Leaving Operational stops the drive (CiA 402: the NMT state's
        // loss is a communication fault while torque is on).
        if self.nmt != NmtState::Operational && self.state.torque_on() {
            self.enter_fault(code::COMMUNICATION);
        }
        // The SYNC's PDOs: targets taken, then the actual values sent.
        let k = self.motor.k_nm_per_a;
        let rated_nm = self.dict.get(MOTOR_RATED_TORQUE, 0) as f64 * 1e-3;
        let synced = std::mem::take(&mut self.sync_due);
        if synced {
            self.syncs = self.syncs.wrapping_add(1);
            if let Some(tq) = self.pending_torque.take() {
                self.dict.set(TARGET_TORQUE, 0, tq as u32);
            }
        }
        // The bridge: the current loop toward the demand.
        let demand_a = match self.state {
            State402::OperationEnabled if self.dict.get_i32(MODES_DISPLAY, 0) == OperationMode::CyclicSyncTorque as i32 => {
                let max = self.dict.get(MAX_TORQUE, 0) as f64;
                let per_mille = (self.dict.get_i32(TARGET_TORQUE, 0) as f64).clamp(-max, max);
                per_mille * 1e-3 * rated_nm / k
            }
            State402::QuickStopActive => {
                let max_nm = self.dict.get(MAX_TORQUE, 0) as f64 * 1e-3 * rated_nm;
                (-QUICK_STOP_GAIN_NM_S * sensed.omega_rad_s).clamp(-max_nm, max_nm) / k
            }
            _ => 0.0,
        };
        let max_a = self.dict.get(MAX_CURRENT, 0) as f64 * 1e-3 * rated_a;
        let demand_a = demand_a.clamp(-max_a, max_a);
        // The torque following error, in Operation enabled: the torque it
        // measures against the demand it set itself last period.
        let window_nm = self.dict.get(TORQUE_FOLLOWING_WINDOW, 0) as f64 * 1e-3 * rated_nm;
        let timeout_s = self.dict.get(TORQUE_FOLLOWING_TIMEOUT, 0) as f64 * 1e-3;
        let following = self.state == State402::OperationEnabled
            && window_nm > 0.0
            && self.last_demand_a.is_some_and(|d| k * (d - sensed.current_a).abs() > window_nm);
        self.following_s = if following { self.following_s + dt } else { 0.0 };
        if self.following_s >= timeout_s && following {
            self.enter_fault(code::FOLLOWING_ERROR);
        }
        self.last_demand_a = (self.state == State402::OperationEnabled).then_some(demand_a);
        self.voltage_v = if self.state.torque_on() {
            let m = self.motor;
            let a = (-m.ra_ohm * dt / m.la_h).exp();
            let u = k * sensed.omega_rad_s + m.ra_ohm * (demand_a - a * sensed.current_a) / (1.0 - a);
            u.clamp(-sensed.supply_v.max(0.0), sensed.supply_v.max(0.0))
        } else {
            0.0
        };
        if self.state == State402::QuickStopActive
            && sensed.omega_rad_s.abs() < QUICK_STOP_STOPPED_RAD_S
            && (1..=4).contains(&self.dict.get_i32(QUICK_STOP_OPTION, 0))
        {
            self.state = State402::SwitchOnDisabled;
            self.voltage_v = 0.0;
        }
        self.update_statusword();
        // The actual values, as the drive's objects.
        let i_pm = (sensed.current_a / rated_a * 1000.0).round().clamp(-32768.0, 32767.0) as i16;
        let tq_pm = (k * sensed.current_a / rated_nm * 1000.0).round().clamp(-32768.0, 32767.0) as i16;
        self.dict.set(CURRENT_ACTUAL, 0, i_pm as u16 as u32);
        self.dict.set(TORQUE_ACTUAL, 0, tq_pm as u16 as u32);
        self.dict.set(VELOCITY_ACTUAL, 0, (sensed.omega_rad_s * 1000.0).round() as i32 as u32);
        let counts = (sensed.position_rad / std::f64::consts::TAU * COUNTS_PER_REV).round() as i64;
        self.dict.set(POSITION_ACTUAL, 0, counts as i32 as u32);
        self.dict.set(DC_LINK_VOLTAGE, 0, (sensed.supply_v.max(0.0) * 1000.0).round() as u32);
        if synced && self.nmt == NmtState::Operational {
            self.send_tpdos();
        }
        self.voltage_v
    }

    fn send_tpdos(&mut self) {
        for (comm, map) in [(0x1800u16, 0x1A00u16), (0x1801, 0x1A01), (0x1802, 0x1A02)] {
            let cob = self.dict.get(comm, 1);
            let tt = self.dict.get(comm, 2);
            if cob & 0x8000_0000 != 0 || !(1..=240).contains(&tt) || !self.syncs.is_multiple_of(tt) {
                continue;
            }
            let m = self.mapping(map);
            let mut values = [0u32; 8];
            for (k, e) in m.entries().enumerate() {
                values[k] = self.dict.get(e.index, e.sub);
            }
            self.outbox.push(m.pack((cob & 0x7FF) as u16, &values[..m.count() as usize]));
        }
    }
}
