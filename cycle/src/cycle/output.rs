//! The output stage: this cycle's VoltageCommand, then DaemonStatus,
//! DriveReference, the odometry and the heartbeat when each is due on its own grid, each
//! with its own alive counter; every send counted. What goes on the wire
//! comes only from here.

use super::Counters;
use crate::battery::BatteryStatus;
use can_bus::Bus;
use can_proto::defs::{self, Node};
use can_proto::e2e::AliveCounter;
use can_proto::{
    DaemonStatus, DriveReference, FaultCode, Frame, Heartbeat, InhibitFlags, InputStatus, NmtState, OdometryPose, OdometryTwist,
    SeatCommand, SeatMove, SupervisorState, VoltageCommand,
};
use epw_control::WheelReference;

/// The output stage's state.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct OutputStage {
    command_counter: AliveCounter,
    status_counter: AliveCounter,
    reference_counter: AliveCounter,
    odometry_counter: AliveCounter,
    input_status_counter: AliveCounter,
    next_input_status_s: f64,
    seat_counter: AliveCounter,
    next_seat_s: f64,
    last_seat_moves: Option<[SeatMove; 4]>,
    next_status_s: f64,
    next_reference_s: f64,
    next_odometry_s: f64,
    next_heartbeat_s: f64,
    booted: bool,
    /// The voltages last commanded `[R, L]`, V.
    pub last_voltage_v: [f64; 2],
    /// Enable last sent.
    pub last_enable: bool,
    /// Cycles with Enable on in a row.
    pub enabled_cycles: u32,
}

/// When each periodic frame is due, ms, and the cycle's period, s.
#[derive(Debug, Clone, Copy)]
pub(super) struct Periods {
    pub status_ms: f64,
    pub reference_ms: f64,
    pub odometry_ms: f64,
    pub heartbeat_ms: f64,
    pub cycle_s: f64,
}

/// What DaemonStatus and DriveReference say this cycle.
#[derive(Debug, Clone, Copy)]
pub(super) struct Report<'a> {
    pub reference: &'a WheelReference,
    pub state: SupervisorState,
    pub fault: FaultCode,
    pub worst_latency_us: f64,
    pub overruns_since_status: u32,
    pub profile: usize,
    pub battery: &'a BatteryStatus,
    pub inhibit: InhibitFlags,
    pub beyond_envelope: bool,
    pub autonomy_engaged: bool,
    pub attendant_control: bool,
    pub odometry: &'a super::Odometry,
    /// What the active input does, where a profile uses an alternative
    /// input (InputStatus is sent only then).
    pub user_input: Option<&'a super::UserInput>,
}

/// Sends one frame, counted (the CiA 402 drives' frames too).
pub(super) fn send_frame(bus: &mut impl Bus, frame: &Frame, counters: &mut Counters) {
    send(bus, frame, counters)
}

/// Sends one frame, retrying a full queue `tries` times `wait` apart (the
/// service's last word at shutdown).
pub(super) fn send_with_retries(bus: &mut impl Bus, frame: &Frame, tries: u32, wait: std::time::Duration, counters: &mut Counters) -> bool {
    for _ in 0..tries {
        match bus.try_send(frame) {
            Ok(()) => {
                counters.tx_frames += 1;
                return true;
            }
            Err(_) => {
                counters.tx_queue_full += 1;
                std::thread::sleep(wait);
            }
        }
    }
    false
}

fn send(bus: &mut impl Bus, frame: &Frame, counters: &mut Counters) {
    match bus.try_send(frame) {
        Ok(()) => counters.tx_frames += 1,
        Err(can_bus::SendError::QueueFull) => counters.tx_queue_full += 1,
        Err(_) => counters.tx_errors += 1,
    }
}

impl OutputStage {
    /// What the command of this cycle was, where another output stage sent
    /// it (the CiA 402 drives').
    pub fn record_command(&mut self, voltage_v: [f64; 2], enable: bool) {
        self.last_voltage_v = voltage_v;
        self.last_enable = enable;
        self.enabled_cycles = if enable { self.enabled_cycles.saturating_add(1) } else { 0 };
    }

    /// The VoltageCommand of this cycle.
    pub fn command(&mut self, bus: &mut impl Bus, voltage_v: [f64; 2], enable: bool, release_brake: bool, counters: &mut Counters) {
        let cmd = VoltageCommand { counter: self.command_counter.next_value(), enable, release_brake, voltage_v };
        send(bus, &cmd.encode(), counters);
        self.last_voltage_v = voltage_v;
        self.last_enable = enable;
        self.enabled_cycles = if enable { self.enabled_cycles.saturating_add(1) } else { 0 };
    }

    /// DaemonStatus, DriveReference and Heartbeat when each is due; whether
    /// a DaemonStatus went out.
    pub fn periodic(&mut self, bus: &mut impl Bus, now_s: f64, p: Periods, r: Report, counters: &mut Counters) -> bool {
        let mut status_sent = false;
        if due(&mut self.next_status_s, now_s, p.status_ms * 1e-3, p.cycle_s) {
            let st = DaemonStatus {
                counter: self.status_counter.next_value(),
                state: r.state,
                fault: r.fault,
                worst_latency_us: r.worst_latency_us.clamp(0.0, 65535.0) as u16,
                overruns: r.overruns_since_status.min(255) as u8,
                profile: r.profile.min(15) as u8,
                battery: r.battery.level,
                inhibit: r.inhibit,
                beyond_envelope: r.beyond_envelope,
                autonomy_engaged: r.autonomy_engaged,
                attendant_control: r.attendant_control,
            };
            send(bus, &st.encode(), counters);
            status_sent = true;
        }
        if due(&mut self.next_reference_s, now_s, p.reference_ms * 1e-3, p.cycle_s) {
            let f = DriveReference { counter: self.reference_counter.next_value(), omega_rad_s: r.reference.omega_rad_s };
            send(bus, &f.encode(), counters);
        }
        if due(&mut self.next_odometry_s, now_s, p.odometry_ms * 1e-3, p.cycle_s) {
            let o = r.odometry;
            send(bus, &OdometryPose { x_m: o.x_m, y_m: o.y_m, heading_rad: o.heading_rad }.encode(), counters);
            let t =
                OdometryTwist { counter: self.odometry_counter.next_value(), linear_m_s: o.linear_m_s, yaw_rate_rad_s: o.yaw_rate_rad_s };
            send(bus, &t.encode(), counters);
        }
        if let Some(u) = r.user_input
            && due(&mut self.next_input_status_s, now_s, defs::INPUT_STATUS.cycle_ms as f64 * 1e-3, p.cycle_s)
        {
            let f = InputStatus {
                counter: self.input_status_counter.next_value(),
                input: u.input.kind,
                mode: u.input.mode,
                latched: u.latched,
                scan_offer: u.scan_offer,
                stop_switch_open: u.stop_switch_open,
                head_reverse: u.head_reverse,
            };
            send(bus, &f.encode(), counters);
        }
        if due(&mut self.next_heartbeat_s, now_s, p.heartbeat_ms * 1e-3, p.cycle_s) {
            let nmt = if !self.booted {
                self.booted = true;
                NmtState::BootUp
            } else {
                nmt_state(r.state)
            };
            send(bus, &Heartbeat { node: Node::Epwd, state: nmt }.encode(), counters);
        }
        status_sent
    }

    /// SeatCommand: every `SEAT_COMMAND.cycle_ms`, and at once when a move
    /// changes (a stop reaches the seat in the cycle that decided it).
    pub fn seat(&mut self, bus: &mut impl Bus, now_s: f64, moves: [SeatMove; 4], cycle_s: f64, counters: &mut Counters) {
        let changed = self.last_seat_moves != Some(moves);
        let due = due(&mut self.next_seat_s, now_s, defs::SEAT_COMMAND.cycle_ms as f64 * 1e-3, cycle_s);
        if changed || due {
            send(bus, &SeatCommand { counter: self.seat_counter.next_value(), moves }.encode(), counters);
            self.last_seat_moves = Some(moves);
        }
    }

    /// After the loop has ended: the zero command with Enable off, retried
    /// while the transmit queue is full (up to `tries` times, `wait`
    /// between), so the drive boards hear it even from a congested bus.
    /// Returns whether it went out. Not for the real-time loop (it may
    /// sleep).
    pub fn final_zero(&mut self, bus: &mut impl Bus, tries: u32, wait: std::time::Duration, counters: &mut Counters) -> bool {
        let cmd = VoltageCommand { counter: self.command_counter.next_value(), enable: false, release_brake: false, voltage_v: [0.0; 2] };
        send_with_retries(bus, &cmd.encode(), tries, wait, counters)
    }
}

/// The heartbeat's NMT state for a supervisor state (after the boot-up).
fn nmt_state(state: SupervisorState) -> NmtState {
    match state {
        SupervisorState::Fault => NmtState::Stopped,
        // Inhibited: up, but not driving (as while waiting for neutral).
        SupervisorState::Init | SupervisorState::WaitNeutral | SupervisorState::Inhibited => NmtState::PreOperational,
        _ => NmtState::Operational,
    }
}

/// Whether a periodic frame is due in the cycle at `now_s`, and if so moves
/// `next_s` on. The frame keeps its own grid: the next time is the last due
/// time plus the period, not now plus the period (which slipped a whole
/// cycle whenever a wake-up came a little earlier than the one before:
/// DaemonStatus went out at 19.8 Hz instead of 20 over vcan). A cycle is due
/// when the grid time falls within half a control period of it; after a gap
/// longer than the period (a stall, or the first cycle) the grid restarts
/// from now.
fn due(next_s: &mut f64, now_s: f64, period_s: f64, cycle_period_s: f64) -> bool {
    if now_s + 0.5 * cycle_period_s < *next_s {
        return false;
    }
    *next_s += period_s;
    if *next_s <= now_s + 0.5 * cycle_period_s {
        *next_s = now_s + period_s;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_frames_keep_their_rate_under_wake_up_jitter() {
        // Wake-ups 0-20 µs late, in a pattern where a wake-up is often a
        // little earlier than the one before (what slipped a cycle when the
        // next time was now plus the period).
        let mut next = 0.0;
        let mut sent = 0;
        for k in 1..=10_000u32 {
            let late_s = f64::from((k * 7919) % 21) * 1e-6;
            if due(&mut next, f64::from(k) * 1e-3 + late_s, 0.050, 1e-3) {
                sent += 1;
            }
        }
        // The first cycle, then every 50 ms from 50 ms to 10 s: none slipped.
        assert_eq!(sent, 201, "10 s at 50 ms");
        // After a stall the grid restarts from the cycle that resumes.
        let mut next = 0.0;
        assert!(due(&mut next, 1.0, 0.050, 1e-3));
        assert!(!due(&mut next, 1.049, 0.050, 1e-3));
        assert!(due(&mut next, 1.050, 0.050, 1e-3));
        assert!(due(&mut next, 5.0, 0.050, 1e-3));
        assert!((next - 5.05).abs() < 1e-12, "{next}");
    }
}
