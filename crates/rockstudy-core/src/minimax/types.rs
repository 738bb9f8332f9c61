//! The public types of a minimization: method, options, the evaluation record and the
//! results.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Which minimizer [`minimize`](super::minimize) runs.
///
/// For a minimax objective, prefer [`OptMethod::RotatingCoordinates`] (the default): it
/// follows kinks in any orientation with the fewest evaluations. Pattern search is the
/// cheapest on smooth objectives and the only one that batches every move, but like any
/// coordinate search it can stop short on a kink that no coordinate axis follows.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum OptMethod {
    /// Hooke–Jeeves pattern search: exploratory coordinate moves, pattern moves along the
    /// last improvement, step halving on failure. Each coordinate's `+step` and `−step`
    /// trials are evaluated together as one batch of two (the better one is kept), which
    /// keeps the classic sequential sweep over the coordinates.
    PatternSearch,
    /// Rosenbrock's rotating-coordinates method: steps along an orthonormal direction set,
    /// ×3 on success and ×(−0.5) on failure; the set is rotated (Gram–Schmidt) towards the
    /// stage's total progress once every direction has had a success and a failure.
    /// Restarted with axis directions after convergence while that still improves.
    /// Inherently sequential: batches of one.
    #[default]
    RotatingCoordinates,
    /// Nelder–Mead simplex with the standard coefficients (reflection 1, expansion 2,
    /// contraction 0.5, shrink 0.5), bounded by projection; restarted with a fresh simplex
    /// after convergence while that still improves. The initial simplex and every shrink
    /// are evaluated as one batch; reflections and contractions one point at a time.
    NelderMead,
}

/// Options of one minimization; they apply to every start.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct OptOptions {
    /// Evaluation budget of each start (distinct points sent to the objective).
    pub max_evaluations: usize,
    /// Initial step as a fraction of each variable's range `hi − lo`, in `(0, 1]`.
    pub initial_step: f64,
    /// Convergence threshold: a start stops when its step (pattern search, rotating
    /// coordinates) or simplex size (Nelder–Mead), as a fraction of the range, falls
    /// below this.
    pub tolerance: f64,
}

impl Default for OptOptions {
    fn default() -> Self {
        Self {
            max_evaluations: 200,
            initial_step: 0.1,
            tolerance: 1e-3,
        }
    }
}

/// One evaluation record.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, schemars::JsonSchema)]
pub struct Evaluation {
    /// Index of the start this evaluation belongs to.
    pub start: usize,
    /// Index of the evaluation within its start (0-based).
    pub evaluation: usize,
    /// Index, within its start, of the objective call (batch) that evaluated this point.
    pub batch: usize,
    /// The point, in the caller's (unnormalized) coordinates.
    pub x: Vec<f64>,
    /// The objective value; non-finite values are recorded as `+∞` (JSON `null`).
    pub objective: f64,
    /// Best objective of this start so far, this evaluation included (non-increasing).
    pub best_so_far: f64,
}

/// Why a start (or the whole minimization) stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The step or simplex size fell below the tolerance.
    Converged,
    /// The evaluation budget of the start was used up.
    MaxEvaluations,
    /// The objective returned an error (see [`minimize_with_partial`](super::minimize_with_partial)).
    Cancelled,
}

/// The outcome of one start.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, schemars::JsonSchema)]
pub struct StartResult {
    /// Index of the start (0 is the caller's `x0`).
    pub start: usize,
    /// The start point, clamped into the bounds.
    pub initial_x: Vec<f64>,
    /// Best point evaluated by this start (the start point if nothing was evaluated).
    pub best_x: Vec<f64>,
    /// Objective at `best_x` (`+∞` if nothing was evaluated).
    pub best_objective: f64,
    /// Number of evaluations this start used.
    pub evaluations: usize,
    /// Why this start stopped.
    pub stopped: StopReason,
}

/// The outcome of [`minimize`](super::minimize).
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, schemars::JsonSchema)]
pub struct OptResult {
    /// Best point over all starts (earliest start wins ties).
    pub best_x: Vec<f64>,
    /// Objective at `best_x`.
    pub best_objective: f64,
    /// Total evaluations over all starts.
    pub evaluations: usize,
    /// One result per start, in order.
    pub starts: Vec<StartResult>,
    /// Every evaluation, in the order it was made.
    pub history: Vec<Evaluation>,
    /// Why the start that produced `best_x` stopped, or [`StopReason::Cancelled`] for the
    /// partial result of an aborted run.
    pub stopped: StopReason,
}

/// An aborted minimization: the objective's error and everything evaluated before it.
#[derive(Debug, Clone, PartialEq)]
pub struct Aborted<E> {
    /// The error the objective returned.
    pub error: E,
    /// The result so far; its `stopped` is [`StopReason::Cancelled`]. The failed batch is
    /// not part of it (its values were never returned).
    pub partial: OptResult,
}

impl<E: fmt::Display> fmt::Display for Aborted<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "minimization aborted after {} evaluations: {}",
            self.partial.evaluations, self.error
        )
    }
}

impl<E: std::error::Error + 'static> std::error::Error for Aborted<E> {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&self.error)
    }
}

/// One invalid input of a minimization, found by [`check_problem`](super::check_problem).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct InputProblem {
    /// The offending input, e.g. `bounds[2]`, `x0`, `starts` or `options.tolerance`.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

impl fmt::Display for InputProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

impl std::error::Error for InputProblem {}
