//! Changing floor: heading for a link's end, taking it, giving a link up after
//! refusals, and taking up the memory of the floor arrived on.

use nalgebra::Point2;
use ssmg_graph::Memory;
use ssmg_plan::distance_field_m;

use super::{Leaving, knows};
use crate::PolicyError;
use crate::driver::LINK_REACH_M;
use crate::navigator::motion::Go;
use crate::navigator::{
    Decision, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason, Subtask,
};

// A link the base refuses this many times in a row is given up for the subtask.
const MAX_LINK_REFUSALS: u32 = 3;

impl Navigator {
    /// The observation says the robot is on `floor`: the memory of the floor it left
    /// is put aside and that of `floor` taken up; the subtask goes on there from
    /// retrieval, with its goal, steps (the link's traversal added) and questions.
    pub(in crate::navigator) fn arrive_on(&mut self, floor: usize) -> Result<(), PolicyError> {
        let from = self.floors.floor;
        let next = match self.floors.others.remove(&floor) {
            Some(m) => m,
            None => Memory::new(self.initial_spec, self.config.memory.clone())?,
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

    /// Starts a floor change: the way is set, the target dropped.
    pub(in crate::navigator) fn leave_floor(
        &mut self,
        leaving: Leaving,
        reason: StageReason,
    ) -> Decision {
        self.sub.search.leaving = Some(leaving);
        self.sub.target = None;
        self.transition(Stage::ChangingFloor, reason);
        Decision::Reconsider
    }

    /// The changing-floors stage: to the link's end on this floor, then take it.
    pub(in crate::navigator) fn change_floor(&mut self) -> Decision {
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
    pub(super) fn toward_unseen(&mut self, at: Point2<f64>) -> Option<crate::Command> {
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
    pub(super) fn release_keep_outs(&mut self) -> bool {
        if self.sub.collisions.is_empty() {
            return false;
        }
        self.sub.collisions.clear();
        self.replan_from_memory();
        true
    }

    pub(super) fn give_up_link(&mut self, leaving: Leaving, why: RecoveryDetail) -> Decision {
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
    pub(super) fn no_way_to(&mut self, floor: usize) -> Decision {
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
}
