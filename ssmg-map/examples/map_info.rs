//! Loads a ROS `map_server` map and prints what `ssmg-map` makes of it. Without an
//! argument it builds a small two-room map, saves it as a ROS map in a temporary
//! folder, loads it back, and reports on that, so it runs with nothing but this
//! repository.
//!
//! `cargo run --release -p ssmg-map --example map_info [-- MAP.yaml]`

use std::path::PathBuf;
use std::process::ExitCode;

use ssmg_map::{
    Cell, CellState, Grid, GridSpec, MapError, OccupancyConfig, OccupancyGrid, RosMap, frontiers,
};

/// A 12 x 8 m floor at 5 cm: two rooms and a door, the right room open to the east
/// (a frontier), the outside unknown.
fn synthetic_map() -> Result<PathBuf, MapError> {
    let spec = GridSpec::new(0.05, [0.0, 0.0], 240, 160)?;
    let mut g = Grid::new(spec, CellState::Unknown);
    for iy in 10..150 {
        for ix in 10..230 {
            let wall = iy == 10 || iy == 149 || ix == 10 || ix == 120;
            let door = ix == 120 && (70..90).contains(&iy);
            let open_east = ix >= 225 && (40..120).contains(&iy);
            let state = if wall && !door {
                CellState::Occupied
            } else if open_east && ix > 228 {
                CellState::Unknown
            } else {
                CellState::Free
            };
            if let Some(c) = g.get_mut(Cell::new(ix, iy)) {
                *c = state;
            }
        }
    }
    let dir = std::env::temp_dir().join(format!("ssmg-map-info-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|source| MapError::Io {
        path: dir.clone(),
        source,
    })?;
    let yaml = dir.join("two_rooms.yaml");
    RosMap::from_states(&g).save(&yaml)?;
    Ok(yaml)
}

fn run() -> Result<(), MapError> {
    let path = if let Some(p) = std::env::args().nth(1) {
        PathBuf::from(p)
    } else {
        let p = synthetic_map()?;
        println!(
            "no map given: built a two-room map and saved it as {}",
            p.display()
        );
        p
    };
    let map = RosMap::load(&path)?;
    let s = map.spec();
    let [free, occ, unknown] = map.fractions();
    println!(
        "{}: {} x {} cells of {} m, origin {:?}",
        path.display(),
        s.width(),
        s.height(),
        s.resolution_m(),
        s.origin_xy()
    );
    println!(
        "free {:.1} %, occupied {:.1} %, unknown {:.1} %",
        free * 100.0,
        occ * 100.0,
        unknown * 100.0
    );
    let grid = OccupancyGrid::from_states(&map.states(), OccupancyConfig::default())?;
    let nav = grid.navigable_mask().data().iter().filter(|&&b| b).count();
    let free_cells = grid
        .mask_of(CellState::Free)
        .data()
        .iter()
        .filter(|&&b| b)
        .count();
    let f = frontiers(&grid, 10);
    println!(
        "navigable for a {} m agent: {nav} of {free_cells} free cells; {} frontiers of 10+ cells",
        grid.config().agent_radius_m,
        f.len()
    );
    for fr in f.iter().take(5) {
        println!(
            "  frontier of {} cells, waypoint at {:.2?}",
            fr.size(),
            fr.midpoint_in_world
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
