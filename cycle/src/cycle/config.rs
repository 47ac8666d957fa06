//! `[cycle]`: the scan cycle's period, its law, the encoder and the
//! estimator, the periodic frames, the brakes' timing. Declared once, with
//! its validation and the figures derived from it.

use epw_model::check::{Interval, KeyError};

use can_proto::defs;
use epw_control::ControllerKind;
use serde::{Deserialize, Serialize};

/// Everything the cycle needs to know, declared once with validation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CycleConfig {
    /// Scan period, ms (0.5–10).
    pub period_ms: f64,
    /// Which control law drives the motors.
    pub controller: ControllerKind,
    /// Encoder counts per wheel revolution.
    pub counts_per_rev: u32,
    /// Bandwidth of the encoder speed estimator (a tracking loop), rad/s.
    pub speed_filter_bandwidth_rad_s: f64,
    /// How often each drive samples its encoder and sends `MotorFeedback`,
    /// ms: the speed estimator's time base (the bus contract's 1 ms).
    pub feedback_period_ms: f64,
    /// At most this many frames are drained per cycle; the rest wait.
    pub max_frames_per_cycle: u32,
    /// DaemonStatus period, ms.
    pub status_period_ms: f64,
    /// DriveReference (the wheel-speed references, telemetry) period, ms.
    pub reference_period_ms: f64,
    /// OdometryPose and OdometryTwist period, ms (the ROS 2 bridge's /odom
    /// and /tf rate).
    pub odometry_period_ms: f64,
    /// Heartbeat period, ms.
    pub heartbeat_period_ms: f64,
    /// The chair's parking brakes' closing time, ms: after a controlled
    /// stop the torque is held this long with `ReleaseBrake` off before
    /// the bridges go off.
    pub brake_engage_ms: f64,
    /// Their opening time, ms: after `ReleaseBrake` the chair is held at
    /// rest this long before it follows the joystick.
    pub brake_release_ms: f64,
    /// At rest in Ready this long, the brakes close (hill hold without the
    /// motors' torque alone), s; 0: never.
    pub park_after_s: f64,
    /// The command's slew limit from the bridges coming on until it has
    /// caught the controller's output (no voltage step on enable or
    /// reset), V/s.
    pub enable_slew_v_per_s: f64,
}

impl Default for CycleConfig {
    fn default() -> Self {
        CycleConfig {
            period_ms: 1.0,
            controller: ControllerKind::ClfObserver,
            counts_per_rev: defs::COUNTS_PER_REV,
            speed_filter_bandwidth_rad_s: epw_control::stability::DEFAULT_ESTIMATOR_BANDWIDTH_RAD_S,
            feedback_period_ms: defs::MOTOR_FEEDBACK_R.cycle_ms as f64,
            max_frames_per_cycle: 512,
            status_period_ms: 50.0,
            reference_period_ms: 10.0,
            odometry_period_ms: defs::ODOMETRY_POSE.cycle_ms as f64,
            heartbeat_period_ms: 100.0,
            brake_engage_ms: 150.0,
            brake_release_ms: 150.0,
            park_after_s: 5.0,
            enable_slew_v_per_s: 300.0,
        }
    }
}

impl CycleConfig {
    /// Checks every field; returns the key and why.
    pub fn validate(&self) -> Result<(), KeyError> {
        let (p, f) = (self.period_ms, self.feedback_period_ms);
        Interval::closed(0.5, 10.0).unit("ms").check("period_ms", p)?;
        if self.counts_per_rev < 16 {
            return Err(KeyError::new("counts_per_rev", format!("must be at least 16 (got {})", self.counts_per_rev)));
        }
        Interval::closed(0.1, 100.0).unit("ms").check("feedback_period_ms", f)?;
        // The tracking loop runs once per drive sample: at most half the
        // bandwidth at which its update goes unstable (docs/model.md,
        // "Discrete-time stability"; 260 rad/s at 1 ms).
        let b = self.speed_filter_bandwidth_rad_s;
        let limit = epw_control::stability::tracking_loop_limit_rad_s(f * 1e-3);
        let max = epw_control::stability::MAX_FRACTION_OF_LIMIT * limit;
        if !Interval::above(0.0, max).contains(b) {
            return Err(KeyError::new(
                "speed_filter_bandwidth_rad_s",
                format!(
                    "must be in (0, {max:.0}] rad/s at this feedback period: the estimator's loop is unstable from {limit:.0} rad/s (got {b})"
                ),
            ));
        }
        // A send period of at least one cycle.
        let period = Interval::closed(p, 10_000.0).unit("ms");
        epw_model::check::all_within(&[
            ("max_frames_per_cycle", self.max_frames_per_cycle as f64, Interval::closed(1.0, 100_000.0)),
            ("status_period_ms", self.status_period_ms, period),
            ("reference_period_ms", self.reference_period_ms, period),
            ("heartbeat_period_ms", self.heartbeat_period_ms, period),
            // /odom and /tf at 50 Hz or more (docs/ros2.md).
            ("odometry_period_ms", self.odometry_period_ms, Interval::closed(p, 20.0).unit("ms")),
            ("brake_engage_ms", self.brake_engage_ms, Interval::closed(0.0, 2000.0)),
            ("brake_release_ms", self.brake_release_ms, Interval::closed(0.0, 2000.0)),
            ("park_after_s", self.park_after_s, Interval::closed(0.0, 3600.0)),
            ("enable_slew_v_per_s", self.enable_slew_v_per_s, Interval::closed(10.0, 100_000.0)),
        ])
    }

    /// The brakes' timing and the enable ramp.
    pub fn brake_timing(&self) -> crate::brake::BrakeTiming {
        crate::brake::BrakeTiming {
            engage_s: self.brake_engage_ms * 1e-3,
            release_s: self.brake_release_ms * 1e-3,
            park_after_s: self.park_after_s,
            enable_slew_v_per_s: self.enable_slew_v_per_s,
            transport_s: 2.0 * self.period_s(),
        }
    }

    /// The period, s.
    pub fn period_s(&self) -> f64 {
        self.period_ms * 1e-3
    }

    /// The drives' sampling period, s.
    pub fn feedback_period_s(&self) -> f64 {
        self.feedback_period_ms * 1e-3
    }
}
