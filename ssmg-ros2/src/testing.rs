//! A simulated robot behind ROS 2 topics, for closed-loop tests (feature `testing`).
//!
//! [`SimRobot`] puts the gridworld's `SimBase` on DDS as a camera driver and a base
//! controller would: it publishes a frame (colour `rgb8`, depth `32FC1`, camera info,
//! `odom -> base_link` on `/tf`, the optical frame on `/tf_static`) at start and after
//! each twist it receives on `/cmd_vel`, which it applies for one control period.
//! Stepping on messages, not on a clock, makes a closed loop reproducible: the same
//! navigator and seed take the same path as in process.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};
use ssmg_policy::{Command, Driver, Velocity};
use ssmg_sim::sim::{Camera, SimBase};

use crate::Ros2Error;
use crate::convert::{base_from_optical, camera_info_of, depth_msg, rgb_msg, tf_message};
use crate::msg::{
    BoundingBox2D, CameraInfo, Detection2D, Detection2DArray, Header, Image, ObjectHypothesis,
    ObjectHypothesisWithPose, Point2D, PoseWithCovariance, RosMessage, TfMessage, Time, Twist,
    VisionPose2D,
};
use ssmg_map::{Detection, Detector};

const OPTICAL: &str = "camera_color_optical_frame";

fn dds(e: impl std::fmt::Display) -> Ros2Error {
    Ros2Error::Dds(e.to_string())
}

/// The simulated robot. Build it, then [`SimRobot::run`] it on its own thread.
pub struct SimRobot {
    base: Arc<Mutex<SimBase>>,
    camera: Camera,
    // Owns the participant; it must outlive the endpoints.
    _context: Context,
    node: ros2_client::Node,
    tf_static: Publisher<TfMessage>,
    tf: Publisher<TfMessage>,
    info: Publisher<CameraInfo>,
    color: Publisher<Image>,
    depth: Publisher<Image>,
    cmd: Subscription<Twist>,
    frames: u64,
    detections: Option<(Box<dyn Detector + Send>, Publisher<Detection2DArray>)>,
}

fn topic<M: RosMessage>(
    node: &mut ros2_client::Node,
    name: &str,
    qos: &QosProfile,
) -> Result<ros2_client::dds::rustdds::Topic, Ros2Error> {
    let mut parts = M::NAME.split('/');
    let pkg = parts.next().unwrap_or_default();
    let ty = parts.nth(1).unwrap_or_default();
    let name = Name::parse(name).map_err(dds)?;
    node.create_topic(&name, MessageTypeName::new(pkg, ty), qos)
        .map_err(dds)
}

fn publisher<M: RosMessage>(
    node: &mut ros2_client::Node,
    name: &str,
    qos: &QosProfile,
) -> Result<Publisher<M>, Ros2Error> {
    let t = topic::<M>(node, name, qos)?;
    node.create_publisher::<M>(&t, None).map_err(dds)
}

/// Detections as a box detector publishes them: the best hypothesis (category,
/// score) and the box's centre and size in pixels, no masks.
pub fn detection_array(found: &[Detection], header: Header) -> Detection2DArray {
    let detections = found
        .iter()
        .map(|d| {
            let b = d.bbox;
            Detection2D {
                header: header.clone(),
                results: vec![ObjectHypothesisWithPose {
                    hypothesis: ObjectHypothesis {
                        class_id: d.category.clone(),
                        score: f64::from(d.score),
                    },
                    pose: PoseWithCovariance::default(),
                }],
                bbox: BoundingBox2D {
                    center: VisionPose2D {
                        position: Point2D {
                            x: (b.u_min + b.u_max) as f64 / 2.0,
                            y: (b.v_min + b.v_max) as f64 / 2.0,
                        },
                        theta: 0.0,
                    },
                    size_x: (b.u_max - b.u_min) as f64,
                    size_y: (b.v_max - b.v_min) as f64,
                },
                id: String::new(),
            }
        })
        .collect();
    Detection2DArray { header, detections }
}

/// The robot's writers: reliable, so that a lock-stepped loop loses nothing on
/// loopback (a best-effort reader matches them).
fn reliable() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// Frame `n`'s stamp: one control period (0.25 s) per twist.
fn stamp(n: u64) -> Time {
    Time::from_seconds(1_700_000_000.0 + n as f64 * 0.25)
}

impl SimRobot {
    /// Joins DDS domain `domain_id` with the robot's publishers and its `/cmd_vel`
    /// subscription.
    pub fn new(
        base: Arc<Mutex<SimBase>>,
        camera: Camera,
        domain_id: u16,
    ) -> Result<Self, Ros2Error> {
        let context =
            Context::with_options(ros2_client::ContextOptions::new().domain_id(domain_id))
                .map_err(dds)?;
        let mut node = context
            .new_node(
                NodeName::new("/", "sim_robot").map_err(dds)?,
                NodeOptions::new(),
            )
            .map_err(dds)?;
        let reliable = reliable();
        let latched = QosProfile::publisher_default()
            .reliability_reliable(WhenFull::DEFAULT)
            .durability(Durability::TransientLocal)
            .history(History::KeepLast { depth: 1 });
        let tf_static = publisher(&mut node, "/tf_static", &latched)?;
        let tf = publisher(&mut node, "/tf", &reliable)?;
        let info = publisher(&mut node, "/camera/color/camera_info", &reliable)?;
        let color = publisher(&mut node, "/camera/color/image_raw", &reliable)?;
        let depth = publisher(&mut node, "/camera/depth/image_raw", &reliable)?;
        let t = topic::<Twist>(&mut node, "/cmd_vel", &reliable)?;
        let cmd = node.create_subscription::<Twist>(&t, None).map_err(dds)?;
        Ok(Self {
            base,
            camera,
            _context: context,
            node,
            tf_static,
            tf,
            info,
            color,
            depth,
            cmd,
            frames: 0,
            detections: None,
        })
    }

    /// Publishes `detector`'s boxes on `/detections` for each frame, as a robot's
    /// detector node would: a `vision_msgs/Detection2DArray` stamped as the frame, the
    /// category as the class id, no masks.
    pub fn with_detector(mut self, detector: Box<dyn Detector + Send>) -> Result<Self, Ros2Error> {
        let publisher = publisher(&mut self.node, "/detections", &reliable())?;
        self.detections = Some((detector, publisher));
        Ok(self)
    }

    /// Renders the base's view and publishes it with its pose.
    fn publish_frame(&mut self) -> Result<(), Ros2Error> {
        let obs = self
            .base
            .lock()
            .map_err(|_| Ros2Error::Dds("the base's lock is poisoned".into()))?
            .observe()
            .map_err(dds)?;
        let at = stamp(self.frames);
        let p = obs.base_in_world;
        let odom_from_base = nalgebra::Isometry3::new(
            nalgebra::Vector3::new(p.x_m, p.y_m, 0.0),
            nalgebra::Vector3::z() * p.yaw_rad,
        );
        let o = &obs.observation;
        let header = |frame: &str| Header {
            stamp: at.clone(),
            frame_id: frame.into(),
        };
        if let Some((detector, publisher)) = &mut self.detections {
            let found = detector.detect(o).map_err(dds)?;
            publisher
                .publish(detection_array(&found, header(OPTICAL)))
                .map_err(dds)?;
        }
        let info = camera_info_of(&self.camera.intrinsics, header(OPTICAL));
        self.info.publish(info).map_err(dds)?;
        self.tf
            .publish(tf_message(header("odom"), "base_link", &odom_from_base))
            .map_err(dds)?;
        self.color
            .publish(rgb_msg(&o.rgb, header(OPTICAL)))
            .map_err(dds)?;
        self.depth
            .publish(depth_msg(o.frame.depth(), header(OPTICAL)))
            .map_err(dds)
    }

    /// Waits for a reader of its depth images, publishes the static transform and the
    /// first frame, then applies each twist and publishes the frame after it, until
    /// `stop` is set.
    pub fn run(mut self, stop: &AtomicBool) -> Result<(), Ros2Error> {
        while self.node.subscription_count("/camera/depth/image_raw") == 0 {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let base_from_optical = base_from_optical(self.camera.height_m);
        self.tf_static
            .publish(tf_message(
                Header {
                    stamp: stamp(0),
                    frame_id: "base_link".into(),
                },
                OPTICAL,
                &base_from_optical,
            ))
            .map_err(dds)?;
        self.publish_frame()?;
        while !stop.load(Ordering::Relaxed) {
            match self.cmd.take() {
                Ok(Some((t, _))) => {
                    let v = Velocity {
                        v_mps: t.linear.x,
                        w_radps: t.angular.z,
                    };
                    self.base
                        .lock()
                        .map_err(|_| Ros2Error::Dds("the base's lock is poisoned".into()))?
                        .act(&Command::Velocity(v))
                        .map_err(dds)?;
                    self.frames += 1;
                    self.publish_frame()?;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(1)),
                Err(e) => return Err(dds(e)),
            }
        }
        Ok(())
    }
}
