//! Lines of sight on the flat map: whether the robot, or another object, sees an
//! object past the walls. Retrieval (the objects shown around a candidate) and the
//! waypoint stage (a stop waits for the target in view) both ask it.

use nalgebra::Point2;
use ssmg_map::{Aabb3, CellState, ObjectInstance, ObjectMap, OccupancyGrid};

/// An object's centre and the boxes a line of sight to it may pass through, as
/// `[min_x, min_y, max_x, max_y]` in metres ([`Sight::of`]).
#[derive(Debug, Clone)]
pub(super) struct Sight {
    centre: Point2<f64>,
    exempt: Vec<[f64; 4]>,
}

impl Sight {
    /// What a line of sight to `obj` may pass through: its own box and those of the
    /// objects of `objects` it touches (the desk a printer stands on), each grown by
    /// [`SIGHT_MARGIN_M`]. The map is flat: a desk's cells are as occupied as a
    /// wall's, but a desk is in the object map and a wall is not.
    pub(super) fn of(objects: &ObjectMap, obj: &ObjectInstance) -> Self {
        let own = grown(&obj.aabb());
        let mut exempt = vec![own];
        exempt.extend(
            objects
                .iter()
                .filter(|o| o.id() != obj.id())
                .map(|o| grown(&o.aabb()))
                .filter(|b| overlaps(b, &own)),
        );
        Self {
            centre: obj.centroid_xy(),
            exempt,
        }
    }

    /// The object's centre on the floor plane, metres.
    pub(super) const fn centre(&self) -> Point2<f64> {
        self.centre
    }

    /// The sight with `obj`'s box passable too: a line from one object to another
    /// starts inside the first.
    pub(super) fn and_from(mut self, obj: &ObjectInstance) -> Self {
        self.exempt.push(grown(&obj.aabb()));
        self
    }

    /// Whether the straight line from `from` to the object's centre crosses no cell
    /// `occupancy` holds occupied outside the boxes the sight may pass through: from
    /// the far side of a wall an object can be within the stop distance and straight
    /// ahead, yet out of sight.
    pub(super) fn seen_from(&self, occupancy: &OccupancyGrid, from: Point2<f64>) -> bool {
        let step = occupancy.spec().resolution_m() / 2.0;
        let to = self.centre;
        let n = ((to - from).norm() / step).ceil() as usize;
        (0..=n).all(|k| {
            let p = from + (to - from) * (k as f64 / n.max(1) as f64);
            self.exempt
                .iter()
                .any(|b| p.x >= b[0] && p.x <= b[2] && p.y >= b[1] && p.y <= b[3])
                || occupancy.state_at(p) != Some(CellState::Occupied)
        })
    }
}

/// A box's footprint grown by [`SIGHT_MARGIN_M`], `[min_x, min_y, max_x, max_y]`.
fn grown(b: &Aabb3) -> [f64; 4] {
    let m = SIGHT_MARGIN_M;
    [
        f64::from(b.min.x) - m,
        f64::from(b.min.y) - m,
        f64::from(b.max.x) + m,
        f64::from(b.max.y) + m,
    ]
}

fn overlaps(a: &[f64; 4], b: &[f64; 4]) -> bool {
    a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
}

/// How far around an object's box, and those of the objects it touches, a line of
/// sight may cross occupied cells, metres: the map marks an object's cells a little
/// beyond the points seen of it.
const SIGHT_MARGIN_M: f64 = 0.15;
