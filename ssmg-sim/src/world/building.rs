//! Buildings of several floors: a world per floor, joined by stairs and lifts.
//!
//! A building comes from a `NAME.building.yaml` file ([`load_building`]), from the
//! generator ([`generate_building`]), or from one world ([`Building::single`]). Every
//! way in is validated by [`Building::new`]: the connectors join floors that exist, at
//! places the robot can stand on in each floor's reachable free space, and every
//! floor can be got to from every other. Furnishing keeps [`CONNECTOR_CLEAR_M`]
//! around each connector's ends free of objects.

use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::Grid;
use ssmg_plan::{FloorGraph, FloorLink, FloorPoint, distance_field_m};

use super::{BuildingKind, World, WorldError, generate, load_floorplan, semantics};
use crate::rng::Rng;

/// How far around a connector's end furnishing leaves the floor clear, metres: room
/// to arrive, turn, and leave.
pub const CONNECTOR_CLEAR_M: f64 = 1.0;

/// The path length one step of a connector's traversal counts as, metres: a forward
/// step's, so that SPL weighs a floor change like the walk it takes as long as.
pub const CONNECTOR_M_PER_STEP: f64 = 0.25;

/// The most floors a building file may have.
pub const MAX_FLOORS: usize = 16;

/// The longest traversal a connector may take, steps.
pub const MAX_CONNECTOR_STEPS: u32 = 1_000;

/// Stairs or a lift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConnectorKind {
    /// Stairs.
    Stairs,
    /// A lift.
    Lift,
}

impl fmt::Display for ConnectorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Stairs => "stairs",
            Self::Lift => "lift",
        })
    }
}

/// A way between two floors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Connector {
    /// Stairs or a lift.
    pub kind: ConnectorKind,
    /// How long a traversal takes (either way), steps of the budget.
    pub steps: u32,
    /// One end, in its floor's frame.
    pub a: FloorPoint,
    /// The other end, on another floor.
    pub b: FloorPoint,
}

impl Connector {
    /// The path length a traversal counts as, metres ([`CONNECTOR_M_PER_STEP`] a step).
    pub fn cost_m(&self) -> f64 {
        f64::from(self.steps) * CONNECTOR_M_PER_STEP
    }
}

/// One floor: its world and its height.
#[derive(Debug, Clone)]
pub struct Floor {
    /// Walls, rooms and objects of this floor, in its own frame.
    pub world: World,
    /// The floor's height above the building's lowest, metres.
    pub elevation_m: f64,
}

/// What is wrong with a building.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum BuildingFault {
    /// No floors.
    NoFloors,
    /// More floors than [`MAX_FLOORS`].
    TooManyFloors(usize),
    /// A floor's elevation is not a finite number.
    BadElevation {
        /// The floor.
        floor: usize,
    },
    /// A connector names a floor that does not exist.
    NoSuchFloor {
        /// The connector's index.
        connector: usize,
        /// The floor it names.
        floor: usize,
        /// How many floors there are.
        floors: usize,
    },
    /// A connector joins a floor to itself.
    SameFloor {
        /// The connector's index.
        connector: usize,
    },
    /// A connector's traversal takes no steps, or more than [`MAX_CONNECTOR_STEPS`].
    BadSteps {
        /// The connector's index.
        connector: usize,
        /// Its steps.
        steps: u32,
    },
    /// A connector's end is not in the free space the robot can reach on its floor.
    OutsideFreeSpace {
        /// The connector's index.
        connector: usize,
        /// `a` or `b`.
        end: char,
        /// Where it is.
        at: FloorPoint,
    },
    /// A floor that no chain of connectors reaches from floor 0.
    Disconnected {
        /// The floor.
        floor: usize,
    },
    /// A floor's plan is itself a building file.
    NestedBuilding {
        /// The floor.
        floor: usize,
    },
}

impl fmt::Display for BuildingFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoFloors => write!(f, "the building has no floors"),
            Self::TooManyFloors(n) => write!(f, "{n} floors, more than {MAX_FLOORS}"),
            Self::BadElevation { floor } => {
                write!(f, "floor {floor}'s elevation_m is not a finite number")
            }
            Self::NoSuchFloor {
                connector,
                floor,
                floors,
            } => write!(
                f,
                "connector {connector} joins floor {floor}, and there are {floors} floors (0 to {})",
                floors.saturating_sub(1)
            ),
            Self::SameFloor { connector } => {
                write!(f, "connector {connector} joins a floor to itself")
            }
            Self::BadSteps { connector, steps } => write!(
                f,
                "connector {connector} takes {steps} steps (1 to {MAX_CONNECTOR_STEPS})"
            ),
            Self::OutsideFreeSpace { connector, end, at } => write!(
                f,
                "connector {connector}'s end {end} at ({:.2}, {:.2}) m on floor {} is outside the free space the robot can reach there",
                at.point_in_floor.x, at.point_in_floor.y, at.floor
            ),
            Self::Disconnected { floor } => {
                write!(f, "no connectors lead from floor 0 to floor {floor}")
            }
            Self::NestedBuilding { floor } => {
                write!(
                    f,
                    "floor {floor}'s plan is a building file, not a floorplan"
                )
            }
        }
    }
}

/// Floors and the connectors between them, validated.
///
/// ```
/// use ssmg_sim::world::generate_building;
/// let building = generate_building(3)?;
/// assert!((2..=3).contains(&building.floors().len()));
/// // Every floor is joined to the next by stairs.
/// assert!(building.floor_graph().is_connected());
/// # Ok::<(), ssmg_sim::world::WorldError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Building {
    /// Where it came from (a file path, or `generated building seed 7`).
    pub source: String,
    floors: Vec<Floor>,
    connectors: Vec<Connector>,
    // Per floor, the largest navigable component: where the robot can be.
    main: Vec<Grid<bool>>,
    // Path lengths from each connector end over its floor, when first needed.
    end_fields: std::sync::OnceLock<Vec<(FloorPoint, Vec<f32>)>>,
}

impl Building {
    /// A building from its floors and connectors, with objects within
    /// [`CONNECTOR_CLEAR_M`] of a connector's end removed, validated (see
    /// [`BuildingFault`]).
    pub fn new(
        source: String,
        mut floors: Vec<Floor>,
        connectors: Vec<Connector>,
    ) -> Result<Self, WorldError> {
        let fault = |fault: BuildingFault| WorldError::Building {
            building: source.clone(),
            fault,
        };
        if floors.is_empty() {
            return Err(fault(BuildingFault::NoFloors));
        }
        if floors.len() > MAX_FLOORS {
            return Err(fault(BuildingFault::TooManyFloors(floors.len())));
        }
        if let Some(floor) = floors.iter().position(|f| !f.elevation_m.is_finite()) {
            return Err(fault(BuildingFault::BadElevation { floor }));
        }
        let n = floors.len();
        for (i, c) in connectors.iter().enumerate() {
            for end in [c.a, c.b] {
                if end.floor >= n {
                    return Err(fault(BuildingFault::NoSuchFloor {
                        connector: i,
                        floor: end.floor,
                        floors: n,
                    }));
                }
            }
            if c.a.floor == c.b.floor {
                return Err(fault(BuildingFault::SameFloor { connector: i }));
            }
            if c.steps == 0 || c.steps > MAX_CONNECTOR_STEPS {
                return Err(fault(BuildingFault::BadSteps {
                    connector: i,
                    steps: c.steps,
                }));
            }
        }
        for (f, floor) in floors.iter_mut().enumerate() {
            let ends: Vec<Point2<f64>> = connectors
                .iter()
                .flat_map(|c| [c.a, c.b])
                .filter(|e| e.floor == f)
                .map(|e| e.point_in_floor)
                .collect();
            if !ends.is_empty() {
                semantics::retain_objects(&mut floor.world, |o| {
                    o.on.is_some() || ends.iter().all(|&e| o.distance_xy(e) >= CONNECTOR_CLEAR_M)
                });
            }
        }
        let main: Vec<Grid<bool>> = floors.iter().map(|f| f.world.main_component()).collect();
        for (i, c) in connectors.iter().enumerate() {
            for (end, at) in [('a', c.a), ('b', c.b)] {
                if main[at.floor].at_point(at.point_in_floor) != Some(&true) {
                    return Err(fault(BuildingFault::OutsideFreeSpace {
                        connector: i,
                        end,
                        at,
                    }));
                }
            }
        }
        let reached = links_graph(n, &connectors).floors_from(0);
        if let Some(floor) = (0..n).find(|f| !reached.contains(f)) {
            return Err(fault(BuildingFault::Disconnected { floor }));
        }
        Ok(Self {
            source,
            floors,
            connectors,
            main,
            end_fields: std::sync::OnceLock::new(),
        })
    }

    /// A building of one floor at elevation 0.
    pub fn single(world: World) -> Self {
        let main = vec![world.main_component()];
        Self {
            source: world.source.clone(),
            floors: vec![Floor {
                world,
                elevation_m: 0.0,
            }],
            connectors: Vec::new(),
            main,
            end_fields: std::sync::OnceLock::new(),
        }
    }

    /// The floors, in index order.
    pub fn floors(&self) -> &[Floor] {
        &self.floors
    }

    /// The connectors.
    pub fn connectors(&self) -> &[Connector] {
        &self.connectors
    }

    /// Floor `floor`'s largest navigable component (see [`World::main_component`]).
    pub fn main_component(&self, floor: usize) -> Option<&Grid<bool>> {
        self.main.get(floor)
    }

    /// The floors and connectors as a [`FloorGraph`], each connector a link of its
    /// [`Connector::cost_m`].
    pub fn floor_graph(&self) -> FloorGraph {
        links_graph(self.floors.len(), &self.connectors)
    }

    /// The shortest path length from `from` to the nearest of `targets` over the
    /// floors' main components and the connectors (`f64::INFINITY` when none can be
    /// reached): the ground truth that success and SPL are scored by.
    pub fn geodesic_to_nearest(&self, from: FloorPoint, targets: &[FloorPoint]) -> f64 {
        self.nearest_of(from, targets)
            .map_or(f64::INFINITY, |(_, d)| d)
    }

    /// Of `targets`, the index of the nearest to `from` (as
    /// [`Building::geodesic_to_nearest`] measures) and its distance; `None` when none
    /// can be reached.
    pub fn nearest_of(&self, from: FloorPoint, targets: &[FloorPoint]) -> Option<(usize, f64)> {
        let field = self.field_from(from)?;
        targets
            .iter()
            .enumerate()
            .map(|(i, &t)| (i, field.distance_m(t)))
            .filter(|(_, d)| d.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Path lengths from `from` to every cell of every floor, through the connectors:
    /// for many distances from one place (choosing an episode's targets). `None` when
    /// `from` is on no floor or not within half a metre of its reachable space.
    pub fn field_from(&self, from: FloorPoint) -> Option<BuildingField> {
        let nav = self.main.get(from.floor)?;
        // The start snaps to its floor's mask as on one floor (see `geodesic_to_nearest`
        // in `sim`), and the snap counts.
        let start = super::snap_to_nav(nav, from.point_in_floor)?;
        let snap_m = (nav.spec().cell_center(start) - from.point_in_floor).norm();
        let start_field = distance_field_m(nav, start);
        let ends = self.end_fields();
        // The shortest way to each connector end: a Dijkstra over the ends, legs on a
        // floor measured by the ends' fields, links by their costs.
        let n = ends.len();
        let at = |field: &[f32], p: FloorPoint| -> f64 {
            let spec = self.main[p.floor].spec();
            spec.cell_of(p.point_in_floor)
                .and_then(|c| spec.index(c))
                .map_or(f64::INFINITY, |i| f64::from(field[i]))
        };
        let mut cost: Vec<f64> = ends
            .iter()
            .map(|(p, _)| {
                if p.floor == from.floor {
                    at(&start_field, *p)
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let mut done = vec![false; n];
        while let Some(k) = (0..n)
            .filter(|&k| !done[k] && cost[k].is_finite())
            .min_by(|&a, &b| cost[a].total_cmp(&cost[b]))
        {
            done[k] = true;
            let (p, field) = &ends[k];
            // The other end of its connector (ends are stored a, b, a, b, ...).
            let other = k ^ 1;
            let link = cost[k] + self.connectors[k / 2].cost_m();
            if link < cost[other] {
                cost[other] = link;
            }
            for j in 0..n {
                if !done[j] && ends[j].0.floor == p.floor {
                    let d = cost[k] + at(field, ends[j].0);
                    if d < cost[j] {
                        cost[j] = d;
                    }
                }
            }
        }
        let per_floor = (0..self.floors.len())
            .map(|f| {
                let len = self.main[f].spec().len();
                let mut out = if f == from.floor {
                    start_field.clone()
                } else {
                    vec![f32::INFINITY; len]
                };
                for (k, (p, field)) in ends.iter().enumerate() {
                    if p.floor != f || !cost[k].is_finite() {
                        continue;
                    }
                    let c = cost[k];
                    for (o, &d) in out.iter_mut().zip(field) {
                        let via = (c + f64::from(d)) as f32;
                        if via < *o {
                            *o = via;
                        }
                    }
                }
                out
            })
            .collect();
        Some(BuildingField {
            per_floor,
            specs: self.main.iter().map(|m| *m.spec()).collect(),
            snap_m,
        })
    }

    /// Each connector end (a, b, a, b, ... in connector order) with the path lengths
    /// from it over its floor, computed once.
    fn end_fields(&self) -> &[(FloorPoint, Vec<f32>)] {
        self.end_fields.get_or_init(|| {
            self.connectors
                .iter()
                .flat_map(|c| [c.a, c.b])
                .map(|p| {
                    let nav = &self.main[p.floor];
                    // Validated: every end stands on its floor's main component.
                    let field = nav.spec().cell_of(p.point_in_floor).map_or_else(
                        || vec![f32::INFINITY; nav.spec().len()],
                        |c| distance_field_m(nav, c),
                    );
                    (p, field)
                })
                .collect()
        })
    }
}

/// Path lengths from one place to every cell of a building's floors
/// ([`Building::field_from`]).
#[derive(Debug, Clone)]
pub struct BuildingField {
    per_floor: Vec<Vec<f32>>,
    specs: Vec<ssmg_map::GridSpec>,
    snap_m: f64,
}

impl BuildingField {
    /// The path length to `to` (`f64::INFINITY` when it cannot be reached, or is on
    /// no floor).
    pub fn distance_m(&self, to: FloorPoint) -> f64 {
        let (Some(spec), Some(field)) = (self.specs.get(to.floor), self.per_floor.get(to.floor))
        else {
            return f64::INFINITY;
        };
        spec.cell_of(to.point_in_floor)
            .and_then(|c| spec.index(c))
            .map_or(f64::INFINITY, |i| f64::from(field[i]))
            + self.snap_m
    }
}

/// A building's floors laid side by side in one world (west to east, 1 m of wall
/// between them), for a simulator that renders and collides in one grid: walls keep
/// every floor's camera rays on that floor. Floor `f`'s frame is the merged frame
/// shifted by `offsets[f]`.
#[derive(Debug, Clone)]
pub struct MergedFloors {
    /// All floors in one world; object and room ids run on from floor to floor.
    pub world: World,
    /// `point_in_merged = point_in_floor + offsets[floor]`.
    pub offsets: Vec<nalgebra::Vector2<f64>>,
    /// Floor `f`'s objects are `world.objects[first_object[f]..first_object[f + 1]]`.
    pub first_object: Vec<usize>,
    /// Every floor's largest navigable component, in the merged frame: where the
    /// robot can be ([`World::main_component`] of the merged world is one floor's).
    pub main: Grid<bool>,
    // Per floor, the merged frame's x range it occupies, metres.
    x_ranges: Vec<(f64, f64)>,
}

impl MergedFloors {
    /// A floor's point in the merged frame.
    pub fn to_merged(&self, p: FloorPoint) -> Option<Point2<f64>> {
        Some(p.point_in_floor + *self.offsets.get(p.floor)?)
    }

    /// The floor a point of the merged frame is on, and the point in that floor's
    /// frame; `None` between floors or off the building.
    pub fn to_floor(&self, p: Point2<f64>) -> Option<FloorPoint> {
        let floor = self
            .x_ranges
            .iter()
            .position(|&(lo, hi)| p.x >= lo && p.x < hi)?;
        Some(FloorPoint::new(floor, p - self.offsets[floor]))
    }

    /// The floor an object of the merged world stands on.
    pub fn floor_of_object(&self, id: u32) -> Option<usize> {
        let id = id as usize;
        (id < self.world.objects.len())
            .then(|| self.first_object.partition_point(|&first| first <= id) - 1)
    }
}

/// Cells of wall between merged floors.
const MERGE_GAP_CELLS: usize = 20;

impl Building {
    /// The floors side by side in one world (see [`MergedFloors`]). Floors must share
    /// one resolution, as every loader and the generator make them.
    pub fn merged(&self) -> Result<MergedFloors, WorldError> {
        let res = self.floors[0].world.spec().resolution_m();
        if self
            .floors
            .iter()
            .any(|f| (f.world.spec().resolution_m() - res).abs() > 1e-12)
        {
            return Err(WorldError::Map(ssmg_map::MapError::MisalignedGrids(
                "floors of different resolutions".into(),
            )));
        }
        let width: usize = self
            .floors
            .iter()
            .map(|f| f.world.spec().width() + MERGE_GAP_CELLS)
            .sum();
        let height = self
            .floors
            .iter()
            .map(|f| f.world.spec().height())
            .max()
            .unwrap_or(1);
        let spec = ssmg_map::GridSpec::new(res, [0.0, 0.0], width, height)?;
        let mut walls = Grid::new(spec, true);
        let mut main = Grid::new(spec, false);
        let mut x_ranges = Vec::new();
        let mut room_of = Grid::new(spec, super::NO_ROOM);
        let mut rooms = Vec::new();
        let mut offsets = Vec::new();
        let mut first_object = Vec::new();
        let mut placed: Vec<(super::WorldObject, Option<u32>)> = Vec::new();
        let mut x0 = MERGE_GAP_CELLS / 2;
        for (floor, floor_main) in self.floors.iter().zip(&self.main) {
            let w = &floor.world;
            let fs = *w.spec();
            x_ranges.push((x0 as f64 * res, (x0 + fs.width()) as f64 * res));
            let o = fs.origin_xy();
            // Cell (ix, iy) of the floor is cell (x0 + ix, iy) of the merged grid.
            offsets.push(nalgebra::Vector2::new(x0 as f64 * res - o[0], -o[1]));
            let room_base = rooms.len() as u16;
            for i in 0..fs.len() {
                let c = fs.cell_at(i);
                let m = ssmg_map::Cell::new(x0 + c.ix, c.iy);
                walls[m] = w.walls.data()[i];
                main[m] = floor_main.data()[i];
                let r = w.room_of.data()[i];
                room_of[m] = if r == super::NO_ROOM {
                    r
                } else {
                    r + room_base
                };
            }
            rooms.extend(w.rooms.iter().cloned());
            let object_base = placed.len() as u32;
            first_object.push(placed.len());
            let shift = offsets[offsets.len() - 1];
            let d = glam::Vec3::new(shift.x as f32, shift.y as f32, 0.0);
            for obj in &w.objects {
                placed.push((
                    super::WorldObject {
                        min: obj.min + d,
                        max: obj.max + d,
                        room: obj.room + usize::from(room_base),
                        on: None,
                        ..obj.clone()
                    },
                    obj.on.map(|p| p + object_base),
                ));
            }
            x0 += fs.width() + MERGE_GAP_CELLS;
        }
        first_object.push(placed.len());
        let mut world = World::new(self.source.clone(), walls, room_of, rooms)?;
        world.ceiling_m = self
            .floors
            .iter()
            .map(|f| f.world.ceiling_m)
            .fold(0.0, f64::max);
        for (obj, on) in placed {
            world.add_object(super::WorldObject { on, ..obj });
        }
        Ok(MergedFloors {
            world,
            offsets,
            first_object,
            main,
            x_ranges,
        })
    }
}

/// The floor graph of `floors` floors and `connectors` whose floors exist and costs
/// are finite (as [`Building::new`] checks first).
fn links_graph(floors: usize, connectors: &[Connector]) -> FloorGraph {
    let links = connectors
        .iter()
        .map(|c| FloorLink {
            a: c.a,
            b: c.b,
            cost_m: c.cost_m(),
        })
        .collect();
    FloorGraph::new(floors, links).unwrap_or_else(|_| FloorGraph::single())
}

/// Whether a path names a building file (`*.building.yaml` or `*.building.yml`).
pub fn is_building_file(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .map(str::to_ascii_lowercase)
        .is_some_and(|n| n.ends_with(".building.yaml") || n.ends_with(".building.yml"))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BuildingFile {
    floors: Vec<FloorEntry>,
    #[serde(default)]
    connectors: Vec<ConnectorEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FloorEntry {
    plan: PathBuf,
    elevation_m: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConnectorEntry {
    kind: ConnectorKind,
    steps: u32,
    a: EndEntry,
    b: EndEntry,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EndEntry {
    floor: usize,
    x_m: f64,
    y_m: f64,
}

impl From<&EndEntry> for FloorPoint {
    fn from(e: &EndEntry) -> Self {
        FloorPoint::new(e.floor, Point2::new(e.x_m, e.y_m))
    }
}

/// A building file's largest size, bytes.
const MAX_BUILDING_BYTES: u64 = 1 << 20;

/// A building from a `NAME.building.yaml` file: its floors' plans (paths relative to
/// the file) loaded by [`load_floorplan`] and furnished, floor `i` with a seed derived
/// from `seed` and `i`, then validated by [`Building::new`].
pub fn load_building(path: &Path, seed: u64) -> Result<Building, WorldError> {
    let text = ssmg_map::read_text_capped(path, MAX_BUILDING_BYTES).map_err(|e| match e {
        ssmg_map::MapError::Io { path, source } => WorldError::Io { path, source },
        other => WorldError::Format {
            path: path.to_path_buf(),
            problem: other.to_string(),
        },
    })?;
    building_from_str(&text, path, seed)
}

/// [`load_building`] of text already read (`path` names it in errors and is where
/// the plans' relative paths start).
pub fn building_from_str(text: &str, path: &Path, seed: u64) -> Result<Building, WorldError> {
    let file: BuildingFile = serde_saphyr::from_str(text).map_err(|e| WorldError::Format {
        path: path.to_path_buf(),
        // One line: the parser's first names the problem, the rest draw the snippet.
        problem: format!(
            "bad building file: {}",
            e.to_string().lines().next().unwrap_or("unreadable")
        ),
    })?;
    let source = path.display().to_string();
    let fault = |fault: BuildingFault| WorldError::Building {
        building: source.clone(),
        fault,
    };
    if file.floors.is_empty() {
        return Err(fault(BuildingFault::NoFloors));
    }
    if file.floors.len() > MAX_FLOORS {
        return Err(fault(BuildingFault::TooManyFloors(file.floors.len())));
    }
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut floors = Vec::with_capacity(file.floors.len());
    for (i, entry) in file.floors.iter().enumerate() {
        let plan = dir.join(&entry.plan);
        if is_building_file(&plan) {
            return Err(fault(BuildingFault::NestedBuilding { floor: i }));
        }
        floors.push(Floor {
            world: load_floorplan(&plan, floor_seed(seed, i))?,
            elevation_m: entry.elevation_m,
        });
    }
    let connectors = file
        .connectors
        .iter()
        .map(|c| Connector {
            kind: c.kind,
            steps: c.steps,
            a: (&c.a).into(),
            b: (&c.b).into(),
        })
        .collect();
    Building::new(source, floors, connectors)
}

/// Floor 0 takes the building's seed, so that a one-floor building is furnished as its
/// plan alone would be; the others a mix of both.
fn floor_seed(seed: u64, floor: usize) -> u64 {
    if floor == 0 {
        seed
    } else {
        Rng::stream(
            seed ^ (floor as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            "floor",
        )
        .next_u64()
    }
}

/// Stairs take this many steps between generated floors.
const GENERATED_STAIRS_STEPS: u32 = 20;
/// A generated lift, waiting included, takes this many.
const GENERATED_LIFT_STEPS: u32 = 30;
/// Generated floors are this far apart, metres.
const GENERATED_STOREY_M: f64 = 3.0;

/// A generated building: 2 or 3 floors, all houses or all offices, each floor its own
/// layout; stairs join each floor to the next at one end of their corridors, and in
/// half of the buildings a lift joins them at the other end.
pub fn generate_building(seed: u64) -> Result<Building, WorldError> {
    let mut rng = Rng::stream(seed, "building");
    let floors_n = if rng.chance(0.5) { 2 } else { 3 };
    let kind = if rng.chance(0.5) {
        BuildingKind::House
    } else {
        BuildingKind::Office
    };
    let lift = rng.chance(0.5);
    let mut floors = Vec::with_capacity(floors_n);
    for i in 0..floors_n {
        floors.push(Floor {
            world: generate(kind, floor_seed(seed, i))?,
            elevation_m: i as f64 * GENERATED_STOREY_M,
        });
    }
    // Before furnishing is cleared around them, the ends must stand where walls allow.
    let ends: Vec<[Point2<f64>; 2]> = floors.iter().map(|f| corridor_ends(&f.world)).collect();
    let mut connectors = Vec::new();
    for i in 0..floors_n - 1 {
        connectors.push(Connector {
            kind: ConnectorKind::Stairs,
            steps: GENERATED_STAIRS_STEPS,
            a: FloorPoint::new(i, ends[i][0]),
            b: FloorPoint::new(i + 1, ends[i + 1][0]),
        });
        if lift {
            connectors.push(Connector {
                kind: ConnectorKind::Lift,
                steps: GENERATED_LIFT_STEPS,
                a: FloorPoint::new(i, ends[i][1]),
                b: FloorPoint::new(i + 1, ends[i + 1][1]),
            });
        }
    }
    let source = format!(
        "generated building seed {seed} ({floors_n} {} floors)",
        match kind {
            BuildingKind::House => "house",
            BuildingKind::Office => "office",
        }
    );
    Building::new(source, floors, connectors)
}

/// The two ends of a generated floor's corridor: the cells farthest from walls, the
/// westmost and the eastmost among them (the generator's corridor spans the floor).
fn corridor_ends(world: &World) -> [Point2<f64>; 2] {
    let spec = *world.spec();
    let wall_dist = ssmg_map::distance_transform_m(&world.walls);
    let corridor = world
        .rooms
        .iter()
        .position(|r| r.kind == super::RoomType::Corridor)
        .unwrap_or(0) as u16;
    let cells: Vec<usize> = (0..spec.len())
        .filter(|&i| world.room_of.data()[i] == corridor && !world.walls.data()[i])
        .collect();
    let widest = cells
        .iter()
        .map(|&i| wall_dist.data()[i])
        .fold(0.0f32, f32::max);
    // The corridor's middle line: cells within half a cell of its widest clearance,
    // and far enough from its ends to leave the clear disc inside it.
    let res = spec.resolution_m() as f32;
    let middle: Vec<usize> = cells
        .into_iter()
        .filter(|&i| wall_dist.data()[i] >= widest - res / 2.0 && wall_dist.data()[i] > 0.0)
        .collect();
    let x_of = |i: usize| spec.cell_center(spec.cell_at(i)).x;
    let margin = CONNECTOR_CLEAR_M;
    let (lo, hi) = middle
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &i| {
            (lo.min(x_of(i)), hi.max(x_of(i)))
        });
    let pick = |target: f64| {
        middle
            .iter()
            .copied()
            .min_by(|&a, &b| {
                (x_of(a) - target)
                    .abs()
                    .total_cmp(&(x_of(b) - target).abs())
            })
            .map_or_else(
                || spec.cell_center(spec.cell_at(0)),
                |i| spec.cell_center(spec.cell_at(i)),
            )
    };
    [pick(lo + margin), pick(hi - margin)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn building_file_names_are_told_from_ros_map_yaml() {
        assert!(is_building_file(Path::new("a/b/two.building.yaml")));
        assert!(is_building_file(Path::new("TWO.Building.YML")));
        assert!(!is_building_file(Path::new("willow.yaml")));
        assert!(!is_building_file(Path::new("building.yaml")));
    }

    #[test]
    fn the_first_floor_keeps_the_buildings_seed_and_the_others_differ() {
        assert_eq!(floor_seed(7, 0), 7);
        assert_ne!(floor_seed(7, 1), floor_seed(7, 2));
        assert_ne!(floor_seed(7, 1), 7);
    }
}
