//! A control-barrier velocity filter for wheeled bases, solved as a small QP.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{Point2, Vector2};
use ssmg_map::Grid;

use crate::PolicyError;
use crate::driver::{Pose2, Velocity};

/// Parameters of [`SafetyFilter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// The base's radius (a disc).
    pub agent_radius_m: f64,
    /// Extra clearance the barrier keeps beyond the radius.
    pub margin_m: f64,
    /// Fraction of the remaining clearance one control period may use up, in (0, 1]:
    /// the discrete barrier condition `h(next) >= (1 - gamma) h(now)`.
    pub gamma: f64,
    /// The control period the command is held for, seconds.
    pub period_s: f64,
    /// Occupied cells farther than this are ignored.
    pub sense_radius_m: f64,
    /// Top forward speed, m/s (the filter never reverses).
    pub max_speed_mps: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rate_radps: f64,
    /// Weight of turn-rate change against speed change in the objective.
    pub turn_weight: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            agent_radius_m: 0.17,
            margin_m: 0.05,
            gamma: 0.5,
            period_s: 0.25,
            sense_radius_m: 1.5,
            max_speed_mps: 0.5,
            max_turn_rate_radps: 1.0,
            turn_weight: 0.1,
        }
    }
}

/// What the filter did to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterStatus {
    /// The command was safe as given (after clamping to the limits).
    Unchanged,
    /// The QP changed it as little as the barrier allows.
    Adjusted,
    /// No safe forward motion was found (or the solver failed): the base turns in place
    /// at the commanded rate, which cannot bring a disc closer to anything.
    Stopped,
}

/// A filtered command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    /// The command to send.
    pub velocity: Velocity,
    /// What happened.
    pub status: FilterStatus,
    /// Clearance between the base's disc and the nearest occupied cell now, metres
    /// (infinite when none is within the sensing radius).
    pub clearance_m: f64,
}

/// Keeps a unicycle base off known obstacles: the smallest change to a commanded
/// (v, w) such that, for the nearest occupied cell in each direction, the barrier
/// `h = distance - radius - margin` shrinks by at most a fraction `gamma` per control
/// period. The result is then rolled out along its arc and accepted only if the disc
/// never overlaps an occupied cell (or, when it already does, never gets closer);
/// otherwise the base only turns. So it never returns a command that drives into a
/// known obstacle, whatever the QP says.
///
/// ```
/// use ssmg_map::{Cell, Grid, GridSpec};
/// use ssmg_policy::{FilterStatus, Pose2, SafetyConfig, SafetyFilter, Velocity};
/// let spec = GridSpec::new(0.05, [0.0, 0.0], 60, 60)?;
/// let mut occupied = Grid::new(spec, false);
/// for iy in 0..60 { *occupied.get_mut(Cell::new(40, iy)).unwrap() = true; } // a wall at x = 2 m
/// let filter = SafetyFilter::new(SafetyConfig::default())?;
/// let out = filter.filter(&occupied, &Pose2::new(1.7, 1.5, 0.0), Velocity { v_mps: 0.5, w_radps: 0.0 });
/// assert!(out.velocity.v_mps < 0.5);
/// assert_ne!(out.status, FilterStatus::Unchanged);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyFilter {
    config: SafetyConfig,
}

const ROLLOUT_SAMPLES: usize = 8;
const BINS: usize = 36;

impl SafetyFilter {
    /// A filter with checked parameters.
    pub fn new(config: SafetyConfig) -> Result<Self, PolicyError> {
        let c = &config;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let above_zero = "finite and above 0";
        let rules = [
            ("agent_radius_m", pos(c.agent_radius_m), above_zero),
            (
                "margin_m",
                c.margin_m.is_finite() && c.margin_m >= 0.0,
                "finite and at least 0",
            ),
            (
                "gamma",
                c.gamma > 0.0 && c.gamma <= 1.0,
                "above 0 and at most 1",
            ),
            ("period_s", pos(c.period_s), above_zero),
            ("max_speed_mps", pos(c.max_speed_mps), above_zero),
            (
                "max_turn_rate_radps",
                pos(c.max_turn_rate_radps),
                above_zero,
            ),
            ("turn_weight", pos(c.turn_weight), above_zero),
            (
                "sense_radius_m",
                c.sense_radius_m.is_finite()
                    && c.sense_radius_m
                        >= c.agent_radius_m + c.margin_m + c.max_speed_mps * c.period_s,
                "at least agent_radius_m + margin_m + max_speed_mps * period_s",
            ),
        ];
        match rules.into_iter().find(|r| !r.1) {
            Some((field, _, rule)) => Err(PolicyError::InvalidConfig(format!(
                "SafetyConfig::{field} must be {rule}"
            ))),
            None => Ok(Self { config }),
        }
    }

    /// The parameters.
    pub const fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The filtered command for a base at `base_in_world` on a grid of `occupied`
    /// cells (true = occupied; unknown cells are not obstacles to this filter).
    pub fn filter(
        &self,
        occupied: &Grid<bool>,
        base_in_world: &Pose2,
        command: Velocity,
    ) -> Filtered {
        let c = &self.config;
        let clamp_w = |w: f64| {
            if w.is_finite() {
                w.clamp(-c.max_turn_rate_radps, c.max_turn_rate_radps)
            } else {
                0.0
            }
        };
        let stopped = |w: f64, clearance_m: f64| Filtered {
            velocity: Velocity {
                v_mps: 0.0,
                w_radps: clamp_w(w),
            },
            status: FilterStatus::Stopped,
            clearance_m,
        };
        if !base_in_world.is_finite() {
            return stopped(0.0, f64::NAN);
        }
        let p = base_in_world.position();
        let cells = occupied_near(occupied, p, c.sense_radius_m);
        let clearance = clearance_at(&cells, p) - c.agent_radius_m;
        let want = Velocity {
            v_mps: if command.v_mps.is_finite() {
                command.v_mps.clamp(0.0, c.max_speed_mps)
            } else {
                0.0
            },
            w_radps: clamp_w(command.w_radps),
        };
        // The barrier rows: the nearest occupied point in each direction.
        let mut nearest: [Option<(f64, Vector2<f64>)>; BINS] = [None; BINS];
        for q in &cells {
            let closest = closest_point(q, p);
            let d = (p - closest).norm();
            if d < 1e-9 {
                continue;
            }
            let dir = (p - closest) / d;
            let bin = ((((-dir.y).atan2(-dir.x) + std::f64::consts::PI) / std::f64::consts::TAU
                * BINS as f64) as usize)
                .min(BINS - 1);
            if nearest[bin].is_none_or(|(bd, _)| d < bd) {
                nearest[bin] = Some((d, dir));
            }
        }
        let heading = Vector2::new(base_in_world.yaw_rad.cos(), base_in_world.yaw_rad.sin());
        let rows: Vec<(f64, f64)> = nearest
            .iter()
            .flatten()
            .map(|(d, n)| {
                let h = d - c.agent_radius_m - c.margin_m;
                // h + T v (n . u) >= (1 - gamma) h   <=>   -T (n . u) v <= gamma h
                (-c.period_s * n.dot(&heading), c.gamma * h)
            })
            .collect();
        let satisfies = |v: f64| rows.iter().all(|(a, b)| a * v <= b + 1e-12);
        let safe =
            |vel: &Velocity| rollout_safe(&cells, base_in_world, vel, c.period_s, c.agent_radius_m);
        if satisfies(want.v_mps) && safe(&want) {
            return Filtered {
                velocity: want,
                status: FilterStatus::Unchanged,
                clearance_m: clearance,
            };
        }
        match self.solve(&rows, want) {
            Some(v) if safe(&v) => Filtered {
                velocity: v,
                status: FilterStatus::Adjusted,
                clearance_m: clearance,
            },
            _ => stopped(want.w_radps, clearance),
        }
    }

    fn solve(&self, rows: &[(f64, f64)], want: Velocity) -> Option<Velocity> {
        let c = &self.config;
        // x = (v, w); minimise (v - v_c)^2 + lambda (w - w_c)^2.
        let p = CscMatrix::new(
            2,
            2,
            vec![0, 1, 2],
            vec![0, 1],
            vec![2.0, 2.0 * c.turn_weight],
        );
        let q = [-2.0 * want.v_mps, -2.0 * c.turn_weight * want.w_radps];
        // Rows: barrier (on v), v <= vmax, -v <= 0, w <= wmax, -w <= wmax.
        let m = rows.len() + 4;
        let mut v_col: Vec<(usize, f64)> = rows.iter().enumerate().map(|(i, r)| (i, r.0)).collect();
        v_col.push((rows.len(), 1.0));
        v_col.push((rows.len() + 1, -1.0));
        let w_col = [(rows.len() + 2, 1.0), (rows.len() + 3, -1.0)];
        let mut rowval: Vec<usize> = v_col.iter().map(|e| e.0).collect();
        let mut nzval: Vec<f64> = v_col.iter().map(|e| e.1).collect();
        rowval.extend(w_col.iter().map(|e| e.0));
        nzval.extend(w_col.iter().map(|e| e.1));
        let a = CscMatrix::new(m, 2, vec![0, v_col.len(), v_col.len() + 2], rowval, nzval);
        let mut b: Vec<f64> = rows.iter().map(|r| r.1).collect();
        b.extend([
            c.max_speed_mps,
            0.0,
            c.max_turn_rate_radps,
            c.max_turn_rate_radps,
        ]);
        let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(m)];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .build()
            .ok()?;
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
        solver.solve();
        if !matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            return None;
        }
        let x = &solver.solution.x;
        let v = x[0].clamp(0.0, c.max_speed_mps);
        Some(Velocity {
            v_mps: v,
            w_radps: x[1].clamp(-c.max_turn_rate_radps, c.max_turn_rate_radps),
        })
    }
}

/// An occupied cell as its square: lower-left corner and side.
#[derive(Debug, Clone, Copy)]
struct Square {
    min: Point2<f64>,
    side: f64,
}

fn closest_point(s: &Square, p: Point2<f64>) -> Point2<f64> {
    Point2::new(
        p.x.clamp(s.min.x, s.min.x + s.side),
        p.y.clamp(s.min.y, s.min.y + s.side),
    )
}

fn occupied_near(occupied: &Grid<bool>, p: Point2<f64>, radius_m: f64) -> Vec<Square> {
    let spec = occupied.spec();
    let res = spec.resolution_m();
    let o = spec.origin_xy();
    // One cell more than the radius: a square overlaps the disc before its centre is in.
    let half = (radius_m / res).ceil() as usize + 1;
    spec.window_around(p, half)
        .into_iter()
        .flat_map(|w| w.cells())
        .filter(|&cell| occupied.get(cell) == Some(&true))
        .map(|cell| Square {
            min: Point2::new(o[0] + cell.ix as f64 * res, o[1] + cell.iy as f64 * res),
            side: res,
        })
        .collect()
}

/// Distance from a point to the nearest square (infinite when there is none).
fn clearance_at(cells: &[Square], p: Point2<f64>) -> f64 {
    cells
        .iter()
        .map(|s| (p - closest_point(s, p)).norm())
        .fold(f64::INFINITY, f64::min)
}

/// Whether holding `vel` for `period_s` keeps the disc off every square (or, when it
/// already overlaps one, never brings it closer).
fn rollout_safe(
    cells: &[Square],
    start: &Pose2,
    vel: &Velocity,
    period_s: f64,
    radius_m: f64,
) -> bool {
    let floor = clearance_at(cells, start.position()).min(radius_m);
    let dt = period_s / ROLLOUT_SAMPLES as f64;
    let (mut x, mut y, mut th) = (start.x_m, start.y_m, start.yaw_rad);
    for _ in 0..ROLLOUT_SAMPLES {
        // Midpoint heading: exact enough at these step sizes, and cheap.
        let mid = th + vel.w_radps * dt / 2.0;
        x += vel.v_mps * mid.cos() * dt;
        y += vel.v_mps * mid.sin() * dt;
        th += vel.w_radps * dt;
        if clearance_at(cells, Point2::new(x, y)) < floor - 1e-9 {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use ssmg_map::{Cell, GridSpec};

    fn wall_at_x(ix: usize) -> Grid<bool> {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 60, 60).unwrap();
        let mut g = Grid::new(spec, false);
        for iy in 0..60 {
            *g.get_mut(Cell::new(ix, iy)).unwrap() = true;
        }
        g
    }

    #[test]
    fn open_space_leaves_the_command_alone() {
        let f = SafetyFilter::new(SafetyConfig::default()).unwrap();
        let g = wall_at_x(59);
        let cmd = Velocity {
            v_mps: 0.3,
            w_radps: 0.2,
        };
        let out = f.filter(&g, &Pose2::new(0.5, 1.5, 0.0), cmd);
        assert_eq!(out.status, FilterStatus::Unchanged);
        assert_eq!(out.velocity, cmd);
    }

    #[test]
    fn heading_into_a_wall_slows_and_heading_away_does_not() {
        let f = SafetyFilter::new(SafetyConfig::default()).unwrap();
        let g = wall_at_x(40);
        let cmd = Velocity {
            v_mps: 0.5,
            w_radps: 0.0,
        };
        let toward = f.filter(&g, &Pose2::new(1.65, 1.5, 0.0), cmd);
        assert_eq!(toward.status, FilterStatus::Adjusted);
        assert!(toward.velocity.v_mps < 0.5 && toward.velocity.v_mps >= 0.0);
        let away = f.filter(&g, &Pose2::new(1.65, 1.5, std::f64::consts::PI), cmd);
        assert_eq!(away.status, FilterStatus::Unchanged);
    }

    #[test]
    fn bad_commands_and_poses_become_a_stop() {
        let f = SafetyFilter::new(SafetyConfig::default()).unwrap();
        let g = wall_at_x(40);
        let out = f.filter(
            &g,
            &Pose2::new(f64::NAN, 1.0, 0.0),
            Velocity {
                v_mps: 0.5,
                w_radps: 0.0,
            },
        );
        assert_eq!(out.status, FilterStatus::Stopped);
        assert!(out.velocity.v_mps.abs() < 1e-12);
        let out = f.filter(
            &g,
            &Pose2::new(1.0, 1.0, 0.0),
            Velocity {
                v_mps: f64::NAN,
                w_radps: f64::INFINITY,
            },
        );
        assert_eq!(
            out.velocity,
            Velocity {
                v_mps: 0.0,
                w_radps: 0.0
            }
        );
        assert!(
            SafetyFilter::new(SafetyConfig {
                gamma: 0.0,
                ..SafetyConfig::default()
            })
            .is_err()
        );
        assert!(
            SafetyFilter::new(SafetyConfig {
                sense_radius_m: 0.1,
                ..SafetyConfig::default()
            })
            .is_err()
        );
    }
}
