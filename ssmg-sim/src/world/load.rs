//! Worlds from real floorplan files: `HouseExpo` JSON, Raster-to-Vector TSV, ROS
//! `map_server` maps.

use std::collections::VecDeque;
use std::path::Path;

use glam::Vec3;
use nalgebra::Point2;
use serde::Deserialize;
use ssmg_map::{Cell, CellState, Grid, GridSpec, MapError, RosMap};

use super::{
    NO_OBJECT, NO_ROOM, Room, RoomType, World, WorldError, WorldObject, furnish, semantics,
};

/// Raster-to-Vector plans are in image pixels with no scale. At 0.018 m per pixel the
/// median door of the shipped plans is 0.85 m wide and the median plan 8 m across (a
/// Japanese apartment of the dataset's kind).
pub const R2V_DEFAULT_M_PER_PX: f64 = 0.018;

const RES: f64 = 0.05;

/// The largest building side any loader accepts, metres: one limit for every source,
/// checked before the world's grids are allocated.
pub const MAX_PLAN_M: f64 = 200.0;

/// Any of the supported files, by extension: `.json` `HouseExpo`, `.txt`/`.tsv`
/// Raster-to-Vector (at the default scale), `.yaml` ROS map. Furnished with `seed`.
/// A building of several floors is read by [`super::load_building`].
pub fn load_floorplan(path: &Path, seed: u64) -> Result<World, WorldError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("json") => load_houseexpo(path, seed),
        Some("txt" | "tsv") => load_r2v(path, R2V_DEFAULT_M_PER_PX, seed),
        Some("yaml" | "yml") => load_rosmap(path, seed),
        _ => Err(WorldError::Format {
            path: path.to_path_buf(),
            problem: "unknown floorplan format (expected .json, .txt, .tsv or .yaml)".into(),
        }),
    }
}

/// A floorplan file (`HouseExpo` JSON, Raster-to-Vector TSV) is at most this large: the
/// largest in the shared sets is under 100 kB.
pub const MAX_FLOORPLAN_BYTES: u64 = 16 << 20;

fn read(path: &Path) -> Result<String, WorldError> {
    ssmg_map::read_text_capped(path, MAX_FLOORPLAN_BYTES).map_err(|e| match e {
        MapError::Io { path, source } => WorldError::Io { path, source },
        other => format_err(path, other.to_string()),
    })
}

fn format_err(path: &Path, problem: impl Into<String>) -> WorldError {
    WorldError::Format {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

#[derive(Deserialize)]
struct HouseExpo {
    verts: Vec<[f64; 2]>,
    #[serde(default)]
    room_category: std::collections::BTreeMap<String, Vec<[f64; 4]>>,
}

fn houseexpo_type(name: &str) -> RoomType {
    match name.to_ascii_lowercase().as_str() {
        "living_room" | "lounge" => RoomType::LivingRoom,
        "kitchen" => RoomType::Kitchen,
        "dining_room" => RoomType::DiningRoom,
        "bedroom" | "child_room" | "guest_room" => RoomType::Bedroom,
        "bathroom" | "toilet" => RoomType::Bathroom,
        "office" => RoomType::Office,
        "hallway" | "hall" | "lobby" | "corridor" => RoomType::Corridor,
        "storage" | "garage" => RoomType::Storage,
        "balcony" => RoomType::Balcony,
        _ => RoomType::Room,
    }
}

/// A `HouseExpo` house: the polygon is the free space; room boxes label it (the
/// smallest box holding a cell wins; unlabelled cells take the nearest label).
pub fn load_houseexpo(path: &Path, seed: u64) -> Result<World, WorldError> {
    houseexpo_from_str(&read(path)?, path, seed)
}

/// [`load_houseexpo`] of text already read (`path` names it in errors).
pub fn houseexpo_from_str(text: &str, path: &Path, seed: u64) -> Result<World, WorldError> {
    let h: HouseExpo = serde_json::from_str(text)
        .map_err(|e| format_err(path, format!("not a HouseExpo JSON: {e}")))?;
    if h.verts.len() < 3 || h.verts.iter().flatten().any(|v| !v.is_finite()) {
        return Err(format_err(
            path,
            "the polygon needs at least 3 finite vertices",
        ));
    }
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for v in &h.verts {
        for k in 0..2 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    if hi[0] - lo[0] > MAX_PLAN_M || hi[1] - lo[1] > MAX_PLAN_M {
        return Err(format_err(
            path,
            format!("the house is larger than {MAX_PLAN_M} m"),
        ));
    }
    let spec = GridSpec::new(
        RES,
        [lo[0] - 0.5, lo[1] - 0.5],
        ((hi[0] - lo[0] + 1.0) / RES) as usize,
        ((hi[1] - lo[1] + 1.0) / RES) as usize,
    )?;
    let free = scanline_fill(&spec, &h.verts);
    let mut rooms = Vec::new();
    let mut boxes: Vec<([f64; 4], usize)> = Vec::new();
    for (name, list) in &h.room_category {
        for b in list {
            boxes.push((*b, rooms.len()));
            rooms.push(Room {
                kind: houseexpo_type(name),
                label: name.clone(),
            });
        }
    }
    if rooms.is_empty() {
        rooms.push(Room {
            kind: RoomType::Room,
            label: "room".into(),
        });
    }
    let mut room_of = Grid::new(spec, NO_ROOM);
    for i in 0..spec.len() {
        if !free.data()[i] {
            continue;
        }
        let p = spec.cell_center(spec.cell_at(i));
        let best = boxes
            .iter()
            .filter(|(b, _)| {
                p.x >= b[0].min(b[2])
                    && p.x <= b[0].max(b[2])
                    && p.y >= b[1].min(b[3])
                    && p.y <= b[1].max(b[3])
            })
            .min_by(|a, b| area(&a.0).total_cmp(&area(&b.0)));
        if let Some((_, r)) = best {
            room_of.data_mut()[i] = *r as u16;
        }
    }
    spread_labels(&free, &mut room_of, 0);
    let walls = Grid::from_vec(spec, free.data().iter().map(|f| !f).collect())?;
    let mut world = World::new(path.display().to_string(), walls, room_of, rooms)?;
    furnish(&mut world, seed);
    Ok(world)
}

fn area(b: &[f64; 4]) -> f64 {
    (b[2] - b[0]).abs() * (b[3] - b[1]).abs()
}

/// Cells whose centres are inside the polygon (even-odd rule), one scanline per row.
fn scanline_fill(spec: &GridSpec, verts: &[[f64; 2]]) -> Grid<bool> {
    let mut g = Grid::new(*spec, false);
    let n = verts.len();
    for iy in 0..spec.height() {
        let y = spec.cell_center(Cell::new(0, iy)).y;
        let mut xs: Vec<f64> = (0..n)
            .filter_map(|k| {
                let (a, b) = (verts[k], verts[(k + 1) % n]);
                ((a[1] <= y) != (b[1] <= y))
                    .then(|| a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]))
            })
            .collect();
        xs.sort_by(f64::total_cmp);
        for pair in xs.chunks_exact(2) {
            for ix in 0..spec.width() {
                let x = spec.cell_center(Cell::new(ix, iy)).x;
                if x >= pair[0]
                    && x <= pair[1]
                    && let Some(v) = g.get_mut(Cell::new(ix, iy))
                {
                    *v = true;
                }
            }
        }
    }
    g
}

/// Gives every free cell without a room the room of the nearest labelled free cell
/// (breadth first); with no labels at all, room `fallback`.
fn spread_labels(free: &Grid<bool>, room_of: &mut Grid<u16>, fallback: u16) {
    let spec = *free.spec();
    let mut q: VecDeque<usize> = (0..spec.len())
        .filter(|&i| free.data()[i] && room_of.data()[i] != NO_ROOM)
        .collect();
    if q.is_empty() {
        for i in 0..spec.len() {
            if free.data()[i] {
                room_of.data_mut()[i] = fallback;
            }
        }
        return;
    }
    while let Some(i) = q.pop_front() {
        let c = spec.cell_at(i);
        let r = room_of.data()[i];
        for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let Some(n) = spec.cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy) else {
                continue;
            };
            let Some(j) = spec.index(n) else { continue };
            if free.data()[j] && room_of.data()[j] == NO_ROOM {
                room_of.data_mut()[j] = r;
                q.push_back(j);
            }
        }
    }
}

fn r2v_type(name: &str) -> Option<RoomType> {
    Some(match name {
        "living_room" => RoomType::LivingRoom,
        "kitchen" => RoomType::Kitchen,
        "dining_room" => RoomType::DiningRoom,
        "bedroom" => RoomType::Bedroom,
        "bathroom" | "restroom" => RoomType::Bathroom,
        "washing_room" | "laundry_room" => RoomType::Laundry,
        "closet" => RoomType::Storage,
        "balcony" => RoomType::Balcony,
        "corridor" => RoomType::Corridor,
        "office" => RoomType::Office,
        _ => return None,
    })
}

fn r2v_fixture(name: &str) -> Option<&'static str> {
    Some(match name {
        "bathtub" => "bathtub",
        "cooking_counter" => "kitchen counter",
        "toilet" => "toilet",
        "washing_basin" => "washbasin",
        _ => return None,
    })
}

/// A Raster-to-Vector plan at `m_per_px`: walls drawn 0.16 m thick (closing the gaps
/// of a few pixels where segments do not quite meet), the outside (what the border
/// floods to with the doors shut) removed, doors cut through the walls, and of an
/// image holding several units only the largest kept; each free cell joins
/// the room whose label seed is nearest along the free space; bathtubs, cooking
/// counters, toilets and basins become objects.
pub fn load_r2v(path: &Path, m_per_px: f64, seed: u64) -> Result<World, WorldError> {
    r2v_from_str(&read(path)?, path, m_per_px, seed)
}

/// [`load_r2v`] of text already read (`path` names it in errors).
pub fn r2v_from_str(
    text: &str,
    path: &Path,
    m_per_px: f64,
    seed: u64,
) -> Result<World, WorldError> {
    if !(m_per_px.is_finite() && m_per_px > 0.0 && m_per_px < 1.0) {
        return Err(format_err(
            path,
            format!("scale {m_per_px} m/px out of range"),
        ));
    }
    let items = parse_r2v(path, text)?;
    let plan = R2vFrame::of(&items, m_per_px).ok_or_else(|| {
        format_err(
            path,
            format!("the plan is larger than {MAX_PLAN_M} m at this scale"),
        )
    })?;
    let free = r2v_free_space(&plan, &items)?;
    let (rooms, room_of) = r2v_rooms(&plan, &items, &free);
    let wall_grid = Grid::from_vec(plan.spec, free.data().iter().map(|f| !f).collect())?;
    let mut world = World::new(path.display().to_string(), wall_grid, room_of, rooms)?;
    let mut rng = crate::rng::Rng::stream(seed, "fixtures");
    for (v, c) in &items {
        if let Some(cat) = r2v_fixture(c).and_then(semantics::category) {
            place_fixture(
                &mut world,
                cat,
                plan.to_world(v[0], v[1]),
                plan.to_world(v[2], v[3]),
                &mut rng,
            );
        }
    }
    furnish(&mut world, seed);
    Ok(world)
}

/// One line of a Raster-to-Vector file: the segment's or box's two corners (image
/// pixels) and its class.
type R2vItem = ([f64; 4], String);

/// The lines of a Raster-to-Vector file: `x1 y1 x2 y2 class ...`, tab-separated.
fn parse_r2v(path: &Path, text: &str) -> Result<Vec<R2vItem>, WorldError> {
    let mut items = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let parts: Vec<&str> = line.split('\t').map(str::trim).collect();
        if parts.len() < 5 {
            return Err(format_err(
                path,
                format!("line {}: expected 5 or more tab-separated fields", n + 1),
            ));
        }
        let mut v = [0.0; 4];
        for k in 0..4 {
            v[k] = parts[k]
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    format_err(
                        path,
                        format!("line {}: `{}` is not a number", n + 1, parts[k]),
                    )
                })?;
        }
        items.push((v, parts[4].to_owned()));
    }
    if !items.iter().any(|(_, c)| c == "wall") {
        return Err(format_err(path, "no walls"));
    }
    Ok(items)
}

/// A plan's frame: x from its smallest x, y up from its largest (image y grows down),
/// and the grid over it with half a metre of margin.
struct R2vFrame {
    lo_x: f64,
    hi_y: f64,
    m_per_px: f64,
    spec: GridSpec,
}

impl R2vFrame {
    /// `None` when the plan is larger than [`MAX_PLAN_M`] at this scale.
    fn of(items: &[R2vItem], m_per_px: f64) -> Option<Self> {
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for (v, _) in items {
            lo = [lo[0].min(v[0]).min(v[2]), lo[1].min(v[1]).min(v[3])];
            hi = [hi[0].max(v[0]).max(v[2]), hi[1].max(v[1]).max(v[3])];
        }
        let (w_m, h_m) = ((hi[0] - lo[0]) * m_per_px, (hi[1] - lo[1]) * m_per_px);
        if w_m > MAX_PLAN_M || h_m > MAX_PLAN_M {
            return None;
        }
        let spec = GridSpec::new(
            RES,
            [-0.5, -0.5],
            ((w_m + 1.0) / RES) as usize,
            ((h_m + 1.0) / RES) as usize,
        )
        .ok()?;
        Some(Self {
            lo_x: lo[0],
            hi_y: hi[1],
            m_per_px,
            spec,
        })
    }

    fn to_world(&self, x: f64, y: f64) -> Point2<f64> {
        Point2::new(
            (x - self.lo_x) * self.m_per_px,
            (self.hi_y - y) * self.m_per_px,
        )
    }

    /// Sets the cells within `half_m` (square) of the segment from `a` to `b`.
    fn stamp(&self, g: &mut Grid<bool>, a: Point2<f64>, b: Point2<f64>, half_m: f64, value: bool) {
        let spec = self.spec;
        let half = (half_m / RES).ceil() as usize + 1;
        let n = ((b - a).norm() / (RES / 2.0)).ceil() as usize;
        for k in 0..=n {
            let p = a + (b - a) * (k as f64 / n.max(1) as f64);
            for c in spec
                .window_around(p, half)
                .into_iter()
                .flat_map(|w| w.cells())
            {
                if (spec.cell_center(c) - p).abs().max() <= half_m
                    && let Some(v) = g.get_mut(c)
                {
                    *v = value;
                }
            }
        }
    }

    /// Stamps every item of class `class`.
    fn stamp_all(
        &self,
        g: &mut Grid<bool>,
        items: &[R2vItem],
        class: &str,
        half_m: f64,
        value: bool,
    ) {
        for (v, c) in items {
            if c == class {
                self.stamp(
                    g,
                    self.to_world(v[0], v[1]),
                    self.to_world(v[2], v[3]),
                    half_m,
                    value,
                );
            }
        }
    }
}

/// The free space: inside the walls, doors cut through them, the largest unit.
fn r2v_free_space(plan: &R2vFrame, items: &[R2vItem]) -> Result<Grid<bool>, WorldError> {
    let spec = plan.spec;
    let mut walls = Grid::new(spec, false);
    plan.stamp_all(&mut walls, items, "wall", 0.08, true);
    // The outside is flooded with the doors still shut (the entrance door would let
    // the flood in); then the doors open.
    let outside = flood_from_border(&walls);
    plan.stamp_all(&mut walls, items, "door", 0.12, false);
    let free = Grid::from_vec(
        spec,
        walls
            .data()
            .iter()
            .zip(outside.data())
            .map(|(&w, &o)| !w && !o)
            .collect(),
    )?;
    // Some images hold several units (floors drawn side by side): keep the largest.
    Ok(super::largest_component(&free, false))
}

/// The cells 4-connected to the grid's border without crossing a wall.
fn flood_from_border(walls: &Grid<bool>) -> Grid<bool> {
    let spec = *walls.spec();
    let mut outside = Grid::new(spec, false);
    let mut q: VecDeque<Cell> = VecDeque::new();
    for ix in 0..spec.width() {
        q.push_back(Cell::new(ix, 0));
        q.push_back(Cell::new(ix, spec.height() - 1));
    }
    for iy in 0..spec.height() {
        q.push_back(Cell::new(0, iy));
        q.push_back(Cell::new(spec.width() - 1, iy));
    }
    while let Some(c) = q.pop_front() {
        if walls[c] || outside[c] {
            continue;
        }
        if let Some(v) = outside.get_mut(c) {
            *v = true;
        }
        for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            if let Some(n) = spec.cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy) {
                q.push_back(n);
            }
        }
    }
    outside
}

/// Rooms from the label items (a seed at each label's centre on free space; one
/// generic room without labels), every free cell joining the nearest seed.
fn r2v_rooms(plan: &R2vFrame, items: &[R2vItem], free: &Grid<bool>) -> (Vec<Room>, Grid<u16>) {
    let spec = plan.spec;
    let mut rooms = Vec::new();
    let mut room_of = Grid::new(spec, NO_ROOM);
    for (v, c) in items {
        let Some(kind) = r2v_type(c) else { continue };
        let p = plan.to_world(f64::midpoint(v[0], v[2]), f64::midpoint(v[1], v[3]));
        if let Some(cell) = spec.cell_of(p).filter(|c| free[*c]) {
            room_of[cell] = rooms.len() as u16;
            rooms.push(Room {
                kind,
                label: c.clone(),
            });
        }
    }
    if rooms.is_empty() {
        rooms.push(Room {
            kind: RoomType::Room,
            label: "room".into(),
        });
    }
    spread_labels(free, &mut room_of, 0);
    (rooms, room_of)
}

/// A fixture drawn as the box from `a` to `b` becomes an object, its sides that touch
/// a wall pulled back a cell at a time; one mostly in walls, or that shrinks to
/// nothing, is left out.
fn place_fixture(
    world: &mut World,
    cat: &semantics::Category,
    a: Point2<f64>,
    b: Point2<f64>,
    rng: &mut crate::rng::Rng,
) {
    let mut min = Vec3::new(a.x.min(b.x) as f32, a.y.min(b.y) as f32, 0.0);
    let mut max = Vec3::new(a.x.max(b.x) as f32, a.y.max(b.y) as f32, cat.size_m[2]);
    let blocked = |w: &World, c: &Cell| w.walls[*c] || w.object_of[*c] != NO_OBJECT;
    let cells = super::footprint_cells(world.spec(), min, max);
    let clear = cells.iter().filter(|c| !blocked(world, c)).count();
    // Fixtures drawn into a wall by a pixel or two are fine; ones mostly in walls are not.
    if clear * 10 < cells.len() * 7 {
        return;
    }
    let step = RES as f32;
    for _ in 0..12 {
        let fp = super::footprint_cells(world.spec(), min, max);
        if !fp.iter().any(|c| blocked(world, c)) {
            break;
        }
        let side = |lo: Vec3, hi: Vec3| {
            super::footprint_cells(world.spec(), lo, hi)
                .iter()
                .any(|c| blocked(world, c))
        };
        if side(min, Vec3::new(min.x + step, max.y, max.z)) {
            min.x += step;
        }
        if side(Vec3::new(max.x - step, min.y, 0.0), max) {
            max.x -= step;
        }
        if side(min, Vec3::new(max.x, min.y + step, max.z)) {
            min.y += step;
        }
        if side(Vec3::new(min.x, max.y - step, 0.0), max) {
            max.y -= step;
        }
    }
    if min.x + 0.1 >= max.x
        || min.y + 0.1 >= max.y
        || super::footprint_cells(world.spec(), min, max)
            .iter()
            .any(|c| blocked(world, c))
    {
        return;
    }
    let room = world
        .room_of
        .at_point(Point2::new(
            f64::from(min.x + max.x) / 2.0,
            f64::from(min.y + max.y) / 2.0,
        ))
        .copied()
        .filter(|r| *r != NO_ROOM)
        .unwrap_or(0);
    let color = (*rng.pick(cat.colors).unwrap_or(&"white")).to_owned();
    let material = (*rng.pick(cat.materials).unwrap_or(&"ceramic")).to_owned();
    world.add_object(WorldObject {
        id: 0,
        category: cat.name.to_owned(),
        color,
        material,
        min,
        max,
        room: usize::from(room),
        on: None,
    });
}

/// A ROS map: free cells are free, occupied and unknown cells are walls; resampled to
/// 5 cm (a target cell is a wall if any source cell in it is). Rooms: cells with at
/// least 0.6 m of clearance split into regions at doorways; every free cell joins the
/// nearest region; elongated regions are corridors, the others take house or office
/// types by the map's size (over 300 m^2 of free space: office types), largest first.
pub fn load_rosmap(path: &Path, seed: u64) -> Result<World, WorldError> {
    let map = RosMap::load(path).map_err(|e| format_err(path, e.to_string()))?;
    let states = map.states();
    let src = *states.spec();
    let o = src.origin_xy();
    let (w_m, h_m) = (
        src.width() as f64 * src.resolution_m(),
        src.height() as f64 * src.resolution_m(),
    );
    if w_m > MAX_PLAN_M || h_m > MAX_PLAN_M {
        return Err(format_err(
            path,
            format!("the map is {w_m:.0} x {h_m:.0} m, larger than {MAX_PLAN_M} m"),
        ));
    }
    let spec = GridSpec::new(
        RES,
        o,
        (w_m / RES).ceil() as usize,
        (h_m / RES).ceil() as usize,
    )?;
    let mut any_free = Grid::new(spec, false);
    let mut any_blocked = Grid::new(spec, false);
    for i in 0..src.len() {
        let p = src.cell_center(src.cell_at(i));
        let Some(c) = spec.cell_of(p) else { continue };
        match states.data()[i] {
            CellState::Free => any_free[c] = true,
            _ => any_blocked[c] = true,
        }
    }
    // Coarser sources leave target cells with no sample: take the state at their centre.
    for i in 0..spec.len() {
        let c = spec.cell_at(i);
        if !any_free[c] && !any_blocked[c] {
            let s = states.at_point(spec.cell_center(c)).copied();
            any_free[c] = s == Some(CellState::Free);
        }
    }
    let free = Grid::from_vec(
        spec,
        any_free
            .data()
            .iter()
            .zip(any_blocked.data())
            .map(|(&f, &b)| f && !b)
            .collect(),
    )?;
    let (room_of, rooms) = segment_rooms(&free, &mut crate::rng::Rng::stream(seed, "rooms"));
    let walls = Grid::from_vec(spec, free.data().iter().map(|f| !f).collect())?;
    let mut world = World::new(path.display().to_string(), walls, room_of, rooms)?;
    furnish(&mut world, seed);
    Ok(world)
}

/// A segment larger than this, square metres, is a hall (a warehouse floor, an open-plan
/// office, a corridor network): it is split into zones of about [`ZONE_M2`], so that it
/// is furnished by area rather than once like a room.
const HALL_M2: f64 = 150.0;

/// The area of a hall's zone, square metres.
const ZONE_M2: f64 = 100.0;

/// Splits each hall (see [`HALL_M2`]) of the labelled core cells into zones: seeds by
/// farthest-point sampling over the hall (steps between 4-neighbours), cells to the
/// nearest seed. The first zone keeps the hall's id, the others are appended; `sizes`
/// follows (cells, widest clearance). Deterministic: no draw from the seeded stream,
/// so the rooms of maps without halls are as before.
fn split_halls(room_of: &mut Grid<u16>, sizes: &mut Vec<(usize, f32)>, dist: &Grid<f32>) {
    let spec = *room_of.spec();
    let cell_m2 = spec.resolution_m().powi(2);
    for r in 0..sizes.len() {
        let area = sizes[r].0 as f64 * cell_m2;
        let zones = (area / ZONE_M2).round() as usize;
        if area <= HALL_M2 || sizes.len() + zones > usize::from(NO_ROOM) - 1 {
            continue;
        }
        let r16 = r as u16;
        let inside: Vec<usize> = (0..spec.len())
            .filter(|&i| room_of.data()[i] == r16)
            .collect();
        let Some(&first) = inside.first() else {
            continue;
        };
        // Hops from the nearest seed so far, over the hall's cells.
        let mut hops = vec![u32::MAX; spec.len()];
        let mut zone_of = vec![0u16; spec.len()];
        flood(room_of, r16, &mut hops, &mut zone_of, first, 0);
        let mut seeds = 1;
        while seeds < zones {
            let Some(&far) = inside
                .iter()
                .max_by_key(|&&i| (hops[i], std::cmp::Reverse(i)))
            else {
                break;
            };
            if hops[far] == 0 {
                break;
            }
            flood(room_of, r16, &mut hops, &mut zone_of, far, seeds as u16);
            seeds += 1;
        }
        let base = sizes.len();
        let mut zone_sizes = vec![(0usize, 0f32); seeds];
        for &i in &inside {
            let z = usize::from(zone_of[i]);
            zone_sizes[z].0 += 1;
            zone_sizes[z].1 = zone_sizes[z].1.max(dist.data()[i]);
            if z > 0 {
                room_of.data_mut()[i] = (base + z - 1) as u16;
            }
        }
        sizes[r] = zone_sizes[0];
        sizes.extend_from_slice(&zone_sizes[1..]);
    }
}

/// Breadth-first from cell `seed` over the cells of room `r`, giving zone `zone` to
/// every cell it brings closer (in hops) than the seeds before it.
fn flood(
    room_of: &Grid<u16>,
    r: u16,
    hops: &mut [u32],
    zone_of: &mut [u16],
    seed: usize,
    zone: u16,
) {
    let spec = *room_of.spec();
    hops[seed] = 0;
    zone_of[seed] = zone;
    let mut q = VecDeque::from([seed]);
    while let Some(i) = q.pop_front() {
        let c = spec.cell_at(i);
        for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let Some(j) = spec
                .cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy)
                .and_then(|nc| spec.index(nc))
            else {
                continue;
            };
            if room_of.data()[j] == r && hops[i] + 1 < hops[j] {
                hops[j] = hops[i] + 1;
                zone_of[j] = zone_of[i];
                q.push_back(j);
            }
        }
    }
}

fn segment_rooms(free: &Grid<bool>, rng: &mut crate::rng::Rng) -> (Grid<u16>, Vec<Room>) {
    let spec = *free.spec();
    let blocked = Grid::from_vec(spec, free.data().iter().map(|f| !f).collect())
        .unwrap_or_else(|_| Grid::new(spec, true));
    let dist = ssmg_map::distance_transform_m(&blocked);
    let core: Vec<bool> = (0..spec.len())
        .map(|i| free.data()[i] && dist.data()[i] >= 0.6)
        .collect();
    let mut room_of = Grid::new(spec, NO_ROOM);
    let mut sizes: Vec<(usize, f32)> = Vec::new();
    for s in 0..spec.len() {
        if !core[s] || room_of.data()[s] != NO_ROOM || sizes.len() >= usize::from(NO_ROOM) - 1 {
            continue;
        }
        let r = sizes.len() as u16;
        let (mut n, mut widest) = (0usize, 0f32);
        let mut q = VecDeque::from([s]);
        room_of.data_mut()[s] = r;
        while let Some(i) = q.pop_front() {
            n += 1;
            widest = widest.max(dist.data()[i]);
            let c = spec.cell_at(i);
            for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                let Some(nc) = spec.cell_from_signed(c.ix as i64 + dx, c.iy as i64 + dy) else {
                    continue;
                };
                let Some(j) = spec.index(nc) else { continue };
                if core[j] && room_of.data()[j] == NO_ROOM {
                    room_of.data_mut()[j] = r;
                    q.push_back(j);
                }
            }
        }
        sizes.push((n, widest));
    }
    split_halls(&mut room_of, &mut sizes, &dist);
    spread_labels(free, &mut room_of, 0);
    let free_area = free.data().iter().filter(|&&b| b).count() as f64 * RES * RES;
    let office = free_area > 300.0;
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(sizes[i].0));
    let house = [
        RoomType::LivingRoom,
        RoomType::Kitchen,
        RoomType::Bedroom,
        RoomType::Bathroom,
        RoomType::DiningRoom,
        RoomType::Bedroom,
        RoomType::Office,
        RoomType::Storage,
        RoomType::Laundry,
    ];
    let work = [
        RoomType::Office,
        RoomType::Office,
        RoomType::Kitchen,
        RoomType::Bathroom,
        RoomType::Room,
        RoomType::Storage,
        RoomType::Office,
    ];
    let table: &[RoomType] = if office { &work } else { &house };
    let mut rooms = vec![
        Room {
            kind: RoomType::Room,
            label: "room".into()
        };
        sizes.len().max(1)
    ];
    let mut k = 0;
    for &i in &order {
        let (n, widest) = sizes[i];
        // Elongated: the area is much more than a disc of the widest clearance.
        let elongated =
            n as f64 * RES * RES > 6.0 * std::f64::consts::PI * f64::from(widest).powi(2);
        let kind = if elongated {
            RoomType::Corridor
        } else {
            let t = table
                .get(k)
                .copied()
                .unwrap_or_else(|| *rng.pick(table).unwrap_or(&RoomType::Room));
            k += 1;
            t
        };
        rooms[i] = Room {
            kind,
            label: format!("{} {i}", kind.name()),
        };
    }
    (room_of, rooms)
}
