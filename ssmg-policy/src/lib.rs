//! The SSMG-Nav navigator: the state machine that turns maps, memory, plans and
//! beliefs into actions, and the seams to a robot. It owns the method's decisions;
//! the maps, memory, planning and reasoning it decides with are the crates below it.
//!
//! - [`Driver`] is the robot (observe an RGB-D frame with poses; act on a
//!   [`Command`]); [`Controller`] turns a lookahead point into a command:
//!   [`DiscreteController`] for forward / turn / stop, [`PurePursuit`] for velocities.
//! - [`SafetyFilter`] keeps velocity commands off known obstacles (a control-barrier
//!   QP solved by clarabel, checked by rolling the command out).
//! - [`Navigator`] runs the four stages (retrieval, exploring, revisiting, waypoint
//!   navigation), one [`Navigator::step`] per observation, with a step budget per
//!   subtask, recovery from unreachable targets, stuck controllers and reasoner errors,
//!   and [`NavEvent`]s for every transition (their reasons typed: [`StageReason`],
//!   [`RecoveryDetail`]); its source is a module with a file per stage. [`Variant`]
//!   configures the ablation (semantic map / value map / SSMG; greedy / LHP without
//!   revisiting / LHP) on the same navigator.
//! - [`SubtaskResult`] says how a subtask ended (`found` with the object, `not_found`
//!   with why, `budget`, `cancelled`): [`Navigator::result`].
//! - [`Stepper`] runs each step on a worker thread, so that a robot's loop (sensors,
//!   status, a zero twist) goes on while a step waits for a slow model.
//! - [`vlm_models`]: the map's perception seams on a vision-language model server
//!   (relevance, captions, open-vocabulary boxes masked from depth), asked on keyframes.
//!
//! ```
//! use ssmg_policy::{Action, Command, Controller, DiscreteController, Pose2};
//! use nalgebra::Point2;
//! let mut c = DiscreteController::default();
//! let here = Pose2::new(0.0, 0.0, 0.0);
//! assert_eq!(c.command(&here, Point2::new(2.0, 0.0)), Command::Discrete(Action::Forward));
//! assert_eq!(c.command(&here, Point2::new(0.0, 2.0)), Command::Discrete(Action::TurnLeft));
//! ```
//!
//! A whole navigator with fakes is in this crate's `testing` module (feature
//! `testing`) and its integration tests.

mod config;
mod control;
mod driver;
mod error;
mod navigator;
mod result;
mod safety;
mod stepper;
#[cfg(feature = "testing")]
pub mod testing;
pub mod vlm_models;

pub use config::{
    Experimental, FloorOrder, FrontierPrior, MapVariant, NavigatorConfig, PlannerVariant, StopRule,
    Variant, from_document,
};
pub use control::{Controller, DiscreteController, PurePursuit};
pub use driver::{
    Action, Command, Driver, DriverObservation, FloorLinkInfo, LINK_REACH_M, LinkOutcome,
    LinkRefusal, Pose2, Velocity, wrap_angle,
};
pub use error::PolicyError;
pub use navigator::{
    Models, NavEvent, NavGoal, Navigator, PerceptionPart, Questions, RecoveryDetail, RecoveryKind,
    Stage, StageReason, StepOutcome, SubtaskEnd, Target,
};
pub use result::{NotFoundReason, SubtaskResult};
pub use safety::{FilterStatus, Filtered, SafetyConfig, SafetyFilter};
pub use stepper::Stepper;
