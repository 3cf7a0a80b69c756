//! Exploring: frontier points the robot can reach, scored from the value map (and, for
//! the long-horizon planner, by each frontier's length if asked, [`crate::FrontierPrior`]),
//! ordered by the planner (the long-horizon one, or the best-valued first for greedy
//! variants), replanned every step. The visit-order planning here serves revisiting
//! too.

use nalgebra::Point2;
use ssmg_map::{CellState, frontiers};
use ssmg_plan::{DistanceMatrix, GeodesicMatrix, Problem, coarsen, nearest_navigable};

use super::motion::{Go, SAME_POINT_M};
use super::{
    Decision, Navigator, RecoveryDetail, RecoveryKind, Stage, StageReason, Target, cells_in,
};
use crate::PolicyError;
use crate::driver::Command;

/// Planning distances use cells this many times larger than the map's.
pub(super) const PLAN_COARSENING: usize = 4;

impl Navigator {
    pub(super) fn explore(&mut self) -> Result<Decision, PolicyError> {
        // Frontier points the robot can reach now.
        let (points, cells, left) = self.reachable_frontier_points();
        if points.is_empty() {
            // Frontier points are left, out of reach: the robot's own bumps may be
            // what shuts it in.
            if left > 0 && self.clear_own_contacts() {
                return Ok(Decision::Reconsider);
            }
            self.sub.target = None;
            return Ok(if self.config.variant.revisits() {
                Decision::Switch(Stage::Revisiting, StageReason::ExploredNoMatch)
            } else {
                Decision::Switch(Stage::Done, StageReason::ExploredNotFound)
            });
        }
        self.floors.explored.remove(&self.floors.floor);
        // Values and a plan only when no target is kept.
        let chosen = if let Some(p) = self.frontier_kept_while_turning(&points) {
            Some(p)
        } else {
            // The greedy variants head for the best value; the planner reads the
            // prior over it.
            let prior = self
                .config
                .variant
                .long_horizon()
                .then_some(self.config.experimental.frontier_prior);
            let tau = self.config.value_tau;
            let values: Vec<f64> = points
                .iter()
                .zip(&cells)
                .map(|(p, &n)| {
                    let v = f64::from(self.sub.value.median_in_disk(*p, 0.5).unwrap_or(0.0));
                    prior.map_or(v, |prior| prior.belief(v, n, tau))
                })
                .collect();
            self.choose_frontier(&points, &values, self.pose.position())?
        };
        let Some(first) = chosen else {
            // Only if the planner's distances disagree with the field above.
            for p in points {
                self.sub.blocked.push(Target::Frontier(p));
            }
            self.recovery(
                RecoveryKind::Unreachable,
                None,
                RecoveryDetail::NoFrontierReached,
            );
            return Ok(Decision::Reconsider);
        };
        let target = Target::Frontier(first);
        self.sub.target = Some(target);
        Ok(match self.go_to(first) {
            Go::Command(c) => Decision::Act(c),
            Go::Reached => {
                // Reached but still a frontier: the camera has not faced it. Look
                // around once here; a frontier that survives that is given up.
                self.sub.blocked.push(target);
                self.spin_here().map_or(Decision::Reconsider, Decision::Act)
            }
            Go::Failed(kind, why) => {
                self.sub.blocked.push(target);
                self.recovery(kind, Some(target), why);
                Decision::Reconsider
            }
        })
    }

    /// The frontier point the robot is turning toward, while it is still one of
    /// `points`: a plan made again at each turn in place flips between frontiers of
    /// nearly equal worth, and the robot turns back and forth where it stands (on the
    /// first 20 ROS-map episodes, 12 % of all steps were turns undone within the same
    /// run of turns). Once the robot moves, the plan is made again every step.
    fn frontier_kept_while_turning(&self, points: &[Point2<f64>]) -> Option<Point2<f64>> {
        if !self
            .sub
            .motion
            .last_command()
            .is_some_and(|c| c.turns_in_place())
        {
            return None;
        }
        let Some(Target::Frontier(q)) = self.sub.target else {
            return None;
        };
        points
            .iter()
            .copied()
            .filter(|p| (p - q).norm() < SAME_POINT_M)
            .min_by(|a, b| (a - q).norm().total_cmp(&(b - q).norm()))
    }

    fn is_blocked_point(&self, p: Point2<f64>) -> bool {
        self.sub
            .blocked
            .iter()
            .any(|t| matches!(t, Target::Frontier(q) if (q - p).norm() < SAME_POINT_M))
    }

    /// The frontier points (with their frontiers' cells) the robot can reach now, and
    /// how many there are in all, out of reach too.
    pub(super) fn reachable_frontier_points(&self) -> (Vec<Point2<f64>>, Vec<usize>, usize) {
        let spec = *self.nav.spec();
        let all = self.sized_frontier_points();
        let left = all.len();
        let (points, cells) = all
            .into_iter()
            .filter(|(p, _)| {
                self.reach()
                    .is_some_and(|r| spec.cell_of(*p).is_some_and(|c| r[c]))
            })
            .unzip();
        (points, cells, left)
    }

    /// Frontier points not given up, each snapped to the navigable mask.
    pub(super) fn frontier_points(&self) -> Vec<Point2<f64>> {
        self.sized_frontier_points()
            .into_iter()
            .map(|(p, _)| p)
            .collect()
    }

    /// [`Self::frontier_points`], each with its frontier's number of cells.
    fn sized_frontier_points(&self) -> Vec<(Point2<f64>, usize)> {
        let spec = *self.nav.spec();
        let snap = cells_in(1.0, &spec);
        frontiers(self.memory.occupancy(), self.config.frontier_min_cells)
            .into_iter()
            .filter_map(|f| {
                let c = nearest_navigable(&self.nav, f.midpoint, snap)?;
                let p = spec.cell_center(c);
                (!self.is_blocked_point(f.midpoint_in_world) && !self.is_blocked_point(p))
                    .then_some((p, f.size()))
            })
            .collect()
    }

    /// The fraction of cells within `radius_m` of the robot that are unknown, cells off
    /// the grid included (a disc of whole-cell offsets around the robot's cell).
    pub(super) fn unknown_fraction_around(&self, radius_m: f64) -> f64 {
        let occ = self.memory.occupancy();
        let spec = occ.spec();
        let here = self.pose.position();
        let Some((cx, cy)) = spec.signed_cell_of(here) else {
            return 1.0;
        };
        let n = (radius_m / spec.resolution_m()).ceil() as i64;
        let (mut unknown, mut all) = (0usize, 0usize);
        for y in cy - n..=cy + n {
            for x in cx - n..=cx + n {
                if ((x - cx).pow(2) + (y - cy).pow(2)) as f64 > (n * n) as f64 {
                    continue;
                }
                all += 1;
                let known = spec
                    .cell_from_signed(x, y)
                    .and_then(|c| occ.state(c))
                    .is_some_and(|s| s != CellState::Unknown);
                unknown += usize::from(!known);
            }
        }
        unknown as f64 / all.max(1) as f64
    }

    /// Starts a spin in place unless one was done within a metre of here.
    fn spin_here(&mut self) -> Option<Command> {
        let here = self.pose.position();
        if !here.x.is_finite() || self.sub.spun_at.iter().any(|p| (p - here).norm() < 1.0) {
            return None;
        }
        self.sub.spun_at.push(here);
        self.sub.pending_turns = self.config.spin_turns.saturating_sub(1);
        Some(self.controller.spin_step())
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
        let mut idx: Vec<usize> = (0..points.len()).collect();
        idx.sort_by(|&a, &b| {
            values[b].total_cmp(&values[a]).then(
                (points[a] - here)
                    .norm()
                    .total_cmp(&(points[b] - here).norm()),
            )
        });
        if !self.config.variant.long_horizon() {
            self.sub.order = idx.first().map(|&i| points[i]).into_iter().collect();
            return Ok(idx.first().map(|&i| points[i]));
        }
        idx.truncate(self.config.max_frontier_candidates);
        let chosen: Vec<Point2<f64>> = idx.iter().map(|&i| points[i]).collect();
        let beliefs: Vec<f64> = std::iter::once(0.0)
            .chain(idx.iter().map(|&i| values[i]))
            .collect();
        Ok(self
            .plan_order(here, &chosen, &beliefs, self.config.value_tau)?
            .first()
            .map(|&k| chosen[k]))
    }

    /// The planner's order over `points` (indices into it) from `here`, over the
    /// reachable ones; `beliefs[0]` is the start's.
    pub(super) fn plan_order(
        &mut self,
        here: Point2<f64>,
        points: &[Point2<f64>],
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Vec<usize>, PolicyError> {
        let spec = *self.nav.spec();
        let start = self.start_cell().map_or(here, |c| spec.cell_center(c));
        let all: Vec<Point2<f64>> = std::iter::once(start)
            .chain(points.iter().copied())
            .collect();
        // Distances between candidates on a 4x coarser copy of the navigable mask: one
        // Dijkstra per candidate on the fine grid costs more than the rest of a step.
        let coarse = match self.reach.as_mut() {
            Some(r) => r.coarse(PLAN_COARSENING).clone(),
            None => coarsen(&self.nav, PLAN_COARSENING),
        };
        // Over the same mask as the last plan (nearly half the plans on the ROS maps,
        // whose distance searches are a fifth of a step), only pairs it did not hold
        // are searched: most often those from the robot's own point.
        let d = match self.sub.plan_distances.take() {
            Some(d) => d.update(coarse, all),
            None => GeodesicMatrix::new(coarse, all),
        };
        let order = self.order_over(d.matrix(), beliefs, tau);
        self.sub.plan_distances = Some(d);
        let order = order?;
        self.sub.order = order.iter().map(|&k| points[k]).collect();
        Ok(order)
    }

    /// The planner's order from node 0 of `m` over the nodes it reaches, as indices
    /// into the nodes after it (`beliefs[0]` is the start's); best belief first if
    /// the planner cannot use the beliefs.
    pub(super) fn order_over(
        &mut self,
        m: &DistanceMatrix,
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Vec<usize>, PolicyError> {
        let reach = m.reachable_from(0);
        if reach.len() <= 1 {
            return Ok(Vec::new());
        }
        // Symmetric already: every `DistanceMatrix` keeps the shorter direction.
        let dense = m.dense(&reach)?;
        let b: Vec<f64> = reach.iter().map(|&i| beliefs[i]).collect();
        let solved = Problem::from_beliefs(0, &dense, &b, tau)
            .and_then(|problem| self.solver.solve(&problem, &self.config.plan_budget));
        Ok(match solved {
            Ok(solution) => solution
                .order
                .iter()
                .skip(1)
                .map(|&k| reach[k] - 1)
                .collect(),
            Err(e) => {
                // Beliefs the planner cannot use (NaN from a model, say): best first.
                self.recovery(
                    RecoveryKind::NoDecision,
                    None,
                    RecoveryDetail::PlannerFailed {
                        error: e.to_string(),
                    },
                );
                let mut idx: Vec<usize> = reach.iter().skip(1).map(|&i| i - 1).collect();
                idx.sort_by(|&a, &c| beliefs[c + 1].total_cmp(&beliefs[a + 1]));
                idx
            }
        })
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
        match nav.sub.target {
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
        nav.explore().unwrap();
        let east = frontier_target(&nav).unwrap();
        assert!(east.x > 7.0, "{east:?}");
        let mut nav = room_and_corridor(FrontierPrior::ValueAndLength);
        nav.explore().unwrap();
        let west = frontier_target(&nav).unwrap();
        assert!(west.x < 3.0, "{west:?}");
        // Greedy variants read the value alone whatever the prior: the nearest on ties.
        let mut nav = room_and_corridor(FrontierPrior::ValueAndLength);
        nav.config.variant = crate::Variant::by_name("value-greedy").unwrap();
        nav.explore().unwrap();
        assert!(frontier_target(&nav).is_some_and(|p| p.x > 7.0));
    }

    #[test]
    fn a_frontier_the_robot_is_turning_toward_is_kept_until_it_moves() {
        let mut nav = corridor();
        let points = nav.frontier_points();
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
        nav.explore().unwrap();
        assert_eq!(frontier_target(&nav), Some(east));
        // Turning toward the far end (chosen when it was worth more, say): kept.
        nav.sub.target = Some(Target::Frontier(west));
        for turn in [
            Command::Discrete(Action::TurnLeft),
            Command::Velocity(Velocity {
                v_mps: 0.0,
                w_radps: -0.5,
            }),
        ] {
            nav.sub.motion.sent(Some(turn), nav.pose);
            nav.explore().unwrap();
            assert_eq!(frontier_target(&nav), Some(west), "{turn:?}");
        }
        // Once the robot has stepped, planned again.
        nav.sub
            .motion
            .sent(Some(Command::Discrete(Action::Forward)), nav.pose);
        nav.explore().unwrap();
        assert_eq!(frontier_target(&nav), Some(east));
        // A kept frontier given up is not kept.
        nav.sub.target = Some(Target::Frontier(west));
        nav.sub.blocked.push(Target::Frontier(west));
        nav.sub
            .motion
            .sent(Some(Command::Discrete(Action::TurnRight)), nav.pose);
        nav.explore().unwrap();
        assert_eq!(frontier_target(&nav), Some(east));
    }
}
