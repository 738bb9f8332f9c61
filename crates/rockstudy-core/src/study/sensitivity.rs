//! Sensitivity of the transient sweep peak (§6.3): one parameter at a time over listed
//! values, and Morris elementary-effects screening over bounded ranges (seeded).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::params::{VehicleParams, PARAM_NAMES};
use crate::spec::{default_duration, CriteriaSpec, ModelKind, SolverSpec};
use crate::study::fanout::{self, Batches, Variant};
use crate::study::sweep::{
    self, NumericsSummary, Peak, SpeedRange, SweepMode, SweepPoint, SweepSpec,
};
use crate::study::Study;
use crate::track::TrackSpec;

/// Track parameters a study may vary besides the vehicle's.
pub const TRACK_PARAMS: &[&str] = &["cross_level_in", "alignment_in"];

/// Check that `name` is a variable parameter.
pub fn check_param_name(v: &mut Validator, field: &str, name: &str) {
    if !PARAM_NAMES.contains(&name) && !TRACK_PARAMS.contains(&name) {
        v.error(
            field,
            format!(
                "unknown parameter `{name}`; expected a vehicle parameter ({}) or a track \
                 parameter ({})",
                PARAM_NAMES.join(", "),
                TRACK_PARAMS.join(", ")
            ),
        );
    }
}

/// Set parameter `name` on the vehicle or the track.
pub fn apply_param(vehicle: &mut VehicleParams, track: &mut TrackSpec, name: &str, value: f64) {
    match name {
        "cross_level_in" => track.cross_level_in = value,
        "alignment_in" => track.alignment_in = value,
        _ => {
            if let Some(slot) = vehicle.get_mut(name) {
                *slot = value;
            }
        }
    }
}

/// Value of parameter `name`.
pub fn param_value(vehicle: &VehicleParams, track: &TrackSpec, name: &str) -> f64 {
    match name {
        "cross_level_in" => track.cross_level_in,
        "alignment_in" => track.alignment_in,
        _ => vehicle.get(name).unwrap_or(f64::NAN),
    }
}

/// Morris screening options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MorrisSpec {
    /// Parameter ranges [lo, hi].
    pub ranges: BTreeMap<String, [f64; 2]>,
    #[serde(default = "default_trajectories")]
    pub trajectories: usize,
    /// Grid levels of each input (even).
    #[serde(default = "default_levels")]
    pub levels: usize,
    #[serde(default)]
    pub seed: u64,
}

fn default_trajectories() -> usize {
    10
}

fn default_levels() -> usize {
    4
}

/// `kind: "sensitivity"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensitivitySpec {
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
    /// Start state of each run; default per model.
    #[serde(default)]
    pub initial: Option<crate::spec::InitialCondition>,
    /// One-at-a-time: parameter → values to try.
    #[serde(default)]
    pub parameters: BTreeMap<String, Vec<f64>>,
    /// Global screening.
    #[serde(default)]
    pub morris: Option<MorrisSpec>,
}

impl SensitivitySpec {
    /// The transient sweep of this study with `vehicle` and `track`.
    pub(crate) fn sweep(&self, vehicle: VehicleParams, track: TrackSpec) -> SweepSpec {
        SweepSpec {
            model: self.model,
            mode: SweepMode::Transient,
            speeds_mph: self.speeds_mph,
            duration_s: self.duration_s,
            vehicle,
            track,
            solver: self.solver.clone(),
            criteria: self.criteria.clone(),
            steady: Default::default(),
            initial: self.initial.clone(),
        }
    }

    pub fn validate(&self, v: &mut Validator) {
        let base = self.sweep(self.vehicle.clone(), self.track.clone());
        base.validate(v);
        if self.parameters.is_empty() && self.morris.is_none() {
            v.error(
                "parameters",
                "give at least one parameter to vary (or a morris block)",
            );
        }
        v.nested("parameters", |v| {
            for (name, values) in &self.parameters {
                check_param_name(v, name, name);
                if values.is_empty() || values.len() > 100 {
                    v.error(
                        name,
                        format!("must list 1 to 100 values, got {}", values.len()),
                    );
                }
                for (i, x) in values.iter().enumerate() {
                    let mut veh = self.vehicle.clone();
                    let mut tr = self.track.clone();
                    apply_param(&mut veh, &mut tr, name, *x);
                    let mut inner = Validator::new();
                    veh.validate(&mut inner);
                    tr.validate(&mut inner);
                    for e in inner.into_errors() {
                        v.error(&format!("{name}[{i}]"), e.message);
                    }
                }
            }
        });
        if let Some(m) = &self.morris {
            v.nested("morris", |v| {
                if m.ranges.is_empty() || m.ranges.len() > 40 {
                    v.error("ranges", "must name between 1 and 40 parameters");
                }
                if !(1..=1000).contains(&m.trajectories) {
                    v.error(
                        "trajectories",
                        format!("must be between 1 and 1000, got {}", m.trajectories),
                    );
                }
                if !(2..=20).contains(&m.levels) || m.levels % 2 != 0 {
                    v.error(
                        "levels",
                        format!("must be an even number between 2 and 20, got {}", m.levels),
                    );
                }
                v.nested("ranges", |v| {
                    for (name, [lo, hi]) in &m.ranges {
                        check_param_name(v, name, name);
                        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                            v.error(
                                name,
                                format!("must be [lo, hi] with lo < hi, got [{lo}, {hi}]"),
                            );
                        }
                        for x in [lo, hi] {
                            let mut veh = self.vehicle.clone();
                            let mut tr = self.track.clone();
                            apply_param(&mut veh, &mut tr, name, *x);
                            let mut inner = Validator::new();
                            veh.validate(&mut inner);
                            tr.validate(&mut inner);
                            for e in inner.into_errors() {
                                v.error(name, format!("bound {x}: {}", e.message));
                            }
                        }
                    }
                });
            });
        }
    }

    /// Vehicle and track at Morris unit-cube point `u` (one coordinate per range, in name
    /// order).
    pub(crate) fn morris_point(&self, m: &MorrisSpec, u: &[f64]) -> (VehicleParams, TrackSpec) {
        let mut veh = self.vehicle.clone();
        let mut tr = self.track.clone();
        for ((name, [lo, hi]), ui) in m.ranges.iter().zip(u) {
            apply_param(&mut veh, &mut tr, name, lo + ui * (hi - lo));
        }
        (veh, tr)
    }

    pub fn total_simulations(&self) -> u64 {
        let n = self.speeds_mph.len() as u64;
        let oat: u64 = self.parameters.values().map(|v| v.len() as u64).sum();
        let morris = self
            .morris
            .as_ref()
            .map(|m| (m.trajectories as u64) * (m.ranges.len() as u64 + 1))
            .unwrap_or(0);
        n * (1 + oat + morris)
    }
}

/// One value of one parameter.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ValueResult {
    pub value: f64,
    pub peak: Peak,
    /// Change of the peak angle relative to the baseline [%].
    pub change_pct: f64,
    pub points: Vec<SweepPoint>,
}

/// All values of one parameter.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ParameterResult {
    pub name: String,
    pub baseline_value: f64,
    pub values: Vec<ValueResult>,
}

/// Flat row for tables and CSV.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Row {
    pub parameter: String,
    pub value: f64,
    pub peak_speed_mph: f64,
    pub peak_deg: f64,
    pub change_pct: f64,
}

/// Morris elementary effects of one parameter on the peak angle [deg].
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct MorrisEffect {
    pub name: String,
    pub mu: f64,
    pub mu_star: f64,
    pub sigma: f64,
}

/// Morris screening result.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct MorrisResult {
    pub trajectories: usize,
    pub levels: usize,
    pub seed: u64,
    /// Sorted by μ* (most influential first).
    pub effects: Vec<MorrisEffect>,
}

/// Result of `kind: "sensitivity"`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct SensitivityResult {
    pub baseline: Baseline,
    pub parameters: Vec<ParameterResult>,
    pub rows: Vec<Row>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub morris: Option<MorrisResult>,
    /// Convergence verdicts of every point of every sweep of the study.
    pub numerics: NumericsSummary,
}

/// The baseline sweep.
#[derive(Debug, Clone, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Baseline {
    pub peak: Peak,
    pub points: Vec<SweepPoint>,
}

/// Driver of a sensitivity study: one batch holding the baseline sweep, every (parameter,
/// value) sweep and every Morris trajectory point's sweep, all independent.
pub(crate) fn drive(spec: &SensitivitySpec, b: &Batches) -> Result<SensitivityResult, StudyError> {
    let n = spec.speeds_mph.len();
    let jobs: Vec<(String, f64)> = spec
        .parameters
        .iter()
        .flat_map(|(n, vals)| vals.iter().map(move |v| (n.clone(), *v)))
        .collect();
    let design = spec.morris.as_ref().map(morris_design);
    let mut variants = vec![Variant::Base];
    variants.extend(jobs.iter().map(|(name, value)| Variant::Param {
        name: name.clone(),
        value: *value,
    }));
    if let Some(d) = &design {
        variants.extend(d.points.iter().map(|u| Variant::Morris { u: u.clone() }));
    }
    let tasks = variants
        .iter()
        .flat_map(|v| fanout::sweep_tasks(v, n))
        .collect();
    let mut sweeps = fanout::sweeps(b.run(tasks)?, n)?.into_iter();
    let mut next = || sweeps.next().ok_or_else(|| fanout::unexpected("point"));
    let base_points = next()?;
    let mut numerics = NumericsSummary::of(&base_points);
    let base_peak = sweep::peak(&base_points);
    let base = base_peak.max_abs_rock_angle_rad;
    let mut parameters: Vec<ParameterResult> = Vec::new();
    let mut rows = Vec::new();
    for (name, value) in jobs {
        let points = next()?;
        numerics.add(&points);
        let peak = sweep::peak(&points);
        let change_pct = 100.0 * (peak.max_abs_rock_angle_rad - base) / base.max(1e-12);
        rows.push(Row {
            parameter: name.clone(),
            value,
            peak_speed_mph: peak.speed_mph,
            peak_deg: peak.max_abs_rock_angle_deg,
            change_pct,
        });
        let vr = ValueResult {
            value,
            peak,
            change_pct,
            points,
        };
        match parameters.iter_mut().find(|p| p.name == name) {
            Some(p) => p.values.push(vr),
            None => parameters.push(ParameterResult {
                baseline_value: param_value(&spec.vehicle, &spec.track, &name),
                name,
                values: vec![vr],
            }),
        }
    }
    let morris = match (&spec.morris, design) {
        (Some(m), Some(d)) => {
            let peaks = d
                .points
                .iter()
                .map(|_| {
                    let points = next()?;
                    numerics.add(&points);
                    Ok(sweep::peak(&points).max_abs_rock_angle_deg)
                })
                .collect::<Result<Vec<f64>, StudyError>>()?;
            Some(morris_effects(m, &d, &peaks))
        }
        _ => None,
    };
    Ok(SensitivityResult {
        baseline: Baseline {
            peak: base_peak,
            points: base_points,
        },
        parameters,
        rows,
        morris,
        numerics,
    })
}

/// Morris (1991) one-at-a-time trajectories on a p-level grid with Δ = p / (2(p − 1)).
/// Also the Morris cross-check of the `sobol` study.
pub(crate) struct MorrisDesign {
    /// Every trajectory's k + 1 points in the unit cube, trajectory after trajectory.
    pub(crate) points: Vec<Vec<f64>>,
    /// Per trajectory, the order in which the coordinates are stepped.
    orders: Vec<Vec<usize>>,
    delta: f64,
}

/// The trajectories of `m` (deterministic in its seed).
pub(crate) fn morris_design(m: &MorrisSpec) -> MorrisDesign {
    let k = m.ranges.len();
    let p = m.levels;
    let delta = p as f64 / (2.0 * (p as f64 - 1.0));
    let mut rng = crate::rng::Rng::new(m.seed ^ 0x0005_EED0_FA11);
    let mut points = Vec::with_capacity(m.trajectories * (k + 1));
    let mut orders = Vec::with_capacity(m.trajectories);
    for _ in 0..m.trajectories {
        let mut x: Vec<f64> = (0..k)
            .map(|_| rng.below(p / 2) as f64 / (p as f64 - 1.0))
            .collect();
        let mut order: Vec<usize> = (0..k).collect();
        for i in (1..k).rev() {
            let j = rng.below(i + 1);
            order.swap(i, j);
        }
        points.push(x.clone());
        for &i in &order {
            x[i] += delta;
            points.push(x.clone());
        }
        orders.push(order);
    }
    MorrisDesign {
        points,
        orders,
        delta,
    }
}

/// Elementary effects from the peak angle [deg] (or any scalar response) at every design
/// point.
pub(crate) fn morris_effects(m: &MorrisSpec, d: &MorrisDesign, peaks: &[f64]) -> MorrisResult {
    let names: Vec<&String> = m.ranges.keys().collect();
    let k = names.len();
    let delta = d.delta;
    let mut effects: Vec<Vec<f64>> = vec![Vec::new(); k];
    let mut offset = 0;
    for order in &d.orders {
        for (step, &i) in order.iter().enumerate() {
            let ee = (peaks[offset + step + 1] - peaks[offset + step]) / delta;
            effects[i].push(ee);
        }
        offset += k + 1;
    }
    let mut out: Vec<MorrisEffect> = names
        .iter()
        .zip(&effects)
        .map(|(name, e)| {
            let n = e.len().max(1) as f64;
            let mu = e.iter().sum::<f64>() / n;
            let mu_star = e.iter().map(|v| v.abs()).sum::<f64>() / n;
            let sigma = if e.len() > 1 {
                (e.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
            } else {
                0.0
            };
            MorrisEffect {
                name: (*name).clone(),
                mu,
                mu_star,
                sigma,
            }
        })
        .collect();
    out.sort_by(|a, b| b.mu_star.total_cmp(&a.mu_star));
    MorrisResult {
        trajectories: m.trajectories,
        levels: m.levels,
        seed: m.seed,
        effects: out,
    }
}

impl Study for SensitivitySpec {
    const KIND: &'static str = "sensitivity";
    type Output = SensitivityResult;

    fn validate(&self, v: &mut Validator) {
        SensitivitySpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        SensitivitySpec::total_simulations(self)
    }

    fn size_field(&self) -> &'static str {
        if self.morris.is_some() {
            "morris.trajectories"
        } else {
            "parameters"
        }
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn fans_out(&self) -> bool {
        true
    }

    fn drive(&self, b: &Batches) -> Result<SensitivityResult, StudyError> {
        drive(self, b)
    }

    /// The baseline, a parameter value of the one-at-a-time study, a Morris point.
    fn point_sweep(&self, variant: &Variant) -> Option<SweepSpec> {
        match variant {
            Variant::Base => Some(self.sweep(self.vehicle.clone(), self.track.clone())),
            Variant::Param { name, value }
                if self
                    .parameters
                    .get(name)
                    .is_some_and(|vs| vs.contains(value)) =>
            {
                let (mut veh, mut tr) = (self.vehicle.clone(), self.track.clone());
                apply_param(&mut veh, &mut tr, name, *value);
                Some(self.sweep(veh, tr))
            }
            Variant::Morris { u } => match &self.morris {
                Some(m) if u.len() == m.ranges.len() && u.iter().all(|x| x.is_finite()) => {
                    let (veh, tr) = self.morris_point(m, u);
                    Some(self.sweep(veh, tr))
                }
                _ => None,
            },
            _ => None,
        }
    }

    /// One-at-a-time rows (parameter, value, peak, change); a Morris-only study gives its
    /// elementary effects (parameter, μ, μ*, σ) instead.
    fn table(&self, result: &SensitivityResult) -> Option<String> {
        if self.parameters.is_empty() {
            crate::study::csv::typed_rows(&result.morris.as_ref()?.effects)
        } else {
            crate::study::csv::typed_rows(&result.rows)
        }
    }

    fn plots(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if !self.parameters.is_empty() {
            v.extend(["families", "peak_change"]);
        }
        if self.morris.is_some() {
            v.push("morris");
        }
        v
    }
}
