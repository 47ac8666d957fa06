//! The controllers: open-loop ("MA" in the paper), the CLF law of Eq. 26
//! generalised to the coupled chassis, and the CLF with a load-torque
//! observer; plus the reference shaping that feeds them.
//!
//! Each is a `step(&mut self, &ControlInput, dt_s) -> ControlOutput` on
//! `Copy` data: no I/O, no clock, no allocation. The derivations are in
//! `docs/model.md` ("The controllers").
//!
//! The simulator's scenario, whose `[shaping]` and `[clf]` sections are
//! these types, is `epw_plant::Scenario`: nothing of the simulator is in
//! this crate, which the service links.

#![allow(clippy::needless_range_loop)] // index loops read as the equations do

mod clf;
mod load;
mod open_loop;
pub mod shaping;
pub mod stability;

pub use clf::{ClfConfig, ClfController, TorqueOutput};
pub use load::ModelLoad;
pub use open_loop::OpenLoopController;
pub use shaping::{JoystickPosition, ReferenceShaper, ShaperLimits, WheelReference};

use epw_model::Params;
use serde::{Deserialize, Serialize};

/// What a controller measures each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Wheel angular velocities `[R, L]`, rad/s.
    pub omega_rad_s: [f64; 2],
    /// Armature currents `[R, L]`, A.
    pub current_a: [f64; 2],
    /// Chassis pitch from the inclinometer, rad, positive nose up.
    pub pitch_rad: f64,
    /// Chassis roll from the inclinometer, rad.
    pub roll_rad: f64,
}

/// One controller input: the shaped reference and the measurement.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlInput {
    /// Wheel-speed references and their time derivatives.
    pub reference: WheelReference,
    /// The measured state.
    pub measurement: Measurement,
    /// Each bridge's supply `[R, L]`, V, as its drive measures it: where
    /// its command saturates. `None`: the parameters' `battery_v`.
    pub supply_v: Option<[f64; 2]>,
}

/// One controller output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    /// The voltage to apply `[R, L]`, V, within ±battery.
    pub voltage_v: [f64; 2],
    /// The law's voltage before saturation `[R, L]`, V.
    pub unsaturated_v: [f64; 2],
    /// Whether each output was clipped at the battery voltage.
    pub saturated: [bool; 2],
    /// The load torque the law compensated `[R, L]`, N·m.
    pub load_nm: [f64; 2],
    /// False when an input was not finite: the output is then zero volts.
    pub valid: bool,
}

impl ControlOutput {
    /// The safe output for an invalid input: zero volts, flagged.
    pub const REJECTED: ControlOutput =
        ControlOutput { voltage_v: [0.0; 2], unsaturated_v: [0.0; 2], saturated: [false; 2], load_nm: [0.0; 2], valid: false };

    /// Clips the law's voltage at the battery. A non-finite voltage (a law
    /// whose state overflowed) is no command: the output is then
    /// [`ControlOutput::REJECTED`], which the scan cycle sends as zero volts
    /// with Enable off and the supervisor faults as Internal. (It was sent
    /// with `valid: true`: `NaN.clamp(..)` is NaN.)
    /// Each wheel at its own bridge's supply (a limit that is not finite
    /// or is negative rejects).
    pub(crate) fn saturate(unsaturated_v: [f64; 2], limit_v: [f64; 2], load_nm: [f64; 2]) -> ControlOutput {
        match clip(unsaturated_v, limit_v, load_nm) {
            Some((voltage_v, saturated)) => ControlOutput { voltage_v, unsaturated_v, saturated, load_nm, valid: true },
            None => ControlOutput { unsaturated_v, ..ControlOutput::REJECTED },
        }
    }
}

/// Each wheel's value within ±its limit, and whether it was clipped; `None`
/// when a value or the load is not finite or a limit is not finite or is
/// negative (the law's output is then no command).
pub(crate) fn clip(values: [f64; 2], limit: [f64; 2], load_nm: [f64; 2]) -> Option<([f64; 2], [bool; 2])> {
    if !values.iter().chain(&load_nm).all(|v| v.is_finite()) || !limit.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return None;
    }
    Some((
        [values[0].clamp(-limit[0], limit[0]), values[1].clamp(-limit[1], limit[1])],
        [values[0].abs() > limit[0], values[1].abs() > limit[1]],
    ))
}

/// Which control law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Open-loop: the static model's voltage for the demanded speed.
    OpenLoop,
    /// The CLF of Eq. 26 with the model's load torque.
    Clf,
    /// The CLF with a load-torque observer correcting the model's load.
    ClfObserver,
}

impl ControllerKind {
    /// All three, in the order they are reported.
    pub const ALL: [ControllerKind; 3] = [ControllerKind::OpenLoop, ControllerKind::Clf, ControllerKind::ClfObserver];

    /// The name used in file names and tables.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::OpenLoop => "open-loop",
            ControllerKind::Clf => "clf",
            ControllerKind::ClfObserver => "clf-observer",
        }
    }

    /// The kind whose [`name`](Self::name) this is.
    pub fn from_name(name: &str) -> Option<ControllerKind> {
        ControllerKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Any of the controllers, dispatched without a trait object. Kept inline
/// (not boxed) so it is `Copy` and lives in the scan cycle without a heap.
#[derive(Debug, Clone, Copy)]
#[allow(clippy::large_enum_variant)]
pub enum Controller {
    /// See [`OpenLoopController`].
    OpenLoop(OpenLoopController),
    /// See [`ClfController`] (with or without the observer).
    Clf(ClfController),
}

impl Controller {
    /// A controller of `kind` for these parameters.
    pub fn new(kind: ControllerKind, params: &Params, clf: ClfConfig) -> Controller {
        match kind {
            ControllerKind::OpenLoop => Controller::OpenLoop(OpenLoopController::new(params)),
            ControllerKind::Clf => Controller::Clf(ClfController::new(params, ClfConfig { observer: false, ..clf })),
            ControllerKind::ClfObserver => Controller::Clf(ClfController::new(params, ClfConfig { observer: true, ..clf })),
        }
    }

    /// One control step.
    #[inline]
    pub fn step(&mut self, input: &ControlInput, dt_s: f64) -> ControlOutput {
        match self {
            Controller::OpenLoop(c) => c.step(input, dt_s),
            Controller::Clf(c) => c.step(input, dt_s),
        }
    }

    /// The armature current's derivative the law last used `[R, L]`, A/s
    /// (the CLF's filtered backward difference; 0 for open loop): the
    /// `La di/dt` a torque drive's output stage takes back out of the
    /// voltage (docs/model.md, "Eq. 26 for a torque-controlled drive").
    pub fn current_derivative_a_s(&self) -> [f64; 2] {
        match self {
            Controller::OpenLoop(_) => [0.0; 2],
            Controller::Clf(c) => c.current_derivative_a_s(),
        }
    }

    /// Each armature's resistance as the configured `ra_ohm` times `scale`
    /// `[R, L]`: the windings' estimated warmth (the CLF's feed-forward;
    /// open loop does not use Ra).
    pub fn set_ra_scale(&mut self, scale: [f64; 2]) {
        if let Controller::Clf(c) = self {
            c.set_ra_scale(scale);
        }
    }

    /// Holds the load observer's estimate (the brakes hold the wheels) or
    /// lets it learn (`ClfController::set_observer_frozen`).
    pub fn set_observer_frozen(&mut self, frozen: bool) {
        if let Controller::Clf(c) = self {
            c.set_observer_frozen(frozen);
        }
    }

    /// Forgets all history (derivative and observer state).
    pub fn reset(&mut self) {
        match self {
            Controller::OpenLoop(_) => {}
            Controller::Clf(c) => c.reset(),
        }
    }
}

/// True when every number in the input is finite.
pub(crate) fn input_is_finite(input: &ControlInput, dt_s: f64) -> bool {
    let m = &input.measurement;
    let r = &input.reference;
    dt_s.is_finite()
        && dt_s > 0.0
        && m.omega_rad_s.iter().chain(&m.current_a).chain(&r.omega_rad_s).chain(&r.domega_rad_s2).all(|v| v.is_finite())
        && m.pitch_rad.is_finite()
        && m.roll_rad.is_finite()
}

#[cfg(test)]
mod saturate_tests {
    use super::ControlOutput;

    #[test]
    fn a_non_finite_voltage_is_no_command() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let out = ControlOutput::saturate([bad, 3.0], [24.0; 2], [0.0; 2]);
            assert!(!out.valid, "{bad}: {out:?}");
            assert_eq!(out.voltage_v, [0.0; 2]);
            let out = ControlOutput::saturate([3.0, 3.0], [24.0; 2], [0.0, bad]);
            assert!(!out.valid, "a non-finite load estimate: {out:?}");
            let out = ControlOutput::saturate([3.0, 3.0], [24.0, bad], [0.0; 2]);
            assert!(!out.valid, "a non-finite supply: {out:?}");
        }
        let out = ControlOutput::saturate([30.0, -3.0], [24.0; 2], [0.0; 2]);
        assert!(out.valid && out.voltage_v == [24.0, -3.0] && out.saturated == [true, false], "{out:?}");
        // Each wheel at its own bridge's measured supply.
        let out = ControlOutput::saturate([22.0, -22.0], [21.5, 23.0], [0.0; 2]);
        assert!(out.valid && out.voltage_v == [21.5, -22.0] && out.saturated == [true, false], "{out:?}");
    }
}
