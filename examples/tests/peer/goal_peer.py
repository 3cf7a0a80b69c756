#!/usr/bin/env python3
"""The independent side of the `ssmg ros2` goal test: Eclipse Cyclone DDS (its Python
binding) as the user who sends a goal and watches the status.

Reads on stdin {"goal": the JSON string to send, "timeout_s": how long to wait}. Waits
for ssmg's goal reader, sends the goal on /ssmg/goal (std_msgs/String), then reads
/ssmg/status until a status carries a result, and prints one JSON object: the status
seen with the result, how many statuses came, and how many twists it saw on /cmd_vel
that were not zero.
"""

import json
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


RELIABLE = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
               Policy.History.KeepLast(10))


def main() -> None:
    m = json.load(sys.stdin)
    dp = DomainParticipant(0)
    goal = DataWriter(dp, Topic(dp, "rt/ssmg/goal", String), qos=RELIABLE)
    status = DataReader(dp, Topic(dp, "rt/ssmg/status", String), qos=RELIABLE)
    cmd = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist), qos=RELIABLE)
    deadline = time.monotonic() + m["timeout_s"]
    while not goal.get_matched_subscriptions():
        if time.monotonic() > deadline:
            sys.exit("ssmg's goal reader did not match")
        time.sleep(0.05)
    goal.write(String(data=m["goal"]))
    statuses, moving, done = 0, 0, None
    while done is None and time.monotonic() < deadline:
        for s in status.take(N=50):
            statuses += 1
            v = json.loads(s.data)
            if v.get("last_result") is not None:
                done = v
        moving += sum(1 for t in cmd.take(N=500) if t.linear.x != 0.0 or t.angular.z != 0.0)
        time.sleep(0.02)
    if done is None:
        sys.exit(f"no result on /ssmg/status within {m['timeout_s']} s ({statuses} statuses)")
    print(json.dumps({"status": done, "statuses": statuses, "moving_twists": moving}))


if __name__ == "__main__":
    main()
