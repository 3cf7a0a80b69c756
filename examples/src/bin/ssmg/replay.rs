//! `ssmg replay`: a rosbag2 bag through maps, skeleton and memory.

use anyhow::{Context, Result, bail};
use ssmg_graph::MemoryConfig;
use ssmg_map::GridSpec;
use ssmg_ros2::replay::{Topics, replay};

use crate::args::ReplayArgs;
use crate::partial::Partial;

/// The topics and frames: defaults, then the config file, then the flags.
fn topics(a: &ReplayArgs) -> Result<Topics> {
    let mut t = match &a.config {
        None => Topics::default(),
        Some(path) => {
            let text = ssmg_map::read_text_capped(path, 1 << 20)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            serde_saphyr::from_str(&text)
                .with_context(|| format!("{}: not a replay config", path.display()))?
        }
    };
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
    t.validate()?;
    Ok(t)
}

pub fn run(a: &ReplayArgs) -> Result<()> {
    let topics = topics(a)?;
    let out = a.out.clone().unwrap_or_else(|| ".".into());
    if out.exists() && !out.is_dir() {
        bail!("{}: --out is a file, not a folder", out.display());
    }
    if !a.bag.exists() {
        bail!("{}: no such bag", a.bag.display());
    }
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    // A 50 m square around the fixed frame's origin; the grid grows as frames need.
    let spec = GridSpec::new(0.05, [-25.0, -25.0], 1000, 1000)?;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("replay {bar:40} {pos}/{len} depth images")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let (memory, stats) = replay(
        &a.bag,
        &topics,
        spec,
        MemoryConfig::default(),
        |done, total| {
            bar.set_length(total);
            bar.set_position(done);
        },
    )?;
    bar.finish_and_clear();
    let snapshot = Partial::new(&out.join("ssmg-replay.memory"));
    memory.save(snapshot.path())?;
    let png = Partial::new(&out.join("ssmg-replay.png"));
    std::fs::write(png.path(), memory.map_png(4000)?)
        .with_context(|| format!("{}: cannot write", out.display()))?;
    let mcap = Partial::new(&out.join("ssmg-replay.mcap"));
    let mut log = ssmg_sim::log::McapLog::create(mcap.path())?;
    log.write_memory(&memory);
    log.finish()?;
    snapshot.commit()?;
    png.commit()?;
    mcap.commit()?;
    if a.json {
        emit!("{}", serde_json::to_value(stats)?)?;
    } else {
        emit!(
            "{}: {} frames ({} skipped, {} undecodable messages), {} free cells, {} skeleton nodes, {:.1} s for {:.1} s of bag",
            a.bag.display(),
            stats.frames,
            stats.skipped,
            stats.undecodable,
            stats.memory.free_cells,
            stats.memory.skeleton_nodes,
            stats.seconds,
            stats.bag_seconds
        )?;
        emit!(
            "wrote ssmg-replay.memory, ssmg-replay.png and ssmg-replay.mcap into {}",
            out.display()
        )?;
    }
    Ok(())
}
