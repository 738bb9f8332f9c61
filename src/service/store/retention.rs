//! Retention: ended studies older than `--retain-days`, and the oldest ended studies
//! while the database keeps more than `--retain-bytes`, are deleted with their results,
//! batches and chunks (foreign keys cascade). Studies that are queued or running are
//! never deleted. Node rows not heard from within the age limit go too.

use super::{reader, writer, Pools, Store, StoreError};

/// What one retention pass deleted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Retained {
    /// Studies deleted for their age.
    pub by_age: u64,
    /// Studies deleted to bring the stored bytes under the limit.
    pub by_bytes: u64,
    /// Bytes the studies deleted in this pass had kept.
    pub bytes_freed: u64,
    /// Bytes kept after the pass.
    pub stored_bytes: u64,
}

/// Studies deleted per statement (keeps every write transaction short).
const BATCH: i64 = 200;

const TERMINAL: &str = "status IN ('succeeded', 'failed', 'cancelled')";

impl Store {
    /// Bytes all studies keep (spec, result and chunk task lists; see `stored_bytes`).
    pub async fn stored_bytes(&self) -> Result<u64, StoreError> {
        let (n,): (i64,) = reader!(self, |db| sqlx::query_as(
            "SELECT CAST(COALESCE(SUM(stored_bytes), 0) AS BIGINT) FROM studies"
        )
        .fetch_one(db)
        .await?);
        Ok(u64::try_from(n).unwrap_or(0))
    }

    /// One retention pass: delete ended studies that finished before `cutoff` (RFC 3339,
    /// like `finished_at`), then, while more than `max_bytes` are kept, the oldest ended
    /// studies (by submission). `None` disables either rule. Nodes last heard from before
    /// `node_cutoff_ms` are forgotten.
    pub async fn apply_retention(
        &self,
        cutoff: Option<&str>,
        max_bytes: Option<u64>,
        node_cutoff_ms: Option<i64>,
    ) -> Result<Retained, StoreError> {
        let mut out = Retained::default();
        if let Some(cutoff) = cutoff {
            loop {
                let (n, bytes) = self
                    .delete_where(
                        &format!("{TERMINAL} AND finished_at < $1 ORDER BY finished_at"),
                        cutoff,
                    )
                    .await?;
                out.by_age += n;
                out.bytes_freed += bytes;
                if n < BATCH as u64 {
                    break;
                }
            }
        }
        let mut stored = self.stored_bytes().await?;
        if let Some(max) = max_bytes {
            while stored > max {
                // The oldest ended studies whose bytes cover the excess (at least one).
                let excess = stored - max;
                let candidates: Vec<(String, i64)> = reader!(self, |db| sqlx::query_as(&format!(
                    "SELECT id, stored_bytes FROM studies WHERE {TERMINAL} ORDER BY seq LIMIT $1"
                ))
                .bind(BATCH)
                .fetch_all(db)
                .await?);
                if candidates.is_empty() {
                    break;
                }
                let mut ids = Vec::new();
                let mut covered = 0u64;
                for (id, b) in candidates {
                    ids.push(id);
                    covered += u64::try_from(b).unwrap_or(0);
                    if covered >= excess {
                        break;
                    }
                }
                let (n, bytes) = self.delete_ids(&ids).await?;
                if n == 0 {
                    break;
                }
                out.by_bytes += n;
                out.bytes_freed += bytes;
                stored = stored.saturating_sub(bytes);
            }
        }
        if let Some(ms) = node_cutoff_ms {
            writer!(self, |db| sqlx::query(
                "DELETE FROM nodes WHERE heartbeat_ms < $1"
            )
            .bind(ms)
            .execute(db)
            .await?
            .rows_affected());
        }
        if out.by_age + out.by_bytes > 0 {
            self.reclaim_space().await;
        }
        out.stored_bytes = self.stored_bytes().await?;
        Ok(out)
    }

    /// Delete up to [`BATCH`] studies chosen by `clause` (a WHERE condition with an
    /// ORDER BY, `$1` bound to `arg`); (studies deleted, their bytes).
    async fn delete_where(&self, clause: &str, arg: &str) -> Result<(u64, u64), StoreError> {
        let q = format!(
            "DELETE FROM studies WHERE id IN (SELECT id FROM studies WHERE {clause} LIMIT {BATCH}) \
             RETURNING stored_bytes"
        );
        let rows: Vec<(i64,)> = writer!(self, |db| sqlx::query_as(&q)
            .bind(arg)
            .fetch_all(db)
            .await?);
        Ok(tally(&rows))
    }

    /// Delete the ended studies among `ids`; (studies deleted, their bytes).
    async fn delete_ids(&self, ids: &[String]) -> Result<(u64, u64), StoreError> {
        let head = format!("DELETE FROM studies WHERE {TERMINAL} AND id IN (");
        let rows: Vec<(i64,)> = writer!(self, |db| {
            let mut q = sqlx::QueryBuilder::new(head.as_str());
            let mut list = q.separated(", ");
            for id in ids {
                list.push_bind(id.as_str());
            }
            q.push(") RETURNING stored_bytes");
            q.build_query_as().fetch_all(db).await?
        });
        Ok(tally(&rows))
    }

    /// Give freed pages back to the file system where the engine does it cheaply: SQLite
    /// files created with incremental auto-vacuum (every file this version creates);
    /// PostgreSQL's autovacuum reclaims dead rows by itself. Best effort.
    async fn reclaim_space(&self) {
        if let Pools::Sqlite { writer, .. } = &self.pools {
            if let Err(e) = sqlx::query("PRAGMA incremental_vacuum")
                .execute(writer)
                .await
            {
                tracing::warn!(error = %e, "incremental vacuum failed");
            }
        }
    }
}

fn tally(rows: &[(i64,)]) -> (u64, u64) {
    let bytes = rows.iter().map(|(b,)| u64::try_from(*b).unwrap_or(0)).sum();
    (rows.len() as u64, bytes)
}
