//! Hill hold and brake sequencing (issue 13, items 11 and 12): the parking
//! brakes open only once the motors hold the chair, close only at
//! standstill with the torque held until they have closed, and the command
//! never steps when the bridges come on. Pure: the cycle calls
//! [`BrakeSequencer::step`] once per period with what the supervisor
//! decided, and sends what it returns.
//!
//! The bus contract ties the brakes to the bridges (a drive whose bridge is
//! off holds its brake) and gives the daemon `ReleaseBrake` to open them
//! while the bridge is on. A real brake takes 50–200 ms to open or close
//! (`brake_release_ms`, `brake_engage_ms`, the chair's figures):
//!
//! ```text
//! bridges on ── command ramps from 0 (enable_slew_v_per_s) ── brake still closed
//!     └─ ramp done (the torque is there) ── ReleaseBrake ── brake_release_ms ── drive
//! controlled stop at rest ── ReleaseBrake off, torque held ── brake_engage_ms ── hand-over ── bridges off
//! rolling back (RollBack) ── ReleaseBrake off, torque held, moving ── brake_engage_ms ── hand-over ── bridges off
//! at rest in Ready for park_after_s ── ReleaseBrake off, torque held (parked); a deflection opens it again
//! a fault ── bridges off at once (the drive closes the brake; nothing waits)
//! ```
//!
//! The hand-over: `brake_engage_ms` is the configured brake's time, and a
//! worn or cold brake takes longer (the envelope sweep draws 50–300 ms
//! against 150). Cutting the torque at the configured time let such a
//! chair roll free until its brakes bit (0.06 → 0.22 m/s in 140 ms on an
//! 11.9° slope, and the castors lifted 1 cm as they bit). So the torque is
//! not cut but handed over: once the configured time is up, the command is
//! scaled down to nothing over [`HANDOVER_S`] while the wheels stay still,
//! and held where it is while they turn on (the brakes are not holding
//! yet: the motors hold, or slow the roll, until they do). The bridges go
//! off when the scale reaches 0; at once when the wheels turn but slow by
//! [`SLOWING_RAD_S`] from their fastest (the brakes are stopping a rolling
//! chair: the motors' full torque on top of theirs lifted the castors on
//! steep slopes, measured in 16 envelope cases); or at the latest
//! [`HANDOVER_S`] after twice the configured time (a brake that never
//! closes). A scale that rose again while the wheels moved was tried: where
//! the brakes alone cannot hold the chair it stopped each slide with a
//! jerk. A brake that closed in time costs the hand-over's 100 ms and
//! takes its load without a step.

use crate::supervisor::{Action, Transition};
use can_proto::{FaultCode, SupervisorState};

/// The brakes' timing and the enable ramp, declared with the cycle's keys.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeTiming {
    /// Closing time of the chair's brakes, s.
    pub engage_s: f64,
    /// Opening time, s.
    pub release_s: f64,
    /// At rest in Ready this long, the brakes close (0: never), s.
    pub park_after_s: f64,
    /// The command's slew limit from the bridges coming on until it has
    /// caught the controller's output, V/s.
    pub enable_slew_v_per_s: f64,
    /// Added to both brake times: the command reaches the drives up to a
    /// period after it is decided and the drive acts on it in its own next
    /// period (two control periods), s.
    pub transport_s: f64,
}

/// How long the torque takes to hand over to closed brakes, s.
pub const HANDOVER_S: f64 = 0.1;

/// A wheel turning this much slower than its fastest since the brakes were
/// asked to close is being stopped by them, rad/s (the motors, saturated
/// against the roll, only ever let it speed up; the measured speed's noise
/// is a hundredth of this).
pub const SLOWING_RAD_S: f64 = 0.1;

impl BrakeTiming {
    /// The latest a held torque goes off after the brakes were asked to
    /// close: the hand-over's end after twice the configured time, s.
    pub fn latest_off_s(&self) -> f64 {
        2.0 * self.engage_s + self.transport_s + HANDOVER_S
    }
}

/// Where the brakes are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BrakeState {
    /// Closed (the bridges off, or parked).
    Engaged,
    /// Asked to open at `since_s`; not trusted open yet.
    Releasing {
        /// When the request went out, s.
        since_s: f64,
    },
    /// Open.
    Released,
    /// Asked to close at `since_s`, the torque held meanwhile.
    Engaging {
        /// When the request went out, s.
        since_s: f64,
        /// Then switch the bridges off (a controlled stop's end), or stay
        /// on holding (parking).
        then_disable: bool,
    },
    /// The configured closing time is up (the request went out at
    /// `since_s`): the command scaled by `scale`, down while the wheels are
    /// still, held while they move, the bridges off at 0.
    HandingOver {
        /// When the close request went out, s.
        since_s: f64,
        /// The command's scale, 0–1.
        scale: f64,
        /// The period before, s.
        last_s: f64,
    },
}

/// What the cycle does this period after the sequencer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeOutput {
    /// The action to carry out (a controlled stop's Disable or Exit waits
    /// as Hold while the brakes close).
    pub action: Action,
    /// `ReleaseBrake` on the wire.
    pub release_brake: bool,
    /// The shaper may follow the joystick (the brakes are open).
    pub may_move: bool,
    /// The command's scale (1 but in the hand-over).
    pub torque_scale: f64,
}

/// What the sequencer is told each period besides the supervisor's action.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// The bridges were on last period.
    pub was_enabled: bool,
    /// The chair is at rest, measured and shaped.
    pub at_rest: bool,
    /// The wheels are still, measured, whatever the reference.
    pub wheels_still: bool,
    /// The faster wheel's speed, rad/s.
    pub wheel_speed_rad_s: f64,
    /// The joystick (or a test) asks to move.
    pub wants_to_move: bool,
}

/// The sequencer's state.
#[derive(Debug, Clone, Copy)]
pub struct BrakeSequencer {
    timing: BrakeTiming,
    state: BrakeState,
    /// The action the disable waits to become (Disable or Exit).
    pending: Option<Action>,
    at_rest_since_s: Option<f64>,
    ramp_v: Option<[f64; 2]>,
    /// The fastest a wheel turned since the brakes were asked to close
    /// before a disable, rad/s.
    roll_peak_rad_s: f64,
}

impl BrakeSequencer {
    /// Brakes closed, bridges off.
    pub fn new(timing: BrakeTiming) -> BrakeSequencer {
        BrakeSequencer { timing, state: BrakeState::Engaged, pending: None, at_rest_since_s: None, ramp_v: None, roll_peak_rad_s: 0.0 }
    }

    /// Where the brakes are.
    pub fn state(&self) -> BrakeState {
        self.state
    }

    /// One period at `now_s`: the supervisor's `action` and `transition`,
    /// and what the cycle measured and was asked (`m`).
    pub fn step(&mut self, now_s: f64, action: Action, transition: Option<Transition>, m: Motion) -> BrakeOutput {
        let Motion { was_enabled, at_rest, wheels_still, wheel_speed_rad_s, wants_to_move } = m;
        let t = self.timing;
        // A controlled stop has ended (the supervisor left Stopping for a
        // state without the bridges): hold the torque while the brakes
        // close, then carry the action out. Anything else that disables
        // (a fault) does so at once, and any new transition while waiting
        // (a fault during the wait) cuts the wait short.
        let disabling = matches!(action, Action::Disable | Action::Exit);
        if disabling {
            // A roll-back holds the torque too, moving: the motors give all
            // they have while the brakes close, and nothing less would help.
            let controlled = transition.is_some_and(|tr| tr.from == SupervisorState::Stopping && at_rest);
            let roll_back = transition.is_some_and(|tr| tr.cause == FaultCode::RollBack);
            match self.pending {
                None if (controlled || roll_back) && was_enabled && self.state != BrakeState::Engaged => {
                    self.pending = Some(action);
                    self.state = BrakeState::Engaging { since_s: now_s, then_disable: true };
                    self.roll_peak_rad_s = 0.0;
                }
                Some(_) if transition.is_none() => self.pending = Some(action),
                _ => self.cut(),
            }
        } else if self.pending.is_some() {
            // The supervisor enables again: forget the wait.
            self.pending = None;
        }
        if let BrakeState::Engaging { since_s, then_disable } = self.state
            && now_s - since_s >= t.engage_s + t.transport_s - 1e-9
        {
            self.state = if then_disable { BrakeState::HandingOver { since_s, scale: 1.0, last_s: now_s } } else { BrakeState::Engaged };
        }
        let mut torque_scale = 1.0;
        if self.pending.is_some() && wheel_speed_rad_s.is_finite() {
            self.roll_peak_rad_s = self.roll_peak_rad_s.max(wheel_speed_rad_s);
        }
        if let BrakeState::HandingOver { since_s, scale, last_s } = self.state {
            let d = (now_s - last_s).max(0.0) / HANDOVER_S;
            // Down while still; held while the wheels turn on (not back up:
            // where the brakes alone cannot hold the chair, a rising torque
            // stopped each slide with a jerk); off at once once they slow
            // (the brakes bite a rolling chair: the motors' torque on top of
            // theirs lifted the castors uphill).
            let slowing = !wheels_still && wheel_speed_rad_s < self.roll_peak_rad_s - SLOWING_RAD_S;
            let scale = if wheels_still { scale - d } else { scale };
            let late = now_s - since_s >= t.latest_off_s() - 1e-9;
            if scale <= 1e-9 || late || slowing {
                let a = self.pending.take().unwrap_or(Action::Disable);
                self.cut();
                return BrakeOutput { action: a, release_brake: false, may_move: false, torque_scale: 0.0 };
            }
            self.state = BrakeState::HandingOver { since_s, scale, last_s: now_s };
            torque_scale = scale;
        }
        if self.pending.is_some() {
            return BrakeOutput { action: Action::Hold, release_brake: false, may_move: false, torque_scale };
        }
        if disabling {
            return BrakeOutput { action, release_brake: false, may_move: false, torque_scale: 1.0 };
        }
        // Enabled: Drive, Hold or Stop.
        self.at_rest_since_s = if at_rest && !wants_to_move { Some(self.at_rest_since_s.unwrap_or(now_s)) } else { None };
        match self.state {
            BrakeState::Released => {
                let parked = t.park_after_s > 0.0
                    && action == Action::Hold
                    && self.at_rest_since_s.is_some_and(|s| now_s - s >= t.park_after_s - 1e-9);
                if parked {
                    self.state = BrakeState::Engaging { since_s: now_s, then_disable: false };
                }
            }
            BrakeState::Engaged => {
                // Open once the torque is there (the ramp has caught the
                // controller) and the joystick asks to move.
                if self.ramp_v.is_none() && wants_to_move && action == Action::Drive {
                    self.state = BrakeState::Releasing { since_s: now_s };
                }
            }
            BrakeState::Releasing { since_s } => {
                if now_s - since_s >= t.release_s + t.transport_s - 1e-9 {
                    self.state = BrakeState::Released;
                }
            }
            BrakeState::Engaging { .. } => {
                if wants_to_move && action == Action::Drive {
                    // Parking interrupted: open again.
                    self.state = BrakeState::Releasing { since_s: now_s };
                }
            }
            // Only a disable hands over, and it waits as pending (above).
            BrakeState::HandingOver { .. } => {}
        }
        let release_brake = matches!(self.state, BrakeState::Releasing { .. } | BrakeState::Released);
        BrakeOutput { action, release_brake, may_move: self.state == BrakeState::Released, torque_scale }
    }

    /// Parks at once (the motors alone are not holding the chair at rest:
    /// it creeps), if the brakes are open; a deflection opens them again.
    pub fn park_now(&mut self, now_s: f64) {
        if self.state == BrakeState::Released && self.pending.is_none() {
            self.state = BrakeState::Engaging { since_s: now_s, then_disable: false };
        }
    }

    /// The bridges go off: the brakes close by themselves, the ramp starts
    /// again next time.
    fn cut(&mut self) {
        self.pending = None;
        self.state = BrakeState::Engaged;
        self.ramp_v = None;
        self.at_rest_since_s = None;
    }

    /// The command after the enable ramp: from the period the bridges come
    /// on (`enable` now, not before), the voltage moves towards the
    /// controller's `v` by at most the slew limit per period, until it has
    /// caught it; then it is `v` itself.
    pub fn slew(&mut self, enable: bool, was_enabled: bool, v: [f64; 2], dt_s: f64) -> [f64; 2] {
        if !enable {
            self.ramp_v = None;
            return v;
        }
        if !was_enabled {
            self.ramp_v = Some([0.0; 2]);
        }
        let Some(mut r) = self.ramp_v else { return v };
        let step = self.timing.enable_slew_v_per_s * dt_s;
        for w in 0..2 {
            let d = v[w] - r[w];
            r[w] = if d.abs() <= step + 1e-9 { v[w] } else { r[w] + step.copysign(d) };
        }
        if r == v {
            self.ramp_v = None;
        } else {
            self.ramp_v = Some(r);
        }
        r
    }

    /// The enable ramp is still running.
    pub fn ramping(&self) -> bool {
        self.ramp_v.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cycle's side of a period, in `Motion`'s order.
    fn mo(was_enabled: bool, at_rest: bool, wheels_still: bool, wheel_speed_rad_s: f64, wants_to_move: bool) -> Motion {
        Motion { was_enabled, at_rest, wheels_still, wheel_speed_rad_s, wants_to_move }
    }

    const T: BrakeTiming = BrakeTiming { engage_s: 0.15, release_s: 0.15, park_after_s: 1.0, enable_slew_v_per_s: 300.0, transport_s: 0.0 };

    /// Steps a pending disable each millisecond from `t0`, the faster wheel
    /// at `speed(t)` (still below 0.05 rad/s): when the bridges went off,
    /// and each period's scale.
    fn hand_over(b: &mut BrakeSequencer, t0: f64, speed: impl Fn(f64) -> f64) -> (f64, Vec<f64>) {
        let mut scales = Vec::new();
        for k in 0..1000 {
            let t = t0 + k as f64 * 1e-3;
            let still = speed(t) < 0.05;
            let o = b.step(t, Action::Disable, None, mo(true, still, still, speed(t), false));
            if o.action == Action::Disable {
                return (t, scales);
            }
            assert_eq!((o.action, o.release_brake), (Action::Hold, false));
            scales.push(o.torque_scale);
        }
        panic!("never off");
    }

    #[test]
    fn the_command_ramps_from_zero_when_the_bridges_come_on() {
        let mut b = BrakeSequencer::new(T);
        let mut out = b.slew(true, false, [7.8, 7.8], 1e-3);
        assert_eq!(out, [0.3, 0.3]);
        let mut n = 1;
        while b.ramping() {
            out = b.slew(true, true, [7.8, 7.8], 1e-3);
            n += 1;
        }
        assert_eq!(out, [7.8, 7.8]);
        assert_eq!(n, 26, "7.8 V at 300 V/s: 26 ms");
        // Then it follows the controller at once.
        assert_eq!(b.slew(true, true, [9.0, -3.0], 1e-3), [9.0, -3.0]);
    }

    #[test]
    fn the_brake_opens_only_after_the_ramp_and_the_shaper_waits_for_it() {
        let mut b = BrakeSequencer::new(T);
        b.slew(true, false, [5.0, 5.0], 1e-3);
        let o = b.step(0.0, Action::Drive, None, mo(true, true, true, 0.0, true));
        assert!(!o.release_brake && !o.may_move, "ramping: closed");
        while b.ramping() {
            b.slew(true, true, [5.0, 5.0], 1e-3);
        }
        let o = b.step(0.02, Action::Drive, None, mo(true, true, true, 0.0, true));
        assert!(o.release_brake && !o.may_move);
        let o = b.step(0.02 + 0.149, Action::Drive, None, mo(true, true, true, 0.0, true));
        assert!(!o.may_move);
        let o = b.step(0.02 + 0.15, Action::Drive, None, mo(true, true, true, 0.0, true));
        assert!(o.release_brake && o.may_move);
    }

    #[test]
    fn a_controlled_stop_holds_until_the_brake_has_closed_a_fault_does_not() {
        let stop_end =
            Transition { from: SupervisorState::Stopping, to: SupervisorState::WaitNeutral, cause: can_proto::FaultCode::JoystickTimeout };
        for fault_during in [false, true] {
            let mut b = BrakeSequencer::new(T);
            b.state = BrakeState::Released;
            let o = b.step(1.0, Action::Disable, Some(stop_end), mo(true, true, true, 0.0, false));
            assert_eq!((o.action, o.release_brake), (Action::Hold, false));
            if fault_during {
                let f = Transition {
                    from: SupervisorState::WaitNeutral,
                    to: SupervisorState::Fault,
                    cause: can_proto::FaultCode::FeedbackTimeout,
                };
                let o = b.step(1.05, Action::Disable, Some(f), mo(true, true, true, 0.0, false));
                assert_eq!(o.action, Action::Disable, "a fault cuts the wait");
                continue;
            }
            assert_eq!(b.step(1.149, Action::Disable, None, mo(true, true, true, 0.0, false)).action, Action::Hold);
            // Then the hand-over: the torque scaled down over 100 ms, the
            // wheels still, and the bridges off at its end.
            let (off, scales) = hand_over(&mut b, 1.15, |_| 0.0);
            assert!((off - 1.25).abs() < 1.5e-3, "off at {off}");
            assert!(scales.windows(2).all(|w| w[1] < w[0]) && scales[0] == 1.0, "{scales:?}");
        }
        // A fault while driving: off at once.
        let mut b = BrakeSequencer::new(T);
        b.state = BrakeState::Released;
        let f = Transition { from: SupervisorState::Driving, to: SupervisorState::Fault, cause: can_proto::FaultCode::FeedbackTimeout };
        assert_eq!(b.step(1.0, Action::Disable, Some(f), mo(true, false, false, 1.0, true)).action, Action::Disable);
    }

    /// Issue 24: a roll-back holds the torque while the brakes close, even
    /// moving (a controlled stop's end waits only at rest), then disables.
    #[test]
    fn a_roll_back_holds_the_torque_while_the_brakes_close_moving() {
        let roll = Transition { from: SupervisorState::Driving, to: SupervisorState::Fault, cause: can_proto::FaultCode::RollBack };
        let mut b = BrakeSequencer::new(T);
        b.state = BrakeState::Released;
        let o = b.step(1.0, Action::Disable, Some(roll), mo(true, false, false, 1.0, true));
        assert_eq!((o.action, o.release_brake), (Action::Hold, false), "torque held, ReleaseBrake off");
        assert_eq!(b.step(1.149, Action::Disable, None, mo(true, false, false, 1.0, true)).action, Action::Hold);
        // A brake slower than configured: the wheels roll on after engage_s
        // and the torque stays whole until they slow (the brake bites at
        // 1.29 s, stopping them in 0.1 s): then off at once, the brakes'
        // alone to stop the roll.
        let bites = |t: f64| if t < 1.29 { 1.0 } else { (1.0 - (t - 1.29) / 0.1).max(0.0) };
        let (off, scales) = hand_over(&mut b, 1.15, bites);
        assert!(scales.iter().all(|&s| s == 1.0), "whole while rolling");
        assert!((off - 1.30).abs() < 1.5e-3, "off at {off}");
        // A brake that never closes: off at the latest 100 ms after twice engage_s.
        let mut b = BrakeSequencer::new(T);
        b.state = BrakeState::Released;
        b.step(1.0, Action::Disable, Some(roll), mo(true, false, false, 1.0, true));
        let (off, _) = hand_over(&mut b, 1.15, |_| 1.0);
        assert!((off - 1.4).abs() < 1.5e-3, "off at {off}");
        // The brakes slip during the hand-over (they alone cannot hold the
        // chair): the scale is held, not raised, and falls on once the
        // wheels are still again.
        let mut b = BrakeSequencer::new(T);
        b.state = BrakeState::Released;
        b.step(1.0, Action::Disable, Some(roll), mo(true, true, true, 0.0, true));
        let (off, scales) = hand_over(&mut b, 1.15, |t| if (1.2..1.23).contains(&t) { 0.1 } else { 0.0 });
        assert!(scales[50..80].iter().all(|s| (s - 0.5).abs() < 0.011) && scales[90] < 0.45, "{scales:?}");
        assert!(scales.windows(2).all(|w| w[1] <= w[0]), "never up");
        assert!((off - 1.28).abs() < 1.5e-3, "off at {off}");
        // A controlled stop's end while still moving does not wait.
        let stop_end = Transition { from: SupervisorState::Stopping, to: SupervisorState::Fault, cause: can_proto::FaultCode::BatteryLow };
        let mut b = BrakeSequencer::new(T);
        b.state = BrakeState::Released;
        assert_eq!(b.step(1.0, Action::Disable, Some(stop_end), mo(true, false, false, 1.0, false)).action, Action::Disable);
    }

    #[test]
    fn at_rest_in_ready_it_parks_and_a_deflection_opens_it_again() {
        let mut b = BrakeSequencer::new(T);
        b.state = BrakeState::Released;
        assert!(b.step(0.0, Action::Hold, None, mo(true, true, true, 0.0, false)).release_brake);
        assert!(b.step(0.999, Action::Hold, None, mo(true, true, true, 0.0, false)).release_brake);
        let o = b.step(1.0, Action::Hold, None, mo(true, true, true, 0.0, false));
        assert!(!o.release_brake && o.action == Action::Hold, "parking: closing, torque held");
        b.step(1.2, Action::Hold, None, mo(true, true, true, 0.0, false));
        assert_eq!(b.state(), BrakeState::Engaged);
        let o = b.step(2.0, Action::Drive, None, mo(true, true, true, 0.0, true));
        assert!(o.release_brake && !o.may_move);
        assert!(b.step(2.15, Action::Drive, None, mo(true, true, true, 0.0, true)).may_move);
    }
}
