//! Minimax suspension optimization (§6.4): minimize over design variables Z the maximum
//! over the speed range of a transient response measure (eq. 6.1), with bounds, explicit
//! constraints, and multi-start direct search (PS, RC as in the seed, plus Nelder–Mead).
//! `objective: "fleet_exceedance"` designs for a fleet instead of the nominal car: the
//! largest over the speeds of the fraction of a varied fleet around each candidate that
//! exceeds a criterion (docs/MODEL.md §14).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{StudyError, Validator};
use crate::minimax::OptMethod;
use crate::params::VehicleParams;
use crate::spec::{default_duration, CriteriaSpec, ModelKind, SolverSpec};
use crate::study::fanout::{self, Batches, Task, TaskOutput, Variant};
use crate::study::fleet::{Criterion, FleetSpec};
use crate::study::sensitivity::{apply_param, check_param_name, param_value};
use crate::study::sweep::{SpeedRange, SweepMode, SweepPoint, SweepSpec};
use crate::study::{RunContext, Study};
use crate::track::TrackSpec;
use crate::uq::design::Sampling;
use crate::uq::{Correlation, Distribution};

mod curve;
mod drive;
mod result;

pub(crate) use curve::curve;
pub use curve::{CurveOutcome, CurveOutcomes, CURVE_SIMULATIONS};
use drive::drive;
pub(crate) use result::{design_map, history_rows};
pub use result::{Best, EvaluationRow, FleetOutcome, HistoryRow, OptimizeResult, SpeedExceedance};

/// What is minimized (the max over the speed range of a measure).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Measure {
    /// Max |θ_c| [rad] (the seed's objective E).
    #[default]
    MaxAbsRockAngle,
    /// Peak-to-peak θ_c [deg].
    PeakToPeakRockAngle,
    /// Minimum wheel load as a fraction of static, maximized (so the objective is −min).
    MinWheelLoad,
    /// Max side bearing force [lbf].
    MaxSideBearingForce,
    /// The largest over the speeds of P(exceed the criterion) of a fleet around the
    /// candidate (`uncertain` the spreads, `fleet` the cars), common random numbers.
    FleetExceedance,
    /// The largest max |θ_c| [deg] over the stable periodic responses of the candidate's
    /// response curve (every stable branch over the speed range, by shooting and
    /// continuation; `periodic_response`'s `worst_stable`).
    WorstStableAmplitude,
}

impl Measure {
    fn of(self, points: &[SweepPoint]) -> f64 {
        let it = points.iter();
        match self {
            Measure::MaxAbsRockAngle => it.map(|p| p.max_abs_rock_angle_rad).fold(0.0, f64::max),
            Measure::PeakToPeakRockAngle => it
                .map(|p| p.peak_to_peak_rock_angle_deg)
                .fold(0.0, f64::max),
            Measure::MinWheelLoad => -it
                .map(|p| p.min_wheel_load_fraction)
                .fold(f64::INFINITY, f64::min),
            Measure::MaxSideBearingForce => {
                it.map(|p| p.max_side_bearing_force_lbf).fold(0.0, f64::max)
            }
            // A fleet's or a response curve's, not a sweep's (see `drive`).
            Measure::FleetExceedance | Measure::WorstStableAmplitude => f64::NAN,
        }
    }
}

/// Ready-made design groups of §6.4.2 (bounds chosen in docs/MODEL.md § Optimization).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// Z1 = [K, K_h, F_t], the existing suspension.
    Group1,
    /// Group 1 searched towards soft springs.
    Group1Soft,
    /// Group 1 searched towards hard springs.
    Group1Hard,
    /// Z2 = [K, K_h, C_c, F_c]: stiffness with the stabilizer.
    Group2,
    /// Z3 = [C_t, F_t, C_c, F_c]: damping with the stabilizer.
    Group3,
}

impl Preset {
    pub fn design(self) -> BTreeMap<String, [f64; 2]> {
        let v: &[(&str, [f64; 2])] = match self {
            Preset::Group1 => &[
                ("k", [25000.0, 60000.0]),
                ("k_h", [20000.0, 45000.0]),
                ("f_t", [6000.0, 13000.0]),
            ],
            Preset::Group1Soft => &[
                ("k", [25000.0, 45200.0]),
                ("k_h", [20000.0, 40000.0]),
                ("f_t", [8000.0, 13000.0]),
            ],
            Preset::Group1Hard => &[
                ("k", [45200.0, 60000.0]),
                ("k_h", [35000.0, 45000.0]),
                ("f_t", [8000.0, 13000.0]),
            ],
            Preset::Group2 => &[
                ("k", [25000.0, 60000.0]),
                ("k_h", [20000.0, 45000.0]),
                ("c_c", [0.0, 800.0]),
                ("f_c", [0.0, 8000.0]),
            ],
            Preset::Group3 => &[
                ("c_t", [0.0, 600.0]),
                ("f_t", [6000.0, 13000.0]),
                ("c_c", [0.0, 800.0]),
                ("f_c", [0.0, 8000.0]),
            ],
        };
        v.iter().map(|(n, b)| (n.to_string(), *b)).collect()
    }
}

/// An explicit constraint on a derived quantity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Constraint {
    pub quantity: ConstraintQuantity,
    #[serde(default)]
    pub min: Option<f64>,
    #[serde(default)]
    pub max: Option<f64>,
}

/// Quantities a constraint may bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ConstraintQuantity {
    /// Static deflection of the vertical spring groups (M_c + M_t) g / 2K [in].
    StaticDeflectionIn,
    /// Static lateral stiffness ratio K_h / K [-].
    LateralToVerticalStiffness,
}

impl Constraint {
    fn value(&self, p: &VehicleParams) -> f64 {
        match self.quantity {
            ConstraintQuantity::StaticDeflectionIn => (p.m_c + p.m_t) * p.g / (2.0 * p.k),
            ConstraintQuantity::LateralToVerticalStiffness => p.k_h / p.k,
        }
    }

    fn satisfied(&self, p: &VehicleParams) -> bool {
        let v = self.value(p);
        self.min.is_none_or(|m| v >= m) && self.max.is_none_or(|m| v <= m)
    }
}

/// `kind: "optimize"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OptimizeSpec {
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
    /// Design variables with bounds [lo, hi]; or use `preset`.
    #[serde(default)]
    pub design: BTreeMap<String, [f64; 2]>,
    #[serde(default)]
    pub preset: Option<Preset>,
    #[serde(default)]
    pub objective: Measure,
    #[serde(default)]
    pub constraints: Vec<Constraint>,
    #[serde(default = "default_method")]
    pub method: OptMethod,
    #[serde(default = "default_starts")]
    #[schemars(range(min = 1, max = 100))]
    pub starts: usize,
    #[serde(default)]
    pub seed: u64,
    /// Objective evaluations per start (each is one sweep).
    #[serde(default = "default_max_evaluations")]
    pub max_evaluations: usize,
    /// Initial step as a fraction of each variable's range.
    #[serde(default = "default_initial_step")]
    #[schemars(range(min = 1e-4, max = 1.0))]
    pub initial_step: f64,
    /// Stop when the step falls below this fraction of the range.
    #[serde(default = "default_tolerance")]
    #[schemars(range(min = 1e-6, max = 1.0))]
    pub tolerance: f64,
    /// `objective: "fleet_exceedance"`: each parameter's spread about the candidate's
    /// value (a design variable's distribution moves with it; the others stay).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub uncertain: BTreeMap<String, Distribution>,
    /// `objective: "fleet_exceedance"`: the fleet drawn around every candidate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fleet: Option<FleetObjective>,
}

/// The fleet of `objective: "fleet_exceedance"`: the same points of the unit cube (one
/// seed, common random numbers) for every candidate, so two candidates differ by their
/// design, not by their draw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FleetObjective {
    #[serde(default = "default_fleet_samples")]
    pub samples: usize,
    #[serde(default = "default_fleet_sampling")]
    pub sampling: Sampling,
    #[serde(default = "default_fleet_seed")]
    pub seed: u64,
    #[serde(default)]
    pub criterion: Criterion,
    #[serde(default)]
    pub correlations: Vec<Correlation>,
}

impl Default for FleetObjective {
    fn default() -> Self {
        Self {
            samples: default_fleet_samples(),
            sampling: default_fleet_sampling(),
            seed: default_fleet_seed(),
            criterion: Criterion::default(),
            correlations: Vec::new(),
        }
    }
}

fn default_fleet_samples() -> usize {
    64
}
fn default_fleet_sampling() -> Sampling {
    Sampling::Sobol
}
fn default_fleet_seed() -> u64 {
    1
}

fn default_method() -> OptMethod {
    OptMethod::PatternSearch
}
fn default_starts() -> usize {
    1
}
fn default_max_evaluations() -> usize {
    150
}
fn default_initial_step() -> f64 {
    0.125
}
fn default_tolerance() -> f64 {
    0.01
}

impl OptimizeSpec {
    /// Design variables in a fixed order (preset first, explicit entries override).
    pub fn design_vars(&self) -> Vec<(String, [f64; 2])> {
        let mut d = self.preset.map(|p| p.design()).unwrap_or_default();
        for (k, v) in &self.design {
            d.insert(k.clone(), *v);
        }
        d.into_iter().collect()
    }

    /// Vehicle and track with the design variables `vars` (from [`Self::design_vars`]) set
    /// to `x`.
    pub(crate) fn with_design(
        &self,
        vars: &[(String, [f64; 2])],
        x: &[f64],
    ) -> (VehicleParams, TrackSpec) {
        let mut veh = self.vehicle.clone();
        let mut tr = self.track.clone();
        for ((name, _), v) in vars.iter().zip(x) {
            apply_param(&mut veh, &mut tr, name, *v);
        }
        (veh, tr)
    }

    /// The fleet around design `x`: the candidate's car as nominal, `uncertain` moved
    /// with the design variables, the `fleet` block's cars.
    pub(crate) fn fleet_at(&self, vars: &[(String, [f64; 2])], x: &[f64]) -> FleetSpec {
        let (veh, tr) = self.with_design(vars, x);
        let uncertain = self
            .uncertain
            .iter()
            .map(|(name, d)| {
                let delta =
                    param_value(&veh, &tr, name) - param_value(&self.vehicle, &self.track, name);
                (name.clone(), d.shifted(delta))
            })
            .collect();
        let f = self.fleet.clone().unwrap_or_default();
        FleetSpec {
            model: self.model,
            speeds_mph: self.speeds_mph,
            duration_s: self.duration_s,
            vehicle: veh,
            track: tr,
            solver: self.solver.clone(),
            criteria: self.criteria.clone(),
            initial: self.initial.clone(),
            uncertain,
            correlations: f.correlations,
            samples: f.samples,
            sampling: f.sampling,
            seed: f.seed,
            rare_event: None,
        }
    }

    fn fleet_objective(&self) -> bool {
        self.objective == Measure::FleetExceedance
    }

    /// Whether a design is scored by its periodic response curve.
    pub(crate) fn curve_objective(&self) -> bool {
        self.objective == Measure::WorstStableAmplitude
    }

    /// The fleet checks (distributions, correlations, cars) at the lower and the upper
    /// bounds of every design variable, so each candidate's fleet is a valid one.
    fn validate_fleet(&self, v: &mut Validator, vars: &[(String, [f64; 2])]) {
        if self.uncertain.is_empty() {
            v.error(
                "uncertain",
                "objective fleet_exceedance needs the parameters' spreads (uncertain)",
            );
            return;
        }
        // At the nominal design first, then at every variable's lower and upper bounds;
        // each field is reported once, where it first fails.
        let nominal: Vec<f64> = vars
            .iter()
            .map(|(n, [lo, hi])| param_value(&self.vehicle, &self.track, n).clamp(*lo, *hi))
            .collect();
        let ends = |end: usize| -> Vec<f64> { vars.iter().map(|(_, b)| b[end]).collect() };
        let mut seen = std::collections::BTreeSet::new();
        for (at, x) in [
            (None, nominal),
            (Some("lower"), ends(0)),
            (Some("upper"), ends(1)),
        ] {
            let mut inner = Validator::new();
            crate::study::Study::validate(&self.fleet_at(vars, &x), &mut inner);
            for e in inner.into_errors() {
                let field = if e.field.starts_with("uncertain") {
                    e.field.clone()
                } else if ["samples", "sampling", "correlations"]
                    .iter()
                    .any(|f| e.field.starts_with(f))
                {
                    format!("fleet.{}", e.field)
                } else {
                    continue;
                };
                if seen.insert(field.clone()) {
                    let msg = match at {
                        Some(end) => format!("at the design's {end} bounds: {}", e.message),
                        None => e.message,
                    };
                    v.error(&field, msg);
                }
            }
        }
    }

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
        self.sweep(self.vehicle.clone(), self.track.clone())
            .validate(v);
        let vars = self.design_vars();
        if vars.is_empty() {
            v.error(
                "design",
                "give at least one design variable with bounds, or a preset",
            );
        }
        if vars.len() > 20 {
            v.error(
                "design",
                format!("at most 20 design variables, got {}", vars.len()),
            );
        }
        validate_design(v, "design", &vars, &self.vehicle, &self.track);
        for (i, c) in self.constraints.iter().enumerate() {
            if c.min.is_none() && c.max.is_none() {
                v.error(&format!("constraints[{i}]"), "give min, max or both");
            }
        }
        validate_search(
            v,
            self.starts,
            self.max_evaluations,
            10_000,
            self.initial_step,
            self.tolerance,
        );
        if self.curve_objective() {
            self.validate_curve(v);
        }
        if self.fleet_objective() {
            self.validate_fleet(v, &vars);
        } else {
            if !self.uncertain.is_empty() {
                v.error("uncertain", "only with objective fleet_exceedance");
            }
            if self.fleet.is_some() {
                v.error("fleet", "only with objective fleet_exceedance");
            }
        }
    }

    /// Cars of one objective evaluation: the fleet's, or the nominal car alone.
    fn cars_per_evaluation(&self) -> u64 {
        if self.fleet_objective() {
            self.fleet
                .as_ref()
                .map_or(default_fleet_samples(), |f| f.samples) as u64
        } else {
            1
        }
    }

    /// Upper bound of simulations: every evaluation is one sweep (a fleet's: one per car;
    /// a curve objective's: one curve), plus the before/after sweeps (and the baseline
    /// fleet or curve, when the search skipped it).
    pub fn total_simulations(&self) -> u64 {
        let n = self.speeds_mph.len() as u64;
        if self.curve_objective() {
            let curves = self.starts as u64 * self.max_evaluations as u64 + 1;
            return curves * CURVE_SIMULATIONS + 2 * n;
        }
        let cars = self.cars_per_evaluation();
        let baseline = if self.fleet_objective() { cars } else { 0 };
        n * (self.starts as u64 * self.max_evaluations as u64 * cars + 2 + baseline)
    }
}

/// Check design variables: known names, lo < hi, and both bounds physically valid.
pub(crate) fn validate_design(
    v: &mut Validator,
    field: &str,
    vars: &[(String, [f64; 2])],
    vehicle: &VehicleParams,
    track: &TrackSpec,
) {
    v.nested(field, |v| {
        for (name, [lo, hi]) in vars {
            check_param_name(v, name, name);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                v.error(
                    name,
                    format!("must be [lo, hi] with lo < hi, got [{lo}, {hi}]"),
                );
                continue;
            }
            for x in [lo, hi] {
                let mut veh = vehicle.clone();
                let mut tr = track.clone();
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
}

/// Check the direct-search settings shared by the optimizing studies.
pub(crate) fn validate_search(
    v: &mut Validator,
    starts: usize,
    max_evaluations: usize,
    max_evaluations_limit: usize,
    initial_step: f64,
    tolerance: f64,
) {
    if !(1..=100).contains(&starts) {
        v.error("starts", format!("must be between 1 and 100, got {starts}"));
    }
    if !(1..=max_evaluations_limit).contains(&max_evaluations) {
        v.error(
            "max_evaluations",
            format!("must be between 1 and {max_evaluations_limit}, got {max_evaluations}"),
        );
    }
    v.range("initial_step", initial_step, 1e-4, 1.0);
    v.range("tolerance", tolerance, 1e-6, 1.0);
}

impl Study for OptimizeSpec {
    const KIND: &'static str = "optimize";
    type Output = OptimizeResult;

    fn validate(&self, v: &mut Validator) {
        OptimizeSpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        OptimizeSpec::total_simulations(self)
    }

    fn size_field(&self) -> &'static str {
        "max_evaluations"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn fans_out(&self) -> bool {
        true
    }

    fn drive(&self, b: &Batches) -> Result<OptimizeResult, StudyError> {
        drive(self, b)
    }

    /// A speed point of a sweep ([`Study::point_sweep`]), or the response curve of a design
    /// (`objective: "worst_stable_amplitude"`).
    fn task(&self, task: &Task, ctx: &RunContext) -> Option<Result<TaskOutput, StudyError>> {
        match task {
            Task::Point { variant, speed } => Some(fanout::point_output(
                Self::KIND,
                self.point_sweep(variant),
                variant,
                *speed,
                ctx,
            )),
            Task::Curve { variant } => {
                let vars = self.design_vars();
                let (veh, tr) = match variant {
                    Variant::Base => (self.vehicle.clone(), self.track.clone()),
                    Variant::Design { x }
                        if x.len() == vars.len() && x.iter().all(|v| v.is_finite()) =>
                    {
                        self.with_design(&vars, x)
                    }
                    _ => return None,
                };
                if !self.curve_objective() {
                    return None;
                }
                Some(fanout::curve_output(curve(&self.curve_spec(veh, tr), ctx)))
            }
            _ => None,
        }
    }

    /// The baseline, a design, or a fleet car around a design.
    fn point_sweep(&self, variant: &Variant) -> Option<SweepSpec> {
        match variant {
            Variant::Base => Some(self.sweep(self.vehicle.clone(), self.track.clone())),
            Variant::Design { x } => {
                let vars = self.design_vars();
                let nv = vars.len();
                // A fleet car: the design, then the car's uncertain values.
                let car = self.fleet_objective() && x.len() == nv + self.uncertain.len();
                ((x.len() == nv || car) && x.iter().all(|v| v.is_finite())).then(|| {
                    let (mut veh, mut tr) = self.with_design(&vars, &x[..nv]);
                    for (name, v) in self.uncertain.keys().zip(&x[nv..]) {
                        apply_param(&mut veh, &mut tr, name, *v);
                    }
                    self.sweep(veh, tr)
                })
            }
            _ => None,
        }
    }

    /// One row per evaluation of the search (the design's parameters as columns).
    fn table(&self, result: &OptimizeResult) -> Option<String> {
        crate::study::csv::typed_rows(&result.history)
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["history", "before_after"]
    }

    fn warnings(&self, result: &OptimizeResult) -> Vec<String> {
        let mut w = crate::study::kind::bound_warnings(&self.design_vars(), &result.best.params);
        // A probability saturated at 1 is flat: the search cannot tell designs apart.
        if self.fleet_objective() && result.best.objective >= 1.0 {
            w.push(
                "the whole fleet exceeds the criterion at every design tried (P = 1 is flat, \
                 so the search could not move): start from a design nearer the criterion"
                    .into(),
            );
        }
        // A curve objective is only as good as the curves' coverage of the range.
        for (name, c) in result
            .curves
            .iter()
            .flat_map(|c| [("baseline", &c.baseline), ("best", &c.best)])
        {
            if let Some(why) = &c.failed {
                w.push(format!(
                    "the {name} design's response curve failed ({why}): it scores +∞"
                ));
            } else if c.worst_stable.is_none() {
                w.push(format!(
                    "no stable periodic response of the {name} design was found in the range: it scores +∞"
                ));
            } else if !c.reached_to {
                w.push(format!(
                    "the {name} design's stable branches do not cover the whole speed range: its worst \
                     stable response may be larger than reported"
                ));
            }
        }
        w
    }
}
