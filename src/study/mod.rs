//! Studies: the engineer's questions (one run, speed sweeps, sensitivity, minimax
//! optimization) built on the simulation core. Every study is pure and deterministic:
//! it reports progress through a callback and stops when the cancel flag is raised.

pub mod csv;
pub mod monte_carlo;
pub mod optimize;
pub mod sensitivity;
pub mod stochastic;
pub mod sweep;

use std::sync::atomic::AtomicU64;
use std::sync::atomic::{AtomicBool, Ordering};

pub use optimize::OptimizeSpec;
pub use sensitivity::SensitivitySpec;
pub use sweep::SweepSpec;

use crate::error::StudyError;
use crate::spec::StudySpec;

/// Hooks the caller (CLI or service) gives a running study.
pub struct RunContext<'a> {
    /// Called with (done, total) simulations; may be called from several threads.
    pub progress: &'a (dyn Fn(u64, u64) + Sync),
    /// Raised by the caller to stop the study; checked between simulations and inside runs.
    pub cancel: &'a AtomicBool,
}

impl RunContext<'_> {
    pub fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    pub fn check(&self) -> Result<(), StudyError> {
        if self.is_cancelled() {
            Err(StudyError::Cancelled)
        } else {
            Ok(())
        }
    }
}

/// Counts finished simulations across threads and reports them.
pub(crate) struct Counter<'a> {
    done: AtomicU64,
    total: u64,
    ctx: &'a RunContext<'a>,
}

impl<'a> Counter<'a> {
    pub(crate) fn new(ctx: &'a RunContext<'a>, total: u64) -> Self {
        (ctx.progress)(0, total);
        Self {
            done: AtomicU64::new(0),
            total,
            ctx,
        }
    }

    pub(crate) fn tick(&self, n: u64) {
        let d = self.done.fetch_add(n, Ordering::Relaxed) + n;
        (self.ctx.progress)(d.min(self.total), self.total);
    }

    pub(crate) fn finish(&self) {
        (self.ctx.progress)(self.total, self.total);
    }
}

/// Run a validated study and return its result document.
pub fn run(spec: &StudySpec, ctx: &RunContext) -> Result<serde_json::Value, StudyError> {
    let value = match spec {
        StudySpec::Simulate(s) => {
            let counter = Counter::new(ctx, 1);
            let r = crate::simulate::run(s, ctx.cancel)?;
            counter.finish();
            serde_json::to_value(r)
        }
        StudySpec::Sweep(s) => serde_json::to_value(sweep::run(s, ctx)?),
        StudySpec::Sensitivity(s) => serde_json::to_value(sensitivity::run(s, ctx)?),
        StudySpec::Optimize(s) => serde_json::to_value(optimize::run(s, ctx)?),
        StudySpec::Stochastic(s) => serde_json::to_value(stochastic::run(s, ctx)?),
        StudySpec::StochasticOptimize(s) => serde_json::to_value(stochastic::optimize(s, ctx)?),
        StudySpec::MonteCarlo(s) => serde_json::to_value(monte_carlo::run(s, ctx)?),
    };
    let mut value = value.map_err(|e| StudyError::Numerical(format!("result encoding: {e}")))?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert("kind".into(), spec.kind().into());
    }
    Ok(value)
}

/// The example specs shipped under `examples/`, by name (file stem).
pub fn examples() -> Vec<(&'static str, serde_json::Value)> {
    EXAMPLES
        .iter()
        .map(|(name, text)| {
            (
                *name,
                serde_json::from_str(text).unwrap_or(serde_json::Value::Null),
            )
        })
        .collect()
}

macro_rules! example_files {
    ($($name:literal),* $(,)?) => {
        &[$(($name, include_str!(concat!("../../examples/", $name, ".json")))),*]
    };
}

/// Example specs; each must parse (tested).
const EXAMPLES: &[(&str, &str)] = example_files![
    "simulate-mcm-15mph",
    "simulate-scm-15mph",
    "fig-4.10-mcm-transient-sweep",
    "fig-5.11-scm-steady-state-sweep",
    "fig-6.2-6.8-sensitivity",
    "morris-screening",
    "table-6.1-group1-ps",
    "table-6.1-group2-rc",
    "table-6.1-group3-nm-multistart",
    "fig-7.3-stochastic-17mph",
    "fig-9.x-stochastic-rms-vs-speed",
    "sec-8.3-stochastic-minimax",
    "monte-carlo-17mph",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_example_spec_is_valid() {
        for (name, v) in examples() {
            StudySpec::from_value(v).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
}
