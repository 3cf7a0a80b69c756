//! The gridworld's robot behind ROS 2 topics, for trying `ssmg ros2` without a robot.
//!
//! A generated house, its base publishing colour, depth, camera info and TF after each
//! twist it receives on `/cmd_vel` (one control period per twist), as
//! `ssmg_ros2::testing::SimRobot` does in the closed-loop tests. In two terminals of
//! one private network namespace (DDS discovery multicasts on every interface):
//!
//! ```text
//! cargo run --release -p ssmg-examples --example sim_robot -- --seed 4
//! ssmg ros2 --budget 300
//! ```
//!
//! then send a goal on `/ssmg/goal` (for example with the Cyclone DDS peer in
//! `ssmg-ros2/tests/peer/goal_peer.py`). It runs until Ctrl-C.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result};
use ssmg_policy::Pose2;
use ssmg_sim::sim::{BaseNoise, Camera, SimBase};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args
        .iter()
        .position(|a| a == "--seed")
        .and_then(|i| args.get(i + 1))
        .map_or(Ok(4), |s| s.parse())
        .context("--seed takes a number")?;
    let world = Arc::new(ssmg_sim::world::generate(
        ssmg_sim::world::BuildingKind::House,
        seed,
    )?);
    let main = world.main_component();
    let start = (0..main.spec().len())
        .find(|&i| main.data()[i])
        .context("the house has no free cell")?;
    let p = main.spec().cell_center(main.spec().cell_at(start));
    let camera = Camera::new(160, 120)?;
    let base = Arc::new(Mutex::new(SimBase::new(
        world,
        camera,
        Pose2::new(p.x, p.y, 0.0),
        BaseNoise::default(),
        seed,
    )));
    // Ctrl-C ends the process; the flag is never set.
    let stop = AtomicBool::new(false);
    eprintln!("sim_robot: a generated house (seed {seed}), waiting for a reader of its camera");
    ssmg_ros2::testing::SimRobot::new(base, camera, 0)?.run(&stop)?;
    Ok(())
}
