//! What the robot can reach, kept as the navigable mask changes: a step of a mapping
//! robot changes a few hundred cells of a mask of a million, and filling the region
//! again each step cost more than any other part of the planning on the large maps.

use std::fmt;

use ssmg_map::{Cell, Grid};

use crate::grid_search::span_fill;

/// The cells reachable from a seed over a navigable mask (the region of
/// [`reachable_counted`](crate::reachable_counted)), with the mask they were found
/// on, updated in place when the mask changes.
///
/// Use it where the region is asked for again and again over a mask that changes a
/// little at a time (the robot's region, once per step); [`reachable_counted`] for
/// one region. After every [`update`](Self::update) the cells and their count equal
/// a fresh fill's on the same mask and seed.
///
/// Cells that became blocked are taken out of the region without a fill when the
/// region's cells around each blocked patch still join up close to it (then no path
/// through the patch was the only one); cells that became free next to the region are
/// filled from. Anything else (a patch that may cut the region, a seed outside it, a
/// grid of another size) fills the region again.
///
/// ```
/// use ssmg_map::{Cell, Grid, GridSpec};
/// use ssmg_plan::{ReachUpdate, Reachable, reachable_counted};
///
/// let mut nav = Grid::new(GridSpec::new(0.1, [0.0, 0.0], 20, 5).unwrap(), false);
/// for x in 0..8 {
///     for y in 0..5 {
///         *nav.get_mut(Cell::new(x, y)).unwrap() = true;
///     }
/// }
/// let seed = Cell::new(1, 2);
/// let mut region = Reachable::new(&nav, seed);
/// assert_eq!(region.count(), 40);
/// // The robot saw further down the corridor.
/// for x in 8..12 {
///     *nav.get_mut(Cell::new(x, 2)).unwrap() = true;
/// }
/// assert_eq!(region.update(&nav, seed), ReachUpdate::Edited);
/// assert_eq!((region.cells(), region.count()), (&reachable_counted(&nav, seed).0, 44));
/// ```
///
/// [`reachable_counted`]: crate::reachable_counted
#[derive(Debug, Clone, PartialEq)]
pub struct Reachable {
    nav: Grid<bool>,
    cells: Grid<bool>,
    count: usize,
    /// Indices of the mask's cells that changed at the last update.
    changed: Vec<usize>,
}

/// How an [`update`](Reachable::update) found the region.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ReachUpdate {
    /// The mask was the same and the seed in the region: nothing to do.
    Same,
    /// The mask changed; the region was edited where it did.
    Edited,
    /// The mask changed; the region was filled again from the seed.
    Refilled,
    /// The mask covers another grid: region and mask were built afresh, and
    /// [`Reachable::changed`] lists nothing.
    Resized,
}

impl fmt::Display for ReachUpdate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Same => "same mask",
            Self::Edited => "edited where the mask changed",
            Self::Refilled => "filled again",
            Self::Resized => "built afresh on a resized grid",
        })
    }
}

impl Reachable {
    /// The region of `seed` over `nav` (empty when the seed is not navigable).
    pub fn new(nav: &Grid<bool>, seed: Cell) -> Self {
        let mut r = Self {
            nav: nav.clone(),
            cells: Grid::new(*nav.spec(), false),
            count: 0,
            changed: Vec::new(),
        };
        r.refill(seed);
        r
    }

    /// The region of `seed` over `nav`, from this one's where they differ.
    pub fn update(&mut self, nav: &Grid<bool>, seed: Cell) -> ReachUpdate {
        self.changed.clear();
        if nav.spec() != self.nav.spec() {
            *self = Self::new(nav, seed);
            return ReachUpdate::Resized;
        }
        let lost = self.take_changes(nav);
        let seed_index = self.nav.spec().index(seed);
        let seed_inside = seed_index.is_some_and(|i| self.cells.data()[i]);
        if self.changed.is_empty() && seed_inside {
            return ReachUpdate::Same;
        }
        if !seed_inside || !self.still_joined(&lost) {
            self.refill(seed);
            return ReachUpdate::Refilled;
        }
        // A cell that became free and touches the region joins it, and with it all it
        // reaches; a cell that stayed free next to the region was in it already.
        let spec = *self.nav.spec();
        let (w, h) = (spec.width(), spec.height());
        let cells = self.cells.data();
        let seeds: Vec<usize> = self
            .changed
            .iter()
            .copied()
            .filter(|&i| self.nav.data()[i] && !cells[i])
            .filter(|&i| neighbours(i, w, h, SIDES).any(|j| cells[j]))
            .collect();
        self.count += span_fill(&self.nav, self.cells.data_mut(), seeds);
        ReachUpdate::Edited
    }

    /// The reachable cells.
    pub const fn cells(&self) -> &Grid<bool> {
        &self.cells
    }

    /// How many cells are reachable.
    pub const fn count(&self) -> usize {
        self.count
    }

    /// The mask the region was found on.
    pub const fn navigable(&self) -> &Grid<bool> {
        &self.nav
    }

    /// The indices of the mask's cells that changed at the last update, ascending
    /// (nothing after [`ReachUpdate::Same`] or [`ReachUpdate::Resized`]): what a
    /// caller keeping something else derived from the mask must look at again.
    pub fn changed(&self) -> &[usize] {
        &self.changed
    }

    /// Copies `nav` into the kept mask, noting the cells that changed; the region's
    /// cells that became blocked leave it, and are returned.
    fn take_changes(&mut self, nav: &Grid<bool>) -> Vec<usize> {
        // Chunks compared whole first: most of a large mask is the same.
        const CHUNK: usize = 64;
        let mut lost = Vec::new();
        let cells = self.cells.data_mut();
        for (k, (old, new)) in self
            .nav
            .data_mut()
            .chunks_mut(CHUNK)
            .zip(nav.data().chunks(CHUNK))
            .enumerate()
        {
            if old == new {
                continue;
            }
            for (j, (o, &n)) in old.iter_mut().zip(new).enumerate() {
                if *o != n {
                    let i = k * CHUNK + j;
                    self.changed.push(i);
                    if !n && cells[i] {
                        cells[i] = false;
                        lost.push(i);
                    }
                    *o = n;
                }
            }
        }
        self.count -= lost.len();
        lost
    }

    /// Whether the region, with the `lost` cells taken out, is still one piece: for
    /// each 8-connected patch of them, the region's cells beside it join up within
    /// one cell of the patch's bounding box. A path through the patch enters and
    /// leaves it at such cells, so it can go round instead. (A patch may fail the
    /// test and not cut the region; the region is then filled again.)
    fn still_joined(&self, lost: &[usize]) -> bool {
        let spec = self.nav.spec();
        let (w, h) = (spec.width(), spec.height());
        let cells = self.cells.data();
        // `lost` is ascending: membership by binary search, patches by a walk over it.
        let mut grouped = vec![false; lost.len()];
        for start in 0..lost.len() {
            if grouped[start] {
                continue;
            }
            grouped[start] = true;
            let mut patch = vec![lost[start]];
            let mut next = 0;
            while let Some(&i) = patch.get(next) {
                next += 1;
                for j in neighbours(i, w, h, around()) {
                    if let Ok(k) = lost.binary_search(&j)
                        && !grouped[k]
                    {
                        grouped[k] = true;
                        patch.push(j);
                    }
                }
            }
            if !joined_around(&patch, cells, w, h) {
                return false;
            }
        }
        true
    }

    fn refill(&mut self, seed: Cell) {
        let spec = *self.nav.spec();
        self.cells.data_mut().fill(false);
        self.count = match spec.index(seed) {
            Some(i) => span_fill(&self.nav, self.cells.data_mut(), vec![i]),
            None => 0,
        };
    }
}

/// Whether the `cells` 4-adjacent to `patch` are all joined, 4-connected, through
/// `cells` within one cell of the patch's bounding box.
fn joined_around(patch: &[usize], cells: &[bool], w: usize, h: usize) -> bool {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &i in patch {
        let (x, y) = (i % w, i / w);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    let (x0, y0) = (x0.saturating_sub(1), y0.saturating_sub(1));
    let (x1, y1) = ((x1 + 1).min(w - 1), (y1 + 1).min(h - 1));
    let bw = x1 - x0 + 1;
    let local = |i: usize| (i / w - y0) * bw + (i % w - x0);
    let mut beside: Vec<usize> = patch
        .iter()
        .flat_map(|&i| neighbours(i, w, h, SIDES))
        .filter(|&j| cells[j])
        .collect();
    beside.sort_unstable();
    beside.dedup();
    let Some(&first) = beside.first() else {
        // Nothing of the region touches the patch.
        return true;
    };
    let mut seen = vec![false; bw * (y1 - y0 + 1)];
    seen[local(first)] = true;
    let mut stack = vec![first];
    while let Some(i) = stack.pop() {
        for j in neighbours(i, w, h, SIDES) {
            let (x, y) = (j % w, j / w);
            if (x0..=x1).contains(&x) && (y0..=y1).contains(&y) && cells[j] && !seen[local(j)] {
                seen[local(j)] = true;
                stack.push(j);
            }
        }
    }
    beside.iter().all(|&j| seen[local(j)])
}

/// Offsets of the cells beside a cell.
const SIDES: [(isize, isize); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];

/// Offsets of the cells around a cell.
fn around() -> impl Iterator<Item = (isize, isize)> {
    (-1..=1)
        .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
        .filter(|&d| d != (0, 0))
}

/// The neighbours at `offsets` of cell index `i` on a `w` x `h` grid.
fn neighbours(
    i: usize,
    w: usize,
    h: usize,
    offsets: impl IntoIterator<Item = (isize, isize)>,
) -> impl Iterator<Item = usize> {
    let (x, y) = (i % w, i / w);
    offsets.into_iter().filter_map(move |(dx, dy)| {
        let nx = x.checked_add_signed(dx).filter(|&v| v < w)?;
        let ny = y.checked_add_signed(dy).filter(|&v| v < h)?;
        Some(ny * w + nx)
    })
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use ssmg_map::GridSpec;

    use super::*;
    use crate::reachable_counted;

    fn grid(w: usize, h: usize, open: impl Fn(usize, usize) -> bool) -> Grid<bool> {
        let spec = GridSpec::new(0.1, [0.0, 0.0], w, h).unwrap();
        let data = (0..w * h).map(|i| open(i % w, i / w)).collect();
        Grid::from_vec(spec, data).unwrap()
    }

    fn assert_fresh(r: &Reachable, nav: &Grid<bool>, seed: Cell) {
        let (cells, count) = reachable_counted(nav, seed);
        assert_eq!(r.cells(), &cells);
        assert_eq!(r.count(), count);
        assert_eq!(r.navigable(), nav);
    }

    #[test]
    fn a_wall_across_a_corridor_cuts_the_far_end_off() {
        let mut nav = grid(20, 4, |_, _| true);
        let seed = Cell::new(1, 1);
        let mut r = Reachable::new(&nav, seed);
        assert_eq!(r.count(), 80);
        for y in 0..4 {
            *nav.get_mut(Cell::new(10, y)).unwrap() = false;
        }
        assert_eq!(r.update(&nav, seed), ReachUpdate::Refilled);
        assert_fresh(&r, &nav, seed);
        assert_eq!(r.count(), 40);
    }

    #[test]
    fn a_thick_patch_across_a_corridor_cuts_it_although_each_cell_has_a_way_round() {
        // Each blocked cell's free neighbours lie on one side of it; only the patch
        // as a whole shows that the corridor is shut.
        let mut nav = grid(20, 3, |_, _| true);
        let seed = Cell::new(0, 1);
        let mut r = Reachable::new(&nav, seed);
        for x in 8..11 {
            for y in 0..3 {
                *nav.get_mut(Cell::new(x, y)).unwrap() = false;
            }
        }
        r.update(&nav, seed);
        assert_fresh(&r, &nav, seed);
        assert_eq!(r.count(), 24);
    }

    #[test]
    fn a_post_in_a_room_is_taken_out_without_a_fill() {
        let mut nav = grid(12, 12, |_, _| true);
        let seed = Cell::new(0, 0);
        let mut r = Reachable::new(&nav, seed);
        for (x, y) in [(5, 5), (6, 5), (5, 6), (6, 6)] {
            *nav.get_mut(Cell::new(x, y)).unwrap() = false;
        }
        assert_eq!(r.update(&nav, seed), ReachUpdate::Edited);
        assert_fresh(&r, &nav, seed);
        assert_eq!(r.changed(), &[65, 66, 77, 78]);
    }

    #[test]
    fn an_opened_door_joins_the_next_room() {
        let mut nav = grid(11, 5, |x, _| x != 5);
        let seed = Cell::new(0, 0);
        let mut r = Reachable::new(&nav, seed);
        assert_eq!(r.count(), 25);
        *nav.get_mut(Cell::new(5, 2)).unwrap() = true;
        assert_eq!(r.update(&nav, seed), ReachUpdate::Edited);
        assert_fresh(&r, &nav, seed);
        assert_eq!(r.count(), 51);
    }

    #[test]
    fn the_same_mask_and_seed_is_the_same_region() {
        let nav = grid(6, 6, |x, y| x + y < 8);
        let mut r = Reachable::new(&nav, Cell::new(0, 0));
        let before = r.clone();
        assert_eq!(r.update(&nav, Cell::new(2, 1)), ReachUpdate::Same);
        assert_eq!(r, before);
        assert!(r.changed().is_empty());
    }

    #[test]
    fn a_seed_in_another_component_fills_that_one() {
        let nav = grid(11, 5, |x, _| x != 5);
        let mut r = Reachable::new(&nav, Cell::new(0, 0));
        assert_eq!(r.update(&nav, Cell::new(9, 3)), ReachUpdate::Refilled);
        assert_fresh(&r, &nav, Cell::new(9, 3));
    }

    #[test]
    fn a_blocked_seed_or_one_off_the_grid_reaches_nothing() {
        let mut nav = grid(6, 6, |_, _| true);
        let mut r = Reachable::new(&nav, Cell::new(2, 2));
        *nav.get_mut(Cell::new(2, 2)).unwrap() = false;
        assert_eq!(r.update(&nav, Cell::new(2, 2)), ReachUpdate::Refilled);
        assert_eq!(r.count(), 0);
        assert_eq!(r.update(&nav, Cell::new(60, 2)), ReachUpdate::Refilled);
        assert_eq!(r.count(), 0);
        assert!(r.cells().data().iter().all(|&c| !c));
    }

    #[test]
    fn a_grown_grid_is_built_afresh() {
        let nav = grid(6, 6, |_, _| true);
        let mut r = Reachable::new(&nav, Cell::new(2, 2));
        let bigger = grid(8, 6, |_, _| true);
        assert_eq!(r.update(&bigger, Cell::new(2, 2)), ReachUpdate::Resized);
        assert_fresh(&r, &bigger, Cell::new(2, 2));
        assert!(r.changed().is_empty());
    }

    proptest! {
        /// The invariant: after any sequence of masks and seeds, the kept region is
        /// a fresh fill's, and `changed` lists exactly the cells that differ.
        #[test]
        fn an_updated_region_equals_a_fresh_fill(
            start in proptest::collection::vec(any::<bool>(), 14 * 11),
            flips in proptest::collection::vec(
                (proptest::collection::vec((0usize..14 * 11, any::<bool>()), 1..12), 0usize..14 * 11),
                1..12,
            ),
            seed in 0usize..14 * 11,
        ) {
            let spec = GridSpec::new(0.1, [0.0, 0.0], 14, 11).unwrap();
            let mut nav = Grid::from_vec(spec, start).unwrap();
            let mut r = Reachable::new(&nav, spec.cell_at(seed));
            assert_fresh(&r, &nav, spec.cell_at(seed));
            for (cells, seed) in flips {
                let before = nav.clone();
                for (i, v) in cells {
                    nav.data_mut()[i] = v;
                }
                let status = r.update(&nav, spec.cell_at(seed));
                assert_fresh(&r, &nav, spec.cell_at(seed));
                let differ: Vec<usize> =
                    (0..nav.data().len()).filter(|&i| before.data()[i] != nav.data()[i]).collect();
                prop_assert_eq!(r.changed(), &differ[..]);
                if status == ReachUpdate::Same {
                    prop_assert!(differ.is_empty());
                }
            }
        }
    }
}
