//! Object categories and the room-conditioned placement table, and furnishing a world
//! with them. This table is the world's ground truth; the simulated reasoner has its
//! own, separately written commonsense table (`sim::commonsense`).

use glam::Vec3;
use nalgebra::Point2;
use ssmg_map::{Cell, Grid};

use super::{NO_OBJECT, RoomType, World, WorldObject, footprint_cells};
use crate::rng::Rng;

/// An object category: its typical size and looks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Category {
    /// The name.
    pub name: &'static str,
    /// Width along the wall, depth away from it, height (metres).
    pub size_m: [f32; 3],
    /// Stands against a wall (else free-standing, or on another object).
    pub against_wall: bool,
    /// Stands on an object of this category, if any.
    pub on: Option<&'static str>,
    /// Materials it comes in.
    pub materials: &'static [&'static str],
    /// Colours it comes in.
    pub colors: &'static [&'static str],
}

const WOOD: &[&str] = &["wooden"];
const SOFT: &[&str] = &["fabric", "leather"];
const HARD: &[&str] = &["metal", "plastic"];
const CER: &[&str] = &["ceramic"];
const NEUTRAL: &[&str] = &["white", "black", "grey", "brown", "beige"];
const BRIGHT: &[&str] = &["red", "blue", "green", "yellow", "white", "black"];
const WHITE: &[&str] = &["white"];
const STEEL: &[&str] = &["white", "silver", "black"];

macro_rules! cat {
    ($n:literal, $w:literal, $d:literal, $h:literal, $wall:literal, $on:expr, $m:expr, $c:expr) => {
        Category {
            name: $n,
            size_m: [$w, $d, $h],
            against_wall: $wall,
            on: $on,
            materials: $m,
            colors: $c,
        }
    };
}

/// The categories the generator and the placement table use (40).
pub const CATEGORIES: [Category; 40] = [
    cat!("bed", 1.6, 2.0, 0.6, true, None, WOOD, NEUTRAL),
    cat!("nightstand", 0.45, 0.4, 0.55, true, None, WOOD, NEUTRAL),
    cat!("wardrobe", 1.2, 0.6, 2.0, true, None, WOOD, NEUTRAL),
    cat!("dresser", 1.0, 0.5, 0.9, true, None, WOOD, NEUTRAL),
    cat!("desk", 1.2, 0.6, 0.75, true, None, WOOD, NEUTRAL),
    cat!("office chair", 0.6, 0.6, 1.0, false, None, HARD, BRIGHT),
    cat!("bookshelf", 0.9, 0.35, 1.8, true, None, WOOD, NEUTRAL),
    cat!(
        "lamp",
        0.3,
        0.3,
        0.5,
        false,
        Some("nightstand"),
        HARD,
        BRIGHT
    ),
    cat!("sofa", 2.0, 0.9, 0.85, true, None, SOFT, BRIGHT),
    cat!("armchair", 0.85, 0.85, 0.9, true, None, SOFT, BRIGHT),
    cat!("coffee table", 1.1, 0.6, 0.45, false, None, WOOD, NEUTRAL),
    cat!("tv stand", 1.5, 0.45, 0.5, true, None, WOOD, NEUTRAL),
    cat!(
        "tv",
        1.2,
        0.1,
        0.7,
        false,
        Some("tv stand"),
        HARD,
        &["black"]
    ),
    cat!("potted plant", 0.45, 0.45, 1.0, true, None, CER, &["green"]),
    cat!("refrigerator", 0.7, 0.7, 1.8, true, None, HARD, STEEL),
    cat!("stove", 0.6, 0.6, 0.9, true, None, HARD, STEEL),
    cat!("kitchen counter", 1.8, 0.6, 0.9, true, None, WOOD, NEUTRAL),
    cat!("sink", 0.8, 0.6, 0.9, true, None, HARD, STEEL),
    cat!("dishwasher", 0.6, 0.6, 0.85, true, None, HARD, STEEL),
    cat!(
        "microwave",
        0.5,
        0.4,
        0.3,
        false,
        Some("kitchen counter"),
        HARD,
        STEEL
    ),
    cat!(
        "kettle",
        0.2,
        0.2,
        0.25,
        false,
        Some("kitchen counter"),
        HARD,
        BRIGHT
    ),
    cat!("dining table", 1.6, 0.9, 0.75, false, None, WOOD, NEUTRAL),
    cat!("chair", 0.45, 0.45, 0.9, false, None, WOOD, NEUTRAL),
    cat!("toilet", 0.4, 0.7, 0.75, true, None, CER, WHITE),
    cat!("bathtub", 1.7, 0.75, 0.55, true, None, CER, WHITE),
    cat!("shower", 0.9, 0.9, 2.0, true, None, &["glass"], WHITE),
    cat!("washbasin", 0.6, 0.45, 0.85, true, None, CER, WHITE),
    cat!("towel", 0.5, 0.1, 0.7, true, None, &["cotton"], BRIGHT),
    cat!("washing machine", 0.6, 0.6, 0.85, true, None, HARD, WHITE),
    cat!("dryer", 0.6, 0.6, 0.85, true, None, HARD, WHITE),
    cat!("ironing board", 1.2, 0.35, 0.9, true, None, HARD, BRIGHT),
    cat!(
        "laundry basket",
        0.45,
        0.35,
        0.5,
        false,
        None,
        &["plastic", "wicker"],
        BRIGHT
    ),
    cat!("filing cabinet", 0.5, 0.6, 1.3, true, None, HARD, NEUTRAL),
    cat!("printer", 0.5, 0.4, 0.4, false, Some("desk"), HARD, NEUTRAL),
    cat!("whiteboard", 1.5, 0.1, 1.2, true, None, HARD, WHITE),
    cat!("shelf", 1.0, 0.4, 1.8, true, None, HARD, NEUTRAL),
    cat!(
        "storage box",
        0.5,
        0.4,
        0.4,
        false,
        None,
        &["cardboard", "plastic"],
        NEUTRAL
    ),
    cat!("vacuum cleaner", 0.3, 0.3, 1.0, true, None, HARD, BRIGHT),
    cat!("shoe rack", 0.8, 0.3, 0.6, true, None, WOOD, NEUTRAL),
    cat!("coat rack", 0.5, 0.5, 1.8, true, None, WOOD, NEUTRAL),
];

/// How many of a category a room of a type gets: each of `max` slots is filled with
/// probability `p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// The category.
    pub category: &'static str,
    /// Probability per slot.
    pub p: f64,
    /// Slots.
    pub max: u8,
}

macro_rules! pl {
    ($c:literal, $p:literal, $m:literal) => {
        Placement {
            category: $c,
            p: $p,
            max: $m,
        }
    };
}

/// The room-conditioned placement table: the world's ground truth of what is where.
pub const PLACEMENT: [(RoomType, &[Placement]); 11] = [
    (
        RoomType::LivingRoom,
        &[
            pl!("sofa", 0.95, 1),
            pl!("armchair", 0.6, 2),
            pl!("coffee table", 0.8, 1),
            pl!("tv stand", 0.8, 1),
            pl!("tv", 0.9, 1),
            pl!("potted plant", 0.6, 2),
            pl!("bookshelf", 0.5, 1),
            pl!("lamp", 0.3, 1),
        ],
    ),
    (
        RoomType::Kitchen,
        &[
            pl!("refrigerator", 0.95, 1),
            pl!("stove", 0.9, 1),
            pl!("kitchen counter", 0.95, 2),
            pl!("sink", 0.9, 1),
            pl!("dishwasher", 0.5, 1),
            pl!("microwave", 0.7, 1),
            pl!("kettle", 0.6, 1),
            pl!("chair", 0.3, 2),
            pl!("storage box", 0.2, 1),
        ],
    ),
    (
        RoomType::DiningRoom,
        &[
            pl!("dining table", 0.95, 1),
            pl!("chair", 0.9, 4),
            pl!("potted plant", 0.4, 1),
            pl!("shelf", 0.3, 1),
        ],
    ),
    (
        RoomType::Bedroom,
        &[
            pl!("bed", 0.98, 1),
            pl!("nightstand", 0.8, 2),
            pl!("lamp", 0.6, 1),
            pl!("wardrobe", 0.8, 1),
            pl!("dresser", 0.4, 1),
            pl!("desk", 0.3, 1),
            pl!("laundry basket", 0.3, 1),
            pl!("potted plant", 0.2, 1),
        ],
    ),
    (
        RoomType::Bathroom,
        &[
            pl!("toilet", 0.95, 1),
            pl!("washbasin", 0.95, 1),
            pl!("bathtub", 0.6, 1),
            pl!("shower", 0.5, 1),
            pl!("towel", 0.8, 2),
            pl!("washing machine", 0.2, 1),
        ],
    ),
    (
        RoomType::Office,
        &[
            pl!("desk", 0.95, 2),
            pl!("office chair", 0.9, 2),
            pl!("bookshelf", 0.6, 1),
            pl!("filing cabinet", 0.6, 1),
            pl!("printer", 0.5, 1),
            pl!("whiteboard", 0.4, 1),
            pl!("potted plant", 0.3, 1),
        ],
    ),
    (
        RoomType::Corridor,
        &[
            pl!("shoe rack", 0.4, 1),
            pl!("coat rack", 0.3, 1),
            pl!("potted plant", 0.2, 1),
        ],
    ),
    (
        RoomType::Storage,
        &[
            pl!("shelf", 0.9, 2),
            pl!("storage box", 0.8, 3),
            pl!("vacuum cleaner", 0.5, 1),
            pl!("ironing board", 0.3, 1),
        ],
    ),
    (
        RoomType::Laundry,
        &[
            pl!("washing machine", 0.95, 1),
            pl!("dryer", 0.7, 1),
            pl!("laundry basket", 0.8, 1),
            pl!("ironing board", 0.5, 1),
            pl!("towel", 0.4, 1),
        ],
    ),
    (
        RoomType::Balcony,
        &[
            pl!("potted plant", 0.9, 3),
            pl!("chair", 0.5, 2),
            pl!("laundry basket", 0.2, 1),
        ],
    ),
    (
        RoomType::Room,
        &[
            pl!("desk", 0.5, 1),
            pl!("chair", 0.6, 2),
            pl!("shelf", 0.4, 1),
            pl!("storage box", 0.4, 2),
            pl!("sofa", 0.2, 1),
            pl!("bed", 0.2, 1),
        ],
    ),
];

/// A category by name.
pub fn category(name: &str) -> Option<&'static Category> {
    CATEGORIES.iter().find(|c| c.name == name)
}

/// Places objects in every room by the placement table: against walls with 0.6 m of
/// clearance in front, free-standing ones with clearance all round, small ones on
/// their parents; none overlaps a wall or another object. Objects the robot cannot
/// reach a viewpoint of (a navigable cell of the main component within 1 m) are
/// dropped. Fixtures already in the world (from a real plan) stay.
pub fn furnish(world: &mut World, seed: u64) {
    let spec = *world.spec();
    let mut rng = Rng::stream(seed, "furnish");
    let wall_dist = ssmg_map::distance_transform_m(&world.walls);
    for (r, room) in world.rooms.clone().iter().enumerate() {
        let Some((_, table)) = PLACEMENT.iter().find(|(t, _)| *t == room.kind) else {
            continue;
        };
        let cells: Vec<Cell> = (0..spec.len())
            .filter(|&i| world.room_of.data()[i] == r as u16 && !world.walls.data()[i])
            .map(|i| spec.cell_at(i))
            .collect();
        if cells.len() < 40 {
            continue;
        }
        for pl in *table {
            let Some(cat) = category(pl.category) else {
                continue;
            };
            for _ in 0..pl.max {
                if !rng.chance(pl.p) {
                    continue;
                }
                let color = (*rng.pick(cat.colors).unwrap_or(&"grey")).to_owned();
                let material = (*rng.pick(cat.materials).unwrap_or(&"plastic")).to_owned();
                let placed =
                    (0..40).find_map(|_| try_place(world, &wall_dist, cat, r, &cells, &mut rng));
                if let Some((min, max, on)) = placed {
                    world.add_object(WorldObject {
                        id: 0,
                        category: cat.name.to_owned(),
                        color,
                        material,
                        min,
                        max,
                        room: r,
                        on,
                    });
                }
            }
        }
    }
    drop_unreachable(world);
}

/// A box for `cat` in room `r`, or `None` if this try does not fit.
// A box and its parent: naming the tuple would not help. One placement try reads
// as one sequence of checks.
#[allow(clippy::type_complexity, clippy::too_many_lines)]
fn try_place(
    world: &World,
    wall_dist: &Grid<f32>,
    cat: &Category,
    r: usize,
    cells: &[Cell],
    rng: &mut Rng,
) -> Option<(Vec3, Vec3, Option<u32>)> {
    let spec = *world.spec();
    let [w, d, h] = cat.size_m;
    if let Some(parent) = cat.on {
        let parents: Vec<&WorldObject> = world
            .objects
            .iter()
            .filter(|o| o.room == r && o.category == parent)
            .collect();
        let p = rng.pick(&parents)?;
        let (cx, cy) = (
            rng.range(
                f64::from(p.min.x + w / 2.0),
                f64::from(p.max.x - w / 2.0).max(f64::from(p.min.x + w / 2.0)),
            ),
            rng.range(
                f64::from(p.min.y + d / 2.0),
                f64::from(p.max.y - d / 2.0).max(f64::from(p.min.y + d / 2.0)),
            ),
        );
        let (cx, cy) = (cx as f32, cy as f32);
        // Stacked objects share their parent's footprint cells; only the height differs.
        return Some((
            Vec3::new(cx - w / 2.0, cy - d / 2.0, p.max.z),
            Vec3::new(cx + w / 2.0, cy + d / 2.0, p.max.z + h),
            Some(p.id),
        ));
    }
    let c = *rng.pick(cells)?;
    let p = spec.cell_center(c);
    let res = spec.resolution_m() as f32;
    let (min, max, front): (Vec3, Vec3, (f32, f32)) = if cat.against_wall {
        // The nearest wall direction among the four axes, within 2 cells.
        let dirs = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)];
        let wall_dir = dirs.iter().copied().find(|&(dx, dy)| {
            (1..=2).any(|k| {
                spec.cell_from_signed(c.ix as i64 + dx * k, c.iy as i64 + dy * k)
                    .and_then(|n| world.walls.get(n))
                    == Some(&true)
            })
        })?;
        let (px, py) = (p.x as f32, p.y as f32);
        // The back of the box touches the wall side of this cell.
        let (bx, by) = (
            px + wall_dir.0 as f32 * res / 2.0,
            py + wall_dir.1 as f32 * res / 2.0,
        );
        let (lo, hi) = if wall_dir.0 != 0 {
            let x0 = if wall_dir.0 < 0 { bx } else { bx - d };
            (
                Vec3::new(x0, py - w / 2.0, 0.0),
                Vec3::new(x0 + d, py + w / 2.0, h),
            )
        } else {
            let y0 = if wall_dir.1 < 0 { by } else { by - d };
            (
                Vec3::new(px - w / 2.0, y0, 0.0),
                Vec3::new(px + w / 2.0, y0 + d, h),
            )
        };
        (lo, hi, (-wall_dir.0 as f32, -wall_dir.1 as f32))
    } else {
        let need = w.max(d) / 2.0 + 0.6;
        if wall_dist.get(c).copied().unwrap_or(0.0) < need {
            return None;
        }
        let (px, py) = (p.x as f32, p.y as f32);
        (
            Vec3::new(px - w / 2.0, py - d / 2.0, 0.0),
            Vec3::new(px + w / 2.0, py + d / 2.0, h),
            (0.0, 0.0),
        )
    };
    // Footprint inside the room, on free cells; a 0.6 m strip in front (and 0.3 m around
    // a free-standing object) clear of walls and objects.
    let margin = if cat.against_wall { 0.05 } else { 0.3 };
    let grow_lo = Vec3::new(
        min.x - margin + front.0.min(0.0) * 0.6,
        min.y - margin + front.1.min(0.0) * 0.6,
        0.0,
    );
    let grow_hi = Vec3::new(
        max.x + margin + front.0.max(0.0) * 0.6,
        max.y + margin + front.1.max(0.0) * 0.6,
        0.0,
    );
    let ok_cell = |c: Cell, need_room: bool| {
        let Some(i) = spec.index(c) else { return false };
        !world.walls.data()[i]
            && world.object_of.data()[i] == NO_OBJECT
            && (!need_room || world.room_of.data()[i] == r as u16)
    };
    if !footprint_cells(&spec, min, max)
        .into_iter()
        .all(|c| ok_cell(c, true))
    {
        return None;
    }
    // The clearance strip must be free of objects; walls only matter in front.
    let strip = footprint_cells(&spec, grow_lo, grow_hi);
    let clear = strip.into_iter().all(|c| {
        let Some(i) = spec.index(c) else { return false };
        let inside = {
            let q = spec.cell_center(c);
            q.x >= f64::from(min.x)
                && q.x <= f64::from(max.x)
                && q.y >= f64::from(min.y)
                && q.y <= f64::from(max.y)
        };
        world.object_of.data()[i] == NO_OBJECT
            && (inside || !world.walls.data()[i] || !is_front(spec.cell_center(c), min, max, front))
    });
    clear.then_some((min, max, None))
}

/// Whether a point lies in the clearance strip in front of a box (not beside it).
fn is_front(q: Point2<f64>, min: Vec3, max: Vec3, front: (f32, f32)) -> bool {
    let (x, y) = (q.x as f32, q.y as f32);
    match front {
        (fx, _) if fx > 0.0 => x > max.x && y >= min.y && y <= max.y,
        (fx, _) if fx < 0.0 => x < min.x && y >= min.y && y <= max.y,
        (_, fy) if fy > 0.0 => y > max.y && x >= min.x && x <= max.x,
        (_, fy) if fy < 0.0 => y < min.y && x >= min.x && x <= max.x,
        _ => true,
    }
}

/// Removes objects without a reachable viewpoint (and what stands on them),
/// renumbering the rest.
fn drop_unreachable(world: &mut World) {
    let main = world.main_component();
    // A viewpoint (see `World::viewpoints`) within 1 m, on the world as placed.
    let reachable: Vec<bool> = world
        .objects
        .iter()
        .map(|o| !world.viewpoints(&main, o.id, 1.0).is_empty())
        .collect();
    retain_objects(world, |o| reachable[o.id as usize]);
}

/// Keeps the objects `keep` says yes to, renumbered in order; an object whose parent
/// goes, goes too.
pub(crate) fn retain_objects(world: &mut World, keep: impl Fn(&WorldObject) -> bool) {
    let old = std::mem::take(&mut world.objects);
    world.object_of.data_mut().fill(NO_OBJECT);
    let mut new_id: Vec<Option<u32>> = vec![None; old.len()];
    for o in old {
        let old_id = o.id as usize;
        let parent = o.on.map(|p| new_id.get(p as usize).copied().flatten());
        if keep(&o) && parent != Some(None) {
            let id = world.add_object(WorldObject {
                on: parent.flatten(),
                ..o
            });
            new_id[old_id] = Some(id);
        }
    }
}
