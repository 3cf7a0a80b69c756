//! The 2D occupancy grid built from posed depth frames by ray casting.
//!
//! Each cell holds log-odds evidence. A depth point whose height lies inside the
//! obstacle band is a hit; the cells on the ray from the sensor to the farthest
//! endpoint of each image column are misses. Misses can overturn earlier hits, so a
//! phantom obstacle (a person walking by, a depth artefact) clears once the robot sees
//! through it, which an add-only obstacle map never does.
//!
//! Each cell takes at most one update per frame (a hit beats a miss), so the evidence
//! does not depend on how many pixels happen to cross a cell.
//!
//! Why one file of this length: the grid, its per-frame integration (the hot loop of
//! every step), the incrementally kept navigable mask and the dirty rectangle share
//! the log-odds storage and its bookkeeping, which no other module may touch.

use std::collections::BTreeMap;

use glam::{Vec2, Vec3};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::grid::{growth_offset, resample_rows};
use crate::{
    Cell, CellRect, DepthFrame, DepthReading, Footprint, Grid, GridSpec, MapError,
    PinholeIntrinsics,
};

/// What a cell is believed to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CellState {
    /// Never observed, or observed with evidence too weak either way.
    Unknown,
    /// Observed free.
    Free,
    /// Observed occupied.
    Occupied,
}

/// Parameters of [`OccupancyGrid`]. Defaults are the method's settings.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OccupancyConfig {
    /// World z of the floor, metres.
    pub floor_z_m: f32,
    /// Points at least this far above the floor are obstacles...
    pub obstacle_min_height_m: f32,
    /// ...up to this height (the agent's height: anything higher is passed under).
    pub obstacle_max_height_m: f32,
    /// The sensor's near limit: a reading below it is too close and says nothing
    /// ([`crate::DepthReading`]).
    pub min_depth_m: f32,
    /// The sensor's usable range: a reading beyond it, or `+inf`, frees its ray up to
    /// this distance and marks nothing.
    pub max_depth_m: f32,
    /// Log-odds added for a hit.
    pub log_odds_hit: f32,
    /// Log-odds added for a miss (negative).
    pub log_odds_miss: f32,
    /// Lower clamp of the log-odds.
    pub log_odds_min: f32,
    /// Upper clamp of the log-odds.
    pub log_odds_max: f32,
    /// An observed cell with log-odds above this is occupied.
    pub occupied_above: f32,
    /// An observed cell with log-odds below this is free.
    pub free_below: f32,
    /// Radius of the agent's footprint, used to inflate obstacles (a round base; see
    /// `footprint` for any other).
    pub agent_radius_m: f64,
    /// The base's outline when it is not a disc: a convex polygon in the base frame
    /// (x forward, y left, metres, around the point it turns about), Nav2's
    /// `footprint` format, `[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]]`.
    /// Empty: a disc of `agent_radius_m`. When set, obstacles are inflated by its
    /// inscribed radius and paths check the whole outline where its circumscribed
    /// disc would touch an obstacle ([`crate::Footprint`]); `agent_radius_m` is then
    /// unused.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub footprint: Vec<[f64; 2]>,
    /// Use every n-th pixel of each row and column (1 = all pixels).
    pub pixel_stride: usize,
    /// How far the grid may grow from its centre when it was made, metres (half the
    /// side of the square it stays inside; at least the grid it was made with). A frame
    /// taken outside is refused ([`MapError::OutsideExtent`]), rays reaching past it
    /// are cut at its edge: whatever poses arrive, the grid holds at most
    /// `(2 max_extent_m / resolution)^2` cells (16 million at the defaults).
    #[serde(default = "default_max_extent_m")]
    pub max_extent_m: f64,
}

const fn default_max_extent_m() -> f64 {
    100.0
}

/// Largest [`OccupancyConfig::max_extent_m`]: an 800 m square, which at 5 cm cells is
/// [`crate::MAX_GRID_CELLS`].
pub const MAX_EXTENT_M: f64 = 400.0;

impl Default for OccupancyConfig {
    fn default() -> Self {
        Self {
            floor_z_m: 0.0,
            obstacle_min_height_m: 0.10,
            obstacle_max_height_m: 1.44,
            min_depth_m: 0.5,
            max_depth_m: 5.0,
            log_odds_hit: 0.85,
            log_odds_miss: -0.4,
            log_odds_min: -2.0,
            log_odds_max: 3.5,
            occupied_above: 0.5,
            free_below: -0.2,
            agent_radius_m: 0.17,
            footprint: Vec::new(),
            pixel_stride: 1,
            max_extent_m: default_max_extent_m(),
        }
    }
}

impl OccupancyConfig {
    /// Checks that every parameter is finite and the ranges are ordered.
    pub fn validate(&self) -> Result<(), MapError> {
        let finite = [
            self.floor_z_m,
            self.obstacle_min_height_m,
            self.obstacle_max_height_m,
            self.min_depth_m,
            self.max_depth_m,
            self.log_odds_hit,
            self.log_odds_miss,
            self.log_odds_min,
            self.log_odds_max,
            self.occupied_above,
            self.free_below,
        ]
        .iter()
        .all(|v| v.is_finite());
        let checks = [
            (
                finite && self.agent_radius_m.is_finite(),
                "all parameters must be finite",
            ),
            (
                self.obstacle_min_height_m < self.obstacle_max_height_m,
                "obstacle band is empty",
            ),
            (
                self.min_depth_m >= 0.0 && self.min_depth_m < self.max_depth_m,
                "depth range is empty",
            ),
            (self.log_odds_hit > 0.0, "log_odds_hit must be positive"),
            (self.log_odds_miss < 0.0, "log_odds_miss must be negative"),
            (
                self.log_odds_min < self.free_below
                    && self.free_below < self.occupied_above
                    && self.occupied_above < self.log_odds_max,
                "need log_odds_min < free_below < occupied_above < log_odds_max",
            ),
            (self.agent_radius_m >= 0.0, "agent_radius_m must be >= 0"),
            (self.pixel_stride >= 1, "pixel_stride must be >= 1"),
            (
                self.max_extent_m.is_finite()
                    && self.max_extent_m > 0.0
                    && self.max_extent_m <= MAX_EXTENT_M,
                "max_extent_m must be above 0 and at most 400",
            ),
        ];
        for (ok, reason) in checks {
            if !ok {
                return Err(MapError::invalid("occupancy config", reason));
            }
        }
        self.footprint().map(|_| ())
    }

    /// The base's outline: the polygon of `footprint`, or a disc of `agent_radius_m`.
    pub fn footprint(&self) -> Result<Footprint, MapError> {
        if self.footprint.is_empty() {
            Footprint::disc(self.agent_radius_m)
        } else {
            Footprint::polygon(&self.footprint)
        }
    }

    /// The largest [`pixel_stride`](Self::pixel_stride), at most 8, whose neighbouring
    /// rays are still at most half a cell of `resolution_m` apart at the sensor's range
    /// (`max_depth_m`), in both image directions: the same bound the rays' direction
    /// groups use, so the pixels left out add no direction the map can tell apart. 1
    /// for most cameras at 640 px and 90 degrees, 2 for a Kinect's 57 degrees at 640 x
    /// 480 with 5 cm cells and a 5 m range.
    pub fn half_cell_pixel_stride(&self, k: &PinholeIntrinsics, resolution_m: f64) -> usize {
        let focal_px = f64::from(k.fx().min(k.fy()));
        let stride = resolution_m * focal_px / (2.0 * f64::from(self.max_depth_m));
        if stride.is_finite() {
            stride.floor().clamp(1.0, 8.0) as usize
        } else {
            1
        }
    }
}

/// The cells one frame observed, with each cell's horizontal angle from the optical
/// axis: the field-of-view cone clipped by obstacles. The value map fuses over it.
#[derive(Debug, Clone)]
pub struct FrameFootprint {
    /// The grid the cells index into.
    pub spec: GridSpec,
    /// Observed cells (each once) and their angle from the optical axis, radians.
    pub cells: Vec<(Cell, f32)>,
    /// Horizontal field of view of the camera, radians.
    pub hfov_rad: f32,
    /// Cells this frame marked as hits.
    pub hits: usize,
}

/// Per-intrinsics constants of the inner loop, rebuilt only when the camera changes.
#[derive(Debug, Clone, Default)]
struct RayCache {
    intrinsics: Option<PinholeIntrinsics>,
    xn: Vec<f32>,
    yn: Vec<f32>,
    max_dir_norm: f32,
    /// Bins of horizontal direction per unit of [`diamond_angle`] (which runs over
    /// [0, 4) for a full turn).
    bins_per_unit: f32,
    bins: usize,
}

impl RayCache {
    fn update(&mut self, k: &PinholeIntrinsics, resolution_m: f64, max_depth_m: f32) {
        // Rays are grouped by direction finely enough that two rays of one group end
        // within half a cell of each other at the sensor's range: a bin is at most
        // 2 / bins_per_unit radians wide (the diamond angle grows by 1/2 to 1 unit a
        // radian). Whole bins a unit, so that the four quadrants' edges are bins' edges
        // and a bin never holds directions of two quadrants.
        let per_unit = (4.0 * f64::from(max_depth_m) / resolution_m)
            .ceil()
            .clamp(16.0, MAX_BINS as f64 / 4.0) as f32;
        if self.intrinsics.as_ref() == Some(k) && self.bins_per_unit.to_bits() == per_unit.to_bits()
        {
            return;
        }
        self.bins_per_unit = per_unit;
        self.bins = 4 * per_unit as usize;
        self.xn = (0..k.width()).map(|u| k.normalized_x(u)).collect();
        self.yn = (0..k.height()).map(|v| k.normalized_y(v)).collect();
        let corner = |u, v| Vec3::new(k.normalized_x(u), k.normalized_y(v), 1.0).length();
        self.max_dir_norm = corner(0, 0)
            .max(corner(k.width() - 1, 0))
            .max(corner(0, k.height() - 1))
            .max(corner(k.width() - 1, k.height() - 1));
        self.intrinsics = Some(*k);
    }

    /// The bin of a ray's horizontal direction, `None` for a (nearly) vertical ray.
    #[inline]
    fn bin(&self, dir: Vec3) -> Option<usize> {
        let s = dir.x.abs() + dir.y.abs();
        // A vertical ray ends above or below the sensor: it frees nothing around it.
        if s <= 1e-6 {
            return None;
        }
        let inv = 1.0 / s;
        let b = (diamond_angle(dir.x * inv, dir.y * inv) * self.bins_per_unit) as usize;
        Some(if b >= self.bins { b - self.bins } else { b })
    }
}

/// Most bins of horizontal direction a frame is grouped into.
const MAX_BINS: usize = 1 << 16;

/// A monotonic stand-in for the angle of the unit-L1 direction `(x, y)`
/// (`|x| + |y| = 1`), in [0, 4) for a full turn counter-clockwise from +x, with the
/// quadrants' edges at whole numbers: no trigonometry in the per-pixel loop.
#[inline]
fn diamond_angle(x: f32, y: f32) -> f32 {
    if y >= 0.0 { 1.0 - x } else { 3.0 + x }
}

/// What a group of rays (an image column, or a bin of horizontal direction) proves:
/// the farthest endpoint, the nearest hit in the band, the lowest ray, and the first
/// image column among them.
#[derive(Debug, Clone, Copy)]
struct RayGroup {
    /// The two farthest endpoints, farthest first: squared horizontal distance from
    /// the sensor (-1: none) and point.
    far: [(f32, Vec2); 2],
    /// Squared horizontal distance of the nearest hit in the band.
    near_hit_r2: f32,
    /// The lowest ray: most downward per horizontal length, as `z / (|x| + |y|)`.
    low_slope: f32,
    low_dir: Vec3,
    first_col: u32,
}

impl RayGroup {
    const EMPTY: Self = Self {
        far: [(-1.0, Vec2::ZERO); 2],
        near_hit_r2: f32::INFINITY,
        low_slope: f32::INFINITY,
        low_dir: Vec3::ZERO,
        first_col: u32::MAX,
    };

    /// An endpoint at squared distance `r2`, kept if among the two farthest.
    #[inline]
    fn offer(&mut self, r2: f32, xy: Vec2) {
        if r2 > self.far[0].0 {
            self.far[1] = self.far[0];
            self.far[0] = (r2, xy);
        } else if r2 > self.far[1].0 {
            self.far[1] = (r2, xy);
        }
    }

    /// Where the group's free space ends: its second-farthest endpoint, so that one
    /// stray reading (a sensor's far outlier, such as a `16UC1` 65535) cannot free a
    /// line through a wall; the farthest where the group has one ray.
    fn end(&self) -> Vec2 {
        if self.far[1].0 >= 0.0 {
            self.far[1].1
        } else {
            self.far[0].1
        }
    }

    /// Takes in `other`'s rays; on ties the rays already here win.
    #[inline]
    fn merge(&mut self, other: &Self) {
        self.offer(other.far[0].0, other.far[0].1);
        self.offer(other.far[1].0, other.far[1].1);
        self.near_hit_r2 = self.near_hit_r2.min(other.near_hit_r2);
        if other.low_slope < self.low_slope {
            self.low_slope = other.low_slope;
            self.low_dir = other.low_dir;
        }
        self.first_col = self.first_col.min(other.first_col);
    }
}

/// The slope [`RayGroup::low_slope`] compares.
#[inline]
fn slope(dir: Vec3) -> f32 {
    dir.z / (dir.x.abs() + dir.y.abs())
}

/// One frame's rays grouped by horizontal direction in the world.
///
/// The direction of the rays of an image column turns monotonically along it, so a
/// column whose top and bottom rays fall in one bin has all its rays there: its rays
/// are gathered per column in pass 1 and join the bin whole, its lowest ray one of
/// the first and last that reached anything (the case of every upright or pitched
/// camera, at the per-column cost). The rays of a column spread over several bins (a
/// rolled camera) go to their bins one by one.
#[derive(Debug, Clone, Default)]
struct RayBins {
    bins: Vec<RayGroup>,
    /// Bins reached this frame.
    touched: Vec<u32>,
    /// The columns whose rays lie in one bin, and those spread over several.
    whole: Vec<Column>,
    spread: Vec<Column>,
}

/// An image column in pass 1.
#[derive(Debug, Clone, Copy)]
struct Column {
    /// Its pixel column, and its index among the columns read.
    u: usize,
    j: u32,
    /// Its ray where the normalised image y is 0 (a row's ray adds `c1` times its y).
    dir: Vec3,
    /// The bin of the rays gathered (a spread column's current run of rows), what they
    /// prove, and the first and last row of a ray that reached anything (`u32::MAX`:
    /// none).
    bin: u32,
    group: RayGroup,
    first: u32,
    last: u32,
    /// For a spread column: whether its runs' ends are found by bisection, and the last
    /// row of the current run (a run begins at a row after it; `u32::MAX`: none, or
    /// every ray asked).
    bisect: bool,
    run_end: u32,
}

impl Column {
    /// The ray of row `v`, ending at `p` (grid-local) at squared horizontal distance
    /// `r2`, on a surface in the band or not.
    #[inline]
    fn take(&mut self, v: u32, p: Vec3, r2: f32, in_band: bool) {
        if in_band {
            self.group.near_hit_r2 = self.group.near_hit_r2.min(r2);
        }
        self.group.offer(r2, p.truncate());
        self.first = self.first.min(v);
        self.last = v;
    }
}

impl RayBins {
    /// Empties what last frame left and sorts the columns of this one: `bins` bins,
    /// the columns of `geo`, whose rays run from `c1 * top` to `c1 * bottom` off their
    /// direction.
    fn reset(&mut self, rays: &RayCache, geo: &FrameGeometry, top: Vec3, bottom: Vec3) {
        let rows = geo.rows.max(2);
        if self.bins.len() == rays.bins {
            for &b in &self.touched {
                self.bins[b as usize] = RayGroup::EMPTY;
            }
        } else {
            self.bins = vec![RayGroup::EMPTY; rays.bins];
        }
        self.touched.clear();
        self.whole.clear();
        self.spread.clear();
        for (j, (&u, &dir)) in geo.cols.iter().zip(&geo.col_dir).enumerate() {
            let (a, b) = (dir + top, dir + bottom);
            let (ends, bin) = match (rays.bin(a), rays.bin(b)) {
                (Some(x), Some(y)) if x == y => (1, Some(x as u32)),
                (Some(x), Some(y)) => (x.abs_diff(y).min(rays.bins - x.abs_diff(y)) + 1, None),
                _ => (usize::MAX, None),
            };
            let column = Column {
                u,
                j: j as u32,
                dir,
                bin: bin.unwrap_or(u32::MAX),
                group: RayGroup::EMPTY,
                first: u32::MAX,
                last: u32::MAX,
                // A bisection costs about log2(rows) bins a run; asking every ray costs
                // one a row.
                bisect: ends.saturating_mul(rows.ilog2() as usize + 1) < rows / 2,
                run_end: u32::MAX,
            };
            if bin.is_some() {
                self.whole.push(column);
            } else {
                self.spread.push(column);
            }
        }
    }
}

/// Adds a group to bin `b`.
#[inline]
fn add_to_bin(bins: &mut [RayGroup], touched: &mut Vec<u32>, b: usize, group: &RayGroup) {
    let bin = &mut bins[b];
    if bin.first_col == u32::MAX {
        touched.push(b as u32);
    }
    bin.merge(group);
}

/// A growing 2D occupancy grid with log-odds evidence.
///
/// ```
/// use ssmg_map::{GridSpec, OccupancyConfig, OccupancyGrid, CellState};
/// use nalgebra::Point2;
/// let spec = GridSpec::centered(0.05, [0.0, 0.0], 200)?;
/// let grid = OccupancyGrid::new(spec, OccupancyConfig::default())?;
/// assert_eq!(grid.state_at(Point2::new(1.0, 1.0)), Some(CellState::Unknown));
/// # Ok::<(), ssmg_map::MapError>(())
/// ```
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    config: OccupancyConfig,
    // The config's footprint, built once.
    footprint: Footprint,
    spec: GridSpec,
    /// The world rectangle the grid may grow inside: `[min_x, min_y, max_x, max_y]`.
    extent: [f64; 4],
    log_odds: Vec<f32>,
    observed: Vec<bool>,
    // Whether a ray ever reached the cell's column below the band's bottom (or hit in
    // the band): cells cleared only from close by, where the camera cannot see the
    // floor, are free but not `seen_low`.
    seen_low: Vec<bool>,
    // Cells marked occupied by contact (`mark_contact`), by index: the state each had
    // before and its stamp then. A ray that updates the cell changes its stamp, which
    // makes the mark sight's evidence (checked when a mark is read, so the ray loops
    // do no work for it); `set_state` drops the mark. A few hundred at most: bumps.
    contacts: BTreeMap<usize, ContactMark>,
    // Per-cell frame stamp: 2 * frame for a miss this frame, 2 * frame + 1 for a hit.
    stamp: Vec<u32>,
    frame: u32,
    dirty: Option<CellRect>,
    observed_rect: Option<CellRect>,
    rays: RayCache,
    // Scratch of `integrate`, kept so a frame allocates little.
    ray_bins: RayBins,
    // The navigable mask as of the last `navigable` call, and what changed since.
    nav: Option<Grid<bool>>,
    nav_dirty: Option<CellRect>,
    // The frontier cells as of the last `frontier_cells` call, and what changed since.
    frontier: Option<Grid<bool>>,
    frontier_dirty: Option<CellRect>,
}

/// A cell marked occupied by contact: what it was before, and its stamp then.
#[derive(Debug, Clone, Copy)]
struct ContactMark {
    before: CellState,
    stamp: u32,
}

impl OccupancyGrid {
    /// An all-unknown grid.
    pub fn new(spec: GridSpec, config: OccupancyConfig) -> Result<Self, MapError> {
        config.validate()?;
        let footprint = config.footprint()?;
        Ok(Self {
            extent: extent_of(&spec, config.max_extent_m),
            config,
            footprint,
            spec,
            log_odds: vec![0.0; spec.len()],
            observed: vec![false; spec.len()],
            seen_low: vec![false; spec.len()],
            contacts: BTreeMap::new(),
            stamp: vec![0; spec.len()],
            frame: 0,
            dirty: None,
            observed_rect: None,
            rays: RayCache::default(),
            ray_bins: RayBins::default(),
            nav: None,
            nav_dirty: None,
            frontier: None,
            frontier_dirty: None,
        })
    }

    /// A grid holding the given states (e.g. a loaded map file), with full-strength
    /// evidence so that a few frames do not overturn them.
    pub fn from_states(
        states: &Grid<CellState>,
        config: OccupancyConfig,
    ) -> Result<Self, MapError> {
        let mut grid = Self::new(*states.spec(), config)?;
        for (i, s) in states.data().iter().enumerate() {
            grid.set_state_index(i, *s);
        }
        grid.dirty = Some(grid.spec.full_rect());
        Ok(grid)
    }

    /// The grid's geometry (changes when the grid grows).
    pub const fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// The parameters.
    pub const fn config(&self) -> &OccupancyConfig {
        &self.config
    }

    /// The base's outline ([`OccupancyConfig::footprint`]).
    pub const fn footprint(&self) -> &Footprint {
        &self.footprint
    }

    /// Number of frames integrated.
    pub const fn frames(&self) -> u32 {
        self.frame
    }

    /// The state of a cell, `None` outside the grid.
    pub fn state(&self, cell: Cell) -> Option<CellState> {
        self.spec.index(cell).map(|i| self.state_index(i))
    }

    /// The state of the cell holding a world point, `None` outside the grid.
    pub fn state_at(&self, point_in_world: Point2<f64>) -> Option<CellState> {
        self.spec
            .cell_of(point_in_world)
            .and_then(|c| self.state(c))
    }

    /// Whether the camera ever saw the cell down to the bottom of the obstacle band (a
    /// hit in the band, or a ray that reached that low over it). A cell made free only
    /// by rays from close by (where a level camera cannot see the floor) is free but
    /// not seen low: a low object there may have gone unseen. `None` outside the grid.
    pub fn seen_low(&self, cell: Cell) -> Option<bool> {
        self.spec.index(cell).map(|i| self.seen_low[i])
    }

    /// Every cell's log-odds evidence, row-major (for saving a map to resume from).
    pub fn log_odds_data(&self) -> &[f32] {
        &self.log_odds
    }

    /// Whether each cell was ever observed, row-major (for saving a map).
    pub fn observed_data(&self) -> &[bool] {
        &self.observed
    }

    /// A grid rebuilt from saved evidence ([`Self::log_odds_data`],
    /// [`Self::observed_data`]). Checks the lengths against `spec` and that every
    /// log-odds value is finite and within the config's clamp range; the whole grid is
    /// marked dirty so derived data gets recomputed. Saved evidence does not say which
    /// cells a contact marked ([`Self::mark_contact`]): they are read as sight's.
    pub fn from_evidence(
        spec: GridSpec,
        config: OccupancyConfig,
        log_odds: Vec<f32>,
        observed: Vec<bool>,
    ) -> Result<Self, MapError> {
        let (lo, hi) = (config.log_odds_min, config.log_odds_max);
        let mut grid = Self::new(spec, config)?;
        if log_odds.len() != spec.len() || observed.len() != spec.len() {
            return Err(MapError::invalid(
                "occupancy evidence",
                format!(
                    "{} log-odds and {} observed flags for {} cells",
                    log_odds.len(),
                    observed.len(),
                    spec.len()
                ),
            ));
        }
        if let Some(bad) = log_odds.iter().find(|v| !(lo..=hi).contains(*v)) {
            return Err(MapError::invalid(
                "occupancy evidence",
                format!("log-odds {bad} outside [{lo}, {hi}]"),
            ));
        }
        // Row by row: the first and last observed cell of each row bound the rectangle.
        for (iy, row) in observed.chunks_exact(spec.width()).enumerate() {
            if let (Some(a), Some(b)) = (row.iter().position(|&o| o), row.iter().rposition(|&o| o))
            {
                include(&mut grid.observed_rect, Cell::new(a, iy));
                include(&mut grid.observed_rect, Cell::new(b, iy));
            }
        }
        grid.log_odds = log_odds;
        grid.seen_low.clone_from(&observed);
        grid.observed = observed;
        grid.dirty = Some(spec.full_rect());
        Ok(grid)
    }

    /// The log-odds evidence of a cell, `None` outside.
    pub fn log_odds(&self, cell: Cell) -> Option<f32> {
        self.spec.index(cell).map(|i| self.log_odds[i])
    }

    #[inline]
    pub(crate) fn state_index(&self, i: usize) -> CellState {
        if !self.observed[i] {
            CellState::Unknown
        } else if self.log_odds[i] > self.config.occupied_above {
            CellState::Occupied
        } else if self.log_odds[i] < self.config.free_below {
            CellState::Free
        } else {
            CellState::Unknown
        }
    }

    /// Overwrites a cell's state with full-strength evidence (`Unknown` forgets it).
    pub fn set_state(&mut self, cell: Cell, state: CellState) -> Result<(), MapError> {
        let i = self.index_of(cell)?;
        self.set_state_index(i, state);
        self.mark_dirty(cell);
        Ok(())
    }

    /// Marks a cell occupied by contact: the robot ran into something there that the
    /// camera did not show (a low object, a corner seen only from too close). The cell
    /// is occupied at full strength, as [`Self::set_state`] makes it, and remembered
    /// as contact evidence, which [`Self::clear_contacts_near`] can take back, until a
    /// ray or `set_state` on the cell says otherwise.
    pub fn mark_contact(&mut self, cell: Cell) -> Result<(), MapError> {
        let i = self.index_of(cell)?;
        let before = self
            .contact_at(i)
            .map_or_else(|| self.state_index(i), |m| m.before);
        self.overwrite_keeping_seen_low(i, CellState::Occupied);
        self.contacts.insert(
            i,
            ContactMark {
                before,
                stamp: self.stamp[i],
            },
        );
        Ok(())
    }

    /// Whether a cell's occupancy is contact evidence ([`Self::mark_contact`]); `None`
    /// outside the grid.
    pub fn is_contact(&self, cell: Cell) -> Option<bool> {
        self.spec.index(cell).map(|i| self.contact_at(i).is_some())
    }

    /// Takes back the contact evidence within `radius_m` of `center`: each such cell
    /// gets the state it had before it was marked (free at full strength, or
    /// unknown). For a robot whose own bumps have closed every way out of where it
    /// stands. Returns how many cells were cleared.
    pub fn clear_contacts_near(&mut self, center: Point2<f64>, radius_m: f64) -> usize {
        // Marks a ray has overturned since are sight's evidence now: forgotten.
        let stamp = &self.stamp;
        self.contacts.retain(|&i, m| stamp[i] == m.stamp);
        let spec = self.spec;
        let near: Vec<(usize, CellState)> = self
            .contacts
            .iter()
            .filter(|&(&i, _)| (spec.cell_center(spec.cell_at(i)) - center).norm() <= radius_m)
            .map(|(&i, m)| (i, m.before))
            .collect();
        for &(i, before) in &near {
            self.overwrite_keeping_seen_low(i, before);
        }
        near.len()
    }

    /// The world rectangle the grid may grow inside, `[min_x, min_y, max_x, max_y]`
    /// metres ([`OccupancyConfig::max_extent_m`] around the centre it began with).
    pub const fn extent(&self) -> [f64; 4] {
        self.extent
    }

    fn outside_extent(&self, p: Point2<f64>) -> MapError {
        let [x0, y0, x1, y1] = self.extent;
        MapError::OutsideExtent {
            x_m: p.x,
            y_m: p.y,
            center_x_m: f64::midpoint(x0, x1),
            center_y_m: f64::midpoint(y0, y1),
            extent_m: self.config.max_extent_m,
        }
    }

    /// The index of a cell, or an error naming it when it is outside the grid.
    fn index_of(&self, cell: Cell) -> Result<usize, MapError> {
        self.spec
            .index(cell)
            .ok_or_else(|| MapError::invalid("cell", format!("{cell:?} is outside the grid")))
    }

    /// `set_state` for cell `i`, except that whether the camera saw its floor stays as
    /// it was: a contact neither sees the floor nor takes back what the camera saw.
    fn overwrite_keeping_seen_low(&mut self, i: usize, state: CellState) {
        let seen_low = self.seen_low[i];
        self.set_state_index(i, state);
        self.seen_low[i] = seen_low;
        self.mark_dirty(self.spec.cell_at(i));
    }

    /// The contact mark of cell `i`, unless a ray has updated the cell since.
    fn contact_at(&self, i: usize) -> Option<&ContactMark> {
        self.contacts.get(&i).filter(|m| m.stamp == self.stamp[i])
    }

    fn set_state_index(&mut self, i: usize, state: CellState) {
        let (lo, obs) = match state {
            CellState::Unknown => (0.0, false),
            CellState::Free => (self.config.log_odds_min, true),
            CellState::Occupied => (self.config.log_odds_max, true),
        };
        self.log_odds[i] = lo;
        self.observed[i] = obs;
        self.seen_low[i] = obs;
        if !self.contacts.is_empty() {
            self.contacts.remove(&i);
        }
        if obs {
            let c = self.spec.cell_at(i);
            include(&mut self.observed_rect, c);
        }
    }

    /// Every cell's state.
    pub fn state_grid(&self) -> Grid<CellState> {
        let data = (0..self.spec.len()).map(|i| self.state_index(i)).collect();
        Grid::from_vec(self.spec, data).unwrap_or_else(|_| Grid::new(self.spec, CellState::Unknown))
    }

    /// Mask of cells in `state`.
    pub fn mask_of(&self, state: CellState) -> Grid<bool> {
        let data = (0..self.spec.len())
            .map(|i| self.state_index(i) == state)
            .collect();
        Grid::from_vec(self.spec, data).unwrap_or_else(|_| Grid::new(self.spec, false))
    }

    /// Mask of cells observed at least once (the explored area).
    pub fn explored_mask(&self) -> Grid<bool> {
        Grid::from_vec(self.spec, self.observed.clone())
            .unwrap_or_else(|_| Grid::new(self.spec, false))
    }

    /// The smallest rectangle holding every observed cell, `None` before any.
    pub const fn observed_rect(&self) -> Option<CellRect> {
        self.observed_rect
    }

    /// Free cells whose centre is at least the footprint's inscribed radius (a disc's
    /// radius) plus half a cell from the centre of every occupied cell: where the
    /// agent's disk fits, or a polygon's narrowest side. Unknown cells are not
    /// navigable and are not inflated.
    pub fn navigable_mask(&self) -> Grid<bool> {
        let occupied = self.mask_of(CellState::Occupied);
        let clearance =
            (self.footprint.inscribed_radius_m() + self.spec.resolution_m() / 2.0) as f32;
        let clear = crate::farther_than_m(&occupied, clearance);
        let data = (0..self.spec.len())
            .map(|i| self.state_index(i) == CellState::Free && clear.data()[i])
            .collect();
        Grid::from_vec(self.spec, data).unwrap_or_else(|_| Grid::new(self.spec, false))
    }

    /// The 8-connected region of navigable cells holding `cell` (empty if `cell` is not
    /// navigable): where the agent can get to from there.
    pub fn free_region(&self, cell: Cell) -> Grid<bool> {
        crate::connected_region(&self.navigable_mask(), cell)
    }

    /// The rectangle of cells changed since the last call (growth marks the whole grid),
    /// and clears it. Consumers that recompute derived data incrementally (the skeleton)
    /// recompute only this rectangle.
    pub fn take_dirty(&mut self) -> Option<CellRect> {
        self.dirty.take()
    }

    /// The changed rectangle without clearing it.
    pub const fn dirty(&self) -> Option<CellRect> {
        self.dirty
    }

    fn mark_dirty(&mut self, c: Cell) {
        self.mark_rect_dirty(CellRect::from_cell(c));
    }

    /// Marks `rect` changed for every consumer: [`Self::take_dirty`], the cached
    /// navigable mask and the cached frontier cells.
    fn mark_rect_dirty(&mut self, rect: CellRect) {
        for d in [
            &mut self.dirty,
            &mut self.nav_dirty,
            &mut self.frontier_dirty,
        ] {
            *d = Some(d.map_or(rect, |r| r.union(rect)));
        }
    }

    /// The navigable mask ([`Self::navigable_mask`]), kept up to date incrementally:
    /// only cells within the clearance of a cell whose state changed since the last
    /// call are recomputed. Use it when asking every step; the result equals
    /// [`Self::navigable_mask`].
    pub fn navigable(&mut self) -> &Grid<bool> {
        let stale = self.nav.as_ref().is_none_or(|n| n.spec() != &self.spec);
        if stale {
            self.nav = Some(self.navigable_mask());
            self.nav_dirty = None;
        } else if let Some(rect) = self.nav_dirty.take()
            && let Some(mut nav) = self.nav.take()
        {
            self.update_navigable(&mut nav, rect);
            self.nav = Some(nav);
        }
        self.nav.get_or_insert_with(|| Grid::new(self.spec, false))
    }

    /// Whether each cell of `rect` is a frontier cell (free, with an unknown
    /// 4-neighbour; cells beyond the grid's edge count as unknown), row by row: the one
    /// test behind both the kept frontier cells and [`crate::frontiers`]' scan. Each
    /// state of the rectangle and its border is read once into a window (reading each
    /// up to five times, once for each cell beside it, was most of a scan's cost).
    pub(crate) fn frontier_flags(&self, rect: CellRect) -> Vec<bool> {
        let (rw, rh) = (rect.width(), rect.height());
        let pw = rw + 2;
        let mut unknown = vec![true; pw * (rh + 2)];
        let mut free = vec![false; pw * (rh + 2)];
        // The window's column and row 0 lie one cell before the rectangle's first.
        let (w, h) = (self.spec.width(), self.spec.height());
        let xs = rect.min_ix.saturating_sub(1)..(rect.max_ix + 2).min(w);
        for y in rect.min_iy.saturating_sub(1)..(rect.max_iy + 2).min(h) {
            let row = (y + 1 - rect.min_iy) * pw;
            for x in xs.clone() {
                let k = row + x + 1 - rect.min_ix;
                match self.state_index(y * w + x) {
                    CellState::Unknown => {}
                    CellState::Free => (unknown[k], free[k]) = (false, true),
                    CellState::Occupied => unknown[k] = false,
                }
            }
        }
        let mut flags = vec![false; rw * rh];
        for ry in 0..rh {
            for rx in 0..rw {
                let k = (ry + 1) * pw + rx + 1;
                flags[ry * rw + rx] = free[k]
                    && (unknown[k - 1] || unknown[k + 1] || unknown[k - pw] || unknown[k + pw]);
            }
        }
        flags
    }

    /// Every frontier cell of the grid (free, with an unknown 4-neighbour; cells beyond
    /// the grid's edge count as unknown), kept up to date incrementally like
    /// [`Self::navigable`]: only cells beside a cell whose state changed since the last
    /// call are recomputed. Once called, [`crate::frontiers`] groups these cells until
    /// the grid changes again instead of scanning the observed area; call it after the
    /// changes of a step when frontiers are wanted every step.
    pub fn frontier_cells(&mut self) -> &Grid<bool> {
        let stale = self
            .frontier
            .as_ref()
            .is_none_or(|f| f.spec() != &self.spec);
        let changed = if stale {
            self.frontier = Some(Grid::new(self.spec, false));
            self.frontier_dirty = None;
            self.observed_rect
        } else {
            self.frontier_dirty.take()
        };
        if let Some(rect) = changed
            && let Some(mut mask) = self.frontier.take()
        {
            let r = rect.expanded(1, &self.spec);
            let w = self.spec.width();
            let flags = self.frontier_flags(r);
            for (iy, row) in (r.min_iy..=r.max_iy).zip(flags.chunks_exact(r.width())) {
                mask.data_mut()[iy * w + r.min_ix..=iy * w + r.max_ix].copy_from_slice(row);
            }
            self.frontier = Some(mask);
        }
        self.frontier
            .get_or_insert_with(|| Grid::new(self.spec, false))
    }

    /// The frontier cells kept by the last [`Self::frontier_cells`] call, if the grid
    /// has not changed since.
    pub(crate) fn fresh_frontier_cells(&self) -> Option<&Grid<bool>> {
        self.frontier
            .as_ref()
            .filter(|f| self.frontier_dirty.is_none() && f.spec() == &self.spec)
    }

    /// Recomputes `nav` where a change inside `changed` can reach: cells within the
    /// clearance of it, from the occupied cells within twice that. Outside the inner
    /// window neither a cell's state nor any occupied cell near it changed.
    fn update_navigable(&self, nav: &mut Grid<bool>, changed: CellRect) {
        let clearance = self.footprint.inscribed_radius_m() + self.spec.resolution_m() / 2.0;
        let reach = (clearance / self.spec.resolution_m()).ceil() as usize + 1;
        let inner = changed.expanded(reach, &self.spec);
        let outer = changed.expanded(2 * reach, &self.spec);
        let (ow, oh) = (outer.width(), outer.height());
        let Ok(window) = GridSpec::new(self.spec.resolution_m(), [0.0, 0.0], ow, oh) else {
            *nav = self.navigable_mask();
            return;
        };
        let w = self.spec.width();
        let mut occupied = Vec::with_capacity(ow * oh);
        for iy in outer.min_iy..=outer.max_iy {
            occupied.extend(
                (outer.min_ix..=outer.max_ix)
                    .map(|ix| self.state_index(iy * w + ix) == CellState::Occupied),
            );
        }
        let Ok(occupied) = Grid::from_vec(window, occupied) else {
            *nav = self.navigable_mask();
            return;
        };
        let clear = crate::farther_than_m(&occupied, clearance as f32);
        for iy in inner.min_iy..=inner.max_iy {
            for ix in inner.min_ix..=inner.max_ix {
                let i = iy * w + ix;
                let c = clear.data()[(iy - outer.min_iy) * ow + ix - outer.min_ix];
                nav.data_mut()[i] = self.state_index(i) == CellState::Free && c;
            }
        }
    }

    /// Grows the grid (keeping its contents) so the disk of `radius_m` around the point
    /// is inside. Returns whether it grew.
    pub fn ensure_contains(
        &mut self,
        point_in_world: Point2<f64>,
        radius_m: f64,
    ) -> Result<bool, MapError> {
        let [x0, y0, x1, y1] = self.extent;
        let (x, y) = (point_in_world.x, point_in_world.y);
        if !(x >= x0 && x <= x1 && y >= y0 && y <= y1) {
            return Err(self.outside_extent(point_in_world));
        }
        // The disc, cut to the extent: the grid never grows past it.
        let r = radius_m.max(0.0);
        let (lo_x, hi_x) = ((x - r).max(x0), (x + r).min(x1));
        let (lo_y, hi_y) = ((y - r).max(y0), (y + r).min(y1));
        let center = Point2::new(f64::midpoint(lo_x, hi_x), f64::midpoint(lo_y, hi_y));
        let half = ((hi_x - lo_x) / 2.0).max((hi_y - lo_y) / 2.0);
        let Some(mut spec) = self.spec.grown_to_include(center, half)? else {
            return Ok(false);
        };
        // Growth comes in steps of a quarter of the grid: trim what a step took past
        // the extent.
        spec = spec.clipped_to(self.extent, &self.spec)?;
        if spec == self.spec {
            return Ok(false);
        }
        let old = self.spec;
        // All layers are resampled before any is replaced, so an error leaves the grid
        // as it was.
        let log_odds = resample_rows(&self.log_odds, &old, spec, 0.0)?;
        let observed = resample_rows(&self.observed, &old, spec, false)?;
        let seen_low = resample_rows(&self.seen_low, &old, spec, false)?;
        let stamp = resample_rows(&self.stamp, &old, spec, 0)?;
        self.log_odds = log_odds;
        self.observed = observed;
        self.seen_low = seen_low;
        self.stamp = stamp;
        let (dx, dy) = growth_offset(&spec, &old);
        self.contacts = std::mem::take(&mut self.contacts)
            .into_iter()
            .filter_map(|(i, m)| {
                let c = old.cell_at(i);
                spec.index(Cell::new(c.ix + dx, c.iy + dy)).map(|j| (j, m))
            })
            .collect();
        self.observed_rect = self.observed_rect.map(|r| r.shifted(dx, dy));
        self.spec = spec;
        self.mark_rect_dirty(spec.full_rect());
        Ok(true)
    }

    /// Integrates one posed depth frame; returns the cells it observed.
    ///
    /// Grows the grid first if the frame reaches past it. Any depth value is accepted
    /// and read by [`DepthReading`]'s rule: a surface in the obstacle band is a hit;
    /// a surface, or nothing within range, proves its ray free; no reading and too
    /// close say nothing. A pixel that reads nothing within range while none of its
    /// four neighbours does is a speckle and says nothing either. Everything is derived
    /// from the camera pose: the rays are grouped by their horizontal direction in the
    /// world, not by image column, so a camera rolled, pitched or held by hand that
    /// sees the same rays builds the same map as an upright one.
    pub fn integrate(&mut self, frame: &DepthFrame) -> Result<FrameFootprint, MapError> {
        self.rays.update(
            frame.intrinsics(),
            self.spec.resolution_m(),
            self.config.max_depth_m,
        );
        let t = frame.world_from_camera().translation.vector;
        let reach = f64::from(self.config.max_depth_m * self.rays.max_dir_norm);
        self.ensure_contains(Point2::new(t.x, t.y), reach + self.spec.resolution_m())?;
        self.next_frame();
        let geo = FrameGeometry::new(&self.spec, frame, &self.rays, self.config.pixel_stride);
        let mut pass = FramePass {
            footprint: Vec::with_capacity(8192),
            hits: 0,
            dirty: None,
            observed_rect: self.observed_rect,
        };
        let mut bins = std::mem::take(&mut self.ray_bins);
        let (top, bottom) = (
            geo.c1 * self.rays.yn[0],
            geo.c1 * self.rays.yn[geo.last_row],
        );
        bins.reset(&self.rays, &geo, top, bottom);
        self.mark_hits(frame, &geo, &mut bins, &mut pass);
        self.trace_misses(&geo, &mut bins, &mut pass);
        self.ray_bins = bins;
        if let Some(d) = pass.dirty {
            self.mark_rect_dirty(d);
        }
        self.observed_rect = pass.observed_rect;
        Ok(FrameFootprint {
            spec: geo.spec,
            cells: pass.footprint,
            hfov_rad: frame.intrinsics().hfov_rad(),
            hits: pass.hits,
        })
    }

    /// Where the ray of direction `dir` reading `d` ends, and whether it ends on a
    /// surface in the obstacle band: `None` for a ray that says nothing about the band
    /// (no reading, too close, a surface above the band).
    #[inline]
    fn ray_end(&self, sensor: Vec3, dir: Vec3, d: f32) -> Option<(Vec3, bool)> {
        let cfg = &self.config;
        match DepthReading::of(d, cfg.min_depth_m, cfg.max_depth_m) {
            DepthReading::Surface(d) => {
                let p = sensor + dir * d;
                let height = p.z - cfg.floor_z_m;
                (height <= cfg.obstacle_max_height_m)
                    .then_some((p, height >= cfg.obstacle_min_height_m))
            }
            DepthReading::NothingWithin => {
                // The ray proves space free only while it stays inside the band the
                // agent occupies: one looking over a wall says nothing about the floor
                // behind it.
                let mut s = cfg.max_depth_m;
                if dir.z < 0.0 {
                    s = s.min((cfg.floor_z_m - sensor.z) / dir.z);
                } else if dir.z > 0.0 {
                    s = s.min((cfg.floor_z_m + cfg.obstacle_max_height_m - sensor.z) / dir.z);
                }
                Some((sensor + dir * s.max(0.0), false))
            }
            DepthReading::TooClose | DepthReading::NoReading => None,
        }
    }

    /// Pass 1, row-major over the pixels for the cache: hit cells, and what each ray
    /// proves, gathered per column for the columns that lie in one bin and per bin for
    /// the others.
    fn mark_hits(
        &mut self,
        frame: &DepthFrame,
        geo: &FrameGeometry,
        bins: &mut RayBins,
        pass: &mut FramePass,
    ) {
        let depth = frame.depth();
        let (dw, data) = (depth.width(), depth.data());
        let sensor_xy = geo.sensor.truncate();
        let mut last_hit = usize::MAX;
        let last_row = geo.last_row as u32;
        let RayBins {
            bins: by_bin,
            touched,
            whole,
            spread,
        } = bins;
        let (dh, max_m) = (depth.height(), self.config.max_depth_m);
        // A reading past the range alone among nearer ones is a speckle, not a view.
        let speckle =
            |u: usize, v: usize, d: f32| d > max_m && !far_neighbour(data, dw, dh, u, v, max_m);
        for v in (0..dh).step_by(self.config.pixel_stride) {
            let row = &data[v * dw..(v + 1) * dw];
            let down = geo.c1 * self.rays.yn[v];
            for c in whole.iter_mut() {
                let dir = c.dir + down;
                let d = row[c.u];
                if speckle(c.u, v, d) {
                    continue;
                }
                let Some((p, in_band)) = self.ray_end(geo.sensor, dir, d) else {
                    continue;
                };
                let r2 = (p.truncate() - sensor_xy).length_squared();
                if in_band {
                    self.mark_hit(geo, p, dir, &mut last_hit, pass);
                }
                c.take(v as u32, p, r2, in_band);
            }
            for c in spread.iter_mut() {
                let dir = c.dir + down;
                let d = row[c.u];
                if speckle(c.u, v, d) {
                    continue;
                }
                let Some((p, in_band)) = self.ray_end(geo.sensor, dir, d) else {
                    continue;
                };
                let r2 = (p.truncate() - sensor_xy).length_squared();
                if in_band {
                    self.mark_hit(geo, p, dir, &mut last_hit, pass);
                }
                // A spread column crosses its bins in order, a run of rows each. A
                // column over few bins finds where its run ends by bisection, once a
                // run; one over many asks each ray's bin.
                let v = v as u32;
                if c.run_end == u32::MAX || v > c.run_end {
                    let Some(b) = self.rays.bin(dir) else {
                        continue;
                    };
                    if b as u32 != c.bin {
                        self.flush(geo, c, by_bin, touched);
                        c.bin = b as u32;
                    }
                    if c.bisect {
                        c.run_end = self.run_end(geo, c, v, last_row);
                    }
                }
                c.take(v, p, r2, in_band);
            }
        }
        for c in spread.iter_mut() {
            self.flush(geo, c, by_bin, touched);
        }
        for c in whole.iter_mut() {
            self.flush(geo, c, by_bin, touched);
        }
    }

    /// The last row at or after `v` (a row read, up to `last_row`) whose ray lies in
    /// `c.bin`: the rows of a bin are consecutive along a column.
    fn run_end(&self, geo: &FrameGeometry, c: &Column, v: u32, last_row: u32) -> u32 {
        let stride = self.config.pixel_stride as u32;
        let in_bin = |row: u32| {
            let dir = c.dir + geo.c1 * self.rays.yn[row as usize];
            self.rays.bin(dir) == Some(c.bin as usize)
        };
        // In units of rows read: lo is in the bin, everything after hi is not.
        let (mut lo, mut hi) = (v / stride, last_row / stride);
        while lo < hi {
            let mid = lo + (hi - lo).div_ceil(2);
            if in_bin(mid * stride) {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        lo * stride
    }

    /// Puts what a column (or a spread column's run of rows) gathered into its bin, and
    /// empties it. Its lowest ray is its first or last: the rays of a column in one bin
    /// drop or rise monotonically along it.
    fn flush(
        &self,
        geo: &FrameGeometry,
        c: &mut Column,
        bins: &mut [RayGroup],
        touched: &mut Vec<u32>,
    ) {
        if c.first == u32::MAX {
            return;
        }
        let ray = |v: u32| c.dir + geo.c1 * self.rays.yn[v as usize];
        let (top, bottom) = (ray(c.first), ray(c.last));
        let low = if slope(bottom) < slope(top) {
            bottom
        } else {
            top
        };
        let group = RayGroup {
            low_slope: slope(low),
            low_dir: low,
            first_col: c.j,
            ..c.group
        };
        add_to_bin(bins, touched, c.bin as usize, &group);
        c.group = RayGroup::EMPTY;
        c.first = u32::MAX;
    }

    /// A hit at `p` (grid-local) by a ray of direction `dir`: evidence of occupancy,
    /// once per cell a frame.
    #[inline]
    fn mark_hit(
        &mut self,
        geo: &FrameGeometry,
        p: Vec3,
        dir: Vec3,
        last_hit: &mut usize,
        pass: &mut FramePass,
    ) {
        let Some((ix, iy)) = geo.to_cell(p.truncate()) else {
            return;
        };
        let i = (iy * geo.w + ix) as usize;
        let hit_stamp = self.frame * 2 + 1;
        // Neighbouring pixels mostly hit the same cell.
        if i == *last_hit || self.stamp[i] == hit_stamp {
            return;
        }
        *last_hit = i;
        self.stamp[i] = hit_stamp;
        let before = self.state_index(i);
        self.log_odds[i] =
            (self.log_odds[i] + self.config.log_odds_hit).min(self.config.log_odds_max);
        self.observed[i] = true;
        self.seen_low[i] = true;
        let c = Cell::new(ix as usize, iy as usize);
        if self.state_index(i) != before {
            include(&mut pass.dirty, c);
        }
        include(&mut pass.observed_rect, c);
        pass.footprint.push((c, geo.angle_of(dir)));
        pass.hits += 1;
    }

    /// Pass 2: misses along each bin's ray to its end ([`RayGroup::end`]), in the order of
    /// the first image column of each (hit cells of this frame are skipped; each cell
    /// takes one update a frame).
    fn trace_misses(&mut self, geo: &FrameGeometry, bins: &mut RayBins, pass: &mut FramePass) {
        let Some(start) = geo.to_cell(geo.sensor.truncate()) else {
            return;
        };
        // The few parameters the loop reads, copied out of `self` it writes to.
        let c = &self.config;
        let (floor_z_m, obstacle_min_height_m) = (c.floor_z_m, c.obstacle_min_height_m);
        let (log_odds_min, log_odds_miss, occupied_above) =
            (c.log_odds_min, c.log_odds_miss, c.occupied_above);
        let (hit_stamp, miss_stamp) = (self.frame * 2 + 1, self.frame * 2);
        let band_bottom = floor_z_m + obstacle_min_height_m;
        let res = geo.spec.resolution_m() as f32;
        let RayBins { bins, touched, .. } = bins;
        touched.sort_unstable_by_key(|&b| (bins[b as usize].first_col, b));
        for &b in touched.iter() {
            let group = bins[b as usize];
            let end_cell = geo.to_cell(geo.clipped(group.end())).unwrap_or(start);
            let low = group.low_dir;
            // Before this distance even the bin's lowest ray is above the band's
            // bottom: the blind zone at the camera's feet.
            let blind = if low.z < 0.0 {
                ((band_bottom - geo.sensor.z) / low.z).max(0.0) * low.truncate().length()
            } else {
                f32::INFINITY
            };
            let near_hit = group.near_hit_r2.sqrt();
            let angle = geo.angle_of(low);
            for (ix, iy) in LineCells::new(start, end_cell) {
                let i = (iy * geo.w + ix) as usize;
                let s = self.stamp[i];
                if s == hit_stamp || s == miss_stamp {
                    continue;
                }
                // A cell believed occupied is cleared only where this bin's rays reach
                // down into the band and before its first obstacle: rays passing over a
                // low object (close by, or behind a nearer one) say nothing about it.
                let r = ((ix - start.0) as f32).hypot((iy - start.1) as f32) * res;
                if self.log_odds[i] > occupied_above && (r < blind || r > near_hit) {
                    continue;
                }
                self.stamp[i] = miss_stamp;
                let before = self.state_index(i);
                self.log_odds[i] = (self.log_odds[i] + log_odds_miss).max(log_odds_min);
                self.observed[i] = true;
                if !self.seen_low[i] {
                    // Between the blind zone and the bin's first obstacle its rays cover
                    // the whole band: nothing is there.
                    self.seen_low[i] = r >= blind && r <= near_hit;
                }
                let c = Cell::new(ix as usize, iy as usize);
                if self.state_index(i) != before {
                    include(&mut pass.dirty, c);
                }
                include(&mut pass.observed_rect, c);
                pass.footprint.push((c, angle));
            }
        }
    }

    fn next_frame(&mut self) {
        if self.frame >= u32::MAX / 2 - 1 {
            self.stamp.fill(0);
            self.frame = 0;
            // Stamps no longer tell which marks a ray overturned: they count as sight's.
            self.contacts.clear();
        }
        self.frame += 1;
    }
}

/// A frame's pose in the grid's local coordinates (f32 keeps millimetres there, far
/// from the world's origin too).
struct FrameGeometry {
    spec: GridSpec,
    /// The camera's down axis (optical y) in the world.
    c1: Vec3,
    /// The sensor, grid-local.
    sensor: Vec3,
    /// The horizontal direction the value map's cone is measured from (the optical
    /// axis's, or the image's up for a camera looking straight down), unit length.
    axis_xy: Vec2,
    inv_res: f32,
    w: i64,
    wf: f32,
    hf: f32,
    /// The image columns read (every `pixel_stride`-th) and the ray of each where the
    /// normalised image y is 0 (a row's ray adds `c1` times its y).
    cols: Vec<usize>,
    col_dir: Vec<Vec3>,
    /// The rows read, and the last of them.
    rows: usize,
    last_row: usize,
}

impl FrameGeometry {
    fn new(spec: &GridSpec, frame: &DepthFrame, rays: &RayCache, stride: usize) -> Self {
        let pose = frame.world_from_camera();
        let t = pose.translation.vector;
        let [ox, oy] = spec.origin_xy();
        let [c0, c1, c2, _] = crate::camera::pose_columns_f32(pose);
        let axis = if c2.truncate().length() > 1e-3 {
            c2.truncate()
        } else {
            -c1.truncate()
        };
        Self {
            spec: *spec,
            c1,
            sensor: Vec3::new((t.x - ox) as f32, (t.y - oy) as f32, t.z as f32),
            axis_xy: axis.normalize_or_zero(),
            inv_res: (1.0 / spec.resolution_m()) as f32,
            w: spec.width() as i64,
            wf: spec.width() as f32,
            hf: spec.height() as f32,
            col_dir: (0..frame.depth().width())
                .step_by(stride)
                .map(|u| c0 * rays.xn[u] + c2)
                .collect(),
            cols: (0..frame.depth().width()).step_by(stride).collect(),
            rows: frame.depth().height().div_ceil(stride),
            last_row: (frame.depth().height() - 1) / stride * stride,
        }
    }

    /// The cell of a grid-local point, `None` outside. Local coordinates inside the
    /// grid are non-negative, so truncation is floor (`f32::floor` is a libm call on
    /// baseline x86-64, and this runs per pixel).
    #[inline]
    fn to_cell(&self, p: Vec2) -> Option<(i64, i64)> {
        let (fx, fy) = (p.x * self.inv_res, p.y * self.inv_res);
        (fx >= 0.0 && fy >= 0.0 && fx < self.wf && fy < self.hf).then_some((fx as i64, fy as i64))
    }

    /// A ray's end, cut where the ray from the sensor leaves the grid (rays past the
    /// grid's extent).
    fn clipped(&self, end: Vec2) -> Vec2 {
        if self.to_cell(end).is_some() {
            return end;
        }
        let from = self.sensor.truncate();
        let d = end - from;
        let size = Vec2::new(self.wf, self.hf) / self.inv_res;
        let mut t = 1.0f32;
        for (p, dp, hi) in [(from.x, d.x, size.x), (from.y, d.y, size.y)] {
            if dp > 0.0 {
                t = t.min((hi - p) / dp);
            } else if dp < 0.0 {
                t = t.min(-p / dp);
            }
        }
        // Just inside the last cell the ray crosses.
        let cut = from + d * (t.max(0.0) * (1.0 - 1e-5));
        cut.clamp(Vec2::ZERO, size - Vec2::splat(1e-3 / self.inv_res))
    }

    /// The horizontal angle of a ray from the optical axis, radians.
    fn angle_of(&self, dir: Vec3) -> f32 {
        let a = self.axis_xy;
        (a.x * dir.y - a.y * dir.x).atan2(a.x * dir.x + a.y * dir.y)
    }
}

/// What one frame's passes accumulate.
struct FramePass {
    footprint: Vec<(Cell, f32)>,
    hits: usize,
    // Cells whose state this frame changes (evidence that keeps a state is not a
    // change for what is derived from states).
    dirty: Option<CellRect>,
    observed_rect: Option<CellRect>,
}

/// Whether a pixel beside `(u, v)` (left, right, above or below) also reads past
/// `max_m`. Far space is seen by patches of pixels; one far reading among nearer ones
/// is a sensor's speckle (a structured-light sensor's 65535, a stereo mismatch), and
/// the line of free cells it would trace through a wall is left out.
#[inline]
fn far_neighbour(data: &[f32], w: usize, h: usize, u: usize, v: usize, max_m: f32) -> bool {
    let far = |i: usize| data[i] > max_m;
    let i = v * w + u;
    (u > 0 && far(i - 1))
        || (u + 1 < w && far(i + 1))
        || (v > 0 && far(i - w))
        || (v + 1 < h && far(i + w))
}

/// `max_extent_m` around the centre of `spec`, and at least `spec` itself.
fn extent_of(spec: &GridSpec, max_extent_m: f64) -> [f64; 4] {
    let [ox, oy] = spec.origin_xy();
    let (w, h) = (
        spec.width() as f64 * spec.resolution_m(),
        spec.height() as f64 * spec.resolution_m(),
    );
    let (cx, cy) = (ox + w / 2.0, oy + h / 2.0);
    [
        ox.min(cx - max_extent_m),
        oy.min(cy - max_extent_m),
        (ox + w).max(cx + max_extent_m),
        (oy + h).max(cy + max_extent_m),
    ]
}

fn include(rect: &mut Option<CellRect>, c: Cell) {
    match rect {
        Some(r) => r.include(c),
        None => *rect = Some(CellRect::from_cell(c)),
    }
}

/// The cells of a Bresenham line from `a` to `b`, both included.
pub(crate) struct LineCells {
    x: i64,
    y: i64,
    x1: i64,
    y1: i64,
    dx: i64,
    dy: i64,
    sx: i64,
    sy: i64,
    err: i64,
    done: bool,
}

impl LineCells {
    pub(crate) fn new(a: (i64, i64), b: (i64, i64)) -> Self {
        let dx = (b.0 - a.0).abs();
        let dy = -(b.1 - a.1).abs();
        Self {
            x: a.0,
            y: a.1,
            x1: b.0,
            y1: b.1,
            dx,
            dy,
            sx: if a.0 < b.0 { 1 } else { -1 },
            sy: if a.1 < b.1 { 1 } else { -1 },
            err: dx + dy,
            done: false,
        }
    }
}

impl Iterator for LineCells {
    type Item = (i64, i64);
    fn next(&mut self) -> Option<(i64, i64)> {
        if self.done {
            return None;
        }
        let out = (self.x, self.y);
        if self.x == self.x1 && self.y == self.y1 {
            self.done = true;
        } else {
            let e2 = 2 * self.err;
            if e2 >= self.dy {
                self.err += self.dy;
                self.x += self.sx;
            }
            if e2 <= self.dx {
                self.err += self.dx;
                self.y += self.sy;
            }
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DepthImage, world_from_camera_on_base};

    #[test]
    fn the_half_cell_stride_reads_fewer_pixels_only_where_rays_are_denser_than_cells() {
        let cfg = OccupancyConfig::default();
        let stride = |w, h, hfov_deg: f32| {
            let k = PinholeIntrinsics::from_hfov(w, h, hfov_deg.to_radians()).unwrap();
            cfg.half_cell_pixel_stride(&k, 0.05)
        };
        // A Kinect at 640 x 480 (fx 589 px): rays 8.5 mm apart at 5 m, every second
        // pixel still within half a 5 cm cell.
        assert_eq!(stride(640, 480, 57.0), 2);
        assert_eq!(stride(640, 480, 90.0), 1);
        assert_eq!(stride(160, 120, 57.0), 1);
        assert_eq!(stride(4096, 3072, 20.0), 8);
        let near = OccupancyConfig {
            max_depth_m: 1.0,
            ..cfg
        };
        let k = PinholeIntrinsics::from_hfov(640, 480, 57f32.to_radians()).unwrap();
        assert_eq!(near.half_cell_pixel_stride(&k, 0.05), 8);
    }

    fn grid() -> OccupancyGrid {
        OccupancyGrid::new(
            GridSpec::centered(0.05, [0.0, 0.0], 200).unwrap(),
            OccupancyConfig::default(),
        )
        .unwrap()
    }

    fn uniform_frame(depth_m: f32, yaw: f64) -> DepthFrame {
        let k = PinholeIntrinsics::from_hfov(64, 48, 79f32.to_radians()).unwrap();
        let d = DepthImage::new(64, 48, vec![depth_m; 64 * 48]).unwrap();
        DepthFrame::new(d, k, world_from_camera_on_base([0.0, 0.0], yaw, 1.31, 0.0)).unwrap()
    }

    #[test]
    fn line_cells_cover_endpoints_and_are_connected() {
        let cells: Vec<_> = LineCells::new((0, 0), (5, -3)).collect();
        assert_eq!(cells.first(), Some(&(0, 0)));
        assert_eq!(cells.last(), Some(&(5, -3)));
        for w in cells.windows(2) {
            assert!((w[0].0 - w[1].0).abs() <= 1 && (w[0].1 - w[1].1).abs() <= 1);
        }
        assert_eq!(LineCells::new((2, 2), (2, 2)).count(), 1);
    }

    #[test]
    fn nothing_within_range_frees_the_view_and_marks_nothing() {
        let mut g = grid();
        let fp = g.integrate(&uniform_frame(f32::INFINITY, 0.0)).unwrap();
        assert_eq!(fp.hits, 0);
        assert!(!fp.cells.is_empty());
        assert_eq!(g.state_at(Point2::new(2.0, 0.0)), Some(CellState::Free));
        assert_eq!(g.state_at(Point2::new(-2.0, 0.0)), Some(CellState::Unknown));
        assert!(g.mask_of(CellState::Occupied).data().iter().all(|o| !o));
    }

    #[test]
    fn regression_pixels_without_a_reading_free_nothing_and_mark_nothing() {
        // A real sensor's 0 (converted to NaN), NaN, too close and negative values were
        // traced as free space to the sensor's range.
        for bad in [f32::NAN, 0.0, -1.0, f32::NEG_INFINITY, 0.2] {
            let mut g = grid();
            let fp = g.integrate(&uniform_frame(bad, 0.0)).unwrap();
            assert!(fp.cells.is_empty(), "{bad}");
            assert_eq!(g.observed_rect(), None, "{bad}");
        }
    }

    #[test]
    fn regression_one_far_outlier_does_not_free_a_line_through_a_wall() {
        // A wall 2 m ahead fills the view; one pixel reads 65.535 m, a 16UC1 sensor's
        // largest value. Its ray alone used to free the cells behind the wall.
        let k = PinholeIntrinsics::from_hfov(64, 48, 79f32.to_radians()).unwrap();
        let pose = world_from_camera_on_base([0.0, 0.0], 0.0, 1.31, 0.0);
        let mut values = vec![2.0f32; 64 * 48];
        values[26 * 64 + 32] = 65.535;
        let mut g = grid();
        let f = DepthFrame::new(DepthImage::new(64, 48, values).unwrap(), k, pose).unwrap();
        g.integrate(&f).unwrap();
        // Along the outlier's ray (column 32 looks a little right of the axis).
        let right = f64::from(k.normalized_x(32));
        let on_ray = |x: f64| Point2::new(x, -x * right);
        assert_eq!(g.state_at(on_ray(1.0)), Some(CellState::Free));
        for x in [2.5, 3.0, 4.0, 4.9] {
            assert_eq!(g.state_at(on_ray(x)), Some(CellState::Unknown), "x = {x}");
        }
    }

    #[test]
    fn rays_past_the_extent_are_cut_at_its_edge() {
        let config = OccupancyConfig {
            max_extent_m: 6.0,
            ..OccupancyConfig::default()
        };
        let mut g =
            OccupancyGrid::new(GridSpec::centered(0.05, [0.0, 0.0], 40).unwrap(), config).unwrap();
        let extent = g.extent();
        assert!(
            extent
                .iter()
                .zip([-6.0, -6.0, 6.0, 6.0])
                .all(|(a, b)| (a - b).abs() < 1e-12)
        );
        // 4 m from the centre looking out, 5 m of free space ahead: cut at 6 m.
        let k = PinholeIntrinsics::from_hfov(64, 48, 79f32.to_radians()).unwrap();
        let d = DepthImage::new(64, 48, vec![f32::INFINITY; 64 * 48]).unwrap();
        let f =
            DepthFrame::new(d, k, world_from_camera_on_base([4.0, 0.0], 0.0, 1.31, 0.0)).unwrap();
        g.integrate(&f).unwrap();
        let s = *g.spec();
        let right_edge = s.origin_xy()[0] + s.width() as f64 * s.resolution_m();
        assert!((right_edge - 6.0).abs() < 1e-9, "{s:?}");
        assert_eq!(g.state_at(Point2::new(5.9, 0.0)), Some(CellState::Free));
        assert_eq!(g.state_at(Point2::new(6.1, 0.0)), None);
        let back = DepthFrame::new(
            DepthImage::new(64, 48, vec![1.0; 64 * 48]).unwrap(),
            k,
            world_from_camera_on_base([6.5, 0.0], 0.0, 1.31, 0.0),
        )
        .unwrap();
        let e = g.integrate(&back).unwrap_err().to_string();
        assert!(e.contains("outside the map's extent of 6 m"), "{e}");
    }

    #[test]
    fn a_reading_beyond_the_usable_range_frees_up_to_it() {
        let mut g = OccupancyGrid::new(
            GridSpec::centered(0.05, [0.0, 0.0], 200).unwrap(),
            OccupancyConfig {
                max_depth_m: 3.0,
                ..OccupancyConfig::default()
            },
        )
        .unwrap();
        g.integrate(&uniform_frame(4.5, 0.0)).unwrap();
        assert_eq!(g.state_at(Point2::new(2.5, 0.0)), Some(CellState::Free));
        assert_eq!(g.state_at(Point2::new(3.4, 0.0)), Some(CellState::Unknown));
        assert!(g.mask_of(CellState::Occupied).data().iter().all(|o| !o));
    }

    #[test]
    fn misses_overturn_a_phantom_obstacle() {
        let mut g = grid();
        // Beyond the blind zone at the camera's feet (about 2 m here), where the rays
        // reach down into the obstacle band.
        let p = Point2::new(2.3, 0.0);
        g.set_state(g.spec().cell_of(p).unwrap(), CellState::Occupied)
            .unwrap();
        // Full-strength evidence needs many frames of seeing through it. (The grid
        // grows on the first frame, so cells are looked up by world point.)
        g.integrate(&uniform_frame(f32::INFINITY, 0.0)).unwrap();
        assert_eq!(g.state_at(p), Some(CellState::Occupied));
        for _ in 0..20 {
            g.integrate(&uniform_frame(f32::INFINITY, 0.0)).unwrap();
        }
        assert_eq!(g.state_at(p), Some(CellState::Free));
    }

    #[test]
    fn growth_keeps_evidence_in_place() {
        let mut g = grid();
        let p = Point2::new(1.0, 0.5);
        g.set_state(g.spec().cell_of(p).unwrap(), CellState::Occupied)
            .unwrap();
        assert!(g.ensure_contains(Point2::new(30.0, -20.0), 1.0).unwrap());
        assert_eq!(g.state_at(p), Some(CellState::Occupied));
        assert_eq!(
            g.state_at(Point2::new(30.0, -20.0)),
            Some(CellState::Unknown)
        );
        assert_eq!(g.take_dirty(), Some(g.spec().full_rect()));
        assert_eq!(g.take_dirty(), None);
    }

    #[test]
    fn contact_marks_are_occupied_and_taken_back_to_what_they_were() {
        let mut g = grid();
        let spec = *g.spec();
        let (free, unknown, sensed) = (
            Cell::new(120, 100),
            Cell::new(122, 100),
            Cell::new(124, 100),
        );
        let at = spec.cell_center(free);
        g.set_state(free, CellState::Free).unwrap();
        g.set_state(sensed, CellState::Occupied).unwrap();
        g.mark_contact(free).unwrap();
        g.mark_contact(unknown).unwrap();
        // Marked twice, it still goes back to what it was before the first mark.
        g.mark_contact(unknown).unwrap();
        assert_eq!(g.state(free), Some(CellState::Occupied));
        assert_eq!(g.state(unknown), Some(CellState::Occupied));
        assert_eq!(g.is_contact(free), Some(true));
        assert_eq!(g.is_contact(sensed), Some(false));
        assert!(g.mark_contact(Cell::new(10_000, 0)).is_err());
        // Out of the radius, nothing changes.
        assert_eq!(g.clear_contacts_near(Point2::new(-1.0, 0.0), 0.5), 0);
        assert_eq!(g.clear_contacts_near(at, 0.3), 2);
        assert_eq!(g.state(free), Some(CellState::Free));
        assert_eq!(g.state(unknown), Some(CellState::Unknown));
        assert_eq!(g.state(sensed), Some(CellState::Occupied));
        assert_eq!(g.is_contact(free), Some(false));
        assert_eq!(g.clear_contacts_near(at, 0.3), 0);
    }

    #[test]
    fn what_the_camera_or_a_caller_says_of_a_contact_cell_replaces_it() {
        let mut g = grid();
        let spec = *g.spec();
        let set = spec.cell_of(Point2::new(0.0, 1.0)).unwrap();
        g.mark_contact(set).unwrap();
        g.set_state(set, CellState::Occupied).unwrap();
        assert_eq!(g.is_contact(set), Some(false));
        // A wall 3 m ahead: the frame hits the cells there.
        let wall = Point2::new(3.0, 0.0);
        g.mark_contact(spec.cell_of(wall).unwrap()).unwrap();
        g.integrate(&uniform_frame(3.0, 0.0)).unwrap();
        let c = g.spec().cell_of(wall).unwrap();
        assert_eq!(g.is_contact(c), Some(false));
        assert_eq!(g.clear_contacts_near(wall, 1.0), 0);
        assert_eq!(g.state(c), Some(CellState::Occupied));
    }

    #[test]
    fn growth_keeps_contact_marks_in_place() {
        let mut g = grid();
        let p = Point2::new(1.0, 0.5);
        g.mark_contact(g.spec().cell_of(p).unwrap()).unwrap();
        assert!(g.ensure_contains(Point2::new(30.0, -20.0), 1.0).unwrap());
        let c = g.spec().cell_of(p).unwrap();
        assert_eq!(g.is_contact(c), Some(true));
        assert_eq!(g.clear_contacts_near(g.spec().cell_center(c), 0.01), 1);
        assert_eq!(g.state(c), Some(CellState::Unknown));
    }

    #[test]
    fn config_validation() {
        let bad = OccupancyConfig {
            obstacle_min_height_m: 2.0,
            ..OccupancyConfig::default()
        };
        assert!(bad.validate().is_err());
        let nan = OccupancyConfig {
            log_odds_hit: f32::NAN,
            ..OccupancyConfig::default()
        };
        assert!(nan.validate().is_err());
        assert!(
            OccupancyConfig {
                pixel_stride: 0,
                ..OccupancyConfig::default()
            }
            .validate()
            .is_err()
        );
    }
}
