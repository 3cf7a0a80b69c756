//! Planning for object search: in which order to visit candidate places so that the
//! expected travel until the target is found is smallest, and how to get between them.
//!
//! - [`Problem`]: start, distances, probabilities (or beliefs through [`softmax`]); the
//!   objective [`Problem::expected_cost`] is `sum_i p(o_i) * (travel to o_i)`.
//! - [`VisitOrderSolver`]: [`TwoOpt`] (the paper's nearest neighbour + 2-opt),
//!   [`LongHorizon`] (multi-start Or-opt + 2-opt, the default heuristic), [`Exact`]
//!   (subset dynamic programming up to 16 candidates), [`Auto`] (exact when small).
//!   Each takes a [`Budget`] and reports a [`SolveStatus`].
//! - [`geodesic_matrix`] / [`graph_matrix`]: distances on the navigable grid or along a
//!   graph (the skeleton), unreachable pairs reported as `None`; [`GeodesicMatrix`]
//!   when a plan asks again over the same mask (it searches only the new pairs).
//! - [`astar`] on the navigable grid, [`reachable_from`] for what the robot can get to
//!   ([`reachable_counted`] with its size, [`Reachable`] kept as the mask changes),
//!   [`nearest_navigable`] for a blocked goal, [`escape_way`] out of a sliver of the
//!   navigable mask, [`coarsen`] for cheap distances between many candidates
//!   ([`recoarsen`] to keep one up to date),
//!   [`lookahead`] along a path, [`smooth_path`] as a clarabel QP that stays navigable.
//! - [`FloorGraph`]: several floors joined by [`FloorLink`]s (stairs, lifts);
//!   [`FloorGraph::route`] is the shortest way between [`FloorPoint`]s on any floors.
//!
//! ```
//! use ssmg_plan::{Problem, VisitOrderSolver, Auto};
//! // Start at 0; node 2 is far but likely, node 1 near but unlikely.
//! let d = vec![vec![0.0, 1.0, 3.0], vec![1.0, 0.0, 2.0], vec![3.0, 2.0, 0.0]];
//! let problem = Problem::from_beliefs(0, &d, &[0.0, 1.0, 9.0], 2.0)?;
//! let plan = Auto::default().solve_default(&problem)?;
//! assert_eq!(plan.order[0], 0);
//! assert!((plan.expected_cost - problem.expected_cost(&plan.order).unwrap()).abs() < 1e-12);
//! # Ok::<(), ssmg_plan::PlanError>(())
//! ```

mod distance;
mod error;
mod escape;
mod floors;
mod footprint;
mod grid_search;
mod problem;
mod reachable;
mod request;
mod smooth;
mod solver;
#[cfg(feature = "testing")]
pub mod testing;

pub use distance::{
    DistanceMatrix, GeodesicMatrix, coarsen, euclidean_matrix, geodesic_matrix, graph_matrix,
    recoarsen,
};
pub use error::PlanError;
pub use escape::escape_way;
pub use floors::{FloorGraph, FloorLink, FloorPoint, FloorRoute};
pub use footprint::{
    DEFAULT_INFLATION_WEIGHT, FootprintCells, MAX_LATTICE_STATES, astar_footprint,
    astar_footprint_near,
};
pub use grid_search::{
    GridPath, astar, distance_field_m, distance_to_nearest_m, lookahead, nearest_navigable,
    nearest_navigable_where, reachable_counted, reachable_from,
};
pub use problem::{Problem, TOLERANCE, softmax};
pub use reachable::{ReachUpdate, Reachable};
pub use request::PlanRequest;
pub use smooth::{Ldl, SmoothConfig, SmoothStatus, SmoothedPath, smooth_path};
pub use solver::{
    Auto, Budget, Exact, LongHorizon, MAX_EXACT_CANDIDATES, Solution, SolveStatus, Tour, TwoOpt,
    VisitOrderSolver, nearest_neighbour, probability_per_distance, random_order, solver_by_name,
};
