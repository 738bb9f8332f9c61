//! Derivative-free bounded minimizers for minimax suspension optimization.
//!
//! The objective of a minimax study is the maximum, over a speed range, of a rocking
//! measure: non-smooth, slightly noisy and expensive (one evaluation is dozens of
//! simulations). The methods here therefore use no derivatives, count every evaluation,
//! hand the caller *batches* of independent trial points (so it can evaluate them in
//! parallel) and never re-evaluate a point they have already seen in the same start.
//!
//! All methods work in normalized coordinates `u ∈ [0, 1]^n`, `x = lo + u·(hi − lo)`, and
//! project every trial point into the box, so bounds are hard: the objective never sees a
//! point outside them. Variables with `lo == hi` are held fixed and are not searched.
//! Non-finite objective values are treated as `+∞`.
//!
//! Everything is deterministic: the random starts come from the crate's seeded SplitMix64
//! (`crate::rng`) and ties are broken by order.
//!
//! Layout: one file per method (`pattern_search`, `rotating_coordinates`, `nelder_mead`);
//! what they share is `types` (the public options and results), `space` (the normalized
//! box) and `run` (one start's evaluation bookkeeping and the restart loop).

mod nelder_mead;
mod pattern_search;
mod rotating_coordinates;
mod run;
mod space;
#[cfg(test)]
mod tests;
mod types;

use std::collections::HashMap;

pub use types::{
    Aborted, Evaluation, InputProblem, OptMethod, OptOptions, OptResult, StartResult, StopReason,
};

use nelder_mead::nelder_mead;
use pattern_search::pattern_search;
use rotating_coordinates::rotating_coordinates;
use run::{with_restarts, BatchFn, Halt, Run};
use space::{Settings, Space};

/// Lists what is wrong with the inputs of [`minimize`] (empty when they are valid).
///
/// [`minimize`] itself never panics on bad input; it repairs it as documented there. Call
/// this first to reject such input instead.
pub fn check_problem(
    bounds: &[(f64, f64)],
    x0: &[f64],
    starts: usize,
    opts: &OptOptions,
) -> Vec<InputProblem> {
    let mut problems = Vec::new();
    let mut push = |field: String, message: String| problems.push(InputProblem { field, message });
    for (i, &(lo, hi)) in bounds.iter().enumerate() {
        if !(lo.is_finite() && hi.is_finite()) {
            push(format!("bounds[{i}]"), "bounds must be finite".into());
        } else if lo > hi {
            push(
                format!("bounds[{i}]"),
                format!("lower bound {lo} exceeds upper bound {hi}"),
            );
        }
    }
    if x0.len() != bounds.len() {
        push(
            "x0".into(),
            format!("has {} values for {} bounds", x0.len(), bounds.len()),
        );
    }
    if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
        push(format!("x0[{i}]"), "must be finite".into());
    }
    if starts == 0 {
        push("starts".into(), "must be at least 1".into());
    }
    if opts.max_evaluations == 0 {
        push(
            "options.max_evaluations".into(),
            "must be at least 1".into(),
        );
    }
    if !(opts.initial_step > 0.0 && opts.initial_step <= 1.0) {
        push(
            "options.initial_step".into(),
            "must be in (0, 1] (a fraction of each range)".into(),
        );
    }
    if !(opts.tolerance > 0.0 && opts.tolerance.is_finite()) {
        push(
            "options.tolerance".into(),
            "must be positive and finite".into(),
        );
    } else if opts.tolerance > opts.initial_step {
        push(
            "options.tolerance".into(),
            "exceeds the initial step, so nothing would be searched".into(),
        );
    }
    problems
}

/// Minimizes `f` over the box `bounds` with `method`, from `x0` and `starts − 1` random
/// starts; returns the best point found, or the first error `f` returns.
///
/// `f` receives a batch of points (in the caller's coordinates, always inside the bounds)
/// and must return one value per point; the points of a batch are independent, so `f` may
/// evaluate them in parallel. Returning `Err` aborts the minimization at once and the
/// error is returned (this is also the way to cancel); use [`minimize_with_partial`] to
/// keep what was evaluated before.
///
/// Start 0 is `x0` clamped into the bounds; starts `1..starts` are uniform random points
/// of the box drawn from `seed`. Each start has its own budget of
/// `opts.max_evaluations` distinct points, which is never exceeded; points a start has
/// already evaluated are served from a cache and not counted (the objective is assumed
/// to be deterministic).
///
/// Bad input is repaired rather than rejected (see [`check_problem`] to reject it):
/// reversed bounds are swapped, a bound with a non-finite end fixes its variable at the
/// finite end (or at 0), missing or non-finite `x0` entries become the mid-range, extra
/// ones are ignored, `starts == 0` means 1, an `initial_step` outside `(0, 1]` becomes
/// 0.1 (or 1 if larger), and a tolerance below 1e-12 (or NaN) becomes 1e-12. If `f`
/// returns the wrong number of values, missing ones count as `+∞`.
///
/// # Errors
///
/// The first error `f` returns; `f` is not called again after it.
pub fn minimize<E>(
    method: OptMethod,
    bounds: &[(f64, f64)],
    x0: &[f64],
    starts: usize,
    seed: u64,
    opts: &OptOptions,
    f: impl FnMut(&[Vec<f64>]) -> Result<Vec<f64>, E>,
) -> Result<OptResult, E> {
    minimize_with_partial(method, bounds, x0, starts, seed, opts, f).map_err(|a| a.error)
}

/// Like [`minimize`], but an error from `f` comes back together with the partial result
/// (all starts and evaluations up to the failed batch, `stopped` = `Cancelled`).
///
/// # Errors
///
/// [`Aborted`] with the first error `f` returns; `f` is not called again after it.
pub fn minimize_with_partial<E>(
    method: OptMethod,
    bounds: &[(f64, f64)],
    x0: &[f64],
    starts: usize,
    seed: u64,
    opts: &OptOptions,
    mut f: impl FnMut(&[Vec<f64>]) -> Result<Vec<f64>, E>,
) -> Result<OptResult, Aborted<E>> {
    let space = Space::new(bounds, x0);
    let settings = Settings::new(opts);
    let mut rng = crate::rng::Rng::new(seed);
    let mut history = Vec::new();
    let mut results = Vec::with_capacity(starts.max(1));
    for start in 0..starts.max(1) {
        let u0 = if start == 0 {
            space.origin()
        } else {
            (0..space.dim()).map(|_| rng.uniform()).collect()
        };
        let (result, error) =
            run_start(method, &space, &u0, start, &settings, &mut f, &mut history);
        results.push(result);
        if let Some(error) = error {
            let partial = assemble(results, history, Some(StopReason::Cancelled));
            return Err(Aborted { error, partial });
        }
    }
    Ok(assemble(results, history, None))
}

/// Runs one start; returns its result and the objective's error if it failed.
fn run_start<E>(
    method: OptMethod,
    space: &Space,
    u0: &[f64],
    start: usize,
    settings: &Settings,
    f: &mut BatchFn<'_, E>,
    history: &mut Vec<Evaluation>,
) -> (StartResult, Option<E>) {
    let mut run = Run {
        f,
        space,
        start,
        budget: settings.budget,
        used: 0,
        batches: 0,
        cache: HashMap::new(),
        best: None,
        history,
    };
    let (step, tol) = (settings.step, settings.tol);
    let outcome = if space.dim() == 0 {
        // Nothing to search: the one possible point is the answer.
        run.eval1(u0).map(|_| ())
    } else {
        match method {
            OptMethod::PatternSearch => pattern_search(&mut run, u0.to_vec(), step, tol),
            OptMethod::RotatingCoordinates => {
                with_restarts(&mut run, u0.to_vec(), step, tol, rotating_coordinates)
            }
            OptMethod::NelderMead => with_restarts(&mut run, u0.to_vec(), step, tol, nelder_mead),
        }
    };
    let (stopped, error) = match outcome {
        Ok(()) => (StopReason::Converged, None),
        Err(Halt::Budget) => (StopReason::MaxEvaluations, None),
        Err(Halt::Failed(e)) => (StopReason::Cancelled, Some(e)),
    };
    let evaluations = run.used;
    let (best_u, best_objective) = run.best.unwrap_or_else(|| (u0.to_vec(), f64::INFINITY));
    let result = StartResult {
        start,
        initial_x: space.to_x(u0),
        best_x: space.to_x(&best_u),
        best_objective,
        evaluations,
        stopped,
    };
    (result, error)
}

/// Combines the start results; `override_stop` marks an aborted run.
fn assemble(
    starts: Vec<StartResult>,
    history: Vec<Evaluation>,
    override_stop: Option<StopReason>,
) -> OptResult {
    let mut best: Option<&StartResult> = None;
    for s in &starts {
        let better = match best {
            Some(b) => s.best_objective < b.best_objective,
            None => true,
        };
        if better {
            best = Some(s);
        }
    }
    let (best_x, best_objective, stopped) = best.map_or_else(
        || (Vec::new(), f64::INFINITY, StopReason::MaxEvaluations),
        |b| (b.best_x.clone(), b.best_objective, b.stopped),
    );
    OptResult {
        best_x,
        best_objective,
        evaluations: starts.iter().map(|s| s.evaluations).sum(),
        starts,
        history,
        stopped: override_stop.unwrap_or(stopped),
    }
}
