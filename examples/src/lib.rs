//! Worlds to run the navigator in, and the `ssmg` command.
//!
//! Today: [`render`] draws maps and skeletons as PNG pictures, and the `ssmg` binary
//! has the `skeleton` subcommand (`ssmg skeleton --map FILE.yaml --json`). Planned
//! here: a synthetic gridworld built from generated houses and real floorplans,
//! simulated sensors and models behind the real seams, a wheeled-base simulator, the
//! lifelong benchmark harness, MCAP logs for Foxglove, and `ssmg demo`.

pub mod render;
pub mod rng;
pub mod sim;
pub mod world;
