//! The hardware plugin kind: a robot (or its simulator) that takes joint goals and reports
//! joint states.
//!
//! Thread rules: `describe` is `[any]` and cheap; `open`, `close`, `set_gains` are `[setup]` and
//! may block;
//! `follow_plan` is `[setup]` too (before the first cycle; it may block);
//! `write_goals`, `read_states` and `read_audio` are `[control]`: called from the control thread
//! at the control rate, into host-owned buffers, and must not allocate or block for long.
//! A hardware plugin that panics or reports a device fault sends the engine to a safe stop.

use serde::{Deserialize, Serialize};

pub use crate::abi::{JointGoal, JointState};

/// The key under which the engine passes the rig's `[robot]` table (its file paths made
/// absolute) to every hardware plugin, inside the plugin's configuration table, unless the
/// rig's `[hardware.config]` sets it itself. A simulator builds the arm it simulates from it
/// (`servoscore_robot::RobotSpec`); a driver of real servos may check it against its own
/// joints or ignore it — but its configuration type must accept the key (with
/// `deny_unknown_fields`, declare `#[serde(default)] robot: Option<toml::Value>` or similar).
pub const ROBOT_CONFIG_KEY: &str = "robot";

/// One joint as the hardware sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointInfo {
    /// Matches the robot model's joint name.
    pub name: String,
    /// Limits in rad, rad/s, N·m.
    pub min_position: f64,
    pub max_position: f64,
    pub max_velocity: f64,
    pub max_effort: f64,
    /// The smallest step of a position goal, rad: the joint takes goals on the grid
    /// `k · resolution_rad` (a Dynamixel X servo: 2π/4096). 0 when continuous or unknown. The
    /// engine puts its goals on this grid itself, choosing for each joint the step below or
    /// above so that the fingertip lands closest to where it should (rounding each joint on
    /// its own would leave it up to a few tenths of a millimetre off).
    #[serde(default)]
    pub resolution_rad: f64,
    /// The smallest step of the measured effort, N·m: `JointState::effort` is read on the grid
    /// `k · effort_resolution` (a Dynamixel X servo's Present Current counts 2.69 mA, about
    /// 5 mN·m through the torque constant). 0 when continuous or unknown. Identification takes
    /// it into account where the measured effort is its input.
    #[serde(default)]
    pub effort_resolution: f64,
}

/// What a hardware plugin says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HardwareInfo {
    pub name: String,
    pub joints: Vec<JointInfo>,
    /// The fastest control rate it supports, Hz.
    pub max_rate_hz: f64,
    /// Whether effort (current) goals are accepted.
    pub supports_effort: bool,
    /// Whether `read_audio` delivers sound.
    pub has_audio: bool,
    /// Whether the hardware keeps its own simulated clock (each `read_states` advances it by one
    /// control period), so the engine runs it as fast as possible instead of in real time.
    #[serde(default)]
    pub simulated: bool,
}

/// Why a hardware call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HardwareError {
    /// The device reported a fault: stop safely.
    #[error("device fault: {0}")]
    Fault(String),
    /// The plugin cannot do this (e.g. effort goals, audio).
    #[error("not supported: {0}")]
    Unsupported(String),
    #[error("{0}")]
    Other(String),
}

/// A hardware plugin.
pub trait Hardware: Send {
    /// `[any]`
    fn describe(&self) -> HardwareInfo;
    /// Connects and prepares the device. `[setup]`
    fn open(&mut self) -> Result<(), HardwareError>;
    /// Leaves the device safe (torque off or at rest). `[setup]`
    fn close(&mut self) -> Result<(), HardwareError>;
    /// `[setup]`
    fn set_gains(&mut self, gains: &crate::Gains) -> Result<(), HardwareError>;
    /// One goal per joint, in [`HardwareInfo::joints`] order. `[control]`
    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError>;
    /// Fills `states` (one per joint) and returns how many were written. `[control]`
    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError>;
    /// The whole run's goals, before its first cycle: `goals` holds one goal per joint for
    /// each cycle (cycle-major: cycle k is `goals[k * joints..(k + 1) * joints]`), cycle k due
    /// k / `rate_hz` after the first. Hardware that executes a whole trajectory itself (a ROS 2
    /// `FollowJointTrajectory` action) sends it now, may wait until it is accepted and due, and
    /// answers true; `write_goals` then still comes every cycle, with that cycle's goals, and a
    /// goal that differs from the plan's (the safe stop's lift) means the plan is abandoned:
    /// stop following it and take the goals as they come. Only `play`-like runs send a plan;
    /// closed-loop studies (`calibrate`, `identify`) never do. The default answers false: the
    /// goals are taken cycle by cycle. `[setup]`
    fn follow_plan(
        &mut self,
        goals: &[JointGoal],
        joints: usize,
        rate_hz: f64,
    ) -> Result<bool, HardwareError> {
        let _ = (goals, joints, rate_hz);
        Ok(false)
    }
    /// Audio captured since the last call: (samples written, sample rate in Hz). `[control]`
    fn read_audio(&mut self, samples: &mut [f32]) -> Result<(usize, f64), HardwareError> {
        let _ = samples;
        Err(HardwareError::Unsupported(
            "this hardware has no audio input".into(),
        ))
    }
}
