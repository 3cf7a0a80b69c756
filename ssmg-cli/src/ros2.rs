//! `ssmg ros2`: the navigator on a ROS 2 robot, over DDS.
//!
//! Maps from the first frame. Goals arrive as JSON on `/ssmg/goal` and run one after
//! another; without one the robot is held still (zero twists) while the memory grows.
//! The memory, the graph and a status go out every `publish_period_s`.

use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use ssmg_graph::{Memory, MemoryConfig};
use ssmg_map::{BoxMaskConfig, GridSpec, NoCaptioner, NoDetector, UniformScorer};
use ssmg_plan::LongHorizon;
use ssmg_policy::vlm_models::{Categories, Refusals, VlmCaptioner, VlmDetector, VlmScorer};
use ssmg_policy::{
    Action, Command, Driver, Models, NavGoal, Navigator, PurePursuit, SafetyConfig, SafetyFilter,
    Stepper, SubtaskResult,
};
use ssmg_ros2::detections::TopicDetector;
use ssmg_ros2::driver::RosDriver;
use ssmg_ros2::node::{
    DetectorChoice, ModelChoice, NodeConfig, NodeStats, ReasonerServer, RosNode,
};
use ssmg_ros2::replay::MemoryFigures;
use ssmg_vlm::perceive::VlmPerception;
use ssmg_vlm::{NoReasoner, OpenAiClient, OpenAiConfig};

use crate::args::{Ros2Args, check_server, vlm_reasoner};
use crate::partial::{GRACEFUL, STOP};

/// Frames that came while a step was out: integrated into the navigator's occupancy
/// when it is back, the newest [`LateFrames::KEPT`] of them (the robot was held still,
/// so older ones add little); the rest counted.
#[derive(Default)]
struct LateFrames {
    frames: VecDeque<ssmg_map::DepthFrame>,
    figures: ssmg_ros2::node::LateFrameStats,
}

impl LateFrames {
    const KEPT: usize = 8;

    fn hold(&mut self, frame: ssmg_map::DepthFrame) {
        if self.frames.len() == Self::KEPT {
            self.frames.pop_front();
            self.figures.dropped += 1;
        }
        self.frames.push_back(frame);
    }

    /// Integrates the held frames; how many.
    fn integrate(&mut self, nav: &mut Navigator) -> Result<u32> {
        let mut n = 0;
        for f in self.frames.drain(..) {
            nav.memory_mut().occupancy_mut().integrate(&f)?;
            n += 1;
        }
        self.figures.integrated += u64::from(n);
        Ok(n)
    }
}

/// The navigator of a stepper known to be idle.
fn idle(stepper: &mut Stepper) -> Result<&mut Navigator> {
    stepper
        .navigator()
        .context("the navigator was lost to a failed step")
}

/// The client settings of a server the config names.
fn openai_of(server: &ReasonerServer) -> OpenAiConfig {
    OpenAiConfig {
        base_url: server.base_url.clone(),
        model: server.model.clone(),
        api_key_env: server.api_key_env.clone(),
        timeout: Duration::from_secs(server.timeout_s),
        ..OpenAiConfig::default()
    }
}

/// The node's config: defaults, then the config file, then the flags.
fn config(a: &Ros2Args) -> Result<NodeConfig> {
    let mut c = crate::config::load(a.config.as_deref())?.config;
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
    if let (Some(base_url), Some(model)) = (&a.base_url, &a.model) {
        c.perception.reasoner = Some(ReasonerServer {
            base_url: base_url.clone(),
            model: model.clone(),
            api_key_env: a.api_key_env.clone(),
            timeout_s: a.vlm_timeout_s,
        });
    }
    for (choice, flag) in [
        (&mut c.perception.scorer, &a.scorer),
        (&mut c.perception.captioner, &a.captioner),
    ] {
        match flag.as_deref() {
            Some("vlm") => *choice = ModelChoice::Vlm,
            Some(_) => *choice = ModelChoice::None,
            None => {}
        }
    }
    if let Some(file) = &a.memory {
        c.memory.file = Some(file.clone());
    }
    if let Some(topic) = &a.detections {
        // The flag names the robot's detector: the file's settings for it kept.
        let mut d = c.perception.detector_topic().cloned().unwrap_or_default();
        d.topic.clone_from(topic);
        c.perception.detector = Some(DetectorChoice::Topic(d));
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
    /// The stages the running goal went through, in order.
    stages: Vec<ssmg_policy::Stage>,
}

impl Status {
    /// The status; `step_out` is how long the navigator's step has been out.
    fn json(
        &self,
        stats: &NodeStats,
        queued: usize,
        step_out: Option<Duration>,
    ) -> serde_json::Value {
        serde_json::json!({
            "stage": self.stage,
            "target": self.target,
            "queued_goals": queued,
            "frames": stats.frames,
            "skipped": stats.skipped,
            "last_event": self.last_event,
            "last_result": self.results.last(),
            "step_out_s": step_out.map(|d| d.as_secs_f64()),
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
        v["stages"] = serde_json::json!(std::mem::take(&mut self.stages));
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
/// budget after exploring; the relevance scorer and captioner of `perception.scorer`
/// and `perception.captioner` (a model server's, on keyframes, or none); the reasoner
/// of `--base-url` or `perception.reasoner` if given (each server checked before the
/// node starts); velocity control through the safety filter.
fn navigator(spec: GridSpec, a: &Ros2Args, config: &NodeConfig) -> Result<Built> {
    let detector = topic_detector(config)?;
    let mut nav_config = a.ask.navigator(&config.navigator);
    if let Some(budget) = a.budget {
        nav_config.step_budget = budget;
    }
    crate::config::check_navigator(&nav_config)?;
    let perception = &config.perception;
    let reasoner: Box<dyn ssmg_vlm::Reasoner + Send> = match &perception.reasoner {
        None => Box::new(NoReasoner),
        Some(server) => {
            let openai = openai_of(server);
            check_server(&openai)?;
            vlm_reasoner(&openai, a.ask.questions(&config.questions))?
        }
    };
    // The perception models' server, checked too when it is not the reasoner's.
    let vlm = match perception.vlm_server() {
        Some(server) if perception.uses_vlm() => {
            let openai = openai_of(server);
            if perception.vlm.server.is_some() {
                check_server(&openai)?;
            }
            Some(openai)
        }
        _ => None,
    };
    let ask_vlm = |openai: &OpenAiConfig| -> Result<VlmPerception<OpenAiClient>> {
        Ok(VlmPerception::new(
            OpenAiClient::new(openai.clone())?,
            ssmg_vlm::perceive::PerceptionConfig {
                box_format: perception.vlm.box_format,
                ..ssmg_vlm::perceive::PerceptionConfig::default()
            },
        ))
    };
    let keyframes = perception.vlm.keyframes;
    let masks = box_masks(config);
    let categories = perception.vlm_detector().map(|_| Categories::default());
    let mut refusals = None;
    let models = Models {
        detector: match (&detector, &vlm, &categories) {
            (Some(d), _, _) => Box::new(d.clone()),
            (None, Some(openai), Some(c)) => {
                let d = VlmDetector::new(ask_vlm(openai)?, keyframes, c.clone(), masks)?;
                refusals = Some(d.refusals());
                Box::new(d)
            }
            _ => Box::new(NoDetector),
        },
        scorer: match (&vlm, perception.scorer) {
            (Some(openai), ModelChoice::Vlm) => {
                Box::new(VlmScorer::new(ask_vlm(openai)?, keyframes)?)
            }
            _ => Box::new(UniformScorer),
        },
        captioner: match (&vlm, perception.captioner) {
            (Some(openai), ModelChoice::Vlm) => {
                Box::new(VlmCaptioner::new(ask_vlm(openai)?, keyframes)?)
            }
            _ => Box::new(NoCaptioner),
        },
        reasoner,
    };
    // The safety filter keeps the outline the map plans for clear, not a default disc.
    let footprint = nav_config.memory.occupancy.footprint()?;
    let safety = SafetyFilter::new(SafetyConfig::default())?.with_footprint(footprint)?;
    let memory = start_memory(config, spec, nav_config.memory.clone())?;
    let nav = Navigator::with_memory(
        nav_config,
        memory,
        models,
        Box::new(PurePursuit::default()),
        Box::new(LongHorizon::default()),
    )?
    .with_safety(safety);
    Ok(Built {
        nav,
        topic: detector,
        categories,
        refusals,
    })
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

/// The memory the node starts from: the memory file's when there is one (its frame
/// must be the node's fixed frame), else an empty one over `spec`; in the fixed frame.
fn start_memory(config: &NodeConfig, spec: GridSpec, memory: MemoryConfig) -> Result<Memory> {
    let fixed = &config.topics.fixed_frame;
    let mut m = match &config.memory.file {
        Some(path) if path.exists() => {
            let m = Memory::load(path).with_context(|| {
                format!(
                    "{}: not a memory to resume (move it away to start afresh)",
                    path.display()
                )
            })?;
            if let Some(frame) = m.frame_id()
                && frame != fixed
            {
                bail!(
                    "{}: the memory is in frame {frame:?}, the node's fixed frame is {fixed:?}",
                    path.display()
                );
            }
            m
        }
        _ => Memory::new(spec, memory)?,
    };
    m.set_frame_id(fixed.clone());
    Ok(m)
}

/// The navigator's reader of the robot's detections, when the config names a topic:
/// boxes masked within the depth sensor's range.
fn topic_detector(config: &NodeConfig) -> Result<Option<TopicDetector>> {
    if config.perception.detector_topic().is_none() {
        return Ok(None);
    }
    Ok(Some(TopicDetector::new(box_masks(config))?))
}

/// Boxes become masks within the depth sensor's range.
fn box_masks(config: &NodeConfig) -> BoxMaskConfig {
    BoxMaskConfig {
        min_depth_m: config.depth.min_m,
        max_depth_m: config.depth.max_m,
        ..BoxMaskConfig::default()
    }
}

/// The navigator and the handles its detector is fed through.
struct Built {
    nav: Navigator,
    /// The robot's detector's boxes, set by the driver frame by frame.
    topic: Option<TopicDetector>,
    /// What the model server's detector looks for, set as goals begin.
    categories: Option<Categories>,
    /// Why the model server's detector refused boxes.
    refusals: Option<Refusals>,
}

/// The node's loop: its goals, the navigator's steps on their worker, the status.
struct Run {
    driver: RosDriver,
    stepper: Stepper,
    queue: VecDeque<NavGoal>,
    status: Status,
    /// Whether a goal is running.
    active: bool,
    /// Frames integrated since the memory was last refreshed.
    since_refresh: u32,
    late: LateFrames,
    hold_after: Duration,
    twist_period: Duration,
    last_hold: Option<Instant>,
    publish_period: Duration,
    last_publish: Option<Instant>,
    /// What a model server's detector looks for (set as each goal begins), and the
    /// config's categories for it.
    categories: Option<Categories>,
    looked_for: Vec<String>,
    /// Why the model server's detector refused boxes, said as events.
    refusals: Option<Refusals>,
    /// The memory file, how often it is saved, and when it last was.
    memory_file: Option<std::path::PathBuf>,
    save_period: Duration,
    last_save: Instant,
    json: bool,
}

impl Run {
    fn say(&self, line: &str) {
        if !self.json {
            eprintln!("{line}");
        }
    }

    /// One turn of the loop.
    fn turn(&mut self) -> Result<()> {
        let goals = self.driver.node().take_goals();
        self.queue.extend(goals);
        if let Some(out) = self.stepper.poll() {
            self.step_done(&out?)?;
        }
        for e in self.driver.node().drain_events() {
            self.say(&e.to_string());
            self.status.last_event = Some(e.to_string());
        }
        // Published between steps, before the next one starts, so that map and graph
        // go out however busy the worker is; while a long step is out (a model
        // thinking), the status alone; a short one is waited for.
        let out_for = self.stepper.stepping_for();
        if self
            .last_publish
            .is_none_or(|t| t.elapsed() >= self.publish_period)
            && out_for.is_none_or(|d| d >= self.hold_after)
        {
            self.publish()?;
            self.last_publish = Some(Instant::now());
        }
        match out_for {
            Some(d) => self.while_out(d)?,
            None => self.between_steps()?,
        }
        Ok(())
    }

    /// A step is back: the frames of its wait, then its command and its end.
    fn step_done(&mut self, out: &ssmg_policy::StepOutcome) -> Result<()> {
        let nav = idle(&mut self.stepper)?;
        self.since_refresh += self.late.integrate(nav)?;
        self.last_hold = None;
        self.driver.act(&out.command)?;
        // Of the navigator's events, the stages go into the goal's result and its
        // recoveries (a model's answer that could not be read, no path) into the
        // status's last event.
        let mut said = Vec::new();
        for e in nav.take_events() {
            match e {
                ssmg_policy::NavEvent::Stage { to, .. } => self.status.stages.push(to),
                ssmg_policy::NavEvent::Recovery { detail, .. } => {
                    said.push(format!("navigator: {detail}"));
                }
                _ => {}
            }
        }
        if let Some(r) = &self.refusals {
            said.extend(
                r.take()
                    .into_iter()
                    .map(|why| format!("model server: box refused: {why}")),
            );
        }
        for line in said {
            self.say(&line);
            self.status.last_event = Some(line);
        }
        let nav = idle(&mut self.stepper)?;
        if let Some(end) = out.end {
            // The goal's last value map and plan, however short it was.
            self.driver
                .node()
                .publish_navigation(nav.value_map(), nav.path())?;
            let r = nav.result(end);
            let steps = nav.steps();
            self.say(&format!("result: {r}"));
            self.status.finish(&r, steps);
            self.active = false;
        }
        Ok(())
    }

    /// A step is out: read the streams, keep their frames, hold the robot still.
    fn while_out(&mut self, out_for: Duration) -> Result<()> {
        self.driver.node().spin_once()?;
        if let Some(f) = self.driver.node().take_latest() {
            self.late.hold(f.frame);
        }
        if out_for >= self.hold_after
            && self
                .last_hold
                .is_none_or(|t| t.elapsed() >= self.twist_period)
        {
            self.driver.node().hold_still()?;
            self.last_hold = Some(Instant::now());
        }
        std::thread::sleep(Duration::from_millis(1));
        Ok(())
    }

    /// Between steps: the next goal, then a step on the next frame (or, without a
    /// goal, the frame mapped and the robot held still).
    fn between_steps(&mut self) -> Result<()> {
        let nav = idle(&mut self.stepper)?;
        if !self.active
            && let Some(goal) = self.queue.pop_front()
        {
            if !self.json {
                eprintln!("goal: {}", target_of(&goal));
            }
            self.status.target = Some(target_of(&goal));
            self.status.stage = "navigating".into();
            if let Some(c) = &self.categories {
                c.set_for_goal(&goal.category, &self.looked_for, nav.memory());
            }
            nav.next_goal(goal)?;
            self.active = true;
        }
        match self.driver.observe() {
            Ok(obs) if self.active => self.stepper.start(obs)?,
            Ok(obs) => {
                // No goal: the frame and its objects mapped on the worker (the
                // detector may be a model), the robot held still (the outcome's stop).
                self.stepper.start_mapping(obs)?;
                self.since_refresh += 1;
            }
            Err(e) => {
                self.status.last_event = Some(e.to_string());
                self.driver.act(&Command::Discrete(Action::Stop))?;
            }
        }
        Ok(())
    }

    /// The status; map, graph, value map and plan too between steps.
    fn publish(&mut self) -> Result<()> {
        let stats = self.driver.node().stats();
        let s = self
            .status
            .json(&stats, self.queue.len(), self.stepper.stepping_for());
        if let Some(nav) = self.stepper.navigator() {
            if self.since_refresh > 0 {
                nav.memory_mut().refresh();
                self.since_refresh = 0;
            }
            self.driver.node().publish_memory(nav.memory(), &s)?;
            if self.active {
                self.driver
                    .node()
                    .publish_navigation(nav.value_map(), nav.path())?;
            }
            if let Some(path) = &self.memory_file
                && self.last_save.elapsed() >= self.save_period
            {
                // A failed save is said and tried again next period; the one at the
                // end is an error.
                if let Err(e) = nav.memory().save(path) {
                    self.status.last_event = Some(format!("{}: not saved: {e}", path.display()));
                }
                self.last_save = Instant::now();
            }
        } else {
            self.driver.node().publish_status(&s)?;
        }
        Ok(())
    }

    /// The robot stopped, the step that is out waited for (its command not sent), the
    /// last frames integrated, a goal still running cancelled, the last publication.
    fn finish(mut self) -> Result<(Navigator, NodeStats, Vec<serde_json::Value>)> {
        self.driver.act(&Command::Discrete(Action::Stop))?;
        if self.stepper.stepping_for().is_some() {
            self.say("waiting for the navigator's step (a model's answer) to end");
            drop(self.stepper.wait());
        }
        let mut nav = self.stepper.into_navigator()?;
        self.late.integrate(&mut nav)?;
        if self.active {
            self.status.finish(&SubtaskResult::Cancelled, nav.steps());
        }
        nav.memory_mut().refresh();
        let mut stats = self.driver.node().stats();
        let s = self.status.json(&stats, self.queue.len(), None);
        self.driver.node().publish_memory(nav.memory(), &s)?;
        if let Some(path) = &self.memory_file {
            nav.memory()
                .save(path)
                .with_context(|| format!("{}: the memory was not saved", path.display()))?;
        }
        stats.late_frames = self.late.figures;
        stats.model_boxes_refused = self.refusals.as_ref().map_or(0, Refusals::count);
        Ok((nav, stats, self.status.results))
    }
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
    let Built {
        nav,
        topic: detector,
        categories,
        refusals,
    } = navigator(spec, a, &config)?;
    let looked_for = config
        .perception
        .vlm_detector()
        .map(|v| v.categories.clone())
        .unwrap_or_default();
    // Before any goal, the mapping looks for the config's categories.
    if let Some(c) = &categories {
        c.set(looked_for.clone());
    }
    let (memory_file, save_period_s) = (config.memory.file.clone(), config.memory.save_period_s);
    let node = RosNode::new(config, spec, MemoryConfig::default())?;
    let mut driver = RosDriver::new(node, driver_config)?;
    if let Some(d) = detector {
        driver = driver.with_detector(d);
    }
    let started = Instant::now();
    let max = a.max_seconds.map(Duration::from_secs);
    // Each step runs on a worker: while one waits for a model, the loop reads the
    // sensors, publishes the status and holds the robot still.
    let mut run = Run {
        stepper: Stepper::new(nav),
        queue: VecDeque::new(),
        status: Status {
            stage: "mapping".into(),
            target: None,
            last_event: None,
            results: Vec::new(),
            stages: Vec::new(),
        },
        active: false,
        since_refresh: 0,
        late: LateFrames::default(),
        hold_after: Duration::from_secs_f64(driver_config.hold_after_s),
        twist_period: Duration::from_secs_f64(1.0 / driver_config.twist_rate_hz),
        last_hold: None,
        publish_period,
        last_publish: None,
        categories,
        looked_for,
        refusals,
        memory_file: memory_file.clone(),
        save_period: Duration::from_secs_f64(save_period_s),
        last_save: Instant::now(),
        json: a.json,
        driver,
    };
    while !STOP.load(Ordering::SeqCst) && max.is_none_or(|m| started.elapsed() < m) {
        run.turn()?;
    }
    let (nav, stats, results) = run.finish()?;
    report(a, stats, &nav, results, started)
}
