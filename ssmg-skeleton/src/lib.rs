//! The skeleton (medial axis) of a map's free space as a topological graph.
//!
//! [`Skeletonizer`] thins a free-space mask to a one-pixel-wide, 8-connected skeleton
//! that keeps the topology (one skeleton component per free component, one cycle per
//! hole), classifies its pixels by crossing number ([`PixelClass`]), and builds a
//! [`SkeletonGraph`]: endpoint and junction nodes with stable [`NodeId`]s, connector
//! pixel chains as edge polylines with lengths in metres. Short spurs are pruned;
//! cycles without a junction and isolated components are kept as [`NodeKind::Cycle`]
//! and [`NodeKind::Isolated`] nodes.
//!
//! Use [`Skeletonizer::extract`] for a whole map, and [`Skeletonizer::update`] with
//! the occupancy grid's dirty rectangle while mapping: it recomputes only the free
//! components the change touches and gives the same result. Node ids survive
//! re-extraction when a node moves less than [`SkeletonConfig::id_tolerance_m`], so
//! what the memory graph attached to a node stays attached.
//!
//! ```
//! use ssmg_map::{Cell, Grid, GridSpec};
//! use ssmg_skeleton::{NodeKind, SkeletonConfig, Skeletonizer};
//!
//! // A 3 m x 3 m room with a pillar in the middle: the skeleton is one loop.
//! let spec = GridSpec::new(0.05, [0.0, 0.0], 60, 60)?;
//! let mut free = Grid::new(spec, false);
//! for iy in 2..58 {
//!     for ix in 2..58 {
//!         let pillar = (25..35).contains(&ix) && (25..35).contains(&iy);
//!         *free.get_mut(Cell::new(ix, iy)).unwrap() = !pillar;
//!     }
//! }
//! let mut sk = Skeletonizer::new(SkeletonConfig { min_spur_length_m: 1.0, ..Default::default() })?;
//! let g = sk.extract(&free);
//! assert_eq!(g.nodes_of_kind(NodeKind::Cycle).count(), 1);
//! assert_eq!(g.edges().len(), 1);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod bits;
mod error;
mod graph;
mod skeletonizer;
mod thin;

pub use error::SkeletonError;
pub use graph::{NodeId, NodeKind, PixelClass, SkeletonEdge, SkeletonGraph, SkeletonNode};
pub use skeletonizer::{SkeletonConfig, Skeletonizer};
