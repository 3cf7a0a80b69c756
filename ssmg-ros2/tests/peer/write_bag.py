#!/usr/bin/env python3
"""The independent side of ssmg-ros2's bag test: rosbags writes a rosbag2 MCAP bag.

Reads on stdin a JSON manifest: {"out": bag folder, "frames": [{"stamp_ns", "rgb",
"depth" (raw files: rgb8 bytes, float32 little-endian metres), "base": [x, y, yaw]}],
"camera": {"width", "height", "fx", "fy", "cx", "cy", "height_m"}, "depth_encoding":
"32FC1" | "16UC1", "extra_topic": optional {"topic", "type"}, "odometry": optional,
true for /odom (nav_msgs/Odometry) instead of /tf}. Writes colour, depth, camera info,
/tf (odom -> base_link per frame) and /tf_static (base_link -> the optical frame) with
rosbags' own message classes and CDR serialiser. A frame with "camera_pose": [x, y, z,
qx, qy, qz, qw] instead of "base" (a camera held by hand) puts odom -> the optical
frame itself on /tf.
"""

import json
import math
import pathlib
import sys

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
Time = T["builtin_interfaces/msg/Time"]
Header = T["std_msgs/msg/Header"]
Image = T["sensor_msgs/msg/Image"]
CameraInfo = T["sensor_msgs/msg/CameraInfo"]
RegionOfInterest = T["sensor_msgs/msg/RegionOfInterest"]
TFMessage = T["tf2_msgs/msg/TFMessage"]
TransformStamped = T["geometry_msgs/msg/TransformStamped"]
Transform = T["geometry_msgs/msg/Transform"]
Vector3 = T["geometry_msgs/msg/Vector3"]
Quaternion = T["geometry_msgs/msg/Quaternion"]
String = T["std_msgs/msg/String"]
Odometry = T["nav_msgs/msg/Odometry"]
Pose = T["geometry_msgs/msg/Pose"]
Point = T["geometry_msgs/msg/Point"]
PoseWithCovariance = T["geometry_msgs/msg/PoseWithCovariance"]
Twist = T["geometry_msgs/msg/Twist"]
TwistWithCovariance = T["geometry_msgs/msg/TwistWithCovariance"]

OPTICAL = "camera_color_optical_frame"


def stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def tfs(parent, child, ns, xyz, q):
    return TransformStamped(
        header=Header(stamp=stamp(ns), frame_id=parent), child_frame_id=child,
        transform=Transform(translation=Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
                            rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))


def main() -> None:
    m = json.load(sys.stdin)
    cam = m["camera"]
    w, h = cam["width"], cam["height"]
    enc = m.get("depth_encoding", "32FC1")
    with Writer(pathlib.Path(m["out"]), version=9, storage_plugin=StoragePlugin.MCAP) as bag:
        def conn(topic, ty):
            return bag.add_connection(topic, ty, typestore=TS)

        c_rgb = conn("/camera/color/image_raw", "sensor_msgs/msg/Image")
        c_depth = conn("/camera/depth/image_raw", "sensor_msgs/msg/Image")
        c_info = conn("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")
        c_tf = conn("/tf", "tf2_msgs/msg/TFMessage")
        c_odom = conn("/odom", "nav_msgs/msg/Odometry") if m.get("odometry") else None
        c_static = conn("/tf_static", "tf2_msgs/msg/TFMessage")
        extra = m.get("extra_topic")
        c_extra = conn(extra["topic"], extra["type"]) if extra else None

        def put(c, ns, msg, ty):
            bag.write(c, ns, TS.serialize_cdr(msg, ty))

        t0 = m["frames"][0]["stamp_ns"]
        # The optical frame (z forward, x right, y down) on the base, height_m up.
        if "base" in m["frames"][0]:
            put(c_static, t0, TFMessage(transforms=[
                tfs("base_link", OPTICAL, t0, (0.0, 0.0, cam["height_m"]), (-0.5, 0.5, -0.5, 0.5))]),
                "tf2_msgs/msg/TFMessage")
        k = [cam["fx"], 0.0, cam["cx"], 0.0, cam["fy"], cam["cy"], 0.0, 0.0, 1.0]
        info = CameraInfo(
            header=Header(stamp=stamp(t0), frame_id=OPTICAL), height=h, width=w,
            distortion_model="plumb_bob", d=np.zeros(5), k=np.array(k),
            r=np.eye(3).reshape(-1), p=np.array(k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0]),
            binning_x=0, binning_y=0,
            roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        put(c_info, t0, info, "sensor_msgs/msg/CameraInfo")
        def put_base(f, ns):
            x, y, yaw = f["base"]
            q = Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
            if c_odom is not None:
                zero = Vector3(x=0.0, y=0.0, z=0.0)
                put(c_odom, ns, Odometry(
                    header=Header(stamp=stamp(ns), frame_id="odom"), child_frame_id="base_link",
                    pose=PoseWithCovariance(pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=q),
                                            covariance=np.zeros(36)),
                    twist=TwistWithCovariance(twist=Twist(linear=zero, angular=zero),
                                              covariance=np.zeros(36))),
                    "nav_msgs/msg/Odometry")
            else:
                put(c_tf, ns, TFMessage(transforms=[
                    tfs("odom", "base_link", ns, (x, y, 0.0), (q.x, q.y, q.z, q.w))]),
                    "tf2_msgs/msg/TFMessage")

        def write_images(f, ns):
            rgb = np.frombuffer(pathlib.Path(f["rgb"]).read_bytes(), dtype=np.uint8)
            put(c_rgb, ns, Image(header=Header(stamp=stamp(ns), frame_id=OPTICAL), height=h, width=w,
                                 encoding="rgb8", is_bigendian=0, step=w * 3, data=rgb),
                "sensor_msgs/msg/Image")
            d = np.frombuffer(pathlib.Path(f["depth"]).read_bytes(), dtype="<f4")
            if enc == "16UC1":
                # REP 117: 0 is no reading (NaN, +inf); 65535 mm is the largest value.
                mm = np.where(np.isfinite(d) & (d > 0), np.clip(np.round(d * 1000), 0, 65535), 0)
                data, step = mm.astype("<u2").view(np.uint8), w * 2
            else:
                data, step = d.view(np.uint8), w * 4
            put(c_depth, ns + 1000, Image(header=Header(stamp=stamp(ns), frame_id=OPTICAL), height=h,
                                          width=w, encoding=enc, is_bigendian=0, step=step, data=data),
                "sensor_msgs/msg/Image")
            if c_extra is not None:
                put(c_extra, ns, String(data="hello"), "std_msgs/msg/String")

        for f in m["frames"]:
            ns = f["stamp_ns"]
            if "camera_pose" in f:
                x, y, z, qx, qy, qz, qw = f["camera_pose"]
                put(c_tf, ns, TFMessage(transforms=[tfs("odom", OPTICAL, ns, (x, y, z), (qx, qy, qz, qw))]),
                    "tf2_msgs/msg/TFMessage")
            else:
                put_base(f, ns)
            write_images(f, ns)
    print(json.dumps({"ok": True}))


if __name__ == "__main__":
    main()
