//! Property and integration tests of `ssmg-plan`.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

use nalgebra::Point2;
use proptest::prelude::*;
use ssmg_map::{Cell, Grid, GridSpec};
use ssmg_plan::{
    Budget, Exact, LongHorizon, Problem, SmoothConfig, Tour, TwoOpt, VisitOrderSolver, astar,
    distance_field_m, euclidean_matrix, geodesic_matrix, nearest_navigable,
    nearest_navigable_where, nearest_neighbour, probability_per_distance, reachable_counted,
    reachable_from, smooth_path, solver_by_name,
};

/// Points in a 30 m square, beliefs in [0, 10], tau = 2 (the quality-report setting).
fn instance() -> impl Strategy<Value = Problem> {
    (2usize..11).prop_flat_map(|n| {
        (
            prop::collection::vec((0.0f64..30.0, 0.0f64..30.0), n),
            prop::collection::vec(0.0f64..10.0, n),
            0..n,
        )
            .prop_map(|(pts, beliefs, start)| {
                let pts: Vec<Point2<f64>> =
                    pts.into_iter().map(|(x, y)| Point2::new(x, y)).collect();
                Problem::from_beliefs(start, &euclidean_matrix(&pts), &beliefs, 2.0).unwrap()
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn every_solver_returns_a_permutation_from_the_start(p in instance()) {
        for name in ["auto", "two-opt", "lhp", "exact"] {
            let s = solver_by_name(name).unwrap().solve_default(&p).unwrap();
            prop_assert!(p.is_order(&s.order), "{}: {:?}", name, s.order);
            prop_assert!((p.expected_cost(&s.order).unwrap() - s.expected_cost).abs() <= 1e-9 * s.expected_cost.max(1.0));
        }
    }

    #[test]
    fn local_search_never_ends_worse_than_it_starts(p in instance()) {
        let nn = p.expected_cost(&nearest_neighbour(&p)).unwrap();
        let ratio = p.expected_cost(&probability_per_distance(&p)).unwrap();
        let two = TwoOpt.solve_default(&p).unwrap().expected_cost;
        prop_assert!(two <= nn + 1e-9);
        let lhp = LongHorizon::default().solve_default(&p).unwrap().expected_cost;
        prop_assert!(lhp <= nn.min(ratio) + 1e-9);
    }

    #[test]
    fn exact_is_never_worse_than_a_heuristic(p in instance()) {
        let exact = Exact.solve_default(&p).unwrap().expected_cost;
        for name in ["two-opt", "lhp"] {
            let h = solver_by_name(name).unwrap().solve_default(&p).unwrap().expected_cost;
            prop_assert!(exact <= h + 1e-9 * h.max(1.0), "{}: exact {} > {}", name, exact, h);
        }
        // And equal to brute force on the smallest instances.
        if p.len() <= 7 {
            let mut rest: Vec<usize> = (0..p.len()).filter(|&i| i != p.start()).collect();
            let mut best = f64::INFINITY;
            permute(&mut rest, 0, &mut |perm| {
                let mut o = vec![p.start()];
                o.extend_from_slice(perm);
                best = best.min(p.expected_cost(&o).unwrap());
            });
            prop_assert!((exact - best).abs() <= 1e-9 * best.max(1.0));
        }
    }

    #[test]
    fn constant_time_moves_equal_full_reevaluation(p in instance(), a in 0usize..100, b in 0usize..100, c in 0usize..100) {
        let n = p.len();
        prop_assume!(n >= 3);
        let mut order = nearest_neighbour(&p);
        order[1..].rotate_left(a % (n - 1));
        let tour = Tour::new(&p, order.clone()).unwrap();
        let (i, j) = (1 + a % (n - 1), 1 + b % (n - 1));
        let (i, j) = (i.min(j), i.max(j));
        if i < j {
            let mut rev = order.clone();
            rev[i..=j].reverse();
            let full = p.expected_cost(&rev).unwrap() - tour.cost();
            prop_assert!((tour.reversal_delta(i, j) - full).abs() <= 1e-9 * tour.cost().max(1.0));
        }
        let mut idx = [1 + a % (n - 1), 1 + b % (n - 1), 1 + c % (n - 1)];
        idx.sort_unstable();
        let [i, j, k] = idx;
        if i <= j && j < k {
            let mut sw = order.clone();
            sw[i..=k].rotate_left(j - i + 1);
            let full = p.expected_cost(&sw).unwrap() - tour.cost();
            prop_assert!((tour.swap_delta(i, j, k) - full).abs() <= 1e-9 * tour.cost().max(1.0));
        }
    }

    #[test]
    fn astar_paths_are_free_connected_and_shortest(
        w in 3usize..14, h in 3usize..14, bits in prop::collection::vec(prop::bool::weighted(0.7), 196), s in 0usize..196, g in 0usize..196,
    ) {
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let nav = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
        let (start, goal) = (spec.cell_at(s % (w * h)), spec.cell_at(g % (w * h)));
        let brute = bellman_ford(&nav, start);
        match astar(&nav, start, goal) {
            Ok(path) => {
                prop_assert_eq!(path.cells.first(), Some(&start));
                prop_assert_eq!(path.cells.last(), Some(&goal));
                for c in &path.cells {
                    prop_assert!(nav[*c]);
                }
                for win in path.cells.windows(2) {
                    prop_assert!(win[0].ix.abs_diff(win[1].ix) <= 1 && win[0].iy.abs_diff(win[1].iy) <= 1 && win[0] != win[1]);
                }
                let best = brute[spec.index(goal).unwrap()];
                prop_assert!(path.length_m <= best + 1e-6, "A* {} > brute force {}", path.length_m, best);
                prop_assert!(path.length_m >= best - 1e-6);
            }
            Err(_) => prop_assert!(!nav[start] || !nav[goal] || brute[spec.index(goal).unwrap()].is_infinite()),
        }
    }

    /// A* keeps its per-cell state between searches (a stamped scratch per thread):
    /// searches one after another on one grid, and on grids of other sizes in
    /// between, must each find what a search of its own would.
    #[test]
    fn astar_searches_in_a_row_share_no_state(
        w in 3usize..10, h in 3usize..10, bits in prop::collection::vec(prop::bool::weighted(0.7), 100), pairs in prop::collection::vec((0usize..100, 0usize..100), 1..8),
    ) {
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let nav = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
        let other = Grid::new(GridSpec::new(0.1, [0.0, 0.0], w + 1, h).unwrap(), true);
        for (k, &(s, g)) in pairs.iter().enumerate() {
            let (start, goal) = (spec.cell_at(s % (w * h)), spec.cell_at(g % (w * h)));
            if k % 3 == 2 {
                let _ = astar(&other, Cell::new(0, 0), Cell::new(w, h - 1));
            }
            let best = bellman_ford(&nav, start)[spec.index(goal).unwrap()];
            match astar(&nav, start, goal) {
                Ok(path) => prop_assert!((path.length_m - best).abs() <= 1e-6, "search {}: A* {} vs {}", k, path.length_m, best),
                Err(_) => prop_assert!(!nav[start] || !nav[goal] || best.is_infinite()),
            }
        }
    }

    #[test]
    fn reachable_cells_are_the_finite_distances(
        w in 3usize..14, h in 3usize..14, bits in prop::collection::vec(prop::bool::weighted(0.6), 196), s in 0usize..196,
    ) {
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let nav = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
        let start = spec.cell_at(s % (w * h));
        let brute = bellman_ford(&nav, start);
        let reach = reachable_from(&nav, start);
        let field = distance_field_m(&nav, start);
        for i in 0..w * h {
            prop_assert_eq!(reach.data()[i], brute[i].is_finite(), "cell {}", i);
            prop_assert_eq!(field[i].is_finite(), brute[i].is_finite(), "cell {}", i);
        }
        let (counted, n) = reachable_counted(&nav, start);
        prop_assert_eq!(&counted, &reach);
        prop_assert_eq!(n, brute.iter().filter(|d| d.is_finite()).count());
    }

    #[test]
    fn a_geodesic_matrix_is_exactly_symmetric_and_holds_the_shortest_distances(
        w in 3usize..12, h in 3usize..12, bits in prop::collection::vec(prop::bool::weighted(0.7), 144),
        picks in prop::collection::vec(0usize..144, 2..6),
    ) {
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let nav = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
        let cells: Vec<Cell> = picks.iter().map(|&k| spec.cell_at(k % (w * h))).collect();
        let points: Vec<Point2<f64>> = cells.iter().map(|&c| spec.cell_center(c)).collect();
        let m = geodesic_matrix(&nav, &points);
        for (i, &a) in cells.iter().enumerate() {
            let brute = bellman_ford(&nav, a);
            for (j, &b) in cells.iter().enumerate() {
                // Bit for bit: the planner's problem refuses an asymmetric matrix.
                prop_assert_eq!(m.get(i, j).map(f64::to_bits), m.get(j, i).map(f64::to_bits));
                // A blocked point reaches nothing; fields are kept in f32.
                let want = if nav[a] && nav[b] { brute[spec.index(b).unwrap()] } else { f64::INFINITY };
                match m.get(i, j) {
                    Some(d) => prop_assert!((d - want).abs() <= 1e-5 * (1.0 + want), "{} to {}: {} vs {}", i, j, d, want),
                    None => prop_assert!(!want.is_finite(), "{} to {}: none vs {}", i, j, want),
                }
            }
        }
    }

    #[test]
    fn smoothed_paths_stay_in_free_space(seed in 0u64..1000) {
        let (free, nav) = room_with_boxes(seed);
        let s = nav.spec().cell_of(Point2::new(0.5, 0.5)).unwrap();
        let g = nav.spec().cell_of(Point2::new(5.5, 3.5)).unwrap();
        prop_assume!(nav[s] && nav[g]);
        let Ok(path) = astar(&nav, s, g) else { return Ok(()) };
        let out = smooth_path(&path.points_in_world, &nav, &SmoothConfig::default()).unwrap();
        for p in &out.points_in_world {
            prop_assert_eq!(nav.at_point(*p), Some(&true), "smoothed point {:?} left the navigable space", p);
        }
        for win in out.points_in_world.windows(2) {
            for k in 0..=10 {
                let q = win[0] + (win[1] - win[0]) * (f64::from(k) / 10.0);
                prop_assert_eq!(free.at_point(q), Some(&true), "segment through an obstacle at {:?}", q);
            }
        }
    }
}

fn permute(v: &mut Vec<usize>, k: usize, f: &mut dyn FnMut(&[usize])) {
    if k == v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permute(v, k + 1, f);
        v.swap(k, i);
    }
}

/// Shortest path lengths by repeated relaxation of every move until nothing changes: a
/// different algorithm from the crate's, with the same move rules.
fn bellman_ford(nav: &Grid<bool>, start: Cell) -> Vec<f64> {
    let s = nav.spec();
    let mut d = vec![f64::INFINITY; s.len()];
    let Some(si) = s.index(start).filter(|&i| nav.data()[i]) else {
        return d;
    };
    d[si] = 0.0;
    let free = |x: i64, y: i64| s.cell_from_signed(x, y).is_some_and(|c| nav[c]);
    loop {
        let mut changed = false;
        for i in 0..s.len() {
            if !d[i].is_finite() {
                continue;
            }
            let c = s.cell_at(i);
            let (x, y) = (c.ix as i64, c.iy as i64);
            for dx in -1..=1i64 {
                for dy in -1..=1i64 {
                    if (dx, dy) == (0, 0)
                        || !free(x + dx, y + dy)
                        || (dx != 0 && dy != 0 && !(free(x + dx, y) && free(x, y + dy)))
                    {
                        continue;
                    }
                    let j = s
                        .index(s.cell_from_signed(x + dx, y + dy).unwrap())
                        .unwrap();
                    let step = if dx != 0 && dy != 0 {
                        std::f64::consts::SQRT_2
                    } else {
                        1.0
                    } * s.resolution_m();
                    if d[i] + step < d[j] - 1e-12 {
                        d[j] = d[i] + step;
                        changed = true;
                    }
                }
            }
        }
        if !changed {
            return d;
        }
    }
}

/// A 6 x 4 m room with seeded boxes; free space and the navigable space (free eroded
/// by a 0.17 m agent).
fn room_with_boxes(seed: u64) -> (Grid<bool>, Grid<bool>) {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 120, 80).unwrap();
    let mut free = Grid::new(spec, true);
    let mut s = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
    let mut rnd = |m: u64| {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((s >> 33) % m) as usize
    };
    for _ in 0..6 {
        let (x, y, bw, bh) = (15 + rnd(85), 10 + rnd(55), 4 + rnd(12), 4 + rnd(12));
        for iy in y..(y + bh).min(80) {
            for ix in x..(x + bw).min(120) {
                *free.get_mut(Cell::new(ix, iy)).unwrap() = false;
            }
        }
    }
    let blocked = Grid::from_vec(spec, free.data().iter().map(|&b| !b).collect()).unwrap();
    let dt = ssmg_map::distance_transform_m(&blocked);
    let nav = Grid::from_vec(
        spec,
        dt.data()
            .iter()
            .zip(free.data())
            .map(|(&d, &f)| f && d >= 0.17 + 0.025)
            .collect(),
    )
    .unwrap();
    (free, nav)
}

#[test]
fn regression_a_target_beside_a_cut_off_pocket_snaps_into_the_robots_region() {
    // The navigator used to snap a target to its nearest navigable cell, which here is
    // in a pocket walled off from the robot: A* then failed and the target was given
    // up, although navigable cells the robot can reach lie almost as close. Snapping
    // within the robot's reachable region finds those.
    // Top row is y = 6. The robot's region is at the top; `#` is not navigable (walls
    // and the inflation band); T is the target object; below it, a cut-off pocket.
    let rows = [
        "..........",
        "..........",
        "##########",
        "####T#####",
        "###...####",
        "##########",
    ];
    let (w, h) = (rows[0].len(), rows.len());
    let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
    let mut nav = Grid::new(spec, false);
    let mut target = Cell::new(0, 0);
    for (r, row) in rows.iter().enumerate() {
        for (x, ch) in row.chars().enumerate() {
            let c = Cell::new(x, h - 1 - r);
            nav[c] = ch == '.';
            if ch == 'T' {
                target = c;
            }
        }
    }
    let robot = Cell::new(8, 5);
    let naive = nearest_navigable(&nav, target, 4).unwrap();
    assert!(
        astar(&nav, robot, naive).is_err(),
        "the naive cell should be cut off"
    );
    let reach = reachable_from(&nav, robot);
    let snapped = nearest_navigable(&reach, target, 4).unwrap();
    assert!(astar(&nav, robot, snapped).is_ok());
    assert!(nav[snapped]);
}

#[test]
fn budgets_are_honoured_with_a_status() {
    let n = 60;
    let d: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| ((i * 7 % n) as f64 - (j * 7 % n) as f64).abs())
                .collect()
        })
        .collect();
    let p = Problem::from_beliefs(
        0,
        &d,
        &(0..n).map(|i| (i % 10) as f64).collect::<Vec<_>>(),
        2.0,
    )
    .unwrap();
    let quick = LongHorizon::default()
        .solve(
            &p,
            &Budget {
                max_passes: 1,
                time_limit: None,
            },
        )
        .unwrap();
    assert!(p.is_order(&quick.order));
    let timed = LongHorizon::default()
        .solve(
            &p,
            &Budget {
                max_passes: 1000,
                time_limit: Some(std::time::Duration::ZERO),
            },
        )
        .unwrap();
    assert_eq!(timed.status, ssmg_plan::SolveStatus::BudgetExhausted);
    assert!(p.is_order(&timed.order));
}

#[test]
fn regression_smoothed_point_on_a_box_corner_stays_navigable() {
    // Seed 339 put a smoothed point exactly on its box corner, one cell centre away
    // from a blocked cell.
    let (_, nav) = room_with_boxes(339);
    let s = nav.spec().cell_of(Point2::new(0.5, 0.5)).unwrap();
    let g = nav.spec().cell_of(Point2::new(5.5, 3.5)).unwrap();
    let path = astar(&nav, s, g).unwrap();
    let out = smooth_path(&path.points_in_world, &nav, &SmoothConfig::default()).unwrap();
    assert!(
        out.points_in_world
            .iter()
            .all(|p| nav.at_point(*p) == Some(&true))
    );
}

#[test]
fn a_plan_request_says_what_is_missing_or_unknown() {
    let d = vec![vec![0.0, 1.0], vec![1.0, 0.0]];
    let req = |prob: Option<Vec<f64>>, belief: Option<Vec<f64>>, tau, solver: Option<&str>| {
        ssmg_plan::PlanRequest {
            start: 0,
            dist: d.clone(),
            prob,
            belief,
            tau,
            solver: solver.map(str::to_owned),
        }
    };
    let (_, solver, uniform) = req(Some(vec![0.0, 1.0]), None, None, None)
        .problem()
        .unwrap();
    assert_eq!(solver.name(), "auto");
    assert!(!uniform);
    assert!(
        req(Some(vec![0.0, 0.0]), None, None, None)
            .problem()
            .unwrap()
            .2
    );
    for (bad, says) in [
        (req(None, Some(vec![0.0, 1.0]), None, None), "tau"),
        (
            req(Some(vec![0.0, 1.0]), Some(vec![0.0, 1.0]), Some(1.0), None),
            "exactly one",
        ),
        (req(None, None, None, None), "exactly one"),
        (
            req(Some(vec![0.0, 1.0]), None, None, Some("annealing")),
            "unknown solver",
        ),
    ] {
        let e = bad
            .problem()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains(says), "{e}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// The cell found is navigable, accepted and within the radius, and no navigable
    /// accepted cell in the radius is nearer; with everything accepted it is
    /// `nearest_navigable`'s answer.
    #[test]
    fn the_nearest_accepted_navigable_cell_is_the_nearest_of_those_accepted(
        bits in prop::collection::vec(any::<bool>(), 144),
        rejected in prop::collection::vec(any::<bool>(), 144),
        cx in 0usize..12, cy in 0usize..12, radius in 0usize..8,
    ) {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 12, 12).unwrap();
        let nav = Grid::from_vec(spec, bits).unwrap();
        let here = Cell::new(cx, cy);
        let accept = |c: Cell| !rejected[spec.index(c).unwrap()];
        let d2 = |c: Cell| (c.ix as i64 - cx as i64).pow(2) + (c.iy as i64 - cy as i64).pow(2);
        let found = nearest_navigable_where(&nav, here, radius, accept);
        let best = (0..spec.len())
            .map(|i| spec.cell_at(i))
            .filter(|&c| nav[c] && accept(c) && d2(c) <= (radius * radius) as i64)
            .map(d2)
            .min();
        prop_assert_eq!(found.map(d2), best);
        // Ties go to the lowest index, as a row-major scan would leave them.
        let lowest = (0..spec.len())
            .map(|i| spec.cell_at(i))
            .filter(|&c| nav[c] && accept(c) && Some(d2(c)) == best)
            .min_by_key(|c| spec.index(*c));
        prop_assert_eq!(found, lowest);
        if let Some(c) = found {
            prop_assert!(nav[c] && accept(c));
        }
        prop_assert_eq!(nearest_navigable_where(&nav, here, radius, |_| true), nearest_navigable(&nav, here, radius));
    }
}

#[test]
fn regression_a_start_probability_or_belief_that_is_not_a_number_is_named() {
    let dist = vec![vec![0.0, 1.0], vec![1.0, 0.0]];
    let e = Problem::with_renormalised(0, &dist, &[f64::NAN, 1.0]).unwrap_err();
    assert!(e.to_string().contains("p[0] = NaN"), "{e}");
    let e = Problem::from_beliefs(1, &dist, &[2.0, f64::INFINITY], 0.1).unwrap_err();
    assert!(
        e.to_string().contains("belief[1] (the start's) = inf"),
        "{e}"
    );
    assert!(Problem::with_renormalised(0, &dist, &[0.0, 1.0]).is_ok());
}

#[test]
fn faers_ldl_without_the_feature_is_an_error_and_qdldl_is_not() {
    let nav = Grid::new(
        ssmg_map::GridSpec::new(0.05, [0.0, 0.0], 60, 20).unwrap(),
        true,
    );
    let path: Vec<nalgebra::Point2<f64>> = (0..40)
        .map(|k| nalgebra::Point2::new(0.2 + f64::from(k) * 0.05, 0.5))
        .collect();
    let with = |ldl| {
        smooth_path(
            &path,
            &nav,
            &SmoothConfig {
                ldl,
                ..SmoothConfig::default()
            },
        )
    };
    let qdldl = with(ssmg_plan::Ldl::Qdldl).unwrap();
    assert_eq!(qdldl.status, ssmg_plan::SmoothStatus::Solved);
    let faer = with(ssmg_plan::Ldl::Faer);
    if cfg!(feature = "faer") {
        let faer = faer.unwrap();
        assert_eq!(faer.status, ssmg_plan::SmoothStatus::Solved);
        for (a, b) in faer.points_in_world.iter().zip(&qdldl.points_in_world) {
            assert!((a - b).norm() < 1e-6, "{a} against {b}");
        }
    } else {
        assert!(faer.unwrap_err().to_string().contains("faer"));
    }
}
