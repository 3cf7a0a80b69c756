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
    /// The robot stood in a sliver of the navigable map: it plans over cells seen
    /// free to a larger region.
    Escaped,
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
    given_up: Vec<GivenUp>,
    collisions: Vec<Collision>,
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
    // The cell the robot plans from and the cells reachable from it over `nav`, once
    // per step.
    reach: Option<Reach>,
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
            given_up: Vec::new(),
            collisions: Vec::new(),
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
            reach: None,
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

    /// The memory, to edit (a door known to have opened, a zone to keep out of):
    /// plans use the edit from the next step.
    pub const fn memory_mut(&mut self) -> &mut Memory {
        &mut self.memory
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
        self.given_up.clear();
        self.collisions.clear();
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
        let (mut marked, mut held) = (0, 0);
        for y in qy - n..=qy + n {
            for x in qx - n..=qx + n {
                let Some(cell) = spec.cell_from_signed(x, y) else {
                    continue;
                };
                let p = spec.cell_center(cell);
                let swept = (p - q).norm() <= r + spec.resolution_m() && (p - here).norm() > r;
                let ahead = (p.x - here.x) * c + (p.y - here.y) * s > 0.0;
                if !(swept && ahead) || occ.state(cell) == Some(CellState::Occupied) {
                    continue;
                }
                if occ.seen_low(cell) == Some(false) {
                    let _ = occ.set_state(cell, CellState::Occupied);
                    marked += 1;
                } else if force {
                    self.collisions.push(Collision {
                        point_in_world: p,
                        until_step: self.steps + COLLISION_STEPS,
                    });
                    held += 1;
                }
            }
        }
        self.recovery(
            RecoveryKind::Bumped,
            self.target,
            format!(
                "forward step blocked ({} in a row); {marked} cells ahead marked occupied, \
                 {held} kept out of plans for {COLLISION_STEPS} steps",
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
                            // Without a caption the view still places and counts the
                            // object; the failure is reported, not hidden.
                            let caption = match self
                                .models
                                .captioner
                                .caption_region(&obs.observation, &d.bbox)
                            {
                                Ok(c) => c,
                                Err(e) => {
                                    self.recovery(
                                        RecoveryKind::PerceptionFailed,
                                        None,
                                        format!("captioner: {e}; the view is kept uncaptioned"),
                                    );
                                    String::new()
                                }
                            };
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
        } else {
            self.nav.clone_from(self.memory.occupancy_mut().navigable());
        }
        self.keep_out_collisions();
        self.reach = self.find_reach();
    }

    /// Cells where the robot kept bumping although the camera saw their floor (a door
    /// frame's corner clipped by a coarse step, say) leave the planning mask, inflated
    /// as the map inflates obstacles, for a while and within this subtask only: written
    /// into the memory, they would narrow doorways for every later subtask.
    fn keep_out_collisions(&mut self) {
        let steps = self.steps;
        self.collisions.retain(|c| c.until_step > steps);
        if self.collisions.is_empty() {
            return;
        }
        let spec = *self.nav.spec();
        let clearance_m =
            self.memory.occupancy().config().agent_radius_m + spec.resolution_m() / 2.0;
        let n = cells_in(clearance_m, &spec) as i64;
        for c in &self.collisions {
            let Some((cx, cy)) = spec.signed_cell_of(c.point_in_world) else {
                continue;
            };
            for y in cy - n..=cy + n {
                for x in cx - n..=cx + n {
                    if let Some(cell) = spec.cell_from_signed(x, y)
                        && (spec.cell_center(cell) - c.point_in_world).norm() <= clearance_m
                    {
                        self.nav[cell] = false;
                    }
                }
            }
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
        if matches!(self.stage, Stage::Exploring | Stage::Revisiting) {
            if let Some(id) = self.retry_given_up() {
                self.start_waypoint(id, "a target given up earlier is worth another try");
            } else if let Some(id) =
                self.verify_candidates(goal, self.config.max_verifications_per_step)
            {
                self.start_waypoint(id, "a new detection was verified as the target");
            }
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
        let snap = cells_in(1.0, &spec);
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
        let start = self.start_cell().map_or(here, |c| spec.cell_center(c));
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
        let Some(goal_cell) = self.object_goal_cell(centre) else {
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

    /// The cell to approach an object at: a reachable cell within the stop distance
    /// of its centre; failing that, one within twice that, but only for an object
    /// with no navigable cell near it at all (a large one): navigable cells near it
    /// that the robot cannot reach mean it stands where the robot cannot go (behind a
    /// window, say).
    fn object_goal_cell(&self, centre: Point2<f64>) -> Option<Cell> {
        let spec = self.nav.spec();
        let snap = cells_in(self.config.stop_distance_m, spec);
        spec.cell_of(centre).and_then(|c| {
            self.nearest_reachable(c, snap).or_else(|| {
                nearest_navigable(&self.nav, c, snap)
                    .is_none()
                    .then(|| self.nearest_reachable(c, 2 * snap))
                    .flatten()
            })
        })
    }

    /// A target given up in this subtask that is worth another try: one that was
    /// unreachable and now has a cell to approach it at, or one the robot got stuck on
    /// and has since moved [`RETRY_MOVED_M`] away from (the map between has changed
    /// since). Each is tried again at most [`MAX_RETRIES`] times.
    fn retry_given_up(&mut self) -> Option<ObjectId> {
        let here = self.pose.position();
        let k = self.given_up.iter().position(|g| {
            g.tries < MAX_RETRIES
                && (g.kind != RecoveryKind::Stuck || (g.at_in_world - here).norm() >= RETRY_MOVED_M)
                && self
                    .memory
                    .objects()
                    .resolve(g.id)
                    .and_then(|r| self.memory.objects().get(r))
                    .is_some_and(|o| {
                        let c = o.centroid();
                        self.object_goal_cell(Point2::new(f64::from(c.x), f64::from(c.y)))
                            .is_some()
                    })
        })?;
        let g = &mut self.given_up[k];
        g.tries += 1;
        let id = g.id;
        self.blocked.retain(|t| *t != Target::Object(id));
        Some(id)
    }

    fn give_up_object(&mut self, id: ObjectId, kind: RecoveryKind, why: String) -> Option<Command> {
        let t = Target::Object(id);
        self.blocked.push(t);
        let at_in_world = self.pose.position();
        match self.given_up.iter_mut().find(|g| g.id == id) {
            Some(g) => {
                g.kind = kind;
                g.at_in_world = at_in_world;
            }
            None => self.given_up.push(GivenUp {
                id,
                kind,
                at_in_world,
                tries: 0,
            }),
        }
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

    /// The navigable cell the robot plans from (see [`Reach`]).
    fn start_cell(&self) -> Option<Cell> {
        self.reach.as_ref().map(|r| r.seed)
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
        self.reach.as_ref().map(|r| &r.cells)
    }

    /// The seed and region the robot plans in: the nearest navigable cell within
    /// [`START_SEARCH_M`] and its region. When that region is smaller than
    /// [`MIN_REGION_M2`] (a sliver the inflation of nearby obstacles cut off around a
    /// robot that stopped between objects), planning inside it would give up every
    /// target at once; instead the shortest way over cells seen free to a larger
    /// region within [`ESCAPE_M`] joins the planning mask, and the robot plans from
    /// its own cell. With no such way, the sliver it is.
    fn find_reach(&mut self) -> Option<Reach> {
        let spec = *self.nav.spec();
        let here = spec.cell_of(self.pose.position())?;
        let enough = (MIN_REGION_M2 / spec.resolution_m().powi(2)).ceil() as usize;
        let near =
            nearest_navigable(&self.nav, here, cells_in(START_SEARCH_M, &spec)).map(|seed| Reach {
                seed,
                cells: reachable_from(&self.nav, seed),
            });
        if near.as_ref().is_some_and(|r| count(&r.cells) >= enough) {
            return near;
        }
        let Some(way) = self.escape(here, enough) else {
            return near;
        };
        for &i in &way {
            self.nav.data_mut()[i] = true;
        }
        self.recovery(
            RecoveryKind::Escaped,
            self.target,
            format!(
                "the robot stands in a sliver of the navigable map; planning over {} cells \
                 seen free to a larger region",
                way.len()
            ),
        );
        let cells = reachable_from(&self.nav, here);
        Some(Reach { seed: here, cells })
    }

    /// The cells (indices, robot first) of the shortest way from `from` over navigable
    /// or seen-free cells within [`ESCAPE_M`] to a navigable cell whose region holds at
    /// least `enough` cells. The way is 4-connected: the flood fill and A* take no
    /// diagonal step past a blocked corner.
    fn escape(&self, from: Cell, enough: usize) -> Option<Vec<usize>> {
        let occ = self.memory.occupancy();
        let spec = *self.nav.spec();
        let kept_out: std::collections::BTreeSet<usize> = self
            .collisions
            .iter()
            .filter_map(|c| spec.cell_of(c.point_in_world).and_then(|c| spec.index(c)))
            .collect();
        let seen_free = |i: usize| {
            occ.state(spec.cell_at(i)) == Some(CellState::Free) && !kept_out.contains(&i)
        };
        escape_way(
            &self.nav,
            seen_free,
            from,
            cells_in(ESCAPE_M, &spec),
            enough,
        )
    }

    /// One step of waypoint navigation toward a point.
    fn go_to(&mut self, goal: Point2<f64>) -> Go {
        let here = self.pose.position();
        if (goal - here).norm() <= self.config.reach_distance_m {
            return Go::Reached;
        }
        let spec = *self.nav.spec();
        let Some(start) = self.start_cell() else {
            return Go::Failed(
                RecoveryKind::Unreachable,
                "no navigable cell near the robot".into(),
            );
        };
        let Some(end) = spec
            .cell_of(goal)
            .and_then(|c| self.nearest_reachable(c, cells_in(0.5, &spec)))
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

/// A matched object given up in this subtask.
#[derive(Debug, Clone, Copy)]
struct GivenUp {
    id: ObjectId,
    kind: RecoveryKind,
    at_in_world: Point2<f64>,
    tries: u32,
}

/// A cell kept out of plans after repeated bumps.
#[derive(Debug, Clone, Copy)]
struct Collision {
    point_in_world: Point2<f64>,
    until_step: u32,
}

/// How many steps a collision keeps its cells out of plans.
const COLLISION_STEPS: u32 = 100;

/// Further tries of a given-up target per subtask.
const MAX_RETRIES: u32 = 3;

/// How far the robot moves from where it got stuck on a target before trying it again.
const RETRY_MOVED_M: f64 = 2.0;

/// How far from the robot its planning seed may be, metres.
const START_SEARCH_M: f64 = 0.5;

/// A region at least this large, square metres, is taken as the robot's own.
const MIN_REGION_M2: f64 = 1.0;

/// How far, metres, a way out of a sliver of the navigable map is searched for.
const ESCAPE_M: f64 = 2.0;

/// The cells (indices, `from` first) of the shortest 4-connected way from `from` over
/// cells that are navigable or `passable`, within `radius` cells of `from`, to a
/// navigable cell whose region over `nav` holds at least `enough` cells; `None` when
/// there is none.
fn escape_way(
    nav: &Grid<bool>,
    passable: impl Fn(usize) -> bool,
    from: Cell,
    radius: usize,
    enough: usize,
) -> Option<Vec<usize>> {
    let spec = *nav.spec();
    let r = radius as i64;
    let (w, h) = (spec.width() as i64, spec.height() as i64);
    let (fx, fy) = (from.ix as i64, from.iy as i64);
    let open = |x: i64, y: i64| {
        (x - fx).pow(2) + (y - fy).pow(2) <= r * r
            && (0..w).contains(&x)
            && (0..h).contains(&y)
            && {
                let i = (y * w + x) as usize;
                nav.data()[i] || passable(i)
            }
    };
    if !open(fx, fy) {
        return None;
    }
    // Breadth-first over the window around `from`; parents as window offsets.
    let side = 2 * r + 1;
    let local = |x: i64, y: i64| ((y - fy + r) * side + (x - fx + r)) as usize;
    let mut parent: Vec<u32> = vec![u32::MAX; (side * side) as usize];
    // Cells of regions already found too small.
    let mut small = Grid::new(spec, false);
    let start = local(fx, fy);
    parent[start] = start as u32;
    let mut queue = VecDeque::from([(fx, fy)]);
    while let Some((x, y)) = queue.pop_front() {
        let i = (y * w + x) as usize;
        if nav.data()[i] && !small.data()[i] {
            let region = reachable_from(nav, spec.cell_at(i));
            if count(&region) >= enough {
                let mut way = Vec::new();
                let (mut lx, mut ly) = (x, y);
                loop {
                    way.push((ly * w + lx) as usize);
                    let k = local(lx, ly);
                    let p = parent[k] as usize;
                    if p == k {
                        break;
                    }
                    (lx, ly) = ((p as i64 % side) + fx - r, (p as i64 / side) + fy - r);
                }
                way.reverse();
                return Some(way);
            }
            for (c, &b) in small.data_mut().iter_mut().zip(region.data()) {
                *c |= b;
            }
        }
        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (x + dx, y + dy);
            if open(nx, ny) && parent[local(nx, ny)] == u32::MAX {
                parent[local(nx, ny)] = local(x, y) as u32;
                queue.push_back((nx, ny));
            }
        }
    }
    None
}

/// The true cells of a mask.
fn count(mask: &Grid<bool>) -> usize {
    mask.data().iter().filter(|&&b| b).count()
}

/// Whole cells in `m` metres.
fn cells_in(m: f64, spec: &GridSpec) -> usize {
    (m / spec.resolution_m()).ceil() as usize
}

/// Where the robot plans from, and what it can reach from there.
#[derive(Debug, Clone)]
struct Reach {
    seed: Cell,
    cells: Grid<bool>,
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

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    /// A random mask pair (navigable, passable) of `w` x `h` cells from bits: about
    /// `nav_pct` percent navigable, `pass_pct` percent of the rest passable.
    fn masks(
        w: usize,
        h: usize,
        bits: &[u8],
        nav_pct: u8,
        pass_pct: u8,
    ) -> (Grid<bool>, Vec<bool>) {
        let spec = GridSpec::new(0.05, [0.0, 0.0], w, h).unwrap_or_else(|_| unreachable!());
        let mut nav = Grid::new(spec, false);
        let mut passable = vec![false; w * h];
        for i in 0..w * h {
            let b = bits[(i * 7 + i / 3) % bits.len()] % 100;
            nav.data_mut()[i] = b < nav_pct;
            passable[i] = b >= nav_pct && (b - nav_pct) < pass_pct;
        }
        (nav, passable)
    }

    #[test]
    fn the_way_out_of_a_sliver_crosses_the_passable_gap() {
        // A 2-cell sliver at x 1..2, a passable gap at x 3..4, a big region beyond.
        let spec = GridSpec::new(0.05, [0.0, 0.0], 20, 5).unwrap_or_else(|_| unreachable!());
        let mut nav = Grid::new(spec, false);
        for x in 5..20 {
            for y in 0..5 {
                nav[Cell::new(x, y)] = true;
            }
        }
        nav[Cell::new(1, 2)] = true;
        nav[Cell::new(2, 2)] = true;
        let gap = |i: usize| matches!(spec.cell_at(i), Cell { ix: 3 | 4, iy: 2 });
        let way = escape_way(&nav, gap, Cell::new(1, 2), 10, 50);
        let cells: Vec<Cell> = way
            .unwrap_or_default()
            .iter()
            .map(|&i| spec.cell_at(i))
            .collect();
        assert_eq!(cells, (1..=5).map(|x| Cell::new(x, 2)).collect::<Vec<_>>());
        // Too far, or not passable: no way.
        assert!(escape_way(&nav, gap, Cell::new(1, 2), 3, 50).is_none());
        assert!(escape_way(&nav, |_| false, Cell::new(1, 2), 10, 50).is_none());
    }

    proptest! {
        #[test]
        fn an_escape_way_is_connected_passable_within_reach_and_ends_in_a_large_region(
            w in 3usize..24, h in 3usize..24,
            bits in proptest::collection::vec(any::<u8>(), 1..200),
            nav_pct in 20u8..90, pass_pct in 0u8..60,
            fx in 0usize..24, fy in 0usize..24,
            radius in 1usize..12, enough in 1usize..40,
        ) {
            let (nav, passable) = masks(w, h, &bits, nav_pct, pass_pct);
            let from = Cell::new(fx % w, fy % h);
            let open = |i: usize| nav.data()[i] || passable[i];
            let spec = *nav.spec();
            if let Some(way) = escape_way(&nav, |i| passable[i], from, radius, enough) {
                prop_assert_eq!(way.first().copied(), spec.index(from));
                let last = *way.last().unwrap_or_else(|| unreachable!());
                prop_assert!(nav.data()[last]);
                prop_assert!(count(&reachable_from(&nav, spec.cell_at(last))) >= enough);
                for pair in way.windows(2) {
                    let (a, b) = (spec.cell_at(pair[0]), spec.cell_at(pair[1]));
                    prop_assert_eq!(a.ix.abs_diff(b.ix) + a.iy.abs_diff(b.iy), 1);
                }
                for &i in &way {
                    let c = spec.cell_at(i);
                    prop_assert!(open(i));
                    let d2 = c.ix.abs_diff(from.ix).pow(2) + c.iy.abs_diff(from.iy).pow(2);
                    prop_assert!(d2 <= radius * radius);
                }
            } else {
                // No open cell 4-connected to `from` within reach is navigable in a
                // large region (a flood fill over the open window checks it).
                let mut seen = vec![false; w * h];
                let mut stack = Vec::new();
                if let Some(i) = spec.index(from).filter(|&i| open(i)) {
                    seen[i] = true;
                    stack.push(i);
                }
                while let Some(i) = stack.pop() {
                    let c = spec.cell_at(i);
                    prop_assert!(
                        !nav.data()[i] || count(&reachable_from(&nav, c)) < enough,
                        "a large region at {:?} was within reach", c
                    );
                    let near = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)];
                    for (dx, dy) in near {
                        let Some(n) = spec.cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy)
                        else {
                            continue;
                        };
                        let j = spec.index(n).unwrap_or_else(|| unreachable!());
                        let d2 = n.ix.abs_diff(from.ix).pow(2) + n.iy.abs_diff(from.iy).pow(2);
                        if !seen[j] && open(j) && d2 <= radius * radius {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
        }
    }
}
