//! The simulated camera: one 640 x 480 RGB-D frame (depth, instance ids, colour) in a
//! generated house, and one 320 x 240 frame.
//!
//! Run: `cargo bench -p ssmg-sim --bench render`

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use ssmg_sim::sim::Camera;
use ssmg_sim::world::{BuildingKind, generate};

fn bench(c: &mut Criterion) {
    let w = generate(BuildingKind::House, 3).unwrap();
    let main = w.main_component();
    // The middle of the free space, looking along the house.
    let cells: Vec<usize> = (0..main.spec().len()).filter(|&i| main.data()[i]).collect();
    let p = main
        .spec()
        .cell_center(main.spec().cell_at(cells[cells.len() / 2]));
    for (wd, ht) in [(640, 480), (320, 240)] {
        let cam = Camera::new(wd, ht).unwrap();
        c.bench_function(&format!("render/house_{wd}x{ht}"), |b| {
            b.iter(|| cam.render(&w, [p.x, p.y], 0.3).unwrap());
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
