//! Integration tests of `ssmg-policy`: the navigator in box worlds through the real
//! seams (a fake driver, id-reading models, a scripted reasoner), and the safety
//! filter's invariant.
//!
//! One integration test binary per crate (the house style), so this file is long: its
//! tests share the two-room world and the run helpers at its top.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use glam::Vec3;
use nalgebra::Point2;
use proptest::prelude::*;
use ssmg_map::testing::BoxScene;
use ssmg_map::{Cell, Grid, GridSpec, ObjectId};
use ssmg_plan::{FloorLink, FloorPoint, LongHorizon};
use ssmg_policy::testing::{BoxWorld, IdDetector, ScriptedReasoner, wall};
use ssmg_policy::{
    Command, Controller, DiscreteController, Driver, FloorLinkInfo, FrontierPrior, MapVariant,
    Models, NavEvent, NavGoal, Navigator, NavigatorConfig, PerceptionPart, PlannerVariant, Pose2,
    RecoveryDetail, RecoveryKind, SafetyConfig, SafetyFilter, Stage, StageReason, StopRule,
    SubtaskEnd, Variant, Velocity,
};
use ssmg_vlm::{Source, VerdictInput, Verification, VlmError};

const BED: u32 = 20;
const CHAIR: u32 = 21;

/// Two 5 m x 4 m rooms side by side, a door in the wall between them at y 1.5 to 2.5;
/// a chair in the left room, a bed in the far corner of the right one.
fn two_rooms() -> (BoxScene, BTreeMap<u32, String>) {
    let mut scene = BoxScene::room(10.0, 4.0, 2.5, 0.1);
    let (a, b) = wall(5.0, 0.0, 5.0, 1.5);
    scene = scene.with_box(a, b, 5);
    let (a, b) = wall(5.0, 2.5, 5.0, 4.0);
    scene = scene.with_box(a, b, 6);
    scene = scene.with_box(Vec3::new(8.6, 2.9, 0.0), Vec3::new(9.6, 3.8, 0.6), BED);
    scene = scene.with_box(Vec3::new(0.4, 3.2, 0.0), Vec3::new(0.9, 3.7, 0.9), CHAIR);
    let cats = BTreeMap::from([(BED, "bed".to_owned()), (CHAIR, "chair".to_owned())]);
    (scene, cats)
}

/// The grid the two-room tests map on (it grows as the robot maps beyond it).
fn two_room_spec() -> GridSpec {
    GridSpec::new(0.05, [-1.0, -1.0], 240, 120).unwrap()
}

fn models(cats: &BTreeMap<u32, String>, reasoner: ScriptedReasoner) -> Models {
    ssmg_policy::testing::id_models(cats, reasoner)
}

fn navigator(
    config: &NavigatorConfig,
    cats: &BTreeMap<u32, String>,
    reasoner: ScriptedReasoner,
) -> Navigator {
    two_room_navigator(config, models(cats, reasoner))
}

/// The two-room world with the robot at its start, and a navigator on it.
fn start(config: &NavigatorConfig, reasoner: ScriptedReasoner) -> (BoxWorld, Navigator) {
    let (scene, cats) = two_rooms();
    let world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    (world, navigator(config, &cats, reasoner))
}

/// Asserts the robot stopped within the stop distance of the bed.
fn assert_at_bed(world: &BoxWorld, nav: &Navigator) {
    let d = world
        .distance_to_object(BED, world.pose.position())
        .unwrap();
    assert!(
        d <= nav.config().stop_distance_m + 0.05,
        "stopped {d:.2} m from the bed at {:?}",
        world.pose
    );
}

struct Run {
    end: SubtaskEnd,
    steps: u32,
    events: Vec<NavEvent>,
}

fn run(nav: &mut Navigator, world: &mut BoxWorld, goal: NavGoal) -> Run {
    nav.next_goal(goal).unwrap();
    let mut events = nav.take_events();
    loop {
        let obs = world.observe().unwrap();
        let out = nav.step(&obs).unwrap();
        events.extend(nav.take_events());
        match out.link {
            Some(link) => {
                world.take_link(link).unwrap();
            }
            None => world.act(&out.command).unwrap(),
        }
        if let Some(end) = out.end {
            return Run {
                end,
                steps: nav.steps(),
                events,
            };
        }
        assert!(
            nav.steps() <= nav.config().step_budget,
            "budget not enforced"
        );
    }
}

fn stages(events: &[NavEvent]) -> Vec<Stage> {
    events
        .iter()
        .filter_map(|e| match e {
            NavEvent::Stage { to, .. } => Some(*to),
            _ => None,
        })
        .collect()
}

fn has_recovery(events: &[NavEvent], kind: RecoveryKind) -> bool {
    events
        .iter()
        .any(|e| matches!(e, NavEvent::Recovery { kind: k, .. } if *k == kind))
}

#[test]
fn explores_through_the_door_finds_the_bed_and_stops_next_to_it() {
    let (mut world, mut nav) = start(&NavigatorConfig::default(), ScriptedReasoner::by_category());
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", r.events);
    let s = stages(&r.events);
    assert_eq!(s.first(), Some(&Stage::Retrieval));
    assert!(s.contains(&Stage::Exploring), "{s:?}");
    assert!(s.ends_with(&[Stage::Waypoint, Stage::Done]), "{s:?}");
    assert_at_bed(&world, &nav);
    assert!(
        world.refused_moves <= 2,
        "{} refused moves",
        world.refused_moves
    );
    assert!(nav.reasoner_calls() >= 1);
}

#[test]
fn memory_from_earlier_subtasks_takes_the_direct_path() {
    let (mut world, mut nav) = start(&NavigatorConfig::default(), ScriptedReasoner::by_category());
    let first = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(first.end, SubtaskEnd::Stopped);
    let chair = run(&mut nav, &mut world, NavGoal::object("chair"));
    assert_eq!(chair.end, SubtaskEnd::Stopped);
    let again = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(again.end, SubtaskEnd::Stopped);
    assert_eq!(
        stages(&again.events),
        vec![Stage::Retrieval, Stage::Waypoint, Stage::Done],
        "{:?}",
        again.events
    );
    assert!(
        again.steps < first.steps,
        "from memory {} steps, first time {}",
        again.steps,
        first.steps
    );
    // The value-map variant forgets: the same sequence explores again.
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let config = NavigatorConfig {
        variant: Variant::by_name("value-greedy").unwrap(),
        ..NavigatorConfig::default()
    };
    let mut nav = navigator(&config, &cats, ScriptedReasoner::by_category());
    run(&mut nav, &mut world, NavGoal::object("bed"));
    run(&mut nav, &mut world, NavGoal::object("chair"));
    let again = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert!(stages(&again.events).contains(&Stage::Exploring));
}

#[test]
fn regression_a_robot_within_the_stop_distance_through_a_wall_stopped_there() {
    // A cabinet stands against the right side of the wall between the rooms, a chair
    // against its left side, 0.3 m apart through the wall. The robot sees the cabinet
    // first, then goes to the chair; asked for the cabinet next, it is within the stop
    // distance of it and can face it, but only through the wall. It stopped there.
    const CABINET: u32 = 22;
    let (mut scene, mut cats) = two_rooms();
    scene.boxes.retain(|b| b.id != CHAIR);
    scene = scene
        .with_box(
            Vec3::new(5.05, 0.3, 0.0),
            Vec3::new(5.45, 0.9, 1.0),
            CABINET,
        )
        .with_box(
            Vec3::new(4.45, 0.35, 0.0),
            Vec3::new(4.95, 0.85, 0.9),
            CHAIR,
        );
    cats.insert(CABINET, "cabinet".into());
    let mut world = BoxWorld::new(
        scene,
        cats.clone(),
        Pose2::new(7.0, 1.0, std::f64::consts::PI),
    )
    .unwrap();
    let mut nav = navigator(
        &NavigatorConfig::default(),
        &cats,
        ScriptedReasoner::by_category(),
    );
    let chair = run(&mut nav, &mut world, NavGoal::object("chair"));
    assert_eq!(chair.end, SubtaskEnd::Stopped, "{:?}", chair.events);
    assert!(world.pose.x_m < 5.0, "at the chair: {:?}", world.pose);
    let seen = nav.memory().objects().of_category("cabinet").count();
    assert_eq!(seen, 1, "the cabinet was not mapped before the chair");
    let cabinet = run(&mut nav, &mut world, NavGoal::object("cabinet"));
    assert_eq!(cabinet.end, SubtaskEnd::Stopped, "{:?}", cabinet.events);
    assert!(
        world.pose.x_m > 5.1,
        "stopped on the chair's side of the wall at {:?}: {:?}",
        world.pose,
        cabinet.events
    );
    let d = world
        .distance_to_object(CABINET, world.pose.position())
        .unwrap();
    assert!(d <= nav.config().stop_distance_m + 0.05, "{d:.2} m from it");
}

#[test]
fn a_target_behind_a_window_is_given_up_and_the_next_one_is_found() {
    // The left room has a window (a wall up to 0.6 m) onto a closed room holding a bed;
    // a second bed is in the right room, through the door.
    let (mut scene, mut cats) = two_rooms();
    scene.boxes.retain(|b| b.id != 3);
    scene = scene
        .with_box(Vec3::new(-0.15, 0.0, 0.0), Vec3::new(-0.05, 4.0, 0.6), 3)
        .with_box(Vec3::new(-3.1, -0.1, 0.0), Vec3::new(-0.05, 0.0, 2.5), 7)
        .with_box(Vec3::new(-3.1, 4.0, 0.0), Vec3::new(-0.05, 4.1, 2.5), 8)
        .with_box(Vec3::new(-3.2, -0.1, 0.0), Vec3::new(-3.1, 4.1, 2.5), 9)
        .with_box(Vec3::new(-2.5, 1.5, 0.0), Vec3::new(-1.5, 2.5, 0.5), 30);
    cats.insert(30, "bed".into());
    let mut world = BoxWorld::new(
        scene,
        cats.clone(),
        Pose2::new(1.5, 2.0, std::f64::consts::PI),
    )
    .unwrap();
    let spec = GridSpec::new(0.05, [-4.0, -1.0], 300, 120).unwrap();
    let mut nav = Navigator::new(
        NavigatorConfig::default(),
        spec,
        models(&cats, ScriptedReasoner::by_category()),
        Box::new(DiscreteController::default()),
        Box::new(LongHorizon::default()),
    )
    .unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", r.events);
    let given_up: Vec<_> = r
        .events
        .iter()
        .filter_map(|e| match e {
            NavEvent::Recovery {
                kind: RecoveryKind::Unreachable | RecoveryKind::Stuck,
                target: Some(ssmg_policy::Target::Object(id)),
                ..
            } => Some(*id),
            _ => None,
        })
        .collect();
    let behind_window = given_up.iter().any(|id| {
        let o = nav.memory().objects().get(*id).unwrap();
        o.category() == "bed" && o.centroid().x < 0.0
    });
    assert!(
        behind_window,
        "the bed behind the window was never given up: {:?}",
        r.events
    );
    let d = world
        .distance_to_object(BED, world.pose.position())
        .unwrap();
    assert!(
        d <= nav.config().stop_distance_m + 0.05,
        "stopped {d:.2} m from the reachable bed at {:?}: {:?}",
        world.pose,
        r.events
    );
}

#[test]
fn the_step_budget_ends_a_subtask_for_an_absent_target() {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let config = NavigatorConfig {
        step_budget: 40,
        ..NavigatorConfig::default()
    };
    let mut nav = navigator(&config, &cats, ScriptedReasoner::by_category());
    let r = run(&mut nav, &mut world, NavGoal::object("piano"));
    assert_eq!(r.end, SubtaskEnd::BudgetExhausted);
    assert_eq!(r.steps, 40);
    // After the end the navigator only stops.
    let obs = world.observe().unwrap();
    assert!(nav.step(&obs).unwrap().command.is_stop());
}

#[test]
fn an_absent_target_explores_then_revisits_then_gives_up() {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let config = NavigatorConfig {
        step_budget: 2000,
        ..NavigatorConfig::default()
    };
    let mut nav = navigator(&config, &cats, ScriptedReasoner::by_category());
    let r = run(&mut nav, &mut world, NavGoal::object("piano"));
    assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", stages(&r.events));
    let s = stages(&r.events);
    assert_eq!(
        s,
        vec![
            Stage::Retrieval,
            Stage::Exploring,
            Stage::Revisiting,
            Stage::Done
        ],
        "{:?}",
        r.events
    );
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, NavEvent::Belief { .. }))
    );
    assert!(r.steps < 2000);
}

#[test]
fn a_target_missed_while_exploring_is_found_by_revisiting() {
    // The detector only sees objects within 1.6 m: exploring (which ends as soon as the
    // rooms are mapped) misses the bed in the corner; revisiting walks the skeleton's
    // nodes and spins at each.
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let config = NavigatorConfig {
        step_budget: 2000,
        ..NavigatorConfig::default()
    };
    let spec = two_room_spec();
    let mut m = models(&cats, ScriptedReasoner::by_category());
    m.detector = Box::new(IdDetector {
        max_range_m: 1.6,
        ..IdDetector::new(cats.clone())
    });
    let mut nav = Navigator::new(
        config,
        spec,
        m,
        Box::new(DiscreteController::default()),
        Box::new(LongHorizon::default()),
    )
    .unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    let s = stages(&r.events);
    assert_eq!(r.end, SubtaskEnd::Stopped, "{s:?}");
    assert!(s.contains(&Stage::Revisiting), "{s:?} {:?}", r.events);
    assert!(
        s.ends_with(&[Stage::Waypoint, Stage::Done]),
        "{s:?} {:?}",
        r.events
    );
    assert_at_bed(&world, &nav);
}

#[test]
fn reasoner_failures_fall_back_and_never_panic() {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let config = NavigatorConfig {
        step_budget: 1500,
        ..NavigatorConfig::default()
    };
    let mut nav = navigator(&config, &cats, ScriptedReasoner::failing());
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert!(has_recovery(&r.events, RecoveryKind::ReasonerFailed));
    // Nothing can be verified, so it never claims the bed; it ends by giving up or on
    // the budget, with value-map beliefs when revisiting.
    assert!(!stages(&r.events).contains(&Stage::Waypoint));
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, NavEvent::Belief { source: None, .. })),
        "no value-map fallback belief"
    );
}

#[test]
fn without_a_reasoner_the_detector_decides_and_the_value_map_believes_quietly() {
    let (scene, cats) = two_rooms();
    let config = NavigatorConfig {
        step_budget: 1500,
        ..NavigatorConfig::default()
    };
    let no_reasoner = |cats: &BTreeMap<u32, String>| Models {
        reasoner: Box::new(ssmg_vlm::NoReasoner),
        ..models(cats, ScriptedReasoner::failing())
    };
    let nav_with = |models| {
        Navigator::new(
            config.clone(),
            two_room_spec(),
            models,
            Box::new(DiscreteController::default()),
            Box::new(LongHorizon::default()),
        )
        .unwrap()
    };
    // A target that is there: reached on the detector's word, nothing asked.
    let mut world = BoxWorld::new(scene.clone(), cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let mut nav = nav_with(no_reasoner(&cats));
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(r.end, SubtaskEnd::Stopped);
    assert_at_bed(&world, &nav);
    assert!(!has_recovery(&r.events, RecoveryKind::ReasonerFailed));
    assert_eq!(nav.reasoner_calls(), 0);
    // A target that is not: the revisit order comes from value-map beliefs, and no
    // failure is reported, because none happened.
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let mut nav = nav_with(no_reasoner(&cats));
    let r = run(&mut nav, &mut world, NavGoal::object("piano"));
    assert!(!has_recovery(&r.events, RecoveryKind::ReasonerFailed));
    assert!(
        r.events
            .iter()
            .any(|e| matches!(e, NavEvent::Belief { source: None, .. })),
        "no value-map belief"
    );
    assert_eq!(nav.reasoner_calls(), 0);
}

#[test]
fn a_navigator_can_move_to_another_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<Navigator>();
}

/// A captioner whose every call fails.
struct BrokenCaptioner;

impl ssmg_map::Captioner for BrokenCaptioner {
    fn caption(&mut self, _: &ssmg_map::Observation) -> Result<String, ssmg_map::MapError> {
        Err(ssmg_map::MapError::Perception(Box::new(
            std::io::Error::other("the model server is down"),
        )))
    }
}

#[test]
fn captioner_failures_are_reported_and_the_object_goal_is_still_reached() {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let spec = two_room_spec();
    let mut m = models(&cats, ScriptedReasoner::by_category());
    m.captioner = Box::new(BrokenCaptioner);
    let mut nav = Navigator::new(
        NavigatorConfig::default(),
        spec,
        m,
        Box::new(DiscreteController::default()),
        Box::new(LongHorizon::default()),
    )
    .unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert!(
        r.events.iter().any(|e| matches!(e, NavEvent::Recovery {
            kind: RecoveryKind::PerceptionFailed, detail, ..
        } if matches!(detail, RecoveryDetail::Perception {
            part: PerceptionPart::Captioner, error
        } if error.contains("model server is down")))),
        "{:?}",
        r.events
    );
    assert_eq!(r.end, SubtaskEnd::Stopped);
    assert_at_bed(&world, &nav);
}

/// A controller that never moves forward.
struct Spinner;

impl Controller for Spinner {
    fn command(&mut self, _: &Pose2, _: Point2<f64>) -> Command {
        Command::Discrete(ssmg_policy::Action::TurnLeft)
    }
}

#[test]
fn a_stuck_controller_makes_the_navigator_give_up_targets_not_loop() {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let config = NavigatorConfig {
        step_budget: 200,
        stuck_steps: 10,
        ..NavigatorConfig::default()
    };
    let spec = two_room_spec();
    let mut nav = Navigator::new(
        config,
        spec,
        models(&cats, ScriptedReasoner::by_category()),
        Box::new(Spinner),
        Box::new(LongHorizon::default()),
    )
    .unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert!(
        has_recovery(&r.events, RecoveryKind::Stuck),
        "{:?}",
        r.events
    );
    assert!(r.steps <= 200);
}

#[test]
fn every_variant_runs_a_lifelong_sequence() {
    for (name, variant) in Variant::NAMED {
        let (scene, cats) = two_rooms();
        let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
        let config = NavigatorConfig {
            variant,
            step_budget: 400,
            ..NavigatorConfig::default()
        };
        let mut nav = navigator(&config, &cats, ScriptedReasoner::by_category());
        for goal in ["bed", "chair", "bed"] {
            let r = run(&mut nav, &mut world, NavGoal::object(goal));
            assert_eq!(r.end, SubtaskEnd::Stopped, "{name}: {goal}");
        }
        if variant.map == MapVariant::SemanticMap || variant.planner == PlannerVariant::Greedy {
            assert!(nav.visit_order().len() <= 1 || variant.long_horizon());
        }
    }
}

#[test]
fn a_wheeled_base_with_pure_pursuit_and_the_safety_filter_reaches_the_bed() {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let spec = two_room_spec();
    let config = NavigatorConfig {
        step_budget: 1500,
        ..NavigatorConfig::default()
    };
    let mut nav = Navigator::new(
        config,
        spec,
        models(&cats, ScriptedReasoner::by_category()),
        Box::new(ssmg_policy::PurePursuit::default()),
        Box::new(LongHorizon::default()),
    )
    .unwrap()
    .with_safety(SafetyFilter::new(SafetyConfig::default()).unwrap());
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", stages(&r.events));
    assert_eq!(world.refused_moves, 0);
    assert_at_bed(&world, &nav);
}

#[test]
fn stepping_without_a_goal_or_with_a_nan_pose_is_not_a_panic() {
    let (mut world, mut nav) = start(&NavigatorConfig::default(), ScriptedReasoner::by_category());
    let mut obs = world.observe().unwrap();
    assert!(matches!(
        nav.step(&obs),
        Err(ssmg_policy::PolicyError::NoGoal)
    ));
    nav.next_goal(NavGoal::object("bed")).unwrap();
    obs.base_in_world = Pose2::new(f64::NAN, 1.0, 0.0);
    for _ in 0..5 {
        nav.step(&obs).unwrap();
    }
    assert!(
        NavigatorConfig {
            stop_distance_m: f64::NAN,
            ..NavigatorConfig::default()
        }
        .validate()
        .is_err()
    );
}

/// Whether a disc at `p` overlaps an occupied cell.
/// The unicycle's exact pose `t` seconds into holding `vel` from `start`.
fn on_arc(start: &Pose2, vel: Velocity, t: f64) -> (Point2<f64>, f64) {
    let (x, y, yaw) = (start.x_m, start.y_m, start.yaw_rad);
    let th = yaw + vel.w_radps * t;
    if vel.w_radps.abs() < 1e-9 {
        let p = Point2::new(x + vel.v_mps * t * yaw.cos(), y + vel.v_mps * t * yaw.sin());
        return (p, th);
    }
    let r = vel.v_mps / vel.w_radps;
    let p = Point2::new(
        x + r * (th.sin() - yaw.sin()),
        y - r * (th.cos() - yaw.cos()),
    );
    (p, th)
}

/// A 2 m square grid of 5 cm cells with rectangles of occupied cells (corner, size).
fn blocks_grid(blocks: &[(usize, usize, usize, usize)]) -> Grid<bool> {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 40, 40).unwrap();
    let mut occ = Grid::new(spec, false);
    for &(bx, by, bw, bh) in blocks {
        for iy in by..(by + bh).min(40) {
            for ix in bx..(bx + bw).min(40) {
                *occ.get_mut(Cell::new(ix, iy)).unwrap() = true;
            }
        }
    }
    occ
}

fn disc_hits(occ: &Grid<bool>, p: Point2<f64>, r: f64) -> bool {
    let s = occ.spec();
    let res = s.resolution_m();
    (0..s.len()).any(|i| {
        if !occ.data()[i] {
            return false;
        }
        let c = s.cell_at(i);
        let (x0, y0) = (
            s.origin_xy()[0] + c.ix as f64 * res,
            s.origin_xy()[1] + c.iy as f64 * res,
        );
        let q = Point2::new(p.x.clamp(x0, x0 + res), p.y.clamp(y0, y0 + res));
        (p - q).norm() < r
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Weighed by length, the planner's probabilities are each frontier's cells times
    /// `exp(value / tau)`, normalised; by the value alone, the softmax of the values.
    #[test]
    fn frontier_probabilities_are_proportional_to_length_times_the_values_softmax(
        frontiers in prop::collection::vec((0.0f64..1.0, 0usize..5000), 1..10),
        tau in 0.02f64..2.0,
    ) {
        let values: Vec<f64> = frontiers.iter().map(|&(v, _)| v).collect();
        let by_value: Vec<f64> = frontiers
            .iter()
            .map(|&(v, n)| FrontierPrior::Value.belief(v, n, tau))
            .collect();
        prop_assert_eq!(&by_value, &values);
        let weighed: Vec<f64> = frontiers
            .iter()
            .map(|&(v, n)| FrontierPrior::ValueAndLength.belief(v, n, tau))
            .collect();
        let p = ssmg_plan::softmax(&weighed, tau).unwrap();
        let w: Vec<f64> = frontiers
            .iter()
            .map(|&(v, n)| n.max(1) as f64 * (v / tau).exp())
            .collect();
        let total: f64 = w.iter().sum();
        for (pi, wi) in p.iter().zip(&w) {
            prop_assert!((pi - wi / total).abs() < 1e-9, "{p:?} {w:?}");
        }
        // Longer is never worth less at the same value.
        for &(v, n) in &frontiers {
            let b = FrontierPrior::ValueAndLength.belief(v, n, tau);
            prop_assert!(FrontierPrior::ValueAndLength.belief(v, n + 1, tau) >= b);
            prop_assert!(b.is_finite());
        }
    }

    #[test]
    fn the_safety_filter_never_drives_into_a_known_obstacle(
        blocks in prop::collection::vec((0usize..40, 0usize..40, 1usize..6, 1usize..6), 1..8),
        x in 0.2f64..1.8, y in 0.2f64..1.8, yaw in -3.2f64..3.2,
        v in -1.0f64..2.0, w in -3.0f64..3.0,
    ) {
        let occ = blocks_grid(&blocks);
        let config = SafetyConfig::default();
        let start = Pose2::new(x, y, yaw);
        prop_assume!(!disc_hits(&occ, start.position(), config.agent_radius_m));
        let f = SafetyFilter::new(config).unwrap();
        let out = f.filter(&occ, &start, Velocity { v_mps: v, w_radps: w });
        let vel = out.velocity;
        prop_assert!(vel.v_mps >= 0.0 && vel.v_mps <= config.max_speed_mps);
        prop_assert!(vel.w_radps.abs() <= config.max_turn_rate_radps);
        // Exact arc of the unicycle, finely sampled.
        let n = 200;
        for k in 1..=n {
            let t = config.period_s * f64::from(k) / f64::from(n);
            let (p, _) = on_arc(&Pose2::new(x, y, yaw), vel, t);
            prop_assert!(!disc_hits(&occ, p, config.agent_radius_m), "{:?} enters an obstacle at t = {t:.3}: {out:?}", vel);
        }
    }
}

proptest! {
    #[test]
    fn the_safety_filter_never_turns_or_drives_a_rectangle_into_a_known_obstacle(
        blocks in prop::collection::vec((0usize..40, 0usize..40, 1usize..6, 1usize..6), 1..8),
        x in 0.2f64..1.8, y in 0.2f64..1.8, yaw in -3.2f64..3.2,
        v in -1.0f64..2.0, w in -3.0f64..3.0,
    ) {
        let occ = blocks_grid(&blocks);
        let spec = *occ.spec();
        let rect = ssmg_map::Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]]).unwrap();
        let squares: Vec<ssmg_map::Square> = (0..spec.len())
            .filter(|&i| occ.data()[i])
            .map(|i| ssmg_map::Square::of_cell(&spec, spec.cell_at(i)))
            .collect();
        let hits = |p: Point2<f64>, th: f64| squares.iter().any(|s| rect.overlaps(p, th, s));
        prop_assume!(!hits(Point2::new(x, y), yaw));
        let config = SafetyConfig::default();
        let f = SafetyFilter::new(config).unwrap().with_footprint(rect.clone()).unwrap();
        let out = f.filter(&occ, &Pose2::new(x, y, yaw), Velocity { v_mps: v, w_radps: w });
        let vel = out.velocity;
        prop_assert!(vel.v_mps >= 0.0 && vel.v_mps <= config.max_speed_mps);
        prop_assert!(vel.w_radps.abs() <= config.max_turn_rate_radps);
        // Exact arc of the unicycle, finely sampled, the outline turned with it.
        let n = 200;
        for k in 1..=n {
            let t = config.period_s * f64::from(k) / f64::from(n);
            let (p, th) = on_arc(&Pose2::new(x, y, yaw), vel, t);
            prop_assert!(!hits(p, th), "{:?} enters an obstacle at t = {t:.3}: {out:?}", vel);
        }
    }
}

/// A navigator over `memory` on the two-room world with the robot at `start`.
fn navigator_with_memory(
    config: &NavigatorConfig,
    memory: ssmg_graph::Memory,
    cats: &BTreeMap<u32, String>,
) -> Navigator {
    Navigator::with_memory(
        config.clone(),
        memory,
        models(cats, ScriptedReasoner::by_category()),
        Box::new(DiscreteController::default()),
        Box::new(LongHorizon::default()),
    )
    .unwrap()
}

/// An empty memory over the two-room grid, with every cell in `cells` set to `state`.
fn memory_with(
    config: &NavigatorConfig,
    cells: &[(Cell, ssmg_map::CellState)],
) -> ssmg_graph::Memory {
    let spec = two_room_spec();
    let mut memory = ssmg_graph::Memory::new(spec, config.memory.clone()).unwrap();
    for &(c, s) in cells {
        memory.occupancy_mut().set_state(c, s).unwrap();
    }
    memory
}

/// The cells whose centres lie within `r_m` of `p`, on the two-room grid.
fn cells_near(p: Point2<f64>, r_m: f64) -> Vec<Cell> {
    let spec = two_room_spec();
    (0..spec.len())
        .map(|i| spec.cell_at(i))
        .filter(|&c| (spec.cell_center(c) - p).norm() <= r_m)
        .collect()
}

#[test]
fn regression_a_robot_in_a_sliver_of_the_navigable_map_plans_its_way_out() {
    // Spurious obstacles in the memory ring the robot at 0.45 m, open only by a gap
    // 0.3 m wide ahead: the disc inside the ring is navigable but a sliver (the gap is
    // narrower than the inflation lets through), and the cells in the gap are known
    // free. Planning inside the sliver gave up every target on the first step.
    let (scene, cats) = two_rooms();
    let robot = Point2::new(1.5, 1.0);
    let config = NavigatorConfig::default();
    let mut cells: Vec<(Cell, ssmg_map::CellState)> = cells_near(robot, 0.6)
        .into_iter()
        .map(|c| (c, ssmg_map::CellState::Free))
        .collect();
    let spec = two_room_spec();
    for c in cells_near(robot, 0.5) {
        let p = spec.cell_center(c);
        let d = (p - robot).norm();
        if d >= 0.45 && !(p.x > robot.x && (p.y - robot.y).abs() < 0.13) {
            cells.push((c, ssmg_map::CellState::Occupied));
        }
    }
    let memory = memory_with(&config, &cells);
    let mut nav = navigator_with_memory(&config, memory, &cats);
    let mut world = BoxWorld::new(scene, cats, Pose2::new(robot.x, robot.y, 0.0)).unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert!(
        has_recovery(&r.events, RecoveryKind::Escaped),
        "{:?}",
        r.events
    );
    assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", r.events);
    assert_at_bed(&world, &nav);
}

/// A memory in which the robot at `robot` is ringed, 0.45 to 0.5 m out, by cells
/// marked occupied: by its own bumps (`contact`) or by the camera. Inside the ring and
/// under it, the cells were seen free.
fn ringed_memory(
    config: &NavigatorConfig,
    robot: Point2<f64>,
    contact: bool,
) -> ssmg_graph::Memory {
    let free: Vec<(Cell, ssmg_map::CellState)> = cells_near(robot, 0.6)
        .into_iter()
        .map(|c| (c, ssmg_map::CellState::Free))
        .collect();
    let mut memory = memory_with(config, &free);
    let spec = two_room_spec();
    for c in cells_near(robot, 0.5) {
        if (spec.cell_center(c) - robot).norm() >= 0.45 {
            let occ = memory.occupancy_mut();
            if contact {
                occ.mark_contact(c).unwrap();
            } else {
                occ.set_state(c, ssmg_map::CellState::Occupied).unwrap();
            }
        }
    }
    memory
}

/// Where the ringed robot starts.
const RINGED_AT: Point2<f64> = Point2::new(1.5, 1.0);

/// A search for the bed from inside the ring of [`ringed_memory`].
fn search_from_inside_a_ring(contact: bool) -> (Run, BoxWorld, Navigator) {
    let (scene, cats) = two_rooms();
    let config = NavigatorConfig::default();
    let memory = ringed_memory(&config, RINGED_AT, contact);
    let mut nav = navigator_with_memory(&config, memory, &cats);
    let start = Pose2::new(RINGED_AT.x, RINGED_AT.y, 0.0);
    let mut world = BoxWorld::new(scene, cats, start).unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    (r, world, nav)
}

#[test]
fn regression_a_robot_boxed_in_by_its_own_bumps_takes_them_back_and_goes_on() {
    // The ROS-map set's tb3_office and willow episodes: bumps in clutter marked the
    // cells ahead occupied until the inflated marks ringed the robot, within the
    // camera's blind distance of the floor where no frame clears them; every later
    // subtask of the episode ended on its first steps with nothing in reach. Here
    // the ring is closed, so the way out of a sliver finds nothing either.
    let (r, world, nav) = search_from_inside_a_ring(true);
    assert!(
        has_recovery(&r.events, RecoveryKind::ClearedContacts),
        "{:?}",
        r.events
    );
    assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", r.events);
    assert_at_bed(&world, &nav);
}

#[test]
fn a_ring_the_camera_mapped_is_not_taken_back() {
    // The same ring as sensed obstacles: only the robot's own contact evidence is
    // taken back, so the robot stays inside and the search ends.
    let (r, world, _) = search_from_inside_a_ring(false);
    assert!(
        !has_recovery(&r.events, RecoveryKind::ClearedContacts),
        "{:?}",
        r.events
    );
    assert!(
        (world.pose.position() - RINGED_AT).norm() < 0.3,
        "{:?}",
        world.pose
    );
    let d = world
        .distance_to_object(BED, world.pose.position())
        .unwrap();
    assert!(d > 5.0, "{d:.2} m from the bed: {:?}", r.events);
}

#[test]
fn a_target_given_up_as_unreachable_is_tried_again_once_the_map_opens_a_way() {
    // Spurious obstacles close the door in the memory; the robot sees the bed through
    // it at once and gives it up (no way there). Then the map opens the door (as if
    // cleared by later views) and the bed is worth another try.
    let (scene, cats) = two_rooms();
    let config = NavigatorConfig::default();
    let spec = two_room_spec();
    // The robot has mapped both rooms before (every cell inside the walls known).
    let (memory, door) = closed_door_memory(&config, &scene);
    let mut nav = navigator_with_memory(&config, memory, &cats);
    let mut world = BoxWorld::new(scene, cats, Pose2::new(4.3, 2.0, 0.27)).unwrap();
    nav.next_goal(NavGoal::object("bed")).unwrap();
    let mut events = nav.take_events();
    let gave_up = |events: &[NavEvent]| {
        events.iter().any(|e| {
            matches!(
                e,
                NavEvent::Recovery {
                    kind: RecoveryKind::Unreachable,
                    target: Some(ssmg_policy::Target::Object(_)),
                    ..
                }
            )
        })
    };
    let mut opened = false;
    let end = loop {
        let obs = world.observe().unwrap();
        let out = nav.step(&obs).unwrap();
        events.extend(nav.take_events());
        world.act(&out.command).unwrap();
        if let Some(end) = out.end {
            break end;
        }
        if !opened && gave_up(&events) {
            // The memory grows as it maps: find the cells by their centres.
            let occ = nav.memory_mut().occupancy_mut();
            let now = *occ.spec();
            for &c in &door {
                let c = now.cell_of(spec.cell_center(c)).unwrap();
                occ.set_state(c, ssmg_map::CellState::Free).unwrap();
            }
            opened = true;
        }
    };
    assert!(opened, "the bed was never given up: {events:?}");
    assert!(
        events
            .iter()
            .any(|e| matches!(e, NavEvent::Stage { reason, .. }
            if matches!(reason, StageReason::RetryGivenUp { .. }))),
        "{events:?}"
    );
    assert_eq!(end, SubtaskEnd::Stopped, "{events:?}");
    assert_at_bed(&world, &nav);
}

#[test]
fn repeated_bumps_on_a_floor_the_camera_saw_stay_out_of_the_memory() {
    // A sill 7 cm high across the door: the base cannot cross it, the camera takes it
    // for floor. The bumps keep it out of this subtask's plans; the memory, which every
    // later subtask plans on, keeps the floor.
    let (mut scene, cats) = two_rooms();
    scene = scene.with_box(Vec3::new(4.8, 1.5, 0.0), Vec3::new(5.2, 2.5, 0.07), 40);
    let config = NavigatorConfig {
        step_budget: 300,
        ..NavigatorConfig::default()
    };
    let mut nav = navigator(&config, &cats, ScriptedReasoner::by_category());
    let mut world = BoxWorld::new(scene, cats, Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    let kept_out = r.events.iter().any(|e| {
        matches!(e, NavEvent::Recovery {
        kind: RecoveryKind::Bumped, detail, ..
    } if matches!(detail, RecoveryDetail::Bumped { held, .. } if *held > 0))
    });
    assert!(kept_out, "no bump kept cells out: {:?}", r.events);
    let occ = nav.memory().occupancy();
    let spec = *occ.spec();
    let sill = Point2::new(5.0, 2.0);
    // The door's cells, less the row against each frame (1.55 and 2.45 m): the
    // camera's hits on a frame's end may fall there, from where the robot stood.
    let occupied: Vec<Cell> = (0..spec.len())
        .map(|i| spec.cell_at(i))
        .filter(|&c| {
            let p = spec.cell_center(c);
            (p.x - sill.x).abs() <= 0.2
                && (p.y - sill.y).abs() <= 0.4
                && occ.state(c) == Some(ssmg_map::CellState::Occupied)
        })
        .collect();
    assert!(
        occupied.is_empty(),
        "floor cells written as obstacles: {occupied:?}"
    );
}

/// Both rooms mapped (every cell inside the walls known), the door cells
/// spuriously occupied.
fn closed_door_memory(
    config: &NavigatorConfig,
    scene: &BoxScene,
) -> (ssmg_graph::Memory, Vec<Cell>) {
    let spec = two_room_spec();
    let door: Vec<Cell> = (0..spec.len())
        .map(|i| spec.cell_at(i))
        .filter(|&c| {
            let p = spec.cell_center(c);
            (4.9..=5.1).contains(&p.x) && (1.5..=2.5).contains(&p.y)
        })
        .collect();
    let mut known: Vec<_> = (0..spec.len())
        .map(|i| spec.cell_at(i))
        .filter_map(|c| {
            let p = spec.cell_center(c);
            let inside = (-0.1..=10.1).contains(&p.x) && (-0.1..=4.1).contains(&p.y);
            let solid = scene.boxes.iter().any(|b| {
                b.max.z > 0.1
                    && (f64::from(b.min.x)..=f64::from(b.max.x)).contains(&p.x)
                    && (f64::from(b.min.y)..=f64::from(b.max.y)).contains(&p.y)
            });
            let state = if solid {
                ssmg_map::CellState::Occupied
            } else {
                ssmg_map::CellState::Free
            };
            inside.then_some((c, state))
        })
        .collect();
    known.extend(door.iter().map(|&c| (c, ssmg_map::CellState::Occupied)));
    (memory_with(config, &known), door)
}

#[test]
fn regression_a_new_subtask_falls_back_to_its_own_stage_not_the_one_the_last_subtask_ended_in() {
    // The first subtask (an absent piano) explores nothing (all is mapped) and ends
    // revisiting; it sees the bed through the door, which the memory has closed. The
    // second asks for the bed: retrieval matches it, waypoint navigation gives it up
    // (no way there). That subtask never explored or revisited; its fallback is its own
    // first choice, exploring (which hands over to revisiting when nothing is left),
    // not the stage the piano subtask ended in.
    let (scene, cats) = two_rooms();
    let config = NavigatorConfig {
        step_budget: 1500,
        ..NavigatorConfig::default()
    };
    let (memory, door) = closed_door_memory(&config, &scene);
    let mut nav = navigator_with_memory(&config, memory, &cats);
    let mut world = BoxWorld::new(scene, cats, Pose2::new(4.3, 2.0, 0.27)).unwrap();
    let piano = run(&mut nav, &mut world, NavGoal::object("piano"));
    assert_eq!(
        stages(&piano.events).last(),
        Some(&Stage::Done),
        "{:?}",
        piano.events
    );
    assert!(
        stages(&piano.events).contains(&Stage::Revisiting),
        "{:?}",
        piano.events
    );
    assert!(
        nav.memory().objects_of_category("bed").next().is_some(),
        "the bed was never seen"
    );
    // Keep the door shut whatever the camera saw through it.
    let occ = nav.memory_mut().occupancy_mut();
    let now = *occ.spec();
    for &c in &door {
        let c = now.cell_of(two_room_spec().cell_center(c)).unwrap();
        occ.set_state(c, ssmg_map::CellState::Occupied).unwrap();
    }
    nav.next_goal(NavGoal::object("bed")).unwrap();
    let mut events = nav.take_events();
    for _ in 0..100 {
        let obs = world.observe().unwrap();
        let out = nav.step(&obs).unwrap();
        events.extend(nav.take_events());
        world.act(&out.command).unwrap();
        if out.end.is_some() {
            break;
        }
    }
    let after_give_up = events
        .iter()
        .skip_while(|e| {
            !matches!(
                e,
                NavEvent::Stage {
                    reason: StageReason::GaveUp { .. },
                    ..
                }
            )
        })
        .find_map(|e| match e {
            NavEvent::Stage { to, .. } => Some(*to),
            _ => None,
        });
    assert_eq!(after_give_up, Some(Stage::Exploring), "{events:?}");
}

/// A scripted reasoner that scores nodes in batches of `limit` and records each
/// batch's size.
struct Batching {
    inner: ScriptedReasoner,
    limit: usize,
    batches: std::sync::Arc<std::sync::Mutex<Vec<usize>>>,
    verifications: std::sync::Arc<std::sync::Mutex<Vec<usize>>>,
}

impl ssmg_vlm::Reasoner for Batching {
    fn node_belief(
        &mut self,
        goal: &ssmg_vlm::Goal,
        node: &ssmg_vlm::NodeContext,
    ) -> Result<ssmg_vlm::Belief, ssmg_vlm::VlmError> {
        self.batches.lock().unwrap().push(1);
        self.inner.node_belief(goal, node)
    }
    fn node_beliefs(
        &mut self,
        goal: &ssmg_vlm::Goal,
        nodes: &[ssmg_vlm::NodeContext],
    ) -> Vec<Result<ssmg_vlm::Belief, ssmg_vlm::VlmError>> {
        self.batches.lock().unwrap().push(nodes.len());
        nodes
            .iter()
            .map(|n| self.inner.node_belief(goal, n))
            .collect()
    }
    fn verify(
        &mut self,
        goal: &ssmg_vlm::Goal,
        candidate: &ssmg_vlm::CandidateContext,
    ) -> Result<ssmg_vlm::Verification, ssmg_vlm::VlmError> {
        self.verifications.lock().unwrap().push(1);
        self.inner.verify(goal, candidate)
    }
    fn verify_many(
        &mut self,
        goal: &ssmg_vlm::Goal,
        candidates: &[ssmg_vlm::CandidateContext],
    ) -> Vec<Result<ssmg_vlm::Verification, ssmg_vlm::VlmError>> {
        self.verifications.lock().unwrap().push(candidates.len());
        candidates
            .iter()
            .map(|c| self.inner.verify(goal, c))
            .collect()
    }
    fn batch_limit(&self) -> usize {
        self.limit
    }
}

/// A navigator on the two-room plan with the long-horizon planner.
fn two_room_navigator(config: &NavigatorConfig, models: Models) -> Navigator {
    two_room_navigator_driven_by(config, models, Box::new(DiscreteController::default()))
}

/// [`two_room_navigator`] with another controller.
fn two_room_navigator_driven_by(
    config: &NavigatorConfig,
    models: Models,
    controller: Box<dyn Controller + Send>,
) -> Navigator {
    Navigator::new(
        config.clone(),
        two_room_spec(),
        models,
        controller,
        Box::new(LongHorizon::default()),
    )
    .unwrap()
}

/// The (node, value bits) of the belief events whose source passes `keep`.
fn belief_values(
    events: &[NavEvent],
    keep: impl Fn(Option<ssmg_vlm::Source>) -> bool,
) -> Vec<(u32, u64)> {
    events
        .iter()
        .filter_map(|e| match e {
            NavEvent::Belief {
                node,
                value,
                source,
                ..
            } if keep(*source) => Some((node.0, value.to_bits())),
            _ => None,
        })
        .collect()
}

/// The absent piano, explored for and revisited, with beliefs in batches of `limit`:
/// the run's belief events (node, value) and the questions it asked, by kind.
fn piano_with_batches(limit: usize) -> (Vec<(u32, u64)>, ssmg_policy::Questions, Vec<usize>) {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let batches = std::sync::Arc::default();
    let mut m = models(&cats, ScriptedReasoner::by_category());
    m.reasoner = Box::new(Batching {
        inner: ScriptedReasoner::by_category(),
        limit,
        batches: std::sync::Arc::clone(&batches),
        verifications: std::sync::Arc::default(),
    });
    let config = NavigatorConfig {
        step_budget: 2000,
        ..NavigatorConfig::default()
    };
    let mut nav = two_room_navigator(&config, m);
    let r = run(&mut nav, &mut world, NavGoal::object("piano"));
    assert_eq!(r.end, SubtaskEnd::Stopped);
    let beliefs = belief_values(&r.events, |_| true);
    let sizes = batches.lock().unwrap().clone();
    (beliefs, nav.questions(), sizes)
}

#[test]
fn belief_batches_cost_one_question_each_and_give_the_per_node_beliefs() {
    let (single, q1, sizes1) = piano_with_batches(1);
    let nodes = single.len();
    assert!(nodes >= 3, "too few nodes to batch: {single:?}");
    assert_eq!(q1.beliefs as usize, nodes);
    assert!(sizes1.iter().all(|&s| s == 1));
    let (batched, q3, sizes3) = piano_with_batches(3);
    assert_eq!(batched, single, "batching changed a belief or the run");
    assert!(sizes3.iter().all(|&s| (1..=3).contains(&s)), "{sizes3:?}");
    assert_eq!(sizes3.iter().sum::<usize>(), nodes);
    assert_eq!(q3.beliefs as usize, sizes3.len());
    assert!(q3.beliefs < q1.beliefs, "{q3:?} vs {q1:?}");
    assert_eq!(q3.verifications, q1.verifications);
}

/// A `by_category` reasoner that counts the questions it is asked.
fn counting_reasoner() -> (
    ScriptedReasoner,
    std::sync::Arc<std::sync::atomic::AtomicU32>,
) {
    use std::sync::atomic::{AtomicU32, Ordering};
    let asked = std::sync::Arc::new(AtomicU32::new(0));
    let mut inner = ScriptedReasoner::by_category();
    let (a, b) = (std::sync::Arc::clone(&asked), std::sync::Arc::clone(&asked));
    let mut verify = std::mem::replace(&mut inner.verify, Box::new(|_, _| unreachable!()));
    let mut belief = std::mem::replace(&mut inner.belief, Box::new(|_, _| unreachable!()));
    inner.verify = Box::new(move |g, c| {
        a.fetch_add(1, Ordering::SeqCst);
        verify(g, c)
    });
    inner.belief = Box::new(move |g, n| {
        b.fetch_add(1, Ordering::SeqCst);
        belief(g, n)
    });
    (inner, asked)
}

#[test]
fn a_spent_question_budget_falls_back_to_the_detector_and_the_value_map_and_goes_on() {
    use std::sync::atomic::Ordering;
    // No questions at all: the bed is taken on the detector's word and reached.
    let (reasoner, asked) = counting_reasoner();
    let config = NavigatorConfig {
        vlm_budget: Some(0),
        ..NavigatorConfig::default()
    };
    let (mut world, mut nav) = start(&config, reasoner);
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(r.end, SubtaskEnd::Stopped);
    assert_at_bed(&world, &nav);
    assert_eq!(asked.load(Ordering::SeqCst), 0);
    assert_eq!(
        (nav.reasoner_calls(), nav.questions().refused > 0),
        (0, true)
    );
    let spent = r
        .events
        .iter()
        .filter(|e| {
            matches!(
                e,
                NavEvent::Recovery {
                    kind: RecoveryKind::VlmBudgetSpent,
                    ..
                }
            )
        })
        .count();
    assert_eq!(spent, 1, "reported once per subtask");
    // Two questions for the absent piano: the rest of the revisit plan comes from the
    // value map, and the subtask ends by revisiting, not early.
    let (reasoner, asked) = counting_reasoner();
    let config = NavigatorConfig {
        vlm_budget: Some(2),
        step_budget: 2000,
        ..NavigatorConfig::default()
    };
    let (mut world, mut nav) = start(&config, reasoner);
    let r = run(&mut nav, &mut world, NavGoal::object("piano"));
    assert_eq!(r.end, SubtaskEnd::Stopped);
    assert_eq!(stages(&r.events).last(), Some(&Stage::Done));
    assert!(r.events.iter().any(|e| matches!(
        e,
        NavEvent::Stage {
            reason: StageReason::RevisitedAll,
            ..
        }
    )));
    assert_eq!(asked.load(Ordering::SeqCst), 2);
    assert_eq!(nav.reasoner_calls(), 2);
    let fallbacks = r
        .events
        .iter()
        .filter(|e| matches!(e, NavEvent::Belief { source: None, .. }))
        .count();
    assert!(fallbacks >= 1, "{:?}", r.events);
    // The next subtask has its own budget.
    nav.next_goal(NavGoal::object("bed")).unwrap();
    assert_eq!(nav.reasoner_calls(), 0);
    assert_eq!(nav.questions(), ssmg_policy::Questions::default());
}

/// Two searches for the absent piano in a row, by a robot whose detector sees nothing
/// and whose prompts carry no picture: each node's prompt stays as it was (no objects,
/// no captions), so the second search may reuse what the first was told.
fn piano_twice(reuse_beliefs: bool) -> (Run, ssmg_policy::Questions, Run, ssmg_policy::Questions) {
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let (reasoner, _) = counting_reasoner();
    let mut m = models(&cats, reasoner);
    m.detector = Box::new(IdDetector {
        max_range_m: 0.01,
        ..IdDetector::new(cats.clone())
    });
    let config = NavigatorConfig {
        step_budget: 2000,
        node_pictures: false,
        reuse_beliefs,
        ..NavigatorConfig::default()
    };
    let mut nav = two_room_navigator(&config, m);
    let first = run(&mut nav, &mut world, NavGoal::object("piano"));
    let q1 = nav.questions();
    let second = run(&mut nav, &mut world, NavGoal::object("piano"));
    (first, q1, second, nav.questions())
}

#[test]
fn an_unchanged_node_costs_no_question_when_the_same_goal_comes_again() {
    let (first, q1, second, q2) = piano_twice(true);
    assert_eq!(
        (first.end, second.end),
        (SubtaskEnd::Stopped, SubtaskEnd::Stopped)
    );
    assert!(q1.beliefs > 0, "{q1:?}");
    // Within the first subtask a belief is reused only by a plan made again there
    // (after the robot took its bumps back), on nodes unchanged since.
    assert!(
        q1.reused == 0 || has_recovery(&first.events, RecoveryKind::ClearedContacts),
        "{q1:?}"
    );
    assert!(q2.reused > 0, "nothing reused: {q2:?}");
    assert!(q2.beliefs < q1.beliefs, "{q2:?} vs {q1:?}");
    // A reused belief is reported as such, with the value the model gave.
    let told: BTreeMap<u32, u64> = belief_values(&first.events, |_| true).into_iter().collect();
    let reused = belief_values(&second.events, |s| s == Some(ssmg_vlm::Source::Cache));
    assert_eq!(reused.len(), q2.reused as usize);
    assert!(reused.iter().all(|(n, v)| told.get(n) == Some(v)));
    // Without reuse the same sequence asks again.
    let (_, _, _, q2) = piano_twice(false);
    assert_eq!(q2.reused, 0);
    assert!(q2.beliefs > 0);
}

/// Turns left, then right, then left: a robot that wiggles in place whatever it is
/// told, as one did on a real map when its lookahead point flipped from side to side.
struct Wiggle(bool);

impl Controller for Wiggle {
    fn command(&mut self, _base: &Pose2, _lookahead: Point2<f64>) -> Command {
        self.0 = !self.0;
        Command::Discrete(if self.0 {
            ssmg_policy::Action::TurnLeft
        } else {
            ssmg_policy::Action::TurnRight
        })
    }
}

#[test]
fn regression_a_robot_wiggling_in_place_between_targets_gave_none_up_for_the_whole_budget() {
    // The per-target progress check is switched off (it restarts whenever the target
    // changes, which is how a robot turning back and forth between two frontiers kept
    // all 500 steps of a subtask without moving): the pinned watch alone must fire.
    let (scene, cats) = two_rooms();
    let config = NavigatorConfig {
        stuck_steps: 100_000,
        step_budget: 300,
        ..NavigatorConfig::default()
    };
    let mut nav = two_room_navigator_driven_by(
        &config,
        models(&cats, ScriptedReasoner::by_category()),
        Box::new(Wiggle(false)),
    );
    let mut world = BoxWorld::new(scene, cats, Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    let pinned: Vec<u32> = r
        .events
        .iter()
        .filter_map(|e| match e {
            NavEvent::Recovery {
                step,
                kind: RecoveryKind::Stuck,
                detail: RecoveryDetail::Pinned { steps, .. },
                ..
            } => {
                assert_eq!(*steps, 40, "{e:?}");
                Some(*step)
            }
            _ => None,
        })
        .collect();
    assert!(!pinned.is_empty(), "never found pinned: {:?}", r.events);
    // Steps toward targets count, not the spin of the first look around.
    assert!(
        pinned[0] <= 40 + 12 + 2,
        "first found pinned at step {}",
        pinned[0]
    );
    assert!(
        (world.pose.position() - Point2::new(1.5, 1.0)).norm() < 0.01,
        "the wiggling robot moved"
    );
}

/// Forward, forward, a turn left and one back, over and over, whatever it is told.
struct BumpAndLook(usize);

impl Controller for BumpAndLook {
    fn command(&mut self, _base: &Pose2, _lookahead: Point2<f64>) -> Command {
        self.0 += 1;
        Command::Discrete(match self.0 % 4 {
            1 | 2 => ssmg_policy::Action::Forward,
            3 => ssmg_policy::Action::TurnLeft,
            _ => ssmg_policy::Action::TurnRight,
        })
    }
}

#[test]
fn regression_bumps_with_turns_between_them_never_kept_what_the_robot_hit_out_of_plans() {
    // A sill 7 cm high across the door, seen from afar (the camera takes it for floor).
    // The robot drives up to it, bumps twice, turns away and back, bumps twice...: the count of
    // bumps in a row restarted at every turn, so the third bump, which keeps cells
    // seen free out of plans, never came.
    let (mut scene, cats) = two_rooms();
    scene = scene.with_box(Vec3::new(4.8, 1.5, 0.0), Vec3::new(5.2, 2.5, 0.07), 40);
    let config = NavigatorConfig {
        step_budget: 80,
        ..NavigatorConfig::default()
    };
    let mut nav = two_room_navigator_driven_by(
        &config,
        models(&cats, ScriptedReasoner::by_category()),
        Box::new(BumpAndLook(0)),
    );
    let mut world = BoxWorld::new(scene, cats, Pose2::new(1.5, 2.0, 0.0)).unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    let rows: Vec<(u32, usize)> = r
        .events
        .iter()
        .filter_map(|e| match e {
            NavEvent::Recovery {
                kind: RecoveryKind::Bumped,
                detail: RecoveryDetail::Bumped { in_a_row, held, .. },
                ..
            } => Some((*in_a_row, *held)),
            _ => None,
        })
        .collect();
    assert!(
        rows.iter().any(|&(n, held)| n >= 3 && held > 0),
        "no bump kept cells out: {rows:?}"
    );
    assert!(
        world.pose.x_m < 4.8,
        "the robot crossed the sill: {:?}",
        world.pose
    );
}

fn stairs(a: (usize, f64, f64), b: (usize, f64, f64)) -> FloorLinkInfo {
    FloorLinkInfo {
        link: FloorLink {
            a: FloorPoint::new(a.0, Point2::new(a.1, a.2)),
            b: FloorPoint::new(b.0, Point2::new(b.1, b.2)),
            cost_m: 5.0,
        },
        steps: 20,
    }
}

#[test]
fn links_between_floors_are_validated_and_every_floor_has_a_memory_to_save() {
    let (_, mut nav) = start(&NavigatorConfig::default(), ScriptedReasoner::by_category());
    assert!(
        nav.set_floor_links(vec![stairs((0, 1.0, 1.0), (0, 2.0, 2.0))])
            .is_err()
    );
    let bad_cost = FloorLinkInfo {
        link: FloorLink {
            cost_m: f64::NAN,
            ..stairs((0, 1.0, 1.0), (1, 2.0, 2.0)).link
        },
        steps: 20,
    };
    assert!(nav.set_floor_links(vec![bad_cost]).is_err());
    nav.set_floor_links(vec![stairs((0, 1.0, 1.0), (2, 2.0, 2.0))])
        .unwrap();
    assert_eq!(nav.floor(), 0);
    let floors = nav.floor_memories().unwrap();
    assert_eq!(floors.floors().len(), 3);
    assert_eq!(floors.graph().links().len(), 1);
}

#[test]
fn a_base_that_will_not_take_the_link_gives_the_floor_up_after_three_tries() {
    // The box world knows of one floor; the navigator is told of stairs in the left
    // room to a floor 1 it can never reach. Floor 0 explored without a piano, the robot
    // heads for floor 1 before revisiting; three refusals give that floor up, and the
    // search of floor 0 goes on to its end.
    let (mut world, mut nav) = start(
        &NavigatorConfig {
            step_budget: 2000,
            ..NavigatorConfig::default()
        },
        ScriptedReasoner::by_category(),
    );
    nav.set_floor_links(vec![stairs((0, 2.5, 2.0), (1, 1.0, 1.0))])
        .unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("piano"));
    assert_eq!(r.end, SubtaskEnd::Stopped);
    let reasons: Vec<&StageReason> = r
        .events
        .iter()
        .filter_map(|e| match e {
            NavEvent::Stage { reason, .. } => Some(reason),
            _ => None,
        })
        .collect();
    let at = |want: &StageReason| reasons.iter().position(|r| *r == want);
    let explored = at(&StageReason::FloorExplored { floor: 0, next: 1 });
    let out_of_reach = at(&StageReason::FloorOutOfReach { floor: 1 });
    assert!(explored.is_some() && out_of_reach > explored, "{reasons:?}");
    assert!(
        reasons[out_of_reach.unwrap()..].contains(&&StageReason::ExploredNoMatch),
        "floor 0 is revisited after floor 1 is given up: {reasons:?}"
    );
    assert_eq!(
        reasons.last(),
        Some(&&StageReason::RevisitedAll),
        "{reasons:?}"
    );
    assert!(r.events.iter().any(|e| matches!(
        e,
        NavEvent::Recovery {
            detail: RecoveryDetail::LinkRefused { times: 3 },
            ..
        }
    )));
    assert!(r.steps < 2000);
}

#[test]
fn a_navigator_resumes_from_a_file_of_several_floors_and_uses_each_floors_memory() {
    let config = NavigatorConfig::default();
    let (mut world, mut nav) = start(&config, ScriptedReasoner::by_category());
    let found = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(found.end, SubtaskEnd::Stopped);
    let downstairs = nav.memory().clone();
    let empty = ssmg_graph::Memory::new(two_room_spec(), config.memory.clone()).unwrap();
    let link = stairs((0, 2.5, 2.0), (1, 1.0, 1.0));
    let graph = ssmg_plan::FloorGraph::new(3, vec![link.link]).unwrap();
    let file =
        ssmg_graph::FloorMemories::new(vec![downstairs.clone(), empty.clone(), empty], graph)
            .unwrap()
            .to_bytes()
            .unwrap();
    let resume = |floor: usize| {
        let (_, cats) = two_rooms();
        Navigator::with_floor_memories(
            config.clone(),
            ssmg_graph::FloorMemories::from_bytes(&file).unwrap(),
            floor,
            models(&cats, ScriptedReasoner::by_category()),
            Box::new(DiscreteController::default()),
            Box::new(LongHorizon::default()),
        )
    };
    // On floor 1: floor 0's memory is kept aside, floor 2 (never seen) is not visited.
    let mut upstairs = resume(1).unwrap();
    assert_eq!(upstairs.floor(), 1);
    assert_eq!(
        upstairs.floor_memory(0).unwrap().objects(),
        downstairs.objects()
    );
    assert!(upstairs.floor_memory(2).is_none());
    // Links that name only floors 0 and 1 drop no floor of the file.
    upstairs.set_floor_links(vec![link]).unwrap();
    let saved = upstairs.floor_memories().unwrap();
    assert_eq!(saved.floors().len(), 3);
    let loaded = ssmg_graph::FloorMemories::from_bytes(&file).unwrap();
    for (a, b) in saved.floors().iter().zip(loaded.floors()) {
        assert_eq!(a.objects(), b.objects());
        assert!(a.occupancy().log_odds_data() == b.occupancy().log_odds_data());
    }
    assert_eq!(saved.graph(), loaded.graph());
    // A floor the building does not have is refused by name.
    let e = resume(3).map_or_else(|e| e.to_string(), |_| String::new());
    assert!(e.contains("floor 3 of a building of 3 floors"), "{e}");
    // On floor 0 again: the bed is in memory, and retrieval goes straight to it.
    let mut again = resume(0).unwrap();
    again.set_floor_links(vec![link]).unwrap();
    let (scene, cats) = two_rooms();
    let mut world = BoxWorld::new(scene, cats, Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let r = run(&mut again, &mut world, NavGoal::object("bed"));
    assert_eq!(r.end, SubtaskEnd::Stopped);
    assert!(
        r.events.iter().any(|e| matches!(
            e,
            NavEvent::Stage {
                reason: StageReason::MemoryMatch { .. },
                ..
            }
        )),
        "{:?}",
        r.events
    );
    assert!(
        r.steps < found.steps,
        "{} steps resumed, {} at first",
        r.steps,
        found.steps
    );
    assert_at_bed(&world, &again);
}

const DECOY_BED: u32 = 22;

/// The two rooms with a second bed in the left room, the first the robot sees.
fn two_rooms_with_a_decoy() -> (BoxWorld, BTreeMap<u32, String>) {
    let (scene, mut cats) = two_rooms();
    let scene = scene.with_box(
        Vec3::new(3.0, 3.0, 0.0),
        Vec3::new(3.9, 3.8, 0.6),
        DECOY_BED,
    );
    cats.insert(DECOY_BED, "bed".to_owned());
    let world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    (world, cats)
}

/// Says yes to every bed, except that the first candidate it is ever asked about gets
/// `later` after its first verdict (a yes): a verifier's one wrong verdict.
fn wrong_once(later: fn() -> Result<Verification, VlmError>) -> ScriptedReasoner {
    let mut first: Option<u64> = None;
    let mut asked = 0;
    ScriptedReasoner {
        verify: Box::new(move |_, c| {
            let decoy = *first.get_or_insert(c.object_id) == c.object_id;
            if decoy {
                asked += 1;
                if asked > 1 {
                    return later();
                }
            }
            Ok(Verification {
                is_target: c.class == "bed",
                confidence: 0.9,
                source: Source::Model,
            })
        }),
        ..ScriptedReasoner::by_category()
    }
}

// The shape `wrong_once` takes: a verdict or a failure.
#[allow(clippy::unnecessary_wraps)]
fn no() -> Result<Verification, VlmError> {
    Ok(Verification {
        is_target: false,
        confidence: 0.9,
        source: Source::Model,
    })
}

fn stop_reasons(events: &[NavEvent]) -> Vec<&'static str> {
    events
        .iter()
        .filter_map(|e| match e {
            NavEvent::Stage { reason, .. } => Some(reason.tag()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_stop_waits_for_a_second_yes_so_one_wrong_verdict_does_not_end_the_subtask() {
    for stop_rule in [StopRule::FirstYes, StopRule::SecondYes] {
        let (mut world, cats) = two_rooms_with_a_decoy();
        let config = NavigatorConfig {
            experimental: ssmg_policy::Experimental {
                stop_rule,
                ..ssmg_policy::Experimental::default()
            },
            step_budget: 1500,
            ..NavigatorConfig::default()
        };
        let mut nav = navigator(&config, &cats, wrong_once(no));
        let r = run(&mut nav, &mut world, NavGoal::object("bed"));
        assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", stop_reasons(&r.events));
        let reasons = stop_reasons(&r.events);
        let here = world.pose.position();
        let at = |id| world.distance_to_object(id, here).unwrap() <= 1.0;
        if stop_rule == StopRule::SecondYes {
            assert!(reasons.contains(&"not_confirmed"), "{reasons:?}");
            assert!(at(BED) && !at(DECOY_BED), "stopped at {here:?}");
        } else {
            assert!(!reasons.contains(&"not_confirmed"), "{reasons:?}");
            assert!(at(DECOY_BED), "stopped at {here:?}");
        }
    }
}

#[test]
fn a_confirmation_the_reasoner_fails_to_give_leaves_the_first_verdict_standing() {
    let (mut world, cats) = two_rooms_with_a_decoy();
    let mut nav = navigator(
        &NavigatorConfig::default(),
        &cats,
        wrong_once(|| Err(VlmError::Transport("down".into()))),
    );
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    assert_eq!(r.end, SubtaskEnd::Stopped);
    assert!(has_recovery(&r.events, RecoveryKind::ReasonerFailed));
    let here = world.pose.position();
    assert!(world.distance_to_object(DECOY_BED, here).unwrap() <= 1.0);
    assert!(!stop_reasons(&r.events).contains(&"not_confirmed"));
}

/// A room 12 x 8 m, the robot shut in a pen of low walls (0.45 m, below the camera,
/// so it sees over them) from (0.5, 3) to (2.5, 5), and sixteen beds in the room
/// outside: each is seen, verified, and out of reach.
fn penned_in_among_beds() -> (BoxWorld, BTreeMap<u32, String>) {
    let mut scene = BoxScene::room(12.0, 8.0, 2.5, 0.1);
    for (i, (x0, y0, x1, y1)) in [
        (0.5, 3.0, 2.5, 3.0),
        (0.5, 5.0, 2.5, 5.0),
        (0.5, 3.0, 0.5, 5.0),
        (2.5, 3.0, 2.5, 5.0),
    ]
    .into_iter()
    .enumerate()
    {
        let (a, mut b) = wall(x0, y0, x1, y1);
        b.z = 0.45;
        scene = scene.with_box(a, b, 10 + u32::try_from(i).unwrap());
    }
    let mut cats = BTreeMap::new();
    let beds = [1.6, 3.2, 4.8, 6.4]
        .into_iter()
        .flat_map(|y| [5.0, 6.2, 7.4, 8.6].map(|x| (x, y)));
    for ((x, y), id) in beds.zip(30..) {
        scene = scene.with_box(
            Vec3::new(x - 0.25, y - 0.25, 0.0),
            Vec3::new(x + 0.25, y + 0.25, 0.6),
            id,
        );
        cats.insert(id, "bed".to_owned());
    }
    let world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 4.0, 0.0)).unwrap();
    (world, cats)
}

#[test]
fn regression_targets_given_up_faster_than_a_step_settles_no_longer_end_the_subtask() {
    // A robot shut in: its floor explored at once, every bed it had seen was judged
    // before it would leave for the floor above, each a yes and out of reach. That
    // took more stage changes than a step allows, and the fallback was a stop: the
    // subtask ended on its first steps.
    let (mut world, cats) = penned_in_among_beds();
    let config = NavigatorConfig {
        step_budget: 300,
        ..NavigatorConfig::default()
    };
    let mut nav = navigator(&config, &cats, ScriptedReasoner::by_category());
    nav.set_floor_links(vec![stairs((0, 10.5, 4.0), (1, 1.0, 1.0))])
        .unwrap();
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    let step_of = |e: &NavEvent| match e {
        NavEvent::Stage { step, .. } | NavEvent::Recovery { step, .. } => Some(*step),
        _ => None,
    };
    let unsettled_at = r
        .events
        .iter()
        .find(|e| {
            matches!(
                e,
                NavEvent::Recovery {
                    detail: RecoveryDetail::Unsettled,
                    ..
                }
            )
        })
        .and_then(step_of)
        .expect("the scene no longer provokes it");
    // The search goes on from the next step, to its own end.
    assert!(
        r.events
            .iter()
            .filter_map(step_of)
            .any(|step| step > unsettled_at),
        "ended at step {unsettled_at}: {:?}",
        stop_reasons(&r.events)
    );
    assert_ne!(stop_reasons(&r.events).last(), Some(&"stopped"));
}

/// Steps forward whatever the lookahead: a controller whose steps clip what it passes.
struct AlwaysForward;

impl Controller for AlwaysForward {
    fn command(&mut self, _base: &Pose2, _lookahead: Point2<f64>) -> Command {
        Command::Discrete(ssmg_policy::Action::Forward)
    }
}

#[test]
fn regression_a_forward_step_refused_beside_a_wall_the_map_shows_was_sent_again_and_again() {
    // A controller that steps forward whatever the lookahead drives the robot into
    // the wall between the rooms, where the step is refused. The navigator sent the
    // same step again (three in a row keep the cells beside the robot out of plans;
    // on a willow map, enough of them closed every way out). A step refused where
    // the robot stands is now taken a turn away.
    let (scene, cats) = two_rooms();
    let config = NavigatorConfig {
        step_budget: 40,
        spin_turns: 0,
        ..NavigatorConfig::default()
    };
    let mut nav = two_room_navigator_driven_by(
        &config,
        models(&cats, ScriptedReasoner::by_category()),
        Box::new(AlwaysForward),
    );
    let start = Pose2::new(2.5, 0.5, 0.3);
    let mut world = BoxWorld::new(scene, cats, start).unwrap();
    nav.next_goal(NavGoal::object("bed")).unwrap();
    // (pose before, command, pose after) of every step.
    let mut sent: Vec<(Pose2, Command, Pose2)> = Vec::new();
    for _ in 0..20 {
        let obs = world.observe().unwrap();
        let out = nav.step(&obs).unwrap();
        let before = world.pose;
        world.act(&out.command).unwrap();
        sent.push((before, out.command, world.pose));
        if out.end.is_some() {
            break;
        }
    }
    let forward = Command::Discrete(ssmg_policy::Action::Forward);
    let repeated = sent.windows(2).any(|w| {
        let refused = w[0].1 == forward && w[0].0 == w[0].2;
        refused && w[1].1 == forward && w[1].0 == w[0].0
    });
    assert!(!repeated, "a refused step was sent again: {sent:?}");
    assert!(world.refused_moves >= 1, "no step was refused: {sent:?}");
    let moved = world
        .trajectory
        .iter()
        .map(|p| (p.position() - start.position()).norm())
        .fold(0.0, f64::max);
    assert!(moved > 0.2, "the robot never left the wall: {sent:?}");
}

/// Questions about each candidate, by its captions as asked.
type AskedOn = std::sync::Arc<std::sync::Mutex<BTreeMap<(u64, String), usize>>>;

/// A reasoner that says no to every candidate, counting the questions, and tells the
/// navigator what its verdicts read.
struct SaysNo {
    input: VerdictInput,
    asked: AskedOn,
}

impl ssmg_vlm::Reasoner for SaysNo {
    fn node_belief(
        &mut self,
        _goal: &ssmg_vlm::Goal,
        _node: &ssmg_vlm::NodeContext,
    ) -> Result<ssmg_vlm::Belief, VlmError> {
        Err(VlmError::NoModel)
    }
    fn verify(
        &mut self,
        _goal: &ssmg_vlm::Goal,
        c: &ssmg_vlm::CandidateContext,
    ) -> Result<Verification, VlmError> {
        let captions: Vec<&str> = c.views.iter().map(|v| v.caption.as_str()).collect();
        *self
            .asked
            .lock()
            .unwrap()
            .entry((c.object_id, captions.join("|")))
            .or_default() += 1;
        Ok(Verification {
            is_target: false,
            confidence: 0.9,
            source: Source::Model,
        })
    }
    fn verdict_input(&self) -> VerdictInput {
        self.input
    }
}

#[test]
fn a_reasoner_that_reads_captions_is_asked_again_only_when_a_caption_changes() {
    // Steps that see the decoy bed keep better-scored views of it, most with the
    // captions it had: a reasoner that reads the views is asked about it again each
    // time, one that reads only the captions once per list of captions.
    let asked = |input: VerdictInput| {
        let (mut world, cats) = two_rooms_with_a_decoy();
        let asked = std::sync::Arc::new(std::sync::Mutex::new(BTreeMap::new()));
        let reasoner = SaysNo {
            input,
            asked: asked.clone(),
        };
        // Asked again at every change, as this test is about what counts as one.
        let config = NavigatorConfig {
            step_budget: 60,
            reverify_after_steps: 0,
            ..NavigatorConfig::default()
        };
        let mut nav = two_room_navigator(&config, ssmg_policy::testing::id_models(&cats, reasoner));
        run(&mut nav, &mut world, NavGoal::object("bed"));
        asked.lock().unwrap().clone()
    };
    let views = asked(VerdictInput::Views);
    let captions = asked(VerdictInput::Captions);
    assert!(!captions.is_empty(), "no candidate was asked about");
    assert!(
        captions.values().all(|&n| n == 1),
        "asked again on the same captions: {captions:?}"
    );
    assert!(
        views.values().any(|&n| n > 1),
        "a reasoner of views was never asked again on the same captions: {views:?}"
    );
}

#[test]
fn a_candidate_judged_while_exploring_is_asked_again_only_after_the_set_steps() {
    // The decoy bed gains views nearly every step it is in sight, and a reasoner of
    // views has to be asked again at each: with a wait of ten steps its verdicts
    // come at least ten steps apart; without one, closer.
    let gaps = |wait: u32| {
        let (mut world, cats) = two_rooms_with_a_decoy();
        let reasoner = SaysNo {
            input: VerdictInput::Views,
            asked: std::sync::Arc::new(std::sync::Mutex::new(BTreeMap::new())),
        };
        let config = NavigatorConfig {
            step_budget: 80,
            reverify_after_steps: wait,
            ..NavigatorConfig::default()
        };
        let mut nav = two_room_navigator(&config, ssmg_policy::testing::id_models(&cats, reasoner));
        let r = run(&mut nav, &mut world, NavGoal::object("bed"));
        let mut last: BTreeMap<ObjectId, u32> = BTreeMap::new();
        let mut gaps = Vec::new();
        for e in &r.events {
            if let NavEvent::Verification { step, object, .. } = e
                && let Some(before) = last.insert(*object, *step)
            {
                gaps.push(step - before);
            }
        }
        gaps
    };
    let waited = gaps(10);
    let eager = gaps(0);
    assert!(
        eager.iter().any(|&g| g < 10),
        "without a wait, no verdict came within ten steps of the last: {eager:?}"
    );
    assert!(!waited.is_empty(), "the decoy was never judged twice");
    assert!(
        waited.iter().all(|&g| g >= 10),
        "a verdict came sooner than ten steps after the last: {waited:?}"
    );
    assert!(waited.len() < eager.len(), "{waited:?} against {eager:?}");
}

#[test]
fn a_question_after_a_wait_sees_the_views_the_candidate_held_while_it_waited() {
    // The decoy bed gains and loses kept views as the robot moves. With a wait of ten
    // steps, the question that ends a wait sees every view the bed held at the steps
    // of the wait it was waiting at (up to a prompt's worth), not only those it holds
    // then.
    type View = (String, Option<Vec<u8>>, u32);
    let asked = std::sync::Arc::new(std::sync::Mutex::new(Vec::<(u64, Vec<View>)>::new()));
    let log = asked.clone();
    let reasoner = ScriptedReasoner {
        verify: Box::new(move |_, c| {
            let views = c
                .views
                .iter()
                .map(|v| (v.caption.clone(), v.image_png.clone(), v.score.to_bits()));
            log.lock().unwrap().push((c.object_id, views.collect()));
            Ok(Verification {
                is_target: false,
                confidence: 0.9,
                source: Source::Model,
            })
        }),
        ..ScriptedReasoner::by_category()
    };
    let (mut world, cats) = two_rooms_with_a_decoy();
    let config = NavigatorConfig {
        step_budget: 120,
        reverify_after_steps: 10,
        ..NavigatorConfig::default()
    };
    let mut nav = two_room_navigator(&config, ssmg_policy::testing::id_models(&cats, reasoner));
    nav.next_goal(NavGoal::object("bed")).unwrap();
    let views_of = |nav: &Navigator, id: u64| -> Vec<View> {
        nav.memory()
            .objects()
            .iter()
            .find(|o| u64::from(o.id().0) == id)
            .map(|o| {
                o.views()
                    .iter()
                    .map(|v| (v.caption.clone(), v.image_png.clone(), v.score.to_bits()))
                    .collect()
            })
            .unwrap_or_default()
    };
    // Per candidate asked about: its own views when last asked, and those it held
    // since at the exploring steps its views were not those (it was waiting then).
    let mut last: BTreeMap<u64, Vec<View>> = BTreeMap::new();
    let mut held: BTreeMap<u64, Vec<View>> = BTreeMap::new();
    let (mut checked, mut gained) = (0, 0);
    loop {
        let before = asked.lock().unwrap().len();
        let exploring = nav.stage() == Stage::Exploring;
        let obs = world.observe().unwrap();
        let out = nav.step(&obs).unwrap();
        let questions: Vec<(u64, Vec<View>)> = asked.lock().unwrap()[before..].to_vec();
        for (id, views) in &questions {
            if let Some(h) = held.get(id)
                && h.len() <= 8
            {
                for v in h {
                    assert!(
                        views.contains(v),
                        "object {id} at step {}: {v:?} held, not asked on",
                        nav.steps()
                    );
                }
                checked += 1;
                gained += usize::from(h.iter().any(|v| !views_of(&nav, *id).contains(v)));
            }
            held.insert(*id, Vec::new());
            last.insert(*id, views_of(&nav, *id));
        }
        let asked_now: Vec<u64> = questions.iter().map(|q| q.0).collect();
        if exploring && nav.stage() == Stage::Exploring {
            for (id, h) in &mut held {
                let now = views_of(&nav, *id);
                if asked_now.contains(id) || last.get(id) == Some(&now) {
                    continue;
                }
                for v in now {
                    if !h.contains(&v) {
                        h.push(v);
                    }
                }
            }
        }
        if out.end.is_some() {
            break;
        }
        world.act(&out.command).unwrap();
    }
    assert!(checked > 0, "no question ended a wait");
    assert!(gained > 0, "no question saw a view its candidate had lost");
}

#[test]
fn regression_a_candidate_whose_second_look_waited_was_never_judged_again_before_the_search_ended()
{
    // The first verdict on each object is no, later ones tell the truth; with a wait
    // longer than the subtask, only the judging before a search ends gives the bed
    // its second look (before it, the subtask ended with the bed in memory).
    let mut judged = std::collections::BTreeSet::new();
    let reasoner = ScriptedReasoner {
        verify: Box::new(move |_, c| {
            Ok(Verification {
                is_target: !judged.insert(c.object_id) && c.class == "bed",
                confidence: 0.9,
                source: Source::Model,
            })
        }),
        ..ScriptedReasoner::by_category()
    };
    let config = NavigatorConfig {
        step_budget: 600,
        reverify_after_steps: 10_000,
        ..NavigatorConfig::default()
    };
    let (mut world, mut nav) = start(&config, reasoner);
    let r = run(&mut nav, &mut world, NavGoal::object("bed"));
    let s = stages(&r.events);
    assert_eq!(r.end, SubtaskEnd::Stopped, "{s:?}");
    assert!(s.ends_with(&[Stage::Waypoint, Stage::Done]), "{s:?}");
    assert_at_bed(&world, &nav);
}

/// The by-category reasoner, each answer `delay` late.
fn slow_reasoner(delay: std::time::Duration) -> ScriptedReasoner {
    let mut r = ScriptedReasoner::by_category();
    let (mut belief, mut verify) = (r.belief, r.verify);
    r.belief = Box::new(move |goal, node| {
        std::thread::sleep(delay);
        belief(goal, node)
    });
    r.verify = Box::new(move |goal, candidate| {
        std::thread::sleep(delay);
        verify(goal, candidate)
    });
    r
}

/// The two-room world and a stepper whose navigator is looking for the bed.
fn bed_stepper(
    config: &NavigatorConfig,
    reasoner: ScriptedReasoner,
) -> (BoxWorld, ssmg_policy::Stepper) {
    let (world, nav) = start(config, reasoner);
    let mut stepper = ssmg_policy::Stepper::new(nav);
    stepper
        .navigator()
        .unwrap()
        .next_goal(NavGoal::object("bed"))
        .unwrap();
    (world, stepper)
}

#[test]
fn a_stepper_steps_as_the_navigator_does_and_the_loop_runs_while_the_reasoner_thinks() {
    let delay = std::time::Duration::from_millis(150);
    let config = NavigatorConfig {
        step_budget: 60,
        ..NavigatorConfig::default()
    };
    // In place.
    let (mut world, mut nav) = start(&config, slow_reasoner(std::time::Duration::ZERO));
    nav.next_goal(NavGoal::object("bed")).unwrap();
    let mut in_place = Vec::new();
    for _ in 0..60 {
        let out = nav.step(&world.observe().unwrap()).unwrap();
        world.act(&out.command).unwrap();
        in_place.push(out.command);
        if out.end.is_some() {
            break;
        }
    }
    // On the worker, the reasoner slow: the same commands, and the caller's loop turns
    // while a step is out.
    let (mut world, mut stepper) = bed_stepper(&config, slow_reasoner(delay));
    let (mut threaded, mut turns_while_out, mut longest) = (Vec::new(), 0u32, 0.0f64);
    for _ in 0..in_place.len() {
        stepper.start(world.observe().unwrap()).unwrap();
        assert!(
            stepper.navigator().is_none(),
            "readable while a step is out"
        );
        assert!(
            stepper.start(world.observe().unwrap()).is_err(),
            "a second step started while one was out"
        );
        let out = loop {
            if let Some(out) = stepper.poll() {
                break out.unwrap();
            }
            turns_while_out += 1;
            longest = longest.max(stepper.stepping_for().unwrap().as_secs_f64());
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        assert!(stepper.stepping_for().is_none());
        world.act(&out.command).unwrap();
        threaded.push(out.command);
    }
    assert_eq!(threaded, in_place);
    let nav = stepper.into_navigator().unwrap();
    assert!(nav.reasoner_calls() >= 1);
    assert!(longest >= delay.as_secs_f64(), "longest step {longest} s");
    assert!(turns_while_out >= 10, "{turns_while_out} turns of the loop");
}

#[test]
fn regression_a_step_that_panics_is_an_error_not_a_panic_of_the_caller() {
    let mut r = ScriptedReasoner::by_category();
    r.belief = Box::new(|_, _| panic!("model adapter bug"));
    r.verify = Box::new(|_, _| panic!("model adapter bug"));
    let (mut world, mut stepper) = bed_stepper(&NavigatorConfig::default(), r);
    let why = loop {
        assert!(
            stepper.navigator().unwrap().steps() < 500,
            "the reasoner was never asked"
        );
        stepper.start(world.observe().unwrap()).unwrap();
        match stepper.wait().unwrap() {
            Ok(out) => world.act(&out.command).unwrap(),
            Err(e) => break e.to_string(),
        }
    };
    assert!(why.contains("model adapter bug"), "{why}");
    assert!(stepper.navigator().is_none());
    assert!(stepper.start(world.observe().unwrap()).is_err());
    assert!(stepper.poll().is_none());
    assert!(stepper.into_navigator().is_err());
}

#[test]
fn without_a_goal_the_navigator_maps_space_and_objects_and_holds_still() {
    let (mut world, mut nav) = start(&NavigatorConfig::default(), ScriptedReasoner::by_category());
    // Turning on the spot, mapping only: the chair's room and the chair in memory.
    for _ in 0..12 {
        let out = nav.map(&world.observe().unwrap()).unwrap();
        assert_eq!(out.command, Command::Discrete(ssmg_policy::Action::Stop));
        assert!(out.end.is_none());
        world
            .act(&Command::Discrete(ssmg_policy::Action::TurnLeft))
            .unwrap();
    }
    assert_eq!(nav.steps(), 0, "mapping counted as steps");
    assert!(
        nav.memory()
            .objects()
            .iter()
            .any(|o| o.category() == "chair"),
        "no chair mapped"
    );
    nav.memory_mut().refresh();
    assert!(nav.memory().graph().node_count() > 0);
    // Asked for the chair next, it goes from memory: no exploring.
    let r = run(&mut nav, &mut world, NavGoal::object("chair"));
    assert_eq!(r.end, SubtaskEnd::Stopped, "{:?}", r.events);
    assert!(
        !stages(&r.events).contains(&Stage::Exploring),
        "{:?}",
        stages(&r.events)
    );
}
