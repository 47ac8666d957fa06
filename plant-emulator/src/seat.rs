//! The seat module (docs/driving.md, "Seating"): four actuators (tilt,
//! recline, leg rests, lift), each moving at its rate while a SeatCommand
//! fresher than `COMMAND_TIMEOUT_S` asks, within its travel; their angle
//! sensors in SeatStatus every 50 ms. And the user's seat controls on the
//! joystick module: SeatRequest every 50 ms (hold to run). Fitted by a
//! scenario's `[seat]` or `PlantCommand::SeatFit`; faults: `SeatSilent`,
//! `SeatImplausible`, `SeatRunaway`.

use crate::scenario::SeatPlay;
use crate::{Emulator, FaultKind, TX_SEAT, TX_SEAT_REQ};
use can_bus::Bus;
use can_proto::defs;
use can_proto::e2e::AliveChecker;
use can_proto::{Actuator, SeatCommand, SeatMove, SeatRequest, SeatStatus};

/// An actuator stops when its command is older than this, s (the seat
/// module's own watchdog: three of epwd's periods).
pub const COMMAND_TIMEOUT_S: f64 = 0.15;

/// The emulated seat: the true angles, what moves them, its frames.
#[derive(Debug, Clone, Copy)]
pub struct SeatModule {
    /// The true angles `[tilt, recline, legs, lift]`, degrees.
    pub angle_deg: [f64; 4],
    /// Each actuator's rate, deg/s.
    pub rate_deg_s: [f64; 4],
    /// Each actuator's travel `(min, max)`, degrees.
    pub travel_deg: [(f64, f64); 4],
    /// The moves last commanded and when.
    pub moves: [SeatMove; 4],
    /// When the last valid SeatCommand came.
    pub command_s: Option<f64>,
    /// Whether each actuator moved in the last period.
    pub moving: [bool; 4],
    /// SeatCommands refused (CRC, length, counter).
    pub commands_rejected: u64,
    checker: AliveChecker,
    next_status_s: f64,
}

impl SeatModule {
    /// A seat at these angles with the shipped `[seating]`'s actuators.
    pub fn at(angle_deg: [f64; 4]) -> SeatModule {
        let c = SHIPPED_ACTUATORS;
        SeatModule {
            angle_deg,
            rate_deg_s: c.map(|a| a.2),
            travel_deg: c.map(|a| (a.0, a.1)),
            moves: [SeatMove::Stop; 4],
            command_s: None,
            moving: [false; 4],
            commands_rejected: 0,
            checker: AliveChecker::default(),
            next_status_s: 0.0,
        }
    }

    /// Whether any actuator moved in the last period.
    pub fn any_moving(&self) -> bool {
        self.moving.iter().any(|m| *m)
    }
}

/// The shipped seat's actuators `(min, max, rate)`, degrees and deg/s:
/// config/epwd.toml's `[seating]` (the emulator does not link the cycle;
/// `tests/tests/seating.rs` holds the two equal).
pub const SHIPPED_ACTUATORS: [(f64, f64, f64); 4] = [(0.0, 45.0, 4.0), (0.0, 60.0, 4.0), (0.0, 80.0, 5.0), (0.0, 40.0, 3.0)];

/// Checks angles `[tilt, recline, legs, lift]` against the shipped
/// actuators' travel: the first out of it as `(its key, why)`.
pub fn check_angles(angle_deg: [f64; 4]) -> Result<(), (String, String)> {
    for ((a, (lo, hi, _)), key) in angle_deg.into_iter().zip(SHIPPED_ACTUATORS).zip(["tilt", "recline", "legs", "lift"]) {
        if !(a.is_finite() && a >= lo && a <= hi) {
            return Err((format!("{key}_deg"), format!("must be within the actuator's travel [{lo}, {hi}] (got {a})")));
        }
    }
    Ok(())
}

/// The user's seat controls, as the joystick module sends them.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SeatControls {
    /// What is held (`None`: nothing).
    pub held: Option<SeatRequest>,
    /// A scenario's request and its window `(request, start, end)`.
    pub play: Option<(SeatRequest, f64, f64)>,
    pub next_s: f64,
}

impl Emulator {
    /// Fits the seat module at these angles.
    pub fn fit_seat(&mut self, angle_deg: [f64; 4]) {
        self.seat = Some(SeatModule::at(angle_deg));
    }

    /// Plays a scenario's `[seat]`: the seat at its angles, and its request
    /// held over its window.
    pub fn play_seat(&mut self, p: SeatPlay) {
        self.fit_seat(p.angles());
        self.seat_controls.play = p.request.request().map(|r| (r, p.request_start_s, p.request_start_s + p.request_duration_s));
    }

    /// The seat module, if fitted.
    pub fn seat(&self) -> Option<&SeatModule> {
        self.seat.as_ref()
    }

    /// Holds the user's seat control so (`SeatControl::None`: let go).
    pub(crate) fn hold_seat(&mut self, c: SeatControl) {
        self.seat_controls.held = c.request();
    }

    /// A SeatCommand from the bus.
    pub(crate) fn seat_command(&mut self, frame: &can_proto::Frame, t: f64) {
        let Some(s) = &mut self.seat else {
            self.counters.ignored += 1;
            return;
        };
        match SeatCommand::decode(frame) {
            Ok(c) if s.checker.check(c.counter).usable() => {
                s.moves = c.moves;
                s.command_s = Some(t);
            }
            _ => s.commands_rejected += 1,
        }
    }

    /// The actuators over one period from `t`.
    pub(crate) fn advance_seat(&mut self, t: f64, dt: f64) {
        let runaway = self.fault_on(t, |k| matches!(k, FaultKind::SeatRunaway));
        let Some(s) = &mut self.seat else { return };
        let fresh = s.command_s.is_some_and(|c| t - c <= COMMAND_TIMEOUT_S);
        for k in 0..4 {
            let mut sign = if fresh { s.moves[k].sign() } else { 0.0 };
            if runaway && k == 0 {
                sign = 1.0;
            }
            let (lo, hi) = s.travel_deg[k];
            let a = (s.angle_deg[k] + sign * s.rate_deg_s[k] * dt).clamp(lo, hi);
            s.moving[k] = a != s.angle_deg[k];
            s.angle_deg[k] = a;
        }
    }

    /// SeatStatus and the user's SeatRequest, each at its period.
    pub(crate) fn send_seat(&mut self, bus: &mut impl Bus, t: f64) {
        let period_s = defs::SEAT_STATUS.cycle_ms as f64 * 1e-3;
        let silent = self.fault_on(t, |k| matches!(k, FaultKind::SeatSilent));
        let implausible = self.fault_on(t, |k| matches!(k, FaultKind::SeatImplausible));
        if let Some(s) = self.seat
            && t + 1e-9 >= s.next_status_s
        {
            if let Some(m) = &mut self.seat {
                m.next_status_s = t + period_s;
            }
            if !silent {
                let mut angle_deg = s.angle_deg;
                if implausible {
                    angle_deg[0] = 90.0;
                }
                let counter = self.next_counter(TX_SEAT, t);
                self.send(bus, &SeatStatus { counter, angle_deg, module_fault: false }.encode());
            }
        }
        let req_period_s = defs::SEAT_REQUEST.cycle_ms as f64 * 1e-3;
        if self.seat.is_some() && t + 1e-9 >= self.seat_controls.next_s {
            self.seat_controls.next_s = t + req_period_s;
            let c = self.seat_controls;
            let played = c.play.filter(|&(_, a, b)| t + 1e-9 >= a && t < b).map(|(r, _, _)| r);
            let r = c.held.or(played).unwrap_or_default();
            let counter = self.next_counter(TX_SEAT_REQ, t);
            self.send(bus, &SeatRequest { counter, ..r }.encode());
        }
    }
}

/// A seat control the user holds, by name (a scenario's `[seat] request`,
/// the control socket's `seat_control`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeatControl {
    /// Nothing held.
    #[default]
    None,
    /// Tilt back.
    TiltUp,
    /// Tilt forward.
    TiltDown,
    /// Recline.
    ReclineUp,
    /// Bring the backrest up.
    ReclineDown,
    /// Raise the leg rests.
    LegsUp,
    /// Lower the leg rests.
    LegsDown,
    /// Raise the seat.
    LiftUp,
    /// Lower the seat.
    LiftDown,
    /// Go to memory position 1.
    #[serde(rename = "memory_1")]
    Memory1,
    /// Memory position 2.
    #[serde(rename = "memory_2")]
    Memory2,
    /// Memory position 3.
    #[serde(rename = "memory_3")]
    Memory3,
    /// Memory position 4.
    #[serde(rename = "memory_4")]
    Memory4,
}

impl SeatControl {
    /// What the joystick module sends while it is held (`None`: nothing).
    pub fn request(self) -> Option<SeatRequest> {
        use SeatControl as C;
        let (actuator, movement, memory) = match self {
            C::None => return None,
            C::TiltUp => (Actuator::Tilt, SeatMove::Raise, 0),
            C::TiltDown => (Actuator::Tilt, SeatMove::Lower, 0),
            C::ReclineUp => (Actuator::Recline, SeatMove::Raise, 0),
            C::ReclineDown => (Actuator::Recline, SeatMove::Lower, 0),
            C::LegsUp => (Actuator::Legs, SeatMove::Raise, 0),
            C::LegsDown => (Actuator::Legs, SeatMove::Lower, 0),
            C::LiftUp => (Actuator::Lift, SeatMove::Raise, 0),
            C::LiftDown => (Actuator::Lift, SeatMove::Lower, 0),
            C::Memory1 => (Actuator::None, SeatMove::Stop, 1),
            C::Memory2 => (Actuator::None, SeatMove::Stop, 2),
            C::Memory3 => (Actuator::None, SeatMove::Stop, 3),
            C::Memory4 => (Actuator::None, SeatMove::Stop, 4),
        };
        Some(SeatRequest { counter: 0, actuator, movement, memory })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seat_controls_by_name() {
        for (name, c) in [("\"tilt_up\"", SeatControl::TiltUp), ("\"memory_1\"", SeatControl::Memory1), ("\"none\"", SeatControl::None)] {
            assert_eq!(serde_json::from_str::<SeatControl>(name).unwrap(), c);
            assert_eq!(serde_json::to_string(&c).unwrap(), name);
        }
        assert!(serde_json::from_str::<SeatControl>("\"memory1\"").is_err());
        assert_eq!(SeatControl::Memory4.request().unwrap().memory, 4);
        assert_eq!(SeatControl::None.request(), None);
    }

    #[test]
    fn a_seat_beyond_its_travel_is_refused_by_key() {
        assert!(check_angles([0.0, 10.0, 80.0, 40.0]).is_ok());
        assert_eq!(check_angles([0.0, 61.0, 0.0, 0.0]).unwrap_err().0, "recline_deg");
        assert_eq!(check_angles([f64::NAN, 0.0, 0.0, 0.0]).unwrap_err().0, "tilt_deg");
        let e = crate::Scenario::parse("duration_s = 1.0\n[seat]\nlift_deg = 41.0\n").unwrap_err();
        assert_eq!(e.key, "seat.lift_deg", "{e}");
        let e = crate::Scenario::parse("duration_s = 1.0\n[seat]\nrequest = \"kettle\"\n").unwrap_err();
        assert!(e.key.starts_with("seat"), "{e}");
        let e = crate::Scenario::parse("duration_s = 1.0\n[seat]\nrequest_duration_s = -1.0\n").unwrap_err();
        assert_eq!(e.key, "seat.request_duration_s", "{e}");
        let mut emu =
            crate::Emulator::new(crate::PlantConfig::default(), epw_model::Params::default(), epw_model::Ground::FLAT, None, vec![]);
        let c = crate::PlantCommand::SeatControl { control: SeatControl::TiltUp };
        assert!(emu.apply(c).unwrap_err().contains("no seat module"), "a control before a seat is fitted");
        assert!(emu.apply(crate::PlantCommand::SeatFit { tilt_deg: 50.0, recline_deg: 0.0, legs_deg: 0.0, lift_deg: 0.0 }).is_err());
        assert!(emu.apply(crate::PlantCommand::SeatFit { tilt_deg: 5.0, recline_deg: 0.0, legs_deg: 0.0, lift_deg: 0.0 }).is_ok());
        assert!(emu.apply(c).is_ok());
    }
}
