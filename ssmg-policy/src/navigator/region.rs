//! The robot's region: the navigable cell it plans from and what it can reach from
//! there, once per step; out of a sliver of the navigable map, the way to a larger
//! region over cells seen free; and, when the robot's own bumps box it in, taking them
//! back.

use std::cell::RefCell;

use nalgebra::Point2;
use ssmg_map::{Cell, CellState, Grid};
use ssmg_plan::{
    ReachUpdate, Reachable, coarsen, escape_way, nearest_navigable, nearest_navigable_where,
    recoarsen,
};

use super::{Navigator, RecoveryDetail, RecoveryKind, cells_in};

/// Where the robot plans from, and what it can reach from there.
#[derive(Debug, Clone)]
pub(super) struct Reach {
    seed: Cell,
    /// The region on the planning mask, kept from step to step where the mask
    /// changed (on many steps the robot turns or moves without changing it at all).
    region: Reachable,
    /// Whether the region holds at least [`MIN_REGION_M2`].
    large: bool,
    /// The planning mask coarsened for visit-order distances, with its factor, once a
    /// plan asked for it; kept up to date as the mask changes (a cache: a plan reads
    /// the region through a shared view).
    coarse: RefCell<Option<(usize, Grid<bool>)>>,
}

impl Reach {
    /// The region of `seed` on `nav`, from this one's (its buffers reused).
    pub(super) fn of(old: Option<Self>, nav: &Grid<bool>, seed: Cell, enough: usize) -> Self {
        let (region, coarse) = match old {
            Some(Self {
                mut region, coarse, ..
            }) => {
                let mut coarse = coarse.into_inner();
                match region.update(nav, seed) {
                    ReachUpdate::Same => {}
                    ReachUpdate::Resized => coarse = None,
                    _ => {
                        if let Some((factor, c)) = coarse.as_mut() {
                            recoarsen(nav, *factor, c, region.changed());
                        }
                    }
                }
                (region, coarse)
            }
            None => (Reachable::new(nav, seed), None),
        };
        Self {
            seed,
            large: region.count() >= enough,
            region,
            coarse: RefCell::new(coarse),
        }
    }

    /// The cell the robot plans from.
    pub(super) const fn seed(&self) -> Cell {
        self.seed
    }

    /// The cells the robot reaches.
    pub(super) fn cells(&self) -> &Grid<bool> {
        self.region.cells()
    }

    /// The planning mask coarsened by `factor`.
    pub(super) fn coarse(&self, factor: usize) -> Grid<bool> {
        let mut coarse = self.coarse.borrow_mut();
        let kept = coarse.take().filter(|(f, _)| *f == factor);
        let kept = kept.unwrap_or_else(|| (factor, coarsen(self.region.navigable(), factor)));
        coarse.insert(kept).1.clone()
    }
}

/// How far from the robot its planning seed may be, metres.
const START_SEARCH_M: f64 = 0.5;

/// A region at least this large, square metres, is taken as the robot's own.
const MIN_REGION_M2: f64 = 1.0;

/// How far, metres, a way out of a sliver of the navigable map is searched for.
const ESCAPE_M: f64 = 2.0;

/// How far from the robot, metres, its own bumps' evidence is taken back when it has
/// boxed itself in (as far as a way out of a sliver is searched for).
const CLEAR_CONTACTS_M: f64 = ESCAPE_M;

impl Navigator {
    /// The seed and region the robot plans in: the nearest navigable cell within
    /// [`START_SEARCH_M`] and its region. When that region is smaller than
    /// [`MIN_REGION_M2`] (a sliver the inflation of nearby obstacles cut off around a
    /// robot that stopped between objects), planning inside it would give up every
    /// target at once; instead the shortest way over cells seen free to a larger
    /// region within [`ESCAPE_M`] joins the planning mask, and the robot plans from
    /// its own cell. With no such way, the sliver it is.
    ///
    /// The seed must be one the robot can drive to in a straight line without touching
    /// a cell it bumped into or an occupied cell (see [`straight_way_is_clear`]).
    pub(super) fn find_reach(&mut self) -> Option<Reach> {
        let spec = *self.nav.spec();
        let here = spec.cell_of(self.pose.position())?;
        let enough = (MIN_REGION_M2 / spec.resolution_m().powi(2)).ceil() as usize;
        let from = self.pose.position();
        let occ = self.memory.occupancy();
        let r = occ.footprint().inscribed_radius_m();
        // What a straight way to the seed must keep clear of: points the robot bumped
        // into, and the centres of occupied cells near it (centres, as the navigable
        // mask measures clearance: a disc that touches a cell's corner is not blocked).
        let mut obstacles: Vec<Point2<f64>> = self.sub.keep_outs.points().collect();
        for cell in spec.cells_in_disc(from, START_SEARCH_M + r + spec.resolution_m()) {
            if occ.state(cell) == Some(CellState::Occupied) {
                obstacles.push(spec.cell_center(cell));
            }
        }
        // After bumps, the nearest navigable cell may lie beyond what the robot hit
        // (the kept-out disc covers the robot itself): driving at it would hit it again.
        let clear = |seed: Cell| straight_way_is_clear(from, spec.cell_center(seed), r, &obstacles);
        let old = self.reach.take();
        let near = nearest_navigable_where(&self.nav, here, cells_in(START_SEARCH_M, &spec), clear)
            .map(|seed| Reach::of(old, &self.nav, seed, enough));
        if near.as_ref().is_some_and(|r| r.large) {
            return near;
        }
        let Some(way) = self.escape(here, enough) else {
            // With no straight way to a start and no way out, plan from the nearest
            // cell as before: the progress check gives up what cannot be reached.
            return near.or_else(|| {
                nearest_navigable(&self.nav, here, cells_in(START_SEARCH_M, &spec))
                    .map(|seed| Reach::of(None, &self.nav, seed, enough))
            });
        };
        for &i in &way {
            self.nav.data_mut()[i] = true;
        }
        self.recovery(
            RecoveryKind::Escaped,
            self.sub.targets.current(),
            RecoveryDetail::Sliver {
                way_cells: way.len(),
            },
        );
        Some(Reach::of(near, &self.nav, here, enough))
    }

    /// The way out of a sliver from `from` (see [`escape_way`]) over navigable cells or
    /// cells seen free and not kept out after bumps.
    fn escape(&self, from: Cell, enough: usize) -> Option<Vec<usize>> {
        let occ = self.memory.occupancy();
        let spec = *self.nav.spec();
        let kept_out: std::collections::BTreeSet<usize> = self
            .sub
            .keep_outs
            .points()
            .filter_map(|p| spec.cell_of(p).and_then(|c| spec.index(c)))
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

    /// When nothing is left to reach (no frontier point, no node) while the robot's
    /// own bumps lie around it, they may be what shuts it in: after a few bumps in
    /// clutter the marked cells, inflated, close every way out, and the camera cannot
    /// clear them from within its blind distance of the floor. Takes back the contact
    /// evidence within [`CLEAR_CONTACTS_M`] (marks in the memory, this subtask's
    /// keep-outs) and builds the planning mask and the region again, once per place
    /// and subtask (see [`super::keepout::CLEARED_AGAIN_M`]). Returns whether anything was taken back.
    pub(super) fn clear_own_contacts(&mut self) -> bool {
        let here = self.pose.position();
        if !self.sub.keep_outs.may_clear_at(here) {
            return false;
        }
        let held = self.sub.keep_outs.release_near(here, CLEAR_CONTACTS_M);
        let marked = self
            .memory
            .occupancy_mut()
            .clear_contacts_near(here, CLEAR_CONTACTS_M);
        if marked + held == 0 {
            return false;
        }
        self.sub.keep_outs.cleared(here);
        self.replan_from_memory();
        self.recovery(
            RecoveryKind::ClearedContacts,
            self.sub.targets.current(),
            RecoveryDetail::Contacts {
                marked,
                held,
                within_m: CLEAR_CONTACTS_M,
            },
        );
        true
    }
}

/// Whether the robot's disc (radius `radius_m`) can slide straight from `from` to `to`
/// without its centre passing within `radius_m` of a point of `obstacles`. Points
/// already that close to `from` do not count (a robot touching an obstacle may still
/// move away from it).
fn straight_way_is_clear(
    from: Point2<f64>,
    to: Point2<f64>,
    radius_m: f64,
    obstacles: &[Point2<f64>],
) -> bool {
    !obstacles
        .iter()
        .any(|&p| (p - from).norm() >= radius_m && distance_to_segment(p, from, to) < radius_m)
}

/// Distance from `p` to the segment `a`-`b`.
fn distance_to_segment(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const R: f64 = 0.17;

    #[test]
    fn a_way_through_a_bumped_point_is_not_clear_and_one_away_from_it_is() {
        let from = Point2::new(0.0, 0.0);
        let bumped = [Point2::new(0.25, 0.0)];
        assert!(!straight_way_is_clear(
            from,
            Point2::new(0.5, 0.0),
            R,
            &bumped
        ));
        assert!(straight_way_is_clear(
            from,
            Point2::new(-0.4, 0.0),
            R,
            &bumped
        ));
        assert!(straight_way_is_clear(
            from,
            Point2::new(0.0, 0.45),
            R,
            &bumped
        ));
    }

    #[test]
    fn a_way_past_an_obstacle_under_the_robot_is_clear_and_one_across_a_wall_is_not() {
        let from = Point2::new(0.0, 0.0);
        // A cell centre under the robot's disc, and a wall of cell centres at x = 0.3.
        let mut obstacles = vec![Point2::new(-0.075, -0.025)];
        obstacles.extend((-10..=10).map(|k| Point2::new(0.325, f64::from(k) * 0.05)));
        assert!(!straight_way_is_clear(
            from,
            Point2::new(0.5, 0.0),
            R,
            &obstacles
        ));
        assert!(straight_way_is_clear(
            from,
            Point2::new(0.0, 0.4),
            R,
            &obstacles
        ));
        assert!(straight_way_is_clear(
            from,
            Point2::new(0.1, 0.0),
            R,
            &obstacles
        ));
    }

    proptest! {
        #[test]
        fn a_way_is_clear_exactly_when_no_point_beyond_the_disc_lies_within_a_radius_of_it(
            tx in -1.0f64..1.0, ty in -1.0f64..1.0,
            pts in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), 0..6),
        ) {
            let from = Point2::new(0.0, 0.0);
            let to = Point2::new(tx, ty);
            let held: Vec<Point2<f64>> = pts.iter().map(|&(x, y)| Point2::new(x, y)).collect();
            let clear = straight_way_is_clear(from, to, R, &held);
            // Brute force: the disc at fine steps along the segment.
            let n = 400;
            let hit = held.iter().any(|&p| {
                (p - from).norm() >= R
                    && (0..=n).any(|k| (p - (from + (to - from) * (f64::from(k) / f64::from(n)))).norm() < R - 1e-3)
            });
            let graze = held.iter().any(|&p| ((p - from).norm() - R).abs() < 1e-3
                || (distance_to_segment(p, from, to) - R).abs() < 1e-3);
            if !graze {
                prop_assert_eq!(clear, !hit);
            }
        }
    }
}
