"""The ROS 2 message types as Eclipse Cyclone DDS sees them: IDL structs with the names a ROS 2
rmw gives them (`sensor_msgs::msg::dds_::JointState_` on the DDS topic `rt/joint_states`),
written here from the ROS 2 .msg files, independently of servoscore's Rust declarations."""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint32


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"):
    positions: sequence[float64]
    velocities: sequence[float64]
    accelerations: sequence[float64]
    effort: sequence[float64]
    time_from_start: Duration


@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header
    joint_names: sequence[str]
    points: sequence[JointTrajectoryPoint]


JOINTS = [f"l_arm_joint{i}" for i in range(1, 8)]
# The Sciurus17 left arm's rest pose (MoveIt's l_arm_init_pose).
REST = [0.0, 1.5707, 0.0, -2.7262, 0.0, 2.09439, 0.0]


def qos(keep_all=False):
    """Reliable and volatile, as ROS 2's default; `keep_all` for a reader that must not lose a
    sample when Python is slow to take them (a busy machine)."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.Volatile,
        Policy.History.KeepAll if keep_all else Policy.History.KeepLast(64),
    )


def now_time():
    import time

    ns = time.time_ns()
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
