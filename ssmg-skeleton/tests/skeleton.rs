//! Integration and property tests of `ssmg-skeleton` on generated maps and real ones.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

use std::collections::VecDeque;

use proptest::prelude::*;
use ssmg_map::{Cell, CellRect, CellState, Grid, GridSpec, RosMap};
use ssmg_skeleton::{NodeId, NodeKind, SkeletonConfig, SkeletonGraph, Skeletonizer};

/// A random map: rooms and corridors carved out of rock, pillars put back.
#[derive(Debug, Clone)]
struct MapPlan {
    w: usize,
    h: usize,
    rooms: Vec<(usize, usize, usize, usize)>,
    pillars: Vec<(usize, usize, usize, usize)>,
}

fn plan() -> impl Strategy<Value = MapPlan> {
    (30usize..70, 30usize..70).prop_flat_map(|(w, h)| {
        let rect = move |min: usize, max: usize| {
            (1..w - 2, 1..h - 2, min..max, min..max)
                .prop_map(move |(x, y, rw, rh)| (x, y, rw.min(w - 1 - x), rh.min(h - 1 - y)))
        };
        (
            Just(w),
            Just(h),
            prop::collection::vec(
                prop_oneof![
                    rect(6, 20),
                    rect(3, 5).prop_map(|(x, y, a, _)| (x, y, a * 6, 3))
                ],
                1..6,
            ),
            prop::collection::vec(rect(1, 4), 0..5),
        )
            .prop_map(|(w, h, rooms, pillars)| MapPlan {
                w,
                h,
                rooms,
                pillars,
            })
    })
}

fn render(p: &MapPlan) -> Grid<bool> {
    let spec = GridSpec::new(0.05, [0.0, 0.0], p.w, p.h).unwrap();
    let mut g = Grid::new(spec, false);
    let mut fill = |r: &(usize, usize, usize, usize), v: bool| {
        for y in r.1..(r.1 + r.3).min(p.h - 1) {
            for x in r.0..(r.0 + r.2).min(p.w - 1) {
                *g.get_mut(Cell::new(x, y)).unwrap() = v;
            }
        }
    };
    for r in &p.rooms {
        fill(r, true);
    }
    for r in &p.pillars {
        fill(r, false);
    }
    g
}

/// 8-connected components of `true` cells, as a label grid (0 = none) and the count.
fn components8(mask: &Grid<bool>) -> (Vec<u32>, u32) {
    let s = mask.spec();
    let (w, h) = (s.width() as i64, s.height() as i64);
    let mut label = vec![0u32; s.len()];
    let mut n = 0;
    for start in 0..s.len() {
        if !mask.data()[start] || label[start] != 0 {
            continue;
        }
        n += 1;
        label[start] = n;
        let mut q = VecDeque::from([start]);
        while let Some(i) = q.pop_front() {
            let (x, y) = ((i % s.width()) as i64, (i / s.width()) as i64);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w || ny >= h {
                        continue;
                    }
                    let j = (ny * w + nx) as usize;
                    if mask.data()[j] && label[j] == 0 {
                        label[j] = n;
                        q.push_back(j);
                    }
                }
            }
        }
    }
    (label, n)
}

/// Holes: 4-connected background components, the outside of the grid counting as
/// background, minus the outer one.
fn holes(mask: &Grid<bool>) -> usize {
    let s = mask.spec();
    let (w, h) = (s.width() + 2, s.height() + 2);
    let bg = |x: usize, y: usize| {
        x == 0 || y == 0 || x == w - 1 || y == h - 1 || !mask.data()[(y - 1) * s.width() + x - 1]
    };
    let mut seen = vec![false; w * h];
    let mut n = 0;
    for start in 0..w * h {
        let (x, y) = (start % w, start / w);
        if seen[start] || !bg(x, y) {
            continue;
        }
        n += 1;
        seen[start] = true;
        let mut q = VecDeque::from([(x, y)]);
        while let Some((x, y)) = q.pop_front() {
            for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                    continue;
                }
                let (nx, ny) = (nx as usize, ny as usize);
                if !seen[ny * w + nx] && bg(nx, ny) {
                    seen[ny * w + nx] = true;
                    q.push_back((nx, ny));
                }
            }
        }
    }
    n - 1
}

fn find(p: &mut std::collections::BTreeMap<NodeId, NodeId>, i: NodeId) -> NodeId {
    let mut r = i;
    while p[&r] != r {
        r = p[&r];
    }
    r
}

/// Independent cycles of the graph: edges - nodes + connected components.
fn cyclomatic(g: &SkeletonGraph) -> usize {
    let ids: Vec<_> = g.nodes().map(|n| n.id).collect();
    let mut parent: std::collections::BTreeMap<_, _> = ids.iter().map(|&i| (i, i)).collect();
    for e in g.edges() {
        let (a, b) = (find(&mut parent, e.a), find(&mut parent, e.b));
        if a != b {
            parent.insert(a, b);
        }
    }
    let comps = ids.iter().filter(|&&i| find(&mut parent, i) == i).count();
    (g.edges().len() + comps) - g.node_count()
}

/// 2x2 blocks of skeleton pixels.
fn blocks(sk: &Grid<bool>) -> usize {
    let s = sk.spec();
    let mut n = 0;
    for y in 0..s.height() - 1 {
        for x in 0..s.width() - 1 {
            let c = |dx, dy| sk[Cell::new(x + dx, y + dy)];
            n += usize::from(c(0, 0) && c(1, 0) && c(0, 1) && c(1, 1));
        }
    }
    n
}

fn check_invariants(free: &Grid<bool>, g: &SkeletonGraph) -> Result<(), TestCaseError> {
    prop_assert_eq!(blocks(g.skeleton()), 0, "2x2 block of skeleton pixels");
    check_topology(free, g)?;
    prop_assert_eq!(holes(free), cyclomatic(g), "graph cycles");
    Ok(())
}

/// Pixel topology and node degrees. (A hole enclosed by merged junction pixels is a
/// cycle of the pixels but not of the graph, whose junction is one node; real SLAM
/// maps with speckle have a few.)
fn check_topology(free: &Grid<bool>, g: &SkeletonGraph) -> Result<(), TestCaseError> {
    let sk = g.skeleton();
    let s = free.spec();
    for (i, &b) in sk.data().iter().enumerate() {
        prop_assert!(
            !b || free.data()[i],
            "skeleton pixel {:?} is not free",
            s.cell_at(i)
        );
    }
    // One skeleton component per free component, inside it.
    let (free_label, free_n) = components8(free);
    let (sk_label, sk_n) = components8(sk);
    prop_assert_eq!(free_n, sk_n);
    let mut owner = vec![0u32; sk_n as usize + 1];
    for i in 0..s.len() {
        if sk_label[i] != 0 {
            let f = free_label[i];
            prop_assert!(owner[sk_label[i] as usize] == 0 || owner[sk_label[i] as usize] == f);
            owner[sk_label[i] as usize] = f;
        }
    }
    let mut owners: Vec<u32> = owner[1..].to_vec();
    owners.sort_unstable();
    owners.dedup();
    prop_assert_eq!(owners.len(), free_n as usize);
    // One cycle per hole, in the pixels and in the graph.
    prop_assert_eq!(holes(free), holes(sk));
    for n in g.nodes() {
        let d = g.degree(n.id);
        prop_assert!(
            n.kind.degree_matches(d),
            "{:?} node {} at {:?} has degree {}",
            n.kind,
            n.id,
            n.position_in_world,
            d
        );
    }
    Ok(())
}

fn config() -> SkeletonConfig {
    SkeletonConfig {
        min_spur_length_m: 0.3,
        ..SkeletonConfig::default()
    }
}

/// What must agree between a full and an incremental extraction: pixels, nodes by kind
/// and position, edges by their ends' positions and length.
/// Pixels, nodes (kind, x, y in micrometres), edges (end positions, length).
type Shape = (
    Vec<bool>,
    Vec<(u8, i64, i64)>,
    Vec<(i64, i64, i64, i64, i64)>,
);

fn shape(g: &SkeletonGraph) -> Shape {
    let q = |v: f64| (v * 1e6).round() as i64;
    let mut nodes: Vec<_> = g
        .nodes()
        .map(|n| {
            (
                n.kind as u8,
                q(n.position_in_world.x),
                q(n.position_in_world.y),
            )
        })
        .collect();
    nodes.sort_unstable();
    let mut edges: Vec<_> = g
        .edges()
        .iter()
        .map(|e| {
            let (a, b) = (
                g.node(e.a).unwrap().position_in_world,
                g.node(e.b).unwrap().position_in_world,
            );
            let (a, b) = if (q(a.x), q(a.y)) <= (q(b.x), q(b.y)) {
                (a, b)
            } else {
                (b, a)
            };
            (q(a.x), q(a.y), q(b.x), q(b.y), q(e.length_m))
        })
        .collect();
    edges.sort_unstable();
    (g.skeleton().data().to_vec(), nodes, edges)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn skeleton_invariants_on_random_maps(p in plan(), prune in prop::bool::ANY) {
        let free = render(&p);
        let cfg = SkeletonConfig { min_spur_length_m: if prune { 0.4 } else { 0.0 }, ..SkeletonConfig::default() };
        let mut sk = Skeletonizer::new(cfg).unwrap();
        let g = sk.extract(&free).clone();
        check_invariants(&free, &g)?;
    }

    #[test]
    fn incremental_equals_full_on_random_edits(
        p in plan(),
        edits in prop::collection::vec((0usize..70, 0usize..70, 1usize..8, 1usize..8, prop::bool::ANY), 1..6),
    ) {
        let mut free = render(&p);
        let mut inc = Skeletonizer::new(config()).unwrap();
        inc.extract(&free);
        for (x, y, w, h, v) in edits {
            let s = *free.spec();
            let (x, y) = (x % s.width(), y % s.height());
            let (x1, y1) = ((x + w).min(s.width()) - 1, (y + h).min(s.height()) - 1);
            for iy in y..=y1 {
                for ix in x..=x1 {
                    *free.get_mut(Cell::new(ix, iy)).unwrap() = v;
                }
            }
            let dirty = CellRect { min_ix: x, min_iy: y, max_ix: x1, max_iy: y1 };
            let a = shape(inc.update(&free, Some(dirty)));
            let mut full = Skeletonizer::new(config()).unwrap();
            let b = shape(full.extract(&free));
            prop_assert_eq!(&a.0, &b.0, "skeleton pixels differ");
            prop_assert_eq!(&a.1, &b.1, "nodes differ");
            prop_assert_eq!(&a.2, &b.2, "edges differ");
            check_invariants(&free, inc.graph().unwrap())?;
        }
    }
}

fn room_with_corridor() -> Grid<bool> {
    // Two rooms joined by a corridor, plus a closet that is its own component.
    let spec = GridSpec::new(0.05, [0.0, 0.0], 120, 60).unwrap();
    let mut g = Grid::new(spec, false);
    let mut fill = |x0: usize, y0: usize, x1: usize, y1: usize| {
        for y in y0..y1 {
            for x in x0..x1 {
                *g.get_mut(Cell::new(x, y)).unwrap() = true;
            }
        }
    };
    fill(2, 2, 40, 50);
    fill(40, 22, 80, 30);
    fill(80, 2, 110, 50);
    fill(112, 2, 118, 10);
    g
}

#[test]
fn ids_survive_an_edit_elsewhere() {
    let mut free = room_with_corridor();
    let mut sk = Skeletonizer::new(SkeletonConfig::default()).unwrap();
    let before: Vec<_> = sk
        .extract(&free)
        .nodes()
        .map(|n| (n.id, n.position_in_world))
        .collect();
    // Put a box into the closet: only that component changes.
    for y in 4..6 {
        for x in 114..116 {
            *free.get_mut(Cell::new(x, y)).unwrap() = false;
        }
    }
    let dirty = CellRect {
        min_ix: 114,
        min_iy: 4,
        max_ix: 115,
        max_iy: 5,
    };
    let after = sk.update(&free, Some(dirty)).clone();
    // The closet is a small component: this took the incremental path, and agrees with
    // a full extraction.
    let full = Skeletonizer::new(SkeletonConfig::default())
        .unwrap()
        .extract(&free)
        .clone();
    assert_eq!(shape(&after), shape(&full));
    check_invariants(&free, &after).unwrap();
    let mut kept = 0;
    for (id, pos) in &before {
        if pos.x < 5.5 {
            let n = after
                .node(*id)
                .expect("node away from the edit keeps its id");
            assert!((n.position_in_world - pos).norm() < 1e-9);
            kept += 1;
        }
    }
    assert!(kept >= 2);
}

#[test]
fn a_node_that_moves_a_little_keeps_its_id_and_one_that_jumps_does_not() {
    let free = room_with_corridor();
    let mut sk = Skeletonizer::new(SkeletonConfig::default()).unwrap();
    let g0 = sk.extract(&free).clone();
    // Shift the whole map by two cells (0.1 m): every node moves 0.1 m, within 0.5 m.
    let spec = *free.spec();
    let mut shifted = Grid::new(spec, false);
    for y in 0..spec.height() {
        for x in 2..spec.width() {
            *shifted.get_mut(Cell::new(x, y)).unwrap() = free[Cell::new(x - 2, y)];
        }
    }
    let g1 = sk.extract(&shifted).clone();
    assert_eq!(g0.node_count(), g1.node_count());
    for n in g0.nodes() {
        let m = g1.node(n.id).expect("same id after a small move");
        assert!((m.position_in_world - n.position_in_world).norm() < 0.15);
    }
    let mut strict = Skeletonizer::new(SkeletonConfig {
        id_tolerance_m: 0.01,
        ..SkeletonConfig::default()
    })
    .unwrap();
    let ids0: Vec<_> = strict.extract(&free).nodes().map(|n| n.id).collect();
    let ids1: Vec<_> = strict.extract(&shifted).nodes().map(|n| n.id).collect();
    assert!(ids0.iter().all(|id| !ids1.contains(id)));
}

#[test]
fn corridor_skeleton_is_centred_and_measured() {
    let free = room_with_corridor();
    let mut sk = Skeletonizer::new(SkeletonConfig::default()).unwrap();
    let g = sk.extract(&free);
    // The corridor spans rows 22..30: its skeleton row is 25 or 26.
    for x in 50..70 {
        let rows: Vec<usize> = (0..60).filter(|&y| g.skeleton()[Cell::new(x, y)]).collect();
        assert!(
            rows.iter().all(|&y| (25..=26).contains(&y)),
            "column {x}: {rows:?}"
        );
        assert_eq!(rows.len(), 1);
    }
    // Every edge's length is at least the straight distance between its ends.
    for e in g.edges() {
        let (a, b) = (g.node(e.a).unwrap(), g.node(e.b).unwrap());
        assert!(e.length_m + 1e-9 >= (a.position_in_world - b.position_in_world).norm());
        assert_eq!(e.polyline_in_world.len(), e.cells.len() + 2);
    }
    // The closet is its own component with its own skeleton.
    assert!(g.nodes().any(|n| n.position_in_world.x > 5.55));
}

#[test]
fn empty_and_full_masks() {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 10, 10).unwrap();
    let mut sk = Skeletonizer::new(SkeletonConfig::default()).unwrap();
    let g = sk.extract(&Grid::new(spec, false));
    assert_eq!(
        (g.pixel_count(), g.node_count(), g.edges().len()),
        (0, 0, 0)
    );
    let g = sk.extract(&Grid::new(spec, true)).clone();
    check_invariants(&Grid::new(spec, true), &g).unwrap();
    assert!(g.pixel_count() >= 1);
    let mut one = Grid::new(spec, false);
    *one.get_mut(Cell::new(5, 5)).unwrap() = true;
    let g = sk.extract(&one);
    assert_eq!(
        g.nodes().map(|n| n.kind).collect::<Vec<_>>(),
        vec![NodeKind::Isolated]
    );
    assert!(
        Skeletonizer::new(SkeletonConfig {
            min_spur_length_m: f64::NAN,
            ..SkeletonConfig::default()
        })
        .is_err()
    );
}

#[test]
fn erosion_keeps_the_skeleton_inside_the_eroded_space() {
    let free = room_with_corridor();
    let mut sk = Skeletonizer::new(SkeletonConfig {
        erode_px: 2,
        ..SkeletonConfig::default()
    })
    .unwrap();
    let g = sk.extract(&free);
    let spec = free.spec();
    for (i, &b) in g.skeleton().data().iter().enumerate() {
        if b {
            let c = spec.cell_at(i);
            for (dx, dy) in [(-2i64, 0i64), (2, 0), (0, -2), (0, 2)] {
                let n = spec
                    .cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy)
                    .unwrap();
                assert!(free[n], "skeleton pixel {c:?} within 2 px of a wall");
            }
        }
    }
}

fn willow() -> Option<Grid<bool>> {
    let dir = ssmg_map::testing::floorplans_dir()?;
    let map = RosMap::load(dir.join("ros_maps/willow_full_0.05.yaml")).unwrap();
    let states = map.states();
    Some(
        Grid::from_vec(
            *states.spec(),
            states
                .data()
                .iter()
                .map(|s| *s == CellState::Free)
                .collect(),
        )
        .unwrap(),
    )
}

#[test]
fn golden_willow_counts() {
    let Some(free) = willow() else { return };
    let mut sk = Skeletonizer::new(SkeletonConfig::default()).unwrap();
    let g = sk.extract(&free).clone();
    let j = g.nodes_of_kind(NodeKind::Junction).count();
    let e = g.nodes_of_kind(NodeKind::Endpoint).count();
    eprintln!(
        "willow: {} px, {j} junctions, {e} endpoints, {} edges",
        g.pixel_count(),
        g.edges().len()
    );
    // Set from the rendered picture (`ssmg skeleton --map .../willow_full_0.05.yaml --out
    // willow.png`): centred corridor lines, branches into room corners, dense junction
    // clusters where furniture speckle punches holes into rooms. Counts then were
    // 3369 junctions, 944 endpoints, 5798 edges, 52092 pixels; a change of more than
    // 5 % means the thinning or the graph changed and the picture must be looked at
    // again.
    let near = |got: usize, want: usize| got.abs_diff(want) * 20 <= want;
    assert!(near(j, 3369), "{j} junctions");
    assert!(near(e, 944), "{e} endpoints");
    assert!(near(g.edges().len(), 5798), "{} edges", g.edges().len());
    assert!(near(g.pixel_count(), 52092), "{} pixels", g.pixel_count());
    check_topology(&free, &g).unwrap();
    assert_eq!(blocks(g.skeleton()), 0);
    let (h, c) = (holes(&free), cyclomatic(&g));
    assert!(c <= h && h - c <= h / 100, "{h} holes, {c} graph cycles");
}

#[test]
fn resume_keeps_node_ids_and_never_reuses_one() {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 80, 20).unwrap();
    let mut free = Grid::new(spec, false);
    for iy in 2..18 {
        for ix in 2..78 {
            *free.get_mut(Cell::new(ix, iy)).unwrap() = true;
        }
    }
    let mut a = Skeletonizer::new(SkeletonConfig::default()).unwrap();
    let saved = a.extract(&free).clone();
    let mut b = Skeletonizer::resume(SkeletonConfig::default(), saved.clone(), 0).unwrap();
    assert!(b.next_id() > saved.nodes().map(|n| n.id.0).max().unwrap());
    let again = b.extract(&free);
    let ids = |g: &SkeletonGraph| g.nodes().map(|n| n.id).collect::<Vec<NodeId>>();
    assert_eq!(ids(again), ids(&saved));
    let bad = SkeletonConfig {
        min_spur_length_m: f64::NAN,
        ..SkeletonConfig::default()
    };
    assert!(Skeletonizer::resume(bad, saved, 0).is_err());
}

#[test]
fn into_graph_hands_over_the_last_extraction() {
    let free = room_with_corridor();
    assert!(Skeletonizer::new(config()).unwrap().into_graph().is_none());
    let mut sk = Skeletonizer::new(config()).unwrap();
    let kept = sk.extract(&free).clone();
    assert_eq!(sk.into_graph(), Some(kept));
}
