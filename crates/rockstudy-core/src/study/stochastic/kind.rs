//! The two stochastic kinds as [`Study`]s.

use crate::error::{StudyError, Validator};
use crate::params::{VehicleParams, VehiclePreset};
use crate::study::csv;
use crate::study::{RunContext, Study};

use super::{StochasticOptimizeResult, StochasticOptimizeSpec, StochasticResult, StochasticSpec};

impl Study for StochasticSpec {
    const KIND: &'static str = "stochastic";
    const PRESET: VehiclePreset = VehiclePreset::AppendixViii;
    type Output = StochasticResult;

    fn validate(&self, v: &mut Validator) {
        StochasticSpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        StochasticSpec::total_simulations(self)
    }

    fn size_field(&self) -> &'static str {
        "speeds_mph"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn whole(&self, ctx: &RunContext) -> Result<StochasticResult, StudyError> {
        super::run(self, ctx)
    }

    /// A speed range: one row per speed (nested probabilities and peak as dotted
    /// columns); one speed: the response PSD, one row per frequency.
    fn table(&self, result: &serde_json::Value) -> Option<String> {
        if self.speeds_mph.is_some() {
            csv::to_csv(result)
        } else {
            result
                .get("psd")
                .and_then(serde_json::Value::as_object)
                .map(csv::columns_to_csv)
        }
    }

    fn plots(&self) -> Vec<&'static str> {
        if self.speeds_mph.is_some() {
            vec!["rms_vs_speed"]
        } else {
            vec!["psd"]
        }
    }
}

impl Study for StochasticOptimizeSpec {
    const KIND: &'static str = "stochastic_optimize";
    const PRESET: VehiclePreset = VehiclePreset::AppendixViii;
    type Output = StochasticOptimizeResult;

    fn validate(&self, v: &mut Validator) {
        StochasticOptimizeSpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        StochasticOptimizeSpec::total_simulations(self)
    }

    fn size_field(&self) -> &'static str {
        "max_evaluations"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn whole(&self, ctx: &RunContext) -> Result<StochasticOptimizeResult, StudyError> {
        super::optimize(self, ctx)
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["psd_before_after", "history"]
    }
}
