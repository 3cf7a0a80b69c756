// Each target uses a part of this module.
#![allow(dead_code)]
//! What the ROS 2 targets share: a pairer with a camera, its pose and a colour image
//! ready, a frame to pair, and a small map to integrate what comes out into.

use ssmg_map::{DepthImage, GridSpec, OccupancyConfig, OccupancyGrid, PinholeIntrinsics};
use ssmg_ros2::convert::{base_from_optical, camera_info_of, depth_of, transform_of};
use ssmg_ros2::msg::{Header, Image, Time, TransformStamped};
use ssmg_ros2::pair::{DepthInput, FramePairer, Paired};
use ssmg_ros2::replay::Topics;

pub const STAMP: Time = Time { sec: 100, nanosec: 0 };

pub fn header(frame: &str) -> Header {
    Header { stamp: STAMP, frame_id: frame.into() }
}

/// A pairer that has the camera's info, its mount and pose (with `odom` set) and a
/// colour stamp, unless the target replaces one of them.
pub fn pairer(info: bool, odom: bool) -> FramePairer {
    let mut p = FramePairer::new(Topics::default(), true);
    let mount = TransformStamped {
        header: header("base_link"),
        child_frame_id: "cam".into(),
        transform: transform_of(&base_from_optical(1.0)),
    };
    let _ = p.transform(&mount, true);
    if odom {
        let t = TransformStamped {
            header: header("odom"),
            child_frame_id: "base_link".into(),
            transform: transform_of(&nalgebra::Isometry3::identity()),
        };
        let _ = p.transform(&t, false);
    }
    if info {
        let k = PinholeIntrinsics::from_hfov(16, 12, 1.2).unwrap_or_else(|_| unreachable!());
        let _ = p.camera_info(&camera_info_of(&k, header("cam")));
    }
    p.colour(&STAMP, None);
    p
}

/// A good depth frame of the camera.
pub fn good_depth() -> DepthInput {
    DepthInput {
        header: header("cam"),
        image: DepthImage::new(16, 12, vec![2.0; 16 * 12]).map_err(|e| e.to_string()),
    }
}

/// A depth image message as the node reads it.
pub fn depth_input(img: &Image) -> DepthInput {
    DepthInput { image: depth_of(img), header: img.header.clone() }
}

/// Everything the pairer decides, integrated into a small grid with an extent: what
/// the node does with a frame.
pub fn integrate_all(p: &mut FramePairer) {
    let mut out = Vec::new();
    p.poll(1e9, &mut out);
    p.finish(&mut out);
    let config = OccupancyConfig { max_extent_m: 20.0, ..OccupancyConfig::default() };
    let Ok(spec) = GridSpec::on_lattice(0.05, [0.0, 0.0], 100) else { return };
    let Ok(mut grid) = OccupancyGrid::new(spec, config) else { return };
    for paired in out {
        if let Paired::Frame(f) = paired {
            let _ = grid.integrate(&f.frame);
            assert!(grid.spec().width() <= 801 && grid.spec().height() <= 801);
        }
    }
}
