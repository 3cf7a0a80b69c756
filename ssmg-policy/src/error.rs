use ssmg_graph::GraphError;
use ssmg_map::MapError;
use ssmg_plan::PlanError;

/// Everything that can go wrong in `ssmg-policy`.
///
/// Failures the navigator recovers from (an unreachable target, a stuck controller, a
/// reasoner error) are not errors: they are [`crate::NavEvent::Recovery`] events.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// A parameter is out of range.
    #[error("invalid policy config: {0}")]
    InvalidConfig(String),
    /// `step` was called before any goal was given.
    #[error("no goal: call next_goal first")]
    NoGoal,
    /// The driver failed (sensor, actuator, connection).
    #[error("driver: {0}")]
    Driver(String),
    /// A map layer rejected an observation (sizes that disagree, a pose with NaN).
    #[error(transparent)]
    Map(#[from] MapError),
    /// The memory rejected a parameter.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// The planner rejected a problem it should not have been given.
    #[error(transparent)]
    Plan(#[from] PlanError),
}
