//! The other nodes on the bus: the tilt sensor, the test telemetry, every
//! node's heartbeat, and the flood fault's unrelated traffic.

use crate::{Emulator, FLOOD_ID, FaultKind, HEARTBEAT_NODES, TX_INC};
use can_bus::Bus;
use can_proto::{Frame, Heartbeat, Inclinometer, NmtState, PlantTruth};
use epw_model::PlantOutput;

impl Emulator {
    /// The tilt sensor's pitch and roll of the chassis `out`, at its period.
    pub(crate) fn send_inclinometer(&mut self, bus: &mut impl Bus, t: f64, out: &PlantOutput) {
        if t + 1e-9 >= self.next_inclinometer_s {
            self.next_inclinometer_s = t + self.cfg.inclinometer_period_ms * 1e-3;
            let counter = self.next_counter(TX_INC, t);
            let m = Inclinometer { counter, pitch_rad: out.pitch_rad, roll_rad: out.roll_rad };
            self.send_stream(bus, TX_INC, m.encode(), t);
        }
    }

    /// The test telemetry: where the chassis `out` truly is (PlantTruth).
    pub(crate) fn send_truth(&mut self, bus: &mut impl Bus, t: f64, out: &PlantOutput) {
        if t + 1e-9 >= self.next_truth_s {
            self.next_truth_s = t + self.cfg.truth_period_ms * 1e-3;
            let [x, y, z] = out.world_m;
            self.send(bus, &PlantTruth { x_m: x, y_m: y, z_m: z, heading_rad: out.state.pose.heading_rad }.encode());
        }
    }

    /// The nodes' heartbeats, one node per period (each node keeps its own
    /// timer, as CANopen nodes do): never five frames at once in one
    /// period, which on a paced wire would push the next period's feedback
    /// late.
    pub(crate) fn send_heartbeat(&mut self, bus: &mut impl Bus, t: f64) {
        if t + 1e-9 >= self.next_heartbeat_s {
            self.next_heartbeat_s = t + self.cfg.heartbeat_period_ms * 1e-3;
            self.heartbeats_left = HEARTBEAT_NODES.len();
        }
        if self.heartbeats_left > 0 {
            let node = HEARTBEAT_NODES[HEARTBEAT_NODES.len() - self.heartbeats_left];
            self.heartbeats_left -= 1;
            // CiA 402 drives send their own heartbeats (0x1017).
            let own = self.cia402.is_some() && matches!(node, can_proto::defs::Node::DriveR | can_proto::defs::Node::DriveL);
            if !own && !self.fault_on(t, |k| matches!(k, FaultKind::StopHeartbeats)) {
                let state = if self.step_index <= HEARTBEAT_NODES.len() as u64 { NmtState::BootUp } else { NmtState::Operational };
                self.send(bus, &Heartbeat { node, state }.encode());
            }
        }
    }

    /// The flood fault: unrelated frames at its rate over the `periods`
    /// just run (a credit carries the fractions).
    pub(crate) fn send_flood(&mut self, bus: &mut impl Bus, t: f64, periods: u32) {
        let period = self.cfg.period_ms * 1e-3;
        let flood_rate =
            self.faults_now(t).filter_map(|k| if let FaultKind::Flood { rate_hz } = k { Some(rate_hz) } else { None }).fold(0.0, f64::max);
        if flood_rate > 0.0 {
            self.flood_credit += flood_rate * period * periods.max(1) as f64;
            while self.flood_credit >= 1.0 {
                self.flood_credit -= 1.0;
                let n = self.counters.frames_tx.to_le_bytes();
                self.send(bus, &Frame { id: FLOOD_ID, len: 8, data: n });
            }
        } else {
            self.flood_credit = 0.0;
        }
    }
}
