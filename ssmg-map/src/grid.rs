//! Grid geometry: [`GridSpec`] maps world points to cells and back; [`Grid`] stores one
//! value per cell and grows without losing what it holds.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::MapError;

/// Largest number of cells any grid may hold (2^28, e.g. 16384 x 16384): at 5 cm cells
/// that is an 800 m square, far more than a building. Larger requests are input errors.
pub const MAX_GRID_CELLS: usize = 1 << 28;

/// A cell of a grid: column `ix` (along +x) and row `iy` (along +y).
///
/// A cell is relative to one [`GridSpec`]: when a grid grows at its low sides every
/// index shifts, so keep world points (or re-look cells up) across updates that may
/// grow the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    /// Column, growing along world +x.
    pub ix: usize,
    /// Row, growing along world +y.
    pub iy: usize,
}

impl Cell {
    /// A cell from its column and row.
    pub const fn new(ix: usize, iy: usize) -> Self {
        Self { ix, iy }
    }
}

/// An inclusive rectangle of cells, used for dirty regions and crops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CellRect {
    /// Lowest column.
    pub min_ix: usize,
    /// Lowest row.
    pub min_iy: usize,
    /// Highest column (inclusive).
    pub max_ix: usize,
    /// Highest row (inclusive).
    pub max_iy: usize,
}

impl CellRect {
    /// The rectangle holding exactly one cell.
    pub const fn from_cell(c: Cell) -> Self {
        Self {
            min_ix: c.ix,
            min_iy: c.iy,
            max_ix: c.ix,
            max_iy: c.iy,
        }
    }

    /// Grows the rectangle to include `c`.
    pub fn include(&mut self, c: Cell) {
        self.min_ix = self.min_ix.min(c.ix);
        self.min_iy = self.min_iy.min(c.iy);
        self.max_ix = self.max_ix.max(c.ix);
        self.max_iy = self.max_iy.max(c.iy);
    }

    /// The smallest rectangle holding both.
    #[must_use]
    pub fn union(self, other: Self) -> Self {
        Self {
            min_ix: self.min_ix.min(other.min_ix),
            min_iy: self.min_iy.min(other.min_iy),
            max_ix: self.max_ix.max(other.max_ix),
            max_iy: self.max_iy.max(other.max_iy),
        }
    }

    /// The rectangle grown by `margin` cells on every side, clipped to `spec`.
    #[must_use]
    pub fn expanded(self, margin: usize, spec: &GridSpec) -> Self {
        Self {
            min_ix: self.min_ix.saturating_sub(margin),
            min_iy: self.min_iy.saturating_sub(margin),
            max_ix: (self.max_ix + margin).min(spec.width() - 1),
            max_iy: (self.max_iy + margin).min(spec.height() - 1),
        }
    }

    /// The cells inside, row by row from the lowest (the order of storage).
    pub fn cells(&self) -> impl Iterator<Item = Cell> + use<> {
        let r = *self;
        (r.min_iy..=r.max_iy)
            .flat_map(move |iy| (r.min_ix..=r.max_ix).map(move |ix| Cell::new(ix, iy)))
    }

    /// Whether `c` lies inside.
    pub const fn contains(&self, c: Cell) -> bool {
        c.ix >= self.min_ix && c.ix <= self.max_ix && c.iy >= self.min_iy && c.iy <= self.max_iy
    }

    /// Width in cells.
    pub const fn width(&self) -> usize {
        self.max_ix - self.min_ix + 1
    }

    /// Height in cells.
    pub const fn height(&self) -> usize {
        self.max_iy - self.min_iy + 1
    }

    /// The rectangle moved by a whole number of cells (after a grid grew at its low
    /// sides, every cell index shifts by the cells added there).
    #[must_use]
    pub const fn shifted(self, dx: usize, dy: usize) -> Self {
        Self {
            min_ix: self.min_ix + dx,
            min_iy: self.min_iy + dy,
            max_ix: self.max_ix + dx,
            max_iy: self.max_iy + dy,
        }
    }
}

/// The geometry of a regular 2D grid in the world frame.
///
/// `origin_xy` is the world position of the lower-left corner of cell (0, 0); cell
/// (ix, iy) covers `[origin + ix * res, origin + (ix + 1) * res)` along x, likewise y.
/// Storage is row-major, `iy * width + ix`. Constructed only through [`GridSpec::new`],
/// which validates, so every `GridSpec` in the program is usable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawGridSpec", into = "RawGridSpec")]
pub struct GridSpec {
    resolution_m: f64,
    origin_xy: [f64; 2],
    width: usize,
    height: usize,
}

#[derive(Serialize, Deserialize)]
struct RawGridSpec {
    resolution_m: f64,
    origin_xy: [f64; 2],
    width: usize,
    height: usize,
}

impl TryFrom<RawGridSpec> for GridSpec {
    type Error = MapError;
    fn try_from(r: RawGridSpec) -> Result<Self, MapError> {
        Self::new(r.resolution_m, r.origin_xy, r.width, r.height)
    }
}

impl From<GridSpec> for RawGridSpec {
    fn from(s: GridSpec) -> Self {
        Self {
            resolution_m: s.resolution_m,
            origin_xy: s.origin_xy,
            width: s.width,
            height: s.height,
        }
    }
}

impl GridSpec {
    /// A grid of `width` x `height` cells of `resolution_m` metres, its cell (0, 0)'s
    /// lower-left corner at `origin_xy`.
    ///
    /// Rejects a non-positive or non-finite resolution, a non-finite origin, zero width
    /// or height, and more than [`MAX_GRID_CELLS`] cells.
    pub fn new(
        resolution_m: f64,
        origin_xy: [f64; 2],
        width: usize,
        height: usize,
    ) -> Result<Self, MapError> {
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(MapError::invalid(
                "resolution_m",
                format!("{resolution_m} is not a positive finite number"),
            ));
        }
        if !origin_xy.iter().all(|v| v.is_finite()) {
            return Err(MapError::invalid(
                "origin_xy",
                format!("{origin_xy:?} is not finite"),
            ));
        }
        if width == 0 || height == 0 {
            return Err(MapError::invalid(
                "grid size",
                format!("{width} x {height} has no cells"),
            ));
        }
        if width.checked_mul(height).is_none_or(|n| n > MAX_GRID_CELLS) {
            return Err(MapError::GridTooLarge {
                width,
                height,
                limit: MAX_GRID_CELLS,
            });
        }
        Ok(Self {
            resolution_m,
            origin_xy,
            width,
            height,
        })
    }

    /// A square grid of `size` x `size` cells centred on `center_xy`.
    pub fn centered(resolution_m: f64, center_xy: [f64; 2], size: usize) -> Result<Self, MapError> {
        let half = size as f64 * resolution_m / 2.0;
        Self::new(
            resolution_m,
            [center_xy[0] - half, center_xy[1] - half],
            size,
            size,
        )
    }

    /// A square grid of `size` x `size` cells around `center_xy` whose cell edges lie
    /// on whole multiples of the resolution: grids made this way around different
    /// points share one lattice, so their cells line up (maps of one frame built
    /// apart can be compared cell for cell).
    pub fn on_lattice(
        resolution_m: f64,
        center_xy: [f64; 2],
        size: usize,
    ) -> Result<Self, MapError> {
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(MapError::invalid(
                "resolution_m",
                format!("{resolution_m} is not positive"),
            ));
        }
        let corner = |c: f64| ((c / resolution_m).round() - (size / 2) as f64) * resolution_m;
        Self::new(
            resolution_m,
            [corner(center_xy[0]), corner(center_xy[1])],
            size,
            size,
        )
    }

    /// Cell edge length in metres.
    pub const fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// World position of the lower-left corner of cell (0, 0).
    pub const fn origin_xy(&self) -> [f64; 2] {
        self.origin_xy
    }

    /// Number of columns.
    pub const fn width(&self) -> usize {
        self.width
    }

    /// Number of rows.
    pub const fn height(&self) -> usize {
        self.height
    }

    /// Number of cells.
    pub const fn len(&self) -> usize {
        self.width * self.height
    }

    /// Always false: a `GridSpec` has at least one cell.
    pub const fn is_empty(&self) -> bool {
        false
    }

    /// The whole grid as a rectangle.
    pub const fn full_rect(&self) -> CellRect {
        CellRect {
            min_ix: 0,
            min_iy: 0,
            max_ix: self.width - 1,
            max_iy: self.height - 1,
        }
    }

    /// The cell holding a world point, or `None` outside the grid or for a non-finite
    /// point.
    pub fn cell_of(&self, point_in_world: Point2<f64>) -> Option<Cell> {
        let (ix, iy) = self.signed_cell_of(point_in_world)?;
        self.cell_from_signed(ix, iy)
    }

    /// The (possibly negative or out-of-range) cell coordinates of a world point on
    /// this grid's lattice; `None` for a non-finite point or one absurdly far away.
    pub fn signed_cell_of(&self, point_in_world: Point2<f64>) -> Option<(i64, i64)> {
        // 2^40 cells is beyond any map; the bound keeps the casts exact.
        const LIMIT: f64 = (1u64 << 40) as f64;
        let fx = ((point_in_world.x - self.origin_xy[0]) / self.resolution_m).floor();
        let fy = ((point_in_world.y - self.origin_xy[1]) / self.resolution_m).floor();
        if !(fx.abs() < LIMIT && fy.abs() < LIMIT) {
            return None;
        }
        Some((fx as i64, fy as i64))
    }

    /// The square of cells `half_cells` on each side of the cell holding a world point
    /// (a `2 * half_cells + 1` square), clipped to the grid; `None` when the point is
    /// not finite or the square misses the grid. A clipped window is narrower than the
    /// square: callers that treat the outside as blocked compare its size.
    pub fn window_around(
        &self,
        point_in_world: Point2<f64>,
        half_cells: usize,
    ) -> Option<CellRect> {
        let (cx, cy) = self.signed_cell_of(point_in_world)?;
        let h = i64::try_from(half_cells).ok()?;
        let clip = |c: i64, n: usize| (c - h).max(0)..=(c.saturating_add(h)).min(n as i64 - 1);
        let (xs, ys) = (clip(cx, self.width), clip(cy, self.height));
        (xs.start() <= xs.end() && ys.start() <= ys.end()).then(|| CellRect {
            min_ix: *xs.start() as usize,
            min_iy: *ys.start() as usize,
            max_ix: *xs.end() as usize,
            max_iy: *ys.end() as usize,
        })
    }

    /// The grid's cells whose centres lie within `radius_m` of a world point, row by
    /// row from the lowest (the order of storage). Empty for a non-finite point or a
    /// negative or non-finite radius. The one disc walk of the workspace: footprints,
    /// keep-out zones, swept cells, value-map medians.
    pub fn cells_in_disc(
        &self,
        point_in_world: Point2<f64>,
        radius_m: f64,
    ) -> impl Iterator<Item = Cell> + use<> {
        let spec = *self;
        let window = (radius_m.is_finite() && radius_m >= 0.0)
            .then(|| {
                // A cell k > ceil(r / res) cells away has its centre more than r away;
                // points lie within 2^40 cells, so a larger window clips to the same.
                let half = (radius_m / spec.resolution_m)
                    .ceil()
                    .min((1u64 << 41) as f64);
                spec.window_around(point_in_world, half as usize)
            })
            .flatten();
        window
            .into_iter()
            .flat_map(|w| w.cells())
            .filter(move |&c| (spec.cell_center(c) - point_in_world).norm() <= radius_m)
    }

    /// The cell at signed coordinates, if inside the grid.
    pub fn cell_from_signed(&self, ix: i64, iy: i64) -> Option<Cell> {
        if ix < 0 || iy < 0 || ix >= self.width as i64 || iy >= self.height as i64 {
            return None;
        }
        Some(Cell::new(ix as usize, iy as usize))
    }

    /// World position of a cell's centre (defined for any cell coordinates, also
    /// outside the grid).
    pub fn cell_center(&self, cell: Cell) -> Point2<f64> {
        Point2::new(
            self.origin_xy[0] + (cell.ix as f64 + 0.5) * self.resolution_m,
            self.origin_xy[1] + (cell.iy as f64 + 0.5) * self.resolution_m,
        )
    }

    /// Row-major storage index of a cell, or `None` outside the grid.
    pub const fn index(&self, cell: Cell) -> Option<usize> {
        if cell.ix < self.width && cell.iy < self.height {
            Some(cell.iy * self.width + cell.ix)
        } else {
            None
        }
    }

    /// The cell at a storage index (the index must be below [`Self::len`]).
    pub const fn cell_at(&self, index: usize) -> Cell {
        Cell::new(index % self.width, index / self.width)
    }

    /// Whether `other` lies on the same lattice: equal resolution, origins a whole
    /// number of cells apart.
    pub fn is_aligned_with(&self, other: &Self) -> bool {
        if (self.resolution_m - other.resolution_m).abs() > 1e-12 * self.resolution_m {
            return false;
        }
        self.offset_to(other).is_some()
    }

    /// Whole-cell offset of `other`'s cell (0, 0) in this grid's cell coordinates.
    fn offset_to(&self, other: &Self) -> Option<(i64, i64)> {
        let dx = (other.origin_xy[0] - self.origin_xy[0]) / self.resolution_m;
        let dy = (other.origin_xy[1] - self.origin_xy[1]) / self.resolution_m;
        let (rx, ry) = (dx.round(), dy.round());
        ((dx - rx).abs() < 1e-6 && (dy - ry).abs() < 1e-6).then_some((rx as i64, ry as i64))
    }

    /// This grid with the whole cells that lie outside the world rectangle `extent`
    /// (`[min_x, min_y, max_x, max_y]`) taken off its sides, never cutting into `keep`
    /// (a grid on the same lattice inside this one).
    pub fn clipped_to(&self, extent: [f64; 4], keep: &Self) -> Result<Self, MapError> {
        let (kx, ky) = self
            .offset_to(keep)
            .ok_or_else(|| MapError::MisalignedGrids(format!("{self:?} vs {keep:?}")))?;
        let res = self.resolution_m;
        let cells = |d: f64| if d > 0.0 { (d / res).floor() as i64 } else { 0 };
        let [ox, oy] = self.origin_xy;
        let (w, h) = (self.width as i64, self.height as i64);
        let left = cells(extent[0] - ox).min(kx.max(0));
        let bottom = cells(extent[1] - oy).min(ky.max(0));
        let right = cells(ox + w as f64 * res - extent[2]).min((w - kx - keep.width as i64).max(0));
        let top = cells(oy + h as f64 * res - extent[3]).min((h - ky - keep.height as i64).max(0));
        Self::new(
            res,
            [ox + left as f64 * res, oy + bottom as f64 * res],
            (w - left - right).max(1) as usize,
            (h - bottom - top).max(1) as usize,
        )
    }

    /// The grid grown, in steps of at least a quarter of its size, so that the disk of
    /// `radius_m` around `point_in_world` lies inside. `Ok(None)` when it already does.
    pub fn grown_to_include(
        &self,
        point_in_world: Point2<f64>,
        radius_m: f64,
    ) -> Result<Option<Self>, MapError> {
        let r = Point2::new(radius_m, radius_m).coords;
        let lo = self.signed_cell_of(point_in_world - r);
        let hi = self.signed_cell_of(point_in_world + r);
        let (Some(lo), Some(hi)) = (lo, hi) else {
            return Err(MapError::invalid(
                "point_in_world",
                format!("{point_in_world:?} is not a finite point near the map"),
            ));
        };
        let grow = |len: usize, lo: i64, hi: i64| -> (i64, i64) {
            let step = (len / 4).max(16) as i64;
            let below = if lo < 0 { (-lo).max(step) } else { 0 };
            let above = if hi >= len as i64 {
                (hi - len as i64 + 1).max(step)
            } else {
                0
            };
            (below, above)
        };
        let (left, right) = grow(self.width, lo.0, hi.0);
        let (bottom, top) = grow(self.height, lo.1, hi.1);
        if left == 0 && right == 0 && bottom == 0 && top == 0 {
            return Ok(None);
        }
        let width = usize::try_from(self.width as i64 + left + right).unwrap_or(usize::MAX);
        let height = usize::try_from(self.height as i64 + bottom + top).unwrap_or(usize::MAX);
        Self::new(
            self.resolution_m,
            [
                self.origin_xy[0] - left as f64 * self.resolution_m,
                self.origin_xy[1] - bottom as f64 * self.resolution_m,
            ],
            width,
            height,
        )
        .map(Some)
    }
}

/// One value of type `T` per cell of a [`GridSpec`].
#[derive(Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid<T> {
    spec: GridSpec,
    data: Vec<T>,
}

// By hand for `clone_from`: a derived one allocates anew, and masks are copied into
// kept buffers every step.
impl<T: Clone> Clone for Grid<T> {
    fn clone(&self) -> Self {
        Self {
            spec: self.spec,
            data: self.data.clone(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        self.spec = source.spec;
        self.data.clone_from(&source.data);
    }
}

impl<T: Clone> Grid<T> {
    /// A grid with every cell set to `fill`.
    pub fn new(spec: GridSpec, fill: T) -> Self {
        Self {
            spec,
            data: vec![fill; spec.len()],
        }
    }

    /// A grid from row-major data (`iy * width + ix`); the length must match.
    pub fn from_vec(spec: GridSpec, data: Vec<T>) -> Result<Self, MapError> {
        if data.len() != spec.len() {
            return Err(MapError::SizeMismatch {
                what: "grid data",
                expected: spec.len().to_string(),
                got: data.len().to_string(),
            });
        }
        Ok(Self { spec, data })
    }

    /// The grid's geometry.
    pub const fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Row-major cell values.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// Row-major cell values, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the grid, returning its row-major values.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The value of a cell, `None` outside.
    pub fn get(&self, cell: Cell) -> Option<&T> {
        self.spec.index(cell).map(|i| &self.data[i])
    }

    /// The value of a cell, mutable; `None` outside.
    pub fn get_mut(&mut self, cell: Cell) -> Option<&mut T> {
        self.spec.index(cell).map(|i| &mut self.data[i])
    }

    /// The value at a world point, `None` outside.
    pub fn at_point(&self, point_in_world: Point2<f64>) -> Option<&T> {
        self.spec.cell_of(point_in_world).and_then(|c| self.get(c))
    }

    /// This grid copied onto `spec`, which must be on the same lattice; cells of `spec`
    /// outside this grid are `fill`, cells of this grid outside `spec` are dropped.
    pub fn resampled_to(&self, spec: GridSpec, fill: T) -> Result<Self, MapError> {
        let data = resample_rows(&self.data, &self.spec, spec, fill)?;
        Ok(Self { spec, data })
    }
}

impl<T> std::ops::Index<Cell> for Grid<T> {
    type Output = T;
    /// Panics outside the grid: use [`Grid::get`] for untrusted cells.
    fn index(&self, cell: Cell) -> &T {
        &self.data[cell.iy * self.spec.width + cell.ix]
    }
}

impl<T> std::ops::IndexMut<Cell> for Grid<T> {
    /// Panics outside the grid: use [`Grid::get_mut`] for untrusted cells.
    fn index_mut(&mut self, cell: Cell) -> &mut T {
        &mut self.data[cell.iy * self.spec.width + cell.ix]
    }
}

/// Row-major `data` of grid `from` copied onto `to` (same lattice): cells of `to`
/// outside `from` are `fill`, cells of `from` outside `to` are dropped.
pub(crate) fn resample_rows<T: Clone>(
    data: &[T],
    from: &GridSpec,
    to: GridSpec,
    fill: T,
) -> Result<Vec<T>, MapError> {
    if !to.is_aligned_with(from) || data.len() != from.len() {
        return Err(MapError::MisalignedGrids(format!("{from:?} vs {to:?}")));
    }
    let (ox, oy) = to.offset_to(from).unwrap_or((0, 0));
    let mut out = vec![fill; to.len()];
    let (w, h) = (from.width as i64, from.height as i64);
    // Copy the overlapping rows slice by slice.
    let x0 = ox.max(0);
    let x1 = (ox + w).min(to.width as i64);
    if x0 >= x1 {
        return Ok(out);
    }
    for iy in 0..h {
        let ty = iy + oy;
        if ty < 0 || ty >= to.height as i64 {
            continue;
        }
        let src = (iy * w + (x0 - ox)) as usize;
        let dst = (ty * to.width as i64 + x0) as usize;
        let n = (x1 - x0) as usize;
        out[dst..dst + n].clone_from_slice(&data[src..src + n]);
    }
    Ok(out)
}

/// Offset, in cells, of `inner`'s cell (0, 0) inside `outer` (both on one lattice and
/// `inner` inside `outer`): what a layer grown from `inner` to `outer` shifts by.
pub(crate) fn growth_offset(outer: &GridSpec, inner: &GridSpec) -> (usize, usize) {
    let (dx, dy) = outer.offset_to(inner).unwrap_or((0, 0));
    (dx.max(0) as usize, dy.max(0) as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> GridSpec {
        GridSpec::new(0.05, [-1.0, 2.0], 40, 30).unwrap()
    }

    #[test]
    fn grids_on_the_lattice_line_up_wherever_they_are_made() {
        let a = GridSpec::on_lattice(0.05, [3.013, -7.49], 100).unwrap();
        let b = GridSpec::on_lattice(0.05, [-120.7, 44.02], 30).unwrap();
        assert!(a.is_aligned_with(&b));
        assert!(a.is_aligned_with(&GridSpec::new(0.05, [0.0, 0.0], 1, 1).unwrap()));
        let c = a.cell_center(Cell::new(50, 50));
        assert!(
            (c.x - 3.025).abs() < 1e-9 && (c.y + 7.475).abs() < 1e-9,
            "{c:?}"
        );
        assert!(GridSpec::on_lattice(f64::NAN, [0.0, 0.0], 4).is_err());
        assert!(GridSpec::on_lattice(0.05, [f64::INFINITY, 0.0], 4).is_err());
    }

    #[test]
    fn a_grid_cloned_into_one_of_another_size_equals_its_source() {
        let mut small = Grid::new(GridSpec::new(0.1, [0.0, 0.0], 3, 2).unwrap(), 7u8);
        let mut big = Grid::new(spec(), 0u8);
        big[Cell::new(5, 6)] = 9;
        small.clone_from(&big);
        assert_eq!(small, big);
        big.clone_from(&Grid::new(
            GridSpec::new(0.1, [0.0, 0.0], 3, 2).unwrap(),
            1u8,
        ));
        assert_eq!(big.spec().len(), 6);
        assert!(big.data().iter().all(|&v| v == 1));
    }

    #[test]
    fn cell_of_and_center_round_trip() {
        let s = spec();
        let c = s.cell_of(Point2::new(-0.99, 2.01)).unwrap();
        assert_eq!(c, Cell::new(0, 0));
        let p = s.cell_center(Cell::new(3, 4));
        assert!((p.x - (-1.0 + 0.175)).abs() < 1e-12);
        assert!((p.y - (2.0 + 0.225)).abs() < 1e-12);
        assert_eq!(s.cell_of(p), Some(Cell::new(3, 4)));
    }

    #[test]
    fn out_of_bounds_is_none_not_wrapped() {
        let s = spec();
        assert_eq!(s.cell_of(Point2::new(-1.01, 2.5)), None);
        assert_eq!(s.cell_of(Point2::new(1.0, 2.5)), None); // x = origin + 40 * 0.05
        assert_eq!(s.cell_of(Point2::new(0.0, 3.5)), None);
        assert_eq!(s.cell_of(Point2::new(f64::NAN, 2.5)), None);
        assert_eq!(s.cell_of(Point2::new(f64::INFINITY, 2.5)), None);
        assert_eq!(s.index(Cell::new(40, 0)), None);
    }

    #[test]
    fn constructor_rejects_bad_specs() {
        assert!(GridSpec::new(0.0, [0.0, 0.0], 1, 1).is_err());
        assert!(GridSpec::new(f64::NAN, [0.0, 0.0], 1, 1).is_err());
        assert!(GridSpec::new(0.05, [f64::NAN, 0.0], 1, 1).is_err());
        assert!(GridSpec::new(0.05, [0.0, 0.0], 0, 5).is_err());
        assert!(matches!(
            GridSpec::new(0.05, [0.0, 0.0], usize::MAX, 2),
            Err(MapError::GridTooLarge { .. })
        ));
    }

    #[test]
    fn growth_keeps_contents_at_their_world_positions() {
        let s = spec();
        let mut g = Grid::new(s, 0u16);
        let p = Point2::new(-0.5, 2.5);
        *g.get_mut(s.cell_of(p).unwrap()).unwrap() = 7;
        let grown = s
            .grown_to_include(Point2::new(-3.0, 0.0), 0.5)
            .unwrap()
            .unwrap();
        assert!(grown.cell_of(Point2::new(-3.4, -0.4)).is_some());
        let g2 = g.resampled_to(grown, 0).unwrap();
        assert_eq!(g2.at_point(p), Some(&7));
        assert_eq!(g2.data().iter().filter(|&&v| v == 7).count(), 1);
        assert_eq!(
            s.grown_to_include(Point2::new(0.0, 2.5), 0.1).unwrap(),
            None
        );
    }

    #[test]
    fn resample_rejects_other_lattices() {
        let g = Grid::new(spec(), 0u8);
        let other = GridSpec::new(0.05, [-1.02, 2.0], 10, 10).unwrap();
        assert!(matches!(
            g.resampled_to(other, 0),
            Err(MapError::MisalignedGrids(_))
        ));
        let coarse = GridSpec::new(0.1, [-1.0, 2.0], 10, 10).unwrap();
        assert!(g.resampled_to(coarse, 0).is_err());
    }

    #[test]
    fn serde_validates() {
        let bad = r#"{"resolution_m":-1.0,"origin_xy":[0.0,0.0],"width":3,"height":3}"#;
        assert!(serde_json_like(bad).is_err());
    }

    // serde_json is not a dependency of this crate; parse through serde-saphyr (YAML is a
    // superset of JSON).
    fn serde_json_like(s: &str) -> Result<GridSpec, serde_saphyr::Error> {
        serde_saphyr::from_str(s)
    }
}
