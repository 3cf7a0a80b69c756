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

const WALL: [u8; 3] = [20, 20, 20];
const OBJECT: [u8; 3] = [215, 120, 120];
const FREE: [u8; 3] = [236, 236, 236];
const SKELETON: [u8; 3] = [120, 160, 235];
const JUNCTION: [u8; 3] = [235, 140, 20];
const ENDPOINT: [u8; 3] = [30, 160, 60];

/// An episode's picture: the map, and to its right a legend that covers none of it.
#[derive(Debug, Clone)]
pub struct EpisodePicture {
    /// The whole picture.
    pub image: RgbImage,
    /// Width and height of the map, pixels: the picture's top-left part.
    pub map_px: (u32, u32),
}

impl EpisodePicture {
    /// Writes the picture as a PNG.
    pub fn save(&self, path: &std::path::Path) -> image::ImageResult<()> {
        self.image.save(path)
    }
}

/// The episode for people: the true map (walls black, objects red, free light), the
/// memory graph's nodes (junctions orange squares, endpoints green) and the trajectory
/// of each subtask in its own colour (a large dot where it stopped), with a legend
/// and a scale bar beside the map. Four pixels per cell, fewer when that would make a
/// side longer than [`EPISODE_PNG_MAX_SIDE`]; symbols shrink with the cells.
pub fn episode_png(
    world: &crate::world::World,
    memory: &ssmg_graph::Memory,
    trajectories: &[Vec<ssmg_policy::Pose2>],
) -> EpisodePicture {
    floors_png(world, &[(memory, nalgebra::Vector2::zeros())], trajectories)
}

/// The picture of an episode as a navigator ran it: [`episode_png`], or in a building
/// [`floors_png`] with every floor's memory.
pub fn navigator_png(
    episode: &crate::sim::Episode,
    nav: &ssmg_policy::Navigator,
    trajectories: &[Vec<ssmg_policy::Pose2>],
) -> EpisodePicture {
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

/// The legend of an episode picture with `subtasks` trajectories, text `text_scale`
/// times the font, symbols `mark_px` across half their width.
fn episode_legend(subtasks: usize, text_scale: u32, mark_px: f64) -> ssmg_graph::Legend {
    use ssmg_graph::{LegendEntry, LegendSymbol};
    let mut entries: Vec<LegendEntry> = [
        ("wall", WALL, LegendSymbol::Square),
        ("object", OBJECT, LegendSymbol::Square),
        ("free", FREE, LegendSymbol::Square),
        ("skeleton", SKELETON, LegendSymbol::Line),
        ("junction", JUNCTION, LegendSymbol::Square),
        ("endpoint", ENDPOINT, LegendSymbol::Square),
    ]
    .into_iter()
    .map(|(name, colour, symbol)| LegendEntry::new(name, colour, symbol))
    .collect();
    // Subtasks share a colour every eight: each colour names its subtasks.
    for (j, colour) in SUBTASK_COLOURS.iter().enumerate().take(subtasks) {
        let mut numbers: Vec<String> = (j..subtasks)
            .step_by(SUBTASK_COLOURS.len())
            .take(3)
            .map(|k| (k + 1).to_string())
            .collect();
        if subtasks > j + 3 * SUBTASK_COLOURS.len() {
            numbers.push("..".into());
        }
        let name = format!("subtask {}", numbers.join(" "));
        entries.push(LegendEntry::new(name, *colour, LegendSymbol::Line));
    }
    ssmg_graph::Legend::new(entries, text_scale, mark_px)
}

/// Pixels a cell, and the legend. Four pixels a cell, fewer for large buildings: the
/// long side stays within [`EPISODE_PNG_MAX_SIDE`] (several cells share a pixel past
/// 1000 cells a side), the legend's strip included. Labels a quarter of a metre tall
/// and symbols a tenth of a metre across, as far as pixels allow (at four pixels a 5
/// cm cell: text three times the font, the legend's symbols 9.6 pixels).
fn layout(spec: &ssmg_map::GridSpec, subtasks: usize) -> (f64, ssmg_graph::Legend) {
    let res = spec.resolution_m();
    let (cw, ch) = (spec.width().max(1) as f64, spec.height().max(1) as f64);
    let legend_at = |scale: f64| {
        let px_per_m = scale / res;
        let text = ((0.25 * px_per_m) / 7.0).round().clamp(1.0, 3.0) as u32;
        episode_legend(subtasks, text, (0.12 * px_per_m).clamp(2.0, 10.0))
    };
    let max = f64::from(EPISODE_PNG_MAX_SIDE);
    let first = (max / cw.max(ch)).min(4.0);
    let (lw, _) = legend_at(first).size_px();
    let scale = ((max - f64::from(lw)) / cw).min(max / ch).min(first);
    (scale, legend_at(scale))
}

/// [`episode_png`] of a building's floors side by side (the merged world of
/// [`crate::world::Building::merged`]): each floor's memory drawn at its floor's
/// offset (`point_in_world = point_in_floor + offset`), trajectories in the merged
/// frame, a floor change (a jump of more than a metre) not drawn as a line.
pub fn floors_png(
    world: &crate::world::World,
    memories: &[(&ssmg_graph::Memory, nalgebra::Vector2<f64>)],
    trajectories: &[Vec<ssmg_policy::Pose2>],
) -> EpisodePicture {
    let spec = world.spec();
    let res = spec.resolution_m();
    let (scale, legend) = layout(spec, trajectories.len());
    let (lw, lh) = legend.size_px();
    let side = |cells: usize| ((cells as f64 * scale).floor() as u32).max(1);
    let (w, h) = (side(spec.width()), side(spec.height()));
    let mut img = RgbImage::from_pixel(w, h, Rgb(FREE));
    let to_px = |p: nalgebra::Point2<f64>| -> Option<(i64, i64)> {
        let o = spec.origin_xy();
        let x = ((p.x - o[0]) / res * scale) as i64;
        let y = i64::from(h) - 1 - ((p.y - o[1]) / res * scale) as i64;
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
            Some(WALL)
        } else if world.object_of.data()[i] != crate::world::NO_OBJECT {
            Some(OBJECT)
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
    // Symbols in pixels at four pixels a cell, scaled with the cells.
    let sized = |px: f64| ((px * scale / 4.0).round() as i64).max(1);
    for (memory, shift) in memories {
        if let Some(sk) = memory.skeleton() {
            for e in sk.edges() {
                for p in &e.polyline_in_world {
                    dot(&mut img, *p + shift, 0, SKELETON);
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
            dot(&mut img, last.position(), sized(5.0), col);
        }
    }
    for (memory, shift) in memories {
        for n in memory.graph().nodes() {
            let col = if n.role() == ssmg_graph::NodeRole::Junction {
                JUNCTION
            } else {
                ENDPOINT
            };
            let r = sized(4.0);
            dot(&mut img, n.position_in_world + shift, r, [0, 0, 0]);
            dot(&mut img, n.position_in_world + shift, r - 1, col);
        }
    }
    let mut image = RgbImage::from_pixel(w + lw, h.max(lh), Rgb([255, 255, 255]));
    image::imageops::replace(&mut image, &img, 0, 0);
    legend.draw(&mut image, (w, 0), res / scale);
    EpisodePicture {
        image,
        map_px: (w, h),
    }
}
