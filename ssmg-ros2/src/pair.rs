//! Pairing RGB-D streams into posed frames, one way for a bag and for the live node.
//!
//! A depth image is paired with the colour image nearest its stamp (within
//! `sync_tolerance_s`), the camera info in force at its stamp, and the pose of its
//! frame in the fixed frame by the transform chain at its stamp. It waits until that
//! is settled, until no message still to come (in stamp order) could change it, or
//! until it has waited `wait_s` in the stream's own time (a bag's log time, the node's
//! clock); then it becomes a [`PosedFrame`], or a [`Skip`] with its
//! [`SkipReason`]. Everything kept is bounded: a few colour images, a few camera
//! infos, at most [`MAX_PENDING`] depth images, the TF buffer's history.

use std::collections::VecDeque;
use std::fmt;

use serde::{Deserialize, Serialize};
use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::{DepthFrame, DepthImage, GridSpec, Observation, PinholeIntrinsics, RgbImage};
use ssmg_policy::Pose2;

use crate::Ros2Error;
use crate::convert::intrinsics_of;
use crate::detections::{BoxDetection, FrameDetections};
use crate::msg::{CameraInfo, Header, Odometry, Time, Transform, TransformStamped, Vector3};
use crate::replay::{DepthRange, Topics};
use crate::tf::TfBuffer;

/// Colour images (or their stamps) kept for pairing.
pub const COLOR_HISTORY: usize = 16;
/// Distinct camera infos kept (a camera that changes resolution has a few).
pub const INFO_HISTORY: usize = 16;
/// Depth images waiting at most; one more skips the oldest ([`SkipReason::Overrun`]).
pub const MAX_PENDING: usize = 64;

/// Why a depth image did not become a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
#[non_exhaustive]
pub enum SkipReason {
    /// No colour image within `sync_tolerance_s` of its stamp.
    NoColour,
    /// No camera info yet.
    NoCameraInfo,
    /// No transform chain from the fixed frame to its frame at its stamp.
    NoPose {
        /// Why not.
        why: String,
    },
    /// An encoding, a size or a layout that cannot be read.
    Unreadable {
        /// What is wrong.
        why: String,
    },
    /// More depth images waited than [`MAX_PENDING`]: the oldest was dropped.
    Overrun,
    /// The memory refused the frame (taken outside the map's extent).
    Refused {
        /// Why.
        why: String,
    },
}

impl SkipReason {
    /// A short name for counts and scripts.
    pub const fn tag(&self) -> &'static str {
        match self {
            Self::NoColour => "no_colour",
            Self::NoCameraInfo => "no_camera_info",
            Self::NoPose { .. } => "no_pose",
            Self::Unreadable { .. } => "unreadable",
            Self::Overrun => "overrun",
            Self::Refused { .. } => "refused",
        }
    }
}

impl fmt::Display for SkipReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoColour => f.write_str("no colour image near its stamp"),
            Self::NoCameraInfo => f.write_str("no camera info"),
            Self::NoPose { why } => write!(f, "no pose: {why}"),
            Self::Unreadable { why } => write!(f, "unreadable: {why}"),
            Self::Overrun => f.write_str("too many depth images waiting"),
            Self::Refused { why } => write!(f, "refused by the map: {why}"),
        }
    }
}

/// A depth image that did not become a frame: its stamp and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Skip {
    /// The image's stamp.
    pub stamp: Time,
    /// Why.
    pub reason: SkipReason,
}

impl fmt::Display for Skip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "depth image at {:.3} s skipped: {}",
            self.stamp.seconds(),
            self.reason
        )
    }
}

/// A depth image paired with its colour partner and posed.
#[derive(Debug, Clone)]
pub struct PosedFrame {
    /// The depth image's stamp.
    pub stamp: Time,
    /// Depth, intrinsics and the camera's pose in the fixed frame.
    pub frame: DepthFrame,
    /// The colour partner, when the pairer keeps colour images.
    pub rgb: Option<RgbImage>,
    /// The base in the fixed frame at the stamp (`None` without a chain to the base
    /// frame).
    pub base_in_world: Option<Pose2>,
    /// The detector's boxes for the stamp, when detections are read
    /// ([`FramePairer::with_detections`]).
    pub detections: FrameDetections,
}

impl PosedFrame {
    /// The stamp, seconds.
    pub fn stamp_s(&self) -> f64 {
        self.stamp.seconds()
    }

    /// Colour and posed depth, for a navigator (`None` without the colour image).
    pub fn observation(&self) -> Option<Observation> {
        self.rgb.clone().map(|rgb| Observation {
            rgb,
            frame: self.frame.clone(),
        })
    }
}

/// The memory made around a frame's camera, the node's and a replay's alike: a square
/// of `side` cells of `resolution_m` centred on the camera (its extent is measured
/// from there), reading every `depth.pixel_stride`-th pixel or the stride the frame's
/// camera needs ([`DepthRange::pixel_stride_for`]), in `fixed_frame`
/// ([`Memory::frame_id`]). A camera so far out that no grid
/// can hold it (1e308 m) is refused like any frame the map cannot take: the caller
/// skips the frame and tries again at the next.
pub fn memory_around(
    frame: &PosedFrame,
    resolution_m: f64,
    side: usize,
    mut config: MemoryConfig,
    depth: &DepthRange,
    fixed_frame: &str,
) -> Result<Memory, Skip> {
    let c = frame.frame.world_from_camera().translation.vector;
    config.occupancy.pixel_stride = depth.pixel_stride_for(frame.frame.intrinsics(), resolution_m);
    GridSpec::on_lattice(resolution_m, [c.x, c.y], side)
        .map_err(Ros2Error::from)
        .and_then(|spec| Memory::new(spec, config).map_err(Ros2Error::from))
        .map(|mut m| {
            m.set_frame_id(fixed_frame);
            m
        })
        .map_err(|e| Skip {
            stamp: frame.stamp.clone(),
            reason: SkipReason::Refused { why: e.to_string() },
        })
}

/// What [`FramePairer::poll`] decided.
#[derive(Debug, Clone)]
pub enum Paired {
    /// A frame.
    Frame(Box<PosedFrame>),
    /// A depth image skipped.
    Skipped(Skip),
}

/// A depth image read off a message: its header and the image, or why it cannot be
/// read (converted where the message was decoded, off the pairer's thread).
#[derive(Debug, Clone)]
pub struct DepthInput {
    /// Stamp and camera frame.
    pub header: Header,
    /// The depth in metres.
    pub image: Result<DepthImage, String>,
}

/// The pairer. Feed it the streams ([`Self::transform`], [`Self::camera_info`],
/// [`Self::colour`], [`Self::depth`]) and ask it for what is decided
/// ([`Self::poll`], [`Self::finish`] at the end of a stream).
#[derive(Debug, Clone)]
pub struct FramePairer {
    topics: Topics,
    keep_colour: bool,
    tf: TfBuffer,
    /// Camera infos by stamp, oldest first, consecutive equal ones merged.
    infos: VecDeque<(f64, PinholeIntrinsics)>,
    /// Colour stamps, sorted, with the images when kept.
    colours: VecDeque<(f64, Option<RgbImage>)>,
    newest_colour_s: f64,
    /// Depth images waiting, with when they arrived on the stream's clock.
    pending: VecDeque<(f64, DepthInput)>,
    /// Detection arrays, when read.
    detections: Option<DetectionQueue>,
}

/// Detection arrays by stamp, oldest first, and how long a frame waits for its own.
#[derive(Debug, Clone)]
struct DetectionQueue {
    wait_s: f64,
    /// Stamp, boxes, and whether a frame took them.
    arrays: VecDeque<(f64, Vec<BoxDetection>, std::cell::Cell<bool>)>,
    newest_s: f64,
}

/// Detection arrays kept for pairing.
pub const DETECTION_HISTORY: usize = 32;

impl FramePairer {
    /// A pairer for `topics`' frames and tolerances; `keep_colour` keeps the colour
    /// images for the frames (a navigator needs them, a map does not).
    pub fn new(topics: Topics, keep_colour: bool) -> Self {
        let mut tf = TfBuffer::new();
        for t in &topics.static_transforms {
            // Checked by `Topics::validate`; one the buffer refuses all the same (a
            // config never validated) is left out, and the frames it would have posed
            // are skipped with their reason.
            let _ = tf.insert(&t.message(), true);
        }
        Self {
            topics,
            keep_colour,
            tf,
            infos: VecDeque::new(),
            colours: VecDeque::new(),
            newest_colour_s: f64::NEG_INFINITY,
            pending: VecDeque::new(),
            detections: None,
        }
    }

    /// Pairs each frame with the detection array of its stamp too: a frame waits for
    /// it at most `wait_s` on the stream's clock (once the rest is settled), then goes
    /// on without ([`FrameDetections::Missing`]).
    #[must_use]
    pub fn with_detections(mut self, wait_s: f64) -> Self {
        self.detections = Some(DetectionQueue {
            wait_s,
            arrays: VecDeque::new(),
            newest_s: f64::NEG_INFINITY,
        });
        self
    }

    /// A detector's boxes for the image stamped `stamp` (ignored when detections are
    /// not read). Returns the stamp of an older array this one pushed out of the
    /// history without any frame having taken it: its stamp matched no depth image (a
    /// detector stamping with its own clock, or a frame that was skipped).
    pub fn detections(&mut self, stamp: &Time, boxes: Vec<BoxDetection>) -> Option<Time> {
        let q = self.detections.as_mut()?;
        let s = stamp.seconds();
        let at = q.arrays.partition_point(|(t, _, _)| *t < s);
        q.arrays.insert(at, (s, boxes, std::cell::Cell::new(false)));
        q.newest_s = q.newest_s.max(s);
        if q.arrays.len() > DETECTION_HISTORY {
            let (t, _, taken) = q.arrays.pop_front()?;
            return (!taken.get()).then(|| Time::from_seconds(t));
        }
        None
    }

    /// The topics and tolerances it pairs by.
    pub const fn topics(&self) -> &Topics {
        &self.topics
    }

    /// The transforms known.
    pub const fn tf(&self) -> &TfBuffer {
        &self.tf
    }

    /// A transform from `/tf` or `/tf_static`.
    pub fn transform(&mut self, t: &TransformStamped, is_static: bool) -> Result<(), Ros2Error> {
        self.tf.insert(t, is_static)
    }

    /// An odometry message, as the transform it reports.
    pub fn odometry(&mut self, m: &Odometry) -> Result<(), Ros2Error> {
        self.tf.insert(&odometry_transform(m), false)
    }

    /// A camera info; one that is not a pinhole camera ssmg can use is refused.
    pub fn camera_info(&mut self, info: &CameraInfo) -> Result<(), String> {
        let k = intrinsics_of(info)?;
        let s = info.header.stamp.seconds();
        if self.infos.back().is_some_and(|(_, last)| *last == k) {
            return Ok(());
        }
        let at = self.infos.partition_point(|(t, _)| *t <= s);
        self.infos.insert(at, (s, k));
        if self.infos.len() > INFO_HISTORY {
            self.infos.pop_front();
        }
        Ok(())
    }

    /// A colour image that reads (`rgb`, or `None` for only its stamp when colour is
    /// not kept).
    pub fn colour(&mut self, stamp: &Time, rgb: Option<RgbImage>) {
        let s = stamp.seconds();
        let at = self.colours.partition_point(|(t, _)| *t < s);
        let rgb = if self.keep_colour { rgb } else { None };
        self.colours.insert(at, (s, rgb));
        if self.colours.len() > COLOR_HISTORY {
            self.colours.pop_front();
        }
        self.newest_colour_s = self.newest_colour_s.max(s);
    }

    /// Whether colour images are kept for the frames.
    pub const fn keeps_colour(&self) -> bool {
        self.keep_colour
    }

    /// A depth image, arrived at `clock_s` on the stream's clock. Returns the image it
    /// pushed out if too many were waiting.
    pub fn depth(&mut self, depth: DepthInput, clock_s: f64) -> Option<Skip> {
        self.pending.push_back((clock_s, depth));
        (self.pending.len() > MAX_PENDING)
            .then(|| self.pending.pop_front())
            .flatten()
            .map(|(_, d)| Skip {
                stamp: d.header.stamp,
                reason: SkipReason::Overrun,
            })
    }

    /// Depth images waiting.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Decides every waiting depth image that is settled or has waited `wait_s` by
    /// `clock_s`, in arrival order, into `out`.
    pub fn poll(&mut self, clock_s: f64, out: &mut Vec<Paired>) {
        let wait = self.topics.wait_s;
        let detections_wait = self.detections.as_ref().map_or(0.0, |q| q.wait_s);
        let mut keep = VecDeque::with_capacity(self.pending.len());
        while let Some((arrived, d)) = self.pending.pop_front() {
            let waited = clock_s - arrived;
            let base = self.base_settled(&d.header);
            if waited >= wait
                || (base && (self.detections_settled(&d.header) || waited >= detections_wait))
            {
                out.push(self.decide(d));
            } else {
                keep.push_back((arrived, d));
            }
        }
        self.pending = keep;
    }

    /// Decides every waiting depth image with what there is: the end of a stream.
    pub fn finish(&mut self, out: &mut Vec<Paired>) {
        while let Some((_, d)) = self.pending.pop_front() {
            out.push(self.decide(d));
        }
    }

    /// Whether no detection array still to come could be the depth image's: its own
    /// arrived, or a later one did (a detector answers in order).
    fn detections_settled(&self, header: &Header) -> bool {
        let Some(q) = &self.detections else {
            return true;
        };
        let s = header.stamp.seconds();
        let tol = self.topics.sync_tolerance_s;
        q.newest_s > s + tol || q.arrays.iter().any(|(t, _, _)| (t - s).abs() <= tol)
    }

    /// The detections of the image stamped `s`.
    fn detections_at(&self, s: f64) -> FrameDetections {
        let Some(q) = &self.detections else {
            return FrameDetections::NotRead;
        };
        let tol = self.topics.sync_tolerance_s;
        q.arrays
            .iter()
            .filter(|(t, _, _)| (t - s).abs() <= tol)
            .min_by(|a, b| (a.0 - s).abs().total_cmp(&(b.0 - s).abs()))
            .map_or(FrameDetections::Missing, |(_, b, taken)| {
                taken.set(true);
                FrameDetections::Boxes(b.clone())
            })
    }

    /// Whether nothing still to come could change the depth image's colour partner,
    /// camera info and pose.
    fn base_settled(&self, header: &Header) -> bool {
        let s = header.stamp.seconds();
        let colour = self.newest_colour_s >= s;
        colour
            && !self.infos.is_empty()
            && self
                .tf
                .settled(&self.topics.fixed_frame, &header.frame_id, &header.stamp)
    }

    /// The camera info in force at `s`: the last before it, else the first.
    fn info_at(&self, s: f64) -> Option<&PinholeIntrinsics> {
        let i = self.infos.partition_point(|(t, _)| *t <= s);
        self.infos.get(i.saturating_sub(1)).map(|(_, k)| k)
    }

    fn decide(&self, d: DepthInput) -> Paired {
        let stamp = d.header.stamp.clone();
        match self.pose(d) {
            Ok(frame) => Paired::Frame(Box::new(frame)),
            Err(reason) => Paired::Skipped(Skip { stamp, reason }),
        }
    }

    fn pose(&self, d: DepthInput) -> Result<PosedFrame, SkipReason> {
        let depth = d.image.map_err(|why| SkipReason::Unreadable { why })?;
        let s = d.header.stamp.seconds();
        let tol = self.topics.sync_tolerance_s;
        let colour = self
            .colours
            .iter()
            .filter(|(t, _)| (t - s).abs() <= tol)
            .min_by(|a, b| (a.0 - s).abs().total_cmp(&(b.0 - s).abs()))
            .ok_or(SkipReason::NoColour)?;
        let k = self.info_at(s).ok_or(SkipReason::NoCameraInfo)?;
        let k = scaled_to(k, &depth).map_err(|why| SkipReason::Unreadable { why })?;
        let t = &self.topics;
        let pose = self
            .tf
            .lookup(
                &t.fixed_frame,
                &d.header.frame_id,
                &d.header.stamp,
                t.tf_tolerance_s,
            )
            .map_err(|e| SkipReason::NoPose { why: e.to_string() })?;
        let frame = DepthFrame::new(depth, k, pose)
            .map_err(|e| SkipReason::Unreadable { why: e.to_string() })?;
        Ok(PosedFrame {
            detections: self.detections_at(s),
            base_in_world: self.base_pose(&d.header.stamp),
            stamp: d.header.stamp,
            frame,
            rgb: colour.1.clone(),
        })
    }

    /// The base's planar pose in the fixed frame at `stamp`, from TF.
    pub fn base_pose(&self, stamp: &Time) -> Option<Pose2> {
        let t = &self.topics;
        let iso = self
            .tf
            .lookup(&t.fixed_frame, &t.base_frame, stamp, t.tf_tolerance_s)
            .ok()?;
        let m = iso.rotation.to_rotation_matrix();
        let yaw = m[(1, 0)].atan2(m[(0, 0)]);
        let p = Pose2::new(iso.translation.x, iso.translation.y, yaw);
        p.is_finite().then_some(p)
    }
}

/// Intrinsics `k` for an image of the depth's size: a resolution change keeps the
/// field of view, so the intrinsics scale.
fn scaled_to(k: &PinholeIntrinsics, depth: &DepthImage) -> Result<PinholeIntrinsics, String> {
    if (k.width(), k.height()) == (depth.width(), depth.height()) {
        return Ok(*k);
    }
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
    .map_err(|e| e.to_string())
}

/// An odometry message as the transform it reports: its frame to its child (the base).
pub fn odometry_transform(m: &Odometry) -> TransformStamped {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::transform_of;
    use crate::msg::Quaternion;

    fn header(sec: i32, nanosec: u32, frame: &str) -> Header {
        Header {
            stamp: Time { sec, nanosec },
            frame_id: frame.into(),
        }
    }

    fn pairer() -> FramePairer {
        let mut p = FramePairer::new(Topics::default(), false);
        let cam = TransformStamped {
            header: header(0, 0, "base_link"),
            child_frame_id: "cam".into(),
            transform: transform_of(&crate::convert::base_from_optical(1.0)),
        };
        p.transform(&cam, true).unwrap();
        let k = PinholeIntrinsics::from_hfov(8, 6, 1.2).unwrap();
        p.camera_info(&crate::convert::camera_info_of(&k, header(0, 0, "cam")))
            .unwrap();
        p
    }

    fn odom(p: &mut FramePairer, sec: i32, nanosec: u32, x: f64) {
        let t = TransformStamped {
            header: header(sec, nanosec, "odom"),
            child_frame_id: "base_link".into(),
            transform: Transform {
                translation: Vector3 { x, y: 0.0, z: 0.0 },
                rotation: Quaternion {
                    w: 1.0,
                    ..Quaternion::default()
                },
            },
        };
        p.transform(&t, false).unwrap();
    }

    fn depth(sec: i32, nanosec: u32) -> DepthInput {
        DepthInput {
            header: header(sec, nanosec, "cam"),
            image: DepthImage::new(8, 6, vec![2.0; 48]).map_err(|e| e.to_string()),
        }
    }

    #[test]
    fn a_depth_image_waits_until_a_later_transform_settles_its_pose() {
        let mut p = pairer();
        let mut out = Vec::new();
        odom(&mut p, 10, 0, 1.0);
        p.colour(
            &Time {
                sec: 10,
                nanosec: 50_000_000,
            },
            None,
        );
        p.depth(depth(10, 40_000_000), 0.0);
        p.poll(0.01, &mut out);
        assert!(out.is_empty(), "decided before a transform after its stamp");
        odom(&mut p, 10, 80_000_000, 3.0);
        p.poll(0.02, &mut out);
        let [Paired::Frame(f)] = out.as_slice() else {
            panic!("{out:?}");
        };
        // Interpolated half way: the base at x = 2.
        let x = f.frame.world_from_camera().translation.vector.x;
        assert!((x - 2.0).abs() < 1e-9, "{x}");
        assert_eq!(f.base_in_world.map(|b| b.x_m), Some(2.0));
    }

    #[test]
    fn a_frame_takes_the_detections_of_its_stamp_or_goes_on_without_them() {
        let mut p = pairer().with_detections(0.2);
        let mut out = Vec::new();
        let t = |nanosec| Time { sec: 10, nanosec };
        for k in 0..10 {
            odom(&mut p, 10, k * 100_000_000, 1.0);
        }
        odom(&mut p, 11, 0, 1.0);
        let cup = BoxDetection {
            category: "cup".into(),
            score: 0.9,
            edges_px: [1.0, 1.0, 4.0, 4.0],
        };
        for n in [100_000_000, 300_000_000, 500_000_000] {
            p.colour(&t(n), None);
        }
        // The first frame's array comes after it: the frame waits for it.
        p.depth(depth(10, 100_000_000), 0.0);
        p.poll(0.05, &mut out);
        assert!(out.is_empty(), "{out:?}");
        p.detections(&t(100_000_000), vec![cup.clone()]);
        p.poll(0.06, &mut out);
        // The second's never comes: it goes on without after 0.2 s.
        p.depth(depth(10, 300_000_000), 0.1);
        p.poll(0.2, &mut out);
        assert_eq!(out.len(), 1);
        p.poll(0.31, &mut out);
        // The third's is overtaken by a later array: decided at once, without.
        p.depth(depth(10, 500_000_000), 0.4);
        p.detections(&t(700_000_000), Vec::new());
        p.poll(0.41, &mut out);
        let got: Vec<FrameDetections> = out
            .iter()
            .map(|o| match o {
                Paired::Frame(f) => f.detections.clone(),
                Paired::Skipped(s) => panic!("{s}"),
            })
            .collect();
        assert_eq!(
            got,
            [
                FrameDetections::Boxes(vec![cup]),
                FrameDetections::Missing,
                FrameDetections::Missing
            ]
        );
        // Arrays no frame took are said as they leave the history: the one at 0.7 s,
        // then none for the first (taken) nor for those that still may be.
        let mut gone = Vec::new();
        for k in 0..DETECTION_HISTORY as u32 {
            gone.extend(p.detections(
                &Time {
                    sec: 20,
                    nanosec: k,
                },
                Vec::new(),
            ));
        }
        let s = |t: &Time| t.seconds();
        assert_eq!(gone.len(), 1, "{gone:?}");
        assert!((s(&gone[0]) - 10.7).abs() < 1e-6, "{gone:?}");
        // Without a detection stream, frames say so.
        let mut q = pairer();
        q.detections(&t(100_000_000), Vec::new());
        odom(&mut q, 10, 0, 1.0);
        odom(&mut q, 11, 0, 1.0);
        q.colour(&t(100_000_000), None);
        q.depth(depth(10, 100_000_000), 0.0);
        let mut out = Vec::new();
        q.poll(0.0, &mut out);
        let [Paired::Frame(f)] = out.as_slice() else {
            panic!("{out:?}");
        };
        assert_eq!(f.detections, FrameDetections::NotRead);
    }

    #[test]
    fn what_cannot_be_paired_is_skipped_with_its_reason_once_it_has_waited() {
        let mut p = pairer();
        let mut out = Vec::new();
        odom(&mut p, 10, 0, 1.0);
        odom(&mut p, 11, 0, 1.0);
        p.depth(depth(10, 500_000_000), 0.0);
        p.poll(0.5, &mut out);
        assert!(out.is_empty());
        p.poll(1.0, &mut out);
        let [Paired::Skipped(s)] = out.as_slice() else {
            panic!("{out:?}");
        };
        assert_eq!(s.reason, SkipReason::NoColour);
        assert_eq!(s.reason.tag(), "no_colour");
        assert!(
            s.to_string().contains("at 10.500 s skipped: no colour"),
            "{s}"
        );
        // A frame of another camera frame has no chain.
        p.colour(
            &Time {
                sec: 12,
                nanosec: 0,
            },
            None,
        );
        let mut d = depth(12, 0);
        d.header.frame_id = "elsewhere".into();
        p.depth(d, 2.0);
        let mut out = Vec::new();
        p.finish(&mut out);
        assert!(matches!(
            &out[0],
            Paired::Skipped(Skip {
                reason: SkipReason::NoPose { .. },
                ..
            })
        ));
    }

    #[test]
    fn the_camera_info_in_force_at_a_frames_stamp_is_used() {
        let mut p = pairer();
        let wide = PinholeIntrinsics::from_hfov(8, 6, 1.6).unwrap();
        p.camera_info(&crate::convert::camera_info_of(&wide, header(20, 0, "cam")))
            .unwrap();
        for (sec, want) in [(15, 1.2f32), (25, 1.6)] {
            odom(&mut p, sec, 0, 0.0);
            p.colour(&Time { sec, nanosec: 0 }, None);
            p.depth(depth(sec, 0), f64::from(sec));
            let mut out = Vec::new();
            p.poll(f64::from(sec), &mut out);
            let [Paired::Frame(f)] = out.as_slice() else {
                panic!("{out:?}");
            };
            assert!((f.frame.intrinsics().hfov_rad() - want).abs() < 1e-5);
        }
    }

    #[test]
    fn a_camera_info_of_another_resolution_is_scaled_to_the_depth_image() {
        let mut p = pairer();
        // Camera info for 16 x 12 with the same field of view as the 8 x 6 depth.
        let k = PinholeIntrinsics::new(12.0, 12.0, 8.0, 6.0, 16, 12).unwrap();
        p.camera_info(&crate::convert::camera_info_of(&k, header(1, 0, "cam")))
            .unwrap();
        odom(&mut p, 5, 0, 0.0);
        p.colour(&Time { sec: 5, nanosec: 0 }, None);
        p.depth(depth(5, 0), 0.0);
        let mut out = Vec::new();
        p.poll(0.0, &mut out);
        let [Paired::Frame(f)] = out.as_slice() else {
            panic!("{out:?}");
        };
        let scaled = f.frame.intrinsics();
        assert_eq!((scaled.width(), scaled.height()), (8, 6));
        assert!((scaled.fx() - 6.0).abs() < 1e-6 && (scaled.cx() - 4.0).abs() < 1e-6);
    }

    #[test]
    fn too_many_waiting_images_push_the_oldest_out() {
        let mut p = pairer();
        let mut pushed = Vec::new();
        for i in 0..=MAX_PENDING {
            pushed.extend(p.depth(depth(1, i as u32), 0.0));
        }
        assert_eq!(pushed.len(), 1);
        assert_eq!(pushed[0].reason, SkipReason::Overrun);
        assert_eq!(p.pending(), MAX_PENDING);
    }
}
