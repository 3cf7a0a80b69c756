//! Revisiting: once exploration is done and memory holds no match, ask the reasoner
//! for endpoint beliefs, then junction beliefs with their endpoints' evidence; visit
//! junctions in planned order (greedy: best first), each followed by a spin and its
//! endpoints. In a building, the long-horizon order also weighs the junctions of the
//! other floors' memories; when it goes on at one of them, the robot changes floors.
//! A plan carried out with frontiers in reach again (the map grew on the way) hands
//! back to exploring, and a plan made again afterwards leaves the visited nodes out.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use nalgebra::Point2;
use ssmg_graph::{Memory, NodeRole};
use ssmg_map::ObjectInstance;
use ssmg_plan::FloorPoint;
use ssmg_skeleton::NodeId;
use ssmg_vlm::{EndpointEvidence, NodeContext, NodeKind, ObjectEntry};

use super::events::Events;
use super::floors::Building;
use super::motion::{Drive, Go};
use super::spins::Spins;
use super::targets::Targets;
use super::view::View;
use super::{Decision, NavGoal, Navigator, Stage, StageReason, Target};
use crate::PolicyError;

/// One item of the revisiting plan.
#[derive(Debug, Clone, Copy)]
pub(super) enum Visit {
    /// Go to a node.
    Node(NodeId),
    /// Spin in place where the robot is.
    Spin,
    /// Go on at a node of another floor's memory (the visit order is made again
    /// there).
    OnFloor {
        /// The floor.
        floor: usize,
        /// The node in its memory.
        node: NodeId,
        /// Where the node is, in that floor's frame.
        at: Point2<f64>,
    },
}

// Nodes within this distance of a place visited in the subtask are not planned again.
const VISITED_M: f64 = 1.0;

/// The revisiting stage's part of a subtask: its plan, once made, and the nodes it
/// reached or gave up, by floor (kept across floor changes, [`Self::arrived`]: a visit
/// order made again on coming back leaves them out).
#[derive(Debug, Clone, Default)]
pub(super) struct RevisitPlan {
    /// The visits left, once planned.
    queue: Option<VecDeque<Visit>>,
    /// Nodes reached or given up.
    visited: Vec<FloorPoint>,
    /// Those of them given up (out of reach, or no progress) rather than reached.
    nodes_given_up: Vec<FloorPoint>,
}

impl RevisitPlan {
    /// Whether a plan is made (and not used up or dropped).
    pub(super) const fn is_made(&self) -> bool {
        self.queue.is_some()
    }

    /// Takes `queue` as the plan.
    pub(super) fn set(&mut self, queue: VecDeque<Visit>) {
        self.queue = Some(queue);
    }

    /// Drops the plan: the next revisiting step plans again.
    pub(super) fn drop_plan(&mut self) {
        self.queue = None;
    }

    /// The next visit of the plan.
    fn next(&self) -> Option<Visit> {
        self.queue.as_ref().and_then(|q| q.front().copied())
    }

    /// The next visit done (or skipped).
    fn pop(&mut self) {
        if let Some(q) = self.queue.as_mut() {
            q.pop_front();
        }
    }

    /// The spin after a node skipped with it.
    fn pop_spin(&mut self) {
        if let Some(q) = self.queue.as_mut()
            && matches!(q.front(), Some(Visit::Spin))
        {
            q.pop_front();
        }
    }

    /// A node at `p` reached.
    pub(super) fn reached(&mut self, p: FloorPoint) {
        self.visited.push(p);
    }

    /// A node at `p` given up: visited, and kept to be planned again if the robot's
    /// own bumps turn out to have shut it off ([`Self::take_back_given_up`]).
    fn gave_up(&mut self, p: FloorPoint) {
        self.visited.push(p);
        self.nodes_given_up.push(p);
    }

    /// Whether any node was given up in this plan.
    fn any_given_up(&self) -> bool {
        !self.nodes_given_up.is_empty()
    }

    /// The nodes given up are no longer visited, and the plan is dropped: they are
    /// planned again.
    pub(super) fn take_back_given_up(&mut self) {
        let given_up = std::mem::take(&mut self.nodes_given_up);
        self.visited.retain(|v| !given_up.contains(v));
        self.queue = None;
    }

    /// Whether a node at `p` on `floor` is at a place visited in this subtask.
    pub(super) fn was_visited(&self, floor: usize, p: Point2<f64>) -> bool {
        self.visited
            .iter()
            .any(|v| v.floor == floor && (v.point_in_floor - p).norm() < VISITED_M)
    }

    /// The part as the robot arrives on another floor: the nodes visited stay
    /// visited; the plan and the nodes given up are of the floor left.
    pub(super) fn arrived(self) -> Self {
        Self {
            visited: self.visited,
            ..Self::default()
        }
    }
}

/// The revisiting stage's hold on the navigator: the parts it changes and a view of
/// the rest, the building's floors included ([`Navigator::revisiting`]).
pub(super) struct Revisiting<'a> {
    pub(super) view: View<'a>,
    pub(super) plan: &'a mut RevisitPlan,
    pub(super) targets: &'a mut Targets,
    pub(super) spins: &'a mut Spins,
    pub(super) drive: Drive<'a>,
    pub(super) events: Events<'a>,
    /// Where a visit planned on another floor leaves by.
    pub(super) building: Building<'a>,
}

impl Revisiting<'_> {
    /// This step's decision over the plan (made already, [`Navigator::revisit`]): the
    /// next node, a spin, a floor to leave for ([`Decision::Leave`]), or, with the plan
    /// carried out, [`Decision::ShutIn`] when nodes were given up (the robot's
    /// bumps may be what cut them off), else [`Self::nothing_left`].
    pub(super) fn decide(&mut self) -> Decision {
        let view = self.view;
        loop {
            let Some(next) = self.plan.next() else {
                if self.plan.any_given_up() {
                    return Decision::ShutIn;
                }
                return self.nothing_left();
            };
            match next {
                Visit::Spin => {
                    self.pop_visit();
                    self.spins
                        .begin(view.pose.position(), view.config.spin_turns);
                    return Decision::Act(self.drive.controller.spin_step());
                }
                Visit::Node(n) => {
                    let Some(p) = view.memory.graph().node(n).map(|n| n.position_in_world) else {
                        self.pop_visit();
                        self.plan.pop_spin();
                        continue;
                    };
                    self.targets.head_for(Target::Node(n));
                    let visited = FloorPoint::new(view.floor, p);
                    match self.drive.go_to(&view, p) {
                        Go::Command(c) => return Decision::Act(c),
                        Go::Reached => {
                            self.pop_visit();
                            self.plan.reached(visited);
                        }
                        Go::Failed(kind, why) => {
                            self.pop_visit();
                            self.plan.pop_spin();
                            self.plan.gave_up(visited);
                            self.events.recovery(kind, Some(Target::Node(n)), why);
                        }
                    }
                }
                Visit::OnFloor { floor, node, at } => {
                    self.pop_visit();
                    if let Some(leaving) = self.building.leave_toward(FloorPoint::new(floor, at)) {
                        let reason = StageReason::PlannedOnFloor {
                            floor: view.floor,
                            next: floor,
                            node,
                        };
                        return Decision::Leave(leaving, reason);
                    }
                }
            }
        }
    }

    /// The plan carried out: exploring again if the way round the nodes opened
    /// frontiers in reach, else the end.
    pub(super) fn nothing_left(&mut self) -> Decision {
        self.targets.drop_current();
        // The way round the nodes may have opened frontiers in reach: exploring
        // takes them, and revisits what it adds after (a plan made again leaves the
        // nodes visited out).
        let frontiers = self.view.reachable_frontier_points(self.targets).0.len();
        if frontiers > 0 {
            self.plan.drop_plan();
            let reason = StageReason::FrontiersReopened { frontiers };
            return Decision::Switch(Stage::Exploring, reason);
        }
        Decision::Switch(Stage::Done, StageReason::RevisitedAll)
    }

    fn pop_visit(&mut self) {
        self.plan.pop();
        self.drive.motion.forget_progress();
    }
}

impl Navigator {
    /// The revisiting stage: the plan, made once (it asks the reasoner for beliefs),
    /// then [`Revisiting::decide`].
    pub(super) fn revisit(&mut self, goal: &NavGoal) -> Result<Decision, PolicyError> {
        if !self.sub.revisit.is_made() {
            let queue = self.plan_revisit(goal)?;
            self.sub.revisit.set(queue);
        }
        Ok(self.revisiting().decide())
    }

    /// The revisiting stage's parts, split off the rest.
    pub(super) fn revisiting(&mut self) -> Revisiting<'_> {
        let (view, s) = self.split();
        Revisiting {
            view,
            plan: s.revisit,
            targets: s.targets,
            spins: s.spins,
            drive: s.drive,
            events: s.asking.events,
            building: Building {
                view,
                floors: s.floors,
                search: s.search,
            },
        }
    }

    /// Whether a node at `p` on `floor` is at a place visited in this subtask.
    pub(super) fn was_visited(&self, floor: usize, p: Point2<f64>) -> bool {
        self.sub.revisit.was_visited(floor, p)
    }

    /// Beliefs for endpoints, then junctions with their endpoints' evidence; the visit
    /// queue: junctions in planned order, each followed by a spin and its endpoints.
    /// Nodes visited in this subtask (before a floor change) are left out.
    fn plan_revisit(&mut self, goal: &NavGoal) -> Result<VecDeque<Visit>, PolicyError> {
        self.memory.refresh();
        let here = self.floors.floor;
        let graph = self.memory.graph();
        let endpoints: Vec<NodeId> = graph
            .nodes_of_role(NodeRole::Endpoint)
            .filter(|n| !self.was_visited(here, n.position_in_world))
            .map(|n| n.id)
            .collect();
        let junctions: Vec<NodeId> = graph
            .nodes_of_role(NodeRole::Junction)
            .filter(|n| !self.was_visited(here, n.position_in_world))
            .map(|n| n.id)
            .collect();
        // Endpoints first: a junction's prompt carries its endpoints' beliefs.
        let none = BTreeMap::new();
        let contexts = endpoints
            .iter()
            .map(|&e| self.node_context(e, &none))
            .collect();
        let mut beliefs = self.beliefs_of(goal, here, &endpoints, contexts);
        let contexts = junctions
            .iter()
            .map(|&j| self.node_context(j, &beliefs))
            .collect();
        let junction_beliefs = self.beliefs_of(goal, here, &junctions, contexts);
        beliefs.extend(junction_beliefs);
        let candidates = if junctions.is_empty() {
            endpoints.clone()
        } else {
            junctions
        };
        let points: Vec<Point2<f64>> = candidates
            .iter()
            .filter_map(|n| self.memory.graph().node(*n).map(|n| n.position_in_world))
            .collect();
        let elsewhere = if self.config.variant.long_horizon() {
            self.other_floor_candidates(goal)
        } else {
            Vec::new()
        };
        let order: Vec<usize> = if self.config.variant.long_horizon() {
            let b: Vec<f64> = std::iter::once(0.0)
                .chain(candidates.iter().map(|n| beliefs[n]))
                .chain(elsewhere.iter().map(|c| c.belief))
                .collect();
            if elsewhere.is_empty() {
                let (view, mut split) = self.split();
                let here = view.pose.position();
                let tau = view.config.belief_tau;
                (split.planner).plan_order(
                    &view,
                    &mut split.asking.events,
                    here,
                    &points,
                    &b,
                    tau,
                )?
            } else {
                self.plan_across_floors(&points, &elsewhere, &b, self.config.belief_tau)?
            }
        } else {
            let mut idx: Vec<usize> = (0..candidates.len()).collect();
            idx.sort_by(|&a, &b| beliefs[&candidates[b]].total_cmp(&beliefs[&candidates[a]]));
            self.sub.order.set(idx.iter().map(|&i| points[i]).collect());
            idx
        };
        let mut visits: Vec<NodeId> = Vec::new();
        // Where the order leaves this floor: the rest is planned again over there.
        let mut away = None;
        for k in order {
            let Some(&n) = candidates.get(k) else {
                away = elsewhere.get(k - candidates.len()).copied();
                break;
            };
            visits.push(n);
            visits.extend(by_belief(self.memory.graph().linked_endpoints(n), &beliefs));
        }
        if away.is_none() {
            let mut rest: Vec<NodeId> = endpoints;
            rest.sort_by(|a, b| beliefs[b].total_cmp(&beliefs[a]));
            visits.extend(rest);
        }
        let mut queue = VecDeque::new();
        let mut seen = BTreeSet::new();
        for n in visits {
            if seen.insert(n) {
                queue.push_back(Visit::Node(n));
                queue.push_back(Visit::Spin);
            }
        }
        if let Some(c) = away {
            queue.push_back(Visit::OnFloor {
                floor: c.floor,
                node: c.node,
                at: c.at,
            });
        }
        Ok(queue)
    }

    fn node_context(&self, id: NodeId, known: &BTreeMap<NodeId, f64>) -> Option<NodeContext> {
        self.node_context_in(&self.memory, id, known)
    }

    /// The prompt's view of node `id` of `memory` (this floor's or another's).
    pub(super) fn node_context_in(
        &self,
        memory: &Memory,
        id: NodeId,
        known: &BTreeMap<NodeId, f64>,
    ) -> Option<NodeContext> {
        let sub = memory.subgraph(id).ok()?;
        let kind = match sub.node.role() {
            NodeRole::Endpoint => NodeKind::Endpoint,
            NodeRole::Junction => NodeKind::Junction,
        };
        let picture = |n: NodeId| {
            self.config
                .node_pictures
                .then(|| memory.node_png(n, &self.config.picture).ok())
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
}

/// The prompt's list of a node's objects: id, class, the captions of its views.
fn entries(objects: &[&ObjectInstance]) -> Vec<ObjectEntry> {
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
}

/// A junction's linked endpoints to visit after it, best belief first. One visited
/// before the plan was made has no belief and is left out: it is not visited again.
fn by_belief(mut linked: Vec<NodeId>, beliefs: &BTreeMap<NodeId, f64>) -> Vec<NodeId> {
    linked.retain(|e| beliefs.contains_key(e));
    linked.sort_by(|a, b| beliefs[b].total_cmp(&beliefs[a]));
    linked
}

#[cfg(test)]
mod tests {
    use ssmg_map::{CellState, GridSpec};

    use super::*;
    use crate::Pose2;

    // The revisit plan on its own.

    fn at(floor: usize, x: f64, y: f64) -> FloorPoint {
        FloorPoint::new(floor, Point2::new(x, y))
    }

    #[test]
    fn a_node_visited_on_one_floor_is_not_visited_on_another() {
        let mut plan = RevisitPlan::default();
        plan.reached(at(0, 2.0, 3.0));
        assert!(plan.was_visited(0, Point2::new(2.5, 3.0)));
        assert!(!plan.was_visited(1, Point2::new(2.0, 3.0)));
        assert!(!plan.was_visited(0, Point2::new(3.5, 3.0)));
    }

    #[test]
    fn nodes_given_up_are_planned_again_when_taken_back_and_reached_ones_are_not() {
        let mut plan = RevisitPlan::default();
        plan.set(VecDeque::from([Visit::Spin]));
        plan.reached(at(0, 0.0, 0.0));
        plan.gave_up(at(0, 5.0, 0.0));
        assert!(plan.any_given_up());
        plan.take_back_given_up();
        assert!(!plan.is_made(), "the plan is made again");
        assert!(!plan.any_given_up());
        assert!(plan.was_visited(0, Point2::new(0.0, 0.0)));
        assert!(!plan.was_visited(0, Point2::new(5.0, 0.0)));
    }

    #[test]
    fn arriving_on_another_floor_keeps_what_was_visited_and_drops_the_plan() {
        let mut plan = RevisitPlan::default();
        plan.set(VecDeque::from([Visit::Spin, Visit::Spin]));
        plan.gave_up(at(1, 4.0, 4.0));
        let plan = plan.arrived();
        assert!(!plan.is_made());
        assert!(!plan.any_given_up());
        assert!(plan.was_visited(1, Point2::new(4.0, 4.0)));
    }

    #[test]
    fn a_node_skipped_takes_its_spin_with_it_and_nothing_else() {
        let mut plan = RevisitPlan::default();
        plan.set(VecDeque::from([
            Visit::Node(NodeId(1)),
            Visit::Spin,
            Visit::Node(NodeId(2)),
        ]));
        plan.pop();
        plan.pop_spin();
        assert!(matches!(plan.next(), Some(Visit::Node(NodeId(2)))));
        plan.pop_spin();
        assert!(matches!(plan.next(), Some(Visit::Node(NodeId(2)))));
        plan.pop();
        assert!(plan.next().is_none());
        assert!(plan.is_made(), "used up is not dropped");
    }

    proptest::proptest! {
        #[test]
        fn every_place_reached_or_given_up_is_visited_until_taken_back(
            places in proptest::collection::vec((0usize..3, -20.0f64..20.0, -20.0f64..20.0, proptest::bool::ANY), 0..30),
        ) {
            let mut plan = RevisitPlan::default();
            for &(f, x, y, reached) in &places {
                if reached {
                    plan.reached(at(f, x, y));
                } else {
                    plan.gave_up(at(f, x, y));
                }
            }
            for &(f, x, y, _) in &places {
                proptest::prop_assert!(plan.was_visited(f, Point2::new(x, y)));
            }
            plan.take_back_given_up();
            for &(f, x, y, reached) in &places {
                if reached {
                    proptest::prop_assert!(plan.was_visited(f, Point2::new(x, y)));
                }
            }
            let only_given_up = places.iter().filter(|p| !p.3).all(|&(f, x, y, _)| {
                !places.iter().any(|q| q.3 && q.0 == f && (Point2::new(q.1, q.2) - Point2::new(x, y)).norm() < VISITED_M)
            });
            if only_given_up {
                for &(f, x, y, reached) in &places {
                    if !reached {
                        proptest::prop_assert!(!plan.was_visited(f, Point2::new(x, y)));
                    }
                }
            }
        }
    }

    /// A corridor 1 m wide seen free from x 0.5 to 7.5 m, the robot at x 5 m, its
    /// ends walled off, or left unknown past the east end if `open_east`; revisiting,
    /// its plan carried out to the last node.
    fn revisited_corridor(open_east: bool) -> Navigator {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 160, 60).unwrap();
        let state = move |p: Point2<f64>| {
            let band = (1.0..2.0).contains(&p.y);
            Some(if band && (0.5..7.5).contains(&p.x) {
                CellState::Free
            } else if band && open_east && p.x >= 7.5 {
                CellState::Unknown
            } else {
                CellState::Occupied
            })
        };
        let mut nav = Navigator::for_tests(spec, state, Pose2::new(5.0, 1.5, 0.0));
        nav.stage = Stage::Revisiting;
        nav.sub.revisit.set(VecDeque::new());
        nav
    }

    #[test]
    fn revisiting_that_ends_with_frontiers_in_reach_explores_them_instead_of_stopping() {
        let goal = NavGoal::object("chair");
        let mut nav = revisited_corridor(true);
        let reopened = nav.revisit(&goal).unwrap();
        let Decision::Switch(Stage::Exploring, StageReason::FrontiersReopened { frontiers }) =
            reopened
        else {
            panic!("{reopened:?}");
        };
        assert!(frontiers >= 1);
        // The plan is made again once exploring is done: nodes it adds are visited.
        assert!(!nav.sub.revisit.is_made());
        // Walled off, nothing is left: the subtask ends.
        let mut nav = revisited_corridor(false);
        assert_eq!(
            nav.revisit(&goal).unwrap(),
            Decision::Switch(Stage::Done, StageReason::RevisitedAll)
        );
        // A frontier given up in this subtask does not reopen.
        let mut nav = revisited_corridor(true);
        let points = nav.view().frontier_points(&nav.sub.targets);
        assert!(!points.is_empty());
        for p in points {
            nav.sub.targets.block(Target::Frontier(p));
        }
        assert_eq!(
            nav.revisit(&goal).unwrap(),
            Decision::Switch(Stage::Done, StageReason::RevisitedAll)
        );
    }

    #[test]
    fn regression_a_linked_endpoint_visited_before_the_plan_is_left_out_not_a_panic() {
        // Planned again (after a floor change, or once the robot took its bumps back),
        // a junction given up before came back with an endpoint reached before: that
        // endpoint had no belief, and sorting by belief indexed the map by it.
        let beliefs = BTreeMap::from([(NodeId(1), 2.0), (NodeId(3), 7.5)]);
        let linked = vec![NodeId(1), NodeId(2), NodeId(3)];
        assert_eq!(by_belief(linked, &beliefs), vec![NodeId(3), NodeId(1)]);
        assert!(by_belief(vec![NodeId(9)], &beliefs).is_empty());
    }
}
