//! What DDS costs the live node: RGB-D frames rendered by the gridworld, published over
//! DDS on loopback at a fixed rate by a second participant in this process, taken and
//! integrated by [`RosNode`]; against integrating the same frames in process.
//!
//! Run it inside a private network namespace with only loopback up (DDS discovery
//! multicasts on every interface):
//!
//! ```text
//! cargo build --release -p ssmg-ros2 --example dds_loopback
//! unshare -n sh -c 'ip link set lo up && ip link set lo multicast on && \
//!     target/release/examples/dds_loopback --frames 300 --hz 15 --size 640x480'
//! ```
//!
//! With `--detections`, a detector's `vision_msgs/Detection2DArray` goes out beside
//! each frame (the gridworld detector's boxes, as a robot's detector node publishes
//! them) and the node pairs each frame with its array; the boxes are also masked from
//! depth in process (what the navigator does with them), timed apart.
//!
//! Prints one JSON object: frames sent, integrated, skipped; the node's time per frame
//! (taking colour, depth, TF and detections off DDS, decoding, pairing, posing,
//! integrating) and the in-process integration of the same frames, medians in
//! milliseconds.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile};
use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::{BoxMaskConfig, BoxMasker, DepthFrame, Detector as _, GridSpec, PixelBox};
use ssmg_policy::{Action, Command, Driver, Pose2};
use ssmg_ros2::convert::{base_from_optical, camera_info_of, depth_msg, rgb_msg, tf_message};
use ssmg_ros2::detections::DetectorConfig;
use ssmg_ros2::msg::{CameraInfo, Detection2DArray, Header, Image, RosMessage, TfMessage, Time};
use ssmg_ros2::node::{DetectorChoice, NodeConfig, RosNode};
use ssmg_ros2::testing::detection_array;
use ssmg_sim::sim::{BaseNoise, Camera, SimBase, SimConfig, perception_for};

/// The first frame's stamp, seconds.
const T0: f64 = 1_700_000_000.0;

const OPTICAL: &str = "camera_color_optical_frame";

fn arg(name: &str, default: &str) -> String {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
        .unwrap_or_else(|| default.to_owned())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn header(stamp: &Time, frame: &str) -> Header {
    Header {
        stamp: stamp.clone(),
        frame_id: frame.into(),
    }
}

fn publisher<M: RosMessage>(
    node: &mut ros2_client::Node,
    name: &str,
    qos: &QosProfile,
) -> Publisher<M> {
    let mut parts = M::NAME.split('/');
    let (pkg, ty) = (parts.next().unwrap(), parts.nth(1).unwrap());
    let topic = node
        .create_topic(
            &Name::parse(name).unwrap(),
            MessageTypeName::new(pkg, ty),
            qos,
        )
        .unwrap();
    node.create_publisher::<M>(&topic, None).unwrap()
}

/// One frame as the messages a camera driver, odometry and a detector publish.
struct Sent {
    tf: TfMessage,
    color: Image,
    depth: Image,
    detections: Option<Detection2DArray>,
}

/// A drive through a generated house, rendered up front: the messages of each frame,
/// and the same frames as ssmg's.
fn render(
    camera: Camera,
    frames: usize,
    hz: f64,
    detections: bool,
) -> (Vec<Sent>, Vec<(DepthFrame, Vec<PixelBox>)>) {
    let world =
        Arc::new(ssmg_sim::world::generate(ssmg_sim::world::BuildingKind::House, 4).unwrap());
    let main = world.main_component();
    let start = (0..main.spec().len()).find(|&i| main.data()[i]).unwrap();
    let p = main.spec().cell_center(main.spec().cell_at(start));
    let mut base = SimBase::new(
        world,
        camera,
        Pose2::new(p.x, p.y, 0.0),
        BaseNoise::default(),
        1,
    );
    let sim = SimConfig::at(camera.intrinsics.width(), camera.intrinsics.height()).unwrap();
    let mut detector = detections.then(|| perception_for(base.world(), &base, &sim, 1).0);
    let mut sent = Vec::new();
    let mut local = Vec::new();
    for i in 0..frames {
        let obs = base.observe().unwrap();
        let pose = obs.base_in_world;
        let o = &obs.observation;
        let stamp = Time::from_seconds(T0 + i as f64 / hz);
        let odom_from_base = nalgebra::Isometry3::new(
            nalgebra::Vector3::new(pose.x_m, pose.y_m, 0.0),
            nalgebra::Vector3::z() * pose.yaw_rad,
        );
        let found = detector.as_mut().map(|d| d.detect(o).unwrap());
        sent.push(Sent {
            tf: tf_message(header(&stamp, "odom"), "base_link", &odom_from_base),
            color: rgb_msg(&o.rgb, header(&stamp, OPTICAL)),
            depth: depth_msg(o.frame.depth(), header(&stamp, OPTICAL)),
            detections: found
                .as_ref()
                .map(|f| detection_array(f, header(&stamp, OPTICAL))),
        });
        let boxes = found.iter().flatten().map(|d| d.bbox).collect();
        local.push((o.frame.clone(), boxes));
        let a = if i % 4 == 3 {
            Action::Forward
        } else {
            Action::TurnLeft
        };
        base.act(&Command::Discrete(a)).unwrap();
    }
    (sent, local)
}

/// A second participant publishes the frames at `hz` while this thread spins `node`.
/// Returns the node's time per integrated frame (ms) and the publishing time (s).
fn publish_and_spin(
    node: &mut RosNode,
    sent: Vec<Sent>,
    info: &CameraInfo,
    camera_height_m: f64,
    hz: f64,
) -> (Vec<f64>, f64) {
    let robot_ctx = Context::new().unwrap();
    let mut robot = robot_ctx
        .new_node(NodeName::new("/", "robot").unwrap(), NodeOptions::new())
        .unwrap();
    let sensor = QosProfile::publisher_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 });
    let latched = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 });
    let p_static = publisher::<TfMessage>(&mut robot, "/tf_static", &latched);
    let p_tf = publisher::<TfMessage>(&mut robot, "/tf", &sensor);
    let p_info = publisher::<CameraInfo>(&mut robot, "/camera/color/camera_info", &sensor);
    let p_color = publisher::<Image>(&mut robot, "/camera/color/image_raw", &sensor);
    let p_depth = publisher::<Image>(&mut robot, "/camera/depth/image_raw", &sensor);
    // A detector node's default is reliable.
    let reliable = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 });
    let p_detections = publisher::<Detection2DArray>(&mut robot, "/detections", &reliable);
    // Discovery: wait until the robot's participant has seen the node's readers.
    let deadline = Instant::now() + Duration::from_secs(30);
    while ["/tf", "/camera/color/image_raw", "/camera/depth/image_raw"]
        .iter()
        .any(|t| robot.subscription_count(t) == 0)
    {
        assert!(
            Instant::now() < deadline,
            "the node's readers were not discovered"
        );
        node.spin_once().unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let stamp0 = Time::from_seconds(T0);
    p_static
        .publish(tf_message(
            header(&stamp0, "base_link"),
            OPTICAL,
            &base_from_optical(camera_height_m),
        ))
        .unwrap();
    let period = Duration::from_secs_f64(1.0 / hz);
    let mut node_ms = Vec::new();
    let started = Instant::now();
    let mut next = Instant::now();
    let mut integrated = 0;
    let mut busy_ms = 0.0;
    for s in sent {
        p_info.publish(info.clone()).unwrap();
        p_tf.publish(s.tf).unwrap();
        p_color.publish(s.color).unwrap();
        if let Some(d) = s.detections {
            p_detections.publish(d).unwrap();
        }
        p_depth.publish(s.depth).unwrap();
        next += period;
        // Spin until the period is over. A frame's cost is the time of the spins that
        // took messages since the frame before it was integrated.
        while Instant::now() < next {
            let t = Instant::now();
            let taken = node.spin_once().unwrap();
            if taken > 0 {
                busy_ms += t.elapsed().as_secs_f64() * 1e3;
            }
            let frames_now = node.frames();
            if frames_now > integrated {
                node_ms.push(busy_ms / (frames_now - integrated) as f64);
                integrated = frames_now;
                busy_ms = 0.0;
            }
            if taken == 0 {
                std::thread::sleep(Duration::from_micros(500));
            }
        }
    }
    (node_ms, started.elapsed().as_secs_f64())
}

fn main() {
    let frames: usize = arg("--frames", "300").parse().unwrap();
    let hz: f64 = arg("--hz", "15").parse().unwrap();
    let size = arg("--size", "640x480");
    let (w, h) = size.split_once('x').unwrap();
    let camera = Camera::new(w.parse().unwrap(), h.parse().unwrap()).unwrap();
    let detections = std::env::args().any(|a| a == "--detections");

    let (sent, local) = render(camera, frames, hz, detections);
    let info = camera_info_of(&camera.intrinsics, header(&Time::from_seconds(T0), OPTICAL));
    let spec = GridSpec::new(0.05, [-25.0, -25.0], 1000, 1000).unwrap();

    // In process: the same frames into a memory.
    let mut reference = Memory::new(spec, MemoryConfig::default()).unwrap();
    let mut local_ms = Vec::new();
    let (mut mask_ms, mut boxes) = (Vec::new(), Vec::new());
    let mut masker = BoxMasker::new(BoxMaskConfig::default()).unwrap();
    for (f, frame_boxes) in &local {
        let t = Instant::now();
        reference.occupancy_mut().integrate(f).unwrap();
        local_ms.push(t.elapsed().as_secs_f64() * 1e3);
        if detections {
            let t = Instant::now();
            for b in frame_boxes {
                std::hint::black_box(masker.detection(f, *b, 0.9, "chair".into()));
            }
            mask_ms.push(t.elapsed().as_secs_f64() * 1e3);
            boxes.push(frame_boxes.len() as f64);
        }
    }

    // Over DDS: the node (publishing rarely, so that its spins are the frames' cost)
    // and a second participant as the robot.
    let mut config = NodeConfig {
        publish_period_s: 60.0,
        stale_after_s: 5.0,
        ..NodeConfig::default()
    };
    if detections {
        config.perception.detector = Some(DetectorChoice::Topic(DetectorConfig::default()));
    }
    let mut node = RosNode::new(config, spec, MemoryConfig::default()).unwrap();
    let (node_ms, publish_seconds) = publish_and_spin(&mut node, sent, &info, camera.height_m, hz);
    let drain = Instant::now() + Duration::from_secs(2);
    while Instant::now() < drain {
        node.spin_once().unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    let stats = node.stats();
    let events: Vec<String> = node
        .drain_events()
        .iter()
        .filter(|e| !e.to_string().contains("no messages"))
        .map(ToString::to_string)
        .take(5)
        .collect();
    let node_median = median(node_ms);
    let local_median = median(local_ms);
    println!(
        "{}",
        serde_json::json!({
            "frames_sent": frames,
            "size": size,
            "hz": hz,
            "integrated": stats.frames,
            "skipped": stats.skipped,
            "undecodable": stats.undecodable,
            "publish_seconds": publish_seconds,
            "node_ms_per_frame_median": node_median,
            "in_process_ms_per_frame_median": local_median,
            "dds_overhead_ms": node_median - local_median,
            "detections": stats.detections,
            "boxes_per_frame_median": median(boxes),
            "box_masks_ms_per_frame_median": median(mask_ms),
            "first_events": events,
        })
    );
}
