//! Candidates on other floors: a same-category object in another floor's memory, a
//! candidate there verified from its kept views, and the junctions of the other floors
//! that a visit order across floors weighs.

use std::collections::BTreeMap;

use nalgebra::Point2;
use ssmg_graph::NodeRole;
use ssmg_map::ObjectId;
use ssmg_plan::{FloorPoint, coarsen, geodesic_matrix};
use ssmg_skeleton::NodeId;
use ssmg_vlm::Goal;

use super::{Elsewhere, Leaving, knows};
use crate::PolicyError;
use crate::config::FloorOrder;
use crate::navigator::order::PLAN_COARSENING;
use crate::navigator::retrieval::Retrieval;
use crate::navigator::retrieval::{Listed, candidates, nearby, nearby_radius_m, ranked};
use crate::navigator::{NavGoal, Navigator};

impl Retrieval<'_> {
    /// With [`FloorOrder::FloorGraph`], the floor other than this one whose memory
    /// holds an object of the goal's category not yet judged as it is now in this
    /// subtask, the nearest by the floor graph, when this floor's memory holds none.
    pub(in crate::navigator) fn floor_with_match(&mut self, goal: &NavGoal) -> Option<Leaving> {
        let (view, building) = (self.verifying.view, self.building);
        let category = goal.category.as_str();
        if view.config.floor_order != FloorOrder::FloorGraph
            || building.floors.links.is_empty()
            || candidates(view.memory.objects(), category).next().is_some()
        {
            return None;
        }
        let input = self.verifying.asking.reasoner.verdict_input();
        let within_m = nearby_radius_m(&goal.goal);
        let floors: Vec<usize> = building
            .floors
            .others
            .iter()
            .filter(|(f, m)| {
                let verdicts = &self.verifying.verdicts;
                !building.search.is_done(**f)
                    && candidates(m.objects(), category)
                        .any(|o| verdicts.awaits_on(**f, o, &nearby(m, o, within_m), input))
            })
            .map(|(&f, _)| f)
            .collect();
        floors
            .into_iter()
            .filter_map(|f| building.route_to_floor(f).map(|(d, link)| (d, f, link)))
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
    pub(in crate::navigator) fn verify_elsewhere(
        &mut self,
        goal: &NavGoal,
    ) -> Option<(Leaving, ObjectId)> {
        let (view, building) = (self.verifying.view, self.building);
        let unverified =
            matches!(goal.goal, Goal::Object { .. }) && !view.config.verify_object_goals;
        if unverified
            || view.config.floor_order != FloorOrder::FloorGraph
            || building.floors.links.is_empty()
        {
            return None;
        }
        let here = view.floor;
        let mut floors: Vec<(f64, usize)> = building
            .floors
            .others
            .keys()
            .copied()
            .filter(|f| *f != here && !building.search.is_done(*f))
            .filter_map(|f| building.route_to_floor(f).map(|(d, _)| (d, f)))
            .collect();
        floors.sort_by(|a, b| a.0.total_cmp(&b.0));
        let input = self.verifying.asking.reasoner.verdict_input();
        let within_m = nearby_radius_m(&goal.goal);
        let size = self.verifying.asking.reasoner.batch_limit().max(1);
        for (_, floor) in floors {
            let Some(memory) = building.floors.others.get(&floor) else {
                continue;
            };
            let verdicts = &self.verifying.verdicts;
            let cands: Vec<Listed> = candidates(memory.objects(), &goal.category)
                .map(|o| (o, nearby(memory, o, within_m)))
                .filter(|(o, near)| verdicts.awaits_on(floor, o, near, input))
                .collect();
            let cands = ranked(cands, input, usize::MAX);
            for batch in cands.chunks(size) {
                let target = self.verifying.targets.current();
                if !self.verifying.asking.may_ask(view.config, target) {
                    return None;
                }
                let verifying = &mut self.verifying;
                let verified = verifying.judge_batch(goal, floor, batch);
                let record = verifying.verdicts_on(floor);
                for id in &verified {
                    record.remove(id);
                }
                let at = |id: ObjectId| {
                    let objects = building.floors.others.get(&floor)?.objects();
                    Some(objects.get(id)?.centroid_xy())
                };
                if let Some(&id) = verified.first()
                    && let Some(leaving) = at(id)
                        .and_then(|at| building.leave_toward(FloorPoint::new(floor, at)))
                        .or_else(|| building.leave_for(floor))
                {
                    return Some((leaving, id));
                }
            }
        }
        None
    }
}

impl Navigator {
    /// With [`FloorOrder::FloorGraph`], the nodes of the other floors' memories that
    /// a visit order across floors weighs, with their beliefs: the junctions not
    /// visited in this subtask (the endpoints, where no junction is left) of every
    /// floor not searched out in it. Beliefs are asked as for this floor's junctions,
    /// without endpoint evidence, and kept beliefs answer for a memory that has not
    /// changed since.
    pub(in crate::navigator) fn other_floor_candidates(
        &mut self,
        goal: &NavGoal,
    ) -> Vec<Elsewhere> {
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
    pub(in crate::navigator) fn plan_across_floors(
        &mut self,
        points: &[Point2<f64>],
        elsewhere: &[Elsewhere],
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Vec<usize>, PolicyError> {
        let here = self.floors.floor;
        let spec = *self.nav.spec();
        let Some((graph, _)) = self.building().usable_floor_graph() else {
            let (view, mut split) = self.split();
            return split.planner.plan_order(
                &view,
                &mut split.asking.events,
                view.pose.position(),
                points,
                &beliefs[..=points.len()],
                tau,
            );
        };
        let start = self
            .view()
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
        let (view, mut split) = self.split();
        let order = split
            .planner
            .order_over(&view, &mut split.asking.events, &m, beliefs, tau)?;
        split.planner.order.set(
            order
                .iter()
                .filter_map(|&k| points.get(k).copied())
                .collect(),
        );
        Ok(order)
    }
}
