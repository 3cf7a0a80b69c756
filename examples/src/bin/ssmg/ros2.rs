//! `ssmg ros2`: the live node on DDS.

use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::{Context, Result};
use ssmg_graph::MemoryConfig;
use ssmg_map::GridSpec;
use ssmg_ros2::node::{NodeConfig, RosNode};

use crate::args::Ros2Args;
use crate::partial::{GRACEFUL, STOP};

/// The node's config: defaults, then the config file, then the flags.
fn config(a: &Ros2Args) -> Result<NodeConfig> {
    let mut c = match &a.config {
        None => NodeConfig::default(),
        Some(path) => {
            let text = ssmg_map::read_text_capped(path, 1 << 20)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            serde_saphyr::from_str(&text)
                .with_context(|| format!("{}: not a ros2 node config", path.display()))?
        }
    };
    let t = &mut c.topics;
    for (field, v) in [
        (&mut t.color, &a.color),
        (&mut t.depth, &a.depth),
        (&mut t.camera_info, &a.camera_info),
        (&mut t.fixed_frame, &a.fixed_frame),
        (&mut t.base_frame, &a.base_frame),
    ] {
        if let Some(v) = v {
            field.clone_from(v);
        }
    }
    if let Some(d) = a.domain_id {
        c.domain_id = d;
    }
    c.validate()?;
    Ok(c)
}

pub fn run(a: &Ros2Args) -> Result<()> {
    let config = config(a)?;
    // A 50 m square around the fixed frame's origin; the grid grows as frames need.
    let spec = GridSpec::new(0.05, [-25.0, -25.0], 1000, 1000)?;
    GRACEFUL.store(true, Ordering::SeqCst);
    let mut node = RosNode::new(config, spec, MemoryConfig::default())?;
    let json = a.json;
    let stats = node.run(a.max_seconds.map(Duration::from_secs), &STOP, |e| {
        if !json {
            eprintln!("{e}");
        }
    })?;
    if a.json {
        emit!("{}", serde_json::to_value(stats)?)?;
    } else {
        emit!(
            "{} frames ({} skipped, {} undecodable messages), {} free cells, {} skeleton nodes, {} commands, {:.1} s",
            stats.frames,
            stats.skipped,
            stats.undecodable,
            stats.free_cells,
            stats.skeleton_nodes,
            stats.commands,
            stats.seconds
        )?;
    }
    Ok(())
}
