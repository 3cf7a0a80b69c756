//! `ssmg eval`.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::json;
use ssmg_sim::eval::{
    EpisodeResult, EpisodeSet, EvalError, MAX_SET_BUDGET, ModelParts, RunConfig, generate_set,
    metrics, run_one_with,
};
use ssmg_sim::sim::{EventLog, NoObserver};

use crate::args::{EvalArgs, Method, check_server, vlm_reasoner, vlm_settings};
use ssmg_policy::NavigatorConfig;
use ssmg_vlm::ReasonerConfig;

/// What a run is: the method and the navigator's and reasoner's configurations, from
/// the defaults, `--config` and the flags given, in that order.
struct Setup {
    method: Method,
    navigator: NavigatorConfig,
    questions: ReasonerConfig,
    /// The file's `navigator.step_budget`, when it sets one.
    file_budget: Option<u32>,
}

fn setup(o: &EvalArgs) -> Result<Setup> {
    let file = crate::config::load(o.config.as_deref())?;
    let mut navigator = o.vlm.ask.navigator(&file.config.navigator);
    let method = match o.method {
        Some(m) => m,
        None if file.sets("navigator.variant") || file.sets("navigator.floor_order") => {
            Method::of(navigator.variant, navigator.floor_order).with_context(|| {
                format!(
                    "{}: navigator.variant and floor_order are no method of ssmg eval (--method lists them)",
                    o.config.as_deref().unwrap_or(Path::new("")).display()
                )
            })?
        }
        None => Method::SsmgLhp,
    };
    navigator.variant = method.variant();
    navigator.floor_order = method.floor_order();
    if let Some(footprint) = &o.footprint {
        navigator.memory.occupancy.footprint.clone_from(footprint);
    }
    crate::config::check_navigator(&navigator)?;
    Ok(Setup {
        method,
        file_budget: file
            .sets("navigator.step_budget")
            .then_some(navigator.step_budget),
        navigator,
        questions: o.vlm.ask.questions(&file.config.questions),
    })
}
use crate::partial::Partial;

/// Floorplan arguments: `generated:house`, `generated:office`, files, or folders (every
/// `.json`, `.txt` and `.yaml` in them, sorted).
fn expand(floorplans: &[String]) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for f in floorplans {
        if f.starts_with("generated:") {
            if !ssmg_sim::eval::is_generated(f) {
                bail!("{f}: expected generated:house, generated:office or generated:building");
            }
            out.push(f.clone());
            continue;
        }
        let p = Path::new(f);
        if p.is_dir() {
            let mut files: Vec<String> = std::fs::read_dir(p)
                .with_context(|| format!("{f}: cannot list"))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.extension()
                        .and_then(|e| e.to_str())
                        .is_some_and(|e| ["json", "txt", "yaml"].contains(&e))
                })
                .map(|p| p.display().to_string())
                .collect();
            files.sort();
            out.extend(files);
        } else if p.is_file() {
            out.push(f.clone());
        } else {
            bail!("{f}: no such file or folder");
        }
    }
    if out.is_empty() {
        bail!("no floorplans: give --floorplans generated:house, files or folders");
    }
    Ok(out)
}

/// The episode set: read from --episodes-file, or generated from the floorplans for
/// the flag's budget (or the default).
fn load_set(o: &EvalArgs, file_budget: Option<u32>) -> Result<EpisodeSet> {
    Ok(if let Some(path) = &o.episodes_file {
        EpisodeSet::load(path)?
    } else {
        if o.episodes == 0 {
            bail!("--episodes must be at least 1");
        }
        generate_set(
            &expand(&o.floorplans)?,
            o.episodes,
            o.seed,
            (o.subtasks.min, o.subtasks.max),
            &o.kinds.iter().map(|k| k.goal_kind()).collect::<Vec<_>>(),
            o.budget.or(file_budget).unwrap_or(DEFAULT_BUDGET),
        )?
    })
}

/// Steps per subtask when neither the flag nor the set says.
const DEFAULT_BUDGET: u32 = 500;

/// The flags that no episode set can make right.
fn check_flags(o: &EvalArgs) -> Result<()> {
    if !(o.radius.is_finite() && o.radius > 0.0) {
        bail!(
            "--radius {}: expected a positive number of metres",
            o.radius
        );
    }
    if o.budget.is_some_and(|b| !(1..=MAX_SET_BUDGET).contains(&b)) {
        bail!("--budget must be 1 to {MAX_SET_BUDGET}");
    }
    if o.events && (o.out.is_none() || o.generate) {
        bail!("--events writes events.jsonl into --out: give --out DIR (and no --generate)");
    }
    if let Some(out) = o.out.as_deref().filter(|_| !o.generate)
        && out.exists()
        && !out.is_dir()
    {
        bail!("--out {}: exists and is not a folder", out.display());
    }
    Ok(())
}

pub fn run(o: &EvalArgs) -> Result<()> {
    check_flags(o)?;
    let s = setup(o)?;
    let mut set = load_set(o, s.file_budget)?;
    let budget = match (o.budget, set.budget, s.file_budget) {
        (Some(flag), Some(own), _) if flag != own => bail!(
            "the episode set fixes a budget of {own} steps per subtask; --budget {flag} disagrees (leave it out)"
        ),
        (None, Some(own), Some(file)) if file != own => bail!(
            "the episode set fixes a budget of {own} steps per subtask; the file's navigator.step_budget {file} disagrees (leave it out)"
        ),
        (flag, own, file) => flag.or(own).or(file).unwrap_or(DEFAULT_BUDGET),
    };
    if o.generate {
        // A generated set records the budget it was made with (given or default).
        set.budget = Some(budget);
        let text = serde_json::to_string_pretty(&set)?;
        match &o.out {
            Some(p) => crate::partial::write(p, text)?,
            None => emit!("{text}")?,
        }
        return Ok(());
    }
    let started = Instant::now();
    let mut runs = run_all(o, &s, &set, budget)?;
    runs.sort_by_key(|(r, _)| r.id);
    let (results, events): (Vec<EpisodeResult>, Vec<EventLog>) = runs.into_iter().unzip();
    let m = metrics(&results);
    let secs = started.elapsed().as_secs_f64();
    let summary = json!({
        "method": s.method.name(),
        "episodes": m.episodes,
        "subtasks": m.subtasks,
        "s_sr": m.s_sr,
        "e_sr": m.e_sr,
        "spl": m.spl,
        "per_modality": m.per_modality.iter().map(|(k, r)| (k.clone(), json!({ "sr": r.sr, "spl": r.spl, "n": r.n }))).collect::<serde_json::Map<_, _>>(),
        "same_floor": m.same_floor,
        "cross_floor": m.cross_floor,
        "per_index": m.per_index.iter().map(|(i, r)| json!({ "index": i, "sr": r.sr, "spl": r.spl, "n": r.n })).collect::<Vec<_>>(),
        "vlm_calls_per_subtask": m.vlm_calls_per_subtask,
        "vlm_failed": m.vlm_failed,
        "vlm_per_subtask": m.vlm_per_subtask,
        "vlm_batch": s.questions.batch_size,
        "vlm_budget": s.navigator.vlm_budget,
        "vlm_reuse": s.navigator.reuse_beliefs,
        "stop_rule": s.navigator.experimental.stop_rule.to_string(),
        "reverify_after_steps": s.navigator.reverify_after_steps,
        "frontier_prior": s.navigator.experimental.frontier_prior.to_string(),
        "sensor": o.sensor.to_string(),
        "steps_per_second": m.steps as f64 / secs.max(1e-9),
        "radius_m": o.radius,
        "budget": budget,
        "seed": o.seed,
    });
    let mut summary = summary;
    add_optional_keys(o, &s, &mut summary);
    if let Some(dir) = &o.out {
        write_outputs(
            dir,
            s.method,
            &results,
            o.events.then_some(&events[..]),
            &m,
            &summary,
        )?;
    }
    if m.vlm_failed > 0 {
        eprintln!(
            "warning: {} of {} VLM calls failed; the navigator used its fallbacks",
            m.vlm_failed,
            results
                .iter()
                .flat_map(|r| &r.subtasks)
                .map(|s| u64::from(s.vlm_calls))
                .sum::<u64>()
        );
    }
    if o.json {
        emit!("{summary}")?;
    } else {
        emit!(
            "{}: {} episodes, {} subtasks: s-SR {:.3}, e-SR {:.3}, SPL {:.3}, {:.2} VLM calls per subtask, {:.0} steps/s",
            s.method.name(),
            m.episodes,
            m.subtasks,
            m.s_sr,
            m.e_sr,
            m.spl,
            m.vlm_calls_per_subtask,
            m.steps as f64 / secs.max(1e-9)
        )?;
    }
    Ok(())
}

/// The summary's keys said only when they apply, so that the simulator's summaries
/// with a disc stay as they were.
fn add_optional_keys(o: &EvalArgs, s: &Setup, summary: &mut serde_json::Value) {
    if o.vlm.perceives_by_vlm() {
        summary["perception"] = json!({
            "detector": format!("{:?}", o.vlm.detector).to_lowercase(),
            "scorer": format!("{:?}", o.vlm.scorer).to_lowercase(),
            "captioner": format!("{:?}", o.vlm.captioner).to_lowercase(),
        });
    }
    let footprint = &s.navigator.memory.occupancy.footprint;
    if !footprint.is_empty() {
        summary["footprint"] = json!(footprint);
    }
}

/// Every episode of the set, in parallel over `--jobs` workers, with a progress bar.
/// Every episode's result, with its navigator events when `--events` asks for them.
fn run_all(
    o: &EvalArgs,
    s: &Setup,
    set: &EpisodeSet,
    budget: u32,
) -> Result<Vec<(EpisodeResult, EventLog)>> {
    let cfg = RunConfig {
        variant: s.navigator.variant,
        radius_m: o.radius,
        budget,
        camera: (o.camera.width, o.camera.height),
        quality: o.quality.reasoner(),
        seed: o.seed,
        vlm: vlm_settings(&s.navigator, &s.questions),
        floor_order: s.navigator.floor_order,
        frontier_prior: s.navigator.experimental.frontier_prior,
        sensor: o.sensor,
        navigator: s.navigator.clone(),
    };
    let openai = o.vlm.openai()?;
    if let Some(config) = &openai {
        check_server(config)?;
    }
    let perception = o.vlm.perception_parts()?;
    let use_factory = openai.is_some() || perception.is_some();
    let questions = s.questions;
    // The model server's parts (the reasoner's, the perception's), the rest simulated.
    let factory = move |_seed: u64| -> Result<ModelParts, EvalError> {
        let failed = |e: anyhow::Error| EvalError::Episodes(e.to_string());
        let mut parts = match &perception {
            Some(make) => make().map_err(failed)?,
            None => ModelParts::default(),
        };
        if let Some(config) = &openai {
            parts.reasoner = Some(
                vlm_reasoner(config, questions).map_err(|e| EvalError::Episodes(e.to_string()))?,
            );
        }
        Ok(parts)
    };
    let bar = ProgressBar::new(set.episodes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let tally = Mutex::new((0usize, 0usize));
    let warned = AtomicBool::new(false);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(workers(o.jobs, set.episodes.len()))
        .build()?;
    let results = pool.install(|| {
        set.episodes
            .par_iter()
            .map(|spec| {
                let mut log = EventLog::default();
                let factory = use_factory.then_some(&factory as &ssmg_sim::eval::ModelFactory<'_>);
                let r = if o.events {
                    run_one_with(spec, &cfg, factory, &mut log)
                } else {
                    run_one_with(spec, &cfg, factory, &mut NoObserver)
                };
                if let (Ok(r), Ok(mut t)) = (&r, tally.lock()) {
                    t.0 += r.subtasks.iter().filter(|s| s.success).count();
                    t.1 += r.subtasks.len();
                    if r.subtasks.iter().any(|s| s.vlm_failed > 0) && !warned.swap(true, Ordering::Relaxed) {
                        bar.suspend(|| {
                            eprintln!(
                                "warning: VLM calls are failing; the navigator uses its fallbacks (count at the end)"
                            );
                        });
                    }
                    bar.set_message(format!(
                        "running s-SR {:.3}",
                        t.0 as f64 / t.1.max(1) as f64
                    ));
                }
                bar.inc(1);
                r.map(|r| (r, log))
            })
            .collect::<Result<Vec<_>, EvalError>>()
    })?;
    bar.finish_and_clear();
    Ok(results)
}

/// `--out DIR`: the per-episode records, the metrics and a Markdown table.
fn write_outputs(
    dir: &Path,
    method: Method,
    results: &[EpisodeResult],
    events: Option<&[EventLog]>,
    m: &ssmg_sim::eval::Metrics,
    summary: &serde_json::Value,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let lines: Vec<String> = results
        .iter()
        .map(serde_json::to_string)
        .collect::<Result<_, _>>()?;
    // All are written before any is put in place: a failure leaves none.
    let mut files = vec![
        ("episodes.jsonl", lines.join("\n") + "\n"),
        ("metrics.json", serde_json::to_string_pretty(summary)?),
        ("results.md", results_table(method, m)),
    ];
    if let Some(events) = events {
        let mut text = String::new();
        for (r, log) in results.iter().zip(events) {
            for (index, subtask) in log.subtasks.iter().enumerate() {
                let line = json!({ "episode": r.id, "subtask": index, "events": subtask });
                let _ = writeln!(text, "{line}");
            }
        }
        files.push(("events.jsonl", text));
    }
    if let Some((name, _)) = files.iter().find(|(n, _)| dir.join(n).is_dir()) {
        anyhow::bail!("{}: is a folder", dir.join(name).display());
    }
    let mut partials = Vec::new();
    for (name, text) in files {
        let p = Partial::new(&dir.join(name));
        std::fs::write(p.path(), text)
            .with_context(|| format!("{}: cannot write", dir.join(name).display()))?;
        partials.push(p);
    }
    partials.into_iter().try_for_each(Partial::commit)
}

/// The Markdown table of `--out`.
fn results_table(method: Method, m: &ssmg_sim::eval::Metrics) -> String {
    let mut md = format!(
        "| method | episodes | subtasks | s-SR | e-SR | SPL | VLM calls / subtask |\n| --- | --- | --- | --- | --- | --- | --- |\n| {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.2} |\n",
        method.name(),
        m.episodes,
        m.subtasks,
        m.s_sr,
        m.e_sr,
        m.spl,
        m.vlm_calls_per_subtask
    );
    md.push_str("\n| subtask index | SR | SPL | n |\n| --- | --- | --- | --- |\n");
    for (i, r) in &m.per_index {
        let _ = writeln!(md, "| {i} | {:.3} | {:.3} | {} |", r.sr, r.spl, r.n);
    }
    md
}

/// Worker threads for `--jobs requested` over `episodes`: no more than the cores, nor
/// than the episodes (0 asks for one per core). More would only wait on each other.
fn workers(requested: usize, episodes: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let wanted = if requested == 0 { cores } else { requested };
    wanted.min(cores).min(episodes).max(1)
}

#[cfg(test)]
mod tests {
    use super::workers;

    #[test]
    fn regression_workers_are_capped_at_the_cores_and_the_episodes() {
        let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
        assert_eq!(workers(10_000, 1_000_000), cores);
        assert_eq!(workers(10_000, 1), 1);
        assert_eq!(workers(0, 3), cores.min(3));
        assert_eq!(workers(1, 0), 1);
    }
}
