//! Waypoint navigation to a verified object: stop when close with it in view (and the
//! verdict confirmed on its views by then, [`Navigator::confirm_stop`]); give it
//! up when no way leads there, and try it again when the map offers one.

use nalgebra::Point2;
use ssmg_map::{Cell, ObjectId};
use ssmg_plan::nearest_navigable;

use super::motion::Go;
use super::{
    Decision, NavGoal, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason, Target,
    cells_in,
};

/// A matched object given up in this subtask.
#[derive(Debug, Clone, Copy)]
pub(super) struct GivenUp {
    id: ObjectId,
    kind: RecoveryKind,
    at_in_world: Point2<f64>,
    tries: u32,
}

/// Further tries of a given-up target per subtask.
const MAX_RETRIES: u32 = 3;

/// How far the robot moves from where it got stuck on a target before trying it again.
const RETRY_MOVED_M: f64 = 2.0;

impl Navigator {
    /// Heads for an object from now on.
    pub(super) fn start_waypoint(&mut self, object: ObjectId, reason: StageReason) -> Decision {
        // A floor change under way is called off: the target is on this floor.
        self.sub.leaving = None;
        self.sub.target = Some(Target::Object(object));
        self.sub.progress = None;
        self.sub.pending_turns = 0;
        Decision::Switch(Stage::Waypoint, reason)
    }

    pub(super) fn waypoint(&mut self, goal: &NavGoal) -> Decision {
        let Some(Target::Object(id)) = self.sub.target else {
            return Decision::Switch(self.sub.resume, StageReason::NoObjectTarget);
        };
        let Some(obj) = self
            .memory
            .objects()
            .resolve(id)
            .and_then(|r| self.memory.objects().get(r))
        else {
            self.sub.target = None;
            return Decision::Switch(self.sub.resume, StageReason::ObjectGone { object: id });
        };
        let aabb = obj.aabb();
        let centre = obj.centroid_xy();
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
            return if in_view {
                if let Some(decision) = self.confirm_stop(goal, id) {
                    return decision;
                }
                Decision::Switch(
                    Stage::Done,
                    StageReason::ReachedInView {
                        object: id,
                        within_m: self.config.stop_distance_m,
                    },
                )
            } else {
                Decision::Act(self.controller.face(&self.pose, centre))
            };
        }
        let spec = *self.nav.spec();
        let Some(goal_cell) = self.object_goal_cell(centre) else {
            return self.give_up_object(
                id,
                RecoveryKind::Unreachable,
                RecoveryDetail::NoCellNearObject,
            );
        };
        match self.go_to(spec.cell_center(goal_cell)) {
            Go::Command(c) => Decision::Act(c),
            // As close as the map allows: stop there, facing it.
            Go::Reached => {
                if in_view {
                    if let Some(decision) = self.confirm_stop(goal, id) {
                        return decision;
                    }
                    Decision::Switch(Stage::Done, StageReason::AsCloseAsMapAllows { object: id })
                } else {
                    Decision::Act(self.controller.face(&self.pose, centre))
                }
            }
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
    pub(super) fn retry_given_up(&mut self) -> Option<ObjectId> {
        let here = self.pose.position();
        let k = self.sub.given_up.iter().position(|g| {
            g.tries < MAX_RETRIES
                && (g.kind != RecoveryKind::Stuck || (g.at_in_world - here).norm() >= RETRY_MOVED_M)
                && self
                    .memory
                    .objects()
                    .resolve(g.id)
                    .and_then(|r| self.memory.objects().get(r))
                    .is_some_and(|o| self.object_goal_cell(o.centroid_xy()).is_some())
        })?;
        let g = &mut self.sub.given_up[k];
        g.tries += 1;
        let id = g.id;
        self.sub.blocked.retain(|t| *t != Target::Object(id));
        Some(id)
    }

    fn give_up_object(
        &mut self,
        id: ObjectId,
        kind: RecoveryKind,
        why: RecoveryDetail,
    ) -> Decision {
        let t = Target::Object(id);
        self.sub.blocked.push(t);
        let at_in_world = self.pose.position();
        match self.sub.given_up.iter_mut().find(|g| g.id == id) {
            Some(g) => {
                g.kind = kind;
                g.at_in_world = at_in_world;
            }
            None => self.sub.given_up.push(GivenUp {
                id,
                kind,
                at_in_world,
                tries: 0,
            }),
        }
        self.recovery(kind, Some(t), why);
        self.sub.target = None;
        Decision::Switch(self.sub.resume, StageReason::GaveUp { object: id })
    }
}
