//! Per-frame map update cost: one 640 x 480 depth frame into the occupancy grid and the
//! value map, plus one detection into the object map, on a 1000 x 1000 grid; and a
//! detector's box turned into its mask.
//!
//! Run: `cargo bench -p ssmg-map --bench integrate`

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use glam::Vec3;
use ssmg_map::testing::BoxScene;
use ssmg_map::{
    BoxMaskConfig, BoxMasker, DepthFrame, Detection, GridSpec, InstanceMask, ObjectMap,
    ObjectMapConfig, OccupancyConfig, OccupancyGrid, PinholeIntrinsics, PixelBox, ValueMap,
    frontiers, world_from_camera_on_base,
};

fn setup() -> (DepthFrame, Detection) {
    let scene = BoxScene::room(6.0, 5.0, 2.5, 0.1).with_box(
        Vec3::new(3.5, 2.0, 0.0),
        Vec3::new(4.1, 2.6, 0.8),
        10,
    );
    let k = PinholeIntrinsics::habitat_default();
    let pose = world_from_camera_on_base([1.0, 1.0], 0.45, 1.31, 0.0);
    let (depth, ids) = scene.render(&k, &pose);
    let mask: Vec<bool> = ids.iter().map(|&i| i == 10).collect();
    assert!(mask.iter().filter(|&&b| b).count() > 1000);
    let det = Detection {
        bbox: PixelBox {
            u_min: 0,
            v_min: 0,
            u_max: 640,
            v_max: 480,
        },
        score: 0.8,
        category: "cabinet".into(),
        mask: InstanceMask::new(640, 480, mask).unwrap(),
    };
    (DepthFrame::new(depth, k, pose).unwrap(), det)
}

/// The pixel box around a mask's set pixels.
fn bbox_of(mask: &InstanceMask) -> PixelBox {
    let w = mask.width();
    let set: Vec<(usize, usize)> = (0..mask.bits().len())
        .filter(|&i| mask.bits()[i])
        .map(|i| (i % w, i / w))
        .collect();
    PixelBox {
        u_min: set.iter().map(|p| p.0).min().unwrap(),
        v_min: set.iter().map(|p| p.1).min().unwrap(),
        u_max: set.iter().map(|p| p.0).max().unwrap() + 1,
        v_max: set.iter().map(|p| p.1).max().unwrap() + 1,
    }
}

fn bench(c: &mut Criterion) {
    let (frame, det) = setup();
    let spec = GridSpec::centered(0.05, [3.0, 2.5], 1000).unwrap();
    let mut occ = OccupancyGrid::new(spec, OccupancyConfig::default()).unwrap();
    let mut values = ValueMap::new(spec);
    let mut objects = ObjectMap::new(ObjectMapConfig::default()).unwrap();
    c.bench_function("frame_640x480_occupancy_value_object", |b| {
        b.iter(|| {
            let fp = occ.integrate(&frame).unwrap();
            values.fuse(&fp, 0.6).unwrap();
            objects
                .fuse_detection(&det, &frame, String::new(), None)
                .unwrap()
        });
    });
    c.bench_function("occupancy_integrate_640x480", |b| {
        b.iter(|| occ.integrate(&frame).unwrap());
    });
    // A hand-held camera, rolled and pitched: its columns' rays spread over several
    // directions, so they are grouped ray by ray.
    let scene = BoxScene::room(6.0, 5.0, 2.5, 0.1);
    let k = PinholeIntrinsics::habitat_default();
    let roll = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.5);
    let pose = world_from_camera_on_base([1.0, 1.0], 0.45, 1.4, 0.3) * roll;
    let (depth, _) = scene.render(&k, &pose);
    let rolled = DepthFrame::new(depth, k, pose).unwrap();
    c.bench_function("occupancy_integrate_640x480_handheld", |b| {
        b.iter(|| occ.integrate(&rolled).unwrap());
    });
    let fp = occ.integrate(&frame).unwrap();
    c.bench_function("value_fuse_footprint", |b| {
        b.iter(|| values.fuse(&fp, 0.6).unwrap());
    });
    c.bench_function("object_fuse_detection", |b| {
        b.iter(|| {
            objects
                .fuse_detection(&det, &frame, String::new(), None)
                .unwrap()
        });
    });
    // A detector's box over the cabinet: the box to its mask, as for a box-only detector.
    let bbox = bbox_of(&det.mask);
    let mut masker = BoxMasker::new(BoxMaskConfig::default()).unwrap();
    c.bench_function("box_mask_640x480", |b| {
        b.iter(|| masker.mask(&frame, bbox).unwrap());
    });
    c.bench_function("navigable_mask_1000x1000", |b| {
        b.iter(|| occ.navigable_mask());
    });
    c.bench_function("frontiers_1000x1000", |b| {
        b.iter(|| frontiers(&occ, 5));
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
