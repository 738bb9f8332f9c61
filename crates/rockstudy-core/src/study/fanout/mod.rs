//! Studies as batches of independent tasks, so that any node of a cluster can run a share
//! of a study and the assembled result is bit-for-bit that of a single-process run.
//!
//! Every study kind is a *driver*: it builds batches of [`Task`]s, hands each batch to an
//! [`Executor`] and assembles its result from the [`TaskOutput`]s. A task names its work
//! relative to the study spec (a speed index, a parameter value, a realization number), so
//! it stays small; the node that runs it has the spec and calls [`run_task`].
//!
//! Tasks and outputs are plain serde types. Their f64 values survive a JSON round trip
//! exactly because serde_json is built with `float_roundtrip`; non-finite floats would not
//! (JSON has no NaN), which is why [`run_task`] refuses to return them in point and
//! realization outputs (they cannot occur: the integrator stops on a non-finite state).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard, PoisonError};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{FieldError, SpecError, StudyError};
use crate::study::monte_carlo::Realization;
use crate::study::optimize::CurveOutcome;
use crate::study::sweep::{self, SweepPoint, SweepSpec};
use crate::study::{RunContext, StudySpec};

/// Which vehicle and track a [`Task::Point`] simulates, relative to the study spec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Variant {
    /// The spec's own vehicle and track (a sweep, a sensitivity baseline, an
    /// optimization's `before` sweep).
    Base,
    /// Sensitivity: the base with parameter `name` set to `value`, one of the values the
    /// spec lists for it.
    Param { name: String, value: f64 },
    /// Sensitivity: a point of a Morris trajectory in the unit cube of `morris.ranges`
    /// (one coordinate per range, in name order).
    Morris { u: Vec<f64> },
    /// Optimization: the base with the design variables (in
    /// [`OptimizeSpec::design_vars`](super::OptimizeSpec::design_vars) order) set to `x`.
    Design { x: Vec<f64> },
}

/// One independent unit of work of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "snake_case")]
pub enum Task {
    /// One transient simulation at speed index `speed` (into the study's speed list) of a
    /// vehicle/track variant of the study.
    Point { variant: Variant, speed: usize },
    /// Monte Carlo realization number `index`.
    Realization { index: usize },
    /// The periodic response curve (stable branches over the study's speed range) of a
    /// variant: one design of an optimization against `worst_stable_amplitude`.
    Curve { variant: Variant },
    /// The whole study in one piece: what the simulate, stochastic and
    /// stochastic_optimize studies and the steady-state sweep (its continuation is
    /// sequential) are made of. Valid for every kind.
    Whole,
}

/// What a [`Task`] produced, in the same shape whichever node ran it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "output", content = "value", rename_all = "snake_case")]
pub enum TaskOutput {
    /// Of [`Task::Point`]; its floats are always finite.
    Point(SweepPoint),
    /// Of [`Task::Realization`]; its floats are always finite.
    Realization(Realization),
    /// Of [`Task::Curve`]; its floats are always finite (no stable orbit is `null`).
    Curve(CurveOutcome),
    /// Of [`Task::Whole`]: the study's result document without its `kind` (non-finite
    /// values are already `null` in it).
    Whole(serde_json::Value),
}

/// Runs a batch of independent tasks and returns their outputs in the same order.
///
/// **Drivers are deterministic.** A study's driver is a pure function of its spec and of
/// the outputs it has been given: the same spec always produces the same sequence of
/// batches, each with the same tasks in the same order. Batches are sent one at a time, in
/// order (empty ones are never sent), so `b`, the number of `execute` calls before, names a
/// batch. A node that takes over a half-finished study may therefore rerun the driver and
/// answer task `i` of batch `b` with an output stored earlier under (`b`, `i`). An executor must
/// return exactly what [`run_task`] returns for each task (a JSON round trip is exact).
///
/// **Progress.** `ctx.progress` takes (done, total) simulations *of this batch*, `total`
/// being the sum of [`task_simulations`] over its tasks; report as tasks finish, in
/// increasing order. The driver turns that into the study's progress, and counts the whole
/// batch as done when `execute` returns, so reporting nothing is allowed. `ctx.cancel` is
/// the study's cancel flag: stop early and return [`StudyError::Cancelled`].
pub trait Executor: Sync {
    fn execute(&self, tasks: Vec<Task>, ctx: &RunContext) -> Result<Vec<TaskOutput>, StudyError>;

    /// Told what a running study can already show (an optimization's best design so
    /// far), after each batch that changes it; the default ignores it.
    fn interim(&self, interim: &Interim) {
        let _ = interim;
    }
}

/// What a running optimization can already show: its best design so far (the study's
/// `progress.best`, written with the lease renewals, so at most a second or so behind the
/// search).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(rename = "BestSoFar")]
pub struct Interim {
    /// Objective evaluations so far, over every start.
    pub evaluations: u64,
    /// The least objective so far (the unit of the study's `objective_measure`).
    pub best_objective: f64,
    /// The design variables of that evaluation.
    pub best_design: std::collections::BTreeMap<String, f64>,
}

/// The running best of an optimization's objective calls, told to the executor.
pub(crate) struct BestSoFar<'n> {
    names: Vec<&'n str>,
    evaluations: u64,
    best: Option<(f64, Vec<f64>)>,
}

impl<'n> BestSoFar<'n> {
    pub(crate) fn new(names: Vec<&'n str>) -> Self {
        Self {
            names,
            evaluations: 0,
            best: None,
        }
    }

    /// Count the evaluations of one objective call (`points[i]` scored `values[i]`) and
    /// tell `b` the best so far when it changed or more evaluations were made.
    pub(crate) fn observe(&mut self, b: &Batches, points: &[Vec<f64>], values: &[f64]) {
        for (x, &v) in points.iter().zip(values) {
            self.evaluations += 1;
            if v.is_finite() && self.best.as_ref().is_none_or(|(f, _)| v < *f) {
                self.best = Some((v, x.clone()));
            }
        }
        if let Some((f, x)) = &self.best {
            b.interim(&Interim {
                evaluations: self.evaluations,
                best_objective: *f,
                best_design: self
                    .names
                    .iter()
                    .map(|n| n.to_string())
                    .zip(x.iter().copied())
                    .collect(),
            });
        }
    }
}

/// How many simulations a task stands for (the unit of the study's progress).
pub fn task_simulations(spec: &StudySpec, task: &Task) -> u64 {
    match task {
        Task::Point { .. } | Task::Realization { .. } => 1,
        Task::Curve { .. } => crate::study::optimize::CURVE_SIMULATIONS,
        Task::Whole => spec.total_simulations(),
    }
}

/// Run one task of `spec` (what a worker node calls). Only a [`Task::Whole`] reports
/// progress through `ctx.progress`, as the study itself would; the others are one
/// simulation each and are counted by the executor.
///
/// # Errors
///
/// The simulation's error, [`StudyError::Cancelled`], or [`StudyError::Spec`] (field
/// `task`) for a task that does not belong to `spec`.
pub fn run_task(spec: &StudySpec, task: &Task, ctx: &RunContext) -> Result<TaskOutput, StudyError> {
    match task {
        Task::Whole => Ok(TaskOutput::Whole(spec.as_study().whole_value(ctx)?)),
        _ => spec.as_study().task(task, ctx).unwrap_or_else(|| {
            Err(foreign(format!(
                "task {task:?} does not belong to a `{}` study",
                spec.kind()
            )))
        }),
    }
}

/// Output of the point task at `speed` of the transient sweep `sweep` (what a kind's
/// [`Study::task`](super::Study::task) answers for a [`Task::Point`] of its variants;
/// `None`: the variant is not one of the study's).
pub(crate) fn point_output(
    kind: &str,
    sweep: Option<SweepSpec>,
    variant: &Variant,
    speed: usize,
    ctx: &RunContext,
) -> Result<TaskOutput, StudyError> {
    let sweep = sweep.ok_or_else(|| {
        foreign(format!(
            "a point task of variant {variant:?} does not belong to this `{kind}` study"
        ))
    })?;
    ctx.check()?;
    let speeds = sweep.speeds_mph.speeds();
    let v = *speeds.get(speed).ok_or_else(|| {
        foreign(format!(
            "speed index {speed} is out of range: the study has {} speeds",
            speeds.len()
        ))
    })?;
    let p = sweep::point(&sweep, v, ctx.cancel)?;
    finite(&point_floats(&p), "point")?;
    Ok(TaskOutput::Point(p))
}

/// Output of a curve task, its floats checked finite.
pub(crate) fn curve_output(c: Result<CurveOutcome, StudyError>) -> Result<TaskOutput, StudyError> {
    let c = c?;
    finite(&c.floats(), "curve")?;
    Ok(TaskOutput::Curve(c))
}

/// Output of a Monte Carlo realization task, its floats checked finite.
pub(crate) fn realization_output(r: Realization) -> Result<TaskOutput, StudyError> {
    finite(&r.theta_c_rad, "realization")?;
    finite(&[r.max_abs_rock_angle_rad], "realization")?;
    Ok(TaskOutput::Realization(r))
}

/// In-process executor: the tasks of a batch run in parallel on the rayon pool; progress
/// is reported per finished task (and live within a [`Task::Whole`]). Nothing is encoded.
pub struct LocalExecutor<'a> {
    pub spec: &'a StudySpec,
}

impl Executor for LocalExecutor<'_> {
    fn execute(&self, tasks: Vec<Task>, ctx: &RunContext) -> Result<Vec<TaskOutput>, StudyError> {
        let total: u64 = tasks.iter().map(|t| task_simulations(self.spec, t)).sum();
        let done = Mutex::new(0u64);
        // Moves one task's share of the batch progress up to `d`; reporting under the lock
        // keeps the batch's reports in increasing order.
        let advance = |reported: &AtomicU64, d: u64| {
            let mut batch = lock(&done);
            let prev = reported.load(Ordering::Relaxed);
            if d > prev {
                reported.store(d, Ordering::Relaxed);
                *batch += d - prev;
                (ctx.progress)(*batch, total);
            }
        };
        tasks
            .par_iter()
            .map(|task| {
                let n = task_simulations(self.spec, task);
                let reported = AtomicU64::new(0);
                let inner = |d: u64, _: u64| advance(&reported, d.min(n));
                let task_ctx = RunContext {
                    progress: &inner,
                    cancel: ctx.cancel,
                };
                let out = run_task(self.spec, task, &task_ctx)?;
                advance(&reported, n);
                Ok(out)
            })
            .collect()
    }
}

/// The batches of one running driver and the study's progress over them, which stays exact
/// and monotone across batches, skipped work and the executor's own reports.
pub struct Batches<'a> {
    spec: &'a StudySpec,
    exec: &'a dyn Executor,
    ctx: &'a RunContext<'a>,
    total: u64,
    /// Simulations reported done so far.
    done: Mutex<u64>,
}

impl<'a> Batches<'a> {
    /// Reports (0, total) and returns the batch runner of `spec`.
    pub(crate) fn start(
        spec: &'a StudySpec,
        exec: &'a dyn Executor,
        ctx: &'a RunContext<'a>,
    ) -> Self {
        let total = spec.total_simulations();
        (ctx.progress)(0, total);
        Self {
            spec,
            exec,
            ctx,
            total,
            done: Mutex::new(0),
        }
    }

    /// Run one batch; one output per task, in task order.
    pub(crate) fn run(&self, tasks: Vec<Task>) -> Result<Vec<TaskOutput>, StudyError> {
        if tasks.is_empty() {
            return Ok(vec![]);
        }
        let count = tasks.len();
        let batch_total: u64 = tasks.iter().map(|t| task_simulations(self.spec, t)).sum();
        let base = *lock(&self.done);
        let report = |d: u64, _: u64| self.report_at(base + d.min(batch_total));
        let batch_ctx = RunContext {
            progress: &report,
            cancel: self.ctx.cancel,
        };
        let outputs = self.exec.execute(tasks, &batch_ctx)?;
        if outputs.len() != count {
            return Err(StudyError::Internal(format!(
                "the executor returned {} outputs for {count} tasks",
                outputs.len()
            )));
        }
        self.report_at(base + batch_total);
        Ok(outputs)
    }

    /// Tell the executor what the running study can already show.
    pub(crate) fn interim(&self, interim: &Interim) {
        self.exec.interim(interim);
    }

    /// Count `n` simulations that were decided without running them.
    pub(crate) fn skip(&self, n: u64) {
        self.raise(|done| done + n);
    }

    /// Reports (total, total).
    pub(crate) fn finish(&self) {
        let mut done = lock(&self.done);
        *done = self.total;
        (self.ctx.progress)(self.total, self.total);
    }

    fn report_at(&self, d: u64) {
        self.raise(|_| d);
    }

    /// Move the progress up to `to(done)` (capped at the total); never backwards.
    fn raise(&self, to: impl FnOnce(u64) -> u64) {
        let mut done = lock(&self.done);
        let d = to(*done).min(self.total);
        if d > *done {
            *done = d;
            (self.ctx.progress)(d, self.total);
        }
    }
}

/// Run `spec`'s driver with `exec` and return the result document (without `kind`).
pub(crate) fn drive(
    spec: &StudySpec,
    ctx: &RunContext,
    exec: &dyn Executor,
) -> Result<serde_json::Value, StudyError> {
    let b = Batches::start(spec, exec, ctx);
    let value = spec.as_study().drive_value(&b)?;
    b.finish();
    Ok(value)
}

/// Run a typed driver in process (the typed `run` functions of the study modules).
pub(crate) fn locally<T>(
    spec: StudySpec,
    ctx: &RunContext,
    driver: impl FnOnce(&Batches) -> Result<T, StudyError>,
) -> Result<T, StudyError> {
    let exec = LocalExecutor { spec: &spec };
    let b = Batches::start(&spec, &exec, ctx);
    let out = driver(&b)?;
    b.finish();
    Ok(out)
}

/// A study that fans out, run in one piece in this process (its [`Study::whole`]).
///
/// [`Study::whole`]: super::Study::whole
pub(crate) fn in_one_piece<S, T>(
    spec: &S,
    ctx: &RunContext,
    driver: impl FnOnce(&S, &Batches) -> Result<T, StudyError>,
) -> Result<T, StudyError>
where
    S: Clone + Into<StudySpec>,
{
    locally(spec.clone().into(), ctx, |b| driver(spec, b))
}

/// Point tasks of one transient sweep of `variant`: one per speed, in speed order.
pub(crate) fn sweep_tasks(variant: &Variant, speeds: usize) -> impl Iterator<Item = Task> + '_ {
    (0..speeds).map(move |speed| Task::Point {
        variant: variant.clone(),
        speed,
    })
}

/// The consecutive sweeps of a batch of point tasks, `speeds` points each.
pub(crate) fn sweeps(
    outputs: Vec<TaskOutput>,
    speeds: usize,
) -> Result<Vec<Vec<SweepPoint>>, StudyError> {
    if speeds == 0 || outputs.len() % speeds != 0 {
        return Err(unexpected("point"));
    }
    let mut all = Vec::with_capacity(outputs.len() / speeds);
    let mut current = Vec::with_capacity(speeds);
    for o in outputs {
        match o {
            TaskOutput::Point(p) => current.push(p),
            _ => return Err(unexpected("point")),
        }
        if current.len() == speeds {
            all.push(std::mem::replace(&mut current, Vec::with_capacity(speeds)));
        }
    }
    Ok(all)
}

/// The single sweep of a batch of point tasks.
pub(crate) fn one_sweep(
    outputs: Vec<TaskOutput>,
    speeds: usize,
) -> Result<Vec<SweepPoint>, StudyError> {
    sweeps(outputs, speeds)?
        .pop()
        .ok_or_else(|| unexpected("point"))
}

/// The curve outcomes of a batch of curve tasks.
pub(crate) fn curves(outputs: Vec<TaskOutput>) -> Result<Vec<CurveOutcome>, StudyError> {
    outputs
        .into_iter()
        .map(|o| match o {
            TaskOutput::Curve(c) => Ok(c),
            _ => Err(unexpected("curve")),
        })
        .collect()
}

/// An executor's output of the wrong kind.
pub(crate) fn unexpected(expected: &str) -> StudyError {
    StudyError::Internal(format!(
        "the executor returned an output that is not the {expected} output of its task"
    ))
}

/// A task that does not belong to the spec it was run with.
pub(crate) fn foreign(message: String) -> StudyError {
    StudyError::Spec(SpecError::Invalid(vec![FieldError::new("task", message)]))
}

fn finite(values: &[f64], what: &str) -> Result<(), StudyError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(StudyError::Numerical(format!(
            "a {what} output has a non-finite value"
        )))
    }
}

fn point_floats(p: &SweepPoint) -> [f64; 8] {
    [
        p.speed_mph,
        p.omega_rad_s,
        p.max_abs_rock_angle_deg,
        p.max_abs_rock_angle_rad,
        p.peak_to_peak_rock_angle_deg,
        p.max_side_bearing_force_lbf,
        p.max_centre_plate_force_lbf,
        p.min_wheel_load_fraction,
    ]
}

/// A lock that survives a panicking progress callback (the count stays meaningful).
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

#[cfg(test)]
mod tests;
