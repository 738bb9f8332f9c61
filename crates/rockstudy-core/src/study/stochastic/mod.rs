//! Stochastic studies (ch. 7–8): the SCM under random + periodic track irregularities by
//! statistical linearization — RMS and response PSD at one speed or RMS vs speed
//! (`stochastic`), and minimax of the rocking PSD peak over design variables
//! (`stochastic_optimize`, §8.3).
//!
//! `spec` holds the inputs, `peak` the exact peak of the rocking PSD, `run` the
//! `stochastic` study and `optimize` the `stochastic_optimize` one.

mod kind;
mod optimize;
mod peak;
mod run;
mod spec;
#[cfg(test)]
mod tests;

pub(crate) use optimize::default_speed;
pub use optimize::{optimize, StochasticOptimizeResult, StochasticOptimizeSpec};
pub use peak::{rocking_peak, InEveryConvention, PsdPeak};
pub use run::{exceedance, run, Probabilities, Psd, StochasticPoint, StochasticResult};
pub(crate) use spec::scm;
pub use spec::{FrequencyGrid, Spacing, StochasticSpec, TrackPsdSpec};
