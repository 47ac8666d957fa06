//! Shared control (issue 27): who drives the chair, the user's joystick or
//! an autonomy (a ROS 2 navigation stack through `epw-ros2`, as
//! `AutonomyCommand` frames), and how fast anyone may (a collision
//! monitor's `SpeedScale`). A pure step, run by the drive logic every
//! cycle; docs/ros2.md states the rules and where each is proved.
//!
//! The rules, the user's first:
//! - autonomy drives only in a profile that allows it (`[[profiles]]
//!   autonomy = true`) and only after the user has handed over, with the
//!   joystick's autonomy button pressed at standstill (Ready) with the
//!   stick centred; a press anywhere else is refused and counted;
//! - a deflection of the user's stick beyond the supervisor's neutral band
//!   takes control back in the very cycle it is heard (that cycle's
//!   reference already follows the stick) and ends the hand-over: the user
//!   presses again to give it back;
//! - a command older than `[autonomy] command_timeout_ms`, or none, is a
//!   demand of zero: a controlled stop within the shaper's limits. 450 ms,
//!   so that the stop begins within 0.5 s (ROS 2 `diff_drive_controller`'s
//!   `cmd_vel_timeout`) of the last `/cmd_vel` the bridge took, whatever
//!   its 20 ms slot and the bus's cycle or two add (at most 470);
//! - every limit of the shaper (the profile's top speeds, accelerations and
//!   jerks), the battery's derating and the capability envelope applies to
//!   the autonomy's demand as to the stick's;
//! - the collision monitor's scale only ever lowers the speed, the
//!   joystick's too; silent (after one was heard, or from the start where
//!   `speed_scale_required`), it is `silent_speed_scale` for the user and
//!   zero for the autonomy.

use epw_model::check::KeyError;
use serde::{Deserialize, Serialize};

/// `[autonomy]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AutonomyConfig {
    /// An AutonomyCommand older than this is stale (a demand of zero), ms.
    pub command_timeout_ms: f64,
    /// A SpeedScale older than this is silent, ms.
    pub speed_scale_timeout_ms: f64,
    /// The joystick's speed scale while the collision monitor is silent, 0-1
    /// (the autonomy's is 0).
    pub silent_speed_scale: f64,
    /// The collision monitor is part of this chair: silent from start-up
    /// until its first SpeedScale. Otherwise it counts only once heard.
    pub speed_scale_required: bool,
}

impl Default for AutonomyConfig {
    fn default() -> Self {
        AutonomyConfig { command_timeout_ms: 450.0, speed_scale_timeout_ms: 200.0, silent_speed_scale: 0.25, speed_scale_required: false }
    }
}

impl AutonomyConfig {
    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        epw_model::check::all_in_range(&[
            ("command_timeout_ms", self.command_timeout_ms, 20.0, 470.0),
            ("speed_scale_timeout_ms", self.speed_scale_timeout_ms, 20.0, 2000.0),
            ("silent_speed_scale", self.silent_speed_scale, 0.0, 1.0),
        ])
    }
}

/// What the arbiter decides on, this cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArbiterInput {
    /// The active profile allows autonomy.
    pub allowed: bool,
    /// The joystick's autonomy button is held.
    pub button: bool,
    /// The user's stick is beyond the neutral band.
    pub user_deflected: bool,
    /// The supervisor is Ready (at standstill, no fault, not inhibited).
    pub ready: bool,
    /// The supervisor lets the chair move (Ready or Driving).
    pub moving_allowed: bool,
    /// The newest AutonomyCommand `(v m/s, ψ̇ rad/s)` and its age, s.
    pub command: Option<((f64, f64), f64)>,
    /// The newest SpeedScale and its age, s.
    pub speed_scale: Option<(f64, f64)>,
}

/// Why the hand-over ended or was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArbiterEvent {
    /// The user handed driving over.
    Engaged,
    /// A press that could not hand over (profile, state, stick or monitor).
    Refused,
    /// The user's stick took control back.
    Preempted,
    /// The user pressed the button again.
    Released,
    /// The profile or the supervisor ended it.
    Ended,
}

/// What the arbiter decided.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Arbitration {
    /// The autonomy drives: the cycle follows `demand`, not the stick.
    pub engaged: bool,
    /// The autonomy's demand `(v m/s, ψ̇ rad/s)` while engaged: the command,
    /// or zero when it is stale or the monitor silent.
    pub demand: (f64, f64),
    /// The collision monitor's factor on every speed (the joystick's), 0-1.
    pub speed_scale: f64,
    /// The command is stale (or none) while engaged.
    pub stale: bool,
    /// What happened this cycle.
    pub event: Option<ArbiterEvent>,
}

/// The arbiter's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Arbiter {
    engaged: bool,
    last_button: bool,
}

impl Arbiter {
    /// Whether the autonomy drives.
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    /// One cycle.
    pub fn step(&mut self, cfg: &AutonomyConfig, i: &ArbiterInput) -> Arbitration {
        let edge = i.button && !self.last_button;
        self.last_button = i.button;
        let monitor = match i.speed_scale {
            Some((s, age)) if age * 1e3 <= cfg.speed_scale_timeout_ms && s.is_finite() => Some(s.clamp(0.0, 1.0)),
            Some(_) => None,
            None if cfg.speed_scale_required => None,
            None => Some(1.0),
        };
        let mut event = None;
        if self.engaged {
            if i.user_deflected {
                self.engaged = false;
                event = Some(ArbiterEvent::Preempted);
            } else if edge {
                self.engaged = false;
                event = Some(ArbiterEvent::Released);
            } else if !i.allowed || !i.moving_allowed {
                self.engaged = false;
                event = Some(ArbiterEvent::Ended);
            }
        } else if edge {
            if i.allowed && i.ready && !i.user_deflected && monitor.is_some() {
                self.engaged = true;
                event = Some(ArbiterEvent::Engaged);
            } else {
                event = Some(ArbiterEvent::Refused);
            }
        }
        let fresh =
            i.command.filter(|&((v, w), age)| age * 1e3 <= cfg.command_timeout_ms && v.is_finite() && w.is_finite()).map(|(d, _)| d);
        let (demand, stale) = match (self.engaged, fresh, monitor) {
            (true, Some(d), Some(_)) => (d, false),
            (true, None, _) => ((0.0, 0.0), true),
            _ => ((0.0, 0.0), false),
        };
        Arbitration { engaged: self.engaged, demand, speed_scale: monitor.unwrap_or(cfg.silent_speed_scale), stale, event }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ready() -> ArbiterInput {
        ArbiterInput { allowed: true, ready: true, moving_allowed: true, command: Some(((0.5, 0.1), 0.01)), ..ArbiterInput::default() }
    }

    fn press(a: &mut Arbiter, cfg: &AutonomyConfig, i: ArbiterInput) -> Arbitration {
        a.step(cfg, &ArbiterInput { button: false, ..i });
        a.step(cfg, &ArbiterInput { button: true, ..i })
    }

    #[test]
    fn the_user_hands_over_only_where_and_when_allowed() {
        let cfg = AutonomyConfig::default();
        for (why, i) in [
            ("profile", ArbiterInput { allowed: false, ..ready() }),
            ("not ready", ArbiterInput { ready: false, ..ready() }),
            ("stick deflected", ArbiterInput { user_deflected: true, ..ready() }),
        ] {
            let mut a = Arbiter::default();
            let out = press(&mut a, &cfg, i);
            assert_eq!((out.engaged, out.event), (false, Some(ArbiterEvent::Refused)), "{why}");
            assert_eq!(out.demand, (0.0, 0.0), "{why}");
        }
        // A required monitor never heard: refused.
        let req = AutonomyConfig { speed_scale_required: true, ..cfg };
        assert_eq!(press(&mut Arbiter::default(), &req, ready()).event, Some(ArbiterEvent::Refused));
        let mut a = Arbiter::default();
        let out = press(&mut a, &cfg, ready());
        assert_eq!((out.engaged, out.event, out.demand), (true, Some(ArbiterEvent::Engaged), (0.5, 0.1)));
        // Held, no second edge: still engaged.
        assert!(a.step(&cfg, &ArbiterInput { button: true, ..ready() }).engaged);
        // Driving (no longer Ready) keeps it; a second press gives it back.
        let driving = ArbiterInput { ready: false, ..ready() };
        assert!(a.step(&cfg, &driving).engaged);
        assert_eq!(press(&mut a, &cfg, driving).event, Some(ArbiterEvent::Released));
        assert!(!a.engaged());
    }

    #[test]
    fn a_deflection_preempts_in_its_cycle_and_ends_the_hand_over() {
        let cfg = AutonomyConfig::default();
        let mut a = Arbiter::default();
        press(&mut a, &cfg, ready());
        let out = a.step(&cfg, &ArbiterInput { user_deflected: true, ..ready() });
        assert_eq!((out.engaged, out.event), (false, Some(ArbiterEvent::Preempted)));
        // Centred again: the user still drives until the next press.
        assert!(!a.step(&cfg, &ready()).engaged);
    }

    #[test]
    fn a_stale_command_is_a_demand_of_zero_and_a_fault_ends_it() {
        let cfg = AutonomyConfig::default();
        let mut a = Arbiter::default();
        press(&mut a, &cfg, ready());
        let at = |age: f64| ArbiterInput { command: Some(((0.5, 0.0), age)), ..ready() };
        assert_eq!(a.step(&cfg, &at(0.45)).demand, (0.5, 0.0), "450 ms is still fresh");
        let stale = a.step(&cfg, &at(0.451));
        assert_eq!((stale.demand, stale.stale, stale.engaged), ((0.0, 0.0), true, true));
        assert_eq!(a.step(&cfg, &ArbiterInput { command: None, ..ready() }).demand, (0.0, 0.0));
        let nan = ArbiterInput { command: Some(((f64::NAN, 0.0), 0.0)), ..ready() };
        assert_eq!(a.step(&cfg, &nan).demand, (0.0, 0.0));
        assert_eq!(a.step(&cfg, &at(0.0)).demand, (0.5, 0.0), "resumes when fresh");
        let out = a.step(&cfg, &ArbiterInput { moving_allowed: false, ..at(0.0) });
        assert_eq!((out.engaged, out.event), (false, Some(ArbiterEvent::Ended)));
        press(&mut a, &cfg, ready());
        let out = a.step(&cfg, &ArbiterInput { allowed: false, ..ready() });
        assert_eq!((out.engaged, out.event), (false, Some(ArbiterEvent::Ended)), "a profile without autonomy");
    }

    #[test]
    fn the_monitor_only_lowers_and_its_silence_is_the_safe_default() {
        let cfg = AutonomyConfig::default();
        let mut a = Arbiter::default();
        assert_eq!(a.step(&cfg, &ready()).speed_scale, 1.0, "no monitor on this chair");
        let s = |v: f64, age: f64| ArbiterInput { speed_scale: Some((v, age)), ..ready() };
        assert_eq!(a.step(&cfg, &s(0.4, 0.0)).speed_scale, 0.4);
        assert_eq!(a.step(&cfg, &s(7.0, 0.0)).speed_scale, 1.0, "never above 1");
        assert_eq!(a.step(&cfg, &s(-1.0, 0.0)).speed_scale, 0.0);
        assert_eq!(a.step(&cfg, &s(0.9, 0.201)).speed_scale, cfg.silent_speed_scale, "silent");
        let req = AutonomyConfig { speed_scale_required: true, ..cfg };
        assert_eq!(Arbiter::default().step(&req, &ready()).speed_scale, req.silent_speed_scale);
        // Engaged, then the monitor falls silent: the autonomy's demand is 0.
        let mut a = Arbiter::default();
        press(&mut a, &cfg, s(1.0, 0.0));
        assert_eq!(a.step(&cfg, &s(1.0, 0.0)).demand, (0.5, 0.1));
        let out = a.step(&cfg, &s(1.0, 0.3));
        assert_eq!((out.engaged, out.demand), (true, (0.0, 0.0)));
    }

    #[test]
    fn bad_config_is_refused_by_key() {
        assert!(AutonomyConfig::default().validate().is_ok());
        let bad = AutonomyConfig { command_timeout_ms: 500.0, ..AutonomyConfig::default() };
        assert_eq!(bad.validate().unwrap_err().key, "command_timeout_ms");
        let bad = AutonomyConfig { silent_speed_scale: 1.5, ..AutonomyConfig::default() };
        assert_eq!(bad.validate().unwrap_err().key, "silent_speed_scale");
    }
}
