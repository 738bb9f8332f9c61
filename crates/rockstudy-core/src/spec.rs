//! The parts of a study spec every kind shares: the model, the solver, the criteria and
//! the start state. The study kinds themselves and the `kind` dispatch are in
//! [`crate::study`] (its `registry`); this module knows no study.

use serde::{Deserialize, Serialize};

use crate::error::Validator;

/// Which vehicle model a study runs.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Multiconfiguration model (ch. 4): 3–4 DOF per configuration, massless wheelsets.
    #[default]
    Mcm,
    /// Single configuration model (ch. 5): 9 DOF with bilinear contact springs.
    Scm,
}

impl ModelKind {
    /// The model's default RK4 step [s]: the largest converged to 1 % with the exact
    /// friction law (docs/MODEL.md §6); each model module owns its value.
    pub fn default_step_s(self) -> f64 {
        match self {
            ModelKind::Mcm => crate::mcm::DEFAULT_STEP_S,
            ModelKind::Scm => crate::scm::DEFAULT_STEP_S,
        }
    }
}

/// Time integration method.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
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
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum FrictionModel {
    /// Exact Coulomb friction: event-driven stick and slip (`stick_slip`).
    #[default]
    Coulomb,
    /// F₀ sat(v / `friction_width_in_s`): the regularized law, kept as the reference.
    Regularized,
}

/// Solver options; echoed in every result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SolverSpec {
    /// RK4 (fixed step, switching events located inside the step) or Dormand–Prince 5(4)
    /// with error control.
    pub method: Method,
    /// Friction law (default the exact Coulomb law).
    pub friction: FrictionModel,
    /// Fixed step of RK4 [s]; `None` = model default (MCM 0.005 s, SCM 0.001 s: the
    /// largest steps converged to 1 % with the exact friction law, docs/MODEL.md §6).
    #[schemars(range(min = 1e-6, max = 0.01))]
    pub step_s: Option<f64>,
    /// Relative tolerance of the adaptive method.
    #[schemars(range(min = 1e-12, max = 1e-2))]
    pub rtol: f64,
    /// Absolute tolerance of the adaptive method.
    #[schemars(range(min = 1e-14, max = 1e-2))]
    pub atol: f64,
    /// Width of the regularized friction law [in/s] (`friction: "regularized"` only).
    #[schemars(range(min = 1e-6, max = 10.0))]
    pub friction_width_in_s: f64,
    /// Step of the returned time series [s] (the summary measures use every step).
    #[schemars(range(min = 1e-4, max = 10.0))]
    pub output_step_s: f64,
    /// Check convergence with a second, coarser run (RK4 at twice the step, Dopri5 at ten
    /// times the tolerances) and report the difference in `numerics` (docs/MODEL.md §6).
    pub verify: bool,
    /// Largest relative difference of the roll measures between the two runs for
    /// `numerics.converged` (docs/MODEL.md §6).
    #[schemars(range(min = 1e-6, max = 1.0))]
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
        self.step_s.unwrap_or(model.default_step_s())
    }
}

/// Pass/fail thresholds of the run criteria check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct CriteriaSpec {
    /// Maximum allowed car body roll angle, peak to peak [deg] (AAR M-1001 ch. XI: 6°).
    #[schemars(range(min = 0.0, max = 90.0))]
    pub max_roll_peak_to_peak_deg: f64,
    /// Minimum allowed vertical wheel load as a fraction of static (AAR M-1001 ch. XI: 0.10).
    #[schemars(range(min = 0.0, max = 1.0))]
    pub min_wheel_load_fraction: f64,
    /// Settling time [s]: criteria and the headline measures are taken over t ≥ settle_s
    /// (docs/MODEL.md §7); the whole run's are reported under `whole_run`.
    #[schemars(range(min = 0.0, max = MAX_DURATION_S))]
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
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum InitialCondition {
    /// A named start (`"static_equilibrium"`, `"level_equilibrium"`, `"unloaded"`).
    Named(StartKind),
    /// An explicit state.
    State(StartState),
}

/// The named starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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

pub(crate) fn default_duration() -> f64 {
    15.0
}

pub(crate) fn default_true() -> bool {
    true
}

/// Upper bound of simulated seconds in one run, so no spec can ask for unbounded work.
pub const MAX_DURATION_S: f64 = 600.0;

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
