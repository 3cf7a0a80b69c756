//! Paths for a base that is not a disc: A* over cells and headings that checks the
//! whole outline, and the turns in place between headings, where the circumscribed
//! disc would touch an obstacle.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use nalgebra::Point2;
use ssmg_map::{Cell, Footprint, Grid};

use crate::PlanError;
use crate::grid_search::{GridPath, Stamps, octile_m};

/// The eight headings of grid moves, counter-clockwise from +x: `(dx, dy)`.
const HEADINGS: [(i64, i64); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

/// A footprint's cells at each grid heading and swept by each turn between two, on one
/// grid resolution: what [`astar_footprint`] checks. Build it once per footprint and
/// resolution (it rasterises the outline 72 times); it holds no map.
///
/// ```
/// use ssmg_map::{Cell, CellState, Footprint, GridSpec, OccupancyConfig, OccupancyGrid};
/// use ssmg_plan::{FootprintCells, astar, astar_footprint};
/// // A corridor 0.45 m wide (between wall cells' centres 0.5 m) turning a corner: a
/// // 0.4 m-wide disc fits round it, a 0.5 x 0.4 m rectangle cannot turn there.
/// let spec = GridSpec::new(0.05, [0.0, 0.0], 40, 40)?;
/// let rect = Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]])?;
/// let mut occupied = ssmg_map::Grid::new(spec, true);
/// for (x0, x1, y0, y1) in [(5, 35, 5, 13), (27, 35, 5, 35)] {
///     for iy in y0..=y1 { for ix in x0..=x1 { occupied[Cell::new(ix, iy)] = false; } }
/// }
/// let nav = ssmg_map::farther_than_m(&occupied, 0.225);
/// let (start, goal) = (Cell::new(9, 9), Cell::new(31, 31));
/// assert!(astar(&nav, start, goal).is_ok());
/// let cells = FootprintCells::new(&rect, 0.05);
/// assert!(astar_footprint(&nav, &occupied, &cells, start, goal).is_err());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct FootprintCells {
    resolution_m: f64,
    // Farther than this from every occupied cell's centre, no heading or turn of the
    // base touches one; occupied cells this close to a path's start are exempt.
    roomy_m: f64,
    // The navigable mask's clearance (the inscribed radius and half a cell): where the
    // inflation cost is highest.
    inner_m: f64,
    inflation_weight: f32,
    // The outline at each heading, padded by half a cell (the map's inflation rule).
    at: [Vec<(i64, i64)>; 8],
    // Turning from heading a to b (the shorter way; for a half turn, counter-clockwise
    // at [a][b] and clockwise at [b][a] of `half`): the cells swept that the outline at
    // `a` does not already cover.
    turn: Vec<Vec<(i64, i64)>>,
    half_cw: [Vec<(i64, i64)>; 8],
}

impl FootprintCells {
    /// The cells of `footprint` on a grid of `resolution_m` cells.
    pub fn new(footprint: &Footprint, resolution_m: f64) -> Self {
        let pad = resolution_m / 2.0;
        let yaw = |k: usize| k as f64 * std::f64::consts::FRAC_PI_4;
        let at: [Vec<(i64, i64)>; 8] =
            std::array::from_fn(|k| footprint.cell_offsets(yaw(k), resolution_m, pad));
        let swept = |from: f64, to: f64, base: &[(i64, i64)]| {
            let mut cells: Vec<(i64, i64)> = footprint
                .turn_yaws(from, to, pad)
                .into_iter()
                .flat_map(|y| footprint.cell_offsets(y, resolution_m, pad))
                .filter(|o| !base.contains(o))
                .collect();
            cells.sort_unstable();
            cells.dedup();
            cells
        };
        let mut turn = Vec::with_capacity(64);
        for (a, base) in at.iter().enumerate() {
            for b in 0..8 {
                // The shorter way: up to four eighths counter-clockwise, else clockwise.
                let ccw = (b + 8 - a) % 8;
                let to = if ccw <= 4 {
                    yaw(a) + yaw(ccw)
                } else {
                    yaw(a) - yaw(8 - ccw)
                };
                turn.push(if a == b {
                    Vec::new()
                } else {
                    swept(yaw(a), to, base)
                });
            }
        }
        let half_cw = std::array::from_fn(|a| swept(yaw(a), yaw(a) - yaw(4), &at[a]));
        Self {
            resolution_m,
            roomy_m: footprint.circumscribed_radius_m() + pad,
            inner_m: footprint.inscribed_radius_m() + pad,
            inflation_weight: DEFAULT_INFLATION_WEIGHT as f32,
            at,
            turn,
            half_cw,
        }
    }

    /// The resolution the cells are for, metres.
    pub const fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// The same cells with another inflation weight (default
    /// [`DEFAULT_INFLATION_WEIGHT`]): a step into a cell closer than the circumscribed
    /// radius (and half a cell) to an occupied cell's centre costs its length times
    /// `1 + weight * t`, `t` falling linearly from 1 at the navigable mask's edge (the
    /// inscribed radius and half a cell) to 0 at the circumscribed radius. Paths then
    /// keep to where the base can turn in place when there is room, as Nav2's
    /// inflation layer keeps them between the two radii; 0 plans the shortest path
    /// that fits. A disc has no such band and is unaffected.
    ///
    /// # Errors
    /// [`PlanError::InvalidParameter`] when `weight` is negative or not finite.
    pub fn with_inflation_weight(mut self, weight: f64) -> Result<Self, PlanError> {
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(PlanError::invalid(
                "inflation_weight",
                format!("must be finite and at least 0, got {weight}"),
            ));
        }
        self.inflation_weight = weight as f32;
        Ok(self)
    }

    /// The inflation weight ([`Self::with_inflation_weight`]).
    pub fn inflation_weight(&self) -> f64 {
        f64::from(self.inflation_weight)
    }

    /// The extra cost per metre of entering a cell `clearance_m` from the nearest
    /// occupied cell's centre (0 where the base can turn, and for a disc).
    fn inflation(&self, clearance_m: f32) -> f32 {
        let band = (self.roomy_m - self.inner_m) as f32;
        if band <= 1e-6 || clearance_m >= self.roomy_m as f32 {
            return 0.0;
        }
        self.inflation_weight * ((self.roomy_m as f32 - clearance_m) / band).clamp(0.0, 1.0)
    }

    /// Whether a search with these cells needs the map's clearance.
    fn inflates(&self) -> bool {
        self.inflation_weight > 0.0 && self.roomy_m - self.inner_m > 1e-6
    }

    /// Whether the base standing on `cell` at heading `k` (eighths of a turn from +x)
    /// is closer than half a cell to an occupied cell's centre.
    pub fn blocked_at(&self, occupied: &Grid<bool>, cell: Cell, k: usize) -> bool {
        !self.check(occupied).stands(cell, k % 8)
    }

    /// Whether turning in place on `cell` from heading `a` to `b` sweeps the base that
    /// close to one (the outline at `a` is taken as clear; a half turn may go either
    /// way).
    pub fn turn_blocked(&self, occupied: &Grid<bool>, cell: Cell, a: usize, b: usize) -> bool {
        !self.check(occupied).turns(cell, a % 8, b % 8)
    }

    fn check<'a>(&'a self, occupied: &'a Grid<bool>) -> Check<'a> {
        Check {
            occupied,
            cells: self,
            exempt: Point2::new(f64::INFINITY, f64::INFINITY),
        }
    }
}

/// The cheapest 8-connected path from `start` to `goal` over navigable cells (`nav`,
/// obstacles inflated by the footprint's inscribed radius) along which the whole
/// footprint stays clear of `occupied` cells: at each cell it enters, at the heading
/// it moves in, and through each turn in place where the heading changes. Occupied
/// cells within the circumscribed radius of `start` do not count (the base may move
/// off what it touches where it stands). The base may start at any heading on `start`
/// and end at any on `goal`; turns cost no distance.
///
/// Steps cost their length, more near obstacles for a base whose circumscribed radius
/// exceeds its inscribed one ([`FootprintCells::with_inflation_weight`]). The
/// cheapest path by A* over cells is tried first and returned when the outline fits
/// along it (in open space it always does, and the search costs what A* costs, with
/// the inflation a distance transform of the map more); otherwise a search over cells
/// and the eight headings finds the cheapest path that fits, or [`PlanError::NoPath`]
/// (also after [`MAX_LATTICE_STATES`] settled states).
pub fn astar_footprint(
    nav: &Grid<bool>,
    occupied: &Grid<bool>,
    cells: &FootprintCells,
    start: Cell,
    goal: Cell,
) -> Result<GridPath, PlanError> {
    astar_footprint_near(nav, occupied, cells, start, goal, 0.0)
}

/// [`astar_footprint`] to any cell within `reach_m` of `goal` (between cell centres)
/// where the outline fits: where a base that is not a disc cannot stand on the goal
/// itself (a frontier point beside a wall, the cell before an object), it ends as
/// close as it fits, as a navigator that counts a point reached that close wants.
/// When A*'s path to `goal` stops fitting within `reach_m` of it, the part that
/// fits is the path. With `reach_m` 0 it is [`astar_footprint`].
///
/// # Errors
/// [`PlanError::InvalidParameter`] when `reach_m` is negative or not finite, and
/// those of [`astar_footprint`].
pub fn astar_footprint_near(
    nav: &Grid<bool>,
    occupied: &Grid<bool>,
    cells: &FootprintCells,
    start: Cell,
    goal: Cell,
    reach_m: f64,
) -> Result<GridPath, PlanError> {
    if !(reach_m.is_finite() && reach_m >= 0.0) {
        return Err(PlanError::invalid(
            "reach_m",
            format!("must be finite and at least 0, got {reach_m}"),
        ));
    }
    let s = nav.spec();
    if occupied.spec() != s {
        return Err(PlanError::InvalidParameter {
            what: "occupied",
            reason: "the occupied grid and the navigable grid differ in size".into(),
        });
    }
    let res = s.resolution_m() as f32;
    let clearance = cells
        .inflates()
        .then(|| ssmg_map::distance_transform_m(occupied));
    let step = |j: usize, c: f32| match &clearance {
        Some(d) => c * res * (1.0 + cells.inflation(d.data()[j])),
        None => c * res,
    };
    let first = crate::grid_search::astar_with(nav, start, goal, step)?;
    let check = Check {
        occupied,
        cells,
        exempt: s.cell_center(start),
    };
    let fit = check.fitting(&first.cells);
    if fit == first.cells.len() {
        return Ok(first);
    }
    let near = |c: Cell| (s.cell_center(c) - s.cell_center(goal)).norm() <= reach_m + 1e-9;
    if fit > 1 && near(first.cells[fit - 1]) {
        return Ok(GridPath::of_cells(first.cells[..fit].to_vec(), s));
    }
    lattice(nav, &check, start, goal, reach_m, step)
}

/// The inflation weight [`FootprintCells::new`] starts with: a step beside the
/// navigable mask's edge costs twice its length.
pub const DEFAULT_INFLATION_WEIGHT: f64 = 1.0;

/// Most states the search over headings settles before it gives up: eight headings of
/// a 250 x 250-cell region (a 12.5 m square at 5 cm).
pub const MAX_LATTICE_STATES: usize = 500_000;

/// The occupied cells a path is checked against, less those near where it starts.
struct Check<'a> {
    occupied: &'a Grid<bool>,
    cells: &'a FootprintCells,
    exempt: Point2<f64>,
}

impl Check<'_> {
    fn any(&self, cell: Cell, offsets: &[(i64, i64)]) -> bool {
        let s = self.occupied.spec();
        let (w, h) = (s.width() as i64, s.height() as i64);
        let (x, y) = (cell.ix as i64, cell.iy as i64);
        let d = self.occupied.data();
        let res = s.resolution_m();
        let r2 = self.cells.roomy_m * self.cells.roomy_m;
        let o = s.origin_xy();
        offsets.iter().any(|&(dx, dy)| {
            let (nx, ny) = (x + dx, y + dy);
            nx >= 0 && ny >= 0 && nx < w && ny < h && d[(ny * w + nx) as usize] && {
                let cx = o[0] + (nx as f64 + 0.5) * res - self.exempt.x;
                let cy = o[1] + (ny as f64 + 0.5) * res - self.exempt.y;
                cx * cx + cy * cy >= r2
            }
        })
    }

    fn stands(&self, cell: Cell, k: usize) -> bool {
        !self.any(cell, &self.cells.at[k])
    }

    fn turns(&self, cell: Cell, a: usize, b: usize) -> bool {
        if a == b {
            return true;
        }
        let ccw = self.any(cell, &self.cells.turn[a * 8 + b]);
        !ccw || ((b + 8 - a) % 8 == 4 && !self.any(cell, &self.cells.half_cw[a]))
    }

    /// How many cells of `path`, from its start, the outline fits along: at each at
    /// the heading it is entered in, and through each change of heading (all of them
    /// when it fits along the whole path).
    fn fitting(&self, path: &[Cell]) -> usize {
        let heading = |a: Cell, b: Cell| {
            let d = (b.ix as i64 - a.ix as i64, b.iy as i64 - a.iy as i64);
            HEADINGS.iter().position(|&h| h == d)
        };
        let mut last: Option<usize> = None;
        for (i, w) in path.windows(2).enumerate() {
            let Some(k) = heading(w[0], w[1]) else {
                return i + 1;
            };
            if last.is_some_and(|l| !self.turns(w[0], l, k)) || !self.stands(w[1], k) {
                return i + 1;
            }
            last = Some(k);
        }
        path.len()
    }
}

/// A* over (cell, heading) states.
fn lattice(
    nav: &Grid<bool>,
    check: &Check<'_>,
    start: Cell,
    goal: Cell,
    reach_m: f64,
    step_cost: impl Fn(usize, f32) -> f32,
) -> Result<GridPath, PlanError> {
    let s = nav.spec();
    let (Some(si), Some(_)) = (s.index(start), s.index(goal)) else {
        return Err(PlanError::NoPath);
    };
    // States fit in 32 bits (eight per cell of at most 2^28), as the keys pack them.
    if s.len() > 1 << 28 {
        return Err(PlanError::NoPath);
    }
    LATTICE.with_borrow_mut(|scratch| {
        scratch.begin(s.len() * 8);
        lattice_on(nav, check, si, (goal, reach_m), step_cost, scratch)
    })
}

/// The search from cell index `si` to any cell within `reach_m` of `goal`.
fn lattice_on(
    nav: &Grid<bool>,
    check: &Check<'_>,
    si: usize,
    (goal, reach_m): (Cell, f64),
    step_cost: impl Fn(usize, f32) -> f32,
    sc: &mut LatticeScratch,
) -> Result<GridPath, PlanError> {
    let s = nav.spec();
    let res = s.resolution_m() as f32;
    let (w, h) = (s.width() as i64, s.height() as i64);
    // Admissible to the nearest cell within reach: an octile distance is at most
    // 1.0824 times the Euclidean one (sqrt(4 - 2 sqrt 2)).
    let slack = (reach_m * 1.0824) as f32;
    let heur = |i: usize| (octile_m(s.cell_at(i), goal, res) - slack).max(0.0);
    let goal_in_world = s.cell_center(goal);
    let reached = |i: usize| (s.cell_center(s.cell_at(i)) - goal_in_world).norm() <= reach_m + 1e-9;
    let mut open = BinaryHeap::new();
    // Cost bits above the state, as the grid search packs its keys.
    let key = |cost: f32, state: usize| Reverse((u64::from(cost.to_bits()) << 32) | state as u64);
    for k in 0..8 {
        let st = si * 8 + k;
        sc.relax(st, 0.0, st);
        open.push(key(heur(si), st));
    }
    let nd = nav.data();
    let mut settled = 0;
    while let Some(Reverse(top)) = open.pop() {
        let st = (top & u64::from(u32::MAX)) as usize;
        let (i, k) = (st / 8, st % 8);
        if sc.is_closed(st) {
            continue;
        }
        sc.closed[st] = true;
        let g_here = sc.g(st);
        if reached(i) {
            return Ok(sc.path(st, s));
        }
        settled += 1;
        if settled > MAX_LATTICE_STATES {
            break;
        }
        let cell = s.cell_at(i);
        let (x, y) = (cell.ix as i64, cell.iy as i64);
        let free = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h && nd[(y * w + x) as usize];
        for (d, &(dx, dy)) in HEADINGS.iter().enumerate() {
            let (nx, ny) = (x + dx, y + dy);
            if !free(nx, ny) || (dx != 0 && dy != 0 && !(free(x + dx, y) && free(x, y + dy))) {
                continue;
            }
            let j = (ny * w + nx) as usize;
            let nst = j * 8 + d;
            let step = if dx != 0 && dy != 0 {
                std::f32::consts::SQRT_2
            } else {
                1.0
            };
            let ng = g_here + step_cost(j, step);
            if sc.g(nst) <= ng || !check.turns(cell, k, d) {
                continue;
            }
            let stands = sc.stands(nst).unwrap_or_else(|| {
                let known = check.stands(s.cell_at(j), d);
                sc.set_stands(nst, known);
                known
            });
            if stands {
                sc.relax(nst, ng, st);
                open.push(key(ng + heur(j), nst));
            }
        }
    }
    Err(PlanError::NoPath)
}

/// The lattice search's per-state arrays, kept between searches on a thread
/// ([`Stamps`], as A*'s): a search touches a small part of eight times the map's
/// cells, and hashing them was half its cost.
#[derive(Default)]
struct LatticeScratch {
    stamps: Stamps,
    g: Vec<f32>,
    came: Vec<u32>,
    closed: Vec<bool>,
    // Whether the outline stands clear in the state: 0 not yet checked, 1 yes, 2 no;
    // valid under the state's stamp like the rest.
    stands: Vec<u8>,
}

thread_local! {
    static LATTICE: std::cell::RefCell<LatticeScratch> = std::cell::RefCell::default();
}

impl LatticeScratch {
    fn begin(&mut self, len: usize) {
        if self.stamps.begin(len) {
            self.g = vec![f32::INFINITY; len];
            self.came = vec![0; len];
            self.closed = vec![false; len];
            self.stands = vec![0; len];
        }
    }

    fn touch(&mut self, st: usize) {
        if self.stamps.mark(st) {
            self.g[st] = f32::INFINITY;
            self.came[st] = st as u32;
            self.closed[st] = false;
            self.stands[st] = 0;
        }
    }

    fn g(&self, st: usize) -> f32 {
        if self.stamps.current(st) {
            self.g[st]
        } else {
            f32::INFINITY
        }
    }

    fn is_closed(&self, st: usize) -> bool {
        self.stamps.current(st) && self.closed[st]
    }

    /// A cheaper way into `st`: it is open again (f32 sums along two paths of one
    /// length can differ in the last bit).
    fn relax(&mut self, st: usize, g: f32, from: usize) {
        self.touch(st);
        self.g[st] = g;
        self.came[st] = from as u32;
        self.closed[st] = false;
    }

    fn stands(&self, st: usize) -> Option<bool> {
        (self.stamps.current(st) && self.stands[st] != 0).then(|| self.stands[st] == 1)
    }

    fn set_stands(&mut self, st: usize, known: bool) {
        self.touch(st);
        self.stands[st] = if known { 1 } else { 2 };
    }

    fn path(&self, end: usize, s: &ssmg_map::GridSpec) -> GridPath {
        let mut states = vec![end];
        while let Some(&last) = states.last() {
            let prev = self.came[last] as usize;
            if prev == last {
                break;
            }
            states.push(prev);
        }
        states.reverse();
        GridPath::of_cells(states.iter().map(|&st| s.cell_at(st / 8)).collect(), s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::astar;
    use proptest::prelude::*;
    use ssmg_map::GridSpec;

    fn rect() -> Footprint {
        Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]]).unwrap()
    }

    /// A room of walls with a wall across at x = 20 cells holding a door `door` cells
    /// wide.
    fn door_room(door: usize) -> Grid<bool> {
        let mut occ = room();
        for k in 0..41 {
            if !(20 - door / 2..20 - door / 2 + door).contains(&k) {
                occ[Cell::new(20, k)] = true;
            }
        }
        occ
    }

    fn nav_for(occ: &Grid<bool>, f: &Footprint) -> Grid<bool> {
        let clear = ssmg_map::farther_than_m(occ, (f.inscribed_radius_m() + 0.025) as f32);
        let data = occ
            .data()
            .iter()
            .zip(clear.data())
            .map(|(&o, &c)| !o && c)
            .collect();
        Grid::from_vec(*occ.spec(), data).unwrap()
    }

    #[test]
    fn a_rectangle_passes_a_door_wider_than_itself_and_not_a_narrower_one() {
        let f = rect();
        let cells = FootprintCells::new(&f, 0.05);
        let (start, goal) = (Cell::new(8, 20), Cell::new(32, 20));
        // 11 free cells between wall cells 12 cells apart: 0.6 m, wider than 0.4 m.
        let wide = door_room(11);
        let p = astar_footprint(&nav_for(&wide, &f), &wide, &cells, start, goal).unwrap();
        assert_eq!(p.cells.first(), Some(&start));
        assert_eq!(p.cells.last(), Some(&goal));
        // 8 free cells (0.45 m between the wall cells' centres): inflation refuses it.
        let narrow = door_room(8);
        assert!(astar_footprint(&nav_for(&narrow, &f), &narrow, &cells, start, goal).is_err());
    }

    #[test]
    fn a_rectangle_cannot_turn_where_its_inscribed_disc_can() {
        // A 90 degree corner of a corridor 10 cells (0.45 m between wall centres... 0.5 m)
        // wide: the inscribed disc turns it, the rectangle's diagonal does not.
        let spec = GridSpec::new(0.05, [0.0, 0.0], 40, 40).unwrap();
        let mut occ = Grid::new(spec, true);
        for (x0, x1, y0, y1) in [(5, 35, 5, 13), (27, 35, 5, 35)] {
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    occ[Cell::new(ix, iy)] = false;
                }
            }
        }
        let f = rect();
        let nav = nav_for(&occ, &f);
        let (start, goal) = (Cell::new(9, 9), Cell::new(31, 31));
        assert!(astar(&nav, start, goal).is_ok());
        let cells = FootprintCells::new(&f, 0.05);
        assert_eq!(
            astar_footprint(&nav, &occ, &cells, start, goal),
            Err(PlanError::NoPath)
        );
        // Straight along the first leg it goes.
        assert!(astar_footprint(&nav, &occ, &cells, start, Cell::new(20, 9)).is_ok());
    }

    #[test]
    fn the_inflation_keeps_a_rectangles_path_where_it_can_turn_when_there_is_room() {
        // The start 0.25 m from the south wall (where the base can turn only because it
        // may move off what it touches), the goal 0.4 m from it.
        let occ = room();
        let f = rect();
        let nav = nav_for(&occ, &f);
        let (start, goal) = (Cell::new(8, 5), Cell::new(32, 8));
        let clearance = ssmg_map::distance_transform_m(&occ);
        let roomy = (f.circumscribed_radius_m() + 0.025) as f32;
        let shortest = FootprintCells::new(&f, 0.05)
            .with_inflation_weight(0.0)
            .unwrap();
        let flat = astar_footprint(&nav, &occ, &shortest, start, goal).unwrap();
        // The octile distance: 3 diagonal steps and 21 straight ones.
        let octile = (3.0 * std::f64::consts::SQRT_2 + 21.0) * 0.05;
        assert!((flat.length_m - octile).abs() < 1e-6, "{}", flat.length_m);
        let hugging = |p: &GridPath| {
            p.cells[3..]
                .iter()
                .filter(|&&c| clearance[c] < roomy)
                .count()
        };
        let cells = FootprintCells::new(&f, 0.05);
        assert!((cells.inflation_weight() - DEFAULT_INFLATION_WEIGHT).abs() < 1e-12);
        let kept = astar_footprint(&nav, &occ, &cells, start, goal).unwrap();
        // Off the wall within three cells, and as far from it as the corners reach
        // from there on: where the rectangle can turn in place.
        assert_eq!(hugging(&kept), 0, "{:?}", kept.cells);
        assert!(kept.length_m >= flat.length_m - 1e-9);
        assert_eq!(kept.cells.first(), Some(&start));
        assert_eq!(kept.cells.last(), Some(&goal));
    }

    /// A room 2 m across, walls one cell thick.
    fn room() -> Grid<bool> {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 41, 41).unwrap();
        let mut occ = Grid::new(spec, false);
        for k in 0..41 {
            for c in [
                Cell::new(k, 0),
                Cell::new(k, 40),
                Cell::new(0, k),
                Cell::new(40, k),
            ] {
                occ[c] = true;
            }
        }
        occ
    }

    #[test]
    fn a_rectangle_ends_as_near_a_corner_as_it_fits() {
        let (occ, f) = (room(), rect());
        let nav = nav_for(&occ, &f);
        let cells = FootprintCells::new(&f, 0.05);
        // 0.25 m from two walls: navigable for the inscribed disc, no heading of the
        // rectangle fits there.
        let (start, corner) = (Cell::new(20, 20), Cell::new(5, 5));
        assert!(nav[corner]);
        assert_eq!(
            astar_footprint(&nav, &occ, &cells, start, corner),
            Err(PlanError::NoPath)
        );
        let reach_m = 0.35;
        let p = astar_footprint_near(&nav, &occ, &cells, start, corner, reach_m).unwrap();
        let spec = *occ.spec();
        let end = *p.cells.last().unwrap();
        assert!((spec.cell_center(end) - spec.cell_center(corner)).norm() <= reach_m + 1e-9);
        let check = Check {
            occupied: &occ,
            cells: &cells,
            exempt: spec.cell_center(start),
        };
        assert_eq!(check.fitting(&p.cells), p.cells.len(), "{:?}", p.cells);
        // Reach 0 is the goal itself; a bad reach is an error.
        let open = Cell::new(25, 20);
        assert_eq!(
            astar_footprint_near(&nav, &occ, &cells, start, open, 0.0),
            astar_footprint(&nav, &occ, &cells, start, open)
        );
        for bad in [-0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                astar_footprint_near(&nav, &occ, &cells, start, corner, bad),
                Err(PlanError::InvalidParameter { .. })
            ));
        }
    }

    #[test]
    fn an_inflation_weight_that_is_negative_or_not_finite_is_refused() {
        let cells = FootprintCells::new(&rect(), 0.05);
        for w in [-0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                cells.clone().with_inflation_weight(w),
                Err(PlanError::InvalidParameter { .. })
            ));
        }
        let three = cells.with_inflation_weight(3.0).unwrap();
        assert!((three.inflation_weight() - 3.0).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_an_error() {
        let f = rect();
        let cells = FootprintCells::new(&f, 0.05);
        let occ = door_room(11);
        let nav = nav_for(&occ, &f);
        assert_eq!(
            astar_footprint(&nav, &occ, &cells, Cell::new(0, 0), Cell::new(30, 20)),
            Err(PlanError::StartBlocked)
        );
        assert_eq!(
            astar_footprint(&nav, &occ, &cells, Cell::new(8, 20), Cell::new(99, 20)),
            Err(PlanError::GoalBlocked)
        );
        let other = Grid::new(GridSpec::new(0.05, [0.0, 0.0], 5, 5).unwrap(), false);
        assert!(matches!(
            astar_footprint(&nav, &other, &cells, Cell::new(8, 20), Cell::new(30, 20)),
            Err(PlanError::InvalidParameter { .. })
        ));
    }

    /// A 30 x 30-cell grid with `walls` occupied: it, the mask navigable for `f`, and
    /// that mask's cells.
    fn scattered(walls: &[(usize, usize)], f: &Footprint) -> (Grid<bool>, Grid<bool>, Vec<Cell>) {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 30, 30).unwrap();
        let mut occ = Grid::new(spec, false);
        for &(x, y) in walls {
            occ[Cell::new(x, y)] = true;
        }
        let nav = nav_for(&occ, f);
        let free = (0..spec.len())
            .filter(|&i| nav.data()[i])
            .map(|i| spec.cell_at(i))
            .collect();
        (occ, nav, free)
    }

    proptest! {
        // A rectangle's case checks every cell of a path against every occupied cell.
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn a_disc_plans_what_astar_plans(
            walls in prop::collection::vec((1usize..29, 1usize..29), 0..40),
            r in 0.05f64..0.2,
            w in 0.0f64..5.0,
        ) {
            let spec = GridSpec::new(0.05, [0.0, 0.0], 30, 30).unwrap();
            let mut occ = Grid::new(spec, false);
            for (x, y) in walls { occ[Cell::new(x, y)] = true; }
            let f = Footprint::disc(r).unwrap();
            let nav = nav_for(&occ, &f);
            let free: Vec<Cell> = (0..spec.len()).filter(|&i| nav.data()[i]).map(|i| spec.cell_at(i)).collect();
            prop_assume!(free.len() >= 2);
            let (a, b) = (free[0], free[free.len() - 1]);
            // Whatever the inflation weight: a disc has no band to inflate.
            let cells = FootprintCells::new(&f, 0.05).with_inflation_weight(w).unwrap();
            let lattice = astar_footprint(&nav, &occ, &cells, a, b);
            let plain = astar(&nav, a, b);
            prop_assert_eq!(lattice.is_ok(), plain.is_ok());
            if let (Ok(l), Ok(p)) = (lattice, plain) {
                prop_assert_eq!(&l.cells, &p.cells);
                prop_assert!((l.length_m - p.length_m).abs() < 1e-6, "{} against {}", l.length_m, p.length_m);
            }
        }

        #[test]
        fn a_path_near_the_goal_ends_within_reach_and_fits_all_along(
            walls in prop::collection::vec((1usize..29, 1usize..29), 0..30),
            reach_m in 0.0f64..0.5,
        ) {
            let f = rect();
            let (occ, nav, free) = scattered(&walls, &f);
            let spec = *occ.spec();
            prop_assume!(free.len() >= 2);
            let cells = FootprintCells::new(&f, 0.05);
            let (a, b) = (free[0], free[free.len() - 1]);
            let exact = astar_footprint(&nav, &occ, &cells, a, b);
            let near = astar_footprint_near(&nav, &occ, &cells, a, b, reach_m);
            // Where the goal itself can be reached, so can a cell near it.
            prop_assert!(exact.is_err() || near.is_ok());
            if let Ok(p) = near {
                let end = *p.cells.last().unwrap();
                prop_assert!((spec.cell_center(end) - spec.cell_center(b)).norm() <= reach_m + 1e-9);
                let check = Check { occupied: &occ, cells: &cells, exempt: spec.cell_center(a) };
                prop_assert_eq!(check.fitting(&p.cells), p.cells.len());
            }
        }

        #[test]
        fn every_cell_of_a_rectangles_path_holds_its_outline_at_the_heading_it_moves(
            walls in prop::collection::vec((1usize..29, 1usize..29), 0..30),
        ) {
            let f = rect();
            let (occ, nav, free) = scattered(&walls, &f);
            let spec = *occ.spec();
            prop_assume!(free.len() >= 2);
            let cells = FootprintCells::new(&f, 0.05);
            if let Ok(p) = astar_footprint(&nav, &occ, &cells, free[0], free[free.len() - 1]) {
                for w in p.cells.windows(2) {
                    let (dx, dy) = (w[1].ix as i64 - w[0].ix as i64, w[1].iy as i64 - w[0].iy as i64);
                    let k = HEADINGS.iter().position(|&h| h == (dx, dy)).unwrap();
                    // Checked against the outline itself, not the offsets: brute force.
                    let c = spec.cell_center(w[1]);
                    let from = spec.cell_center(free[0]);
                    let exempt = f.circumscribed_radius_m() + 0.025;
                    for i in 0..spec.len() {
                        // Cells the base touches where it starts are exempt.
                        if occ.data()[i] && (spec.cell_center(spec.cell_at(i)) - from).norm() >= exempt {
                            let q = spec.cell_center(spec.cell_at(i)) - c;
                            prop_assert!(!f.near_point(k as f64 * std::f64::consts::FRAC_PI_4, Point2::from(q), 0.025),
                                "cell {:?} at heading {k} is within half a cell of {:?}", w[1], spec.cell_at(i));
                        }
                    }
                }
            }
        }
    }
}
