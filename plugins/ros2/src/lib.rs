//! ROS 2 for servoscore: the `ros2` hardware plugin, which plays through a robot's own
//! ros2_control stack, and [`robot`], the simulated arm served as a ROS 2 robot
//! (`servoscore ros2-sim`).
//!
//! Both speak DDS through `ros2-client` (RustDDS): nothing from a ROS installation is needed to
//! build or run them, and a ROS 2 robot sees an ordinary node. The wire types are in [`msgs`];
//! the controller's trajectory semantics (validation, interpolation, replace on a new
//! trajectory) in [`jtc`], used by the simulated robot.
//!
//! How the plugin drives a `JointTrajectoryController` (docs/ros2.md): every control cycle it
//! publishes a one-point trajectory on `/<controller>/joint_trajectory` reaching the cycle's
//! goal one period later (replace-on-new semantics: the controller always follows the newest),
//! and it reads `/joint_states` as the measurement; the robot's sound comes from an
//! `audio_common_msgs/AudioDataStamped` topic when the rig names one. What this costs: the
//! controller reaches each goal one period after the plugin sent it, plus the DDS latency.
//!
//! `lock_step = true` (with `servoscore ros2-sim --lock-step`) runs the two on the simulated
//! clock: the robot advances one period per trajectory it receives and answers with that
//! period's joint states and sound, so a test through DDS is deterministic on a busy machine.

pub mod action;
pub mod client;
pub mod dds;
pub mod jtc;
pub mod listener;
pub mod msgs;
pub mod robot;

pub use client::{Ros2, Ros2Config};
pub use robot::{RobotOptions, ServeStats};

/// Why talking to ROS 2 failed. Every message names the topic, the controller or the domain
/// concerned, and says what to check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Ros2Error {
    #[error("ROS 2 (DDS domain {domain}): {reason}")]
    Dds { domain: u16, reason: String },
    #[error("{0}")]
    Config(String),
    #[error("{0}")]
    Robot(String),
}
