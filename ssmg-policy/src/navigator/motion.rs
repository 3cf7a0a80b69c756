//! Motion: one step toward a goal point (A* on the planning mask, a lookahead point the
//! robot can see, the controller), and the progress check that gives a target up when
//! the robot stops getting closer.

use nalgebra::Point2;
use ssmg_plan::{astar, lookahead};

use super::{Navigator, RecoveryDetail, RecoveryKind, cells_in};
use crate::driver::{Action, Command, wrap_angle};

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

/// Headings this close count as the same one (turns are tens of degrees).
const SAME_YAW_RAD: f64 = 0.1;

/// Where the step toward the lookahead was refused, a step this far off its bearing
/// still makes progress (50°).
const WIDE_HEADING_RAD: f64 = 0.87;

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
        let command = self.controller.command(&self.pose, la);
        Go::Command(around_refused(
            command,
            self.pose.yaw_rad,
            self.pose.bearing_to(la),
            &self.sub.refused_yaws,
        ))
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

/// `command`, unless it repeats a forward step the base refused where the robot
/// stands (at a heading of `refused`, radians; `yaw` the robot's, `bearing` the
/// lookahead's from it): then a turn to the side not tried yet, and at a heading not
/// refused within [`WIDE_HEADING_RAD`] of the lookahead, the step. The discrete step
/// is long and its heading coarse, so a step beside a wall the map shows can clip it
/// where one a turn away passes; repeating it would only count bumps until the cells
/// beside the robot are kept out of plans. With headings on both sides refused too,
/// the command stands (the bumps go on to keep cells out).
fn around_refused(command: Command, yaw: f64, bearing: f64, refused: &[f64]) -> Command {
    if refused.is_empty() {
        return command;
    }
    let off = |r: f64| wrap_angle(r - yaw);
    let is_refused = refused.iter().any(|&r| off(r).abs() < SAME_YAW_RAD);
    match command {
        Command::Discrete(Action::Forward) if is_refused => {
            let tried = |side: f64| {
                refused.iter().any(|&r| {
                    let d = off(r) * side;
                    (SAME_YAW_RAD..=WIDE_HEADING_RAD).contains(&d)
                })
            };
            match (tried(1.0), tried(-1.0)) {
                (true, true) => command,
                (false, true) => Command::Discrete(Action::TurnLeft),
                (false, false) if bearing >= 0.0 => Command::Discrete(Action::TurnLeft),
                (_, false) => Command::Discrete(Action::TurnRight),
            }
        }
        Command::Discrete(Action::TurnLeft | Action::TurnRight)
            if !is_refused && bearing.abs() <= WIDE_HEADING_RAD =>
        {
            Command::Discrete(Action::Forward)
        }
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const FORWARD: Command = Command::Discrete(Action::Forward);
    const LEFT: Command = Command::Discrete(Action::TurnLeft);
    const RIGHT: Command = Command::Discrete(Action::TurnRight);
    const TURN: f64 = std::f64::consts::FRAC_PI_6;

    #[test]
    fn a_refused_step_is_taken_a_turn_away_and_then_the_other_way() {
        // Refused at heading 0 with the lookahead 5 degrees to the left: turn left.
        let b = 5f64.to_radians();
        assert_eq!(around_refused(FORWARD, 0.0, b, &[0.0]), LEFT);
        // A turn later the controller would turn back: step instead.
        assert_eq!(around_refused(RIGHT, TURN, b - TURN, &[0.0]), FORWARD);
        // That step refused too: back past the first heading, to the right.
        assert_eq!(around_refused(RIGHT, TURN, b - TURN, &[0.0, TURN]), RIGHT);
        assert_eq!(around_refused(FORWARD, 0.0, b, &[0.0, TURN]), RIGHT);
        assert_eq!(around_refused(LEFT, -TURN, b + TURN, &[0.0, TURN]), FORWARD);
        // Every heading near the lookahead refused: the step stands, to be bumped.
        assert_eq!(
            around_refused(FORWARD, 0.0, b, &[0.0, TURN, -TURN]),
            FORWARD
        );
    }

    #[test]
    fn a_robot_that_was_not_refused_or_faces_away_keeps_its_command() {
        assert_eq!(around_refused(FORWARD, 0.0, 0.1, &[]), FORWARD);
        assert_eq!(around_refused(LEFT, 0.0, 0.5, &[]), LEFT);
        // The lookahead behind the robot: the turn toward it stands.
        assert_eq!(around_refused(LEFT, TURN, 2.0, &[0.0]), LEFT);
        // Stops and velocities are not discrete steps.
        let stop = Command::Discrete(Action::Stop);
        assert_eq!(around_refused(stop, 0.0, 0.0, &[0.0]), stop);
    }

    proptest! {
        /// A forward step at a refused heading is only sent again when headings on
        /// both sides of it were refused too; nothing changes where none was.
        #[test]
        fn a_refused_heading_is_stepped_again_only_when_both_sides_were_refused(
            yaw in -4.0f64..4.0, bearing in -3.1f64..3.1,
            refused in prop::collection::vec(-4.0f64..4.0, 0..4),
            which in 0usize..3,
        ) {
            let command = [FORWARD, LEFT, RIGHT][which];
            let out = around_refused(command, yaw, bearing, &refused);
            let off: Vec<f64> = refused.iter().map(|&r| wrap_angle(r - yaw)).collect();
            if refused.is_empty() {
                prop_assert_eq!(out, command);
            }
            let here = off.iter().any(|d| d.abs() < SAME_YAW_RAD);
            if out == FORWARD && here {
                let side = |s: f64| off.iter().any(|&d| (SAME_YAW_RAD..=WIDE_HEADING_RAD).contains(&(d * s)));
                prop_assert!(side(1.0) && side(-1.0), "{:?}", off);
            }
            if out != command {
                prop_assert!(!refused.is_empty());
            }
        }
    }
}
