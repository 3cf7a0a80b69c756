//! A pinhole RGB-D camera for worlds: per image column one 2D ray through the grid
//! (walls are extruded from floor to ceiling), exact 3D ray-box tests for the objects
//! the column passes, analytic floor and ceiling.
//!
//! [`Camera::render`] looks level (pitch 0, as in GOAT-Bench): then every pixel of a
//! column shares the column's ground-plane direction, which is what makes one grid
//! traversal per column exact. [`Camera::render_posed`] renders any pose (a camera held
//! by hand), one traversal per pixel.

use glam::Vec3;
use nalgebra::Isometry3;
use ssmg_map::{DepthImage, MapError, PinholeIntrinsics, RgbImage, world_from_camera_on_base};

use crate::world::{NO_OBJECT, NO_ROOM, World};

/// What a pixel sees that is not an object.
pub const ID_WALL: u32 = u32::MAX - 1;
/// The floor.
pub const ID_FLOOR: u32 = u32::MAX - 2;
/// The ceiling, or nothing within range.
pub const ID_NONE: u32 = u32::MAX;

/// One rendered frame.
#[derive(Debug, Clone)]
pub struct Render {
    /// Depth along the optical axis, metres; `+inf` where nothing is within range
    /// (REP 117's "too far", which frees the ray to the sensor's range; a simulated
    /// sensor always has a reading).
    pub depth: DepthImage,
    /// Object id per pixel, or [`ID_WALL`], [`ID_FLOOR`], [`ID_NONE`].
    pub ids: Vec<u32>,
    /// Room index of the floor seen at each pixel ([`NO_ROOM`] elsewhere).
    pub rooms: Vec<u16>,
    /// A colour picture for people and image goals.
    pub rgb: RgbImage,
    /// The camera pose used.
    pub world_from_camera: Isometry3<f64>,
}

/// The camera: intrinsics, mounting height, range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Intrinsics (the method's camera: 640 x 480, 79° HFOV).
    pub intrinsics: PinholeIntrinsics,
    /// Height above the floor, metres (1.31).
    pub height_m: f64,
    /// Farthest surface rendered, metres.
    pub max_range_m: f64,
}

impl Camera {
    /// Colours one pixel (`out`, three bytes) for what its ray hit: `best` (a wall,
    /// nothing, the floor at `hit_xy`, or an object) at `range_m`, shaded by distance so
    /// that edges read in the picture. The room of a floor hit, [`NO_ROOM`] otherwise.
    fn shade(
        &self,
        world: &World,
        best: u32,
        hit_xy: [f64; 2],
        range_m: f64,
        out: &mut [u8],
    ) -> u16 {
        let mut room = NO_ROOM;
        let colour = match best {
            ID_WALL => [200, 200, 190],
            ID_NONE => [235, 235, 235],
            ID_FLOOR => {
                room = world
                    .room_of
                    .at_point(nalgebra::Point2::new(hit_xy[0], hit_xy[1]))
                    .copied()
                    .unwrap_or(NO_ROOM);
                floor_colour(world, room)
            }
            id => colour_of(&world.objects[id as usize].color),
        };
        let shade = (1.0 - (range_m / self.max_range_m) * 0.5).clamp(0.4, 1.0);
        for (o, c) in out.iter_mut().zip(colour) {
            *o = (f64::from(c) * shade) as u8;
        }
        room
    }

    /// The method's camera at a resolution.
    pub fn new(width: usize, height: usize) -> Result<Self, MapError> {
        Ok(Self {
            intrinsics: PinholeIntrinsics::from_hfov(width, height, 79f32.to_radians())?,
            height_m: 1.31,
            max_range_m: 12.0,
        })
    }

    /// Renders the world from a base pose.
    // One pass per column with the traversal state in locals; split up, the per-pixel
    // loop would take a dozen arguments.
    #[allow(clippy::too_many_lines)]
    pub fn render(
        &self,
        world: &World,
        base_xy: [f64; 2],
        yaw_rad: f64,
    ) -> Result<Render, MapError> {
        let k = &self.intrinsics;
        let (w, h) = (k.width(), k.height());
        let pose = world_from_camera_on_base(base_xy, yaw_rad, self.height_m, 0.0);
        let mut depth = vec![f32::INFINITY; w * h];
        let mut ids = vec![ID_NONE; w * h];
        let mut rooms = vec![NO_ROOM; w * h];
        let mut rgb = vec![0u8; w * h * 3];
        let (s, c) = yaw_rad.sin_cos();
        let forward = [c, s];
        let right = [s, -c];
        let spec = *world.spec();
        let res = spec.resolution_m();
        let o = spec.origin_xy();
        let cam_h = self.height_m;
        let ceiling = world.ceiling_m;
        let mut candidates: Vec<u32> = Vec::new();
        for u in 0..w {
            let xn = f64::from(k.normalized_x(u));
            let dir = [forward[0] + right[0] * xn, forward[1] + right[1] * xn];
            let len = dir[0].hypot(dir[1]);
            let d2 = [dir[0] / len, dir[1] / len];
            // Grid traversal (Amanatides-Woo) to the first wall, collecting objects.
            candidates.clear();
            let (mut cx, mut cy) = (
                ((base_xy[0] - o[0]) / res).floor() as i64,
                ((base_xy[1] - o[1]) / res).floor() as i64,
            );
            let step_x: i64 = if d2[0] >= 0.0 { 1 } else { -1 };
            let step_y: i64 = if d2[1] >= 0.0 { 1 } else { -1 };
            let next_bx = o[0] + (cx + i64::from(step_x > 0)) as f64 * res;
            let next_by = o[1] + (cy + i64::from(step_y > 0)) as f64 * res;
            let mut t_max_x = if d2[0].abs() < 1e-12 {
                f64::INFINITY
            } else {
                (next_bx - base_xy[0]) / d2[0]
            };
            let mut t_max_y = if d2[1].abs() < 1e-12 {
                f64::INFINITY
            } else {
                (next_by - base_xy[1]) / d2[1]
            };
            let t_dx = if d2[0].abs() < 1e-12 {
                f64::INFINITY
            } else {
                res / d2[0].abs()
            };
            let t_dy = if d2[1].abs() < 1e-12 {
                f64::INFINITY
            } else {
                res / d2[1].abs()
            };
            let mut t = 0.0;
            let mut wall_d = self.max_range_m;
            loop {
                let inside = cx >= 0
                    && cy >= 0
                    && (cx as usize) < spec.width()
                    && (cy as usize) < spec.height();
                if !inside {
                    wall_d = wall_d.min(t);
                    break;
                }
                let i = cy as usize * spec.width() + cx as usize;
                if world.walls.data()[i] {
                    wall_d = wall_d.min(t);
                    break;
                }
                objects_near(world, cx, cy, &mut candidates);
                if t > self.max_range_m {
                    break;
                }
                if t_max_x < t_max_y {
                    t = t_max_x;
                    t_max_x += t_dx;
                    cx += step_x;
                } else {
                    t = t_max_y;
                    t_max_y += t_dy;
                    cy += step_y;
                }
            }
            for v in 0..h {
                let yn = f64::from(k.normalized_y(v));
                // Ray: camera z = s; horizontal distance s * len, height cam_h - s * yn.
                let mut best_s = wall_d / len;
                let mut best = ID_WALL;
                if yn > 1e-9 {
                    let s_floor = cam_h / yn;
                    if s_floor < best_s {
                        best_s = s_floor;
                        best = ID_FLOOR;
                    }
                } else if yn < -1e-9 {
                    let s_ceil = (ceiling - cam_h) / -yn;
                    if s_ceil < best_s {
                        best_s = s_ceil;
                        best = ID_NONE;
                    }
                }
                let origin = Vec3::new(base_xy[0] as f32, base_xy[1] as f32, cam_h as f32);
                let ray = Vec3::new((dir[0]) as f32, (dir[1]) as f32, -yn as f32);
                for &id in &candidates {
                    let ob = &world.objects[id as usize];
                    if let Some(s) = slab(origin, ray, ob.min, ob.max)
                        && f64::from(s) < best_s
                    {
                        best_s = f64::from(s);
                        best = id;
                    }
                }
                let px = v * w + u;
                if best_s * len > self.max_range_m || (best == ID_NONE && yn >= 0.0) {
                    continue;
                }
                depth[px] = best_s as f32;
                ids[px] = best;
                let hit = [base_xy[0] + dir[0] * best_s, base_xy[1] + dir[1] * best_s];
                rooms[px] =
                    self.shade(world, best, hit, best_s * len, &mut rgb[3 * px..3 * px + 3]);
            }
        }
        Ok(Render {
            depth: DepthImage::new(w, h, depth)?,
            ids,
            rooms,
            rgb: RgbImage::new(w, h, rgb)?,
            world_from_camera: pose,
        })
    }
}

impl Camera {
    /// Renders the world from any camera pose (`world_from_camera`: the optical
    /// frame, z forward, x right, y down, its position above the floor at z = 0): a
    /// camera held by hand, pitched or rolled. One grid traversal per pixel, so it is
    /// slower than [`Self::render`], which it equals for a level camera up to
    /// rounding.
    pub fn render_posed(
        &self,
        world: &World,
        world_from_camera: &Isometry3<f64>,
    ) -> Result<Render, MapError> {
        let k = &self.intrinsics;
        let (w, h) = (k.width(), k.height());
        let mut depth = vec![f32::INFINITY; w * h];
        let mut ids = vec![ID_NONE; w * h];
        let mut rooms = vec![NO_ROOM; w * h];
        let mut rgb = vec![0u8; w * h * 3];
        let r = world_from_camera.rotation.to_rotation_matrix();
        let m = r.matrix();
        let col = |j: usize| [m[(0, j)], m[(1, j)], m[(2, j)]];
        let (c0, c1, c2) = (col(0), col(1), col(2));
        let o = world_from_camera.translation.vector;
        let origin = Vec3::new(o.x as f32, o.y as f32, o.z as f32);
        let mut candidates: Vec<u32> = Vec::new();
        for v in 0..h {
            let yn = f64::from(k.normalized_y(v));
            for u in 0..w {
                let xn = f64::from(k.normalized_x(u));
                // With dir = R (xn, yn, 1), the ray parameter is the depth.
                let dir = [
                    c0[0] * xn + c1[0] * yn + c2[0],
                    c0[1] * xn + c1[1] * yn + c2[1],
                    c0[2] * xn + c1[2] * yn + c2[2],
                ];
                let len = dir[0].hypot(dir[1]);
                // As the level renderer: a ray that meets nothing reads the range.
                let (mut best_s, mut best) = if len > 1e-12 {
                    (self.max_range_m / len, ID_WALL)
                } else {
                    (f64::INFINITY, ID_NONE)
                };
                if dir[2] < 0.0 {
                    let s = -o.z / dir[2];
                    if s < best_s {
                        (best_s, best) = (s, ID_FLOOR);
                    }
                } else if dir[2] > 0.0 {
                    let s = (world.ceiling_m - o.z) / dir[2];
                    if s < best_s {
                        (best_s, best) = (s, ID_NONE);
                    }
                }
                candidates.clear();
                if let Some(s) =
                    wall_along(world, [o.x, o.y], [dir[0], dir[1]], best_s, &mut candidates)
                    && s < best_s
                {
                    (best_s, best) = (s, ID_WALL);
                }
                let ray = Vec3::new(dir[0] as f32, dir[1] as f32, dir[2] as f32);
                for &id in &candidates {
                    let ob = &world.objects[id as usize];
                    if let Some(s) = slab(origin, ray, ob.min, ob.max)
                        && f64::from(s) < best_s
                    {
                        (best_s, best) = (f64::from(s), id);
                    }
                }
                let px = v * w + u;
                if best_s * len > self.max_range_m
                    || !best_s.is_finite()
                    || (best == ID_NONE && dir[2] <= 0.0)
                {
                    continue;
                }
                depth[px] = best_s as f32;
                ids[px] = best;
                let hit = [o.x + dir[0] * best_s, o.y + dir[1] * best_s];
                rooms[px] =
                    self.shade(world, best, hit, best_s * len, &mut rgb[3 * px..3 * px + 3]);
            }
        }
        Ok(Render {
            depth: DepthImage::new(w, h, depth)?,
            ids,
            rooms,
            rgb: RgbImage::new(w, h, rgb)?,
            world_from_camera: *world_from_camera,
        })
    }
}

/// The ray parameter at which `origin + s * dir` (horizontal part) first meets a wall
/// cell, searching up to `max_s`, and the objects on the cells it crosses before.
fn wall_along(
    world: &World,
    origin: [f64; 2],
    dir: [f64; 2],
    max_s: f64,
    candidates: &mut Vec<u32>,
) -> Option<f64> {
    let spec = *world.spec();
    let res = spec.resolution_m();
    let o = spec.origin_xy();
    let (mut cx, mut cy) = (
        ((origin[0] - o[0]) / res).floor() as i64,
        ((origin[1] - o[1]) / res).floor() as i64,
    );
    let axis = |d: f64, p: f64, c: i64, o: f64| -> (i64, f64, f64) {
        if d.abs() < 1e-12 {
            return (0, f64::INFINITY, f64::INFINITY);
        }
        let step = if d > 0.0 { 1 } else { -1 };
        let next = o + (c + i64::from(step > 0)) as f64 * res;
        (step, (next - p) / d, res / d.abs())
    };
    let (sx, mut tx, dtx) = axis(dir[0], origin[0], cx, o[0]);
    let (sy, mut ty, dty) = axis(dir[1], origin[1], cy, o[1]);
    let mut s = 0.0;
    loop {
        let inside =
            cx >= 0 && cy >= 0 && (cx as usize) < spec.width() && (cy as usize) < spec.height();
        if !inside {
            return Some(s);
        }
        let i = cy as usize * spec.width() + cx as usize;
        if world.walls.data()[i] {
            return Some(s);
        }
        objects_near(world, cx, cy, candidates);
        if s > max_s {
            return None;
        }
        if tx < ty {
            s = tx;
            tx += dtx;
            cx += sx;
        } else {
            s = ty;
            ty += dty;
            cy += sy;
        }
    }
}

/// Adds to `candidates` the objects whose box can reach into cell `(cx, cy)`, with
/// what stands on them.
///
/// An object owns the cells whose centre its box covers, so its box reaches up to half
/// a cell into the cells around those: a ray through only that rim would miss the
/// object if the cell's own owner were the only one asked (a low box against a wall,
/// seen from above, showed the floor behind it). The slab test decides the hit.
fn objects_near(world: &World, cx: i64, cy: i64, candidates: &mut Vec<u32>) {
    let spec = world.spec();
    let (w, h) = (spec.width() as i64, spec.height() as i64);
    for ny in (cy - 1).max(0)..=(cy + 1).min(h - 1) {
        for nx in (cx - 1).max(0)..=(cx + 1).min(w - 1) {
            let id = world.object_of.data()[(ny * w + nx) as usize];
            if id != NO_OBJECT && !candidates.contains(&id) {
                candidates.push(id);
                candidates.extend(world.children_of(id).map(|c| c.id));
            }
        }
    }
}

/// The ray parameter where `origin + s * dir` first enters the box (s > 0), if it does.
fn slab(origin: Vec3, dir: Vec3, min: Vec3, max: Vec3) -> Option<f32> {
    let inv = dir.recip();
    let t0 = (min - origin) * inv;
    let t1 = (max - origin) * inv;
    let near = t0.min(t1).max_element();
    let far = t0.max(t1).min_element();
    (near <= far && far > 0.0).then_some(if near > 0.0 { near } else { 0.0 })
}

fn floor_colour(world: &World, room: u16) -> [u8; 3] {
    use crate::world::RoomType as R;
    match world.rooms.get(usize::from(room)).map(|r| r.kind) {
        Some(R::Kitchen | R::Bathroom | R::Laundry) => [170, 180, 190],
        Some(R::Corridor) => [160, 150, 140],
        Some(R::Bedroom | R::LivingRoom | R::DiningRoom) => [150, 120, 90],
        Some(R::Balcony) => [140, 140, 140],
        _ => [130, 130, 120],
    }
}

/// The RGB of a colour word.
pub(crate) fn colour_of(name: &str) -> [u8; 3] {
    match name {
        "red" => [200, 40, 40],
        "blue" => [40, 70, 200],
        "green" => [40, 150, 60],
        "yellow" => [230, 200, 40],
        "white" => [245, 245, 245],
        "black" => [30, 30, 30],
        "grey" => [128, 128, 128],
        "silver" => [190, 190, 200],
        "brown" => [120, 80, 40],
        "beige" => [220, 200, 160],
        _ => [100, 100, 100],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn house() -> (World, [f64; 2]) {
        let world = crate::world::generate(crate::world::BuildingKind::House, 4).unwrap();
        let main = world.main_component();
        let start = (0..main.spec().len()).find(|&i| main.data()[i]).unwrap();
        let p = main.spec().cell_center(main.spec().cell_at(start));
        (world, [p.x + 0.5, p.y + 0.5])
    }

    #[test]
    fn a_posed_level_camera_sees_what_the_level_renderer_sees() {
        let (world, xy) = house();
        let cam = Camera::new(64, 48).unwrap();
        for yaw in [0.0, 1.0, 2.5, -2.0] {
            let level = cam.render(&world, xy, yaw).unwrap();
            let pose = world_from_camera_on_base(xy, yaw, cam.height_m, 0.0);
            let posed = cam.render_posed(&world, &pose).unwrap();
            let (a, b) = (level.depth.data(), posed.depth.data());
            let same = a
                .iter()
                .zip(b)
                .filter(|(x, y)| {
                    (x.is_infinite() && y.is_infinite()) || (*x - *y).abs() <= 1e-3 * x.abs()
                })
                .count();
            let ids = level
                .ids
                .iter()
                .zip(&posed.ids)
                .filter(|(x, y)| x == y)
                .count();
            assert!(
                same * 1000 >= a.len() * 995,
                "yaw {yaw}: {same} of {}",
                a.len()
            );
            assert!(
                ids * 1000 >= a.len() * 995,
                "yaw {yaw}: {ids} of {}",
                a.len()
            );
        }
    }

    #[test]
    fn a_camera_turned_upside_down_sees_the_same_rays_and_a_pitched_one_sees_more_floor() {
        let (world, xy) = house();
        let cam = Camera::new(48, 36).unwrap();
        let pose = world_from_camera_on_base(xy, 0.7, 1.2, 0.2);
        let upright = cam.render_posed(&world, &pose).unwrap();
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
        let flipped = cam.render_posed(&world, &(pose * turn)).unwrap();
        let mut back = flipped.depth.data().to_vec();
        back.reverse();
        let close = upright
            .depth
            .data()
            .iter()
            .zip(&back)
            .filter(|(x, y)| {
                (x.is_infinite() && y.is_infinite()) || (*x - *y).abs() <= 1e-3 * x.abs()
            })
            .count();
        assert!(close * 100 >= back.len() * 99, "{close} of {}", back.len());
        let floor = |r: &Render| r.ids.iter().filter(|&&i| i == ID_FLOOR).count();
        let down = cam
            .render_posed(&world, &world_from_camera_on_base(xy, 0.7, 1.2, 0.6))
            .unwrap();
        assert!(
            floor(&down) > floor(&upright),
            "{} vs {}",
            floor(&down),
            floor(&upright)
        );
    }
}
