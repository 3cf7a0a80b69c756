#!/usr/bin/env python3
"""A robot on real ROS 2 for the `ssmg ros2` test: rclpy (ROS 2's own client library,
from PyPI, on Fast DDS, its default middleware) carries the robot's camera, odometry,
goal and status, as a user's robot would; Eclipse Cyclone DDS carries the detector's
vision_msgs/Detection2DArray (vision_msgs has no wheel on PyPI).

The test's Rust side renders the gridworld and talks to this script in JSON lines:
- stdin, first line: {"goal": the JSON string to send on /ssmg/goal, "timeout_s": how
  long to run, "min_frames": frames to send at least, "camera": {"width", "height",
  "fx", "fy", "cx", "cy"}, "hostile": with
  the third frame, a detection of score 7, one of a NaN box, and an array stamped where
  there is no frame}.
- stdin, then one line a frame: {"stamp_ns", "rgb": file of rgb8 bytes, "depth": file of
  float32 metres, "base": [x, y, yaw] in odom, "boxes": [{"category", "score", "cx",
  "cy", "w", "h"}]}.
- stdout, one line a frame: {"twist": [v, w]}, the first twist on /cmd_vel after it
  (or [0, 0] when none came within a second), and at the end {"done": the status with
  the result (or null), "statuses", "map": the last /ssmg/map's frame, size and free
  cells, "twists", "rmw"}.

Camera, depth, camera info and odometry go out best effort (rclpy's sensor-data
profile, as camera drivers publish); the goal reliable; /ssmg/map is read reliable and
transient local, /ssmg/status and /cmd_vel reliable. The camera mount is not
published: ssmg's config gives it (`topics.static_transforms`).
"""

import json
import math
import sys
import time
from dataclasses import dataclass

import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.qos import (DurabilityPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header as RosHeader
from std_msgs.msg import String
from builtin_interfaces.msg import Time as RosTime

from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, sequence
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

from dds_peer import RELIABLE, Header, Point, Pose, Quaternion, stamp

OPTICAL = "camera_color_optical_frame"


@dataclass
class Point2D(IdlStruct, typename="vision_msgs::msg::dds_::Point2D_"):
    x: float64
    y: float64


@dataclass
class VisionPose2D(IdlStruct, typename="vision_msgs::msg::dds_::Pose2D_"):
    position: Point2D
    theta: float64


@dataclass
class BoundingBox2D(IdlStruct, typename="vision_msgs::msg::dds_::BoundingBox2D_"):
    center: VisionPose2D
    size_x: float64
    size_y: float64


@dataclass
class ObjectHypothesis(IdlStruct, typename="vision_msgs::msg::dds_::ObjectHypothesis_"):
    class_id: str
    score: float64


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class ObjectHypothesisWithPose(IdlStruct,
                               typename="vision_msgs::msg::dds_::ObjectHypothesisWithPose_"):
    hypothesis: ObjectHypothesis
    pose: PoseWithCovariance


@dataclass
class Detection2D(IdlStruct, typename="vision_msgs::msg::dds_::Detection2D_"):
    header: Header
    results: sequence[ObjectHypothesisWithPose]
    bbox: BoundingBox2D
    id: str


@dataclass
class Detection2DArray(IdlStruct, typename="vision_msgs::msg::dds_::Detection2DArray_"):
    header: Header
    detections: sequence[Detection2D]


def ros_header(ns, frame):
    return RosHeader(stamp=RosTime(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                     frame_id=frame)


def detection_array(f):
    h = Header(stamp=stamp(f["stamp_ns"]), frame_id=OPTICAL)
    zero = Pose(position=Point(x=0.0, y=0.0, z=0.0),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
    return Detection2DArray(header=h, detections=[
        Detection2D(
            header=h,
            results=[ObjectHypothesisWithPose(
                hypothesis=ObjectHypothesis(class_id=b["category"], score=b["score"]),
                pose=PoseWithCovariance(pose=zero, covariance=[0.0] * 36))],
            bbox=BoundingBox2D(center=VisionPose2D(position=Point2D(x=b["cx"], y=b["cy"]),
                                                   theta=0.0),
                               size_x=b["w"], size_y=b["h"]),
            id="")
        for b in f["boxes"]])


def main() -> None:
    setup = json.loads(sys.stdin.readline())
    cam = setup["camera"]
    w, h = cam["width"], cam["height"]
    rclpy.init()
    node = rclpy.create_node("rclpy_robot")
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub_rgb = node.create_publisher(Image, "/camera/color/image_raw", qos_profile_sensor_data)
    pub_depth = node.create_publisher(Image, "/camera/depth/image_raw", qos_profile_sensor_data)
    pub_info = node.create_publisher(CameraInfo, "/camera/color/camera_info",
                                     qos_profile_sensor_data)
    pub_odom = node.create_publisher(Odometry, "/odom", qos_profile_sensor_data)
    pub_goal = node.create_publisher(String, "/ssmg/goal", reliable)
    twists, statuses, state = [], [0], {"done": None, "map": None}

    def on_status(m):
        statuses[0] += 1
        v = json.loads(m.data)
        if v.get("last_result") is not None:
            state["done"] = v

    def on_map(m):
        state["map"] = {"frame_id": m.header.frame_id, "width": m.info.width,
                        "height": m.info.height, "free": sum(1 for c in m.data if c == 0)}

    node.create_subscription(String, "/ssmg/status", on_status, reliable)
    node.create_subscription(OccupancyGrid, "/ssmg/map", on_map, latched)
    node.create_subscription(Twist, "/cmd_vel", lambda t: twists.append((t.linear.x, t.angular.z)),
                             reliable)
    dp = DomainParticipant(0)
    pub_boxes = DataWriter(dp, Topic(dp, "rt/detections", Detection2DArray), qos=RELIABLE)
    deadline = time.monotonic() + setup["timeout_s"]
    k = [cam["fx"], 0.0, cam["cx"], 0.0, cam["fy"], cam["cy"], 0.0, 0.0, 1.0]
    goal_sent, seen_twists, frames = False, 0, 0
    for line in sys.stdin:
        if time.monotonic() > deadline or (state["done"] is not None
                                           and frames >= setup.get("min_frames", 0)):
            break
        f = json.loads(line)
        ns = f["stamp_ns"]
        rgb = open(f["rgb"], "rb").read()
        depth = open(f["depth"], "rb").read()
        frames += 1
        if setup.get("hostile") and frames == 3:
            # A detector's mistakes: a score of 7 and a box of NaN in this frame's
            # array, and an array stamped where there is no frame.
            bad = [{"category": "chair", "score": 7.0, "cx": 40.0, "cy": 30.0, "w": 10.0, "h": 10.0},
                   {"category": "chair", "score": 0.9, "cx": float("nan"), "cy": 30.0, "w": 10.0,
                    "h": 10.0}]
            pub_boxes.write(detection_array(dict(f, stamp_ns=ns - 123_000_000)))
            f = dict(f, boxes=f["boxes"] + bad)
        pub_boxes.write(detection_array(f))
        info = CameraInfo(header=ros_header(ns, OPTICAL), height=h, width=w, distortion_model="plumb_bob",
                          d=[0.0] * 5, k=k, r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                          p=k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0])
        pub_info.publish(info)
        x, y, yaw = f["base"]
        odom = Odometry(header=ros_header(ns, "odom"), child_frame_id="base_link")
        odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
        odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        pub_odom.publish(odom)
        pub_rgb.publish(Image(header=ros_header(ns, OPTICAL), height=h, width=w, encoding="rgb8",
                              is_bigendian=0, step=3 * w, data=rgb))
        pub_depth.publish(Image(header=ros_header(ns, OPTICAL), height=h, width=w, encoding="32FC1",
                                is_bigendian=0, step=4 * w, data=depth))
        # The goal once ssmg's goal reader has matched.
        if not goal_sent and pub_goal.get_subscription_count() > 0:
            pub_goal.publish(String(data=setup["goal"]))
            goal_sent = True
        # The next twist the node sends, at most a second.
        wait_until = time.monotonic() + 1.0
        while len(twists) <= seen_twists and time.monotonic() < wait_until:
            rclpy.spin_once(node, timeout_sec=0.01)
        twist = twists[seen_twists] if len(twists) > seen_twists else (0.0, 0.0)
        seen_twists = len(twists)
        print(json.dumps({"twist": list(twist)}), flush=True)
    # A last look at the status and the map (a 1 MB map, reliable: Fast DDS may take a
    # few of the node's periods to have it whole).
    end = time.monotonic() + 10.0
    while time.monotonic() < end and (state["done"] is None or state["map"] is None):
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"done": state["done"], "statuses": statuses[0], "map": state["map"],
                      "twists": len(twists), "goal_sent": goal_sent,
                      "rmw": rclpy.get_rmw_implementation_identifier()}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
