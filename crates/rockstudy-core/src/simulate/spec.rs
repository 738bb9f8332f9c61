//! The spec of one run (`kind: "simulate"`, and the run of every sweep point).

use serde::{Deserialize, Serialize};

use crate::error::Validator;
use crate::params::VehicleParams;
use crate::spec::{
    default_duration, default_true, CriteriaSpec, InitialCondition, ModelKind, SolverSpec,
    MAX_DURATION_S,
};
use crate::track::TrackSpec;

/// `kind: "simulate"` — one time-domain run at one speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SimulateSpec {
    #[serde(default)]
    pub model: ModelKind,
    #[schemars(range(min = 0.5, max = 150.0))]
    pub speed_mph: f64,
    #[serde(default = "default_duration")]
    #[schemars(range(min = 0.01, max = crate::spec::MAX_DURATION_S))]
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
