/// Everything that can go wrong in `ssmg-plan`.
///
/// A solver that runs out of budget is not an error: it returns its best order with a
/// [`crate::SolveStatus`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The distance matrix is malformed: not square, asymmetric, negative, not finite.
    #[error("invalid distance matrix: {0}")]
    InvalidDistances(String),
    /// The probabilities (or beliefs) are malformed.
    #[error("invalid probabilities: {0}")]
    InvalidProbabilities(String),
    /// Another argument is out of range.
    #[error("invalid {what}: {reason}")]
    InvalidParameter {
        /// The parameter.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// The exact solver was asked for more candidates than it can handle.
    #[error("the exact solver takes at most {max} candidates, got {got}")]
    TooLargeForExact {
        /// Candidates given.
        got: usize,
        /// The limit.
        max: usize,
    },
    /// A* start cell is outside the grid or not navigable.
    #[error("start cell is blocked or outside the grid")]
    StartBlocked,
    /// A* goal cell is outside the grid or not navigable.
    #[error("goal cell is blocked or outside the grid")]
    GoalBlocked,
    /// No path joins start and goal.
    #[error("no path from start to goal")]
    NoPath,
}

impl PlanError {
    pub(crate) fn invalid(what: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidParameter {
            what,
            reason: reason.into(),
        }
    }
}
