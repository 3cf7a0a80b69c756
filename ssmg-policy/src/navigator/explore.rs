//! Exploring: frontier points the robot can reach, scored from the value map (and, for
//! the long-horizon planner, by each frontier's length if asked, [`crate::FrontierPrior`]),
//! ordered by the planner (the long-horizon one, or the best-valued first for greedy
//! variants, [`super::order`]), replanned every step.

use std::collections::BTreeSet;

use nalgebra::Point2;
use ssmg_map::ValueMap;

use super::events::Events;
use super::motion::{Drive, Go};
use super::order::Planner;
use super::spins::Spins;
use super::targets::{SAME_POINT_M, Targets};
use super::view::View;
use super::{Decision, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason, Target};
use crate::PolicyError;
use crate::driver::Command;

/// The exploring stage's hold on the navigator: the parts it changes and a view of
/// the rest ([`Navigator::exploring`]).
pub(super) struct Exploring<'a> {
    pub(super) view: View<'a>,
    /// The goal's value map, which scores frontier points.
    pub(super) value: &'a ValueMap,
    pub(super) targets: &'a mut Targets,
    pub(super) spins: &'a mut Spins,
    pub(super) drive: Drive<'a>,
    pub(super) planner: Planner<'a>,
    pub(super) events: Events<'a>,
    /// Floors explored out: this one is not while it has frontiers in reach.
    pub(super) explored: &'a mut BTreeSet<usize>,
}

impl Exploring<'_> {
    /// This step's decision: toward the planned frontier point; [`Decision::ShutIn`]
    /// with frontier points left out of reach only ([`Self::nothing_in_reach`] if
    /// taking the robot's contacts back does not help).
    pub(super) fn decide(&mut self) -> Result<Decision, PolicyError> {
        let view = self.view;
        // Frontier points the robot can reach now.
        let (points, cells, left) = view.reachable_frontier_points(self.targets);
        if points.is_empty() {
            // Frontier points are left, out of reach: the robot's own bumps may be
            // what shuts it in.
            if left > 0 {
                return Ok(Decision::ShutIn);
            }
            return Ok(self.nothing_in_reach());
        }
        self.explored.remove(&view.floor);
        // Values and a plan only when no target is kept.
        let chosen = if let Some(p) = self.frontier_kept_while_turning(&points) {
            Some(p)
        } else {
            // The greedy variants head for the best value; the planner reads the
            // prior over it.
            let prior = view
                .config
                .variant
                .long_horizon()
                .then_some(view.config.experimental.frontier_prior);
            let tau = view.config.value_tau;
            let values: Vec<f64> = points
                .iter()
                .zip(&cells)
                .map(|(p, &n)| {
                    let v = f64::from(self.value.median_in_disk(*p, 0.5).unwrap_or(0.0));
                    prior.map_or(v, |prior| prior.belief(v, n, tau))
                })
                .collect();
            self.choose_frontier(&points, &values, view.pose.position())?
        };
        let Some(first) = chosen else {
            // Only if the planner's distances disagree with the field above.
            for p in points {
                self.targets.block(Target::Frontier(p));
            }
            self.events.recovery(
                RecoveryKind::Unreachable,
                None,
                RecoveryDetail::NoFrontierReached,
            );
            return Ok(Decision::Reconsider);
        };
        let target = Target::Frontier(first);
        self.targets.head_for(target);
        Ok(match self.drive.go_to(&view, first) {
            Go::Command(c) => Decision::Act(c),
            Go::Reached => {
                // Reached but still a frontier: the camera has not faced it. Look
                // around once here; a frontier that survives that is given up.
                self.targets.block(target);
                self.spin_here().map_or(Decision::Reconsider, Decision::Act)
            }
            Go::Failed(kind, why) => {
                self.targets.block(target);
                self.events.recovery(kind, Some(target), why);
                Decision::Reconsider
            }
        })
    }

    /// No frontier point in reach, and none to take back: revisiting, for the
    /// variants that revisit, else the end.
    pub(super) fn nothing_in_reach(&mut self) -> Decision {
        self.targets.drop_current();
        if self.view.config.variant.revisits() {
            Decision::Switch(Stage::Revisiting, StageReason::ExploredNoMatch)
        } else {
            Decision::Switch(Stage::Done, StageReason::ExploredNotFound)
        }
    }

    /// The frontier point the robot is turning toward, while it is still one of
    /// `points`: a plan made again at each turn in place flips between frontiers of
    /// nearly equal worth, and the robot turns back and forth where it stands (on the
    /// first 20 ROS-map episodes, 12 % of all steps were turns undone within the same
    /// run of turns). Once the robot moves, the plan is made again every step.
    fn frontier_kept_while_turning(&self, points: &[Point2<f64>]) -> Option<Point2<f64>> {
        if !self
            .drive
            .motion
            .last_command()
            .is_some_and(|c| c.turns_in_place())
        {
            return None;
        }
        let Some(Target::Frontier(q)) = self.targets.current() else {
            return None;
        };
        points
            .iter()
            .copied()
            .filter(|p| (p - q).norm() < SAME_POINT_M)
            .min_by(|a, b| (a - q).norm().total_cmp(&(b - q).norm()))
    }

    /// Starts a spin in place unless one was done within a metre of here.
    fn spin_here(&mut self) -> Option<Command> {
        self.spins
            .begin_unless_near(self.view.pose.position(), self.view.config.spin_turns)
            .then(|| self.drive.controller.spin_step())
    }

    /// The frontier point to head for: the best-valued (nearest on ties) for greedy,
    /// the first of the planned order for the long-horizon planner. `values` are the
    /// value map's for greedy, the planner's beliefs ([`crate::FrontierPrior`]) else.
    fn choose_frontier(
        &mut self,
        points: &[Point2<f64>],
        values: &[f64],
        here: Point2<f64>,
    ) -> Result<Option<Point2<f64>>, PolicyError> {
        let config = self.view.config;
        let mut idx: Vec<usize> = (0..points.len()).collect();
        idx.sort_by(|&a, &b| {
            values[b].total_cmp(&values[a]).then(
                (points[a] - here)
                    .norm()
                    .total_cmp(&(points[b] - here).norm()),
            )
        });
        if !config.variant.long_horizon() {
            self.planner
                .order
                .set(idx.first().map(|&i| points[i]).into_iter().collect());
            return Ok(idx.first().map(|&i| points[i]));
        }
        idx.truncate(config.max_frontier_candidates);
        let chosen: Vec<Point2<f64>> = idx.iter().map(|&i| points[i]).collect();
        let beliefs: Vec<f64> = std::iter::once(0.0)
            .chain(idx.iter().map(|&i| values[i]))
            .collect();
        let order = self.planner.plan_order(
            &self.view,
            &mut self.events,
            here,
            &chosen,
            &beliefs,
            config.value_tau,
        )?;
        Ok(order.first().map(|&k| chosen[k]))
    }
}

impl Navigator {
    /// The exploring stage's parts, split off the rest.
    pub(super) fn exploring(&mut self) -> Exploring<'_> {
        let (view, s) = self.split();
        Exploring {
            view,
            value: s.value,
            targets: s.targets,
            spins: s.spins,
            drive: s.drive,
            planner: s.planner,
            events: s.asking.events,
            explored: s.explored,
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Point2;
    use ssmg_map::{CellState, GridSpec};

    use super::*;
    use crate::Pose2;
    use crate::driver::{Action, Velocity};

    /// A corridor 1 m wide seen free from x 0.5 to 7.5 m, unknown past both ends, the
    /// robot at x 5 m, nearer the east end.
    fn corridor() -> Navigator {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 160, 60).unwrap();
        let state = |p: Point2<f64>| {
            let band = (1.0..2.0).contains(&p.y);
            Some(if !band {
                CellState::Occupied
            } else if (0.5..7.5).contains(&p.x) {
                CellState::Free
            } else {
                CellState::Unknown
            })
        };
        Navigator::for_tests(spec, state, Pose2::new(5.0, 1.5, 0.0))
    }

    fn frontier_target(nav: &Navigator) -> Option<Point2<f64>> {
        match nav.sub.targets.current() {
            Some(Target::Frontier(p)) => Some(p),
            _ => None,
        }
    }

    /// A room 2 x 2 m at the west end of a corridor 1 m wide, seen free; unknown past
    /// the room's west and north sides (80 frontier cells) and past the corridor's
    /// east end (20 cells), the robot in the corridor nearer its east end.
    fn room_and_corridor(prior: crate::FrontierPrior) -> Navigator {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 200, 80).unwrap();
        let state = |p: Point2<f64>| {
            let room = (0.5..2.5).contains(&p.x) && (0.5..2.5).contains(&p.y);
            let corridor = (2.5..7.5).contains(&p.x) && (1.0..2.0).contains(&p.y);
            let past_room = (p.x < 0.5 && (0.5..2.5).contains(&p.y))
                || (p.y >= 2.5 && (0.5..2.5).contains(&p.x));
            let past_corridor = p.x >= 7.5 && (1.0..2.0).contains(&p.y);
            Some(if room || corridor {
                CellState::Free
            } else if past_room || past_corridor {
                CellState::Unknown
            } else {
                CellState::Occupied
            })
        };
        let mut nav = Navigator::for_tests(spec, state, Pose2::new(5.5, 1.5, 0.0));
        nav.config.experimental.frontier_prior = prior;
        nav
    }

    #[test]
    fn the_planner_heads_for_the_longer_frontier_where_values_are_equal() {
        use crate::FrontierPrior;
        // Equal values (an empty value map): by the value alone, the nearer east end;
        // weighed by length, the room's edges, four times as long.
        let mut nav = room_and_corridor(FrontierPrior::Value);
        nav.exploring().decide().unwrap();
        let east = frontier_target(&nav).unwrap();
        assert!(east.x > 7.0, "{east:?}");
        let mut nav = room_and_corridor(FrontierPrior::ValueAndLength);
        nav.exploring().decide().unwrap();
        let west = frontier_target(&nav).unwrap();
        assert!(west.x < 3.0, "{west:?}");
        // Greedy variants read the value alone whatever the prior: the nearest on ties.
        let mut nav = room_and_corridor(FrontierPrior::ValueAndLength);
        nav.config.variant = crate::Variant::by_name("value-greedy").unwrap();
        nav.exploring().decide().unwrap();
        assert!(frontier_target(&nav).is_some_and(|p| p.x > 7.0));
    }

    #[test]
    fn a_frontier_the_robot_is_turning_toward_is_kept_until_it_moves() {
        let mut nav = corridor();
        let points = nav.view().frontier_points(&nav.sub.targets);
        let west = points
            .iter()
            .copied()
            .min_by(|a, b| a.x.total_cmp(&b.x))
            .unwrap();
        let east = points
            .iter()
            .copied()
            .max_by(|a, b| a.x.total_cmp(&b.x))
            .unwrap();
        assert!(west.x < 1.0 && east.x > 7.0, "{points:?}");
        // Planned afresh, the nearer end.
        nav.exploring().decide().unwrap();
        assert_eq!(frontier_target(&nav), Some(east));
        // Turning toward the far end (chosen when it was worth more, say): kept.
        nav.sub.targets.head_for(Target::Frontier(west));
        for turn in [
            Command::Discrete(Action::TurnLeft),
            Command::Velocity(Velocity {
                v_mps: 0.0,
                w_radps: -0.5,
            }),
        ] {
            nav.sub.motion.sent(Some(turn), nav.pose);
            nav.exploring().decide().unwrap();
            assert_eq!(frontier_target(&nav), Some(west), "{turn:?}");
        }
        // Once the robot has stepped, planned again.
        nav.sub
            .motion
            .sent(Some(Command::Discrete(Action::Forward)), nav.pose);
        nav.exploring().decide().unwrap();
        assert_eq!(frontier_target(&nav), Some(east));
        // A kept frontier given up is not kept.
        nav.sub.targets.head_for(Target::Frontier(west));
        nav.sub.targets.block(Target::Frontier(west));
        nav.sub
            .motion
            .sent(Some(Command::Discrete(Action::TurnRight)), nav.pose);
        nav.exploring().decide().unwrap();
        assert_eq!(frontier_target(&nav), Some(east));
    }

    // The stage on its parts alone, no navigator built.

    /// Two rooms seen free, walled apart, the robot in the west one: the east room
    /// opens onto unknown space when `east_open`, out of the robot's reach.
    fn two_rooms_parts(east_open: bool) -> super::super::fixture::Parts {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 200, 60).unwrap();
        let state = move |p: Point2<f64>| {
            let band = (0.5..2.5).contains(&p.y);
            Some(if !band || (3.0..5.0).contains(&p.x) {
                CellState::Occupied
            } else if p.x >= 9.0 {
                if east_open {
                    CellState::Unknown
                } else {
                    CellState::Occupied
                }
            } else if p.x < 0.3 {
                CellState::Occupied
            } else {
                CellState::Free
            })
        };
        super::super::fixture::Parts::new(spec, state, Pose2::new(1.5, 1.5, 0.0))
    }

    #[test]
    fn frontiers_only_out_of_reach_ask_for_the_contacts_back_and_change_nothing() {
        let mut parts = two_rooms_parts(true);
        let kept = Target::Frontier(Point2::new(8.9, 1.5));
        parts.targets.head_for(kept);
        parts.explored.insert(0);
        let decision = parts.exploring().decide().unwrap();
        assert_eq!(decision, Decision::ShutIn);
        // The stage leaves the taking back, and what follows it, to the dispatch.
        assert_eq!(parts.targets.current(), Some(kept));
        assert!(parts.explored.contains(&0));
        assert!(parts.events.is_empty());
        // Nothing taken back: the stage goes on without the frontiers.
        assert_eq!(
            parts.exploring().nothing_in_reach(),
            Decision::Switch(Stage::Revisiting, StageReason::ExploredNoMatch)
        );
        assert_eq!(parts.targets.current(), None);
    }

    #[test]
    fn no_frontier_at_all_hands_over_at_once() {
        let mut parts = two_rooms_parts(false);
        assert_eq!(
            parts.exploring().decide().unwrap(),
            Decision::Switch(Stage::Revisiting, StageReason::ExploredNoMatch)
        );
        parts.seen.config.variant = crate::Variant::by_name("value-greedy").unwrap();
        assert_eq!(
            parts.exploring().decide().unwrap(),
            Decision::Switch(Stage::Done, StageReason::ExploredNotFound)
        );
    }

    #[test]
    fn a_frontier_in_reach_is_headed_for_and_the_floor_is_no_longer_explored() {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 160, 60).unwrap();
        let state = |p: Point2<f64>| {
            Some(if !(1.0..2.0).contains(&p.y) {
                CellState::Occupied
            } else if (0.5..7.5).contains(&p.x) {
                CellState::Free
            } else {
                CellState::Unknown
            })
        };
        let mut parts = super::super::fixture::Parts::new(spec, state, Pose2::new(5.0, 1.5, 0.0));
        parts.explored.insert(0);
        let decision = parts.exploring().decide().unwrap();
        assert!(matches!(decision, Decision::Act(_)), "{decision:?}");
        assert!(parts.explored.is_empty());
        assert!(matches!(parts.targets.current(), Some(Target::Frontier(p)) if p.x > 7.0));
        assert_eq!(parts.order.points().len(), 2, "both ends ordered");
    }
}
