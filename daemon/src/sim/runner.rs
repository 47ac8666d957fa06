//! One controller against the model plant, in simulated time.

use super::scenario::Scenario;
use crate::control::{ControlInput, Controller, ControllerKind, JoystickPosition, Measurement, ReferenceShaper};
use epw_model::trace::Row;
use epw_model::{L, Plant, PlantInput, Pose, R};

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

/// Runs `kind` through the scenario.
pub fn run(s: &Scenario, kind: ControllerKind) -> SimRun {
    let dt = s.dt_s();
    let steps = (s.duration_s / dt).round() as usize;
    let p = &s.params;
    let mut plant = Plant::new(*p, s.ground, s.substeps);
    let mut shaper = ReferenceShaper::new(s.shaping, p.wheel_radius_m, p.track_width_m);
    let mut controller = Controller::new(kind, p, s.clf);
    let mut rows = Vec::with_capacity(steps);
    let mut cursor = 0;
    let mut rejected = 0u64;
    let mut ref_pose = Pose::default();
    let mut out = plant.output();
    for n in 0..steps {
        let t = n as f64 * dt;
        let stick = joystick_at(s, &mut cursor, t);
        let reference = shaper.step(stick, dt);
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
        let cmd = controller.step(&input, dt);
        if !cmd.valid {
            rejected += 1;
        }
        let disturbance_nm = disturbance_at(s, t);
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
            ref_pos_m: ref_pose.world(&s.ground),
            ref_heading_rad: ref_pose.heading_rad,
            battery_power_w: 0.0,
            saturated: cmd.saturated[R] || cmd.saturated[L],
        };
        out = plant.step(PlantInput { voltage_v: cmd.voltage_v, disturbance_nm }, dt);
        if out.input_rejected {
            rejected += 1;
        }
        rows.push(Row { battery_power_w: out.battery_power_w, ..row_base });
        advance_reference_pose(&mut ref_pose, reference.omega_rad_s, p.wheel_radius_m, p.track_width_m, dt);
    }
    SimRun { kind, dt_s: dt, rows, rejected_steps: rejected }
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
