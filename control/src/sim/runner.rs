//! One controller against the model plant, in simulated time.

use super::scenario::Scenario;
use crate::{ClfConfig, ControlInput, Controller, ControllerKind, JoystickPosition, Measurement, ReferenceShaper, ShaperLimits};
use epw_model::trace::Row;
use epw_model::{Ground, L, Params, Plant, PlantInput, PlantOutput, Pose, R};

/// A finished run.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// The controller.
    pub kind: ControllerKind,
    /// The control period, s.
    pub dt_s: f64,
    /// One row per control step.
    pub rows: Vec<Row>,
    /// Steps whose controller or plant input was rejected as not finite.
    pub rejected_steps: u64,
}

/// The joystick position at `t_s` from a timeline (centre before the first).
fn joystick_at(s: &Scenario, cursor: &mut usize, t_s: f64) -> JoystickPosition {
    while *cursor < s.joystick.len() && s.joystick[*cursor].t_s <= t_s + 1e-12 {
        *cursor += 1;
    }
    if *cursor == 0 { JoystickPosition::CENTRE } else { s.joystick[*cursor - 1].position }
}

/// The disturbance torques at `t_s`.
pub fn disturbance_at(s: &Scenario, t_s: f64) -> [f64; 2] {
    let mut d = [0.0; 2];
    for x in &s.disturbances {
        if x.active(t_s) {
            d[x.motor.index()] += x.torque_nm;
        }
    }
    d
}

/// Shaper, controller and plant, one control period per [`Stepper::step`].
/// `Copy`-sized state only: a step allocates nothing.
#[derive(Debug, Clone)]
pub struct Stepper {
    params: Params,
    ground: Ground,
    dt_s: f64,
    kind: ControllerKind,
    plant: Plant,
    shaper: ReferenceShaper,
    controller: Controller,
    ref_pose: Pose,
    out: PlantOutput,
    steps: u64,
    rejected_steps: u64,
}

impl Stepper {
    /// A chair at rest at the origin.
    pub fn new(
        params: Params,
        ground: Ground,
        substeps: u32,
        dt_s: f64,
        kind: ControllerKind,
        shaping: ShaperLimits,
        clf: ClfConfig,
    ) -> Stepper {
        let plant = Plant::new(params, ground, substeps);
        let out = plant.output();
        Stepper {
            params,
            ground,
            dt_s,
            kind,
            plant,
            shaper: ReferenceShaper::new(shaping, params.wheel_radius_m, params.track_width_m),
            controller: Controller::new(kind, &params, clf),
            ref_pose: Pose::default(),
            out,
            steps: 0,
            rejected_steps: 0,
        }
    }

    /// A stepper for a scenario's chair, ground and tuning.
    pub fn for_scenario(s: &Scenario, kind: ControllerKind) -> Stepper {
        Stepper::new(s.params, s.ground, s.substeps, s.dt_s(), kind, s.shaping, s.clf)
    }

    /// The time of the next step, s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.dt_s
    }

    /// The control period, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The controller.
    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    /// The ground now.
    pub fn ground(&self) -> Ground {
        self.ground
    }

    /// Steps whose controller or plant input was rejected as not finite.
    pub fn rejected_steps(&self) -> u64 {
        self.rejected_steps
    }

    /// Changes the ground from the next step on (the chair stays where it
    /// is in the ground's plane).
    pub fn set_ground(&mut self, ground: Ground) {
        self.ground = ground;
        self.plant.set_ground(ground);
        self.out = self.plant.output();
    }

    /// One control period: shape the joystick, run the controller on the
    /// measurement, move the plant with the disturbance torques `[R, L]`
    /// (N·m). Returns the trace row of the period.
    pub fn step(&mut self, stick: JoystickPosition, disturbance_nm: [f64; 2]) -> Row {
        let dt = self.dt_s;
        let t = self.time_s();
        let reference = self.shaper.step(stick, dt);
        let out = self.out;
        let st = out.state;
        let input = ControlInput {
            reference,
            measurement: Measurement {
                omega_rad_s: st.omega_rad_s,
                current_a: st.current_a,
                pitch_rad: out.pitch_rad,
                roll_rad: out.roll_rad,
            },
        };
        let cmd = self.controller.step(&input, dt);
        if !cmd.valid {
            self.rejected_steps += 1;
        }
        let row_base = Row {
            t_s: t,
            yref_rad_s: reference.omega_rad_s,
            omega_rad_s: st.omega_rad_s,
            voltage_v: cmd.voltage_v,
            current_a: st.current_a,
            torque_nm: out.torque_nm,
            disturbance_nm,
            v_m_s: out.v_m_s,
            phidot_rad_s: out.phidot_rad_s,
            pos_m: out.world_m,
            heading_rad: st.pose.heading_rad,
            ref_pos_m: self.ref_pose.world(&self.ground),
            ref_heading_rad: self.ref_pose.heading_rad,
            battery_power_w: 0.0,
            saturated: cmd.saturated[R] || cmd.saturated[L],
        };
        self.out = self.plant.step(PlantInput { voltage_v: cmd.voltage_v, disturbance_nm }, dt);
        if self.out.input_rejected {
            self.rejected_steps += 1;
        }
        advance_reference_pose(&mut self.ref_pose, reference.omega_rad_s, self.params.wheel_radius_m, self.params.track_width_m, dt);
        self.steps += 1;
        Row { battery_power_w: self.out.battery_power_w, ..row_base }
    }
}

/// Runs `kind` through the scenario.
pub fn run(s: &Scenario, kind: ControllerKind) -> SimRun {
    let dt = s.dt_s();
    let steps = (s.duration_s / dt).round() as usize;
    let mut stepper = Stepper::for_scenario(s, kind);
    let mut rows = Vec::with_capacity(steps);
    let mut cursor = 0;
    for n in 0..steps {
        let t = n as f64 * dt;
        let stick = joystick_at(s, &mut cursor, t);
        rows.push(stepper.step(stick, disturbance_at(s, t)));
    }
    SimRun { kind, dt_s: dt, rows, rejected_steps: stepper.rejected_steps() }
}

/// Integrates the ideal (reference) pose over one step (midpoint heading).
fn advance_reference_pose(pose: &mut Pose, omega: [f64; 2], r: f64, track: f64, dt: f64) {
    let v = 0.5 * r * (omega[R] + omega[L]);
    let w = r / track * (omega[R] - omega[L]);
    let mid = pose.heading_rad + 0.5 * w * dt;
    pose.x_plane_m += v * mid.cos() * dt;
    pose.y_plane_m += v * mid.sin() * dt;
    pose.heading_rad += w * dt;
}
