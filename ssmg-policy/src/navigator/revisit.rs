//! Revisiting: once exploration is done and memory holds no match, ask the reasoner
//! for endpoint beliefs, then junction beliefs with their endpoints' evidence; visit
//! junctions in planned order (greedy: best first), each followed by a spin and its
//! endpoints.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use nalgebra::Point2;
use ssmg_graph::NodeRole;
use ssmg_map::ObjectInstance;
use ssmg_skeleton::NodeId;
use ssmg_vlm::{EndpointEvidence, NodeContext, NodeKind, ObjectEntry};

use super::motion::Go;
use super::{Decision, NavGoal, Navigator, Stage, StageReason, Target};
use crate::PolicyError;

/// One item of the revisiting plan.
#[derive(Debug, Clone, Copy)]
pub(super) enum Visit {
    /// Go to a node.
    Node(NodeId),
    /// Spin in place where the robot is.
    Spin,
}

impl Navigator {
    pub(super) fn revisit(&mut self, goal: &NavGoal) -> Result<Decision, PolicyError> {
        if self.sub.queue.is_none() {
            let queue = self.plan_revisit(goal)?;
            self.sub.queue = Some(queue);
        }
        loop {
            let Some(next) = self.sub.queue.as_mut().and_then(|q| q.front().copied()) else {
                self.sub.target = None;
                return Ok(Decision::Switch(Stage::Done, StageReason::RevisitedAll));
            };
            match next {
                Visit::Spin => {
                    self.pop_visit();
                    self.sub.spun_at.push(self.pose.position());
                    self.sub.pending_turns = self.config.spin_turns.saturating_sub(1);
                    return Ok(Decision::Act(self.controller.spin_step()));
                }
                Visit::Node(n) => {
                    let Some(p) = self.memory.graph().node(n).map(|n| n.position_in_world) else {
                        self.pop_visit();
                        self.pop_spin();
                        continue;
                    };
                    self.sub.target = Some(Target::Node(n));
                    match self.go_to(p) {
                        Go::Command(c) => return Ok(Decision::Act(c)),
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
        if let Some(q) = self.sub.queue.as_mut() {
            q.pop_front();
        }
        self.sub.progress = None;
    }

    fn pop_spin(&mut self) {
        if let Some(q) = self.sub.queue.as_mut()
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
        // Endpoints first: a junction's prompt carries its endpoints' beliefs.
        let none = BTreeMap::new();
        let contexts = endpoints
            .iter()
            .map(|&e| self.node_context(e, &none))
            .collect();
        let mut beliefs = self.beliefs_of(goal, &endpoints, contexts);
        let contexts = junctions
            .iter()
            .map(|&j| self.node_context(j, &beliefs))
            .collect();
        let junction_beliefs = self.beliefs_of(goal, &junctions, contexts);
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
        let order: Vec<usize> = if self.config.variant.long_horizon() {
            let b: Vec<f64> = std::iter::once(0.0)
                .chain(candidates.iter().map(|n| beliefs[n]))
                .collect();
            self.plan_order(self.pose.position(), &points, &b, self.config.belief_tau)?
        } else {
            let mut idx: Vec<usize> = (0..candidates.len()).collect();
            idx.sort_by(|&a, &b| beliefs[&candidates[b]].total_cmp(&beliefs[&candidates[a]]));
            self.sub.order = idx.iter().map(|&i| points[i]).collect();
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
        let mut seen = BTreeSet::new();
        for n in visits {
            if seen.insert(n) {
                queue.push_back(Visit::Node(n));
                queue.push_back(Visit::Spin);
            }
        }
        Ok(queue)
    }

    fn node_context(&self, id: NodeId, known: &BTreeMap<NodeId, f64>) -> Option<NodeContext> {
        let sub = self.memory.subgraph(id).ok()?;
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
