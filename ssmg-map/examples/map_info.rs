//! Loads a ROS `map_server` map and prints what `ssmg-map` makes of it.
//!
//! `cargo run --release -p ssmg-map --example map_info -- MAP.yaml`

use std::process::ExitCode;

use ssmg_map::{CellState, OccupancyConfig, OccupancyGrid, RosMap, frontiers};

fn main() -> ExitCode {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: map_info MAP.yaml");
        return ExitCode::from(2);
    };
    let map = match RosMap::load(&path) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let s = map.spec();
    let [free, occ, unknown] = map.fractions();
    println!(
        "{path}: {} x {} cells of {} m, origin {:?}",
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
    let grid = match OccupancyGrid::from_states(&map.states(), OccupancyConfig::default()) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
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
    ExitCode::SUCCESS
}
