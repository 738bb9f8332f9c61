//! Coordinators: a node's tasks that claim whole studies under a lease, run the study's
//! driver (the same code as a local run) with an executor that plans each batch of
//! independent tasks as chunks in the database, wait for any node's compute slots to run
//! them, and assemble and record the result.
//!
//! A coordinator that dies loses its lease; another node takes the study over, reruns the
//! (deterministic) driver and finds the chunks already planned — the finished ones are
//! not run again.

use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use tokio::runtime::Handle;
use tokio::sync::watch;

use crate::error::StudyError;
use crate::service::bus::{Change, Snapshot};
use crate::service::store::{
    int, BatchState, ChunkEnd, Lane, Liveness, NewChunk, Outcome, Status, StoreError, StudyRow,
};
use crate::service::telemetry::state_change;
use crate::service::worker::{
    claim_loop, retry_transient, Drive, RunFlags, Step, StopReason, WorkerContext,
    QUICK_STUDY_BUDGET,
};
use crate::study::fanout::{self, Executor, Interim, Task, TaskOutput};
use crate::study::{self, RunContext};
use crate::StudySpec;

/// How often a coordinator looks at a batch it waits for when no chunk-finished
/// notification arrives (it wakes at once on one, from this or, on PostgreSQL, any node).
const BATCH_POLL: Duration = Duration::from_millis(250);

/// One coordinator: claim a study (of `lane`), coordinate it, record it, repeat until
/// shutdown.
pub async fn run_coordinator(
    n: usize,
    ctx: WorkerContext,
    shutdown: watch::Receiver<bool>,
    lane: Lane,
) {
    let claim = || {
        ctx.store.claim_study(
            &ctx.node.id,
            ctx.node.lease_until(),
            ctx.node.max_attempts,
            lane,
        )
    };
    let run = |row, shutdown| coordinate(&ctx, row, shutdown, lane);
    let role = match lane {
        Lane::Normal => "coordinator",
        Lane::Quick => "quick coordinator",
    };
    claim_loop(role, n, &ctx, &ctx.wake, shutdown, claim, run).await;
}

/// Digest of a chunk's task list (FNV-1a, 64 bit): a rerun must plan the same chunks.
fn digest(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Simulations per chunk for a batch of `sims` simulations: as many chunks as
/// `--chunk-size` (`max`) requires, but at least two per alive compute slot (an
/// optimization iteration of 70 simulations should not sit on three slots of a
/// twenty-slot cluster), split evenly (70 in chunks of at most 32 is 24 + 24 + 22, not
/// 32 + 32 + 6, whose last chunk would run on a single core). The split never changes a
/// result, only who computes what.
pub fn chunk_size(sims: u64, slots: u64, max: u64) -> u64 {
    let sims = sims.max(1);
    let chunks = sims.div_ceil(max.max(1)).max((2 * slots.max(1)).min(sims));
    sims.div_ceil(chunks)
}

/// Consecutive runs of tasks of about `chunk_size` simulations, from each task's
/// simulation count `sims` (a task is never split).
pub fn plan_chunks(sims: &[u64], chunk_size: u64) -> Vec<(std::ops::Range<usize>, u64)> {
    let mut out = Vec::new();
    let (mut lo, mut total) = (0, 0u64);
    for (i, &s) in sims.iter().enumerate() {
        if i > lo && total + s > chunk_size.max(1) {
            out.push((lo..i, total));
            lo = i;
            total = 0;
        }
        total += s;
    }
    if lo < sims.len() {
        out.push((lo..sims.len(), total));
    }
    out
}

/// The executor a coordinator hands the study driver: batches become chunks any node
/// runs. Called on a blocking thread; talks to the database through the runtime handle.
struct ChunkExecutor<'a> {
    ctx: &'a WorkerContext,
    spec: &'a StudySpec,
    study: &'a str,
    attempt: i64,
    flags: &'a RunFlags,
    handle: Handle,
    next_batch: AtomicI64,
    /// The study is quick: its chunks may run on the quick lane.
    quick: bool,
    /// This coordinator is the quick lane's: a chunk moved to the normal lane moves the
    /// study there too.
    lane: Lane,
    /// The driver's latest interim (JSON), written with the next lease renewal.
    interim: &'a Mutex<Option<String>>,
}

impl ChunkExecutor<'_> {
    /// Run a database call, retrying connection failures for up to a lease. A claim that
    /// is no longer ours, or a database gone for longer, stops the study (the flags say
    /// why: the coordinator then gives the study back rather than failing it); anything
    /// else fails it.
    fn db<T, F, Fut>(&self, what: &str, f: F) -> Result<T, StudyError>
    where
        F: Fn() -> Fut,
        Fut: std::future::Future<Output = Result<T, StoreError>>,
    {
        match self
            .handle
            .block_on(retry_transient(what, self.ctx.node.lease, f))
        {
            Ok(v) => Ok(v),
            Err(StoreError::Fenced(_)) => {
                self.flags.stop(StopReason::Lost);
                Err(StudyError::Cancelled)
            }
            Err(e) if e.is_transient() => {
                tracing::warn!(study = %self.study, error = %e, "{what}: database unreachable");
                self.flags.stop(StopReason::Unreachable);
                Err(StudyError::Cancelled)
            }
            Err(e) => Err(StudyError::Remote(format!("{what}: {e}"))),
        }
    }
}

impl Executor for ChunkExecutor<'_> {
    fn interim(&self, interim: &Interim) {
        if let Ok(text) = serde_json::to_string(interim) {
            *self.interim.lock().unwrap_or_else(PoisonError::into_inner) = Some(text);
        }
    }

    fn execute(&self, tasks: Vec<Task>, ctx: &RunContext) -> Result<Vec<TaskOutput>, StudyError> {
        let batch = self.next_batch.fetch_add(1, Ordering::SeqCst);
        if tasks.is_empty() {
            return Ok(Vec::new());
        }
        let store = &self.ctx.store;
        let slots = self.db("counting compute slots", || {
            store.alive_slots(self.ctx.node.lease)
        })?;
        // Each task is encoded once; a chunk's text and the batch's digest are joined
        // from the pieces (the digest is of the whole list, independent of the split).
        let texts = tasks
            .iter()
            .map(serde_json::to_string)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| StudyError::Remote(format!("task encoding: {e}")))?;
        let sims: Vec<u64> = tasks
            .iter()
            .map(|t| fanout::task_simulations(self.spec, t))
            .collect();
        let size = chunk_size(sims.iter().sum(), slots, self.ctx.node.chunk_size);
        let chunks: Vec<NewChunk> = plan_chunks(&sims, size)
            .into_iter()
            .enumerate()
            .map(|(idx, (range, simulations))| NewChunk {
                idx: idx as i64,
                tasks: format!("[{}]", texts[range].join(",")),
                simulations,
            })
            .collect();
        let digest = digest(&format!("[{}]", texts.join(",")));
        let claim = self.ctx.node.claim(self.attempt);
        self.db("planning chunks", || {
            store.ensure_batch(self.study, claim, batch, &digest, &chunks, self.quick)
        })?;
        self.ctx.chunks_planned.notify_waiters();
        loop {
            ctx.check()?;
            // Registered before reading, so a chunk finishing meanwhile still wakes us.
            let finished = self.ctx.chunk_finished.notified();
            tokio::pin!(finished);
            finished.as_mut().enable();
            let state: BatchState =
                self.db("reading a batch", || store.batch_state(self.study, batch))?;
            match state.ended {
                Some(ChunkEnd::Cancelled { idx }) => {
                    return Err(StudyError::Remote(format!(
                        "chunk {batch}/{idx} was cancelled"
                    )))
                }
                Some(ChunkEnd::Failed { error, .. }) => return Err(StudyError::Remote(error)),
                None => {}
            }
            if state.complete() {
                break;
            }
            if self.lane == Lane::Quick && state.slow > 0 {
                self.flags.stop(StopReason::Demoted);
                return Err(StudyError::Cancelled);
            }
            self.handle.block_on(async {
                let _ = tokio::time::timeout(BATCH_POLL, finished).await;
            });
        }
        let outputs = self.db("reading chunk outputs", || {
            store.batch_outputs(self.study, batch)
        })?;
        let mut all = Vec::with_capacity(tasks.len());
        for (idx, text) in outputs {
            let part: Vec<TaskOutput> = serde_json::from_str(&text).map_err(|e| {
                StudyError::Remote(format!("chunk {batch}/{idx}: unreadable output: {e}"))
            })?;
            all.extend(part);
        }
        if all.len() != tasks.len() {
            return Err(StudyError::Remote(format!(
                "batch {batch}: {} outputs for {} tasks",
                all.len(),
                tasks.len()
            )));
        }
        Ok(all)
    }
}

async fn coordinate(
    ctx: &WorkerContext,
    row: StudyRow,
    mut shutdown: watch::Receiver<bool>,
    lane: Lane,
) {
    let id = row.id.clone();
    let claim = ctx.node.claim(row.attempts);
    ctx.bus.updated(&row);
    state_change(
        &id,
        &row.kind,
        Status::Queued,
        Status::Running,
        row.attempts,
        None,
    );
    let started = Instant::now();
    let spec = serde_json::from_str::<serde_json::Value>(&row.spec)
        .map_err(|e| e.to_string())
        .and_then(|v| StudySpec::from_value(v).map_err(|e| e.to_string()));
    let spec = match spec {
        Ok(s) => s,
        Err(e) => {
            let outcome = Outcome::Failed {
                error: format!("the stored spec is no longer valid: {e}"),
            };
            record(ctx, &row, &outcome, started).await;
            return;
        }
    };
    let total = spec.total_simulations();
    let flags = ctx.running.register(&id);
    let interim: Arc<Mutex<Option<String>>> = Arc::default();
    let job = {
        let flags = flags.clone();
        let interim = interim.clone();
        let ctx = ctx.clone();
        let id = id.clone();
        let handle = Handle::current();
        let attempt = row.attempts;
        let quick = row.quick;
        tokio::task::spawn_blocking(move || {
            let exec = ChunkExecutor {
                ctx: &ctx,
                spec: &spec,
                study: &id,
                attempt,
                flags: &flags,
                handle,
                next_batch: AtomicI64::new(0),
                quick,
                lane,
                interim: &interim,
            };
            // Progress is counted from the chunks, wherever they run.
            let progress = |_: u64, _: u64| {};
            let rc = RunContext {
                progress: &progress,
                cancel: &flags.cancel,
            };
            // The result is encoded here too, off the runtime (it may be megabytes).
            study::run_with(&spec, &rc, &exec).map(|value| serde_json::to_string(&value))
        })
    };
    let done = AtomicU64::new(0);
    let mut last_progress = u64::MAX;
    let mut last_best: Option<String> = None;
    let mut run = Drive::new(job, &flags, &mut shutdown);
    let joined = loop {
        match run.next().await {
            Step::Done(r) => break r,
            Step::Tick => {
                if started.elapsed() > ctx.node.time_limit {
                    flags.stop(StopReason::TimeLimit);
                }
                if lane == Lane::Quick && started.elapsed() > QUICK_STUDY_BUDGET {
                    flags.stop(StopReason::Demoted);
                }
                if let Ok(n) = ctx.store.chunk_progress(&id).await {
                    // A chunk taken over restarts from zero: never show progress going back.
                    done.fetch_max(n.min(total), Ordering::Relaxed);
                }
                let d = done.load(Ordering::Relaxed);
                let best = interim
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .clone()
                    .filter(|b| last_best.as_ref() != Some(b));
                match ctx
                    .store
                    .renew_study(
                        &id,
                        claim,
                        ctx.node.lease_until(),
                        d,
                        total,
                        best.as_deref(),
                    )
                    .await
                {
                    // Cancel requested, deleted, or taken over: stop; recording the cancel is
                    // fenced, so a claim taken over writes nothing.
                    Ok(Liveness::Stop) => flags.stop(StopReason::User),
                    Ok(Liveness::Continue) => {
                        let new_best = best.is_some();
                        if new_best {
                            last_best = best;
                        }
                        if d != last_progress || new_best {
                            last_progress = d;
                            ctx.bus.publish(Change::Updated(Snapshot {
                                id: id.clone(),
                                status: Status::Running,
                                done: int(d),
                                total: int(total),
                                attempts: row.attempts,
                                error: None,
                                best: last_best.clone(),
                            }));
                        }
                    }
                    Err(e) => tracing::warn!(study = %id, error = %e, "cannot renew a study lease"),
                }
            }
        }
    };
    ctx.running.remove(&id, &flags);

    let outcome = match joined {
        Ok(Ok(encoded)) => match encoded {
            Ok(text) if text.len() <= ctx.node.result_limit_bytes => {
                Outcome::Succeeded { result: text }
            }
            Ok(text) => Outcome::Failed {
                error: format!(
                    "result too large: {} bytes; the limit is {} bytes",
                    text.len(),
                    ctx.node.result_limit_bytes
                ),
            },
            Err(e) => Outcome::Failed {
                error: format!("result encoding: {e}"),
            },
        },
        Ok(Err(StudyError::Cancelled)) => match flags.reason() {
            StopReason::TimeLimit => Outcome::Failed {
                error: format!(
                    "time limit: the study ran longer than {} s",
                    ctx.node.time_limit.as_secs_f64()
                ),
            },
            StopReason::Shutdown | StopReason::Unreachable | StopReason::Demoted => {
                let demote = flags.reason() == StopReason::Demoted;
                let requeued = retry_transient("giving a study back", ctx.node.lease, || {
                    ctx.store.requeue_interrupted(&id, claim, demote)
                })
                .await;
                match requeued {
                    Ok(true) => {
                        if let Ok(Some(r)) = ctx.store.get(&id).await {
                            ctx.bus.updated(&r);
                        }
                        if demote {
                            ctx.wake.notify_waiters();
                        }
                        state_change(
                            &id,
                            &row.kind,
                            Status::Running,
                            Status::Queued,
                            row.attempts,
                            Some(match flags.reason() {
                                StopReason::Shutdown => "server shutting down",
                                StopReason::Demoted => {
                                    "outlasted the quick lane; moved to the normal lane"
                                }
                                _ => "database unreachable",
                            }),
                        );
                    }
                    Ok(false) => {
                        // Cancel was requested too: record it as cancelled.
                        record(ctx, &row, &Outcome::Cancelled, started).await;
                    }
                    Err(e) => tracing::error!(study = %id, error = %e,
                        "cannot give the study back; its lease will expire and another claim take it"),
                }
                return;
            }
            StopReason::Lost => {
                tracing::warn!(study = %id, "lease lost: another node coordinates the study now");
                return;
            }
            _ => Outcome::Cancelled,
        },
        Ok(Err(e)) => Outcome::Failed {
            error: e.to_string(),
        },
        Err(e) => Outcome::Failed {
            error: format!("the study crashed: {e}"),
        },
    };
    record(ctx, &row, &outcome, started).await;
}

async fn record(ctx: &WorkerContext, row: &StudyRow, outcome: &Outcome, started: Instant) {
    let status = match outcome {
        Outcome::Succeeded { .. } => Status::Succeeded,
        Outcome::Failed { .. } => Status::Failed,
        Outcome::Cancelled => Status::Cancelled,
    };
    let error = match outcome {
        Outcome::Failed { error } => Some(error.as_str()),
        _ => None,
    };
    // A failed write must not lose the run: retry while the lease may hold (after that
    // another claim redoes the assembly from the stored chunks).
    let claim = ctx.node.claim(row.attempts);
    let written = retry_transient("recording a study", ctx.node.lease, || {
        ctx.store.finish(&row.id, claim, outcome)
    })
    .await;
    match written {
        Ok(Some(updated)) => {
            ctx.bus.updated(&updated);
            ctx.metrics
                .record_finished(status, started.elapsed().as_secs_f64());
            state_change(
                &row.id,
                &row.kind,
                Status::Running,
                status,
                row.attempts,
                error,
            );
        }
        Ok(None) => match ctx.store.get(&row.id).await {
            Ok(None) => {
                ctx.bus.publish(Change::Deleted(row.id.clone()));
                tracing::info!(study = %row.id, "study was deleted while running; outcome dropped");
            }
            _ => tracing::warn!(study = %row.id, "study no longer ours; outcome dropped"),
        },
        Err(e) => tracing::error!(study = %row.id, error = %e,
            "cannot record the outcome; the lease will expire and another claim redo it"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_hold_about_chunk_size_simulations_and_never_split_a_task() {
        let sims = [1u64; 11];
        let plan = plan_chunks(&sims, 4);
        let sizes: Vec<u64> = plan.iter().map(|p| p.1).collect();
        assert_eq!(sizes, vec![4, 4, 3]);
        assert_eq!(plan[2].0, 8..11);
        assert_eq!(plan_chunks(&sims, 0).len(), 11);
        // A whole-study task of 50 simulations stays one chunk.
        let plan = plan_chunks(&[1, 50, 1], 4);
        assert_eq!(plan, vec![(0..1, 1), (1..2, 50), (2..3, 1)]);
        assert_eq!(chunk_size(341, 1, 32), 31);
        assert_eq!(chunk_size(341, 3, 8), 8);
        assert_eq!(chunk_size(70, 1, 32), 24);
        assert_eq!(chunk_size(70, 2, 32), 18);
        assert_eq!(chunk_size(70, 20, 32), 2);
        assert_eq!(chunk_size(3, 50, 32), 1);
        assert_eq!(chunk_size(100, 0, 32), 25);
        assert_eq!(chunk_size(0, 1, 32), 1);
        assert_eq!(digest("abc"), digest("abc"));
        assert_ne!(digest("abc"), digest("abd"));
    }
}
