//! Lifelong episodes: a world, a start pose, a sequence of goals; running a navigator
//! through them on a `SimBase` with the simulated models, and scoring each subtask as
//! GOAT-Bench does.

use std::sync::Arc;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::{Cell, Grid, GridSpec};
use ssmg_plan::{LongHorizon, distance_field_m, distance_to_nearest_m};
use ssmg_policy::{
    DiscreteController, Driver, Models, NavEvent, Navigator, NavigatorConfig, PolicyError, Pose2,
    RecoveryKind, StepOutcome, SubtaskEnd,
};
use ssmg_vlm::Reasoner;

use super::base::{BaseNoise, FORWARD_M, SimBase};
use super::camera::Camera;
use super::goals::{GoalKind, TaskGoal, description_goal, image_goal, object_goal};
use super::models::{Labels, SimCaptioner, SimDetector, SimScorer};
use crate::rng::Rng;
use crate::world::{Building, BuildingField, MergedFloors, World, snap_to_nav};

/// A lifelong episode.
#[derive(Debug, Clone)]
pub struct Episode {
    /// The building (of several floors: all of them side by side, as
    /// [`EpisodeFloors::merged`]).
    pub world: Arc<World>,
    /// Where the robot starts (in `world`'s frame).
    pub start: Pose2,
    /// The subtasks' goals, in order (targets and viewpoints in `world`).
    pub goals: Vec<TaskGoal>,
    /// The floors, when the building has several.
    pub floors: Option<Arc<EpisodeFloors>>,
}

/// A building of several floors for an episode: the floors and connectors, and the
/// merged world the simulator moves in. Distances are the building's, through its
/// connectors ([`Building::geodesic_to_nearest`]).
#[derive(Debug, Clone)]
pub struct EpisodeFloors {
    /// The floors and connectors.
    pub building: Building,
    /// The floors side by side (the episode's `world` is a copy of its world).
    pub merged: MergedFloors,
}

impl EpisodeFloors {
    /// A building's floors, merged.
    pub fn new(building: Building) -> Result<Self, crate::world::WorldError> {
        let merged = building.merged()?;
        Ok(Self { building, merged })
    }

    /// The path length from `from` to the nearest of `targets` (all in the merged
    /// frame), through the connectors.
    pub fn geodesic_to_nearest(&self, from: Point2<f64>, targets: &[Point2<f64>]) -> f64 {
        let Some(from) = self.merged.to_floor(from) else {
            return f64::INFINITY;
        };
        let targets: Vec<_> = targets
            .iter()
            .filter_map(|&t| self.merged.to_floor(t))
            .collect();
        self.building.geodesic_to_nearest(from, &targets)
    }

    /// The floors' frames together: the extent a navigator's memory must cover, its
    /// floors' memories all on one grid.
    pub fn floors_extent(&self) -> Result<GridSpec, ssmg_map::MapError> {
        let specs: Vec<GridSpec> = self
            .building
            .floors()
            .iter()
            .map(|f| *f.world.spec())
            .collect();
        let res = specs[0].resolution_m();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for s in &specs {
            let o = s.origin_xy();
            let size = [s.width() as f64 * res, s.height() as f64 * res];
            for k in 0..2 {
                lo[k] = lo[k].min(o[k]);
                hi[k] = hi[k].max(o[k] + size[k]);
            }
        }
        GridSpec::new(
            res,
            lo,
            ((hi[0] - lo[0]) / res).round() as usize,
            ((hi[1] - lo[1]) / res).round() as usize,
        )
    }
}

impl Episode {
    /// Whether the goal of subtask `index` has no target on `floor` (always false
    /// in a building of one floor).
    pub fn is_cross_floor(&self, index: usize, floor: usize) -> bool {
        let (Some(f), Some(g)) = (&self.floors, self.goals.get(index)) else {
            return false;
        };
        !g.targets
            .iter()
            .any(|&t| f.merged.floor_of_object(t) == Some(floor))
    }

    /// The ground-truth path length from `from` (in `world`'s frame) to the nearest
    /// of `targets`: on `truth`, the navigable space of its one floor, or through the
    /// connectors of its floors (infinite with neither).
    pub fn geodesic_to_nearest(
        &self,
        truth: Option<&Grid<bool>>,
        from: Point2<f64>,
        targets: &[Point2<f64>],
    ) -> f64 {
        match (&self.floors, truth) {
            (Some(f), _) => f.geodesic_to_nearest(from, targets),
            (None, Some(truth)) => geodesic_to_nearest(truth, from, targets),
            (None, None) => f64::INFINITY,
        }
    }
}

/// Builds an episode of `subtasks` goals of the given kinds (cycled in a seeded order)
/// on distinct instances with reachable viewpoints. `None` if the world has too few
/// objects.
pub fn make_episode(
    world: Arc<World>,
    seed: u64,
    subtasks: usize,
    kinds: &[GoalKind],
    camera: &Camera,
) -> Option<Episode> {
    make_episode_within(world, seed, subtasks, kinds, camera, f64::INFINITY)
}

/// Of the shortest path to a target, the share of what a step budget could travel
/// in forward steps: the rest is for searching and turning. With 500 steps of
/// 0.25 m, targets lie within 37.5 m (geodesic) of where their subtask begins.
pub const REACH_SHARE: f64 = 0.3;

/// The geodesic reach, metres, of a subtask's target for a step budget
/// (`budget` x [`FORWARD_M`] x [`REACH_SHARE`]), never less than [`MIN_REACH_M`].
pub fn reach_for_budget(budget: u32) -> f64 {
    (f64::from(budget) * FORWARD_M * REACH_SHARE).max(MIN_REACH_M)
}

/// The smallest reach, metres: targets are at least 3 m apart, and a set for a tiny
/// budget (a smoke test of a few steps) must still be made.
pub const MIN_REACH_M: f64 = 10.0;

/// [`make_episode`] with each target within `reach_m` (geodesic, on the true
/// navigable space) of where its subtask begins: the start for the first, the
/// previous target's nearest viewpoint after that. Draws from the seeded streams
/// exactly as [`make_episode`] does; a target out of reach is passed over like one too
/// close.
pub fn make_episode_within(
    world: Arc<World>,
    seed: u64,
    subtasks: usize,
    kinds: &[GoalKind],
    camera: &Camera,
    reach_m: f64,
) -> Option<Episode> {
    let main = world.main_component();
    make_goals(world, None, &main, seed, subtasks, kinds, camera, reach_m)
}

/// [`make_episode_within`] in a building of several floors: the start on any floor's
/// reachable space, targets on any floor, reach measured through the connectors.
pub fn make_building_episode(
    floors: Arc<EpisodeFloors>,
    seed: u64,
    subtasks: usize,
    kinds: &[GoalKind],
    camera: &Camera,
    reach_m: f64,
) -> Option<Episode> {
    let world = Arc::new(floors.merged.world.clone());
    let main = floors.merged.main.clone();
    make_goals(
        world,
        Some(floors),
        &main,
        seed,
        subtasks,
        kinds,
        camera,
        reach_m,
    )
}

/// Path lengths from where a subtask begins, on one floor or through a building.
enum ReachField {
    Floor(Vec<f32>),
    Building(Box<BuildingField>),
}

#[allow(clippy::too_many_arguments)] // The episode's parts, each needed once.
fn make_goals(
    world: Arc<World>,
    floors: Option<Arc<EpisodeFloors>>,
    main: &Grid<bool>,
    seed: u64,
    subtasks: usize,
    kinds: &[GoalKind],
    camera: &Camera,
    reach_m: f64,
) -> Option<Episode> {
    let mut rng = Rng::stream(seed, "episode");
    let cells: Vec<usize> = (0..main.spec().len()).filter(|&i| main.data()[i]).collect();
    let c = main.spec().cell_at(*rng.pick(&cells)?);
    let p = main.spec().cell_center(c);
    let start = Pose2::new(
        p.x,
        p.y,
        rng.range(-std::f64::consts::PI, std::f64::consts::PI),
    );
    let mut ids: Vec<u32> = world.objects.iter().map(|o| o.id).collect();
    rng.shuffle(&mut ids);
    let mut goals = Vec::new();
    let mut used_categories: Vec<String> = Vec::new();
    let mut k = 0usize;
    // Each target at least 3 m from the previous one (and the first from the start), so
    // that no subtask is over before it began.
    let mut last = start.position();
    // Path lengths from where the next subtask begins (only with a finite reach).
    let field_from = |p: Point2<f64>| match &floors {
        None => Some(ReachField::Floor(distance_field_m(
            main,
            snap_to_nav(main, p)?,
        ))),
        Some(f) => f
            .building
            .field_from(f.merged.to_floor(p)?)
            .map(|b| ReachField::Building(Box::new(b))),
    };
    let mut field = if reach_m.is_finite() {
        field_from(last)
    } else {
        None
    };
    // The nearest viewpoint of a goal and its path length, on `field`.
    let nearest = |field: &ReachField, g: &TaskGoal| {
        g.viewpoints
            .iter()
            .filter_map(|v| {
                let d = match field {
                    ReachField::Floor(field) => {
                        let i = main.spec().cell_of(*v).and_then(|c| main.spec().index(c))?;
                        f64::from(field[i])
                    }
                    ReachField::Building(b) => b.distance_m(floors.as_ref()?.merged.to_floor(*v)?),
                };
                Some((*v, d))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    };
    for id in ids {
        if goals.len() == subtasks {
            break;
        }
        let o = &world.objects[id as usize];
        if (o.center_xy() - last).norm() < 3.0 {
            continue;
        }
        let kind = kinds
            .get(k % kinds.len().max(1))
            .copied()
            .unwrap_or(GoalKind::Object);
        // Object goals once per category (a second one would be the same subtask).
        if kind == GoalKind::Object && used_categories.contains(&o.category) {
            continue;
        }
        let goal = match kind {
            GoalKind::Object => Some(object_goal(&world, main, &o.category)),
            GoalKind::Description => description_goal(&world, main, id),
            GoalKind::Image => image_goal(&world, main, id, camera),
        };
        // For a category goal every instance counts: all of them must be that far.
        let far = |g: &TaskGoal| {
            g.targets
                .iter()
                .all(|t| (world.objects[*t as usize].center_xy() - last).norm() >= 3.0)
        };
        let within = |g: &TaskGoal| {
            field
                .as_ref()
                .is_none_or(|f| nearest(f, g).is_some_and(|(_, d)| d <= reach_m))
        };
        if let Some(g) = goal.filter(|g| !g.viewpoints.is_empty() && far(g) && within(g)) {
            last = o.center_xy();
            if let Some(f) = field.as_ref() {
                field = nearest(f, &g).and_then(|(v, _)| field_from(v));
            }
            used_categories.push(o.category.clone());
            goals.push(g.with_look_alikes(&world, main));
            k += 1;
        }
    }
    (goals.len() == subtasks).then_some(Episode {
        world,
        start,
        goals,
        floors,
    })
}

/// The simulator's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// The camera.
    pub camera: Camera,
    /// Motion noise.
    pub noise: BaseNoise,
    /// Success radius around the nearest viewpoint, metres (geodesic).
    pub success_radius_m: f64,
    /// Detector misses per visible object and frame.
    pub miss_rate: f64,
    /// Detector category confusions.
    pub confusion_rate: f64,
    /// The camera's depth sensor: exact, or a real sensor's flaws.
    pub sensor: super::DepthSensor,
}

impl SimConfig {
    /// Defaults at a resolution: no noise, 0.5 m success radius (the paper's), 10 %
    /// misses, 5 % confusions.
    pub fn at(width: usize, height: usize) -> Result<Self, ssmg_map::MapError> {
        Ok(Self {
            camera: Camera::new(width, height)?,
            noise: BaseNoise::default(),
            success_radius_m: 0.5,
            miss_rate: 0.1,
            confusion_rate: 0.05,
            sensor: super::DepthSensor::Ideal,
        })
    }

    /// The base for `episode` with this config's camera, motion noise and depth
    /// sensor.
    pub fn base(&self, episode: &Episode, seed: u64) -> Result<SimBase, PolicyError> {
        let mut base = base_for(episode, self.camera, self.noise, seed)?;
        base.set_depth_noise(super::DepthNoise::of(self.sensor, seed));
        Ok(base)
    }
}

/// One subtask's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubtaskRecord {
    /// 0-based index in the episode.
    pub index: usize,
    /// Modality.
    pub kind: GoalKind,
    /// The goal, for people.
    pub goal: String,
    /// Whether it succeeded (stopped within the success radius of a viewpoint).
    pub success: bool,
    /// Steps taken.
    pub steps: u32,
    /// Path length travelled, metres.
    pub path_m: f64,
    /// Geodesic shortest path from the subtask's start to the nearest viewpoint.
    pub shortest_m: f64,
    /// Success weighted by path length.
    pub spl: f64,
    /// Reasoner calls.
    pub vlm_calls: u32,
    /// Of those, the ones that failed (no answer, or none the navigator could use):
    /// the navigator went on with its fallbacks.
    #[serde(default)]
    pub vlm_failed: u32,
    /// The calls by kind, with the beliefs reused and the questions a budget refused
    /// (records written before these were kept have zeros).
    #[serde(default)]
    pub vlm: ssmg_policy::Questions,
    /// Distance from the stop to the nearest viewpoint (geodesic), metres.
    pub stop_distance_m: f64,
    /// How it ended: `stopped` or `budget`.
    pub end: String,
    /// The navigator's reason for its last stage change (why it stopped), for people.
    #[serde(default)]
    pub end_reason: String,
    /// The kind of that reason ([`ssmg_policy::StageReason::tag`]: `gave_up`,
    /// `revisited_all`, ...), for scripts that count them.
    #[serde(default)]
    pub end_tag: String,
    /// Whether, when the subtask ended, the navigator's object map held an instance of
    /// the goal's category within 0.5 m (on the floor plane) of a target: it tells a
    /// failure to perceive the target from a failure to choose it.
    #[serde(default)]
    pub target_in_memory: bool,
    /// In a building of several floors, whether no target was on the robot's floor
    /// when the subtask began (absent in one-floor worlds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cross_floor: Option<bool>,
    /// For a description, how many other instances its words fit as well as the
    /// target's ([`crate::sim::TaskGoal::look_alikes`]).
    #[serde(default)]
    pub look_alikes: u32,
    /// Whether a failed subtask stopped within the success radius of a look-alike:
    /// a stop the goal's words do not tell from a success.
    #[serde(default)]
    pub at_look_alike: bool,
}

/// Callbacks while an episode runs (logging, progress).
pub trait EpisodeObserver {
    /// A subtask begins.
    fn subtask_started(
        &mut self,
        _index: usize,
        _goal: &TaskGoal,
        _nav: &Navigator,
        _base: &SimBase,
    ) {
    }
    /// A step was taken (the command already applied).
    fn step(
        &mut self,
        _nav: &Navigator,
        _base: &SimBase,
        _outcome: &StepOutcome,
        _events: &[NavEvent],
    ) {
    }
    /// How long the navigator's step took (its `Navigator::step` alone, not the
    /// simulator's rendering or the observer's own work); called before
    /// [`Self::step`].
    fn step_time(&mut self, _step: std::time::Duration) {}
    /// A subtask ended.
    fn subtask_ended(&mut self, _record: &SubtaskRecord, _nav: &Navigator, _base: &SimBase) {}
}

/// An observer that does nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;
impl EpisodeObserver for NoObserver {}

/// An observer that keeps every navigator event, subtask by subtask (`ssmg eval
/// --events`): what the navigator decided, which fallbacks it took and why, for runs
/// whose records say only how they ended.
#[derive(Debug, Clone, Default)]
pub struct EventLog {
    /// The events of each subtask so far, in order.
    pub subtasks: Vec<Vec<NavEvent>>,
}

impl EpisodeObserver for EventLog {
    fn subtask_started(
        &mut self,
        _index: usize,
        _goal: &TaskGoal,
        _nav: &Navigator,
        _base: &SimBase,
    ) {
        self.subtasks.push(Vec::new());
    }
    fn step(
        &mut self,
        _nav: &Navigator,
        _base: &SimBase,
        _outcome: &StepOutcome,
        events: &[NavEvent],
    ) {
        if let Some(log) = self.subtasks.last_mut() {
            log.extend_from_slice(events);
        }
    }
}

/// The simulated detector, scorer and captioner of an episode, reading the base's
/// frames (the detector's error rates from `sim`, its noise from `seed`).
pub fn perception_for(
    world: &World,
    base: &SimBase,
    sim: &SimConfig,
    seed: u64,
) -> (SimDetector, SimScorer, SimCaptioner) {
    let labels = Labels::of(world);
    let tap = base.tap();
    let mut detector = SimDetector::new(tap.clone(), labels.clone(), seed);
    detector.miss_rate = sim.miss_rate;
    detector.confusion_rate = sim.confusion_rate;
    let scorer = SimScorer {
        tap: tap.clone(),
        labels: labels.clone(),
    };
    (detector, scorer, SimCaptioner { tap, labels })
}

/// The navigator of a simulated episode: simulated perception on the base's frames
/// ([`perception_for`]), the given reasoner, the long-horizon solver, and a memory grid
/// over the world's extent plus 2 m; the default configuration and the discrete
/// controller unless set. [`Self::for_episode`] builds it for an episode in a building
/// too: a memory grid over every floor's frame and the base's links between floors.
///
/// ```
/// use ssmg_sim::sim::{
///     BaseNoise, EpisodeNavigator, GoalKind, ReasonerQuality, SimBase, SimConfig, SimReasoner,
///     make_episode,
/// };
/// use ssmg_sim::world::{BuildingKind, generate};
/// let world = std::sync::Arc::new(generate(BuildingKind::House, 1)?);
/// let sim = SimConfig::at(160, 120)?;
/// let episode = make_episode(world.clone(), 1, 2, &[GoalKind::Object], &sim.camera).ok_or("no episode")?;
/// let base = SimBase::new(world.clone(), sim.camera, episode.start, BaseNoise::default(), 1);
/// let reasoner = Box::new(SimReasoner::new(1, ReasonerQuality::STRONG));
/// let nav = EpisodeNavigator::new(&world, &base, &sim, reasoner, 1)
///     .config(ssmg_policy::NavigatorConfig { step_budget: 100, ..Default::default() })
///     .build()?;
/// assert_eq!(nav.config().step_budget, 100);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct EpisodeNavigator<'a> {
    world: &'a World,
    base: &'a SimBase,
    sim: &'a SimConfig,
    reasoner: Box<dyn Reasoner + Send>,
    seed: u64,
    config: NavigatorConfig,
    controller: Box<dyn ssmg_policy::Controller + Send>,
    episode: Option<&'a Episode>,
}

impl<'a> EpisodeNavigator<'a> {
    /// The navigator of `world`, perceiving `base`'s frames with `sim`'s error rates and
    /// the noise of `seed`, asking `reasoner`.
    pub fn new(
        world: &'a World,
        base: &'a SimBase,
        sim: &'a SimConfig,
        reasoner: Box<dyn Reasoner + Send>,
        seed: u64,
    ) -> Self {
        Self {
            world,
            base,
            sim,
            reasoner,
            seed,
            config: NavigatorConfig::default(),
            controller: Box::new(DiscreteController::default()),
            episode: None,
        }
    }

    /// The navigator of `episode`'s world, in a building with a memory grid over every
    /// floor's frame and the base's links between floors.
    pub fn for_episode(
        episode: &'a Episode,
        base: &'a SimBase,
        sim: &'a SimConfig,
        reasoner: Box<dyn Reasoner + Send>,
        seed: u64,
    ) -> Self {
        Self {
            episode: Some(episode),
            ..Self::new(&episode.world, base, sim, reasoner, seed)
        }
    }

    /// Its parameters.
    #[must_use]
    pub fn config(mut self, config: NavigatorConfig) -> Self {
        self.config = config;
        self
    }

    /// Another controller (a velocity one, for a base driven by twists).
    #[must_use]
    pub fn controller(mut self, controller: Box<dyn ssmg_policy::Controller + Send>) -> Self {
        self.controller = controller;
        self
    }

    /// The navigator.
    pub fn build(self) -> Result<Navigator, PolicyError> {
        let floors = self.episode.and_then(|e| e.floors.as_ref());
        let extent = match floors {
            Some(f) => f.floors_extent()?,
            None => *self.world.spec(),
        };
        let mut nav = navigator_over(
            self.world,
            &extent,
            self.base,
            &self.config,
            self.sim,
            self.reasoner,
            self.seed,
            self.controller,
        )?;
        if floors.is_some() {
            nav.set_floor_links(self.base.floor_links())?;
        }
        Ok(nav)
    }
}

/// The base for an episode at its start: in a building, on the start's floor.
pub fn base_for(
    episode: &Episode,
    camera: Camera,
    noise: BaseNoise,
    seed: u64,
) -> Result<SimBase, PolicyError> {
    let Some(f) = &episode.floors else {
        return Ok(SimBase::new(
            episode.world.clone(),
            camera,
            episode.start,
            noise,
            seed,
        ));
    };
    let at = f.merged.to_floor(episode.start.position()).ok_or_else(|| {
        PolicyError::Driver("the episode's start is on none of its floors".into())
    })?;
    SimBase::in_building(
        &f.building,
        &f.merged,
        camera,
        at.floor,
        Pose2::new(
            at.point_in_floor.x,
            at.point_in_floor.y,
            episode.start.yaw_rad,
        ),
        noise,
        seed,
    )
}

/// A navigator whose memory covers `extent` and 2 m around it.
#[allow(clippy::too_many_arguments)] // the builder's parts, with the extent.
fn navigator_over(
    world: &World,
    extent: &GridSpec,
    base: &SimBase,
    config: &NavigatorConfig,
    sim: &SimConfig,
    reasoner: Box<dyn Reasoner + Send>,
    seed: u64,
    controller: Box<dyn ssmg_policy::Controller + Send>,
) -> Result<Navigator, PolicyError> {
    let (detector, scorer, captioner) = perception_for(world, base, sim, seed);
    let models = Models {
        detector: Box::new(detector),
        scorer: Box::new(scorer),
        captioner: Box::new(captioner),
        reasoner,
    };
    let o = extent.origin_xy();
    let spec = GridSpec::new(
        extent.resolution_m(),
        [o[0] - 2.0, o[1] - 2.0],
        extent.width() + (4.0 / extent.resolution_m()) as usize,
        extent.height() + (4.0 / extent.resolution_m()) as usize,
    )?;
    Navigator::new(
        config.clone(),
        spec,
        models,
        controller,
        Box::new(LongHorizon::default()),
    )
}

/// Geodesic distance on the true navigable mask from a point to the nearest of
/// `targets` (infinite if none is reachable).
pub fn geodesic_to_nearest(nav: &Grid<bool>, from: Point2<f64>, targets: &[Point2<f64>]) -> f64 {
    let spec = nav.spec();
    let Some(start) = snap_to_nav(nav, from) else {
        return f64::INFINITY;
    };
    let snap = (spec.cell_center(start) - from).norm();
    let cells: Vec<Cell> = targets.iter().filter_map(|t| spec.cell_of(*t)).collect();
    f64::from(distance_to_nearest_m(nav, start, &cells)) + snap
}

/// Geodesic distances are sums of `f32` cell steps: ten 5 cm steps come to 0.50000006 m.
/// A stop that far is on the success radius, not beyond it; 0.1 mm is far below a cell.
const DISTANCE_TOLERANCE_M: f64 = 1e-4;

/// Success and SPL of one subtask (the benchmark's definitions): a success is a stop (not the budget)
/// within `success_radius_m`, geodesic, of a viewpoint; SPL is L / max(L, P) for a
/// success (L the geodesic shortest path from where the subtask began, P the path
/// travelled), 1 for a success that began at a viewpoint, 0 for a failure.
pub fn score_subtask(
    end: SubtaskEnd,
    stop_distance_m: f64,
    success_radius_m: f64,
    shortest_m: f64,
    path_m: f64,
) -> (bool, f64) {
    let success =
        end == SubtaskEnd::Stopped && stop_distance_m <= success_radius_m + DISTANCE_TOLERANCE_M;
    let spl = if !success || !shortest_m.is_finite() {
        0.0
    } else if shortest_m < 1e-9 {
        1.0
    } else {
        shortest_m / shortest_m.max(path_m)
    };
    (success, spl)
}

/// Whether the navigator's object map holds an instance of the goal's category within
/// 0.5 m, on the floor plane, of one of the goal's targets (in a building, the map of
/// the target's floor).
fn in_memory(episode: &Episode, goal: &TaskGoal, nav: &Navigator) -> bool {
    let gap = |a: (f32, f32), b: (f32, f32)| (a.0 - b.1).max(b.0 - a.1).max(0.0);
    goal.targets
        .iter()
        .filter_map(|&t| Some((t, episode.world.objects.get(t as usize)?)))
        .any(|(t, o)| {
            // The target in the frame of its floor's memory.
            let (memory, shift) = match &episode.floors {
                None => (Some(nav.memory()), glam::Vec3::ZERO),
                Some(f) => {
                    let floor = f.merged.floor_of_object(t).unwrap_or(0);
                    let d = f.merged.offsets.get(floor).copied().unwrap_or_default();
                    (
                        nav.floor_memory(floor),
                        glam::Vec3::new(d.x as f32, d.y as f32, 0.0),
                    )
                }
            };
            let (min, max) = (o.min - shift, o.max - shift);
            memory.is_some_and(|m| {
                m.objects_of_category(&goal.goal.category)
                    .flat_map(|m| m.member_boxes().iter())
                    .any(|b| {
                        let dx = gap((b.min.x, b.max.x), (min.x, max.x));
                        let dy = gap((b.min.y, b.max.y), (min.y, max.y));
                        dx.hypot(dy) <= 0.5
                    })
            })
        })
}

/// Runs every subtask of an episode with one navigator (memory kept between
/// subtasks), scoring each.
pub fn run_episode(
    episode: &Episode,
    nav: &mut Navigator,
    base: &mut SimBase,
    sim: &SimConfig,
    observer: &mut dyn EpisodeObserver,
) -> Result<Vec<SubtaskRecord>, PolicyError> {
    // In a building, distances go through its connectors instead.
    let truth = episode.floors.is_none().then(|| episode.world.navigable());
    let mut out = Vec::new();
    for (index, goal) in episode.goals.iter().enumerate() {
        let start = base.pose().position();
        let shortest_m = episode.geodesic_to_nearest(truth.as_ref(), start, &goal.viewpoints);
        let cross_floor = episode
            .floors
            .is_some()
            .then(|| episode.is_cross_floor(index, base.floor()));
        let travelled0 = base.travelled_m();
        nav.next_goal(goal.goal.clone())?;
        observer.subtask_started(index, goal, nav, base);
        let mut last_reason = None;
        let mut vlm_failed = 0u32;
        let end = loop {
            let obs = base.observe()?;
            let t = std::time::Instant::now();
            let outcome = nav.step(&obs)?;
            observer.step_time(t.elapsed());
            match outcome.link {
                Some(link) => {
                    base.take_link(link)?;
                }
                None => base.act(&outcome.command)?,
            }
            let events = nav.take_events();
            for e in &events {
                match e {
                    NavEvent::Stage { reason, .. } => last_reason = Some(reason.clone()),
                    NavEvent::Recovery {
                        kind: RecoveryKind::ReasonerFailed,
                        ..
                    } => vlm_failed += 1,
                    _ => {}
                }
            }
            observer.step(nav, base, &outcome, &events);
            if let Some(end) = outcome.end {
                break end;
            }
        };
        let stop_distance_m =
            episode.geodesic_to_nearest(truth.as_ref(), base.pose().position(), &goal.viewpoints);
        let target_in_memory = in_memory(episode, goal, nav);
        let path_m = base.travelled_m() - travelled0;
        let (success, spl) = score_subtask(
            end,
            stop_distance_m,
            sim.success_radius_m,
            shortest_m,
            path_m,
        );
        let at_look_alike = !success
            && end == SubtaskEnd::Stopped
            && !goal.look_alike_viewpoints.is_empty()
            && episode.geodesic_to_nearest(
                truth.as_ref(),
                base.pose().position(),
                &goal.look_alike_viewpoints,
            ) <= sim.success_radius_m;
        let record = SubtaskRecord {
            index,
            kind: goal.kind,
            goal: goal.describe(),
            success,
            steps: nav.steps(),
            path_m,
            shortest_m,
            spl,
            vlm_calls: nav.reasoner_calls(),
            vlm_failed,
            vlm: nav.questions(),
            stop_distance_m,
            end: match end {
                SubtaskEnd::Stopped => "stopped".into(),
                SubtaskEnd::BudgetExhausted => "budget".into(),
            },
            end_reason: last_reason
                .as_ref()
                .map(ToString::to_string)
                .unwrap_or_default(),
            end_tag: last_reason.map(|r| r.tag().to_owned()).unwrap_or_default(),
            target_in_memory,
            cross_floor,
            look_alikes: u32::try_from(goal.look_alikes.len()).unwrap_or(u32::MAX),
            at_look_alike,
        };
        observer.subtask_ended(&record, nav, base);
        out.push(record);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use ssmg_map::GridSpec;

    use super::*;

    /// An open 6 x 3 m floor of 5 cm cells, every cell navigable.
    fn open_floor() -> Grid<bool> {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 120, 60).unwrap_or_else(|_| unreachable!());
        Grid::new(spec, true)
    }

    /// Length of a polyline, metres.
    fn length_m(points: &[Point2<f64>]) -> f64 {
        points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }

    #[test]
    fn regression_a_stop_on_the_success_radius_succeeds_despite_f32_distance_sums() {
        let floor = open_floor();
        let viewpoint = [Point2::new(4.025, 1.025)];
        // Stops 10 and 11 cells short of the viewpoint, along a row of cell centres.
        let on = geodesic_to_nearest(&floor, Point2::new(3.525, 1.025), &viewpoint);
        let beyond = geodesic_to_nearest(&floor, Point2::new(3.475, 1.025), &viewpoint);
        assert!((on - 0.5).abs() < 1e-6, "{on}");
        assert!((beyond - 0.55).abs() < 1e-6, "{beyond}");
        assert!(
            score_subtask(SubtaskEnd::Stopped, on, 0.5, 3.0, 3.0).0,
            "{on}"
        );
        assert!(!score_subtask(SubtaskEnd::Stopped, beyond, 0.5, 3.0, 3.0).0);
        // Within the radius but out of steps is a failure.
        assert_eq!(
            score_subtask(SubtaskEnd::BudgetExhausted, 0.0, 0.5, 3.0, 3.0),
            (false, 0.0)
        );
    }

    #[test]
    fn the_shortest_path_scores_spl_one_and_a_detour_scores_less() {
        let floor = open_floor();
        let start = Point2::new(1.025, 1.025);
        let viewpoint = Point2::new(4.025, 1.025);
        let shortest = geodesic_to_nearest(&floor, start, &[viewpoint]);
        assert!((shortest - 3.0).abs() < 1e-5, "{shortest}");
        let straight = length_m(&[start, viewpoint]);
        let (ok, spl) = score_subtask(SubtaskEnd::Stopped, 0.0, 0.5, shortest, straight);
        assert!(ok);
        assert!((spl - 1.0).abs() < 1e-5, "{spl}");
        let detour = length_m(&[start, Point2::new(2.525, 2.525), viewpoint]);
        let (_, spl) = score_subtask(SubtaskEnd::Stopped, 0.0, 0.5, shortest, detour);
        assert!(
            (spl - 3.0 / (2.0 * 1.5f64.hypot(1.5))).abs() < 1e-5,
            "{spl}"
        );
        // A subtask that began at a viewpoint: nothing to travel, SPL 1.
        assert_eq!(
            score_subtask(SubtaskEnd::Stopped, 0.0, 0.5, 0.0, 0.0),
            (true, 1.0)
        );
        // An unreachable viewpoint (infinite L) scores 0 even when the stop counts.
        assert_eq!(
            score_subtask(SubtaskEnd::Stopped, 0.2, 0.5, f64::INFINITY, 4.0),
            (true, 0.0)
        );
    }

    proptest! {
        #[test]
        fn spl_is_in_the_unit_interval_and_zero_exactly_for_failures(
            stop in 0.0f64..3.0, radius in 0.1f64..2.0,
            shortest in 0.0f64..50.0, extra in 0.0f64..50.0, budget in any::<bool>(),
        ) {
            let end = if budget { SubtaskEnd::BudgetExhausted } else { SubtaskEnd::Stopped };
            let (ok, spl) = score_subtask(end, stop, radius, shortest, shortest + extra);
            prop_assert_eq!(ok, !budget && stop <= radius + DISTANCE_TOLERANCE_M);
            prop_assert!((0.0..=1.0).contains(&spl));
            prop_assert_eq!(spl > 0.0, ok);
            if ok && extra == 0.0 {
                prop_assert!((spl - 1.0).abs() < 1e-12);
            }
        }
    }
}
