//! Chunks: the pieces of a fanned-out study that any node may claim.
//!
//! A coordinator writes the chunks of one batch (`ensure_batch`, idempotent so a node
//! taking the study over after its coordinator died finds the finished ones), compute
//! slots on every node claim them under a lease, renew it with their progress, and finish
//! them; every write of a claimed chunk is fenced by the claiming node, so a node whose
//! lease was taken over cannot overwrite the new owner's work.

use serde::Serialize;
use sqlx::FromRow;

use super::{
    channel, int, now, reader, writer, Claim, Lane, Liveness, Store, StoreError,
    QUICK_MAX_SIMULATIONS,
};

/// A chunk to be stored.
#[derive(Debug, Clone)]
pub struct NewChunk {
    pub idx: i64,
    /// JSON array of the chunk's tasks.
    pub tasks: String,
    pub simulations: u64,
}

impl NewChunk {
    /// Bytes of the task list kept in the database.
    fn bytes(&self) -> i64 {
        self.tasks.len() as i64
    }
}

/// A claimed chunk: what a compute slot needs to run it.
#[derive(Debug, Clone, FromRow)]
pub struct ChunkRow {
    pub seq: i64,
    pub study_id: String,
    pub batch: i64,
    pub idx: i64,
    pub tasks: String,
    pub simulations: i64,
    pub attempts: i64,
    /// Claimable by the quick lane.
    pub quick: bool,
}

/// A chunk as the API shows it (no tasks, no output).
#[derive(Debug, Clone, FromRow, Serialize, schemars::JsonSchema)]
pub struct ChunkInfo {
    /// Batch of the study's driver (an optimization has one per iteration).
    #[schemars(range(min = 0))]
    pub batch: i64,
    #[serde(rename = "index")]
    #[schemars(range(min = 0))]
    pub idx: i64,
    pub status: ChunkStatus,
    #[schemars(range(min = 0))]
    pub simulations: i64,
    /// Simulations finished in the current run.
    #[serde(rename = "done")]
    #[schemars(range(min = 0))]
    pub progress_done: i64,
    /// Runs started; more than 1 after a node died holding the chunk.
    #[schemars(range(min = 0))]
    pub attempts: i64,
    /// Id of the node that ran (or runs) the chunk.
    #[serde(rename = "node")]
    pub node_id: Option<String>,
    #[serde(skip)]
    pub lease_expires_ms: Option<i64>,
    pub error: Option<String>,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time")]
    pub created_at: String,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time_or_null")]
    pub started_at: Option<String>,
    #[schemars(schema_with = "crate::service::openapi::schema::date_time_or_null")]
    pub finished_at: Option<String>,
}

/// State of a chunk (the `status` column, TEXT); its names come from `strum`.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Serialize,
    strum::IntoStaticStr,
    strum::EnumString,
    strum::VariantArray,
    sqlx::Type,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
#[schemars(description = "State of a chunk.")]
#[strum(serialize_all = "lowercase")]
#[sqlx(type_name = "TEXT", rename_all = "lowercase")]
pub enum ChunkStatus {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

impl ChunkStatus {
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

/// How a chunk run ended.
#[derive(Debug, Clone)]
pub enum ChunkOutcome {
    /// JSON array of the task outputs.
    Done {
        output: String,
    },
    Failed {
        error: String,
    },
}

/// Where one batch of a study stands.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BatchState {
    pub total: i64,
    pub done: i64,
    /// The first chunk that ended without output.
    pub ended: Option<ChunkEnd>,
    /// Chunks that are not (or no longer) quick.
    pub slow: i64,
}

/// How the first chunk of a batch that ended without output ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ChunkEnd {
    Failed { idx: i64, error: String },
    Cancelled { idx: i64 },
}

impl BatchState {
    pub fn complete(&self) -> bool {
        self.total > 0 && self.done == self.total
    }
}

const CLAIMED: &str = "seq, study_id, batch, idx, tasks, simulations, attempts, quick";

impl Store {
    /// Store batch `batch` of `study` as `chunks` unless it was planned before; a batch
    /// planned before must have the same `digest` (of its whole task list: a deterministic
    /// study plans the same tasks on every run), and keeps its first split into chunks.
    /// Only the study's current claim may plan (`Fenced` otherwise). Returns whether the
    /// batch was created now.
    ///
    /// Chunks are served in order of a virtual time counted in simulations (fair
    /// queuing): a batch's chunks start where the next waiting chunk starts, so a
    /// study planned now shares the slots evenly, simulation for simulation, with the
    /// studies already waiting — a quick study is not starved behind a 10⁵-simulation
    /// grid, nor the grid by a stream of quick ones.
    ///
    /// `quick`: the study is quick; its chunks of at most [`QUICK_MAX_SIMULATIONS`]
    /// simulations may then run on the quick lane too.
    pub async fn ensure_batch(
        &self,
        study: &str,
        claim: Claim<'_>,
        batch: i64,
        digest: &str,
        chunks: &[NewChunk],
        quick: bool,
    ) -> Result<bool, StoreError> {
        let created = self
            .insert_batch(study, claim, batch, digest, chunks, quick)
            .await?;
        if created {
            self.notify(channel::CHUNKS).await;
        }
        Ok(created)
    }

    async fn insert_batch(
        &self,
        study: &str,
        claim: Claim<'_>,
        batch: i64,
        digest: &str,
        chunks: &[NewChunk],
        quick: bool,
    ) -> Result<bool, StoreError> {
        let owner = format!(
            "SELECT id FROM studies \
             WHERE id = $1 AND status = 'running' AND node_id = $2 AND attempts = $3{}",
            self.backend().row_lock()
        );
        writer!(self, |db| {
            let mut tx = db.begin().await?;
            // Holding the study row: a takeover or the reaper cannot end the claim while
            // we plan, and a claim that has ended plans nothing.
            let ours: Option<(String,)> = sqlx::query_as(&owner)
                .bind(study)
                .bind(claim.node)
                .bind(claim.attempt)
                .fetch_optional(&mut *tx)
                .await?;
            if ours.is_none() {
                return Err(StoreError::Fenced(format!("study {study}")));
            }
            let created = sqlx::query(
                "INSERT INTO batches (study_id, batch, digest, chunks, created_at) \
                 VALUES ($1, $2, $3, $4, $5) ON CONFLICT (study_id, batch) DO NOTHING",
            )
            .bind(study)
            .bind(batch)
            .bind(digest)
            .bind(chunks.len() as i64)
            .bind(now())
            .execute(&mut *tx)
            .await?
            .rows_affected()
                > 0;
            if !created {
                let (stored,): (String,) =
                    sqlx::query_as("SELECT digest FROM batches WHERE study_id = $1 AND batch = $2")
                        .bind(study)
                        .bind(batch)
                        .fetch_one(&mut *tx)
                        .await?;
                if stored != digest {
                    return Err(StoreError::Corrupt(format!(
                        "batch {batch} of study {study} was planned with other tasks before \
                         (digest {stored}, now {digest})"
                    )));
                }
                tx.commit().await?;
                return Ok(false);
            }
            let (base,): (i64,) = sqlx::query_as(
                "SELECT CAST(COALESCE( \
                     (SELECT MIN(vt - simulations) FROM chunks WHERE status = 'queued'), \
                     (SELECT MAX(vt) FROM chunks), 0) AS BIGINT)",
            )
            .fetch_one(&mut *tx)
            .await?;
            // `vt` is a chunk's finish tag: its batch starts at the start tag of the next
            // chunk waiting (or, with none waiting, after everything so far).
            let created_at = now();
            let mut vt = base;
            // Multi-row inserts of at most 500 rows (7 parameters each: well inside both
            // engines' limits).
            for part in chunks.chunks(500) {
                let mut q = sqlx::QueryBuilder::new(
                    "INSERT INTO chunks (study_id, batch, idx, status, tasks, simulations, vt, \
                         created_at, quick) ",
                );
                q.push_values(part, |mut row, c| {
                    vt += int(c.simulations);
                    row.push_bind(study)
                        .push_bind(batch)
                        .push_bind(c.idx)
                        .push_bind("queued")
                        .push_bind(c.tasks.as_str())
                        .push_bind(int(c.simulations))
                        .push_bind(vt)
                        .push_bind(created_at.as_str())
                        .push_bind(quick && c.simulations <= QUICK_MAX_SIMULATIONS);
                });
                q.build().execute(&mut *tx).await?;
            }
            sqlx::query("UPDATE studies SET stored_bytes = stored_bytes + $1 WHERE id = $2")
                .bind(chunks.iter().map(NewChunk::bytes).sum::<i64>())
                .bind(study)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(true)
        })
    }

    /// Atomically take the chunk of `lane` with the smallest virtual time (see
    /// `ensure_batch`) that is queued, or running under an expired lease and not out of
    /// attempts, for `node` until `lease_until_ms`.
    pub async fn claim_chunk(
        &self,
        node: &str,
        lease_until_ms: i64,
        max_attempts: u32,
        lane: Lane,
    ) -> Result<Option<ChunkRow>, StoreError> {
        let q = self.claim_sql("chunks", lane, "", "vt, seq", CLAIMED, "");
        self.claim_row(&q, node, lease_until_ms, max_attempts).await
    }

    /// Heartbeat of a claimed chunk: extend the lease, write the progress. `Stop` when
    /// the chunk is no longer `node`'s (taken over, cancelled, deleted) or its study was
    /// asked to cancel.
    pub async fn renew_chunk(
        &self,
        seq: i64,
        claim: Claim<'_>,
        lease_until_ms: i64,
        done: u64,
    ) -> Result<Liveness, StoreError> {
        let row: Option<(Option<bool>,)> = writer!(self, |db| {
            sqlx::query_as(
                "UPDATE chunks SET progress_done = $1, lease_expires_ms = $2 \
                 WHERE seq = $3 AND status = 'running' AND node_id = $4 AND attempts = $5 \
                 RETURNING (SELECT s.cancel_requested FROM studies s WHERE s.id = chunks.study_id)",
            )
            .bind(int(done))
            .bind(lease_until_ms)
            .bind(seq)
            .bind(claim.node)
            .bind(claim.attempt)
            .fetch_optional(db)
            .await?
        });
        Ok(match row {
            Some((Some(false),)) => Liveness::Continue,
            _ => Liveness::Stop,
        })
    }

    /// Record the end of `node`'s run of a chunk; false when it is no longer `node`'s
    /// (the outcome is dropped: exactly one run completes a chunk).
    pub async fn finish_chunk(
        &self,
        seq: i64,
        claim: Claim<'_>,
        outcome: &ChunkOutcome,
    ) -> Result<bool, StoreError> {
        let (status, output, error) = match outcome {
            ChunkOutcome::Done { output } => (ChunkStatus::Done, Some(output.as_str()), None),
            ChunkOutcome::Failed { error } => (ChunkStatus::Failed, None, Some(error.as_str())),
        };
        let r = writer!(self, |db| {
            sqlx::query(
                "UPDATE chunks SET status = $1, output = $2, error = $3, finished_at = $4, \
                     lease_expires_ms = NULL, \
                     progress_done = CASE WHEN $1 = 'done' THEN simulations ELSE progress_done END \
                 WHERE seq = $5 AND status = 'running' AND node_id = $6 AND attempts = $7",
            )
            .bind(status.as_str())
            .bind(output)
            .bind(error)
            .bind(now())
            .bind(seq)
            .bind(claim.node)
            .bind(claim.attempt)
            .execute(db)
            .await?
            .rows_affected()
        });
        if r > 0 {
            self.notify(channel::CHUNK_DONE).await;
        }
        Ok(r > 0)
    }

    /// `node`'s run of a chunk was interrupted (graceful stop, or the quick lane giving
    /// up a chunk that runs longer than it allows: `demote`): back to the queue, the
    /// attempt not counted. A demoted chunk is no longer quick.
    pub async fn requeue_chunk(
        &self,
        seq: i64,
        claim: Claim<'_>,
        demote: bool,
    ) -> Result<bool, StoreError> {
        let r = writer!(self, |db| {
            sqlx::query(
                "UPDATE chunks SET status = 'queued', progress_done = 0, lease_expires_ms = NULL, \
                     attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END, \
                     quick = CASE WHEN $4 THEN FALSE ELSE quick END \
                 WHERE seq = $1 AND status = 'running' AND node_id = $2 AND attempts = $3",
            )
            .bind(seq)
            .bind(claim.node)
            .bind(claim.attempt)
            .bind(demote)
            .execute(db)
            .await?
            .rows_affected()
        });
        if r > 0 {
            self.notify(channel::CHUNKS).await;
        }
        Ok(r > 0)
    }

    /// Where batch `batch` of `study` stands.
    pub async fn batch_state(&self, study: &str, batch: i64) -> Result<BatchState, StoreError> {
        let rows: Vec<(ChunkStatus, bool, i64)> = reader!(self, |db| {
            sqlx::query_as(
                "SELECT status, quick, COUNT(*) FROM chunks WHERE study_id = $1 AND batch = $2 \
                 GROUP BY status, quick",
            )
            .bind(study)
            .bind(batch)
            .fetch_all(db)
            .await?
        });
        let mut state = BatchState::default();
        // (A batch always has at least one chunk: the planner never stores empty ones.)
        let mut bad = false;
        for (status, quick, n) in rows {
            state.total += n;
            if !quick {
                state.slow += n;
            }
            match status {
                ChunkStatus::Done => state.done += n,
                ChunkStatus::Failed | ChunkStatus::Cancelled => bad = true,
                ChunkStatus::Queued | ChunkStatus::Running => {}
            }
        }
        if bad {
            let first: Option<(i64, Option<String>, ChunkStatus)> = reader!(self, |db| {
                sqlx::query_as(
                    "SELECT idx, error, status FROM chunks \
                     WHERE study_id = $1 AND batch = $2 AND status IN ('failed', 'cancelled') \
                     ORDER BY idx LIMIT 1",
                )
                .bind(study)
                .bind(batch)
                .fetch_optional(db)
                .await?
            });
            state.ended = first.map(|(idx, error, status)| match status {
                ChunkStatus::Cancelled => ChunkEnd::Cancelled { idx },
                _ => ChunkEnd::Failed {
                    idx,
                    error: error.unwrap_or_else(|| "failed without a message".into()),
                },
            });
        }
        Ok(state)
    }

    /// Outputs of the chunks of a batch, by index (only finished chunks).
    pub async fn batch_outputs(
        &self,
        study: &str,
        batch: i64,
    ) -> Result<Vec<(i64, String)>, StoreError> {
        let rows: Vec<(i64, Option<String>)> = reader!(self, |db| sqlx::query_as(
            "SELECT idx, output FROM chunks \
             WHERE study_id = $1 AND batch = $2 AND status = 'done' ORDER BY idx",
        )
        .bind(study)
        .bind(batch)
        .fetch_all(db)
        .await?);
        rows.into_iter()
            .map(|(i, o)| {
                o.map(|o| (i, o)).ok_or_else(|| {
                    StoreError::Corrupt(format!("chunk {batch}/{i} of {study} has no output"))
                })
            })
            .collect()
    }

    /// Simulations finished in the chunks of `study` (done chunks and the progress of
    /// running ones).
    pub async fn chunk_progress(&self, study: &str) -> Result<u64, StoreError> {
        let (n,): (i64,) = reader!(self, |db| {
            sqlx::query_as(
            "SELECT CAST(COALESCE(SUM(progress_done), 0) AS BIGINT) FROM chunks WHERE study_id = $1",
        )
        .bind(study)
        .fetch_one(db)
        .await?
        });
        Ok(u64::try_from(n).unwrap_or(0))
    }

    /// The chunks of a study, in plan order.
    pub async fn chunks_of(&self, study: &str) -> Result<Vec<ChunkInfo>, StoreError> {
        Ok(reader!(self, |db| sqlx::query_as(
            "SELECT batch, idx, status, simulations, progress_done, attempts, node_id, \
                 lease_expires_ms, error, created_at, started_at, finished_at \
             FROM chunks WHERE study_id = $1 ORDER BY batch, idx",
        )
        .bind(study)
        .fetch_all(db)
        .await?))
    }

    /// Number of chunks in each state.
    pub async fn chunk_counts(&self) -> Result<Vec<(String, i64)>, StoreError> {
        Ok(reader!(self, |db| sqlx::query_as(
            "SELECT status, COUNT(*) FROM chunks GROUP BY status ORDER BY status"
        )
        .fetch_all(db)
        .await?))
    }
}
