//! Building a memory from a rosbag2 bag: the bag's RGB-D frames and transforms go
//! through the occupancy grid, the skeleton and the memory graph, as on the robot, with
//! no commands.
//!
//! A bag is a rosbag2 folder (its `metadata.yaml` names the `.mcap` files) or one
//! `.mcap` file: profile `ros2`, schemas `ros2msg`, messages `cdr`, chunks compressed
//! or not. It is read once, as a stream ([`crate::bag`]), in bounded memory whatever
//! its size: one thread reads, decompresses and decodes, another pairs and integrates
//! ([`crate::pair::FramePairer`], as the live node does). A depth image is paired with
//! the colour image nearest its stamp (within `sync_tolerance_s`), the camera info in
//! force at its stamp and the transform chain from the fixed frame to its frame at its
//! stamp, once nothing later in the bag could change them or it has waited `wait_s` of
//! the bag's log time; a frame that cannot be paired, or that the map refuses, is
//! skipped and counted by its reason. The map is made around the first frame's camera.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;
use std::sync::mpsc;
use std::time::Instant;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::GridSpec;

use crate::Ros2Error;
pub use crate::bag::bag_files;
use crate::bag::{BagLimits, BagMessage, read_messages};
use crate::convert::{check_rgb, depth_of};
use crate::msg::{self, CameraInfo, Image, ImageHead, Odometry, RosMessage, TfMessage};
use crate::pair::{DepthInput, FramePairer, Paired, SkipReason, memory_around};

/// Topics, frames and tolerances; the defaults follow common `TurtleBot` / Nav2 and
/// `RealSense` names (depth registered to colour, so one camera info serves both).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Topics {
    /// Colour images.
    pub color: String,
    /// Depth images, registered to the colour camera.
    pub depth: String,
    /// The colour camera's info.
    pub camera_info: String,
    /// Timed transforms.
    pub tf: String,
    /// Static transforms.
    pub tf_static: String,
    /// Odometry (`nav_msgs/Odometry`) as a pose source: each message is the transform
    /// from its frame to its child frame (the base), chained with the static camera
    /// transform. Empty: poses come from TF alone.
    pub odometry: String,
    /// The frame the map is built in.
    pub fixed_frame: String,
    /// The robot's base frame.
    pub base_frame: String,
    /// Colour and depth this close in time make a frame, seconds.
    pub sync_tolerance_s: f64,
    /// A timed transform this close to an image's stamp poses it, seconds.
    pub tf_tolerance_s: f64,
    /// A depth image waits this long for its colour partner, camera info and pose
    /// to settle (on the stream's clock: a bag's log time, the node's own), then is
    /// paired with what there is or skipped, seconds.
    pub wait_s: f64,
    /// Transforms that never change, given here rather than on `tf_static` (a camera
    /// mount on a robot without a URDF publisher, a bag recorded without
    /// `/tf_static`). Ones that arrive on `tf_static` for the same child replace them.
    pub static_transforms: Vec<StaticTransform>,
}

/// A fixed transform: `parent` from `child`, as `tf2_ros static_transform_publisher`
/// takes it (`--frame-id parent --child-frame-id child`).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StaticTransform {
    /// The parent frame (for a camera mount, the base or a link of it).
    pub parent: String,
    /// The child frame (the camera's optical frame, as its images' headers name it).
    pub child: String,
    /// The child's origin in the parent, metres.
    pub translation_m: [f64; 3],
    /// The child's rotation in the parent, a unit quaternion `[x, y, z, w]` (an optical
    /// frame on a base looking ahead: `[-0.5, 0.5, -0.5, 0.5]`).
    pub rotation_xyzw: [f64; 4],
}

impl StaticTransform {
    /// The transform as a message, stamped at zero (static transforms hold always).
    #[must_use]
    pub fn message(&self) -> crate::msg::TransformStamped {
        let [x, y, z] = self.translation_m;
        let [qx, qy, qz, qw] = self.rotation_xyzw;
        crate::msg::TransformStamped {
            header: crate::msg::Header {
                stamp: crate::msg::Time::default(),
                frame_id: self.parent.clone(),
            },
            child_frame_id: self.child.clone(),
            transform: crate::msg::Transform {
                translation: crate::msg::Vector3 { x, y, z },
                rotation: crate::msg::Quaternion {
                    x: qx,
                    y: qy,
                    z: qz,
                    w: qw,
                },
            },
        }
    }

    fn validate(&self, i: usize) -> Result<(), Ros2Error> {
        let key = format!("static_transforms[{i}]");
        crate::names::check_frame(&format!("{key}.parent"), &self.parent)?;
        crate::names::check_frame(&format!("{key}.child"), &self.child)?;
        if self.parent.trim_start_matches('/') == self.child.trim_start_matches('/') {
            return Err(Ros2Error::Config(format!(
                "{key}: parent and child are both {:?}",
                self.parent
            )));
        }
        if let Some(v) = self
            .translation_m
            .iter()
            .find(|v| !(v.is_finite() && v.abs() <= 1e3))
        {
            return Err(Ros2Error::Config(format!(
                "{key}.translation_m: {v:?} is not a finite distance within 1 km"
            )));
        }
        let q = self.rotation_xyzw;
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm.is_finite() && (norm - 1.0).abs() <= 1e-3) {
            return Err(Ros2Error::Config(format!(
                "{key}.rotation_xyzw: {q:?} is not a unit quaternion (norm {norm:.4})"
            )));
        }
        Ok(())
    }
}

/// The range in which a depth sensor's readings are trusted: a reading nearer is too
/// close, one farther frees its ray up to `max_m` and marks nothing
/// ([`ssmg_map::DepthReading`]). A `RealSense` D435 is unreliable past about 4 m, a
/// Kinect v1 past about 4.5 m.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthRange {
    /// Nearest trusted reading, metres.
    pub min_m: f32,
    /// Farthest trusted reading, metres.
    pub max_m: f32,
    /// Integrate every n-th pixel of each row and column (1 to 16). Absent or `null`:
    /// chosen from the first frame's camera, the largest stride whose neighbouring rays
    /// are at most half a map cell apart at `max_m`
    /// ([`ssmg_map::OccupancyConfig::half_cell_pixel_stride`]): 1 for most cameras, 2
    /// for a Kinect at 640 x 480.
    pub pixel_stride: Option<usize>,
}

impl Default for DepthRange {
    /// The method's: 0.5 to 5 m.
    fn default() -> Self {
        Self {
            min_m: 0.5,
            max_m: 5.0,
            pixel_stride: None,
        }
    }
}

impl DepthRange {
    /// Checks `0 <= min_m < max_m <= 100` and a stride, if given, of 1 to 16.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        let ok = self.min_m.is_finite()
            && self.max_m.is_finite()
            && self.min_m >= 0.0
            && self.min_m < self.max_m
            && self.max_m <= 100.0;
        if !ok {
            return Err(Ros2Error::Config(format!(
                "depth: min_m {} and max_m {} must satisfy 0 <= min_m < max_m <= 100",
                self.min_m, self.max_m
            )));
        }
        match self.pixel_stride {
            Some(s) if !(1..=16).contains(&s) => Err(Ros2Error::Config(format!(
                "depth: pixel_stride {s} is not between 1 and 16"
            ))),
            _ => Ok(()),
        }
    }

    /// The pixel stride for frames of camera `k` on cells of `resolution_m`.
    pub fn pixel_stride_for(&self, k: &ssmg_map::PinholeIntrinsics, resolution_m: f64) -> usize {
        self.pixel_stride.unwrap_or_else(|| {
            ssmg_map::OccupancyConfig {
                max_depth_m: self.max_m,
                ..ssmg_map::OccupancyConfig::default()
            }
            .half_cell_pixel_stride(k, resolution_m)
        })
    }

    /// `config` with this range for its occupancy grid and object map.
    pub fn apply(&self, mut config: MemoryConfig) -> MemoryConfig {
        config.occupancy.min_depth_m = self.min_m;
        config.occupancy.max_depth_m = self.max_m;
        config.objects.min_depth_m = self.min_m;
        config.objects.max_depth_m = self.max_m;
        config
    }
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            color: "/camera/color/image_raw".into(),
            depth: "/camera/depth/image_raw".into(),
            camera_info: "/camera/color/camera_info".into(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
            odometry: String::new(),
            fixed_frame: "odom".into(),
            base_frame: "base_link".into(),
            sync_tolerance_s: 0.05,
            tf_tolerance_s: 0.1,
            wait_s: 1.0,
            static_transforms: Vec::new(),
        }
    }
}

impl Topics {
    /// Checks the tolerances.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        for (name, v) in [
            ("sync_tolerance_s", self.sync_tolerance_s),
            ("tf_tolerance_s", self.tf_tolerance_s),
            ("wait_s", self.wait_s),
        ] {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return Err(Ros2Error::Config(format!(
                    "{name} {v:?} is not between 0 and 10 s"
                )));
            }
        }
        for (what, topic) in self.inputs() {
            crate::names::check_topic(what, topic)?;
        }
        crate::names::check_frame("fixed_frame", &self.fixed_frame)?;
        crate::names::check_frame("base_frame", &self.base_frame)?;
        for (i, t) in self.static_transforms.iter().enumerate() {
            t.validate(i)?;
        }
        Ok(())
    }

    /// The topics read, each with its setting's name (`odometry` only when set).
    pub fn inputs(&self) -> Vec<(&'static str, &str)> {
        let mut v = vec![
            ("color", self.color.as_str()),
            ("depth", self.depth.as_str()),
            ("camera_info", self.camera_info.as_str()),
            ("tf", self.tf.as_str()),
            ("tf_static", self.tf_static.as_str()),
        ];
        if !self.odometry.is_empty() {
            v.push(("odometry", self.odometry.as_str()));
        }
        v
    }
}

/// What a replay reads and how: the streams, the sensor's range, the map's bounds.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// Topics, frames and tolerances.
    pub topics: Topics,
    /// The depth sensor's usable range.
    pub depth: DepthRange,
    /// The map grows only this far from the first frame's camera, metres (half a
    /// side; at most 400): memory stays bounded whatever poses the bag holds.
    #[serde(default = "default_max_extent_m")]
    pub max_extent_m: f64,
}

const fn default_max_extent_m() -> f64 {
    100.0
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            topics: Topics::default(),
            depth: DepthRange::default(),
            max_extent_m: default_max_extent_m(),
        }
    }
}

impl ReplayConfig {
    /// Checks every part.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        self.topics.validate()?;
        self.depth.validate()?;
        if !(self.max_extent_m.is_finite()
            && self.max_extent_m > 0.0
            && self.max_extent_m <= ssmg_map::MAX_EXTENT_M)
        {
            return Err(Ros2Error::Config(format!(
                "max_extent_m {:?} is not above 0 and at most {}",
                self.max_extent_m,
                ssmg_map::MAX_EXTENT_M
            )));
        }
        Ok(())
    }

    /// `config` with this sensor range and extent.
    pub fn apply(&self, config: MemoryConfig) -> MemoryConfig {
        let mut c = self.depth.apply(config);
        c.occupancy.max_extent_m = self.max_extent_m;
        c
    }
}

/// What a replay did.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ReplayStats {
    /// Frames integrated.
    pub frames: u64,
    /// Depth images not integrated.
    pub skipped: u64,
    /// The skipped depth images by reason ([`SkipReason::tag`]).
    pub skipped_by: BTreeMap<String, u64>,
    /// The first skip of each reason, as a sentence (stamp and why).
    pub first_skips: Vec<String>,
    /// Messages on the configured topics that did not decode as their type.
    pub undecodable: u64,
    /// Messages passed over for their size ([`BagLimits::max_message_bytes`]).
    pub oversized: u64,
    /// Messages that decode but cannot be used (a transform that is not rigid, a
    /// camera info whose intrinsics the map refuses): frames that needed them are
    /// skipped for want of a pose or a camera info.
    pub unusable: u64,
    /// The first unusable message of each topic, as a sentence (topic, stamp, why).
    pub first_unusable: Vec<String>,
    /// Chunks passed over as damaged, each with where and why.
    pub damaged_chunks: Vec<String>,
    /// Files whose reading ended before their footer, each with where and why.
    pub truncated: Vec<String>,
    /// What the memory holds (flat in JSON: `free_cells`, `skeleton_nodes`, `objects`).
    #[serde(flatten)]
    pub memory: MemoryFigures,
    /// Wall time of the replay, seconds.
    pub seconds: f64,
    /// The bag's span of log time, seconds (to the millisecond).
    pub bag_seconds: f64,
}

impl ReplayStats {
    fn unusable(&mut self, topic: &str, stamp: &crate::msg::Time, why: &dyn fmt::Display) {
        self.unusable += 1;
        let seen = self
            .first_unusable
            .iter()
            .any(|f| f.split_once(' ').is_some_and(|(t, _)| t == topic));
        if !seen && self.first_unusable.len() < 16 {
            self.first_unusable.push(format!(
                "{topic} at {}.{:03} s: {why}",
                stamp.sec,
                stamp.nanosec / 1_000_000
            ));
        }
    }

    fn skip(&mut self, skip: &crate::pair::Skip) {
        self.skipped += 1;
        let n = self
            .skipped_by
            .entry(skip.reason.tag().to_owned())
            .or_insert(0);
        if *n == 0 {
            self.first_skips.push(skip.to_string());
        }
        *n += 1;
    }
}

/// What a memory holds: the figures replay and the live node report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MemoryFigures {
    /// Free cells of the map.
    pub free_cells: u64,
    /// Skeleton nodes of the memory graph.
    pub skeleton_nodes: u64,
    /// Objects in the memory (none without a detector).
    pub objects: u64,
}

impl MemoryFigures {
    /// The figures of `memory` (counts the map's cells: not for every step).
    pub fn of(memory: &Memory) -> Self {
        let free = memory
            .occupancy()
            .state_grid()
            .data()
            .iter()
            .filter(|&&s| s == ssmg_map::CellState::Free)
            .count();
        Self {
            free_cells: free as u64,
            skeleton_nodes: memory.skeleton().map_or(0, |s| s.node_count() as u64),
            objects: memory.objects().len() as u64,
        }
    }
}

/// How far a replay has come: bytes of the bag read, of all, and frames integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Bytes read.
    pub bytes_done: u64,
    /// Bytes of all the bag's files.
    pub bytes_total: u64,
    /// Frames integrated so far.
    pub frames: u64,
}

/// Where the robot was: a frame's log time and the fixed frame's pose of the base (or
/// of the camera, for a bag without a chain to the base).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPose {
    /// The bag's log time of the frame, nanoseconds.
    pub log_time_ns: u64,
    /// The frame's stamp, nanoseconds.
    pub stamp_ns: i64,
    /// `fixed_from_base`, or `fixed_from_camera`.
    pub pose: Isometry3<f64>,
}

/// Most poses a replay keeps of the robot's way: past it, every other one is dropped.
pub const MAX_TRAJECTORY: usize = 100_000;

/// What a replay built.
#[derive(Debug, Clone)]
pub struct Replayed {
    /// The memory.
    pub memory: Memory,
    /// What happened.
    pub stats: ReplayStats,
    /// The robot's way, oldest first (at most [`MAX_TRAJECTORY`] poses, evenly thinned).
    pub trajectory: Vec<TrajectoryPose>,
    /// The bag's first and last log time, nanoseconds.
    pub log_span_ns: (u64, u64),
}

/// The schema a configured topic must have.
fn expect_schema(topic: &str, schema: &str, want: &str) -> Result<(), Ros2Error> {
    if schema == want {
        Ok(())
    } else {
        Err(Ros2Error::Unusable {
            topic: topic.to_owned(),
            why: format!("has schema {schema:?}, expected {want:?}"),
        })
    }
}

/// One message of a configured topic, decoded on the reading thread.
enum Input {
    Transforms(TfMessage, bool),
    Odometry(Box<Odometry>),
    CameraInfo(Box<CameraInfo>),
    /// A colour image's stamp, and whether it reads as colour.
    Colour(crate::msg::Time, bool),
    Depth(DepthInput),
    Undecodable,
}

/// A message and where the reading stands.
struct Read {
    input: Input,
    log_time_ns: u64,
    bytes_done: u64,
}

/// Messages decoded ahead of the pairing thread: enough to keep both threads busy,
/// few enough to bound memory (a 640 x 480 depth image is 1.2 MB).
const READ_AHEAD: usize = 8;

fn decode_input(r: &BagMessage<'_>, t: &Topics) -> Result<Input, Ros2Error> {
    let is_static = r.topic == t.tf_static;
    Ok(if r.topic == t.tf || is_static {
        expect_schema(r.topic, r.schema, TfMessage::NAME)?;
        msg::decode::<TfMessage>(r.data)
            .map_or(Input::Undecodable, |m| Input::Transforms(m, is_static))
    } else if !t.odometry.is_empty() && r.topic == t.odometry {
        expect_schema(r.topic, r.schema, Odometry::NAME)?;
        msg::decode::<Odometry>(r.data).map_or(Input::Undecodable, |m| Input::Odometry(Box::new(m)))
    } else if r.topic == t.camera_info {
        expect_schema(r.topic, r.schema, CameraInfo::NAME)?;
        msg::decode::<CameraInfo>(r.data)
            .map_or(Input::Undecodable, |m| Input::CameraInfo(Box::new(m)))
    } else if r.topic == t.color {
        expect_schema(r.topic, r.schema, Image::NAME)?;
        // The colour is only paired by stamp here: its pixels are checked, not copied.
        msg::decode::<ImageHead>(r.data).map_or(Input::Undecodable, |h| {
            Input::Colour(h.header.stamp.clone(), check_rgb(&h).is_ok())
        })
    } else {
        expect_schema(r.topic, r.schema, Image::NAME)?;
        msg::decode::<Image>(r.data).map_or(Input::Undecodable, |img| {
            Input::Depth(DepthInput {
                image: depth_of(&img),
                header: img.header,
            })
        })
    })
}

/// Builds a memory from a bag: `memory_config` with `config`'s depth range and extent,
/// on a grid of `grid_size_m` around the first frame's camera (it grows as frames need,
/// within the extent). `progress` is called as the bag is read.
pub fn replay(
    bag: &Path,
    config: &ReplayConfig,
    grid_size_m: f64,
    memory_config: MemoryConfig,
    mut progress: impl FnMut(Progress),
) -> Result<Replayed, Ros2Error> {
    config.validate()?;
    let memory_config = config.apply(memory_config);
    let started = Instant::now();
    let files = bag_files(bag)?;
    let bytes_total = files
        .iter()
        .map(|f| std::fs::metadata(f).map_or(0, |m| m.len()))
        .sum();
    let topics = &config.topics;
    let wanted = |topic: &str| {
        [
            &topics.color,
            &topics.depth,
            &topics.camera_info,
            &topics.tf,
            &topics.tf_static,
        ]
        .iter()
        .any(|t| t.as_str() == topic)
            || (!topics.odometry.is_empty() && topic == topics.odometry)
    };
    let (tx, rx) = mpsc::sync_channel::<Read>(READ_AHEAD);
    let limits = BagLimits::default();
    std::thread::scope(|scope| {
        let reader = scope.spawn(move || read_bag(&files, topics, &limits, wanted, &tx));
        let mut run = Run::new(config, grid_size_m, memory_config);
        let mut paired = Vec::new();
        let mut failed = None;
        for read in rx {
            if let Err(e) = run.take(read, &mut paired, &mut progress, bytes_total) {
                failed = Some(e);
                break;
            }
        }
        let report = reader.join().map_err(|_| Ros2Error::Bag {
            path: bag.to_path_buf(),
            why: "the reading thread panicked".into(),
        })?;
        if let Some(e) = failed {
            return Err(e);
        }
        let report = report?;
        for topic in [&topics.color, &topics.depth, &topics.camera_info] {
            if !report.seen.contains(topic.as_str()) {
                let seen: Vec<&String> = report.seen.iter().collect();
                let ended = if report.truncated.is_empty() {
                    String::new()
                } else {
                    format!("; {}", report.truncated.join("; "))
                };
                return Err(Ros2Error::Bag {
                    path: bag.to_path_buf(),
                    why: format!("no messages on {topic} (topics read: {seen:?}{ended})"),
                });
            }
        }
        run.pairer.finish(&mut paired);
        run.integrate(&mut paired)?;
        let mut out = run.finish()?;
        out.stats.oversized = report.oversized;
        out.stats.damaged_chunks = report.damaged;
        out.stats.truncated = report.truncated;
        out.stats.seconds = started.elapsed().as_secs_f64();
        let first = report.first_ns.unwrap_or(0);
        out.log_span_ns = (first, report.last_ns.max(first));
        out.stats.bag_seconds = ((report.last_ns.max(first) - first) as f64 / 1e6).round() / 1e3;
        Ok(out)
    })
}

/// The reading thread: every message of the configured topics of every file, decoded,
/// into `tx`.
fn read_bag(
    files: &[std::path::PathBuf],
    topics: &Topics,
    limits: &BagLimits,
    mut wanted: impl FnMut(&str) -> bool,
    tx: &mpsc::SyncSender<Read>,
) -> Result<ReaderReport, Ros2Error> {
    let mut report = ReaderReport::default();
    let mut before = 0u64;
    for f in files {
        let r = read_messages(f, limits, &mut wanted, |m| {
            if !report.seen.contains(m.topic) {
                report.seen.insert(m.topic.to_owned());
            }
            report.first_ns = Some(
                report
                    .first_ns
                    .map_or(m.log_time_ns, |t| t.min(m.log_time_ns)),
            );
            report.last_ns = report.last_ns.max(m.log_time_ns);
            let read = Read {
                input: decode_input(&m, topics)?,
                log_time_ns: m.log_time_ns,
                bytes_done: before + m.file_offset,
            };
            // The pairing thread stopped (an error there): stop reading.
            tx.send(read).map_err(|_| Ros2Error::Bag {
                path: f.clone(),
                why: "the replay stopped".into(),
            })
        })?;
        before += r.bytes;
        if let Some(why) = r.truncated {
            report.truncated.push(format!("{}: {why}", f.display()));
        }
        report.damaged.extend(
            r.damaged_chunks
                .iter()
                .map(|c| format!("{}: {c}", f.display())),
        );
        report.oversized += r.oversized_messages;
    }
    Ok(report)
}

/// What the reading thread learnt besides the messages.
#[derive(Default)]
struct ReaderReport {
    seen: BTreeSet<String>,
    first_ns: Option<u64>,
    last_ns: u64,
    truncated: Vec<String>,
    damaged: Vec<String>,
    oversized: u64,
}

/// The pairing and integrating side of a replay.
struct Run {
    pairer: FramePairer,
    grid_size_m: f64,
    memory_config: MemoryConfig,
    depth: DepthRange,
    memory: Option<Memory>,
    stats: ReplayStats,
    trajectory: Vec<TrajectoryPose>,
    /// Keep one pose in this many (doubles each time the trajectory fills).
    thin: usize,
    seen_frames: usize,
    last_log_ns: u64,
}

impl Run {
    fn new(config: &ReplayConfig, grid_size_m: f64, memory_config: MemoryConfig) -> Self {
        Self {
            pairer: FramePairer::new(config.topics.clone(), false),
            grid_size_m,
            memory_config,
            depth: config.depth,
            memory: None,
            stats: ReplayStats::default(),
            trajectory: Vec::new(),
            thin: 1,
            seen_frames: 0,
            last_log_ns: 0,
        }
    }

    fn take(
        &mut self,
        read: Read,
        paired: &mut Vec<Paired>,
        progress: &mut impl FnMut(Progress),
        bytes_total: u64,
    ) -> Result<(), Ros2Error> {
        let clock_s = read.log_time_ns as f64 * 1e-9;
        self.last_log_ns = read.log_time_ns;
        match read.input {
            Input::Transforms(m, is_static) => {
                let topics = self.pairer.topics();
                let topic = if is_static {
                    &topics.tf_static
                } else {
                    &topics.tf
                }
                .clone();
                for t in &m.transforms {
                    // A transform that is not rigid is dropped (and counted); frames
                    // that need it are skipped for want of a pose.
                    if let Err(e) = self.pairer.transform(t, is_static) {
                        self.stats.unusable(&topic, &t.header.stamp, &e);
                    }
                }
            }
            Input::Odometry(m) => {
                if let Err(e) = self.pairer.odometry(&m) {
                    let topic = self.pairer.topics().odometry.clone();
                    self.stats.unusable(&topic, &m.header.stamp, &e);
                }
            }
            Input::CameraInfo(info) => {
                if let Err(why) = self.pairer.camera_info(&info) {
                    let topic = self.pairer.topics().camera_info.clone();
                    self.stats.unusable(&topic, &info.header.stamp, &why);
                }
            }
            Input::Colour(stamp, ok) => {
                if ok {
                    self.pairer.colour(&stamp, None);
                }
            }
            Input::Depth(d) => {
                if let Some(skip) = self.pairer.depth(d, clock_s) {
                    self.stats.skip(&skip);
                }
            }
            Input::Undecodable => self.stats.undecodable += 1,
        }
        self.pairer.poll(clock_s, paired);
        self.integrate(paired)?;
        progress(Progress {
            bytes_done: read.bytes_done,
            bytes_total,
            frames: self.stats.frames,
        });
        Ok(())
    }

    /// Integrates the paired frames (the memory is made around the first).
    fn integrate(&mut self, paired: &mut Vec<Paired>) -> Result<(), Ros2Error> {
        for p in paired.drain(..) {
            let frame = match p {
                Paired::Frame(f) => f,
                Paired::Skipped(s) => {
                    self.stats.skip(&s);
                    continue;
                }
            };
            if self.memory.is_none() {
                let res = 0.05;
                let cells = (self.grid_size_m / res).ceil().max(1.0) as usize;
                let fixed = self.pairer.topics().fixed_frame.clone();
                match memory_around(
                    &frame,
                    res,
                    cells,
                    self.memory_config.clone(),
                    &self.depth,
                    &fixed,
                ) {
                    Ok(m) => self.memory = Some(m),
                    Err(skip) => {
                        self.stats.skip(&skip);
                        continue;
                    }
                }
            }
            let Some(memory) = self.memory.as_mut() else {
                continue;
            };
            match memory.occupancy_mut().integrate(&frame.frame) {
                Ok(_) => {}
                Err(
                    e @ (ssmg_map::MapError::OutsideExtent { .. }
                    | ssmg_map::MapError::GridTooLarge { .. }),
                ) => {
                    self.stats.skip(&crate::pair::Skip {
                        stamp: frame.stamp.clone(),
                        reason: SkipReason::Refused { why: e.to_string() },
                    });
                    continue;
                }
                Err(e) => return Err(e.into()),
            }
            self.stats.frames += 1;
            self.keep_pose(&frame);
        }
        Ok(())
    }

    fn keep_pose(&mut self, frame: &crate::pair::PosedFrame) {
        self.seen_frames += 1;
        if !self.seen_frames.is_multiple_of(self.thin) {
            return;
        }
        let pose = frame
            .base_in_world
            .map_or(*frame.frame.world_from_camera(), |b| {
                Isometry3::new(
                    nalgebra::Vector3::new(b.x_m, b.y_m, 0.0),
                    nalgebra::Vector3::new(0.0, 0.0, b.yaw_rad),
                )
            });
        self.trajectory.push(TrajectoryPose {
            log_time_ns: self.last_log_ns,
            stamp_ns: i64::from(frame.stamp.sec) * 1_000_000_000 + i64::from(frame.stamp.nanosec),
            pose,
        });
        if self.trajectory.len() >= MAX_TRAJECTORY {
            let mut i = 0usize;
            self.trajectory.retain(|_| {
                i += 1;
                i.is_multiple_of(2)
            });
            self.thin *= 2;
        }
    }

    fn finish(self) -> Result<Replayed, Ros2Error> {
        let mut memory = match self.memory {
            Some(m) => m,
            None => Memory::new(
                GridSpec::on_lattice(0.05, [0.0, 0.0], 100)?,
                self.memory_config,
            )?,
        };
        memory.refresh();
        let mut stats = self.stats;
        stats.memory = MemoryFigures::of(&memory);
        Ok(Replayed {
            memory,
            stats,
            trajectory: self.trajectory,
            log_span_ns: (0, 0),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mount() -> StaticTransform {
        StaticTransform {
            parent: "base_link".into(),
            child: "camera_color_optical_frame".into(),
            translation_m: [0.1, 0.0, 0.5],
            rotation_xyzw: [-0.5, 0.5, -0.5, 0.5],
        }
    }

    #[test]
    fn regression_static_transforms_that_are_not_transforms_are_refused_with_their_key() {
        let with = |t: StaticTransform| Topics {
            static_transforms: vec![mount(), t],
            ..Topics::default()
        };
        assert!(with(mount()).validate().is_ok());
        for (t, says) in [
            (
                StaticTransform {
                    rotation_xyzw: [0.0, 0.0, 0.0, 2.0],
                    ..mount()
                },
                "static_transforms[1].rotation_xyzw",
            ),
            (
                StaticTransform {
                    rotation_xyzw: [0.0, f64::NAN, 0.0, 1.0],
                    ..mount()
                },
                "not a unit quaternion",
            ),
            (
                StaticTransform {
                    translation_m: [0.0, f64::INFINITY, 0.0],
                    ..mount()
                },
                "static_transforms[1].translation_m",
            ),
            (
                StaticTransform {
                    child: "base_link".into(),
                    ..mount()
                },
                "parent and child are both",
            ),
            (
                StaticTransform {
                    parent: String::new(),
                    ..mount()
                },
                "static_transforms[1].parent",
            ),
        ] {
            let e = with(t).validate().unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        let yaml = "static_transforms:\n  - {parent: base_link, child: cam, translation_m: [0, 0, 1], rotation_xyzw: [0, 0, 0, 1]}\n";
        let t: Topics = serde_saphyr::from_str(yaml).unwrap();
        assert!((t.static_transforms[0].translation_m[2] - 1.0).abs() < 1e-12);
        let bad = "static_transforms:\n  - {parent: base_link, child: cam, translation_m: [0, 0], rotation_xyzw: [0, 0, 0, 1]}\n";
        assert!(serde_saphyr::from_str::<Topics>(bad).is_err());
    }

    proptest::proptest! {
        /// A valid mount poses its child as the buffer's own lookup of the message.
        #[test]
        fn a_static_transform_is_the_isometry_its_message_gives(
            t in proptest::array::uniform3(-5.0f64..5.0),
            q in proptest::array::uniform4(-1.0f64..1.0),
        ) {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            proptest::prop_assume!(n > 0.1);
            let m = StaticTransform {
                translation_m: t,
                rotation_xyzw: q.map(|v| v / n),
                ..mount()
            };
            proptest::prop_assert!(m.validate(0).is_ok());
            let pairer = crate::pair::FramePairer::new(
                Topics { static_transforms: vec![m.clone()], ..Topics::default() },
                false,
            );
            let iso = crate::convert::isometry_of(&m.message().transform).unwrap();
            let got = pairer
                .tf()
                .lookup("base_link", "camera_color_optical_frame", &crate::msg::Time::default(), 0.1)
                .unwrap();
            proptest::prop_assert!((got.translation.vector - iso.translation.vector).norm() < 1e-9);
            proptest::prop_assert!(got.rotation.angle_to(&iso.rotation) < 1e-9);
        }
    }

    #[test]
    fn a_missing_bag_and_bad_settings_are_named() {
        let e = bag_files(Path::new("/nonexistent/bag")).unwrap_err();
        assert!(e.to_string().contains("no such file or folder"), "{e}");
        let bad = [
            (
                ReplayConfig {
                    topics: Topics {
                        sync_tolerance_s: f64::NAN,
                        ..Topics::default()
                    },
                    ..ReplayConfig::default()
                },
                "sync_tolerance_s",
            ),
            (
                ReplayConfig {
                    depth: DepthRange {
                        min_m: 3.0,
                        max_m: 2.0,
                        pixel_stride: None,
                    },
                    ..ReplayConfig::default()
                },
                "min_m 3 and max_m 2",
            ),
            (
                ReplayConfig {
                    depth: DepthRange {
                        pixel_stride: Some(0),
                        ..DepthRange::default()
                    },
                    ..ReplayConfig::default()
                },
                "pixel_stride 0 is not between 1 and 16",
            ),
            (
                ReplayConfig {
                    max_extent_m: 1e308,
                    ..ReplayConfig::default()
                },
                "max_extent_m",
            ),
        ];
        for (c, want) in bad {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
        let c = ReplayConfig {
            depth: DepthRange {
                min_m: 0.3,
                max_m: 4.0,
                pixel_stride: None,
            },
            max_extent_m: 30.0,
            ..ReplayConfig::default()
        };
        let m = c.apply(MemoryConfig::default());
        assert_eq!(m.occupancy.max_depth_m.to_bits(), 4f32.to_bits());
        assert_eq!(m.objects.min_depth_m.to_bits(), 0.3f32.to_bits());
        assert_eq!(m.occupancy.max_extent_m.to_bits(), 30f64.to_bits());
    }

    #[test]
    fn the_pixel_stride_is_the_given_one_or_the_cameras_half_cell_stride() {
        let kinect = ssmg_map::PinholeIntrinsics::from_hfov(640, 480, 57f32.to_radians()).unwrap();
        assert_eq!(DepthRange::default().pixel_stride_for(&kinect, 0.05), 2);
        let near = DepthRange {
            max_m: 2.0,
            ..DepthRange::default()
        };
        assert_eq!(near.pixel_stride_for(&kinect, 0.05), 7);
        let given = DepthRange {
            pixel_stride: Some(1),
            ..DepthRange::default()
        };
        assert_eq!(given.pixel_stride_for(&kinect, 0.05), 1);
        let c: ReplayConfig = serde_saphyr::from_str("depth: {pixel_stride: 3}").unwrap();
        assert_eq!(c.depth.pixel_stride, Some(3));
        let c: ReplayConfig = serde_saphyr::from_str("depth: {pixel_stride: null}").unwrap();
        assert_eq!(c.depth.pixel_stride, None);
    }
}
