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
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)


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
