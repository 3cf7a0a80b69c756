//! Navigator hot paths: one `Navigator::step` mid-exploration in a two-room box world
//! (integration, models, frontiers, planning, A*), and one safety-filter call next to
//! a wall.
//!
//! Run: `cargo bench -p ssmg-policy --bench policy`

// A benchmark's setup is not an input path: a panic there is a broken benchmark.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use criterion::{Criterion, criterion_group, criterion_main};
use glam::Vec3;
use ssmg_map::testing::BoxScene;
use ssmg_map::{Cell, Grid, GridSpec};
use ssmg_plan::LongHorizon;
use ssmg_policy::testing::{BoxWorld, ScriptedReasoner, id_models, wall};
use ssmg_policy::{
    DiscreteController, Driver, NavGoal, Navigator, NavigatorConfig, Pose2, SafetyConfig,
    SafetyFilter, Velocity,
};

fn bench(c: &mut Criterion) {
    let mut scene = BoxScene::room(10.0, 4.0, 2.5, 0.1);
    let (a, b) = wall(5.0, 0.0, 5.0, 1.5);
    scene = scene.with_box(a, b, 5);
    let (a, b) = wall(5.0, 2.5, 5.0, 4.0);
    scene = scene.with_box(a, b, 6);
    scene = scene.with_box(Vec3::new(8.6, 2.9, 0.0), Vec3::new(9.6, 3.8, 0.6), 20);
    let cats = BTreeMap::from([(20, "bed".to_owned())]);
    let mut world = BoxWorld::new(scene, cats.clone(), Pose2::new(1.5, 1.0, 0.0)).unwrap();
    let models = id_models(&cats, ScriptedReasoner::by_category());
    let spec = GridSpec::new(0.05, [-1.0, -1.0], 240, 120).unwrap();
    // No budget and no stuck detection: the benchmark repeats one step on one
    // observation, so the robot never moves.
    let config = NavigatorConfig {
        step_budget: u32::MAX,
        stuck_steps: u32::MAX,
        ..NavigatorConfig::default()
    };
    let mut nav = Navigator::new(
        config,
        spec,
        models,
        Box::new(DiscreteController::default()),
        Box::new(LongHorizon::default()),
    )
    .unwrap();
    nav.next_goal(NavGoal::object("bed")).unwrap();
    // Into the exploration: past the first spin.
    for _ in 0..20 {
        let obs = world.observe().unwrap();
        let out = nav.step(&obs).unwrap();
        world.act(&out.command).unwrap();
    }
    let obs = world.observe().unwrap();
    assert_eq!(nav.stage(), ssmg_policy::Stage::Exploring);
    c.bench_function("navigator/step_exploring_two_rooms", |b| {
        b.iter(|| nav.step(&obs).unwrap());
    });
    assert_eq!(
        nav.stage(),
        ssmg_policy::Stage::Exploring,
        "the benchmark left exploring"
    );
    let spec = GridSpec::new(0.05, [0.0, 0.0], 60, 60).unwrap();
    let mut occupied = Grid::new(spec, false);
    for iy in 0..60 {
        *occupied.get_mut(Cell::new(40, iy)).unwrap() = true;
    }
    let filter = SafetyFilter::new(SafetyConfig::default()).unwrap();
    let pose = Pose2::new(1.65, 1.5, 0.0);
    c.bench_function("safety/filter_toward_a_wall", |b| {
        b.iter(|| {
            filter.filter(
                &occupied,
                &pose,
                Velocity {
                    v_mps: 0.5,
                    w_radps: 0.1,
                },
            )
        });
    });
    let rectangle = SafetyFilter::new(SafetyConfig::default())
        .unwrap()
        .with_footprint(
            ssmg_map::Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]])
                .unwrap(),
        )
        .unwrap();
    c.bench_function("safety/filter_toward_a_wall_rectangle", |b| {
        b.iter(|| {
            rectangle.filter(
                &occupied,
                &pose,
                Velocity {
                    v_mps: 0.5,
                    w_radps: 0.1,
                },
            )
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
