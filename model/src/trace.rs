//! One row of a run's trace and its CSV form, shared by the lockstep
//! simulator and the plant emulator so their traces compare line by line.

use crate::{L, R};
use std::io::{self, Write};

/// One control step of a run: the state at `t_s` and the voltage applied
/// from `t_s` to the next step. Wheel arrays are `[R, L]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Row {
    /// Time, s.
    pub t_s: f64,
    /// Wheel-speed reference, rad/s.
    pub yref_rad_s: [f64; 2],
    /// Wheel speed, rad/s.
    pub omega_rad_s: [f64; 2],
    /// Voltage applied, V.
    pub voltage_v: [f64; 2],
    /// Armature current, A.
    pub current_a: [f64; 2],
    /// Electromagnetic torque `k i`, N·m.
    pub torque_nm: [f64; 2],
    /// Disturbance torque acting, N·m.
    pub disturbance_nm: [f64; 2],
    /// Linear velocity, m/s.
    pub v_m_s: f64,
    /// Rotation velocity, rad/s.
    pub phidot_rad_s: f64,
    /// World position of P0, m.
    pub pos_m: [f64; 3],
    /// Heading in the ramp plane, rad.
    pub heading_rad: f64,
    /// Where an ideal chair following the reference would be, m.
    pub ref_pos_m: [f64; 3],
    /// Its heading, rad.
    pub ref_heading_rad: f64,
    /// Battery power, W.
    pub battery_power_w: f64,
    /// Whether either output saturated.
    pub saturated: bool,
}

impl Row {
    /// Wheel-speed error `y_ref − ω`, rad/s.
    pub fn error_rad_s(&self) -> [f64; 2] {
        [self.yref_rad_s[R] - self.omega_rad_s[R], self.yref_rad_s[L] - self.omega_rad_s[L]]
    }
}

/// The CSV header, shared with the plant emulator's trace.
pub const CSV_HEADER: &str = "t_s,yref_r_rad_s,omega_r_rad_s,error_r_rad_s,voltage_r_v,current_r_a,torque_r_nm,\
yref_l_rad_s,omega_l_rad_s,error_l_rad_s,voltage_l_v,current_l_a,torque_l_nm,\
v_m_s,phidot_rad_s,x_m,y_m,z_m,heading_rad,x_ref_m,y_ref_m,disturbance_r_nm,disturbance_l_nm,battery_power_w";

/// Writes rows as CSV with [`CSV_HEADER`].
pub fn write_csv(mut w: impl Write, rows: &[Row]) -> io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for r in rows {
        write_row(&mut w, r)?;
    }
    w.flush()
}

/// Writes one row (no header). Unknown values (NaN) print as `nan`.
pub fn write_row(w: &mut impl Write, r: &Row) -> io::Result<()> {
    {
        let e = r.error_rad_s();
        writeln!(
            w,
            "{:.4},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{:.6},{:.6},{:.5},{:.5},{:.5},{:.6},{:.5},{:.5},{:.3},{:.3},{:.3}",
            r.t_s,
            r.yref_rad_s[R],
            r.omega_rad_s[R],
            e[R],
            r.voltage_v[R],
            r.current_a[R],
            r.torque_nm[R],
            r.yref_rad_s[L],
            r.omega_rad_s[L],
            e[L],
            r.voltage_v[L],
            r.current_a[L],
            r.torque_nm[L],
            r.v_m_s,
            r.phidot_rad_s,
            r.pos_m[0],
            r.pos_m[1],
            r.pos_m[2],
            r.heading_rad,
            r.ref_pos_m[0],
            r.ref_pos_m[1],
            r.disturbance_nm[R],
            r.disturbance_nm[L],
            r.battery_power_w,
        )?;
    }
    Ok(())
}
