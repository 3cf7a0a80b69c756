//! Frames of a camera carried by hand through a generated house, with a depth sensor's
//! flaws, written for a bag writer: what the replay benchmark
//! (`docs/bench/replay_speed.py --handheld`) replays.
//!
//! ```text
//! cargo run --release -p ssmg-ros2 --example handheld_frames -- \
//!     --frames 1000 --size 640x480 --sensor structured-light --out DIR
//! ```
//!
//! Writes `DIR/N.rgb` (rgb8 bytes), `DIR/N.depth` (float32 little-endian metres, NaN
//! where the sensor has no reading) and `DIR/manifest.json` in the form
//! `ssmg-ros2/tests/peer/write_bag.py` reads (the depth written as `16UC1`, a Kinect's
//! millimetres, 0 for no reading, unless the sensor is `ideal`), with the bag to go into
//! `DIR/bag`. The camera walks at 30 Hz with `HandheldMotion::default()` (rolled up to 8
//! degrees, pitched 5 to 25 degrees down), with a Kinect's 57-degree field of view.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::path::PathBuf;

use serde_json::json;
use ssmg_sim::sim::{Camera, DepthNoise, DepthSensor, HandheldMotion, handheld_path};

fn arg(name: &str, default: &str) -> String {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
        .unwrap_or_else(|| default.to_owned())
}

fn main() {
    let frames: usize = arg("--frames", "1000").parse().expect("--frames N");
    let size = arg("--size", "640x480");
    let (w, h) = size.split_once('x').expect("--size WxH");
    let (w, h): (usize, usize) = (w.parse().expect("width"), h.parse().expect("height"));
    let sensor: DepthSensor = arg("--sensor", "structured-light")
        .parse()
        .expect("--sensor");
    let out = PathBuf::from(arg("--out", "handheld-frames"));
    std::fs::create_dir_all(&out).expect("--out DIR");
    let world = ssmg_sim::world::generate(ssmg_sim::world::BuildingKind::House, 4).unwrap();
    let camera = Camera {
        intrinsics: ssmg_map::PinholeIntrinsics::from_hfov(w, h, 57f32.to_radians()).unwrap(),
        height_m: 1.35,
        max_range_m: 12.0,
    };
    let path = handheld_path(&world, &HandheldMotion::default(), frames, 5);
    assert!(!path.is_empty(), "the world has no room to walk");
    let noise = DepthNoise::of(sensor, 5);
    let mut entries = Vec::new();
    for (i, pose) in path.iter().enumerate() {
        let mut render = camera.render_posed(&world, pose).unwrap();
        if let Some(n) = &noise {
            n.apply(&mut render, &world);
        }
        let rgb = out.join(format!("{i}.rgb"));
        let depth = out.join(format!("{i}.depth"));
        std::fs::write(&rgb, render.rgb.data()).unwrap();
        let bytes: Vec<u8> = render
            .depth
            .data()
            .iter()
            .flat_map(|d| d.to_le_bytes())
            .collect();
        std::fs::write(&depth, bytes).unwrap();
        let (t, q) = (pose.translation.vector, pose.rotation.quaternion());
        entries.push(json!({
            "stamp_ns": 1_700_000_000_000_000_000i64 + i as i64 * 33_333_333,
            "rgb": rgb, "depth": depth,
            "camera_pose": [t.x, t.y, t.z, q.i, q.j, q.k, q.w],
        }));
    }
    let k = camera.intrinsics;
    let manifest = json!({
        "out": out.join("bag"),
        "frames": entries,
        "depth_encoding": if noise.is_some() { "16UC1" } else { "32FC1" },
        "camera": {"width": k.width(), "height": k.height(), "fx": k.fx(), "fy": k.fy(),
                   "cx": k.cx(), "cy": k.cy(), "height_m": camera.height_m},
    });
    let path = out.join("manifest.json");
    std::fs::write(&path, manifest.to_string()).unwrap();
    println!("{}", path.display());
}
