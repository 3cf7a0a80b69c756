//! The SSMG-Nav simulator: buildings to run the navigator in, the sensors, base and
//! models it meets there, and the benchmark that scores it. It owns the ground truth;
//! the navigator sees it only through the real seams (`Driver`, `Detector`, `Reasoner`).
//!
//! - [`world`]: buildings with typed rooms and furnished objects, from a generator or
//!   from real floorplans (`HouseExpo`, Raster-to-Vector, ROS maps).
//! - [`sim`]: the RGB-D camera, the wheeled base (`SimBase`, a `Driver`), simulated
//!   models behind the real seams, GOAT goals, episodes and their scoring.
//! - [`eval`]: seeded episode sets, one episode's run and the GOAT-Bench metrics.
//! - [`log`]: MCAP logs Foxglove opens; [`demo`]: the observer that logs an episode and
//!   keeps its trajectories (`ssmg demo` and the end-to-end tests).
//! - [`render`]: pictures of maps, skeletons and episodes; [`rng`]: seeded randomness.
//!
//! ```
//! use ssmg_sim::world::{BuildingKind, generate};
//! let house = generate(BuildingKind::House, 7)?;
//! assert!(house.objects.len() > 5);
//! assert!(house.navigable().data().iter().any(|&b| b));
//! # Ok::<(), ssmg_sim::world::WorldError>(())
//! ```

pub mod demo;
pub mod eval;
pub mod log;
pub mod render;
pub mod rng;
pub mod sim;
pub mod world;
