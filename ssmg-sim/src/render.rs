//! PNG pictures of maps and skeletons, for people.

use image::{Rgb, RgbImage};
use ssmg_map::{CellState, Grid};
use ssmg_skeleton::{NodeKind, SkeletonGraph};

/// Free space light, occupied dark, unknown grey; skeleton blue; junctions red and
/// endpoints green (3 x 3 dots); other nodes orange. Row 0 of the picture is the top
/// of the map (+y up).
pub fn skeleton_png(states: &Grid<CellState>, graph: &SkeletonGraph) -> RgbImage {
    let spec = states.spec();
    let (w, h) = (spec.width() as u32, spec.height() as u32);
    let mut img = RgbImage::new(w, h);
    let put = |img: &mut RgbImage, ix: i64, iy: i64, c: [u8; 3]| {
        if ix >= 0 && iy >= 0 && ix < i64::from(w) && iy < i64::from(h) {
            img.put_pixel(ix as u32, h - 1 - iy as u32, Rgb(c));
        }
    };
    for (i, s) in states.data().iter().enumerate() {
        let c = spec.cell_at(i);
        let colour = match s {
            CellState::Free => [235, 235, 230],
            CellState::Occupied => [40, 40, 40],
            CellState::Unknown => [150, 150, 155],
        };
        put(&mut img, c.ix as i64, c.iy as i64, colour);
    }
    for (i, &b) in graph.skeleton().data().iter().enumerate() {
        if b {
            let c = spec.cell_at(i);
            put(&mut img, c.ix as i64, c.iy as i64, [30, 90, 220]);
        }
    }
    for n in graph.nodes() {
        let colour = match n.kind {
            NodeKind::Junction => [220, 30, 30],
            NodeKind::Endpoint => [20, 170, 40],
            NodeKind::Cycle | NodeKind::Isolated => [240, 140, 0],
        };
        if let Some(c) = spec.cell_of(n.position_in_world) {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    put(&mut img, c.ix as i64 + dx, c.iy as i64 + dy, colour);
                }
            }
        }
    }
    img
}

/// Colours of successive subtasks' trajectories.
const SUBTASK_COLOURS: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [128, 128, 0],
];

/// The longest side of [`episode_png`]'s picture, pixels.
pub const EPISODE_PNG_MAX_SIDE: u32 = 4000;

/// The episode for people: the true map (walls black, objects red, free light), the
/// memory graph's nodes (junctions orange squares, endpoints green) and the trajectory
/// of each subtask in its own colour (a large dot where it stopped). Four pixels per
/// cell, fewer when that would make a side longer than [`EPISODE_PNG_MAX_SIDE`].
pub fn episode_png(
    world: &crate::world::World,
    memory: &ssmg_graph::Memory,
    trajectories: &[Vec<ssmg_policy::Pose2>],
) -> RgbImage {
    floors_png(world, &[(memory, nalgebra::Vector2::zeros())], trajectories)
}

/// The picture of an episode as a navigator ran it: [`episode_png`], or in a building
/// [`floors_png`] with every floor's memory.
pub fn navigator_png(
    episode: &crate::sim::Episode,
    nav: &ssmg_policy::Navigator,
    trajectories: &[Vec<ssmg_policy::Pose2>],
) -> RgbImage {
    match &episode.floors {
        None => episode_png(&episode.world, nav.memory(), trajectories),
        Some(f) => {
            let memories: Vec<_> = (0..f.building.floors().len())
                .filter_map(|k| Some((nav.floor_memory(k)?, *f.merged.offsets.get(k)?)))
                .collect();
            floors_png(&episode.world, &memories, trajectories)
        }
    }
}

/// [`episode_png`] of a building's floors side by side (the merged world of
/// [`crate::world::Building::merged`]): each floor's memory drawn at its floor's
/// offset (`point_in_world = point_in_floor + offset`), trajectories in the merged
/// frame, a floor change (a jump of more than a metre) not drawn as a line.
pub fn floors_png(
    world: &crate::world::World,
    memories: &[(&ssmg_graph::Memory, nalgebra::Vector2<f64>)],
    trajectories: &[Vec<ssmg_policy::Pose2>],
) -> RgbImage {
    let spec = world.spec();
    // Four pixels a cell, fewer for large buildings: the long side stays within
    // EPISODE_PNG_MAX_SIDE (several cells share a pixel past 1000 cells a side).
    let long = spec.width().max(spec.height()).max(1) as f64;
    let scale = (f64::from(EPISODE_PNG_MAX_SIDE) / long).min(4.0);
    let side = |cells: usize| ((cells as f64 * scale).floor() as u32).max(1);
    let (w, h) = (side(spec.width()), side(spec.height()));
    let mut img = RgbImage::from_pixel(w, h, Rgb([236, 236, 236]));
    let to_px = |p: nalgebra::Point2<f64>| -> Option<(i64, i64)> {
        let o = spec.origin_xy();
        let x = ((p.x - o[0]) / spec.resolution_m() * scale) as i64;
        let y = i64::from(h) - 1 - ((p.y - o[1]) / spec.resolution_m() * scale) as i64;
        (x >= 0 && y >= 0 && x < i64::from(w) && y < i64::from(h)).then_some((x, y))
    };
    // The pixels of cell k along an axis: [floor(k s), floor((k + 1) s)), at least one.
    let span = |k: usize, max: u32| {
        let a = ((k as f64 * scale).floor() as u32).min(max - 1);
        let b = (((k + 1) as f64 * scale).floor() as u32).clamp(a + 1, max);
        a..b
    };
    for i in 0..spec.len() {
        let c = spec.cell_at(i);
        let colour = if world.walls.data()[i] {
            Some([20, 20, 20])
        } else if world.object_of.data()[i] != crate::world::NO_OBJECT {
            Some([215, 120, 120])
        } else {
            None
        };
        if let Some(col) = colour {
            for py in span(c.iy, h) {
                for px in span(c.ix, w) {
                    img.put_pixel(px, h - 1 - py, Rgb(col));
                }
            }
        }
    }
    let dot = |img: &mut RgbImage, p: nalgebra::Point2<f64>, r: i64, col: [u8; 3]| {
        if let Some((x, y)) = to_px(p) {
            for dy in -r..=r {
                for dx in -r..=r {
                    let (px, py) = (x + dx, y + dy);
                    if px >= 0 && py >= 0 && px < i64::from(w) && py < i64::from(h) {
                        img.put_pixel(px as u32, py as u32, Rgb(col));
                    }
                }
            }
        }
    };
    for (memory, shift) in memories {
        if let Some(sk) = memory.skeleton() {
            for e in sk.edges() {
                for p in &e.polyline_in_world {
                    dot(&mut img, *p + shift, 0, [120, 160, 235]);
                }
            }
        }
    }
    for (k, traj) in trajectories.iter().enumerate() {
        let col = SUBTASK_COLOURS[k % SUBTASK_COLOURS.len()];
        for pair in traj.windows(2) {
            let (a, b) = (pair[0].position(), pair[1].position());
            if (b - a).norm() > 1.0 {
                continue;
            }
            let n = ((b - a).norm() / 0.01).ceil().max(1.0) as usize;
            for j in 0..=n {
                dot(&mut img, a + (b - a) * (j as f64 / n as f64), 1, col);
            }
        }
        if let Some(last) = traj.last() {
            dot(&mut img, last.position(), 5, col);
        }
    }
    for (memory, shift) in memories {
        for n in memory.graph().nodes() {
            let col = if n.role() == ssmg_graph::NodeRole::Junction {
                [235, 140, 20]
            } else {
                [30, 160, 60]
            };
            dot(&mut img, n.position_in_world + shift, 4, [0, 0, 0]);
            dot(&mut img, n.position_in_world + shift, 3, col);
        }
    }
    img
}
