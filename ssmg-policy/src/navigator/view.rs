//! What a stage reads and does not change: the configuration, this floor's memory,
//! the step's planning mask and the robot's region on it, the robot's pose and
//! camera, the floor and the step. A stage handler is given a [`View`] beside the
//! parts it owns; the queries every stage asks (where the robot plans from, the
//! frontier points it reaches, whether it sees an object) are here, once.

use nalgebra::Point2;
use ssmg_graph::Memory;
use ssmg_map::{Cell, CellState, Grid, ObjectInstance, frontiers};
use ssmg_plan::{coarsen, distance_to_nearest_m, nearest_navigable, nearest_navigable_where};

use super::cells_in;
use super::region::Reach;
use super::sight::Sight;
use super::targets::Targets;
use crate::config::NavigatorConfig;
use crate::driver::Pose2;

/// The read-only rest of the navigator, for one decision.
#[derive(Debug, Clone, Copy)]
pub(super) struct View<'a> {
    /// The parameters.
    pub(super) config: &'a NavigatorConfig,
    /// The memory of the floor the robot is on.
    pub(super) memory: &'a Memory,
    /// This step's planning mask (the navigable mask less the keep-outs).
    pub(super) nav: &'a Grid<bool>,
    /// Where the robot plans from and what it reaches; `None` off the mask.
    pub(super) reach: Option<&'a Reach>,
    /// The robot's pose.
    pub(super) pose: Pose2,
    /// The camera's horizontal field of view.
    pub(super) hfov_rad: f64,
    /// The floor the robot is on.
    pub(super) floor: usize,
    /// The subtask's step.
    pub(super) step: u32,
}

impl View<'_> {
    /// The navigable cell the robot plans from (see [`Reach`]).
    pub(super) fn start_cell(&self) -> Option<Cell> {
        self.reach.map(Reach::seed)
    }

    /// The cells the robot can reach over the planning mask (one flood fill per step,
    /// shared by the frontier filter and target snapping); `None` off the mask.
    pub(super) fn region(&self) -> Option<&Grid<bool>> {
        self.reach.map(Reach::cells)
    }

    /// The navigable cell nearest `cell` within `radius` cells that the robot can
    /// reach: a target's nearest navigable cell may lie in a pocket the inflation cut
    /// off (behind an object, in a corner), which A* would then fail to reach and the
    /// target be given up although cells around it are reachable.
    pub(super) fn nearest_reachable(&self, cell: Cell, radius: usize) -> Option<Cell> {
        nearest_navigable(self.region()?, cell, radius)
    }

    /// The planning mask coarsened by `factor` (kept with the region from step to
    /// step).
    pub(super) fn coarse(&self, factor: usize) -> Grid<bool> {
        match self.reach {
            Some(r) => r.coarse(factor),
            None => coarsen(self.nav, factor),
        }
    }

    /// The frontier points (with their frontiers' cells) the robot can reach now, not
    /// given up in `targets`, and how many there are in all, out of reach too.
    pub(super) fn reachable_frontier_points(
        &self,
        targets: &Targets,
    ) -> (Vec<Point2<f64>>, Vec<usize>, usize) {
        let spec = *self.nav.spec();
        let all = self.sized_frontier_points(targets);
        let left = all.len();
        let (points, cells) = all
            .into_iter()
            .filter(|(p, _)| {
                self.region()
                    .is_some_and(|r| spec.cell_of(*p).is_some_and(|c| r[c]))
            })
            .unzip();
        (points, cells, left)
    }

    /// Frontier points not given up in `targets`, each snapped to the navigable mask.
    pub(super) fn frontier_points(&self, targets: &Targets) -> Vec<Point2<f64>> {
        self.sized_frontier_points(targets)
            .into_iter()
            .map(|(p, _)| p)
            .collect()
    }

    /// [`Self::frontier_points`], each with its frontier's number of cells.
    fn sized_frontier_points(&self, targets: &Targets) -> Vec<(Point2<f64>, usize)> {
        let spec = *self.nav.spec();
        let snap = cells_in(1.0, &spec);
        frontiers(self.memory.occupancy(), self.config.frontier_min_cells)
            .into_iter()
            .filter_map(|f| {
                let c = nearest_navigable(self.nav, f.midpoint, snap)?;
                let p = spec.cell_center(c);
                (!targets.blocks_frontier_near(f.midpoint_in_world)
                    && !targets.blocks_frontier_near(p))
                .then_some((p, f.size()))
            })
            .collect()
    }

    /// The fraction of cells within `radius_m` of the robot that are unknown, cells off
    /// the grid included (a disc of whole-cell offsets around the robot's cell).
    pub(super) fn unknown_fraction_around(&self, radius_m: f64) -> f64 {
        let occ = self.memory.occupancy();
        let spec = occ.spec();
        let here = self.pose.position();
        let Some((cx, cy)) = spec.signed_cell_of(here) else {
            return 1.0;
        };
        let n = (radius_m / spec.resolution_m()).ceil() as i64;
        let (mut unknown, mut all) = (0usize, 0usize);
        for y in cy - n..=cy + n {
            for x in cx - n..=cx + n {
                if ((x - cx).pow(2) + (y - cy).pow(2)) as f64 > (n * n) as f64 {
                    continue;
                }
                all += 1;
                let known = spec
                    .cell_from_signed(x, y)
                    .and_then(|c| occ.state(c))
                    .is_some_and(|s| s != CellState::Unknown);
                unknown += usize::from(!known);
            }
        }
        unknown as f64 / all.max(1) as f64
    }

    /// What a line of sight to an object of the robot's memory may pass through
    /// ([`Sight::of`]).
    pub(super) fn sight_of(&self, obj: &ObjectInstance) -> Sight {
        Sight::of(self.memory.objects(), obj)
    }

    /// Whether the robot's map shows the object from `from` ([`Sight::seen_from`]).
    pub(super) fn sees(&self, from: Point2<f64>, sight: &Sight) -> bool {
        sight.seen_from(self.memory.occupancy(), from)
    }

    /// The cell to approach an object at: the nearest reachable cell within the stop
    /// distance of its centre that sees it ([`Self::sees`]), else the nearest
    /// reachable one; failing that, one within twice that, but only for an object
    /// with no navigable cell near it at all (a large one): navigable cells near it
    /// that the robot cannot reach mean it stands where the robot cannot go (behind a
    /// window, say).
    pub(super) fn object_goal_cell(&self, sight: &Sight) -> Option<Cell> {
        let spec = *self.nav.spec();
        let snap = cells_in(self.config.stop_distance_m, &spec);
        let reach = self.region()?;
        spec.cell_of(sight.centre()).and_then(|c| {
            nearest_navigable_where(reach, c, snap, |k| self.sees(spec.cell_center(k), sight))
                .or_else(|| self.nearest_reachable(c, snap))
                .or_else(|| {
                    nearest_navigable(self.nav, c, snap)
                        .is_none()
                        .then(|| self.nearest_reachable(c, 2 * snap))
                        .flatten()
                })
        })
    }

    /// The path length from the robot to the cell it would approach `obj` at
    /// ([`Self::object_goal_cell`]), metres; infinite when there is none or no way.
    pub(super) fn path_to_m(&self, obj: &ObjectInstance) -> f32 {
        match (
            self.start_cell(),
            self.object_goal_cell(&self.sight_of(obj)),
        ) {
            (Some(from), Some(to)) => distance_to_nearest_m(self.nav, from, &[to]),
            _ => f32::INFINITY,
        }
    }

    /// The robot's distance to the centre of `o` of its floor's memory, metres.
    pub(super) fn distance_to(&self, o: &ObjectInstance) -> f64 {
        (o.centroid_xy() - self.pose.position()).norm()
    }
}
