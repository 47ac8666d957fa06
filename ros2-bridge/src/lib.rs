//! epw-ros2: the ROS 2 bridge (issue 27), a separate process beside epwd
//! that is a node on the chair's CAN bus (like an input module) and a node
//! on ROS 2 (DDS through `ros2-client`, no ROS installation). Nothing of
//! DDS enters epwd: the bridge only turns `/cmd_vel` and `/speed_scale`
//! into AutonomyCommand and SpeedScale frames, and epwd's odometry, status
//! and the drives' feedback into `/odom`, `/tf`, `/joint_states`,
//! `/battery_state` and `/diagnostics`. Who drives, and when a command is
//! stale, epwd decides (`epw_cycle::autonomy`).
//!
//! - [`core`]: the bridge's logic, a pure step over frames and samples;
//! - [`msgs`]: the ROS 2 messages, laid out as their `.msg` files;
//! - [`dds`]: the ROS 2 node in its own thread;
//! - [`run`]: the loop that joins them over a [`can_bus::Bus`].
//!
//! docs/ros2.md has the topics, types, QoS, frames and the arbitration's
//! rules with their proofs.

pub mod core;
pub mod dds;
pub mod msgs;
pub mod run;

/// The ROS 2 client the bridge is built on, for peers in tests.
pub use ros2_client;

pub use core::{BridgeConfig, BridgeCore, BridgeCounters, RosIn, RosOut};
