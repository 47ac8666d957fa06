//! Commands from outside the bus (the control socket, the console, tests):
//! what each one is, the checks every receiver applies, and how the
//! emulator takes one.

use crate::{Emulator, Fault, FaultKind, InhibitInputs, MAX_RUNTIME};
use epw_model::{Ground, JoystickPosition};
use serde::{Deserialize, Serialize};

/// A command from outside (the control socket, the console, tests).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum PlantCommand {
    /// Reply with the state only.
    Status,
    /// Hold the joystick here (overrides the scenario).
    Joystick {
        /// Right deflection in [-1, 1].
        x: f64,
        /// Forward deflection in [-1, 1].
        y: f64,
    },
    /// Give the joystick back to the scenario timeline.
    JoystickScenario,
    /// Press the joystick's reset button for a while.
    ResetButton {
        /// How long, ms.
        #[serde(default = "default_press_ms")]
        duration_ms: f64,
    },
    /// Change the ground from now on.
    Slope {
        /// Slope, degrees, in (-90, 90).
        deg: f64,
        /// Uphill direction in the plane, degrees.
        #[serde(default)]
        uphill_direction_deg: f64,
    },
    /// A load torque on one motor from now.
    Disturb {
        /// `R` or `L`.
        motor: epw_model::scenario::Motor,
        /// Torque, N·m, positive opposing forward rotation.
        torque_nm: f64,
        /// How long, s.
        duration_s: f64,
        /// When it starts, emulator time in s; now when absent.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        start_s: Option<f64>,
    },
    /// Inject a fault from now.
    Fault {
        /// What.
        fault: FaultKind,
        /// How long, s.
        duration_s: f64,
    },
    /// Set the drive inhibit inputs (they stay until set again).
    Inhibit(InhibitInputs),
    /// Press the joystick's profile button for a while (the daemon moves
    /// to the next drive profile if the chair is at rest).
    ProfileButton {
        /// How long, ms.
        #[serde(default = "default_press_ms")]
        duration_ms: f64,
    },
    /// Press the joystick's autonomy button for a while (the daemon hands
    /// driving to the autonomy, or takes it back: docs/ros2.md).
    AutonomyButton {
        /// How long, ms.
        #[serde(default = "default_press_ms")]
        duration_ms: f64,
    },
    /// The attendant's joystick module: fitted, its stick held here.
    AttendantJoystick {
        /// Right deflection in [-1, 1].
        x: f64,
        /// Forward deflection in [-1, 1].
        y: f64,
    },
    /// Press the attendant's take-control button for a while.
    AttendantButton {
        /// How long, ms.
        #[serde(default = "default_press_ms")]
        duration_ms: f64,
    },
    /// Unplug the attendant's joystick module (its frames stop).
    AttendantUnplug,
    /// The switch array: fitted, its switches held so (each off unless
    /// named).
    Switches {
        /// Forward.
        #[serde(default)]
        forward: bool,
        /// Reverse.
        #[serde(default)]
        reverse: bool,
        /// Left.
        #[serde(default)]
        left: bool,
        /// Right.
        #[serde(default)]
        right: bool,
        /// The mode/select switch.
        #[serde(default)]
        select: bool,
    },
    /// The sip-and-puff sensor: fitted, reading this pressure.
    SipPuff {
        /// Gauge pressure, Pa, a puff positive, within ±20000.
        pressure_pa: f64,
    },
    /// The head array: fitted, its pads pressed so.
    HeadArray {
        /// Back pad, 0-1.
        back: f64,
        /// Left pad, 0-1.
        #[serde(default)]
        left: f64,
        /// Right pad, 0-1.
        #[serde(default)]
        right: f64,
        /// The mode switch is pressed.
        #[serde(default)]
        mode: bool,
    },
    /// The user's stop switch (on every alternative input module): closed,
    /// or open (pressed, or its wire broken).
    StopSwitch {
        /// It reads closed.
        closed: bool,
    },
    /// Unplug every alternative input module (their frames stop).
    InputUnplug,
    /// The seat module: fitted (or moved there at once) at these angles,
    /// degrees (docs/driving.md, "Seating").
    SeatFit {
        /// Tilt.
        #[serde(default)]
        tilt_deg: f64,
        /// Recline.
        #[serde(default)]
        recline_deg: f64,
        /// Leg rests.
        #[serde(default)]
        legs_deg: f64,
        /// Lift.
        #[serde(default)]
        lift_deg: f64,
    },
    /// The user's seat control on the joystick module, held until another
    /// (`none`: let go).
    SeatControl {
        /// Which.
        control: crate::SeatControl,
    },
    /// Set the battery's state of charge now, 0-1.
    Battery {
        /// The state of charge.
        state_of_charge: f64,
    },
    /// End every runtime fault and disturbance.
    Clear,
}

fn default_press_ms() -> f64 {
    200.0
}

impl PlantCommand {
    /// The command's own values, checked with the rules every receiver
    /// applies (the emulator, the console's simulation, the console before
    /// it sends anything). What depends on the time is checked where the
    /// time is known ([`disturbance_start`]).
    pub fn check(&self) -> Result<(), CommandError> {
        match *self {
            PlantCommand::Joystick { x, y } | PlantCommand::AttendantJoystick { x, y }
                if !(x.is_finite() && y.is_finite() && (-1.0..=1.0).contains(&x) && (-1.0..=1.0).contains(&y)) =>
            {
                Err(format!("joystick x and y must be in [-1, 1] (got {x}, {y})"))
            }
            PlantCommand::ResetButton { duration_ms }
            | PlantCommand::ProfileButton { duration_ms }
            | PlantCommand::AutonomyButton { duration_ms }
            | PlantCommand::AttendantButton { duration_ms }
                if !(duration_ms.is_finite() && duration_ms > 0.0 && duration_ms <= 10_000.0) =>
            {
                Err(format!("duration_ms must be in (0, 10000] (got {duration_ms})"))
            }
            PlantCommand::SipPuff { pressure_pa } if !(pressure_pa.is_finite() && pressure_pa.abs() <= 20_000.0) => {
                Err(format!("pressure_pa must be within ±20000 Pa (got {pressure_pa})"))
            }
            PlantCommand::HeadArray { back, left, right, .. }
                if ![back, left, right].iter().all(|p| p.is_finite() && (0.0..=1.0).contains(p)) =>
            {
                Err(format!("the pads must be in [0, 1] (got back {back}, left {left}, right {right})"))
            }
            PlantCommand::SeatFit { tilt_deg, recline_deg, legs_deg, lift_deg } => {
                crate::seat::check_angles([tilt_deg, recline_deg, legs_deg, lift_deg]).map_err(|(key, why)| format!("{key} {why}"))
            }
            PlantCommand::Battery { state_of_charge } if !(state_of_charge.is_finite() && (0.0..=1.0).contains(&state_of_charge)) => {
                Err(format!("state_of_charge must be in [0, 1] (got {state_of_charge})"))
            }
            PlantCommand::Slope { deg, uphill_direction_deg }
                if !(deg.is_finite() && deg.abs() < 90.0 && uphill_direction_deg.is_finite()) =>
            {
                Err(format!("slope must be strictly between -90 and 90 degrees (got {deg})"))
            }
            PlantCommand::Disturb { torque_nm, duration_s, .. } => {
                if !(torque_nm.is_finite() && torque_nm.abs() <= 200.0) {
                    Err(format!("the torque must be within ±200 N·m (got {torque_nm})"))
                } else if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= 3600.0) {
                    Err(format!("the duration must be in (0, 3600] s (got {duration_s})"))
                } else {
                    Ok(())
                }
            }
            PlantCommand::Fault { duration_s, .. } if !(duration_s.is_finite() && duration_s > 0.0) => {
                Err(format!("duration_s must be positive (got {duration_s})"))
            }
            PlantCommand::Fault { fault: FaultKind::Flood { rate_hz }, .. }
                if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 20_000.0) =>
            {
                Err(format!("rate_hz must be in (0, 20000] (got {rate_hz})"))
            }
            _ => Ok(()),
        }
    }
}

/// When a disturbance asked to start at `start_s` (now when `None`) starts,
/// the time being `now_s`: now or later, never in the past.
pub fn disturbance_start(start_s: Option<f64>, now_s: f64) -> Result<f64, CommandError> {
    let start = start_s.unwrap_or(now_s);
    if !(start.is_finite() && start >= now_s - 1e-9) {
        return Err(format!("start_s must be now or later (got {start} s, the time is {now_s:.3} s)"));
    }
    Ok(start.max(now_s))
}

/// Why a command was refused.
pub type CommandError = String;

impl Emulator {
    /// Applies a command from outside.
    pub fn apply(&mut self, cmd: PlantCommand) -> Result<(), CommandError> {
        let t = self.time_s();
        let slot = |slots: &mut [Option<Fault>; MAX_RUNTIME], f: Fault| -> Result<(), CommandError> {
            let free = slots.iter_mut().find(|s| s.is_none_or(|x| !x.active(t) && x.start_s + x.duration_s <= t));
            match free {
                Some(s) => {
                    *s = Some(f);
                    Ok(())
                }
                None => Err(format!("at most {MAX_RUNTIME} runtime faults at once")),
            }
        };
        cmd.check()?;
        match cmd {
            PlantCommand::Status => Ok(()),
            PlantCommand::Joystick { x, y } => {
                self.joystick_override = Some(JoystickPosition { x, y });
                Ok(())
            }
            PlantCommand::JoystickScenario => {
                self.joystick_override = None;
                Ok(())
            }
            PlantCommand::ResetButton { duration_ms } => {
                self.reset_until_s = t + duration_ms * 1e-3;
                Ok(())
            }
            PlantCommand::ProfileButton { duration_ms } => {
                self.profile_until_s = t + duration_ms * 1e-3;
                Ok(())
            }
            PlantCommand::AutonomyButton { duration_ms } => {
                self.autonomy_until_s = t + duration_ms * 1e-3;
                Ok(())
            }
            PlantCommand::AttendantJoystick { x, y } => {
                self.attendant = Some(JoystickPosition { x, y });
                Ok(())
            }
            PlantCommand::AttendantButton { duration_ms } => {
                self.attendant_until_s = t + duration_ms * 1e-3;
                Ok(())
            }
            PlantCommand::AttendantUnplug => {
                self.attendant = None;
                Ok(())
            }
            PlantCommand::Switches { forward, reverse, left, right, select } => {
                self.inputs.switches = Some(crate::inputs::Switches { forward, reverse, left, right, select });
                Ok(())
            }
            PlantCommand::SipPuff { pressure_pa } => {
                self.inputs.sip_puff_pa = Some(pressure_pa);
                Ok(())
            }
            PlantCommand::HeadArray { back, left, right, mode } => {
                self.inputs.head = Some(crate::inputs::Pads { back, left, right, mode });
                Ok(())
            }
            PlantCommand::StopSwitch { closed } => {
                self.inputs.stop_switch_open = !closed;
                Ok(())
            }
            PlantCommand::InputUnplug => {
                self.inputs = crate::inputs::InputModules { stop_switch_open: self.inputs.stop_switch_open, ..Default::default() };
                Ok(())
            }
            PlantCommand::SeatFit { tilt_deg, recline_deg, legs_deg, lift_deg } => {
                match &mut self.seat {
                    Some(s) => s.angle_deg = [tilt_deg, recline_deg, legs_deg, lift_deg],
                    None => self.fit_seat([tilt_deg, recline_deg, legs_deg, lift_deg]),
                }
                Ok(())
            }
            PlantCommand::SeatControl { control } => {
                if self.seat.is_none() {
                    return Err("no seat module is fitted (seat_fit first)".into());
                }
                self.hold_seat(control);
                Ok(())
            }
            PlantCommand::Inhibit(i) => {
                self.inhibit = i;
                Ok(())
            }
            PlantCommand::Battery { state_of_charge } => {
                self.soc = state_of_charge;
                Ok(())
            }
            PlantCommand::Slope { deg, uphill_direction_deg } => {
                self.plant.set_ground(Ground::from_degrees(deg, uphill_direction_deg));
                Ok(())
            }
            PlantCommand::Disturb { motor, torque_nm, duration_s, start_s } => {
                let start = disturbance_start(start_s, t)?;
                let free = self.runtime_disturbances.iter_mut().find(|s| s.is_none_or(|d| d.end_s() <= t));
                match free {
                    Some(s) => {
                        *s = Some(epw_model::scenario::Disturbance { motor, torque_nm, start_s: start, duration_s });
                        Ok(())
                    }
                    None => Err(format!("at most {MAX_RUNTIME} runtime disturbances at once")),
                }
            }
            PlantCommand::Fault { fault, duration_s } => slot(&mut self.runtime_faults, Fault { kind: fault, start_s: t, duration_s }),
            PlantCommand::Clear => {
                self.runtime_faults = [None; MAX_RUNTIME];
                self.runtime_disturbances = [None; MAX_RUNTIME];
                self.joystick_override = None;
                Ok(())
            }
        }
    }
}
