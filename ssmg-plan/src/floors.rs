//! Distances in a building of several floors: within a floor on its own map, between
//! floors through links (stairs, lifts) whose traversal counts as a path length.
//!
//! The floor graph's nodes are the links' two ends. A distance from one place to
//! another is the shortest chain `place → end → (link) → end → … → place`, where every
//! leg on a floor is measured by the caller's within-floor distance (a geodesic on that
//! floor's map, usually) and every link adds its `cost_m`.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::{DistanceMatrix, PlanError};

/// A place on one floor, in that floor's own frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FloorPoint {
    /// The floor's index.
    pub floor: usize,
    /// The place, metres in the floor's frame.
    pub point_in_floor: Point2<f64>,
}

impl FloorPoint {
    /// `point_in_floor` on `floor`.
    pub const fn new(floor: usize, point_in_floor: Point2<f64>) -> Self {
        Self {
            floor,
            point_in_floor,
        }
    }
}

/// A way between two floors: its two ends and the path length its traversal counts as.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FloorLink {
    /// One end.
    pub a: FloorPoint,
    /// The other end, on another floor.
    pub b: FloorPoint,
    /// The path length a traversal (either way) counts as, metres.
    pub cost_m: f64,
}

impl FloorLink {
    /// The end on `floor`, if the link has one there.
    pub fn end_on(&self, floor: usize) -> Option<FloorPoint> {
        if self.a.floor == floor {
            Some(self.a)
        } else if self.b.floor == floor {
            Some(self.b)
        } else {
            None
        }
    }
}

/// The shortest way between two places of a building.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorRoute {
    /// Its length, metres: the legs on floors plus the links' costs.
    pub distance_m: f64,
    /// The links it takes, in order, each with the end it enters by (`false`: by `a`,
    /// leaving by `b`; `true`: by `b`, leaving by `a`). Empty when it stays on a floor.
    pub links: Vec<(usize, bool)>,
}

/// The floors of a building and the links between them, validated.
///
/// Use [`FloorGraph::route`] for the distance from one place to another, with the
/// within-floor distance supplied by the caller (a geodesic on that floor's map); on a
/// single floor with no links it is that distance.
///
/// ```
/// use nalgebra::Point2;
/// use ssmg_plan::{FloorGraph, FloorLink, FloorPoint};
/// let stairs = FloorLink {
///     a: FloorPoint::new(0, Point2::new(10.0, 0.0)),
///     b: FloorPoint::new(1, Point2::new(0.0, 0.0)),
///     cost_m: 5.0,
/// };
/// let building = FloorGraph::new(2, vec![stairs])?;
/// // Straight lines stand in for each floor's geodesic here.
/// let route = building
///     .route(
///         FloorPoint::new(0, Point2::new(0.0, 0.0)),
///         FloorPoint::new(1, Point2::new(0.0, 3.0)),
///         |_, p, q| Some((p - q).norm()),
///     )
///     .expect("linked");
/// assert_eq!(route.distance_m, 10.0 + 5.0 + 3.0);
/// assert_eq!(route.links, vec![(0, false)]);
/// # Ok::<(), ssmg_plan::PlanError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawFloorGraph")]
pub struct FloorGraph {
    floors: usize,
    links: Vec<FloorLink>,
}

// What a saved floor graph reads as before `FloorGraph::new` validates it.
#[derive(Deserialize)]
struct RawFloorGraph {
    floors: usize,
    links: Vec<FloorLink>,
}

impl TryFrom<RawFloorGraph> for FloorGraph {
    type Error = PlanError;
    fn try_from(raw: RawFloorGraph) -> Result<Self, PlanError> {
        Self::new(raw.floors, raw.links)
    }
}

impl FloorGraph {
    /// A building of `floors` floors: every link must join two different floors that
    /// exist, at finite points, with a finite cost of at least zero.
    pub fn new(floors: usize, links: Vec<FloorLink>) -> Result<Self, PlanError> {
        if floors == 0 {
            return Err(PlanError::invalid(
                "floors",
                "a building has at least one floor",
            ));
        }
        for (i, l) in links.iter().enumerate() {
            for end in [l.a, l.b] {
                if end.floor >= floors {
                    return Err(PlanError::invalid(
                        "link",
                        format!(
                            "link {i} joins floor {}, and there are {floors} floors",
                            end.floor
                        ),
                    ));
                }
                if !(end.point_in_floor.x.is_finite() && end.point_in_floor.y.is_finite()) {
                    return Err(PlanError::invalid(
                        "link",
                        format!("link {i} has an end that is not a finite point"),
                    ));
                }
            }
            if l.a.floor == l.b.floor {
                return Err(PlanError::invalid(
                    "link",
                    format!("link {i} joins floor {} to itself", l.a.floor),
                ));
            }
            if !(l.cost_m.is_finite() && l.cost_m >= 0.0) {
                return Err(PlanError::invalid(
                    "link",
                    format!("link {i} costs {} m", l.cost_m),
                ));
            }
        }
        Ok(Self { floors, links })
    }

    /// A building of one floor.
    pub fn single() -> Self {
        Self {
            floors: 1,
            links: Vec::new(),
        }
    }

    /// How many floors.
    pub fn floors(&self) -> usize {
        self.floors
    }

    /// The links.
    pub fn links(&self) -> &[FloorLink] {
        &self.links
    }

    /// The floors one can get to from `floor` through links, `floor` first, then in
    /// order of the fewest links taken (ties by index).
    pub fn floors_from(&self, floor: usize) -> Vec<usize> {
        if floor >= self.floors {
            return Vec::new();
        }
        let mut seen = vec![false; self.floors];
        seen[floor] = true;
        let mut order = vec![floor];
        let mut k = 0;
        while k < order.len() {
            let f = order[k];
            k += 1;
            let mut next: Vec<usize> = self
                .links
                .iter()
                .filter_map(|l| {
                    if l.a.floor == f {
                        Some(l.b.floor)
                    } else if l.b.floor == f {
                        Some(l.a.floor)
                    } else {
                        None
                    }
                })
                .filter(|&g| !seen[g])
                .collect();
            next.sort_unstable();
            next.dedup();
            for g in next {
                seen[g] = true;
                order.push(g);
            }
        }
        order
    }

    /// Whether every floor can be got to from every other through links (ignoring
    /// whether the links' ends are joined on their floors).
    pub fn is_connected(&self) -> bool {
        self.floors_from(0).len() == self.floors
    }

    /// The shortest way from `from` to `to`: `within(floor, p, q)` is the distance
    /// from `p` to `q` on `floor` (`None` where there is no way); each link adds its
    /// cost. `None` when no chain of legs and links joins them.
    ///
    /// `within` is asked once for each pair of places on one floor among `from`, `to`
    /// and the links' ends, so a caller with distance fields from the links' ends
    /// answers most of them by lookup.
    pub fn route(
        &self,
        from: FloorPoint,
        to: FloorPoint,
        mut within: impl FnMut(usize, Point2<f64>, Point2<f64>) -> Option<f64>,
    ) -> Option<FloorRoute> {
        if from.floor >= self.floors || to.floor >= self.floors {
            return None;
        }
        // Nodes: 0 = from, 1 = to, then link i's `a` at 2 + 2i and `b` at 3 + 2i.
        let mut nodes = vec![from, to];
        for l in &self.links {
            nodes.push(l.a);
            nodes.push(l.b);
        }
        let n = nodes.len();
        let mut dist = vec![f64::INFINITY; n];
        // How each node was reached: the previous node and whether by a link.
        let mut prev: Vec<Option<usize>> = vec![None; n];
        let mut done = vec![false; n];
        // Within-floor legs are asked lazily and remembered (symmetric).
        let mut leg: Vec<Option<Option<f64>>> = vec![None; n * n];
        dist[0] = 0.0;
        let mut heap = BinaryHeap::from([Entry(0.0, 0)]);
        while let Some(Entry(d, u)) = heap.pop() {
            if done[u] {
                continue;
            }
            done[u] = true;
            if u == 1 {
                break;
            }
            let mut relax = |v: usize, w: f64, dist: &mut [f64], heap: &mut BinaryHeap<Entry>| {
                let nd = d + w;
                if nd < dist[v] {
                    dist[v] = nd;
                    prev[v] = Some(u);
                    heap.push(Entry(nd, v));
                }
            };
            // The link's other end.
            if u >= 2 {
                let l = &self.links[(u - 2) / 2];
                relax(u ^ 1, l.cost_m, &mut dist, &mut heap);
            }
            // Legs on this floor.
            for v in 1..n {
                if v == u || done[v] || nodes[v].floor != nodes[u].floor {
                    continue;
                }
                let key = u.min(v) * n + u.max(v);
                let w = *leg[key].get_or_insert_with(|| {
                    within(
                        nodes[u].floor,
                        nodes[u].point_in_floor,
                        nodes[v].point_in_floor,
                    )
                    .filter(|w| w.is_finite() && *w >= 0.0)
                });
                if let Some(w) = w {
                    relax(v, w, &mut dist, &mut heap);
                }
            }
        }
        if !dist[1].is_finite() {
            return None;
        }
        let mut links = Vec::new();
        let mut v = 1;
        while let Some(u) = prev[v] {
            // A step between the two ends of one link is a traversal.
            if u >= 2 && v >= 2 && u ^ 1 == v {
                links.push(((u - 2) / 2, u % 2 == 1));
            }
            v = u;
        }
        links.reverse();
        Some(FloorRoute {
            distance_m: dist[1],
            links,
        })
    }

    /// Distances between every pair of `points`, anywhere in the building, for a
    /// visit order over places on several floors: within a floor the caller's
    /// distances, between floors the legs to and from links' ends plus the links'
    /// costs, whichever chain is shortest (a way through another floor may beat one
    /// on the floor itself).
    ///
    /// `within(floor, places)` gives the distances on `floor` between `places`: the
    /// `points` on that floor (in their order) followed by the ends of links there
    /// (in link order, `a` before `b`); it is called once per floor that has any,
    /// so a caller runs one batch of searches per floor
    /// ([`crate::geodesic_matrix`]). A matrix of another size counts as no way on
    /// that floor. A place whose distance to itself is `None` (off its floor's map)
    /// and a point on a floor that does not exist reach nothing.
    ///
    /// ```
    /// use nalgebra::Point2;
    /// use ssmg_plan::{FloorGraph, FloorLink, FloorPoint, euclidean_matrix};
    /// let stairs = FloorLink {
    ///     a: FloorPoint::new(0, Point2::new(10.0, 0.0)),
    ///     b: FloorPoint::new(1, Point2::new(0.0, 0.0)),
    ///     cost_m: 5.0,
    /// };
    /// let building = FloorGraph::new(2, vec![stairs])?;
    /// let points = [
    ///     FloorPoint::new(0, Point2::new(0.0, 0.0)),
    ///     FloorPoint::new(0, Point2::new(4.0, 0.0)),
    ///     FloorPoint::new(1, Point2::new(0.0, 3.0)),
    /// ];
    /// // Straight lines stand in for each floor's geodesics here.
    /// let m = building.distance_matrix(&points, |_, places| {
    ///     euclidean_matrix(places)
    ///         .into_iter()
    ///         .map(|row| row.into_iter().map(Some).collect())
    ///         .collect()
    /// });
    /// assert_eq!(m.get(0, 1), Some(4.0));
    /// assert_eq!(m.get(1, 2), Some(6.0 + 5.0 + 3.0));
    /// # Ok::<(), ssmg_plan::PlanError>(())
    /// ```
    pub fn distance_matrix(
        &self,
        points: &[FloorPoint],
        mut within: impl FnMut(usize, &[Point2<f64>]) -> Vec<Vec<Option<f64>>>,
    ) -> DistanceMatrix {
        // Nodes: the points, then link i's `a` at p + 2i and `b` at p + 2i + 1.
        let p = points.len();
        let mut nodes: Vec<FloorPoint> = points.to_vec();
        for l in &self.links {
            nodes.push(l.a);
            nodes.push(l.b);
        }
        let n = nodes.len();
        let mut edges: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        for (i, _) in self.links.iter().enumerate() {
            let (a, b) = (p + 2 * i, p + 2 * i + 1);
            edges[a].push((b, self.links[i].cost_m));
            edges[b].push((a, self.links[i].cost_m));
        }
        // Whether a node is a place of its floor's map (its own distance is known).
        let mut on_map = vec![false; n];
        for floor in 0..self.floors {
            let on: Vec<usize> = (0..n).filter(|&k| nodes[k].floor == floor).collect();
            if on.is_empty() {
                continue;
            }
            let places: Vec<Point2<f64>> = on.iter().map(|&k| nodes[k].point_in_floor).collect();
            let m = within(floor, &places);
            if m.len() != on.len() || m.iter().any(|row| row.len() != on.len()) {
                continue;
            }
            for (a, row) in on.iter().zip(&m) {
                for (b, d) in on.iter().zip(row) {
                    let Some(d) = d.filter(|d| d.is_finite() && *d >= 0.0) else {
                        continue;
                    };
                    if a == b {
                        on_map[*a] = true;
                    } else {
                        edges[*a].push((*b, d));
                    }
                }
            }
        }
        let rows: Vec<Vec<Option<f64>>> = (0..p)
            .map(|s| {
                let mut dist = vec![f64::INFINITY; n];
                if on_map[s] {
                    dist[s] = 0.0;
                }
                let mut heap = BinaryHeap::from([Entry(0.0, s)]);
                let mut done = vec![false; n];
                while let Some(Entry(d, u)) = heap.pop() {
                    if done[u] || !dist[u].is_finite() {
                        continue;
                    }
                    done[u] = true;
                    for &(v, w) in &edges[u] {
                        if d + w < dist[v] {
                            dist[v] = d + w;
                            heap.push(Entry(d + w, v));
                        }
                    }
                }
                dist[..p]
                    .iter()
                    .map(|d| d.is_finite().then_some(*d))
                    .collect()
            })
            .collect();
        DistanceMatrix::from_rows(&rows)
    }

    /// The lower bound on any way from `from` to `to` that straight lines give: on
    /// one floor the straight line, else the cheapest chain of straight legs and
    /// links. Every [`FloorGraph::route`] whose within-floor distances are at least the
    /// straight line is at least this long.
    pub fn straight_line_bound(&self, from: FloorPoint, to: FloorPoint) -> Option<f64> {
        self.route(from, to, |_, p, q| Some((p - q).norm()))
            .map(|r| r.distance_m)
    }
}

#[derive(PartialEq)]
struct Entry(f64, usize);

impl Eq for Entry {}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Entry {
    // A min-heap on the distance, ties by node.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

#[cfg(test)]
// The distances compared are sums of small whole and half numbers: exact in f64.
#[allow(clippy::float_cmp)]
mod tests {
    use super::*;

    fn fp(floor: usize, x: f64, y: f64) -> FloorPoint {
        FloorPoint::new(floor, Point2::new(x, y))
    }

    // The shape `FloorGraph::route` asks for: a floor distance may be missing.
    #[allow(clippy::unnecessary_wraps)]
    fn straight(_: usize, p: Point2<f64>, q: Point2<f64>) -> Option<f64> {
        Some((p - q).norm())
    }

    #[test]
    fn links_to_missing_or_the_same_floor_and_bad_costs_are_refused() {
        let ok = FloorLink {
            a: fp(0, 0.0, 0.0),
            b: fp(1, 0.0, 0.0),
            cost_m: 1.0,
        };
        assert!(FloorGraph::new(2, vec![ok]).is_ok());
        assert!(FloorGraph::new(0, vec![]).is_err());
        for bad in [
            FloorLink {
                b: fp(2, 0.0, 0.0),
                ..ok
            },
            FloorLink {
                b: fp(0, 1.0, 0.0),
                ..ok
            },
            FloorLink { cost_m: -1.0, ..ok },
            FloorLink {
                cost_m: f64::NAN,
                ..ok
            },
            FloorLink {
                a: fp(0, f64::INFINITY, 0.0),
                ..ok
            },
        ] {
            let e = FloorGraph::new(2, vec![bad]).unwrap_err();
            assert!(e.to_string().contains("link 0"), "{e}");
        }
    }

    #[test]
    fn the_cheaper_of_two_links_is_taken_and_named() {
        let g = FloorGraph::new(
            2,
            vec![
                FloorLink {
                    a: fp(0, 10.0, 0.0),
                    b: fp(1, 10.0, 0.0),
                    cost_m: 4.0,
                },
                FloorLink {
                    a: fp(0, 2.0, 0.0),
                    b: fp(1, 2.0, 0.0),
                    cost_m: 20.0,
                },
            ],
        )
        .unwrap();
        let r = g.route(fp(0, 0.0, 0.0), fp(1, 0.0, 0.0), straight).unwrap();
        // Stairs far away: 10 + 4 + 10 = 24; the slow lift near: 2 + 20 + 2 = 24 too,
        // so move the target toward the stairs.
        let r2 = g.route(fp(0, 0.0, 0.0), fp(1, 8.0, 0.0), straight).unwrap();
        assert_eq!(r.distance_m, 24.0);
        assert_eq!(r2.distance_m, 16.0);
        assert_eq!(r2.links, vec![(0, false)]);
        // Back the other way it enters by `b`.
        let back = g.route(fp(1, 8.0, 0.0), fp(0, 0.0, 0.0), straight).unwrap();
        assert_eq!(back.links, vec![(0, true)]);
    }

    #[test]
    fn a_floor_split_in_two_is_crossed_through_another_floor() {
        // Floor 0's two halves are not joined on it (x < 5 and x > 5).
        let within = |f: usize, p: Point2<f64>, q: Point2<f64>| {
            (f != 0 || (p.x < 5.0) == (q.x < 5.0)).then(|| (p - q).norm())
        };
        let g = FloorGraph::new(
            2,
            vec![
                FloorLink {
                    a: fp(0, 0.0, 0.0),
                    b: fp(1, 0.0, 0.0),
                    cost_m: 1.0,
                },
                FloorLink {
                    a: fp(0, 10.0, 0.0),
                    b: fp(1, 10.0, 0.0),
                    cost_m: 1.0,
                },
            ],
        )
        .unwrap();
        let r = g.route(fp(0, 1.0, 0.0), fp(0, 9.0, 0.0), within).unwrap();
        assert_eq!(r.distance_m, 1.0 + 1.0 + 10.0 + 1.0 + 1.0);
        assert_eq!(r.links, vec![(0, false), (1, true)]);
        // Without floor 1 there is no way.
        let only_floor_0 = |f: usize, p: Point2<f64>, q: Point2<f64>| {
            (f == 0).then_some(()).and_then(|()| within(f, p, q))
        };
        assert!(
            g.route(fp(0, 1.0, 0.0), fp(0, 9.0, 0.0), only_floor_0)
                .is_none()
        );
    }

    #[test]
    fn a_distance_matrix_goes_through_links_and_refuses_bad_floor_answers() {
        let g = FloorGraph::new(
            2,
            vec![FloorLink {
                a: fp(0, 10.0, 0.0),
                b: fp(1, 0.0, 0.0),
                cost_m: 5.0,
            }],
        )
        .unwrap();
        let points = [
            fp(0, 0.0, 0.0),
            fp(1, 0.0, 3.0),
            fp(1, 4.0, 3.0),
            fp(7, 0.0, 0.0),
        ];
        let lines = |_: usize, places: &[Point2<f64>]| -> Vec<Vec<Option<f64>>> {
            crate::euclidean_matrix(places)
                .into_iter()
                .map(|row| row.into_iter().map(Some).collect())
                .collect()
        };
        let m = g.distance_matrix(&points, lines);
        assert_eq!(m.get(0, 1), Some(10.0 + 5.0 + 3.0));
        assert_eq!(m.get(1, 0), m.get(0, 1));
        assert_eq!(m.get(1, 2), Some(4.0));
        assert_eq!(m.get(0, 0), Some(0.0));
        // A floor that does not exist reaches nothing, not even itself.
        assert!((0..4).all(|j| m.get(3, j).is_none() && m.get(j, 3).is_none()));
        // A floor whose answer has the wrong size has no ways: floor 1 is cut off.
        let m = g.distance_matrix(
            &points,
            |f, places| {
                if f == 1 { Vec::new() } else { lines(f, places) }
            },
        );
        assert_eq!(m.get(0, 0), Some(0.0));
        assert!(m.get(0, 1).is_none() && m.get(1, 2).is_none() && m.get(1, 1).is_none());
        // Negative and NaN legs are no ways either.
        let m = g.distance_matrix(&points, |f, places| {
            let mut d = lines(f, places);
            for row in &mut d {
                for v in row.iter_mut().filter(|v| **v != Some(0.0)) {
                    *v = Some(if f == 0 { -1.0 } else { f64::NAN });
                }
            }
            d
        });
        assert!(m.get(0, 1).is_none() && m.get(1, 2).is_none());
    }

    #[test]
    fn floors_from_go_by_links_taken_and_tell_a_disconnected_building() {
        let l = |a: usize, b: usize| FloorLink {
            a: fp(a, 0.0, 0.0),
            b: fp(b, 0.0, 0.0),
            cost_m: 1.0,
        };
        let g = FloorGraph::new(4, vec![l(0, 2), l(2, 1), l(0, 3)]).unwrap();
        assert_eq!(g.floors_from(1), vec![1, 2, 0, 3]);
        assert!(g.is_connected());
        let g = FloorGraph::new(3, vec![l(0, 2)]).unwrap();
        assert!(!g.is_connected());
        assert_eq!(g.floors_from(1), vec![1]);
        assert!(g.floors_from(7).is_empty());
        assert!(FloorGraph::single().is_connected());
    }

    #[test]
    fn on_one_floor_without_links_the_route_is_the_floor_distance() {
        let r = FloorGraph::single()
            .route(fp(0, 0.0, 0.0), fp(0, 3.0, 4.0), straight)
            .unwrap();
        assert_eq!(r.distance_m, 5.0);
        assert!(r.links.is_empty());
        assert!(
            FloorGraph::single()
                .route(fp(0, 0.0, 0.0), fp(1, 0.0, 0.0), straight)
                .is_none()
        );
    }

    mod brute_force {
        use proptest::prelude::*;
        use ssmg_map::{Grid, GridSpec};

        use super::super::*;
        use crate::distance_field_m;
        use crate::grid_search::for_each_neighbour;

        /// A link as drawn: floor and cell index of each end, and its cost.
        type RawLink = (usize, usize, usize, usize, f64);

        /// Floors of random navigable cells, links between random navigable cells.
        fn building() -> impl Strategy<Value = (Vec<Grid<bool>>, Vec<RawLink>)> {
            (2usize..=3)
                .prop_flat_map(|floors| {
                    (
                        proptest::collection::vec(
                            proptest::collection::vec(proptest::bool::weighted(0.75), 64),
                            floors,
                        ),
                        proptest::collection::vec(
                            (0..floors, 0usize..64, 0..floors, 0usize..64, 0.0f64..3.0),
                            0..4,
                        ),
                    )
                })
                .prop_map(|(cells, links)| {
                    let spec = GridSpec::new(0.5, [0.0, 0.0], 8, 8).unwrap();
                    let grids = cells
                        .into_iter()
                        .map(|c| Grid::from_vec(spec, c).unwrap())
                        .collect();
                    (grids, links)
                })
        }

        /// The centre of cell `i` of `floor`.
        fn at_cell(spec: &GridSpec, floor: usize, i: usize) -> FloorPoint {
            FloorPoint::new(floor, spec.cell_center(spec.cell_at(i)))
        }

        /// The drawn links that join open cells of two different floors.
        fn links_between_open_cells(grids: &[Grid<bool>], raw: &[RawLink]) -> Vec<FloorLink> {
            let spec = *grids[0].spec();
            raw.iter()
                .filter(|(fa, ia, fb, ib, _)| {
                    fa != fb && grids[*fa].data()[*ia] && grids[*fb].data()[*ib]
                })
                .map(|&(fa, ia, fb, ib, c)| FloorLink {
                    a: at_cell(&spec, fa, ia),
                    b: at_cell(&spec, fb, ib),
                    cost_m: c,
                })
                .collect()
        }

        /// One Dijkstra over every cell of every floor, links as edges.
        fn brute(
            grids: &[Grid<bool>],
            links: &[FloorLink],
            from: (usize, usize),
            to: (usize, usize),
        ) -> Option<f64> {
            let spec = *grids[0].spec();
            let n = spec.len();
            let total = n * grids.len();
            let mut dist = vec![f64::INFINITY; total];
            let mut done = vec![false; total];
            if !grids[from.0].data()[from.1] {
                return None;
            }
            dist[from.0 * n + from.1] = 0.0;
            while let Some(u) = (0..total)
                .filter(|&u| !done[u] && dist[u].is_finite())
                .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
            {
                done[u] = true;
                let (f, i) = (u / n, u % n);
                for_each_neighbour(&grids[f], i, |j, c| {
                    let nd = dist[u] + f64::from(c * 0.5f32);
                    if nd < dist[f * n + j] {
                        dist[f * n + j] = nd;
                    }
                });
                for l in links {
                    for (p, q) in [(l.a, l.b), (l.b, l.a)] {
                        let pi = spec.index(spec.cell_of(p.point_in_floor).unwrap()).unwrap();
                        if p.floor == f && pi == i {
                            let qi = spec.index(spec.cell_of(q.point_in_floor).unwrap()).unwrap();
                            let v = q.floor * n + qi;
                            if grids[q.floor].data()[qi] && dist[u] + l.cost_m < dist[v] {
                                dist[v] = dist[u] + l.cost_m;
                            }
                        }
                    }
                }
            }
            let d = dist[to.0 * n + to.1];
            d.is_finite().then_some(d)
        }

        proptest! {
            #[test]
            fn routes_equal_one_search_over_every_cell_and_are_never_below_straight_lines(
                (grids, raw) in building(),
                from in (0usize..3, 0usize..64),
                to in (0usize..3, 0usize..64),
            ) {
                let floors = grids.len();
                let spec = *grids[0].spec();
                let at = |f: usize, i: usize| at_cell(&spec, f, i);
                let links = links_between_open_cells(&grids, &raw);
                let g = FloorGraph::new(floors, links.clone()).unwrap();
                let (from, to) = ((from.0 % floors, from.1), (to.0 % floors, to.1));
                let within = |f: usize, p: Point2<f64>, q: Point2<f64>| {
                    let field = distance_field_m(&grids[f], spec.cell_of(p)?);
                    let d = field[spec.index(spec.cell_of(q)?)?];
                    d.is_finite().then_some(f64::from(d))
                };
                let (a, b) = (at(from.0, from.1), at(to.0, to.1));
                let route = g.route(a, b, within).map(|r| r.distance_m);
                let expected = brute(&grids, &links, from, to);
                prop_assert_eq!(route.is_some(), expected.is_some(), "{:?} {:?}", route, expected);
                if let (Some(r), Some(e)) = (route, expected) {
                    prop_assert!((r - e).abs() < 1e-3, "{} {}", r, e);
                    let bound = g.straight_line_bound(a, b).unwrap();
                    prop_assert!(r >= bound - 1e-6, "{} below {}", r, bound);
                }
            }

            #[test]
            fn a_building_distance_matrix_equals_one_search_over_every_cell(
                (grids, raw) in building(),
                picks in proptest::collection::vec((0usize..3, 0usize..64), 1..6),
            ) {
                let floors = grids.len();
                let spec = *grids[0].spec();
                let at = |f: usize, i: usize| at_cell(&spec, f, i);
                let links = links_between_open_cells(&grids, &raw);
                let g = FloorGraph::new(floors, links.clone()).unwrap();
                let picks: Vec<(usize, usize)> = picks.iter().map(|&(f, i)| (f % floors, i)).collect();
                let points: Vec<FloorPoint> = picks.iter().map(|&(f, i)| at(f, i)).collect();
                let mut asked = Vec::new();
                let m = g.distance_matrix(&points, |f, places| {
                    asked.push(f);
                    let d = crate::geodesic_matrix(&grids[f], places);
                    (0..places.len())
                        .map(|i| (0..places.len()).map(|j| d.get(i, j)).collect())
                        .collect()
                });
                // One call per floor that has a point or a link's end.
                let mut sorted = asked.clone();
                sorted.dedup();
                prop_assert_eq!(sorted.len(), asked.len());
                for (i, &a) in picks.iter().enumerate() {
                    for (j, &b) in picks.iter().enumerate() {
                        let expected = brute(&grids, &links, a, b);
                        let got = m.get(i, j);
                        prop_assert_eq!(got.is_some(), expected.is_some(), "{} {} {:?} {:?}", i, j, got, expected);
                        if let (Some(r), Some(e)) = (got, expected) {
                            prop_assert!((r - e).abs() < 1e-3, "{} {}", r, e);
                            let bound = g.straight_line_bound(points[i], points[j]).unwrap();
                            prop_assert!(r >= bound - 1e-6, "{} below {}", r, bound);
                        }
                    }
                }
            }
        }
    }
}
