//! Worlds to run the navigator in, and the `ssmg` command.
//!
//! Not built yet. This crate will own: a synthetic gridworld built from generated
//! houses and from real floorplans; simulated RGB-D sensors and simulated models
//! behind the real seams; a wheeled-base simulator; the lifelong benchmark harness;
//! MCAP logs for Foxglove; and the `ssmg` command (`ssmg demo`, `ssmg eval`, ...).
