use std::sync::atomic::AtomicBool;

use serde_json::json;

use super::*;
use crate::study::{run, run_with};

/// A stand-in for a cluster: splits every batch into chunks of `chunk` tasks, runs the
/// chunks last first, and sends every task and output through JSON text; records the
/// tasks of every batch as sent.
struct ChunkedJsonExecutor<'a> {
    spec: &'a StudySpec,
    chunk: usize,
    batches: Mutex<Vec<Vec<String>>>,
}

impl<'a> ChunkedJsonExecutor<'a> {
    fn new(spec: &'a StudySpec, chunk: usize) -> Self {
        Self {
            spec,
            chunk,
            batches: Mutex::new(vec![]),
        }
    }
}

fn wire<T: Serialize>(v: &T) -> Result<String, StudyError> {
    serde_json::to_string(v).map_err(|e| StudyError::Internal(e.to_string()))
}

fn unwire<T: serde::de::DeserializeOwned>(s: &str) -> Result<T, StudyError> {
    serde_json::from_str(s).map_err(|e| StudyError::Internal(format!("{e}: {s}")))
}

impl Executor for ChunkedJsonExecutor<'_> {
    fn execute(&self, tasks: Vec<Task>, ctx: &RunContext) -> Result<Vec<TaskOutput>, StudyError> {
        let sent: Vec<String> = tasks.iter().map(wire).collect::<Result<_, _>>()?;
        lock(&self.batches).push(sent.clone());
        let total: u64 = tasks.iter().map(|t| task_simulations(self.spec, t)).sum();
        let mut outputs: Vec<Option<TaskOutput>> = vec![None; tasks.len()];
        let mut done = 0;
        // A worker node reports nothing back until its chunk is done.
        let quiet = |_: u64, _: u64| {};
        let worker = RunContext {
            progress: &quiet,
            cancel: ctx.cancel,
        };
        let chunks: Vec<(usize, &[String])> = sent.chunks(self.chunk).enumerate().collect();
        for (c, chunk) in chunks.into_iter().rev() {
            for (j, text) in chunk.iter().enumerate() {
                let task: Task = unwire(text)?;
                let out = wire(&run_task(self.spec, &task, &worker)?)?;
                outputs[c * self.chunk + j] = Some(unwire(&out)?);
                done += task_simulations(self.spec, &task);
            }
            (ctx.progress)(done, total);
        }
        outputs
            .into_iter()
            .map(|o| o.ok_or_else(|| unexpected("any")))
            .collect()
    }
}

/// Runs `spec` in process and chunked through JSON, asserts the results are the same
/// bit for bit and the chunked progress is exact and monotone; returns the result and
/// the batches.
fn same_either_way(spec: serde_json::Value, chunk: usize) -> (serde_json::Value, Vec<Vec<String>>) {
    let spec = StudySpec::from_value(spec).expect("valid spec");
    let cancel = AtomicBool::new(false);
    let quiet = |_: u64, _: u64| {};
    let ctx = RunContext {
        progress: &quiet,
        cancel: &cancel,
    };
    let local = run(&spec, &ctx).expect("runs in process");
    let seen = Mutex::new(vec![]);
    let record = |d: u64, t: u64| lock(&seen).push((d, t));
    let exec = ChunkedJsonExecutor::new(&spec, chunk);
    let chunked = run_with(
        &spec,
        &RunContext {
            progress: &record,
            cancel: &cancel,
        },
        &exec,
    )
    .expect("runs chunked");
    let (a, b) = (
        serde_json::to_string(&local).expect("encodes"),
        serde_json::to_string(&chunked).expect("encodes"),
    );
    assert!(a == b, "{}: results differ\n{a}\n{b}", spec.kind());
    assert_progress_exact(&lock(&seen), spec.total_simulations());
    let batches = lock(&exec.batches).clone();
    assert!(!batches.is_empty());
    (local, batches)
}

fn assert_progress_exact(seen: &[(u64, u64)], total: u64) {
    assert!(seen.iter().all(|&(_, t)| t == total), "{seen:?}");
    assert!(seen.windows(2).all(|w| w[0].0 <= w[1].0), "{seen:?}");
    assert_eq!(seen.first().map(|s| s.0), Some(0));
    assert_eq!(seen.last().map(|s| s.0), Some(total));
}

fn small_optimize() -> serde_json::Value {
    // The constraint makes the soft half of `k` infeasible (static deflection 2.65 in
    // at the base k = 45200).
    json!({"kind": "optimize", "model": "mcm", "design": {"k": [25000, 60000], "f_t": [6000, 13000]},
           "speeds_mph": {"from": 14, "to": 20, "step": 3}, "duration_s": 2,
           "method": "pattern_search", "max_evaluations": 8,
           "constraints": [{"quantity": "static_deflection_in", "max": 2.7}]})
}

fn small_sensitivity() -> serde_json::Value {
    json!({"kind": "sensitivity", "model": "mcm", "speeds_mph": {"from": 14, "to": 20, "step": 3},
           "duration_s": 2, "parameters": {"k": [40000, 50000.3], "cross_level_in": [0.5]},
           "morris": {"ranges": {"k": [35000, 60000], "f_t": [6000, 12000]},
                      "trajectories": 2, "levels": 4, "seed": 7}})
}

#[test]
fn a_transient_sweep_assembled_from_json_chunks_is_bit_identical() {
    let (_, batches) = same_either_way(
        json!({"kind": "sweep", "model": "mcm", "speeds_mph": {"from": 12, "to": 20, "step": 2}, "duration_s": 3}),
        2,
    );
    assert_eq!(batches.len(), 1);
    assert_eq!(batches[0].len(), 5);
}

#[test]
fn a_sensitivity_study_with_morris_is_one_batch_and_bit_identical() {
    let (_, batches) = same_either_way(small_sensitivity(), 4);
    // Baseline, 3 (parameter, value) sweeps and 2 trajectories of 3 points, 3 speeds each.
    assert_eq!(batches.len(), 1);
    assert_eq!(batches[0].len(), 3 * (1 + 3 + 2 * 3));
}

#[test]
fn an_optimization_assembled_from_json_chunks_is_bit_identical() {
    let (result, batches) = same_either_way(small_optimize(), 3);
    assert!(batches.len() >= 3, "{}", batches.len());
    let history = result["history"].as_array().expect("history");
    assert!(
        history.iter().any(|h| h["feasible"] == false),
        "no skipped design"
    );
    let v: serde_json::Value = serde_json::from_str(&batches[0][0]).expect("json");
    assert_eq!(
        v,
        json!({"task": "point", "variant": {"kind": "base"}, "speed": 0})
    );
}

#[test]
fn a_multistart_nelder_mead_optimization_is_bit_identical() {
    let (result, _) = same_either_way(
        json!({"kind": "optimize", "model": "mcm", "design": {"k": [25000, 60000], "f_t": [6000, 13000]},
               "speeds_mph": {"from": 14, "to": 20, "step": 6}, "duration_s": 2,
               "method": "nelder_mead", "max_evaluations": 6, "starts": 2, "seed": 3}),
        5,
    );
    let starts: Vec<&serde_json::Value> = result["history"]
        .as_array()
        .expect("history")
        .iter()
        .map(|h| &h["start"])
        .collect();
    assert!(starts.contains(&&json!(1)), "the second start ran");
}

#[test]
fn a_monte_carlo_study_assembled_from_json_chunks_is_bit_identical() {
    let (_, batches) = same_either_way(
        json!({"kind": "monte_carlo", "speed_mph": 17, "realizations": 3, "duration_s": 4,
               "discard_s": 1, "segment_s": 2, "seed": 5}),
        2,
    );
    assert_eq!(
        batches,
        vec![vec![
            r#"{"task":"realization","index":0}"#.to_string(),
            r#"{"task":"realization","index":1}"#.to_string(),
            r#"{"task":"realization","index":2}"#.to_string(),
        ]]
    );
}

#[test]
fn whole_studies_go_through_json_in_one_piece_bit_identical() {
    for spec in [
        json!({"kind": "simulate", "model": "mcm", "speed_mph": 15, "duration_s": 2}),
        json!({"kind": "sweep", "model": "scm", "mode": "steady_state", "speeds_mph": {"from": 10, "to": 12, "step": 1},
               "steady": {"min_duration_s": 1, "max_duration_s": 2}}),
        json!({"kind": "stochastic", "speeds_mph": {"from": 10, "to": 14, "step": 2}, "frequency": {"points": 20}}),
        json!({"kind": "stochastic_optimize", "max_evaluations": 5, "frequency": {"points": 20}}),
    ] {
        let (_, batches) = same_either_way(spec, 1);
        assert_eq!(batches, vec![vec![r#"{"task":"whole"}"#.to_string()]]);
    }
}

#[test]
fn a_driver_sends_the_same_batches_every_time() {
    for spec in [small_optimize(), small_sensitivity()] {
        let spec = StudySpec::from_value(spec).expect("valid spec");
        let cancel = AtomicBool::new(false);
        let quiet = |_: u64, _: u64| {};
        let ctx = RunContext {
            progress: &quiet,
            cancel: &cancel,
        };
        let record = |chunk| {
            let exec = ChunkedJsonExecutor::new(&spec, chunk);
            run_with(&spec, &ctx, &exec).expect("runs");
            exec.batches.into_inner().expect("not poisoned")
        };
        // Chunking must not matter either: a driver depends on outputs, not on who ran them.
        assert_eq!(record(2), record(7));
    }
}

#[test]
fn local_progress_is_exact_and_monotone_for_every_kind() {
    for spec in [
        small_optimize(),
        small_sensitivity(),
        json!({"kind": "monte_carlo", "speed_mph": 17, "realizations": 3, "duration_s": 4,
               "discard_s": 1, "segment_s": 2, "seed": 5}),
        json!({"kind": "stochastic_optimize", "max_evaluations": 5, "frequency": {"points": 20}}),
        json!({"kind": "simulate", "model": "mcm", "speed_mph": 15, "duration_s": 2}),
    ] {
        let spec = StudySpec::from_value(spec).expect("valid spec");
        let cancel = AtomicBool::new(false);
        let seen = Mutex::new(vec![]);
        let record = |d: u64, t: u64| lock(&seen).push((d, t));
        run(
            &spec,
            &RunContext {
                progress: &record,
                cancel: &cancel,
            },
        )
        .expect("runs");
        assert_progress_exact(&lock(&seen), spec.total_simulations());
    }
}

#[test]
fn a_task_that_is_not_the_specs_is_refused_naming_the_task() {
    let spec = StudySpec::from_value(small_sensitivity()).expect("valid spec");
    let cancel = AtomicBool::new(false);
    let quiet = |_: u64, _: u64| {};
    let ctx = RunContext {
        progress: &quiet,
        cancel: &cancel,
    };
    let param = |value| Task::Point {
        variant: Variant::Param {
            name: "k".into(),
            value,
        },
        speed: 0,
    };
    assert!(run_task(&spec, &param(40000.0), &ctx).is_ok());
    for task in [
        param(41000.0),
        Task::Point {
            variant: Variant::Base,
            speed: 3,
        },
        Task::Point {
            variant: Variant::Morris { u: vec![0.5] },
            speed: 0,
        },
        Task::Point {
            variant: Variant::Design { x: vec![1.0] },
            speed: 0,
        },
        Task::Realization { index: 0 },
    ] {
        match run_task(&spec, &task, &ctx) {
            Err(StudyError::Spec(e)) => assert_eq!(e.fields()[0].field, "task", "{e}"),
            other => panic!("{task:?}: {other:?}"),
        }
    }
}

#[test]
fn a_cancelled_study_stops_before_its_tasks_run() {
    let spec = StudySpec::from_value(small_sensitivity()).expect("valid spec");
    let cancel = AtomicBool::new(true);
    let quiet = |_: u64, _: u64| {};
    let ctx = RunContext {
        progress: &quiet,
        cancel: &cancel,
    };
    assert!(matches!(run(&spec, &ctx), Err(StudyError::Cancelled)));
}

/// An executor that breaks the protocol: it answers every batch with one output too
/// few, or with outputs of the wrong kind.
struct BrokenExecutor<'a> {
    spec: &'a StudySpec,
    wrong_kind: bool,
}

impl Executor for BrokenExecutor<'_> {
    fn execute(&self, tasks: Vec<Task>, ctx: &RunContext) -> Result<Vec<TaskOutput>, StudyError> {
        let mut out = LocalExecutor { spec: self.spec }.execute(tasks, ctx)?;
        if self.wrong_kind {
            Ok(out
                .into_iter()
                .map(|_| TaskOutput::Whole(serde_json::Value::Null))
                .collect())
        } else {
            out.pop();
            Ok(out)
        }
    }
}

#[test]
fn a_protocol_failure_of_the_executor_is_an_internal_error_not_a_numerical_one() {
    // An optimizer scores numerical failures as infeasible designs; a broken executor
    // must fail the study instead.
    let cancel = AtomicBool::new(false);
    let quiet = |_: u64, _: u64| {};
    let ctx = RunContext {
        progress: &quiet,
        cancel: &cancel,
    };
    for spec in [small_optimize(), small_sensitivity()] {
        let spec = StudySpec::from_value(spec).expect("valid spec");
        for wrong_kind in [false, true] {
            let exec = BrokenExecutor {
                spec: &spec,
                wrong_kind,
            };
            match run_with(&spec, &ctx, &exec) {
                Err(StudyError::Internal(m)) => {
                    assert!(m.contains("the executor returned"), "{m}")
                }
                other => panic!("{} (wrong kind {wrong_kind}): {other:?}", spec.kind()),
            }
        }
    }
}
