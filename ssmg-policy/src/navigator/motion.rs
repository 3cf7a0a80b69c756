//! Motion: one step toward a goal point (A* on the planning mask, a lookahead point the
//! robot can see, the controller), and the progress check that gives a target up when
//! the robot stops getting closer.

use nalgebra::Point2;
use ssmg_map::CellState;
use ssmg_plan::{FootprintCells, GridPath, PlanError, astar, astar_footprint_near, lookahead};

use super::targets::SAME_POINT_M;
use super::view::View;
use super::{RecoveryDetail, RecoveryKind, cells_in};
use crate::control::Controller;
use crate::driver::{Action, Command, Pose2, Velocity, wrap_angle};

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

/// Back-ups in a row (without a turn between) a base that can reverse takes before it
/// gives backing out up: two metres at a step's length each.
const MAX_BACKUPS: u32 = 8;

/// A robot heading for targets that stays within this distance of one point...
const PINNED_WITHIN_M: f64 = 0.25;

/// ...for this many steps gives its current target up. Twice the 12 turns of a spin
/// and more: looking around is not being pinned. The per-target progress check does
/// not see this when the target alternates from step to step.
const PINNED_STEPS: u32 = 40;

/// The motion history of a subtask: what was last sent from where, the forward steps
/// refused in a row, the progress toward the current goal point, where the robot last
/// moved away from, and the path it follows.
#[derive(Debug, Clone, Default)]
pub(super) struct MotionHistory {
    last_command: Option<Command>,
    last_pose: Option<Pose2>,
    /// The headings (radians) of the forward steps blocked in a row at one place
    /// (turns do not break the row); how many is the count of bumps in a row.
    refused_yaws: Vec<f64>,
    /// The turns in place refused where the robot stands, with the heading each was
    /// refused at (a base that is not a disc cannot turn everywhere); a move clears
    /// them, a turn does not (turning back would ask the same again).
    refused_turns: Vec<(Action, f64)>,
    /// The way round the robot turns, since a refused turn, until it moves: turning
    /// back and forth between a refused heading and the last one would never end.
    turning_round: Option<Action>,
    /// Back-ups since the base last turned: one back-up seldom leaves a corridor too
    /// narrow to turn in, and stepping forward again from there wedges it again.
    backups: u32,
    progress: Option<Progress>,
    /// Where the robot last moved a step's length away from, and how many steps
    /// toward targets it has taken since.
    moved: Option<(Point2<f64>, u32)>,
    path: Vec<Point2<f64>>,
}

impl MotionHistory {
    /// `command` (`None`: a link taken, no command) was sent from `pose`.
    pub(super) const fn sent(&mut self, command: Option<Command>, pose: Pose2) {
        self.last_command = command;
        self.last_pose = Some(pose);
    }

    /// The last command sent in this subtask.
    pub(super) const fn last_command(&self) -> Option<Command> {
        self.last_command
    }

    /// The robot is at `now` after the last command: whether it was a forward step
    /// that did not move it (a bump), and if so how many in a row at this place. A
    /// move (or a pose that is not finite) ends the row; a turn keeps it (bump, turn
    /// away and back, bump is two in a row).
    pub(super) fn bumped(&mut self, now: Pose2) -> Option<u32> {
        let Some(before) = self.last_pose else {
            self.moved_off();
            return None;
        };
        if !(now.is_finite() && before.is_finite())
            || (now.position() - before.position()).norm() > 0.02
        {
            self.moved_off();
            return None;
        }
        if let Some(Command::Discrete(turn @ (Action::TurnLeft | Action::TurnRight))) =
            self.last_command
        {
            if wrap_angle(now.yaw_rad - before.yaw_rad).abs() >= 1e-6 {
                self.backups = 0;
            } else if !self.turn_refused(turn, before.yaw_rad) {
                self.refused_turns.push((turn, before.yaw_rad));
            }
        }
        if self.last_command != Some(Command::Discrete(Action::Forward)) {
            return None;
        }
        self.refused_yaws.push(before.yaw_rad);
        Some(u32::try_from(self.refused_yaws.len()).unwrap_or(u32::MAX))
    }

    /// The robot moved away: what was refused where it stood no longer holds.
    fn moved_off(&mut self) {
        self.refused_yaws.clear();
        self.refused_turns.clear();
        self.turning_round = None;
    }

    /// The headings of the forward steps refused in a row here.
    fn refused_yaws(&self) -> &[f64] {
        &self.refused_yaws
    }

    /// Whether `turn` was refused here at heading `yaw_rad`.
    fn turn_refused(&self, turn: Action, yaw_rad: f64) -> bool {
        self.refused_turns
            .iter()
            .any(|&(t, y)| t == turn && wrap_angle(y - yaw_rad).abs() < SAME_YAW_RAD)
    }

    /// Whether the base, at heading `yaw_rad`, was refused a forward step and both
    /// turns where it stands: only backing up gets it out.
    fn wedged(&self, yaw_rad: f64) -> bool {
        self.forward_refused(yaw_rad)
            && self.turn_refused(Action::TurnLeft, yaw_rad)
            && self.turn_refused(Action::TurnRight, yaw_rad)
    }

    /// Whether the base should back up (again) rather than send `command` at heading
    /// `yaw_rad`: it is wedged, or it backed up and has not turned since and
    /// `command` is a turn refused here. At most [`MAX_BACKUPS`] in a row.
    fn backs_up(&self, command: Command, yaw_rad: f64) -> bool {
        let refused_turn = matches!(
            command,
            Command::Discrete(turn @ (Action::TurnLeft | Action::TurnRight))
                if self.turn_refused(turn, yaw_rad)
        );
        self.backups < MAX_BACKUPS && (self.wedged(yaw_rad) || (self.backups > 0 && refused_turn))
    }

    /// A back-up was sent.
    const fn backed_up(&mut self) {
        self.backups += 1;
    }

    /// Whether a forward step was refused here at heading `yaw_rad`.
    fn forward_refused(&self, yaw_rad: f64) -> bool {
        self.refused_yaws
            .iter()
            .any(|&r| wrap_angle(r - yaw_rad).abs() < SAME_YAW_RAD)
    }

    /// `command`, or for a turn the base refused here at heading `yaw_rad`, the other
    /// turn when that was not refused: a spin or a turn to face a point looks around
    /// either way (a disc never gets here).
    pub(super) fn the_other_way_if_refused(&self, command: Command, yaw_rad: f64) -> Command {
        match command {
            Command::Discrete(turn @ (Action::TurnLeft | Action::TurnRight))
                if self.turn_refused(turn, yaw_rad) =>
            {
                let other = opposite(turn);
                if self.turn_refused(other, yaw_rad) {
                    command
                } else {
                    Command::Discrete(other)
                }
            }
            other => other,
        }
    }

    /// `command` for a robot at heading `yaw_rad`, unless it is a turn the base
    /// refused here at that heading (a base that is not a disc cannot turn
    /// everywhere; a disc never gets here). Then a forward step, when none was refused
    /// at this heading (where it can turn may be a step on); else the other turn, kept
    /// to from then on until the robot moves, so that it turns the long way round
    /// rather than back to where it was refused; with that refused too, the forward
    /// step (its bumps keep the cells out of plans).
    fn around_refused_turns(&mut self, command: Command, yaw_rad: f64) -> Command {
        let Command::Discrete(turn @ (Action::TurnLeft | Action::TurnRight)) = command else {
            return command;
        };
        let turn = self.turning_round.unwrap_or(turn);
        if !self.turn_refused(turn, yaw_rad) {
            return Command::Discrete(turn);
        }
        let other = opposite(turn);
        if self.forward_refused(yaw_rad) && !self.turn_refused(other, yaw_rad) {
            self.turning_round = Some(other);
            Command::Discrete(other)
        } else {
            Command::Discrete(Action::Forward)
        }
    }

    /// Progress toward the goal point is watched afresh.
    pub(super) const fn forget_progress(&mut self) {
        self.progress = None;
    }

    /// A path of `length_m` to `goal` was found: `Err(steps)` when it has not got
    /// `progress_m` shorter for `stuck_steps` steps (the watch starts afresh), a goal
    /// point that moved less than [`SAME_POINT_M`] counting as the same.
    fn progress(
        &mut self,
        goal: Point2<f64>,
        length_m: f64,
        progress_m: f64,
        stuck_steps: u32,
    ) -> Result<(), u32> {
        let p = match self.progress {
            Some(mut p) if (p.goal - goal).norm() < SAME_POINT_M => {
                if length_m < p.best_m - progress_m {
                    p.best_m = length_m;
                    p.since = 0;
                } else {
                    p.since += 1;
                }
                p
            }
            _ => Progress {
                goal,
                best_m: length_m,
                since: 0,
            },
        };
        if p.since >= stuck_steps {
            self.progress = None;
            return Err(p.since);
        }
        self.progress = Some(p);
        Ok(())
    }

    /// One step toward targets from `here`: the steps taken within
    /// [`PINNED_WITHIN_M`] of one point when they reach [`PINNED_STEPS`] (the watch
    /// and the progress start afresh), else `None`.
    fn pinned(&mut self, here: Point2<f64>) -> Option<u32> {
        match &mut self.moved {
            Some((at, steps)) if (here - *at).norm() < PINNED_WITHIN_M => {
                *steps += 1;
                let steps = *steps;
                (steps >= PINNED_STEPS).then(|| {
                    self.moved = Some((here, 0));
                    self.progress = None;
                    steps
                })
            }
            _ => {
                self.moved = Some((here, 0));
                None
            }
        }
    }

    /// The path last followed, world frame.
    pub(super) fn path(&self) -> &[Point2<f64>] {
        &self.path
    }
}

/// The means to move: the motion history, the controller, a polygon footprint's
/// cells per heading. Every stage that heads for a point drives through it
/// ([`Self::go_to`]), reading the rest from a [`View`].
pub(super) struct Drive<'a> {
    pub(super) motion: &'a mut MotionHistory,
    pub(super) controller: &'a mut (dyn Controller + Send),
    /// Built at the first plan for a polygon; `None` for a disc.
    pub(super) footprint_cells: &'a mut Option<FootprintCells>,
}

impl Drive<'_> {
    /// One step of waypoint navigation toward a point.
    pub(super) fn go_to(&mut self, view: &View, goal: Point2<f64>) -> Go {
        let here = view.pose.position();
        if (goal - here).norm() <= view.config.reach_distance_m {
            return Go::Reached;
        }
        if let Some(pinned) = self.pinned(here) {
            return pinned;
        }
        let spec = *view.nav.spec();
        let Some(start) = view.start_cell() else {
            return Go::Failed(RecoveryKind::Unreachable, RecoveryDetail::NoCellNearRobot);
        };
        let Some(end) = spec
            .cell_of(goal)
            .and_then(|c| view.nearest_reachable(c, cells_in(0.5, &spec)))
        else {
            return Go::Failed(RecoveryKind::Unreachable, RecoveryDetail::NoCellNearTarget);
        };
        if start == end {
            return Go::Reached;
        }
        let path = match self.plan_path(view, start, end) {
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
        if path.cells.len() < 2 {
            // Where a base that is not a disc stands is as near as it fits.
            return Go::Reached;
        }
        let (progress_m, stuck_steps) = (view.config.progress_m, view.config.stuck_steps);
        if let Err(steps) = self
            .motion
            .progress(goal, path.length_m, progress_m, stuck_steps)
        {
            return Go::Failed(
                RecoveryKind::Stuck,
                RecoveryDetail::NoProgress {
                    steps,
                    left_m: path.length_m,
                },
            );
        }
        let mut points = path.points_in_world;
        // The path starts at the nearest navigable cell; steer from where the robot is.
        points.insert(0, here);
        let la = view.visible_lookahead(&points).unwrap_or(goal);
        self.motion.path = points;
        let command = self.controller.command(&view.pose, la);
        let command = around_refused(
            command,
            view.pose.yaw_rad,
            view.pose.bearing_to(la),
            self.motion.refused_yaws(),
        );
        let yaw = view.pose.yaw_rad;
        if view.config.backup_speed_mps > 0.0 && self.motion.backs_up(command, yaw) {
            self.motion.backed_up();
            return Go::Command(Command::Velocity(Velocity {
                v_mps: -view.config.backup_speed_mps,
                w_radps: 0.0,
            }));
        }
        Go::Command(self.motion.around_refused_turns(command, yaw))
    }

    /// The shortest path over the planning mask; for a footprint that is not a disc,
    /// one along which its whole outline, and each turn in place, stays off occupied
    /// cells, to the goal or as near it as the outline fits ([`astar_footprint_near`]).
    fn plan_path(
        &mut self,
        view: &View,
        start: ssmg_map::Cell,
        end: ssmg_map::Cell,
    ) -> Result<GridPath, PlanError> {
        let occ = view.memory.occupancy();
        let footprint = occ.footprint();
        if footprint.is_disc() {
            return astar(view.nav, start, end);
        }
        let res = occ.spec().resolution_m();
        if self
            .footprint_cells
            .as_ref()
            .is_none_or(|c| c.resolution_m().to_bits() != res.to_bits())
        {
            // The weight was checked with the configuration; a bad one plans shortest.
            let cells = FootprintCells::new(footprint, res);
            *self.footprint_cells = Some(
                cells
                    .clone()
                    .with_inflation_weight(view.config.inflation_weight)
                    .unwrap_or(cells),
            );
        }
        let occupied = occ.mask_of(CellState::Occupied);
        match self.footprint_cells.as_ref() {
            // A base that cannot stand on the point may end as near as it fits: the
            // point counts as reached that close.
            Some(cells) => astar_footprint_near(
                view.nav,
                &occupied,
                cells,
                start,
                end,
                view.config.reach_distance_m,
            ),
            None => astar(view.nav, start, end),
        }
    }

    /// Whether the robot has taken [`PINNED_STEPS`] steps toward targets (spins and
    /// other steps do not count) without leaving one point; the watch starts afresh
    /// from where it stands when it has moved away, or has just been found pinned.
    fn pinned(&mut self, here: Point2<f64>) -> Option<Go> {
        self.motion.pinned(here).map(|steps| {
            Go::Failed(
                RecoveryKind::Stuck,
                RecoveryDetail::Pinned {
                    steps,
                    within_m: PINNED_WITHIN_M,
                },
            )
        })
    }
}

impl View<'_> {
    /// The point `lookahead_m` along the path, pulled back to the farthest path point
    /// the robot can reach in a straight line over navigable cells, so that steering
    /// toward it does not cut a corner into an obstacle.
    pub(super) fn visible_lookahead(&self, points: &[Point2<f64>]) -> Option<Point2<f64>> {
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

/// The turn the other way (any other action as it is).
const fn opposite(turn: Action) -> Action {
    match turn {
        Action::TurnLeft => Action::TurnRight,
        Action::TurnRight => Action::TurnLeft,
        other => other,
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

    // The motion history on its own.

    fn pose(x_m: f64, yaw_rad: f64) -> Pose2 {
        Pose2 {
            x_m,
            y_m: 0.0,
            yaw_rad,
        }
    }

    #[test]
    fn a_turn_refused_here_is_not_asked_again_until_the_robot_moves() {
        let mut m = MotionHistory::default();
        // Nothing refused: commands pass.
        assert_eq!(m.around_refused_turns(LEFT, 0.0), LEFT);
        assert!(!m.wedged(0.0));
        // A left turn that left the pose as it was: a forward step first (where the
        // base can turn may be a step on).
        m.sent(Some(LEFT), pose(0.0, 0.0));
        assert_eq!(m.bumped(pose(0.0, 0.0)), None, "a refused turn is no bump");
        assert_eq!(m.around_refused_turns(LEFT, 0.0), FORWARD);
        assert_eq!(m.around_refused_turns(RIGHT, 0.0), RIGHT);
        assert_eq!(m.around_refused_turns(FORWARD, 0.0), FORWARD);
        // At another heading the left turn was not refused.
        assert_eq!(m.around_refused_turns(LEFT, TURN), LEFT);
        // The step refused too: the right turn, kept to until the robot moves.
        m.sent(Some(FORWARD), pose(0.0, 0.0));
        assert_eq!(m.bumped(pose(0.0, 0.0)), Some(1));
        assert_eq!(m.around_refused_turns(LEFT, 0.0), RIGHT);
        assert!(!m.wedged(0.0));
        // Right done: at the next heading the controller asks left again (back to where
        // it was refused); the robot goes on round to the right instead.
        m.sent(Some(RIGHT), pose(0.0, 0.0));
        m.bumped(pose(0.0, -TURN));
        assert_eq!(m.around_refused_turns(LEFT, -TURN), RIGHT);
        // A spin refused at a heading turns the other way.
        assert_eq!(m.the_other_way_if_refused(LEFT, 0.0), RIGHT);
        assert_eq!(m.the_other_way_if_refused(LEFT, -TURN), LEFT);
        // A move forgets all of it.
        m.sent(Some(FORWARD), pose(0.0, -TURN));
        m.bumped(pose(0.25, -TURN));
        assert_eq!(m.around_refused_turns(LEFT, 0.0), LEFT);
        assert_eq!(m.the_other_way_if_refused(LEFT, 0.0), LEFT);
    }

    #[test]
    fn regression_a_rectangle_turned_back_and_forth_between_a_refused_heading_and_the_last() {
        // Traced in the simulator: refused left at 93 degrees, the navigator turned right
        // to 63, the controller asked left again (allowed there), and at 93 left was
        // refused again, until the step budget ran out. The refused turn is kept with
        // its heading, and a forward step is tried before turning back.
        let mut m = MotionHistory::default();
        let (here, there) = (1.62, 1.62 - TURN);
        m.sent(Some(LEFT), pose(0.0, here));
        m.bumped(pose(0.0, here));
        let first = m.around_refused_turns(LEFT, here);
        assert_eq!(first, FORWARD);
        // Had it turned right instead, the left turn at `here` would still be known.
        m.sent(Some(RIGHT), pose(0.0, here));
        m.bumped(pose(0.0, there));
        m.sent(Some(LEFT), pose(0.0, there));
        m.bumped(pose(0.0, here));
        assert!(m.turn_refused(Action::TurnLeft, here));
        assert_ne!(m.around_refused_turns(LEFT, here), LEFT);
    }

    #[test]
    fn regression_a_rectangle_backed_up_once_and_stepped_back_into_the_wedge() {
        // Traced in the simulator: in a corridor too narrow to turn in, the base backed
        // up a step, was refused its turn there, stepped forward (nothing was refused at
        // the new place) and was wedged again, for the rest of the budget.
        let mut m = MotionHistory::default();
        for c in [LEFT, FORWARD, RIGHT] {
            m.sent(Some(c), pose(0.0, 0.0));
            m.bumped(pose(0.0, 0.0));
        }
        assert!(m.backs_up(LEFT, 0.0), "wedged");
        // Backed up: one step back, nothing refused there yet, the turn is tried.
        let back = Command::Velocity(Velocity {
            v_mps: -1.0,
            w_radps: 0.0,
        });
        m.backed_up();
        m.sent(Some(back), pose(0.0, 0.0));
        m.bumped(pose(-0.25, 0.0));
        assert!(!m.backs_up(LEFT, 0.0));
        // The turn refused there too: back up again rather than step forward.
        m.sent(Some(LEFT), pose(-0.25, 0.0));
        m.bumped(pose(-0.25, 0.0));
        assert!(m.backs_up(LEFT, 0.0));
        assert!(
            !m.backs_up(FORWARD, 0.0),
            "only a refused turn backs out further"
        );
        // A turn that turns ends the backing out.
        m.backed_up();
        m.sent(Some(back), pose(-0.25, 0.0));
        m.bumped(pose(-0.5, 0.0));
        m.sent(Some(LEFT), pose(-0.5, 0.0));
        m.bumped(pose(-0.5, TURN));
        m.sent(Some(RIGHT), pose(-0.5, TURN));
        m.bumped(pose(-0.5, TURN));
        assert!(
            !m.backs_up(RIGHT, TURN),
            "it turned since it last backed up"
        );
    }

    #[test]
    fn backing_out_gives_up_after_max_backups_in_a_row() {
        let mut m = MotionHistory::default();
        for k in 0..=MAX_BACKUPS {
            let x = -0.25 * f64::from(k);
            m.sent(Some(LEFT), pose(x, 0.0));
            m.bumped(pose(x, 0.0));
            if k == 0 {
                for c in [FORWARD, RIGHT] {
                    m.sent(Some(c), pose(x, 0.0));
                    m.bumped(pose(x, 0.0));
                }
            }
            assert_eq!(m.backs_up(LEFT, 0.0), k < MAX_BACKUPS, "after {k} back-ups");
            m.backed_up();
            m.sent(
                Some(Command::Velocity(Velocity {
                    v_mps: -1.0,
                    w_radps: 0.0,
                })),
                pose(x, 0.0),
            );
            m.bumped(pose(x - 0.25, 0.0));
        }
    }

    #[test]
    fn a_base_refused_both_turns_and_the_step_is_wedged_until_it_moves() {
        let mut m = MotionHistory::default();
        for c in [LEFT, FORWARD, RIGHT] {
            assert!(!m.wedged(0.0));
            m.sent(Some(c), pose(0.0, 0.0));
            m.bumped(pose(0.0, 0.0));
        }
        assert!(m.wedged(0.0));
        assert!(!m.wedged(TURN), "at another heading it was not refused");
        // With everything refused the command is the step (its bumps keep cells out).
        assert_eq!(m.around_refused_turns(LEFT, 0.0), FORWARD);
        // A back-up moved it: nothing holds any more.
        m.sent(
            Some(Command::Velocity(Velocity {
                v_mps: -0.5,
                w_radps: 0.0,
            })),
            pose(0.0, 0.0),
        );
        m.bumped(pose(-0.12, 0.0));
        assert!(!m.wedged(0.0));
    }

    /// A corridor 1 m wide and 7 m long seen free, the robot at x = 5 m facing east.
    fn corridor_navigator(backup_speed_mps: f64) -> super::super::Navigator {
        let spec = ssmg_map::GridSpec::new(0.05, [0.0, 0.0], 160, 60).unwrap();
        let state = |p: Point2<f64>| {
            Some(if (1.0..2.0).contains(&p.y) && (0.5..7.5).contains(&p.x) {
                CellState::Free
            } else {
                CellState::Occupied
            })
        };
        let mut nav = super::super::Navigator::for_tests(spec, state, Pose2::new(5.0, 1.5, 0.0));
        nav.config.backup_speed_mps = backup_speed_mps;
        nav
    }

    /// One step toward `goal`, as a stage drives.
    fn go_to(nav: &mut super::super::Navigator, goal: Point2<f64>) -> Go {
        let (view, mut split) = nav.split();
        split.drive.go_to(&view, goal)
    }

    #[test]
    fn a_wedged_base_backs_up_when_it_can_and_steps_when_it_cannot() {
        for speed in [0.0, 0.4] {
            let mut nav = corridor_navigator(speed);
            let here = nav.pose;
            // Nothing refused: toward a point ahead, a step.
            let ahead = Point2::new(6.5, 1.5);
            assert!(matches!(go_to(&mut nav, ahead), Go::Command(FORWARD)));
            // Both turns and the step refused where it stands.
            for c in [LEFT, RIGHT, FORWARD] {
                nav.sub.motion.sent(Some(c), here);
                nav.sub.motion.bumped(here);
            }
            let Go::Command(command) = go_to(&mut nav, ahead) else {
                panic!("the point is reachable");
            };
            if speed > 0.0 {
                assert_eq!(
                    command,
                    Command::Velocity(Velocity {
                        v_mps: -speed,
                        w_radps: 0.0,
                    })
                );
            } else {
                assert_eq!(command, FORWARD, "a base that cannot reverse keeps trying");
            }
        }
    }

    #[test]
    fn bumps_count_in_a_row_through_turns_and_a_move_ends_the_row() {
        let mut m = MotionHistory::default();
        assert_eq!(m.bumped(pose(0.0, 0.0)), None, "nothing sent yet");
        m.sent(Some(FORWARD), pose(0.0, 0.0));
        assert_eq!(m.bumped(pose(0.0, 0.0)), Some(1));
        m.sent(Some(LEFT), pose(0.0, 0.0));
        assert_eq!(m.bumped(pose(0.0, TURN)), None, "a turn is no bump");
        m.sent(Some(FORWARD), pose(0.0, TURN));
        assert_eq!(m.bumped(pose(0.0, TURN)), Some(2), "a turn keeps the row");
        assert_eq!(m.refused_yaws(), &[0.0, TURN]);
        m.sent(Some(FORWARD), pose(0.0, TURN));
        assert_eq!(m.bumped(pose(0.25, TURN)), None, "it moved");
        assert!(m.refused_yaws().is_empty());
        m.sent(Some(FORWARD), pose(0.25, TURN));
        assert_eq!(m.bumped(pose(f64::NAN, TURN)), None);
        assert!(m.refused_yaws().is_empty());
    }

    #[test]
    fn progress_is_watched_per_goal_point_and_gives_up_after_stuck_steps() {
        let mut m = MotionHistory::default();
        let goal = Point2::new(5.0, 0.0);
        assert_eq!(m.progress(goal, 5.0, 0.1, 3), Ok(()));
        assert_eq!(
            m.progress(goal, 4.95, 0.1, 3),
            Ok(()),
            "not 0.1 m closer: 1"
        );
        assert_eq!(m.progress(goal, 4.8, 0.1, 3), Ok(()), "closer: afresh");
        assert_eq!(m.progress(goal, 4.8, 0.1, 3), Ok(()));
        assert_eq!(m.progress(goal, 4.8, 0.1, 3), Ok(()));
        assert_eq!(m.progress(goal, 4.8, 0.1, 3), Err(3));
        assert_eq!(
            m.progress(goal, 4.8, 0.1, 3),
            Ok(()),
            "the watch starts afresh"
        );
        // Another goal point is watched afresh; a point moved a little is the same one.
        let mut m = MotionHistory::default();
        for _ in 0..3 {
            assert_eq!(m.progress(goal, 5.0, 0.1, 3), Ok(()));
        }
        assert_eq!(m.progress(Point2::new(5.0, 2.0), 5.0, 0.1, 3), Ok(()));
        assert_eq!(m.progress(Point2::new(5.0, 2.1), 5.0, 0.1, 3), Ok(()));
        m.forget_progress();
        assert_eq!(m.progress(Point2::new(5.0, 2.1), 5.0, 0.1, 1), Ok(()));
    }

    #[test]
    fn a_robot_is_pinned_after_steps_within_a_small_circle() {
        let mut m = MotionHistory::default();
        let here = Point2::new(1.0, 1.0);
        assert_eq!(m.pinned(here), None);
        for _ in 1..PINNED_STEPS {
            assert_eq!(m.pinned(here + nalgebra::Vector2::new(0.1, 0.0)), None);
        }
        assert_eq!(m.pinned(here), Some(PINNED_STEPS));
        assert_eq!(m.pinned(here), None, "the watch starts afresh");
        assert_eq!(m.pinned(here + nalgebra::Vector2::new(1.0, 0.0)), None);
    }

    proptest! {
        #[test]
        fn the_bump_count_is_the_forward_steps_refused_since_the_robot_last_moved(
            steps in prop::collection::vec((0u8..3, proptest::bool::ANY), 0..40),
        ) {
            let mut m = MotionHistory::default();
            let mut at = pose(0.0, 0.0);
            let mut row = 0u32;
            let mut started = false;
            for (kind, moves) in steps {
                let command = [FORWARD, LEFT, RIGHT][usize::from(kind)];
                m.sent(Some(command), at);
                let moved = moves && kind == 0;
                if moved {
                    at.x_m += 0.25;
                } else if kind == 1 {
                    at.yaw_rad += TURN;
                } else if kind == 2 {
                    at.yaw_rad -= TURN;
                }
                let got = m.bumped(at);
                if moved {
                    row = 0;
                    prop_assert_eq!(got, None);
                } else if kind == 0 {
                    row += 1;
                    prop_assert_eq!(got, Some(row));
                } else {
                    prop_assert_eq!(got, None);
                }
                started = true;
            }
            prop_assert!(!started || m.refused_yaws().len() == row as usize);
        }
    }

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
