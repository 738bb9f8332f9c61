//! A node's compute slots: tokio tasks that claim chunks (from any study, coordinated by
//! any node) and run each on a blocking thread — the chunk's tasks fan out on rayon, never
//! on a runtime thread — under a lease renewed with the progress.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rayon::prelude::*;
use tokio::sync::{watch, Notify};

use crate::error::StudyError;
use crate::service::bus::Bus;
use crate::service::metrics::Metrics;
use crate::service::store::{
    now_ms, Backend, ChunkOutcome, ChunkRow, Claim, Lane, Liveness, Store, StoreError,
};
use crate::study::fanout::{self, Task, TaskOutput};
use crate::study::RunContext;
use crate::StudySpec;

/// How often progress is written back (and cancellation and the time limit checked); the
/// write renews the lease too.
pub const PROGRESS_INTERVAL: Duration = Duration::from_millis(250);

/// Why a run was asked to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StopReason {
    None = 0,
    User = 1,
    TimeLimit = 2,
    Shutdown = 3,
    /// The lease was lost: another claim took the work over.
    Lost = 4,
    /// The database stayed unreachable for a whole lease: the work goes back.
    Unreachable = 5,
    /// The quick lane gives up work that runs longer than it allows: the work goes back
    /// to the normal lane, the attempt not counted.
    Demoted = 6,
}

/// Longest a chunk runs on the quick lane before it is stopped and moved to the normal
/// lane (the work done so far is lost: at most this long).
pub const QUICK_CHUNK_BUDGET: Duration = Duration::from_secs(1);

/// Longest a quick-lane coordinator keeps a study before moving it to the normal lane
/// (its chunks are kept; whatever finished is reused). A backstop: a study leaves the
/// lane as soon as one of its chunks does.
pub const QUICK_STUDY_BUDGET: Duration = Duration::from_secs(10);

/// The cancel flag a running study or chunk polls, and why it was raised (first reason
/// wins).
#[derive(Debug, Default)]
pub struct RunFlags {
    pub(crate) cancel: AtomicBool,
    reason: AtomicU8,
}

impl RunFlags {
    pub fn stop(&self, reason: StopReason) {
        let _ = self.reason.compare_exchange(
            StopReason::None as u8,
            reason as u8,
            Ordering::SeqCst,
            Ordering::SeqCst,
        );
        self.cancel.store(true, Ordering::SeqCst);
    }

    pub fn reason(&self) -> StopReason {
        match self.reason.load(Ordering::SeqCst) {
            1 => StopReason::User,
            2 => StopReason::TimeLimit,
            3 => StopReason::Shutdown,
            4 => StopReason::Lost,
            5 => StopReason::Unreachable,
            6 => StopReason::Demoted,
            _ => StopReason::None,
        }
    }
}

/// Flags of the runs in this process (a study's coordination and its chunks), by study id.
#[derive(Debug, Default)]
pub struct Running {
    runs: Mutex<HashMap<String, Vec<Arc<RunFlags>>>>,
}

impl Running {
    pub(crate) fn register(&self, id: &str) -> Arc<RunFlags> {
        let flags = Arc::new(RunFlags::default());
        if let Ok(mut m) = self.runs.lock() {
            m.entry(id.to_string()).or_default().push(flags.clone());
        }
        flags
    }

    pub(crate) fn remove(&self, id: &str, flags: &Arc<RunFlags>) {
        if let Ok(mut m) = self.runs.lock() {
            if let Some(v) = m.get_mut(id) {
                v.retain(|f| !Arc::ptr_eq(f, flags));
                if v.is_empty() {
                    m.remove(id);
                }
            }
        }
    }

    /// Raise the cancel flags of a study's runs here; false when none runs here.
    pub fn stop(&self, id: &str, reason: StopReason) -> bool {
        let flags = self
            .runs
            .lock()
            .ok()
            .and_then(|m| m.get(id).cloned())
            .unwrap_or_default();
        for f in &flags {
            f.stop(reason);
        }
        !flags.is_empty()
    }
}

/// Who this node is and how it runs work.
#[derive(Debug, Clone)]
pub struct NodeSettings {
    /// The node id (a fresh UUID per process) that leases carry.
    pub id: Arc<str>,
    pub lease: Duration,
    pub max_attempts: u32,
    pub time_limit: Duration,
    pub result_limit_bytes: usize,
    /// Simulations per chunk of a fanned-out study.
    pub chunk_size: u64,
}

impl NodeSettings {
    pub fn lease_until(&self) -> i64 {
        now_ms() + i64::try_from(self.lease.as_millis()).unwrap_or(i64::MAX / 2)
    }

    /// The fencing token of work this node claimed with attempt number `attempt`.
    pub fn claim(&self, attempt: i64) -> Claim<'_> {
        Claim {
            node: &self.id,
            attempt,
        }
    }
}

/// Run a database call, retrying connection failures with back-off (100 ms doubling to
/// 2 s, by `backon`) for up to `budget` (a lease: past it the claim has lapsed anyway): a
/// retry is made only while its wait ends before the budget does. Other errors return at
/// once.
pub async fn retry_transient<T, F, Fut>(what: &str, budget: Duration, f: F) -> Result<T, StoreError>
where
    F: Fn() -> Fut,
    Fut: std::future::Future<Output = Result<T, StoreError>>,
{
    use backon::{BackoffBuilder, ExponentialBuilder, Retryable};
    let deadline = tokio::time::Instant::now() + budget;
    // Asked for the next wait only after a failed call, so the budget check sees the
    // time the calls took.
    let waits = ExponentialBuilder::new()
        .with_min_delay(Duration::from_millis(100))
        .with_max_delay(Duration::from_secs(2))
        .with_factor(2.0)
        .without_max_times()
        .build()
        .take_while(move |wait| tokio::time::Instant::now() + *wait < deadline);
    f.retry(waits)
        .when(StoreError::is_transient)
        .notify(|e, wait| tracing::warn!(error = %e, "{what}: retrying in {wait:?}"))
        .await
}

/// What coordinators and compute slots need.
#[derive(Clone)]
pub struct WorkerContext {
    pub store: Store,
    pub running: Arc<Running>,
    /// Studies were submitted (in this process).
    pub wake: Arc<Notify>,
    /// Chunks were planned (in this process).
    pub chunks_planned: Arc<Notify>,
    /// A chunk finished (in this process).
    pub chunk_finished: Arc<Notify>,
    pub specs: Arc<SpecCache>,
    pub metrics: Arc<Metrics>,
    pub bus: Bus,
    pub node: NodeSettings,
    /// The quick lane's own threads: its chunks never queue behind the long simulations
    /// that occupy the global rayon pool.
    pub quick_pool: Option<Arc<rayon::ThreadPool>>,
}

impl WorkerContext {
    /// How long an idle loop sleeps before asking the database again. New work wakes it
    /// at once — in memory, and on PostgreSQL through LISTEN/NOTIFY from other nodes —
    /// so the poll is only the backstop for a lost notification or an expired lease.
    pub fn idle_poll(&self) -> Duration {
        match self.store.backend() {
            Backend::Postgres => Duration::from_millis(500),
            Backend::Sqlite => Duration::from_secs(1),
        }
    }
}

/// A run on a blocking thread, awaited in steps: `Tick` every [`PROGRESS_INTERVAL`]
/// (the caller's progress write, which renews the lease), `Done` with the run's result.
/// When the node begins to stop, the run's flags are raised with `Shutdown`; the run
/// notices within a progress interval.
pub(crate) struct Drive<'a, T> {
    job: std::pin::Pin<Box<tokio::task::JoinHandle<T>>>,
    flags: &'a RunFlags,
    shutdown: &'a mut watch::Receiver<bool>,
    shutdown_seen: bool,
    tick: tokio::time::Interval,
}

pub(crate) enum Step<T> {
    Tick,
    Done(Result<T, tokio::task::JoinError>),
}

impl<'a, T> Drive<'a, T> {
    pub(crate) fn new(
        job: tokio::task::JoinHandle<T>,
        flags: &'a RunFlags,
        shutdown: &'a mut watch::Receiver<bool>,
    ) -> Self {
        let mut tick = tokio::time::interval(PROGRESS_INTERVAL);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let shutdown_seen = *shutdown.borrow();
        if shutdown_seen {
            flags.stop(StopReason::Shutdown);
        }
        Self {
            job: Box::pin(job),
            flags,
            shutdown,
            shutdown_seen,
            tick,
        }
    }

    pub(crate) async fn next(&mut self) -> Step<T> {
        loop {
            tokio::select! {
                r = &mut self.job => return Step::Done(r),
                _ = self.tick.tick() => return Step::Tick,
                r = self.shutdown.changed(), if !self.shutdown_seen => {
                    if r.is_err() || *self.shutdown.borrow() {
                        self.shutdown_seen = true;
                        self.flags.stop(StopReason::Shutdown);
                    }
                }
            }
        }
    }
}

/// The loop of a coordinator or a compute slot: claim work, run it, repeat until
/// shutdown. Idle, it waits for `wake` — registered before each claim, so work announced
/// meanwhile still wakes it —, the poll interval, or shutdown.
pub(crate) async fn claim_loop<T, C, CF, R, RF>(
    role: &'static str,
    n: usize,
    ctx: &WorkerContext,
    wake: &Notify,
    mut shutdown: watch::Receiver<bool>,
    claim: C,
    run: R,
) where
    C: Fn() -> CF,
    CF: std::future::Future<Output = Result<Option<T>, StoreError>>,
    R: Fn(T, watch::Receiver<bool>) -> RF,
    RF: std::future::Future<Output = ()>,
{
    tracing::debug!(role, n, "started");
    loop {
        if *shutdown.borrow() {
            break;
        }
        let woken = wake.notified();
        tokio::pin!(woken);
        woken.as_mut().enable();
        match claim().await {
            Ok(Some(work)) => run(work, shutdown.clone()).await,
            Ok(None) => {
                tokio::select! {
                    _ = woken => {}
                    _ = tokio::time::sleep(ctx.idle_poll()) => {}
                    _ = shutdown.changed() => {}
                }
            }
            Err(e) => {
                tracing::error!(role, n, error = %e, "cannot claim work");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
    tracing::debug!(role, n, "stopped");
}

/// One compute slot: claim a chunk (of `lane`), run it, record it, repeat until
/// shutdown.
pub async fn run_slot(n: usize, ctx: WorkerContext, shutdown: watch::Receiver<bool>, lane: Lane) {
    let claim = || {
        ctx.store.claim_chunk(
            &ctx.node.id,
            ctx.node.lease_until(),
            ctx.node.max_attempts,
            lane,
        )
    };
    let run = |chunk, shutdown| run_chunk(&ctx, chunk, shutdown, lane);
    claim_loop(
        match lane {
            Lane::Normal => "compute slot",
            Lane::Quick => "quick compute slot",
        },
        n,
        &ctx,
        &ctx.chunks_planned,
        shutdown,
        claim,
        run,
    )
    .await;
}

/// Why a claimed chunk cannot run.
enum LoadError {
    /// The database is unreachable: give the chunk back.
    Transient(StoreError),
    /// The chunk itself is unusable: it fails.
    Bad(String),
}

/// Parsed specs of the studies this node runs chunks of: a study's spec never changes,
/// and a sweep may have thousands of chunks.
#[derive(Debug, Default)]
pub struct SpecCache {
    specs: Mutex<HashMap<String, Arc<StudySpec>>>,
}

impl SpecCache {
    const CAPACITY: usize = 64;

    fn get(&self, id: &str) -> Option<Arc<StudySpec>> {
        self.specs.lock().ok()?.get(id).cloned()
    }

    fn put(&self, id: &str, spec: Arc<StudySpec>) {
        if let Ok(mut m) = self.specs.lock() {
            if m.len() >= Self::CAPACITY {
                m.clear();
            }
            m.insert(id.to_string(), spec);
        }
    }
}

/// The spec and tasks of a claimed chunk.
async fn load(
    ctx: &WorkerContext,
    chunk: &ChunkRow,
) -> Result<(Arc<StudySpec>, Vec<Task>), LoadError> {
    let spec = match ctx.specs.get(&chunk.study_id) {
        Some(spec) => spec,
        None => {
            let row = retry_transient("reading a chunk's study", ctx.node.lease, || {
                ctx.store.get(&chunk.study_id)
            })
            .await
            .map_err(|e| {
                if e.is_transient() {
                    LoadError::Transient(e)
                } else {
                    LoadError::Bad(e.to_string())
                }
            })?
            .ok_or_else(|| LoadError::Bad("the study was deleted".to_string()))?;
            let spec = serde_json::from_str::<serde_json::Value>(&row.spec)
                .map_err(|e| e.to_string())
                .and_then(|v| StudySpec::from_value(v).map_err(|e| e.to_string()))
                .map(|s| Arc::new(s.into_inner()))
                .map_err(|e| LoadError::Bad(format!("the stored spec is no longer valid: {e}")))?;
            ctx.specs.put(&chunk.study_id, spec.clone());
            spec
        }
    };
    let tasks: Vec<Task> = serde_json::from_str(&chunk.tasks).map_err(|e| {
        LoadError::Bad(format!(
            "chunk {}/{}: unreadable tasks: {e}",
            chunk.batch, chunk.idx
        ))
    })?;
    Ok((spec, tasks))
}

/// Run the tasks of a chunk in parallel; `done` counts finished simulations.
pub fn run_tasks(
    spec: &StudySpec,
    tasks: &[Task],
    cancel: &AtomicBool,
    done: &AtomicU64,
) -> Result<Vec<TaskOutput>, StudyError> {
    // A whole-study task reports its own progress; task outputs count when they finish.
    let inner = AtomicU64::new(0);
    let finished = AtomicU64::new(0);
    let report = || {
        let d = finished
            .load(Ordering::Relaxed)
            .max(inner.load(Ordering::Relaxed));
        done.fetch_max(d, Ordering::Relaxed);
    };
    let progress = |d: u64, _t: u64| {
        inner.fetch_max(d, Ordering::Relaxed);
        report();
    };
    let rc = RunContext {
        progress: &progress,
        cancel,
    };
    tasks
        .par_iter()
        .map(|task| {
            rc.check()?;
            let out = fanout::run_task(spec, task, &rc)?;
            finished.fetch_add(fanout::task_simulations(spec, task), Ordering::Relaxed);
            report();
            Ok(out)
        })
        .collect()
}

async fn run_chunk(
    ctx: &WorkerContext,
    chunk: ChunkRow,
    mut shutdown: watch::Receiver<bool>,
    lane: Lane,
) {
    let claim = ctx.node.claim(chunk.attempts);
    let (spec, tasks) = match load(ctx, &chunk).await {
        Ok(x) => x,
        Err(LoadError::Bad(error)) => {
            finish_chunk(ctx, &chunk, ChunkOutcome::Failed { error }).await;
            return;
        }
        Err(LoadError::Transient(e)) => {
            tracing::warn!(study = %chunk.study_id, error = %e, "database unreachable; chunk given back");
            let _ = ctx.store.requeue_chunk(chunk.seq, claim, false).await;
            return;
        }
    };
    tracing::debug!(study = %chunk.study_id, batch = chunk.batch, chunk = chunk.idx,
        tasks = tasks.len(), attempt = chunk.attempts, "chunk started");
    let flags = ctx.running.register(&chunk.study_id);
    let done = Arc::new(AtomicU64::new(0));
    let pool = match lane {
        Lane::Quick => ctx.quick_pool.clone(),
        Lane::Normal => None,
    };
    let started = std::time::Instant::now();
    let job = {
        let flags = flags.clone();
        let done = done.clone();
        // The outputs are encoded on the blocking thread too (a whole-study output may be
        // megabytes).
        tokio::task::spawn_blocking(move || {
            let t0 = std::time::Instant::now();
            let work = || run_tasks(&spec, &tasks, &flags.cancel, &done);
            let r = match &pool {
                Some(p) => p.install(work),
                None => work(),
            };
            tracing::debug!(
                tasks = tasks.len(),
                compute_ms = t0.elapsed().as_secs_f64() * 1e3,
                "chunk computed"
            );
            r.map(|outputs| {
                serde_json::to_string(&outputs).map_err(|e| format!("chunk output encoding: {e}"))
            })
        })
    };
    let mut run = Drive::new(job, &flags, &mut shutdown);
    let joined = loop {
        match run.next().await {
            Step::Done(r) => break r,
            Step::Tick => {
                if lane == Lane::Quick && started.elapsed() > QUICK_CHUNK_BUDGET {
                    flags.stop(StopReason::Demoted);
                }
                let d = done.load(Ordering::Relaxed);
                match ctx
                    .store
                    .renew_chunk(chunk.seq, claim, ctx.node.lease_until(), d)
                    .await
                {
                    Ok(Liveness::Continue) => {}
                    Ok(Liveness::Stop) => flags.stop(StopReason::Lost),
                    Err(e) => tracing::warn!(study = %chunk.study_id, error = %e,
                        "cannot renew a chunk lease"),
                }
            }
        }
    };
    ctx.running.remove(&chunk.study_id, &flags);
    let outcome = match joined {
        Ok(Ok(Ok(output))) => ChunkOutcome::Done { output },
        Ok(Ok(Err(error))) => ChunkOutcome::Failed { error },
        Ok(Err(StudyError::Cancelled)) => {
            match flags.reason() {
                StopReason::Shutdown => {
                    if let Err(e) = ctx.store.requeue_chunk(chunk.seq, claim, false).await {
                        tracing::error!(study = %chunk.study_id, error = %e, "cannot requeue a chunk");
                    }
                }
                StopReason::Demoted => {
                    match ctx.store.requeue_chunk(chunk.seq, claim, true).await {
                        Ok(_) => {
                            tracing::info!(study = %chunk.study_id, batch = chunk.batch,
                                chunk = chunk.idx, "chunk outlasted the quick lane; moved to the normal lane");
                            ctx.chunks_planned.notify_waiters();
                        }
                        Err(e) => tracing::error!(study = %chunk.study_id, error = %e,
                            "cannot move a chunk to the normal lane; its lease will expire"),
                    }
                }
                // Cancelled, deleted or taken over: the coordinator (or the new owner)
                // accounts for the chunk; nothing of ours is to be written.
                _ => tracing::debug!(study = %chunk.study_id, chunk = chunk.idx, "chunk stopped"),
            }
            return;
        }
        Ok(Err(e)) => ChunkOutcome::Failed {
            error: e.to_string(),
        },
        Err(e) => ChunkOutcome::Failed {
            error: format!("the chunk crashed: {e}"),
        },
    };
    finish_chunk(ctx, &chunk, outcome).await;
}

async fn finish_chunk(ctx: &WorkerContext, chunk: &ChunkRow, outcome: ChunkOutcome) {
    // A failed write must not lose the run: retry while the lease may still hold (after
    // that another run takes the chunk over).
    let claim = ctx.node.claim(chunk.attempts);
    let written = retry_transient("recording a chunk", ctx.node.lease, || {
        ctx.store.finish_chunk(chunk.seq, claim, &outcome)
    })
    .await;
    match written {
        Ok(true) => {
            ctx.metrics
                .record_chunk(matches!(outcome, ChunkOutcome::Done { .. }));
            ctx.chunk_finished.notify_waiters();
        }
        Ok(false) => tracing::info!(study = %chunk.study_id, chunk = chunk.idx,
            "chunk no longer ours (taken over or cancelled); outcome dropped"),
        Err(e) => tracing::error!(study = %chunk.study_id, error = %e,
            "cannot record a chunk; its lease will expire and another run redo it"),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicU32;

    use super::*;

    /// Calls `retry_transient` with `budget` on a call that fails `fails` times with
    /// `error`, then succeeds; the result and the number of calls made.
    async fn retried(
        budget: Duration,
        fails: u32,
        error: fn() -> StoreError,
    ) -> (Result<u32, StoreError>, u32) {
        let calls = AtomicU32::new(0);
        let r = retry_transient("test", budget, || async {
            let n = calls.fetch_add(1, Ordering::SeqCst);
            if n < fails {
                Err(error())
            } else {
                Ok(n)
            }
        })
        .await;
        (r, calls.load(Ordering::SeqCst))
    }

    #[tokio::test]
    async fn transient_failures_are_retried_with_back_off_within_the_budget() {
        let transient = || StoreError::Db(sqlx::Error::PoolTimedOut);
        let started = tokio::time::Instant::now();
        let (r, calls) = retried(Duration::from_secs(30), 3, transient).await;
        assert_eq!((r.ok(), calls), (Some(3), 4));
        // 100 + 200 + 400 ms of back-off.
        let took = started.elapsed();
        assert!(took >= Duration::from_millis(700), "{took:?}");
        assert!(took < Duration::from_secs(5), "{took:?}");
        // Past the budget the last error is returned: waits of 100 and 200 ms fit in
        // 350 ms, the next one (400 ms) would not.
        let (r, calls) = retried(Duration::from_millis(350), 10, transient).await;
        assert!(r.is_err_and(|e| e.is_transient()));
        assert_eq!(calls, 3);
        // Other errors are not retried.
        let (r, calls) = retried(Duration::from_secs(30), 1, || {
            StoreError::Corrupt("x".into())
        })
        .await;
        assert!(r.is_err());
        assert_eq!(calls, 1);
    }
}
