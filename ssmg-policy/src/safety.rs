//! A control-barrier velocity filter for wheeled bases, solved as a small QP.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{Point2, Vector2};
use ssmg_map::{Footprint, Grid, Square};

use crate::PolicyError;
use crate::driver::{Pose2, Velocity};

/// Parameters of [`SafetyFilter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// The base's radius (a disc; [`SafetyFilter::with_footprint`] for any other
    /// outline).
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
    /// at the commanded rate, which cannot bring a disc closer to anything (a polygon
    /// turns only when the turn keeps it clear, else it stands still).
    Stopped,
}

/// A filtered command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    /// The command to send.
    pub velocity: Velocity,
    /// What happened.
    pub status: FilterStatus,
    /// Clearance between the base's outline and the nearest occupied cell now, metres
    /// (infinite when none is within the sensing radius; a disc's may be negative
    /// when it overlaps one, a polygon's is then 0).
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
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyFilter {
    config: SafetyConfig,
    // A polygon outline; `None` for the disc of `config.agent_radius_m`.
    polygon: Option<Footprint>,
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
            None => Ok(Self {
                config,
                polygon: None,
            }),
        }
    }

    /// The filter for a base of `footprint` instead of the disc of
    /// [`SafetyConfig::agent_radius_m`] (a disc footprint sets that radius). The
    /// sensing radius must reach past the circumscribed radius, the margin and one
    /// period's travel.
    pub fn with_footprint(mut self, footprint: Footprint) -> Result<Self, PolicyError> {
        let c = &self.config;
        if c.sense_radius_m
            < footprint.circumscribed_radius_m() + c.margin_m + c.max_speed_mps * c.period_s
        {
            return Err(PolicyError::InvalidConfig(
                "SafetyConfig::sense_radius_m must be at least the footprint's circumscribed radius + margin_m + max_speed_mps * period_s".into(),
            ));
        }
        if footprint.is_disc() {
            let radius = footprint.inscribed_radius_m();
            if radius <= 0.0 {
                return Err(PolicyError::InvalidConfig(
                    "SafetyConfig::agent_radius_m must be finite and above 0".into(),
                ));
            }
            self.config.agent_radius_m = radius;
            self.polygon = None;
        } else {
            self.polygon = Some(footprint);
        }
        Ok(self)
    }

    /// The parameters.
    pub const fn config(&self) -> &SafetyConfig {
        &self.config
    }

    /// The polygon outline the filter keeps clear, `None` for a disc.
    pub const fn polygon(&self) -> Option<&Footprint> {
        self.polygon.as_ref()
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
        let cells = Square::occupied_near(occupied, p, c.sense_radius_m);
        if let Some(polygon) = &self.polygon {
            return self.filter_polygon(polygon, &cells, base_in_world, command);
        }
        let clearance = clearance_at(&cells, p) - c.agent_radius_m;
        let want = self.clamped(command);
        // The barrier rows: the nearest occupied point in each direction.
        let mut nearest: [Option<(f64, Vector2<f64>)>; BINS] = [None; BINS];
        for q in &cells {
            let closest = q.closest_point(p);
            let d = (p - closest).norm();
            if d < 1e-9 {
                continue;
            }
            let dir = (p - closest) / d;
            let bin = direction_bin(dir);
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
        let rows: Vec<(f64, f64, f64)> = rows.into_iter().map(|(a, b)| (a, 0.0, b)).collect();
        match self.solve(&rows, want) {
            Some(v) if safe(&v) => Filtered {
                velocity: v,
                status: FilterStatus::Adjusted,
                clearance_m: clearance,
            },
            _ => stopped(want.w_radps, clearance),
        }
    }

    /// [`Self::filter`] for a polygon outline: a barrier row per direction from the
    /// nearest points of the outline and a cell, where turning moves the outline's
    /// point too; the rollout checks the outline at each sampled pose.
    fn filter_polygon(
        &self,
        polygon: &Footprint,
        cells: &[Square],
        base_in_world: &Pose2,
        command: Velocity,
    ) -> Filtered {
        let c = &self.config;
        let want = self.clamped(command);
        let (p, yaw) = (base_in_world.position(), base_in_world.yaw_rad);
        let clearance = polygon.clearance_m(p, yaw, cells);
        let heading = Vector2::new(yaw.cos(), yaw.sin());
        // Per direction bin: the gap, and its rate per unit of v and of w.
        let mut nearest: [Option<(f64, f64, f64)>; BINS] = [None; BINS];
        for q in cells {
            let Some((on_base, on_cell)) = polygon.closest_points(p, yaw, q) else {
                continue;
            };
            let gap = on_base - on_cell;
            let d = gap.norm();
            if d < 1e-9 {
                continue;
            }
            let n = gap / d;
            // The outline's point moves at v u + w perp(r), r from the turning centre.
            let r = on_base - p;
            let perp = Vector2::new(-r.y, r.x);
            let bin = direction_bin(n);
            if nearest[bin].is_none_or(|(bd, _, _)| d < bd) {
                nearest[bin] = Some((d, n.dot(&heading), n.dot(&perp)));
            }
        }
        let rows: Vec<(f64, f64, f64)> = nearest
            .iter()
            .flatten()
            .map(|&(d, along_v, along_w)| {
                let h = d - c.margin_m;
                (-c.period_s * along_v, -c.period_s * along_w, c.gamma * h)
            })
            .collect();
        let satisfies = |vel: &Velocity| {
            rows.iter()
                .all(|(a, b, h)| a * vel.v_mps + b * vel.w_radps <= h + 1e-12)
        };
        let safe =
            |vel: &Velocity| polygon_rollout_safe(polygon, cells, base_in_world, vel, c.period_s);
        if satisfies(&want) && safe(&want) {
            return Filtered {
                velocity: want,
                status: FilterStatus::Unchanged,
                clearance_m: clearance,
            };
        }
        let velocity = match self.solve(&rows, want) {
            Some(v) if safe(&v) => {
                return Filtered {
                    velocity: v,
                    status: FilterStatus::Adjusted,
                    clearance_m: clearance,
                };
            }
            _ => {
                let turn = Velocity {
                    v_mps: 0.0,
                    w_radps: want.w_radps,
                };
                if safe(&turn) {
                    turn
                } else {
                    Velocity {
                        v_mps: 0.0,
                        w_radps: 0.0,
                    }
                }
            }
        };
        Filtered {
            velocity,
            status: FilterStatus::Stopped,
            clearance_m: clearance,
        }
    }

    /// The command within the limits: forward only, non-finite parts 0.
    fn clamped(&self, command: Velocity) -> Velocity {
        let c = &self.config;
        Velocity {
            v_mps: if command.v_mps.is_finite() {
                command.v_mps.clamp(0.0, c.max_speed_mps)
            } else {
                0.0
            },
            w_radps: if command.w_radps.is_finite() {
                command
                    .w_radps
                    .clamp(-c.max_turn_rate_radps, c.max_turn_rate_radps)
            } else {
                0.0
            },
        }
    }

    /// The least change to `want` that meets the barrier rows `a_v v + a_w w <= b`.
    fn solve(&self, rows: &[(f64, f64, f64)], want: Velocity) -> Option<Velocity> {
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
        // Rows: barrier, v <= vmax, -v <= 0, w <= wmax, -w <= wmax. A disc's rows have
        // no turn-rate term (turning moves no point of a disc), and none is stored.
        let m = rows.len() + 4;
        let mut v_col: Vec<(usize, f64)> = rows.iter().enumerate().map(|(i, r)| (i, r.0)).collect();
        v_col.push((rows.len(), 1.0));
        v_col.push((rows.len() + 1, -1.0));
        let mut w_col: Vec<(usize, f64)> = rows
            .iter()
            .enumerate()
            .filter(|(_, r)| r.1 != 0.0)
            .map(|(i, r)| (i, r.1))
            .collect();
        w_col.extend([(rows.len() + 2, 1.0), (rows.len() + 3, -1.0)]);
        let mut rowval: Vec<usize> = v_col.iter().map(|e| e.0).collect();
        let mut nzval: Vec<f64> = v_col.iter().map(|e| e.1).collect();
        rowval.extend(w_col.iter().map(|e| e.0));
        nzval.extend(w_col.iter().map(|e| e.1));
        let a = CscMatrix::new(
            m,
            2,
            vec![0, v_col.len(), v_col.len() + w_col.len()],
            rowval,
            nzval,
        );
        let mut b: Vec<f64> = rows.iter().map(|r| r.2).collect();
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

/// The barrier's direction bin of a unit vector (from an obstacle toward the base).
fn direction_bin(dir: Vector2<f64>) -> usize {
    ((((-dir.y).atan2(-dir.x) + std::f64::consts::PI) / std::f64::consts::TAU * BINS as f64)
        as usize)
        .min(BINS - 1)
}

/// Whether holding `vel` for `period_s` keeps the outline off every square; when it
/// already touches one, whether it never brings the base's centre closer to any.
fn polygon_rollout_safe(
    polygon: &Footprint,
    cells: &[Square],
    start: &Pose2,
    vel: &Velocity,
    period_s: f64,
) -> bool {
    let touching = polygon.clearance_m(start.position(), start.yaw_rad, cells) <= 0.0;
    let floor = clearance_at(cells, start.position());
    // No point of the outline moves more than `step` between samples, so one at least
    // half that clear at every sample is clear in between (a corner's arc is the
    // longest way any point goes).
    let travel =
        (vel.v_mps.abs() + vel.w_radps.abs() * polygon.circumscribed_radius_m()) * period_s;
    let n = ((travel / 0.01).ceil() as usize).clamp(ROLLOUT_SAMPLES, 64);
    let step = travel / n as f64;
    rolls_out(start, vel, period_s, n, |p, th| {
        if touching {
            clearance_at(cells, p) >= floor - 1e-9
        } else {
            polygon.clearance_m(p, th, cells) > step / 2.0
        }
    })
}

/// Whether `ok` holds at each of `n` poses along holding `vel` for `period_s` from
/// `start` (the unicycle integrated with its midpoint heading: exact enough at these
/// step sizes, and cheap).
fn rolls_out(
    start: &Pose2,
    vel: &Velocity,
    period_s: f64,
    n: usize,
    mut ok: impl FnMut(Point2<f64>, f64) -> bool,
) -> bool {
    let dt = period_s / n as f64;
    let (mut x, mut y, mut th) = (start.x_m, start.y_m, start.yaw_rad);
    for _ in 0..n {
        let mid = th + vel.w_radps * dt / 2.0;
        x += vel.v_mps * mid.cos() * dt;
        y += vel.v_mps * mid.sin() * dt;
        th += vel.w_radps * dt;
        if !ok(Point2::new(x, y), th) {
            return false;
        }
    }
    true
}

/// Distance from a point to the nearest square (infinite when there is none).
fn clearance_at(cells: &[Square], p: Point2<f64>) -> f64 {
    cells
        .iter()
        .map(|s| (p - s.closest_point(p)).norm())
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
    rolls_out(start, vel, period_s, ROLLOUT_SAMPLES, |p, _| {
        clearance_at(cells, p) >= floor - 1e-9
    })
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

    fn rectangle() -> Footprint {
        Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]]).unwrap()
    }

    #[test]
    fn a_rectangle_slows_for_a_wall_its_inscribed_disc_is_far_from() {
        let disc = SafetyFilter::new(SafetyConfig {
            agent_radius_m: 0.2,
            ..SafetyConfig::default()
        })
        .unwrap();
        let rect = SafetyFilter::new(SafetyConfig::default())
            .unwrap()
            .with_footprint(rectangle())
            .unwrap();
        let g = wall_at_x(40);
        let cmd = Velocity {
            v_mps: 0.08,
            w_radps: 0.0,
        };
        // The centre 0.3 m from the wall: the disc of the rectangle's half width has
        // 0.1 m, the rectangle's front 0.05 m, the margin.
        let at = Pose2::new(1.7, 1.5, 0.0);
        assert_eq!(disc.filter(&g, &at, cmd).status, FilterStatus::Unchanged);
        let out = rect.filter(&g, &at, cmd);
        assert_ne!(out.status, FilterStatus::Unchanged);
        assert!(out.velocity.v_mps < 0.04, "{out:?}");
        assert!((out.clearance_m - 0.05).abs() < 1e-3, "{out:?}");
    }

    #[test]
    fn a_rectangle_beside_a_wall_turns_less_than_asked_and_a_disc_as_asked() {
        let rect = SafetyFilter::new(SafetyConfig::default())
            .unwrap()
            .with_footprint(rectangle())
            .unwrap();
        let g = wall_at_x(40);
        // Side-on to the wall, 0.03 m from it: a quarter turn swings a corner 0.12 m
        // closer.
        let at = Pose2::new(2.0 - 0.23, 1.5, std::f64::consts::FRAC_PI_2);
        let turn = Velocity {
            v_mps: 0.0,
            w_radps: 1.0,
        };
        let out = rect.filter(&g, &at, turn);
        assert_ne!(out.status, FilterStatus::Unchanged);
        assert!(out.velocity.w_radps < 0.5, "{out:?}");
        // Away from walls it turns as asked.
        let free = rect.filter(&g, &Pose2::new(1.0, 1.5, 0.0), turn);
        assert_eq!(free.status, FilterStatus::Unchanged);
        // A disc there turns: turning moves no point of a disc.
        let disc = SafetyFilter::new(SafetyConfig::default()).unwrap();
        assert!((disc.filter(&g, &at, turn).velocity.w_radps - 1.0).abs() < 1e-12);
        // A footprint larger than the sensing radius allows is refused.
        let huge =
            Footprint::polygon(&[[2.0, 1.0], [-2.0, 1.0], [-2.0, -1.0], [2.0, -1.0]]).unwrap();
        assert!(
            SafetyFilter::new(SafetyConfig::default())
                .unwrap()
                .with_footprint(huge)
                .is_err()
        );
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
