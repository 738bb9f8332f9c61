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
    fn warnings(&self, result: &serde_json::Value) -> Vec<String> {
        let single = result.get("speed_mph").map(|_| result);
        let points: Vec<&serde_json::Value> = match result.get("points").and_then(|p| p.as_array())
        {
            Some(p) => p.iter().collect(),
            None => single.into_iter().collect(),
        };
        points
            .into_iter()
            .filter_map(|p| {
                let lift = p.pointer("/probability/wheel_lift")?.as_f64()?;
                let speed = p.get("speed_mph")?.as_f64()?;
                let rms = p
                    .get("rms_rock_angle_deg")
                    .and_then(|x| x.as_f64())
                    .unwrap_or(f64::NAN);
                (lift > 0.05).then(|| {
                    format!(
                        "at {speed} mph P(wheel lift) = {lift:.2} (RMS θc {rms:.2}°): the \
                         statistical linearization is outside its range; check it with a \
                         monte_carlo study"
                    )
                })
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

    fn warnings(&self, result: &serde_json::Value) -> Vec<String> {
        let vars: Vec<(String, [f64; 2])> =
            self.design.iter().map(|(k, v)| (k.clone(), *v)).collect();
        crate::study::kind::bound_warnings(&vars, result)
    }
}
