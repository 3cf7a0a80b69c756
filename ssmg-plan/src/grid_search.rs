//! Search on the navigable grid: geodesic distances, A*, the nearest navigable cell,
//! and lookahead points. Moves are 8-connected with costs of one cell and sqrt(2)
//! cells; a diagonal move needs both cells beside it free, so paths never cut a
//! corner of an obstacle.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use nalgebra::Point2;
use std::ops::ControlFlow;

use ssmg_map::{Cell, Connectivity, Grid, fill_spans};

use crate::PlanError;

const MOVES: [(i64, i64, f32); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f32::consts::SQRT_2),
    (1, -1, std::f32::consts::SQRT_2),
    (-1, 1, std::f32::consts::SQRT_2),
    (-1, -1, std::f32::consts::SQRT_2),
];

/// A grid search's heap entry packed into one integer: a cost's bits above the cell
/// index. The costs here are non-negative and finite, and such floats order as their
/// bits do, so keys order as `Entry` does (cost, then index) in one comparison; the
/// heap pops the same cells in the same order, at a fraction of the cost of comparing
/// pairs. Cell indices fit in 32 bits (`ssmg_map::MAX_GRID_CELLS` is 2^28).
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Key(Reverse<u64>);

impl Key {
    #[inline]
    fn new(cost: f32, i: usize) -> Self {
        debug_assert!(cost >= 0.0 && i < 1 << 32);
        Self(Reverse((u64::from(cost.to_bits()) << 32) | i as u64))
    }

    #[cfg(test)]
    fn cost(self) -> f32 {
        f32::from_bits((self.0.0 >> 32) as u32)
    }

    #[inline]
    fn index(self) -> usize {
        (self.0.0 & u64::from(u32::MAX)) as usize
    }
}

/// Calls `f` with each neighbour of cell index `i` reachable in one move and the
/// move's cost in cells, in the order of [`MOVES`].
#[inline]
pub(crate) fn for_each_neighbour(nav: &Grid<bool>, i: usize, mut f: impl FnMut(usize, f32)) {
    let s = nav.spec();
    let (w, h) = (s.width(), s.height());
    let (x, y) = (i % w, i / w);
    let d = nav.data();
    if x > 0 && y > 0 && x + 1 < w && y + 1 < h {
        // Interior cell (almost all of them): no bounds to check.
        let (e, west, n, south) = (d[i + 1], d[i - 1], d[i + w], d[i - w]);
        let diag = std::f32::consts::SQRT_2;
        if e {
            f(i + 1, 1.0);
        }
        if west {
            f(i - 1, 1.0);
        }
        if n {
            f(i + w, 1.0);
        }
        if south {
            f(i - w, 1.0);
        }
        if e && n && d[i + w + 1] {
            f(i + w + 1, diag);
        }
        if e && south && d[i - w + 1] {
            f(i - w + 1, diag);
        }
        if west && n && d[i + w - 1] {
            f(i + w - 1, diag);
        }
        if west && south && d[i - w - 1] {
            f(i - w - 1, diag);
        }
        return;
    }
    let (wi, hi) = (w as i64, h as i64);
    let (xi, yi) = (x as i64, y as i64);
    let free = |x: i64, y: i64| x >= 0 && y >= 0 && x < wi && y < hi && d[(y * wi + x) as usize];
    for &(dx, dy, c) in &MOVES {
        let (nx, ny) = (xi + dx, yi + dy);
        if free(nx, ny) && (dx == 0 || dy == 0 || (free(xi + dx, yi) && free(xi, yi + dy))) {
            f((ny * wi + nx) as usize, c);
        }
    }
}

/// Path lengths in metres from `source` to every cell (`f32::INFINITY` where
/// unreachable; all infinite if `source` is not navigable).
pub fn distance_field_m(nav: &Grid<bool>, source: Cell) -> Vec<f32> {
    distance_field_until(nav, source, &[])
}

/// [`distance_field_m`], stopped once every cell index in `targets` is settled (an
/// empty list runs to the end): the targets' distances are exactly the full field's,
/// other cells may be left larger.
pub(crate) fn distance_field_until(nav: &Grid<bool>, source: Cell, targets: &[usize]) -> Vec<f32> {
    search_until(nav, source, targets, Settled::All).0
}

/// The path length in metres from `source` to the nearest of `targets` (`f32::INFINITY`
/// if none is reachable): the least of [`distance_field_m`]'s values at them, from a
/// search that stops at the first target it settles (a search over the whole map per
/// subtask was a fiftieth of an evaluation on the largest maps).
pub fn distance_to_nearest_m(nav: &Grid<bool>, source: Cell, targets: &[Cell]) -> f32 {
    let s = nav.spec();
    let targets: Vec<usize> = targets.iter().filter_map(|&c| s.index(c)).collect();
    if targets.is_empty() {
        return f32::INFINITY;
    }
    let (dist, first) = search_until(nav, source, &targets, Settled::First);
    first.map_or(f32::INFINITY, |i| dist[i])
}

/// When a search with targets stops.
#[derive(Clone, Copy, PartialEq)]
enum Settled {
    All,
    First,
}

/// Dijkstra from `source`, stopped once `targets` are settled as `until` asks (an
/// empty list runs to the end); the distances, and the nearest target settled (the
/// lowest index among equally near ones).
///
/// The queue is a ring of buckets half a cell wide, not a heap (whose sifting was most
/// of a visit-order matrix). Every move costs at least a cell, so a cell settled from
/// a bucket pushes its neighbours at least two buckets on: no cell of a bucket can
/// improve another of the same bucket, the order within one does not matter, and the
/// distances are those of a heap's search bit for bit (each is the least of its
/// neighbours' settled distances plus the move, whatever the order they settled in).
fn search_until(
    nav: &Grid<bool>,
    source: Cell,
    targets: &[usize],
    until: Settled,
) -> (Vec<f32>, Option<usize>) {
    let s = nav.spec();
    let mut dist = vec![f32::INFINITY; s.len()];
    let Some(src) = s.index(source).filter(|&i| nav.data()[i]) else {
        return (dist, None);
    };
    let res = s.resolution_m() as f32;
    let per_bucket = 2.0 / res;
    let bucket_of = |d: f32| (d * per_bucket) as u64;
    dist[src] = 0.0;
    // Targets not yet settled, as bits (a lookup per settled cell; a sorted list's
    // binary search was a fifth of the search); a cell is settled when it leaves its
    // bucket at its distance.
    let mut is_target = vec![0u64; s.len().div_ceil(64)];
    let mut pending = 0usize;
    for &t in targets.iter().filter(|&&t| t < s.len()) {
        let (word, bit) = (t / 64, 1u64 << (t % 64));
        if is_target[word] & bit == 0 {
            is_target[word] |= bit;
            pending += 1;
        }
    }
    let early = pending > 0;
    // The nearest target settled: (distance, index).
    let mut first: Option<(f32, usize)> = None;
    // A move of sqrt(2) cells lands under three buckets on, rounding one more: a ring
    // of eight never wraps onto a bucket still in use.
    let mut ring: [Vec<(u32, f32)>; RING] = Default::default();
    ring[0].push((src as u32, 0.0));
    let mut queued = 1usize;
    let mut current = 0u64;
    let mut done = false;
    while queued > 0 && !done {
        let slot = (current % RING as u64) as usize;
        let mut bucket = std::mem::take(&mut ring[slot]);
        queued -= bucket.len();
        for &(i, d) in &bucket {
            let i = i as usize;
            if d > dist[i] {
                continue;
            }
            let (word, bit) = (i / 64, 1u64 << (i % 64));
            if early && is_target[word] & bit != 0 {
                is_target[word] &= !bit;
                pending -= 1;
                if first.is_none_or(|(fd, fi)| (d, i) < (fd, fi)) {
                    first = Some((d, i));
                }
                if pending == 0 {
                    done = true;
                    break;
                }
                // The nearest target is in the first bucket that holds one: the rest
                // of the bucket is looked at before answering, nothing beyond it.
                done |= until == Settled::First;
            }
            if done {
                continue;
            }
            for_each_neighbour(nav, i, |j, c| {
                let nd = d + c * res;
                if nd < dist[j] {
                    dist[j] = nd;
                    let b = bucket_of(nd).max(current + 1);
                    debug_assert!(b - current < RING as u64);
                    ring[(b % RING as u64) as usize].push((j as u32, nd));
                    queued += 1;
                }
            });
        }
        bucket.clear();
        // Keep the allocation for the bucket's next turn round the ring.
        if ring[slot].is_empty() {
            ring[slot] = bucket;
        }
        current += 1;
    }
    (dist, first.map(|(_, i)| i))
}

/// Buckets in [`search_until`]'s ring.
const RING: usize = 8;

/// The cells reachable from `source` by the same moves as [`distance_field_m`] (all
/// false if `source` is not navigable): the finite cells of that field, by a flood
/// fill that costs a fraction of it. Use it when only "can the robot get there"
/// matters.
pub fn reachable_from(nav: &Grid<bool>, source: Cell) -> Grid<bool> {
    reachable_counted(nav, source).0
}

/// [`reachable_from`] with the number of cells it holds, counted by the fill (a
/// count over the whole mask afterwards was a measurable part of a step on a large
/// map).
pub fn reachable_counted(nav: &Grid<bool>, source: Cell) -> (Grid<bool>, usize) {
    let s = *nav.spec();
    let mut seen = Grid::new(s, false);
    let Some(src) = s.index(source).filter(|&i| nav.data()[i]) else {
        return (seen, 0);
    };
    let filled = span_fill(nav, seen.data_mut(), vec![src]);
    (seen, filled)
}

/// Marks in `done` the cells of `nav` reachable from `stack`'s cells without crossing
/// a cell already done; returns how many it marked. A diagonal move needs both cells
/// beside it navigable, and those reach its end in two straight moves: the 8-move
/// region is the 4-connected one.
pub(crate) fn span_fill(nav: &Grid<bool>, done: &mut [bool], stack: Vec<usize>) -> usize {
    fill_spans(nav, done, stack, Connectivity::Four, |_, _, _| {
        ControlFlow::Continue(())
    })
    .unwrap_or(0)
}

/// A path on the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPath {
    /// Cells from start to goal.
    pub cells: Vec<Cell>,
    /// Their centres in the world.
    pub points_in_world: Vec<Point2<f64>>,
    /// Length, metres.
    pub length_m: f64,
}

impl GridPath {
    /// The path through `cells`, with their centres and its length.
    pub(crate) fn of_cells(cells: Vec<Cell>, spec: &ssmg_map::GridSpec) -> Self {
        let points_in_world: Vec<Point2<f64>> =
            cells.iter().map(|c| spec.cell_center(*c)).collect();
        let length_m = points_in_world
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum();
        Self {
            cells,
            points_in_world,
            length_m,
        }
    }
}

/// The octile distance between two cells in metres (cells of `res_m`): A*'s heuristic
/// for 8-connected moves, admissible and consistent.
pub(crate) fn octile_m(c: Cell, goal: Cell, res_m: f32) -> f32 {
    let dx = c.ix.abs_diff(goal.ix) as f32;
    let dy = c.iy.abs_diff(goal.iy) as f32;
    (dx.max(dy) + (std::f32::consts::SQRT_2 - 1.0) * dx.min(dy)) * res_m
}

/// The shortest 8-connected path from `start` to `goal` over navigable cells, by A*
/// with the octile heuristic (admissible and consistent for these moves).
pub fn astar(nav: &Grid<bool>, start: Cell, goal: Cell) -> Result<GridPath, PlanError> {
    let res = nav.spec().resolution_m() as f32;
    astar_with(nav, start, goal, |_, c| c * res)
}

/// The cheapest 8-connected path from `start` to `goal` over navigable cells when a
/// move into cell index `j` of length `c` cells costs `step(j, c)` metres, by A* with
/// the octile heuristic: `step` must be at least the move's length (`c` times the
/// resolution) for the path to be the cheapest. The path's `length_m` is its length,
/// not its cost.
pub(crate) fn astar_with(
    nav: &Grid<bool>,
    start: Cell,
    goal: Cell,
    step: impl Fn(usize, f32) -> f32,
) -> Result<GridPath, PlanError> {
    let s = nav.spec();
    let si = s
        .index(start)
        .filter(|&i| nav.data()[i])
        .ok_or(PlanError::StartBlocked)?;
    let gi = s
        .index(goal)
        .filter(|&i| nav.data()[i])
        .ok_or(PlanError::GoalBlocked)?;
    let res = s.resolution_m() as f32;
    let h = |i: usize| octile_m(s.cell_at(i), goal, res);
    SCRATCH.with_borrow_mut(|scratch| {
        scratch.begin(s.len());
        astar_on(nav, si, gi, h, step, scratch)
    })
}

/// A* from `si` to `gi`, a move into `j` of `c` cells costing `step(j, c)`, with its
/// per-cell state in `scratch`.
fn astar_on(
    nav: &Grid<bool>,
    si: usize,
    gi: usize,
    h: impl Fn(usize) -> f32,
    step: impl Fn(usize, f32) -> f32,
    scratch: &mut Scratch,
) -> Result<GridPath, PlanError> {
    let s = nav.spec();
    scratch.relax(si, 0.0, si);
    let mut open = BinaryHeap::from([Key::new(h(si), si)]);
    while let Some(key) = open.pop() {
        let i = key.index();
        if scratch.is_closed(i) {
            continue;
        }
        if i == gi {
            let mut idx = vec![gi];
            while let Some(&last) = idx.last() {
                if last == si {
                    break;
                }
                idx.push(scratch.came[last]);
            }
            idx.reverse();
            return Ok(GridPath::of_cells(
                idx.iter().map(|&i| s.cell_at(i)).collect(),
                s,
            ));
        }
        scratch.close(i);
        let g_here = scratch.g(i);
        for_each_neighbour(nav, i, |j, c| {
            let ng = g_here + step(j, c);
            if ng < scratch.g(j) {
                scratch.relax(j, ng, i);
                open.push(Key::new(ng + h(j), j));
            }
        });
    }
    Err(PlanError::NoPath)
}

/// Which entries of a search's arrays, kept between searches on a thread, belong to
/// the current search: a search touches a small part of a large map, and clearing
/// map-sized arrays per search was most of its cost there. An entry is valid only when
/// its stamp is the current search's. A* and the footprint search over headings keep
/// their arrays beside one.
#[derive(Default)]
pub(crate) struct Stamps {
    stamp: Vec<u32>,
    search: u32,
}

impl Stamps {
    /// Starts a search over `len` entries: whether the arrays kept beside the stamps
    /// must be made afresh for that length (the first search, or another map size).
    pub(crate) fn begin(&mut self, len: usize) -> bool {
        let fresh = self.stamp.len() != len;
        if fresh {
            *self = Self {
                stamp: vec![0; len],
                search: 0,
            };
        }
        self.search = self.search.wrapping_add(1);
        if self.search == 0 {
            // Stamps wrapped: old ones could pass for current.
            self.stamp.fill(0);
            self.search = 1;
        }
        fresh
    }

    /// Whether entry `i` was written in the current search.
    #[inline]
    pub(crate) fn current(&self, i: usize) -> bool {
        self.stamp[i] == self.search
    }

    /// Marks entry `i` as the current search's: whether it was not yet.
    #[inline]
    pub(crate) fn mark(&mut self, i: usize) -> bool {
        let new = self.stamp[i] != self.search;
        self.stamp[i] = self.search;
        new
    }
}

/// A*'s per-cell state, kept between searches on a thread ([`Stamps`]).
#[derive(Default)]
struct Scratch {
    stamps: Stamps,
    g: Vec<f32>,
    came: Vec<usize>,
    closed: Vec<bool>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
}

impl Scratch {
    /// Starts a search over `len` cells.
    fn begin(&mut self, len: usize) {
        if self.stamps.begin(len) {
            self.g = vec![f32::INFINITY; len];
            self.came = vec![usize::MAX; len];
            self.closed = vec![false; len];
        }
    }

    fn g(&self, i: usize) -> f32 {
        if self.stamps.current(i) {
            self.g[i]
        } else {
            f32::INFINITY
        }
    }

    fn is_closed(&self, i: usize) -> bool {
        self.stamps.current(i) && self.closed[i]
    }

    fn relax(&mut self, i: usize, g: f32, from: usize) {
        if self.stamps.mark(i) {
            self.closed[i] = false;
        }
        self.g[i] = g;
        self.came[i] = from;
    }

    fn close(&mut self, i: usize) {
        // A closed cell was relaxed before it was popped, so it is touched.
        self.closed[i] = true;
    }
}

/// The navigable cell nearest `cell` (by distance between cell centres) within
/// `max_radius_cells`, ties going to the lower index. Walls do not block the search, so
/// it also finds cells across them. For a goal inside an obstacle: plan to this cell
/// instead.
pub fn nearest_navigable(nav: &Grid<bool>, cell: Cell, max_radius_cells: usize) -> Option<Cell> {
    nearest_navigable_where(nav, cell, max_radius_cells, |_| true)
}

/// [`nearest_navigable`] among the cells `accept` takes: a robot that knows what it
/// bumped into picks a start it can drive to without crossing it.
pub fn nearest_navigable_where(
    nav: &Grid<bool>,
    cell: Cell,
    max_radius_cells: usize,
    mut accept: impl FnMut(Cell) -> bool,
) -> Option<Cell> {
    let s = nav.spec();
    s.index(cell)?;
    let r = max_radius_cells as i64;
    let (cx, cy) = (cell.ix as i64, cell.iy as i64);
    let (w, h) = (s.width() as i64, s.height() as i64);
    // The lowest (squared distance, index) among accepted navigable cells. Rows are
    // taken nearest first and a row farther than the best so far ends the search (a
    // frontier's snap scanned its whole square, a fortieth of a step); `accept` runs
    // only for a cell that would be the best so far, as in a row-major scan.
    let mut best: Option<(i64, usize)> = None;
    for dy in std::iter::once(0).chain((1..=r).flat_map(|k| [k, -k])) {
        let y = cy + dy;
        if y < 0 || y >= h {
            continue;
        }
        let limit = best.map_or(r * r, |(b, _)| b.min(r * r));
        if dy * dy > limit {
            break;
        }
        let reach = (limit - dy * dy).isqrt();
        let row = (y * w) as usize;
        for x in (cx - reach).max(0)..=(cx + reach).min(w - 1) {
            let i = row + x as usize;
            let d2 = (x - cx).pow(2) + dy * dy;
            if nav.data()[i] && best.is_none_or(|b| (d2, i) < b) && accept(s.cell_at(i)) {
                best = Some((d2, i));
            }
        }
    }
    best.map(|(_, i)| s.cell_at(i))
}

/// The point `distance_m` along a polyline from its first point (its last point if the
/// polyline is shorter; `None` for an empty one).
pub fn lookahead(polyline: &[Point2<f64>], distance_m: f64) -> Option<Point2<f64>> {
    let mut left = distance_m.max(0.0);
    for w in polyline.windows(2) {
        let seg = (w[1] - w[0]).norm();
        if seg >= left && seg > 0.0 {
            return Some(w[0] + (w[1] - w[0]) * (left / seg));
        }
        left -= seg;
    }
    polyline.last().copied()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use ssmg_map::GridSpec;

    proptest! {
        /// The heap pops the least cost first, ties by the least index: packed keys
        /// order exactly as those pairs do, and give both back unchanged.
        #[test]
        fn packed_keys_order_as_cost_then_index(
            a in 0.0f32..1e6, b in 0.0f32..1e6, i in 0usize..1 << 28, j in 0usize..1 << 28, same in any::<bool>(),
        ) {
            let b = if same { a } else { b };
            let (ka, kb) = (Key::new(a, i), Key::new(b, j));
            let pairs = a.total_cmp(&b).then(i.cmp(&j));
            prop_assert_eq!(kb.cmp(&ka), pairs);
            prop_assert_eq!((ka.cost().to_bits(), ka.index()), (a.to_bits(), i));
        }
    }

    /// The heap-ordered Dijkstra the bucket ring replaced, kept as the reference: the
    /// whole field.
    fn heap_field(nav: &Grid<bool>, source: Cell) -> Vec<f32> {
        let s = nav.spec();
        let mut dist = vec![f32::INFINITY; s.len()];
        let Some(src) = s.index(source).filter(|&i| nav.data()[i]) else {
            return dist;
        };
        let res = s.resolution_m() as f32;
        dist[src] = 0.0;
        let mut heap = BinaryHeap::from([Key::new(0.0, src)]);
        while let Some(key) = heap.pop() {
            let (d, i) = (key.cost(), key.index());
            if d > dist[i] {
                continue;
            }
            for_each_neighbour(nav, i, |j, c| {
                let nd = d + c * res;
                if nd < dist[j] {
                    dist[j] = nd;
                    heap.push(Key::new(nd, j));
                }
            });
        }
        dist
    }

    /// Far from the source, where a distance holds hundreds of cells and rounding is
    /// coarsest, the ring still matches the heap bit for bit.
    #[test]
    fn the_bucket_search_matches_the_heap_search_across_a_large_cluttered_grid() {
        for res in [0.03, 0.05, 0.1, 0.15] {
            let spec = GridSpec::new(res, [0.0, 0.0], 400, 300).unwrap();
            let mut state = 0x9e37_79b9_7f4a_7c15_u64;
            let data: Vec<bool> = (0..spec.len())
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    state % 100 >= 25
                })
                .collect();
            let nav = Grid::from_vec(spec, data).unwrap();
            let source = (0..spec.len()).find(|&i| nav.data()[i]).unwrap();
            let heap = heap_field(&nav, spec.cell_at(source));
            let ring = distance_field_m(&nav, spec.cell_at(source));
            let reached = heap.iter().filter(|d| d.is_finite()).count();
            assert!(reached > spec.len() / 2, "{reached} cells reached");
            for (i, (a, b)) in ring.iter().zip(&heap).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "cell {i} at {res} m");
            }
        }
    }

    proptest! {
        /// The bucket ring settles every cell at the heap's distance, bit for bit, at
        /// any resolution; stopped at targets, theirs are the same.
        #[test]
        fn the_bucket_search_gives_the_heap_search_distances_bit_for_bit(
            bits in proptest::collection::vec(prop::bool::weighted(0.7), 600),
            w in 2usize..30, src in 0usize..600,
            res in prop::sample::select(vec![0.03, 0.05, 0.1, 0.2, 0.25, 0.37]),
            targets in proptest::collection::vec(0usize..600, 0..6),
        ) {
            let h = 600 / w;
            let spec = GridSpec::new(res, [0.0, 0.0], w, h).unwrap();
            let nav = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
            let source = spec.cell_at(src % (w * h));
            let heap = heap_field(&nav, source);
            let ring = distance_field_m(&nav, source);
            let bits_of = |v: &[f32]| v.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits_of(&ring), bits_of(&heap));
            let targets: Vec<usize> = targets.iter().map(|t| t % (w * h)).collect();
            let until = distance_field_until(&nav, source, &targets);
            for &t in &targets {
                prop_assert_eq!(until[t].to_bits(), heap[t].to_bits(), "target {}", t);
            }
        }
    }

    proptest! {
        /// The search that stops at the first target settled gives the least of the
        /// full field's values at the targets, bit for bit (infinite when none is
        /// reached, off-grid targets ignored).
        #[test]
        fn the_distance_to_the_nearest_target_is_the_least_of_the_full_field(
            bits in proptest::collection::vec(prop::bool::weighted(0.75), 300),
            src in 0usize..300,
            targets in proptest::collection::vec((0usize..22, 0usize..16), 0..5),
        ) {
            let spec = GridSpec::new(0.05, [0.0, 0.0], 20, 15).unwrap();
            let nav = Grid::from_vec(spec, bits).unwrap();
            let source = spec.cell_at(src);
            let cells: Vec<Cell> = targets.iter().map(|&(x, y)| Cell::new(x, y)).collect();
            let field = distance_field_m(&nav, source);
            let want = cells
                .iter()
                .filter_map(|&c| spec.index(c))
                .map(|i| field[i])
                .fold(f32::INFINITY, f32::min);
            prop_assert_eq!(distance_to_nearest_m(&nav, source, &cells).to_bits(), want.to_bits());
        }
    }

    fn grid(rows: &[&str]) -> Grid<bool> {
        let h = rows.len();
        let w = rows[0].len();
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let mut g = Grid::new(spec, false);
        for (r, row) in rows.iter().enumerate() {
            for (x, ch) in row.chars().enumerate() {
                *g.get_mut(Cell::new(x, h - 1 - r)).unwrap() = ch == '.';
            }
        }
        g
    }

    #[test]
    fn astar_goes_around_a_wall_without_cutting_corners() {
        let g = grid(&[".....", ".###.", ".#...", ".#.#.", "....."]);
        let p = astar(&g, Cell::new(2, 2), Cell::new(0, 4)).unwrap();
        for w in p.cells.windows(2) {
            let (a, b) = (w[0], w[1]);
            if a.ix != b.ix && a.iy != b.iy {
                assert!(
                    g[Cell::new(b.ix, a.iy)] && g[Cell::new(a.ix, b.iy)],
                    "cut a corner at {a:?} -> {b:?}"
                );
            }
        }
        let field = distance_field_m(&g, Cell::new(2, 2));
        assert!((field[4 * 5] as f64 - p.length_m).abs() < 1e-5);
    }

    #[test]
    fn typed_errors() {
        let g = grid(&["..#..", "..#..", "..#.."]);
        assert_eq!(
            astar(&g, Cell::new(2, 0), Cell::new(0, 0)),
            Err(PlanError::StartBlocked)
        );
        assert_eq!(
            astar(&g, Cell::new(0, 0), Cell::new(2, 1)),
            Err(PlanError::GoalBlocked)
        );
        assert_eq!(
            astar(&g, Cell::new(0, 0), Cell::new(4, 0)),
            Err(PlanError::NoPath)
        );
        assert_eq!(
            astar(&g, Cell::new(0, 0), Cell::new(9, 9)),
            Err(PlanError::GoalBlocked)
        );
        assert_eq!(
            nearest_navigable(&g, Cell::new(2, 1), 3),
            Some(Cell::new(1, 1))
        );
        assert_eq!(nearest_navigable(&g, Cell::new(2, 1), 0), None);
        assert_eq!(
            nearest_navigable(&g, Cell::new(0, 0), 0),
            Some(Cell::new(0, 0))
        );
    }

    #[test]
    fn lookahead_walks_along() {
        let pl = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 2.0),
        ];
        assert_eq!(lookahead(&pl, 0.5), Some(Point2::new(0.5, 0.0)));
        assert_eq!(lookahead(&pl, 2.0), Some(Point2::new(1.0, 1.0)));
        assert_eq!(lookahead(&pl, 9.0), Some(Point2::new(1.0, 2.0)));
        assert_eq!(lookahead(&[], 1.0), None);
    }
}
