//! The navigator: one step at a time, four stages.
//!
//! This file holds the struct, its constructors, [`Navigator::step`] and the dispatch
//! over stages. Each stage lives in a file named after it: [`retrieval`] (memory
//! look-up and verification), [`explore`], [`revisit`], [`waypoint`] and
//! [`floors`]' changing floor. A stage is a struct of the parts it changes and a
//! [`View`] of the rest ([`view`]), split off the navigator for one decision
//! ([`Navigator::split`]); what would change the memory or the planning mask it
//! returns as a [`Decision`] for the dispatch to carry out. [`perception`] integrates
//! observations, [`motion`] turns a goal point into a command, [`order`] plans visit
//! orders, [`region`] finds where the robot can plan from; [`events`] is what the
//! caller hears. What lives for one subtask is in [`Subtask`], in parts, built afresh
//! by [`Navigator::next_goal`].

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_graph::Memory;
use ssmg_map::{
    Captioner, CellState, Detector, Grid, GridSpec, ObjectId, RelevanceScorer, ValueMap,
};
use ssmg_plan::VisitOrderSolver;
use ssmg_vlm::{Goal, Reasoner};

use crate::PolicyError;
use crate::config::NavigatorConfig;
use crate::control::Controller;
use crate::driver::{Action, Command, DriverObservation, Pose2};
use crate::safety::SafetyFilter;

mod ask;
mod events;
mod explore;
#[cfg(test)]
mod fixture;
mod floors;
mod keepout;
mod motion;
mod order;
mod perception;
mod region;
mod retrieval;
mod revisit;
mod sight;
mod spins;
mod targets;
mod verdicts;
mod view;
mod waypoint;

pub use ask::Questions;
pub use events::{
    NavEvent, PerceptionPart, RecoveryDetail, RecoveryKind, Stage, StageReason, Target,
};

use ask::{Asking, KeptBeliefs};
use events::Events;
use floors::{FloorSearch, Floors};
use keepout::KeepOuts;
use motion::{Drive, MotionHistory};
use order::{Planner, VisitOrder};
use region::Reach;
use revisit::RevisitPlan;
use spins::Spins;
use targets::Targets;
use verdicts::Verdicts;
use view::View;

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

/// How a subtask ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SubtaskEnd {
    /// The navigator called stop.
    Stopped,
    /// The step budget ran out (the last command is a stop).
    BudgetExhausted,
}

impl std::fmt::Display for SubtaskEnd {
    /// As the records, the ROS status and Python say it: `stopped`, `budget`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Stopped => "stopped",
            Self::BudgetExhausted => "budget",
        })
    }
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The command for the driver (a zero velocity, which moves no base, when `link`
    /// is set).
    pub command: Command,
    /// Set when the robot is to take this link between floors (an index into the
    /// links given to [`Navigator::set_floor_links`]): call
    /// [`crate::Driver::take_link`] instead of sending the command.
    pub link: Option<usize>,
    /// The stage after this step.
    pub stage: Stage,
    /// Set on the step that ends the subtask.
    pub end: Option<SubtaskEnd>,
}

/// The models the navigator asks.
pub struct Models {
    /// Objects in the image.
    pub detector: Box<dyn Detector + Send>,
    /// Image-text relevance for the value map.
    pub scorer: Box<dyn RelevanceScorer + Send>,
    /// Captions of detected objects.
    pub captioner: Box<dyn Captioner + Send>,
    /// Node beliefs and candidate verification.
    pub reasoner: Box<dyn Reasoner + Send>,
}

impl std::fmt::Debug for Models {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Models { .. }")
    }
}

/// What a stage handler decided this step.
#[derive(Debug, Clone, PartialEq)]
enum Decision {
    /// Send this command.
    Act(Command),
    /// Enter another stage, for this reason; the step goes on there.
    Switch(Stage, StageReason),
    /// The stage's own choices changed (a target given up, a spin already done here):
    /// decide again in the same stage.
    Reconsider,
    /// Take this link between floors.
    TakeLink(usize),
    /// The planning mask is to be made again from memory (a stage released what it
    /// kept out): [`Navigator::replan_from_memory`], then decide again.
    Replan,
    /// Head for this object from now on, for this reason ([`Navigator::start_waypoint`]).
    HeadFor(ObjectId, StageReason),
    /// Leave this floor this way, for this reason ([`Navigator::leave_floor`]).
    Leave(floors::Leaving, StageReason),
    /// Stop by this object for this reason, once the verdict is confirmed on the
    /// views gathered ([`Verifying::confirm_stop`](retrieval::Verifying::confirm_stop), which may turn it down).
    StopAt(ObjectId, StageReason),
    /// Nothing left in reach while places are left out of reach: the robot's own
    /// bumps may be what shuts it in ([`Navigator::shut_in`]).
    ShutIn,
}

/// The parts of the navigator a stage may change, borrowed side by side with a
/// [`View`] of the rest ([`Navigator::split`]); a stage handler takes those it owns.
struct Split<'a> {
    targets: &'a mut Targets,
    keep_outs: &'a mut KeepOuts,
    spins: &'a mut Spins,
    verdicts: &'a mut Verdicts,
    revisit: &'a mut RevisitPlan,
    search: &'a mut FloorSearch,
    floors: &'a Floors,
    /// The goal's value map (perception changes it; no stage does).
    value: &'a ValueMap,
    /// The stage a given-up target falls back to.
    resume: Stage,
    drive: Drive<'a>,
    planner: Planner<'a>,
    /// The reasoner, the question ledger and the events (stages that do not ask take
    /// the events alone).
    asking: Asking<'a>,
    /// Floors explored out (exploring takes this floor off on finding frontiers).
    explored: &'a mut std::collections::BTreeSet<usize>,
}

/// The [`View`] of a navigator `$n` as a literal of its fields, so that it can be
/// built beside mutable borrows of the others ([`Navigator::split`]).
macro_rules! view_of {
    ($n:expr) => {
        View {
            config: &$n.config,
            memory: &$n.memory,
            nav: &$n.nav,
            reach: $n.reach.as_ref(),
            pose: $n.pose,
            hfov_rad: $n.hfov_rad,
            floor: $n.floors.floor,
            step: $n.sub.steps,
        }
    };
}

/// What a step sends: a command, or a link to take.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Act {
    Command(Command),
    Link(usize),
}

// A transition-only step that does not settle after this many stages is a bug guard.
const MAX_TRANSITIONS_PER_STEP: usize = 8;

/// Everything that lives for one subtask. [`Navigator::next_goal`] builds it afresh,
/// so that nothing carries over from the subtask before.
#[derive(Debug)]
struct Subtask {
    goal: Option<NavGoal>,
    /// How the subtask is ending, from its stage reasons.
    result: crate::result::ResultTracker,
    /// The value map of this goal's target.
    value: ValueMap,
    steps: u32,
    asked: Questions,
    /// The target, and the targets given up.
    targets: Targets,
    /// Places kept out of plans after repeated bumps, and where contacts were taken
    /// back.
    keep_outs: KeepOuts,
    /// Verdicts on candidates, until what they were read from changes.
    verdicts: Verdicts,
    /// The stage a given-up waypoint falls back to: the last of exploring and
    /// revisiting this subtask entered, exploring before either (which hands over to
    /// revisiting when nothing is left to explore).
    resume: Stage,
    /// The revisiting stage's plan and the nodes it visited.
    revisit: RevisitPlan,
    /// The spin under way and where spins were made.
    spins: Spins,
    /// What was sent, the bumps in a row, the progress toward the goal point.
    motion: MotionHistory,
    /// The last planned visit order, with the distances it was planned over.
    order: VisitOrder,
    /// The search across floors.
    search: FloorSearch,
}

impl Subtask {
    fn new(goal: Option<NavGoal>, spec: GridSpec) -> Self {
        Self {
            goal,
            result: crate::result::ResultTracker::default(),
            value: ValueMap::new(spec),
            steps: 0,
            asked: Questions::default(),
            targets: Targets::default(),
            keep_outs: KeepOuts::default(),
            verdicts: Verdicts::default(),
            resume: Stage::Exploring,
            revisit: RevisitPlan::default(),
            spins: Spins::default(),
            motion: MotionHistory::default(),
            order: VisitOrder::default(),
            search: FloorSearch::default(),
        }
    }
}

/// The SSMG-Nav navigator: feed it one observation per step, send the returned
/// command to the base.
///
/// Stages (the method's): *retrieval* on a new goal (same-category objects in memory,
/// verified best first), *exploring* while frontiers remain (frontier points scored
/// from the value map, ordered by the planner, replanned every step), *revisiting*
/// when memory holds no match and exploration is done (endpoint beliefs, then junction
/// beliefs with their endpoints' evidence; junctions in planned order with a spin at
/// each and their endpoints after), *waypoint navigation* to a verified object (A*,
/// lookahead point, controller; stop within the stop distance with the object in
/// view, once a second verdict on the views gathered on the way agrees, by default:
/// [`crate::StopRule`]). A verified detection in any stage switches to waypoint navigation.
/// [`Navigator::next_goal`] starts a subtask and keeps the memory (except for the
/// value-map variant, which forgets by design). Every transition and fallback is a
/// [`NavEvent`] ([`Navigator::take_events`]).
pub struct Navigator {
    config: NavigatorConfig,
    initial_spec: GridSpec,
    memory: Memory,
    models: Models,
    controller: Box<dyn Controller + Send>,
    solver: Box<dyn VisitOrderSolver + Send>,
    safety: Option<SafetyFilter>,
    stage: Stage,
    sub: Subtask,
    events: Vec<NavEvent>,
    /// Node beliefs kept across subtasks (see [`NavigatorConfig::reuse_beliefs`]).
    kept: KeptBeliefs,
    // Per step: the planning mask (the navigable mask less kept-out cells, plus a way
    // out of a sliver), where the robot plans from and what it reaches, its pose and
    // the camera's field of view.
    nav: Grid<bool>,
    reach: Option<Reach>,
    pose: Pose2,
    hfov_rad: f64,
    /// The floor the robot is on, the links, the other floors' memories.
    floors: Floors,
    /// Floors whose memory left no frontier the robot could reach when it was last
    /// there: a fact about the memory, so it outlives the subtask.
    explored: std::collections::BTreeSet<usize>,
    // A polygon footprint's cells per heading, for the map's resolution (built at the
    // first plan; `None` for a disc, whose inflation is the whole check).
    footprint_cells: Option<ssmg_plan::FootprintCells>,
}

impl std::fmt::Debug for Navigator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Navigator")
            .field("stage", &self.stage)
            .field("steps", &self.sub.steps)
            .field("target", &self.sub.targets.current())
            .finish_non_exhaustive()
    }
}

impl Navigator {
    /// A navigator with an empty memory over `spec` (it grows as needed).
    pub fn new(
        config: NavigatorConfig,
        spec: GridSpec,
        models: Models,
        controller: Box<dyn Controller + Send>,
        solver: Box<dyn VisitOrderSolver + Send>,
    ) -> Result<Self, PolicyError> {
        let memory = Memory::new(spec, config.memory.clone())?;
        Self::with_memory(config, memory, models, controller, solver)
    }

    /// A navigator that starts from a memory (a loaded file: a robot resuming in a
    /// building it knows).
    pub fn with_memory(
        config: NavigatorConfig,
        memory: Memory,
        models: Models,
        controller: Box<dyn Controller + Send>,
        solver: Box<dyn VisitOrderSolver + Send>,
    ) -> Result<Self, PolicyError> {
        config.validate()?;
        let spec = *memory.occupancy().spec();
        let nav = memory.occupancy().navigable_mask();
        Ok(Self {
            config,
            initial_spec: spec,
            memory,
            models,
            controller,
            solver,
            safety: None,
            stage: Stage::Idle,
            sub: Subtask::new(None, spec),
            events: Vec::new(),
            kept: KeptBeliefs::default(),
            nav,
            reach: None,
            pose: Pose2::default(),
            hfov_rad: 79f64.to_radians(),
            floors: Floors::default(),
            explored: std::collections::BTreeSet::new(),
            footprint_cells: None,
        })
    }

    /// A navigator that resumes in a building it knows: every floor's memory and the
    /// floor graph from `memories` (a loaded [`ssmg_graph::FloorMemories`] file), the
    /// robot on `floor`. Give it the driver's links with
    /// [`Navigator::set_floor_links`] as for a new building (the file keeps the
    /// links' geometry, not their traversal steps). A floor whose memory has seen
    /// nothing counts as not visited yet.
    pub fn with_floor_memories(
        config: NavigatorConfig,
        memories: ssmg_graph::FloorMemories,
        floor: usize,
        models: Models,
        controller: Box<dyn Controller + Send>,
        solver: Box<dyn VisitOrderSolver + Send>,
    ) -> Result<Self, PolicyError> {
        let (mut memories, graph) = memories.into_parts();
        if floor >= memories.len() {
            return Err(PolicyError::InvalidConfig(format!(
                "the robot on floor {floor} of a building of {} floors",
                memories.len()
            )));
        }
        let memory = memories.remove(floor);
        let mut nav = Self::with_memory(config, memory, models, controller, solver)?;
        nav.floors.floor = floor;
        nav.floors.graph = graph;
        for (f, m) in memories.into_iter().enumerate() {
            let f = if f >= floor { f + 1 } else { f };
            if m.occupancy().observed_rect().is_some() {
                nav.floors.others.insert(f, m);
            }
        }
        Ok(nav)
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

    /// The memory (of the floor the robot is on: see [`Navigator::floor_memory`]).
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
        &self.sub.value
    }

    /// The models (to read a reasoner's ledger, say).
    pub const fn models(&self) -> &Models {
        &self.models
    }

    /// The models, to replace one (a simulator's detector by a model server's, say).
    /// What the old one put in memory stays.
    pub const fn models_mut(&mut self) -> &mut Models {
        &mut self.models
    }

    /// The current stage.
    pub const fn stage(&self) -> Stage {
        self.stage
    }

    /// The current target.
    pub const fn target(&self) -> Option<Target> {
        self.sub.targets.current()
    }

    /// Steps taken in this subtask.
    pub const fn steps(&self) -> u32 {
        self.sub.steps
    }

    /// How the current subtask ended, for the `end` its last step returned: found
    /// (the object, its category and place in this floor's memory, what accepted it),
    /// not found and why, or the budget.
    pub fn result(&self, end: SubtaskEnd) -> crate::SubtaskResult {
        self.sub.result.result(end, &self.memory)
    }

    /// Questions asked of the reasoner in this subtask (beliefs and verifications; a
    /// batch of node beliefs is one).
    pub const fn reasoner_calls(&self) -> u32 {
        self.sub.asked.asked()
    }

    /// What was asked of the reasoner in this subtask, by kind, with the beliefs
    /// reused and the questions the budget refused.
    pub const fn questions(&self) -> Questions {
        self.sub.asked
    }

    /// The last planned path (A*, world points).
    pub fn path(&self) -> &[Point2<f64>] {
        self.sub.motion.path()
    }

    /// The last planned visit order (frontier points or nodes, world points).
    pub fn visit_order(&self) -> &[Point2<f64>] {
        self.sub.order.points()
    }

    /// Events since the last call.
    pub fn take_events(&mut self) -> Vec<NavEvent> {
        std::mem::take(&mut self.events)
    }

    /// Starts a subtask. Memory is kept (for the value-map variant it is reset, by
    /// design); everything else of the subtask before, the value map included, is not.
    pub fn next_goal(&mut self, goal: NavGoal) -> Result<(), PolicyError> {
        if !self.config.variant.keeps_memory() {
            self.memory = Memory::new(self.initial_spec, self.config.memory.clone())?;
            self.explored.clear();
        }
        let reason = StageReason::NewGoal {
            goal: goal.goal.describe(),
        };
        self.sub = Subtask::new(Some(goal), *self.memory.occupancy().spec());
        self.transition(Stage::Retrieval, reason);
        Ok(())
    }

    /// Maps an observation without a goal (a robot between goals, or one only mapping):
    /// occupancy and the detector's objects, captioned, go into the memory; no value
    /// map, no plan, no step counted. A model that fails is reported as in
    /// [`Self::step`]; a frame the occupancy map refuses is an error. The command is to
    /// stop: a robot without a goal is held still.
    pub fn map(&mut self, obs: &DriverObservation) -> Result<StepOutcome, PolicyError> {
        self.memory
            .occupancy_mut()
            .integrate(&obs.observation.frame)?;
        self.fuse_detections(obs);
        Ok(StepOutcome {
            command: Command::Discrete(Action::Stop),
            link: None,
            stage: self.stage,
            end: None,
        })
    }

    /// One step: integrates the observation, decides, returns the command.
    pub fn step(&mut self, obs: &DriverObservation) -> Result<StepOutcome, PolicyError> {
        let goal = self.sub.goal.clone().ok_or(PolicyError::NoGoal)?;
        if self.stage == Stage::Done {
            return Ok(StepOutcome {
                command: Command::Discrete(Action::Stop),
                link: None,
                stage: Stage::Done,
                end: None,
            });
        }
        if obs.floor != self.floors.floor {
            self.arrive_on(obs.floor)?;
        }
        self.sub.steps += 1;
        self.note_bump(obs.base_in_world);
        self.pose = obs.base_in_world;
        self.perceive(obs, &goal);
        if self.sub.steps >= self.config.step_budget {
            self.transition(Stage::Done, StageReason::BudgetExhausted);
            return Ok(StepOutcome {
                command: Command::Discrete(Action::Stop),
                link: None,
                stage: Stage::Done,
                end: Some(SubtaskEnd::BudgetExhausted),
            });
        }
        let mut command = match self.decide(&goal)? {
            Act::Command(c) => c,
            Act::Link(link) => {
                self.sub.motion.sent(None, self.pose);
                return Ok(StepOutcome {
                    command: Command::Velocity(crate::driver::Velocity::default()),
                    link: Some(link),
                    stage: self.stage,
                    end: None,
                });
            }
        };
        command = self
            .sub
            .motion
            .the_other_way_if_refused(command, self.pose.yaw_rad);
        if let (Some(filter), Command::Velocity(v)) = (&self.safety, command) {
            let occupied = self.memory.occupancy().mask_of(CellState::Occupied);
            command = Command::Velocity(filter.filter(&occupied, &self.pose, v).velocity);
        }
        self.sub.motion.sent(Some(command), self.pose);
        let end = if command.is_stop() {
            if self.stage != Stage::Done {
                self.transition(Stage::Done, StageReason::Stopped);
            }
            Some(SubtaskEnd::Stopped)
        } else {
            None
        };
        Ok(StepOutcome {
            command,
            link: None,
            stage: self.stage,
            end,
        })
    }

    /// The read-only rest, for a stage (see [`View`]).
    fn view(&self) -> View<'_> {
        view_of!(self)
    }

    /// The navigator split along its owners for one decision: the read-only rest, and
    /// each part a stage may change, borrowed side by side.
    fn split(&mut self) -> (View<'_>, Split<'_>) {
        let view = view_of!(self);
        let sub = &mut self.sub;
        let split = Split {
            targets: &mut sub.targets,
            keep_outs: &mut sub.keep_outs,
            spins: &mut sub.spins,
            verdicts: &mut sub.verdicts,
            revisit: &mut sub.revisit,
            search: &mut sub.search,
            floors: &self.floors,
            value: &sub.value,
            resume: sub.resume,
            drive: Drive {
                motion: &mut sub.motion,
                controller: self.controller.as_mut(),
                footprint_cells: &mut self.footprint_cells,
            },
            planner: Planner {
                order: &mut sub.order,
                solver: self.solver.as_mut(),
            },
            asking: Asking {
                reasoner: self.models.reasoner.as_mut(),
                asked: &mut sub.asked,
                kept: &mut self.kept,
                events: Events {
                    events: &mut self.events,
                    step: sub.steps,
                },
            },
            explored: &mut self.explored,
        };
        (view, split)
    }

    fn transition(&mut self, to: Stage, reason: StageReason) {
        self.sub.result.observe_reason(&reason);
        self.events.push(NavEvent::Stage {
            step: self.sub.steps,
            from: self.stage,
            to,
            reason,
            target: self.sub.targets.current(),
        });
        if matches!(to, Stage::Exploring | Stage::Revisiting) {
            self.sub.resume = to;
        }
        self.stage = to;
    }

    fn recovery(&mut self, kind: RecoveryKind, target: Option<Target>, detail: RecoveryDetail) {
        Events {
            events: &mut self.events,
            step: self.sub.steps,
        }
        .recovery(kind, target, detail);
    }

    /// The stage handlers in turn until one sends a command. Before them, while
    /// exploring or revisiting, a target given up earlier that is now worth a try, or
    /// a newly verified detection, switches to waypoint navigation.
    fn decide(&mut self, goal: &NavGoal) -> Result<Act, PolicyError> {
        // On the way to a link too: a candidate seen there and left unjudged would
        // have the next floor's retrieval send the robot back for it.
        if matches!(
            self.stage,
            Stage::Exploring | Stage::Revisiting | Stage::ChangingFloor
        ) {
            let switch = if let Some(object) = self.retry_given_up() {
                Some(self.start_waypoint(object, StageReason::RetryGivenUp { object }))
            } else {
                let limit = self.config.max_verifications_per_step;
                let patience = self.config.reverify_after_steps;
                self.verifying()
                    .verify_candidates(goal, limit, patience)
                    .map(|object| {
                        self.start_waypoint(object, StageReason::DetectionVerified { object })
                    })
            };
            if let Some(decision) = switch {
                self.apply(decision);
            }
        }
        if matches!(self.stage, Stage::Exploring | Stage::Revisiting)
            && let Some((leaving, here, there)) = self.floor_question(goal)
        {
            let reason = StageReason::FloorUnlikely {
                floor: self.floors.floor,
                next: leaving.to,
                belief: here,
                next_belief: there,
            };
            self.leave_floor(leaving, reason);
        }
        for _ in 0..MAX_TRANSITIONS_PER_STEP {
            if matches!(self.stage, Stage::Exploring | Stage::Revisiting)
                && self.sub.spins.take_turn()
            {
                return Ok(Act::Command(self.controller.spin_step()));
            }
            let decision = match self.stage {
                Stage::Retrieval => self.retrieving().decide(goal),
                Stage::Exploring => self.exploring().decide()?,
                Stage::Revisiting => self.revisit(goal)?,
                Stage::Waypoint => self.heading_for_object().decide(),
                Stage::ChangingFloor => self.changing_floor().decide(),
                Stage::Done | Stage::Idle => Decision::Act(Command::Discrete(Action::Stop)),
            };
            match self.apply(decision) {
                Decision::Act(command) => return Ok(Act::Command(command)),
                Decision::TakeLink(link) => return Ok(Act::Link(link)),
                Decision::Switch(..)
                | Decision::Reconsider
                | Decision::ShutIn
                | Decision::StopAt(..)
                | Decision::Leave(..)
                | Decision::Replan
                | Decision::HeadFor(..) => {}
            }
        }
        // A turn in place, not a stop: a stop would end the subtask, and the changes
        // left (targets given up one by one, say) go on settling from the next step.
        self.recovery(
            RecoveryKind::NoDecision,
            self.sub.targets.current(),
            RecoveryDetail::Unsettled,
        );
        Ok(Act::Command(self.controller.spin_step()))
    }

    /// A stage found nothing in reach with places left out of reach: the robot's own
    /// contacts are taken back if that may open a way ([`Self::clear_own_contacts`]),
    /// and the stage decides again; else the stage goes on without them.
    fn shut_in(&mut self) -> Decision {
        if self.clear_own_contacts() {
            if self.stage == Stage::Revisiting {
                self.sub.revisit.take_back_given_up();
            }
            return Decision::Reconsider;
        }
        match self.stage {
            Stage::Exploring => self.exploring().nothing_in_reach(),
            Stage::Revisiting => self.revisiting().nothing_left(),
            _ => Decision::Reconsider,
        }
    }

    /// Carries a switch of stage out; hands a command or a reconsideration back. The
    /// end of a subtask is a stop at once.
    fn apply(&mut self, decision: Decision) -> Decision {
        match decision {
            Decision::ShutIn => {
                let decision = self.shut_in();
                self.apply(decision)
            }
            Decision::HeadFor(object, reason) => {
                let decision = self.start_waypoint(object, reason);
                self.apply(decision)
            }
            Decision::Replan => {
                self.replan_from_memory();
                Decision::Reconsider
            }
            Decision::Leave(leaving, reason) => {
                let decision = self.leave_floor(leaving, reason);
                self.apply(decision)
            }
            Decision::StopAt(object, reason) => {
                let confirmed = match self.sub.goal.clone() {
                    Some(goal) => self.verifying().confirm_stop(&goal, object),
                    None => None,
                };
                let decision = confirmed.unwrap_or(Decision::Switch(Stage::Done, reason));
                self.apply(decision)
            }
            // A floor searched out: another floor, if there is one to search.
            Decision::Switch(
                Stage::Done,
                reason @ (StageReason::ExploredNotFound | StageReason::RevisitedAll),
            ) if self.stage != Stage::ChangingFloor && !self.floors_is_single() => {
                if let Some(found) = self.judge_before_leaving() {
                    return found;
                }
                self.floor_searched();
                let Some(leaving) = self
                    .building()
                    .next_floor()
                    .or_else(|| self.next_floor_again())
                else {
                    return self.apply_switch(Stage::Done, reason);
                };
                let reason = StageReason::FloorSearched {
                    floor: self.floors.floor,
                    next: leaving.to,
                };
                self.leave_floor(leaving, reason)
            }
            // The search ends without the target: candidates whose second look waited
            // (`reverify_after_steps`) are judged first, so a wait never ends a
            // subtask that a verdict on the views gathered would have gone on with.
            Decision::Switch(
                Stage::Done,
                reason @ (StageReason::ExploredNotFound | StageReason::RevisitedAll),
            ) => {
                if let Some(found) = self.judge_before_leaving() {
                    return found;
                }
                self.apply_switch(Stage::Done, reason)
            }
            // A floor explored without a match: another floor not yet explored comes
            // before revisiting this one (by the floor graph), or revisiting.
            Decision::Switch(
                Stage::Revisiting,
                reason @ (StageReason::ExploredNoMatch | StageReason::NoMatchNothingToExplore),
            ) if self.stage != Stage::ChangingFloor && !self.floors_is_single() => {
                if let Some(found) = self.judge_before_leaving() {
                    return found;
                }
                match self.unexplored_floor() {
                    Some(leaving) => {
                        let reason = StageReason::FloorExplored {
                            floor: self.floors.floor,
                            next: leaving.to,
                        };
                        self.leave_floor(leaving, reason)
                    }
                    None => self.apply_switch(Stage::Revisiting, reason),
                }
            }
            Decision::Switch(to, reason) => self.apply_switch(to, reason),
            other => other,
        }
    }

    /// Before a floor searched or explored is left: verdicts on every candidate that
    /// awaits one (left unjudged, another floor's retrieval would send the robot back
    /// for it); the way to the first found to be the target.
    fn judge_before_leaving(&mut self) -> Option<Decision> {
        let goal = self.sub.goal.clone()?;
        let object = self.verifying().verify_candidates(&goal, usize::MAX, 0)?;
        let decision = self.start_waypoint(object, StageReason::DetectionVerified { object });
        Some(self.apply(decision))
    }

    fn apply_switch(&mut self, to: Stage, reason: StageReason) -> Decision {
        self.transition(to, reason);
        if to == Stage::Done {
            Decision::Act(Command::Discrete(Action::Stop))
        } else {
            Decision::Reconsider
        }
    }
}

/// Whole cells in `m` metres.
fn cells_in(m: f64, spec: &GridSpec) -> usize {
    (m / spec.resolution_m()).ceil() as usize
}

#[cfg(test)]
impl Navigator {
    /// A navigator for unit tests: the default configuration, the id-reading models
    /// with a reasoner that says yes by category, each cell of `spec` set to what
    /// `state_at` gives for its centre (`None` leaves it unseen), and the robot at
    /// `pose` with its planning mask and region made for that map.
    pub(super) fn for_tests(
        spec: GridSpec,
        state_at: impl Fn(Point2<f64>) -> Option<CellState>,
        pose: Pose2,
    ) -> Self {
        use crate::testing::{ScriptedReasoner, id_models};
        let models = id_models(
            &std::collections::BTreeMap::new(),
            ScriptedReasoner::by_category(),
        );
        let mut nav = Self::new(
            NavigatorConfig::default(),
            spec,
            models,
            Box::new(crate::DiscreteController::default()),
            Box::new(ssmg_plan::LongHorizon::default()),
        )
        .unwrap_or_else(|e| panic!("a navigator on {spec:?}: {e}"));
        for i in 0..spec.len() {
            let c = spec.cell_at(i);
            if let Some(state) = state_at(spec.cell_center(c)) {
                nav.memory
                    .occupancy_mut()
                    .set_state(c, state)
                    .unwrap_or_else(|e| panic!("cell {c:?}: {e}"));
            }
        }
        nav.pose = pose;
        nav.nav.clone_from(nav.memory.occupancy_mut().navigable());
        nav.reach = nav.find_reach();
        nav
    }
}
