//! The skeleton (medial axis) of a map's free space as a topological graph.
//!
//! Not built yet. This crate will own: morphological thinning of a free-space mask
//! into a one-pixel-wide, 8-connected skeleton that keeps the topology; the
//! classification of skeleton pixels into endpoints, connectors and junctions by the
//! crossing number; the graph of endpoint and junction nodes (stable `NodeId`s) with
//! connector pixel chains as edge polylines; spur pruning; and incremental updates
//! from the occupancy grid's dirty rectangle. It depends on `ssmg-map` for grid types.
