//! Integration and property tests of `ssmg-graph`: attachment rules on random maps,
//! the two-room wall case, queries, digests, pictures and persistence.
//!
//! Golden files: `SSMG_BLESS=1 cargo test -p ssmg-graph --test graph golden` rewrites
//! `tests/golden/two_room_node.{digest,png}` after an intended change to the pictures.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::os::unix::fs::FileTypeExt as _;

use glam::Vec3;
use nalgebra::{Isometry3, Point2};
use proptest::prelude::*;
use ssmg_graph::{
    AttachMethod, DistanceMetric, FloorMemories, GraphError, Memory, MemoryConfig, NodeRole,
    PictureConfig, SsmgConfig, png_pixel_digest,
};
use ssmg_map::{
    Cell, CellState, FuseOutcome, Grid, GridSpec, ObjectId, ObjectMap, ObjectMapConfig, ObjectView,
    OccupancyGrid,
};
use ssmg_plan::{FloorGraph, FloorLink, FloorPoint};
use ssmg_skeleton::{NodeId, NodeKind};

const RES: f64 = 0.05;

fn memory_from(
    w: usize,
    h: usize,
    config: MemoryConfig,
    free: impl Fn(usize, usize) -> bool,
) -> Memory {
    let spec = GridSpec::new(RES, [0.0, 0.0], w, h).unwrap();
    let mut st = Grid::new(spec, CellState::Occupied);
    for iy in 0..h {
        for ix in 0..w {
            if free(ix, iy) {
                *st.get_mut(Cell::new(ix, iy)).unwrap() = CellState::Free;
            }
        }
    }
    let occ = OccupancyGrid::from_states(&st, config.occupancy.clone()).unwrap();
    Memory::from_maps(occ, ObjectMap::new(config.objects).unwrap(), config).unwrap()
}

/// A 0.2 m cube of points with its lower-left corner at (x, y), seen from `anchor`.
fn add_object(
    m: &mut Memory,
    category: &str,
    (x, y): (f32, f32),
    anchor: (f64, f64),
    caption: &str,
) -> ObjectId {
    let pts: Vec<Vec3> = (0..125)
        .map(|i| {
            Vec3::new(
                x + (i % 5) as f32 * 0.05,
                y + ((i / 5) % 5) as f32 * 0.05,
                0.3 + (i / 25) as f32 * 0.05,
            )
        })
        .collect();
    let view = ObjectView {
        world_from_camera: Isometry3::translation(anchor.0, anchor.1, 1.31),
        caption: caption.into(),
        score: 0.8,
        image_png: None,
    };
    match m.objects_mut().fuse_points(category, &pts, view).unwrap() {
        FuseOutcome::Created(id) | FuseOutcome::Updated(id) => id,
        FuseOutcome::Merged { into, .. } => into,
        other @ FuseOutcome::Skipped(_) => panic!("object not fused: {other:?}"),
    }
}

/// Two rooms: a 5 m x 5 m room on the left, a wall at x = 5 m with a door at the top,
/// and on the right a 0.9 m wide corridor along the wall that bends into a top room.
fn two_rooms(metric: DistanceMetric) -> Memory {
    let config = MemoryConfig {
        graph: SsmgConfig {
            metric,
            ..SsmgConfig::default()
        },
        ..MemoryConfig::default()
    };
    memory_from(160, 100, config, |ix, iy| {
        let inside = (2..158).contains(&ix) && (2..98).contains(&iy);
        let wall = (98..102).contains(&ix) && !(70..90).contains(&iy);
        let block = (120..158).contains(&ix) && iy < 60;
        inside && !wall && !block
    })
}

/// Independent geodesic distances (8-connected, no corner cutting) from one cell.
fn distances_from(free: &Grid<bool>, start: Cell) -> Vec<f64> {
    let spec = free.spec();
    let (w, h) = (spec.width() as i64, spec.height() as i64);
    let ok =
        |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && free.data()[(y * w + x) as usize];
    let mut dist = vec![f64::INFINITY; spec.len()];
    let s = spec.index(start).unwrap();
    dist[s] = 0.0;
    let mut heap = BinaryHeap::from([Reverse((0u64, s))]);
    while let Some(Reverse((b, i))) = heap.pop() {
        let d = f64::from_bits(b);
        if d > dist[i] {
            continue;
        }
        let (x, y) = (i as i64 % w, i as i64 / w);
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                if (dx, dy) == (0, 0) || !ok(x + dx, y + dy) {
                    continue;
                }
                if dx != 0 && dy != 0 && !(ok(x + dx, y) && ok(x, y + dy)) {
                    continue;
                }
                let step = if dx != 0 && dy != 0 {
                    RES * std::f64::consts::SQRT_2
                } else {
                    RES
                };
                let j = ((y + dy) * w + x + dx) as usize;
                if d + step < dist[j] {
                    dist[j] = d + step;
                    heap.push(Reverse(((d + step).to_bits(), j)));
                }
            }
        }
    }
    dist
}

/// Geodesic distance from an object's anchor to every node (min over the node's cells).
fn node_distances(m: &Memory, anchor: Point2<f64>) -> BTreeMap<NodeId, f64> {
    let free = m.free_mask();
    let d = distances_from(free, free.spec().cell_of(anchor).unwrap());
    m.skeleton()
        .unwrap()
        .nodes()
        .map(|n| {
            let best = n
                .cells
                .iter()
                .map(|c| d[free.spec().index(*c).unwrap()])
                .fold(f64::INFINITY, f64::min);
            (n.id, best)
        })
        .collect()
}

#[test]
fn two_room_object_near_the_dividing_wall_attaches_on_its_own_side() {
    for metric in [DistanceMetric::Geodesic, DistanceMetric::Euclidean] {
        let mut m = two_rooms(metric);
        // A cabinet against the wall in the left room, seen from 0.4 m away.
        let id = add_object(&mut m, "cabinet", (4.7, 1.0), (4.5, 1.1), "a grey cabinet");
        m.refresh();
        let a = m.graph().attachment(id).unwrap();
        let node = m.graph().node(a.nearest().unwrap()).unwrap();
        // The right corridor's end is nearer in a straight line: the test only means
        // something if the metrics disagree.
        match metric {
            DistanceMetric::Geodesic => {
                assert_eq!(a.method, AttachMethod::Geodesic);
                assert!(
                    node.position_in_world.x < 5.0,
                    "attached across the wall to {node:?}"
                );
            }
            _ => assert!(
                node.position_in_world.x > 5.0,
                "straight line should cross: {node:?}"
            ),
        }
    }
}

#[test]
fn queries_answer_from_the_attachment() {
    let mut m = two_rooms(DistanceMetric::Geodesic);
    let cab = add_object(&mut m, "cabinet", (4.7, 1.0), (4.5, 1.1), "a grey cabinet");
    let bed = add_object(&mut m, "bed", (2.0, 3.0), (2.5, 2.5), "a made bed");
    let sink = add_object(&mut m, "sink", (5.3, 0.4), (5.5, 0.9), "a white sink");
    m.refresh();
    let g = m.graph();
    for o in [cab, bed, sink] {
        let nodes = m.nodes_containing(o);
        assert!(!nodes.is_empty());
        for n in nodes {
            assert!(g.objects_of(*n).contains(&o));
        }
    }
    assert_eq!(
        m.objects_of_category("sink")
            .map(ssmg_map::ObjectInstance::id)
            .collect::<Vec<_>>(),
        vec![sink]
    );
    assert_eq!(m.objects_of_category("sofa").count(), 0);
    // The geodesic nearest node to a point next to the wall on the left is on the left.
    let near = m.nearest_node(Point2::new(4.6, 1.0)).unwrap();
    assert!(near.position_in_world.x < 5.0);
    let far = g.nearest_node_euclidean(Point2::new(4.6, 1.0)).unwrap();
    assert!(far.position_in_world.x > 5.0);
    // Subgraphs: an endpoint lists its objects; a junction lists linked endpoints.
    for n in g.nodes() {
        let sub = m.subgraph(n.id).unwrap();
        assert_eq!(sub.objects.len(), n.objects.len());
        match n.role() {
            NodeRole::Endpoint => assert!(sub.endpoints.is_empty()),
            NodeRole::Junction => {
                for e in &sub.endpoints {
                    assert!(g.linked_junctions(e.node.id).contains(&n.id));
                    assert_eq!(e.objects.len(), e.node.objects.len());
                }
            }
        }
    }
    assert!(matches!(
        m.subgraph(NodeId(9999)),
        Err(GraphError::UnknownNode(_))
    ));
}

#[test]
fn digests_change_only_for_nodes_whose_objects_changed() {
    let mut m = two_rooms(DistanceMetric::Geodesic);
    add_object(&mut m, "cabinet", (4.7, 1.0), (4.5, 1.1), "a grey cabinet");
    let sink = add_object(&mut m, "sink", (5.3, 0.4), (5.5, 0.9), "a white sink");
    m.refresh();
    let seen = m.graph().digests();
    assert!(m.graph().changed_since(&seen).is_empty());
    // A better view of the sink with a new caption: only the sink's nodes change.
    let pts: Vec<Vec3> = (0..125)
        .map(|i| {
            Vec3::new(
                5.3 + (i % 5) as f32 * 0.05,
                0.4 + ((i / 5) % 5) as f32 * 0.05,
                0.3 + (i / 25) as f32 * 0.05,
            )
        })
        .collect();
    let view = ObjectView {
        world_from_camera: Isometry3::translation(5.5, 0.9, 1.31),
        caption: "a white sink under a mirror".into(),
        score: 0.95,
        image_png: None,
    };
    m.objects_mut().fuse_points("sink", &pts, view).unwrap();
    let changes = m.refresh();
    let changed = m.graph().changed_since(&seen);
    assert_eq!(changed, changes.changed);
    assert!(!changed.is_empty());
    for n in &changed {
        assert!(m.graph().objects_of(*n).contains(&sink));
    }
}

fn golden_memory() -> Memory {
    let mut m = two_rooms(DistanceMetric::Geodesic);
    add_object(&mut m, "cabinet", (4.7, 1.0), (4.5, 1.1), "a grey cabinet");
    add_object(&mut m, "bed", (2.0, 3.0), (2.5, 2.5), "a made bed");
    add_object(&mut m, "towel", (1.0, 0.5), (1.5, 1.0), "a blue towel");
    add_object(&mut m, "sink", (5.3, 0.4), (5.5, 0.9), "a white sink");
    m.refresh();
    m
}

#[test]
fn golden_two_room_node_picture() {
    let m = golden_memory();
    let node = m.nearest_node(Point2::new(2.5, 2.5)).unwrap().id;
    let png = m.node_png(node, &PictureConfig::default()).unwrap();
    let digest = format!("{:016x}\n", png_pixel_digest(&png).unwrap());
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    if std::env::var_os("SSMG_BLESS").is_some() {
        std::fs::write(dir.join("two_room_node.digest"), &digest).unwrap();
        std::fs::write(dir.join("two_room_node.png"), &png).unwrap();
    }
    let want = std::fs::read_to_string(dir.join("two_room_node.digest")).unwrap();
    assert_eq!(
        digest, want,
        "picture changed; look at it, then re-bless (see the file header)"
    );
    // The map picture decodes: an 8 x 5 m map at 40 pixels a metre, not blown up to
    // the 640 pixels allowed, and a smaller limit scales it down; the legend lies in a
    // strip to its right.
    let map = image::load_from_memory(&m.map_png(640).unwrap()).unwrap();
    assert_eq!(map.height(), 200);
    assert!(map.width() > 320 && map.width() < 480, "{}", map.width());
    let small = image::load_from_memory(&m.map_png(160).unwrap()).unwrap();
    assert!(small.width() > 160 && small.height() >= 100);
}

#[test]
fn regression_a_small_map_in_a_large_grid_is_drawn_cropped_with_a_legend() {
    // A 4 x 3 m room seen in the middle of a 50 m grid filled a 4000 px picture's
    // 1,100 x 600 px; its labels covered it.
    let spec = GridSpec::new(RES, [-25.0, -25.0], 1000, 1000).unwrap();
    let mut m = Memory::new(spec, MemoryConfig::default()).unwrap();
    let room = |x: f64, y: f64| (0.0..4.0).contains(&x) && (0.0..3.0).contains(&y);
    for iy in 0..1000 {
        for ix in 0..1000 {
            let c = Cell::new(ix, iy);
            let p = spec.cell_center(c);
            if room(p.x, p.y) {
                let wall = p.x < 0.1 || p.y < 0.1 || p.x > 3.9 || p.y > 2.9;
                let state = if wall {
                    CellState::Occupied
                } else {
                    CellState::Free
                };
                m.occupancy_mut().set_state(c, state).unwrap();
            }
        }
    }
    m.refresh();
    let png = m.map_png(4000).unwrap();
    let img = image::load_from_memory(&png).unwrap().to_rgb8();
    // The room and a 1 m margin at 40 px/m, 6 x 5 m, and the legend beside it.
    assert_eq!(img.height(), 200);
    assert!(img.width() > 240 && img.width() < 400, "{}", img.width());
    // The map's corner is the map (unknown space), the legend's paper is beside it.
    assert_eq!(img.get_pixel(3, 3).0, [96, 96, 96]);
    assert_eq!(
        img.get_pixel(img.width() - 2, img.height() - 2).0,
        [255, 255, 255]
    );
}

#[test]
fn bad_picture_and_graph_parameters_are_typed_errors() {
    let m = golden_memory();
    let node = m.graph().nodes().next().unwrap().id;
    for cfg in [
        PictureConfig {
            size_px: 8,
            ..PictureConfig::default()
        },
        PictureConfig {
            crop_radius_m: f64::NAN,
            ..PictureConfig::default()
        },
        PictureConfig {
            crop_radius_m: -1.0,
            ..PictureConfig::default()
        },
    ] {
        assert!(matches!(
            m.node_png(node, &cfg),
            Err(GraphError::InvalidConfig(_))
        ));
    }
    assert!(matches!(
        m.node_png(NodeId(4242), &PictureConfig::default()),
        Err(GraphError::UnknownNode(_))
    ));
    assert!(m.map_png(1).is_err());
    let bad = MemoryConfig {
        graph: SsmgConfig {
            max_search_m: f64::INFINITY,
            ..SsmgConfig::default()
        },
        ..MemoryConfig::default()
    };
    let spec = GridSpec::new(RES, [0.0, 0.0], 10, 10).unwrap();
    assert!(matches!(
        Memory::new(spec, bad),
        Err(GraphError::InvalidConfig(_))
    ));
}

#[test]
fn an_object_seen_from_outside_the_free_space_falls_back_to_straight_line() {
    let mut m = two_rooms(DistanceMetric::Geodesic);
    // A view pose inside the solid block on the right, far from any free cell.
    let id = add_object(&mut m, "crate", (6.5, 1.0), (7.0, 1.5), "a crate");
    m.refresh();
    let a = m.graph().attachment(id).unwrap();
    assert_eq!(a.method, AttachMethod::Fallback);
    assert_eq!(a.nodes.len(), 1);
}

#[test]
fn save_then_load_resumes_with_the_same_memory() {
    let m = golden_memory();
    let dir = std::env::temp_dir().join(format!("ssmg-graph-save-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("memory.ssmg");
    m.save(&path).unwrap();
    // Saving again over it leaves only the file, no temporary.
    m.save(&path).unwrap();
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    let mut back = Memory::load(&path).unwrap();
    assert_eq!(back.graph(), m.graph());
    assert_eq!(back.objects(), m.objects());
    assert_eq!(back.skeleton(), m.skeleton());
    assert_eq!(
        back.occupancy().log_odds_data(),
        m.occupancy().log_odds_data()
    );
    assert_eq!(back.to_bytes().unwrap(), m.to_bytes().unwrap());
    // Nothing changed, so a refresh after resuming keeps every node and its digest.
    let before = back.graph().digests();
    let changes = back.refresh();
    assert!(changes.is_empty(), "{changes:?}");
    assert_eq!(back.graph().digests(), before);
    // Editing a far corner re-extracts; nodes elsewhere keep their ids.
    back.occupancy_mut()
        .set_state(Cell::new(10, 90), CellState::Occupied)
        .unwrap();
    back.refresh();
    for id in before.keys() {
        assert!(
            back.graph().node(*id).is_some(),
            "node {id} lost after resume"
        );
    }
    assert!(matches!(
        Memory::load(dir.join("missing")),
        Err(GraphError::Io { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn truncating_the_file_at_any_byte_is_an_error() {
    let m = memory_from(40, 30, MemoryConfig::default(), |x, y| {
        (1..39).contains(&x) && (1..29).contains(&y)
    });
    let mut m = m;
    add_object(&mut m, "chair", (0.8, 0.6), (1.0, 0.8), "a chair");
    m.refresh();
    let bytes = m.to_bytes().unwrap();
    Memory::from_bytes(&bytes).unwrap();
    for n in 0..bytes.len() {
        assert!(
            Memory::from_bytes(&bytes[..n]).is_err(),
            "prefix of {n} bytes loaded"
        );
    }
    // Any flipped byte is caught too (header fields or the checksum).
    for i in (0..bytes.len()).step_by(7) {
        let mut b = bytes.clone();
        b[i] ^= 0x5a;
        assert!(Memory::from_bytes(&b).is_err(), "flip at {i} loaded");
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(matches!(
        Memory::from_bytes(&longer),
        Err(GraphError::Corrupt(_))
    ));
}

#[test]
fn other_versions_strangers_and_inconsistent_files_are_told_apart() {
    let m = golden_memory();
    let bytes = m.to_bytes().unwrap();
    let mut v4 = bytes.clone();
    v4[8..12].copy_from_slice(&4u32.to_le_bytes());
    assert!(matches!(
        Memory::from_bytes(&v4),
        Err(GraphError::UnsupportedVersion {
            found: 4,
            supported: 3
        })
    ));
    assert!(matches!(
        FloorMemories::from_bytes(&v4),
        Err(GraphError::UnsupportedVersion { found: 4, .. })
    ));
    // Version 2 is a file of several floors: not one floor's memory.
    let floors = FloorMemories::single(m.clone()).to_bytes().unwrap();
    assert!(matches!(
        Memory::from_bytes(&floors),
        Err(GraphError::SeveralFloors)
    ));
    assert!(matches!(
        Memory::from_bytes(b"P5\n10 10\n255\n"),
        Err(GraphError::NotAMemoryFile)
    ));
    assert!(matches!(
        Memory::from_bytes(b"SSMG"),
        Err(GraphError::Truncated { .. })
    ));
    // A well-formed file (valid checksum) whose graph names an object the object map
    // does not hold: rejected as a whole.
    let json_len = u64::from_le_bytes(bytes[28..36].try_into().unwrap()) as usize;
    let mut doc: serde_json::Value = serde_json::from_slice(&bytes[36..36 + json_len]).unwrap();
    doc["objects"] =
        serde_json::to_value(ObjectMap::new(ObjectMapConfig::default()).unwrap()).unwrap();
    let json = serde_json::to_vec(&doc).unwrap();
    let mut payload = (json.len() as u64).to_le_bytes().to_vec();
    payload.extend_from_slice(&json);
    payload.extend_from_slice(&bytes[36 + json_len..]);
    let forged = memory_file(3, &payload);
    assert!(matches!(
        Memory::from_bytes(&forged),
        Err(GraphError::Corrupt(_))
    ));
}

/// `bytes` (a one-floor memory file) as version 1 wrote it: the skeleton's pixels a
/// list of booleans.
fn as_version_1(bytes: &[u8]) -> Vec<u8> {
    let json_len = u64::from_le_bytes(bytes[28..36].try_into().unwrap()) as usize;
    let mut doc: serde_json::Value = serde_json::from_slice(&bytes[36..36 + json_len]).unwrap();
    let skeleton = &mut doc["skeleton"]["skeleton"];
    let runs: Vec<u64> = serde_json::from_value(skeleton["runs"].clone()).unwrap();
    let mut cells = Vec::new();
    for (k, n) in runs.iter().enumerate() {
        cells.extend(std::iter::repeat_n(k % 2 == 1, *n as usize));
    }
    skeleton.as_object_mut().unwrap().remove("runs");
    skeleton["data"] = serde_json::to_value(cells).unwrap();
    let json = serde_json::to_vec(&doc).unwrap();
    let mut payload = (json.len() as u64).to_le_bytes().to_vec();
    payload.extend_from_slice(&json);
    payload.extend_from_slice(&bytes[36 + json_len..]);
    memory_file(1, &payload)
}

/// A memory file of `version` around `payload`, its header and checksum right.
fn memory_file(version: u32, payload: &[u8]) -> Vec<u8> {
    let mut f = b"SSMG-MEM".to_vec();
    f.extend_from_slice(&version.to_le_bytes());
    f.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    f.extend_from_slice(&fnv1a64(payload).to_le_bytes());
    f.extend_from_slice(payload);
    f
}

#[test]
fn a_memory_keeps_its_frame_across_a_save_and_one_without_writes_what_it_did_before() {
    let mut m = golden_memory();
    assert_eq!(m.frame_id(), None);
    let without = m.to_bytes().unwrap();
    // No frame, no field: the file is what a build before frames wrote.
    assert!(
        !String::from_utf8_lossy(&without).contains("frame_id"),
        "a frame field in a memory without one"
    );
    assert_eq!(Memory::from_bytes(&without).unwrap().frame_id(), None);
    m.set_frame_id("map");
    let back = Memory::from_bytes(&m.to_bytes().unwrap()).unwrap();
    assert_eq!(back.frame_id(), Some("map"));
    assert_eq!(back.to_bytes().unwrap(), m.to_bytes().unwrap());
}

#[test]
fn a_version_1_file_with_its_skeleton_as_booleans_still_loads() {
    let m = golden_memory();
    let bytes = m.to_bytes().unwrap();
    assert_eq!(&bytes[8..12], &3u32.to_le_bytes());
    let old = as_version_1(&bytes);
    assert!(old.len() > bytes.len());
    let back = Memory::from_bytes(&old).unwrap();
    assert_eq!(back.skeleton(), m.skeleton());
    assert_eq!(back.graph(), m.graph());
    // Saved again, it is today's file.
    assert_eq!(back.to_bytes().unwrap(), bytes);
    let single = FloorMemories::from_bytes(&old).unwrap();
    assert_eq!(single.floor(0).unwrap().skeleton(), m.skeleton());
    // A skeleton whose runs miss a cell is refused, not padded.
    let json_len = u64::from_le_bytes(bytes[28..36].try_into().unwrap()) as usize;
    let text = String::from_utf8(bytes[36..36 + json_len].to_vec()).unwrap();
    let at = text.find("\"runs\":[").unwrap() + "\"runs\":[".len();
    let short = format!("{}1{}", &text[..at], &text[at..]);
    assert_ne!(short, text);
    let mut payload = (short.len() as u64).to_le_bytes().to_vec();
    payload.extend_from_slice(short.as_bytes());
    payload.extend_from_slice(&bytes[36 + json_len..]);
    let forged = memory_file(3, &payload);
    assert!(matches!(
        Memory::from_bytes(&forged),
        Err(GraphError::Corrupt(_))
    ));
}

/// A random map: rooms carved out of rock, pillars put back, and objects seen from
/// random free cells.
#[derive(Debug, Clone)]
struct Plan {
    w: usize,
    h: usize,
    rooms: Vec<(usize, usize, usize, usize)>,
    pillars: Vec<(usize, usize, usize, usize)>,
    objects: Vec<(usize, u8, (i8, i8))>,
}

fn plan() -> impl Strategy<Value = Plan> {
    (50usize..110, 50usize..110).prop_flat_map(|(w, h)| {
        let rect = move |min: usize, max: usize| {
            (1..w - 2, 1..h - 2, min..max, min..max)
                .prop_map(move |(x, y, rw, rh)| (x, y, rw.min(w - 1 - x), rh.min(h - 1 - y)))
        };
        (
            Just(w),
            Just(h),
            prop::collection::vec(
                prop_oneof![
                    rect(14, 40),
                    rect(3, 6).prop_map(|(x, y, a, _)| (x, y, a * 8, 12))
                ],
                1..6,
            ),
            prop::collection::vec(rect(2, 6), 0..4),
            prop::collection::vec((any::<usize>(), 0u8..4, (-6i8..6, -6i8..6)), 1..8),
        )
            .prop_map(|(w, h, rooms, pillars, objects)| Plan {
                w,
                h,
                rooms,
                pillars,
                objects,
            })
    })
}

fn build(p: &Plan) -> Memory {
    let inside = |r: &(usize, usize, usize, usize), x: usize, y: usize| {
        (r.0..r.0 + r.2).contains(&x) && (r.1..r.1 + r.3).contains(&y)
    };
    let mut m = memory_from(p.w, p.h, MemoryConfig::default(), |x, y| {
        x > 0
            && y > 0
            && x + 1 < p.w
            && y + 1 < p.h
            && p.rooms.iter().any(|r| inside(r, x, y))
            && !p.pillars.iter().any(|r| inside(r, x, y))
    });
    let free: Vec<usize> = (0..m.free_mask().spec().len())
        .filter(|&i| m.free_mask().data()[i])
        .collect();
    if free.is_empty() {
        return m;
    }
    for &(pick, cat, (dx, dy)) in &p.objects {
        let c = m.free_mask().spec().cell_at(free[pick % free.len()]);
        let anchor = m.free_mask().spec().cell_center(c);
        let at = (
            anchor.x as f32 + f32::from(dx) * 0.1,
            anchor.y as f32 + f32::from(dy) * 0.1,
        );
        add_object(
            &mut m,
            ["chair", "plant", "lamp", "bin"][cat as usize],
            at,
            (anchor.x, anchor.y),
            "x",
        );
    }
    m.refresh();
    m
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn attachment_rules_hold_on_random_maps(p in plan()) {
        let m = build(&p);
        let g = m.graph();
        prop_assume!(g.node_count() > 0);
        let tol = 1e-7;
        let mut dist: BTreeMap<ObjectId, BTreeMap<NodeId, f64>> = BTreeMap::new();
        for o in m.objects().iter() {
            let a = g.attachment(o.id());
            // Every object is attached to at least one node.
            prop_assert!(a.is_some_and(|a| !a.nodes.is_empty()), "object {} unattached", o.id());
            let a = a.unwrap();
            prop_assert_eq!(a.method, AttachMethod::Geodesic);
            let d = node_distances(&m, a.anchor_in_world);
            // Its first node is its nearest (ties allowed).
            let min = d.values().copied().fold(f64::INFINITY, f64::min);
            let first = a.nearest().unwrap();
            prop_assert!((d[&first] - min).abs() < tol, "first {first} at {} but nearest at {min}", d[&first]);
            prop_assert!((a.distances_m[0] - min).abs() < tol);
            dist.insert(o.id(), d);
        }
        // Radius rule: the radius is the farthest attached object's distance, and the
        // node holds exactly the objects within it.
        for n in g.nodes() {
            let attached: Vec<f64> = dist.iter()
                .filter(|(o, _)| g.attachment(**o).unwrap().nearest() == Some(n.id))
                .map(|(_, d)| d[&n.id]).collect();
            let r = attached.iter().copied().fold(0.0, f64::max);
            prop_assert!((n.radius_m - r).abs() < tol, "node {} radius {} vs {}", n.id, n.radius_m, r);
            for (o, d) in &dist {
                let held = n.objects.contains(o);
                if r > 0.0 && d[&n.id] < r - tol { prop_assert!(held, "node {} misses object {o}", n.id); }
                if d[&n.id] > r + tol { prop_assert!(!held, "node {} holds far object {o}", n.id); }
            }
        }
        // Each endpoint links exactly to its junction neighbours on the skeleton.
        let sk = m.skeleton().unwrap();
        for n in g.nodes() {
            let links = g.linked_junctions(n.id);
            if n.kind == NodeKind::Endpoint {
                let want: Vec<NodeId> = sk.neighbours(n.id).into_iter()
                    .filter(|j| sk.node(*j).unwrap().kind == NodeKind::Junction).collect();
                prop_assert_eq!(links, want.as_slice());
            } else {
                prop_assert!(links.is_empty());
            }
        }
    }

    #[test]
    fn save_then_load_is_identity_on_random_memories(p in plan()) {
        let m = build(&p);
        let bytes = m.to_bytes().unwrap();
        let back = Memory::from_bytes(&bytes).unwrap();
        prop_assert_eq!(back.graph(), m.graph());
        prop_assert_eq!(back.objects(), m.objects());
        prop_assert_eq!(back.skeleton(), m.skeleton());
        prop_assert_eq!(back.free_mask(), m.free_mask());
        prop_assert_eq!(back.to_bytes().unwrap(), bytes);
    }
}

#[test]
fn a_memory_without_a_skeleton_attaches_nothing_and_still_saves() {
    let spec = GridSpec::new(RES, [0.0, 0.0], 20, 20).unwrap();
    let mut m = Memory::new(spec, MemoryConfig::default()).unwrap();
    add_object(&mut m, "chair", (0.3, 0.3), (0.5, 0.5), "a chair");
    m.refresh();
    assert_eq!(m.graph().node_count(), 0);
    let id = m.objects().iter().next().unwrap().id();
    assert!(m.graph().attachment(id).is_none());
    assert!(m.nearest_node(Point2::new(0.5, 0.5)).is_none());
    let back = Memory::from_bytes(&m.to_bytes().unwrap()).unwrap();
    assert_eq!(back.objects(), m.objects());
}

/// The snapshot checksum, FNV-1a 64 (offset basis and prime as published by Fowler,
/// Noll and Vo), written out here so that the test forges files independently.
fn fnv1a64(data: &[u8]) -> u64 {
    data.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Three floors: the golden memory, a walled room with a chair, an empty grid.
fn three_floors() -> FloorMemories {
    let mut room = memory_from(40, 30, MemoryConfig::default(), |x, y| {
        (1..39).contains(&x) && (1..29).contains(&y)
    });
    add_object(&mut room, "chair", (0.8, 0.6), (1.0, 0.8), "a chair");
    room.refresh();
    let empty = Memory::new(
        GridSpec::new(0.05, [-1.0, 2.0], 30, 20).unwrap(),
        MemoryConfig::default(),
    )
    .unwrap();
    let at = |floor: usize, x: f64, y: f64| FloorPoint::new(floor, Point2::new(x, y));
    let graph = FloorGraph::new(
        3,
        vec![
            FloorLink {
                a: at(0, 1.0, 1.0),
                b: at(1, 1.0, 1.0),
                cost_m: 5.0,
            },
            FloorLink {
                a: at(1, 1.5, 1.0),
                b: at(2, -0.5, 2.5),
                cost_m: 7.5,
            },
        ],
    )
    .unwrap();
    FloorMemories::new(vec![golden_memory(), room, empty], graph).unwrap()
}

#[test]
fn the_memories_of_several_floors_save_and_load_as_one_file() {
    let b = three_floors();
    let dir = std::env::temp_dir().join(format!("ssmg-graph-floors-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("building.ssmg");
    b.save(&path).unwrap();
    let back = FloorMemories::load(&path).unwrap();
    assert_eq!(back.graph(), b.graph());
    assert_eq!(back.floors().len(), 3);
    for (x, y) in back.floors().iter().zip(b.floors()) {
        assert_eq!(x.to_bytes().unwrap(), y.to_bytes().unwrap());
        assert_eq!(x.graph(), y.graph());
    }
    assert_eq!(back.to_bytes().unwrap(), b.to_bytes().unwrap());
    // A one-floor memory file is a building of one floor.
    let one = dir.join("one.ssmg");
    golden_memory().save(&one).unwrap();
    let single = FloorMemories::load(&one).unwrap();
    assert_eq!(single.floors().len(), 1);
    assert_eq!(single.graph(), &FloorGraph::single());
    assert_eq!(single.floor(0).unwrap().graph(), golden_memory().graph());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_damaged_file_of_several_floors_is_an_error_never_a_partial_building() {
    let bytes = three_floors().to_bytes().unwrap();
    for n in (0..bytes.len()).step_by(11) {
        assert!(
            FloorMemories::from_bytes(&bytes[..n]).is_err(),
            "prefix of {n} bytes loaded"
        );
    }
    for i in (0..bytes.len()).step_by(13) {
        let mut b = bytes.clone();
        b[i] ^= 0x5a;
        assert!(FloorMemories::from_bytes(&b).is_err(), "flip at {i} loaded");
    }
    // Well-formed files (valid checksums) whose index disagrees with the parts, or
    // whose floor graph is invalid, are refused as a whole.
    let json_len = u64::from_le_bytes(bytes[28..36].try_into().unwrap()) as usize;
    let index: serde_json::Value = serde_json::from_slice(&bytes[36..36 + json_len]).unwrap();
    let forge = |doc: &serde_json::Value| {
        let json = serde_json::to_vec(doc).unwrap();
        let mut payload = (json.len() as u64).to_le_bytes().to_vec();
        payload.extend_from_slice(&json);
        payload.extend_from_slice(&bytes[36 + json_len..]);
        memory_file(2, &payload)
    };
    assert!(FloorMemories::from_bytes(&forge(&index)).is_ok());
    let mut wrong_len = index.clone();
    wrong_len["floor_bytes"][1] = serde_json::json!(12);
    let mut fewer = index.clone();
    fewer["floor_bytes"].as_array_mut().unwrap().pop();
    let mut self_link = index.clone();
    self_link["graph"]["links"][0]["b"]["floor"] = serde_json::json!(0);
    let mut missing_floor = index.clone();
    missing_floor["graph"]["links"][1]["b"]["floor"] = serde_json::json!(5);
    for (what, doc) in [
        ("length", wrong_len),
        ("count", fewer),
        ("self link", self_link),
        ("missing floor", missing_floor),
    ] {
        assert!(
            matches!(
                FloorMemories::from_bytes(&forge(&doc)),
                Err(GraphError::Corrupt(_))
            ),
            "{what}"
        );
    }
    // Memories and a graph of different floor counts do not make a building.
    let (floors, _) = three_floors().into_parts();
    assert!(FloorMemories::new(floors, FloorGraph::single()).is_err());
}

#[test]
fn regression_a_memory_saved_with_objects_fused_after_its_last_refresh_loads() {
    // A robot saves between refreshes: the graph's digests lag its object map. The
    // file once loaded as "node digest does not match its content".
    let mut m = golden_memory();
    let first = m.objects().iter().next().unwrap();
    let (category, at) = (first.category().to_owned(), first.centroid_xy());
    add_object(
        &mut m,
        &category,
        (at.x as f32 - 0.1, at.y as f32 - 0.1),
        (at.x, at.y),
        "seen again, closer",
    );
    let back = Memory::from_bytes(&m.to_bytes().unwrap()).unwrap();
    assert_eq!(back.objects(), m.objects());
    // The loaded graph is the one the saver's next refresh builds.
    m.refresh();
    assert_eq!(back.graph(), m.graph());
    assert_eq!(back.graph().digests(), m.graph().digests());
    // Up to date, the file says so and loads the graph as saved.
    assert_eq!(
        Memory::from_bytes(&m.to_bytes().unwrap()).unwrap().graph(),
        m.graph()
    );
}

#[test]
fn regression_a_memory_saved_after_its_grid_grew_loads() {
    // The grid grows as the robot sees beyond it; a save before the next refresh has a
    // skeleton of the smaller grid. The file once loaded as "skeleton grid differs
    // from the occupancy grid".
    let mut m = golden_memory();
    assert!(
        m.occupancy_mut()
            .ensure_contains(Point2::new(12.0, 9.0), 1.0)
            .unwrap()
    );
    let mut back = Memory::from_bytes(&m.to_bytes().unwrap()).unwrap();
    assert_eq!(back.occupancy().spec(), m.occupancy().spec());
    assert_eq!(back.objects(), m.objects());
    back.refresh();
    m.refresh();
    assert_eq!(back.skeleton().unwrap().spec(), back.occupancy().spec());
    assert_eq!(back.graph(), m.graph());
    // A file that says no refresh is due gets no such leniency.
    let bytes = m.to_bytes().unwrap();
    let json_len = u64::from_le_bytes(bytes[28..36].try_into().unwrap()) as usize;
    let mut doc: serde_json::Value = serde_json::from_slice(&bytes[36..36 + json_len]).unwrap();
    doc["skeleton"] = serde_json::to_value(golden_memory().skeleton().unwrap()).unwrap();
    doc["graph"] = serde_json::to_value(golden_memory().graph()).unwrap();
    let json = serde_json::to_vec(&doc).unwrap();
    let mut payload = (json.len() as u64).to_le_bytes().to_vec();
    payload.extend_from_slice(&json);
    payload.extend_from_slice(&bytes[36 + json_len..]);
    assert!(matches!(
        Memory::from_bytes(&memory_file(3, &payload)),
        Err(GraphError::Corrupt(_))
    ));
}

#[test]
fn regression_a_memory_is_saved_over_regular_files_only_and_loaded_from_them_only() {
    // Saving to a device node renamed a regular file over it and said it had worked;
    // loading /dev/zero read until memory ran out, and a FIFO hung.
    let memory = Memory::new(
        GridSpec::new(0.05, [0.0, 0.0], 20, 20).unwrap(),
        MemoryConfig::default(),
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("ssmg-graph-special-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let e = memory.save(&dir).unwrap_err().to_string();
    assert!(
        e.contains("not a regular file") || e.contains("not a file path"),
        "{e}"
    );
    let fifo = dir.join("pipe");
    if std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success())
    {
        let e = memory.save(&fifo).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        assert!(
            std::fs::symlink_metadata(&fifo)
                .unwrap()
                .file_type()
                .is_fifo()
        );
        let e = Memory::load(&fifo).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
    }
    if std::path::Path::new("/dev/zero").exists() {
        let e = Memory::load("/dev/zero").unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
    }
    let file = dir.join("m.memory");
    memory.save(&file).unwrap();
    memory.save(&file).unwrap();
    assert!(Memory::load(&file).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_legend_fits_its_longest_name_and_takes_any_scale() {
    use ssmg_graph::{Legend, LegendEntry, LegendSymbol};
    let short = Legend::new(
        vec![LegendEntry::new("wall", [20, 20, 20], LegendSymbol::Square)],
        2,
        5.0,
    );
    let long = Legend::new(
        vec![
            LegendEntry::new("wall", [20, 20, 20], LegendSymbol::Square),
            LegendEntry::new("subtask 1 9 17 ..", [230, 25, 75], LegendSymbol::Line),
        ],
        2,
        5.0,
    );
    let (sw, sh) = short.size_px();
    let (lw, lh) = long.size_px();
    assert!(lw > sw && lh > sh, "{sw}x{sh} {lw}x{lh}");
    // Drawn whole on a picture of its size: every symbol's colour is there.
    let mut img = image::RgbImage::from_pixel(lw, lh, image::Rgb([255; 3]));
    long.draw(&mut img, (0, 0), 0.05);
    for colour in [[20, 20, 20], [230, 25, 75]] {
        assert!(img.pixels().any(|p| p.0 == colour), "{colour:?}");
    }
    // A scale of no meaning draws no bar, an off-picture corner draws nothing, and
    // nonsense sizes are clamped: none of it panics.
    let mut small = image::RgbImage::new(8, 8);
    Legend::new(Vec::new(), 0, f64::NAN).draw(&mut small, (4, 4), f64::NAN);
    let before = small.clone();
    long.draw(&mut small, (1000, 1000), 0.0);
    assert_eq!(small, before);
    let clamped = Legend::new(Vec::new(), 99, 1e9);
    assert_eq!(
        clamped.size_px(),
        Legend::new(Vec::new(), 4, 16.0).size_px()
    );
}
