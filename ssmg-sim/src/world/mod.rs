//! The synthetic world: a floorplan (walls, rooms with types) and the object
//! instances in it, from a generator or from real floorplan files.
//!
//! Everything here is ground truth: the simulator renders it and scores episodes
//! against it; nothing of it reaches the navigator except through the sensors.

mod building;
mod generate;
mod load;
mod semantics;

use std::collections::VecDeque;

use glam::Vec3;
use nalgebra::Point2;
use serde::{Deserialize, Serialize};
use ssmg_map::{Cell, Grid, GridSpec, MapError};

pub use building::{
    Building, BuildingFault, BuildingField, CONNECTOR_CLEAR_M, CONNECTOR_M_PER_STEP, Connector,
    ConnectorKind, Floor, MAX_CONNECTOR_STEPS, MAX_FLOORS, MergedFloors, building_from_str,
    generate_building, is_building_file, load_building,
};
pub use generate::{BuildingKind, generate};
pub use load::{
    MAX_FLOORPLAN_BYTES, MAX_PLAN_M, R2V_DEFAULT_M_PER_PX, houseexpo_from_str, load_floorplan,
    load_houseexpo, load_r2v, load_rosmap, r2v_from_str,
};
pub use semantics::{CATEGORIES, Category, PLACEMENT, Placement, category, furnish};

/// Everything that can go wrong building a world.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A floorplan file was read but is malformed.
    #[error("{}: {problem}", path.display())]
    Format {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A building's floors and connectors do not fit together.
    #[error("{building}: {fault}")]
    Building {
        /// The building file (or the generator's name).
        building: String,
        /// What is wrong.
        fault: BuildingFault,
    },
    /// The plan has no usable free space (nothing the robot fits in).
    #[error("the floorplan has no free space the robot fits in")]
    NoFreeSpace,
    /// A map layer rejected the geometry.
    #[error(transparent)]
    Map(#[from] MapError),
}

/// A room's type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum RoomType {
    /// Sofas, a TV.
    LivingRoom,
    /// Cooking.
    Kitchen,
    /// Eating.
    DiningRoom,
    /// Sleeping.
    Bedroom,
    /// Bath, toilet, basin.
    Bathroom,
    /// Work.
    Office,
    /// Passing through.
    Corridor,
    /// Closets and storage rooms.
    Storage,
    /// Washing machines.
    Laundry,
    /// Outside, under a roof.
    Balcony,
    /// A room of no known use.
    Room,
}

impl RoomType {
    /// Every type.
    pub const ALL: [Self; 11] = [
        Self::LivingRoom,
        Self::Kitchen,
        Self::DiningRoom,
        Self::Bedroom,
        Self::Bathroom,
        Self::Office,
        Self::Corridor,
        Self::Storage,
        Self::Laundry,
        Self::Balcony,
        Self::Room,
    ];

    /// The name used in captions and descriptions.
    pub const fn name(self) -> &'static str {
        match self {
            Self::LivingRoom => "living room",
            Self::Kitchen => "kitchen",
            Self::DiningRoom => "dining room",
            Self::Bedroom => "bedroom",
            Self::Bathroom => "bathroom",
            Self::Office => "office",
            Self::Corridor => "corridor",
            Self::Storage => "storage room",
            Self::Laundry => "laundry room",
            Self::Balcony => "balcony",
            Self::Room => "room",
        }
    }
}

/// One room.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// Its type.
    pub kind: RoomType,
    /// The label in the source file (or the generator's name).
    pub label: String,
}

/// One object instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldObject {
    /// Instance id (index in [`World::objects`]).
    pub id: u32,
    /// Category (one of [`CATEGORIES`], or a fixture category of a real plan).
    pub category: String,
    /// Colour word.
    pub color: String,
    /// Material word.
    pub material: String,
    /// Lowest corner (metres; z from the floor).
    pub min: Vec3,
    /// Highest corner.
    pub max: Vec3,
    /// Index of its room in [`World::rooms`].
    pub room: usize,
    /// The object it stands on, if any (its footprint cells are the parent's).
    pub on: Option<u32>,
}

impl WorldObject {
    /// The centre of its footprint.
    pub fn center_xy(&self) -> Point2<f64> {
        Point2::new(
            f64::from(self.min.x + self.max.x) / 2.0,
            f64::from(self.min.y + self.max.y) / 2.0,
        )
    }

    /// Distance from a point to its footprint (0 inside).
    pub fn distance_xy(&self, p: Point2<f64>) -> f64 {
        let dx = (f64::from(self.min.x) - p.x)
            .max(p.x - f64::from(self.max.x))
            .max(0.0);
        let dy = (f64::from(self.min.y) - p.y)
            .max(p.y - f64::from(self.max.y))
            .max(0.0);
        dx.hypot(dy)
    }

    /// "a red wooden chair".
    pub fn phrase(&self) -> String {
        format!("a {} {} {}", self.color, self.material, self.category)
    }
}

/// Marks a cell with no room.
pub const NO_ROOM: u16 = u16::MAX;
/// Marks a cell with no object.
pub const NO_OBJECT: u32 = u32::MAX;

/// A building: walls, rooms, objects on a 5 cm grid.
#[derive(Debug, Clone)]
pub struct World {
    /// Where it came from (a file path, or `generated house seed 7`).
    pub source: String,
    /// Wall cells (and everything outside the building).
    pub walls: Grid<bool>,
    /// Room index per cell ([`NO_ROOM`] on walls).
    pub room_of: Grid<u16>,
    /// The rooms.
    pub rooms: Vec<Room>,
    /// The objects.
    pub objects: Vec<WorldObject>,
    /// Object id per cell footprint ([`NO_OBJECT`] elsewhere).
    pub object_of: Grid<u32>,
    /// Walls reach from the floor to this height.
    pub ceiling_m: f64,
}

/// The navigable cell a geodesic from `p` starts at: the nearest within 0.5 m (the
/// robot's centre may stand off the true mask by the base's noise).
pub(crate) fn snap_to_nav(nav: &Grid<bool>, p: Point2<f64>) -> Option<Cell> {
    let spec = nav.spec();
    let c = spec.cell_of(p)?;
    ssmg_plan::nearest_navigable(nav, c, (0.5 / spec.resolution_m()).ceil() as usize)
}

/// The robot's radius (the method's, as Habitat's `ObjectNav` agent's).
pub const AGENT_RADIUS_M: f64 = 0.17;

impl World {
    /// A world with walls and rooms and no objects yet.
    pub fn new(
        source: String,
        walls: Grid<bool>,
        room_of: Grid<u16>,
        rooms: Vec<Room>,
    ) -> Result<Self, WorldError> {
        if walls.spec() != room_of.spec() {
            return Err(WorldError::Map(MapError::MisalignedGrids(
                "walls and rooms".into(),
            )));
        }
        let object_of = Grid::new(*walls.spec(), NO_OBJECT);
        let w = Self {
            source,
            walls,
            room_of,
            rooms,
            objects: Vec::new(),
            object_of,
            ceiling_m: 2.5,
        };
        if !w.navigable().data().iter().any(|&b| b) {
            return Err(WorldError::NoFreeSpace);
        }
        Ok(w)
    }

    /// The grid geometry.
    pub fn spec(&self) -> &GridSpec {
        self.walls.spec()
    }

    /// Cells the robot cannot overlap: walls and object footprints.
    pub fn obstacles(&self) -> Grid<bool> {
        let data = self
            .walls
            .data()
            .iter()
            .zip(self.object_of.data())
            .map(|(&w, &o)| w || o != NO_OBJECT)
            .collect();
        Grid::from_vec(*self.spec(), data).unwrap_or_else(|_| self.walls.clone())
    }

    /// Cells where the robot's disc fits (centre at least the radius plus half a cell
    /// from every obstacle cell's centre, as the navigator's own maps define it).
    pub fn navigable(&self) -> Grid<bool> {
        let obstacles = self.obstacles();
        let dist = ssmg_map::distance_transform_m(&obstacles);
        let clearance = (AGENT_RADIUS_M + self.spec().resolution_m() / 2.0) as f32;
        let data = obstacles
            .data()
            .iter()
            .zip(dist.data())
            .map(|(&o, &d)| !o && d >= clearance)
            .collect();
        Grid::from_vec(*self.spec(), data).unwrap_or_else(|_| Grid::new(*self.spec(), false))
    }

    /// The largest 8-connected navigable component: where episodes start and targets
    /// are reachable.
    pub fn main_component(&self) -> Grid<bool> {
        largest_component(&self.navigable(), true)
    }

    /// The room at a point, if any.
    pub fn room_at(&self, p: Point2<f64>) -> Option<&Room> {
        let r = *self.room_of.at_point(p)?;
        self.rooms.get(usize::from(r))
    }

    /// Writes an object into the world (its footprint cells, unless it stands on
    /// another object). Returns its id.
    pub fn add_object(&mut self, mut object: WorldObject) -> u32 {
        let id = self.objects.len() as u32;
        object.id = id;
        let spec = *self.spec();
        if object.on.is_none() {
            for c in footprint_cells(&spec, object.min, object.max) {
                if let Some(v) = self.object_of.get_mut(c) {
                    *v = id;
                }
            }
        }
        self.objects.push(object);
        id
    }

    /// The objects standing on an object.
    pub fn children_of(&self, id: u32) -> impl Iterator<Item = &WorldObject> {
        self.objects.iter().filter(move |o| o.on == Some(id))
    }

    /// The viewpoints of an object: cells of `main` (the robot's component) within
    /// `radius_m` of its footprint that see its centre past the walls.
    pub fn viewpoints(&self, main: &Grid<bool>, id: u32, radius_m: f64) -> Vec<Point2<f64>> {
        let Some(o) = self.objects.get(id as usize) else {
            return Vec::new();
        };
        let spec = self.spec();
        // The radius plus up to 1.5 m of footprint around the object's centre.
        let half = ((radius_m + 1.5) / spec.resolution_m()).ceil() as usize;
        spec.window_around(o.center_xy(), half)
            .into_iter()
            .flat_map(|w| w.cells())
            .map(|c| (c, spec.cell_center(c)))
            .filter(|&(c, p)| {
                main.get(c) == Some(&true)
                    && o.distance_xy(p) <= radius_m
                    && self.line_of_sight(p, o.center_xy())
            })
            .map(|(_, p)| p)
            .collect()
    }

    /// Whether the straight segment between two points crosses a wall cell.
    pub fn line_of_sight(&self, a: Point2<f64>, b: Point2<f64>) -> bool {
        let n = ((b - a).norm() / (self.spec().resolution_m() / 2.0)).ceil() as usize;
        (0..=n).all(|k| {
            let p = a + (b - a) * (k as f64 / n.max(1) as f64);
            self.walls.at_point(p) != Some(&true)
        })
    }
}

/// The largest connected component of a mask (8-connected if `eight`, else
/// 4-connected); ties go to the component found first in row-major order.
pub(crate) fn largest_component(mask: &Grid<bool>, eight: bool) -> Grid<bool> {
    let spec = *mask.spec();
    let mut label = vec![u32::MAX; spec.len()];
    let (mut best, mut best_n, mut next) = (u32::MAX, 0usize, 0u32);
    let steps: &[(i64, i64)] = if eight {
        &[
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ]
    } else {
        &[(1, 0), (-1, 0), (0, 1), (0, -1)]
    };
    for s in 0..spec.len() {
        if !mask.data()[s] || label[s] != u32::MAX {
            continue;
        }
        let mut n = 0;
        let mut q = VecDeque::from([s]);
        label[s] = next;
        while let Some(i) = q.pop_front() {
            n += 1;
            let c = spec.cell_at(i);
            for (dx, dy) in steps {
                let Some(j) = spec
                    .cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy)
                    .and_then(|nc| spec.index(nc))
                else {
                    continue;
                };
                if mask.data()[j] && label[j] == u32::MAX {
                    label[j] = next;
                    q.push_back(j);
                }
            }
        }
        if n > best_n {
            (best, best_n) = (next, n);
        }
        next += 1;
    }
    let data = label
        .iter()
        .map(|&l| l == best && best != u32::MAX)
        .collect();
    Grid::from_vec(spec, data).unwrap_or_else(|_| Grid::new(spec, false))
}

/// Cells whose centres lie inside a box's footprint (at least the cell of its centre).
pub fn footprint_cells(spec: &GridSpec, min: Vec3, max: Vec3) -> Vec<Cell> {
    let mut out = Vec::new();
    let res = spec.resolution_m();
    let o = spec.origin_xy();
    let ix0 = ((f64::from(min.x) - o[0]) / res).floor().max(0.0) as usize;
    let iy0 = ((f64::from(min.y) - o[1]) / res).floor().max(0.0) as usize;
    let ix1 = (((f64::from(max.x) - o[0]) / res).ceil() as usize).min(spec.width());
    let iy1 = (((f64::from(max.y) - o[1]) / res).ceil() as usize).min(spec.height());
    for iy in iy0..iy1 {
        for ix in ix0..ix1 {
            let c = Cell::new(ix, iy);
            let p = spec.cell_center(c);
            if p.x >= f64::from(min.x)
                && p.x <= f64::from(max.x)
                && p.y >= f64::from(min.y)
                && p.y <= f64::from(max.y)
            {
                out.push(c);
            }
        }
    }
    if out.is_empty() {
        let c = Point2::new(
            f64::from(min.x + max.x) / 2.0,
            f64::from(min.y + max.y) / 2.0,
        );
        out.extend(spec.cell_of(c));
    }
    out
}
