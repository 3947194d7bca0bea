"""A "controller client" written with Cyclone DDS, driving `servoscore ros2-sim`: it waits for
the robot's joint states, sends a JointTrajectory the controller must refuse (a joint it does
not have), then one that moves l_arm_joint1 by +0.3 rad in 1 s (the others held), watches the
joint states follow, and writes a summary as JSON."""

import argparse
import json
import time

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros2_types import (
    JOINTS,
    Duration,
    Header,
    JointState,
    JointTrajectory,
    JointTrajectoryPoint,
    Time,
    qos,
)

parser = argparse.ArgumentParser()
parser.add_argument("--summary", required=True)
args = parser.parse_args()

participant = DomainParticipant(0)
states = DataReader(participant, Topic(participant, "rt/joint_states", JointState), qos=qos())
commands = DataWriter(
    participant, Topic(participant, "rt/left_arm_controller/joint_trajectory", JointTrajectory), qos=qos()
)


def latest(timeout):
    end = time.monotonic() + timeout
    newest = None
    while time.monotonic() < end:
        for s in states.take(N=100):
            if isinstance(s, JointState):
                newest = s
        if newest is not None:
            return newest
        time.sleep(0.005)
    return None


start = latest(30.0)
if start is None:
    json.dump({"error": "no joint states from the robot within 30 s"}, open(args.summary, "w"))
    raise SystemExit(1)
names = list(start.name)
begin = dict(zip(names, start.position))
goal = [begin[j] for j in JOINTS]
goal[0] += 0.3
# Wait until the robot's controller reader has matched this writer.
deadline = time.monotonic() + 30.0
while commands.get_matched_subscriptions() == [] and time.monotonic() < deadline:
    time.sleep(0.01)


def trajectory(names):
    """One point: `goal` for `names`, reached in 1 s from when it arrives (stamp zero)."""
    return JointTrajectory(
        header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""),
        joint_names=names,
        points=[
            JointTrajectoryPoint(
                positions=goal,
                velocities=[],
                accelerations=[],
                effort=[],
                time_from_start=Duration(sec=1, nanosec=0),
            )
        ],
    )


# First one the controller must refuse (a joint it does not have), then the real one.
commands.write(trajectory(JOINTS[:6] + ["r_arm_joint7"]))
commands.write(trajectory(JOINTS))
track = []
t0 = time.monotonic()
while time.monotonic() - t0 < 3.0:
    s = latest(1.0)
    if s is not None:
        track.append((time.monotonic() - t0, dict(zip(s.name, s.position))["l_arm_joint1"]))
json.dump(
    {
        "names": names,
        "start": begin["l_arm_joint1"],
        "goal": goal[0],
        "midway": [p for t, p in track if 0.45 < t < 0.55][:1],
        "end": track[-1][1] if track else None,
        "samples": len(track),
    },
    open(args.summary, "w"),
)
print("client: done", flush=True)
