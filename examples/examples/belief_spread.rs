//! How informative the reasoner's node beliefs are, by layout kind: for each revisiting
//! plan (the beliefs asked for in one step), the probability the long-horizon planner
//! puts on nodes near a target (softmax of the beliefs at the navigator's `belief_tau`)
//! against the share of such nodes, and the normalised entropy of that distribution.
//!
//! ```sh
//! cargo run --release -p ssmg-examples --example belief_spread -- \
//!     docs/bench/episodes_real_100.json ssmg-lhp 30
//! ```
//!
//! Only plans of at least three nodes with one near a target count. A lift of 1 means
//! the beliefs do not point at the target at all; an entropy of 1 means they are flat.
//! The runs are those of `ssmg eval --episodes-file SET --method METHOD` (seed 0, the
//! strong simulated reasoner). Used in docs/research/README.md (the 2d576c5 entry).

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use nalgebra::Point2;
use rayon::prelude::*;
use ssmg_policy::{NavEvent, Navigator, StepOutcome, Variant};
use ssmg_sim::eval::{EpisodeSet, RunConfig, run_one_observed};
use ssmg_sim::sim::{EpisodeObserver, ReasonerQuality, SimBase, TaskGoal};

/// A node is near a target within this distance, metres.
const NEAR_M: f64 = 3.0;

/// Per plan: (probability on near nodes, share of near nodes, normalised entropy).
type Plan = (f64, f64, f64);

#[derive(Default)]
struct Spread {
    targets: Vec<Point2<f64>>,
    tau: f64,
    plans: Vec<Plan>,
}

impl EpisodeObserver for Spread {
    fn subtask_started(&mut self, _: usize, goal: &TaskGoal, nav: &Navigator, _: &SimBase) {
        self.targets.clone_from(&goal.viewpoints);
        self.tau = nav.config().belief_tau;
    }

    fn step(&mut self, nav: &Navigator, _: &SimBase, _: &StepOutcome, events: &[NavEvent]) {
        let beliefs: Vec<(f64, bool)> = events
            .iter()
            .filter_map(|e| match e {
                NavEvent::Belief { node, value, .. } => {
                    let p = nav.memory().graph().node(*node)?.position_in_world;
                    let near = self.targets.iter().any(|t| (t - p).norm() <= NEAR_M);
                    Some((*value, near))
                }
                _ => None,
            })
            .collect();
        if beliefs.len() < 3 || !beliefs.iter().any(|b| b.1) {
            return;
        }
        let max = beliefs.iter().map(|b| b.0).fold(f64::MIN, f64::max);
        let w: Vec<f64> = beliefs
            .iter()
            .map(|b| ((b.0 - max) / self.tau).exp())
            .collect();
        let total: f64 = w.iter().sum();
        let p: Vec<f64> = w.iter().map(|x| x / total).collect();
        let mass: f64 = p
            .iter()
            .zip(&beliefs)
            .filter(|(_, b)| b.1)
            .map(|(p, _)| p)
            .sum();
        let share = beliefs.iter().filter(|b| b.1).count() as f64 / beliefs.len() as f64;
        let h: f64 = -p
            .iter()
            .filter(|&&x| x > 0.0)
            .map(|x| x * x.ln())
            .sum::<f64>();
        self.plans
            .push((mass, share, h / (beliefs.len() as f64).ln()));
    }
}

fn kind(floorplan: &str) -> &str {
    let ext = std::path::Path::new(floorplan)
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("yaml") => "ros",
        Some("json") => "houseexpo",
        Some("txt") => "r2v",
        _ => floorplan,
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .context("usage: belief_spread SET.json [METHOD] [EPISODES]")?;
    let method = args.get(2).map_or("ssmg-lhp", String::as_str);
    let variant = Variant::by_name(method).context("unknown method")?;
    let set: EpisodeSet = serde_json::from_str(&std::fs::read_to_string(path)?)?;
    let n = args
        .get(3)
        .map(|s| s.parse::<usize>())
        .transpose()?
        .unwrap_or(set.episodes.len());
    let runs: Vec<(String, Vec<Plan>)> = set
        .episodes
        .par_iter()
        .take(n)
        .map(|spec| -> Result<_> {
            // `ssmg eval`'s defaults: --radius 0.5 --budget 500 --camera 160x120 --seed 0.
            let cfg = RunConfig {
                variant,
                radius_m: 0.5,
                budget: 500,
                camera: (160, 120),
                quality: ReasonerQuality::STRONG,
                seed: 0,
                vlm: ssmg_sim::eval::VlmSettings::default(),
                floor_order: ssmg_policy::FloorOrder::default(),
                frontier_prior: ssmg_policy::FrontierPrior::default(),
                sensor: ssmg_sim::sim::DepthSensor::Ideal,
                navigator: ssmg_policy::NavigatorConfig::default(),
            };
            let mut spread = Spread::default();
            run_one_observed(spec, &cfg, None, &mut spread)?;
            Ok((kind(&spec.floorplan).to_owned(), spread.plans))
        })
        .collect::<Result<_>>()?;
    let mut by: BTreeMap<String, Vec<Plan>> = BTreeMap::new();
    for (k, plans) in runs {
        by.entry(k).or_default().extend(plans);
    }
    println!(
        "| layout | plans | probability near a target | share of nodes near one | lift | normalised entropy |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for (k, plans) in &by {
        let m = plans.len().max(1) as f64;
        let mass = plans.iter().map(|p| p.0).sum::<f64>() / m;
        let share = plans.iter().map(|p| p.1).sum::<f64>() / m;
        let h = plans.iter().map(|p| p.2).sum::<f64>() / m;
        println!(
            "| {k} | {} | {mass:.3} | {share:.3} | {:.2} | {h:.3} |",
            plans.len(),
            mass / share.max(1e-9)
        );
    }
    Ok(())
}
