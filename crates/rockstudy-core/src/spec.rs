//! Study specs: the one JSON document that drives both `rockstudy run SPEC.json` and
//! `POST /v1/studies`. Parsing turns raw JSON into a validated [`StudySpec`]
//! whose errors carry the JSON path of the offending field.

use serde::{Deserialize, Serialize};

use crate::error::{FieldError, SpecError, Validator};
use crate::params::{VehicleParams, VehiclePreset};
use crate::study::monte_carlo::MonteCarloSpec;
use crate::study::periodic::PeriodicSpec;
use crate::study::stochastic::{StochasticOptimizeSpec, StochasticSpec};
use crate::study::{OptimizeSpec, SensitivitySpec, SweepSpec};
use crate::track::TrackSpec;

/// Which vehicle model a study runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Multiconfiguration model (ch. 4): 3–4 DOF per configuration, massless wheelsets.
    #[default]
    Mcm,
    /// Single configuration model (ch. 5): 9 DOF with bilinear contact springs.
    Scm,
}

/// Time integration method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Classical fourth-order Runge–Kutta with a fixed step (the seed's method); switching
    /// events (contacts, stick–slip) are located inside the step.
    #[default]
    Rk4,
    /// Dormand–Prince 5(4) with error control and event location of contact switches.
    Dopri5,
}

/// Friction law of the suspension and stabilizer friction elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FrictionModel {
    /// Exact Coulomb friction: event-driven stick and slip (`stick_slip`).
    #[default]
    Coulomb,
    /// F₀ sat(v / `friction_width_in_s`): the regularized law, kept as the reference.
    Regularized,
}

/// Solver options; echoed in every result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverSpec {
    pub method: Method,
    /// Friction law (default the exact Coulomb law).
    pub friction: FrictionModel,
    /// Fixed step of RK4 [s]; `None` = model default (MCM 0.005 s, SCM 0.001 s: the
    /// largest steps converged to 1 % with the exact friction law, docs/MODEL.md §6).
    pub step_s: Option<f64>,
    /// Relative tolerance of the adaptive method.
    pub rtol: f64,
    /// Absolute tolerance of the adaptive method.
    pub atol: f64,
    /// Width of the regularized friction law [in/s] (`friction: "regularized"` only).
    pub friction_width_in_s: f64,
    /// Step of the returned time series [s] (the summary measures use every step).
    pub output_step_s: f64,
    /// Check convergence with a second, coarser run (RK4 at twice the step, Dopri5 at ten
    /// times the tolerances) and report the difference in `numerics` (docs/MODEL.md §6).
    pub verify: bool,
    /// Largest relative difference of the roll measures between the two runs for
    /// `numerics.converged` (docs/MODEL.md §6).
    pub convergence_tol: f64,
}

impl Default for SolverSpec {
    fn default() -> Self {
        Self {
            method: Method::Rk4,
            friction: FrictionModel::Coulomb,
            step_s: None,
            rtol: 1e-6,
            atol: 1e-8,
            friction_width_in_s: 0.05,
            output_step_s: 0.02,
            verify: true,
            convergence_tol: 0.01,
        }
    }
}

impl SolverSpec {
    pub fn validate(&self, v: &mut Validator) {
        if let Some(h) = self.step_s {
            v.range("step_s", h, 1e-6, 0.01);
        }
        v.range("rtol", self.rtol, 1e-12, 1e-2);
        v.range("atol", self.atol, 1e-14, 1e-2);
        v.range("friction_width_in_s", self.friction_width_in_s, 1e-6, 10.0);
        v.range("output_step_s", self.output_step_s, 1e-4, 10.0);
        v.range("convergence_tol", self.convergence_tol, 1e-6, 1.0);
    }

    /// The fixed step used for `model`.
    pub fn step_for(&self, model: ModelKind) -> f64 {
        self.step_s.unwrap_or(match model {
            ModelKind::Mcm => 0.005,
            ModelKind::Scm => 0.001,
        })
    }
}

/// Pass/fail thresholds of the run criteria check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CriteriaSpec {
    /// Maximum allowed car body roll angle, peak to peak [deg] (AAR M-1001 ch. XI: 6°).
    pub max_roll_peak_to_peak_deg: f64,
    /// Minimum allowed vertical wheel load as a fraction of static (AAR M-1001 ch. XI: 0.10).
    pub min_wheel_load_fraction: f64,
    /// Settling time [s]: criteria and the headline measures are taken over t ≥ settle_s
    /// (docs/MODEL.md §7); the whole run's are reported under `whole_run`.
    pub settle_s: f64,
}

/// Default settling time [s] (docs/MODEL.md §7).
pub const DEFAULT_SETTLE_S: f64 = 5.0;

impl Default for CriteriaSpec {
    fn default() -> Self {
        Self {
            max_roll_peak_to_peak_deg: 6.0,
            min_wheel_load_fraction: 0.10,
            settle_s: DEFAULT_SETTLE_S,
        }
    }
}

impl CriteriaSpec {
    pub fn validate(&self, v: &mut Validator) {
        v.range(
            "max_roll_peak_to_peak_deg",
            self.max_roll_peak_to_peak_deg,
            0.0,
            90.0,
        );
        v.range(
            "min_wheel_load_fraction",
            self.min_wheel_load_fraction,
            0.0,
            1.0,
        );
        v.range("settle_s", self.settle_s, 0.0, MAX_DURATION_S);
    }
}

/// State the run starts from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum InitialCondition {
    /// A named start (`"static_equilibrium"`, `"level_equilibrium"`, `"unloaded"`).
    Named(StartKind),
    /// An explicit state.
    State(StartState),
}

/// The named starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StartKind {
    /// Static equilibrium on the rails as they are at t = 0, moving with them: every
    /// spring at its static deflection and at rest relative to its ends (the default).
    StaticEquilibrium,
    /// Static equilibrium on level track, at rest (ignores the rail input at t = 0, so the
    /// run begins with the rail step of the input at t = 0).
    LevelEquilibrium,
    /// At rest with every spring unstrained, released under gravity at t = 0 — the seed's
    /// MCM start (App. II: all states zero, configuration 1).
    Unloaded,
}

/// An explicit start state: coordinates and velocities of the model (MCM
/// [Z_c, Y_c, θ_c, Z_t, Y_t, θ_t], SCM the nine of `scm`), and the MCM's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartState {
    /// Coordinates [in, rad].
    pub x: Vec<f64>,
    /// Velocities [in/s, rad/s]; zero if absent.
    #[serde(default)]
    pub v: Vec<f64>,
    /// MCM configuration label (`"1"`, `"2a"`, …); default `"1"`.
    #[serde(default)]
    pub configuration: Option<String>,
}

impl InitialCondition {
    pub const STATIC: InitialCondition = InitialCondition::Named(StartKind::StaticEquilibrium);
    pub const UNLOADED: InitialCondition = InitialCondition::Named(StartKind::Unloaded);

    /// The default of each model: static equilibrium consistent with the track for both
    /// (docs/MODEL.md §6; `"unloaded"` reproduces the seed's MCM transients).
    pub fn default_for(_model: ModelKind) -> Self {
        InitialCondition::STATIC
    }

    /// Check an explicit state against the model's coordinates.
    pub fn validate(&self, model: ModelKind, v: &mut Validator) {
        let InitialCondition::State(s) = self else {
            return;
        };
        let n = match model {
            ModelKind::Mcm => 6,
            ModelKind::Scm => 9,
        };
        if s.x.len() != n {
            v.error(
                "x",
                format!(
                    "must have {n} coordinates for the {model:?} model, got {}",
                    s.x.len()
                ),
            );
        }
        if !s.v.is_empty() && s.v.len() != n {
            v.error(
                "v",
                format!("must be empty or have {n} velocities, got {}", s.v.len()),
            );
        }
        for (name, vals) in [("x", &s.x), ("v", &s.v)] {
            if let Some(i) = vals.iter().position(|x| !x.is_finite() || x.abs() > 1e3) {
                v.error(
                    &format!("{name}[{i}]"),
                    format!(
                        "must be a finite number between -1000 and 1000, got {}",
                        vals[i]
                    ),
                );
            }
        }
        match (&s.configuration, model) {
            (Some(label), ModelKind::Mcm) => {
                if crate::config::index_of(label).is_none() {
                    v.error(
                        "configuration",
                        format!(
                            "unknown configuration `{label}`; one of {}",
                            crate::config::labels().join(", ")
                        ),
                    );
                }
            }
            (Some(_), ModelKind::Scm) => {
                v.error("configuration", "only the MCM has configurations");
            }
            (None, _) => {}
        }
    }
}

impl<'de> Deserialize<'de> for InitialCondition {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = serde_json::Value::deserialize(d)?;
        match v {
            serde_json::Value::String(s) => serde_json::from_value(serde_json::Value::String(s))
                .map(InitialCondition::Named)
                .map_err(|_| {
                    D::Error::custom(
                        "unknown start; one of static_equilibrium, level_equilibrium, unloaded, \
                         or an object {x, v, configuration}",
                    )
                }),
            serde_json::Value::Object(_) => serde_json::from_value(v)
                .map(InitialCondition::State)
                .map_err(D::Error::custom),
            other => Err(D::Error::custom(format!(
                "must be one of static_equilibrium, level_equilibrium, unloaded, or an object \
                 {{x, v, configuration}}; got {other}"
            ))),
        }
    }
}

/// `kind: "simulate"` — one time-domain run at one speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulateSpec {
    #[serde(default)]
    pub model: ModelKind,
    pub speed_mph: f64,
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
    /// Start state; default per model (see [`InitialCondition::default_for`]).
    #[serde(default)]
    pub initial: Option<InitialCondition>,
    /// Return the time series (default true); sweeps turn it off for their runs.
    #[serde(default = "default_true")]
    pub time_series: bool,
}

pub(crate) fn default_duration() -> f64 {
    15.0
}

fn default_true() -> bool {
    true
}

/// Upper bound of simulated seconds in one run, so no spec can ask for unbounded work.
pub const MAX_DURATION_S: f64 = 600.0;

impl SimulateSpec {
    pub fn validate(&self, v: &mut Validator) {
        v.range("speed_mph", self.speed_mph, 0.5, 150.0);
        v.range("duration_s", self.duration_s, 0.01, MAX_DURATION_S);
        v.nested("vehicle", |v| self.vehicle.validate(v));
        v.nested("track", |v| self.track.validate(v));
        v.nested("solver", |v| self.solver.validate(v));
        v.nested("criteria", |v| self.criteria.validate(v));
        if let Some(init) = &self.initial {
            v.nested("initial", |v| init.validate(self.model, v));
        }
        if self.time_series
            && self.solver.output_step_s.is_finite()
            && self.solver.output_step_s > 0.0
        {
            let n = self.duration_s / self.solver.output_step_s;
            if n > 200_000.0 {
                v.error(
                    "solver.output_step_s",
                    format!(
                        "time series would have {n:.0} points; at most 200000 (raise output_step_s)"
                    ),
                );
            }
        }
    }
}

/// A study: tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StudySpec {
    Simulate(SimulateSpec),
    Sweep(SweepSpec),
    Sensitivity(SensitivitySpec),
    Optimize(OptimizeSpec),
    Stochastic(StochasticSpec),
    StochasticOptimize(StochasticOptimizeSpec),
    MonteCarlo(MonteCarloSpec),
    PeriodicResponse(PeriodicSpec),
}

/// Kinds a spec may name.
pub const KINDS: &[&str] = &[
    "simulate",
    "sweep",
    "sensitivity",
    "optimize",
    "stochastic",
    "stochastic_optimize",
    "monte_carlo",
    "periodic_response",
];

/// Upper bound of simulations in one study (each at most [`MAX_DURATION_S`]).
pub const MAX_SIMULATIONS: u64 = 2_000_000;

impl StudySpec {
    /// Parse and validate a JSON document.
    pub fn from_json_str(s: &str) -> Result<Self, SpecError> {
        let value: serde_json::Value = serde_json::from_str(s).map_err(|e| {
            SpecError::Malformed(vec![FieldError::new("", format!("invalid JSON: {e}"))])
        })?;
        Self::from_value(value)
    }

    /// Parse and validate an already decoded JSON value.
    pub fn from_value(value: serde_json::Value) -> Result<Self, SpecError> {
        let spec = Self::parse(value)?;
        spec.validate()?;
        Ok(spec)
    }

    /// Decode without range validation. The `kind` tag is dispatched by hand so that
    /// errors inside the variant keep their JSON path (serde's internally tagged enums
    /// buffer the content and lose it).
    pub fn parse(value: serde_json::Value) -> Result<Self, SpecError> {
        let malformed =
            |field: &str, msg: String| SpecError::Malformed(vec![FieldError::new(field, msg)]);
        let serde_json::Value::Object(mut obj) = value else {
            return Err(malformed(
                "kind",
                format!(
                    "a study spec must be a JSON object with a `kind` (one of {})",
                    KINDS.join(", ")
                ),
            ));
        };
        let kind = match obj.remove("kind") {
            Some(serde_json::Value::String(k)) => k,
            Some(other) => {
                return Err(malformed(
                    "kind",
                    format!("must be a string, one of {}; got {other}", KINDS.join(", ")),
                ))
            }
            None => {
                return Err(malformed(
                    "kind",
                    format!("missing field `kind`; one of {}", KINDS.join(", ")),
                ))
            }
        };
        if KINDS.contains(&kind.as_str()) {
            apply_vehicle_preset(&mut obj, &kind)?;
        }
        let rest = serde_json::Value::Object(obj);
        fn de<T: serde::de::DeserializeOwned>(v: serde_json::Value) -> Result<T, SpecError> {
            serde_path_to_error::deserialize(v).map_err(path_error)
        }
        Ok(match kind.as_str() {
            "simulate" => StudySpec::Simulate(de(rest)?),
            "sweep" => StudySpec::Sweep(de(rest)?),
            "sensitivity" => StudySpec::Sensitivity(de(rest)?),
            "optimize" => StudySpec::Optimize(de(rest)?),
            "stochastic" => StudySpec::Stochastic(de(rest)?),
            "stochastic_optimize" => StudySpec::StochasticOptimize(de(rest)?),
            "monte_carlo" => StudySpec::MonteCarlo(de(rest)?),
            "periodic_response" => StudySpec::PeriodicResponse(de(rest)?),
            other => {
                return Err(malformed(
                    "kind",
                    format!(
                        "unknown kind `{other}`; kind must be one of {}",
                        KINDS.join(", ")
                    ),
                ))
            }
        })
    }

    /// The `kind` tag.
    pub fn kind(&self) -> &'static str {
        match self {
            StudySpec::Simulate(_) => "simulate",
            StudySpec::Sweep(_) => "sweep",
            StudySpec::Sensitivity(_) => "sensitivity",
            StudySpec::Optimize(_) => "optimize",
            StudySpec::Stochastic(_) => "stochastic",
            StudySpec::StochasticOptimize(_) => "stochastic_optimize",
            StudySpec::MonteCarlo(_) => "monte_carlo",
            StudySpec::PeriodicResponse(_) => "periodic_response",
        }
    }

    /// Check every value; all violations are reported at once.
    pub fn validate(&self) -> Result<(), SpecError> {
        let mut v = Validator::new();
        match self {
            StudySpec::Simulate(s) => s.validate(&mut v),
            StudySpec::Sweep(s) => s.validate(&mut v),
            StudySpec::Sensitivity(s) => s.validate(&mut v),
            StudySpec::Optimize(s) => s.validate(&mut v),
            StudySpec::Stochastic(s) => s.validate(&mut v),
            StudySpec::StochasticOptimize(s) => s.validate(&mut v),
            StudySpec::MonteCarlo(s) => s.validate(&mut v),
            StudySpec::PeriodicResponse(s) => s.validate(&mut v),
        }
        if v.is_empty_so_far() {
            let n = self.total_simulations();
            if n > MAX_SIMULATIONS {
                v.error(
                    "",
                    format!("study needs {n} simulations; at most {MAX_SIMULATIONS} are allowed"),
                );
            }
        }
        v.finish()
    }

    /// Number of simulations the study runs (the `total` of its progress).
    pub fn total_simulations(&self) -> u64 {
        match self {
            StudySpec::Simulate(_) => 1,
            StudySpec::Sweep(s) => s.total_simulations(),
            StudySpec::Sensitivity(s) => s.total_simulations(),
            StudySpec::Optimize(s) => s.total_simulations(),
            StudySpec::Stochastic(s) => s.total_simulations(),
            StudySpec::StochasticOptimize(s) => s.total_simulations(),
            StudySpec::MonteCarlo(s) => s.total_simulations(),
            StudySpec::PeriodicResponse(s) => s.total_simulations(),
        }
    }
}

/// The vehicle preset a kind starts from when the spec names none: the seed's stochastic
/// chapters 7–8 analyse the App. VIII listing's car, its deterministic chapters 4–6 the
/// Table IV.1 car (docs/MODEL.md §2.1).
pub fn default_vehicle_preset(kind: &str) -> VehiclePreset {
    match kind {
        "stochastic" | "stochastic_optimize" | "monte_carlo" => VehiclePreset::AppendixViii,
        _ => VehiclePreset::AppendixIv,
    }
}

/// Take `vehicle_preset` out of a spec object and put the preset's parameters under its
/// `vehicle` object (whose fields win). A `vehicle` that is not an object is left for serde
/// to report. The stored spec is the document as submitted, so it keeps `vehicle_preset`;
/// the parsed spec carries the merged parameters in full.
fn apply_vehicle_preset(
    obj: &mut serde_json::Map<String, serde_json::Value>,
    kind: &str,
) -> Result<(), SpecError> {
    let malformed =
        |msg: String| SpecError::Malformed(vec![FieldError::new("vehicle_preset", msg)]);
    let names = VehiclePreset::NAMES.join(", ");
    let preset = match obj.remove("vehicle_preset") {
        None => default_vehicle_preset(kind),
        Some(serde_json::Value::String(name)) => VehiclePreset::from_name(&name)
            .ok_or_else(|| malformed(format!("unknown preset `{name}`; one of {names}")))?,
        Some(other) => {
            return Err(malformed(format!(
                "must be a string, one of {names}; got {other}"
            )))
        }
    };
    let serde_json::Value::Object(mut merged) = serde_json::to_value(preset.params())
        .map_err(|e| malformed(format!("preset `{}`: {e}", preset.name())))?
    else {
        return Err(malformed(format!(
            "preset `{}` is not an object",
            preset.name()
        )));
    };
    match obj.remove("vehicle") {
        Some(serde_json::Value::Object(given)) => {
            merged.extend(given);
            obj.insert("vehicle".into(), serde_json::Value::Object(merged));
        }
        Some(other) => {
            obj.insert("vehicle".into(), other);
        }
        None => {
            obj.insert("vehicle".into(), serde_json::Value::Object(merged));
        }
    }
    Ok(())
}

fn path_error(e: serde_path_to_error::Error<serde_json::Error>) -> SpecError {
    let path = e.path().to_string();
    let path = if path == "." { String::new() } else { path };
    let inner = e.into_inner();
    let mut msg = inner.to_string();
    // serde_json appends " at line L column C"; keep it only for syntax errors.
    if !inner.is_syntax() && !inner.is_eof() {
        if let Some(i) = msg.rfind(" at line ") {
            msg.truncate(i);
        }
    }
    if inner.is_syntax() || inner.is_eof() {
        msg = format!("invalid JSON: {msg}");
    }
    let named = msg
        .strip_prefix("unknown field `")
        .or_else(|| msg.strip_prefix("missing field `"))
        .and_then(|r| r.split('`').next());
    let field = match named {
        Some(name) if path.is_empty() => name.to_string(),
        Some(name) if path == name || path.ends_with(&format!(".{name}")) => path,
        Some(name) => format!("{path}.{name}"),
        None => path,
    };
    SpecError::Malformed(vec![FieldError::new(field, msg)])
}

impl<'de> Deserialize<'de> for StudySpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = serde_json::Value::deserialize(d)?;
        StudySpec::parse(v).map_err(serde::de::Error::custom)
    }
}

/// Deserialize `T` (a struct) only from a JSON object, `expected` naming the form in
/// the error. serde's derived struct impls also accept a sequence, reading
/// `[10, 11, 12]` by position as the fields; where the contract says object, an array
/// must be refused (the error names the field through the caller's path).
pub fn object_only<'de, D, T>(d: D, expected: &'static str) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    struct V<T>(std::marker::PhantomData<T>, &'static str);
    impl<'de, T: Deserialize<'de>> serde::de::Visitor<'de> for V<T> {
        type Value = T;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str(self.1)
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<T, A::Error> {
            T::deserialize(serde::de::value::MapAccessDeserializer::new(map))
        }
    }
    d.deserialize_map(V(std::marker::PhantomData, expected))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minimal_simulate_spec_parses_with_defaults() {
        let s = StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15}"#).unwrap();
        match s {
            StudySpec::Simulate(s) => {
                assert_eq!(s.model, ModelKind::Mcm);
                assert_eq!(s.duration_s, 15.0);
                assert_eq!(s.vehicle, VehicleParams::default());
            }
            _ => panic!(),
        }
    }

    #[test]
    fn a_negative_mass_names_the_field() {
        let e =
            StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15,"vehicle":{"m_c":-5}}"#)
                .unwrap_err();
        assert_eq!(e.fields()[0].field, "vehicle.m_c");
    }

    #[test]
    fn an_unknown_nested_field_names_its_path() {
        let e =
            StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15,"vehicle":{"mass":5}}"#)
                .unwrap_err();
        assert_eq!(e.fields()[0].field, "vehicle.mass", "{e}");
    }

    #[test]
    fn a_wrong_type_names_the_field() {
        let e = StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":"fast"}"#).unwrap_err();
        assert_eq!(e.fields()[0].field, "speed_mph", "{e}");
    }

    #[test]
    fn an_unknown_kind_is_rejected_listing_the_kinds() {
        let e = StudySpec::from_json_str(r#"{"kind":"teleport"}"#).unwrap_err();
        assert_eq!(e.fields()[0].field, "kind");
        assert!(e.fields()[0].message.contains("simulate"), "{e}");
    }

    fn vehicle_of(s: &StudySpec) -> VehicleParams {
        match s {
            StudySpec::Simulate(s) => s.vehicle.clone(),
            StudySpec::Sweep(s) => s.vehicle.clone(),
            StudySpec::Sensitivity(s) => s.vehicle.clone(),
            StudySpec::Optimize(s) => s.vehicle.clone(),
            StudySpec::Stochastic(s) => s.vehicle.clone(),
            StudySpec::StochasticOptimize(s) => s.vehicle.clone(),
            StudySpec::MonteCarlo(s) => s.vehicle.clone(),
            StudySpec::PeriodicResponse(s) => s.vehicle.clone(),
        }
    }

    #[test]
    fn each_kind_starts_from_its_preset_and_vehicle_fields_override_it() {
        let viii = VehicleParams::appendix_viii();
        for (spec, want) in [
            (
                r#"{"kind":"simulate","speed_mph":15}"#,
                VehicleParams::default(),
            ),
            (r#"{"kind":"sweep"}"#, VehicleParams::default()),
            (r#"{"kind":"stochastic","speed_mph":17}"#, viii.clone()),
            (r#"{"kind":"stochastic_optimize"}"#, viii.clone()),
            (r#"{"kind":"monte_carlo"}"#, viii.clone()),
            (
                r#"{"kind":"simulate","speed_mph":15,"vehicle_preset":"appendix_viii"}"#,
                viii.clone(),
            ),
            (
                r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_iv"}"#,
                VehicleParams::default(),
            ),
            (
                r#"{"kind":"monte_carlo","vehicle_preset":"appendix_viii","vehicle":{"c_c":0,"f_c":0}}"#,
                VehicleParams {
                    c_c: 0.0,
                    f_c: 0.0,
                    ..viii.clone()
                },
            ),
        ] {
            let s = StudySpec::from_json_str(spec).unwrap_or_else(|e| panic!("{spec}: {e}"));
            assert_eq!(vehicle_of(&s), want, "{spec}");
        }
    }

    #[test]
    fn the_parsed_spec_reproduces_itself_whatever_the_default_preset() {
        // The parsed spec holds the merged vehicle in full, so its serialization parses
        // back to the same spec under either default.
        let s = StudySpec::from_json_str(
            r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_iv","vehicle":{"k":30000}}"#,
        )
        .unwrap();
        let again = StudySpec::from_value(serde_json::to_value(&s).unwrap()).unwrap();
        assert_eq!(s, again);
    }

    #[test]
    fn an_unknown_or_mistyped_preset_names_the_field() {
        for spec in [
            r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_ix"}"#,
            r#"{"kind":"simulate","speed_mph":15,"vehicle_preset":4}"#,
        ] {
            let e = StudySpec::from_json_str(spec).unwrap_err();
            assert_eq!(e.fields()[0].field, "vehicle_preset", "{e}");
            assert!(e.fields()[0].message.contains("appendix_viii"), "{e}");
        }
        // A preset does not hide an unknown vehicle field.
        let e = StudySpec::from_json_str(
            r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_viii","vehicle":{"mass":1}}"#,
        )
        .unwrap_err();
        assert_eq!(e.fields()[0].field, "vehicle.mass", "{e}");
    }

    #[test]
    fn trailing_garbage_is_rejected() {
        assert!(StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15} x"#).is_err());
    }
}
