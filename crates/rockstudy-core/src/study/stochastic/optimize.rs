//! `stochastic_optimize`: minimax of the rocking PSD peak over design variables (§8.3).

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::linearize::{LinearizeOptions, Solution};
use crate::lyapunov::PsdConvention;
use crate::minimax::{self, OptMethod, OptOptions};
use crate::params::VehicleParams;
use crate::spec::ModelKind;
use crate::study::optimize::{
    design_map, history_rows, validate_design, validate_search, Best, EvaluationRow,
};
use crate::study::{Counter, RunContext};
use crate::track::TrackSpec;

use super::peak::rocking_peak;
use super::run::{point, psd_of, solve_at, Psd, StochasticPoint};
use super::spec::{
    default_convention, default_peak_range, scm, validate_common, validate_peak_range,
    FrequencyGrid, TrackPsdSpec,
};

/// `kind: "stochastic_optimize"` — minimax of max_ω S_θc(ω) (eq. 8.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StochasticOptimizeSpec {
    #[serde(default = "scm")]
    pub model: ModelKind,
    #[serde(default = "default_speed")]
    #[schemars(range(min = 0.5, max = 150.0))]
    pub speed_mph: f64,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track_psd: TrackPsdSpec,
    #[serde(default)]
    pub frequency: FrequencyGrid,
    #[serde(default = "default_convention")]
    pub convention: PsdConvention,
    /// Frequency range [rad/s] of the objective E = max S_θc (eq. 8.1), independent of the
    /// output grid `frequency`.
    #[serde(default = "default_peak_range")]
    pub peak_range_rad_s: [f64; 2],
    #[serde(default)]
    pub linearization: LinearizeOptions,
    /// Design variables [lo, hi]; default Z = [K, K_h, C_t, C_c] (§8.3).
    #[serde(default = "default_design")]
    pub design: BTreeMap<String, [f64; 2]>,
    #[serde(default = "default_method")]
    pub method: OptMethod,
    #[serde(default = "one")]
    #[schemars(range(min = 1, max = 100))]
    pub starts: usize,
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "default_evals")]
    #[schemars(range(min = 1, max = 100000))]
    pub max_evaluations: usize,
    #[serde(default = "default_step")]
    #[schemars(range(min = 1e-4, max = 1.0))]
    pub initial_step: f64,
    #[serde(default = "default_tol")]
    #[schemars(range(min = 1e-6, max = 1.0))]
    pub tolerance: f64,
}

/// 17 mph: the seed's stochastic study speed (Fig. 7.3).
pub(crate) fn default_speed() -> f64 {
    17.0
}
fn default_method() -> OptMethod {
    OptMethod::RotatingCoordinates
}
fn one() -> usize {
    1
}
fn default_evals() -> usize {
    200
}
fn default_step() -> f64 {
    0.1
}
fn default_tol() -> f64 {
    1e-3
}
fn default_design() -> BTreeMap<String, [f64; 2]> {
    [
        ("k", [20000.0, 60000.0]),
        ("k_h", [15000.0, 45000.0]),
        ("c_t", [0.0, 800.0]),
        ("c_c", [0.0, 800.0]),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

impl StochasticOptimizeSpec {
    pub fn validate(&self, v: &mut Validator) {
        validate_common(
            v,
            self.model,
            &self.vehicle,
            &self.track_psd,
            &self.frequency,
            &self.linearization,
        );
        validate_peak_range(v, self.peak_range_rad_s);
        v.range("speed_mph", self.speed_mph, 0.5, 150.0);
        if self.design.is_empty() || self.design.len() > 20 {
            v.error(
                "design",
                "give between 1 and 20 design variables with bounds",
            );
        }
        let vars: Vec<(String, [f64; 2])> =
            self.design.iter().map(|(k, b)| (k.clone(), *b)).collect();
        validate_design(v, "design", &vars, &self.vehicle, &TrackSpec::default());
        // §8.3: Z holds suspension elements only, and the stochastic input is `track_psd`,
        // not the deterministic track those names belong to (issue 14, defect 1).
        v.nested("design", |v| {
            for name in self.design.keys() {
                if matches!(name.as_str(), "cross_level_in" | "alignment_in") {
                    v.error(
                        name,
                        "a parameter of the deterministic track, which stochastic studies do \
                         not use (their input is track_psd); design variables must be vehicle \
                         parameters",
                    );
                }
            }
        });
        validate_search(
            v,
            self.starts,
            self.max_evaluations,
            100_000,
            self.initial_step,
            self.tolerance,
        );
    }

    pub fn total_simulations(&self) -> u64 {
        self.starts as u64 * self.max_evaluations as u64 + 2
    }
}

/// Result of `kind: "stochastic_optimize"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct StochasticOptimizeResult {
    pub method: OptMethod,
    pub speed_mph: f64,
    pub best: crate::study::optimize::Best,
    #[serde(deserialize_with = "crate::study::nonfinite::inf")]
    pub baseline_objective: f64,
    #[serde(deserialize_with = "crate::study::nonfinite::nan")]
    pub reduction_pct: f64,
    pub evaluations: usize,
    pub history: Vec<EvaluationRow>,
    pub before: Psd,
    pub after: Psd,
    pub before_point: StochasticPoint,
    pub after_point: StochasticPoint,
}

/// The objective of one design of the stochastic optimization. A design whose equivalent
/// system has no stationary response, or whose linearization fails numerically or does
/// not converge, scores +∞ (extreme barrier); any other error (cancellation, an internal
/// one) ends the study.
pub(super) fn score(
    solved: Result<Solution, StudyError>,
    objective: impl Fn(&Solution) -> Result<f64, StudyError>,
) -> Result<f64, StudyError> {
    match solved {
        Ok(sol) if sol.converged => objective(&sol),
        Ok(_) | Err(StudyError::Numerical(_)) => Ok(f64::INFINITY),
        Err(e) => Err(e),
    }
}

/// Run a `stochastic_optimize` study.
pub fn optimize(
    spec: &StochasticOptimizeSpec,
    ctx: &RunContext,
) -> Result<StochasticOptimizeResult, StudyError> {
    let vars: Vec<(String, [f64; 2])> = spec.design.iter().map(|(k, v)| (k.clone(), *v)).collect();
    let counter = Counter::new(ctx, spec.total_simulations());
    let with = |x: &[f64]| {
        let mut veh = spec.vehicle.clone();
        for ((name, _), v) in vars.iter().zip(x) {
            if let Some(slot) = veh.get_mut(name) {
                *slot = *v;
            }
        }
        veh
    };
    let solve =
        |veh: &VehicleParams| solve_at(veh, &spec.track_psd, spec.speed_mph, &spec.linearization);
    // E of eq. 8.1 in the result's convention: the exact peak over the frequency range,
    // which does not depend on the output grid's points.
    let objective = |sol: &Solution| -> Result<f64, StudyError> {
        let [lo, hi] = spec.peak_range_rad_s;
        let (_, s) = rocking_peak(sol, lo, hi, &[])?;
        Ok(s * spec.convention.scale_from_seed())
    };
    let sol0 = solve(&spec.vehicle)?;
    let psd0 = psd_of(&sol0, &spec.frequency, spec.convention)?;
    counter.tick(1);
    let baseline_objective = objective(&sol0)?;
    let x0: Vec<f64> = vars
        .iter()
        .map(|(n, [lo, hi])| spec.vehicle.get(n).unwrap_or(f64::NAN).clamp(*lo, *hi))
        .collect();
    let bounds: Vec<(f64, f64)> = vars.iter().map(|(_, [lo, hi])| (*lo, *hi)).collect();
    let opts = OptOptions {
        max_evaluations: spec.max_evaluations,
        initial_step: spec.initial_step,
        tolerance: spec.tolerance,
    };
    let result = minimax::minimize(
        spec.method,
        &bounds,
        &x0,
        spec.starts,
        spec.seed,
        &opts,
        |pts: &[Vec<f64>]| {
            pts.par_iter()
                .map(|x| {
                    ctx.check()?;
                    let v = score(solve(&with(x)), objective)?;
                    counter.tick(1);
                    Ok(v)
                })
                .collect::<Result<Vec<f64>, StudyError>>()
        },
    )?;
    let sol1 = solve(&with(&result.best_x))?;
    let psd1 = psd_of(&sol1, &spec.frequency, spec.convention)?;
    counter.tick(1);
    let history = history_rows(&result.history, &vars);
    counter.finish();
    Ok(StochasticOptimizeResult {
        method: spec.method,
        speed_mph: spec.speed_mph,
        best: Best {
            params: design_map(&vars, &result.best_x),
            objective: result.best_objective,
        },
        baseline_objective,
        reduction_pct: 100.0 * (baseline_objective - result.best_objective)
            / baseline_objective.max(1e-300),
        evaluations: result.evaluations,
        history,
        before_point: point(spec.speed_mph, &sol0, &psd0, spec.peak_range_rad_s)?,
        after_point: point(spec.speed_mph, &sol1, &psd1, spec.peak_range_rad_s)?,
        before: psd0,
        after: psd1,
    })
}
