//! `ssmg eval`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::json;
use ssmg_examples::eval::{
    EpisodeResult, EpisodeSet, EvalError, RunConfig, generate_set, metrics, run_one,
};
use ssmg_examples::sim::{GoalKind, ReasonerQuality};
use ssmg_policy::Variant;

/// `ssmg eval` options.
pub struct Options {
    pub generate: bool,
    pub floorplans: Vec<String>,
    pub episodes: usize,
    pub episodes_file: Option<PathBuf>,
    pub method: String,
    pub seed: u64,
    pub radius: f64,
    pub budget: u32,
    pub reasoner: String,
    pub quality: String,
    pub base_url: Option<String>,
    pub model: Option<String>,
    pub api_key_env: Option<String>,
    pub jobs: usize,
    pub json: bool,
    pub out: Option<PathBuf>,
    pub subtasks: String,
    pub kinds: String,
    pub camera: String,
}

/// Floorplan arguments: `generated:house`, `generated:office`, files, or folders (every
/// `.json`, `.txt` and `.yaml` in them, sorted).
fn expand(floorplans: &[String]) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for f in floorplans {
        if f.starts_with("generated:") {
            if f != "generated:house" && f != "generated:office" {
                bail!("{f}: expected generated:house or generated:office");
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

fn range(s: &str) -> Result<(usize, usize)> {
    let (a, b) = s.split_once("..").unwrap_or((s, s));
    let (a, b): (usize, usize) = (
        a.trim().parse().context("--subtasks")?,
        b.trim().parse().context("--subtasks")?,
    );
    if a == 0 || a > b || b > 50 {
        bail!("--subtasks {s}: expected MIN..MAX with 1 <= MIN <= MAX <= 50");
    }
    Ok((a, b))
}

fn kinds(s: &str) -> Result<Vec<GoalKind>> {
    s.split(',')
        .map(|k| match k.trim() {
            "object" => Ok(GoalKind::Object),
            "description" => Ok(GoalKind::Description),
            "image" => Ok(GoalKind::Image),
            other => bail!("--kinds: unknown kind {other:?} (object, description, image)"),
        })
        .collect()
}

/// The episode set: read from --episodes-file, or generated from the floorplans.
fn load_set(o: &Options) -> Result<EpisodeSet> {
    Ok(if let Some(path) = &o.episodes_file {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        let set: EpisodeSet = serde_json::from_str(&text)
            .with_context(|| format!("{}: not an episode set", path.display()))?;
        if set.version != 1 {
            bail!(
                "{}: episode-set version {}, this build reads 1",
                path.display(),
                set.version
            );
        }
        set
    } else {
        if o.episodes == 0 {
            bail!("--episodes must be at least 1");
        }
        generate_set(
            &expand(&o.floorplans)?,
            o.episodes,
            o.seed,
            range(&o.subtasks)?,
            &kinds(&o.kinds)?,
        )?
    })
}

// Parse, run in parallel, report: one sequence; the output formats are at its end.
#[allow(clippy::too_many_lines)]
pub fn run(o: &Options) -> Result<()> {
    let variant = Variant::by_name(&o.method).with_context(|| {
        format!(
            "--method {:?}: expected one of {}",
            o.method,
            Variant::NAMED
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        )
    })?;
    if !(o.radius.is_finite() && o.radius > 0.0) {
        bail!(
            "--radius {}: expected a positive number of metres",
            o.radius
        );
    }
    if o.budget == 0 {
        bail!("--budget must be at least 1");
    }
    let quality = match o.quality.as_str() {
        "strong" => ReasonerQuality::STRONG,
        "weak" => ReasonerQuality::WEAK,
        "oracle" => ReasonerQuality::ORACLE,
        other => bail!("--quality {other:?}: expected strong, weak or oracle"),
    };
    let set = load_set(o)?;
    if o.generate {
        let text = serde_json::to_string_pretty(&set)?;
        match &o.out {
            Some(p) => {
                std::fs::write(p, text)
                    .with_context(|| format!("{}: cannot write", p.display()))?;
            }
            None => println!("{text}"),
        }
        return Ok(());
    }
    let (w, h) = crate::demo::resolution(&o.camera)?;
    let cfg = RunConfig {
        variant,
        radius_m: o.radius,
        budget: o.budget,
        camera: (w, h),
        quality,
        seed: o.seed,
    };
    let openai = match o.reasoner.as_str() {
        "sim" => None,
        "openai" => Some((
            o.base_url
                .clone()
                .context("--reasoner openai needs --base-url")?,
            o.model.clone().context("--reasoner openai needs --model")?,
            o.api_key_env.clone(),
        )),
        other => bail!("--reasoner {other:?}: expected sim or openai"),
    };
    let factory = move |_seed: u64| -> Result<Box<dyn ssmg_vlm::Reasoner>, EvalError> {
        let Some((base_url, model, api_key_env)) = openai.clone() else {
            return Err(EvalError::Episodes("no reasoner".into()));
        };
        let client = ssmg_vlm::OpenAiClient::new(ssmg_vlm::OpenAiConfig {
            base_url,
            model,
            api_key_env,
            ..ssmg_vlm::OpenAiConfig::default()
        })
        .map_err(|e| EvalError::Episodes(e.to_string()))?;
        Ok(Box::new(
            ssmg_vlm::VlmReasoner::new(client, ssmg_vlm::ReasonerConfig::default())
                .map_err(|e| EvalError::Episodes(e.to_string()))?,
        ))
    };
    let use_factory = o.reasoner == "openai";
    let started = Instant::now();
    let bar = ProgressBar::new(set.episodes.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let tally = Mutex::new((0usize, 0usize));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(o.jobs)
        .build()?;
    let mut results: Vec<EpisodeResult> = pool.install(|| {
        set.episodes
            .par_iter()
            .map(|spec| {
                let r = run_one(
                    spec,
                    &cfg,
                    use_factory.then_some(&factory as &ssmg_examples::eval::ReasonerFactory),
                );
                if let (Ok(r), Ok(mut t)) = (&r, tally.lock()) {
                    t.0 += r.subtasks.iter().filter(|s| s.success).count();
                    t.1 += r.subtasks.len();
                    bar.set_message(format!(
                        "running s-SR {:.3}",
                        t.0 as f64 / t.1.max(1) as f64
                    ));
                }
                bar.inc(1);
                r
            })
            .collect::<Result<Vec<_>, EvalError>>()
    })?;
    bar.finish_and_clear();
    results.sort_by_key(|r| r.id);
    let m = metrics(&results);
    let secs = started.elapsed().as_secs_f64();
    let summary = json!({
        "method": o.method,
        "episodes": m.episodes,
        "subtasks": m.subtasks,
        "s_sr": m.s_sr,
        "e_sr": m.e_sr,
        "spl": m.spl,
        "per_modality": m.per_modality.iter().map(|(k, r)| (k.clone(), json!({ "sr": r.sr, "spl": r.spl, "n": r.n }))).collect::<serde_json::Map<_, _>>(),
        "per_index": m.per_index.iter().map(|(i, r)| json!({ "index": i, "sr": r.sr, "spl": r.spl, "n": r.n })).collect::<Vec<_>>(),
        "vlm_calls_per_subtask": m.vlm_calls_per_subtask,
        "steps_per_second": m.steps as f64 / secs.max(1e-9),
        "radius_m": o.radius,
        "budget": o.budget,
        "seed": o.seed,
    });
    if let Some(dir) = &o.out {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create", dir.display()))?;
        let lines: Vec<String> = results
            .iter()
            .map(serde_json::to_string)
            .collect::<Result<_, _>>()?;
        std::fs::write(dir.join("episodes.jsonl"), lines.join("\n") + "\n")?;
        std::fs::write(
            dir.join("metrics.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        let mut md = format!(
            "| method | episodes | subtasks | s-SR | e-SR | SPL | VLM calls / subtask |\n| --- | --- | --- | --- | --- | --- | --- |\n| {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.2} |\n",
            o.method, m.episodes, m.subtasks, m.s_sr, m.e_sr, m.spl, m.vlm_calls_per_subtask
        );
        md.push_str("\n| subtask index | SR | SPL | n |\n| --- | --- | --- | --- |\n");
        for (i, r) in &m.per_index {
            let _ = writeln!(md, "| {i} | {:.3} | {:.3} | {} |", r.sr, r.spl, r.n);
        }
        std::fs::write(dir.join("results.md"), md)?;
    }
    if o.json {
        println!("{summary}");
    } else {
        println!(
            "{}: {} episodes, {} subtasks: s-SR {:.3}, e-SR {:.3}, SPL {:.3}, {:.2} VLM calls per subtask, {:.0} steps/s",
            o.method,
            m.episodes,
            m.subtasks,
            m.s_sr,
            m.e_sr,
            m.spl,
            m.vlm_calls_per_subtask,
            m.steps as f64 / secs.max(1e-9)
        );
    }
    Ok(())
}
