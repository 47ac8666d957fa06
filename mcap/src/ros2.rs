//! The ROS 2 messages a run is written as (schemas in `ros2msg`, bodies in
//! CDR): `nav_msgs/msg/Odometry` for the chair, `sensor_msgs/msg/JointState`
//! for the wheels, `can_msgs/msg/Frame` for the bus (ros-drivers'), and
//! `epw_msgs/msg/WheelCommand` (ours: no standard message carries a
//! voltage command and its reference).

use super::cdr::Cdr;

const SEP: &str = "\n================================================================================\nMSG: ";

const TIME: &str = "builtin_interfaces/Time\nint32 sec\nuint32 nanosec";
const HEADER: &str = "std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id";

fn schema(main: &str, deps: &[&str]) -> String {
    let mut s = main.to_string();
    for d in deps {
        s.push_str(SEP);
        s.push_str(d);
    }
    s
}

/// `nav_msgs/msg/Odometry` with its dependencies.
pub fn odometry_schema() -> String {
    schema(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist",
        &[
            HEADER,
            TIME,
            "geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance",
            "geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
            "geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z",
            "geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w",
            "geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance",
            "geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
            "geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z",
        ],
    )
}

/// `sensor_msgs/msg/JointState` with its dependencies.
pub fn joint_state_schema() -> String {
    schema("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort", &[HEADER, TIME])
}

/// `can_msgs/msg/Frame` with its dependencies.
pub fn can_frame_schema() -> String {
    schema("std_msgs/Header header\nuint32 id\nbool is_rtr\nbool is_extended\nbool is_error\nuint8 dlc\nuint8[8] data", &[HEADER, TIME])
}

/// `epw_msgs/msg/WheelCommand` with its dependencies.
pub fn wheel_command_schema() -> String {
    schema(
        "std_msgs/Header header\nfloat64 voltage_r_v\nfloat64 voltage_l_v\nfloat64 yref_r_rad_s\nfloat64 yref_l_rad_s\nbool saturated",
        &[HEADER, TIME],
    )
}

fn header(c: &mut Cdr, t_s: f64, frame: &str) {
    let ns = (t_s.max(0.0) * 1e9).round() as u64;
    c.i32((ns / 1_000_000_000) as i32).u32((ns % 1_000_000_000) as u32).string(frame);
}

/// The chair's pose (x, y, z in `odom`, yaw = `heading_rad`) and its
/// velocity in `base_link` (forward, yaw rate).
pub fn odometry(t_s: f64, pos_m: [f64; 3], heading_rad: f64, v_m_s: f64, yaw_rate_rad_s: f64) -> Vec<u8> {
    let mut c = Cdr::new();
    header(&mut c, t_s, "odom");
    c.string("base_link");
    c.f64(pos_m[0]).f64(pos_m[1]).f64(pos_m[2]);
    let (s, co) = (heading_rad / 2.0).sin_cos();
    c.f64(0.0).f64(0.0).f64(s).f64(co);
    for _ in 0..36 {
        c.f64(0.0);
    }
    c.f64(v_m_s).f64(0.0).f64(0.0).f64(0.0).f64(0.0).f64(yaw_rate_rad_s);
    for _ in 0..36 {
        c.f64(0.0);
    }
    c.bytes().to_vec()
}

/// Both wheels: speed (rad/s) and torque (N·m); no position.
pub fn joint_state(t_s: f64, omega_rad_s: [f64; 2], torque_nm: [f64; 2]) -> Vec<u8> {
    let mut c = Cdr::new();
    header(&mut c, t_s, "base_link");
    c.string_seq(&["wheel_right", "wheel_left"]).f64_seq(&[]).f64_seq(&omega_rad_s).f64_seq(&torque_nm);
    c.bytes().to_vec()
}

/// One CAN frame (standard or extended identifier, error frames flagged).
pub fn can_frame(t_s: f64, id: u32, extended: bool, error: bool, data: &[u8]) -> Vec<u8> {
    let mut c = Cdr::new();
    header(&mut c, t_s, "can0");
    let mut d = [0u8; 8];
    let n = data.len().min(8);
    d[..n].copy_from_slice(&data[..n]);
    c.u32(id).u8(0).u8(extended as u8).u8(error as u8).u8(n as u8).u8_array(&d);
    c.bytes().to_vec()
}

/// The voltage command and the speed reference of both wheels.
pub fn wheel_command(t_s: f64, voltage_v: [f64; 2], yref_rad_s: [f64; 2], saturated: bool) -> Vec<u8> {
    let mut c = Cdr::new();
    header(&mut c, t_s, "base_link");
    c.f64(voltage_v[0]).f64(voltage_v[1]).f64(yref_rad_s[0]).f64(yref_rad_s[1]).u8(saturated as u8);
    c.bytes().to_vec()
}

/// `epw_msgs/msg/ReplayDifference` with its dependencies (ours: a cycle
/// whose replayed command differs from the recorded one).
pub fn replay_difference_schema() -> String {
    schema(
        "std_msgs/Header header\nuint64 cycle\nfloat64 recorded_r_v\nfloat64 recorded_l_v\nfloat64 replayed_r_v\nfloat64 replayed_l_v\nbool recorded_enable\nbool replayed_enable",
        &[HEADER, TIME],
    )
}

/// One differing cycle of a replay.
pub fn replay_difference(t_s: f64, cycle: u64, recorded_v: [f64; 2], replayed_v: [f64; 2], enable: [bool; 2]) -> Vec<u8> {
    let mut c = Cdr::new();
    header(&mut c, t_s, "base_link");
    c.u64(cycle).f64(recorded_v[0]).f64(recorded_v[1]).f64(replayed_v[0]).f64(replayed_v[1]).u8(enable[0] as u8).u8(enable[1] as u8);
    c.bytes().to_vec()
}
