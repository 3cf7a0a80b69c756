//! Your own models in a navigator: a detector, a captioner and a relevance scorer of
//! yours, and a chat model behind `VlmReasoner`, driving a robot through the `Driver`
//! seam.
//!
//! ```sh
//! cargo run --release -p ssmg-examples --example own_models
//! cargo run --release -p ssmg-examples --example own_models -- --base-url http://127.0.0.1:11434/v1 --model qwen2.5vl
//! ```
//!
//! The robot here is the gridworld's base (`ssmg_sim::sim::SimBase`, a `Driver`); on
//! yours it is your driver (`ssmg_ros2::driver::RosDriver` on ROS 2). The three models
//! are stand-ins with the real signatures: replace each body with your network's
//! inference. The stand-in detector reads the simulator's ground truth (a network
//! would read `observation.rgb`); the chat model, unless `--base-url` names your
//! server, answers from the prompt's text as a model would, in the format the prompt
//! asks for.

use anyhow::{Context, Result};
use ssmg_map::{Captioner, Detection, Detector, MapError, Observation, PixelBox, RelevanceScorer};
use ssmg_policy::{DiscreteController, Driver, Models, NavGoal, Navigator, NavigatorConfig};
use ssmg_vlm::{ChatModel, ChatRequest, ChatResponse, Part, ReasonerConfig, VlmError, VlmReasoner};

/// Your detector: boxes, scores, categories and masks in one observation.
struct MyDetector {
    /// Stands in for a network: the simulator's view of the truth.
    truth: ssmg_sim::sim::SimDetector,
}

impl Detector for MyDetector {
    fn detect(&mut self, observation: &Observation) -> Result<Vec<Detection>, MapError> {
        // Your network's inference here, on `observation.rgb` (and depth, if it reads it).
        self.truth.detect(observation)
    }
}

/// Your captioner: a sentence about a region of the image.
struct MyCaptioner;

impl Captioner for MyCaptioner {
    fn caption(&mut self, observation: &Observation) -> Result<String, MapError> {
        let (w, h) = (observation.rgb.width(), observation.rgb.height());
        Ok(format!("an indoor view, {w} x {h} pixels"))
    }

    fn caption_region(
        &mut self,
        _observation: &Observation,
        region: &PixelBox,
    ) -> Result<String, MapError> {
        // Your captioning model here, on the region's crop.
        let (w, h) = (region.u_max - region.u_min, region.v_max - region.v_min);
        Ok(format!("an object filling {w} x {h} pixels"))
    }
}

/// Your relevance scorer: how well the image matches a sentence (a CLIP-like model);
/// the navigator's value map is made of its scores.
struct MyScorer;

impl RelevanceScorer for MyScorer {
    fn score(&mut self, _observation: &Observation, _text: &str) -> Result<f32, MapError> {
        // Your image-text model here. Even scores leave the value map saying only what
        // was seen.
        Ok(0.5)
    }
}

/// A chat model that answers from the prompt's text alone, in the format asked: a
/// node whose listed objects include the goal's category is likely, a candidate of
/// the goal's class is the target. Stands in for your model server.
struct KeywordChat;

impl ChatModel for KeywordChat {
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError> {
        let text: String = request
            .messages
            .iter()
            .flat_map(|m| &m.parts)
            .filter_map(|p| match p {
                Part::Text(t) => Some(t.as_str()),
                Part::ImagePng(_) => None,
            })
            .collect::<Vec<_>>()
            .join("\n");
        // Object goals read `find an object of the category "bed"`.
        let category = text
            .split_once("category \"")
            .and_then(|(_, rest)| rest.split_once('"'))
            .map_or("", |(c, _)| c);
        let mentioned = !category.is_empty() && text.matches(category).count() > 1;
        let answer = if text.contains("\"is_target\"") {
            let class = format!("of class \"{category}\"");
            format!(
                "{{\"is_target\": {}, \"confidence\": 0.9}}",
                text.contains(&class)
            )
        } else if text.contains("\"belief\"") {
            format!(
                "{{\"belief\": {}, \"reason\": \"by the objects listed\", \"object_ids\": []}}",
                if mentioned { 8 } else { 4 }
            )
        } else {
            // A question this stand-in does not answer (a batch, a floor): the reasoner
            // falls back, as it does on any unreadable answer.
            "I cannot tell.".to_owned()
        };
        Ok(ChatResponse {
            text: answer,
            usage: None,
            attempts: 1,
        })
    }
}

/// A chat model that counts the requests it passes on to `inner`.
struct Counted<C> {
    inner: C,
    calls: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl<C: ChatModel> ChatModel for Counted<C> {
    fn complete(&mut self, request: &ChatRequest) -> Result<ChatResponse, VlmError> {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.inner.complete(request)
    }
}

/// What a run found.
#[derive(Debug)]
pub struct Outcome {
    /// Goals given.
    pub goals: usize,
    /// Goals the robot stopped at, by the simulator's truth.
    pub reached: usize,
    /// Questions the reasoner asked its chat model.
    pub questions: u64,
}

/// Runs `goals` object goals in a generated house with your models; `server` is an
/// OpenAI-compatible chat server to ask instead of the stand-in.
pub fn run(goals: usize, server: Option<ssmg_vlm::OpenAiConfig>) -> Result<Outcome> {
    use ssmg_sim::sim::{BaseNoise, GoalKind, SimBase, SimConfig, make_episode, perception_for};
    let world = std::sync::Arc::new(ssmg_sim::world::generate(
        ssmg_sim::world::BuildingKind::House,
        3,
    )?);
    let sim = SimConfig::at(160, 120)?;
    let episode = make_episode(world.clone(), 3, goals, &[GoalKind::Object], &sim.camera)
        .context("the house has too few objects for the goals")?;
    // Your robot's driver.
    let mut robot = SimBase::new(
        world.clone(),
        sim.camera,
        episode.start,
        BaseNoise::default(),
        3,
    );
    let (truth, _, _) = perception_for(&world, &robot, &sim, 3);
    let chat: Box<dyn ChatModel + Send> = match server {
        Some(server) => Box::new(ssmg_vlm::OpenAiClient::new(server)?),
        None => Box::new(KeywordChat),
    };
    let calls = std::sync::Arc::default();
    let chat = Counted {
        inner: chat,
        calls: std::sync::Arc::clone(&calls),
    };
    let reasoner = VlmReasoner::new(chat, ReasonerConfig::default())?;
    let models = Models {
        detector: Box::new(MyDetector { truth }),
        scorer: Box::new(MyScorer),
        captioner: Box::new(MyCaptioner),
        reasoner: Box::new(reasoner),
    };
    // The memory grid: the house and 2 m around it (it grows if the robot goes further).
    let house = world.spec();
    let margin = (2.0 / house.resolution_m()) as usize;
    let o = house.origin_xy();
    let spec = ssmg_map::GridSpec::new(
        house.resolution_m(),
        [o[0] - 2.0, o[1] - 2.0],
        house.width() + 2 * margin,
        house.height() + 2 * margin,
    )?;
    let config = NavigatorConfig {
        step_budget: 300,
        ..NavigatorConfig::default()
    };
    let mut nav = Navigator::new(
        config,
        spec,
        models,
        Box::new(DiscreteController::default()),
        Box::new(ssmg_plan::LongHorizon::default()),
    )?;
    // The simulator's truth, to score each stop.
    let truth = world.navigable();
    let mut reached = 0;
    for (i, goal) in episode.goals.iter().enumerate() {
        nav.next_goal(goal.goal.clone())?;
        // The loop a robot runs: observe, step, act, until the subtask ends.
        let end = loop {
            let obs = robot.observe()?;
            let out = nav.step(&obs)?;
            robot.act(&out.command)?;
            if let Some(end) = out.end {
                break end;
            }
        };
        let here = robot.pose().position();
        let ok = end == ssmg_policy::SubtaskEnd::Stopped
            && episode.geodesic_to_nearest(Some(&truth), here, &goal.viewpoints)
                <= sim.success_radius_m;
        reached += usize::from(ok);
        println!(
            "goal {}: {} -> {end}{}",
            i + 1,
            describe(&goal.goal),
            if ok { ", reached" } else { "" }
        );
    }
    Ok(Outcome {
        goals: episode.goals.len(),
        reached,
        questions: calls.load(std::sync::atomic::Ordering::Relaxed),
    })
}

fn describe(goal: &NavGoal) -> &str {
    goal.category.as_str()
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let server = flag("--base-url")
        .zip(flag("--model"))
        .map(|(base_url, model)| ssmg_vlm::OpenAiConfig {
            base_url,
            model,
            ..ssmg_vlm::OpenAiConfig::default()
        });
    let o = run(4, server)?;
    println!(
        "{} of {} goals reached, {} questions to the chat model",
        o.reached, o.goals, o.questions
    );
    Ok(())
}
