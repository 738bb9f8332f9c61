//! Statistical (equivalent) linearization of the SCM under filtered white-noise track input
//! (ch. 7): the nonlinear elements are replaced by Gaussian-equivalent stiffness η and
//! damping γ, the 27-state system (18 vehicle + 9 shaping filter, eq. 7.49) is solved for its
//! stationary covariance by a Lyapunov equation (eq. 7.56), and the mean response
//! (App. VII) is solved with the expected element forces. The two are iterated to a fixed
//! point (Fig. 7.1).
//!
//! For an element force F(δ) with δ ~ N(μ, σ²) the equivalent stiffness is
//! η = −E[F′(δ)] = −E[F(δ)(δ − μ)]/σ² (Gaussian integration by parts), which for the
//! seed's zero-mean case reduces to eqs. 7.39–7.40; here the static preload of the contacts
//! is kept in μ. Coulomb friction F₀ sgn(v), v ~ N(0, σ_v²), gives γ = √(2/π) F₀/σ_v (eq. 7.32).
//!
//! `equivalent` holds the equivalent coefficients of one law, `map` one evaluation of
//! the fixed-point map (the mean solve and the covariance), `sigma` the iteration on the
//! σ's, `solution` the result.

mod equivalent;
mod map;
mod sigma;
mod solution;
#[cfg(test)]
mod tests;

pub use equivalent::{equivalent, phi_cdf, phi_pdf, Equivalent};
pub use map::accurate_residual;
pub use sigma::{solve, solve_from};
pub use solution::{ElementStats, Solution};

use serde::{Deserialize, Serialize};

use crate::error::Validator;
use crate::lyapunov::LyapunovError;

/// Iteration settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct LinearizeOptions {
    /// Converged when every element's σ agrees with the σ its equivalent system implies
    /// to this fraction (plus 1e-3 of the largest σ of its kind).
    #[schemars(range(min = 1e-12, max = 0.1))]
    pub tolerance: f64,
    /// Budget of evaluations of the fixed-point map (each a mean solve and a Lyapunov solve).
    #[schemars(range(min = 1, max = 10000))]
    pub max_iterations: usize,
    /// Relaxation β of the σ update (1 = none): the first and largest one; the adaptive
    /// iteration halves it on growth or an unusable iterate and doubles it back.
    #[schemars(range(min = 0.01, max = 1.0))]
    pub relaxation: f64,
    /// Adapt β (default); `false` keeps it fixed and stops at the first unusable iterate.
    pub adaptive: bool,
    /// Anderson acceleration depth (previous iterates used); 0 = plain relaxed iteration.
    #[schemars(range(min = 0, max = 20))]
    pub anderson_depth: usize,
    /// Width of the friction regularization [in/s], as in the time-domain solver (so the
    /// Monte Carlo check compares like with like); 0 = pure Coulomb, eq. 7.32.
    #[schemars(range(min = 0.0, max = 10.0))]
    pub friction_width_in_s: f64,
}

impl Default for LinearizeOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-7,
            max_iterations: 300,
            relaxation: 1.0,
            adaptive: true,
            anderson_depth: 5,
            friction_width_in_s: 0.05,
        }
    }
}

impl LinearizeOptions {
    pub fn validate(&self, v: &mut Validator) {
        v.range("tolerance", self.tolerance, 1e-12, 0.1);
        if !(1..=10_000).contains(&self.max_iterations) {
            v.error(
                "max_iterations",
                format!("must be between 1 and 10000, got {}", self.max_iterations),
            );
        }
        v.range("relaxation", self.relaxation, 0.01, 1.0);
        if self.anderson_depth > 20 {
            v.error(
                "anderson_depth",
                format!("must be between 0 and 20, got {}", self.anderson_depth),
            );
        }
        v.range("friction_width_in_s", self.friction_width_in_s, 0.0, 10.0);
    }
}

/// Why the stochastic solution failed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum StochasticError {
    #[error("the equivalent linear system is unstable (max Re λ = {0:e}); no stationary response")]
    Unstable(f64),
    #[error("Lyapunov solve failed: {0}")]
    Lyapunov(String),
    #[error("track PSD: {0}")]
    Track(String),
    #[error("{0}")]
    Mean(String),
    /// A matrix of the wrong shape reached the Lyapunov solver: a defect of ours, not a
    /// property of the design.
    #[error("internal error: {0}")]
    Internal(String),
}

impl StochasticError {
    /// The study error, with `context` in front: `Internal` stays internal (it ends a
    /// study), the rest are numerical failures of the design (an optimizer scores them +∞).
    pub fn into_study(self, context: &str) -> crate::StudyError {
        let sep = if context.is_empty() { "" } else { ": " };
        match self {
            StochasticError::Internal(m) => {
                crate::StudyError::Internal(format!("{context}{sep}{m}"))
            }
            e => crate::StudyError::Numerical(format!("{context}{sep}{e}")),
        }
    }
}

impl From<LyapunovError> for StochasticError {
    fn from(e: LyapunovError) -> Self {
        match e {
            LyapunovError::Unstable { max_real_part } => StochasticError::Unstable(max_real_part),
            e @ (LyapunovError::NotSquare { .. } | LyapunovError::DimensionMismatch { .. }) => {
                StochasticError::Internal(format!("{e:?}"))
            }
            other => StochasticError::Lyapunov(format!("{other:?}")),
        }
    }
}
