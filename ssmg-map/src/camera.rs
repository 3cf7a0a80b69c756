//! The pinhole camera: intrinsics, depth and colour images, a posed depth frame, and
//! back-projection of depth pixels to points in the camera and world frames.
//!
//! Camera points are in the optical frame (z forward, x right, y down). Pixel (u, v)
//! covers `[u, u + 1) x [v, v + 1)` on the image plane, so its centre is at
//! `(u + 0.5, v + 0.5)`; [`PinholeIntrinsics::from_hfov`] puts the principal point at the
//! image centre `(width / 2, height / 2)`.

use glam::Vec3;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::MapError;

/// `tan(85 degrees)`: the farthest a pinhole camera's image edge may lie off its axis.
const MAX_EDGE_SLOPE: f32 = 11.43;

/// Pinhole camera intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PinholeIntrinsics {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: usize,
    height: usize,
}

impl PinholeIntrinsics {
    /// Intrinsics from focal lengths and principal point (pixels) and the image size.
    pub fn new(
        fx: f32,
        fy: f32,
        cx: f32,
        cy: f32,
        width: usize,
        height: usize,
    ) -> Result<Self, MapError> {
        for (name, v) in [("fx", fx), ("fy", fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(MapError::invalid(name, format!("{v} is not positive")));
            }
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(MapError::invalid("principal point", "not finite"));
        }
        if width == 0 || height == 0 || width.saturating_mul(height) > crate::MAX_GRID_CELLS {
            return Err(MapError::invalid(
                "image size",
                format!("{width} x {height} is empty or absurd"),
            ));
        }
        // A pinhole camera sees less than a half-space: a ray at the image's edge more
        // than 85 degrees off the axis is a focal length in the wrong unit, and its
        // rays would reach hundreds of metres sideways.
        let reach = |c: f32, size: usize, f: f32| c.abs().max((size as f32 - c).abs()) / f;
        let (rx, ry) = (reach(cx, width, fx), reach(cy, height, fy));
        if rx > MAX_EDGE_SLOPE || ry > MAX_EDGE_SLOPE {
            return Err(MapError::invalid(
                "intrinsics",
                format!(
                    "a field of view of {:.1} x {:.1} degrees (fx {fx}, fy {fy}) is wider than 170",
                    2.0 * rx.atan().to_degrees(),
                    2.0 * ry.atan().to_degrees()
                ),
            ));
        }
        Ok(Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        })
    }

    /// Square-pixel intrinsics from the image size and the horizontal field of view,
    /// principal point at the image centre.
    pub fn from_hfov(width: usize, height: usize, hfov_rad: f32) -> Result<Self, MapError> {
        if !(hfov_rad.is_finite() && hfov_rad > 0.0 && hfov_rad < std::f32::consts::PI) {
            return Err(MapError::invalid(
                "hfov_rad",
                format!("{hfov_rad} is not in (0, pi)"),
            ));
        }
        let f = (width as f32 / 2.0) / (hfov_rad / 2.0).tan();
        Self::new(f, f, width as f32 / 2.0, height as f32 / 2.0, width, height)
    }

    /// The defaults of the method: 640 x 480, horizontal FOV 79 degrees.
    pub fn habitat_default() -> Self {
        // Constant, valid inputs: `from_hfov` cannot fail here.
        Self::from_hfov(640, 480, 79f32.to_radians()).unwrap_or(Self {
            fx: 388.2,
            fy: 388.2,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
        })
    }

    /// Focal length along x, pixels.
    pub const fn fx(&self) -> f32 {
        self.fx
    }
    /// Focal length along y, pixels.
    pub const fn fy(&self) -> f32 {
        self.fy
    }
    /// Principal point x, pixels.
    pub const fn cx(&self) -> f32 {
        self.cx
    }
    /// Principal point y, pixels.
    pub const fn cy(&self) -> f32 {
        self.cy
    }
    /// Image width, pixels.
    pub const fn width(&self) -> usize {
        self.width
    }
    /// Image height, pixels.
    pub const fn height(&self) -> usize {
        self.height
    }

    /// Horizontal field of view, radians.
    pub fn hfov_rad(&self) -> f32 {
        2.0 * ((self.width as f32 / 2.0) / self.fx).atan()
    }

    /// Normalised image-plane x of column `u`'s centre: `(u + 0.5 - cx) / fx`.
    pub fn normalized_x(&self, u: usize) -> f32 {
        (u as f32 + 0.5 - self.cx) / self.fx
    }

    /// Normalised image-plane y of row `v`'s centre: `(v + 0.5 - cy) / fy`.
    pub fn normalized_y(&self, v: usize) -> f32 {
        (v as f32 + 0.5 - self.cy) / self.fy
    }

    /// The point in the camera frame seen at pixel (u, v) with depth `depth_m` (the
    /// z distance, as depth cameras report it).
    pub fn backproject(&self, u: usize, v: usize, depth_m: f32) -> Vec3 {
        Vec3::new(
            self.normalized_x(u) * depth_m,
            self.normalized_y(v) * depth_m,
            depth_m,
        )
    }

    /// The pixel a camera-frame point projects to, `None` behind the camera or outside
    /// the image.
    pub fn project(&self, point_in_camera: Vec3) -> Option<(usize, usize)> {
        if point_in_camera.z.is_nan() || point_in_camera.z <= 0.0 {
            return None;
        }
        let u = self.fx * point_in_camera.x / point_in_camera.z + self.cx;
        let v = self.fy * point_in_camera.y / point_in_camera.z + self.cy;
        if u >= 0.0 && v >= 0.0 && u < self.width as f32 && v < self.height as f32 {
            Some((u as usize, v as usize))
        } else {
            None
        }
    }
}

/// What one depth value says, by ROS REP 117, within a sensor's usable range
/// `[min_m, max_m]`: the one rule every map, the live node, the replay, the Python
/// package and the simulator follow.
///
/// | value | reading |
/// | --- | --- |
/// | finite, `min_m <= d <= max_m` | [`DepthReading::Surface`] at `d` |
/// | `+inf`, or finite above `max_m` | [`DepthReading::NothingWithin`]: free to `max_m` |
/// | `-inf`, or finite in `(0, min_m)` | [`DepthReading::TooClose`]: nothing |
/// | NaN, zero, negative | [`DepthReading::NoReading`]: nothing |
///
/// A pixel that is too close or has no reading frees nothing and marks nothing: a
/// sensor's holes (dark, shiny or oblique surfaces, depth edges) say nothing about the
/// space behind them. A `16UC1` image's 0 is no reading; its values convert to metres
/// before this rule applies.
///
/// ```
/// use ssmg_map::DepthReading;
/// assert_eq!(DepthReading::of(2.0, 0.5, 5.0), DepthReading::Surface(2.0));
/// assert_eq!(DepthReading::of(f32::INFINITY, 0.5, 5.0), DepthReading::NothingWithin);
/// assert_eq!(DepthReading::of(7.5, 0.5, 5.0), DepthReading::NothingWithin);
/// assert_eq!(DepthReading::of(f32::NEG_INFINITY, 0.5, 5.0), DepthReading::TooClose);
/// assert_eq!(DepthReading::of(0.2, 0.5, 5.0), DepthReading::TooClose);
/// assert_eq!(DepthReading::of(f32::NAN, 0.5, 5.0), DepthReading::NoReading);
/// assert_eq!(DepthReading::of(0.0, 0.5, 5.0), DepthReading::NoReading);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthReading {
    /// A surface at this depth (metres along the optical axis), within range.
    Surface(f32),
    /// Nothing within the usable range: the ray is free to `max_m`.
    NothingWithin,
    /// Something nearer than the sensor can measure: says nothing.
    TooClose,
    /// No reading at all: says nothing.
    NoReading,
}

impl DepthReading {
    /// The reading of depth value `d` (metres) for a sensor usable in `[min_m, max_m]`.
    #[inline]
    pub fn of(d: f32, min_m: f32, max_m: f32) -> Self {
        if d > 0.0 && d >= min_m && d <= max_m {
            Self::Surface(d)
        } else if d > max_m {
            Self::NothingWithin
        } else if d > 0.0 || d == f32::NEG_INFINITY {
            Self::TooClose
        } else {
            // NaN fails every comparison above and lands here with zero and negatives.
            Self::NoReading
        }
    }

    /// Whether the reading says anything about the space along its ray.
    pub const fn informs(self) -> bool {
        matches!(self, Self::Surface(_) | Self::NothingWithin)
    }
}

impl std::fmt::Display for DepthReading {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Surface(d) => write!(f, "surface at {d} m"),
            Self::NothingWithin => f.write_str("nothing within range"),
            Self::TooClose => f.write_str("too close"),
            Self::NoReading => f.write_str("no reading"),
        }
    }
}

/// A depth image in metres along the optical axis, row-major (`v * width + u`). Any
/// value is allowed; what each means is [`DepthReading`]'s rule (REP 117: NaN is no
/// reading, `+inf` nothing within range, `-inf` too close).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl DepthImage {
    /// A depth image from row-major data; the length must be `width * height`.
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Result<Self, MapError> {
        if width == 0 || height == 0 || data.len() != width.saturating_mul(height) {
            return Err(MapError::SizeMismatch {
                what: "depth image",
                expected: format!("{width} x {height} (non-empty)"),
                got: format!("{} values", data.len()),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Width in pixels.
    pub const fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    pub const fn height(&self) -> usize {
        self.height
    }
    /// Row-major depth values, metres.
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    /// Depth at pixel (u, v), `None` outside the image.
    pub fn get(&self, u: usize, v: usize) -> Option<f32> {
        (u < self.width && v < self.height).then(|| self.data[v * self.width + u])
    }
}

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl RgbImage {
    /// An image from row-major RGB bytes; the length must be `3 * width * height`.
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Result<Self, MapError> {
        if data.len() != width.saturating_mul(height).saturating_mul(3) {
            return Err(MapError::SizeMismatch {
                what: "rgb image",
                expected: format!("3 x {width} x {height} bytes"),
                got: data.len().to_string(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }
    /// Width in pixels.
    pub const fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    pub const fn height(&self) -> usize {
        self.height
    }
    /// Row-major RGB bytes.
    pub fn data(&self) -> &[u8] {
        &self.data
    }
}

/// A depth image with the intrinsics and pose it was taken with: the input of every
/// map update. The constructor checks that image and intrinsics agree and that the pose
/// is finite, so map code can trust it.
#[derive(Debug, Clone)]
pub struct DepthFrame {
    depth: DepthImage,
    intrinsics: PinholeIntrinsics,
    world_from_camera: Isometry3<f64>,
}

impl DepthFrame {
    /// A posed depth frame. `world_from_camera` maps optical-frame points into the world.
    pub fn new(
        depth: DepthImage,
        intrinsics: PinholeIntrinsics,
        world_from_camera: Isometry3<f64>,
    ) -> Result<Self, MapError> {
        if depth.width != intrinsics.width || depth.height != intrinsics.height {
            return Err(MapError::SizeMismatch {
                what: "depth image against intrinsics",
                expected: format!("{} x {}", intrinsics.width, intrinsics.height),
                got: format!("{} x {}", depth.width, depth.height),
            });
        }
        check_pose(&world_from_camera)?;
        Ok(Self {
            depth,
            intrinsics,
            world_from_camera,
        })
    }

    /// The depth image.
    pub const fn depth(&self) -> &DepthImage {
        &self.depth
    }
    /// The intrinsics.
    pub const fn intrinsics(&self) -> &PinholeIntrinsics {
        &self.intrinsics
    }
    /// The camera pose in the world.
    pub const fn world_from_camera(&self) -> &Isometry3<f64> {
        &self.world_from_camera
    }

    /// The world point seen at pixel (u, v), or `None` for a pixel outside the image or
    /// without a positive finite depth.
    pub fn point_in_world(&self, u: usize, v: usize) -> Option<Vec3> {
        let d = self.depth.get(u, v)?;
        if !(d.is_finite() && d > 0.0) {
            return None;
        }
        let p = self.intrinsics.backproject(u, v, d);
        let q = self.world_from_camera
            * nalgebra::Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
        Some(Vec3::new(q.x as f32, q.y as f32, q.z as f32))
    }
}

impl DepthFrame {
    /// Every `stride`-th pixel that reads a surface in `[min_m, max_m]`
    /// ([`DepthReading::Surface`]), back-projected: points
    /// in the camera frame (`in_world == false`) or the world frame. The loop runs on
    /// glam in f32, with the ray directions of each row and column computed once.
    pub fn points(&self, stride: usize, min_m: f32, max_m: f32, in_world: bool) -> Vec<Vec3> {
        let k = &self.intrinsics;
        let [c0, c1, c2, t] = if in_world {
            pose_columns_f32(&self.world_from_camera)
        } else {
            [Vec3::X, Vec3::Y, Vec3::Z, Vec3::ZERO]
        };
        let stride = stride.max(1);
        let xs: Vec<Vec3> = (0..k.width)
            .step_by(stride)
            .map(|u| c0 * k.normalized_x(u))
            .collect();
        let mut out = Vec::with_capacity(xs.len() * k.height.div_ceil(stride));
        for v in (0..k.height).step_by(stride) {
            let row = &self.depth.data[v * k.width..(v + 1) * k.width];
            let base = c1 * k.normalized_y(v) + c2;
            for (j, u) in (0..k.width).step_by(stride).enumerate() {
                if let DepthReading::Surface(d) = DepthReading::of(row[u], min_m, max_m) {
                    out.push(t + (base + xs[j]) * d);
                }
            }
        }
        out
    }
}

/// A pose as f32 glam vectors for per-pixel loops: the rotation's columns (the camera
/// axes in the world) and the translation.
pub(crate) fn pose_columns_f32(pose: &Isometry3<f64>) -> [Vec3; 4] {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let col = |j: usize| Vec3::new(m[(0, j)] as f32, m[(1, j)] as f32, m[(2, j)] as f32);
    let t = pose.translation.vector;
    [
        col(0),
        col(1),
        col(2),
        Vec3::new(t.x as f32, t.y as f32, t.z as f32),
    ]
}

/// Rejects poses with non-finite parts.
pub(crate) fn check_pose(pose: &Isometry3<f64>) -> Result<(), MapError> {
    let finite = pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite());
    if finite {
        Ok(())
    } else {
        Err(MapError::InvalidPose(format!("{pose:?} is not finite")))
    }
}

/// The pose of a camera's optical frame mounted on a ground robot: the base at
/// `(x, y)` with heading `yaw_rad` (counter-clockwise from +x), the camera
/// `height_m` above the floor looking along the heading, tilted down by `pitch_rad`.
pub fn world_from_camera_on_base(
    base_xy: [f64; 2],
    yaw_rad: f64,
    height_m: f64,
    pitch_rad: f64,
) -> Isometry3<f64> {
    let (s, c) = yaw_rad.sin_cos();
    let forward = Vector3::new(c, s, 0.0);
    let right = Vector3::new(s, -c, 0.0);
    let down = Vector3::new(0.0, 0.0, -1.0);
    let (sp, cp) = pitch_rad.sin_cos();
    let forward_t = forward * cp + down * sp;
    let down_t = down * cp - forward * sp;
    let m = Matrix3::from_columns(&[right, down_t, forward_t]);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    Isometry3::from_parts(
        Translation3::new(base_xy[0], base_xy[1], height_m),
        rotation,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hfov_round_trips() {
        let k = PinholeIntrinsics::from_hfov(640, 480, 79f32.to_radians()).unwrap();
        assert!((k.hfov_rad() - 79f32.to_radians()).abs() < 1e-5);
        assert_eq!(k, PinholeIntrinsics::habitat_default());
        assert!(PinholeIntrinsics::from_hfov(640, 480, 0.0).is_err());
        assert!(PinholeIntrinsics::from_hfov(0, 480, 1.0).is_err());
        assert!(PinholeIntrinsics::new(-1.0, 1.0, 0.0, 0.0, 4, 4).is_err());
        // A camera info with fx = 1e-3 (metres for pixels) once grew a grid past its limit.
        let e = PinholeIntrinsics::new(1e-3, 1e-3, 320.0, 240.0, 640, 480).unwrap_err();
        assert!(e.to_string().contains("wider than 170"), "{e}");
        assert!(PinholeIntrinsics::from_hfov(640, 480, 169f32.to_radians()).is_ok());
    }

    #[test]
    fn backproject_then_project_is_identity() {
        let k = PinholeIntrinsics::habitat_default();
        for &(u, v) in &[(0, 0), (639, 479), (320, 240), (17, 400)] {
            let p = k.backproject(u, v, 2.5);
            assert_eq!(k.project(p), Some((u, v)));
        }
        assert_eq!(k.project(Vec3::new(0.0, 0.0, -1.0)), None);
    }

    #[test]
    fn mount_pose_looks_along_heading() {
        let pose = world_from_camera_on_base([1.0, 2.0], std::f64::consts::FRAC_PI_2, 1.31, 0.0);
        // Optical z (forward) maps to world +y for yaw 90 degrees.
        let p = pose * nalgebra::Point3::new(0.0, 0.0, 1.0);
        assert!((p - nalgebra::Point3::new(1.0, 3.0, 1.31)).norm() < 1e-9);
        // Optical x (right) maps to world +x when facing +y.
        let q = pose * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((q - nalgebra::Point3::new(2.0, 2.0, 1.31)).norm() < 1e-9);
        // Optical y (down) maps to world -z.
        let r = pose * nalgebra::Point3::new(0.0, 1.0, 0.0);
        assert!((r.z - 0.31).abs() < 1e-9);
    }

    #[test]
    fn frame_rejects_mismatch_and_nan_pose() {
        let k = PinholeIntrinsics::from_hfov(4, 3, 1.0).unwrap();
        let d = DepthImage::new(4, 3, vec![1.0; 12]).unwrap();
        assert!(DepthImage::new(4, 3, vec![1.0; 11]).is_err());
        let bad = DepthImage::new(3, 4, vec![1.0; 12]).unwrap();
        assert!(DepthFrame::new(bad, k, Isometry3::identity()).is_err());
        let mut pose = Isometry3::identity();
        pose.translation.vector.x = f64::NAN;
        assert!(matches!(
            DepthFrame::new(d.clone(), k, pose),
            Err(MapError::InvalidPose(_))
        ));
        let f = DepthFrame::new(d, k, Isometry3::identity()).unwrap();
        assert!(f.point_in_world(9, 9).is_none());
        assert!(f.point_in_world(1, 1).is_some());
    }

    #[test]
    fn bulk_points_match_single_pixel_back_projection() {
        let k = PinholeIntrinsics::from_hfov(8, 6, 1.2).unwrap();
        let mut values: Vec<f32> = (0..48).map(|i| 0.5 + i as f32 * 0.1).collect();
        values[3] = f32::NAN;
        values[10] = -1.0;
        let pose = world_from_camera_on_base([1.0, -2.0], 0.7, 1.31, 0.1);
        let f = DepthFrame::new(DepthImage::new(8, 6, values).unwrap(), k, pose).unwrap();
        let world = f.points(1, 0.0, 100.0, true);
        let single: Vec<Vec3> = (0..6)
            .flat_map(|v| (0..8).map(move |u| (u, v)))
            .filter_map(|(u, v)| f.point_in_world(u, v))
            .collect();
        assert_eq!(world.len(), 46);
        for (a, b) in world.iter().zip(&single) {
            assert!((*a - *b).length() < 1e-4, "{a} vs {b}");
        }
        let cam = f.points(2, 0.0, 100.0, false);
        assert_eq!(cam[0], k.backproject(0, 0, 0.5));
        assert!(f.points(1, 10.0, 20.0, true).is_empty());
    }
}
