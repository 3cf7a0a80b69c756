#!/usr/bin/env python3
"""A second independent reader of rosbag2 MCAP bags: Foxglove's mcap-ros2-support
decodes every message from its `ros2msg` schema text (not from ssmg's or rosbags'
message definitions).

Reads on stdin {"mcap": path}. Prints a JSON list, one entry per message in file order:
[topic, log_time_ns, summary], the summary holding the fields the replay uses (stamps,
frames, sizes, encodings, intrinsics, transforms).
"""

import json
import sys

from mcap_ros2.reader import read_ros2_messages


def stamp(h):
    return [h.stamp.sec, h.stamp.nanosec, h.frame_id]


def summary(schema, m):
    if schema == "sensor_msgs/msg/Image":
        return stamp(m.header) + [m.height, m.width, m.encoding, m.step, len(m.data)]
    if schema == "sensor_msgs/msg/CameraInfo":
        return stamp(m.header) + [m.height, m.width, list(m.k)]
    if schema == "tf2_msgs/msg/TFMessage":
        return [stamp(t.header) + [t.child_frame_id,
                                   [t.transform.translation.x, t.transform.translation.y,
                                    t.transform.translation.z],
                                   [t.transform.rotation.x, t.transform.rotation.y,
                                    t.transform.rotation.z, t.transform.rotation.w]]
                for t in m.transforms]
    return None


def main() -> None:
    path = json.load(sys.stdin)["mcap"]
    out = []
    for r in read_ros2_messages(path):
        out.append([r.channel.topic, r.log_time_ns, summary(r.schema.name, r.ros_msg)])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
