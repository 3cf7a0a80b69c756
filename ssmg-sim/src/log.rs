//! MCAP logs that Foxglove opens: JSON-encoded messages on channels whose schemas are
//! Foxglove's (`foxglove.Grid`, `foxglove.SceneUpdate`, `foxglove.FrameTransform`,
//! `foxglove.PosesInFrame`, `foxglove.CompressedImage`, `foxglove.Log`), zstd chunks.
//!
//! The schemas here are written for this project from Foxglove's published message
//! definitions, covering the fields ssmg sends; Foxglove's rules for JSON schemas hold
//! throughout: `"type": "object"` at every level, a type on every property, enums as
//! integers, bytes as base64 strings, times as `{sec, nsec}`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use base64::Engine as _;
use nalgebra::Point2;
use serde_json::{Value, json};
use ssmg_graph::Memory;
use ssmg_map::{CellState, Grid};
use ssmg_policy::{NavEvent, Navigator, Pose2, StepOutcome};

use crate::sim::{EpisodeObserver, SimBase, SubtaskRecord, TaskGoal};

fn t(kind: &str) -> Value {
    json!({ "type": kind })
}

fn object(props: Value) -> Value {
    let mut v = json!({ "type": "object" });
    v["properties"] = props;
    v
}

fn time() -> Value {
    object(json!({ "sec": t("integer"), "nsec": t("integer") }))
}

fn vec3() -> Value {
    object(json!({ "x": t("number"), "y": t("number"), "z": t("number") }))
}

fn quat() -> Value {
    object(json!({ "x": t("number"), "y": t("number"), "z": t("number"), "w": t("number") }))
}

fn pose() -> Value {
    object(json!({ "position": vec3(), "orientation": quat() }))
}

fn color() -> Value {
    object(json!({ "r": t("number"), "g": t("number"), "b": t("number"), "a": t("number") }))
}

fn array(items: Value) -> Value {
    let mut v = json!({ "type": "array" });
    v["items"] = items;
    v
}

fn bytes() -> Value {
    json!({ "type": "string", "contentEncoding": "base64" })
}

/// The JSON schema of a Foxglove message type, by its short name (`Grid`, ...).
pub fn schema(name: &str) -> Option<Value> {
    Some(match name {
        "Grid" => object(json!({
            "timestamp": time(), "frame_id": t("string"), "pose": pose(),
            "column_count": t("integer"),
            "cell_size": object(json!({ "x": t("number"), "y": t("number") })),
            "row_stride": t("integer"), "cell_stride": t("integer"),
            "fields": array(object(json!({ "name": t("string"), "offset": t("integer"), "type": t("integer") }))),
            "data": bytes(),
        })),
        "SceneUpdate" => {
            let prim = |extra: Value| {
                let mut p = json!({ "pose": pose(), "color": color() });
                if let (Some(m), Some(e)) = (p.as_object_mut(), extra.as_object()) {
                    m.extend(e.clone());
                }
                object(p)
            };
            let entity = object(json!({
                "timestamp": time(), "frame_id": t("string"), "id": t("string"), "lifetime": time(),
                "frame_locked": t("boolean"),
                "metadata": array(object(json!({ "key": t("string"), "value": t("string") }))),
                "arrows": array(prim(json!({ "shaft_length": t("number"), "shaft_diameter": t("number"), "head_length": t("number"), "head_diameter": t("number") }))),
                "cubes": array(prim(json!({ "size": vec3() }))),
                "spheres": array(prim(json!({ "size": vec3() }))),
                "cylinders": array(prim(json!({ "size": vec3(), "bottom_scale": t("number"), "top_scale": t("number") }))),
                "lines": array(prim(json!({ "type": t("integer"), "thickness": t("number"), "scale_invariant": t("boolean"), "points": array(vec3()), "colors": array(color()), "indices": array(t("integer")) }))),
                "triangles": array(prim(json!({ "points": array(vec3()), "colors": array(color()), "indices": array(t("integer")) }))),
                "texts": array(prim(json!({ "billboard": t("boolean"), "font_size": t("number"), "scale_invariant": t("boolean"), "text": t("string") }))),
                "models": array(prim(json!({ "scale": vec3(), "url": t("string"), "media_type": t("string"), "data": bytes(), "override_color": t("boolean") }))),
            }));
            object(json!({
                "deletions": array(object(json!({ "timestamp": time(), "type": t("integer"), "id": t("string") }))),
                "entities": array(entity),
            }))
        }
        "FrameTransform" => object(json!({
            "timestamp": time(), "parent_frame_id": t("string"), "child_frame_id": t("string"),
            "translation": vec3(), "rotation": quat(),
        })),
        "PosesInFrame" => {
            object(json!({ "timestamp": time(), "frame_id": t("string"), "poses": array(pose()) }))
        }
        "CompressedImage" => object(
            json!({ "timestamp": time(), "frame_id": t("string"), "data": bytes(), "format": t("string") }),
        ),
        "Log" => object(json!({
            "timestamp": time(), "level": t("integer"), "message": t("string"), "name": t("string"),
            "file": t("string"), "line": t("integer"),
        })),
        _ => return None,
    })
}

/// The channels a demo log has: topic and Foxglove type.
pub const CHANNELS: [(&str, &str); 11] = [
    ("/map/occupancy", "Grid"),
    ("/map/value", "Grid"),
    ("/memory/skeleton", "SceneUpdate"),
    ("/memory/nodes", "SceneUpdate"),
    ("/memory/objects", "SceneUpdate"),
    ("/plan/order", "SceneUpdate"),
    ("/plan/path", "SceneUpdate"),
    ("/tf", "FrameTransform"),
    ("/robot/trajectory", "PosesInFrame"),
    ("/camera/depth", "CompressedImage"),
    ("/navigator/log", "Log"),
];

/// Everything that can go wrong writing a log.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// The file could not be created or written.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The MCAP writer failed.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
}

/// An MCAP writer for one lifelong episode, usable as an [`EpisodeObserver`].
pub struct McapLog {
    writer: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
    step: u64,
    trajectory: Vec<Pose2>,
    /// Maps, memory and plan go out every this many steps (and at subtask ends).
    pub every: u64,
    error: Option<LogError>,
    counts: BTreeMap<&'static str, u64>,
    /// In a building of several floors, each floor's elevation, metres; the floor the
    /// robot is on.
    floors: Vec<f64>,
    floor: usize,
    /// The root frame (`world` unless set), and the log time when set from outside.
    root: String,
    time_ns: Option<u64>,
}

impl std::fmt::Debug for McapLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapLog")
            .field("step", &self.step)
            .finish_non_exhaustive()
    }
}

const STEP_NS: u64 = 250_000_000;

fn stamp(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn pose_json(x: f64, y: f64, z: f64, yaw: f64) -> Value {
    json!({ "position": { "x": x, "y": y, "z": z }, "orientation": { "x": 0.0, "y": 0.0, "z": (yaw / 2.0).sin(), "w": (yaw / 2.0).cos() } })
}

fn identity() -> Value {
    pose_json(0.0, 0.0, 0.0, 0.0)
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({ "r": r, "g": g, "b": b, "a": a })
}

/// A scene entity with every primitive array present (Foxglove requires them).
fn entity(ns: u64, frame: &str, id: &str, prims: &[(&str, Vec<Value>)]) -> Value {
    let mut e = json!({
        "timestamp": stamp(ns), "frame_id": frame, "id": id, "lifetime": stamp(0), "frame_locked": false,
        "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": [],
    });
    for (k, v) in prims {
        e[*k] = Value::Array(v.clone());
    }
    e
}

/// Heights of the memory's text markers, metres.
const NODE_LABEL_M: f64 = 0.25;
const OBJECT_LABEL_M: f64 = 0.2;

/// Text markers already placed, as world rectangles: one that would overlap is left
/// out (Foxglove draws every text, and on a map zoomed out they cover it).
#[derive(Debug, Default)]
struct WorldLabels {
    taken: Vec<[f64; 4]>,
}

impl WorldLabels {
    /// Whether a label of `text`, `height_m` tall, centred on `(x, y)`, is free to go
    /// there (and takes the place if so).
    fn place(&mut self, x: f64, y: f64, text: &str, height_m: f64) -> bool {
        let half_w = 0.3 * height_m * text.chars().count() as f64;
        let half_h = 0.5 * height_m;
        let r = [x - half_w, y - half_h, x + half_w, y + half_h];
        if self
            .taken
            .iter()
            .any(|t| r[0] < t[2] && t[0] < r[2] && r[1] < t[3] && t[1] < r[3])
        {
            return false;
        }
        self.taken.push(r);
        true
    }
}

fn line_strip(points: &[Point2<f64>], z: f64, colour: Value, thickness: f64) -> Value {
    let mut v = json!({
        "type": 0, "pose": identity(), "thickness": thickness, "scale_invariant": false,
        "points": points.iter().map(|p| json!({ "x": p.x, "y": p.y, "z": z })).collect::<Vec<_>>(),
        "colors": [], "indices": [],
    });
    v["color"] = colour;
    v
}

impl McapLog {
    /// Creates the file and registers every channel.
    pub fn create(path: &Path) -> Result<Self, LogError> {
        let file = BufWriter::new(File::create(path)?);
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .create(file)?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = BTreeMap::new();
        for (topic, kind) in CHANNELS {
            let id = if let Some(id) = schemas.get(kind) {
                *id
            } else {
                let s =
                    schema(kind).unwrap_or_else(|| json!({ "type": "object", "properties": {} }));
                let id = writer.add_schema(
                    &format!("foxglove.{kind}"),
                    "jsonschema",
                    s.to_string().as_bytes(),
                )?;
                schemas.insert(kind, id);
                id
            };
            channels.insert(
                topic,
                writer.add_channel(id, topic, "json", &BTreeMap::new())?,
            );
        }
        Ok(Self {
            writer,
            channels,
            sequence: 0,
            step: 0,
            trajectory: Vec::new(),
            every: 10,
            error: None,
            counts: BTreeMap::new(),
            floors: Vec::new(),
            floor: 0,
            root: "world".to_owned(),
            time_ns: None,
        })
    }

    /// Logs in the frame `frame` instead of `world` (a bag's fixed frame, so that the
    /// log lies over the recording in Foxglove).
    pub fn set_frame(&mut self, frame: &str) {
        frame.clone_into(&mut self.root);
    }

    /// Stamps what is logged next with this log time, nanoseconds (a bag's, so that
    /// the log's timeline is the recording's); without it, time counts steps.
    pub fn set_time_ns(&mut self, ns: u64) {
        self.time_ns = Some(ns);
    }

    fn now_ns(&self) -> u64 {
        self.time_ns.unwrap_or(self.step * STEP_NS)
    }

    /// Logs a pose of `child` in the root frame now, a transform on `/tf`, and keeps
    /// it for [`Self::write_trajectory`].
    pub fn write_pose(&mut self, child: &str, pose: &nalgebra::Isometry3<f64>) {
        let ns = self.now_ns();
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        let frame = self.frame();
        self.send("/tf", &json!({ "timestamp": stamp(ns), "parent_frame_id": frame, "child_frame_id": child, "translation": { "x": t.x, "y": t.y, "z": t.z }, "rotation": { "x": q.i, "y": q.j, "z": q.k, "w": q.w } }));
        let m = pose.rotation.to_rotation_matrix();
        self.trajectory
            .push(Pose2::new(t.x, t.y, m[(1, 0)].atan2(m[(0, 0)])));
    }

    /// Logs the poses kept so far as one path on `/robot/trajectory` (planar: each
    /// pose's position and heading).
    pub fn write_trajectory(&mut self) {
        let (ns, frame) = (self.now_ns(), self.frame());
        let poses: Vec<Value> = self
            .trajectory
            .iter()
            .map(|p| pose_json(p.x_m, p.y_m, 0.0, p.yaw_rad))
            .collect();
        self.send(
            "/robot/trajectory",
            &json!({ "timestamp": stamp(ns), "frame_id": frame, "poses": poses }),
        );
    }

    /// Logs a building of several floors: each floor gets a frame `floor_N`, placed in
    /// `world` at its elevation (`elevations_m[N]`) on `/tf`, and maps, memory, plan
    /// and robot are logged in the frame of the floor the robot is on.
    pub fn set_floors(&mut self, elevations_m: &[f64]) {
        self.floors = elevations_m.to_vec();
        self.floor_frames();
    }

    /// The frame of the robot's floor: `world` in a building of one floor.
    fn frame(&self) -> String {
        if self.floors.is_empty() {
            self.root.clone()
        } else {
            format!("floor_{}", self.floor)
        }
    }

    fn floor_frames(&mut self) {
        let ns = self.now_ns();
        for (k, z) in self.floors.clone().into_iter().enumerate() {
            let q = pose_json(0.0, 0.0, z, 0.0);
            self.send("/tf", &json!({ "timestamp": stamp(ns), "parent_frame_id": self.root.clone(), "child_frame_id": format!("floor_{k}"), "translation": q["position"], "rotation": q["orientation"] }));
        }
    }

    /// The robot is on `floor`: a new floor's frame from now on, its trajectory
    /// started afresh there.
    fn on_floor(&mut self, floor: usize) {
        if floor != self.floor && !self.floors.is_empty() {
            self.floor = floor;
            self.trajectory.clear();
            self.floor_frames();
        }
    }

    /// Messages written so far, by topic.
    pub fn counts(&self) -> &BTreeMap<&'static str, u64> {
        &self.counts
    }

    fn send(&mut self, topic: &'static str, msg: &Value) {
        if self.error.is_some() {
            return;
        }
        let Some(&channel_id) = self.channels.get(topic) else {
            return;
        };
        self.sequence += 1;
        let ns = self.now_ns();
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: ns,
            publish_time: ns,
        };
        match self
            .writer
            .write_to_known_channel(&header, msg.to_string().as_bytes())
        {
            Ok(()) => *self.counts.entry(topic).or_default() += 1,
            Err(e) => self.error = Some(e.into()),
        }
    }

    /// A log line on `/navigator/log`.
    pub fn log(&mut self, level: u8, name: &str, message: &str) {
        let msg = json!({ "timestamp": stamp(self.now_ns()), "level": level, "message": message, "name": name, "file": "", "line": 0 });
        self.send("/navigator/log", &msg);
    }

    fn grid_msg(
        &self,
        spec: &ssmg_map::GridSpec,
        field: &str,
        kind: u8,
        stride: usize,
        data: Vec<u8>,
    ) -> Value {
        let o = spec.origin_xy();
        json!({
            "timestamp": stamp(self.now_ns()), "frame_id": self.frame(), "pose": pose_json(o[0], o[1], 0.0, 0.0),
            "column_count": spec.width(), "cell_size": { "x": spec.resolution_m(), "y": spec.resolution_m() },
            "row_stride": spec.width() * stride, "cell_stride": stride,
            "fields": [ { "name": field, "offset": 0, "type": kind } ],
            "data": base64::engine::general_purpose::STANDARD.encode(data),
        })
    }

    /// Writes a memory built elsewhere (a replayed bag): its occupancy grid, skeleton,
    /// nodes and objects, stamped at the log's current step.
    pub fn write_memory(&mut self, memory: &Memory) {
        self.occupancy(memory);
        self.memory(memory);
    }

    fn maps(&mut self, nav: &Navigator) {
        self.occupancy(nav.memory());
        let occ = nav.memory().occupancy();
        let spec = *occ.spec();
        let value = nav.value_map();
        let data: Vec<u8> = (0..spec.len())
            .flat_map(|i| {
                value
                    .value_at(spec.cell_center(spec.cell_at(i)))
                    .unwrap_or(0.0)
                    .to_le_bytes()
            })
            .collect();
        let msg = self.grid_msg(&spec, "value", 7, 4, data);
        self.send("/map/value", &msg);
    }

    fn occupancy(&mut self, memory: &Memory) {
        let occ = memory.occupancy();
        let states: Grid<CellState> = occ.state_grid();
        let data: Vec<u8> = states
            .data()
            .iter()
            .map(|s| match s {
                CellState::Free => 0,
                CellState::Occupied => 100,
                CellState::Unknown => 255,
            })
            .collect();
        let msg = self.grid_msg(occ.spec(), "occupancy", 1, 1, data);
        self.send("/map/occupancy", &msg);
    }

    fn memory(&mut self, mem: &Memory) {
        let ns = self.now_ns();
        let frame = self.frame();
        let mut segs = Vec::new();
        if let Some(sk) = mem.skeleton() {
            for e in sk.edges() {
                segs.push(line_strip(
                    &e.polyline_in_world,
                    0.05,
                    rgba(0.27, 0.5, 0.9, 1.0),
                    0.04,
                ));
            }
        }
        self.send(
            "/memory/skeleton",
            &json!({ "deletions": [], "entities": [entity(ns, &frame, "skeleton", &[("lines", segs)])] }),
        );
        let (mut spheres, mut texts) = (Vec::new(), Vec::new());
        // Labels in metres, so that they grow and shrink with the map as it is zoomed,
        // and one left out where it would cover one already placed.
        let mut placed = WorldLabels::default();
        for n in mem.graph().nodes() {
            let p = n.position_in_world;
            let junction = n.role() == ssmg_graph::NodeRole::Junction;
            let c = if junction {
                rgba(0.92, 0.55, 0.08, 1.0)
            } else {
                rgba(0.12, 0.63, 0.24, 1.0)
            };
            spheres.push(json!({ "pose": pose_json(p.x, p.y, 0.1, 0.0), "size": { "x": 0.25, "y": 0.25, "z": 0.25 }, "color": c }));
            let text = ssmg_graph::node_label(n.role(), n.id);
            if placed.place(p.x, p.y, &text, NODE_LABEL_M) {
                texts.push(json!({ "pose": pose_json(p.x, p.y, 0.4, 0.0), "billboard": true, "font_size": NODE_LABEL_M, "scale_invariant": false, "color": rgba(1.0, 1.0, 1.0, 1.0), "text": text }));
            }
        }
        self.send("/memory/nodes", &json!({ "deletions": [], "entities": [entity(ns, &frame, "nodes", &[("spheres", spheres), ("texts", texts)])] }));
        let (mut cubes, mut labels) = (Vec::new(), Vec::new());
        for o in mem.objects().iter() {
            let b = o.aabb();
            let c = (b.min + b.max) / 2.0;
            let s = b.max - b.min;
            cubes.push(json!({ "pose": pose_json(f64::from(c.x), f64::from(c.y), f64::from(c.z), 0.0), "size": { "x": s.x, "y": s.y, "z": s.z }, "color": rgba(0.86, 0.12, 0.12, 0.6) }));
            let text = format!("{} {}", o.id(), o.category());
            if placed.place(f64::from(c.x), f64::from(c.y), &text, OBJECT_LABEL_M) {
                labels.push(json!({ "pose": pose_json(f64::from(c.x), f64::from(c.y), f64::from(b.max.z) + 0.2, 0.0), "billboard": true, "font_size": OBJECT_LABEL_M, "scale_invariant": false, "color": rgba(1.0, 0.9, 0.9, 1.0), "text": text }));
            }
        }
        self.send("/memory/objects", &json!({ "deletions": [], "entities": [entity(ns, &frame, "objects", &[("cubes", cubes), ("texts", labels)])] }));
    }

    fn plan(&mut self, nav: &Navigator, here: Point2<f64>) {
        let ns = self.now_ns();
        let frame = self.frame();
        let order: Vec<Point2<f64>> = std::iter::once(here)
            .chain(nav.visit_order().iter().copied())
            .collect();
        let order = if order.len() > 1 {
            vec![line_strip(&order, 0.15, rgba(1.0, 0.85, 0.1, 1.0), 0.05)]
        } else {
            Vec::new()
        };
        self.send(
            "/plan/order",
            &json!({ "deletions": [], "entities": [entity(ns, &frame, "order", &[("lines", order)])] }),
        );
        let path = if nav.path().len() > 1 {
            vec![line_strip(nav.path(), 0.1, rgba(0.1, 0.9, 0.9, 1.0), 0.04)]
        } else {
            Vec::new()
        };
        self.send(
            "/plan/path",
            &json!({ "deletions": [], "entities": [entity(ns, &frame, "path", &[("lines", path)])] }),
        );
    }

    fn pose(&mut self, p: Pose2) {
        let ns = self.now_ns();
        let frame = self.frame();
        let q = pose_json(p.x_m, p.y_m, 0.0, p.yaw_rad);
        self.send("/tf", &json!({ "timestamp": stamp(ns), "parent_frame_id": frame, "child_frame_id": "base_link", "translation": q["position"], "rotation": q["orientation"] }));
        self.trajectory.push(p);
        self.write_trajectory();
    }

    fn depth(&mut self, base: &SimBase) {
        let Some(frame) = base.tap().latest() else {
            return;
        };
        let (w, h) = (frame.depth.width() as u32, frame.depth.height() as u32);
        // Millimetres in a 16-bit PNG (0: no return).
        let mm: Vec<u16> = frame
            .depth
            .data()
            .iter()
            .map(|d| {
                if d.is_finite() {
                    (d * 1000.0).clamp(0.0, 65535.0) as u16
                } else {
                    0
                }
            })
            .collect();
        let Some(img) = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, mm) else {
            return;
        };
        let mut png = std::io::Cursor::new(Vec::new());
        if img.write_to(&mut png, image::ImageFormat::Png).is_err() {
            return;
        }
        let msg = json!({ "timestamp": stamp(self.now_ns()), "frame_id": "camera", "data": base64::engine::general_purpose::STANDARD.encode(png.into_inner()), "format": "png" });
        self.send("/camera/depth", &msg);
    }

    /// Writes the index and closes the file.
    pub fn finish(mut self) -> Result<BTreeMap<&'static str, u64>, LogError> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.writer.finish()?;
        Ok(self.counts)
    }
}

fn event_line(e: &NavEvent) -> (u8, &'static str, String) {
    match e {
        NavEvent::Stage {
            from,
            to,
            reason,
            target,
            ..
        } => (
            2,
            "stage",
            format!(
                "{from:?} -> {to:?}: {reason}{}",
                target
                    .map(|t| format!(" (target {t:?})"))
                    .unwrap_or_default()
            ),
        ),
        NavEvent::Recovery {
            kind,
            target,
            detail,
            ..
        } => (
            3,
            "recovery",
            format!(
                "{kind:?}{}: {detail}",
                target.map(|t| format!(" {t:?}")).unwrap_or_default()
            ),
        ),
        NavEvent::Belief {
            floor,
            node,
            value,
            reason,
            source,
            ..
        } => (
            2,
            "vlm",
            format!(
                "belief node {node} of floor {floor}: {value:.2} ({}) {reason}",
                source.map_or_else(|| "value-map fallback".to_owned(), |s| s.to_string())
            ),
        ),
        NavEvent::Verification {
            floor,
            object,
            is_target,
            confidence,
            ..
        } => (
            2,
            "vlm",
            format!("verify object {object} of floor {floor}: {is_target} ({confidence:.2})"),
        ),
    }
}

impl EpisodeObserver for McapLog {
    fn subtask_started(&mut self, index: usize, goal: &TaskGoal, _nav: &Navigator, base: &SimBase) {
        self.log(
            2,
            "subtask",
            &format!("subtask {}: {}", index + 1, goal.describe()),
        );
        self.on_floor(base.floor());
        self.pose(base.pose_in_floor());
    }

    fn step(
        &mut self,
        nav: &Navigator,
        base: &SimBase,
        _outcome: &StepOutcome,
        events: &[NavEvent],
    ) {
        self.step += 1;
        for e in events {
            let (level, name, line) = event_line(e);
            self.log(level, name, &line);
        }
        self.on_floor(base.floor());
        self.pose(base.pose_in_floor());
        if self.step % 5 == 1 {
            self.depth(base);
        }
        if self.step % self.every == 1 {
            self.maps(nav);
            self.memory(nav.memory());
        }
        self.plan(nav, base.pose_in_floor().position());
    }

    fn subtask_ended(&mut self, r: &SubtaskRecord, nav: &Navigator, _base: &SimBase) {
        self.maps(nav);
        self.memory(nav.memory());
        let line = format!(
            "subtask {} {}: {} steps, {:.1} m, SPL {:.2}, {} VLM calls",
            r.index + 1,
            if r.success { "succeeded" } else { "failed" },
            r.steps,
            r.path_m,
            r.spl,
            r.vlm_calls
        );
        self.log(if r.success { 2 } else { 3 }, "subtask", &line);
    }
}

#[cfg(test)]
mod tests {
    use super::WorldLabels;

    #[test]
    fn a_label_that_would_cover_one_already_placed_is_left_out() {
        let mut placed = WorldLabels::default();
        assert!(placed.place(0.0, 0.0, "J12", 0.25));
        // Half a label to the right: the rectangles overlap.
        assert!(!placed.place(0.1, 0.05, "E3", 0.25));
        // Clear of it, to the right and above.
        assert!(placed.place(1.0, 0.0, "E3", 0.25));
        assert!(placed.place(0.0, 0.3, "O1 chair", 0.2));
        assert_eq!(placed.taken.len(), 3);
    }

    #[test]
    fn labels_are_as_wide_as_their_text() {
        let mut placed = WorldLabels::default();
        assert!(placed.place(0.0, 0.0, "O12 refrigerator", 0.2));
        // 16 characters at 0.2 m: about 1.9 m wide, so 0.8 m right still overlaps.
        assert!(!placed.place(0.8, 0.0, "J1", 0.25));
        assert!(placed.place(1.2, 0.0, "J1", 0.25));
    }
}
