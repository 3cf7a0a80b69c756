# ssmg ros2 on a robot with a RealSense (aligned depth), odometry on /odom, the
# camera's mount on /tf_static (a URDF's robot_state_publisher), and a detector node
# publishing vision_msgs/Detection2DArray on /detections. docs/guide/ros2.md ("Put it on
# your robot") walks through it; `ssmg ros2 --help` lists every key with its default.
#
#   ssmg ros2 --config ssmg-cli/config/robot.yaml --json
topics:
  color: /camera/camera/color/image_raw
  depth: /camera/camera/aligned_depth_to_color/image_raw
  camera_info: /camera/camera/color/camera_info
  odometry: /odom            # the base's pose; /tf is still read for the camera mount
  fixed_frame: odom          # a localiser's `map` frame if the robot has one
  base_frame: base_link
  static_transforms: []      # without a URDF publisher, the mount here instead:
  # - {parent: base_link, child: camera_color_optical_frame,
  #    translation_m: [0.1, 0.0, 0.5], rotation_xyzw: [-0.5, 0.5, -0.5, 0.5]}
depth:
  min_m: 0.3                 # a D435's near limit at 640x480
  max_m: 4.0                 # unreliable past about 4 m
  pixel_stride: null         # chosen from the camera: rays within half a cell at max_m
perception:
  detector:
    topic: /detections
    labels: null             # a label file if class_id is an index (COCO's 56 = chair)
    min_score: 0.4
    wait_s: 0.2
  reasoner: null             # or {base_url: http://gpu-box:8000/v1, model: Qwen/Qwen2.5-VL-7B-Instruct}
  scorer: none               # vlm: the reasoner's server fills the value map, on keyframes
  captioner: none            # vlm: captions of the objects detected
memory:
  file: null                 # e.g. /var/lib/ssmg/robot.memory: kept across runs (fixed_frame must be `map`)
  save_period_s: 60
cmd_vel: /ssmg/cmd_vel       # rank it below Nav2's in your twist mux until you trust it
qos:
  sensors: best_effort       # matches every camera driver
