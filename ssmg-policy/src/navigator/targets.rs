//! What the robot heads for and what it gave up in this subtask. Every stage that
//! moves the robot changes it (exploring and revisiting set frontier points and
//! nodes, retrieval and the waypoint stage objects), so it is a part of its own
//! rather than one stage's.

use nalgebra::Point2;
use ssmg_map::ObjectId;

use super::{RecoveryKind, Target};

/// Goal points this close count as the same one from step to step (a frontier's
/// point moves a little as the map grows).
pub(super) const SAME_POINT_M: f64 = 0.5;

/// Further tries of a given-up object per subtask.
pub(super) const MAX_RETRIES: u32 = 3;

/// How far the robot moves from where it got stuck on an object before trying it again.
pub(super) const RETRY_MOVED_M: f64 = 2.0;

/// A matched object given up in this subtask.
#[derive(Debug, Clone, Copy)]
struct GivenUp {
    id: ObjectId,
    kind: RecoveryKind,
    at_in_world: Point2<f64>,
    tries: u32,
}

/// The target, the targets given up (frontier points, objects), and the objects given
/// up with what it takes to try them again ([`Self::due`], [`Self::retried`]).
#[derive(Debug, Clone, Default)]
pub(super) struct Targets {
    current: Option<Target>,
    blocked: Vec<Target>,
    given_up: Vec<GivenUp>,
}

impl Targets {
    /// What the robot heads for now.
    pub(super) const fn current(&self) -> Option<Target> {
        self.current
    }

    /// Heads for `target` from now on.
    pub(super) const fn head_for(&mut self, target: Target) {
        self.current = Some(target);
    }

    /// Heads for nothing (a stage that has no target, or is left).
    pub(super) const fn drop_current(&mut self) {
        self.current = None;
    }

    /// Gives `target` up for the rest of the subtask (an object may be tried again:
    /// [`Self::give_up_object`], [`Self::due`]).
    pub(super) fn block(&mut self, target: Target) {
        self.blocked.push(target);
    }

    /// Whether `target` was given up.
    pub(super) fn is_blocked(&self, target: Target) -> bool {
        self.blocked.contains(&target)
    }

    /// Whether a frontier point given up lies within [`SAME_POINT_M`] of `p`: the
    /// map's frontiers move a little as it grows, and one given up stays given up.
    pub(super) fn blocks_frontier_near(&self, p: Point2<f64>) -> bool {
        self.blocked
            .iter()
            .any(|t| matches!(t, Target::Frontier(q) if (q - p).norm() < SAME_POINT_M))
    }

    /// Gives the object `id` up (why: `kind`, where: `at_in_world`) and heads for
    /// nothing; the target it was.
    pub(super) fn give_up_object(
        &mut self,
        id: ObjectId,
        kind: RecoveryKind,
        at_in_world: Point2<f64>,
    ) -> Target {
        let target = Target::Object(id);
        self.blocked.push(target);
        match self.given_up.iter_mut().find(|g| g.id == id) {
            Some(g) => {
                g.kind = kind;
                g.at_in_world = at_in_world;
            }
            None => self.given_up.push(GivenUp {
                id,
                kind,
                at_in_world,
                tries: 0,
            }),
        }
        self.current = None;
        target
    }

    /// The objects given up that may be tried again from `here`, first given up
    /// first: tried fewer than [`MAX_RETRIES`] times again, and not one the robot got
    /// stuck on unless it has since moved [`RETRY_MOVED_M`] away (the map between has
    /// changed since). Whether one is worth it is the caller's to say (a way to it
    /// now, no verdict of no since); [`Self::retried`] takes it back.
    pub(super) fn due(&self, here: Point2<f64>) -> impl Iterator<Item = ObjectId> + '_ {
        self.given_up
            .iter()
            .filter(move |g| {
                g.tries < MAX_RETRIES
                    && (g.kind != RecoveryKind::Stuck
                        || (g.at_in_world - here).norm() >= RETRY_MOVED_M)
            })
            .map(|g| g.id)
    }

    /// The object `id`, given up, is tried again: it is no longer blocked, and counts
    /// a try.
    pub(super) fn retried(&mut self, id: ObjectId) {
        if let Some(g) = self.given_up.iter_mut().find(|g| g.id == id) {
            g.tries += 1;
        }
        self.blocked.retain(|t| *t != Target::Object(id));
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn object(raw: u32) -> ObjectId {
        ObjectId(raw)
    }

    /// The caller's loop: the first due that `worth` accepts, tried again.
    fn retry(
        t: &mut Targets,
        here: Point2<f64>,
        worth: impl Fn(ObjectId) -> bool,
    ) -> Option<ObjectId> {
        let id = t.due(here).find(|&id| worth(id))?;
        t.retried(id);
        Some(id)
    }

    #[test]
    fn an_object_given_up_is_blocked_and_the_target_dropped() {
        let mut t = Targets::default();
        t.head_for(Target::Object(object(1)));
        let given = t.give_up_object(object(1), RecoveryKind::Unreachable, Point2::origin());
        assert_eq!(given, Target::Object(object(1)));
        assert_eq!(t.current(), None);
        assert!(t.is_blocked(given));
        assert!(!t.is_blocked(Target::Object(object(2))));
    }

    #[test]
    fn an_object_the_robot_got_stuck_on_is_tried_again_only_once_it_moved_away() {
        let mut t = Targets::default();
        t.give_up_object(object(1), RecoveryKind::Stuck, Point2::origin());
        assert_eq!(
            retry(&mut t, Point2::new(RETRY_MOVED_M - 0.1, 0.0), |_| true),
            None
        );
        assert_eq!(
            retry(&mut t, Point2::new(RETRY_MOVED_M, 0.0), |_| true),
            Some(object(1))
        );
        assert!(!t.is_blocked(Target::Object(object(1))));
    }

    #[test]
    fn an_unreachable_object_is_tried_again_where_the_caller_finds_it_worth_it() {
        let mut t = Targets::default();
        t.give_up_object(object(1), RecoveryKind::Unreachable, Point2::origin());
        t.give_up_object(object(2), RecoveryKind::Unreachable, Point2::origin());
        assert_eq!(retry(&mut t, Point2::origin(), |_| false), None);
        assert!(t.is_blocked(Target::Object(object(1))));
        assert_eq!(
            retry(&mut t, Point2::origin(), |id| id == object(2)),
            Some(object(2))
        );
        assert!(t.is_blocked(Target::Object(object(1))));
    }

    #[test]
    fn a_frontier_point_given_up_blocks_the_points_near_it_only() {
        let mut t = Targets::default();
        t.block(Target::Frontier(Point2::new(1.0, 1.0)));
        assert!(t.blocks_frontier_near(Point2::new(1.0, 1.0 + SAME_POINT_M * 0.9)));
        assert!(!t.blocks_frontier_near(Point2::new(1.0, 1.0 + SAME_POINT_M)));
        // An object or a node given up is no frontier point.
        let mut t = Targets::default();
        t.give_up_object(object(1), RecoveryKind::Unreachable, Point2::new(1.0, 1.0));
        assert!(!t.blocks_frontier_near(Point2::new(1.0, 1.0)));
    }

    proptest! {
        /// However often objects are given up and retried, each is listed once,
        /// tried again at most `MAX_RETRIES` times, and blocked exactly while it is
        /// given up and not taken back.
        #[test]
        fn an_object_is_tried_again_at_most_max_retries_times(
            ops in prop::collection::vec((0u32..4, any::<bool>()), 1..60),
        ) {
            let mut t = Targets::default();
            let mut tries = [0u32; 4];
            let mut blocked = [false; 4];
            for (raw, give_up) in ops {
                if give_up {
                    t.give_up_object(object(raw), RecoveryKind::Unreachable, Point2::origin());
                    blocked[raw as usize] = true;
                } else if let Some(id) = retry(&mut t, Point2::origin(), |id| id == object(raw)) {
                    prop_assert_eq!(id, object(raw));
                    tries[raw as usize] += 1;
                    blocked[raw as usize] = false;
                }
                for k in 0..4u32 {
                    prop_assert_eq!(t.is_blocked(Target::Object(object(k))), blocked[k as usize]);
                }
            }
            prop_assert!(tries.iter().all(|&n| n <= MAX_RETRIES));
            let mut ids: Vec<ObjectId> = t.given_up.iter().map(|g| g.id).collect();
            let n = ids.len();
            ids.sort();
            ids.dedup();
            prop_assert_eq!(ids.len(), n);
        }
    }
}
