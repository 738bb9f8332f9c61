//! Studies: submit (with its idempotency key and the queue limit), get, list, the
//! result, cancel, delete, and the counts by state.

use std::collections::HashMap;

use uuid::Uuid;

use super::types::{COLUMNS, LIST_COLUMNS};
use super::{
    channel, int, now, reader, writer, Backend, Inserted, ListFilter, NewStudy, Status, Store,
    StoreError, StudyRow, END_CHUNKS,
};

/// `s` with LIKE's wildcards (and the escape character) escaped by `\`.
fn like_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if matches!(c, '%' | '_' | '\\') {
            out.push('\\');
        }
        out.push(c);
    }
    out
}

/// The PostgreSQL advisory lock key that serializes submissions (the queue limit).
const SUBMIT_LOCK: i64 = 0x726f_636b_7375_626d; // "rocksubm"

impl Store {
    /// Commit a new queued study (or find the one with the same idempotency key).
    pub async fn insert(&self, new: NewStudy, queue_limit: u64) -> Result<Inserted, StoreError> {
        let inserted = self.insert_row(new, queue_limit).await?;
        if matches!(inserted, Inserted::Created(_)) {
            self.notify(channel::STUDIES).await;
        }
        Ok(inserted)
    }

    /// The queue limit holds across API nodes: the count and the insert are one
    /// statement, and on PostgreSQL the submissions of all nodes are serialized by a
    /// transaction-scoped advisory lock (in READ COMMITTED two concurrent statements would
    /// each count without the other's row; the lock makes the second one start after the
    /// first has committed). SQLite has one writer, whose transactions cannot interleave.
    async fn insert_row(&self, new: NewStudy, queue_limit: u64) -> Result<Inserted, StoreError> {
        let select_key = format!("SELECT {COLUMNS} FROM studies WHERE idempotency_key = $1");
        // The WHERE also keeps SQLite's parser from reading ON CONFLICT as a join.
        let insert = format!(
            "INSERT INTO studies (id, kind, status, spec, idempotency_key, progress_total, created_at, \
                 quick, stored_bytes, name, tags, notes) \
             SELECT $1, $2, 'queued', $3, $4, $5, $6, $7, $8, $10, $11, $12 \
             WHERE (SELECT COUNT(*) FROM studies WHERE status = 'queued') < $9 \
             ON CONFLICT (idempotency_key) DO NOTHING RETURNING {COLUMNS}"
        );
        let spec = new.spec.to_string();
        let postgres = self.backend() == Backend::Postgres;
        writer!(self, |db| {
            let mut tx = db.begin().await?;
            if postgres {
                sqlx::query("SELECT pg_advisory_xact_lock($1)")
                    .bind(SUBMIT_LOCK)
                    .execute(&mut *tx)
                    .await?;
            }
            if let Some(key) = &new.idempotency_key {
                let existing: Option<StudyRow> = sqlx::query_as(&select_key)
                    .bind(key)
                    .fetch_optional(&mut *tx)
                    .await?;
                if let Some(row) = existing {
                    return Ok(Inserted::Existing(row));
                }
            }
            let row: Option<StudyRow> = sqlx::query_as(&insert)
                .bind(Uuid::new_v4().to_string())
                .bind(&new.kind)
                .bind(&spec)
                .bind(&new.idempotency_key)
                .bind(int(new.total))
                .bind(now())
                .bind(new.quick)
                .bind(spec.len() as i64)
                .bind(int(queue_limit))
                .bind(&new.meta.name)
                .bind(new.meta.tags_json())
                .bind(&new.meta.notes)
                .fetch_optional(&mut *tx)
                .await?;
            tx.commit().await?;
            match row {
                Some(row) => Ok(Inserted::Created(row)),
                None => {
                    // Not inserted: the queue is full, or another writer took the key
                    // between our check and the insert.
                    let existing: Option<StudyRow> = match &new.idempotency_key {
                        Some(key) => {
                            sqlx::query_as(&select_key)
                                .bind(key)
                                .fetch_optional(db)
                                .await?
                        }
                        None => None,
                    };
                    Ok(existing.map_or(Inserted::QueueFull, Inserted::Existing))
                }
            }
        })
    }

    pub async fn get(&self, id: &str) -> Result<Option<StudyRow>, StoreError> {
        let q = format!("SELECT {COLUMNS} FROM studies WHERE id = $1");
        Ok(reader!(self, |db| sqlx::query_as(&q)
            .bind(id)
            .fetch_optional(db)
            .await?))
    }

    /// Newest first; the rows' `spec` is empty (never read: specs may be megabytes).
    /// `name` matches a substring (ASCII case-insensitive), `tag` one of the tags.
    pub async fn list(&self, f: &ListFilter) -> Result<Vec<StudyRow>, StoreError> {
        let q = format!(
            "SELECT {LIST_COLUMNS} FROM studies \
             WHERE ($1 IS NULL OR status = $1) AND ($2 IS NULL OR kind = $2) \
                 AND ($3 IS NULL OR seq < $3) \
                 AND ($5 IS NULL OR LOWER(name) LIKE $5 ESCAPE '\\') \
                 AND ($6 IS NULL OR tags LIKE $6 ESCAPE '\\') \
             ORDER BY seq DESC LIMIT $4"
        );
        let name = f
            .name
            .as_ref()
            .map(|n| format!("%{}%", like_escape(&n.to_lowercase())));
        // Tags are stored as a JSON array: a tag matches as its JSON string, quotes and
        // all, so `ab` does not match the tag `abc`.
        let tag = f.tag.as_ref().map(|t| {
            let quoted = serde_json::to_string(t).unwrap_or_default();
            format!("%{}%", like_escape(&quoted))
        });
        Ok(reader!(self, |db| sqlx::query_as(&q)
            .bind(f.status.map(Status::as_str))
            .bind(&f.kind)
            .bind(f.before_seq)
            .bind(f.limit)
            .bind(&name)
            .bind(&tag)
            .fetch_all(db)
            .await?))
    }

    /// The ids starting with `prefix` (lowercase hex digits and dashes), at most `limit`.
    pub async fn ids_with_prefix(
        &self,
        prefix: &str,
        limit: i64,
    ) -> Result<Vec<String>, StoreError> {
        let rows: Vec<(String,)> = match self.backend() {
            // BINARY collation: a range scan of the unique index on id.
            Backend::Sqlite => {
                reader!(self, |db| sqlx::query_as(
                    "SELECT id FROM studies WHERE id >= $1 AND id < $2 ORDER BY id LIMIT $3"
                )
                .bind(prefix)
                .bind(format!("{prefix}~"))
                .bind(limit)
                .fetch_all(db)
                .await?)
            }
            // A locale collation may ignore `-` when ordering: match the pattern instead
            // (index `studies_id_prefix`).
            Backend::Postgres => {
                reader!(self, |db| sqlx::query_as(
                    "SELECT id FROM studies WHERE id LIKE $1 ORDER BY id LIMIT $2"
                )
                .bind(format!("{}%", like_escape(prefix)))
                .bind(limit)
                .fetch_all(db)
                .await?)
            }
        };
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    /// Replace a study's labels; the row after the change, `None` for an unknown id.
    pub async fn set_meta(
        &self,
        id: &str,
        meta: &crate::service::meta::StudyMeta,
    ) -> Result<Option<StudyRow>, StoreError> {
        let q = format!(
            "UPDATE studies SET name = $1, tags = $2, notes = $3 WHERE id = $4 RETURNING {COLUMNS}"
        );
        Ok(writer!(self, |db| sqlx::query_as(&q)
            .bind(&meta.name)
            .bind(meta.tags_json())
            .bind(&meta.notes)
            .bind(id)
            .fetch_optional(db)
            .await?))
    }

    pub async fn result(&self, id: &str) -> Result<Option<String>, StoreError> {
        let row: Option<(String,)> = reader!(self, |db| sqlx::query_as(
            "SELECT body FROM results WHERE study_id = $1"
        )
        .bind(id)
        .fetch_optional(db)
        .await?);
        Ok(row.map(|r| r.0))
    }

    /// Cancel: a queued study ends at once, a running one is flagged (its coordinator
    /// ends it). Returns the row after the change (unchanged when already terminal) and
    /// whether a queued study was ended, or `None` for an unknown id.
    pub async fn request_cancel(&self, id: &str) -> Result<Option<(StudyRow, bool)>, StoreError> {
        let select = format!("SELECT {COLUMNS} FROM studies WHERE id = $1");
        writer!(self, |db| {
            let mut tx = db.begin().await?;
            let ended = sqlx::query(
                "UPDATE studies SET status = 'cancelled', finished_at = $1, cancel_requested = TRUE \
                 WHERE id = $2 AND status = 'queued'",
            )
            .bind(now())
            .bind(id)
            .execute(&mut *tx)
            .await?
            .rows_affected()
                > 0;
            if ended {
                // A study requeued after an interruption may have chunks waiting.
                sqlx::query(END_CHUNKS)
                    .bind(now())
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
            }
            sqlx::query(
                "UPDATE studies SET cancel_requested = TRUE WHERE id = $1 AND status = 'running'",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?;
            let row: Option<StudyRow> = sqlx::query_as(&select)
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
            tx.commit().await?;
            Ok(row.map(|r| (r, ended)))
        })
    }

    /// Delete a study, its result and its chunks; true when it existed.
    pub async fn delete(&self, id: &str) -> Result<bool, StoreError> {
        let r = writer!(self, |db| sqlx::query("DELETE FROM studies WHERE id = $1")
            .bind(id)
            .execute(db)
            .await?
            .rows_affected());
        Ok(r > 0)
    }

    /// Number of studies in each state.
    pub async fn counts(&self) -> Result<HashMap<Status, i64>, StoreError> {
        let rows: Vec<(String, i64)> = reader!(self, |db| sqlx::query_as(
            "SELECT status, COUNT(*) FROM studies GROUP BY status"
        )
        .fetch_all(db)
        .await?);
        let mut m: HashMap<Status, i64> = Status::ALL.iter().map(|s| (*s, 0)).collect();
        for (s, n) in rows {
            let st: Status = s.parse().map_err(StoreError::Corrupt)?;
            m.insert(st, n);
        }
        Ok(m)
    }
}
