//! The ROS 2 messages the plugin and the simulated robot exchange, laid out field for field as
//! their `.msg` files declare them (CDR serialises fields in order, so the order is the wire
//! format). Type names are ROS 2's: `sensor_msgs/msg/JointState` travels as the DDS type
//! `sensor_msgs::msg::dds_::JointState_` on the topic `rt/joint_states`.

use ros2_client::{Message, MessageTypeName};
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch (ROS time: the
/// system clock, or the simulated clock under `use_sim_time`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub const ZERO: Time = Time { sec: 0, nanosec: 0 };

    pub fn from_nanos(ns: i64) -> Time {
        Time {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }

    pub fn nanos(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    pub fn is_zero(self) -> bool {
        self == Time::ZERO
    }
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

impl Duration {
    pub fn from_secs_f64(s: f64) -> Duration {
        let t = Time::from_nanos((s * 1e9).round() as i64);
        Duration {
            sec: t.sec,
            nanosec: t.nanosec,
        }
    }

    pub fn secs_f64(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`, as `joint_state_broadcaster` publishes it on `/joint_states`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}
impl Message for JointState {}

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub accelerations: Vec<f64>,
    pub effort: Vec<f64>,
    pub time_from_start: Duration,
}

/// `trajectory_msgs/msg/JointTrajectory`: what a `JointTrajectoryController` takes on its
/// `~/joint_trajectory` topic (and inside a FollowJointTrajectory goal). A zero
/// `header.stamp` means "start now".
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<JointTrajectoryPoint>,
}
impl Message for JointTrajectory {}

/// `audio_common_msgs/msg/AudioData`: raw bytes in the format `AudioInfo` gives.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AudioData {
    pub data: Vec<u8>,
}

/// `audio_common_msgs/msg/AudioDataStamped`: the stamp is the time of the first sample.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AudioDataStamped {
    pub header: Header,
    pub audio: AudioData,
}
impl Message for AudioDataStamped {}

/// `audio_common_msgs/msg/AudioInfo`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AudioInfo {
    pub channels: u8,
    pub sample_rate: u32,
    /// `"S16LE"`, `"F32LE"`, … (GStreamer's names, as audio_common uses them).
    pub sample_format: String,
    pub bitrate: u32,
    /// `"wave"` for raw PCM.
    pub coding_format: String,
}
impl Message for AudioInfo {}

/// `rosgraph_msgs/msg/Clock`: the simulated time, for nodes with `use_sim_time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}
impl Message for Clock {}

/// `std_msgs/msg/Float64`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64 {
    pub data: f64,
}
impl Message for Float64 {}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `trajectory_msgs/msg/MultiDOFJointTrajectoryPoint`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiDofJointTrajectoryPoint {
    pub transforms: Vec<Transform>,
    pub velocities: Vec<Twist>,
    pub accelerations: Vec<Twist>,
    pub time_from_start: Duration,
}

/// `trajectory_msgs/msg/MultiDOFJointTrajectory` (planar and floating joints: an arm has
/// none, so servoscore sends it empty and refuses a goal that holds one).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiDofJointTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<MultiDofJointTrajectoryPoint>,
}

/// `control_msgs/msg/JointTolerance`: 0 means the server's default, negative no limit.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTolerance {
    pub name: String,
    pub position: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

/// `control_msgs/msg/JointComponentTolerance` (for multi-DOF joints).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointComponentTolerance {
    pub joint_name: String,
    pub component: u16,
    pub position: f64,
    pub velocity: f64,
    pub acceleration: f64,
}

/// The goal of `control_msgs/action/FollowJointTrajectory`, as control_msgs 4.x (Humble)
/// declares it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FollowJointTrajectoryGoal {
    pub trajectory: JointTrajectory,
    pub multi_dof_trajectory: MultiDofJointTrajectory,
    pub path_tolerance: Vec<JointTolerance>,
    pub component_path_tolerance: Vec<JointComponentTolerance>,
    pub goal_tolerance: Vec<JointTolerance>,
    pub component_goal_tolerance: Vec<JointComponentTolerance>,
    pub goal_time_tolerance: Duration,
}
impl Message for FollowJointTrajectoryGoal {}

/// Its result: `error_code` is one of [`crate::jtc::ErrorCode`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FollowJointTrajectoryResult {
    pub error_code: i32,
    pub error_string: String,
}
impl Message for FollowJointTrajectoryResult {}

/// Its feedback, published as the controller follows the goal.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FollowJointTrajectoryFeedback {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub desired: JointTrajectoryPoint,
    pub actual: JointTrajectoryPoint,
    pub error: JointTrajectoryPoint,
    pub multi_dof_joint_names: Vec<String>,
    pub multi_dof_desired: MultiDofJointTrajectoryPoint,
    pub multi_dof_actual: MultiDofJointTrajectoryPoint,
    pub multi_dof_error: MultiDofJointTrajectoryPoint,
}
impl Message for FollowJointTrajectoryFeedback {}

/// `control_msgs/action/FollowJointTrajectory`: its services and topics live under
/// `<controller>/follow_joint_trajectory/_action/`.
pub fn follow_joint_trajectory_type() -> ros2_client::ActionTypeName {
    ros2_client::ActionTypeName::new("control_msgs", "FollowJointTrajectory")
}

pub fn joint_state_type() -> MessageTypeName {
    MessageTypeName::new("sensor_msgs", "JointState")
}
pub fn joint_trajectory_type() -> MessageTypeName {
    MessageTypeName::new("trajectory_msgs", "JointTrajectory")
}
pub fn audio_stamped_type() -> MessageTypeName {
    MessageTypeName::new("audio_common_msgs", "AudioDataStamped")
}
pub fn audio_info_type() -> MessageTypeName {
    MessageTypeName::new("audio_common_msgs", "AudioInfo")
}
pub fn clock_type() -> MessageTypeName {
    MessageTypeName::new("rosgraph_msgs", "Clock")
}

/// Audio samples as `F32LE` bytes (the simulated otamatone's own samples, unrounded).
pub fn f32le_bytes(samples: &[f32]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(samples.len() * 4);
    for s in samples {
        bytes.extend_from_slice(&s.to_le_bytes());
    }
    bytes
}

/// Decodes mono audio in `format` (`F32LE` or `S16LE`) onto `out`; an error names a format it
/// cannot read.
pub fn decode_audio(format: &str, data: &[u8], out: &mut Vec<f32>) -> Result<(), String> {
    match format {
        "F32LE" => out.extend(
            data.chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        ),
        "S16LE" => out.extend(
            data.chunks_exact(2)
                .map(|b| f32::from(i16::from_le_bytes([b[0], b[1]])) / 32768.0),
        ),
        other => {
            return Err(format!(
                "audio in {other:?}; servoscore reads F32LE or S16LE (set the capture node's sample_format)"
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_split_into_seconds_and_nanoseconds_both_ways() {
        let t = Time::from_nanos(1_500_000_001);
        assert_eq!((t.sec, t.nanosec), (1, 500_000_001));
        assert_eq!(t.nanos(), 1_500_000_001);
        assert_eq!(Time::from_nanos(-1).nanos(), -1);
        assert!((Duration::from_secs_f64(0.005).secs_f64() - 0.005).abs() < 1e-12);
    }

    #[test]
    fn audio_decodes_from_both_formats() {
        let mut out = Vec::new();
        decode_audio("F32LE", &f32le_bytes(&[0.25, -0.5]), &mut out).unwrap();
        decode_audio("S16LE", &[0x00, 0x40, 0x00, 0xC0], &mut out).unwrap();
        assert_eq!(out, [0.25, -0.5, 0.5, -0.5]);
        assert!(
            decode_audio("MP3", &[], &mut out)
                .unwrap_err()
                .contains("MP3")
        );
    }
}
