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
