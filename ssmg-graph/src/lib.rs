//! The Semantic Skeleton Memory Graph: the persistent memory of lifelong navigation.
//!
//! Objects of the object map hang on the nodes of the free space's skeleton: each
//! object on the node nearest its best view's pose (along the free space by default,
//! so an object behind a wall stays in its own room), then each node claims every
//! object within its radius (the distance to its farthest attached object), so an
//! object may belong to several nodes. Endpoints link to the junctions one skeleton
//! edge away. Each node carries a content digest, so a caller can tell which nodes
//! changed since it last asked a model about them.
//!
//! Which type to use:
//! - [`Memory`] owns everything a robot keeps about a building (occupancy grid,
//!   object map, skeleton, graph), refreshes the skeleton incrementally from the
//!   occupancy grid's dirty rectangle, answers subgraph queries for prompts
//!   ([`Memory::subgraph`]), draws pictures and saves to one file atomically.
//! - [`Ssmg`] is the graph alone, built from a skeleton and an object map you keep
//!   yourself.
//! - [`Scene`] draws bird's-eye pictures of maps kept anywhere.
//! - [`FloorMemories`] keeps one [`Memory`] per floor of a building with the floor
//!   graph that joins them, saved in one file.
//!
//! ```
//! use ssmg_graph::{Memory, MemoryConfig, PictureConfig};
//! use ssmg_map::{Cell, CellState, GridSpec};
//!
//! // A 5 m x 2 m room, walls all round.
//! let spec = GridSpec::new(0.05, [0.0, 0.0], 100, 40)?;
//! let mut memory = Memory::new(spec, MemoryConfig::default())?;
//! for iy in 0..40 {
//!     for ix in 0..100 {
//!         let wall = ix == 0 || iy == 0 || ix == 99 || iy == 39;
//!         let s = if wall { CellState::Occupied } else { CellState::Free };
//!         memory.occupancy_mut().set_state(Cell::new(ix, iy), s)?;
//!     }
//! }
//! memory.refresh();
//! let node = memory.graph().nodes().next().unwrap().id;
//! let png = memory.node_png(node, &PictureConfig::default())?;
//! assert_eq!(&png[1..4], b"PNG");
//! let again = Memory::from_bytes(&memory.to_bytes()?)?;
//! assert_eq!(again.graph(), memory.graph());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod digest;
mod error;
mod floors;
mod font;
mod geodesic;
mod memory;
mod persist;
mod render;
mod ssmg;

pub use error::GraphError;
pub use floors::{FLOORS_FORMAT_VERSION, FloorMemories};
pub use memory::{LinkedEndpoint, Memory, MemoryConfig, Subgraph};
pub use persist::FORMAT_VERSION;
pub use render::{
    Legend, LegendEntry, LegendSymbol, PictureConfig, Scene, node_label, png_pixel_digest, rgb_png,
};
pub use ssmg::{
    AttachMethod, Attachment, DistanceMetric, GraphChanges, MemoryNode, NodeRole, Ssmg, SsmgConfig,
    anchor_of,
};
