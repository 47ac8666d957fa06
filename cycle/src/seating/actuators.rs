//! The seat's state between cycles. [`Seat::sense`] judges each new
//! SeatStatus: a module fault, an angle beyond its actuator's travel (by
//! `range_margin_deg`), a step between two frames that no actuator makes at
//! its rate, or an actuator that nobody moves drifting from where it
//! settled (`uncommanded_deg`) is implausible, latched until a reset with
//! the seat plausible again; silence is a stop until the module is heard.
//! Each is a drive inhibit, and so is a seat above a top band. From the
//! angles, the drive's speed cap ([`super::speed_cap_m_s`]).
//!
//! [`Seat::command`] makes the user's SeatRequest (hold to run) into each
//! actuator's move, only where the drive logic says the chair may let the
//! seat move (at standstill, nothing asking to drive) and the seat is
//! heard and plausible; a request refused is counted once, as is each one
//! granted. A memory position moves each of its actuators towards its
//! angle and stops it within `landing_deg`.

use super::{SeatingConfig, speed_cap_m_s};
use can_proto::{SeatMove, SeatRequest, SeatStatus};

/// An actuator this long after its move ended has settled: its angle
/// then is where it must stay, s.
pub const SETTLE_S: f64 = 0.3;

/// Why the seat is implausible.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeatFault {
    /// The module reported a fault of its own.
    ModuleFault,
    /// An angle beyond its actuator's travel (the actuator's index).
    OutOfRange(usize),
    /// A step between two frames faster than the actuator moves.
    Jump(usize),
    /// An actuator nobody moves has moved.
    Uncommanded(usize),
}

impl SeatFault {
    /// Its name, for the status and the journal.
    pub fn name(self) -> &'static str {
        match self {
            SeatFault::ModuleFault => "module-fault",
            SeatFault::OutOfRange(_) => "out-of-range",
            SeatFault::Jump(_) => "jump",
            SeatFault::Uncommanded(_) => "uncommanded",
        }
    }
}

/// What the seat allows the drive this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeatSense {
    /// The angles as last heard `[tilt, recline, legs, lift]`, degrees.
    pub angle_deg: Option<[f64; 4]>,
    /// The drive's top speed, m/s (infinite: no cap; 0 while inhibited).
    pub cap_m_s: f64,
    /// An actuator is above its top band: driving locked.
    pub locked: bool,
    /// A seat module is fitted and its SeatStatus is silent.
    pub silent: bool,
    /// The seat is implausible (latched).
    pub implausible: Option<SeatFault>,
}

impl Default for SeatSense {
    fn default() -> Self {
        SeatSense { angle_deg: None, cap_m_s: f64::INFINITY, locked: false, silent: false, implausible: None }
    }
}

impl SeatSense {
    /// Whether the seat inhibits driving.
    pub fn inhibits(&self) -> bool {
        self.locked || self.silent || self.implausible.is_some()
    }
}

/// Whether the chair lets the seat move this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeatPermit {
    /// At standstill, nothing asking to drive, parked on the brakes.
    Granted,
    /// At standstill and nothing asking to drive, the brakes still
    /// closing: the seat waits (neither granted nor refused).
    Pending,
    /// Moving, or something asks the chair to drive.
    Refused,
}

/// What [`Seat::command`] did this cycle, for the counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SeatEvent {
    /// A request was granted (or granted again after a refusal).
    pub started: bool,
    /// A request was refused (the chair not at standstill, the seat silent
    /// or implausible, a memory position not configured).
    pub refused: bool,
    /// A memory position has landed.
    pub landed: bool,
    /// The seat has just become implausible.
    pub implausible: bool,
}

/// The seat's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seat {
    moves: [SeatMove; 4],
    /// The newest frame's time and angles.
    last_frame: Option<(f64, [f64; 4])>,
    implausible: Option<SeatFault>,
    became_implausible: bool,
    /// Where each actuator not moving settled, and when its move ended.
    settled: [Option<f64>; 4],
    stopped_s: [f64; 4],
    /// The standing request and whether it is granted.
    request: Option<(can_proto::Actuator, SeatMove, u8)>,
    granted: Option<bool>,
    /// A memory position's actuators that have landed, and whether the
    /// landing was counted.
    landed: [bool; 4],
    landing_counted: bool,
    sense: SeatSense,
}

impl Default for Seat {
    fn default() -> Self {
        Seat {
            moves: [SeatMove::Stop; 4],
            last_frame: None,
            implausible: None,
            became_implausible: false,
            settled: [None; 4],
            stopped_s: [f64::NEG_INFINITY; 4],
            request: None,
            granted: None,
            landed: [false; 4],
            landing_counted: false,
            sense: SeatSense::default(),
        }
    }
}

impl Seat {
    /// The moves last commanded `[tilt, recline, legs, lift]`.
    pub fn moves(&self) -> [SeatMove; 4] {
        self.moves
    }

    /// What the last [`Seat::sense`] said.
    pub fn last_sense(&self) -> SeatSense {
        self.sense
    }

    /// Judges the newest SeatStatus (heard within `timeout_ms` at `now_s`)
    /// and says what the seat allows the drive. `reset`: a fault reset was
    /// asked for (an implausible seat clears if it reads plausible now).
    pub fn sense(&mut self, cfg: &SeatingConfig, status: Option<(SeatStatus, f64)>, now_s: f64, reset: bool) -> SeatSense {
        if !cfg.enabled {
            self.sense = SeatSense::default();
            return self.sense;
        }
        let heard = status.filter(|&(_, t)| (now_s - t) * 1e3 <= cfg.timeout_ms);
        if let Some((m, t)) = heard
            && self.last_frame.map(|(lt, _)| lt) != Some(t)
        {
            let fault = self.check(cfg, &m, t);
            if self.implausible.is_none() && fault.is_some() {
                self.implausible = fault;
                self.became_implausible = true;
            }
            self.last_frame = Some((t, m.angle_deg));
        }
        if reset && self.implausible.is_some() && heard.is_some_and(|(m, _)| !m.module_fault && in_travel(cfg, &m.angle_deg)) {
            self.implausible = None;
            self.settled = [None; 4];
            self.stopped_s = [now_s; 4];
        }
        let angle_deg = self.last_frame.map(|(_, a)| a);
        let (cap_m_s, locked) = match (heard, self.implausible) {
            (Some((m, _)), None) => match speed_cap_m_s(&m.angle_deg, cfg) {
                Some(c) => (c, false),
                None => (0.0, true),
            },
            _ => (0.0, false),
        };
        self.sense = SeatSense { angle_deg, cap_m_s, locked, silent: heard.is_none(), implausible: self.implausible };
        self.sense
    }

    /// A new frame's plausibility.
    fn check(&mut self, cfg: &SeatingConfig, m: &SeatStatus, t: f64) -> Option<SeatFault> {
        if m.module_fault {
            return Some(SeatFault::ModuleFault);
        }
        let mut fault = None;
        for k in 0..4 {
            let (a, c) = (m.angle_deg[k], &cfg.actuators[k]);
            if !(a >= c.min_deg - cfg.range_margin_deg && a <= c.max_deg + cfg.range_margin_deg) {
                fault = fault.or(Some(SeatFault::OutOfRange(k)));
            }
            if let Some((lt, la)) = self.last_frame
                && (a - la[k]).abs() > c.rate_deg_s * (t - lt).max(0.0) * 1.5 + 0.3
            {
                fault = fault.or(Some(SeatFault::Jump(k)));
            }
            if self.moves[k] == SeatMove::Stop && t - self.stopped_s[k] >= SETTLE_S {
                match self.settled[k] {
                    None => self.settled[k] = Some(a),
                    Some(s) if (a - s).abs() > cfg.uncommanded_deg => fault = fault.or(Some(SeatFault::Uncommanded(k))),
                    Some(_) => {}
                }
            }
        }
        fault
    }

    /// Whether a request stands (heard within `request_timeout_ms`).
    pub fn requested(cfg: &SeatingConfig, request: Option<(SeatRequest, f64)>, now_s: f64) -> bool {
        cfg.enabled && request.is_some_and(|(r, t)| (now_s - t) * 1e3 <= cfg.request_timeout_ms && r.any())
    }

    /// Each actuator's move this cycle from the user's request (heard within
    /// `request_timeout_ms`), as `permit` allows and where the seat is
    /// heard and plausible.
    pub fn command(
        &mut self,
        cfg: &SeatingConfig,
        request: Option<(SeatRequest, f64)>,
        permit: SeatPermit,
        now_s: f64,
    ) -> ([SeatMove; 4], SeatEvent) {
        let mut event = SeatEvent { implausible: std::mem::take(&mut self.became_implausible), ..SeatEvent::default() };
        if !cfg.enabled {
            return ([SeatMove::Stop; 4], event);
        }
        let req = request.filter(|&(r, t)| (now_s - t) * 1e3 <= cfg.request_timeout_ms && r.any()).map(|(r, _)| r);
        let key = req.map(|r| (r.actuator, r.movement, r.memory));
        if key != self.request {
            self.request = key;
            self.granted = None;
            self.landed = [false; 4];
            self.landing_counted = false;
        }
        let mut moves = [SeatMove::Stop; 4];
        if let Some(r) = req {
            let angles = self.last_frame.map(|(_, a)| a);
            let memory = (r.memory != 0).then(|| cfg.memories().get(r.memory as usize - 1).copied());
            let seat_ok = !self.sense.silent && self.implausible.is_none() && angles.is_some();
            let possible = seat_ok && !matches!(memory, Some(None));
            let allowed = possible && permit == SeatPermit::Granted;
            let waiting = possible && permit == SeatPermit::Pending;
            if !waiting && self.granted != Some(allowed) {
                event.started |= allowed;
                event.refused |= !allowed;
                self.granted = Some(allowed);
            }
            if allowed && let Some(a) = angles {
                match memory {
                    Some(Some(pos)) => {
                        let targets = pos.targets();
                        for k in 0..4 {
                            let Some(target) = targets[k] else { continue };
                            let err = target - a[k];
                            if !self.landed[k] && err.abs() <= cfg.landing_deg {
                                self.landed[k] = true;
                            }
                            if !self.landed[k] {
                                moves[k] = if err > 0.0 { SeatMove::Raise } else { SeatMove::Lower };
                            }
                        }
                        let all = (0..4).all(|k| targets[k].is_none() || self.landed[k]);
                        if all && !self.landing_counted {
                            self.landing_counted = true;
                            event.landed = true;
                        }
                    }
                    _ => {
                        if let Some(k) = r.actuator.index() {
                            let c = &cfg.actuators[k];
                            let at_end = match r.movement {
                                SeatMove::Raise => a[k] >= c.max_deg,
                                SeatMove::Lower => a[k] <= c.min_deg,
                                SeatMove::Stop => true,
                            };
                            if !at_end {
                                moves[k] = r.movement;
                            }
                        }
                    }
                }
            }
        }
        for k in 0..4 {
            if moves[k] != self.moves[k] {
                if moves[k] == SeatMove::Stop {
                    self.stopped_s[k] = now_s;
                }
                self.settled[k] = None;
            }
        }
        self.moves = moves;
        (moves, event)
    }
}

/// Every angle within its actuator's travel (and finite).
fn in_travel(cfg: &SeatingConfig, angle_deg: &[f64; 4]) -> bool {
    angle_deg.iter().zip(&cfg.actuators).all(|(a, c)| *a >= c.min_deg - cfg.range_margin_deg && *a <= c.max_deg + cfg.range_margin_deg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_proto::Actuator;

    fn cfg() -> SeatingConfig {
        SeatingConfig { enabled: true, ..SeatingConfig::default() }
    }

    fn status(angle_deg: [f64; 4]) -> SeatStatus {
        SeatStatus { counter: 0, angle_deg, module_fault: false }
    }

    fn request(actuator: Actuator, movement: SeatMove, memory: u8) -> SeatRequest {
        SeatRequest { counter: 0, actuator, movement, memory }
    }

    #[test]
    fn a_move_only_at_standstill_and_each_refusal_counted_once() {
        let c = cfg();
        let mut s = Seat::default();
        let up = request(Actuator::Tilt, SeatMove::Raise, 0);
        s.sense(&c, Some((status([0.0; 4]), 0.0)), 0.0, false);
        let (m, e) = s.command(&c, Some((up, 0.0)), SeatPermit::Refused, 0.0);
        assert_eq!((m, e.refused, e.started), ([SeatMove::Stop; 4], true, false));
        let (_, e) = s.command(&c, Some((up, 0.0)), SeatPermit::Refused, 0.001);
        assert!(!e.refused, "the same standing request refused once");
        // Waiting for the brakes: neither.
        let mut w = Seat::default();
        w.sense(&c, Some((status([0.0; 4]), 0.0)), 0.0, false);
        let (m, e) = w.command(&c, Some((up, 0.0)), SeatPermit::Pending, 0.0);
        assert_eq!((m, e), ([SeatMove::Stop; 4], SeatEvent::default()));
        let (m, e) = w.command(&c, Some((up, 0.0)), SeatPermit::Granted, 0.001);
        assert_eq!((m[0], e.started, e.refused), (SeatMove::Raise, true, false));
        let (m, e) = s.command(&c, Some((up, 0.0)), SeatPermit::Granted, 0.002);
        assert_eq!((m[0], e.started), (SeatMove::Raise, true));
        // Driving asked for: stops at once, counted as refused.
        let (m, e) = s.command(&c, Some((up, 0.0)), SeatPermit::Refused, 0.003);
        assert_eq!((m[0], e.refused), (SeatMove::Stop, true));
        // Let go (the request stale): nothing moves, nothing counted.
        let (m, e) = s.command(&c, Some((up, 0.0)), SeatPermit::Granted, 0.2);
        assert_eq!((m, e), ([SeatMove::Stop; 4], SeatEvent::default()));
        // At the end of its travel it does not drive on.
        s.sense(&c, Some((status([45.0, 0.0, 0.0, 0.0]), 0.3)), 0.3, false);
        let (m, _) = s.command(&c, Some((up, 0.3)), SeatPermit::Granted, 0.3);
        assert_eq!(m[0], SeatMove::Stop);
        // A memory position not configured is refused.
        let (m, e) = s.command(&c, Some((request(Actuator::None, SeatMove::Stop, 3), 0.3)), SeatPermit::Granted, 0.301);
        assert_eq!((m, e.refused), ([SeatMove::Stop; 4], true));
    }

    #[test]
    fn a_memory_position_moves_each_actuator_to_within_landing() {
        let mut c = cfg();
        c.memories[1] = super::super::config::MemoryPosition { tilt_deg: Some(20.0), lift_deg: Some(5.0), ..Default::default() };
        c.n_memories = 2;
        let mut s = Seat::default();
        let r = request(Actuator::None, SeatMove::Stop, 2);
        s.sense(&c, Some((status([19.2, 10.0, 0.0, 5.8]), 0.0)), 0.0, false);
        let (m, e) = s.command(&c, Some((r, 0.0)), SeatPermit::Granted, 0.0);
        assert_eq!(m, [SeatMove::Raise, SeatMove::Stop, SeatMove::Stop, SeatMove::Lower]);
        assert!(e.started && !e.landed);
        s.sense(&c, Some((status([19.6, 10.0, 0.0, 5.6]), 0.05)), 0.05, false);
        let (m, _) = s.command(&c, Some((r, 0.05)), SeatPermit::Granted, 0.05);
        assert_eq!(m, [SeatMove::Stop, SeatMove::Stop, SeatMove::Stop, SeatMove::Lower], "tilt within 0.5°: landed");
        s.sense(&c, Some((status([19.6, 10.0, 0.0, 5.4]), 0.1)), 0.1, false);
        let (m, e) = s.command(&c, Some((r, 0.1)), SeatPermit::Granted, 0.1);
        assert_eq!((m, e.landed), ([SeatMove::Stop; 4], true));
    }

    #[test]
    fn silence_a_jump_a_module_fault_and_motion_nobody_asked_for_each_inhibit() {
        let c = cfg();
        let mut s = Seat::default();
        assert!(s.sense(&c, None, 0.0, false).silent, "required from the start");
        let ok = s.sense(&c, Some((status([0.0; 4]), 0.0)), 0.0, false);
        assert!(!ok.inhibits() && ok.cap_m_s.is_infinite());
        assert!(s.sense(&c, Some((status([0.0; 4]), 0.0)), 0.201, false).silent);
        // A jump of 5° in 50 ms: implausible, latched.
        let j = s.sense(&c, Some((status([5.0, 0.0, 0.0, 0.0]), 0.25)), 0.25, false);
        assert_eq!(j.implausible, Some(SeatFault::Jump(0)));
        let (_, e) = s.command(&c, None, SeatPermit::Granted, 0.25);
        assert!(e.implausible);
        assert!(s.sense(&c, Some((status([5.0, 0.0, 0.0, 0.0]), 0.3)), 0.3, false).inhibits(), "latched");
        assert!(!s.sense(&c, Some((status([5.0, 0.0, 0.0, 0.0]), 0.35)), 0.35, true).inhibits(), "reset, plausible again");
        // Not commanded, settled, then drifting 1.2°: implausible.
        for k in 0..10 {
            let t = 0.4 + 0.05 * k as f64;
            assert!(!s.sense(&c, Some((status([5.0, 0.0, 0.0, 0.0]), t)), t, false).inhibits());
        }
        let d = s.sense(&c, Some((status([5.0, 0.0, 0.0, 0.4]), 0.9)), 0.9, false);
        assert!(!d.inhibits());
        let d = s.sense(&c, Some((status([5.0, 0.0, 0.0, 0.8]), 0.95)), 0.95, false);
        assert!(!d.inhibits(), "0.8° from where it settled: within uncommanded_deg");
        let d = s.sense(&c, Some((status([5.0, 0.0, 0.0, 1.2]), 1.0)), 1.0, false);
        assert_eq!(d.implausible, Some(SeatFault::Uncommanded(3)));
        let mut s = Seat::default();
        let f = s.sense(&c, Some((SeatStatus { module_fault: true, ..status([0.0; 4]) }, 0.0)), 0.0, false);
        assert_eq!(f.implausible, Some(SeatFault::ModuleFault));
        let mut s = Seat::default();
        let r = s.sense(&c, Some((status([0.0, 0.0, 0.0, 44.0]), 0.0)), 0.0, false);
        assert_eq!(r.implausible, Some(SeatFault::OutOfRange(3)));
        // Above a top band: locked, not implausible.
        let mut s = Seat::default();
        let l = s.sense(&c, Some((status([0.0, 0.0, 0.0, 20.0]), 0.0)), 0.0, false);
        assert!(l.locked && l.implausible.is_none() && l.cap_m_s == 0.0);
        // No seat module: nothing.
        let mut s = Seat::default();
        assert_eq!(s.sense(&SeatingConfig::default(), None, 0.0, false), SeatSense::default());
    }
}
