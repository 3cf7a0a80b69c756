//! The simulator: the camera, the wheeled base, the simulated models, the goals.

pub mod base;
pub mod camera;
pub(crate) mod commonsense;
pub mod episode;
pub mod goals;
pub mod handheld;
pub mod models;
pub mod noise;

pub use base::{BaseNoise, FORWARD_M, SimBase, Tap};
pub use camera::{Camera, ID_FLOOR, ID_NONE, ID_WALL, Render};
pub use episode::{
    Episode, EpisodeFloors, EpisodeNavigator, EpisodeObserver, EventLog, NoObserver, REACH_SHARE,
    SimConfig, SubtaskRecord, base_for, geodesic_to_nearest, make_building_episode, make_episode,
    make_episode_within, perception_for, reach_for_budget, run_episode, score_subtask,
};
pub use goals::{
    GoalKind, TaskGoal, VIEWPOINT_RADIUS_M, description_goal, image_goal, object_goal, viewpoints,
};
pub use handheld::{HandheldMotion, handheld_path};
pub use models::{Labels, ReasonerQuality, SimCaptioner, SimDetector, SimReasoner, SimScorer};
pub use noise::{DepthNoise, DepthSensor, FAR_OUTLIER_M};
