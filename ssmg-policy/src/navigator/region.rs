//! The robot's region: the navigable cell it plans from and what it can reach from
//! there, once per step; out of a sliver of the navigable map, the way to a larger
//! region over cells seen free.

use ssmg_map::{Cell, CellState, Grid};
use ssmg_plan::{escape_way, nearest_navigable, reachable_from};

use super::{Navigator, RecoveryDetail, RecoveryKind, cells_in};

/// Where the robot plans from, and what it can reach from there.
#[derive(Debug, Clone)]
pub(super) struct Reach {
    seed: Cell,
    cells: Grid<bool>,
}

/// How far from the robot its planning seed may be, metres.
const START_SEARCH_M: f64 = 0.5;

/// A region at least this large, square metres, is taken as the robot's own.
const MIN_REGION_M2: f64 = 1.0;

/// How far, metres, a way out of a sliver of the navigable map is searched for.
const ESCAPE_M: f64 = 2.0;

impl Navigator {
    /// The navigable cell the robot plans from (see [`Reach`]).
    pub(super) fn start_cell(&self) -> Option<Cell> {
        self.reach.as_ref().map(|r| r.seed)
    }

    /// The navigable cell nearest `cell` within `radius` cells that the robot can
    /// reach: a target's nearest navigable cell may lie in a pocket the inflation cut
    /// off (behind an object, in a corner), which A* would then fail to reach and the
    /// target be given up although cells around it are reachable.
    pub(super) fn nearest_reachable(&self, cell: Cell, radius: usize) -> Option<Cell> {
        nearest_navigable(self.reach()?, cell, radius)
    }

    /// The cells the robot can reach over `nav` (one flood fill per step, shared by
    /// the frontier filter and target snapping); `None` off the navigable mask.
    pub(super) fn reach(&self) -> Option<&Grid<bool>> {
        self.reach.as_ref().map(|r| &r.cells)
    }

    /// The seed and region the robot plans in: the nearest navigable cell within
    /// [`START_SEARCH_M`] and its region. When that region is smaller than
    /// [`MIN_REGION_M2`] (a sliver the inflation of nearby obstacles cut off around a
    /// robot that stopped between objects), planning inside it would give up every
    /// target at once; instead the shortest way over cells seen free to a larger
    /// region within [`ESCAPE_M`] joins the planning mask, and the robot plans from
    /// its own cell. With no such way, the sliver it is.
    pub(super) fn find_reach(&mut self) -> Option<Reach> {
        let spec = *self.nav.spec();
        let here = spec.cell_of(self.pose.position())?;
        let enough = (MIN_REGION_M2 / spec.resolution_m().powi(2)).ceil() as usize;
        let near =
            nearest_navigable(&self.nav, here, cells_in(START_SEARCH_M, &spec)).map(|seed| Reach {
                seed,
                cells: reachable_from(&self.nav, seed),
            });
        if near
            .as_ref()
            .is_some_and(|r| r.cells.data().iter().filter(|&&b| b).count() >= enough)
        {
            return near;
        }
        let Some(way) = self.escape(here, enough) else {
            return near;
        };
        for &i in &way {
            self.nav.data_mut()[i] = true;
        }
        self.recovery(
            RecoveryKind::Escaped,
            self.sub.target,
            RecoveryDetail::Sliver {
                way_cells: way.len(),
            },
        );
        let cells = reachable_from(&self.nav, here);
        Some(Reach { seed: here, cells })
    }

    /// The way out of a sliver from `from` (see [`escape_way`]) over navigable cells or
    /// cells seen free and not kept out after bumps.
    fn escape(&self, from: Cell, enough: usize) -> Option<Vec<usize>> {
        let occ = self.memory.occupancy();
        let spec = *self.nav.spec();
        let kept_out: std::collections::BTreeSet<usize> = self
            .sub
            .collisions
            .iter()
            .filter_map(|c| spec.cell_of(c.point_in_world).and_then(|c| spec.index(c)))
            .collect();
        let seen_free = |i: usize| {
            occ.state(spec.cell_at(i)) == Some(CellState::Free) && !kept_out.contains(&i)
        };
        escape_way(
            &self.nav,
            seen_free,
            from,
            cells_in(ESCAPE_M, &spec),
            enough,
        )
    }
}
