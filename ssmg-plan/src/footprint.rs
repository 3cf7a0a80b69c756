//! Paths for a base that is not a disc: A* over cells and headings that checks the
//! whole outline, and the turns in place between headings, where the circumscribed
//! disc would touch an obstacle.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

use nalgebra::Point2;
use ssmg_map::{Cell, Footprint, Grid};

use crate::PlanError;
use crate::grid_search::{GridPath, octile_m};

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
            at,
            turn,
            half_cw,
        }
    }

    /// The resolution the cells are for, metres.
    pub const fn resolution_m(&self) -> f64 {
        self.resolution_m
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

/// The shortest 8-connected path from `start` to `goal` over navigable cells (`nav`,
/// obstacles inflated by the footprint's inscribed radius) along which the whole
/// footprint stays clear of `occupied` cells: at each cell it enters, at the heading
/// it moves in, and through each turn in place where the heading changes. Occupied
/// cells within the circumscribed radius of `start` do not count (the base may move
/// off what it touches where it stands). The base may start at any heading on `start`
/// and end at any on `goal`; turns cost no distance.
///
/// [`crate::astar`]'s path is tried first and returned when the outline fits along it
/// (in open space it always does, and the search costs what A* costs); otherwise a
/// search over cells and the eight headings finds the shortest path that fits, or
/// [`PlanError::NoPath`] (also after [`MAX_LATTICE_STATES`] settled states).
pub fn astar_footprint(
    nav: &Grid<bool>,
    occupied: &Grid<bool>,
    cells: &FootprintCells,
    start: Cell,
    goal: Cell,
) -> Result<GridPath, PlanError> {
    let s = nav.spec();
    if occupied.spec() != s {
        return Err(PlanError::InvalidParameter {
            what: "occupied",
            reason: "the occupied grid and the navigable grid differ in size".into(),
        });
    }
    let plain = crate::astar(nav, start, goal)?;
    let check = Check {
        occupied,
        cells,
        exempt: s.cell_center(start),
    };
    if check.fits(&plain.cells) {
        return Ok(plain);
    }
    lattice(nav, &check, start, goal)
}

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

    /// Whether the outline fits at each cell of `path` at the heading it enters it in,
    /// and through each change of heading.
    fn fits(&self, path: &[Cell]) -> bool {
        let heading = |a: Cell, b: Cell| {
            let d = (b.ix as i64 - a.ix as i64, b.iy as i64 - a.iy as i64);
            HEADINGS.iter().position(|&h| h == d)
        };
        let mut last: Option<usize> = None;
        for w in path.windows(2) {
            let Some(k) = heading(w[0], w[1]) else {
                return false;
            };
            if last.is_some_and(|l| !self.turns(w[0], l, k)) || !self.stands(w[1], k) {
                return false;
            }
            last = Some(k);
        }
        true
    }
}

/// A* over (cell, heading) states.
fn lattice(
    nav: &Grid<bool>,
    check: &Check<'_>,
    start: Cell,
    goal: Cell,
) -> Result<GridPath, PlanError> {
    let s = nav.spec();
    let (Some(si), Some(gi)) = (s.index(start), s.index(goal)) else {
        return Err(PlanError::NoPath);
    };
    let res = s.resolution_m() as f32;
    let (w, h) = (s.width() as i64, s.height() as i64);
    let heur = |i: usize| octile_m(s.cell_at(i), goal, res);
    // A state is cell * 8 + heading: its cost, its predecessor, whether settled.
    let mut g: HashMap<usize, (f32, usize, bool)> = HashMap::new();
    let mut stands: HashMap<usize, bool> = HashMap::new();
    let mut open = BinaryHeap::new();
    // Cost bits above the state, as the grid search packs its keys (states fit in 32
    // bits: eight per cell of at most 2^28).
    let key = |cost: f32, state: usize| Reverse((u64::from(cost.to_bits()) << 32) | state as u64);
    for k in 0..8 {
        let st = si * 8 + k;
        g.insert(st, (0.0, st, false));
        open.push(key(heur(si), st));
    }
    let nd = nav.data();
    let mut settled = 0;
    while let Some(Reverse(top)) = open.pop() {
        let st = (top & u64::from(u32::MAX)) as usize;
        let (i, k) = (st / 8, st % 8);
        let Some(&(g_here, _, closed)) = g.get(&st) else {
            continue;
        };
        if closed {
            continue;
        }
        if let Some(e) = g.get_mut(&st) {
            e.2 = true;
        }
        if i == gi {
            return Ok(path_of(&g, st, s));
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
            let ng = g_here + step * res;
            if g.get(&nst).is_some_and(|e| e.0 <= ng) {
                continue;
            }
            if !check.turns(cell, k, d)
                || !*stands
                    .entry(nst)
                    .or_insert_with(|| check.stands(s.cell_at(j), d))
            {
                continue;
            }
            g.insert(nst, (ng, st, false));
            open.push(key(ng + heur(j), nst));
        }
    }
    Err(PlanError::NoPath)
}

fn path_of(g: &HashMap<usize, (f32, usize, bool)>, end: usize, s: &ssmg_map::GridSpec) -> GridPath {
    let mut states = vec![end];
    while let Some(&last) = states.last() {
        match g.get(&last) {
            Some(&(_, prev, _)) if prev != last => states.push(prev),
            _ => break,
        }
    }
    states.reverse();
    GridPath::of_cells(states.iter().map(|&st| s.cell_at(st / 8)).collect(), s)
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

    proptest! {
        // A rectangle's case checks every cell of a path against every occupied cell.
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn a_disc_plans_what_astar_plans(
            walls in prop::collection::vec((1usize..29, 1usize..29), 0..40),
            r in 0.05f64..0.2,
        ) {
            let spec = GridSpec::new(0.05, [0.0, 0.0], 30, 30).unwrap();
            let mut occ = Grid::new(spec, false);
            for (x, y) in walls { occ[Cell::new(x, y)] = true; }
            let f = Footprint::disc(r).unwrap();
            let nav = nav_for(&occ, &f);
            let free: Vec<Cell> = (0..spec.len()).filter(|&i| nav.data()[i]).map(|i| spec.cell_at(i)).collect();
            prop_assume!(free.len() >= 2);
            let (a, b) = (free[0], free[free.len() - 1]);
            let cells = FootprintCells::new(&f, 0.05);
            let lattice = astar_footprint(&nav, &occ, &cells, a, b);
            let plain = astar(&nav, a, b);
            prop_assert_eq!(lattice.is_ok(), plain.is_ok());
            if let (Ok(l), Ok(p)) = (lattice, plain) {
                prop_assert!((l.length_m - p.length_m).abs() < 1e-6, "{} against {}", l.length_m, p.length_m);
            }
        }

        #[test]
        fn every_cell_of_a_rectangles_path_holds_its_outline_at_the_heading_it_moves(
            walls in prop::collection::vec((1usize..29, 1usize..29), 0..30),
        ) {
            let spec = GridSpec::new(0.05, [0.0, 0.0], 30, 30).unwrap();
            let mut occ = Grid::new(spec, false);
            for (x, y) in walls { occ[Cell::new(x, y)] = true; }
            let f = rect();
            let nav = nav_for(&occ, &f);
            let free: Vec<Cell> = (0..spec.len()).filter(|&i| nav.data()[i]).map(|i| spec.cell_at(i)).collect();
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
