//! Studies: the engineer's questions (one run, speed sweeps, sensitivity, minimax
//! optimization) built on the simulation core. Every study is pure and deterministic:
//! it reports progress through a callback and stops when the cancel flag is raised.
//!
//! Each study kind is a *driver* that splits the work into batches of independent tasks,
//! runs them through an [`Executor`] (in process, or spread over a cluster) and assembles
//! the result from their outputs; see [`fanout`].

pub mod csv;
pub mod fanout;
pub mod fleet;
pub mod kind;
pub mod monte_carlo;
pub mod nonfinite;
pub mod optimize;
pub mod periodic;
pub mod registry;
pub mod sensitivity;
pub mod simulate;
pub mod sobol;
pub mod stochastic;
pub mod sweep;
mod welch;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

pub use fanout::{
    run_task, task_simulations, Executor, Interim, LocalExecutor, Task, TaskOutput, Variant,
};
pub use kind::Study;
pub use optimize::OptimizeSpec;
pub use registry::{output_schemas, StudySpec, ValidSpec, KINDS, MAX_SIMULATIONS};
pub use sensitivity::SensitivitySpec;
pub use sweep::SweepSpec;

use crate::error::StudyError;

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

/// Counts finished simulations across threads and reports them, in increasing order.
pub(crate) struct Counter<'a> {
    done: Mutex<u64>,
    total: u64,
    ctx: &'a RunContext<'a>,
}

impl<'a> Counter<'a> {
    pub(crate) fn new(ctx: &'a RunContext<'a>, total: u64) -> Self {
        (ctx.progress)(0, total);
        Self {
            done: Mutex::new(0),
            total,
            ctx,
        }
    }

    pub(crate) fn tick(&self, n: u64) {
        // Reporting under the lock keeps the reports in order when threads race.
        let mut done = fanout::lock(&self.done);
        *done += n;
        (self.ctx.progress)((*done).min(self.total), self.total);
    }

    pub(crate) fn finish(&self) {
        (self.ctx.progress)(self.total, self.total);
    }
}

/// Run a validated study in process and return its result document.
pub fn run(spec: &ValidSpec, ctx: &RunContext) -> Result<serde_json::Value, StudyError> {
    run_with(spec, ctx, &LocalExecutor { spec })
}

/// Run a validated study with its tasks executed by `exec`; the result is bit-for-bit the
/// one [`run`] returns, whatever executor runs the tasks.
pub fn run_with(
    spec: &ValidSpec,
    ctx: &RunContext,
    exec: &dyn Executor,
) -> Result<serde_json::Value, StudyError> {
    let mut value = fanout::drive(spec, ctx, exec)?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert("kind".into(), spec.kind().into());
        // The effective inputs (preset merged, every default filled), so a result read
        // on its own says what was computed and can be run again as it stands.
        let inputs = serde_json::to_value(&**spec)
            .map_err(|e| StudyError::Internal(format!("inputs encoding: {e}")))?;
        obj.insert("inputs".into(), inputs);
    }
    let warnings = spec.warnings(&value)?;
    if let (false, Some(obj)) = (warnings.is_empty(), value.as_object_mut()) {
        obj.insert("warnings".into(), warnings.into());
    }
    Ok(value)
}

/// A warning for a result whose numbers are not shown to be converged (the `numerics`
/// verdict of a run, or of a study's points or realizations), or `None`. The CLI prints it
/// on stderr; the dashboard shows the same verdict.
pub fn convergence_warning(result: &serde_json::Value) -> Option<String> {
    let n = result.get("numerics")?;
    if n.get("converged")?.as_bool()? {
        return None;
    }
    let pct = |v: &serde_json::Value| v.as_f64().map(|x| format!("{:.2} %", 100.0 * x));
    // A run: its own estimate, or why there is none.
    if let Some(est) = n.get("error_estimate") {
        return Some(match pct(est) {
            Some(e) => format!(
                "not shown to be converged: error estimate {e} against {} (tolerance {})",
                n.pointer("/check/reference")
                    .and_then(|v| v.as_str())
                    .unwrap_or("the check run"),
                pct(&n["convergence_tol"]).unwrap_or_default()
            ),
            None => match n.get("check_error").and_then(|v| v.as_str()) {
                Some(msg) => format!("not shown to be converged: the check run failed ({msg})"),
                None => "not checked for convergence (solver.verify is false)".to_string(),
            },
        });
    }
    // A study: how many points (or realizations) and where.
    if let (Some(bad), Some(all)) = (n.get("not_converged"), n.get("points")) {
        let speeds: Vec<String> = n["not_converged_speeds_mph"]
            .as_array()
            .map(|a| a.iter().map(|v| v.to_string()).collect())
            .unwrap_or_default();
        return Some(format!(
            "not shown to be converged: {bad} of {all} points (at {} mph); largest error \
             estimate {}",
            speeds.join(", "),
            pct(&n["max_error_estimate"]).unwrap_or_else(|| "not checked".into())
        ));
    }
    if let Some(ok) = n.get("realizations_converged") {
        return Some(format!(
            "not shown to be converged: {ok} of {} realizations checked and converged; \
             largest error estimate {}",
            result["realizations"],
            pct(&n["max_error_estimate"]).unwrap_or_else(|| "not checked".into())
        ));
    }
    Some("not shown to be converged".to_string())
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
        &[$(($name, include_str!(concat!("../../../../examples/", $name, ".json")))),*]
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
    "periodic-response-scm",
    "fleet-wedge-wear",
    "fleet-rare-event",
    "sobol-morris-check",
    "optimize-fleet-exceedance",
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
