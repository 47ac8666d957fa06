//! epw-mcap: runs as MCAP files (`--mcap`, and the console's recordings),
//! which Foxglove and PlotJuggler open as they are: the ROS 2 profile, CDR
//! messages with `ros2msg` schemas. Its own crate because both the tools
//! and the console write them.
//!
//! - [`writer`]: the file format (unchunked, unindexed);
//! - [`cdr`]: ROS 2's serialisation;
//! - [`ros2`]: the messages and their schemas;
//! - [`write_run`]: a simulated run (its rows, and a candump log when the
//!   run recorded one) as `/odom`, `/joint_states`, `/wheel_command` and
//!   `/can`; [`write_bus`]: a recorded bus (commissioning's logs, a
//!   replay's input with its differences as `/replay/difference`).
//!
//! Checked with the `mcap` and `mcap-ros2-support` Python readers, which no
//! one here wrote (`tools/tests/mcap.rs`, and the console's in
//! `tools/tests/console_api.rs`): every channel decodes and its values are
//! the CSV's.

pub mod cdr;
pub mod ros2;
pub mod writer;

use anyhow::{Context, Result};
use epw_model::trace::Row;
use std::path::Path;

/// The topics, as written.
pub const TOPICS: [&str; 5] = ["/odom", "/joint_states", "/wheel_command", "/can", "/replay/difference"];

/// A cycle whose replayed command differs from the recorded one (`epw
/// replay`'s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// The recorded command's log time, s.
    pub t_s: f64,
    /// The cycle's period index.
    pub cycle: u64,
    /// Recorded `[R, L]`, V.
    pub recorded_v: [f64; 2],
    /// Replayed `[R, L]`, V.
    pub replayed_v: [f64; 2],
    /// Recorded and replayed Enable.
    pub enable: [bool; 2],
}

/// The rows of a run's CSV as [`epw_model::trace::write_csv`] writes it
/// (the console's recordings), by the header's column names; columns past
/// them (the daemon's status) are ignored. Values are as printed.
pub fn rows_from_csv(text: &str) -> Result<Vec<Row>> {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().context("an empty CSV")?.split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).with_context(|| format!("the CSV has no column {name}"));
    let names = [
        "t_s",
        "yref_r_rad_s",
        "yref_l_rad_s",
        "omega_r_rad_s",
        "omega_l_rad_s",
        "voltage_r_v",
        "voltage_l_v",
        "current_r_a",
        "current_l_a",
        "torque_r_nm",
        "torque_l_nm",
        "v_m_s",
        "phidot_rad_s",
        "x_m",
        "y_m",
        "z_m",
        "heading_rad",
    ];
    let idx: Vec<usize> = names.iter().map(|n| col(n)).collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for (n, l) in lines.enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        let v = |k: usize| -> Result<f64> {
            let s = f.get(idx[k]).with_context(|| format!("row {}: too few columns", n + 1))?;
            s.parse::<f64>().with_context(|| format!("row {}: {} is not a number: {s:?}", n + 1, names[k]))
        };
        rows.push(Row {
            t_s: v(0)?,
            yref_rad_s: [v(1)?, v(2)?],
            omega_rad_s: [v(3)?, v(4)?],
            voltage_v: [v(5)?, v(6)?],
            current_a: [v(7)?, v(8)?],
            torque_nm: [v(9)?, v(10)?],
            v_m_s: v(11)?,
            phidot_rad_s: v(12)?,
            pos_m: [v(13)?, v(14)?, v(15)?],
            heading_rad: v(16)?,
            ..Row::default()
        });
    }
    Ok(rows)
}

/// A candump log's frames, each with its time.
fn frames_of(text: &str) -> Vec<(f64, can_proto::log::LogFrame)> {
    text.lines().filter_map(|l| can_proto::log::parse_line(l).ok()).map(|p| (p.timestamp_s.unwrap_or(0.0), p.frame)).collect()
}

fn can_message(fr: &can_proto::log::LogFrame, t: f64) -> Vec<u8> {
    ros2::can_frame(t, fr.id, fr.extended, fr.error, &fr.data[..fr.len.min(8) as usize])
}

/// A recorded bus (a candump log's text) as `/can`, and a replay's
/// `differences` as `/replay/difference`.
pub fn write_bus(path: &Path, log_text: &str, differences: &[Difference]) -> Result<()> {
    let f = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut w = writer::Writer::new(std::io::BufWriter::new(f), "ros2")?;
    let s = w.schema("can_msgs/msg/Frame", "ros2msg", ros2::can_frame_schema().as_bytes())?;
    let c = w.channel(s, TOPICS[3], "cdr")?;
    let d = if differences.is_empty() {
        None
    } else {
        let s = w.schema("epw_msgs/msg/ReplayDifference", "ros2msg", ros2::replay_difference_schema().as_bytes())?;
        Some(w.channel(s, TOPICS[4], "cdr")?)
    };
    let frames = frames_of(log_text);
    let mut next = 0;
    for (t, fr) in &frames {
        while let (Some(d), Some(x)) = (d, differences.get(next)) {
            if x.t_s > *t {
                break;
            }
            w.message(d, ns(x.t_s), &ros2::replay_difference(x.t_s, x.cycle, x.recorded_v, x.replayed_v, x.enable))?;
            next += 1;
        }
        w.message(c, ns(*t), &can_message(fr, *t))?;
    }
    if let Some(d) = d {
        for x in &differences[next..] {
            w.message(d, ns(x.t_s), &ros2::replay_difference(x.t_s, x.cycle, x.recorded_v, x.replayed_v, x.enable))?;
        }
    }
    w.finish().with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// Writes `rows` (one per cycle) and, when given, the candump log's frames
/// (their times on the run's clock) to `path`.
pub fn write_run(path: &Path, rows: &[Row], candump: Option<&Path>) -> Result<()> {
    write_run_aligned(path, rows, candump, 0.0)
}

/// As [`write_run`], with the candump log on another clock: its time less
/// `can_clock_minus_rows_s` is the rows' time (the console's live
/// recording: candump's stamps are the wall clock's, since the epoch, and
/// the rows' the emulator's), so `/can` and the rows share one timeline.
pub fn write_run_aligned(path: &Path, rows: &[Row], candump: Option<&Path>, can_clock_minus_rows_s: f64) -> Result<()> {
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
        frames = frames_of(&text);
        if can_clock_minus_rows_s != 0.0 {
            for (t, _) in &mut frames {
                *t -= can_clock_minus_rows_s;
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
            w.message(c, ns(*t), &can_message(fr, *t))?;
            next += 1;
        }
        let t = ns(r.t_s);
        w.message(c_odom, t, &ros2::odometry(r.t_s, r.pos_m, r.heading_rad, r.v_m_s, r.phidot_rad_s))?;
        w.message(c_joint, t, &ros2::joint_state(r.t_s, r.omega_rad_s, r.torque_nm))?;
        w.message(c_cmd, t, &ros2::wheel_command(r.t_s, r.voltage_v, r.yref_rad_s, r.saturated))?;
    }
    if let Some(c) = c_can {
        for (t, fr) in &frames[next..] {
            w.message(c, ns(*t), &can_message(fr, *t))?;
        }
    }
    w.finish().with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
