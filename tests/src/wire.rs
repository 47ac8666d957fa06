//! Reading what a vcan run left behind: the candump log, the emulator's
//! trace and the daemon's trace; and the figures the bench reports from
//! them. Shared by the vcan tests and `cargo xtask demo`.

use can_proto::log::parse_line;
use can_proto::{Frame, Message};
use epw_model::trace::Row;
use std::path::Path;

/// One frame from a candump log.
#[derive(Debug, Clone, Copy)]
pub struct Logged {
    /// Timestamp, s (absolute).
    pub t_s: f64,
    /// The frame.
    pub frame: Frame,
}

/// Reads a `candump -L`/`-l` log (standard data frames only).
pub fn read_log(path: &Path) -> Vec<Logged> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter_map(|l| parse_line(l).ok())
        .filter_map(|l| Some(Logged { t_s: l.timestamp_s?, frame: l.frame.to_frame()? }))
        .collect()
}

/// The frames of one identifier.
pub fn of(log: &[Logged], id: u16) -> Vec<Logged> {
    log.iter().filter(|l| l.frame.id == id).copied().collect()
}

/// Frames per second of `id` between `t0` and `t1` (absolute).
pub fn rate_hz(log: &[Logged], id: u16, t0: f64, t1: f64) -> f64 {
    let n = log.iter().filter(|l| l.frame.id == id && l.t_s >= t0 && l.t_s < t1).count();
    n as f64 / (t1 - t0)
}

/// The daemon's per-cycle trace row (`epwd run --trace`).
pub use epwd::runner::CycleTrace as DaemonRow;

/// Reads `epwd run --trace`.
pub fn read_daemon_trace(path: &Path) -> Vec<DaemonRow> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines().skip(1).filter_map(DaemonRow::parse_csv).collect()
}

/// Reads `epw-plant run --trace` (the simulator's columns).
pub fn read_plant_trace(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
            (v.len() >= 24).then(|| Row {
                t_s: v[0],
                yref_rad_s: [v[1], v[7]],
                omega_rad_s: [v[2], v[8]],
                voltage_v: [v[4], v[10]],
                current_a: [v[5], v[11]],
                torque_nm: [v[6], v[12]],
                v_m_s: v[13],
                phidot_rad_s: v[14],
                pos_m: [v[15], v[16], v[17]],
                heading_rad: v[18],
                ref_pos_m: [v[19], v[20], f64::NAN],
                ref_heading_rad: f64::NAN,
                disturbance_nm: [v[21], v[22]],
                battery_power_w: v[23],
                saturated: false,
            })
        })
        .collect()
}

/// The emulated pose from the PlantTruth frames: `(x, y, z)` points.
pub fn truth_points(log: &[Logged]) -> Vec<[f64; 3]> {
    log.iter()
        .filter_map(|l| match Message::decode(&l.frame) {
            Ok(Message::PlantTruth(t)) => Some([t.x_m, t.y_m, t.z_m]),
            _ => None,
        })
        .collect()
}

/// The time of the daemon's first VoltageCommand and of the emulator's first
/// frame in the log: the two traces' zeros on the log's clock.
pub fn origins(log: &[Logged]) -> (f64, f64) {
    // The daemon's first cycle sends its VoltageCommand, or with CiA 402
    // drives the master's NMT reset.
    let daemon = log.iter().find(|l| l.frame.id == 0x020 || l.frame.id == 0x000).map(|l| l.t_s).unwrap_or(f64::NAN);
    let plant = log.iter().find(|l| l.frame.id == 0x040 || l.frame.id == 0x030).map(|l| l.t_s).unwrap_or(f64::NAN);
    (daemon, plant)
}

/// The closed loop as the simulator's rows, on scenario time: the emulator's
/// truth with the daemon's reference of the same instant.
pub fn merged_rows(plant: &[Row], daemon: &[DaemonRow], daemon_minus_plant_s: f64) -> Vec<Row> {
    let mut j = 0;
    plant
        .iter()
        .map(|r| {
            let td = r.t_s - daemon_minus_plant_s;
            while j + 1 < daemon.len() && daemon[j + 1].t_s <= td {
                j += 1;
            }
            let yref = if td < 0.0 || daemon.is_empty() { [0.0; 2] } else { daemon[j].yref_rad_s };
            Row { yref_rad_s: yref, ..*r }
        })
        .collect()
}

/// The `epwd` configuration lines that make the daemon run a scenario's
/// chair, shaping and CLF tuning (appended to its configuration file).
pub fn daemon_toml_for(s: &epw_tools::sim::Scenario, controller: epw_control::ControllerKind) -> String {
    #[derive(serde::Serialize)]
    struct Sections<'a> {
        params: &'a epw_model::Params,
        shaping: &'a epw_control::ShaperLimits,
        clf: &'a epw_control::ClfConfig,
    }
    let mut t = toml::to_string(&Sections { params: &s.params, shaping: &s.shaping, clf: &s.clf }).expect("sections serialise");
    t.push_str(&format!("\n[cycle]\ncontroller = \"{}\"\n", controller.name()));
    t
}

/// The daemon's own view as the simulator's rows (its reference and its
/// speed estimate), on the scenario's clock (`offset_s` = daemon start minus
/// emulator start).
pub fn daemon_rows(daemon: &[DaemonRow], offset_s: f64) -> Vec<Row> {
    daemon
        .iter()
        .map(|d| Row {
            t_s: d.t_s + offset_s,
            yref_rad_s: d.yref_rad_s,
            omega_rad_s: d.omega_rad_s,
            voltage_v: d.voltage_v,
            ..Row::default()
        })
        .collect()
}
