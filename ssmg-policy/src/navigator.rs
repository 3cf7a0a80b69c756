//! The navigator: one step at a time, four stages.

use std::collections::{BTreeMap, VecDeque};

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_graph::{Memory, NodeRole};
use ssmg_map::{
    Captioner, Cell, CellState, Detector, Grid, GridSpec, ObjectId, ObjectInstance,
    RelevanceScorer, ValueMap, frontiers,
};
use ssmg_plan::{
    Problem, VisitOrderSolver, astar, geodesic_matrix, lookahead, nearest_navigable, reachable_from,
};
use ssmg_skeleton::NodeId;
use ssmg_vlm::{
    CandidateContext, CandidateView, EndpointEvidence, Goal, NodeContext, NodeKind, ObjectEntry,
    Reasoner, Source,
};

use crate::PolicyError;
use crate::config::NavigatorConfig;
use crate::control::Controller;
use crate::driver::{Action, Command, DriverObservation, Pose2};
use crate::safety::SafetyFilter;

/// A goal with the category it is an instance of (GOAT-Bench gives the category with
/// every goal; retrieval looks it up in memory, the value map scores it).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NavGoal {
    /// What the reasoner is asked about.
    pub goal: Goal,
    /// The target's category.
    pub category: String,
}

impl NavGoal {
    /// An object-category goal.
    pub fn object(category: impl Into<String>) -> Self {
        let category = category.into();
        Self {
            goal: Goal::Object {
                category: category.clone(),
            },
            category,
        }
    }
}

/// Where the navigator is in the method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Stage {
    /// No goal yet.
    Idle,
    /// A new goal: looking the target up in memory.
    Retrieval,
    /// Visiting frontiers.
    Exploring,
    /// Visiting junctions and endpoints of the memory graph, spinning at each.
    Revisiting,
    /// Going to a verified target object.
    Waypoint,
    /// The subtask is over (stopped).
    Done,
}

/// What the navigator is heading for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Target {
    /// An object of the object map.
    Object(ObjectId),
    /// A frontier point.
    Frontier(Point2<f64>),
    /// A memory-graph node.
    Node(NodeId),
}

/// Which fallback the navigator took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RecoveryKind {
    /// A* found no path to the target: it is given up for this subtask.
    Unreachable,
    /// No progress toward the target for `stuck_steps` steps: given up.
    Stuck,
    /// The reasoner failed: the value-map belief (nodes) or "not verified" (objects)
    /// was used instead.
    ReasonerFailed,
    /// A perception model or the map rejected this step's observation: the step went
    /// on with the maps as they were.
    PerceptionFailed,
    /// Stage transitions did not settle within one step: stopped rather than loop.
    NoDecision,
    /// A forward step did not move the robot: what it hit is now on the map.
    Bumped,
}

/// Something a caller may want to log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum NavEvent {
    /// A stage transition.
    Stage {
        /// Step of the subtask.
        step: u32,
        /// Stage left.
        from: Stage,
        /// Stage entered.
        to: Stage,
        /// Why.
        reason: String,
        /// The chosen target, if any.
        target: Option<Target>,
    },
    /// A fallback.
    Recovery {
        /// Step of the subtask.
        step: u32,
        /// Which.
        kind: RecoveryKind,
        /// The target concerned.
        target: Option<Target>,
        /// Details.
        detail: String,
    },
    /// A node belief from the reasoner (or its fallback).
    Belief {
        /// Step of the subtask.
        step: u32,
        /// The node.
        node: NodeId,
        /// Belief, 0 to 10.
        value: f64,
        /// The reasoner's reason.
        reason: String,
        /// Whether it came from the model, a cache, or a fallback (`None`: the
        /// navigator's own value-map fallback after a reasoner error).
        source: Option<String>,
    },
    /// A verification of a candidate object.
    Verification {
        /// Step of the subtask.
        step: u32,
        /// The object.
        object: ObjectId,
        /// The verdict.
        is_target: bool,
        /// Its confidence.
        confidence: f64,
    },
}

/// How a subtask ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SubtaskEnd {
    /// The navigator called stop.
    Stopped,
    /// The step budget ran out (the last command is a stop).
    BudgetExhausted,
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The command for the driver.
    pub command: Command,
    /// The stage after this step.
    pub stage: Stage,
    /// Set on the step that ends the subtask.
    pub end: Option<SubtaskEnd>,
}

/// The models the navigator asks.
pub struct Models {
    /// Objects in the image.
    pub detector: Box<dyn Detector>,
    /// Image-text relevance for the value map.
    pub scorer: Box<dyn RelevanceScorer>,
    /// Captions of detected objects.
    pub captioner: Box<dyn Captioner>,
    /// Node beliefs and candidate verification.
    pub reasoner: Box<dyn Reasoner>,
}

impl std::fmt::Debug for Models {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Models { .. }")
    }
}

#[derive(Debug, Clone, Copy)]
enum Visit {
    Node(NodeId),
    Spin,
}

#[derive(Debug, Clone, Copy)]
struct Judgement {
    views: u64,
    errors: u32,
}

#[derive(Debug, Clone, Copy)]
struct Progress {
    goal: Point2<f64>,
    best_m: f64,
    since: u32,
}

enum Go {
    Command(Command),
    Reached,
    Failed(RecoveryKind, String),
}

// Frontier points this close count as the same one from step to step.
const SAME_POINT_M: f64 = 0.5;
// A transition-only step that does not settle after this many stages is a bug guard.
const MAX_TRANSITIONS_PER_STEP: usize = 8;
// Verification errors on one object before it is given up.
const MAX_VERIFY_ERRORS: u32 = 3;

/// The SSMG-Nav navigator: feed it one observation per step, send the returned
/// command to the base.
///
/// Stages (DESIGN.md): *retrieval* on a new goal (same-category objects in memory,
/// verified best first), *exploring* while frontiers remain (frontier points scored
/// from the value map, ordered by the planner, replanned every step), *revisiting*
/// when memory holds no match and exploration is done (endpoint beliefs, then junction
/// beliefs with their endpoints' evidence; junctions in planned order with a spin at
/// each and their endpoints after), *waypoint navigation* to a verified object (A*,
/// lookahead point, controller; stop within the stop distance with the object in
/// view). A verified detection in any stage switches to waypoint navigation.
/// [`Navigator::next_goal`] starts a subtask and keeps the memory (except for the
/// value-map variant, which forgets by design). Every transition and fallback is a
/// [`NavEvent`] ([`Navigator::take_events`]).
pub struct Navigator {
    config: NavigatorConfig,
    initial_spec: GridSpec,
    memory: Memory,
    value: ValueMap,
    models: Models,
    controller: Box<dyn Controller>,
    solver: Box<dyn VisitOrderSolver>,
    safety: Option<SafetyFilter>,
    goal: Option<NavGoal>,
    stage: Stage,
    resume: Stage,
    steps: u32,
    questions: u32,
    target: Option<Target>,
    blocked: Vec<Target>,
    judged: BTreeMap<ObjectId, Judgement>,
    queue: Option<VecDeque<Visit>>,
    pending_turns: u32,
    spun_at: Vec<Point2<f64>>,
    last_command: Option<Command>,
    last_pose: Option<Pose2>,
    bumps: u32,
    progress: Option<Progress>,
    events: Vec<NavEvent>,
    nav: Grid<bool>,
    // The cells reachable from the robot over `nav`, computed at most once per step
    // (`None` until asked for after `nav` changed).
    reach: std::cell::OnceCell<Option<Grid<bool>>>,
    pose: Pose2,
    hfov_rad: f64,
    path: Vec<Point2<f64>>,
    order: Vec<Point2<f64>>,
}

impl std::fmt::Debug for Navigator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Navigator")
            .field("stage", &self.stage)
            .field("steps", &self.steps)
            .field("target", &self.target)
            .finish_non_exhaustive()
    }
}

impl Navigator {
    /// A navigator with an empty memory over `spec` (it grows as needed).
    pub fn new(
        config: NavigatorConfig,
        spec: GridSpec,
        models: Models,
        controller: Box<dyn Controller>,
        solver: Box<dyn VisitOrderSolver>,
    ) -> Result<Self, PolicyError> {
        let memory = Memory::new(spec, config.memory)?;
        Self::with_memory(config, memory, models, controller, solver)
    }

    /// A navigator that starts from a memory (a loaded file: a robot resuming in a
    /// building it knows).
    pub fn with_memory(
        config: NavigatorConfig,
        memory: Memory,
        models: Models,
        controller: Box<dyn Controller>,
        solver: Box<dyn VisitOrderSolver>,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        let spec = *memory.occupancy().spec();
        let nav = memory.occupancy().navigable_mask();
        Ok(Self {
            config,
            initial_spec: spec,
            value: ValueMap::new(spec),
            memory,
            models,
            controller,
            solver,
            safety: None,
            goal: None,
            stage: Stage::Idle,
            resume: Stage::Exploring,
            steps: 0,
            questions: 0,
            target: None,
            blocked: Vec::new(),
            judged: BTreeMap::new(),
            queue: None,
            pending_turns: 0,
            spun_at: Vec::new(),
            last_command: None,
            last_pose: None,
            bumps: 0,
            progress: None,
            events: Vec::new(),
            nav,
            reach: std::cell::OnceCell::new(),
            pose: Pose2::default(),
            hfov_rad: 79f64.to_radians(),
            path: Vec::new(),
            order: Vec::new(),
        })
    }

    /// Filters velocity commands through a safety filter (wheeled bases).
    #[must_use]
    pub fn with_safety(mut self, filter: SafetyFilter) -> Self {
        self.safety = Some(filter);
        self
    }

    /// The parameters.
    pub const fn config(&self) -> &NavigatorConfig {
        &self.config
    }

    /// The memory.
    pub const fn memory(&self) -> &Memory {
        &self.memory
    }

    /// The current goal's value map.
    pub const fn value_map(&self) -> &ValueMap {
        &self.value
    }

    /// The models (to read a reasoner's ledger, say).
    pub const fn models(&self) -> &Models {
        &self.models
    }

    /// The current stage.
    pub const fn stage(&self) -> Stage {
        self.stage
    }

    /// The current target.
    pub const fn target(&self) -> Option<Target> {
        self.target
    }

    /// Steps taken in this subtask.
    pub const fn steps(&self) -> u32 {
        self.steps
    }

    /// Questions asked of the reasoner in this subtask (beliefs and verifications).
    pub const fn reasoner_calls(&self) -> u32 {
        self.questions
    }

    /// The last planned path (A*, world points).
    pub fn path(&self) -> &[Point2<f64>] {
        &self.path
    }

    /// The last planned visit order (frontier points or nodes, world points).
    pub fn visit_order(&self) -> &[Point2<f64>] {
        &self.order
    }

    /// Events since the last call.
    pub fn take_events(&mut self) -> Vec<NavEvent> {
        std::mem::take(&mut self.events)
    }

    /// Starts a subtask. Memory is kept (for the value-map variant it is reset, by
    /// design); the value map restarts for the new target.
    pub fn next_goal(&mut self, goal: NavGoal) -> Result<(), PolicyError> {
        if !self.config.variant.keeps_memory() {
            self.memory = Memory::new(self.initial_spec, self.config.memory)?;
        }
        self.value = ValueMap::new(*self.memory.occupancy().spec());
        self.steps = 0;
        self.questions = 0;
        self.target = None;
        self.blocked.clear();
        self.judged.clear();
        self.queue = None;
        self.pending_turns = 0;
        self.spun_at.clear();
        self.last_command = None;
        self.last_pose = None;
        self.progress = None;
        self.path.clear();
        self.order.clear();
        let reason = format!("new goal: {}", goal.goal.describe());
        self.goal = Some(goal);
        self.transition(Stage::Retrieval, reason);
        Ok(())
    }

    /// One step: integrates the observation, decides, returns the command.
    pub fn step(&mut self, obs: &DriverObservation) -> Result<StepOutcome, PolicyError> {
        let goal = self.goal.clone().ok_or(PolicyError::NoGoal)?;
        if self.stage == Stage::Done {
            return Ok(StepOutcome {
                command: Command::Discrete(Action::Stop),
                stage: Stage::Done,
                end: None,
            });
        }
        self.steps += 1;
        self.note_bump(obs.base_in_world);
        self.pose = obs.base_in_world;
        self.perceive(obs, &goal);
        if self.steps >= self.config.step_budget {
            self.transition(Stage::Done, "step budget exhausted".into());
            return Ok(StepOutcome {
                command: Command::Discrete(Action::Stop),
                stage: Stage::Done,
                end: Some(SubtaskEnd::BudgetExhausted),
            });
        }
        let mut command = self.decide(&goal)?;
        if let (Some(filter), Command::Velocity(v)) = (&self.safety, command) {
            let occupied = self.memory.occupancy().mask_of(CellState::Occupied);
            command = Command::Velocity(filter.filter(&occupied, &self.pose, v).velocity);
        }
        self.last_command = Some(command);
        self.last_pose = Some(self.pose);
        let end = if command.is_stop() {
            if self.stage != Stage::Done {
                self.transition(Stage::Done, "stop".into());
            }
            Some(SubtaskEnd::Stopped)
        } else {
            None
        };
        Ok(StepOutcome {
            command,
            stage: self.stage,
            end,
        })
    }

    fn transition(&mut self, to: Stage, reason: String) {
        self.events.push(NavEvent::Stage {
            step: self.steps,
            from: self.stage,
            to,
            reason,
            target: self.target,
        });
        if matches!(to, Stage::Exploring | Stage::Revisiting) {
            self.resume = to;
        }
        self.stage = to;
    }

    fn recovery(&mut self, kind: RecoveryKind, target: Option<Target>, detail: String) {
        self.events.push(NavEvent::Recovery {
            step: self.steps,
            kind,
            target,
            detail,
        });
    }

    /// A forward step that did not move the robot hit something the map does not
    /// show (too close or too low to see). The cells the disc would have swept into
    /// become occupied: those the camera never saw down to the floor, or, after three
    /// bumps in a row at one place, all of them (a bump at a door frame's corner that
    /// the map does show is the disc's geometry; marking cells seen free from afar at
    /// the first bump could close a doorway).
    fn note_bump(&mut self, now: Pose2) {
        let (Some(Command::Discrete(Action::Forward)), Some(before)) =
            (self.last_command, self.last_pose)
        else {
            self.bumps = 0;
            return;
        };
        if !(now.is_finite() && before.is_finite())
            || (now.position() - before.position()).norm() > 0.02
        {
            self.bumps = 0;
            return;
        }
        self.bumps += 1;
        let force = self.bumps >= 3;
        let occ = self.memory.occupancy_mut();
        let spec = *occ.spec();
        let r = occ.config().agent_radius_m;
        let (s, c) = now.yaw_rad.sin_cos();
        let here = now.position();
        let q = Point2::new(now.x_m + c * 0.1, now.y_m + s * 0.1);
        let n = ((r + 0.1) / spec.resolution_m()).ceil() as i64;
        let Some((qx, qy)) = spec.signed_cell_of(q) else {
            return;
        };
        let mut marked = 0;
        for y in qy - n..=qy + n {
            for x in qx - n..=qx + n {
                let Some(cell) = spec.cell_from_signed(x, y) else {
                    continue;
                };
                let p = spec.cell_center(cell);
                let swept = (p - q).norm() <= r + spec.resolution_m() && (p - here).norm() > r;
                let ahead = (p.x - here.x) * c + (p.y - here.y) * s > 0.0;
                if swept
                    && ahead
                    && (force || occ.seen_low(cell) == Some(false))
                    && occ.state(cell) != Some(CellState::Occupied)
                {
                    let _ = occ.set_state(cell, CellState::Occupied);
                    marked += 1;
                }
            }
        }
        self.recovery(
            RecoveryKind::Bumped,
            self.target,
            format!(
                "forward step blocked ({} in a row); {marked} cells ahead marked occupied",
                self.bumps
            ),
        );
    }

    fn perceive(&mut self, obs: &DriverObservation, goal: &NavGoal) {
        let frame = &obs.observation.frame;
        self.hfov_rad = f64::from(frame.intrinsics().hfov_rad());
        match self.memory.occupancy_mut().integrate(frame) {
            Ok(footprint) => {
                match self
                    .models
                    .scorer
                    .score_target(&obs.observation, &goal.category)
                {
                    Ok(score) => {
                        if let Err(e) = self.value.fuse(&footprint, score) {
                            self.recovery(
                                RecoveryKind::PerceptionFailed,
                                None,
                                format!("value map: {e}"),
                            );
                        }
                    }
                    Err(e) => {
                        self.recovery(RecoveryKind::PerceptionFailed, None, format!("scorer: {e}"));
                    }
                }
                match self.models.detector.detect(&obs.observation) {
                    Ok(detections) => {
                        for d in &detections {
                            let caption = self
                                .models
                                .captioner
                                .caption_region(&obs.observation, &d.bbox)
                                .unwrap_or_default();
                            if let Err(e) = self
                                .memory
                                .objects_mut()
                                .fuse_detection(d, frame, caption, None)
                            {
                                self.recovery(
                                    RecoveryKind::PerceptionFailed,
                                    None,
                                    format!("object map: {e}"),
                                );
                            }
                        }
                    }
                    Err(e) => self.recovery(
                        RecoveryKind::PerceptionFailed,
                        None,
                        format!("detector: {e}"),
                    ),
                }
            }
            Err(e) => self.recovery(
                RecoveryKind::PerceptionFailed,
                None,
                format!("occupancy: {e}"),
            ),
        }
        self.clear_footprint();
        if self.config.variant.uses_graph()
            && self.steps.is_multiple_of(self.config.graph_refresh_steps)
        {
            // The refresh computed this step's navigable mask already.
            self.memory.refresh();
            self.nav = self.memory.free_mask().clone();
            self.reach = std::cell::OnceCell::new();
        } else {
            self.nav.clone_from(self.memory.occupancy_mut().navigable());
            self.reach = std::cell::OnceCell::new();
        }
    }

    /// The robot stands on its footprint: unknown cells under it are free (the camera
    /// cannot see the floor at its feet).
    fn clear_footprint(&mut self) {
        if !self.pose.is_finite() {
            return;
        }
        let occ = self.memory.occupancy_mut();
        let spec = *occ.spec();
        let r = occ.config().agent_radius_m;
        let n = (r / spec.resolution_m()).ceil() as i64;
        let Some((cx, cy)) = spec.signed_cell_of(self.pose.position()) else {
            return;
        };
        for y in cy - n..=cy + n {
            for x in cx - n..=cx + n {
                let Some(c) = spec.cell_from_signed(x, y) else {
                    continue;
                };
                if (spec.cell_center(c) - self.pose.position()).norm() <= r
                    && occ.state(c) == Some(CellState::Unknown)
                {
                    let _ = occ.set_state(c, CellState::Free);
                }
            }
        }
    }

    fn decide(&mut self, goal: &NavGoal) -> Result<Command, PolicyError> {
        if matches!(self.stage, Stage::Exploring | Stage::Revisiting)
            && let Some(id) = self.verify_candidates(goal, self.config.max_verifications_per_step)
        {
            self.start_waypoint(id, "a new detection was verified as the target");
        }
        for _ in 0..MAX_TRANSITIONS_PER_STEP {
            if self.pending_turns > 0 && matches!(self.stage, Stage::Exploring | Stage::Revisiting)
            {
                self.pending_turns -= 1;
                return Ok(self.controller.spin_step());
            }
            let command = match self.stage {
                Stage::Retrieval => {
                    self.retrieval(goal);
                    None
                }
                Stage::Exploring => self.explore()?,
                Stage::Revisiting => self.revisit(goal)?,
                Stage::Waypoint => self.waypoint(),
                Stage::Done | Stage::Idle => Some(Command::Discrete(Action::Stop)),
            };
            if let Some(c) = command {
                return Ok(c);
            }
        }
        self.recovery(
            RecoveryKind::NoDecision,
            self.target,
            "stage transitions did not settle".into(),
        );
        Ok(Command::Discrete(Action::Stop))
    }

    fn start_waypoint(&mut self, id: ObjectId, reason: &str) {
        self.target = Some(Target::Object(id));
        self.progress = None;
        self.pending_turns = 0;
        self.transition(Stage::Waypoint, reason.into());
    }

    fn retrieval(&mut self, goal: &NavGoal) {
        if self.config.variant.keeps_memory()
            && let Some(id) = self.verify_candidates(goal, usize::MAX)
        {
            self.start_waypoint(id, "memory holds a verified match");
            return;
        }
        if !self.frontier_points().is_empty() {
            self.transition(
                Stage::Exploring,
                "no verified match in memory; frontiers remain".into(),
            );
            // A first look around where most of the robot's surroundings are unknown
            // (a fresh start: the camera has only seen ahead).
            if self.unknown_fraction_around(2.0) > 0.5 {
                self.spun_at.push(self.pose.position());
                self.pending_turns = self.config.spin_turns;
            }
        } else if self.config.variant.revisits() {
            self.transition(
                Stage::Revisiting,
                "no verified match in memory; nothing left to explore".into(),
            );
        } else {
            self.transition(Stage::Exploring, "no verified match in memory".into());
        }
    }

    /// Verifies unjudged (or changed) same-category objects, best view first, at most
    /// `limit` questions; the first verified one.
    fn verify_candidates(&mut self, goal: &NavGoal, limit: usize) -> Option<ObjectId> {
        let mut cands: Vec<&ObjectInstance> = self
            .memory
            .objects()
            .of_category(&goal.category)
            .filter(|o| !self.blocked.contains(&Target::Object(o.id())))
            .filter(|o| {
                self.judged
                    .get(&o.id())
                    .is_none_or(|j| j.views != views_digest(o) && j.errors < MAX_VERIFY_ERRORS)
            })
            .collect();
        cands.sort_by(|a, b| {
            best_score(b)
                .total_cmp(&best_score(a))
                .then(a.id().cmp(&b.id()))
        });
        let cands: Vec<(ObjectId, u64, CandidateContext)> = cands
            .into_iter()
            .take(limit)
            .map(|o| (o.id(), views_digest(o), candidate_context(o)))
            .collect();
        let skip_verification =
            matches!(goal.goal, Goal::Object { .. }) && !self.config.verify_object_goals;
        for (id, views, ctx) in cands {
            if skip_verification {
                return Some(id);
            }
            self.questions += 1;
            match self.models.reasoner.verify(&goal.goal, &ctx) {
                Ok(v) => {
                    let verdict = v.is_target && v.confidence >= self.config.min_verify_confidence;
                    self.events.push(NavEvent::Verification {
                        step: self.steps,
                        object: id,
                        is_target: v.is_target,
                        confidence: v.confidence,
                    });
                    self.judged.insert(id, Judgement { views, errors: 0 });
                    if verdict {
                        return Some(id);
                    }
                }
                Err(e) => {
                    let errors = self.judged.get(&id).map_or(0, |j| j.errors) + 1;
                    self.judged.insert(id, Judgement { views: 0, errors });
                    self.recovery(
                        RecoveryKind::ReasonerFailed,
                        Some(Target::Object(id)),
                        format!("verification failed ({errors} of {MAX_VERIFY_ERRORS}): {e}"),
                    );
                }
            }
        }
        None
    }

    fn is_blocked_point(&self, p: Point2<f64>) -> bool {
        self.blocked
            .iter()
            .any(|t| matches!(t, Target::Frontier(q) if (q - p).norm() < SAME_POINT_M))
    }

    /// Frontier points not given up, each snapped to the navigable mask.
    fn frontier_points(&self) -> Vec<Point2<f64>> {
        let spec = *self.nav.spec();
        let snap = (1.0 / spec.resolution_m()).ceil() as usize;
        frontiers(self.memory.occupancy(), self.config.frontier_min_cells)
            .into_iter()
            .filter_map(|f| {
                let c = nearest_navigable(&self.nav, f.midpoint, snap)?;
                let p = spec.cell_center(c);
                (!self.is_blocked_point(f.midpoint_in_world) && !self.is_blocked_point(p))
                    .then_some(p)
            })
            .collect()
    }

    fn explore(&mut self) -> Result<Option<Command>, PolicyError> {
        // Frontier points the robot can reach now.
        let spec = *self.nav.spec();
        let points: Vec<Point2<f64>> = self
            .frontier_points()
            .into_iter()
            .filter(|p| {
                self.reach()
                    .is_some_and(|r| spec.cell_of(*p).is_some_and(|c| r[c]))
            })
            .collect();
        if points.is_empty() {
            if self.config.variant.revisits() {
                self.target = None;
                self.transition(
                    Stage::Revisiting,
                    "exploration complete; no match found".into(),
                );
                return Ok(None);
            }
            self.target = None;
            self.transition(Stage::Done, "exploration complete; target not found".into());
            return Ok(Some(Command::Discrete(Action::Stop)));
        }
        let values: Vec<f64> = points
            .iter()
            .map(|p| f64::from(self.value.median_in_disk(*p, 0.5).unwrap_or(0.0)))
            .collect();
        let here = self.pose.position();
        let Some(first) = self.choose_frontier(&points, &values, here)? else {
            // Only if the planner's distances disagree with the field above.
            for p in points {
                self.blocked.push(Target::Frontier(p));
            }
            self.recovery(
                RecoveryKind::Unreachable,
                None,
                "the planner reached no frontier point".into(),
            );
            return Ok(None);
        };
        let target = Target::Frontier(first);
        self.target = Some(target);
        match self.go_to(first) {
            Go::Command(c) => Ok(Some(c)),
            Go::Reached => {
                // Reached but still a frontier: the camera has not faced it. Look
                // around once here; a frontier that survives that is given up.
                self.blocked.push(target);
                Ok(self.spin_here())
            }
            Go::Failed(kind, why) => {
                self.blocked.push(target);
                self.recovery(kind, Some(target), why);
                Ok(None)
            }
        }
    }

    /// The fraction of cells within `radius_m` of the robot that are unknown.
    fn unknown_fraction_around(&self, radius_m: f64) -> f64 {
        let occ = self.memory.occupancy();
        let spec = occ.spec();
        let here = self.pose.position();
        let Some((cx, cy)) = spec.signed_cell_of(here) else {
            return 1.0;
        };
        let n = (radius_m / spec.resolution_m()).ceil() as i64;
        let (mut unknown, mut all) = (0usize, 0usize);
        for y in cy - n..=cy + n {
            for x in cx - n..=cx + n {
                if ((x - cx).pow(2) + (y - cy).pow(2)) as f64 > (n * n) as f64 {
                    continue;
                }
                all += 1;
                let known = spec
                    .cell_from_signed(x, y)
                    .and_then(|c| occ.state(c))
                    .is_some_and(|s| s != CellState::Unknown);
                unknown += usize::from(!known);
            }
        }
        unknown as f64 / all.max(1) as f64
    }

    /// Starts a spin in place unless one was done within a metre of here.
    fn spin_here(&mut self) -> Option<Command> {
        let here = self.pose.position();
        if !here.x.is_finite() || self.spun_at.iter().any(|p| (p - here).norm() < 1.0) {
            return None;
        }
        self.spun_at.push(here);
        self.pending_turns = self.config.spin_turns.saturating_sub(1);
        Some(self.controller.spin_step())
    }

    /// The frontier point to head for: the best-valued (nearest on ties) for greedy,
    /// the first of the planned order for the long-horizon planner.
    fn choose_frontier(
        &mut self,
        points: &[Point2<f64>],
        values: &[f64],
        here: Point2<f64>,
    ) -> Result<Option<Point2<f64>>, PolicyError> {
        let mut idx: Vec<usize> = (0..points.len()).collect();
        idx.sort_by(|&a, &b| {
            values[b].total_cmp(&values[a]).then(
                (points[a] - here)
                    .norm()
                    .total_cmp(&(points[b] - here).norm()),
            )
        });
        if !self.config.variant.long_horizon() {
            self.order = idx.first().map(|&i| points[i]).into_iter().collect();
            return Ok(idx.first().map(|&i| points[i]));
        }
        idx.truncate(self.config.max_frontier_candidates);
        let chosen: Vec<Point2<f64>> = idx.iter().map(|&i| points[i]).collect();
        let beliefs: Vec<f64> = std::iter::once(0.0)
            .chain(idx.iter().map(|&i| values[i]))
            .collect();
        Ok(self
            .plan_order(here, &chosen, &beliefs, self.config.value_tau)?
            .first()
            .map(|&k| chosen[k]))
    }

    /// The planner's order over `points` (indices into it) from `here`, over the
    /// reachable ones; `beliefs[0]` is the start's.
    fn plan_order(
        &mut self,
        here: Point2<f64>,
        points: &[Point2<f64>],
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Vec<usize>, PolicyError> {
        let spec = *self.nav.spec();
        let start = spec
            .cell_of(here)
            .and_then(|c| {
                nearest_navigable(&self.nav, c, (0.5 / spec.resolution_m()).ceil() as usize)
            })
            .map_or(here, |c| spec.cell_center(c));
        let all: Vec<Point2<f64>> = std::iter::once(start)
            .chain(points.iter().copied())
            .collect();
        // Distances between candidates on a 4x coarser copy of the navigable mask: one
        // Dijkstra per candidate on the fine grid costs more than the rest of a step.
        let coarse = coarsen(&self.nav, PLAN_COARSENING);
        let m = geodesic_matrix(&coarse, &all);
        let reach = m.reachable_from(0);
        if reach.len() <= 1 {
            self.order.clear();
            return Ok(Vec::new());
        }
        let mut dense = m.dense(&reach)?;
        // One Dijkstra per point: the two directions can differ in the last float bits.
        let n = dense.len();
        #[allow(clippy::needless_range_loop)] // Both triangles at once: indices are clearer.
        for i in 0..n {
            for j in i + 1..n {
                let d = dense[i][j].min(dense[j][i]);
                dense[i][j] = d;
                dense[j][i] = d;
            }
        }
        let b: Vec<f64> = reach.iter().map(|&i| beliefs[i]).collect();
        let solved = Problem::from_beliefs(0, &dense, &b, tau)
            .and_then(|problem| self.solver.solve(&problem, &self.config.plan_budget));
        let order: Vec<usize> = match solved {
            Ok(solution) => solution
                .order
                .iter()
                .skip(1)
                .map(|&k| reach[k] - 1)
                .collect(),
            Err(e) => {
                // Beliefs the planner cannot use (NaN from a model, say): best first.
                self.recovery(
                    RecoveryKind::NoDecision,
                    None,
                    format!("planner: {e}; visiting by belief"),
                );
                let mut idx: Vec<usize> = reach.iter().skip(1).map(|&i| i - 1).collect();
                idx.sort_by(|&a, &c| beliefs[c + 1].total_cmp(&beliefs[a + 1]));
                idx
            }
        };
        self.order = order.iter().map(|&k| points[k]).collect();
        Ok(order)
    }

    fn revisit(&mut self, goal: &NavGoal) -> Result<Option<Command>, PolicyError> {
        if self.queue.is_none() {
            let queue = self.plan_revisit(goal)?;
            self.queue = Some(queue);
        }
        loop {
            let Some(next) = self.queue.as_mut().and_then(|q| q.front().copied()) else {
                self.target = None;
                self.transition(
                    Stage::Done,
                    "revisited every planned node; target not found".into(),
                );
                return Ok(Some(Command::Discrete(Action::Stop)));
            };
            match next {
                Visit::Spin => {
                    self.pop_visit();
                    self.spun_at.push(self.pose.position());
                    self.pending_turns = self.config.spin_turns.saturating_sub(1);
                    return Ok(Some(self.controller.spin_step()));
                }
                Visit::Node(n) => {
                    let Some(p) = self.memory.graph().node(n).map(|n| n.position_in_world) else {
                        self.pop_visit();
                        self.pop_spin();
                        continue;
                    };
                    self.target = Some(Target::Node(n));
                    match self.go_to(p) {
                        Go::Command(c) => return Ok(Some(c)),
                        Go::Reached => self.pop_visit(),
                        Go::Failed(kind, why) => {
                            self.pop_visit();
                            self.pop_spin();
                            self.recovery(kind, Some(Target::Node(n)), why);
                        }
                    }
                }
            }
        }
    }

    fn pop_visit(&mut self) {
        if let Some(q) = self.queue.as_mut() {
            q.pop_front();
        }
        self.progress = None;
    }

    fn pop_spin(&mut self) {
        if let Some(q) = self.queue.as_mut()
            && matches!(q.front(), Some(Visit::Spin))
        {
            q.pop_front();
        }
    }

    /// Beliefs for endpoints, then junctions with their endpoints' evidence; the visit
    /// queue: junctions in planned order, each followed by a spin and its endpoints.
    fn plan_revisit(&mut self, goal: &NavGoal) -> Result<VecDeque<Visit>, PolicyError> {
        self.memory.refresh();
        let graph = self.memory.graph();
        let endpoints: Vec<NodeId> = graph
            .nodes_of_role(NodeRole::Endpoint)
            .map(|n| n.id)
            .collect();
        let junctions: Vec<NodeId> = graph
            .nodes_of_role(NodeRole::Junction)
            .map(|n| n.id)
            .collect();
        let mut beliefs: BTreeMap<NodeId, f64> = BTreeMap::new();
        for &e in &endpoints {
            let b = self.belief(goal, e, &beliefs);
            beliefs.insert(e, b);
        }
        for &j in &junctions {
            let b = self.belief(goal, j, &beliefs);
            beliefs.insert(j, b);
        }
        let candidates = if junctions.is_empty() {
            endpoints.clone()
        } else {
            junctions
        };
        let points: Vec<Point2<f64>> = candidates
            .iter()
            .filter_map(|n| self.memory.graph().node(*n).map(|n| n.position_in_world))
            .collect();
        let order: Vec<usize> = if self.config.variant.long_horizon() {
            let b: Vec<f64> = std::iter::once(0.0)
                .chain(candidates.iter().map(|n| beliefs[n]))
                .collect();
            self.plan_order(self.pose.position(), &points, &b, self.config.belief_tau)?
        } else {
            let mut idx: Vec<usize> = (0..candidates.len()).collect();
            idx.sort_by(|&a, &b| beliefs[&candidates[b]].total_cmp(&beliefs[&candidates[a]]));
            self.order = idx.iter().map(|&i| points[i]).collect();
            idx
        };
        let mut visits: Vec<NodeId> = Vec::new();
        for k in order {
            let n = candidates[k];
            visits.push(n);
            let mut linked = self.memory.graph().linked_endpoints(n);
            linked.sort_by(|a, b| beliefs[b].total_cmp(&beliefs[a]));
            visits.extend(linked);
        }
        let mut rest: Vec<NodeId> = endpoints;
        rest.sort_by(|a, b| beliefs[b].total_cmp(&beliefs[a]));
        visits.extend(rest);
        let mut queue = VecDeque::new();
        let mut seen = std::collections::BTreeSet::new();
        for n in visits {
            if seen.insert(n) {
                queue.push_back(Visit::Node(n));
                queue.push_back(Visit::Spin);
            }
        }
        Ok(queue)
    }

    /// The reasoner's belief for a node, or the value map's (scaled to 0 to 10) when the
    /// reasoner fails.
    fn belief(&mut self, goal: &NavGoal, node: NodeId, known: &BTreeMap<NodeId, f64>) -> f64 {
        let Some(ctx) = self.node_context(node, known) else {
            return 0.0;
        };
        self.questions += 1;
        match self.models.reasoner.node_belief(&goal.goal, &ctx) {
            Ok(b) => {
                self.events.push(NavEvent::Belief {
                    step: self.steps,
                    node,
                    value: b.value,
                    reason: b.reason.clone(),
                    source: Some(match b.source {
                        Source::Model => "model".into(),
                        Source::Cache => "cache".into(),
                        Source::Fallback => "fallback".into(),
                    }),
                });
                b.value
            }
            Err(e) => {
                let p = self.memory.graph().node(node).map(|n| n.position_in_world);
                let v = p
                    .and_then(|p| self.value.median_in_disk(p, 1.0))
                    .map_or(5.0, |v| 10.0 * f64::from(v).clamp(0.0, 1.0));
                self.recovery(
                    RecoveryKind::ReasonerFailed,
                    Some(Target::Node(node)),
                    format!("belief: {e}; value-map belief {v:.2}"),
                );
                self.events.push(NavEvent::Belief {
                    step: self.steps,
                    node,
                    value: v,
                    reason: String::new(),
                    source: None,
                });
                v
            }
        }
    }

    fn node_context(&self, id: NodeId, known: &BTreeMap<NodeId, f64>) -> Option<NodeContext> {
        let sub = self.memory.subgraph(id).ok()?;
        let entries = |objects: &[&ObjectInstance]| -> Vec<ObjectEntry> {
            objects
                .iter()
                .map(|o| ObjectEntry {
                    id: u64::from(o.id().0),
                    class: o.category().to_owned(),
                    captions: o
                        .views()
                        .iter()
                        .map(|v| v.caption.clone())
                        .filter(|c| !c.is_empty())
                        .collect(),
                })
                .collect()
        };
        let kind = match sub.node.role() {
            NodeRole::Endpoint => NodeKind::Endpoint,
            NodeRole::Junction => NodeKind::Junction,
        };
        let picture = |n: NodeId| {
            self.config
                .node_pictures
                .then(|| self.memory.node_png(n, &self.config.picture).ok())
                .flatten()
        };
        Some(NodeContext {
            node_id: u64::from(id.0),
            kind,
            objects: entries(&sub.objects),
            bev_png: picture(id),
            endpoints: sub
                .endpoints
                .iter()
                .map(|e| EndpointEvidence {
                    context: NodeContext {
                        node_id: u64::from(e.node.id.0),
                        kind: NodeKind::Endpoint,
                        objects: entries(&e.objects),
                        bev_png: None,
                        endpoints: Vec::new(),
                    },
                    belief_tenths: known
                        .get(&e.node.id)
                        .map(|b| (b.clamp(0.0, 10.0) * 10.0).round() as u16),
                })
                .collect(),
        })
    }

    fn waypoint(&mut self) -> Option<Command> {
        let Some(Target::Object(id)) = self.target else {
            let back = self.resume;
            self.transition(back, "waypoint without an object target".into());
            return None;
        };
        let Some(obj) = self
            .memory
            .objects()
            .resolve(id)
            .and_then(|r| self.memory.objects().get(r))
        else {
            self.target = None;
            let back = self.resume;
            self.transition(back, format!("object {id} is no longer in memory"));
            return None;
        };
        let aabb = obj.aabb();
        let centre = Point2::new(f64::from(obj.centroid().x), f64::from(obj.centroid().y));
        let here = self.pose.position();
        let dx = (f64::from(aabb.min.x) - here.x)
            .max(here.x - f64::from(aabb.max.x))
            .max(0.0);
        let dy = (f64::from(aabb.min.y) - here.y)
            .max(here.y - f64::from(aabb.max.y))
            .max(0.0);
        let close = dx.hypot(dy) <= self.config.stop_distance_m;
        let in_view = self.pose.bearing_to(centre).abs() <= self.hfov_rad * 0.4;
        if close {
            return Some(if in_view {
                self.transition(
                    Stage::Done,
                    format!(
                        "within {:.2} m of object {id} with it in view",
                        self.config.stop_distance_m
                    ),
                );
                Command::Discrete(Action::Stop)
            } else {
                self.controller.face(&self.pose, centre)
            });
        }
        let spec = *self.nav.spec();
        let snap = (self.config.stop_distance_m / spec.resolution_m()).ceil() as usize;
        // A reachable cell within the stop distance of the centre; failing that, one
        // within twice that, but only for an object with no navigable cell near it at
        // all (a large one): navigable cells near it that the robot cannot reach mean
        // it stands where the robot cannot go (behind a window, say).
        let goal_cell = spec.cell_of(centre).and_then(|c| {
            self.nearest_reachable(c, snap).or_else(|| {
                nearest_navigable(&self.nav, c, snap)
                    .is_none()
                    .then(|| self.nearest_reachable(c, 2 * snap))
                    .flatten()
            })
        });
        let Some(goal_cell) = goal_cell else {
            return self.give_up_object(
                id,
                RecoveryKind::Unreachable,
                "no navigable cell near the object".into(),
            );
        };
        match self.go_to(spec.cell_center(goal_cell)) {
            Go::Command(c) => Some(c),
            // As close as the map allows: stop there, facing it.
            Go::Reached => Some(if in_view {
                self.transition(
                    Stage::Done,
                    format!("as close to object {id} as the map allows"),
                );
                Command::Discrete(Action::Stop)
            } else {
                self.controller.face(&self.pose, centre)
            }),
            Go::Failed(kind, why) => self.give_up_object(id, kind, why),
        }
    }

    fn give_up_object(&mut self, id: ObjectId, kind: RecoveryKind, why: String) -> Option<Command> {
        let t = Target::Object(id);
        self.blocked.push(t);
        self.recovery(kind, Some(t), why);
        self.target = None;
        let back = self.resume;
        self.transition(back, format!("object {id} given up"));
        None
    }

    /// The point `lookahead_m` along the path, pulled back to the farthest path point
    /// the robot can reach in a straight line over navigable cells, so that steering
    /// toward it does not cut a corner into an obstacle.
    fn visible_lookahead(&self, points: &[Point2<f64>]) -> Option<Point2<f64>> {
        let far = lookahead(points, self.config.lookahead_m)?;
        let here = *points.first()?;
        let spec = self.nav.spec();
        let clear = |to: Point2<f64>| {
            let n = ((to - here).norm() / (spec.resolution_m() / 2.0)).ceil() as usize;
            (0..=n).all(|k| {
                let p = here + (to - here) * (k as f64 / n.max(1) as f64);
                // The robot may stand off the navigable mask; its own surroundings pass.
                (p - here).norm() < 0.3 || self.nav.at_point(p) == Some(&true)
            })
        };
        if clear(far) {
            return Some(far);
        }
        let mut travelled = 0.0;
        let mut best = points.get(1).copied();
        for w in points.windows(2) {
            travelled += (w[1] - w[0]).norm();
            if travelled > self.config.lookahead_m {
                break;
            }
            if clear(w[1]) {
                best = Some(w[1]);
            }
        }
        best
    }

    /// The navigable cell the robot plans from: its own, or the nearest within 0.5 m.
    fn start_cell(&self) -> Option<Cell> {
        let spec = self.nav.spec();
        let r = (0.5 / spec.resolution_m()).ceil() as usize;
        spec.cell_of(self.pose.position())
            .and_then(|c| nearest_navigable(&self.nav, c, r))
    }

    /// The navigable cell nearest `cell` within `radius` cells that the robot can
    /// reach: a target's nearest navigable cell may lie in a pocket the inflation cut
    /// off (behind an object, in a corner), which A* would then fail to reach and the
    /// target be given up although cells around it are reachable.
    fn nearest_reachable(&self, cell: Cell, radius: usize) -> Option<Cell> {
        nearest_navigable(self.reach()?, cell, radius)
    }

    /// The cells the robot can reach over `nav` (one flood fill per step, shared by
    /// the frontier filter and target snapping); `None` off the navigable mask.
    fn reach(&self) -> Option<&Grid<bool>> {
        self.reach
            .get_or_init(|| self.start_cell().map(|s| reachable_from(&self.nav, s)))
            .as_ref()
    }

    /// One step of waypoint navigation toward a point.
    fn go_to(&mut self, goal: Point2<f64>) -> Go {
        let here = self.pose.position();
        if (goal - here).norm() <= self.config.reach_distance_m {
            return Go::Reached;
        }
        let spec = *self.nav.spec();
        let snap = |r_m: f64| (r_m / spec.resolution_m()).ceil() as usize;
        let Some(start) = self.start_cell() else {
            return Go::Failed(
                RecoveryKind::Unreachable,
                "no navigable cell near the robot".into(),
            );
        };
        let Some(end) = spec
            .cell_of(goal)
            .and_then(|c| self.nearest_reachable(c, snap(0.5)))
        else {
            return Go::Failed(
                RecoveryKind::Unreachable,
                "no navigable cell near the target".into(),
            );
        };
        if start == end {
            return Go::Reached;
        }
        let path = match astar(&self.nav, start, end) {
            Ok(p) => p,
            Err(e) => return Go::Failed(RecoveryKind::Unreachable, format!("A*: {e}")),
        };
        let p = match self.progress {
            Some(mut p) if (p.goal - goal).norm() < SAME_POINT_M => {
                if path.length_m < p.best_m - self.config.progress_m {
                    p.best_m = path.length_m;
                    p.since = 0;
                } else {
                    p.since += 1;
                }
                p
            }
            _ => Progress {
                goal,
                best_m: path.length_m,
                since: 0,
            },
        };
        if p.since >= self.config.stuck_steps {
            self.progress = None;
            return Go::Failed(
                RecoveryKind::Stuck,
                format!(
                    "no progress in {} steps ({:.2} m left)",
                    p.since, path.length_m
                ),
            );
        }
        self.progress = Some(p);
        let mut points = path.points_in_world;
        // The path starts at the nearest navigable cell; steer from where the robot is.
        points.insert(0, here);
        let la = self.visible_lookahead(&points).unwrap_or(goal);
        self.path = points;
        Go::Command(self.controller.command(&self.pose, la))
    }
}

/// Planning distances use cells this many times larger than the map's.
const PLAN_COARSENING: usize = 4;

/// A grid `factor` times coarser whose cell is navigable when any of its fine cells
/// is. Navigable cells on two sides of a wall are at least twice the agent radius
/// apart, more than a coarse cell, so this does not join what a wall separates.
fn coarsen(nav: &Grid<bool>, factor: usize) -> Grid<bool> {
    let s = nav.spec();
    let (w, h) = (s.width().div_ceil(factor), s.height().div_ceil(factor));
    let Ok(spec) = GridSpec::new(s.resolution_m() * factor as f64, s.origin_xy(), w, h) else {
        return nav.clone();
    };
    let mut g = Grid::new(spec, false);
    for (i, &b) in nav.data().iter().enumerate() {
        if b {
            let c = s.cell_at(i);
            g[Cell::new(c.ix / factor, c.iy / factor)] = true;
        }
    }
    g
}

fn best_score(o: &ObjectInstance) -> f32 {
    o.best_view().map_or(0.0, |v| v.score)
}

fn views_digest(o: &ObjectInstance) -> u64 {
    let mut s = String::new();
    for v in o.views() {
        s.push_str(&v.caption);
        s.push('\u{1f}');
        s.push_str(&v.score.to_bits().to_string());
        s.push('\u{1e}');
    }
    ssmg_graph::fnv1a64(s.as_bytes())
}

fn candidate_context(o: &ObjectInstance) -> CandidateContext {
    CandidateContext {
        object_id: u64::from(o.id().0),
        class: o.category().to_owned(),
        views: o
            .views()
            .iter()
            .map(|v| CandidateView {
                caption: v.caption.clone(),
                image_png: v.image_png.clone(),
                score: v.score,
            })
            .collect(),
    }
}
