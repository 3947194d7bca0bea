"""A "robot" written with Cyclone DDS, for servoscore's `ros2` plugin to play: it publishes
sensor_msgs/JointState on rt/joint_states at 100 Hz and follows the trajectories it receives on
rt/left_arm_controller/joint_trajectory by commanding each one's last point at once (what a
JointTrajectoryController does with a one-point trajectory at time 0). When no trajectory has
come for `--idle` seconds after the first, it writes a summary as JSON and exits."""

import argparse
import json
import math
import time

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from ros2_types import JOINTS, REST, Header, JointState, JointTrajectory, qos, now_time

parser = argparse.ArgumentParser()
parser.add_argument("--summary", required=True)
parser.add_argument("--idle", type=float, default=3.0)
parser.add_argument("--give-up", type=float, default=120.0)
args = parser.parse_args()

participant = DomainParticipant(0)
states = DataWriter(participant, Topic(participant, "rt/joint_states", JointState), qos=qos())
commands = DataReader(
    participant,
    Topic(participant, "rt/left_arm_controller/joint_trajectory", JointTrajectory),
    qos=qos(keep_all=True),
)
print("robot: publishing rt/joint_states, listening on rt/left_arm_controller/joint_trajectory", flush=True)

position = list(REST)
received = 0
bad = []
first = None
last = None
started = time.monotonic()
lowest = [math.inf] * 7
highest = [-math.inf] * 7
while True:
    for msg in commands.take(N=100):
        if not isinstance(msg, JointTrajectory):
            # An invalid sample: the writer went away (servoscore's run ended).
            continue
        received += 1
        now = time.monotonic()
        first = first or now
        last = now
        names = list(msg.joint_names)
        if sorted(names) != sorted(JOINTS) or len(msg.points) != 1:
            bad.append(f"joints {names}, {len(msg.points)} points")
            continue
        point = msg.points[-1]
        for name, value in zip(names, point.positions):
            j = JOINTS.index(name)
            position[j] = value
            lowest[j] = min(lowest[j], value)
            highest[j] = max(highest[j], value)
    states.write(
        JointState(
            header=Header(stamp=now_time(), frame_id=""),
            name=JOINTS,
            position=position,
            velocity=[0.0] * 7,
            effort=[0.0] * 7,
        )
    )
    now = time.monotonic()
    if last is not None and now - last > args.idle:
        break
    if now - started > args.give_up:
        break
    time.sleep(0.01)

with open(args.summary, "w") as f:
    json.dump(
        {
            "trajectories": received,
            "bad": bad[:10],
            "seconds": (last - first) if first else 0.0,
            "lowest": lowest,
            "highest": highest,
            "final": position,
        },
        f,
    )
print(f"robot: {received} trajectories", flush=True)
