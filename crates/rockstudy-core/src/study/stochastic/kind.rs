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
    fn table(&self, result: &StochasticResult) -> Option<String> {
        if self.speeds_mph.is_some() {
            csv::typed_rows(result.points.as_deref()?)
        } else {
            csv::typed_columns(result.psd.as_ref()?)
        }
    }

    /// Speeds where the Gaussian closure is outside its range: the response spends more
    /// than 5 % of the time with a wheel lifted, a state the equivalent linear system
    /// cannot represent (docs/MODEL.md §11–12: the Monte Carlo ratio drifts from 1 there).
    fn warnings(&self, result: &StochasticResult) -> Vec<String> {
        let points = result.points.iter().flatten().chain(result.single.as_ref());
        points
            .filter(|p| p.probability.wheel_lift > 0.05)
            .map(|p| {
                format!(
                    "at {} mph P(wheel lift) = {:.2} (RMS θc {:.2}°): the statistical \
                     linearization is outside its range; check it with a monte_carlo study",
                    p.speed_mph, p.probability.wheel_lift, p.rms_rock_angle_deg
                )
            })
            .collect()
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

    /// One row per evaluation of the search.
    fn table(&self, result: &StochasticOptimizeResult) -> Option<String> {
        csv::typed_rows(&result.history)
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["psd_before_after", "history"]
    }

    fn warnings(&self, result: &StochasticOptimizeResult) -> Vec<String> {
        let vars: Vec<(String, [f64; 2])> =
            self.design.iter().map(|(k, v)| (k.clone(), *v)).collect();
        crate::study::kind::bound_warnings(&vars, &result.best.params)
    }
}
