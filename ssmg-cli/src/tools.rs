//! `ssmg plan`, `ssmg skeleton` and `ssmg vlm-check`: the library crates one at a time.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use ssmg_map::{CellState, Grid, RosMap};
use ssmg_skeleton::{NodeKind, SkeletonConfig, Skeletonizer};

use crate::args::{PlanArgs, SkeletonArgs, VlmCheckArgs};

/// A plan input is at most this large (a 1,000-candidate distance matrix is ~10 MB).
const MAX_PLAN_INPUT_BYTES: u64 = 16 << 20;

pub fn plan(a: &PlanArgs) -> Result<()> {
    let (input, json) = (a.input.as_path(), a.json);
    let text = ssmg_map::read_text_capped(input, MAX_PLAN_INPUT_BYTES)
        .with_context(|| format!("{}: cannot read", input.display()))?;
    let req: ssmg_plan::PlanRequest = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a plan input", input.display()))?;
    let (problem, solver, uniform) = req.problem()?;
    let sol = solver.solve_default(&problem)?;
    let converged = sol.status != ssmg_plan::SolveStatus::BudgetExhausted;
    if uniform {
        // The documented fallback, said where a person reads it.
        eprintln!("note: every probability but the start's is 0: visiting as if uniform");
    }
    if json {
        let mut v = serde_json::json!({"order": sol.order, "expected_cost": sol.expected_cost, "solver": solver.name(), "converged": converged});
        if uniform {
            v["fallback"] = "uniform probabilities".into();
        }
        emit!("{v}")?;
    } else {
        emit!(
            "order {:?}, expected travel {:.3} m ({}, {:?})",
            sol.order,
            sol.expected_cost,
            solver.name(),
            sol.status
        )?;
    }
    Ok(())
}

pub fn vlm_check(a: &VlmCheckArgs) -> Result<()> {
    let config = ssmg_vlm::OpenAiConfig {
        base_url: a.base_url.clone(),
        model: a.model.clone(),
        api_key_env: a.api_key_env.clone(),
        timeout: std::time::Duration::from_secs(a.timeout_s),
        ..ssmg_vlm::OpenAiConfig::default()
    };
    let started = Instant::now();
    let answer = crate::args::ask_once(
        &config,
        "Reply with only this JSON object: {\"belief\": 5, \"reason\": \"check\"}",
        64,
    )?;
    let readable = ssmg_vlm::parse::parse_belief(&answer.text, &[]).is_ok();
    emit!(
        "answered in {:.2} s after {} attempt(s); answer {}: {}",
        started.elapsed().as_secs_f64(),
        answer.attempts,
        if readable {
            "readable"
        } else {
            "NOT readable as a belief"
        },
        answer.text.trim()
    )?;
    if !readable {
        bail!("the server answered, but not with a belief the navigator can read");
    }
    Ok(())
}

pub fn skeleton(a: &SkeletonArgs) -> Result<()> {
    let (map, out, reps, json) = (a.map.as_path(), a.out.as_deref(), a.reps, a.json);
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
        min_spur_length_m: a.min_spur_m,
        erode_px: a.erode_px,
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
        let partial = crate::partial::Partial::new(out);
        ssmg_sim::render::skeleton_png(&states, g)
            .save(partial.path())
            .with_context(|| format!("{}: cannot write the picture", out.display()))?;
        partial.commit()?;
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
        emit!("{report}")?;
    } else {
        emit!(
            "{}: {} x {}, {} skeleton px, {} junctions, {} endpoints, {} edges, median {:.2} ms over {reps}",
            map.display(),
            spec.width(),
            spec.height(),
            report["skeleton_px"],
            report["junctions"],
            report["endpoints"],
            report["edges"],
            median_ms
        )?;
    }
    Ok(())
}
