//! The lifelong benchmark: episode sets as JSON, running a method over them in
//! parallel, and GOAT-Bench's metrics.
//!
//! Episode-set schema (`version` 1):
//!
//! ```json
//! {"version": 1, "episodes": [
//!   {"id": 0, "floorplan": "generated:house", "world_seed": 12,
//!    "start": {"x": 1.0, "y": 2.0, "yaw": 0.5},
//!    "subtasks": [{"kind": "object", "target": 3}, {"kind": "image", "target": 7}]}
//! ]}
//! ```
//!
//! `floorplan` is `generated:house`, `generated:office`, `generated:building` or a file
//! path (a floorplan, or a `NAME.building.yaml` of several floors); the world is
//! rebuilt from it and `world_seed`; `target` is an object id of that world (for an
//! object goal, any instance of its category counts). Goals, pictures and viewpoints are
//! recomputed from the world, so a set is small and reruns exactly.
//!
//! In a building of several floors the start names its floor (`"floor": 1`, in that
//! floor's frame; absent means floor 0) and object ids run on from floor to floor in
//! floor order (floor 1's first object follows floor 0's last).

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use ssmg_policy::vlm_models::Categories;
use ssmg_policy::{NavigatorConfig, Pose2, Variant};

use crate::rng::Rng;
use crate::sim::{
    Camera, Episode, EpisodeFloors, EpisodeNavigator, EpisodeObserver, GoalKind, NoObserver,
    ReasonerQuality, SimConfig, SimReasoner, SubtaskRecord, TaskGoal, description_goal, image_goal,
    make_building_episode, make_episode_within, object_goal, reach_for_budget, run_episode,
};
use crate::world::{
    Building, BuildingKind, World, WorldError, generate, generate_building, is_building_file,
    load_building, load_floorplan,
};

/// Everything that can go wrong in an evaluation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A world could not be built.
    #[error(transparent)]
    World(#[from] WorldError),
    /// An episode file is unreadable or inconsistent with its world.
    #[error("{0}")]
    Episodes(String),
    /// The navigator failed.
    #[error(transparent)]
    Policy(#[from] ssmg_policy::PolicyError),
}

/// A subtask in a set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SubtaskSpec {
    /// Modality.
    pub kind: GoalKind,
    /// Target object id.
    pub target: u32,
}

/// A start pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StartSpec {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Radians.
    pub yaw: f64,
    /// The floor, in a building of several (`x` and `y` are in its frame).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub floor: usize,
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if passes a reference.
const fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// One episode of a set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSpec {
    /// Index in the set.
    pub id: usize,
    /// `generated:house`, `generated:office` or a file.
    pub floorplan: String,
    /// Seed of the world (generator layout and furnishing).
    pub world_seed: u64,
    /// Where the robot starts.
    pub start: StartSpec,
    /// The goals.
    pub subtasks: Vec<SubtaskSpec>,
}

/// A frozen set of episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSet {
    /// Schema version (1).
    pub version: u32,
    /// Steps per subtask, when the set fixes it: a set made for a building carries the
    /// budget its targets were chosen for, so that it reruns the same way. Absent in
    /// older sets (the runner's budget applies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub budget: Option<u32>,
    /// The episodes.
    pub episodes: Vec<EpisodeSpec>,
}

/// The largest step budget a set may fix.
pub const MAX_SET_BUDGET: u32 = 100_000;

/// An episode-set file is at most this large (a frozen 100-episode set is about 100 kB).
pub const MAX_SET_BYTES: u64 = 64 << 20;

impl EpisodeSet {
    /// Reads, parses and checks ([`Self::check`]) an episode-set file of at most
    /// [`MAX_SET_BYTES`]; each failure names the file.
    pub fn load(path: &Path) -> Result<Self, EvalError> {
        let at = |what: &str, e: &dyn std::fmt::Display| {
            EvalError::Episodes(format!("{}: {what}: {e}", path.display()))
        };
        let text =
            ssmg_map::read_text_capped(path, MAX_SET_BYTES).map_err(|e| at("cannot read", &e))?;
        let set: Self = serde_json::from_str(&text).map_err(|e| at("not an episode set", &e))?;
        set.check()
            .map_err(|e| EvalError::Episodes(format!("{}: {e}", path.display())))?;
        Ok(set)
    }

    /// Checks what can be checked without building a world, so that a bad set fails
    /// before the first step: the version, at least one episode, at least one subtask
    /// in each, a finite start, and a floorplan that is `generated:house`,
    /// `generated:office` or a file that exists. Numbers in its messages are printed
    /// short (`1.000e300`), however large.
    pub fn check(&self) -> Result<(), EvalError> {
        let bad = |m: String| Err(EvalError::Episodes(m));
        if self.version != 1 {
            return bad(format!(
                "episode-set version {}, this build reads 1",
                self.version
            ));
        }
        if self.episodes.is_empty() {
            return bad("the set has no episodes".into());
        }
        if let Some(e) = self.budget.and_then(budget_error) {
            return Err(e);
        }
        for e in &self.episodes {
            if e.subtasks.is_empty() {
                return bad(format!("episode {}: no subtasks", e.id));
            }
            let s = e.start;
            // A yaw of more than a few turns is a number that went wrong: its sine
            // and cosine would have lost their precision.
            if !(s.x.is_finite() && s.y.is_finite() && s.yaw.is_finite())
                || s.x.abs().max(s.y.abs()) > MAX_EXTENT_M
                || s.yaw.abs() > 100.0
            {
                return bad(format!(
                    "episode {}: start ({:.3e}, {:.3e}, yaw {:.3e}) is not a pose in a building",
                    e.id, s.x, s.y, s.yaw
                ));
            }
            if !is_generated(&e.floorplan) && !Path::new(&e.floorplan).is_file() {
                return bad(format!(
                    "episode {}: floorplan {}: no such file",
                    e.id, e.floorplan
                ));
            }
        }
        Ok(())
    }
}

/// The error for a step budget a set cannot fix (outside 1 to [`MAX_SET_BUDGET`]).
fn budget_error(budget: u32) -> Option<EvalError> {
    (!(1..=MAX_SET_BUDGET).contains(&budget)).then(|| {
        EvalError::Episodes(format!(
            "budget {budget}: expected 1 to {MAX_SET_BUDGET} steps per subtask"
        ))
    })
}

/// Whether a floorplan name is one of the generator's (`generated:house`,
/// `generated:office`, `generated:building`) rather than a file.
pub fn is_generated(floorplan: &str) -> bool {
    matches!(
        floorplan,
        "generated:house" | "generated:office" | "generated:building"
    )
}

/// Whether a floorplan name is a building of several floors (`generated:building`,
/// or a `NAME.building.yaml` file).
pub fn is_building(floorplan: &str) -> bool {
    floorplan == "generated:building" || is_building_file(Path::new(floorplan))
}

/// Builds the floors of a building spec ([`is_building`]).
pub fn building_of(floorplan: &str, seed: u64) -> Result<Building, EvalError> {
    Ok(match floorplan {
        "generated:building" => generate_building(seed)?,
        path => load_building(Path::new(path), seed)?,
    })
}

/// No building this crate loads is larger: starts beyond it are refused.
const MAX_EXTENT_M: f64 = 1000.0;

/// Builds the world of a floorplan spec (a building of several floors is refused:
/// see [`building_of`]).
pub fn world_of(floorplan: &str, seed: u64) -> Result<World, EvalError> {
    if is_building(floorplan) {
        return Err(EvalError::Episodes(format!(
            "{floorplan}: a building of several floors, not one floorplan"
        )));
    }
    Ok(match floorplan {
        "generated:house" => generate(BuildingKind::House, seed)?,
        "generated:office" => generate(BuildingKind::Office, seed)?,
        path => load_floorplan(Path::new(path), seed)?,
    })
}

/// An episode of `count` subtasks in a floorplan or building spec (as an episode set
/// names them), its world built with `world_seed`, if it can host one
/// ([`make_episode_within`], [`make_building_episode`]).
pub fn episode_in(
    floorplan: &str,
    world_seed: u64,
    count: usize,
    kinds: &[GoalKind],
    camera: &Camera,
    reach_m: f64,
) -> Result<Option<Episode>, EvalError> {
    Ok(if is_building(floorplan) {
        let floors = Arc::new(EpisodeFloors::new(building_of(floorplan, world_seed)?)?);
        make_building_episode(floors, world_seed, count, kinds, camera, reach_m)
    } else {
        let world = Arc::new(world_of(floorplan, world_seed)?);
        make_episode_within(world, world_seed, count, kinds, camera, reach_m)
    })
}

/// Generates `n` episodes cycling over `floorplans`, `subtasks` goals each (drawn from
/// the range per episode), goal kinds cycling over `kinds` from a seeded offset, for
/// `budget` steps per subtask: each target lies within [`reach_for_budget`] of where
/// its subtask begins, and the set records the budget.
/// A floorplan that cannot host the episode (too few objects far enough apart and
/// near enough, in 20 world seeds) passes it to the next floorplan of the cycle; an
/// error only if none can.
pub fn generate_set(
    floorplans: &[String],
    n: usize,
    seed: u64,
    subtasks: (usize, usize),
    kinds: &[GoalKind],
    budget: u32,
) -> Result<EpisodeSet, EvalError> {
    if let Some(e) = budget_error(budget) {
        return Err(e);
    }
    let reach_m = reach_for_budget(budget);
    if floorplans.is_empty() {
        return Err(EvalError::Episodes("no floorplans".into()));
    }
    let camera = Camera::new(160, 120).map_err(|e| EvalError::Episodes(e.to_string()))?;
    let mut rng = Rng::stream(seed, "episodes");
    let mut episodes = Vec::with_capacity(n);
    for id in 0..n {
        let count = subtasks.0 + rng.below(subtasks.1 - subtasks.0 + 1);
        let mut kinds_here: Vec<GoalKind> = kinds.to_vec();
        let off = rng.below(kinds_here.len().max(1));
        kinds_here.rotate_left(off);
        let mut made = None;
        'floorplans: for k in 0..floorplans.len() {
            let fp = &floorplans[(id + k) % floorplans.len()];
            for attempt in 0..20u64 {
                let world_seed = seed
                    .wrapping_mul(1000)
                    .wrapping_add(id as u64 * 20 + attempt);
                if let Some(ep) = episode_in(fp, world_seed, count, &kinds_here, &camera, reach_m)?
                {
                    // In a building, the start in its floor's frame.
                    let (floor, at) = match &ep.floors {
                        Some(f) => f
                            .merged
                            .to_floor(ep.start.position())
                            .map_or((0, ep.start.position()), |p| (p.floor, p.point_in_floor)),
                        None => (0, ep.start.position()),
                    };
                    let subtasks = ep
                        .goals
                        .iter()
                        .map(|g| SubtaskSpec {
                            kind: g.kind,
                            target: g.targets.first().copied().unwrap_or(0),
                        })
                        .collect();
                    made = Some(EpisodeSpec {
                        id,
                        floorplan: fp.clone(),
                        world_seed,
                        start: StartSpec {
                            x: at.x,
                            y: at.y,
                            yaw: ep.start.yaw_rad,
                            floor,
                        },
                        subtasks,
                    });
                    break 'floorplans;
                }
            }
        }
        episodes.push(made.ok_or_else(|| {
            EvalError::Episodes(format!(
                "no floorplan hosts an episode of {count} subtasks in 20 seeds"
            ))
        })?);
    }
    Ok(EpisodeSet {
        version: 1,
        budget: Some(budget),
        episodes,
    })
}

/// Rebuilds an episode's world and goals.
pub fn realise(spec: &EpisodeSpec, camera: &Camera) -> Result<Episode, EvalError> {
    let (world, floors, main) = if is_building(&spec.floorplan) {
        let floors = Arc::new(EpisodeFloors::new(building_of(
            &spec.floorplan,
            spec.world_seed,
        )?)?);
        let main = floors.merged.main.clone();
        (Arc::new(floors.merged.world.clone()), Some(floors), main)
    } else {
        let world = Arc::new(world_of(&spec.floorplan, spec.world_seed)?);
        let main = world.main_component();
        (world, None, main)
    };
    let mut goals: Vec<TaskGoal> = Vec::new();
    for s in &spec.subtasks {
        let o = world.objects.get(s.target as usize).ok_or_else(|| {
            EvalError::Episodes(format!(
                "episode {}: no object {} in {}",
                spec.id, s.target, spec.floorplan
            ))
        })?;
        let g = match s.kind {
            GoalKind::Object => Some(object_goal(&world, &main, &o.category)),
            GoalKind::Description => description_goal(&world, &main, s.target),
            GoalKind::Image => image_goal(&world, &main, s.target, camera),
        };
        let g = g.ok_or_else(|| {
            EvalError::Episodes(format!(
                "episode {}: no {:?} goal for object {}",
                spec.id, s.kind, s.target
            ))
        })?;
        goals.push(g.with_look_alikes(&world, &main));
    }
    let at = nalgebra::Point2::new(spec.start.x, spec.start.y);
    let start_in_world = match &floors {
        Some(f) => f
            .merged
            .to_merged(ssmg_plan::FloorPoint::new(spec.start.floor, at))
            .ok_or_else(|| {
                EvalError::Episodes(format!(
                    "episode {}: the start is on floor {}, {} has {}",
                    spec.id,
                    spec.start.floor,
                    spec.floorplan,
                    f.building.floors().len()
                ))
            })?,
        None if spec.start.floor != 0 => {
            return Err(EvalError::Episodes(format!(
                "episode {}: the start is on floor {}, {} has one",
                spec.id, spec.start.floor, spec.floorplan
            )));
        }
        None => at,
    };
    let start = Pose2::new(start_in_world.x, start_in_world.y, spec.start.yaw);
    if main.at_point(start.position()) != Some(&true) {
        return Err(EvalError::Episodes(format!(
            "episode {}: the start ({:.2}, {:.2}) is not on {}'s navigable space",
            spec.id, spec.start.x, spec.start.y, spec.floorplan
        )));
    }
    Ok(Episode {
        world,
        start,
        goals,
        floors,
    })
}

/// How to run a method.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// The method.
    pub variant: Variant,
    /// Success radius, metres.
    pub radius_m: f64,
    /// Steps per subtask.
    pub budget: u32,
    /// Camera resolution.
    pub camera: (usize, usize),
    /// The simulated reasoner's quality.
    pub quality: ReasonerQuality,
    /// Seed of noise and models.
    pub seed: u64,
    /// How the navigator asks its reasoner.
    pub vlm: VlmSettings,
    /// How the navigator chooses the next floor in a building of several.
    pub floor_order: ssmg_policy::FloorOrder,
    /// What the long-horizon planner reads as a frontier's chance of leading to the
    /// target ([`ssmg_policy::Experimental::frontier_prior`]).
    pub frontier_prior: ssmg_policy::FrontierPrior,
    /// The camera's depth sensor.
    pub sensor: crate::sim::DepthSensor,
    /// The navigator's parameters the fields above do not set (what a configuration
    /// file says; [`NavigatorConfig::default`] otherwise).
    pub navigator: NavigatorConfig,
}

/// How the navigator asks its reasoner: batches, reuse, budget.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VlmSettings {
    /// Nodes or candidates one question carries (the simulated reasoner's
    /// [`SimReasoner::batch_size`]); 1 asks about one at a time.
    pub batch_size: usize,
    /// Questions per subtask ([`NavigatorConfig::vlm_budget`]).
    pub budget: Option<u32>,
    /// Whether beliefs are reused across subtasks ([`NavigatorConfig::reuse_beliefs`]).
    pub reuse_beliefs: bool,
    /// What a stop takes ([`ssmg_policy::Experimental::stop_rule`]).
    pub stop_rule: ssmg_policy::StopRule,
    /// Steps before a judged candidate is judged again
    /// ([`NavigatorConfig::reverify_after_steps`]).
    pub reverify_after_steps: u32,
}

impl Default for VlmSettings {
    fn default() -> Self {
        let nav = NavigatorConfig::default();
        Self {
            batch_size: 1,
            budget: nav.vlm_budget,
            reuse_beliefs: nav.reuse_beliefs,
            stop_rule: nav.experimental.stop_rule,
            reverify_after_steps: nav.reverify_after_steps,
        }
    }
}

/// One episode's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Index in the set.
    pub id: usize,
    /// Its floorplan.
    pub floorplan: String,
    /// Per subtask.
    pub subtasks: Vec<SubtaskRecord>,
}

/// Makes the reasoner for an episode from its seed.
pub type ReasonerFactory =
    dyn Fn(u64) -> Result<Box<dyn ssmg_vlm::Reasoner + Send>, EvalError> + Sync;

/// Models that replace the simulated ones in an episode (a user's model server, say);
/// a part left `None` stays simulated.
#[derive(Default)]
pub struct ModelParts {
    /// Node beliefs and verification.
    pub reasoner: Option<Box<dyn ssmg_vlm::Reasoner + Send>>,
    /// Objects in the image.
    pub detector: Option<Box<dyn ssmg_map::Detector + Send>>,
    /// The value map's relevance.
    pub scorer: Option<Box<dyn ssmg_map::RelevanceScorer + Send>>,
    /// Captions of detected objects.
    pub captioner: Option<Box<dyn ssmg_map::Captioner + Send>>,
    /// What an open-vocabulary detector among them looks for
    /// ([`ssmg_policy::vlm_models::VlmDetector`]): set as each subtask begins to its
    /// goal's category, these fixed ones, and those in memory.
    pub categories: Option<(Categories, Vec<String>)>,
}

impl std::fmt::Debug for ModelParts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelParts")
            .field("reasoner", &self.reasoner.is_some())
            .field("detector", &self.detector.is_some())
            .field("scorer", &self.scorer.is_some())
            .field("captioner", &self.captioner.is_some())
            .finish_non_exhaustive()
    }
}

impl ModelParts {
    /// Puts the parts that are there into `nav`'s models; the categories' handle back.
    pub fn install(self, nav: &mut ssmg_policy::Navigator) -> Option<(Categories, Vec<String>)> {
        let m = nav.models_mut();
        if let Some(r) = self.reasoner {
            m.reasoner = r;
        }
        if let Some(d) = self.detector {
            m.detector = d;
        }
        if let Some(s) = self.scorer {
            m.scorer = s;
        }
        if let Some(c) = self.captioner {
            m.captioner = c;
        }
        self.categories
    }

    /// Installs the parts in `nav` and runs the episode ([`run_episode`]), setting what
    /// an open-vocabulary detector among them looks for as each subtask begins.
    pub fn run(
        self,
        episode: &crate::sim::Episode,
        nav: &mut ssmg_policy::Navigator,
        base: &mut crate::sim::SimBase,
        sim: &SimConfig,
        observer: &mut dyn EpisodeObserver,
    ) -> Result<Vec<SubtaskRecord>, ssmg_policy::PolicyError> {
        match self.install(nav) {
            Some((categories, fixed)) => {
                let mut look = LookFor {
                    categories,
                    fixed,
                    inner: observer,
                };
                run_episode(episode, nav, base, sim, &mut look)
            }
            None => run_episode(episode, nav, base, sim, observer),
        }
    }
}

/// Makes an episode's models from its seed.
pub type ModelFactory<'a> = dyn Fn(u64) -> Result<ModelParts, EvalError> + Sync + 'a;

/// An observer that sets what an open-vocabulary detector looks for as each subtask
/// begins (the goal's category, the fixed ones, those in memory), then tells `inner`.
pub struct LookFor<'a> {
    /// The detector's categories.
    pub categories: Categories,
    /// Always looked for.
    pub fixed: Vec<String>,
    /// The observer told after.
    pub inner: &'a mut dyn EpisodeObserver,
}

impl std::fmt::Debug for LookFor<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LookFor")
            .field("fixed", &self.fixed)
            .finish_non_exhaustive()
    }
}

impl EpisodeObserver for LookFor<'_> {
    fn subtask_started(
        &mut self,
        index: usize,
        goal: &TaskGoal,
        nav: &ssmg_policy::Navigator,
        base: &crate::sim::SimBase,
    ) {
        self.categories
            .set_for_goal(&goal.goal.category, &self.fixed, nav.memory());
        self.inner.subtask_started(index, goal, nav, base);
    }
    fn step(
        &mut self,
        nav: &ssmg_policy::Navigator,
        base: &crate::sim::SimBase,
        outcome: &ssmg_policy::StepOutcome,
        events: &[ssmg_policy::NavEvent],
    ) {
        self.inner.step(nav, base, outcome, events);
    }
    fn step_time(&mut self, step: std::time::Duration) {
        self.inner.step_time(step);
    }
    fn subtask_ended(
        &mut self,
        record: &SubtaskRecord,
        nav: &ssmg_policy::Navigator,
        base: &crate::sim::SimBase,
    ) {
        self.inner.subtask_ended(record, nav, base);
    }
}

/// The seed of the noise and models of episode `id` in a run seeded `run_seed` (what
/// [`run_one`] uses, for callers that rebuild its base and models).
pub const fn episode_seed(run_seed: u64, id: usize) -> u64 {
    run_seed ^ (id as u64).wrapping_mul(0x9e37_79b9)
}

/// Runs one episode with a method (the simulated reasoner of `cfg.quality` unless a
/// factory is given).
pub fn run_one(
    spec: &EpisodeSpec,
    cfg: &RunConfig,
    factory: Option<&ReasonerFactory>,
) -> Result<EpisodeResult, EvalError> {
    run_one_observed(spec, cfg, factory, &mut NoObserver)
}

/// [`run_one`], with an observer of every subtask and step (for analyses of the very
/// runs `ssmg eval` scores).
pub fn run_one_observed(
    spec: &EpisodeSpec,
    cfg: &RunConfig,
    factory: Option<&ReasonerFactory>,
    observer: &mut dyn EpisodeObserver,
) -> Result<EpisodeResult, EvalError> {
    match factory {
        None => run_one_with(spec, cfg, None, observer),
        Some(f) => {
            let parts = |seed: u64| {
                Ok(ModelParts {
                    reasoner: Some(f(seed)?),
                    ..ModelParts::default()
                })
            };
            run_one_with(spec, cfg, Some(&parts), observer)
        }
    }
}

/// [`run_one_observed`] with any of the models replaced by `models`' (a model server's
/// detector, scorer, captioner or reasoner); the rest simulated.
pub fn run_one_with(
    spec: &EpisodeSpec,
    cfg: &RunConfig,
    models: Option<&ModelFactory<'_>>,
    observer: &mut dyn EpisodeObserver,
) -> Result<EpisodeResult, EvalError> {
    let mut sim = SimConfig::at(cfg.camera.0, cfg.camera.1)
        .map_err(|e| EvalError::Episodes(e.to_string()))?;
    sim.success_radius_m = cfg.radius_m;
    sim.sensor = cfg.sensor;
    let ep = realise(spec, &sim.camera)?;
    let seed = episode_seed(cfg.seed, spec.id);
    let mut base = sim.base(&ep, seed)?;
    if !cfg.navigator.memory.occupancy.footprint.is_empty() {
        let footprint = cfg
            .navigator
            .memory
            .occupancy
            .footprint()
            .map_err(|e| EvalError::Episodes(e.to_string()))?;
        base.set_footprint(footprint);
        base.start_where_it_turns();
    }
    let nav_cfg = NavigatorConfig {
        variant: cfg.variant,
        floor_order: cfg.floor_order,

        step_budget: cfg.budget,
        vlm_budget: cfg.vlm.budget,
        reuse_beliefs: cfg.vlm.reuse_beliefs,
        experimental: ssmg_policy::Experimental {
            frontier_prior: cfg.frontier_prior,
            stop_rule: cfg.vlm.stop_rule,
        },
        reverify_after_steps: cfg.vlm.reverify_after_steps,
        ..cfg.navigator.clone()
    };
    let reasoner = Box::new(SimReasoner {
        batch_size: cfg.vlm.batch_size,
        ..SimReasoner::new(seed, cfg.quality)
    });
    let mut nav = EpisodeNavigator::for_episode(&ep, &base, &sim, reasoner, seed)
        .config(nav_cfg)
        .build()?;
    let parts = match models {
        Some(f) => f(seed)?,
        None => ModelParts::default(),
    };
    let subtasks = parts.run(&ep, &mut nav, &mut base, &sim, observer)?;
    Ok(EpisodeResult {
        id: spec.id,
        floorplan: spec.floorplan.clone(),
        subtasks,
    })
}

/// Success rate and SPL of a group of subtasks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rates {
    /// Success rate.
    pub sr: f64,
    /// Mean SPL.
    pub spl: f64,
    /// Subtasks counted.
    pub n: usize,
}

fn rates<'a>(it: impl Iterator<Item = &'a SubtaskRecord>) -> Rates {
    let (mut n, mut s, mut spl) = (0usize, 0usize, 0.0);
    for r in it {
        n += 1;
        s += usize::from(r.success);
        spl += r.spl;
    }
    let d = n.max(1) as f64;
    Rates {
        sr: s as f64 / d,
        spl: spl / d,
        n,
    }
}

/// GOAT-Bench's metrics over episode results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Episodes.
    pub episodes: usize,
    /// Subtasks.
    pub subtasks: usize,
    /// Subtask success, averaged per episode then over episodes.
    pub s_sr: f64,
    /// Episodes whose every subtask succeeded.
    pub e_sr: f64,
    /// Mean SPL over subtasks.
    pub spl: f64,
    /// By modality.
    pub per_modality: std::collections::BTreeMap<String, Rates>,
    /// By subtask index (1-based).
    pub per_index: Vec<(usize, Rates)>,
    /// Reasoner calls per subtask.
    pub vlm_calls_per_subtask: f64,
    /// Reasoner calls that failed, in all.
    pub vlm_failed: u64,
    /// Per subtask, by kind: belief and verification questions, beliefs reused,
    /// questions a budget refused.
    pub vlm_per_subtask: QuestionRates,
    /// Steps in all.
    pub steps: u64,
    /// Subtasks whose target was on the robot's floor when they began (in a world of
    /// one floor, all of them).
    pub same_floor: FloorRates,
    /// Subtasks whose target was on another floor.
    pub cross_floor: FloorRates,
}

/// Success and SPL of the subtasks of one kind of floor change ([`Metrics::same_floor`],
/// [`Metrics::cross_floor`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FloorRates {
    /// Subtasks counted.
    pub subtasks: usize,
    /// Their success rate (over subtasks: a group of subtasks drawn from many
    /// episodes has no per-episode average).
    pub s_sr: f64,
    /// Their mean SPL.
    pub spl: f64,
}

impl From<Rates> for FloorRates {
    fn from(r: Rates) -> Self {
        Self {
            subtasks: r.n,
            s_sr: r.sr,
            spl: r.spl,
        }
    }
}

/// [`ssmg_policy::Questions`] averaged over subtasks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct QuestionRates {
    /// Belief questions (a batch is one).
    pub beliefs: f64,
    /// Verification questions.
    pub verifications: f64,
    /// Beliefs reused from earlier subtasks.
    pub reused: f64,
    /// Questions the budget refused.
    pub refused: f64,
}

/// Computes the metrics.
pub fn metrics(results: &[EpisodeResult]) -> Metrics {
    let all: Vec<&SubtaskRecord> = results.iter().flat_map(|e| e.subtasks.iter()).collect();
    let per_ep: Vec<f64> = results
        .iter()
        .map(|e| rates(e.subtasks.iter()).sr)
        .collect();
    let e_sr = results
        .iter()
        .filter(|e| e.subtasks.iter().all(|r| r.success))
        .count() as f64
        / results.len().max(1) as f64;
    let mut per_modality = std::collections::BTreeMap::new();
    for k in [GoalKind::Object, GoalKind::Image, GoalKind::Description] {
        per_modality.insert(
            k.name().to_owned(),
            rates(all.iter().copied().filter(|r| r.kind == k)),
        );
    }
    let max_index = all.iter().map(|r| r.index).max().map_or(0, |m| m + 1);
    let per_index = (0..max_index)
        .map(|i| (i + 1, rates(all.iter().copied().filter(|r| r.index == i))))
        .collect();
    Metrics {
        episodes: results.len(),
        subtasks: all.len(),
        s_sr: per_ep.iter().sum::<f64>() / per_ep.len().max(1) as f64,
        e_sr,
        spl: rates(all.iter().copied()).spl,
        per_modality,
        per_index,
        vlm_calls_per_subtask: all.iter().map(|r| f64::from(r.vlm_calls)).sum::<f64>()
            / all.len().max(1) as f64,
        vlm_failed: all.iter().map(|r| u64::from(r.vlm_failed)).sum(),
        vlm_per_subtask: {
            let mean = |f: fn(&ssmg_policy::Questions) -> u32| {
                all.iter().map(|r| f64::from(f(&r.vlm))).sum::<f64>() / all.len().max(1) as f64
            };
            QuestionRates {
                beliefs: mean(|q| q.beliefs),
                verifications: mean(|q| q.verifications),
                reused: mean(|q| q.reused),
                refused: mean(|q| q.refused),
            }
        },
        steps: all.iter().map(|r| u64::from(r.steps)).sum(),
        same_floor: rates(all.iter().copied().filter(|r| r.cross_floor != Some(true))).into(),
        cross_floor: rates(all.iter().copied().filter(|r| r.cross_floor == Some(true))).into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(index: usize, kind: GoalKind, success: bool, spl: f64) -> SubtaskRecord {
        SubtaskRecord {
            index,
            kind,
            goal: String::new(),
            success,
            steps: 10,
            path_m: 1.0,
            shortest_m: 1.0,
            spl,
            vlm_calls: 2,
            vlm: ssmg_policy::Questions::default(),
            vlm_failed: 0,
            stop_distance_m: 0.0,
            end: "stopped".into(),
            end_reason: String::new(),
            end_tag: String::new(),
            target_in_memory: success,
            cross_floor: None,
            look_alikes: 0,
            at_look_alike: false,
        }
    }

    #[test]
    fn metrics_follow_the_goat_bench_definitions() {
        let a = EpisodeResult {
            id: 0,
            floorplan: "x".into(),
            subtasks: vec![
                rec(0, GoalKind::Object, true, 1.0),
                rec(1, GoalKind::Image, true, 0.5),
            ],
        };
        let b = EpisodeResult {
            id: 1,
            floorplan: "x".into(),
            subtasks: vec![
                rec(0, GoalKind::Object, false, 0.0),
                rec(1, GoalKind::Description, true, 0.5),
                rec(2, GoalKind::Object, true, 1.0),
                rec(3, GoalKind::Object, false, 0.0),
            ],
        };
        let m = metrics(&[a, b]);
        // s-SR per episode, then over episodes: (1 + 0.5) / 2.
        assert!((m.s_sr - 0.75).abs() < 1e-12);
        assert!((m.e_sr - 0.5).abs() < 1e-12);
        assert!((m.spl - 3.0 / 6.0).abs() < 1e-12);
        assert_eq!(m.subtasks, 6);
        assert!((m.per_modality["object"].sr - 0.5).abs() < 1e-12);
        assert_eq!(m.per_index.len(), 4);
        assert!((m.per_index[0].1.sr - 0.5).abs() < 1e-12);
        assert!((m.vlm_calls_per_subtask - 2.0).abs() < 1e-12);
        assert_eq!(metrics(&[]).episodes, 0);
    }

    #[test]
    fn a_floorplan_too_small_for_an_episode_passes_it_on() {
        let Some(dir) = ssmg_map::testing::floorplans_dir() else {
            return;
        };
        // A 4 x 3 m arena cannot hold five targets 3 m apart.
        let tiny = dir.join("ros_maps/lse_arena.yaml").display().to_string();
        let set = generate_set(
            &[tiny.clone(), "generated:house".into()],
            2,
            5,
            (5, 5),
            &[GoalKind::Object],
            500,
        )
        .unwrap();
        assert!(
            set.episodes
                .iter()
                .all(|e| e.floorplan == "generated:house")
        );
        assert!(matches!(
            generate_set(&[tiny], 1, 5, (5, 5), &[GoalKind::Object], 500),
            Err(EvalError::Episodes(_))
        ));
    }

    #[test]
    fn targets_lie_within_the_reach_of_the_sets_budget() {
        // An 80-step budget reaches the smallest reach, 10 m: a fraction of a
        // generated office.
        let budget = 80;
        let set = generate_set(
            &["generated:office".into()],
            2,
            11,
            (2, 2),
            &[GoalKind::Description],
            budget,
        )
        .unwrap();
        let cam = Camera::new(64, 48).unwrap();
        for e in &set.episodes {
            let ep = realise(e, &cam).unwrap();
            let nav = ep.world.main_component();
            let mut from = ep.start.position();
            for g in &ep.goals {
                let d = crate::sim::geodesic_to_nearest(&nav, from, &g.viewpoints);
                // The snap of `from` to the nearest navigable cell is within a cell.
                assert!(
                    d <= reach_for_budget(budget) + 0.1,
                    "episode {}: {d:.1} m",
                    e.id
                );
                // The next subtask begins at this goal's nearest viewpoint.
                let start = nav.spec().cell_of(from).unwrap();
                let start = ssmg_plan::nearest_navigable(&nav, start, 10).unwrap();
                let field = ssmg_plan::distance_field_m(&nav, start);
                let at = |v: &nalgebra::Point2<f64>| {
                    nav.spec()
                        .cell_of(*v)
                        .and_then(|c| nav.spec().index(c))
                        .map_or(f32::INFINITY, |i| field[i])
                };
                from = *g
                    .viewpoints
                    .iter()
                    .min_by(|a, b| at(a).total_cmp(&at(b)))
                    .unwrap();
            }
        }
        assert!(matches!(
            generate_set(
                &["generated:house".into()],
                1,
                1,
                (1, 1),
                &[GoalKind::Object],
                0
            ),
            Err(EvalError::Episodes(_))
        ));
    }

    #[test]
    fn an_episode_set_round_trips_through_json_and_names_real_objects() {
        let set = generate_set(
            &["generated:house".into()],
            2,
            5,
            (2, 3),
            &[GoalKind::Object, GoalKind::Image],
            500,
        )
        .unwrap();
        assert_eq!(set.budget, Some(500));
        let text = serde_json::to_string(&set).unwrap();
        let back: EpisodeSet = serde_json::from_str(&text).unwrap();
        assert_eq!(back, set);
        // A set without a budget writes none (older sets read the same); one with a
        // budget keeps it, and a budget out of range is refused by the check.
        let older = EpisodeSet {
            budget: None,
            ..set.clone()
        };
        assert!(!serde_json::to_string(&older).unwrap().contains("budget"));
        let fixed = EpisodeSet {
            budget: Some(750),
            ..set.clone()
        };
        let text = serde_json::to_string(&fixed).unwrap();
        assert_eq!(
            serde_json::from_str::<EpisodeSet>(&text).unwrap().budget,
            Some(750)
        );
        assert!(fixed.check().is_ok());
        for b in [0, MAX_SET_BUDGET + 1] {
            let bad = EpisodeSet {
                budget: Some(b),
                ..set.clone()
            };
            assert!(bad.check().unwrap_err().to_string().contains("budget"));
        }
        let cam = Camera::new(64, 48).unwrap();
        for e in &set.episodes {
            let ep = realise(e, &cam).unwrap();
            assert_eq!(ep.goals.len(), e.subtasks.len());
        }
        let mut broken = set.episodes[0].clone();
        broken.subtasks[0].target = 9999;
        assert!(matches!(
            realise(&broken, &cam),
            Err(EvalError::Episodes(_))
        ));
    }

    #[test]
    fn building_sets_start_on_a_floor_and_reach_targets_through_the_connectors() {
        let budget = 1000;
        let set = generate_set(
            &["generated:building".into()],
            3,
            4,
            (4, 4),
            &[GoalKind::Object, GoalKind::Description],
            budget,
        )
        .unwrap();
        let text = serde_json::to_string(&set).unwrap();
        assert_eq!(serde_json::from_str::<EpisodeSet>(&text).unwrap(), set);
        let cam = Camera::new(64, 48).unwrap();
        let mut cross = 0;
        for e in &set.episodes {
            let ep = realise(e, &cam).unwrap();
            let f = ep.floors.as_ref().expect("a building has floors");
            // The start is in its floor's frame in the set, in the merged frame here.
            let at = f.merged.to_floor(ep.start.position()).unwrap();
            assert_eq!(at.floor, e.start.floor);
            assert!((at.point_in_floor.x - e.start.x).abs() < 1e-9);
            let mut from = ep.start.position();
            for (i, g) in ep.goals.iter().enumerate() {
                let d = f.geodesic_to_nearest(from, &g.viewpoints);
                assert!(
                    d <= reach_for_budget(budget) + 0.1,
                    "episode {}: {d:.1} m",
                    e.id
                );
                let here = f.merged.to_floor(from).unwrap().floor;
                cross += usize::from(ep.is_cross_floor(i, here));
                // The next subtask begins at this goal's nearest viewpoint.
                let fp = f.merged.to_floor(from).unwrap();
                let targets: Vec<_> = g
                    .viewpoints
                    .iter()
                    .map(|&v| f.merged.to_floor(v).unwrap())
                    .collect();
                let (k, _) = f.building.nearest_of(fp, &targets).unwrap();
                from = g.viewpoints[k];
            }
        }
        assert!(cross > 0, "no subtask of the set changes floors");
        // A start on a floor the building lacks, or on a floor of a one-floor plan.
        let mut bad = set.episodes[0].clone();
        bad.start.floor = 7;
        assert!(
            realise(&bad, &cam)
                .unwrap_err()
                .to_string()
                .contains("floor 7")
        );
        let one = generate_set(
            &["generated:house".into()],
            1,
            4,
            (1, 1),
            &[GoalKind::Object],
            500,
        )
        .unwrap();
        assert!(!serde_json::to_string(&one).unwrap().contains("\"floor\":"));
        let mut bad = one.episodes[0].clone();
        bad.start.floor = 1;
        assert!(
            realise(&bad, &cam)
                .unwrap_err()
                .to_string()
                .contains("has one")
        );
        assert!(world_of("generated:building", 1).is_err());
    }

    #[test]
    fn metrics_split_subtasks_by_whether_their_target_was_on_another_floor() {
        let mut recs = vec![
            rec(0, GoalKind::Object, true, 1.0),
            rec(1, GoalKind::Object, false, 0.0),
            rec(2, GoalKind::Object, true, 0.5),
        ];
        let one = metrics(&[EpisodeResult {
            id: 0,
            floorplan: "x".into(),
            subtasks: recs.clone(),
        }]);
        // One floor: every subtask is a same-floor one.
        assert_eq!(one.same_floor.subtasks, 3);
        assert_eq!(one.cross_floor.subtasks, 0);
        recs[0].cross_floor = Some(false);
        recs[1].cross_floor = Some(true);
        recs[2].cross_floor = Some(true);
        let m = metrics(&[EpisodeResult {
            id: 0,
            floorplan: "x".into(),
            subtasks: recs,
        }]);
        assert_eq!(m.same_floor.subtasks, 1);
        assert!((m.same_floor.s_sr - 1.0).abs() < 1e-12);
        assert_eq!(m.cross_floor.subtasks, 2);
        assert!((m.cross_floor.s_sr - 0.5).abs() < 1e-12);
        assert!((m.cross_floor.spl - 0.25).abs() < 1e-12);
        let json = serde_json::to_value(m.cross_floor).unwrap();
        for key in ["subtasks", "s_sr", "spl"] {
            assert!(json.get(key).is_some(), "{key}");
        }
    }
}
