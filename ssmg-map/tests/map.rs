//! Integration and property tests of `ssmg-map`: rendered scenes, real map files, and
//! the invariants of every map.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
// Exact float comparisons here are on values that are exact (a fraction that counts
// zero cells, an origin read from a file).
#![allow(clippy::unwrap_used, clippy::float_cmp)]

use glam::Vec3;
use nalgebra::Point2;
use proptest::prelude::*;
use ssmg_map::testing::{BoxScene, floorplans_dir};
use ssmg_map::{
    BoxMaskConfig, BoxMasker, Cell, CellState, DepthFrame, DepthImage, Detection, FrameFootprint,
    FuseOutcome, Grid, GridSpec, InstanceMask, MapError, ObjectInstance, ObjectMap,
    ObjectMapConfig, ObjectView, OccupancyConfig, OccupancyGrid, PinholeIntrinsics, PixelBox,
    RosMap, RosMapMode, ValueMap, connected_region, frontiers, world_from_camera_on_base,
};

fn spec() -> GridSpec {
    GridSpec::centered(0.05, [3.0, 2.5], 200).unwrap()
}

fn frame(
    scene: &BoxScene,
    k: &PinholeIntrinsics,
    xy: [f64; 2],
    yaw: f64,
) -> (DepthFrame, Vec<u32>) {
    let pose = world_from_camera_on_base(xy, yaw, 1.31, 0.0);
    let (depth, ids) = scene.render(k, &pose);
    (DepthFrame::new(depth, *k, pose).unwrap(), ids)
}

/// Distance between the cell's square and an axis-aligned rectangle, metres.
fn cell_to_box(spec: &GridSpec, c: Cell, min: Vec3, max: Vec3) -> f64 {
    let p = spec.cell_center(c);
    let h = spec.resolution_m() / 2.0;
    let gap =
        |lo: f64, hi: f64, a: f32, b: f32| (f64::from(a) - hi).max(lo - f64::from(b)).max(0.0);
    let gx = gap(p.x - h, p.x + h, min.x, max.x);
    let gy = gap(p.y - h, p.y + h, min.y, max.y);
    gx.hypot(gy)
}

#[test]
fn rendered_room_walls_and_one_box_instance() {
    let cabinet_min = Vec3::new(3.5, 2.0, 0.0);
    let cabinet_max = Vec3::new(4.1, 2.6, 0.8);
    let scene = BoxScene::room(6.0, 5.0, 2.5, 0.1).with_box(cabinet_min, cabinet_max, 10);
    let k = PinholeIntrinsics::from_hfov(160, 120, 79f32.to_radians()).unwrap();
    let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
    let mut objects = ObjectMap::new(ObjectMapConfig::default()).unwrap();
    for &xy in &[[1.0, 1.0], [5.0, 4.0], [1.5, 4.0], [5.0, 1.0]] {
        for step in 0..12 {
            let yaw = f64::from(step) * 30f64.to_radians();
            let (f, ids) = frame(&scene, &k, xy, yaw);
            occ.integrate(&f).unwrap();
            let mask: Vec<bool> = ids.iter().map(|&i| i == 10).collect();
            if mask.iter().filter(|&&b| b).count() < 30 {
                continue;
            }
            let det = Detection {
                bbox: PixelBox {
                    u_min: 0,
                    v_min: 0,
                    u_max: 160,
                    v_max: 120,
                },
                score: 0.8,
                category: "cabinet".into(),
                mask: InstanceMask::new(160, 120, mask).unwrap(),
            };
            let out = objects
                .fuse_detection(&det, &f, "a wooden cabinet".into(), None)
                .unwrap();
            assert!(!matches!(out, FuseOutcome::Skipped(_)), "{out:?}");
        }
    }
    let s = *occ.spec();
    let occupied = occ.mask_of(CellState::Occupied);
    let mut n = 0;
    for (i, &o) in occupied.data().iter().enumerate() {
        if !o {
            continue;
        }
        n += 1;
        let c = s.cell_at(i);
        let d = scene
            .boxes
            .iter()
            .map(|b| cell_to_box(&s, c, b.min, b.max))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d <= s.resolution_m() + 1e-9,
            "occupied cell {c:?} is {d} m from every wall"
        );
    }
    // The inner wall faces: 2 * (6 + 5) m of perimeter at 5 cm is 440 cells; most are seen.
    assert!(n > 400, "only {n} occupied cells");
    // The room's inside is free; outside stays unknown.
    assert_eq!(occ.state_at(Point2::new(2.5, 2.5)), Some(CellState::Free));
    assert_eq!(
        occ.state_at(Point2::new(-1.0, 2.5)),
        Some(CellState::Unknown)
    );
    // The navigable area keeps the agent's radius from the walls.
    let nav = occ.navigable_mask();
    assert_eq!(nav.at_point(Point2::new(2.5, 2.5)), Some(&true));
    assert_eq!(nav.at_point(Point2::new(0.1, 2.5)), Some(&false));
    // The region reachable from the room's middle does not leak through the walls.
    let start = s.cell_of(Point2::new(2.5, 2.5)).unwrap();
    let region = connected_region(&nav, start);
    assert_eq!(occ.free_region(start), region);
    assert_eq!(region.at_point(Point2::new(-1.0, 2.5)), Some(&false));
    assert_eq!(region.at_point(Point2::new(5.5, 0.5)), Some(&true));
    // The closed room has no frontier left once seen from all corners.
    let f = frontiers(&occ, 10);
    assert!(
        f.len() <= 1,
        "{:?}",
        f.iter()
            .map(|f| (f.size(), f.midpoint_in_world))
            .collect::<Vec<_>>()
    );

    assert_eq!(
        objects.len(),
        1,
        "{:#?}",
        objects.iter().map(ObjectInstance::aabb).collect::<Vec<_>>()
    );
    let cab = objects.iter().next().unwrap();
    assert_eq!(cab.category(), "cabinet");
    assert_eq!(cab.views().len(), 3);
    let slack = Vec3::splat(0.06);
    assert!(
        cab.aabb().min.cmpge(cabinet_min - slack).all(),
        "{:?}",
        cab.aabb()
    );
    assert!(
        cab.aabb().max.cmple(cabinet_max + slack).all(),
        "{:?}",
        cab.aabb()
    );
    let center = (cabinet_min + cabinet_max) / 2.0;
    assert!(
        (cab.centroid() - center).truncate().length() < 0.3,
        "{:?}",
        cab.centroid()
    );
}

/// Fractions of free / occupied / unknown cells, in percent, as
/// `../shared/floorplans/README.md` lists them.
const ROS_MAPS: [(&str, [f64; 3]); 11] = [
    ("willow_full_0.05", [49.9, 1.2, 48.9]),
    ("willow_full_0.10", [43.9, 2.3, 53.9]),
    ("tb3_office_raw", [38.9, 3.1, 58.0]),
    ("tb3_office_refined", [70.8, 0.2, 29.1]),
    ("aws_small_house", [25.2, 1.4, 73.4]),
    ("aws_bookstore", [42.0, 3.4, 54.7]),
    ("nav2_depot", [96.8, 3.2, 0.0]),
    ("nav2_warehouse", [84.5, 1.8, 13.7]),
    ("nav2_tb3_sandbox", [5.4, 0.6, 94.1]),
    ("lse_arena", [92.8, 7.2, 0.0]),
    ("ten_by_ten", [78.0, 20.0, 2.0]),
];

#[test]
fn every_ros_map_loads_with_its_documented_fractions() {
    let Some(dir) = floorplans_dir() else { return };
    for (name, expect) in ROS_MAPS {
        let map = RosMap::load(dir.join("ros_maps").join(format!("{name}.yaml"))).unwrap();
        let got = map.fractions().map(|f| f * 100.0);
        for (g, e) in got.iter().zip(expect) {
            assert!((g - e).abs() <= 0.051, "{name}: {got:?} vs {expect:?}");
        }
    }
}

#[test]
fn gray_205_against_real_thresholds() {
    let Some(dir) = floorplans_dir() else { return };
    // nav2_depot says free_thresh 0.25: its 205 cells are free, none unknown.
    let depot = RosMap::load(dir.join("ros_maps/nav2_depot.yaml")).unwrap();
    assert_eq!(depot.fractions()[2], 0.0);
    // aws_small_house says 0.196: 205 is just above, unknown.
    let house = RosMap::load(dir.join("ros_maps/aws_small_house.yaml")).unwrap();
    assert!(house.fractions()[2] > 0.7);
    assert_eq!(house.spec().origin_xy(), [-12.5, -12.5]);
    assert_eq!((house.spec().width(), house.spec().height()), (500, 500));
}

#[test]
fn saved_map_loads_back_equal() {
    let Some(dir) = floorplans_dir() else { return };
    let tmp = std::env::temp_dir().join(format!("ssmg-map-rt-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    for name in ["tb3_office_refined", "ten_by_ten"] {
        let map = RosMap::load(dir.join(format!("ros_maps/{name}.yaml"))).unwrap();
        let out = tmp.join(format!("{name}.yaml"));
        map.save(&out).unwrap();
        let back = RosMap::load(&out).unwrap();
        assert_eq!(back.values, map.values, "{name}");
    }
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn in_between_values_survive_a_save() {
    let tmp = std::env::temp_dir().join(format!("ssmg-map-raw-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let spec = GridSpec::new(0.1, [1.0, 2.0], 3, 2).unwrap();
    let mut scaled = RosMap::from_states(&Grid::new(spec, CellState::Free));
    scaled.values.data_mut()[1] = 42;
    scaled.values.data_mut()[2] = -1;
    scaled.save(tmp.join("scaled.yaml")).unwrap();
    let back = RosMap::load(tmp.join("scaled.yaml")).unwrap();
    assert_eq!(back.values, scaled.values);
    assert_eq!(back.meta.mode, RosMapMode::Raw);
    std::fs::remove_dir_all(&tmp).ok();
}

#[test]
fn broken_map_files_give_errors_naming_the_file() {
    let tmp = std::env::temp_dir().join(format!("ssmg-map-bad-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let yaml = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
    std::fs::write(tmp.join("m.yaml"), yaml).unwrap();
    // Missing image.
    let e = RosMap::load(tmp.join("m.yaml")).unwrap_err();
    assert!(
        matches!(e, MapError::Io { ref path, .. } if path.ends_with("m.pgm")),
        "{e}"
    );
    // Truncated at every byte of a valid file.
    let mut good = b"P5\n# c\n4 3\n255\n".to_vec();
    good.extend([0u8, 254, 205, 0, 254, 254, 254, 254, 0, 0, 0, 205]);
    for cut in 0..good.len() {
        std::fs::write(tmp.join("m.pgm"), &good[..cut]).unwrap();
        let e = RosMap::load(tmp.join("m.yaml")).unwrap_err();
        assert!(e.to_string().contains("m.pgm"), "{e}");
    }
    std::fs::write(tmp.join("m.pgm"), &good).unwrap();
    assert_eq!(RosMap::load(tmp.join("m.yaml")).unwrap().spec().len(), 12);
    // Absurd dimensions.
    std::fs::write(tmp.join("m.pgm"), b"P5\n99999999 99999999\n255\n\x00").unwrap();
    assert!(
        RosMap::load(tmp.join("m.yaml"))
            .unwrap_err()
            .to_string()
            .contains("exceeds")
    );
    // A truncated YAML.
    std::fs::write(tmp.join("m.yaml"), &yaml[..30]).unwrap();
    assert!(matches!(
        RosMap::load(tmp.join("m.yaml")),
        Err(MapError::MapFile { .. })
    ));
    assert!(matches!(
        RosMap::load(tmp.join("absent.yaml")),
        Err(MapError::Io { .. })
    ));
    std::fs::remove_dir_all(&tmp).ok();
}

fn any_depth() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(0.0),
        -10.0f32..0.0,
        0.0f32..8.0,
        Just(f32::MAX),
        Just(f32::MIN_POSITIVE),
    ]
}

fn invalid_depth() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(0.0),
        -10.0f32..0.0,
        5.01f32..1e6,
    ]
}

fn small_camera() -> PinholeIntrinsics {
    PinholeIntrinsics::from_hfov(24, 18, 79f32.to_radians()).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn the_half_cell_stride_is_the_largest_whose_rays_stay_within_half_a_cell(
        width in 16usize..4096,
        hfov_deg in 10f32..150.0,
        resolution_m in 0.01f64..0.5,
        max_depth_m in 0.6f32..30.0,
    ) {
        let k = PinholeIntrinsics::from_hfov(width, width * 3 / 4, hfov_deg.to_radians()).unwrap();
        let cfg = OccupancyConfig { max_depth_m, ..OccupancyConfig::default() };
        let s = cfg.half_cell_pixel_stride(&k, resolution_m);
        prop_assert!((1..=8).contains(&s));
        let gap_m = |s: usize| s as f64 * f64::from(max_depth_m) / f64::from(k.fx().min(k.fy()));
        prop_assert!(s == 1 || gap_m(s) <= resolution_m / 2.0 + 1e-9);
        prop_assert!(s == 8 || gap_m(s + 1) > resolution_m / 2.0 - 1e-9);
    }

    #[test]
    fn world_to_cell_to_world_round_trips(
        res in 0.01f64..1.0, ox in -100.0f64..100.0, oy in -100.0f64..100.0,
        w in 1usize..500, h in 1usize..500, fx in 0.0f64..1.0, fy in 0.0f64..1.0,
    ) {
        let s = GridSpec::new(res, [ox, oy], w, h).unwrap();
        let p = Point2::new(ox + fx * w as f64 * res, oy + fy * h as f64 * res);
        if let Some(c) = s.cell_of(p) {
            let q = s.cell_center(c);
            prop_assert!((q.x - p.x).abs() <= res / 2.0 + 1e-9 && (q.y - p.y).abs() <= res / 2.0 + 1e-9);
            prop_assert_eq!(s.cell_of(q), Some(c));
            prop_assert_eq!(s.cell_at(s.index(c).unwrap()), c);
        }
    }

    #[test]
    fn taking_contact_marks_back_restores_every_cell_as_it_was(
        states in proptest::collection::vec(0u8..3, 400),
        marks in proptest::collection::vec((0usize..20, 0usize..20), 0..60),
        (cx, cy, r) in (0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.5),
    ) {
        // A 20 x 20 patch of the grid in random states, some cells marked by contact
        // (some twice), then the marks within a disc taken back.
        let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
        let s = *occ.spec();
        let o = s.origin_xy();
        let state = |k: u8| [CellState::Unknown, CellState::Free, CellState::Occupied][usize::from(k)];
        for (k, &st) in states.iter().enumerate() {
            occ.set_state(Cell::new(k % 20, k / 20), state(st)).unwrap();
        }
        let before: Vec<CellState> = (0..400).map(|k| occ.state(Cell::new(k % 20, k / 20)).unwrap()).collect();
        for &(x, y) in &marks {
            occ.mark_contact(Cell::new(x, y)).unwrap();
            prop_assert_eq!(occ.state(Cell::new(x, y)), Some(CellState::Occupied));
        }
        let center = Point2::new(o[0] + cx, o[1] + cy);
        let cleared = occ.clear_contacts_near(center, r);
        let mut expect = 0;
        for (k, &was) in before.iter().enumerate() {
            let c = Cell::new(k % 20, k / 20);
            let marked = marks.contains(&(c.ix, c.iy));
            let inside = (s.cell_center(c) - center).norm() <= r;
            let now = occ.state(c).unwrap();
            if marked && inside {
                expect += 1;
                prop_assert_eq!(now, was, "cell {:?} taken back", c);
                prop_assert_eq!(occ.is_contact(c), Some(false));
            } else if marked {
                prop_assert_eq!(now, CellState::Occupied);
                prop_assert_eq!(occ.is_contact(c), Some(true));
            } else {
                prop_assert_eq!(now, was);
                prop_assert_eq!(occ.is_contact(c), Some(false));
            }
        }
        prop_assert_eq!(cleared, expect);
        // Everything taken back: nothing is left to clear.
        occ.clear_contacts_near(center, 100.0);
        prop_assert_eq!(occ.clear_contacts_near(center, 100.0), 0);
    }

    #[test]
    fn no_occupied_cell_between_sensor_and_wall(
        dist in 0.8f32..4.5, x in 0.5f64..3.0, y in 0.5f64..4.5, yaw_deg in -35.0f64..35.0,
    ) {
        // One wall facing the robot at x = x + dist; nothing else in the scene.
        let wall_x = x as f32 + dist;
        let scene = BoxScene { boxes: vec![] }.with_box(Vec3::new(wall_x, -20.0, 0.0), Vec3::new(wall_x + 0.2, 25.0, 3.0), 1);
        let k = small_camera();
        let (f, _) = frame(&scene, &k, [x, y], yaw_deg.to_radians());
        let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
        let fp = occ.integrate(&f).unwrap();
        prop_assert!(fp.hits > 0);
        let s = *occ.spec();
        for (i, &o) in occ.mask_of(CellState::Occupied).data().iter().enumerate() {
            if o {
                let c = s.cell_center(s.cell_at(i));
                prop_assert!(c.x >= f64::from(wall_x) - s.resolution_m(), "occupied {:?} before the wall at {}", c, wall_x);
            }
        }
    }

    #[test]
    fn the_incremental_navigable_mask_and_frontier_cells_equal_fresh_ones(
        boxes in proptest::collection::vec((0.0f32..6.0, 0.0f32..5.0, 0.1f32..1.2, 0.1f32..1.2), 1..6),
        poses in proptest::collection::vec((0.5f64..5.5, 0.5f64..4.5, -3.2f64..3.2), 1..8),
        edits in proptest::collection::vec((0usize..200, 0usize..200, 0u8..3), 0..20),
    ) {
        let mut scene = BoxScene { boxes: vec![] };
        for (k, &(x, y, w, d)) in boxes.iter().enumerate() {
            scene = scene.with_box(Vec3::new(x, y, 0.0), Vec3::new(x + w, y + d, 1.0), k as u32 + 1);
        }
        let k = small_camera();
        // A small grid so that frames make it grow: growth must recompute everything.
        let small = GridSpec::centered(0.05, [3.0, 2.5], 60).unwrap();
        let mut occ = OccupancyGrid::new(small, OccupancyConfig::default()).unwrap();
        for (step, &(x, y, yaw)) in poses.iter().enumerate() {
            let (f, _) = frame(&scene, &k, [x, y], yaw);
            occ.integrate(&f).unwrap();
            if let Some(&(ix, iy, s)) = edits.get(step) {
                let spec = *occ.spec();
                let c = Cell::new(ix % spec.width(), iy % spec.height());
                let state = [CellState::Free, CellState::Occupied, CellState::Unknown][usize::from(s)];
                occ.set_state(c, state).unwrap();
            }
            let fresh = occ.navigable_mask();
            prop_assert_eq!(occ.navigable(), &fresh, "after pose {}", step);
            // The kept frontier cells, brought up to date on some steps only, group into
            // the frontiers a grid without them finds by scanning.
            if step % 2 == 1 || edits.len() % 2 == 0 {
                occ.frontier_cells();
            }
            let scanned = OccupancyGrid::from_evidence(
                *occ.spec(), occ.config().clone(), occ.log_odds_data().to_vec(), occ.observed_data().to_vec(),
            ).unwrap();
            prop_assert_eq!(frontiers(&occ, 1), frontiers(&scanned, 1), "after pose {}", step);
        }
    }

    #[test]
    fn frontier_cells_are_free_cells_beside_unknown_ones(
        w in 1usize..16, h in 1usize..16,
        edits in proptest::collection::vec((0usize..16, 0usize..16, 0u8..3), 0..120),
    ) {
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let mut occ = OccupancyGrid::new(spec, OccupancyConfig::default()).unwrap();
        for &(ix, iy, s) in &edits {
            let state = [CellState::Free, CellState::Occupied, CellState::Unknown][usize::from(s)];
            occ.set_state(Cell::new(ix % w, iy % h), state).unwrap();
        }
        // By the definition, over the whole grid: free, with an unknown 4-neighbour or
        // the grid's edge beside it.
        let unknown = |x: i64, y: i64| {
            x < 0 || y < 0 || x >= w as i64 || y >= h as i64
                || occ.state(Cell::new(x as usize, y as usize)) == Some(CellState::Unknown)
        };
        let mut brute = Vec::new();
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                if occ.state(Cell::new(x as usize, y as usize)) == Some(CellState::Free)
                    && (unknown(x - 1, y) || unknown(x + 1, y) || unknown(x, y - 1) || unknown(x, y + 1))
                {
                    brute.push((y as usize, x as usize));
                }
            }
        }
        let mut found: Vec<(usize, usize)> = frontiers(&occ, 1)
            .iter()
            .flat_map(|f| f.cells.iter().map(|c| (c.iy, c.ix)))
            .collect();
        found.sort_unstable();
        prop_assert_eq!(found, brute);
    }

    #[test]
    fn any_depth_never_panics(values in proptest::collection::vec(any_depth(), 24 * 18), yaw in -3.2f64..3.2) {
        let depth = DepthImage::new(24, 18, values).unwrap();
        let f = DepthFrame::new(depth, small_camera(), world_from_camera_on_base([0.0, 0.0], yaw, 1.31, 0.2)).unwrap();
        let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
        let fp = occ.integrate(&f).unwrap();
        let mut values = ValueMap::new(*occ.spec());
        values.fuse(&fp, 0.5).unwrap();
    }

    #[test]
    fn invalid_depth_never_creates_obstacles(values in proptest::collection::vec(invalid_depth(), 24 * 18), pitch in -0.5f64..0.5) {
        let depth = DepthImage::new(24, 18, values).unwrap();
        let f = DepthFrame::new(depth, small_camera(), world_from_camera_on_base([1.0, 1.0], 0.3, 1.31, pitch)).unwrap();
        let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
        let fp = occ.integrate(&f).unwrap();
        prop_assert_eq!(fp.hits, 0);
        prop_assert!(occ.mask_of(CellState::Occupied).data().iter().all(|o| !o));
    }

    #[test]
    fn making_pixels_invalid_only_removes_obstacles(
        yaw in -3.2f64..3.2, drop in proptest::collection::vec(any::<bool>(), 24 * 18), bad in invalid_depth(),
    ) {
        let scene = BoxScene::room(6.0, 5.0, 2.5, 0.1).with_box(Vec3::new(3.5, 2.0, 0.0), Vec3::new(4.1, 2.6, 0.8), 10);
        let k = small_camera();
        let (f, _) = frame(&scene, &k, [2.0, 2.0], yaw);
        let mut full = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
        full.integrate(&f).unwrap();
        let values: Vec<f32> = f.depth().data().iter().zip(&drop).map(|(&d, &x)| if x { bad } else { d }).collect();
        let g = DepthFrame::new(DepthImage::new(24, 18, values).unwrap(), k, *f.world_from_camera()).unwrap();
        let mut part = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
        part.integrate(&g).unwrap();
        prop_assert_eq!(full.spec(), part.spec());
        let a = full.mask_of(CellState::Occupied);
        for (i, &o) in part.mask_of(CellState::Occupied).data().iter().enumerate() {
            prop_assert!(!o || a.data()[i]);
        }
    }

    #[test]
    fn value_fusion_stays_in_range(scores in proptest::collection::vec((-5.0f32..5.0, -1.0f32..1.0), 1..30)) {
        let s = GridSpec::centered(0.1, [0.0, 0.0], 4).unwrap();
        let mut m = ValueMap::new(s);
        let lo = scores.iter().map(|x| x.0).fold(f32::INFINITY, f32::min);
        let hi = scores.iter().map(|x| x.0).fold(f32::NEG_INFINITY, f32::max);
        for &(score, angle) in &scores {
            let fp = FrameFootprint { spec: s, cells: vec![(Cell::new(1, 1), angle)], hfov_rad: 1.38, hits: 0 };
            m.fuse(&fp, score).unwrap();
        }
        let v = m.value(Cell::new(1, 1)).unwrap();
        let c = m.confidences()[Cell::new(1, 1)];
        prop_assert!(v >= lo - 1e-4 && v <= hi + 1e-4, "{} not in [{}, {}]", v, lo, hi);
        prop_assert!((0.0..=1.0).contains(&c));
    }

    #[test]
    fn kept_views_hold_every_distinct_caption_they_have_room_for(
        views in proptest::collection::vec((0u8..4, 0u8..10), 1..12),
        k in 1usize..5,
    ) {
        let config = ObjectMapConfig { max_views: k, ..ObjectMapConfig::default() };
        let mut m = ObjectMap::new(config).unwrap();
        let pts: Vec<Vec3> = (0..64).map(|j| Vec3::new((j % 4) as f32, ((j / 4) % 4) as f32, (j / 16) as f32) * 0.05).collect();
        for &(c, s) in &views {
            let view = ObjectView { world_from_camera: nalgebra::Isometry3::identity(), caption: format!("c{c}"), score: f32::from(s) / 10.0, image_png: None };
            m.fuse_points("chair", &pts, view).unwrap();
        }
        prop_assert_eq!(m.len(), 1);
        let kept = m.iter().next().unwrap().views().to_vec();
        let captions: std::collections::BTreeSet<&str> = views.iter().map(|&(c, _)| ["c0", "c1", "c2", "c3"][usize::from(c)]).collect();
        prop_assert_eq!(kept.len(), views.len().min(k));
        let distinct: std::collections::BTreeSet<&str> = kept.iter().map(|v| v.caption.as_str()).collect();
        prop_assert_eq!(distinct.len(), captions.len().min(k));
        let best = views.iter().map(|&(_, s)| s).max().unwrap();
        prop_assert_eq!(kept[0].score, f32::from(best) / 10.0);
        // A caption's first kept view is the best of that caption.
        for v in &kept {
            let first = kept.iter().find(|w| w.caption == v.caption).unwrap();
            let best_of = views.iter().filter(|&&(c, _)| format!("c{c}") == v.caption).map(|&(_, s)| s).max().unwrap();
            prop_assert_eq!(first.score, f32::from(best_of) / 10.0);
        }
    }

    #[test]
    fn detection_order_does_not_change_the_instances(
        dets in proptest::collection::vec((0u8..2, 0.0f32..1.0, 0.0f32..1.0, 0.1f32..0.5, 0.0f32..1.0), 1..8)
            .prop_flat_map(|v| { let n = v.len(); (Just(v), Just((0..n).collect::<Vec<_>>()).prop_shuffle()) })
    ) {
        let (dets, order) = dets;
        let fuse = |idx: &mut dyn Iterator<Item = usize>| {
            let mut m = ObjectMap::new(ObjectMapConfig::default()).unwrap();
            for i in idx {
                let (cat, x, y, size, score) = dets[i];
                let n = (size / 0.03) as usize + 2;
                let pts: Vec<Vec3> = (0..n * n * n)
                    .map(|j| Vec3::new(x, y, 0.0) + Vec3::new((j % n) as f32, ((j / n) % n) as f32, (j / (n * n)) as f32) * 0.03)
                    .collect();
                // Captions repeat, so the kept views mix distinct captions and repeats.
                let view = ObjectView { world_from_camera: nalgebra::Isometry3::identity(), caption: format!("d{}", i % 3), score, image_png: None };
                m.fuse_points(["chair", "table"][cat as usize], &pts, view).unwrap();
            }
            let mut out: Vec<_> = m.iter().map(|o| {
                let mut boxes: Vec<[f32; 6]> = o.member_boxes().iter().map(|b| [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z]).collect();
                boxes.sort_by(|a, b| a.partial_cmp(b).unwrap());
                let pts: Vec<[f32; 3]> = o.points().map(|p| p.to_array()).collect();
                (o.category().to_owned(), pts, boxes, o.views().to_vec(), o.detections(), o.centroid().to_array())
            }).collect();
            out.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.partial_cmp(&b.1).unwrap()));
            out
        };
        let a = fuse(&mut (0..dets.len()));
        let b = fuse(&mut order.iter().copied());
        prop_assert_eq!(a, b);
    }
}

#[test]
fn regression_no_return_rays_over_a_wall_do_not_clear_the_floor_behind_it() {
    // A 2 m wall without a ceiling: pixels above it see nothing.
    let scene =
        BoxScene { boxes: vec![] }.with_box(Vec3::new(2.0, -5.0, 0.0), Vec3::new(2.1, 5.0, 2.0), 1);
    let k = PinholeIntrinsics::from_hfov(64, 48, 79f32.to_radians()).unwrap();
    let (f, _) = frame(&scene, &k, [0.0, 0.0], 0.0);
    let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
    occ.integrate(&f).unwrap();
    assert_eq!(occ.state_at(Point2::new(1.5, 0.0)), Some(CellState::Free));
    assert_eq!(
        occ.state_at(Point2::new(2.02, 0.0)),
        Some(CellState::Occupied)
    );
    for x in [2.2, 3.0, 4.0] {
        assert_eq!(
            occ.state_at(Point2::new(x, 0.0)),
            Some(CellState::Unknown),
            "x = {x}"
        );
    }
}

#[test]
fn occupancy_evidence_round_trips_and_rejects_bad_saves() {
    let s = GridSpec::new(0.05, [0.0, 0.0], 8, 4).unwrap();
    let mut g = OccupancyGrid::new(s, OccupancyConfig::default()).unwrap();
    g.set_state(Cell::new(1, 1), CellState::Occupied).unwrap();
    g.set_state(Cell::new(2, 1), CellState::Free).unwrap();
    let back = OccupancyGrid::from_evidence(
        s,
        g.config().clone(),
        g.log_odds_data().to_vec(),
        g.observed_data().to_vec(),
    )
    .unwrap();
    assert_eq!(back.state_grid(), g.state_grid());
    assert_eq!(back.observed_rect(), g.observed_rect());
    assert_eq!(back.dirty(), Some(s.full_rect()));
    let n = s.len();
    let cfg = OccupancyConfig::default();
    for (lo, obs) in [
        (vec![0.0; n - 1], vec![false; n]),
        (vec![0.0; n], vec![false; n + 1]),
        (vec![f32::NAN; n], vec![false; n]),
        (vec![cfg.log_odds_max + 1.0; n], vec![true; n]),
    ] {
        assert!(OccupancyGrid::from_evidence(s, cfg.clone(), lo, obs).is_err());
    }
}

#[test]
fn evidence_that_keeps_every_state_marks_nothing_dirty() {
    // A wall in front: once its cells and the floor before it have settled, seeing the
    // same again changes no state, so nothing derived from states needs recomputing.
    let scene =
        BoxScene { boxes: vec![] }.with_box(Vec3::new(4.0, -2.0, 0.0), Vec3::new(4.2, 7.0, 2.0), 1);
    let k = small_camera();
    let (f, _) = frame(&scene, &k, [1.0, 2.5], 0.0);
    let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
    occ.integrate(&f).unwrap();
    assert!(occ.take_dirty().is_some());
    for _ in 0..20 {
        occ.integrate(&f).unwrap();
    }
    let _ = occ.take_dirty();
    occ.integrate(&f).unwrap();
    assert_eq!(occ.take_dirty(), None);
    // A new obstacle is a change again.
    let scene = scene.with_box(Vec3::new(2.5, 2.3, 0.0), Vec3::new(2.8, 2.7, 1.0), 2);
    let (f, _) = frame(&scene, &k, [1.0, 2.5], 0.0);
    let before = occ.state_grid();
    // Settled free cells need a few hits to turn occupied.
    for _ in 0..10 {
        occ.integrate(&f).unwrap();
    }
    let dirty = occ.take_dirty().unwrap();
    let after = occ.state_grid();
    let spec = *occ.spec();
    let changed: Vec<Cell> = (0..spec.len())
        .filter(|&i| before.data()[i] != after.data()[i])
        .map(|i| spec.cell_at(i))
        .collect();
    assert!(changed.iter().any(|&c| after[c] == CellState::Occupied));
    for c in changed {
        assert!(dirty.contains(c), "{dirty:?} misses {c:?}");
    }
}

#[test]
fn regression_rays_over_a_low_box_at_close_range_keep_it_occupied() {
    // A 0.5 m box seen from 3 m, then from right in front of it, where the camera's
    // rays pass over its top (it is in the blind zone at the camera's feet).
    let scene = BoxScene::room(6.0, 5.0, 2.5, 0.1).with_box(
        Vec3::new(3.0, 2.0, 0.0),
        Vec3::new(3.6, 3.0, 0.5),
        7,
    );
    let k = PinholeIntrinsics::from_hfov(160, 120, 79f32.to_radians()).unwrap();
    let mut occ = OccupancyGrid::new(spec(), OccupancyConfig::default()).unwrap();
    let (far, _) = frame(&scene, &k, [0.3, 2.5], 0.0);
    occ.integrate(&far).unwrap();
    let front_face = Point2::new(3.02, 2.5);
    assert_eq!(occ.state_at(front_face), Some(CellState::Occupied));
    let (near, _) = frame(&scene, &k, [2.6, 2.5], 0.0);
    for _ in 0..20 {
        occ.integrate(&near).unwrap();
    }
    assert_eq!(occ.state_at(front_face), Some(CellState::Occupied));
}

proptest! {
    #[test]
    fn the_cells_of_a_disc_are_exactly_those_whose_centres_lie_within_it_in_storage_order(
        w in 1usize..40, h in 1usize..40,
        ox in -3.0f64..3.0, oy in -3.0f64..3.0,
        px in -5.0f64..5.0, py in -5.0f64..5.0, r in 0.0f64..1.5,
    ) {
        let spec = GridSpec::new(0.1, [ox, oy], w, h).unwrap();
        let p = Point2::new(px, py);
        let got: Vec<Cell> = spec.cells_in_disc(p, r).collect();
        let brute: Vec<Cell> = (0..spec.len())
            .map(|i| spec.cell_at(i))
            .filter(|&c| (spec.cell_center(c) - p).norm() <= r)
            .collect();
        prop_assert_eq!(got, brute);
    }

    #[test]
    fn a_window_is_the_square_around_the_point_clipped_to_the_grid(
        w in 1usize..30, h in 1usize..30, px in -2.0f64..5.0, py in -2.0f64..5.0,
        half in 0usize..8,
    ) {
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let p = Point2::new(px, py);
        let (cx, cy) = spec.signed_cell_of(p).unwrap();
        let h = half as i64;
        let brute: Vec<Cell> = (0..spec.len())
            .map(|i| spec.cell_at(i))
            .filter(|c| (c.ix as i64 - cx).abs() <= h && (c.iy as i64 - cy).abs() <= h)
            .collect();
        let got: Vec<Cell> = spec
            .window_around(p, half)
            .map(|r| r.cells().collect())
            .unwrap_or_default();
        prop_assert_eq!(got, brute);
    }
}

#[test]
fn discs_of_bad_points_or_radii_are_empty() {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 20, 20).unwrap();
    let inside = Point2::new(0.5, 0.5);
    assert_eq!(
        spec.cells_in_disc(inside, 0.0).count(),
        0,
        "no centre at the point"
    );
    assert_eq!(
        spec.cells_in_disc(Point2::new(0.525, 0.525), 0.0).count(),
        1
    );
    for (p, r) in [
        (Point2::new(f64::NAN, 0.5), 1.0),
        (inside, f64::NAN),
        (inside, -1.0),
        (inside, f64::INFINITY),
        (Point2::new(1e300, 0.0), 1.0),
        (Point2::new(50.0, 50.0), 1.0),
    ] {
        assert_eq!(spec.cells_in_disc(p, r).count(), 0, "{p:?} {r}");
    }
    // A huge radius is every cell, without a huge window.
    assert_eq!(spec.cells_in_disc(inside, 1e12).count(), spec.len());
}

/// A camera pose from its position, heading, pitch (down positive) and roll about the
/// optical axis (clockwise in the image positive), all in one rotation.
fn handheld_pose(xyz: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> nalgebra::Isometry3<f64> {
    let upright = world_from_camera_on_base([xyz[0], xyz[1]], yaw, xyz[2], pitch);
    upright * nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), roll)
}

/// A room with furniture of every height the band cares about: a low box (under the
/// lowest rays at close range), a cabinet, a table top on legs and a tall shelf.
fn furnished_room() -> BoxScene {
    BoxScene::room(6.0, 5.0, 2.6, 0.1)
        .with_box(Vec3::new(1.2, 3.5, 0.0), Vec3::new(1.6, 3.9, 0.25), 10)
        .with_box(Vec3::new(3.5, 2.0, 0.0), Vec3::new(4.1, 2.6, 0.8), 11)
        .with_box(Vec3::new(2.0, 0.6, 0.7), Vec3::new(3.0, 1.4, 0.75), 12)
        .with_box(Vec3::new(2.0, 0.6, 0.0), Vec3::new(2.05, 0.65, 0.7), 13)
        .with_box(Vec3::new(5.4, 3.0, 0.0), Vec3::new(5.9, 4.8, 1.9), 14)
}

/// The camera rotated a quarter turn about its optical axis, with the image turned so
/// that every pixel sees the ray it saw before: `B(u, v) = A(W - 1 - v, u)`.
fn quarter_turned(
    k: &PinholeIntrinsics,
    depth: &DepthImage,
    pose: &nalgebra::Isometry3<f64>,
) -> DepthFrame {
    let (w, h) = (k.width(), k.height());
    let kb = PinholeIntrinsics::new(k.fy(), k.fx(), h as f32 / 2.0, w as f32 / 2.0, h, w).unwrap();
    let mut data = Vec::with_capacity(w * h);
    for vb in 0..w {
        for ub in 0..h {
            data.push(depth.get(w - 1 - vb, ub).unwrap());
        }
    }
    let turn = nalgebra::UnitQuaternion::from_axis_angle(
        &nalgebra::Vector3::z_axis(),
        std::f64::consts::FRAC_PI_2,
    );
    DepthFrame::new(DepthImage::new(h, w, data).unwrap(), kb, pose * turn).unwrap()
}

/// The camera rotated half a turn about its optical axis, the image upside down.
fn half_turned(
    k: &PinholeIntrinsics,
    depth: &DepthImage,
    pose: &nalgebra::Isometry3<f64>,
) -> DepthFrame {
    let mut data = depth.data().to_vec();
    data.reverse();
    let turn = nalgebra::UnitQuaternion::from_axis_angle(
        &nalgebra::Vector3::z_axis(),
        std::f64::consts::PI,
    );
    DepthFrame::new(
        DepthImage::new(k.width(), k.height(), data).unwrap(),
        *k,
        pose * turn,
    )
    .unwrap()
}

/// Cells whose state differs between two grids of one spec, and the observed cells.
fn differing_cells(a: &OccupancyGrid, b: &OccupancyGrid) -> (usize, usize) {
    assert_eq!(a.spec(), b.spec());
    let (sa, sb) = (a.state_grid(), b.state_grid());
    let differ = sa
        .data()
        .iter()
        .zip(sb.data())
        .filter(|(x, y)| x != y)
        .count();
    let seen = sa
        .data()
        .iter()
        .filter(|s| **s != CellState::Unknown)
        .count();
    (differ, seen)
}

fn map_of(frames: &[DepthFrame]) -> OccupancyGrid {
    // Cell edges off the room's walls, so that a wall's face does not lie on one (where
    // rounding alone decides the cell of each hit).
    let spec = GridSpec::centered(0.05, [3.013, 2.517], 200).unwrap();
    let mut occ = OccupancyGrid::new(spec, OccupancyConfig::default()).unwrap();
    for f in frames {
        occ.integrate(f).unwrap();
    }
    occ
}

/// Two cameras that see the same rays give the same map. The rays of the turned
/// camera are computed from other axes, so a ray grazing a cell's corner may land in
/// its neighbour: a handful of cells in a thousand may differ, never more ...
const SAME_RAYS_TOLERANCE: f64 = 0.004;

/// ... besides whole lines of free cells: a ray on the edge of a direction bin that
/// rounding moves into the neighbouring bin changes where those two bins' free space
/// ends (the second-farthest endpoint of each), by up to the sensor's range. Cells that
/// differ this way lie on a few lines from a sensor, at most this many a frame.
const FLIPPED_LINES_PER_FRAME: usize = 2;

/// The cells that differ between `a` and `b`, split into those on straight lines from
/// one of `sensors` (at least 4 cells on one bearing, within one cell of it) and the
/// others; the number of such lines.
fn differences_off_lines(
    a: &OccupancyGrid,
    b: &OccupancyGrid,
    sensors: &[Point2<f64>],
) -> (usize, usize) {
    let (sa, sb) = (a.state_grid(), b.state_grid());
    let spec = *sa.spec();
    let res = spec.resolution_m();
    let cells: Vec<Point2<f64>> = (0..spec.height())
        .flat_map(|y| (0..spec.width()).map(move |x| Cell::new(x, y)))
        .filter(|c| sa.get(*c) != sb.get(*c))
        .map(|c| spec.cell_center(c))
        .collect();
    let mut on_line = vec![false; cells.len()];
    let mut lines = 0;
    for s in sensors {
        let mut left: Vec<usize> = (0..cells.len()).filter(|&i| !on_line[i]).collect();
        while let Some(&seed) = left.first() {
            let dir = (cells[seed] - s).normalize();
            let near: Vec<usize> = left
                .iter()
                .copied()
                .filter(|&i| {
                    let v = cells[i] - s;
                    v.dot(&dir) > 0.0 && (v.x * dir.y - v.y * dir.x).abs() <= res
                })
                .collect();
            if near.len() >= 4 {
                lines += 1;
                for &i in &near {
                    on_line[i] = true;
                }
            }
            left.retain(|i| !near.contains(i) && *i != seed);
        }
    }
    (on_line.iter().filter(|l| !**l).count(), lines)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn a_camera_turned_about_its_axis_that_sees_the_same_rays_builds_the_same_map(
        path in proptest::collection::vec(
            (1.0f64..5.0, 1.0f64..4.0, 0.8f64..1.6, -3.2f64..3.2, -0.3f64..0.8, -3.2f64..3.2), 1..4),
        holes in proptest::collection::vec(any::<bool>(), 40 * 30),
    ) {
        // Upright, pitched and hand-held poses alike; a sensor's holes on top.
        let scene = furnished_room();
        let k = PinholeIntrinsics::from_hfov(40, 30, 79f32.to_radians()).unwrap();
        let (mut a, mut half, mut quarter) = (Vec::new(), Vec::new(), Vec::new());
        for &(x, y, z, yaw, pitch, roll) in &path {
            let pose = handheld_pose([x, y, z], yaw, pitch, roll);
            let (depth, _) = scene.render(&k, &pose);
            let values = depth.data().iter().zip(&holes).map(|(&d, &hole)| if hole && d < 3.0 { f32::NAN } else { d }).collect();
            let depth = DepthImage::new(40, 30, values).unwrap();
            half.push(half_turned(&k, &depth, &pose));
            quarter.push(quarter_turned(&k, &depth, &pose));
            a.push(DepthFrame::new(depth, k, pose).unwrap());
        }
        let base = map_of(&a);
        let sensors: Vec<Point2<f64>> = path.iter().map(|p| Point2::new(p.0, p.1)).collect();
        for (name, turned) in [("half", &half), ("quarter", &quarter)] {
            let other = map_of(turned);
            let (differ, seen) = differing_cells(&base, &other);
            prop_assert!(seen > 0);
            let (off_lines, lines) = differences_off_lines(&base, &other, &sensors);
            prop_assert!(off_lines as f64 <= SAME_RAYS_TOLERANCE * seen as f64 + 1.0,
                "{name} turn: {differ} of {seen} seen cells differ, {off_lines} off {lines} lines");
            prop_assert!(lines <= FLIPPED_LINES_PER_FRAME * path.len(),
                "{name} turn: the differences lie on {lines} lines from the sensors");
        }
    }
}

#[test]
fn regression_a_camera_mounted_upside_down_builds_the_upright_map() {
    // The blind zone at the camera's feet came from the image's last row, the lowest
    // ray only for a camera mounted upright. Upside down, the last row is the highest
    // ray, so no ray ever counted as reaching the floor: a phantom obstacle (a person
    // who walked by) stayed in the map however long the camera looked through it.
    let scene = furnished_room();
    let k = PinholeIntrinsics::from_hfov(160, 120, 79f32.to_radians()).unwrap();
    let phantom = Point2::new(3.0, 3.3);
    let mut maps = Vec::new();
    for upside_down in [false, true] {
        let mut occ = map_of(&[]);
        let c = occ.spec().cell_of(phantom).unwrap();
        occ.set_state(c, CellState::Occupied).unwrap();
        for pitch in [0.0, 0.3] {
            let pose = world_from_camera_on_base([0.8, 3.3], 0.0, 1.31, pitch);
            let (depth, _) = scene.render(&k, &pose);
            let f = if upside_down {
                half_turned(&k, &depth, &pose)
            } else {
                DepthFrame::new(depth, k, pose).unwrap()
            };
            for _ in 0..10 {
                occ.integrate(&f).unwrap();
            }
        }
        maps.push(occ);
    }
    let (differ, seen) = differing_cells(&maps[0], &maps[1]);
    assert!(
        differ as f64 <= SAME_RAYS_TOLERANCE * seen as f64,
        "{differ} of {seen}"
    );
    for m in &maps {
        assert_eq!(m.state_at(phantom), Some(CellState::Free));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn whatever_poses_arrive_the_grid_stays_inside_its_extent(
        poses in proptest::collection::vec((-1e4f64..1e4, -1e4f64..1e4, -3.2f64..3.2, 0u8..4), 1..12),
    ) {
        // A grid that may grow 20 m from where it began: frames beyond are refused, rays
        // past the edge are cut there, and the grid never holds more than the square.
        let config = OccupancyConfig { max_extent_m: 20.0, ..OccupancyConfig::default() };
        let mut occ = OccupancyGrid::new(GridSpec::centered(0.05, [3.0, 2.5], 200).unwrap(), config).unwrap();
        let k = small_camera();
        let bound = (2.0 * 20.0 / 0.05) as usize + 1;
        for (x, y, yaw, scale) in poses {
            // Near the start, near the extent's edge, or anywhere.
            let (x, y) = match scale {
                0 => (3.0 + x * 1e-3, 2.5 + y * 1e-3),
                1 => (3.0 + x.signum() * 19.5, 2.5 + y * 1e-3),
                _ => (x, y),
            };
            let depth = DepthImage::new(24, 18, vec![f32::INFINITY; 24 * 18]).unwrap();
            let f = DepthFrame::new(depth, k, world_from_camera_on_base([x, y], yaw, 1.31, 0.0)).unwrap();
            let inside = (x - 3.0).abs() <= 20.0 && (y - 2.5).abs() <= 20.0;
            match occ.integrate(&f) {
                Ok(_) => prop_assert!(inside, "({x}, {y}) was taken"),
                Err(MapError::OutsideExtent { .. }) => prop_assert!(!inside, "({x}, {y}) was refused"),
                Err(e) => prop_assert!(false, "{e}"),
            }
            let s = occ.spec();
            prop_assert!(s.width() <= bound && s.height() <= bound, "{s:?}");
        }
    }
}

#[test]
fn regression_far_speckles_free_no_line_through_a_wall() {
    // A Kinect's far outliers (16UC1 65535, one pixel in a thousand here) each traced a
    // line of free cells through the walls to the sensor's range; at 640 x 480 a bin of
    // directions often holds two, past the second-farthest rule: a fan of free space
    // outside the room, with skeleton nodes on it.
    let scene = BoxScene::room(6.0, 5.0, 2.5, 0.1);
    let k = PinholeIntrinsics::from_hfov(640, 480, 57f32.to_radians()).unwrap();
    let run = |speckles: bool, stride: usize| {
        let cfg = OccupancyConfig {
            pixel_stride: stride,
            ..OccupancyConfig::default()
        };
        let mut occ =
            OccupancyGrid::new(GridSpec::centered(0.05, [3.0, 2.5], 300).unwrap(), cfg).unwrap();
        for step in 0..12usize {
            let yaw = step as f64 * 30f64.to_radians();
            let pose = world_from_camera_on_base([3.0, 2.5], yaw, 1.31, 0.2);
            let (depth, _) = scene.render(&k, &pose);
            let mut data = depth.data().to_vec();
            if speckles {
                for (i, d) in data.iter_mut().enumerate() {
                    if (i * 7919 + step * 13) % 1000 == 0 {
                        *d = 65.535;
                    }
                }
            }
            let depth = DepthImage::new(640, 480, data).unwrap();
            occ.integrate(&DepthFrame::new(depth, k, pose).unwrap())
                .unwrap();
        }
        let spec = *occ.spec();
        let states = occ.state_grid();
        let (mut inside, mut outside) = (0usize, 0usize);
        for (i, s) in states.data().iter().enumerate() {
            if *s != CellState::Free {
                continue;
            }
            let p = spec.cell_center(spec.cell_at(i));
            // The walls are 0.1 m thick around [0, 6] x [0, 5].
            if p.x > -0.1 && p.x < 6.1 && p.y > -0.1 && p.y < 5.1 {
                inside += 1;
            } else {
                outside += 1;
            }
        }
        (inside, outside)
    };
    for stride in [1, 2] {
        let (clean_in, clean_out) = run(false, stride);
        let (noisy_in, noisy_out) = run(true, stride);
        assert_eq!(clean_out, 0, "stride {stride}");
        assert_eq!(noisy_out, 0, "stride {stride}: free cells outside the room");
        assert!(
            noisy_in.abs_diff(clean_in) * 100 <= clean_in,
            "stride {stride}: {noisy_in} against {clean_in}"
        );
    }
}

/// A chair-sized box 1 m before the back wall of a room, seen from 2.5 m: the
/// chair's pixel box, grown by a margin as a detector's would be, holds wall and floor.
fn chair_scene() -> (BoxScene, Vec3, Vec3, DepthFrame, PixelBox) {
    let (min, max) = (Vec3::new(4.0, 2.2, 0.0), Vec3::new(4.5, 2.8, 0.9));
    let scene = BoxScene::room(6.0, 5.0, 2.5, 0.1).with_box(min, max, 10);
    let k = PinholeIntrinsics::from_hfov(320, 240, 60f32.to_radians()).unwrap();
    let (f, ids) = frame(&scene, &k, [1.5, 2.5], 0.0);
    let (mut b, mut any) = (
        PixelBox {
            u_min: usize::MAX,
            v_min: usize::MAX,
            u_max: 0,
            v_max: 0,
        },
        false,
    );
    for (i, _) in ids.iter().enumerate().filter(|(_, id)| **id == 10) {
        let (u, v) = (i % 320, i / 320);
        b.u_min = b.u_min.min(u);
        b.v_min = b.v_min.min(v);
        b.u_max = b.u_max.max(u + 1);
        b.v_max = b.v_max.max(v + 1);
        any = true;
    }
    assert!(any);
    let m = 12;
    let b = PixelBox {
        u_min: b.u_min.saturating_sub(m),
        v_min: b.v_min.saturating_sub(m),
        u_max: (b.u_max + m).min(320),
        v_max: (b.v_max + m).min(240),
    };
    (scene, min, max, f, b)
}

/// World points of the masked pixels of a frame.
fn masked_points(f: &DepthFrame, mask: &InstanceMask) -> Vec<nalgebra::Point3<f64>> {
    let k = f.intrinsics();
    let w = f.depth().width();
    mask.bits()
        .iter()
        .enumerate()
        .filter(|(_, b)| **b)
        .filter_map(|(i, _)| {
            let (u, v) = (i % w, i / w);
            let d = f64::from(f.depth().get(u, v)?);
            let ray = nalgebra::Point3::new(
                f64::from(k.normalized_x(u)) * d,
                f64::from(k.normalized_y(v)) * d,
                d,
            );
            Some(f.world_from_camera() * ray)
        })
        .collect()
}

#[test]
fn a_box_over_a_chair_and_the_wall_behind_masks_the_chair_alone() {
    let (_, min, max, f, b) = chair_scene();
    let mut masker = BoxMasker::new(BoxMaskConfig::default()).unwrap();
    let mask = masker.mask(&f, b).unwrap();
    let points = masked_points(&f, &mask);
    assert!(points.len() > 500, "{} points", points.len());
    let off = |p: &nalgebra::Point3<f64>| {
        let gap = |x: f64, lo: f32, hi: f32| (f64::from(lo) - x).max(x - f64::from(hi)).max(0.0);
        gap(p.x, min.x, max.x)
            .hypot(gap(p.y, min.y, max.y))
            .hypot(gap(p.z, min.z, max.z))
    };
    let worst = points.iter().map(off).fold(0.0, f64::max);
    assert!(worst <= 0.1, "a masked point {worst:.2} m from the chair");
    // The whole box would have taken in the wall, a metre behind.
    let whole = InstanceMask::from_box(320, 240, b);
    let worst_whole = masked_points(&f, &whole)
        .iter()
        .map(off)
        .fold(0.0, f64::max);
    assert!(worst_whole > 0.9, "{worst_whole}");
    // Fused, the object's box is the chair's.
    let mut objects = ObjectMap::new(ObjectMapConfig::default()).unwrap();
    let det = Detection {
        bbox: b,
        score: 0.9,
        category: "chair".into(),
        mask,
    };
    let out = objects
        .fuse_detection(&det, &f, "a chair".into(), None)
        .unwrap();
    assert!(matches!(out, FuseOutcome::Created(_)), "{out:?}");
    let o = objects.iter().next().unwrap();
    // Its centre is on the chair (the face the camera sees, at x = 4.0).
    let c = o.centroid_xy();
    assert!(
        (3.9..=4.6).contains(&c.x) && (c.y - 2.5).abs() < 0.15,
        "{c:?}"
    );
}

#[test]
fn a_box_of_holes_floor_or_outside_the_image_gives_no_mask() {
    let (_, _, _, f, b) = chair_scene();
    let mut masker = BoxMasker::new(BoxMaskConfig::default()).unwrap();
    let outside = PixelBox {
        u_min: 400,
        v_min: 10,
        u_max: 500,
        v_max: 20,
    };
    assert!(masker.mask(&f, outside).is_none());
    let empty = PixelBox {
        u_max: b.u_min,
        ..b
    };
    assert!(masker.mask(&f, empty).is_none());
    // Only floor: the bottom left corner of the image looks at the floor, left of the
    // chair.
    let floor = PixelBox {
        u_min: 0,
        v_min: 225,
        u_max: 40,
        v_max: 240,
    };
    assert!(masker.mask(&f, floor).is_none());
    let holes = DepthFrame::new(
        DepthImage::new(320, 240, vec![f32::NAN; 320 * 240]).unwrap(),
        *f.intrinsics(),
        *f.world_from_camera(),
    )
    .unwrap();
    assert!(masker.mask(&holes, b).is_none());
    for bad in [
        BoxMaskConfig {
            bin_m: 0.0,
            ..BoxMaskConfig::default()
        },
        BoxMaskConfig {
            min_share: f32::NAN,
            ..BoxMaskConfig::default()
        },
        BoxMaskConfig {
            min_depth_m: 6.0,
            ..BoxMaskConfig::default()
        },
    ] {
        assert!(BoxMasker::new(bad).is_err(), "{bad:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn a_box_mask_lies_in_its_box_and_in_one_band_of_depth(
        depth in prop::collection::vec(
            prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(0.0f32), 0.1f32..8.0],
            24 * 16,
        ),
        u0 in 0usize..30, v0 in 0usize..20, du in 0usize..30, dv in 0usize..20,
    ) {
        let k = PinholeIntrinsics::from_hfov(24, 16, 1.0).unwrap();
        let f = DepthFrame::new(
            DepthImage::new(24, 16, depth).unwrap(),
            k,
            world_from_camera_on_base([0.0, 0.0], 0.0, 1.2, 0.0),
        ).unwrap();
        let b = PixelBox { u_min: u0, v_min: v0, u_max: u0 + du, v_max: v0 + dv };
        let cfg = BoxMaskConfig::default();
        let mut masker = BoxMasker::new(cfg).unwrap();
        if let Some(mask) = masker.mask(&f, b) {
            prop_assert!(mask.count() > 0);
            let mut band = (f32::INFINITY, f32::NEG_INFINITY);
            for (i, _) in mask.bits().iter().enumerate().filter(|(_, m)| **m) {
                let (u, v) = (i % 24, i / 24);
                prop_assert!(u >= b.u_min && u < b.u_max && v >= b.v_min && v < b.v_max);
                let d = f.depth().get(u, v).unwrap();
                prop_assert!(d >= cfg.min_depth_m && d <= cfg.max_depth_m, "{d}");
                band = (band.0.min(d), band.1.max(d));
            }
            // Every reading in the box within the band's depths is in the mask: a band,
            // not a scatter (floor points aside, which lie below the camera's horizon).
            for v in b.v_min..b.v_max.min(16) {
                for u in b.u_min..b.u_max.min(24) {
                    let d = f.depth().get(u, v).unwrap();
                    let in_band = d >= band.0 && d <= band.1;
                    let above_floor = v < 8;
                    if in_band && above_floor {
                        prop_assert!(mask.bits()[v * 24 + u], "({u}, {v}) at {d} m");
                    }
                }
            }
        }
    }
}
