//! Arrays and poses from Python, checked: a wrong dtype is a `TypeError`, a wrong shape
//! a `ValueError`, each naming the argument and what was expected.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use ssmg_map::{DepthFrame, DepthImage, PinholeIntrinsics, RgbImage};

/// What an image argument must look like.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `(H, W, 3)`.
    Rgb,
    /// `(H, W)` or `(H, W, 1)`.
    Depth,
    /// `(H, W)`.
    Mask,
}

/// Most pixels an image argument may have: 16.8 million (4096 x 4096), as for images
/// from ROS. A larger array is refused before anything is copied (a broadcast array
/// of (60000, 60000, 3) takes no memory until it is copied).
pub const MAX_IMAGE_PIXELS: usize = 1 << 24;

/// Most cells a mask argument may have (a skeleton's free space): 67 million
/// (8192 x 8192, a 410 m square at 5 cm).
pub const MAX_MASK_CELLS: usize = 1 << 26;

impl Layout {
    const fn limit(self) -> usize {
        match self {
            Self::Rgb | Self::Depth => MAX_IMAGE_PIXELS,
            Self::Mask => MAX_MASK_CELLS,
        }
    }

    const fn expected(self) -> &'static str {
        match self {
            Self::Rgb => "(H, W, 3)",
            Self::Depth => "(H, W) or (H, W, 1)",
            Self::Mask => "(H, W)",
        }
    }

    /// `(height, width)` of a shape in this layout, or the reason it is not one.
    pub fn size_of(self, shape: &[usize]) -> Result<(usize, usize), String> {
        let ok = match (self, shape) {
            (Self::Rgb, [h, w, 3]) | (Self::Depth, [h, w] | [h, w, 1]) | (Self::Mask, [h, w]) => {
                Some((*h, *w))
            }
            _ => None,
        };
        match ok {
            Some((h, w)) if h.saturating_mul(w) > self.limit() => Err(format!(
                "shape {} is more than the limit of {} pixels",
                shape_text(shape),
                self.limit()
            )),
            Some((h, w)) if h > 0 && w > 0 => Ok((h, w)),
            Some(_) => Err(format!("an empty image, shape {}", shape_text(shape))),
            None => Err(format!(
                "shape {}, expected {}",
                shape_text(shape),
                self.expected()
            )),
        }
    }
}

/// `(480, 640, 3)`.
pub fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(ToString::to_string).collect();
    if parts.len() == 1 {
        format!("({},)", parts[0])
    } else {
        format!("({})", parts.join(", "))
    }
}

/// A typed array and its `(height, width)`.
type WithSize<'py, T> = (Bound<'py, PyArrayDyn<T>>, (usize, usize));

/// The array behind `obj`, with its dtype checked.
fn typed<'py, T: numpy::Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    dtype: &str,
    layout: Layout,
) -> PyResult<WithSize<'py, T>> {
    let Ok(untyped) = obj.cast::<PyUntypedArray>() else {
        let got = obj.get_type().name()?;
        return Err(PyTypeError::new_err(format!(
            "{name} must be a numpy array of shape {} and dtype {dtype}, got {got}",
            layout.expected()
        )));
    };
    let size = layout
        .size_of(untyped.shape())
        .map_err(|why| PyValueError::new_err(format!("{name}: {why}")))?;
    let Ok(array) = obj.cast::<PyArrayDyn<T>>() else {
        let got = untyped.dtype().str()?;
        return Err(PyTypeError::new_err(format!(
            "{name} must have dtype {dtype}, got {got}"
        )));
    };
    Ok((array.clone(), size))
}

/// The array's elements in row-major order: read in place when it is C-contiguous,
/// gathered otherwise; copied once.
fn owned<T: numpy::Element + Copy>(array: &Bound<'_, PyArrayDyn<T>>) -> Vec<T> {
    let ro = array.readonly();
    match ro.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => ro.as_array().iter().copied().collect(),
    }
}

/// A colour image from an `(H, W, 3) uint8` array (copied once into the image the
/// navigator keeps).
pub fn rgb(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<RgbImage> {
    let (array, (h, w)) = typed::<u8>(obj, name, "uint8", Layout::Rgb)?;
    RgbImage::new(w, h, owned(&array)).map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

/// A depth image in metres from an `(H, W)` or `(H, W, 1) float32` array.
pub fn depth(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<DepthImage> {
    let (array, (h, w)) = typed::<f32>(obj, name, "float32", Layout::Depth)?;
    DepthImage::new(w, h, owned(&array)).map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

/// A boolean mask `(H, W)`, row-major, with its size.
pub fn mask(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<bool>, (usize, usize))> {
    let (array, size) = typed::<bool>(obj, name, "bool", Layout::Mask)?;
    Ok((owned(&array), size))
}

/// A posed depth frame from Python's pieces: intrinsics `(fx, fy, cx, cy)`, or a pinhole
/// of `hfov_deg` over the image.
pub fn depth_frame(
    depth: &Bound<'_, PyAny>,
    world_from_camera: &Bound<'_, PyAny>,
    intrinsics: Option<(f32, f32, f32, f32)>,
    hfov_deg: f64,
) -> PyResult<DepthFrame> {
    let depth = self::depth(depth, "depth")?;
    let pose = pose4(world_from_camera, "world_from_camera")?;
    let (w, h) = (depth.width(), depth.height());
    let k = match intrinsics {
        Some((fx, fy, cx, cy)) => PinholeIntrinsics::new(fx, fy, cx, cy, w, h),
        None => PinholeIntrinsics::from_hfov(w, h, (hfov_deg as f32).to_radians()),
    }
    .map_err(|e| PyValueError::new_err(format!("intrinsics: {e}")))?;
    DepthFrame::new(depth, k, pose).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Nested lists of floats from a list or an array (`what` says what it should be).
pub fn floats<'py, T: FromPyObjectOwned<'py>>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    what: &str,
) -> PyResult<T> {
    let list = if obj.hasattr("tolist")? {
        obj.call_method0("tolist")?
    } else {
        obj.clone()
    };
    list.extract()
        .map_err(|_| PyTypeError::new_err(format!("{name} must be {what}")))
}

/// The rigid transform of a 4 x 4 matrix, or why it is not one.
pub fn isometry_of(m: &[[f64; 4]; 4]) -> Result<Isometry3<f64>, String> {
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return Err("has a value that is not finite".into());
    }
    let homogeneous = m[3][..3].iter().all(|v| v.abs() < 1e-12) && (m[3][3] - 1.0).abs() < 1e-12;
    if !homogeneous {
        return Err(format!("last row is {:?}, expected [0, 0, 0, 1]", m[3]));
    }
    let r = Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    );
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > 1e-4 || (r.determinant() - 1.0).abs() > 1e-4 {
        return Err("its rotation block is not a rotation".into());
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Ok(Isometry3::from_parts(
        Translation3::new(m[0][3], m[1][3], m[2][3]),
        rotation,
    ))
}

/// A `world_from_camera` pose from a 4 x 4 array (any float dtype) or nested lists.
pub fn pose4(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Isometry3<f64>> {
    let m: [[f64; 4]; 4] = floats(obj, name, "a 4 x 4 array of floats")?;
    isometry_of(&m).map_err(|why| PyValueError::new_err(format!("{name} {why}")))
}

/// A `(x_m, y_m, yaw_rad)` pose, finite.
pub fn pose2(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<ssmg_policy::Pose2> {
    let (x, y, yaw): (f64, f64, f64) = obj
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("{name} must be a tuple (x_m, y_m, yaw_rad)")))?;
    let p = ssmg_policy::Pose2::new(x, y, yaw);
    if p.is_finite() {
        Ok(p)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} ({x}, {y}, {yaw}) is not finite"
        )))
    }
}

/// A colour image as an `(H, W, 3) uint8` array (a copy).
pub fn rgb_array<'py>(py: Python<'py>, image: &RgbImage) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_slice(py, image.data())
        .reshape([image.height(), image.width(), 3])?
        .into_any())
}

/// A depth image as an `(H, W) float32` array (a copy).
pub fn depth_array<'py>(py: Python<'py>, depth: &DepthImage) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_slice(py, depth.data())
        .reshape([depth.height(), depth.width()])?
        .into_any())
}

/// A pose as a 4 x 4 float64 array.
pub fn pose_array<'py>(py: Python<'py>, pose: &Isometry3<f64>) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = matrix_of(pose).iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat).reshape([4, 4])?.into_any())
}

/// A 4 x 4 nested list of a pose, for Python.
pub fn matrix_of(pose: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = pose.to_homogeneous();
    let mut out = [[0.0; 4]; 4];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn layouts_accept_their_shapes_and_name_the_expected_one_otherwise() {
        assert_eq!(Layout::Rgb.size_of(&[480, 640, 3]), Ok((480, 640)));
        assert_eq!(Layout::Depth.size_of(&[480, 640]), Ok((480, 640)));
        assert_eq!(Layout::Depth.size_of(&[480, 640, 1]), Ok((480, 640)));
        let e = Layout::Rgb.size_of(&[480, 640]).unwrap_err();
        assert_eq!(e, "shape (480, 640), expected (H, W, 3)");
        // Checked before any copy: a broadcast (60000, 60000, 3) frame aborted.
        let e = Layout::Rgb.size_of(&[60_000, 60_000, 3]).unwrap_err();
        assert!(e.contains("more than the limit of 16777216 pixels"), "{e}");
        assert!(Layout::Depth.size_of(&[1, 30_000_000]).is_err());
        assert!(Layout::Mask.size_of(&[8192, 8192]).is_ok());
        let e = Layout::Depth.size_of(&[480, 640, 3]).unwrap_err();
        assert!(e.contains("(H, W) or (H, W, 1)"), "{e}");
        assert!(Layout::Mask.size_of(&[0, 4]).unwrap_err().contains("empty"));
        assert_eq!(shape_text(&[5]), "(5,)");
    }

    #[test]
    fn a_matrix_that_is_not_rigid_is_refused_with_its_fault() {
        let mut m = matrix_of(&Isometry3::identity());
        assert!(isometry_of(&m).is_ok());
        m[0][0] = 2.0;
        assert!(isometry_of(&m).unwrap_err().contains("not a rotation"));
        let mut m = matrix_of(&Isometry3::identity());
        m[3][0] = 1.0;
        assert!(isometry_of(&m).unwrap_err().contains("last row"));
        let mut m = matrix_of(&Isometry3::identity());
        m[1][3] = f64::NAN;
        assert!(isometry_of(&m).unwrap_err().contains("not finite"));
    }

    proptest! {
        #[test]
        fn a_pose_round_trips_through_its_matrix(
            x in -50.0f64..50.0, y in -50.0f64..50.0, z in 0.0f64..3.0,
            yaw in -3.1f64..3.1, pitch in -1.0f64..1.0,
        ) {
            let pose = ssmg_map::world_from_camera_on_base([x, y], yaw, z, pitch);
            let back = isometry_of(&matrix_of(&pose)).unwrap();
            let d = (back.to_homogeneous() - pose.to_homogeneous()).abs().max();
            prop_assert!(d < 1e-9, "{d}");
        }

        #[test]
        fn any_shape_is_accepted_or_refused_never_a_panic(
            shape in proptest::collection::vec(0usize..5, 0..5),
        ) {
            for layout in [Layout::Rgb, Layout::Depth, Layout::Mask] {
                if let Ok((h, w)) = layout.size_of(&shape) {
                    prop_assert!(h > 0 && w > 0);
                    prop_assert_eq!(shape[0], h);
                    prop_assert_eq!(shape[1], w);
                }
            }
        }
    }
}
