//! Distance matrices between the points a plan visits, on the navigable grid or along a
//! weighted graph (the skeleton, with its edges' polyline lengths). Unreachable pairs
//! are `None`, never a large number that would dominate the objective.

use nalgebra::Point2;
use ssmg_map::{Cell, Grid, GridSpec};

use crate::PlanError;

/// Pairwise distances, `None` where no path exists.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceMatrix {
    n: usize,
    d: Vec<Option<f64>>,
}

impl DistanceMatrix {
    /// Number of points.
    pub const fn len(&self) -> usize {
        self.n
    }

    /// Whether there are none.
    pub const fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The distance between two points, `None` if unreachable or out of range.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        (i < self.n && j < self.n)
            .then(|| self.d[i * self.n + j])
            .flatten()
    }

    /// The unreachable pairs `(i, j)`, `i < j`.
    pub fn unreachable_pairs(&self) -> Vec<(usize, usize)> {
        (0..self.n)
            .flat_map(|i| (i + 1..self.n).map(move |j| (i, j)))
            .filter(|&(i, j)| self.get(i, j).is_none())
            .collect()
    }

    /// The points reachable from `start` (itself included, if it is on the map).
    pub fn reachable_from(&self, start: usize) -> Vec<usize> {
        (0..self.n)
            .filter(|&j| self.get(start, j).is_some())
            .collect()
    }

    /// The dense matrix over `nodes` (in that order), for [`crate::Problem`]; an error
    /// names the first unreachable pair.
    pub fn dense(&self, nodes: &[usize]) -> Result<Vec<Vec<f64>>, PlanError> {
        nodes
            .iter()
            .map(|&i| {
                nodes
                    .iter()
                    .map(|&j| {
                        self.get(i, j).ok_or_else(|| {
                            PlanError::InvalidDistances(format!(
                                "points {i} and {j} are not connected"
                            ))
                        })
                    })
                    .collect()
            })
            .collect()
    }

    pub(crate) fn from_rows(rows: &[Vec<Option<f64>>]) -> Self {
        let n = rows.len();
        let mut d = vec![None; n * n];
        for i in 0..n {
            for j in 0..n {
                // Enforce exact symmetry (both directions are searched separately).
                d[i * n + j] = match (rows[i][j], rows[j][i]) {
                    (Some(a), Some(b)) => Some(a.min(b)),
                    (a, b) => a.or(b),
                };
            }
        }
        Self { n, d }
    }
}

/// Straight-line distances between world points: for open spaces, or as an optimistic
/// bound where no map is known yet.
pub fn euclidean_matrix(points: &[Point2<f64>]) -> Vec<Vec<f64>> {
    points
        .iter()
        .map(|a| points.iter().map(|b| (a - b).norm()).collect())
        .collect()
}

/// Geodesic distances between world points over the navigable cells (one Dijkstra per
/// point). A point outside the grid or on a blocked cell reaches nothing.
pub fn geodesic_matrix(navigable: &Grid<bool>, points: &[Point2<f64>]) -> DistanceMatrix {
    matrix_reusing(navigable, points, |_, _| None)
}

/// A [`geodesic_matrix`] kept with the mask and points it was computed from, so that
/// the next one over the same mask searches only what it does not know: a plan made
/// every step sees the same mask on many steps, with the robot's own point moved or a
/// frontier point added. Use it where distances are asked for again and again over a
/// mask that changes now and then; [`geodesic_matrix`] for one matrix.
///
/// A pair is searched from its earlier point; the distance between two points the last
/// matrix also held, in the same order, is taken from it, and equals a fresh search
/// bit for bit (a search's settled distances do not depend on where it stops).
///
/// ```
/// use nalgebra::Point2;
/// use ssmg_map::{Grid, GridSpec};
/// use ssmg_plan::{GeodesicMatrix, geodesic_matrix};
///
/// let nav = Grid::new(GridSpec::new(0.1, [0.0, 0.0], 40, 10).unwrap(), true);
/// let a = vec![Point2::new(0.15, 0.5), Point2::new(3.05, 0.5), Point2::new(3.95, 0.5)];
/// let kept = GeodesicMatrix::new(nav.clone(), a);
/// // The robot moved: only the search from its new point is made.
/// let b = vec![Point2::new(0.55, 0.5), Point2::new(3.05, 0.5), Point2::new(3.95, 0.5)];
/// let kept = kept.update(nav.clone(), b.clone());
/// assert_eq!(kept.matrix(), &geodesic_matrix(&nav, &b));
/// ```
#[derive(Debug, Clone)]
pub struct GeodesicMatrix {
    navigable: Grid<bool>,
    points: Vec<Point2<f64>>,
    matrix: DistanceMatrix,
}

impl GeodesicMatrix {
    /// The distances between `points` over `navigable`.
    pub fn new(navigable: Grid<bool>, points: Vec<Point2<f64>>) -> Self {
        let matrix = geodesic_matrix(&navigable, &points);
        Self {
            navigable,
            points,
            matrix,
        }
    }

    /// The distances between `points` over `navigable`, reusing this matrix's pairs
    /// when the mask is the same: equal to [`Self::new`] on the same arguments.
    #[must_use]
    pub fn update(self, navigable: Grid<bool>, points: Vec<Point2<f64>>) -> Self {
        if navigable != self.navigable {
            return Self::new(navigable, points);
        }
        if points == self.points {
            return self;
        }
        let before: Vec<Option<usize>> = points
            .iter()
            .map(|p| self.points.iter().position(|q| q == p))
            .collect();
        let matrix = matrix_reusing(&navigable, &points, |k, j| match (before[k], before[j]) {
            (Some(a), Some(b)) if a < b => Some(self.matrix.get(a, b)),
            _ => None,
        });
        Self {
            navigable,
            points,
            matrix,
        }
    }

    /// The distances.
    pub const fn matrix(&self) -> &DistanceMatrix {
        &self.matrix
    }

    /// The mask they were computed on.
    pub const fn navigable(&self) -> &Grid<bool> {
        &self.navigable
    }

    /// The points, in the matrix's order.
    pub fn points(&self) -> &[Point2<f64>] {
        &self.points
    }
}

/// [`geodesic_matrix`], with the pairs `known(k, j)` answers (`k < j`, the distance
/// as a search from point `k` would give it) taken from there.
fn matrix_reusing(
    navigable: &Grid<bool>,
    points: &[Point2<f64>],
    known: impl Fn(usize, usize) -> Option<Option<f64>>,
) -> DistanceMatrix {
    let s = navigable.spec();
    let cells: Vec<_> = points.iter().map(|p| s.cell_of(*p)).collect();
    let target_of = |c: &Option<Cell>| c.and_then(|c| s.index(c)).filter(|&i| navigable.data()[i]);
    // The search from point i stops once the points after it that are not known are
    // settled: the pairs before it were settled by their own searches, and the rest of
    // the map does not change these distances. The last point needs no search.
    let rows: Vec<Vec<Option<f64>>> = cells
        .iter()
        .enumerate()
        .map(|(k, src)| {
            let Some(from) = target_of(src) else {
                return vec![None; cells.len()];
            };
            let kept: Vec<Option<Option<f64>>> = (0..cells.len())
                .map(|j| (j > k).then(|| known(k, j)).flatten())
                .collect();
            let later: Vec<usize> = cells
                .iter()
                .enumerate()
                .skip(k + 1)
                .filter(|(j, _)| kept[*j].is_none())
                .filter_map(|(_, c)| target_of(c))
                .collect();
            let field = (!later.is_empty()).then(|| {
                crate::grid_search::distance_field_until(navigable, s.cell_at(from), &later)
            });
            // Only the pairs from here on: an earlier point's cell may be unsettled.
            cells
                .iter()
                .enumerate()
                .map(|(j, dst)| match j.cmp(&k) {
                    std::cmp::Ordering::Less => None,
                    std::cmp::Ordering::Equal => Some(0.0),
                    std::cmp::Ordering::Greater => kept[j].unwrap_or_else(|| {
                        let v = field.as_ref()?[target_of(dst)?];
                        v.is_finite().then_some(f64::from(v))
                    }),
                })
                .collect()
        })
        .collect();
    DistanceMatrix::from_rows(&rows)
}

/// Shortest-path distances between `points` (node indices) of an undirected graph of
/// `node_count` nodes and weighted `edges` (a, b, length in metres).
pub fn graph_matrix(
    node_count: usize,
    edges: &[(usize, usize, f64)],
    points: &[usize],
) -> Result<DistanceMatrix, PlanError> {
    let mut adj = vec![Vec::new(); node_count];
    for &(a, b, w) in edges {
        if a >= node_count || b >= node_count {
            return Err(PlanError::invalid(
                "edge",
                format!("({a}, {b}) names a node beyond {node_count}"),
            ));
        }
        if !(w.is_finite() && w >= 0.0) {
            return Err(PlanError::InvalidDistances(format!(
                "edge ({a}, {b}) has length {w}"
            )));
        }
        adj[a].push((b, w));
        adj[b].push((a, w));
    }
    if let Some(p) = points.iter().find(|&&p| p >= node_count) {
        return Err(PlanError::invalid(
            "point",
            format!("node {p} is beyond {node_count}"),
        ));
    }
    let rows: Vec<Vec<Option<f64>>> = points
        .iter()
        .map(|&src| {
            let mut dist = vec![f64::INFINITY; node_count];
            dist[src] = 0.0;
            let mut heap =
                std::collections::BinaryHeap::from([(std::cmp::Reverse(Ordered(0.0)), src)]);
            while let Some((std::cmp::Reverse(Ordered(d)), i)) = heap.pop() {
                if d > dist[i] {
                    continue;
                }
                for &(j, w) in &adj[i] {
                    if d + w < dist[j] {
                        dist[j] = d + w;
                        heap.push((std::cmp::Reverse(Ordered(d + w)), j));
                    }
                }
            }
            points
                .iter()
                .map(|&j| dist[j].is_finite().then_some(dist[j]))
                .collect()
        })
        .collect();
    Ok(DistanceMatrix::from_rows(&rows))
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Ordered(f64);
impl Eq for Ordered {}
impl PartialOrd for Ordered {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Ordered {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// A grid `factor` times coarser whose cell is navigable when any of its fine cells
/// is. Navigable cells on two sides of a wall are at least twice the agent radius
/// apart, more than a coarse cell, so this does not join what a wall separates.
pub fn coarsen(nav: &Grid<bool>, factor: usize) -> Grid<bool> {
    let factor = factor.max(1);
    let s = nav.spec();
    let (w, h) = (s.width().div_ceil(factor), s.height().div_ceil(factor));
    let Ok(spec) = GridSpec::new(s.resolution_m() * factor as f64, s.origin_xy(), w, h) else {
        return nav.clone();
    };
    // Band by band: the fine rows of a coarse row are first OR-ed into one (a loop the
    // compiler vectorises), then its cells reduced `factor` at a time. This runs on the
    // whole map at every plan.
    let fw = s.width().max(1);
    let mut data = vec![false; w * h];
    let mut band = vec![false; fw];
    for (out, rows) in data.chunks_exact_mut(w).zip(nav.data().chunks(fw * factor)) {
        band.fill(false);
        for row in rows.chunks_exact(fw) {
            for (b, &f) in band.iter_mut().zip(row) {
                *b |= f;
            }
        }
        for (o, fine) in out.iter_mut().zip(band.chunks(factor)) {
            // A fold, not `contains`: the early exit kept this from vectorising.
            *o = fine.iter().fold(false, |a, &f| a | f);
        }
    }
    Grid::from_vec(spec, data).unwrap_or_else(|_| nav.clone())
}

/// [`coarsen`] kept up to date as the mask changes: the coarse cells over the fine
/// cells `changed` (indices into `nav`) are computed again from `nav`, the rest kept.
/// Equals `coarsen(nav, factor)` when `coarse` was that of a mask that differs from
/// `nav` only at `changed`; a `coarse` of another size is computed whole.
pub fn recoarsen(nav: &Grid<bool>, factor: usize, coarse: &mut Grid<bool>, changed: &[usize]) {
    let factor = factor.max(1);
    let s = nav.spec();
    let (fw, fh) = (s.width(), s.height());
    let (w, h) = (fw.div_ceil(factor), fh.div_ceil(factor));
    // The geometry `coarsen` gives.
    let want = GridSpec::new(s.resolution_m() * factor as f64, s.origin_xy(), w, h);
    if want.ok().as_ref() != Some(coarse.spec()) {
        *coarse = coarsen(nav, factor);
        return;
    }
    let fine = nav.data();
    let mut last = usize::MAX;
    for &i in changed {
        let (cx, cy) = (i % fw / factor, i / fw / factor);
        let k = cy * w + cx;
        // Changes come in runs along rows: a coarse cell once per run.
        if k == last {
            continue;
        }
        last = k;
        let any = (cy * factor..((cy + 1) * factor).min(fh)).any(|y| {
            let row = &fine[y * fw..(y + 1) * fw];
            row[cx * factor..((cx + 1) * factor).min(fw)]
                .iter()
                .any(|&f| f)
        });
        coarse.data_mut()[k] = any;
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use ssmg_map::Cell;

    proptest! {
        #[test]
        fn a_coarse_cell_is_navigable_exactly_when_one_of_its_fine_cells_is(
            w in 1usize..30, h in 1usize..30, factor in 1usize..6,
            bits in proptest::collection::vec(any::<bool>(), 900),
        ) {
            let spec = GridSpec::new(0.05, [1.0, -2.0], w, h).unwrap();
            let fine = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
            let coarse = coarsen(&fine, factor);
            let cs = *coarse.spec();
            prop_assert_eq!((cs.width(), cs.height()), (w.div_ceil(factor), h.div_ceil(factor)));
            let (a, b) = (cs.origin_xy(), spec.origin_xy());
            prop_assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
            prop_assert!((cs.resolution_m() - 0.05 * factor as f64).abs() < 1e-12);
            for i in 0..cs.len() {
                let c = cs.cell_at(i);
                let any = (0..spec.len()).map(|j| spec.cell_at(j)).any(|f| {
                    f.ix / factor == c.ix && f.iy / factor == c.iy && fine[f]
                });
                prop_assert_eq!(coarse[c], any, "{:?}", c);
            }
        }

        #[test]
        fn a_coarse_mask_kept_up_to_date_equals_a_fresh_one(
            w in 1usize..30, h in 1usize..30, factor in 1usize..6,
            bits in proptest::collection::vec(any::<bool>(), 900),
            flips in proptest::collection::vec(0usize..900, 0..40),
        ) {
            let spec = GridSpec::new(0.05, [1.0, -2.0], w, h).unwrap();
            let mut fine = Grid::from_vec(spec, bits[..w * h].to_vec()).unwrap();
            let mut coarse = coarsen(&fine, factor);
            let mut changed: Vec<usize> = flips.iter().map(|&i| i % (w * h)).collect();
            changed.sort_unstable();
            changed.dedup();
            for &i in &changed {
                fine.data_mut()[i] = !fine.data()[i];
            }
            recoarsen(&fine, factor, &mut coarse, &changed);
            prop_assert_eq!(&coarse, &coarsen(&fine, factor));
            // One of another size is computed whole.
            let mut other = coarsen(&fine, factor + 1);
            recoarsen(&fine, factor, &mut other, &[]);
            prop_assert_eq!(&other, &coarsen(&fine, factor));
        }
    }

    proptest! {
        /// A matrix updated from the last one over the same mask (the points moved,
        /// added, dropped, reordered, repeated) equals one computed afresh, bit for
        /// bit; over another mask too.
        #[test]
        fn an_updated_geodesic_matrix_equals_a_fresh_one(
            bits in proptest::collection::vec(prop::bool::weighted(0.8), 400),
            other in proptest::collection::vec(prop::bool::weighted(0.8), 400),
            first in proptest::collection::vec(0usize..400, 0..7),
            picks in proptest::collection::vec(0usize..20, 0..9),
            fresh in proptest::collection::vec(0usize..400, 0..3),
            same_mask in any::<bool>(),
        ) {
            let spec = GridSpec::new(0.1, [0.0, 0.0], 20, 20).unwrap();
            let nav = Grid::from_vec(spec, bits).unwrap();
            let at = |i: usize| spec.cell_center(spec.cell_at(i));
            let a: Vec<Point2<f64>> = first.iter().map(|&i| at(i)).collect();
            // The next points: some of the first (any order, maybe twice), some new,
            // one off the grid.
            let mut b: Vec<Point2<f64>> = picks
                .iter()
                .filter_map(|&k| a.get(k % a.len().max(1)).copied())
                .collect();
            b.extend(fresh.iter().map(|&i| at(i)));
            b.push(Point2::new(-5.0, 0.0));
            let next = if same_mask { nav.clone() } else { Grid::from_vec(spec, other).unwrap() };
            let kept = GeodesicMatrix::new(nav, a).update(next.clone(), b.clone());
            let want = geodesic_matrix(&next, &b);
            for i in 0..b.len() {
                for j in 0..b.len() {
                    prop_assert_eq!(
                        kept.matrix().get(i, j).map(f64::to_bits),
                        want.get(i, j).map(f64::to_bits),
                        "{} -> {}", i, j
                    );
                }
            }
            prop_assert_eq!(kept.points(), &b[..]);
            prop_assert_eq!(kept.navigable(), &next);
        }
    }

    proptest! {
        /// Stopping each search once the later points are settled changes no distance:
        /// the matrix equals the one read off full distance fields.
        #[test]
        fn geodesic_distances_equal_those_of_full_fields(
            bits in proptest::collection::vec(prop::bool::weighted(0.8), 400),
            pts in proptest::collection::vec((0.0f64..2.0, 0.0f64..2.0), 1..6),
        ) {
            let spec = GridSpec::new(0.1, [0.0, 0.0], 20, 20).unwrap();
            let nav = Grid::from_vec(spec, bits).unwrap();
            let points: Vec<Point2<f64>> = pts.iter().map(|&(x, y)| Point2::new(x, y)).collect();
            let m = geodesic_matrix(&nav, &points);
            let cell = |p: &Point2<f64>| spec.index(spec.cell_of(*p).unwrap()).unwrap();
            let fields: Vec<Vec<f32>> = points
                .iter()
                .map(|a| crate::grid_search::distance_field_m(&nav, spec.cell_of(*a).unwrap()))
                .collect();
            for (i, a) in points.iter().enumerate() {
                for (j, b) in points.iter().enumerate() {
                    let one = |f: &[f32], c: usize| f[c].is_finite().then_some(f64::from(f[c]));
                    // Each pair is searched from its earlier point.
                    let want = if i <= j {
                        one(&fields[i], cell(b))
                    } else {
                        one(&fields[j], cell(a))
                    };
                    prop_assert_eq!(m.get(i, j), want, "{} -> {}", i, j);
                    // The other direction sums the same steps in another order.
                    if let (Some(x), Some(y)) = (want, one(&fields[j], cell(a))) {
                        prop_assert!((x - y).abs() <= 1e-5 * x.max(1.0), "{} -> {}", i, j);
                    }
                }
            }
        }
    }

    #[test]
    fn a_wall_makes_a_pair_unreachable() {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 10, 3).unwrap();
        let mut g = Grid::new(spec, true);
        for iy in 0..3 {
            *g.get_mut(Cell::new(5, iy)).unwrap() = false;
        }
        let pts = [
            Point2::new(0.05, 0.15),
            Point2::new(0.45, 0.15),
            Point2::new(0.95, 0.15),
            Point2::new(50.0, 0.0),
        ];
        let m = geodesic_matrix(&g, &pts);
        assert!((m.get(0, 1).unwrap() - 0.4).abs() < 1e-6);
        assert_eq!(m.get(0, 2), None);
        assert_eq!(m.get(3, 3), None);
        assert_eq!(m.reachable_from(0), vec![0, 1]);
        assert!(m.unreachable_pairs().contains(&(1, 2)));
        assert!(m.dense(&[0, 1]).is_ok());
        assert!(matches!(
            m.dense(&[0, 2]),
            Err(PlanError::InvalidDistances(_))
        ));
    }

    #[test]
    fn graph_distances_follow_edges() {
        let edges = [(0, 1, 2.0), (1, 2, 2.0), (0, 2, 5.0), (3, 4, 1.0)];
        let m = graph_matrix(5, &edges, &[0, 2, 3]).unwrap();
        assert_eq!(m.get(0, 1), Some(4.0));
        assert_eq!(m.get(0, 2), None);
        assert!(graph_matrix(2, &[(0, 5, 1.0)], &[0]).is_err());
        assert!(graph_matrix(2, &[(0, 1, f64::NAN)], &[0]).is_err());
    }
}
