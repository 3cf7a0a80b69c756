//! [`Memory`]: the maps, the skeleton and the graph kept together, refreshed together,
//! saved together.

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::{
    Grid, GridSpec, ObjectId, ObjectInstance, ObjectMap, ObjectMapConfig, OccupancyConfig,
    OccupancyGrid,
};
use ssmg_skeleton::{NodeId, SkeletonConfig, SkeletonGraph, Skeletonizer};

use crate::GraphError;
use crate::geodesic::{Flow, Search};
use crate::render::{PictureConfig, Scene};
use crate::ssmg::{GraphChanges, MemoryNode, NodeRole, Ssmg, SsmgConfig};

/// Parameters of every layer of a [`Memory`].
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MemoryConfig {
    /// The occupancy grid.
    pub occupancy: OccupancyConfig,
    /// The object map.
    pub objects: ObjectMapConfig,
    /// The skeleton.
    pub skeleton: SkeletonConfig,
    /// Attachment.
    pub graph: SsmgConfig,
}

/// A node with everything a prompt about it needs, borrowed from a [`Memory`].
#[derive(Debug, Clone)]
pub struct Subgraph<'a> {
    /// The node.
    pub node: &'a MemoryNode,
    /// Its objects (id, category, views with captions, centroid), by id.
    pub objects: Vec<&'a ObjectInstance>,
    /// The nodes one skeleton edge away, in id order.
    pub neighbours: Vec<NodeId>,
    /// For a junction, the endpoints linked to it with their objects; empty for an
    /// endpoint.
    pub endpoints: Vec<LinkedEndpoint<'a>>,
}

/// An endpoint linked to a junction, with its objects.
#[derive(Debug, Clone)]
pub struct LinkedEndpoint<'a> {
    /// The endpoint.
    pub node: &'a MemoryNode,
    /// Its objects, by id.
    pub objects: Vec<&'a ObjectInstance>,
}

/// The robot's persistent memory of one building: occupancy grid, object map,
/// skeleton and memory graph.
///
/// Integrate frames through [`Memory::occupancy_mut`] and [`Memory::objects_mut`],
/// then call [`Memory::refresh`] to bring the skeleton (incrementally, from the
/// occupancy grid's dirty rectangle) and the graph up to date. The skeleton is the
/// one of the navigable mask (free cells the agent's disc fits in), so every node is a
/// place the robot can stand. [`Memory::save`] and [`Memory::load`] keep it across
/// restarts.
///
/// ```
/// use ssmg_graph::{Memory, MemoryConfig};
/// use ssmg_map::{Cell, CellState, GridSpec};
///
/// let spec = GridSpec::new(0.05, [0.0, 0.0], 100, 40)?;
/// let mut memory = Memory::new(spec, MemoryConfig::default())?;
/// for iy in 0..40 {
///     for ix in 0..100 {
///         let wall = ix == 0 || iy == 0 || ix == 99 || iy == 39;
///         let state = if wall { CellState::Occupied } else { CellState::Free };
///         memory.occupancy_mut().set_state(Cell::new(ix, iy), state)?;
///     }
/// }
/// let changes = memory.refresh();
/// assert!(!changes.added.is_empty());
/// assert!(memory.graph().node_count() >= 2);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct Memory {
    pub(crate) config: MemoryConfig,
    pub(crate) occupancy: OccupancyGrid,
    pub(crate) objects: ObjectMap,
    pub(crate) skeletonizer: Skeletonizer,
    pub(crate) graph: Ssmg,
    pub(crate) free: Grid<bool>,
    pub(crate) needs_full: bool,
    pub(crate) frame_id: Option<String>,
}

impl Memory {
    /// An empty memory over a grid (which grows as frames reach past it).
    pub fn new(spec: GridSpec, config: MemoryConfig) -> Result<Self, GraphError> {
        let occupancy = OccupancyGrid::new(spec, config.occupancy.clone())?;
        Self::from_maps(occupancy, ObjectMap::new(config.objects)?, config)
    }

    /// A memory around existing maps (a loaded map file, maps built elsewhere). The
    /// maps' own configs win over `config.occupancy` and `config.objects`. Refreshes
    /// once.
    // By value as `Memory::new` takes it: callers hand over a config they built, and
    // only its map parts (no longer `Copy`, a footprint is a list) go unused.
    #[allow(clippy::needless_pass_by_value)]
    pub fn from_maps(
        occupancy: OccupancyGrid,
        objects: ObjectMap,
        config: MemoryConfig,
    ) -> Result<Self, GraphError> {
        // The maps' own parameters are the memory's: the given ones for them yield.
        let MemoryConfig {
            skeleton, graph, ..
        } = config;
        let config = MemoryConfig {
            occupancy: occupancy.config().clone(),
            objects: *objects.config(),
            skeleton,
            graph,
        };
        let spec = *occupancy.spec();
        let mut m = Self {
            skeletonizer: Skeletonizer::new(config.skeleton)?,
            graph: Ssmg::new(config.graph)?,
            config,
            free: Grid::new(spec, false),
            occupancy,
            objects,
            needs_full: true,
            frame_id: None,
        };
        m.refresh();
        Ok(m)
    }

    /// The frame the memory's world coordinates are in (a ROS fixed frame such as
    /// `map`), when it was given one; saved with it. A memory is only meaningful to a
    /// robot localised in that frame.
    pub fn frame_id(&self) -> Option<&str> {
        self.frame_id.as_deref()
    }

    /// Names the frame the memory is in ([`Self::frame_id`]).
    pub fn set_frame_id(&mut self, frame_id: impl Into<String>) {
        self.frame_id = Some(frame_id.into());
    }

    /// The parameters.
    pub const fn config(&self) -> &MemoryConfig {
        &self.config
    }

    /// The occupancy grid.
    pub const fn occupancy(&self) -> &OccupancyGrid {
        &self.occupancy
    }

    /// The occupancy grid, to integrate frames into. Call [`Self::refresh`] after.
    pub const fn occupancy_mut(&mut self) -> &mut OccupancyGrid {
        &mut self.occupancy
    }

    /// The object map.
    pub const fn objects(&self) -> &ObjectMap {
        &self.objects
    }

    /// The object map, to fuse detections into. Call [`Self::refresh`] after.
    pub const fn objects_mut(&mut self) -> &mut ObjectMap {
        &mut self.objects
    }

    /// The skeleton as of the last refresh.
    pub fn skeleton(&self) -> Option<&SkeletonGraph> {
        self.skeletonizer.graph()
    }

    /// The memory graph as of the last refresh.
    pub const fn graph(&self) -> &Ssmg {
        &self.graph
    }

    /// The navigable mask the skeleton and the geodesic distances were computed on.
    pub const fn free_mask(&self) -> &Grid<bool> {
        &self.free
    }

    /// Brings the skeleton and the graph up to date with the maps: the skeleton only
    /// where the occupancy grid changed (plus the agent radius, which the navigable
    /// mask spreads changes by), the attachment everywhere (it is cheap). Returns which
    /// nodes were added, removed or changed content.
    pub fn refresh(&mut self) -> GraphChanges {
        let dirty = self.occupancy.take_dirty();
        let spec = *self.occupancy.spec();
        if dirty.is_some() || self.needs_full || self.free.spec() != &spec {
            let nav = self.occupancy.navigable().clone();
            let margin = ((self.occupancy.footprint().inscribed_radius_m() / spec.resolution_m())
                .ceil() as usize)
                + 2;
            let rect = if self.needs_full {
                None
            } else {
                dirty.map(|r| r.expanded(margin, &spec))
            };
            self.skeletonizer.update(&nav, rect);
            self.free = nav;
            self.needs_full = false;
        }
        match self.skeletonizer.graph() {
            Some(skeleton) => self.graph.rebuild(skeleton, &self.objects, &self.free),
            None => GraphChanges::default(),
        }
    }

    /// A node with its objects, neighbours and (for a junction) linked endpoints.
    pub fn subgraph(&self, id: NodeId) -> Result<Subgraph<'_>, GraphError> {
        let node = self.graph.node(id).ok_or(GraphError::UnknownNode(id))?;
        let objects_of = |n: &MemoryNode| -> Vec<&ObjectInstance> {
            n.objects
                .iter()
                .filter_map(|o| self.objects.get(*o))
                .collect()
        };
        let endpoints = match node.role() {
            NodeRole::Junction => self
                .graph
                .linked_endpoints(id)
                .into_iter()
                .filter_map(|e| self.graph.node(e))
                .map(|n| LinkedEndpoint {
                    node: n,
                    objects: objects_of(n),
                })
                .collect(),
            NodeRole::Endpoint => Vec::new(),
        };
        Ok(Subgraph {
            node,
            objects: objects_of(node),
            neighbours: self
                .skeleton()
                .map(|s| s.neighbours(id))
                .unwrap_or_default(),
            endpoints,
        })
    }

    /// Every object of a category, by id.
    pub fn objects_of_category<'a>(
        &'a self,
        category: &'a str,
    ) -> impl Iterator<Item = &'a ObjectInstance> {
        self.objects.of_category(category)
    }

    /// The nodes holding an object, nearest first.
    pub fn nodes_containing(&self, object: ObjectId) -> &[NodeId] {
        self.graph.nodes_containing(object)
    }

    /// The node nearest a point along the free space (the navigable mask), falling
    /// back to straight-line distance when the point is not near free space or no node
    /// is reachable within the graph's search limit.
    pub fn nearest_node(&self, point_in_world: Point2<f64>) -> Option<&MemoryNode> {
        let spec = *self.free.spec();
        let geodesic = self.skeleton().filter(|s| s.spec() == &spec).and_then(|s| {
            let mut node_at = std::collections::HashMap::new();
            for n in s.nodes() {
                for c in &n.cells {
                    if let Some(i) = spec.index(*c) {
                        node_at.entry(i).or_insert(n.id);
                    }
                }
            }
            let mut search = Search::new(&self.free);
            let snap = (self.config.graph.snap_radius_m / spec.resolution_m()).ceil() as usize;
            let start = spec
                .cell_of(point_in_world)
                .and_then(|c| search.snap(c, snap))?;
            let mut found = None;
            search.run([start], self.config.graph.max_search_m, |i, _| {
                found = node_at.get(&i).copied();
                if found.is_some() {
                    Flow::Stop
                } else {
                    Flow::Continue
                }
            });
            found.and_then(|id| self.graph.node(id))
        });
        geodesic.or_else(|| self.graph.nearest_node_euclidean(point_in_world))
    }

    /// The layers pictures are drawn from.
    pub fn scene(&self) -> Scene<'_> {
        Scene {
            occupancy: &self.occupancy,
            skeleton: self.skeleton(),
            graph: &self.graph,
            objects: &self.objects,
        }
    }

    /// A bird's-eye PNG centred on a node, for a model ([`Scene::node_png`]).
    pub fn node_png(&self, id: NodeId, config: &PictureConfig) -> Result<Vec<u8>, GraphError> {
        self.scene().node_png(id, config)
    }

    /// A PNG of the whole map with every node and object, for people ([`Scene::map_png`]).
    pub fn map_png(&self, max_side_px: u32) -> Result<Vec<u8>, GraphError> {
        self.scene().map_png(max_side_px)
    }
}
