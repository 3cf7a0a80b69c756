//! Motion: one step toward a goal point (A* on the planning mask, a lookahead point the
//! robot can see, the controller), and the progress check that gives a target up when
//! the robot stops getting closer.

use nalgebra::Point2;
use ssmg_plan::{astar, lookahead};

use super::{Navigator, RecoveryDetail, RecoveryKind, cells_in};
use crate::driver::Command;

/// Progress toward one goal point.
#[derive(Debug, Clone, Copy)]
pub(super) struct Progress {
    goal: Point2<f64>,
    best_m: f64,
    since: u32,
}

/// What one step toward a point came to.
pub(super) enum Go {
    /// Send this.
    Command(Command),
    /// The robot is there (or as close as the map lets it plan).
    Reached,
    /// It cannot get there: give the point up.
    Failed(RecoveryKind, RecoveryDetail),
}

/// Goal points this close count as the same one from step to step.
pub(super) const SAME_POINT_M: f64 = 0.5;

/// A robot heading for targets that stays within this distance of one point...
const PINNED_WITHIN_M: f64 = 0.25;

/// ...for this many steps gives its current target up. Twice the 12 turns of a spin
/// and more: looking around is not being pinned. The per-target progress check does
/// not see this when the target alternates from step to step.
const PINNED_STEPS: u32 = 40;

impl Navigator {
    /// One step of waypoint navigation toward a point.
    pub(super) fn go_to(&mut self, goal: Point2<f64>) -> Go {
        let here = self.pose.position();
        if (goal - here).norm() <= self.config.reach_distance_m {
            return Go::Reached;
        }
        if let Some(pinned) = self.pinned(here) {
            return pinned;
        }
        let spec = *self.nav.spec();
        let Some(start) = self.start_cell() else {
            return Go::Failed(RecoveryKind::Unreachable, RecoveryDetail::NoCellNearRobot);
        };
        let Some(end) = spec
            .cell_of(goal)
            .and_then(|c| self.nearest_reachable(c, cells_in(0.5, &spec)))
        else {
            return Go::Failed(RecoveryKind::Unreachable, RecoveryDetail::NoCellNearTarget);
        };
        if start == end {
            return Go::Reached;
        }
        let path = match astar(&self.nav, start, end) {
            Ok(p) => p,
            Err(e) => {
                return Go::Failed(
                    RecoveryKind::Unreachable,
                    RecoveryDetail::NoPath {
                        error: e.to_string(),
                    },
                );
            }
        };
        let p = match self.sub.progress {
            Some(mut p) if (p.goal - goal).norm() < SAME_POINT_M => {
                if path.length_m < p.best_m - self.config.progress_m {
                    p.best_m = path.length_m;
                    p.since = 0;
                } else {
                    p.since += 1;
                }
                p
            }
            _ => Progress {
                goal,
                best_m: path.length_m,
                since: 0,
            },
        };
        if p.since >= self.config.stuck_steps {
            self.sub.progress = None;
            return Go::Failed(
                RecoveryKind::Stuck,
                RecoveryDetail::NoProgress {
                    steps: p.since,
                    left_m: path.length_m,
                },
            );
        }
        self.sub.progress = Some(p);
        let mut points = path.points_in_world;
        // The path starts at the nearest navigable cell; steer from where the robot is.
        points.insert(0, here);
        let la = self.visible_lookahead(&points).unwrap_or(goal);
        self.sub.path = points;
        Go::Command(self.controller.command(&self.pose, la))
    }

    /// Whether the robot has taken [`PINNED_STEPS`] steps toward targets (spins and
    /// other steps do not count) without leaving one point; the watch starts afresh
    /// from where it stands when it has moved away, or has just been found pinned.
    fn pinned(&mut self, here: Point2<f64>) -> Option<Go> {
        match &mut self.sub.moved {
            Some((at, steps)) if (here - *at).norm() < PINNED_WITHIN_M => {
                *steps += 1;
                let steps = *steps;
                (steps >= PINNED_STEPS).then(|| {
                    self.sub.moved = Some((here, 0));
                    self.sub.progress = None;
                    Go::Failed(
                        RecoveryKind::Stuck,
                        RecoveryDetail::Pinned {
                            steps,
                            within_m: PINNED_WITHIN_M,
                        },
                    )
                })
            }
            _ => {
                self.sub.moved = Some((here, 0));
                None
            }
        }
    }

    /// The point `lookahead_m` along the path, pulled back to the farthest path point
    /// the robot can reach in a straight line over navigable cells, so that steering
    /// toward it does not cut a corner into an obstacle.
    fn visible_lookahead(&self, points: &[Point2<f64>]) -> Option<Point2<f64>> {
        let far = lookahead(points, self.config.lookahead_m)?;
        let here = *points.first()?;
        let spec = self.nav.spec();
        let clear = |to: Point2<f64>| {
            let n = ((to - here).norm() / (spec.resolution_m() / 2.0)).ceil() as usize;
            (0..=n).all(|k| {
                let p = here + (to - here) * (k as f64 / n.max(1) as f64);
                // The robot may stand off the navigable mask; its own surroundings pass.
                (p - here).norm() < 0.3 || self.nav.at_point(p) == Some(&true)
            })
        };
        if clear(far) {
            return Some(far);
        }
        let mut travelled = 0.0;
        let mut best = points.get(1).copied();
        for w in points.windows(2) {
            travelled += (w[1] - w[0]).norm();
            if travelled > self.config.lookahead_m {
                break;
            }
            if clear(w[1]) {
                best = Some(w[1]);
            }
        }
        best
    }
}
