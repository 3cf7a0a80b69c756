//! A planning request as data (what `ssmg plan --input` reads): the distances, the
//! probabilities or beliefs, and the solver's name.

use serde::{Deserialize, Serialize};

use crate::{PlanError, Problem, VisitOrderSolver, solver_by_name};

/// `{"start": 0, "dist": [[...], ...], "prob": [...]}` or `"belief": [...]` with
/// `"tau"`; optionally `"solver"` (`auto`, `two-opt`, `lhp`, `exact`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// The start node.
    pub start: usize,
    /// Symmetric distances, metres.
    pub dist: Vec<Vec<f64>>,
    /// One probability per node (the start's ignored, the rest renormalised).
    #[serde(default)]
    pub prob: Option<Vec<f64>>,
    /// One belief per node, turned into probabilities by a softmax with `tau`.
    #[serde(default)]
    pub belief: Option<Vec<f64>>,
    /// The softmax temperature, with `belief`.
    #[serde(default)]
    pub tau: Option<f64>,
    /// The solver (default `auto`).
    #[serde(default)]
    pub solver: Option<String>,
}

impl PlanRequest {
    /// The problem and its solver. The flag says the probabilities were all zero and
    /// the documented uniform fallback was taken.
    pub fn problem(
        &self,
    ) -> Result<(Problem, Box<dyn VisitOrderSolver + Send + Sync>, bool), PlanError> {
        let (problem, uniform) = match (&self.prob, &self.belief) {
            (Some(p), None) => (
                Problem::with_renormalised(self.start, &self.dist, p)?,
                Problem::is_uniform_fallback(self.start, p),
            ),
            (None, Some(b)) => {
                let tau = self
                    .tau
                    .ok_or_else(|| PlanError::invalid("tau", "\"belief\" needs \"tau\""))?;
                (
                    Problem::from_beliefs(self.start, &self.dist, b, tau)?,
                    false,
                )
            }
            _ => {
                return Err(PlanError::invalid(
                    "request",
                    "give exactly one of \"prob\" and \"belief\"",
                ));
            }
        };
        let name = self.solver.as_deref().unwrap_or("auto");
        let solver = solver_by_name(name).ok_or_else(|| {
            PlanError::invalid(
                "solver",
                format!("unknown solver {name:?} (auto, two-opt, lhp, exact)"),
            )
        })?;
        Ok((problem, solver, uniform))
    }
}
