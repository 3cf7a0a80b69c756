//! Maps for object navigation from RGB-D: what the robot knows about the space
//! around it and the objects in it.
//!
//! Per step, a posed depth frame ([`DepthFrame`]) updates
//! - the [`OccupancyGrid`] (free / occupied / unknown by ray casting, with evidence a
//!   later frame can overturn), from which come the navigable mask (obstacles inflated
//!   by the agent radius), the explored mask, connected regions and [`frontiers`];
//! - the [`ValueMap`] (relevance of what was seen to the current target, fused with
//!   VLFM's confidence weighting over the frame's [`FrameFootprint`]);
//! - the [`ObjectMap`] (3D instances from 2D [`Detection`]s, each with its best views,
//!   one per caption first).
//!
//! [`RosMap`] reads and writes ROS `map_server` maps. The models the maps need are seams
//! the caller implements: [`Detector`], [`RelevanceScorer`], [`Captioner`].
//!
//! Frames and units follow ROS REP-103: world x, y horizontal, z up, metres and
//! radians; camera points are in the optical frame (z forward, x right, y down), and
//! `world_from_camera` maps them into the world. Grids are row-major with row `iy`
//! growing along +y.
//!
//! ```
//! use ssmg_map::*;
//! use nalgebra::Point2;
//!
//! let spec = GridSpec::centered(0.05, [0.0, 0.0], 400)?;
//! let mut occupancy = OccupancyGrid::new(spec, OccupancyConfig::default())?;
//! let mut values = ValueMap::new(spec);
//!
//! // A camera at 1.31 m looking along +x at a wall 3 m away (uniform 3 m depth).
//! let k = PinholeIntrinsics::from_hfov(64, 48, 79f32.to_radians())?;
//! let depth = DepthImage::new(64, 48, vec![3.0; 64 * 48])?;
//! let pose = world_from_camera_on_base([0.0, 0.0], 0.0, 1.31, 0.0);
//! let frame = DepthFrame::new(depth, k, pose)?;
//!
//! let footprint = occupancy.integrate(&frame)?;
//! values.fuse(&footprint, 0.7)?;
//! assert_eq!(occupancy.state_at(Point2::new(1.5, 0.0)), Some(CellState::Free));
//! assert_eq!(occupancy.state_at(Point2::new(3.02, 0.0)), Some(CellState::Occupied));
//! assert_eq!(values.value_at(Point2::new(1.5, 0.0)), Some(0.7));
//! # Ok::<(), MapError>(())
//! ```

mod boxmask;
mod camera;
mod error;
mod footprint;
mod frontier;
mod grid;
mod mask;
mod object;
mod occupancy;
mod perception;
mod read;
mod rosmap;
pub mod runs;
#[cfg(feature = "testing")]
pub mod testing;
mod value;

pub use boxmask::{BoxMaskConfig, BoxMasker, BoxesOnly};
pub use camera::{
    DepthFrame, DepthImage, DepthReading, PinholeIntrinsics, RgbImage, world_from_camera_on_base,
};
pub use error::MapError;
pub use footprint::{Footprint, MAX_FOOTPRINT_VERTICES, Square};
pub use frontier::{Frontier, frontiers};
pub use grid::{Cell, CellRect, Grid, GridSpec, MAX_GRID_CELLS};
pub use mask::{Connectivity, connected_region, distance_transform_m, farther_than_m, fill_spans};
pub use object::{
    Aabb3, Detection, FuseOutcome, InstanceMask, ObjectId, ObjectInstance, ObjectMap,
    ObjectMapConfig, ObjectView, OrientedBox, PixelBox, SkipReason,
};
pub use occupancy::{CellState, FrameFootprint, MAX_EXTENT_M, OccupancyConfig, OccupancyGrid};
pub use perception::{
    Captioner, Detector, NoCaptioner, NoDetector, Observation, RelevanceScorer, UniformScorer,
    value_prompt,
};
pub use read::{check_regular_file, read_capped, read_text_capped};
pub use rosmap::{Pgm, RosMap, RosMapMeta, RosMapMode};
pub use value::ValueMap;
