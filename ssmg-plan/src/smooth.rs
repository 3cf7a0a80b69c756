//! Path smoothing as a quadratic program, solved by clarabel.
//!
//! Minimise the squared second differences of the points (curvature) plus a small pull
//! toward the original points, keeping the end points fixed and every other point
//! inside an axis-aligned box around its original position. The box's half-width is
//! the point's clearance from the distance transform of the blocked cells, less half a
//! cell diagonal (and a 2 % margin), divided by sqrt(2): the box then lies in a disk of navigable cells,
//! so every smoothed point stays navigable.

use std::collections::BTreeMap;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    SupportedConeT, ZeroConeT,
};
use nalgebra::Point2;
use ssmg_map::Grid;

use crate::PlanError;

/// Parameters of [`smooth_path`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothConfig {
    /// Weight of the pull toward the original points, relative to curvature.
    pub fidelity: f64,
    /// Longer paths are smoothed on every k-th point so at most this many remain.
    pub max_points: usize,
    /// The sparse LDL factorisation the QP solver uses.
    pub ldl: Ldl,
}

impl Default for SmoothConfig {
    fn default() -> Self {
        Self {
            fidelity: 0.01,
            max_points: 400,
            ldl: Ldl::Qdldl,
        }
    }
}

/// Which sparse LDL factorisation Clarabel solves the smoothing QP's KKT systems with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Ldl {
    /// Clarabel's built-in QDLDL (always available).
    #[default]
    Qdldl,
    /// faer's supernodal LDL (Clarabel's `faer-sparse`; this crate's `faer` feature).
    /// Without the feature, smoothing with it is an error.
    Faer,
}

impl Ldl {
    /// Clarabel's name of the method.
    const fn method(self) -> &'static str {
        match self {
            Self::Qdldl => "qdldl",
            Self::Faer => "faer",
        }
    }
}

/// How smoothing ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SmoothStatus {
    /// The QP was solved; the points are the smoothed ones.
    Solved,
    /// Too few points to smooth (fewer than 3); the points are the input.
    Unchanged,
    /// The solver did not succeed; the points are the input (still collision-free).
    SolverFailed(String),
}

/// A smoothed path.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothedPath {
    /// The points.
    pub points_in_world: Vec<Point2<f64>>,
    /// How it ended.
    pub status: SmoothStatus,
}

/// Smooths a path of navigable points (an A* path's cell centres).
// One QP assembled in sequence (objective, constraints, solve, clamp); split up it would
// pass the same half-dozen vectors between helpers.
#[allow(clippy::too_many_lines)]
pub fn smooth_path(
    path: &[Point2<f64>],
    navigable: &Grid<bool>,
    config: &SmoothConfig,
) -> Result<SmoothedPath, PlanError> {
    if !(config.fidelity.is_finite() && config.fidelity > 0.0) {
        return Err(PlanError::invalid(
            "smooth config",
            "fidelity must be finite and above 0",
        ));
    }
    if config.max_points < 3 {
        return Err(PlanError::invalid(
            "smooth config",
            "max_points must be at least 3",
        ));
    }
    if let Some(p) = path.iter().find(|p| !(p.x.is_finite() && p.y.is_finite())) {
        return Err(PlanError::invalid(
            "path",
            format!("point {p:?} is not finite"),
        ));
    }
    // Thin long paths evenly, keeping both ends.
    let step = path.len().div_ceil(config.max_points).max(1);
    let mut pts: Vec<Point2<f64>> = path.iter().step_by(step).copied().collect();
    if let (Some(last), Some(kept)) = (path.last(), pts.last())
        && kept != last
    {
        pts.push(*last);
    }
    let m = pts.len();
    if m < 3 {
        return Ok(SmoothedPath {
            points_in_world: path.to_vec(),
            status: SmoothStatus::Unchanged,
        });
    }
    let spec = navigable.spec();
    let blocked = Grid::from_vec(*spec, navigable.data().iter().map(|&b| !b).collect())
        .map_err(|e| PlanError::invalid("grid", e.to_string()))?;
    let dt = ssmg_map::distance_transform_m(&blocked);
    // Half a cell diagonal, and a strict margin: the QP puts points on box corners,
    // where the disk bound would otherwise be met with equality.
    let half_diag = spec.resolution_m() * (std::f64::consts::FRAC_1_SQRT_2 + 0.02);
    let radius: Vec<f64> = pts
        .iter()
        .map(|p| {
            let clearance = dt.at_point(*p).map_or(0.0, |&d| f64::from(d));
            ((clearance - half_diag).max(0.0) / std::f64::consts::SQRT_2).min(1e3)
        })
        .collect();

    // Variables: x_0..x_{m-1}, y_0..y_{m-1}. P = 2 (D'D + w I) per axis, upper triangle.
    let n = 2 * m;
    let mut p_entries: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    for axis in 0..2 {
        let off = axis * m;
        for k in 1..m - 1 {
            let idx = [k - 1, k, k + 1];
            let c = [1.0, -2.0, 1.0];
            for a in 0..3 {
                for b in 0..3 {
                    let (r, col) = (off + idx[a], off + idx[b]);
                    if r <= col {
                        *p_entries.entry((col, r)).or_default() += 2.0 * c[a] * c[b];
                    }
                }
            }
        }
        for k in 0..m {
            *p_entries.entry((off + k, off + k)).or_default() += 2.0 * config.fidelity;
        }
    }
    let q: Vec<f64> = (0..n)
        .map(|v| -2.0 * config.fidelity * if v < m { pts[v].x } else { pts[v - m].y })
        .collect();
    // Constraints: ends fixed (zero cone), then x <= x0 + r and -x <= -(x0 - r).
    let mut a_entries: BTreeMap<(usize, usize), f64> = BTreeMap::new();
    let mut b = Vec::new();
    let mut row = 0;
    for &(k, axis) in &[(0, 0), (m - 1, 0), (0, 1), (m - 1, 1)] {
        a_entries.insert((axis * m + k, row), 1.0);
        b.push(if axis == 0 { pts[k].x } else { pts[k].y });
        row += 1;
    }
    for axis in 0..2 {
        for k in 1..m - 1 {
            let v = if axis == 0 { pts[k].x } else { pts[k].y };
            a_entries.insert((axis * m + k, row), 1.0);
            b.push(v + radius[k]);
            a_entries.insert((axis * m + k, row + 1), -1.0);
            b.push(-(v - radius[k]));
            row += 2;
        }
    }
    let p_mat = csc(n, n, &p_entries);
    let a_mat = csc(row, n, &a_entries);
    let cones: [SupportedConeT<f64>; 2] = [ZeroConeT(4), NonnegativeConeT(row - 4)];
    if config.ldl == Ldl::Faer && !cfg!(feature = "faer") {
        return Err(PlanError::invalid(
            "ldl",
            "faer's LDL needs ssmg-plan's `faer` feature",
        ));
    }
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .direct_solve_method(config.ldl.method().to_owned())
        .build()
        .map_err(|e| PlanError::invalid("solver settings", format!("{e:?}")))?;
    let mut solver = match DefaultSolver::new(&p_mat, &q, &a_mat, &b, &cones, settings) {
        Ok(s) => s,
        Err(e) => {
            return Ok(SmoothedPath {
                points_in_world: path.to_vec(),
                status: SmoothStatus::SolverFailed(format!("{e:?}")),
            });
        }
    };
    solver.solve();
    let status = solver.solution.status;
    if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
        return Ok(SmoothedPath {
            points_in_world: path.to_vec(),
            status: SmoothStatus::SolverFailed(format!("{status:?}")),
        });
    }
    let x = &solver.solution.x;
    // Interior-point solutions can sit a hair outside a bound; clamp into the boxes.
    let out = (0..m)
        .map(|k| {
            let r = if k == 0 || k == m - 1 { 0.0 } else { radius[k] };
            Point2::new(
                x[k].clamp(pts[k].x - r, pts[k].x + r),
                x[m + k].clamp(pts[k].y - r, pts[k].y + r),
            )
        })
        .collect();
    Ok(SmoothedPath {
        points_in_world: out,
        status: SmoothStatus::Solved,
    })
}

/// A CSC matrix from entries keyed by (column, row), which a `BTreeMap` keeps sorted.
fn csc(rows: usize, cols: usize, entries: &BTreeMap<(usize, usize), f64>) -> CscMatrix<f64> {
    let mut colptr = vec![0usize; cols + 1];
    let mut rowval = Vec::with_capacity(entries.len());
    let mut nzval = Vec::with_capacity(entries.len());
    for (&(c, r), &v) in entries {
        colptr[c + 1] += 1;
        rowval.push(r);
        nzval.push(v);
    }
    for c in 0..cols {
        colptr[c + 1] += colptr[c];
    }
    CscMatrix::new(rows, cols, colptr, rowval, nzval)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ssmg_map::{Cell, GridSpec};

    #[test]
    fn a_staircase_in_open_space_straightens() {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 40, 40).unwrap();
        let nav = Grid::new(spec, true);
        // A zig-zag from (0.55, 0.55) to (3.05, 3.05).
        let mut path = Vec::new();
        for k in 0..25 {
            path.push(spec.cell_center(Cell::new(5 + k, 5 + k)));
            path.push(spec.cell_center(Cell::new(6 + k, 5 + k)));
        }
        let s = smooth_path(&path, &nav, &SmoothConfig::default()).unwrap();
        assert_eq!(s.status, SmoothStatus::Solved);
        let curvature = |p: &[Point2<f64>]| {
            p.windows(3)
                .map(|w| {
                    (w[0] - 2.0 * w[1].coords + w[2].coords)
                        .coords
                        .norm_squared()
                })
                .sum::<f64>()
        };
        assert!(curvature(&s.points_in_world) < 0.1 * curvature(&path));
        assert_eq!(s.points_in_world.first(), path.first());
        assert_eq!(s.points_in_world.last(), path.last());
    }

    #[test]
    fn short_and_bad_input() {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 4, 4).unwrap();
        let nav = Grid::new(spec, true);
        let two = [Point2::new(0.05, 0.05), Point2::new(0.15, 0.05)];
        assert_eq!(
            smooth_path(&two, &nav, &SmoothConfig::default())
                .unwrap()
                .status,
            SmoothStatus::Unchanged
        );
        let bad = [Point2::new(f64::NAN, 0.0); 3];
        assert!(smooth_path(&bad, &nav, &SmoothConfig::default()).is_err());
        assert!(
            smooth_path(
                &two,
                &nav,
                &SmoothConfig {
                    fidelity: 0.0,
                    ..SmoothConfig::default()
                }
            )
            .is_err()
        );
    }
}
