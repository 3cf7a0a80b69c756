//! The visit order: the planner's order over frontier points or nodes, shared by
//! exploring, revisiting and the search across floors, and the last order with the
//! distances it was planned over ([`VisitOrder`]), kept for the next plan.

use nalgebra::Point2;
use ssmg_plan::{DistanceMatrix, GeodesicMatrix, Problem};

use ssmg_plan::VisitOrderSolver;

use super::events::Events;
use super::view::View;
use super::{RecoveryDetail, RecoveryKind};
use crate::PolicyError;

/// Planning distances use cells this many times larger than the map's.
pub(super) const PLAN_COARSENING: usize = 4;

/// The last planned visit order (world points), and the distances it was planned
/// over with what they were computed from: the next plan over the same mask searches
/// only the pairs they do not hold.
#[derive(Debug, Default)]
pub(super) struct VisitOrder {
    points: Vec<Point2<f64>>,
    distances: Option<GeodesicMatrix>,
}

impl VisitOrder {
    /// The order's points, first first.
    pub(super) fn points(&self) -> &[Point2<f64>] {
        &self.points
    }

    /// The order is `points` now.
    pub(super) fn set(&mut self, points: Vec<Point2<f64>>) {
        self.points = points;
    }

    /// Distances between `places` over `mask`: the last plan's brought up to date
    /// (taken from here; give them back with [`Self::keep_distances`]), or new.
    pub(super) fn distances(
        &mut self,
        mask: ssmg_map::Grid<bool>,
        places: Vec<Point2<f64>>,
    ) -> GeodesicMatrix {
        match self.distances.take() {
            Some(d) => d.update(mask, places),
            None => GeodesicMatrix::new(mask, places),
        }
    }

    /// Keeps `d` for the next plan.
    pub(super) fn keep_distances(&mut self, d: GeodesicMatrix) {
        self.distances = Some(d);
    }
}

/// The planner with the last order: what exploring, revisiting and the search across
/// floors order their candidates with.
pub(super) struct Planner<'a> {
    pub(super) order: &'a mut VisitOrder,
    pub(super) solver: &'a mut (dyn VisitOrderSolver + Send),
}

impl Planner<'_> {
    /// The planner's order over `points` (indices into it) from `here`, over the
    /// reachable ones; `beliefs[0]` is the start's. A planner that fails is reported
    /// to `events` and the order is best belief first.
    pub(super) fn plan_order(
        &mut self,
        view: &View,
        events: &mut Events,
        here: Point2<f64>,
        points: &[Point2<f64>],
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Vec<usize>, PolicyError> {
        let spec = *view.nav.spec();
        let start = view.start_cell().map_or(here, |c| spec.cell_center(c));
        let all: Vec<Point2<f64>> = std::iter::once(start)
            .chain(points.iter().copied())
            .collect();
        // Distances between candidates on a 4x coarser copy of the navigable mask: one
        // Dijkstra per candidate on the fine grid costs more than the rest of a step.
        let coarse = view.coarse(PLAN_COARSENING);
        // Over the same mask as the last plan (nearly half the plans on the ROS maps,
        // whose distance searches are a fifth of a step), only pairs it did not hold
        // are searched: most often those from the robot's own point.
        let d = self.order.distances(coarse, all);
        let order = self.order_over(view, events, d.matrix(), beliefs, tau);
        self.order.keep_distances(d);
        let order = order?;
        self.order.set(order.iter().map(|&k| points[k]).collect());
        Ok(order)
    }

    /// The planner's order from node 0 of `m` over the nodes it reaches, as indices
    /// into the nodes after it (`beliefs[0]` is the start's); best belief first if
    /// the planner cannot use the beliefs.
    pub(super) fn order_over(
        &mut self,
        view: &View,
        events: &mut Events,
        m: &DistanceMatrix,
        beliefs: &[f64],
        tau: f64,
    ) -> Result<Vec<usize>, PolicyError> {
        let reach = m.reachable_from(0);
        if reach.len() <= 1 {
            return Ok(Vec::new());
        }
        // Symmetric already: every `DistanceMatrix` keeps the shorter direction.
        let dense = m.dense(&reach)?;
        let b: Vec<f64> = reach.iter().map(|&i| beliefs[i]).collect();
        let solved = Problem::from_beliefs(0, &dense, &b, tau)
            .and_then(|problem| self.solver.solve(&problem, &view.config.plan_budget));
        Ok(match solved {
            Ok(solution) => solution
                .order
                .iter()
                .skip(1)
                .map(|&k| reach[k] - 1)
                .collect(),
            Err(e) => {
                // Beliefs the planner cannot use (NaN from a model, say): best first.
                events.recovery(
                    RecoveryKind::NoDecision,
                    None,
                    RecoveryDetail::PlannerFailed {
                        error: e.to_string(),
                    },
                );
                let mut idx: Vec<usize> = reach.iter().skip(1).map(|&i| i - 1).collect();
                idx.sort_by(|&a, &c| beliefs[c + 1].total_cmp(&beliefs[a + 1]));
                idx
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use ssmg_map::{Grid, GridSpec};

    use super::*;

    /// A 4 x 2 m room at 0.1 m with a wall across its middle, a gap at the top.
    fn mask() -> Grid<bool> {
        let spec = GridSpec::new(0.1, [0.0, 0.0], 40, 20).unwrap();
        let mut nav = Grid::new(spec, true);
        for y in 0..16 {
            nav[ssmg_map::Cell::new(20, y)] = false;
        }
        nav
    }

    #[test]
    fn the_order_set_is_the_order_read() {
        let mut order = VisitOrder::default();
        assert!(order.points().is_empty());
        order.set(vec![Point2::new(1.0, 1.0), Point2::new(3.0, 1.0)]);
        assert_eq!(
            order.points(),
            [Point2::new(1.0, 1.0), Point2::new(3.0, 1.0)]
        );
    }

    proptest! {
        /// The distances kept from the last plan, brought up to date for other
        /// places, are those planned afresh.
        #[test]
        fn distances_kept_and_updated_are_those_made_afresh(
            first in prop::collection::vec((0.05f64..3.95, 0.05f64..1.95), 1..5),
            second in prop::collection::vec((0.05f64..3.95, 0.05f64..1.95), 1..5),
        ) {
            let places = |v: &[(f64, f64)]| v.iter().map(|&(x, y)| Point2::new(x, y)).collect::<Vec<_>>();
            let mut order = VisitOrder::default();
            let d = order.distances(mask(), places(&first));
            order.keep_distances(d);
            let kept = order.distances(mask(), places(&second));
            let fresh = GeodesicMatrix::new(mask(), places(&second));
            for i in 0..second.len() {
                for j in 0..second.len() {
                    prop_assert_eq!(kept.matrix().get(i, j), fresh.matrix().get(i, j));
                }
            }
        }
    }
}
