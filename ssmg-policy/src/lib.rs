//! The navigator: the state machine that turns maps, memory, plans and beliefs into
//! actions.
//!
//! Not built yet. This crate will own: the `Driver` and `Controller` seams; geometric
//! controllers; a velocity safety filter; the navigator's four stages (retrieval,
//! exploring, revisiting, waypoint navigation) and their transitions; the method
//! variants of the paper's ablation; and recovery behaviours. It uses every library
//! crate of the workspace.
