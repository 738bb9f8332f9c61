//! Leases and claims of studies: claim the oldest claimable study, renew the lease,
//! finish the run, put an interrupted one back, recover after a crash, and reap work
//! whose lease expired. Every write of claimed work is fenced by its [`Claim`].

use sqlx::FromRow;

use super::types::COLUMNS;
use super::{
    channel, int, now, now_ms, writer, Claim, Lane, Liveness, Outcome, Status, Store, StoreError,
    StudyRow, END_CHUNKS,
};

impl Store {
    /// Atomically take the oldest study that is queued, or running under a lease that
    /// expired (its node stopped heartbeating) and not out of attempts: it becomes
    /// `running` under `node`'s lease until `lease_until_ms`, counting the attempt.
    pub async fn claim_study(
        &self,
        node: &str,
        lease_until_ms: i64,
        max_attempts: u32,
        lane: Lane,
    ) -> Result<Option<StudyRow>, StoreError> {
        // A study asked to cancel is not run again: the reaper ends it.
        let q = self.claim_sql(
            "studies",
            lane,
            "AND cancel_requested = FALSE",
            "seq",
            COLUMNS,
            // A run starts without the best so far of an earlier one.
            ", progress_best = NULL",
        );
        self.claim_row(&q, node, lease_until_ms, max_attempts).await
    }

    /// The claim of leased work in `table`: the first row of `lane` by `order` that is
    /// queued, or running under an expired lease with attempts left (and `extra`),
    /// becomes `running` under the claimer's lease, counting the attempt. Binds, in
    /// [`Store::claim_row`]: now, node, lease deadline, now [ms], attempt cap.
    pub(crate) fn claim_sql(
        &self,
        table: &str,
        lane: Lane,
        extra: &str,
        order: &str,
        returning: &str,
        reset: &str,
    ) -> String {
        format!(
            "UPDATE {table} SET status = 'running', attempts = attempts + 1, started_at = $1, \
                 progress_done = 0{reset}, node_id = $2, lease_expires_ms = $3 \
             WHERE seq = (SELECT seq FROM {table} \
                 WHERE {} AND (status = 'queued' \
                    OR (status = 'running' AND lease_expires_ms < $4 AND attempts < $5 {extra})) \
                 ORDER BY {order} LIMIT 1{}) \
             RETURNING {returning}",
            lane.filter(),
            self.backend().claim_lock()
        )
    }

    /// Run a [`Store::claim_sql`] statement.
    pub(crate) async fn claim_row<T>(
        &self,
        sql: &str,
        node: &str,
        lease_until_ms: i64,
        max_attempts: u32,
    ) -> Result<Option<T>, StoreError>
    where
        T: for<'r> FromRow<'r, sqlx::sqlite::SqliteRow>
            + for<'r> FromRow<'r, sqlx::postgres::PgRow>
            + Send
            + Unpin,
    {
        Ok(writer!(self, |db| sqlx::query_as(sql)
            .bind(now())
            .bind(node)
            .bind(lease_until_ms)
            .bind(now_ms())
            .bind(i64::from(max_attempts))
            .fetch_optional(db)
            .await?))
    }

    /// Heartbeat of a coordinated study: extend `node`'s lease and write the progress.
    /// `Stop` when cancel was requested, or the study is gone or no longer `node`'s.
    pub async fn renew_study(
        &self,
        id: &str,
        claim: Claim<'_>,
        lease_until_ms: i64,
        done: u64,
        total: u64,
        best: Option<&str>,
    ) -> Result<Liveness, StoreError> {
        let row: Option<(bool,)> = writer!(self, |db| {
            sqlx::query_as(
                "UPDATE studies SET progress_done = $1, progress_total = $2, lease_expires_ms = $3, \
                     progress_best = COALESCE($7, progress_best) \
                 WHERE id = $4 AND status = 'running' AND node_id = $5 AND attempts = $6 \
                 RETURNING cancel_requested",
            )
            .bind(int(done))
            .bind(int(total))
            .bind(lease_until_ms)
            .bind(id)
            .bind(claim.node)
            .bind(claim.attempt)
            .bind(best)
            .fetch_optional(db)
            .await?
        });
        Ok(match row {
            Some((false,)) => Liveness::Continue,
            _ => Liveness::Stop,
        })
    }

    /// Record the end of `node`'s run: state, error and result in one transaction; chunks
    /// still waiting are cancelled and stored chunk outputs dropped (the result holds
    /// them). Returns the updated row, or `None` when the study is no longer running under
    /// `node` (deleted, or taken over after the lease expired).
    pub async fn finish(
        &self,
        id: &str,
        claim: Claim<'_>,
        outcome: &Outcome,
    ) -> Result<Option<StudyRow>, StoreError> {
        let (status, error) = match outcome {
            Outcome::Succeeded { .. } => (Status::Succeeded, None),
            Outcome::Failed { error } => (Status::Failed, Some(error.clone())),
            Outcome::Cancelled => (Status::Cancelled, None),
        };
        let update = format!(
            "UPDATE studies SET status = $1, error = $2, finished_at = $3, lease_expires_ms = NULL, \
                 progress_done = CASE WHEN $4 THEN progress_total ELSE progress_done END \
             WHERE id = $5 AND status = 'running' AND node_id = $6 AND attempts = $7 \
             RETURNING {COLUMNS}"
        );
        writer!(self, |db| {
            let mut tx = db.begin().await?;
            let row: Option<StudyRow> = sqlx::query_as(&update)
                .bind(status.as_str())
                .bind(error)
                .bind(now())
                .bind(status == Status::Succeeded)
                .bind(id)
                .bind(claim.node)
                .bind(claim.attempt)
                .fetch_optional(&mut *tx)
                .await?;
            if row.is_none() {
                tx.rollback().await?;
                return Ok(None);
            }
            let mut row = row;
            if let Outcome::Succeeded { result } = outcome {
                sqlx::query(
                    "INSERT INTO results (study_id, body) VALUES ($1, $2) \
                     ON CONFLICT (study_id) DO UPDATE SET body = excluded.body",
                )
                .bind(id)
                .bind(result)
                .execute(&mut *tx)
                .await?;
                let added = result.len() as i64;
                sqlx::query("UPDATE studies SET stored_bytes = stored_bytes + $1 WHERE id = $2")
                    .bind(added)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                if let Some(r) = row.as_mut() {
                    r.stored_bytes += added;
                }
            }
            sqlx::query(END_CHUNKS)
                .bind(now())
                .bind(id)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(row)
        })
    }

    /// Single-node start (SQLite: one server per file): everything left `running` by a
    /// dead process is released — studies go back to the queue (attempts kept) or fail
    /// when out of attempts, chunks go back to the queue. Returns (requeued, failed)
    /// studies. Never called on PostgreSQL, where other nodes may be alive: there a dead
    /// node's work is taken over when its leases expire.
    pub async fn recover(&self, max_attempts: u32) -> Result<(u64, u64), StoreError> {
        writer!(self, |db| {
            let mut tx = db.begin().await?;
            let ended: Vec<(String,)> = sqlx::query_as(
                "UPDATE studies SET status = 'cancelled', finished_at = $1, lease_expires_ms = NULL \
                 WHERE status = 'running' AND cancel_requested = TRUE RETURNING id",
            )
            .bind(now())
            .fetch_all(&mut *tx)
            .await?;
            let failed: Vec<(String,)> = sqlx::query_as(
                "UPDATE studies SET status = 'failed', finished_at = $1, lease_expires_ms = NULL, \
                     error = 'gave up after ' || attempts || ' attempts: the server stopped while the study was running' \
                 WHERE status = 'running' AND attempts >= $2 RETURNING id",
            )
            .bind(now())
            .bind(i64::from(max_attempts))
            .fetch_all(&mut *tx)
            .await?;
            for (id,) in ended.iter().chain(&failed) {
                sqlx::query(END_CHUNKS)
                    .bind(now())
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
            }
            let requeued = sqlx::query(
                "UPDATE studies SET status = 'queued', started_at = NULL, progress_done = 0, \
                     lease_expires_ms = NULL \
                 WHERE status = 'running'",
            )
            .execute(&mut *tx)
            .await?
            .rows_affected();
            sqlx::query(
                "UPDATE chunks SET status = 'queued', progress_done = 0, lease_expires_ms = NULL \
                 WHERE status = 'running'",
            )
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok((requeued, failed.len() as u64))
        })
    }

    /// Work whose lease expired and that no claim may take over is ended: a study asked
    /// to cancel is cancelled (whatever its attempts), a study or chunk with no attempt
    /// left fails with the reason. Any worker node runs this with its heartbeat; it
    /// returns the studies it ended. Studies are updated before chunks, in the order
    /// `finish` takes them, so the two cannot deadlock.
    pub async fn reap_expired(&self, max_attempts: u32) -> Result<Vec<StudyRow>, StoreError> {
        let cancel = format!(
            "UPDATE studies SET status = 'cancelled', finished_at = $1, lease_expires_ms = NULL \
             WHERE status = 'running' AND lease_expires_ms < $2 AND cancel_requested = TRUE \
             RETURNING {COLUMNS}"
        );
        let fail = format!(
            "UPDATE studies SET status = 'failed', finished_at = $1, lease_expires_ms = NULL, \
                 error = 'gave up after ' || attempts || ' attempts: node ' || COALESCE(node_id, '?') \
                     || ' stopped heartbeating while coordinating the study' \
             WHERE status = 'running' AND lease_expires_ms < $2 AND attempts >= $3 \
             RETURNING {COLUMNS}"
        );
        writer!(self, |db| {
            let mut tx = db.begin().await?;
            let t = now_ms();
            let mut rows: Vec<StudyRow> = sqlx::query_as(&cancel)
                .bind(now())
                .bind(t)
                .fetch_all(&mut *tx)
                .await?;
            let failed: Vec<StudyRow> = sqlx::query_as(&fail)
                .bind(now())
                .bind(t)
                .bind(i64::from(max_attempts))
                .fetch_all(&mut *tx)
                .await?;
            rows.extend(failed);
            for r in &rows {
                sqlx::query(END_CHUNKS)
                    .bind(now())
                    .bind(&r.id)
                    .execute(&mut *tx)
                    .await?;
            }
            sqlx::query(
                "UPDATE chunks SET status = 'failed', finished_at = $1, lease_expires_ms = NULL, \
                     error = 'gave up after ' || attempts || ' attempts: node ' || COALESCE(node_id, '?') \
                         || ' stopped heartbeating while running the chunk' \
                 WHERE status = 'running' AND lease_expires_ms < $2 AND attempts >= $3",
            )
            .bind(now())
            .bind(t)
            .bind(i64::from(max_attempts))
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(rows)
        })
    }

    /// A run was interrupted (graceful stop, the database unreachable for too long, or
    /// the quick lane giving up a study that runs longer than it allows: `demote`): put
    /// the study back without counting the attempt (its chunks stay: finished ones are
    /// reused by the next run). A demoted study is no longer quick.
    pub async fn requeue_interrupted(
        &self,
        id: &str,
        claim: Claim<'_>,
        demote: bool,
    ) -> Result<bool, StoreError> {
        let r = writer!(self, |db| {
            sqlx::query(
                "UPDATE studies SET status = 'queued', \
                     attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END, \
                     started_at = NULL, progress_done = 0, lease_expires_ms = NULL, \
                     quick = CASE WHEN $4 THEN FALSE ELSE quick END \
                 WHERE id = $1 AND status = 'running' AND node_id = $2 AND attempts = $3 \
                     AND cancel_requested = FALSE",
            )
            .bind(id)
            .bind(claim.node)
            .bind(claim.attempt)
            .bind(demote)
            .execute(db)
            .await?
            .rows_affected()
        });
        if r > 0 {
            self.notify(channel::STUDIES).await;
        }
        Ok(r > 0)
    }
}
