//! The converged equivalent linear system and its stationary response, and its assembly
//! from the last accepted iterate.

use nalgebra::DMatrix;
use serde::Serialize;

use crate::lyapunov::ResponsePsd;

use super::equivalent::{is_rate, law_name};
use super::map::{accurate_residual, Eval, Setup};
use super::sigma::Progress;
use super::StochasticError;

/// Statistics of one element at the solution.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ElementStats {
    pub name: String,
    pub law: String,
    /// Mean deflection μ [in] (displacement laws).
    pub mean: f64,
    /// Standard deviation of the deflection [in] or of its rate [in/s] (rate laws).
    pub sigma: f64,
    /// Equivalent η [lbf/in] or γ [lbf·s/in].
    pub coefficient: f64,
    /// Probability the element acts.
    pub p_active: f64,
}

/// The converged equivalent linear system and its stationary response.
#[derive(Debug, Clone)]
pub struct Solution {
    /// A0 (27×27) and B0 (27×3) of eq. 7.49, white-noise intensity D (3×3, eq. 3.14).
    pub a0: DMatrix<f64>,
    pub b0: DMatrix<f64>,
    pub d: DMatrix<f64>,
    /// Stationary covariance P (27×27): [x̃, x̃̇, ψ].
    pub p: DMatrix<f64>,
    /// Mean coordinates (App. VII) and the deterministic static equilibrium.
    pub mean_x: [f64; 9],
    pub static_x: [f64; 9],
    pub elements: Vec<ElementStats>,
    /// Evaluations of the fixed-point map (accepted and rejected iterates).
    pub iterations: usize,
    /// Iterates rejected (unstable, no mean, or no progress) and retried with a smaller β.
    pub rejected: usize,
    /// Starts abandoned before the one that converged (see [`solve`](super::solve)).
    pub restarts: usize,
    pub converged: bool,
    /// Why the iteration stopped unconverged.
    pub reason: Option<String>,
    /// The relaxation β in use at the end.
    pub relaxation: f64,
    /// Fixed-point σ residual of the solution (max over the elements, relative).
    pub last_change: f64,
    /// ‖A0 P + P A0ᵀ + B0 D B0ᵀ‖ / ‖B0 D B0ᵀ‖ at the solution.
    pub lyapunov_residual: f64,
    /// The same residual in balanced coordinates (states scaled by √P_ii), free of the
    /// cancellation that the stiff A0 (entries up to ~1e6 s⁻²) causes in the raw form.
    pub balanced_residual: f64,
}

/// Refine the covariance of the last accepted iterate and assemble the solution.
pub(super) fn finish(
    setup: &Setup,
    cur: Eval,
    static_x: [f64; 9],
    progress: Progress,
) -> Result<Solution, StochasticError> {
    let Eval {
        mean, eqs, a0, p, ..
    } = cur;
    let q = &setup.q;
    // Iterative refinement: solve for the correction of the residual (each solve is cheap
    // next to the iteration) until ‖A P + P Aᵀ + Q‖/‖Q‖ < 1e-12 or it stops improving.
    // The residual is evaluated with error-free products and compensated sums: in plain
    // floating point, ‖A0‖‖P‖ ≫ ‖Q‖ buries it under cancellation.
    let mut p = p;
    let mut r = accurate_residual(&a0, &p, q);
    let q_norm = q.norm();
    let mut lyapunov_residual = r.norm() / q_norm;
    for _ in 0..3 {
        if lyapunov_residual < 1e-13 {
            break;
        }
        let r_sym = (&r + r.transpose()) * 0.5;
        let Ok(dp) = crate::lyapunov::bartels_stewart(&a0, &r_sym) else {
            break;
        };
        let candidate = &p + dp;
        let rc = accurate_residual(&a0, &candidate, q);
        let res = rc.norm() / q_norm;
        if res >= lyapunov_residual {
            break;
        }
        p = candidate;
        r = rc;
        lyapunov_residual = res;
    }
    let balanced_residual = {
        let sc: Vec<f64> = (0..27).map(|i| p[(i, i)].max(1e-300).sqrt()).collect();
        let ab = DMatrix::from_fn(27, 27, |i, j| a0[(i, j)] * sc[j] / sc[i]);
        let pb = DMatrix::from_fn(27, 27, |i, j| p[(i, j)] / (sc[i] * sc[j]));
        let qb = DMatrix::from_fn(27, 27, |i, j| q[(i, j)] / (sc[i] * sc[j]));
        crate::lyapunov::relative_residual(&ab, &pb, &qb)
    };
    let stats = setup
        .elements
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let r = if is_rate(e.law) {
                &setup.rows[k].1
            } else {
                &setup.rows[k].0
            };
            ElementStats {
                name: e.name.to_string(),
                law: law_name(e.law).to_string(),
                mean: if is_rate(e.law) {
                    0.0
                } else {
                    setup.mu(k, &mean)
                },
                sigma: (r.transpose() * &p * r)[(0, 0)].max(0.0).sqrt(),
                coefficient: eqs[k].coefficient,
                p_active: eqs[k].p_active,
            }
        })
        .collect();
    Ok(Solution {
        a0,
        b0: setup.b0.clone(),
        d: setup.filter.noise_intensity.clone(),
        p,
        mean_x: mean,
        static_x,
        elements: stats,
        iterations: progress.evaluations,
        rejected: progress.rejected,
        restarts: progress.restarts,
        converged: progress.converged,
        reason: progress.reason,
        relaxation: progress.relaxation,
        last_change: progress.residual,
        lyapunov_residual,
        balanced_residual,
    })
}

impl Solution {
    /// Variance of x_i (i < 9).
    pub fn variance(&self, i: usize) -> f64 {
        self.p[(i, i)].max(0.0)
    }

    /// Response PSDs (seed convention, two-sided per rad/s) of the coordinates `outputs`
    /// over `omegas`; column j holds output j.
    pub fn psd(&self, outputs: &[usize], omegas: &[f64]) -> Result<DMatrix<f64>, StochasticError> {
        Ok(self.response(outputs)?.auto_psd_grid(omegas)?)
    }

    /// The response PSD evaluator (seed convention) of the coordinates `outputs`.
    pub fn response(&self, outputs: &[usize]) -> Result<ResponsePsd, StochasticError> {
        let mut c = DMatrix::<f64>::zeros(outputs.len(), 27);
        for (r, &i) in outputs.iter().enumerate() {
            c[(r, i)] = 1.0;
        }
        Ok(ResponsePsd::new(&self.a0, &self.b0, &c, &self.d)?)
    }
}
