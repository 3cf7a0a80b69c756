//! The command line: one `Args` struct per subcommand, the shared reasoner flags, and
//! parsers for the values clap cannot type by itself.

// clap prints the fields' doc comments as help text, where backticks would show literally.
#![allow(clippy::doc_markdown)]

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use ssmg_policy::{FloorOrder, NavigatorConfig, Variant};
use ssmg_sim::eval::VlmSettings;
use ssmg_sim::sim::{GoalKind, ReasonerQuality};
use ssmg_skeleton::SkeletonConfig;
use ssmg_vlm::{OpenAiClient, OpenAiConfig, Reasoner, ReasonerConfig, VlmReasoner};

#[derive(Parser)]
#[command(name = "ssmg", version, about = "SSMG-Nav: lifelong object navigation")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// One lifelong episode in a generated house (or a floorplan), with simulated models:
    /// per-subtask results, an MCAP log for Foxglove and a picture.
    #[command(
        after_help = "Writes ssmg-demo.mcap and ssmg-demo.png into --out (default: the current folder).\n\nExamples:\n  ssmg demo\n  ssmg demo --seed 3 --out /tmp/run\n  ssmg demo --floorplan ../shared/floorplans/houseexpo/0a1b29dba355df2ab02630133187bfab.json\n  ssmg demo --reasoner openai --base-url http://127.0.0.1:11434/v1 --model qwen2.5vl"
    )]
    Demo(DemoArgs),
    /// The lifelong benchmark: run a method over seeded episodes (or write a set with --generate).
    #[command(
        after_help = "Floorplans: generated:house, generated:office, files or folders of HouseExpo .json,\nRaster-to-Vector .txt, ROS .yaml and NAME.building.yaml (several floors), and\ngenerated:building. Methods: ssmg-lhp, ssmg-lhp-norevisit, ssmg-greedy, value-greedy,\nsemantic-greedy, and in buildings ssmg-lhp-floor-by-floor.\n\nExamples:\n  ssmg eval --floorplans generated:house --episodes 20 --method ssmg-lhp --json\n  ssmg eval --generate --floorplans ../shared/floorplans/houseexpo --episodes 100 --out set.json\n  ssmg eval --episodes-file set.json --method value-greedy --jobs 2 --out results/value\n  ssmg eval --floorplans generated:house --subtasks 1 --kinds object --episodes 50"
    )]
    Eval(EvalArgs),
    /// Time a hot path on simulated data.
    #[command(after_help = "Example:\n  ssmg bench map --frames 200 --json")]
    Bench(BenchArgs),
    /// Check that a vision-language model server answers (one short prompt).
    #[command(
        after_help = "Examples:\n  ssmg vlm-check --base-url http://127.0.0.1:11434/v1 --model qwen2.5vl\n  ssmg vlm-check --base-url https://api.example.com/v1 --model qwen-vl-plus --api-key-env MY_API_KEY"
    )]
    VlmCheck(VlmCheckArgs),
    /// Order visits to candidates to minimise the expected travel until the target is found.
    #[command(
        after_help = "Input JSON: {\"start\": 0, \"dist\": [[...], ...], \"prob\": [...]} (one per node; the start's entry is\nignored, the rest renormalised) or \"belief\": [...] with \"tau\": x; optional \"solver\": \"auto\" | \"two-opt\" | \"lhp\" | \"exact\".\n\nExample:\n  ssmg plan --input problem.json --json"
    )]
    Plan(PlanArgs),
    /// Extract the skeleton graph of a ROS map's free space and time it.
    #[command(
        after_help = "Example:\n  ssmg skeleton --map ../shared/floorplans/ros_maps/willow_full_0.05.yaml --out willow.png --reps 10 --json"
    )]
    Skeleton(SkeletonArgs),
    /// Build a memory (maps, skeleton, memory graph) from a rosbag2 bag of RGB-D frames and
    /// transforms.
    #[command(
        after_help = "BAG is a rosbag2 folder (metadata.yaml and .mcap files) or one .mcap file, read once as a\nstream in bounded memory. Writes ssmg-replay.memory, ssmg-replay.png and ssmg-replay.mcap (in the bag's\nfixed frame, on the bag's clock, with the robot's transforms) into --out (default: the current folder).\nDepth follows REP 117: 0 (16UC1) and NaN are no reading, +inf nothing within range.\n\nA config file (YAML) may set any of (defaults shown):\n  topics:\n    color: /camera/color/image_raw\n    depth: /camera/depth/image_raw\n    camera_info: /camera/color/camera_info\n    tf: /tf\n    tf_static: /tf_static\n    odometry: ''  # or a nav_msgs/Odometry topic to pose the base instead of /tf\n    fixed_frame: odom\n    base_frame: base_link\n    sync_tolerance_s: 0.05\n    tf_tolerance_s: 0.1\n    wait_s: 1.0\n    static_transforms: []  # fixed transforms the bag lacks, as {parent, child, translation_m, rotation_xyzw}\n  depth:  # the sensor's usable range\n    min_m: 0.5\n    max_m: 5.0\n    pixel_stride: null  # every n-th pixel (1 to 16); null: rays at max_m within half a cell\n  max_extent_m: 100.0  # the map stays within this of the first frame\n\nExample:\n  ssmg replay my_run/ --depth /camera/aligned_depth_to_color/image_raw --max-depth-m 4 --out mem --json"
    )]
    Replay(ReplayArgs),
    /// Run as a ROS 2 node: RGB-D, camera info and TF from DDS topics into the memory,
    /// goals from /ssmg/goal driven as twists on /cmd_vel, map, graph and status published.
    #[command(
        after_help = "Joins DDS domain --domain-id (pure Rust DDS: no ROS install needed). Maps from the first frame;\ngoals on /ssmg/goal (JSON: {\"kind\": \"object\", \"category\": \"chair\"}, \"description\" with \"text\", or \"image\"\nwith the picture on /ssmg/goal_image) run one after another; without one the robot is held still.\nObjects are found by the robot's own detector (--detections TOPIC: vision_msgs/Detection2DArray, each box\nmasked from depth) or a model server's boxes (perception.detector: {vlm: ...}); without either, goals end by --budget.\nEach step runs beside the node's loop: while a model thinks, the robot is held still and the status goes on.\n--memory FILE keeps the memory across runs (its frame must be fixed_frame).\nStops on Ctrl-C or after --max-seconds, publishing a zero twist first.\n\n--config FILE (YAML) sets any key: topics, frames, QoS, the driver, perception, memory and the\nnavigator's parameters. `ssmg config` prints every key with its default and documentation\n(docs/reference/config.md); flags given override the file.\n\nExample:\n  ssmg ros2 --depth /camera/aligned_depth_to_color/image_raw --detections /detections --max-seconds 600 --json"
    )]
    Ros2(Ros2Args),
    /// Print the full default configuration, every key with its documentation (YAML):
    /// the file `--config` reads for `demo`, `eval` and `ros2`.
    #[command(after_help = "Examples:\n  ssmg config > ssmg.yaml\n  ssmg config --check ssmg.yaml")]
    Config(ConfigArgs),
}

/// `ssmg config`.
#[derive(Debug, Clone, Args)]
pub struct ConfigArgs {
    /// Print it as the configuration reference page (docs/reference/config.md).
    #[arg(long)]
    pub markdown: bool,
    /// Check a configuration file instead: read it as `--config` does and print it
    /// whole, with the defaults it left out.
    #[arg(long, conflicts_with = "markdown")]
    pub check: Option<PathBuf>,
}

/// Which reasoner answers the navigator's questions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReasonerKind {
    /// The simulated reasoner (its own commonsense table, seeded noise).
    Sim,
    /// An OpenAI-compatible chat server (--base-url, --model).
    Openai,
}

/// The reasoner flags `demo` and `eval` share.
#[derive(Debug, Clone, Args)]
pub struct VlmArgs {
    /// `sim` (the simulated reasoner) or `openai` (an OpenAI-compatible server).
    #[arg(long, value_enum, default_value_t = ReasonerKind::Sim)]
    pub reasoner: ReasonerKind,
    /// OpenAI-compatible base URL, up to and including /v1 (with --reasoner openai).
    #[arg(long)]
    pub base_url: Option<String>,
    /// Model name (with --reasoner openai).
    #[arg(long)]
    pub model: Option<String>,
    /// Environment variable holding the API key (with --reasoner openai).
    #[arg(long)]
    pub api_key_env: Option<String>,
    /// Seconds to wait for one answer of the model server (1 to 600; with --reasoner openai).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=600))]
    pub vlm_timeout_s: u64,
    /// `sim` (the simulator's detector) or `vlm` (the model server's open-vocabulary
    /// boxes on keyframes, masked from depth; --base-url, --model).
    #[arg(long, value_enum, default_value_t = PerceptionKind::Sim)]
    pub detector: PerceptionKind,
    /// `sim` or `vlm`: the value map's relevance from the model server, on keyframes.
    #[arg(long, value_enum, default_value_t = PerceptionKind::Sim)]
    pub scorer: PerceptionKind,
    /// `sim` or `vlm`: captions of detected objects from the model server.
    #[arg(long, value_enum, default_value_t = PerceptionKind::Sim)]
    pub captioner: PerceptionKind,
    /// How the model server writes boxes (with --detector vlm).
    #[arg(long, value_enum, default_value_t = BoxFormatArg::PixelsXyxy)]
    pub box_format: BoxFormatArg,
    #[command(flatten)]
    pub ask: AskArgs,
}

/// Which model a perception part is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PerceptionKind {
    /// The simulator's.
    Sim,
    /// The model server's (--base-url, --model), on keyframes.
    Vlm,
}

/// How a model writes a box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BoxFormatArg {
    /// `[x1, y1, x2, y2]` in pixels (Qwen2.5-VL).
    PixelsXyxy,
    /// `[x1, y1, x2, y2]` in 0..1000 (Qwen2-VL).
    Norm1000Xyxy,
    /// `[ymin, xmin, ymax, xmax]` in 0..1000 (Gemini).
    Norm1000Yxyx,
}

impl BoxFormatArg {
    const fn format(self) -> ssmg_vlm::perceive::BoxFormat {
        use ssmg_vlm::perceive::BoxFormat;
        match self {
            Self::PixelsXyxy => BoxFormat::PixelsXyxy,
            Self::Norm1000Xyxy => BoxFormat::Norm1000Xyxy,
            Self::Norm1000Yxyx => BoxFormat::Norm1000Yxyx,
        }
    }
}

/// How the navigator asks its reasoner (`demo`, `eval` and `ros2`).
#[derive(Debug, Clone, Copy, Args)]
pub struct AskArgs {
    /// Nodes scored, or candidates judged, by one question (1 to 64; 1 asks about one at a time).
    /// (default 1; over the file's `questions.batch_size`).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub vlm_batch: Option<u64>,
    /// Reasoner questions per subtask (0 to 100000); when they are spent, node beliefs
    /// come from the value map and candidates are taken on the detector's word.
    #[arg(long, value_parser = clap::value_parser!(u32).range(0..=100_000))]
    pub vlm_budget: Option<u32>,
    /// Ask again about a node whose prompt is unchanged, instead of reusing the belief an
    /// earlier subtask got for the same goal.
    #[arg(long)]
    pub no_vlm_reuse: bool,
    /// Steps after a verdict on a candidate before it is judged again while exploring
    /// (0 to 10000; 0 asks again whenever its views change); one the robot comes
    /// near is judged at once.
    /// (default 0).
    #[arg(long, value_parser = clap::value_parser!(u32).range(0..=10_000))]
    pub reverify_after: Option<u32>,
}

impl AskArgs {
    /// The navigator's side of the flags given, over `config` (the file's).
    pub fn navigator(&self, config: &NavigatorConfig) -> NavigatorConfig {
        let mut c = config.clone();
        if self.vlm_budget.is_some() {
            c.vlm_budget = self.vlm_budget;
        }
        if self.no_vlm_reuse {
            c.reuse_beliefs = false;
        }
        if let Some(steps) = self.reverify_after {
            c.reverify_after_steps = steps;
        }
        c
    }

    /// How the reasoner is asked: `--vlm-batch` if given, over `questions` (the file's).
    pub fn questions(&self, questions: &ReasonerConfig) -> ReasonerConfig {
        ReasonerConfig {
            batch_size: self
                .vlm_batch
                .and_then(|b| usize::try_from(b).ok())
                .unwrap_or(questions.batch_size),
            ..*questions
        }
    }
}

/// A simulated run's reasoner settings, from the navigator's and the reasoner's
/// configurations.
pub const fn vlm_settings(navigator: &NavigatorConfig, questions: &ReasonerConfig) -> VlmSettings {
    VlmSettings {
        batch_size: questions.batch_size,
        budget: navigator.vlm_budget,
        reuse_beliefs: navigator.reuse_beliefs,
        stop_rule: navigator.experimental.stop_rule,
        reverify_after_steps: navigator.reverify_after_steps,
    }
}

impl VlmArgs {
    /// The chat server to ask, with `--reasoner openai`; `None` for the simulated one.
    pub fn openai(&self) -> Result<Option<OpenAiConfig>> {
        if self.reasoner == ReasonerKind::Sim {
            return Ok(None);
        }
        Ok(Some(OpenAiConfig {
            base_url: self
                .base_url
                .clone()
                .context("--reasoner openai needs --base-url")?,
            model: self
                .model
                .clone()
                .context("--reasoner openai needs --model")?,
            api_key_env: self.api_key_env.clone(),
            timeout: std::time::Duration::from_secs(self.vlm_timeout_s),
            ..OpenAiConfig::default()
        }))
    }
}

impl VlmArgs {
    /// Whether any perception part is the model server's.
    pub fn perceives_by_vlm(&self) -> bool {
        [self.detector, self.scorer, self.captioner].contains(&PerceptionKind::Vlm)
    }

    /// The model server's perception parts (`--detector`, `--scorer`, `--captioner
    /// vlm`) for an episode, each with its own client; `None` when every part is the
    /// simulator's. The server is the reasoner's flags' (`--base-url`, `--model`),
    /// whichever the reasoner is.
    pub fn perception_parts(
        &self,
    ) -> Result<Option<impl Fn() -> Result<ssmg_sim::eval::ModelParts> + Sync + use<>>> {
        use ssmg_policy::vlm_models::{
            Categories, KeyframeConfig, VlmCaptioner, VlmDetector, VlmScorer,
        };
        if !self.perceives_by_vlm() {
            return Ok(None);
        }
        let server = OpenAiConfig {
            base_url: self
                .base_url
                .clone()
                .context("--detector, --scorer or --captioner vlm needs --base-url")?,
            model: self
                .model
                .clone()
                .context("--detector, --scorer or --captioner vlm needs --model")?,
            api_key_env: self.api_key_env.clone(),
            timeout: std::time::Duration::from_secs(self.vlm_timeout_s),
            ..OpenAiConfig::default()
        };
        check_server(&server)?;
        let (detector, scorer, captioner) = (self.detector, self.scorer, self.captioner);
        let format = self.box_format.format();
        Ok(Some(move || {
            let ask = || -> Result<ssmg_vlm::perceive::VlmPerception<OpenAiClient>> {
                Ok(ssmg_vlm::perceive::VlmPerception::new(
                    OpenAiClient::new(server.clone())?,
                    ssmg_vlm::perceive::PerceptionConfig {
                        box_format: format,
                        ..ssmg_vlm::perceive::PerceptionConfig::default()
                    },
                ))
            };
            let keyframes = KeyframeConfig::default();
            let mut parts = ssmg_sim::eval::ModelParts::default();
            if detector == PerceptionKind::Vlm {
                let categories = Categories::default();
                parts.detector = Some(Box::new(VlmDetector::new(
                    ask()?,
                    keyframes,
                    categories.clone(),
                    ssmg_map::BoxMaskConfig::default(),
                )?));
                parts.categories = Some((categories, Vec::new()));
            }
            if scorer == PerceptionKind::Vlm {
                parts.scorer = Some(Box::new(VlmScorer::new(ask()?, keyframes)?));
            }
            if captioner == PerceptionKind::Vlm {
                parts.captioner = Some(Box::new(VlmCaptioner::new(ask()?, keyframes)?));
            }
            Ok(parts)
        }))
    }
}

/// One short request to the model server before any episode starts: a server that is
/// not there, or does not answer within the timeout (10 s at most here), is exit 2 now
/// rather than minutes of fallbacks later.
pub fn check_server(config: &OpenAiConfig) -> Result<()> {
    let config = OpenAiConfig {
        timeout: config.timeout.min(std::time::Duration::from_secs(10)),
        ..config.clone()
    };
    ask_once(&config, "Reply with OK.", 8)
        .with_context(|| format!("the model server at {} does not answer", config.base_url))?;
    Ok(())
}

/// One text prompt to the chat server `config` names, one attempt (no retry), so that
/// it takes at most the config's timeout.
pub fn ask_once(
    config: &OpenAiConfig,
    prompt: &str,
    max_tokens: u32,
) -> Result<ssmg_vlm::ChatResponse, ssmg_vlm::VlmError> {
    use ssmg_vlm::ChatModel as _;
    let mut client = OpenAiClient::new(OpenAiConfig {
        max_retries: 0,
        ..config.clone()
    })?;
    client.complete(&ssmg_vlm::ChatRequest {
        messages: vec![ssmg_vlm::Message::text(ssmg_vlm::Role::User, prompt)],
        max_tokens,
        temperature: 0.0,
    })
}

/// A reasoner that asks the chat server `config` names.
pub fn vlm_reasoner(
    config: &OpenAiConfig,
    questions: ReasonerConfig,
) -> Result<Box<dyn Reasoner + Send>, ssmg_vlm::VlmError> {
    let client = OpenAiClient::new(config.clone())?;
    Ok(Box::new(VlmReasoner::new(client, questions)?))
}

/// Most episodes `ssmg eval --generate` writes: a set is held in memory whole.
pub const MAX_EPISODES: u64 = 100_000;

/// A count from 1 to `max`, refused by clap before anything runs (a count is
/// allocated for).
fn counts(max: u64) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(1..=max)
}

/// A camera resolution, `WIDTHxHEIGHT`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Resolution {
    pub width: usize,
    pub height: usize,
}

/// Parses `WIDTHxHEIGHT`, each side 16 (height 12) to 4096 pixels.
pub fn parse_resolution(s: &str) -> Result<Resolution, String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| "expected WIDTHxHEIGHT, e.g. 320x240".to_owned())?;
    let side = |v: &str, what: &str| {
        v.trim()
            .parse::<usize>()
            .map_err(|e| format!("{what} {v:?}: {e}"))
    };
    let (width, height) = (side(w, "width")?, side(h, "height")?);
    if !(16..=4096).contains(&width) || !(12..=4096).contains(&height) {
        return Err("each side must be 16 to 4096 pixels".into());
    }
    Ok(Resolution { width, height })
}

/// Subtasks per episode, `MIN..MAX` (or one number).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SubtaskRange {
    pub min: usize,
    pub max: usize,
}

/// Parses `MIN..MAX` (or `N`) with 1 <= MIN <= MAX <= 50.
pub fn parse_subtask_range(s: &str) -> Result<SubtaskRange, String> {
    let (a, b) = s.split_once("..").unwrap_or((s, s));
    let number = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("{v:?}: {e}"));
    let (min, max) = (number(a)?, number(b)?);
    if min == 0 || min > max || max > 50 {
        return Err("expected MIN..MAX with 1 <= MIN <= MAX <= 50".into());
    }
    Ok(SubtaskRange { min, max })
}

/// `ssmg demo`.
#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// A floorplan (HouseExpo .json, Raster-to-Vector .txt, ROS .yaml), a building of several
    /// floors (NAME.building.yaml), or generated:house, generated:office,
    /// generated:building; default: a generated house.
    #[arg(long)]
    pub floorplan: Option<PathBuf>,
    /// Seed of the world, episode, noise and simulated models.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// Subtasks (default: 6 to 8, from the seed).
    #[arg(long)]
    pub subtasks: Option<usize>,
    /// Camera resolution, WIDTHxHEIGHT.
    #[arg(long, default_value = "320x240", value_parser = parse_resolution)]
    pub camera: Resolution,
    /// Steps per subtask (default 500, or the file's `navigator.step_budget`).
    #[arg(long)]
    pub budget: Option<u32>,
    /// A configuration file (YAML; `ssmg config` prints every key): its `navigator` and
    /// `questions` sections. Flags given override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The camera's depth sensor: `ideal` (exact depth), `structured-light` (a Kinect
    /// v1's holes, quantisation and outliers, colour not registered) or `stereo` (a
    /// RealSense D435's); docs/research/README.md reports the five methods with one.
    #[arg(long, default_value = "ideal")]
    pub sensor: ssmg_sim::sim::DepthSensor,
    #[command(flatten)]
    pub vlm: VlmArgs,
}

/// The ablation's methods, by their command-line names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// SSMG with the long-horizon planner (the full method).
    SsmgLhp,
    /// SSMG, the long-horizon planner over frontiers, no revisiting.
    SsmgLhpNorevisit,
    /// The full method in a building with per-floor memories and no floor graph: it
    /// searches floors in index order (the multi-floor baseline).
    SsmgLhpFloorByFloor,
    /// SSMG, the single best target.
    SsmgGreedy,
    /// The current goal's value map only, the single best target (VLFM-like).
    ValueGreedy,
    /// Object semantics kept, no skeleton, the single best target.
    SemanticGreedy,
}

impl Method {
    /// The name on the command line and in results.
    pub const fn name(self) -> &'static str {
        match self {
            Self::SsmgLhp => "ssmg-lhp",
            Self::SsmgLhpNorevisit => "ssmg-lhp-norevisit",
            Self::SsmgLhpFloorByFloor => "ssmg-lhp-floor-by-floor",
            Self::SsmgGreedy => "ssmg-greedy",
            Self::ValueGreedy => "value-greedy",
            Self::SemanticGreedy => "semantic-greedy",
        }
    }

    /// The navigator variant (every name but the floor-by-floor baseline's, the full
    /// method's variant, is one of [`Variant::NAMED`]; a test checks).
    pub fn variant(self) -> Variant {
        Variant::by_name(self.name()).unwrap_or(Variant::FULL)
    }

    /// The method of a navigator variant and floor order, if there is one.
    pub fn of(variant: Variant, floor_order: FloorOrder) -> Option<Self> {
        Self::value_variants()
            .iter()
            .copied()
            .find(|m| m.variant() == variant && m.floor_order() == floor_order)
    }

    /// How the method chooses the next floor of a building.
    pub const fn floor_order(self) -> FloorOrder {
        match self {
            Self::SsmgLhpFloorByFloor => FloorOrder::ByIndex,
            _ => FloorOrder::FloorGraph,
        }
    }
}

/// The simulated reasoner's quality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Quality {
    /// A good model (the default).
    Strong,
    /// A weaker one.
    Weak,
    /// A perfect one.
    Oracle,
}

impl Quality {
    /// The simulated reasoner's noise.
    pub const fn reasoner(self) -> ReasonerQuality {
        match self {
            Self::Strong => ReasonerQuality::STRONG,
            Self::Weak => ReasonerQuality::WEAK,
            Self::Oracle => ReasonerQuality::ORACLE,
        }
    }
}

/// A goal modality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Kind {
    /// A category.
    Object,
    /// One instance, in words.
    Description,
    /// One instance, in a picture.
    Image,
}

impl Kind {
    /// The simulator's goal kind.
    pub const fn goal_kind(self) -> GoalKind {
        match self {
            Self::Object => GoalKind::Object,
            Self::Description => GoalKind::Description,
            Self::Image => GoalKind::Image,
        }
    }
}

/// `ssmg eval`.
#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    /// Write the episode set (to --out, or stdout) instead of running it.
    #[arg(long)]
    pub generate: bool,
    /// Floorplans: generated:house, generated:office, generated:building, files or folders.
    #[arg(long, num_args = 1.., default_values_t = ["generated:house".to_owned()])]
    pub floorplans: Vec<String>,
    /// Episodes to generate (1 to 100000).
    #[arg(long, default_value_t = 10, value_parser = counts(MAX_EPISODES))]
    pub episodes: usize,
    /// Run a frozen episode set (JSON) instead of generating one.
    #[arg(long)]
    pub episodes_file: Option<PathBuf>,
    /// The method.
    /// (default ssmg-lhp, or the file's `navigator.variant` and `floor_order`).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// A configuration file (YAML; `ssmg config` prints every key): its `navigator` and
    /// `questions` sections. Flags given override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The camera's depth sensor: `ideal` (exact depth), `structured-light` (a Kinect
    /// v1's holes, quantisation and outliers, colour not registered) or `stereo` (a
    /// RealSense D435's); docs/research/README.md reports the five methods with one.
    #[arg(long, default_value = "ideal")]
    pub sensor: ssmg_sim::sim::DepthSensor,
    /// Seed of the episodes and models.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Success radius around a viewpoint, metres.
    #[arg(long, default_value_t = 0.5)]
    pub radius: f64,
    /// Steps per subtask (default 500; a set that fixes its own budget uses that one,
    /// and `--generate` writes this one into the set).
    #[arg(long)]
    pub budget: Option<u32>,
    #[command(flatten)]
    pub vlm: VlmArgs,
    /// The simulated reasoner's quality.
    #[arg(long, value_enum, default_value_t = Quality::Strong)]
    pub quality: Quality,
    /// Episodes in parallel (0: one per core). Results do not depend on it.
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// A folder for per-episode records, metrics and a Markdown table (with --generate: the set's file).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write every navigator event (stages, fallbacks, beliefs, verifications) to
    /// events.jsonl in --out, one line per subtask.
    #[arg(long)]
    pub events: bool,
    /// Subtasks per episode, MIN..MAX.
    #[arg(long, default_value = "5..10", value_parser = parse_subtask_range)]
    pub subtasks: SubtaskRange,
    /// Goal kinds, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "object,description,image"
    )]
    pub kinds: Vec<Kind>,
    /// Camera resolution, WIDTHxHEIGHT.
    #[arg(long, default_value = "160x120", value_parser = parse_resolution)]
    pub camera: Resolution,
    /// The robot's outline, a convex polygon in Nav2's format, `[[x, y], ...]` metres
    /// in the base frame (`[[0.25,0.2],[-0.25,0.2],[-0.25,-0.2],[0.25,-0.2]]`: a 0.5 x
    /// 0.4 m rectangle): the navigator plans for it and the simulated base collides
    /// with it. Default: the file's `navigator.memory.occupancy.footprint`, else a disc
    /// of `agent_radius_m`.
    #[arg(long, value_parser = parse_footprint)]
    pub footprint: Option<Footprint>,
}

/// A footprint flag's vertices (checked again as a polygon when the run starts).
pub type Footprint = Vec<[f64; 2]>;

fn parse_footprint(s: &str) -> Result<Footprint, String> {
    let v: Footprint =
        serde_json::from_str(s).map_err(|e| format!("expected [[x, y], ...] in metres: {e}"))?;
    ssmg_map::Footprint::polygon(&v).map_err(|e| e.to_string())?;
    Ok(v)
}

/// What `ssmg bench` times.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BenchTarget {
    /// One RGB-D frame into the occupancy, value and object maps.
    Map,
}

/// `ssmg bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// What to time: `map` (one RGB-D frame into the occupancy, value and object maps).
    #[arg(value_enum)]
    pub what: BenchTarget,
    /// Frames (1 to 100000).
    #[arg(long, default_value_t = 100, value_parser = counts(100_000))]
    pub frames: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `ssmg vlm-check`.
#[derive(Debug, Clone, Args)]
pub struct VlmCheckArgs {
    /// OpenAI-compatible base URL, up to and including /v1.
    #[arg(long)]
    pub base_url: String,
    /// Model name as the server knows it.
    #[arg(long)]
    pub model: String,
    /// Name of the environment variable that holds the API key (not the key).
    #[arg(long)]
    pub api_key_env: Option<String>,
    /// Request timeout, seconds (1 to 600).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=600))]
    pub timeout_s: u64,
}

/// `ssmg plan`.
#[derive(Debug, Clone, Args)]
pub struct PlanArgs {
    /// The problem, as JSON.
    #[arg(long)]
    pub input: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `ssmg replay`.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// The bag: a rosbag2 folder or one .mcap file.
    pub bag: PathBuf,
    /// Topics, frames and tolerances (YAML; see below).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where the outputs go (a folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The colour image topic.
    #[arg(long)]
    pub color: Option<String>,
    /// The depth image topic (registered to colour).
    #[arg(long)]
    pub depth: Option<String>,
    /// The colour camera's info topic.
    #[arg(long)]
    pub camera_info: Option<String>,
    /// The frame the map is built in.
    #[arg(long)]
    pub fixed_frame: Option<String>,
    /// The robot's base frame.
    #[arg(long)]
    pub base_frame: Option<String>,
    /// The depth sensor's farthest trusted reading, metres (`depth.max_m`).
    #[arg(long)]
    pub max_depth_m: Option<f32>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `ssmg ros2`.
#[derive(Debug, Clone, Args)]
pub struct Ros2Args {
    /// A configuration file (YAML; `ssmg config` prints every key): topics, frames, QoS,
    /// the driver, perception, memory and the navigator's section.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The colour image topic.
    #[arg(long)]
    pub color: Option<String>,
    /// The depth image topic (registered to colour).
    #[arg(long)]
    pub depth: Option<String>,
    /// The colour camera's info topic.
    #[arg(long)]
    pub camera_info: Option<String>,
    /// The frame the map is built in.
    #[arg(long)]
    pub fixed_frame: Option<String>,
    /// The robot's base frame.
    #[arg(long)]
    pub base_frame: Option<String>,
    /// The DDS domain (ROS_DOMAIN_ID), 0 to 232.
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=232))]
    pub domain_id: Option<u16>,
    /// The robot's detector: a vision_msgs/Detection2DArray topic, stamped as the colour
    /// images it ran on (`perception.detector.topic`; the rest of that section from the
    /// config file or its defaults).
    #[arg(long)]
    pub detections: Option<String>,
    /// The value map's relevance: `none` or `vlm` (the model server's, on keyframes;
    /// `perception.scorer`).
    #[arg(long, value_parser = ["none", "vlm"])]
    pub scorer: Option<String>,
    /// Captions of detected objects: `none` or `vlm` (`perception.captioner`).
    #[arg(long, value_parser = ["none", "vlm"])]
    pub captioner: Option<String>,
    /// The memory file: loaded at start if it is there (a replay's ssmg-replay.memory
    /// too; its frame must be the fixed frame), saved every `memory.save_period_s` and
    /// at the end (`memory.file`).
    #[arg(long)]
    pub memory: Option<PathBuf>,
    /// Stop after this many seconds (1 to 604800).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=604_800))]
    pub max_seconds: Option<u64>,
    /// Steps per goal before it is given up (1 to 100000; default 500, or the file's
    /// `navigator.step_budget`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub budget: Option<u32>,
    /// An OpenAI-compatible chat server that answers the navigator's questions, up to and
    /// including /v1 (with --model). Without it the navigator has no reasoner.
    #[arg(long, requires = "model")]
    pub base_url: Option<String>,
    /// Model name (with --base-url).
    #[arg(long, requires = "base_url")]
    pub model: Option<String>,
    /// Environment variable holding the API key (with --base-url).
    #[arg(long, requires = "base_url")]
    pub api_key_env: Option<String>,
    /// Seconds to wait for one answer of the model server (1 to 600).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=600))]
    pub vlm_timeout_s: u64,
    #[command(flatten)]
    pub ask: AskArgs,
    /// Print one JSON object at the end instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `ssmg skeleton`.
#[derive(Debug, Clone, Args)]
pub struct SkeletonArgs {
    /// The map's YAML file (ROS `map_server` format).
    #[arg(long)]
    pub map: PathBuf,
    /// Write a PNG of the map, skeleton, junctions (red) and endpoints (green).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Timed full extractions after one warm-up; the median is reported (1 to 10000).
    #[arg(long, default_value_t = 5, value_parser = counts(10_000))]
    pub reps: usize,
    /// Spurs shorter than this are pruned, metres.
    #[arg(long, default_value_t = SkeletonConfig::default().min_spur_length_m)]
    pub min_spur_m: f64,
    /// Erode the free space by this many pixels before thinning.
    #[arg(long, default_value_t = 0)]
    pub erode_px: usize,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_method_names_a_navigator_variant_and_every_variant_has_a_method() {
        let methods: Vec<&str> = Method::value_variants().iter().map(|m| m.name()).collect();
        for m in Method::value_variants() {
            if *m == Method::SsmgLhpFloorByFloor {
                // The full method's navigator; only its floor order differs.
                assert_eq!(m.variant(), Variant::FULL);
                assert_eq!(m.floor_order(), FloorOrder::ByIndex);
            } else {
                assert_eq!(Variant::by_name(m.name()), Some(m.variant()), "{m:?}");
                assert_eq!(m.floor_order(), FloorOrder::FloorGraph);
            }
            let clap_name = m.to_possible_value().map(|v| v.get_name().to_owned());
            assert_eq!(clap_name.as_deref(), Some(m.name()));
        }
        for (name, _) in Variant::NAMED {
            assert!(methods.contains(&name), "{name} has no --method");
        }
        for m in Method::value_variants() {
            assert_eq!(Method::of(m.variant(), m.floor_order()), Some(*m));
        }
    }

    #[test]
    fn resolutions_and_ranges_parse_and_bad_ones_say_why() {
        assert_eq!(
            parse_resolution("320x240"),
            Ok(Resolution {
                width: 320,
                height: 240
            })
        );
        for bad in ["wide", "5x5", "320x", "x240", "99999x240"] {
            assert!(parse_resolution(bad).is_err(), "{bad}");
        }
        assert_eq!(
            parse_subtask_range("5..10"),
            Ok(SubtaskRange { min: 5, max: 10 })
        );
        assert_eq!(
            parse_subtask_range("3"),
            Ok(SubtaskRange { min: 3, max: 3 })
        );
        for bad in ["0..3", "4..2", "1..51", "a..b", ""] {
            assert!(parse_subtask_range(bad).is_err(), "{bad}");
        }
    }
}
