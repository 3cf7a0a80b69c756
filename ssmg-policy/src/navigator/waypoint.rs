//! Waypoint navigation to a verified object: stop when close with it in view and no
//! wall of the map between (and the verdict confirmed on its views by then,
//! [`super::retrieval::Verifying::confirm_stop`]); give it up when no way leads there, and try it
//! again when the map offers one.

use ssmg_map::ObjectId;

use super::events::Events;
use super::motion::{Drive, Go};
use super::targets::Targets;
use super::verdicts::Verdicts;
use super::view::View;
use super::{Decision, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason, Target};

impl Navigator {
    /// Heads for an object from now on.
    pub(super) fn start_waypoint(&mut self, object: ObjectId, reason: StageReason) -> Decision {
        // A floor change under way is called off: the target is on this floor.
        self.sub.search.call_off();
        self.sub.targets.head_for(Target::Object(object));
        self.sub.motion.forget_progress();
        self.sub.spins.call_off();
        Decision::Switch(Stage::Waypoint, reason)
    }

    /// The waypoint stage's parts, split off the rest.
    pub(super) fn heading_for_object(&mut self) -> Waypoint<'_> {
        let (view, s) = self.split();
        Waypoint {
            view,
            targets: s.targets,
            drive: s.drive,
            events: s.asking.events,
            resume: s.resume,
        }
    }

    /// A target given up in this subtask that is worth another try ([`retry_given_up`]).
    pub(super) fn retry_given_up(&mut self) -> Option<ObjectId> {
        let (view, s) = self.split();
        retry_given_up(&view, s.targets, s.verdicts)
    }
}

/// The waypoint stage's hold on the navigator: the parts it changes and a view of the
/// rest ([`Navigator::heading_for_object`]).
pub(super) struct Waypoint<'a> {
    pub(super) view: View<'a>,
    pub(super) targets: &'a mut Targets,
    pub(super) drive: Drive<'a>,
    pub(super) events: Events<'a>,
    /// The stage a given-up object falls back to.
    pub(super) resume: Stage,
}

impl Waypoint<'_> {
    /// This step's decision: toward the object, a turn to face it, or a stop by it
    /// ([`Decision::StopAt`], which its confirmation may turn down).
    pub(super) fn decide(&mut self) -> Decision {
        let view = self.view;
        let Some(Target::Object(id)) = self.targets.current() else {
            return Decision::Switch(self.resume, StageReason::NoObjectTarget);
        };
        let objects = view.memory.objects();
        let Some(obj) = objects.resolve(id).and_then(|r| objects.get(r)) else {
            self.targets.drop_current();
            return Decision::Switch(self.resume, StageReason::ObjectGone { object: id });
        };
        let aabb = obj.aabb();
        let centre = obj.centroid_xy();
        let sight = view.sight_of(obj);
        let here = view.pose.position();
        let dx = (f64::from(aabb.min.x) - here.x)
            .max(here.x - f64::from(aabb.max.x))
            .max(0.0);
        let dy = (f64::from(aabb.min.y) - here.y)
            .max(here.y - f64::from(aabb.max.y))
            .max(0.0);
        let close = dx.hypot(dy) <= view.config.stop_distance_m;
        let in_view = view.pose.bearing_to(centre).abs() <= view.hfov_rad * 0.4;
        // Close through a wall is not close: the stop waits for a line of sight.
        if close && view.sees(here, &sight) {
            return if in_view {
                let within_m = view.config.stop_distance_m;
                Decision::StopAt(
                    id,
                    StageReason::ReachedInView {
                        object: id,
                        within_m,
                    },
                )
            } else {
                Decision::Act(self.drive.controller.face(&view.pose, centre))
            };
        }
        let spec = *view.nav.spec();
        let Some(goal_cell) = view.object_goal_cell(&sight) else {
            return self.give_up_object(
                id,
                RecoveryKind::Unreachable,
                RecoveryDetail::NoCellNearObject,
            );
        };
        match self.drive.go_to(&view, spec.cell_center(goal_cell)) {
            Go::Command(c) => Decision::Act(c),
            // As close as the map allows: stop there, facing it.
            Go::Reached => {
                if in_view {
                    Decision::StopAt(id, StageReason::AsCloseAsMapAllows { object: id })
                } else {
                    Decision::Act(self.drive.controller.face(&view.pose, centre))
                }
            }
            Go::Failed(kind, why) => self.give_up_object(id, kind, why),
        }
    }

    fn give_up_object(
        &mut self,
        id: ObjectId,
        kind: RecoveryKind,
        why: RecoveryDetail,
    ) -> Decision {
        let t = self
            .targets
            .give_up_object(id, kind, self.view.pose.position());
        self.events.recovery(kind, Some(t), why);
        Decision::Switch(self.resume, StageReason::GaveUp { object: id })
    }
}

/// A target given up in this subtask that is worth another try: one that was
/// unreachable and now has a cell to approach it at, or one the robot got stuck on and
/// has since moved [`super::targets::RETRY_MOVED_M`] away from (the map between has
/// changed since). Each is tried again at most [`super::targets::MAX_RETRIES`] times,
/// and none whose last verdict since was a no (it comes back as any candidate does,
/// when what the reasoner reads of it changes).
fn retry_given_up(view: &View, targets: &mut Targets, verdicts: &Verdicts) -> Option<ObjectId> {
    let objects = view.memory.objects();
    let id = targets.due(view.pose.position()).find(|&id| {
        !verdicts.is_no(id)
            && objects
                .resolve(id)
                .and_then(|r| objects.get(r))
                .is_some_and(|o| view.object_goal_cell(&view.sight_of(o)).is_some())
    })?;
    targets.retried(id);
    Some(id)
}

#[cfg(test)]
mod tests {
    use super::super::NavGoal;
    use glam::Vec3;
    use nalgebra::{Isometry3, Point2};
    use ssmg_map::{CellState, FuseOutcome, GridSpec, ObjectView};

    use super::super::verdicts::Judgement;
    use super::*;
    use crate::Pose2;

    /// A navigator on a 4 x 2 m floor seen free, the robot at its west end, with a
    /// cabinet mapped at each `(x, detection score)`.
    /// A room 3.8 x 1.8 m seen free, walled round.
    #[allow(clippy::unnecessary_wraps)] // the shape a test map's cells are given in
    fn room(p: Point2<f64>) -> Option<CellState> {
        let inside = (0.1..3.9).contains(&p.x) && (0.1..1.9).contains(&p.y);
        Some(if inside {
            CellState::Free
        } else {
            CellState::Occupied
        })
    }

    /// A cabinet 0.2 m wide at `x`, `y`, seen once at `score`.
    fn add_cabinet(objects: &mut ssmg_map::ObjectMap, x: f32, y: f32, score: f32) -> ObjectId {
        let points: Vec<Vec3> = (0..64)
            .map(|k| {
                Vec3::new(
                    x + (k % 4) as f32 * 0.05,
                    y + (k / 4 % 4) as f32 * 0.05,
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
        let FuseOutcome::Created(id) = objects.fuse_points("cabinet", &points, view).unwrap()
        else {
            panic!("each cabinet is an instance of its own")
        };
        id
    }

    fn with_cabinets(at: &[(f32, f32)]) -> (Navigator, Vec<ObjectId>) {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 80, 40).unwrap();
        let mut nav = Navigator::for_tests(spec, room, Pose2::new(0.6, 1.0, 0.0));
        let ids = at
            .iter()
            .map(|&(x, score)| add_cabinet(nav.memory.objects_mut(), x, 1.0, score))
            .collect();
        (nav, ids)
    }

    /// [`with_cabinets`] with one cabinet at the east end, given up as unreachable.
    fn with_a_cabinet_given_up() -> (Navigator, ObjectId) {
        let (mut nav, ids) = with_cabinets(&[(3.5, 0.9)]);
        let id = ids[0];
        nav.sub
            .targets
            .give_up_object(id, RecoveryKind::Unreachable, Point2::new(0.6, 1.0));
        (nav, id)
    }

    #[test]
    fn of_a_category_the_nearest_instance_is_asked_about_first_not_the_best_seen() {
        // The far cabinet was seen better; any cabinet will do, so the near one is
        // the target.
        let (mut nav, ids) = with_cabinets(&[(3.5, 0.9), (1.6, 0.4)]);
        let goal = NavGoal::object("cabinet");
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 0),
            Some(ids[1])
        );
        assert!(
            nav.view()
                .path_to_m(nav.memory.objects().get(ids[1]).unwrap())
                < 1.5
        );
        // A description names one instance: the best seen is asked about first.
        let (mut nav, ids) = with_cabinets(&[(3.5, 0.9), (1.6, 0.4)]);
        let goal = NavGoal {
            goal: ssmg_vlm::Goal::Description {
                text: "the cabinet".into(),
            },
            category: "cabinet".into(),
        };
        assert_eq!(
            nav.verifying().verify_candidates(&goal, usize::MAX, 0),
            Some(ids[0])
        );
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

    // The stage on its parts alone, no navigator built.

    /// [`room`], the robot at x 0.6 m facing east, heading for a cabinet at `x`.
    fn room_with_a_cabinet(x: f32) -> (super::super::fixture::Parts, ObjectId) {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 80, 40).unwrap();
        let mut parts = super::super::fixture::Parts::new(spec, room, Pose2::new(0.6, 1.0, 0.0));
        let id = add_cabinet(parts.seen.memory.objects_mut(), x, 0.95, 0.8);
        parts.targets.head_for(Target::Object(id));
        (parts, id)
    }

    #[test]
    fn close_to_its_object_in_view_the_stage_asks_to_stop_and_leaves_the_confirmation() {
        let (mut parts, id) = room_with_a_cabinet(1.2);
        let decision = parts.waypoint(Stage::Exploring).decide();
        assert!(
            matches!(
                decision,
                Decision::StopAt(o, StageReason::ReachedInView { object, .. }) if o == id && object == id
            ),
            "{decision:?}"
        );
        assert_eq!(parts.targets.current(), Some(Target::Object(id)));
        // Far off, it heads there instead.
        let (mut parts, _) = room_with_a_cabinet(3.0);
        let decision = parts.waypoint(Stage::Exploring).decide();
        assert!(matches!(decision, Decision::Act(_)), "{decision:?}");
    }

    #[test]
    fn an_object_gone_or_out_of_reach_sends_the_stage_back_where_it_came_from() {
        let (mut parts, id) = room_with_a_cabinet(3.0);
        parts.targets.head_for(Target::Object(ObjectId(id.0 + 7)));
        assert_eq!(
            parts.waypoint(Stage::Revisiting).decide(),
            Decision::Switch(
                Stage::Revisiting,
                StageReason::ObjectGone {
                    object: ObjectId(id.0 + 7)
                }
            )
        );
        assert_eq!(parts.targets.current(), None);
        // No reachable cell near it: given up, blocked, reported.
        let (mut parts, id) = room_with_a_cabinet(3.0);
        parts.seen.reach = None;
        assert_eq!(
            parts.waypoint(Stage::Exploring).decide(),
            Decision::Switch(Stage::Exploring, StageReason::GaveUp { object: id })
        );
        assert!(parts.targets.is_blocked(Target::Object(id)));
        assert!(matches!(
            parts.events.as_slice(),
            [crate::NavEvent::Recovery {
                kind: RecoveryKind::Unreachable,
                detail: RecoveryDetail::NoCellNearObject,
                ..
            }]
        ));
    }
}
