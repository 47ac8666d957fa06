//! What the ROS 2 bridge sends (an autonomy velocity command and a
//! collision monitor's speed scale) and the odometry epwd sends it.

use super::*;

/// An autonomy velocity command (ROS 2 `/cmd_vel`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutonomyCommand {
    /// Alive counter.
    pub counter: u8,
    /// Forward speed, m/s.
    pub linear_m_s: f64,
    /// Yaw rate, counter-clockwise positive, rad/s.
    pub yaw_rate_rad_s: f64,
}

impl AutonomyCommand {
    /// The frame (values clamped to the signal's range by the codec).
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::AUTONOMY_COMMAND).put(at::AU_LINEAR, self.linear_m_s).put(at::AU_YAW, self.yaw_rate_rad_s).finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::AUTONOMY_COMMAND, frame)?;
        Ok(AutonomyCommand { counter: d.counter, linear_m_s: d.get(at::AU_LINEAR)?, yaw_rate_rad_s: d.get(at::AU_YAW)? })
    }
}

/// A collision monitor's speed factor (ROS 2 `/speed_scale`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedScale {
    /// Alive counter.
    pub counter: u8,
    /// The factor, 0 (stop) to 1 (unchanged).
    pub scale: f64,
}

impl SpeedScale {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::SPEED_SCALE).put(at::SS_SCALE, self.scale).finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::SPEED_SCALE, frame)?;
        Ok(SpeedScale { counter: d.counter, scale: d.get(at::SS_SCALE)? })
    }
}

/// epwd's odometry pose in the odom frame (wrapping at ±8388 m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryPose {
    /// x, m (wrapped into the signal's range).
    pub x_m: f64,
    /// y, m (wrapped).
    pub y_m: f64,
    /// Heading, rad, wrapped to (-π, π].
    pub heading_rad: f64,
}

/// The span of the pose's x and y signals, m: they wrap by it.
pub const ODOMETRY_WRAP_M: f64 = 16777.216;

impl OdometryPose {
    /// The frame: x and y wrapped into ±8388.608 m, the heading into (-π, π].
    pub fn encode(&self) -> Frame {
        let wrap = |v: f64| {
            if !v.is_finite() {
                return 0.0;
            }
            let w = v % ODOMETRY_WRAP_M;
            if w >= 0.5 * ODOMETRY_WRAP_M {
                w - ODOMETRY_WRAP_M
            } else if w < -0.5 * ODOMETRY_WRAP_M {
                w + ODOMETRY_WRAP_M
            } else {
                w
            }
        };
        Enc::new(&defs::ODOMETRY_POSE)
            .put(at::OP_X, wrap(self.x_m))
            .put(at::OP_Y, wrap(self.y_m))
            .put(at::OP_HEADING, wrap_pi(self.heading_rad))
            .finish(0)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::ODOMETRY_POSE, frame)?;
        Ok(OdometryPose { x_m: d.get(at::OP_X)?, y_m: d.get(at::OP_Y)?, heading_rad: d.get(at::OP_HEADING)? })
    }
}

/// epwd's estimated body velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryTwist {
    /// Alive counter.
    pub counter: u8,
    /// Forward speed, m/s.
    pub linear_m_s: f64,
    /// Yaw rate, counter-clockwise positive, rad/s.
    pub yaw_rate_rad_s: f64,
}

impl OdometryTwist {
    /// The frame.
    pub fn encode(&self) -> Frame {
        Enc::new(&defs::ODOMETRY_TWIST).put(at::OT_LINEAR, self.linear_m_s).put(at::OT_YAW, self.yaw_rate_rad_s).finish(self.counter)
    }
    /// From a frame.
    pub fn decode(frame: &Frame) -> Result<Self, DecodeError> {
        let d = Dec::new(&defs::ODOMETRY_TWIST, frame)?;
        Ok(OdometryTwist { counter: d.counter, linear_m_s: d.get(at::OT_LINEAR)?, yaw_rate_rad_s: d.get(at::OT_YAW)? })
    }
}
