#!/usr/bin/env python3
"""The independent side of ssmg-ros2's wire-format test: rosbags' CDR (de)serialiser.

Reads on stdin a JSON list of {"type": "pkg/msg/Type", "hex": ssmg's bytes}. For each,
rosbags decodes ssmg's bytes (with its ROS 2 Jazzy type store), the values come back as
JSON, and rosbags encodes those values again. Writes on stdout a JSON list of
{"type", "decoded": values, "hex": rosbags' bytes}. The Rust test compares both.
"""

import dataclasses
import json
import sys

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)

# vision_msgs 4.x (Humble, Jazzy, Kilted) is not in rosbags' store: its types are
# registered from their field declarations.
VISION_MSGS = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose":
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/Detection2D":
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox2D bbox\nstring id\n",
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}
for _name, _text in VISION_MSGS.items():
    TS.register(get_types_from_msg(_text, _name))


def plain(v):
    if dataclasses.is_dataclass(v):
        return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)
                if not f.name.isupper() and not f.name.startswith("__")}
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def main() -> None:
    out = []
    for item in json.load(sys.stdin):
        ours = bytes.fromhex(item["hex"])
        msg = TS.deserialize_cdr(ours, item["type"])
        theirs = TS.serialize_cdr(msg, item["type"])
        out.append({"type": item["type"], "decoded": plain(msg), "hex": bytes(theirs).hex()})
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
