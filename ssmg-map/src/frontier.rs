//! Frontiers: explored free cells next to unknown space, grouped into connected
//! frontiers with a waypoint each.

use std::collections::VecDeque;

use nalgebra::Point2;

use crate::mask::NEIGHBOURS_8;
use crate::{Cell, CellRect, GridSpec, OccupancyGrid};

/// One connected frontier.
#[derive(Debug, Clone, PartialEq)]
pub struct Frontier {
    /// Its cells, in scan order.
    pub cells: Vec<Cell>,
    /// The frontier cell nearest the frontier's centroid: a waypoint on the frontier
    /// itself (the centroid of a curved frontier can lie in unknown space).
    pub midpoint: Cell,
    /// The midpoint's centre in the world.
    pub midpoint_in_world: Point2<f64>,
}

impl Frontier {
    /// Number of cells.
    pub fn size(&self) -> usize {
        self.cells.len()
    }
}

/// The frontiers of the grid with at least `min_size_cells` cells, in scan order of
/// their first cell. A frontier cell is free with an unknown 4-neighbour (cells beyond
/// the grid's edge count as unknown); frontier cells group 8-connected.
///
/// When the grid has not changed since its last [`OccupancyGrid::frontier_cells`]
/// call, this groups the cells kept there; otherwise it scans the observed area. Both
/// give the same frontiers.
pub fn frontiers(grid: &OccupancyGrid, min_size_cells: usize) -> Vec<Frontier> {
    let spec = *grid.spec();
    let Some(rect) = grid.observed_rect() else {
        return Vec::new();
    };
    if let Some(mask) = grid.fresh_frontier_cells() {
        let first = rect.min_iy * spec.width() + rect.min_ix;
        return group(
            mask.data(),
            spec.width(),
            first,
            rect,
            &spec,
            min_size_cells,
        );
    }
    group(
        &grid.frontier_flags(rect),
        rect.width(),
        0,
        rect,
        &spec,
        min_size_cells,
    )
}

/// Groups the frontier cells of `rect` into 8-connected frontiers: `is_frontier`
/// holds rows of `stride` cells, the rectangle's first cell at index `first`.
fn group(
    is_frontier: &[bool],
    stride: usize,
    first: usize,
    rect: CellRect,
    spec: &GridSpec,
    min_size_cells: usize,
) -> Vec<Frontier> {
    let (rw, rh) = (rect.width(), rect.height());
    let at = |rx: i64, ry: i64| is_frontier[first + ry as usize * stride + rx as usize];
    let mut seen = vec![false; rw * rh];
    // The cells of the frontier holding `start` (rectangle index), marked seen.
    let flood = |start: usize, seen: &mut [bool]| {
        seen[start] = true;
        let mut queue = VecDeque::from([start]);
        let mut cells = Vec::new();
        while let Some(i) = queue.pop_front() {
            let (rx, ry) = ((i % rw) as i64, (i / rw) as i64);
            cells.push(Cell::new(
                rect.min_ix + rx as usize,
                rect.min_iy + ry as usize,
            ));
            for (dx, dy) in NEIGHBOURS_8 {
                let (nx, ny) = (rx + dx, ry + dy);
                if nx < 0 || ny < 0 || nx >= rw as i64 || ny >= rh as i64 {
                    continue;
                }
                let j = (ny * rw as i64 + nx) as usize;
                if at(nx, ny) && !seen[j] {
                    seen[j] = true;
                    queue.push_back(j);
                }
            }
        }
        cells
    };
    let mut out = Vec::new();
    for sy in 0..rh {
        let row = &is_frontier[first + sy * stride..first + sy * stride + rw];
        // Rows are mostly not frontier: skip 64 cells at a time where none is (an OR
        // the compiler vectorises, where a search for the first goes cell by cell).
        let chunks = row.chunks(64).enumerate();
        for (k, chunk) in chunks.filter(|(_, c)| c.iter().fold(false, |a, &f| a | f)) {
            for (off, _) in chunk.iter().enumerate().filter(|(_, f)| **f) {
                let start = sy * rw + k * 64 + off;
                if seen[start] {
                    continue;
                }
                let cells = flood(start, &mut seen);
                if cells.len() >= min_size_cells.max(1) {
                    out.push(frontier_of(cells, spec));
                }
            }
        }
    }
    out
}

/// A frontier of `cells`, sorted into scan order, with its midpoint.
fn frontier_of(mut cells: Vec<Cell>, spec: &GridSpec) -> Frontier {
    cells.sort_unstable_by_key(|c| (c.iy, c.ix));
    let n = cells.len() as f64;
    let (sx, sy) = cells
        .iter()
        .fold((0.0, 0.0), |(a, b), c| (a + c.ix as f64, b + c.iy as f64));
    let (mx, my) = (sx / n, sy / n);
    let midpoint = cells
        .iter()
        .copied()
        .min_by(|a, b| {
            let da = (a.ix as f64 - mx).powi(2) + (a.iy as f64 - my).powi(2);
            let db = (b.ix as f64 - mx).powi(2) + (b.iy as f64 - my).powi(2);
            da.total_cmp(&db)
        })
        .unwrap_or(cells[0]);
    Frontier {
        midpoint_in_world: spec.cell_center(midpoint),
        midpoint,
        cells,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CellState, OccupancyConfig};

    #[test]
    fn a_free_strip_has_two_frontiers_at_its_open_ends() {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 20, 10).unwrap();
        let mut g = OccupancyGrid::new(spec, OccupancyConfig::default()).unwrap();
        // A corridor along x at rows 4..=6, walls at rows 3 and 7, open at both ends.
        for ix in 5..15 {
            for iy in 4..=6 {
                g.set_state(Cell::new(ix, iy), CellState::Free).unwrap();
            }
            g.set_state(Cell::new(ix, 3), CellState::Occupied).unwrap();
            g.set_state(Cell::new(ix, 7), CellState::Occupied).unwrap();
        }
        let f = frontiers(&g, 2);
        assert_eq!(f.len(), 2, "{f:?}");
        assert!(f.iter().all(|f| f.size() == 3));
        assert_eq!(f[0].midpoint, Cell::new(5, 5));
        assert_eq!(f[1].midpoint, Cell::new(14, 5));
        assert!(frontiers(&g, 4).is_empty());
    }

    #[test]
    fn no_observation_no_frontier() {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 5, 5).unwrap();
        let g = OccupancyGrid::new(spec, OccupancyConfig::default()).unwrap();
        assert!(frontiers(&g, 1).is_empty());
    }
}
