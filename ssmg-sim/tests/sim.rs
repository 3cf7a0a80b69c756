//! Integration tests of `ssmg-sim`: worlds from every floorplan source, the camera
//! against a direct ray march, the simulated models, goals and the base.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
// Determinism is asserted bit for bit, so some float comparisons are exact on purpose.
#![allow(clippy::unwrap_used, clippy::float_cmp)]

use std::path::Path;
use std::sync::Arc;

use nalgebra::Point2;
use proptest::prelude::*;
use ssmg_plan::FloorPoint;
use ssmg_policy::{Action, Command, Driver, LinkOutcome, LinkRefusal, Pose2, StageReason};
use ssmg_sim::sim::{
    BaseNoise, Camera, GoalKind, ID_FLOOR, ID_NONE, ID_WALL, ReasonerQuality, SimBase, SimReasoner,
    description_goal, image_goal, make_episode, object_goal,
};
use ssmg_sim::world::{
    Building, BuildingFault, BuildingKind, CONNECTOR_CLEAR_M, ConnectorKind, R2V_DEFAULT_M_PER_PX,
    World, WorldError, generate, generate_building, load_building, load_floorplan, load_r2v,
};
use ssmg_vlm::{
    CandidateContext, CandidateView, FloorContext, Goal, NodeContext, NodeKind, ObjectEntry,
    Reasoner,
};

/// Checks a world's invariants; returns whether its largest navigable component holds
/// at least half of the navigable cells.
fn check_world(w: &World, what: &str) -> bool {
    let nav = w.navigable();
    let n_nav = nav.data().iter().filter(|&&b| b).count();
    assert!(n_nav > 0, "{what}: no navigable cell");
    let main = w.main_component();
    let n_main = main.data().iter().filter(|&&b| b).count();
    assert!(!w.rooms.is_empty(), "{what}: no rooms");
    let area = n_nav as f64 * w.spec().resolution_m().powi(2);
    if area >= 20.0 {
        assert!(
            !w.objects.is_empty(),
            "{what}: {area:.0} m^2 and no objects"
        );
    }
    for o in &w.objects {
        assert!(
            o.min.x < o.max.x && o.min.y < o.max.y && o.min.z < o.max.z,
            "{what}: degenerate box {o:?}"
        );
        if o.on.is_none() {
            for c in ssmg_sim::world::footprint_cells(w.spec(), o.min, o.max) {
                assert!(!w.walls[c], "{what}: {} overlaps a wall", o.phrase());
                assert_eq!(
                    w.object_of[c],
                    o.id,
                    "{what}: {} overlaps another object",
                    o.phrase()
                );
            }
        }
    }
    n_main * 2 >= n_nav
}

#[test]
fn generated_houses_and_offices_have_typed_rooms_and_reachable_objects() {
    for kind in [BuildingKind::House, BuildingKind::Office] {
        for seed in 0..4 {
            let w = generate(kind, seed).unwrap();
            assert!(check_world(&w, &w.source), "{}: free space split", w.source);
            let kinds: std::collections::BTreeSet<_> = w.rooms.iter().map(|r| r.kind).collect();
            assert!(kinds.len() >= 3, "{}: room types {kinds:?}", w.source);
            assert!(
                w.objects.len() >= 8,
                "{}: {} objects",
                w.source,
                w.objects.len()
            );
            let main = w.main_component();
            for o in &w.objects {
                assert!(
                    !ssmg_sim::sim::viewpoints(&w, &main, o.id).is_empty(),
                    "{}: {} has no viewpoint",
                    w.source,
                    o.phrase()
                );
            }
            // The same seed gives the same world.
            let again = generate(kind, seed).unwrap();
            assert_eq!(again.objects, w.objects);
            assert_eq!(again.walls, w.walls);
        }
    }
}

fn every_file(dir: &Path, ext: &[&str]) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| ext.contains(&e))
        })
        .collect();
    v.sort();
    v
}

#[test]
fn every_shipped_floorplan_loads_into_a_furnished_world() {
    let Some(dir) = ssmg_map::testing::floorplans_dir() else {
        return;
    };
    let mut counts = [0usize; 3];
    let mut split = Vec::new();
    for (k, (sub, ext)) in [
        ("houseexpo", &["json"][..]),
        ("r2v_vectors", &["txt"][..]),
        ("ros_maps", &["yaml"][..]),
    ]
    .iter()
    .enumerate()
    {
        for path in every_file(&dir.join(sub), ext) {
            let w = load_floorplan(&path, 7).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            if !check_world(&w, &path.display().to_string()) {
                split.push((k, path.display().to_string()));
            }
            counts[k] += 1;
        }
    }
    assert_eq!(counts, [5, 100, 11]);
    // HouseExpo and ROS maps are connected; a few Raster-to-Vector plans have doors
    // narrower than the robot at the default scale (docs/decisions.md).
    assert!(split.iter().all(|(k, _)| *k == 1), "{split:?}");
    assert!(split.len() <= 3, "{split:?}");
}

#[test]
fn raster_to_vector_fixtures_become_objects_and_the_scale_is_a_parameter() {
    let Some(dir) = ssmg_map::testing::floorplans_dir() else {
        return;
    };
    let path = every_file(&dir.join("r2v_vectors"), &["txt"])
        .into_iter()
        .next()
        .unwrap();
    let w = load_r2v(&path, R2V_DEFAULT_M_PER_PX, 1).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    if text.contains("\ttoilet\t") {
        assert!(
            w.objects.iter().any(|o| o.category == "toilet"),
            "toilet fixture lost"
        );
    }
    let big = load_r2v(&path, 2.0 * R2V_DEFAULT_M_PER_PX, 1).unwrap();
    assert!(big.spec().width() > w.spec().width() * 3 / 2);
    assert!(matches!(
        load_r2v(&path, f64::NAN, 1),
        Err(WorldError::Format { .. })
    ));
}

#[test]
fn bad_floorplan_files_are_typed_errors() {
    let dir = std::env::temp_dir().join(format!("ssmg-bad-plans-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("cut.json", "{\"verts\": [[0.1, 0.1], [5.0"),
        ("tiny.json", "{\"verts\": [[0.1, 0.1], [5.0, 0.1]]}"),
        ("words.txt", "1\t2\tthree\t4\twall\t1\t1\t\n"),
        ("nowall.txt", "1\t2\t3\t4\tbedroom\t1\t1\t\n"),
        ("short.txt", "1\t2\t3\n"),
        ("plan.xyz", "whatever"),
        (
            "map.yaml",
            "image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
        ),
    ];
    for (name, body) in cases {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        let e = load_floorplan(&p, 0)
            .err()
            .unwrap_or_else(|| panic!("{name} loaded"));
        assert!(
            matches!(e, WorldError::Format { .. } | WorldError::NoFreeSpace),
            "{name}: {e}"
        );
    }
    assert!(matches!(
        load_floorplan(&dir.join("absent.json"), 0),
        Err(WorldError::Io { .. })
    ));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The depth a direct ray march finds for one pixel (1 cm steps): walls as cells from
/// floor to ceiling, objects as boxes, the floor and the ceiling.
fn march(w: &World, cam: &Camera, base: [f64; 2], yaw: f64, u: usize, v: usize) -> (f64, u32) {
    let k = &cam.intrinsics;
    let (s, c) = yaw.sin_cos();
    let (xn, yn) = (f64::from(k.normalized_x(u)), f64::from(k.normalized_y(v)));
    let dir = [c + s * xn, s - c * xn, -yn];
    let len = dir[0].hypot(dir[1]);
    let mut t = 0.0;
    while t * len < cam.max_range_m {
        t += 0.002;
        let p = [
            base[0] + dir[0] * t,
            base[1] + dir[1] * t,
            cam.height_m + dir[2] * t,
        ];
        if p[2] <= 0.0 {
            return (t, ID_FLOOR);
        }
        if p[2] >= w.ceiling_m {
            return (t, ID_NONE);
        }
        let xy = Point2::new(p[0], p[1]);
        if w.walls.at_point(xy).is_none_or(|b| *b) {
            return (t, ID_WALL);
        }
        for o in &w.objects {
            let inside = (f64::from(o.min.x)..=f64::from(o.max.x)).contains(&p[0])
                && (f64::from(o.min.y)..=f64::from(o.max.y)).contains(&p[1])
                && (f64::from(o.min.z)..=f64::from(o.max.z)).contains(&p[2]);
            if inside {
                return (t, o.id);
            }
        }
    }
    (f64::INFINITY, ID_NONE)
}

/// Whether the ray of a pixel in column `u` (walls span every row), just past optical depth `depth_m`, is inside a wall cell:
/// what the camera hit there is a wall the march stepped over.
fn grazes_wall(w: &World, cam: &Camera, base: [f64; 2], yaw: f64, u: usize, depth_m: f64) -> bool {
    let k = &cam.intrinsics;
    let (s, c) = yaw.sin_cos();
    let xn = f64::from(k.normalized_x(u));
    // The forward component of the ray's direction is 1: optical depth is its parameter.
    let dir = [c + s * xn, s - c * xn];
    let t = depth_m + 1e-5;
    let p = Point2::new(base[0] + dir[0] * t, base[1] + dir[1] * t);
    w.walls.at_point(p).is_some_and(|b| *b)
}

/// Whether a pixel's ray meets two surfaces within a centimetre (an edge or corner).
fn edge(w: &World, base: [f64; 2], yaw: f64, u: usize, v: usize, cam: &Camera) -> bool {
    let (t, id) = march(w, cam, base, yaw, u, v);
    let near = [
        (u.saturating_sub(1), v),
        (u + 1, v),
        (u, v.saturating_sub(1)),
        (u, v + 1),
    ];
    near.iter().any(|&(a, b)| {
        let (t2, id2) = march(w, cam, base, yaw, a.min(63), b.min(47));
        id2 != id && (t2 - t).abs() < 0.05
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    #[test]
    fn rendered_depth_agrees_with_a_direct_ray_march(pick in any::<usize>(), yaw in -3.2f64..3.2, pixels in prop::collection::vec((0usize..64, 0usize..48), 30)) {
        let w = generate(BuildingKind::House, 5).unwrap();
        let cam = Camera::new(64, 48).unwrap();
        let main = w.main_component();
        let cells: Vec<usize> = (0..main.spec().len()).filter(|&i| main.data()[i]).collect();
        let p = main.spec().cell_center(main.spec().cell_at(cells[pick % cells.len()]));
        let r = cam.render(&w, [p.x, p.y], yaw).unwrap();
        let mut agree = 0;
        for (u, v) in pixels {
            let (t, id) = march(&w, &cam, [p.x, p.y], yaw, u, v);
            let d = f64::from(r.depth.data()[v * 64 + u]);
            let rid = r.ids[v * 64 + u];
            if t.is_infinite() {
                prop_assert!(d.is_infinite() || d * 1.6 > cam.max_range_m * 0.95);
                agree += 1;
                continue;
            }
            // 2 mm march steps: depths agree within a centimetre, and so does what was
            // hit, except where two surfaces meet within that centimetre.
            if (d - t).abs() <= 0.01 && (rid == id || (t - d).abs() > 0.002 || edge(&w, [p.x, p.y], yaw, u, v, &cam)) {
                agree += 1;
            } else if d < t && grazes_wall(&w, &cam, [p.x, p.y], yaw, u, d) {
                // The exact traversal clipped a wall cell's corner between two of the
                // march's steps (found by proptest: a column 0.27 m from a corner).
                agree += 1;
            }
        }
        prop_assert!(agree >= 29, "only {agree} of 30 pixels agree");
    }
}

#[test]
fn a_forward_step_into_a_wall_leaves_the_pose_unchanged() {
    let w = Arc::new(generate(BuildingKind::House, 1).unwrap());
    let main = w.main_component();
    // A main-component cell whose neighbour one step east is blocked for the disc.
    let spec = *main.spec();
    let mut base = None;
    for i in 0..spec.len() {
        let p = spec.cell_center(spec.cell_at(i));
        if main.data()[i] {
            let b = SimBase::new(
                w.clone(),
                Camera::new(32, 24).unwrap(),
                Pose2::new(p.x, p.y, 0.0),
                BaseNoise::default(),
                0,
            );
            if b.collides(Point2::new(p.x + 0.25, p.y)) {
                base = Some(b);
                break;
            }
        }
    }
    let mut base = base.unwrap();
    let before = base.pose();
    base.act(&Command::Discrete(Action::Forward)).unwrap();
    assert_eq!(base.pose(), before);
    assert_eq!(base.refused_moves(), 1);
    base.act(&Command::Discrete(Action::TurnLeft)).unwrap();
    assert!((base.pose().yaw_rad - 30f64.to_radians()).abs() < 1e-12);
    assert!(
        base.act(&Command::Velocity(ssmg_policy::Velocity {
            v_mps: f64::NAN,
            w_radps: 0.0
        }))
        .is_err()
    );
    // The disc never overlaps an obstacle, whatever it is told.
    for k in 0..200 {
        let cmd = if k % 7 == 0 {
            Action::TurnRight
        } else {
            Action::Forward
        };
        base.act(&Command::Discrete(cmd)).unwrap();
        assert!(!base.collides(base.pose().position()));
    }
}

/// A candidate of a class with one view of the given caption.
fn candidate(class: &str, caption: &str) -> CandidateContext {
    CandidateContext {
        object_id: 1,
        class: class.into(),
        views: vec![CandidateView {
            caption: caption.into(),
            image_png: None,
            score: 0.8,
        }],
        nearby: Vec::new(),
    }
}

fn node(objects: &[(&str, &str)]) -> NodeContext {
    NodeContext {
        node_id: 3,
        kind: NodeKind::Endpoint,
        objects: objects
            .iter()
            .enumerate()
            .map(|(i, (c, cap))| ObjectEntry {
                id: i as u64,
                class: (*c).into(),
                captions: vec![(*cap).into()],
            })
            .collect(),
        bev_png: None,
        endpoints: Vec::new(),
    }
}

#[test]
fn the_simulated_reasoner_answers_from_the_prompt_only_and_repeatably() {
    let mut a = SimReasoner::new(9, ReasonerQuality::STRONG);
    let mut b = SimReasoner::new(9, ReasonerQuality::STRONG);
    let goal = Goal::Object {
        category: "stove".into(),
    };
    let kitchen = node(&[
        ("refrigerator", "a white refrigerator"),
        ("sink", "a steel sink"),
    ]);
    let bedroom = node(&[("bed", "a black bed"), ("wardrobe", "a wardrobe")]);
    let k1 = a.node_belief(&goal, &kitchen).unwrap().value;
    assert_eq!(
        k1,
        b.node_belief(&goal, &kitchen).unwrap().value,
        "same prompt, same seed, same answer"
    );
    let bd = a.node_belief(&goal, &bedroom).unwrap().value;
    assert!(k1 > bd + 2.0, "kitchen {k1} vs bedroom {bd}");
    let here = a
        .node_belief(&goal, &node(&[("stove", "a silver stove")]))
        .unwrap()
        .value;
    assert!(here > k1);
    // Descriptions: the attributes decide between instances.
    let desc = Goal::Description {
        text: "the red fabric sofa in the living room".into(),
    };
    let cand = |cap: &str| candidate("sofa", cap);
    let mut oracle = SimReasoner::new(1, ReasonerQuality::ORACLE);
    assert!(
        oracle
            .verify(&desc, &cand("a red fabric sofa in a living room"))
            .unwrap()
            .is_target
    );
    assert!(
        !oracle
            .verify(&desc, &cand("a blue leather sofa in a living room"))
            .unwrap()
            .is_target
    );
    // A weak model is noisier: over many nodes its beliefs spread more.
    let mut weak = SimReasoner::new(2, ReasonerQuality::WEAK);
    let spread = |r: &mut SimReasoner| {
        let v: Vec<f64> = (0..40)
            .map(|i| {
                let mut n = kitchen.clone();
                n.node_id = i;
                r.node_belief(&goal, &n).unwrap().value
            })
            .collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
    };
    let mut strong = SimReasoner::new(2, ReasonerQuality::STRONG);
    assert!(spread(&mut weak) > spread(&mut strong));
}

#[test]
fn goals_of_every_kind_have_viewpoints_near_their_targets() {
    let w = Arc::new(generate(BuildingKind::House, 2).unwrap());
    let main = w.main_component();
    let cam = Camera::new(160, 120).unwrap();
    let o = &w.objects[0];
    let g = object_goal(&w, &main, &o.category);
    assert!(g.targets.contains(&o.id));
    let d = description_goal(&w, &main, o.id).unwrap();
    let Goal::Description { text } = &d.goal.goal else {
        panic!()
    };
    assert!(
        text.contains(&o.color)
            && text.contains(&o.category)
            && text.contains(w.rooms[o.room].kind.name()),
        "{text}"
    );
    let i = image_goal(&w, &main, o.id, &cam).unwrap();
    let Goal::Image { png, caption } = &i.goal.goal else {
        panic!()
    };
    assert!(image::load_from_memory(png).is_ok());
    assert!(caption.as_deref().unwrap().starts_with(&o.phrase()));
    for g in [&g, &d, &i] {
        assert!(!g.viewpoints.is_empty());
        for v in &g.viewpoints {
            assert!(
                g.targets
                    .iter()
                    .any(|t| w.objects[*t as usize].distance_xy(*v)
                        <= ssmg_sim::sim::VIEWPOINT_RADIUS_M + 1e-9)
            );
            assert!(main.at_point(*v) == Some(&true));
        }
    }
    let ep = make_episode(
        w.clone(),
        4,
        6,
        &[GoalKind::Object, GoalKind::Description, GoalKind::Image],
        &cam,
    )
    .unwrap();
    assert_eq!(ep.goals.len(), 6);
    let kinds: std::collections::BTreeSet<_> = ep.goals.iter().map(|g| g.kind).collect();
    assert_eq!(kinds.len(), 3);
    assert!(main.at_point(ep.start.position()) == Some(&true));
}

#[test]
fn the_simulated_reasoner_tells_instances_apart_by_room_and_neighbours() {
    let mut r = SimReasoner::new(1, ReasonerQuality::ORACLE);
    let goal = Goal::Description {
        text: "the red fabric sofa in the living room, next to the coffee table".into(),
    };
    let mut accepts = |goal: &Goal, category: &str, caption: &str| {
        r.verify(goal, &candidate(category, caption))
            .unwrap()
            .is_target
    };
    assert!(accepts(
        &goal,
        "sofa",
        "a red fabric sofa in a living room, near a coffee table"
    ));
    assert!(!accepts(
        &goal,
        "sofa",
        "a red fabric sofa in a bedroom, near a coffee table"
    ));
    assert!(!accepts(
        &goal,
        "sofa",
        "a red fabric sofa in a living room, near a tv"
    ));
    let image = Goal::Image {
        png: Vec::new(),
        caption: Some(
            "a white wooden desk; the picture shows a office with a white desk and a whiteboard"
                .into(),
        ),
    };
    assert!(accepts(
        &image,
        "desk",
        "a white wooden desk in a office, near a whiteboard"
    ));
    assert!(!accepts(
        &image,
        "desk",
        "a white wooden desk in a office, near a printer"
    ));
    // The room and the neighbour a description names may be out of a close view's
    // frame; the objects mapped around the candidate show them.
    let desc = Goal::Description {
        text: "the white ceramic washbasin in the bathroom, next to the toilet".into(),
    };
    let close = candidate("washbasin", "a white ceramic washbasin");
    let around = |class: &str, caption: &str| CandidateContext {
        nearby: vec![ObjectEntry {
            id: 7,
            class: class.into(),
            captions: vec![caption.into()],
        }],
        ..close.clone()
    };
    let verdict = |c: &CandidateContext| {
        SimReasoner::new(1, ReasonerQuality::ORACLE)
            .verify(&desc, c)
            .unwrap()
            .is_target
    };
    assert!(!verdict(&close));
    assert!(verdict(&around(
        "toilet",
        "a white ceramic toilet in a bathroom"
    )));
    // A toilet whose captions put it in another room, or a neighbour that is only
    // mentioned in a caption, does not do.
    assert!(!verdict(&around(
        "toilet",
        "a white ceramic toilet in a kitchen"
    )));
    assert!(!verdict(&around(
        "mirror",
        "a mirror in a bathroom, near a toilet"
    )));
    // The object's own looks come from its own views alone.
    let grey = CandidateContext {
        views: candidate("washbasin", "a grey ceramic washbasin").views,
        ..around("toilet", "a white ceramic toilet in a bathroom")
    };
    assert!(!verdict(&grey));
}

#[test]
fn regression_a_ros_map_larger_than_any_building_is_refused_on_load() {
    // 400 x 400 cells of 1 m, all free: resampled to 5 cm it was 1.9 GB of grids.
    let dir = std::env::temp_dir().join(format!("ssmg-bigmap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut pgm = b"P5\n400 400\n255\n".to_vec();
    pgm.extend(std::iter::repeat_n(254u8, 400 * 400));
    std::fs::write(dir.join("big.pgm"), pgm).unwrap();
    std::fs::write(
        dir.join("big.yaml"),
        "image: big.pgm\nresolution: 1.0\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    let e = load_floorplan(&dir.join("big.yaml"), 0)
        .err()
        .map(|e| e.to_string());
    assert!(
        e.as_deref()
            .is_some_and(|e| e.contains("larger than 200 m")),
        "{e:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Writes a ROS map of `w` x `h` cells of 0.1 m, free inside a one-cell wall, and
/// returns its YAML's path.
fn open_hall_map(name: &str, w: usize, h: usize) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ssmg-hall-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for y in 0..h {
        for x in 0..w {
            let wall = x == 0 || y == 0 || x + 1 == w || y + 1 == h;
            pgm.push(if wall { 0 } else { 254 });
        }
    }
    std::fs::write(dir.join("hall.pgm"), pgm).unwrap();
    std::fs::write(
        dir.join("hall.yaml"),
        "image: hall.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    dir.join("hall.yaml")
}

#[test]
fn regression_an_open_hall_was_one_room_with_one_object() {
    // nav2_warehouse, 1,270 m2 of aisles, was one segment: furnished once, one object.
    // A 40 x 30 m hall is now zones of about 100 m2, each furnished as a room.
    let path = open_hall_map("big", 400, 300);
    let w = load_floorplan(&path, 3).unwrap();
    let spec = *w.spec();
    let cell_m2 = spec.resolution_m().powi(2);
    let mut area = vec![0.0; w.rooms.len()];
    for i in 0..spec.len() {
        if let Some(a) = area.get_mut(usize::from(w.room_of.data()[i])) {
            *a += cell_m2;
        }
    }
    assert!(w.rooms.len() >= 8, "{} rooms", w.rooms.len());
    assert!(area.iter().all(|&a| a > 30.0 && a < 300.0), "{area:?}");
    assert!(
        w.objects.len() >= 2 * w.rooms.len(),
        "{} objects",
        w.objects.len()
    );
    // Zoning draws nothing from the seeded streams: the same map, the same world.
    let again = load_floorplan(&path, 3).unwrap();
    assert_eq!(again.room_of.data(), w.room_of.data());
    assert_eq!(again.objects.len(), w.objects.len());
    // A room under the hall size stays one room.
    let small = load_floorplan(&open_hall_map("small", 100, 100), 3).unwrap();
    assert_eq!(small.rooms.len(), 1);
    for p in [path, open_hall_map("small", 100, 100)] {
        std::fs::remove_dir_all(p.parent().unwrap()).unwrap();
    }
}

/// A reasoner whose server has gone away: every question fails.
struct Gone;

impl Reasoner for Gone {
    fn node_belief(
        &mut self,
        _: &Goal,
        _: &NodeContext,
    ) -> Result<ssmg_vlm::Belief, ssmg_vlm::VlmError> {
        Err(ssmg_vlm::VlmError::Transport("connection refused".into()))
    }
    fn verify(
        &mut self,
        _: &Goal,
        _: &CandidateContext,
    ) -> Result<ssmg_vlm::Verification, ssmg_vlm::VlmError> {
        Err(ssmg_vlm::VlmError::Transport("connection refused".into()))
    }
}

#[test]
fn regression_failed_reasoner_calls_are_counted_apart_from_the_answered_ones() {
    let w = Arc::new(generate(BuildingKind::House, 3).unwrap());
    let sim = ssmg_sim::sim::SimConfig::at(80, 60).unwrap();
    let ep = make_episode(w.clone(), 1, 2, &[GoalKind::Description], &sim.camera).unwrap();
    let config = ssmg_policy::NavigatorConfig {
        step_budget: 200,
        ..ssmg_policy::NavigatorConfig::default()
    };
    let run = |reasoner: Box<dyn Reasoner + Send>| {
        let mut base = SimBase::new(w.clone(), sim.camera, ep.start, BaseNoise::default(), 1);
        let mut nav = ssmg_sim::sim::EpisodeNavigator::new(&w, &base, &sim, reasoner, 1)
            .config(config.clone())
            .build()
            .unwrap();
        let mut observer = ssmg_sim::sim::NoObserver;
        ssmg_sim::sim::run_episode(&ep, &mut nav, &mut base, &sim, &mut observer).unwrap()
    };
    let records = run(Box::new(Gone));
    let calls: u32 = records.iter().map(|r| r.vlm_calls).sum();
    let failed: u32 = records.iter().map(|r| r.vlm_failed).sum();
    assert!(calls > 0, "no question was asked: the test shows nothing");
    assert_eq!(failed, calls, "{records:?}");
    // With a reasoner that answers, none fail.
    let records = run(Box::new(SimReasoner::new(1, ReasonerQuality::STRONG)));
    assert!(records.iter().all(|r| r.vlm_failed == 0), "{records:?}");
}

#[test]
fn regression_the_episode_picture_of_a_large_map_stays_within_4000_pixels() {
    // A 100 m office gave a picture of 8,200 x 9,256 pixels (issue 19).
    let Some(dir) = ssmg_map::testing::floorplans_dir() else {
        return;
    };
    let spec = ssmg_map::GridSpec::new(0.05, [0.0, 0.0], 100, 100).unwrap();
    let memory = ssmg_graph::Memory::new(spec, ssmg_graph::MemoryConfig::default()).unwrap();
    for (name, expect_scaled) in [("nav2_warehouse.yaml", true), ("lse_arena.yaml", false)] {
        let w = load_floorplan(&dir.join("ros_maps").join(name), 7).unwrap();
        let (cw, ch) = (w.spec().width() as u32, w.spec().height() as u32);
        let picture = ssmg_sim::render::episode_png(&w, &memory, &[]);
        let img = &picture.image;
        let long = img.width().max(img.height());
        assert!(
            long <= ssmg_sim::render::EPISODE_PNG_MAX_SIDE,
            "{name}: {long}"
        );
        if expect_scaled {
            assert!(
                cw.max(ch) * 4 > 4000 && long >= 3990,
                "{name}: {cw} x {ch} -> {long}"
            );
        } else {
            assert_eq!(picture.map_px, (cw * 4, ch * 4), "{name}");
        }
        // The legend lies beside the map, on paper of its own.
        let (mw, mh) = picture.map_px;
        assert!(img.width() > mw && img.width() - mw < 400, "{name}");
        assert!(img.height() >= mh, "{name}");
        assert_eq!(img.get_pixel(img.width() - 1, img.height() - 1).0, [255; 3]);
        // Walls are drawn at any scale.
        assert!(img.pixels().any(|p| p.0 == [20, 20, 20]), "{name}");
    }
}

/// A directory with two `HouseExpo` floors (a 10 x 6 m hall and an 8 x 8 m hall) and a
/// building file `body` beside them.
fn building_dir(name: &str, body: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ssmg-building-{name}-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("floors")).unwrap();
    for (file, w, h) in [("ground.json", 10.0, 6.0), ("first.json", 8.0, 8.0)] {
        std::fs::write(
            dir.join("floors").join(file),
            format!(
                "{{\"verts\": [[0, 0], [{w}, 0], [{w}, {h}], [0, {h}]], \"room_category\": {{\"living_room\": [[0, 0, {w}, {h}]]}}}}"
            ),
        )
        .unwrap();
    }
    let path = dir.join(format!("{name}.building.yaml"));
    std::fs::write(&path, body).unwrap();
    path
}

const TWO_FLOORS: &str = "floors:
  - plan: floors/ground.json
    elevation_m: 0.0
  - plan: floors/first.json
    elevation_m: 3.0
connectors:
  - kind: stairs            # or lift
    steps: 20
    a: {floor: 0, x_m: 9.0, y_m: 3.0}
    b: {floor: 1, x_m: 1.0, y_m: 1.0}
";

#[test]
fn a_building_file_loads_its_floors_relative_to_itself_and_keeps_connectors_clear() {
    let path = building_dir("two", TWO_FLOORS);
    let b = load_building(&path, 5).unwrap();
    assert_eq!(b.floors().len(), 2);
    assert_eq!(b.floors()[1].elevation_m, 3.0);
    let c = b.connectors()[0];
    assert_eq!((c.kind, c.steps), (ConnectorKind::Stairs, 20));
    assert_eq!(c.a, FloorPoint::new(0, Point2::new(9.0, 3.0)));
    // Floor 0 is furnished as its plan alone would be, but for what stood by the stairs.
    let alone = load_floorplan(&path.parent().unwrap().join("floors/ground.json"), 5).unwrap();
    let kept = |w: &World| {
        w.objects
            .iter()
            .filter(|o| o.on.is_none())
            .map(|o| (o.category.clone(), o.center_xy()))
            .collect::<Vec<_>>()
    };
    let near = |p: &Point2<f64>| (p - Point2::new(9.0, 3.0)).norm() < 3.0;
    let far_alone: Vec<_> = kept(&alone).into_iter().filter(|(_, p)| !near(p)).collect();
    let far_in_building: Vec<_> = kept(&b.floors()[0].world)
        .into_iter()
        .filter(|(_, p)| !near(p))
        .collect();
    assert_eq!(far_alone, far_in_building);
    for (f, end) in [(0, c.a), (1, c.b)] {
        for o in b.floors()[f]
            .world
            .objects
            .iter()
            .filter(|o| o.on.is_none())
        {
            assert!(
                o.distance_xy(end.point_in_floor) >= CONNECTOR_CLEAR_M,
                "{}",
                o.phrase()
            );
        }
        assert_eq!(
            b.main_component(f).unwrap().at_point(end.point_in_floor),
            Some(&true)
        );
    }
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn bad_building_files_name_the_fault_in_one_line() {
    let floors = "floors:
  - plan: floors/ground.json
    elevation_m: 0.0
  - plan: floors/first.json
    elevation_m: 3.0
";
    let stairs = |a: &str, b: &str, steps: u32| {
        format!(
            "{floors}connectors:\n  - kind: stairs\n    steps: {steps}\n    a: {a}\n    b: {b}\n"
        )
    };
    let ok_a = "{floor: 0, x_m: 9.0, y_m: 3.0}";
    let ok_b = "{floor: 1, x_m: 1.0, y_m: 1.0}";
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "nofloor",
            stairs(ok_a, "{floor: 2, x_m: 1.0, y_m: 1.0}", 20),
            "floor 2, and there are 2 floors",
        ),
        (
            "same",
            stairs(ok_a, "{floor: 0, x_m: 1.0, y_m: 1.0}", 20),
            "to itself",
        ),
        (
            "wall",
            stairs("{floor: 0, x_m: 10.2, y_m: 3.0}", ok_b, 20),
            "end a at (10.20, 3.00) m on floor 0 is outside the free space",
        ),
        (
            "outside",
            stairs(ok_a, "{floor: 1, x_m: -40.0, y_m: 1.0}", 20),
            "end b",
        ),
        ("zero", stairs(ok_a, ok_b, 0), "takes 0 steps"),
        (
            "apart",
            floors.to_owned(),
            "no connectors lead from floor 0 to floor 1",
        ),
        ("empty", "floors: []\n".to_owned(), "no floors"),
        (
            "nested",
            "floors:\n  - plan: other.building.yaml\n    elevation_m: 0.0\n".to_owned(),
            "is a building file",
        ),
        (
            "unknown",
            format!("{floors}lifts: []\n"),
            "bad building file",
        ),
        (
            "kind",
            stairs(ok_a, ok_b, 20).replace("stairs", "escalator"),
            "bad building file",
        ),
        (
            "cut",
            TWO_FLOORS[..TWO_FLOORS.len() - 30].to_owned(),
            "bad building file",
        ),
        (
            "nan",
            floors.replace("3.0", ".nan"),
            "elevation_m is not a finite number",
        ),
        (
            "missing",
            "floors:\n  - plan: floors/none.json\n    elevation_m: 0.0\n".to_owned(),
            "none.json",
        ),
    ];
    for (name, body, expected) in cases {
        let path = building_dir(name, &body);
        let e = load_building(&path, 0)
            .err()
            .unwrap_or_else(|| panic!("{name} loaded"));
        let text = e.to_string();
        assert!(text.contains(expected), "{name}: {text}");
        assert_eq!(text.lines().count(), 1, "{name}: {text}");
        if let WorldError::Building { fault, .. } = &e {
            assert!(
                !matches!(fault, BuildingFault::NoFloors) || name == "empty",
                "{name}"
            );
        }
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}

#[test]
fn generated_buildings_join_every_floor_by_stairs_in_their_corridors() {
    let mut lifts = 0;
    let mut counts = [0usize; 4];
    for seed in 0..8 {
        let b = generate_building(seed).unwrap();
        let n = b.floors().len();
        counts[n] += 1;
        assert!(b.floor_graph().is_connected(), "seed {seed}");
        let stairs = b
            .connectors()
            .iter()
            .filter(|c| c.kind == ConnectorKind::Stairs)
            .count();
        assert_eq!(stairs, n - 1, "seed {seed}");
        lifts += usize::from(b.connectors().iter().any(|c| c.kind == ConnectorKind::Lift));
        for c in b.connectors() {
            for end in [c.a, c.b] {
                let w = &b.floors()[end.floor].world;
                assert_eq!(
                    w.room_at(end.point_in_floor).map(|r| r.kind),
                    Some(ssmg_sim::world::RoomType::Corridor),
                    "seed {seed}"
                );
            }
        }
        for (f, floor) in b.floors().iter().enumerate() {
            assert_eq!(floor.elevation_m, 3.0 * f as f64);
            assert!(check_world(&floor.world, &b.source) || f > 0);
        }
        // The same seed, the same building.
        let again = generate_building(seed).unwrap();
        assert_eq!(again.connectors(), b.connectors());
        assert_eq!(
            again.floors()[n - 1].world.objects.len(),
            b.floors()[n - 1].world.objects.len()
        );
    }
    assert!(counts[2] > 0 && counts[3] > 0, "{counts:?}");
    assert!(lifts > 0 && lifts < 8, "{lifts}");
}

#[test]
fn the_ground_truth_geodesic_goes_through_the_cheapest_connector() {
    let path = building_dir(
        "geo",
        &format!(
            "{TWO_FLOORS}  - kind: lift\n    steps: 100\n    a: {{floor: 0, x_m: 1.0, y_m: 3.0}}\n    b: {{floor: 1, x_m: 7.0, y_m: 7.0}}\n"
        ),
    );
    let b = load_building(&path, 1).unwrap();
    let main0 = b.main_component(0).unwrap();
    let here = FloorPoint::new(0, Point2::new(2.0, 3.0));
    // On one floor, the building's geodesic is the floor's.
    let same = b.geodesic_to_nearest(here, &[FloorPoint::new(0, Point2::new(8.0, 3.0))]);
    let floor_only =
        ssmg_sim::sim::geodesic_to_nearest(main0, here.point_in_floor, &[Point2::new(8.0, 3.0)]);
    assert!((same - floor_only).abs() < 1e-9, "{same} {floor_only}");
    // To floor 1: along floor 0 to the stairs (7 m), 20 steps of 0.25 m, then 1 m and
    // a bit on floor 1; the lift beside the start would cost 25 m alone.
    let up = FloorPoint::new(1, Point2::new(1.0, 2.0));
    let d = b.geodesic_to_nearest(here, &[up]);
    let stairs = b.connectors()[0];
    let expected =
        ssmg_sim::sim::geodesic_to_nearest(main0, here.point_in_floor, &[stairs.a.point_in_floor])
            + stairs.cost_m()
            + ssmg_sim::sim::geodesic_to_nearest(
                b.main_component(1).unwrap(),
                stairs.b.point_in_floor,
                &[up.point_in_floor],
            );
    // The one-floor geodesic also counts the step from the stairs' end to its cell's
    // centre; the building's leg starts at the cell: they differ by that much at most.
    let half_diagonal = 0.05 * std::f64::consts::FRAC_1_SQRT_2;
    assert!(
        d <= expected && d >= expected - half_diagonal - 1e-6,
        "{d} {expected}"
    );
    assert!(d >= b.floor_graph().straight_line_bound(here, up).unwrap() - 1e-9);
    // The nearest of several targets; none reachable is infinite.
    assert_eq!(
        b.geodesic_to_nearest(here, &[up, FloorPoint::new(0, Point2::new(8.0, 3.0))]),
        same
    );
    assert!(
        b.geodesic_to_nearest(here, &[FloorPoint::new(1, Point2::new(-5.0, 0.0))])
            .is_infinite()
    );
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn one_world_is_a_building_of_one_floor() {
    let w = generate(BuildingKind::House, 2).unwrap();
    let objects = w.objects.len();
    let b = Building::single(w);
    assert_eq!(b.floors().len(), 1);
    assert!(b.connectors().is_empty());
    assert_eq!(b.floors()[0].world.objects.len(), objects);
    assert!(b.floor_graph().is_connected());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn buildings_keep_connectors_free_and_their_geodesics_above_straight_lines(
        ends in proptest::collection::vec((-1.0f64..11.0, -1.0f64..9.0, -1.0f64..11.0, -1.0f64..9.0, 1u32..60), 1..3),
        from in (0.0f64..10.0, 0.0f64..6.0),
        to in (0.0f64..8.0, 0.0f64..8.0),
    ) {
        let path = building_dir("prop", TWO_FLOORS);
        let dir = path.parent().unwrap();
        let floors = || {
            ["ground.json", "first.json"].iter().enumerate().map(|(i, f)| ssmg_sim::world::Floor {
                world: load_floorplan(&dir.join("floors").join(f), 3).unwrap(),
                elevation_m: 3.0 * i as f64,
            }).collect::<Vec<_>>()
        };
        let connectors: Vec<ssmg_sim::world::Connector> = ends.iter().map(|&(ax, ay, bx, by, steps)| ssmg_sim::world::Connector {
            kind: ConnectorKind::Stairs,
            steps,
            a: FloorPoint::new(0, Point2::new(ax, ay)),
            b: FloorPoint::new(1, Point2::new(bx, by)),
        }).collect();
        match Building::new("prop".into(), floors(), connectors.clone()) {
            Err(WorldError::Building { fault: BuildingFault::OutsideFreeSpace { .. }, .. }) => {
                // Refused only if an end really is off its floor's reachable space
                // (clearing furniture only adds to it).
                let fl = floors();
                let mains: Vec<_> = fl.iter().map(|f| f.world.main_component()).collect();
                prop_assert!(connectors.iter().any(|c| [c.a, c.b]
                    .iter()
                    .any(|e| mains[e.floor].at_point(e.point_in_floor) != Some(&true))));
            }
            Err(e) => prop_assert!(false, "{e}"),
            Ok(b) => {
                for c in b.connectors() {
                    for end in [c.a, c.b] {
                        prop_assert_eq!(b.main_component(end.floor).unwrap().at_point(end.point_in_floor), Some(&true));
                        for o in b.floors()[end.floor].world.objects.iter().filter(|o| o.on.is_none()) {
                            prop_assert!(o.distance_xy(end.point_in_floor) >= CONNECTOR_CLEAR_M);
                        }
                    }
                }
                let (a, z) = (FloorPoint::new(0, Point2::new(from.0, from.1)), FloorPoint::new(1, Point2::new(to.0, to.1)));
                let d = b.geodesic_to_nearest(a, &[z]);
                if d.is_finite() {
                    // The start's snap to its cell may shorten the way by half a cell.
                    prop_assert!(d >= b.floor_graph().straight_line_bound(a, z).unwrap() - 0.04);
                }
            }
        }
        std::fs::remove_dir_all(dir).ok();
    }
}

/// Floors ground, first, ground again, joined 0-1 and 1-2 by stairs.
const THREE_FLOORS: &str = "floors:
  - plan: floors/ground.json
    elevation_m: 0.0
  - plan: floors/first.json
    elevation_m: 3.0
  - plan: floors/ground.json
    elevation_m: 6.0
connectors:
  - kind: stairs
    steps: 20
    a: {floor: 0, x_m: 9.0, y_m: 3.0}
    b: {floor: 1, x_m: 1.0, y_m: 1.0}
  - kind: lift
    steps: 12
    a: {floor: 1, x_m: 7.0, y_m: 7.0}
    b: {floor: 2, x_m: 5.0, y_m: 3.0}
";

#[test]
fn merged_floors_keep_each_floors_walls_rooms_and_objects_at_their_offsets() {
    let path = building_dir("merge", THREE_FLOORS);
    let b = load_building(&path, 4).unwrap();
    let m = b.merged().unwrap();
    let total: usize = b.floors().iter().map(|f| f.world.objects.len()).sum();
    assert_eq!(m.world.objects.len(), total);
    for (f, floor) in b.floors().iter().enumerate() {
        let w = &floor.world;
        for (k, o) in w.objects.iter().enumerate() {
            let id = m.first_object[f] + k;
            let mo = &m.world.objects[id];
            assert_eq!(m.floor_of_object(id as u32), Some(f));
            assert_eq!(
                (mo.category.as_str(), mo.color.as_str()),
                (o.category.as_str(), o.color.as_str())
            );
            let shifted = o.center_xy() + m.offsets[f];
            assert!((mo.center_xy() - shifted).norm() < 1e-4);
            assert_eq!(
                mo.on.map(|p| p as usize),
                o.on.map(|p| p as usize + m.first_object[f])
            );
        }
        // Every cell of the floor is the same cell of the merged world.
        for i in (0..w.spec().len()).step_by(37) {
            let p = w.spec().cell_center(w.spec().cell_at(i));
            let q = m.to_merged(FloorPoint::new(f, p)).unwrap();
            assert_eq!(
                m.world.walls.at_point(q),
                Some(&w.walls.data()[i]),
                "floor {f} cell {i}"
            );
            assert_eq!(
                m.world.room_at(q).map(|r| r.kind),
                w.room_at(p).map(|r| r.kind)
            );
            // Back to the floor, and the floor's reachable space is the merged one's.
            let back = m.to_floor(q).unwrap();
            assert_eq!(back.floor, f);
            assert!((back.point_in_floor - p).norm() < 1e-9);
            assert_eq!(
                m.main.at_point(q),
                b.main_component(f).unwrap().at_point(p),
                "floor {f} cell {i}"
            );
        }
    }
    // The wall between floors is on none.
    let o = b.floors()[1].world.spec().origin_xy();
    let west_edge = FloorPoint::new(1, Point2::new(o[0], o[1] + 1.0));
    let gap = m.to_merged(west_edge).unwrap() - nalgebra::Vector2::new(0.3, 0.0);
    assert_eq!(m.to_floor(gap), None);
    assert_eq!(m.floor_of_object(total as u32), None);
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn a_simulated_base_takes_a_link_from_its_end_and_sees_only_its_new_floor() {
    let path = building_dir("base", THREE_FLOORS);
    let b = load_building(&path, 4).unwrap();
    let m = b.merged().unwrap();
    let cam = Camera::new(160, 120).unwrap();
    let start = Pose2::new(2.0, 3.0, 0.0);
    let mut base = SimBase::in_building(&b, &m, cam, 0, start, BaseNoise::default(), 1).unwrap();
    let links = base.floor_links();
    assert_eq!(links.len(), 2);
    assert_eq!((links[0].steps, links[0].link.cost_m), (20, 5.0));
    let obs = base.observe().unwrap();
    assert_eq!(obs.floor, 0);
    assert!((obs.base_in_world.position() - start.position()).norm() < 1e-12);
    // Far from the stairs, on the wrong floor for the lift, a link that is not there.
    assert_eq!(
        base.take_link(0).unwrap(),
        LinkOutcome::Refused(LinkRefusal::TooFar)
    );
    assert_eq!(
        base.take_link(1).unwrap(),
        LinkOutcome::Refused(LinkRefusal::NotOnThisFloor)
    );
    assert_eq!(
        base.take_link(9).unwrap(),
        LinkOutcome::Refused(LinkRefusal::NoSuchLink)
    );
    assert_eq!(base.floor(), 0);
    // Walk east to the stairs (7 m), then take them.
    for _ in 0..28 {
        base.act(&Command::Discrete(Action::Forward)).unwrap();
    }
    let at = base.pose_in_floor();
    assert!(
        (at.position() - Point2::new(9.0, 3.0)).norm() <= 0.25,
        "{at:?}"
    );
    let walked = base.travelled_m();
    assert_eq!(
        base.take_link(0).unwrap(),
        LinkOutcome::Taken {
            floor: 1,
            steps: 20
        }
    );
    assert_eq!(base.floor(), 1);
    assert_eq!(base.link_steps(), 20);
    assert!((base.travelled_m() - walked - 5.0).abs() < 1e-12);
    let obs = base.observe().unwrap();
    assert_eq!(obs.floor, 1);
    assert!((obs.base_in_world.position() - Point2::new(1.0, 1.0)).norm() < 1e-12);
    assert!((obs.base_in_world.yaw_rad - at.yaw_rad).abs() < 1e-12);
    // Turning round on floor 1, the camera sees floor 1's objects and no other's.
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..12 {
        base.observe().unwrap();
        let r = base.tap().latest().unwrap();
        seen.extend(r.ids.iter().copied().filter(|&id| id < ID_FLOOR));
        base.act(&Command::Discrete(Action::TurnLeft)).unwrap();
    }
    assert!(!seen.is_empty());
    for id in seen {
        assert_eq!(m.floor_of_object(id), Some(1), "object {id}");
    }
    // Back down the same stairs from where it arrived.
    assert_eq!(
        base.take_link(0).unwrap(),
        LinkOutcome::Taken {
            floor: 0,
            steps: 20
        }
    );
    assert!((base.pose_in_floor().position() - Point2::new(9.0, 3.0)).norm() < 1e-12);
    std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
}

#[test]
fn a_base_of_one_floor_knows_no_links_and_refuses_to_take_one() {
    let w = Arc::new(generate(BuildingKind::House, 1).unwrap());
    let main = w.main_component();
    let i = main.data().iter().position(|&b| b).unwrap();
    let p = main.spec().cell_center(main.spec().cell_at(i));
    let start = Pose2::new(p.x, p.y, 0.0);
    let mut base = SimBase::new(
        w,
        Camera::new(64, 48).unwrap(),
        start,
        BaseNoise::default(),
        1,
    );
    assert!(base.floor_links().is_empty());
    assert_eq!(
        base.take_link(0).unwrap(),
        LinkOutcome::Refused(LinkRefusal::NoLinks)
    );
    assert_eq!(base.observe().unwrap().floor, 0);
    assert_eq!(base.floor(), 0);
}

/// The reasons of a subtask's stage changes, in order.
fn stage_reasons(events: &[ssmg_policy::NavEvent]) -> Vec<&StageReason> {
    events
        .iter()
        .filter_map(|e| match e {
            ssmg_policy::NavEvent::Stage { reason, .. } => Some(reason),
            _ => None,
        })
        .collect()
}

/// Runs a navigator on a base in a building until the subtask ends, taking links
/// when asked; the events of the whole subtask.
fn run_in_building(
    nav: &mut ssmg_policy::Navigator,
    base: &mut SimBase,
    goal: ssmg_policy::NavGoal,
) -> (ssmg_policy::SubtaskEnd, Vec<ssmg_policy::NavEvent>) {
    nav.next_goal(goal).unwrap();
    let mut events = Vec::new();
    loop {
        let obs = base.observe().unwrap();
        let out = nav.step(&obs).unwrap();
        match out.link {
            Some(link) => {
                base.take_link(link).unwrap();
            }
            None => base.act(&out.command).unwrap(),
        }
        events.extend(nav.take_events());
        if let Some(end) = out.end {
            return (end, events);
        }
    }
}

/// A two-floor building whose floor 1 has a category floor 0 lacks, and that category.
fn building_with_a_category_upstairs() -> (Building, String) {
    let path = building_dir("upstairs", TWO_FLOORS);
    for seed in 0..40 {
        let b = load_building(&path, seed).unwrap();
        let on = |f: usize| -> std::collections::BTreeSet<String> {
            b.floors()[f]
                .world
                .objects
                .iter()
                .map(|o| o.category.clone())
                .collect()
        };
        if let Some(c) = on(1).difference(&on(0)).next().cloned() {
            std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
            return (b, c);
        }
    }
    panic!("no seed furnishes floor 1 with a category floor 0 lacks");
}

/// A detector that neither misses nor confuses: the floor tests are of floors, not of
/// perception (a confused detection downstairs would end the subtask there).
fn perfect_perception() -> ssmg_sim::sim::SimConfig {
    let mut sim = ssmg_sim::sim::SimConfig::at(80, 60).unwrap();
    sim.miss_rate = 0.0;
    sim.confusion_rate = 0.0;
    sim
}

/// A base on floor 0 of `b` at (2, 3).
fn base_downstairs(
    b: &Building,
    m: &ssmg_sim::world::MergedFloors,
    sim: &ssmg_sim::sim::SimConfig,
) -> SimBase {
    SimBase::in_building(
        b,
        m,
        sim.camera,
        0,
        Pose2::new(2.0, 3.0, 0.0),
        BaseNoise::default(),
        1,
    )
    .unwrap()
}

#[test]
fn a_target_on_another_floor_is_reached_through_the_planned_link() {
    let (b, category) = building_with_a_category_upstairs();
    let m = b.merged().unwrap();
    let sim = perfect_perception();
    for order in [
        ssmg_policy::FloorOrder::FloorGraph,
        ssmg_policy::FloorOrder::ByIndex,
    ] {
        let mut base = base_downstairs(&b, &m, &sim);
        // Without the floor question: floors are searched out one by one.
        let config = ssmg_policy::NavigatorConfig {
            step_budget: 1500,
            floor_order: order,
            floor_question_steps: None,
            ..ssmg_policy::NavigatorConfig::default()
        };
        let reasoner = Box::new(SimReasoner::new(1, ReasonerQuality::STRONG));
        let mut nav = ssmg_sim::sim::EpisodeNavigator::new(&m.world, &base, &sim, reasoner, 1)
            .config(config)
            .build()
            .unwrap();
        nav.set_floor_links(base.floor_links()).unwrap();
        let (end, events) =
            run_in_building(&mut nav, &mut base, ssmg_policy::NavGoal::object(&category));
        let reasons = stage_reasons(&events);
        // Floor 0 explored (and, floor by floor, revisited) first, then up the
        // stairs, then found there.
        let left = match order {
            ssmg_policy::FloorOrder::ByIndex => StageReason::FloorSearched { floor: 0, next: 1 },
            ssmg_policy::FloorOrder::FloorGraph => StageReason::FloorExplored { floor: 0, next: 1 },
        };
        assert!(reasons.contains(&&left), "{order}: {reasons:?}");
        assert!(
            reasons.contains(&&StageReason::FloorChanged { from: 0, to: 1 }),
            "{order}: {reasons:?}"
        );
        assert_eq!(base.floor(), 1, "{order}");
        assert_eq!(nav.floor(), 1, "{order}");
        assert_eq!(base.link_steps(), 20, "{order}");
        assert_eq!(
            end,
            ssmg_policy::SubtaskEnd::Stopped,
            "{order}: {reasons:?}"
        );
        let here = base.pose_in_floor().position();
        let nearest = b.floors()[1]
            .world
            .objects
            .iter()
            .filter(|o| o.category == category)
            .map(|o| o.distance_xy(here))
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 1.5,
            "{order}: stopped {nearest:.2} m from the nearest {category}"
        );
        // The floor's memory went on a shelf and came back with the robot's snapshot.
        let floors = nav.floor_memories().unwrap();
        assert_eq!(floors.floors().len(), 2);
        assert!(
            floors.floor(0).unwrap().objects().iter().count() > 0,
            "{order}"
        );
    }
}

/// A two-floor building where one instance of a category on floor 1 differs in colour
/// or material from every instance of it on floor 0, which has some: the building and
/// that instance's description goal.
fn building_with_a_described_instance_upstairs() -> (Building, ssmg_policy::NavGoal, u32) {
    let path = building_dir("described", TWO_FLOORS);
    for seed in 0..60 {
        let b = load_building(&path, seed).unwrap();
        let (down, up) = (&b.floors()[0].world, &b.floors()[1].world);
        let main = up.main_component();
        let found = up.objects.iter().find_map(|o| {
            let same: Vec<_> = down
                .objects
                .iter()
                .filter(|d| d.category == o.category)
                .collect();
            let unlike = !same.is_empty()
                && same
                    .iter()
                    .all(|d| d.color != o.color && d.material != o.material);
            let goal = description_goal(up, &main, o.id).filter(|g| !g.viewpoints.is_empty());
            unlike.then_some(goal).flatten().map(|g| (g.goal, o.id))
        });
        if let Some((goal, id)) = found {
            std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
            return (b, goal, id);
        }
    }
    panic!("no seed furnishes such an instance");
}

#[test]
fn regression_a_candidate_judged_on_the_floor_below_no_longer_calls_the_robot_back_to_it() {
    // The robot explored floor 0, judged its instances of the category not the one
    // described, and went up. Upstairs, before it had seen an instance there, memory
    // held one below, so it went down to it again, judged it afresh, and came back up:
    // back and forth until the budget ran out.
    let (b, goal, target) = building_with_a_described_instance_upstairs();
    let m = b.merged().unwrap();
    let sim = perfect_perception();
    let mut base = base_downstairs(&b, &m, &sim);
    let config = ssmg_policy::NavigatorConfig {
        step_budget: 1500,
        floor_question_steps: None,
        ..ssmg_policy::NavigatorConfig::default()
    };
    let reasoner = Box::new(SimReasoner::new(1, ReasonerQuality::ORACLE));
    let mut nav = ssmg_sim::sim::EpisodeNavigator::new(&m.world, &base, &sim, reasoner, 1)
        .config(config)
        .build()
        .unwrap();
    nav.set_floor_links(base.floor_links()).unwrap();
    let (end, events) = run_in_building(&mut nav, &mut base, goal);
    let reasons = stage_reasons(&events);
    let changes = reasons
        .iter()
        .filter(|r| matches!(r, StageReason::FloorChanged { .. }))
        .count();
    assert!(
        !reasons.contains(&&StageReason::MatchOnFloor { floor: 0 }),
        "{reasons:?}"
    );
    assert_eq!(changes, 1, "{reasons:?}");
    assert_eq!(end, ssmg_policy::SubtaskEnd::Stopped, "{reasons:?}");
    let here = base.pose_in_floor().position();
    let d = b.floors()[1].world.objects[target as usize].distance_xy(here);
    assert!(d < 1.5, "stopped {d:.2} m from the target");
}

/// A simulated reasoner whose floor answers are given: `floor_beliefs[f]` for floor
/// `f` (`None`: no answer, as a reasoner without the floor question).
struct FloorScripted {
    inner: SimReasoner,
    floor_beliefs: Option<Vec<f64>>,
    floor_questions: Arc<std::sync::atomic::AtomicU32>,
}

impl Reasoner for FloorScripted {
    fn node_belief(
        &mut self,
        goal: &Goal,
        node: &NodeContext,
    ) -> Result<ssmg_vlm::Belief, ssmg_vlm::VlmError> {
        self.inner.node_belief(goal, node)
    }
    fn verify(
        &mut self,
        goal: &Goal,
        candidate: &CandidateContext,
    ) -> Result<ssmg_vlm::Verification, ssmg_vlm::VlmError> {
        self.inner.verify(goal, candidate)
    }
    fn floor_beliefs(
        &mut self,
        _goal: &Goal,
        floors: &[FloorContext],
    ) -> Result<Vec<ssmg_vlm::Belief>, ssmg_vlm::VlmError> {
        self.floor_questions
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let given = self
            .floor_beliefs
            .as_ref()
            .ok_or(ssmg_vlm::VlmError::NoModel)?;
        Ok(floors
            .iter()
            .map(|f| ssmg_vlm::Belief {
                value: given[f.floor as usize],
                reason: String::new(),
                object_ids: Vec::new(),
                source: ssmg_vlm::Source::Model,
                clamped: false,
            })
            .collect())
    }
}

#[test]
fn the_floor_question_sends_the_robot_upstairs_before_its_floor_is_searched_out() {
    let (b, category) = building_with_a_category_upstairs();
    let m = b.merged().unwrap();
    let sim = perfect_perception();
    let run = |floor_beliefs: Option<Vec<f64>>| {
        let mut base = base_downstairs(&b, &m, &sim);
        let config = ssmg_policy::NavigatorConfig {
            step_budget: 1500,
            floor_question_steps: Some(40),
            ..ssmg_policy::NavigatorConfig::default()
        };
        let asked = Arc::new(std::sync::atomic::AtomicU32::new(0));
        let reasoner = Box::new(FloorScripted {
            inner: SimReasoner::new(1, ReasonerQuality::STRONG),
            floor_beliefs,
            floor_questions: asked.clone(),
        });
        let mut nav = ssmg_sim::sim::EpisodeNavigator::new(&m.world, &base, &sim, reasoner, 1)
            .config(config)
            .build()
            .unwrap();
        nav.set_floor_links(base.floor_links()).unwrap();
        let (end, events) =
            run_in_building(&mut nav, &mut base, ssmg_policy::NavGoal::object(&category));
        let reasons: Vec<StageReason> = events
            .iter()
            .filter_map(|e| match e {
                ssmg_policy::NavEvent::Stage { reason, .. } => Some(reason.clone()),
                _ => None,
            })
            .collect();
        let asked = asked.load(std::sync::atomic::Ordering::Relaxed);
        (
            end,
            reasons,
            nav.steps(),
            nav.questions(),
            asked,
            base.floor(),
        )
    };
    // Floor 1 far likelier: the robot leaves floor 0 at the first floor question.
    let (end, reasons, steps, questions, asked, floor) = run(Some(vec![1.0, 9.0]));
    assert_eq!(end, ssmg_policy::SubtaskEnd::Stopped, "{reasons:?}");
    assert_eq!(floor, 1);
    assert!(
        reasons.contains(&StageReason::FloorUnlikely {
            floor: 0,
            next: 1,
            belief: 1.0,
            next_belief: 9.0
        }),
        "{reasons:?}"
    );
    assert!(
        !reasons
            .iter()
            .any(|r| matches!(r, StageReason::FloorSearched { .. })),
        "{reasons:?}"
    );
    assert!(asked >= 1);
    assert!(
        questions.beliefs >= asked,
        "each floor question is counted: {questions:?}"
    );
    // Without an answer the robot explores floor 0 first, and takes longer.
    let (end_none, reasons_none, steps_none, _, asked_none, floor_none) = run(None);
    assert_eq!(
        end_none,
        ssmg_policy::SubtaskEnd::Stopped,
        "{reasons_none:?}"
    );
    assert_eq!(floor_none, 1);
    assert!(asked_none >= 1);
    assert!(
        reasons_none.contains(&StageReason::FloorExplored { floor: 0, next: 1 }),
        "{reasons_none:?}"
    );
    assert!(
        steps < steps_none,
        "{steps} steps with the floor question, {steps_none} without"
    );
    // Even beliefs are no reason to leave: the margin is not met.
    let (_, reasons_even, ..) = run(Some(vec![5.0, 6.0]));
    assert!(
        !reasons_even
            .iter()
            .any(|r| matches!(r, StageReason::FloorUnlikely { .. })),
        "{reasons_even:?}"
    );
}

#[test]
fn the_simulated_reasoner_judges_floors_from_their_digests_alone() {
    let mut r = SimReasoner::new(3, ReasonerQuality::ORACLE);
    let goal = Goal::Object {
        category: "towel".into(),
    };
    let object = |id: u64, class: &str| ObjectEntry {
        id,
        class: class.into(),
        captions: vec![format!("a {class}")],
    };
    let floor =
        |floor: u64, explored_m2: u32, searched: bool, objects: Vec<ObjectEntry>| FloorContext {
            floor,
            here: floor == 0,
            explored_m2,
            frontiers: u32::from(!searched),
            searched,
            objects,
        };
    let floors = [
        floor(0, 0, false, vec![]),
        floor(1, 80, false, vec![object(1, "towel")]),
        floor(2, 50, false, vec![object(2, "stove")]),
        floor(3, 400, false, vec![object(3, "stove")]),
        floor(4, 400, true, vec![object(4, "stove")]),
        floor(5, 400, false, vec![object(5, "shower")]),
    ];
    let b: Vec<f64> = r
        .floor_beliefs(&goal, &floors)
        .unwrap()
        .iter()
        .map(|b| b.value)
        .collect();
    assert_eq!(b[0], 5.0, "a floor never visited is even odds");
    assert!(b[1] >= 9.0, "the category seen: {b:?}");
    // A kitchen floor is unlikely for a towel, the more so the more of it was seen.
    assert!(b[3] < b[2] && b[2] < 5.0, "{b:?}");
    assert_eq!(b[4], 0.5, "searched out without one");
    // A bathroom seen, its towel not yet: likelier than not.
    assert!(b[5] > 5.0, "{b:?}");
    // The same prompt, the same answer; noise comes with a weaker model, not chance.
    assert_eq!(r.floor_beliefs(&goal, &floors).unwrap()[3].value, b[3]);
}

/// What views that show an object, its room and every object in that room would say.
fn ideal_views(w: &World, id: u32) -> CandidateContext {
    let o = &w.objects[id as usize];
    let room = w.rooms.get(o.room).map_or("room", |r| r.kind.name());
    let roommates: Vec<String> = w
        .objects
        .iter()
        .filter(|p| p.id != id && p.room == o.room)
        .map(|p| format!("a {}", p.category))
        .collect();
    CandidateContext {
        object_id: u64::from(id),
        class: o.category.clone(),
        views: vec![CandidateView {
            caption: format!(
                "a {} {} {}; a {room} with {}",
                o.color,
                o.material,
                o.category,
                roommates.join(", ")
            ),
            image_png: None,
            score: 0.9,
        }],
        nearby: Vec::new(),
    }
}

#[test]
fn look_alikes_are_the_instances_a_perfect_verifier_cannot_tell_from_the_target() {
    let mut oracle = SimReasoner::new(3, ReasonerQuality::ORACLE);
    let cam = Camera::new(64, 48).unwrap();
    let (mut goals, mut with_look_alikes) = (0, 0);
    for (kind, seed) in [
        (BuildingKind::House, 1),
        (BuildingKind::House, 2),
        (BuildingKind::Office, 3),
    ] {
        let w = generate(kind, seed).unwrap();
        let main = w.main_component();
        for id in (0..w.objects.len() as u32).step_by(3) {
            // A picture's words are what one viewpoint saw: it has none.
            if let Some(g) = image_goal(&w, &main, id, &cam).map(|g| g.with_look_alikes(&w, &main))
            {
                assert!(g.look_alikes.is_empty() && g.look_alike_viewpoints.is_empty());
            }
            if let Some(g) = description_goal(&w, &main, id).map(|g| g.with_look_alikes(&w, &main))
            {
                goals += 1;
                with_look_alikes += usize::from(!g.look_alikes.is_empty());
                assert!(!g.look_alikes.contains(&id));
                let accepts = |o: &mut SimReasoner, other: u32| {
                    o.verify(&g.goal.goal, &ideal_views(&w, other))
                        .unwrap()
                        .is_target
                };
                assert!(
                    accepts(&mut oracle, id),
                    "the target itself: {}",
                    g.describe()
                );
                let t = &w.objects[id as usize];
                for other in w
                    .objects
                    .iter()
                    .filter(|o| o.category == t.category && o.id != id)
                {
                    let accepted = accepts(&mut oracle, other.id);
                    if g.look_alikes.contains(&other.id) {
                        assert!(accepted, "look-alike {} for {}", other.id, g.describe());
                    } else if accepted {
                        // Accepted for a word its caption says of something else (the
                        // verifier matches substrings: "white" in "whiteboard"), not
                        // for what it is: its colour or material differs from the
                        // target's.
                        assert!(
                            other.color != t.color || other.material != t.material,
                            "object {} for {}: {:?}",
                            other.id,
                            g.describe(),
                            ideal_views(&w, other.id).views[0].caption
                        );
                    }
                }
                assert_eq!(g.look_alike_viewpoints.is_empty(), g.look_alikes.is_empty());
            }
        }
        // A category goal has no look-alikes: every instance is a target.
        let cat = &w.objects[0].category;
        assert!(
            object_goal(&w, &main, cat)
                .with_look_alikes(&w, &main)
                .look_alikes
                .is_empty()
        );
    }
    assert!(
        goals > 20 && with_look_alikes > 0,
        "{goals} goals, {with_look_alikes} with look-alikes"
    );
}

/// Found by `rendered_depth_agrees_with_a_direct_ray_march`: a low box against a wall
/// (object 13 of house 5), seen from above and aslant, was rendered as the floor and wall
/// behind it where the rays crossed only the rim of the box outside its cells.
#[test]
fn regression_a_box_is_rendered_where_it_reaches_past_the_cells_it_owns() {
    let w = generate(BuildingKind::House, 5).unwrap();
    let cam = Camera::new(64, 48).unwrap();
    let main = w.main_component();
    let cells: Vec<usize> = (0..main.spec().len()).filter(|&i| main.data()[i]).collect();
    let pick = 17_710_324_185_630_353_404u64 as usize;
    let yaw = -2.290_544_631_059_191;
    let p = main
        .spec()
        .cell_center(main.spec().cell_at(cells[pick % cells.len()]));
    let r = cam.render(&w, [p.x, p.y], yaw).unwrap();
    let mut box_pixels = 0;
    for v in 0..48 {
        for u in 0..64 {
            let (t, id) = march(&w, &cam, [p.x, p.y], yaw, u, v);
            if id != 13 || edge(&w, [p.x, p.y], yaw, u, v, &cam) {
                continue;
            }
            box_pixels += 1;
            let d = f64::from(r.depth.data()[v * 64 + u]);
            assert!(
                (d - t).abs() <= 0.01,
                "u {u} v {v}: march {t} m, render {d} m"
            );
            assert_eq!(r.ids[v * 64 + u], 13, "u {u} v {v}");
        }
    }
    assert!(
        box_pixels >= 12,
        "the pose sees the box ({box_pixels} pixels)"
    );
}

/// A 3 m square room split by a wall at x = 1.5 m with a door `door_m` wide (free space
/// between the wall cells) centred on y = 1.5 m.
fn door_world(door_m: f64) -> Arc<World> {
    let spec = ssmg_map::GridSpec::new(0.05, [0.0, 0.0], 60, 60).unwrap();
    let mut walls = ssmg_map::Grid::new(spec, false);
    let door = (door_m / 0.05).round() as usize;
    for k in 0..60 {
        for c in [
            ssmg_map::Cell::new(k, 0),
            ssmg_map::Cell::new(k, 59),
            ssmg_map::Cell::new(0, k),
            ssmg_map::Cell::new(59, k),
        ] {
            walls[c] = true;
        }
        if !(30 - door / 2..30 - door / 2 + door).contains(&k) {
            walls[ssmg_map::Cell::new(30, k)] = true;
        }
    }
    let rooms = vec![ssmg_sim::world::Room {
        kind: ssmg_sim::world::RoomType::LivingRoom,
        label: "room".into(),
    }];
    Arc::new(World::new("door".into(), walls, ssmg_map::Grid::new(spec, 0), rooms).unwrap())
}

/// Forward steps from west of the door straight east; where the base ends.
fn drive_through(world: Arc<World>, footprint: Option<ssmg_map::Footprint>) -> (f64, u32) {
    let mut base = SimBase::new(
        world,
        Camera::new(32, 24).unwrap(),
        Pose2::new(0.8, 1.5, 0.0),
        BaseNoise::default(),
        0,
    );
    if let Some(f) = footprint {
        base.set_footprint(f);
    }
    for _ in 0..6 {
        base.act(&Command::Discrete(Action::Forward)).unwrap();
    }
    (base.pose().x_m, base.refused_moves())
}

#[test]
fn a_rectangle_base_backs_up_by_a_reverse_velocity_and_stops_at_a_wall_behind() {
    let rect =
        ssmg_map::Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]])
            .unwrap();
    // East of the door's wall (its face at x = 1.55 m), facing east, the back 0.5 m
    // from the face: one period at -1 m/s is 0.25 m back.
    let mut base = SimBase::new(
        door_world(0.3),
        Camera::new(32, 24).unwrap(),
        Pose2::new(2.3, 0.8, 0.0),
        BaseNoise::default(),
        0,
    );
    base.set_footprint(rect);
    let back = Command::Velocity(ssmg_policy::Velocity {
        v_mps: -1.0,
        w_radps: 0.0,
    });
    base.act(&back).unwrap();
    assert!((base.pose().x_m - 2.05).abs() < 1e-9, "{:?}", base.pose());
    assert_eq!(base.refused_moves(), 0);
    // Three more periods: it stops within a sub-step of where its back meets the face.
    for _ in 0..3 {
        base.act(&back).unwrap();
    }
    let x = base.pose().x_m;
    assert!((1.8 - 1e-9..1.85).contains(&x), "at x = {x}");
    assert!(base.refused_moves() > 0);
}

#[test]
fn a_rectangle_base_passes_a_door_wider_than_itself_and_is_refused_by_a_narrower_one() {
    let rect = || {
        ssmg_map::Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]])
            .unwrap()
    };
    // 0.5 m of free space: the 0.4 m-wide rectangle passes lengthwise.
    let (x, refused) = drive_through(door_world(0.5), Some(rect()));
    assert!(x > 2.0 && refused == 0, "at x = {x}, {refused} refused");
    // 0.3 m: the rectangle stops before the wall, its front short of the wall's face.
    let (x, refused) = drive_through(door_world(0.3), Some(rect()));
    assert!(
        x + 0.25 <= 1.5 + 1e-9 && refused > 0,
        "at x = {x}, {refused} refused"
    );
    // The disc (0.34 m across) passes 0.4 m.
    let (x, refused) = drive_through(door_world(0.4), None);
    assert!(
        x > 2.0 && refused == 0,
        "the disc at x = {x}, {refused} refused"
    );
    // Turning a quarter beside the door's jamb is refused for the rectangle and not for
    // the disc.
    let mut base = SimBase::new(
        door_world(0.5),
        Camera::new(32, 24).unwrap(),
        Pose2::new(1.5, 1.5, 0.0),
        BaseNoise::default(),
        0,
    );
    base.act(&Command::Discrete(Action::TurnLeft)).unwrap();
    assert!((base.pose().yaw_rad - 30f64.to_radians()).abs() < 1e-12);
    let mut base = SimBase::new(
        door_world(0.5),
        Camera::new(32, 24).unwrap(),
        Pose2::new(1.5, 1.5, 0.0),
        BaseNoise::default(),
        0,
    );
    base.set_footprint(rect());
    let before = base.pose();
    base.act(&Command::Discrete(Action::TurnLeft)).unwrap();
    assert_eq!(base.pose(), before);
    assert_eq!(base.refused_moves(), 1);
}
