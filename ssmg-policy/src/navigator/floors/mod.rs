//! Floors: the floor the robot is on, the memories of the others, and changing floors
//! by plan. The robot searches its own floor first; when that floor is searched out
//! (or, with [`crate::FloorOrder::FloorGraph`], when a candidate in another floor's memory
//! is verified the target, or memory holds a same-category object on another floor
//! and none on this one) it heads for the first link of the shortest way to the
//! chosen floor, takes it, and starts over with retrieval there.
//!
//! This file is the building as the navigator knows it (the floors, their memories,
//! the links and the ways between floors) and the subtask's search across floors
//! ([`FloorSearch`]); [`choice`] chooses the next floor (the floor question among it),
//! [`elsewhere`] weighs the candidates and nodes of other floors, and [`change`] takes
//! the robot there.

use std::collections::BTreeMap;

use nalgebra::Point2;
use ssmg_graph::{FloorMemories, Memory};
use ssmg_plan::{FloorGraph, FloorPoint, distance_field_m};
use ssmg_skeleton::NodeId;

use super::Navigator;
use super::view::View;
use crate::PolicyError;
use crate::driver::FloorLinkInfo;

mod change;
mod choice;
mod elsewhere;

/// The building as the navigator knows it.
#[derive(Debug, Clone)]
pub(super) struct Floors {
    pub(super) floor: usize,
    links: Vec<FloorLinkInfo>,
    pub(super) graph: FloorGraph,
    /// The memories of the floors the robot is not on.
    pub(super) others: BTreeMap<usize, Memory>,
}

impl Default for Floors {
    fn default() -> Self {
        Self {
            floor: 0,
            links: Vec::new(),
            graph: FloorGraph::single(),
            others: BTreeMap::new(),
        }
    }
}

/// A floor change under way: the floor it is for and the link taken toward it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Leaving {
    /// Where the robot is going.
    pub(super) to: usize,
    /// The link it heads for on this floor (`None`: to be planned from here).
    pub(super) link: Option<usize>,
    /// Whether the link was asked for on the last step.
    pub(super) asked: bool,
    /// Times the base did not take it when asked.
    pub(super) refused: u32,
    /// Whether the keep-outs after bumps were released to reach this link.
    pub(super) released: bool,
}

impl Leaving {
    pub(super) const fn toward(to: usize, link: usize) -> Self {
        Self {
            to,
            link: Some(link),
            asked: false,
            refused: 0,
            released: false,
        }
    }
}

/// The subtask's search across floors: the floors searched out (or out of reach), the
/// links given up, the floor change under way and the floor question's last answer.
/// It goes with the subtask from floor to floor ([`Self::arrived`]).
#[derive(Debug, Clone, Default)]
pub(super) struct FloorSearch {
    /// Floors searched out in this subtask (or out of reach: see `unreached`).
    floors_done: Vec<usize>,
    /// Floors given up in this subtask for want of a way there, with the step (`None`
    /// once tried again): the map grows and bumps' keep-outs lapse, so each is tried
    /// once more when no other floor is left.
    unreached: Vec<(usize, Option<u32>)>,
    /// Links given up in this subtask (unreachable, or refused by the base).
    links_given_up: Vec<usize>,
    /// Those of them the base refused to take.
    links_refused: Vec<usize>,
    /// The floor change under way.
    leaving: Option<Leaving>,
    /// The last answer to the floor question, a belief per floor.
    floor_beliefs: Option<Vec<f64>>,
    /// The subtask's step count when the floor question was last due.
    floor_asked_at: u32,
}

impl FloorSearch {
    /// Whether `floor` is searched out (or out of reach) in this subtask.
    pub(super) fn is_done(&self, floor: usize) -> bool {
        self.floors_done.contains(&floor)
    }

    /// Marks `floor` searched out.
    pub(super) fn mark_done(&mut self, floor: usize) {
        if !self.floors_done.contains(&floor) {
            self.floors_done.push(floor);
        }
    }

    /// Makes `floor` searchable again.
    pub(super) fn reopen(&mut self, floor: usize) {
        self.floors_done.retain(|f| *f != floor);
    }

    /// No way leads to `floor` at `step`: it counts as searched, and, the first time,
    /// it is kept to be tried once more ([`Self::due_again`]).
    pub(super) fn out_of_reach(&mut self, floor: usize, step: u32) {
        if !self.floors_done.contains(&floor) {
            self.floors_done.push(floor);
            if self.unreached.iter().all(|(f, _)| *f != floor) {
                self.unreached.push((floor, Some(step)));
            }
        }
    }

    /// The floors out of reach since a step before `now`, each given once in a
    /// subtask: they may be tried again.
    pub(super) fn due_again(&mut self, now: u32) -> Vec<usize> {
        let mut again = Vec::new();
        for (floor, at) in &mut self.unreached {
            if at.is_some_and(|at| at < now) {
                *at = None;
                again.push(*floor);
            }
        }
        again
    }

    /// Calls off the floor change under way: the target is on this floor.
    pub(super) const fn call_off(&mut self) {
        self.leaving = None;
    }

    /// The search as the robot arrives on `floor` at the subtask's step `steps`: all of
    /// it goes on, but the floor question waits for the robot to look around it (it was
    /// last due now), and a change under way goes on only toward a floor beyond this
    /// one, its next link to be planned from where the robot arrived.
    pub(super) fn arrived(self, floor: usize, steps: u32) -> Self {
        Self {
            floor_asked_at: steps,
            leaving: self.leaving.filter(|l| l.to != floor).map(|l| Leaving {
                link: None,
                asked: false,
                refused: 0,
                released: false,
                ..l
            }),
            ..self
        }
    }
}

/// A node of another floor's memory that a visit order across floors weighs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Elsewhere {
    /// Its floor.
    pub(super) floor: usize,
    /// The node, in that floor's memory.
    pub(super) node: NodeId,
    /// Where it is, in that floor's frame.
    pub(super) at: Point2<f64>,
    /// The belief (0 to 10) that the target is there.
    pub(super) belief: f64,
}

impl Navigator {
    /// Tells the navigator the building's links between floors (as
    /// [`crate::Driver::floor_links`] reports them). Without links it is a navigator of
    /// one floor.
    pub fn set_floor_links(&mut self, links: Vec<FloorLinkInfo>) -> Result<(), PolicyError> {
        // Every floor the links, the robot or a kept memory names: a memory resumed
        // from a file is never dropped for links that leave its floor out.
        let floors = links
            .iter()
            .flat_map(|l| [l.link.a.floor, l.link.b.floor])
            .chain([self.floors.floor])
            .chain(self.floors.others.keys().copied())
            .chain(self.floors.graph.floors().checked_sub(1))
            .max()
            .map_or(1, |m| m + 1);
        self.floors.graph = FloorGraph::new(floors, links.iter().map(|l| l.link).collect())?;
        self.floors.links = links;
        Ok(())
    }

    /// The floor the robot is on (from the last observation).
    pub const fn floor(&self) -> usize {
        self.floors.floor
    }

    /// The memory of `floor` (`None` for a floor not visited yet).
    pub fn floor_memory(&self, floor: usize) -> Option<&Memory> {
        if floor == self.floors.floor {
            Some(&self.memory)
        } else {
            self.floors.others.get(&floor)
        }
    }

    /// Every floor's memory with the floor graph, to save (floors never visited
    /// have an empty memory).
    pub fn floor_memories(&self) -> Result<FloorMemories, PolicyError> {
        let n = self.floors.graph.floors();
        let mut floors = Vec::with_capacity(n);
        for f in 0..n {
            floors.push(if f == self.floors.floor {
                self.memory.clone()
            } else if let Some(m) = self.floors.others.get(&f) {
                m.clone()
            } else {
                Memory::new(self.initial_spec, self.config.memory.clone())?
            });
        }
        Ok(FloorMemories::new(floors, self.floors.graph.clone())?)
    }

    /// The building as the stages read it ([`Building`]).
    pub(super) fn building(&self) -> Building<'_> {
        Building {
            view: self.view(),
            floors: &self.floors,
            search: &self.sub.search,
        }
    }

    /// Whether the navigator knows of no links (one floor).
    pub(super) fn floors_is_single(&self) -> bool {
        self.floors.links.is_empty()
    }

    /// Marks the robot's floor searched out for this subtask.
    pub(super) fn floor_searched(&mut self) {
        self.sub.search.mark_done(self.floors.floor);
    }
}

/// The building as a stage reads it: the floors and their links, the links given up
/// in this subtask, and the view of the robot's floor. Routes to other floors are
/// measured here.
#[derive(Debug, Clone, Copy)]
pub(super) struct Building<'a> {
    pub(super) view: View<'a>,
    pub(super) floors: &'a Floors,
    pub(super) search: &'a FloorSearch,
}

impl Building<'_> {
    /// The way to `floor`: the first link of the shortest route there.
    pub(super) fn leave_for(&self, floor: usize) -> Option<Leaving> {
        let (_, link) = self.route_to_floor(floor)?;
        Some(Leaving::toward(floor, link))
    }

    /// The way to a place on another floor: the first link of the shortest route to
    /// it (which need not be the link nearest its floor's other places).
    pub(super) fn leave_toward(&self, to: FloorPoint) -> Option<Leaving> {
        if to.floor == self.view.floor {
            return None;
        }
        let (_, link) = self.route_via(&[to])?;
        Some(Leaving::toward(to.floor, link))
    }

    /// The length of the shortest way from the robot to any end of a link on `floor`,
    /// and the first link it takes.
    pub(super) fn route_to_floor(&self, floor: usize) -> Option<(f64, usize)> {
        if floor == self.view.floor {
            return None;
        }
        let ends: Vec<FloorPoint> = self
            .floors
            .links
            .iter()
            .filter_map(|l| l.link.end_on(floor))
            .collect();
        self.route_via(&ends)
    }

    /// The length of the shortest way from the robot to the nearest of `places` (on
    /// other floors), and the first link it takes. On the robot's floor legs are
    /// geodesics on the planning mask; on others, geodesics on their memory's
    /// navigable mask where it knows both places, straight lines where it does not (a
    /// floor not yet seen is taken to be open).
    pub(super) fn route_via(&self, places: &[FloorPoint]) -> Option<(f64, usize)> {
        let here_floor = self.view.floor;
        let spec = *self.view.nav.spec();
        let from = self
            .view
            .start_cell()
            .or_else(|| spec.cell_of(self.view.pose.position()))?;
        let field = distance_field_m(self.view.nav, from);
        let (graph, index) = self.usable_floor_graph()?;
        let start = FloorPoint::new(here_floor, self.view.pose.position());
        let mut fields: Vec<(usize, usize, Vec<f32>)> = Vec::new();
        // A leg is measured on the map where the map knows a way; where it does not (a
        // place not seen yet, or cut off by this subtask's bumps), it is taken to be as
        // long as the straight line: a route is never refused for what memory lacks,
        // and a link that cannot be reached is given up when the robot tries it.
        let mut within = |f: usize, p: Point2<f64>, q: Point2<f64>| -> Option<f64> {
            let straight = (p - q).norm();
            let measured = if f == here_floor {
                let robot = self.view.pose.position();
                if p == robot || q == robot {
                    // The robot's own place is where the field starts.
                    let other = if p == robot { q } else { p };
                    near_on_field(&field, &spec, other)
                } else if knows(self.view.memory, p) && knows(self.view.memory, q) {
                    geodesic_on(self.view.nav, p, q, &mut fields, f)
                } else {
                    None
                }
            } else {
                match self.floors.others.get(&f) {
                    Some(m) if knows(m, p) && knows(m, q) => {
                        geodesic_on(m.free_mask(), p, q, &mut fields, f)
                    }
                    _ => None,
                }
            };
            Some(measured.map_or(straight, |d| d.max(straight)))
        };
        let reached = graph.floors_from(here_floor);
        places
            .iter()
            .filter(|p| p.floor != here_floor && reached.contains(&p.floor))
            .filter_map(|&end| {
                let r = graph.route(start, end, &mut within)?;
                let (first, _) = *r.links.first()?;
                Some((r.distance_m, index[first]))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// The floor graph without the links given up in this subtask, and the index of
    /// each of its links among the navigator's.
    pub(super) fn usable_floor_graph(&self) -> Option<(FloorGraph, Vec<usize>)> {
        let given_up = &self.search.links_given_up;
        let index: Vec<usize> = (0..self.floors.links.len())
            .filter(|i| !given_up.contains(i))
            .collect();
        let graph = FloorGraph::new(
            self.floors.graph.floors(),
            index.iter().map(|&i| self.floors.links[i].link).collect(),
        )
        .ok()?;
        Some((graph, index))
    }
}

// How far from a link's end the robot's field is looked up when the end's own cell is
// not reached: as far as `go_to` looks for a cell near its goal.
const NEAR_END_M: f64 = 0.5;

/// The path length to `p` on `field` (from the robot's cell over `spec`): at `p`'s
/// cell, or at the best cell within [`NEAR_END_M`] of it plus the rest in a straight
/// line; `None` if no such cell is reached.
fn near_on_field(field: &[f32], spec: &ssmg_map::GridSpec, p: Point2<f64>) -> Option<f64> {
    spec.cells_in_disc(p, NEAR_END_M)
        .filter_map(|c| {
            let d = field[spec.index(c)?];
            d.is_finite()
                .then(|| f64::from(d) + (spec.cell_center(c) - p).norm())
        })
        .min_by(f64::total_cmp)
}

/// Whether a memory has seen the cell at `p`.
fn knows(m: &Memory, p: Point2<f64>) -> bool {
    let occ = m.occupancy();
    occ.spec().cell_of(p).is_some_and(|c| {
        occ.state(c)
            .is_some_and(|s| s != ssmg_map::CellState::Unknown)
    })
}

/// The geodesic from `p` to `q` on `nav`, with fields from each start kept per floor.
fn geodesic_on(
    nav: &ssmg_map::Grid<bool>,
    p: Point2<f64>,
    q: Point2<f64>,
    fields: &mut Vec<(usize, usize, Vec<f32>)>,
    floor: usize,
) -> Option<f64> {
    let spec = nav.spec();
    let (cp, cq) = (spec.cell_of(p)?, spec.cell_of(q)?);
    let (ip, iq) = (spec.index(cp)?, spec.index(cq)?);
    let k = fields
        .iter()
        .position(|(f, i, _)| *f == floor && *i == ip)
        .unwrap_or_else(|| {
            fields.push((floor, ip, distance_field_m(nav, cp)));
            fields.len() - 1
        });
    let d = fields[k].2[iq];
    d.is_finite().then_some(f64::from(d))
}

#[cfg(test)]
mod tests {
    use std::collections::{BTreeMap, VecDeque};

    use nalgebra::Point2;
    use ssmg_map::{CellState, GridSpec};
    use ssmg_plan::{FloorLink, FloorPoint};

    use ssmg_graph::NodeRole;
    use ssmg_vlm::Goal;

    use super::*;
    use crate::Pose2;
    use crate::config::FloorOrder;
    use crate::navigator::{Decision, NavGoal, Stage, StageReason};
    use crate::testing::ScriptedReasoner;

    // The floor search on its own.

    #[test]
    fn a_floor_out_of_reach_is_tried_again_once_and_not_at_the_step_it_was_given_up() {
        let mut s = FloorSearch::default();
        s.out_of_reach(2, 10);
        assert!(s.is_done(2));
        assert!(
            s.due_again(10).is_empty(),
            "tried again at the step it was given up"
        );
        assert_eq!(s.due_again(11), vec![2]);
        assert!(s.due_again(50).is_empty(), "tried again twice in a subtask");
        // Out of reach again after its second try: searched, not kept for a third.
        s.reopen(2);
        s.out_of_reach(2, 60);
        assert!(s.is_done(2));
        assert!(s.due_again(100).is_empty());
    }

    #[test]
    fn a_floor_searched_out_is_not_out_of_reach() {
        let mut s = FloorSearch::default();
        s.mark_done(1);
        s.out_of_reach(1, 3);
        assert!(s.due_again(9).is_empty());
    }

    #[test]
    fn arriving_keeps_the_search_and_a_change_only_toward_a_floor_beyond() {
        let mut s = FloorSearch::default();
        s.mark_done(0);
        s.links_refused.push(4);
        s.floor_beliefs = Some(vec![1.0, 9.0]);
        s.leaving = Some(Leaving {
            asked: true,
            refused: 2,
            released: true,
            ..Leaving::toward(2, 3)
        });
        let there = s.clone().arrived(2, 40);
        assert!(there.leaving.is_none(), "arrived where it was going");
        assert_eq!(there.floor_asked_at, 40);
        assert!(there.is_done(0));
        assert_eq!(there.links_refused, vec![4]);
        assert_eq!(there.floor_beliefs, Some(vec![1.0, 9.0]));
        let on_the_way = s.arrived(1, 40);
        assert_eq!(
            on_the_way.leaving,
            Some(Leaving {
                link: None,
                ..Leaving::toward(2, 0)
            }),
            "the next link is planned from where the robot arrived"
        );
    }

    proptest::proptest! {
        #[test]
        fn a_floor_is_listed_done_once_whatever_marks_it(
            ops in proptest::collection::vec((0usize..4, 0u32..20, proptest::bool::ANY), 0..40),
        ) {
            let mut s = FloorSearch::default();
            for (floor, step, reach) in ops {
                if reach {
                    s.out_of_reach(floor, step);
                } else {
                    s.mark_done(floor);
                }
                let _ = s.due_again(step);
            }
            for f in 0..4 {
                proptest::prop_assert!(s.floors_done.iter().filter(|d| **d == f).count() <= 1);
                proptest::prop_assert!(s.unreached.iter().filter(|(d, _)| *d == f).count() <= 1);
            }
        }
    }

    /// A navigator in a corridor 0.3 m wide from x = 0.2 to 4.8 m (all else unseen),
    /// at its west end, leaving for floor 1 by a link at its east end.
    fn in_a_corridor() -> Navigator {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 100, 40).unwrap();
        let corridor = |p: Point2<f64>| {
            ((0.2..4.8).contains(&p.x) && (0.85..1.15).contains(&p.y)).then_some(CellState::Free)
        };
        let mut nav = Navigator::for_tests(spec, corridor, Pose2::new(0.6, 1.0, 0.0));
        nav.set_floor_links(vec![FloorLinkInfo {
            link: FloorLink {
                a: FloorPoint::new(0, Point2::new(4.4, 1.0)),
                b: FloorPoint::new(1, Point2::new(1.0, 1.0)),
                cost_m: 5.0,
            },
            steps: 20,
        }])
        .unwrap();
        nav.sub.search.leaving = Some(Leaving::toward(1, 0));
        nav.stage = Stage::ChangingFloor;
        nav
    }

    #[test]
    fn a_link_cut_off_by_keep_outs_after_bumps_is_tried_again_without_them() {
        let mut nav = in_a_corridor();
        nav.sub.keep_outs.hold(Point2::new(2.5, 1.0), 0);
        nav.keep_out_collisions();
        nav.reach = nav.find_reach();
        // The stage releases its keep-outs; the dispatch plans again without them.
        let decision = nav.changing_floor().decide();
        assert!(matches!(decision, Decision::Replan), "{decision:?}");
        assert_eq!(nav.sub.keep_outs.points().count(), 0);
        assert!(nav.sub.search.leaving.is_some_and(|l| l.released));
        assert!(matches!(nav.apply(decision), Decision::Reconsider));
        assert!(
            matches!(nav.changing_floor().decide(), Decision::Act(_)),
            "the way is open again"
        );
        assert!(nav.sub.search.links_given_up.is_empty());
    }

    #[test]
    fn a_floor_explored_without_a_match_hands_over_to_a_floor_not_explored_before_revisiting() {
        let explored = Decision::Switch(Stage::Revisiting, StageReason::ExploredNoMatch);
        let revisits =
            |nav: &Navigator| nav.stage == Stage::Revisiting && nav.sub.search.leaving.is_none();
        // Floor 1 never seen: explored first.
        let mut nav = in_a_corridor();
        nav.sub.search.leaving = None;
        nav.stage = Stage::Exploring;
        nav.apply(explored.clone());
        assert_eq!(nav.stage, Stage::ChangingFloor);
        assert_eq!(nav.sub.search.leaving.map(|l| l.to), Some(1));
        assert!(nav.explored.contains(&0));
        // Floor 1 explored to its end when the robot was there: revisiting here.
        let mut nav = with_floor_above();
        nav.stage = Stage::Exploring;
        nav.explored.insert(1);
        nav.apply(explored.clone());
        assert!(revisits(&nav), "{:?}", nav.stage);
        // Floor 1 seen in part (its corridor's ends unknown), not explored to its end.
        let mut nav = with_floor_above();
        nav.stage = Stage::Exploring;
        nav.apply(explored.clone());
        assert_eq!(nav.sub.search.leaving.map(|l| l.to), Some(1));
        // The floor-by-floor baseline revisits its floor first.
        let mut nav = in_a_corridor();
        nav.config.floor_order = FloorOrder::ByIndex;
        nav.sub.search.leaving = None;
        nav.stage = Stage::Exploring;
        nav.apply(explored);
        assert!(revisits(&nav), "{:?}", nav.stage);
    }

    #[test]
    fn regression_a_floor_never_seen_was_taken_for_one_explored_when_the_robot_began_elsewhere() {
        // A robot whose first observation says floor 1 puts floor 0's memory aside
        // before it has seen anything. That memory had no frontiers, so floor 0 passed
        // for explored to its end: a floor 1 explored without a match was revisited
        // until the steps ran out, and floor 0 never searched.
        let mut nav = in_a_corridor();
        nav.sub.search.leaving = None;
        nav.stage = Stage::Exploring;
        let spec = *nav.memory.occupancy().spec();
        nav.floors
            .others
            .insert(1, Memory::new(spec, nav.config.memory.clone()).unwrap());
        nav.apply(Decision::Switch(
            Stage::Revisiting,
            StageReason::ExploredNoMatch,
        ));
        assert_eq!(nav.stage, Stage::ChangingFloor);
        assert_eq!(nav.sub.search.leaving.map(|l| l.to), Some(1));
    }

    #[test]
    fn regression_the_floor_question_no_longer_sends_the_robot_to_a_floor_explored_to_its_end() {
        // Floor 1's objects keep its belief high after it was explored without a
        // match: the robot went there, found nothing to explore, and came back, again
        // and again, until its steps ran out.
        let mut nav = in_a_corridor();
        nav.stage = Stage::Exploring;
        nav.sub.search.leaving = None;
        nav.models.reasoner = Box::new(ScriptedReasoner {
            floor: Box::new(|_, floors| {
                Ok(floors
                    .iter()
                    .map(|f| ssmg_vlm::Belief {
                        value: if f.floor == 1 { 10.0 } else { 1.0 },
                        reason: String::new(),
                        object_ids: Vec::new(),
                        source: ssmg_vlm::Source::Model,
                        clamped: false,
                    })
                    .collect())
            }),
            ..ScriptedReasoner::by_category()
        });
        let goal = NavGoal::object("lamp");
        let every = nav.config.floor_question_steps.unwrap();
        nav.sub.steps = every;
        let (leaving, here, there) = nav.floor_question(&goal).expect("floor 1 is likelier");
        assert_eq!((leaving.to, here, there), (1, 1.0, 10.0));
        nav.explored.insert(1);
        nav.sub.steps = 2 * every;
        assert!(nav.floor_question(&goal).is_none());
        assert_eq!(
            nav.sub.search.floor_asked_at,
            2 * every,
            "asked, and not followed"
        );
    }

    /// Whether `decision` ends the subtask for want of a floor left to search.
    fn ends_with_no_floor_left(decision: &Decision) -> bool {
        matches!(
            decision,
            Decision::Switch(Stage::Done, StageReason::NoFloorLeft)
        )
    }

    /// The corridor with a wall across it between the robot and the link.
    fn walled() -> Navigator {
        let mut nav = in_a_corridor();
        set_wall(&mut nav, CellState::Occupied);
        nav
    }

    /// The cells of the corridor's wall made `state`, and the robot's plans made again.
    fn set_wall(nav: &mut Navigator, state: CellState) {
        let spec = *nav.memory.occupancy().spec();
        for c in spec.cells_in_disc(Point2::new(2.5, 1.0), 0.3) {
            nav.memory.occupancy_mut().set_state(c, state).unwrap();
        }
        nav.nav.clone_from(nav.memory.occupancy_mut().navigable());
        nav.reach = nav.find_reach();
    }

    #[test]
    fn a_link_behind_a_wall_is_given_up_with_no_keep_out_to_release() {
        // This floor was left before it was searched out: its search goes on.
        let mut nav = walled();
        let decision = nav.changing_floor().decide();
        assert!(
            matches!(
                decision,
                Decision::Switch(Stage::Exploring, StageReason::FloorOutOfReach { floor: 1 })
            ),
            "{decision:?}"
        );
        assert!(nav.sub.search.leaving.is_none());
        // Searched out, with no other floor: the subtask ends.
        let mut nav = walled();
        nav.sub.search.floors_done.push(0);
        let decision = nav.changing_floor().decide();
        assert!(ends_with_no_floor_left(&decision), "{decision:?}");
        assert_eq!(nav.sub.search.links_given_up, vec![0]);
        assert!(nav.sub.search.floors_done.contains(&1));
    }

    #[test]
    fn a_floor_out_of_reach_is_tried_once_more_when_the_search_here_ends() {
        // Given up at step 0 for a wall across the way, which a later look shows is
        // not there: the search here ends at step 50 and floor 1 is tried again.
        let mut nav = walled();
        let decision = nav.changing_floor().decide();
        nav.apply(decision);
        assert_eq!(nav.stage, Stage::Exploring);
        set_wall(&mut nav, CellState::Free);
        nav.sub.steps = 50;
        nav.stage = Stage::Revisiting;
        nav.apply(Decision::Switch(Stage::Done, StageReason::RevisitedAll));
        assert_eq!(nav.stage, Stage::ChangingFloor);
        assert_eq!(nav.sub.search.leaving.map(|l| l.to), Some(1));
        assert!(nav.sub.search.links_given_up.is_empty());
        assert!(!nav.sub.search.floors_done.contains(&1));
        assert!(
            matches!(nav.changing_floor().decide(), Decision::Act(_)),
            "the way is open"
        );
        // The wall still there: tried once more, given up, and the search ends; not a
        // third time.
        let mut nav = walled();
        let decision = nav.changing_floor().decide();
        nav.apply(decision);
        nav.sub.steps = 50;
        nav.stage = Stage::Revisiting;
        nav.apply(Decision::Switch(Stage::Done, StageReason::RevisitedAll));
        assert_eq!(nav.stage, Stage::ChangingFloor);
        let decision = nav.changing_floor().decide();
        assert!(ends_with_no_floor_left(&decision), "{decision:?}");
        nav.sub.steps = 80;
        assert!(nav.next_floor_again().is_none());
    }

    /// Floor 1's memory holds a lamp captioned `caption`, at 1.5 m east; the reasoner
    /// verifies a candidate whose views say "red".
    fn with_a_lamp_above(caption: &str) -> Navigator {
        let mut nav = with_floor_above();
        nav.stage = Stage::Retrieval;
        let cube: Vec<glam::Vec3> = (0..1000)
            .map(|i| {
                let d = |k: i32| (k % 10) as f32 * 0.03;
                glam::Vec3::new(1.5 + d(i), 1.0 + d(i / 10), d(i / 100))
            })
            .collect();
        let view = ssmg_map::ObjectView {
            world_from_camera: nalgebra::Isometry3::identity(),
            caption: caption.into(),
            score: 0.9,
            image_png: None,
        };
        nav.floors
            .others
            .get_mut(&1)
            .unwrap()
            .objects_mut()
            .fuse_points("lamp", &cube, view)
            .unwrap();
        nav.models.reasoner = Box::new(ScriptedReasoner {
            verify: Box::new(|_, c| {
                Ok(ssmg_vlm::Verification {
                    is_target: c.views.iter().any(|v| v.caption.contains("red")),
                    confidence: 0.9,
                    source: ssmg_vlm::Source::Model,
                })
            }),
            ..ScriptedReasoner::by_category()
        });
        nav
    }

    #[test]
    fn retrieval_judges_other_floors_candidates_from_memory_and_leaves_for_the_one_verified() {
        let goal = NavGoal {
            goal: Goal::Description {
                text: "the red lamp".into(),
            },
            category: "lamp".into(),
        };
        // Verified from its kept view: on to floor 1, its yes not kept (asked again
        // there, on the views it has then).
        let mut nav = with_a_lamp_above("a red lamp in the hall");
        let decision = nav.retrieving().decide(&goal);
        assert!(
            matches!(decision, Decision::Leave(l, StageReason::TargetOnFloor { floor: 1, .. }) if l.to == 1),
            "{decision:?}"
        );
        assert!(matches!(nav.apply(decision), Decision::Reconsider));
        assert_eq!(nav.stage, Stage::ChangingFloor);
        assert_eq!(nav.sub.search.leaving.map(|l| l.to), Some(1));
        assert_eq!(nav.sub.asked.verifications, 1);
        assert!(nav.sub.verdicts.elsewhere(1).is_none_or(BTreeMap::is_empty));
        // Judged no: kept in floor 1's record, not asked again, and the robot stays.
        let mut nav = with_a_lamp_above("a blue lamp in the hall");
        let decision = nav.retrieving().decide(&goal);
        assert!(
            matches!(decision, Decision::Switch(Stage::Exploring, _)),
            "{decision:?}"
        );
        assert_eq!(nav.sub.verdicts.elsewhere(1).map(BTreeMap::len), Some(1));
        nav.retrieving().decide(&goal);
        assert_eq!(nav.sub.asked.verifications, 1);
        // A floor searched out in this subtask, and the floor-by-floor baseline: no
        // question about it.
        let mut nav = with_a_lamp_above("a red lamp in the hall");
        nav.sub.search.floors_done.push(1);
        nav.retrieving().decide(&goal);
        assert_eq!(nav.sub.asked.verifications, 0);
        let mut nav = with_a_lamp_above("a red lamp in the hall");
        nav.config.floor_order = FloorOrder::ByIndex;
        nav.retrieving().decide(&goal);
        assert_eq!(nav.sub.asked.verifications, 0);
    }

    /// Free cells of `memory` where `free(p)` holds.
    fn open_where(memory: &mut Memory, free: impl Fn(Point2<f64>) -> bool) {
        let spec = *memory.occupancy().spec();
        for i in 0..spec.len() {
            let c = spec.cell_at(i);
            if free(spec.cell_center(c)) {
                memory
                    .occupancy_mut()
                    .set_state(c, CellState::Free)
                    .unwrap();
            }
        }
    }

    /// The corridor navigator with floor 1's memory: a corridor from x = 0.2 to 4.8 m
    /// whose west end the link reaches, closed by a wall at x = 3.5 to 3.9 m beyond
    /// which a room is seen but cut off.
    fn with_floor_above() -> Navigator {
        let mut nav = in_a_corridor();
        nav.stage = Stage::Revisiting;
        nav.sub.search.leaving = None;
        let mut above =
            Memory::new(*nav.memory.occupancy().spec(), nav.config.memory.clone()).unwrap();
        open_where(&mut above, |p| {
            (0.2..4.8).contains(&p.x) && (0.7..1.3).contains(&p.y) && !(3.5..3.9).contains(&p.x)
        });
        above.refresh();
        nav.floors.others.insert(1, above);
        nav
    }

    #[test]
    fn the_visit_order_crosses_floors_for_a_likelier_node_and_not_for_an_even_one() {
        let mut nav = with_floor_above();
        // The robot between a node behind it (2.5 m west) and the link (1.4 m east).
        nav.pose = Pose2::new(3.0, 1.0, 0.0);
        nav.reach = nav.find_reach();
        let here = [Point2::new(0.5, 1.0)];
        let above = |x: f64| Elsewhere {
            floor: 1,
            node: NodeId(3),
            at: Point2::new(x, 1.0),
            belief: 0.0,
        };
        let tau = nav.config.belief_tau;
        let order = nav
            .plan_across_floors(&here, &[above(2.5)], &[0.0, 1.0, 9.0], tau)
            .unwrap();
        assert_eq!(order, vec![1, 0], "the likely node upstairs first");
        assert!(
            nav.sub.order.points().iter().all(|p| p.x < 4.9),
            "this floor's points only"
        );
        let order = nav
            .plan_across_floors(&here, &[above(2.5)], &[0.0, 5.0, 5.0], tau)
            .unwrap();
        assert_eq!(order, vec![0, 1], "at even odds the near node first");
        // A node beyond floor 1's wall is not reached by any way: left out.
        let order = nav
            .plan_across_floors(&here, &[above(4.4)], &[0.0, 1.0, 9.0], tau)
            .unwrap();
        assert_eq!(order, vec![0]);
    }

    #[test]
    fn a_planned_visit_on_another_floor_leaves_by_the_link_toward_it() {
        let mut nav = with_floor_above();
        nav.sub.goal = Some(NavGoal::object("lamp"));
        nav.sub
            .revisit
            .set(VecDeque::from([super::super::revisit::Visit::OnFloor {
                floor: 1,
                node: NodeId(3),
                at: Point2::new(2.5, 1.0),
            }]));
        let goal = NavGoal::object("lamp");
        // The stage asks to leave; the dispatch carries it out.
        let decision = nav.revisit(&goal).unwrap();
        assert!(matches!(decision, Decision::Leave(..)), "{decision:?}");
        let decision = nav.apply(decision);
        assert!(matches!(decision, Decision::Reconsider), "{decision:?}");
        assert_eq!(nav.stage, Stage::ChangingFloor);
        assert_eq!(nav.sub.search.leaving, Some(Leaving::toward(1, 0)));
        let events = nav.take_events();
        assert!(
            events.iter().any(|e| matches!(
                e,
                crate::NavEvent::Stage {
                    reason: StageReason::PlannedOnFloor {
                        floor: 0,
                        next: 1,
                        node: NodeId(3)
                    },
                    ..
                }
            )),
            "{events:?}"
        );
    }

    #[test]
    fn other_floors_offer_their_junctions_less_those_visited_and_searched_out() {
        let mut nav = in_a_corridor();
        nav.sub.search.leaving = None;
        let mut above =
            Memory::new(*nav.memory.occupancy().spec(), nav.config.memory.clone()).unwrap();
        // A cross: one junction where its arms meet.
        open_where(&mut above, |p| {
            ((0.5..4.5).contains(&p.x) && (0.75..1.25).contains(&p.y))
                || ((2.25..2.75).contains(&p.x) && (0.1..1.9).contains(&p.y))
        });
        nav.floors.others.insert(1, above);
        let goal = NavGoal::object("lamp");
        let offered = nav.other_floor_candidates(&goal);
        assert!(!offered.is_empty());
        assert!(offered.iter().all(|c| c.floor == 1));
        let graph = nav.floors.others[&1].graph();
        let junctions = graph.nodes_of_role(NodeRole::Junction).count();
        let endpoints = graph.nodes_of_role(NodeRole::Endpoint).count();
        // Junctions, or the endpoints of a floor that has none.
        let expected = if junctions > 0 { junctions } else { endpoints };
        assert_eq!(offered.len(), expected, "{offered:?}");
        // By category: nothing of the goal's there.
        assert!(offered.iter().all(|c| (c.belief - 2.0).abs() < 1e-9));
        // A node visited is not offered again (nor is anything within a metre of it).
        nav.sub.revisit.reached(FloorPoint::new(1, offered[0].at));
        let left = nav.other_floor_candidates(&goal);
        assert!(!left.is_empty(), "the cross's other nodes remain");
        assert!(
            left.iter().all(|c| (c.at - offered[0].at).norm() >= 1.0),
            "{left:?}"
        );
        nav.sub.search.floors_done.push(1);
        assert!(nav.other_floor_candidates(&goal).is_empty());
        nav.sub.search.floors_done.clear();
        nav.config.floor_order = FloorOrder::ByIndex;
        assert!(nav.other_floor_candidates(&goal).is_empty());
    }
}
