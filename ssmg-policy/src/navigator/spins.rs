//! Spins in place: the turns of a spin still to send, and where spins were made in
//! this subtask. Retrieval starts a first look around, exploring spins once where a
//! frontier reached is still a frontier, revisiting spins at each junction, and the
//! waypoint stage calls a spin off; the dispatch sends the turns before any stage
//! decides.

use nalgebra::Point2;

/// A spin is not made again within this distance of one made in the subtask.
pub(super) const SPUN_NEAR_M: f64 = 1.0;

/// The turns of the spin under way, and where spins were made.
#[derive(Debug, Clone, Default)]
pub(super) struct Spins {
    pending: u32,
    made_at: Vec<Point2<f64>>,
}

impl Spins {
    /// A spin of `turns` turns at `here`, all of them from the next step on.
    pub(super) fn queue(&mut self, here: Point2<f64>, turns: u32) {
        self.made_at.push(here);
        self.pending = turns;
    }

    /// A spin of `turns` turns at `here` whose first turn the caller sends now.
    pub(super) fn begin(&mut self, here: Point2<f64>, turns: u32) {
        self.queue(here, turns.saturating_sub(1));
    }

    /// [`Self::begin`] unless a spin was made within [`SPUN_NEAR_M`] of `here` (or
    /// `here` is not a place); whether it began.
    pub(super) fn begin_unless_near(&mut self, here: Point2<f64>, turns: u32) -> bool {
        if !here.x.is_finite() || self.made_at.iter().any(|p| (p - here).norm() < SPUN_NEAR_M) {
            return false;
        }
        self.begin(here, turns);
        true
    }

    /// Whether a turn of the spin is due; counts it as sent.
    pub(super) const fn take_turn(&mut self) -> bool {
        if self.pending == 0 {
            return false;
        }
        self.pending -= 1;
        true
    }

    /// Calls the spin under way off (the robot heads for an object now).
    pub(super) const fn call_off(&mut self) {
        self.pending = 0;
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn turns_taken(s: &mut Spins) -> u32 {
        let mut n = 0;
        while s.take_turn() {
            n += 1;
        }
        n
    }

    #[test]
    fn a_spin_begun_here_leaves_one_turn_fewer_than_a_queued_one() {
        let mut s = Spins::default();
        s.queue(Point2::origin(), 12);
        assert_eq!(turns_taken(&mut s), 12);
        s.begin(Point2::new(5.0, 0.0), 12);
        assert_eq!(turns_taken(&mut s), 11);
        s.begin(Point2::new(9.0, 0.0), 0);
        assert_eq!(turns_taken(&mut s), 0);
    }

    #[test]
    fn no_spin_is_begun_near_one_made_or_nowhere() {
        let mut s = Spins::default();
        s.queue(Point2::origin(), 3);
        s.call_off();
        assert!(!s.take_turn());
        assert!(!s.begin_unless_near(Point2::new(SPUN_NEAR_M * 0.9, 0.0), 3));
        assert!(!s.begin_unless_near(Point2::new(f64::NAN, 0.0), 3));
        assert!(!s.take_turn());
        assert!(s.begin_unless_near(Point2::new(SPUN_NEAR_M, 0.0), 3));
        assert_eq!(turns_taken(&mut s), 2);
    }

    proptest! {
        /// A spin allowed at a place means no spin was made within a metre of it, and
        /// after it one is made there.
        #[test]
        fn a_spin_begins_exactly_where_none_was_made_near(
            places in prop::collection::vec((-5.0f64..5.0, -5.0f64..5.0), 1..40),
        ) {
            let mut s = Spins::default();
            let mut made: Vec<Point2<f64>> = Vec::new();
            for (x, y) in places {
                let p = Point2::new(x, y);
                let far = made.iter().all(|q| (q - p).norm() >= SPUN_NEAR_M);
                prop_assert_eq!(s.begin_unless_near(p, 4), far);
                if far {
                    made.push(p);
                    prop_assert_eq!(turns_taken(&mut s), 3);
                }
                prop_assert_eq!(&s.made_at, &made);
            }
        }
    }
}
