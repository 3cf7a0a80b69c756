//! Floors: the floor the robot is on, the memories of the others, and changing floors
//! by plan. The robot searches its own floor first; when that floor is searched out
//! (or, with [`FloorOrder::FloorGraph`], when a candidate in another floor's memory
//! is verified the target, or memory holds a same-category object on another floor
//! and none on this one) it heads for the first link of the shortest way to the
//! chosen floor, takes it, and starts over with retrieval there.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::Point2;
use ssmg_graph::{FloorMemories, Memory, NodeRole};
use ssmg_map::ObjectId;
use ssmg_plan::{FloorGraph, FloorPoint, coarsen, distance_field_m, geodesic_matrix};
use ssmg_skeleton::NodeId;
use ssmg_vlm::{FloorContext, Goal, ObjectEntry};

use super::ask::answer_cost_a_question;
use super::explore::PLAN_COARSENING;
use super::motion::Go;
use super::retrieval::{Listed, candidates, nearby, nearby_radius_m, ranked};
use super::verdicts::awaits_verdict;
use super::{
    Decision, NavGoal, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason, Subtask,
};
use crate::PolicyError;
use crate::config::FloorOrder;
use crate::driver::{FloorLinkInfo, LINK_REACH_M};

/// The building as the navigator knows it.
#[derive(Debug, Clone)]
pub(super) struct Floors {
    pub(super) floor: usize,
    links: Vec<FloorLinkInfo>,
    pub(super) graph: FloorGraph,
    /// The memories of the floors the robot is not on.
    pub(super) others: BTreeMap<usize, Memory>,
    /// Floors whose memory left no frontier the robot could reach when it was last
    /// there: a fact about the memory, so it outlives the subtask.
    pub(super) explored: BTreeSet<usize>,
}

impl Default for Floors {
    fn default() -> Self {
        Self {
            floor: 0,
            links: Vec::new(),
            graph: FloorGraph::single(),
            others: BTreeMap::new(),
            explored: BTreeSet::new(),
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
    const fn toward(to: usize, link: usize) -> Self {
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
    fn reopen(&mut self, floor: usize) {
        self.floors_done.retain(|f| *f != floor);
    }

    /// No way leads to `floor` at `step`: it counts as searched, and, the first time,
    /// it is kept to be tried once more ([`Self::due_again`]).
    fn out_of_reach(&mut self, floor: usize, step: u32) {
        if !self.floors_done.contains(&floor) {
            self.floors_done.push(floor);
            if self.unreached.iter().all(|(f, _)| *f != floor) {
                self.unreached.push((floor, Some(step)));
            }
        }
    }

    /// The floors out of reach since a step before `now`, each given once in a
    /// subtask: they may be tried again.
    fn due_again(&mut self, now: u32) -> Vec<usize> {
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
    fn arrived(self, floor: usize, steps: u32) -> Self {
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

// A link the base refuses this many times in a row is given up for the subtask.
const MAX_LINK_REFUSALS: u32 = 3;

// Floor beliefs this close to the best count as a tie, broken by distance.
const BELIEF_TIE: f64 = 1.0;

// What the floor digest shows per category: a few captions, from different objects.
const CAPTIONS_PER_CATEGORY: usize = 5;

/// A floor's objects for the floor question: one entry per category (the id of its
/// first object), with captions of up to [`CAPTIONS_PER_CATEGORY`] of its objects.
fn floor_digest(memory: &Memory) -> Vec<ObjectEntry> {
    let mut by_class: BTreeMap<&str, ObjectEntry> = BTreeMap::new();
    for o in memory.objects().iter() {
        let entry = by_class.entry(o.category()).or_insert_with(|| ObjectEntry {
            id: u64::from(o.id().0),
            class: o.category().to_owned(),
            captions: Vec::new(),
        });
        if entry.captions.len() < CAPTIONS_PER_CATEGORY
            && let Some(view) = o.best_view().filter(|v| !v.caption.is_empty())
        {
            entry.captions.push(view.caption.clone());
        }
    }
    by_class.into_values().collect()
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
                Memory::new(self.initial_spec, self.config.memory)?
            });
        }
        Ok(FloorMemories::new(floors, self.floors.graph.clone())?)
    }

    /// The observation says the robot is on `floor`: the memory of the floor it left
    /// is put aside and that of `floor` taken up; the subtask goes on there from
    /// retrieval, with its goal, steps (the link's traversal added) and questions.
    pub(super) fn arrive_on(&mut self, floor: usize) -> Result<(), PolicyError> {
        let from = self.floors.floor;
        let next = match self.floors.others.remove(&floor) {
            Some(m) => m,
            None => Memory::new(self.initial_spec, self.config.memory)?,
        };
        let left = std::mem::replace(&mut self.memory, next);
        self.floors.others.insert(from, left);
        self.floors.floor = floor;
        let leaving = self.sub.search.leaving;
        let link_steps = leaving
            .and_then(|l| l.link)
            .and_then(|l| self.floors.links.get(l))
            .map_or(0, |l| l.steps);
        let old = std::mem::replace(
            &mut self.sub,
            Subtask::new(None, *self.memory.occupancy().spec()),
        );
        self.sub.goal = old.goal;
        self.sub.steps = old.steps + link_steps;
        self.sub.asked = old.asked;
        self.sub.search = old.search.arrived(floor, self.sub.steps);
        self.sub.revisit = old.revisit.arrived();
        // Verdicts stay with their floor: back there, nothing unchanged is asked again.
        self.sub.verdicts = old.verdicts.moved(from, floor);
        self.nav = self.memory.occupancy().navigable_mask();
        self.reach = None;
        let stage = if self.sub.search.leaving.is_some() {
            Stage::ChangingFloor
        } else {
            Stage::Retrieval
        };
        self.transition(stage, StageReason::FloorChanged { from, to: floor });
        Ok(())
    }

    /// Whether the navigator knows of no links (one floor).
    pub(super) fn floors_is_single(&self) -> bool {
        self.floors.links.is_empty()
    }

    /// Marks the robot's floor searched out for this subtask.
    pub(super) fn floor_searched(&mut self) {
        self.sub.search.mark_done(self.floors.floor);
    }

    /// The floor to search next, other than this one and those searched out, and the
    /// way there.
    pub(super) fn next_floor(&self) -> Option<Leaving> {
        if self.floors.links.is_empty() {
            return None;
        }
        let here = self.floors.floor;
        let left: Vec<usize> = (0..self.floors.graph.floors())
            .filter(|f| *f != here && !self.sub.search.is_done(*f))
            .collect();
        match self.config.floor_order {
            FloorOrder::ByIndex => left.into_iter().find_map(|f| self.leave_for(f)),
            FloorOrder::FloorGraph => self.likeliest_of(left),
        }
    }

    /// Of `floors`, the likeliest by the last floor answer that a link leads to; among
    /// floors within [`BELIEF_TIE`] of it (all of them, without an answer), the
    /// nearest. The way there.
    fn likeliest_of(&self, floors: Vec<usize>) -> Option<Leaving> {
        let routes: Vec<(usize, f64, usize)> = floors
            .into_iter()
            .filter_map(|f| self.route_to_floor(f).map(|(d, link)| (f, d, link)))
            .collect();
        let belief = |f: usize| {
            self.sub
                .search
                .floor_beliefs
                .as_ref()
                .and_then(|b| b.get(f).copied())
                .unwrap_or(0.0)
        };
        let best = routes
            .iter()
            .map(|r| belief(r.0))
            .fold(f64::NEG_INFINITY, f64::max);
        routes
            .iter()
            .filter(|r| belief(r.0) >= best - BELIEF_TIE)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|&(to, _, link)| Leaving::toward(to, link))
    }

    /// This floor has no frontier left to reach: it is marked explored, and, with
    /// [`FloorOrder::FloorGraph`], the floor to explore before revisiting any (one not
    /// searched out in this subtask whose memory has seen nothing or has frontiers,
    /// and was not explored to its end), chosen as [`Self::next_floor`] chooses.
    pub(super) fn unexplored_floor(&mut self) -> Option<Leaving> {
        let here = self.floors.floor;
        self.floors.explored.insert(here);
        if self.config.floor_order != FloorOrder::FloorGraph || self.floors.links.is_empty() {
            return None;
        }
        let min_cells = self.config.frontier_min_cells;
        let left: Vec<usize> = (0..self.floors.graph.floors())
            .filter(|f| {
                *f != here
                    && !self.sub.search.is_done(*f)
                    && !self.floors.explored.contains(f)
                    && self.floors.others.get(f).is_none_or(|m| {
                        // A memory that has seen nothing has no frontier either: the
                        // one put aside when the first observation names another
                        // floor than the navigator was built for.
                        m.occupancy().observed_rect().is_none()
                            || !ssmg_map::frontiers(m.occupancy(), min_cells).is_empty()
                    })
            })
            .collect();
        self.likeliest_of(left)
    }

    /// The floor question, when it is due: the reasoner's belief that the target is
    /// on each floor, from each floor's digest. When another floor neither searched
    /// out nor explored to its end is likelier than this one by
    /// [`crate::NavigatorConfig::floor_leave_margin`] and a link leads there, the way
    /// there and the two beliefs. An explored floor is left to the visit order across
    /// floors (and its pending candidates to [`Self::floor_with_match`]): sent there
    /// by its belief, the robot would find nothing to explore and leave again.
    pub(super) fn floor_question(&mut self, goal: &NavGoal) -> Option<(Leaving, f64, f64)> {
        let every = self.config.floor_question_steps?;
        if self.floors.links.is_empty()
            || self.config.floor_order != FloorOrder::FloorGraph
            || self.sub.steps < self.sub.search.floor_asked_at.saturating_add(every)
        {
            return None;
        }
        self.sub.search.floor_asked_at = self.sub.steps;
        if !self.may_ask() {
            return None;
        }
        let contexts = self.floor_contexts();
        let answer = self.models.reasoner.floor_beliefs(&goal.goal, &contexts);
        let cost = answer_cost_a_question(&answer, |b| b.source);
        self.sub.asked.beliefs += u32::from(cost);
        let beliefs: Vec<f64> = match answer {
            Ok(b) if b.len() == contexts.len() => b.iter().map(|b| b.value).collect(),
            Ok(_) | Err(_) => return None,
        };
        let here = self.floors.floor;
        let own = beliefs.get(here).copied()?;
        self.sub.search.floor_beliefs = Some(beliefs.clone());
        let (to, there) = beliefs
            .iter()
            .enumerate()
            .filter(|(f, _)| {
                *f != here && !self.sub.search.is_done(*f) && !self.floors.explored.contains(f)
            })
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(f, b)| (f, *b))?;
        if there - own < self.config.floor_leave_margin {
            return None;
        }
        let leaving = self.leave_for(to)?;
        Some((leaving, own, there))
    }

    /// What the floor question shows of every floor: objects seen (one entry per
    /// category, with a few of its captions), area seen, frontiers left, whether it
    /// is searched out.
    fn floor_contexts(&self) -> Vec<FloorContext> {
        (0..self.floors.graph.floors())
            .map(|f| {
                let memory = self.floor_memory(f);
                let explored_m2 = memory.map_or(0, |m| {
                    let occ = m.occupancy();
                    let cells = occ.observed_data().iter().filter(|&&o| o).count();
                    (cells as f64 * occ.spec().resolution_m().powi(2)).round() as u32
                });
                let searched = self.sub.search.is_done(f);
                let frontiers = match memory {
                    _ if searched => 0,
                    Some(_) if f == self.floors.floor => self.frontier_points().len(),
                    Some(m) => {
                        ssmg_map::frontiers(m.occupancy(), self.config.frontier_min_cells).len()
                    }
                    None => 0,
                };
                FloorContext {
                    floor: f as u64,
                    here: f == self.floors.floor,
                    explored_m2,
                    frontiers: u32::try_from(frontiers).unwrap_or(u32::MAX),
                    searched,
                    objects: memory.map_or_else(Vec::new, floor_digest),
                }
            })
            .collect()
    }

    /// With [`FloorOrder::FloorGraph`], the floor other than this one whose memory
    /// holds an object of the goal's category not yet judged as it is now in this
    /// subtask, the nearest by the floor graph, when this floor's memory holds none.
    pub(super) fn floor_with_match(&mut self, goal: &NavGoal) -> Option<Leaving> {
        let category = goal.category.as_str();
        if self.config.floor_order != FloorOrder::FloorGraph
            || self.floors.links.is_empty()
            || candidates(self.memory.objects(), category).next().is_some()
        {
            return None;
        }
        let input = self.models.reasoner.verdict_input();
        let within_m = nearby_radius_m(&goal.goal);
        let floors: Vec<usize> = self
            .floors
            .others
            .iter()
            .filter(|(f, m)| {
                let judged = self.sub.verdicts.elsewhere(**f);
                !self.sub.search.is_done(**f)
                    && candidates(m.objects(), category).any(|o| {
                        judged.is_none_or(|j| awaits_verdict(j, o, &nearby(m, o, within_m), input))
                    })
            })
            .map(|(&f, _)| f)
            .collect();
        floors
            .into_iter()
            .filter_map(|f| self.route_to_floor(f).map(|(d, link)| (d, f, link)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, f, link)| Leaving::toward(f, link))
    }

    /// With [`FloorOrder::FloorGraph`], retrieval on every floor: the candidates kept
    /// in other floors' memories (floors not searched out in this subtask that a
    /// link reaches, nearest first) that await a verdict are judged from their kept
    /// views, best view first, in batches of the reasoner's size. The way to the
    /// first verified the target (through the link cheapest for it) and its id in
    /// that floor's memory. Its verdict is not kept: that floor's retrieval judges it
    /// again on arrival, on the views it has then. Verdicts of no go to that floor's
    /// record, so nothing unchanged is asked twice in a subtask. Category goals that
    /// are not verified, a spent budget, and buildings of one floor judge nothing
    /// here ([`Self::floor_with_match`] goes on the detector's word).
    pub(super) fn verify_elsewhere(&mut self, goal: &NavGoal) -> Option<(Leaving, ObjectId)> {
        let unverified =
            matches!(goal.goal, Goal::Object { .. }) && !self.config.verify_object_goals;
        if unverified
            || self.config.floor_order != FloorOrder::FloorGraph
            || self.floors.links.is_empty()
        {
            return None;
        }
        let here = self.floors.floor;
        let mut floors: Vec<(f64, usize)> = self
            .floors
            .others
            .keys()
            .copied()
            .filter(|f| *f != here && !self.sub.search.is_done(*f))
            .filter_map(|f| self.route_to_floor(f).map(|(d, _)| (d, f)))
            .collect();
        floors.sort_by(|a, b| a.0.total_cmp(&b.0));
        let input = self.models.reasoner.verdict_input();
        let within_m = nearby_radius_m(&goal.goal);
        let size = self.models.reasoner.batch_limit().max(1);
        for (_, floor) in floors {
            let Some(memory) = self.floors.others.get(&floor) else {
                continue;
            };
            let judged = self.sub.verdicts.elsewhere(floor);
            let cands: Vec<Listed> = candidates(memory.objects(), &goal.category)
                .map(|o| (o, nearby(memory, o, within_m)))
                .filter(|(o, near)| judged.is_none_or(|j| awaits_verdict(j, o, near, input)))
                .collect();
            let cands = ranked(cands, input, usize::MAX);
            for batch in cands.chunks(size) {
                if !self.may_ask() {
                    return None;
                }
                let verified = self.judge_batch(goal, floor, batch);
                let record = self.verdicts_on(floor);
                for id in &verified {
                    record.remove(id);
                }
                let at = |id: ObjectId| {
                    let objects = self.floors.others.get(&floor)?.objects();
                    Some(objects.get(id)?.centroid_xy())
                };
                if let Some(&id) = verified.first()
                    && let Some(leaving) = at(id)
                        .and_then(|at| self.leave_toward(FloorPoint::new(floor, at)))
                        .or_else(|| self.leave_for(floor))
                {
                    return Some((leaving, id));
                }
            }
        }
        None
    }

    /// The way to `floor`: the first link of the shortest route there.
    fn leave_for(&self, floor: usize) -> Option<Leaving> {
        let (_, link) = self.route_to_floor(floor)?;
        Some(Leaving::toward(floor, link))
    }

    /// The way to a place on another floor: the first link of the shortest route to
    /// it (which need not be the link nearest its floor's other places).
    pub(super) fn leave_toward(&self, to: FloorPoint) -> Option<Leaving> {
        if to.floor == self.floors.floor {
            return None;
        }
        let (_, link) = self.route_via(&[to])?;
        Some(Leaving::toward(to.floor, link))
    }

    /// Starts a floor change: the way is set, the target dropped.
    pub(super) fn leave_floor(&mut self, leaving: Leaving, reason: StageReason) -> Decision {
        self.sub.search.leaving = Some(leaving);
        self.sub.target = None;
        self.transition(Stage::ChangingFloor, reason);
        Decision::Reconsider
    }

    /// The length of the shortest way from the robot to any end of a link on `floor`,
    /// and the first link it takes.
    fn route_to_floor(&self, floor: usize) -> Option<(f64, usize)> {
        if floor == self.floors.floor {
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
    fn route_via(&self, places: &[FloorPoint]) -> Option<(f64, usize)> {
        let here_floor = self.floors.floor;
        let spec = *self.nav.spec();
        let from = self
            .start_cell()
            .or_else(|| spec.cell_of(self.pose.position()))?;
        let field = distance_field_m(&self.nav, from);
        let (graph, index) = self.usable_floor_graph()?;
        let start = FloorPoint::new(here_floor, self.pose.position());
        let mut fields: Vec<(usize, usize, Vec<f32>)> = Vec::new();
        // A leg is measured on the map where the map knows a way; where it does not (a
        // place not seen yet, or cut off by this subtask's bumps), it is taken to be as
        // long as the straight line: a route is never refused for what memory lacks,
        // and a link that cannot be reached is given up when the robot tries it.
        let mut within = |f: usize, p: Point2<f64>, q: Point2<f64>| -> Option<f64> {
            let straight = (p - q).norm();
            let measured = if f == here_floor {
                let robot = self.pose.position();
                if p == robot || q == robot {
                    // The robot's own place is where the field starts.
                    let other = if p == robot { q } else { p };
                    near_on_field(&field, &spec, other)
                } else if knows(&self.memory, p) && knows(&self.memory, q) {
                    geodesic_on(&self.nav, p, q, &mut fields, f)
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
    fn usable_floor_graph(&self) -> Option<(FloorGraph, Vec<usize>)> {
        let given_up = &self.sub.search.links_given_up;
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

    /// With [`FloorOrder::FloorGraph`], the nodes of the other floors' memories that
    /// a visit order across floors weighs, with their beliefs: the junctions not
    /// visited in this subtask (the endpoints, where no junction is left) of every
    /// floor not searched out in it. Beliefs are asked as for this floor's junctions,
    /// without endpoint evidence, and kept beliefs answer for a memory that has not
    /// changed since.
    pub(super) fn other_floor_candidates(&mut self, goal: &NavGoal) -> Vec<Elsewhere> {
        if self.config.floor_order != FloorOrder::FloorGraph || self.floors.links.is_empty() {
            return Vec::new();
        }
        let floors: Vec<usize> = self
            .floors
            .others
            .keys()
            .copied()
            .filter(|f| !self.sub.search.is_done(*f))
            .collect();
        let none = BTreeMap::new();
        let mut out = Vec::new();
        for f in floors {
            let Some(memory) = self.floors.others.get_mut(&f) else {
                continue;
            };
            memory.refresh();
            let Some(memory) = self.floors.others.get(&f) else {
                continue;
            };
            let graph = memory.graph();
            let of_role = |role| {
                graph
                    .nodes_of_role(role)
                    .filter(|n| !self.was_visited(f, n.position_in_world))
                    .map(|n| (n.id, n.position_in_world))
                    .collect::<Vec<_>>()
            };
            let mut nodes = of_role(NodeRole::Junction);
            if nodes.is_empty() {
                nodes = of_role(NodeRole::Endpoint);
            }
            let contexts = nodes
                .iter()
                .map(|&(id, _)| self.node_context_in(memory, id, &none))
                .collect();
            let ids: Vec<NodeId> = nodes.iter().map(|n| n.0).collect();
            let beliefs = self.beliefs_of(goal, f, &ids, contexts);
            out.extend(nodes.into_iter().map(|(node, at)| Elsewhere {
                floor: f,
                node,
                at,
                belief: beliefs.get(&node).copied().unwrap_or(0.0),
            }));
        }
        out
    }

    /// The planner's order over this floor's `points` and the nodes `elsewhere`, from
    /// the robot, as indices into `points` followed by `elsewhere`; `beliefs` has the
    /// start's (0) first, then one per point, then one per node elsewhere. Distances
    /// between floors go through links (legs to and from their ends plus their
    /// costs); on each floor they are geodesics on a coarse copy of its mask (the
    /// planning mask here, the free mask of another floor's memory), straight lines
    /// to a link's end that floor's memory has not seen.
    pub(super) fn plan_across_floors(
        &mut self,
        points: &[Point2<f64>],
        elsewhere: &[Elsewhere],
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Vec<usize>, PolicyError> {
        let here = self.floors.floor;
        let spec = *self.nav.spec();
        let Some((graph, _)) = self.usable_floor_graph() else {
            return self.plan_order(self.pose.position(), points, &beliefs[..=points.len()], tau);
        };
        let start = self
            .start_cell()
            .map_or(self.pose.position(), |c| spec.cell_center(c));
        let all: Vec<FloorPoint> = std::iter::once(start)
            .chain(points.iter().copied())
            .map(|p| FloorPoint::new(here, p))
            .chain(elsewhere.iter().map(|e| FloorPoint::new(e.floor, e.at)))
            .collect();
        let m = graph.distance_matrix(&all, |f, places| {
            let memory = if f == here {
                Some(&self.memory)
            } else {
                self.floors.others.get(&f)
            };
            let Some(memory) = memory else {
                return Vec::new();
            };
            let mask = if f == here {
                &self.nav
            } else {
                memory.free_mask()
            };
            let d = geodesic_matrix(&coarsen(mask, PLAN_COARSENING), places);
            let seen: Vec<bool> = places.iter().map(|p| knows(memory, *p)).collect();
            (0..places.len())
                .map(|i| {
                    (0..places.len())
                        .map(|j| {
                            d.get(i, j).or_else(|| {
                                (!seen[i] || !seen[j]).then(|| (places[i] - places[j]).norm())
                            })
                        })
                        .collect()
                })
                .collect()
        });
        let order = self.order_over(&m, beliefs, tau)?;
        self.sub.order = order
            .iter()
            .filter_map(|&k| points.get(k).copied())
            .collect();
        Ok(order)
    }

    /// The changing-floors stage: to the link's end on this floor, then take it.
    pub(super) fn change_floor(&mut self) -> Decision {
        let Some(mut leaving) = self.sub.search.leaving else {
            return Decision::Switch(Stage::Done, StageReason::NoFloorLeft);
        };
        if leaving.asked {
            // Still here: the base did not take the link.
            leaving.asked = false;
            leaving.refused += 1;
            if leaving.refused >= MAX_LINK_REFUSALS {
                return self.give_up_link(
                    leaving,
                    RecoveryDetail::LinkRefused {
                        times: leaving.refused,
                    },
                );
            }
        }
        if leaving.link.is_none() {
            match self.leave_for(leaving.to) {
                Some(planned) => leaving = planned,
                None => return self.no_way_to(leaving.to),
            }
        }
        let Some(link) = leaving.link else {
            return self.no_way_to(leaving.to);
        };
        let Some(end) = self
            .floors
            .links
            .get(link)
            .and_then(|l| l.link.end_on(self.floors.floor))
        else {
            return self.give_up_link(leaving, RecoveryDetail::LinkNotOnFloor);
        };
        let at = end.point_in_floor;
        let decision = if (at - self.pose.position()).norm() <= LINK_REACH_M {
            leaving.asked = true;
            Decision::TakeLink(link)
        } else {
            match self.go_to(at) {
                Go::Command(c) => Decision::Act(c),
                // As close as the map lets it plan, not yet close enough: the last
                // stretch straight at the end.
                Go::Reached => Decision::Act(self.controller.command(&self.pose, at)),
                Go::Failed(kind, why) => {
                    // The end is beyond what the map has seen: explore toward it.
                    if let Some(command) = self.toward_unseen(at) {
                        Decision::Act(command)
                    } else if !leaving.released && self.release_keep_outs() {
                        // Cells kept out after bumps may be what cuts the way: without
                        // them, once per link, before the link is given up.
                        leaving.released = true;
                        self.sub.search.leaving = Some(leaving);
                        return Decision::Reconsider;
                    } else {
                        self.recovery(kind, None, why);
                        return self.give_up_link(leaving, RecoveryDetail::LinkUnreachable);
                    }
                }
            }
        };
        self.sub.search.leaving = Some(leaving);
        decision
    }

    /// Toward a link end `at` that the map cannot plan to yet: the frontier from
    /// which the way on is shortest (the path to the frontier, then a straight line),
    /// when the end lies in space this floor's memory has not seen. `None` when the
    /// end is seen (the map knows it cannot be reached) or no frontier is reachable.
    fn toward_unseen(&mut self, at: Point2<f64>) -> Option<crate::Command> {
        if knows(&self.memory, at) {
            return None;
        }
        let spec = *self.nav.spec();
        let field = distance_field_m(&self.nav, self.start_cell()?);
        let best = self
            .frontier_points()
            .into_iter()
            .filter_map(|f| {
                let d = field[spec.index(spec.cell_of(f)?)?];
                d.is_finite().then(|| (f64::from(d) + (at - f).norm(), f))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))?
            .1;
        match self.go_to(best) {
            Go::Command(c) => Some(c),
            Go::Reached => Some(self.controller.command(&self.pose, at)),
            Go::Failed(..) => None,
        }
    }

    /// Forgets this subtask's keep-outs after bumps and plans again without them;
    /// whether there were any.
    fn release_keep_outs(&mut self) -> bool {
        if self.sub.collisions.is_empty() {
            return false;
        }
        self.sub.collisions.clear();
        self.replan_from_memory();
        true
    }

    fn give_up_link(&mut self, leaving: Leaving, why: RecoveryDetail) -> Decision {
        // A base that would not take a link will not take it later either.
        let refused = matches!(why, RecoveryDetail::LinkRefused { .. });
        self.recovery(RecoveryKind::Unreachable, None, why);
        if let Some(link) = leaving.link {
            self.sub.search.links_given_up.push(link);
            if refused {
                self.sub.search.links_refused.push(link);
            }
        }
        match self.leave_for(leaving.to) {
            Some(other) => {
                self.sub.search.leaving = Some(other);
                Decision::Reconsider
            }
            None => self.no_way_to(leaving.to),
        }
    }

    /// No link left toward `floor`: it counts as searched. The search of this floor
    /// goes on if it was left before it was searched out (for a likelier floor, a
    /// match there, or the visit order); else another floor is chosen, if any is
    /// left.
    fn no_way_to(&mut self, floor: usize) -> Decision {
        self.sub.search.out_of_reach(floor, self.sub.steps);
        if !self.sub.search.is_done(self.floors.floor) {
            self.sub.search.leaving = None;
            // The visit order is made again without the floor out of reach.
            self.sub.revisit.drop_plan();
            return Decision::Switch(self.sub.resume, StageReason::FloorOutOfReach { floor });
        }
        self.sub.search.leaving = self.next_floor().or_else(|| self.next_floor_again());
        if self.sub.search.leaving.is_some() {
            Decision::Reconsider
        } else {
            Decision::Switch(Stage::Done, StageReason::NoFloorLeft)
        }
    }

    /// With no floor left to search: the floors given up for want of a way there at
    /// an earlier step are searchable again, their links too (the map has grown
    /// since, and keep-outs after bumps may have lapsed), and the next of them, as
    /// [`Self::next_floor`] chooses. Each is tried again once in a subtask, and not
    /// at the step it was given up, so a way that is still missing ends the search.
    /// Links the base refused stay given up.
    pub(super) fn next_floor_again(&mut self) -> Option<Leaving> {
        let again = self.sub.search.due_again(self.sub.steps);
        if again.is_empty() {
            return None;
        }
        for floor in again {
            self.sub.search.reopen(floor);
            let (links, refused) = (&self.floors.links, &self.sub.search.links_refused);
            self.sub.search.links_given_up.retain(|&l| {
                refused.contains(&l) || links.get(l).is_none_or(|l| l.link.end_on(floor).is_none())
            });
            // Only refused links lead there: it stays given up.
            if self.route_to_floor(floor).is_none() {
                self.sub.search.mark_done(floor);
            }
        }
        self.next_floor()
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

    use super::*;
    use crate::Pose2;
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
        nav.sub
            .collisions
            .push(super::super::perception::Collision {
                point_in_world: Point2::new(2.5, 1.0),
                until_step: 100,
            });
        nav.keep_out_collisions();
        nav.reach = nav.find_reach();
        let decision = nav.change_floor();
        assert!(matches!(decision, Decision::Reconsider), "{decision:?}");
        assert!(nav.sub.collisions.is_empty());
        assert!(nav.sub.search.leaving.is_some_and(|l| l.released));
        assert!(
            matches!(nav.change_floor(), Decision::Act(_)),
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
        assert!(nav.floors.explored.contains(&0));
        // Floor 1 explored to its end when the robot was there: revisiting here.
        let mut nav = with_floor_above();
        nav.stage = Stage::Exploring;
        nav.floors.explored.insert(1);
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
            .insert(1, Memory::new(spec, nav.config.memory).unwrap());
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
        nav.floors.explored.insert(1);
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
        let decision = nav.change_floor();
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
        let decision = nav.change_floor();
        assert!(ends_with_no_floor_left(&decision), "{decision:?}");
        assert_eq!(nav.sub.search.links_given_up, vec![0]);
        assert!(nav.sub.search.floors_done.contains(&1));
    }

    #[test]
    fn a_floor_out_of_reach_is_tried_once_more_when_the_search_here_ends() {
        // Given up at step 0 for a wall across the way, which a later look shows is
        // not there: the search here ends at step 50 and floor 1 is tried again.
        let mut nav = walled();
        let decision = nav.change_floor();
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
            matches!(nav.change_floor(), Decision::Act(_)),
            "the way is open"
        );
        // The wall still there: tried once more, given up, and the search ends; not a
        // third time.
        let mut nav = walled();
        let decision = nav.change_floor();
        nav.apply(decision);
        nav.sub.steps = 50;
        nav.stage = Stage::Revisiting;
        nav.apply(Decision::Switch(Stage::Done, StageReason::RevisitedAll));
        assert_eq!(nav.stage, Stage::ChangingFloor);
        let decision = nav.change_floor();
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
        let decision = nav.retrieval(&goal);
        assert!(matches!(decision, Decision::Reconsider), "{decision:?}");
        assert_eq!(nav.stage, Stage::ChangingFloor);
        assert_eq!(nav.sub.search.leaving.map(|l| l.to), Some(1));
        assert_eq!(nav.sub.asked.verifications, 1);
        assert!(nav.sub.verdicts.elsewhere(1).is_none_or(BTreeMap::is_empty));
        // Judged no: kept in floor 1's record, not asked again, and the robot stays.
        let mut nav = with_a_lamp_above("a blue lamp in the hall");
        let decision = nav.retrieval(&goal);
        assert!(
            matches!(decision, Decision::Switch(Stage::Exploring, _)),
            "{decision:?}"
        );
        assert_eq!(nav.sub.verdicts.elsewhere(1).map(BTreeMap::len), Some(1));
        nav.retrieval(&goal);
        assert_eq!(nav.sub.asked.verifications, 1);
        // A floor searched out in this subtask, and the floor-by-floor baseline: no
        // question about it.
        let mut nav = with_a_lamp_above("a red lamp in the hall");
        nav.sub.search.floors_done.push(1);
        nav.retrieval(&goal);
        assert_eq!(nav.sub.asked.verifications, 0);
        let mut nav = with_a_lamp_above("a red lamp in the hall");
        nav.config.floor_order = FloorOrder::ByIndex;
        nav.retrieval(&goal);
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
        let mut above = Memory::new(*nav.memory.occupancy().spec(), nav.config.memory).unwrap();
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
            nav.sub.order.iter().all(|p| p.x < 4.9),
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
        let decision = nav.revisit(&goal).unwrap();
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
        let mut above = Memory::new(*nav.memory.occupancy().spec(), nav.config.memory).unwrap();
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
