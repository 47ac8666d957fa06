//! The ROS 2 messages the bridge speaks, laid out field for field as their
//! `.msg` definitions (ROS 2 Jazzy), so serde's order is CDR's: what
//! `rclcpp`, `rclpy` and Cyclone DDS's Python binding read. Fixed arrays
//! (`float64[36]`) are written as CDR tuples (no length), sequences and
//! strings with theirs.

use serde::de::{SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// From seconds (since the epoch, or the simulation's start); a
    /// negative or non-finite time is 0.
    pub fn from_s(t_s: f64) -> Time {
        if !(t_s.is_finite() && t_s >= 0.0) {
            return Time::default();
        }
        let ns = (t_s * 1e9).round().min(i32::MAX as f64 * 1e9) as i64;
        Time { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }

    /// In seconds.
    pub fn as_s(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`: `/cmd_vel`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// m/s; `x` forward.
    pub linear: Vector3,
    /// rad/s; `z` counter-clockwise.
    pub angular: Vector3,
}

/// `geometry_msgs/msg/Point`.
pub type Point = Vector3;

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// A rotation of `yaw_rad` about z.
    pub fn from_yaw(yaw_rad: f64) -> Quaternion {
        let h = 0.5 * yaw_rad;
        Quaternion { x: 0.0, y: 0.0, z: h.sin(), w: h.cos() }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Where.
    pub position: Point,
    /// Which way.
    pub orientation: Quaternion,
}

/// A `float64[36]` covariance, row-major 6×6 (x, y, z, roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Covariance {
    /// Diagonal with these variances.
    pub fn diagonal(d: [f64; 6]) -> Covariance {
        let mut c = [0.0; 36];
        for i in 0..6 {
            c[i * 7] = d[i];
        }
        Covariance(c)
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Covariance, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, v) in c.iter_mut().enumerate() {
                    *v = seq.next_element()?.ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`: `/odom`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// `odom`, stamped.
    pub header: Header,
    /// `base_link`.
    pub child_frame_id: String,
    /// In `odom`.
    pub pose: PoseWithCovariance,
    /// In `base_link`.
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Transform {
    /// m.
    pub translation: Vector3,
    /// The rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TransformStamped {
    /// The parent frame, stamped.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Parent to child.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`: `/tf`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `sensor_msgs/msg/JointState`: `/joint_states`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointState {
    /// Stamped.
    pub header: Header,
    /// The joints.
    pub name: Vec<String>,
    /// rad.
    pub position: Vec<f64>,
    /// rad/s.
    pub velocity: Vec<f64>,
    /// N·m (empty: not measured here).
    pub effort: Vec<f64>,
}

/// `sensor_msgs/msg/BatteryState`: `/battery_state`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BatteryState {
    /// Stamped.
    pub header: Header,
    /// V.
    pub voltage: f32,
    /// °C (NaN: unmeasured).
    pub temperature: f32,
    /// A (NaN).
    pub current: f32,
    /// Ah (NaN).
    pub charge: f32,
    /// Ah (NaN).
    pub capacity: f32,
    /// Ah (NaN).
    pub design_capacity: f32,
    /// 0-1 (NaN).
    pub percentage: f32,
    /// `POWER_SUPPLY_STATUS_*`.
    pub power_supply_status: u8,
    /// `POWER_SUPPLY_HEALTH_*`.
    pub power_supply_health: u8,
    /// `POWER_SUPPLY_TECHNOLOGY_*`.
    pub power_supply_technology: u8,
    /// A battery is there.
    pub present: bool,
    /// V each (empty).
    pub cell_voltage: Vec<f32>,
    /// °C each (empty).
    pub cell_temperature: Vec<f32>,
    /// Where.
    pub location: String,
    /// Which.
    pub serial_number: String,
}

/// `sensor_msgs/msg/BatteryState` constants.
pub mod battery {
    /// `POWER_SUPPLY_STATUS_UNKNOWN`.
    pub const STATUS_UNKNOWN: u8 = 0;
    /// `POWER_SUPPLY_STATUS_DISCHARGING`.
    pub const STATUS_DISCHARGING: u8 = 2;
    /// `POWER_SUPPLY_STATUS_CHARGING` (the charger inhibit is set).
    pub const STATUS_CHARGING: u8 = 1;
    /// `POWER_SUPPLY_HEALTH_UNKNOWN`.
    pub const HEALTH_UNKNOWN: u8 = 0;
    /// `POWER_SUPPLY_HEALTH_GOOD`.
    pub const HEALTH_GOOD: u8 = 1;
    /// `POWER_SUPPLY_HEALTH_DEAD` (epwd's Critical: it has stopped the chair).
    pub const HEALTH_DEAD: u8 = 3;
    /// `POWER_SUPPLY_HEALTH_UNSPEC_FAILURE` (Low, Limp: derated).
    pub const HEALTH_UNSPEC_FAILURE: u8 = 5;
    /// `POWER_SUPPLY_TECHNOLOGY_UNKNOWN`.
    pub const TECHNOLOGY_UNKNOWN: u8 = 0;
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DiagnosticStatus {
    /// `OK` 0, `WARN` 1, `ERROR` 2, `STALE` 3.
    pub level: u8,
    /// What is reported on.
    pub name: String,
    /// In words.
    pub message: String,
    /// The hardware.
    pub hardware_id: String,
    /// The figures.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`: `/diagnostics`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DiagnosticArray {
    /// Stamped.
    pub header: Header,
    /// One per component.
    pub status: Vec<DiagnosticStatus>,
}

/// `std_msgs/msg/Float32`: `/speed_scale`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Float32 {
    /// The value.
    pub data: f32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_and_rotations() {
        let t = Time::from_s(12.25);
        assert_eq!((t.sec, t.nanosec), (12, 250_000_000));
        assert_eq!(Time::from_s(-1.0), Time::default());
        assert_eq!(Time::from_s(f64::NAN), Time::default());
        assert!((Time::from_s(1.999_999_999_9).as_s() - 2.0).abs() < 1e-9);
        let q = Quaternion::from_yaw(std::f64::consts::FRAC_PI_2);
        assert!((q.z - 0.5f64.sqrt()).abs() < 1e-12 && (q.w - 0.5f64.sqrt()).abs() < 1e-12);
        let c = Covariance::diagonal([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!((c.0[0], c.0[7], c.0[35], c.0[1]), (1.0, 2.0, 6.0, 0.0));
    }
}
