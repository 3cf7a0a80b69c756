//! The live node: colour, depth, camera info and TF from DDS topics into the memory
//! (maps, skeleton, memory graph), and the memory back out for `RViz` and Foxglove.
//!
//! Transport is `ros2-client` on `RustDDS`: no ROS installation, no C library. Sensor
//! streams are read best effort (a reliable reader does not match a best-effort
//! camera); `/tf_static` and `/ssmg/map` are reliable and transient local, so a late
//! joiner gets them. Frames are paired as a replay pairs them
//! ([`crate::pair::FramePairer`]): a depth image waits up to `topics.wait_s` for its
//! colour partner, camera info and transform, then is skipped and counted; a stream
//! that stops is reported once as [`NodeEvent::Stale`], never waited on. No message
//! stops the node: one that cannot be used, or a frame the map refuses (taken outside
//! its extent), is an event naming its topic and stamp.
//!
//! In map mode the node maps and publishes, and holds the robot still with zero
//! twists on `cmd_vel`; [`crate::driver::RosDriver`] puts it in drive mode, where a
//! navigator takes the frames and goals (see `docs/guide/ros2.md`).

use std::collections::VecDeque;
use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};
use serde::{Deserialize, Serialize};
use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::{GridSpec, RgbImage};

use crate::Ros2Error;
use crate::convert::{depth_of, rgb_of};
use crate::detections::DetectionReader;
pub use crate::goal::parse_goal;
use crate::msg::{
    CameraInfo, Detection2DArray, Image, MarkerArray, OccupancyGrid, Odometry, Path, RosMessage,
    StringMsg, TfMessage, Time, Twist,
};
pub use crate::pair::PosedFrame;
use crate::pair::{DepthInput, FramePairer, Paired, Skip};
pub use crate::perception::{
    DetectorChoice, ModelChoice, PerceptionConfig, ReasonerServer, VlmDetectorConfig, VlmModels,
};
use crate::publish::{graph_markers, occupancy_msg};
use crate::replay::MemoryFigures;

mod config;
mod drive;
mod input;
mod output;

pub use config::{MemoryFileConfig, NodeConfig, QosConfig, SensorReliability};

/// Something the node noticed that a user should hear about.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum NodeEvent {
    /// A message on a topic did not decode as its type.
    Undecodable {
        /// The topic.
        topic: String,
        /// Why.
        why: String,
    },
    /// A depth image was not integrated.
    Skipped {
        /// The depth topic.
        topic: String,
        /// Its stamp and why.
        skip: Skip,
    },
    /// A message that decodes but cannot be used (a camera info that is not a pinhole
    /// camera, a colour image of an encoding ssmg does not read).
    Refused {
        /// The topic.
        topic: String,
        /// Its stamp, seconds.
        stamp_s: f64,
        /// Why.
        why: String,
    },
    /// A stream has been silent for longer than `stale_after_s` (reported once per
    /// silence); the robot is held still.
    Stale {
        /// The topic.
        topic: String,
    },
    /// A transform that is not rigid was dropped.
    BadTransform {
        /// Why.
        why: String,
    },
    /// A goal message that is not a goal.
    BadGoal {
        /// Why.
        why: String,
    },
}

impl fmt::Display for NodeEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Undecodable { topic, why } => write!(f, "{topic}: cannot decode: {why}"),
            Self::Skipped { topic, skip } => write!(f, "{topic}: {skip}"),
            Self::Refused {
                topic,
                stamp_s,
                why,
            } => write!(f, "{topic}: the message at {stamp_s:.3} s refused: {why}"),
            Self::Stale { topic } => write!(f, "{topic}: no messages, holding still"),
            Self::BadTransform { why } => write!(f, "transform dropped: {why}"),
            Self::BadGoal { why } => write!(f, "goal refused: {why}"),
        }
    }
}

/// What a run of the node did: the replay's figures plus the commands sent.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct NodeStats {
    /// Frames integrated.
    pub frames: u64,
    /// Depth images not integrated.
    pub skipped: u64,
    /// Messages that did not decode.
    pub undecodable: u64,
    /// What the memory holds (flat in JSON, as for replay).
    #[serde(flatten)]
    pub memory: MemoryFigures,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Twists published on `cmd_vel`.
    pub commands: u64,
    /// Events not kept, past [`MAX_EVENTS`] between two drains.
    pub events_dropped: u64,
    /// What came of the detector's arrays (all zero without a detector).
    pub detections: DetectionStats,
    /// Frames that came while a navigator's step was out (all zero in map mode).
    pub late_frames: LateFrameStats,
    /// Boxes a model server's detector gave that were refused (each an event; 0
    /// without one).
    pub model_boxes_refused: u64,
}

/// Frames that came while a navigator's step was out (a model thinking): integrated
/// when it was back, or dropped (only the newest few are kept; the robot was held
/// still).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LateFrameStats {
    /// Integrated after the step.
    pub integrated: u64,
    /// Not integrated: older than the kept ones.
    pub dropped: u64,
}

/// What the node did with the detector's arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DetectionStats {
    /// Arrays read.
    pub arrays: u64,
    /// Detections kept.
    pub boxes: u64,
    /// Detections refused (each an event with its reason).
    pub refused: u64,
    /// Detections below `min_score`.
    pub below_score: u64,
    /// Frames whose array had not arrived within `wait_s`: integrated without objects.
    pub frames_without: u64,
    /// Arrays no frame took (their stamp matched no depth image; each an event).
    pub unmatched: u64,
}

fn dds(e: impl fmt::Display) -> Ros2Error {
    Ros2Error::Dds(e.to_string())
}

/// The `pkg`, `Type` of a ROS name `pkg/msg/Type`.
fn type_name<M: RosMessage>() -> MessageTypeName {
    let mut parts = M::NAME.split('/');
    let pkg = parts.next().unwrap_or_default();
    let ty = parts.nth(1).unwrap_or_default();
    MessageTypeName::new(pkg, ty)
}

fn topic_name(topic: &str) -> Result<Name, Ros2Error> {
    Name::parse(topic).map_err(|e| Ros2Error::Config(format!("topic {topic:?}: {e}")))
}

const fn sensor_qos(q: QosConfig) -> QosProfile {
    let p = QosProfile::subscription_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: q.sensor_depth,
        });
    match q.sensors {
        SensorReliability::BestEffort => p.reliability_best_effort(),
        SensorReliability::Reliable => p.reliability_reliable(WhenFull::DEFAULT),
    }
}

const fn latched_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

const fn reliable_qos(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// The wall clock as a ROS stamp.
fn now_stamp() -> Time {
    Time::from_seconds(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
    )
}

/// Map, graph and status of `memory` out, stamped now, in `frame`.
fn send_memory(
    (map_pub, graph_pub, status_pub): (
        &Publisher<OccupancyGrid>,
        &Publisher<MarkerArray>,
        &Publisher<StringMsg>,
    ),
    memory: &Memory,
    frame: &str,
    status: &serde_json::Value,
) -> Result<(), Ros2Error> {
    let stamp = now_stamp();
    map_pub
        .publish(occupancy_msg(memory, frame, &stamp))
        .map_err(dds)?;
    graph_pub
        .publish(graph_markers(memory, frame, &stamp))
        .map_err(dds)?;
    status_pub
        .publish(StringMsg {
            data: status.to_string(),
        })
        .map_err(dds)?;
    Ok(())
}

/// Per stream: when it last spoke, and whether its silence was reported.
#[derive(Debug, Default)]
struct Liveness {
    last: Option<Instant>,
    reported: bool,
}

impl Liveness {
    /// The stream spoke at `now`: a later silence is reported afresh.
    const fn heard(&mut self, now: Instant) {
        self.last = Some(now);
        self.reported = false;
    }
}

/// Every message waiting on `sub`, in order; one that does not decode is its reason.
fn take_all<M: serde::de::DeserializeOwned + 'static>(
    sub: &Subscription<M>,
) -> Vec<Result<M, String>> {
    let mut out = Vec::new();
    loop {
        match sub.take() {
            Ok(Some((m, _))) => out.push(Ok(m)),
            Ok(None) => return out,
            Err(e) => out.push(Err(e.to_string())),
        }
    }
}

/// The node. Build it with [`RosNode::new`], then call [`RosNode::spin_once`] in a
/// loop (or [`RosNode::run`]).
pub struct RosNode {
    config: NodeConfig,
    // The context owns the DDS participant; it must outlive the node's endpoints.
    _context: Context,
    _node: Node,
    color: Subscription<Image>,
    depth: Subscription<Image>,
    info: Subscription<CameraInfo>,
    tf: Subscription<TfMessage>,
    tf_static: Subscription<TfMessage>,
    odometry: Option<Subscription<Odometry>>,
    detections: Option<(Subscription<Detection2DArray>, DetectionReader)>,
    map_pub: Publisher<OccupancyGrid>,
    graph_pub: Publisher<MarkerArray>,
    value_pub: Publisher<OccupancyGrid>,
    plan_pub: Publisher<Path>,
    status_pub: Publisher<StringMsg>,
    cmd_pub: Publisher<Twist>,
    goal_sub: Subscription<StringMsg>,
    goal_image_sub: Subscription<Image>,
    goal_image: Option<RgbImage>,
    pairer: FramePairer,
    paired: Vec<Paired>,
    /// Whether posed frames go into this node's memory (mapping) or to a driver.
    mode: Mode,
    /// Posed frames for a driver, oldest first (at most [`READY_FRAMES`]).
    ready: VecDeque<PosedFrame>,
    live: [Liveness; 3],
    memory: Memory,
    /// Whether the memory is still the empty one the node began with: the first
    /// frame's remakes it around its camera, so that the extent is around it.
    memory_untouched: bool,
    stats: NodeStats,
    events: Vec<NodeEvent>,
    last_publish: Option<Instant>,
    since_refresh: u32,
    started: Instant,
}

/// The pairer of a node with `config`: its topics, and its detections when it reads
/// them; `keep_colour` for a driver's navigator.
fn pairer_for(config: &NodeConfig, keep_colour: bool) -> FramePairer {
    let pairer = FramePairer::new(config.topics.clone(), keep_colour);
    match config.perception.detector_topic() {
        Some(d) => pairer.with_detections(d.wait_s),
        None => pairer,
    }
}

/// Events kept between two drains; more are counted in [`NodeStats::events_dropped`].
pub const MAX_EVENTS: usize = 1000;

/// Posed frames kept for a driver that has not taken them (the newest are kept).
const READY_FRAMES: usize = 4;

/// Where posed frames go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// Into the node's memory; map, graph, status and a zero twist go out on a timer.
    Map,
    /// To a driver ([`RosNode::take_latest`]); the driver's owner publishes.
    Drive,
}

impl RosNode {
    /// Joins the DDS domain, creates the subscriptions and publishers, and starts an
    /// empty memory on `spec` (the grid grows as frames need).
    pub fn new(
        config: NodeConfig,
        spec: GridSpec,
        memory_config: MemoryConfig,
    ) -> Result<Self, Ros2Error> {
        config.validate()?;
        let mut memory_config = config.depth.apply(memory_config);
        memory_config.occupancy.max_extent_m = config.max_extent_m;
        let memory = Memory::new(spec, memory_config)?;
        let context = Context::with_options(ContextOptions::new().domain_id(config.domain_id))
            .map_err(dds)?;
        let mut node = context
            .new_node(NodeName::new("/", "ssmg").map_err(dds)?, NodeOptions::new())
            .map_err(dds)?;
        let t = &config.topics;
        macro_rules! sub {
            ($ty:ty, $name:expr, $qos:expr) => {{
                let topic = node
                    .create_topic(&topic_name($name)?, type_name::<$ty>(), &$qos)
                    .map_err(dds)?;
                node.create_subscription::<$ty>(&topic, None).map_err(dds)?
            }};
        }
        macro_rules! publisher {
            ($ty:ty, $name:expr, $qos:expr) => {{
                let topic = node
                    .create_topic(&topic_name($name)?, type_name::<$ty>(), &$qos)
                    .map_err(dds)?;
                node.create_publisher::<$ty>(&topic, None).map_err(dds)?
            }};
        }
        let color = sub!(Image, &t.color, sensor_qos(config.qos));
        let depth = sub!(Image, &t.depth, sensor_qos(config.qos));
        let info = sub!(CameraInfo, &t.camera_info, sensor_qos(config.qos));
        let tf = sub!(TfMessage, &t.tf, sensor_qos(config.qos));
        let tf_static = sub!(
            TfMessage,
            &t.tf_static,
            QosProfile::subscription_default()
                .reliability_reliable(WhenFull::DEFAULT)
                .durability(Durability::TransientLocal)
                .history(History::KeepLast { depth: 100 })
        );
        let odometry = if t.odometry.is_empty() {
            None
        } else {
            Some(sub!(Odometry, &t.odometry, sensor_qos(config.qos)))
        };
        // Best effort takes a reliable writer's samples too; a detector node's default
        // is reliable.
        let detections = match config.perception.detector_topic() {
            None => None,
            Some(d) => Some((
                sub!(Detection2DArray, &d.topic, sensor_qos(config.qos)),
                DetectionReader::of(d)?,
            )),
        };
        let map_pub = publisher!(OccupancyGrid, &config.map_topic, latched_qos());
        let graph_pub = publisher!(MarkerArray, &config.graph_topic, reliable_qos(1));
        let value_pub = publisher!(OccupancyGrid, &config.value_topic, reliable_qos(1));
        let plan_pub = publisher!(Path, &config.plan_topic, reliable_qos(1));
        let status_pub = publisher!(StringMsg, &config.status_topic, reliable_qos(10));
        let cmd_pub = publisher!(Twist, &config.cmd_vel, reliable_qos(1));
        let goal_sub = sub!(StringMsg, &config.goal_topic, reliable_qos(10));
        let goal_image_sub = sub!(Image, &config.goal_image_topic, reliable_qos(1));
        let pairer = pairer_for(&config, false);
        Ok(Self {
            config,
            _context: context,
            _node: node,
            color,
            depth,
            info,
            tf,
            tf_static,
            odometry,
            detections,
            map_pub,
            graph_pub,
            value_pub,
            plan_pub,
            status_pub,
            cmd_pub,
            goal_sub,
            goal_image_sub,
            goal_image: None,
            pairer,
            paired: Vec::new(),
            mode: Mode::Map,
            ready: VecDeque::new(),
            live: Default::default(),
            memory,
            memory_untouched: true,
            stats: NodeStats::default(),
            events: Vec::new(),
            last_publish: None,
            since_refresh: 0,
            started: Instant::now(),
        })
    }

    /// The memory built so far.
    pub const fn memory(&self) -> &Memory {
        &self.memory
    }

    /// Frames integrated so far (cheap; [`Self::stats`] counts the map's cells too).
    pub const fn frames(&self) -> u64 {
        self.stats.frames
    }

    /// The figures so far.
    pub fn stats(&self) -> NodeStats {
        let mut s = self.stats;
        s.seconds = self.started.elapsed().as_secs_f64();
        s.memory = MemoryFigures::of(&self.memory);
        s
    }

    /// Keeps an event for [`Self::drain_events`], at most [`MAX_EVENTS`] between two
    /// drains (a flood of bad messages is counted, not kept).
    fn event(&mut self, e: NodeEvent) {
        if self.events.len() < MAX_EVENTS {
            self.events.push(e);
        } else {
            self.stats.events_dropped += 1;
        }
    }

    /// The events since the last call.
    pub fn drain_events(&mut self) -> Vec<NodeEvent> {
        std::mem::take(&mut self.events)
    }

    /// Takes every message that has arrived, integrates the frames that can be posed,
    /// and publishes map, graph, status and a zero twist when due. Returns the number
    /// of messages taken. Bad messages and frames the map refuses become events, never
    /// errors; an error is a failure of the transport itself.
    pub fn spin_once(&mut self) -> Result<usize, Ros2Error> {
        let now = Instant::now();
        let clock_s = now.duration_since(self.started).as_secs_f64();
        let topics = self.config.topics.clone();
        let mut taken = self.take_transforms(&topics);
        let infos = take_all(&self.info);
        taken += infos.len();
        for m in infos {
            self.live[2].heard(now);
            match m {
                Ok(info) => {
                    if let Err(why) = self.pairer.camera_info(&info) {
                        self.refused(&topics.camera_info, &info.header.stamp, why);
                    }
                }
                Err(why) => self.undecodable(&topics.camera_info, why),
            }
        }
        let colors = take_all(&self.color);
        taken += colors.len();
        for m in colors {
            self.live[0].heard(now);
            match m.map(|img| (rgb_of(&img), img.header.stamp)) {
                Ok((Ok(rgb), stamp)) => self.pairer.colour(&stamp, Some(rgb)),
                // Read but unusable: an event, not counted as undecodable.
                Ok((Err(why), stamp)) => self.refused(&topics.color, &stamp, why),
                Err(why) => self.undecodable(&topics.color, why),
            }
        }
        taken += self.take_detections();
        let depths = take_all(&self.depth);
        taken += depths.len();
        for m in depths {
            self.live[1].heard(now);
            match m {
                Ok(img) => {
                    let input = DepthInput {
                        image: depth_of(&img),
                        header: img.header,
                    };
                    if let Some(skip) = self.pairer.depth(input, clock_s) {
                        self.skipped(skip);
                    }
                }
                Err(why) => self.undecodable(&topics.depth, why),
            }
        }
        self.integrate_paired(clock_s);
        self.check_stale(now);
        let due = self
            .last_publish
            .is_none_or(|t| now.duration_since(t).as_secs_f64() >= self.config.publish_period_s);
        if due && self.mode == Mode::Map {
            self.publish(now)?;
        }
        Ok(taken)
    }

    /// Spins until `stop` is set or `max` has passed, then integrates what is left,
    /// publishes once more and sends a zero twist. Sleeps briefly when nothing came.
    pub fn run(
        &mut self,
        max: Option<Duration>,
        stop: &AtomicBool,
        mut on_event: impl FnMut(&NodeEvent),
    ) -> Result<NodeStats, Ros2Error> {
        let start = Instant::now();
        while !stop.load(Ordering::Relaxed) && max.is_none_or(|m| start.elapsed() < m) {
            if self.spin_once()? == 0 {
                std::thread::sleep(Duration::from_millis(2));
            }
            for e in self.drain_events() {
                on_event(&e);
            }
        }
        self.spin_once()?;
        self.publish(Instant::now())?;
        Ok(self.stats())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pair::SkipReason;
    use crate::replay::Topics;

    #[test]
    fn a_config_out_of_range_is_named() {
        assert!(NodeConfig::default().validate().is_ok());
        let bad = [
            (
                NodeConfig {
                    domain_id: 233,
                    ..NodeConfig::default()
                },
                "domain_id",
            ),
            (
                NodeConfig {
                    publish_period_s: 0.0,
                    ..NodeConfig::default()
                },
                "publish_period_s",
            ),
            (
                NodeConfig {
                    stale_after_s: f64::INFINITY,
                    ..NodeConfig::default()
                },
                "stale_after_s",
            ),
            (
                NodeConfig {
                    qos: QosConfig {
                        sensor_depth: 0,
                        ..QosConfig::default()
                    },
                    ..NodeConfig::default()
                },
                "sensor_depth",
            ),
            (
                NodeConfig {
                    perception: PerceptionConfig {
                        reasoner: Some(ReasonerServer {
                            base_url: "http://127.0.0.1:1/v1".into(),
                            model: String::new(),
                            api_key_env: None,
                            timeout_s: 5,
                        }),
                        ..PerceptionConfig::default()
                    },
                    ..NodeConfig::default()
                },
                "base_url and model",
            ),
            (
                NodeConfig {
                    perception: PerceptionConfig {
                        detector: Some(DetectorChoice::Topic(crate::detections::DetectorConfig {
                            topic: "/camera/color/image_raw".into(),
                            ..crate::detections::DetectorConfig::default()
                        })),
                        ..PerceptionConfig::default()
                    },
                    ..NodeConfig::default()
                },
                "perception.detector.topic",
            ),
        ];
        for (c, field) in bad {
            let e = c.validate().err().map(|e| e.to_string());
            assert!(e.as_deref().is_some_and(|e| e.contains(field)), "{e:?}");
        }
    }

    #[test]
    fn regression_topics_and_frames_that_are_not_ros_names_or_collide_are_refused() {
        let color = Topics::default().color;
        let cases = [
            // Twists would have gone out on the camera's topic.
            (
                NodeConfig {
                    cmd_vel: color.clone(),
                    ..NodeConfig::default()
                },
                "cmd_vel and color",
            ),
            (
                NodeConfig {
                    status_topic: "/ssmg/map".into(),
                    ..NodeConfig::default()
                },
                "status_topic and map_topic",
            ),
            (
                NodeConfig {
                    goal_topic: format!("/{}", "g".repeat(900_000)),
                    ..NodeConfig::default()
                },
                "goal_topic",
            ),
            (
                NodeConfig {
                    topics: Topics {
                        base_frame: String::new(),
                        ..Topics::default()
                    },
                    ..NodeConfig::default()
                },
                "base_frame",
            ),
            (
                NodeConfig {
                    topics: Topics {
                        tf: String::new(),
                        ..Topics::default()
                    },
                    ..NodeConfig::default()
                },
                "tf \"\" is not a ROS 2 topic name",
            ),
            (
                NodeConfig {
                    max_extent_m: 1e308,
                    ..NodeConfig::default()
                },
                "max_extent_m",
            ),
        ];
        for (c, want) in cases {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
            assert!(e.len() < 300, "{e}");
        }
    }

    #[test]
    fn events_read_as_sentences() {
        let e = NodeEvent::Stale {
            topic: "/camera/depth/image_raw".into(),
        };
        assert_eq!(
            e.to_string(),
            "/camera/depth/image_raw: no messages, holding still"
        );
        let e = NodeEvent::Skipped {
            topic: "/camera/depth/image_raw".into(),
            skip: Skip {
                stamp: Time {
                    sec: 12,
                    nanosec: 5_000_000,
                },
                reason: SkipReason::NoCameraInfo,
            },
        };
        assert_eq!(
            e.to_string(),
            "/camera/depth/image_raw: depth image at 12.005 s skipped: no camera info"
        );
    }

    #[test]
    fn type_names_split_the_ros_name() {
        let t = type_name::<Image>();
        assert!(format!("{t:?}").contains("sensor_msgs"));
        assert!(format!("{t:?}").contains("Image"));
    }
}
