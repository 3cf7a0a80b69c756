//! Memory-graph hot paths on a generated 40 m x 30 m office with 120 objects:
//! attachment (rebuild of the graph on a fixed skeleton), a node picture, a save
//! and load round trip through bytes, and three such floors saved to a file and read
//! back.
//!
//! Run: `cargo bench -p ssmg-graph --bench attach`

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use glam::Vec3;
use nalgebra::{Isometry3, Point2};
use ssmg_graph::{FloorMemories, Memory, MemoryConfig, PictureConfig, Ssmg};
use ssmg_map::{
    Cell, CellState, Grid, GridSpec, ObjectMap, ObjectMapConfig, ObjectView, OccupancyGrid,
};
use ssmg_plan::{FloorGraph, FloorLink, FloorPoint};

fn office() -> Memory {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 800, 600).unwrap();
    let mut st = Grid::new(spec, CellState::Occupied);
    for y in 10..590 {
        for x in 10..790 {
            let corridor = (x % 160) < 30 || (y % 150) < 30;
            let wall = (x % 160) == 30 || (y % 150) == 30;
            let door = (x % 160 == 30 && (y % 150) > 70 && (y % 150) < 90)
                || (y % 150 == 30 && (x % 160) > 90 && (x % 160) < 110);
            if corridor || !wall || door {
                *st.get_mut(Cell::new(x, y)).unwrap() = CellState::Free;
            }
        }
    }
    let config = MemoryConfig::default();
    let occ = OccupancyGrid::from_states(&st, config.occupancy.clone()).unwrap();
    let mut objects = ObjectMap::new(ObjectMapConfig::default()).unwrap();
    let mut k = 0u32;
    for ry in 0..4 {
        for rx in 0..5 {
            for j in 0..6 {
                // Six objects per room, seen from the room's middle.
                let (cx, cy) = (rx as f32 * 8.0 + 5.0, ry as f32 * 7.5 + 4.5);
                let (ox, oy) = (
                    cx - 1.5 + (j % 3) as f32 * 1.2,
                    cy - 1.0 + (j / 3) as f32 * 1.8,
                );
                let pts: Vec<Vec3> = (0..125)
                    .map(|i| {
                        Vec3::new(
                            ox + (i % 5) as f32 * 0.05,
                            oy + ((i / 5) % 5) as f32 * 0.05,
                            0.3 + (i / 25) as f32 * 0.05,
                        )
                    })
                    .collect();
                let view = ObjectView {
                    world_from_camera: Isometry3::translation(f64::from(cx), f64::from(cy), 1.31),
                    caption: format!("object {k}"),
                    score: 0.7,
                    image_png: None,
                };
                objects
                    .fuse_points(["chair", "desk", "plant"][j % 3], &pts, view)
                    .unwrap();
                k += 1;
            }
        }
    }
    Memory::from_maps(occ, objects, config).unwrap()
}

fn bench(c: &mut Criterion) {
    let m = office();
    let skeleton = m.skeleton().unwrap().clone();
    let mut g = Ssmg::new(m.config().graph).unwrap();
    c.bench_function("attach/office_120_objects", |b| {
        b.iter(|| g.rebuild(&skeleton, m.objects(), m.free_mask()));
    });
    let node = m
        .graph()
        .nodes()
        .max_by_key(|n| n.objects.len())
        .unwrap()
        .id;
    c.bench_function("picture/node_512", |b| {
        b.iter(|| m.node_png(node, &PictureConfig::default()).unwrap());
    });
    c.bench_function("persist/to_and_from_bytes", |b| {
        b.iter(|| Memory::from_bytes(&m.to_bytes().unwrap()).unwrap());
    });
    // Three floors of the office, joined by stairs: a file of several floors saved to
    // disk and read back (issue 20's bound is 200 ms).
    let at = |floor: usize| FloorPoint::new(floor, Point2::new(1.0, 1.0));
    let links = (0..2)
        .map(|f| FloorLink {
            a: at(f),
            b: at(f + 1),
            cost_m: 5.0,
        })
        .collect();
    let building = FloorMemories::new(
        vec![m.clone(), m.clone(), m],
        FloorGraph::new(3, links).unwrap(),
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("ssmg-bench-floors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("building.ssmg");
    c.bench_function("persist/three_floors_save_and_load", |b| {
        b.iter(|| {
            building.save(&path).unwrap();
            FloorMemories::load(&path).unwrap()
        });
    });
    std::fs::remove_dir_all(&dir).unwrap();
}

criterion_group!(benches, bench);
criterion_main!(benches);
