//! What the navigator tells its caller: stages, targets, why it changed stage, which
//! fallback it took and why. Every reason is a type with its payload (object ids,
//! metres, counts) and a `Display` for the log; [`StageReason::tag`] names the kind
//! for scripts that count them.

use std::fmt;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::ObjectId;
use ssmg_skeleton::NodeId;
use ssmg_vlm::Source;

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
    /// Going to another floor: to a link's end, then through it.
    ChangingFloor,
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
    /// Nothing was left to reach while the robot's own bumps lay around it: their
    /// evidence near it was taken back and the robot planned again.
    ClearedContacts,
    /// The subtask's reasoner questions ([`crate::NavigatorConfig::vlm_budget`]) are
    /// spent: node beliefs come from the value map and candidates are taken on the
    /// detector's word until the subtask ends.
    VlmBudgetSpent,
}

/// Why the navigator changed stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum StageReason {
    /// A subtask began.
    NewGoal {
        /// The goal, for people.
        goal: String,
    },
    /// The subtask's step budget ran out.
    BudgetExhausted,
    /// The command was a stop.
    Stopped,
    /// The memory held a same-category object that the reasoner verified.
    MemoryMatch {
        /// The object.
        object: ObjectId,
    },
    /// A target given up earlier in the subtask is worth another try.
    RetryGivenUp {
        /// The object.
        object: ObjectId,
    },
    /// A new detection was verified as the target.
    DetectionVerified {
        /// The object.
        object: ObjectId,
    },
    /// No verified match in memory, and frontiers remain.
    NoMatchFrontiersRemain,
    /// No verified match in memory, and nothing is left to explore.
    NoMatchNothingToExplore,
    /// No verified match in memory (a variant that does not revisit).
    NoMatch,
    /// Every reachable frontier was explored without a match: revisiting follows.
    ExploredNoMatch,
    /// Every reachable frontier was explored without a match, and the variant does not
    /// revisit: the subtask ends.
    ExploredNotFound,
    /// Every planned memory node was revisited without finding the target.
    RevisitedAll,
    /// Every planned memory node was revisited, and frontiers the robot can reach
    /// opened on the way (the map grew, bumps' keep-outs lapsed): exploring again.
    FrontiersReopened {
        /// How many frontier points are in reach.
        frontiers: usize,
    },
    /// Waypoint navigation had no object to go to.
    NoObjectTarget,
    /// The target object left the memory (joined into another, say).
    ObjectGone {
        /// The object.
        object: ObjectId,
    },
    /// The target was given up (see the recovery event before this one).
    GaveUp {
        /// The object.
        object: ObjectId,
    },
    /// Close to the target with it in view: stop.
    ReachedInView {
        /// The object.
        object: ObjectId,
        /// The stop distance, metres.
        within_m: f64,
    },
    /// As close to the target as the map allows, with it in view: stop.
    AsCloseAsMapAllows {
        /// The object.
        object: ObjectId,
    },
    /// At the target, the reasoner, asked again on the views gathered on the way, said
    /// it is not the target: the search goes on.
    NotConfirmed {
        /// The object.
        object: ObjectId,
    },
    /// The robot is on another floor.
    FloorChanged {
        /// The floor it left.
        from: usize,
        /// The floor it is on.
        to: usize,
    },
    /// This floor is searched out without finding the target: on to another.
    FloorSearched {
        /// The floor searched.
        floor: usize,
        /// The floor to search next.
        next: usize,
    },
    /// This floor is explored without a match and another is not yet: on to that
    /// one, before revisiting any.
    FloorExplored {
        /// The floor explored.
        floor: usize,
        /// The floor to explore next.
        next: usize,
    },
    /// Memory holds a same-category object on another floor and none on this one.
    MatchOnFloor {
        /// The floor.
        floor: usize,
    },
    /// A candidate in another floor's memory was verified the target from its kept
    /// views: on to that floor, where it is judged again on arrival.
    TargetOnFloor {
        /// The floor whose memory holds it.
        floor: usize,
        /// The object, in that floor's memory.
        object: ObjectId,
    },
    /// The floor question found another floor enough likelier than this one, which
    /// is left before it is searched out.
    FloorUnlikely {
        /// The floor left.
        floor: usize,
        /// The floor to search next.
        next: usize,
        /// The belief (0 to 10) that the target is on `floor`.
        belief: f64,
        /// The belief that it is on `next`.
        next_belief: f64,
    },
    /// The visit order across floors goes on at a node of another floor.
    PlannedOnFloor {
        /// The floor left.
        floor: usize,
        /// The floor of the node.
        next: usize,
        /// The node, in `next`'s memory.
        node: NodeId,
    },
    /// No link leads to the floor the robot was leaving for: it counts as searched,
    /// and the search of this floor, not finished, goes on.
    FloorOutOfReach {
        /// The floor out of reach.
        floor: usize,
    },
    /// No floor is left to search, or none can be reached.
    NoFloorLeft,
}

impl StageReason {
    /// A short stable name of the reason's kind (`gave_up`, `revisited_all`, ...), the
    /// same as its serialised name: episode records carry it for scripts to count.
    pub const fn tag(&self) -> &'static str {
        match self {
            Self::NewGoal { .. } => "new_goal",
            Self::BudgetExhausted => "budget_exhausted",
            Self::Stopped => "stopped",
            Self::MemoryMatch { .. } => "memory_match",
            Self::RetryGivenUp { .. } => "retry_given_up",
            Self::DetectionVerified { .. } => "detection_verified",
            Self::NoMatchFrontiersRemain => "no_match_frontiers_remain",
            Self::NoMatchNothingToExplore => "no_match_nothing_to_explore",
            Self::NoMatch => "no_match",
            Self::ExploredNoMatch => "explored_no_match",
            Self::ExploredNotFound => "explored_not_found",
            Self::RevisitedAll => "revisited_all",
            Self::FrontiersReopened { .. } => "frontiers_reopened",
            Self::NoObjectTarget => "no_object_target",
            Self::ObjectGone { .. } => "object_gone",
            Self::GaveUp { .. } => "gave_up",
            Self::ReachedInView { .. } => "reached_in_view",
            Self::AsCloseAsMapAllows { .. } => "as_close_as_map_allows",
            Self::NotConfirmed { .. } => "not_confirmed",
            Self::FloorChanged { .. } => "floor_changed",
            Self::FloorSearched { .. } => "floor_searched",
            Self::FloorExplored { .. } => "floor_explored",
            Self::MatchOnFloor { .. } => "match_on_floor",
            Self::TargetOnFloor { .. } => "target_on_floor",
            Self::FloorUnlikely { .. } => "floor_unlikely",
            Self::PlannedOnFloor { .. } => "planned_on_floor",
            Self::FloorOutOfReach { .. } => "floor_out_of_reach",
            Self::NoFloorLeft => "no_floor_left",
        }
    }
}

impl fmt::Display for StageReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NewGoal { goal } => write!(f, "new goal: {goal}"),
            Self::BudgetExhausted => f.write_str("step budget exhausted"),
            Self::Stopped => f.write_str("stop"),
            Self::MemoryMatch { .. } => f.write_str("memory holds a verified match"),
            Self::RetryGivenUp { .. } => {
                f.write_str("a target given up earlier is worth another try")
            }
            Self::DetectionVerified { .. } => {
                f.write_str("a new detection was verified as the target")
            }
            Self::NoMatchFrontiersRemain => {
                f.write_str("no verified match in memory; frontiers remain")
            }
            Self::NoMatchNothingToExplore => {
                f.write_str("no verified match in memory; nothing left to explore")
            }
            Self::NoMatch => f.write_str("no verified match in memory"),
            Self::ExploredNoMatch => f.write_str("exploration complete; no match found"),
            Self::ExploredNotFound => f.write_str("exploration complete; target not found"),
            Self::RevisitedAll => f.write_str("revisited every planned node; target not found"),
            Self::FrontiersReopened { frontiers } => write!(
                f,
                "revisited every planned node; {frontiers} frontier points in reach again"
            ),
            Self::NoObjectTarget => f.write_str("waypoint without an object target"),
            Self::ObjectGone { object } => write!(f, "object {object} is no longer in memory"),
            Self::GaveUp { object } => write!(f, "object {object} given up"),
            Self::ReachedInView { object, within_m } => {
                write!(
                    f,
                    "within {within_m:.2} m of object {object} with it in view"
                )
            }
            Self::AsCloseAsMapAllows { object } => {
                write!(f, "as close to object {object} as the map allows")
            }
            Self::NotConfirmed { object } => {
                write!(
                    f,
                    "object {object} not confirmed as the target on its new views"
                )
            }
            Self::FloorChanged { from, to } => write!(f, "from floor {from} to floor {to}"),
            Self::FloorSearched { floor, next } => {
                write!(
                    f,
                    "floor {floor} searched without a match; on to floor {next}"
                )
            }
            Self::FloorExplored { floor, next } => write!(
                f,
                "floor {floor} explored without a match; on to floor {next}, not explored yet"
            ),
            Self::MatchOnFloor { floor } => write!(
                f,
                "no same-category object in this floor's memory; floor {floor}'s holds one"
            ),
            Self::TargetOnFloor { floor, object } => write!(
                f,
                "object {} in floor {floor}'s memory verified the target; on to floor {floor}",
                object.0
            ),
            Self::FloorUnlikely {
                floor,
                next,
                belief,
                next_belief,
            } => write!(
                f,
                "floor {floor} unlikely ({belief:.1}/10); on to floor {next} ({next_belief:.1}/10)"
            ),
            Self::PlannedOnFloor { floor, next, node } => write!(
                f,
                "the visit order goes on from floor {floor} at node {node} of floor {next}"
            ),
            Self::FloorOutOfReach { floor } => write!(
                f,
                "no link leads to floor {floor}; the search of this floor goes on"
            ),
            Self::NoFloorLeft => f.write_str("no floor left to search that a link reaches"),
        }
    }
}

/// Which part of perception failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum PerceptionPart {
    /// The occupancy grid rejected the frame.
    Occupancy,
    /// The relevance scorer failed.
    Scorer,
    /// The value map rejected the score.
    ValueMap,
    /// The detector failed.
    Detector,
    /// The captioner failed (the view is kept uncaptioned).
    Captioner,
    /// The object map rejected a detection.
    ObjectMap,
}

/// What exactly went wrong, or what the fallback did, with its numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum RecoveryDetail {
    /// No navigable cell near the robot to plan from.
    NoCellNearRobot,
    /// No navigable cell near the target point.
    NoCellNearTarget,
    /// No navigable cell near the target object.
    NoCellNearObject,
    /// A* found no path.
    NoPath {
        /// The planner's error.
        error: String,
    },
    /// No progress toward the target.
    NoProgress {
        /// Steps without progress.
        steps: u32,
        /// Path length still to go, metres.
        left_m: f64,
    },
    /// The planner reached none of the frontier points (they are given up).
    NoFrontierReached,
    /// The planner rejected the beliefs: candidates are visited best first.
    PlannerFailed {
        /// The planner's error.
        error: String,
    },
    /// Stage transitions did not settle within one step: the robot turns in place and
    /// the navigator decides again on the next step.
    Unsettled,
    /// A perception model or map failed on this step's observation.
    Perception {
        /// Which part.
        part: PerceptionPart,
        /// Its error.
        error: String,
    },
    /// A candidate's verification failed.
    VerificationFailed {
        /// Failures on this object so far.
        errors: u32,
        /// Failures after which it is given up.
        limit: u32,
        /// The reasoner's error.
        error: String,
    },
    /// A node belief failed: the value map's belief was used.
    BeliefFailed {
        /// The reasoner's error.
        error: String,
        /// The value-map belief used instead, 0 to 10.
        fallback: f64,
    },
    /// A forward step was blocked.
    Bumped {
        /// Blocked forward steps in a row at one place (turns in between do not
        /// break the row).
        in_a_row: u32,
        /// Cells ahead newly marked occupied (never seen down to the floor).
        marked: usize,
        /// Cells kept out of this subtask's plans (seen free, bumped into repeatedly).
        held: usize,
        /// For how many steps they are kept out.
        for_steps: u32,
    },
    /// The robot has stayed in one place while heading for targets (turning back and
    /// forth between two of them, or toward a lookahead point that keeps moving).
    Pinned {
        /// Steps it has stayed within `within_m` of one point.
        steps: u32,
        /// How far it may have moved, metres.
        within_m: f64,
    },
    /// The robot stood in a sliver of the navigable map.
    Sliver {
        /// Cells of the way out that joined the planning mask.
        way_cells: usize,
    },
    /// The robot's own bumps' evidence near it was taken back.
    Contacts {
        /// Cells of the memory marked occupied by bumps, now as they were before.
        marked: usize,
        /// This subtask's kept-out bump points dropped.
        held: usize,
        /// Within this distance of the robot, metres.
        within_m: f64,
    },
    /// The subtask's reasoner questions are spent.
    QuestionsSpent {
        /// Questions asked this subtask (the budget).
        asked: u32,
    },
    /// The base did not take a link when asked, this many times in a row.
    LinkRefused {
        /// Refusals.
        times: u32,
    },
    /// The link has no end on the robot's floor.
    LinkNotOnFloor,
    /// The link's end cannot be reached on this floor.
    LinkUnreachable,
}

impl fmt::Display for RecoveryDetail {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoCellNearRobot => f.write_str("no navigable cell near the robot"),
            Self::NoCellNearTarget => f.write_str("no navigable cell near the target"),
            Self::NoCellNearObject => f.write_str("no navigable cell near the object"),
            Self::NoPath { error } => write!(f, "A*: {error}"),
            Self::NoProgress { steps, left_m } => {
                write!(f, "no progress in {steps} steps ({left_m:.2} m left)")
            }
            Self::NoFrontierReached => f.write_str("the planner reached no frontier point"),
            Self::PlannerFailed { error } => write!(f, "planner: {error}; visiting by belief"),
            Self::Unsettled => f.write_str("stage transitions did not settle"),
            Self::Perception { part, error } => match part {
                PerceptionPart::Occupancy => write!(f, "occupancy: {error}"),
                PerceptionPart::Scorer => write!(f, "scorer: {error}"),
                PerceptionPart::ValueMap => write!(f, "value map: {error}"),
                PerceptionPart::Detector => write!(f, "detector: {error}"),
                PerceptionPart::Captioner => {
                    write!(f, "captioner: {error}; the view is kept uncaptioned")
                }
                PerceptionPart::ObjectMap => write!(f, "object map: {error}"),
            },
            Self::VerificationFailed {
                errors,
                limit,
                error,
            } => write!(f, "verification failed ({errors} of {limit}): {error}"),
            Self::BeliefFailed { error, fallback } => {
                write!(f, "belief: {error}; value-map belief {fallback:.2}")
            }
            Self::Bumped {
                in_a_row,
                marked,
                held,
                for_steps,
            } => write!(
                f,
                "forward step blocked ({in_a_row} in a row); {marked} cells ahead marked \
                 occupied, {held} kept out of plans for {for_steps} steps"
            ),
            Self::QuestionsSpent { asked } => write!(
                f,
                "{asked} reasoner questions asked, the subtask's budget; value-map beliefs \
                 and the detector's word from now on"
            ),
            Self::Pinned { steps, within_m } => write!(
                f,
                "the robot stayed within {within_m:.2} m of one point for {steps} steps"
            ),
            Self::Sliver { way_cells } => write!(
                f,
                "the robot stands in a sliver of the navigable map; planning over \
                 {way_cells} cells seen free to a larger region"
            ),
            Self::Contacts {
                marked,
                held,
                within_m,
            } => write!(
                f,
                "nothing left to reach with the robot's own bumps around it: {marked} cells \
                 they marked and {held} kept-out points within {within_m:.1} m taken back"
            ),
            Self::LinkRefused { times } => {
                write!(f, "the base did not take the link, {times} times in a row")
            }
            Self::LinkNotOnFloor => f.write_str("the link has no end on this floor"),
            Self::LinkUnreachable => f.write_str("the link's end cannot be reached"),
        }
    }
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
        reason: StageReason,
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
        detail: RecoveryDetail,
    },
    /// A node belief from the reasoner (or its fallback).
    Belief {
        /// Step of the subtask.
        step: u32,
        /// The floor whose memory holds the node (0 in a building of one floor).
        #[serde(default)]
        floor: usize,
        /// The node.
        node: NodeId,
        /// Belief, 0 to 10.
        value: f64,
        /// The reasoner's reason.
        reason: String,
        /// Whether it came from the model, a cache, or a fallback (`None`: the
        /// navigator's own value-map fallback after a reasoner error).
        source: Option<Source>,
    },
    /// A verification of a candidate object.
    Verification {
        /// Step of the subtask.
        step: u32,
        /// The floor whose memory holds the object (0 in a building of one floor).
        #[serde(default)]
        floor: usize,
        /// The object.
        object: ObjectId,
        /// The verdict.
        is_target: bool,
        /// Its confidence.
        confidence: f64,
    },
}

/// Where a stage reports its fallbacks: the navigator's events, at the step.
pub(super) struct Events<'a> {
    pub(super) events: &'a mut Vec<NavEvent>,
    pub(super) step: u32,
}

impl Events<'_> {
    /// A fallback of `kind` (on `target`, if any), with its detail.
    pub(super) fn recovery(
        &mut self,
        kind: RecoveryKind,
        target: Option<Target>,
        detail: RecoveryDetail,
    ) {
        self.events.push(NavEvent::Recovery {
            step: self.step,
            kind,
            target,
            detail,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reason_serialises_under_its_tag_and_prints_its_numbers() {
        let r = StageReason::ReachedInView {
            object: ObjectId(4),
            within_m: 0.9,
        };
        assert_eq!(r.to_string(), "within 0.90 m of object 4 with it in view");
        let json = serde_json::to_value(&r).unwrap_or_default();
        assert!(json.get(r.tag()).is_some(), "{json}");
        for r in [
            StageReason::PlannedOnFloor {
                floor: 0,
                next: 2,
                node: NodeId(7),
            },
            StageReason::FloorOutOfReach { floor: 1 },
            StageReason::NotConfirmed {
                object: ObjectId(3),
            },
            StageReason::FloorExplored { floor: 0, next: 1 },
            StageReason::FrontiersReopened { frontiers: 3 },
        ] {
            let json = serde_json::to_value(&r).unwrap_or_default();
            assert!(json.get(r.tag()).is_some(), "{json}");
        }
        assert_eq!(
            StageReason::PlannedOnFloor {
                floor: 0,
                next: 2,
                node: NodeId(7)
            }
            .to_string(),
            "the visit order goes on from floor 0 at node 7 of floor 2"
        );
        assert_eq!(
            StageReason::FrontiersReopened { frontiers: 3 }.to_string(),
            "revisited every planned node; 3 frontier points in reach again"
        );
        assert_eq!(
            StageReason::NotConfirmed {
                object: ObjectId(3)
            }
            .to_string(),
            "object 3 not confirmed as the target on its new views"
        );
        for unit in [
            StageReason::RevisitedAll,
            StageReason::BudgetExhausted,
            StageReason::NoMatch,
        ] {
            let json = serde_json::to_value(&unit).unwrap_or_default();
            assert_eq!(json.as_str(), Some(unit.tag()));
        }
        let d = RecoveryDetail::NoProgress {
            steps: 20,
            left_m: 3.456,
        };
        assert_eq!(d.to_string(), "no progress in 20 steps (3.46 m left)");
        let back: RecoveryDetail =
            serde_json::from_value(serde_json::to_value(&d).unwrap_or_default())
                .unwrap_or(RecoveryDetail::Unsettled);
        assert_eq!(back, d);
    }
}
