//! From a thinned image to a graph: pixel classes, nodes, traced edges, pruning.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};
use std::hash::{BuildHasherDefault, Hasher};
use std::ops::Range;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::{Cell, Grid, GridSpec};

use crate::thin::{CROSSING, Padded};

/// Stable handle of a skeleton node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct NodeId(pub u32);

impl std::fmt::Display for NodeId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// The class of one skeleton pixel, by its crossing number (0-to-1 transitions around
/// its 8-neighbourhood), which, unlike the neighbour count, does not mistake a
/// diagonal staircase for a branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PixelClass {
    /// Crossing number 1: a branch ends here.
    Endpoint,
    /// Crossing number 2: on the way between two nodes.
    Connector,
    /// Crossing number 3 or more: branches meet.
    Junction,
    /// No skeleton neighbour: a free component that thinned to one pixel.
    Isolated,
}

/// What a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum NodeKind {
    /// The end of a branch: degree 1.
    Endpoint,
    /// Where three or more branches meet (touching junction pixels merged): degree 3+.
    Junction,
    /// A point chosen on a cycle without any junction (the skeleton around a pillar in
    /// an otherwise empty room): one self-loop, degree 2.
    Cycle,
    /// A one-pixel skeleton: degree 0.
    Isolated,
}

/// A node of the skeleton graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkeletonNode {
    /// Stable handle.
    pub id: NodeId,
    /// What it is.
    pub kind: NodeKind,
    /// Mean of its pixels' centres.
    pub position_in_world: Point2<f64>,
    /// Its skeleton pixels (several for a merged junction).
    pub cells: Vec<Cell>,
}

/// An edge: a chain of connector pixels between two nodes (or from a node back to
/// itself).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkeletonEdge {
    /// One end.
    pub a: NodeId,
    /// The other end (equal to `a` for a loop).
    pub b: NodeId,
    /// The connector pixels from `a` to `b` (empty when the nodes touch).
    pub cells: Vec<Cell>,
    /// `a`'s position, the connector pixels' centres, `b`'s position.
    pub polyline_in_world: Vec<Point2<f64>>,
    /// Length of the polyline, metres.
    pub length_m: f64,
}

/// A node before it has an id.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RawNode {
    pub(crate) kind: NodeKind,
    pub(crate) cells: Vec<Cell>,
    pub(crate) position: Point2<f64>,
}

/// An edge between raw node indices.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RawEdge {
    pub(crate) a: usize,
    pub(crate) b: usize,
    pub(crate) cells: Vec<Cell>,
    pub(crate) length_m: f64,
}

/// Pixel class of a foreground pixel of `p`.
pub(crate) fn class_of(p: &Padded, i: usize) -> PixelClass {
    class_of_code(p.code(i))
}

/// Pixel class of a skeleton pixel with neighbourhood `code`.
const fn class_of_code(code: u8) -> PixelClass {
    if code == 0 {
        return PixelClass::Isolated;
    }
    match CROSSING[code as usize] {
        1 => PixelClass::Endpoint,
        2 => PixelClass::Connector,
        _ => PixelClass::Junction,
    }
}

/// Nodes and edges of a thinned image by padded pixel index, with node positions and
/// edge lengths: what pruning decides on. Pixel lists live in two arenas (one
/// allocation each instead of one per node and edge).
struct PixelGraph {
    /// Kind and range into `node_px`.
    nodes: Vec<(NodeKind, Range<usize>)>,
    node_px: Vec<usize>,
    /// Node indices and range into `edge_px`.
    edges: Vec<(usize, usize, Range<usize>)>,
    edge_px: Vec<usize>,
    positions: Vec<Point2<f64>>,
    lengths_m: Vec<f64>,
}

impl PixelGraph {
    fn node_pixels(&self, n: usize) -> &[usize] {
        &self.node_px[self.nodes[n].1.clone()]
    }

    fn edge_pixels(&self, e: usize) -> &[usize] {
        &self.edge_px[self.edges[e].2.clone()]
    }

    /// The graph's nodes and edges with grid cells.
    fn into_raw(self, p: &Padded, x0: usize, y0: usize) -> (Vec<RawNode>, Vec<RawEdge>) {
        let cells = |px: &[usize]| px.iter().map(|&i| cell_of(p, i, x0, y0)).collect();
        let raw_nodes = self
            .nodes
            .iter()
            .zip(&self.positions)
            .map(|((kind, r), &position)| RawNode {
                kind: *kind,
                position,
                cells: cells(&self.node_px[r.clone()]),
            })
            .collect();
        let raw_edges = self
            .edges
            .iter()
            .zip(&self.lengths_m)
            .map(|((a, b, r), &length_m)| RawEdge {
                a: *a,
                b: *b,
                cells: cells(&self.edge_px[r.clone()]),
                length_m,
            })
            .collect();
        (raw_nodes, raw_edges)
    }
}

/// The grid cell of padded pixel `i` of the crop `p` whose pixel (x, y) is cell
/// (x + x0, y + y0).
fn cell_of(p: &Padded, i: usize, x0: usize, y0: usize) -> Cell {
    let (x, y) = p.xy(i);
    Cell::new(x + x0, y + y0)
}

/// One bit per pixel: small enough to stay in cache while a trace jumps between rows.
struct PixelBits(Vec<u64>);

impl PixelBits {
    fn new(pixels: usize) -> Self {
        Self(vec![0; pixels.div_ceil(64)])
    }

    #[inline]
    fn get(&self, i: usize) -> bool {
        self.0[i / 64] & (1 << (i % 64)) != 0
    }

    #[inline]
    fn set(&mut self, i: usize) {
        self.0[i / 64] |= 1 << (i % 64);
    }
}

/// The marks of one graph build: node pixels, and connector pixels a trace passed.
struct Marks {
    node: PixelBits,
    visited: PixelBits,
}

impl Marks {
    fn new(pixels: usize) -> Self {
        Self {
            node: PixelBits::new(pixels),
            visited: PixelBits::new(pixels),
        }
    }
}

/// Builds nodes and edges of the thinned image `p` (foreground pixels `fg`, in index
/// order), whose pixel (x, y) is grid cell (x + x0, y + y0) of `spec`.
fn build(p: &Padded, fg: &[usize], x0: usize, y0: usize, spec: &GridSpec) -> PixelGraph {
    let mut marks = Marks::new(p.px.len());
    let mut g = PixelGraph {
        nodes: Vec::new(),
        node_px: Vec::new(),
        edges: Vec::new(),
        edge_px: Vec::new(),
        positions: Vec::new(),
        lengths_m: Vec::new(),
    };
    let mut node_of = find_nodes(p, &mut marks, fg, &mut g);
    let mut touching: BTreeSet<(usize, usize)> = BTreeSet::new();
    let mut n = 0;
    // Connector loops without any node are found by one sweep over `fg`, resumed where
    // it stopped.
    let mut cursor = 0;
    loop {
        if n == g.nodes.len() {
            while cursor < fg.len() && (marks.node.get(fg[cursor]) || marks.visited.get(fg[cursor]))
            {
                cursor += 1;
            }
            let Some(&s) = fg.get(cursor) else {
                break;
            };
            marks.node.set(s);
            node_of.insert(s, g.nodes.len());
            g.push_node(NodeKind::Cycle, &[s]);
        }
        for t in g.nodes[n].1.clone() {
            let i = g.node_px[t];
            let code = p.code(i);
            for k in ORDER {
                if code & (1 << k) == 0 {
                    continue;
                }
                let j = p.neighbour(i, k);
                if marks.node.get(j) {
                    let m = node_of.get(&j).copied().unwrap_or(n);
                    if m != n {
                        touching.insert((n.min(m), n.max(m)));
                    }
                    continue;
                }
                if marks.visited.get(j) {
                    continue;
                }
                let start = g.edge_px.len();
                let end = trace(p, &mut marks, &node_of, j, (k + 4) % 8, &mut g.edge_px);
                let m = end.unwrap_or_else(|| {
                    // A chain that stops without reaching a node (not produced by the
                    // thinning, but cheap to survive): its last pixel becomes an end.
                    let last = if g.edge_px.len() > start {
                        g.edge_px.pop().unwrap_or(j)
                    } else {
                        j
                    };
                    marks.node.set(last);
                    node_of.insert(last, g.nodes.len());
                    g.push_node(NodeKind::Endpoint, &[last]);
                    g.nodes.len() - 1
                });
                g.edges.push((n, m, start..g.edge_px.len()));
            }
        }
        n += 1;
    }
    let at = g.edge_px.len();
    for (a, b) in touching {
        g.edges.push((a, b, at..at));
    }
    let res = spec.resolution_m();
    g.positions = (0..g.nodes.len())
        .map(|n| {
            let pixels = g.node_pixels(n);
            let (sx, sy) = pixels.iter().fold((0.0, 0.0), |(a, b), &i| {
                let q = spec.cell_center(cell_of(p, i, x0, y0));
                (a + q.x, b + q.y)
            });
            let k = pixels.len().max(1) as f64;
            Point2::new(sx / k, sy / k)
        })
        .collect();
    g.lengths_m = (0..g.edges.len())
        .map(|e| {
            let (a, b, _) = g.edges[e];
            let path = g.edge_pixels(e);
            let cells = path.iter().map(|&i| cell_of(p, i, x0, y0));
            polyline_length(g.positions[a], cells, g.positions[b], spec)
                .max(if path.is_empty() && a == b { res } else { 0.0 })
        })
        .collect();
    g
}

impl PixelGraph {
    fn push_node(&mut self, kind: NodeKind, pixels: &[usize]) {
        let start = self.node_px.len();
        self.node_px.extend_from_slice(pixels);
        self.nodes.push((kind, start..self.node_px.len()));
    }
}

/// Node index by pixel index. The keys are small distinct integers that no one else
/// chooses, so a multiplicative hash suffices.
type NodeOf = HashMap<usize, usize, BuildHasherDefault<PixelHasher>>;

/// Fibonacci hashing of one integer key.
#[derive(Default)]
struct PixelHasher(u64);

impl Hasher for PixelHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(b)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }

    fn write_usize(&mut self, i: usize) {
        self.0 = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

/// Endpoint, isolated and junction pixels become nodes of `g` (touching junction
/// pixels one node); node pixels get the node mark, and the map returned gives their
/// node's index.
fn find_nodes(p: &Padded, marks: &mut Marks, fg: &[usize], g: &mut PixelGraph) -> NodeOf {
    let mut node_of = NodeOf::default();
    let mut queue = VecDeque::new();
    for &i in fg {
        if marks.node.get(i) {
            continue;
        }
        let kind = match class_of(p, i) {
            PixelClass::Endpoint => NodeKind::Endpoint,
            PixelClass::Isolated => NodeKind::Isolated,
            PixelClass::Junction => NodeKind::Junction,
            PixelClass::Connector => continue,
        };
        let id = g.nodes.len();
        let start = g.node_px.len();
        g.node_px.push(i);
        marks.node.set(i);
        node_of.insert(i, id);
        if kind == NodeKind::Junction {
            // Touching junction pixels are one junction.
            queue.push_back(i);
            while let Some(j) = queue.pop_front() {
                let code = p.code(j);
                for k in 0..8 {
                    let n = p.neighbour(j, k);
                    if code & (1 << k) != 0
                        && !marks.node.get(n)
                        && class_of(p, n) == PixelClass::Junction
                    {
                        marks.node.set(n);
                        node_of.insert(n, id);
                        g.node_px.push(n);
                        queue.push_back(n);
                    }
                }
            }
            g.node_px[start..].sort_unstable();
        }
        g.nodes.push((kind, start..g.node_px.len()));
    }
    node_of
}

/// Ring positions with the edge neighbours first, so a trace does not cut corners.
const ORDER: [usize; 8] = [0, 2, 4, 6, 1, 3, 5, 7];

/// Follows connectors from `j` (entered from ring position `from`, seen from `j`) to
/// the node the chain ends at, marking them visited and appending them to `path`.
/// Returns that node (`None` if the chain stops short).
fn trace(
    p: &Padded,
    marks: &mut Marks,
    node_of: &NodeOf,
    j: usize,
    from: usize,
    path: &mut Vec<usize>,
) -> Option<usize> {
    path.push(j);
    marks.visited.set(j);
    let (mut cur, mut from) = (j, from);
    loop {
        // A connector has two runs of neighbours around it; leave through the one that
        // does not hold the pixel we came from. (Taking any unvisited neighbour cuts
        // through the triangles that thinning leaves where three branches meet.)
        let ahead = AHEAD[usize::from(p.code(cur))][from];
        let mut step = None;
        for k in ORDER {
            if ahead & (1 << k) == 0 {
                continue;
            }
            let q = p.neighbour(cur, k);
            if marks.node.get(q) {
                return node_of.get(&q).copied();
            }
            if step.is_none() && !marks.visited.get(q) {
                step = Some((q, k));
            }
        }
        let (q, k) = step?;
        marks.visited.set(q);
        path.push(q);
        cur = q;
        from = (k + 4) % 8;
    }
}

/// Length of [`polyline`] without building it.
fn polyline_length(
    a: Point2<f64>,
    mut cells: impl Iterator<Item = Cell>,
    b: Point2<f64>,
    spec: &GridSpec,
) -> f64 {
    let Some(first) = cells.next() else {
        return (a - b).norm();
    };
    let res = spec.resolution_m();
    let (mut steps, mut last) = (0.0, first);
    for c in cells {
        steps += if c.ix != last.ix && c.iy != last.iy {
            std::f64::consts::SQRT_2
        } else {
            1.0
        };
        last = c;
    }
    (a - spec.cell_center(first)).norm() + steps * res + (spec.cell_center(last) - b).norm()
}

/// For a neighbourhood code and the ring position we arrived from, the neighbours
/// that are not in the run holding that position: where a trace goes on.
const AHEAD: [[u8; 8]; 256] = {
    let mut t = [[0u8; 8]; 256];
    let mut c = 0;
    while c < 256 {
        let mut k = 0;
        while k < 8 {
            t[c][k] = (c as u8) & !run_mask(c as u8, k);
            k += 1;
        }
        c += 1;
    }
    t
};

/// The ring positions of the run of consecutive foreground neighbours in `code` that
/// holds position `k`.
const fn run_mask(code: u8, k: usize) -> u8 {
    if code & (1 << k) == 0 {
        return 0;
    }
    if code == 0xff {
        return 0xff;
    }
    let mut mask = 1u8 << k;
    let mut i = (k + 1) % 8;
    while code & (1 << i) != 0 && i != k {
        mask |= 1 << i;
        i = (i + 1) % 8;
    }
    let mut i = (k + 7) % 8;
    while code & (1 << i) != 0 && i != k {
        mask |= 1 << i;
        i = (i + 7) % 8;
    }
    mask
}

/// Node position, connector centres, node position.
pub(crate) fn polyline(
    a: &RawNode,
    cells: &[Cell],
    b: &RawNode,
    spec: &GridSpec,
) -> Vec<Point2<f64>> {
    let mut out = Vec::with_capacity(cells.len() + 2);
    out.push(a.position);
    out.extend(cells.iter().map(|c| spec.cell_center(*c)));
    out.push(b.position);
    out
}

/// Removes spurs (an endpoint's edge to a junction) shorter than `min_spur_length_m`,
/// re-thinning after each round, until none is left. A junction keeps at least two of
/// its edges, so a small free blob becomes a segment instead of vanishing.
pub(crate) fn prune(
    p: &mut Padded,
    fg: &mut Vec<usize>,
    x0: usize,
    y0: usize,
    spec: &GridSpec,
    min_spur_length_m: f64,
) -> (Vec<RawNode>, Vec<RawEdge>) {
    loop {
        let g = build(p, fg, x0, y0, spec);
        if min_spur_length_m <= 0.0 {
            return g.into_raw(p, x0, y0);
        }
        let mut degree = vec![0usize; g.nodes.len()];
        for &(a, b, _) in &g.edges {
            degree[a] += 1;
            degree[b] += 1;
        }
        // Per junction: its spurs as (length, edge, endpoint node).
        let mut spurs: BTreeMap<usize, Vec<(f64, usize, usize)>> = BTreeMap::new();
        for (k, (&(a, b, _), &length_m)) in g.edges.iter().zip(&g.lengths_m).enumerate() {
            let (junction, end) = match (g.nodes[a].0, g.nodes[b].0) {
                (NodeKind::Endpoint, NodeKind::Junction) => (b, a),
                (NodeKind::Junction, NodeKind::Endpoint) => (a, b),
                _ => continue,
            };
            if length_m < min_spur_length_m {
                spurs.entry(junction).or_default().push((length_m, k, end));
            }
        }
        let mut seeds = Vec::new();
        for (j, mut list) in spurs {
            list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let allowed = degree[j].saturating_sub(2);
            for &(_, k, end) in list.iter().take(allowed) {
                seeds.extend_from_slice(g.edge_pixels(k));
                seeds.extend_from_slice(g.node_pixels(end));
            }
        }
        if seeds.is_empty() {
            return g.into_raw(p, x0, y0);
        }
        for &i in &seeds {
            p.clear(i);
        }
        p.thin_around(&seeds);
        fg.retain(|&i| p.px[i] == 1);
    }
}

/// The skeleton of a map: its pixels, nodes and edges.
///
/// Nodes are kept in a map by [`NodeId`]; edges refer to nodes by id. Built by
/// [`crate::Skeletonizer`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkeletonGraph {
    // As run lengths: as booleans the pixels were most of a saved memory.
    #[serde(with = "ssmg_map::runs")]
    pub(crate) skeleton: Grid<bool>,
    pub(crate) nodes: BTreeMap<NodeId, SkeletonNode>,
    pub(crate) edges: Vec<SkeletonEdge>,
}

impl SkeletonGraph {
    /// The grid geometry.
    pub fn spec(&self) -> &GridSpec {
        self.skeleton.spec()
    }

    /// Skeleton pixels.
    pub const fn skeleton(&self) -> &Grid<bool> {
        &self.skeleton
    }

    /// Number of skeleton pixels.
    pub fn pixel_count(&self) -> usize {
        self.skeleton.data().iter().filter(|&&b| b).count()
    }

    /// Nodes in id order.
    pub fn nodes(&self) -> impl Iterator<Item = &SkeletonNode> {
        self.nodes.values()
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// A node by id.
    pub fn node(&self, id: NodeId) -> Option<&SkeletonNode> {
        self.nodes.get(&id)
    }

    /// Nodes of one kind.
    pub fn nodes_of_kind(&self, kind: NodeKind) -> impl Iterator<Item = &SkeletonNode> {
        self.nodes.values().filter(move |n| n.kind == kind)
    }

    /// All edges.
    pub fn edges(&self) -> &[SkeletonEdge] {
        &self.edges
    }

    /// Edges touching a node (a loop once).
    pub fn edges_of(&self, id: NodeId) -> impl Iterator<Item = &SkeletonEdge> {
        self.edges.iter().filter(move |e| e.a == id || e.b == id)
    }

    /// Edge ends at a node (a loop counts twice).
    pub fn degree(&self, id: NodeId) -> usize {
        self.edges
            .iter()
            .map(|e| usize::from(e.a == id) + usize::from(e.b == id))
            .sum()
    }

    /// The nodes one edge away, each once, in id order.
    pub fn neighbours(&self, id: NodeId) -> Vec<NodeId> {
        let set: BTreeSet<NodeId> = self
            .edges_of(id)
            .map(|e| if e.a == id { e.b } else { e.a })
            .filter(|&n| n != id)
            .collect();
        set.into_iter().collect()
    }

    /// The node nearest a world point (straight-line distance), if any.
    pub fn nearest_node(&self, point_in_world: Point2<f64>) -> Option<&SkeletonNode> {
        self.nodes.values().min_by(|a, b| {
            let da = (a.position_in_world - point_in_world).norm_squared();
            let db = (b.position_in_world - point_in_world).norm_squared();
            da.total_cmp(&db).then(a.id.cmp(&b.id))
        })
    }

    /// The class of a skeleton pixel, `None` for a cell that is not on the skeleton.
    pub fn pixel_class(&self, cell: Cell) -> Option<PixelClass> {
        if !*self.skeleton.get(cell)? {
            return None;
        }
        let spec = self.spec();
        let mut code = 0u8;
        for (k, (dx, dy)) in crate::thin::RING.iter().enumerate() {
            let (x, y) = (cell.ix as i64 + dx, cell.iy as i64 + dy);
            if spec
                .cell_from_signed(x, y)
                .and_then(|c| self.skeleton.get(c))
                == Some(&true)
            {
                code |= 1 << k;
            }
        }
        Some(class_of_code(code))
    }
}
