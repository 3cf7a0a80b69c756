//! Keep-outs after bumps: cells where the robot kept bumping although the camera saw
//! their floor are kept out of plans for a while, within this subtask only, and the
//! places where the robot took its own contacts' evidence back. Perception holds
//! them, the planning mask leaves them out, exploring and revisiting take them back
//! when the robot is shut in, and a floor change releases them.

use nalgebra::Point2;

/// How many steps a keep-out holds its cells out of plans.
pub(super) const COLLISION_STEPS: u32 = 100;

/// A place where contacts were taken back is not cleared again within this distance,
/// metres, in one subtask: bumps there once more are evidence the robot keeps.
pub(super) const CLEARED_AGAIN_M: f64 = 1.0;

/// A place kept out of plans after repeated bumps, until a step.
#[derive(Debug, Clone, Copy)]
struct Collision {
    point_in_world: Point2<f64>,
    until_step: u32,
}

/// The places kept out of plans, and where contacts were taken back.
#[derive(Debug, Clone, Default)]
pub(super) struct KeepOuts {
    held: Vec<Collision>,
    cleared_at: Vec<Point2<f64>>,
}

impl KeepOuts {
    /// Keeps `point_in_world` out of plans for [`COLLISION_STEPS`] steps after `step`.
    pub(super) fn hold(&mut self, point_in_world: Point2<f64>, step: u32) {
        self.held.push(Collision {
            point_in_world,
            until_step: step + COLLISION_STEPS,
        });
    }

    /// The places still held at `step` (those held until it are let go).
    pub(super) fn held_at(&mut self, step: u32) -> impl Iterator<Item = Point2<f64>> + '_ {
        self.held.retain(|c| c.until_step > step);
        self.held.iter().map(|c| c.point_in_world)
    }

    /// The places held, as last let go of by [`Self::held_at`].
    pub(super) fn points(&self) -> impl Iterator<Item = Point2<f64>> + '_ {
        self.held.iter().map(|c| c.point_in_world)
    }

    /// Lets every place go; whether any was held.
    pub(super) fn release_all(&mut self) -> bool {
        let any = !self.held.is_empty();
        self.held.clear();
        any
    }

    /// Whether contacts may be taken back at `here`: a place, and none taken back
    /// within [`CLEARED_AGAIN_M`] of it in this subtask.
    pub(super) fn may_clear_at(&self, here: Point2<f64>) -> bool {
        here.x.is_finite()
            && !self
                .cleared_at
                .iter()
                .any(|p| (p - here).norm() < CLEARED_AGAIN_M)
    }

    /// Lets go of the places held within `within_m` of `here`; how many.
    pub(super) fn release_near(&mut self, here: Point2<f64>, within_m: f64) -> usize {
        let before = self.held.len();
        self.held
            .retain(|c| (c.point_in_world - here).norm() > within_m);
        before - self.held.len()
    }

    /// Contacts were taken back at `here`.
    pub(super) fn cleared(&mut self, here: Point2<f64>) {
        self.cleared_at.push(here);
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    #[test]
    fn a_keep_out_holds_for_its_steps_and_then_lets_go() {
        let mut k = KeepOuts::default();
        k.hold(Point2::new(1.0, 0.0), 10);
        assert_eq!(k.held_at(10 + COLLISION_STEPS - 1).count(), 1);
        assert_eq!(k.held_at(10 + COLLISION_STEPS).count(), 0);
        assert_eq!(k.points().count(), 0);
    }

    #[test]
    fn contacts_are_taken_back_once_per_place() {
        let mut k = KeepOuts::default();
        assert!(k.may_clear_at(Point2::origin()));
        k.cleared(Point2::origin());
        assert!(!k.may_clear_at(Point2::new(CLEARED_AGAIN_M * 0.9, 0.0)));
        assert!(k.may_clear_at(Point2::new(CLEARED_AGAIN_M, 0.0)));
        assert!(!k.may_clear_at(Point2::new(f64::NAN, 0.0)));
    }

    #[test]
    fn releasing_near_a_place_lets_go_of_those_within_reach_only() {
        let mut k = KeepOuts::default();
        k.hold(Point2::new(1.0, 0.0), 0);
        k.hold(Point2::new(3.0, 0.0), 0);
        assert_eq!(k.release_near(Point2::origin(), 2.0), 1);
        assert_eq!(
            k.held_at(0).collect::<Vec<_>>(),
            vec![Point2::new(3.0, 0.0)]
        );
        assert!(k.release_all());
        assert!(!k.release_all());
    }

    proptest! {
        /// A place is held at a step exactly when it was held within the last
        /// `COLLISION_STEPS` steps and not released near since.
        #[test]
        fn what_is_held_is_what_was_held_recently_and_not_released(
            ops in prop::collection::vec((0u32..400, -4.0f64..4.0, any::<bool>()), 1..40),
        ) {
            let mut k = KeepOuts::default();
            let mut model: Vec<(Point2<f64>, u32)> = Vec::new();
            let mut step = 0;
            for (dt, x, release) in ops {
                step += dt % 50;
                let p = Point2::new(x, 0.0);
                if release {
                    k.release_near(p, 1.0);
                    model.retain(|(q, _)| (q - p).norm() > 1.0);
                } else {
                    k.hold(p, step);
                    model.push((p, step + COLLISION_STEPS));
                }
                model.retain(|&(_, until)| until > step);
                let held: Vec<Point2<f64>> = k.held_at(step).collect();
                let expected: Vec<Point2<f64>> = model.iter().map(|&(q, _)| q).collect();
                prop_assert_eq!(held, expected);
            }
        }
    }
}
