//! Waypoint navigation to a verified object: stop when close with it in view and no
//! wall of the map between (and the verdict confirmed on its views by then,
//! [`Navigator::confirm_stop`]); give it up when no way leads there, and try it
//! again when the map offers one.

use nalgebra::Point2;
use ssmg_map::{Cell, ObjectId, ObjectInstance};
use ssmg_plan::{distance_to_nearest_m, nearest_navigable, nearest_navigable_where};

use super::motion::Go;
use super::sight::Sight;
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
        self.sub.search.call_off();
        self.sub.target = Some(Target::Object(object));
        self.sub.motion.forget_progress();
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
        let sight = self.sight_of(obj);
        let here = self.pose.position();
        let dx = (f64::from(aabb.min.x) - here.x)
            .max(here.x - f64::from(aabb.max.x))
            .max(0.0);
        let dy = (f64::from(aabb.min.y) - here.y)
            .max(here.y - f64::from(aabb.max.y))
            .max(0.0);
        let close = dx.hypot(dy) <= self.config.stop_distance_m;
        let in_view = self.pose.bearing_to(centre).abs() <= self.hfov_rad * 0.4;
        // Close through a wall is not close: the stop waits for a line of sight.
        if close && self.sees(here, &sight) {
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
        let Some(goal_cell) = self.object_goal_cell(&sight) else {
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

    /// The cell to approach an object at: the nearest reachable cell within the stop
    /// distance of its centre that sees it ([`Self::sees`]), else the nearest
    /// reachable one; failing that, one within twice that, but only for an object
    /// with no navigable cell near it at all (a large one): navigable cells near it
    /// that the robot cannot reach mean it stands where the robot cannot go (behind a
    /// window, say).
    fn object_goal_cell(&self, sight: &Sight) -> Option<Cell> {
        let spec = *self.nav.spec();
        let snap = cells_in(self.config.stop_distance_m, &spec);
        let reach = self.reach()?;
        spec.cell_of(sight.centre()).and_then(|c| {
            nearest_navigable_where(reach, c, snap, |k| self.sees(spec.cell_center(k), sight))
                .or_else(|| self.nearest_reachable(c, snap))
                .or_else(|| {
                    nearest_navigable(&self.nav, c, snap)
                        .is_none()
                        .then(|| self.nearest_reachable(c, 2 * snap))
                        .flatten()
                })
        })
    }

    /// The path length from the robot to the cell it would approach `obj` at
    /// ([`Self::object_goal_cell`]), metres; infinite when there is none or no way.
    pub(super) fn path_to_m(&self, obj: &ObjectInstance) -> f32 {
        match (
            self.start_cell(),
            self.object_goal_cell(&self.sight_of(obj)),
        ) {
            (Some(from), Some(to)) => distance_to_nearest_m(&self.nav, from, &[to]),
            _ => f32::INFINITY,
        }
    }

    /// What a line of sight to an object of the robot's memory may pass through
    /// ([`Sight::of`]).
    fn sight_of(&self, obj: &ObjectInstance) -> Sight {
        Sight::of(self.memory.objects(), obj)
    }

    /// Whether the robot's map shows the object from `from` ([`Sight::seen_from`]).
    pub(super) fn sees(&self, from: Point2<f64>, sight: &Sight) -> bool {
        sight.seen_from(self.memory.occupancy(), from)
    }

    /// A target given up in this subtask that is worth another try: one that was
    /// unreachable and now has a cell to approach it at, or one the robot got stuck on
    /// and has since moved [`RETRY_MOVED_M`] away from (the map between has changed
    /// since). Each is tried again at most [`MAX_RETRIES`] times, and none whose last
    /// verdict since was a no (it comes back as any candidate does, when what the
    /// reasoner reads of it changes).
    pub(super) fn retry_given_up(&mut self) -> Option<ObjectId> {
        let here = self.pose.position();
        let k = self.sub.given_up.iter().position(|g| {
            g.tries < MAX_RETRIES
                && !self.sub.verdicts.is_no(g.id)
                && (g.kind != RecoveryKind::Stuck || (g.at_in_world - here).norm() >= RETRY_MOVED_M)
                && self
                    .memory
                    .objects()
                    .resolve(g.id)
                    .and_then(|r| self.memory.objects().get(r))
                    .is_some_and(|o| self.object_goal_cell(&self.sight_of(o)).is_some())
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

#[cfg(test)]
mod tests {
    use glam::Vec3;
    use nalgebra::Isometry3;
    use ssmg_map::{CellState, FuseOutcome, GridSpec, ObjectView};

    use super::super::verdicts::Judgement;
    use super::*;
    use crate::Pose2;

    /// A navigator on a 4 x 2 m floor seen free, the robot at its west end, with a
    /// cabinet mapped at each `(x, detection score)`.
    fn with_cabinets(at: &[(f32, f32)]) -> (Navigator, Vec<ObjectId>) {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 80, 40).unwrap();
        let room = |p: Point2<f64>| {
            let inside = (0.1..3.9).contains(&p.x) && (0.1..1.9).contains(&p.y);
            Some(if inside {
                CellState::Free
            } else {
                CellState::Occupied
            })
        };
        let mut nav = Navigator::for_tests(spec, room, Pose2::new(0.6, 1.0, 0.0));
        let mut ids = Vec::new();
        for &(x, score) in at {
            let points: Vec<Vec3> = (0..64)
                .map(|k| {
                    Vec3::new(
                        x + (k % 4) as f32 * 0.05,
                        1.0 + (k / 4 % 4) as f32 * 0.05,
                        (k / 16) as f32 * 0.1,
                    )
                })
                .collect();
            let view = ObjectView {
                world_from_camera: Isometry3::identity(),
                caption: "a cabinet".into(),
                score,
                image_png: None,
            };
            let FuseOutcome::Created(id) = nav
                .memory
                .objects_mut()
                .fuse_points("cabinet", &points, view)
                .unwrap()
            else {
                panic!("each cabinet is an instance of its own")
            };
            ids.push(id);
        }
        (nav, ids)
    }

    /// [`with_cabinets`] with one cabinet at the east end, given up as unreachable.
    fn with_a_cabinet_given_up() -> (Navigator, ObjectId) {
        let (mut nav, ids) = with_cabinets(&[(3.5, 0.9)]);
        let id = ids[0];
        nav.sub.given_up.push(GivenUp {
            id,
            kind: RecoveryKind::Unreachable,
            at_in_world: Point2::new(0.6, 1.0),
            tries: 0,
        });
        (nav, id)
    }

    #[test]
    fn of_a_category_the_nearest_instance_is_asked_about_first_not_the_best_seen() {
        // The far cabinet was seen better; any cabinet will do, so the near one is
        // the target.
        let (mut nav, ids) = with_cabinets(&[(3.5, 0.9), (1.6, 0.4)]);
        let goal = NavGoal::object("cabinet");
        assert_eq!(nav.verify_candidates(&goal, usize::MAX, 0), Some(ids[1]));
        assert!(nav.path_to_m(nav.memory.objects().get(ids[1]).unwrap()) < 1.5);
        // A description names one instance: the best seen is asked about first.
        let (mut nav, ids) = with_cabinets(&[(3.5, 0.9), (1.6, 0.4)]);
        let goal = NavGoal {
            goal: ssmg_vlm::Goal::Description {
                text: "the cabinet".into(),
            },
            category: "cabinet".into(),
        };
        assert_eq!(nav.verify_candidates(&goal, usize::MAX, 0), Some(ids[0]));
    }

    #[test]
    fn regression_a_target_given_up_and_since_judged_no_was_tried_again_and_stopped_at() {
        let (mut nav, id) = with_a_cabinet_given_up();
        nav.sub
            .verdicts
            .record(0, 0)
            .insert(id, Judgement::for_tests(false));
        assert_eq!(nav.retry_given_up(), None);
        // A yes since, or no verdict at all (the detector's word), is worth a try.
        nav.sub
            .verdicts
            .record(0, 0)
            .insert(id, Judgement::for_tests(true));
        assert_eq!(nav.retry_given_up(), Some(id));
        let (mut nav, id) = with_a_cabinet_given_up();
        assert_eq!(nav.retry_given_up(), Some(id));
    }
}
