//! `kind: "simulate"`: one time-domain run at one speed (the run itself is
//! [`crate::simulate`]).

use crate::error::{StudyError, Validator};
use crate::params::VehicleParams;
use crate::simulate::{self, SimulateResult, SimulateSpec};
use crate::study::{Counter, RunContext, Study};

impl Study for SimulateSpec {
    const KIND: &'static str = "simulate";
    type Output = SimulateResult;

    fn validate(&self, v: &mut Validator) {
        SimulateSpec::validate(self, v)
    }

    fn total_simulations(&self) -> u64 {
        1
    }

    fn size_field(&self) -> &'static str {
        "duration_s"
    }

    fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    fn whole(&self, ctx: &RunContext) -> Result<SimulateResult, StudyError> {
        let counter = Counter::new(ctx, 1);
        let r = simulate::run(self, ctx.cancel)?;
        counter.finish();
        Ok(r)
    }

    /// The time series (one column per channel); none when `time_series` is off.
    fn has_table(&self) -> bool {
        self.time_series
    }

    fn table(&self, result: &SimulateResult) -> Option<String> {
        if !self.has_table() {
            return None;
        }
        crate::study::csv::typed_columns(result.time_series.as_ref()?)
    }

    fn plots(&self) -> Vec<&'static str> {
        vec!["rock_angle", "wheel_loads"]
    }
}
