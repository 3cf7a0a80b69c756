//! A footprint's clearance to the occupied cells near it, the safety filter's query
//! per rollout sample: a disc's closed form, a 0.5 x 0.4 m rectangle against the cells
//! as parry2d cuboids (exact), and against the cells' centres as a point cloud (what
//! the map's inflation measures; not the distance to the squares).
//!
//! Run: `cargo bench -p ssmg-map --bench footprint`

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point2;
use ssmg_map::{Cell, Footprint, Grid, GridSpec, Square};

fn squares() -> Vec<Square> {
    // A room corner and a chair leg within 1.5 m of the base: about a hundred cells.
    let spec = GridSpec::new(0.05, [0.0, 0.0], 60, 60).unwrap();
    let mut occ = Grid::new(spec, false);
    for k in 0..60 {
        occ[Cell::new(k, 10)] = true;
        occ[Cell::new(45, k)] = true;
    }
    occ[Cell::new(30, 36)] = true;
    occ[Cell::new(31, 36)] = true;
    Square::occupied_near(&occ, Point2::new(1.5, 1.5), 1.5)
}

fn bench(c: &mut Criterion) {
    let cells = squares();
    assert!(cells.len() > 80, "{}", cells.len());
    let at = Point2::new(1.5, 1.2);
    let disc = Footprint::disc(0.17).unwrap();
    let rect =
        Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]]).unwrap();
    let mut g = c.benchmark_group("footprint_clearance");
    g.bench_function("disc_closed_form", |b| {
        b.iter(|| disc.clearance_m(std::hint::black_box(at), 0.3, &cells));
    });
    g.bench_function("rectangle_cuboids", |b| {
        b.iter(|| rect.clearance_m(std::hint::black_box(at), 0.3, &cells));
    });
    let centres: Vec<Point2<f64>> = cells
        .iter()
        .map(|s| s.min_in_world + nalgebra::Vector2::new(s.side_m / 2.0, s.side_m / 2.0))
        .collect();
    g.bench_function("rectangle_centre_points", |b| {
        b.iter(|| {
            let p = std::hint::black_box(at);
            centres
                .iter()
                .map(|&q| rect.distance_to_point_m(p, 0.3, q))
                .fold(f64::INFINITY, f64::min)
        });
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
