//! Bounded Dijkstra over a free-space mask, with a scratch buffer reused across
//! searches so that many small searches on a big grid cost only the cells they touch.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use ssmg_map::{Cell, Grid, GridSpec};

/// What a visitor tells the search after a cell is settled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Flow {
    Continue,
    Stop,
}

pub(crate) struct Search<'a> {
    free: &'a Grid<bool>,
    dist: Vec<f64>,
    touched: Vec<usize>,
    heap: BinaryHeap<Reverse<(u64, usize)>>,
}

impl<'a> Search<'a> {
    pub(crate) fn new(free: &'a Grid<bool>) -> Self {
        Self {
            free,
            dist: vec![f64::INFINITY; free.spec().len()],
            touched: Vec::new(),
            heap: BinaryHeap::new(),
        }
    }

    pub(crate) fn spec(&self) -> &GridSpec {
        self.free.spec()
    }

    pub(crate) fn is_free(&self, i: usize) -> bool {
        self.free.data().get(i).copied().unwrap_or(false)
    }

    fn reset(&mut self) {
        for &i in &self.touched {
            self.dist[i] = f64::INFINITY;
        }
        self.touched.clear();
        self.heap.clear();
    }

    fn relax(&mut self, i: usize, d: f64) {
        if d < self.dist[i] {
            if self.dist[i].is_infinite() {
                self.touched.push(i);
            }
            self.dist[i] = d;
            // Non-negative f64s order like their bit patterns.
            self.heap.push(Reverse((d.to_bits(), i)));
        }
    }

    /// Settles free cells in order of geodesic distance (8-connected, no corner
    /// cutting: a diagonal step needs both side cells free) from the free cells among
    /// `sources`, up to `max_m`, calling `visit(index, distance_m)` for each.
    pub(crate) fn run(
        &mut self,
        sources: impl IntoIterator<Item = usize>,
        max_m: f64,
        mut visit: impl FnMut(usize, f64) -> Flow,
    ) {
        self.reset();
        for s in sources {
            if self.is_free(s) {
                self.relax(s, 0.0);
            }
        }
        let spec = *self.spec();
        let (w, h) = (spec.width() as i64, spec.height() as i64);
        let step = spec.resolution_m();
        let diag = step * std::f64::consts::SQRT_2;
        while let Some(Reverse((bits, i))) = self.heap.pop() {
            let d = f64::from_bits(bits);
            if d > self.dist[i] {
                continue;
            }
            if d > max_m || visit(i, d) == Flow::Stop {
                break;
            }
            let (x, y) = ((i as i64) % w, (i as i64) / w);
            let free_at = |x: i64, y: i64| {
                x >= 0 && y >= 0 && x < w && y < h && self.free.data()[(y * w + x) as usize]
            };
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                if free_at(x + dx, y + dy) {
                    self.relax(((y + dy) * w + x + dx) as usize, d + step);
                }
            }
            for (dx, dy) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
                if free_at(x + dx, y + dy) && free_at(x + dx, y) && free_at(x, y + dy) {
                    self.relax(((y + dy) * w + x + dx) as usize, d + diag);
                }
            }
        }
    }

    /// The nearest free cell to `cell` within `radius_cells` (straight-line, ties by
    /// index), the cell itself when it is free.
    pub(crate) fn snap(&self, cell: Cell, radius_cells: usize) -> Option<usize> {
        let spec = self.spec();
        let i = spec.index(cell)?;
        if self.is_free(i) {
            return Some(i);
        }
        let r = radius_cells as i64;
        let mut best: Option<(i64, usize)> = None;
        for dy in -r..=r {
            for dx in -r..=r {
                let d2 = dx * dx + dy * dy;
                if d2 > r * r {
                    continue;
                }
                let Some(c) = spec.cell_from_signed(cell.ix as i64 + dx, cell.iy as i64 + dy)
                else {
                    continue;
                };
                let Some(j) = spec.index(c) else { continue };
                if self.is_free(j) && best.is_none_or(|b| (d2, j) < b) {
                    best = Some((d2, j));
                }
            }
        }
        best.map(|(_, j)| j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open(w: usize, h: usize) -> Grid<bool> {
        Grid::new(GridSpec::new(1.0, [0.0, 0.0], w, h).unwrap(), true)
    }

    #[test]
    fn diagonal_steps_cost_root_two_and_straight_steps_one() {
        let g = open(5, 5);
        let mut s = Search::new(&g);
        let mut far = Vec::new();
        s.run([0], 100.0, |i, d| {
            far.push((i, d));
            Flow::Continue
        });
        let d_of = |i: usize| far.iter().find(|(j, _)| *j == i).unwrap().1;
        assert!((d_of(24) - 4.0 * std::f64::consts::SQRT_2).abs() < 1e-9);
        assert!((d_of(4) - 4.0).abs() < 1e-9);
        assert_eq!(far.len(), 25);
    }

    #[test]
    fn no_corner_cutting_through_a_diagonal_gap() {
        // Two free cells touching only at a corner.
        let spec = GridSpec::new(1.0, [0.0, 0.0], 2, 2).unwrap();
        let g = Grid::from_vec(spec, vec![true, false, false, true]).unwrap();
        let mut s = Search::new(&g);
        let mut seen = Vec::new();
        s.run([0], 10.0, |i, _| {
            seen.push(i);
            Flow::Continue
        });
        assert_eq!(seen, vec![0]);
    }

    #[test]
    fn max_distance_bounds_the_search_and_reset_forgets_it() {
        let g = open(50, 1);
        let mut s = Search::new(&g);
        let mut n = 0;
        s.run([0], 9.5, |_, _| {
            n += 1;
            Flow::Continue
        });
        assert_eq!(n, 10);
        let mut from_end = None;
        s.run([49], 100.0, |i, d| {
            if i == 0 {
                from_end = Some(d);
                return Flow::Stop;
            }
            Flow::Continue
        });
        assert_eq!(from_end, Some(49.0));
    }

    #[test]
    fn snap_finds_the_nearest_free_cell_or_none() {
        let spec = GridSpec::new(1.0, [0.0, 0.0], 5, 1).unwrap();
        let g = Grid::from_vec(spec, vec![false, false, false, true, false]).unwrap();
        let s = Search::new(&g);
        assert_eq!(s.snap(Cell::new(1, 0), 2), Some(3));
        assert_eq!(s.snap(Cell::new(0, 0), 2), None);
        assert_eq!(s.snap(Cell::new(3, 0), 0), Some(3));
    }
}
