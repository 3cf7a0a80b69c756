//! A box is not a mask: the instance mask of a detector's box, from the depth image.
//!
//! Detectors that publish boxes only (`vision_msgs/Detection2DArray`, YOLO, Grounding
//! DINO without SAM) leave the object's pixels to be found. A box over a chair holds the
//! chair, the floor under it and the wall behind it; fused whole, the wall's points
//! join the chair. [`BoxMasker::mask`] keeps the pixels of the nearest dense depth band
//! in the box, above the floor: the depths read in the box (surfaces within the
//! sensor's range, floor points left out) are binned, bins with readings are grouped
//! into bands wherever no gap wider than `gap_m + gap_per_m * z` separates them, and the
//! nearest band holding at least `min_share` of the readings is the object (the largest
//! band if none does). Something thin in front of the object (a chair's back before a
//! table) holds too few readings to be taken for it.

use serde::{Deserialize, Serialize};

use crate::{DepthFrame, DepthReading, InstanceMask, MapError, PixelBox};

/// How [`BoxMasker`] turns a box into a mask. The defaults suit a Kinect or a
/// `RealSense` at indoor ranges.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoxMaskConfig {
    /// Width of a depth bin, metres.
    pub bin_m: f32,
    /// Empty depth wider than `gap_m + gap_per_m * z` separates two surfaces, metres.
    pub gap_m: f32,
    /// The gap's growth with depth (a sensor's error grows with it), metres a metre.
    pub gap_per_m: f32,
    /// Share of the box's readings the object's band needs (0 to 1).
    pub min_share: f32,
    /// Readings nearer than this are not used, metres.
    pub min_depth_m: f32,
    /// Readings farther than this are not used, metres.
    pub max_depth_m: f32,
    /// World height of the floor, metres.
    pub floor_z_m: f32,
    /// Points this close above the floor are floor, not object, metres.
    pub floor_margin_m: f32,
}

impl Default for BoxMaskConfig {
    fn default() -> Self {
        Self {
            bin_m: 0.02,
            gap_m: 0.1,
            gap_per_m: 0.03,
            min_share: 0.2,
            min_depth_m: 0.5,
            max_depth_m: 5.0,
            floor_z_m: 0.0,
            floor_margin_m: 0.05,
        }
    }
}

impl BoxMaskConfig {
    /// Checks that every value is finite and in range.
    pub fn validate(&self) -> Result<(), MapError> {
        let checks = [
            (
                self.bin_m.is_finite() && self.bin_m >= 0.001 && self.bin_m <= 1.0,
                "bin_m must be 0.001 to 1",
            ),
            (
                self.gap_m.is_finite() && self.gap_m >= 0.0,
                "gap_m must be finite and >= 0",
            ),
            (
                self.gap_per_m.is_finite() && self.gap_per_m >= 0.0,
                "gap_per_m must be finite and >= 0",
            ),
            (
                (0.0..=1.0).contains(&self.min_share),
                "min_share must be 0 to 1",
            ),
            (
                self.min_depth_m.is_finite()
                    && self.max_depth_m.is_finite()
                    && self.min_depth_m >= 0.0
                    && self.min_depth_m < self.max_depth_m
                    && self.max_depth_m <= 100.0,
                "need 0 <= min_depth_m < max_depth_m <= 100",
            ),
            (
                self.floor_z_m.is_finite() && self.floor_margin_m.is_finite(),
                "floor_z_m and floor_margin_m must be finite",
            ),
        ];
        match checks.into_iter().find(|c| !c.0) {
            Some((_, reason)) => Err(MapError::invalid("box mask config", reason)),
            None => Ok(()),
        }
    }
}

/// Masks from boxes. Build it once ([`Self::new`] checks the config) and ask it per
/// box; it keeps its histogram between calls.
///
/// ```
/// use ssmg_map::*;
/// // A 4 x 1 image: an object at 1 m in the two left pixels, a wall at 3 m behind.
/// let k = PinholeIntrinsics::from_hfov(4, 1, 1.0)?;
/// let depth = DepthImage::new(4, 1, vec![1.0, 1.02, 3.0, 3.0])?;
/// let frame = DepthFrame::new(depth, k, world_from_camera_on_base([0.0, 0.0], 0.0, 1.0, 0.0))?;
/// let mut masker = BoxMasker::new(BoxMaskConfig::default())?;
/// let b = PixelBox { u_min: 0, v_min: 0, u_max: 4, v_max: 1 };
/// let mask = masker.mask(&frame, b).expect("the box has readings");
/// assert_eq!(mask.bits(), &[true, true, false, false]);
/// # Ok::<(), MapError>(())
/// ```
#[derive(Debug, Clone)]
pub struct BoxMasker {
    config: BoxMaskConfig,
    counts: Vec<u32>,
    /// The bin of each pixel of the box, row by row ([`NOT_USED`] for one that reads
    /// no surface above the floor): read once, by the histogram and the mask.
    bin_of_pixel: Vec<u32>,
}

/// A pixel of the box with no usable reading.
const NOT_USED: u32 = u32::MAX;

impl BoxMasker {
    /// A masker with `config`.
    pub fn new(config: BoxMaskConfig) -> Result<Self, MapError> {
        config.validate()?;
        Ok(Self {
            config,
            counts: Vec::new(),
            bin_of_pixel: Vec::new(),
        })
    }

    /// The config.
    pub const fn config(&self) -> &BoxMaskConfig {
        &self.config
    }

    /// The mask of the object in `bbox` (cut to the image), the size of the frame's
    /// depth image: the pixels of the nearest dense depth band above the floor. `None`
    /// when the box holds no reading of a surface above the floor (all holes, all
    /// floor, or outside the image).
    pub fn mask(&mut self, frame: &DepthFrame, bbox: PixelBox) -> Option<InstanceMask> {
        let depth = frame.depth();
        let (w, h) = (depth.width(), depth.height());
        let b = bbox.cut_to(w, h)?;
        let cfg = self.config;
        let bins = ((cfg.max_depth_m - cfg.min_depth_m) / cfg.bin_m).ceil() as usize + 1;
        self.counts.clear();
        self.counts.resize(bins, 0);
        let usable = usable(&cfg, frame);
        self.bin_of_pixel.clear();
        let mut n = 0u32;
        for_each_in(b, |u, v| {
            let bin = usable(u, v).map_or(NOT_USED, |d| bin_of(d, &cfg) as u32);
            if bin != NOT_USED {
                self.counts[bin as usize] += 1;
                n += 1;
            }
            self.bin_of_pixel.push(bin);
        });
        if n == 0 {
            return None;
        }
        let (lo, hi) = self.band(n);
        let (lo, hi) = (lo as u32, hi as u32);
        let mut bits = vec![false; w * h];
        let mut bins = self.bin_of_pixel.iter();
        for_each_in(b, |u, v| {
            let bin = bins.next().copied().unwrap_or(NOT_USED);
            bits[v * w + u] = bin != NOT_USED && (lo..=hi).contains(&bin);
        });
        InstanceMask::new(w, h, bits).ok()
    }

    /// A detection of `category` scored `score` in `bbox`, its mask made by
    /// [`Self::mask`]; `None` when the box holds nothing to place.
    pub fn detection(
        &mut self,
        frame: &DepthFrame,
        bbox: PixelBox,
        score: f32,
        category: String,
    ) -> Option<crate::Detection> {
        let mask = self.mask(frame, bbox)?;
        Some(crate::Detection {
            bbox,
            score,
            category,
            mask,
        })
    }

    /// The bins `[lo, hi]` of the object's band among `n` readings.
    fn band(&self, n: u32) -> (usize, usize) {
        let cfg = self.config;
        let need = (cfg.min_share * n as f32).ceil().max(1.0) as u32;
        let mut best: Option<(u32, usize, usize)> = None;
        let mut i = 0;
        while i < self.counts.len() {
            if self.counts[i] == 0 {
                i += 1;
                continue;
            }
            // A band: bins with readings, no gap wider than the allowed one between.
            let (start, mut end, mut total) = (i, i, 0u32);
            let mut j = i;
            while j < self.counts.len() {
                if self.counts[j] > 0 {
                    end = j;
                    total += self.counts[j];
                    j += 1;
                    continue;
                }
                let z = cfg.min_depth_m + end as f32 * cfg.bin_m;
                let gap_bins = ((cfg.gap_m + cfg.gap_per_m * z) / cfg.bin_m).floor() as usize;
                if j - end > gap_bins {
                    break;
                }
                j += 1;
            }
            if total >= need {
                return (start, end);
            }
            if best.is_none_or(|(t, _, _)| total > t) {
                best = Some((total, start, end));
            }
            i = end + 1;
        }
        best.map_or((0, 0), |(_, a, b)| (a, b))
    }
}

/// The depth at `(u, v)` of `frame` when it reads a surface in range that is not floor.
fn usable<'a>(
    cfg: &BoxMaskConfig,
    frame: &'a DepthFrame,
) -> impl Fn(usize, usize) -> Option<f32> + 'a {
    let cfg = *cfg;
    let k = *frame.intrinsics();
    let [c0, c1, c2, t] = crate::camera::pose_columns_f32(frame.world_from_camera());
    let depth = frame.depth().data();
    let w = frame.depth().width();
    let floor = cfg.floor_z_m + cfg.floor_margin_m;
    move |u, v| {
        let DepthReading::Surface(d) =
            DepthReading::of(depth[v * w + u], cfg.min_depth_m, cfg.max_depth_m)
        else {
            return None;
        };
        let z = t.z + (c0 * k.normalized_x(u) + c1 * k.normalized_y(v) + c2).z * d;
        (z > floor).then_some(d)
    }
}

fn bin_of(d: f32, cfg: &BoxMaskConfig) -> usize {
    (((d - cfg.min_depth_m) / cfg.bin_m).floor().max(0.0)) as usize
}

fn for_each_in(b: PixelBox, mut f: impl FnMut(usize, usize)) {
    for v in b.v_min..b.v_max {
        for u in b.u_min..b.u_max {
            f(u, v);
        }
    }
}

/// A detector whose masks are made again from its boxes ([`BoxMasker`]): what a
/// detector that gives boxes only would give. Use it to run a navigator on the boxes
/// a robot's detector would publish, or over a detector whose masks are poor.
#[derive(Debug, Clone)]
pub struct BoxesOnly<D> {
    detector: D,
    masker: BoxMasker,
}

impl<D> BoxesOnly<D> {
    /// `detector`'s boxes, masked by `masker`.
    pub const fn new(detector: D, masker: BoxMasker) -> Self {
        Self { detector, masker }
    }
}

impl<D: crate::Detector> crate::Detector for BoxesOnly<D> {
    fn detect(
        &mut self,
        observation: &crate::Observation,
    ) -> Result<Vec<crate::Detection>, MapError> {
        let found = self.detector.detect(observation)?;
        Ok(found
            .into_iter()
            .filter_map(|d| {
                self.masker
                    .detection(&observation.frame, d.bbox, d.score, d.category)
            })
            .collect())
    }
}
