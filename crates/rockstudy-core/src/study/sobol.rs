//! `kind: "sobol"` (issue 17): first-order and total Sobol indices of a fleet measure
//! (the worst roll over the speed range, or the lowest wheel load) with respect to the
//! `uncertain` parameters, by the Saltelli design (A, B and A with column i from B) and
//! the Saltelli 2010 / Jansen estimators, with bootstrap 95 % intervals and the indices
//! at N/4 and N/2 to show their convergence; optionally a Morris screening of the same
//! inputs whose μ* ranking is set beside the total indices. Each car is a transient sweep
//! whose runs are independent tasks. docs/MODEL.md §14.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::params::VehicleParams;
use crate::spec::{default_duration, CriteriaSpec, InitialCondition, ModelKind, SolverSpec};
use crate::study::fanout::{self, Batches, Task, Variant};
use crate::study::fleet::FleetSpec;
use crate::study::sensitivity::{morris_design, morris_effects, MorrisEffect, MorrisSpec};
use crate::study::sweep::{NumericsSummary, SpeedRange, SweepPoint, SweepSpec};
use crate::study::Study;
use crate::track::TrackSpec;
use crate::uq::design::{self, Sampling};
use crate::uq::stats::{sobol_indices, sobol_with_ci};
use crate::uq::Distribution;

/// The scalar a car is judged by, over the speed range.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SobolMeasure {
    /// Largest settled roll peak to peak over the speeds [deg].
    #[default]
    MaxRollPeakToPeak,
    /// Largest settled max |θc| over the speeds [deg].
    MaxAbsRockAngle,
    /// Lowest settled wheel load over the speeds [fraction of static].
    MinWheelLoad,
}

impl SobolMeasure {
    fn of(self, sweep: &[SweepPoint]) -> f64 {
        let it = sweep.iter();
        match self {
            SobolMeasure::MaxRollPeakToPeak => it
                .map(|p| p.peak_to_peak_rock_angle_deg)
                .fold(f64::NEG_INFINITY, f64::max),
            SobolMeasure::MaxAbsRockAngle => it
                .map(|p| p.max_abs_rock_angle_deg)
                .fold(f64::NEG_INFINITY, f64::max),
            SobolMeasure::MinWheelLoad => it
                .map(|p| p.min_wheel_load_fraction)
                .fold(f64::INFINITY, f64::min),
        }
    }
}

/// `kind: "sobol"` — first-order and total Sobol indices of a fleet measure over the speed
/// range (Saltelli design, Saltelli 2010 / Jansen estimators, bootstrap intervals;
/// docs/MODEL.md §14); runs `base_samples` × (inputs + 2) cars.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SobolSpec {
    #[serde(default)]
    pub model: ModelKind,
    #[serde(default)]
    pub speeds_mph: SpeedRange,
    #[serde(default = "default_duration")]
    pub duration_s: f64,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub track: TrackSpec,
    #[serde(default)]
    pub solver: SolverSpec,
    #[serde(default)]
    pub criteria: CriteriaSpec,
    #[serde(default)]
    pub initial: Option<InitialCondition>,
    /// Independent inputs (Sobol indices assume independence: no correlations here).
    pub uncertain: BTreeMap<String, Distribution>,
    #[serde(default)]
    pub measure: SobolMeasure,
    /// N: rows of A and of B; the study runs N (d + 2) cars.
    #[serde(default = "default_base_samples")]
    pub base_samples: usize,
    #[serde(default)]
    pub sampling: Sampling,
    #[serde(default = "default_bootstrap")]
    pub bootstrap: usize,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Morris screening of the same inputs, its ranking compared with the total indices;
    /// none: not run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub morris: Option<SobolMorris>,
}

/// `morris` of a sobol study: elementary-effect trajectories over the inputs'
/// distributions (the grid levels are the centres of `levels` equiprobable strata of each
/// marginal).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SobolMorris {
    #[serde(default = "default_trajectories")]
    pub trajectories: usize,
    #[serde(default = "default_levels")]
    pub levels: usize,
    #[serde(default)]
    pub seed: u64,
}

fn default_trajectories() -> usize {
    20
}

fn default_levels() -> usize {
    4
}

/// A total index at or above this counts as influential in the Morris comparison.
pub const INFLUENTIAL_TOTAL: f64 = 0.05;

impl SobolMorris {
    /// The sensitivity study's Morris options over the unit cube of `names`.
    fn as_morris(&self, names: &[String]) -> MorrisSpec {
        MorrisSpec {
            ranges: names.iter().map(|n| (n.clone(), [0.0, 1.0])).collect(),
            trajectories: self.trajectories,
            levels: self.levels,
            seed: self.seed,
        }
    }

    fn validate(&self, v: &mut Validator) {
        if !(1..=1000).contains(&self.trajectories) {
            v.error(
                "trajectories",
                format!("must be between 1 and 1000, got {}", self.trajectories),
            );
        }
        if !(2..=20).contains(&self.levels) || self.levels % 2 != 0 {
            v.error(
                "levels",
                format!(
                    "must be an even number between 2 and 20, got {}",
                    self.levels
                ),
            );
        }
    }
}

fn default_base_samples() -> usize {
    256
}

fn default_bootstrap() -> usize {
    200
}

fn default_seed() -> u64 {
    1
}

impl SobolSpec {
    /// The same inputs as a fleet (its validation, marginals and sweeps).
    fn as_fleet(&self) -> FleetSpec {
        FleetSpec {
            model: self.model,
            speeds_mph: self.speeds_mph,
            duration_s: self.duration_s,
            vehicle: self.vehicle.clone(),
            track: self.track.clone(),
            solver: self.solver.clone(),
            criteria: self.criteria.clone(),
            initial: self.initial.clone(),
            uncertain: self.uncertain.clone(),
            correlations: vec![],
            samples: self.base_samples,
            sampling: self.sampling,
            seed: self.seed,
            rare_event: None,
        }
    }

    fn names(&self) -> Vec<String> {
        self.uncertain.keys().cloned().collect()
    }

    /// The Morris cars: each trajectory point of the unit cube, its grid level
    /// u ∈ [0, 1] taken to the quantile (u (p − 1) + ½) / p of each marginal (the centres of
    /// p equiprobable strata, so an unbounded normal stays finite).
    fn morris_cars(&self, mo: &SobolMorris) -> Vec<Vec<f64>> {
        let m = self.as_fleet().marginals();
        let p = mo.levels as f64;
        morris_design(&mo.as_morris(&self.names()))
            .points
            .iter()
            .map(|u| {
                m.iter()
                    .zip(u)
                    .map(|(m, &u)| m.value((u * (p - 1.0) + 0.5) / p))
                    .collect()
            })
            .collect()
    }

    fn d(&self) -> usize {
        self.uncertain.len()
    }

    /// The cars of the design, in blocks: A (N), B (N), then AB_i (N each), i in name
    /// order; each a vector of parameter values in name order.
    fn cars(&self) -> Vec<Vec<f64>> {
        let (n, d) = (self.base_samples, self.d());
        let m = self.as_fleet().marginals();
        let pts = design::points(self.sampling, n, 2 * d, self.seed);
        let map = |u: &[f64]| -> Vec<f64> { m.iter().zip(u).map(|(m, &u)| m.value(u)).collect() };
        let a: Vec<Vec<f64>> = pts.iter().map(|r| map(&r[..d])).collect();
        let b: Vec<Vec<f64>> = pts.iter().map(|r| map(&r[d..])).collect();
        let mut cars = a.clone();
        cars.extend(b.iter().cloned());
        for i in 0..d {
            for r in 0..n {
                let mut x = a[r].clone();
                x[i] = b[r][i];
                cars.push(x);
            }
        }
        cars
    }
}

/// One input's indices.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SobolIndex {
    pub parameter: String,
    pub first_order: f64,
    pub first_order_ci: [f64; 2],
    pub total: f64,
    pub total_ci: [f64; 2],
}

/// The indices from the first `base_samples` rows of the design.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ConvergenceStep {
    pub base_samples: usize,
    pub first_order: BTreeMap<String, f64>,
    pub total: BTreeMap<String, f64>,
}

/// The Morris screening beside the Sobol indices.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct MorrisCheck {
    pub trajectories: usize,
    pub levels: usize,
    pub seed: u64,
    /// Elementary effects of the measure (per unit of the quantile grid), by μ*.
    pub effects: Vec<MorrisEffect>,
    /// Inputs by Morris μ*, largest first.
    pub ranking_morris: Vec<String>,
    /// Inputs by Sobol total index, largest first.
    pub ranking_sobol_total: Vec<String>,
    /// The inputs with a total index ≥ 0.05, by total index.
    pub influential: Vec<String>,
    /// Whether the largest μ* and the largest total index are the same input.
    pub top_agrees: bool,
    /// Whether Morris's first `influential.len()` inputs are the influential ones.
    pub influential_agree: bool,
    /// Spearman rank correlation of μ* and the total indices over all inputs.
    pub rank_correlation: f64,
}

/// Result of `kind: "sobol"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SobolResult {
    pub measure: SobolMeasure,
    pub base_samples: usize,
    pub evaluations: usize,
    /// Mean and variance of the measure over A ∪ B.
    pub mean: f64,
    pub variance: f64,
    /// Sorted by total index, largest first.
    pub indices: Vec<SobolIndex>,
    pub convergence: Vec<ConvergenceStep>,
    pub bootstrap: usize,
    pub numerics: NumericsSummary,
    /// The Morris cross-check, when the spec asks for one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub morris: Option<MorrisCheck>,
}

pub(crate) fn drive(spec: &SobolSpec, b: &Batches) -> Result<SobolResult, StudyError> {
    let (n, d) = (spec.base_samples, spec.d());
    let speeds = spec.speeds_mph.len();
    let cars = spec.cars();
    // The Morris trajectories' cars ride in the same batch, after the Saltelli design.
    let morris_cars = spec
        .morris
        .as_ref()
        .map(|m| spec.morris_cars(m))
        .unwrap_or_default();
    let tasks: Vec<Task> = cars
        .iter()
        .chain(&morris_cars)
        .flat_map(|x| {
            fanout::sweep_tasks(&Variant::Design { x: x.clone() }, speeds).collect::<Vec<_>>()
        })
        .collect();
    let sweeps = fanout::sweeps(b.run(tasks)?, speeds)?;
    let mut numerics = NumericsSummary::of(std::iter::empty());
    for s in &sweeps {
        numerics.add(s);
    }
    let all: Vec<f64> = sweeps.iter().map(|s| spec.measure.of(s)).collect();
    if all.len() != cars.len() + morris_cars.len() {
        return Err(fanout::unexpected("point"));
    }
    let (f, f_morris) = all.split_at(cars.len());
    let (fa, fb) = (&f[..n], &f[n..2 * n]);
    let fab: Vec<Vec<f64>> = (0..d)
        .map(|i| f[(2 + i) * n..(3 + i) * n].to_vec())
        .collect();
    let est = sobol_with_ci(fa, fb, &fab, n, spec.bootstrap, spec.seed ^ 0x5eed);
    let names = spec.names();
    let mut indices: Vec<SobolIndex> = names
        .iter()
        .enumerate()
        .map(|(i, name)| SobolIndex {
            parameter: name.clone(),
            first_order: est.first[i],
            first_order_ci: est.first_ci[i],
            total: est.total[i],
            total_ci: est.total_ci[i],
        })
        .collect();
    indices.sort_by(|a, b| b.total.total_cmp(&a.total));
    let convergence = [n / 4, n / 2, n]
        .into_iter()
        .filter(|&m| m >= 2)
        .map(|m| {
            let rows: Vec<usize> = (0..m).collect();
            let (s, t) = sobol_indices(fa, fb, &fab, &rows);
            ConvergenceStep {
                base_samples: m,
                first_order: names.iter().cloned().zip(s).collect(),
                total: names.iter().cloned().zip(t).collect(),
            }
        })
        .collect();
    let ab: Vec<f64> = fa.iter().chain(fb).copied().collect();
    let mean = ab.iter().sum::<f64>() / ab.len() as f64;
    let variance = ab.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (ab.len() as f64 - 1.0);
    let morris = spec
        .morris
        .as_ref()
        .map(|mo| morris_check(mo, &names, f_morris, &indices));
    Ok(SobolResult {
        measure: spec.measure,
        base_samples: n,
        evaluations: cars.len(),
        mean,
        variance,
        indices,
        convergence,
        bootstrap: spec.bootstrap,
        numerics,
        morris,
    })
}

/// The Morris effects of `values` (the measure at every trajectory point) and their
/// ranking against `indices` (sorted by total index).
fn morris_check(
    mo: &SobolMorris,
    names: &[String],
    values: &[f64],
    indices: &[SobolIndex],
) -> MorrisCheck {
    let m = mo.as_morris(names);
    let effects = morris_effects(&m, &morris_design(&m), values).effects;
    let ranking_morris: Vec<String> = effects.iter().map(|e| e.name.clone()).collect();
    let ranking_sobol_total: Vec<String> = indices.iter().map(|i| i.parameter.clone()).collect();
    let influential: Vec<String> = indices
        .iter()
        .filter(|i| i.total >= INFLUENTIAL_TOTAL)
        .map(|i| i.parameter.clone())
        .collect();
    let mut top_morris: Vec<&String> = ranking_morris.iter().take(influential.len()).collect();
    top_morris.sort();
    let mut top_sobol: Vec<&String> = influential.iter().collect();
    top_sobol.sort();
    let rank =
        |list: &[String], name: &str| list.iter().position(|n| n == name).unwrap_or(0) as f64;
    let k = names.len() as f64;
    let d2: f64 = names
        .iter()
        .map(|n| (rank(&ranking_morris, n) - rank(&ranking_sobol_total, n)).powi(2))
        .sum();
    let rank_correlation = if names.len() > 1 {
        1.0 - 6.0 * d2 / (k * (k * k - 1.0))
    } else {
        1.0
    };
    MorrisCheck {
        trajectories: mo.trajectories,
        levels: mo.levels,
        seed: mo.seed,
        top_agrees: ranking_morris.first() == ranking_sobol_total.first(),
        influential_agree: top_morris == top_sobol,
        effects,
        ranking_morris,
        ranking_sobol_total,
        influential,
        rank_correlation,
    }
}

impl Study for SobolSpec {
    const KIND: &'static str = "sobol";
    type Output = SobolResult;

    fn validate(&self, v: &mut Validator) {
        let fleet = self.as_fleet();
        // The fleet's checks except its sample count, which is ours.
        let mut inner = Validator::new();
        Study::validate(&fleet, &mut inner);
        for e in inner.into_errors() {
            if e.field != "samples" {
                v.error(&e.field, e.message);
            }
        }
        if !(8..=65_536).contains(&self.base_samples) {
            v.error(
                "base_samples",
                format!("must be between 8 and 65536, got {}", self.base_samples),
            );
        }
        design::validate(self.sampling, self.base_samples, 2 * self.d(), v);
        if let Some(m) = &self.morris {
            v.nested("morris", |v| m.validate(v));
        }
        if self.bootstrap > 10_000 {
            v.error(
                "bootstrap",
                format!("must be at most 10000, got {}", self.bootstrap),
            );
        }
    }

    fn total_simulations(&self) -> u64 {
        let morris = self
            .morris
            .as_ref()
            .map_or(0, |m| m.trajectories * (self.d() + 1));
        (self.base_samples * (self.d() + 2) + morris) as u64 * self.speeds_mph.len() as u64
    }

    fn size_field(&self) -> &'static str {
        "base_samples"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn fans_out(&self) -> bool {
        true
    }

    fn drive(&self, b: &Batches) -> Result<SobolResult, StudyError> {
        drive(self, b)
    }

    fn point_sweep(&self, variant: &Variant) -> Option<SweepSpec> {
        self.as_fleet().point_sweep(variant)
    }

    /// One row per input: indices and their intervals.
    fn table(&self, result: &SobolResult) -> Option<String> {
        crate::study::csv::typed_rows(&result.indices)
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["sobol"]
    }
}
