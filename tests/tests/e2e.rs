//! Lifelong episodes end to end: `SimBase` as the driver, the simulated models, the
//! navigator with its memory, an MCAP log read back and checked against Foxglove's
//! schema rules.

// Helpers outside `#[test]` functions unwrap too: a panic there is a test failure.
#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use serde_json::Value;
use ssmg_policy::NavigatorConfig;
use ssmg_sim::demo::DemoObserver;
use ssmg_sim::log::{CHANNELS, McapLog};
use ssmg_sim::sim::{
    BaseNoise, EpisodeNavigator, GoalKind, ReasonerQuality, SimBase, SimConfig, SimReasoner,
    make_episode, run_episode,
};
use ssmg_sim::world::{BuildingKind, World, generate, load_floorplan};

mod docs;

/// Checks Foxglove's JSON-schema rules on a schema node; returns the first violation.
fn schema_problem(v: &Value, path: &str) -> Option<String> {
    let obj = v.as_object()?;
    let Some(kind) = obj.get("type").and_then(Value::as_str) else {
        return Some(format!("{path}: no type"));
    };
    match kind {
        "object" => {
            let Some(props) = obj.get("properties").and_then(Value::as_object) else {
                return Some(format!("{path}: object without properties"));
            };
            props
                .iter()
                .find_map(|(k, p)| schema_problem(p, &format!("{path}.{k}")))
        }
        "array" => obj.get("items").map_or_else(
            || Some(format!("{path}: array without items")),
            |i| schema_problem(i, &format!("{path}[]")),
        ),
        "string" if path.rsplit('.').next() == Some("data") => {
            (obj.get("contentEncoding").and_then(Value::as_str) != Some("base64"))
                .then(|| format!("{path}: bytes not base64"))
        }
        "string" | "number" | "integer" | "boolean" => None,
        other => Some(format!("{path}: type {other}")),
    }
}

/// Reads a log back: messages per topic, after checking every channel's schema and
/// every message's shape.
fn read_log(path: &Path) -> BTreeMap<String, usize> {
    let bytes = std::fs::read(path).unwrap();
    let mut counts = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert!(schema.name.starts_with("foxglove."), "{}", schema.name);
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let s: Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(schema_problem(&s, &schema.name), None);
        let msg: Value = serde_json::from_slice(&m.data).unwrap();
        for key in s["properties"].as_object().unwrap().keys() {
            assert!(
                msg.get(key).is_some(),
                "{} message without {key}",
                schema.name
            );
        }
        if schema.name == "foxglove.SceneUpdate" {
            for e in msg["entities"].as_array().unwrap() {
                for prim in [
                    "arrows",
                    "cubes",
                    "spheres",
                    "cylinders",
                    "lines",
                    "triangles",
                    "texts",
                    "models",
                ] {
                    assert!(e[prim].is_array(), "entity without {prim}");
                }
            }
        }
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
    }
    counts
}

/// Runs a 3-subtask episode; returns (successes, subtasks).
fn episode(world: World, seed: u64, tag: &str) -> (usize, usize) {
    let world = Arc::new(world);
    let sim = SimConfig::at(160, 120).unwrap();
    let kinds = [GoalKind::Object, GoalKind::Description, GoalKind::Image];
    let ep = make_episode(world.clone(), seed, 3, &kinds, &sim.camera)
        .unwrap_or_else(|| panic!("{tag}: no episode"));
    let mut base = SimBase::new(
        world.clone(),
        sim.camera,
        ep.start,
        BaseNoise::default(),
        seed,
    );
    let config = NavigatorConfig {
        step_budget: 400,
        ..NavigatorConfig::default()
    };
    let reasoner = Box::new(SimReasoner::new(seed, ReasonerQuality::STRONG));
    let mut nav = EpisodeNavigator::new(&world, &base, &sim, reasoner, seed)
        .config(config)
        .build()
        .unwrap();
    let path = std::env::temp_dir().join(format!("ssmg-e2e-{tag}-{}.mcap", std::process::id()));
    let mut obs = DemoObserver::new(Some(McapLog::create(&path).unwrap()), 3, false);
    let records = run_episode(&ep, &mut nav, &mut base, &sim, &mut obs).unwrap();
    obs.log.take().unwrap().finish().unwrap();
    // The robot never overlapped an obstacle of the true map.
    for p in base.trajectory() {
        assert!(
            !base.collides(p.position()),
            "{tag}: the robot entered an obstacle at {p:?}"
        );
    }
    let counts = read_log(&path);
    for (topic, _) in CHANNELS {
        assert!(
            counts.get(topic).copied().unwrap_or(0) > 0,
            "{tag}: no message on {topic}"
        );
    }
    std::fs::remove_file(&path).unwrap();
    let ok = records.iter().filter(|r| r.success).count();
    // The robot stops only at an object it holds in memory: a success without the
    // target in the object map would mean the diagnostic is wrong.
    for r in records.iter().filter(|r| r.success) {
        assert!(
            r.target_in_memory,
            "{tag}: subtask {} succeeded with no target in memory",
            r.index
        );
    }
    eprintln!("{tag}: {ok}/{} subtasks succeeded", records.len());
    (ok, records.len())
}

#[test]
fn lifelong_episodes_on_every_floorplan_source() {
    let mut results = vec![(
        "generated",
        episode(generate(BuildingKind::House, 21).unwrap(), 21, "generated"),
    )];
    if let Some(dir) = ssmg_map::testing::floorplans_dir() {
        for (tag, file) in [
            (
                "houseexpo",
                "houseexpo/0a1b29dba355df2ab02630133187bfab.json",
            ),
            (
                "r2v",
                "r2v_vectors/00_09_66a2577fd077ea96a510af7653e7_0001.txt",
            ),
            ("ros", "ros_maps/aws_small_house.yaml"),
        ] {
            let w = load_floorplan(&dir.join(file), 3).unwrap();
            results.push((tag, episode(w, 3, tag)));
        }
    }
    // Most subtasks succeed, over all sources together and on each.
    let (ok, all) = results
        .iter()
        .fold((0, 0), |(a, b), (_, (o, n))| (a + o, b + n));
    assert!(ok * 2 > all, "{ok}/{all} subtasks succeeded: {results:?}");
    for (tag, (o, _)) in &results {
        assert!(*o >= 1, "{tag}: no subtask succeeded");
    }
}
