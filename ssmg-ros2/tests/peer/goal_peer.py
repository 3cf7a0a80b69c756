#!/usr/bin/env python3
"""The independent side of the `ssmg ros2` goal test: Eclipse Cyclone DDS (its Python
binding) as the user who sends a goal and watches the status.

Reads on stdin {"goal": the JSON string to send, "timeout_s": how long to wait}. Waits
for ssmg's goal reader, sends the goal on /ssmg/goal (std_msgs/String), then reads
/ssmg/status until a status carries a result, and prints one JSON object: the status
seen with the result, how many statuses came, how many twists it saw on /cmd_vel that
were not zero, the last value map (/ssmg/value) and plan (/ssmg/plan) it received, the
longest gap between two statuses, how many statuses came while a navigator step was
out (and the longest such step), the events the statuses named, and those first named
after a status that came while a step was out.
The message types are dds_peer.py's.
"""

import json
import sys
import time
from dataclasses import dataclass

from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import sequence
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from dds_peer import RELIABLE, Header, OccupancyGrid, Pose, Twist


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class Path(IdlStruct, typename="nav_msgs::msg::dds_::Path_"):
    header: Header
    poses: sequence[PoseStamped]


def main() -> None:
    m = json.load(sys.stdin)
    dp = DomainParticipant(0)
    goal = DataWriter(dp, Topic(dp, "rt/ssmg/goal", String), qos=RELIABLE)
    status = DataReader(dp, Topic(dp, "rt/ssmg/status", String), qos=RELIABLE)
    cmd = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist), qos=RELIABLE)
    value = DataReader(dp, Topic(dp, "rt/ssmg/value", OccupancyGrid), qos=RELIABLE)
    plan = DataReader(dp, Topic(dp, "rt/ssmg/plan", Path), qos=RELIABLE)
    last_value, last_plan = None, None
    deadline = time.monotonic() + m["timeout_s"]
    while not goal.get_matched_subscriptions():
        if time.monotonic() > deadline:
            sys.exit("ssmg's goal reader did not match")
        time.sleep(0.05)
    goal.write(String(data=m["goal"]))
    statuses, moving, done = 0, 0, None
    # The node's loop: the longest silence between statuses, and what they said while
    # a navigator step was out.
    last_at, max_gap, while_out, max_out, events = None, 0.0, 0, 0.0, set()
    stepped, later_events = False, set()
    while done is None and time.monotonic() < deadline:
        for s in status.take(N=50):
            statuses += 1
            now = time.monotonic()
            if last_at is not None:
                max_gap = max(max_gap, now - last_at)
            last_at = now
            v = json.loads(s.data)
            if v.get("step_out_s") is not None:
                while_out += 1
                max_out = max(max_out, v["step_out_s"])
                stepped = True
            e = v.get("last_event")
            if e is not None:
                if stepped and e not in events:
                    later_events.add(e)
                events.add(e)
            if v.get("last_result") is not None:
                done = v
        moving += sum(1 for t in cmd.take(N=500) if t.linear.x != 0.0 or t.angular.z != 0.0)
        for g in value.take(N=10):
            last_value = {"frame_id": g.header.frame_id, "width": g.info.width,
                          "height": g.info.height,
                          "seen": sum(1 for v in g.data if v >= 0),
                          "max": max(g.data) if len(g.data) else None}
        for p in plan.take(N=10):
            last_plan = {"frame_id": p.header.frame_id, "poses": len(p.poses)}
        time.sleep(0.02)
    if done is None:
        sys.exit(f"no result on /ssmg/status within {m['timeout_s']} s ({statuses} statuses)")
    print(json.dumps({"status": done, "statuses": statuses, "moving_twists": moving,
                      "value": last_value, "plan": last_plan,
                      "max_status_gap_s": max_gap, "statuses_while_stepping": while_out,
                      "max_step_out_s": max_out, "events": sorted(events),
                      "events_after_a_step_out": sorted(later_events)}))


if __name__ == "__main__":
    main()
