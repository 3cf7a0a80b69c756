//! Building a memory from a rosbag2 bag: the bag's RGB-D frames and transforms go
//! through the occupancy grid, the skeleton and the memory graph, as on the robot, with
//! no commands.
//!
//! A bag is a rosbag2 folder (its `metadata.yaml` names the `.mcap` files) or one
//! `.mcap` file: profile `ros2`, schemas `ros2msg`, messages `cdr`, chunks compressed
//! or not. The bag is read twice: first the transforms, camera info and the stamps of
//! the colour images that decode; then each depth image, paired with the colour image
//! nearest its stamp (within `sync_tolerance_s`) and posed by the transform chain from
//! the fixed frame to the image's frame at its stamp. Reading transforms first makes a
//! pose independent of the order in which the recorder wrote messages.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::{DepthFrame, GridSpec, PinholeIntrinsics};

use crate::Ros2Error;
use crate::convert::{depth_of, intrinsics_of, rgb_of};
use crate::msg::{
    self, CameraInfo, Image, Odometry, RosMessage, TfMessage, Transform, TransformStamped, Vector3,
};
use crate::tf::TfBuffer;

/// Topics, frames and tolerances; the defaults follow common `TurtleBot` / Nav2 and
/// `RealSense` names (depth registered to colour, so one camera info serves both).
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
        }
    }
}

impl Topics {
    /// Checks the tolerances.
    pub fn validate(&self) -> Result<(), Ros2Error> {
        for (name, v) in [
            ("sync_tolerance_s", self.sync_tolerance_s),
            ("tf_tolerance_s", self.tf_tolerance_s),
        ] {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return Err(Ros2Error::Config(format!(
                    "{name} {v} is not between 0 and 10 s"
                )));
            }
        }
        for (name, v) in [
            ("color", &self.color),
            ("depth", &self.depth),
            ("camera_info", &self.camera_info),
            ("fixed_frame", &self.fixed_frame),
        ] {
            if v.trim().is_empty() {
                return Err(Ros2Error::Config(format!("{name} is empty")));
            }
        }
        Ok(())
    }
}

/// What a replay did.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ReplayStats {
    /// Frames integrated.
    pub frames: u64,
    /// Depth images not integrated (no colour partner, no pose, no camera info, an
    /// encoding or size that cannot be read).
    pub skipped: u64,
    /// Messages on the configured topics that did not decode as their type.
    pub undecodable: u64,
    /// What the memory holds (flat in JSON: `free_cells`, `skeleton_nodes`, `objects`).
    #[serde(flatten)]
    pub memory: MemoryFigures,
    /// Wall time of the replay, seconds.
    pub seconds: f64,
    /// The bag's span of log time, seconds.
    pub bag_seconds: f64,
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

/// Largest bag file read whole into memory.
pub const MAX_BAG_BYTES: u64 = 8 << 30;

/// The `.mcap` files of a bag: the file itself, or those a folder's `metadata.yaml`
/// lists (else every `.mcap` in the folder, in name order).
pub fn bag_files(bag: &Path) -> Result<Vec<PathBuf>, Ros2Error> {
    #[derive(Deserialize)]
    struct Info {
        #[serde(default)]
        relative_file_paths: Vec<String>,
        #[serde(default)]
        storage_identifier: String,
    }
    #[derive(Deserialize)]
    struct Metadata {
        rosbag2_bagfile_information: Info,
    }

    let bad = |why: String| Ros2Error::Bag {
        path: bag.to_path_buf(),
        why,
    };
    if bag.is_file() {
        return Ok(vec![bag.to_path_buf()]);
    }
    if !bag.is_dir() {
        return Err(bad("no such file or folder".into()));
    }
    let meta = bag.join("metadata.yaml");
    if meta.is_file() {
        let text = ssmg_map::read_text_capped(&meta, 4 << 20).map_err(|e| bad(e.to_string()))?;
        let m: Metadata =
            serde_saphyr::from_str(&text).map_err(|e| bad(format!("metadata.yaml: {e}")))?;
        let info = m.rosbag2_bagfile_information;
        if !info.storage_identifier.is_empty() && info.storage_identifier != "mcap" {
            return Err(bad(format!(
                "storage {:?}: only MCAP bags are read (ros2 bag convert makes one)",
                info.storage_identifier
            )));
        }
        let files: Vec<PathBuf> = info
            .relative_file_paths
            .iter()
            .map(|f| bag.join(f))
            .collect();
        if !files.is_empty() {
            return Ok(files);
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(bag)
        .map_err(|e| bad(e.to_string()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(bad("no .mcap file in the folder".into()));
    }
    Ok(files)
}

/// One message: topic, schema name, log time (ns), bytes.
struct Record<'a> {
    topic: &'a str,
    schema: &'a str,
    log_time: u64,
    data: &'a [u8],
}

/// Every message of a file, in file order; a damaged file ends the stream with an error.
fn for_each_message(
    path: &Path,
    bytes: &[u8],
    mut f: impl FnMut(Record<'_>) -> Result<(), Ros2Error>,
) -> Result<(), Ros2Error> {
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(Ros2Error::Bag {
            path: path.to_path_buf(),
            why: "not an MCAP file (no MCAP magic at its start)".into(),
        });
    }
    let stream = mcap::MessageStream::new(bytes).map_err(|e| Ros2Error::Bag {
        path: path.to_path_buf(),
        why: format!("not an MCAP file: {e}"),
    })?;
    for m in stream {
        let m = m.map_err(|e| Ros2Error::Bag {
            path: path.to_path_buf(),
            why: format!("damaged or truncated: {e}"),
        })?;
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        f(Record {
            topic: &m.channel.topic,
            schema,
            log_time: m.log_time,
            data: &m.data,
        })?;
    }
    Ok(())
}

fn read_bag_file(path: &Path) -> Result<Vec<u8>, Ros2Error> {
    ssmg_map::read_capped(path, MAX_BAG_BYTES).map_err(|e| Ros2Error::Bag {
        path: path.to_path_buf(),
        why: e.to_string(),
    })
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

/// What the first pass learns.
#[derive(Default)]
struct Index {
    tf: TfBuffer,
    info: Option<(CameraInfo, PinholeIntrinsics)>,
    color_stamps: Vec<f64>,
    seen: std::collections::BTreeSet<String>,
    first_ns: Option<u64>,
    last_ns: u64,
}

/// Builds a memory from a bag. `progress(done, total)` is called per depth image.
pub fn replay(
    bag: &Path,
    topics: &Topics,
    spec: GridSpec,
    config: MemoryConfig,
    mut progress: impl FnMut(u64, u64),
) -> Result<(Memory, ReplayStats), Ros2Error> {
    topics.validate()?;
    let started = Instant::now();
    let files = bag_files(bag)?;
    let mut stats = ReplayStats::default();
    let mut index = Index::default();
    let mut depth_total = 0u64;
    let blobs: Vec<(PathBuf, Vec<u8>)> = files
        .iter()
        .map(|f| read_bag_file(f).map(|b| (f.clone(), b)))
        .collect::<Result<_, _>>()?;
    for (path, bytes) in &blobs {
        for_each_message(path, bytes, |r| {
            if !index.seen.contains(r.topic) {
                index.seen.insert(r.topic.to_owned());
            }
            index.first_ns = Some(index.first_ns.map_or(r.log_time, |f| f.min(r.log_time)));
            index.last_ns = index.last_ns.max(r.log_time);
            first_pass(&r, topics, &mut index, &mut stats, &mut depth_total)
        })?;
    }
    for topic in [&topics.color, &topics.depth, &topics.camera_info] {
        if !index.seen.contains(topic.as_str()) {
            return Err(Ros2Error::Bag {
                path: bag.to_path_buf(),
                why: format!("no messages on {topic} (topics: {:?})", index.seen),
            });
        }
    }
    index.color_stamps.sort_by(f64::total_cmp);
    let mut memory = Memory::new(spec, config)?;
    let mut done = 0u64;
    for (path, bytes) in &blobs {
        for_each_message(path, bytes, |r| {
            if r.topic != topics.depth {
                return Ok(());
            }
            done += 1;
            progress(done, depth_total);
            match depth_frame(&r, topics, &index) {
                Ok(Some(frame)) => {
                    memory.occupancy_mut().integrate(&frame)?;
                    stats.frames += 1;
                    if stats.frames % 10 == 0 {
                        memory.refresh();
                    }
                }
                Ok(None) => stats.undecodable += 1,
                Err(_) => stats.skipped += 1,
            }
            Ok(())
        })?;
    }
    memory.refresh();
    stats.memory = MemoryFigures::of(&memory);
    stats.seconds = started.elapsed().as_secs_f64();
    stats.bag_seconds = index
        .first_ns
        .map_or(0.0, |f| (index.last_ns - f) as f64 * 1e-9);
    Ok((memory, stats))
}

fn first_pass(
    r: &Record<'_>,
    topics: &Topics,
    index: &mut Index,
    stats: &mut ReplayStats,
    depth_total: &mut u64,
) -> Result<(), Ros2Error> {
    let is_static = r.topic == topics.tf_static;
    if r.topic == topics.tf || is_static {
        expect_schema(r.topic, r.schema, TfMessage::NAME)?;
        match msg::decode::<TfMessage>(r.data) {
            Ok(m) => {
                for t in &m.transforms {
                    // A transform that is not rigid is dropped; frames that need it
                    // are skipped for want of a pose.
                    let _ = index.tf.insert(t, is_static);
                }
            }
            Err(_) => stats.undecodable += 1,
        }
    } else if !topics.odometry.is_empty() && r.topic == topics.odometry {
        expect_schema(r.topic, r.schema, Odometry::NAME)?;
        match msg::decode::<Odometry>(r.data) {
            Ok(m) => {
                let _ = index.tf.insert(&odometry_transform(&m), false);
            }
            Err(_) => stats.undecodable += 1,
        }
    } else if r.topic == topics.camera_info {
        expect_schema(r.topic, r.schema, CameraInfo::NAME)?;
        match msg::decode::<CameraInfo>(r.data) {
            Ok(info) => {
                if let Ok(k) = intrinsics_of(&info) {
                    index.info = Some((info, k));
                }
            }
            Err(_) => stats.undecodable += 1,
        }
    } else if r.topic == topics.color {
        expect_schema(r.topic, r.schema, Image::NAME)?;
        match msg::decode::<Image>(r.data) {
            Ok(img) if rgb_of(&img).is_ok() => index.color_stamps.push(img.header.stamp.seconds()),
            Ok(_) => {}
            Err(_) => stats.undecodable += 1,
        }
    } else if r.topic == topics.depth {
        expect_schema(r.topic, r.schema, Image::NAME)?;
        *depth_total += 1;
    }
    Ok(())
}

/// An odometry message as the transform it reports: its frame to its child (the base).
pub(crate) fn odometry_transform(m: &Odometry) -> TransformStamped {
    let p = &m.pose.pose;
    TransformStamped {
        header: m.header.clone(),
        child_frame_id: m.child_frame_id.clone(),
        transform: Transform {
            translation: Vector3 {
                x: p.position.x,
                y: p.position.y,
                z: p.position.z,
            },
            rotation: p.orientation.clone(),
        },
    }
}

/// The posed depth frame of one depth message: `Ok(None)` if it does not decode,
/// `Err` if it cannot be used.
fn depth_frame(
    r: &Record<'_>,
    topics: &Topics,
    index: &Index,
) -> Result<Option<DepthFrame>, String> {
    let Ok(img) = msg::decode::<Image>(r.data) else {
        return Ok(None);
    };
    let near = nearest(&index.color_stamps, img.header.stamp.seconds());
    let (_, k) = index.info.as_ref().ok_or("no camera info")?;
    posed_depth(&img, topics, &index.tf, k, near).map(Some)
}

/// A depth image as a posed frame: paired with the colour stamp `color_near` (nearest
/// its own), intrinsics `k` scaled to its size, posed by the chain from the fixed frame
/// to its frame at its stamp. Shared by replay and the live node.
pub(crate) fn posed_depth(
    img: &Image,
    topics: &Topics,
    tf: &TfBuffer,
    k: &PinholeIntrinsics,
    color_near: Option<f64>,
) -> Result<DepthFrame, String> {
    let stamp = img.header.stamp.seconds();
    if color_near.is_none_or(|c| (c - stamp).abs() > topics.sync_tolerance_s) {
        return Err("no colour image near its stamp".into());
    }
    let depth = depth_of(img)?;
    let k = if (k.width(), k.height()) == (depth.width(), depth.height()) {
        *k
    } else {
        // A resolution change keeps the field of view: scale the intrinsics.
        let (sx, sy) = (
            depth.width() as f32 / k.width() as f32,
            depth.height() as f32 / k.height() as f32,
        );
        PinholeIntrinsics::new(
            k.fx() * sx,
            k.fy() * sy,
            k.cx() * sx,
            k.cy() * sy,
            depth.width(),
            depth.height(),
        )
        .map_err(|e| e.to_string())?
    };
    let pose = tf
        .lookup(
            &topics.fixed_frame,
            &img.header.frame_id,
            &img.header.stamp,
            topics.tf_tolerance_s,
        )
        .map_err(|e| e.to_string())?;
    DepthFrame::new(depth, k, pose).map_err(|e| e.to_string())
}

pub(crate) fn nearest(sorted: &[f64], x: f64) -> Option<f64> {
    let i = sorted.partition_point(|&v| v < x);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| sorted.get(j).copied())
        .min_by(|a, b| (a - x).abs().total_cmp(&(b - x).abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_stamp_is_found_on_either_side() {
        let s = [1.0, 2.0, 3.0];
        assert_eq!(nearest(&s, 2.4), Some(2.0));
        assert_eq!(nearest(&s, 2.6), Some(3.0));
        assert_eq!(nearest(&s, -5.0), Some(1.0));
        assert_eq!(nearest(&s, 9.0), Some(3.0));
        assert_eq!(nearest(&[], 1.0), None);
    }

    #[test]
    fn a_camera_info_of_another_resolution_is_scaled_to_the_depth_image() {
        let stamp = crate::msg::Time { sec: 5, nanosec: 0 };
        let mut tf = TfBuffer::new();
        let t = TransformStamped {
            header: crate::msg::Header {
                stamp: stamp.clone(),
                frame_id: "odom".into(),
            },
            child_frame_id: "cam".into(),
            transform: Transform {
                rotation: crate::msg::Quaternion {
                    w: 1.0,
                    ..Default::default()
                },
                ..Default::default()
            },
        };
        tf.insert(&t, true).unwrap();
        let img = Image {
            header: crate::msg::Header {
                stamp,
                frame_id: "cam".into(),
            },
            height: 2,
            width: 4,
            encoding: "32FC1".into(),
            is_bigendian: 0,
            step: 16,
            data: crate::msg::Bytes([1.5f32; 8].iter().flat_map(|d| d.to_le_bytes()).collect()),
        };
        // Camera info for 8 x 4, the same field of view.
        let k = PinholeIntrinsics::new(6.0, 6.0, 4.0, 2.0, 8, 4).unwrap();
        let f = posed_depth(&img, &Topics::default(), &tf, &k, Some(5.0)).unwrap();
        let scaled = f.intrinsics();
        assert_eq!((scaled.width(), scaled.height()), (4, 2));
        assert!((scaled.fx() - 3.0).abs() < 1e-6 && (scaled.cx() - 2.0).abs() < 1e-6);
        // Without a colour partner near its stamp, the frame is not used.
        let e = posed_depth(&img, &Topics::default(), &tf, &k, Some(9.0)).unwrap_err();
        assert!(e.contains("colour"), "{e}");
    }

    #[test]
    fn a_missing_bag_and_bad_tolerances_are_named() {
        let e = bag_files(Path::new("/nonexistent/bag")).unwrap_err();
        assert!(e.to_string().contains("no such file or folder"), "{e}");
        let t = Topics {
            sync_tolerance_s: f64::NAN,
            ..Topics::default()
        };
        assert!(
            t.validate()
                .unwrap_err()
                .to_string()
                .contains("sync_tolerance_s")
        );
    }
}
