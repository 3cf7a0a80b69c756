//! The stateful extractor: full and incremental extraction with stable node ids.

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use ssmg_map::{Cell, CellRect, Connectivity, Grid, GridSpec, fill_spans};

use crate::graph::{self, NodeId, RawEdge, RawNode, SkeletonEdge, SkeletonGraph, SkeletonNode};
use crate::thin::Padded;
use crate::{NodeKind, SkeletonError};

/// Parameters of [`Skeletonizer`].
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SkeletonConfig {
    /// Erode the free mask by a disk of this radius (pixels) before thinning: wall
    /// noise then grows fewer spurs, at the price of closing gaps narrower than twice
    /// the radius. 0 disables it.
    pub erode_px: usize,
    /// Spurs (endpoint to junction) shorter than this are pruned, repeatedly.
    pub min_spur_length_m: f64,
    /// A node of a new extraction within this distance of a node of the previous one
    /// keeps that node's id.
    pub id_tolerance_m: f64,
}

impl Default for SkeletonConfig {
    fn default() -> Self {
        Self {
            erode_px: 0,
            min_spur_length_m: 0.5,
            id_tolerance_m: 0.5,
        }
    }
}

/// Extracts the skeleton graph of a free-space mask and keeps it up to date.
///
/// ```
/// use ssmg_map::{Grid, GridSpec, Cell};
/// use ssmg_skeleton::{Skeletonizer, SkeletonConfig, NodeKind};
/// // A plus-shaped corridor: one junction, four endpoints.
/// let spec = GridSpec::new(0.05, [0.0, 0.0], 61, 61)?;
/// let mut free = Grid::new(spec, false);
/// for i in 0..61 {
///     for w in 27..34 {
///         *free.get_mut(Cell::new(i, w)).unwrap() = true;
///         *free.get_mut(Cell::new(w, i)).unwrap() = true;
///     }
/// }
/// let mut sk = Skeletonizer::new(SkeletonConfig::default())?;
/// let graph = sk.extract(&free);
/// assert_eq!(graph.nodes_of_kind(NodeKind::Junction).count(), 1);
/// assert_eq!(graph.nodes_of_kind(NodeKind::Endpoint).count(), 4);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct Skeletonizer {
    config: SkeletonConfig,
    graph: Option<SkeletonGraph>,
    mask: Option<Grid<bool>>,
    next_id: u32,
}

impl Skeletonizer {
    /// A skeletonizer with no skeleton yet.
    pub fn new(config: SkeletonConfig) -> Result<Self, SkeletonError> {
        let metres = |v: f64| v.is_finite() && v >= 0.0;
        let rules = [
            (
                "min_spur_length_m",
                metres(config.min_spur_length_m),
                "finite and at least 0",
            ),
            (
                "id_tolerance_m",
                metres(config.id_tolerance_m),
                "finite and at least 0",
            ),
            ("erode_px", config.erode_px <= 64, "at most 64"),
        ];
        if let Some((field, _, rule)) = rules.into_iter().find(|r| !r.1) {
            return Err(SkeletonError::InvalidConfig(format!(
                "SkeletonConfig::{field} must be {rule}"
            )));
        }
        Ok(Self {
            config,
            graph: None,
            mask: None,
            next_id: 0,
        })
    }

    /// A skeletonizer that continues from a saved graph: the next extraction matches
    /// its nodes (so their ids survive a restart), and fresh ids start at `next_id`
    /// (at least one past the graph's largest id). The first update after resuming is a
    /// full extraction, since the eroded mask is not saved.
    pub fn resume(
        config: SkeletonConfig,
        graph: SkeletonGraph,
        next_id: u32,
    ) -> Result<Self, SkeletonError> {
        let mut s = Self::new(config)?;
        let past_max = graph
            .nodes()
            .map(|n| n.id.0.saturating_add(1))
            .max()
            .unwrap_or(0);
        s.next_id = next_id.max(past_max);
        s.graph = Some(graph);
        Ok(s)
    }

    /// The id the next new node will get.
    pub const fn next_id(&self) -> u32 {
        self.next_id
    }

    /// The parameters.
    pub const fn config(&self) -> &SkeletonConfig {
        &self.config
    }

    /// The last extracted graph.
    pub const fn graph(&self) -> Option<&SkeletonGraph> {
        self.graph.as_ref()
    }

    /// The last extracted graph, taken out without a copy: for a caller that needs
    /// only one extraction and wants to keep its result.
    pub fn into_graph(self) -> Option<SkeletonGraph> {
        self.graph
    }

    /// Extracts the whole skeleton of `free` (true = free). Nodes near nodes of the
    /// previous extraction keep their ids.
    pub fn extract(&mut self, free: &Grid<bool>) -> &SkeletonGraph {
        let spec = *free.spec();
        let mask = erode(free, self.config.erode_px, spec.full_rect());
        let mut p = Padded::new(spec.width(), spec.height());
        for (y, row) in mask.data().chunks_exact(spec.width()).enumerate() {
            let start = p.at(0, y);
            for (dst, &b) in p.px[start..start + spec.width()].iter_mut().zip(row) {
                *dst = u8::from(b);
            }
        }
        let mut fg = p.thin();
        let (raw_nodes, raw_edges) =
            graph::prune(&mut p, &mut fg, 0, 0, &spec, self.config.min_spur_length_m);
        let mut skeleton = Grid::new(spec, false);
        paste(&p, &fg, &mut skeleton, 0, 0);
        let old: Vec<SkeletonNode> = self
            .graph
            .take()
            .map(|g| g.nodes.into_values().collect())
            .unwrap_or_default();
        let mut g = SkeletonGraph {
            skeleton,
            nodes: BTreeMap::new(),
            edges: Vec::new(),
        };
        self.splice(&mut g, raw_nodes, raw_edges, &old);
        self.mask = Some(mask);
        self.graph.insert(g)
    }

    /// Brings the skeleton up to date after `free` changed inside `dirty` (as reported
    /// by the occupancy grid), recomputing only the free components the change touches.
    /// Falls back to [`Self::extract`] when there is no previous skeleton or the grid's
    /// geometry changed. The result equals a full extraction of `free`.
    pub fn update(&mut self, free: &Grid<bool>, dirty: Option<CellRect>) -> &SkeletonGraph {
        let spec = *free.spec();
        let (Some(old_mask), Some(dirty)) = (self.mask.take(), dirty) else {
            return self.extract(free);
        };
        if old_mask.spec() != &spec || self.graph.as_ref().map(SkeletonGraph::spec) != Some(&spec) {
            return self.extract(free);
        }
        let r = self.config.erode_px;
        // The eroded mask can change up to r pixels outside the edit.
        let changed = dirty.expanded(r, &spec);
        let mut mask = old_mask.clone();
        let window = erode(free, r, changed);
        copy_rect(&window, &mut mask, changed);
        // Components of the old and the new mask that touch the change (one more pixel
        // of margin: an edit can join components that only touch at its border).
        let touch = changed.expanded(1, &spec);
        // When the change touches components spanning most of the map, redoing them is
        // a full extraction plus bookkeeping: do the full one (same result).
        let limit = spec.len().div_ceil(2);
        let Some(new_region) = components_touching(&mask, touch, limit) else {
            return self.extract(free);
        };
        let Some(old_region) = components_touching(&old_mask, touch, limit) else {
            return self.extract(free);
        };
        let Some(bbox) = union_rect(old_region.1, new_region.1) else {
            self.mask = Some(mask);
            return self.graph.get_or_insert_with(|| empty_graph(spec));
        };
        if bbox.width() * bbox.height() >= limit {
            return self.extract(free);
        }
        let mut g = self.graph.take().unwrap_or_else(|| empty_graph(spec));
        // Drop what the old components had.
        for &i in &old_region.0 {
            g.skeleton.data_mut()[i] = false;
        }
        let in_old = |c: &Cell| spec.index(*c).is_some_and(|i| old_region.2[i]);
        let removed: Vec<SkeletonNode> = g
            .nodes
            .values()
            .filter(|n| n.cells.first().is_some_and(&in_old))
            .cloned()
            .collect();
        for n in &removed {
            g.nodes.remove(&n.id);
        }
        g.edges
            .retain(|e| g.nodes.contains_key(&e.a) && g.nodes.contains_key(&e.b));
        // Thin the new components alone, in their bounding box.
        let (x0, y0) = (bbox.min_ix, bbox.min_iy);
        let mut p = Padded::new(bbox.width(), bbox.height());
        for &i in &new_region.0 {
            let c = spec.cell_at(i);
            let j = p.at(c.ix - x0, c.iy - y0);
            p.px[j] = 1;
        }
        let mut fg = p.thin();
        let (raw_nodes, raw_edges) = graph::prune(
            &mut p,
            &mut fg,
            x0,
            y0,
            &spec,
            self.config.min_spur_length_m,
        );
        paste(&p, &fg, &mut g.skeleton, x0, y0);
        self.splice(&mut g, raw_nodes, raw_edges, &removed);
        self.mask = Some(mask);
        self.graph.insert(g)
    }

    /// Adds raw nodes and edges to `g`, giving each node the id of the nearest
    /// `previous` node within the tolerance (one-to-one, nearest pairs first, same kind
    /// before other kinds), or a fresh id.
    fn splice(
        &mut self,
        g: &mut SkeletonGraph,
        nodes: Vec<RawNode>,
        edges: Vec<RawEdge>,
        previous: &[SkeletonNode],
    ) {
        let tol = self.config.id_tolerance_m;
        let mut pairs = Vec::new();
        for (k, n) in nodes.iter().enumerate() {
            for o in previous {
                let d = (o.position_in_world - n.position).norm();
                if d <= tol {
                    pairs.push((u8::from(o.kind != n.kind), d, o.id, k));
                }
            }
        }
        pairs.sort_by(|a, b| {
            a.0.cmp(&b.0)
                .then(a.1.total_cmp(&b.1))
                .then(a.2.cmp(&b.2))
                .then(a.3.cmp(&b.3))
        });
        let mut ids: Vec<Option<NodeId>> = vec![None; nodes.len()];
        let mut taken = std::collections::BTreeSet::new();
        for (_, _, id, k) in pairs {
            if ids[k].is_none() && !g.nodes.contains_key(&id) && taken.insert(id) {
                ids[k] = Some(id);
            }
        }
        let ids: Vec<NodeId> = ids
            .into_iter()
            .map(|id| {
                id.unwrap_or_else(|| {
                    let id = NodeId(self.next_id);
                    self.next_id = self.next_id.wrapping_add(1);
                    id
                })
            })
            .collect();
        let spec = *g.spec();
        for e in edges {
            g.edges.push(SkeletonEdge {
                a: ids[e.a],
                b: ids[e.b],
                polyline_in_world: graph::polyline(&nodes[e.a], &e.cells, &nodes[e.b], &spec),
                cells: e.cells,
                length_m: e.length_m,
            });
        }
        for (n, id) in nodes.into_iter().zip(ids) {
            g.nodes.insert(
                id,
                SkeletonNode {
                    id,
                    kind: n.kind,
                    position_in_world: n.position,
                    cells: n.cells,
                },
            );
        }
    }
}

/// Sets the cells of `grid` at the foreground pixels `fg` of the thinned crop `p` (its
/// pixel (x, y) being cell (x + x0, y + y0)).
fn paste(p: &Padded, fg: &[usize], grid: &mut Grid<bool>, x0: usize, y0: usize) {
    let w = grid.spec().width();
    let data = grid.data_mut();
    for &i in fg {
        let (x, y) = p.xy(i);
        data[(y + y0) * w + x + x0] = true;
    }
}

fn empty_graph(spec: GridSpec) -> SkeletonGraph {
    SkeletonGraph {
        skeleton: Grid::new(spec, false),
        nodes: BTreeMap::new(),
        edges: Vec::new(),
    }
}

/// The mask eroded by a disk of radius `r` pixels, computed inside `rect` only (cells
/// outside `rect` are copied unchanged); cells beyond the grid count as not free.
fn erode(free: &Grid<bool>, r: usize, rect: CellRect) -> Grid<bool> {
    if r == 0 {
        return free.clone();
    }
    let spec = free.spec();
    let ri = r as i64;
    let disk: Vec<(i64, i64)> = (-ri..=ri)
        .flat_map(|dy| (-ri..=ri).map(move |dx| (dx, dy)))
        .filter(|(dx, dy)| dx * dx + dy * dy <= ri * ri)
        .collect();
    let mut out = free.clone();
    for iy in rect.min_iy..=rect.max_iy {
        for ix in rect.min_ix..=rect.max_ix {
            let i = iy * spec.width() + ix;
            if !free.data()[i] {
                continue;
            }
            let keep = disk.iter().all(|(dx, dy)| {
                spec.cell_from_signed(ix as i64 + dx, iy as i64 + dy)
                    .is_some_and(|c| free[c])
            });
            out.data_mut()[i] = keep;
        }
    }
    out
}

fn copy_rect(src: &Grid<bool>, dst: &mut Grid<bool>, rect: CellRect) {
    let w = src.spec().width();
    for iy in rect.min_iy..=rect.max_iy {
        let a = iy * w + rect.min_ix;
        let b = iy * w + rect.max_ix + 1;
        dst.data_mut()[a..b].copy_from_slice(&src.data()[a..b]);
    }
}

/// The cells (indices) of the 8-connected components of `mask` with a cell in `rect`,
/// their bounding box, and a mask of them.
type Region = (Vec<usize>, Option<CellRect>, Vec<bool>);

/// The [`Region`] of the components of `mask` touching `rect`; `None` as soon as its
/// bounding box reaches `max_area` cells. Filled by row spans (a cell-by-cell flood
/// of the explored floor, twice per update, was a twentieth of a step on large maps).
fn components_touching(mask: &Grid<bool>, rect: CellRect, max_area: usize) -> Option<Region> {
    let w = mask.spec().width();
    let mut seen = vec![false; mask.data().len()];
    let mut cells = Vec::new();
    let mut bbox: Option<CellRect> = None;
    for iy in rect.min_iy..=rect.max_iy {
        for ix in rect.min_ix..=rect.max_ix {
            let start = iy * w + ix;
            if seen[start] {
                continue;
            }
            fill_spans(
                mask,
                &mut seen,
                vec![start],
                Connectivity::Eight,
                |y, l, r| {
                    cells.extend(y * w + l..=y * w + r);
                    let span = CellRect {
                        min_ix: l,
                        min_iy: y,
                        max_ix: r,
                        max_iy: y,
                    };
                    let grown = bbox.map_or(span, |bb| bb.union(span));
                    bbox = Some(grown);
                    if grown.width() * grown.height() >= max_area {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                },
            )?;
        }
    }
    // In flood order: both uses set or clear each cell, so sorting (a tenth of an
    // update on a large floor) bought nothing.
    Some((cells, bbox, seen))
}

fn union_rect(a: Option<CellRect>, b: Option<CellRect>) -> Option<CellRect> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.union(b)),
        (a, b) => a.or(b),
    }
}

impl NodeKind {
    /// The degree a node of this kind has in a well-formed skeleton graph: exactly 1
    /// for an endpoint, 2 for a cycle, 0 for an isolated node, at least 3 for a
    /// junction.
    pub const fn degree_matches(self, degree: usize) -> bool {
        match self {
            Self::Endpoint => degree == 1,
            Self::Junction => degree >= 3,
            Self::Cycle => degree == 2,
            Self::Isolated => degree == 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use proptest::prelude::*;
    use ssmg_map::GridSpec;

    use super::*;

    /// The components touching `rect`, by a plain cell-by-cell 8-connected search.
    fn by_cells(mask: &Grid<bool>, rect: CellRect) -> BTreeSet<usize> {
        let s = mask.spec();
        let (w, h) = (s.width() as i64, s.height() as i64);
        let mut seen = BTreeSet::new();
        let mut stack: Vec<usize> = rect
            .cells()
            .filter_map(|c| s.index(c))
            .filter(|&i| mask.data()[i])
            .collect();
        while let Some(i) = stack.pop() {
            if !seen.insert(i) {
                continue;
            }
            let (x, y) = ((i % s.width()) as i64, (i / s.width()) as i64);
            for (dx, dy) in crate::thin::RING {
                let (nx, ny) = (x + dx, y + dy);
                if (0..w).contains(&nx) && (0..h).contains(&ny) {
                    let j = (ny * w + nx) as usize;
                    if mask.data()[j] {
                        stack.push(j);
                    }
                }
            }
        }
        seen
    }

    #[test]
    fn cells_that_touch_only_at_a_corner_are_one_component() {
        let spec = GridSpec::new(0.05, [0.0, 0.0], 6, 6).unwrap();
        let mut mask = Grid::new(spec, false);
        for c in [(0, 0), (1, 1), (2, 2), (3, 1), (5, 5)] {
            *mask.get_mut(Cell::new(c.0, c.1)).unwrap() = true;
        }
        let rect = CellRect::from_cell(Cell::new(0, 0));
        let (cells, bbox, seen) = components_touching(&mask, rect, usize::MAX).unwrap();
        let got: BTreeSet<usize> = cells.iter().copied().collect();
        assert_eq!(got, BTreeSet::from([0, 7, 9, 14]));
        assert_eq!(
            bbox,
            Some(CellRect {
                min_ix: 0,
                min_iy: 0,
                max_ix: 3,
                max_iy: 2
            })
        );
        assert_eq!(seen.iter().filter(|&&s| s).count(), 4);
        // A bounding box as large as the limit gives up.
        assert!(components_touching(&mask, rect, 12).is_none());
    }

    proptest! {
        #[test]
        fn the_span_fill_finds_the_components_a_cell_search_does(
            bits in proptest::collection::vec(any::<bool>(), 16 * 13),
            (x0, y0, dx, dy) in (0usize..16, 0usize..13, 0usize..5, 0usize..5),
        ) {
            let spec = GridSpec::new(0.05, [0.0, 0.0], 16, 13).unwrap();
            let mask = Grid::from_vec(spec, bits).unwrap();
            let rect = CellRect { min_ix: x0, min_iy: y0, max_ix: (x0 + dx).min(15), max_iy: (y0 + dy).min(12) };
            let (cells, bbox, seen) = components_touching(&mask, rect, usize::MAX).unwrap();
            let want = by_cells(&mask, rect);
            let got: BTreeSet<usize> = cells.iter().copied().collect();
            prop_assert_eq!(got.len(), cells.len(), "a cell listed twice");
            prop_assert_eq!(&got, &want);
            let marked: BTreeSet<usize> = (0..seen.len()).filter(|&i| seen[i]).collect();
            prop_assert_eq!(&marked, &want);
            let mut want_box: Option<CellRect> = None;
            for &i in &want {
                let c = spec.cell_at(i);
                match &mut want_box {
                    Some(b) => b.include(c),
                    None => want_box = Some(CellRect::from_cell(c)),
                }
            }
            prop_assert_eq!(bbox, want_box);
        }
    }
}
