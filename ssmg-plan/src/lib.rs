//! Planning: the order of visits that minimises the expected travel until the target
//! is found, and the paths between them.
//!
//! Not built yet. This crate will own: the expected-travel objective and the softmax of
//! beliefs; visit-order solvers (nearest-neighbour + 2-opt as in the method, Or-opt,
//! exact dynamic programming for small N) behind one trait; geodesic distance matrices;
//! A* on the navigable grid; and path smoothing as a quadratic program. It depends on
//! `ssmg-map` for grid types.
