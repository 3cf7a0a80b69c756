//! The memory graph itself: attachment of objects to skeleton nodes, radii, endpoint
//! links and digests.

use std::collections::{BTreeMap, HashMap};

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::{Grid, ObjectId, ObjectInstance, ObjectMap};
use ssmg_skeleton::{NodeId, NodeKind, SkeletonGraph};

use crate::GraphError;
use crate::digest::Fnv;
use crate::geodesic::{Flow, Search};

/// How "nearest" and "within the radius" are measured.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[non_exhaustive]
pub enum DistanceMetric {
    /// Shortest path through the free mask (8-connected, no corner cutting). An object
    /// behind a wall does not attach to the room on the other side. The default.
    #[default]
    Geodesic,
    /// Straight-line distance on the ground plane: cheaper, wrong across walls.
    Euclidean,
}

/// Parameters of [`Ssmg`].
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SsmgConfig {
    /// The distance used for attachment and radii.
    pub metric: DistanceMetric,
    /// A view pose whose cell is not free (the free mask was eroded there, or the map
    /// changed) is moved to the nearest free cell within this distance.
    pub snap_radius_m: f64,
    /// Geodesic searches stop here: an object with no node within this path length is
    /// attached to the straight-line nearest node instead ([`AttachMethod::Fallback`]).
    pub max_search_m: f64,
}

impl Default for SsmgConfig {
    fn default() -> Self {
        Self {
            metric: DistanceMetric::Geodesic,
            snap_radius_m: 0.5,
            max_search_m: 30.0,
        }
    }
}

impl SsmgConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), GraphError> {
        let rules = [
            (
                "snap_radius_m",
                self.snap_radius_m.is_finite() && self.snap_radius_m >= 0.0,
                "finite and at least 0",
            ),
            (
                "max_search_m",
                self.max_search_m.is_finite() && self.max_search_m > 0.0,
                "finite and above 0",
            ),
        ];
        match rules.into_iter().find(|r| !r.1) {
            Some((field, _, rule)) => Err(GraphError::InvalidConfig(format!(
                "SsmgConfig::{field} must be {rule}"
            ))),
            None => Ok(()),
        }
    }
}

/// What a node is to the method: an endpoint (a dead end, usually a room) or a
/// junction (where corridors meet). Skeleton loops without a junction count as
/// junctions (a place to spin and look around), isolated components as endpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum NodeRole {
    /// One branch.
    Endpoint,
    /// Three or more branches, or a loop.
    Junction,
}

impl NodeRole {
    /// The role of a skeleton node kind.
    pub const fn of(kind: NodeKind) -> Self {
        match kind {
            NodeKind::Junction | NodeKind::Cycle => Self::Junction,
            NodeKind::Endpoint | NodeKind::Isolated => Self::Endpoint,
        }
    }
}

/// One node of the memory graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemoryNode {
    /// The skeleton node's stable id.
    pub id: NodeId,
    /// The skeleton node's kind.
    pub kind: NodeKind,
    /// Where it is (metres, world frame).
    pub position_in_world: Point2<f64>,
    /// Distance to its farthest attached object (0 when it has none), in the metric of
    /// [`SsmgConfig::metric`].
    pub radius_m: f64,
    /// Every object the node holds (attached to it, or within its radius), by id.
    pub objects: Vec<ObjectId>,
    /// Content digest of the node: its kind and its objects with their categories,
    /// views, captions and scores. Equal digests mean a model would see the same node.
    pub digest: u64,
}

impl MemoryNode {
    /// Endpoint or junction.
    pub const fn role(&self) -> NodeRole {
        NodeRole::of(self.kind)
    }
}

/// How an object found its nearest node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AttachMethod {
    /// By [`DistanceMetric::Geodesic`].
    Geodesic,
    /// By [`DistanceMetric::Euclidean`].
    Euclidean,
    /// Geodesic was asked for, but the view pose was not in free space or no node was
    /// within [`SsmgConfig::max_search_m`]: straight-line nearest. Such an object
    /// belongs to that node only.
    Fallback,
}

/// Where an object hangs in the graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attachment {
    /// Every node holding the object: the nearest first, then the others by distance.
    pub nodes: Vec<NodeId>,
    /// Distances to `nodes`, in the same order (metres).
    pub distances_m: Vec<f64>,
    /// The best view's camera position on the ground plane, the point distances are
    /// measured from.
    pub anchor_in_world: Point2<f64>,
    /// How the nearest node was found.
    pub method: AttachMethod,
}

impl Attachment {
    /// The nearest node.
    pub fn nearest(&self) -> Option<NodeId> {
        self.nodes.first().copied()
    }
}

/// Which nodes came, went or changed content between two builds.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GraphChanges {
    /// Nodes new in this build.
    pub added: Vec<NodeId>,
    /// Nodes gone.
    pub removed: Vec<NodeId>,
    /// Nodes present in both whose digest differs.
    pub changed: Vec<NodeId>,
}

impl GraphChanges {
    /// Whether nothing changed.
    pub fn is_empty(&self) -> bool {
        self.added.is_empty() && self.removed.is_empty() && self.changed.is_empty()
    }
}

/// The Semantic Skeleton Memory Graph: skeleton nodes holding the objects of the
/// object map, with endpoint-to-junction links.
///
/// Built from a [`SkeletonGraph`], an [`ObjectMap`] and the free mask the skeleton was
/// computed on; rebuilt with [`Ssmg::rebuild`] as the maps change (node ids follow the
/// skeleton's stable ids). Holds ids only: object details stay in the object map.
///
/// ```
/// use ssmg_graph::{Ssmg, SsmgConfig};
/// use ssmg_map::{Cell, Grid, GridSpec, ObjectMap, ObjectMapConfig, ObjectView};
/// use ssmg_skeleton::{SkeletonConfig, Skeletonizer};
///
/// // A 4 m x 1 m corridor with a chair seen from its east end.
/// let spec = GridSpec::new(0.05, [0.0, 0.0], 80, 20)?;
/// let mut free = Grid::new(spec, false);
/// for iy in 2..18 { for ix in 2..78 { *free.get_mut(Cell::new(ix, iy)).unwrap() = true; } }
/// let mut sk = Skeletonizer::new(SkeletonConfig::default())?;
/// let skeleton = sk.extract(&free).clone();
/// let mut objects = ObjectMap::new(ObjectMapConfig::default())?;
/// let pose = nalgebra::Isometry3::translation(3.5, 0.5, 1.3);
/// let view = ObjectView { world_from_camera: pose, caption: "a chair".into(), score: 0.9, image_png: None };
/// let cube: Vec<glam::Vec3> = (0..125).map(|i| glam::Vec3::new(3.6 + (i % 5) as f32 * 0.05, 0.4 + ((i / 5) % 5) as f32 * 0.05, (i / 25) as f32 * 0.05)).collect();
/// objects.fuse_points("chair", &cube, view)?;
/// let graph = Ssmg::build(SsmgConfig::default(), &skeleton, &objects, &free)?;
/// let chair = objects.iter().next().unwrap().id();
/// let node = graph.attachment(chair).unwrap().nearest().unwrap();
/// assert!(graph.node(node).unwrap().position_in_world.x > 2.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ssmg {
    config: SsmgConfig,
    nodes: BTreeMap<NodeId, MemoryNode>,
    attachments: BTreeMap<ObjectId, Attachment>,
    links: BTreeMap<NodeId, Vec<NodeId>>,
}

impl Ssmg {
    /// An empty graph.
    pub fn new(config: SsmgConfig) -> Result<Self, GraphError> {
        config.validate()?;
        Ok(Self {
            config,
            nodes: BTreeMap::new(),
            attachments: BTreeMap::new(),
            links: BTreeMap::new(),
        })
    }

    /// A graph built from a skeleton, the objects and the free mask the skeleton was
    /// computed on (true = free; used for geodesic distances).
    pub fn build(
        config: SsmgConfig,
        skeleton: &SkeletonGraph,
        objects: &ObjectMap,
        free: &Grid<bool>,
    ) -> Result<Self, GraphError> {
        let mut g = Self::new(config)?;
        g.rebuild(skeleton, objects, free);
        Ok(g)
    }

    /// The parameters.
    pub const fn config(&self) -> &SsmgConfig {
        &self.config
    }

    /// Recomputes attachment, radii, links and digests from the current maps, and
    /// reports which nodes changed. A free mask of another geometry than the skeleton's
    /// (the map grew in between) makes every search fall back to straight-line.
    pub fn rebuild(
        &mut self,
        skeleton: &SkeletonGraph,
        objects: &ObjectMap,
        free: &Grid<bool>,
    ) -> GraphChanges {
        let old: BTreeMap<NodeId, u64> = self.digests();
        let mut nodes: BTreeMap<NodeId, MemoryNode> = skeleton
            .nodes()
            .map(|n| {
                (
                    n.id,
                    MemoryNode {
                        id: n.id,
                        kind: n.kind,
                        position_in_world: n.position_in_world,
                        radius_m: 0.0,
                        objects: Vec::new(),
                        digest: 0,
                    },
                )
            })
            .collect();
        let geodesic =
            self.config.metric == DistanceMetric::Geodesic && free.spec() == skeleton.spec();
        let attachments = if nodes.is_empty() {
            BTreeMap::new()
        } else if geodesic {
            attach_geodesic(&self.config, skeleton, objects, free, &nodes)
        } else {
            let method = if self.config.metric == DistanceMetric::Euclidean {
                AttachMethod::Euclidean
            } else {
                AttachMethod::Fallback
            };
            attach_euclidean(objects, &nodes, method)
        };
        for (&oid, a) in &attachments {
            for &n in &a.nodes {
                if let Some(node) = nodes.get_mut(&n) {
                    node.objects.push(oid);
                }
            }
            if let (Some(&n), Some(&d)) = (a.nodes.first(), a.distances_m.first())
                && let Some(node) = nodes.get_mut(&n)
            {
                node.radius_m = node.radius_m.max(d);
            }
        }
        for node in nodes.values_mut() {
            node.objects.sort_unstable();
            node.objects.dedup();
            node.digest = node_digest(node, objects);
        }
        self.links = nodes
            .values()
            .filter(|n| n.kind == NodeKind::Endpoint)
            .map(|n| {
                let js: Vec<NodeId> = skeleton
                    .neighbours(n.id)
                    .into_iter()
                    .filter(|j| {
                        skeleton
                            .node(*j)
                            .is_some_and(|j| j.kind == NodeKind::Junction)
                    })
                    .collect();
                (n.id, js)
            })
            .collect();
        self.nodes = nodes;
        self.attachments = attachments;
        let new = self.digests();
        GraphChanges {
            added: new
                .keys()
                .filter(|k| !old.contains_key(k))
                .copied()
                .collect(),
            removed: old
                .keys()
                .filter(|k| !new.contains_key(k))
                .copied()
                .collect(),
            changed: new
                .iter()
                .filter(|(k, d)| old.get(k).is_some_and(|o| o != *d))
                .map(|(k, _)| *k)
                .collect(),
        }
    }

    /// Nodes in id order.
    pub fn nodes(&self) -> impl Iterator<Item = &MemoryNode> {
        self.nodes.values()
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// A node by id.
    pub fn node(&self, id: NodeId) -> Option<&MemoryNode> {
        self.nodes.get(&id)
    }

    /// Nodes of one role, in id order.
    pub fn nodes_of_role(&self, role: NodeRole) -> impl Iterator<Item = &MemoryNode> {
        self.nodes.values().filter(move |n| n.role() == role)
    }

    /// Where an object hangs, `None` for an unknown object or a graph without nodes.
    pub fn attachment(&self, object: ObjectId) -> Option<&Attachment> {
        self.attachments.get(&object)
    }

    /// Every attachment, by object id.
    pub fn attachments(&self) -> impl Iterator<Item = (ObjectId, &Attachment)> {
        self.attachments.iter().map(|(k, v)| (*k, v))
    }

    /// The nodes holding an object, nearest first (empty for an unknown object).
    pub fn nodes_containing(&self, object: ObjectId) -> &[NodeId] {
        self.attachments
            .get(&object)
            .map_or(&[][..], |a| a.nodes.as_slice())
    }

    /// The objects a node holds, by id (empty for an unknown node).
    pub fn objects_of(&self, node: NodeId) -> &[ObjectId] {
        self.nodes
            .get(&node)
            .map_or(&[][..], |n| n.objects.as_slice())
    }

    /// For an endpoint, the junctions one skeleton edge away (empty otherwise).
    pub fn linked_junctions(&self, endpoint: NodeId) -> &[NodeId] {
        self.links.get(&endpoint).map_or(&[][..], Vec::as_slice)
    }

    /// For a junction, the endpoints linked to it, in id order.
    pub fn linked_endpoints(&self, junction: NodeId) -> Vec<NodeId> {
        self.links
            .iter()
            .filter(|(_, js)| js.contains(&junction))
            .map(|(e, _)| *e)
            .collect()
    }

    /// The node nearest a point in a straight line (ties by id). For the geodesic
    /// nearest node use [`crate::Memory::nearest_node`].
    pub fn nearest_node_euclidean(&self, point_in_world: Point2<f64>) -> Option<&MemoryNode> {
        self.nodes.values().min_by(|a, b| {
            let da = (a.position_in_world - point_in_world).norm();
            let db = (b.position_in_world - point_in_world).norm();
            da.total_cmp(&db).then(a.id.cmp(&b.id))
        })
    }

    /// Every node's digest.
    pub fn digests(&self) -> BTreeMap<NodeId, u64> {
        self.nodes.iter().map(|(k, n)| (*k, n.digest)).collect()
    }

    /// The nodes whose content differs from `seen` (a caller's record of digests at
    /// the time it last asked a model): changed or new nodes, in id order.
    pub fn changed_since(&self, seen: &BTreeMap<NodeId, u64>) -> Vec<NodeId> {
        self.nodes
            .iter()
            .filter(|(k, n)| seen.get(k) != Some(&n.digest))
            .map(|(k, _)| *k)
            .collect()
    }

    /// Checks that the graph refers only to the given skeleton's nodes and the object
    /// map's objects (used when loading a saved memory).
    pub(crate) fn check_against(
        &self,
        skeleton: Option<&SkeletonGraph>,
        objects: &ObjectMap,
    ) -> Result<(), String> {
        self.config.validate().map_err(|e| e.to_string())?;
        for n in self.nodes.values() {
            if skeleton.and_then(|s| s.node(n.id)).is_none() {
                return Err(format!("node {} is not in the skeleton", n.id));
            }
            if let Some(o) = n.objects.iter().find(|o| objects.get(**o).is_none()) {
                return Err(format!("node {} holds unknown object {o}", n.id));
            }
            if n.digest != node_digest(n, objects) {
                return Err(format!("node {} digest does not match its content", n.id));
            }
        }
        for (o, a) in &self.attachments {
            if objects.get(*o).is_none() {
                return Err(format!("attachment of unknown object {o}"));
            }
            if a.nodes.len() != a.distances_m.len()
                || a.nodes.iter().any(|n| !self.nodes.contains_key(n))
            {
                return Err(format!("attachment of object {o} names unknown nodes"));
            }
        }
        Ok(())
    }
}

/// The point an object's distances are measured from: its best view's camera position
/// on the ground plane (the centroid's when it has no view).
pub fn anchor_of(object: &ObjectInstance) -> Point2<f64> {
    object.best_view().map_or_else(
        || object.centroid_xy(),
        |v| {
            let t = v.world_from_camera.translation.vector;
            Point2::new(t.x, t.y)
        },
    )
}

fn node_digest(node: &MemoryNode, objects: &ObjectMap) -> u64 {
    let mut h = Fnv::new();
    h.u64(match node.kind {
        NodeKind::Endpoint => 1,
        NodeKind::Junction => 2,
        NodeKind::Cycle => 3,
        NodeKind::Isolated => 4,
    });
    h.u64(node.objects.len() as u64);
    for &o in &node.objects {
        h.u64(u64::from(o.0));
        let Some(obj) = objects.get(o) else { continue };
        h.str(obj.category());
        h.u64(obj.views().len() as u64);
        for v in obj.views() {
            h.str(&v.caption).u64(u64::from(v.score.to_bits()));
            match &v.image_png {
                Some(png) => h.u64(png.len() as u64).bytes(png),
                None => h.u64(u64::MAX),
            };
        }
    }
    h.finish()
}

fn euclidean_nearest(
    nodes: &BTreeMap<NodeId, MemoryNode>,
    p: Point2<f64>,
) -> Option<(NodeId, f64)> {
    nodes
        .values()
        .map(|n| (n.id, (n.position_in_world - p).norm()))
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
}

fn attach_euclidean(
    objects: &ObjectMap,
    nodes: &BTreeMap<NodeId, MemoryNode>,
    method: AttachMethod,
) -> BTreeMap<ObjectId, Attachment> {
    let anchors: Vec<(ObjectId, Point2<f64>)> =
        objects.iter().map(|o| (o.id(), anchor_of(o))).collect();
    let mut out: BTreeMap<ObjectId, Attachment> = BTreeMap::new();
    let mut radius: BTreeMap<NodeId, f64> = BTreeMap::new();
    for &(id, p) in &anchors {
        if let Some((n, d)) = euclidean_nearest(nodes, p) {
            attach_first(&mut out, &mut radius, id, (n, d), p, method);
        }
    }
    for (&n, &r) in &radius {
        let Some(node) = nodes.get(&n) else { continue };
        for &(id, p) in &anchors {
            let d = (node.position_in_world - p).norm();
            if d <= r {
                join(&mut out, id, n, d);
            }
        }
    }
    for a in out.values_mut() {
        sort_tail(a);
    }
    out
}

/// Records object `o`'s nearest node and grows that node's radius to reach it.
fn attach_first(
    out: &mut BTreeMap<ObjectId, Attachment>,
    radius: &mut BTreeMap<NodeId, f64>,
    o: ObjectId,
    (n, d): (NodeId, f64),
    anchor_in_world: Point2<f64>,
    method: AttachMethod,
) {
    let r = radius.entry(n).or_insert(0.0);
    *r = r.max(d);
    out.insert(
        o,
        Attachment {
            nodes: vec![n],
            distances_m: vec![d],
            anchor_in_world,
            method,
        },
    );
}

/// Adds node `n` at distance `d` to object `o`'s attachment, once.
fn join(out: &mut BTreeMap<ObjectId, Attachment>, o: ObjectId, n: NodeId, d: f64) {
    if let Some(a) = out.get_mut(&o)
        && !a.nodes.contains(&n)
    {
        a.nodes.push(n);
        a.distances_m.push(d);
    }
}

/// Keeps the nearest node first and orders the others by (distance, id).
fn sort_tail(a: &mut Attachment) {
    if a.nodes.len() > 2 {
        let mut tail: Vec<(f64, NodeId)> = a.distances_m[1..]
            .iter()
            .copied()
            .zip(a.nodes[1..].iter().copied())
            .collect();
        tail.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        for (k, (d, n)) in tail.into_iter().enumerate() {
            a.distances_m[k + 1] = d;
            a.nodes[k + 1] = n;
        }
    }
}

// Distances equal up to rounding (sums of steps in another order) count as equal.
const TIE_M: f64 = 1e-9;

fn attach_geodesic(
    config: &SsmgConfig,
    skeleton: &SkeletonGraph,
    objects: &ObjectMap,
    free: &Grid<bool>,
    nodes: &BTreeMap<NodeId, MemoryNode>,
) -> BTreeMap<ObjectId, Attachment> {
    let spec = *free.spec();
    let mut node_at: HashMap<usize, NodeId> = HashMap::new();
    let mut node_cells: BTreeMap<NodeId, Vec<usize>> = BTreeMap::new();
    for n in skeleton.nodes() {
        for c in &n.cells {
            if let Some(i) = spec.index(*c) {
                node_at.entry(i).or_insert(n.id);
                node_cells.entry(n.id).or_default().push(i);
            }
        }
    }
    let snap_cells = (config.snap_radius_m / spec.resolution_m()).ceil() as usize;
    let mut search = Search::new(free);
    let mut out: BTreeMap<ObjectId, Attachment> = BTreeMap::new();
    // Anchor cell -> geodesically attached objects there.
    let mut anchored: HashMap<usize, Vec<ObjectId>> = HashMap::new();
    let mut radius: BTreeMap<NodeId, f64> = BTreeMap::new();
    for o in objects.iter() {
        let p = anchor_of(o);
        // Outside the grid or far from free space: no geodesic anchor.
        let start = spec.cell_of(p).and_then(|c| search.snap(c, snap_cells));
        let mut found: Option<(NodeId, f64)> = None;
        if let Some(s) = start {
            let mut best: Option<(f64, NodeId)> = None;
            search.run([s], config.max_search_m, |i, d| {
                if let Some((bd, _)) = best
                    && d > bd + TIE_M
                {
                    return Flow::Stop;
                }
                // Cells come in distance order: the first node cell gives the distance,
                // later ones within TIE_M only compete on id.
                if let Some(&n) = node_at.get(&i)
                    && best.is_none_or(|(_, bn)| n < bn)
                {
                    best = Some((best.map_or(d, |b| b.0), n));
                }
                Flow::Continue
            });
            found = best.map(|(d, n)| (n, d));
        }
        let (n, d, method) = match found {
            Some((n, d)) => {
                if let Some(s) = start {
                    anchored.entry(s).or_default().push(o.id());
                }
                (n, d, AttachMethod::Geodesic)
            }
            None => match euclidean_nearest(nodes, p) {
                Some((n, d)) => (n, d, AttachMethod::Fallback),
                None => continue,
            },
        };
        attach_first(&mut out, &mut radius, o.id(), (n, d), p, method);
    }
    // Radius rule: every geodesically anchored object within a node's radius joins it.
    for (&n, &r) in &radius {
        if r <= 0.0 {
            continue;
        }
        let Some(cells) = node_cells.get(&n) else {
            continue;
        };
        let mut claims: Vec<(ObjectId, f64)> = Vec::new();
        search.run(cells.iter().copied(), r + TIE_M, |i, d| {
            if let Some(os) = anchored.get(&i) {
                claims.extend(os.iter().map(|&o| (o, d)));
            }
            Flow::Continue
        });
        for (o, d) in claims {
            join(&mut out, o, n, d);
        }
    }
    for a in out.values_mut() {
        sort_tail(a);
    }
    out
}
