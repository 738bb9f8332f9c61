//! `kind: "fleet"` (issue 17): the probability that a car of a varied fleet exceeds the
//! criteria, per speed. N cars are drawn from the `uncertain` parameter distributions
//! (Latin hypercube or random, seeded, optionally correlated by a Gaussian copula), each
//! is swept over the speed range (every (car, speed) run an independent task, so a
//! cluster shares them), and per speed the fractions of cars past the roll and wheel-load
//! criteria are reported with 95 % Wilson intervals, with quantiles of the response.
//! Probabilities too small for N cars (≤ 1e-3) come from an optional subset simulation
//! (`rare_event`), whose levels are successive batches of cars. docs/MODEL.md §14.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::params::VehicleParams;
use crate::spec::{default_duration, CriteriaSpec, InitialCondition, ModelKind, SolverSpec};
use crate::study::fanout::{self, Batches, Task, Variant};
use crate::study::sensitivity::{apply_param, check_param_name, param_value};
use crate::study::sweep::{NumericsSummary, SpeedRange, SweepMode, SweepPoint, SweepSpec};
use crate::study::Study;
use crate::track::TrackSpec;
use crate::uq::design::{self, Sampling};
use crate::uq::dist::{
    copula_factor, correlate, std_normal_cdf, Correlation, Distribution, Marginal,
};
use crate::uq::rare::{subset_simulation, SubsetEstimate, SubsetOptions};
use crate::uq::stats::{quantile, wilson};

/// Most cars in one fleet study.
pub const MAX_SAMPLES: usize = 5000;

/// `kind: "fleet"` — the probability that a car of a varied fleet exceeds the criteria,
/// per speed (docs/MODEL.md §14); every (car, speed) run is an independent task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FleetSpec {
    #[serde(default)]
    pub model: ModelKind,
    #[serde(default)]
    pub speeds_mph: SpeedRange,
    #[serde(default = "default_duration")]
    pub duration_s: f64,
    /// The nominal car (each uncertain parameter's default mean / mode).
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
    /// Parameter (vehicle, or `cross_level_in` / `alignment_in`) → its distribution.
    pub uncertain: BTreeMap<String, Distribution>,
    /// Correlations of the normal scores (Gaussian copula); none = independent.
    #[serde(default)]
    pub correlations: Vec<Correlation>,
    /// Number of cars.
    #[serde(default = "default_samples")]
    pub samples: usize,
    #[serde(default)]
    pub sampling: Sampling,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Subset simulation of the probability that a car exceeds a criterion at some speed
    /// of the range, for probabilities too small for `samples` cars; none: not run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rare_event: Option<RareEventSpec>,
}

/// Which criterion an exceedance is of.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// Settled roll peak to peak above `criteria.max_roll_peak_to_peak_deg`.
    #[default]
    RollPeakToPeak,
    /// Settled minimum wheel load below `criteria.min_wheel_load_fraction`.
    WheelLoad,
}

impl Criterion {
    /// g of a car's sweep and its limit, exceeded when g > limit: the worst roll peak to
    /// peak over the speeds against its limit, or minus the lowest wheel load against
    /// minus its limit.
    pub(crate) fn g_and_limit(self, sweep: &[SweepPoint], c: &CriteriaSpec) -> (f64, f64) {
        match self {
            Criterion::RollPeakToPeak => (
                sweep
                    .iter()
                    .map(|p| p.peak_to_peak_rock_angle_deg)
                    .fold(f64::NEG_INFINITY, f64::max),
                c.max_roll_peak_to_peak_deg,
            ),
            Criterion::WheelLoad => (
                -sweep
                    .iter()
                    .map(|p| p.min_wheel_load_fraction)
                    .fold(f64::INFINITY, f64::min),
                -c.min_wheel_load_fraction,
            ),
        }
    }

    /// Whether the car's point at one speed exceeds the criterion.
    pub(crate) fn exceeded(self, p: &SweepPoint, c: &CriteriaSpec) -> bool {
        match self {
            Criterion::RollPeakToPeak => {
                p.peak_to_peak_rock_angle_deg > c.max_roll_peak_to_peak_deg
            }
            Criterion::WheelLoad => p.min_wheel_load_fraction < c.min_wheel_load_fraction,
        }
    }
}

/// How a rare event's probability is estimated.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum RareEventMethod {
    /// Subset simulation (Au & Beck 2001), modified Metropolis in standard-normal space.
    #[default]
    SubsetSimulation,
}

/// `rare_event` of a fleet: P(a car exceeds `criterion` at some speed of the range).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RareEventSpec {
    #[serde(default)]
    pub method: RareEventMethod,
    #[serde(default)]
    pub criterion: Criterion,
    /// N: cars of every level.
    #[serde(default = "default_samples_per_level")]
    pub samples_per_level: usize,
    /// Conditional probability of each intermediate level.
    #[serde(default = "default_p0")]
    pub p0: f64,
    /// Most conditional levels after the Monte Carlo one.
    #[serde(default = "default_max_levels")]
    pub max_levels: usize,
}

fn default_samples_per_level() -> usize {
    SubsetOptions::default().samples_per_level
}

fn default_p0() -> f64 {
    SubsetOptions::default().p0
}

fn default_max_levels() -> usize {
    SubsetOptions::default().max_levels
}

impl RareEventSpec {
    pub fn options(&self) -> SubsetOptions {
        SubsetOptions {
            samples_per_level: self.samples_per_level,
            p0: self.p0,
            max_levels: self.max_levels,
        }
    }
}

fn default_samples() -> usize {
    100
}

fn default_seed() -> u64 {
    1
}

impl FleetSpec {
    fn names(&self) -> Vec<&str> {
        self.uncertain.keys().map(String::as_str).collect()
    }

    /// The lowest physical value of parameter `name`: 0, or 1 % of the nominal value for
    /// a parameter that must be positive.
    fn floor(&self, name: &str) -> f64 {
        let (mut veh, mut tr) = (self.vehicle.clone(), self.track.clone());
        apply_param(&mut veh, &mut tr, name, 0.0);
        let mut v = Validator::new();
        veh.validate(&mut v);
        tr.validate(&mut v);
        let positive = v.into_errors().iter().any(|e| e.field == name);
        if positive {
            0.01 * param_value(&self.vehicle, &self.track, name).abs()
        } else {
            0.0
        }
    }

    pub(crate) fn marginals(&self) -> Vec<Marginal> {
        self.uncertain
            .iter()
            .map(|(name, d)| Marginal {
                dist: d.clone(),
                nominal: param_value(&self.vehicle, &self.track, name),
                floor: self.floor(name),
            })
            .collect()
    }

    /// The cars: for each, the uncertain parameters' values in name order, and which of
    /// its deviates fell below a physical bound (and were set to it).
    pub fn cars(&self) -> Vec<(Vec<f64>, Vec<bool>)> {
        let m = self.marginals();
        let l = copula_factor(&self.names(), &self.correlations)
            .ok()
            .flatten();
        design::points(self.sampling, self.samples, m.len(), self.seed)
            .into_iter()
            .map(|u| {
                let u = correlate(&u, l.as_ref());
                let x = m.iter().zip(&u).map(|(m, &u)| m.value(u)).collect();
                let floored = m.iter().zip(&u).map(|(m, &u)| m.floored(u)).collect();
                (x, floored)
            })
            .collect()
    }

    /// The car (parameter values in name order) at a point `z` of the standard-normal
    /// space of the inputs: u = Φ(z), then the copula and the marginals as for the design.
    fn car_at(&self, z: &[f64], m: &[Marginal], l: Option<&nalgebra::DMatrix<f64>>) -> Vec<f64> {
        let u: Vec<f64> = z.iter().map(|&z| std_normal_cdf(z)).collect();
        let u = correlate(&u, l);
        m.iter().zip(&u).map(|(m, &u)| m.value(u)).collect()
    }

    /// The transient sweep of the car with parameter values `x` (name order).
    fn sweep(&self, x: &[f64]) -> SweepSpec {
        let (mut veh, mut tr) = (self.vehicle.clone(), self.track.clone());
        for (name, v) in self.uncertain.keys().zip(x) {
            apply_param(&mut veh, &mut tr, name, *v);
        }
        SweepSpec {
            model: self.model,
            mode: SweepMode::Transient,
            speeds_mph: self.speeds_mph,
            duration_s: self.duration_s,
            vehicle: veh,
            track: tr,
            solver: self.solver.clone(),
            criteria: self.criteria.clone(),
            steady: Default::default(),
            initial: self.initial.clone(),
        }
    }

    fn validate(&self, v: &mut Validator) {
        self.sweep(&[]).validate(v);
        if !(2..=MAX_SAMPLES).contains(&self.samples) {
            v.error(
                "samples",
                format!("must be between 2 and {MAX_SAMPLES}, got {}", self.samples),
            );
        }
        design::validate(self.sampling, self.samples, self.uncertain.len(), v);
        if let Some(r) = &self.rare_event {
            v.nested("rare_event", |v| r.options().validate(v));
        }
        if self.uncertain.is_empty() || self.uncertain.len() > 40 {
            v.error("uncertain", "must name between 1 and 40 parameters");
        }
        v.nested("uncertain", |v| {
            for (name, d) in &self.uncertain {
                check_param_name(v, name, name);
                let nominal = param_value(&self.vehicle, &self.track, name);
                if !nominal.is_finite() {
                    continue;
                }
                v.nested(name, |v| {
                    d.validate(nominal, v);
                    // Bounded distributions must stay physical over their whole support.
                    let (lo, hi) = d.support(nominal);
                    for (bound, x) in [("low", lo), ("high", hi)] {
                        if !x.is_finite() {
                            continue;
                        }
                        let (mut veh, mut tr) = (self.vehicle.clone(), self.track.clone());
                        apply_param(&mut veh, &mut tr, name, x);
                        let mut inner = Validator::new();
                        veh.validate(&mut inner);
                        tr.validate(&mut inner);
                        for e in inner.into_errors() {
                            v.error(bound, e.message);
                        }
                    }
                });
            }
        });
        if let Err(errors) = copula_factor(&self.names(), &self.correlations) {
            for (f, msg) in errors {
                v.error(&f, msg);
            }
        }
    }
}

/// One speed of a fleet.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct FleetPoint {
    pub speed_mph: f64,
    /// Fraction of cars whose settled roll peak to peak exceeds the criterion.
    pub p_roll_exceed: f64,
    pub p_roll_exceed_ci: [f64; 2],
    /// Fraction of cars whose settled minimum wheel load is below the criterion.
    pub p_wheel_load_exceed: f64,
    pub p_wheel_load_exceed_ci: [f64; 2],
    pub roll_p2p_quantiles_deg: Quantiles,
    pub min_wheel_load_quantiles: Quantiles,
}

#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Quantiles {
    pub p05: f64,
    pub p50: f64,
    pub p95: f64,
}

impl Quantiles {
    fn of(v: &[f64]) -> Self {
        Self {
            p05: quantile(v, 0.05),
            p50: quantile(v, 0.5),
            p95: quantile(v, 0.95),
        }
    }
}

/// The speed where a criterion is most likely exceeded.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct HighestRisk {
    pub speed_mph: f64,
    pub p: f64,
    pub ci: [f64; 2],
    /// `roll_peak_to_peak` or `wheel_load`.
    pub criterion: String,
}

/// Result of `kind: "fleet"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct FleetResult {
    pub samples: usize,
    pub sampling: Sampling,
    pub points: Vec<FleetPoint>,
    pub highest_risk: HighestRisk,
    /// The cars drawn, parameter → values (in car order).
    pub cars: BTreeMap<String, Vec<f64>>,
    /// Deviates set to a parameter's physical bound (normal tails), per parameter.
    pub floored: BTreeMap<String, usize>,
    /// Interval method of the probabilities.
    pub interval: String,
    pub numerics: NumericsSummary,
    /// The subset simulation's estimate, when the spec asks for one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rare_event: Option<RareEventResult>,
}

/// P(a car of the fleet exceeds the criterion at some speed of the range), by subset
/// simulation.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct RareEventResult {
    pub method: RareEventMethod,
    pub criterion: Criterion,
    /// The criterion's limit (deg of roll peak to peak, or fraction of static wheel load).
    pub limit: f64,
    pub samples_per_level: usize,
    pub p0: f64,
    /// The estimate: `p`, its coefficient of variation `cv` (and `cv_upper` for fully
    /// correlated levels), the levels (thresholds in g: the worst roll p-p over the
    /// speeds, or minus the lowest wheel load), evaluations (cars).
    #[serde(flatten)]
    pub estimate: SubsetEstimate,
    /// Convergence verdicts of the subset simulation's runs.
    pub numerics: NumericsSummary,
}

/// Driver: one batch, every (car, speed) an independent point task.
pub(crate) fn drive(spec: &FleetSpec, b: &Batches) -> Result<FleetResult, StudyError> {
    let n = spec.speeds_mph.len();
    let cars = spec.cars();
    let tasks: Vec<Task> = cars
        .iter()
        .flat_map(|(x, _)| {
            fanout::sweep_tasks(&Variant::Design { x: x.clone() }, n).collect::<Vec<_>>()
        })
        .collect();
    let sweeps: Vec<Vec<SweepPoint>> = fanout::sweeps(b.run(tasks)?, n)?;
    let c = &spec.criteria;
    let speeds = spec.speeds_mph.speeds();
    let mut numerics = NumericsSummary::of(std::iter::empty());
    for s in &sweeps {
        numerics.add(s);
    }
    let points: Vec<FleetPoint> = (0..n)
        .map(|j| {
            let p2p: Vec<f64> = sweeps
                .iter()
                .map(|s| s[j].peak_to_peak_rock_angle_deg)
                .collect();
            let wl: Vec<f64> = sweeps
                .iter()
                .map(|s| s[j].min_wheel_load_fraction)
                .collect();
            let k_roll = p2p
                .iter()
                .filter(|&&x| x > c.max_roll_peak_to_peak_deg)
                .count();
            let k_wl = wl
                .iter()
                .filter(|&&x| x < c.min_wheel_load_fraction)
                .count();
            let m = sweeps.len();
            FleetPoint {
                speed_mph: speeds[j],
                p_roll_exceed: k_roll as f64 / m as f64,
                p_roll_exceed_ci: wilson(k_roll, m),
                p_wheel_load_exceed: k_wl as f64 / m as f64,
                p_wheel_load_exceed_ci: wilson(k_wl, m),
                roll_p2p_quantiles_deg: Quantiles::of(&p2p),
                min_wheel_load_quantiles: Quantiles::of(&wl),
            }
        })
        .collect();
    let highest_risk = points
        .iter()
        .flat_map(|p| {
            [
                (
                    p.speed_mph,
                    p.p_roll_exceed,
                    p.p_roll_exceed_ci,
                    "roll_peak_to_peak",
                ),
                (
                    p.speed_mph,
                    p.p_wheel_load_exceed,
                    p.p_wheel_load_exceed_ci,
                    "wheel_load",
                ),
            ]
        })
        // The first speed of the largest probability (ties: the lower speed, roll first).
        .fold(
            None::<HighestRisk>,
            |best, (s, p, ci, criterion)| match best {
                Some(b) if b.p >= p => Some(b),
                _ => Some(HighestRisk {
                    speed_mph: s,
                    p,
                    ci,
                    criterion: criterion.to_string(),
                }),
            },
        )
        .ok_or_else(|| StudyError::Internal("a fleet study without speeds".into()))?;
    let mut car_values: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut floored: BTreeMap<String, usize> = BTreeMap::new();
    for (i, name) in spec.uncertain.keys().enumerate() {
        car_values.insert(name.clone(), cars.iter().map(|c| c.0[i]).collect());
        floored.insert(name.clone(), cars.iter().filter(|c| c.1[i]).count());
    }
    let rare_event = match &spec.rare_event {
        Some(r) => Some(rare_event(spec, r, b)?),
        None => None,
    };
    Ok(FleetResult {
        samples: spec.samples,
        sampling: spec.sampling,
        points,
        highest_risk,
        cars: car_values,
        floored,
        interval: "wilson_95".to_string(),
        numerics,
        rare_event,
    })
}

/// The subset simulation of `r`: every level's cars (level 0, then one chain step of all
/// chains at a time) a batch of point tasks through `b`.
fn rare_event(
    spec: &FleetSpec,
    r: &RareEventSpec,
    b: &Batches,
) -> Result<RareEventResult, StudyError> {
    let n = spec.speeds_mph.len();
    let m = spec.marginals();
    let l = copula_factor(&spec.names(), &spec.correlations)
        .ok()
        .flatten();
    let (_, limit) = r.criterion.g_and_limit(&[], &spec.criteria);
    let mut numerics = NumericsSummary::of(std::iter::empty());
    let estimate = subset_simulation(m.len(), limit, &r.options(), spec.seed, |zs| {
        let tasks: Vec<Task> = zs
            .iter()
            .flat_map(|z| {
                let x = spec.car_at(z, &m, l.as_ref());
                fanout::sweep_tasks(&Variant::Design { x }, n).collect::<Vec<_>>()
            })
            .collect();
        let sweeps = fanout::sweeps(b.run(tasks)?, n)?;
        for s in &sweeps {
            numerics.add(s);
        }
        Ok::<_, StudyError>(
            sweeps
                .iter()
                .map(|s| r.criterion.g_and_limit(s, &spec.criteria).0)
                .collect(),
        )
    })?;
    Ok(RareEventResult {
        method: r.method,
        criterion: r.criterion,
        limit: match r.criterion {
            Criterion::RollPeakToPeak => limit,
            Criterion::WheelLoad => -limit,
        },
        samples_per_level: r.samples_per_level,
        p0: r.p0,
        estimate,
        numerics,
    })
}

impl Study for FleetSpec {
    const KIND: &'static str = "fleet";
    type Output = FleetResult;

    fn validate(&self, v: &mut Validator) {
        FleetSpec::validate(self, v)
    }

    /// The fleet, plus the most a subset simulation can run.
    fn total_simulations(&self) -> u64 {
        let rare = self
            .rare_event
            .as_ref()
            .map_or(0, |r| r.options().max_evaluations());
        (self.samples as u64 + rare) * self.speeds_mph.len() as u64
    }

    fn size_field(&self) -> &'static str {
        "samples"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn fans_out(&self) -> bool {
        true
    }

    fn drive(&self, b: &Batches) -> Result<FleetResult, StudyError> {
        drive(self, b)
    }

    /// A car: its uncertain values.
    fn point_sweep(&self, variant: &Variant) -> Option<SweepSpec> {
        match variant {
            Variant::Design { x }
                if x.len() == self.uncertain.len() && x.iter().all(|v| v.is_finite()) =>
            {
                Some(self.sweep(x))
            }
            _ => None,
        }
    }

    /// One row per speed (quantiles as dotted columns).
    fn table(&self, result: &FleetResult) -> Option<String> {
        crate::study::csv::typed_rows(&result.points)
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["exceedance", "fleet_quantiles"]
    }
}
