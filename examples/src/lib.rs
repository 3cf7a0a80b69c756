//! Worlds to run the navigator in, and the `ssmg` command.
//!
//! - [`world`]: buildings with typed rooms and furnished objects, from a generator or
//!   from real floorplans (`HouseExpo`, Raster-to-Vector, ROS maps).
//! - [`sim`]: the RGB-D camera, the wheeled base (`SimBase`, a `Driver`), simulated
//!   models behind the real seams, GOAT goals, episodes and their scoring.
//! - [`log`]: MCAP logs Foxglove opens; [`demo`]: what `ssmg demo` shows and logs.
//! - [`render`]: pictures of maps, skeletons and episodes; [`rng`]: seeded randomness.
//!
//! ```
//! use ssmg_examples::world::{BuildingKind, generate};
//! let house = generate(BuildingKind::House, 7)?;
//! assert!(house.objects.len() > 5);
//! assert!(house.navigable().data().iter().any(|&b| b));
//! # Ok::<(), ssmg_examples::world::WorldError>(())
//! ```

pub mod demo;
pub mod eval;
pub mod log;
pub mod render;
pub mod rng;
pub mod sim;
pub mod world;
