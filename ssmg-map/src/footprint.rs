//! The base's outline: a disc or a convex polygon, and its distance to occupied cells.

use nalgebra::{Point2, Vector2};
use parry2d::math::{Pose, Vec2};
use parry2d::query::{self, ClosestPoints, PointQuery};
use parry2d::shape::{ConvexPolygon, Cuboid};

use crate::{Cell, Grid, GridSpec, MapError};

/// The outline of a mobile base in its own frame (x forward, y left, metres, the
/// origin the point it turns about): a disc, or a convex polygon given as Nav2's
/// `footprint` is, `[[x, y], ...]`.
///
/// Use [`Footprint::disc`] for a round base (the method's default, 0.17 m) and
/// [`Footprint::polygon`] for anything else (a Jackal, a Husky, a cart). Maps inflate
/// obstacles by [`Footprint::inscribed_radius_m`] (where even the narrowest side fits
/// is free to plan in) and check the whole outline where
/// [`Footprint::circumscribed_radius_m`] would touch something, as Nav2's costmap does.
/// A disc's queries are computed in closed form; a polygon's by parry2d.
///
/// ```
/// use nalgebra::Point2;
/// use ssmg_map::{Footprint, Square};
/// // A 0.5 m x 0.4 m base turning about its centre.
/// let base = Footprint::polygon(&[[0.25, 0.2], [-0.25, 0.2], [-0.25, -0.2], [0.25, -0.2]])?;
/// assert!((base.inscribed_radius_m() - 0.2).abs() < 1e-9);
/// assert!((base.circumscribed_radius_m() - 0.3202).abs() < 1e-4);
/// // A wall cell 0.3 m ahead of the centre: 0.05 m from the front, touched after a quarter turn.
/// let wall = Square { min_in_world: Point2::new(0.3, -0.025), side_m: 0.05 };
/// let ahead = base.distance_to_square_m(Point2::origin(), 0.0, &wall);
/// assert!((ahead - 0.05).abs() < 1e-5);
/// assert!(base.distance_to_square_m(Point2::origin(), std::f64::consts::FRAC_PI_2, &wall) > 0.09);
/// # Ok::<(), ssmg_map::MapError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Footprint {
    shape: Shape,
    inscribed_m: f64,
    circumscribed_m: f64,
}

#[derive(Debug, Clone)]
enum Shape {
    Disc,
    Polygon {
        vertices: Vec<[f64; 2]>,
        convex: ConvexPolygon,
    },
}

impl PartialEq for Footprint {
    fn eq(&self, other: &Self) -> bool {
        self.vertices() == other.vertices() && self.inscribed_m == other.inscribed_m
    }
}

/// An occupied cell as the square it covers: lower-left corner and side, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Square {
    /// The corner of least x and y, metres.
    pub min_in_world: Point2<f64>,
    /// The side, metres.
    pub side_m: f64,
}

impl Square {
    /// The square of `cell` on `spec`'s lattice.
    pub fn of_cell(spec: &GridSpec, cell: Cell) -> Self {
        let res = spec.resolution_m();
        let o = spec.origin_xy();
        Self {
            min_in_world: Point2::new(o[0] + cell.ix as f64 * res, o[1] + cell.iy as f64 * res),
            side_m: res,
        }
    }

    /// The point of the square nearest `p`.
    pub fn closest_point(&self, p: Point2<f64>) -> Point2<f64> {
        let m = self.min_in_world;
        Point2::new(
            p.x.clamp(m.x, m.x + self.side_m),
            p.y.clamp(m.y, m.y + self.side_m),
        )
    }

    /// The squares of the cells of `occupied` that are true within `radius_m` of `p`
    /// (the window of whole cells around it, one cell wider: a square overlaps a disc
    /// before its centre is in).
    pub fn occupied_near(occupied: &Grid<bool>, p: Point2<f64>, radius_m: f64) -> Vec<Self> {
        let spec = occupied.spec();
        let half = (radius_m / spec.resolution_m()).ceil() as usize + 1;
        spec.window_around(p, half)
            .into_iter()
            .flat_map(|w| w.cells())
            .filter(|&cell| occupied.get(cell) == Some(&true))
            .map(|cell| Self::of_cell(spec, cell))
            .collect()
    }
}

/// Most vertices a polygon footprint may have (Nav2's footprints have four to a dozen).
pub const MAX_FOOTPRINT_VERTICES: usize = 64;

impl Footprint {
    /// A round base of `radius_m` (finite, at least 0: 0 is a point).
    pub fn disc(radius_m: f64) -> Result<Self, MapError> {
        if !(radius_m.is_finite() && radius_m >= 0.0) {
            return Err(MapError::invalid(
                "footprint",
                format!("a disc's radius must be finite and at least 0, got {radius_m}"),
            ));
        }
        Ok(Self {
            shape: Shape::Disc,
            inscribed_m: radius_m,
            circumscribed_m: radius_m,
        })
    }

    /// A base whose outline is the convex polygon through `vertices` (base frame,
    /// metres, either winding; Nav2's `footprint` as given). The base's origin must lie
    /// strictly inside: it is the point the base turns about and that plans place.
    /// Fewer than three vertices, more than [`MAX_FOOTPRINT_VERTICES`], a non-finite
    /// coordinate, repeated or collinear vertices (no area) and a non-convex outline
    /// are errors, not silently mended.
    pub fn polygon(vertices: &[[f64; 2]]) -> Result<Self, MapError> {
        let bad = |reason: String| Err(MapError::invalid("footprint", reason));
        let n = vertices.len();
        if !(3..=MAX_FOOTPRINT_VERTICES).contains(&n) {
            return bad(format!(
                "a polygon needs 3 to {MAX_FOOTPRINT_VERTICES} vertices, got {n}"
            ));
        }
        if let Some(v) = vertices
            .iter()
            .find(|v| !(v[0].is_finite() && v[1].is_finite()))
        {
            return bad(format!("vertex {v:?} is not finite"));
        }
        let cross = |k: usize| {
            let [a, b, c] = [0, 1, 2].map(|d| vertices[(k + d) % n]);
            (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
        };
        let turns: Vec<f64> = (0..n).map(cross).collect();
        let scale = vertices
            .iter()
            .map(|v| v[0].abs().max(v[1].abs()))
            .fold(0.0, f64::max);
        let eps = 1e-12 * scale.max(1e-3).powi(2);
        if turns.iter().any(|t| t.abs() <= eps) {
            return bad("repeated or collinear vertices".into());
        }
        let left = turns[0] > 0.0;
        if turns.iter().any(|&t| (t > 0.0) != left) {
            return bad("the polygon is not convex".into());
        }
        // Convex with consistent turns can still wind twice round (a pentagram).
        let winding: f64 = (0..n)
            .map(|k| {
                let (a, b) = (vertices[k], vertices[(k + 1) % n]);
                b[1].atan2(b[0]) - a[1].atan2(a[0])
            })
            .map(|d| {
                (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
            })
            .sum();
        // The origin's distance to each edge, positive inside (left of each edge when
        // counter-clockwise).
        let sign = if left { 1.0 } else { -1.0 };
        let inside: Vec<f64> = (0..n)
            .map(|k| {
                let (a, b) = (vertices[k], vertices[(k + 1) % n]);
                let e = Vector2::new(b[0] - a[0], b[1] - a[1]);
                sign * (e.x * -a[1] - e.y * -a[0]) / e.norm()
            })
            .collect();
        let inscribed_m = inside.iter().copied().fold(f64::INFINITY, f64::min);
        if inscribed_m <= 0.0
            || inscribed_m.is_nan()
            || (winding.abs() - std::f64::consts::TAU).abs() > 1e-6
        {
            return bad("the base's origin must lie inside the polygon".into());
        }
        let circumscribed_m = vertices
            .iter()
            .map(|v| v[0].hypot(v[1]))
            .fold(0.0, f64::max);
        let mut ccw: Vec<Vec2> = vertices
            .iter()
            .map(|v| Vec2::new(v[0] as f32, v[1] as f32))
            .collect();
        if !left {
            ccw.reverse();
        }
        let Some(convex) = ConvexPolygon::from_convex_polyline_unmodified(ccw) else {
            return bad("parry2d refused the polygon".into());
        };
        Ok(Self {
            shape: Shape::Polygon {
                vertices: vertices.to_vec(),
                convex,
            },
            inscribed_m,
            circumscribed_m,
        })
    }

    /// Whether the base is a disc (its queries then are the closed forms the map and
    /// the safety filter always used).
    pub const fn is_disc(&self) -> bool {
        matches!(self.shape, Shape::Disc)
    }

    /// The polygon's vertices as given (empty for a disc).
    pub fn vertices(&self) -> &[[f64; 2]] {
        match &self.shape {
            Shape::Disc => &[],
            Shape::Polygon { vertices, .. } => vertices,
        }
    }

    /// The radius of the largest disc about the origin inside the outline (a disc's
    /// radius): obstacles inflated by it leave the cells where the base fits in some
    /// heading.
    pub const fn inscribed_radius_m(&self) -> f64 {
        self.inscribed_m
    }

    /// The radius of the smallest disc about the origin holding the outline (a disc's
    /// radius): what the base sweeps turning in place.
    pub const fn circumscribed_radius_m(&self) -> f64 {
        self.circumscribed_m
    }

    fn pose(position: Point2<f64>, yaw_rad: f64) -> Pose {
        Pose::new(
            Vec2::new(position.x as f32, position.y as f32),
            yaw_rad as f32,
        )
    }

    fn cuboid(square: &Square) -> (Pose, Cuboid) {
        let h = square.side_m / 2.0;
        let c = square.min_in_world + Vector2::new(h, h);
        (
            Pose::new(Vec2::new(c.x as f32, c.y as f32), 0.0),
            Cuboid::new(Vec2::new(h as f32, h as f32)),
        )
    }

    /// The distance between the outline placed at `position` and `yaw_rad` and a
    /// square, metres; 0 when they touch or overlap.
    pub fn distance_to_square_m(
        &self,
        position: Point2<f64>,
        yaw_rad: f64,
        square: &Square,
    ) -> f64 {
        match &self.shape {
            Shape::Disc => {
                ((position - square.closest_point(position)).norm() - self.inscribed_m).max(0.0)
            }
            Shape::Polygon { convex, .. } => {
                let (at, cuboid) = Self::cuboid(square);
                query::distance(&Self::pose(position, yaw_rad), convex, &at, &cuboid)
                    .map_or(0.0, |d| f64::from(d.distance.max(0.0)))
            }
        }
    }

    /// The distance between the outline placed at `position` and `yaw_rad` and a
    /// point, metres; 0 inside.
    pub fn distance_to_point_m(
        &self,
        position: Point2<f64>,
        yaw_rad: f64,
        point: Point2<f64>,
    ) -> f64 {
        match &self.shape {
            Shape::Disc => ((point - position).norm() - self.inscribed_m).max(0.0),
            Shape::Polygon { convex, .. } => f64::from(convex.distance_to_point(
                &Self::pose(position, yaw_rad),
                Vec2::new(point.x as f32, point.y as f32),
                true,
            )),
        }
    }

    /// The distance to the nearest of `squares` ([`Self::distance_to_square_m`]),
    /// infinite when there are none.
    pub fn clearance_m(&self, position: Point2<f64>, yaw_rad: f64, squares: &[Square]) -> f64 {
        squares
            .iter()
            .map(|s| self.distance_to_square_m(position, yaw_rad, s))
            .fold(f64::INFINITY, f64::min)
    }

    /// The nearest points of the placed outline and a square (on the outline, on the
    /// square), `None` when they touch or overlap.
    pub fn closest_points(
        &self,
        position: Point2<f64>,
        yaw_rad: f64,
        square: &Square,
    ) -> Option<(Point2<f64>, Point2<f64>)> {
        match &self.shape {
            Shape::Disc => {
                let q = square.closest_point(position);
                let d = (position - q).norm();
                (d > self.inscribed_m)
                    .then(|| (position + (q - position) * (self.inscribed_m / d), q))
            }
            Shape::Polygon { convex, .. } => {
                let (at, cuboid) = Self::cuboid(square);
                match query::closest_points(
                    &Self::pose(position, yaw_rad),
                    convex,
                    &at,
                    &cuboid,
                    f32::MAX,
                ) {
                    Ok(ClosestPoints::WithinMargin(a, b)) => Some((
                        Point2::new(f64::from(a.x), f64::from(a.y)),
                        Point2::new(f64::from(b.x), f64::from(b.y)),
                    )),
                    _ => None,
                }
            }
        }
    }

    /// Whether the placed outline overlaps a square (touching is not overlapping for a
    /// disc, as Habitat's agent; for a polygon parry2d's test decides).
    pub fn overlaps(&self, position: Point2<f64>, yaw_rad: f64, square: &Square) -> bool {
        match &self.shape {
            Shape::Disc => (position - square.closest_point(position)).norm() < self.inscribed_m,
            Shape::Polygon { convex, .. } => {
                let (at, cuboid) = Self::cuboid(square);
                query::intersection_test(&Self::pose(position, yaw_rad), convex, &at, &cuboid)
                    .map_or(true, |i| i.intersecting)
            }
        }
    }

    /// Whether a point lies closer than `pad_m` to the outline placed at the origin
    /// with `yaw_rad` (inside counts; with `pad_m` 0, only inside strictly).
    pub fn near_point(&self, yaw_rad: f64, point: Point2<f64>, pad_m: f64) -> bool {
        match &self.shape {
            Shape::Disc => point.coords.norm() < self.inscribed_m + pad_m,
            Shape::Polygon { convex, .. } => {
                let p = Vec2::new(point.x as f32, point.y as f32);
                let at = Self::pose(Point2::origin(), yaw_rad);
                if pad_m > 0.0 {
                    f64::from(convex.distance_to_point(&at, p, true)) < pad_m
                } else {
                    convex.contains_point(&at, p)
                }
            }
        }
    }

    /// The cell offsets `(dx, dy)` whose centres lie closer than `pad_m` to the outline
    /// at `yaw_rad` when the origin is on a cell's centre: an occupied cell among them
    /// puts the base, at that heading, closer than `pad_m` to its centre. With `pad_m`
    /// half a cell this is the map's inflation rule (a cell is free to stand on when
    /// every occupied cell's centre is at least the radius plus half a cell away).
    pub fn cell_offsets(&self, yaw_rad: f64, resolution_m: f64, pad_m: f64) -> Vec<(i64, i64)> {
        let reach = ((self.circumscribed_m + pad_m) / resolution_m).ceil() as i64;
        let mut out = Vec::new();
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let p = Point2::new(dx as f64 * resolution_m, dy as f64 * resolution_m);
                if self.near_point(yaw_rad, p, pad_m) {
                    out.push((dx, dy));
                }
            }
        }
        out
    }

    /// The headings at which to check a turn in place from `from_rad` to `to_rad` (the
    /// shorter way round, both ends included): close enough that no point of the
    /// outline moves more than `step_m` between two of them. A disc needs only its end.
    pub fn turn_yaws(&self, from_rad: f64, to_rad: f64, step_m: f64) -> Vec<f64> {
        let d = (to_rad - from_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        if self.is_disc() || step_m.is_nan() || step_m <= 0.0 || !d.is_finite() {
            return vec![to_rad];
        }
        let n = ((d.abs() * self.circumscribed_m / step_m).ceil() as usize).clamp(1, 720);
        (0..=n)
            .map(|k| from_rad + d * k as f64 / n as f64)
            .collect()
    }
}

#[cfg(test)]
// A disc's queries are closed forms: they are compared exactly.
#[allow(clippy::float_cmp)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rect(length_m: f64, width_m: f64) -> Footprint {
        let (x, y) = (length_m / 2.0, width_m / 2.0);
        Footprint::polygon(&[[x, y], [-x, y], [-x, -y], [x, -y]]).unwrap()
    }

    /// Distance from `p` to the segment `a`-`b`.
    fn to_segment(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
        let ab = b - a;
        let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        (p - (a + ab * t)).norm()
    }

    fn inside(poly: &[Point2<f64>], p: Point2<f64>) -> bool {
        let n = poly.len();
        let side = |k: usize| {
            let (a, b) = (poly[k], poly[(k + 1) % n]);
            (b - a).perp(&(p - a))
        };
        (0..n).all(|k| side(k) >= 0.0) || (0..n).all(|k| side(k) <= 0.0)
    }

    /// Brute force: the distance between two convex polygons, from their edges, 0 when
    /// a vertex of one is inside the other (convex shapes that overlap have one, or
    /// edges that cross, which the segment distances find as 0 only approximately; the
    /// generated cases keep the vertex rule exact enough).
    fn polygon_distance(a: &[Point2<f64>], b: &[Point2<f64>]) -> f64 {
        if a.iter().any(|&p| inside(b, p)) || b.iter().any(|&p| inside(a, p)) {
            return 0.0;
        }
        let mut best = f64::INFINITY;
        for (p, q) in [(a, b), (b, a)] {
            for &v in p {
                for k in 0..q.len() {
                    best = best.min(to_segment(v, q[k], q[(k + 1) % q.len()]));
                }
            }
        }
        best
    }

    fn placed(f: &Footprint, position: Point2<f64>, yaw: f64) -> Vec<Point2<f64>> {
        let (s, c) = yaw.sin_cos();
        f.vertices()
            .iter()
            .map(|v| position + Vector2::new(c * v[0] - s * v[1], s * v[0] + c * v[1]))
            .collect()
    }

    fn corners(sq: &Square) -> Vec<Point2<f64>> {
        let m = sq.min_in_world;
        let s = sq.side_m;
        vec![
            m,
            m + Vector2::new(s, 0.0),
            m + Vector2::new(s, s),
            m + Vector2::new(0.0, s),
        ]
    }

    #[test]
    fn a_rectangle_has_its_half_width_inscribed_and_its_half_diagonal_circumscribed() {
        let f = rect(0.5, 0.4);
        assert!((f.inscribed_radius_m() - 0.2).abs() < 1e-12);
        assert!((f.circumscribed_radius_m() - 0.25f64.hypot(0.2)).abs() < 1e-12);
        assert!(!f.is_disc());
        let d = Footprint::disc(0.17).unwrap();
        assert_eq!(d.inscribed_radius_m(), 0.17);
        assert_eq!(d.circumscribed_radius_m(), 0.17);
        assert!(d.vertices().is_empty());
    }

    #[test]
    fn bad_polygons_are_errors() {
        let cases: [&[[f64; 2]]; 7] = [
            &[[0.1, 0.0], [0.0, 0.1]],
            &[[0.1, 0.1], [-0.1, 0.1], [f64::NAN, 0.0]],
            &[[0.1, 0.1], [0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]],
            // An arrowhead: not convex.
            &[[0.3, 0.0], [-0.2, 0.2], [-0.05, 0.0], [-0.2, -0.2]],
            // Beside the origin, not around it.
            &[[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]],
            // A pentagram winds twice.
            &[
                [1.0, 0.0],
                [-0.809, 0.588],
                [0.309, -0.951],
                [0.309, 0.951],
                [-0.809, -0.588],
            ],
            &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        ];
        for c in cases {
            assert!(Footprint::polygon(c).is_err(), "{c:?} was accepted");
        }
        assert!(Footprint::disc(-0.1).is_err());
        assert!(Footprint::disc(f64::INFINITY).is_err());
        // Either winding is one footprint.
        let cw = Footprint::polygon(&[[0.2, 0.1], [0.2, -0.1], [-0.2, -0.1], [-0.2, 0.1]]).unwrap();
        assert!((cw.inscribed_radius_m() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_rectangle_passes_where_its_width_fits_and_not_its_length() {
        // Walls 0.45 m apart (one cell each side, 5 cm cells): 0.4 wide fits, 0.5 long does not.
        let f = rect(0.5, 0.4);
        let wall = |y: f64| Square {
            min_in_world: Point2::new(0.0, y),
            side_m: 0.05,
        };
        let walls = [wall(0.225), wall(-0.275)];
        let lengthwise = f.clearance_m(Point2::new(0.0, 0.0), std::f64::consts::FRAC_PI_2, &walls);
        let across = f.clearance_m(Point2::new(0.0, 0.0), 0.0, &walls);
        assert_eq!(lengthwise, 0.0);
        assert!((across - 0.025).abs() < 1e-5, "{across}");
    }

    #[test]
    fn a_disc_turns_in_one_check_and_a_rectangle_in_steps() {
        let d = Footprint::disc(0.2).unwrap();
        assert_eq!(d.turn_yaws(0.0, 1.0, 0.025), vec![1.0]);
        let r = rect(0.5, 0.4);
        let yaws = r.turn_yaws(0.0, -3.0, 0.025);
        assert_eq!(yaws.first(), Some(&0.0));
        assert!((yaws[yaws.len() - 1] + 3.0).abs() < 1e-12);
        for w in yaws.windows(2) {
            assert!((w[1] - w[0]).abs() * r.circumscribed_radius_m() <= 0.025 + 1e-12);
        }
        // The shorter way round: from 3 rad to -3 rad is 0.28 rad, not 6.
        let short = r.turn_yaws(3.0, -3.0, 0.025);
        assert!(short.len() < 10);
    }

    #[test]
    fn a_discs_offsets_are_the_maps_inflation_disc() {
        let d = Footprint::disc(0.17).unwrap();
        let res = 0.05;
        let off = d.cell_offsets(0.0, res, res / 2.0);
        let reach = 5;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let near = ((dx * dx + dy * dy) as f64).sqrt() * res < 0.17 + res / 2.0;
                assert_eq!(off.contains(&(dx, dy)), near, "({dx}, {dy})");
            }
        }
    }

    fn polygon_strategy() -> impl Strategy<Value = Footprint> {
        // A convex polygon around the origin: radii at sorted angles, which keeps it
        // star-shaped; its convex hull's vertices, in order, make it convex.
        (3usize..8, 0.1f64..0.4, 0.0f64..0.3)
            .prop_flat_map(|(n, r, jitter)| {
                prop::collection::vec(0.0f64..1.0, n).prop_map(move |u| {
                    let pts: Vec<[f64; 2]> = (0..n)
                        .map(|k| {
                            let a = std::f64::consts::TAU * (k as f64 + 0.5 * u[k]) / n as f64;
                            let rr = r * (1.0 + jitter * u[(k + 1) % n]);
                            [rr * a.cos(), rr * a.sin()]
                        })
                        .collect();
                    hull(&pts)
                })
            })
            .prop_filter_map("degenerate", |pts| Footprint::polygon(&pts).ok())
    }

    /// Andrew's monotone chain, counter-clockwise, collinear points dropped.
    fn hull(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
        let mut p = pts.to_vec();
        p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
            (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
        };
        let mut h: Vec<[f64; 2]> = Vec::new();
        for pass in 0..2 {
            let start = h.len();
            let it: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
                Box::new(p.iter())
            } else {
                Box::new(p.iter().rev())
            };
            for &q in it {
                while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 1e-12 {
                    h.pop();
                }
                h.push(q);
            }
            h.pop();
        }
        h
    }

    proptest! {
        #[test]
        fn clearance_is_the_brute_force_distance_to_the_nearest_cell(
            f in polygon_strategy(),
            x in -0.5f64..0.5, y in -0.5f64..0.5, yaw in -4.0f64..4.0,
            cells in prop::collection::vec((-12i32..12, -12i32..12), 1..12),
        ) {
            let squares: Vec<Square> = cells.iter().map(|&(i, j)| Square {
                min_in_world: Point2::new(f64::from(i) * 0.05, f64::from(j) * 0.05),
                side_m: 0.05,
            }).collect();
            let p = Point2::new(x, y);
            let got = f.clearance_m(p, yaw, &squares);
            let outline = placed(&f, p, yaw);
            let want = squares.iter().map(|s| polygon_distance(&outline, &corners(s))).fold(f64::INFINITY, f64::min);
            // parry2d works in f32, and its GJK stops within about 0.2 mm of the distance
            // between near-parallel edges (measured: 0.30105 m against 0.30085 m).
            prop_assert!((got - want).abs() < 1e-3, "parry {got}, brute force {want}");
            let overlaps = squares.iter().any(|s| f.overlaps(p, yaw, s));
            prop_assert!(!overlaps || got < 1e-3, "overlaps at a clearance of {got}");
            prop_assert!(overlaps || got > 0.0 || want < 1e-3, "a clearance of 0 without an overlap");
        }

        #[test]
        fn turning_the_base_is_turning_the_cells_the_other_way(
            f in polygon_strategy(),
            x in -0.5f64..0.5, y in -0.5f64..0.5, yaw in -4.0f64..4.0,
            cells in prop::collection::vec((-12i32..12, -12i32..12), 1..12),
        ) {
            let p = Point2::new(x, y);
            let (s, c) = (-yaw).sin_cos();
            let base = Footprint::polygon(&placed(&f, Point2::origin(), 0.0).iter().map(|v| [v.x, v.y]).collect::<Vec<_>>()).unwrap();
            for &(i, j) in &cells {
                let sq = Square { min_in_world: Point2::new(f64::from(i) * 0.05, f64::from(j) * 0.05), side_m: 0.05 };
                let turned = f.distance_to_square_m(p, yaw, &sq);
                // The square in the base's frame: moved by -p, turned by -yaw.
                let local: Vec<Point2<f64>> = corners(&sq).iter().map(|q| {
                    let d = q - p;
                    Point2::new(c * d.x - s * d.y, s * d.x + c * d.y)
                }).collect();
                let unturned = polygon_distance(&placed(&base, Point2::origin(), 0.0), &local);
                prop_assert!((turned - unturned).abs() < 1e-3, "{turned} against {unturned}");
            }
        }

        #[test]
        fn a_disc_footprint_is_the_closed_form(
            r in 0.05f64..0.5, x in -0.5f64..0.5, y in -0.5f64..0.5, yaw in -4.0f64..4.0,
            i in -12i32..12, j in -12i32..12,
        ) {
            let d = Footprint::disc(r).unwrap();
            let sq = Square { min_in_world: Point2::new(f64::from(i) * 0.05, f64::from(j) * 0.05), side_m: 0.05 };
            let p = Point2::new(x, y);
            let centre = (p - sq.closest_point(p)).norm();
            prop_assert_eq!(d.distance_to_square_m(p, yaw, &sq), (centre - r).max(0.0));
            prop_assert_eq!(d.overlaps(p, yaw, &sq), centre < r);
        }

        #[test]
        fn offsets_hold_every_cell_under_the_outline(
            f in polygon_strategy(), yaw in -4.0f64..4.0,
        ) {
            let res = 0.05;
            let off = f.cell_offsets(yaw, res, 0.0);
            // Every vertex's cell centre near enough is in; the origin always is.
            prop_assert!(off.contains(&(0, 0)));
            for v in placed(&f, Point2::origin(), yaw) {
                let (dx, dy) = ((v.x / res).round() as i64, (v.y / res).round() as i64);
                let centre = Point2::new(dx as f64 * res, dy as f64 * res);
                prop_assert_eq!(off.contains(&(dx, dy)), f.near_point(yaw, centre, 0.0));
            }
            prop_assert!(off.len() as f64 * res * res <= std::f64::consts::PI * (f.circumscribed_radius_m() + res).powi(2));
        }
    }
}
