//! The node's configuration: topics, frames, quality of service, the memory file, the driver and the
//! navigator's keys, read from one YAML file (`ssmg config` prints every key).

use serde::{Deserialize, Serialize};

use crate::Ros2Error;
use crate::perception::PerceptionConfig;
use crate::replay::{DepthRange, Topics};

/// What the node reads, publishes and how patient it is. Every field has a default;
/// a YAML file sets any of them (`ssmg ros2 --help` shows one).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NodeConfig {
    /// Input topics, frames and pairing tolerances (as for replay).
    pub topics: Topics,
    /// The depth sensor's usable range.
    pub depth: DepthRange,
    /// The map grows only this far from the first frame's camera, metres (half a
    /// side; at most 400): whatever transforms arrive, the map's memory stays bounded.
    pub max_extent_m: f64,
    /// The DDS domain (`ROS_DOMAIN_ID`), 0 to 232.
    pub domain_id: u16,
    /// Velocity commands (`geometry_msgs/Twist`).
    pub cmd_vel: String,
    /// The occupancy grid (transient local).
    pub map_topic: String,
    /// The skeleton graph and objects as markers.
    pub graph_topic: String,
    /// The current goal's value map (`OccupancyGrid`, 0 to 100, -1 unseen).
    pub value_topic: String,
    /// The current plan (`nav_msgs/Path`).
    pub plan_topic: String,
    /// Status, a JSON string.
    pub status_topic: String,
    /// Goals, a JSON string: `{"kind": "object", "category": "chair"}`,
    /// `{"kind": "description", "category": ..., "text": ...}` or `{"kind": "image",
    /// "category": ...}` (the picture is the last one on `goal_image_topic`).
    pub goal_topic: String,
    /// The picture of an image goal (`sensor_msgs/Image`, `rgb8` or `bgr8`).
    pub goal_image_topic: String,
    /// Map, graph and status are published this often, seconds.
    pub publish_period_s: f64,
    /// A stream silent for this long is reported stale (once, as an event), seconds.
    /// How long a depth image waits for its partner and pose is `topics.wait_s`.
    pub stale_after_s: f64,
    /// How a navigator's commands become twists (when the node drives).
    pub driver: crate::driver::DriverConfig,
    /// Quality of service of the sensor streams.
    pub qos: QosConfig,
    /// The models a navigator on this node asks (the command line reads it).
    pub perception: PerceptionConfig,
    /// Where the memory is kept across runs (the command line reads it).
    pub memory: MemoryFileConfig,
    /// The navigator's parameters (the command line reads them; `ssmg demo` and `ssmg
    /// eval` read this section of the same file). On the node, `depth` sets the maps'
    /// range and `max_extent_m` their extent, whatever `navigator.memory` says.
    pub navigator: ssmg_policy::NavigatorConfig,
    /// How the reasoner is asked: answer length, retries, nodes a question (the
    /// command line reads it).
    pub questions: ssmg_vlm::ReasonerConfig,
}

/// Where the memory is kept across runs: loaded at start, saved atomically every
/// `save_period_s` and at the end. The memory is in the fixed frame's coordinates, so
/// the robot must be localised in that frame run after run (a localiser's `map`, not
/// `odom`, which starts afresh wherever the robot boots).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MemoryFileConfig {
    /// The memory file (a replay's `ssmg-replay.memory` too); none: the memory starts
    /// empty and is not kept. A file that is not there yet is written.
    pub file: Option<std::path::PathBuf>,
    /// Saved this often while the node runs, seconds (1 to 86400).
    pub save_period_s: f64,
}

impl Default for MemoryFileConfig {
    fn default() -> Self {
        Self {
            file: None,
            save_period_s: 60.0,
        }
    }
}

/// How sensor streams are read. Outputs are fixed: the map reliable and transient
/// local (a late `RViz` gets it), the rest reliable.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QosConfig {
    /// `best_effort` (matches every camera driver) or `reliable` (matches only
    /// reliable writers, and never drops a frame it has matched).
    pub sensors: SensorReliability,
    /// Messages kept per sensor stream before the oldest is dropped, 1 to 100.
    pub sensor_depth: usize,
}

impl Default for QosConfig {
    fn default() -> Self {
        Self {
            sensors: SensorReliability::BestEffort,
            sensor_depth: 5,
        }
    }
}

/// Reliability of the sensor readers.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorReliability {
    /// Best effort.
    BestEffort,
    /// Reliable.
    Reliable,
}

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            topics: Topics::default(),
            depth: DepthRange::default(),
            max_extent_m: 100.0,
            domain_id: 0,
            cmd_vel: "/cmd_vel".into(),
            map_topic: "/ssmg/map".into(),
            graph_topic: "/ssmg/graph".into(),
            value_topic: "/ssmg/value".into(),
            plan_topic: "/ssmg/plan".into(),
            status_topic: "/ssmg/status".into(),
            goal_topic: "/ssmg/goal".into(),
            goal_image_topic: "/ssmg/goal_image".into(),
            publish_period_s: 1.0,
            stale_after_s: 1.0,
            driver: crate::driver::DriverConfig::default(),
            qos: QosConfig::default(),
            perception: PerceptionConfig::default(),
            memory: MemoryFileConfig::default(),
            navigator: ssmg_policy::NavigatorConfig::default(),
            questions: ssmg_vlm::ReasonerConfig::default(),
        }
    }
}

impl NodeConfig {
    /// Checks ranges and names.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        self.topics.validate()?;
        self.depth.validate()?;
        self.driver.validate()?;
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
        if !(1..=100).contains(&self.qos.sensor_depth) {
            return Err(Ros2Error::Config(format!(
                "qos.sensor_depth {} is not between 1 and 100",
                self.qos.sensor_depth
            )));
        }
        self.perception.validate()?;
        self.navigator.validate().map_err(|e| {
            Ros2Error::Config(match e {
                ssmg_policy::PolicyError::InvalidConfig(m) => format!("navigator: {m}"),
                other => format!("navigator: {other}"),
            })
        })?;
        let period = self.memory.save_period_s;
        if !(period.is_finite() && (1.0..=86_400.0).contains(&period)) {
            return Err(Ros2Error::Config(format!(
                "memory.save_period_s {period:?} is not between 1 and 86400"
            )));
        }
        let mut inputs = self.topics.inputs();
        if let Some(d) = self.perception.detector_topic() {
            // Another type on a topic already read: DDS would refuse the second reader.
            if let Some((other, _)) = inputs.iter().find(|(_, t)| *t == d.topic) {
                return Err(Ros2Error::Config(format!(
                    "perception.detector.topic and {other} are both {:?}: detections need a topic of their own",
                    d.topic
                )));
            }
            inputs.push(("perception.detector.topic", &d.topic));
        }
        inputs.push(("goal_topic", &self.goal_topic));
        inputs.push(("goal_image_topic", &self.goal_image_topic));
        let outputs = [
            ("cmd_vel", self.cmd_vel.as_str()),
            ("map_topic", &self.map_topic),
            ("graph_topic", &self.graph_topic),
            ("value_topic", &self.value_topic),
            ("plan_topic", &self.plan_topic),
            ("status_topic", &self.status_topic),
        ];
        for (what, topic) in inputs.iter().chain(&outputs) {
            crate::names::check_topic(what, topic)?;
        }
        crate::names::check_distinct(&inputs, &outputs)?;
        if self.domain_id > 232 {
            return Err(Ros2Error::Config(format!(
                "domain_id {} is above 232",
                self.domain_id
            )));
        }
        for (name, v) in [
            ("publish_period_s", self.publish_period_s),
            ("stale_after_s", self.stale_after_s),
        ] {
            if !(v.is_finite() && (0.01..=60.0).contains(&v)) {
                return Err(Ros2Error::Config(format!(
                    "{name} {v:?} is not between 0.01 and 60 s"
                )));
            }
        }
        Ok(())
    }
}
