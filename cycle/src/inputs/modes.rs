//! How a switch input (a switch array, or sip-and-puff's four classes)
//! drives: momentary, latched or single-switch scanning. One state
//! machine, stepped every cycle with the switches as read (`raw`) and as
//! debounced (`held`): what starts motion reads `held`, what ends it reads
//! `raw` (a cancel is never held up by the debounce).
//!
//! - **Momentary**: forward, reverse, left and right drive while held (a
//!   full deflection each; the profile's speeds and accelerations apply).
//! - **Latched** (cruise): a forward press latches forward until a cancel
//!   (a press of reverse or select), `latch_timeout_s` after it was latched
//!   or renewed (forward pressed again), or anything that stops the chair
//!   (the stop switch, the module's silence, a fault, an inhibit: the
//!   caller says `may_drive` false). Left and right steer while held;
//!   reverse is never latched (it drives while held, from rest), as a
//!   user who cannot turn to look should not back away on a latch.
//! - **Scanning**: forward, right, reverse, left are offered in turn, each
//!   for `scan_step_ms`; a press of select takes the offered direction,
//!   latched; the next press (or the timeout, or a stop) ends it, and the
//!   offer starts again from forward.
//!
//! After a cancel or a stop nothing drives until every switch has been let
//! go (a cancel by reverse does not become a reverse).

use super::{Held, InputsConfig};
use can_proto::{Direction, DriveMode};

/// Why a latched drive began or ended this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatchEvent {
    /// A direction latched.
    Latched,
    /// The latched direction pressed again: its timeout starts again.
    Renewed,
    /// The user cancelled it.
    Cancelled,
    /// `latch_timeout_s` ran out.
    TimedOut,
    /// Something stopped the chair (the stop switch, silence, a fault).
    Aborted,
}

/// One step's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveStep {
    /// The deflection it is worth, `(x right, y forward)`.
    pub xy: (f64, f64),
    /// What is latched.
    pub latched: Direction,
    /// What scanning offers.
    pub offer: Direction,
    /// A latch's beginning or end.
    pub event: Option<LatchEvent>,
}

impl DriveStep {
    /// Nothing drives, nothing latched or offered.
    fn still(event: Option<LatchEvent>) -> DriveStep {
        DriveStep { xy: (0.0, 0.0), latched: Direction::None, offer: Direction::None, event }
    }
}

/// Scanning's order: clockwise from forward.
const SCAN: [Direction; 4] = [Direction::Forward, Direction::Right, Direction::Reverse, Direction::Left];

/// The state of a switch input's drive.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DirectionDrive {
    /// The latched direction and when it was latched or renewed.
    latch: Option<(Direction, f64)>,
    /// Nothing drives until every switch is let go.
    hold_off: bool,
    /// Scanning's offer and since when.
    scan: Option<(usize, f64)>,
    last_raw: Held,
    last_held: Held,
}

impl DirectionDrive {
    /// One cycle: `raw` as read, `held` as debounced, `may_drive` whether
    /// the chair may move on this input now (the supervisor Ready or
    /// Driving, the module heard, the stop switch closed).
    pub fn step(&mut self, mode: DriveMode, raw: Held, held: Held, may_drive: bool, now_s: f64, c: &InputsConfig) -> DriveStep {
        let rose = |now: bool, before: bool| now && !before;
        let (raw_before, held_before) = (self.last_raw, self.last_held);
        self.last_raw = raw;
        self.last_held = held;
        let mut event = None;
        if !may_drive {
            if self.latch.take().is_some() {
                event = Some(LatchEvent::Aborted);
            }
            self.scan = None;
            self.hold_off = true;
            return DriveStep::still(event);
        }
        if self.hold_off && raw.none() {
            self.hold_off = false;
        }
        let timed_out = |since: f64| now_s - since > c.latch_timeout_s;
        let steer = |h: &Held| f64::from(h.right as u8) - f64::from(h.left as u8);
        match mode {
            DriveMode::Proportional | DriveMode::Momentary => {
                self.latch = None;
                self.scan = None;
                if self.hold_off {
                    return DriveStep::still(event);
                }
                let y = f64::from(held.forward as u8) - f64::from(held.reverse as u8);
                DriveStep { xy: (steer(&held), y), latched: Direction::None, offer: Direction::None, event }
            }
            DriveMode::Latched => {
                self.scan = None;
                if let Some((dir, since)) = self.latch {
                    if rose(raw.reverse, raw_before.reverse) || rose(raw.select, raw_before.select) {
                        self.end(LatchEvent::Cancelled, &mut event);
                    } else if timed_out(since) {
                        self.end(LatchEvent::TimedOut, &mut event);
                    } else if rose(held.forward, held_before.forward) {
                        self.latch = Some((dir, now_s));
                        event = Some(LatchEvent::Renewed);
                    }
                } else if !self.hold_off && rose(held.forward, held_before.forward) {
                    self.latch = Some((Direction::Forward, now_s));
                    event = Some(LatchEvent::Latched);
                }
                if self.hold_off {
                    return DriveStep::still(event);
                }
                let latched = self.latch.map_or(Direction::None, |(d, _)| d);
                let y = if latched == Direction::Forward { 1.0 } else { -f64::from(held.reverse as u8) };
                DriveStep { xy: (steer(&held), y), latched, offer: Direction::None, event }
            }
            DriveMode::Scanning => {
                if let Some((dir, since)) = self.latch {
                    if rose(raw.select, raw_before.select) {
                        self.end(LatchEvent::Cancelled, &mut event);
                    } else if timed_out(since) {
                        self.end(LatchEvent::TimedOut, &mut event);
                    } else {
                        let xy = match dir {
                            Direction::Forward => (0.0, 1.0),
                            Direction::Reverse => (0.0, -1.0),
                            Direction::Left => (-1.0, 0.0),
                            Direction::Right => (1.0, 0.0),
                            Direction::None => (0.0, 0.0),
                        };
                        return DriveStep { xy, latched: dir, offer: Direction::None, event };
                    }
                }
                let (mut i, mut since) = self.scan.unwrap_or((0, now_s));
                while now_s - since >= c.scan_step_ms * 1e-3 {
                    i = (i + 1) % SCAN.len();
                    since += c.scan_step_ms * 1e-3;
                }
                self.scan = Some((i, since));
                if !self.hold_off && rose(held.select, held_before.select) {
                    self.latch = Some((SCAN[i], now_s));
                    self.scan = None;
                    event = Some(LatchEvent::Latched);
                    return DriveStep { xy: (0.0, 0.0), latched: SCAN[i], offer: Direction::None, event };
                }
                DriveStep { xy: (0.0, 0.0), latched: Direction::None, offer: SCAN[i], event }
            }
        }
    }

    fn end(&mut self, why: LatchEvent, event: &mut Option<LatchEvent>) {
        self.latch = None;
        self.scan = None;
        self.hold_off = true;
        *event = Some(why);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FWD: Held = Held { forward: true, reverse: false, left: false, right: false, select: false };
    const REV: Held = Held { forward: false, reverse: true, left: false, right: false, select: false };
    const SEL: Held = Held { forward: false, reverse: false, left: false, right: false, select: true };
    const LEFT: Held = Held { forward: false, reverse: false, left: true, right: false, select: false };
    const NONE: Held = Held { forward: false, reverse: false, left: false, right: false, select: false };

    fn step(d: &mut DirectionDrive, mode: DriveMode, h: Held, t: f64) -> DriveStep {
        d.step(mode, h, h, true, t, &InputsConfig::default())
    }

    #[test]
    fn momentary_drives_only_while_held() {
        let mut d = DirectionDrive::default();
        assert_eq!(step(&mut d, DriveMode::Momentary, FWD, 0.0).xy, (0.0, 1.0));
        assert_eq!(step(&mut d, DriveMode::Momentary, NONE, 0.1).xy, (0.0, 0.0));
        assert_eq!(step(&mut d, DriveMode::Momentary, Held { left: true, reverse: true, ..NONE }, 0.2).xy, (-1.0, -1.0));
    }

    #[test]
    fn latched_forward_holds_until_cancelled_and_reverse_never_latches() {
        let m = DriveMode::Latched;
        let mut d = DirectionDrive::default();
        let s = step(&mut d, m, FWD, 0.0);
        assert_eq!((s.xy, s.latched, s.event), ((0.0, 1.0), Direction::Forward, Some(LatchEvent::Latched)));
        assert_eq!(step(&mut d, m, NONE, 1.0).xy, (0.0, 1.0), "held by the latch");
        assert_eq!(step(&mut d, m, LEFT, 2.0).xy, (-1.0, 1.0), "steers while left is held");
        // Reverse cancels, and the cancel is not a reverse.
        let s = step(&mut d, m, REV, 3.0);
        assert_eq!((s.xy, s.latched, s.event), ((0.0, 0.0), Direction::None, Some(LatchEvent::Cancelled)));
        assert_eq!(step(&mut d, m, REV, 3.5).xy, (0.0, 0.0), "held off until let go");
        assert_eq!(step(&mut d, m, NONE, 4.0).xy, (0.0, 0.0));
        let s = step(&mut d, m, REV, 4.1);
        assert_eq!((s.xy, s.latched), ((0.0, -1.0), Direction::None), "reverse while held");
        assert_eq!(step(&mut d, m, NONE, 4.2).xy, (0.0, 0.0), "and not latched");
        // Select cancels too.
        step(&mut d, m, FWD, 5.0);
        assert_eq!(step(&mut d, m, SEL, 5.5).event, Some(LatchEvent::Cancelled));
    }

    #[test]
    fn a_latch_times_out_unless_renewed_and_ends_on_a_stop() {
        let m = DriveMode::Latched;
        let c = InputsConfig::default();
        let mut d = DirectionDrive::default();
        step(&mut d, m, FWD, 0.0);
        step(&mut d, m, NONE, 1.0);
        assert_eq!(step(&mut d, m, FWD, c.latch_timeout_s - 1.0).event, Some(LatchEvent::Renewed));
        step(&mut d, m, NONE, c.latch_timeout_s);
        assert_eq!(step(&mut d, m, NONE, 2.0 * c.latch_timeout_s - 1.0).latched, Direction::Forward);
        let s = step(&mut d, m, NONE, 2.0 * c.latch_timeout_s);
        assert_eq!((s.xy, s.event), ((0.0, 0.0), Some(LatchEvent::TimedOut)));
        // A stop (the stop switch, silence, a fault) ends it, and the
        // switch still held after it does not drive.
        step(&mut d, m, NONE, 150.0);
        assert_eq!(step(&mut d, m, FWD, 200.0).event, Some(LatchEvent::Latched));
        let s = d.step(m, FWD, FWD, false, 200.1, &c);
        assert_eq!((s.xy, s.event), ((0.0, 0.0), Some(LatchEvent::Aborted)));
        assert_eq!(step(&mut d, m, FWD, 200.2).xy, (0.0, 0.0));
    }

    #[test]
    fn the_cancel_reads_the_raw_switch_and_the_latch_the_debounced() {
        let m = DriveMode::Latched;
        let c = InputsConfig::default();
        let mut d = DirectionDrive::default();
        // Forward read but not yet debounced: nothing.
        assert_eq!(d.step(m, FWD, NONE, true, 0.0, &c).latched, Direction::None);
        assert_eq!(d.step(m, FWD, FWD, true, 0.02, &c).latched, Direction::Forward);
        d.step(m, NONE, NONE, true, 0.1, &c);
        // Select read once (not debounced): cancelled at once.
        assert_eq!(d.step(m, SEL, NONE, true, 0.2, &c).event, Some(LatchEvent::Cancelled));
    }

    #[test]
    fn scanning_offers_in_turn_and_a_press_takes_the_offer() {
        let m = DriveMode::Scanning;
        let c = InputsConfig::default();
        let step_s = c.scan_step_ms * 1e-3;
        let mut d = DirectionDrive::default();
        assert_eq!(step(&mut d, m, NONE, 0.0).offer, Direction::Forward);
        assert_eq!(step(&mut d, m, NONE, step_s).offer, Direction::Right);
        assert_eq!(step(&mut d, m, NONE, 2.0 * step_s + 0.01).offer, Direction::Reverse);
        assert_eq!(step(&mut d, m, NONE, 4.0 * step_s).offer, Direction::Forward, "round again");
        let t = 5.0 * step_s + 0.1;
        let s = step(&mut d, m, SEL, t);
        assert_eq!((s.latched, s.event), (Direction::Right, Some(LatchEvent::Latched)));
        assert_eq!(step(&mut d, m, SEL, t + 0.1).xy, (1.0, 0.0), "turns right, latched");
        assert_eq!(step(&mut d, m, NONE, t + 1.0).xy, (1.0, 0.0));
        let s = step(&mut d, m, SEL, t + 2.0);
        assert_eq!((s.xy, s.event), ((0.0, 0.0), Some(LatchEvent::Cancelled)));
        step(&mut d, m, NONE, t + 2.1);
        assert_eq!(step(&mut d, m, NONE, t + 2.2).offer, Direction::Forward, "from forward again");
    }
}
