//! The `ssmg` command.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use ssmg_map::{CellState, Grid, RosMap};
use ssmg_skeleton::{NodeKind, SkeletonConfig, Skeletonizer};

#[derive(Parser)]
#[command(name = "ssmg", version, about = "SSMG-Nav: lifelong object navigation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Extract the skeleton graph of a ROS map's free space and time it.
    #[command(
        after_help = "Example:\n  ssmg skeleton --map ../shared/floorplans/ros_maps/willow_full_0.05.yaml --out willow.png --reps 10 --json"
    )]
    Skeleton {
        /// The map's YAML file (ROS `map_server` format).
        #[arg(long)]
        map: PathBuf,
        /// Write a PNG of the map, skeleton, junctions (red) and endpoints (green).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Timed full extractions after one warm-up; the median is reported.
        #[arg(long, default_value_t = 5)]
        reps: usize,
        /// Spurs shorter than this are pruned, metres.
        #[arg(long, default_value_t = SkeletonConfig::default().min_spur_length_m)]
        min_spur_m: f64,
        /// Erode the free space by this many pixels before thinning.
        #[arg(long, default_value_t = 0)]
        erode_px: usize,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Skeleton {
            map,
            out,
            reps,
            min_spur_m,
            erode_px,
            json,
        } => skeleton(&map, out.as_deref(), reps, min_spur_m, erode_px, json),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn skeleton(
    map: &std::path::Path,
    out: Option<&std::path::Path>,
    reps: usize,
    min_spur_m: f64,
    erode_px: usize,
    json: bool,
) -> Result<()> {
    if reps == 0 {
        bail!("--reps must be at least 1");
    }
    let ros = RosMap::load(map)?;
    let states = ros.states();
    let free = Grid::from_vec(
        *states.spec(),
        states
            .data()
            .iter()
            .map(|s| *s == CellState::Free)
            .collect(),
    )?;
    let config = SkeletonConfig {
        min_spur_length_m: min_spur_m,
        erode_px,
        ..SkeletonConfig::default()
    };
    let mut sk = Skeletonizer::new(config)?;
    sk.extract(&free);
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let mut fresh = Skeletonizer::new(config)?;
        let t = Instant::now();
        std::hint::black_box(fresh.extract(&free));
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let median_ms = if reps % 2 == 1 {
        times[reps / 2]
    } else {
        f64::midpoint(times[reps / 2 - 1], times[reps / 2])
    };
    let g = sk.graph().context("no skeleton")?;
    if let Some(out) = out {
        ssmg_examples::render::skeleton_png(&states, g)
            .save(out)
            .with_context(|| format!("{}: cannot write the picture", out.display()))?;
    }
    let spec = free.spec();
    let count = |k| g.nodes_of_kind(k).count();
    let report = serde_json::json!({
        "width": spec.width(),
        "height": spec.height(),
        "free_cells": free.data().iter().filter(|&&b| b).count(),
        "skeleton_px": g.pixel_count(),
        "junctions": count(NodeKind::Junction),
        "endpoints": count(NodeKind::Endpoint),
        "cycles": count(NodeKind::Cycle),
        "isolated": count(NodeKind::Isolated),
        "edges": g.edges().len(),
        "median_ms": median_ms,
    });
    if json {
        println!("{report}");
    } else {
        println!(
            "{}: {} x {}, {} skeleton px, {} junctions, {} endpoints, {} edges, median {:.2} ms over {reps}",
            map.display(),
            spec.width(),
            spec.height(),
            report["skeleton_px"],
            report["junctions"],
            report["endpoints"],
            report["edges"],
            median_ms
        );
    }
    Ok(())
}
