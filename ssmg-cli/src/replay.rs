//! `ssmg replay`: a rosbag2 bag through maps, skeleton and memory.

use anyhow::{Context, Result, bail};
use ssmg_graph::MemoryConfig;
use ssmg_ros2::replay::{Progress, ReplayConfig, Replayed, replay};

use crate::args::ReplayArgs;
use crate::partial::{Partial, commit_all};

/// The configuration: defaults, then the config file, then the flags.
fn config(a: &ReplayArgs) -> Result<ReplayConfig> {
    let mut c = match &a.config {
        None => ReplayConfig::default(),
        Some(path) => {
            let text = ssmg_map::read_text_capped(path, 1 << 20)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            serde_saphyr::from_str(&text)
                .with_context(|| format!("{}: not a replay config", path.display()))?
        }
    };
    let t = &mut c.topics;
    let set = |field: &mut String, v: &Option<String>| {
        if let Some(v) = v {
            field.clone_from(v);
        }
    };
    set(&mut t.color, &a.color);
    set(&mut t.depth, &a.depth);
    set(&mut t.camera_info, &a.camera_info);
    set(&mut t.fixed_frame, &a.fixed_frame);
    set(&mut t.base_frame, &a.base_frame);
    if let Some(m) = a.max_depth_m {
        c.depth.max_m = m;
    }
    c.validate()?;
    Ok(c)
}

pub fn run(a: &ReplayArgs) -> Result<()> {
    let config = config(a)?;
    let out = a.out.clone().unwrap_or_else(|| ".".into());
    if out.exists() && !out.is_dir() {
        bail!("{}: --out is a file, not a folder", out.display());
    }
    if !a.bag.exists() {
        bail!("{}: no such bag", a.bag.display());
    }
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "replay {bar:40} {bytes}/{total_bytes}, {msg} frames, {eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    // A 50 m square around the first frame; the grid grows as frames need, within
    // the extent.
    let replayed = replay(
        &a.bag,
        &config,
        50.0,
        MemoryConfig::default(),
        |p: Progress| {
            bar.set_length(p.bytes_total);
            bar.set_position(p.bytes_done);
            bar.set_message(p.frames.to_string());
        },
    )?;
    bar.finish_and_clear();
    let Replayed {
        memory,
        stats,
        trajectory,
        log_span_ns,
    } = &replayed;
    if stats.frames == 0 {
        let reasons: Vec<String> = stats
            .skipped_by
            .iter()
            .map(|(k, n)| format!("{n} {k}"))
            .collect();
        bail!(
            "{}: no frame integrated ({} depth images skipped: {}; first: {})",
            a.bag.display(),
            stats.skipped,
            if reasons.is_empty() {
                "none".to_owned()
            } else {
                reasons.join(", ")
            },
            stats.first_skips.first().map_or("none", String::as_str)
        );
    }
    let snapshot = Partial::new(&out.join("ssmg-replay.memory"));
    memory.save(snapshot.path())?;
    let png = Partial::new(&out.join("ssmg-replay.png"));
    std::fs::write(png.path(), memory.map_png(4000)?)
        .with_context(|| format!("{}: cannot write", out.display()))?;
    let mcap = Partial::new(&out.join("ssmg-replay.mcap"));
    let mut log = ssmg_sim::log::McapLog::create(mcap.path())?;
    let t = &config.topics;
    log.set_frame(&t.fixed_frame);
    for p in trajectory {
        log.set_time_ns(p.log_time_ns);
        log.write_pose(&t.base_frame, &p.pose);
    }
    log.set_time_ns(log_span_ns.1);
    log.write_trajectory();
    log.write_memory(memory);
    log.finish()?;
    commit_all(vec![snapshot, png, mcap])?;
    if a.json {
        emit!("{}", serde_json::to_value(stats)?)?;
    } else {
        emit!(
            "{}: {} frames ({} skipped, {} undecodable messages), {} free cells, {} skeleton nodes, {:.1} s for {:.3} s of bag",
            a.bag.display(),
            stats.frames,
            stats.skipped,
            stats.undecodable,
            stats.memory.free_cells,
            stats.memory.skeleton_nodes,
            stats.seconds,
            stats.bag_seconds
        )?;
        for s in &stats.first_skips {
            emit!("  skipped: {s}")?;
        }
        for u in &stats.first_unusable {
            emit!("  unusable: {u}")?;
        }
        for w in stats.truncated.iter().chain(&stats.damaged_chunks) {
            emit!("  warning: {w}")?;
        }
        emit!(
            "wrote ssmg-replay.memory, ssmg-replay.png and ssmg-replay.mcap into {}",
            out.display()
        )?;
    }
    Ok(())
}
