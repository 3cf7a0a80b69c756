//! The memory as ROS 2 messages, for `RViz` and Foxglove: the occupancy grid as
//! `nav_msgs/OccupancyGrid`, the memory graph as `visualization_msgs/MarkerArray`, a
//! plan as `nav_msgs/Path`. What the live node publishes on `/ssmg/map`, `/ssmg/graph`
//! and `/ssmg/plan`; usable today to write a replayed memory into a ROS bag.

use nalgebra::Point2;
use ssmg_graph::{Memory, NodeRole};
use ssmg_map::{CellState, GridSpec, ValueMap};

use crate::msg::{
    ColorRgba, Header, MapMetaData, Marker, MarkerArray, OccupancyGrid, Path, Point, Pose,
    PoseStamped, Quaternion, Time, Vector3,
};

const fn identity() -> Pose {
    Pose {
        position: Point {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
    }
}

fn header(frame_id: &str, stamp: &Time) -> Header {
    Header {
        stamp: stamp.clone(),
        frame_id: frame_id.to_owned(),
    }
}

/// An `OccupancyGrid` of `spec` with cell values `data` (row-major, row 0 at the origin).
fn grid_msg(spec: &GridSpec, data: Vec<i8>, frame_id: &str, stamp: &Time) -> OccupancyGrid {
    let o = spec.origin_xy();
    OccupancyGrid {
        header: header(frame_id, stamp),
        info: MapMetaData {
            map_load_time: stamp.clone(),
            resolution: spec.resolution_m() as f32,
            width: spec.width() as u32,
            height: spec.height() as u32,
            origin: Pose {
                position: Point {
                    x: o[0],
                    y: o[1],
                    z: 0.0,
                },
                ..identity()
            },
        },
        data,
    }
}

/// The smallest window of `spec`'s cells `(x0, y0, width, height)` that holds every
/// cell `known` says is; one cell at the origin when none is.
fn known_window(spec: &GridSpec, known: impl Fn(usize) -> bool) -> (usize, usize, usize, usize) {
    let w = spec.width();
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for i in (0..spec.len()).filter(|&i| known(i)) {
        let (x, y) = (i % w, i / w);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    if x0 == usize::MAX {
        (0, 0, 1, 1)
    } else {
        (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
    }
}

/// The window `(x0, y0, width, height)` of `spec`'s cells as a grid message, each
/// cell's value `value(index in spec)`.
fn window_msg(
    spec: &GridSpec,
    (x0, y0, w, h): (usize, usize, usize, usize),
    value: impl Fn(usize) -> i8,
    frame_id: &str,
    stamp: &Time,
) -> OccupancyGrid {
    let data = (y0..y0 + h)
        .flat_map(|y| (x0..x0 + w).map(move |x| y * spec.width() + x))
        .map(value)
        .collect();
    let o = spec.origin_xy();
    let r = spec.resolution_m();
    let origin = [o[0] + x0 as f64 * r, o[1] + y0 as f64 * r];
    let mut msg = grid_msg(spec, data, frame_id, stamp);
    msg.info.width = w as u32;
    msg.info.height = h as u32;
    msg.info.origin.position.x = origin[0];
    msg.info.origin.position.y = origin[1];
    msg
}

/// The occupancy grid: -1 unknown, 0 free, 100 occupied; row 0 at the origin, as
/// ssmg stores it (no flip). Only the window of the grid that holds every known cell
/// goes out (the rest is unknown): a 50 m grid of which 5 m are mapped is 1 MB a
/// message whole, 10 kB cut, and a large reliable message is one that DDS peers
/// deliver late or not at all.
pub fn occupancy_msg(memory: &Memory, frame_id: &str, stamp: &Time) -> OccupancyGrid {
    let states = memory.occupancy().state_grid();
    let cells = states.data();
    let window = known_window(states.spec(), |i| cells[i] != CellState::Unknown);
    let value = |i: usize| match cells[i] {
        CellState::Unknown => -1,
        CellState::Free => 0,
        CellState::Occupied => 100,
    };
    window_msg(states.spec(), window, value, frame_id, stamp)
}

/// The value map as a grid for `RViz`: each seen cell's value scaled so that the
/// largest is 100 (0 where every value is 0 or less), -1 where nothing was seen; cut to
/// the window of the seen cells, as [`occupancy_msg`] is.
pub fn value_msg(value: &ValueMap, frame_id: &str, stamp: &Time) -> OccupancyGrid {
    let (v, c) = (value.values().data(), value.confidences().data());
    let max = v
        .iter()
        .zip(c)
        .filter(|&(x, &k)| k > 0.0 && x.is_finite())
        .map(|(&x, _)| x)
        .fold(0.0f32, f32::max);
    let cell = |i: usize| {
        let (x, k) = (v[i], c[i]);
        if k <= 0.0 || !x.is_finite() {
            -1
        } else if max > 0.0 {
            (100.0 * x.max(0.0) / max).round().clamp(0.0, 100.0) as i8
        } else {
            0
        }
    };
    let window = known_window(value.spec(), |i| cell(i) >= 0);
    window_msg(value.spec(), window, cell, frame_id, stamp)
}

fn marker(frame_id: &str, stamp: &Time, ns: &str, id: i32, kind: i32) -> Marker {
    Marker {
        header: header(frame_id, stamp),
        ns: ns.to_owned(),
        id,
        kind,
        action: 0,
        pose: identity(),
        scale: Vector3 {
            x: 0.05,
            y: 0.05,
            z: 0.05,
        },
        color: ColorRgba {
            r: 1.0,
            g: 1.0,
            b: 1.0,
            a: 1.0,
        },
        ..Marker::default()
    }
}

fn point(p: Point2<f64>, z: f64) -> Point {
    Point { x: p.x, y: p.y, z }
}

/// Marker types (`visualization_msgs/Marker`).
const LINE_LIST: i32 = 5;
const SPHERE_LIST: i32 = 7;
const CUBE: i32 = 1;
const TEXT: i32 = 9;
/// A marker that clears the namespace's old ones (`DELETEALL`).
const DELETE_ALL: i32 = 3;

/// The memory graph: the skeleton's edges (one line list, blue), junctions (orange) and
/// endpoints (green) as sphere lists, and each object as a red box with a text label
/// of its id and category. The first marker clears the previous ones.
pub fn graph_markers(memory: &Memory, frame_id: &str, stamp: &Time) -> MarkerArray {
    let mut markers = vec![Marker {
        action: DELETE_ALL,
        ..marker(frame_id, stamp, "", 0, 0)
    }];
    let mut edges = marker(frame_id, stamp, "ssmg/skeleton", 0, LINE_LIST);
    edges.color = ColorRgba {
        r: 0.27,
        g: 0.5,
        b: 0.9,
        a: 1.0,
    };
    if let Some(sk) = memory.skeleton() {
        for e in sk.edges() {
            for w in e.polyline_in_world.windows(2) {
                edges.points.push(point(w[0], 0.05));
                edges.points.push(point(w[1], 0.05));
            }
        }
    }
    markers.push(edges);
    for (id, role, ns, color) in [
        (1, NodeRole::Junction, "ssmg/junctions", (0.92, 0.55, 0.08)),
        (2, NodeRole::Endpoint, "ssmg/endpoints", (0.12, 0.63, 0.24)),
    ] {
        let mut m = marker(frame_id, stamp, ns, id, SPHERE_LIST);
        m.scale = Vector3 {
            x: 0.25,
            y: 0.25,
            z: 0.25,
        };
        m.color = ColorRgba {
            r: color.0,
            g: color.1,
            b: color.2,
            a: 1.0,
        };
        m.points = memory
            .graph()
            .nodes_of_role(role)
            .map(|n| point(n.position_in_world, 0.1))
            .collect();
        markers.push(m);
    }
    for o in memory.objects().iter() {
        let b = o.aabb();
        let (c, s) = ((b.min + b.max) / 2.0, b.max - b.min);
        let id = o.id().0 as i32;
        let mut cube = marker(frame_id, stamp, "ssmg/objects", id, CUBE);
        cube.pose.position = Point {
            x: f64::from(c.x),
            y: f64::from(c.y),
            z: f64::from(c.z),
        };
        cube.scale = Vector3 {
            x: f64::from(s.x.max(0.01)),
            y: f64::from(s.y.max(0.01)),
            z: f64::from(s.z.max(0.01)),
        };
        cube.color = ColorRgba {
            r: 0.86,
            g: 0.12,
            b: 0.12,
            a: 0.6,
        };
        let mut label = marker(frame_id, stamp, "ssmg/labels", id, TEXT);
        label.pose.position = Point {
            x: f64::from(c.x),
            y: f64::from(c.y),
            z: f64::from(b.max.z) + 0.2,
        };
        label.scale.z = 0.2;
        label.text = format!("{} {}", o.id().0, o.category());
        markers.push(cube);
        markers.push(label);
    }
    MarkerArray { markers }
}

/// A plan through world points, as poses without orientation.
pub fn path_msg(points: &[Point2<f64>], frame_id: &str, stamp: &Time) -> Path {
    Path {
        header: header(frame_id, stamp),
        poses: points
            .iter()
            .map(|&p| PoseStamped {
                header: header(frame_id, stamp),
                pose: Pose {
                    position: point(p, 0.0),
                    ..identity()
                },
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use ssmg_graph::MemoryConfig;
    use ssmg_map::GridSpec;

    use super::*;

    #[test]
    fn an_empty_memory_is_an_unknown_grid_and_a_cleared_graph() {
        let spec = GridSpec::new(0.05, [-1.0, 2.0], 40, 20).unwrap();
        let memory = Memory::new(spec, MemoryConfig::default()).unwrap();
        let stamp = Time { sec: 3, nanosec: 0 };
        // Nothing known: one unknown cell at the grid's origin.
        let g = occupancy_msg(&memory, "odom", &stamp);
        assert_eq!((g.info.width, g.info.height), (1, 1));
        assert_eq!(g.data, vec![-1]);
        assert!((g.info.origin.position.y - 2.0).abs() < 1e-12);
        let m = graph_markers(&memory, "odom", &stamp);
        assert_eq!(m.markers[0].action, DELETE_ALL);
        assert!(m.markers[1].points.is_empty());
        let p = path_msg(
            &[Point2::new(1.0, 2.0), Point2::new(3.0, 4.0)],
            "odom",
            &stamp,
        );
        assert_eq!(p.poses.len(), 2);
        assert!((p.poses[1].pose.position.x - 3.0).abs() < 1e-12);
    }

    proptest::proptest! {
        /// The cut grid holds every known cell, each at its place in the world, and
        /// nothing but unknown cells is left out.
        #[test]
        fn the_cut_map_is_the_memory_at_every_known_cell(
            (w, h, cells) in proptest::strategy::Strategy::prop_flat_map((1usize..24, 1usize..24), |(w, h)| {
                (proptest::strategy::Just(w), proptest::strategy::Just(h),
                 proptest::collection::vec(0u8..6, w * h))
            }),
        ) {
            use proptest::prop_assert_eq;
            let spec = GridSpec::new(0.1, [-1.3, 0.7], w, h).unwrap();
            let mut memory = Memory::new(spec, MemoryConfig::default()).unwrap();
            for (i, &c) in cells.iter().enumerate() {
                // Mostly unknown: known cells are islands, as a robot's map is.
                let state = match c {
                    0 => CellState::Free,
                    1 => CellState::Occupied,
                    _ => continue,
                };
                memory.occupancy_mut().set_state(spec.cell_at(i), state).unwrap();
            }
            let g = occupancy_msg(&memory, "odom", &Time::default());
            let (gw, gh) = (g.info.width as usize, g.info.height as usize);
            prop_assert_eq!(g.data.len(), gw * gh);
            let count = |v: i8| g.data.iter().filter(|&&x| x == v).count();
            let states = memory.occupancy().state_grid();
            let known = |s: CellState| states.data().iter().filter(|&&x| x == s).count();
            prop_assert_eq!(count(0), known(CellState::Free));
            prop_assert_eq!(count(100), known(CellState::Occupied));
            let r = f64::from(g.info.resolution);
            for iy in 0..gh {
                for ix in 0..gw {
                    let p = Point2::new(
                        g.info.origin.position.x + (ix as f64 + 0.5) * r,
                        g.info.origin.position.y + (iy as f64 + 0.5) * r,
                    );
                    let cell = spec.cell_of(p).unwrap();
                    let want = match states.get(cell).unwrap() {
                        CellState::Unknown => -1,
                        CellState::Free => 0,
                        CellState::Occupied => 100,
                    };
                    prop_assert_eq!(g.data[iy * gw + ix], want);
                }
            }
        }
    }

    #[test]
    fn the_value_map_scales_to_100_and_unseen_is_unknown() {
        let spec = GridSpec::new(0.5, [0.0, 0.0], 4, 1).unwrap();
        let mut v = ValueMap::new(spec);
        let stamp = Time::default();
        assert!(value_msg(&v, "odom", &stamp).data.iter().all(|&x| x == -1));
        // Two cells seen with values 0.2 and 0.8, at full confidence.
        let footprint = |cells: &[usize]| ssmg_map::FrameFootprint {
            spec,
            cells: cells
                .iter()
                .map(|&x| (ssmg_map::Cell::new(x, 0), 0.0))
                .collect(),
            hfov_rad: 1.0,
            hits: 0,
        };
        v.fuse(&footprint(&[0, 1]), 0.2).unwrap();
        v.fuse(&footprint(&[1]), 1.4).unwrap();
        // Cut to the two seen cells.
        let g = value_msg(&v, "odom", &stamp);
        assert_eq!((g.info.width, g.info.height), (2, 1));
        assert_eq!(g.data[1], 100);
        assert!(g.data[0] > 0 && g.data[0] < 100, "{:?}", g.data);
        assert!(g.info.origin.position.x.abs() < 1e-12);
        v.fuse(&footprint(&[3]), 0.4).unwrap();
        let g = value_msg(&v, "odom", &stamp);
        assert_eq!((g.info.width, g.info.height), (4, 1));
        assert_eq!(g.data[2], -1);
    }
}
