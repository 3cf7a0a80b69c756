//! Procedural houses and offices: a corridor spine with rooms on both sides, a door
//! from each room to the corridor, some doors between neighbouring rooms.

use ssmg_map::{Cell, Grid, GridSpec};

use super::{NO_ROOM, Room, RoomType, World, WorldError, furnish};
use crate::rng::Rng;

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BuildingKind {
    /// 10 to 16 m wide, 5 to 9 rooms of house types.
    House,
    /// 20 to 28 m wide, offices, a kitchen, bathrooms, storage.
    Office,
}

const RES: f64 = 0.05;
const WALL: usize = 3; // cells (0.15 m)
const DOOR: usize = 18; // cells (0.9 m)

/// A furnished building from a seed.
pub fn generate(kind: BuildingKind, seed: u64) -> Result<World, WorldError> {
    let mut rng = Rng::stream(seed, "layout");
    let (w_m, h_m) = match kind {
        BuildingKind::House => (rng.range(10.0, 16.0), rng.range(8.0, 11.0)),
        BuildingKind::Office => (rng.range(20.0, 28.0), rng.range(12.0, 16.0)),
    };
    let (w, h) = ((w_m / RES) as usize, (h_m / RES) as usize);
    let margin = 10;
    let spec = GridSpec::new(
        RES,
        [-(margin as f64) * RES, -(margin as f64) * RES],
        w + 2 * margin,
        h + 2 * margin,
    )?;
    let mut walls = Grid::new(spec, true);
    let mut room_of = Grid::new(spec, NO_ROOM);
    let mut rooms: Vec<Room> = Vec::new();
    let mut rects: Vec<(usize, usize, usize, usize)> = Vec::new();
    let carve = |walls: &mut Grid<bool>,
                 room_of: &mut Grid<u16>,
                 r: u16,
                 (x0, y0, x1, y1): (usize, usize, usize, usize)| {
        for iy in y0..y1 {
            for ix in x0..x1 {
                let c = Cell::new(ix + margin, iy + margin);
                if let Some(v) = walls.get_mut(c) {
                    *v = false;
                }
                if let Some(v) = room_of.get_mut(c) {
                    *v = r;
                }
            }
        }
    };
    // The corridor across the middle.
    let corridor_h = (rng.range(1.3, 1.8) / RES) as usize;
    let cy0 = h / 2 - corridor_h / 2;
    let cy1 = cy0 + corridor_h;
    rooms.push(Room {
        kind: RoomType::Corridor,
        label: "corridor".into(),
    });
    let corridor = (WALL, cy0, w - WALL, cy1);
    rects.push(corridor);
    carve(&mut walls, &mut room_of, 0, corridor);
    // Rooms above and below.
    let (min_w, max_w) = match kind {
        BuildingKind::House => (2.6, 4.8),
        BuildingKind::Office => (3.0, 5.0),
    };
    let mut doors: Vec<(usize, usize, usize, usize)> = Vec::new();
    for (y0, y1, door_y) in [(cy1 + WALL, h - WALL, cy1), (WALL, cy0 - WALL, cy0 - WALL)] {
        let mut x = WALL;
        while x + (min_w / RES) as usize <= w - WALL {
            let rw = ((rng.range(min_w, max_w) / RES) as usize).min(w - WALL - x);
            let rest = w - WALL - x - rw;
            // Do not leave a sliver: the last room takes the remainder.
            let rw = if rest < (min_w / RES) as usize + WALL {
                w - WALL - x
            } else {
                rw
            };
            let r = rooms.len() as u16;
            rooms.push(Room {
                kind: RoomType::Room,
                label: format!("room {r}"),
            });
            let rect = (x, y0, x + rw, y1);
            rects.push(rect);
            carve(&mut walls, &mut room_of, r, rect);
            let dx = x + DOOR / 2 + rng.below(rw.saturating_sub(2 * DOOR).max(1));
            doors.push((dx, door_y, dx + DOOR, door_y + WALL));
            // A door into the previous room on this side, sometimes.
            if x > WALL && rng.chance(0.4) {
                let dy = y0 + DOOR / 2 + rng.below((y1 - y0).saturating_sub(2 * DOOR).max(1));
                doors.push((x - WALL, dy, x, dy + DOOR));
            }
            x += rw + WALL;
        }
    }
    for d in doors {
        for iy in d.1..d.3 {
            for ix in d.0..d.2 {
                let c = Cell::new(ix + margin, iy + margin);
                if let Some(v) = walls.get_mut(c) {
                    *v = false;
                }
            }
        }
    }
    assign_types(kind, &mut rooms, &rects, &mut rng);
    let source = format!(
        "generated {} seed {seed}",
        match kind {
            BuildingKind::House => "house",
            BuildingKind::Office => "office",
        }
    );
    let mut world = World::new(source, walls, room_of, rooms)?;
    furnish(&mut world, seed);
    Ok(world)
}

/// Types by size: the largest house room is the living room, the smallest a bathroom.
fn assign_types(
    kind: BuildingKind,
    rooms: &mut [Room],
    rects: &[(usize, usize, usize, usize)],
    rng: &mut Rng,
) {
    let mut idx: Vec<usize> = (1..rooms.len()).collect();
    let area = |i: usize| {
        let r = rects[i];
        (r.2 - r.0) * (r.3 - r.1)
    };
    idx.sort_by_key(|&i| std::cmp::Reverse(area(i)));
    let mut types: Vec<RoomType> = match kind {
        BuildingKind::House => vec![
            RoomType::LivingRoom,
            RoomType::Kitchen,
            RoomType::Bedroom,
            RoomType::DiningRoom,
            RoomType::Bedroom,
            RoomType::Office,
            RoomType::Bedroom,
            RoomType::Laundry,
            RoomType::Storage,
        ],
        BuildingKind::Office => vec![
            RoomType::Office,
            RoomType::Office,
            RoomType::Kitchen,
            RoomType::Office,
            RoomType::Room,
            RoomType::Office,
            RoomType::Storage,
            RoomType::Office,
            RoomType::Office,
            RoomType::Office,
        ],
    };
    // Keep the first (largest) type in place, shuffle the middle.
    if types.len() > 2 {
        let n = types.len();
        rng.shuffle(&mut types[1..n]);
    }
    let n = idx.len();
    for (k, &i) in idx.iter().enumerate() {
        let t = if k + 1 == n {
            RoomType::Bathroom
        } else {
            types.get(k).copied().unwrap_or(RoomType::Room)
        };
        rooms[i].kind = t;
        t.name().clone_into(&mut rooms[i].label);
    }
}
