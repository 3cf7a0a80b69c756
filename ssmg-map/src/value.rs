//! The value map: per-cell relevance of what the camera saw to the current target,
//! fused over frames with the confidence weighting of VLFM (Yokoyama et al., ICRA 2024).

use nalgebra::Point2;

use crate::{FrameFootprint, Grid, GridSpec, MapError};

/// Per-cell target relevance and its confidence.
///
/// A frame's relevance score (one number per image, from a [`crate::RelevanceScorer`])
/// is spread over the cells the frame observed ([`FrameFootprint`]); each cell's
/// confidence falls off with its angle θ from the optical axis,
/// `c = 0.25 + 0.75 cos²(θ · (π/2) / (fov/2))`, and a cell fuses old and new as
/// `v = (c_old v_old + c_new v_new) / (c_old + c_new)`,
/// `c = (c_old² + c_new²) / (c_old + c_new)`.
///
/// ```
/// use ssmg_map::{FrameFootprint, GridSpec, ValueMap, Cell};
/// let spec = GridSpec::centered(0.05, [0.0, 0.0], 100)?;
/// let mut values = ValueMap::new(spec);
/// let fp = FrameFootprint { spec, cells: vec![(Cell::new(50, 50), 0.0)], hfov_rad: 1.38, hits: 0 };
/// values.fuse(&fp, 0.8)?;
/// assert_eq!(values.value(Cell::new(50, 50)), Some(0.8));
/// # Ok::<(), ssmg_map::MapError>(())
/// ```
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ValueMap {
    value: Grid<f32>,
    confidence: Grid<f32>,
}

impl ValueMap {
    /// An empty value map (value 0, confidence 0 everywhere).
    pub fn new(spec: GridSpec) -> Self {
        Self {
            value: Grid::new(spec, 0.0),
            confidence: Grid::new(spec, 0.0),
        }
    }

    /// The grid's geometry.
    pub const fn spec(&self) -> &GridSpec {
        self.value.spec()
    }

    /// Per-cell values.
    pub const fn values(&self) -> &Grid<f32> {
        &self.value
    }

    /// Per-cell confidences, in [0, 1].
    pub const fn confidences(&self) -> &Grid<f32> {
        &self.confidence
    }

    /// Forgets everything (for a new target).
    pub fn clear(&mut self) {
        self.value.data_mut().fill(0.0);
        self.confidence.data_mut().fill(0.0);
    }

    /// The confidence of a cell at angle `angle_rad` from the optical axis of a camera
    /// with horizontal field of view `hfov_rad`.
    pub fn view_confidence(angle_rad: f32, hfov_rad: f32) -> f32 {
        let half = (hfov_rad / 2.0).max(f32::EPSILON);
        let theta = angle_rad.abs().min(half);
        let c = (theta * std::f32::consts::FRAC_PI_2 / half).cos();
        0.25 + 0.75 * c * c
    }

    /// Fuses one frame's relevance `score` over the cells it observed. Grows to cover the
    /// footprint's grid if that grew. Returns the number of cells updated.
    pub fn fuse(&mut self, footprint: &FrameFootprint, score: f32) -> Result<usize, MapError> {
        if !score.is_finite() {
            return Err(MapError::invalid(
                "relevance score",
                format!("{score} is not finite"),
            ));
        }
        if !(footprint.hfov_rad.is_finite() && footprint.hfov_rad > 0.0) {
            return Err(MapError::invalid("hfov_rad", "not positive"));
        }
        self.cover(&footprint.spec)?;
        let spec = *self.value.spec();
        let (dx, dy) = crate::grid::growth_offset(&spec, &footprint.spec);
        let mut n = 0;
        for &(cell, angle) in &footprint.cells {
            let Some(i) = spec.index(crate::Cell::new(cell.ix + dx, cell.iy + dy)) else {
                continue;
            };
            let c_new = Self::view_confidence(angle, footprint.hfov_rad);
            let c_old = self.confidence.data()[i];
            let v_old = self.value.data()[i];
            let sum = c_old + c_new;
            self.value.data_mut()[i] = (c_old * v_old + c_new * score) / sum;
            self.confidence.data_mut()[i] = (c_old * c_old + c_new * c_new) / sum;
            n += 1;
        }
        Ok(n)
    }

    /// Grows to the smallest grid holding both this map's grid and `spec` (same lattice).
    pub fn cover(&mut self, spec: &GridSpec) -> Result<(), MapError> {
        if spec == self.value.spec() {
            return Ok(());
        }
        let union = union_spec(self.value.spec(), spec)?;
        if &union != self.value.spec() {
            self.value = self.value.resampled_to(union, 0.0)?;
            self.confidence = self.confidence.resampled_to(union, 0.0)?;
        }
        Ok(())
    }

    /// The value of a cell, `None` outside.
    pub fn value(&self, cell: crate::Cell) -> Option<f32> {
        self.value.get(cell).copied()
    }

    /// The value at a world point, `None` outside.
    pub fn value_at(&self, point_in_world: Point2<f64>) -> Option<f32> {
        self.value.at_point(point_in_world).copied()
    }

    /// The confidence at a world point, `None` outside.
    pub fn confidence_at(&self, point_in_world: Point2<f64>) -> Option<f32> {
        self.confidence.at_point(point_in_world).copied()
    }

    /// The median of the values of observed cells (confidence > 0, value != 0) whose
    /// centres lie within `radius_m` of the point; `None` when there are none.
    pub fn median_in_disk(&self, center_in_world: Point2<f64>, radius_m: f64) -> Option<f32> {
        let spec = self.value.spec();
        let mut vals: Vec<f32> = spec
            .cells_in_disc(center_in_world, radius_m)
            .filter_map(|c| {
                let i = c.iy * spec.width() + c.ix;
                let v = self.value.data()[i];
                (self.confidence.data()[i] > 0.0 && v != 0.0).then_some(v)
            })
            .collect();
        if vals.is_empty() {
            return None;
        }
        let mid = vals.len() / 2;
        let (_, m, _) = vals.select_nth_unstable_by(mid, f32::total_cmp);
        let upper = *m;
        if vals.len() % 2 == 1 {
            return Some(upper);
        }
        let lower = vals[..mid]
            .iter()
            .copied()
            .fold(f32::NEG_INFINITY, f32::max);
        Some(f32::midpoint(lower, upper))
    }
}

/// The smallest grid on the common lattice holding both.
pub(crate) fn union_spec(a: &GridSpec, b: &GridSpec) -> Result<GridSpec, MapError> {
    if !a.is_aligned_with(b) {
        return Err(MapError::MisalignedGrids(format!("{a:?} vs {b:?}")));
    }
    let res = a.resolution_m();
    let (ax, ay) = (a.origin_xy()[0], a.origin_xy()[1]);
    let (bx, by) = (b.origin_xy()[0], b.origin_xy()[1]);
    let min_x = ax.min(bx);
    let min_y = ay.min(by);
    let max_x = (ax + a.width() as f64 * res).max(bx + b.width() as f64 * res);
    let max_y = (ay + a.height() as f64 * res).max(by + b.height() as f64 * res);
    GridSpec::new(
        res,
        [min_x, min_y],
        ((max_x - min_x) / res).round() as usize,
        ((max_y - min_y) / res).round() as usize,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Cell;

    fn fp(spec: GridSpec, cells: Vec<(Cell, f32)>) -> FrameFootprint {
        FrameFootprint {
            spec,
            cells,
            hfov_rad: 79f32.to_radians(),
            hits: 0,
        }
    }

    #[test]
    fn confidence_is_one_on_axis_and_quarter_at_edge() {
        let fov = 79f32.to_radians();
        assert!((ValueMap::view_confidence(0.0, fov) - 1.0).abs() < 1e-6);
        assert!((ValueMap::view_confidence(fov / 2.0, fov) - 0.25).abs() < 1e-6);
        assert!((ValueMap::view_confidence(-fov, fov) - 0.25).abs() < 1e-6);
    }

    #[test]
    fn fusion_follows_the_formula() {
        let spec = GridSpec::centered(0.1, [0.0, 0.0], 10).unwrap();
        let mut m = ValueMap::new(spec);
        let c = Cell::new(5, 5);
        let fov = 79f32.to_radians();
        m.fuse(&fp(spec, vec![(c, 0.0)]), 1.0).unwrap();
        let a = 0.3f32;
        m.fuse(&fp(spec, vec![(c, a)]), 0.0).unwrap();
        let c2 = ValueMap::view_confidence(a, fov);
        let expect_v = (1.0 * 1.0 + c2 * 0.0) / (1.0 + c2);
        let expect_c = (1.0 + c2 * c2) / (1.0 + c2);
        assert!((m.value(c).unwrap() - expect_v).abs() < 1e-6);
        assert!((m.confidences()[c] - expect_c).abs() < 1e-6);
    }

    #[test]
    fn nan_score_is_rejected_and_changes_nothing() {
        let spec = GridSpec::centered(0.1, [0.0, 0.0], 10).unwrap();
        let mut m = ValueMap::new(spec);
        let before = m.clone();
        assert!(
            m.fuse(&fp(spec, vec![(Cell::new(1, 1), 0.0)]), f32::NAN)
                .is_err()
        );
        assert_eq!(m, before);
    }

    #[test]
    fn grows_to_cover_a_grown_footprint() {
        let spec = GridSpec::centered(0.1, [0.0, 0.0], 10).unwrap();
        let mut m = ValueMap::new(spec);
        m.fuse(&fp(spec, vec![(Cell::new(0, 0), 0.0)]), 0.5)
            .unwrap();
        let p = spec.cell_center(Cell::new(0, 0));
        let big = spec
            .grown_to_include(Point2::new(5.0, 5.0), 0.0)
            .unwrap()
            .unwrap();
        m.fuse(&fp(big, vec![]), 0.5).unwrap();
        assert_eq!(m.spec(), &big);
        assert_eq!(m.value_at(p), Some(0.5));
    }

    #[test]
    fn median_in_disk_ignores_unobserved() {
        let spec = GridSpec::centered(0.1, [0.0, 0.0], 20).unwrap();
        let mut m = ValueMap::new(spec);
        let cells: Vec<_> = (8..12).map(|i| (Cell::new(i, 10), 0.0)).collect();
        for (k, c) in cells.iter().enumerate() {
            m.fuse(&fp(spec, vec![*c]), (k + 1) as f32).unwrap();
        }
        assert_eq!(m.median_in_disk(Point2::new(0.0, 0.05), 1.0), Some(2.5));
        assert_eq!(m.median_in_disk(Point2::new(-0.9, -0.9), 0.05), None);
        assert_eq!(m.median_in_disk(Point2::new(0.0, 0.0), f64::NAN), None);
    }
}
