//! ROS messages to ssmg's types and back, checked: an encoding ssmg does not read, or a
//! size that disagrees with the data, is an error that names it, never a panic.

use nalgebra::{Isometry3, Quaternion as NQuaternion, Translation3, UnitQuaternion};
use ssmg_map::{DepthImage, PinholeIntrinsics, RgbImage};

use crate::msg::{
    Bytes, CameraInfo, Header, Image, ImageHead, Quaternion, TfMessage, Transform,
    TransformStamped, Vector3,
};

/// Most pixels an image may have: 16.8 million (4096 x 4096). A larger one is refused
/// before its pixels are converted.
pub const MAX_IMAGE_PIXELS: usize = 1 << 24;

/// Checks that an image of `w` x `h` pixels, rows of `step` bytes, holds
/// `bytes_per_pixel` per pixel and `data_len = step * height` bytes; returns
/// `(width, height, step)`.
fn check_layout(
    (w, h, step): (u32, u32, u32),
    data_len: usize,
    bytes_per_pixel: usize,
    encoding: &str,
) -> Result<(usize, usize, usize), String> {
    let (w, h, step) = (w as usize, h as usize, step as usize);
    if w == 0 || h == 0 {
        return Err(format!("an empty {w} x {h} image"));
    }
    if w.saturating_mul(h) > MAX_IMAGE_PIXELS {
        return Err(format!(
            "{w} x {h} is more than the limit of {MAX_IMAGE_PIXELS} pixels"
        ));
    }
    if step < w * bytes_per_pixel {
        return Err(format!(
            "step {step} is shorter than a row of {w} {encoding} pixels"
        ));
    }
    if data_len != step.saturating_mul(h) {
        return Err(format!(
            "{data_len} bytes of data, expected step {step} x height {h} = {}",
            step.saturating_mul(h)
        ));
    }
    Ok((w, h, step))
}

fn layout(img: &Image, bytes_per_pixel: usize) -> Result<(usize, usize, usize), String> {
    check_layout(
        (img.width, img.height, img.step),
        img.data.0.len(),
        bytes_per_pixel,
        &img.encoding,
    )
}

/// Bytes a pixel of a colour encoding holds and whether red and blue are swapped.
fn colour_encoding(encoding: &str) -> Result<(usize, bool), String> {
    match encoding {
        "rgb8" => Ok((3, false)),
        "bgr8" => Ok((3, true)),
        "rgba8" => Ok((4, false)),
        "bgra8" => Ok((4, true)),
        other => Err(format!(
            "colour encoding {other:?} is not read (rgb8, bgr8, rgba8, bgra8)"
        )),
    }
}

/// Whether an image read without its pixels ([`ImageHead`]) is a colour image
/// [`rgb_of`] reads: encoding, sizes and data length.
pub fn check_rgb(head: &ImageHead) -> Result<(), String> {
    let (bpp, _) = colour_encoding(&head.encoding)?;
    check_layout(
        (head.width, head.height, head.step),
        head.data.0,
        bpp,
        &head.encoding,
    )
    .map(|_| ())
}

/// A colour image from `rgb8`, `bgr8`, `rgba8` or `bgra8`.
pub fn rgb_of(img: &Image) -> Result<RgbImage, String> {
    let (bpp, swap) = colour_encoding(&img.encoding)?;
    let (w, h, step) = layout(img, bpp)?;
    let mut out = Vec::with_capacity(w * h * 3);
    for row in img.data.0.chunks_exact(step) {
        for px in row[..w * bpp].chunks_exact(bpp) {
            if swap {
                out.extend_from_slice(&[px[2], px[1], px[0]]);
            } else {
                out.extend_from_slice(&px[..3]);
            }
        }
    }
    RgbImage::new(w, h, out).map_err(|e| e.to_string())
}

/// Depth in metres from `16UC1` (millimetres; 0 is no reading, which becomes NaN) or
/// `32FC1` (metres, every value as it is). What each value then means is
/// [`ssmg_map::DepthReading`]'s rule, REP 117's: NaN no reading, `+inf` nothing
/// within range, `-inf` too close.
pub fn depth_of(img: &Image) -> Result<DepthImage, String> {
    let big = img.is_bigendian != 0;
    let (w, h, data) = match img.encoding.as_str() {
        "16UC1" | "mono16" => {
            let (w, h, step) = layout(img, 2)?;
            let mut out = Vec::with_capacity(w * h);
            for row in img.data.0.chunks_exact(step) {
                for px in row[..w * 2].chunks_exact(2) {
                    let mm = if big {
                        u16::from_be_bytes([px[0], px[1]])
                    } else {
                        u16::from_le_bytes([px[0], px[1]])
                    };
                    out.push(if mm == 0 {
                        f32::NAN
                    } else {
                        f32::from(mm) * 1e-3
                    });
                }
            }
            (w, h, out)
        }
        "32FC1" => {
            let (w, h, step) = layout(img, 4)?;
            let mut out = Vec::with_capacity(w * h);
            for row in img.data.0.chunks_exact(step) {
                for px in row[..w * 4].chunks_exact(4) {
                    let b = [px[0], px[1], px[2], px[3]];
                    let d = if big {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    out.push(d);
                }
            }
            (w, h, out)
        }
        other => {
            return Err(format!(
                "depth encoding {other:?} is not read (16UC1 millimetres, 32FC1 metres)"
            ));
        }
    };
    DepthImage::new(w, h, data).map_err(|e| e.to_string())
}

/// The pinhole model of a camera info (its `k` matrix; distortion is not undone).
pub fn intrinsics_of(info: &CameraInfo) -> Result<PinholeIntrinsics, String> {
    let k = &info.k;
    PinholeIntrinsics::new(
        k[0] as f32,
        k[4] as f32,
        k[2] as f32,
        k[5] as f32,
        info.width as usize,
        info.height as usize,
    )
    .map_err(|e| format!("camera info: {e}"))
}

/// A colour image as an `rgb8` message (what a camera driver publishes).
pub fn rgb_msg(rgb: &RgbImage, header: Header) -> Image {
    let w = rgb.width() as u32;
    Image {
        header,
        height: rgb.height() as u32,
        width: w,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: w * 3,
        data: Bytes(rgb.data().to_vec()),
    }
}

/// A depth image as a `32FC1` message (metres, little-endian).
pub fn depth_msg(depth: &DepthImage, header: Header) -> Image {
    let w = depth.width() as u32;
    Image {
        header,
        height: depth.height() as u32,
        width: w,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: w * 4,
        data: Bytes(depth.data().iter().flat_map(|d| d.to_le_bytes()).collect()),
    }
}

/// The camera info of a pinhole camera without distortion (`k`, and `p` with no
/// translation): what [`intrinsics_of`] reads back.
pub fn camera_info_of(k: &PinholeIntrinsics, header: Header) -> CameraInfo {
    let (fx, fy, cx, cy) = (
        f64::from(k.fx()),
        f64::from(k.fy()),
        f64::from(k.cx()),
        f64::from(k.cy()),
    );
    CameraInfo {
        header,
        height: k.height() as u32,
        width: k.width() as u32,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..CameraInfo::default()
    }
}

/// A level camera's optical frame (z forward, x right, y down) on a base frame (x
/// forward, z up), `height_m` above it: the static transform a URDF would give.
pub fn base_from_optical(height_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, height_m),
        UnitQuaternion::from_quaternion(NQuaternion::new(0.5, -0.5, 0.5, -0.5)),
    )
}

/// One transform, `header.frame_id` from `child`, as a `tf2_msgs/TFMessage`.
pub fn tf_message(header: Header, child: &str, parent_from_child: &Isometry3<f64>) -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header,
            child_frame_id: child.into(),
            transform: transform_of(parent_from_child),
        }],
    }
}

/// A rigid transform from a ROS transform; its quaternion is normalised, and a
/// non-finite value or a zero quaternion is an error.
pub fn isometry_of(t: &Transform) -> Result<Isometry3<f64>, String> {
    let (v, q) = (&t.translation, &t.rotation);
    let all = [v.x, v.y, v.z, q.x, q.y, q.z, q.w];
    if all.iter().any(|x| !x.is_finite()) {
        return Err("a transform value is not finite".into());
    }
    let nq = NQuaternion::new(q.w, q.x, q.y, q.z);
    if nq.norm() < 1e-9 {
        return Err("a zero quaternion".into());
    }
    Ok(Isometry3::from_parts(
        Translation3::new(v.x, v.y, v.z),
        UnitQuaternion::from_quaternion(nq),
    ))
}

/// The ROS transform of a rigid transform.
pub fn transform_of(iso: &Isometry3<f64>) -> Transform {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Transform {
        translation: Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        rotation: Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn messages_made_from_images_and_cameras_read_back_the_same() {
        let rgb = RgbImage::new(3, 2, (0..18).collect()).unwrap();
        assert_eq!(rgb_of(&rgb_msg(&rgb, Header::default())).unwrap(), rgb);
        let depth = DepthImage::new(2, 2, vec![0.5, 1.5, 3.0, 7.25]).unwrap();
        let back = depth_of(&depth_msg(&depth, Header::default())).unwrap();
        assert_eq!(back.data(), depth.data());
        let k = PinholeIntrinsics::new(300.0, 310.0, 160.0, 120.0, 320, 240).unwrap();
        assert_eq!(
            intrinsics_of(&camera_info_of(&k, Header::default())).unwrap(),
            k
        );
        let iso = Isometry3::new(
            nalgebra::Vector3::new(1.0, -2.0, 0.5),
            nalgebra::Vector3::z() * 0.7,
        );
        // The optical axis looks along the base's x; image down is the base's -z.
        let o = base_from_optical(0.9);
        assert!(
            (o * nalgebra::Point3::new(0.0, 0.0, 1.0) - nalgebra::Point3::new(1.0, 0.0, 0.9))
                .norm()
                < 1e-12
        );
        assert!(
            (o * nalgebra::Point3::new(0.0, 1.0, 0.0) - nalgebra::Point3::new(0.0, 0.0, -0.1))
                .norm()
                < 1e-12
        );
        let m = tf_message(Header::default(), "base_link", &iso);
        let got = isometry_of(&m.transforms[0].transform).unwrap();
        assert!((got.translation.vector - iso.translation.vector).norm() < 1e-12);
        assert!(got.rotation.angle_to(&iso.rotation) < 1e-12);
    }
    use crate::msg::Bytes;

    fn image(encoding: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> Image {
        Image {
            encoding: encoding.into(),
            width: w,
            height: h,
            step,
            data: Bytes(data),
            ..Image::default()
        }
    }

    #[test]
    fn bgr_is_swapped_and_row_padding_skipped() {
        // 2 x 1 pixels with 2 bytes of padding per row.
        let img = image("bgr8", 2, 1, 8, vec![1, 2, 3, 4, 5, 6, 0, 0]);
        assert_eq!(rgb_of(&img).unwrap().data(), &[3, 2, 1, 6, 5, 4]);
    }

    #[test]
    fn millimetres_become_metres_and_zero_no_reading() {
        let img = image("16UC1", 2, 1, 4, vec![0xe8, 0x03, 0, 0]);
        let d = depth_of(&img).unwrap();
        assert!((d.data()[0] - 1.0).abs() < 1e-6);
        assert!(d.data()[1].is_nan());
        // Floats pass as they are: REP 117's NaN, +inf and -inf keep their meaning.
        let values = [2.5f32, f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
        let f: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let d = depth_of(&image("32FC1", 4, 1, 16, f)).unwrap();
        assert!((d.data()[0] - 2.5).abs() < f32::EPSILON);
        assert!(d.data()[1].is_nan());
        assert_eq!(&d.data()[2..], &[f32::INFINITY, f32::NEG_INFINITY]);
    }

    #[test]
    fn regression_wrong_encodings_and_sizes_are_named() {
        let e = rgb_of(&image("yuv422", 2, 1, 4, vec![0; 4])).unwrap_err();
        assert!(e.contains("\"yuv422\" is not read"), "{e}");
        let e = rgb_of(&image("rgb8", 2, 2, 6, vec![0; 11])).unwrap_err();
        assert!(
            e.contains("11 bytes of data, expected step 6 x height 2 = 12"),
            "{e}"
        );
        let e = depth_of(&image("16UC1", 4, 1, 4, vec![0; 4])).unwrap_err();
        assert!(e.contains("step 4 is shorter"), "{e}");
        assert!(
            depth_of(&image("32FC1", 0, 1, 0, vec![]))
                .unwrap_err()
                .contains("empty")
        );
        let e = depth_of(&image("rgb8", 1, 1, 3, vec![0; 3])).unwrap_err();
        assert!(e.contains("depth encoding"), "{e}");
    }

    #[test]
    fn a_transform_round_trips_and_garbage_is_refused() {
        let iso = ssmg_map::world_from_camera_on_base([1.0, 2.0], 0.3, 1.31, 0.1);
        let back = isometry_of(&transform_of(&iso)).unwrap();
        assert!((back.to_homogeneous() - iso.to_homogeneous()).abs().max() < 1e-12);
        let mut t = transform_of(&iso);
        t.rotation = Quaternion::default();
        assert!(isometry_of(&t).unwrap_err().contains("zero quaternion"));
        t.translation.x = f64::NAN;
        assert!(isometry_of(&t).is_err());
    }

    proptest! {
        #[test]
        fn any_image_header_is_read_or_refused_never_a_panic(
            w in 0u32..40, h in 0u32..40, step in 0u32..200, len in 0usize..2000,
            enc in prop::sample::select(vec!["rgb8", "bgr8", "rgba8", "16UC1", "32FC1", "x"]),
            big in any::<bool>(),
        ) {
            let mut img = image(enc, w, h, step, vec![7; len]);
            img.is_bigendian = u8::from(big);
            if let Ok(rgb) = rgb_of(&img) {
                prop_assert_eq!(rgb.data().len(), (w * h * 3) as usize);
            }
            if let Ok(d) = depth_of(&img) {
                prop_assert_eq!(d.data().len(), (w * h) as usize);
            }
        }
    }
}
