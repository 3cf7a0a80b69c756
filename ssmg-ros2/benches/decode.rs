//! The cost of a frame arriving as ROS messages: decoding a 640x480 colour and depth
//! image from plain CDR and turning the depth into ssmg's image, against integrating
//! the frame (what the in-process path does anyway).
//!
//! Run: `cargo bench -p ssmg-ros2 --bench decode`. The loopback run over DDS is the
//! `dds_loopback` example (docs/benchmarks.md).

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::{DepthFrame, GridSpec, PinholeIntrinsics};
use ssmg_ros2::convert::{depth_of, rgb_of};
use ssmg_ros2::msg::{self, Bytes, Header, Image, Time};

fn image(encoding: &str, bytes_per_px: u32, data: Vec<u8>) -> Vec<u8> {
    msg::encode(&Image {
        header: Header {
            stamp: Time::from_seconds(1.0),
            frame_id: "camera_color_optical_frame".into(),
        },
        height: 480,
        width: 640,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: 640 * bytes_per_px,
        data: Bytes(data),
    })
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let (w, h) = (640usize, 480usize);
    let color = image("rgb8", 3, (0..w * h * 3).map(|i| (i % 251) as u8).collect());
    // A wall 2 m ahead with a floor below: depth that integrates into free and occupied
    // cells like a real frame.
    let depth_m: Vec<f32> = (0..w * h)
        .map(|i| if i / w > h * 2 / 3 { 1.2 } else { 2.0 })
        .collect();
    let depth = image(
        "32FC1",
        4,
        depth_m.iter().flat_map(|d| d.to_le_bytes()).collect(),
    );
    let k = PinholeIntrinsics::from_hfov(w, h, 79f32.to_radians()).unwrap();
    let pose = ssmg_map::world_from_camera_on_base([0.0, 0.0], 0.0, 0.88, 0.0);
    c.bench_function("decode_rgbd_640x480", |b| {
        b.iter(|| {
            let rgb = rgb_of(&msg::decode::<Image>(&color).unwrap()).unwrap();
            let d = depth_of(&msg::decode::<Image>(&depth).unwrap()).unwrap();
            std::hint::black_box((rgb, d))
        });
    });
    let spec = GridSpec::new(0.05, [-10.0, -10.0], 400, 400).unwrap();
    let frame = DepthFrame::new(
        depth_of(&msg::decode::<Image>(&depth).unwrap()).unwrap(),
        k,
        pose,
    )
    .unwrap();
    let mut memory = Memory::new(spec, MemoryConfig::default()).unwrap();
    c.bench_function("integrate_640x480", |b| {
        b.iter(|| memory.occupancy_mut().integrate(&frame).unwrap());
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
