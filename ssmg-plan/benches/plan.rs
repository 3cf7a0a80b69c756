//! Visit-order solvers, A* and smoothing.
//!
//! Run: `cargo bench -p ssmg-plan --bench plan` (the gap report is the example
//! `plan_quality`).

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use ssmg_map::{Cell, Footprint, Grid, GridSpec};
use ssmg_plan::testing::random_instance as instance;
use ssmg_plan::{
    Auto, Exact, FootprintCells, GeodesicMatrix, LongHorizon, Problem, Reachable, SmoothConfig,
    TwoOpt, VisitOrderSolver, astar, astar_footprint, coarsen, geodesic_matrix, nearest_navigable,
    reachable_from, smooth_path,
};

fn bench(c: &mut Criterion) {
    let p200 = instance(200, 7);
    let p12 = instance(12, 3);
    let p16 = instance(16, 5);
    let solvers: [(&str, &dyn VisitOrderSolver, &Problem); 5] = [
        ("auto_n200", &Auto::default(), &p200),
        ("two_opt_n200", &TwoOpt, &p200),
        ("lhp_4_starts_n200", &LongHorizon::default(), &p200),
        ("exact_n12", &Exact, &p12),
        ("exact_n16", &Exact, &p16),
    ];
    for (name, solver, problem) in solvers {
        c.bench_function(name, |b| {
            b.iter(|| solver.solve_default(problem).unwrap().expected_cost);
        });
    }
    // A* across a 20 x 20 m office-like grid with walls and doors.
    let spec = GridSpec::new(0.05, [0.0, 0.0], 400, 400).unwrap();
    let mut nav = Grid::new(spec, true);
    for k in 1..4 {
        for i in 0..400 {
            if (i % 100) > 10 {
                *nav.get_mut(Cell::new(k * 100, i)).unwrap() = false;
                *nav.get_mut(Cell::new(i, k * 100)).unwrap() = false;
            }
        }
    }
    let (s, g) = (Cell::new(5, 5), Cell::new(395, 395));
    c.bench_function("astar_400x400", |b| {
        b.iter(|| astar(&nav, s, g).unwrap().length_m);
    });
    // A short path on a 60 x 60 m map (willow-sized): the cost should follow the
    // cells searched, not the map.
    let big = Grid::new(GridSpec::new(0.05, [0.0, 0.0], 1200, 1200).unwrap(), true);
    let (near_s, near_g) = (Cell::new(600, 600), Cell::new(640, 610));
    c.bench_function("astar_2m_on_1200x1200", |b| {
        b.iter(|| astar(&big, near_s, near_g).unwrap().length_m);
    });
    c.bench_function("coarsen_4x_1200x1200", |b| {
        b.iter(|| coarsen(&big, 4).data().len());
    });
    // The visit-order planner's distances: the robot and 12 frontier points within
    // 10 m of it, on the 4x coarsened mask of a 60 x 60 m map with walls every 5 m.
    let mut walled = Grid::new(GridSpec::new(0.2, [0.0, 0.0], 300, 300).unwrap(), true);
    for k in 1..12 {
        for i in 0..300 {
            if (i % 25) > 4 {
                *walled.get_mut(Cell::new(k * 25, i)).unwrap() = false;
                *walled.get_mut(Cell::new(i, k * 25)).unwrap() = false;
            }
        }
    }
    let points: Vec<nalgebra::Point2<f64>> = (0..13)
        .map(|k| {
            let a = f64::from(k) * 0.48;
            let r = 2.0 + f64::from(k % 4) * 2.5;
            nalgebra::Point2::new(31.1 + r * a.cos(), 31.1 + r * a.sin())
        })
        .collect();
    c.bench_function("geodesic_matrix_13_points_on_300x300", |b| {
        b.iter(|| geodesic_matrix(&walled, &points).reachable_from(0).len());
    });
    // The plan of the next step over the same mask, the robot's point moved: one search.
    let kept = GeodesicMatrix::new(walled.clone(), points.clone());
    let mut moved = points.clone();
    moved[0].x += 0.25;
    c.bench_function(
        "geodesic_matrix_update_start_moved_13_points_on_300x300",
        |b| {
            b.iter(|| {
                kept.clone()
                    .update(walled.clone(), moved.clone())
                    .matrix()
                    .reachable_from(0)
                    .len()
            });
        },
    );
    let path = astar(&nav, s, g).unwrap();
    c.bench_function("smooth_astar_path", |b| {
        b.iter(|| {
            smooth_path(&path.points_in_world, &nav, &SmoothConfig::default())
                .unwrap()
                .points_in_world
                .len()
        });
    });
}

/// Smoothing a path of `n` points 5 cm apart (a gentle wave on an open map), with
/// each LDL the build has; and the safety filter's QP shape (two variables, 40
/// barrier rows) on each. `cargo bench -p ssmg-plan --features faer --bench plan ldl`
/// compares the two.
fn ldl(c: &mut Criterion) {
    use ssmg_plan::Ldl;
    let backends: &[Ldl] = if cfg!(feature = "faer") {
        &[Ldl::Qdldl, Ldl::Faer]
    } else {
        &[Ldl::Qdldl]
    };
    for n in [100usize, 1000, 5000] {
        let w = n + 40;
        let nav = Grid::new(GridSpec::new(0.05, [0.0, 0.0], w, 80).unwrap(), true);
        let path: Vec<nalgebra::Point2<f64>> = (0..n)
            .map(|k| {
                let x = 1.0 + k as f64 * 0.05;
                nalgebra::Point2::new(x, 2.0 + 0.5 * (x / 3.0).sin())
            })
            .collect();
        for &ldl in backends {
            let config = SmoothConfig {
                max_points: n,
                ldl,
                ..SmoothConfig::default()
            };
            let out = smooth_path(&path, &nav, &config).unwrap();
            assert_eq!(out.status, ssmg_plan::SmoothStatus::Solved, "{n} {ldl:?}");
            c.bench_function(&format!("ldl_smooth_{n}_points_{ldl:?}"), |b| {
                b.iter(|| {
                    smooth_path(&path, &nav, &config)
                        .unwrap()
                        .points_in_world
                        .len()
                });
            });
        }
    }
    for &ldl in backends {
        let method = if ldl == Ldl::Faer { "faer" } else { "qdldl" };
        c.bench_function(&format!("ldl_safety_filter_qp_{ldl:?}"), |b| {
            b.iter(|| safety_shaped_qp(method));
        });
    }
}

/// The safety filter's QP: x = (v, w), a weighted distance to the command, 40 barrier
/// rows on both and the four bounds (`ssmg_policy::SafetyFilter`'s shape).
fn safety_shaped_qp(method: &str) -> f64 {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SupportedConeT,
    };
    let rows = 40;
    let p = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![2.0, 0.2]);
    let q = [-1.0, -0.1];
    let m = rows + 4;
    let mut rowval: Vec<usize> = (0..rows).collect();
    rowval.extend([rows, rows + 1]);
    let mut nzval: Vec<f64> = (0..rows).map(|i| -0.25 * (i as f64 * 0.16).cos()).collect();
    nzval.extend([1.0, -1.0]);
    rowval.extend(0..rows);
    nzval.extend((0..rows).map(|i| -0.05 * (i as f64 * 0.16).sin()));
    rowval.extend([rows + 2, rows + 3]);
    nzval.extend([1.0, -1.0]);
    let a = CscMatrix::new(m, 2, vec![0, rows + 2, 2 * rows + 4], rowval, nzval);
    let mut b: Vec<f64> = (0..rows).map(|i| 0.02 + 0.001 * i as f64).collect();
    b.extend([0.5, 0.0, 1.0, 1.0]);
    let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(m)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .direct_solve_method(method.to_owned())
        .build()
        .unwrap();
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).unwrap();
    solver.solve();
    solver.solution.x[0]
}

/// A 60 x 60 m map of 5 m rooms with 0.5 m doors, at 5 cm.
fn rooms_1200() -> Grid<bool> {
    let mut rooms = Grid::new(GridSpec::new(0.05, [0.0, 0.0], 1200, 1200).unwrap(), true);
    for k in 1..12 {
        for i in 0..1200 {
            if (i % 100) > 10 {
                *rooms.get_mut(Cell::new(k * 100, i)).unwrap() = false;
                *rooms.get_mut(Cell::new(i, k * 100)).unwrap() = false;
            }
        }
    }
    rooms
}

/// The robot's region on [`rooms_1200`]: filled, and kept from step to step.
fn region(c: &mut Criterion) {
    let rooms = rooms_1200();
    let near_s = Cell::new(600, 600);
    c.bench_function("reachable_from_1200x1200_rooms", |b| {
        b.iter(|| reachable_from(&rooms, near_s).data().len());
    });
    // The same region one step later: a 0.5 m patch inside the robot's room blocked
    // (an object seen), then free again; a pair of updates per iteration.
    let mut posted = rooms.clone();
    for iy in 550..560 {
        for ix in 650..660 {
            *posted.get_mut(Cell::new(ix, iy)).unwrap() = false;
        }
    }
    let mut kept_region = Reachable::new(&rooms, near_s);
    c.bench_function("reachable_update_patch_and_back_1200x1200_rooms", |b| {
        b.iter(|| {
            kept_region.update(&posted, near_s);
            kept_region.update(&rooms, near_s);
            kept_region.count()
        });
    });
}

/// A frontier's snap to the navigable mask.
fn snap(c: &mut Criterion) {
    // 1 m at 5 cm, the nearest navigable cell 4 cells away, as beside an inflated
    // wall: the search should cost the cells out to that one, not the 1 m square.
    let mut inflated = Grid::new(GridSpec::new(0.05, [0.0, 0.0], 1200, 1200).unwrap(), true);
    for iy in 0..1200 {
        for ix in 490..508 {
            *inflated.get_mut(Cell::new(ix, iy)).unwrap() = false;
        }
    }
    let beside = Cell::new(504, 550);
    c.bench_function("nearest_navigable_4_cells_away_radius_20", |b| {
        b.iter(|| nearest_navigable(&inflated, beside, 20));
    });
}

/// Paths for a 0.5 x 0.4 m rectangle across a 15 x 15 m map of 5 m rooms with 0.6 m
/// doors (the occupied walls and the mask inflated by the inscribed radius), beside
/// A* for the inscribed disc on the same mask: a path that fits as A*'s does (the
/// inflation's distance transform on top), and one that must turn through a door
/// diagonally off A*'s line (the search over headings).
fn footprint(c: &mut Criterion) {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 300, 300).unwrap();
    let mut occupied = Grid::new(spec, false);
    for k in 0..300 {
        for c in [
            Cell::new(k, 0),
            Cell::new(k, 299),
            Cell::new(0, k),
            Cell::new(299, k),
        ] {
            occupied[c] = true;
        }
        for wall in [100, 200] {
            if !(44..56).contains(&(k % 100)) {
                occupied[Cell::new(wall, k)] = true;
                occupied[Cell::new(k, wall)] = true;
            }
        }
    }
    let rect =
        Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]]).unwrap();
    let clear = ssmg_map::farther_than_m(&occupied, 0.225);
    let nav = Grid::from_vec(
        spec,
        (0..spec.len())
            .map(|i| !occupied.data()[i] && clear.data()[i])
            .collect(),
    )
    .unwrap();
    let cells = FootprintCells::new(&rect, 0.05);
    let shortest = cells.clone().with_inflation_weight(0.0).unwrap();
    for (name, s, g) in [
        ("across_a_room", Cell::new(120, 150), Cell::new(180, 150)),
        ("through_two_doors", Cell::new(50, 50), Cell::new(150, 150)),
    ] {
        c.bench_function(&format!("footprint_{name}_disc_astar"), |b| {
            b.iter(|| astar(&nav, s, g).unwrap().length_m);
        });
        c.bench_function(&format!("footprint_{name}_rectangle"), |b| {
            b.iter(|| {
                astar_footprint(&nav, &occupied, &cells, s, g)
                    .unwrap()
                    .length_m
            });
        });
        c.bench_function(&format!("footprint_{name}_rectangle_no_inflation"), |b| {
            b.iter(|| {
                astar_footprint(&nav, &occupied, &shortest, s, g)
                    .unwrap()
                    .length_m
            });
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench, region, snap, ldl, footprint
}
criterion_main!(benches);
