//! `ssmg ros2`: the navigator on a ROS 2 robot, over DDS.
//!
//! Maps from the first frame. Goals arrive as JSON on `/ssmg/goal` and run one after
//! another; without one the robot is held still (zero twists) while the memory grows.
//! The memory, the graph and a status go out every `publish_period_s`.

use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use ssmg_graph::MemoryConfig;
use ssmg_map::{BoxMaskConfig, GridSpec, NoCaptioner, NoDetector, UniformScorer};
use ssmg_plan::LongHorizon;
use ssmg_policy::{
    Action, Command, Driver, Models, NavGoal, Navigator, NavigatorConfig, PurePursuit,
    SafetyConfig, SafetyFilter, SubtaskResult,
};
use ssmg_ros2::detections::{DetectorConfig, TopicDetector};
use ssmg_ros2::driver::RosDriver;
use ssmg_ros2::node::{NodeConfig, NodeStats, RosNode};
use ssmg_ros2::replay::MemoryFigures;
use ssmg_vlm::NoReasoner;

use crate::args::{ReasonerKind, Ros2Args, VlmArgs, check_server, vlm_reasoner};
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
    if let Some(topic) = &a.detections {
        let d = c
            .perception
            .detector
            .get_or_insert_with(DetectorConfig::default);
        d.topic.clone_from(topic);
    }
    c.validate()?;
    Ok(c)
}

/// What the run is doing, for `/ssmg/status`.
struct Status {
    stage: String,
    target: Option<String>,
    last_event: Option<String>,
    results: Vec<serde_json::Value>,
}

impl Status {
    fn json(&self, stats: &NodeStats, queued: usize) -> serde_json::Value {
        serde_json::json!({
            "stage": self.stage,
            "target": self.target,
            "queued_goals": queued,
            "frames": stats.frames,
            "skipped": stats.skipped,
            "last_event": self.last_event,
            "last_result": self.results.last(),
        })
    }
}

impl Status {
    /// The goal's result (as `/ssmg/status`, `--json` and the log give it: the
    /// result's fields, the target and the steps), back to mapping.
    fn finish(&mut self, r: &SubtaskResult, steps: u32) {
        let mut v = serde_json::to_value(r).unwrap_or_default();
        v["target"] = serde_json::json!(self.target);
        v["steps"] = serde_json::json!(steps);
        self.results.push(v);
        self.stage = "mapping".into();
        self.target = None;
    }
}

fn target_of(g: &NavGoal) -> String {
    g.category.clone()
}

/// The navigator of the command line, and its detector's handle: the robot's detector
/// over its topic when one is configured (the driver feeds the returned clone each
/// frame's boxes), else none, so that objects are never seen and goals end by their
/// budget after exploring; no relevance scorer or captioner; the reasoner of
/// `--base-url` if given (checked before the node starts); velocity control through
/// the safety filter.
fn navigator(
    spec: GridSpec,
    a: &Ros2Args,
    config: &NodeConfig,
) -> Result<(Navigator, Option<TopicDetector>)> {
    let detector = topic_detector(config)?;
    let nav_config = a.ask.navigator(&NavigatorConfig {
        step_budget: a.budget,
        ..NavigatorConfig::default()
    });
    // The flags, else the config file's `perception.reasoner`.
    let file = config.perception.reasoner.as_ref();
    let vlm = match (&a.base_url, file) {
        (Some(_), _) | (None, None) => VlmArgs {
            reasoner: if a.base_url.is_some() {
                ReasonerKind::Openai
            } else {
                ReasonerKind::Sim
            },
            base_url: a.base_url.clone(),
            model: a.model.clone(),
            api_key_env: a.api_key_env.clone(),
            vlm_timeout_s: a.vlm_timeout_s,
            ask: a.ask,
        },
        (None, Some(r)) => VlmArgs {
            reasoner: ReasonerKind::Openai,
            base_url: Some(r.base_url.clone()),
            model: Some(r.model.clone()),
            api_key_env: r.api_key_env.clone(),
            vlm_timeout_s: r.timeout_s,
            ask: a.ask,
        },
    };
    let reasoner: Box<dyn ssmg_vlm::Reasoner + Send> = match vlm.openai()? {
        None => Box::new(NoReasoner),
        Some(config) => {
            check_server(&config)?;
            vlm_reasoner(&config, &vlm.ask)?
        }
    };
    let models = Models {
        detector: match &detector {
            Some(d) => Box::new(d.clone()),
            None => Box::new(NoDetector),
        },
        scorer: Box::new(UniformScorer),
        captioner: Box::new(NoCaptioner),
        reasoner,
    };
    let nav = Navigator::new(
        nav_config,
        spec,
        models,
        Box::new(PurePursuit::default()),
        Box::new(LongHorizon::default()),
    )?
    .with_safety(SafetyFilter::new(SafetyConfig::default())?);
    Ok((nav, detector))
}

/// The closing report: the node's figures, the published memory's, the subtasks.
fn report(
    a: &Ros2Args,
    mut stats: NodeStats,
    nav: &Navigator,
    results: Vec<serde_json::Value>,
    started: Instant,
) -> Result<()> {
    // The figures of the memory that was published: the navigator's.
    stats.memory = MemoryFigures::of(nav.memory());
    stats.seconds = started.elapsed().as_secs_f64();
    if a.json {
        let mut v = serde_json::to_value(stats)?;
        v["subtasks"] = serde_json::Value::Array(results);
        emit!("{v}")?;
    } else {
        emit!(
            "{} frames ({} skipped, {} undecodable messages), {} free cells, {} skeleton nodes, {} subtasks, {} commands, {:.1} s",
            stats.frames,
            stats.skipped,
            stats.undecodable,
            stats.memory.free_cells,
            stats.memory.skeleton_nodes,
            results.len(),
            stats.commands,
            stats.seconds
        )?;
    }
    Ok(())
}

/// The navigator's reader of the robot's detections, when the config names a topic:
/// boxes masked within the depth sensor's range.
fn topic_detector(config: &NodeConfig) -> Result<Option<TopicDetector>> {
    if config.perception.detector.is_none() {
        return Ok(None);
    }
    Ok(Some(TopicDetector::new(BoxMaskConfig {
        min_depth_m: config.depth.min_m,
        max_depth_m: config.depth.max_m,
        ..BoxMaskConfig::default()
    })?))
}

pub fn run(a: &Ros2Args) -> Result<()> {
    let config = config(a)?;
    // A 50 m square around the fixed frame's origin; the grid grows as frames need.
    let spec = GridSpec::new(0.05, [-25.0, -25.0], 1000, 1000)?;
    GRACEFUL.store(true, Ordering::SeqCst);
    let publish_period = Duration::from_secs_f64(config.publish_period_s);
    let mut driver_config = config.driver;
    // A wait for a frame holds up the loop (goals, Ctrl-C): at most `stale_after_s`.
    driver_config.frame_timeout_s = driver_config.frame_timeout_s.min(config.stale_after_s);
    // The model server is checked before the node joins the domain.
    let (mut nav, detector) = navigator(spec, a, &config)?;
    let node = RosNode::new(config, spec, MemoryConfig::default())?;
    let mut driver = RosDriver::new(node, driver_config)?;
    if let Some(d) = detector {
        driver = driver.with_detector(d);
    }
    let mut queue: VecDeque<NavGoal> = VecDeque::new();
    let mut status = Status {
        stage: "mapping".into(),
        target: None,
        last_event: None,
        results: Vec::new(),
    };
    let mut active = false;
    let mut since_refresh = 0u32;
    let started = Instant::now();
    let mut last_publish: Option<Instant> = None;
    let max = a.max_seconds.map(Duration::from_secs);
    let json = a.json;
    let say = |line: &str| {
        if !json {
            eprintln!("{line}");
        }
    };
    while !STOP.load(Ordering::SeqCst) && max.is_none_or(|m| started.elapsed() < m) {
        queue.extend(driver.node().take_goals());
        if !active && let Some(goal) = queue.pop_front() {
            say(&format!("goal: {}", target_of(&goal)));
            status.target = Some(target_of(&goal));
            status.stage = "navigating".into();
            nav.next_goal(goal)?;
            active = true;
        }
        match driver.observe() {
            Ok(obs) if active => {
                let out = nav.step(&obs)?;
                driver.act(&out.command)?;
                // Nothing here reads the navigator's events; they are not kept.
                drop(nav.take_events());
                if let Some(end) = out.end {
                    // The goal's last value map and plan, however short it was.
                    driver
                        .node()
                        .publish_navigation(nav.value_map(), nav.path())?;
                    let r = nav.result(end);
                    say(&format!("result: {r}"));
                    status.finish(&r, nav.steps());
                    active = false;
                }
            }
            Ok(obs) => {
                // No goal: map, hold still.
                nav.memory_mut()
                    .occupancy_mut()
                    .integrate(&obs.observation.frame)?;
                since_refresh += 1;
                driver.act(&Command::Discrete(Action::Stop))?;
            }
            Err(e) => {
                status.last_event = Some(e.to_string());
                driver.act(&Command::Discrete(Action::Stop))?;
            }
        }
        for e in driver.node().drain_events() {
            say(&e.to_string());
            status.last_event = Some(e.to_string());
        }
        if last_publish.is_none_or(|t| t.elapsed() >= publish_period) {
            if since_refresh > 0 {
                nav.memory_mut().refresh();
                since_refresh = 0;
            }
            let stats = driver.node().stats();
            let s = status.json(&stats, queue.len());
            driver.node().publish_memory(nav.memory(), &s)?;
            if active {
                driver
                    .node()
                    .publish_navigation(nav.value_map(), nav.path())?;
            }
            last_publish = Some(Instant::now());
        }
    }
    driver.act(&Command::Discrete(Action::Stop))?;
    if active {
        status.finish(&SubtaskResult::Cancelled, nav.steps());
    }
    nav.memory_mut().refresh();
    let stats = driver.node().stats();
    let s = status.json(&stats, queue.len());
    driver.node().publish_memory(nav.memory(), &s)?;
    report(a, stats, &nav, status.results, started)
}
