//! The `ssmg` command.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use ssmg_map::{CellState, Grid, RosMap};
use ssmg_skeleton::{NodeKind, SkeletonConfig, Skeletonizer};

mod demo;
mod eval;

#[derive(Parser)]
#[command(name = "ssmg", version, about = "SSMG-Nav: lifelong object navigation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// clap prints these doc comments as help text, where backticks would show literally.
#[allow(clippy::doc_markdown)]
#[derive(Subcommand)]
enum Command {
    /// One lifelong episode in a generated house (or a floorplan), with simulated models:
    /// per-subtask results, an MCAP log for Foxglove and a picture.
    #[command(
        after_help = "Writes ssmg-demo.mcap and ssmg-demo.png into --out (default: the current folder).\n\nExamples:\n  ssmg demo\n  ssmg demo --seed 3 --out /tmp/run\n  ssmg demo --floorplan ../shared/floorplans/houseexpo/0a1b29dba355df2ab02630133187bfab.json\n  ssmg demo --reasoner openai --base-url http://127.0.0.1:11434/v1 --model qwen2.5vl"
    )]
    Demo {
        /// A floorplan (HouseExpo .json, Raster-to-Vector .txt, ROS .yaml); default: a generated house.
        #[arg(long)]
        floorplan: Option<PathBuf>,
        /// Seed of the world, episode, noise and simulated models.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Output folder.
        #[arg(long, default_value = ".")]
        out: PathBuf,
        /// Subtasks (default: 6 to 8, from the seed).
        #[arg(long)]
        subtasks: Option<usize>,
        /// Camera resolution, WIDTHxHEIGHT.
        #[arg(long, default_value = "320x240")]
        camera: String,
        /// Steps per subtask.
        #[arg(long, default_value_t = 500)]
        budget: u32,
        /// `sim` (the simulated reasoner) or `openai` (an OpenAI-compatible server).
        #[arg(long, default_value = "sim")]
        reasoner: String,
        /// OpenAI-compatible base URL, up to and including /v1 (with --reasoner openai).
        #[arg(long)]
        base_url: Option<String>,
        /// Model name (with --reasoner openai).
        #[arg(long)]
        model: Option<String>,
        /// Environment variable holding the API key (with --reasoner openai).
        #[arg(long)]
        api_key_env: Option<String>,
    },
    /// The lifelong benchmark: run a method over seeded episodes (or write a set with --generate).
    #[command(
        after_help = "Floorplans: generated:house, generated:office, files or folders of HouseExpo .json,\nRaster-to-Vector .txt and ROS .yaml. Methods: ssmg-lhp, ssmg-lhp-norevisit, ssmg-greedy,\nvalue-greedy, semantic-greedy.\n\nExamples:\n  ssmg eval --floorplans generated:house --episodes 20 --method ssmg-lhp --json\n  ssmg eval --generate --floorplans ../shared/floorplans/houseexpo --episodes 100 --out set.json\n  ssmg eval --episodes-file set.json --method value-greedy --jobs 2 --out results/value\n  ssmg eval --floorplans generated:house --subtasks 1 --kinds object --episodes 50"
    )]
    Eval {
        /// Write the episode set (to --out, or stdout) instead of running it.
        #[arg(long)]
        generate: bool,
        /// Floorplans: generated:house, generated:office, files or folders.
        #[arg(long, num_args = 1.., default_values_t = ["generated:house".to_owned()])]
        floorplans: Vec<String>,
        /// Episodes to generate.
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Run a frozen episode set (JSON) instead of generating one.
        #[arg(long)]
        episodes_file: Option<PathBuf>,
        /// The method.
        #[arg(long, default_value = "ssmg-lhp")]
        method: String,
        /// Seed of the episodes and models.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Success radius around a viewpoint, metres.
        #[arg(long, default_value_t = 0.5)]
        radius: f64,
        /// Steps per subtask.
        #[arg(long, default_value_t = 500)]
        budget: u32,
        /// `sim` or `openai`.
        #[arg(long, default_value = "sim")]
        reasoner: String,
        /// The simulated reasoner's quality: strong, weak or oracle.
        #[arg(long, default_value = "strong")]
        quality: String,
        /// OpenAI-compatible base URL (with --reasoner openai).
        #[arg(long)]
        base_url: Option<String>,
        /// Model name (with --reasoner openai).
        #[arg(long)]
        model: Option<String>,
        /// Environment variable holding the API key (with --reasoner openai).
        #[arg(long)]
        api_key_env: Option<String>,
        /// Episodes in parallel (0: one per core). Results do not depend on it.
        #[arg(long, default_value_t = 0)]
        jobs: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// A folder for per-episode records, metrics and a Markdown table (with --generate: the set's file).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Subtasks per episode, MIN..MAX.
        #[arg(long, default_value = "5..10")]
        subtasks: String,
        /// Goal kinds, comma-separated.
        #[arg(long, default_value = "object,description,image")]
        kinds: String,
        /// Camera resolution, WIDTHxHEIGHT.
        #[arg(long, default_value = "160x120")]
        camera: String,
    },
    /// Time a hot path on simulated data.
    #[command(after_help = "Example:\n  ssmg bench map --frames 200 --json")]
    Bench {
        /// What to time: `map` (one RGB-D frame into the occupancy, value and object maps).
        what: String,
        /// Frames.
        #[arg(long, default_value_t = 100)]
        frames: usize,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Check that a vision-language model server answers (one short prompt).
    #[command(
        after_help = "Examples:\n  ssmg vlm-check --base-url http://127.0.0.1:11434/v1 --model qwen2.5vl\n  ssmg vlm-check --base-url https://api.example.com/v1 --model qwen-vl-plus --api-key-env MY_API_KEY"
    )]
    VlmCheck {
        /// OpenAI-compatible base URL, up to and including /v1.
        #[arg(long)]
        base_url: String,
        /// Model name as the server knows it.
        #[arg(long)]
        model: String,
        /// Name of the environment variable that holds the API key (not the key).
        #[arg(long)]
        api_key_env: Option<String>,
        /// Request timeout, seconds.
        #[arg(long, default_value_t = 60)]
        timeout_s: u64,
    },
    /// Order visits to candidates to minimise the expected travel until the target is found.
    #[command(
        after_help = "Input JSON: {\"start\": 0, \"dist\": [[...], ...], \"prob\": [...]} (one per node; the start's entry is\nignored, the rest renormalised) or \"belief\": [...] with \"tau\": x; optional \"solver\": \"auto\" | \"two-opt\" | \"lhp\" | \"exact\".\n\nExample:\n  ssmg plan --input problem.json --json"
    )]
    Plan {
        /// The problem, as JSON.
        #[arg(long)]
        input: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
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

/// `ssmg plan` input.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanInput {
    start: usize,
    dist: Vec<Vec<f64>>,
    prob: Option<Vec<f64>>,
    belief: Option<Vec<f64>>,
    tau: Option<f64>,
    solver: Option<String>,
}

fn plan(input: &std::path::Path, json: bool) -> Result<()> {
    let text = std::fs::read_to_string(input)
        .with_context(|| format!("{}: cannot read", input.display()))?;
    let req: PlanInput = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a plan input", input.display()))?;
    let problem = match (req.prob, req.belief) {
        (Some(p), None) => ssmg_plan::Problem::with_renormalised(req.start, &req.dist, &p)?,
        (None, Some(b)) => {
            let tau = req.tau.context("\"belief\" needs \"tau\"")?;
            ssmg_plan::Problem::from_beliefs(req.start, &req.dist, &b, tau)?
        }
        _ => bail!("give exactly one of \"prob\" and \"belief\""),
    };
    let name = req.solver.as_deref().unwrap_or("auto");
    let solver = ssmg_plan::solver_by_name(name)
        .with_context(|| format!("unknown solver {name:?} (auto, two-opt, lhp, exact)"))?;
    let sol = solver.solve_default(&problem)?;
    let converged = sol.status != ssmg_plan::SolveStatus::BudgetExhausted;
    if json {
        println!(
            "{}",
            serde_json::json!({"order": sol.order, "expected_cost": sol.expected_cost, "solver": solver.name(), "converged": converged})
        );
    } else {
        println!(
            "order {:?}, expected travel {:.3} m ({}, {:?})",
            sol.order,
            sol.expected_cost,
            solver.name(),
            sol.status
        );
    }
    Ok(())
}

fn vlm_check(
    base_url: String,
    model: String,
    api_key_env: Option<String>,
    timeout_s: u64,
) -> Result<()> {
    use ssmg_vlm::ChatModel as _;
    let mut client = ssmg_vlm::OpenAiClient::new(ssmg_vlm::OpenAiConfig {
        base_url,
        model,
        api_key_env,
        timeout: std::time::Duration::from_secs(timeout_s.max(1)),
        max_retries: 1,
        ..ssmg_vlm::OpenAiConfig::default()
    })?;
    let request = ssmg_vlm::ChatRequest {
        messages: vec![ssmg_vlm::Message::text(
            ssmg_vlm::Role::User,
            "Reply with only this JSON object: {\"belief\": 5, \"reason\": \"check\"}",
        )],
        max_tokens: 64,
        temperature: 0.0,
    };
    let started = Instant::now();
    let answer = client.complete(&request)?;
    let readable = ssmg_vlm::parse::parse_belief(&answer.text, &[]).is_ok();
    println!(
        "answered in {:.2} s after {} attempt(s); answer {}: {}",
        started.elapsed().as_secs_f64(),
        answer.attempts,
        if readable {
            "readable"
        } else {
            "NOT readable as a belief"
        },
        answer.text.trim()
    );
    Ok(())
}

// One arm per subcommand, each only moving its flags into its options.
#[allow(clippy::too_many_lines)]
fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            // One line, as for every other error: clap's first line names the problem.
            let text = e.to_string();
            let first = text
                .lines()
                .next()
                .unwrap_or("invalid arguments")
                .trim_start_matches("error: ");
            eprintln!("error: {first} (see ssmg --help)");
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Skeleton {
            map,
            out,
            reps,
            min_spur_m,
            erode_px,
            json,
        } => skeleton(&map, out.as_deref(), reps, min_spur_m, erode_px, json),
        Command::Plan { input, json } => plan(&input, json),
        Command::Demo {
            floorplan,
            seed,
            out,
            subtasks,
            camera,
            budget,
            reasoner,
            base_url,
            model,
            api_key_env,
        } => demo::run(&demo::Options {
            floorplan,
            seed,
            out,
            subtasks,
            camera,
            budget,
            reasoner,
            base_url,
            model,
            api_key_env,
        }),
        Command::Bench { what, frames, json } => demo::bench(&what, frames, json),
        Command::Eval {
            generate,
            floorplans,
            episodes,
            episodes_file,
            method,
            seed,
            radius,
            budget,
            reasoner,
            quality,
            base_url,
            model,
            api_key_env,
            jobs,
            json,
            out,
            subtasks,
            kinds,
            camera,
        } => eval::run(&eval::Options {
            generate,
            floorplans,
            episodes,
            episodes_file,
            method,
            seed,
            radius,
            budget,
            reasoner,
            quality,
            base_url,
            model,
            api_key_env,
            jobs,
            json,
            out,
            subtasks,
            kinds,
            camera,
        }),
        Command::VlmCheck {
            base_url,
            model,
            api_key_env,
            timeout_s,
        } => vlm_check(base_url, model, api_key_env, timeout_s),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes on one line, each cause once: the library errors already
/// print their source, which the chain would repeat.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace('\n', " ")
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
