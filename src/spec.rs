//! Study specs: the one JSON document that drives both `rockstudy run SPEC.json` and
//! `POST /v1/studies`. Parsing turns raw JSON into a validated [`StudySpec`]
//! whose errors carry the JSON path of the offending field.

use serde::{Deserialize, Serialize};

use crate::error::{FieldError, SpecError, Validator};
use crate::params::VehicleParams;
use crate::study::monte_carlo::MonteCarloSpec;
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
    /// Classical fourth-order Runge–Kutta with a fixed step (the seed's method).
    #[default]
    Rk4,
    /// Dormand–Prince 5(4) with error control and event location of contact switches.
    Dopri5,
}

/// Solver options; echoed in every result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverSpec {
    pub method: Method,
    /// Fixed step of RK4 [s]; `None` = model default (MCM 0.0025 s as the seed, SCM 0.001 s).
    pub step_s: Option<f64>,
    /// Relative tolerance of the adaptive method.
    pub rtol: f64,
    /// Absolute tolerance of the adaptive method.
    pub atol: f64,
    /// Width of the friction regularization [in/s]: friction force = F · sat(v / width).
    pub friction_width_in_s: f64,
    /// Step of the returned time series [s] (the summary measures use every step).
    pub output_step_s: f64,
}

impl Default for SolverSpec {
    fn default() -> Self {
        Self {
            method: Method::Rk4,
            step_s: None,
            rtol: 1e-6,
            atol: 1e-8,
            friction_width_in_s: 0.05,
            output_step_s: 0.02,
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
    }

    /// The fixed step used for `model`.
    pub fn step_for(&self, model: ModelKind) -> f64 {
        self.step_s.unwrap_or(match model {
            ModelKind::Mcm => 0.0025,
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
}

impl Default for CriteriaSpec {
    fn default() -> Self {
        Self {
            max_roll_peak_to_peak_deg: 6.0,
            min_wheel_load_fraction: 0.10,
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
    }
}

/// State the run starts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialCondition {
    /// At rest in static equilibrium on level track.
    StaticEquilibrium,
    /// At rest with every spring unstrained, released under gravity at t = 0 — the seed's
    /// MCM start (App. II: all states zero, configuration 1).
    Unloaded,
}

impl InitialCondition {
    /// The default of each model: the seed's App. II start for the MCM, static equilibrium
    /// for the SCM (docs/MODEL.md § Initial conditions).
    pub fn default_for(model: ModelKind) -> Self {
        match model {
            ModelKind::Mcm => InitialCondition::Unloaded,
            ModelKind::Scm => InitialCondition::StaticEquilibrium,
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
        }
    }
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

    #[test]
    fn trailing_garbage_is_rejected() {
        assert!(StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15} x"#).is_err());
    }
}
