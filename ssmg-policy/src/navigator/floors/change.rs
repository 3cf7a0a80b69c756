//! Changing floor: heading for a link's end, taking it, giving a link up after
//! refusals, and taking up the memory of the floor arrived on.

use nalgebra::Point2;
use ssmg_graph::Memory;
use ssmg_plan::distance_field_m;

use super::choice::next_floor_again;
use super::{Building, FloorSearch, Floors, Leaving, knows};
use crate::PolicyError;
use crate::driver::LINK_REACH_M;
use crate::navigator::events::Events;
use crate::navigator::keepout::KeepOuts;
use crate::navigator::motion::{Drive, Go};
use crate::navigator::revisit::RevisitPlan;
use crate::navigator::targets::Targets;
use crate::navigator::view::View;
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
        self.sub.targets.drop_current();
        self.transition(Stage::ChangingFloor, reason);
        Decision::Reconsider
    }

    /// The changing-floor stage's parts, split off the rest.
    pub(in crate::navigator) fn changing_floor(&mut self) -> ChangingFloor<'_> {
        let (view, s) = self.split();
        ChangingFloor {
            view,
            search: s.search,
            floors: s.floors,
            revisit: s.revisit,
            targets: s.targets,
            keep_outs: s.keep_outs,
            drive: s.drive,
            events: s.asking.events,
            resume: s.resume,
        }
    }
}

/// The changing-floor stage's hold on the navigator: the floor search it changes
/// (the way under way, the links given up), the parts it drops or releases, and a
/// view of the rest ([`Navigator::changing_floor`]).
pub(in crate::navigator) struct ChangingFloor<'a> {
    pub(in crate::navigator) view: View<'a>,
    pub(in crate::navigator) search: &'a mut FloorSearch,
    pub(in crate::navigator) floors: &'a Floors,
    /// Dropped when a floor out of reach sends the robot back to its search here.
    pub(in crate::navigator) revisit: &'a mut RevisitPlan,
    /// Read for the frontiers toward a link's end not seen yet.
    pub(in crate::navigator) targets: &'a Targets,
    /// Released once per link before the link is given up.
    pub(in crate::navigator) keep_outs: &'a mut KeepOuts,
    pub(in crate::navigator) drive: Drive<'a>,
    pub(in crate::navigator) events: Events<'a>,
    pub(in crate::navigator) resume: Stage,
}

impl ChangingFloor<'_> {
    /// The building as it reads now (the links given up so far).
    fn building(&self) -> Building<'_> {
        Building {
            view: self.view,
            floors: self.floors,
            search: self.search,
        }
    }

    /// To the link's end on this floor, then take it; [`Decision::Replan`] once the
    /// keep-outs after bumps are released for a link the way to which they cut.
    pub(in crate::navigator) fn decide(&mut self) -> Decision {
        let view = self.view;
        let Some(mut leaving) = self.search.leaving else {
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
            match self.building().leave_for(leaving.to) {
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
            .and_then(|l| l.link.end_on(view.floor))
        else {
            return self.give_up_link(leaving, RecoveryDetail::LinkNotOnFloor);
        };
        let at = end.point_in_floor;
        let decision = if (at - view.pose.position()).norm() <= LINK_REACH_M {
            leaving.asked = true;
            Decision::TakeLink(link)
        } else {
            match self.drive.go_to(&view, at) {
                Go::Command(c) => Decision::Act(c),
                // As close as the map lets it plan, not yet close enough: the last
                // stretch straight at the end.
                Go::Reached => Decision::Act(self.drive.controller.command(&view.pose, at)),
                Go::Failed(kind, why) => {
                    // The end is beyond what the map has seen: explore toward it.
                    if let Some(command) = self.toward_unseen(at) {
                        Decision::Act(command)
                    } else if !leaving.released && self.keep_outs.release_all() {
                        // Cells kept out after bumps may be what cuts the way: without
                        // them, once per link, before the link is given up.
                        leaving.released = true;
                        self.search.leaving = Some(leaving);
                        return Decision::Replan;
                    } else {
                        self.events.recovery(kind, None, why);
                        return self.give_up_link(leaving, RecoveryDetail::LinkUnreachable);
                    }
                }
            }
        };
        self.search.leaving = Some(leaving);
        decision
    }

    /// Toward a link end `at` that the map cannot plan to yet: the frontier from
    /// which the way on is shortest (the path to the frontier, then a straight line),
    /// when the end lies in space this floor's memory has not seen. `None` when the
    /// end is seen (the map knows it cannot be reached) or no frontier is reachable.
    fn toward_unseen(&mut self, at: Point2<f64>) -> Option<crate::Command> {
        let view = self.view;
        if knows(view.memory, at) {
            return None;
        }
        let spec = *view.nav.spec();
        let field = distance_field_m(view.nav, view.start_cell()?);
        let best = view
            .frontier_points(self.targets)
            .into_iter()
            .filter_map(|f| {
                let d = field[spec.index(spec.cell_of(f)?)?];
                d.is_finite().then(|| (f64::from(d) + (at - f).norm(), f))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))?
            .1;
        match self.drive.go_to(&view, best) {
            Go::Command(c) => Some(c),
            Go::Reached => Some(self.drive.controller.command(&view.pose, at)),
            Go::Failed(..) => None,
        }
    }

    fn give_up_link(&mut self, leaving: Leaving, why: RecoveryDetail) -> Decision {
        // A base that would not take a link will not take it later either.
        let refused = matches!(why, RecoveryDetail::LinkRefused { .. });
        self.events.recovery(RecoveryKind::Unreachable, None, why);
        if let Some(link) = leaving.link {
            self.search.links_given_up.push(link);
            if refused {
                self.search.links_refused.push(link);
            }
        }
        match self.building().leave_for(leaving.to) {
            Some(other) => {
                self.search.leaving = Some(other);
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
        self.search.out_of_reach(floor, self.view.step);
        if !self.search.is_done(self.view.floor) {
            self.search.leaving = None;
            // The visit order is made again without the floor out of reach.
            self.revisit.drop_plan();
            return Decision::Switch(self.resume, StageReason::FloorOutOfReach { floor });
        }
        self.search.leaving = self
            .building()
            .next_floor()
            .or_else(|| next_floor_again(self.view, self.floors, self.search));
        if self.search.leaving.is_some() {
            Decision::Reconsider
        } else {
            Decision::Switch(Stage::Done, StageReason::NoFloorLeft)
        }
    }
}
