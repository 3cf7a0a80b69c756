//! Skeleton extraction: full on real maps (when the floorplans are present) and on a
//! generated office, and incremental after a small edit.
//!
//! Run: `cargo bench -p ssmg-skeleton --bench skeleton`

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use ssmg_map::{Cell, CellRect, CellState, Grid, GridSpec, RosMap};
use ssmg_skeleton::{SkeletonConfig, Skeletonizer};

/// A 40 x 30 m office at 5 cm: a corridor grid with rooms, some with pillars.
fn office() -> Grid<bool> {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 800, 600).unwrap();
    let mut g = Grid::new(spec, false);
    for y in 10..590 {
        for x in 10..790 {
            let corridor = (x % 160) < 30 || (y % 150) < 30;
            let wall = (x % 160) == 30 || (y % 150) == 30;
            let door = (x % 160 == 30 && (y % 150) > 70 && (y % 150) < 90)
                || (y % 150 == 30 && (x % 160) > 90 && (x % 160) < 110);
            let pillar = (x % 160) > 90 && (x % 160) < 100 && (y % 150) > 90 && (y % 150) < 100;
            *g.get_mut(Cell::new(x, y)).unwrap() = (corridor || !wall || door) && !pillar;
        }
    }
    g
}

fn ros_free(name: &str) -> Option<Grid<bool>> {
    let dir = ssmg_map::testing::floorplans_dir()?;
    let map = RosMap::load(dir.join(format!("ros_maps/{name}.yaml"))).ok()?;
    let s = map.states();
    Grid::from_vec(
        *s.spec(),
        s.data().iter().map(|c| *c == CellState::Free).collect(),
    )
    .ok()
}

fn bench(c: &mut Criterion) {
    let mut maps = vec![("office_800x600", office())];
    for name in ["willow_full_0.05", "nav2_warehouse"] {
        if let Some(m) = ros_free(name) {
            maps.push((name, m));
        }
    }
    for (name, free) in &maps {
        c.bench_function(&format!("extract_{name}"), |b| {
            b.iter(|| {
                Skeletonizer::new(SkeletonConfig::default())
                    .unwrap()
                    .extract(free)
                    .node_count()
            });
        });
    }
    // Incremental, the favourable case: a box appears in a closet that is its own
    // component (a room seen through a window, not yet connected).
    let closets = office();
    let spec = *closets.spec();
    let mut wide = Grid::new(
        GridSpec::new(0.05, spec.origin_xy(), spec.width() + 60, spec.height()).unwrap(),
        false,
    );
    for (i, &b) in closets.data().iter().enumerate() {
        let c = spec.cell_at(i);
        *wide.get_mut(c).unwrap() = b;
    }
    for y in 400..440 {
        for x in 815..850 {
            *wide.get_mut(Cell::new(x, y)).unwrap() = true;
        }
    }
    let closets = wide;
    let mut boxed = closets.clone();
    for y in 415..425 {
        for x in 828..838 {
            *boxed.get_mut(Cell::new(x, y)).unwrap() = false;
        }
    }
    let closet_dirty = CellRect {
        min_ix: 828,
        min_iy: 415,
        max_ix: 837,
        max_iy: 424,
    };
    c.bench_function("update_office_closet_box", |b| {
        b.iter_batched(
            || {
                let mut sk = Skeletonizer::new(SkeletonConfig::default()).unwrap();
                sk.extract(&closets);
                sk
            },
            |mut sk| sk.update(&boxed, Some(closet_dirty)).node_count(),
            criterion::BatchSize::LargeInput,
        );
    });
    // Incremental, the unfavourable case: a 1 m box appears in one room of the office,
    // whose free space is one component (falls back to a full extraction).
    let free = office();
    let mut edited = free.clone();
    for y in 200..220 {
        for x in 200..220 {
            *edited.get_mut(Cell::new(x, y)).unwrap() = false;
        }
    }
    let dirty = CellRect {
        min_ix: 200,
        min_iy: 200,
        max_ix: 219,
        max_iy: 219,
    };
    c.bench_function("update_office_after_1m_box", |b| {
        b.iter_batched(
            || {
                let mut sk = Skeletonizer::new(SkeletonConfig::default()).unwrap();
                sk.extract(&free);
                sk
            },
            |mut sk| sk.update(&edited, Some(dirty)).node_count(),
            criterion::BatchSize::LargeInput,
        );
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = bench
}
criterion_main!(benches);
