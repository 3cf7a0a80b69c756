#!/usr/bin/env python3
"""The independent side of ssmg-ros2's live test: Eclipse Cyclone DDS (its Python
binding, with its own CDR serialiser and DDS stack) plays a robot's camera and TF.

Reads on stdin the JSON manifest of write_bag.py plus {"hz": publish rate, "listen_s":
how long to listen after the last frame, "bad": optional, send the bad stream below,
"flood_s": optional, send the good frames in a loop for that long with hostile
messages on every topic between them (flood below)}. Waits until ssmg's readers have matched,
publishes /tf_static and camera info, then per frame /tf (odom -> base_link), colour
(rgb8) and depth (32FC1) under the ROS 2 topic and type names, then listens to
/ssmg/map and /cmd_vel. Prints one JSON object: what it sent and what it received (the
last map's header, size and cell counts; the twists).

It runs inside the test's private network namespace (only loopback up).
"""

import json
import math
import pathlib
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int8, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time
    resolution: float32
    width: uint32
    height: uint32
    origin: Pose


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header
    info: MapMetaData
    data: sequence[int8]


@dataclass
class ShortImage(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    """An Image cut after its header: bytes that do not decode as an Image."""
    header: Header


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


OPTICAL = "camera_color_optical_frame"
SENSOR = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(5))
LATCHED = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
              Policy.History.KeepLast(1))
RELIABLE = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
               Policy.History.KeepLast(10))


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def tfs(parent, child, ns, xyz, q):
    return TransformStamped(
        header=Header(stamp=stamp(ns), frame_id=parent), child_frame_id=child,
        transform=Transform(translation=Vector3(*xyz), rotation=Quaternion(*q)))


def frame_msgs(f, w, h, frame_id=OPTICAL, rgb_enc="rgb8", depth_bytes=None):
    ns = f["stamp_ns"]
    rgb = list(pathlib.Path(f["rgb"]).read_bytes())
    depth = depth_bytes if depth_bytes is not None else pathlib.Path(f["depth"]).read_bytes()
    color = Image(header=Header(stamp=stamp(ns), frame_id=frame_id), height=h, width=w,
                  encoding=rgb_enc, is_bigendian=0, step=w * 3, data=rgb)
    d = Image(header=Header(stamp=stamp(ns), frame_id=frame_id), height=h, width=w,
              encoding="32FC1", is_bigendian=0, step=w * 4, data=list(depth))
    return color, d


def odom_tf(f):
    x, y, yaw = f["base"]
    return TFMessage(transforms=[tfs("odom", "base_link", f["stamp_ns"], (x, y, 0.0),
                                     (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))])


def bad_stream(m, info, w, h, w_static, w_tf, w_info, w_rgb, w_depth, dp):
    """In order, 0.6 s apart: a colour image in an encoding ssmg does not read (its
    depth partner is skipped); a depth image whose data is half its size (skipped); an
    Image cut after its header on the depth topic (undecodable); a frame with NaN and
    zero depth (integrated: those pixels carry no range); a frame whose camera frame is
    in a TF loop (skipped); two good frames, the later stamp first (both integrated)."""
    import struct

    fr = m["frames"]
    w_short = DataWriter(dp, Topic(dp, "rt/camera/depth/image_raw", ShortImage), qos=SENSOR)
    # The loop: loop_a -> loop_b -> loop_a, never reaching odom.
    w_static.write(TFMessage(transforms=[
        tfs("base_link", OPTICAL, fr[0]["stamp_ns"], (0.0, 0.0, m["camera"]["height_m"]),
            (-0.5, 0.5, -0.5, 0.5)),
        tfs("loop_a", "loop_b", fr[0]["stamp_ns"], (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        tfs("loop_b", "loop_a", fr[0]["stamp_ns"], (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]))

    def send(f, color, depth):
        w_info.write(info)
        w_tf.write(odom_tf(f))
        if color is not None:
            w_rgb.write(color)
        if depth is not None:
            w_depth.write(depth)
        time.sleep(0.6)

    c, d = frame_msgs(fr[0], w, h, rgb_enc="mono16")
    send(fr[0], c, d)
    c, d = frame_msgs(fr[1], w, h)
    d.data = d.data[: len(d.data) // 2]
    send(fr[1], c, d)
    w_short.write(ShortImage(header=Header(stamp=stamp(fr[2]["stamp_ns"]), frame_id=OPTICAL)))
    time.sleep(0.3)
    raw = bytearray(pathlib.Path(fr[3]["depth"]).read_bytes())
    for i in range(0, len(raw) // 4, 7):
        raw[4 * i: 4 * i + 4] = struct.pack("<f", float("nan") if i % 2 else 0.0)
    c, d = frame_msgs(fr[3], w, h, depth_bytes=bytes(raw))
    send(fr[3], c, d)
    c, d = frame_msgs(fr[4], w, h, frame_id="loop_a")
    send(fr[4], c, d)
    later, earlier = frame_msgs(fr[6], w, h), frame_msgs(fr[5], w, h)
    w_tf.write(odom_tf(fr[5]))
    send(fr[6], *later)
    send(fr[5], *earlier)


@dataclass
class StringMsg(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


def hostile(i, t0, info, w, h):
    """The i-th hostile message of a flood, as (topic, message): every kind of bad
    input a publisher on the robot's network can send."""
    far = t0 + 10**15  # a stamp no good frame is near
    k = i % 14
    if k == 0:  # a transform of an unknown frame far away
        return "tf", TFMessage(transforms=[tfs("odom", f"evil_{i % 5000}", far, (1e5, 1e5, 0.0), (0, 0, 0, 1))])
    if k == 1:  # the base far away, at a stamp nowhere near the frames
        return "tf", TFMessage(transforms=[tfs("odom", "base_link", far, (770.0, 770.0, 0.0), (0, 0, 0, 1))])
    if k == 2:  # not rigid
        return "tf", TFMessage(transforms=[tfs("odom", "base_link", far, (float("nan"), 0.0, 0.0), (0, 0, 0, 0))])
    if k == 3:  # a loop on the static tree
        return "tf_static", TFMessage(transforms=[tfs("odom", "odom", t0, (0, 0, 0), (0, 0, 0, 1))])
    if k == 4:  # fx in the wrong unit
        bad = CameraInfo(**{**info.__dict__, "k": [1e-3, 0, 320.0, 0, 1e-3, 240.0, 0, 0, 1]})
        return "info", bad
    if k == 5:
        bad = CameraInfo(**{**info.__dict__, "width": 0, "height": 0})
        return "info", bad
    if k == 6:
        bad = CameraInfo(**{**info.__dict__, "k": [float("nan")] * 9})
        return "info", bad
    if k == 7:  # a colour image claiming 60000 x 60000 pixels
        return "rgb", Image(header=Header(stamp=stamp(far), frame_id=OPTICAL), height=60000, width=60000,
                            encoding="rgb8", is_bigendian=0, step=180000, data=[0] * 12)
    if k == 8:
        return "rgb", Image(header=Header(stamp=stamp(far), frame_id=OPTICAL), height=h, width=w,
                            encoding="yuv422", is_bigendian=0, step=w * 2, data=[0] * (w * h * 2))
    if k == 9:  # depth of the wrong size
        return "depth", Image(header=Header(stamp=stamp(far), frame_id=OPTICAL), height=h, width=w,
                              encoding="32FC1", is_bigendian=0, step=w * 4, data=[0] * 17)
    if k == 10:  # depth claiming 16384 x 16384
        return "depth", Image(header=Header(stamp=stamp(far), frame_id=OPTICAL), height=16384, width=16384,
                              encoding="16UC1", is_bigendian=0, step=32768, data=[0] * 64)
    if k == 11:  # depth cut after its header
        return "short", ShortImage(header=Header(stamp=stamp(far), frame_id=OPTICAL))
    if k == 12:  # a goal that is not one
        return "goal", StringMsg(data=["{", "[1, 2]", '{"kind": "smell", "category": "x"}',
                                       '{"kind": "image", "category": "sofa"}', "x" * 60000][i % 5])
    return "goal_image", Image(header=Header(stamp=stamp(far), frame_id="x"), height=2, width=2,
                               encoding="rgb8", is_bigendian=0, step=6, data=[1] * 5)


def flood(m, info, w, h, writers, r_status, r_cmd, dp):
    """Good frames at m["hz"], in a loop, for m["flood_s"] seconds, with hostile
    messages sent as fast as possible between them; the status messages' arrival."""
    w_static, w_tf, w_info, w_rgb, w_depth = writers
    w_short = DataWriter(dp, Topic(dp, "rt/camera/depth/image_raw", ShortImage), qos=SENSOR)
    w_goal = DataWriter(dp, Topic(dp, "rt/ssmg/goal", StringMsg), qos=RELIABLE)
    w_goal_image = DataWriter(dp, Topic(dp, "rt/ssmg/goal_image", Image), qos=RELIABLE)
    out = {"tf": w_tf, "tf_static": w_static, "info": w_info, "rgb": w_rgb, "depth": w_depth,
           "short": w_short, "goal": w_goal, "goal_image": w_goal_image}
    t0 = m["frames"][0]["stamp_ns"]
    frames = m["frames"]
    period = 1.0 / m["hz"]
    start = time.monotonic()
    next_at, sent, bad, i, loop = start, 0, 0, 0, 0
    statuses = []
    while time.monotonic() - start < m["flood_s"]:
        if time.monotonic() >= next_at:
            f = dict(frames[sent % len(frames)])
            loop = sent // len(frames)
            # Each pass over the frames later in time, so that each is a new frame.
            f["stamp_ns"] = f["stamp_ns"] + loop * 10**10
            c, d = frame_msgs(f, w, h)
            w_info.write(info)
            w_tf.write(odom_tf(f))
            w_rgb.write(c)
            w_depth.write(d)
            sent += 1
            next_at += period
        topic, msg = hostile(i, t0, info, w, h)
        out[topic].write(msg)
        bad += 1
        i += 1
        for s in r_status.take(N=100):
            statuses.append(time.monotonic() - start)
        r_cmd.take(N=100)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        for s in r_status.take(N=100):
            statuses.append(time.monotonic() - start)
        time.sleep(0.01)
    gaps = [b - a for a, b in zip(statuses, statuses[1:])]
    return {"sent": sent, "hostile": bad, "statuses": len(statuses),
            "first_status_s": statuses[0] if statuses else None,
            "max_status_gap_s": max(gaps) if gaps else None}


def main() -> None:
    m = json.load(sys.stdin)
    cam = m["camera"]
    w, h = cam["width"], cam["height"]
    dp = DomainParticipant(0)

    def writer(name, ty, qos):
        return DataWriter(dp, Topic(dp, "rt" + name, ty), qos=qos)

    def reader(name, ty, qos):
        return DataReader(dp, Topic(dp, "rt" + name, ty), qos=qos)

    w_static = writer("/tf_static", TFMessage, LATCHED)
    w_tf = writer("/tf", TFMessage, SENSOR)
    w_info = writer("/camera/color/camera_info", CameraInfo, SENSOR)
    w_rgb = writer("/camera/color/image_raw", Image, SENSOR)
    w_depth = writer("/camera/depth/image_raw", Image, SENSOR)
    r_map = reader("/ssmg/map", OccupancyGrid, LATCHED)
    r_cmd = reader("/cmd_vel", Twist, RELIABLE)

    # Discovery first: a best-effort sample sent before the reader matched is lost.
    deadline = time.monotonic() + 30
    writers = [w_static, w_tf, w_info, w_rgb, w_depth]
    while not all(x.get_matched_subscriptions() for x in writers):
        if time.monotonic() > deadline:
            sys.exit("ssmg's readers did not match within 30 s")
        time.sleep(0.05)
    matched_after = 30 - (deadline - time.monotonic())

    t0 = m["frames"][0]["stamp_ns"]
    w_static.write(TFMessage(transforms=[
        tfs("base_link", OPTICAL, t0, (0.0, 0.0, cam["height_m"]), (-0.5, 0.5, -0.5, 0.5))]))
    k = [cam["fx"], 0.0, cam["cx"], 0.0, cam["fy"], cam["cy"], 0.0, 0.0, 1.0]
    info = CameraInfo(
        header=Header(stamp=stamp(t0), frame_id=OPTICAL), height=h, width=w,
        distortion_model="plumb_bob", d=[0.0] * 5, k=k, r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
        p=k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0], binning_x=0, binning_y=0,
        roi=RegionOfInterest(0, 0, 0, 0, False))
    if m.get("bad"):
        bad_stream(m, info, w, h, w_static, w_tf, w_info, w_rgb, w_depth, dp)
        print(json.dumps({"sent": "bad"}))
        return
    if m.get("flood_s"):
        r_status = reader("/ssmg/status", StringMsg, RELIABLE)
        got = flood(m, info, w, h, (w_static, w_tf, w_info, w_rgb, w_depth), r_status, r_cmd, dp)
        print(json.dumps(got))
        return
    period = 1.0 / m["hz"]
    sent = 0
    next_at = time.monotonic()
    for f in m["frames"]:
        ns = f["stamp_ns"]
        x, y, yaw = f["base"]
        w_info.write(info)
        w_tf.write(TFMessage(transforms=[
            tfs("odom", "base_link", ns, (x, y, 0.0), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))]))
        rgb = list(pathlib.Path(f["rgb"]).read_bytes())
        w_rgb.write(Image(header=Header(stamp=stamp(ns), frame_id=OPTICAL), height=h, width=w,
                          encoding="rgb8", is_bigendian=0, step=w * 3, data=rgb))
        depth = list(pathlib.Path(f["depth"]).read_bytes())
        w_depth.write(Image(header=Header(stamp=stamp(ns), frame_id=OPTICAL), height=h, width=w,
                            encoding="32FC1", is_bigendian=0, step=w * 4, data=depth))
        sent += 1
        next_at += period
        time.sleep(max(0.0, next_at - time.monotonic()))

    last_map, twists = None, []
    end = time.monotonic() + m["listen_s"]
    while time.monotonic() < end:
        for g in r_map.take(N=10):
            last_map = g
        twists += [(t.linear.x, t.linear.y, t.angular.z) for t in r_cmd.take(N=100)]
        time.sleep(0.02)
    out = {"sent": sent, "matched_after_s": matched_after, "twists": len(twists),
           "nonzero_twists": sum(1 for t in twists if any(v != 0.0 for v in t))}
    if last_map is not None:
        out["map"] = {
            "frame_id": last_map.header.frame_id, "width": last_map.info.width,
            "height": last_map.info.height, "resolution": last_map.info.resolution,
            "free": sum(1 for v in last_map.data if v == 0),
            "occupied": sum(1 for v in last_map.data if v == 100),
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
