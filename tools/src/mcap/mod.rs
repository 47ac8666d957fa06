//! Runs as MCAP files (`--mcap`), which Foxglove and PlotJuggler open as
//! they are: the ROS 2 profile, CDR messages with `ros2msg` schemas.
//!
//! - [`writer`]: the file format (unchunked, unindexed);
//! - [`cdr`]: ROS 2's serialisation;
//! - [`ros2`]: the messages and their schemas;
//! - [`write_run`]: a simulated run (its rows, and a candump log when the
//!   run recorded one) as `/odom`, `/joint_states`, `/wheel_command` and
//!   `/can`.
//!
//! Checked with the `mcap` and `mcap-ros2-support` Python readers, which no
//! one here wrote (`tools/tests/mcap.rs`): every channel decodes and its
//! values are the CSV's.

pub mod cdr;
pub mod ros2;
pub mod writer;

use anyhow::{Context, Result};
use epw_model::trace::Row;
use std::path::Path;

/// The topics, as written.
pub const TOPICS: [&str; 4] = ["/odom", "/joint_states", "/wheel_command", "/can"];

fn ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// Writes `rows` (one per cycle) and, when given, the candump log's frames
/// (their times on the run's clock) to `path`.
pub fn write_run(path: &Path, rows: &[Row], candump: Option<&Path>) -> Result<()> {
    let f = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut w = writer::Writer::new(std::io::BufWriter::new(f), "ros2")?;
    let s_odom = w.schema("nav_msgs/msg/Odometry", "ros2msg", ros2::odometry_schema().as_bytes())?;
    let s_joint = w.schema("sensor_msgs/msg/JointState", "ros2msg", ros2::joint_state_schema().as_bytes())?;
    let s_cmd = w.schema("epw_msgs/msg/WheelCommand", "ros2msg", ros2::wheel_command_schema().as_bytes())?;
    let c_odom = w.channel(s_odom, TOPICS[0], "cdr")?;
    let c_joint = w.channel(s_joint, TOPICS[1], "cdr")?;
    let c_cmd = w.channel(s_cmd, TOPICS[2], "cdr")?;
    // The bus frames, merged in time order with the rows.
    let mut frames = Vec::new();
    if let Some(log) = candump {
        let text = std::fs::read_to_string(log).with_context(|| format!("cannot read {}", log.display()))?;
        for l in text.lines() {
            if let Ok(p) = can_proto::log::parse_line(l) {
                frames.push((p.timestamp_s.unwrap_or(0.0), p.frame));
            }
        }
    }
    let c_can = if candump.is_some() {
        let s = w.schema("can_msgs/msg/Frame", "ros2msg", ros2::can_frame_schema().as_bytes())?;
        Some(w.channel(s, TOPICS[3], "cdr")?)
    } else {
        None
    };
    let mut next = 0;
    for r in rows {
        while let (Some(c), Some((t, fr))) = (c_can, frames.get(next)) {
            if *t > r.t_s + 1e-9 {
                break;
            }
            w.message(c, ns(*t), &ros2::can_frame(*t, fr.id, fr.extended, fr.error, &fr.data[..fr.len.min(8) as usize]))?;
            next += 1;
        }
        let t = ns(r.t_s);
        w.message(c_odom, t, &ros2::odometry(r.t_s, r.pos_m, r.heading_rad, r.v_m_s, r.phidot_rad_s))?;
        w.message(c_joint, t, &ros2::joint_state(r.t_s, r.omega_rad_s, r.torque_nm))?;
        w.message(c_cmd, t, &ros2::wheel_command(r.t_s, r.voltage_v, r.yref_rad_s, r.saturated))?;
    }
    if let Some(c) = c_can {
        for (t, fr) in &frames[next..] {
            w.message(c, ns(*t), &ros2::can_frame(*t, fr.id, fr.extended, fr.error, &fr.data[..fr.len.min(8) as usize]))?;
        }
    }
    w.finish().with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
