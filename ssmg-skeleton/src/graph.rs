//! From a thinned image to a graph: pixel classes, nodes, traced edges, pruning.

use std::collections::{BTreeMap, BTreeSet, HashMap, VecDeque};

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::{Cell, Grid, GridSpec};

use crate::thin::{CROSSING, NODE, Padded, VISITED};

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

/// Builds nodes and edges of the thinned image `p` (foreground pixels `fg`, in index
/// order), whose pixel (x, y) is grid cell (x + x0, y + y0) of `spec`.
pub(crate) fn build(
    p: &mut Padded,
    fg: &[usize],
    x0: usize,
    y0: usize,
    spec: &GridSpec,
) -> (Vec<RawNode>, Vec<RawEdge>) {
    let (raw_nodes, raw_edges) = build_marked(p, fg, x0, y0, spec);
    p.unmark(fg, NODE | VISITED);
    (raw_nodes, raw_edges)
}

fn build_marked(
    p: &mut Padded,
    fg: &[usize],
    x0: usize,
    y0: usize,
    spec: &GridSpec,
) -> (Vec<RawNode>, Vec<RawEdge>) {
    let cell = |p: &Padded, i: usize| {
        let (x, y) = p.xy(i);
        Cell::new(x + x0, y + y0)
    };
    let (mut node_of, mut nodes) = find_nodes(p, fg);
    let mut edges: Vec<(usize, usize, Vec<usize>)> = Vec::new();
    let mut touching: BTreeSet<(usize, usize)> = BTreeSet::new();
    let mut n = 0;
    // Connector loops without any node are found by one sweep over `fg`, resumed where
    // it stopped.
    let mut cursor = 0;
    loop {
        if n == nodes.len() {
            while cursor < fg.len() && (p.marked(fg[cursor], NODE) || p.marked(fg[cursor], VISITED))
            {
                cursor += 1;
            }
            let Some(&s) = fg.get(cursor) else {
                break;
            };
            p.mark(s, NODE);
            node_of.insert(s, nodes.len());
            nodes.push((NodeKind::Cycle, vec![s]));
        }
        for t in 0..nodes[n].1.len() {
            let i = nodes[n].1[t];
            for k in ORDER {
                let j = p.neighbour(i, k);
                if p.px[j] == 0 {
                    continue;
                }
                if p.marked(j, NODE) {
                    let m = node_of.get(&j).copied().unwrap_or(n);
                    if m != n {
                        touching.insert((n.min(m), n.max(m)));
                    }
                    continue;
                }
                if p.marked(j, VISITED) {
                    continue;
                }
                let (end, mut path) = trace(p, &node_of, j, (k + 4) % 8);
                let m = end.unwrap_or_else(|| {
                    // A chain that stops without reaching a node (not produced by the
                    // thinning, but cheap to survive): its last pixel becomes an end.
                    let last = path.pop().unwrap_or(j);
                    p.mark(last, NODE);
                    node_of.insert(last, nodes.len());
                    nodes.push((NodeKind::Endpoint, vec![last]));
                    nodes.len() - 1
                });
                edges.push((n, m, path));
            }
        }
        n += 1;
    }
    for (a, b) in touching {
        edges.push((a, b, Vec::new()));
    }
    let res = spec.resolution_m();
    let raw_nodes: Vec<RawNode> = nodes
        .iter()
        .map(|(kind, pixels)| {
            let cells: Vec<Cell> = pixels.iter().map(|&i| cell(p, i)).collect();
            let (sx, sy) = cells.iter().fold((0.0, 0.0), |(a, b), c| {
                let q = spec.cell_center(*c);
                (a + q.x, b + q.y)
            });
            let k = cells.len().max(1) as f64;
            RawNode {
                kind: *kind,
                position: Point2::new(sx / k, sy / k),
                cells,
            }
        })
        .collect();
    let raw_edges = edges
        .into_iter()
        .map(|(a, b, path)| {
            let cells: Vec<Cell> = path.iter().map(|&i| cell(p, i)).collect();
            let length_m = polyline_length(&raw_nodes[a], &cells, &raw_nodes[b], spec)
                .max(if cells.is_empty() && a == b { res } else { 0.0 });
            RawEdge {
                a,
                b,
                cells,
                length_m,
            }
        })
        .collect();
    (raw_nodes, raw_edges)
}

/// Endpoint, isolated and junction pixels become nodes (touching junction pixels one
/// node); node pixels get the NODE mark, and the map gives their node's index.
#[allow(clippy::type_complexity)] // a private helper's two outputs, named at the call
fn find_nodes(
    p: &mut Padded,
    fg: &[usize],
) -> (HashMap<usize, usize>, Vec<(NodeKind, Vec<usize>)>) {
    let mut node_of: HashMap<usize, usize> = HashMap::new();
    let mut nodes: Vec<(NodeKind, Vec<usize>)> = Vec::new();
    for &i in fg {
        if p.marked(i, NODE) {
            continue;
        }
        let kind = match class_of(p, i) {
            PixelClass::Endpoint => NodeKind::Endpoint,
            PixelClass::Isolated => NodeKind::Isolated,
            PixelClass::Junction => NodeKind::Junction,
            PixelClass::Connector => continue,
        };
        let id = nodes.len();
        let mut pixels = vec![i];
        p.mark(i, NODE);
        node_of.insert(i, id);
        if kind == NodeKind::Junction {
            // Touching junction pixels are one junction.
            let mut queue = VecDeque::from([i]);
            while let Some(j) = queue.pop_front() {
                for k in 0..8 {
                    let n = p.neighbour(j, k);
                    if p.px[n] == 1 && !p.marked(n, NODE) && class_of(p, n) == PixelClass::Junction
                    {
                        p.mark(n, NODE);
                        node_of.insert(n, id);
                        pixels.push(n);
                        queue.push_back(n);
                    }
                }
            }
            pixels.sort_unstable();
        }
        nodes.push((kind, pixels));
    }
    (node_of, nodes)
}

/// Ring positions with the edge neighbours first, so a trace does not cut corners.
const ORDER: [usize; 8] = [0, 2, 4, 6, 1, 3, 5, 7];

/// Follows connectors from `j` (entered from ring position `from`, seen from `j`) to
/// the node the chain ends at, marking them visited. Returns that node (`None` if the
/// chain stops short) and the chain's pixels.
fn trace(
    p: &mut Padded,
    node_of: &HashMap<usize, usize>,
    j: usize,
    from: usize,
) -> (Option<usize>, Vec<usize>) {
    let mut path = vec![j];
    p.mark(j, VISITED);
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
            if p.marked(q, NODE) {
                return (node_of.get(&q).copied(), path);
            }
            if step.is_none() && !p.marked(q, VISITED) {
                step = Some((q, k));
            }
        }
        let Some((q, k)) = step else {
            return (None, path);
        };
        p.mark(q, VISITED);
        path.push(q);
        cur = q;
        from = (k + 4) % 8;
    }
}

/// Length of [`polyline`] without building it.
fn polyline_length(a: &RawNode, cells: &[Cell], b: &RawNode, spec: &GridSpec) -> f64 {
    let (Some(first), Some(last)) = (cells.first(), cells.last()) else {
        return (a.position - b.position).norm();
    };
    let res = spec.resolution_m();
    let steps: f64 = cells
        .windows(2)
        .map(|w| {
            if w[0].ix != w[1].ix && w[0].iy != w[1].iy {
                std::f64::consts::SQRT_2
            } else {
                1.0
            }
        })
        .sum();
    (a.position - spec.cell_center(*first)).norm()
        + steps * res
        + (spec.cell_center(*last) - b.position).norm()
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
    x0: usize,
    y0: usize,
    spec: &GridSpec,
    min_spur_length_m: f64,
) -> (Vec<RawNode>, Vec<RawEdge>) {
    let mut fg = p.foreground();
    loop {
        let (nodes, edges) = build(p, &fg, x0, y0, spec);
        if min_spur_length_m <= 0.0 {
            return (nodes, edges);
        }
        let mut degree = vec![0usize; nodes.len()];
        for e in &edges {
            degree[e.a] += 1;
            degree[e.b] += 1;
        }
        // Per junction: its spurs as (length, edge, endpoint node).
        let mut spurs: BTreeMap<usize, Vec<(f64, usize, usize)>> = BTreeMap::new();
        for (k, e) in edges.iter().enumerate() {
            let (ka, kb) = (nodes[e.a].kind, nodes[e.b].kind);
            let (junction, end) = match (ka, kb) {
                (NodeKind::Endpoint, NodeKind::Junction) => (e.b, e.a),
                (NodeKind::Junction, NodeKind::Endpoint) => (e.a, e.b),
                _ => continue,
            };
            if e.length_m < min_spur_length_m {
                spurs
                    .entry(junction)
                    .or_default()
                    .push((e.length_m, k, end));
            }
        }
        let mut erase = Vec::new();
        for (j, mut list) in spurs {
            list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let allowed = degree[j].saturating_sub(2);
            for &(_, k, end) in list.iter().take(allowed) {
                erase.extend(edges[k].cells.iter().copied());
                erase.extend(nodes[end].cells.iter().copied());
            }
        }
        if erase.is_empty() {
            return (nodes, edges);
        }
        let mut seeds = Vec::with_capacity(erase.len());
        for c in erase {
            let i = p.at(c.ix - x0, c.iy - y0);
            p.clear(i);
            seeds.push(i);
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
