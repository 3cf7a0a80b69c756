//! The object map: 3D object instances fused from 2D detections and depth.
//!
//! A detection's mask is eroded (so depth from the background at the mask's edge does
//! not leak in), back-projected, voxel-downsampled, and only its largest connected
//! voxel cluster is kept (outliers from mask errors are usually detached). The
//! detection then joins every instance of its category that has a member detection
//! whose box overlaps its own by at least `min_overlap` (intersection volume over the
//! smaller volume); when it bridges several instances they merge. Because membership is
//! decided against member boxes, not against a growing union, the instances are the
//! connected components of the overlap relation: fusing the same detections in any
//! order gives the same instances.
//!
//! The instance type and the fusion that builds it stay in this file: they share the
//! instance's private invariants (member boxes, voxel set, views best first, the alias
//! table of merged ids). The masks ([`mask`]), the clustering of points ([`cluster`]) and
//! the box geometry ([`geometry`]) are their own files.

use std::collections::{BTreeMap, BTreeSet};

use glam::Vec3;
use nalgebra::{Isometry3, Matrix3, Point2};
use serde::{Deserialize, Serialize};

use crate::{DepthFrame, DepthReading, MapError};

mod cluster;
mod geometry;
mod mask;

use cluster::largest_cluster;
#[cfg(test)]
use cluster::sparse_largest_cluster;
pub use geometry::{Aabb3, OrientedBox};
pub use mask::{InstanceMask, PixelBox};
use mask::{erode, mask_window};

/// Stable handle of an object instance. A merged instance's handle keeps resolving to
/// the instance it merged into ([`ObjectMap::resolve`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ObjectId(pub u32);

impl std::fmt::Display for ObjectId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// One 2D detection: box, score, category and instance mask.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    /// Bounding box in pixels.
    pub bbox: PixelBox,
    /// Detector confidence, in [0, 1].
    pub score: f32,
    /// Category name, e.g. `"towel"`.
    pub category: String,
    /// Instance mask, the size of the depth image.
    pub mask: InstanceMask,
}

/// One stored view of an object: where the camera was, what was said about it, how
/// confident the detector was, and optionally the picture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectView {
    /// The camera pose the object was seen from.
    pub world_from_camera: Isometry3<f64>,
    /// A caption of the view.
    pub caption: String,
    /// The detection score of this view.
    pub score: f32,
    /// The image (PNG bytes), if kept.
    pub image_png: Option<Vec<u8>>,
}

impl ObjectView {
    /// Total order used to keep the best views: higher score first, then a content
    /// tie-break so the kept set never depends on arrival order.
    fn rank_cmp(a: &Self, b: &Self) -> std::cmp::Ordering {
        b.score
            .total_cmp(&a.score)
            .then_with(|| a.caption.cmp(&b.caption))
            .then_with(|| {
                let ta = a.world_from_camera.translation.vector;
                let tb = b.world_from_camera.translation.vector;
                ta.x.total_cmp(&tb.x)
                    .then(ta.y.total_cmp(&tb.y))
                    .then(ta.z.total_cmp(&tb.z))
            })
            .then_with(|| a.image_png.cmp(&b.image_png))
    }
}

/// A fused 3D object instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectInstance {
    id: ObjectId,
    category: String,
    voxel_m: f32,
    voxels: BTreeSet<[i32; 3]>,
    member_boxes: Vec<Aabb3>,
    views: Vec<ObjectView>,
    detections: u32,
    centroid: Vec3,
    aabb: Aabb3,
}

impl ObjectInstance {
    /// The handle.
    pub const fn id(&self) -> ObjectId {
        self.id
    }
    /// The category.
    pub fn category(&self) -> &str {
        &self.category
    }
    /// The kept views (at most `max_views`): the best view of each distinct caption,
    /// best first, then repeats of a caption, best first.
    pub fn views(&self) -> &[ObjectView] {
        &self.views
    }
    /// The highest-score view.
    pub fn best_view(&self) -> Option<&ObjectView> {
        self.views.first()
    }
    /// How many detections fused into this instance.
    pub const fn detections(&self) -> u32 {
        self.detections
    }
    /// The centroid on the floor plane (world x, y), where a robot heads for.
    pub fn centroid_xy(&self) -> Point2<f64> {
        let c = self.centroid();
        Point2::new(f64::from(c.x), f64::from(c.y))
    }
    /// A digest of the kept views' captions and scores: it changes when a view is
    /// added, replaced or re-captioned, so a verdict on the views can be kept until
    /// then. Stable within one process, not across builds (never persist it).
    pub fn views_digest(&self) -> u64 {
        self.digest_of_views(true)
    }
    /// A digest of the kept views' captions alone, in order: it changes when a
    /// caption is added, replaced or changed, not when a view of the same caption
    /// scores better. Stable within one process, not across builds.
    pub fn captions_digest(&self) -> u64 {
        self.digest_of_views(false)
    }
    fn digest_of_views(&self, with_scores: bool) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::hash::DefaultHasher::new();
        for v in &self.views {
            v.caption.hash(&mut h);
            if with_scores {
                v.score.to_bits().hash(&mut h);
            }
        }
        h.finish()
    }
    /// Mean of the voxel centres.
    pub const fn centroid(&self) -> Vec3 {
        self.centroid
    }
    /// Axis-aligned bounds of the voxels.
    pub const fn aabb(&self) -> Aabb3 {
        self.aabb
    }
    /// The boxes of the detections that formed the instance.
    pub fn member_boxes(&self) -> &[Aabb3] {
        &self.member_boxes
    }
    /// The object's points (voxel centres), in a fixed order.
    pub fn points(&self) -> impl Iterator<Item = Vec3> + '_ {
        let s = self.voxel_m;
        self.voxels
            .iter()
            .map(move |k| (Vec3::new(k[0] as f32, k[1] as f32, k[2] as f32) + 0.5) * s)
    }
    /// Number of voxels.
    pub fn voxel_count(&self) -> usize {
        self.voxels.len()
    }

    /// The oriented box from PCA of the points (eigenvectors of their covariance).
    /// `None` if the covariance is not finite or the eigen-solver does not converge.
    pub fn oriented_box(&self) -> Option<OrientedBox> {
        let n = self.voxels.len().max(1) as f64;
        let c = self.centroid;
        let mut cov = [[0f64; 3]; 3];
        for p in self.points() {
            let d = [
                f64::from(p.x - c.x),
                f64::from(p.y - c.y),
                f64::from(p.z - c.z),
            ];
            for (i, row) in cov.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v += d[i] * d[j] / n;
                }
            }
        }
        if cov.iter().flatten().any(|v| !v.is_finite()) {
            return None;
        }
        let m = Matrix3::from_fn(|i, j| cov[i][j]);
        let evd = m.try_symmetric_eigen(1e-12, 1000)?;
        let u = evd.eigenvectors;
        // The eigenvalues come unsorted: the largest spread first.
        let mut by_spread = [0usize, 1, 2];
        by_spread.sort_by(|&a, &b| evd.eigenvalues[b].total_cmp(&evd.eigenvalues[a]));
        let axes = by_spread.map(|j| {
            Vec3::new(u[(0, j)] as f32, u[(1, j)] as f32, u[(2, j)] as f32).normalize_or_zero()
        });
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for p in self.points() {
            let d = p - c;
            let q = Vec3::new(d.dot(axes[0]), d.dot(axes[1]), d.dot(axes[2]));
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let half_voxel = Vec3::splat(self.voxel_m / 2.0);
        let mid = (lo + hi) / 2.0;
        Some(OrientedBox {
            center: c + axes[0] * mid.x + axes[1] * mid.y + axes[2] * mid.z,
            axes,
            half_extents: (hi - lo) / 2.0 + half_voxel,
        })
    }

    fn refresh(&mut self, max_views: usize) {
        keep_views(&mut self.views, max_views);
        let sum = self.voxels.iter().fold(glam::DVec3::ZERO, |acc, k| {
            acc + glam::DVec3::new(f64::from(k[0]), f64::from(k[1]), f64::from(k[2]))
        });
        let n = self.voxels.len().max(1) as f64;
        let s = f64::from(self.voxel_m);
        self.centroid = ((sum / n + 0.5) * s).as_vec3();
        self.aabb = Aabb3::of_voxels(&self.voxels, self.voxel_m);
    }
}

/// Keeps at most `max_views` of `views`: the best view of each distinct caption first,
/// best first, then the best of the repeats. A repeated caption tells a reasoner that
/// reads captions nothing new, and close views, which score highest, are the ones
/// whose captions name neither the room nor the objects around: kept by score alone,
/// three close views of one caption would crowd out the view from across the room
/// that says where the object is. The kept set is a function of every view seen,
/// whatever their order (the proptest `detection_order_does_not_change_the_instances`).
fn keep_views(views: &mut Vec<ObjectView>, max_views: usize) {
    views.sort_by(ObjectView::rank_cmp);
    let repeats: Vec<bool> = (0..views.len())
        .map(|i| views[..i].iter().any(|v| v.caption == views[i].caption))
        .collect();
    let mut tagged: Vec<(bool, ObjectView)> = repeats.into_iter().zip(views.drain(..)).collect();
    // Stable: each group keeps the rank order.
    tagged.sort_by_key(|(repeat, _)| *repeat);
    views.extend(tagged.into_iter().map(|(_, v)| v).take(max_views));
}

/// Parameters of [`ObjectMap`].
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectMapConfig {
    /// Views kept per instance (K): distinct captions first, each by its best view
    /// ([`ObjectInstance::views`]).
    pub max_views: usize,
    /// Overlap (intersection over the smaller volume) needed to fuse.
    pub min_overlap: f32,
    /// Voxel edge for downsampling and clustering, metres.
    pub voxel_m: f32,
    /// Mask erosion radius, pixels.
    pub mask_erosion_px: usize,
    /// Detections with fewer valid depth points are skipped.
    pub min_points: usize,
    /// At most about this many mask pixels are back-projected: larger masks are
    /// sampled on an even pixel lattice (a near object has hundreds of pixels per
    /// voxel, so sampling loses nothing at the voxel size).
    pub max_points: usize,
    /// Depth valid range, metres.
    pub min_depth_m: f32,
    /// Depth valid range, metres.
    pub max_depth_m: f32,
}

impl Default for ObjectMapConfig {
    fn default() -> Self {
        Self {
            max_views: 3,
            min_overlap: 0.2,
            voxel_m: 0.05,
            mask_erosion_px: 2,
            min_points: 20,
            max_points: 4096,
            min_depth_m: 0.5,
            max_depth_m: 5.0,
        }
    }
}

/// What [`ObjectMap::fuse_detection`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FuseOutcome {
    /// A new instance.
    Created(ObjectId),
    /// Fused into one existing instance.
    Updated(ObjectId),
    /// Bridged several instances, which merged into `into`.
    Merged {
        /// The surviving instance.
        into: ObjectId,
        /// Instances merged away (their ids now resolve to `into`).
        absorbed: Vec<ObjectId>,
    },
    /// Not fused.
    Skipped(SkipReason),
}

/// Why a detection was not fused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkipReason {
    /// The mask has no pixels.
    EmptyMask,
    /// Too few mask pixels with valid depth.
    TooFewPoints {
        /// Valid points found.
        points: usize,
    },
}

/// The map of object instances.
///
/// ```
/// use ssmg_map::{ObjectMap, ObjectMapConfig, ObjectView, FuseOutcome};
/// use glam::Vec3;
/// let mut objects = ObjectMap::new(ObjectMapConfig::default())?;
/// let cube: Vec<Vec3> = (0..1000).map(|i| Vec3::new((i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32) * 0.03).collect();
/// let view = ObjectView { world_from_camera: nalgebra::Isometry3::identity(), caption: "a red chair".into(), score: 0.9, image_png: None };
/// let FuseOutcome::Created(id) = objects.fuse_points("chair", &cube, view.clone())? else { unreachable!() };
/// assert_eq!(objects.fuse_points("chair", &cube, view)?, FuseOutcome::Updated(id));
/// assert_eq!(objects.get(id).unwrap().detections(), 2);
/// # Ok::<(), ssmg_map::MapError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectMap {
    config: ObjectMapConfig,
    objects: BTreeMap<ObjectId, ObjectInstance>,
    aliases: BTreeMap<ObjectId, ObjectId>,
    next_id: u32,
}

impl ObjectMap {
    /// An empty map.
    pub fn new(config: ObjectMapConfig) -> Result<Self, MapError> {
        let c = &config;
        let rules = [
            ("max_views", c.max_views >= 1, "at least 1"),
            (
                "min_overlap",
                (0.0..=1.0).contains(&c.min_overlap),
                "0 to 1",
            ),
            (
                "voxel_m",
                c.voxel_m.is_finite() && c.voxel_m > 0.0,
                "finite and above 0",
            ),
            (
                "max_points",
                c.max_points >= c.min_points,
                "at least min_points",
            ),
            (
                "min_depth_m",
                c.min_depth_m.is_finite()
                    && c.max_depth_m.is_finite()
                    && c.min_depth_m < c.max_depth_m,
                "finite and below a finite max_depth_m",
            ),
        ];
        if let Some((field, _, rule)) = rules.into_iter().find(|r| !r.1) {
            return Err(MapError::invalid(
                "object map config",
                format!("{field} must be {rule}"),
            ));
        }
        Ok(Self {
            config,
            objects: BTreeMap::new(),
            aliases: BTreeMap::new(),
            next_id: 0,
        })
    }

    /// The parameters.
    pub const fn config(&self) -> &ObjectMapConfig {
        &self.config
    }

    /// Number of instances.
    pub fn len(&self) -> usize {
        self.objects.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.objects.is_empty()
    }

    /// Instances in id order.
    pub fn iter(&self) -> impl Iterator<Item = &ObjectInstance> {
        self.objects.values()
    }

    /// Instances of a category.
    pub fn of_category<'a>(
        &'a self,
        category: &'a str,
    ) -> impl Iterator<Item = &'a ObjectInstance> {
        self.objects
            .values()
            .filter(move |o| o.category == category)
    }

    /// The live id a handle refers to (itself, or the instance it merged into).
    pub fn resolve(&self, id: ObjectId) -> Option<ObjectId> {
        if self.objects.contains_key(&id) {
            return Some(id);
        }
        self.aliases.get(&id).copied()
    }

    /// The instance a handle refers to.
    pub fn get(&self, id: ObjectId) -> Option<&ObjectInstance> {
        self.resolve(id).and_then(|id| self.objects.get(&id))
    }

    /// The instance of another category that holds at least `min_shared` (0 to 1) of
    /// `id`'s voxels and was detected at least `min_ratio` times as often, the most
    /// detected such one: where a detector now and then confuses two categories, the
    /// confused label makes an instance of its own on the same voxels (a shelf seen 40
    /// times as a shelf and twice as a bookshelf), and the votes tell which label the
    /// object has. `None` when no instance outvotes it (or `id` is unknown).
    ///
    /// ```
    /// use glam::Vec3;
    /// use nalgebra::Isometry3;
    /// use ssmg_map::{FuseOutcome, ObjectMap, ObjectMapConfig, ObjectView};
    ///
    /// let mut map = ObjectMap::new(ObjectMapConfig::default())?;
    /// let points: Vec<Vec3> = (0..216)
    ///     .map(|i| Vec3::new((i % 6) as f32, (i / 6 % 6) as f32, (i / 36) as f32) * 0.04)
    ///     .collect();
    /// let view = || ObjectView {
    ///     world_from_camera: Isometry3::identity(),
    ///     caption: String::new(),
    ///     score: 0.5,
    ///     image_png: None,
    /// };
    /// for _ in 0..6 {
    ///     map.fuse_points("shelf", &points, view())?;
    /// }
    /// let FuseOutcome::Created(confused) = map.fuse_points("bookshelf", &points, view())? else {
    ///     unreachable!()
    /// };
    /// let by = map.outvoted_by(confused, 0.5, 3.0).map(|o| o.category());
    /// assert_eq!(by, Some("shelf"));
    /// # Ok::<(), ssmg_map::MapError>(())
    /// ```
    pub fn outvoted_by(
        &self,
        id: ObjectId,
        min_shared: f32,
        min_ratio: f32,
    ) -> Option<&ObjectInstance> {
        let a = self.get(id)?;
        let n = a.voxels.len();
        self.objects
            .values()
            .filter(|b| b.category != a.category && b.aabb.overlap(&a.aabb) > 0.0)
            .filter(|b| b.detections as f32 >= min_ratio * a.detections as f32)
            .filter(|b| {
                let shared = a.voxels.iter().filter(|k| b.voxels.contains(*k)).count();
                n > 0 && shared as f32 >= min_shared * n as f32
            })
            .max_by_key(|b| (b.detections, std::cmp::Reverse(b.id)))
    }

    /// Fuses one detection seen in `frame`, keeping `caption` and the optional image
    /// as a view.
    pub fn fuse_detection(
        &mut self,
        detection: &Detection,
        frame: &DepthFrame,
        caption: String,
        image_png: Option<Vec<u8>>,
    ) -> Result<FuseOutcome, MapError> {
        let points = match self.detection_points(detection, frame)? {
            Ok(points) => points,
            Err(reason) => return Ok(FuseOutcome::Skipped(reason)),
        };
        let view = ObjectView {
            world_from_camera: *frame.world_from_camera(),
            caption,
            score: detection.score,
            image_png,
        };
        self.fuse_points(&detection.category, &points, view)
    }

    /// The world points of a detection: eroded mask, valid depth only. The inner
    /// `Err` is a skip reason, the outer one invalid input.
    pub fn detection_points(
        &self,
        detection: &Detection,
        frame: &DepthFrame,
    ) -> Result<Result<Vec<Vec3>, SkipReason>, MapError> {
        let depth = frame.depth();
        let mask = &detection.mask;
        if mask.width() != depth.width() || mask.height() != depth.height() {
            return Err(MapError::SizeMismatch {
                what: "mask against depth image",
                expected: format!("{} x {}", depth.width(), depth.height()),
                got: format!("{} x {}", mask.width(), mask.height()),
            });
        }
        if !(detection.score.is_finite() && (0.0..=1.0).contains(&detection.score)) {
            return Err(MapError::invalid(
                "detection score",
                format!("{} is not in [0, 1]", detection.score),
            ));
        }
        let Some(window) = mask_window(mask) else {
            return Ok(Err(SkipReason::EmptyMask));
        };
        let eroded = erode(mask, window, self.config.mask_erosion_px);
        let set = eroded.iter().filter(|&&b| b).count();
        let stride = (set as f64 / self.config.max_points.max(1) as f64)
            .sqrt()
            .ceil()
            .max(1.0) as usize;
        let mut points = self.collect_points(frame, &eroded, window, stride);
        if points.len() < self.config.min_points {
            // Thin or distant objects vanish under erosion; their unshrunk mask is
            // still better than nothing.
            let whole = erode(mask, window, 0);
            points = self.collect_points(frame, &whole, window, 1);
        }
        if points.len() < self.config.min_points {
            return Ok(Err(SkipReason::TooFewPoints {
                points: points.len(),
            }));
        }
        Ok(Ok(points))
    }

    fn collect_points(
        &self,
        frame: &DepthFrame,
        window_bits: &[bool],
        window: PixelBox,
        stride: usize,
    ) -> Vec<Vec3> {
        let k = frame.intrinsics();
        let [c0, c1, c2, t] = crate::camera::pose_columns_f32(frame.world_from_camera());
        let depth = frame.depth().data();
        let w = frame.depth().width();
        let ww = window.u_max - window.u_min;
        let mut out = Vec::new();
        for v in (window.v_min..window.v_max).step_by(stride) {
            let b = c1 * k.normalized_y(v) + c2;
            for u in (window.u_min..window.u_max).step_by(stride) {
                if !window_bits[(v - window.v_min) * ww + u - window.u_min] {
                    continue;
                }
                let (lo, hi) = (self.config.min_depth_m, self.config.max_depth_m);
                if let DepthReading::Surface(d) = DepthReading::of(depth[v * w + u], lo, hi) {
                    out.push(t + (b + c0 * k.normalized_x(u)) * d);
                }
            }
        }
        out
    }

    /// Fuses an object point cloud (world frame) of one detection.
    pub fn fuse_points(
        &mut self,
        category: &str,
        points: &[Vec3],
        view: ObjectView,
    ) -> Result<FuseOutcome, MapError> {
        if !view.score.is_finite() {
            return Err(MapError::invalid("view score", "not finite"));
        }
        crate::camera::check_pose(&view.world_from_camera)?;
        let voxels = largest_cluster(points, self.config.voxel_m);
        if voxels.is_empty() {
            return Ok(FuseOutcome::Skipped(SkipReason::TooFewPoints { points: 0 }));
        }
        let s = self.config.voxel_m;
        let det_box = Aabb3::of_voxels(&voxels, s);
        let min_overlap = self.config.min_overlap;
        let matched: Vec<ObjectId> = self
            .objects
            .values()
            .filter(|o| o.category == category && o.aabb.overlap(&det_box) > 0.0)
            .filter(|o| {
                o.member_boxes
                    .iter()
                    .any(|b| b.overlap(&det_box) >= min_overlap.max(f32::MIN_POSITIVE))
            })
            .map(|o| o.id)
            .collect();
        let max_views = self.config.max_views;
        let Some((&into, absorbed)) = matched.split_first() else {
            let id = ObjectId(self.next_id);
            self.next_id = self
                .next_id
                .checked_add(1)
                .ok_or_else(|| MapError::invalid("object id", "more than u32::MAX instances"))?;
            let mut inst = ObjectInstance {
                id,
                category: category.to_owned(),
                voxel_m: s,
                voxels,
                member_boxes: vec![det_box],
                views: vec![view],
                detections: 1,
                centroid: Vec3::ZERO,
                aabb: det_box,
            };
            inst.refresh(max_views);
            self.objects.insert(id, inst);
            return Ok(FuseOutcome::Created(id));
        };
        let mut absorbed_instances = Vec::new();
        for id in absorbed {
            if let Some(o) = self.objects.remove(id) {
                absorbed_instances.push(o);
            }
        }
        let Some(target) = self.objects.get_mut(&into) else {
            return Err(MapError::invalid("object id", "matched instance vanished"));
        };
        for o in absorbed_instances {
            target.voxels.extend(o.voxels);
            target.member_boxes.extend(o.member_boxes);
            target.views.extend(o.views);
            target.detections += o.detections;
        }
        target.voxels.extend(voxels);
        target.member_boxes.push(det_box);
        target.views.push(view);
        target.detections += 1;
        // `refresh` recomputes the box from the voxels.
        target.refresh(max_views);
        if absorbed.is_empty() {
            return Ok(FuseOutcome::Updated(into));
        }
        for alias in self.aliases.values_mut() {
            if absorbed.contains(alias) {
                *alias = into;
            }
        }
        for &id in absorbed {
            self.aliases.insert(id, into);
        }
        Ok(FuseOutcome::Merged {
            into,
            absorbed: absorbed.to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(at: Vec3, n: usize, step: f32) -> Vec<Vec3> {
        let mut v = Vec::new();
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    v.push(at + Vec3::new(i as f32, j as f32, k as f32) * step);
                }
            }
        }
        v
    }

    fn view(score: f32, caption: &str) -> ObjectView {
        ObjectView {
            world_from_camera: Isometry3::identity(),
            caption: caption.into(),
            score,
            image_png: None,
        }
    }

    #[test]
    fn keeps_three_best_views_lowest_replaced_first() {
        let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        let pts = cube(Vec3::ZERO, 6, 0.04);
        for (i, s) in [0.5, 0.9, 0.3, 0.7, 0.6].into_iter().enumerate() {
            m.fuse_points("sofa", &pts, view(s, &format!("v{i}")))
                .unwrap();
        }
        let o = m.iter().next().unwrap();
        let scores: Vec<f32> = o.views().iter().map(|v| v.score).collect();
        assert_eq!(scores, vec![0.9, 0.7, 0.6]);
        assert_eq!(o.detections(), 5);
    }

    #[test]
    fn repeated_close_views_do_not_crowd_out_a_view_that_names_the_room() {
        let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        let pts = cube(Vec3::ZERO, 6, 0.04);
        let far = "a green plant in a dining room, near a chair";
        for (s, c) in [
            (0.9, "a green plant"),
            (0.5, far),
            (0.8, "a green plant"),
            (0.85, "a green plant"),
        ] {
            m.fuse_points("potted plant", &pts, view(s, c)).unwrap();
        }
        let o = m.iter().next().unwrap();
        let kept: Vec<(f32, &str)> = o
            .views()
            .iter()
            .map(|v| (v.score, v.caption.as_str()))
            .collect();
        assert_eq!(
            kept,
            vec![(0.9, "a green plant"), (0.5, far), (0.85, "a green plant")]
        );
        assert_eq!(o.best_view().map(|v| v.score), Some(0.9));
    }

    #[test]
    fn a_better_view_of_the_same_caption_changes_the_views_digest_not_the_captions_one() {
        let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        let pts = cube(Vec3::ZERO, 6, 0.04);
        for s in [0.5, 0.6, 0.7] {
            m.fuse_points("sofa", &pts, view(s, "a sofa")).unwrap();
        }
        let digests = |m: &ObjectMap| {
            let o = m.iter().next().unwrap();
            (o.views_digest(), o.captions_digest())
        };
        let before = digests(&m);
        m.fuse_points("sofa", &pts, view(0.9, "a sofa")).unwrap();
        let better = digests(&m);
        assert_ne!(better.0, before.0);
        assert_eq!(better.1, before.1);
        m.fuse_points("sofa", &pts, view(0.95, "a red sofa in the lounge"))
            .unwrap();
        let recaptioned = digests(&m);
        assert_ne!(recaptioned.1, better.1);
    }

    #[test]
    fn other_category_or_far_box_is_a_new_instance() {
        let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        let pts = cube(Vec3::ZERO, 6, 0.04);
        assert!(matches!(
            m.fuse_points("sofa", &pts, view(0.5, "")).unwrap(),
            FuseOutcome::Created(_)
        ));
        assert!(matches!(
            m.fuse_points("chair", &pts, view(0.5, "")).unwrap(),
            FuseOutcome::Created(_)
        ));
        let far = cube(Vec3::new(3.0, 0.0, 0.0), 6, 0.04);
        assert!(matches!(
            m.fuse_points("sofa", &far, view(0.5, "")).unwrap(),
            FuseOutcome::Created(_)
        ));
        assert_eq!(m.len(), 3);
    }

    #[test]
    fn a_label_given_now_and_then_on_another_instances_voxels_is_outvoted() {
        let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        let pts = cube(Vec3::ZERO, 6, 0.04);
        for _ in 0..6 {
            m.fuse_points("shelf", &pts, view(0.5, "")).unwrap();
        }
        let FuseOutcome::Created(confused) =
            m.fuse_points("bookshelf", &pts, view(0.5, "")).unwrap()
        else {
            panic!("a second category is a second instance")
        };
        let shelf = m.of_category("shelf").next().unwrap().id();
        assert_eq!(
            m.outvoted_by(confused, 0.5, 3.0).map(ObjectInstance::id),
            Some(shelf)
        );
        // The instance that has the votes is not outvoted, nor is one of equal votes.
        assert!(m.outvoted_by(shelf, 0.5, 3.0).is_none());
        assert!(m.outvoted_by(confused, 0.5, 7.0).is_none());
        // Another category on other voxels (a printer on a desk) is not a rival.
        let on_top = cube(Vec3::new(0.0, 0.0, 0.24), 6, 0.04);
        let FuseOutcome::Created(printer) =
            m.fuse_points("printer", &on_top, view(0.5, "")).unwrap()
        else {
            panic!("a printer is an instance of its own")
        };
        assert!(m.outvoted_by(printer, 0.5, 3.0).is_none());
        assert!(m.outvoted_by(ObjectId(999), 0.5, 3.0).is_none());
    }

    #[test]
    fn bridging_detection_merges_and_aliases_resolve() {
        let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        let a = cube(Vec3::ZERO, 6, 0.04);
        let b = cube(Vec3::new(0.4, 0.0, 0.0), 6, 0.04);
        let FuseOutcome::Created(ia) = m.fuse_points("table", &a, view(0.5, "a")).unwrap() else {
            panic!()
        };
        let FuseOutcome::Created(ib) = m.fuse_points("table", &b, view(0.6, "b")).unwrap() else {
            panic!()
        };
        let bridge = cube(Vec3::new(0.12, 0.0, 0.0), 10, 0.04);
        let out = m.fuse_points("table", &bridge, view(0.7, "c")).unwrap();
        assert_eq!(
            out,
            FuseOutcome::Merged {
                into: ia,
                absorbed: vec![ib]
            }
        );
        assert_eq!(m.len(), 1);
        assert_eq!(m.resolve(ib), Some(ia));
        assert_eq!(m.get(ib).unwrap().detections(), 3);
    }

    #[test]
    fn outlier_points_are_dropped() {
        let mut pts = cube(Vec3::ZERO, 8, 0.03);
        pts.push(Vec3::new(2.0, 2.0, 2.0));
        pts.push(Vec3::new(f32::NAN, 0.0, 0.0));
        let keep = largest_cluster(&pts, 0.05);
        assert!(keep.iter().all(|k| k[0] < 10));
    }

    #[test]
    fn dense_and_sparse_clustering_agree() {
        let mut pts = cube(Vec3::ZERO, 8, 0.03);
        pts.extend(cube(Vec3::new(1.0, 0.0, 0.0), 5, 0.03));
        pts.push(Vec3::new(0.5, 0.5, 0.5));
        let keys: Vec<[i32; 3]> = pts
            .iter()
            .map(|p| {
                let q = (*p / 0.05).floor();
                [q.x as i32, q.y as i32, q.z as i32]
            })
            .collect();
        let dense = largest_cluster(&pts, 0.05);
        assert_eq!(dense, sparse_largest_cluster(keys));
        assert!(dense.iter().all(|k| k[0] < 10));
        // Far stray points force the sparse path; the answer is the same cluster.
        pts.push(Vec3::new(5000.0, 5000.0, 5000.0));
        assert_eq!(largest_cluster(&pts, 0.05), dense);
    }

    #[test]
    fn oriented_box_follows_the_long_axis() {
        let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
        // A 1.0 x 0.2 x 0.2 bar along the diagonal of the xy plane.
        let dir = Vec3::new(1.0, 1.0, 0.0).normalize();
        let pts: Vec<Vec3> = (0..400)
            .flat_map(|i| {
                let s = i as f32 / 400.0;
                (0..4).map(move |j| dir * s + Vec3::new(0.0, 0.0, j as f32 * 0.05))
            })
            .collect();
        m.fuse_points("bar", &pts, view(0.5, "")).unwrap();
        let obb = m.iter().next().unwrap().oriented_box().unwrap();
        assert!(obb.axes[0].dot(dir).abs() > 0.95, "{obb:?}");
        assert!(obb.half_extents.x > 0.45);
    }

    proptest::proptest! {
        #[test]
        fn an_instance_is_outvoted_only_by_another_category_with_the_votes_and_the_voxels(
            detections in proptest::collection::vec((0usize..3, 0usize..3), 1..24),
            min_shared in 0.0f32..1.0,
            min_ratio in 1.1f32..5.0,
        ) {
            // Detections of three categories at three overlapping places.
            let cats = ["shelf", "bookshelf", "desk"];
            let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
            for (c, at) in detections {
                let pts = cube(Vec3::new(at as f32 * 0.12, 0.0, 0.0), 6, 0.04);
                m.fuse_points(cats[c], &pts, view(0.5, "")).unwrap();
            }
            for a in m.iter() {
                let Some(b) = m.outvoted_by(a.id(), min_shared, min_ratio) else { continue };
                proptest::prop_assert_ne!(a.category(), b.category());
                proptest::prop_assert!(b.detections() as f32 >= min_ratio * a.detections() as f32);
                let shared = a.voxels.iter().filter(|k| b.voxels.contains(*k)).count();
                proptest::prop_assert!(shared as f32 >= min_shared * a.voxel_count() as f32);
                // Outvoting is one way: the winner is never outvoted by the one it outvotes.
                proptest::prop_assert!(m.outvoted_by(b.id(), min_shared, min_ratio).map(ObjectInstance::id) != Some(a.id()));
            }
        }

        #[test]
        fn an_oriented_box_has_orthonormal_axes_by_spread_and_holds_every_point(
            pts in proptest::collection::vec(proptest::array::uniform3(-0.6f32..0.6), 8..80),
            stretch in proptest::array::uniform3(0.2f32..3.0),
        ) {
            let pts: Vec<Vec3> = pts
                .iter()
                .map(|p| Vec3::new(p[0] * stretch[0], p[1] * stretch[1], p[2] * stretch[2]))
                .collect();
            let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
            let Ok(_) = m.fuse_points("box", &pts, view(0.5, "")) else {
                return Ok(());
            };
            let Some(o) = m.iter().next() else { return Ok(()) };
            let obb = o.oriented_box().unwrap();
            for i in 0..3 {
                proptest::prop_assert!((obb.axes[i].length() - 1.0).abs() < 1e-3, "{:?}", obb);
                for j in i + 1..3 {
                    proptest::prop_assert!(obb.axes[i].dot(obb.axes[j]).abs() < 1e-3, "{:?}", obb);
                }
            }
            let spread = |axis: Vec3| {
                o.points().map(|p| (p - o.centroid).dot(axis).powi(2)).sum::<f32>()
            };
            let (s0, s1, s2) = (spread(obb.axes[0]), spread(obb.axes[1]), spread(obb.axes[2]));
            proptest::prop_assert!(s0 + 1e-3 >= s1 && s1 + 1e-3 >= s2, "{} {} {}", s0, s1, s2);
            for p in o.points() {
                let d = p - obb.center;
                for k in 0..3 {
                    proptest::prop_assert!(d.dot(obb.axes[k]).abs() <= obb.half_extents[k] + 1e-3);
                }
            }
        }
    }

    #[test]
    fn bad_config_is_rejected() {
        for c in [
            ObjectMapConfig {
                max_views: 0,
                ..Default::default()
            },
            ObjectMapConfig {
                voxel_m: 0.0,
                ..Default::default()
            },
            ObjectMapConfig {
                min_overlap: f32::NAN,
                ..Default::default()
            },
        ] {
            assert!(ObjectMap::new(c).is_err());
        }
    }
}
